"""Small helpers (hat/vee, parameters, state layout) and the taut cable: Newton-Euler with
the tension as a Lagrange multiplier, RK4."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

E1 = np.array([1.0, 0.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])


def hat(a):
    """Skew matrix with ``hat(a) @ b == a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def cross(a, b):
    """``a x b`` for 3-vectors (much cheaper than ``np.cross`` on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def vee(S):
    """Inverse of :func:`hat`, applied to the skew part: ``vee((S - S^T)/2)``."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


@dataclass(frozen=True)
class Model:
    """Physical parameters as plain floats and arrays (SI units, body frame for J and r)."""

    m_Q: float
    m_L: float
    J: np.ndarray   # (3, 3) quadrotor inertia, body frame
    L: float
    r: np.ndarray   # (3,) offset CoM -> suspension point, body frame
    g: float


def model(p) -> Model:
    """Read parameters from an ``offsetquad.Params``-like object or a dict."""
    if isinstance(p, Model):
        return p
    get = p.__getitem__ if isinstance(p, dict) else lambda k: getattr(p, k)
    J = np.asarray(get("inertia"), dtype=float)
    if J.shape == (3,):
        J = np.diag(J)
    return Model(m_Q=float(get("quad_mass")), m_L=float(get("load_mass")), J=J,
                 L=float(get("cable_length")),
                 r=np.asarray(get("offset"), dtype=float).reshape(3), g=float(get("gravity")))


def unpack(s):
    """Taut state (24,) -> ``x_L, v_L, q, omega, R (3x3), Omega``."""
    s = np.asarray(s, dtype=float)
    return s[0:3], s[3:6], s[6:9], s[9:12], s[12:21].reshape(3, 3), s[21:24]


def unpack_slack(xs):
    """Slack state (24,) -> ``x_L, v_L, x_Q, v_Q, R (3x3), Omega``."""
    return unpack(xs)   # same slicing, different meaning of entries 6..11


def pack(a, b, c, d, R, Omega):
    """Inverse of :func:`unpack` / :func:`unpack_slack` (R flattened row-major)."""
    return np.concatenate([a, b, c, d, np.asarray(R).reshape(9), Omega]).astype(float)


def _newton_euler(m: Model, s, thrust, moment, external=None):
    """Solve for ``a_L, a_Q`` (world, m/s^2), ``Omega_dot`` (body, rad/s^2) and ``T`` (N).

    Unknowns z = [a_L, a_Q, Omega_dot, T]; equations::

        m_L a_L + T q               = -m_L g e3                    (load, Newton)
        m_Q a_Q - T q               = f b3 - m_Q g e3              (quad, Newton)
        J Omega_dot - T (r x q_b)   = M - Omega x J Omega          (quad, Euler about CoM)
        q.(a_L - a_S)               = -L |q_dot|^2                 (|x_L - x_S| = L, twice
                                                                    differentiated)
    with ``a_S = a_Q + R (hat(Omega)^2 + hat(Omega_dot)) r`` and ``q_b = R^T q``.
    The cable pulls the load by ``-T q`` and the quadrotor, at ``S``, by ``+T q``.
    ``external = (F_Q, M_e, F_L)`` (issue 16) adds a force on the quadrotor (N, world), a
    moment on it (N m, body) and a force on the load (N, world) to the right-hand sides.
    """
    _, _, q, omega, R, Omega = unpack(s)
    M = np.asarray(moment, dtype=float)
    q_dot = cross(omega, q)
    c = cross(m.r, R.T @ q)                      # moment arm of T q about the CoM, body
    centripetal = R @ cross(Omega, cross(Omega, m.r))   # R hat(Omega)^2 r
    I3 = np.eye(3)

    A = np.zeros((10, 10))
    b = np.zeros(10)
    A[0:3, 0:3] = m.m_L * I3
    A[0:3, 9] = q
    b[0:3] = -m.m_L * m.g * E3
    A[3:6, 3:6] = m.m_Q * I3
    A[3:6, 9] = -q
    b[3:6] = thrust * R[:, 2] - m.m_Q * m.g * E3
    A[6:9, 6:9] = m.J
    A[6:9, 9] = -c
    b[6:9] = M - cross(Omega, m.J @ Omega)
    # q.R(Omega_dot x r) = c.Omega_dot, so the constraint row is [q, -q, -c, 0].
    A[9, 0:3] = q
    A[9, 3:6] = -q
    A[9, 6:9] = -c
    b[9] = -m.L * (q_dot @ q_dot) + q @ centripetal
    if external is not None:
        F_Q, M_e, F_L = (np.asarray(x, dtype=float) for x in external)
        b[0:3] += F_L
        b[3:6] += F_Q
        b[6:9] += M_e
    z = np.linalg.solve(A, b)
    a_L, a_Q, Omega_dot, T = z[0:3], z[3:6], z[6:9], z[9]
    a_S = a_Q + centripetal + R @ cross(Omega_dot, m.r)
    return a_L, a_Q, Omega_dot, T, a_S


