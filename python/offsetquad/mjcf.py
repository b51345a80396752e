"""A MuJoCo (MJCF) model of the offsetquad rigid system, for cross-checking the dynamics.

The model is built independently of offsetquad's equations: MuJoCo derives the motion of
the same rigid bodies from its own recursive Newton-Euler / composite-rigid-body
algorithms, so agreement with `offsetquad.step` checks eq. 7-11 (equations.md §2).

Model tree (all frames z up, gravity ``-g e3``)::

    world
    └── quad      free joint; frame origin = quadrotor CoM; mass m_Q, inertia J (body frame)
        │         site "quad_com" at the origin carries the thrust and moment actuators
        └── load  frame origin = suspension point S at ``pos = r`` (quad frame); ball joint
                  at S; a point mass m_L at (0, 0, -L) in this frame, so the rod is the
                  body's -z axis and the cable direction is ``q = -R_load e3`` (world).

The cable is a massless rigid rod: the load body has no rod mass, and its rotational
inertia about its CoM is ``diag(0, 0, m_L L²)`` -- zero across the rod, as for a point
mass.  The axial term exists only because a ball joint has a third, spin, degree of
freedom that needs some inertia for the mass matrix to be invertible.  It does not touch
the result: rotating the load body about q moves no mass and no applied force (gravity
acts at the CoM on the axis, the ball joint transmits no torque), so the spin angle is a
cyclic coordinate and its momentum ``I_axial (w_load · q)`` is conserved.  Started at
zero (as `to_mujoco` does) it stays zero, and Routh reduction with zero cyclic momentum
gives exactly the offsetquad Lagrangian (paper eq. 2-3).  Because the spin is decoupled
its value is free, and m_L L² keeps the mass matrix well conditioned (a "tiny"
inertia would make it ill conditioned for nothing).  MJCF cannot say
``diaginertia="0 0 c"`` (the compiler enforces the triangle inequality A + B >= C of a
physical body), so the XML carries ``(c/2, c/2, c)`` and `build_model` zeroes the
perpendicular moments of the compiled model.  It likewise writes J's exact principal
moments and axes, so an SPD J that violates the triangle inequality is modelled too.

MuJoCo conventions used by `to_mujoco` / `from_mujoco`:

* quaternions are ``(w, x, y, z)``;
* free joint: ``qpos = (x_Q, quat of R)``, ``qvel = (v_Q in world, Omega in body frame)``;
* ball joint: ``qpos`` = the load frame relative to the quad frame, ``qvel`` = the
  load's angular velocity relative to the quad, in the load (child) frame;
* after `mujoco.mj_step`, ``data.xpos`` etc. still hold the kinematics of the state
  *before* the step, so states are read from qpos/qvel, never from xpos.

Inputs go through actuators (``data.ctrl``), not ``xfrc_applied``/``qfrc_applied``:
offsetquad's thrust ``f R e3`` and moment ``M`` are fixed in the body, while
``xfrc_applied`` (world frame) and the linear part of ``qfrc_applied`` stay fixed in the
world during the four RK4 stages of one step.  A site-transmission actuator recomputes its
direction from the current attitude at every stage, exactly like offsetquad's RK4.

``mujoco`` is imported inside the functions, so offsetquad works without it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["model_xml", "build_model", "to_mujoco", "from_mujoco", "apply_input", "rollout",
           "replay", "render"]

_E3 = np.array([0.0, 0.0, 1.0])


def _params(p):
    """(m_Q, m_L, J 3x3, L, r, g) from a params object (or a dict), validated."""
    get = p.__getitem__ if isinstance(p, dict) else (lambda name: getattr(p, name))
    values = {}
    for name in ("quad_mass", "load_mass", "cable_length", "gravity"):
        v = float(get(name))
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        values[name] = v
    J = np.asarray(get("inertia"), dtype=float)
    if J.shape == (3,):
        J = np.diag(J)
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        raise ValueError("inertia must be 3 finite principal moments or a 3x3 matrix (kg m²), "
                         f"got {J.tolist()!r}")
    if not np.allclose(J, J.T, rtol=1e-12, atol=0) or np.linalg.eigvalsh(J).min() <= 0:
        raise ValueError(f"inertia must be symmetric positive definite, got {J.tolist()!r}")
    r = np.asarray(get("offset"), dtype=float)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise ValueError(f"offset must be 3 finite numbers (body frame, m), got {r.tolist()!r}")
    return (values["quad_mass"], values["load_mass"], 0.5 * (J + J.T),
            values["cable_length"], r, values["gravity"])


def _num(*xs) -> str:
    return " ".join(repr(float(x)) for x in xs)


def _visual_geoms(L: float, r) -> tuple:
    """Geoms that only show the system (no mass, no contact: the bodies' ``<inertial>``
    sets their inertia): quad X-frame arms and rotors, the offset arm CoM -> S, the
    cable and the load; and a tracking camera. (quad body, load body) XML."""
    arm, rad = 0.175, 0.06
    c = arm * np.sqrt(0.5)
    vis = 'contype="0" conaffinity="0" mass="0"'
    quad = [f'<geom type="capsule" fromto="{_num(-c, -c, 0, c, c, 0)}" size="0.008" rgba="0.1 0.1 0.1 1" {vis}/>',
            f'<geom type="capsule" fromto="{_num(-c, c, 0, c, -c, 0)}" size="0.008" rgba="0.1 0.1 0.1 1" {vis}/>',
            f'<geom type="box" size="0.04 0.04 0.015" rgba="0.2 0.2 0.6 1" {vis}/>']
    quad += [f'<geom type="cylinder" pos="{_num(x, y, 0.01)}" size="{_num(rad)} 0.003" rgba="0.5 0.5 0.5 0.6" {vis}/>'
             for x, y in ((c, c), (-c, -c), (c, -c), (-c, c))]
    if np.linalg.norm(r) > 0:
        quad.append(f'<geom type="capsule" fromto="0 0 0 {_num(*r)}" size="0.006" rgba="0.1 0.7 0.1 1" {vis}/>')
    quad.append('<camera name="follow" mode="trackcom" pos="0 -2.6 0.9" xyaxes="1 0 0 0 0.45 0.9"/>')
    load = [f'<geom type="capsule" fromto="0 0 0 0 0 {_num(-L)}" size="0.003" rgba="0.4 0.4 0.4 1" {vis}/>',
            f'<geom type="sphere" pos="0 0 {_num(-L)}" size="0.04" rgba="0.05 0.05 0.05 1" {vis}/>']
    return "\n      ".join(quad), "\n        ".join(load)


def model_xml(p, dt: float = 1e-4, integrator: str = "RK4", visual: bool = False) -> str:
    """The MJCF text of the model (see the module docstring).

    `build_model` compiles it and then sets the exact inertias, which MJCF cannot state.
    ``visual=True`` adds geoms that show the system (massless, without contacts: the
    dynamics are the same), a floor grid, a light and a camera ``"follow"`` that tracks
    the quadrotor; :func:`replay` and :func:`render` use it.
    """
    m_q, m_l, J, L, r, g = _params(p)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0 (s), got {dt!r}")
    c = m_l * L * L  # the decoupled spin inertia, see the module docstring
    quad_geoms, load_geoms = _visual_geoms(L, r) if visual else ("", "")
    world = ('<light pos="0 0 6" dir="0 0 -1" directional="true"/>\n    '
             '<geom name="floor" type="plane" size="20 20 0.1" pos="0 0 -3" rgba="0.85 0.85 0.8 1" '
             'contype="0" conaffinity="0"/>') if visual else ""
    return f"""<mujoco model="offsetquad">
  <compiler balanceinertia="true"/>
  <option timestep="{_num(dt)}" integrator="{integrator}" gravity="0 0 {_num(-g)}">
    <flag contact="disable" energy="enable"/>
  </option>
  <worldbody>
    {world}
    <body name="quad">
      <freejoint name="quad"/>
      <inertial pos="0 0 0" mass="{_num(m_q)}"
                fullinertia="{_num(J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])}"/>
      <site name="quad_com"/>
      {quad_geoms}
      <body name="load" pos="{_num(*r)}">
        <joint name="cable" type="ball" damping="0" armature="0"/>
        <inertial pos="0 0 {_num(-L)}" mass="{_num(m_l)}" diaginertia="{_num(c / 2, c / 2, c)}"/>
        {load_geoms}
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="thrust" site="quad_com" gear="0 0 1 0 0 0"/>
    <general name="moment_x" site="quad_com" gear="0 0 0 1 0 0"/>
    <general name="moment_y" site="quad_com" gear="0 0 0 0 1 0"/>
    <general name="moment_z" site="quad_com" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
