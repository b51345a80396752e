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
    "linear_momentum", "angular_momentum", "nearest_rotation", "project", "step",
    "slack_derivative", "to_slack", "to_taut", "impact",
    "Jet", "jdot", "jcross", "jpow", "jnormalize",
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


# ---------------------------------------------------------------------------------------
# Truncated Taylor series ("jets") for exact derivatives of normalised vectors
# ---------------------------------------------------------------------------------------

class Jet:
    """Truncated Taylor series of a scalar or 3-vector function of time at one instant.

    ``c[k] = x^(k)(t) / k!`` for ``k = 0..K``; ``c`` has shape ``(K+1,)`` or ``(K+1, 3)``.
    Products are Cauchy products, truncated to the shorter operand.
    """

    def __init__(self, c):
        self.c = np.asarray(c, dtype=float)

    @classmethod
    def from_derivatives(cls, d):
        """Jet from derivatives ``d[k] = x^(k)``."""
        d = np.asarray(d, dtype=float)
        fact = np.cumprod(np.r_[1.0, np.arange(1, len(d))])
        return cls(d / fact.reshape((-1,) + (1,) * (d.ndim - 1)))

    @property
    def order(self):
        return len(self.c) - 1

    def derivative(self, n=0):
        """The n-th time derivative of the underlying function, ``n! c[n]``."""
        return float(np.prod(np.arange(1, n + 1))) * self.c[n]

    def d(self):
        """Jet of the time derivative (one order shorter): ``(k+1) c[k+1]``."""
        k = np.arange(1, len(self.c)).reshape((-1,) + (1,) * (self.c.ndim - 1))
        return Jet(k * self.c[1:])

    def squeeze(self):
        """Drop the trailing axis of length 1 that scalar products leave."""
        return Jet(self.c[:, 0]) if self.c.ndim == 2 and self.c.shape[1] == 1 else self

    def truncate(self, K):
        return Jet(self.c[: K + 1])

    def __add__(self, other):
        if isinstance(other, Jet):
            K = min(self.order, other.order)
            return Jet(self.c[: K + 1] + other.c[: K + 1])
        c = self.c.copy()
        c[0] = c[0] + other          # a constant only shifts the value
        return Jet(c)

    def __neg__(self):
        return Jet(-self.c)

    def __sub__(self, other):
        return self + (-other)

    def __mul__(self, other):
        if isinstance(other, Jet):
            return _cauchy(self, other, _scale)   # scalar x scalar or scalar x vector
        return Jet(self.c * other)

    __rmul__ = __mul__


def _antidiagonal_sum(K):
    """(K+1, (K+1)^2) matrix S with ``(S @ P.ravel())[k] = sum_{i+j=k} P[i, j]``."""
    i, j = np.indices((K + 1, K + 1))
    return (i + j == np.arange(K + 1)[:, None, None]).reshape(K + 1, -1).astype(float)


_SUM = [_antidiagonal_sum(K) for K in range(7)]


def _cauchy(a: Jet, b: Jet, op) -> Jet:
    """Cauchy product ``c_k = sum_{i+j=k} op(a_i, b_j)``, op bilinear and broadcasting."""
    K = min(a.order, b.order)
    x, y = a.c[: K + 1], b.c[: K + 1]
    pairs = op(x.reshape((K + 1, 1) + x.shape[1:]), y.reshape((1, K + 1) + y.shape[1:]))
    return Jet(_SUM[K] @ pairs.reshape((K + 1) ** 2, -1)).squeeze()


def _dot(a, b):
    return (a * b).sum(axis=-1)


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _scale(a, b):
    """Product of coefficients when at most one operand is a vector."""
    if a.ndim < b.ndim:
        return a[..., None] * b
    return a * b[..., None] if b.ndim < a.ndim else a * b


def jdot(a: Jet, b: Jet) -> Jet:
    """Scalar jet of ``a . b``."""
    return _cauchy(a, b, _dot)


