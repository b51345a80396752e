"""Physics checks of the NumPy reference model (offsetquad.reference), independent of Rust.

Every test states the physical law it checks; expected values are closed forms
(equilibria, conservation laws, the zero-offset model of Sreenath, Lee & Kumar 2013).
"""

import numpy as np
import pytest
from conftest import ORTHO_TOL, R1, random_rotation, random_taut_state, rounding_bound, tangent_tol

from offsetquad import reference as ref

G = 9.81
E3 = np.array([0.0, 0.0, 1.0])


def params(offset=R1, inertia=(2.32e-3, 2.32e-3, 0.4e-3), gravity=G, **kw):
    p = dict(quad_mass=0.5, load_mass=0.087, inertia=inertia, cable_length=1.0,
             offset=offset, gravity=gravity)
    p.update(kw)
    return p


class DuckParams:
    """Stand-in for oq.Params: attributes only."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def random_spd_inertia(rng):
    """A full (non-diagonal) symmetric positive-definite inertia, kg m^2."""
    Q = random_rotation(rng)
    return Q @ np.diag(rng.uniform(0.5e-3, 3e-3, 3)) @ Q.T


def rot_z(psi):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def hanging_state(R):
    return ref.pack(np.zeros(3), np.zeros(3), -E3, np.zeros(3), R, np.zeros(3))


def rk4_with_work(p, s, inputs, dt, n):
    """RK4 on (state, work) with d(work)/dt = f b3.v_Q + M.Omega, inputs(t) -> (f, M)."""
    def rhs(t, y):
        f, M = inputs(t)
        x = y[:24]
        R = x[12:21].reshape(3, 3)
        power = f * R[:, 2] @ ref.quad_velocity(p, x) + M @ x[21:24]
        return np.append(ref.derivative(p, x, f, M), power)

    y, t = np.append(s, 0.0), 0.0
    for _ in range(n):
        k1 = rhs(t, y)
        k2 = rhs(t + dt / 2, y + dt / 2 * k1)
        k3 = rhs(t + dt / 2, y + dt / 2 * k2)
        k4 = rhs(t + dt, y + dt * k3)
        y, t = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
    return y[:24], y[24]


# --- equilibria ------------------------------------------------------------------------

@pytest.mark.parametrize("psi", [0.0, 0.7, -2.0])
def test_hover_with_offset_along_b3_is_an_equilibrium_with_tension_m_L_g(psi):
    """Load hanging under S with r || b3 and f = (m_Q + m_L) g: nothing moves, T = m_L g."""
    p = params(offset=(0, 0, -0.05), inertia=random_spd_inertia(np.random.default_rng(1)))
    s = hanging_state(rot_z(psi))
    f = (0.5 + 0.087) * G
    ds = ref.derivative(p, s, f, np.zeros(3))
    assert np.max(np.abs(ds)) < 1e-12, ds
    assert ref.tension(p, s, f, np.zeros(3)) == pytest.approx(0.087 * G, rel=1e-12)


def test_lateral_offset_hover_needs_moment_m_L_g_r_cross_e3():
    """Paper offset r = (0.05, 0.05, -0.05), R = I: the cable's moment r x (-m_L g e3) is
    balanced by M = m_L g (r x e3); then the derivative vanishes."""
    p = DuckParams(**params())
    s = hanging_state(np.eye(3))
    M = 0.087 * G * np.cross(R1, E3)
    f = (0.5 + 0.087) * G
    ds = ref.derivative(p, s, f, M)
    assert np.max(np.abs(ds)) < 1e-12, ds
    # Without the balancing moment the body starts to rotate.
    assert np.linalg.norm(ref.derivative(p, s, f, np.zeros(3))[21:24]) > 1.0


# --- conservation laws -----------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1])
def test_energy_is_conserved_without_inputs(seed):
    """f = M = 0: gravity is conservative and the rigid cable does no work."""
    rng = np.random.default_rng(seed)
    p = params(offset=rng.normal(size=3) * 0.05, inertia=random_spd_inertia(rng))
    s = random_taut_state(rng)
    E0 = ref.energy(p, s)
    for _ in range(2000):   # 2 s
        s = ref.step(p, s, 0.0, np.zeros(3), 1e-3)
    drift = abs(ref.energy(p, s) - E0) / abs(E0)
    assert drift < 1e-8, f"relative energy drift {drift:.2e} (bound 1e-8)"


def test_energy_change_equals_work_of_thrust_and_moment():
    """dE/dt = f b3.v_Q + M.Omega (tension internal and workless)."""
    rng = np.random.default_rng(3)
    p = params(inertia=random_spd_inertia(rng))
    s = random_taut_state(rng)

    def inputs(t):
        return 6.0 + 2.0 * np.sin(3 * t), 1e-3 * np.array([np.cos(t), np.sin(2 * t), 0.5])

    s1, work = rk4_with_work(p, s, inputs, 5e-4, 2000)   # 1 s; the RK4 error is ~4e-10
    dE = ref.energy(p, s1) - ref.energy(p, s)
    assert abs(work) > 1.0
    assert abs(dE - work) < 1e-9 * abs(work), f"dE={dE!r} work={work!r}"


def test_momenta_are_conserved_without_gravity_and_inputs():
    """g = 0, f = M = 0: no external force or torque, so total linear momentum and the
    angular momentum about the origin (orbital terms plus the spin R J Omega) are constant."""
    rng = np.random.default_rng(4)
    p = params(offset=(0.04, -0.03, -0.06), inertia=random_spd_inertia(rng), gravity=0.0)
    s = random_taut_state(rng, rate=2.0)
    P0, H0 = ref.linear_momentum(p, s), ref.angular_momentum(p, s)

    def drift(dt):
        x = s
        for _ in range(round(1.5 / dt)):
            x = ref.step(p, x, 0.0, np.zeros(3), dt)
        return (np.linalg.norm(ref.linear_momentum(p, x) - P0) / np.linalg.norm(P0),
                np.linalg.norm(ref.angular_momentum(p, x) - H0) / np.linalg.norm(H0))

    # RK4 + projection conserve neither momentum exactly: the drift over 1.5 s is the
    # integration error, O(dt^4). Conserved by the model means: small at dt = 1e-3 and
    # falling with dt^4 (16x per halving; 8x allowed) down to the rounding floor (3000
    # steps of ~100 ops each on O(1) relative numbers).
    coarse, fine = drift(1e-3), drift(5e-4)
    floor = rounding_bound(3000 * 100)
    for c, f in zip(coarse, fine):
        assert c < 1e-7, coarse
        assert f < max(c / 8, floor), (coarse, fine)


def test_angular_momentum_about_a_point_shifts_by_the_moment_of_linear_momentum():
    """H_o = H_0 - o x P (definition of the moment of momentum)."""
    rng = np.random.default_rng(5)
    p = params()
    s = random_taut_state(rng)
    o = rng.normal(size=3)
    expected = ref.angular_momentum(p, s) - np.cross(o, ref.linear_momentum(p, s))
    assert np.allclose(ref.angular_momentum(p, s, point=o), expected, atol=1e-14)


# --- constraint and kinematics ---------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
@pytest.mark.rounding
def test_flow_is_tangent_to_the_constraint_manifold(seed):
    """d/dt |q|^2 = 0, d/dt (omega.q) = 0, R^T R_dot skew, and the rod length is kept:
    q.q_ddot = -|q_dot|^2."""
    rng = np.random.default_rng(seed)
    p = params(offset=rng.normal(size=3) * 0.05, inertia=random_spd_inertia(rng))
    s = random_taut_state(rng, rate=3.0)
    f, M = rng.uniform(0, 10), rng.normal(size=3) * 0.01
    ds = ref.derivative(p, s, f, M)
    _, _, q, omega, R, _ = ref.unpack(s)
    q_dot, omega_dot, R_dot = ds[6:9], ds[9:12], ds[12:21].reshape(3, 3)
    # q . (omega x q): a cross (2 per entry) and a dot (3) on |omega| |q|; 2x exact.
    assert abs(2 * q @ q_dot) < rounding_bound(5, 2 * np.linalg.norm(omega))
    assert abs(omega_dot @ q + omega @ q_dot) < 1e-12
    # Two 3-term products (6) and the sum on 3|Omega|, plus R's orthogonality error (measured).
    w_max = np.abs(s[21:24]).max()
    sym_tol = rounding_bound(7, 3 * w_max) + 6 * np.abs(R.T @ R - np.eye(3)).max() * w_max
    assert np.allclose(R.T @ R_dot + R_dot.T @ R, 0, rtol=0, atol=sym_tol)
    q_ddot = np.cross(omega_dot, q) + np.cross(omega, q_dot)
    assert q @ q_ddot == pytest.approx(-q_dot @ q_dot, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_newton_euler_holds_for_the_quadrotor_along_the_flow(seed):
    """Differentiating v_Q and Omega along the flow (central differences) reproduces
    m_Q a_Q = f b3 - m_Q g e3 + T q and J Omega_dot + Omega x J Omega = M + T r x q_b,
    and x_L'' = -T q/m_L - g e3."""
    rng = np.random.default_rng(10 + seed)
    p = params(offset=rng.normal(size=3) * 0.05, inertia=random_spd_inertia(rng))
    J = ref.model(p).J
    s = random_taut_state(rng, rate=2.0)
    f, M = rng.uniform(2, 10), rng.normal(size=3) * 0.01
    h = 1e-5
    sp, sm = ref.step(p, s, f, M, h), ref.step(p, s, f, M, -h)
    a_Q = (ref.quad_velocity(p, sp) - ref.quad_velocity(p, sm)) / (2 * h)
    T = ref.tension(p, s, f, M)
    _, _, q, _, R, Omega = ref.unpack(s)
    expected = (f * R[:, 2] - 0.5 * G * E3 + T * q) / 0.5
    assert np.allclose(a_Q, expected, atol=1e-6), (a_Q, expected)
    ds = ref.derivative(p, s, f, M)
    assert np.allclose(J @ ds[21:24] + np.cross(Omega, J @ Omega),
                       M + T * np.cross(p["offset"], R.T @ q), atol=1e-13)
    assert np.allclose(ds[3:6], -T * q / 0.087 - G * E3, atol=1e-12)
    x_Q_dot = (ref.quad_position(p, sp) - ref.quad_position(p, sm)) / (2 * h)
    assert np.allclose(x_Q_dot, ref.quad_velocity(p, s), atol=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_zero_offset_matches_sreenath_lee_kumar_2013(seed):
    """r = 0 gives the slung-load model of Sreenath, Lee & Kumar (CDC 2013):
    (m_Q+m_L)(a_L + g e3) = (q.f R e3 - m_Q L |q_dot|^2) q,
    m_Q L omega_dot = -q x f R e3,  J Omega_dot + Omega x J Omega = M."""
    rng = np.random.default_rng(seed)
    J = random_spd_inertia(rng)
    m_Q, m_L, L = 0.5, 0.087, 1.3
    p = DuckParams(**params(offset=(0, 0, 0), inertia=J, cable_length=L))
    s = random_taut_state(rng, rate=2.0)
    f, M = rng.uniform(0, 10), rng.normal(size=3) * 0.01
    _, _, q, omega, R, Omega = ref.unpack(s)
    q_dot = np.cross(omega, q)
    fb3 = f * R[:, 2]
    a_L = (q @ fb3 - m_Q * L * q_dot @ q_dot) * q / (m_Q + m_L) - G * E3
    omega_dot = -np.cross(q, fb3) / (m_Q * L)
    Omega_dot = np.linalg.solve(J, M - np.cross(Omega, J @ Omega))
    ds = ref.derivative(p, s, f, M)
    assert np.allclose(ds[3:6], a_L, atol=1e-12)
    assert np.allclose(ds[9:12], omega_dot, atol=1e-12)
    assert np.allclose(ds[21:24], Omega_dot, atol=1e-10)
    T = -m_L * q @ (a_L + G * E3)
    assert ref.tension(p, s, f, M) == pytest.approx(T, rel=1e-12)


def test_params_accepts_attributes_dict_principal_moments_and_matrix():
    d = params()
    a, b = ref.model(d), ref.model(DuckParams(**d))
    c = ref.model(params(inertia=np.diag(d["inertia"])))
    assert np.array_equal(a.J, np.diag(d["inertia"])) and np.array_equal(a.J, b.J)
    assert np.array_equal(a.J, c.J)


# --- projection and slack mode ---------------------------------------------------------

@pytest.mark.rounding
def test_project_returns_a_point_on_the_manifold_and_fixes_points_on_it():
    rng = np.random.default_rng(6)
    s = random_taut_state(rng)
    noisy = s + 1e-3 * rng.normal(size=24)
    x = ref.project(noisy)
    _, _, q, omega, R, _ = ref.unpack(x)
    # One projection (conftest): q . q instead of |q| costs a dot (3) instead of a norm (4).
    assert abs(q @ q - 1) < rounding_bound(8) and abs(omega @ q) < tangent_tol(np.linalg.norm(omega))
    assert np.allclose(R.T @ R, np.eye(3), rtol=0, atol=ORTHO_TOL) and np.linalg.det(R) > 0
    assert np.allclose(ref.project(s), s, atol=1e-15)


def test_slack_free_flight():
    """Slack: load falls freely, quadrotor feels only thrust and gravity, free Euler eq."""
    rng = np.random.default_rng(7)
    J = random_spd_inertia(rng)
    p = params(inertia=J)
    xs = ref.to_slack(p, random_taut_state(rng))
    f, M = 7.0, rng.normal(size=3) * 0.01
    d = ref.slack_derivative(p, xs, f, M)
    R, Omega = xs[12:21].reshape(3, 3), xs[21:24]
    assert np.array_equal(d[0:3], xs[3:6]) and np.allclose(d[3:6], -G * E3)
    assert np.array_equal(d[6:9], xs[9:12])
    assert np.allclose(d[9:12], f / 0.5 * R[:, 2] - G * E3)
    assert np.allclose(J @ d[21:24], M - np.cross(Omega, J @ Omega))


def test_to_slack_and_to_taut_are_inverse_on_taut_states():
    rng = np.random.default_rng(8)
    p = params(inertia=random_spd_inertia(rng))
    s = random_taut_state(rng)
    assert np.allclose(ref.to_taut(p, ref.to_slack(p, s)), s, atol=1e-14)


def slack_state_at_the_guard(rng, p):
    """A slack state with |x_L - x_S| = L and the load separating (v_rel > 0)."""
    xs = ref.to_slack(p, random_taut_state(rng, rate=2.0))
    x_L, v_L, x_Q, v_Q, R, Omega = ref.unpack_slack(xs)
    q = (x_L - x_Q - R @ np.asarray(p["offset"])) / p["cable_length"]
    return ref.pack(x_L, v_L + 1.5 * q, x_Q, v_Q, R, Omega)


def system_angular_momentum(p, xs):
    """Slack-layout angular momentum about the system CoM (world, kg m^2/s)."""
    m_Q, m_L = p["quad_mass"], p["load_mass"]
    J = ref.model(p).J
    x_L, v_L, x_Q, v_Q, R, Omega = ref.unpack_slack(xs)
    c = (m_L * x_L + m_Q * x_Q) / (m_L + m_Q)
    return m_L * np.cross(x_L - c, v_L) + m_Q * np.cross(x_Q - c, v_Q) + R @ J @ Omega


def kinetic_energy(p, xs):
    J = ref.model(p).J
    _, v_L, _, v_Q, _, Omega = ref.unpack_slack(xs)
    return 0.5 * (p["load_mass"] * v_L @ v_L + p["quad_mass"] * v_Q @ v_Q + Omega @ J @ Omega)


@pytest.mark.parametrize("e", [0.0, 0.5, 1.0])
@pytest.mark.rounding
def test_impact_conserves_momenta_and_loses_the_stated_kinetic_energy(e):
    """The cable impulse is internal and acts along the line through the load and S:
    linear momentum and angular momentum about the CoM are conserved; the separating
    speed becomes -e v_rel; KE drops by (1 - e^2) v_rel^2 / (2 (1/m_L + 1/m_Q + c.J^-1 c))."""
    rng = np.random.default_rng(9)
    p = params(inertia=random_spd_inertia(rng))
    m = ref.model(p)
    xs = slack_state_at_the_guard(rng, p)
    after, P = ref.impact(p, xs, restitution=e)

    def momentum(x):
        return p["load_mass"] * x[3:6] + p["quad_mass"] * x[9:12]

    # Sizes: velocities (|v_L| + |v_Q| + |Omega|), positions, and the momenta built on them.
    x_L, v_L, x_Q, v_Q, _, Omega = ref.unpack_slack(xs)
    vel = np.linalg.norm(v_L) + np.linalg.norm(v_Q) + np.linalg.norm(Omega) * np.linalg.norm(m.r)
    mass = p["load_mass"] + p["quad_mass"]
    # The impulse's velocity updates (2 each) and the momentum sums (3): 7 ops on m |v|.
    assert np.allclose(momentum(after), momentum(xs), rtol=0, atol=rounding_bound(7, mass * vel))
    # Plus the positions' cross products (3) and R J Omega (6): 16 ops on m |x| |v| + |J Omega|.
    l_mag = mass * (np.linalg.norm(x_L) + np.linalg.norm(x_Q)) * vel + np.linalg.norm(m.J @ Omega)
    assert np.allclose(system_angular_momentum(p, after), system_angular_momentum(p, xs),
                       rtol=0, atol=rounding_bound(16, l_mag))

    def v_rel(x):
        x_L, v_L, x_Q, v_Q, R, Omega = ref.unpack_slack(x)
        q = (x_L - x_Q - R @ m.r) / m.L
        return q @ (v_L - v_Q - R @ np.cross(Omega, m.r)), q, R

    v0, q, R = v_rel(xs)
    # v_rel: q (6 ops), v_S (9), the difference and dot (6): 21 ops on vel, both sides.
    assert v_rel(after)[0] == pytest.approx(-e * v0, abs=2 * rounding_bound(21, vel))
    c = np.cross(m.r, R.T @ q)
    D = 1 / m.m_L + 1 / m.m_Q + c @ np.linalg.solve(m.J, c)
    loss = kinetic_energy(p, xs) - kinetic_energy(p, after)
    # Two kinetic energies (½ m v² twice and ½ ΩᵀJΩ: 14 ops each) and the closed form
    # (D by a solve: 15, 5 more): 48 ops on m vel² + |Omega||J Omega|.
    e_mag = mass * vel**2 + np.linalg.norm(Omega) * np.linalg.norm(m.J @ Omega)
    assert loss == pytest.approx((1 - e**2) * v0**2 / (2 * D), abs=rounding_bound(48, e_mag))
    # P in the impact map and here: v_rel (21 ops) and D (a 3x3 solve, whose relative error is
    # cond(J) times a few eps, plus 10 ops): both sides, relative.
    assert P == pytest.approx((1 + e) * v0 / D, rel=2 * rounding_bound(31 + 3 * np.linalg.cond(m.J)))
    if e == 0.0:   # inelastic: the relative velocity is now perpendicular, so the
        # taut embedding loses nothing
        assert np.allclose(ref.to_slack(p, ref.to_taut(p, after)), after, atol=1e-13)


@pytest.mark.parametrize("seed", range(5))
def test_agrees_with_the_corrected_paper_form_eq_7_to_11(seed):
    """The Newton-Euler reference equals eq. 7-11 as corrected in equations.md §2
    (A [a_L + g e3; Omega_dot] = G u_par + d + [0; M - Omega x J Omega], eq. 10 for
    omega_dot), at random states with random parameters."""
    rng = np.random.default_rng(100 + seed)
    J, r = random_spd_inertia(rng), rng.normal(size=3) * 0.1
    m_Q, m_L, L = rng.uniform(0.2, 2), rng.uniform(0.05, 1), rng.uniform(0.3, 2)
    p = params(offset=r, inertia=J, quad_mass=m_Q, load_mass=m_L, cable_length=L)
    s = random_taut_state(rng, rate=3.0)
    f, M = rng.uniform(0, 15), rng.normal(size=3) * 0.02
    _, _, q, omega, R, Omega = ref.unpack(s)
    hat, I3 = ref.hat, np.eye(3)
    q_b = R.T @ q
    u = f / (m_Q * L) * R[:, 2]
    u_par, u_perp = (u @ q) * q, -hat(q) @ hat(q) @ u
    sc = q_b @ hat(Omega) @ hat(Omega) @ r - L * omega @ omega
    A = np.block([[m_L * I3 + m_Q * np.outer(q, q), m_Q * np.outer(q, q_b) @ hat(r)],
                  [-m_Q * hat(r) @ np.outer(q_b, q),
                   J + m_Q * np.outer(hat(r) @ q_b, hat(r) @ q_b)]])
    G1, G2 = m_Q * L * np.outer(q, q), -m_Q * L * hat(r) @ np.outer(q_b, q)
    rhs = np.concatenate([G1 @ u_par + m_Q * sc * q,
                          G2 @ u_par - m_Q * sc * hat(r) @ q_b + M - np.cross(Omega, J @ Omega)])
    z = np.linalg.solve(A, rhs)
    a_L, Omega_dot = z[:3] - G * E3, z[3:]
    omega_dot = -hat(q) @ u_perp + hat(q) @ (z[:3] - R @ (hat(Omega) @ hat(Omega)
                                                          + hat(Omega_dot)) @ r) / L
    ds = ref.derivative(p, s, f, M)
    assert np.allclose(ds[3:6], a_L, rtol=0, atol=1e-12 * np.abs(a_L).max())
    assert np.allclose(ds[21:24], Omega_dot, rtol=0, atol=1e-12 * np.abs(Omega_dot).max())
    assert np.allclose(ds[9:12], omega_dot, rtol=0, atol=1e-12 * np.abs(omega_dot).max())
