"""The exact Boltzmann meta-policy over a grid of scalarizations (docs/math.md §5–6).

On the option SMDP of :mod:`tabular.exact.options` (decisions every ``K`` steps, discount
``γ^K``), with Lagrangian weights ``w_λ = w_task + Σ_i λ_i e_{k_i}`` (so that
``w_λ·r = w_task·r − λ·c``, docs/math.md §1)::

    u_λ(s,z) = w_λ·R^K_z[s]
    soft:   Q_λ(s,z) = u_λ(s,z) + γ^K (P^K_z V_λ)(s)
            V_λ(s)   = α log Σ_z exp(Q_λ(s,z)/α)         ω_λ(z|s) = exp((Q_λ(s,z) − V_λ(s))/α)
    paper:  ω = softmax(J^ω_λ/α),  J^ω_λ(s,z) = w_λ·ψ^ω(s,z)   (ψ^ω: the vector critic of ω)

The constant ``λ·b`` of Eq. 3 shifts every ``z`` alike and is left out of ``Q`` and ``J``.
The vector critic of a meta-policy ``ω`` is
``ψ(s,z) = R^K_z[s] + γ^K Σ_{s'} P^K_z[s,s'] Σ_{z'} ω(z'|s') ψ(s',z')`` and its cost is
``C(ω) = −μ·Σ_z ω(z|·) ψ(·,z)[cost dims]``.

λ* (docs/math.md §6). The dual ``g(λ) = μ·V_λ + λ·b`` is convex with ``∂g/∂λ = b − C(ω_λ)``
(envelope theorem). ``λ* = 0`` if ``C(ω_0) ≤ b``; otherwise, with one constraint, the
root of ``C(ω_λ) = b`` found by bracketing and Brent's method (every step keeps a
sign-changing bracket; :func:`_bracketed_root`); with
several, L-BFGS-B on ``g`` over ``λ ≥ 0``. Infeasible when even the hard cost-minimising
switching policy over these options exceeds ``b`` (``min_cost``, by value iteration on
the SMDP).

Numerics. Grid points that share an option (:mod:`tabular.exact.options`) have equal ``Q``;
the solver works on the ``U`` distinct options with multiplicities ``n_u``
(``V = α log Σ_u n_u exp(Q_u/α)``), which is exact. Log-sum-exp keeps the backup stable
for α from 1e-3 to 1e3. The soft fixed point is found by value iteration (a ``γ^K``
contraction) with Anderson acceleration, safeguarded by falling back to the plain
backup whenever the residual grows; it stops when the Bellman residual
``‖T V − V‖_∞ ≤ tol`` (default 1e-9) *at the returned V*, from which ``Q`` and ``ω`` are
computed. Policy evaluation of ``ω`` (the critic ψ) is the same scheme on the linear map.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

from smorl.boltzmann import logsumexp
from smorl.conventions import lagrangian_weights
from tabular.exact.options import OptionModels, option_models
from tabular.model import TabularCMDP

BACKUPS = ("soft", "paper")
#: Default Bellman-residual tolerance of the soft solve and of policy evaluation.
TOL = 1e-9
#: Residual tolerance of the cost evaluations in the λ search (value error ≤ tol/(1−γ^K)).
COST_TOL = 1e-10
#: Anderson acceleration memory.
ANDERSON_M = 10
#: Anderson restarts (plain backup) when the residual grows by more than this factor.
RESET_FACTOR = 2.0
#: λ* is accepted when |C(ω_λ) − b| ≤ this (one constraint).
LAMBDA_COST_TOL = 1e-8
#: Bellman tolerance of the bracket-expansion solves of the λ search (their costs only
#: need the right sign); the root-finding steps and the answer use ``TOL``.
LOOSE_TOL = 1e-6
#: A loose bracket point whose |C − b| is below this fraction of ``C(ω_0)`` (> b when
#: the constraint binds) is re-solved exactly: too close to b to trust its sign.
LOOSE_MARGIN = 1e-3
#: Default backups per solve of :func:`solve_meta` (``max_iter``): soft and paper.
SOFT_MAX_ITER = 100_000
PAPER_MAX_ITER = 2000
#: A λ search that ends with ``max |C − b|`` above this (binding constraints) is
#: ``"incomplete"`` (the root finder's own target is :data:`LAMBDA_COST_TOL`).
LAMBDA_GAP_MAX = 1e-6
#: Largest λ tried before declaring that no finite λ reaches b.
LAMBDA_MAX = 1e9


# ------------------------------------------------------------ fixed points
def _anderson(
    T: Callable[[np.ndarray], tuple[np.ndarray, object]],
    x0: np.ndarray,
    tol: float,
    max_iter: int,
    m: int = ANDERSON_M,
) -> tuple[np.ndarray, object, float, int]:
    """Fixed point of the sup-norm contraction ``T`` by safeguarded Anderson acceleration.

    ``T(x)`` returns ``(T x, aux)``. Returns ``(x, aux(x), ‖T x − x‖_∞, iterations)`` for
    the first iterate whose residual is ``≤ tol`` (or the best one after ``max_iter``).
    """
    x = np.asarray(x0, dtype=float).copy()
    F: list[np.ndarray] = []
    G: list[np.ndarray] = []
    best = (np.inf, x, None)
    prev_res = np.inf
    for it in range(1, max_iter + 1):
        g, aux = T(x)
        f = g - x
        res = float(np.max(np.abs(f))) if f.size else 0.0
        if res < best[0]:
            best = (res, x, aux)
        if res <= tol:
            return x, aux, res, it
        if res > RESET_FACTOR * prev_res:  # acceleration misbehaved: restart from the plain backup
            F.clear()
            G.clear()
        prev_res = res
        F.append(f.ravel())
        G.append(g.ravel())
        if len(F) > m + 1:
            F.pop(0)
            G.pop(0)
        if len(F) >= 2:
            dF = np.diff(np.stack(F, axis=1), axis=1)
            dG = np.diff(np.stack(G, axis=1), axis=1)
            # least squares min ‖f − dF·c‖ by the (regularised) normal equations: dF has
            # ≤ m columns, and LAPACK's SVD-based lstsq is far slower for tall thin dF
            gram = dF.T @ dF
            gram[np.diag_indices_from(gram)] += 1e-14 * np.trace(gram) + 1e-300
            try:
                coef = np.linalg.solve(gram, dF.T @ f.ravel())
            except np.linalg.LinAlgError:
                coef = np.zeros(dF.shape[1])
            x = (g.ravel() - dG @ coef).reshape(g.shape)
        else:
            x = g
    return best[1], best[2], best[0], max_iter


def _backup_weights(cmdp: TabularCMDP, lam: np.ndarray) -> np.ndarray:
    return lagrangian_weights(cmdp.w_task, cmdp.cost_dims, np.atleast_1d(lam))


def _log_mult(models: OptionModels) -> np.ndarray:
    return np.log(models.multiplicity.astype(float))[:, None]


@dataclass(frozen=True)
class SoftSolution:
    """The soft fixed point for one λ (on the distinct options).

    Attributes:
        v: ``(S,)`` ``V_λ``.
        q: ``(U, S)`` ``Q_λ`` per distinct option.
        omega_u: ``(U, S)`` total probability of each option class (``Σ_u = 1``).
        residual: ``‖T V − V‖_∞`` at ``v``.
        iterations: backups used.
    """

    v: np.ndarray
    q: np.ndarray
    omega_u: np.ndarray
    residual: float
    iterations: int


def soft_solve(
    cmdp: TabularCMDP,
    models: OptionModels,
    alpha: float,
    lam: np.ndarray | float = 0.0,
    v0: np.ndarray | None = None,
    tol: float = TOL,
    max_iter: int = 100_000,
) -> SoftSolution:
    """Soft value iteration on the option SMDP (module docstring), to ``‖TV − V‖_∞ ≤ tol``."""
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    u = models.RK @ _backup_weights(cmdp, lam)  # (U, S)
    lm = _log_mult(models)
    gk = models.discount

    def T(V):
        Q = u + gk * models.apply_PK(V)
        return alpha * logsumexp(Q / alpha + lm, axis=0), Q

    V0 = np.zeros(models.S) if v0 is None else np.asarray(v0, float)
    v, Q, res, it = _anderson(T, V0, tol, max_iter)
    if Q is None:
        _, Q = T(v)
    omega_u = np.exp(Q / alpha + lm - (v / alpha)[None, :])
    omega_u /= omega_u.sum(axis=0, keepdims=True)
    return SoftSolution(v=v, q=Q, omega_u=omega_u, residual=res, iterations=it)


def evaluate_meta(
    models: OptionModels,
    omega_u: np.ndarray,
    dims: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    tol: float = 1e-11,
    max_iter: int = 100_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Policy evaluation of ``ω`` on the option SMDP.

    Args:
        models: option models.
        omega_u: ``(U, S)`` probability of each option class.
        dims: reward dimensions to evaluate (default all ``d``).
        v0: optional warm start ``(S, len(dims))``.
        tol: sup-norm residual of the linear fixed point.

    Returns:
        ``(V, psi)``: ``V`` ``(S, k)`` state values ``Σ_z ω ψ`` and ``psi`` ``(U, S, k)``
        the vector critic ``ψ`` per option, for the ``k`` chosen dimensions.
    """
    dims = np.arange(models.d) if dims is None else np.atleast_1d(dims).astype(int)
    RK = models.RK[:, :, dims]
    r = np.einsum("us,usk->sk", omega_u, RK)
    gk = models.discount

    def T(V):
        return r + gk * np.einsum("us,usk->sk", omega_u, models.apply_PK(V)), None

    V0 = np.zeros_like(r) if v0 is None else np.asarray(v0, float).reshape(r.shape)
    V, _, _, _ = _anderson(T, V0, tol, max_iter)
    psi = RK + gk * models.apply_PK(V)
    return V, psi