def jcross(a: Jet, b: Jet) -> Jet:
    """Vector jet of ``a x b``."""
    return _cauchy(a, b, _cross)


def jpow(a: Jet, alpha: float) -> Jet:
    """Scalar jet of ``a^alpha`` (a[0] > 0), from ``a b' = alpha a' b`` with ``b = a^alpha``:
    ``k a_0 b_k = sum_{i=1..k} (alpha i - (k - i)) a_i b_{k-i}``."""
    c = a.c
    b = np.zeros_like(c)
    b[0] = c[0] ** alpha
    for k in range(1, len(c)):
        b[k] = sum((alpha * i - (k - i)) * c[i] * b[k - i] for i in range(1, k + 1)) / (k * c[0])
    return Jet(b)


def jnormalize(v: Jet) -> Jet:
    """Vector jet of ``v / |v|``."""
    return jpow(jdot(v, v), -0.5) * v


# ---------------------------------------------------------------------------------------
# Desired trajectory (eq. 41) and the flat feed-forward (Remark 3, Lemma 1, eq. 15-18)
# ---------------------------------------------------------------------------------------

def circle(t, radius=3.0, frequency=0.3, height=0.0):
    """Desired load position of eq. 41, ``x_L^d = [A (1 - cos wt), A sin wt, height]``
    (world, m), ``w = 2 pi f``. Returns a (7, 3) array: row n is the n-th derivative."""
    w = 2.0 * np.pi * frequency
    out = np.zeros((7, 3))
    out[0] = [radius * (1.0 - np.cos(w * t)), radius * np.sin(w * t), height]
    for n in range(1, 7):
        phase = w * t + n * np.pi / 2
        out[n] = [-radius * w**n * np.cos(phase), radius * w**n * np.sin(phase), 0.0]
    return out


def _attitude_from_b3(b3: Jet, b1d=E1):
    """Jets of ``b1 = -b3 x (b3 x b1d)/|b3 x b1d|`` and ``b2 = b3 x b1`` (eq. 30)."""
    constant_b1d = Jet(np.vstack([b1d, np.zeros((b3.order, 3))]))
    n = jcross(b3, constant_b1d)
    b1 = -(jpow(jdot(n, n), -0.5) * jcross(b3, n))
    return b1, jcross(b3, b1)


