"""Issue 16, item 1: rotors between the controller and the body (mixer, saturation
priority, lag), in simulate, simulate_many, Batch, scenario files and the CLI."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core

P = oq.Params()
HOVER = (P.quad_mass + P.load_mass) * P.gravity / 4      # per rotor, N
FREE = dict(thrust_max=np.inf, thrust_min=-np.inf, yaw_coeff=0.02)


def x_positions(arm=0.2):
    a = arm / np.sqrt(2)
    return np.array([[a, a, 0], [-a, a, 0], [-a, -a, 0], [a, -a, 0]])


def allocation(positions, spin, c):
    """B (4, k) built here from the definition: f = sum T, M = sum p x (T e3) + spin c T e3."""
    cols = [np.concatenate([[1.0], np.cross(p, [0, 0, 1.0])[:2], [s * c]]) for p, s in zip(positions, spin)]
    return np.array(cols).T


def test_quad_x_layout_allocation_and_mixer_match_their_definitions():
    r = oq.Rotors.quad_x(0.2, 3.0, 0.02, 0.03)
    b = allocation(x_positions(), [1, -1, 1, -1], 0.02)
    np.testing.assert_allclose(r.positions, x_positions(), rtol=0, atol=1e-16)
    np.testing.assert_allclose(r.allocation_matrix, b, rtol=0, atol=1e-16)
    np.testing.assert_allclose(r.mixer, np.linalg.inv(b), rtol=1e-12, atol=1e-12)
    hexa = np.array([[0.3 * np.cos(a), 0.3 * np.sin(a), 0.0] for a in np.arange(6) * np.pi / 3])
    r6 = oq.Rotors(hexa, [1, -1, 1, -1, 1, -1], 4.0, yaw_coeff=0.015)
    np.testing.assert_allclose(r6.mixer, np.linalg.pinv(allocation(hexa, r6.spin, 0.015)), rtol=1e-12, atol=1e-12)
    assert (r6.count, r6.thrust_min, r6.time_constant) == (6, 0.0, 0.0)


@pytest.mark.parametrize("w", [(10.0, (0.05, 0.0, 0.5)), (10.0, (1.0, 1.0, 0.1)), (15.0, (0.1, 0.0, 0.0)),
                               (6.0, (0.4, -0.3, 0.2)), (-2.0, (0.0, 0.0, 0.0)), (5.0, (0.0, 0.0, 0.3))])
def test_saturation_keeps_collective_then_roll_pitch_then_yaw(w):
    """Each part's scale is the largest feasible one: raising it by 1e-9 leaves the limits."""
    r = oq.Rotors.quad_x(0.15, 3.0, 0.02)
    f, m = w[0], np.array(w[1])
    t, sat = r.allocate(f, m)
    assert sat == bool(np.any((r.mix(f, m) < 0) | (r.mix(f, m) > 3.0)))
    assert np.all((t >= 0) & (t <= 3.0))
    mix = r.mixer
    f_ok = np.clip(mix[:, 0] * f, 0, 3.0)          # the collective, each share clamped
    rp = mix[:, 1:3] @ m[:2]
    yaw = mix[:, 3] * m[2]
    # t = f_ok + a rp + b yaw: solve for the scales of the parts present, check maximality.
    parts = [p for p in (rp, yaw) if np.any(p)]
    scales = np.linalg.lstsq(np.column_stack(parts), t - f_ok, rcond=None)[0] if parts else []
    a, b = (list(scales) + [1.0, 1.0])[:2] if np.any(rp) else (1.0, (list(scales) + [1.0])[0])
    np.testing.assert_allclose(f_ok + a * rp + b * yaw, t, atol=1e-12)
    assert -1e-12 <= a <= 1 + 1e-12 and -1e-12 <= b <= 1 + 1e-12

    def feasible(x):
        return np.all((x >= -1e-12) & (x <= 3.0 + 1e-12))
    if a < 1 - 1e-9:
        # (judged before yaw is added: yaw only takes the room roll/pitch left)
        assert not feasible(f_ok + (a + 1e-6) * rp), "roll/pitch could have been larger"
    if b < 1 - 1e-9:
        assert not feasible(f_ok + a * rp + (b + 1e-6) * yaw), "yaw could have been larger"


def run(controller, **kw):
    return oq.simulate(P, controller, duration=5.0, warn=False, **kw)


@pytest.mark.parametrize("cable", ["taut", "hybrid"])
@pytest.mark.parametrize("make", [lambda: oq.OffsetController(P, oq.Circle()),
                                  lambda: oq.ZeroOffsetController(P, oq.Circle())])