def meta_costs(cmdp: TabularCMDP, models: OptionModels, omega_u: np.ndarray,
               v0: np.ndarray | None = None,
               tol: float = COST_TOL) -> tuple[np.ndarray, np.ndarray]:
    """``C(ω) = −μ·V^ω[:, cost dims]`` ``(m,)`` and the cost-dim state values ``(S, m)``
    (policy evaluation to residual ``tol``)."""
    V, _ = evaluate_meta(models, omega_u, cmdp.cost_dims, v0=v0, tol=tol)
    return -(cmdp.mu @ V), V


def dual(cmdp: TabularCMDP, models: OptionModels, alpha: float, lam: np.ndarray | float,
         v0: np.ndarray | None = None) -> tuple[float, np.ndarray, SoftSolution]:
    """The soft dual ``g(λ) = μ·V_λ + λ·b`` and its gradient ``b − C(ω_λ)``."""
    lam = np.atleast_1d(np.asarray(lam, float))
    sol = soft_solve(cmdp, models, alpha, lam, v0=v0)
    C, _ = meta_costs(cmdp, models, sol.omega_u)
    return float(cmdp.mu @ sol.v + lam @ cmdp.thresholds), cmdp.thresholds - C, sol


# ------------------------------------------------------------------ paper
@dataclass(frozen=True)
class PaperSolution:
    """The damped fixed point ``ω = softmax(J^ω/α)`` for one λ.

    Attributes:
        omega_u: ``(U, S)``; q: ``(U, S)`` ``J^ω_λ``; v: ``(S,)`` ``Σ ω J``;
        residual: ``max |ω − softmax(J^ω/α)|``; iterations; converged.
    """

    v: np.ndarray
    q: np.ndarray
    omega_u: np.ndarray
    residual: float
    iterations: int
    converged: bool


