#!/usr/bin/env python3
"""Thread scaling 1 -> 2 threads (issue 15 goal 6), the rows as the goal states them, for an
idle 2-core machine (on a loaded one the ratios mean nothing):

    python benches/scaling.py            # ~1 min; needs the extension built (maturin develop --release)
    python benches/scaling.py --no-probe # only the Python rows

Prints, each measured interleaved in this one process (median over rounds, and the best):
``Batch.step`` from Python at N = 1000 (the Python row of the goal) and at N = 10 000 (goal 1's
system-steps per second on 2 threads, and with ``threads=None``), ``simulate_many``
at N = 1000, 0.25 s, ``record_every=1000`` and the default recording; then, unless
``--no-probe``, ``examples/scaling_probe.rs``, which separates the causes: the machine's own
scaling of the same work on plain OS threads (lane kernel vs one system at a time), the pool
called from inside (criterion's rows) vs from outside (Python's calls), the per-call hand-off
to the pool and to the team that Python's calls now run on (``parallel::team``), the batch's
tasks vs two static halves, the memory layout (alternating chunks of one batch vs private
halves), ``Batch.step``'s native call on 1 and 2 threads, on the team and on the pool.
Timings only: nothing is written.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

import numpy as np

import offsetquad as oq

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def interleaved(cases, rounds: int = 21, min_s: float = 0.05):
    """{name: (median, best)} seconds per call, the cases alternating round by round."""
    times = {k: [] for k in cases}
    for _ in range(rounds):
        for k, f in cases.items():
            n, t0 = 0, time.perf_counter()
            while True:
                f()
                n += 1
                t = time.perf_counter() - t0
                if t >= min_s:
                    break
            times[k].append(t / n)
    return {k: (statistics.median(v), min(v)) for k, v in times.items()}


def states(n: int) -> np.ndarray:
    x = np.tile(oq.paper_initial_state(), (n, 1))
    a = 1e-4 * np.arange(n)
    c, s = np.cos(a), np.sin(a)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    x[:, 12:21] = (rz @ x[:, 12:21].reshape(n, 3, 3)).reshape(n, 9)
    x[:, 6:9] = np.einsum("nij,j->ni", rz, x[0, 6:9])
    return x


def report(title: str, res) -> None:
    (m1, b1), (m2, b2) = res["threads=1"], res["threads=2"]
    print(f"{title}: {m1 * 1e6:.1f} -> {m2 * 1e6:.1f} us, x{m1 / m2:.2f} (best x{b1 / b2:.2f}); goal >= 1.8",
          flush=True)


def main(argv) -> int:
    p, n = oq.Params(), 1000
    x = states(n)
    f, m = np.full(n, (p.quad_mass + p.load_mass) * p.gravity), np.zeros(3)
    b = {k: oq.Batch(p, x, threads=k) for k in (1, 2)}
    report("Batch.step N = 1000", interleaved({f"threads={k}": (lambda k=k: b[k].step(f, m, 1e-6)) for k in (1, 2)}))
    # Goal 1: system-steps per second at N = 10 000 on 2 threads (and threads=None, every core).
    n10 = 10 * n
    x10, f10 = states(n10), np.full(n10, (p.quad_mass + p.load_mass) * p.gravity)
    b10 = {k: oq.Batch(p, x10, threads=k) for k in (1, 2, None)}
    res = interleaved({f"threads={k}": (lambda k=k: b10[k].step(f10, m, 1e-6)) for k in (1, 2, None)}, rounds=11)
    report("Batch.step N = 10000", res)
    print(f"Batch.step N = 10000: {n10 / res['threads=2'][0]:.3g} system-steps/s on 2 threads, "
          f"{n10 / res['threads=None'][0]:.3g} with threads=None; goal >= 1e7", flush=True)
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    x0 = np.tile(oq.paper_initial_state(), (n, 1))
    for every in (1000, 1):
        res = interleaved({f"threads={k}": (lambda k=k: oq.simulate_many(p, c, x0, 0.25, 1e-3, threads=k,
                                                                          record_every=every, warn=False))
                           for k in (1, 2)}, rounds=7, min_s=0.0)
        report(f"simulate_many N = 1000 x 0.25 s, record_every={every}", res)
    if "--no-probe" not in argv:
        subprocess.run(["cargo", "run", "--quiet", "--release", "--example", "scaling_probe"], cwd=ROOT, check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
