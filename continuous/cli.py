"""``smorl continuous …`` — each subcommand lives in its own module, imported only when run.

A subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; it must
not import torch or MuJoCo at module level (``--help`` stays fast).
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand → (module, help)
COMMANDS: dict[str, tuple[str, str]] = {
    "render": ("continuous.envs.render_cli", "save the paper's Figure 2 (and optionally a video)"),
    "train": ("continuous.train_cli", "three-stage training of the hierarchical method"),
    "eval": (
        "continuous.eval_cli",
        "evaluate a trained run: task return, cost, entropy, z samples",
    ),
    "plot": ("continuous.plot_cli", "the paper's Figures 3 and 4 from run directories"),
    "sweep": ("continuous.sweep", "seeds × alpha (× config fields) in parallel"),
    "baseline": ("continuous.baselines", "flat TD3-Lagrangian and best-fixed-z baselines"),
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
    print(f"smorl continuous {name}: not implemented yet", file=sys.stderr)
    return 2