def paper_solve(
    cmdp: TabularCMDP,
    models: OptionModels,
    alpha: float,
    lam: np.ndarray | float = 0.0,
    omega0: np.ndarray | None = None,
    damping: float = 0.5,
    tol: float = 1e-8,
    max_iter: int = 2000,
    warn: bool = True,
) -> PaperSolution:
    """The paper's fixed point (docs/math.md §6 "paper") by damped iteration.

    ``ω ← (1 − η) ω + η softmax(J^ω_λ/α)`` with ``J^ω_λ = w_λ·ψ^ω`` evaluated exactly each
    step; ``η = damping``. Not guaranteed to converge or to be unique: ``warnings.warn``
    when the residual is still above ``tol`` after ``max_iter`` steps.
    """
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    w = _backup_weights(cmdp, lam)
    lm = _log_mult(models)
    U, S = models.n_options, models.S
    omega = np.exp(lm) * np.ones((U, S))
    omega /= omega.sum(axis=0, keepdims=True)
    if omega0 is not None:
        omega = np.asarray(omega0, float).copy()
    Vw = None
    res = np.inf
    J = np.zeros((U, S))
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (used after the loop)
        Vv, psi = evaluate_meta(models, omega, v0=Vw)
        Vw = Vv
        J = psi @ w
        target = np.exp(J / alpha + lm - logsumexp(J / alpha + lm, axis=0)[None, :])
        res = float(np.max(np.abs(target - omega)))
        if res <= tol:
            break
        omega = (1 - damping) * omega + damping * target
    converged = res <= tol
    if not converged and warn:
        warnings.warn(
            f"paper backup did not converge: residual {res:.3g} > {tol:g} after {max_iter} "
            f"damped steps (damping {damping}); try a smaller damping",
            RuntimeWarning, stacklevel=2,
        )
    return PaperSolution(v=(omega * J).sum(axis=0), q=J, omega_u=omega, residual=res,
                         iterations=it, converged=converged)


