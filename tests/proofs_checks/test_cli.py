"""``smorl checks``: options, table, JSON, exit codes."""

from __future__ import annotations

import json

import pytest

from proofs_checks.cli import parse_only
from smorl.cli import main
from smorl.errors import InputError


def test_only_parsing():
    assert parse_only("1, 3,3") == [1, 3]
    assert parse_only(None)[0] == 1
    for bad in ("x", "0", "12", ","):
        with pytest.raises(InputError):
            parse_only(bad)


def test_checks_command_writes_json_and_exits_0(tmp_path, capsys):
    out = tmp_path / "checks.json"
    rc = main(
        [
            "checks",
            "--only",
            "1,6",
            "--quick",
            "--json",
            str(out),
            "--out-dir",
            str(tmp_path / "inst"),
        ]
    )
    assert rc == 0
    table = capsys.readouterr().out
    assert "2/2 checks pass" in table
    data = json.loads(out.read_text())
    assert data["all_passed"] is True
    assert [r["claim"] for r in data["results"]] == [1, 6]
    assert all(r["verdict"] == "pass" for r in data["results"])


def test_bad_only_is_exit_2(capsys):
    assert main(["checks", "--only", "99"]) == 2
    assert "--only" in capsys.readouterr().err


def test_failing_check_exits_1(monkeypatch, tmp_path):
    import proofs_checks.cli as cli
    from proofs_checks.base import CheckResult

    def fake(claim, **_):
        return CheckResult(claim, "t", "d", {}, {}, passed=False)

    monkeypatch.setattr(cli, "run_check", fake)
    assert main(["checks", "--only", "1", "--out-dir", str(tmp_path)]) == 1

    def boom(claim, **_):
        raise RuntimeError("kaput")

    monkeypatch.setattr(cli, "run_check", boom)
    out = tmp_path / "x.json"
    assert main(["checks", "--only", "2", "--json", str(out), "--out-dir", str(tmp_path)]) == 1
    assert "kaput" in json.loads(out.read_text())["results"][0]["notes"]
