"""Two installs of offsetquad side by side: the cost of a change, as ratios measured in one run.

    python benches/before_after.py --old PYTHON_WITH_OLD_INSTALL --new PYTHON_WITH_NEW_INSTALL

Each interpreter must import the offsetquad build to compare (for example the system Python
with a wheel of the previous release, and a venv with this tree installed by ``maturin
develop --release``). The workloads alternate between the two, round after round, so both see
the same machine load; the table gives the median of each and the ratio new / old. Only calls
that exist in both versions are timed (``compute(t, s)`` without ``dt``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import textwrap

WORKLOAD = textwrap.dedent("""
    import json, time, numpy as np, offsetquad as oq
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle())
    e = oq.OffsetController(p, oq.Circle(), gains=oq.Gains.exact(), variant="exact")
    s = oq.paper_initial_state()
    out = {}
    def best(f, n):
        ts = []
        for _ in range(n):
            t0 = time.perf_counter(); f(); ts.append(time.perf_counter() - t0)
        return min(ts)
    oq.simulate(p, c, duration=1.0)
    out["simulate 40 s, C_O paper (table built once)"] = best(lambda: oq.simulate(p, c), 3)
    out["simulate 40 s, C_O exact (table built once)"] = best(lambda: oq.simulate(p, e), 3)
    out["simulate 10 s, hybrid cable"] = best(lambda: oq.simulate(p, c, duration=10.0, cable="hybrid"), 3)
    ts = np.linspace(0.0, 1.0, 2000)
    def calls():
        for t in ts:
            c.compute(float(t), s)
    out["2000 compute() calls from Python"] = best(calls, 3)
    b = oq.Batch(p, np.stack([oq.hover_state(p)] * 10000))
    f0, m0 = p.hover_input()
    out["Batch.step, N = 10 000"] = best(lambda: b.step(f0, m0, 1e-3), 20)
    print(json.dumps(out))
""")


def run(python: str) -> dict:
    res = subprocess.run([python, "-c", WORKLOAD], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="Python interpreter that imports the old build")
    ap.add_argument("--new", required=True, help="Python interpreter that imports the new build")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    old, new = [], []
    for _ in range(args.rounds):
        old.append(run(args.old))
        new.append(run(args.new))
    print("| workload | old [ms] | new [ms] | new / old |")
    print("|---|---|---|---|")
    for key in old[0]:
        a = statistics.median(r[key] for r in old) * 1e3
        b = statistics.median(r[key] for r in new) * 1e3
        print(f"| {key} | {a:.3g} | {b:.3g} | {b / a:.3f} |")


if __name__ == "__main__":
    main()
