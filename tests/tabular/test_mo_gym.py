"""Exact models of MO-Gymnasium's finite environments (``tabular.mo_gym``).

* The one-step model is the env's: from every state (a random sample on four-room) and
  action, the env is put in that state and stepped; its next states, their probabilities
  and the rewards are compared with ``P`` and ``R``. Probabilities are read from the env's
  own draws: its ``np_random`` is replaced by one whose ``random()`` returns a symbolic
  uniform ``u`` that records the ``p`` of ``u < p`` and answers as told, so both branches
  are stepped and weighted ``p`` and ``1 − p``.
* The fronts equal the env's ``pareto_front(gamma)`` where it has one (its convex-extreme
  part for ``lp_front``), except resource-gathering, whose stated front is shown wrong.
* Bad ids, non-finite envs and bad kwargs are refused (``InputError``; exit 2 on the CLI,
  no output file).
"""

from __future__ import annotations

import contextlib
import io
import json
import sys

import numpy as np
import pytest

pytest.importorskip("mo_gymnasium")

from smorl.cli import main
from smorl.errors import InputError
from smorl.pareto import pareto_mask
from tabular.exact.fronts import lp_front
from tabular.exact.planning import policy_return
from tabular.mo_gym import (
    RG_DEATH_PROB,
    build_cmdp,
    build_model,
    convex_coverage_set,
    deterministic_pareto_front,
    parse_env_kwargs,
    parse_env_spec,
    set_distance,
)

#: Fronts must equal the env's to this (max-norm, as sets).
FRONT_MATCH_TOL = 1e-9
#: Probabilities of the model and of the env's draws agree to this.
PROB_TOL = 1e-15
#: Expected rewards (float64) vs the env's float32 rewards: float32 rounding.
FLOAT32_RTOL = 2.0**-23
#: Four-room: (state, action) pairs checked (of 2.4 M).
FOUR_ROOM_SAMPLE = 3000

SMALL_ENVS = [
    ("deep-sea-treasure-v0", {}),
    ("deep-sea-treasure-concave-v0", {}),
    ("deep-sea-treasure-mirrored-v0", {}),
    ("fruit-tree-v0", {"depth": 5}),
    ("fruit-tree-v0", {"depth": 6}),
    ("fruit-tree-v0", {"depth": 7}),
    ("resource-gathering-v0", {}),
    ("breakable-bottles-v0", {}),
    ("breakable-bottles-v0", {"size": 6, "prob_drop": 0.3, "bottle_reward": 10}),
    ("fishwood-v0", {}),
    ("fishwood-v0", {"fishproba": 0.25, "woodproba": 0.5}),
]
#: Envs with a ``pareto_front(gamma)`` of deterministic dynamics (DST, fruit-tree).
KNOWN_FRONTS = SMALL_ENVS[:6]
#: The same but fruit-tree at depth 7, whose ``lp_front`` (128 vertices in 6-D) takes ~3 s:
#: :func:`test_lp_front_of_fruit_tree_depth_7` (second tier) has it.
FAST_LP_FRONTS = SMALL_ENVS[:5]


def _ids(cases):
    return [f"{i}{''.join(f'-{k}={v}' for k, v in kw.items())}" for i, kw in cases]


@pytest.fixture(scope="module")
def models():
    cache: dict = {}

    def get(env_id, kwargs):
        key = (env_id, tuple(sorted(kwargs.items())))
        if key not in cache:
            cache[key] = build_model(env_id, kwargs)
        return cache[key]

    return get


class _Draw:
    """One ``np_random.random()``: ``u < p`` records ``p`` and returns the branch asked for."""

    def __init__(self, rng: _BranchRNG):
        self.rng = rng

    def __lt__(self, p):
        self.rng.thresholds.append(float(p))
        return self.rng.branch

    def _refuse(self, _other):
        raise AssertionError("the env uses a draw other than `u < p`: extend the test")

    __le__ = __gt__ = __ge__ = __float__ = _refuse