# ------------------------------------------------------------- min cost
def min_cost(cmdp: TabularCMDP, models: OptionModels, tol: float = 1e-11) -> np.ndarray:
    """``(m,)`` the least cost ``C_i`` of any switching policy over these options (hard VI)."""
    out = []
    gk = models.discount
    for k in cmdp.cost_dims:
        u = models.RK[:, :, k]  # −c^K: maximise

        def T(V, u=u):
            Q = u + gk * models.apply_PK(V)
            return Q.max(axis=0), Q

        v, Q, _, _ = _anderson(T, np.zeros(models.S), tol, 100_000)
        if Q is None:
            _, Q = T(v)
        omega = np.zeros_like(Q)
        omega[np.argmax(Q, axis=0), np.arange(models.S)] = 1.0
        V, _ = evaluate_meta(models, omega, [k])
        out.append(-(cmdp.mu @ V[:, 0]))
    return np.array(out)


# ---------------------------------------------------------------- result
@dataclass(frozen=True)
class MetaSolution:
    """The exact meta-policy at ``λ*`` (or at a given λ).

    Attributes:
        status: ``"optimal"``, ``"infeasible"`` (then ``omega`` is the λ → large solve) or
            ``"incomplete"``: a limit (``max_iter``, ``time_limit``) stopped a backup solve
            or the λ search before its tolerance; ``stop_reason`` says which, and
            ``value_error_bound`` / ``cost_gap`` bound how far the answer is. Read it:
            :meth:`require_optimal` raises unless it is ``"optimal"``.
        message: what happened, in words.
        backup: ``"soft"`` or ``"paper"``.
        alpha, K: the temperature and option length.
        z: ``(nz, d)`` the grid.
        lam: ``(m,)`` λ (λ* when searched).
        omega: ``(S, nz)`` ``ω(z|s)``.
        q: ``(S, nz)`` ``Q_λ`` (soft) or ``J^ω_λ`` (paper), without the constant ``λ·b``.
        v: ``(S,)`` soft value ``V_λ`` (soft) or ``Σ_z ω J`` (paper).
        psi: ``(S, nz, d)`` the vector critic ``ψ(s, z)`` of ``ω``.
        state_values: ``(S, d)`` ``Σ_z ω(z|s) ψ(s, z)``.
        values: ``(d,)`` ``μ·state_values``.
        costs: ``(m,)`` ``C(ω)``.
        entropy: ``(S,)`` ``H(ω(·|s))`` in nats over the grid.
        residual: soft: the Bellman residual ``‖TV − V‖_∞``; paper: ``max |ω − softmax(J/α)|``.
        iterations: backups (soft) or damped steps (paper) of the final solve.
        lambda_evaluations: solves spent on the λ search.
        min_cost: ``(m,)`` least achievable cost with these options (``None`` if not needed).
        option_of_z: ``(nz,)`` the distinct option of each grid point.
        stop_reason: the limit or failure behind ``"incomplete"`` (else ``None``).
        value_error_bound: soft backup: ``residual / (1 − γ^K)``, a bound on the sup-norm
            distance of ``v`` to the exact soft value at this λ (the soft backup is a
            ``γ^K``-contraction); paper backup: ``nan`` (no such bound).
        cost_gap: ``max_i |C_i − b_i|`` over the binding constraints at the returned λ
            (``0`` when λ is given or slack).
    """

    status: str
    message: str
    backup: str
    alpha: float
    K: int
    z: np.ndarray
    lam: np.ndarray
    omega: np.ndarray
    q: np.ndarray
    v: np.ndarray
    psi: np.ndarray
    state_values: np.ndarray
    values: np.ndarray
    costs: np.ndarray
    entropy: np.ndarray
    residual: float
    iterations: int
    lambda_evaluations: int
    min_cost: np.ndarray | None
    option_of_z: np.ndarray
    stop_reason: str | None = None
    value_error_bound: float = 0.0
    cost_gap: float = 0.0

    def require_optimal(self) -> MetaSolution:
        """This solution if it is exact; ``RuntimeError`` naming the limit otherwise."""
        if self.status != "optimal":
            raise RuntimeError(f"meta-policy {self.status}: {self.stop_reason or self.message}")
        return self

    def decision_occupancy(self, cmdp: TabularCMDP, models: OptionModels) -> np.ndarray:
        """``(S,)`` discounted decision-state occupancy ``Σ_n γ^{Kn} Pr(s_{Kn} = s)``."""
        omega_u = _omega_u_from_z(self.omega, models)
        y = cmdp.mu.copy()
        tot = np.zeros_like(y)
        gk = models.discount
        for _ in range(100_000):
            tot += y
            y = gk * models.apply_PK_T(omega_u * y[None, :])
            if y.sum() < 1e-14 * tot.sum():
                break
        return tot


