"""Desired trajectory (eq. 41) and the flat feed-forward (Remark 3, Lemma 1, eq. 15-18)."""

from __future__ import annotations

import numpy as np

from .jets import Jet, jcross, jdot, jnormalize, jpow
from .rigid import E1, E3, cross, hat, model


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
    (N m), passes (number of fixed-point passes). Raises ValueError if the iteration has not
    converged after ``max_passes`` passes.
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
    else:
        # A last iterate that is not a solution must not pass for the reference: fast
        # references make the iteration oscillate or diverge instead of contracting.
        raise ValueError(
            f"the flat map's fixed-point iteration did not converge in {max_passes} passes "
            f"(last change {change:.3g} > tol {tol:.3g} x (1 + |Omega_d_dot|)): the reference is "
            "too fast for the offset's low-angular-acceleration map here")

    qd0, qd1, qd2 = q_d.derivative(0), q_d.derivative(1), q_d.derivative(2)
    return dict(x_L=derivs[0], v_L=derivs[1], a_L=derivs[2], q_d=qd0, q_d_dot=qd1,
                q_d_ddot=qd2, omega_d=cross(qd0, qd1), R_d=R_d, Omega_d=Omega_d,
                Omega_d_dot=Omega_d_dot, thrust_d=float(F.c[0] @ b3.c[0]),
                moment_d=m.J @ Omega_d_dot + cross(Omega_d, m.J @ Omega_d), passes=passes)