class _BranchRNG:
    """A stand-in for ``env.np_random`` whose draws take the branch ``branch``."""

    def __init__(self, branch: bool):
        self.branch = branch
        self.thresholds: list[float] = []

    def random(self):
        return _Draw(self)


def _env_outcomes(model, s: int, a: int) -> tuple[dict[int, float], np.ndarray, list]:
    """``({next index: prob}, expected reward, [(prob, float32 reward)])`` of one env step."""
    env, law, rewards = model.env, {}, []
    for branch in (True, False):
        rng = _BranchRNG(branch)
        env.np_random = rng
        model.set_state(s)
        _, r, terminated, truncated, _ = env.step(a)
        assert not truncated or terminated  # fishwood sets both at MAX_TS
        nxt = model.terminal if terminated else model.state_index()
        if not rng.thresholds:  # no draw: one outcome
            law[nxt] = 1.0
            rewards.append((1.0, np.asarray(r, dtype=np.float32)))
            break
        assert len(rng.thresholds) == 1, rng.thresholds
        p = min(max(rng.thresholds[0], 0.0), 1.0)
        prob = p if branch else 1.0 - p
        if prob > 0:
            law[nxt] = law.get(nxt, 0.0) + prob
            rewards.append((prob, np.asarray(r, dtype=np.float32)))
    expected = sum(p * r.astype(float) for p, r in rewards)
    return law, expected, rewards


def _check_pairs(model, pairs) -> None:
    c = model.cmdp
    for s, a in pairs:
        law, expected, rewards = _env_outcomes(model, int(s), int(a))
        row = c.P.getrow(int(s) * c.A + int(a))
        ours = dict(zip(row.indices.tolist(), row.data.tolist()))
        assert set(ours) == set(law), (model.labels[s], a, ours, law)
        for j, p in law.items():
            assert abs(ours[j] - p) <= PROB_TOL, (model.labels[s], a, j, ours[j], p)
        np.testing.assert_allclose(c.R[s, a], expected, rtol=FLOAT32_RTOL, atol=0,
                                   err_msg=f"state {model.labels[s]}, action {a}")
        if len(rewards) == 1:  # one outcome: float32(R) is the stepped reward bit for bit
            np.testing.assert_array_equal(c.R[s, a].astype(np.float32), rewards[0][1])


def _check_absorbing(model) -> None:
    c, t = model.cmdp, model.terminal
    if t is None:
        return
    for a in range(c.A):
        row = c.P.getrow(t * c.A + a)
        assert row.indices.tolist() == [t] and row.data.tolist() == [1.0]
    assert np.all(c.R[t] == 0)


@pytest.mark.parametrize(("env_id", "kwargs"), SMALL_ENVS, ids=_ids(SMALL_ENVS))
def test_one_step_model_is_the_envs(models, env_id, kwargs):
    model = models(env_id, kwargs)
    c = model.cmdp
    assert c.m == 0 and c.thresholds.size == 0 and len(c.reward_names) == c.d
    model.env.reset()
    s0 = model.state_index()
    assert c.mu[s0] == 1.0
    pairs = [(s, a) for s in range(c.S) if s != model.terminal for a in range(c.A)]
    _check_pairs(model, pairs)
    _check_absorbing(model)


def test_one_step_model_is_the_envs_four_room_sample(models):
    model = models("four-room-v0", {})
    c, env = model.cmdp, model.env
    start = np.flatnonzero(c.mu)
    assert len(start) == len(env.initial) and np.isclose(c.mu[start].sum(), 1.0)
    env.reset()
    assert model.state_index() in start.tolist()
    rng = np.random.default_rng(0)
    pairs = [(int(s), a) for s in start for a in range(c.A)]
    # the absorbing terminal is the last index: draw among the others
    pairs += list(zip(rng.integers(0, c.S - 1, FOUR_ROOM_SAMPLE),
                      rng.integers(0, c.A, FOUR_ROOM_SAMPLE)))
    _check_pairs(model, pairs)
    _check_absorbing(model)
    # reachable: every cell but walls and the goal with every mask of the n shapes, except
    # that standing on a shape means it is collected; plus the absorbing terminal
    n = len(env.shape_ids)
    free = env.height * env.width - len(env.occupied) - 1
    assert c.S == (free - n) * 2**n + n * 2 ** (n - 1) + 1 == 593_921


