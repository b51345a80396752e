"""Plain-NumPy reference of the offset quadrotor-load model and its paper controllers.

This module is the readable definition of what offsetquad computes, written independently
of the Rust core so that the core can be checked against it. It is slow and validates
little: it is a reference, not an API.

Conventions (``/work/shared/spec/equations.md`` §1; paper Zeng & Sreenath, Table I):

- World frame z up, gravity ``-g e3``; SI units throughout (m, s, kg, N, N m, rad).
- ``R`` maps body vectors to world vectors; ``Omega`` is the quadrotor angular velocity in
  the body frame; ``r`` the offset from the quadrotor CoM to the suspension point ``S``,
  body frame.
- ``q`` is the unit vector from ``S`` to the load (world); ``omega`` the load angular
  velocity (world), ``q_dot = omega x q``, ``omega . q = 0``.
- Geometry (eq. 1): ``x_Q = x_L - L q - R r``.
- Taut state ``(24,)``: ``x_L(3) v_L(3) q(3) omega(3) R(9, row-major) Omega(3)``.
- Slack state ``(24,)``: ``x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)``.

The taut dynamics are derived here as Newton-Euler with the cable tension as a Lagrange
multiplier (one 10x10 linear solve), not from the paper's eq. 7-11, so that agreement with
an implementation of eq. 7-11 is a real check.

Parameters ``p`` may be any object with attributes ``quad_mass, load_mass, inertia,
cable_length, offset, gravity`` (such as ``offsetquad.Params``) or a dict with those keys.
``inertia`` is three principal moments or a 3x3 matrix (body frame, kg m^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

E1 = np.array([1.0, 0.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])

__all__ = [
    "hat", "vee", "cross", "unpack", "pack", "unpack_slack", "model",
    "derivative", "tension", "quad_position", "quad_velocity", "energy",
    "linear_momentum", "angular_momentum", "project", "step",
    "slack_derivative", "to_slack", "to_taut", "impact",
    "circle", "flat_reference", "errors", "DEFAULT_GAINS",
    "OffsetController", "ZeroOffsetController", "paper_initial_state", "simulate",
]


# ---------------------------------------------------------------------------------------
# Small helpers: hat/vee, parameters, state layout
# ---------------------------------------------------------------------------------------

def hat(a):
    """Skew matrix with ``hat(a) @ b == a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def cross(a, b):
    """``a x b`` for 3-vectors (much cheaper than ``np.cross`` on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def vee(S):
    """Inverse of :func:`hat` (of the skew part of ``S``)."""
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


# ---------------------------------------------------------------------------------------
# Taut cable: Newton-Euler with the tension as a Lagrange multiplier
# ---------------------------------------------------------------------------------------

def _newton_euler(m: Model, s, thrust, moment):
    """Solve for ``a_L, a_Q`` (world, m/s^2), ``Omega_dot`` (body, rad/s^2) and ``T`` (N).

    Unknowns z = [a_L, a_Q, Omega_dot, T]; equations::

        m_L a_L + T q               = -m_L g e3                    (load, Newton)
        m_Q a_Q - T q               = f b3 - m_Q g e3              (quad, Newton)
        J Omega_dot - T (r x q_b)   = M - Omega x J Omega          (quad, Euler about CoM)
        q.(a_L - a_S)               = -L |q_dot|^2                 (|x_L - x_S| = L, twice
                                                                    differentiated)
    with ``a_S = a_Q + R (hat(Omega)^2 + hat(Omega_dot)) r`` and ``q_b = R^T q``.
    The cable pulls the load by ``-T q`` and the quadrotor, at ``S``, by ``+T q``.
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
    z = np.linalg.solve(A, b)
    a_L, a_Q, Omega_dot, T = z[0:3], z[3:6], z[6:9], z[9]
    a_S = a_Q + centripetal + R @ cross(Omega_dot, m.r)
    return a_L, a_Q, Omega_dot, T, a_S


