"""The Gymnasium environments: API conformance (check_env), the documented reward and
termination, residual-zero = the offset controller C_O, and the Rust-batched vector
environment = N single environments step for step."""

from __future__ import annotations

import re
import warnings

import gymnasium as gym  # noqa: E402  (a declared test extra)
import numpy as np
import pytest
from conftest import step_vector_envs
from gymnasium.utils.env_checker import check_env  # noqa: E402

import offsetquad as oq  # noqa: E402
from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv  # noqa: E402
from offsetquad.envs.offset_quad_load import MAX_NUM_ENVS, MAX_SUBSTEPS, OBS_DIM  # noqa: E402


def on_reference(p, traj, t=0.0, shift=(0.0, 0.0, 0.0)):
    """The flat reference state at t, the load moved by ``shift`` (m) with the whole body."""
    ref = oq.OffsetController(p, traj).reference(t)
    return oq.state(np.asarray(ref["x_load"]) + shift, ref["v_load"], ref["q"],
                    np.cross(ref["q"], ref["q_dot"]), ref["R"], ref["Omega"], project=True)


@pytest.mark.parametrize("kwargs", [{}, {"action_mode": "direct"},
                                    {"controller": "zero_offset", "initial_state": "hover"}])
def test_check_env_passes_without_warnings(kwargs):
    env = gym.make("OffsetQuadLoad-v0", **kwargs).unwrapped   # with a spec: every check runs
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught if "gymnasium" in str(w.filename)] == []


def test_registered_ids():
    env = gym.make("offsetquad.envs:OffsetQuadLoad-v0", max_episode_steps=3)
    assert isinstance(env.unwrapped, OffsetQuadLoadEnv)
    envs = gym.make_vec("OffsetQuadLoad-v0", num_envs=3)
    assert isinstance(envs.unwrapped, OffsetQuadLoadVectorEnv) and envs.num_envs == 3
    assert envs.observation_space.shape == (3, OBS_DIM)


