"""``smorl continuous …`` — each subcommand lives in its own module, imported only when run.

A subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; it must
not import torch or MuJoCo at module level (``--help`` stays fast).
"""

from __future__ import annotations

import argparse

from smorl.cli import add_lazy_commands

#: subcommand → (module, help)
COMMANDS: dict[str, tuple[str, str]] = {
    "render": ("continuous.cli.render", "save the paper's Figure 2 (and optionally a video)"),
    "train": ("continuous.cli.train", "three-stage training of the hierarchical method"),
    "branch": ("continuous.cli.branch",
               "a new run from a run's stage boundary (one Stage 1 for several α, …)"),
    "eval": (
        "continuous.cli.eval",
        "evaluate a trained run: task return, cost, entropy, z samples",
    ),
    "select": ("continuous.cli.select",
               "choose the policy to deploy: best return with cost UCB ≤ b (Stage-3 snapshots)"),
    "front": ("continuous.cli.front",
              "non-dominated policies, hypervolume and expected utility of a fixed-z table"),
    "status": ("continuous.cli.status",
               "how a run is going or went: one block per stage, the selected policy"),
    "plot": ("continuous.cli.plot", "the paper's Figures 3 and 4 from run directories"),
    "sweep": ("continuous.cli.sweep", "seeds × alpha (× config fields) in parallel"),
    "baseline": ("continuous.cli.baseline", "flat TD3-Lagrangian and best-fixed-z baselines"),
    "zresponse": ("continuous.cli.zresponse",
                  "how a trained low level's cost and return move with each z weight"),
    "crosscheck": ("continuous.cli.crosscheck",
                   "the TD3 low level (LQR) and the meta-policy (tabular) vs exact answers"),
}


def add_commands(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    add_lazy_commands(parser, argv, COMMANDS, "continuous")
