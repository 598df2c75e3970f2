"""Atomic, safe-to-load checkpoints of a run.

A checkpoint is a directory ``checkpoints/ckpt-<step>-<n>/`` with

* ``state.pt``   — tensors only (model and optimiser state dicts, torch RNG state),
  read back with ``torch.load(weights_only=True)``;
* ``arrays.npz`` — NumPy arrays (replay buffers, the current observation, the actions of
  the current episode), read with ``allow_pickle=False``;
* ``meta.json``  — plain JSON (counters, NumPy RNG state, PID state, logger window);
* ``manifest.json`` — the SHA-256 and size of each of the three files, written last.

It is written under a temporary name, flushed to disk and renamed into place; only then
does ``checkpoints/latest.json`` (itself replaced atomically) point at it, and older
checkpoints beyond ``keep`` are removed. A crash at any moment leaves the previous
checkpoint intact.

Loading verifies. :func:`newest_valid_checkpoint` walks the checkpoints newest first and
returns the first whose files match their manifest and load; each newer one it skips is
reported with the reason (a flipped byte, a truncated file, a missing manifest that
would not load). Resume moves the skipped ones aside as ``corrupt-ckpt-…`` (kept, never
deleted) so that they are not tried again. Checkpoints written before manifests existed
are accepted when they load.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from smorl.io import write_json

CKPT_DIR = "checkpoints"
MANIFEST = "manifest.json"
#: The files of a checkpoint, in the order they are written (the manifest covers them).
CKPT_FILES = ("state.pt", "arrays.npz", "meta.json")
#: Name prefix of a checkpoint that failed verification and was moved aside on resume.
CORRUPT_PREFIX = "corrupt-"


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def fault_point(name: str) -> None:
    """Fault injection for the crash tests: ``SMORL_FAULT=name:n`` kills this process with
    SIGKILL the ``n``-th time the point ``name`` is reached (1-based). No effect unless the
    variable is set."""
    spec = _FAULT_SPEC
    if not spec:
        return
    want, _, count = spec.partition(":")
    if want != name:
        return
    n = _FAULT_COUNTS.get(name, 0) + 1
    _FAULT_COUNTS[name] = n
    if n == int(count or 1):
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def install_stop_handler(on_signal) -> dict:
    """Route SIGINT/SIGTERM to ``on_signal(signum)`` (training stops at its next safe point
    and checkpoints); returns the previous handlers for :func:`restore_handlers`. Outside
    the main thread nothing is installed."""
    import contextlib
    import signal

    def handler(signum, _frame):
        on_signal(signum)

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread
            old[sig] = signal.signal(sig, handler)
    return old


def restore_handlers(old: dict) -> None:
    """Put back the handlers :func:`install_stop_handler` replaced."""
    import signal

    for sig, h in old.items():
        signal.signal(sig, h)


_FAULT_COUNTS: dict[str, int] = {}
#: Read once at import: the crash tests set it in the environment of a fresh process.
_FAULT_SPEC = os.environ.get("SMORL_FAULT")


def save_checkpoint(run_dir: str | os.PathLike, step: int, tensors: dict, arrays: dict,
                    meta: dict, keep: int = 2, pin: bool = False) -> Path:
    """Write checkpoint ``step`` atomically and point ``latest.json`` at it.

    The newest ``keep`` checkpoints are kept, and every *pinned* one (``pin=True``; the
    trainer pins the checkpoints at stage boundaries, which :func:`branch_run` copies)."""
    import torch

    root = Path(run_dir) / CKPT_DIR
    root.mkdir(parents=True, exist_ok=True)
    prefix = f"ckpt-{int(step):012d}-"
    # one past the highest sequence number at this step (a branched run may hold only
    # ``-001``: counting them would reuse its name)
    seqs = [int(p.name[len(prefix):]) for p in root.iterdir()
            if p.name.startswith(prefix) and p.name[len(prefix):].isdigit()]
    name = f"{prefix}{max(seqs, default=-1) + 1:03d}"
    final = root / name
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{name}."))
    try:
        torch.save(tensors, tmp / "state.pt")
        fault_point("checkpoint_write")
        with open(tmp / "arrays.npz", "wb") as fh:
            np.savez(fh, **arrays)
        (tmp / "meta.json").write_text(json.dumps(meta))
        files = {f: {"sha256": sha256_file(tmp / f), "bytes": (tmp / f).stat().st_size}
                 for f in CKPT_FILES}
        (tmp / MANIFEST).write_text(json.dumps({"format": 1, "step": int(step), "files": files}))
        for f in tmp.iterdir():
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, final)
        _fsync_dir(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if pin:
        pin_checkpoint(run_dir, name, step)
    pinned = pinned_checkpoints(run_dir)
    write_json(root / "latest.json", {"name": name, "step": int(step)})
    ckpts = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("ckpt-"))
    for old in ckpts[:-keep]:
        if old.name != name and old.name not in pinned:
            shutil.rmtree(old, ignore_errors=True)
    return final


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def verify_checkpoint(path: str | os.PathLike) -> str | None:
    """``None`` if the checkpoint's files match its manifest, else the problem in a few
    words (``"legacy"`` when it has no manifest: written before manifests existed)."""
    path = Path(path)
    if not path.is_dir():
        return "not a directory"
    man = path / MANIFEST
    if not man.exists():
        missing = [f for f in CKPT_FILES if not (path / f).exists()]
        return f"{missing[0]} missing" if missing else "legacy"
    try:
        files = json.loads(man.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return f"{MANIFEST} unreadable"
    for f in CKPT_FILES:
        entry = files.get(f) if isinstance(files, dict) else None
        if not isinstance(entry, dict):
            return f"{f} not in {MANIFEST}"
        fp = path / f
        if not fp.exists():
            return f"{f} missing"
        if fp.stat().st_size != entry.get("bytes"):
            return f"{f}: {fp.stat().st_size} bytes, the manifest says {entry.get('bytes')}"
        if sha256_file(fp) != entry.get("sha256"):
            return f"{f}: SHA-256 mismatch"
    return None


def checkpoints_newest_first(run_dir: str | os.PathLike) -> list[Path]:
    """Every checkpoint directory of a run, newest (highest step, then sequence) first."""
    root = Path(run_dir) / CKPT_DIR
    if not root.is_dir():
        return []
    return sorted((p for p in root.iterdir() if p.is_dir() and p.name.startswith("ckpt-")),
                  key=lambda p: p.name, reverse=True)


def newest_valid_checkpoint(run_dir: str | os.PathLike, map_location: str | None = None):
    """``(path, loaded, skipped)``: the newest checkpoint that verifies and loads, its
    ``(tensors, arrays, meta)``, and ``[(name, why)]`` for every newer one passed over.
    ``path`` and ``loaded`` are ``None`` when none does."""
    skipped: list[tuple[str, str]] = []
    for path in checkpoints_newest_first(run_dir):
        loaded, problem = load_verified(path, map_location)
        if problem is not None:
            skipped.append((path.name, problem))
            continue
        return path, loaded, skipped
    return None, None, skipped


def load_verified(path: str | os.PathLike, map_location: str | None = None):
    """``(loaded, None)`` for a checkpoint that verifies against its manifest (or has none)
    and loads, else ``(None, why)`` in a few words."""
    problem = verify_checkpoint(path)
    if problem not in (None, "legacy"):
        return None, problem
    try:
        return load_checkpoint(path, map_location=map_location), None
    except Exception as exc:  # a legacy checkpoint, or a damaged one that verified
        return None, (f"does not load ({type(exc).__name__}: "
                      f"{str(exc).splitlines()[0][:120] if str(exc) else ''})")


def set_aside(run_dir: str | os.PathLike, names: list[str]) -> None:
    """Rename damaged checkpoints to ``corrupt-<name>`` (kept for inspection, never tried
    or pruned again)."""
    root = Path(run_dir) / CKPT_DIR
    for name in names:
        src = root / name
        if src.is_dir():
            dst = root / f"{CORRUPT_PREFIX}{name}"
            k = 1
            while dst.exists():
                dst = root / f"{CORRUPT_PREFIX}{name}.{k}"
                k += 1
            os.replace(src, dst)


def load_newest_valid(run_dir: str | os.PathLike, map_location: str | None = None,
                      set_aside_damaged: bool = False):
    """``(path, (tensors, arrays, meta))`` of the newest checkpoint that verifies.

    Each newer damaged one is reported in one warning line on stderr (and, with
    ``set_aside_damaged``, renamed ``corrupt-…``). Raises :class:`InputError` (exit 2,
    one line naming the run directory) when none verifies or there is none.
    """
    import sys

    from smorl.errors import InputError

    path, loaded, skipped = newest_valid_checkpoint(run_dir, map_location)
    ckdir = Path(run_dir) / CKPT_DIR
    for name, why in skipped:
        print(f"smorl: warning: {ckdir / name}: skipped, {why}", file=sys.stderr)
    if path is None:
        if skipped:
            raise InputError(f"no checkpoint verifies ({len(skipped)} tried, all damaged)",
                             CKPT_DIR, str(run_dir))
        raise InputError("no checkpoint in this run directory", "DIR", str(run_dir))
    if set_aside_damaged and skipped:
        set_aside(run_dir, [n for n, _ in skipped])
    return path, loaded


PINNED = "pinned.json"


def pinned_checkpoints(run_dir: str | os.PathLike) -> dict[str, int]:
    """``{checkpoint name: step}`` of the pinned checkpoints of a run (may be empty)."""
    path = Path(run_dir) / CKPT_DIR / PINNED
    return {str(k): int(v) for k, v in json.loads(path.read_text()).items()} \
        if path.exists() else {}


def pin_checkpoint(run_dir: str | os.PathLike, name: str, step: int) -> None:
    """Pin an existing checkpoint (it will not be pruned)."""
    pinned = pinned_checkpoints(run_dir)
    if pinned.get(name) != int(step):
        pinned[name] = int(step)
        write_json(Path(run_dir) / CKPT_DIR / PINNED, pinned)


def branch_run(run_dir: str | os.PathLike, step: int, out: str | os.PathLike) -> Path:
    """Copy run ``run_dir`` as it was at pinned checkpoint ``step`` into the new run
    directory ``out`` (config, log, that checkpoint as the latest): resuming ``out`` then
    continues from there, with the settings that may still change (the trainer checks)."""
    src = Path(run_dir) / CKPT_DIR
    names = [n for n, s in pinned_checkpoints(run_dir).items() if s == int(step)]
    if not names or not (src / names[-1]).is_dir():
        have = sorted(set(pinned_checkpoints(run_dir).values()))
        raise FileNotFoundError(f"no pinned checkpoint at step {step} (pinned: {have})")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty")
    name = names[-1]
    tmp = Path(tempfile.mkdtemp(dir=out.parent if out.parent.exists() else None,
                                prefix=f".{out.name}."))
    try:
        for f in ("config.json", "progress.csv"):
            if (Path(run_dir) / f).exists():
                shutil.copy2(Path(run_dir) / f, tmp / f)
        (tmp / CKPT_DIR).mkdir()
        shutil.copytree(src / name, tmp / CKPT_DIR / name)
        write_json(tmp / CKPT_DIR / PINNED, {name: int(step)})
        write_json(tmp / CKPT_DIR / "latest.json", {"name": name, "step": int(step)})
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def latest_step(run_dir: str | os.PathLike) -> int | None:
    """The env step of the checkpoint ``latest.json`` points at, or ``None``."""
    pointer = Path(run_dir) / CKPT_DIR / "latest.json"
    return int(json.loads(pointer.read_text())["step"]) if pointer.exists() else None


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The directory ``latest.json`` points at, or ``None``."""
    pointer = Path(run_dir) / CKPT_DIR / "latest.json"
    if not pointer.exists():
        return None
    path = Path(run_dir) / CKPT_DIR / json.loads(pointer.read_text())["name"]
    return path if path.is_dir() else None


def load_checkpoint(path: str | os.PathLike,
                    map_location: str | None = None) -> tuple[dict, dict[str, np.ndarray], dict]:
    """``(tensors, arrays, meta)`` of one checkpoint directory, loaded safely."""
    import torch

    path = Path(path)
    tensors: dict[str, Any] = torch.load(path / "state.pt", map_location=map_location,
                                         weights_only=True)
    with np.load(path / "arrays.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads((path / "meta.json").read_text())
    return tensors, arrays, meta
