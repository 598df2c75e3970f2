"""``smorl continuous status RUN`` — one block per stage for a run in progress or finished.

The same block ``train`` prints and writes to ``RUN/summary.json`` when it ends
(:mod:`continuous.summary`): steps, wall time, steps/s, return and cost of the last log
rows with intervals, λ and the meta-policy's entropy, the selected policy, the files.
``--json OUT`` also writes the record.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="RUN", help="run directory (from smorl continuous train)")
    parser.add_argument("--json", metavar="OUT", help="also write the record as JSON")


def run(args: argparse.Namespace) -> int:
    from continuous.summary import format_summary, status

    rec = status(args.dir)
    print(format_summary(rec))
    if args.json:
        from smorl.io import write_json

        write_json(args.json, rec)
    return 0
