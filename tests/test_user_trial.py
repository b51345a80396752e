"""What a new or a hostile user met outside ``reproduce``: each class of
finding is tested on many members. Bad input is a Python exception that names the field, the
value and what was expected; no run prints a bare NaN as its result; the commands refuse an
output folder that cannot exist in one line, before any work."""

from __future__ import annotations

import pathlib
import pickle
import re

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
P = oq.Params.paper()
S = oq.paper_initial_state()
F, M = P.hover_input()
XS = oq.to_slack(P, S)
NAN3 = [np.nan, 0.0, 0.0]
QUAD_X = oq.Rotors.quad_x(0.2, 2.0, 0.02, 0.0)

# (call with a NaN in one 3-vector argument, the argument's name in the message)
NAN_VECTOR_CALLS = {
    "angular_momentum point": (lambda: oq.angular_momentum(P, S, NAN3), "point"),
    "Drag.forces wind": (lambda: oq.Drag(quad_linear=0.1).forces(P, S, NAN3), "wind"),
    "hybrid_step moment": (lambda: oq.hybrid_step(P, S, "taut", F, NAN3, 1e-3), "moment"),
    "linearize moment": (lambda: oq.linearize(P, S, F, NAN3), "moment"),
    "step_jacobian moment": (lambda: oq.step_jacobian(P, S, F, NAN3, 1e-3), "moment"),
    "step moment": (lambda: oq.step(P, S, F, NAN3, 1e-3), "moment"),
    "derivative moment": (lambda: oq.derivative(P, S, F, NAN3), "moment"),
    "tension moment": (lambda: oq.tension(P, S, F, NAN3), "moment"),
    "step_slack moment": (lambda: oq.step_slack(P, XS, F, NAN3, 1e-3), "moment"),
    "slack_derivative moment": (lambda: oq.slack_derivative(P, XS, F, NAN3), "moment"),
    "Rotors.allocate moment": (lambda: QUAD_X.allocate(5.0, NAN3), "moment"),
    "Rotors.mix moment": (lambda: QUAD_X.mix(5.0, NAN3), "moment"),
    "hover_state x_load": (lambda: oq.hover_state(P, NAN3), "x_load"),
    "Hover point": (lambda: oq.Hover(NAN3), "point"),
    "Lissajous center": (lambda: oq.Lissajous(center=NAN3), "center"),
    "Lissajous amplitude": (lambda: oq.Lissajous(amplitude=NAN3), "amplitude"),
    "Lissajous phase": (lambda: oq.Lissajous(phase=NAN3), "phase"),
    "Fourier mean": (lambda: oq.Fourier(1.0, NAN3, [[1, 0, 0]], [[0, 0, 0]]), "mean"),
    "Wind.constant v": (lambda: oq.Wind.constant(NAN3), "wind"),
    "Wind.sinusoid mean": (lambda: oq.Wind.sinusoid(NAN3, 1.0, 1.0, 0.0), "mean"),
    "Wind.dryden mean": (lambda: oq.Wind.dryden(NAN3, 1.0, 10.0, seed=1), "mean"),
    "Disturbance.constant force_quad": (lambda: oq.Disturbance.constant(force_quad=NAN3), "force_quad"),
    "Disturbance.sinusoid moment": (lambda: oq.Disturbance.sinusoid(1.0, moment=NAN3), "moment"),
    "Disturbance.pulse force_load": (lambda: oq.Disturbance.pulse(0.0, 1.0, force_load=NAN3), "force_load"),
    "Gains kx": (lambda: oq.Gains(kx=NAN3), "kx"),
    "Params offset": (lambda: oq.Params(offset=NAN3), "offset"),
    "Params inertia": (lambda: oq.Params(inertia=NAN3), "inertia"),
}


@pytest.mark.parametrize("name", sorted(NAN_VECTOR_CALLS))
def test_a_nan_in_a_vector_argument_is_refused_naming_that_argument(name):
    # Two of these (angular_momentum's point, Drag.forces' wind) once blamed the state or
    # returned NaN forces: the message must name the argument and show the value.
    call, field = NAN_VECTOR_CALLS[name]
    with pytest.raises(ValueError) as info:
        call()
    msg = str(info.value)
    assert re.match(rf"{field}(\[\d\])? must be finite", msg), msg
    assert "NaN" in msg, msg


