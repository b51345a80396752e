"""Cross-check of offsetquad's taut dynamics against MuJoCo.

`offsetquad.mjcf` builds the same rigid system as an MJCF model (a free quadrotor body, a
ball joint at the suspension point S, a point-mass load at the end of a massless rod), and
MuJoCo integrates it with its own rigid-body algorithms and its own RK4.  Stepping both
side by side from the same state with the same inputs checks eq. 7-11 (equations.md §2):
the coupling of the offset, the tension and the quadrotor attitude, with any inertia.
Both use RK4 at DT = 1e-4 s, so over 1 s they must agree far below the 1e-6 bound.
"""

import mujoco
import numpy as np
import pytest
from conftest import R1, random_params, random_rotation, random_taut_state, rounding_bound

import offsetquad as oq
from offsetquad import mjcf

DT = 1e-4          # s
DURATION = 1.0     # s
STEPS = round(DURATION / DT)
BOUND = 1e-6       # largest allowed deviation per quantity (m, m/s, 1, rad/s)
HOLD = 10          # time-varying inputs change every HOLD steps
E3 = np.array([0.0, 0.0, 1.0])


def hanging_state():
    return oq.state(np.zeros(3), np.zeros(3), -E3, np.zeros(3), np.eye(3), np.zeros(3))


def varying_inputs(rng, p, rel=0.3):
    """Piecewise-constant inputs, changed every HOLD steps: thrust (STEPS,), moment (STEPS, 3).

    Thrust within rel of the hover thrust (m_Q + m_L) g; moments give |Omega_dot| ~ 5 rad/s².
    """
    k = STEPS // HOLD
    hover = (p.quad_mass + p.load_mass) * p.gravity
    thrust = hover * (1.0 + rel * rng.uniform(-1, 1, k))
    J = np.asarray(p.inertia, dtype=float)
    scale = np.trace(J) / 3 if J.ndim == 2 else J.mean()
    moment = 5.0 * scale * rng.uniform(-1, 1, (k, 3))
    return np.repeat(thrust, HOLD), np.repeat(moment, HOLD, axis=0)


def side_by_side(p, s0, thrust, moment):
    """Trajectories (STEPS+1, 24) of MuJoCo and of oq.step from s0 under the same held inputs."""
    thrust = np.broadcast_to(np.asarray(thrust, dtype=float), (STEPS,))
    moment = np.ascontiguousarray(np.broadcast_to(np.asarray(moment, dtype=float), (STEPS, 3)))
    traj_mj = mjcf.rollout(p, s0, thrust, moment, DURATION, DT)
    traj_oq = np.empty_like(traj_mj)
    traj_oq[0] = s = np.asarray(s0, dtype=float)
    for i in range(STEPS):
        traj_oq[i + 1] = s = oq.step(p, s, float(thrust[i]), moment[i], DT)
    return traj_mj, traj_oq


def quad_positions(p, traj):
    R = traj[:, 12:21].reshape(-1, 3, 3)
    return traj[:, 0:3] - p.cable_length * traj[:, 6:9] - R @ np.asarray(p.offset, dtype=float)


def deviations(p, traj_mj, traj_oq):
    """Largest absolute difference over the run, per physical quantity."""
    parts = {"x_L": slice(0, 3), "v_L": slice(3, 6), "q": slice(6, 9), "omega": slice(9, 12),
             "R": slice(12, 21), "Omega": slice(21, 24)}
    dev = {k: float(np.abs(traj_mj[:, sl] - traj_oq[:, sl]).max()) for k, sl in parts.items()}
    dev["x_Q"] = float(np.abs(quad_positions(p, traj_mj) - quad_positions(p, traj_oq)).max())
    return dev


def assert_agree(p, s0, thrust, moment):
    traj_mj, traj_oq = side_by_side(p, s0, thrust, moment)
    assert np.all(np.isfinite(traj_oq)) and np.all(np.isfinite(traj_mj))
    dev = deviations(p, traj_mj, traj_oq)
    worst = max(dev, key=dev.get)
    report = ", ".join(f"{k} {v:.1e}" for k, v in dev.items())
    print(f"max |MuJoCo - oq.step| over {DURATION} s (bound {BOUND:.0e}): {report}")
    assert dev[worst] <= BOUND, (f"MuJoCo and oq.step differ over {DURATION} s by "
                                 f"{dev[worst]:.2e} in {worst} > {BOUND:.0e}; all: {report}")
    return traj_mj, dev