def flat_reference(p, derivs, zero_offset=False, tol=1e-15, max_passes=50):
    """Flat feed-forward of control.md §1 from the load trajectory (yaw 0, b1d = e1).

    ``derivs`` is (7, 3): x_L^d and its derivatives 0..6 (world). With the paper's
    low-angular-acceleration form ``(R_d r)^(n) ~ R_d hat(Omega_d)^n r`` (eq. 17-18 with the
    exponent fixed to n), ``x_Q^(n) = x_L^(n) - L q_d^(n) - R_d hat(Omega_d)^n r``, the thrust
    vector ``F = m_Q (x_Q'' + g e3) + m_L (x_L'' + g e3)`` and ``R_d = [b1 b2 b3]``,
    ``b3 = F/|F|``. R_d enters through ``R_d r``: fixed-point iteration from ``R_d r = 0``
    until R_d, Omega_d and Omega_d_dot stop changing (``zero_offset=True`` uses r = 0).

    Returns a dict: x_L, v_L, a_L (world, m, m/s, m/s^2), q_d, q_d_dot, q_d_ddot (world),
    omega_d = q_d x q_d_dot (world, rad/s), R_d (body to world), Omega_d, Omega_d_dot (body,
    rad/s, rad/s^2), thrust_d = F . b3 (N), moment_d = J Omega_d_dot + Omega_d x J Omega_d
    (N m), passes (number of fixed-point passes).
    """
    m = model(p)
    r = np.zeros(3) if zero_offset else m.r
    derivs = np.asarray(derivs, dtype=float)
    a = Jet.from_derivatives(derivs[2:7])                  # x_L'' .. x_L^(6)
    q_d = -jnormalize(a + m.g * E3)                        # eq. 15 text: q = -T/|T|, order 4
    x_S_ddot = a.truncate(2) - m.L * q_d.d().d()           # x_L'' - L q_d'', order 2
    load_force = m.m_L * (a.truncate(2) + m.g * E3)

    R_d, Omega_d, Omega_d_dot = np.zeros((3, 3)), np.zeros(3), np.zeros(3)
    for passes in range(1, max_passes + 1):
        H = hat(Omega_d)
        # coefficients k = 0, 1, 2 of (R_d r)'' ~ R_d hat(Omega_d)^(2+k) r / k!
        Rr = [R_d @ H @ H @ r, R_d @ H @ H @ H @ r, R_d @ H @ H @ H @ H @ r / 2.0]
        F = m.m_Q * (x_S_ddot - Jet(Rr) + m.g * E3) + load_force
        b3 = jnormalize(F)
        b1, b2 = _attitude_from_b3(b3)
        # Omega_d = (b3.b2', b1.b3', b2.b1'), the entries of hat(Omega) = R^T R_dot
        Omega = [jdot(b3, b2.d()), jdot(b1, b3.d()), jdot(b2, b1.d())]
        new = (np.column_stack([b1.c[0], b2.c[0], b3.c[0]]),
               np.array([w.c[0] for w in Omega]), np.array([w.c[1] for w in Omega]))
        change = max(np.max(np.abs(x - y)) for x, y in zip(new, (R_d, Omega_d, Omega_d_dot)))
        R_d, Omega_d, Omega_d_dot = new
        if not r.any() or change <= tol * (1.0 + np.max(np.abs(Omega_d_dot))):
            break

    qd0, qd1, qd2 = q_d.derivative(0), q_d.derivative(1), q_d.derivative(2)
    return dict(x_L=derivs[0], v_L=derivs[1], a_L=derivs[2], q_d=qd0, q_d_dot=qd1,
                q_d_ddot=qd2, omega_d=cross(qd0, qd1), R_d=R_d, Omega_d=Omega_d,
                Omega_d_dot=Omega_d_dot, thrust_d=float(F.c[0] @ b3.c[0]),
                moment_d=m.J @ Omega_d_dot + cross(Omega_d, m.J @ Omega_d), passes=passes)


# ---------------------------------------------------------------------------------------
# Configuration errors (eq. 19-22) and the controllers C_O, C_Z (eq. 23-31)
# ---------------------------------------------------------------------------------------

def errors(s, x_L_d, v_L_d, q_c, q_d_dot, R_c, Omega_c):
    """Configuration errors of control.md §2 (eq. 20-22) for the taut state ``s``:

    ``e_x = x_L - x_L^d``, ``e_v = v_L - v_L^d`` (world, m, m/s);
    ``e_q = hat(q)^2 q_c``, ``e_qdot = q_dot - (q_c x q_d_dot) x q`` (world);
    ``e_R = vee(R_c^T R - R^T R_c)/2``, ``e_Omega = Omega - R^T R_c Omega_c`` (body).
    """
    x_L, v_L, q, omega, R, Omega = unpack(s)
    q_dot = cross(omega, q)
    return dict(e_x=x_L - x_L_d, e_v=v_L - v_L_d,
                e_q=(q @ q_c) * q - q_c,
                e_qdot=q_dot - cross(cross(q_c, q_d_dot), q),
                e_R=0.5 * vee(R_c.T @ R - R.T @ R_c),
                e_Omega=Omega - R.T @ R_c @ Omega_c)


DEFAULT_GAINS = dict(kx=(2.0, 2.0, 4.0), kv=(2.5, 2.5, 4.0), kq=16.0, kw=6.0,
                     kR=4.0, kOmega=4.0, eps=0.1)   # control.md §5


