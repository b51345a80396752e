"""The team that parallel batches run on from Python (issue 15 goal 6, ``parallel::team``):
calls from several Python threads at once, and rows that call back into Python from the
team's helper threads, give the bits of one thread and never hang."""

from __future__ import annotations

import threading

import numpy as np
from conftest import PyPaperCircle

import offsetquad as oq


def _states(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    x = np.tile(oq.paper_initial_state(), (n, 1))
    x[:, 0:3] += rng.normal(scale=0.3, size=(n, 3))
    return x


def _in_threads(jobs) -> list:
    """Runs the callables at once, each on its own Python thread; their results (or errors)."""
    out = [None] * len(jobs)

    def run(i):
        try:
            out[i] = jobs[i]()
        except BaseException as e:                   # reported below, not lost in the thread
            out[i] = e

    ts = [threading.Thread(target=run, args=(i,)) for i in range(len(jobs))]
    for t in ts:
        t.start()
    for t in ts:
        t.join(timeout=120)
        assert not t.is_alive(), "a call hung"
    for r in out:
        if isinstance(r, BaseException):
            raise r
    return out


def test_batch_steps_from_several_python_threads_equal_one_thread():
    p, n, steps = oq.Params.paper(), 700, 30
    x0 = _states(n)
    f, m = 5.0 + 0.01 * np.arange(n), np.array([1e-3, -2e-3, 0.0])
    ref = oq.Batch(p, x0, threads=1)
    for _ in range(steps):
        ref.step(f, m, 1e-3)

    def job(threads):
        def go():
            b = oq.Batch(p, x0, threads=threads)
            for _ in range(steps):
                b.step(f, m, 1e-3)
            return b.states.copy()
        return go

    for got in _in_threads([job(k) for k in (2, 3, None, 2, 8, None)]):
        assert np.array_equal(got, ref.states)



def test_rows_calling_python_from_the_helpers_equal_one_thread_from_several_threads():
    p, n = oq.Params.paper(), 300
    x = _states(n)
    ctrl = oq.OffsetController(p, PyPaperCircle())
    t = np.linspace(0.0, 0.5, n)

    def job(threads=2):
        batch = oq.ControllerBatch(ctrl, n, threads=threads)
        return [batch.compute(t, x, dt=1e-3) for _ in range(3)][-1]   # the memory carries over

    want = job(1)

    for got in _in_threads([job, job, job]):
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