def _omega_u_from_z(omega: np.ndarray, models: OptionModels) -> np.ndarray:
    out = np.zeros((models.n_options, omega.shape[0]))
    np.add.at(out, models.option_of_z, omega.T)
    return out


def _expand(cmdp: TabularCMDP, models: OptionModels, backup: str, alpha: float,
            lam: np.ndarray, sol, status: str, message: str, n_eval: int,
            mc: np.ndarray | None, cost_values: np.ndarray | None = None) -> MetaSolution:
    """The :class:`MetaSolution` of ``sol``. ``cost_values`` ``(S, m)``: the cost dims'
    state values of ``sol.omega_u`` already evaluated to ``COST_TOL`` (by the λ search):
    reused, so only the other dims are evaluated here and ``costs`` is the ``C`` the
    search saw."""
    oz = models.option_of_z
    mult = models.multiplicity.astype(float)
    if cost_values is None or cmdp.m == 0:
        V, psi_u = evaluate_meta(models, sol.omega_u)
    else:
        cd = np.asarray(cmdp.cost_dims, dtype=int)
        rest = np.setdiff1d(np.arange(models.d), cd)
        V = np.empty((models.S, models.d))
        psi_u = np.empty((models.n_options, models.S, models.d))
        V[:, cd] = cost_values
        psi_u[:, :, cd] = models.RK[:, :, cd] + models.discount * models.apply_PK(cost_values)
        if rest.size:
            V[:, rest], psi_u[:, :, rest] = evaluate_meta(models, sol.omega_u, rest)
    omega = (sol.omega_u / mult[:, None])[oz].T  # (S, nz)
    with np.errstate(divide="ignore", invalid="ignore"):
        plogp = np.where(sol.omega_u > 0, sol.omega_u * np.log(
            np.where(sol.omega_u > 0, sol.omega_u / mult[:, None], 1.0)), 0.0)
    entropy = -plogp.sum(axis=0)
    values = cmdp.mu @ V
    return MetaSolution(
        status=status, message=message, backup=backup, alpha=float(alpha), K=models.K,
        z=models.Z, lam=np.atleast_1d(np.asarray(lam, float)), omega=omega,
        q=sol.q[oz].T, v=sol.v, psi=np.transpose(psi_u[oz], (1, 0, 2)), state_values=V,
        values=values, costs=-values[cmdp.cost_dims], entropy=entropy,
        residual=float(sol.residual), iterations=int(sol.iterations),
        lambda_evaluations=n_eval, min_cost=mc, option_of_z=oz,
    )


# -------------------------------------------------------------------- λ*
class _RootFound(Exception):
    """Raised inside :func:`_bracketed_root` to stop the search at an accepted point."""


