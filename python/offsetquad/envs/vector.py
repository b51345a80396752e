"""N copies of ``OffsetQuadLoad-v0`` stepped together by the Rust batch step.

:class:`OffsetQuadLoadVectorEnv` advances all ``num_envs`` systems with one
:func:`offsetquad.step` call on an ``(N, 24)`` batch per substep (parallel in Rust, GIL
released for large N), and is step-for-step identical to
``gymnasium.vector.SyncVectorEnv`` over N :class:`OffsetQuadLoadEnv` with the same keywords:
same seeding (``reset(seed=s)`` seeds copy i with ``s + i``), same next-step autoreset
(the step after an episode ends resets that copy, returns its first observation, reward 0
and no termination), same observations, rewards and flags.

``gym.make_vec("OffsetQuadLoad-v0", num_envs=N)`` builds it (``vector_entry_point``).
It does not run wind, drag, sensing or disturbances (nor ``randomize``'s ``wind_*`` and
``sensing_*`` keys) and refuses them (``ValueError``) before anything else; for them use the
single env in gymnasium's ``SyncVectorEnv``: ``gym.make_vec("OffsetQuadLoad-v0", num_envs=N,
vectorization_mode="sync", wind=...)``.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import _core
from ..state import STATE_TOL, real_array, shape_error
from .offset_quad_load import ACT_DIM, MAX_NUM_ENVS, VEHICLE_KEYWORDS, EnvCore, check_options, vector_refusal

__all__ = ["OffsetQuadLoadVectorEnv"]


def _is_seed(s: Any) -> bool:
    """An integer (Python or NumPy), not a bool."""
    return isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_))


class OffsetQuadLoadVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~offsetquad.envs.OffsetQuadLoadEnv` in one batch.

    Every keyword of the single environment but the vehicle effects (wind, drag, sensing,
    disturbance: see the module doc) is accepted and shared by all copies.
    Observations are ``(N, 27)`` float32, actions ``(N, 4)`` in [−1, 1]; infos are dicts of
    ``(N, ...)`` arrays (``t``, ``tension``, ``thrust``, ``moment``, ``load_error``,
    ``failed``, ``termination``, ``refusal``: the controller's message where it refused
    the reference, ``""`` elsewhere), each with its ``_key`` mask.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, render_mode: Optional[str] = None, **kwargs: Any) -> None:
        self.num_envs = _core.as_int("num_envs", num_envs, 1, MAX_NUM_ENVS)
        if render_mode is not None:
            raise ValueError("the vector environment does not render; use OffsetQuadLoadEnv")
        # Before EnvCore: its checks would ask for wind= that this env then refuses.
        rand = kwargs.get("randomize")
        given = [k for k in VEHICLE_KEYWORDS if kwargs.get(k) is not None] + (
            [f"randomize[{k!r}]" for k in rand if str(k).startswith(("wind_", "sensing_"))]
            if isinstance(rand, dict) else [])
        if given:
            raise ValueError(vector_refusal(given))
        self.core = EnvCore(**kwargs)
        self.single_action_space = self.core.action_space
        self.single_observation_space = self.core.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        c = self.core
        # The copies' controllers: one ControllerBatch (per-copy memory) and the whole step
        # in Rust (EnvStepper) for a native trajectory on the ideal plant; per-copy
        # controllers otherwise (a Python trajectory, rotors or randomised plants).
        self._proto = c.make_controller()
        self.batch = _core.ControllerBatch(self._proto, self.num_envs)
        self.stepper: Optional[_core.EnvStepper] = None
        self.controllers: List[_core.Controller] = []
        if isinstance(c.trajectory, _core.Trajectory) and not c.needs_per_copy():
            residual = c.residual_scale if c.action_mode == "residual" else None
            self.stepper = _core.EnvStepper(c.p, c.trajectory, c.dt, c.substeps, c.f_hover, c.m_trim,
                                            c.max_thrust, residual_scale=residual,
                                            moment_scale=c.moment_scale)
        else:
            self.controllers = [c.make_controller() for _ in range(self.num_envs)]
        self._rngs: List[Optional[np.random.Generator]] = [None] * self.num_envs
        self.states = np.stack([c.sample_initial(np.random.default_rng(0), self._proto)
                                for _ in range(self.num_envs)])
        self.rotor_thrust = self.core.rotor_start(self.num_envs)
        self.plants = [self.core.p] * self.num_envs
        self.plant_rotors = [self.core.rotors] * self.num_envs
        self.draws: List[Dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self.times = np.zeros(self.num_envs)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i] = seeding.np_random()[0]
        return self._rngs[i]  # type: ignore[return-value]

    def _reset_one(self, i: int, options: Optional[Dict[str, Any]]) -> None:
        if self.controllers:
            self.controllers[i].reset()
        else:
            rows = np.zeros(self.num_envs, dtype=bool)
            rows[i] = True
            self.batch.reset(rows)
        state = None if not options or "state" not in options else options["state"]
        if state is not None:
            a = real_array('options["state"]', state)
            if a.shape not in ((24,), (self.num_envs, 24)):
                raise shape_error('options["state"]', f"(24,) or ({self.num_envs}, 24)", a.shape)
            self.states[i] = _core.check_state(a if a.ndim == 1 else a[i], STATE_TOL)
        else:
            self.states[i] = self.core.sample_initial(self._rng(i), self._proto)
        if self.core.randomize:
            self.plants[i], self.plant_rotors[i], self.draws[i] = self.core.draw(self._rng(i))
        if self.rotor_thrust is not None:
            self.rotor_thrust[i] = self.core.rotor_start(1, self.plant_rotors[i])[0]
        self.times[i], self.steps[i] = 0.0, 0

    def reset(self, *, seed: Union[int, Sequence[Optional[int]], None] = None,
              options: Optional[Dict[str, Any]] = None) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Resets every copy; ``seed`` an int (copy i gets ``seed + i``) or a list of N."""
        check_options(options)
        want = f"None, an int >= 0 or a list of {self.num_envs} of them (None entries keep a copy's stream)"
        if seed is None:
            seeds: Sequence[Optional[int]] = [None] * self.num_envs
        elif _is_seed(seed):
            if seed < 0:
                raise ValueError(f"seed must be {want}, got {seed!r}")
            seeds = [int(seed) + i for i in range(self.num_envs)]
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
        else:
            if isinstance(seed, (str, bytes)) or not isinstance(seed, (Sequence, np.ndarray)):
                raise TypeError(f"seed must be {want}, got {type(seed).__name__} {seed!r}")
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be {want}, got a list of {len(seeds)}")
            for i, s in enumerate(seeds):
                if s is not None and not (_is_seed(s) and s >= 0):
                    raise (ValueError if _is_seed(s) else TypeError)(
                        f"seed[{i}] must be None or an int >= 0, got {type(s).__name__} {s!r}")
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i] = seeding.np_random(int(s))[0]
            self._reset_one(i, options)
        self._autoreset[:] = False
        obs = self.core.observe(self.states, self.times)
        info: Dict[str, Any] = {"t": self.times.copy(), "_t": np.ones(self.num_envs, dtype=bool)}
        if self.core.randomize:
            info["randomization"] = [dict(d) for d in self.draws]
            info["_randomization"] = np.ones(self.num_envs, dtype=bool)
        return obs, info

    def step(self, actions: np.ndarray
             ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Dict[str, Any]]:
        c, n = self.core, self.num_envs
        a = c.check_actions(actions, (n, ACT_DIM))
        restart = self._autoreset.copy()
        for i in np.flatnonzero(restart):
            self._reset_one(int(i), None)
        s0 = self.states
        times = np.where(restart, self.times, self.times + c.dt)
        if self.stepper is not None:
            s1, thrust, moment, failed, tension, desired, refused = self.stepper.step(
                self.batch, s0, self.times, a, ~restart)
            obs = c.observe_reference(s1, desired)
            refusal = np.full(n, "", dtype=object)
            for i in np.flatnonzero(refused):   # the message, from the row's state and time
                refusal[i] = self.stepper.refusal(self.batch, int(i), s0[i], self.times[i]) or "refused"
        else:
            thrust, moment, bad_input, refusal = c.inputs(a, s0, self.times, self.controllers, active=~restart)
            rand = bool(c.randomize)
            s1, bad_step, rotor = c.integrate(s0, thrust, moment, self.rotor_thrust,
                                              self.plants if rand else None, self.plant_rotors if rand else None)
            failed = bad_input | bad_step
            s1 = np.where((failed | restart)[:, None], s0, s1)
            if rotor is not None and self.rotor_thrust is not None:
                self.rotor_thrust = np.where((failed | restart)[:, None], self.rotor_thrust, rotor)
            obs = c.observe(s1, times)
            tension = c.tension(s1, thrust, moment, self.plants if rand else None)
        steps = np.where(restart, self.steps, self.steps + 1)
        obs, refusal = c.trajectory_refusals(obs, s1, failed | restart, times, refusal)
        reward, terminated, reason = c.outcome(obs, s1, a, failed, tension, refusal != "")
        truncated = (steps >= c.max_episode_steps) & ~terminated
        reward = np.where(restart, 0.0, reward)
        terminated &= ~restart
        truncated &= ~restart
        self.states, self.times, self.steps = s1, times, steps
        self._autoreset = terminated | truncated
        stepped = ~restart
        info = {"t": times.copy(), "tension": tension, "thrust": thrust, "moment": moment,
                "load_error": np.linalg.norm(obs[:, 0:3].astype(float), axis=1), "failed": failed,
                "termination": np.where(terminated, reason, "").astype(str),
                "refusal": np.where(terminated, refusal, "").astype(str)}
        if self.rotor_thrust is not None:
            info["rotor_thrust"] = self.rotor_thrust.copy()
        infos: Dict[str, Any] = {}
        for k, v in info.items():
            infos[k], infos[f"_{k}"] = v, (np.ones(n, dtype=bool) if k == "t" else stepped.copy())
        return obs, reward.astype(np.float64), terminated, truncated, infos
