#!/usr/bin/env python3
"""Callgrind instruction counts of the hot calls, written to ``benches/results/profile.json``
(BENCHMARKS.md's "Where the time goes" tables are generated from it by ``docs/blocks.py``).

    python benches/profile.py            # builds examples/profile_count.rs (release), then
                                         # runs it under valgrind --tool=callgrind

Instructions, not times: callgrind counts the same on a loaded machine. The count per call is
``(total at 3N calls - total at N calls) / 2N``, so the driver's setup cancels out.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: (driver mode, what it is, a note)
CALLS = (
    ("flat_map_offset", "`flat_reference_at`, r1 (`flat_map_offset`)", "cheap steps on y, Newton where they contract slowly"),
    ("flat_map_zero_offset", "`flat_reference_at`, r = 0", "one pass of jets"),
    ("controller_paper", "C_O `compute` at an arbitrary time (flat map on the fly)", "flat map + Steps 1-5"),
    ("closed_loop_step_table", "closed-loop step with the table (`closed_loop_step_table`)", "table C_O + RK4 + projection"),
    ("step_taut", "`step_taut` (RK4 + projection)", "four taut derivatives"),
    # The parts of the closed-loop step (issue 15 item 4: where the time goes).
    ("controller_table", "table C_O `compute` alone", "Steps 1-5 on a tabulated reference"),
    ("taut_derivative", "one `taut_derivative`", "closed form, no solve"),
    ("rk4_taut", "`rk4_taut` (RK4 without projection)", "four derivatives and the stage sums"),
    ("project", "`TautState::project` of an RK4 result", "Newton-Schulz passes on R"),
    ("sim_step_sparse", "one step of `sim::run_into`, `record_every=1000`", "the closed-loop step and the loop's own work"),
    ("env_step", "one `EnvStepper::step` row", "C_O off the table, 10 RK4 substeps, tension, desired state"),
)
N = 2000


def total(exe: str, mode: str, n: int) -> int:
    """Instructions of one run of the driver (callgrind's 'Collected' line)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out", exe, mode, str(n)],
                             capture_output=True, text=True, check=True).stderr
    m = re.search(r"Collected\s*:\s*(\d+)", out)
    if not m:
        raise RuntimeError(f"no 'Collected' line in valgrind's output for {mode}:\n{out}")
    return int(m.group(1))


def main() -> int:
    subprocess.run(["cargo", "build", "--release", "--example", "profile_count"], cwd=ROOT, check=True)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    exe = os.path.join(target, "release", "examples", "profile_count")
    rows = []
    for mode, work, note in CALLS:
        per_call = (total(exe, mode, 3 * N) - total(exe, mode, N)) / (2 * N)
        rows.append({"work": work, "after": per_call, "note": note})
        print(f"{work}: {per_call:.0f} instructions per call", file=sys.stderr)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    out = {"command": "`python benches/profile.py` (valgrind --tool=callgrind on examples/profile_count.rs, "
                      "the release profile)",
           "date": datetime.date.today().isoformat(), "commit_note": f"commit {commit}",
           "provenance": f"Count per call = (total at {3 * N} calls - total at {N}) / {2 * N}.",
           "rows": rows, "parts": {}}
    with open(os.path.join(ROOT, "benches", "results", "profile.json"), "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
