"""Checks of the NumPy reference controllers (offsetquad.reference, control.md §1-§5).

The flat feed-forward is checked against central differences of itself and against the
reference dynamics; the controllers against closed-form equilibria, the exact reference
trajectory and each other (C_O = C_Z when r = 0).
"""

import numpy as np
import pytest
from conftest import FRAME_ORTHO_TOL, R1, random_taut_state, rounding_bound

from offsetquad import reference as ref

G = 9.81
E1, E3 = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
M_Q, M_L = 0.5, 0.087


def params(offset=R1, inertia=(2.32e-3, 2.32e-3, 0.4e-3)):
    return dict(quad_mass=M_Q, load_mass=M_L, inertia=inertia, cable_length=1.0,
                offset=offset, gravity=G)


def traj(frequency=0.3):
    return lambda t: ref.circle(t, frequency=frequency)


def flat_state(d):
    """The taut state the flat feed-forward describes."""
    return ref.pack(d["x_L"], d["v_L"], d["q_d"], d["omega_d"], d["R_d"], d["Omega_d"])


def central(fn, t, h=1e-4):
    return (fn(t + h) - fn(t - h)) / (2 * h)


# --- trajectory and flat feed-forward --------------------------------------------------

def test_circle_rows_are_successive_derivatives():
    t = 0.77
    for n in range(6):
        fd = central(lambda x: ref.circle(x)[n], t, h=1e-5)
        assert np.allclose(fd, ref.circle(t)[n + 1], rtol=1e-7, atol=1e-7), n
    assert np.allclose(ref.circle(0.0)[0], 0.0)


@pytest.mark.parametrize("offset", [R1, (0, 0, 0)])
def test_flat_load_attitude_derivatives_match_central_differences(offset):
    """q_d = -(a_L + g e3)/|a_L + g e3|: q_d_dot, q_d_ddot are its exact derivatives."""
    p = params(offset)

    def flat(t):
        return ref.flat_reference(p, ref.circle(t))

    t = 1.3
    d = flat(t)
    assert np.allclose(central(lambda x: flat(x)["q_d"], t), d["q_d_dot"], atol=1e-7)
    assert np.allclose(central(lambda x: flat(x)["q_d_dot"], t), d["q_d_ddot"], atol=1e-7)
    assert np.allclose(d["omega_d"], np.cross(d["q_d"], d["q_d_dot"]))


@pytest.mark.parametrize("t", [0.0, 1.3, 2.9])
def test_zero_offset_flat_attitude_rates_are_exact_derivatives(t):
    """With r = 0 the flat map is exact: hat(Omega_d) = R_d^T dR_d/dt and Omega_d_dot is
    the derivative of Omega_d (central differences, step 1e-4 s)."""
    p = params(R1)

    def flat(x):
        return ref.flat_reference(p, ref.circle(x), zero_offset=True)

    d = flat(t)
    R_dot = central(lambda x: flat(x)["R_d"], t)
    assert np.allclose(ref.vee(d["R_d"].T @ R_dot), d["Omega_d"], atol=1e-6)
    assert np.allclose(central(lambda x: flat(x)["Omega_d"], t), d["Omega_d_dot"], atol=1e-6)
    assert np.linalg.norm(d["Omega_d"]) > 1.0   # not trivially zero


@pytest.mark.rounding
def test_offset_flat_map_is_the_low_angular_acceleration_approximation():
    """With r != 0, R_d solves b3 x F = 0 with (R_d r)'' ~ R_d hat(Omega_d)^2 r (eq. 17-18),
    R_d keeps yaw 0 (b2 . e1 = 0), and Omega_d is close to, but not exactly, the derivative
    of R_d (the dropped Omega_dot terms)."""
    p = params(R1)

    def flat(x):
        return ref.flat_reference(p, ref.circle(x))

    t = 1.3
    d = flat(t)
    R_d, Om = d["R_d"], d["Omega_d"]
    assert np.allclose(R_d.T @ R_d, np.eye(3), rtol=0, atol=FRAME_ORTHO_TOL) and np.linalg.det(R_d) > 0
    assert abs(R_d[:, 1] @ E1) < FRAME_ORTHO_TOL
    x_S_ddot = d["a_L"] - d["q_d_ddot"]               # L = 1
    F = M_Q * (x_S_ddot - R_d @ ref.hat(Om) @ ref.hat(Om) @ np.array(R1) + G * E3) \
        + M_L * (d["a_L"] + G * E3)
    assert np.linalg.norm(np.cross(F, R_d[:, 2])) < 1e-12 * np.linalg.norm(F)
    # F here and in flat_reference: ~6 ops each on terms of size |F| (the R hat hat r term is
    # ~|Omega|^2 |r| << |F|), the norm 4: 16 ops relative to |F|.
    assert d["thrust_d"] == pytest.approx(np.linalg.norm(F), rel=rounding_bound(16))
    true_rate = ref.vee(R_d.T @ central(lambda x: flat(x)["R_d"], t))
    gap = np.linalg.norm(true_rate - Om)
    assert 1e-4 < gap < 0.05 * np.linalg.norm(Om), gap