# --- equilibria: both models must hold them, MuJoCo without any knowledge of eq. 7-11 ---

def test_hanging_below_the_centre_of_mass_is_an_equilibrium_in_mujoco_too():
    """r along b3, thrust (m_Q + m_L) g, M = 0: nothing moves (equations.md §2 checks)."""
    p = oq.Params(quad_mass=0.5, load_mass=0.087, inertia=(2.32e-3, 2.32e-3, 0.4e-3),
                  cable_length=1.0, offset=(0.0, 0.0, -0.1), gravity=9.81)
    s0 = hanging_state()
    traj_mj, _ = assert_agree(p, s0, (p.quad_mass + p.load_mass) * p.gravity, np.zeros(3))
    drift = np.abs(traj_mj - s0).max()
    assert drift <= 1e-10, f"MuJoCo drifts from the hanging equilibrium by {drift:.2e} > 1e-10"


def test_paper_lateral_offset_equilibrium_needs_the_tension_moment():
    """Paper offset r = (0.05, 0.05, -0.05): hanging at rest holds with M = m_L g (r x e3),
    the moment that cancels the tension's moment about the CoM."""
    p = oq.Params.paper()
    r = np.asarray(p.offset, dtype=float)
    assert np.allclose(r, R1)
    s0 = hanging_state()
    moment = p.load_mass * p.gravity * np.cross(r, E3)
    traj_mj, _ = assert_agree(p, s0, (p.quad_mass + p.load_mass) * p.gravity, moment)
    drift = np.abs(traj_mj - s0).max()
    assert drift <= 1e-10, f"MuJoCo drifts from the offset equilibrium by {drift:.2e} > 1e-10"


# --- motion: the offset couples tension, load swing and quadrotor attitude ---

def test_paper_offset_swinging_load_with_constant_inputs():
    """Paper parameters, the load swinging at 30 degrees while the quadrotor rotates."""
    p = oq.Params.paper()
    tilt = np.radians(30.0)
    q = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
    omega = np.cross(q, [0.3, 1.2, 0.4])
    tilt_quad = np.array([[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)], [0, np.sin(0.2), np.cos(0.2)]])
    s0 = oq.state([0.0, 0.0, 1.0], [0.2, -0.1, 0.3], q, omega, tilt_quad, [0.5, -0.8, 1.5])
    assert_agree(p, s0, 1.05 * (p.quad_mass + p.load_mass) * p.gravity, [2e-3, -1e-3, 5e-4])


def test_paper_offset_with_time_varying_inputs():
    """Paper parameters, inputs changing every 10 steps (a zero-order hold, as a controller)."""
    rng = np.random.default_rng(7)
    p = oq.Params.paper()
    assert_agree(p, random_taut_state(rng), *varying_inputs(rng, p))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_states_with_full_inertia_and_large_offsets(seed):
    """Random masses, cable length, non-diagonal J and offsets up to 0.5 m per axis; random
    state (cable in any direction, also above the quadrotor) and time-varying inputs."""
    rng = np.random.default_rng(seed)
    p = random_params(rng, "large", physical=True)
    assert_agree(p, random_taut_state(rng), *varying_inputs(rng, p))


def test_inertia_that_no_rigid_body_has_is_still_modelled_exactly():
    """An SPD J violating the triangle inequality (which offsetquad accepts and the MJCF
    compiler refuses) is written into the compiled model exactly."""
    rng = np.random.default_rng(11)
    Q = random_rotation(rng)
    J = Q @ np.diag([1e-3, 1.5e-3, 4e-3]) @ Q.T   # 1 + 1.5 < 4
    p = oq.Params(quad_mass=0.5, load_mass=0.087, inertia=J.tolist(), cable_length=1.0,
                  offset=(0.1, -0.05, -0.08), gravity=9.81)
    assert_agree(p, random_taut_state(rng), *varying_inputs(rng, p))


def test_zero_offset_is_the_plain_slung_load():
    """r = 0 (Sreenath, Lee & Kumar 2013): the cable pulls at the CoM, so the tension exerts
    no moment; still swinging and tumbling under time-varying inputs."""
    rng = np.random.default_rng(5)
    p = random_params(rng, "zero", physical=True)
    assert np.all(np.asarray(p.offset) == 0.0)
    assert_agree(p, random_taut_state(rng), *varying_inputs(rng, p))


# --- the model itself: conventions, energy and tension at single states ---