def test_seeding_is_deterministic():
    env = OffsetQuadLoadEnv()
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    c, _ = env.reset(seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_zero_residual_is_the_offset_controller():
    """Residual 0: the env flies C_O held over dt = 10 ms, integrated at 1 ms (bit for bit)."""
    p, traj = oq.Params.paper(), oq.Circle(3.0, 0.3)
    env = OffsetQuadLoadEnv(params=p, trajectory=traj)
    s = oq.paper_initial_state()
    env.reset(seed=0, options={"state": s})
    c = oq.OffsetController(p, traj)
    t = 0.0
    for _ in range(50):
        f, M = c.compute(t, s)
        for _ in range(10):
            s = oq.step(p, s[None], np.array([f]), M[None], 1e-3)[0]
        t += 0.01
        env.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(env.state, s)


def test_observation_layout_and_reward_on_the_reference():
    p, traj = oq.Params.paper(), oq.Circle(3.0, 0.3)
    env = OffsetQuadLoadEnv(params=p, trajectory=traj)
    s = on_reference(p, traj)
    obs, _ = env.reset(options={"state": s})
    np.testing.assert_allclose(obs[0:6], 0.0, atol=1e-6)                 # e_x, e_v
    np.testing.assert_allclose(obs[6:24], s[6:24], atol=1e-6)            # q omega R Omega
    np.testing.assert_allclose(obs[24:27], traj.derivatives(0.0)[2], atol=1e-5)
    obs, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    err = np.linalg.norm(obs[0:3])
    assert err < 0.01 and not terminated and not truncated
    assert reward == pytest.approx(np.exp(-err / 0.5), abs=1e-6)
    assert info["tension"] > 0 and info["load_error"] == pytest.approx(err, rel=1e-6)


def test_reward_falls_with_the_error_and_the_action():
    p, traj = oq.Params.paper(), oq.Hover((0.0, 0.0, 0.0))
    env = OffsetQuadLoadEnv(params=p, trajectory=traj, action_mode="direct")
    rewards = []
    for shift in (0.0, 0.5, 1.0):
        env.reset(options={"state": oq.hover_state(p, (shift, 0.0, 0.0))})
        _, r, *_ = env.step(np.zeros(4, np.float32))
        rewards.append(r)
    np.testing.assert_allclose(rewards, np.exp(-np.array([0.0, 0.5, 1.0]) / 0.5), atol=1e-4)
    env.reset(options={"state": oq.hover_state(p)})
    _, r_full, *_ = env.step(np.array([0.0, 1.0, 1.0, 1.0], np.float32))
    assert r_full == pytest.approx(1.0 - 0.01 * 3 / 4, abs=1e-3)


def test_direct_zero_action_holds_hover():
    """a = 0 in direct mode is the hover input: the hanging system stays put, T = m_L g."""
    p = oq.Params.paper()
    env = OffsetQuadLoadEnv(params=p, trajectory=oq.Hover((0, 0, 0)), action_mode="direct",
                            initial_state="hover", init_noise=(0, 0, 0, 0))
    env.reset(seed=0)
    for _ in range(100):
        _, _, terminated, _, info = env.step(np.zeros(4, np.float32))
        assert not terminated
    assert info["load_error"] < 1e-9
    assert info["tension"] == pytest.approx(p.load_mass * p.gravity, rel=1e-9)


def test_termination_far_away_tilted_and_truncation():
    p, traj = oq.Params.paper(), oq.Hover((0.0, 0.0, 0.0))
    env = OffsetQuadLoadEnv(params=p, trajectory=traj, action_mode="direct", max_episode_steps=5)
    env.reset(options={"state": oq.hover_state(p, (3.5, 0.0, 0.0))})   # |e_x| > 3 m
    _, r, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
    assert terminated and not truncated and r < -9.0
    c, s_ = np.cos(np.radians(85)), np.sin(np.radians(85))
    tilted = oq.state((0, 0, 0), (0, 0, 0), (0, 0, -1), (0, 0, 0),
                      [[1, 0, 0], [0, c, -s_], [0, s_, c]], (0, 0, 0))
    env.reset(options={"state": tilted})
    _, _, terminated, _, _ = env.step(np.zeros(4, np.float32))
    assert terminated
    env.reset(options={"state": oq.hover_state(p)})
    flags = [env.step(np.zeros(4, np.float32))[2:4] for _ in range(5)]
    assert flags[:4] == [(False, False)] * 4 and flags[4] == (False, True)


def test_slack_termination_is_optional():
    p, traj = oq.Params.paper(), oq.Hover((0.0, 0.0, 0.0))
    kw = dict(params=p, trajectory=traj, action_mode="direct")
    for flag in (False, True):
        env = OffsetQuadLoadEnv(terminate_on_slack=flag, **kw)
        env.reset(options={"state": oq.hover_state(p)})
        _, _, terminated, _, info = env.step(np.array([-1.0, 0, 0, 0], np.float32))  # no thrust
        assert info["thrust"] == 0.0
        assert terminated == (flag and info["tension"] < 0)


@pytest.mark.parametrize("kwargs", [{"action_mode": "direct", "moment_scale": 0.5}, {}])
def test_vector_env_equals_n_single_envs(kwargs):
    """Same seeds, same actions: OffsetQuadLoadVectorEnv (one batch step) and SyncVectorEnv
    over N OffsetQuadLoadEnv agree exactly, through crashes, time limits and autoresets."""
    n, kw = 4, dict(max_episode_steps=25, init_noise=(0.5, 0.5, 20.0, 20.0), **kwargs)
    vec = OffsetQuadLoadVectorEnv(num_envs=n, **kw)
    ref = gym.vector.SyncVectorEnv([lambda: OffsetQuadLoadEnv(**kw) for _ in range(n)])
    ends = step_vector_envs(vec, ref, n, 80, seeds=(11, 3))
    assert ends[1] > 0                                  # time limits were reached
    if kwargs.get("action_mode") == "direct":
        assert ends[0] > 0                              # random thrust and moment crash


def test_vector_env_info_and_options():
    vec = OffsetQuadLoadVectorEnv(num_envs=3, initial_state="paper")
    obs, info = vec.reset(seed=0)
    assert obs.shape == (3, OBS_DIM) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[0], obs[2])
    _, rew, term, trunc, info = vec.step(np.zeros((3, 4), np.float32))
    assert rew.shape == term.shape == trunc.shape == (3,)
    assert info["tension"].shape == (3,) and info["_tension"].all()