@pytest.mark.parametrize("rows", [np.ones(4, int), np.ones(4), np.ones(4, np.float32), np.zeros(4, np.int8),
                                  np.ones(4, object), "all", 1, np.ones((2, 2), bool), np.array(True)],
                         ids=["int64", "float64", "float32", "int8", "object", "str", "int", "2-d", "0-d"])
def test_controller_batch_reset_refuses_anything_but_a_bool_vector_naming_rows(rows):
    cb = oq.ControllerBatch(oq.OffsetController(P, oq.Circle(radius=3.0, frequency=0.3)), 4)
    with pytest.raises(TypeError, match=r"rows must be None or a bool array of shape \(4,\), got "):
        cb.reset(rows)


def _same(a, b) -> bool:
    """Memories equal bit for bit: dicts, tuples, arrays and None, entry by entry."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(_same, a, b))
    if a is None or b is None:
        return a is b
    return np.array_equal(a, b)


@pytest.mark.parametrize("rows", [[True, False, True, False], np.array([True, False, True, False]),
                                  np.array([True, True, False, False, True, True, False, False])[::2]],
                         ids=["list", "array", "strided"])
def test_controller_batch_reset_resets_exactly_the_rows_it_is_given(rows):
    # Each row's memory against an independent reference: a fresh batch (never computed) for
    # the reset rows, a batch computed once and not reset for the others.
    ctrl = oq.OffsetController(P, oq.Circle(radius=3.0, frequency=0.3))
    states = np.stack([S] * 4)
    fresh, advanced, cb = (oq.ControllerBatch(ctrl, 4) for _ in range(3))
    advanced.compute(0.0, states, dt=1e-3)
    cb.compute(0.0, states, dt=1e-3)
    cb.reset(rows)
    for i, reset in enumerate(np.asarray(rows)):
        want = (fresh if reset else advanced).memory(i)
        assert _same(cb.memory(i), want), i


@pytest.mark.parametrize("ret, said", [
    (None, "got NoneType"), ("a", "got str of length 1"), (1.0, "got float"),
    ((1.0, 2.0, 3.0), "got tuple of length 3"), (np.array([5.0, 0, 0, 0]), "got ndarray of shape (4,)"),
    ([5.0], "got list of length 1"),
])
def test_a_python_controller_returning_the_wrong_kind_is_told_what_it_returned(ret, said):
    with pytest.raises(TypeError) as info:
        oq.simulate(P, lambda t, x: ret, duration=0.01, dt=1e-3)
    assert str(info.value) == f"controller.compute(t, state) must return (thrust, moment), {said}"


class _Constant:
    def compute(self, t, state):
        return F, M


@pytest.mark.parametrize("controller", [
    lambda t, x: (F, M), _Constant(),
    oq.LoadAttitudeController(P, lambda t: ([0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
    oq.QuadAttitudeController(P, lambda t: (np.eye(3), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], F)),
], ids=["callable", "object", "load attitude", "quad attitude"])
def test_a_run_without_a_reference_says_so_instead_of_printing_nan(controller):
    res = oq.simulate(P, controller, duration=0.05, dt=1e-3, warn=False)
    assert np.isnan(res.final_error)            # documented: no x_L^d, no error
    for text in (repr(res), res.summary(), res._repr_html_()):
        assert "nan" not in text.lower(), text
        assert "no reference" in text, text


def test_a_run_with_a_reference_still_prints_its_final_error():
    res = oq.simulate(P, oq.OffsetController(P, oq.Circle(radius=3.0, frequency=0.3)), duration=0.05, warn=False)
    assert f"final error {res.final_error:.4g} m" in repr(res)
    assert f"{res.final_error:.4g} ± {res.final_error_std:.2g} m" in res.summary()


@pytest.fixture(scope="module")
def saved_result(tmp_path_factory):
    path = tmp_path_factory.mktemp("res") / "result.npz"
    res = oq.simulate(P, oq.OffsetController(P, oq.Circle(radius=3.0, frequency=0.3)), duration=0.05, warn=False)
    return str(oq.save_result(path, res))


@pytest.mark.parametrize("command", ["reproduce", "sweep", "animate"])
def test_an_output_folder_that_cannot_exist_is_one_line_and_exit_2_before_any_work(command, tmp_path, capsys,
                                                                                   saved_result):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = str(blocker / "sub")                   # under a regular file: no folder can exist there
    argv = {"reproduce": ["reproduce", "--out", out, "--quick", "--quiet"],
            "sweep": ["sweep", str(ROOT / "examples" / "sweeps" / "fig5_misestimation.toml"), "--out", out,
                      "--quiet", "--no-plots"],
            "animate": ["animate", saved_result, "--out", str(blocker / "sub" / "a.gif"), "--quiet"]}[command]
    if command == "sweep":
        pytest.importorskip("dask")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"offsetquad {command}: --out: "), err
    assert "sub" in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize("content", [b"[trajectory]\ntype = 'circle'\n", pickle.dumps({"t": [0.0]}),
                                     bytes(range(256)), b""],
                         ids=["toml", "pickle", "binary", "empty"])
def test_a_file_that_is_not_a_result_is_refused_without_advice_to_unpickle(tmp_path, content):
    path = tmp_path / "x.npz"
    path.write_bytes(content)
    with pytest.raises(ValueError) as info:
        oq.load_result(path)
    msg = str(info.value)
    assert msg.startswith(f"{path} is not a valid offsetquad result: "), msg
    assert "allow_pickle" not in msg and "unsafely" not in msg, msg


@pytest.mark.parametrize("trajectory, constant", [
    (oq.Hover(), True), (oq.Hover([1.0, 2.0, 3.0]), True), (oq.Circle(radius=3.0, frequency=0.0), True),
    (oq.Circle(radius=3.0, frequency=0.5), False), (oq.Lissajous(amplitude=[1.0, 1.0, 0.0], frequency=[0.1, 0.2, 0.0]), False),
], ids=["hover", "hover elsewhere", "circle at 0 Hz", "circle", "lissajous"])
def test_floquet_says_when_the_reference_is_constant(trajectory, constant):
    # A constant trajectory reports period = 1 s (every period fits it); the Stability must
    # not present that window as the reference's period.
    ctrl = oq.OffsetController(P, trajectory)
    s = oq.floquet(P, ctrl, oq.linear.period_dt(trajectory.period, 2e-2))
    assert s.constant is constant
    assert ("constant reference" in repr(s)) is constant
    assert (f"period={s.period:g} s" in repr(s)) is not constant


def test_the_readme_rotor_snippet_keeps_its_run():
    # The README's rotor snippet once flew from the paper's initial state, where these rotors
    # saturate at once and the run is lost (final error of kilometres). Started on the
    # reference, the rotors never saturate, so the only change from the ideal run is the
    # 30 ms lag, whose phase error at 0.3 Hz (2 pi 0.3 Hz x 30 ms ~ 6 %) moves the final error
    # by far less than a factor 2.
    blocks = [b for b in (ROOT / "README.md").read_text(encoding="utf-8").split("```python\n")[1:]
              if "Rotors.quad_x(arm_length" in b]
    assert len(blocks) == 1
    c_o = oq.OffsetController(P, oq.Circle(radius=3.0, frequency=0.3))
    ns = {"oq": oq, "np": np, "p": P, "c_o": c_o}
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oq.OffsetQuadWarning)
        exec(blocks[0].split("```")[0], ns)
    res = ns["res"]
    ideal = oq.simulate(P, c_o, duration=40.0, cable="hybrid", initial_state="reference", warn=False)
    assert res.rotor_stats["saturated"] == 0
    assert 0.5 * ideal.final_error < res.final_error < 2.0 * ideal.final_error
