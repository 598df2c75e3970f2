"""The deep cross-check (issue 4, item 4): the continuous meta-policy on a gridworld.

The torch meta-policy of :mod:`continuous.meta_policy` (a squashed Gaussian on
``[0, 1]^d``, twin vector critics, the *paper* backup) is trained through
:class:`continuous.option_env.OptionEnv` on :class:`tabular.gym_env.TabularCMDPEnv`, with
the exact options frozen (the Stage 3 setting) and ``λ`` held at the exact ``λ*``.

Options for a continuous ``z``. The cube is cut into ``N^d`` equal cells of side ``1/N``
(``j = min(⌊z N⌋, N − 1)`` per dimension, C order); ``z`` runs the canonical option
``π_{z_j}`` of the cell's grid point ``z_j = j/(N − 1)`` (:func:`smorl.zgrid.product_grid`
``(N, d)``). The low level is then piecewise constant in ``z``, and a continuous
meta-policy ``ω`` acts on the option SMDP through its cell probabilities
``ω_N(j|s) = ω(cell j|s)``.

What is compared (MATH.md §6, entropy correction). For a density ``ω`` the soft objective
is ``F(ω) = μ·Σ_n γ^{Kn} E[J_λ(s_n, z_n) + α H(ω(·|s_n))]`` with the differential entropy
``H``. Within a cell every ``z`` has the same option, so ``H(ω) ≤ H(ω_N) + log Δ``
(``Δ = N^{−d}``), with equality when ``ω`` is uniform inside each cell. Hence the
continuous soft optimum over these options is exactly the grid's soft optimum plus the
constant correction ``α log Δ`` per decision::

    F* = μ·V_λ^{grid} + α log Δ · μ·Σ_n γ^{Kn} 1 = μ·V_λ^{grid} + α log Δ / (1 − γ^K)

(the constant ``λ·b`` of Eq. 3 is left out of both). The learned policy's ``F`` is
evaluated exactly on the option SMDP from its cell probabilities (Monte Carlo over
``z``, ``n_mc`` samples per state), with ``H`` estimated as the mean of ``−log ω(z|s)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smorl.conventions import lagrangian_weights
from smorl.zgrid import product_grid, product_grid_cell_volume
from tabular.model import TabularCMDP


def cell_index(z: np.ndarray, n: int) -> np.ndarray:
    """C-order index of the cell of side ``1/n`` containing each row of ``z`` ``(…, d)``."""
    j = np.minimum(np.floor(np.asarray(z, float) * n).astype(int), n - 1)
    j = np.maximum(j, 0)
    return np.ravel_multi_index(tuple(np.moveaxis(j, -1, 0)), (n,) * j.shape[-1])


@dataclass(frozen=True)
class DeepCheck:
    """Learned (continuous) vs exact (fine grid + entropy correction).

    Attributes:
        objective, objective_exact: soft objective ``F`` of the learned ω and the optimum
            ``F*`` (both without the constant ``λ·b``).
        objective_paper: ``F`` of the exact *paper* fixed point on the grid (+ correction
            for its grid entropy) — the target of the paper backup the learner uses.
        costs, costs_exact: ``C(ω)`` and ``C(ω*_λ)``; thresholds ``b``.
        task, task_exact: ``w_task·V``.
        entropy, entropy_exact: occupancy-weighted differential entropy (learned: the mean
            of ``−log ω``; exact: ``H_grid + log Δ``).
        lam: the fixed ``λ`` (the grid's soft ``λ*``).
        n_grid, log_cell_volume, updates.
    """

    objective: float
    objective_exact: float
    objective_paper: float
    costs: np.ndarray
    costs_exact: np.ndarray
    thresholds: np.ndarray
    task: float
    task_exact: float
    entropy: float
    entropy_exact: float
    lam: np.ndarray
    n_grid: int
    log_cell_volume: float
    updates: int

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _occupancy(models, omega_u: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Discounted decision-state occupancy ``Σ_n γ^{Kn} Pr(s_{Kn} = s)`` of ``ω``."""
    y, tot = mu.copy(), np.zeros_like(mu)
    for _ in range(100_000):
        tot += y
        y = models.discount * models.apply_PK_T(omega_u * y[None, :])
        if y.sum() < 1e-13 * tot.sum():
            break
    return tot


def soft_objective(cmdp: TabularCMDP, models, omega_u: np.ndarray, lam: np.ndarray,
                   ent: np.ndarray, alpha: float) -> tuple[float, np.ndarray, float]:
    """``(F, values (d,), occupancy-weighted entropy)`` of a meta-policy on the option SMDP.

    ``omega_u`` ``(U, S)`` option probabilities, ``ent`` ``(S,)`` per-state entropies.
    """
    from tabular.meta import evaluate_meta

    V, _ = evaluate_meta(models, omega_u)
    values = cmdp.mu @ V
    occ = _occupancy(models, omega_u, cmdp.mu)
    w = lagrangian_weights(cmdp.w_task, cmdp.cost_dims, lam)
    F = float(values @ w + alpha * occ @ ent)
    return F, values, float(occ @ ent / occ.sum())


def run_deep_check(cmdp: TabularCMDP, K: int, alpha: float, n_grid: int = 4,
                   decisions: int = 20_000, horizon: int = 60, seed: int = 0,
                   hidden: tuple[int, ...] = (64, 64), n_mc: int = 2000,
                   lr: float = 1e-3, progress=None) -> DeepCheck:
    """Train the continuous meta-policy (module docstring) and compare it with the exact one.

    Args:
        cmdp: the CMDP (one constraint or more; ``λ`` fixed at the grid's soft ``λ*``).
        K, alpha: option length and temperature.
        n_grid: ``N``, cells per dimension of the fine grid.
        decisions: high-level decisions (one meta update each after a warm-up).
        horizon: episode length of the gridworld env (truncation).
        seed: seeds numpy and torch generators.
        n_mc: ``z`` samples per state for the cell probabilities and the entropy.
    """
    import torch

    from continuous.config import MetaConfig
    from continuous.meta_policy import MetaBatch, make_meta, meta_update, sample
    from continuous.option_env import OptionEnv
    from tabular.gym_env import TabularCMDPEnv
    from tabular.learn import omega_per_option
    from tabular.meta import solve_meta
    from tabular.options import option_models

    d, S = cmdp.d, cmdp.S
    Zf = product_grid(n_grid, d)
    models = option_models(cmdp, Zf, K)
    log_delta = float(np.log(product_grid_cell_volume(n_grid, d)))
    exact = solve_meta(cmdp, Zf, K, alpha, backup="soft", models=models)
    lam = np.asarray(exact.lam, float)
    paper = solve_meta(cmdp, Zf, K, alpha, backup="paper", lam=lam, models=models)

    rng = np.random.default_rng(seed)
    policies = models.policies[models.option_of_z]  # (N^d, S, A)

    def low_level(obs, z):
        s = int(np.argmax(obs))
        p = policies[cell_index(z, n_grid), s]
        return int(rng.choice(cmdp.A, p=p))

    env = OptionEnv(TabularCMDPEnv(cmdp, horizon), low_level, K, cmdp.gamma, d)
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    cfg = MetaConfig(hidden=hidden, actor_lr=lr, critic_lr=lr, alpha=alpha, K=K,
                     batch_size=256, learning_starts=1000, w_task=tuple(cmdp.w_task))
    state = make_meta(S, d, cfg, gen)
    w_task = torch.tensor(cmdp.w_task, dtype=torch.float32)
    lam_t = torch.tensor(lam, dtype=torch.float32)
    b_t = torch.tensor(cmdp.thresholds, dtype=torch.float32)
    cost_dims = [int(k) for k in cmdp.cost_dims]
    cap = decisions
    buf = {"obs": np.zeros((cap, S), np.float32), "z": np.zeros((cap, d), np.float32),
           "ret": np.zeros((cap, d), np.float32), "steps": np.zeros(cap, np.float32),
           "term": np.zeros(cap, np.float32), "next": np.zeros((cap, S), np.float32)}
    obs, _ = env.reset(seed=seed)
    for i in range(decisions):
        with torch.no_grad():
            z, _ = sample(state, torch.as_tensor(obs[None]), cfg, gen)
        z = z.numpy()[0].astype(np.float64)
        obs2, ret, term, trunc, info = env.step(z)
        buf["obs"][i], buf["z"][i], buf["ret"][i] = obs, z, ret
        buf["steps"][i], buf["term"][i], buf["next"][i] = info["steps"], float(term), obs2
        n = i + 1
        obs = obs2
        if term or trunc:
            obs, _ = env.reset()
        if n >= cfg.learning_starts:
            idx = rng.integers(0, n, size=cfg.batch_size)
            batch = MetaBatch(*(torch.as_tensor(buf[k][idx])
                                for k in ("obs", "z", "ret", "steps", "term", "next")))
            meta_update(state, batch, cfg, cmdp.gamma, w_task, cost_dims, lam_t, b_t, gen)
        if progress is not None:
            progress(1)

    # cell probabilities and differential entropy of the learned ω, per state
    eye = torch.eye(S)
    omega_cells = np.zeros((S, len(Zf)))
    ent = np.zeros(S)
    with torch.no_grad():
        for s in range(S):
            zs, logp = sample(state, eye[s].expand(n_mc, S), cfg, gen)
            omega_cells[s] = np.bincount(cell_index(zs.numpy(), n_grid),
                                         minlength=len(Zf)) / n_mc
            ent[s] = float(-logp.mean())
    F, values, H = soft_objective(cmdp, models,
                                  omega_per_option(omega_cells, models.option_of_z,
                                                   models.n_options), lam, ent, alpha)
    ent_exact = exact.entropy + log_delta
    F_star, values_star, H_star = soft_objective(
        cmdp, models, omega_per_option(exact.omega, models.option_of_z, models.n_options),
        lam, ent_exact, alpha)
    F_paper, _, _ = soft_objective(
        cmdp, models, omega_per_option(paper.omega, models.option_of_z, models.n_options),
        lam, paper.entropy + log_delta, alpha)
    return DeepCheck(
        objective=F, objective_exact=F_star, objective_paper=F_paper,
        costs=-values[cmdp.cost_dims], costs_exact=-values_star[cmdp.cost_dims],
        thresholds=cmdp.thresholds.copy(), task=float(cmdp.w_task @ values),
        task_exact=float(cmdp.w_task @ values_star), entropy=H, entropy_exact=H_star,
        lam=lam, n_grid=n_grid, log_cell_volume=log_delta, updates=state.n_updates,
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m tabular.learn_deep F.npz --K k --alpha a [--grid N] --json OUT``."""
    import argparse
    import sys

    from smorl.io import write_json
    from tabular.model import load_cmdp

    p = argparse.ArgumentParser(prog="python -m tabular.learn_deep", description=__doc__.split(
        "\n")[0])
    p.add_argument("cmdp", metavar="F.npz")
    p.add_argument("--K", type=int, required=True, help="steps per option")
    p.add_argument("--alpha", type=float, required=True, help="entropy temperature α")
    p.add_argument("--grid", type=int, default=3, help="cells per dimension N (default 3)")
    p.add_argument("--decisions", type=int, default=10_000, help="high-level decisions")
    p.add_argument("--horizon", type=int, default=60, help="episode length (truncation)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--json", required=True, metavar="OUT")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    res = run_deep_check(load_cmdp(args.cmdp), args.K, args.alpha, n_grid=args.grid,
                         decisions=args.decisions, horizon=args.horizon, seed=args.seed)
    write_json(args.json, res.to_dict())
    print(f"continuous meta-policy: F = {res.objective:.5g} vs exact {res.objective_exact:.5g} "
          f"(paper fixed point {res.objective_paper:.5g}); cost {res.costs.tolist()} vs exact "
          f"{res.costs_exact.tolist()} (b = {res.thresholds.tolist()}); entropy {res.entropy:.4g}"
          f" vs {res.entropy_exact:.4g} nats", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