def test_unlimited_rotors_without_lag_give_the_run_without_rotors_bit_for_bit(cable, make):
    free = oq.Rotors(x_positions(), [1, -1, 1, -1], **FREE)
    a = run(make(), cable=cable)
    b = run(make(), cable=cable, rotors=free)
    for k in oq.sim.RESULT_ARRAYS:
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert a.rotor_thrust is None and b.rotor_thrust.shape == (len(b.t), 4)
    assert b.rotor_stats["saturated"] == 0
    # The recorded rotor thrusts are the mixer's: B @ rotor_thrust is the recorded input.
    wrench = b.rotor_thrust @ free.allocation_matrix.T
    scale = np.abs(b.thrust)[:, None] + 1.0
    assert np.all(np.abs(wrench - np.column_stack([b.thrust, b.moment])) <= 64 * np.finfo(float).eps * scale)


def test_limited_lagged_rotors_bound_every_rotor_and_the_body_gets_their_wrench():
    r = oq.Rotors.quad_x(0.2, 2.5 * HOVER, 0.02, 0.02)
    res = run(oq.OffsetController(P, oq.Circle(), w2="estimate"), rotors=r, cable="hybrid")
    assert np.all((res.rotor_thrust >= 0) & (res.rotor_thrust <= 2.5 * HOVER))
    st = res.rotor_stats
    assert 0 < st["saturated"] < st["samples"] == len(res.t)
    assert st["saturated_fraction"] == st["saturated"] / st["samples"]
    # Body thrust within what four rotors can give.
    assert np.all((res.thrust >= -1e-12) & (res.thrust <= 4 * 2.5 * HOVER + 1e-12))


def test_lagged_rotor_thrust_follows_the_first_order_step_response():
    tau = 0.04
    r = oq.Rotors.quad_x(0.2, 10.0, 0.02, tau)
    f0 = 4 * HOVER

    def step_thrust(t, x):
        return (f0 if t < 0.1 - 1e-9 else 1.3 * f0), np.zeros(3)
    res = oq.simulate(P, step_thrust, duration=0.4, initial_state=oq.hover_state(P), rotors=r, warn=False)
    t = res.t[res.t >= 0.1 - 1e-9]
    expect = HOVER * (1.3 - 0.3 * np.exp(-(t - 0.1) / tau))
    np.testing.assert_allclose(res.rotor_thrust[res.t >= 0.1 - 1e-9, 0], expect, rtol=1e-12, atol=0)


def test_simulate_many_with_rotors_equals_single_runs_bit_for_bit():
    r = oq.Rotors.quad_x(0.2, 2.5 * HOVER, 0.02, 0.03)
    c = oq.OffsetController(P, oq.Circle(), w2="estimate")
    x0 = np.stack([oq.paper_initial_state(), oq.hover_state(P, [-1.0, -1.0, 1.0])])
    many = oq.simulate_many(P, c, x0, duration=2.0, rotors=r, warn=False, threads=2)
    for i in range(2):
        one = oq.simulate(P, c, duration=2.0, initial_state=x0[i], rotors=r, warn=False)
        assert np.array_equal(many.states[i], one.states)
        assert np.array_equal(many.rotor_thrust[i], one.rotor_thrust)
        assert many.rotor_stats[i] == one.rotor_stats


def test_batch_with_rotors_equals_simulate_with_the_same_commands():
    r = oq.Rotors.quad_x(0.2, 2.0 * HOVER, 0.02, 0.03)
    c = oq.OffsetController(P, oq.Circle())
    ref = oq.simulate(P, c, duration=0.5, rotors=r, warn=False)
    commands = []

    def replay(t, x):
        return ref_cmd[len(commands)]
    # The commands of the reference run, recomputed on its states with a fresh controller.
    c2 = oq.OffsetController(P, oq.Circle())
    ref_cmd = [c2.compute(t, x, dt=1e-3) for t, x in zip(ref.t, ref.states)]
    b = oq.Batch(P, ref.states[:1], rotors=r)
    for k in range(len(ref.t) - 1):
        f, m = ref_cmd[k]
        b.step(f, m, 1e-3)
        commands.append(k)
    assert np.array_equal(b.states[0], ref.states[-1])
    assert b.rotor_thrust.shape == (1, 4)


def test_saturated_and_negative_rotor_commands_are_warned():
    r = oq.Rotors.quad_x(0.2, 2.0 * HOVER, 0.02)
    with pytest.warns(oq.SaturationWarning, match="a rotor saturated"):
        with pytest.warns(oq.NegativeThrustWarning, match="a rotor was commanded a negative thrust"):
            oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=1.0, rotors=r)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        big = oq.Rotors.quad_x(0.2, 100.0, 0.02)
        oq.simulate(P, lambda t, x: (4 * HOVER, np.zeros(3)), duration=0.2,
                    initial_state=oq.hover_state(P), rotors=big)


