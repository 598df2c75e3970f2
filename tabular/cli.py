"""``smorl tabular …`` — each subcommand in its own module, imported only when run.

A subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand → (module, help)
COMMANDS: dict[str, tuple[str, str]] = {
    "grid": ("tabular.cli_grid", "write the corridor gridworld (or a Garnet CMDP) as .npz"),
    "solve": ("tabular.cli_solve", "solve the CMDP exactly (occupancy LP)"),
    "front": (
        "tabular.cli_front",
        "the exact (feasible) Pareto front: extreme points, hypervolume",
    ),
    "meta": ("tabular.cli_meta", "the exact Boltzmann meta-policy over a z grid, with λ*"),
    "compare": ("tabular.cli_compare", "fronts of the LP, fixed and switching scalarizations"),
    "learn": ("tabular.cli_learn", "the paper's Algorithm 1 with tables, vs the exact answer"),
}


def add_commands(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    sub = parser.add_subparsers(
        dest="command", metavar="{" + ",".join(COMMANDS) + "}", parser_class=type(parser)
    )
    chosen = argv[0] if argv and argv[0] in COMMANDS else None
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name != chosen:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            p.set_defaults(handler=lambda _a, n=name: _missing(n))
            continue
        mod.add_arguments(p)
        p.set_defaults(handler=mod.run)


def _missing(name: str) -> int:
    print(f"smorl tabular {name}: not implemented yet", file=sys.stderr)
    return 2
