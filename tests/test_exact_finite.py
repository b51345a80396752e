"""The exact controller on a finite (rest-to-rest) reference, issue 17 item 3: a Python
trajectory with a ``rest_interval`` (or ``duration``) attribute is solved as a two-point
boundary-value problem; started on the reference, the closed loop tracks to O(dt²)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import offsetquad as oq

R1 = (0.05, 0.05, -0.05)
POINTS = np.array([[0.0, 0.0, 1.0], [1.2, 0.4, 1.3], [1.6, -0.7, 1.0], [0.6, -1.4, 1.4]])
STARTS, LEG = (0.0, 2.0, 4.0), 4.0

# S(u) = sum_i A_i u^(8+i): the degree-15 smoothstep, S' = 51480 u^7 (1 - u)^7.
_A = [51480.0 * math.comb(7, i) * (-1) ** i / (8 + i) for i in range(8)]


def smoothstep(u: float) -> np.ndarray:
    """S and its derivatives of order 0-6 in u (S(u) = 1 - S(1 - u) above 1/2)."""
    out = np.zeros(7)
    if u <= 0.0:
        return out
    if u >= 1.0:
        out[0] = 1.0
        return out
    if u > 0.5:
        s = smoothstep(1.0 - u)
        return np.array([1.0 - s[0]] + [s[k] if k % 2 else -s[k] for k in range(1, 7)])
    for i, a in enumerate(_A):
        e, c = 8 + i, a
        for k in range(7):
            out[k] += c * u ** (e - k)
            c *= e - k
    return out


class Legs:
    """Four waypoints, about 3 m, 8 s: overlapping smoothstep legs (the Rust tests' manoeuvre)."""

    rest_interval = (0.0, 8.0)

    def derivatives(self, t):
        d = np.zeros((7, 3))
        d[0] = POINTS[0]
        for i, s0 in enumerate(STARTS):
            s = smoothstep((t - s0) / LEG)
            for k in range(7):
                d[k] += (POINTS[i + 1] - POINTS[i]) * s[k] / LEG**k
        return d


def reference_state(c, t=0.0):
    r = c.reference(t)
    return oq.state(r["x_load"], r["v_load"], r["q"], np.cross(r["q"], r["q_dot"]), r["R"], r["Omega"])


def test_a_rest_to_rest_manoeuvre_is_tracked_to_order_dt_squared_from_the_reference():
    """Max error <= 1e-5 m at 1 ms, ratio 4 per halving; the paper variant >= 100x worse;
    tension positive (the numbers the README quotes, checked to the digits shown)."""
    p = oq.Params(offset=R1)
    c = oq.OffsetController(p, Legs(), gains=oq.Gains.exact(), variant="exact")
    x0 = reference_state(c)
    runs = {dt: oq.simulate(p, c, duration=10.0, dt=dt, initial_state=x0) for dt in (2e-3, 1e-3)}
    e = {dt: float(np.max(r.load_error)) for dt, r in runs.items()}
    paper = oq.OffsetController(p, Legs(), gains=oq.Gains.exact())
    e_paper = float(np.max(oq.simulate(p, paper, duration=10.0, initial_state=x0).load_error))
    t_min = float(np.min(runs[1e-3].tension))
    assert e[1e-3] <= 1e-5
    assert e[2e-3] / e[1e-3] == pytest.approx(4.0, abs=0.4)
    assert e_paper >= 100 * e[1e-3]
    assert t_min > 0
    # README, "finite references": 5.05e-7 m at 1 ms, 2.02e-6 at 2 ms, paper 1.87e-3, 0.827 N.
    for got, doc in ((e[1e-3], 5.05e-7), (e[2e-3], 2.02e-6), (e_paper, 1.87e-3), (t_min, 0.827)):
        assert got == pytest.approx(doc, rel=6e-3), (got, doc)


def test_the_reference_anticipates_the_motion_and_is_level_long_before():
    """Non-causal: at t0 = 0 the exact R_d is already tilted; 3 s before, it is the trim."""
    p = oq.Params(offset=R1)
    c = oq.OffsetController(p, Legs(), gains=oq.Gains.exact(), variant="exact")
    assert np.linalg.norm(c.reference(0.0)["R"][:2, 2]) > 1e-4
    np.testing.assert_allclose(c.reference(-3.0)["R"], np.eye(3), atol=1e-14)
    assert c.reference(11.0)["thrust"] == pytest.approx(p.total_mass * p.gravity, rel=1e-12)


def test_a_duration_attribute_means_rest_outside_zero_to_duration():
    class Timed(Legs):
        rest_interval = None
        duration = 8.0

    p = oq.Params(offset=R1)
    a = oq.OffsetController(p, Legs(), variant="exact").reference(1.3)["R"]
    b = oq.OffsetController(p, Timed(), variant="exact").reference(1.3)["R"]
    np.testing.assert_array_equal(a, b)


def test_references_neither_periodic_nor_at_rest_are_refused_and_motion_outside_is_caught():
    p = oq.Params(offset=R1)

    class Line:
        def derivatives(self, t):
            d = np.zeros((7, 3))
            d[0] = (t, 0, 0)
            d[1] = (1, 0, 0)
            return d

    with pytest.raises(ValueError, match="rest_interval"):
        oq.OffsetController(p, Line(), variant="exact")

    class Liar(Line):
        rest_interval = (0.0, 1.0)

    with pytest.raises(ValueError, match=r"trajectory.rest_interval\(\).*moves at t"):
        oq.OffsetController(p, Liar(), variant="exact")
    with pytest.raises(ValueError, match="r_z < 0"):
        oq.OffsetController(oq.Params(offset=(0.0, 0.0, 0.05)), Legs(), variant="exact")
