"""The deployable-policy table of docs/experiments.md: selected vs final policy, fresh episodes.

    python -m experiments.select_table RUN_DIR... [--episodes 200] [--json OUT]

For each finished run with a ``selection.json``: the selected policy (its snapshot and
actor) and the final iterate (the newest checkpoint, averaged actor: what ``eval`` ran
before selection existed), each on the same ``--episodes`` fresh episodes (seed stream
:data:`continuous.select.FRESH_STREAM`, used by nothing else). Prints a markdown table:
return and cost with 95 % intervals, and whether the cost is ≤ b, with the counts.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def measure(run_dir: Path, episodes: int) -> dict:
    from continuous.evaluate import evaluate
    from continuous.policies import list_policies, load_policy
    from continuous.select import FRESH_STREAM, read_selection

    sel = read_selection(run_dir)
    if sel is None:
        raise SystemExit(f"{run_dir}: no selection.json (run smorl continuous select first)")
    entry = next(e for e in list_policies(run_dir) if e["name"] == sel["selected"]["snapshot"])
    chosen, _ = evaluate(run_dir, episodes=episodes, actor=sel["selected"]["actor"],
                         policy_tensors=load_policy(run_dir, entry), stream=FRESH_STREAM)
    final, _ = evaluate(run_dir, episodes=episodes, actor="averaged", stream=FRESH_STREAM)
    return {"run": str(run_dir), "threshold": sel["threshold"], "feasible": sel["feasible"],
            "selected": {"step": sel["selected"]["step"], "actor": sel["selected"]["actor"],
                         "select_cost_ucb": sel["selected"]["cost_ucb"],
                         **{k: chosen[k] for k in ("task_return", "task_return_ci", "cost",
                                                   "cost_ci")}},
            "final": {"step": final["step"], "actor": final["actor"],
                      **{k: final[k] for k in ("task_return", "task_return_ci", "cost",
                                               "cost_ci")}}}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    rows = [measure(r, args.episodes) for r in args.runs]

    def cell(m):
        lo, hi = m["cost_ci"]
        rlo, rhi = m["task_return_ci"]
        return (f"{m['task_return']:.0f} [{rlo:.0f}, {rhi:.0f}] | {m['cost']:.2f} "
                f"[{lo:.2f}, {hi:.2f}]")

    print("| run | selected (step, actor) | selected: return | cost | final: return | cost |")
    print("|---|---|---|---|---|---|")
    n_sel = n_fin = 0
    for r in rows:
        b = r["threshold"]
        n_sel += r["selected"]["cost"] <= b
        n_fin += r["final"]["cost"] <= b
        print(f"| {Path(r['run']).name} | {r['selected']['step']:,}, {r['selected']['actor']}"
              f"{'' if r['feasible'] else ' (no candidate within b)'} | {cell(r['selected'])} | "
              f"{cell(r['final'])} |")
    print(f"\ncost ≤ b on {args.episodes} fresh episodes: selected {n_sel} of {len(rows)}, "
          f"final {n_fin} of {len(rows)}")
    if args.json:
        from smorl.io import write_json

        write_json(args.json, rows)


if __name__ == "__main__":
    main()