def test_render_rgb_array():
    env = OffsetQuadLoadEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 1.0


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="action_mode"):
        OffsetQuadLoadEnv(action_mode="rotors")
    with pytest.raises(ValueError, match="dt"):
        OffsetQuadLoadEnv(dt=0.0)
    with pytest.raises(ValueError, match="num_envs"):
        OffsetQuadLoadVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="initial_state"):
        OffsetQuadLoadEnv(initial_state="upside-down")


def test_a_reference_refused_at_t0_is_named_by_reset():
    """A 3 m circle at 2 Hz is too fast for the paper's offset: its flat reference at t = 0,
    where initial_state="reference" starts, is refused; the reset says so (and why), while
    the other initial states still reset (and the episode then ends as refused)."""
    with pytest.raises(ValueError, match=r"^initial_state='reference' starts on the controller's flat "
                                         r"reference at t = 0, which it refuses \(the flat reference at "
                                         r"t = 0 must be defined, got none: the flat map .* did not converge"):
        OffsetQuadLoadEnv(trajectory=oq.Circle(3.0, 2.0))     # the constructor resets once
    env = OffsetQuadLoadEnv(trajectory=oq.Circle(3.0, 2.0), initial_state="paper")
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["termination"] == "reference_refused" and "did not converge" in info["refusal"]


# ---------------------------------------------------------------------------------------
# Issue 13, class 8: actions and constructor numbers. Gymnasium convention (documented in
# the module doc): a finite action outside the Box is clipped to [-1, 1]; an action that
# cannot be clipped (non-finite, wrong shape, non-real dtype) is refused before the step,
# and the environment state is unchanged. Class search: every entry point that takes an
# action or a number, `grep -n "def step\|def __init__\|float(\|asarray" python/offsetquad/envs/`.
# ---------------------------------------------------------------------------------------

BAD_ACTIONS = [
    (np.array([np.nan, 0, 0, 0]), ValueError), (np.array([0, 0, np.inf, 0]), ValueError),
    (np.array([0, -np.inf, 0, 0]), ValueError), (np.zeros((2, 2)), ValueError),
    (np.zeros((1, 4)), ValueError), (np.zeros(5), ValueError), (np.zeros(3), ValueError),
    (np.float64(0.0), ValueError), (np.array(["0"] * 4), TypeError),
    (np.zeros(4, dtype=complex), TypeError), (np.zeros(4, dtype=bool), TypeError),
    (np.array([None] * 4), TypeError), ("0000", TypeError), ([0, 0, 0, 1j], TypeError),
    ([0, 0, 0, None], TypeError), ({"a": 1}, TypeError),
]


@pytest.mark.parametrize("mode", ["residual", "direct"])
def test_actions_that_cannot_be_clipped_are_refused_and_change_nothing(mode):
    env = OffsetQuadLoadEnv(action_mode=mode)
    env.reset(seed=1)
    before = (env.state.copy(), env.t, env.steps)
    for action, kind in BAD_ACTIONS:
        with pytest.raises(kind, match="action"):
            env.step(action)
        assert np.array_equal(env.state, before[0]) and (env.t, env.steps) == before[1:]
    # Out-of-range finite actions are clipped: the same step as the clipped action.
    a, b = OffsetQuadLoadEnv(action_mode=mode), OffsetQuadLoadEnv(action_mode=mode)
    a.reset(seed=2)
    b.reset(seed=2)
    for big in ([5.0, -7.0, 1e300, -2.0], [1e-3, 0.5, -0.5, 3]):
        ra, rb = a.step(np.array(big)), b.step(np.clip(big, -1.0, 1.0))
        assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1] and np.isfinite(ra[1])