def derivative(p, s, thrust, moment, external=None):
    """Time derivative (24,) of the taut state ``s`` under thrust ``f`` (N, along b3 = R e3)
    and body moment ``M`` (N m).

    ``q_ddot = (a_L - a_S)/L``, ``omega_dot = q x q_ddot``, ``q_dot = omega x q``,
    ``R_dot = R hat(Omega)`` (eq. 8-9); accelerations from :func:`_newton_euler`.
    """
    m = model(p)
    _, v_L, q, omega, R, Omega = unpack(s)
    a_L, _, Omega_dot, _, a_S = _newton_euler(m, s, thrust, moment, external)
    q_ddot = (a_L - a_S) / m.L
    return pack(v_L, a_L, cross(omega, q), cross(q, q_ddot), R @ hat(Omega), Omega_dot)


def tension(p, s, thrust, moment):
    """Cable tension T (N, positive pulls) for the taut state ``s`` and the inputs."""
    return float(_newton_euler(model(p), s, thrust, moment)[3])


def quad_position(p, s):
    """Quadrotor CoM position ``x_Q = x_L - L q - R r`` (world, m), eq. 1."""
    m = model(p)
    x_L, _, q, _, R, _ = unpack(s)
    return x_L - m.L * q - R @ m.r


def quad_velocity(p, s):
    """Quadrotor CoM velocity ``v_Q = v_L - L q_dot - R hat(Omega) r`` (world, m/s)."""
    m = model(p)
    _, v_L, q, omega, R, Omega = unpack(s)
    return v_L - m.L * cross(omega, q) - R @ cross(Omega, m.r)


def energy(p, s):
    """Total energy (J): kinetic (eq. 2) plus gravitational potential (eq. 3)."""
    m = model(p)
    x_L, v_L, _, _, _, Omega = unpack(s)
    x_Q, v_Q = quad_position(m, s), quad_velocity(m, s)
    kinetic = 0.5 * (m.m_Q * v_Q @ v_Q + m.m_L * v_L @ v_L + Omega @ m.J @ Omega)
    return float(kinetic + m.g * (m.m_Q * x_Q[2] + m.m_L * x_L[2]))


def hover_state(p, x_load=None, yaw=0.0):
    """The load hanging still straight below the suspension point (``q = -e3``, everything at
    rest), the quadrotor level with heading ``yaw`` (rad): ``R = R_z(yaw)``. ``x_load`` is the
    load position (world, m; default the origin). Returns a taut state (24,)."""
    x_L = np.zeros(3) if x_load is None else np.asarray(x_load, dtype=float).reshape(3)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    zero = np.zeros(3)
    return pack(x_L, zero, -E3, zero, R, zero)


def linear_momentum(p, s):
    """Total linear momentum ``m_Q v_Q + m_L v_L`` (world, kg m/s)."""
    m = model(p)
    return m.m_Q * quad_velocity(m, s) + m.m_L * s[3:6]


def angular_momentum(p, s, point=None):
    """Total angular momentum about ``point`` (world, default the origin; kg m^2/s):
    ``m_L (x_L - o) x v_L + m_Q (x_Q - o) x v_Q + R J Omega``."""
    m = model(p)
    o = np.zeros(3) if point is None else np.asarray(point, dtype=float)
    x_L, v_L, _, _, R, Omega = unpack(s)
    return (m.m_L * cross(x_L - o, v_L)
            + m.m_Q * cross(quad_position(m, s) - o, quad_velocity(m, s))
            + R @ m.J @ Omega)


def nearest_rotation(R):
    """Closest rotation to ``R`` in the Frobenius norm (polar factor, det fixed to +1)."""
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def project(s):
    """Project a taut state onto the manifold: |q| = 1, omega . q = 0, R in SO(3)."""
    x_L, v_L, q, omega, R, Omega = unpack(s)
    q = q / np.linalg.norm(q)
    return pack(x_L, v_L, q, omega - (omega @ q) * q, nearest_rotation(R), Omega)


def rk4(f, s, dt):
    k1 = f(s)
    k2 = f(s + 0.5 * dt * k1)
    k3 = f(s + 0.5 * dt * k2)
    k4 = f(s + dt * k3)
    return s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def step(p, s, thrust, moment, dt, external=None):
    """One classic RK4 step of length ``dt`` (s) in the 24-dim embedding, inputs (and the
    ``external`` forces of :func:`_newton_euler`) held constant, followed by :func:`project`."""
    m = model(p)
    s = np.asarray(s, dtype=float)
    return project(rk4(lambda x: derivative(m, x, thrust, moment, external), s, dt))

