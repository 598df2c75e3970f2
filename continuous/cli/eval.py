"""``smorl continuous eval DIR``: evaluate the latest checkpoint of a run.

Writes ``--json OUT`` with ``task_return``, ``cost``, ``entropy`` (means over episodes)
and ``per_episode`` lists of each, and the meta-policy's ``z`` samples with their states
to ``OUT``'s name with ``_z.npz`` (keys ``obs, z, log_prob, mu, log_std, episode, t``)
for the Figure 4 analysis.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="run directory (from smorl continuous train)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to run (default 10)")
    parser.add_argument("--json", required=True, metavar="OUT", help="summary JSON to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--actor", default="averaged", choices=("averaged", "online"),
                        help="meta-policy to run: the averaged actor where the run keeps one "
                             "(meta.actor_avg; else the last iterate), or the last iterate "
                             "(default averaged)")
    parser.add_argument("--policy", default="selected", choices=("selected", "latest"),
                        help="selected: the policy `smorl continuous select` chose (its actor; "
                             "the run's newest checkpoint if it has no selection.json); latest: "
                             "the newest checkpoint with --actor (default selected)")
    parser.add_argument("--z-out", default=None, metavar="NPZ",
                        help="where to save the z samples (default: OUT with _z.npz)")


def z_samples_path(json_out: str | Path) -> Path:
    p = Path(json_out)
    return p.with_name(p.stem + "_z.npz")


def run(args: argparse.Namespace) -> int:
    from continuous.evaluate import evaluate
    from smorl.io import save_npz, write_json

    tensors, actor, sel = None, args.actor, None
    if args.policy == "selected":
        from continuous.select import selected_policy

        tensors, sel_actor, sel = selected_policy(args.dir, args.device)
        actor = sel_actor or actor
    chosen = None if sel is None else sel["selected"]
    summary, arrays = evaluate(args.dir, episodes=args.episodes, seed=args.seed,
                               device=args.device, actor=actor, policy_tensors=tensors)
    summary["policy"] = "latest" if chosen is None else "selected"
    if chosen is not None:
        summary.update(step=chosen["step"], selected=chosen, feasible=sel["feasible"])
    zpath = Path(args.z_out) if args.z_out else z_samples_path(args.json)
    save_npz(zpath, **arrays)
    summary["z_samples"] = str(zpath)
    write_json(args.json, summary)
    print(f"task_return {summary['task_return']:.2f}  cost {summary['cost']:.2f}  "
          f"entropy {summary['entropy']:.3f}  ({args.episodes} episodes, "
          f"{summary['actor']} actor)", file=sys.stderr)
    return 0