def test_vector_env_refuses_bad_actions_per_row_and_changes_nothing():
    env = OffsetQuadLoadVectorEnv(num_envs=3)
    env.reset(seed=3)
    before = env.states.copy()
    for row in range(3):
        for bad in (np.nan, np.inf, -np.inf):
            a = np.zeros((3, 4))
            a[row, row] = bad
            with pytest.raises(ValueError, match="finite"):
                env.step(a)
    for action, kind in [(np.zeros((3, 2, 2)), ValueError), (np.zeros((2, 4)), ValueError),
                         (np.zeros(12), ValueError), (np.zeros((3, 4), complex), TypeError),
                         (np.full((3, 4), "x"), TypeError)]:
        with pytest.raises(kind, match="action"):
            env.step(action)
    assert np.array_equal(env.states, before)
    _, reward, *_ = env.step(np.full((3, 4), 9.0))      # clipped, every reward finite
    assert np.isfinite(reward).all()


@pytest.mark.parametrize("kw, kind", [
    ({"max_thrust": -5.0}, ValueError), ({"max_thrust": 0.0}, ValueError),
    ({"max_thrust": np.nan}, ValueError), ({"max_thrust": "5"}, TypeError),
    ({"max_thrust": True}, TypeError), ({"moment_scale": -0.1}, ValueError),
    ({"action_cost": np.inf}, ValueError), ({"crash_penalty": -1.0}, ValueError),
    ({"max_position_error": 0.0}, ValueError), ({"max_tilt_deg": 270.0}, ValueError),
    ({"max_tilt_deg": 1j}, TypeError), ({"reward_scale": np.nan}, ValueError),
    ({"residual_scale": (1.0, -0.1, 0.0, 0.0)}, ValueError),
    ({"residual_scale": (1.0, 0.1)}, ValueError), ({"init_noise": (np.nan, 0, 0, 0)}, ValueError),
    ({"init_noise": ("a", 0, 0, 0)}, TypeError), ({"dt": -0.01}, ValueError),
])
def test_constructor_numbers_are_checked(kw, kind):
    name = next(iter(kw))
    with pytest.raises(kind, match=name):
        OffsetQuadLoadEnv(**kw)
    with pytest.raises(kind, match=name):
        OffsetQuadLoadVectorEnv(num_envs=2, **kw)


# -- issue 18.7: spec.max_episode_steps and why an episode ended ---------------------------

def test_spec_has_max_episode_steps_and_timelimit_truncates():
    env = gym.make("OffsetQuadLoad-v0")
    assert env.spec.max_episode_steps == 1000
    short = gym.make("OffsetQuadLoad-v0", max_episode_steps=3)
    short.reset(seed=0)
    flags = [short.step(np.zeros(4))[3] for _ in range(3)]
    assert flags == [False, False, True]
    long = gym.make("OffsetQuadLoad-v0", max_episode_steps=1002, initial_state="paper",
                    action_mode="residual").unwrapped
    long.reset(seed=0)
    long.steps = 1000              # past the env's own default: the TimeLimit decides alone
    assert long.step(np.zeros(4))[3] is False


@pytest.mark.parametrize("kwargs,reason", [
    ({"max_position_error": 0.01, "init_noise": (0.5, 0.0, 0.0, 0.0)}, "distance"),
    ({"max_tilt_deg": 1.0, "initial_state": "paper"}, "tilt"),
    ({"terminate_on_slack": True, "initial_state": "paper", "action_mode": "direct"}, "slack"),
])
def test_info_says_why_the_episode_ended(kwargs, reason):
    env = OffsetQuadLoadEnv(**kwargs)
    env.reset(seed=1)
    for _ in range(200):
        a = -np.ones(4) if reason == "slack" else np.zeros(4)     # no thrust: the cable goes slack
        _, _, terminated, _, info = env.step(a)
        if terminated:
            break
    assert terminated and info["termination"] == reason


