"""Run every benchmark with its default arguments, one after another (``make bench``).

Each prints its own table of ratios against a baseline timed in the same run; see
``benchmarks/README.md`` for the numbers measured so far. Pass names to run a subset:
``python -m benchmarks.run_all lp meta``.
"""

from __future__ import annotations

import importlib
import sys
import time

BENCHMARKS = ("lp", "front", "interventions", "hv", "meta", "env", "td3", "lockstep", "mo_gym")


def main(argv: list[str] | None = None) -> int:
    names = list(argv if argv is not None else sys.argv[1:]) or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; choose from {list(BENCHMARKS)}", file=sys.stderr)
        return 2
    for name in names:
        print(f"\n=== benchmarks.bench_{name} ===", flush=True)
        t = time.perf_counter()
        importlib.import_module(f"benchmarks.bench_{name}").main([])
        print(f"(bench_{name}: {time.perf_counter() - t:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
