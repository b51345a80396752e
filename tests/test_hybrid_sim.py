"""The hybrid cable inside closed-loop simulation (api.md "Simulation"): C_O from the
paper's initial state goes slack, snaps taut again and still converges; the recorded
modes, tensions and events are consistent; a slack start works."""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq


def test_offset_controller_from_the_paper_state_goes_slack_retautens_and_converges():
    p = oq.Params.paper()
    traj = oq.Circle(3.0, 0.3)
    res = oq.simulate(p, oq.OffsetController(p, traj), duration=40.0, cable="hybrid")
    rigid = oq.simulate(p, oq.OffsetController(p, traj), duration=40.0)
    kinds = [e.kind for e in res.events]
    assert kinds[0] == "slack" and "taut" in kinds, kinds[:6]
    # Events alternate and the recorded mode follows them.
    assert all(a != b for a, b in zip(kinds, kinds[1:]))
    assert res.mode.max() == 1 and res.mode[-1] == 0
    first_slack = res.events[0].time
    assert first_slack < 1.0  # the rigid model's tension goes negative there
    assert rigid.tension[rigid.t < 1.0].min() < 0.0
    # Tension is zero while slack and never negative in the hybrid model.
    assert np.all(res.tension[res.mode == 1] == 0.0) and res.tension.min() >= -1e-9
    # Every snap has a positive impulse.
    assert all(e.impulse > 0 for e in res.events if e.kind == "taut")
    # It still converges to the rigid model's residual once the cable stays taut.
    assert res.final_error == pytest.approx(rigid.final_error, rel=0.02), (res.final_error, rigid.final_error)
    assert res.t[res.mode == 1].max() < 10.0


def test_a_cable_that_never_slackens_gives_the_rigid_result():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Hover((0.0, 0.0, 0.0)))
    s0 = oq.hover_state(p, x_load=(0.2, -0.1, 0.3))
    a = oq.simulate(p, c, duration=5.0, initial_state=s0)
    c.reset()
    b = oq.simulate(p, c, duration=5.0, initial_state=s0, cable="hybrid")
    assert b.events == [] and np.all(b.mode == 0)
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-12)


def test_a_hybrid_run_can_start_slack_and_snap_taut():
    """The load released at rest 0.3 m below the suspension point, the quadrotor hovering:
    the snap happens at the free-fall time sqrt(2 (L - d) / g) under the hover thrust."""
    p = oq.Params(offset=(0.0, 0.0, -0.05))
    s = oq.hover_state(p)
    xs = oq.to_slack(p, s)
    x_s = xs[6:9] + p.offset  # suspension point (R = I)
    xs[0:3] = x_s + np.array([0.0, 0.0, -0.7])
    f_hold = p.quad_mass * p.gravity
    res = oq.simulate(p, lambda t, st: (f_hold, (0.0, 0.0, 0.0)), duration=0.5, dt=1e-3,
                      initial_state=xs, cable="hybrid", initial_mode="slack")
    assert res.mode[0] == 1 and res.events[0].kind == "taut"
    t_snap = np.sqrt(2 * 0.3 / p.gravity)
    assert abs(res.events[0].time - t_snap) < 1e-8, (res.events[0].time, t_snap)


def test_restitution_makes_the_load_bounce():
    p = oq.Params(offset=(0.0, 0.0, -0.05))
    xs = oq.to_slack(p, oq.hover_state(p))
    xs[0:3] = xs[6:9] + p.offset + np.array([0.0, 0.0, -0.7])
    hold = lambda t, st: (p.quad_mass * p.gravity, (0.0, 0.0, 0.0))  # noqa: E731
    res = oq.simulate(p, hold, duration=1.0, initial_state=xs, cable="hybrid", initial_mode="slack",
                      restitution=0.8)
    kinds = [e.kind for e in res.events]
    assert kinds[:3] == ["taut", "slack", "taut"], kinds[:5]
    with pytest.raises(ValueError, match="restitution"):
        oq.simulate(p, hold, duration=1.0, initial_state=xs, cable="hybrid", initial_mode="slack", restitution=1.5)


def test_simulate_many_runs_hybrid_cables_like_single_runs():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    x0 = np.stack([oq.paper_initial_state()] * 3)
    many = oq.simulate_many(p, c, x0, duration=10.0, cable="hybrid", record_every=10)
    one = oq.simulate(p, oq.OffsetController(p, oq.Circle(3.0, 0.3)), duration=10.0, cable="hybrid", record_every=10)
    np.testing.assert_array_equal(many.states[1], one.states)
    np.testing.assert_array_equal(many.mode[2], one.mode)
    assert many.events[0] == one.events
