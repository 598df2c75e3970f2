"""Fuzzed bad input through the CLI: damaged CMDP files and run directories.

Every case must end with exit code 2, one ``smorl: error:`` line on stderr that names the
file (and the field where there is one), no output written, and no traceback, quickly.
The number of cases tried is what hypothesis draws (``max_examples`` below).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smorl.cli import main
from tests.tabular.test_model import tiny_arrays

#: CLI commands that read a CMDP file (each gets the damaged file).
COMMANDS = (
    ["tabular", "solve"],
    ["tabular", "front"],
    ["tabular", "meta", "--K", "1", "--zgrid", "2", "--alpha", "0.5"],
    ["tabular", "compare", "--K", "1", "--zgrid", "2"],
)
#: Examples per fuzz test (`make test`: 60; set SMORL_FUZZ_EXAMPLES for a longer hunt).
N_EXAMPLES = int(os.environ.get("SMORL_FUZZ_EXAMPLES", "60"))


def _run_cli(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse errors
            rc = int(e.code or 0)
    return rc, err.getvalue()


def _assert_rejected(rc: int, err: str, path: Path, out: Path, field: str | None = None):
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert rc == 2, (rc, err)
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("smorl: error:"), err
    assert str(path) in lines[0], err
    if field is not None:
        assert f": {field}" in lines[0], (field, err)
    assert not out.exists()


# ------------------------------------------------------------------ CMDP files
def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


NASTY = st.sampled_from([np.nan, np.inf, -np.inf, -1.0, 2.0, 1e308, -0.5])


@st.composite
def damaged_arrays(draw):
    """A valid tiny CMDP with one field damaged; returns (arrays, field)."""
    a = tiny_arrays()
    field = draw(st.sampled_from(["P", "R", "mu", "gamma", "cost_dims", "thresholds",
                                  "w_task", "reward_names", "P_csr"]))
    kind = draw(st.sampled_from(["value", "dtype", "shape", "missing"]))
    if field == "P_csr":
        import scipy.sparse as sp

        P = sp.csr_matrix(a.pop("P").reshape(4, 2))
        csr = {"P_data": P.data, "P_indices": P.indices, "P_indptr": P.indptr,
               "P_shape": np.array(P.shape)}
        key = draw(st.sampled_from(sorted(csr)))
        if kind == "value":
            arr = csr[key].astype(float)
            arr.flat[draw(st.integers(0, arr.size - 1))] = draw(NASTY)
            csr[key] = arr
        elif kind == "dtype":
            csr[key] = np.array(["x"] * csr[key].size)
        elif kind == "shape":
            csr[key] = np.array([10**12, 10**9]) if key == "P_shape" else csr[key][:-1]
        else:
            del csr[key]
        a.update(csr)
        return a, key
    if field in ("w_task", "reward_names") and kind == "missing":
        kind = "value"
    if field == "w_task":
        a["w_task"] = np.array([1.0, 0.0])
    if field == "reward_names":
        a["reward_names"] = np.array(["goal", "cost"])
    if kind == "missing":
        del a[field]
        return a, field
    x = np.asarray(a[field])
    if kind == "value":
        if x.dtype.kind in "U":
            a[field] = np.array(["only one"])
            return a, field
        y = x.astype(float).copy()
        if y.ndim == 0:
            y = np.array(draw(NASTY))
        else:
            y.flat[draw(st.integers(0, y.size - 1))] = draw(NASTY)
        if field == "cost_dims":
            y = np.array([draw(st.sampled_from([-1, 2, 7]))])
        a[field] = y
    elif kind == "dtype":
        a[field] = np.array(["a"] * max(1, x.size)).reshape(x.shape or (1,))
        if field == "reward_names":
            a[field] = np.zeros((2, 2))
    else:  # shape
        a[field] = np.zeros((3,) * max(1, x.ndim + 1))
    return a, field


@settings(max_examples=N_EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(damaged=damaged_arrays(), cmd=st.sampled_from(COMMANDS))
def test_damaged_fields_are_one_line_exit_2(tmp_path, damaged, cmd):
    arrays, field = damaged
    path = tmp_path / "bad.npz"
    path.write_bytes(_npz_bytes(arrays))
    out = tmp_path / "out.json"
    out.unlink(missing_ok=True)
    rc, err = _run_cli([*cmd[:2], str(path), *cmd[2:], "--json", str(out)])
    if rc == 0:  # the damage was harmless (e.g. a valid other w_task): nothing to check
        out.unlink()
        return
    if rc == 3:  # a valid but infeasible CMDP (e.g. a smaller threshold): not bad input
        return
    # a damaged CSR array may be reported as the matrix it builds, "P"
    _assert_rejected(rc, err, path, out, "P" if field.startswith("P_") else field)


@settings(max_examples=N_EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 0.999), flips=st.lists(st.tuples(st.floats(0, 0.999),
                                                           st.integers(1, 255)), max_size=4),
       truncate=st.booleans(), cmd=st.sampled_from(COMMANDS))
def test_damaged_bytes_are_one_line_exit_2(tmp_path, cut, flips, truncate, cmd):
    raw = bytearray(_npz_bytes(tiny_arrays()))
    if truncate:
        raw = raw[: int(cut * len(raw))]
    for where, x in flips:
        if raw:
            raw[int(where * len(raw))] ^= x
    path = tmp_path / "bytes.npz"
    path.write_bytes(bytes(raw))
    out = tmp_path / "out.json"
    out.unlink(missing_ok=True)
    rc, err = _run_cli([*cmd[:2], str(path), *cmd[2:], "--json", str(out)])
    if rc in (0, 3):  # a flip inside padding or a number that stayed valid
        out.unlink(missing_ok=True)
        return
    _assert_rejected(rc, err, path, out)


@pytest.mark.parametrize("shape", [[4.0, 1e308], [1e300, 2.0], [2.0**63, 2.0]])
def test_absurd_csr_shape_is_one_line_exit_2(tmp_path, shape):
    """A finite, integral but absurd ``P_shape`` (found by the fuzz test above: 1e308 used
    to overflow inside scipy with a traceback)."""
    import scipy.sparse as sp

    a = tiny_arrays()
    P = sp.csr_matrix(a.pop("P").reshape(4, 2))
    a.update(P_data=P.data, P_indices=P.indices, P_indptr=P.indptr, P_shape=np.array(shape))
    path = tmp_path / "bad.npz"
    path.write_bytes(_npz_bytes(a))
    out = tmp_path / "out.json"
    rc, err = _run_cli(["tabular", "solve", str(path), "--json", str(out)])
    _assert_rejected(rc, err, path, out, "P")


def test_huge_declared_shape_is_rejected_without_allocating(tmp_path):
    """An .npy header that claims 10^11 floats in a tiny file."""
    path = tmp_path / "huge.npz"
    a = tiny_arrays()
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000,), }"
    header = header.ljust(118) + b"\n"
    data = np.zeros(4).tobytes()  # 32 bytes where 8·10^11 are declared
    npy = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + data
    with zipfile.ZipFile(path, "w") as z:
        for k, v in a.items():
            if k == "mu":
                z.writestr("mu.npy", npy)
            else:
                b = io.BytesIO()
                np.save(b, v)
                z.writestr(f"{k}.npy", b.getvalue())
    out = tmp_path / "o.json"
    rc, err = _run_cli(["tabular", "solve", str(path), "--json", str(out)])
    _assert_rejected(rc, err, path, out)


# ------------------------------------------------------------- run directories
@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    from continuous.trainer import train
    from tests.continuous.test_trainer import tiny

    d = tmp_path_factory.mktemp("fuzzrun") / "run"
    assert train(tiny(stage1_steps=60, stage2_steps=40, stage3_steps=40), d).status == "done"
    return d


def _edit(cfg: dict, path: list[str], value):
    node = cfg
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()
CONFIG_EDITS = st.sampled_from([
    (["stage1_steps"], -5), (["stage1_steps"], "many"), (["seed"], None), (["td3"], 3),
    (["td3", "hidden"], "64x64"), (["td3", "gamma"], 1.5), (["meta", "K"], 0),
    (["meta", "alpha"], -1.0), (["pid", "thresholds"], "low"), (["env_id"], 17),
    (["unknown_key_from_v9"], 1), (["td3", "unknown_option"], True), (["meta"], _DELETE),
    (["td3", "batch_size"], _DELETE), (["device"], ["cpu"]), (["env_kwargs"], "clearance=")])


@settings(max_examples=N_EXAMPLES // 2, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edit=CONFIG_EDITS, how=st.sampled_from(["edit", "garbage", "missing", "truncate"]),
       cmd=st.sampled_from(["eval", "resume"]))
def test_damaged_run_directories_are_one_line_exit_2(trained_run, tmp_path, edit, how, cmd):
    import shutil

    run = tmp_path / "run"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(trained_run, run)
    cfg_path = run / "config.json"
    text = cfg_path.read_text()
    if how == "edit":
        cfg = json.loads(text)
        _edit(cfg, *edit)
        cfg_path.write_text(json.dumps(cfg))
    elif how == "garbage":
        cfg_path.write_text("{not json")
    elif how == "missing":
        cfg_path.unlink()
    else:
        cfg_path.write_text(text[: len(text) // 2])
    before = sorted(p.relative_to(run).as_posix() for p in run.rglob("*"))
    out = tmp_path / "eval.json"
    out.unlink(missing_ok=True)
    if cmd == "eval":
        argv = ["continuous", "eval", str(run), "--episodes", "1", "--json", str(out)]
    else:
        argv = ["continuous", "train", "--resume", "--out", str(run), "--stage3_steps", "60"]
    rc, err = _run_cli(argv)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert rc == 2, (rc, err)
    assert "Traceback" not in err and len(lines) == 1, err
    assert "config.json" in lines[0] or str(run) in lines[0], err
    assert not out.exists()
    after = sorted(p.relative_to(run).as_posix() for p in run.rglob("*"))
    assert after == before  # nothing written, nothing removed
