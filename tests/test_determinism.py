"""Determinism (issue 8): the same inputs give bit-identical results across runs, thread
counts and batch sizes, and in a fresh interpreter."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import pytest

import offsetquad as oq


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def initial_states(n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    s0 = oq.paper_initial_state()
    out = np.tile(s0, (n, 1))
    out[:, 0:3] += rng.normal(scale=0.3, size=(n, 3))
    return out


def controllers(p, n):
    return [oq.OffsetController(p, oq.Circle(radius=3.0, frequency=0.3),
                                gains=oq.Gains(kq=12.0 + i)) for i in range(n)]


def test_simulate_many_is_bit_identical_across_thread_counts_and_runs():
    p = oq.Params.paper()
    x0 = initial_states(6)
    runs = [oq.simulate_many(p, controllers(p, 6), x0, duration=0.5, dt=1e-3, threads=t)
            for t in (1, 2, 3, None, 1)]
    ref = digest(runs[0].states, runs[0].thrust, runs[0].moment, runs[0].tension)
    for r in runs[1:]:
        assert digest(r.states, r.thrust, r.moment, r.tension) == ref
    # And each equals its single run.
    for i in (0, 5):
        one = oq.simulate(p, controllers(p, 6)[i], duration=0.5, dt=1e-3, initial_state=x0[i])
        assert np.array_equal(one.states, runs[0].states[i])
        assert np.array_equal(one.thrust, runs[0].thrust[i])


def test_hybrid_runs_are_bit_identical_across_thread_counts():
    p = oq.Params.paper()
    x0 = initial_states(4)
    a = oq.simulate_many(p, controllers(p, 4), x0, duration=0.5, dt=1e-3, threads=1, cable="hybrid")
    b = oq.simulate_many(p, controllers(p, 4), x0, duration=0.5, dt=1e-3, threads=2, cable="hybrid")
    assert digest(a.states, a.mode) == digest(b.states, b.mode)
    assert a.events == b.events


@pytest.mark.parametrize("threads", [1, 2, 4, None])
def test_batch_steps_are_bit_identical_for_any_thread_count_and_batch_size(threads):
    p = oq.Params.paper()
    n = 600                                    # above the parallel threshold, many chunks
    x0 = initial_states(n)
    f = 5.0 + 0.01 * np.arange(n)
    m = np.tile([1e-3, -2e-3, 0.0], (n, 1))
    b = oq.Batch(p, x0, threads=threads)
    for _ in range(50):
        b.step(f, m, 1e-3)
    # Reference: the functional single-system path, one row at a time.
    ref = np.empty_like(x0)
    for i in (0, 1, 63, 64, 257, n - 1):
        s = x0[i]
        for _ in range(50):
            s = oq.step(p, s, f[i], m[i], 1e-3)
        ref[i] = s
        assert np.array_equal(b.states[i], s)
    # Batch sizes: every prefix gives the same rows.
    for size in (1, 2, 255, 256, 257):
        x = x0[:size].copy()
        for _ in range(50):
            x = oq.step(p, x, f[:size], m[:size], 1e-3)
        assert np.array_equal(x, b.states[:size])


def test_results_are_identical_in_a_fresh_interpreter():
    code = (
        "import numpy as np, hashlib, offsetquad as oq\n"
        "p = oq.Params.paper()\n"
        "r = oq.simulate(p, oq.OffsetController(p, oq.Circle()), duration=0.5, dt=1e-3)\n"
        "print(hashlib.sha256(np.ascontiguousarray(r.states).tobytes()).hexdigest())\n"
    )
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env={"RAYON_NUM_THREADS": str(k), "PATH": ""}).stdout.strip()
            for k in (1, 2)}
    p = oq.Params.paper()
    here = oq.simulate(p, oq.OffsetController(p, oq.Circle()), duration=0.5, dt=1e-3)
    assert outs == {hashlib.sha256(np.ascontiguousarray(here.states).tobytes()).hexdigest()}
