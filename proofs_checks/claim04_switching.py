"""Claim 4 (the paper's motivation, §1): switching breaks stationary feasibility — and
the converse.

(a) **Switching violates.** Two canonical options ``π_z1``, ``π_z2`` (docs/math.md §4) that are
    each feasible (``C ≤ b``), and a state-dependent switch between them
    (``z(s) ∈ {z1, z2}`` re-chosen at each decision: every step, ``K = 1``, and every
    ``K = 5`` steps as in the paper) whose cost exceeds ``b``.
(b) **Switching rescues.** A grid ``Z`` of options and a threshold ``b`` where every
    fixed ``z`` is infeasible or has lower task return than a feasible switching
    meta-policy over the same options.

Both are found by a seeded search over small Garnet CMDPs (``S = 5``, ``A = 3``,
``d = 3`` = task, secondary objective, cost; 4 random ``z ∈ [0, 1]^3``): every
deterministic switching pattern ``σ : S → options`` (the option chosen at a decision
state) is evaluated on the option SMDP (dense solve; docs/math.md §5),
and the instance with the largest relative effect is kept. The threshold is placed
halfway into the gap, so every inequality of the witness holds with a margin. The
witness is then **verified exactly**: the instance is saved (``TabularCMDP.save``; extras
``option_z``, ``option_policies``, ``switch_pattern``, ``option_K``), reloaded with
:func:`tabular.model.load_cmdp`, the options are recomputed by
:func:`tabular.exact.planning.canonical_option` and compared with the saved ones, and every
cost/return of the witness is evaluated in exact rational arithmetic (option models and
the SMDP solve over the rationals, :func:`proofs_checks._exact.exact_switching_return`)
and compared with ``b``. For (b) the best switching
meta-policy of the option SMDP (occupancy LP, stochastic allowed) is reported too.
"""

from __future__ import annotations

import itertools
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np

from proofs_checks._exact import exact_switching_return
from proofs_checks.base import PAPER, CheckResult
from smorl.reference import option_models as dense_option_models
from tabular.exact.lp import solve_cmdp
from tabular.exact.planning import canonical_option
from tabular.gridworld import garnet
from tabular.model import TabularCMDP, load_cmdp

#: (a) is accepted when the switch's cost exceeds the larger fixed cost by this fraction.
MIN_REL_VIOLATION = 0.05
#: (b) is accepted when the switch beats the best feasible fixed z by this fraction of
#: the options' largest |task return|, with feasibility margins of MARGIN_B·(cost range).
MIN_REL_IMPROVEMENT = 0.01
MARGIN_B = 0.02
#: saved options vs recomputed canonical options.
OPTION_TOL = 1e-12
S_SEARCH, A_SEARCH, NZ_SEARCH = 5, 3, 4
#: option lengths searched: every step, and the paper's K = 5.
K_VALUES = (1, 5)


def _instance(seed: int, i: int) -> tuple[TabularCMDP, np.ndarray, np.ndarray]:
    rng = np.random.default_rng([seed, i])
    c = garnet(S_SEARCH, A_SEARCH, d=3, n_costs=1, gamma=0.9, rng=rng)
    Z = rng.random((NZ_SEARCH, 3))
    zs, opts = [], []
    for z in Z:
        p = canonical_option(c, z)
        if not any(np.array_equal(p, q) for q in opts):
            zs.append(z)
            opts.append(p)
    return c, np.array(zs), np.array(opts)


def _patterns(U: int, S: int, allowed: tuple[int, ...] | None = None) -> np.ndarray:
    vals = range(U) if allowed is None else allowed
    return np.array(list(itertools.product(vals, repeat=S)), dtype=int)


def _models(c: TabularCMDP, opts: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray]:
    return dense_option_models(c.R, c.P_dense(), c.gamma, opts, K)


def _evaluate(c: TabularCMDP, models, pats: np.ndarray, K: int) -> np.ndarray:
    """``μ·V`` ``(n_patterns, d)`` of every switching pattern (batched SMDP solve)."""
    RK, PK = models
    S = c.S
    Rp = RK[pats, np.arange(S)[None, :]]  # (n, S, d)
    Pp = PK[pats, np.arange(S)[None, :]]  # (n, S, S)
    V = np.linalg.solve(np.eye(S)[None] - c.gamma**K * Pp, Rp)
    return np.einsum("s,nsd->nd", c.mu, V)


def _constant(U: int, S: int) -> np.ndarray:
    return np.repeat(np.arange(U)[:, None], S, axis=1)


