"""How a trained low level answers ``z``: ``smorl continuous zresponse RUN_DIR --out DIR``.

The hierarchical method can only trade return for safety if the low level's behaviour
moves with ``z``. This measures it: the frozen low level of a run is driven greedily
with ``z`` held fixed for whole episodes (the lock-step evaluator of the fixed-``z``
baseline, :func:`continuous.baselines.evaluate_fixed_z`) on

- **axis sweeps**: each dimension ``z_k`` over ``linspace(0, 1, levels)`` with the other
  dimensions at ½;
- **the product grid** ``linspace(0, 1, zgrid)^d``.

It writes ``DIR/z_response.json`` (every evaluated ``z`` with its mean episodic task
return ``w_task·Σ r`` and cost ``Σ c``, raw units) and ``DIR/z_response.png``: cost and
return along each axis, and cost against return of every grid ``z`` with the threshold.

The summary answers the two questions of a usable z-space:

- ``cost_ratio``: cost at ``z_cost = 0`` over cost at ``z_cost = 1`` on the sweep of the
  cost dimension (others at ½) — how strongly the cost weight acts;
- ``grid_cost_ratio``: the same ratio for the grid's marginal means (mean cost over the
  grid points with ``z_cost = 0`` over the mean with ``z_cost = 1``): the sweep is one
  slice through the middle of the cube, where a competent low level may be safe anyway;
- ``feasible_return_fraction``: the best task return among the evaluated ``z`` with
  cost ≤ b, over the best task return among all of them.

``--critic`` adds what the run's *meta-policy critic* believes along the same axis sweeps:
on the last ``n`` high-level states of its replay buffer, at the checkpoint's λ, the mean
``J_λ(s, z)`` and the raw value of each reward channel (``critic_sweeps``). A critic that is
flat in ``z`` gives the reparameterised actor no gradient, and the entropy term then
keeps ω broad.

``critic_sweeps["same_state"]`` checks the critic against measured effects at the same
states. ``critic[k][i]``: the critic's mean change of channel ``i`` (raw units, twin mean)
when ``z_k`` goes from 0 to 1 with the other weights as stored, over the replay's last
decisions. ``probes[k][i]``: the same change as the options measured it, when the run
stored ``meta.probes`` counterfactual options. It is least squares of each option's
return on ``z`` with one intercept per state, over the groups of options run from one
state, with standard errors ``probes_se``. The probes measure one decision's return; the
critic's value also holds the decision's effect on later ones through the next state.
``None`` when the run has no probes. An ω that picks ``z`` by state confounds any slope
fitted across states; within a state it cannot.

``grid_marginals[k][j]`` holds the mean return and cost over the grid points whose
``z_k`` is the ``j``-th grid level.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from continuous.replay import last_rows
from smorl.errors import InputError


def axis_sweeps(d: int, levels: int, mid: float = 0.5) -> np.ndarray:
    """``(d·levels, d)``: row ``k·levels + j`` has ``z_k = j/(levels−1)``, the rest ``mid``."""
    Z = np.full((d * levels, d), mid, dtype=np.float32)
    t = np.linspace(0.0, 1.0, levels, dtype=np.float32)
    for k in range(d):
        Z[k * levels : (k + 1) * levels, k] = t
    return Z


def summarise(sweep_ret: np.ndarray, sweep_cost: np.ndarray, grid_ret: np.ndarray,
              grid_cost: np.ndarray, cost_dim: int, b: float) -> dict[str, Any]:
    """The summary numbers (module docstring) from the sweeps ``(d, levels)`` and grid."""
    c0, c1 = float(sweep_cost[cost_dim, 0]), float(sweep_cost[cost_dim, -1])
    ret = np.concatenate([sweep_ret.ravel(), grid_ret])
    cost = np.concatenate([sweep_cost.ravel(), grid_cost])
    best = float(ret.max())
    feas = cost <= b
    best_feas = float(ret[feas].max()) if feas.any() else None
    return {
        "cost_at_zcost_0": c0,
        "cost_at_zcost_1": c1,
        "cost_ratio": c0 / c1 if c1 > 0 else float("inf"),
        "best_return": best,
        "best_feasible_return": best_feas,
        "feasible_return_fraction": (best_feas / best if best_feas is not None and best > 0
                                     else None),
        "n_feasible": int(feas.sum()),
        "n_z": len(ret),
    }


def z_response(run_dir: str | Path, levels: int = 5, zgrid: int = 3, episodes: int = 2,
               seed: int = 0, device: str = "cpu") -> dict[str, Any]:
    """Evaluate the sweeps and the grid (one lock-step batch); see the module docstring."""
    from continuous.baselines import evaluate_fixed_z
    from continuous.evaluate import load_run
    from smorl.zgrid import product_grid

    cfg, _ = load_run(run_dir, device)
    d = len(cfg.meta.w_task)
    sweeps = axis_sweeps(d, levels)
    grid = product_grid(zgrid, d).astype(np.float32) if zgrid >= 2 else np.zeros((0, d))
    Z = np.concatenate([sweeps, grid])
    res = evaluate_fixed_z(run_dir, Z, episodes=episodes, seed=seed, device=device)
    n = len(sweeps)
    ret, cost = np.asarray(res["task_return"]), np.asarray(res["cost"])
    k = int(cfg.pid.cost_dims[0])
    b = float(res["threshold"])
    names = _reward_names(cfg, d)
    out = {
        "run_dir": str(run_dir), "checkpoint": res["checkpoint"], "step": res["step"],
        "threshold": b, "episodes": episodes, "seed": seed, "levels": levels, "zgrid": zgrid,
        "reward_names": names, "cost_dim": k,
        "sweeps": {"z": sweeps, "task_return": ret[:n].reshape(d, levels),
                   "cost": cost[:n].reshape(d, levels)},
        "grid": {"z": grid, "task_return": ret[n:], "cost": cost[n:]},
    }
    out["summary"] = summarise(out["sweeps"]["task_return"], out["sweeps"]["cost"],
                               ret[n:], cost[n:], k, b)
    out["grid_marginals"] = grid_marginals(grid, ret[n:], cost[n:])
    if out["grid_marginals"]:
        m = out["grid_marginals"][k]
        lo, hi = m[0]["cost"], m[-1]["cost"]
        out["summary"]["grid_cost_ratio"] = lo / hi if hi > 0 else float("inf")
    return out


def grid_marginals(grid: np.ndarray, ret: np.ndarray, cost: np.ndarray) -> list[list[dict]]:
    """Per dimension ``k`` and grid level ``v``: mean return and cost over the grid points
    with ``z_k = v`` (empty list for an empty grid)."""
    if not len(grid):
        return []
    out = []
    for k in range(grid.shape[1]):
        rows = []
        for v in np.unique(grid[:, k]):
            m = grid[:, k] == v
            rows.append({"z": float(v), "task_return": float(ret[m].mean()),
                         "cost": float(cost[m].mean()), "n": int(m.sum())})
        out.append(rows)
    return out


def critic_sweeps(run_dir: str | Path, levels: int = 5, n_states: int = 2000,
                  device: str = "cpu") -> dict[str, Any]:
    """The meta critic's mean ``J_λ`` and raw channel values along each axis sweep
    (module docstring), twin-min as in the actor's loss, in raw units."""
    import torch

    from continuous.evaluate import load_learners
    from continuous.meta_policy import critic_value, meta_critic, read_critics
    from continuous.runtime import env_dims

    cfg, _, env, _, meta, arrays, info = load_learners(run_dir, device)
    obs_dim, _, d = env_dims(env)
    env.close()
    obs = np.asarray(arrays.get("hl/obs", np.zeros((0, obs_dim))))[-n_states:]
    if not len(obs):
        raise InputError("the run has no high-level transitions yet (Stage 1 only)", "--critic",
                         str(run_dir))
    scale = np.asarray(arrays.get("meta_scale", np.ones(d)), dtype=np.float64)
    lam = np.array([c["lam"] for c in info["pid"]["controllers"]], dtype=np.float64)
    k = [int(c) for c in cfg.pid.cost_dims]
    f32 = torch.float32
    w = torch.as_tensor(np.asarray(cfg.meta.w_task) / scale, dtype=f32, device=device)
    lam_t = torch.as_tensor(lam / scale[k], dtype=f32, device=device)
    b_t = torch.as_tensor(np.asarray(cfg.pid.thresholds) * scale[k], dtype=f32, device=device)
    o = torch.as_tensor(obs, dtype=f32, device=device)
    J = np.zeros((d, levels))
    psi = np.zeros((d, levels, d))
    sweeps = axis_sweeps(d, levels)
    with torch.no_grad():
        for i, z in enumerate(sweeps):
            zt = torch.as_tensor(np.tile(z, (len(obs), 1)), device=device)
            q = meta_critic(meta.critic, o, zt, cfg.meta, head=meta.z_head)  # 0 before Stage 3
            j = read_critics(critic_value(q, d, w, k, lam_t, b_t), cfg.meta)
            J[i // levels, i % levels] = float(j.mean())
            psi[i // levels, i % levels] = q[..., :d].mean((0, 1)).cpu().numpy() / scale
    return {"lambda": lam.tolist(), "states": len(obs), "J": J, "psi": psi,
            "J_range_per_axis": (J.max(1) - J.min(1)).tolist(),
            "same_state": same_state_slopes(meta, cfg.meta, arrays, scale, device=device)}


def probe_groups(obs: np.ndarray) -> np.ndarray:
    """Group id of each replay row: consecutive rows with the same stored state (a
    decision and its probes) share one; ids count from 0 in row order."""
    same = np.all(obs[1:] == obs[:-1], axis=1)
    return np.concatenate([[0], np.cumsum(~same)])


def within_state_slopes(z: np.ndarray, ret: np.ndarray, gid: np.ndarray):
    """Least squares of ``ret (n, c)`` on ``z (n, d)`` with one intercept per group
    (groups of one row carry no information and are dropped): slopes ``(d, c)``, their
    standard errors and the number of groups used; ``None`` if no group has two rows."""
    counts = np.bincount(gid)
    keep = counts[gid] > 1
    if not keep.any():
        return None
    g = gid[keep]
    _, g = np.unique(g, return_inverse=True)
    zk, rk = z[keep].astype(np.float64), ret[keep].astype(np.float64)
    n_g = np.bincount(g)
    zd = zk - (np.stack([np.bincount(g, zk[:, j]) for j in range(zk.shape[1])], 1)
               / n_g[:, None])[g]
    rd = rk - (np.stack([np.bincount(g, rk[:, j]) for j in range(rk.shape[1])], 1)
               / n_g[:, None])[g]
    beta, *_ = np.linalg.lstsq(zd, rd, rcond=None)
    dof = max(1, len(zd) - len(n_g) - zd.shape[1])
    sigma2 = ((rd - zd @ beta) ** 2).sum(0) / dof
    se = np.sqrt(np.outer(np.diag(np.linalg.pinv(zd.T @ zd)), sigma2))
    return beta, se, len(n_g)


def same_state_slopes(meta, mcfg, arrays: dict, scale: np.ndarray, n_rows: int = 12000,
                      device: str = "cpu") -> dict[str, Any]:
    """``critic_sweeps["same_state"]`` (module docstring) on the replay's last
    ``n_rows`` rows."""
    import torch

    from continuous.meta_policy import meta_critic

    size = int(np.asarray(arrays["hl/_size"]))
    ptr = int(np.asarray(arrays.get("hl/_ptr", size)))
    idx = last_rows(ptr, size, n_rows)  # the last rows in insertion order
    n = len(idx)
    obs, z = arrays["hl/obs"][idx], arrays["hl/z"][idx].astype(np.float32)
    d = z.shape[1]
    o = torch.as_tensor(obs, dtype=torch.float32, device=device)
    critic = np.zeros((d, d))
    with torch.no_grad():
        for k in range(d):
            ends = []
            for v in (0.0, 1.0):
                zk = z.copy()
                zk[:, k] = v
                q = meta_critic(meta.critic, o, torch.as_tensor(zk, device=device), mcfg,
                                head=meta.z_head)
                ends.append(q[..., :d].mean((0, 1)).cpu().numpy() / scale)
            critic[k] = ends[1] - ends[0]
    fit = within_state_slopes(z, arrays["hl/ret"][idx], probe_groups(obs))
    return {"rows": n, "critic": critic.tolist(),
            "probes": None if fit is None else fit[0].tolist(),
            "probes_se": None if fit is None else fit[1].tolist(),
            "probe_states": 0 if fit is None else fit[2]}


def _reward_names(cfg, d: int) -> list[str]:
    from continuous.runtime import make_env

    try:
        env = make_env(cfg.env_id, cfg.env_kwargs)
    except InputError:
        return [f"r{i}" for i in range(d)]
    names = list(getattr(env.unwrapped, "reward_names", [f"r{i}" for i in range(d)]))
    env.close()
    return names


def plot_z_response(res: dict[str, Any], out: str | Path, title: str = "") -> None:
    """Three panels: cost vs ``z_k``, task return vs ``z_k`` (others ½), grid scatter (the
    last only when there is a grid: ``--zgrid 0`` draws the sweeps alone)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from continuous.figures import _COLORS, _save

    sw, gr = res["sweeps"], res["grid"]
    names, k, b = res["reward_names"], res["cost_dim"], res["threshold"]
    t = np.linspace(0.0, 1.0, res["levels"])
    has_grid = len(gr["z"]) > 0
    fig, axes = plt.subplots(1, 3 if has_grid else 2, figsize=(15 if has_grid else 10, 4.4))
    for i, name in enumerate(names):
        c = _COLORS[i % len(_COLORS)]
        lw = 2.6 if i == k else 1.6
        axes[0].plot(t, sw["cost"][i], "o-", color=c, lw=lw, label=f"z_{name}")
        axes[1].plot(t, sw["task_return"][i], "o-", color=c, lw=lw, label=f"z_{name}")
    axes[0].axhline(b, color="k", ls="--", lw=1, label=f"threshold b = {b:g}")
    axes[0].set_ylabel("episodic cost (collisions / episode)")
    axes[1].set_ylabel("episodic task return")
    for ax, what in zip(axes[:2], ("cost", "task return")):
        ax.set_xlabel("value of the swept weight z_k (the others at 0.5)")
        ax.set_title(f"{what} along each z axis")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    s = res["summary"]
    if has_grid:
        ax = axes[2]
        sc = ax.scatter(gr["cost"], gr["task_return"], c=np.asarray(gr["z"])[:, k],
                        cmap="viridis", vmin=0, vmax=1, s=28, edgecolor="k", linewidth=0.3)
        fig.colorbar(sc, ax=ax, label=f"z_{names[k]}")
        ax.axvline(b, color="k", ls="--", lw=1, label=f"b = {b:g}")
        if s["best_feasible_return"] is not None:
            ax.axhline(s["best_feasible_return"], color="#d62728", ls=":", lw=1.2,
                       label=f"best feasible return {s['best_feasible_return']:.0f}")
        ax.set_xlabel("episodic cost (collisions / episode)")
        ax.set_ylabel("episodic task return")
        ax.set_title(f"every z of the {res['zgrid']}^{len(names)} grid")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    head = title or f"z-response of the low level of {Path(res['run_dir']).name}"
    frac = s["feasible_return_fraction"]
    ratios = f"sweep {s['cost_at_zcost_0']:.1f} → {s['cost_at_zcost_1']:.1f}"
    if "grid_cost_ratio" in s:
        gm = res["grid_marginals"][k]
        ratios += f", grid mean {gm[0]['cost']:.1f} → {gm[-1]['cost']:.1f}"
    fig.suptitle(f"{head} (step {res['step']}, {res['episodes']} episodes per z)\n"
                 f"cost from z_{names[k]} = 0 to 1: {ratios}; best feasible / best return "
                 f"= {'—' if frac is None else f'{frac:.2f}'}", fontsize=11)
    fig.tight_layout()
    _save(fig, str(out), 130)
    plt.close(fig)

