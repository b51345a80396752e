#!/usr/bin/env python3
"""Side-by-side benchmark of offsetquad, the NumPy reference, MuJoCo and udaan.

The machinery is ``benches/sidebyside.py`` (next to this script; not in the wheel). The
table of BENCHMARKS.md comes from

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/compare.py --wait-idle 600 --out benches/results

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
    p.add_argument("--wait-idle", type=float, default=0.0, metavar="SECONDS",
                   help="first wait (at most SECONDS) until the 1-min load average is below "
                        "0.3, e.g. after the cargo bench run that precedes this one, and (when "
                        "examples/machine_probe.rs is built) until the two CPUs scale its work "
                        "(in registers, and the lane kernel on private data) by at least 1.9x: "
                        "a VM's vCPUs that the host is sharing are not idle cores, whatever the "
                        "load average inside says; the thread rows wait (at most SECONDS again) "
                        "for the same scaling just before they start")
    return p


#: The machine probe's 1 -> 2 thread scaling (of its work in registers and of the lane kernel
#: on private data, each) below which the two CPUs do not count as idle.
IDLE_SCALING = 1.9


def _scaling(probe: dict) -> float:
    """The lower of the probe's two compute scalings: the host can share the FP units (the
    register work drops) or only the caches (the lane kernel drops, the registers do not)."""
    return min(probe["fp"]["median"], probe.get("lanes", probe["fp"])["median"])


def wait_idle(limit_s: float, threshold: float = 0.3, poll_s: float = 5.0, say=print,
              probe=sidebyside.machine_probe) -> bool:
    """Waits until ``os.getloadavg()[0] < threshold`` and the machine probe's scaling
    (``probe()``, :func:`_scaling`; None: not built, not checked) is at least :data:`IDLE_SCALING`, or
    ``limit_s`` has passed; True if idle."""
    import time

    t0 = time.monotonic()
    probed = False  # the probe passed: then only the load (which the probe itself raised)
    while True:
        load = os.getloadavg()[0]
        probe_now = probe() if load < threshold and not probed else None
        scaling = None if probe_now is None else _scaling(probe_now)
        probed = probed or (load < threshold and (scaling is None or scaling >= IDLE_SCALING))
        if probed and os.getloadavg()[0] < threshold:
            return True
        if time.monotonic() - t0 >= limit_s:
            say(f"still not idle after {limit_s:g} s (load {load:.2f}, scaling "
                f"{'-' if scaling is None else f'{scaling:.2f}'}); running anyway")
            return False
        say(f"the two CPUs scale the probe's work by {scaling:.2f}x < {IDLE_SCALING:g}x "
            f"(the host is sharing them), waiting" if scaling is not None and not probed else
            f"load {os.getloadavg()[0]:.2f} >= {threshold:g}, waiting")
        time.sleep(poll_s)


def wait_scaling(limit_s: float, say=print, probe=sidebyside.machine_probe, poll_s: float = 5.0):
    """Waits until the machine probe's scaling (:func:`_scaling`) is at least
    :data:`IDLE_SCALING` or ``limit_s`` has passed, and returns the last probe (None when the
    probe is not built). For the middle of a run, where the load average counts the run itself:
    the thread rows start when the two CPUs scale as idle ones, as each criterion group does."""
    import time

    t0, got = time.monotonic(), probe()
    while got is not None and _scaling(got) < IDLE_SCALING:
        what = f"the two CPUs scale the probe's work by {_scaling(got):.2f}x < {IDLE_SCALING:g}x"
        if time.monotonic() - t0 >= limit_s:
            say(f"{what} after {limit_s:g} s; running the thread rows anyway")
            break
        say(f"{what} (the host is sharing them), waiting before the thread rows")
        time.sleep(poll_s)
        got = probe()
    return got


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    say = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    gate = None
    if args.wait_idle > 0:
        wait_idle(args.wait_idle, say=say)
        gate = lambda: wait_scaling(args.wait_idle, say=say)  # noqa: E731
    report = sidebyside.run(quick=args.quick, out=args.out, progress=not args.quiet, gate=gate)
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
