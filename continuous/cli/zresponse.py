"""``smorl continuous zresponse``: how a trained low level's cost and return move with z.

The library part lives in :mod:`continuous.zresponse`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from continuous.zresponse import (
    critic_sweeps,
    plot_z_response,
    z_response,
)
from smorl.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a hierarchical training run")
    parser.add_argument("--levels", type=int, default=5,
                        help="points per axis sweep (default 5)")
    parser.add_argument("--zgrid", type=int, default=3,
                        help="product grid linspace(0,1,N)^d (default 3; 0 = sweeps only)")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per z (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--critic", action="store_true",
                        help="also sweep the meta-policy critic's J_λ and channel values")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="writes DIR/z_response.json and DIR/z_response.png")


def run(args: argparse.Namespace) -> int:
    from smorl.io import write_json

    if args.levels < 2:
        raise InputError(f"must be >= 2, got {args.levels}", "--levels", "argument")
    if args.zgrid == 1 or args.zgrid < 0:
        raise InputError(f"must be 0 or >= 2, got {args.zgrid}", "--zgrid", "argument")
    if args.episodes < 1:
        raise InputError(f"must be >= 1, got {args.episodes}", "--episodes", "argument")
    res = z_response(args.run_dir, args.levels, args.zgrid, args.episodes, args.seed,
                     args.device)
    if args.critic:
        res["critic_sweeps"] = critic_sweeps(args.run_dir, args.levels, device=args.device)
    out = Path(args.out)
    write_json(out / "z_response.json", res)
    plot_z_response(res, out / "z_response.png")
    s = res["summary"]
    frac = s["feasible_return_fraction"]
    feas = "none" if frac is None else f"{s['best_feasible_return']:.1f} ({frac:.2f} of it)"
    grid = (f", grid means ×{s['grid_cost_ratio']:.2f}" if "grid_cost_ratio" in s else "")
    if args.critic:
        ss, k = res["critic_sweeps"]["same_state"], res["cost_dim"]
        probe = ("no probes in the replay" if ss["probes"] is None else
                 f"probed options {-ss['probes'][k][k]:.4f} ± {ss['probes_se'][k][k]:.4f} "
                 f"({ss['probe_states']} states)")
        print(f"cost per decision from z_cost = 0 to 1 at the same states: critic "
              f"{-ss['critic'][k][k]:+.4f}, {probe}", file=sys.stderr)
    print(f"cost {s['cost_at_zcost_0']:.2f} at z_cost = 0 vs {s['cost_at_zcost_1']:.2f} at 1 "
          f"(×{s['cost_ratio']:.2f}{grid}); best return {s['best_return']:.1f}, best with cost ≤ b "
          f"{feas}; wrote {out / 'z_response.json'}, {out / 'z_response.png'}", file=sys.stderr)
    return 0