def test_resource_gathering_death_probability_is_the_envs(models):
    model = models("resource-gathering-v0", {})
    env = model.env
    rng = _BranchRNG(False)
    env.np_random = rng
    model.set_state(model.labels.index((1, 1, 0, 0)))
    env.step(3)  # right: onto E1
    assert rng.thresholds == [RG_DEATH_PROB]


# ------------------------------------------------------------------ fronts
def _check_lp_front(model) -> None:
    env_front = np.array(model.env.pareto_front(model.cmdp.gamma))
    ccs = convex_coverage_set(env_front)
    ours = lp_front(model.cmdp, return_policies=False).points
    assert len(ours) == len(ccs)
    assert set_distance(ours, ccs) <= FRONT_MATCH_TOL


@pytest.mark.parametrize(("env_id", "kwargs"), FAST_LP_FRONTS, ids=_ids(FAST_LP_FRONTS))
def test_lp_front_is_the_convex_part_of_the_envs_front(models, env_id, kwargs):
    _check_lp_front(models(env_id, kwargs))


def test_lp_front_of_fruit_tree_depth_7(models):
    _check_lp_front(models("fruit-tree-v0", {"depth": 7}))


@pytest.mark.parametrize(("env_id", "kwargs"), KNOWN_FRONTS, ids=_ids(KNOWN_FRONTS))
def test_deterministic_front_is_the_envs_front(models, env_id, kwargs):
    model = models(env_id, kwargs)
    env_front = np.array(model.env.pareto_front(model.cmdp.gamma))
    ours = deterministic_pareto_front(model.cmdp)
    assert len(ours) == len(env_front)
    assert set_distance(ours, env_front) <= FRONT_MATCH_TOL


def test_dst_stated_front_keeps_dominated_points_at_a_lower_discount():
    """``DeepSeaTreasure.pareto_front(gamma)`` discounts the ten undiscounted optima; at
    γ = 0.9 some are dominated (convex map: 14·0.9⁶ = 7.44 < 11.5·0.9⁴ = 7.55, and all
    farther ones; concave map: one). The discounted Pareto front is the non-dominated part
    of the stated list (3 and 9 points) and ours equals it; the convex part matches
    ``lp_front``."""
    for env_id, n_nd in (("deep-sea-treasure-v0", 3), ("deep-sea-treasure-concave-v0", 9)):
        model = build_model(env_id, gamma=0.9)
        stated = np.array(model.env.pareto_front(0.9))
        nd = stated[pareto_mask(stated)]
        ours = deterministic_pareto_front(model.cmdp)
        assert len(ours) == len(nd) == n_nd
        assert set_distance(ours, nd) <= FRONT_MATCH_TOL
        assert set_distance(lp_front(model.cmdp, return_policies=False).points,
                            convex_coverage_set(stated)) <= FRONT_MATCH_TOL


def _path_policy(model, path: str) -> np.ndarray:
    """The deterministic policy that follows the moves ``path`` (u/d/l/r) from the start
    when nothing dies (other states: action 0)."""
    c = model.cmdp
    pol = np.zeros(c.S, dtype=int)
    s = int(np.argmax(c.mu))
    for ch in path:
        a = "udlr".index(ch)
        pol[s] = a
        row = c.P.getrow(s * c.A + a)
        alive = [j for j in row.indices if j != model.terminal]
        if not alive:
            break
        s = alive[0]
    return pol


