"""The second user trial: each class of finding tested on many
members. No call returns a non-finite force; a busy batch says so; bad input names the entry;
an option a run would ignore is refused; the command line reports a bad scenario before any
work and a divergence once, on its own line; the vehicle objects and a ControllerBatch pickle
and deep-copy into objects that behave the same (compared bit for bit with the original's
runs, an independent use of both)."""

from __future__ import annotations

import copy
import pathlib
import pickle
import threading

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
P = oq.Params.paper()
S = oq.paper_initial_state()


# -- no silent non-finite result -------------------------------------------------------------

DRAG = oq.Drag(quad_linear=0.1, quad_quadratic=0.05, load_cd_area=0.01)


@pytest.mark.parametrize("wind", [[1e160, 0.0, 0.0], [0.0, -1e200, 0.0], [0.0, 0.0, 1e300], [1.7e308, 1.7e308, 0.0]])
def test_drag_in_a_wind_that_overflows_is_refused_naming_wind(wind):
    with pytest.raises(ValueError, match=r"^wind must be small enough .*drag forces stay finite, got \["):
        DRAG.forces(P, S, wind)


@pytest.mark.parametrize("wind", [[0.0, 0.0, 0.0], [3.0, -1.0, 0.5], [1e3, 0.0, 0.0]])
def test_drag_in_a_finite_wind_is_the_formula(wind):
    # The module doc's formula, in NumPy (rotorpy's parasitic drag and the load's C_d A).
    fq, fl = DRAG.forces(P, S, wind)
    R = S[12:21].reshape(3, 3)
    u = R.T @ (oq.quad_velocity(P, S) - wind)
    ref_q = -R @ (0.1 * u + 0.05 * u * np.linalg.norm(u))
    vl = S[3:6] - wind
    ref_l = -0.5 * 1.225 * 0.01 * np.linalg.norm(vl) * vl
    # a few roundings of terms of size |u|^2: 1e-15 relative to the largest term
    scale = 1.0 + np.linalg.norm(u) ** 2
    np.testing.assert_allclose(fq, ref_q, rtol=0, atol=1e-15 * scale)
    np.testing.assert_allclose(fl, ref_l, rtol=0, atol=1e-15 * scale)


@pytest.mark.parametrize("part", ["force_quad", "moment", "force_load"])
def test_a_disturbance_whose_sum_overflows_is_refused(part):
    big = oq.Disturbance.constant(**{part: [1e308, 0.0, 0.0]})
    assert np.all(np.isfinite(np.concatenate(big.at(0.0))))
    with pytest.raises(ValueError, match="^disturbance must be terms whose sum stays finite"):
        (big + big).at(0.0)


# -- a busy batch says so --------------------------------------------------------------------

class _ReentrantCircle:
    """A Python circle whose derivatives call a method of the batch computing it."""

    period = None

    def __init__(self, call):
        self.call, self.batch = call, None

    def derivatives(self, t):
        self.call(self.batch)
        return oq.Circle().derivatives(t)


@pytest.mark.parametrize("call", [lambda b: b.compute(0.0, np.stack([S] * len(b))), lambda b: b.reset(),
                                  lambda b: b.memory(0)], ids=["compute", "reset", "memory"])
def test_a_controller_batch_called_from_its_own_rows_says_it_is_in_use(call):
    traj = _ReentrantCircle(call)
    cb = oq.ControllerBatch(oq.OffsetController(P, traj), 4, threads=1)
    traj.batch = cb
    with pytest.raises(ValueError, match="^the batch is in use by another call"):
        cb.compute(0.0, np.stack([S] * 4))