@pytest.mark.parametrize("kw, field", [
    (dict(positions=np.zeros((3, 3)), spin=[1, -1, 1]), "positions"),
    (dict(spin=[1, -1, 1, 2]), "spin[3]"),
    (dict(spin=[1, -1, 1]), "spin"),
    (dict(thrust_max=-1.0), "thrust_max"),
    (dict(thrust_min=np.nan), "thrust_min"),
    (dict(yaw_coeff=0.0), "yaw_coeff"),
    (dict(time_constant=-0.01), "time_constant"),
    (dict(positions=[[0.1, 0, 0], [-0.1, 0, 0], [0.2, 0, 0], [-0.2, 0, 0]]), "positions"),
    (dict(positions=np.zeros(4)), "positions"),
])
def test_bad_rotors_are_refused_naming_the_field(kw, field):
    args = dict(positions=x_positions(), spin=[1, -1, 1, -1], thrust_max=3.0, yaw_coeff=0.02) | kw
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        oq.Rotors(**args)
    with pytest.raises(TypeError, match="rotors"):
        oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=0.1, rotors="quad_x")
    with pytest.raises(TypeError, match="thrust_max"):
        oq.Rotors.quad_x(0.2, "3", 0.02)


def test_rotors_in_the_core_stub_are_the_public_class():
    assert oq.Rotors is _core.Rotors


# -- scenario files, results, CLI, Gymnasium --------------------------------------------

ROTOR_TOML = """
duration = 1.0
[rotors]
layout = "quad_x"
arm_length = 0.2
thrust_max = 3.5
yaw_coeff = 0.02
time_constant = 0.03
"""


def test_scenario_rotors_table_round_trips_and_runs_as_simulate(tmp_path):
    from offsetquad.scenario import Scenario, load_result, save_result
    sc = Scenario.from_toml_string(ROTOR_TOML)
    assert sc.rotors == {"layout": "quad_x", "arm_length": 0.2, "thrust_max": 3.5, "yaw_coeff": 0.02,
                         "time_constant": 0.03}
    assert Scenario.from_toml_string(sc.to_toml()) == sc
    assert sc.build_rotors() == oq.Rotors.quad_x(0.2, 3.5, 0.02, 0.03)
    res = sc.run(warn=False)
    ref = oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=1.0, warn=False,
                      rotors=oq.Rotors.quad_x(0.2, 3.5, 0.02, 0.03))
    assert np.array_equal(res.states, ref.states) and np.array_equal(res.rotor_thrust, ref.rotor_thrust)
    back = load_result(save_result(tmp_path / "r.npz", res, scenario=sc))
    assert np.array_equal(back.rotor_thrust, res.rotor_thrust) and back.rotor_stats == res.rotor_stats
    assert back.scenario.rotors == sc.rotors
    assert "rotors" not in Scenario.paper().to_dict()           # scenarios without rotors unchanged
    custom = Scenario.from_toml_string(
        "[rotors]\nlayout = 'custom'\npositions = " + str(x_positions().tolist())
        + "\nspin = [1, -1, 1, -1]\nthrust_max = 3.5\nthrust_min = 0.1\nyaw_coeff = 0.02\n")
    assert custom.build_rotors() == oq.Rotors(x_positions(), [1, -1, 1, -1], 3.5, 0.1, yaw_coeff=0.02)


@pytest.mark.parametrize("text, key", [
    ("[rotors]\narm_length = 0.2\nyaw_coeff = 0.02\n", "rotors.thrust_max"),
    ("[rotors]\narm_length = 0.2\nthrust_max = 3.0\nyaw_coeff = 0.02\nspin = [1, 1, 1, 1]\n", "rotors.spin"),
    ("[rotors]\narm_length = -0.2\nthrust_max = 3.0\nyaw_coeff = 0.02\n", "rotors.arm_length"),
    ("[rotors]\nlayout = 'custom'\npositions = [[0, 0, 0]]\nspin = [1]\nthrust_max = 3.0\nyaw_coeff = 0.02\n",
     "rotors"),
    ("[rotors]\nlayout = 'hexa'\n", "rotors.layout"),
])
def test_bad_rotor_tables_name_the_key_and_line(text, key):
    from offsetquad.scenario import Scenario, ScenarioError
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        Scenario.from_toml_string(text)


def test_cli_simulate_takes_rotors_from_the_file_and_the_command_line(tmp_path, capsys):
    from offsetquad import cli_scenario
    from offsetquad.scenario import load_result
    f = tmp_path / "s.toml"
    f.write_text(ROTOR_TOML)
    assert cli_scenario.main(["simulate", str(f), "--out", str(tmp_path / "a"), "--quiet", "--no-plots"]) == 0
    a = load_result(tmp_path / "a" / "result.npz")
    assert a.rotor_thrust.shape == (len(a.t), 4) and "rotor saturated" in capsys.readouterr().out
    assert cli_scenario.main(["simulate", str(f), "--out", str(tmp_path / "b"), "--quiet", "--no-plots",
                              "--rotors", "arm_length=0.2,thrust_max=100,yaw_coeff=0.02"]) == 0
    b = load_result(tmp_path / "b" / "result.npz")
    # no rotor reaches 100 N: every saturation is a negative command cut at thrust_min = 0
    assert b.scenario.rotors["thrust_max"] == 100.0 and b.rotor_stats["max_command"] < 100
    assert b.rotor_stats["saturated"] == b.rotor_stats["negative"] > 0
    assert cli_scenario.main(["simulate", str(f), "--out", str(tmp_path / "c"), "--quiet", "--no-plots",
                              "--no-rotors"]) == 0
    assert load_result(tmp_path / "c" / "result.npz").rotor_thrust is None
    capsys.readouterr()
    assert cli_scenario.main(["simulate", str(f), "--out", str(tmp_path / "d"), "--quiet",
                              "--rotors", "arm_length=0.2,thrust_max=-1,yaw_coeff=0.02"]) == 2
    assert "offsetquad simulate: --rotors thrust_max: must be > 0, got -1.0" in capsys.readouterr().err


