"""The controllers of Section IV (control.md §1-§6): the flat feed-forward, C_O and C_Z,
against the NumPy reference, closed forms, and the numbers of control.md §6."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FRAME_DET_TOL, FRAME_ORTHO_TOL, R1, R2, random_state

import offsetquad as oq
from offsetquad import reference as ref

FREQS = [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]


def flat_state(c, t=0.0):
    """The state on the controller's flat reference at t (zero initial error)."""
    r = c.reference(t)
    return oq.state(r["x_load"], r["v_load"], r["q"], np.cross(r["q"], r["q_dot"]), r["R"], r["Omega"])


@pytest.mark.parametrize("offset", [R1, R2, (0.0, 0.0, 0.0)])
@pytest.mark.rounding
def test_flat_feedforward_matches_its_own_finite_differences(offset):
    """q_dot, q_ddot are the derivatives of q_d; with r = 0, Omega_d = vee(R_d^T R_d_dot)
    exactly; with an offset the low-angular-acceleration map is off by ~3e-2 (control.md §7)."""
    p = oq.Params(offset=offset)
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    h = 1e-4
    for t in (0.3, 1.7, 2.9):
        rm, r0, rp = c.reference(t - h), c.reference(t), c.reference(t + h)
        np.testing.assert_allclose((rp["q"] - rm["q"]) / (2 * h), r0["q_dot"], atol=1e-7)
        np.testing.assert_allclose((rp["q_dot"] - rm["q_dot"]) / (2 * h), r0["q_ddot"], atol=1e-6)
        np.testing.assert_allclose((rp["x_load"] - rm["x_load"]) / (2 * h), r0["v_load"], atol=1e-7)
        R_dot = (rp["R"] - rm["R"]) / (2 * h)
        W = r0["R"].T @ R_dot
        omega_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        Om_dot_fd = (rp["Omega"] - rm["Omega"]) / (2 * h)
        if offset == (0.0, 0.0, 0.0):
            np.testing.assert_allclose(omega_fd, r0["Omega"], atol=1e-7)
            np.testing.assert_allclose(Om_dot_fd, r0["Omega_dot"], atol=1e-6)
        else:
            assert 1e-4 < np.linalg.norm(omega_fd - r0["Omega"]) < 0.1
        # Zero yaw: b1 is e1 projected perpendicular to b3, so b2 . e1 = 0.
        assert abs(r0["R"][0, 1]) < FRAME_ORTHO_TOL and abs(np.linalg.det(r0["R"]) - 1) < FRAME_DET_TOL


def test_rust_controllers_match_the_numpy_reference_at_random_states(rng):
    """The first call (W2 from eq. 23 with the flat R_d) and a second call (W2 = W2c of the
    first) agree with offsetquad.reference to 1e-9 relative."""
    worst = 0.0
    for i in range(40):
        offset = rng.normal(size=3) * 0.05 if i % 4 else np.zeros(3)
        p = oq.Params(offset=offset, load_mass=rng.uniform(0.05, 0.3))
        f = rng.uniform(0.0, 0.3)
        traj = oq.Circle(3.0, f)
        s = random_state(rng, speed=0.5)
        s2 = random_state(rng, speed=0.5)
        t = rng.uniform(0.0, 10.0)
        cls_r, cls_n = ((oq.OffsetController, ref.OffsetController) if i % 2 else
                        (oq.ZeroOffsetController, ref.ZeroOffsetController))
        c_r = cls_r(p, traj)
        c_n = cls_n(p, lambda tt, f=f: ref.circle(tt, 3.0, f), None)
        for (tt, ss) in ((t, s), (t + 1e-3, s2)):
            f_r, m_r = c_r.compute(tt, ss)
            f_n, m_n = c_n.compute(tt, ss)
            scale = max(1.0, abs(f_n), np.max(np.abs(m_n)))
            worst = max(worst, abs(f_r - f_n) / scale, np.max(np.abs(m_r - m_n)) / scale)
            for k in ("e_x", "e_v", "e_q", "e_qdot", "e_R", "e_Omega"):
                np.testing.assert_allclose(c_r.errors[k], c_n.errors[k], rtol=1e-9, atol=1e-9, err_msg=k)
    assert worst < 1e-9, f"max relative deviation from the reference {worst:.2e}"