def _search_violation(seed: int, n: int, K: int):
    best = None
    for i in range(n):
        c, zs, opts = _instance(seed, i)
        U = len(opts)
        if U < 2:
            continue
        models = _models(c, opts, K)
        cost_fixed = -_evaluate(c, models, _constant(U, c.S), K)[:, 2]
        for a, b in itertools.combinations(range(U), 2):
            pats = _patterns(U, c.S, (a, b))
            cost = -_evaluate(c, models, pats, K)[:, 2]
            k = int(np.argmax(cost))
            top = max(cost_fixed[a], cost_fixed[b])
            rel = (cost[k] - top) / top
            if best is None or rel > best[0]:
                best = (rel, i, c, zs, opts, (a, b), pats[k], cost_fixed[[a, b]], cost[k])
    return best


def _search_rescue(seed: int, n: int, K: int):
    best = None
    for i in range(n):
        c, zs, opts = _instance(seed, i)
        U = len(opts)
        if U < 2:
            continue
        models = _models(c, opts, K)
        fixed = _evaluate(c, models, _constant(U, c.S), K)
        cf, jf = -fixed[:, 2], fixed[:, 0]
        dc, dj = np.ptp(cf), np.max(np.abs(jf))
        if dc <= 0 or dj <= 0:
            continue
        pats = _patterns(U, c.S)
        vals = _evaluate(c, models, pats, K)
        for k in range(len(pats)):
            if len(set(pats[k].tolist())) < 2:
                continue
            b = -vals[k, 2] + MARGIN_B * dc
            feas = cf <= b
            if not feas.any() or np.min(cf[~feas], initial=np.inf) < b + MARGIN_B * dc:
                continue
            rel = (vals[k, 0] - jf[feas].max()) / dj
            if best is None or rel > best[0]:
                best = (rel, i, c, zs, opts, pats[k], b)
    return best


def _save(c: TabularCMDP, zs, opts, pattern, b: float, K: int, path: Path) -> TabularCMDP:
    inst = TabularCMDP.from_arrays(
        c.P,
        c.R,
        c.mu,
        c.gamma,
        c.cost_dims,
        [b],
        c.w_task,
        ("task", "secondary", "cost"),
        {
            "option_z": zs,
            "option_policies": opts,
            "switch_pattern": np.asarray(pattern),
            "option_K": np.array(K),
        },
    )
    inst.save(path, sparse=False)
    return inst


def _verify(path: Path) -> dict:
    """Reload, recompute the options, and evaluate the witness exactly."""
    c = load_cmdp(path)
    zs, opts = c.extras["option_z"], c.extras["option_policies"]
    pattern = c.extras["switch_pattern"].astype(int)
    K = int(c.extras["option_K"])
    recomputed = np.stack([canonical_option(c, z) for z in zs])
    opt_diff = float(np.max(np.abs(recomputed - opts)))
    P, R = c.P_dense(), c.R
    b = Fraction(float(c.thresholds[0]))
    fixed = [
        exact_switching_return(P, R, c.mu, c.gamma, opts, np.full(c.S, u), K, [0, 2])
        for u in range(len(opts))
    ]
    sw = exact_switching_return(P, R, c.mu, c.gamma, opts, pattern, K, [0, 2])
    return {
        "b": b,
        "K": K,
        "fixed_task": [f[0] for f in fixed],
        "fixed_cost": [-f[1] for f in fixed],
        "switch_task": sw[0],
        "switch_cost": -sw[1],
        "option_diff": opt_diff,
        "cmdp": c,
    }


def _part_a(seed: int, n: int, K: int, out: Path) -> tuple[bool, dict, str | None]:
    """(a) each option feasible, a switch between them violates."""
    va = _search_violation(seed, n, K)
    if va is None or va[0] < MIN_REL_VIOLATION:
        return (
            False,
            {"found": False, "best_rel_excess": None if va is None else float(va[0])},
            None,
        )
    rel, i, c, zs, opts, (a, b_), pat, cfix, csw = va
    b = float(max(cfix) + 0.5 * (csw - max(cfix)))
    path = out / f"claim04_switch_violates_K{K}_seed{seed}.npz"
    sel = np.array([a, b_])
    pattern = np.searchsorted(sel, pat)  # indices into the two saved options
    _save(c, zs[sel], opts[sel], pattern, b, K, path)
    ex = _verify(path)
    ok = (
        all(cf <= ex["b"] for cf in ex["fixed_cost"])
        and ex["switch_cost"] > ex["b"]
        and ex["option_diff"] <= OPTION_TOL
    )
    return (
        ok,
        {
            "K": K,
            "search_instance": i,
            "z1": zs[a],
            "z2": zs[b_],
            "threshold": b,
            "cost_z1": float(ex["fixed_cost"][0]),
            "cost_z2": float(ex["fixed_cost"][1]),
            "switch_pattern": pattern,
            "switch_cost": float(ex["switch_cost"]),
            "violation": float(ex["switch_cost"] - ex["b"]),
            "rel_excess_over_worse_option": float(rel),
            "exact_verified": bool(ok),
            "option_recompute_diff": ex["option_diff"],
        },
        str(path),
    )