def test_gym_env_with_rotors_flies_the_rotor_loop_of_simulate():
    """Residual 0 with rotors: the env equals the hand loop C_O -> rotors -> body (bit for bit)."""
    from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv
    r = oq.Rotors.quad_x(0.2, 2.5 * HOVER, 0.02, 0.03)
    env = OffsetQuadLoadEnv(rotors=r)
    s = oq.paper_initial_state()
    env.reset(seed=0, options={"state": s})
    c = oq.OffsetController(P, oq.Circle())
    f_h, m_h = P.hover_input()
    rotor = np.tile(r.allocate(f_h, m_h)[0], (1, 1))
    t = 0.0
    for _ in range(30):
        f, M = c.compute(t, s, dt=0.01)
        f = np.clip(f, 0.0, 3 * f_h)
        for _ in range(10):
            fb, mb, rotor, _ = _core.rotors_step(r, rotor, np.array([f]), M[None], 1e-3)
            s = oq.step(P, s[None], fb, mb, 1e-3)[0]
        t += 0.01
        *_, info = env.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(env.state, s)
    np.testing.assert_array_equal(info["rotor_thrust"], rotor[0])
    venv = OffsetQuadLoadVectorEnv(num_envs=2, rotors=r)
    venv.reset(seed=0, options={"state": oq.paper_initial_state()})
    for _ in range(30):
        *_, vinfo = venv.step(np.zeros((2, 4), np.float32))
    np.testing.assert_array_equal(venv.states[1], s)
    assert vinfo["rotor_thrust"].shape == (2, 4)
    with pytest.raises(TypeError, match="rotors"):
        OffsetQuadLoadEnv(rotors={"arm_length": 0.2})


# -- item 2: wind and drag --------------------------------------------------------------

def test_dryden_gust_spectrum_matches_mil_f_8785c():
    """Welch PSD of a long sampled gust vs the analytic one-sided PSD, band by band.

    Welch with K non-overlapping Hann segments: each bin's estimate is ~ chi^2_{2K}/(2K) times
    the true PSD (relative sd 1/sqrt(K)); the mean of the ratio over a band of B bins has sd
    <= 1/sqrt(K B) (bins of a Hann window are correlated with their neighbours: B/2 independent
    at worst, so sd <= sqrt(2/(K B))). Tolerance: 5 of those sd. The bands stay above 5
    resolution bins (window leakage: the PSD changes little over a bin there) and below a tenth
    of the Nyquist frequency (aliasing of the sampled process: < 1 % there for these spectra).
    """
    from scipy.signal import welch
    mean, sigma, length = np.array([4.0, 3.0, 0.0]), np.array([1.0, 0.8, 0.6]), np.array([40.0, 20.0, 10.0])
    w = oq.Wind.dryden(mean, sigma, length, seed=11)
    h, nseg, k = 0.1, 4096, 128
    v = w.sample(h, nseg * k)
    g = (v - mean) @ w.axes                     # gust components along e_u, e_v, e_w
    for axis in range(3):
        f, pxx = welch(g[:, axis], fs=1 / h, window="hann", nperseg=nseg, noverlap=0)
        true = 2 * np.pi * np.array([w.psd(axis, 2 * np.pi * fi) for fi in f])   # per Hz
        ratio = pxx / true
        edges = np.geomspace(5 * f[1], 0.1 * f[-1], 7)
        for lo, hi in zip(edges[:-1], edges[1:]):
            band = (f >= lo) & (f < hi)
            b = band.sum()
            tol = 5 * np.sqrt(2 / (k * b))
            assert abs(ratio[band].mean() - 1) < tol, (axis, lo, hi, ratio[band].mean(), tol)
        # The variance is sigma^2 (integral of the PSD).
        assert abs(g[:, axis].var() / sigma[axis] ** 2 - 1) < 0.05