def test_a_batch_stepped_from_threads_at_once_says_it_is_in_use():
    # Collisions depend on the scheduler; whichever happen must say what happened (main said
    # "states must be writeable (not borrowed elsewhere)" about an array the caller never passed).
    x0 = np.stack([S] * 512)
    b, errors = oq.Batch(P, x0), []

    def work():
        for _ in range(100):
            try:
                b.step(thrust=np.full(512, 5.6), moment=np.zeros((512, 3)), dt=1e-3)
            except ValueError as exc:
                errors.append(str(exc))

    threads = [threading.Thread(target=work) for _ in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert all(e.startswith("the Batch is in use by another call") for e in errors), set(errors)


# -- bad input names the entry -----------------------------------------------------------------

@pytest.mark.parametrize("row, col, value", [(3, 3, np.nan), (0, 0, np.inf), (2, 1, -np.inf)])
def test_the_vector_env_names_the_row_of_a_non_finite_action_on_one_line(row, col, value):
    from offsetquad.envs.vector import OffsetQuadLoadVectorEnv
    env = OffsetQuadLoadVectorEnv(num_envs=4)
    env.reset(seed=0)
    a = np.zeros((4, 4))
    a[row, col] = value
    with pytest.raises(ValueError) as info:
        env.step(a)
    msg = str(info.value)
    assert msg.startswith(f"action[{row}] must be finite, got [") and "\n" not in msg, msg


@pytest.mark.parametrize("seed, kind, said", [
    (1.5, TypeError, "got float 1.5"), ("a", TypeError, "got str 'a'"), (True, TypeError, "got bool True"),
    (-1, ValueError, "got -1"), ([1, 2, 3], ValueError, "got a list of 3"),
    ([1, 2, 3, "x"], TypeError, "seed[3] must be None or an int >= 0, got str 'x'"),
    ([1, 2, 3, -4], ValueError, "seed[3] must be None or an int >= 0, got int -4")])
def test_the_vector_env_names_a_bad_seed(seed, kind, said):
    from offsetquad.envs.vector import OffsetQuadLoadVectorEnv
    env = OffsetQuadLoadVectorEnv(num_envs=4)
    with pytest.raises(kind) as info:
        env.reset(seed=seed)
    assert said in str(info.value) and str(info.value).startswith("seed"), str(info.value)


def test_the_vector_env_takes_numpy_seeds_as_ints():
    from offsetquad.envs.vector import OffsetQuadLoadVectorEnv
    env = OffsetQuadLoadVectorEnv(num_envs=4)
    a = env.reset(seed=np.arange(4))[0]
    b = env.reset(seed=[0, 1, 2, 3])[0]
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name, index", [("t", (3,)), ("x", (4, 1)), ("x", (0, 2))])
def test_sampled_trajectory_names_the_non_finite_sample(name, index):
    t = np.linspace(0.0, 1.0, 10, endpoint=False)
    x = np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t), 0 * t], 1)
    {"t": t, "x": x}[name][index] = np.nan
    with pytest.raises(ValueError, match=rf"^{name}\[{', '.join(map(str, index))}\] must be finite, got nan"):
        oq.sampled_trajectory(t, x)


@pytest.mark.parametrize("which, k, i", [("cos", 0, 1), ("sin", 0, 2), ("sin", 1, 0), ("cos", 1, 2)])
def test_fourier_names_the_non_finite_coefficient(which, k, i):
    c = {"cos": np.zeros((2, 3)), "sin": np.zeros((2, 3))}
    c[which][k, i] = np.nan
    with pytest.raises(ValueError, match=rf"^{which}\[{k}\]\[{i}\] must be finite, got NaN"):
        oq.Fourier(1.0, [0.0, 0.0, 1.0], c["cos"], c["sin"])


def test_floquet_says_the_orbit_was_lost_not_which_quantity_overflowed():
    ctrl = oq.OffsetController(P, oq.Lissajous(frequency=[0.5, 1.0, 0.0]))
    with pytest.raises(ValueError) as info:
        oq.floquet(P, ctrl, 2e-2)
    msg = str(info.value)
    assert msg.startswith("the closed loop must be stable or nearly stable for floquet") and "orbit was sought" in msg, msg


def test_the_sensing_repr_is_python():
    r = repr(oq.Sensing(noise={"x_load": 0.1}, delay=0.01, rate=50.0, seed=3))
    assert r == "Sensing(noise={'x_load': 0.1}, delay=0.01, rate=50, seed=3)", r
    assert repr(oq.Sensing()) == "Sensing(noise={}, delay=0, rate=None, seed=0)"


def test_writing_where_no_file_can_be_names_the_path_given(tmp_path):
    res = oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=0.01, warn=False)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for write, path in [(lambda p: oq.save_result(p, res), blocker / "r.npz"),
                        (lambda p: oq.Scenario.paper().to_toml(p), blocker / "s.toml")]:
        with pytest.raises(OSError) as info:
            write(str(path))
        assert info.value.filename == str(path), info.value


# -- an option a run would ignore is refused ---------------------------------------------------

def _ctrl():
    return oq.OffsetController(P, oq.Circle())


@pytest.mark.parametrize("run", [
    lambda **kw: oq.simulate(P, _ctrl(), duration=0.01, warn=False, **kw),
    lambda **kw: oq.simulate_many(P, _ctrl(), [S], duration=0.01, warn=False, **kw),
    lambda **kw: oq.Scenario.paper().replace(duration=0.01, **kw).run(warn=False),
], ids=["simulate", "simulate_many", "Scenario"])
@pytest.mark.parametrize("e", [0.5, 1.0, 1e-300])
def test_restitution_with_the_rigid_cable_is_refused_and_used_with_the_hybrid_one(run, e):
    with pytest.raises(ValueError, match="restitution.*needs cable.*hybrid"):
        run(restitution=e, cable="taut")
    run(restitution=e, cable="hybrid")
    run(cable="taut")
    run(restitution=0.0, cable="taut")      # the default, given or not: nothing is ignored


