"""``make demo``: the tabular corridor end to end, through the ``smorl`` CLI.

1. ``smorl tabular grid`` — the corridor gridworld (12 × 7, 8 obstacle cells, b = 0.02);
2. ``smorl tabular solve`` — the exact constrained optimum, with a policy/occupancy plot;
3. ``smorl tabular front`` — the exact feasible Pareto front (extreme points, hypervolume)
   of goal vs energy, and in 3 objectives (goal, progress, energy; ~1 100 extreme points,
   a few seconds);
4. ``smorl tabular meta`` — the exact Boltzmann meta-policy (K = 5, α ∈ {2, 0.2}, 3^4 z);
5. ``smorl tabular compare`` — F_LP, F_fixed and F_switch for K ∈ {1, 5} over 2^4 z.

Outputs go to ``out/demo/`` (override with ``SMORL_DEMO_DIR``); a summary table is printed.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from smorl.cli import main as smorl

#: goal vs energy: the corridor's 2-D trade-off
OBJECTIVES = "0,2"
#: goal, progress, energy (under the collision constraint)
OBJECTIVES3 = "0,1,2"


def _run(argv: list[str]) -> tuple[int, float]:
    t = time.perf_counter()
    print("$ smorl " + " ".join(argv), file=sys.stderr, flush=True)
    rc = smorl(argv)
    return rc, time.perf_counter() - t


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


def main() -> int:
    out = Path(os.environ.get("SMORL_DEMO_DIR", "out/demo"))
    out.mkdir(parents=True, exist_ok=True)
    f = str(out / "corridor.npz")
    rows: list[tuple[str, str, float]] = []
    ok = (0, 3)  # 3 = infeasible, still a result

    rc, dt = _run(["tabular", "grid", "--out", f])
    if rc:
        return rc
    rows.append(("grid", f, dt))

    argv = ["tabular", "solve", f, "--json", str(out / "solve.json")]
    rc, dt = _run([*argv, "--plot", str(out / "policy.png")])
    if rc not in ok:
        return rc
    s = _json(out / "solve.json")
    rows.append(
        (
            "solve",
            f"{s['status']}: goal {s['values'][0]:.4f}, cost {s['costs'][0]:.4f} "
            f"(b = {s['thresholds'][0]}), λ = {s['multipliers'][0]:.4f}",
            dt,
        )
    )

    for name, objectives, stem in (("front", OBJECTIVES, "front"),
                                   ("front (3 objectives)", OBJECTIVES3, "front3")):
        argv = ["tabular", "front", f, "--objectives", objectives,
                "--json", str(out / f"{stem}.json")]
        rc, dt = _run([*argv, "--plot", str(out / f"{stem}.png")])
        if rc not in ok:
            return rc
        fr = _json(out / f"{stem}.json")
        rows.append(
            (
                name,
                f"{len(fr['points'])} extreme points over {fr['objective_names']}, "
                f"HV = {fr['hypervolume']:.4g}",
                dt,
            )
        )

    for alpha in (2.0, 0.2):
        j = out / f"meta_K5_a{alpha}.json"
        argv = ["tabular", "meta", f, "--K", "5", "--alpha", str(alpha), "--zgrid", "3"]
        rc, dt = _run([*argv, "--json", str(j), "--plot", str(out / f"meta_K5_a{alpha}.png")])
        if rc not in ok:
            return rc
        m = _json(j)
        ent = sum(m["entropy"]) / len(m["entropy"])
        rows.append(
            (
                f"meta K=5 α={alpha}",
                f"λ* = {m['lambda'][0]:.4g}, cost {m['costs'][0]:.4g}, "
                f"mean state entropy {ent:.3f} nats",
                dt,
            )
        )

    for K in (1, 5):
        j = out / f"compare_K{K}.json"
        argv = ["tabular", "compare", f, "--K", str(K), "--zgrid", "2", "--objectives", OBJECTIVES]
        rc, dt = _run([*argv, "--json", str(j), "--plot", str(out / f"compare_K{K}.png")])
        if rc not in ok:
            return rc
        c = _json(j)
        # the polytope volumes (ordered by ⊑); "hypervolume" is the points-only indicator
        hv = {k: c[k]["hypervolume_hull"] for k in ("lp", "switch", "fixed")}
        rows.append(
            (
                f"compare K={K}",
                f"hull HV  LP {hv['lp']:.4g}  switch {hv['switch']:.4g}  fixed {hv['fixed']:.4g}",
                dt,
            )
        )

    width = max(len(r[0]) for r in rows)
    print()
    print(f"{'step':<{width}}  {'result':<72}  time")
    for name, res, dt in rows:
        print(f"{name:<{width}}  {res:<72}  {dt:5.1f} s")
    print(f"\nfiles in {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