def test_dryden_is_seeded_and_each_batch_system_has_its_own_stream():
    w = oq.Wind.dryden([3.0, 0.0, 0.0], 1.0, 10.0, seed=5)
    assert np.array_equal(w.sample(0.01, 100), oq.Wind.dryden([3.0, 0.0, 0.0], 1.0, 10.0, seed=5).sample(0.01, 100))
    assert not np.array_equal(w.sample(0.01, 100), oq.Wind.dryden([3.0, 0.0, 0.0], 1.0, 10.0, seed=6).sample(0.01, 100))
    d = oq.Drag(quad_quadratic=0.05, load_cd_area=0.01)
    c = oq.OffsetController(P, oq.Circle(), w2="estimate")
    many = oq.simulate_many(P, c, np.stack([oq.paper_initial_state()] * 3), duration=1.0, wind=w, drag=d,
                            warn=False, threads=2)
    for i in range(3):
        wi = oq.Wind.dryden([3.0, 0.0, 0.0], 1.0, 10.0, seed=5 + i)
        one = oq.simulate(P, c, duration=1.0, wind=wi, drag=d, warn=False)
        assert np.array_equal(many.states[i], one.states)
    assert not np.array_equal(many.states[0], many.states[1])


def test_drag_forces_follow_their_formulas_and_zero_drag_is_the_plain_plant():
    s = oq.paper_initial_state().copy()
    s[3:6] = [0.5, -0.2, 0.3]
    wind = np.array([2.0, 1.0, -0.5])
    d = oq.Drag(quad_linear=[0.1, 0.2, 0.3], quad_quadratic=[0.05, 0.06, 0.07], load_cd_area=0.02, air_density=1.2)
    fq, fl = d.forces(P, s, wind)
    R = s[12:21].reshape(3, 3)
    u = R.T @ (oq.quad_velocity(P, s) - wind)
    np.testing.assert_allclose(fq, -R @ (np.array([0.1, 0.2, 0.3]) * u + np.linalg.norm(u) * np.array([0.05, 0.06, 0.07]) * u),
                               rtol=1e-13, atol=1e-15)
    vr = s[3:6] - wind
    np.testing.assert_allclose(fl, -0.5 * 1.2 * 0.02 * np.linalg.norm(vr) * vr, rtol=1e-13, atol=1e-15)
    c = oq.OffsetController(P, oq.Circle(), w2="estimate")
    a = oq.simulate(P, c, duration=2.0, warn=False)
    b = oq.simulate(P, c, duration=2.0, warn=False, drag=oq.Drag(), wind=oq.Wind.constant([3.0, 0, 0]))
    # The external-force derivative differs from the plain one only by rounding, which the
    # closed loop carries along: compare far below any physical effect (1e-9 m).
    assert np.max(np.abs(a.states - b.states)) < 1e-9


@pytest.mark.parametrize("cable", ["taut", "hybrid"])
def test_wind_pushes_the_load_downwind_through_its_drag(cable):
    """Steady wind on the load only: the hanging load settles at the angle whose tangent is
    drag / weight (the cable carries both), here for a quadrotor held by C_O at a hover point."""
    wind = np.array([4.0, 0.0, 0.0])
    cda = 0.02
    drag_force = 0.5 * 1.225 * cda * 16.0
    d = oq.Drag(load_cd_area=cda)
    c = oq.ZeroOffsetController(P.replace(offset=(0.0, 0.0, 0.0)), oq.Hover([0.0, 0.0, 0.0]))
    p0 = P.replace(offset=(0.0, 0.0, 0.0))
    res = oq.simulate(p0, c, duration=30.0, initial_state=oq.hover_state(p0), wind=oq.Wind.constant(wind),
                      drag=d, warn=False, cable=cable)
    assert np.all(res.mode == 0)          # the cable stays taut: both models give the same angle
    q = res.states[-1, 6:9]
    assert np.degrees(np.arctan2(q[0], -q[2])) == pytest.approx(np.degrees(np.arctan(drag_force / (P.load_mass * P.gravity))), abs=0.2)


def test_hybrid_cable_with_drag_goes_slack_and_zero_drag_is_the_plain_hybrid_run():
    c = oq.OffsetController(P, oq.Circle())
    plain = oq.simulate(P, c, duration=4.0, cable="hybrid", warn=False)
    zero = oq.simulate(P, c, duration=4.0, cable="hybrid", warn=False, drag=oq.Drag())
    assert np.array_equal(plain.states, zero.states)      # zero held forces: the old equations
    d = oq.Drag(quad_quadratic=0.1, load_cd_area=0.05)
    res = oq.simulate(P, c, duration=4.0, cable="hybrid", warn=False, drag=d, wind=oq.Wind.constant([5.0, 0, 0]))
    assert any(e.kind == "slack" for e in res.events) and np.any(res.mode == 1)
    assert not np.array_equal(res.states, plain.states)