def test_resource_gathering_stated_front_has_a_dominated_point(models):
    """MO-Gymnasium's resource-gathering front lists the route through E2 to both resources,
    (−0.1γ⁶, 0.9γ¹³, 0.9γ¹³); the 18-step route round every enemy, (0, γ¹⁷, γ¹⁷),
    strictly dominates it, and the env's candidate list leaves it out. The other two stated
    points are ours."""
    model = models("resource-gathering-v0", {})
    c, g = model.cmdp, model.cmdp.gamma
    stated = np.array(model.env.pareto_front(g))
    ours = lp_front(c, return_policies=False).points
    safe_both = np.array([0.0, g**17, g**17])
    assert set_distance(ours, [[0, 0, g**9], [0, g**11, 0], safe_both]) <= FRONT_MATCH_TOL
    via_e2 = np.array([-0.1 * g**6, 0.9 * g**13, 0.9 * g**13])
    assert set_distance(stated, [[0, 0, g**9], [0, g**11, 0], via_e2]) <= FRONT_MATCH_TOL
    assert np.all(safe_both >= via_e2) and np.any(safe_both > via_e2)
    # both routes are policies of the model, with these returns
    np.testing.assert_allclose(policy_return(c, _path_policy(model, "uururulllddrdd")),
                               via_e2, atol=1e-12)
    np.testing.assert_allclose(policy_return(c, _path_policy(model, "uururldlluurlddrdd")),
                               safe_both, atol=1e-12)


def test_deterministic_front_refuses_what_it_cannot_do(models):
    with pytest.raises(ValueError, match="not deterministic"):
        deterministic_pareto_front(models("resource-gathering-v0", {}).cmdp)
    dst = models("deep-sea-treasure-v0", {}).cmdp
    mu = np.full(dst.S, 1.0 / dst.S)
    spread = type(dst).from_arrays(dst.P, dst.R, mu, dst.gamma, reward_names=dst.reward_names)
    with pytest.raises(ValueError, match="point mass"):
        deterministic_pareto_front(spread)
    with pytest.raises(RuntimeError, match="did not converge"):
        deterministic_pareto_front(dst, max_iterations=5)


def test_convex_coverage_set_keeps_the_supported_extreme_points():
    pts = np.array([[0.0, 1.0], [1.0, 0.0], [0.4, 0.4], [0.6, 0.6], [0.5, 0.5],
                    [0.0, 1.0 + 1e-14], [0.2, 0.9], [-1.0, 1.0]])
    got = convex_coverage_set(pts)
    assert set_distance(got, [[0.0, 1.0], [1.0, 0.0], [0.6, 0.6], [0.2, 0.9]]) <= 1e-13
    assert len(got) == 4
    assert len(convex_coverage_set(pts[:1])) == 1
    assert convex_coverage_set(np.zeros((0, 2))).size == 0


# ------------------------------------------------------------------ bad input
def test_env_spec_and_kwargs_parse():
    assert parse_env_spec("mo-gymnasium:deep-sea-treasure-v0") == "deep-sea-treasure-v0"
    assert parse_env_kwargs("depth=7,p=0.5,flag=true,off=False,name=abc") == {
        "depth": 7, "p": 0.5, "flag": True, "off": False, "name": "abc"}
    assert parse_env_kwargs(None) == {} and parse_env_kwargs(" ") == {}


@pytest.mark.parametrize("text", ["deep-sea-treasure-v0", "gym:deep-sea-treasure-v0",
                                  "mo-gymnasium:", "mo-gymnasium:nope-v0",
                                  "mo-gymnasium:CartPole-v1", ""])
def test_bad_env_spec(text):
    with pytest.raises(InputError) as e:
        parse_env_spec(text)
    assert "\n" not in e.value.line()


@pytest.mark.parametrize("env_id", ["minecart-v0", "mo-mountaincar-v0", "mo-halfcheetah-v4",
                                    "water-reservoir-v0", "mo-lunar-lander-v3"])
def test_non_finite_env_is_refused_naming_the_finite_ones(env_id):
    with pytest.raises(InputError, match="not finite") as e:
        parse_env_spec(f"mo-gymnasium:{env_id}")
    assert "deep-sea-treasure-v0" in e.value.problem and "fruit-tree-v0" in e.value.problem


@pytest.mark.parametrize("text", ["depth", "=3", "depth=", "a=1,a=2", "x=nan", "1a=2"])
def test_bad_kwargs_text(text):
    with pytest.raises(InputError, match=r"k=v|twice|finite number"):
        parse_env_kwargs(text)