def test_info_termination_non_finite_and_none():
    env = OffsetQuadLoadEnv()
    env.reset(seed=0)
    assert env.step(np.zeros(4))[4]["termination"] is None
    core = env.core
    obs = np.full((1, OBS_DIM), np.nan, dtype=np.float32)
    _, term, why = core.outcome(obs, env.state[None], np.zeros((1, 4)), np.array([False]), np.array([1.0]))
    assert term[0] and why[0] == "non_finite"


def test_vector_info_termination_is_an_array():
    envs = OffsetQuadLoadVectorEnv(num_envs=2, max_position_error=0.01, init_noise=(0.5, 0.0, 0.0, 0.0))
    envs.reset(seed=1)
    _, _, terminated, _, info = envs.step(np.zeros((2, 4)))
    assert list(info["termination"]) == ["distance" if t else "" for t in terminated] and terminated.any()


def test_render_returns_an_rgb_frame():
    env = OffsetQuadLoadEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(4))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0
    assert OffsetQuadLoadEnv().render() is None


# -- review: counts, flags and choices of the constructors -------------------------------
# Class search: every constructor argument of both envs,
# `grep -n "def __init__" -A12 python/offsetquad/envs/*.py` and each name's use in EnvCore.
# A count is an int or NumPy integer in [1, cap] (as_int): a bool or float is a TypeError,
# above the cap a ValueError naming the argument and the cap (substeps=2**70 used to hang
# step in a Python loop). A flag is a bool only; a choice is a str among the choices.

@pytest.mark.parametrize("kw, kind, match", [
    ({"substeps": 2**70}, ValueError, "substeps.*100000"),
    ({"substeps": MAX_SUBSTEPS + 1}, ValueError, "substeps.*100000"),
    ({"substeps": 0}, ValueError, "substeps"), ({"substeps": -3}, ValueError, "substeps"),
    ({"substeps": True}, TypeError, "substeps"), ({"substeps": np.bool_(True)}, TypeError, "substeps"),
    ({"substeps": 3.0}, TypeError, "substeps"), ({"substeps": "3"}, TypeError, "substeps"),
    ({"max_episode_steps": 2**70}, ValueError, "max_episode_steps.*1000000000"),
    ({"max_episode_steps": False}, TypeError, "max_episode_steps"),
    ({"max_episode_steps": 10.5}, TypeError, "max_episode_steps"),
    ({"terminate_on_slack": "yes"}, TypeError, "terminate_on_slack"),
    ({"terminate_on_slack": 1}, TypeError, "terminate_on_slack"),
    ({"terminate_on_slack": None}, TypeError, "terminate_on_slack"),
    ({"hold_compensation": "no"}, TypeError, "hold_compensation"),
    ({"hold_compensation": 0}, TypeError, "hold_compensation"),
    ({"action_mode": 1}, TypeError, "action_mode"), ({"action_mode": None}, TypeError, "action_mode"),
    ({"controller": b"offset"}, TypeError, "controller"), ({"controller": "pid"}, ValueError, "controller"),
    ({"variant": 3}, TypeError, "variant"), ({"initial_state": 5}, ValueError, "initial_state"),
    ({"initial_state": np.zeros(24, complex)}, TypeError, "initial_state"),
    ({"initial_state": np.zeros(24, bool)}, TypeError, "initial_state"),
    ({"initial_state": np.zeros(5)}, ValueError, "initial_state"),
    ({"params": "paper"}, TypeError, "params"),
    ({"dt": True}, TypeError, "dt"), ({"reward_scale": None}, TypeError, "reward_scale"),
    ({"moment_scale": np.bool_(False)}, TypeError, "moment_scale"),
])
def test_constructor_counts_flags_choices_are_checked(kw, kind, match):
    with pytest.raises(kind, match=match):
        OffsetQuadLoadEnv(**kw)
    with pytest.raises(kind, match=match):
        OffsetQuadLoadVectorEnv(num_envs=2, **kw)


def test_gym_make_refuses_huge_substeps_before_any_step():
    with pytest.raises(ValueError, match="substeps"):
        gym.make("OffsetQuadLoad-v0", substeps=2**70)