def test_on_the_reference_with_zero_initial_error_the_errors_stay_at_zero():
    """r = 0: the flat map is exact, only the zero-order hold remains (O(dt)); offset hover:
    C_O holds the equilibrium exactly."""
    p0 = oq.Params(offset=(0.0, 0.0, 0.0))
    for cls in (oq.OffsetController, oq.ZeroOffsetController):
        c = cls(p0, oq.Circle(3.0, 0.3))
        res = oq.simulate(p0, c, duration=10.0, dt=1e-3, initial_state=flat_state(c))
        assert res.load_error.max() < 5e-5, f"{cls.__name__}: {res.load_error.max():.2e}"
        c.reset()
        fine = oq.simulate(p0, c, duration=10.0, dt=5e-4, initial_state=flat_state(c))
        assert 1.6 < res.load_error.max() / fine.load_error.max() < 2.4  # the hold is O(dt)
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Hover((1.0, -1.0, 2.0)))
    res = oq.simulate(p, c, duration=5.0, dt=1e-3, initial_state=flat_state(c))
    assert res.load_error.max() < 1e-12
    np.testing.assert_allclose(res.moment[-1], p.hover_input()[1], atol=1e-12)


def test_offset_controller_reaches_hover_with_zero_error_while_the_zero_offset_one_does_not():
    """C_Z ignores the tension moment T (r x q_b): at hover it settles at a tilted,
    displaced equilibrium (control.md §6: 0.23 m for r1)."""
    p = oq.Params.paper()
    traj = oq.Hover((0.0, 0.0, 0.0))
    co = oq.simulate(p, oq.OffsetController(p, traj), duration=40.0)
    cz = oq.simulate(p, oq.ZeroOffsetController(p, traj), duration=40.0)
    assert co.final_error < 1e-5, co.final_error
    assert cz.final_error > 0.1 and cz.final_error_std < 1e-4, (cz.final_error, cz.final_error_std)
    np.testing.assert_allclose(co.moment[-1], p.hover_input()[1], atol=1e-6)


def test_offset_controller_beats_zero_offset_controller_at_every_frequency():
    p = oq.Params.paper()
    for f in FREQS:
        traj = oq.Circle(3.0, f)
        e_o = oq.simulate(p, oq.OffsetController(p, traj), duration=40.0, record_every=10).final_error
        e_z = oq.simulate(p, oq.ZeroOffsetController(p, traj), duration=40.0, record_every=10).final_error
        assert e_o < 0.5 * e_z, f"f = {f}: C_O {e_o:.3g} m vs C_Z {e_z:.3g} m"


def test_with_zero_offset_the_two_controllers_are_the_same_to_rounding(rng):
    p = oq.Params(offset=(0.0, 0.0, 0.0))
    traj = oq.Circle(3.0, 0.2)
    co, cz = oq.OffsetController(p, traj), oq.ZeroOffsetController(p, traj)
    for _ in range(20):
        s, t = random_state(rng, 0.5), rng.uniform(0, 10)
        fo, mo = co.compute(t, s)
        fz, mz = cz.compute(t, s)
        assert abs(fo - fz) < 1e-12 and np.max(np.abs(mo - mz)) < 1e-12
    # 10 s from the paper's initial state pass its rounding-sensitive stretch (t ~ 2.3-2.5 s),
    # so 1e-12 holds only because both runs do the same Rust arithmetic: with r = 0 C_O's extra
    # terms are exact zeros (today the states are bit-identical, on every CPU alike).
    a = oq.simulate(p, oq.OffsetController(p, traj), duration=10.0)
    b = oq.simulate(p, oq.ZeroOffsetController(p, traj), duration=10.0)
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-12)


@pytest.mark.parametrize("offset, expect_o, expect_z", [
    (R1, (0.032, 0.009), (0.48, 0.06)),
    (R2, (0.030, 0.004), (0.059, 0.003)),
])
def test_paper_experiment_lands_on_the_numbers_of_control_md(offset, expect_o, expect_z):
    """control.md §6, measured there with an independent NumPy implementation (RK4, 1 ms).
    Final errors (means over the last 5 s), not states, are compared: the trajectories separate
    at rounding level near t = 2.3-2.5 s, but 1-ulp changes of x_L(0) move the final error by
    < 1e-6 relative (C_O 0.0319551 +- 3e-8 m, r1), far inside the 5 % that covers control.md's
    two printed digits (0.032 is +-1.6 %)."""
    p = oq.Params(offset=offset)
    traj = oq.Circle(3.0, 0.3)
    for cls, (mean, std) in ((oq.OffsetController, expect_o), (oq.ZeroOffsetController, expect_z)):
        res = oq.simulate(p, cls(p, traj), duration=40.0, dt=1e-3)
        assert res.final_error == pytest.approx(mean, rel=0.05), (cls.__name__, res.final_error)
        assert res.final_error_std == pytest.approx(std, rel=0.15), (cls.__name__, res.final_error_std)
    # The rigid cable's tension goes negative in the first seconds from this initial state.
    res = oq.simulate(p, oq.OffsetController(p, traj), duration=10.0)
    assert res.tension.min() < 0.0 < res.tension[res.t > 5.0].min()


