#!/usr/bin/env python3
"""Callgrind instruction counts per call of the hot Python entry points (the binding's cost).

    python benches/binding_count.py              # every call below, one line each
    python benches/binding_count.py step total_mass

Each call runs in a Python loop of N and of 3N calls under ``valgrind --tool=callgrind``; the
count per call is ``(total at 3N - total at N) / 2N``, so the interpreter's start, NumPy's
import and the setup cancel out, and the loop's own work (a ``for`` iteration, the attribute
look-up, the call) stays in: it is what a user's loop pays. Instructions, not times: the count
is the same on a loaded machine. Measures the installed build (build it with the release
profile, not the fast flags, for numbers to compare with).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile

#: name -> (setup, the call); the setup defines `p` (the paper's Params), `s` a (24,) state.
SETUP = """
import warnings
warnings.simplefilter("ignore")
import numpy as np
import offsetquad as oq
p = oq.Params()
s = oq.paper_initial_state()
m = np.zeros(3)
"""
CALLS = {
    "co_compute": ("c = oq.OffsetController(p, oq.Circle())", "c.compute(0.37, s)"),
    "cz_compute": ("c = oq.ZeroOffsetController(p, oq.Circle())", "c.compute(0.37, s)"),
    # simulate runs the controller in place and keeps its table of the run's grid
    "co_compute_table": ("c = oq.OffsetController(p, oq.Circle()); oq.simulate(p, c, 1.0, 0.01)",
                         "c.compute(0.5, s)"),
    "step": ("", "oq.step(p, s, 20.0, m, 0.001)"),
    "derivative": ("", "oq.derivative(p, s, 20.0, m)"),
    "batch_step_1": ("b = oq.Batch(p, s[None, :])", "b.step(20.0, m, 0.001)"),
    "controller_batch_1": ("cb = oq.ControllerBatch(oq.OffsetController(p, oq.Circle()), 1); ss = s[None, :]",
                           "cb.compute(0.37, ss)"),
    "total_mass": ("", "p.total_mass"),  # a property: the bare getter
    "empty_loop": ("", "pass"),
}
N = 20000


def total(name: str, n: int) -> int:
    """Instructions of one Python run of `n` calls (callgrind's 'Collected' line)."""
    setup, call = CALLS[name]
    code = f"{SETUP}\n{setup}\nfor _ in range({n}):\n    {call}\n"
    # A fixed hash seed: with a random one, the start-up's count moves by millions between
    # the two runs (dict and set layouts), which is over a hundred instructions per call.
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out",
                              sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stderr
    m = re.search(r"Collected\s*:\s*(\d+)", out)
    if not m:
        raise RuntimeError(f"no 'Collected' line in valgrind's output for {name}:\n{out}")
    return int(m.group(1))


def main(names: list[str]) -> int:
    for name in names or list(CALLS):
        per_call = (total(name, 3 * N) - total(name, N)) / (2 * N)
        print(f"{name}: {per_call:.0f} instructions per call", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
