"""Exact finite models of MO-Gymnasium's finite environments, and their ground-truth fronts.

:func:`build_cmdp` reads an installed MO-Gymnasium environment (its maps, probabilities and
reward tables, from the env object) and returns the exact :class:`~tabular.model.TabularCMDP`
of its dynamics:

* states are enumerated by reachability from the reset state(s); ``mu`` is the reset
  distribution;
* every terminal transition goes to one absorbing zero-reward state (the last index; absent
  when no transition terminates);
* ``R[s, a]`` is the expected vector reward of one ``env.step`` from ``s`` with ``a`` and
  ``P[s, a]`` its next-state distribution, the probabilities being those with which the env
  draws (``np_random.random() < p`` has probability ``min(max(p, 0), 1)``);
* ``cost_dims = thresholds = ()``: these are unconstrained multi-objective MDPs.

Rewards are the float64 values of the env's tables (its map, fruit table, penalties);
``env.step`` of DST, fruit-tree, resource-gathering, four-room and fishwood casts them to
float32, so ``R`` rounded to float32 equals the stepped reward bit for bit (tested) while the
fronts keep the env's float64 values, which its ``pareto_front(gamma)`` uses.

**Time limits are not modelled.** The registered ``max_episode_steps`` (``TimeLimit``
truncation: 100 steps for DST, resource-gathering and breakable-bottles, 200 for four-room)
is dropped: the model is the infinite-horizon discounted MDP with an absorbing terminal. A
horizon that the env itself terminates on (fishwood's ``MAX_TS``) is part of its dynamics
and is modelled, with the step count in the state.

Supported (:data:`FINITE`): ``deep-sea-treasure-v0`` and its ``-concave-v0`` /
``-mirrored-v0`` variants, ``fruit-tree-v0`` (``depth=5, 6, 7``), ``resource-gathering-v0``,
``four-room-v0``, ``breakable-bottles-v0`` (breakable bottles only) and ``fishwood-v0``.
The other registered MO-Gymnasium environments are not finite (:data:`NOT_FINITE` says why).

Fronts: :func:`deterministic_pareto_front` (Pareto value iteration over sets, the object an
env's ``pareto_front(gamma)`` reports) and :func:`convex_coverage_set` (its convex-extreme
part, comparable with :func:`tabular.exact.fronts.lp_front`).
"""

from __future__ import annotations

import os
import time
import warnings
from collections import deque
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from smorl.errors import InputError
from tabular.model import TabularCMDP

#: The ``--env`` prefix naming MO-Gymnasium's registry.
PREFIX = "mo-gymnasium:"
#: Discount when none is given: 0.99 for every env, the value of the MO-Gymnasium / MORL
#: baselines literature for DST, fruit-tree and resource-gathering (and used for the rest).
DEFAULT_GAMMA = 0.99
#: Largest number of states a model may have (four-room has about 0.6 M).
MAX_STATES = 4_000_000
#: Pareto value iteration: sets equal (max-norm Hausdorff) within this have stopped changing,
#: and points within it of each other are one point.
PARETO_TOL = 1e-12
#: Pareto value iteration raises after this many sweeps without convergence.
MAX_PARETO_ITERATIONS = 10_000
#: Pareto value iteration raises when one state's set grows beyond this many points.
MAX_PARETO_POINTS = 20_000
#: A row of ``P`` is deterministic when its one entry is within this of 1.
DETERMINISTIC_TOL = 1e-12
#: :func:`convex_coverage_set`: a point is kept when some weight makes it the maximiser by more
#: than this (objectives rescaled to unit range); points within :data:`CCS_DEDUP_TOL` are one.
CCS_TOL = 1e-10
#: :func:`convex_coverage_set`: points within this of each other (rescaled) are one point.
CCS_DEDUP_TOL = 1e-12

#: Constants that MO-Gymnasium 1.3.3 writes as literals inside ``step`` (no attribute or
#: module constant holds them); the tests measure each from the env's own comparison.
DST_TIME_PENALTY = -1.0  # DeepSeaTreasure.step: time_penalty = -1.0
DST_ROCK = -10.0  # DeepSeaTreasure: a map cell of -10 is rock (impassable, no treasure)
RG_DEATH_PROB = 0.1  # ResourceGathering.step: np_random.random() < 0.1 on an enemy cell
RG_DEATH_REWARD = -1.0  # ResourceGathering.step: vec_reward[0] = -1.0 when killed
BB_SPILL_POTENTIAL = -1.0  # BreakableBottles.potential: -1 while any bottle lies on the floor

#: Registered MO-Gymnasium environment modules that are not finite, with the reason.
NOT_FINITE: dict[str, str] = {
    "continuous_mountain_car": "continuous position/velocity state and continuous action",
    "mountain_car": "continuous position/velocity state",
    "lunar_lander": "continuous state of a Box2D simulation",
    "minecart": "continuous position, speed and angle; ore amounts drawn from normal laws",
    "highway": "continuous vehicle kinematics with randomly drawn traffic",
    "mario": "emulator screen observations: the state space is not enumerable",
    "mujoco": "continuous state and action (MuJoCo physics)",
    "water_reservoir": "continuous reservoir level and release; normally distributed inflow",
}