def test_simulate_records_what_it_says():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    res = oq.simulate(p, c, duration=1.0, dt=1e-3, record_every=10)
    assert res.t.shape == (101,) and res.states.shape == (101, 24) and res.moment.shape == (101, 3)
    assert res.t[0] == 0.0 and res.t[-1] == 1.0 and np.all(res.mode == 0)
    np.testing.assert_allclose(res.desired, oq.Circle(3.0, 0.3).position(res.t), atol=1e-15)
    np.testing.assert_allclose(res.load_error, np.linalg.norm(res.x_load - res.desired, axis=1), atol=1e-15)
    np.testing.assert_allclose(res.tension, oq.tension(p, res.states, res.thrust, res.moment), atol=1e-12)
    np.testing.assert_allclose(res.quad_position, oq.quad_position(p, res.states), atol=1e-15)
    # A duration that is not a multiple of dt ends exactly at duration.
    assert oq.simulate(p, c, duration=0.0105, dt=1e-3).t[-1] == 0.0105


def test_python_controllers_and_trajectories_run_in_the_same_loop():
    p = oq.Params.paper()
    native = oq.OffsetController(p, oq.Circle(3.0, 0.3))

    class MyCircle:
        def derivatives(self, t):
            return oq.Circle(3.0, 0.3).derivatives(t)

    a = oq.simulate(p, native, duration=2.0)
    b = oq.simulate(p, oq.OffsetController(p, MyCircle()), duration=2.0)
    inner = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    c = oq.simulate(p, lambda t, s: inner.compute(t, s), duration=2.0)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.states, c.states)


def test_a_diverging_run_raises_with_the_time_and_the_partial_result():
    p = oq.Params.paper()
    with pytest.raises(oq.DivergenceError) as info:
        oq.simulate(p, lambda t, s: (500.0, np.zeros(3)), duration=60.0, dt=1e-3)
    err = info.value
    assert 0.0 < err.time < 60.0 and "diverged" in str(err)
    assert len(err.result.t) > 10 and np.all(np.isfinite(err.result.states))
    assert err.result.t[-1] <= err.time


@pytest.mark.parametrize("call, exc, message", [
    (lambda p: oq.simulate(p, oq.OffsetController(p, oq.Hover()), dt=-1.0), ValueError, "dt must be finite and > 0, got -1"),
    (lambda p: oq.simulate(p, oq.OffsetController(p, oq.Hover()), duration=0.0), ValueError, "duration must be finite and > 0"),
    (lambda p: oq.simulate(p, 42), TypeError, "controller must have compute"),
    (lambda p: oq.simulate(p, oq.OffsetController(p, oq.Hover()), cable="rope"), ValueError, "cable must be 'taut' or 'hybrid'"),
    (lambda p: oq.simulate(p, lambda t, s: (1.0,), duration=0.01), TypeError, "must return (thrust, moment)"),
    (lambda p: oq.simulate(p, lambda t, s: (float("nan"), (0, 0, 0)), duration=0.01), ValueError, "controller output"),
    (lambda p: oq.OffsetController(p, oq.Hover(), variant="fast"), ValueError, "variant must be 'paper' or 'exact', got 'fast'"),
    (lambda p: oq.Gains(kq=-1.0), ValueError, "kq must be finite and > 0, got -1"),
    (lambda p: oq.Circle(frequency=-0.3), ValueError, "frequency must be finite and >= 0"),
    (lambda p: oq.OffsetController(p, object()), TypeError, "trajectory must be"),
])
def test_bad_control_inputs_raise_clear_errors(call, exc, message):
    with pytest.raises(exc) as info:
        call(oq.Params.paper())
    assert message in str(info.value)


def test_an_exception_in_a_python_trajectory_propagates():
    p = oq.Params.paper()

    class Broken:
        def derivatives(self, t):
            raise RuntimeError("boom at t=%g" % t)

    with pytest.raises(RuntimeError, match="boom"):
        oq.simulate(p, oq.OffsetController(p, Broken()), duration=0.1)


