"""Typed configuration: frozen dataclasses with one docstring per field, and everything
the commands need from them (one system for the tabular learner and the continuous run).

A config is a frozen dataclass whose fields are numbers, strings, booleans, tuples of
numbers, ``X | None``, or nested config dataclasses (sections). Each field carries a
docstring (the string literal under it), which becomes its ``--help`` text and its row
in docs/config.md. This module gives:

* :func:`flat_fields` — every leaf field as ``(dotted name, owner, default, doc)``;
* :func:`add_config_arguments` — the flags ``--section.field VALUE`` of a command;
  with ``grid=True`` each flag takes a comma-separated list of values (a sweep axis;
  tuple fields separate values by ``;``);
* :func:`config_overrides` / :func:`config_grid` — the flags given, as dotted overrides;
* :func:`override` — apply ``{"td3.batch_size": "128"}`` to a config, coercing each
  string by the field's type; a bad name or value raises
  :class:`smorl.errors.InputError` naming the dotted field (exit 2);
* :func:`to_dict` / :func:`from_dict` — the JSON form (unknown keys are errors).

Values that mean "none" for an ``X | None`` field: ``none`` (any case) or an empty string.
Booleans: ``true/false``, ``yes/no``, ``1/0``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import textwrap
import types
import typing
from dataclasses import fields, is_dataclass, replace
from typing import Any

from smorl.errors import InputError

#: where bad values are reported (the ``source`` of :class:`InputError`).
SOURCE = "config"
_NONE_WORDS = ("none", "")
_TRUE, _FALSE = ("1", "true", "yes"), ("0", "false", "no")


# ---------------------------------------------------------------- introspection


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string literal after each field)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def default_of(cls: type, name: str) -> Any:
    """The default value of field ``name`` of ``cls`` (default factories are called)."""
    f = {f.name: f for f in fields(cls)}[name]
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def section_type(cls: type, name: str) -> type | None:
    """The dataclass type of field ``name`` when it is a section, else ``None``."""
    default = default_of(cls, name)
    return type(default) if is_dataclass(default) else None


def field_type(cls: type, name: str) -> Any:
    """The resolved type annotation of field ``name``."""
    return typing.get_type_hints(cls)[name]


def flat_fields(cls: type, prefix: str = "") -> list[tuple[str, type, Any, str]]:
    """``(dotted name, owner class, default, docstring)`` for every leaf field."""
    out = []
    docs = field_docs(cls)
    for f in fields(cls):
        default = default_of(cls, f.name)
        if is_dataclass(default):
            out.extend(flat_fields(type(default), prefix + f.name + "."))
        else:
            out.append((prefix + f.name, cls, default, docs.get(f.name, "")))
    return out


def get_dotted(cfg: Any, dotted: str) -> Any:
    """``cfg.td3.batch_size`` for ``"td3.batch_size"``."""
    value = cfg
    for part in dotted.split("."):
        value = getattr(value, part)
    return value


def _is_tuple(tp: Any) -> bool:
    return typing.get_origin(tp) is tuple


def _optional_inner(tp: Any) -> Any | None:
    """``X`` for ``X | None`` (or ``Optional[X]``), else ``None``."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and type(None) in typing.get_args(tp):
            return args[0]
    return None


def type_name(tp: Any) -> str:
    """A short name for help texts: ``INT``, ``FLOAT``, ``TUPLE``, ``FLOAT|NONE``…"""
    inner = _optional_inner(tp)
    if inner is not None:
        return type_name(inner) + "|NONE"
    if _is_tuple(tp):
        return "TUPLE"
    return getattr(tp, "__name__", str(tp)).upper()


# ---------------------------------------------------------------- coercion


