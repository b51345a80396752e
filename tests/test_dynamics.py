"""The taut dynamics (eq. 7-11, corrected): Rust against the independent NumPy reference
(Newton-Euler with the tension as a Lagrange multiplier, a 10x10 solve), and physics
checks (equilibria, energy, momentum balances, the zero-offset equations) on both."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ORTHO_TOL, UNIT_NORM_TOL, random_params, random_state, rounding_bound, tangent_tol

import offsetquad as oq
from offsetquad import reference as ref

E3 = np.array([0.0, 0.0, 1.0])


def rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


@pytest.mark.parametrize("kind", ["any", "zero", "large"])
def test_rust_matches_the_reference_at_random_states_and_parameters(rng, kind):
    worst = {"derivative": 0.0, "tension": 0.0, "energy": 0.0, "step": 0.0, "momenta": 0.0}
    for _ in range(120):
        p = random_params(rng, kind)
        s = random_state(rng, speed=rng.uniform(0.0, 3.0))
        f = rng.uniform(-5.0, 40.0)
        m = rng.normal(size=3) * 0.1
        worst["derivative"] = max(worst["derivative"], rel_err(oq.derivative(p, s, f, m), ref.derivative(p, s, f, m)))
        worst["tension"] = max(worst["tension"], rel_err(oq.tension(p, s, f, m), ref.tension(p, s, f, m)))
        worst["energy"] = max(worst["energy"], rel_err(oq.energy(p, s), ref.energy(p, s)))
        worst["step"] = max(worst["step"], rel_err(oq.step(p, s, f, m, 1e-3), ref.step(p, s, f, m, 1e-3)))
        worst["momenta"] = max(worst["momenta"],
                               rel_err(oq.linear_momentum(p, s), ref.linear_momentum(p, s)),
                               rel_err(oq.angular_momentum(p, s), ref.angular_momentum(p, s)),
                               rel_err(oq.quad_position(p, s), ref.quad_position(p, s)))
    assert max(worst.values()) < 1e-10, f"max relative deviation {worst} > 1e-10"


def test_batches_equal_single_calls_bit_for_bit(rng):
    p = random_params(rng)
    states = np.stack([random_state(rng) for _ in range(300)])
    thrust = rng.uniform(1.0, 20.0, size=300)
    moment = rng.normal(size=(300, 3)) * 0.05
    d = oq.derivative(p, states, thrust, moment)
    s1 = oq.step(p, states, thrust, moment, 2e-3)
    t = oq.tension(p, states, thrust, moment)
    for i in (0, 17, 255, 299):
        np.testing.assert_array_equal(d[i], oq.derivative(p, states[i], thrust[i], moment[i]))
        np.testing.assert_array_equal(s1[i], oq.step(p, states[i], thrust[i], moment[i], 2e-3))
        assert t[i] == oq.tension(p, states[i], thrust[i], moment[i])
    np.testing.assert_array_equal(oq.energy(p, states)[5], oq.energy(p, states[5]))
    # Non-contiguous and non-float64 inputs give the same numbers.
    np.testing.assert_array_equal(oq.derivative(p, np.asfortranarray(states), thrust, moment), d)
    np.testing.assert_array_equal(oq.derivative(p, states[0].tolist(), float(thrust[0]), moment[0].tolist()), d[0])


def test_hover_state_is_the_references_hanging_state():
    """oq.hover_state builds what the NumPy reference builds: q = -e3, at rest, R = R_z(yaw);
    sin and cos may differ by an ulp between libm and NumPy (1 op each on unit numbers)."""
    p = oq.Params.paper()
    for x_load, yaw in [(None, 0.0), ((1.0, -2.0, 3.0), 0.8), ((0.0, 0.0, -5.0), -2.5)]:
        kw = {} if x_load is None else {"x_load": x_load}
        np.testing.assert_allclose(oq.hover_state(p, yaw=yaw, **kw), ref.hover_state(p, x_load, yaw),
                                   rtol=0, atol=rounding_bound(1))


@pytest.mark.rounding
def test_hanging_at_rest_with_offset_along_b3_is_an_equilibrium(impl, rng):
    p = oq.Params(offset=(0.0, 0.0, -0.07))
    s = impl.hover_state(p, x_load=(1.0, -2.0, 3.0), yaw=0.8)
    f = (p.quad_mass + p.load_mass) * p.gravity
    d = impl.derivative(p, s, f, np.zeros(3))
    # The moments vanish exactly (r along b3 = e3); the accelerations cancel f/m against g: a
    # 10-unknown Newton-Euler solve, <= 10 terms per unknown, on numbers of size g.
    tol = rounding_bound(10, p.gravity)
    assert np.max(np.abs(d)) < tol, f"{impl.name}: max |derivative| = {np.max(np.abs(d)):.2e}"
    assert impl.tension(p, s, f, np.zeros(3)) == pytest.approx(p.load_mass * p.gravity, rel=rounding_bound(10))


@pytest.mark.rounding
def test_the_paper_lateral_offset_hovers_with_the_trim_moment(impl):
    p = oq.Params.paper()
    s = impl.hover_state(p)
    m_trim = p.load_mass * p.gravity * np.cross(p.offset, E3)
    d = impl.derivative(p, s, (p.quad_mass + p.load_mass) * p.gravity, m_trim)
    assert np.max(np.abs(d)) < 1e-12, f"{impl.name}: max |derivative| = {np.max(np.abs(d)):.2e}"
    f, m = p.hover_input()
    # m_L g (r x e3): 2 products per entry, each side in its own order (3 ops), size m_L g |r|.
    trim_tol = rounding_bound(3, p.load_mass * p.gravity * np.linalg.norm(p.offset))
    np.testing.assert_allclose(m, m_trim, rtol=0, atol=trim_tol)
    # Without the trim moment the quadrotor starts to rotate.
    d0 = impl.derivative(p, s, f, np.zeros(3))
    assert np.linalg.norm(d0[21:24]) > 1.0


def test_energy_is_conserved_without_inputs_over_ten_seconds(rng):
    p = random_params(rng, "large")
    s = random_state(rng, speed=1.0)
    e0 = oq.energy(p, s)
    scale = abs(e0) + p.quad_mass * np.linalg.norm(oq.quad_velocity(p, s)) ** 2 + 1.0
    drift = 0.0
    for _ in range(10000):
        s = oq.step(p, s, 0.0, np.zeros(3), 1e-3)
        drift = max(drift, abs(oq.energy(p, s) - e0) / scale)
    assert drift < 1e-8, f"relative energy drift {drift:.2e} over 10 s"


def test_energy_changes_by_the_work_of_thrust_and_moment(impl, rng):
    """dE/dt = f b3 . v_Q + M . Omega, checked on the derivative at random states."""
    for _ in range(40):
        p = random_params(rng)
        s = random_state(rng)
        f, m = rng.uniform(0, 20), rng.normal(size=3) * 0.1
        d = impl.derivative(p, s, f, m)
        h = 1e-6
        # Each arm uses its own energy and quad velocity (the NumPy arm never calls Rust).
        de = (impl.energy(p, ref.project(s + h * d)) - impl.energy(p, ref.project(s - h * d))) / (2 * h)
        R = s[12:21].reshape(3, 3)
        power = f * R[:, 2].dot(impl.quad_velocity(p, s)) + m.dot(s[21:24])
        assert de == pytest.approx(power, rel=1e-6, abs=1e-6), impl.name


def test_linear_and_angular_momentum_balances(impl, rng):
    """d/dt P = f b3 - (m_Q + m_L) g e3; d/dt H_0 = x_Q x (f b3 - m_Q g e3) - m_L g x_L x e3 + R M."""
    for _ in range(40):
        p = random_params(rng)
        s = random_state(rng)
        f, m = rng.uniform(0, 20), rng.normal(size=3) * 0.1
        d = impl.derivative(p, s, f, m)
        h = 1e-6
        sp, sm = ref.project(s + h * d), ref.project(s - h * d)
        dP = (impl.linear_momentum(p, sp) - impl.linear_momentum(p, sm)) / (2 * h)
        dH = (impl.angular_momentum(p, sp) - impl.angular_momentum(p, sm)) / (2 * h)
        R = s[12:21].reshape(3, 3)
        b3 = R[:, 2]
        mq, ml, g = p.quad_mass, p.load_mass, p.gravity
        force = f * b3 - (mq + ml) * g * E3
        x_q = impl.quad_position(p, s)
        torque = np.cross(x_q, f * b3 - mq * g * E3) + np.cross(s[0:3], -ml * g * E3) + R @ m
        np.testing.assert_allclose(dP, force, rtol=1e-6, atol=1e-6, err_msg=impl.name)
        np.testing.assert_allclose(dH, torque, rtol=1e-6, atol=1e-6, err_msg=impl.name)


def test_zero_offset_equals_the_sreenath_lee_kumar_equations(impl, rng):
    """With r = 0: (m_Q+m_L)(a_L + g e3) = (q . f b3 - m_Q L |q_dot|^2) q,
    m_Q L omega_dot = -q x f b3, J Omega_dot + Omega x J Omega = M (CDC 2013, eq. 5-10)."""
    for _ in range(50):
        p = random_params(rng, "zero")
        s = random_state(rng, speed=2.0)
        f, m = rng.uniform(0, 20), rng.normal(size=3) * 0.1
        d = impl.derivative(p, s, f, m)
        q, w, Om = s[6:9], s[9:12], s[21:24]
        R = s[12:21].reshape(3, 3)
        J = p.inertia
        mq, ml, L, g = p.quad_mass, p.load_mass, p.cable_length, p.gravity
        qd = np.cross(w, q)
        a_l = (q.dot(f * R[:, 2]) - mq * L * qd.dot(qd)) * q / (mq + ml) - g * E3
        w_dot = -np.cross(q, f * R[:, 2]) / (mq * L)
        Om_dot = np.linalg.solve(J, m - np.cross(Om, J @ Om))
        np.testing.assert_allclose(d[3:6], a_l, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(d[9:12], w_dot, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(d[21:24], Om_dot, rtol=1e-11, atol=1e-11)


@pytest.mark.rounding
def test_constraints_are_preserved_by_the_derivative_and_the_step(impl, rng):
    """d/dt |q|^2 = 0, d/dt (omega . q) = 0, R^T R_dot skew; a step stays on the manifold."""
    for _ in range(30):
        p = random_params(rng)
        s = random_state(rng, speed=2.0)
        d = impl.derivative(p, s, 5.0, np.array([0.01, -0.02, 0.0]))
        q, w = s[6:9], s[9:12]
        R, Rd = s[12:21].reshape(3, 3), d[12:21].reshape(3, 3)
        assert abs(2 * q.dot(d[6:9])) < 1e-12
        assert abs(d[9:12].dot(q) + w.dot(d[6:9])) < 1e-10
        assert np.max(np.abs(R.T @ Rd + (R.T @ Rd).T)) < 1e-12
        s1 = impl.step(p, s, 5.0, np.zeros(3), 1e-2)
        R1 = s1[12:21].reshape(3, 3)
        # One projection after the step: bounds in conftest (unit norm, tangency, SO(3)).
        assert abs(np.linalg.norm(s1[6:9]) - 1) < UNIT_NORM_TOL
        assert abs(s1[9:12].dot(s1[6:9])) < tangent_tol(np.linalg.norm(s1[9:12]))
        assert np.max(np.abs(R1.T @ R1 - np.eye(3))) < ORTHO_TOL


def test_rk4_step_converges_at_fourth_order(rng):
    p = oq.Params.paper()
    s0 = random_state(rng, speed=1.0)

    def run(n):
        s = s0
        for _ in range(n):
            s = oq.step(p, s, 6.0, np.array([1e-3, 0, 0]), 0.5 / n)
        return s

    exact = run(4096)
    e1, e2 = np.max(np.abs(run(128) - exact)), np.max(np.abs(run(256) - exact))
    assert 12 < e1 / e2 < 20, f"error ratio {e1 / e2:.1f} on halving dt, expected ~16"


@pytest.mark.parametrize("bad, message", [
    (dict(cable_length=-1.0), "cable_length must be finite and > 0, got -1"),
    (dict(quad_mass=float("nan")), "quad_mass must be finite and > 0, got NaN"),
    (dict(load_mass=0.0), "load_mass must be finite and > 0, got 0"),
    (dict(gravity=float("inf")), "gravity must be finite and > 0, got inf"),
    (dict(inertia=(1.0, -1.0, 1.0)), "positive definite"),
    (dict(inertia=[[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]), "symmetric"),
    (dict(inertia=(1.0, 2.0)), "got shape (2,)"),
    (dict(offset=(0.0, float("nan"), 0.0)), "offset[1] must be finite"),
])
def test_bad_parameters_raise_value_errors_naming_the_field(bad, message):
    with pytest.raises(ValueError, match=None) as info:
        oq.Params(**bad)
    assert message in str(info.value)


def test_params_round_trip_through_dict_toml_and_pickle(tmp_path):
    import pickle

    p = oq.Params(inertia=[[2e-3, 1e-4, 0], [1e-4, 2e-3, 0], [0, 0, 4e-4]], offset=(0, 0.01, -0.05))
    assert oq.Params.from_dict(p.to_dict()) == p
    assert pickle.loads(pickle.dumps(p)) == p
    assert oq.Params.paper() == oq.Params()
    path = tmp_path / "p.toml"
    path.write_text("[params]\nquad_mass = 0.7\ncable_length = 2.0\noffset = [0.0, 0.0, -0.1]\n")
    q = oq.Params.from_toml(path)
    assert (q.quad_mass, q.cable_length, tuple(q.offset)) == (0.7, 2.0, (0.0, 0.0, -0.1))
    path.write_text("[params]\ncable_lenght = 2.0\n")
    with pytest.raises(ValueError, match="unknown Params key 'cable_lenght'"):
        oq.Params.from_toml(path)
    with pytest.raises(AttributeError):
        p.quad_mass = 1.0  # immutable


@pytest.mark.parametrize("call, message", [
    (lambda p, s: oq.derivative(p, s[:5], 1.0, np.zeros(3)), "state must have shape (24,) or (N, 24), got shape (5,)"),
    (lambda p, s: oq.derivative(p, np.where(np.arange(24) == 3, np.nan, s), 1.0, np.zeros(3)), "state[3] must be finite, got NaN"),
    (lambda p, s: oq.step(p, s, 1.0, np.zeros(3), 0.0), "dt must be finite and > 0, got 0"),
    (lambda p, s: oq.step(p, s, 1.0, np.zeros(2), 1e-3), "moment must have shape (3,), got shape (2,)"),
    (lambda p, s: oq.step(p, s, float("inf"), np.zeros(3), 1e-3), "thrust must be finite, got inf"),
    (lambda p, s: oq.tension(p, s * np.where(np.arange(24) == 6, 2.0, 1.0), 1.0, np.zeros(3)), "q (state[6:9])"),
    (lambda p, s: oq.step(p, np.stack([s, s * np.where(np.arange(24) == 12, 3.0, 1.0)]), 1.0, np.zeros(3), 1e-3), "states[1]: R (state[12:21])"),
    (lambda p, s: oq.step(p, np.stack([s, s]), np.ones(3), np.zeros(3), 1e-3), "thrust must be a number or shape (2,), got shape (3,)"),
])
def test_bad_inputs_raise_value_errors_naming_the_argument(call, message):
    p = oq.Params.paper()
    s = oq.paper_initial_state()
    s[9:12] = (0.0, 0.3, 0.0)
    with pytest.raises(ValueError) as info:
        call(p, s)
    assert message in str(info.value)


def test_overflowing_inputs_raise_instead_of_returning_inf():
    p = oq.Params.paper()
    with pytest.raises(ValueError, match="non-finite"):
        oq.step(p, oq.paper_initial_state(), 1e308, np.zeros(3), 1.0)


@pytest.mark.rounding
def test_state_packs_checks_and_projects():
    R = np.eye(3)
    s = oq.state((0, 0, 1), (0, 0, 0), (0, 0, -1), (0.1, 0, 0), R, (0, 0, 0))
    parts = oq.unpack(s)
    assert parts.R.shape == (3, 3) and parts.q[2] == -1.0
    with pytest.raises(ValueError, match="q .* unit vector"):
        oq.state((0, 0, 1), (0, 0, 0), (0, 0, -1.01), (0, 0, 0), R, (0, 0, 0))
    with pytest.raises(ValueError, match="perpendicular"):
        oq.state((0, 0, 1), (0, 0, 0), (0, 0, -1), (0, 0, 0.2), R, (0, 0, 0))
    s2 = oq.state((0, 0, 1), (0, 0, 0), (0, 0, -2), (0.1, 0, 0.2), R + 1e-3, (0, 0, 0), project=True)
    p2 = oq.unpack(s2)
    # project=True is one projection: the bounds of conftest.
    assert abs(np.linalg.norm(p2.q) - 1) < UNIT_NORM_TOL
    assert abs(p2.omega.dot(p2.q)) < tangent_tol(np.linalg.norm(p2.omega))
    assert np.max(np.abs(p2.R.T @ p2.R - np.eye(3))) < ORTHO_TOL
    with pytest.raises(TypeError, match="x_load"):
        oq.state("abc", (0, 0, 0), (0, 0, -1), (0, 0, 0), R, (0, 0, 0))
    batch = oq.unpack(np.stack([s, s2]))
    assert batch.R.shape == (2, 3, 3)


def _blowups():
    """(state, dt, moment) whose RK4 step takes R far from SO(3), to a matrix with no
    rotation near it (the new-user trial's cases): a step far too long, a huge moment, a
    huge spin."""
    p = oq.Params.paper()
    s = oq.hover_state(p)
    spin = s.copy()
    spin[21:24] = [1e4, 1e4, 0.0]
    return [(s, 10.0, [0.1, 0.0, 0.0]), (s, 0.01, [1e5, 1e5, 0.0]), (spin, 0.01, [0.0, 0.0, 0.0]),
            (s, 1e3, [1e5, 0.0, 0.0])]


@pytest.mark.parametrize("case", range(4))
@pytest.mark.parametrize("entry", ["step", "step_batch", "Batch", "hybrid_step", "step_external", "step_slack",
                                   "Batch_drag"])
def test_no_step_returns_a_finite_state_off_the_manifold(entry, case):
    """Every step either refuses (a ValueError saying the step overflowed or left SO(3)) or
    returns a state on the manifold: never a finite R that is no rotation (which the next
    call would refuse as input, far from the step that made it)."""
    p = oq.Params.paper()
    x, dt, m = _blowups()[case]
    run = {"step": lambda: oq.step(p, x, 5.0, m, dt),
           "step_batch": lambda: oq.step(p, np.stack([x] * 9), 5.0, m, dt)[8],
           "Batch": lambda: oq.Batch(p, np.stack([x] * 9)).step(5.0, m, dt)[8].copy(),
           "Batch_drag": lambda: oq.Batch(p, np.stack([x] * 3), drag=oq.Drag(quad_linear=0.1)).step(5.0, m, dt)[2].copy(),
           "hybrid_step": lambda: np.asarray(oq.hybrid_step(p, x, "taut", 5.0, m, dt)[0]),
           "step_external": lambda: oq._core.step_external(p, x, 5.0, m, dt, oq.Drag(quad_linear=0.1)),
           "step_slack": lambda: oq.step_slack(p, oq.to_slack(p, x), 5.0, m, dt)}[entry]
    try:
        y = run()
    except ValueError as e:
        assert "overflowed" in str(e), str(e)
        return
    y = np.asarray(y, dtype=float)
    rot = y[12:21].reshape(3, 3)
    assert np.isfinite(y).all()
    # Projected by Newton-Schulz or the SVD polar factor: orthogonal to rounding.
    assert np.abs(rot.T @ rot - np.eye(3)).max() <= ORTHO_TOL and np.linalg.det(rot) > 0
    if entry != "step_slack":
        assert abs(np.linalg.norm(y[6:9]) - 1.0) <= UNIT_NORM_TOL