def test_zero_offset_flat_inputs_reproduce_the_reference_through_the_dynamics():
    """r = 0: feeding the flat state and inputs (thrust_d, moment_d) to the reference
    dynamics gives back x_L^d'', the load attitude acceleration and Omega_d_dot."""
    p = params((0, 0, 0))
    d = ref.flat_reference(p, ref.circle(2.1))
    ds = ref.derivative(p, flat_state(d), d["thrust_d"], d["moment_d"])
    assert np.allclose(ds[3:6], d["a_L"], atol=1e-12)
    assert np.allclose(ds[9:12], np.cross(d["q_d"], d["q_d_ddot"]), atol=1e-12)
    assert np.allclose(ds[21:24], d["Omega_d_dot"], atol=1e-9)
    T = ref.tension(p, flat_state(d), d["thrust_d"], d["moment_d"])
    assert T == pytest.approx(M_L * np.linalg.norm(d["a_L"] + G * E3), rel=1e-12)


# --- errors ----------------------------------------------------------------------------

@pytest.mark.rounding
def test_configuration_errors_closed_forms():
    """e_R = sin(phi) n for R = R_c exp(phi hat(n)); e_q = -q_c when q is perpendicular
    to q_c; e_Omega = Omega - R^T R_c Omega_c; all zero on the command."""
    n = np.array([1.0, 2.0, -2.0]) / 3
    phi = 0.4
    K = ref.hat(n)
    R = np.eye(3) + np.sin(phi) * K + (1 - np.cos(phi)) * K @ K
    q, q_c = -E3, E1
    s = ref.pack(np.ones(3), np.zeros(3), q, np.zeros(3), R, np.array([0.1, 0.2, 0.3]))
    Omega_c = np.array([0.3, -0.1, 0.2])
    e = ref.errors(s, np.zeros(3), np.ones(3), q_c, np.zeros(3), np.eye(3), Omega_c)
    assert np.allclose(e["e_R"], np.sin(phi) * n, atol=1e-15)
    assert np.allclose(e["e_q"], -q_c) and np.allclose(e["e_qdot"], 0)
    assert np.allclose(e["e_Omega"], np.array([0.1, 0.2, 0.3]) - R.T @ Omega_c)
    assert np.allclose(e["e_x"], 1) and np.allclose(e["e_v"], -1)
    on = ref.errors(s, np.ones(3), np.zeros(3), q, np.zeros(3), R, s[21:24])
    # R_c^T R vs R^T R_c (3-term dots each, 6) and R^T R_c Omega_c (3 more on |Omega| < 1).
    assert all(np.allclose(v, 0, rtol=0, atol=rounding_bound(6)) for v in on.values())


# --- controllers -----------------------------------------------------------------------

@pytest.mark.rounding
def test_offset_controller_at_hover_returns_the_equilibrium_inputs():
    """At rest under the hover point with R = I the controller asks for f = (m_Q+m_L) g
    and the moment m_L g (r x e3) that balances the cable (equations.md §2)."""
    p = params(R1)
    c = ref.OffsetController(p, traj(0.0))
    f, M = c.compute(0.0, ref.pack(np.zeros(3), np.zeros(3), -E3, np.zeros(3), np.eye(3),
                                   np.zeros(3)))
    # f = F . b3, F a sum of ~6 terms of size (m_Q + m_L) g, the dot 3: ~10 ops relative.
    assert f == pytest.approx((M_Q + M_L) * G, rel=rounding_bound(10))
    assert np.allclose(M, M_L * G * np.cross(R1, E3), atol=1e-15)
    assert np.allclose(ref.derivative(p, ref.pack(np.zeros(3), np.zeros(3), -E3, np.zeros(3),
                                                  np.eye(3), np.zeros(3)), f, M), 0,
                       atol=1e-13)


def test_zero_offset_controller_on_the_exact_reference_is_inverse_dynamics():
    """r = 0, state on the flat reference: zero errors, and (f, M) = (thrust_d, moment_d)."""
    p = params((0, 0, 0))
    t = 0.9
    d = ref.flat_reference(p, ref.circle(t))
    for C in (ref.OffsetController, ref.ZeroOffsetController):
        c = C(p, traj())
        f, M = c.compute(t, flat_state(d))
        assert f == pytest.approx(d["thrust_d"], rel=1e-12)
        assert np.allclose(M, d["moment_d"], rtol=0, atol=1e-12)
        assert all(np.linalg.norm(v) < 1e-12 for v in c.errors.values()), c.errors