def _attitude_feedback(gains, R, Omega, R_c, Omega_c, Omega_c_dot):
    """Attitude part of the wrench, eq. 23 second row (body, rad/s^2):
    ``-Omega x (R^T R_c Omega_c) + R^T R_c Omega_c_dot - kR/eps^2 e_R - kOmega/eps e_Omega``."""
    e_R = 0.5 * vee(R_c.T @ R - R.T @ R_c)
    e_Omega = Omega - R.T @ R_c @ Omega_c
    eps = gains["eps"]
    return (-cross(Omega, R.T @ R_c @ Omega_c) + R.T @ R_c @ Omega_c_dot
            - gains["kR"] / eps**2 * e_R - gains["kOmega"] / eps * e_Omega)


def _attitude_from_thrust_vector(v, b1d=E1):
    """``R_c = [b1c, b3c x b1c, b3c]`` with ``b3c = v/|v|`` (eq. 28-30)."""
    b3 = v / np.linalg.norm(v)
    n = cross(b3, b1d)
    b1 = -cross(b3, n) / np.linalg.norm(n)
    return np.column_stack([b1, cross(b3, b1), b3])


class OffsetController:
    """Geometric controller C_O for the offset model (paper Section IV, control.md §3).

    ``traj_fn(t)`` returns the (7, 3) derivatives of x_L^d (e.g. :func:`circle`);
    ``gains`` is a dict with keys of :data:`DEFAULT_GAINS` (missing keys take the defaults;
    all gains are acceleration-level). ``compute(t, s) -> (f [N], M [N m, body])``.
    The attitude wrench W2 used in Step 2 is W2c of the previous call (eq. 23 with the flat
    R_d, Omega_d, Omega_d_dot on the first call after construction or :meth:`reset`).
    """

    zero_offset = False

    def __init__(self, p, traj_fn, gains=None):
        self.p = model(p)
        self.traj_fn = traj_fn
        self.gains = {**DEFAULT_GAINS, **(gains or {})}
        self.reset()

    def reset(self):
        self._W2 = None
        self.errors = {}
        self.internals = {}   # W1, W2, W2c, N, q_c, u_par, u_perp, v, R_c of the last call

    def compute(self, t, s):
        m, k = self.p, self.gains
        r = np.zeros(3) if self.zero_offset else m.r
        d = flat_reference(m, self.traj_fn(t), zero_offset=self.zero_offset)
        x_L, v_L, q, omega, R, Omega = unpack(s)
        q_dot = cross(omega, q)
        q_b = R.T @ q
        rho = cross(r, q_b)
        s_ = q_b @ cross(Omega, cross(Omega, r)) - m.L * q_dot @ q_dot   # d1 = m_Q s_ q

        # Step 1 (eq. 23): translational wrench; attitude wrench from memory.
        W1 = (d["a_L"] + m.g * E3 - np.asarray(k["kx"]) * (x_L - d["x_L"])
              - np.asarray(k["kv"]) * (v_L - d["v_L"]))
        W2 = self._W2
        if W2 is None:
            W2 = _attitude_feedback(k, R, Omega, d["R_d"], d["Omega_d"], d["Omega_d_dot"])

        # Step 2 (eq. 24-25): N = A11(q_c) W1 + A12 W2 - d1, A11(q_c) W1 = (m_L + m_Q) W1.
        N = (m.m_L + m.m_Q) * W1 - m.m_Q * (rho @ W2) * q - m.m_Q * s_ * q
        u_par = (N @ q) / (m.m_Q * m.L) * q
        q_c = -N / np.linalg.norm(N)

        # Step 3 (eq. 26, PD sign fixed): the (1/L) hat(q)^2 R hat(Omega_dot) r term is
        # dropped (low angular acceleration assumption of the paper).
        e = errors(s, d["x_L"], d["v_L"], q_c, d["q_d_dot"], d["R_d"], d["Omega_d"])
        hq2 = hat(q) @ hat(q)
        u_perp = (k["kq"] * e["e_q"] + k["kw"] * e["e_qdot"]
                  - (q @ cross(q_c, d["q_d_dot"])) * cross(q, q_dot)
                  - cross(cross(q_c, d["q_d_ddot"]), q)
                  + hq2 @ R @ cross(Omega, cross(Omega, r)) / m.L)

        # Step 4 (eq. 27-30): thrust, commanded attitude, recomputed attitude wrench.
        v = m.m_Q * m.L * (u_par + u_perp)
        f = float(v @ R[:, 2])
        R_c = _attitude_from_thrust_vector(v)
        Omega_c, Omega_c_dot = d["Omega_d"], d["Omega_d_dot"]
        W2c = _attitude_feedback(k, R, Omega, R_c, Omega_c, Omega_c_dot)

        # Step 5 (eq. 31): M = Omega x J Omega + A21 W1 + A22 W2c - G2 u_par - d2.
        M = (cross(Omega, m.J @ Omega) + m.J @ W2c
             + m.m_Q * (-(q @ W1) + rho @ W2c + m.L * (q @ u_par) + s_) * rho)

        self._W2 = W2c
        self.internals = dict(W1=W1, W2=W2, W2c=W2c, N=N, q_c=q_c, u_par=u_par,
                              u_perp=u_perp, v=v, R_c=R_c, reference=d)
        e_c = errors(s, d["x_L"], d["v_L"], q_c, d["q_d_dot"], R_c, Omega_c)
        self.errors = {key: e_c[key] for key in ("e_x", "e_v", "e_q", "e_qdot", "e_R",
                                                  "e_Omega")}
        return f, M


