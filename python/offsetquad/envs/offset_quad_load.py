"""``OffsetQuadLoad-v0``: track a load trajectory with a quadrotor carrying it on an offset cable.

The plant is the taut-cable model of offsetquad (Params, default Table II) stepped by
:func:`offsetquad.step` (RK4 with the input held, then projection onto the manifold):
``substeps`` steps of ``dt / substeps`` per environment step, ``dt`` = 0.01 s by default
(100 Hz control, 1 ms integration as in the paper).

Action, ``Box(-1, 1, (4,), float32)``, a = (a_f, a_M1, a_M2, a_M3):

* ``action_mode="residual"`` (default): a correction on top of the offset controller C_O
  (``controller="offset"``, ``variant`` passed through) or C_Z (``"zero_offset"``):
  ``f = f_C + residual_scale[0] a_f`` (N), ``M = M_C + residual_scale[1:] a_M`` (N m,
  body). ``a = 0`` is the model-based controller alone.
* ``action_mode="direct"``: ``f = f_hover (1 + a_f)`` ∈ [0, 2 f_hover] with
  ``f_hover = (m_Q + m_L) g``, ``M = M_trim + moment_scale a_M`` with the trim moment
  ``m_L g (r × e3)`` of :meth:`Params.hover_input`.

Either way the thrust is clipped to [0, ``max_thrust``] (default 3 f_hover).

``rotors`` (an :class:`offsetquad.Rotors`, default None): the input above is the command
to rotors between the controller and the body, mixed, limited (collective thrust, then
roll/pitch, then yaw) and lagged at every substep exactly as in :func:`offsetquad.simulate`;
the rotors start each episode at the hover allocation of ``(f_hover, M_trim)``, and
``info["rotor_thrust"]`` holds their actual thrusts (N) after the step.

Domain randomisation (``randomize``, default None): a dict of uniform ranges ``(low, high)``
over the plant, drawn at every ``reset`` from the env's generator (so ``reset(seed=s)``
draws the same plant; drawn after the initial state, so the start does not depend on it) and reported in ``info["randomization"]``; the controller keeps the
nominal model (``params``), so the draw is a model error. Keys: ``quad_mass`` (kg),
``load_mass`` (kg), ``cable_length`` (m), ``inertia_scale`` (a factor on J), ``offset`` (two
3-vectors, m, body), and with ``rotors``: ``rotor_thrust_max`` (N per rotor) and
``rotor_time_constant`` (s); with ``wind``: ``wind_mean`` (two 3-vectors, m/s, world; for a
Dryden wind the box must exclude the zero vector, its mean carrying the turbulence) and, for
a ``Wind.dryden``, ``wind_intensity`` (m/s, the same on every axis); with ``sensing``:
``sensing_noise_scale`` (a factor on every noise standard deviation). The vector env draws
one plant per copy.

Vehicle effects (issue 16; the single env only, the vector env refuses them): ``wind`` (an
:class:`offsetquad.Wind`), ``drag`` (:class:`offsetquad.Drag`) and ``disturbance``
(:class:`offsetquad.Disturbance`, native terms; a ``Disturbance.callback`` is refused) act on
the plant at every substep exactly as in :func:`offsetquad.simulate` (the wind sampled at
each substep and held over it, the disturbance at the substep's start; the step is
:func:`offsetquad.step_external`). ``sensing`` (:class:`offsetquad.Sensing`, ``rate=None``
only): the controller (residual mode) and the observation see the state of
``round(delay / dt)`` env steps before, with the noise of ``Sensing.measure`` (a fresh seed
per step from the episode's stream); reward and termination use the true state. A Dryden
wind and the sensing noise get a new stream at every ``reset``, with or without
``randomize``: the episode's seed is the Wind's (Sensing's) own ``seed`` plus a number drawn
from the env's generator (after the plant), modulo 2**63, reported in
``info["randomization"]`` as ``wind_seed`` and ``sensing_seed``. So the same ``reset(seed=s)``
gives the same wind and noise, resets without a seed give new ones (as gymnasium's
``np_random`` does for everything else), and changing the Wind's or Sensing's seed changes
them (by exactly the seed's change). The vector env does not run these effects: put the
single env in gymnasium's ``SyncVectorEnv`` (``gym.make_vec(ENV_ID, num_envs=N,
vectorization_mode="sync", wind=...)``).

Actions outside the box are clipped to [−1, 1] (the Gymnasium convention for a ``Box``
action, as ``ClipAction`` does). Actions that cannot be clipped are refused before the
step, which changes nothing: a non-finite entry (NaN, ±inf) raises ``ValueError``, a shape
other than ``(4,)`` (``(N, 4)`` for the vector env) ``ValueError``, and a non-real dtype
(bool, complex, string, object) ``TypeError``. Constructor arguments are checked likewise
(``max_thrust`` > 0, scales and costs finite and >= 0; ``substeps`` an int in [1,
:data:`MAX_SUBSTEPS`], ``max_episode_steps`` in [1, :data:`MAX_STEPS_CAP`], a NumPy integer
is accepted, a bool or float is a ``TypeError``; ``terminate_on_slack`` and
``hold_compensation`` bool only; string options must be a ``str`` (``TypeError``) among the
choices (``ValueError``)).

Observation, ``Box(-OBS_HIGH, OBS_HIGH, (27,), float32)``, each entry clipped to its bound
(:data:`OBS_HIGH`), all world frame except Ω (body)::

    [0:3]   e_x = x_L − x_L^d(t)            m        (bound 10)
    [3:6]   e_v = v_L − v_L^d(t)            m/s      (bound 50)
    [6:9]   q, unit cable direction (suspension point → load)
    [9:12]  ω, cable angular velocity       rad/s    (bound 50)
    [12:21] R, body to world, row-major
    [21:24] Ω, body angular velocity        rad/s    (bound 100)
    [24:27] ẍ_L^d(t), desired load acceleration, m/s² (bound 100)

Reward per step: ``exp(−‖e_x‖ / reward_scale) − action_cost ‖a‖² / 4`` (in [−action_cost,
1]), and ``−crash_penalty`` on the step that terminates.

Termination: the state became non-finite or could not be stepped, the controller refused
to compute an input (residual mode: its flat reference at that time is refused — the
trajectory's derivatives not finite, the heading parallel to the thrust, free fall, or with an
offset a reference too fast for the flat map to converge — while the state is finite; the
state is kept), ``‖e_x‖ > max_position_error`` (m), or the tilt of the body z axis from e3
exceeds ``max_tilt_deg``; ``info["termination"]`` says which (``"non_finite"``,
``"reference_refused"``, ``"distance"``, ``"tilt"``, ``"slack"``; None while the episode
goes on). ``info["refusal"]`` holds the controller's message on a refused step (it names the
cause and its numbers), None otherwise (the vector env: an ``(N,)`` str array, ``""`` where
none). Truncation: ``max_episode_steps`` steps
(default 1000 = 10 s). ``gym.make`` registers that default as ``spec.max_episode_steps``
and truncates with gymnasium's ``TimeLimit`` (``gym.make(ENV_ID, max_episode_steps=N)``
changes it); an env built directly (``OffsetQuadLoadEnv(max_episode_steps=N)``) and the
vector env truncate themselves. A negative cable tension (a real cable would go slack)
does not end the episode unless ``terminate_on_slack`` (reason ``"slack"``); it is
reported in ``info["tension"]`` (N).

Initial state (``initial_state``): ``"reference"`` (default) — on the flat reference at
t = 0 (the controller's ``reference(0)``) with uniform noise: position ±``init_noise[0]`` m,
velocity ±``init_noise[1]`` m/s per axis, the cable and the attitude tilted by up to
``init_noise[2]`` and ``init_noise[3]`` degrees; ``"hover"`` — at rest below the
suspension point at x_L^d(0) with the same position noise; ``"paper"`` — the paper's
initial state (control.md §5), no noise; or a ``(24,)`` array. ``reset(options={"state":
s})`` starts one episode from ``s``.

``render_mode="rgb_array"``: ``render()`` returns the current 3-D frame, an ``(H, W, 3)``
uint8 array (:class:`offsetquad.animation.FrameRenderer`: quadrotor, offset arm, cable,
load, its recent trail and the desired path); without it ``render()`` returns None.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import _core
from ..params import Params
from ..state import STATE_TOL, check_finite_entries, real_array, shape_error
from ..state import as_bool as flag
from ..state import as_choice as choice

__all__ = ["OffsetQuadLoadEnv", "OBS_DIM", "ACT_DIM", "OBS_HIGH", "EnvCore", "TERMINATION_REASONS",
           "MAX_EPISODE_STEPS",
           "MAX_SUBSTEPS", "MAX_STEPS_CAP", "MAX_NUM_ENVS"]

#: Why an episode terminated (``info["termination"]``), in the order they are tested: the
#: state became non-finite or could not be stepped, the controller refused its reference at a
#: finite state (its message in ``info["refusal"]``), ``‖e_x‖ > max_position_error``, the
#: tilt exceeded ``max_tilt_deg``, the tension went negative with ``terminate_on_slack``.
TERMINATION_REASONS = ("non_finite", "reference_refused", "distance", "tilt", "slack")
#: Default episode length, steps (the registered ``spec.max_episode_steps``).
MAX_EPISODE_STEPS = 1000
#: Caps of the counts (ValueError above them): substeps per env step (each one a Python
#: call), episode length, number of copies of the vector env.
MAX_SUBSTEPS = 100_000
MAX_STEPS_CAP = 10**9
MAX_NUM_ENVS = 1_000_000

OBS_DIM = 27
ACT_DIM = 4
#: Bounds of the observation (each entry is clipped to them): e_x 10 m, e_v 50 m/s, q and R
#: 1, ω 50 rad/s, Ω 100 rad/s, ẍ_L^d 100 m/s².
OBS_HIGH = np.concatenate([np.full(3, 10.0), np.full(3, 50.0), np.ones(3), np.full(3, 50.0),
                           np.ones(9), np.full(3, 100.0), np.full(3, 100.0)]).astype(np.float32)


def check_start(name: str, value: Any) -> np.ndarray:
    """A (24,) start state given by the user: real dtype (TypeError naming ``name``), on the
    manifold (ValueError)."""
    a = real_array(name, value)
    if a.shape != (24,):
        raise shape_error(name, "(24,)", a.shape)
    return _core.check_state(a, STATE_TOL)


#: The observation's entries made from the reference (e_x, e_v, ẍ_L^d).
REF_COLUMNS = np.r_[0:6, 24:27]


def trajectory_derivatives(trajectory: Any, t: float) -> np.ndarray:
    """``[x_L^d, ..., x_L^d^(6)]`` (7, 3; world frame, m/s^k for row k) at time ``t`` (s) of
    any trajectory the controllers take: an offsetquad trajectory, an object with
    ``derivatives(t)``, or a callable ``f(t)``. ValueError naming the shape otherwise."""
    f = trajectory.derivatives if hasattr(trajectory, "derivatives") else trajectory
    d = np.asarray(f(float(t)), dtype=float)
    if d.shape != (7, 3):
        raise ValueError(f"trajectory.derivatives(t) must return shape (7, 3) (x_L^d and its "
                         f"derivatives to order 6), got shape {d.shape} at t = {t}")
    return d


def trajectory_position(trajectory: Any, t: Union[float, np.ndarray]) -> np.ndarray:
    """x_L^d (world frame, m) at ``t`` (s; a time: (3,); an array of times: (n, 3)), of any
    trajectory :func:`trajectory_derivatives` takes (its own ``position`` when it has one)."""
    if hasattr(trajectory, "position"):
        return np.asarray(trajectory.position(t), dtype=float)
    if np.ndim(t) == 0:
        return trajectory_derivatives(trajectory, float(t))[0]
    return np.array([trajectory_derivatives(trajectory, float(ti))[0] for ti in np.ravel(t)])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (rad) about the unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


class EnvCore:
    """Configuration and the batched maths shared by the single and the vector environment:
    sampling initial states, turning actions into inputs, observations, rewards and
    terminations for ``N`` systems at once (N = 1 for :class:`OffsetQuadLoadEnv`)."""

    def __init__(self, params: Optional[Params] = None, trajectory: Any = None,
                 action_mode: str = "residual", controller: str = "offset",
                 variant: str = "paper", gains: Any = None,
                 hold_compensation: Optional[bool] = None, dt: float = 0.01,
                 substeps: int = 10, max_episode_steps: int = MAX_EPISODE_STEPS,
                 initial_state: Union[str, Sequence[float], np.ndarray] = "reference",
                 init_noise: Sequence[float] = (0.2, 0.2, 10.0, 10.0),
                 residual_scale: Sequence[float] = (1.0, 0.02, 0.02, 0.01),
                 moment_scale: float = 0.1, max_thrust: Optional[float] = None,
                 reward_scale: float = 0.5, action_cost: float = 0.01,
                 crash_penalty: float = 10.0, max_position_error: float = 3.0,
                 max_tilt_deg: float = 80.0, terminate_on_slack: bool = False,
                 rotors: Optional[_core.Rotors] = None,
                 randomize: Optional[Dict[str, Any]] = None,
                 wind: Optional[_core.Wind] = None, drag: Optional[_core.Drag] = None,
                 sensing: Optional[_core.Sensing] = None,
                 disturbance: Optional[_core.Disturbance] = None) -> None:
        self.p = Params.paper() if params is None else params
        if not isinstance(self.p, _core.Params):
            raise TypeError(f"params must be an oq.Params, got {params!r}")
        self.trajectory = _core.Circle(3.0, 0.3) if trajectory is None else trajectory
        choice("action_mode", action_mode, ("residual", "direct"))
        choice("controller", controller, ("offset", "zero_offset"))
        if not isinstance(variant, str):
            raise TypeError(f"variant must be a str, got {type(variant).__name__} {variant!r}")
        positive = {"dt": dt, "reward_scale": reward_scale, "max_position_error": max_position_error,
                    "max_tilt_deg": max_tilt_deg}
        if max_thrust is not None:
            positive["max_thrust"] = max_thrust
        nonneg = {"moment_scale": moment_scale, "action_cost": action_cost,
                  "crash_penalty": crash_penalty}
        for name, v in {**positive, **nonneg}.items():
            x = _core.as_real(name, v)          # TypeError for bool, complex, str, None
            if not (np.isfinite(x) and (x > 0 if name in positive else x >= 0)):
                raise ValueError(f"{name} must be finite and {'> 0' if name in positive else '>= 0'}, "
                                 f"got {v!r}")
        if _core.as_real("max_tilt_deg", max_tilt_deg) > 180:
            raise ValueError(f"max_tilt_deg must be in (0, 180], got {max_tilt_deg!r}")
        for name, v in (("init_noise", init_noise), ("residual_scale", residual_scale)):
            a = real_array(name, v)
            if a.shape != (4,) or not (np.isfinite(a).all() and (a >= 0).all()):
                raise ValueError(f"{name} must be 4 finite numbers >= 0, got {v!r}")
        # as_int: TypeError for bool/np.bool_/float, ValueError (naming the cap) above it
        substeps = _core.as_int("substeps", substeps, 1, MAX_SUBSTEPS)
        max_episode_steps = _core.as_int("max_episode_steps", max_episode_steps, 1, MAX_STEPS_CAP)
        if hold_compensation is not None:
            hold_compensation = flag("hold_compensation", hold_compensation)
        self.action_mode, self.controller_kind, self.variant = action_mode, controller, variant
        self.gains, self.hold_compensation = gains, hold_compensation
        self.dt, self.substeps, self.max_episode_steps = float(dt), substeps, max_episode_steps
        self.init_noise = real_array("init_noise", init_noise).reshape(4)
        self.residual_scale = real_array("residual_scale", residual_scale).reshape(4)
        self.moment_scale = float(moment_scale)
        self.f_hover, self.m_trim = self.p.hover_input()
        self.max_thrust = 3.0 * self.f_hover if max_thrust is None else float(max_thrust)
        self.reward_scale, self.action_cost = float(reward_scale), float(action_cost)
        self.crash_penalty, self.max_position_error = float(crash_penalty), float(max_position_error)
        self.cos_max_tilt = float(np.cos(np.radians(float(max_tilt_deg))))
        self.terminate_on_slack = flag("terminate_on_slack", terminate_on_slack)
        if isinstance(initial_state, str):
            choice("initial_state", initial_state, ("reference", "hover", "paper"),
                   "a (24,) state")
            self.initial_state: Union[str, np.ndarray] = initial_state
        else:
            self.initial_state = check_start("initial_state", initial_state)
        if rotors is not None and not isinstance(rotors, _core.Rotors):
            raise TypeError(f"rotors must be None or an oq.Rotors, got {type(rotors).__name__} {rotors!r}")
        self.rotors = rotors
        self.wind, self.drag, self.sensing, self.disturbance = check_vehicle(wind, drag, sensing, disturbance)
        self.randomize = check_randomize(randomize, rotors, wind, sensing)
        self.check_draw_ends()          # fail early on a range whose ends give a bad plant
        self.make_controller()          # fail early on a bad variant/gains
        if not isinstance(self.trajectory, _core.Trajectory):
            trajectory_derivatives(self.trajectory, 0.0)  # fail early on a Python one's shape
        self.action_space = spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self.observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, (OBS_DIM,), np.float32)

    def make_controller(self) -> _core.Controller:
        kw: Dict[str, Any] = {"gains": self.gains}
        if self.hold_compensation is not None:
            kw["hold_compensation"] = self.hold_compensation
        if self.controller_kind == "offset":
            return _core.OffsetController(self.p, self.trajectory, variant=self.variant, **kw)
        return _core.ZeroOffsetController(self.p, self.trajectory, **kw)

    # -- initial states -----------------------------------------------------------------

    def sample_initial(self, rng: np.random.Generator, ctrl: _core.Controller) -> np.ndarray:
        """One initial state (24,), drawn with ``rng`` (same draws for every env)."""
        if not isinstance(self.initial_state, str):
            return self.initial_state.copy()
        if self.initial_state == "paper":
            return _core.paper_initial_state()
        npos, nvel, ncable, natt = self.init_noise
        dx = rng.uniform(-npos, npos, size=3)
        if self.initial_state == "hover":
            return _core.hover_state(self.p, trajectory_position(self.trajectory, 0.0) + dx, 0.0)
        try:
            ref = ctrl.reference(0.0)
        except ValueError as e:
            raise ValueError(f"initial_state='reference' starts on the controller's flat reference at "
                             f"t = 0, which it refuses ({e}); or use another initial_state") from None
        q = _rotation(_random_unit(rng), np.radians(rng.uniform(0, ncable))) @ ref["q"]
        omega = np.cross(ref["q"], ref["q_dot"])
        omega = omega - omega.dot(q) * q
        R = _rotation(_random_unit(rng), np.radians(rng.uniform(0, natt))) @ ref["R"]
        v = ref["v_load"] + rng.uniform(-nvel, nvel, size=3)
        return _core.check_state(np.concatenate([ref["x_load"] + dx, v, q, omega, R.ravel(),
                                                 ref["Omega"]]), STATE_TOL, True)

    # -- one step for N systems ---------------------------------------------------------

    @staticmethod
    def check_actions(actions: Any, shape: Tuple[int, ...]) -> np.ndarray:
        """``actions`` as float64 of ``shape``, clipped to [-1, 1]; refused when they cannot
        be clipped (see the module doc): TypeError for a non-real dtype, ValueError for
        another shape or a non-finite entry."""
        a = real_array("action", actions)
        if a.shape != shape:
            raise shape_error("action", str(shape), a.shape)
        check_finite_entries("action", a, rows=True)   # one line: the first bad entry (a batch's row)
        return np.clip(a, -1.0, 1.0)

    def inputs(self, actions: np.ndarray, states: np.ndarray, times: np.ndarray,
               controllers: List[_core.Controller], active: Optional[np.ndarray] = None
               ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Thrust (N,), moment (N, 3), a failure flag (N,) and the controllers' refusals (N,)
        (their messages, ``""`` where none) for actions (N, 4). Only the controllers of
        ``active`` rows (default all) are called: a call updates their memory."""
        a = np.clip(np.asarray(actions, dtype=float).reshape(-1, ACT_DIM), -1.0, 1.0)
        n = len(a)
        failed = np.zeros(n, dtype=bool)
        refusals = np.full(n, "", dtype=object)
        if self.action_mode == "direct":
            thrust = self.f_hover * (1.0 + a[:, 0])
            moment = self.m_trim + self.moment_scale * a[:, 1:]
        else:
            thrust, moment = np.full(n, self.f_hover), np.tile(self.m_trim, (n, 1))
            for i in range(n):
                if active is not None and not active[i]:
                    continue
                try:
                    # held for one env step: the hold compensation acts as in oq.simulate
                    thrust[i], moment[i] = controllers[i].compute(float(times[i]), states[i], dt=self.dt)
                except (ValueError, ArithmeticError) as exc:   # the controller refuses
                    thrust[i], moment[i], failed[i] = self.f_hover, self.m_trim, True
                    refusals[i] = str(exc) or type(exc).__name__
            thrust = thrust + self.residual_scale[0] * a[:, 0]
            moment = moment + self.residual_scale[1:] * a[:, 1:]
        return np.clip(thrust, 0.0, self.max_thrust), moment, failed, refusals

    def draw(self, rng: np.random.Generator) -> Tuple[_core.Params, Optional[_core.Rotors], Dict[str, Any]]:
        """One randomised plant and its rotors (the nominal ones without ``randomize``) and
        the draw, key by key in sorted order."""
        if not self.randomize:
            return self.p, self.rotors, {}
        d: Dict[str, Any] = {}
        for k in sorted(self.randomize):
            lo, hi = self.randomize[k]
            d[k] = rng.uniform(lo, hi) if np.ndim(lo) == 0 else rng.uniform(lo, hi).tolist()
        plant, rotors = self.plant_of(d)
        return plant, rotors, {k: float(v) if np.ndim(v) == 0 else v for k, v in d.items()}

    def check_draw_ends(self) -> None:
        """Builds the plant and rotors at the low ends of every ``randomize`` range, then at the
        high ends: each constraint on them is an interval (a mass > 0, ...), so every draw
        between the ends is valid when both ends are. A bad end is a ValueError naming it."""
        for end, name in ((0, "low"), (1, "high")):
            d = {k: (float(r[end]) if np.ndim(r[end]) == 0 else list(r[end])) for k, r in (self.randomize or {}).items()}
            try:
                self.plant_of(d)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"randomize: the {name} ends of its ranges ({d}) give an invalid plant: {exc}") from None

    def plant_of(self, d: Dict[str, Any]) -> Tuple[_core.Params, Optional[_core.Rotors]]:
        """The plant and rotors of one draw ``d`` (the ``randomize`` keys that it holds)."""
        plant = self.p.replace(**{k: d[k] for k in ("quad_mass", "load_mass", "cable_length") if k in d},
                               **({"offset": tuple(d["offset"])} if "offset" in d else {}),
                               **({"inertia": np.asarray(self.p.inertia) * d["inertia_scale"]}
                                  if "inertia_scale" in d else {}))
        rotors = self.rotors
        if rotors is not None and ("rotor_thrust_max" in d or "rotor_time_constant" in d):
            rotors = _core.Rotors(rotors.positions, rotors.spin, d.get("rotor_thrust_max", rotors.thrust_max),
                                  rotors.thrust_min, yaw_coeff=rotors.yaw_coeff,
                                  time_constant=d.get("rotor_time_constant", rotors.time_constant))
        return plant, rotors

    @property
    def has_vehicle(self) -> bool:
        """True when wind, drag, sensing or a disturbance is set (the per-substep
        :func:`offsetquad.step_external` path)."""
        return any(v is not None for v in (self.wind, self.drag, self.sensing, self.disturbance))

    def needs_per_copy(self) -> bool:
        """For the vector env: True when its copies must be stepped one by one (rotors or
        randomised plants); vehicle effects (wind, drag, sensing, disturbance) are refused
        there (ValueError)."""
        if self.has_vehicle:
            raise ValueError(vector_refusal([k for k in VEHICLE_KEYWORDS if getattr(self, k) is not None]))
        return self.rotors is not None or bool(self.randomize)

    def draw_vehicle(self, rng: np.random.Generator, d: Dict[str, Any]) -> "_Episode":
        """The episode's wind and sensing from the draw ``d`` (updated with the seeds drawn
        from ``rng``: ``wind_seed`` for a Dryden wind, ``sensing_seed`` with sensing)."""
        wind = self.wind
        if wind is not None:
            seed = None
            if wind.intensity is not None:      # the Wind's own seed plus a draw
                seed = d["wind_seed"] = (wind_seed(wind) + int(rng.integers(0, 2**62))) % 2**63
            intensity = d.get("wind_intensity")
            wind = wind.replace(mean=d.get("wind_mean"), seed=seed,
                                intensity=None if intensity is None else float(intensity))
        sensing = self.sensing
        if sensing is not None:
            d["sensing_seed"] = (sensing.seed + int(rng.integers(0, 2**62))) % 2**63
            scale = float(d.get("sensing_noise_scale", 1.0))
            sensing = _core.Sensing({k: v * scale for k, v in sensing.noise.items()}, sensing.delay)
        return _Episode(self, wind, sensing, d.get("sensing_seed", 0))

    def _vehicle_substeps(self, s: np.ndarray, thrust: np.ndarray, moment: np.ndarray,
                          rotor: Optional[np.ndarray], plant: _core.Params, rotors: Any,
                          episode: "_Episode", t: float, step: int
                          ) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """One env step of one system with the vehicle effects: ``substeps`` steps of
        :func:`offsetquad.step_external` (rotors first with ``rotors``), as in ``simulate``."""
        h = self.dt / self.substeps
        thrust = np.ascontiguousarray(thrust, dtype=float).reshape(-1)
        moment = np.ascontiguousarray(moment, dtype=float).reshape(-1, 3)
        for j in range(self.substeps):
            fb, mb = thrust, moment
            if rotors is not None:
                fb, mb, rotor, _ = _core.rotors_step(rotors, rotor, thrust, moment, h)
            t_j = t + j * h
            ext = None if self.disturbance is None else np.concatenate(self.disturbance.at(t_j))
            s = _core.step_external(plant, s, fb, mb, h, drag=self.drag,
                                    wind=episode.wind_at(step * self.substeps + j), external=ext)
        return s, rotor

    def rotor_start(self, n: int, rotors: Any = None) -> Optional[np.ndarray]:
        """The rotor thrusts (n, k) at the start of an episode: the hover allocation of
        ``rotors`` (default the nominal ones; None without rotors)."""
        r = self.rotors if rotors is None else rotors
        if r is None:
            return None
        return np.tile(r.allocate(self.f_hover, self.m_trim)[0], (n, 1))

    def _substeps(self, s: np.ndarray, thrust: np.ndarray, moment: np.ndarray,
                  rotor: Optional[np.ndarray], plants: Optional[List[_core.Params]] = None,
                  rotors: Optional[List[Any]] = None) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        h = self.dt / self.substeps
        thrust = np.ascontiguousarray(thrust, dtype=float).reshape(-1)
        moment = np.ascontiguousarray(moment, dtype=float).reshape(-1, 3)
        if plants is not None:          # randomised plants: each row with its own
            out = np.empty_like(s)
            r_out = None if rotor is None else np.empty_like(rotor)
            for i in range(len(s)):
                core = _RowCore(self, plants[i], rotors[i] if rotors else self.rotors)
                out[i:i + 1], ri = core._substeps(s[i:i + 1], thrust[i:i + 1], moment[i:i + 1],
                                                  None if rotor is None else rotor[i:i + 1])
                if r_out is not None and ri is not None:
                    r_out[i] = ri[0]
            return out, r_out
        for _ in range(self.substeps):
            if self.rotors is None:
                s = _core.step(self.p, s, thrust, moment, h)
            else:
                fb, mb, rotor, _ = _core.rotors_step(self.rotors, rotor, thrust, moment, h)
                s = _core.step(self.p, s, fb, mb, h)
        return s, rotor

    def integrate(self, states: np.ndarray, thrust: np.ndarray, moment: np.ndarray,
                  rotor: Optional[np.ndarray] = None, plants: Optional[List[_core.Params]] = None,
                  rotors: Optional[List[Any]] = None
                  ) -> Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """``substeps`` RK4 steps of the batch (one Rust call each, and one for the rotors
        with ``rotors``); rows that fail keep their last state (and rotor thrusts) and are
        flagged. Returns the states, the failure flags and the rotor thrusts (n, k)."""
        try:
            s, r = self._substeps(states, thrust, moment, rotor, plants, rotors)
            return s, ~np.isfinite(s).all(axis=1), r
        except ValueError:                 # one bad row refuses the batch: step row by row
            out, failed = states.copy(), np.zeros(len(states), dtype=bool)
            r_out = None if rotor is None else rotor.copy()
            for i in range(len(states)):
                try:
                    si, ri = self._substeps(states[i:i + 1], thrust[i:i + 1], moment[i:i + 1],
                                            None if rotor is None else rotor[i:i + 1],
                                            None if plants is None else plants[i:i + 1],
                                            None if rotors is None else rotors[i:i + 1])
                    out[i], failed[i] = si[0], not np.isfinite(si).all()
                    if r_out is not None and ri is not None:
                        r_out[i] = ri[0]
                except ValueError:
                    failed[i] = True
            return out, failed, r_out

    def reference(self, times: np.ndarray) -> np.ndarray:
        """Desired load position, velocity, acceleration at each time: (N, 3, 3)."""
        return np.stack([trajectory_derivatives(self.trajectory, t)[:3] for t in times])

    def observe(self, states: np.ndarray, times: np.ndarray) -> np.ndarray:
        return self.observe_reference(states, self.reference(times))

    @staticmethod
    def observe_reference(states: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """The observation of ``states`` (N, 24) given the desired load position, velocity and
        acceleration ``ref`` (N, 3, 3) at their times."""
        obs = np.concatenate([states[:, 0:3] - ref[:, 0], states[:, 3:6] - ref[:, 1],
                              states[:, 6:24], ref[:, 2]], axis=1)
        obs = np.clip(obs.astype(np.float32), -OBS_HIGH, OBS_HIGH)
        # A reference that is not finite (inf too, which the clip would hide) leaves its row
        # NaN: trajectory_refusals names it and ends the episode there.
        bad = ~np.isfinite(ref.reshape(len(ref), -1)).all(axis=1)
        obs[np.ix_(bad, REF_COLUMNS)] = np.nan
        return obs

    def outcome(self, obs: np.ndarray, states: np.ndarray, actions: np.ndarray,
                failed: np.ndarray, tension: np.ndarray, refused: Optional[np.ndarray] = None
                ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reward (N,), termination (N,) and its reason (N,) of the step that led to ``obs``:
        the first of :data:`TERMINATION_REASONS` that holds, "" where not terminated.
        ``refused`` (N,): the rows whose controller refused a finite state (``failed`` ones), or
        whose trajectory's reference turned non-finite (:meth:`trajectory_refusals`)."""
        err = np.linalg.norm(obs[:, 0:3].astype(float), axis=1)
        a = np.clip(np.asarray(actions, dtype=float).reshape(-1, ACT_DIM), -1.0, 1.0)
        reward = np.exp(-err / self.reward_scale) - self.action_cost * np.sum(a * a, axis=1) / 4.0
        bad_obs = ~np.isfinite(obs).all(axis=1)
        refused = np.zeros(len(err), bool) if refused is None else refused
        causes = {"non_finite": (failed | bad_obs) & ~refused,
                  "reference_refused": refused,
                  "distance": err > self.max_position_error,
                  "tilt": states[:, 20] < self.cos_max_tilt,                # R[2, 2] = b3 · e3
                  "slack": (tension < 0) if self.terminate_on_slack else np.zeros(len(err), bool)}
        reason = np.full(len(err), "", dtype=object)
        for name in reversed(TERMINATION_REASONS):     # the first reason wins
            reason[causes[name]] = name
        terminated = reason != ""
        reward = np.where(terminated, reward - self.crash_penalty, reward)
        return reward, terminated, reason

    def trajectory_refusals(self, obs: np.ndarray, states: np.ndarray, failed: np.ndarray,
                            times: np.ndarray, refusal: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """``(obs, refusal)``: ``refusal`` (N,) with a message for each row whose step went
        through to a finite state but whose observation is not finite, because the trajectory's
        reference at the row's time (``times``) is not (its derivatives turned non-finite),
        which the controller refuses at its next step; the message is that refusal (a
        zero-offset map of the trajectory names the same cause). Those rows' non-finite
        observation entries become 0, so the observation and the reward stay finite."""
        bad = ~np.isfinite(obs).all(axis=1) & np.isfinite(states).all(axis=1)
        if not bad.any():
            return obs, refusal
        obs = obs.copy()
        obs[bad] = np.nan_to_num(obs[bad], nan=0.0)
        rows = np.flatnonzero(bad & ~failed & (refusal == ""))
        refusal, probe = refusal.copy(), _core.ZeroOffsetController(self.p, self.trajectory)
        for i in rows:
            try:
                probe.reference(float(times[i]))
                refusal[i] = f"the trajectory's reference at t = {float(times[i])} is not finite"
            except ValueError as exc:
                refusal[i] = str(exc)
        return obs, refusal

    def tension(self, states: np.ndarray, thrust: np.ndarray, moment: np.ndarray,
                plants: Optional[List[_core.Params]] = None) -> np.ndarray:
        try:
            if plants is not None:
                return np.array([float(_core.tension(pl, states[i], float(thrust[i]), moment[i]))
                                 for i, pl in enumerate(plants)])
            return np.asarray(_core.tension(self.p, states, thrust, moment), dtype=float).reshape(-1)
        except ValueError:
            return np.full(len(states), np.nan)


class _Episode:
    """One episode's vehicle effects: the wind samples (grown on demand: a prefix of a
    longer sample is the shorter sample) and the sensing with its delay line."""

    def __init__(self, core: EnvCore, wind: Optional[_core.Wind], sensing: Optional[_core.Sensing],
                 seed: int) -> None:
        self.wind, self.sensing, self.seed, self.h = wind, sensing, seed, core.dt / core.substeps
        self.samples = np.zeros((0, 3))
        self.delay = 0 if sensing is None else int(round(sensing.delay / core.dt))
        self.past: List[np.ndarray] = []

    def wind_at(self, k: int) -> Optional[np.ndarray]:
        if self.wind is None:
            return None
        if k >= len(self.samples):
            self.samples = np.asarray(self.wind.sample(self.h, max(2 * len(self.samples), k + 1, 1024)))
        return self.samples[k]

    def sense(self, state: np.ndarray, step: int) -> np.ndarray:
        """What the controller and the observation see at env step ``step``."""
        if self.sensing is None:
            return state
        self.past = (self.past + [state.copy()])[-(self.delay + 1):]
        seen = self.past[0]
        noisy = _core.Sensing(self.sensing.noise, seed=(self.seed + step) % 2**62).measure(seen, 1)
        return np.asarray(noisy)[0]


#: The env's vehicle-effect keywords (the single env only).
VEHICLE_KEYWORDS = ("wind", "drag", "sensing", "disturbance")


def vector_refusal(given: Sequence[str]) -> str:
    """The vector env's refusal of the vehicle effects (``given``: the keywords or
    ``randomize`` keys the user gave), saying what to use instead."""
    return (f"the vector env (gym.make_vec's default) does not run wind, drag, sensing or disturbance, "
            f"nor randomize's wind_*/sensing_* keys; got {', '.join(given)}. Use the single env in "
            f"gymnasium's SyncVectorEnv: gym.make_vec('OffsetQuadLoad-v0', num_envs=N, "
            f"vectorization_mode='sync', wind=..., ...)")


def wind_seed(wind: _core.Wind) -> int:
    """The seed of a Dryden ``wind`` (0 for the others)."""
    return 0 if wind.seed is None else wind.seed


def check_vehicle(wind: Any, drag: Any, sensing: Any, disturbance: Any) -> Tuple[Any, Any, Any, Any]:
    """The env's vehicle effects checked: each None or its class; TypeError/ValueError naming it."""
    for name, v, cls in (("wind", wind, _core.Wind), ("drag", drag, _core.Drag),
                         ("sensing", sensing, _core.Sensing), ("disturbance", disturbance, _core.Disturbance)):
        if v is not None and not isinstance(v, cls):
            raise TypeError(f"{name} must be None or an oq.{cls.__name__}, got {type(v).__name__} {v!r}")
    if sensing is not None and sensing.rate is not None:
        raise ValueError(f"sensing.rate must be None in the env (it observes once per env step), got {sensing.rate!r}")
    if disturbance is not None and disturbance.has_callback:
        raise ValueError("disturbance: a Disturbance.callback runs in oq.simulate only; use Disturbance.constant, sinusoid or pulse")
    return wind, drag, sensing, disturbance


class _RowCore:
    """One row's plant and rotors for :meth:`EnvCore._substeps` (randomised plants)."""

    def __init__(self, core: EnvCore, p: _core.Params, rotors: Any) -> None:
        self.p, self.rotors, self.dt, self.substeps = p, rotors, core.dt, core.substeps

    _substeps = EnvCore._substeps


#: The keys of ``randomize`` and whether each is a 3-vector.
RANDOMIZE_KEYS = {"quad_mass": False, "load_mass": False, "cable_length": False, "inertia_scale": False,
                  "offset": True, "rotor_thrust_max": False, "rotor_time_constant": False,
                  "wind_mean": True, "wind_intensity": False, "sensing_noise_scale": False}


def check_options(options: Any) -> None:
    """``reset``'s ``options``: None or a dict whose only key is ``"state"`` (a start); a
    ValueError names what else it got (an unknown key is refused, not ignored)."""
    if options is not None and not (isinstance(options, dict) and set(options) <= {"state"}):
        raise ValueError(f'options must be None or a dict with the only key "state" (the start), got {options!r}')


def check_randomize(randomize: Optional[Dict[str, Any]], rotors: Any, wind: Any = None,
                    sensing: Any = None) -> Optional[Dict[str, Any]]:
    """``randomize`` checked: known keys, ``(low, high)`` finite with low <= high (3-vectors for
    ``offset`` and ``wind_mean``), rotor keys only with rotors, wind keys only with wind
    (``wind_intensity`` with a Dryden wind, >= 0), ``sensing_noise_scale`` (>= 0) only with
    sensing; ValueError/TypeError naming the key."""
    if randomize is None:
        return None
    if not isinstance(randomize, dict):
        raise TypeError(f"randomize must be a dict of (low, high) ranges, got {type(randomize).__name__}")
    out: Dict[str, Any] = {}
    for k, v in randomize.items():
        if k not in RANDOMIZE_KEYS:
            raise ValueError(f"randomize has no key {k!r}; expected one of {', '.join(RANDOMIZE_KEYS)}")
        needs = {"rotor_": (rotors, "rotors="), "wind_": (wind, "wind="), "sensing_": (sensing, "sensing=")}
        for prefix, (obj, what) in needs.items():
            if k.startswith(prefix) and obj is None:
                raise ValueError(f"randomize[{k!r}] needs {what}")
        if k == "wind_intensity" and wind.intensity is None:
            raise ValueError(f"randomize[{k!r}] needs a Wind.dryden, got {wind!r}")
        a = real_array(f"randomize[{k!r}]", v)
        want = (2, 3) if RANDOMIZE_KEYS[k] else (2,)
        if a.shape != want or not np.isfinite(a).all() or np.any(a[0] > a[1]):
            raise ValueError(f"randomize[{k!r}] must be (low, high) with low <= high, shape {want}, got {v!r}")
        if k in ("wind_intensity", "sensing_noise_scale") and a[0] < 0:
            raise ValueError(f"randomize[{k!r}] must be >= 0, got {v!r}")
        if k == "wind_mean" and wind.intensity is not None and np.all((a[0] <= 0) & (a[1] >= 0)):
            # The box holds the zero vector: a draw at or near it (a Dryden wind refuses a zero
            # mean: V = |mean| carries the turbulence) would fail or degenerate at some reset.
            raise ValueError(f"randomize[{k!r}] must exclude the zero vector for a Wind.dryden (its "
                             f"mean carries the turbulence: V = |mean| > 0), got {v!r}, whose box holds "
                             f"[0, 0, 0]; give a range with low > 0 or high < 0 on at least one axis, "
                             f"e.g. ([1, -1, 0], [3, 1, 0])")
        out[k] = (a[0], a[1]) if RANDOMIZE_KEYS[k] else (float(a[0]), float(a[1]))
    return out


class OffsetQuadLoadEnv(gym.Env):
    """A quadrotor carrying a cable-suspended load from an offset point, tracking a desired
    load trajectory. See the module docstring for action, observation, reward and
    termination; every keyword of :class:`EnvCore` is accepted."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, render_mode: Optional[str] = None, **kwargs: Any) -> None:
        if render_mode is not None:
            choice("render_mode", render_mode, ("rgb_array",), "None")
        self.render_mode = render_mode
        self.core = EnvCore(**kwargs)
        self.action_space = self.core.action_space
        self.observation_space = self.core.observation_space
        self.controller = self.core.make_controller()
        self.state = self.core.sample_initial(np.random.default_rng(0), self.controller)
        self.rotor_thrust = self.core.rotor_start(1)
        self.plant, self.plant_rotors, self.draw = self.core.p, self.core.rotors, {}
        self.episode = self.core.draw_vehicle(np.random.default_rng(0), {})
        self.seen = self.state
        self.t, self.steps = 0.0, 0
        self._renderer: Any = None
        self._trail: List[np.ndarray] = []

    @property
    def params(self) -> _core.Params:
        return self.core.p

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
              ) -> Tuple[np.ndarray, Dict[str, Any]]:
        super().reset(seed=seed)
        self.controller.reset()
        check_options(options)
        if options and "state" in options:
            self.state = check_start('options["state"]', options["state"])
        else:
            self.state = self.core.sample_initial(self.np_random, self.controller)
        # After the initial state: the same seed gives the same start with or without randomize.
        self.plant, self.plant_rotors, self.draw = self.core.draw(self.np_random)
        if self.core.has_vehicle:       # after the plant: the same seed, the same plant
            self.episode = self.core.draw_vehicle(self.np_random, self.draw)
        self.rotor_thrust = self.core.rotor_start(1, self.plant_rotors)
        self.t, self.steps = 0.0, 0
        self._trail = [self.state[0:3].copy()]
        self.seen = self.episode.sense(self.state, 0)
        obs = self.core.observe(self.seen[None], np.array([self.t]))[0]
        info: Dict[str, Any] = {"t": self.t}
        if self.draw:
            info["randomization"] = dict(self.draw)
        return obs, info

    def step(self, action: np.ndarray) -> Tuple[np.ndarray, float, bool, bool, Dict[str, Any]]:
        c = self.core
        a = c.check_actions(action, (ACT_DIM,)).reshape(1, ACT_DIM)
        s0 = self.state[None]
        seen = self.seen if c.sensing is not None else self.state     # what the controller sees
        thrust, moment, bad_input, refusal = c.inputs(a, seen[None], np.array([self.t]), [self.controller])
        rand = bool(c.randomize)
        if c.has_vehicle:
            s1, bad_step, rotor = self._vehicle_step(s0, thrust, moment)
        else:
            s1, bad_step, rotor = c.integrate(s0, thrust, moment, self.rotor_thrust,
                                              [self.plant] if rand else None, [self.plant_rotors] if rand else None)
        failed = bad_input | bad_step
        s1 = np.where(failed[:, None], s0, s1)
        if rotor is not None and not failed[0]:
            self.rotor_thrust = rotor
        self.state, self.t, self.steps = s1[0], self.t + c.dt, self.steps + 1
        obs = c.observe(s1, np.array([self.t]))
        obs, refusal = c.trajectory_refusals(obs, s1, failed, np.array([self.t]), refusal)
        tension = c.tension(s1, thrust, moment, [self.plant] if rand else None)
        reward, terminated, reason = c.outcome(obs, s1, a, failed, tension, refusal != "")
        if c.sensing is not None:       # the controller and the agent see the sensed state
            self.seen = self.episode.sense(self.state, self.steps)
            obs = np.nan_to_num(c.observe(self.seen[None], np.array([self.t])), nan=0.0)
        # Made by gym.make, gymnasium's TimeLimit (spec.max_episode_steps) truncates.
        truncated = bool(self.spec is None and self.steps >= c.max_episode_steps and not terminated[0])
        self._trail.append(self.state[0:3].copy())
        info = {"t": self.t, "tension": float(tension[0]), "thrust": float(thrust[0]),
                "moment": moment[0].copy(), "load_error": float(np.linalg.norm(obs[0, 0:3])),
                "failed": bool(failed[0]), "termination": reason[0] or None,
                "refusal": refusal[0] or None}
        if self.rotor_thrust is not None:
            info["rotor_thrust"] = self.rotor_thrust[0].copy()
        return obs[0], float(reward[0]), bool(terminated[0]), truncated, info

    def _vehicle_step(self, s0: np.ndarray, thrust: np.ndarray, moment: np.ndarray
                      ) -> Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        try:
            s1, rotor = self.core._vehicle_substeps(s0, thrust, moment, self.rotor_thrust, self.plant,
                                                    self.plant_rotors, self.episode, self.t, self.steps)
            return s1, ~np.isfinite(s1).all(axis=1), rotor
        except ValueError:              # a state the step refuses or that overflows
            return s0.copy(), np.ones(1, dtype=bool), self.rotor_thrust

    def render(self) -> Optional[np.ndarray]:
        if self.render_mode != "rgb_array":
            return None
        from ..animation import FrameRenderer, system_geometry

        x_l, x_q, R = system_geometry(self.core.p, self.state[None])
        if self._renderer is None:
            path = trajectory_position(self.core.trajectory,
                                       np.linspace(0.0, self.core.dt * self.core.max_episode_steps, 200))
            path = path[np.isfinite(path).all(axis=1)]   # a trajectory that turns non-finite later
            pts = np.vstack([path, x_l, x_q])
            lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
            self._renderer = FrameRenderer(self.core.p, list(zip(lo, hi)), desired=path, blit=True,
                                           figsize=(6.4, 5.4), dpi=100, scale=3.0)
        self._renderer.draw(x_l[0], x_q[0], R[0], trail=np.array(self._trail[-300:]),
                            label=f"t = {self.t:5.2f} s")
        return self._renderer.rgb()

    def close(self) -> None:
        self._renderer = None
