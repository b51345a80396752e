#!/usr/bin/env python3
"""Side-by-side benchmark of offsetquad, the NumPy reference, MuJoCo and udaan.

A thin wrapper around :mod:`offsetquad.bench` (also ``offsetquad bench``). The table of
BENCHMARKS.md comes from

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/compare.py --out benches/results

(the `env -u` only keeps OpenBLAS overrides of the environment out of the NumPy timings).
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    from offsetquad import cli_bench

    parser = argparse.ArgumentParser(prog="compare.py", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command")
    cli_bench.register(sub)
    args = parser.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
