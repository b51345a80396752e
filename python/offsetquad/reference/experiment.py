"""The paper experiment (Section V, control.md §5): its initial state and the closed loop."""

from __future__ import annotations

import numpy as np

from .rigid import model, pack, step

#: The paper's final error averages the load error over the last 5 s. Written here, not
#: imported from offsetquad.sim: the reference shares no code with the package it checks.
FINAL_WINDOW = 5.0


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
    last = t >= t[-1] - FINAL_WINDOW - 1e-9
    return dict(t=t, states=states, thrust=thrust, moment=moment, load_error=load_error,
                final_error=float(load_error[last].mean()))
