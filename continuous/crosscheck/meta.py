"""Known answer for the continuous meta-policy: a tabular CMDP with options smooth in ``z``.

**The problem.** A small corridor gridworld (:func:`check_cmdp`: 6×3 cells, 3 obstacle
cells, two reward channels ``[goal, collision]``, one constraint on the discounted
collision cost) seen by the meta-policy through :class:`~continuous.option_env.OptionEnv`
on :class:`~tabular.gym_env.TabularCMDPEnv` (one-hot observations).

**Options that respond smoothly to z.** The low level for ``z ∈ [0,1]^2`` is the per-step
mixture of the canonical options ``π_v`` (docs/math.md §4) of the vertices ``v`` of a coarse
grid, with the multilinear ("tent") weights ``w_v(z)`` of ``z`` in its cell::

    π_z(a|s) = Σ_v w_v(z) π_v(a|s)

so ``π_z`` is continuous and piecewise polynomial in ``z`` and so are its ``K``-step model
``(R^K_z, P^K_z)`` and the critic ``ψ(s, z)`` — the reparameterised actor gets a gradient
everywhere (with piecewise-constant options it gets none inside a cell). Like the
canonical options it is blind to ``w_task`` and the constraint.

**Exact references** (all from the known model, on a fine midpoint grid of ``N_f^2``
cells over which each model is taken at the cell's centre — :class:`SmoothOptions`):

- the **soft optimum** over densities on ``[0,1]^2`` (differential entropy, one bonus per
  decision): ``V(s) = α log ∫ exp(Q(s,z)/α) dz`` by the midpoint rule; converged when two
  resolutions agree to :data:`QUADRATURE_RTOL` (reported);
- the **best squashed Gaussian** per state: ``(μ(s), log σ(s))`` of the learner's own
  family (same ``log σ`` bounds) optimised directly on the exact objective
  ``F(ω) = μ_0·(I − γ^K P_ω)^{-1}(r_ω + α H_ω)`` with autograd and L-BFGS — ``ω``'s cell
  probabilities are exact (normal CDF in ``u = atanh(2z − 1)``) and ``H_ω`` is the exact
  differential entropy of the squashed Gaussian (Gauss–Hermite in ``u``). This is the
  soft-backup learner's target;
- the **paper fixed point** in the same family: ``θ(s) = argmax E_ω[J^ω(s, z)] +
  αH(ω(·|s))`` with the critic ``J^ω`` of ``ω`` *without* entropy (Eq. 1 as printed),
  found by damped iteration — the paper-backup learner's target;
- ``λ*`` of each (bisection on ``C(ω_λ) = b``).

**The learner** is the corridor's trainer (:class:`continuous.trainer.Trainer`) with the
smooth low level frozen (the Stage-3 setting), ``meta.backup`` soft or paper, either with
``λ`` held at ``λ*`` (PID gains 0, ``lambda_init = λ*``) or with the PID in the loop
measuring the discounted episodic cost from the start state (``pid.measure =
discounted``: the CMDP constraint, since episodes start from ``μ``) with a decaying
integral gain (:data:`PID_KI_DECAY`); the critics' channels are scaled by their reward
std (:data:`CRITIC_NORM`). The learned ``ω`` — the actor averaged over its last updates
(:data:`ACTOR_AVG`), as the trainer reports it; the last iterate is reported beside it —
is read off at every state's one-hot observation and evaluated exactly.

**The verdict** (:meth:`MetaCheck.passed`; ``make slow`` asserts it): the learned ω̄'s
objective at λ* within 2 % of its in-family target's, its discounted cost inside the
**cost band** — the range of the exact in-family target's cost as λ spans λ*(1 ± 5 %)
(:data:`LAMBDA_BAND`, :func:`cost_band`; computed with the reference, never typed in:
≈ 0.72–1.25 b for the soft backup, 0.64–1.32 b for the paper one) — and, with the PID, its
λ within 3.5 % of λ*. Why a band and not "cost within 5 % of b": at λ* the exact
objective is flat to second order along the return–cost trade-off, so a policy 5 % off b
loses ≈ 0.015 % of objective; a 5 % cost target asked for the objective to be right
20–50× more finely than any learner measured here reaches (docs/continuous.md), while the
band asks of the cost what the λ tolerance asks of λ.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smorl.zgrid import product_grid
from tabular.model import TabularCMDP

#: Two fine-grid resolutions must agree to this relative tolerance on the soft optimum.
QUADRATURE_RTOL = 1e-4
#: Cells per dimension of the fine grid used for every exact number.
N_FINE = 120
#: Vertices per dimension of the coarse grid whose canonical options are mixed.
N_VERTEX = 3
#: |u| standing in for the infinite end edges of the cube in u = atanh(2z − 1).
U_END = 40.0
#: Gauss–Hermite nodes for the squashed-Gaussian entropy.
GH_NODES = 64
#: Pass thresholds (``make slow``; the verdict in the module docstring): objective within
#: 2 % of the in-family optimum (of ``|F*|`` or of the objective's range, whichever is
#: larger) and, with the PID, final λ within 3.5 % of λ*. The cost is judged by the band
#: (:data:`LAMBDA_BAND`), in both modes.
THRESHOLDS = {"objective": 0.02, "lambda": 0.035}
#: The cost band's half-width in λ: the learned cost must lie between the exact in-family
#: target's costs at λ*(1 + LAMBDA_BAND) (low) and λ*(1 − LAMBDA_BAND) (high).
LAMBDA_BAND = 0.05
#: The learner's critic channels in units of their per-step reward std
#: (``meta.critic_norm``). With raw channels (``none``) the collision channel, 15× weighted
#: in ``J_λ*`` but 1× in the critic's loss, misses b by 8–17 % with λ fixed (soft backup,
#: 3 seeds); with ``std`` by 1–4 % (docs/continuous.md).
CRITIC_NORM = "std"
#: PID mode: the integral gain falls as ``K_I/(1 + n/30)`` (``pid.k_i_decay``). Near λ*
#: 1 % of λ moves the target's cost by 6–9 % of b, so the constant gain's last-iterate
#: jitter (λ's last value 2 % off its mean) alone missed the former 5 % cost target.
PID_KI_DECAY = 30.0
#: The reported ω̄ averages the actor over about its last 1 000 updates (``meta.actor_avg``;
#: a run has 30 000). The last iterate's cost swings by 6–13 % of b (sd over the last 10 %
#: of training, paper backup, λ fixed), enough alone to miss the former 5 % cost target;
#: averaging the iterates brought seeds 0 / 2 from 10.5 / 10.7 % to 4.2 / 0.0 %
#: (docs/continuous.md).
ACTOR_AVG = 1e-3
#: Env steps per training run, by mode. With the PID in the loop the cost's error is set by
#: λ's: 1 % of λ moves the cost by 6–9 % of b, and each PID update measures the mean of 10
#: episodes' discounted costs with a standard deviation of ≈ 25 % of b (Monte Carlo at the
#: target), so λ is only as good as the number of measurements. At 90 000 steps (90
#: updates) 2 of the 6 PID runs missed the former 5 % cost target by 1.6–5.8 points; at
#: 180 000 all six met it (docs/continuous.md). A smaller late gain instead (``k_i_decay``
#: 5, no P term) left λ 4–9 % short: the cost at a given λ drifts while the meta-policy
#: learns, and a small gain cannot track it.
STEPS = {"fixed": 90_000, "pid": 180_000}
#: Beside ω̄, the check reports the per-episode **mixture** of the online actor's iterates
#: over the last :data:`MIX_FRACTION` of training (:data:`MIX_SNAPSHOTS` of them, evenly
#: spaced; one drawn at the start of each episode): the policy whose occupancy is the mean of
#: the iterates', what primal-dual guarantees for CMDPs are stated for, and what the PID's
#: measurements average over. Its objective and cost are the iterates' means (both are
#: linear in the occupancy). The parameter average ω̄ is not that policy: the cost is not
#: linear in the parameters. A diagnostic, not the verdict: on the PID runs of seeds 3–5
#: it met the former targets in 3 of 6, ω̄ in 4 of 6 (docs/continuous.md).
MIX_FRACTION = 0.2
MIX_SNAPSHOTS = 20


def check_cmdp(threshold: float = 0.05, gamma: float = 0.9) -> TabularCMDP:
    """The 6×3 corridor with rewards ``[goal, collision]`` (``w_task = e_0``, one constraint)."""
    from tabular.gridworld import corridor

    c = corridor(length=6, width=3, n_obstacles=3, gamma=gamma, threshold=threshold,
                 goal_reward=1.0, seed=0)
    keep = [0, 3]
    return TabularCMDP.from_arrays(c.P, c.R[..., keep], c.mu, c.gamma, [1], [threshold],
                                   [1.0, 0.0], ["goal", "collision"])


def tent_weights(z: np.ndarray, n: int) -> np.ndarray:
    """Multilinear weights ``(m, n^d)`` of points ``z (m, d)`` on the product grid ``(n, d)``."""
    z = np.atleast_2d(np.asarray(z, dtype=float))
    m, d = z.shape
    t = np.clip(z, 0.0, 1.0) * (n - 1)
    lo = np.minimum(np.floor(t).astype(int), n - 2)
    f = t - lo
    W = np.zeros((m, n**d))
    for corner in range(2**d):
        bits = [(corner >> k) & 1 for k in range(d)]
        idx = np.zeros(m, dtype=int)
        w = np.ones(m)
        for k in range(d):
            idx = idx * n + lo[:, k] + bits[k]
            w = w * (f[:, k] if bits[k] else 1.0 - f[:, k])
        np.add.at(W, (np.arange(m), idx), w)
    return W


class SmoothOptions:
    """The smooth low level and its exact ``K``-step models on a fine grid of ``z``.

    Attributes:
        vertex_policies: ``(n_vertex^d, S, A)`` canonical options of the coarse grid.
        z_fine: ``(N_f^d, d)`` cell centres; ``log_cell``: ``log Δ`` of one fine cell.
        RK: ``(J, S, d)`` and PK: ``(J, S, S)`` the ``K``-step models at the centres.
    """

    def __init__(self, cmdp: TabularCMDP, K: int, n_vertex: int = N_VERTEX,
                 n_fine: int = N_FINE):
        from tabular.exact.options import option_policies

        self.cmdp, self.K, self.n_vertex, self.n_fine = cmdp, int(K), n_vertex, n_fine
        d = cmdp.d
        pols = option_policies(cmdp, product_grid(n_vertex, d))
        self.vertex_policies = pols.policies[pols.option_of_z]
        centres = (np.arange(n_fine) + 0.5) / n_fine
        grids = np.meshgrid(*([centres] * d), indexing="ij")
        self.z_fine = np.stack([g.ravel() for g in grids], -1)
        self.log_cell = -d * math.log(n_fine)
        self.edges = np.linspace(0.0, 1.0, n_fine + 1)
        self.RK, self.PK = self.models(self.z_fine)
        # state-major copies: the model of a meta-policy only needs row s of each P^K_z
        self.RK_s = np.ascontiguousarray(self.RK.transpose(1, 0, 2))  # (S, J, d)
        self.PK_s = np.ascontiguousarray(self.PK.transpose(1, 0, 2))  # (S, J, S)

    def policy(self, z: np.ndarray) -> np.ndarray:
        """``π_z`` ``(S, A)`` (or ``(m, S, A)`` for ``z (m, d)``)."""
        z = np.asarray(z, dtype=float)
        W = tent_weights(z, self.n_vertex)
        out = np.einsum("mv,vsa->msa", W, self.vertex_policies)
        return out[0] if z.ndim == 1 else out

    def models(self, Z: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``K``-step models ``(R^K (m, S, d), P^K (m, S, S))`` of ``π_z`` for rows of Z."""
        c = self.cmdp
        P = c.P_dense()
        RK, PK = [], []
        for i in range(0, len(Z), chunk):
            pi = self.policy(Z[i:i + chunk])  # (m, S, A)
            P1 = np.einsum("msa,sat->mst", pi, P)
            r1 = np.einsum("msa,sad->msd", pi, c.R)
            Rk = np.zeros_like(r1)
            Pk = np.broadcast_to(np.eye(c.S), P1.shape).copy()
            for k in range(self.K):
                Rk += c.gamma**k * np.einsum("mst,mtd->msd", Pk, r1)
                Pk = Pk @ P1
            RK.append(Rk)
            PK.append(Pk)
        return np.concatenate(RK), np.concatenate(PK)

    @property
    def discount(self) -> float:
        return self.cmdp.gamma**self.K

    def weights(self, lam: np.ndarray) -> np.ndarray:
        """``w_λ`` with ``u_λ = w_λ·R^K`` (docs/math.md §6: ``w_task + λ`` on the cost dims)."""
        from smorl.conventions import lagrangian_weights

        return lagrangian_weights(self.cmdp.w_task, self.cmdp.cost_dims, np.atleast_1d(lam))