@pytest.mark.parametrize("num_envs, kind", [(True, TypeError), (np.bool_(True), TypeError),
                                            (2.0, TypeError), ("2", TypeError), (0, ValueError),
                                            (MAX_NUM_ENVS + 1, ValueError), (2**70, ValueError)])
def test_num_envs_is_a_capped_int(num_envs, kind):
    with pytest.raises(kind, match="num_envs"):
        OffsetQuadLoadVectorEnv(num_envs=num_envs)


def test_numpy_ints_and_bools_are_accepted_where_they_fit():
    env = OffsetQuadLoadEnv(substeps=np.int64(3), max_episode_steps=np.int32(5),
                            terminate_on_slack=np.bool_(True), hold_compensation=False)
    assert (env.core.substeps, env.core.max_episode_steps) == (3, 5)
    assert type(env.core.substeps) is int and env.core.terminate_on_slack is True
    vec = OffsetQuadLoadVectorEnv(num_envs=np.int64(2), substeps=np.uint8(2))
    assert vec.num_envs == 2 and vec.core.substeps == 2
    with pytest.raises(ValueError, match="render_mode"):
        OffsetQuadLoadEnv(render_mode="human")
    with pytest.raises(TypeError, match="render_mode"):
        OffsetQuadLoadEnv(render_mode=1)


def test_reset_state_option_is_not_cast():
    env, vec = OffsetQuadLoadEnv(), OffsetQuadLoadVectorEnv(num_envs=2)
    for bad, kind in [(np.zeros(24, complex), TypeError), (["x"] * 24, TypeError),
                      (np.zeros(24, bool), TypeError), (np.zeros(23), ValueError)]:
        with pytest.raises(kind, match="state"):
            env.reset(options={"state": bad})
        with pytest.raises(kind, match="state"):
            vec.reset(options={"state": bad})


@pytest.mark.parametrize("key, box, bad", [("quad_mass", (-1.0, 0.6), "low"), ("load_mass", (0.1, np.inf), None),
                                           ("cable_length", (0.0, 1.0), "low"), ("inertia_scale", (0.5, -2.0), None)])
def test_randomize_ranges_whose_ends_give_a_bad_plant_are_refused_at_construction(key, box, bad):
    """A range is checked when the env is made, not at some later reset: both ends must give a
    valid plant (each constraint is an interval, so every draw between them is then valid).
    The message names randomize, the end and the plant's own complaint."""
    match = rf"^randomize: the {bad} ends of its ranges .*{key}" if bad else rf"randomize\['{key}'\]"
    with pytest.raises(ValueError, match=match):
        OffsetQuadLoadEnv(randomize={key: box})
    with pytest.raises(ValueError, match=match):
        OffsetQuadLoadVectorEnv(2, randomize={key: box})
    OffsetQuadLoadEnv(randomize={key: (0.5, 0.6)}).reset(seed=0)   # a valid range still works


@pytest.mark.parametrize("options", [{"bogus": 1}, {"state": None, "seed": 3}, ["state"], "state"])
def test_reset_refuses_unknown_options(options):
    """An unknown reset option is refused (it used to be ignored), by the single and the vector env."""
    for env in (OffsetQuadLoadEnv(), OffsetQuadLoadVectorEnv(2)):
        with pytest.raises(ValueError, match=r'^options must be None or a dict with the only key "state"'):
            env.reset(seed=0, options=options)
        env.reset(seed=0, options={})           # empty options: the default start
        env.reset(seed=0, options=None)


class _DerivativesOnly:
    """A user trajectory with derivatives(t) and nothing else (no position)."""

    def __init__(self, inner):
        self.inner = inner

    def derivatives(self, t):
        return self.inner.derivatives(t)


