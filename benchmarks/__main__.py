"""python -m benchmarks <name> [options]: run a benchmark, write benchmarks/results/<name>.*"""

from __future__ import annotations

import importlib
import sys

BENCHMARKS = {
    "executor": "benchmarks.executor",
    "segment": "benchmarks.segment",
    "grasp": "benchmarks.grasp",
    "complete": "benchmarks.complete",
    "pick": "benchmarks.pick",
    "load": "benchmarks.load",
    "diversity": "benchmarks.diversity",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHMARKS:
        print(f"usage: python -m benchmarks {{{','.join(BENCHMARKS)}}} [options]")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(BENCHMARKS[argv[0]])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
