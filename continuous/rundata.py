"""Reading run directories for the figures: training runs, flat baselines, best-fixed-z
results and sweeps (their curves, stage bounds, reference lines and eval z samples).

Used by ``smorl continuous plot`` and ``sweep``; the layouts read here are those of
docs/formats.md.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from smorl.errors import InputError


def expand_dirs(dirs: list[str]) -> list[Path]:
    """Sweep directories expand to their runs (and baselines); others pass through."""
    out: list[Path] = []
    for d in dirs:
        p = Path(d)
        if not p.is_dir():
            raise InputError("no such directory", "DIR", str(p))
        sweep = p / "sweep.json"
        if sweep.exists() and not (p / "progress.csv").exists():
            info = json.loads(sweep.read_text())
            for r in info.get("runs", []):
                rd = p / r["dir"]
                if (rd / "progress.csv").exists() or (rd / "fixed_z.json").exists():
                    out.append(rd)
            continue
        out.append(p)
    return out


_MISSING = object()


def _walk(v, dotted: str):
    """``v[a][b]…`` for ``dotted = "a.b…"``, or ``_MISSING``."""
    for part in dotted.split("."):
        if not isinstance(v, dict) or part not in v:
            return _MISSING
        v = v[part]
    return v


def _field(cfg_dict: dict, dotted: str):
    """``dotted`` of a run's recorded config; a field that smorl added after the run was
    written reads as its default (the behaviour the run had)."""
    v = _walk(cfg_dict, dotted)
    return _default(dotted) if v is _MISSING else v


@functools.cache
def _default_record() -> dict:
    """The default ``TrainConfig`` as it reads back from ``config.json`` (built once)."""
    from continuous.config import TrainConfig, to_dict

    return json.loads(json.dumps(to_dict(TrainConfig())))


def _default(dotted: str):
    v = _walk(_default_record(), dotted)
    if v is _MISSING:
        raise InputError("unknown config field", "--group-by", dotted)
    return v


def _shown(v) -> str:
    """A config value as a group label shows it."""
    if isinstance(v, list):
        return ",".join(map(str, v))
    return f"{v:g}" if isinstance(v, float) else str(v)


#: Group labels for fields whose ``field=value`` reads badly or misleads: ``(value, the
#: run's config dict) -> label``. Every other field reads ``field=value``.
_LABELS = {
    "meta.alpha": lambda v, cfg: f"α = {_shown(v)}",
    # 0 reads as the run's α (the field's meaning)
    "meta.stage3_alpha": lambda v, cfg: f"Stage-3 α = {v or _field(cfg, 'meta.alpha'):g}",
    # which actor Stage 3 acted with
    "meta.act_avg": lambda v, cfg: "Stage 3 acts with ω̄" if v else "Stage 3 acts with ω",
}


def group_label(cfg_dict: dict, fields: list[str]) -> str:
    parts = []
    for f in fields:
        v = _field(cfg_dict, f)
        parts.append(_LABELS[f](v, cfg_dict) if f in _LABELS else f"{f}={_shown(v)}")
    return ", ".join(parts)


def load_curves(d: Path, group_by: list[str]):
    """A :class:`continuous.figures.RunCurves` (training or flat-baseline run dir)."""
    import numpy as np

    from continuous.figures import RunCurves, series_from_rows
    from continuous.logger import read_csv

    csv_path = d / "progress.csv"
    if not csv_path.exists():
        raise InputError("no progress.csv: not a run directory", "DIR", str(d))
    try:
        rows = read_csv(csv_path)
    except (ValueError, KeyError) as exc:
        raise InputError(f"unreadable progress.csv ({exc})", "DIR", str(d)) from None
    if not rows or "step" not in rows[0]:
        raise InputError("progress.csv has no rows", "DIR", str(d))
    keys = [k for k in rows[0] if k != "step"]
    series = {k: series_from_rows(rows, k) for k in keys}
    series = {k: v for k, v in series.items() if v[0].size}
    episodes = series.get("charts/episodes")
    if (d / "baseline.json").exists():
        info = json.loads((d / "baseline.json").read_text())
        return RunCurves(
            str(d),
            info.get("label", info.get("method", "baseline")),
            series,
            None,
            info.get("total_steps"),
            info.get("threshold"),
            episodes,
        )
    cfg_path = d / "config.json"
    if not cfg_path.exists():
        raise InputError("no config.json or baseline.json next to progress.csv", "DIR", str(d))
    cfg = json.loads(cfg_path.read_text())
    bounds, total = stage_bounds(cfg, series.get("charts/stage"))
    thr = cfg.get("pid", {}).get("thresholds", [None])
    return RunCurves(
        str(d),
        group_label(cfg, group_by),
        series,
        bounds,
        total,
        float(thr[0]) if thr and thr[0] is not None else None,
        episodes if episodes is None else (np.asarray(episodes[0]), np.asarray(episodes[1])),
    )


def stage_bounds(cfg: dict, stage_series=None) -> tuple[tuple[int, int], int]:
    """``((start of Stage 2, start of Stage 3), total steps)`` of a run.

    From the config's budgets, checked against the logged ``charts/stage`` column: a run
    resumed with other budgets keeps its original ``config.json``, so where a budget
    boundary does not fall between the last row of one stage and the first row of the
    next, the boundary is taken from the log (the last row of the earlier stage); the
    total is the larger of the budget sum and the last logged step.
    """
    import numpy as np

    s1, s2, s3 = (int(cfg[f"stage{i}_steps"]) for i in (1, 2, 3))
    b2, b3, total = s1, s1 + s2, s1 + s2 + s3
    if stage_series is None or not len(stage_series[0]):
        return (b2, b3), total
    steps, st = np.asarray(stage_series[0]), np.asarray(stage_series[1])

    def fix(boundary: int, before: int) -> int:
        earlier, later = steps[st <= before], steps[st > before]
        if not later.size:
            return boundary
        lo = earlier.max() if earlier.size else 0
        return boundary if lo <= boundary < later.min() else int(lo)

    return (fix(b2, 1), fix(b3, 2)), max(total, int(steps.max()))


def load_reference(paths: list[Path]):
    """One :class:`Reference` averaging the best-fixed-``z`` results in ``paths``."""
    import numpy as np

    from continuous.figures import Reference

    rets, costs, held, tested = [], [], 0, 0
    for p in paths:
        info = json.loads((p / "fixed_z.json").read_text())
        # the tested numbers when the held-out choice was tested on further episodes
        # (unbiased), else the held-out ones when the search was confirmed, else the search's
        conf = info.get("confirmed")
        if conf is not None and conf.get("test") is not None:
            best = conf["test"]
            tested += 1
        else:
            best = conf["best"] if conf is not None else info.get("best")
        held += conf is not None and best is not None
        if best is None:
            continue
        rets.append(best["task_return"])
        costs.append(best["cost"])
    if not rets:
        return None
    how = ", tested" if tested == len(rets) else ", held out" if held == len(rets) else ""
    return Reference(
        f"best fixed z{how}, frozen low level "
        f"({len(rets)} run{'s' * (len(rets) > 1)})",
        {
            "charts/episodic_task_return": float(np.mean(rets)),
            "charts/episodic_cost": float(np.mean(costs)),
        },
    )


def eval_samples_path(d: Path) -> Path:
    p = d / "eval_z.npz"
    if p.exists():
        return p
    ej = d / "eval.json"
    if ej.exists():
        z = json.loads(ej.read_text()).get("z_samples")
        if z and Path(z).exists():
            return Path(z)
    raise InputError(
        "no eval samples (run `smorl continuous eval DIR --json DIR/eval.json`)", "DIR", str(d)
    )


def load_zsamples(dirs: list[Path], group_by: list[str]):
    """Per group, the pooled eval decisions of its runs with their obstacle phase."""
    import numpy as np

    from continuous.figures import ZSamples
    from smorl.conventions import CORRIDOR_REWARD_NAMES

    pooled: dict[str, dict[str, list]] = {}
    meta: dict[str, tuple] = {}
    envs: dict[tuple[str, str], object] = {}
    for d in dirs:
        cfg_path = d / "config.json"
        if not cfg_path.exists():
            raise InputError("Figure 4 needs training runs (no config.json)", "DIR", str(d))
        cfg = json.loads(cfg_path.read_text())
        label = group_label(cfg, group_by)
        with np.load(eval_samples_path(d), allow_pickle=False) as f:
            arr = {k: f[k] for k in ("obs", "z", "mu", "log_std")}
        env_key = (cfg["env_id"], cfg.get("env_kwargs", ""))
        if env_key not in envs:
            envs[env_key] = unwrapped_env(*env_key)
        env = envs[env_key]
        if not hasattr(env, "phase"):
            raise InputError(
                "Figure 4 needs an env with phase() and near_obstacles() (the corridor)",
                "env_id",
                str(cfg_path),
            )
        xy = arr["obs"][:, :2].astype(float)
        goal = xy + arr["obs"][:, 4:6].astype(float)
        phase = np.asarray(env.phase(xy, goal))
        near = np.asarray(env.near_obstacles(xy))
        g = pooled.setdefault(label, {"z": [], "phase": [], "near": [], "mu": [], "log_std": []})
        for k, v in (
            ("z", arr["z"]),
            ("phase", phase),
            ("near", near),
            ("mu", arr["mu"]),
            ("log_std", arr["log_std"]),
        ):
            g[k].append(v)
        names = tuple(getattr(env, "reward_names", CORRIDOR_REWARD_NAMES))
        meta[label] = (names, int(cfg["pid"]["cost_dims"][0]))
    out = []
    for label, g in pooled.items():
        cat = {k: np.concatenate(v) for k, v in g.items()}
        out.append(
            ZSamples(
                label,
                cat["z"],
                cat["phase"].astype(int),
                cat["near"].astype(bool),
                cat["mu"],
                cat["log_std"],
                *meta[label],
            )
        )
    return out


def load_fixed_points(path: Path):
    """``(cost, return)`` arrays of the fixed ``z`` in a z_response.json or fixed_z.json."""
    import numpy as np

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"unreadable ({exc})", "--fixed", str(path)) from None
    if "grid" in data:
        cost = list(data["grid"]["cost"]) + list(np.ravel(data["sweeps"]["cost"]))
        ret = list(data["grid"]["task_return"]) + list(np.ravel(data["sweeps"]["task_return"]))
    elif "table" in data:
        cost = [row["cost"] for row in data["table"]]
        ret = [row["task_return"] for row in data["table"]]
    else:
        raise InputError("neither a z_response.json nor a fixed_z.json", "--fixed", str(path))
    return np.asarray(cost, dtype=float), np.asarray(ret, dtype=float)


def load_fixed_held_out(path: Path) -> dict[str, dict]:
    """The held-out confirmations of a fixed_z.json by cost budget (``f"{b:g}"`` →
    ``baseline fixed-z --confirm``'s record at that ``b``: ``best``, ``selected``, …);
    empty for a z_response.json or an unconfirmed search."""
    data = json.loads(path.read_text())
    out = {}
    if "confirmed" in data and "threshold" in data:
        out[f"{float(data['threshold']):g}"] = data["confirmed"]
    for key, rec in (data.get("by_threshold") or {}).items():
        if "confirmed" in rec:
            out[key] = rec["confirmed"]
    return out


def unwrapped_env(env_id: str, env_kwargs: str):
    """The unwrapped env of a run (for its reward names and obstacle phase)."""
    from continuous.runtime import make_env

    return make_env(env_id, env_kwargs).unwrapped