def derivative(p, s, thrust, moment):
    """Time derivative (24,) of the taut state ``s`` under thrust ``f`` (N, along b3 = R e3)
    and body moment ``M`` (N m).

    ``q_ddot = (a_L - a_S)/L``, ``omega_dot = q x q_ddot``, ``q_dot = omega x q``,
    ``R_dot = R hat(Omega)`` (eq. 8-9); accelerations from :func:`_newton_euler`.
    """
    m = model(p)
    _, v_L, q, omega, R, Omega = unpack(s)
    a_L, _, Omega_dot, _, a_S = _newton_euler(m, s, thrust, moment)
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


def _rk4(f, s, dt):
    k1 = f(s)
    k2 = f(s + 0.5 * dt * k1)
    k3 = f(s + 0.5 * dt * k2)
    k4 = f(s + dt * k3)
    return s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def step(p, s, thrust, moment, dt):
    """One classic RK4 step of length ``dt`` (s) in the 24-dim embedding, inputs held
    constant, followed by :func:`project`."""
    m = model(p)
    s = np.asarray(s, dtype=float)
    return project(_rk4(lambda x: derivative(m, x, thrust, moment), s, dt))


# ---------------------------------------------------------------------------------------
# Slack cable and the slack -> taut impact (equations.md §3, paper eq. 12-14)
# ---------------------------------------------------------------------------------------

def slack_derivative(p, xs, thrust, moment):
    """Time derivative (24,) of the slack state: load in free fall (eq. 12), quadrotor
    driven by thrust and gravity (eq. 13), free rigid-body attitude (eq. 14)."""
    m = model(p)
    _, v_L, _, v_Q, R, Omega = unpack_slack(xs)
    M = np.asarray(moment, dtype=float)
    Omega_dot = np.linalg.solve(m.J, M - cross(Omega, m.J @ Omega))
    a_Q = thrust / m.m_Q * R[:, 2] - m.g * E3
    return pack(v_L, -m.g * E3, v_Q, a_Q, R @ hat(Omega), Omega_dot)


def to_slack(p, s):
    """Taut layout -> slack layout (x_Q, v_Q from eq. 1 and its derivative)."""
    x_L, v_L, _, _, R, Omega = unpack(s)
    return pack(x_L, v_L, quad_position(p, s), quad_velocity(p, s), R, Omega)


def _suspension_point(m: Model, xs):
    """Suspension point ``x_S = x_Q + R r`` and its velocity ``v_S = v_Q + R (Omega x r)``."""
    _, _, x_Q, v_Q, R, Omega = unpack_slack(xs)
    return x_Q + R @ m.r, v_Q + R @ cross(Omega, m.r)


def to_taut(p, xs):
    """Slack layout -> taut layout: ``q = (x_L - x_S)/|x_L - x_S|`` and
    ``omega = q x (v_L - v_S)/L`` (the relative velocity perpendicular to q, over L)."""
    m = model(p)
    x_L, v_L, _, _, R, Omega = unpack_slack(xs)
    x_S, v_S = _suspension_point(m, xs)
    q = (x_L - x_S) / np.linalg.norm(x_L - x_S)
    return pack(x_L, v_L, q, cross(q, v_L - v_S) / m.L, R, Omega)


def impact(p, xs, restitution=0.0):
    """Slack -> taut jump (equations.md §3): an impulse ``P`` (N s) along the cable, ``-P q``
    on the load and ``+P q`` at ``S``, that turns the separating speed
    ``v_rel = q.(v_L - v_S)`` into ``-e v_rel``. Returns ``(xs_after, P)`` in slack layout.

    The formula is applied as written; the caller is expected to call it at the guard
    (``|x_L - x_S| = L``, ``v_rel > 0``).
    """
    m = model(p)
    x_L, v_L, x_Q, v_Q, R, Omega = unpack_slack(xs)
    x_S, v_S = _suspension_point(m, xs)
    q = (x_L - x_S) / np.linalg.norm(x_L - x_S)
    c = cross(m.r, R.T @ q)
    J_inv_c = np.linalg.solve(m.J, c)
    v_rel = q @ (v_L - v_S)
    P = (1.0 + restitution) * v_rel / (1.0 / m.m_L + 1.0 / m.m_Q + c @ J_inv_c)
    after = pack(x_L, v_L - P * q / m.m_L, x_Q, v_Q + P * q / m.m_Q, R, Omega + P * J_inv_c)
    return after, float(P)