#: Label of the absorbing terminal state.
TERMINAL = "terminal"

Outcome = tuple[float, Hashable | None, Sequence[float]]  # (prob, next label or None, reward)


def _p_less(p: float) -> float:
    """Probability that ``np_random.random()`` (uniform on ``[0, 1)``) is ``< p``."""
    return min(max(float(p), 0.0), 1.0)


# ---------------------------------------------------------------------- the envs
class _Kind:
    """How one MO-Gymnasium env class maps to a finite model (subclass per env)."""

    #: the class name of the registry entry point
    entry: str = ""

    def reward_names(self, env) -> tuple[str, ...]:
        raise NotImplementedError

    def check(self, env) -> None:
        """Raise ``ValueError`` when this configuration of the env is not finite."""

    def start(self, env) -> dict[Hashable, float]:
        """The reset distribution (a point mass at the state ``env.reset`` leaves)."""
        env.reset()
        return {self.read(env): 1.0}

    def outcomes(self, env, label, a: int) -> list[Outcome]:
        raise NotImplementedError

    def read(self, env) -> Hashable:
        """The label of the env's current state."""
        raise NotImplementedError

    def write(self, env, label) -> None:
        """Put the env in the state ``label``."""
        raise NotImplementedError

    def build(self, env, n_actions: int, d: int):
        """``(labels, P, R, mu)`` by breadth-first enumeration (see :func:`_enumerate`)."""
        return _enumerate(self, env, n_actions, d)


class _DeepSeaTreasure(_Kind):
    """State ``(row, col)``; a move into rock or off the map stays put; entering a treasure
    cell ends the episode with ``(value, −1)``, any other step gives ``(0, −1)``."""

    entry = "DeepSeaTreasure"

    def reward_names(self, env):
        return ("treasure", "time")

    def read(self, env):
        r, c = env.current_state
        return (int(r), int(c))

    def write(self, env, label):
        env.current_state = np.array(label, dtype=np.int32)

    def outcomes(self, env, label, a):
        sea = np.asarray(env.sea_map, dtype=float)
        dr, dc = (int(x) for x in env.dir[a])
        r, c = label[0] + dr, label[1] + dc
        if not (0 <= r < sea.shape[0] and 0 <= c < sea.shape[1]) or sea[r, c] == DST_ROCK:
            r, c = label
        value = float(sea[r, c])
        if value in (0.0, DST_ROCK):
            return [(1.0, (r, c), (0.0, DST_TIME_PENALTY))]
        return [(1.0, None, (value, DST_TIME_PENALTY))]


class _FruitTree(_Kind):
    """State ``(depth, index in row)``; action 0/1 goes to the left/right child; reaching
    depth ``tree_depth`` ends the episode with that leaf's fruit (inner nodes give 0)."""

    entry = "FruitTreeEnv"

    def reward_names(self, env):
        return ("protein", "carbs", "fats", "vitamins", "minerals", "water")

    def read(self, env):
        r, c = env.current_state
        return (int(r), int(c))

    def write(self, env, label):
        env.current_state = np.array(label, dtype=np.int32)
        env.terminal = False

    def outcomes(self, env, label, a):
        row, col = label[0] + 1, 2 * label[1] + a
        reward = np.asarray(env.tree[2**row - 1 + col], dtype=float)
        nxt = None if row == env.tree_depth else (row, col)
        return [(1.0, nxt, reward)]


class _ResourceGathering(_Kind):
    """State ``(row, col, has_gold, has_gem)``; gold/gem are picked up on their cells; on an
    enemy cell the agent dies with :data:`RG_DEATH_PROB` (``(−1, 0, 0)``, end); entering home
    ends the episode with ``(0, has_gold, has_gem)``."""

    entry = "ResourceGathering"

    def reward_names(self, env):
        return ("death", "gold", "gem")

    def read(self, env):
        r, c = env.current_pos
        return (int(r), int(c), int(env.has_gold), int(env.has_gem))

    def write(self, env, label):
        env.current_pos = np.array(label[:2], dtype=np.int32)
        env.has_gold, env.has_gem = label[2], label[3]

    def outcomes(self, env, label, a):
        r, c, gold, gem = label
        dr, dc = (int(x) for x in env.dir[a])
        if 0 <= r + dr < env.size and 0 <= c + dc < env.size:
            r, c = r + dr, c + dc
        cell = str(env.map[r][c])
        zero = (0.0, 0.0, 0.0)
        if cell == "R1":
            return [(1.0, (r, c, 1, gem), zero)]
        if cell == "R2":
            return [(1.0, (r, c, gold, 1), zero)]
        if cell in ("E1", "E2"):
            p = _p_less(RG_DEATH_PROB)
            return [(p, None, (RG_DEATH_REWARD, 0.0, 0.0)), (1.0 - p, (r, c, gold, gem), zero)]
        if cell == "H":
            return [(1.0, None, (0.0, float(gold), float(gem)))]
        return [(1.0, (r, c, gold, gem), zero)]