def test_bad_wind_and_drag_are_refused_naming_the_field():
    c = oq.OffsetController(P, oq.Circle())
    with pytest.raises(ValueError, match="mean"):
        oq.Wind.dryden([0.0, 0.0, 0.0], 1.0, 10.0)
    with pytest.raises(ValueError, match=r"length_scale\[1\]"):
        oq.Wind.dryden([1.0, 0.0, 0.0], 1.0, [10.0, -1.0, 5.0])
    with pytest.raises(ValueError, match=r"quad_linear\[0\]"):
        oq.Drag(quad_linear=-1.0)
    with pytest.raises(TypeError, match="wind"):
        oq.simulate(P, c, duration=0.1, wind=[1.0, 0.0, 0.0])


# -- item 3: sensing --------------------------------------------------------------------

NOISE = {"x_load": 0.005, "v_load": 0.02, "q": 0.01, "omega": 0.05, "R": 0.005, "Omega": 0.02}


class Recorder:
    """C_O that records the state it is shown."""

    def __init__(self):
        self.c = oq.OffsetController(P, oq.Circle())
        self.seen = []

    def reset(self):
        self.c.reset()
        self.seen = []

    def compute(self, t, x):
        self.seen.append(np.array(x))
        return self.c.compute(t, x, dt=1e-3)


def test_noiseless_undelayed_sensing_is_the_plain_run_bit_for_bit():
    c = oq.OffsetController(P, oq.Circle())
    a = oq.simulate(P, c, duration=3.0, warn=False)
    b = oq.simulate(P, c, duration=3.0, warn=False, sensing=oq.Sensing(seed=9))
    assert np.array_equal(a.states, b.states)


def test_delay_and_rate_show_the_controller_old_held_measurements():
    rec = Recorder()
    res = oq.simulate(P, rec, duration=0.2, warn=False, sensing=oq.Sensing(delay=0.02, rate=200.0))
    seen = np.array(rec.seen)
    for k in range(len(res.t)):
        j = max(k - 20, 0) // 5 * 5          # measured every 5 steps, seen 20 steps late
        assert np.array_equal(seen[k], res.states[j]), k


def test_noise_is_on_the_manifold_with_the_stated_spread_and_seeded():
    s = oq.paper_initial_state()
    m = oq.Sensing(noise=NOISE, seed=4).measure(s, 20000)
    for row in m[:200]:
        _core.check_state(row, 1e-12)          # finite and on the manifold (raises otherwise)
    d = m[:, 0:3] - s[0:3]
    # sample sd of 60000 normal draws: relative sd 1/sqrt(2 * 60000); 5 sigma
    assert abs(d.std() / NOISE["x_load"] - 1) < 5 / np.sqrt(2 * d.size)
    assert np.allclose(np.einsum("ij,ij->i", m[:, 6:9], m[:, 9:12]), 0, atol=1e-15)
    assert np.array_equal(m, oq.Sensing(noise=NOISE, seed=4).measure(s, 20000))
    c = oq.OffsetController(P, oq.Circle(), w2="estimate")
    sens = oq.Sensing(noise=NOISE, delay=0.01, seed=2)
    a = oq.simulate(P, c, duration=2.0, sensing=sens, warn=False)
    b = oq.simulate(P, c, duration=2.0, sensing=sens, warn=False)
    assert np.array_equal(a.states, b.states)
    many = oq.simulate_many(P, c, np.stack([oq.paper_initial_state()] * 2), duration=1.0, sensing=sens,
                            warn=False, threads=2)
    for i in range(2):
        one = oq.simulate(P, c, duration=1.0, warn=False, sensing=oq.Sensing(noise=NOISE, delay=0.01, seed=2 + i))
        assert np.array_equal(many.states[i], one.states)


@pytest.mark.parametrize("kw, field", [(dict(noise={"q": -0.1}), "noise.q"), (dict(noise={"z": 1.0}), "z"),
                                       (dict(delay=-1.0), "delay"), (dict(rate=0.0), "rate")])
def test_bad_sensing_is_refused_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        oq.Sensing(**kw)
    with pytest.raises(ValueError, match="rate"):
        oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=0.1, sensing=oq.Sensing(rate=5000.0))


# -- item 4: disturbances ---------------------------------------------------------------

@pytest.mark.parametrize("cable", ["taut", "hybrid"])
def test_disturbance_forces_change_the_total_momentum_by_their_impulse(cable):
    """With zero thrust, d/dt (m_Q v_Q + m_L v_L) = F_Q + F_L - (m_Q + m_L) g e3 whatever the
    cable does (internal forces and impacts cancel): the momentum after T is the impulse's."""
    fq, fl = np.array([0.3, -0.2, 0.1]), np.array([-0.1, 0.05, 0.2])
    d = oq.Disturbance.constant(force_quad=fq, moment=[0.001, 0.0, -0.002], force_load=fl) \
        + oq.Disturbance.pulse(0.2, 0.3, force_load=[0.5, 0.0, 0.0])
    s0 = oq.paper_initial_state()
    res = oq.simulate(P, lambda t, x: (0.0, np.zeros(3)), duration=1.0, initial_state=s0, cable=cable,
                      disturbance=d, warn=False)
    last = res.states[-1]
    if res.mode[-1] == 0:
        p_end = oq.linear_momentum(P, last)
    else:
        p_end = P.quad_mass * last[9:12] + P.load_mass * last[3:6]
    total = P.quad_mass + P.load_mass
    impulse = (fq + fl - total * P.gravity * np.array([0, 0, 1.0])) * 1.0 + np.array([0.5, 0, 0]) * 0.3
    np.testing.assert_allclose(p_end, oq.linear_momentum(P, s0) + impulse, rtol=0, atol=1e-9)
    a = d.at(0.25)
    np.testing.assert_array_equal(a[2], fl + [0.5, 0.0, 0.0])