@pytest.mark.parametrize("seed", [21, 22])
@pytest.mark.rounding
def test_state_conversion_matches_mujoco_kinematics(seed):
    """to_mujoco/from_mujoco invert each other, and MuJoCo's own forward kinematics put the
    quadrotor CoM at x_Q = x_L - L q - R r (eq. 1), the load at x_L with velocity v_L, and
    give the rod the angular velocity omega (world) and the quadrotor Omega (body)."""
    rng = np.random.default_rng(seed)
    p = random_params(rng, "large", physical=True)
    model = mjcf.build_model(p, DT)
    data = mujoco.MjData(model)
    for _ in range(20):
        s = random_taut_state(rng, rate=2.0)
        mjcf.to_mujoco(p, model, data, s)
        # Sizes: positions |x_L| + L + |r|, velocities |v_L| + L |omega| + |Omega| (1 + |r|).
        pos = np.linalg.norm(s[0:3]) + p.cable_length + np.linalg.norm(p.offset)
        vel_mag = (np.linalg.norm(s[3:6]) + p.cable_length * np.linalg.norm(s[9:12])
                   + np.linalg.norm(s[21:24]) * (1 + np.linalg.norm(p.offset)))
        # Round trip: matrix -> quaternion (10 ops, a sqrt), its normalisation (5), quaternion ->
        # matrix (12), the frames composed back (3): 30 ops on the largest entry.
        back = np.abs(mjcf.from_mujoco(p, model, data) - s).max()
        back_tol = rounding_bound(30, max(pos, vel_mag))
        assert back <= back_tol, f"from_mujoco(to_mujoco(s)) differs from s by {back:.1e} (bound {back_tol:.1e})"
        quad, load = model.body("quad").id, model.body("load").id
        x_q = oq.quad_position(p, s)
        # Forward kinematics through the chain (quaternion -> matrix 12, two frame offsets 3 + 1
        # each) against x_L - L q - R r (6): 26 ops on the position size.
        assert np.abs(data.xipos[quad] - x_q).max() <= rounding_bound(26, pos)
        assert np.abs(data.xipos[load] - s[0:3]).max() <= rounding_bound(26, pos)
        vel = np.zeros(6)   # (angular, linear), world frame, at the body CoM
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, load, vel, 0)
        # Velocities: the joint rates rotated (3 each, twice), crosses with the lever arms (3)
        # and the sums (2), plus the positions' rounding in those arms: 30 ops on vel_mag.
        vel_tol = rounding_bound(30, vel_mag)
        assert np.abs(vel[3:] - s[3:6]).max() <= vel_tol, "load velocity"
        assert np.abs(vel[:3] - s[9:12]).max() <= vel_tol, "rod angular velocity"
        # XBODY: the body frame itself (BODY would be the principal-axes frame of J)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, quad, vel, 1)
        assert np.abs(vel[:3] - s[21:24]).max() <= vel_tol, "quadrotor body rate"


@pytest.mark.parametrize("seed", [31, 32])
def test_energy_and_tension_agree_with_mujoco(seed):
    """MuJoCo's kinetic + potential energy equals oq.energy (paper eq. 2-3), and the force
    MuJoCo's ball joint exerts on the load is -T q with T = oq.tension."""
    rng = np.random.default_rng(seed)
    p = random_params(rng, "large", physical=True)
    model = mjcf.build_model(p, DT)
    data = mujoco.MjData(model)
    for _ in range(20):
        s = random_taut_state(rng, rate=2.0)
        thrust, moment = varying_inputs(rng, p)
        mjcf.to_mujoco(p, model, data, s)
        mjcf.apply_input(p, model, data, thrust[0], moment[0])
        mujoco.mj_forward(model, data)
        mujoco.mj_rnePostConstraint(model, data)
        e_mj, e_oq = float(data.energy.sum()), float(oq.energy(p, s))
        assert abs(e_mj - e_oq) <= 1e-12 * max(1.0, abs(e_oq)), f"energy {e_mj!r} vs {e_oq!r}"
        joint_force = data.cfrc_int[model.body("load").id, 3:]   # on the load, world frame
        t_mj = -joint_force @ s[6:9]
        t_oq = float(oq.tension(p, s, thrust[0], moment[0]))
        assert abs(t_mj - t_oq) <= 1e-9 * max(1.0, abs(t_oq)), f"tension {t_mj!r} vs {t_oq!r} N"
        sideways = np.abs(joint_force + t_mj * s[6:9]).max()
        assert sideways <= 1e-9 * max(1.0, abs(t_oq)), f"rod force not along q: {sideways:.1e} N"