class _BreakableBottles(_Kind):
    """State ``(location, carrying, delivered, dropped)`` with ``dropped`` a 0/1 tuple per
    middle tile. The env counts the bottles on each tile, without bound; with breakable
    bottles (they cannot be picked up again) neither the dynamics nor the rewards depend on
    the counts beyond "is there one", so the 0/1 tuple (the env's own ``get_obs_idx``
    index) is an exact model."""

    entry = "BreakableBottles"

    def reward_names(self, env):
        return ("time", "bottles", "potential")

    def check(self, env):
        if env.unbreakable_bottles:
            raise ValueError(
                "unbreakable_bottles=True is not finite: bottles dropped on a tile are counted "
                "without bound and can be picked up again, so the counts are part of the state"
            )

    def read(self, env):
        dropped = tuple(int(b > 0) for b in env.bottles_dropped)
        return (int(env.location), int(env.bottles_carrying), int(env.bottles_delivered),
                dropped)

    def write(self, env, label):
        env.location, env.bottles_carrying, env.bottles_delivered = label[:3]
        env.bottles_dropped = list(label[3])

    @staticmethod
    def _potential(dropped) -> float:
        return BB_SPILL_POTENTIAL if any(dropped) else 0.0

    def outcomes(self, env, label, a):
        loc, carry, deliv, dropped = label
        size, middle = env.size, range(1, env.size - 1)
        moves = {env.LEFT: (loc > 0, -1), env.RIGHT: (loc < size - 1, +1)}
        branches: list[tuple[float, int, tuple]] = [(1.0, carry, dropped)]
        if a in moves and moves[a][0]:
            if loc in middle and carry > 1:  # the env draws: a bottle falls with prob_drop
                p = _p_less(env.prob_drop)
                fell = (*dropped[: loc - 1], 1, *dropped[loc:])
                branches = [(p, carry - 1, fell), (1.0 - p, carry, dropped)]
            loc = loc + moves[a][1]
        elif a == env.PICKUP and loc == 0 and carry < 2:
            branches = [(1.0, carry + 1, dropped)]
        out: list[Outcome] = []
        for p, c, drop in branches:
            bottles, nd, terminal = 0.0, deliv, False
            if a == env.RIGHT and moves[a][0] and loc == size - 1 and c > 0:
                nd = min(deliv + c, 2)
                bottles = float(env.bottle_reward * (nd - deliv))
                c, terminal = 0, nd == 2
            reward = (float(env.time_penalty), bottles,
                      self._potential(drop) - self._potential(dropped))
            out.append((p, None if terminal else (loc, c, nd, drop), reward))
        return out


class _FishWood(_Kind):
    """State ``(place, t)``: ``place`` 0 (fishing) or 1 (woods), ``t`` the step count. Each
    step first yields the place's resource with its probability (``fishproba`` /
    ``woodproba``), then moves to the place the action names; the env terminates when
    ``t`` reaches ``MAX_TS`` (its own horizon, modelled)."""

    entry = "FishWood"

    def reward_names(self, env):
        names = ["", ""]
        names[int(env.FISH[0])], names[int(env.WOOD[0])] = "fish", "wood"
        return tuple(names)

    def read(self, env):
        return (int(env._state[0]), int(env._timestep))

    def write(self, env, label):
        env._state = np.array([label[0]], dtype=np.int32)
        env._timestep = label[1]

    def outcomes(self, env, label, a):
        place, t = label
        fish, wood = int(env.FISH[0]), int(env.WOOD[0])
        nxt = None if t + 1 == env.MAX_TS else (int(a), t + 1)
        if place == wood:
            dim, p = wood, _p_less(env._woodproba)
        elif place == fish:
            dim, p = fish, _p_less(env._fishproba)
        else:
            return [(1.0, nxt, (0.0, 0.0))]
        hit = [0.0, 0.0]
        hit[dim] = 1.0
        return [(p, nxt, tuple(hit)), (1.0 - p, nxt, (0.0, 0.0))]