# -- the command line ----------------------------------------------------------------------------

@pytest.mark.parametrize("e", ["0.5", "1.0"])
def test_a_scenario_file_giving_restitution_to_a_rigid_cable_is_refused_at_its_line(tmp_path, e):
    path = tmp_path / "rest.toml"
    path.write_text(f'duration = 0.5\nrestitution = {e}\ncable = "taut"\n')
    with pytest.raises(oq.ScenarioError, match=rf"rest.toml:2: restitution: needs cable = 'hybrid'.*got {e}"):
        oq.Scenario.from_toml(path)


def test_a_scenario_the_controller_refuses_is_exit_2_before_any_work(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration = 1.0\n[trajectory]\ntype = "lissajous"\nfrequency = [0.3, 0.3141592653589793, 0.0]\n'
                   '[controller]\ntype = "offset"\nvariant = "exact"\n')
    out = tmp_path / "out"
    assert cli.main(["simulate", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"offsetquad simulate: {bad}: trajectory must be"), err
    assert not out.exists()     # no work: not even the output folder


def test_a_divergence_is_said_once_on_a_line_of_its_own(tmp_path, capsys):
    div = tmp_path / "div.toml"
    # A start inside the 0.5 m envelope, thrown out of it at 1 km/s: it leaves it in the first step.
    div.write_text('duration = 2.0\nenvelope = 0.5\n[initial_state]\ntype = "state"\n'
                   'v_load = [1000.0, 0.0, 0.0]\n')
    assert cli.main(["simulate", str(div), "--out", str(tmp_path / "o"), "--no-plots"]) == 1
    captured = capsys.readouterr()
    lines = captured.err.replace("\r", "\n").splitlines()
    said = [ln for ln in lines if "diverged" in ln]
    assert len(said) == 1 and said[0].startswith("offsetquad simulate: simulation diverged at t = 0.001 s"), lines
    assert said[0].count("diverged") == 1
    assert "1 sample," in captured.out and "over the last 5 s" not in captured.out, captured.out


def test_a_start_outside_the_envelope_is_a_bad_argument_not_a_divergence(tmp_path, capsys):
    """The paper's start (|x_L| = sqrt 3 m) with a 0.5 m envelope: nothing is simulated, the
    exit status is that of a bad input, and the one line says which bound and which value."""
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = 2.0\nenvelope = 0.5\n")
    assert cli.main(["simulate", str(bad), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    captured = capsys.readouterr()
    said = [ln for ln in captured.err.replace("\r", "\n").splitlines() if "envelope" in ln]
    assert len(said) == 1 and "diverged" not in captured.err, captured.err
    assert said[0].startswith("offsetquad simulate: initial_state: x_L (state[0:3]) must be inside the "
                              "envelope |x_L| <= 0.5 m"), said
    assert f"got |x_L| = {float(np.sqrt(3.0))!r} m" in said[0], said
    assert not (tmp_path / "o" / "result.npz").exists()


@pytest.mark.parametrize("duration, said", [(0.5, "over the whole 0.5 s run, shorter than the 5 s window"),
                                            (6.0, "over the last 5 s")])
def test_the_final_error_says_what_it_averages(duration, said):
    res = oq.simulate(P, _ctrl(), duration=duration, warn=False, record_every=10)
    assert said in res.summary(), res.summary()


# -- pickling and deep copies of the vehicle objects and ControllerBatch -------------------------

VEHICLE_OBJECTS = {
    "quad_x": oq.Rotors.quad_x(0.2, 8.0, 0.01, 0.03),
    "hexa, thrust_min": oq.Rotors([[np.cos(a), np.sin(a), 0.0] for a in np.arange(6) * np.pi / 3],
                                  [1, -1, 1, -1, 1, -1], 5.0, 0.1, yaw_coeff=0.02),
    "wind constant": oq.Wind.constant([1.0, -0.5, 0.2]),
    "wind sinusoid": oq.Wind.sinusoid([1.0, 0.0, 0.0], [0.5, 0.2, 0.1], [0.3, 0.7, 1.1], phase=[0.0, 1.0, 2.0]),
    "wind dryden": oq.Wind.dryden([3.0, 1.0, 0.0], [1.0, 0.8, 0.6], [200.0, 150.0, 50.0], seed=7),
    "drag": oq.Drag(quad_linear=[0.1, 0.2, 0.3], quad_quadratic=0.05, load_cd_area=0.01, air_density=1.1),
    "sensing": oq.Sensing(noise={"x_load": 0.01, "Omega": 0.02}, delay=0.004, rate=250.0, seed=5),
    "sensing default": oq.Sensing(),
    "disturbance constant": oq.Disturbance.constant(force_quad=[0.3, 0.0, 0.0], moment=[0.0, 0.0, 1e-3]),
    "disturbance sum": oq.Disturbance.sinusoid(0.5, force_load=[0.0, 0.1, 0.0], phase=0.3)
    + oq.Disturbance.pulse(0.1, 0.2, force_quad=[0.0, 0.5, 0.0]) + oq.Disturbance.constant(moment=[1e-3, 0, 0]),
}


def _run_with(obj):
    """A short closed-loop run that uses `obj` (the behaviour compared bit for bit)."""
    kind = {oq.Rotors: "rotors", oq.Wind: "wind", oq.Drag: "drag", oq.Sensing: "sensing",
            oq.Disturbance: "disturbance"}[type(obj)]
    extra = {"drag": DRAG} if kind == "wind" else {}
    return oq.simulate(P, _ctrl(), duration=0.3, warn=False, initial_state="reference", **{kind: obj}, **extra)


@pytest.mark.parametrize("name", sorted(VEHICLE_OBJECTS))
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_vehicle_objects_round_trip_into_objects_that_behave_the_same(name, how):
    obj = VEHICLE_OBJECTS[name]
    back = pickle.loads(pickle.dumps(obj)) if how == "pickle" else copy.deepcopy(obj)
    assert type(back) is type(obj) and repr(back) == repr(obj)
    if isinstance(obj, oq.Rotors):
        assert back == obj
    if isinstance(obj, oq.Wind):
        np.testing.assert_array_equal(back.sample(1e-2, 300), obj.sample(1e-2, 300))
    if isinstance(obj, oq.Disturbance):
        for t in np.linspace(0.0, 3.0, 31):
            np.testing.assert_array_equal(np.concatenate(back.at(t)), np.concatenate(obj.at(t)))
    a, b = _run_with(obj), _run_with(back)
    np.testing.assert_array_equal(a.states, b.states)


def test_a_callback_disturbance_deep_copies_with_its_function():
    seen = []

    def push(t, x):
        seen.append(t)
        return [0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]

    d = oq.Disturbance.constant(force_load=[0.0, 0.0, 0.2]) + oq.Disturbance.callback(push)
    back = copy.deepcopy(d)
    assert back.has_callback and repr(back) == repr(d)
    np.testing.assert_array_equal(_run_with(back).states, _run_with(d).states)
    assert seen


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
@pytest.mark.parametrize("w2", ["previous", "estimate"])
def test_an_advanced_controller_batch_round_trips_with_every_memory(how, w2):
    n = 6
    states = np.stack([S] * n)
    cb = oq.ControllerBatch(oq.OffsetController(P, oq.Circle(), w2=w2, hold_compensation=True), n, threads=1)
    for k in range(3):
        cb.compute(np.linspace(0.0, 0.05, n) + 0.01 * k, states, dt=0.01)
    cb.reset(np.array([True, False] * 3))       # rows with and without memory
    back = pickle.loads(pickle.dumps(cb)) if how == "pickle" else copy.deepcopy(cb)
    assert len(back) == n
    for i in range(n):
        assert str(back.memory(i)) == str(cb.memory(i))
    for k in range(3, 6):
        t = np.linspace(0.0, 0.05, n) + 0.01 * k
        for x, y in zip(cb.compute(t, states, dt=0.01), back.compute(t, states, dt=0.01)):
            np.testing.assert_array_equal(x, y)


def test_a_controller_batch_state_of_the_wrong_length_is_refused():
    cb = oq.ControllerBatch(oq.OffsetController(P, oq.Circle()), 3)
    _, _, rows = cb.__reduce__()
    with pytest.raises(ValueError, match=r"^state must be shape \(3,\), got 2 entries"):
        cb.__setstate__(rows[:2])


# -- reproduce's reports -------------------------------------------------------------------------

@pytest.mark.parametrize("final, diverged, said", [(0.03, None, "tracks"), (2.9, None, "tracks"), (3.1, None, "lost"),
                                                   (1e3, None, "lost"), (np.nan, None, "lost"),
                                                   (np.nan, 12.5, "diverged at t = 12.5 s")])
def test_the_real_vehicle_report_calls_a_lost_run_lost(final, diverged, said):
    from offsetquad import real_vehicle as rv
    assert rv.LOST_ERROR == rv.RADIUS == 3.0      # the stated circle (A = 3 m)
    assert rv.outcome(final, diverged) == said


def test_the_real_vehicle_step_counts_its_runs_on_the_progress_bar():
    from offsetquad import real_vehicle as rv
    seen = []
    rows = rv.run(duration=0.05, on_row=seen.append)
    assert len(rows) == rv.ROWS == len(seen) == len(rv.CONTROLLERS) * (4 + len(rv.ABLATION))
    assert [m for m in seen] == [f"real vehicle: {r['controller']}, {r['cable']}, {r['plant']}" for r in rows]
