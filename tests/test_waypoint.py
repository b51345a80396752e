"""Issue 17 joined: MinSnap rest to rest and the exact controller for finite references
(offsetquad.waypoint: 4 waypoints, 3 m, 8 s, started on the reference).

Bounds from the analysis of the exact variant: its residual is the integrator's and the
Omega_dot estimate's discretisation, O(dt^2), so halving dt divides it by 4 up to the next
order's share (O(dt) relative: at dt = 1 ms below 5 %); the paper variant's error is its
model error (the feed-forward of control.md §3 leaves out the offset's dynamics), independent
of dt and at least 100 x larger (issue 17.3). With ``order=4`` the snap steps at the rest
ends, the exact map's Omega_dot_d (the moment) steps there, and an RK4 step that straddles the
step of its input is only first-order accurate: the error no longer falls as dt^2.
"""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import waypoint


@pytest.fixture(scope="module")
def rows():
    return waypoint.run()


def test_c6_rest_to_rest_meets_the_acceptance_of_issue_17(rows):
    pick = lambda **kw: next(r for r in rows if all(r[k] == v for k, v in kw.items()))  # noqa: E731
    traj = waypoint.trajectory(7)
    assert np.linalg.norm(waypoint.WAYPOINTS[-1] - waypoint.WAYPOINTS[0]) == pytest.approx(3.0, rel=0.01)
    assert traj.duration == 8.0 and traj.order == 7
    exact = pick(experiment="delivery", order=7, controller="C_O exact", cable="taut")
    paper = pick(experiment="delivery", order=7, controller="C_O paper", cable="taut")
    assert exact["max_error_m"] <= 1e-5, exact["max_error_m"]
    assert paper["max_error_m"] >= 100 * exact["max_error_m"], (paper["max_error_m"], exact["max_error_m"])
    assert exact["min_tension_N"] > 0 and paper["min_tension_N"] > 0
    errors = [pick(experiment="dt", order=7, dt_s=dt)["max_error_m"] for dt in waypoint.DTS]
    for a, b in zip(errors, errors[1:]):
        assert 3.8 <= a / b <= 4.2, errors
    # The hybrid cable stays taut (no event), so its runs are the rigid ones.
    hyb = pick(experiment="delivery", order=7, controller="C_O exact", cable="hybrid")
    assert hyb["events"] == 0
    np.testing.assert_array_equal(hyb["result"].states, exact["result"].states)


def test_c3_rest_ends_break_the_dt_squared_convergence_off_the_step_grid(rows):
    """order=4 with its ends inside an RK4 step: the error at dt = 1 ms is >= 10 x the C^6
    path's and falls by less than 2.5 per halving (first order at best)."""
    pick = lambda **kw: next(r for r in rows if all(r[k] == v for k, v in kw.items()))  # noqa: E731
    c3 = [pick(experiment="dt", order=4, dt_s=dt)["max_error_m"] for dt in waypoint.DTS]
    c6 = [pick(experiment="dt", order=7, dt_s=dt)["max_error_m"] for dt in waypoint.DTS]
    assert c3[1] >= 10 * c6[1], (c3, c6)
    assert all(a / b < 2.5 for a, b in zip(c3, c3[1:])), c3
    # On the step grid (the delivery rows) the step of the input falls on a sample: exact again.
    on_grid = pick(experiment="delivery", order=4, controller="C_O exact", cable="taut")
    assert on_grid["max_error_m"] <= 1e-5
    # The paper variant's largest error comes after arrival with the C^3 path (the snap step).
    paper = pick(experiment="delivery", order=4, controller="C_O paper", cable="taut")
    assert paper["max_error_t_s"] > waypoint.TIMES[-1]


def test_exact_variant_accepts_min_snap_at_rest_and_refuses_natural_ends():
    p = oq.Params.paper()
    pts = np.vstack([waypoint.WAYPOINTS, [[3.5, 0.5, 1.2]]])
    oq.OffsetController(p, oq.MinSnap(pts, np.arange(5.0) * 2, order=4), gains=oq.Gains.exact(), variant="exact")
    with pytest.raises(ValueError, match=r"MinSnap\(rest=False\): its velocity jumps to zero"):
        oq.OffsetController(p, oq.MinSnap(pts, np.arange(5.0) * 2, rest=False), variant="exact")