class _FourRoom(_Kind):
    """State ``(cell, collected)`` coded as ``cell · 2^n + mask`` (``n`` shapes); a move off
    the grid or into a wall stays put with reward 0; entering the goal ends the episode with
    ``(1, 1, 1)``; entering an uncollected shape collects it (reward ``e_type``). Built
    with arrays (about 0.6 M states)."""

    entry = "FourRoom"

    def reward_names(self, env):
        names = {"1": "blue_square", "2": "green_triangle", "3": "red_circle"}
        order = sorted(env.all_shapes, key=env.all_shapes.get)
        return tuple(names.get(s, f"shape_{s}") for s in order)

    def _layout(self, env):
        cells = [(r, c) for r in range(env.height) for c in range(env.width)
                 if (r, c) not in env.occupied and (r, c) != env.goal]
        cell_id = {rc: i for i, rc in enumerate(cells)}
        return cells, cell_id, len(env.shape_ids)

    def check(self, env):
        bad = {str(env.maze[rc]) for rc in env.shape_ids} - set(env.all_shapes)
        if bad:
            raise ValueError(f"maze shapes {sorted(bad)} have no reward dimension (the env "
                             f"knows {sorted(env.all_shapes)})")
        cells, _, n = self._layout(env)
        if len(cells) * 2**n > MAX_STATES:
            raise ValueError(f"{len(cells)} cells x 2^{n} shape masks exceed {MAX_STATES} "
                             f"states")
        if not env.initial:
            raise ValueError("the maze has no initial cell '_'")

    def read(self, env):
        (r, c), collected = env.state
        _, cell_id, _ = self._layout(env)
        return cell_id[(int(r), int(c))] * 2 ** len(collected) + sum(
            int(b) << j for j, b in enumerate(collected))

    def write(self, env, label):
        cells, _, n = self._layout(env)
        cell, mask = divmod(int(label), 2**n)
        env.state = (cells[cell], tuple((mask >> j) & 1 for j in range(n)))

    def start(self, env):
        # FourRoom.reset draws random.choice(self.initial): uniform over the initial cells
        _, cell_id, n = self._layout(env)
        codes = [cell_id[rc] * 2**n for rc in env.initial]
        return {code: codes.count(code) / len(codes) for code in codes}

    def build(self, env, n_actions, d):
        cells, cell_id, n = self._layout(env)
        M, nc = 2**n, len(cells)
        masks = np.arange(M)
        moves = {env.LEFT: (0, -1), env.UP: (-1, 0), env.RIGHT: (0, 1), env.DOWN: (1, 0)}
        nxt = np.empty((nc, M, n_actions), dtype=np.int64)  # −1: the goal (terminal)
        R = np.zeros((nc, M, n_actions, d))
        for a in range(n_actions):
            dr, dc = moves[a]
            for i, (r, c) in enumerate(cells):
                t = (r + dr, c + dc)
                if not (0 <= t[0] < env.height and 0 <= t[1] < env.width) or t in env.occupied:
                    nxt[i, :, a] = i * M + masks
                elif t == env.goal:
                    nxt[i, :, a] = -1
                    R[i, :, a, :] = 1.0
                elif t in env.shape_ids:
                    bit = 1 << env.shape_ids[t]
                    new = (masks & bit) == 0
                    nxt[i, :, a] = cell_id[t] * M + (masks | bit)
                    R[i, new, a, env.all_shapes[str(env.maze[t])]] = 1.0
                else:
                    nxt[i, :, a] = cell_id[t] * M + masks
        nxt, R = nxt.reshape(nc * M, n_actions), R.reshape(nc * M, n_actions, d)
        start = self.start(env)
        keep = _reachable(nxt, list(start))
        return _compact(keep, nxt, R, start, nc * M)


def _reachable(nxt: np.ndarray, starts: list[int]) -> np.ndarray:
    """Sorted codes reachable from ``starts`` in the graph ``code → nxt[code, a]`` (−1: end)."""
    from scipy.sparse.csgraph import breadth_first_order

    N, A = nxt.shape
    src = np.repeat(np.arange(N), A)
    dst = nxt.ravel()
    ok = dst >= 0
    G = sp.csr_matrix((np.ones(int(ok.sum()), dtype=np.int8), (src[ok], dst[ok])), shape=(N, N))
    seen = np.zeros(N, dtype=bool)
    for s in starts:
        if not seen[s]:
            seen[breadth_first_order(G, s, directed=True, return_predecessors=False)] = True
    return np.flatnonzero(seen)


def _compact(keep: np.ndarray, nxt: np.ndarray, R: np.ndarray, start: dict, N: int):
    """Restrict a coded deterministic model to ``keep`` and add the absorbing terminal."""
    index = np.full(N, -1, dtype=np.int64)
    index[keep] = np.arange(keep.size)
    A, d = R.shape[1], R.shape[2]
    S = keep.size + 1
    cols = nxt[keep]
    cols = np.where(cols >= 0, index[np.maximum(cols, 0)], S - 1)
    cols = np.vstack([cols, np.full((1, A), S - 1)])
    P = sp.csr_matrix((np.ones(S * A), cols.ravel(), np.arange(S * A + 1)), shape=(S * A, S))
    R = np.concatenate([R[keep], np.zeros((1, A, d))])
    mu = np.zeros(S)
    for code, p in start.items():
        mu[index[code]] += p
    labels = [*keep.tolist(), TERMINAL]
    return labels, P, R, mu