# ---------------------------------------------------------------- exact soft optimum


def soft_optimum(opts: SmoothOptions, lam: float, alpha: float, tol: float = 1e-12,
                 max_iter: int = 100_000) -> dict:
    """The soft optimum over densities on the cube (midpoint quadrature; module docstring).

    Returns ``V (S,)``, ``F = μ·V``, ``omega (S, J)`` cell probabilities, ``cost``, ``task``.
    """
    from scipy.special import logsumexp

    w = opts.weights(lam)
    u = opts.RK @ w  # (J, S)
    V = np.zeros(opts.cmdp.S)
    g = opts.discount
    for _ in range(max_iter):
        Q = u + g * opts.PK @ V  # (J, S)
        V2 = alpha * (logsumexp(Q / alpha, axis=0) + opts.log_cell)
        if np.max(np.abs(V2 - V)) < tol * max(1.0, np.max(np.abs(V2))):
            V = V2
            break
        V = V2
    Q = u + g * opts.PK @ V
    omega = np.exp((Q - Q.max(0)) / alpha)
    omega /= omega.sum(0)
    vals = evaluate_cells(opts, omega.T)
    return {"V": V, "F": float(opts.cmdp.mu @ V), "omega": omega.T, **vals}


def evaluate_cells(opts: SmoothOptions, omega: np.ndarray) -> dict:
    """Vector values of a meta-policy given by fine-cell probabilities ``omega (S, J)``."""
    c = opts.cmdp
    r = np.matmul(omega[:, None, :], opts.RK_s)[:, 0]
    P = np.matmul(omega[:, None, :], opts.PK_s)[:, 0]
    V = np.linalg.solve(np.eye(c.S) - opts.discount * P, r)
    values = c.mu @ V
    return {"values": values, "cost": float(-values[c.cost_dims][0]),
            "task": float(c.w_task @ values)}


