"""Configuration errors (eq. 19-22) and the controllers C_O, C_Z (eq. 23-31)."""

from __future__ import annotations

import numpy as np

from .flat import flat_reference
from .rigid import E1, E3, cross, hat, model, unpack, vee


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