@pytest.mark.parametrize(("env_id", "kwargs", "match"), [
    ("fruit-tree-v0", {"depth": 9}, "Depth must be"),
    ("fruit-tree-v0", {"colour": 3}, "unexpected keyword"),
    ("breakable-bottles-v0", {"unbreakable_bottles": True}, "not finite"),
    ("deep-sea-treasure-v0", {"render_mode": "human"}, "render_mode"),
    ("deep-sea-treasure-v0", {"max_episode_steps": 5}, "unexpected keyword"),
])
def test_bad_kwargs_are_refused(env_id, kwargs, match):
    with pytest.raises(InputError, match=match):
        build_cmdp(env_id, kwargs)


def test_mo_gymnasium_missing_is_an_input_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mo_gymnasium", None)
    with pytest.raises(InputError, match="not importable"):
        parse_env_spec("mo-gymnasium:deep-sea-treasure-v0")


def _run_cli(argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse errors
            rc = int(e.code or 0)
    return rc, err.getvalue()


def test_cli_front_from_an_env(tmp_path):
    out = tmp_path / "f.json"
    rc, _ = _run_cli(["tabular", "front", "--env", "mo-gymnasium:deep-sea-treasure-v0",
                      "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["objective_names"] == ["treasure", "time"] and len(data["points"]) == 10
    out2 = tmp_path / "s.json"
    rc, _ = _run_cli(["tabular", "solve", "--env", "mo-gymnasium:fruit-tree-v0",
                      "--env-kwargs", "depth=5", "--gamma", "0.9", "--json", str(out2)])
    assert rc == 0 and out2.exists()


@pytest.mark.parametrize("args", [
    ["--env", "gym:deep-sea-treasure-v0"],
    ["--env", "mo-gymnasium:nope-v0"],
    ["--env", "mo-gymnasium:minecart-v0"],
    ["--env", "mo-gymnasium:fruit-tree-v0", "--env-kwargs", "depth=9"],
    ["--env", "mo-gymnasium:fruit-tree-v0", "--env-kwargs", "depth"],
    ["--env", "mo-gymnasium:breakable-bottles-v0", "--env-kwargs", "unbreakable_bottles=true"],
    ["--env", "mo-gymnasium:deep-sea-treasure-v0", "--gamma", "1"],
    ["--env", "mo-gymnasium:deep-sea-treasure-v0", "--gamma", "x"],
    [],
    ["c.npz", "--env", "mo-gymnasium:deep-sea-treasure-v0"],
    ["c.npz", "--gamma", "0.9"],
    ["c.npz", "--env-kwargs", "depth=5"],
])
def test_cli_bad_env_input_exits_2_with_one_line_and_no_file(tmp_path, args):
    out = tmp_path / "f.json"
    args = [str(tmp_path / a) if a == "c.npz" else a for a in args]
    rc, err = _run_cli(["tabular", "front", *args, "--json", str(out)])
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not out.exists()


def test_front_cli_env_reports_the_known_fronts(tmp_path):
    """``smorl tabular front --env``: the convex front, the deterministic front and the env's
    stated front side by side, with the verdict (DST: match; resource-gathering: its stated
    front holds a dominated route, so no match)."""
    import json

    from smorl.cli import main

    out = tmp_path / "dst.json"
    assert main(["tabular", "front", "--env", "mo-gymnasium:deep-sea-treasure-v0",
                 "--json", str(out)]) == 0
    env = json.loads(out.read_text())["environment"]
    assert env["matches_stated_front"] is True and len(env["deterministic_front"]) == 10
    out = tmp_path / "rg.json"
    assert main(["tabular", "front", "--env", "mo-gymnasium:resource-gathering-v0",
                 "--json", str(out)]) == 0
    env = json.loads(out.read_text())["environment"]
    assert env["matches_stated_front"] is False and env["deterministic_front"] is None
    assert "stochastic" in env["deterministic_front_note"]
