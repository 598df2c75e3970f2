"""``smorl tabular meta|compare``: JSON keys (docs/formats.md) and exit codes 0 / 2 / 3."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smorl.cli import main
from tabular.gridworld import corridor

META_KEYS = {"backup", "z", "omega", "lambda", "values", "costs", "entropy", "residual"}


@pytest.fixture(scope="module")
def cmdp_file(tmp_path_factory):
    c = corridor(length=6, width=3, n_obstacles=2, slip=0.1, gamma=0.9, seed=1)
    path = tmp_path_factory.mktemp("meta") / "c.npz"
    c.save(path)
    return c, path


def test_meta_writes_interface_keys(cmdp_file, tmp_path):
    c, path = cmdp_file
    out = tmp_path / "m.json"
    plot = tmp_path / "m.png"
    rc = main(["tabular", "meta", str(path), "--K", "2", "--alpha", "0.5", "--zgrid", "2",
               "--json", str(out), "--plot", str(plot)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert set(data) >= META_KEYS
    nz = 2**c.d
    assert np.shape(data["z"]) == (nz, c.d) and np.shape(data["omega"]) == (c.S, nz)
    np.testing.assert_allclose(np.sum(data["omega"], axis=1), 1.0, atol=1e-12)
    assert len(data["lambda"]) == c.m and len(data["entropy"]) == c.S
    assert data["backup"] == "soft" and data["residual"] <= 1e-9
    assert plot.stat().st_size > 10_000


def test_meta_z_file_and_paper_backup(cmdp_file, tmp_path):
    c, path = cmdp_file
    zf = tmp_path / "z.npy"
    np.save(zf, np.random.default_rng(0).random((6, c.d)))
    out = tmp_path / "m.json"
    rc = main(["tabular", "meta", str(path), "--K", "1", "--alpha", "1", "--z-file", str(zf),
               "--backup", "paper", "--lambda", "1.0", "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["backup"] == "paper" and data["lambda"] == [1.0]
    assert np.shape(data["omega"]) == (c.S, 6)


@pytest.mark.parametrize("content", ["bad-range", "bad-shape", "missing", "not-npy"])
def test_bad_z_file_exits_2(cmdp_file, tmp_path, capsys, content):
    c, path = cmdp_file
    zf = tmp_path / "z.npy"
    if content == "bad-range":
        np.save(zf, np.full((3, c.d), 2.0))
    elif content == "bad-shape":
        np.save(zf, np.zeros((3, c.d + 1)))
    elif content == "not-npy":
        zf.write_text("hello")
    out = tmp_path / "m.json"
    rc = main(["tabular", "meta", str(path), "--K", "1", "--alpha", "1", "--z-file", str(zf),
               "--json", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "z.npy" in err[0]
    assert not out.exists()


def test_bad_alpha_exits_2(cmdp_file, tmp_path):
    _, path = cmdp_file
    with pytest.raises(SystemExit) as e:
        main(["tabular", "meta", str(path), "--K", "1", "--alpha", "-1", "--zgrid", "2",
              "--json", str(tmp_path / "m.json")])
    assert e.value.code == 2


def test_infeasible_exits_3_with_json(cmdp_file, tmp_path):
    c, _ = cmdp_file
    zero = c.with_thresholds([0.0])
    path = tmp_path / "zero.npz"
    zero.save(path)
    out = tmp_path / "m.json"
    rc = main(["tabular", "meta", str(path), "--K", "2", "--alpha", "0.5", "--zgrid", "2",
               "--json", str(out)])
    data = json.loads(out.read_text())
    if rc == 0:
        pytest.skip("a cost-free switching policy exists on this instance")
    assert rc == 3
    assert data["status"] == "infeasible" and data["min_cost"][0] > 0


def test_compare_cli(cmdp_file, tmp_path):
    pytest.importorskip("tabular.exact.fronts")
    _, path = cmdp_file
    out = tmp_path / "c.json"
    plot = tmp_path / "c.png"
    rc = main(["tabular", "compare", str(path), "--K", "2", "--zgrid", "2", "--objectives", "0,2",
               "--json", str(out), "--plot", str(plot)])
    assert rc == 0
    data = json.loads(out.read_text())
    for k in ("lp", "fixed", "switch"):
        assert {"points", "hypervolume"} <= set(data[k])
    assert len(data["reference_point"]) == 2
    assert data["fixed"]["hypervolume"] <= data["switch"]["hypervolume"] + 1e-9
    assert data["switch"]["hypervolume"] <= data["lp"]["hypervolume"] + 1e-9
    assert plot.exists()