class ZeroOffsetController(OffsetController):
    """C_Z (control.md §4): C_O designed with r = 0 (A12 = A21 = 0, A22 = J, G2 = d2 = 0,
    zero-offset flat map), applied to the plant with its true offset."""

    zero_offset = True


# ---------------------------------------------------------------------------------------
# The paper experiment (Section V, control.md §5)
# ---------------------------------------------------------------------------------------

def paper_initial_state():
    """Initial state of the paper runs: x_L = (-1, -1, 1) m, v_L = 0, q = (-1, 0, 0) (cable
    horizontal), omega = 0, R = R_x(30 deg), Omega = 0."""
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return pack([-1.0, -1.0, 1.0], np.zeros(3), [-1.0, 0.0, 0.0], np.zeros(3), R, np.zeros(3))


def simulate(p, controller, duration, dt, initial_state=None, traj_fn=None):
    """Closed loop: RK4 (:func:`step`) with zero-order hold, the controller evaluated once at
    the start of each step. ``controller`` has ``compute(t, s)`` or is a callable ``(t, s)``;
    the load error uses ``traj_fn`` (default ``controller.traj_fn``).

    Returns a dict: t (N+1,) s, states (N+1, 24), thrust (N+1,) N, moment (N+1, 3) N m,
    load_error (N+1,) m = |x_L - x_L^d|, final_error = mean load error over the last 5 s.
    """
    m = model(p)
    compute = getattr(controller, "compute", controller)
    traj_fn = traj_fn or controller.traj_fn
    n = int(round(duration / dt))
    s = paper_initial_state() if initial_state is None else np.asarray(initial_state, float)
    t = np.arange(n + 1) * dt
    states, thrust, moment = np.empty((n + 1, 24)), np.empty(n + 1), np.empty((n + 1, 3))
    for i in range(n + 1):
        f, M = compute(t[i], s)
        states[i], thrust[i], moment[i] = s, f, M
        if i < n:
            s = step(m, s, f, M, dt)
    load_error = np.array([np.linalg.norm(x[0:3] - traj_fn(ti)[0]) for ti, x in zip(t, states)])
    last = t >= t[-1] - 5.0 - 1e-9
    return dict(t=t, states=states, thrust=thrust, moment=moment, load_error=load_error,
                final_error=float(load_error[last].mean()))
