"""The ``offsetquad sweep`` command: a sweep description run on Dask (see
:mod:`offsetquad.sweep`). ``register(subparsers)`` adds it to the ``offsetquad`` parser."""

from __future__ import annotations

import argparse
import sys

from .cli import bounded, out_dir


def sweep_max_runs() -> int:
    from .sweep import MAX_RUNS

    return MAX_RUNS


#: The modules that ``offsetquad sweep`` needs beyond the base install (the ``[sweep]`` extra).
SWEEP_MODULES = ("dask.distributed", "pyarrow", "pandas")


def missing_modules() -> list:
    """The modules of :data:`SWEEP_MODULES` that do not import here."""
    import importlib

    missing = []
    for name in SWEEP_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def _run_sweep(args: argparse.Namespace) -> int:
    missing = missing_modules()
    if missing:
        print(f"offsetquad sweep: needs {', '.join(missing)} (not installed): "
              "pip install 'offsetquad[sweep]'", file=sys.stderr)
        return 2
    from . import sweep

    try:
        spec = sweep.load_spec(args.spec)
        runs = sweep.expand(spec)
        if spec.plots and not args.no_plots:
            sweep.check_plots(spec, runs, out=args.out)
    except (OSError, ValueError, TypeError, MemoryError) as exc:   # SpecError, ScenarioError
        print(f"offsetquad sweep: {exc}", file=sys.stderr)
        return 2
    if args.scheduler and args.workers:
        print("offsetquad sweep: --workers sizes the local cluster; it cannot be combined "
              "with --scheduler", file=sys.stderr)
        return 2
    from .files import make_out_dir

    why = make_out_dir(args.out)
    if why:
        print(f"offsetquad sweep: --out: {why}", file=sys.stderr)
        return 2
    try:
        report = sweep.run(spec, client=args.scheduler, out=args.out, workers=args.workers,
                           chunk_size=args.chunk_size, progress=not args.quiet)
    except sweep.SweepLocked as exc:
        print(f"offsetquad sweep: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted; every finished chunk is in {args.out}: run the same command "
              "again to resume", file=sys.stderr)
        return 130
    print(report.summary())
    if report.complete and spec.plots and not args.no_plots:
        for path in sweep.plot_spec(spec, args.out):
            print(f"figure: {path}")
    return 0 if report.complete else 1


def register(subparsers) -> argparse.ArgumentParser:
    """Adds ``sweep SPEC.toml [--scheduler ADDRESS] [--workers N] --out DIR [--quiet]``."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter/robustness sweep on Dask",
        description="Expands the sweep SPEC.toml into closed-loop runs, runs the ones not "
                    "yet in --out on a Dask cluster (a LocalCluster unless --scheduler is "
                    "given) and writes one Parquet file per finished chunk into --out. "
                    "Rerunning resumes. Exit status 1 when runs are still missing.")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep description")
    p.add_argument("--out", required=True, metavar="DIR", type=out_dir,
                   help="the results directory (a Parquet dataset; figures in DIR/_plots)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: start a "
                        "LocalCluster)")
    p.add_argument("--workers", type=bounded(int, 1, 4096), metavar="N", default=None,
                   help="worker processes of the LocalCluster (default: one per core)")
    p.add_argument("--chunk-size", type=bounded(int, 1, sweep_max_runs()), metavar="N", default=None,
                   help="runs per Dask task (default: the spec's, else about 2 s of work)")
    p.add_argument("--no-plots", action="store_true", help="skip the spec's [[plot]] figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_sweep)
    return p