def test_gains_defaults_presets_and_round_trips():
    import pickle

    g = oq.Gains()
    assert tuple(g.kx) == (2, 2, 4) and tuple(g.kv) == (2.5, 2.5, 4)
    assert (g.kq, g.kw, g.kR, g.kOmega, g.eps) == (16, 6, 4, 4, 0.1)
    e = oq.Gains.exact()
    assert (e.kq, e.kw, e.eps) == (25, 8, 0.07)
    assert oq.Gains.from_dict(e.to_dict()) == e and pickle.loads(pickle.dumps(e)) == e
    assert g.replace(kq=9.0).kq == 9.0
    with pytest.raises(ValueError, match="unknown Gains key 'kp'"):
        oq.Gains.from_dict({"kp": 1.0})


def _cone(angle=np.radians(20), freq=0.5):
    w = 2 * np.pi * freq

    def qref(t):
        c, s = np.cos(w * t), np.sin(w * t)
        return (np.array([np.sin(angle) * c, np.sin(angle) * s, -np.cos(angle)]),
                np.array([-np.sin(angle) * w * s, np.sin(angle) * w * c, 0.0]),
                np.array([-np.sin(angle) * w * w * c, -np.sin(angle) * w * w * s, 0.0]))
    return qref


def test_load_attitude_goal_tracks_a_conical_swing_from_rest():
    """Goal (b): from the load hanging still, the cable converges onto a 20° cone at 0.5 Hz."""
    p = oq.Params.paper()
    qref = _cone()
    res = oq.simulate(p, oq.LoadAttitudeController(p, qref), duration=10.0, initial_state=oq.hover_state(p))
    err = np.array([np.linalg.norm(s[6:9] - qref(t)[0]) for t, s in zip(res.t, res.states)])
    assert err[0] > 0.3 and err[res.t > 8.0].max() < 0.01, (err[0], err[res.t > 8.0].max())


def test_quad_attitude_goal_tracks_a_rolling_attitude_and_cancels_the_cable_moment():
    """Goal (a): R_d(t) = R_x(0.3 sin t) with hover thrust, despite the lateral offset."""
    p = oq.Params.paper()

    def rref(t):
        a = 0.3 * np.sin(t)
        R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        return R, np.array([0.3 * np.cos(t), 0, 0]), np.array([-0.3 * np.sin(t), 0, 0]), p.total_mass * p.gravity

    res = oq.simulate(p, oq.QuadAttitudeController(p, rref), duration=5.0, initial_state=oq.hover_state(p))
    err = np.array([np.linalg.norm(s[12:21].reshape(3, 3) - rref(t)[0]) for t, s in zip(res.t, res.states)])
    tail = res.t > 1.0  # after the transient from Omega = 0 to Omega_d(0) = (0.3, 0, 0)
    assert err[tail].max() < 2e-4, err[tail].max()
    # Without cancelling the tension moment (the zero-offset model) the attitude drifts off.
    res0 = oq.simulate(p, oq.QuadAttitudeController(p, rref, model=p.replace(offset=(0, 0, 0))),
                       duration=5.0, initial_state=oq.hover_state(p))
    err0 = np.array([np.linalg.norm(s[12:21].reshape(3, 3) - rref(t)[0]) for t, s in zip(res0.t, res0.states)])
    assert err0[tail].max() > 10 * err[tail].max(), (err0[tail].max(), err[tail].max())


def test_thrust_limits_clamp_and_are_reported_and_negative_rigid_tension_is_warned():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    free = oq.simulate(p, c, duration=10.0)
    lo, hi = 2.0, 9.0
    assert free.thrust.min() < lo or free.thrust.max() > hi  # the limits bind on this run
    c.reset()
    res = oq.simulate(p, c, duration=10.0, thrust_limits=(lo, hi))
    assert res.thrust.min() >= lo and res.thrust.max() <= hi
    assert res.saturated_steps > 0 and 0.0 <= res.first_saturation < 10.0
    assert any("saturated" in w for w in res.warnings)
    assert any("tension went negative" in w for w in free.warnings)
    calm = oq.simulate(p, oq.OffsetController(p, oq.Hover()), duration=2.0, initial_state=oq.hover_state(p))
    assert calm.warnings == [] and calm.saturated_steps == 0
    with pytest.raises(ValueError, match="thrust_limits"):
        oq.simulate(p, c, duration=1.0, thrust_limits=(9.0, 2.0))