def test_sinusoidal_disturbance_and_bad_ones():
    d = oq.Disturbance.sinusoid(2.0, force_quad=[1.0, 0.0, 0.0], phase=0.5)
    assert d.at(0.1)[0][0] == pytest.approx(np.sin(2 * np.pi * 0.2 + 0.5), abs=1e-15)
    with pytest.raises(ValueError, match="duration"):
        oq.Disturbance.pulse(0.0, 0.0, force_quad=[1.0, 0, 0])
    with pytest.raises(ValueError, match="frequency"):
        oq.Disturbance.sinusoid(-1.0)
    with pytest.raises(TypeError, match="disturbance"):
        oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=0.1, disturbance=lambda t: 0)
    with pytest.raises(ValueError, match="force_load"):
        oq.Disturbance.constant(force_load=[np.nan, 0, 0])


# -- item 5: domain randomisation in the Gymnasium envs ---------------------------------

RAND = {"quad_mass": (0.4, 0.6), "load_mass": (0.05, 0.12), "cable_length": (0.8, 1.2),
        "inertia_scale": (0.8, 1.25), "offset": ([0.0, 0.0, -0.08], [0.08, 0.08, -0.02]),
        "rotor_thrust_max": (2.0, 4.0), "rotor_time_constant": (0.02, 0.05)}


def test_randomised_plants_are_drawn_at_reset_reported_and_flown():
    from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv
    r = oq.Rotors.quad_x(0.2, 3.0, 0.02, 0.03)
    env = OffsetQuadLoadEnv(rotors=r, randomize=RAND)
    _, i1 = env.reset(seed=3)
    _, i2 = env.reset(seed=3)
    _, i3 = env.reset(seed=4)
    assert i1["randomization"] == i2["randomization"] != i3["randomization"]
    d = i3["randomization"]
    for k, (lo, hi) in RAND.items():
        assert np.all((np.asarray(lo) <= d[k]) & (np.asarray(d[k]) <= hi)), k
    assert env.plant.quad_mass == d["quad_mass"] and env.plant_rotors.time_constant == d["rotor_time_constant"]
    # The env flies the drawn plant: the same loop by hand with that plant and those rotors.
    s = oq.paper_initial_state()
    env.reset(seed=4, options={"state": s})
    c = oq.OffsetController(P, oq.Circle())            # the controller keeps the nominal model
    f_h, m_h = P.hover_input()
    rotor = np.tile(env.plant_rotors.allocate(f_h, m_h)[0], (1, 1))
    t = 0.0
    for _ in range(20):
        f, M = c.compute(t, s, dt=0.01)
        f = np.clip(f, 0.0, 3 * f_h)
        for _ in range(10):
            fb, mb, rotor, _ = _core.rotors_step(env.plant_rotors, rotor, np.array([f]), M[None], 1e-3)
            s = oq.step(env.plant, s[None], fb, mb, 1e-3)[0]
        t += 0.01
        env.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(env.state, s)
    venv = OffsetQuadLoadVectorEnv(num_envs=3, rotors=r, randomize=RAND)
    _, vi = venv.reset(seed=10)
    assert len({v["quad_mass"] for v in vi["randomization"]}) == 3


def test_degenerate_ranges_give_the_nominal_env_bit_for_bit_and_bad_ranges_are_refused():
    from offsetquad.envs import OffsetQuadLoadEnv
    nominal = {"quad_mass": (P.quad_mass, P.quad_mass), "cable_length": (P.cable_length, P.cable_length)}
    a, b = OffsetQuadLoadEnv(), OffsetQuadLoadEnv(randomize=nominal)
    a.reset(seed=1)
    b.reset(seed=1)
    for _ in range(20):
        oa = a.step(np.full(4, 0.1, np.float32))[0]
        ob = b.step(np.full(4, 0.1, np.float32))[0]
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(oa, ob)
    with pytest.raises(ValueError, match="mass"):
        OffsetQuadLoadEnv(randomize={"mass": (0.1, 0.2)})
    with pytest.raises(ValueError, match="quad_mass"):
        OffsetQuadLoadEnv(randomize={"quad_mass": (0.6, 0.4)})
    with pytest.raises(ValueError, match="rotors"):
        OffsetQuadLoadEnv(randomize={"rotor_time_constant": (0.01, 0.02)})