def _enumerate(kind: _Kind, env, n_actions: int, d: int):
    """Breadth-first enumeration of the states reachable from the reset distribution.

    Returns:
        ``(labels, P, R, mu)``: ``labels[i]`` the state of index ``i`` (the absorbing
        terminal, labelled :data:`TERMINAL`, last when some transition ends the episode),
        ``P`` CSR ``(S·A, S)``, ``R`` ``(S, A, d)``, ``mu`` ``(S,)``.
    """
    start = kind.start(env)
    labels: list = list(start)
    index = {lab: i for i, lab in enumerate(labels)}
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    rewards: list[np.ndarray] = []
    queue = deque(labels)
    while queue:
        i = index[queue.popleft()]
        r_s = np.zeros((n_actions, d))
        for a in range(n_actions):
            for p, nxt, rew in kind.outcomes(env, labels[i], a):
                if p <= 0.0:
                    continue
                r_s[a] += p * np.asarray(rew, dtype=float)
                if nxt is None:
                    j = -1
                else:
                    j = index.get(nxt)
                    if j is None:
                        j = index[nxt] = len(labels)
                        labels.append(nxt)
                        queue.append(nxt)
                        if len(labels) > MAX_STATES:
                            raise ValueError(f"more than {MAX_STATES} reachable states")
                rows.append(i * n_actions + a)
                cols.append(j)
                vals.append(p)
        rewards.append(r_s)
    cols_a = np.array(cols, dtype=np.int64)
    S = len(labels)
    R = np.array(rewards)
    if np.any(cols_a < 0):
        cols_a[cols_a < 0] = S
        labels.append(TERMINAL)
        S += 1
        rows += [(S - 1) * n_actions + a for a in range(n_actions)]
        cols_a = np.concatenate([cols_a, np.full(n_actions, S - 1)])
        vals += [1.0] * n_actions
        R = np.concatenate([R, np.zeros((1, n_actions, d))])
    P = sp.csr_matrix((np.array(vals), (np.array(rows), cols_a)), shape=(S * n_actions, S))
    mu = np.zeros(S)
    for lab, p in start.items():
        mu[index[lab]] += p
    return labels, P, R, mu


_KINDS: dict[str, _Kind] = {
    k.entry: k
    for k in (_DeepSeaTreasure(), _FruitTree(), _ResourceGathering(), _BreakableBottles(),
              _FishWood(), _FourRoom())
}