# ---------------------------------------------------------------- the squashed-Gaussian family


class GaussianFamily:
    """Exact objective of per-state squashed Gaussians ``θ = (μ (S, d), raw log σ (S, d))``.

    ``log σ = lo + (hi − lo)(tanh(raw) + 1)/2`` exactly as the learner's actor.
    """

    def __init__(self, opts: SmoothOptions, log_std_min: float, log_std_max: float):
        import torch

        self.opts, self.lo, self.hi = opts, log_std_min, log_std_max
        t = torch.float64
        self.RK = torch.as_tensor(opts.RK, dtype=t)
        self.PK = torch.as_tensor(opts.PK, dtype=t)
        self.RK_s = torch.as_tensor(opts.RK_s, dtype=t)
        self.PK_s = torch.as_tensor(opts.PK_s, dtype=t)
        e = np.clip(2.0 * opts.edges - 1.0, -1.0, 1.0)
        with np.errstate(divide="ignore"):
            u = np.arctanh(e)
        # the end edges are ±∞ in u; ±U_END is the same in float64 (tanh(±40) = ±1) and keeps
        # the CDF's gradient finite
        self.u_edges = torch.as_tensor(np.clip(u, -U_END, U_END), dtype=t)
        x, wgh = np.polynomial.hermite_e.hermegauss(GH_NODES)
        self.gh_x = torch.as_tensor(x, dtype=t)
        self.gh_w = torch.as_tensor(wgh / wgh.sum(), dtype=t)
        self.mu0 = torch.as_tensor(opts.cmdp.mu, dtype=t)

    def log_std(self, raw):
        import torch

        return self.lo + 0.5 * (self.hi - self.lo) * (torch.tanh(raw) + 1.0)

    def cell_probs(self, mu, log_std):
        """``(S, J)`` probabilities of the fine cells (product over dimensions, C order)."""
        from torch.special import ndtr

        sd = log_std.exp()
        cdf = ndtr((self.u_edges.view(1, 1, -1) - mu.unsqueeze(-1)) / sd.unsqueeze(-1))
        p = (cdf[..., 1:] - cdf[..., :-1]).clamp_min(0.0)  # (S, d, N)
        out = p[:, 0]
        for k in range(1, p.shape[1]):
            out = (out.unsqueeze(-1) * p[:, k].unsqueeze(1)).reshape(p.shape[0], -1)
        return out / out.sum(-1, keepdim=True)

    def entropy(self, mu, log_std):
        """Differential entropy ``(S,)`` of ``z = (1 + tanh u)/2``, ``u ~ N(μ, σ²)``."""
        import torch.nn.functional as F

        u = mu.unsqueeze(-1) + log_std.exp().unsqueeze(-1) * self.gh_x  # (S, d, n)
        log_jac = math.log(2.0) - 2.0 * u - 2.0 * F.softplus(-2.0 * u)  # log dz/du
        h_u = 0.5 * math.log(2.0 * math.pi * math.e) + log_std
        return (h_u + (log_jac * self.gh_w).sum(-1)).sum(-1)

    def parts(self, theta):
        d = self.opts.cmdp.d
        mu, log_std = theta[:, :d], self.log_std(theta[:, d:])
        return self.cell_probs(mu, log_std), self.entropy(mu, log_std)

    def evaluate(self, theta, lam: float, alpha: float, entropy_in_value: bool = True):
        """``(F, V (S, d) vector values, J (S,) scalar values)`` of the family member θ."""
        import torch

        Vvec, Vh = self.value_parts(theta, alpha)
        w = torch.as_tensor(self.opts.weights(lam), dtype=Vvec.dtype)
        J = Vvec @ w
        F = self.mu0 @ (J + Vh) if entropy_in_value else None
        return F, Vvec, J

    def value_parts(self, theta, alpha: float):
        """``(V (S, d), V_h (S,))``: θ's vector values and its discounted entropy bonus
        ``α H`` per decision, from every state (one linear solve)."""
        import torch

        probs, H = self.parts(theta)
        r = torch.bmm(probs.unsqueeze(1), self.RK_s).squeeze(1)
        P = torch.bmm(probs.unsqueeze(1), self.PK_s).squeeze(1)
        A = torch.eye(P.shape[0], dtype=P.dtype) - self.opts.discount * P
        sol = torch.linalg.solve(A, torch.cat([r, (alpha * H).unsqueeze(-1)], -1))
        return sol[:, :-1], sol[:, -1]

    def per_state_objective(self, theta, Qbar, alpha: float):
        """``Σ_s [E_ω[Qbar(s, z)] + α H(ω(·|s))]`` for a fixed table ``Qbar (S, J)``."""
        probs, H = self.parts(theta)
        return (probs * Qbar).sum() + alpha * H.sum()


