"""``smorl continuous sweep``: seeds × α (× any config field) in parallel, gathered in one place.

::

    smorl continuous sweep --preset paper --seeds 0,1,2 --alpha 2,0.2 \\
        [--td3.batch_size 128,256 …] [--workers n | --ray ADDRESS] --out DIR

Every combination is one training run (``smorl continuous train`` semantics: the preset,
then the config-field overrides, seed and α) followed by an evaluation
(``smorl continuous eval``). Layout of ``DIR``::

    sweep.json          the plan and, per run, status / message / eval summary (rewritten
                        atomically as runs finish)
    runs/<name>/        each run's directory (config.json, progress.csv, tb/,
                        checkpoints/, eval.json, eval_z.npz, result.json, worker.log)
    figure3.png         Figure 3 of the finished runs (one group per α and swept field value)
    figure4.png         Figure 4 (when the env knows where its obstacles are)
    summary.json        the numbers behind the figures (Q1 per run, Q2 per group)

**Executors.** By default a local pool of ``--workers`` processes (default: CPU count),
each run in its own ``python -m continuous.sweep --worker SPEC`` subprocess so that a
crash takes down only that run. ``--ray ADDRESS`` submits one Ray task per run
(``pip install 'smorl[ray]'``): ``local`` starts a private local instance, ``auto`` joins
the cluster this machine belongs to, anything else is passed to ``ray.init(address=…)``.
A Ray task returns the run's small files (not the checkpoints), and the driver writes
them into ``DIR/runs/<name>/``, so the cluster needs no shared file system.

**Failures.** A run that raises, exits non-zero or stops on a NaN is marked ``failed``
in ``sweep.json`` with the tail of its log; the others go on and are plotted. The exit
code is 0 if every run finished, 1 otherwise. Rerunning the same command skips finished
runs and resumes interrupted ones from their checkpoints. A killed driver takes its
local workers down with it (SIGTERM: each checkpoints and stops), and a run directory is
locked while a trainer holds it, so a rerun never trains one run twice at once.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from smorl.errors import InputError

#: Small files a run produces (what a Ray task sends back; checkpoints stay remote).
RESULT_FILES = (
    "config.json",
    "progress.csv",
    "eval.json",
    "eval_z.npz",
    "result.json",
    "worker.log",
)


# ---------------------------------------------------------------- the plan


def _floats(text: str, name: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(
            f"expected comma-separated numbers, got {text!r}", name, "argument"
        ) from None
    if not vals:
        raise InputError("needs at least one value", name, "argument")
    return vals


def _ints(text: str, name: str) -> list[int]:
    vals = _floats(text, name)
    if any(not v.is_integer() for v in vals):
        raise InputError(f"expected comma-separated integers, got {text!r}", name, "argument")
    return [int(v) for v in vals]


def _slug(v: str) -> str:
    keep = "".join(c if c.isalnum() or c in ".-" else "_" for c in v)
    return keep[:40]


def plan(
    preset: str, seeds: list[int], alphas: list[float], sets: list[tuple[str, list[str]]],
    base: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """One spec per combination: ``{"name", "preset", "overrides", "grid"}``; ``base``
    holds overrides every run starts from (a config file's fields, ``sweep --config``).

    Every spec's config is built and validated here, so a typo fails before anything runs.
    """
    from continuous.config import PRESETS, override, validate

    if preset not in PRESETS:
        raise InputError(
            f"unknown preset (choose from {', '.join(sorted(PRESETS))})", "--preset", "argument"
        )
    varying = [(n, v) for n, v in sets if len(v) > 1]
    fixed = {n: v[0] for n, v in sets if len(v) == 1}
    specs = []
    combos = itertools.product(alphas, *(v for _, v in varying), seeds)
    for combo in combos:
        alpha, *vals, seed = combo
        grid = {"meta.alpha": alpha, **{n: val for (n, _), val in zip(varying, vals)}}
        overrides = {
            "progress": "false",
            "torch_threads": "1",
            **(base or {}),
            **fixed,
            **{n: val for (n, _), val in zip(varying, vals)},
            "meta.alpha": repr(alpha),
            "seed": str(seed),
        }
        validate(override(PRESETS[preset], overrides))
        name = "-".join(
            [
                f"alpha{alpha:g}",
                *(f"{n.split('.')[-1]}{_slug(v)}" for (n, _), v in zip(varying, vals)),
                f"seed{seed}",
            ]
        )
        specs.append(
            {"name": name, "preset": preset, "overrides": overrides, "grid": grid, "seed": seed}
        )
    names = [s["name"] for s in specs]
    if len(set(names)) != len(names):
        raise InputError(
            "two combinations share a run name (repeated values?)", "config fields", "argument"
        )
    return specs


# ---------------------------------------------------------------- one run (in a worker)


def run_one(spec: dict[str, Any], run_dir: str, episodes: int) -> dict[str, Any]:
    """Train (or resume) and evaluate one run in ``run_dir``; writes and returns
    ``result.json`` (``status``: ``done`` or ``failed``, ``message``, ``eval``)."""
    return run_many([spec], [run_dir], episodes)[0]


def run_many(specs: list[dict[str, Any]], run_dirs: list[str], episodes: int) -> list[dict]:
    """:func:`run_one` for several runs trained in lockstep (``--batch``;
    :mod:`continuous.lockstep`), then evaluated one after another. A single run trains
    alone, exactly as ``smorl continuous train``."""
    from continuous import checkpoint as ckpt
    from continuous.config import PRESETS, override, validate
    from smorl.io import write_json

    t0 = time.time()
    dirs = [Path(d) for d in run_dirs]
    for rd in dirs:
        rd.mkdir(parents=True, exist_ok=True)
    results = [{"name": s["name"], "status": "failed", "message": "", "grid": s["grid"]}
               for s in specs]
    trained: list = [None] * len(specs)
    try:
        from continuous.lockstep import train_batch
        from continuous.trainer import train

        cfgs = [validate(override(PRESETS[s["preset"]], s["overrides"])) for s in specs]
        resume = [bool(ckpt.checkpoints_newest_first(rd)) for rd in dirs]
        trained = ([train(cfgs[0], dirs[0], resume=resume[0])] if len(specs) == 1
                   else train_batch(cfgs, dirs, resume=resume))
        for result, res, flag in zip(results, trained, resume):
            result["train"] = {"status": res.status, "step": res.step,
                               "message": res.message, "resumed": flag}
    except Exception as exc:  # reported, never lost: the sweep goes on
        _failed(results, exc)
    for result, res, rd in zip(results, trained, dirs):
        if res is not None:
            _evaluate_run(result, res, rd, episodes)
        result["seconds"] = round(time.time() - t0, 2)
        write_json(rd / "result.json", result)
    return results


def _failed(results: list[dict], exc: Exception) -> None:
    import traceback

    for result in results:
        result["message"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc()[-4000:]


def _evaluate_run(result: dict, res, rd: Path, episodes: int) -> None:
    from smorl.io import save_npz, write_json

    if res.status != "done":
        result["message"] = f"training {res.status}: {res.message}"
        return
    try:
        from continuous.evaluate import evaluate
        from continuous.select import selected_policy

        tensors, actor, sel = selected_policy(rd)  # the policy the run ships, if chosen
        summary, arrays = evaluate(rd, episodes=episodes, seed=0, actor=actor or "averaged",
                                   policy_tensors=tensors)
        summary["policy"] = "latest" if sel is None else "selected"
        save_npz(rd / "eval_z.npz", **arrays)
        summary["z_samples"] = str(rd / "eval_z.npz")
        write_json(rd / "eval.json", summary)
        result["eval"] = {k: summary[k] for k in ("task_return", "cost", "entropy")}
        result["status"] = "done"
        result["message"] = res.message
    except Exception as exc:
        _failed([result], exc)


def _worker_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    jobs = spec.get("batch", [spec])
    res = run_many(jobs, [j["run_dir"] for j in jobs], jobs[0]["episodes"])
    return 0 if all(r["status"] == "done" for r in res) else 1


def batches(jobs: list[dict], size: int) -> list[list[dict]]:
    """Jobs in groups of at most ``size`` whose runs can share a lockstep batch (same
    :func:`continuous.lockstep.batch_key`), in plan order."""
    from continuous.config import PRESETS, override
    from continuous.lockstep import batch_key

    by_key: dict[tuple, list[dict]] = {}
    for j in jobs:
        key = batch_key(override(PRESETS[j["preset"]], j["overrides"]))
        by_key.setdefault(key, []).append(j)
    out = []
    for group in by_key.values():
        out.extend(group[i : i + size] for i in range(0, len(group), size))
    return out


# ---------------------------------------------------------------- executors


def _log_tail(path: Path, n: int = 12) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(lines[-n:])


def _die_with_parent() -> None:
    """In a worker before exec (Linux): SIGTERM when the sweep driver dies, so a killed
    driver leaves no orphan training on; the trainer checkpoints on SIGTERM and exits, and
    rerunning the sweep resumes it. Elsewhere a no-op."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except Exception:
        pass


def run_local(jobs: list[dict], workers: int, on_done, batch: int = 1) -> None:
    """Each job (or each lockstep group of up to ``batch`` jobs) in its own subprocess,
    ``workers`` at a time (threads wait on them)."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    def one(group: list[dict]) -> list[dict]:
        rd = Path(group[0]["run_dir"])
        for j in group:
            Path(j["run_dir"]).mkdir(parents=True, exist_ok=True)
        spec_path = rd / "spec.json"
        spec_path.write_text(json.dumps(group[0] if len(group) == 1 else {"batch": group}))
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("MKL_NUM_THREADS", "1")
        with open(rd / "worker.log", "ab") as log:
            proc = subprocess.run(
                [sys.executable, "-m", "continuous.sweep", "--worker", str(spec_path)],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                cwd=os.getcwd(),
                check=False,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        for j in group[1:]:  # one log for the group; each run keeps a copy
            (Path(j["run_dir"]) / "worker.log").write_bytes((rd / "worker.log").read_bytes())
        return [_collect(j, proc.returncode, len(group) == 1) for j in group]

    groups = batches(jobs, batch) if batch > 1 else [[j] for j in jobs]
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        futs = {pool.submit(one, g): g for g in groups}
        for f in as_completed(futs):
            g = futs[f]
            try:
                results = f.result()
            except Exception as exc:  # the thread itself failed (e.g. cannot spawn)
                results = [{"name": j["name"], "status": "failed", "grid": j["grid"],
                            "message": f"{type(exc).__name__}: {exc}"} for j in g]
            for j, res in zip(g, results):
                on_done(j, res)


def _collect(job: dict, returncode: int, alone: bool) -> dict:
    """A worker's ``result.json`` for ``job`` (or a failure saying why there is none). A
    worker that trained ``job`` alone and exited non-zero failed it, whatever it wrote (a
    batch's worker exits non-zero when any of its runs failed)."""
    rd = Path(job["run_dir"])
    res_path = rd / "result.json"
    if res_path.exists():
        res = json.loads(res_path.read_text())
        if alone and returncode != 0 and res.get("status") == "done":
            res["status"] = "failed"
    else:
        res = {"name": job["name"], "status": "failed", "grid": job["grid"]}
    if res["status"] != "done" and not res.get("message"):
        res["message"] = f"worker exited with code {returncode}"
    if res["status"] != "done":
        res["log_tail"] = _log_tail(rd / "worker.log")
    return res


def _ray_task(job: dict) -> dict:
    """Runs inside a Ray worker: train + eval, then ship the small files back."""
    import contextlib
    import io

    log = io.StringIO()
    with contextlib.redirect_stderr(log), contextlib.redirect_stdout(log):
        res = run_one(job, job["run_dir"], job["episodes"])
    rd = Path(job["run_dir"])
    (rd / "worker.log").write_text(log.getvalue())
    files = {}
    for name in RESULT_FILES:
        p = rd / name
        if p.exists():
            files[name] = p.read_bytes()
    return {"result": res, "files": files}


def run_ray(jobs: list[dict], address: str, workers: int | None, on_done) -> None:
    """One Ray task per job on ``address`` (``local``: a private local instance)."""
    try:
        import ray
    except ImportError:
        raise InputError(
            "Ray is not installed (pip install 'smorl[ray]')", "--ray", "argument"
        ) from None
    kwargs: dict[str, Any] = {
        "ignore_reinit_error": True,
        "log_to_driver": False,
        "include_dashboard": False,
    }
    started_here = address == "local"
    if started_here:
        if workers:
            kwargs["num_cpus"] = workers
        # a busy machine can take longer than Ray's defaults to start the raylet, its
        # dashboard agent (15 s) and workers
        for k, v in (
            ("RAY_raylet_start_wait_time_s", "300"),
            ("RAY_agent_register_timeout_ms", "300000"),
            ("RAY_worker_register_timeout_seconds", "300"),
        ):
            os.environ.setdefault(k, v)
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except Exception as exc:
        raise InputError(
            f"cannot connect to Ray ({type(exc).__name__}: {exc})", "--ray", address
        ) from None
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        pending = {task.remote(j): j for j in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            job = pending.pop(ref)
            try:
                out = ray.get(ref)
            except Exception as exc:  # the task crashed (RayTaskError, WorkerCrashedError)
                on_done(
                    job,
                    {
                        "name": job["name"],
                        "status": "failed",
                        "grid": job["grid"],
                        "message": f"{type(exc).__name__}: {str(exc)[-2000:]}",
                    },
                )
                continue
            rd = Path(job["run_dir"])
            rd.mkdir(parents=True, exist_ok=True)
            for name, blob in out["files"].items():
                p = rd / name
                if not p.exists() or p.read_bytes() != blob:
                    from smorl.io import atomic_path

                    with atomic_path(p) as tmp:
                        tmp.write_bytes(blob)
            res = out["result"]
            if res["status"] != "done":
                res["log_tail"] = _log_tail(rd / "worker.log")
            on_done(job, res)
    finally:
        if started_here:
            ray.shutdown()


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--worker":
        sys.exit(_worker_main(sys.argv[2]))
    print(
        "usage: smorl continuous sweep … (python -m continuous.sweep --worker SPEC is internal)",
        file=sys.stderr,
    )
    sys.exit(2)