"""


def build_model(p, dt: float = 1e-4, integrator: str = "RK4", visual: bool = False):
    """Compile the model of `p` into a ``mujoco.MjModel``.

    `p` has ``quad_mass, load_mass`` (kg), ``inertia`` (3 principal moments or a 3x3 SPD
    matrix, body frame, kg m²), ``cable_length`` (m), ``offset`` (body frame, m) and
    ``gravity`` (m/s²), like ``offsetquad.Params``.  `dt` is MuJoCo's timestep (s).
    ``visual`` adds the geoms of :func:`model_xml` (the same dynamics).
    """
    import mujoco

    _, m_l, J, L, _, _ = _params(p)
    model = mujoco.MjModel.from_xml_string(model_xml(p, dt, integrator, visual))
    quad, load = model.body("quad").id, model.body("load").id
    # Exact J: MuJoCo stores principal moments and the principal-to-body rotation.
    moments, axes = np.linalg.eigh(J)
    if np.linalg.det(axes) < 0:
        axes[:, 0] *= -1.0
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, axes.ravel())
    model.body_inertia[quad] = moments
    model.body_iquat[quad] = quat
    # The compiler flags a body whose inertial frame is its body frame (as for a diagonal
    # J) and kinematics then ignores body_iquat, which now may differ: clear the flag.
    if hasattr(model, "body_sameframe"):   # MuJoCo >= 3.1
        model.body_sameframe[quad] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
    # Point-mass load: no inertia across the rod (see the module docstring).
    model.body_inertia[load] = (0.0, 0.0, m_l * L * L)
    model.body_iquat[load] = (1.0, 0.0, 0.0, 0.0)
    return model


def _quat_to_mat(quat):
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
    w, x, y, z = np.moveaxis(np.asarray(quat, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _quat_from_to(a, b):
    """Unit quaternion of a rotation taking unit vector `a` to unit vector `b`."""
    if a @ b < -0.5:  # far hemisphere: go through -a by a half turn, keeping precision
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        half_turn = np.concatenate([[0.0], perp])
        rest = _quat_from_to(-a, b)
        return _quat_mul(rest, half_turn)
    quat = np.concatenate([[1.0 + a @ b], np.cross(a, b)])
    return quat / np.linalg.norm(quat)


def _quat_mul(a, b):
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def _check_state(s):
    s = np.asarray(s, dtype=float)
    if s.shape != (24,):
        raise ValueError(f"s must be a finite (24,) taut state, got shape {s.shape}")
    bad = np.flatnonzero(~np.isfinite(s))
    if bad.size:
        raise ValueError(f"s must be a finite (24,) taut state, got s[{bad[0]}] = {s[bad[0]]}")
    return s


def to_mujoco(p, model, data, s) -> None:
    """Set ``data.qpos``/``data.qvel`` from the taut state `s` (24,) and run ``mj_forward``.

    The load's spin about the rod is set to zero (it is not part of the offsetquad state
    and stays zero, see the module docstring).
    """
    import mujoco

    _, _, _, L, r, _ = _params(p)
    s = _check_state(s)
    x_l, v_l, q, omega = s[0:3], s[3:6], s[6:9], s[9:12]
    rot, big_omega = s[12:21].reshape(3, 3), s[21:24]
    x_q = x_l - L * q - rot @ r                                        # eq. 1
    v_q = v_l - L * np.cross(omega, q) - rot @ np.cross(big_omega, r)
    quat_q = np.zeros(4)
    mujoco.mju_mat2Quat(quat_q, rot.ravel())
    q_b = rot.T @ q
    quat_ball = _quat_from_to(-_E3, q_b / np.linalg.norm(q_b))
    rot_ball = _quat_to_mat(quat_ball)
    # load angular velocity = omega (no spin); the ball joint holds the part relative to
    # the quad, in the load frame.
    w_ball = rot_ball.T @ (rot.T @ omega - big_omega)
    free, ball = model.joint("quad"), model.joint("cable")
    data.qpos[free.qposadr[0]:free.qposadr[0] + 7] = np.concatenate([x_q, quat_q])
    data.qvel[free.dofadr[0]:free.dofadr[0] + 6] = np.concatenate([v_q, big_omega])
    data.qpos[ball.qposadr[0]:ball.qposadr[0] + 4] = quat_ball
    data.qvel[ball.dofadr[0]:ball.dofadr[0] + 3] = w_ball
    mujoco.mj_forward(model, data)


def _apply(rot, v):
    """Batched matrix-vector product: (..., 3, 3) x (..., 3) -> (..., 3)."""
    return np.einsum("...ij,...j->...i", rot, v)


def _states(p, model, qpos, qvel):
    """(..., nq), (..., nv) -> (..., 24) taut states."""
    _, _, _, L, r, _ = _params(p)
    free, ball = model.joint("quad"), model.joint("cable")
    fq, fv, bq, bv = free.qposadr[0], free.dofadr[0], ball.qposadr[0], ball.dofadr[0]
    x_q, v_q = qpos[..., fq:fq + 3], qvel[..., fv:fv + 3]
    rot = _quat_to_mat(qpos[..., fq + 3:fq + 7])
    big_omega = qvel[..., fv + 3:fv + 6]
    rot_load = rot @ _quat_to_mat(qpos[..., bq:bq + 4])
    q = -rot_load[..., :, 2]
    w_load = _apply(rot, big_omega) + _apply(rot_load, qvel[..., bv:bv + 3])
    omega = w_load - np.sum(w_load * q, axis=-1, keepdims=True) * q  # drop the spin
    x_l = x_q + rot @ r + L * q
    v_l = v_q + _apply(rot, np.cross(big_omega, r)) + L * np.cross(omega, q)
    return np.concatenate([x_l, v_l, q, omega, rot.reshape(rot.shape[:-2] + (9,)), big_omega], -1)


def from_mujoco(p, model, data) -> np.ndarray:
    """The taut state (24,) of ``data.qpos``/``data.qvel``."""
    return _states(p, model, np.asarray(data.qpos), np.asarray(data.qvel))


def apply_input(p, model, data, thrust, moment) -> None:
    """Hold thrust `thrust` (N, along b3) and body-frame moment `moment` (N m) for the next step.

    Written to the actuators ``data.ctrl = (f, M1, M2, M3)``; a site transmission with
    gear ``(0,0,1,0,0,0)`` / ``(0,0,0,e_i)`` applies ``f R e3`` and ``R M`` at the quad
    CoM with the attitude of each RK4 stage (see the module docstring for why not
    ``xfrc_applied``).
    """
    f = float(thrust)
    m = np.asarray(moment, dtype=float)
    if not np.isfinite(f):
        raise ValueError(f"thrust must be finite (N), got {thrust!r}")
    if m.shape != (3,) or not np.all(np.isfinite(m)):
        raise ValueError(f"moment must be 3 finite numbers (body frame, N m), got {moment!r}")
    data.ctrl[model.actuator("thrust").id] = f
    for i, axis in enumerate("xyz"):
        data.ctrl[model.actuator(f"moment_{axis}").id] = m[i]


def rollout(p, s0, thrust, moment, duration: float, dt: float = 1e-4,
            integrator: str = "RK4") -> np.ndarray:
    """Step MuJoCo from the taut state `s0` for `duration` s at step `dt`; -> (n+1, 24).

    ``n = round(duration / dt)``.  `thrust` is a scalar (held) or ``(n,)``, `moment` is
    ``(3,)`` (held) or ``(n, 3)``: input i is held during step i.  Row 0 is `s0` as MuJoCo
    represents it.
    """
    import mujoco

    n = int(round(duration / dt))
    if n < 0:
        raise ValueError(f"duration must be >= 0 (s), got {duration!r}")
    thrust = np.broadcast_to(np.asarray(thrust, dtype=float), (n,))
    moment = np.broadcast_to(np.asarray(moment, dtype=float), (n, 3))
    model = build_model(p, dt, integrator)
    data = mujoco.MjData(model)
    to_mujoco(p, model, data, s0)
    qpos = np.empty((n + 1, model.nq))
    qvel = np.empty((n + 1, model.nv))
    qpos[0], qvel[0] = data.qpos, data.qvel
    for i in range(n):
        apply_input(p, model, data, thrust[i], moment[i])
        mujoco.mj_step(model, data)
        qpos[i + 1], qvel[i + 1] = data.qpos, data.qvel
    return _states(p, model, qpos, qvel)


def _pose_state(p, row, slack: bool):
    """A taut state that poses the model like the recorded ``row``: the row itself when
    taut; while slack, the quadrotor as recorded and the rod pointing from S to the load
    (the model's rod keeps length L, so the drawn load sits at L along that direction)."""
    if not slack:
        return row
    _, _, _, L, r, _ = _params(p)
    x_l, x_q, rot = row[0:3], row[6:9], row[12:21].reshape(3, 3)
    d = x_l - (x_q + rot @ r)
    n = np.linalg.norm(d)
    q = d / n if n > 0 else -_E3
    out = row.copy()
    out[0:3] = x_q + rot @ r + L * q
    out[6:9], out[9:12] = q, 0.0
    return out


def replay(p, result, every: int = 1):
    """The recorded run ``result`` (a :class:`offsetquad.SimResult`, or anything with
    ``t``, ``states`` and ``mode``) as MuJoCo poses: ``(model, t, qpos)`` with the visual
    model of `p` (:func:`build_model` with ``visual=True``), the sample times (s) and one
    ``qpos`` row per sample (every ``every``-th). Setting ``data.qpos = qpos[i]`` and
    calling ``mujoco.mj_forward`` shows sample i; see :func:`render` and the viewer recipe
    in docs/api/mjcf.md. Slack samples are posed with the rod towards the load."""
    import mujoco

    every = int(every)
    if every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every!r}")
    t = np.asarray(result.t, dtype=float)[::every]
    states = np.asarray(result.states, dtype=float)[::every]
    mode = np.asarray(getattr(result, "mode", np.zeros(len(result.t))), dtype=int)[::every]
    model = build_model(p, visual=True)
    data = mujoco.MjData(model)
    qpos = np.empty((len(t), model.nq))
    for i, (row, m) in enumerate(zip(states, mode)):
        to_mujoco(p, model, data, _pose_state(p, row, m == 1))
        qpos[i] = data.qpos
    return model, t, qpos


def render(p, result, times=None, width: int = 480, height: int = 360, camera: str = "follow"):
    """Frames of the recorded run in MuJoCo's renderer at ``times`` (s; default the start
    and the end): a list of ``(height, width, 3)`` uint8 arrays, seen from the model's
    tracking ``camera`` ("follow") or any camera name / id of the model. Needs an OpenGL
    context: headless, set ``MUJOCO_GL=egl`` (or ``osmesa``) before importing mujoco."""
    import mujoco

    model, t, qpos = replay(p, result)
    times = [t[0], t[-1]] if times is None else list(times)
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, height, width) as renderer:
        for ts in times:
            data.qpos[:] = qpos[int(np.clip(np.searchsorted(t, ts), 0, len(t) - 1))]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render().copy())
    return frames
