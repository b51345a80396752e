"""Ctrl-C reaches every long native loop: each case starts a computation that would run for
minutes in a child process, sends it SIGINT, and checks that it stops with KeyboardInterrupt
promptly and keeps what the API keeps (a partial result, or an unchanged batch).

The class: every native loop whose length the user chooses. Found with
``grep -n "detach\\|par_iter\\|for k in 0..=n" rust/python/src/*.rs rust/src/*.rs``: closed-loop
runs (native and Python controllers, Python trajectories), simulate_many, the feed-forward
table build, Batch.step, the batch derivative/step/tension functions and the stability analysis
(`floquet`, `closed_loop_eigenvalues`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

PRELUDE = """
import os, signal, sys, time, numpy as np, offsetquad as oq
# Python's own SIGINT handler, whatever the test runner inherited (a shell's background job
# starts with SIGINT ignored, and Python then installs no KeyboardInterrupt handler).
signal.signal(signal.SIGINT, signal.default_int_handler)
p = oq.Params.paper()
c = oq.OffsetController(p, oq.Circle())
def go():
    print("go", flush=True)
def caught():
    # CLOCK_MONOTONIC is the parent's clock too; os.times() is this process's CPU time in the
    # same accounting as /proc/<pid>/stat, which the parent reads when it sends the signal.
    t = os.times()
    print("caught", time.monotonic(), t.user + t.system, flush=True)
"""

CASES = {
    "simulate, native controller": """
go()
try:
    oq.simulate(p, c, duration=2e4, record_every=1000)
except oq.SimulationInterrupted as e:
    assert isinstance(e, KeyboardInterrupt)
    assert len(e.result.t) > 0 and e.result.t[-1] == e.time, (len(e.result.t), e.time)
    caught()
""",
    "simulate, Python controller": """
f0, m0 = p.hover_input()
def ctrl(t, s):
    return f0, m0
go()
try:
    oq.simulate(p, ctrl, duration=2e4, initial_state=oq.hover_state(p), record_every=1000)
except oq.SimulationInterrupted as e:
    assert len(e.result.t) > 0
    caught()
""",
    "simulate, Python trajectory": """
circle = oq.Circle()
cp = oq.OffsetController(p, lambda t: circle.derivatives(t))
go()
try:
    oq.simulate(p, cp, duration=2e4, record_every=1000)
except oq.SimulationInterrupted as e:
    caught()
""",
    "simulate, feed-forward table build": """
go()
try:
    oq.simulate(p, c, duration=3900.0, record_every=100000)
except oq.SimulationInterrupted as e:
    caught()
""",
    "simulate_many": """
go()
try:
    oq.simulate_many(p, c, np.stack([oq.paper_initial_state()] * 4), duration=1e4, record_every=10000)
except oq.SimulationInterrupted as e:
    assert isinstance(e.result, oq.ManyResult) and e.result.diverged.all()
    caught()
""",
    "simulate_many, 64 systems sharing one table": """
go()
try:
    oq.simulate_many(p, c, np.stack([oq.paper_initial_state()] * 64), duration=500.0, record_every=1000)
except oq.SimulationInterrupted as e:
    caught()
""",
    "Batch.step": """
n = 2_000_000
b = oq.Batch(p, np.stack([oq.hover_state(p)] * n))
go()
try:
    for _ in range(1000):
        b.step(5.0, np.zeros(3), 1e-3)
except KeyboardInterrupt:
    s = b.states
    assert (s == s[0]).all(), "a partly stepped batch"
    caught()
""",
    "floquet (a 20 s period at 1 ms: many seconds of Jacobians)": """
slow = oq.OffsetController(p, oq.Circle(frequency=0.05))
go()
try:
    oq.floquet(p, slow, 1e-3)
except KeyboardInterrupt:
    caught()
""",
    "step on a big batch": """
s = np.stack([oq.hover_state(p)] * 2_000_000)
go()
try:
    for _ in range(1000):
        oq.step(p, s, 5.0, np.zeros(3), 1e-3)
except KeyboardInterrupt:
    caught()
""",
}


@pytest.mark.parametrize("case", list(CASES))
def test_ctrl_c_stops_the_loop_promptly_and_keeps_the_partial_result(case):
    code = textwrap.dedent(PRELUDE) + textwrap.dedent(CASES[case])
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert child.stdout.readline().strip() == "go", child.stderr.read()
        time.sleep(0.5)                                   # well inside the computation
        sent, cpu_sent = time.monotonic(), cpu_seconds(child.pid)
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0 and "caught" in out, f"{case}: rc {child.returncode}\n{out}\n{err}"
    # From the signal to the handler in the child (not the child's exit, which frees big arrays).
    fields = out.split("caught", 1)[1].split()
    latency, cpu = float(fields[0]) - sent, float(fields[1]) - cpu_sent
    # Promised: within ~0.1 s of work for the loops (signals polled every 20 ms, loops poll
    # every 4096 steps); the feed-forward table build polls per chunk of flat maps and was seen
    # to take 0.6 s on 2 threads. The bound is on the CPU time the child spent between the
    # signal and its handler (all its threads), not on wall-clock time: on a loaded machine the
    # child may wait seconds for a core without doing any work. 2 s of CPU per core is the old
    # 2 s wall bound on an idle machine, and still far below the minutes of work the
    # computation would otherwise take.
    assert cpu < 2.0 * (os.cpu_count() or 1), f"{case}: {cpu:.2f} s of CPU from SIGINT to the handler (wall {latency:.2f} s)"


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, from /proc/<pid>/stat (fields 14, 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
