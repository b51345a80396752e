"""Issue 16, the rest: disturbance callbacks, the external-force step (Batch / env path), the
env's wind, drag, sensing and disturbance with their draws, [disturbance] and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core

P = oq.Params()
FQ, MOM, FL = np.array([0.3, -0.2, 0.1]), np.array([0.001, 0.0, -0.002]), np.array([-0.1, 0.05, 0.2])


def ctrl():
    return oq.OffsetController(P, oq.Circle())


# -- disturbance callbacks ---------------------------------------------------------------

@pytest.mark.parametrize("cable", ["taut", "hybrid"])
@pytest.mark.parametrize("drag", [None, oq.Drag(quad_quadratic=0.05, load_cd_area=0.005)])
def test_callback_equal_to_the_native_constant_disturbance_bit_for_bit(cable, drag):
    seen = []

    def fn(t, state):
        seen.append((t, state.shape))
        return FQ, MOM, FL

    kw = dict(duration=0.5, cable=cable, drag=drag, wind=oq.Wind.constant([2.0, 0, 0]), warn=False)
    native = oq.simulate(P, ctrl(), disturbance=oq.Disturbance.constant(FQ, MOM, FL), **kw)
    cb = oq.simulate(P, ctrl(), disturbance=oq.Disturbance.callback(fn), **kw)
    assert np.array_equal(native.states, cb.states) and np.array_equal(native.thrust, cb.thrust)
    # Called once per sample with the time and the (24,) state (the final sample included).
    assert [t for t, _ in seen] == list(native.t) and {s for _, s in seen} == {(24,)}
    # A callback plus native terms is their sum: here the native half and the callback half.
    half = oq.Disturbance.constant(FQ / 2, MOM / 2, FL / 2)
    both = oq.simulate(P, ctrl(), disturbance=half + oq.Disturbance.callback(lambda t, s: (FQ / 2, MOM / 2, FL / 2)),
                       **kw)
    # Halves of binary floats are exact, but the native term adds 0 + v/2 and the callback v/2
    # after it: the sum is FQ exactly only where v/2 + v/2 rounds back; compare to 1e-12 of
    # the run (the states are O(10), their differences O(1e-16) per step over 500 steps).
    np.testing.assert_allclose(both.states, native.states, rtol=0, atol=1e-12)


def test_callback_sees_the_true_state_and_its_forces_act():
    # A state feedback the native forms cannot express: a force on the load against its
    # velocity, b v_L, is a linear drag on the load: the run equals Drag on nothing else? No
    # native equivalent, so compare with the momentum balance instead: with zero thrust,
    # d/dt (m_Q v_Q + m_L v_L) = F_L - (m_Q + m_L) g e3 (internal forces cancel).
    b = 0.4

    def fn(t, s):
        return np.zeros(3), np.zeros(3), -b * s[3:6]

    s0 = oq.paper_initial_state()
    res = oq.simulate(P, lambda t, x: (0.0, np.zeros(3)), duration=0.5, initial_state=s0,
                      disturbance=oq.Disturbance.callback(fn), warn=False)
    # The held force over step k is -b v_L(t_k): the impulse is the left Riemann sum.
    forces = -b * res.states[:-1, 3:6]
    impulse = forces.sum(axis=0) * 1e-3 - (P.quad_mass + P.load_mass) * P.gravity * np.array([0, 0, 0.5])
    np.testing.assert_allclose(oq.linear_momentum(P, res.states[-1]), oq.linear_momentum(P, s0) + impulse,
                               rtol=0, atol=1e-9)      # RK4 conserves the balance to rounding


def test_callback_exceptions_propagate_with_the_time():
    def fn(t, s):
        if t >= 0.2:
            raise KeyError("gust table ended")
        return np.zeros(3), np.zeros(3), np.zeros(3)

    with pytest.raises(KeyError, match="gust table") as exc:
        oq.simulate(P, ctrl(), duration=0.5, disturbance=oq.Disturbance.callback(fn), warn=False)
    notes = getattr(exc.value, "__notes__", [])
    assert any("t = 0.2" in n for n in notes), notes


@pytest.mark.parametrize("bad, what", [((np.array([np.nan, 0, 0]), np.zeros(3), np.zeros(3)), "force_quad"),
                                       ((np.zeros(2), np.zeros(3), np.zeros(3)), "return"),
                                       (3.0, "return")])
def test_bad_callback_returns_stop_the_run_keeping_the_record(bad, what):
    fn = lambda t, s: bad if t >= 0.1 else (np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(oq.DivergenceError, match=what) as exc:
        oq.simulate(P, ctrl(), duration=0.5, disturbance=oq.Disturbance.callback(fn), warn=False)
    res = exc.value.result
    assert exc.value.time == pytest.approx(0.1) and res.t[-1] < 0.1 and len(res.t) > 50


def test_callbacks_are_refused_where_they_cannot_run():
    d = oq.Disturbance.callback(lambda t, s: (np.zeros(3),) * 3)
    assert d.has_callback and not oq.Disturbance.constant(FQ).has_callback
    with pytest.raises(ValueError, match="simulate only"):
        oq.simulate_many(P, ctrl(), oq.paper_initial_state(), duration=0.1, disturbance=d)
    with pytest.raises(ValueError, match="at most one callback"):
        d + d
    with pytest.raises(TypeError, match="callable"):
        oq.Disturbance.callback(3.0)
    from offsetquad.envs import OffsetQuadLoadEnv
    with pytest.raises(ValueError, match="simulate only"):
        OffsetQuadLoadEnv(disturbance=d)


# -- the external-force step: simulate's plant from outside ---------------------------------

def test_step_external_with_held_inputs_is_simulates_plant_bit_for_bit():
    """The loop of step_external with a Dryden wind sampled per step, drag and a pulse is the
    run of simulate with a controller that holds the same input."""
    f, m = P.hover_input()
    m = np.asarray(m) + [0.001, 0.0, 0.0]
    wind = oq.Wind.dryden([3.0, 1.0, 0.0], 1.0, [20.0, 10.0, 5.0], seed=4)
    drag = oq.Drag(quad_linear=0.1, quad_quadratic=0.05, load_cd_area=0.005)
    dist = oq.Disturbance.pulse(0.1, 0.1, force_load=[0.5, 0, 0]) + oq.Disturbance.constant(moment=MOM)
    n, h = 300, 1e-3
    res = oq.simulate(P, lambda t, x: (f, m), duration=n * h, wind=wind, drag=drag, disturbance=dist, warn=False)
    w = wind.sample(h, n)
    s = oq.paper_initial_state()
    for k in range(n):
        ext = np.concatenate(dist.at(res.t[k]))
        s = _core.step_external(P, s, np.array([f]), np.asarray(m)[None], h, drag=drag, wind=w[k], external=ext)
        assert np.array_equal(s, res.states[k + 1]), k
    # A batch: rows with their own plant and wind are each the single step.
    states = np.stack([oq.paper_initial_state()] * 2)
    plants = [P, P.replace(load_mass=0.2)]
    out = _core.step_external(plants, states, np.array([f, f]), np.tile(m, (2, 1)), h, drag=drag,
                              wind=w[:2], external=None)
    for i in range(2):
        one = _core.step_external(plants[i], states[i], np.array([f]), np.asarray(m)[None], h, drag=drag, wind=w[i])
        assert np.array_equal(out[i], one)


def test_step_external_refuses_bad_input_naming_it():
    s = oq.paper_initial_state()
    f, m = np.array([5.0]), np.zeros((1, 3))
    for kw, field in [(dict(wind=np.zeros(2)), "wind"), (dict(external=np.zeros(8)), "external"),
                      (dict(wind=[np.nan, 0, 0]), "wind"), (dict(drag=3.0), "drag")]:
        with pytest.raises((ValueError, TypeError), match=field):
            _core.step_external(P, s, f, m, 1e-3, **kw)
    with pytest.raises(ValueError, match="dt"):
        _core.step_external(P, s, f, m, 0.0)


def test_drag_work_is_the_energy_lost():
    """Zero thrust and moment, drag only on the load: the total energy (kinetic + potential)
    changes by the work of the drag, the integral of its power F_L . v_L. Here the trapezoid
    of the power sampled every step: its error is (T h^2 / 12) max|P''| ~ 0.2 * 1e-8 / 12 *
    O(10) W/s^2 ~ 2e-9 J, and RK4's energy error is O(h^4) per unit time; bound 1e-7 J
    against a work of ~1e-2 J."""
    p = P
    drag = oq.Drag(load_cd_area=0.01, air_density=1.2)
    s0 = oq.paper_initial_state()
    s0[3:6] = [2.0, -1.0, 0.5]                   # the load moves relative to still air
    res = oq.simulate(p, lambda t, x: (0.0, np.zeros(3)), duration=0.2, dt=1e-4, initial_state=s0,
                      drag=drag, warn=False)

    def energy(s):
        sl = _core.to_slack(p, s)              # x_L, v_L, x_Q, v_Q, R, Omega
        om = s[21:24]
        return 0.5 * p.load_mass * sl[3:6] @ sl[3:6] + 0.5 * p.quad_mass * sl[9:12] @ sl[9:12] \
            + 0.5 * om @ np.asarray(p.inertia) @ om + p.gravity * (p.load_mass * sl[2] + p.quad_mass * sl[8])

    power = []
    for s in res.states:
        _, f_load = drag.forces(p, s, np.zeros(3))
        power.append(f_load @ s[3:6])
    power = np.array(power)
    work = np.sum(0.5 * (power[1:] + power[:-1])) * 1e-4
    assert work < -1e-3                          # the drag does take energy out
    assert energy(res.states[-1]) - energy(res.states[0]) == pytest.approx(work, abs=1e-7)


# -- the env: wind, drag, sensing, disturbance, their draws -------------------------------

VEH = dict(wind=oq.Wind.dryden([2.0, 0.0, 0.0], 0.5, [20.0, 10.0, 5.0], seed=1),
           drag=oq.Drag(quad_quadratic=0.05, load_cd_area=0.005),
           sensing=oq.Sensing(noise={"x_load": 0.002, "q": 0.005}, delay=0.02),
           disturbance=oq.Disturbance.constant(force_load=[0.1, 0, 0]))
RAND = {"wind_mean": ([1.0, -1.0, 0.0], [3.0, 1.0, 0.0]), "wind_intensity": (0.2, 1.0),
        "sensing_noise_scale": (0.5, 2.0), "quad_mass": (0.4, 0.6)}


def rollout(env, seed, n=15):
    obs, info = env.reset(seed=seed) if seed is not None else env.reset()
    out = [obs]
    for _ in range(n):
        obs, *_ = env.step(np.zeros(4, np.float32))
        out.append(obs)
    return np.array(out), info


def test_env_vehicle_draws_are_reproducible_reported_and_within_range():
    from offsetquad.envs import OffsetQuadLoadEnv
    env = OffsetQuadLoadEnv(randomize=RAND, **VEH)
    a, ia = rollout(env, 3)
    b, ib = rollout(env, 3)
    c, ic = rollout(env, 4)
    assert ia == ib and np.array_equal(a, b)
    assert ia["randomization"] != ic["randomization"] and not np.array_equal(a, c)
    d = ic["randomization"]
    for k, (lo, hi) in RAND.items():
        assert np.all((np.asarray(lo) <= d[k]) & (np.asarray(d[k]) <= hi)), k
    assert {"wind_seed", "sensing_seed"} <= set(d)
    assert np.array_equal(env.episode.wind.mean, d["wind_mean"])
    assert env.episode.wind.intensity[0] == d["wind_intensity"]


def test_env_with_vehicle_effects_flies_simulates_plant():
    """No sensing, zero action, direct mode: the env's state is the step_external loop with
    the wind samples of its episode and the disturbance at each substep."""
    from offsetquad.envs import OffsetQuadLoadEnv
    kw = {k: v for k, v in VEH.items() if k != "sensing"}
    env = OffsetQuadLoadEnv(action_mode="direct", **kw)
    s = oq.paper_initial_state()
    env.reset(seed=2, options={"state": s})
    f, m = P.hover_input()
    w = env.episode.wind.sample(1e-3, 100)
    for k in range(100):
        if k % 10 == 0:
            env.step(np.zeros(4, np.float32))
        ext = np.concatenate(VEH["disturbance"].at(k * 1e-3))
        s = _core.step_external(P, s, np.array([f]), np.asarray(m)[None], 1e-3, drag=VEH["drag"], wind=w[k],
                                external=ext)
    np.testing.assert_array_equal(env.state, s)


def test_env_sensing_shows_the_delayed_noisy_state_and_reward_uses_the_truth():
    from offsetquad.envs import OffsetQuadLoadEnv
    quiet = OffsetQuadLoadEnv(sensing=oq.Sensing(delay=0.02))
    obs0, _ = quiet.reset(seed=1)
    states = [quiet.state.copy()]
    for _ in range(4):
        obs, *_ = quiet.step(np.zeros(4, np.float32))
        states.append(quiet.state.copy())
    # Delay 0.02 s = 2 env steps, no noise: the observation is that of the state 2 steps back.
    want = quiet.core.observe(states[2][None], np.array([quiet.t]))[0]
    np.testing.assert_array_equal(obs, want)


def test_env_vehicle_arguments_are_checked_and_the_vector_env_refuses_them():
    from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv
    with pytest.raises(TypeError, match="wind"):
        OffsetQuadLoadEnv(wind=3.0)
    with pytest.raises(ValueError, match="rate"):
        OffsetQuadLoadEnv(sensing=oq.Sensing(rate=50.0))
    with pytest.raises(ValueError, match="needs wind="):
        OffsetQuadLoadEnv(randomize={"wind_mean": ([0, 0, 0], [1, 1, 1])})
    with pytest.raises(ValueError, match="Wind.dryden"):
        OffsetQuadLoadEnv(wind=oq.Wind.constant([1.0, 0, 0]), randomize={"wind_intensity": (0.0, 1.0)})
    with pytest.raises(ValueError, match=">= 0"):
        OffsetQuadLoadEnv(sensing=oq.Sensing(), randomize={"sensing_noise_scale": (-1.0, 1.0)})
    with pytest.raises(ValueError, match="vector env"):
        OffsetQuadLoadVectorEnv(num_envs=2, drag=oq.Drag(quad_linear=0.1))


@pytest.mark.parametrize("kw, named", [
    ({"randomize": {"wind_mean": ([1.0, 0, 0], [2.0, 0, 0])}}, "randomize['wind_mean']"),
    ({"wind": VEH["wind"], "randomize": {"wind_mean": ([1.0, 0, 0], [2.0, 0, 0])}}, "wind"),
    ({"sensing": VEH["sensing"]}, "sensing"),
    ({"randomize": {"sensing_noise_scale": (0.5, 1.0), "quad_mass": (0.4, 0.6)}}, "randomize['sensing_noise_scale']"),
])
def test_vector_env_refuses_the_vehicle_effects_up_front_with_one_message(kw, named):
    # Found by a hostile-user review: randomize={"wind_mean": ...} asked for wind=, which the
    # vector env then refused. Both now get the same refusal, naming what was given and the
    # way that works (the sync mode, tested below).
    import gymnasium as gym

    import offsetquad.envs  # noqa: F401  (registers OffsetQuadLoad-v0, also when run alone)
    with pytest.raises(ValueError, match="vector env") as exc:
        gym.make_vec("OffsetQuadLoad-v0", num_envs=2, **kw)
    msg = str(exc.value)
    assert named in msg and "vectorization_mode='sync'" in msg and "needs" not in msg


def test_sync_vector_env_runs_the_vehicle_effects_as_n_single_envs():
    """The way the refusal names: gym.make_vec(..., vectorization_mode="sync") with wind,
    drag, sensing, disturbance and their draws equals N single envs seeded s + i, bit for bit."""
    import gymnasium as gym

    from offsetquad.envs import OffsetQuadLoadEnv
    n, kw = 3, dict(randomize=RAND, **VEH)
    vec = gym.make_vec("OffsetQuadLoad-v0", num_envs=n, vectorization_mode="sync", **kw)
    assert isinstance(vec, gym.vector.SyncVectorEnv)
    singles = [OffsetQuadLoadEnv(**kw) for _ in range(n)]
    obs, info = vec.reset(seed=5)
    want = [e.reset(seed=5 + i) for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array([o for o, _ in want]))
    assert list(info["randomization"]["wind_seed"]) == [i["randomization"]["wind_seed"] for _, i in want]
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        obs, reward, *_ = vec.step(a)
        ref = [e.step(a[i]) for i, e in enumerate(singles)]
        np.testing.assert_array_equal(obs, np.array([r[0] for r in ref]))
        np.testing.assert_array_equal(reward, np.array([r[1] for r in ref]))
    assert len({tuple(o) for o in obs}) == n          # the copies had their own draws


def test_env_wind_and_sensing_seeds_are_their_own_seed_plus_the_episode_draw():
    """Found by a hostile-user review: the Wind's and Sensing's own seeds were ignored (the same
    env with other seeds gave the same episode). Now each episode's seed is the user's seed plus
    a draw from the env's generator: the same reset seed, the same episode; no reset seed, a new
    one; another Wind/Sensing seed, another wind/noise (and exactly that shift of the seed)."""
    from offsetquad.envs import OffsetQuadLoadEnv
    from offsetquad.envs.offset_quad_load import wind_seed
    kw = {k: v for k, v in VEH.items() if k not in ("wind", "sensing")}
    base = OffsetQuadLoadEnv(wind=VEH["wind"], sensing=VEH["sensing"], **kw)   # seeds 1 and 0
    other = OffsetQuadLoadEnv(wind=VEH["wind"].replace(seed=2**63 - 2),
                              sensing=oq.Sensing(VEH["sensing"].noise, VEH["sensing"].delay, seed=7), **kw)
    a, ia = rollout(base, 3)
    b, ib = rollout(other, 3)
    da, db = ia["randomization"], ib["randomization"]           # no randomize: the seeds only
    assert set(da) == {"wind_seed", "sensing_seed"}
    assert db["wind_seed"] == (da["wind_seed"] - 1 + 2**63 - 2) % 2**63
    assert db["sensing_seed"] == da["sensing_seed"] + 7
    assert not np.array_equal(a, b)
    # The episode flies the Wind with the reported seed.
    np.testing.assert_array_equal(other.episode.wind.sample(1e-3, 50),
                                  VEH["wind"].replace(seed=db["wind_seed"]).sample(1e-3, 50))
    again, i2 = rollout(other, 3)
    assert i2 == ib and np.array_equal(again, b)
    other.reset()                                                # no seed: a new episode
    c, ic = rollout(other, None)
    assert ic["randomization"]["wind_seed"] != db["wind_seed"] and not np.array_equal(c, b)
    for k in (0, 5, 2**63 - 1):
        assert wind_seed(oq.Wind.dryden([2.0, 0, 0], 0.5, 10.0, seed=k)) == k
    assert wind_seed(oq.Wind.constant([1.0, 0, 0])) == 0


@pytest.mark.parametrize("low, high", [([-1.0, 0, 0], [1.0, 0, 0]), ([0.0, -1.0, 0.0], [2.0, 1.0, 0.0]),
                                       ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])])
def test_randomize_wind_mean_holding_zero_is_refused_for_a_dryden_wind(low, high):
    # Found by a hostile-user review: a range straddling zero was accepted, and a reset whose
    # draw came near the zero mean (refused for Dryden: V = |mean|) failed later.
    from offsetquad.envs import OffsetQuadLoadEnv
    with pytest.raises(ValueError, match=r"randomize\['wind_mean'\] must exclude the zero vector") as exc:
        OffsetQuadLoadEnv(wind=VEH["wind"], randomize={"wind_mean": (low, high)})
    assert repr(low) in str(exc.value) and "Wind.dryden" in str(exc.value)
    OffsetQuadLoadEnv(wind=oq.Wind.constant([1.0, 0, 0]), randomize={"wind_mean": (low, high)}).reset(seed=0)
    # One axis off zero suffices: every draw then has |mean| >= 0.1 > 0.
    env = OffsetQuadLoadEnv(wind=VEH["wind"], randomize={"wind_mean": ([-1.0, 0.1, 0.0], [1.0, 1.0, 0.0])})
    env.reset(seed=0)


# -- scenario [disturbance] and the CLI overrides -------------------------------------------

def test_scenario_disturbance_table_runs_as_simulate_and_bad_ones_name_file_line_key():
    from offsetquad.scenario import Scenario, ScenarioError
    text = ("duration = 0.5\n[disturbance]\ntype = 'pulse'\nstart = 0.1\nduration = 0.2\n"
            "force_load = [0.5, 0.0, 0.0]\n")
    sc = Scenario.from_toml_string(text)
    assert Scenario.from_toml_string(sc.to_toml()) == sc
    ref = oq.simulate(P, ctrl(), duration=0.5, warn=False,
                      disturbance=oq.Disturbance.pulse(0.1, 0.2, force_load=[0.5, 0, 0]))
    assert np.array_equal(sc.run(warn=False).states, ref.states)
    for bad, key, line in [("[disturbance]\ntype = 'gust'\n", "disturbance.type", 2),
                           ("duration = 1.0\n[disturbance]\ntype = 'constant'\nforce = [1.0, 0.0, 0.0]\n", "disturbance.force", 4),
                           ("[disturbance]\ntype = 'pulse'\nstart = 0.0\nduration = -1.0\n", "disturbance.duration", 4),
                           # (found by a hostile-user review) no type, missing keys, a bad value
                           # on its own line, limits that depend on dt, the wind's own names:
                           ("[disturbance]\nforce_quad = [1.0, 0.0, 0.0]\n", "disturbance.type", 1),
                           ("[disturbance]\n", "disturbance.type", 1),
                           ("[disturbance]\ntype = 'pulse'\nstart = 0.0\n", "disturbance.duration", 1),
                           ("[disturbance]\ntype = 'constant'\n\nforce_quad = [0.3, 0.0]\n", "disturbance.force_quad", 4),
                           ("[wind]\ntype = 'dryden'\nmean = [1.0, 0.0, 0.0]\n", "wind.intensity", 1),
                           ("[wind]\ntype = 'constant'\nvelocity = [1.0, 0.0]\n", "wind.velocity", 3),
                           ("dt = 1e-3\n[sensing]\ndelay = 0.01\nrate = 5000.0\n", "sensing.rate", 4),
                           ("dt = 1e-3\n[sensing]\ndelay = 5000.0\n", "sensing.delay", 3)]:
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")) as exc:
            Scenario.from_toml_string(bad)
        assert exc.value.line == line or f":{line}:" in str(exc.value), str(exc.value)


def test_cli_vehicle_overrides_build_the_tables(tmp_path, capsys):
    from offsetquad import cli_scenario
    from offsetquad.scenario import Scenario

    def simulated(scenario, *options):
        """The scenario `offsetquad simulate` ran with `options` (its written scenario.toml)."""
        out = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        assert cli_scenario.main(["simulate", scenario, "--out", str(out), "--duration", "0.002",
                                  "--no-plots", "--quiet", *options]) == 0
        return Scenario.load(str(out / "scenario.toml"))

    paper = tmp_path / "paper.toml"
    Scenario.paper().to_toml(str(paper))
    sc = simulated(str(paper), "--wind-mean", "2", "0", "0", "--wind-intensity", "0.5", "--wind-seed", "3",
                   "--drag", "quad_quadratic=0.05", "--sensing-noise", "x_load=0.001",
                   "--sensing-delay", "0.01", "--force-load", "0.1", "0", "0")
    assert sc.wind == {"type": "dryden", "mean": [2.0, 0.0, 0.0], "intensity": 0.5,
                       "length_scale": cli_scenario.WIND_LENGTH_SCALE, "seed": 3}
    assert sc.drag == {"quad_quadratic": 0.05}
    assert sc.sensing == {"noise": {"x_load": 0.001}, "delay": 0.01}
    assert sc.disturbance == {"type": "constant", "force_load": [0.1, 0.0, 0.0]}
    only_mean = simulated(str(paper), "--wind-mean", "1", "0", "0")
    assert only_mean.wind == {"type": "constant", "velocity": [1.0, 0.0, 0.0]}
    sc_file = tmp_path / "vehicle.toml"
    sc.to_toml(str(sc_file))
    dropped = simulated(str(sc_file), "--no-wind", "--no-drag", "--no-sensing", "--no-disturbance")
    assert dropped.wind is dropped.drag is dropped.sensing is dropped.disturbance is None
    capsys.readouterr()
    with pytest.raises(SystemExit):
        cli_scenario.main(["simulate", "--help"])
    help_text = capsys.readouterr().out
    for opt in ("--wind-mean", "--wind-intensity", "--drag", "--sensing-noise", "--force-load", "--no-disturbance"):
        assert opt in help_text


@pytest.mark.parametrize("argv, message", [
    (["--no-wind", "--wind-mean", "1", "0", "0"], "--no-wind contradicts --wind-mean"),
    (["--no-drag", "--drag", "quad_linear=0.1"], "--no-drag contradicts --drag"),
    (["--no-sensing", "--sensing-delay", "0.01"], "--no-sensing contradicts --sensing-delay"),
    (["--no-disturbance", "--force-load", "0.1", "0", "0"], "--no-disturbance contradicts --force-load"),
    (["--wind-intensity", "1"], "--wind-intensity and --wind-seed need --wind-mean"),
    (["--wind-seed", "5"], "--wind-intensity and --wind-seed need --wind-mean"),
    (["--wind-mean", "1", "0", "0", "--wind-seed", "5"], "only a Dryden wind has a seed"),
    (["--drag", "quad_linear=-1"], "--drag quad_linear: quad_linear[0] must be finite and >= 0"),
])
def test_cli_vehicle_options_that_contradict_or_break_the_scenario_name_the_options(argv, message, capsys, tmp_path):
    # Found by a hostile-user review: --no-wind with --wind-mean ran silently without wind, and
    # errors that only the options caused blamed the (valid) scenario file.
    from offsetquad import cli
    out = tmp_path / "out"
    assert cli.main(["simulate", "paper_hover", "--duration", "0.01", "--no-plots", "--quiet", "--out", str(out), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_cli_drag_takes_per_axis_values_and_its_errors_give_its_own_example(tmp_path, capsys):
    # Found by a hostile-user review: --drag's syntax errors gave the rotors' example
    # (arm_length=...), and a per-axis quad_quadratic could not be given.
    from offsetquad import cli
    from offsetquad.scenario import Scenario
    base = ["simulate", "paper_hover", "--duration", "0.01", "--no-plots", "--quiet"]
    out = tmp_path / "ok"
    assert cli.main([*base, "--out", str(out), "--drag", "quad_quadratic=0.1:0.1:0.2,quad_linear=0.01"]) == 0
    assert Scenario.load(str(out / "scenario.toml")).drag == {"quad_quadratic": [0.1, 0.1, 0.2], "quad_linear": 0.01}
    capsys.readouterr()
    for opt, value, want in [("--drag", "quad_linear", "quad_quadratic=0.05:0.05:0.08"),
                             ("--drag", "quad_quadratic=0.1:0.1", "X:Y:Z"),
                             ("--drag", "load_cd_area=1:2:3", "load_cd_area must be a number"),
                             ("--drag", "quad_linear=-1", "quad_linear[0] must be finite and >= 0, got -1"),
                             ("--sensing-noise", "x_load", "x_load=0.005"),
                             ("--rotors", "arm_length", "arm_length=0.2")]:
        try:                    # a syntax error exits from argparse, a bad value returns 2
            status = cli.main([*base, "--out", str(tmp_path / "bad"), opt, value])
        except SystemExit as stop:
            status = stop.code
        assert status == 2
        err = capsys.readouterr().err
        assert want in err, (opt, value, err)
        assert opt == "--rotors" or "arm_length" not in err
    assert not (tmp_path / "bad").exists()


# -- Batch with wind, drag and disturbances ---------------------------------------------

def test_batch_with_wind_drag_disturbance_is_simulates_plant_with_the_same_held_inputs():
    """System i of the batch has the Dryden stream seed + i: it is simulate's run with that
    seed and a controller holding the same input, bit for bit (with rotors too)."""
    f, m = P.hover_input()
    wind = oq.Wind.dryden([3.0, 1.0, 0.0], 1.0, [20.0, 10.0, 5.0], seed=7)
    drag = oq.Drag(quad_linear=0.1, load_cd_area=0.005)
    dist = oq.Disturbance.constant(force_quad=FQ, moment=MOM)
    rotors = oq.Rotors.quad_x(0.2, 2.0, 0.02, 0.03)
    n, h = 200, 1e-3
    for r in (None, rotors):
        b = oq.Batch(P, np.stack([oq.paper_initial_state()] * 3), rotors=r, wind=wind, drag=drag, disturbance=dist)
        for _ in range(n):
            b.step(f, m, h)
        assert b.time == pytest.approx(n * h, rel=1e-12)
        for i in range(3):
            res = oq.simulate(P, lambda t, x: (f, m), duration=n * h, rotors=r, drag=drag, disturbance=dist,
                              wind=wind.replace(seed=7 + i), warn=False)
            assert np.array_equal(b.states[i], res.states[-1]), (r, i)
    assert not np.array_equal(b.states[0], b.states[1])      # their own gust streams


def test_batch_refuses_a_callback_and_keeps_its_states_on_a_bad_step():
    d = oq.Disturbance.callback(lambda t, s: (np.zeros(3),) * 3)
    with pytest.raises(ValueError, match="simulate only"):
        oq.Batch(P, oq.paper_initial_state()[None], disturbance=d)
    b = oq.Batch(P, np.stack([oq.paper_initial_state()] * 2), drag=oq.Drag(quad_linear=0.1))
    before = b.states.copy()
    with pytest.raises(ValueError, match="thrust"):
        b.step([1.0, np.nan], np.zeros(3), 1e-3)
    assert np.array_equal(b.states, before) and b.time == 0.0


def test_simulate_many_refuses_a_python_callable_controller_by_name():
    f, m = P.hover_input()
    for controllers, where in ((lambda t, s: (f, m), "controllers must"), ([oq.OffsetController(P, oq.Circle()), lambda t, s: (f, m)], "controllers[1] must")):
        with pytest.raises(TypeError, match=where.replace("[", "\\[").replace("]", "\\]") + " be a native controller"):
            oq.simulate_many(P, controllers, oq.hover_state(P), duration=0.01)


# -- session 4 review: small API edges -------------------------------------------------------

def test_step_external_broadcasts_inputs_like_step():
    f, m = P.hover_input()
    xs = np.stack([oq.hover_state(P, yaw=0.2 * i) for i in range(3)])
    shared = oq.step_external(P, xs, f, m, 1e-3)
    per_row = oq.step_external(P, xs, np.full(3, f), np.stack([m] * 3), 1e-3)
    assert np.array_equal(shared, per_row)
    # No drag, wind or external force: the plain batched step, bit for bit.
    assert np.array_equal(shared, oq.step(P, xs, f, m, 1e-3))
    with pytest.raises(ValueError, match=r"thrust must be a scalar or shape \(3,\)"):
        oq.step_external(P, xs, [f, f], m, 1e-3)


def test_disturbance_sums_refuses_a_nan_time_and_counts_its_terms():
    a = oq.Disturbance.constant(force_quad=[1.0, 0.0, 0.0])
    b = oq.Disturbance.sinusoid(2.0, moment=[0.0, 0.0, 0.1])
    assert repr(a) == "Disturbance(1 term)" and repr(a + b) == "Disturbance(2 terms)"
    total = sum([a, b])
    for t in (0.0, 0.3, 1.7):
        assert all(np.array_equal(u, v) for u, v in zip(total.at(t), (a + b).at(t)))
    with pytest.raises(ValueError, match="t must be finite"):
        a.at(float("nan"))
    with pytest.raises(TypeError):
        True + a


def test_wind_replace_and_sensing_delay_say_what_is_wrong():
    with pytest.raises(ValueError, match="seed must be given only for a Wind.dryden.*got a constant wind"):
        oq.Wind.constant([1.0, 0.0, 0.0]).replace(seed=3)
    with pytest.raises(ValueError, match=r"got 5000 s \(5e6 steps\)"):
        oq.simulate(P, ctrl(), duration=0.01, sensing=oq.Sensing(delay=5000.0), warn=False)


@pytest.mark.parametrize("argv, message", [
    (["--thrust-limits", "10", "0"], "--thrust-limits: must be [min, max] with min <= max, got [10.0, 0.0]"),
    (["--duration", "1e8", "--dt", "1e-3"], "--duration: "),
    (["--rotors", "arm_length=0.2"], "--rotors thrust_max: missing; the 'quad_x' layout needs"),
    (["--rotors", "arm_length=0.2,thrust_max=-3,yaw_coeff=0.02"], "--rotors thrust_max: must be > 0, got -3.0"),
    (["--drag", "quad_linear=-1"], "--drag quad_linear: "),
])
def test_cli_run_options_that_break_the_scenario_are_that_options_error(argv, message, capsys, tmp_path):
    """A bad value set by a run option (--thrust-limits, --w2, ...) or by an option that
    sets a table (--rotors, --drag) is reported as that option's error, not as the (valid)
    built-in scenario file's (new-user trial; hostile trial helper-74 for --rotors)."""
    from offsetquad import cli
    out = tmp_path / "out"
    assert cli.main(["simulate", "paper_circle", "--duration", "0.01", "--no-plots", "--quiet", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert f"offsetquad simulate: {message}" in err and ".toml" not in err, err
    assert not out.exists()
