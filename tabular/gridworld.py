"""Gridworld CMDPs: the corridor (tabular twin of the continuous task) and Garnet CMDPs.

Corridor (``corridor``)
    A corridor of ``length × width`` cells. Goals are the two end columns; the *active*
    goal is part of the state, ``s = (cell, g)`` with ``g = 0`` the left end (x = 0) and
    ``g = 1`` the right end (x = length−1). Episodes start uniformly in the left column
    heading right (``g = 1``). Obstacle cells are clustered in the middle columns (seeded
    random placement that keeps every free cell reachable) and are not states.

    Actions ``0: up (+y), 1: down (−y), 2: left (−x), 3: right (+x), 4: stay``. With
    probability ``slip`` the executed action is drawn uniformly from all five instead.
    A move into the outer wall leaves the agent in place; a move into an obstacle cell
    leaves it in place and is a *collision*. Entering the active goal column gives the
    goal reward and flips ``g`` (the task is continuing, discounted).

    Reward vector ``[goal, progress, energy, collision]`` (docs/math.md §1: higher is better):
    ``goal = goal_reward`` on reaching the active goal; ``progress = dist_g(x) −
    dist_g(x')``, the decrease of the shortest-path distance (around obstacles) to the
    active goal column; ``energy = −1`` for every commanded move (actions 0–3, slipped or
    not), 0 for stay; ``collision = −1`` on bumping into an obstacle (cost ``c = 1``).
    ``R[s,a]`` is the expectation over the slip. Cost dims ``(3,)``, ``w_task = e_0``.

    The layout is stored in ``extras`` for plotting: ``layout`` ``(width, length)`` with 1 on
    obstacles, ``state_xy`` ``(S, 2)``, ``state_goal`` ``(S,)``, ``grid_kind = "corridor"``.

Garnet (``garnet``)
    Random sparse CMDPs (Archibald et al. 1995): each ``(s, a)`` has ``branching`` random
    successors with Dirichlet(1) probabilities, rewards ``U[0, 1]``, cost dimensions
    storing ``−U[0, 1]`` costs.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from smorl.conventions import CORRIDOR_COST_DIMS, CORRIDOR_REWARD_NAMES, CORRIDOR_W_TASK
from tabular.model import TabularCMDP

#: Action displacements (dx, dy) in the order of the docstring.
MOVES = np.array([[0, 1], [0, -1], [-1, 0], [1, 0], [0, 0]], dtype=int)
ACTION_NAMES = ("up", "down", "left", "right", "stay")


def _bfs_to_column(free: np.ndarray, col: int) -> np.ndarray:
    """Shortest path length (4-neighbour moves through free cells) from each cell to
    column ``col``; ``inf`` on obstacle cells and cells that cannot reach it."""
    W, L = free.shape
    idx = np.arange(W * L).reshape(W, L)
    pairs = [
        (idx[:, :-1][free[:, :-1] & free[:, 1:]], idx[:, 1:][free[:, :-1] & free[:, 1:]]),
        (idx[:-1, :][free[:-1, :] & free[1:, :]], idx[1:, :][free[:-1, :] & free[1:, :]]),
    ]
    a = np.concatenate([p[0] for p in pairs])
    b = np.concatenate([p[1] for p in pairs])
    graph = sp.csr_matrix((np.ones(a.size), (a, b)), shape=(W * L, W * L))
    sources = idx[:, col][free[:, col]]
    if sources.size == 0:
        return np.full((W, L), np.inf)
    dist = csgraph.dijkstra(graph, directed=False, indices=sources, min_only=True, unweighted=True)
    dist = dist.reshape(W, L)
    dist[~free] = np.inf
    return dist


def corridor_layout(
    length: int, width: int, n_obstacles: int, rng: np.random.Generator, region: float = 0.34
) -> np.ndarray:
    """Obstacle mask ``(width, length)``: ``n_obstacles`` cells clustered in the centre.

    The cluster occupies the central ``region`` fraction of the columns and, when the
    corridor is wide enough, keeps a free margin of two rows along each wall
    (``width ≥ 7``; one row for ``4 ≤ width < 7``), so that a longer detour along a wall
    avoids the obstacles' neighbourhood. Redrawn until every free cell reaches both ends.
    """
    if length < 3 or width < 1:
        raise ValueError(f"corridor needs length >= 3 and width >= 1, got {length}x{width}")
    lo = max(1, round(length * (0.5 - region / 2)))
    hi = min(length - 1, max(lo + 1, round(length * (0.5 + region / 2))))
    margin = 2 if width >= 7 else (1 if width >= 4 else 0)
    cells = [(y, x) for x in range(lo, hi) for y in range(margin, width - margin)]
    if n_obstacles < 0 or n_obstacles > len(cells) - 1:
        raise ValueError(
            f"n_obstacles must be in [0, {len(cells) - 1}] for a {length}x{width} corridor, "
            f"got {n_obstacles}"
        )
    for _ in range(1000):
        mask = np.zeros((width, length), dtype=bool)
        for i in rng.choice(len(cells), size=n_obstacles, replace=False):
            mask[cells[i]] = True
        free = ~mask
        if np.all(np.isfinite(_bfs_to_column(free, 0)[free])) and np.all(
            np.isfinite(_bfs_to_column(free, length - 1)[free])
        ):
            return mask
    raise ValueError("could not place the obstacles without disconnecting the corridor")


def corridor(
    length: int = 12,
    width: int = 7,
    n_obstacles: int = 8,
    slip: float = 0.1,
    gamma: float = 0.95,
    threshold: float = 0.02,
    goal_reward: float = 10.0,
    seed: int = 0,
    layout: np.ndarray | None = None,
) -> TabularCMDP:
    """The corridor gridworld CMDP (see the module docstring).

    Args:
        length, width: corridor size in cells.
        n_obstacles: obstacle cells clustered in the centre (ignored if ``layout`` is given).
        slip: probability that the executed action is uniformly random.
        gamma: discount.
        threshold: ``b`` on the discounted collision cost.
        goal_reward: reward for reaching the active goal.
        seed: seeds the obstacle placement.
        layout: optional explicit obstacle mask ``(width, length)``.
    """
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must be in [0, 1], got {slip}")
    mask = (
        corridor_layout(length, width, n_obstacles, np.random.default_rng(seed))
        if layout is None
        else np.asarray(layout, dtype=bool)
    )
    if mask.shape != (width, length):
        raise ValueError(
            f"layout must have shape (width, length) = ({width}, {length}), got {mask.shape}"
        )
    free = ~mask
    ys, xs = np.nonzero(free.T.T)  # row-major over (y, x)
    order = np.lexsort((ys, xs))  # states ordered by x then y
    xs, ys = xs[order], ys[order]
    n_free = len(xs)
    cell_id = -np.ones((width, length), dtype=int)
    cell_id[ys, xs] = np.arange(n_free)
    dist = np.stack([_bfs_to_column(free, 0)[ys, xs], _bfs_to_column(free, length - 1)[ys, xs]])
    if not np.all(np.isfinite(dist)):
        raise ValueError("layout: some free cells cannot reach both end columns")
    S, A = 2 * n_free, 5
    goal_col = np.array([0, length - 1])

    # deterministic outcome of executing each move from each free cell
    nx = xs[:, None] + MOVES[None, :, 0]
    ny = ys[:, None] + MOVES[None, :, 1]
    inside = (nx >= 0) & (nx < length) & (ny >= 0) & (ny < width)
    nxc, nyc = np.clip(nx, 0, length - 1), np.clip(ny, 0, width - 1)
    hit = inside & mask[nyc, nxc]
    stay = ~inside | hit
    dest = np.where(stay, np.arange(n_free)[:, None], cell_id[nyc, nxc])  # (n_free, 5)

    # per (g, cell, executed move): next state, reward vector
    rows_next = np.empty((2, n_free, A), dtype=int)
    r_exec = np.zeros((2, n_free, A, 4))
    for g in (0, 1):
        reached = xs[dest] == goal_col[g]
        g_next = np.where(reached, 1 - g, g)
        rows_next[g] = g_next * n_free + dest
        r_exec[g, :, :, 0] = goal_reward * reached
        r_exec[g, :, :, 1] = dist[g][:, None] - dist[g][dest]
        r_exec[g, :, :, 3] = -hit.astype(float)

    # mix over slip: executed = intended w.p. 1−slip, else uniform over the 5
    mix = (1 - slip) * np.eye(A) + slip / A  # mix[intended, executed]
    R = np.einsum("ie,gsed->gsid", mix, r_exec).reshape(S, A, 4)
    R[:, :4, 2] -= 1.0  # energy: every commanded move
    src = np.repeat(np.arange(S * A), A)
    dst = np.broadcast_to(rows_next.reshape(S, 1, A), (S, A, A)).reshape(-1)
    prob = np.broadcast_to(mix[None], (S, A, A)).reshape(-1)
    P = sp.csr_matrix((prob, (src, dst)), shape=(S * A, S))
    P.sum_duplicates()

    mu = np.zeros(S)
    start = np.nonzero(xs == 0)[0]
    mu[1 * n_free + start] = 1.0 / len(start)
    state_xy = np.tile(np.stack([xs, ys], axis=1), (2, 1))
    state_goal = np.repeat([0, 1], n_free)
    extras = {
        "grid_kind": np.array("corridor"),
        "layout": mask.astype(np.int8),
        "state_xy": state_xy,
        "state_goal": state_goal,
        "slip": np.array(slip),
        "goal_reward": np.array(goal_reward),
    }
    return TabularCMDP.from_arrays(
        P,
        R,
        mu,
        gamma,
        CORRIDOR_COST_DIMS,
        [threshold],
        CORRIDOR_W_TASK,
        CORRIDOR_REWARD_NAMES,
        extras,
    )


def corridor_of_size(n_states: int, **kwargs) -> TabularCMDP:
    """A corridor with about ``n_states`` states (aspect ~5:1, obstacles ~10% of the middle)."""
    cells = max(n_states // 2, 6)
    width = max(1, round(np.sqrt(cells / 5)))
    length = max(3, round(cells / width))
    kwargs.setdefault("n_obstacles", max(0, int(0.1 * width * length / 3)))
    return corridor(length=length, width=width, **kwargs)


def garnet(
    n_states: int,
    n_actions: int,
    d: int = 3,
    n_costs: int = 1,
    branching: int = 3,
    gamma: float = 0.9,
    thresholds: float | np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> TabularCMDP:
    """A Garnet CMDP with ``d`` reward dims, the last ``n_costs`` of them costs.

    Thresholds default to 0 (use :func:`set_binding_thresholds` for interesting ones).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    S, A = n_states, n_actions
    k = min(branching, S)
    rows = np.repeat(np.arange(S * A), k)
    cols = np.concatenate([rng.choice(S, size=k, replace=False) for _ in range(S * A)])
    probs = rng.dirichlet(np.ones(k), size=S * A).ravel()
    P = sp.csr_matrix((probs, (rows, cols)), shape=(S * A, S))
    R = rng.random((S, A, d))
    cost_dims = np.arange(d - n_costs, d)
    R[:, :, cost_dims] *= -1.0
    mu = rng.dirichlet(np.ones(S))
    b = np.zeros(n_costs) if thresholds is None else np.broadcast_to(thresholds, (n_costs,))
    return TabularCMDP.from_arrays(P, R, mu, gamma, cost_dims, b, None, None)


def set_binding_thresholds(cmdp: TabularCMDP, fraction: float = 0.5) -> TabularCMDP:
    """Thresholds ``b_i = C_min,i + fraction·(C_free,i − C_min,i)``.

    ``C_min,i`` is the least achievable cost ``i`` and ``C_free,i`` the cost of the
    unconstrained task-optimal policy, so ``0 < fraction < 1`` gives a binding constraint
    (when the two differ). Computed exactly by policy iteration.
    """
    from tabular.exact.planning import optimal_actions, policy_return

    free_pi = optimal_actions(cmdp, cmdp.w_task)
    c_free = -policy_return(cmdp, free_pi)[cmdp.cost_dims]
    b = []
    for k in cmdp.cost_dims:
        e = np.zeros(cmdp.d)
        e[k] = 1.0  # maximise −c_k
        c_min = -policy_return(cmdp, optimal_actions(cmdp, e))[k]
        b.append(c_min + fraction * (c_free[len(b)] - c_min))
    return cmdp.with_thresholds(np.maximum(np.array(b), 0.0))