@pytest.mark.parametrize("offset, frequency, dt, bound",
                         [((0, 0, 0), 0.3, 2e-3, 1e-4), (R1, 0.0, 4e-3, 1e-13)])
def test_controller_holds_the_errors_near_zero_from_the_reference(offset, frequency, dt, bound):
    """Starting on the flat reference (exact when r = 0 or f = 0), 2 s of closed loop keep
    the load error at the zero-order-hold level (O(dt): 3.3e-5 m at dt = 2 ms) or, at
    hover, at rounding."""
    p = params(offset)
    c = ref.OffsetController(p, traj(frequency))
    s0 = flat_state(ref.flat_reference(p, c.traj_fn(0.0)))
    res = ref.simulate(p, c, 2.0, dt, initial_state=s0)
    assert res["load_error"].max() < bound, res["load_error"].max()
    assert max(np.abs(v).max() for v in c.errors.values()) < 10 * bound, c.errors


def test_offset_and_zero_offset_controllers_agree_when_r_is_zero():
    """With r = 0, C_O reduces to C_Z (control.md §4) over a sequence of calls (W2 memory)."""
    rng = np.random.default_rng(0)
    p = params((0, 0, 0), inertia=(2e-3, 3e-3, 1e-3))
    c_o, c_z = ref.OffsetController(p, traj()), ref.ZeroOffsetController(p, traj())
    for k in range(5):
        s = random_taut_state(rng, below=True)
        t = 0.37 * k
        f_o, M_o = c_o.compute(t, s)
        f_z, M_z = c_z.compute(t, s)
        # Same NumPy arithmetic on both sides, and every offset term is an exact zero (r = 0
        # enters only through products and cross products), so the two agree to the bit; the
        # bounds below only allow NumPy to sum in another order on another CPU (10 ops).
        assert f_o == pytest.approx(f_z, rel=rounding_bound(10))
        assert np.allclose(M_o, M_z, rtol=rounding_bound(10), atol=rounding_bound(10, np.abs(M_z).max()))


def test_w2_memory_is_used_after_the_first_call_and_cleared_by_reset():
    """C_O's Step 2 uses W2c of the previous call, so the same (t, s) can give a different
    command on the second call; reset() restores the first-call behaviour."""
    rng = np.random.default_rng(1)
    p = params(R1)
    c = ref.OffsetController(p, traj())
    s = random_taut_state(rng, below=True)
    first = c.compute(0.5, s)
    second = c.compute(0.5, s)
    c.reset()
    again = c.compute(0.5, s)
    assert first[0] == again[0] and np.array_equal(first[1], again[1])
    assert first[0] != pytest.approx(second[0], rel=1e-9)


def test_paper_initial_state():
    s = ref.paper_initial_state()
    x_L, v_L, q, omega, R, Omega = ref.unpack(s)
    assert np.array_equal(x_L, [-1, -1, 1]) and np.array_equal(q, [-1, 0, 0])
    assert np.allclose(R.T @ R, np.eye(3)) and np.allclose(R @ E1, E1)
    assert np.degrees(np.arccos(R[:, 2] @ E3)) == pytest.approx(30.0)
    assert not v_L.any() and not omega.any() and not Omega.any()


def test_simulate_records_and_final_error_is_the_mean_over_the_last_5_s():
    p = params(R1)
    hover = ref.pack(np.array([0.3, 0, 0]), np.zeros(3), -E3, np.zeros(3), np.eye(3),
                     np.zeros(3))

    class Hold:
        traj_fn = staticmethod(traj(0.0))

        def compute(self, t, s):
            return (M_Q + M_L) * G, M_L * G * np.cross(R1, E3)

    res = ref.simulate(p, Hold(), 6.0, 0.02, initial_state=hover)
    assert res["states"].shape == (301, 24) and res["t"][-1] == pytest.approx(6.0)
    assert np.allclose(res["states"], hover, atol=1e-10)
    assert np.allclose(res["load_error"], 0.3)
    assert res["final_error"] == pytest.approx(0.3)


def closed_loop(p, C, seed):
    """A random state, C's command there, and the plant's response to it."""
    rng = np.random.default_rng(seed)
    c = C(p, traj())
    s = random_taut_state(rng, below=True)
    c.compute(0.4, s)                 # fill the W2 memory
    f, M = c.compute(0.4 + 1e-3, s)
    return c, s, f, M, ref.derivative(p, s, f, M)