# -- item 6: the real-vehicle experiment ------------------------------------------------

def test_real_vehicle_experiment_rows_table_and_figure(tmp_path):
    from offsetquad import real_vehicle as rv
    rows = rv.run(duration=2.0)
    assert len(rows) == len(rv.CONTROLLERS) * (4 + len(rv.ABLATION))
    # The controllers the table's names stand for (the module documentation), built here.
    traj = oq.Circle(radius=3.0, frequency=0.3)
    build = {"C_O": lambda: oq.OffsetController(P, traj, gains=oq.Gains()),
             "C_O w2=estimate": lambda: oq.OffsetController(P, traj, gains=oq.Gains(), w2="estimate"),
             "C_O exact": lambda: oq.OffsetController(P, traj, gains=oq.Gains.exact(), variant="exact"),
             "C_Z": lambda: oq.ZeroOffsetController(P, traj, gains=oq.Gains())}
    assert set(build) == set(rv.CONTROLLERS)
    for r in rows:
        if r["plant"] == "ideal":      # the ideal plant is the plain run
            c = build[r["controller"]]()
            plain = oq.simulate(P, c, duration=2.0, cable=r["cable"], warn=False)
            assert r["final_error_m"] == plain.final_error
        if r["plant"] == "real":
            assert r["rotor_saturated_fraction"] > 0 and r["result"].rotor_thrust is not None
    paths = rv.write(rows, str(tmp_path))
    md = open(paths["real_vehicle_md"], encoding="utf-8").read()
    assert md == rv.markdown(rows) and md.count("\n| C_") == len(rows)
    with open(paths["real_vehicle_png"], "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_scenario_wind_drag_and_sensing_tables_run_as_simulate():
    from offsetquad.scenario import Scenario, ScenarioError
    text = ("duration = 1.0\n[wind]\ntype = 'dryden'\nmean = [3.0, 0.0, 0.0]\nintensity = [1.0, 0.7, 0.5]\n"
            "length_scale = [20.0, 10.0, 5.0]\nseed = 2\n[drag]\nquad_quadratic = 0.05\nload_cd_area = 0.005\n"
            "[sensing]\ndelay = 0.01\nrate = 200.0\nseed = 1\n[sensing.noise]\nx_load = 0.001\nq = 0.0087\n")
    sc = Scenario.from_toml_string(text)
    assert Scenario.from_toml_string(sc.to_toml()) == sc
    res = sc.run(warn=False)
    ref = oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=1.0, warn=False,
                      wind=oq.Wind.dryden([3.0, 0, 0], [1.0, 0.7, 0.5], [20.0, 10.0, 5.0], seed=2),
                      drag=oq.Drag(quad_quadratic=0.05, load_cd_area=0.005),
                      sensing=oq.Sensing(noise={"x_load": 0.001, "q": 0.0087}, delay=0.01, rate=200.0, seed=1))
    assert np.array_equal(res.states, ref.states)
    for bad, key in [("[wind]\ntype = 'gusty'\n", "wind.type"), ("[drag]\ncd = 1.0\n", "drag.cd"),
                     ("[sensing]\nrate = -1.0\n", "sensing"), ("[wind]\ntype = 'dryden'\nmean = [0.0, 0.0, 0.0]\n"
                                                               "intensity = 1.0\nlength_scale = 10.0\n", "wind")]:
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            Scenario.from_toml_string(bad)


def test_external_forces_match_the_numpy_reference_linear_solve():
    """The core's closed-form tension with external forces against the NumPy reference, which
    solves the full constrained Newton-Euler system (a 10 x 10 linear solve): 50 held steps."""
    from offsetquad.reference import rigid
    fq, mom, fl = np.array([0.3, -0.2, 0.5]), np.array([0.004, -0.003, 0.002]), np.array([-0.4, 0.1, 0.2])
    d = oq.Disturbance.constant(force_quad=fq, moment=mom, force_load=fl)
    u = (6.0, np.array([0.002, -0.001, 0.0005]))
    s0 = oq.paper_initial_state()
    res = oq.simulate(P, lambda t, x: u, duration=0.05, dt=1e-3, initial_state=s0, disturbance=d, warn=False)
    s = s0.copy()
    for k in range(50):
        s = rigid.step(P, s, u[0], u[1], 1e-3, external=(fq, mom, fl))
        # Two formulas for the same accelerations (|a| ~ 10): each step rounds ~100 ops on
        # values ~10; 50 steps accumulate (and the dynamics amplify by far less than 10 here).
        np.testing.assert_allclose(res.states[k + 1], s, rtol=0, atol=50 * 10 * 1e-13)
    # and the external forces matter at that scale
    plain = oq.simulate(P, lambda t, x: u, duration=0.05, dt=1e-3, initial_state=s0, warn=False)
    assert np.max(np.abs(plain.states[-1] - res.states[-1])) > 1e-4
