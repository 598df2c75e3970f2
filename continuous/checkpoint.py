"""Atomic, safe-to-load checkpoints of a run.

A checkpoint is a directory ``checkpoints/ckpt-<step>-<n>/`` with

* ``state.pt``   — tensors only (model and optimiser state dicts, torch RNG state),
  read back with ``torch.load(weights_only=True)``;
* ``arrays.npz`` — NumPy arrays (replay buffers, the current observation, the actions of
  the current episode), read with ``allow_pickle=False``;
* ``meta.json``  — plain JSON (counters, NumPy RNG state, PID state, logger window).

It is written under a temporary name and renamed into place; only then does
``checkpoints/latest.json`` (itself replaced atomically) point at it, and older
checkpoints beyond ``keep`` are removed. A crash at any moment leaves the previous
checkpoint intact and pointed to.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from smorl.io import write_json

CKPT_DIR = "checkpoints"


def save_checkpoint(run_dir: str | os.PathLike, step: int, tensors: dict, arrays: dict,
                    meta: dict, keep: int = 2, pin: bool = False) -> Path:
    """Write checkpoint ``step`` atomically and point ``latest.json`` at it.

    The newest ``keep`` checkpoints are kept, and every *pinned* one (``pin=True``; the
    trainer pins the checkpoints at stage boundaries, which :func:`branch_run` copies)."""
    import torch

    root = Path(run_dir) / CKPT_DIR
    root.mkdir(parents=True, exist_ok=True)
    prefix = f"ckpt-{int(step):012d}-"
    seq = sum(1 for p in root.iterdir() if p.name.startswith(prefix))
    name = f"{prefix}{seq:03d}"
    final = root / name
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{name}."))
    try:
        torch.save(tensors, tmp / "state.pt")
        with open(tmp / "arrays.npz", "wb") as fh:
            np.savez(fh, **arrays)
        (tmp / "meta.json").write_text(json.dumps(meta))
        for f in tmp.iterdir():
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, final)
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