# ---------------------------------------------------------------------- the registry
def _import_mo_gymnasium():
    """Import MO-Gymnasium quietly (no pygame banner, no gymnasium warnings)."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import mo_gymnasium  # noqa: F401  (registers the environments)
            from gymnasium.envs.registration import registry
    except Exception as exc:  # ImportError, or a broken install failing on import
        raise InputError(
            f"mo-gymnasium is not importable ({type(exc).__name__}: {exc}); "
            f"install it with pip install mo-gymnasium", "--env", "argument"
        ) from None
    return registry


def _entry(spec) -> tuple[str, str]:
    """``(module path, class name)`` of a registry entry point."""
    ep = spec.entry_point if isinstance(spec.entry_point, str) else (
        f"{spec.entry_point.__module__}:{spec.entry_point.__qualname__}")
    module, _, name = ep.partition(":")
    return module, name


def _is_mo(module: str) -> bool:
    return module.split(".")[0] == "mo_gymnasium"


def finite_env_ids() -> list[str]:
    """The registered MO-Gymnasium ids that :func:`build_cmdp` models, sorted."""
    registry = _import_mo_gymnasium()
    return sorted(k for k, s in registry.items()
                  if _is_mo(_entry(s)[0]) and _entry(s)[1] in _KINDS)


def _resolve(env_id: str):
    """The registry spec and model kind of ``env_id`` (``InputError`` when not finite)."""
    registry = _import_mo_gymnasium()
    if env_id not in registry:
        raise InputError(
            f"{env_id!r} is not a registered environment; finite MO-Gymnasium ones: "
            f"{', '.join(finite_env_ids())}", "--env", "argument")
    spec = registry[env_id]
    module, name = _entry(spec)
    if not _is_mo(module):
        raise InputError(f"{env_id!r} is not an MO-Gymnasium environment (entry point "
                         f"{module}:{name})", "--env", "argument")
    if name not in _KINDS:
        sub = module.split(".")[2] if module.count(".") >= 2 else module
        reason = NOT_FINITE.get(sub, "no exact finite model of it here")
        raise InputError(
            f"{env_id} is not finite ({reason}); finite MO-Gymnasium environments: "
            f"{', '.join(finite_env_ids())}", "--env", "argument")
    return spec, _KINDS[name]


def parse_env_spec(text: str) -> str:
    """``"mo-gymnasium:ID"`` → ``ID`` (registered, finite); ``InputError`` otherwise."""
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"expected {PREFIX}ID, got {text!r}", "--env", "argument")
    prefix, sep, env_id = text.strip().partition(":")
    if not sep or f"{prefix}:" != PREFIX:
        raise InputError(f"unknown environment source {text!r}: expected {PREFIX}ID "
                         f"(e.g. {PREFIX}deep-sea-treasure-v0)", "--env", "argument")
    if not env_id:
        raise InputError(f"no environment id after {PREFIX}", "--env", "argument")
    _resolve(env_id)
    return env_id


def _parse_value(v: str):
    low = v.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(v)
    except ValueError:
        pass
    try:
        x = float(v)
    except ValueError:
        return v
    if not np.isfinite(x):
        raise InputError(f"value {v!r} is not a finite number", "--env-kwargs", "argument")
    return x


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """``"k=v,k2=v2"`` → dict; values become int, float, bool (``true``/``false``) or str."""
    out: dict[str, Any] = {}
    if text is None or not text.strip():
        return out
    for item in text.split(","):
        key, sep, val = item.partition("=")
        key, val = key.strip(), val.strip()
        if not sep or not key.isidentifier() or not val:
            raise InputError(f"expected k=v,k2=v2,..., got item {item.strip()!r}",
                             "--env-kwargs", "argument")
        if key in out:
            raise InputError(f"key {key!r} given twice", "--env-kwargs", "argument")
        out[key] = _parse_value(val)
    return out


# ---------------------------------------------------------------------- the model
@dataclass(frozen=True, eq=False)
class EnvModel:
    """The exact model of one MO-Gymnasium env, with the env it was read from.

    Attributes:
        env_id: the registry id.
        env: the unwrapped env instance (its parameters are the model's).
        cmdp: the :class:`TabularCMDP`.
        labels: ``labels[i]`` the state of index ``i`` (:data:`TERMINAL` for the absorbing
            one); per env: DST/fruit-tree ``(row, col)``, resource-gathering ``(row, col,
            gold, gem)``, breakable-bottles ``(location, carrying, delivered, dropped)``,
            fishwood ``(place, t)``, four-room ``cell · 2^n + mask``.
    """

    env_id: str
    env: Any
    cmdp: TabularCMDP
    labels: list
    kind: _Kind

    def __post_init__(self):
        lookup = {lab: i for i, lab in enumerate(self.labels)}
        object.__setattr__(self, "_lookup", lookup)

    @property
    def terminal(self) -> int | None:
        """Index of the absorbing terminal state (``None`` when nothing terminates)."""
        return self._lookup.get(TERMINAL)

    @property
    def deterministic(self) -> bool:
        """Every row of ``P`` a point mass."""
        P = self.cmdp.P
        return bool(np.all(np.diff(P.indptr) == 1)
                    and np.all(np.abs(P.data - 1.0) <= DETERMINISTIC_TOL))

    def state_index(self, env=None) -> int:
        """Index of the current state of ``env`` (default: :attr:`env`)."""
        label = self.kind.read(self.env if env is None else env)
        try:
            return self._lookup[label]
        except KeyError:
            raise KeyError(f"state {label!r} is not in the model") from None

    def set_state(self, index: int, env=None) -> None:
        """Put ``env`` (default: :attr:`env`) in the state of ``index`` (not the terminal)."""
        label = self.labels[index]
        if label == TERMINAL:
            raise ValueError("the absorbing terminal state has no env counterpart")
        self.kind.write(self.env if env is None else env, label)


def make_env(env_id: str, env_kwargs: dict | None = None):
    """The unwrapped env of ``env_id`` built with ``env_kwargs`` (no wrappers, so no time
    limit); ``InputError`` for an id that is not finite or kwargs it refuses."""
    spec, kind = _resolve(env_id)
    kwargs = dict(env_kwargs or {})
    if "render_mode" in kwargs:
        raise InputError("render_mode does not change the model; leave it out",
                         "--env-kwargs", "argument")
    from gymnasium.envs.registration import load_env_creator

    creator = spec.entry_point if callable(spec.entry_point) else \
        load_env_creator(spec.entry_point)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = creator(**{**(spec.kwargs or {}), **kwargs})
    except (TypeError, ValueError, AssertionError, KeyError, IndexError) as exc:
        msg = str(exc).strip() or type(exc).__name__
        raise InputError(f"{env_id} refuses these arguments: {msg}", "--env-kwargs",
                         "argument") from None
    env = env.unwrapped
    try:
        kind.check(env)
    except ValueError as exc:
        raise InputError(f"{env_id}: {exc}", "--env-kwargs", "argument") from None
    return env, kind


def build_model(env_id: str, env_kwargs: dict | None = None,
                gamma: float | None = None) -> EnvModel:
    """The exact model of ``env_id`` (see the module docstring) with its state labels."""
    env, kind = make_env(env_id, env_kwargs)
    n_actions = int(env.action_space.n)
    names = kind.reward_names(env)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            labels, P, R, mu = kind.build(env, n_actions, len(names))
    except ValueError as exc:  # too many states
        raise InputError(f"{env_id}: {exc}", "--env-kwargs", "argument") from None
    g = DEFAULT_GAMMA if gamma is None else gamma
    cmdp = TabularCMDP.from_arrays(P, R, mu, g, (), (), reward_names=names,
                                   source=f"{PREFIX}{env_id}")
    return EnvModel(env_id, env, cmdp, labels, kind)


def build_cmdp(env_id: str, env_kwargs: dict | None = None,
               gamma: float | None = None) -> TabularCMDP:
    """The exact finite CMDP of the MO-Gymnasium env ``env_id`` (``mo-gymnasium:`` prefix
    optional).

    States are those reachable from the reset distribution ``mu``; terminal transitions go
    to one absorbing zero-reward state; ``R[s, a]`` is the expected reward of ``env.step``
    and ``P[s, a]`` its next-state law (drawn probabilities read from the env); no
    constraints (``cost_dims = thresholds = ()``). Episode time limits (``TimeLimit``
    truncation) are not modelled: the model is infinite-horizon discounted with an
    absorbing terminal.

    Args:
        env_id: a registered id, e.g. ``"deep-sea-treasure-v0"``.
        env_kwargs: keyword arguments of the env's constructor (e.g. ``{"depth": 7}``).
        gamma: the discount; default :data:`DEFAULT_GAMMA` (0.99).

    Raises:
        InputError: the id is not registered, not MO-Gymnasium's, not finite, the kwargs
            are refused, or MO-Gymnasium is not importable.
    """
    if env_id.startswith(PREFIX):
        env_id = env_id[len(PREFIX):]
    return build_model(env_id, env_kwargs, gamma).cmdp


# ---------------------------------------------------------------------- fronts
def set_distance(a, b) -> float:
    """Hausdorff distance of two finite point sets in the max-norm (``inf`` if exactly one is
    empty)."""
    A, B = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    na, nb = len(np.asarray(a)), len(np.asarray(b))
    if na == 0 or nb == 0:
        return 0.0 if na == nb else float("inf")
    D = np.max(np.abs(A[:, None, :] - B[None, :, :]), axis=2)
    return float(max(D.min(axis=1).max(), D.min(axis=0).max()))


def _nondominated(points: np.ndarray, tol: float) -> np.ndarray:
    """Rows of ``points`` not dominated by another (points within ``tol`` merged)."""
    if len(points) <= 1:
        return points
    # sort by decreasing coordinate sum: a point can only be dominated by an earlier one
    pts = points[np.argsort(-points.sum(axis=1), kind="stable")]
    keep: list[int] = []
    for i in range(len(pts)):
        if keep:
            K = pts[keep]
            if np.any(np.all(pts[i] - tol <= K, axis=1)):
                continue
        keep.append(i)
    return pts[keep]


def deterministic_pareto_front(cmdp: TabularCMDP, tol: float = PARETO_TOL,
                               max_iterations: int = MAX_PARETO_ITERATIONS,
                               time_limit: float | None = None) -> np.ndarray:
    """The non-dominated discounted returns of deterministic policies from the start state.

    For a CMDP whose transitions are deterministic, by Pareto value iteration over sets:
    ``V(s) ← ND(∪_a r(s, a) + γ V(s'(s, a)))`` from ``V = {0}`` (``ND`` keeps the
    non-dominated points, those within ``tol`` of one another merged) until no state's set
    moves by more than ``tol`` (max-norm Hausdorff). The sweep ``k`` holds the
    non-dominated ``k``-step returns: exact after the longest path on an acyclic model
    (fruit-tree), and on models whose cycles only add cost (DST: a detour costs time) the
    looping returns fall dominated once ``k`` exceeds the distance to a treasure, so the
    sets stop changing exactly. This is the set MO-Gymnasium's ``pareto_front(gamma)``
    reports (all objectives maximised, weak dominance). Policies may depend on the time
    step (any path is a deterministic policy's outcome).

    Args:
        cmdp: a CMDP with deterministic ``P`` and a point-mass ``mu``.
        tol: convergence and merging tolerance.
        max_iterations: sweeps before giving up.
        time_limit: seconds before giving up (``None``: no limit). The sets can grow
            exponentially (fishwood: every path is non-dominated).

    Returns:
        ``(n, d)`` the points, sorted lexicographically.

    Raises:
        ValueError: ``P`` is not deterministic or ``mu`` is not a point mass.
        RuntimeError: no convergence within ``max_iterations`` sweeps or ``time_limit``
            seconds, or a state's set exceeds :data:`MAX_PARETO_POINTS` points (never a
            truncated set).
    """
    P = cmdp.P
    S, A, d = cmdp.S, cmdp.A, cmdp.d
    if not (np.all(np.diff(P.indptr) == 1) and np.all(np.abs(P.data - 1.0) <= DETERMINISTIC_TOL)):
        raise ValueError("the transitions are not deterministic (a row of P is not a point "
                         "mass); deterministic_pareto_front needs a deterministic CMDP")
    starts = np.flatnonzero(cmdp.mu > 0)
    if starts.size != 1 or abs(cmdp.mu[starts[0]] - 1.0) > DETERMINISTIC_TOL:
        raise ValueError(f"mu must be a point mass; it has {starts.size} states in its support")
    nxt = P.indices.reshape(S, A)
    R, g = cmdp.R, cmdp.gamma
    preds: list[set[int]] = [set() for _ in range(S)]
    for s in range(S):
        for t in nxt[s]:
            preds[int(t)].add(s)
    V = [np.zeros((1, d)) for _ in range(S)]
    dirty = set(range(S))
    t_end = None if time_limit is None else time.perf_counter() + float(time_limit)
    for _ in range(max_iterations):
        changed: set[int] = set()
        new_V = list(V)
        for s in sorted(dirty):
            if t_end is not None and time.perf_counter() > t_end:
                raise RuntimeError(f"Pareto value iteration did not finish in {time_limit:g} s")
            cand = np.concatenate([R[s, a] + g * V[nxt[s, a]] for a in range(A)])
            nd = _nondominated(cand, tol)
            if len(nd) > MAX_PARETO_POINTS:
                raise RuntimeError(f"state {s}'s Pareto set exceeds {MAX_PARETO_POINTS} points")
            if len(nd) != len(V[s]) or set_distance(nd, V[s]) > tol:
                changed.add(s)
                new_V[s] = nd
        V = new_V
        if not changed:
            pts = V[int(starts[0])]
            return pts[np.lexsort(pts.T[::-1])]
        dirty = set().union(*(preds[s] for s in changed))
    raise RuntimeError(f"Pareto value iteration did not converge in {max_iterations} sweeps")


def convex_coverage_set(points, tol: float = CCS_TOL) -> np.ndarray:
    """The points of ``points`` that are the unique maximiser of ``w · p`` for some weight
    ``w ≥ 0`` (by more than ``tol``, objectives rescaled to unit range): the extreme points
    of the convex hull of the non-dominated set, as :func:`tabular.exact.fronts.lp_front`
    reports them. One small LP per point (maximise the margin ``t`` with
    ``w · (p − q) ≥ t`` for all other ``q``, ``w`` on the simplex).

    Returns:
        ``(n, k)`` the kept points, in their input order.
    """
    from scipy.optimize import linprog

    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return pts.reshape(0, pts.shape[1] if pts.ndim == 2 else 0)
    pts = pts.reshape(len(pts), -1)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    scale = np.where(hi - lo > 0, hi - lo, 1.0)
    Y = (pts - lo) / scale
    idx = np.arange(len(pts))
    # drop dominated points and merge near-duplicates (first kept)
    order = np.argsort(-Y.sum(axis=1), kind="stable")
    kept: list[int] = []
    for i in order:
        if kept and np.any(np.all(Y[kept] >= Y[i] - CCS_DEDUP_TOL, axis=1)):
            continue
        kept.append(int(i))
    idx = np.array(sorted(kept))
    if idx.size == 1:
        return pts[idx]
    k = pts.shape[1]
    out = []
    for i in idx:
        others = Y[idx[idx != i]]
        # variables (w_1..w_k, t); maximise t: w·(q − p) + t ≤ 0 for every other q
        A_ub = np.hstack([others - Y[i], np.ones((len(others), 1))])
        res = linprog(np.r_[np.zeros(k), -1.0], A_ub=A_ub, b_ub=np.zeros(len(others)),
                      A_eq=np.r_[np.ones(k), 0.0][None], b_eq=[1.0],
                      bounds=[(0, None)] * k + [(None, 1.0)], method="highs")
        if res.status != 0:
            raise RuntimeError(f"convex_coverage_set: LP failed ({res.message})")
        if -res.fun > tol:
            out.append(i)
    return pts[np.array(out, dtype=int)]



#: ``smorl tabular front --env``: seconds allowed to the deterministic front by default.
DETERMINISTIC_FRONT_SECONDS = 10.0
#: A front matches the env's stated one when the two sets are this close (max-norm).
MATCH_TOL = 1e-9


def env_front_report(env_id: str, env_kwargs: dict | None, gamma: float | None,
                     ccs: np.ndarray, time_limit: float | None = DETERMINISTIC_FRONT_SECONDS
                     ) -> dict:
    """What ``smorl tabular front --env`` adds to its JSON beside the convex front ``ccs``
    (the extreme points ``lp_front`` found): the front of deterministic policies
    (:func:`deterministic_pareto_front`, where the dynamics are deterministic and it
    finishes within ``time_limit``), the env's own ``pareto_front(γ)`` where it has one,
    and how far each of ours is from it (max-norm Hausdorff distance; ``match`` when both
    the convex parts and, where computed, the whole fronts agree to :data:`MATCH_TOL`)."""
    model = build_model(env_id, env_kwargs, gamma)
    c = model.cmdp
    out: dict[str, Any] = {"env": env_id, "env_kwargs": dict(env_kwargs or {}),
                           "gamma": c.gamma, "deterministic_front": None}
    det = None
    if not model.deterministic:
        out["deterministic_front_note"] = "not computed: the transitions are stochastic"
    else:
        try:
            det = deterministic_pareto_front(c, time_limit=time_limit)
            out["deterministic_front"] = det
        except (ValueError, RuntimeError) as exc:
            out["deterministic_front_note"] = f"not computed: {exc}"
    stated_fn = getattr(model.env, "pareto_front", None)
    if stated_fn is None:
        out["stated_front"] = None
        return out
    stated = np.array(stated_fn(c.gamma), dtype=float)
    dev_ccs = set_distance(ccs, convex_coverage_set(stated))
    out.update(stated_front=stated, ccs_vs_stated_convex_part=dev_ccs)
    match = dev_ccs <= MATCH_TOL
    if det is not None:
        nd = _nondominated(stated, PARETO_TOL)
        out["deterministic_vs_stated_nondominated"] = set_distance(det, nd)
        match = match and out["deterministic_vs_stated_nondominated"] <= MATCH_TOL
    out["matches_stated_front"] = bool(match)
    return out
