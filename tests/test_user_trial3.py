"""Findings of the third user trial that are fixed: each test fails
on main 1d166f1."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import R1

import offsetquad as oq
from offsetquad import reference as ref

# --- M4: the NumPy flat map is an oracle: a last iterate that is not a solution must not
# pass for the reference ---------------------------------------------------------------------

# (trajectory's derivatives, t) where the plain fixed-point iteration on jets oscillates
# instead of contracting (fast references for the r1 offset); found by scanning t = 0..3 s.
NOT_CONVERGING = {
    "circle 3 m 1.2 Hz": (lambda t: ref.circle(t, 3.0, 1.2), 0.0),
    "circle 0.5 m 2 Hz": (lambda t: ref.circle(t, 0.5, 2.0), 0.5),
    "Lissajous 0.7/2.1/3.5 Hz": (oq.Lissajous(amplitude=[1.0, 0.8, 0.3], frequency=[0.7, 2.1, 3.5]).derivatives, 0.2),
    "MinSnap square corners": (oq.MinSnap([[0, 0, 1], [2, 0, 1], [2, 2, 1], [0, 2, 1], [0, 0, 1.2]],
                                          [0, 0.8, 1.6, 2.4, 3.2]).derivatives, 0.7),
}


@pytest.mark.parametrize("name", sorted(NOT_CONVERGING))
def test_the_numpy_flat_map_refuses_an_iteration_that_did_not_converge(name):
    derivs, t = NOT_CONVERGING[name]
    p = oq.Params(offset=R1).to_dict()
    with pytest.raises(ValueError, match="did not converge in 50 passes"):
        ref.flat_reference(p, derivs(t))
    # Independent of the message: 500 passes do not settle it either (the last change stays
    # far above the tolerance), so the 50-pass iterate was not a solution.
    with pytest.raises(ValueError, match="did not converge in 500 passes"):
        ref.flat_reference(p, derivs(t), max_passes=500)


def test_the_numpy_flat_map_still_converges_on_the_paper_circle():
    """Where it converges (the paper's circle, 7-10 passes) it returns as before: a fixed
    point, which one more pass keeps (the same map from its own output)."""
    p = oq.Params(offset=R1).to_dict()
    for t in (0.0, 0.77, 2.9):
        d = ref.flat_reference(p, ref.circle(t, 3.0, 0.3))
        assert d["passes"] < 50
        more = ref.flat_reference(p, ref.circle(t, 3.0, 0.3), max_passes=d["passes"] + 5)
        assert np.array_equal(more["R_d"], d["R_d"]) and more["passes"] == d["passes"]
        assert math.isfinite(d["thrust_d"])


# --- B1: a pickle's memory is refused unless finite (it was taken, and the next compute
# blamed the reference: "controller wrench N must be nonzero and finite") --------------------

NAN, INF = float("nan"), float("inf")
ZERO_ERRORS = [[0.0] * 3] * 6
BAD_MEMORIES = {
    "W2c NaN": (([NAN, 0.0, 0.0], None, ZERO_ERRORS), r"\[0\] \(W2c\)"),
    "held thrust NaN": ((None, (NAN, [0.0, 0.0, 0.0]), ZERO_ERRORS), r"\[1\] \(the held thrust and moment\)"),
    "held moment inf": ((None, (5.0, [0.0, INF, 0.0]), ZERO_ERRORS), r"\[1\] \(the held thrust and moment\)"),
    "errors NaN": ((None, None, [[0.0] * 3] * 5 + [[0.0, 0.0, NAN]]), r"\[2\] \(the tracking errors\)"),
}


def _controller():
    return oq.OffsetController(oq.Params.paper(), oq.Circle(), hold_compensation=True)


@pytest.mark.parametrize("kind", sorted(BAD_MEMORIES))
@pytest.mark.parametrize("target", ["controller", "batch"])
def test_a_pickles_memory_must_be_finite(kind, target):
    bad, where = BAD_MEMORIES[kind]
    s = oq.paper_initial_state()
    if target == "controller":
        c = _controller()
        before = c.__reduce__()[2]
        with pytest.raises(ValueError, match=r"^state" + where + ".* finite.*got \\[.*(NaN|inf)"):
            c.__setstate__(bad)
        assert c.__reduce__()[2] == before
        # the controller still computes what a fresh one does
        assert c.compute(0.0, s, dt=1e-3)[0] == _controller().compute(0.0, s, dt=1e-3)[0]
    else:
        b = oq.ControllerBatch(_controller(), 3)
        before = b.__reduce__()[2]
        good = before[0]
        with pytest.raises(ValueError, match=r"^state\[2\]" + where):
            b.__setstate__([good, good, bad])
        assert b.__reduce__()[2] == before          # nothing changed, row 0 and 1 included


def test_a_finite_pickle_still_round_trips():
    """A memory after a few computes (W2c, the held input and the errors all set) comes back
    bit for bit through pickle, and the copy computes the same next input."""
    import pickle
    c = _controller()
    s = oq.paper_initial_state()
    for k in range(3):
        c.compute(k * 1e-3, s, dt=1e-3)
    c2 = pickle.loads(pickle.dumps(c))
    assert c2.__reduce__()[2] == c.__reduce__()[2]
    f1, m1 = c.compute(3e-3, s, dt=1e-3)
    f2, m2 = c2.compute(3e-3, s, dt=1e-3)
    assert f1 == f2 and np.array_equal(m1, m2)