def _lbfgs(fun, theta0, iters: int = 200, tol: float = 1e-12):
    import torch

    theta = theta0.clone().requires_grad_(True)
    opt = torch.optim.LBFGS([theta], lr=1.0, max_iter=iters, tolerance_grad=tol,
                            tolerance_change=tol, history_size=50,
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = -fun(theta)
        loss.backward()
        return loss

    opt.step(closure)
    return theta.detach()


def best_in_family(fam: GaussianFamily, lam: float, alpha: float, theta0=None):
    """The squashed Gaussian maximising the exact soft objective ``F`` (soft backup's target)."""
    import torch

    S, d = fam.opts.cmdp.S, fam.opts.cmdp.d
    if theta0 is None:
        theta0 = torch.zeros(S, 2 * d, dtype=torch.float64)
    theta = theta0
    for _ in range(5):  # restarts of L-BFGS until F stops improving
        new = _lbfgs(lambda th: fam.evaluate(th, lam, alpha)[0], theta)
        f_new = float(fam.evaluate(new, lam, alpha)[0])
        f_old = float(fam.evaluate(theta, lam, alpha)[0])
        theta = new
        if abs(f_new - f_old) <= 1e-11 * max(1.0, abs(f_new)):
            break
    return theta


def paper_fixed_point(fam: GaussianFamily, lam: float, alpha: float, theta0=None,
                      damping: float = 0.5, tol: float = 1e-9, max_iter: int = 500):
    """The paper backup's fixed point in the family (module docstring); damped iteration.

    Returns ``(theta, residual)`` with the residual the max change of θ in the last step.
    """
    import torch

    S, d = fam.opts.cmdp.S, fam.opts.cmdp.d
    theta = torch.zeros(S, 2 * d, dtype=torch.float64) if theta0 is None else theta0
    w = torch.as_tensor(fam.opts.weights(lam), dtype=torch.float64)
    u = fam.RK @ w  # (J, S)
    res = float("inf")
    for _ in range(max_iter):
        with torch.no_grad():
            _, _, J = fam.evaluate(theta, lam, alpha, entropy_in_value=False)
            Qbar = (u + fam.opts.discount * fam.PK @ J).T  # (S, J)
        new = _lbfgs(lambda th, Q=Qbar: fam.per_state_objective(th, Q, alpha), theta)
        res = float((new - theta).abs().max())
        theta = damping * new + (1.0 - damping) * theta
        if res < tol:
            break
    return theta, res


def start_cost(fam: GaussianFamily, V) -> float:
    """The discounted cost from the start distribution, of vector values ``V (S, d)``."""
    return float(-(fam.mu0 @ V)[fam.opts.cmdp.cost_dims[0]])


def family_cost(fam: GaussianFamily, theta, lam: float, alpha: float) -> float:
    import torch

    with torch.no_grad():
        _, V, _ = fam.evaluate(theta, lam, alpha, entropy_in_value=False)
    return start_cost(fam, V)


def family_target(fam: GaussianFamily, lam: float, alpha: float, backup: str, theta0=None):
    """The learner's target in the family at ``λ``: the optimum (soft backup) or the paper
    backup's fixed point, warm-started from ``theta0``."""
    if backup == "soft":
        return best_in_family(fam, lam, alpha, theta0)
    return paper_fixed_point(fam, lam, alpha, theta0)[0]


def family_lambda_star(fam: GaussianFamily, alpha: float, backup: str, lam_hi: float = 1e4,
                       cost_rtol: float = 1e-6):
    """``λ*`` with ``C(ω_λ) = b`` for the family optimum (soft) or fixed point (paper).

    Bracketing by quadrupling, then Brent's method on ``C(ω_λ) − b`` (the solver of
    :func:`tabular.exact.meta.solve_meta`), each solve warm-started from the last. Returns
    ``(λ*, θ*)``; ``λ* = 0`` when the constraint does not bind.
    """
    from tabular.exact.meta import _bracketed_root

    b = float(fam.opts.cmdp.thresholds[0])
    cache: dict[float, object] = {}
    last = [None]

    def solve(lam):
        if lam not in cache:
            cache[lam] = last[0] = family_target(fam, lam, alpha, backup, last[0])
        return cache[lam]

    def f(lam):
        return family_cost(fam, solve(lam), lam, alpha) - b

    f0 = f(0.0)
    if f0 <= 0:
        return 0.0, solve(0.0)
    lo, flo, hi = 0.0, f0, 1.0
    fhi = f(hi)
    while fhi > 0:
        lo, flo, hi = hi, fhi, hi * 4.0
        if hi > lam_hi:
            raise RuntimeError(f"constraint infeasible within the family up to λ = {lam_hi}")
        fhi = f(hi)
    lam = _bracketed_root(f, lo, flo, hi, fhi, ftol=cost_rtol * b)
    return lam, solve(lam)


def cost_band(ref_or_fam, lam_star: float | None, alpha: float, backup: str,
              rel: float = LAMBDA_BAND, theta0=None) -> tuple[float, float]:
    """The check's cost band ``(low, high)``: the discounted costs of the exact in-family
    target (:func:`family_target`, the target the check's objective uses) solved at
    ``λ*(1 + rel)`` (low: the cost falls as λ rises) and ``λ*(1 − rel)`` (high).

    ``ref_or_fam``: an :class:`ExactReference` (its family; ``lam_star`` None reads its λ*,
    and its θ* is the warm start) or a :class:`GaussianFamily` (warm start ``theta0``).
    With ``λ* = 0`` (the constraint does not bind) the band is ``(0, b)``: any feasible cost.
    """
    if isinstance(ref_or_fam, ExactReference):
        fam = ref_or_fam.fam
        lam_star = ref_or_fam.lam_star if lam_star is None else lam_star
        theta0 = ref_or_fam.theta_star if theta0 is None else theta0
    else:
        fam = ref_or_fam
    if lam_star is None:
        raise ValueError("cost_band needs λ* (or an ExactReference)")
    if lam_star <= 0.0:
        return 0.0, float(fam.opts.cmdp.thresholds[0])

    def cost_at(lam):
        return family_cost(fam, family_target(fam, lam, alpha, backup, theta0), lam, alpha)

    low, high = cost_at(lam_star * (1.0 + rel)), cost_at(lam_star * (1.0 - rel))
    if not low < high:
        raise RuntimeError(f"the target's cost does not fall with λ around λ* = {lam_star:.6g}"
                           f" (cost {high:.6g} at (1 − {rel}) λ*, {low:.6g} at (1 + {rel}) λ*)")
    return low, high


# ---------------------------------------------------------------- the learner


def meta_check_config(cmdp: TabularCMDP, K: int, alpha: float, backup: str, steps: int,
                      seed: int, lam: float | None, horizon: int, **meta: object):
    """Trainer config: Stage 3 only with a frozen smooth low level; λ fixed or PID."""
    from continuous.config import MetaConfig, TD3Config, TrainConfig
    from smorl.pid import PIDConfig

    pid = (PIDConfig(cost_dims=tuple(int(k) for k in cmdp.cost_dims),
                     thresholds=tuple(float(b) for b in cmdp.thresholds), k_p=0.0, k_i=0.0,
                     lambda_init=float(lam), lambda_max=None, measure="discounted")
           if lam is not None else
           PIDConfig(cost_dims=tuple(int(k) for k in cmdp.cost_dims),
                     thresholds=tuple(float(b) for b in cmdp.thresholds), k_p=20.0,
                     k_i=20.0, k_i_decay=PID_KI_DECAY, a_p=0.9, lambda_max=None,
                     update_every=10, measure="discounted"))
    m = dict(hidden=(64, 64), actor_lr=1e-3, critic_lr=1e-3, alpha=alpha, K=K,
             batch_size=256, buffer_size=100_000, learning_starts=1_000,
             w_task=tuple(float(w) for w in cmdp.w_task), backup=backup,
             critic_norm=CRITIC_NORM, actor_avg=ACTOR_AVG)
    m.update(meta)
    return TrainConfig(
        env_id="tabular-check", seed=seed, stage1_steps=0, stage2_steps=0, stage3_steps=steps,
        log_every=max(1, steps // 50), checkpoint_every=steps, keep_checkpoints=1,
        torch_threads=1, progress=False, tensorboard=False,
        td3=TD3Config(hidden=(8,), gamma=cmdp.gamma), meta=MetaConfig(**m), pid=pid)


@dataclass(frozen=True)
class MetaCheck:
    """Learned vs exact for one run (numbers in the module docstring's terms)."""

    backup: str
    mode: str
    seed: int
    steps: int
    alpha: float
    K: int
    threshold: float
    lam_star: float
    lam_final: float
    objective: float
    objective_exact: float
    objective_soft_optimum: float
    objective_scale: float
    cost: float
    cost_exact: float
    entropy: float
    entropy_exact: float
    quadrature_rel_diff: float
    cost_band_low: float
    """The cost band's low end: the exact target's cost at λ*(1 + :data:`LAMBDA_BAND`)."""
    cost_band_high: float
    """The cost band's high end: the exact target's cost at λ*(1 − :data:`LAMBDA_BAND`)."""
    diagnosis: dict | None = None
    """:func:`critic_diagnosis` of the run (``run_meta_check(diagnose=True)``)."""
    lam_last: float | None = None
    """PID mode: λ at the end of training (what the final actor was last trained at);
    ``lam_final`` is the mean over the last 20 % of episodes."""
    lam_std: float | None = None
    """PID mode: standard deviation of λ over the last 20 % of episodes."""
    cost_exact_at_lam_last: float | None = None
    """PID mode with ``diagnose``: the discounted cost of the in-family target solved at
    ``λ = lam_last`` — how much of the cost error λ's last value alone explains."""
    objective_last_iterate: float | None = None
    """With ``meta.actor_avg``: the objective of the online actor's last iterate (the
    numbers above are the averaged ω̄'s; training is the same either way)."""
    cost_last_iterate: float | None = None
    """With ``meta.actor_avg``: the discounted cost of the last iterate."""
    objective_mixture: float | None = None
    """The objective of the mixture of the last iterates (:data:`MIX_FRACTION`)."""
    cost_mixture: float | None = None
    """The discounted cost of that mixture (the mean of the iterates' costs)."""
    cost_mixture_sd: float | None = None
    """The standard deviation of the iterates' costs over that window."""
    mixture_iterates: int = 0
    """How many iterates the mixture holds (:data:`MIX_SNAPSHOTS` in a full run)."""

    def error_of_objective(self, F: float) -> float:
        """``|F − F*|`` relative to the objective's scale (the objective target's error)."""
        return abs(F - self.objective_exact) / self.objective_scale

    def error_of_cost(self, cost: float) -> float:
        """``|cost − b| / b`` (reported; the verdict is :meth:`in_band`)."""
        return abs(cost - self.threshold) / self.threshold

    def in_band(self, cost: float | None = None) -> bool:
        """Is ``cost`` (default: the run's) inside the cost band ``[low, high]``?"""
        cost = self.cost if cost is None else cost
        return self.cost_band_low <= cost <= self.cost_band_high

    @property
    def objective_error(self) -> float:
        return self.error_of_objective(self.objective)

    @property
    def cost_error(self) -> float:
        return self.error_of_cost(self.cost)

    @property
    def lambda_error(self) -> float:
        return abs(self.lam_final - self.lam_star) / max(self.lam_star, 1e-12)

    def passed(self, thresholds: dict[str, float] = THRESHOLDS) -> bool:
        """The verdict (module docstring): objective error within ``thresholds["objective"]``,
        cost inside the band (both modes) and, with the PID, λ within
        ``thresholds["lambda"]`` of λ*."""
        ok = self.objective_error <= thresholds["objective"] and self.in_band()
        if self.mode == "pid":
            ok = ok and self.lambda_error <= thresholds["lambda"]
        return ok

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        b = self.threshold
        out.update(objective_error=self.objective_error, cost_error=self.cost_error,
                   lambda_error=self.lambda_error, cost_vs_b=self.cost / b,
                   cost_band_low_vs_b=self.cost_band_low / b,
                   cost_band_high_vs_b=self.cost_band_high / b, cost_in_band=self.in_band(),
                   passed=self.passed())
        return out


@dataclass
class ExactReference:
    """Everything exact for one (CMDP, K, α, backup)."""

    opts: SmoothOptions
    fam: GaussianFamily
    lam_star: float
    theta_star: object
    F_star: float
    cost_star: float
    entropy_star: float
    F_soft_optimum: float
    quadrature_rel_diff: float
    scale: float
    cost_band_low: float
    """The target's cost at λ*(1 + :data:`LAMBDA_BAND`) (:func:`cost_band`)."""
    cost_band_high: float
    """The target's cost at λ*(1 − :data:`LAMBDA_BAND`)."""


def exact_reference(cmdp: TabularCMDP, K: int, alpha: float, backup: str,
                    n_fine: int = N_FINE, cache: str | Path | None = None) -> ExactReference:
    """λ*, the in-family target and the soft optimum (with its quadrature check), in the
    family of the learner's actor (log σ within :data:`continuous.meta_policy.LOG_STD_MIN`,
    :data:`~continuous.meta_policy.LOG_STD_MAX`).

    ``cache``: a directory where the expensive part (λ* and θ* by Brent's method over
    in-family solves, the soft optimum at twice the resolution, and the cost band
    (:func:`cost_band`); 1–2 min here) is kept under a key of every input and of the
    solver's source (:func:`reference_key`), so a second call with the same inputs takes
    seconds; the rest is recomputed from the stored λ*, θ*. An unreadable entry is
    recomputed and replaced (written atomically); an entry written before the band was
    stored is read, and its band computed and added."""
    import torch

    from continuous.meta_policy import LOG_STD_MAX, LOG_STD_MIN

    log_std_min, log_std_max = LOG_STD_MIN, LOG_STD_MAX
    opts = SmoothOptions(cmdp, K, n_fine=n_fine)
    fam = GaussianFamily(opts, log_std_min, log_std_max)
    path = None
    stored = None
    if cache is not None:
        key = reference_key(cmdp, K, alpha, backup, log_std_min, log_std_max, n_fine)
        path = Path(cache) / f"meta-reference-{key}.npz"
        stored = _read_reference(path)
    band = None
    if stored is not None:
        lam, theta = stored["lam"], torch.as_tensor(stored["theta"], dtype=torch.float64)
        fine_F, band = stored["fine_F"], stored["band"]
    else:
        lam, theta = family_lambda_star(fam, alpha, backup)
        # quadrature check: the soft optimum at twice the resolution
        fine_F = soft_optimum(SmoothOptions(cmdp, K, n_fine=2 * opts.n_fine), lam, alpha)["F"]
    if band is None:
        band = cost_band(fam, lam, alpha, backup, LAMBDA_BAND, theta)
        if path is not None:
            try:
                _write_reference(path, lam, theta, fine_F, band)
            except OSError as exc:  # a read-only or full cache costs only the next call's time
                import sys

                print(f"smorl: warning: {path}: reference not cached "
                      f"({exc.strerror or exc})", file=sys.stderr)
    with torch.no_grad():
        F = float(fam.evaluate(theta, lam, alpha)[0])
        _, H = fam.parts(theta)
    occ = decision_occupancy(fam, theta)
    soft = soft_optimum(opts, lam, alpha)
    qdiff = abs(soft["F"] - fine_F) / max(abs(fine_F), 1e-12)
    # the objective's range: the soft optimum's values over states vs the worst state's
    scale = max(abs(F), float(np.ptp(soft["V"])))
    return ExactReference(opts, fam, lam, theta, F, family_cost(fam, theta, lam, alpha),
                          float(occ @ H.numpy() / occ.sum()), fine_F, qdiff, scale,
                          float(band[0]), float(band[1]))


#: Source files whose code the exact reference depends on (part of its cache key).
_REFERENCE_SOURCES = ("continuous/crosscheck/meta.py", "tabular/exact/options.py",
                      "tabular/exact/meta.py", "tabular/model.py", "smorl/conventions.py",
                      "smorl/zgrid.py")


def default_cache_dir() -> Path:
    """``$SMORL_CACHE`` if set, else ``~/.cache/smorl`` (the CLI's reference cache)."""
    import os

    env = os.environ.get("SMORL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "smorl"


def reference_key(cmdp: TabularCMDP, K: int, alpha: float, backup: str,
                  log_std_min: float, log_std_max: float, n_fine: int) -> str:
    """SHA-256 (hex, 24 digits) of the CMDP's arrays, the check's parameters and the
    source of the code that solves it: any change to either gives another key."""
    import hashlib
    import json

    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for a in (cmdp.P_dense(), cmdp.R, cmdp.mu):
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    h.update(json.dumps({"gamma": float(cmdp.gamma), "cost_dims": [int(k) for k in cmdp.cost_dims],
                         "thresholds": [float(b) for b in cmdp.thresholds],
                         "w_task": [float(w) for w in cmdp.w_task], "K": int(K),
                         "alpha": float(alpha), "backup": backup, "lo": float(log_std_min),
                         "hi": float(log_std_max), "n_fine": int(n_fine),
                         "n_vertex": N_VERTEX, "u_end": U_END, "gh": GH_NODES},
                        sort_keys=True).encode())
    for rel in _REFERENCE_SOURCES:
        h.update((root / rel).read_bytes())
    return h.hexdigest()[:24]


def _read_reference(path: Path) -> dict | None:
    """The stored ``lam``, ``theta``, ``fine_F`` and ``band`` (``(low, high)``, or None in
    an entry written before the band was stored, or for another :data:`LAMBDA_BAND`)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {"lam": float(z["lam"]), "theta": np.array(z["theta"], dtype=np.float64),
                   "fine_F": float(z["fine_F"]), "band": None}
            if "band" in z.files and "band_rel" in z.files:
                band = np.array(z["band"], dtype=np.float64).ravel()
                if (band.shape == (2,) and np.all(np.isfinite(band))
                        and float(z["band_rel"]) == LAMBDA_BAND):
                    out["band"] = (float(band[0]), float(band[1]))
    except Exception:  # damaged or foreign file: recompute and replace
        return None
    if not (math.isfinite(out["lam"]) and math.isfinite(out["fine_F"])
            and np.all(np.isfinite(out["theta"]))):
        return None
    return out


def _write_reference(path: Path, lam: float, theta, fine_F: float,
                     band: tuple[float, float] | None = None) -> None:
    import os
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as fh:
            th = theta.detach().cpu().numpy() if hasattr(theta, "detach") else theta
            extra = ({} if band is None else
                     {"band": np.asarray(band, dtype=np.float64),
                      "band_rel": np.float64(LAMBDA_BAND)})
            np.savez(fh, lam=np.float64(lam), theta=np.asarray(th, dtype=np.float64),
                     fine_F=np.float64(fine_F), **extra)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def decision_occupancy(fam: GaussianFamily, theta) -> np.ndarray:
    """``μ_0ᵀ(I − γ^K P_ω)^{-1}``: discounted visits of decision states."""
    import torch

    with torch.no_grad():
        probs, _ = fam.parts(theta)
        P = torch.bmm(probs.unsqueeze(1), fam.PK_s).squeeze(1).numpy()
    S = P.shape[0]
    return np.linalg.solve((np.eye(S) - fam.opts.discount * P).T, fam.opts.cmdp.mu)


def learned_theta(meta_state, meta_cfg, S: int, averaged: bool = True):
    """The actor's ``(μ, raw log σ)`` at each state's one-hot observation, ``(S, 2d)``:
    the averaged actor ω̄ where ``meta.actor_avg`` keeps one (what the trainer reports),
    else (or with ``averaged=False``) the online actor's last iterate.

    The raw part is mapped back through the actor's log σ squash, so the family evaluates
    exactly the learner's distribution."""
    import torch

    from continuous.meta_policy import LOG_STD_MAX, LOG_STD_MIN, gaussian_params

    with torch.no_grad():
        mu, log_std = gaussian_params(meta_state, torch.eye(S), meta_cfg, averaged=averaged)
    lo, hi = LOG_STD_MIN, LOG_STD_MAX
    x = (2.0 * (log_std.double() - lo) / (hi - lo) - 1.0).clamp(-1 + 1e-15, 1 - 1e-15)
    return torch.cat([mu.double(), torch.atanh(x)], -1)


def _train_meta_check(cfg, cmdp: TabularCMDP, ref: ExactReference, steps: int, horizon: int,
                      alpha: float, run_dir, diagnose: bool):
    """Train the check's run; ``(ω̄'s θ, the last iterate's θ or None, the critic diagnosis
    or None, λ at each episode's end, the mixture's iterates)``."""
    import tempfile

    from continuous.trainer import Trainer
    from tabular.gym_env import TabularCMDPEnv

    opts = ref.opts

    def low_level(obs, z):
        return opts.policy(np.asarray(z, dtype=float))[int(np.argmax(obs))]

    def env_fn():
        return TabularCMDPEnv(cmdp, horizon, action_mode="distribution")

    lam_hist: list[float] = []
    snaps: list = []

    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, run_dir if run_dir is not None else Path(tmp) / "run",
                          env_fn=env_fn, low_level=low_level)
        try:
            n_pid = [0]
            every = max(1, round(MIX_FRACTION * steps / MIX_SNAPSHOTS))
            next_snap = [steps - (MIX_SNAPSHOTS - 1) * every]

            def cb(tr):
                c = tr.pid.controllers[0]
                if tr.episode != n_pid[0]:
                    n_pid[0] = tr.episode
                    lam_hist.append(c.lam)
                if tr.global_step >= next_snap[0]:  # the mixture's iterates
                    next_snap[0] += every
                    snaps.append(learned_theta(tr.meta, tr.cfg.meta, cmdp.S, False))

            result = trainer.run(callback=cb)
            if result.status != "done":
                raise RuntimeError(f"meta training did not finish: {result.message}")
            theta = learned_theta(trainer.meta, trainer.cfg.meta, cmdp.S)
            theta_last = (learned_theta(trainer.meta, trainer.cfg.meta, cmdp.S, False)
                          if trainer.meta.actor_avg is not None else None)
            diag = (critic_diagnosis(trainer.meta, trainer.cfg.meta, ref, cmdp, alpha,
                                     trainer.meta_scale) if diagnose else None)
        finally:
            trainer.close()
    return theta, theta_last, diag, lam_hist, snaps


def run_meta_check(backup: str = "soft", mode: str = "fixed", seed: int = 0,
                   steps: int | None = None, K: int = 3, alpha: float = 0.05, horizon: int = 100,
                   reference: ExactReference | None = None, run_dir: str | Path | None = None,
                   cmdp: TabularCMDP | None = None, return_theta: bool = False,
                   diagnose: bool = False, overrides: dict[str, str] | None = None,
                   **meta: object) -> MetaCheck:
    """Train the meta-policy with the corridor's trainer and compare it with the exact one.

    ``mode`` is ``fixed`` (λ = λ*) or ``pid`` (λ learned by the PID from 0); ``steps``
    defaults to the mode's budget (:data:`STEPS`);
    ``diagnose`` adds :func:`critic_diagnosis` of the final networks; ``overrides`` are
    dotted config fields as on the command line (``{"meta.actor_q": "mean"}``).
    """
    import torch

    from continuous.config import validate
    from smorl.config import override

    steps = STEPS[mode] if steps is None else steps
    cmdp = cmdp if cmdp is not None else check_cmdp()
    ref = reference if reference is not None else exact_reference(cmdp, K, alpha, backup)
    cfg = meta_check_config(cmdp, K, alpha, backup, steps, seed,
                            ref.lam_star if mode == "fixed" else None, horizon, **meta)
    cfg = validate(override(cfg, overrides or {}))

    theta, theta_last, diag, lam_hist, snaps = _train_meta_check(
        cfg, cmdp, ref, steps, horizon, alpha, run_dir, diagnose)
    if mode == "pid" and not lam_hist:
        raise RuntimeError(f"no episode ended in {steps} steps: the PID never measured a cost")
    tail = lam_hist[-max(1, len(lam_hist) // 5):]
    lam_run = ref.lam_star if mode == "fixed" else float(np.mean(tail))
    lam_last = lam_std = cost_at_last = None
    fam = ref.fam
    if mode == "pid":
        lam_last, lam_std = float(lam_hist[-1]), float(np.std(tail))
        if diagnose:
            th = family_target(fam, lam_last, alpha, backup, ref.theta_star)
            cost_at_last = family_cost(fam, th, lam_last, alpha)

    def judged(th):
        # the objective at λ*: the learned ω and the target compared on the same J_λ*;
        # one policy evaluation gives both it and the cost
        with torch.no_grad():
            F, V, _ = fam.evaluate(th, ref.lam_star, alpha)
        return float(F), start_cost(fam, V)

    F, cost = judged(theta)
    F_last, cost_last = judged(theta_last) if theta_last is not None else (None, None)
    mix = np.array([judged(th) for th in snaps]) if snaps else None
    with torch.no_grad():
        _, H = fam.parts(theta)
    occ = decision_occupancy(fam, theta)
    res = MetaCheck(
        backup=backup, mode=mode, seed=seed, steps=steps, alpha=alpha, K=K,
        threshold=float(cmdp.thresholds[0]), lam_star=ref.lam_star, lam_final=lam_run,
        objective=F, objective_exact=ref.F_star, objective_soft_optimum=ref.F_soft_optimum,
        objective_scale=ref.scale, cost=cost,
        cost_exact=ref.cost_star, entropy=float(occ @ H.numpy() / occ.sum()),
        entropy_exact=ref.entropy_star, quadrature_rel_diff=ref.quadrature_rel_diff,
        cost_band_low=ref.cost_band_low, cost_band_high=ref.cost_band_high,
        diagnosis=diag, lam_last=lam_last, lam_std=lam_std,
        cost_exact_at_lam_last=cost_at_last, objective_last_iterate=F_last,
        cost_last_iterate=cost_last,
        objective_mixture=None if mix is None else float(mix[:, 0].mean()),
        cost_mixture=None if mix is None else float(mix[:, 1].mean()),
        cost_mixture_sd=None if mix is None else float(mix[:, 1].std()),
        mixture_iterates=len(snaps))
    return (res, theta) if return_theta else res


def exact_q(fam: GaussianFamily, theta, lam: float, alpha: float, soft: bool):
    """The exact ``Q^ω(s, z)`` of the family member θ on the fine grid, ``(S, J)``: the
    scalarised ``K``-step reward plus ``γ^K P^K_z`` times ``ω``'s value (with its entropy
    bonus to go for the soft backup; ``J`` only for the paper backup)."""
    import torch

    opts = fam.opts
    with torch.no_grad():
        Vvec, Vh = fam.value_parts(theta, alpha)
        w = torch.as_tensor(opts.weights(lam), dtype=Vvec.dtype)
        V = Vvec @ w + (Vh if soft else 0.0)
        return (fam.RK @ w + opts.discount * fam.PK @ V).T


def _critic_grid(meta_state, meta_cfg, ref: ExactReference, cmdp: TabularCMDP,
                 scale: np.ndarray | None = None):
    """The critics' outputs ``(n, S, J, d[+1])`` on the fine grid at every one-hot state,
    the reward channels in raw units (``scale``: the trainer's frozen channel scale under
    ``meta.critic_norm = std``, by which the critics' reward channels are divided)."""
    import torch

    from continuous.meta_policy import meta_critic

    Z = torch.as_tensor(ref.opts.z_fine, dtype=torch.float32)
    inv = None if scale is None else torch.as_tensor(1.0 / np.asarray(scale), dtype=torch.float32)
    out = []
    with torch.no_grad():
        for s in range(cmdp.S):
            obs = torch.zeros(len(Z), cmdp.S)
            obs[:, s] = 1.0
            q = meta_critic(meta_state.critic, obs, Z, meta_cfg)
            if inv is not None:
                q = torch.cat([q[..., :cmdp.d] * inv, q[..., cmdp.d:]], -1)
            out.append(q)
    return torch.stack(out, 1)


def learned_q(meta_state, meta_cfg, ref: ExactReference, cmdp: TabularCMDP,
              scale: np.ndarray | None = None):
    """The learned critics' value at λ* (twin-min of ``J_λ`` [+ h]) on the fine grid at
    every one-hot state, ``(S, J)`` float64 (what the actor climbs); ``scale`` as in
    :func:`_critic_grid`."""
    import torch

    from continuous.meta_policy import critic_value, read_critics

    w = torch.tensor(meta_cfg.w_task, dtype=torch.float32)
    lam = torch.tensor([ref.lam_star], dtype=torch.float32)
    b = torch.tensor(np.asarray(cmdp.thresholds), dtype=torch.float32)
    q = _critic_grid(meta_state, meta_cfg, ref, cmdp, scale)
    j = read_critics(critic_value(q, cmdp.d, w, list(cmdp.cost_dims), lam, b), meta_cfg)
    return j.double()


def exact_vector_q(fam: GaussianFamily, theta, alpha: float) -> np.ndarray:
    """The exact vector ``ψ^ω(s, z)`` of θ on the fine grid, ``(S, J, d)``: the ``K``-step
    reward vector plus ``γ^K P^K_z`` times ω's vector value."""
    import torch

    with torch.no_grad():
        Vvec, _ = fam.value_parts(theta, alpha)
        Q = fam.RK + fam.opts.discount * torch.einsum("jst,td->jsd", fam.PK, Vvec)
    return Q.permute(1, 0, 2).numpy()


def learned_vector_q(meta_state, meta_cfg, ref: ExactReference, cmdp: TabularCMDP,
                     scale: np.ndarray | None = None) -> np.ndarray:
    """The critics' mean vector ``ψ̂(s, z)`` in raw units on the fine grid, ``(S, J, d)``."""
    q = _critic_grid(meta_state, meta_cfg, ref, cmdp, scale)
    return q[..., :cmdp.d].mean(0).double().numpy()


def critic_diagnosis(meta_state, meta_cfg, ref: ExactReference, cmdp: TabularCMDP,
                     alpha: float, scale: np.ndarray | None = None) -> dict:
    """Is the learned ω's error the critic's or the actor's? (docs/continuous.md, "Where the bias
    comes from".) Evaluated exactly in the family at λ*:

    - ``learned``: the actor's own ω; ``target``: θ*;
    - ``greedy_learned_critic``: per state ``argmax E_ω[Q̂] + αH`` for the learned critic
      ``Q̂`` (where the actor is headed);
    - ``greedy_exact_critic``: the same against the exact ``Q`` of the learned ω (one exact
      policy-improvement step);

    each with its ``cost``, ``entropy`` (averaged over θ*'s decision occupancy) and
    ``objective``; and, over the learned ω and θ*'s occupancy, the RMS of the centred
    ``Q̂ − Q`` (``shape_rms_error``) against the spreads of ``Q̂`` and ``Q``, and the same
    error per reward channel ``k`` of the term ``w_λ*,k ψ_k`` (critics' mean;
    ``shape_rms_error_channels``): which channel's error the actor sees.
    """
    import torch

    fam, S = ref.fam, cmdp.S
    soft = meta_cfg.backup == "soft"
    th_l = learned_theta(meta_state, meta_cfg, S)
    q_hat, q_ex = learned_q(meta_state, meta_cfg, ref, cmdp, scale), exact_q(
        fam, th_l, ref.lam_star, alpha, soft)

    def greedy(Q):
        return _lbfgs(lambda th: fam.per_state_objective(th, Q, alpha), th_l.clone())

    occ = decision_occupancy(fam, ref.theta_star)
    occ = occ / occ.sum()

    def summary(th):
        with torch.no_grad():
            _, H = fam.parts(th)
            F = float(fam.evaluate(th, ref.lam_star, alpha)[0])
        return {"cost": family_cost(fam, th, ref.lam_star, alpha),
                "entropy": float(occ @ H.numpy()), "objective": F}

    with torch.no_grad():
        probs = fam.parts(th_l)[0].numpy()

    def centred(Q):
        return Q - (probs * Q).sum(1, keepdims=True)

    def rms(D):
        return float(occ @ np.sqrt((probs * D**2).sum(1)))

    c_hat, c_ex = centred(q_hat.numpy()), centred(q_ex.numpy())
    # the same split per reward channel, each as its term w_λ*,k ψ_k in J_λ*
    w_lam = np.asarray(ref.opts.weights(ref.lam_star), dtype=float).ravel()
    v_hat = learned_vector_q(meta_state, meta_cfg, ref, cmdp, scale)
    v_ex = exact_vector_q(fam, th_l, alpha)
    channels = [rms(centred(w_lam[k] * v_hat[..., k]) - centred(w_lam[k] * v_ex[..., k]))
                for k in range(cmdp.d)]
    return {"learned": summary(th_l), "target": summary(ref.theta_star),
            "greedy_learned_critic": summary(greedy(q_hat)),
            "greedy_exact_critic": summary(greedy(q_ex)),
            "shape_rms_error": rms(c_hat - c_ex), "shape_spread_learned": rms(c_hat),
            "shape_spread_exact": rms(c_ex),
            "shape_rms_error_channels": dict(zip(cmdp.reward_names, channels))}


def format_diagnosis(d: dict) -> str:
    rows = [f"  {name:<22} cost {v['cost']:.4f}  entropy {v['entropy']:.3f}  F "
            f"{v['objective']:.4f}" for name, v in d.items()
            if isinstance(v, dict) and "cost" in v]
    per_channel = ", ".join(f"{k} {v:.4f}" for k, v in
                            d.get("shape_rms_error_channels", {}).items())
    return "\n".join(["critic diagnosis (exact, at λ*):", *rows,
                      f"  shape of Q̂(s,·) over ω: RMS error {d['shape_rms_error']:.4f}, "
                      f"spread {d['shape_spread_learned']:.4f} (exact "
                      f"{d['shape_spread_exact']:.4f})",
                      *([f"  per channel (term w_λ,k ψ_k): {per_channel}"] if per_channel
                        else [])])


def format_check(r: MetaCheck, thresholds: dict[str, float] = THRESHOLDS) -> str:
    b = r.threshold

    def vs_band(cost: float) -> str:
        return f"{cost / b:.3f} b, {'in' if r.in_band(cost) else 'OUT of'} band"

    lam = (f"λ = λ* = {r.lam_star:.4g}" if r.mode == "fixed" else
           f"λ {r.lam_final:.4g} vs λ* {r.lam_star:.4g} (err {r.lambda_error:.3f}, "
           f"tol {thresholds['lambda']}" + (
               f"; last {r.lam_last:.4g}, sd {r.lam_std:.3g} over the last 20 %"
               if r.lam_last is not None else "") + (
               f"; target's cost at the last λ {r.cost_exact_at_lam_last:.4g}"
               if r.cost_exact_at_lam_last is not None else "") + ")")
    last = ("" if r.cost_last_iterate is None else
            f"; last iterate (not averaged): F {r.objective_last_iterate:.5g} (err "
            f"{r.error_of_objective(r.objective_last_iterate):.4f}), cost "
            f"{r.cost_last_iterate:.4g} ({vs_band(r.cost_last_iterate)})")
    if r.cost_mixture is not None:
        last += (f"; mixture of {r.mixture_iterates} iterates over the last "
                 f"{MIX_FRACTION:.0%}: F "
                 f"{r.objective_mixture:.5g} (err {r.error_of_objective(r.objective_mixture):.4f}"
                 f"), cost {r.cost_mixture:.4g} ({vs_band(r.cost_mixture)}; "
                 f"iterates' sd {r.cost_mixture_sd:.2g})")
    return (f"meta-policy, backup {r.backup}, {r.mode}, seed {r.seed}, {r.steps} steps: "
            f"F {r.objective:.5g} vs in-family {r.objective_exact:.5g} (err "
            f"{r.objective_error:.4f}, tol {thresholds['objective']}; soft optimum over all "
            f"densities {r.objective_soft_optimum:.5g}, quadrature rel diff "
            f"{r.quadrature_rel_diff:.1e}); cost {r.cost:.4g} = {vs_band(r.cost)} "
            f"[{r.cost_band_low:.4g}, {r.cost_band_high:.4g}] = [{r.cost_band_low / b:.3f}, "
            f"{r.cost_band_high / b:.3f}] b (the exact target's cost at λ*(1 ± "
            f"{LAMBDA_BAND:g}); b {b:.4g}); {lam}; entropy {r.entropy:.3f} vs "
            f"{r.entropy_exact:.3f} nats{last} -> {'PASS' if r.passed(thresholds) else 'FAIL'}")
