"""The ``smorl`` command: ``smorl tabular …``, ``smorl continuous …``, ``smorl checks``.

Each command group lives in its own package (``tabular.cli``, ``continuous.cli``,
``proofs_checks.cli``) and exposes ``add_commands(parser, argv)`` (``argv``: the words
after the group name). Groups are imported lazily, so ``smorl tabular`` never imports
torch or MuJoCo. Every command handler returns an exit code;
:class:`smorl.errors.InputError` becomes one line on stderr and exit 2 (docs/formats.md),
and an argparse usage error is exit 2 as well.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from smorl.errors import EXIT_BAD_INPUT, InputError

#: group name → (module with add_commands, one-line help)
GROUPS: dict[str, tuple[str, str]] = {
    "tabular": ("tabular.cli", "exact solvers and learners on tabular CMDPs"),
    "continuous": ("continuous.cli", "the MuJoCo corridor: env, training, evaluation, plots"),
    "checks": ("proofs_checks.cli", "check the paper's claims numerically"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: argument error: {message}\n")


def add_lazy_commands(
    parser: argparse.ArgumentParser,
    argv: Sequence[str],
    commands: dict[str, tuple[str, str]],
    group: str,
) -> None:
    """Sub-commands of ``smorl GROUP``: ``commands`` maps name → (module, help).

    Only the module of the chosen command (``argv[0]``) is imported; it exposes
    ``add_arguments(parser)`` and ``run(args) -> int`` and keeps heavy imports (torch,
    MuJoCo) inside ``run``, so ``--help`` stays fast.
    """
    sub = parser.add_subparsers(dest="command", metavar="{" + ",".join(commands) + "}",
                                parser_class=type(parser))
    chosen = argv[0] if argv and argv[0] in commands else None
    for name, (module, help_) in commands.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name != chosen:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            p.set_defaults(handler=lambda _a, n=name: _missing(group, n))
            continue
        mod.add_arguments(p)
        p.set_defaults(handler=mod.run)


def _missing(group: str, name: str) -> int:
    print(f"smorl {group} {name}: not available in this installation", file=sys.stderr)
    return EXIT_BAD_INPUT


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="smorl", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(
        dest="group", metavar="{" + ",".join(GROUPS) + "}", parser_class=_Parser
    )
    wanted = argv[0] if argv and argv[0] in GROUPS else None
    for name, (module, help_) in GROUPS.items():
        if wanted is not None and name != wanted:
            sub.add_parser(name, help=help_)
            continue
        if wanted is None:
            sub.add_parser(name, help=help_)
            continue
        mod = importlib.import_module(module)
        mod.add_commands(sub.add_parser(name, help=help_, description=help_), list(argv[1:]))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT if not argv or argv[0] not in ("-h", "--help") else 0
    try:
        return int(handler(args) or 0)
    except InputError as exc:
        print(f"smorl: error: {exc.line()}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `smorl ... | head`: the reader left; not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("smorl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
