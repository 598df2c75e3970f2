"""``smorl tabular learn`` — the paper's Algorithm 1 with tables, checked against the exact answer.

JSON (docs/formats.md): the keys of ``smorl tabular meta`` — ``backup, z[nz][d], omega[S][nz],
lambda[m], values[d], costs[m], entropy[S], residual`` — for the *learned* meta-policy,
plus ``history`` (one row per logged round: ``step, stage, lambda, cost, entropy, tv``).
Here ``values``/``costs`` are the exact evaluation of the learned ``ω`` over the low-level
policies in force in Stage 3, ``entropy[s]`` is ``H(ω(·|s))`` and ``residual`` the largest
TV distance (over visited decision states) between the actor and the Boltzmann policy of
its own critic. Also: ``status, alpha, K, seed, low_level, thresholds, reward_names,
sampled_costs, decision_visits, config`` and ``exact`` (``lambda, costs, omega_tv_visits,
omega_tv_occupancy, tv_max, entropy``) from :func:`tabular.exact.meta.solve_meta` on the
canonical options unless ``--no-exact``; with a learned low level also
``exact_on_learned_options`` (the same numbers against the exact meta-policy over the
greedy options of the learned table, which differ from the canonical ones where the
canonical option splits ties uniformly). Exit 3 when the exact solver finds no λ that
reaches ``b`` (the JSON then has ``"status": "infeasible"`` and ``min_cost``); learning
still runs and is reported.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smorl.config import add_config_arguments, config_overrides, override
from smorl.errors import EXIT_INFEASIBLE
from smorl.io import write_json
from tabular.cli.common import add_cmdp_argument, add_z_arguments, load, load_z, positive_float

#: LearnConfig fields with their own (required) flags.
_EXPLICIT = ("K", "alpha")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from tabular.learn.algorithm import LearnConfig

    add_cmdp_argument(p)
    p.add_argument("--K", type=int, required=True,
                   help="steps per option (the meta-policy decides every K steps)")
    p.add_argument("--alpha", type=positive_float("--alpha"), required=True,
                   help="entropy temperature α > 0 of the meta-policy")
    add_z_arguments(p)
    p.add_argument("--seed", type=int, required=True, help="seed of the one np.random.Generator")
    p.add_argument("--no-exact", action="store_true",
                   help="skip the exact solve (no λ*, no TV in history or JSON)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png",
                   help="learning curves: λ vs λ*, cost vs b, entropy, TV to the exact ω*")
    group = p.add_argument_group("config fields (tabular.learn.algorithm.LearnConfig; "
                                 "docs/config.md)")
    add_config_arguments(group, LearnConfig, LearnConfig(), skip=_EXPLICIT,
                         shown={"pid.k_i": "1/min b (a cost error of b moves λ by 1)"})


def build_config(args: argparse.Namespace, cmdp):
    """The run's :class:`~tabular.learn.algorithm.LearnConfig` on ``cmdp`` (validated)."""
    from tabular.learn.algorithm import LearnConfig

    updates = config_overrides(args, LearnConfig, skip=_EXPLICIT)
    if "pid.k_i" not in updates:  # the default depends on the file's thresholds
        b = cmdp.thresholds
        updates["pid.k_i"] = repr(1.0 / max(float(b.min()), 1e-3) if cmdp.m else 0.0)
    cfg = override(LearnConfig(K=args.K, alpha=args.alpha), updates)
    return cfg.resolve(cmdp)


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    Z = load_z(args, cmdp.d)
    from tabular.learn.algorithm import cross_check, learn

    cfg = build_config(args, cmdp)
    if cfg.pid.thresholds:  # --pid.thresholds replaces the file's b everywhere
        cmdp = cmdp.with_thresholds(np.asarray(cfg.pid.thresholds, float))
    b = cmdp.thresholds
    exact = None
    if not args.no_exact:
        from tabular.exact.meta import solve_meta

        exact = solve_meta(cmdp, Z, cfg.K, cfg.alpha, backup=cfg.backup)
    ref = exact.omega if exact is not None and exact.status == "optimal" else None
    own_ref: dict = {}

    def reference_for_options(policies: np.ndarray) -> np.ndarray | None:
        """Exact ω* over the frozen learned options (for the Stage-3 TV in history)."""
        from tabular.exact.meta import solve_meta
        from tabular.learn.algorithm import models_for_policies

        mods = models_for_policies(cmdp, Z, cfg.K, policies)
        own = solve_meta(cmdp, Z, cfg.K, cfg.alpha, backup=cfg.backup, models=mods)
        own_ref.update(models=mods, solution=own)
        return own.omega if own.status == "optimal" else None

    from tqdm import tqdm

    total = sum(cfg.stage_rounds()) * cfg.n_envs * cfg.horizon
    with tqdm(total=total, unit="step", unit_scale=True, desc="smorl tabular learn",
              disable=True if args.no_progress else None, file=sys.stderr) as bar:
        res = learn(cmdp, Z, cfg, np.random.default_rng(args.seed), reference_omega=ref,
                    progress=bar.update,
                    reference_for_options=reference_for_options if exact is not None else None)

    from smorl.boltzmann import entropy

    status = exact.status if exact is not None else "learned"
    out: dict = {"status": status, "backup": cfg.backup, "alpha": cfg.alpha, "K": cfg.K,
                 "seed": args.seed, "low_level": cfg.low_level, "z": Z, "omega": res.omega,
                 "lambda": res.lam}
    if exact is not None:
        cc = cross_check(cmdp, res, exact)
        values, costs = cc.values, cc.costs
        occ = exact.decision_occupancy(cmdp, _models(cmdp, Z, cfg.K))
        out["exact"] = {
            "status": exact.status, "lambda": exact.lam, "costs": exact.costs,
            "omega_tv_visits": cc.tv_visits, "omega_tv_occupancy": cc.tv_occupancy,
            "tv_max": cc.tv_max, "entropy": float(np.dot(occ, exact.entropy) / occ.sum()),
        }
        if exact.min_cost is not None:
            out["min_cost"] = exact.min_cost
        if cfg.low_level == "learned" and own_ref:
            mods, own = own_ref["models"], own_ref["solution"]
            if own.status == "optimal":
                cc2 = cross_check(cmdp, res, own, exact_models=mods)
                out["exact_on_learned_options"] = {
                    "lambda": own.lam, "costs": own.costs, "omega_tv_visits": cc2.tv_visits,
                    "omega_tv_occupancy": cc2.tv_occupancy, "tv_max": cc2.tv_max}
    else:
        from tabular.exact.meta import evaluate_meta
        from tabular.learn.algorithm import models_for_policies, omega_per_option

        mods = models_for_policies(cmdp, Z, cfg.K, res.option_policies)
        V, _ = evaluate_meta(mods, omega_per_option(res.omega, mods.option_of_z, mods.n_options))
        values = cmdp.mu @ V
        costs = -values[cmdp.cost_dims]
    tail = res.stage3_costs[-max(1, len(res.stage3_costs) // 4):]
    out.update(
        values=values, costs=costs, entropy=entropy(res.omega, axis=1),
        residual=res.residual(cmdp), thresholds=b, reward_names=list(cmdp.reward_names),
        sampled_costs=tail.mean(axis=0) if len(tail) else np.zeros(cmdp.m),
        decision_visits=res.decision_visits, config=cfg.to_dict(), history=res.history,
    )
    if args.plot:
        from tabular.plots.learn import plot_learning_curves

        ent_exact = out["exact"]["entropy"] if exact is not None else None
        own = own_ref.get("solution")
        plot_learning_curves(
            res.history, args.plot,
            lam_exact=exact.lam if exact is not None else None, thresholds=b,
            entropy_exact=ent_exact,
            lam_exact_own=own.lam if own is not None and own.status == "optimal" else None,
            title=f"Algorithm 1 with tables ({cfg.backup} backup, {cfg.low_level} low level, "
                  f"K={cfg.K}, α={cfg.alpha:g}) vs exact",
        )
    write_json(args.json, out)
    msg = (f"learned ({cfg.backup}, {cfg.low_level} low level, seed {args.seed}): "
           f"λ = {np.round(res.lam, 4).tolist()}, cost {np.round(costs, 5).tolist()} "
           f"(b = {b.tolist()}), task {cmdp.w_task @ values:.5g}")
    if exact is not None:
        msg += (f"; exact λ* = {np.round(exact.lam, 4).tolist()}, "
                f"TV(ω, ω*) = {out['exact']['omega_tv_visits']:.4f} (visit-weighted)")
    print(msg, file=sys.stderr)
    if status == "infeasible":
        print(f"infeasible: the least cost of any switching policy over these options is "
              f"{exact.min_cost.tolist()} > b = {b.tolist()}", file=sys.stderr)
        return EXIT_INFEASIBLE
    return 0


def _models(cmdp, Z, K):
    from tabular.exact.options import option_models

    return option_models(cmdp, Z, K)
