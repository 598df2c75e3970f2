"""TabularCMDP validation at the door, npz round trips, and every bad input via the CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from smorl.cli import main
from tabular.gridworld import corridor, garnet
from tabular.model import CMDPValidationError, TabularCMDP, load_cmdp


def tiny_arrays():
    P = np.zeros((2, 2, 2))
    P[0, 0] = [1, 0]
    P[0, 1] = [0.5, 0.5]
    P[1, :] = [0, 1]
    R = np.zeros((2, 2, 2))
    R[0, 1] = [1.0, -0.5]
    return dict(
        P=P,
        R=R,
        mu=np.array([1.0, 0.0]),
        gamma=np.array(0.9),
        cost_dims=np.array([1]),
        thresholds=np.array([0.2]),
    )


def test_round_trip_dense_and_csr(tmp_path):
    c = garnet(30, 3, d=3, n_costs=1, rng=np.random.default_rng(3)).with_thresholds([0.7])
    for sparse in (False, True):
        f = tmp_path / f"c{sparse}.npz"
        c.save(f, sparse=sparse)
        keys = set(np.load(f).files)
        assert ("P_data" in keys) == sparse and ("P" in keys) != sparse
        d = load_cmdp(f)
        assert (d.P != c.P).nnz == 0
        np.testing.assert_array_equal(d.R, c.R)
        assert d.gamma == c.gamma and d.thresholds.tolist() == [0.7]
    g = corridor()
    g.save(tmp_path / "g.npz")
    h = load_cmdp(tmp_path / "g.npz")
    np.testing.assert_array_equal(h.extras["layout"], g.extras["layout"])
    assert h.reward_names == ("goal", "progress", "energy", "collision")


def test_plain_momdp_m0():
    a = tiny_arrays()
    c = TabularCMDP.from_arrays(a["P"], a["R"], a["mu"], 0.9)
    assert c.m == 0 and c.objective_dims.tolist() == [0, 1]
    c2 = TabularCMDP.from_arrays(sp.csr_matrix(a["P"].reshape(4, 2)), a["R"], a["mu"], 0.9, [], [])
    assert (c2.P != c.P).nnz == 0


def _mutations():
    """(name, mutate(dict) -> None, field named in the message)."""

    def setitem(k, v):
        return lambda d: d.__setitem__(k, v)

    def row_sum(d):
        d["P"] = d["P"].copy()
        d["P"][0, 1] = [0.5, 0.5 + 1e-6]

    def negative(d):
        d["P"] = d["P"].copy()
        d["P"][0, 1] = [1.5, -0.5]

    def nan_r(d):
        d["R"] = d["R"].copy()
        d["R"][0, 0, 0] = np.nan

    return [
        ("row not stochastic", row_sum, "P"),
        ("negative probability", negative, "P"),
        ("P shape", setitem("P", np.ones((2, 2, 3)) / 3), "P"),
        ("R not finite", nan_r, "R"),
        ("R wrong rank", setitem("R", np.zeros((2, 2))), "R"),
        ("gamma = 1", setitem("gamma", np.array(1.0)), "gamma"),
        ("gamma negative", setitem("gamma", np.array(-0.1)), "gamma"),
        ("mu not a distribution", setitem("mu", np.array([0.5, 0.4])), "mu"),
        ("mu negative", setitem("mu", np.array([1.5, -0.5])), "mu"),
        ("mu shape", setitem("mu", np.array([1.0])), "mu"),
        ("cost dim out of range", setitem("cost_dims", np.array([2])), "cost_dims"),
        ("threshold negative", setitem("thresholds", np.array([-0.1])), "thresholds"),
        ("thresholds count", setitem("thresholds", np.array([0.1, 0.2])), "thresholds"),
        ("missing R", lambda d: d.pop("R"), "R"),
        ("missing mu", lambda d: d.pop("mu"), "mu"),
        ("missing thresholds", lambda d: d.pop("thresholds"), "thresholds"),
        ("missing P", lambda d: d.pop("P"), "P"),
    ]


@pytest.mark.parametrize("name,mutate,field", _mutations(), ids=[m[0] for m in _mutations()])
def test_bad_npz_via_cli_is_one_line_exit_2(tmp_path, capsys, name, mutate, field):
    a = tiny_arrays()
    mutate(a)
    f = tmp_path / "bad.npz"
    np.savez(f, **a)
    out = tmp_path / "out.json"
    rc = main(["tabular", "solve", str(f), "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1
    assert str(f) in err and field in err
    assert not out.exists()
    with pytest.raises(CMDPValidationError):
        load_cmdp(f)


def test_missing_and_non_npz_files(tmp_path, capsys):
    out = tmp_path / "o.json"
    assert main(["tabular", "front", str(tmp_path / "nope.npz"), "--json", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    junk = tmp_path / "junk.npz"
    junk.write_text("hello")
    assert main(["tabular", "solve", str(junk), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not a readable .npz" in err and err.count("\n") == 1
    np.save(tmp_path / "arr.npy", np.zeros(3))
    assert main(["tabular", "solve", str(tmp_path / "arr.npy"), "--json", str(out)]) == 2
    assert not out.exists()


def test_bad_csr_triple(tmp_path, capsys):
    a = tiny_arrays()
    P = sp.csr_matrix(a.pop("P").reshape(4, 2))
    f = tmp_path / "csr.npz"
    np.savez(
        f, P_data=P.data, P_indices=P.indices + 5, P_indptr=P.indptr, P_shape=np.array(P.shape), **a
    )
    assert main(["tabular", "solve", str(f), "--json", str(tmp_path / "o.json")]) == 2
    assert "P_" in capsys.readouterr().err


def test_bad_cli_options(tmp_path, capsys):
    f = tmp_path / "g.npz"
    assert main(["tabular", "grid", "--out", str(f)]) == 0
    assert main(["tabular", "solve", str(f), "--w", "1,2", "--json", str(tmp_path / "o.json")]) == 2
    assert "--w" in capsys.readouterr().err
    assert (
        main(
            ["tabular", "front", str(f), "--objectives", "0,9", "--json", str(tmp_path / "o.json")]
        )
        == 2
    )
    assert "--objectives" in capsys.readouterr().err
    assert main(["tabular", "grid", "--out", str(tmp_path / "x.npz"), "--gamma", "1.0"]) == 2
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "o.json").exists()


def test_console_script_no_traceback(tmp_path):
    exe = Path(sys.executable).parent / "smorl"
    r = subprocess.run(
        [
            str(exe),
            "tabular",
            "solve",
            str(tmp_path / "missing.npz"),
            "--json",
            str(tmp_path / "o.json"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    r = subprocess.run([str(exe), "tabular", "solve"], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_solve_json_keys(tmp_path):
    pytest.importorskip("tabular.exact.lp")
    f = tmp_path / "g.npz"
    main(["tabular", "grid", "--out", str(f)])
    assert main(["tabular", "solve", str(f), "--json", str(tmp_path / "s.json")]) == 0
    d = json.loads((tmp_path / "s.json").read_text())
    for k in ("status", "objective", "values", "costs", "multipliers", "policy"):
        assert k in d
    c = load_cmdp(f)
    assert len(d["policy"]) == c.S and len(d["policy"][0]) == 5
    assert d["costs"][0] == pytest.approx(c.thresholds[0], abs=1e-7)  # binding by default
    assert d["multipliers"][0] > 0


def test_front_tol_option(tmp_path, capsys):
    import json

    f = tmp_path / "g.npz"
    assert main(["tabular", "grid", "--out", str(f)]) == 0
    for bad in ("0", "-1e-6", "nan", "x"):
        out = tmp_path / "bad.json"
        with pytest.raises(SystemExit) as e:  # argparse: usage line + one error line
            main(["tabular", "front", str(f), f"--tol={bad}", "--json", str(out)])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "--tol must be" in err and "Traceback" not in err
        assert not out.exists()
    exact, coarse = tmp_path / "exact.json", tmp_path / "coarse.json"
    args = ["tabular", "front", str(f), "--objectives", "0,2"]
    assert main([*args, "--json", str(exact)]) == 0
    assert main([*args, "--tol", "1e-3", "--json", str(coarse)]) == 0
    e, c = json.loads(exact.read_text()), json.loads(coarse.read_text())
    assert c["tol"] == 1e-3 and e["tol"] == 1e-9 and "n_certified" in e
    assert 1 <= len(c["points"]) <= len(e["points"])
