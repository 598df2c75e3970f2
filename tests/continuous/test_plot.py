"""``smorl continuous plot`` on tiny synthetic run directories (Figures 3 and 4).

The synthetic runs are written by hand (config.json, progress.csv, eval_z.npz), so the
tests know exactly what each panel must show.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from continuous.config import TrainConfig, to_dict
from continuous.figures import (
    FIG3_PANELS,
    RunCurves,
    ZSamples,
    band,
    figure4,
    marginal_entropy,
    q1_stats,
    trailing_mean,
)
from smorl.cli import main
from smorl.errors import InputError

KEYS = [
    "charts/stage",
    "charts/episodic_task_return",
    "charts/episodic_cost",
    "charts/episodes",
    "charts/meta_entropy",
    "lagrange/lambda",
]
S1, S2, S3 = 1000, 1000, 1000


def write_run(path, alpha: float, seed: int, offset: float = 0.0) -> list[list]:
    """A fake three-stage run logged every 100 steps; returns the CSV rows written.

    Episodes end every 200 steps, so the episodic columns are empty on odd rows.
    """
    path.mkdir(parents=True)
    cfg = TrainConfig(seed=seed, stage1_steps=S1, stage2_steps=S2, stage3_steps=S3)
    d = to_dict(cfg)
    d["meta"]["alpha"] = alpha
    (path / "config.json").write_text(json.dumps(d))
    rows = []
    for i, step in enumerate(range(100, S1 + S2 + S3 + 1, 100)):
        stage = 1 if step <= S1 else 2 if step <= S1 + S2 else 3
        ended = i % 2 == 1
        ret = 10.0 * step / 1000 + offset if ended else ""
        cost = (5.0 if stage < 3 else 1.5) + offset if ended else ""
        ent = 0.0 if stage == 1 else -alpha - 0.001 * step + offset
        rows.append([step, stage, ret, cost, (i + 1) // 2, ent, 0.5 * (stage == 3)])
    with open(path / "progress.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", *KEYS])
        w.writerows(rows)
    return rows


@pytest.fixture
def runs(tmp_path):
    out = {}
    for alpha in (2.0, 0.2):
        for seed, off in ((0, 0.0), (1, 1.0)):
            d = tmp_path / f"alpha{alpha:g}-seed{seed}"
            out[d] = write_run(d, alpha, seed, off)
    return out


def png_size(path) -> tuple[int, int]:
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_trailing_mean_hand_values():
    # windows of 2: [1], [1,3], [3,5]
    assert np.allclose(trailing_mean(np.array([1.0, 3.0, 5.0]), 2), [1.0, 2.0, 4.0])
    assert np.allclose(trailing_mean(np.array([1.0, 3.0]), 1), [1.0, 3.0])


def test_band_is_min_max_over_seeds_on_the_union_grid():
    a = RunCurves("a", "g", {"k": (np.array([0.0, 10.0]), np.array([0.0, 10.0]))})
    b = RunCurves("b", "g", {"k": (np.array([0.0, 5.0, 10.0]), np.array([2.0, 2.0, 2.0]))})
    bd = band([a, b], "k")
    assert np.allclose(bd.steps, [0, 5, 10])
    assert np.allclose(bd.per_run, [[0, 5, 10], [2, 2, 2]])  # a interpolated at 5
    assert np.allclose(bd.lo, [0, 2, 2]) and np.allclose(bd.hi, [2, 5, 10])
    assert np.allclose(bd.mean, [1, 3.5, 6])


def test_figure3_cli_draws_the_csv(runs, tmp_path):
    out = tmp_path / "fig3.png"
    js = tmp_path / "fig3.json"
    rc = main(["continuous", "plot", *map(str, runs), "--out", str(out), "--json", str(js)])
    assert rc == 0
    w, h = png_size(out)
    assert w > 800 and h > 900  # three stacked panels
    data = json.loads(js.read_text())
    assert data["stage_bounds"] == [S1, S1 + S2] and data["threshold"] == 2.0
    assert set(data["bands"]) == {k for k, _ in FIG3_PANELS}
    # every panel has both groups, each with its two seeds
    for key, groups in data["bands"].items():
        assert [g["group"] for g in groups] == ["α = 2", "α = 0.2"], key
        for g in groups:
            assert len(g["runs"]) == 2
    # the drawn arrays are the CSV values: seed offsets 0 and 1 → min = seed 0, max = seed 1
    rows0 = runs[tmp_path / "alpha2-seed0"]
    ret_steps = [r[0] for r in rows0 if r[2] != ""]
    ret_vals = [r[2] for r in rows0 if r[2] != ""]
    g = data["bands"]["charts/episodic_task_return"][0]
    assert g["steps"] == ret_steps
    assert np.allclose(g["min"], ret_vals) and np.allclose(g["max"], np.add(ret_vals, 1.0))
    assert np.allclose(g["mean"], np.add(ret_vals, 0.5))
    ent = data["bands"]["charts/meta_entropy"][1]  # α = 0.2, logged on every row
    assert ent["steps"] == [r[0] for r in rows0]
    assert np.allclose(ent["min"], [0.0 if r[1] == 1 else -0.2 - 0.001 * r[0] for r in rows0])


def test_figure3_figure_has_three_panels(runs, tmp_path):
    import matplotlib.pyplot as plt

    from continuous.rundata import load_curves

    captured = {}
    real_close = plt.close

    def spy(fig=None):
        if fig is not None and hasattr(fig, "axes"):
            captured["axes"] = [ax.get_ylabel() for ax in fig.axes]
        return real_close(fig)

    import continuous.figures as F

    plt.close = spy
    try:
        F.figure3([load_curves(d, ["meta.alpha"]) for d in runs], str(tmp_path / "f.png"))
    finally:
        plt.close = real_close
    assert captured["axes"] == [lab for _, lab in FIG3_PANELS]


def test_q1_stats_weight_episodes(runs, tmp_path):
    from continuous.rundata import load_curves

    c = load_curves(tmp_path / "alpha2-seed0", ["meta.alpha"])
    q = q1_stats(c, 0.2)
    # last 20% of Stage 3 = steps (2800, 3000]: episodes ended at 2800? no (open left),
    # 3000 only → row 3000; return 10*3 = 30, cost 1.5
    assert q["stage3_cost"] == pytest.approx(1.5) and q["cost_ok"] == 1.0
    # last 20% of Stage 2 = (1800, 2000]: the row at 2000, return 20
    assert q["stage2_return"] == pytest.approx(20.0)
    assert q["return_ratio"] == pytest.approx(30.0 / 20.0)
    assert q["stage3_lambda"] == pytest.approx(0.5)


def test_q1_stats_z_means_by_dimension_over_the_window(tmp_path):
    """``stage3_z_mean[k]`` / ``stage3_z_sd[k]`` are the mean and spread of the logged mean
    ``z_k`` over the last ``frac`` of Stage 3 (empty cells dropped), hand values."""
    from continuous.rundata import load_curves

    d = tmp_path / "zrun"
    write_run(d, 2.0, 0)
    with open(d / "progress.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = [*rows[0], "meta/z_mean_0", "meta/z_mean_1"], rows[1:]
    for r in body:
        step = int(r[0])
        # z_0 = step / 3000 everywhere; z_1 only logged on even hundreds (others empty)
        r += [f"{step / 3000}", "0.25" if step % 200 == 0 else ""]
    with open(d / "progress.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([head, *body])
    q = q1_stats(load_curves(d, ["meta.alpha"]), 0.2)
    # the window (2800, 3000] holds the rows 2900 and 3000 for z_0, only 3000 for z_1
    z0 = np.array([2900, 3000]) / 3000
    assert q["stage3_z_mean"] == pytest.approx([z0.mean(), 0.25])
    assert q["stage3_z_sd"] == pytest.approx([z0.std(), 0.0])
    # Stage 2's window (1800, 2000]
    assert q["stage2_z_mean"][0] == pytest.approx(np.mean([1900, 2000]) / 3000)


def test_plot_rejects_a_non_run_directory(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    rc = main(["continuous", "plot", str(tmp_path / "empty"), "--out", str(tmp_path / "x.png")])
    assert rc == 2
    assert "progress.csv" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_marginal_entropy_matches_monte_carlo():
    rng = np.random.default_rng(0)
    mu, log_std = np.array([0.3, -1.0]), np.array([-0.5, 0.4])
    u = mu + np.exp(log_std) * rng.standard_normal((400_000, 2))
    z = 0.5 * (1 + np.tanh(u))
    # log density of z: log N(u) − log dz/du
    logn = -0.5 * ((u - mu) / np.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    logdz = np.log(0.5 * (1 - np.tanh(u) ** 2))
    mc = -(logn - logdz).mean(0)
    assert np.allclose(marginal_entropy(mu, log_std), mc, atol=0.01)
    assert np.all(np.isfinite(z))
    # a density on [0, 1] has differential entropy <= 0 (the uniform one has 0)
    assert np.all(marginal_entropy(mu, log_std) <= 1e-9)


def write_eval(path, rng, n: int = 400):
    """Eval samples: the ball at x = ±4.5 (outside the zone), goal at the other end.

    Before the obstacles (x = −4.5, goal at +5.5): z_collision ~ U(0.6, 1); after
    (x = +4.5, goal at +5.5): z_collision ~ U(0, 0.4).
    """
    obs = np.zeros((n, 70), np.float32)
    before = np.arange(n) % 2 == 0
    obs[:, 0] = np.where(before, -4.5, 4.5)
    obs[:, 4] = 5.5 - obs[:, 0]
    z = rng.random((n, 4)).astype(np.float32)
    z[:, 3] = np.where(before, 0.6 + 0.4 * z[:, 3], 0.4 * z[:, 3])
    mu = np.zeros((n, 4), np.float32)
    log_std = np.where(before[:, None], -1.0, 0.0) * np.ones((n, 4), np.float32)
    np.savez(
        path / "eval_z.npz",
        obs=obs,
        z=z,
        log_prob=np.zeros(n),
        mu=mu,
        log_std=log_std,
        episode=np.zeros(n, int),
        t=np.arange(n),
    )
    return before, z, log_std


def test_figure4_cli_before_after_histograms(runs, tmp_path):
    rng = np.random.default_rng(1)
    truth = {d: write_eval(d, rng) for d in runs}
    out, js = tmp_path / "fig4.png", tmp_path / "fig4.json"
    rc = main(
        [
            "continuous",
            "plot",
            *map(str, runs),
            "--figure",
            "4",
            "--out",
            str(out),
            "--json",
            str(js),
            "--bins",
            "10",
        ]
    )
    assert rc == 0
    w, h = png_size(out)
    assert w > 800 and h > 400
    data = json.loads(js.read_text())
    edges = np.linspace(0, 1, 11)
    for group, dirs in (
        ("α = 2", [d for d in runs if "alpha2-" in d.name]),
        ("α = 0.2", [d for d in runs if "alpha0.2" in d.name]),
    ):
        zs = np.concatenate([truth[d][1] for d in dirs])
        bef = np.concatenate([truth[d][0] for d in dirs])
        for phase, m in (("before", bef), ("after", ~bef)):
            exp = np.stack([np.histogram(zs[m, k], edges, density=True)[0] for k in range(4)])
            assert np.allclose(data["hist"][group][phase], exp)
            assert data["counts"][group][phase] == int(m.sum())
        q = data["q2"][group]
        assert q["z_collision_before"] > 0.6 > 0.4 > q["z_collision_after"]
        # log σ = −1 before, 0 after: narrower before → lower exact entropy
        assert q["H_before"] < q["H_after"]
        assert q["H_before"] == pytest.approx(4 * marginal_entropy(0.0, -1.0))
        assert q["n_near"] == 0  # x = ±4.5 lies outside the zone [−3, 3]


def test_figure4_function_returns_drawn_arrays(tmp_path):
    rng = np.random.default_rng(2)
    n = 50
    z = rng.random((n, 4))
    phase = np.array([0, 2] * (n // 2))
    s = ZSamples(
        "g",
        z,
        phase,
        np.zeros(n, bool),
        np.zeros((n, 4)),
        np.zeros((n, 4)),
        ("goal", "progress", "energy", "collision"),
        3,
    )
    data = figure4([s], str(tmp_path / "f4.png"), bins=5)
    exp = np.histogram(z[phase == 2, 1], np.linspace(0, 1, 6), density=True)[0]
    assert np.allclose(data.hist["g"]["after"][1], exp)
    assert (tmp_path / "f4.png").stat().st_size > 10_000


def test_figure4_without_eval_samples_is_exit_2(runs, tmp_path, capsys):
    d = next(iter(runs))
    rc = main(["continuous", "plot", str(d), "--figure", "4", "--out", str(tmp_path / "x.png")])
    assert rc == 2
    assert "eval" in capsys.readouterr().err


def test_stage_bounds_follow_the_log_when_budgets_changed_on_resume():
    from continuous.rundata import stage_bounds

    cfg = {"stage1_steps": 1000, "stage2_steps": 0, "stage3_steps": 0}  # original budgets
    steps = np.arange(100, 3001, 100.0)
    stage = np.where(steps <= 1000, 1, np.where(steps <= 1500, 2, 3))
    assert stage_bounds(cfg, (steps, stage)) == ((1000, 1500), 3000)
    cfg = {"stage1_steps": 1000, "stage2_steps": 500, "stage3_steps": 1500}  # consistent
    assert stage_bounds(cfg, (steps, stage)) == ((1000, 1500), 3000)
    assert stage_bounds(cfg, (steps[:5], stage[:5])) == ((1000, 1500), 3000)  # in progress


def test_group_by_reads_a_field_added_after_the_run_as_its_default():
    from continuous.rundata import group_label

    old_run = {"meta": {"alpha": 2.0}, "pid": {"k_i": 0.5}}  # no meta.z_head recorded
    assert group_label(old_run, ["meta.z_head", "pid.k_i"]) == "meta.z_head=False, pid.k_i=0.5"
    with pytest.raises(InputError, match="unknown config field"):
        group_label(old_run, ["meta.no_such_field"])
