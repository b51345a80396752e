"""The ``offsetquad bench`` command: the side-by-side timings of :mod:`offsetquad.bench`
(offsetquad, the NumPy reference, MuJoCo, udaan). ``register(subparsers)`` adds it to the
``offsetquad`` parser."""

from __future__ import annotations

import argparse

from .cli import out_dir


def _run_bench(args: argparse.Namespace) -> int:
    from . import bench

    report = bench.run(quick=args.quick, out=args.out, progress=not args.quiet)
    print(report.table())
    print()
    print(report.targets_table())
    if args.out:
        print(f"\nreport: {args.out}/benchmarks.md, {args.out}/benchmarks.json"
              + "".join(f", {p}" for p in report.plots.values()))
    print(f"({report.runtime_s:.1f} s)")
    return 0


def register(subparsers) -> argparse.ArgumentParser:
    """Adds ``bench [--quick] [--out DIR] [--quiet]``."""
    p = subparsers.add_parser(
        "bench", help="time offsetquad side by side with the NumPy reference, MuJoCo and udaan",
        description="Runs the same work (one derivative, one open- and closed-loop step, a "
                    "paper run, the Fig. 5 sweep, batch stepping vs N, cost vs duration) "
                    "through offsetquad and its alternatives in this one process, interleaved "
                    "and repeated, and prints the medians and the ratios. MuJoCo and udaan "
                    "columns are skipped when they are not installed. For NumPy timings "
                    "free of OpenBLAS overrides run it as `env -u OPENBLAS_CORETYPE -u "
                    "OPENBLAS_L2_SIZE offsetquad bench`.")
    p.add_argument("--quick", action="store_true",
                   help="few rounds, N <= 100, 0.5 s runs (a few seconds; numbers only indicative)")
    p.add_argument("--out", default=None, metavar="DIR", type=out_dir,
                   help="also write benchmarks.md, benchmarks.json and the plots (PNG) into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run_bench)
    return p