def _bracketed_root(f: Callable[[float], float], lo: float, flo: float, hi: float, fhi: float,
                    ftol: float, max_iter: int = 200) -> float:
    """A root of the decreasing ``f`` in ``[lo, hi]`` (``f(lo) > 0 ≥ f(hi)``).

    Brent's method (``scipy.optimize.brentq``: inverse quadratic interpolation and secant
    steps inside a sign-changing bracket, bisection whenever they do not shrink it fast
    enough), stopped at the first point with ``|f| ≤ ftol`` or when the bracket is at
    floating-point width. The known end values are not re-evaluated.
    """
    if abs(fhi) <= ftol:
        return hi

    def g(x: float) -> float:
        if x == lo:
            return flo
        if x == hi:
            return fhi
        fx = f(x)
        if abs(fx) <= ftol:
            raise _RootFound(x)
        return fx

    try:
        # disp=False: after max_iter Brent returns its last iterate instead of raising
        x, _ = optimize.brentq(g, lo, hi, xtol=4 * np.finfo(float).tiny,
                               rtol=4 * np.finfo(float).eps, maxiter=max_iter,
                               full_output=True, disp=False)
        return float(x)
    except _RootFound as found:
        return float(found.args[0])


def solve_meta(
    cmdp: TabularCMDP,
    Z: np.ndarray,
    K: int,
    alpha: float,
    backup: str = "soft",
    lam: np.ndarray | float | None = None,
    models: OptionModels | None = None,
    tol: float = TOL,
    max_iter: int | None = None,
    time_limit: float | None = None,
) -> MetaSolution:
    """The exact meta-policy ``ω_λ*`` (docs/math.md §6), or ``ω_λ`` for a given ``lam``.

    Args:
        cmdp: the CMDP.
        Z: ``(nz, d)`` grid in ``[0, 1]^d``.
        K: option length.
        alpha: temperature ``α > 0``.
        backup: ``"soft"`` (default) or ``"paper"``.
        lam: fixed multipliers; ``None`` searches λ*.
        models: precomputed :func:`~tabular.exact.options.option_models` (else built, cached).
        tol: Bellman-residual tolerance of the soft solve.
        max_iter: backups per solve (default :data:`SOFT_MAX_ITER` soft,
            :data:`PAPER_MAX_ITER` paper).
        time_limit: seconds for the whole λ search (``None``: no limit), checked before
            each solve.

    Returns:
        :class:`MetaSolution` (``status="infeasible"`` with ``min_cost`` if no λ reaches b;
        ``"incomplete"`` if a solve ended above its tolerance or a limit stopped the
        search: the closest λ found so far is returned, with ``stop_reason``).
    """
    if backup not in BACKUPS:
        raise ValueError(f"backup must be one of {BACKUPS}, got {backup!r}")
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    models = option_models(cmdp, Z, K) if models is None else models
    m = cmdp.m
    b = cmdp.thresholds
    # exact_cv_of: the solution whose cost values "cv" are exact (reused by _expand)
    state: dict = {"v": None, "omega": None, "cv": None, "n": 0, "lam": None,
                   "exact_cv_of": None, "best": None}
    n_iter = max_iter if max_iter is not None else (
        SOFT_MAX_ITER if backup == "soft" else PAPER_MAX_ITER)
    if isinstance(n_iter, bool) or not isinstance(n_iter, (int, np.integer)) or n_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    if time_limit is not None and not (np.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    t_end = None if time_limit is None else time.perf_counter() + float(time_limit)

    def solve_at(lv: np.ndarray, loose: bool | float = False):
        if t_end is not None and time.perf_counter() >= t_end and state["best"] is not None:
            raise _Stopped(f"time_limit = {time_limit:g} s")
        state["n"] += 1
        t = loose if isinstance(loose, float) else (LOOSE_TOL if loose else tol)
        if backup == "soft":
            v0 = state["v"]
            if v0 is not None and state["cv"] is not None:
                # first-order warm start: ∂V_λ/∂λ_i is the value of reward dim k_i under ω_λ
                v0 = v0 + state["cv"] @ (lv - state["lam"])
            sol = soft_solve(cmdp, models, alpha, lv, v0=v0, tol=max(tol, t), max_iter=n_iter)
            state["v"] = sol.v
        else:
            sol = paper_solve(cmdp, models, alpha, lv, omega0=state["omega"], warn=False,
                              max_iter=n_iter)
            state["omega"] = sol.omega_u
        # a loose solve's cost only needs the accuracy of its ω: evaluate it to the same
        # residual (an exact solve's to COST_TOL)
        ctol = COST_TOL if backup == "paper" or t <= tol else max(COST_TOL, t)
        C, cv = meta_costs(cmdp, models, sol.omega_u, v0=state["cv"], tol=ctol)
        state["cv"], state["lam"] = cv, np.array(lv, dtype=float)
        state["exact_cv_of"] = sol if ctol == COST_TOL else None
        gap = float(np.max(np.abs(C - b))) if m else 0.0
        if t <= tol and (state["best"] is None or gap < state["best"][0]):
            state["best"] = (gap, np.array(lv, dtype=float), sol)
        return sol, C

    def finish(lv, sol, status, message, mc=None, binding=False):
        stop = None
        if status == "optimal" and backup == "paper" and not getattr(sol, "converged", True):
            stop = (f"paper backup not converged in max_iter = {n_iter} damped steps: "
                    f"residual {sol.residual:.3g}")
        elif status == "optimal" and backup == "soft" and sol.residual > tol:
            stop = f"soft backup above tol after max_iter = {n_iter} backups"
        cv = state["cv"] if state["exact_cv_of"] is sol else None
        out = _expand(cmdp, models, backup, alpha, lv, sol, status, message, state["n"], mc,
                      cost_values=cv)
        gap = float(np.max(np.abs(out.costs - b))) if (binding and m) else 0.0
        if status == "optimal" and binding and gap > LAMBDA_GAP_MAX:
            stop = stop or f"λ search ended with |C − b| = {gap:.3g}"
        vbound = (float(sol.residual) / (1.0 - models.discount) if backup == "soft"
                  else float("nan"))
        return replace(out, status="incomplete" if stop else status, stop_reason=stop,
                       value_error_bound=vbound, cost_gap=gap)

    try:
        return _search(cmdp, models, alpha, backup, lam, m, b, tol, solve_at, finish, state)
    except _Stopped as stop:
        _, lv, sol = state["best"]
        out = finish(lv, sol, "optimal", "stopped by the time limit", binding=True)
        return replace(out, status="incomplete", stop_reason=str(stop))


class _Stopped(Exception):
    """A limit of :func:`solve_meta` was reached."""


def _search(cmdp, models, alpha, backup, lam, m, b, tol, solve_at, finish, state):
    """The λ search of :func:`solve_meta` (``solve_at(λ) → (solution, C)``)."""

    if lam is not None or m == 0:
        lv = np.zeros(m) if lam is None else np.broadcast_to(np.asarray(lam, float), (m,)).copy()
        if np.any(lv < 0):
            raise ValueError(f"lambda must be >= 0, got {lv.tolist()}")
        sol, _ = solve_at(lv)
        return finish(lv, sol, "optimal", "fixed λ" if m else "no constraints")

    lv0 = np.zeros(m)
    sol0, C0 = solve_at(lv0)
    if np.all(b >= C0):
        return finish(lv0, sol0, "optimal", "constraint slack at λ = 0: λ* = 0")
    mc = min_cost(cmdp, models)
    if np.any(mc > b + 1e-12 * np.maximum(1.0, b)):
        return finish(lv0, sol0, "infeasible",
                      "even the cost-minimising switching policy over these options exceeds b",
                      mc)
    if m == 1:
        lo, hi = 0.0, 1.0
        cache: dict[float, tuple] = {0.0: (sol0, C0)}
        loose: set[float] = set()  # bracket points solved to LOOSE_TOL only
        while True:
            s_hi, C_hi = solve_at(np.array([hi]), loose=True)
            if abs(C_hi[0] - b[0]) < LOOSE_MARGIN * C0[0]:
                s_hi, C_hi = solve_at(np.array([hi]))  # too close to call: solve exactly
            else:
                loose.add(hi)
            cache[hi] = (s_hi, C_hi)
            if C_hi[0] <= b[0]:
                break
            lo, hi = hi, hi * 4.0
            if hi > LAMBDA_MAX:
                return finish(np.array([lo]), cache[lo][0], "infeasible",
                              f"no λ ≤ {LAMBDA_MAX:g} reaches b with α = {alpha:g}", mc)

        best = [min(abs(float(v[1][0] - b[0])) for v in cache.values())]

        def f(x: float) -> float:
            if x not in cache:
                # Bellman tolerance 1e-3 × the smallest |C − b| so far: early steps are
                # cheap, and the steps that decide the root are solved to ``tol``
                t = float(np.clip(1e-3 * best[0], tol, LOOSE_TOL))
                cache[x] = solve_at(np.array([x]), loose=t)
                fx = abs(float(cache[x][1][0] - b[0]))
                if t > tol and fx <= 10 * LAMBDA_COST_TOL:
                    cache[x] = solve_at(np.array([x]))
                elif t > tol:
                    loose.add(x)
                best[0] = min(best[0], abs(float(cache[x][1][0] - b[0])))
            return float(cache[x][1][0] - b[0])

        root = _bracketed_root(f, lo, f(lo), hi, f(hi), LAMBDA_COST_TOL)
        if root in loose or root not in cache:
            cache[root] = solve_at(np.array([root]))
        sol, C = cache[root]
        return finish(np.array([root]), sol, "optimal",
                      f"λ* by bracketed root finding: C − b = {C[0] - b[0]:.3g}", mc,
                      binding=True)

    # several constraints: minimise the convex dual over λ ≥ 0
    last: dict = {}

    def g_and_grad(x):
        sol, C = solve_at(np.maximum(x, 0.0))
        last["sol"], last["x"] = sol, np.maximum(x, 0.0)
        return float(cmdp.mu @ sol.v + np.maximum(x, 0.0) @ b), b - C

    res = optimize.minimize(g_and_grad, np.ones(m), jac=True, method="L-BFGS-B",
                            bounds=[(0.0, LAMBDA_MAX)] * m,
                            options=dict(ftol=1e-15, gtol=1e-10, maxiter=500))
    lv = np.maximum(res.x, 0.0)
    if not np.array_equal(last.get("x"), lv):
        g_and_grad(lv)
    C_end, _ = meta_costs(cmdp, models, last["sol"].omega_u, v0=state["cv"])
    if np.any(C_end - b > 1e-6 * np.maximum(1.0, b)):
        # each constraint alone is reachable (checked above) but not all at once
        return finish(lv, last["sol"], "infeasible",
                      f"the dual diverges: no λ reaches all of b jointly ({res.message}); "
                      "min_cost is per constraint", mc)
    return finish(lv, last["sol"], "optimal", f"dual minimisation: {res.message}", mc,
                  binding=True)


def alpha_sweep(cmdp: TabularCMDP, Z: np.ndarray, K: int, alphas: np.ndarray,
                backup: str = "soft") -> dict[str, np.ndarray]:
    """λ*, cost and mean entropy of ``ω_λ*`` against α (plot (d)).

    Returns a dict of ``(len(alphas),)`` arrays: ``alpha``, ``lambda`` (first constraint,
    ``nan`` if infeasible), ``cost`` (first constraint), ``entropy_mean`` (decision-
    occupancy weighted), ``entropy_min``, ``entropy_max``, ``task`` (``w_task·V``) and
    ``cost_lambda0`` (first constraint's cost of the unconstrained ``ω_0``).
    """
    models = option_models(cmdp, Z, K)
    out: dict[str, list] = {k: [] for k in ("alpha", "lambda", "cost", "entropy_mean",
                                            "entropy_min", "entropy_max", "task",
                                            "cost_lambda0")}
    for a in alphas:
        sol = solve_meta(cmdp, Z, K, float(a), backup=backup, models=models)
        occ = sol.decision_occupancy(cmdp, models)
        out["alpha"].append(float(a))
        out["lambda"].append(float(sol.lam[0]) if sol.status == "optimal" and cmdp.m else np.nan)
        out["cost"].append(float(sol.costs[0]) if cmdp.m else np.nan)
        out["entropy_mean"].append(float(occ @ sol.entropy / occ.sum()))
        out["entropy_min"].append(float(sol.entropy.min()))
        out["entropy_max"].append(float(sol.entropy.max()))
        out["task"].append(float(cmdp.w_task @ sol.values))
        if cmdp.m:
            free = soft_solve(cmdp, models, float(a), np.zeros(cmdp.m))
            out["cost_lambda0"].append(float(meta_costs(cmdp, models, free.omega_u)[0][0]))
        else:
            out["cost_lambda0"].append(np.nan)
    return {k: np.array(v) for k, v in out.items()}
