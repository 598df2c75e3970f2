"""The shared typed-config machinery (:mod:`smorl.config`): coercion by type hint,
dotted overrides whose errors name the field, flags and sweep axes, the JSON round trip."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest

from smorl.config import (
    add_config_arguments,
    coerce,
    config_grid,
    config_overrides,
    flat_fields,
    from_dict,
    override,
    to_dict,
)
from smorl.errors import InputError
from smorl.pid import PIDConfig


@dataclass(frozen=True)
class Inner:
    """A section."""

    width: int = 3
    """Cells per row."""
    scale: tuple[float, ...] = (1.0, 2.0)
    """Per-channel scales."""


@dataclass(frozen=True)
class Outer:
    """A config with every supported field type."""

    steps: int = 10
    """Steps."""
    rate: float = 0.5
    """Rate."""
    name: str = "a"
    """Name."""
    on: bool = True
    """Switch."""
    cap: float | None = None
    """Optional cap."""
    split: tuple[float, float, float] = (0.4, 0.2, 0.4)
    """Exactly three numbers."""
    inner: Inner = field(default_factory=Inner)
    """The section."""
    pid: PIDConfig = field(default_factory=PIDConfig)
    """A section that checks itself."""


def test_flat_fields_and_docs():
    rows = {d: (default, doc) for d, _o, default, doc in flat_fields(Outer)}
    assert rows["inner.width"] == (3, "Cells per row.")
    assert rows["cap"] == (None, "Optional cap.")
    assert "pid.k_i" in rows and rows["pid.k_i"][1].startswith("Integral gain")


@pytest.mark.parametrize(
    ("name", "text", "value"),
    [("steps", "1e3", 1000), ("rate", "2", 2.0), ("on", "no", False), ("on", "TRUE", True),
     ("cap", "none", None), ("cap", "", None), ("cap", "3", 3.0), ("split", "1,0,0", (1, 0, 0))],
)
def test_coerce_by_type_hint(name, text, value):
    assert coerce(Outer, name, text) == value


@pytest.mark.parametrize(("name", "text"), [("steps", "1.5"), ("on", "maybe"), ("rate", "x"),
                                            ("split", "1,2"), ("steps", "true")])
def test_coerce_rejects_with_the_field_named(name, text):
    with pytest.raises(InputError, match=rf"^config: {name}: expected"):
        coerce(Outer, name, text)


def test_override_nested_and_errors_name_the_dotted_field():
    cfg = override(Outer(), {"inner.width": "7", "inner.scale": "1,1,4", "pid.k_p": "0.3"})
    assert cfg.inner == Inner(width=7, scale=(1.0, 1.0, 4.0)) and cfg.pid.k_p == 0.3
    assert Outer().inner.width == 3  # frozen: a new config, the default untouched
    for updates, match in [({"inner.wdth": "1"}, "inner.wdth: unknown config field"),
                           ({"inner": "1"}, "inner: is a section"),
                           ({"pid.a_p": "1.5"}, r"pid\.a_p: must be in \[0, 1\)"),
                           ({"pid.lambda_max": "-1"}, r"pid\.lambda_max: must be > 0")]:
        with pytest.raises(InputError, match=match):
            override(Outer(), updates)


def test_json_round_trip_and_unknown_keys():
    cfg = override(Outer(), {"cap": "2", "pid.thresholds": "0.5", "pid.cost_dims": "1"})
    data = to_dict(cfg)
    assert from_dict(Outer, data) == cfg
    data["inner"]["depth"] = 1
    with pytest.raises(InputError, match=r"inner\.depth: unknown config field"):
        from_dict(Outer, data)


def test_flags_overrides_and_sweep_axes():
    p = argparse.ArgumentParser()
    add_config_arguments(p, Outer, Outer(), skip=("name",))
    args = p.parse_args(["--inner.width", "5", "--cap", "none"])
    assert config_overrides(args, Outer) == {"inner.width": "5", "cap": "none"}
    with pytest.raises(SystemExit):
        p.parse_args(["--name", "b"])  # skipped fields get no flag
    g = argparse.ArgumentParser()
    add_config_arguments(g, Outer, Outer(), grid=True)
    args = g.parse_args(["--steps", "1,2,3", "--inner.scale", "1,2;3,4", "--rate", "0.1"])
    assert config_grid(args, Outer) == [("steps", ["1", "2", "3"]), ("rate", ["0.1"]),
                                        ("inner.scale", ["1,2", "3,4"])]
