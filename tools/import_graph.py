"""The import graph of the repository, from the source (``ast``; lazy imports included).

    python -m tools.import_graph            # top-level packages
    python -m tools.import_graph --sub      # subpackages of tabular and continuous

The rules it is read against are in docs/architecture.md; ``tests/test_repository.py``
enforces them with :func:`imports_of`.
"""

from __future__ import annotations

import argparse
import ast
import collections
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the packages whose edges are drawn
PACKAGES = ("smorl", "tabular", "continuous", "proofs_checks", "experiments", "benchmarks",
            "tools")


def imports_of(path: Path) -> list[str]:
    """Every absolute import of a module, as dotted names (``from a import b`` gives ``a``
    and ``a.b``, since ``b`` may be a submodule)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return names


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _node(name: str, sub: bool) -> str | None:
    """The graph node of a dotted name: its package, or with ``sub`` its subpackage or
    top-level module inside ``tabular``/``continuous``."""
    parts = name.split(".")
    if parts[0] not in PACKAGES:
        return None
    if not sub or parts[0] not in ("tabular", "continuous") or len(parts) == 1:
        return parts[0]
    return ".".join(parts[:2])


def graph(sub: bool = False) -> dict[str, set[str]]:
    """``node → nodes it imports`` (self-edges dropped; only modules that exist count)."""
    edges: dict[str, set[str]] = collections.defaultdict(set)
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            src = _node(module_name(f), sub)
            if src is None:
                continue
            edges.setdefault(src, set())
            for name in imports_of(f):
                path = ROOT / name.replace(".", "/")
                if not (path.with_suffix(".py").exists() or path.is_dir()):
                    continue
                dst = _node(name, sub)
                if dst is not None and dst != src:
                    edges[src].add(dst)
    return dict(edges)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sub", action="store_true",
                    help="subpackages of tabular and continuous, not just packages")
    args = ap.parse_args(argv)
    g = graph(args.sub)
    width = max(map(len, g))
    for node in sorted(g):
        print(f"{node:<{width}} → {', '.join(sorted(g[node])) or '(nothing)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
