"""Slack cable and the slack -> taut impact (equations.md §3, paper eq. 12-14)."""

from __future__ import annotations

import numpy as np

from .rigid import E3, Model, cross, hat, model, pack, quad_position, quad_velocity, unpack, unpack_slack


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


def slack_energy(p, xs):
    """Total energy (J) of a slack state: the kinetic energy of the load, of the quadrotor's
    CoM and of its rotation (eq. 2 with ``x_Q, v_Q`` as coordinates) plus the gravitational
    potential (eq. 3), the same expression as the taut :func:`energy`."""
    m = model(p)
    x_L, v_L, x_Q, v_Q, _, Omega = unpack_slack(xs)
    kinetic = 0.5 * (m.m_Q * v_Q @ v_Q + m.m_L * v_L @ v_L + Omega @ m.J @ Omega)
    return float(kinetic + m.g * (m.m_Q * x_Q[2] + m.m_L * x_L[2]))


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

