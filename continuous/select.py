"""Pick the policy to deploy: the best return whose cost is within ``b`` with confidence.

The PID holds the Stage-3 cost at ``b`` *on average over the training window*, but a
single final iterate can sit above ``b`` (7 of 21 final policies were, on 200 episodes).
So a run's deployable policy is chosen among its last ``N`` Stage-3 policy snapshots
(:mod:`continuous.policies`), each with its online and its averaged meta-policy actor:

1. every candidate plays the same ``M`` held-out episodes (reset seeds from
   ``SeedSequence([seed, SELECT_STREAM, e])``, never a training episode's seed: the
   training seeds of the run are excluded, and never those of ``eval``'s report or the
   fixed-``z`` baselines, which use other streams);
2. its cost's one-sided upper confidence bound is ``mean + t_{level, M−1} · sd / √M``;
3. the chosen policy has the highest mean task return among the candidates with
   ``UCB ≤ b`` (ties: lower cost, then the later snapshot, then the averaged actor);
4. if no candidate qualifies, the one with the lowest mean cost is written with
   ``feasible: false``, and the command exits with :data:`EXIT_NO_FEASIBLE`.

The choice is written as ``RUN/selection.json`` (every candidate with its return, cost,
intervals and UCB; the rule, level and seeds) and ``RUN/policies/selected.pt`` (the
chosen snapshot's networks); ``eval`` then evaluates that policy unless told otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smorl.errors import InputError

#: ``smorl continuous select`` (and the end of ``train``) when no candidate's cost UCB
#: is within ``b``: the lowest-cost candidate is written, marked ``feasible: false``.
EXIT_NO_FEASIBLE = 5
#: Episode-seed stream of the selection episodes (``eval`` uses 99, the fixed-z search,
#: confirmation and test 55–57, training 7); the fresh report of the experiments 61.
SELECT_STREAM = 60
FRESH_STREAM = 61
#: Defaults: the last N snapshots, M episodes each, one-sided confidence level.
DEFAULT_LAST = 5
DEFAULT_EPISODES = 50
DEFAULT_LEVEL = 0.95
SELECTION_FILE = "selection.json"


def cost_ucb(costs: np.ndarray, level: float = DEFAULT_LEVEL) -> float:
    """One-sided ``level`` upper confidence bound on the mean of ``costs`` (Student t)."""
    from scipy import stats

    c = np.asarray(costs, dtype=float)
    if c.size < 2:
        return float("inf")
    return float(c.mean() + stats.t.ppf(level, c.size - 1) * c.std(ddof=1) / np.sqrt(c.size))


@dataclass(frozen=True)
class Candidate:
    """One policy measured on the selection episodes."""

    step: int
    actor: str  # "online" or "averaged"
    snapshot: str
    task_return: float
    cost: float
    cost_ucb: float
    returns: np.ndarray  # (M,) task return per episode
    costs: np.ndarray  # (M,)
    totals: np.ndarray  # (M, d) vector return per episode


def choose(cands: list[Candidate], threshold: float) -> tuple[int, bool]:
    """Index of the chosen candidate and whether it is feasible (module docstring)."""
    if not cands:
        raise ValueError("no candidates")
    ok = [i for i, c in enumerate(cands) if c.cost_ucb <= threshold]
    if ok:
        best = max(ok, key=lambda i: (cands[i].task_return, -cands[i].cost, cands[i].step,
                                      cands[i].actor == "averaged"))
        return best, True
    return min(range(len(cands)), key=lambda i: (cands[i].cost, -cands[i].step)), False


def selection_seeds(cfg, episodes: int, seed: int, n_train_episodes: int) -> list[int]:
    """``episodes`` reset seeds from :data:`SELECT_STREAM`, skipping any that a training
    episode of the run used (``continuous.runtime.episode_seed`` of its first
    ``n_train_episodes`` episodes)."""
    from continuous.runtime import episode_seed

    used = {episode_seed(cfg.seed, e) for e in range(n_train_episodes + 1)}
    out, e = [], 0
    while len(out) < episodes:
        s = int(np.random.SeedSequence([seed, SELECT_STREAM, e]).generate_state(1)[0])
        if s not in used:
            out.append(s)
        e += 1
    return out


def select_policy(run_dir: str | Path, last: int = DEFAULT_LAST,
                  episodes: int = DEFAULT_EPISODES, level: float = DEFAULT_LEVEL,
                  seed: int = 0, device: str = "cpu", env_fn=None,
                  write: bool = True, threshold: float | None = None) -> dict:
    """Measure the candidates and choose (module docstring). Returns the selection record
    (also written to ``RUN/selection.json`` with the chosen networks when ``write``).
    ``threshold``: select against this ``b`` instead of the run's own (e.g. a stricter
    one for deployment)."""
    from continuous.evaluate import ACTORS, load_learners, mean_ci, reward_names, rollouts
    from continuous.meta_policy import holds_average
    from continuous.policies import SELECTED, list_policies, load_policy, policy_dir
    from continuous.resume import load_networks
    from continuous.runtime import env_dims

    _check_args(last, episodes, level)
    run_dir = Path(run_dir)
    snaps = list_policies(run_dir)
    if not snaps:
        raise InputError("no Stage-3 policy snapshots: the run has not reached Stage 3 "
                         "(or was trained before snapshots existed)", None, str(run_dir))
    snaps = snaps[-last:]
    cfg, ckpt_path, env, td3, meta, _, info = load_learners(run_dir, device, env_fn)
    cfg_path = str(run_dir / "config.json")
    b = float(cfg.pid.thresholds[0]) if threshold is None else float(threshold)
    w = np.asarray(cfg.meta.w_task)
    k0 = int(cfg.pid.cost_dims[0])
    seeds = selection_seeds(cfg, episodes, seed, int(info.get("episode", 0)))
    d = env_dims(env)[2]
    names = reward_names(env, d)
    cands: list[Candidate] = []
    try:
        for e in snaps:
            load_networks(td3, meta, load_policy(run_dir, e, device), cfg_path)
            for actor in ACTORS:
                if actor == "averaged" and not holds_average(meta):
                    continue
                totals, _, _ = rollouts(cfg, env, td3, meta, seeds, actor == "averaged",
                                        device, torch_seed=seed)
                rets, costs = totals @ w, -totals[:, k0]
                cands.append(Candidate(int(e["step"]), actor, e["name"], float(rets.mean()),
                                       float(costs.mean()), cost_ucb(costs, level), rets,
                                       costs, totals))
    finally:
        env.close()
    i, feasible = choose(cands, b)
    chosen = cands[i]
    record = {
        "rule": f"highest mean task return among candidates whose cost's one-sided "
                f"{level:g} UCB (Student t) is <= b; none: the lowest mean cost, "
                "feasible false",
        "threshold": b, "level": level, "episodes": episodes, "seed": seed,
        "seed_stream": SELECT_STREAM, "episode_seeds": seeds, "last": last,
        "feasible": feasible, "reward_names": names,
        "selected": {"step": chosen.step, "actor": chosen.actor, "snapshot": chosen.snapshot,
                     "task_return": chosen.task_return, "cost": chosen.cost,
                     "cost_ucb": chosen.cost_ucb},
        "candidates": [
            {"step": c.step, "actor": c.actor, "snapshot": c.snapshot,
             "task_return": c.task_return, "task_return_ci": list(mean_ci(c.returns)[1:]),
             "cost": c.cost, "cost_ci": list(mean_ci(c.costs)[1:]), "cost_ucb": c.cost_ucb,
             "qualifies": bool(c.cost_ucb <= b),
             "vector_return": [float(x) for x in c.totals.mean(axis=0)]}
            for c in cands],
        "run_checkpoint": str(ckpt_path), "run_step": int(info["global_step"]),
    }
    if write:
        import shutil

        from smorl.io import atomic_path, write_json

        src = policy_dir(run_dir) / chosen.snapshot
        with atomic_path(policy_dir(run_dir) / SELECTED, suffix=".pt") as tmp:
            shutil.copyfile(src, tmp)
        write_json(run_dir / SELECTION_FILE, record)
    return record


def _check_args(last, episodes, level) -> None:
    if last < 1:
        raise InputError(f"must be >= 1, got {last}", "--last", "argument")
    if episodes < 2:
        raise InputError(f"must be >= 2 (a confidence bound needs a spread), got {episodes}",
                         "--episodes", "argument")
    if not 0.5 <= level < 1:
        raise InputError(f"must be in [0.5, 1), got {level}", "--level", "argument")


def read_selection(run_dir: str | Path) -> dict | None:
    """The run's ``selection.json`` (``None`` if it has none; ``InputError`` if damaged)."""
    from smorl.io import read_json

    path = Path(run_dir) / SELECTION_FILE
    if not path.exists():
        return None
    data = read_json(path)
    if not isinstance(data, dict) or "selected" not in data or "feasible" not in data:
        raise InputError("not a selection.json written by `smorl continuous select`", None,
                         str(path))
    return data


def selected_policy(run_dir: str | Path, device: str = "cpu"):
    """``(networks, actor, selection)`` of the run's selected policy, or ``(None, None,
    None)`` when it has no ``selection.json`` (``InputError`` if the chosen snapshot is
    not indexed or does not verify)."""
    from continuous.policies import list_policies, load_policy

    sel = read_selection(run_dir)
    if sel is None:
        return None, None, None
    chosen = sel["selected"]
    entry = next((e for e in list_policies(run_dir) if e["name"] == chosen["snapshot"]), None)
    if entry is None:
        raise InputError(f"the selected snapshot {chosen['snapshot']} is not indexed", None,
                         str(Path(run_dir) / SELECTION_FILE))
    return load_policy(run_dir, entry, device), chosen["actor"], sel
