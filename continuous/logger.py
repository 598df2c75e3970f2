"""One logging interface: ``record(key, value)`` / ``dump(step)`` over CSV and TensorBoard.

Keys are namespaced (``charts/``, ``losses/``, ``lagrange/``) and declared up front, so
a typo fails loudly and the CSV has a fixed header (``step`` first; empty cells where a
key had no value in that window). ``record`` averages the values given between two dumps.

Resuming: :meth:`state_dict` holds the not-yet-dumped sums and the last dumped step; a
resumed logger drops CSV rows written after that step and opens TensorBoard with
``purge_step`` so that neither file has gaps or duplicates.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path


class Logger:
    """CSV (``progress.csv``) and optional TensorBoard (``tb/``) writer in ``run_dir``."""

    def __init__(self, run_dir: str | os.PathLike, keys: list[str], tensorboard: bool = True,
                 resume_state: dict | None = None):
        self.run_dir = Path(run_dir)
        self.keys = list(keys)
        self._known = set(self.keys)
        self._sums: dict[str, float] = {}
        self._counts: dict[str, int] = {}
        self.last_step = -1
        self.csv_path = self.run_dir / "progress.csv"
        self._lenient = False
        if resume_state is not None and list(resume_state.get("keys", self.keys)) != self.keys:
            # a run logged by an older version: keep its columns, drop the newer keys
            self.keys = list(resume_state["keys"])
            self._known = set(self.keys)
            self._lenient = True
        if resume_state is not None:
            self.load_state_dict(resume_state)
            self._truncate_csv(self.last_step)
        elif self.csv_path.exists():
            self.csv_path.unlink()
        new = not self.csv_path.exists()
        self._fh = open(self.csv_path, "a", newline="")  # noqa: SIM115 (closed in close())
        self._csv = csv.writer(self._fh)
        if new:
            self._csv.writerow(["step", *self.keys])
            self._fh.flush()
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = self.last_step + 1 if resume_state is not None else None
            self._tb = SummaryWriter(str(self.run_dir / "tb"), purge_step=purge)

    def record(self, key: str, value: float) -> None:
        """Add one value for ``key`` to the current window (averaged at dump)."""
        if key not in self._known:
            if self._lenient:
                return
            raise KeyError(f"unknown log key {key!r}")
        self._sums[key] = self._sums.get(key, 0.0) + float(value)
        self._counts[key] = self._counts.get(key, 0) + 1

    def dump(self, step: int) -> dict[str, float]:
        """Write the window's means at ``step`` and start a new window; returns the row."""
        row = {k: self._sums[k] / self._counts[k] for k in self.keys if k in self._counts}
        self._csv.writerow([step, *(_fmt(row.get(k)) for k in self.keys)])
        self._fh.flush()
        if self._tb is not None:
            for k, v in row.items():
                if math.isfinite(v):
                    self._tb.add_scalar(k, v, step)
            self._tb.flush()
        self._sums.clear()
        self._counts.clear()
        self.last_step = int(step)
        return row

    def state_dict(self) -> dict:
        return {"sums": dict(self._sums), "counts": dict(self._counts),
                "last_step": self.last_step, "keys": list(self.keys)}

    def load_state_dict(self, state: dict) -> None:
        self._sums = {k: float(v) for k, v in state["sums"].items()}
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self.last_step = int(state["last_step"])

    def _truncate_csv(self, last_step: int) -> None:
        """Keep the header and the complete rows with ``step <= last_step`` (a row cut
        short by a crash mid-write is dropped); the file is replaced atomically."""
        if not self.csv_path.exists():
            return
        with open(self.csv_path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            self.csv_path.unlink()
            return
        width = len(rows[0])

        def complete(r: list[str]) -> bool:
            if len(r) != width:
                return False
            try:
                return int(r[0]) <= last_step
            except ValueError:
                return False

        keep = rows[:1] + [r for r in rows[1:] if complete(r)]
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            csv.writer(fh).writerows(keep)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.csv_path)

    def close(self) -> None:
        self._fh.close()
        if self._tb is not None:
            self._tb.close()


def _fmt(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def read_csv(path: str | os.PathLike) -> list[dict[str, float | None]]:
    """Rows of a ``progress.csv`` as dicts (empty cells → ``None``)."""
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return [{k: (float(v) if v != "" else None) for k, v in row.items()} for row in reader]
