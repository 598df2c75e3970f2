"""``make demo``: the tabular corridor end to end, through the ``smorl`` CLI.

1. ``smorl tabular grid`` — the corridor gridworld (12 × 7, 8 obstacle cells, b = 0.02);
2. ``smorl tabular solve`` — the exact constrained optimum, with a policy/occupancy plot;
3. ``smorl tabular front`` — the exact feasible Pareto front (extreme points, hypervolume);
4. ``smorl tabular meta`` / ``compare`` — the exact Boltzmann meta-policy and the
   fixed-vs-switching fronts (when those commands are available).

Outputs go to ``out/demo/`` (override with ``SMORL_DEMO_DIR``); a summary table is printed.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from smorl.cli import main as smorl


def _run(argv: list[str]) -> tuple[int, float]:
    t = time.perf_counter()
    print("$ smorl " + " ".join(argv), file=sys.stderr, flush=True)
    rc = smorl(argv)
    return rc, time.perf_counter() - t


def main() -> int:
    out = Path(os.environ.get("SMORL_DEMO_DIR", "out/demo"))
    out.mkdir(parents=True, exist_ok=True)
    f = str(out / "corridor.npz")
    rows: list[tuple[str, str, float]] = []

    rc, dt = _run(["tabular", "grid", "--out", f])
    if rc:
        return rc
    rows.append(("grid", f, dt))

    rc, dt = _run(
        [
            "tabular",
            "solve",
            f,
            "--json",
            str(out / "solve.json"),
            "--plot",
            str(out / "policy.png"),
        ]
    )
    if rc not in (0, 3):
        return rc
    s = json.loads((out / "solve.json").read_text())
    rows.append(
        (
            "solve",
            f"{s['status']}: goal value {s['values'][0]:.4f}, cost {s['costs'][0]:.4f} "
            f"(b = {s['thresholds'][0]}), λ = {s['multipliers'][0]:.4f}",
            dt,
        )
    )

    rc, dt = _run(
        ["tabular", "front", f, "--json", str(out / "front.json"), "--plot", str(out / "front.png")]
    )
    if rc not in (0, 3):
        return rc
    fr = json.loads((out / "front.json").read_text())
    rows.append(
        (
            "front",
            f"{len(fr['points'])} extreme points over {fr['objective_names']}, "
            f"HV = {fr['hypervolume']:.4g}",
            dt,
        )
    )

    from tabular.cli import COMMANDS

    try:
        import importlib

        importlib.import_module(COMMANDS["meta"][0])
        importlib.import_module(COMMANDS["compare"][0])
        have_meta = True
    except ModuleNotFoundError:
        have_meta = False
    if have_meta:
        for K, alpha in ((5, 2.0), (5, 0.2)):
            j = out / f"meta_K{K}_a{alpha}.json"
            rc, dt = _run(
                [
                    "tabular",
                    "meta",
                    f,
                    "--K",
                    str(K),
                    "--alpha",
                    str(alpha),
                    "--zgrid",
                    "3",
                    "--json",
                    str(j),
                    "--plot",
                    str(out / f"meta_K{K}_a{alpha}.png"),
                ]
            )
            if rc not in (0, 3):
                return rc
            m = json.loads(j.read_text())
            ent = sum(m["entropy"]) / len(m["entropy"])
            rows.append(
                (
                    f"meta K={K} α={alpha}",
                    f"λ* = {m['lambda']}, cost {m['costs']}, mean entropy {ent:.3f} nats",
                    dt,
                )
            )
        for K in (1, 5):
            j = out / f"compare_K{K}.json"
            rc, dt = _run(
                [
                    "tabular",
                    "compare",
                    f,
                    "--K",
                    str(K),
                    "--zgrid",
                    "3",
                    "--json",
                    str(j),
                    "--plot",
                    str(out / f"compare_K{K}.png"),
                ]
            )
            if rc not in (0, 3):
                return rc
            c = json.loads(j.read_text())
            rows.append(
                (
                    f"compare K={K}",
                    "HV  LP {:.4g}  switch {:.4g}  fixed {:.4g}".format(
                        c["lp"]["hypervolume"],
                        c["switch"]["hypervolume"],
                        c["fixed"]["hypervolume"],
                    ),
                    dt,
                )
            )

    width = max(len(r[0]) for r in rows)
    print()
    print(f"{'step':<{width}}  {'result':<78}  time")
    for name, res, dt in rows:
        print(f"{name:<{width}}  {res:<78}  {dt:5.2f} s")
    print(f"\nfiles in {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
