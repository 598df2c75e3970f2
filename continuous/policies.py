"""Policy snapshots of Stage 3: the candidates :mod:`continuous.select` chooses among.

A full checkpoint holds the replay buffers (hundreds of MB), and only the newest two are
kept. A *policy snapshot* holds only what acting needs: the low level's and the
meta-policy's networks (the meta-policy's averaged actor included), a few hundred kB.
The trainer writes one at every Stage-3 checkpoint, before the checkpoint itself (so a
run resumed from that checkpoint rewrites the same snapshot, bit for bit), and keeps
them all.

Layout: ``RUN/policies/policy-<step:012d>.pt`` (``torch.save`` of ``{"td3", "meta"}``
state dicts) and ``RUN/policies/index.json``: ``{"format": 1, "policies": [{"name",
"step", "sha256", "bytes"}, …]}`` sorted by step. Every write is atomic; a snapshot whose
hash does not match the index is refused (:func:`load_policy`).
"""

from __future__ import annotations

import os
from pathlib import Path

from smorl.errors import InputError
from smorl.io import atomic_path, read_json, write_json

POLICY_DIR = "policies"
INDEX = "index.json"
#: The selected policy of a run (:mod:`continuous.select`), beside the snapshots.
SELECTED = "selected.pt"


def policy_dir(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / POLICY_DIR


def snapshot_name(step: int) -> str:
    return f"policy-{int(step):012d}.pt"


def save_policy(run_dir: str | os.PathLike, step: int, tensors: dict) -> Path:
    """Write the snapshot of ``step`` (replacing one of the same step) and index it."""
    import torch

    from continuous.checkpoint import sha256_file

    root = policy_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / snapshot_name(step)
    with atomic_path(final, suffix=".pt") as tmp:
        torch.save(tensors, tmp)
    entry = {"name": final.name, "step": int(step), "sha256": sha256_file(final),
             "bytes": final.stat().st_size}
    entries = [e for e in list_policies(run_dir, verify=False) if e["step"] != int(step)]
    entries.append(entry)
    write_json(root / INDEX, {"format": 1,
                              "policies": sorted(entries, key=lambda e: e["step"])})
    return final


def list_policies(run_dir: str | os.PathLike, verify: bool = True) -> list[dict]:
    """The indexed snapshots, oldest first (``[]`` if the run has none). ``verify``:
    ``InputError`` if the index is unreadable or a listed file is missing."""
    path = policy_dir(run_dir) / INDEX
    if not path.exists():
        return []
    try:
        data = read_json(path)
        entries = list(data["policies"])
        for e in entries:
            int(e["step"]), str(e["name"]), str(e["sha256"])
    except (InputError, KeyError, TypeError, ValueError):
        raise InputError("damaged policy index (not the JSON this version writes)", None,
                         str(path)) from None
    if verify:
        for e in entries:
            if not (policy_dir(run_dir) / e["name"]).exists():
                raise InputError(f"listed snapshot {e['name']} is missing", None, str(path))
    return sorted(entries, key=lambda e: int(e["step"]))


def load_policy(run_dir: str | os.PathLike, entry: dict, device: str = "cpu") -> dict:
    """The ``{"td3", "meta"}`` state dicts of an indexed snapshot, after checking its hash."""
    import torch

    from continuous.checkpoint import sha256_file

    path = policy_dir(run_dir) / entry["name"]
    if not path.exists() or sha256_file(path) != entry["sha256"]:
        raise InputError("snapshot is missing or does not match its hash in index.json",
                         None, str(path))
    try:
        tensors = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # a damaged file that still hashes: impossible, but be plain
        raise InputError(f"unreadable snapshot ({type(exc).__name__})", None,
                         str(path)) from None
    if not isinstance(tensors, dict) or not {"td3", "meta"} <= set(tensors):
        raise InputError("not a policy snapshot (no td3/meta networks)", None, str(path))
    return tensors
