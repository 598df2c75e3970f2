"""Claim 11 (the paper's Q2, §4.2): entropy of ``ω_λ*`` is lower in constraint-critical
states (next to obstacles) than in open states, and mainly along the collision weight.

Instance: the corridor gridworld (:func:`tabular.gridworld.corridor`, defaults, seed 0:
``b`` on the discounted collision cost), the product grid ``Z = {0, ½, 1}^4`` over
``[goal, progress, energy, collision]``, options of ``K = 5`` steps (paper §3.3), soft
backup, ``α = 0.02 · goal_reward`` (the paper's ``α = 2`` for a goal reward of 100). The
exact meta-policy ``ω_λ*`` comes from :func:`tabular.exact.meta.solve_meta`.

* *Near* states: an obstacle cell is a 4-neighbour (a collision is one move away).
  *Open* states: no obstacle within Chebyshev distance 2. Only states the meta-policy
  visits count (decision occupancy ``> 1e-9·max``); group means are weighted by the
  discounted decision occupancy (unweighted means are reported too).
* *Along a weight*: the entropy of the marginal of ``ω(·|s)`` over ``z_k`` (3 values).
  "Mainly along the collision weight" = the drop ``H_k(open) − H_k(near)`` is positive
  and largest for ``k = collision``.

Verdict: ``H(near) < H(open)`` **and** the collision marginal has the largest positive
drop. Reported without a verdict: a second temperature (``5×``), fully reactive options
(``K = 1``), and the paper's proposed
mechanism (§3.1: the penalty ``λ ψ_c`` spreads ``J_λ`` across ``z`` in critical states):
the cost spread ``λ·std_z ψ_c(s, z)/α`` near vs open and its Spearman correlation with
the entropy over visited states.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from proofs_checks.base import PAPER, CheckResult
from smorl.boltzmann import entropy
from smorl.zgrid import product_grid
from tabular.exact.meta import solve_meta
from tabular.exact.options import option_models
from tabular.gridworld import corridor
from tabular.model import TabularCMDP

K_PAPER = 5
ALPHA_PER_GOAL = 0.02
VISITED_TOL = 1e-9


def _obstacle_masks(cmdp: TabularCMDP) -> tuple[np.ndarray, np.ndarray]:
    lay = cmdp.extras["layout"].astype(bool)
    xy = cmdp.extras["state_xy"].astype(int)
    W, L = lay.shape
    pad = np.zeros((W + 4, L + 4), dtype=bool)
    pad[2:-2, 2:-2] = lay
    x, y = xy[:, 0] + 2, xy[:, 1] + 2
    near = pad[y, x - 1] | pad[y, x + 1] | pad[y - 1, x] | pad[y + 1, x]
    close = np.zeros(len(xy), dtype=bool)
    for dx in range(-2, 3):
        for dy in range(-2, 3):
            close |= pad[y + dy, x + dx]
    return near, ~close


def _measure(cmdp: TabularCMDP, Z: np.ndarray, alpha: float, K: int = K_PAPER) -> dict:
    models = option_models(cmdp, Z, K)
    sol = solve_meta(cmdp, Z, K, alpha, models=models)
    occ = sol.decision_occupancy(cmdp, models)
    near, open_ = _obstacle_masks(cmdp)
    vis = occ > VISITED_TOL * occ.max()
    groups = {"near": near & vis, "open": open_ & vis}

    def wmean(h: np.ndarray, m: np.ndarray) -> float:
        return float(occ[m] @ h[m] / occ[m].sum())

    out = {
        "status": sol.status,
        "lambda_star": float(sol.lam[0]),
        "cost": float(sol.costs[0]),
        "threshold": float(cmdp.thresholds[0]),
        "task": float(cmdp.w_task @ sol.values),
        "n_near": int(groups["near"].sum()),
        "n_open": int(groups["open"].sum()),
        "n_options": int(models.n_options),
        "log_nz": float(np.log(len(Z))),
    }
    for g, m in groups.items():
        out[f"H_{g}"] = wmean(sol.entropy, m)
        out[f"H_{g}_unweighted"] = float(sol.entropy[m].mean())
    drops = {}
    for k, name in enumerate(cmdp.reward_names):
        vals = np.unique(Z[:, k])
        marg = np.stack([sol.omega[:, Z[:, k] == v].sum(axis=1) for v in vals], axis=1)
        hk = entropy(marg, axis=1)
        out[f"H_{name}_near"], out[f"H_{name}_open"] = (
            wmean(hk, groups["near"]),
            wmean(hk, groups["open"]),
        )
        drops[name] = out[f"H_{name}_open"] - out[f"H_{name}_near"]
    out["marginal_drop_open_minus_near"] = drops
    # the paper's mechanism (§3.1): entropy is low where λ·ψ_c differs much across z
    spread = float(sol.lam[0]) * np.std(-sol.psi[:, :, int(cmdp.cost_dims[0])], axis=1) / alpha
    out["cost_spread_near"], out["cost_spread_open"] = (
        wmean(spread, groups["near"]),
        wmean(spread, groups["open"]),
    )
    out["spearman_entropy_vs_cost_spread"] = float(
        spearmanr(sol.entropy[vis], spread[vis]).statistic
    )
    return out


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    cmdp = corridor(seed=seed)
    Z = product_grid(3, cmdp.d)
    coll = cmdp.reward_names[int(cmdp.cost_dims[0])]
    alpha = ALPHA_PER_GOAL * float(cmdp.extras["goal_reward"])
    main = _measure(cmdp, Z, alpha)
    drops = main["marginal_drop_open_minus_near"]
    lower = main["H_near"] < main["H_open"]
    along = drops[coll] > 0 and max(drops, key=drops.get) == coll
    measured = {
        "alpha": alpha,
        "K": K_PAPER,
        "sub_verdicts": {
            "entropy lower near obstacles": bool(lower),
            "drop largest along collision": bool(along),
        },
        **main,
    }
    if not quick:
        measured["alpha_x5"] = {"alpha": 5 * alpha, **_measure(cmdp, Z, 5 * alpha)}
        measured["K1"] = {"alpha": alpha, "K": 1, **_measure(cmdp, Z, alpha, K=1)}
    passed = lower and along
    x5 = measured.get("alpha_x5")
    return CheckResult(
        claim=11,
        title="Q2: entropy of ω_λ* lower next to obstacles, mainly along collision",
        description=(
            f"corridor (S={cmdp.S}, b={cmdp.thresholds[0]:g}), Z={{0,½,1}}^4 ({len(Z)} "
            f"points, {main['n_options']} distinct options), K={K_PAPER}, soft backup, "
            f"α={alpha:g}; {main['n_near']} visited near-obstacle states vs {main['n_open']} "
            "open ones; occupancy-weighted entropies over the grid and of each z_k marginal."
        ),
        measured=measured,
        tolerance={"visited": VISITED_TOL},
        passed=bool(passed),
        kind=PAPER,
        notes=(
            f"α={alpha:g}: H near {main['H_near']:.3f} vs open {main['H_open']:.3f}; marginal "
            f"drops open−near "
            + ", ".join(f"{k} {v:+.3f}" for k, v in drops.items())
            + f"; cost spread near {main['cost_spread_near']:.2f} vs open "
            f"{main['cost_spread_open']:.2f}, Spearman(H, spread) "
            f"{main['spearman_entropy_vs_cost_spread']:+.2f}"
            + (
                ""
                if x5 is None
                else f"; α={5 * alpha:g}: H near {x5['H_near']:.3f} vs open "
                f"{x5['H_open']:.3f}, collision drop "
                f"{x5['marginal_drop_open_minus_near'][coll]:+.3f}; K=1: H near "
                f"{measured['K1']['H_near']:.3f} vs open {measured['K1']['H_open']:.3f}, drops "
                + ", ".join(
                    f"{k} {v:+.3f}"
                    for k, v in measured["K1"]["marginal_drop_open_minus_near"].items()
                )
            )
        ),
    )
