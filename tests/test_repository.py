"""The repository explains itself: every reference into ``docs/`` resolves, every relative
link in the Markdown exists, nothing points outside the repository or uses words of the
team's tracker, ``docs/cli.md`` matches the parsers, and imports follow the layering of
docs/architecture.md."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from tools.import_graph import imports_of

ROOT = Path(__file__).resolve().parents[1]

#: top-level package → the packages it may import (docs/architecture.md).
ALLOWED_IMPORTS = {
    "smorl": set(),
    "tabular": {"smorl"},
    "continuous": {"smorl", "tabular"},
    "proofs_checks": {"smorl", "tabular"},
    "experiments": {"smorl", "tabular", "continuous"},
    "benchmarks": {"smorl", "tabular", "continuous"},
    "tools": {"smorl", "tabular", "continuous", "proofs_checks"},
}
#: modules of tabular the exact solvers must not import (docs/architecture.md).
EXACT_FORBIDDEN = ("tabular.gridworld", "tabular.learn", "tabular.plots", "tabular.cli")


def _tracked(*suffixes: str) -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return [ROOT / f for f in out if f.endswith(suffixes) and (ROOT / f).exists()]


def _headings(md: Path) -> list[str]:
    text, fence, out = md.read_text(), False, []
    for line in text.splitlines():
        if line.startswith("```"):
            fence = not fence
        elif not fence and line.startswith("#"):
            out.append(line.lstrip("#").strip())
    return out


def _github_anchor(heading: str) -> str:
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


# a section reference: "docs/math.md §5", "math.md §6.5", "docs/math.md §3–6", "§2–§6"
_SECTION_REF = re.compile(
    r"(?P<file>(?:docs/)?[a-z_]+\.md) ?§ ?(?P<a>\d+(?:\.\d+)?)(?:\s*[–-]\s*§?(?P<b>\d+(?:\.\d+)?))?"
)


def _section_numbers(md: Path) -> set[str]:
    nums = set()
    for h in _headings(md):
        m = re.match(r"(\d+(?:\.\d+)?)\.?\s", h)
        if m:
            nums.add(m.group(1))
    return nums


def test_section_references_resolve():
    bad = []
    files = _tracked(".py", ".md", ".toml", "Makefile")
    for f in (f for f in files if f != Path(__file__).resolve()):
        for ln, line in enumerate(f.read_text().splitlines(), 1):
            for m in _SECTION_REF.finditer(line):
                name = m.group("file")
                target = ROOT / name if name.startswith("docs/") else None
                if target is None:  # a bare "math.md" is relative to the file citing it
                    target = f.parent / name
                if not target.exists():
                    bad.append(f"{f.relative_to(ROOT)}:{ln}: {m.group(0)} (no such file)")
                    continue
                nums = _section_numbers(target)
                for n in filter(None, (m.group("a"), m.group("b"))):
                    if n not in nums:
                        bad.append(f"{f.relative_to(ROOT)}:{ln}: {m.group(0)} (no section {n})")
    assert not bad, "\n".join(bad)


def test_docs_paths_in_code_exist():
    bad = []
    for f in _tracked(".py", ".toml", "Makefile"):
        for ln, line in enumerate(f.read_text().splitlines(), 1):
            for m in re.finditer(r"docs/[\w./-]+\.(?:md|png)", line):
                if not (ROOT / m.group(0)).exists():
                    bad.append(f"{f.relative_to(ROOT)}:{ln}: {m.group(0)}")
    assert not bad, "\n".join(bad)


def test_markdown_links_resolve():
    bad = []
    for md in _tracked(".md"):
        text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
        for m in re.finditer(r"\]\(([^)\s]+)\)", text):
            link = m.group(1)
            if re.match(r"[a-z]+://|mailto:", link):
                continue
            path, _, anchor = link.partition("#")
            target = (md.parent / path).resolve() if path else md
            if not target.exists():
                bad.append(f"{md.relative_to(ROOT)}: {link} (no such file)")
            elif (anchor and target.suffix == ".md"
                  and anchor not in {_github_anchor(h) for h in _headings(target)}):
                bad.append(f"{md.relative_to(ROOT)}: {link} (no such heading)")
    assert not bad, "\n".join(bad)


# words that only mean something to the team's tracker or point at its private notes
_OUTSIDE = re.compile(
    "|".join(
        [
            r"\.\./shared",
            r"(?-i:\b(?:MATH|INTERFACE|ANCHORS|CORRIDOR|STYLE)\.md\b|\bANCHORS\b|\bMATH §)",
            r"\bissues? ?#?\d",
            r"\bthe issue'?s?\b",
        ]
    ),
    re.IGNORECASE,
)


def test_nothing_points_outside_the_repository():
    bad = []
    for f in _tracked(".py", ".md", ".toml", ".cfg", "Makefile", "run"):
        if f == Path(__file__).resolve():
            continue
        for ln, line in enumerate(f.read_text().splitlines(), 1):
            m = _OUTSIDE.search(line)
            if m:
                bad.append(f"{f.relative_to(ROOT)}:{ln}: {m.group(0)!r}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("page", ["cli", "config"])
def test_generated_pages_are_current(page):
    from tools.gendocs import PAGES

    path, render = next((p, r) for p, r in PAGES.items() if p.stem == page)
    assert (ROOT / path).read_text() == render(), (
        f"{path} is out of date: run python -m tools.gendocs"
    )


@pytest.mark.parametrize("package", sorted(ALLOWED_IMPORTS))
def test_import_rule(package):
    """Every import (lazy ones included) goes down the layering, never up."""
    bad = []
    for f in (ROOT / package).rglob("*.py"):
        rel = f.relative_to(ROOT)
        mod = ".".join(rel.with_suffix("").parts)
        is_cli = ".cli" in mod or mod.endswith("cli")
        for name in imports_of(f):
            top = name.split(".")[0]
            if top in ALLOWED_IMPORTS and top != package and top not in ALLOWED_IMPORTS[package]:
                bad.append(f"{rel}: imports {name}")
            if not is_cli and re.match(r"(tabular|continuous)\.cli\b", name):
                bad.append(f"{rel}: a library module imports the CLI ({name})")
            if mod.startswith("tabular.exact") and name.startswith(EXACT_FORBIDDEN):
                bad.append(f"{rel}: the exact solvers import {name}")
    assert not bad, "\n".join(bad)


_DOTTED = re.compile(
    r"`~?((?:smorl|tabular|continuous|proofs_checks)(?:\.[A-Za-z_][A-Za-z0-9_]*)+)`"
)


def _resolves(name: str) -> bool:
    """``a.b.C.d`` names a module, or an attribute (or dataclass field) inside one."""
    import dataclasses
    import importlib

    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for attr in parts[i:]:
            if hasattr(obj, attr):
                obj = getattr(obj, attr)
            elif dataclasses.is_dataclass(obj) and attr in {f.name for f in
                                                             dataclasses.fields(obj)}:
                obj = None
            else:
                return False
        return True
    return False


def test_documented_python_names_exist():
    """Every backticked ``smorl.…``/``tabular.…``/``continuous.…`` name in docs and
    docstrings is a real module, attribute or dataclass field."""
    bad = set()
    for f in _tracked(".md", ".py"):
        for m in _DOTTED.finditer(f.read_text()):
            if not _resolves(m.group(1)):
                bad.add(f"{f.relative_to(ROOT)}: {m.group(1)}")
    assert not bad, "\n".join(sorted(bad))


def _documented_commands() -> list[tuple[str, str]]:
    """``(where, command)`` for every ``smorl …`` / ``python -m …`` line in a shell block
    of the Markdown (continuations joined; optional ``[--flag v]`` parts taken as given;
    synopses with placeholders such as ``…`` or ``a|b`` skipped)."""
    out = []
    for md in _tracked(".md"):
        if md.name == "cli.md":
            continue
        blocks = re.findall(r"```(?:bash|sh|shell)?\n(.*?)```", md.read_text(), flags=re.S)
        for block in blocks:
            text = re.sub(r"\\\n\s*", " ", block)
            for line in text.splitlines():
                cmd = line.split(" #")[0].strip()
                cmd = re.sub(r"^(?:MUJOCO_GL=\S+ |\.venv/bin/)", "", cmd)
                if not re.match(r"(smorl |python -m )", cmd):
                    continue
                if re.search(r"[…|<>{}$]", cmd):
                    continue
                cmd = cmd.replace("[", "").replace("]", "")  # optional flags: given all
                out.append((md.relative_to(ROOT).as_posix(), cmd))
    return out


def test_documented_commands_parse():
    """Every documented command names real flags (argparse accepts it) and modules."""
    import importlib.util
    import shlex

    from smorl.cli import build_parser

    bad = []
    commands = _documented_commands()
    assert len(commands) > 20  # the docs are full of commands; the extraction works
    for where, cmd in commands:
        words = shlex.split(cmd)
        if words[0] == "python":
            mod = words[2]
            if importlib.util.find_spec(mod) is None:
                bad.append(f"{where}: {cmd} (no module {mod})")
            continue
        argv = words[1:]
        try:
            args = build_parser(argv).parse_args(argv)
        except SystemExit:
            bad.append(f"{where}: {cmd}")
            continue
        if getattr(args, "handler", None) is None:
            bad.append(f"{where}: {cmd} (no command)")
    assert not bad, "\n".join(bad)
