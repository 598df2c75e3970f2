"""``smorl continuous baseline``: what the hierarchical method is compared with on the same
low level, budget and constraint. The flat TD3-Lagrangian (``td3-lagrangian``) lives in
:mod:`continuous.flat`; this module holds the searches over the frozen low level.

``fixed-z RUN_DIR`` — the best fixed scalarisation for the frozen low level
    Loads the trained low level of a hierarchical run (its latest checkpoint; in Stage 3
    it is frozen) and runs it greedily with each ``z`` of a grid held fixed for whole
    episodes (``--zgrid N``: ``linspace(0,1,N)^d``, or ``--z-file Z.npy``); all
    ``(z, episode)`` pairs run in lockstep with one batched actor call per step, with the
    same episode seeds for every ``z``. The best ``z`` is the one with the highest mean
    task return among those whose mean episodic cost is ``≤ b`` (stationary
    scalarisation, docs/math.md §3 ``F_fixed``). Writes ``OUT/fixed_z.json`` (``status``,
    ``best``, ``min_cost``, one row per ``z``); exit 3 with ``"status": "infeasible"`` if
    no ``z`` is feasible. The best of many few-episode means overstates its return and
    understates its cost; ``--confirm N`` re-measures the best candidates on ``N`` other
    episodes (:func:`confirm_fixed_z`), and ``--test M`` measures the best of those once
    more on ``M`` episodes that chose nothing (:func:`retest_fixed_z`). ``plot`` draws the
    tested numbers where there are any, else the held-out ones.

``near-far RUN_DIR --fixed FIXED_Z.json`` — what switching can gain on the same low level
    Two-``z`` rules (``z_near`` at decisions in the obstacles' region, ``z_far``
    elsewhere; :func:`evaluate_near_far`), candidates from a fixed-``z`` search's table
    (:func:`near_far_candidates`), searched, confirmed and tested by the same protocol
    and episode streams (:func:`near_far_search`). A rule is a deterministic meta-policy,
    so its best tested return at cost ``≤ b`` bounds from below what switching can gain
    over the best fixed ``z``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from smorl.errors import InputError

# ---------------------------------------------------------------- best fixed z


#: Episode-seed streams of the fixed-``z`` evaluation: episode ``e`` of the search starts
#: from ``SeedSequence([seed, SEARCH_STREAM, e])``, the held-out confirmation from
#: ``CONFIRM_STREAM`` — other episodes than those the ``z`` was selected on — and the test
#: of the confirmation's choice from ``TEST_STREAM``, episodes that chose nothing.
SEARCH_STREAM, CONFIRM_STREAM, TEST_STREAM = 55, 56, 57

#: At most this many envs step in lockstep at once; more rows run in blocks of this size
#: on the same envs, each reset with its episode's seed (one corridor env holds ≈ 12 MB:
#: 1 500 of them in each of two processes did not fit in 24 GiB, and memory of closed envs
#: is not returned to the OS). The actor's output for a row does not depend on the block
#: it is batched in (tested), so the numbers do not depend on this size.
MAX_LOCKSTEP_ENVS = 600

#: Envs kept between lockstep rollouts of one process, per ``(env_id, env_kwargs)``: a
#: search, its confirmation and its test are three rollouts, and each building (and
#: closing) its own block once held ≈ 1 000 envs' memory at the confirmation (12.5 GB; one
#: of two processes was killed for memory). Every episode resets its env with its own
#: seed, so which env of the pool runs it does not change its numbers (tested).
_ENV_POOL: dict[tuple[str, str], list] = {}


def evaluate_fixed_z(
    run_dir: str | Path, Z: Any, episodes: int = 2, seed: int = 0, device: str = "cpu",
    env_fn=None, stream: int = SEARCH_STREAM, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """Mean task return and cost of the run's frozen low level under each fixed ``z``
    (every ``z`` on the same ``episodes`` episode seeds of ``stream``), from its newest
    checkpoint or the given one."""
    return _rollouts(run_dir, Z, None, episodes, seed, device, env_fn, stream,
                     checkpoint=checkpoint)


def evaluate_near_far(
    run_dir: str | Path, Z_near: Any, Z_far: Any, episodes: int = 2, seed: int = 0,
    device: str = "cpu", env_fn=None, stream: int = SEARCH_STREAM, margin: float = 0.0,
    every: int | None = None, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """The frozen low level under a two-``z`` switching rule, one rule per row of
    ``Z_near`` / ``Z_far``: at each of the meta-policy's decision times (every
    ``meta.K`` steps from the episode's start) it takes ``z_near`` where the env's
    ``near_obstacles(xy, margin)`` holds, else ``z_far``. A deterministic, state-dependent
    meta-policy, so it lies in the meta-policy's class; the best such rule is a lower
    bound on what switching can gain over the best fixed ``z`` of the same low level
    (a rule with ``z_near = z_far`` is that fixed ``z``, step for step). ``every``
    decides every that many steps instead of ``meta.K`` (how much finer decisions could
    gain). Also returns ``near_fraction``, the share of decisions taken near the
    obstacles, and ``K``, the steps between decisions."""
    return _rollouts(run_dir, Z_near, Z_far, episodes, seed, device, env_fn, stream, margin,
                     every, checkpoint)


def _rollouts(
    run_dir: str | Path, Z: Any, Z_far: Any | None, episodes: int, seed: int, device: str,
    env_fn, stream: int, margin: float = 0.0, every: int | None = None,
    checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """Rows of ``Z`` (and, for a near/far rule, ``Z_far``) × ``episodes`` episodes in
    lockstep, one batched actor call per step, the same episode seeds for every row."""
    import numpy as np

    from continuous.evaluate import load_learners
    from continuous.runtime import env_dims

    cfg, path, first, td3, _, _, meta = load_learners(run_dir, device, env_fn, checkpoint)
    d = env_dims(first)[2]
    Zs = [np.asarray(Z, dtype=np.float32)]
    if Z_far is not None:
        Zs.append(np.asarray(Z_far, dtype=np.float32))
    K = _check_rollout_args(run_dir, cfg, first, Zs, d, every)
    n = len(Zs[0]) * episodes
    # flat row i: z index i // episodes, episode i % episodes
    rows = [np.repeat(A, episodes, axis=0) for A in Zs]
    w = np.asarray(cfg.meta.w_task)
    k0 = int(cfg.pid.cost_dims[0])
    total = np.zeros((n, d))
    decisions = near_decisions = 0
    envs = _lockstep_envs(cfg, first, n, env_fn)
    for lo in range(0, n, MAX_LOCKSTEP_ENVS):  # blocks of rows in lockstep (memory)
        hi = min(n, lo + MAX_LOCKSTEP_ENVS)
        seeds = [
            int(np.random.SeedSequence([seed, stream, (lo + j) % episodes]).generate_state(1)[0])
            for j in range(hi - lo)
        ]
        dec, near = _lockstep_block(envs[: hi - lo], seeds, [A[lo:hi] for A in rows],
                                    total[lo:hi], td3.actor, device, K, margin)
        decisions += dec
        near_decisions += near
    first.close()
    if env_fn is not None:  # pooled envs stay open for the next rollout
        for e in envs[1:]:
            e.close()
    m = len(Zs[0])
    ret = (total @ w).reshape(m, episodes)
    cost = (-total[:, k0]).reshape(m, episodes)
    from continuous.evaluate import reward_names, vector_summary

    vec = total.reshape(m, episodes, d)
    names = reward_names(first, d)
    per_z = [vector_summary(vec[i], names) for i in range(m)]
    out = {
        "run_dir": str(run_dir),
        "checkpoint": str(path),
        "step": meta["global_step"],
        "threshold": float(cfg.pid.thresholds[0]),
        "episodes": episodes,
        "seed": seed,
        "z": Zs[0],
        "task_return": ret.mean(1),
        "cost": cost.mean(1),
        "per_episode": {"task_return": ret, "cost": cost, "vector_return": vec},
        "reward_names": names,
        "vector_return": np.array([v["mean"] for v in per_z]),
        "vector_return_ci": np.array([[v["ci_low"], v["ci_high"]] for v in per_z]),
    }
    if Z_far is not None:
        out.update(z_near=Zs[0], z_far=Zs[1], margin=float(margin), K=K,
                   near_fraction=near_decisions / max(decisions, 1))
    return out


def _check_rollout_args(run_dir, cfg, first, Zs: list, d: int, every: int | None) -> int:
    """Check the ``z`` rows (and that a near/far rule has ``near_obstacles``); returns the
    steps between decisions. Closes ``first`` before raising."""
    import numpy as np

    for A in Zs:
        if A.ndim != 2 or A.shape != Zs[0].shape or A.shape[1] != d or np.any(A < 0) \
                or np.any(A > 1):
            first.close()
            raise InputError(f"z must have shape (n, {d}) with entries in [0, 1]", "Z",
                             "argument")
    if len(Zs) > 1 and not hasattr(first.unwrapped, "near_obstacles"):
        first.close()
        raise InputError("a near/far rule needs an env with near_obstacles(xy) (the "
                         "corridor)", "env_id", str(run_dir))
    K = int(cfg.meta.K if every is None else every)
    if K < 1:
        first.close()
        raise InputError(f"must be >= 1, got {K}", "every", "argument")
    return K


def _lockstep_envs(cfg, first, n: int, env_fn) -> list:
    """``first`` and enough more envs for ``min(n, MAX_LOCKSTEP_ENVS)`` rows at once."""
    from continuous.runtime import make_env

    # one block of envs, reused (reset with each episode's seed) by every block of rows
    # and, from the pool, by later rollouts: memory freed by closing envs is not returned
    # to the OS
    need = min(n, MAX_LOCKSTEP_ENVS) - 1
    if env_fn is None:
        pool = _ENV_POOL.setdefault((cfg.env_id, cfg.env_kwargs), [])
        pool.extend(make_env(cfg.env_id, cfg.env_kwargs) for _ in range(need - len(pool)))
        return [first, *pool[:need]]
    return [first, *(env_fn() for _ in range(need))]


def _lockstep_block(envs: list, seeds: list[int], rows: list, total: Any, actor, device: str,
                    K: int, margin: float) -> tuple[int, int]:
    """Run one episode per env (reset with its seed) greedily under its row's ``z`` (for a
    near/far rule, ``rows = [z_near, z_far]``, chosen every ``K`` steps); adds each
    episode's reward vector to its row of ``total``. Returns the number of decisions and
    of those taken near the obstacles."""
    import numpy as np
    import torch

    from continuous.td3 import policy

    space = envs[0].action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    obs = np.stack([e.reset(seed=s)[0] for e, s in zip(envs, seeds)])
    alive = np.ones(len(envs), dtype=bool)
    zz = rows[0].copy()
    decisions = near_decisions = t = 0
    while alive.any():
        idx = np.flatnonzero(alive)
        if len(rows) > 1 and t % K == 0:  # every episode starts at t = 0
            near = np.asarray([bool(envs[i].unwrapped.near_obstacles(obs[i, :2], margin))
                               for i in idx])
            zz[idx] = np.where(near[:, None], rows[0][idx], rows[1][idx])
            decisions += len(idx)
            near_decisions += int(near.sum())
        with torch.no_grad():
            o = torch.as_tensor(obs[idx].astype(np.float32), device=device)
            a = policy(actor, o, torch.as_tensor(zz[idx], device=device))
            a = a.cpu().numpy().astype(np.float64)
        act = (low + 0.5 * (a + 1.0) * (high - low)).astype(space.dtype)
        for j, i in enumerate(idx):
            o2, r, term, trunc, _ = envs[i].step(act[j])
            total[i] += np.asarray(r, dtype=np.float64)
            obs[i] = o2
            if term or trunc:
                alive[i] = False
        t += 1
    return decisions, near_decisions


def best_fixed_z(res: dict[str, Any], b: float | None = None) -> dict[str, Any]:
    """Pick the best feasible ``z`` (highest mean task return with mean cost ≤ b; ``b``
    defaults to the run's threshold)."""
    import numpy as np

    ret, cost = np.asarray(res["task_return"]), np.asarray(res["cost"])
    b = res["threshold"] if b is None else float(b)
    feasible = cost <= b
    out = {
        "status": "ok" if feasible.any() else "infeasible",
        "n_feasible": int(feasible.sum()),
        "n_z": len(ret),
        "min_cost": float(cost.min()),
    }
    i_min = int(np.argmin(cost))
    out["min_cost_z"] = res["z"][i_min].tolist()
    if feasible.any():
        i = int(np.flatnonzero(feasible)[np.argmax(ret[feasible])])
        out["best"] = {
            "z": res["z"][i].tolist(),
            "task_return": float(ret[i]),
            "cost": float(cost[i]),
            "index": i,
        }
    else:
        out["best"] = None
    i_un = int(np.argmax(ret))
    out["best_unconstrained"] = {
        "z": res["z"][i_un].tolist(),
        "task_return": float(ret[i_un]),
        "cost": float(cost[i_un]),
    }
    return out


def _episode_stats(per_r: Any, per_c: Any) -> dict[str, Any]:
    """Means and standard errors of one ``z``'s per-episode task returns and costs."""
    import numpy as np

    n = len(per_r)
    scale = 1.0 / np.sqrt(n)
    return {
        "task_return": float(np.mean(per_r)), "cost": float(np.mean(per_c)),
        "task_return_se": float(np.std(per_r, ddof=1) * scale) if n > 1 else None,
        "cost_se": float(np.std(per_c, ddof=1) * scale) if n > 1 else None,
    }


def _vector_stats(res: dict[str, Any], j: int) -> dict[str, Any]:
    """Row ``j``'s per-channel mean vector return and 95 % interval (``eval_mo`` style)."""
    if "vector_return" not in res:
        return {}
    return {"vector_return": [float(x) for x in res["vector_return"][j]],
            "vector_return_ci": [[float(x) for x in r] for r in res["vector_return_ci"][j]],
            "reward_names": list(res["reward_names"])}


def confirm_fixed_z(
    run_dir: str | Path, res: dict[str, Any], pick: dict[str, Any], top: int = 5,
    episodes: int = 15, seed: int = 0, device: str = "cpu", env_fn=None,
    b: float | None = None, test: int = 0, evaluate=None,
) -> dict[str, Any]:
    """Re-evaluate the search's ``top`` best feasible ``z`` (by search return; the
    ``top`` least costly ones if none is feasible) on ``episodes`` fresh episodes
    (:data:`CONFIRM_STREAM`).

    The best of many noisy means is biased upwards: the search's ``best`` overstates what
    that ``z`` returns, and understates its cost, by about the spread of its few episodes.
    The held-out means of the same ``z`` are unbiased; ``selected`` is the search's choice
    measured on them, ``best`` the highest held-out return with held-out cost ``≤ b``
    among the candidates (a maximum over ``top`` means, so still optimistic: chosen on the
    same episodes that measure it, its return is overstated and its cost understated by
    about a standard error, which are given). ``test > 0`` measures that choice once more,
    on ``test`` episodes of :data:`TEST_STREAM` that chose nothing: ``test`` holds its
    unbiased return and cost, and ``feasible`` whether that cost is ``≤ b`` (``test`` is
    ``None`` when no candidate was feasible). ``b`` defaults to the run's threshold;
    ``pick`` must be :func:`best_fixed_z` at the same ``b``. ``evaluate(indices,
    episodes, stream)`` measures rows of ``res`` (default: the fixed ``z`` ``res["z"]`` on
    the checkpoint that measured ``res``; :func:`near_far_search` passes its rules)."""
    import numpy as np

    ret, cost = np.asarray(res["task_return"]), np.asarray(res["cost"])
    b = res["threshold"] if b is None else float(b)
    feasible = np.flatnonzero(cost <= b)
    if feasible.size:
        order = feasible[np.argsort(-ret[feasible], kind="stable")]
    else:
        order = np.argsort(cost, kind="stable")
    idx = order[:top]
    if evaluate is None:
        evaluate = _fixed_z_rows(run_dir, res["z"], res["checkpoint"], seed, device, env_fn)
    held = evaluate(idx, episodes, CONFIRM_STREAM)
    per_r, per_c = held["per_episode"]["task_return"], held["per_episode"]["cost"]
    rows = [
        {"z": res["z"][i].tolist(), "index": int(i),
         "search_return": float(ret[i]), "search_cost": float(cost[i]),
         **_episode_stats(per_r[j], per_c[j]), **_vector_stats(held, j)}
        for j, i in enumerate(idx)
    ]
    ok = [r for r in rows if r["cost"] <= b]
    chosen = pick.get("best")
    best = max(ok, key=lambda r: r["task_return"]) if ok else None
    out = {
        "threshold": b,
        "episodes": episodes,
        "seed": seed,
        "stream": CONFIRM_STREAM,
        "candidates": rows,
        "selected": next((r for r in rows if chosen and r["index"] == chosen["index"]), None),
        "best": best,
    }
    if test:
        out["test"] = None if best is None else retest_fixed_z(
            run_dir, best, b, episodes=test, seed=seed, evaluate=evaluate)
    return out


def _fixed_z_rows(run_dir, Z, checkpoint, seed: int, device: str, env_fn):
    """``evaluate(indices, episodes, stream)`` of :func:`confirm_fixed_z`: rows of ``Z``
    as fixed ``z`` on the low level of ``checkpoint``."""
    def evaluate(ix, n, stream):
        return evaluate_fixed_z(run_dir, Z[ix], episodes=n, seed=seed, device=device,
                                env_fn=env_fn, stream=stream, checkpoint=checkpoint)
    return evaluate


def retest_fixed_z(
    run_dir: str | Path, row: dict[str, Any], b: float, episodes: int, seed: int = 0,
    device: str = "cpu", env_fn=None, evaluate=None, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """The confirmation's choice ``row`` (its ``z`` and grid ``index``) measured on
    ``episodes`` episodes of :data:`TEST_STREAM`: unbiased, since these episodes chose
    nothing; ``feasible`` is whether the tested cost is ``≤ b``. ``evaluate`` as in
    :func:`confirm_fixed_z` (it is given ``[row["index"]]``); default: ``row["z"]`` as a
    fixed ``z`` on ``checkpoint`` (default: the newest)."""
    import numpy as np

    if evaluate is None:
        only = _fixed_z_rows(run_dir, np.asarray([row["z"]], np.float32), checkpoint, seed,
                             device, env_fn)
        got = only(np.asarray([0]), episodes, TEST_STREAM)
    else:
        got = evaluate(np.asarray([row["index"]]), episodes, TEST_STREAM)
    stats = _episode_stats(got["per_episode"]["task_return"][0], got["per_episode"]["cost"][0])
    return {"z": row["z"], "index": row["index"], "episodes": episodes, "seed": seed,
            "stream": TEST_STREAM, **stats, **_vector_stats(got, 0),
            "feasible": bool(stats["cost"] <= b)}


# ---------------------------------------------------------------- near/far switching rule


#: Where a near/far search draws its ``z_far`` candidates from (:func:`near_far_candidates`).
FAR_POOLS = ("all", "feasible")


def near_far_candidates(
    table: list[dict[str, Any]], b: float, near_top: int, far_top: int,
    far_pool: str = "all",
) -> tuple[Any, Any]:
    """The rules a near/far search tries, from a fixed-``z`` search's ``table``: every
    pair of a ``z_near`` among the ``near_top`` best search returns with search cost
    ``≤ b`` (the least costly ones if none is) and a ``z_far`` among the ``far_top`` best
    search returns at any cost (``far_pool = "all"``: fast ``z`` away from the obstacles)
    or among those with search cost ``≤ b`` (``"feasible"``: then the ``z_near`` and
    ``z_far`` lists overlap, and every fixed ``z`` of the shorter list is one of the
    rules). A ``z`` in both lists gives the pair ``(z, z)``, which is that fixed ``z``.
    Returns ``(Z_near, Z_far)``, one row per rule."""
    import numpy as np

    if far_pool not in FAR_POOLS:
        raise InputError(f"must be one of {', '.join(FAR_POOLS)}, got {far_pool!r}",
                         "far_pool", "argument")
    Z = np.asarray([r["z"] for r in table], dtype=np.float32)
    ret = np.asarray([r["task_return"] for r in table], dtype=float)
    cost = np.asarray([r["cost"] for r in table], dtype=float)
    feas = np.flatnonzero(cost <= b)
    safe_first = (feas[np.argsort(-ret[feas], kind="stable")] if feas.size
                  else np.argsort(cost, kind="stable"))
    near = safe_first[:near_top]
    far = (np.argsort(-ret, kind="stable") if far_pool == "all" else safe_first)[:far_top]
    pairs = [(i, j) for i in near for j in far]
    return Z[[i for i, _ in pairs]], Z[[j for _, j in pairs]]


def near_far_search(
    run_dir: str | Path, Z_near: Any, Z_far: Any, episodes: int, confirm: int, top: int,
    test: int, seed: int = 0, margin: float = 0.0, device: str = "cpu", env_fn=None,
    every: int | None = None, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """The best near/far rule (:func:`evaluate_near_far`) by the fixed-``z`` protocol:
    search every rule on ``episodes`` episodes, re-measure the ``top`` best feasible on
    ``confirm`` fresh ones, and test the best of those on ``test`` more
    (:func:`confirm_fixed_z`, :func:`retest_fixed_z`), all on one checkpoint (the given
    one, else the newest when the search starts). ``res["z"]`` rows are
    ``[z_near, z_far]``."""
    import numpy as np

    Zn, Zf = np.asarray(Z_near, np.float32), np.asarray(Z_far, np.float32)

    def evaluate(ix, n, stream):
        nonlocal checkpoint  # the search's checkpoint, for the confirmation and test
        got = evaluate_near_far(run_dir, Zn[ix], Zf[ix], episodes=n, seed=seed,
                                device=device, env_fn=env_fn, stream=stream, margin=margin,
                                every=every, checkpoint=checkpoint)
        checkpoint = got["checkpoint"]
        return got

    res = evaluate(np.arange(len(Zn)), episodes, SEARCH_STREAM)
    res["z"] = np.stack([Zn, Zf], axis=1)
    pick = best_fixed_z(res)
    confirmed = (confirm_fixed_z(run_dir, res, pick, top=top, episodes=confirm, seed=seed,
                                 device=device, env_fn=env_fn, test=test, evaluate=evaluate)
                 if confirm else None)
    return {"res": res, "pick": pick, "confirmed": confirmed}