@pytest.mark.parametrize("seed", range(3))
def test_steps_2_and_5_invert_eq_7(seed):
    """Eq. 7 (matrices of equations.md §2) under C_O's command, with X = a_L + g e3 and
    u_par_actual = (f/(m_Q L)) (b3.q) q what the thrust really delivers along q:
    row 1 along q (Step 2): q.(A11 (X - W1) + A12 (Omega_dot - W2)) = q.G1 (u_par_actual - u_par)
    row 2 (Step 5):         A21 (X - W1) + A22 (Omega_dot - W2c) = G2 (u_par_actual - u_par)."""
    p = params(R1, inertia=(2e-3, 3e-3, 1e-3))
    c, s, f, M, ds = closed_loop(p, ref.OffsetController, seed)
    k = c.internals
    _, _, q, _, R, _ = ref.unpack(s)
    hat, r, J = ref.hat, np.array(R1), np.diag([2e-3, 3e-3, 1e-3])
    q_b = R.T @ q
    A21 = -M_Q * hat(r) @ np.outer(q_b, q)
    A22 = J + M_Q * np.outer(hat(r) @ q_b, hat(r) @ q_b)
    G2 = -M_Q * 1.0 * hat(r) @ np.outer(q_b, q)
    u_par_actual = f / M_Q * (R[:, 2] @ q) * q
    lhs = A21 @ (ds[3:6] + G * E3 - k["W1"]) + A22 @ (ds[21:24] - k["W2c"])
    assert np.allclose(lhs, G2 @ (u_par_actual - k["u_par"]), atol=1e-12), lhs
    A11 = M_L * np.eye(3) + M_Q * np.outer(q, q)
    A12 = M_Q * np.outer(q, q_b) @ hat(r)
    G1 = M_Q * 1.0 * np.outer(q, q)
    row1 = q @ (A11 @ (ds[3:6] + G * E3 - k["W1"]) + A12 @ (ds[21:24] - k["W2"]))
    assert row1 == pytest.approx(q @ G1 @ (u_par_actual - k["u_par"]), abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_step_3_gives_the_designed_load_attitude_closed_loop(seed):
    """Eq. 10 under C_O, up to the part of the thrust vector the attitude has not yet
    delivered (hat(q)^2 (u - v/(m_Q L))): q_ddot_perp = -k_q e_q - k_w e_qdot
    + <q, q_c x q_d_dot> (q x q_dot) + (q_c x q_d_ddot) x q + (1/L) hat(q)^2 R hat(Omega_dot) r,
    the last term being the one the paper drops (low angular acceleration)."""
    p = params(R1)
    c, s, f, M, ds = closed_loop(p, ref.OffsetController, seed)
    k, e, d = c.internals, c.errors, c.internals["reference"]
    _, _, q, omega, R, _ = ref.unpack(s)
    q_dot = np.cross(omega, q)
    hq2 = ref.hat(q) @ ref.hat(q)
    q_ddot = np.cross(ds[9:12], q) + np.cross(omega, q_dot)
    q_ddot_perp = -hq2 @ q_ddot
    undelivered = hq2 @ (f / M_Q * R[:, 2] - k["v"] / M_Q)    # L = 1
    q_c = k["q_c"]
    designed = (-16.0 * e["e_q"] - 6.0 * e["e_qdot"]
                + (q @ np.cross(q_c, d["q_d_dot"])) * np.cross(q, q_dot)
                + np.cross(np.cross(q_c, d["q_d_ddot"]), q)
                + hq2 @ R @ np.cross(ds[21:24], R1))
    assert np.allclose(q_ddot_perp - undelivered, designed, atol=1e-11)


def test_jets_match_symbolic_taylor_coefficients():
    """Jet arithmetic (Cauchy products, a^alpha, normalisation, derivative) against sympy's
    series of v(t)/|v(t)| for v = (cos t, 2 sin t, 1 + t^2) at t = 0.3."""
    import sympy as sp
    t = sp.symbols("t")
    t0, K = 0.3, 4
    v = sp.Matrix([sp.cos(t), 2 * sp.sin(t), 1 + t**2])
    u = v / sp.sqrt(v.dot(v))
    expected = np.array([[float(sp.diff(u[i], t, k).subs(t, t0)) / float(sp.factorial(k))
                          for i in range(3)] for k in range(K + 1)])
    derivs = np.array([[float(sp.diff(v[i], t, k).subs(t, t0)) for i in range(3)]
                       for k in range(K + 1)])
    jet = ref.jnormalize(ref.Jet.from_derivatives(derivs))
    assert np.allclose(jet.c, expected, rtol=1e-12, atol=1e-12)
    u0_ddot = float(sp.diff(u[0], t, 2).subs(t, t0))
    assert jet.d().d().derivative(0)[0] == pytest.approx(u0_ddot, rel=1e-12)
    assert jet.derivative(2)[0] == pytest.approx(u0_ddot, rel=1e-12)
    # vector-times-scalar order does not matter
    s = ref.jdot(jet, jet)
    assert np.allclose((jet * s).c, (s * jet).c)