def _part_b(seed: int, n: int, K: int, out: Path) -> tuple[bool, dict, str | None]:
    """(b) every fixed z infeasible or poor; a feasible switch beats them."""
    vb = _search_rescue(seed, n, K)
    if vb is None or vb[0] < MIN_REL_IMPROVEMENT:
        return False, {"found": False, "best_rel": None if vb is None else float(vb[0])}, None
    rel, i, c, zs, opts, pat, b = vb
    path = out / f"claim04_switch_beats_fixed_K{K}_seed{seed}.npz"
    inst = _save(c, zs, opts, pat, float(b), K, path)
    ex = _verify(path)
    feas = [cost <= ex["b"] for cost in ex["fixed_cost"]]
    best_fixed = max(t for t, f in zip(ex["fixed_task"], feas) if f)
    ok = (
        ex["switch_cost"] <= ex["b"]
        and ex["switch_task"] > best_fixed
        and ex["option_diff"] <= OPTION_TOL
    )
    # best stochastic switching meta-policy (the option SMDP's occupancy LP)
    RK, PK = _models(inst, opts, K)
    smdp = TabularCMDP.from_arrays(
        np.transpose(PK, (1, 0, 2)),
        np.transpose(RK, (1, 0, 2)),
        inst.mu,
        inst.gamma**K,
        inst.cost_dims,
        inst.thresholds,
        inst.w_task,
    )
    lp = solve_cmdp(smdp, method="highs-ds")
    return (
        ok,
        {
            "K": K,
            "search_instance": i,
            "threshold": float(b),
            "fixed": [
                {
                    "z": zs[u],
                    "task": float(ex["fixed_task"][u]),
                    "cost": float(ex["fixed_cost"][u]),
                    "feasible": bool(feas[u]),
                }
                for u in range(len(zs))
            ],
            "best_feasible_fixed_task": float(best_fixed),
            "switch_pattern": pat,
            "switch_task": float(ex["switch_task"]),
            "switch_cost": float(ex["switch_cost"]),
            "improvement": float(ex["switch_task"] - best_fixed),
            "rel_improvement": float(rel),
            "best_switching_lp_task": float(lp.objective) if lp.status == "optimal" else None,
            "exact_verified": bool(ok),
            "option_recompute_diff": ex["option_diff"],
        },
        str(path),
    )


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    n = 15 if quick else 40
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="smorl_c4_"))
    out.mkdir(parents=True, exist_ok=True)
    measured: dict = {"instances_searched": n}
    paths: list[str] = []
    sub: dict[str, bool] = {}
    notes = []
    for K in K_VALUES:
        ok_a, ma, pa = _part_a(seed, n, K, out)
        ok_b, mb, pb = _part_b(seed, n, K, out)
        paths += [p for p in (pa, pb) if p]
        key = "" if K == 1 else f"_K{K}"
        measured["a_switch_violates" + key] = ma
        measured["b_switch_beats_fixed" + key] = mb
        sub[f"K={K}: switch violates"] = bool(ok_a)
        sub[f"K={K}: switch beats fixed"] = bool(ok_b)
        if ok_a:
            notes.append(
                f"K={K} (a) C(z1)={ma['cost_z1']:.3f}, C(z2)={ma['cost_z2']:.3f} ≤ b="
                f"{ma['threshold']:.3f} < C(switch)={ma['switch_cost']:.3f}"
            )
        else:
            notes.append(f"K={K} (a) no violating switch found")
        if ok_b:
            notes.append(
                f"K={K} (b) best feasible fixed task {mb['best_feasible_fixed_task']:.3f} < "
                f"switch {mb['switch_task']:.3f} (C={mb['switch_cost']:.3f} ≤ "
                f"b={mb['threshold']:.3f})"
            )
        else:
            notes.append(f"K={K} (b) no rescuing switch found")
    measured["sub_verdicts"] = sub
    passed = all(sub.values())
    return CheckResult(
        claim=4,
        title="switching breaks stationary feasibility (and the converse)",
        description=(
            f"seeded search over {n} Garnet CMDPs (S={S_SEARCH}, A={A_SEARCH}, d=3, γ=0.9, "
            f"{NZ_SEARCH} random z, canonical options, K in {list(K_VALUES)}, all deterministic "
            "switching patterns); witnesses saved, reloaded and verified in exact rational "
            "arithmetic."
        ),
        measured=measured,
        tolerance={
            "min_rel_violation": MIN_REL_VIOLATION,
            "min_rel_improvement": MIN_REL_IMPROVEMENT,
            "margin_b": MARGIN_B,
            "option_recompute": OPTION_TOL,
        },
        passed=bool(passed),
        kind=PAPER,
        instance_paths=tuple(paths),
        notes="; ".join(notes),
    )
