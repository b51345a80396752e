#!/usr/bin/env python3
"""Side-by-side benchmark of offsetquad, the NumPy reference, MuJoCo and udaan.

The machinery is ``benches/sidebyside.py`` (next to this script; not in the wheel). The
table of BENCHMARKS.md comes from

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/compare.py --out benches/results

(the `env -u` only keeps OpenBLAS overrides of the environment out of the NumPy timings).
Install the alternatives with ``pip install ".[bench]"``; missing ones are skipped.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import sidebyside  # noqa: E402  (next to this script)

from offsetquad.cli import out_dir  # noqa: E402


def parser() -> argparse.ArgumentParser:
    """``compare.py [--quick] [--out DIR] [--quiet]``."""
    p = argparse.ArgumentParser(
        prog="compare.py", description=__doc__.split("\n\n")[0],
        epilog="Runs the same work (one derivative, one open- and closed-loop step, a paper run, "
               "the Fig. 5 sweep, batch stepping vs N, cost vs duration) through offsetquad and "
               "its alternatives in this one process, interleaved and repeated, and prints the "
               "medians and the ratios.")
    p.add_argument("--quick", action="store_true",
                   help="few rounds, N <= 100, 0.5 s runs (a few seconds; numbers only indicative)")
    p.add_argument("--out", default=None, metavar="DIR", type=out_dir,
                   help="also write benchmarks.md, benchmarks.json and the plots (PNG) into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    report = sidebyside.run(quick=args.quick, out=args.out, progress=not args.quiet)
    print(report.table())
    print()
    print(report.targets_table())
    if args.out:
        print(f"\nreport: {args.out}/benchmarks.md, {args.out}/benchmarks.json"
              + "".join(f", {p}" for p in report.plots.values()))
    print(f"({report.runtime_s:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