@pytest.mark.parametrize("initial_state", ["hover", "reference"])
@pytest.mark.parametrize("form", ["callable", "derivatives_only"])
def test_python_trajectories_of_every_accepted_form_run_as_the_native_one(form, initial_state):
    """The controllers take a plain callable f(t) -> (7, 3) or an object with derivatives(t)
    as a trajectory; the envs take the same and give exactly the native circle's rollouts
    (the same numbers reach the same maths), single and vector, and render."""
    circle = oq.Circle(3.0, 0.3)
    traj = circle.derivatives if form == "callable" else _DerivativesOnly(circle)
    kw = dict(max_episode_steps=20, initial_state=initial_state)
    for make in (lambda t: OffsetQuadLoadVectorEnv(num_envs=3, trajectory=t, **kw),
                 lambda t: gym.vector.SyncVectorEnv([lambda: OffsetQuadLoadEnv(trajectory=t, **kw)
                                                     for _ in range(3)])):
        step_vector_envs(make(traj), make(circle), 3, 30, seeds=(5, 6))
    env = OffsetQuadLoadEnv(trajectory=traj, render_mode="rgb_array", **kw)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.std() > 1.0


@pytest.mark.parametrize("initial_state", ["hover", "paper"])
def test_a_python_trajectory_of_the_wrong_shape_is_named_when_the_env_is_built(initial_state):
    for make in (OffsetQuadLoadEnv, lambda **kw: OffsetQuadLoadVectorEnv(num_envs=2, **kw)):
        with pytest.raises(ValueError, match=r"trajectory\.derivatives\(t\) must return shape \(7, 3\).*got shape \(3,\)"):
            make(trajectory=lambda t: np.zeros(3), initial_state=initial_state)


def _bad_after(t0, row=0, value=np.nan):
    circle = oq.Circle(3.0, 0.3)

    def f(t):
        d = np.array(circle.derivatives(t))
        if t > t0:
            d[row, 0] = value
        return d
    return f


@pytest.mark.parametrize("row, value", [(0, np.nan), (0, np.inf), (2, -np.inf), (1, np.nan)])
@pytest.mark.parametrize("kw", [{}, {"drag": oq.Drag(quad_linear=0.1)}, {"action_mode": "direct"}])
def test_a_trajectory_turning_non_finite_ends_as_a_refused_reference_with_its_cause(kw, row, value):
    """The trajectory's derivatives turn NaN or inf after t = 0.05 s while the state stays
    finite: the episode ends as "reference_refused" (not "non_finite": the state is finite;
    not "distance": an inf the clip would hide), on the step whose observation needs the bad
    reference, with the cause in info["refusal"], a finite observation and reward; single env
    and vector env (its native stepper, and the Python path a vehicle effect takes) alike."""
    bad = "NaN" if np.isnan(value) else ("inf" if value > 0 else "-inf")
    cause = (r"^the flat reference at t = 0\.06\d* must be defined, got none: the trajectory's derivative "
             rf"x_L\^\({row}\) = \[{bad}")
    single = OffsetQuadLoadEnv(trajectory=_bad_after(0.05, row, value), initial_state="paper", **kw)
    single.reset(seed=0)
    for _ in range(10):
        obs, reward, term, _, info = single.step(np.zeros(4, np.float32))
        if term:
            break
    assert term and info["termination"] == "reference_refused" and np.isfinite(single.state).all()
    assert re.match(cause, info["refusal"]), info["refusal"]
    assert np.isfinite(obs).all() and np.isfinite(reward) and reward < 0
    if "drag" in kw:
        return                                   # the vector env takes no vehicle effects
    vec = OffsetQuadLoadVectorEnv(num_envs=2, trajectory=_bad_after(0.05, row, value), initial_state="paper", **kw)
    vec.reset(seed=0)
    for _ in range(10):
        obs, reward, term, _, info = vec.step(np.zeros((2, 4), np.float32))
        if term.any():
            break
    assert term.all() and list(info["termination"]) == ["reference_refused"] * 2
    assert all(re.match(cause, m) for m in info["refusal"]), info["refusal"]
    assert np.isfinite(obs).all() and np.isfinite(reward).all()


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_render_draws_the_finite_part_of_a_path_that_turns_non_finite_later(value):
    env = OffsetQuadLoadEnv(trajectory=_bad_after(0.3, 0, value), initial_state="paper", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.std() > 1.0