def _coerce_to(tp: Any, value: Any) -> Any:
    inner = _optional_inner(tp)
    if inner is not None:
        if value is None or (isinstance(value, str) and value.strip().lower() in _NONE_WORDS):
            return None
        return _coerce_to(inner, value)
    if tp is bool:
        if isinstance(value, str):
            low = value.strip().lower()
            if low not in _TRUE + _FALSE:
                raise ValueError(value)
            return low in _TRUE
        if not isinstance(value, bool | int):
            raise ValueError(value)
        return bool(value)
    if tp is int:
        if isinstance(value, bool):
            raise ValueError(value)
        f = float(value)
        if not f.is_integer():
            raise ValueError(value)
        return int(f)
    if tp is float:
        if isinstance(value, bool):
            raise ValueError(value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(value)
        return value
    if _is_tuple(tp):
        args = typing.get_args(tp)
        elem = args[0] if args else float
        items = [v for v in value.split(",") if v.strip() != ""] if isinstance(value, str) \
            else list(value)
        out = tuple(_coerce_to(elem, v) for v in items)
        if args and args[-1] is not Ellipsis and len(out) != len(args):
            raise ValueError(value)
        return out
    raise TypeError(f"unsupported config type {tp!r}")


def coerce(cls: type, name: str, value: Any, dotted: str | None = None) -> Any:
    """``value`` (a string from the command line, or a JSON value) as field ``name``'s type.

    Raises :class:`InputError` naming ``dotted`` (default ``name``) when it does not fit.
    """
    tp = field_type(cls, name)
    try:
        return _coerce_to(tp, value)
    except (TypeError, ValueError):
        raise InputError(f"expected {type_name(tp).lower()}, got {value!r}",
                         dotted or name, SOURCE) from None


def check_fields(obj: Any, checks: tuple[tuple[str, bool, str], ...]) -> None:
    """Raise :class:`InputError` for the first ``(field, ok, rule)`` that is not ok (for a
    config's ``__post_init__``; :func:`override` adds the section path to the field)."""
    for name, ok, rule in checks:
        if not ok:
            raise InputError(f"must be {rule}, got {getattr(obj, name)}", name, SOURCE)


# ---------------------------------------------------------------- overrides and dicts


def override(cfg: Any, updates: dict[str, Any]) -> Any:
    """Apply dotted overrides (``{"td3.batch_size": "128"}``) to ``cfg``; a new config."""
    for dotted, value in updates.items():
        cfg = _set(cfg, dotted.split("."), value, dotted)
    return cfg


def _set(obj: Any, path: list[str], value: Any, dotted: str) -> Any:
    names = {f.name for f in fields(obj)}
    if path[0] not in names:
        raise InputError("unknown config field", dotted, SOURCE)
    if len(path) == 1:
        if is_dataclass(getattr(obj, path[0])):
            raise InputError("is a section, not a field", dotted, SOURCE)
        try:
            return replace(obj, **{path[0]: coerce(type(obj), path[0], value, dotted)})
        except InputError as exc:  # a config's own __post_init__ check: name the dotted field
            if exc.field is None or exc.field == dotted:
                raise
            prefix = dotted[: len(dotted) - len(path[0])]
            raise InputError(exc.problem, prefix + exc.field, SOURCE) from None
    if not is_dataclass(getattr(obj, path[0])):
        raise InputError("unknown config field", dotted, SOURCE)
    return replace(obj, **{path[0]: _set(getattr(obj, path[0]), path[1:], value, dotted)})


def to_dict(cfg: Any) -> dict:
    """Nested plain dict (tuples become lists) for JSON."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type, data: dict, prefix: str = "") -> Any:
    """Build ``cls`` from a (nested) dict; unknown keys raise :class:`InputError`."""
    if not isinstance(data, dict):
        raise InputError(f"must be an object of fields, got {type(data).__name__}",
                         prefix.rstrip(".") or None, SOURCE)
    known = {f.name for f in fields(cls)}
    kwargs = {}
    for key, value in data.items():
        if key not in known:
            raise InputError("unknown config field", prefix + key, SOURCE)
        sub = section_type(cls, key)
        if sub is not None:
            kwargs[key] = from_dict(sub, value, prefix + key + ".")
        else:
            kwargs[key] = coerce(cls, key, value, prefix + key)
    return cls(**kwargs)


# ---------------------------------------------------------------- command-line flags


def _dest(dotted: str) -> str:
    return "cfg__" + dotted.replace(".", "__")


def _shown(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    return "none" if value is None else str(value)


def add_config_arguments(
    group: argparse._ActionsContainer,
    cls: type,
    base: Any,
    *,
    skip: tuple[str, ...] = (),
    only: tuple[str, ...] | None = None,
    grid: bool = False,
    base_name: str = "default",
    shown: dict[str, str] | None = None,
) -> None:
    """Add ``--section.field VALUE`` for every leaf field of ``cls`` (except ``skip``;
    with ``only``, just those fields).

    The help text is the field's docstring and its value in ``base`` (shown as
    ``[base_name: value]``). With ``grid=True`` each flag takes comma-separated values
    (``;`` between the values of a tuple field), one sweep axis per flag. ``shown`` gives
    the displayed default of fields whose default depends on the input (``{"pid.k_i":
    "1/min b"}``).
    """
    for dotted, owner, _default, doc in flat_fields(cls):
        if dotted in skip or (only is not None and dotted not in only):
            continue
        tp = field_type(owner, dotted.rsplit(".", 1)[-1])
        metavar = type_name(tp)
        if grid:
            metavar = "V1;V2" if _is_tuple(tp) else "V1,V2"
        value = (shown or {}).get(dotted) or _shown(get_dotted(base, dotted))
        group.add_argument(f"--{dotted}", dest=_dest(dotted), default=None, metavar=metavar,
                           help=f"{doc} [{base_name}: {value}]".replace("%", "%%"))


def config_overrides(args: argparse.Namespace, cls: type,
                     skip: tuple[str, ...] = ()) -> dict[str, str]:
    """The ``--section.field`` flags given on the command line, as dotted overrides."""
    out = {}
    for dotted, *_ in flat_fields(cls):
        v = getattr(args, _dest(dotted), None)
        if dotted not in skip and v is not None:
            out[dotted] = v
    return out


def grid_values(cls: type, dotted: str, text: str) -> list[str]:
    """The values of one sweep axis: split at ``,`` (at ``;`` for tuple fields)."""
    owner, name = cls, dotted.split(".")
    for part in name[:-1]:
        sub = section_type(owner, part) if part in {f.name for f in fields(owner)} else None
        if sub is None:
            raise InputError("unknown config field", dotted, SOURCE)
        owner = sub
    if name[-1] not in {f.name for f in fields(owner)}:
        raise InputError("unknown config field", dotted, SOURCE)
    sep = ";" if _is_tuple(field_type(owner, name[-1])) or ";" in text else ","
    values = [v.strip() for v in text.split(sep) if v.strip()]
    if not values:
        raise InputError("needs at least one value", dotted, SOURCE)
    return values


def config_grid(args: argparse.Namespace, cls: type,
                skip: tuple[str, ...] = ()) -> list[tuple[str, list[str]]]:
    """The ``--section.field V1,V2`` flags of a sweep, as ``[(dotted, [values…]), …]``."""
    return [(d, grid_values(cls, d, v)) for d, v in config_overrides(args, cls, skip).items()]


# ---------------------------------------------------------------- config files (TOML)


def flatten_mapping(data: dict, prefix: str = "") -> dict[str, Any]:
    """``{"td3": {"batch_size": 64}}`` → ``{"td3.batch_size": 64}`` (tables become dotted
    sections; values are kept as parsed, :func:`override` coerces them)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(flatten_mapping(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def read_toml(path: str) -> dict:
    """The parsed TOML file ``path``; a missing, unreadable or malformed file is one
    :class:`InputError` naming the file (and the line, from the parser's message)."""
    import tomllib

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError("no such file", None, path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read ({exc})", None, path) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", None, path) from None
