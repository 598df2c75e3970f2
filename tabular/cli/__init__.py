"""``smorl tabular …`` — each subcommand in its own module, imported only when run.

A subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse

from smorl.cli import add_lazy_commands

#: subcommand → (module, help)
COMMANDS: dict[str, tuple[str, str]] = {
    "grid": ("tabular.cli.grid", "write the corridor gridworld (or a Garnet CMDP) as .npz"),
    "solve": ("tabular.cli.solve", "solve the CMDP exactly (occupancy LP)"),
    "front": (
        "tabular.cli.front",
        "the exact (feasible) Pareto front: extreme points, hypervolume",
    ),
    "meta": ("tabular.cli.meta", "the exact Boltzmann meta-policy over a z grid, with λ*"),
    "compare": ("tabular.cli.compare", "fronts of the LP, fixed and switching scalarizations"),
    "interventions": (
        "tabular.cli.interventions",
        "fronts against the switching period K and a switching budget B",
    ),
    "learn": ("tabular.cli.learn", "the paper's Algorithm 1 with tables, vs the exact answer"),
}


def add_commands(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    add_lazy_commands(parser, argv, COMMANDS, "tabular")
