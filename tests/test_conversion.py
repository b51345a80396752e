"""The exception contract of every public native entry point (issue 13, items 2-4 and 9).

Bad types -> TypeError, bad values -> ValueError, too big -> MemoryError; every message
names the argument; never a silent cast (bool, complex, str), never OverflowError,
IndexError or PanicException, never an abort.

How the places were found (the class, not the example):
  * every argument conversion: ``grep -nE "extract::<|: f64,|: usize,|: i64,|Option<usize>|
    Option<\\(f64" rust/python/src/*.rs`` -> every numeric argument of a #[pyfunction] /
    #[pymethods] now takes ``&Bound<PyAny>`` and goes through rust/python/src/convert.rs
    (``float``, ``int``, ``threads``, ``vec3``, ``array``); the only ``extract::<f64>`` left are
    inside convert.rs, after its type checks.
  * the Python wrappers: ``grep -nE "float\\(|int\\(" python/offsetquad/{sim,batch,params,state}.py``
    -> no user value is converted in Python any more (passed through, or ``_core.as_int``).
  * every user-sized allocation: ``grep -nE "vec!\\[|Vec::with_capacity|PyArray[12]::(zeros|from_slice)|
    collect::<|\\.collect\\(\\)" rust/python/src/*.rs rust/src/sim.rs rust/src/batch.rs`` -> batch
    outputs, copies of non-contiguous inputs, the simulation record and simulate_many's stacked
    outputs go through rust/src/alloc.rs (4 GiB cap + try_reserve); the NumPy constructors that
    panic on failure (``PyArray::zeros``/``from_slice``, the source of ``PyObject pointer is
    null``) are used only for fixed-size (3,)/(24,) results.
The entry points are enumerated from ``offsetquad._core.__all__``: a new one that is not in
the table below fails ``test_every_native_entry_point_is_covered``.
"""

from __future__ import annotations

import fractions
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core

P = oq.Params.paper()
S = oq.paper_initial_state()
XS = oq.to_slack(P, S)
Z3 = np.zeros(3)
CIRCLE = oq.Circle()
CTRL = oq.OffsetController(P, CIRCLE)
WAYPOINTS = np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 1.2], [2.0, 0.0, 1.0]])
HOVER_CTRL = oq.OffsetController(P, oq.Hover())
FAST_CTRL = oq.OffsetController(P, oq.Circle(radius=0.2, frequency=0.5))  # a 2 s period
FOURIER = oq.Fourier(10.0, Z3, np.ones((1, 3)), np.zeros((1, 3)))


def _att(t):
    return np.eye(3), Z3, Z3, 5.7


def _load_att(t):
    return np.array([0.0, 0.0, -1.0]), Z3, Z3


# name -> (callable, valid keyword arguments, {argument: (kind, name in the message)}).
# Kinds: "real" a number, "int" an integer, "vec" an array-like of reals (incl. (3,)),
# "array" a state-like array.
ENTRY = {
    "derivative": (_core.derivative, dict(params=P, state=S, thrust=5.0, moment=Z3),
                   {"state": ("array", "state"), "thrust": ("real", "thrust"), "moment": ("vec", "moment")}),
    "step": (_core.step, dict(params=P, state=S, thrust=5.0, moment=Z3, dt=1e-3),
             {"state": ("array", "state"), "thrust": ("real", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt")}),
    "tension": (_core.tension, dict(params=P, state=S, thrust=5.0, moment=Z3),
                {"state": ("array", "state"), "thrust": ("real", "thrust"), "moment": ("vec", "moment")}),
    "energy": (_core.energy, dict(params=P, state=S), {"state": ("array", "state")}),
    "quad_position": (_core.quad_position, dict(params=P, state=S), {"state": ("array", "state")}),
    "quad_velocity": (_core.quad_velocity, dict(params=P, state=S), {"state": ("array", "state")}),
    "linear_momentum": (_core.linear_momentum, dict(params=P, state=S), {"state": ("array", "state")}),
    "angular_momentum": (_core.angular_momentum, dict(params=P, state=S, point=Z3),
                         {"state": ("array", "state"), "point": ("vec", "point")}),
    "hover_state": (_core.hover_state, dict(params=P, x_load=Z3, yaw=0.1),
                    {"x_load": ("vec", "x_load"), "yaw": ("real", "yaw")}),
    "paper_initial_state": (_core.paper_initial_state, {}, {}),
    "check_state": (_core.check_state, dict(state=S, tol=1e-9), {"state": ("array", "state"), "tol": ("real", "tol")}),
    "slack_derivative": (_core.slack_derivative, dict(params=P, xs=XS, thrust=5.0, moment=Z3),
                         {"xs": ("array", "xs"), "thrust": ("real", "thrust"), "moment": ("vec", "moment")}),
    "step_slack": (_core.step_slack, dict(params=P, xs=XS, thrust=5.0, moment=Z3, dt=1e-3),
                   {"xs": ("array", "xs"), "thrust": ("real", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt")}),
    "to_slack": (_core.to_slack, dict(params=P, state=S), {"state": ("array", "state")}),
    "to_taut": (_core.to_taut, dict(params=P, xs=XS), {"xs": ("array", "xs")}),
    "impact": (_core.impact, dict(params=P, xs=XS, restitution=0.5), {"xs": ("array", "xs"), "restitution": ("real", "restitution")}),
    "slack_energy": (_core.slack_energy, dict(params=P, xs=XS), {"xs": ("array", "xs")}),
    "hybrid_step": (_core.hybrid_step, dict(params=P, state=S, mode="taut", thrust=5.7, moment=Z3, dt=1e-3),
                    {"state": ("array", "state"), "thrust": ("real", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt"),
                     "t": ("real", "t"), "restitution": ("real", "restitution"), "event_tol": ("real", "event_tol"),
                     "tension_tol": ("real", "tension_tol"), "contact_speed": ("real", "contact_speed"),
                     "max_events_per_step": ("int", "max_events_per_step")}),
    "simulate": (_core.simulate, dict(params=P, controller=CTRL, duration=0.005, dt=1e-3, initial_state=S),
                 {"duration": ("real", "duration"), "dt": ("real", "dt"), "initial_state": ("array", "state"),
                  "record_every": ("int", "record_every"), "envelope": ("real", "envelope"),
                  "restitution": ("real", "restitution"), "thrust_limits": ("vec", "thrust_limits")}),
    "simulate_many": (_core.simulate_many, dict(params=P, controllers=CTRL, initial_states=S[None], duration=0.005, dt=1e-3),
                      {"duration": ("real", "duration"), "dt": ("real", "dt"), "initial_states": ("array", "initial_states"),
                       "record_every": ("int", "record_every"), "envelope": ("real", "envelope"),
                       "threads": ("int", "threads"), "restitution": ("real", "restitution")}),
    "step_inplace": (lambda **k: _core.step_inplace(states=S[None].copy(), **k), dict(params=P, thrust=5.0, moment=Z3, dt=1e-3),
                     {"thrust": ("real", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt"), "threads": ("int", "threads")}),
    # Batch's own rows (float64 (N, 24) arrays it made), no user argument.
    "rows_copy": (lambda **k: _core.rows_copy(S[None].copy()), {}, {}),
    "set_rows": (lambda **k: _core.set_rows(np.zeros((1, 24)), S[None].copy()), {}, {}),
    "as_real": (_core.as_real, dict(name="the_value", x=1.0), {"x": ("real", "the_value")}),
    "as_int": (_core.as_int, dict(name="the_count", x=3), {"x": ("int", "the_count")}),
    "Params": (_core.Params, dict(quad_mass=0.5, load_mass=0.1, inertia=[1e-3, 1e-3, 2e-3], cable_length=1.0,
                                  offset=[0.0, 0.0, -0.05], gravity=9.81),
               {"quad_mass": ("real", "quad_mass"), "load_mass": ("real", "load_mass"), "inertia": ("vec", "inertia"),
                "cable_length": ("real", "cable_length"), "offset": ("vec", "offset"), "gravity": ("real", "gravity")}),
    "Gains": (_core.Gains, dict(kx=2.0, kv=[1.0, 1.0, 1.0], kq=10.0, kw=5.0, kR=50.0, kOmega=10.0, eps=0.5),
              {"kx": ("real", "kx"), "kv": ("vec", "kv"), "kq": ("real", "kq"), "kw": ("real", "kw"),
               "kR": ("real", "kR"), "kOmega": ("real", "kOmega"), "eps": ("real", "eps")}),
    "Circle": (_core.Circle, dict(radius=1.0, frequency=0.2, height=1.0),
               {"radius": ("real", "radius"), "frequency": ("real", "frequency"), "height": ("real", "height")}),
    "Hover": (_core.Hover, dict(point=Z3), {"point": ("vec", "point")}),
    "Lissajous": (_core.Lissajous, dict(center=Z3, amplitude=Z3, frequency=Z3, phase=Z3),
                  {a: ("vec", a) for a in ("center", "amplitude", "frequency", "phase")}),
    "Fourier": (_core.Fourier, dict(period=10.0, mean=Z3, cos=np.ones((1, 3)), sin=np.zeros((1, 3))),
                {"period": ("real", "period"), "mean": ("vec", "mean"), "cos": ("vec", "cos"), "sin": ("vec", "sin")}),
    "MinSnap": (_core.MinSnap, dict(points=WAYPOINTS, times=[0.0, 1.0, 2.5]),
                {"points": ("vec", "points"), "times": ("vec", "times")}),
    "MinSnap.through": (_core.MinSnap.through, dict(points=WAYPOINTS, max_speed=1.0, max_acceleration=0.5),
                        {"points": ("vec", "points"), "max_speed": ("real", "max_speed"),
                         "max_acceleration": ("real", "max_acceleration")}),
    "MinSnap.bound": (lambda order: _core.MinSnap(WAYPOINTS, [0.0, 1.0, 2.5]).bound(order), dict(order=2),
                      {"order": ("int", "order")}),
    "Controller.reference_state": (lambda t: CTRL.reference_state(t), dict(t=0.0), {"t": ("real", "t")}),
    "Trajectory.derivatives": (lambda t: CIRCLE.derivatives(t), dict(t=1.0), {"t": ("real", "t")}),
    "Trajectory.position": (lambda t: FOURIER.position(t), dict(t=1.0), {"t": ("vec", "t")}),
    "Trajectory.yaw_direction": (lambda t: CIRCLE.yaw_direction(t), dict(t=1.0), {"t": ("real", "t")}),
    "Controller.compute": (lambda t, state: CTRL.compute(t, state), dict(t=0.0, state=S),
                           {"t": ("real", "t"), "state": ("array", "state")}),
    "Controller.__call__": (lambda t, state: CTRL(t, state), dict(t=0.0, state=S),
                            {"t": ("real", "t"), "state": ("array", "state")}),
    "Controller.reference": (lambda t: CTRL.reference(t), dict(t=0.0), {"t": ("real", "t")}),
    "Controller.desired_position": (lambda t: CTRL.desired_position(t), dict(t=0.0), {"t": ("real", "t")}),
    # issue 15: batched controllers and the vector env's step
    "ControllerBatch": (_core.ControllerBatch, dict(controller=CTRL, n=2, threads=1),
                        {"n": ("int", "n"), "threads": ("int", "threads")}),
    "ControllerBatch.compute": (lambda **k: _core.ControllerBatch(CTRL, 1).compute(**k),
                                dict(t=0.0, states=S[None], dt=1e-3),
                                {"t": ("real", "t"), "states": ("array", "states"), "dt": ("real", "dt")}),
    "EnvStepper": (_core.EnvStepper, dict(params=P, trajectory=CIRCLE, dt=0.01, substeps=2, f_hover=5.7, m_trim=Z3,
                                          max_thrust=17.0, residual_scale=np.ones(4), moment_scale=0.1),
                   {"dt": ("real", "dt"), "substeps": ("int", "substeps"), "f_hover": ("real", "f_hover"),
                    "m_trim": ("vec", "m_trim"), "max_thrust": ("real", "max_thrust"),
                    "residual_scale": ("vec", "residual_scale"), "moment_scale": ("real", "moment_scale")}),
    "EnvStepper.step": (lambda **k: _core.EnvStepper(P, CIRCLE, 0.01, 2, 5.7, Z3, 17.0).step(
                            _core.ControllerBatch(CTRL, 1), active=np.ones(1, dtype=bool), **k),
                        dict(states=S[None], t=np.zeros(1), actions=np.zeros((1, 4))),
                        {"states": ("array", "states"), "t": ("real", "t"), "actions": ("array", "actions")}),
    "OffsetController": (_core.OffsetController, dict(params=P, trajectory=CIRCLE), {}),
    "ZeroOffsetController": (_core.ZeroOffsetController, dict(params=P, trajectory=CIRCLE), {}),
    "LoadAttitudeController": (_core.LoadAttitudeController, dict(params=P, reference=_load_att), {}),
    "QuadAttitudeController": (_core.QuadAttitudeController, dict(params=P, reference=_att), {}),
    # The Python wrappers route their numbers through the same layer.
    "oq.simulate": (oq.simulate, dict(params=P, controller=CTRL, duration=0.005, dt=1e-3),
                    {"duration": ("real", "duration"), "dt": ("real", "dt"), "record_every": ("int", "record_every"),
                     "envelope": ("real", "envelope"), "restitution": ("real", "restitution"),
                     "thrust_limits": ("vec", "thrust_limits"), "initial_state": ("array", "state")}),
    "oq.simulate_many": (oq.simulate_many, dict(params=P, controllers=CTRL, initial_states=S[None], duration=0.005),
                         {"duration": ("real", "duration"), "dt": ("real", "dt"), "threads": ("int", "threads"),
                          "record_every": ("int", "record_every"), "envelope": ("real", "envelope"),
                          "restitution": ("real", "restitution"), "initial_states": ("array", "initial_states")}),
    "oq.Batch": (oq.Batch, dict(params=P, initial_states=S[None]),
                 {"threads": ("int", "threads"), "initial_states": ("array", "initial_states")}),
    # Vehicle effects (issue 16).
    "Rotors": (_core.Rotors, dict(positions=np.eye(4, 3) * 0.2 + [[0, 0, 0], [0, 0, 0], [-0.2, 0, 0], [0, -0.2, 0]],
                                  spin=[1.0, -1.0, 1.0, -1.0], thrust_max=3.0, thrust_min=0.0, yaw_coeff=0.02,
                                  time_constant=0.01),
               {"positions": ("array", "positions"), "spin": ("vec", "spin"), "thrust_max": ("real", "thrust_max"),
                "thrust_min": ("real", "thrust_min"), "yaw_coeff": ("real", "yaw_coeff"),
                "time_constant": ("real", "time_constant")}),
    "Rotors.quad_x": (_core.Rotors.quad_x, dict(arm_length=0.2, thrust_max=3.0, yaw_coeff=0.02, time_constant=0.01),
                      {a: ("real", a) for a in ("arm_length", "thrust_max", "yaw_coeff", "time_constant")}),
    "rotors_step": (_core.rotors_step, dict(rotors=_core.Rotors.quad_x(0.2, 3.0, 0.02), rotor_thrust=None,
                                            thrust=np.array([5.0]), moment=np.zeros((1, 3)), dt=1e-3),
                    {"thrust": ("vec", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt"),
                     "rotor_thrust": ("vec", "rotor_thrust")}),
    "Wind.constant": (_core.Wind.constant, dict(v=Z3), {"v": ("vec", "v")}),
    "Wind.sinusoid": (_core.Wind.sinusoid, dict(mean=Z3, amplitude=Z3, frequency=Z3, phase=Z3),
                      {a: ("vec", a) for a in ("mean", "amplitude", "frequency", "phase")}),
    "Wind.dryden": (_core.Wind.dryden, dict(mean=[3.0, 0.0, 0.0], intensity=[1.0, 1.0, 1.0], length_scale=[10.0, 10.0, 10.0], seed=1),
                    {"mean": ("vec", "mean"), "intensity": ("vec", "intensity"), "length_scale": ("vec", "length_scale"),
                     "seed": ("int", "seed")}),
    "Drag": (_core.Drag, dict(quad_linear=Z3, quad_quadratic=Z3, load_cd_area=0.01, air_density=1.2),
             {"quad_linear": ("vec", "quad_linear"), "quad_quadratic": ("vec", "quad_quadratic"),
              "load_cd_area": ("real", "load_cd_area"), "air_density": ("real", "air_density")}),
    "Sensing": (_core.Sensing, dict(noise={"q": 0.01}, delay=0.01, rate=100.0, seed=1),
                {"delay": ("real", "delay"), "rate": ("real", "rate"), "seed": ("int", "seed")}),
    "Disturbance.constant": (_core.Disturbance.constant, dict(force_quad=Z3, moment=Z3, force_load=Z3),
                             {a: ("vec", a) for a in ("force_quad", "moment", "force_load")}),
    "Disturbance.pulse": (_core.Disturbance.pulse, dict(start=0.0, duration=1.0, force_quad=Z3),
                          {"start": ("real", "start"), "duration": ("real", "duration"), "force_quad": ("vec", "force_quad")}),
    "Disturbance.sinusoid": (_core.Disturbance.sinusoid, dict(frequency=1.0, force_load=Z3, phase=0.1),
                             {"frequency": ("real", "frequency"), "phase": ("real", "phase"), "force_load": ("vec", "force_load")}),
    "step_external": (_core.step_external, dict(params=P, states=S, thrust=np.array([5.0]), moment=np.zeros((1, 3)), dt=1e-3,
                                                drag=_core.Drag(quad_linear=0.1), wind=Z3, external=np.zeros(9)),
                      {"states": ("array", "states"), "thrust": ("vec", "thrust"), "moment": ("vec", "moment"),
                       "dt": ("real", "dt"), "wind": ("vec", "wind"), "external": ("vec", "external")}),
    "ExternalBatch": (lambda n, thrust, moment, dt: _core.ExternalBatch(n, drag=_core.Drag(quad_linear=0.1)).step(
                          P, S[None].copy(), thrust, moment, dt),
                      dict(n=1, thrust=np.array([5.0]), moment=np.zeros((1, 3)), dt=1e-3),
                      {"n": ("int", "n"), "thrust": ("vec", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt")}),
    "oq.Batch.step": (lambda thrust, moment, dt: oq.Batch(P, S[None]).step(thrust, moment, dt),
                      dict(thrust=5.0, moment=Z3, dt=1e-3),
                      {"thrust": ("real", "thrust"), "moment": ("vec", "moment"), "dt": ("real", "dt")}),
    "linearize": (_core.linearize, dict(params=P, state=S, thrust=5.0, moment=Z3),
                  {"state": ("array", "state"), "thrust": ("real", "thrust"), "moment": ("vec", "moment")}),
    "step_jacobian": (_core.step_jacobian, dict(params=P, state=S, thrust=5.0, moment=Z3, dt=1e-3),
                      {"state": ("array", "state"), "thrust": ("real", "thrust"), "moment": ("vec", "moment"),
                       "dt": ("real", "dt")}),
    "closed_loop_jacobian": (_core.closed_loop_jacobian, dict(params=P, controller=CTRL, t=0.0, state=S, dt=1e-3),
                             {"t": ("real", "t"), "state": ("array", "state"), "dt": ("real", "dt")}),
    "closed_loop_eigenvalues": (_core.closed_loop_eigenvalues, dict(params=P, controller=HOVER_CTRL, dt=1e-3),
                                {"dt": ("real", "dt")}),
    "floquet": (_core.floquet, dict(params=P, controller=FAST_CTRL, dt=1e-3), {"dt": ("real", "dt")}),
}

# Members of each class of bad argument. Types: TypeError.
BAD_REAL_TYPES = [True, False, np.True_, np.bool_(False), 1j, 2 + 0j, np.complex128(1.0), np.complex64(0.5),
                  "0.5", "1", b"1", object(), {}, np.array("1.0"), np.array(True), np.array(1 + 1j)]
BAD_INT_TYPES = [True, False, np.True_, 1.0, 2.5, np.float64(2.0), np.float32(1.0), "3", b"3", 1j,
                 np.complex128(2.0), object(), [2], np.array([2])]
# Values: ValueError (and never OverflowError).
BAD_INT_VALUES = [2 ** 63, 2 ** 64, 2 ** 200, -(2 ** 70), -1]
BAD_ARRAY_TYPES = [np.array([True, False, True]), np.zeros(24, dtype=bool), np.zeros(3, dtype=complex),
                   np.ones(24, dtype=np.complex64), np.array(["1", "2", "3"]), np.zeros(3, dtype=object),
                   [True, False, True], [1j, 0.0, 0.0], ["1", "2", "3"], "abc"]


def _call(entry, arg, value):
    fn, kwargs, _ = ENTRY[entry]
    return fn(**{**kwargs, arg: value})


def _cases(kinds):
    return [(e, a, name) for e, (_, _, spec) in ENTRY.items() for a, (k, name) in spec.items() if k in kinds]


def test_every_native_entry_point_is_covered():
    covered = {e.split(".")[0] for e in ENTRY} | {e.split(".")[1] for e in ENTRY if e.startswith("Trajectory") or e.startswith("Controller.")}
    callables = [n for n in _core.__all__ if callable(getattr(_core, n))]
    missing = [n for n in callables if n not in covered]
    assert missing == [], f"add these native entry points to ENTRY: {missing}"
    # Every method of the native base classes that takes a number is in the table.
    for cls in (_core.Trajectory, _core.Controller):
        for m in ("derivatives", "position", "yaw_direction") if cls is _core.Trajectory else ("compute", "reference", "desired_position"):
            assert f"{cls.__name__}.{m}" in ENTRY


@pytest.mark.parametrize("entry", list(ENTRY))
def test_the_valid_call_of_the_table_succeeds(entry):
    """The baseline each refusal below is measured against."""
    fn, kwargs, _ = ENTRY[entry]
    fn(**kwargs)


def _assert_refused(exc_type, entry, arg, name, value):
    with pytest.raises(Exception) as info:
        _call(entry, arg, value)
    exc = info.value
    assert type(exc) is exc_type or (isinstance(exc, exc_type) and not isinstance(exc, OverflowError)), \
        f"{entry}({arg}={value!r}) raised {type(exc).__name__}: {exc}"
    assert name in str(exc), f"{entry}({arg}={value!r}): the message does not name {name!r}: {exc}"


@pytest.mark.parametrize("entry,arg,name", _cases({"real"}))
def test_real_arguments_refuse_bool_complex_and_str(entry, arg, name):
    for v in BAD_REAL_TYPES:
        _assert_refused(TypeError, entry, arg, name, v)


@pytest.mark.parametrize("entry,arg,name", _cases({"real"}))
def test_real_arguments_refuse_ints_too_big_for_a_float_as_value_errors(entry, arg, name):
    _assert_refused(ValueError, entry, arg, name, 10 ** 400)


@pytest.mark.parametrize("entry,arg,name", _cases({"int"}))
def test_integer_arguments_refuse_other_types(entry, arg, name):
    for v in BAD_INT_TYPES:
        _assert_refused(TypeError, entry, arg, name, v)


@pytest.mark.parametrize("entry,arg,name", _cases({"int"}))
def test_out_of_range_integers_are_value_errors_not_overflow(entry, arg, name):
    # 0 is out of range for the counts, in range for the seeds (any u64 up to 2**63 - 1)
    for v in BAD_INT_VALUES + ([0] if entry not in ("as_int",) and arg != "seed" else []):
        if entry == "as_int" and v in (-1,):
            continue  # in range of the default [int64 min, int64 max]
        _assert_refused(ValueError, entry, arg, name, v)


@pytest.mark.parametrize("entry,arg,name", _cases({"vec", "array"}))
def test_array_arguments_refuse_bool_complex_and_str_dtypes(entry, arg, name):
    for v in BAD_ARRAY_TYPES:
        _assert_refused(TypeError, entry, arg, name, v)


@pytest.mark.parametrize("entry,arg,name", _cases({"vec", "array"}))
def test_huge_array_arguments_are_memory_errors_without_allocating(entry, arg, name):
    """A broadcast view of 1e9+ rows costs nothing to pass, but reading it would need a copy
    of ~200 GB (the process used to abort): refused against the 4 GiB cap."""
    for shape in ((10 ** 9, 24), (10 ** 10,), (10 ** 9, 3)):
        _assert_refused(MemoryError, entry, arg, name, np.broadcast_to(0.0, shape))
    _assert_refused(MemoryError, entry, arg, name, np.broadcast_to(np.int32(0), (10 ** 9, 24)))


def test_accepted_numbers_are_converted_exactly():
    """Real numbers of every accepted type give the same result as the float."""
    ref = _core.hover_state(P, Z3, 0.25)
    for v in (0.25, np.float64(0.25), np.float32(0.25), np.array(0.25), fractions.Fraction(1, 4)):
        np.testing.assert_array_equal(_core.hover_state(P, Z3, v), ref)
    for v in (3, np.int64(3), np.uint8(3), np.int32(3)):
        assert _core.as_int("n", v, 1, 5) == 3
        assert _core.as_real("x", v) == 3.0
    assert _core.as_int("n", 2 ** 63 - 1) == 2 ** 63 - 1
    # Offsets from lists of ints and int arrays are exact; bools are refused (above).
    assert list(oq.Params(offset=[0, 0, -1]).offset) == [0.0, 0.0, -1.0]
    assert list(oq.Params(offset=np.array([0, 0, -1], dtype=np.int16)).offset) == [0.0, 0.0, -1.0]


def test_the_examples_of_the_issue():
    with pytest.raises(TypeError, match="offset"):
        oq.Params(offset=np.array([True, False, True]))
    with pytest.raises(TypeError, match="offset"):
        oq.Params(offset=np.array([0.05 + 1j, 0.0, 0.0]))
    with pytest.raises(TypeError, match="quad_mass"):
        oq.Params(quad_mass=np.True_)
    with pytest.raises(TypeError, match="quad_mass"):
        oq.Params(quad_mass=np.complex128(0.5))
    with pytest.raises(TypeError, match="duration"):
        oq.simulate(P, CTRL, duration="0.5")
    with pytest.raises(ValueError, match="record_every"):
        oq.simulate(P, CTRL, duration=0.01, record_every=2 ** 63)
    with pytest.raises(ValueError, match="threads"):
        oq.simulate_many(P, CTRL, S[None], duration=0.01, threads=2 ** 64)
    with pytest.raises(MemoryError, match="state"):
        oq.energy(P, np.broadcast_to(S, (10 ** 9, 24)))


EMPTY_BATCH = {
    "derivative": lambda e: _core.derivative(P, e, 5.0, Z3), "step": lambda e: _core.step(P, e, 5.0, Z3, 1e-3),
    "tension": lambda e: _core.tension(P, e, 5.0, Z3), "energy": lambda e: _core.energy(P, e),
    "quad_position": lambda e: _core.quad_position(P, e), "quad_velocity": lambda e: _core.quad_velocity(P, e),
    "linear_momentum": lambda e: _core.linear_momentum(P, e), "angular_momentum": lambda e: _core.angular_momentum(P, e),
    "slack_derivative": lambda e: _core.slack_derivative(P, e, 5.0, Z3),
    "step_slack": lambda e: _core.step_slack(P, e, 5.0, Z3, 1e-3), "to_slack": lambda e: _core.to_slack(P, e),
    "to_taut": lambda e: _core.to_taut(P, e), "slack_energy": lambda e: _core.slack_energy(P, e),
    "impact": lambda e: _core.impact(P, e)[0], "position": lambda e: CIRCLE.position(e[:, 0]),
    "Batch.step": lambda e: oq.Batch(P, e).step(5.0, Z3, 1e-3),
}


@pytest.mark.parametrize("name", list(EMPTY_BATCH))
def test_an_empty_batch_gives_an_empty_result(name):
    out = np.asarray(EMPTY_BATCH[name](np.zeros((0, 24))))
    assert out.shape[0] == 0


def test_an_empty_batch_of_runs_is_a_value_error():
    for call in (lambda: oq.simulate_many(P, CTRL, np.zeros((0, 24)), 0.01),
                 lambda: oq.simulate_many([], CTRL, S, 0.01), lambda: oq.simulate_many(P, [], S, 0.01)):
        with pytest.raises(ValueError, match="initial_states|params|controllers"):
            call()


def test_records_over_the_cap_are_memory_errors():
    """The record cap (4 GiB, MAX_SAMPLES ~1.6e7 samples) is refused before any step."""
    with pytest.raises(MemoryError, match=r"duration/\(dt\*record_every\)"):
        oq.simulate(P, CTRL, duration=2e4, dt=1e-3)  # 2e7 samples, 5.3 GB
    oq.simulate(P, CTRL, duration=2e4, dt=1e-3, record_every=10 ** 7)  # 3 samples: fine (fast)
    with pytest.raises(MemoryError, match="runs"):
        oq.simulate_many(P, CTRL, S[None].repeat(200, 0), duration=1e2, dt=1e-3)  # 2e7 samples in all


# ---------------------------------------------------------------- hybrid refusals (item 9)

def _stretched(factor):
    """A slack state whose load is `factor` L from the suspension point, straight below."""
    xs = XS.copy()
    x_s = xs[6:9] + xs[12:21].reshape(3, 3) @ P.offset
    xs[0:3] = x_s + np.array([0.0, 0.0, -factor * P.cable_length])
    return xs


@pytest.mark.parametrize("factor", [1.002, 1.01, 1.5, 2.0, 5.0, 1e6])
def test_a_slack_state_beyond_the_cable_length_is_refused(factor):
    xs = _stretched(factor)
    with pytest.raises(ValueError, match=r"x_L - x_S"):
        oq.hybrid_step(P, xs, "slack", 5.7, Z3, 1e-3)
    with pytest.raises(ValueError, match=r"x_L - x_S"):
        oq.simulate(P, CTRL, 0.01, cable="hybrid", initial_mode="slack", initial_state=xs)


@pytest.mark.parametrize("factor", [0.0 + 1e-3, 0.5, 1.0, 1.0005])
def test_a_slack_state_within_reach_is_accepted(factor):
    xs = _stretched(factor)
    x1, mode, _ = oq.hybrid_step(P, xs, "slack", 5.7, Z3, 1e-3)
    assert np.isfinite(x1).all() and mode in ("taut", "slack")
    oq.simulate(P, CTRL, 0.005, cable="hybrid", initial_mode="slack", initial_state=xs)


@pytest.mark.parametrize("dt", [0.0, -0.0, -1e-3, np.nan, np.inf])
def test_hybrid_step_refuses_a_step_that_is_not_positive(dt):
    for x, mode in ((S, "taut"), (XS, "slack")):
        with pytest.raises(ValueError, match="dt"):
            oq.hybrid_step(P, x, mode, 5.7, Z3, dt)


# ---------------------------------------------------------------- under a memory limit

LIMITED = r"""
import json, resource, sys
import numpy as np
import offsetquad as oq

def vm_bytes():
    for line in open("/proc/self/status"):
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024

p = oq.Params.paper(); s = oq.paper_initial_state()
c = oq.OffsetController(p, oq.Circle())
oq.derivative(p, np.repeat(s[None], 4096, 0), 5.0, np.zeros(3))   # start the thread pool first
soft, hard = resource.getrlimit(resource.RLIMIT_AS)
N = 3_000_000                                                     # 576 MB of float64 states
HEADROOM = 512 * 2 ** 20
cases = {
    "int32 batch (cast)": lambda: np.zeros((N, 24), dtype=np.int32),
    "Fortran batch (copy)": lambda: np.asfortranarray(np.zeros((N, 24))),
    "C batch (output)": lambda: np.repeat(s[None], N, 0),
}
out = {}
def run(name, call):
    resource.setrlimit(resource.RLIMIT_AS, (vm_bytes() + HEADROOM, hard))
    try:
        call()
        out[name] = ["ok", ""]
    except BaseException as exc:   # a PanicException is a BaseException
        out[name] = [type(exc).__name__, str(exc)]
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
for name, make in cases.items():
    x = make()
    run(name, lambda: oq.derivative(p, x, 5.0, np.zeros(3)))
    del x
run("long record", lambda: oq.simulate(p, c, duration=3000.0, dt=1e-3))           # 3e6 samples, 800 MB
run("many records", lambda: oq.simulate_many(p, c, s[None].repeat(4, 0), duration=3000.0, dt=1e-3))
run("still alive", lambda: oq.derivative(p, s, 5.0, np.zeros(3)))
print(json.dumps(out))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS and /proc are Linux")
def test_allocations_beyond_the_memory_are_memory_errors_not_aborts():
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(LIMITED)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"the process died ({proc.returncode}): {proc.stderr[-3000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    names = {"int32 batch (cast)": "state", "Fortran batch (copy)": "state", "C batch (output)": "the output for state",
             "long record": "duration/(dt*record_every)", "many records": "duration/(dt*record_every)"}
    for case, name in names.items():
        kind, msg = out[case]
        assert kind == "MemoryError", f"{case}: {kind}: {msg}"
        assert name in msg, f"{case}: the message does not name {name!r}: {msg}"
    assert out["still alive"][0] == "ok"


def test_str_and_bool_arguments_of_the_native_classes_name_themselves():
    """pyo3 refuses a wrong type for a str/bool argument with TypeError and names the argument
    in the exception's note (PEP 678: shown in the traceback)."""
    import offsetquad as oq
    p, c = oq.Params.paper(), oq.Circle()
    cases = {
        "variant": lambda: oq.OffsetController(p, c, variant=1),
        "w2": lambda: oq.OffsetController(p, c, w2=2.0),
        "hold_compensation": lambda: oq.OffsetController(p, c, hold_compensation="yes"),
        "advance": lambda: oq.OffsetController(p, c).compute(0.0, oq.paper_initial_state(), advance="no"),
    }
    for name, call in cases.items():
        try:
            call()
        except TypeError as e:
            notes = " ".join(getattr(e, "__notes__", []))
            assert name in str(e) or name in notes, (name, str(e), notes)
        else:
            raise AssertionError(f"{name}: a wrong type was accepted")


# -- review: choice strings, flags and params of the Python wrappers ----------------------
# A choice (cable, initial_mode, sweep batch) must be a str (TypeError naming it: an array
# used to give numpy's "truth value ambiguous", 1 / None a ValueError), then one of the
# choices (ValueError); a flag (warn, progress) a bool; params a Params or a sequence of
# them (TypeError naming params, not "'bool' object is not iterable"). Class search:
# `grep -rn "not in (\"" python/offsetquad` and every `params`/`warn` of sim.py, batch.py,
# scenario.py, sweep/dask.py.
_P = oq.Params.paper()
_C = oq.OffsetController(_P, oq.Circle(3.0, 0.3))
_S0 = oq.paper_initial_state()


def _sim(**kw):
    return oq.simulate(_P, _C, duration=0.002, **kw)


def _many(**kw):
    return oq.simulate_many(kw.pop("params", _P), _C, _S0, duration=0.002, **kw)


@pytest.mark.parametrize("run", [_sim, _many])
@pytest.mark.parametrize("value", [np.array(["taut"]), np.array([1, 2]), 1, None, b"taut", ["taut"]])
def test_cable_must_be_a_str(run, value):
    with pytest.raises(TypeError, match="^cable must be a str"):
        run(cable=value)


@pytest.mark.parametrize("value", [np.array(["taut"]), np.array([1]), 1, None, True])
def test_initial_mode_must_be_a_str(value):
    with pytest.raises(TypeError, match="^initial_mode must be a str"):
        _sim(initial_mode=value)


@pytest.mark.parametrize("run, kw", [(_sim, {"cable": "rope"}), (_many, {"cable": "Taut"}),
                                     (_sim, {"initial_mode": "loose"})])
def test_unknown_choices_are_value_errors(run, kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        run(**kw)


@pytest.mark.parametrize("run", [_sim, _many, lambda **kw: oq.Scenario().run(duration=0.002, **kw)])
@pytest.mark.parametrize("value", ["no", 0, None, np.array([True])])
def test_warn_must_be_a_bool(run, value):
    with pytest.raises(TypeError, match="^warn must be a bool"):
        run(warn=value)


@pytest.mark.parametrize("value, name", [(True, "params"), (1.0, "params"), ("paper", "params"),
                                         (None, "params"), ([_P, 1], r"params\[1\]"),
                                         ((_P, "x"), r"params\[1\]")])
def test_params_must_be_params_or_a_sequence_of_them(value, name):
    with pytest.raises(TypeError, match=f"^{name}"):
        _many(params=value)
    with pytest.raises(TypeError, match=f"^{name}"):
        oq.Batch(value, np.tile(_S0, (2, 1)))


def test_params_sequences_are_still_accepted():
    assert len(oq.Batch((_P, _P), np.tile(_S0, (2, 1)))) == 2
    assert len(oq.simulate_many([_P], _C, np.tile(_S0, (2, 1)), duration=0.002)) == 2


@pytest.mark.parametrize("kw, kind", [({"batch": np.array(["auto"])}, TypeError),
                                      ({"batch": 1}, TypeError), ({"batch": "sometimes"}, ValueError),
                                      ({"progress": "no"}, TypeError), ({"chunk_size": True}, TypeError),
                                      ({"chunk_size": 2.0}, TypeError), ({"chunk_size": 0}, ValueError)])
def test_sweep_run_options_are_checked_before_any_work(tmp_path, kw, kind):
    from offsetquad import sweep

    spec = {"duration": 0.01, "axis": [{"name": "f", "key": "trajectory.frequency", "values": [0.1]}]}
    with pytest.raises(kind, match=next(iter(kw))):
        sweep.run(spec, out=tmp_path / "o", **kw)
    assert not (tmp_path / "o").exists()


def test_every_layout_of_a_state_gives_the_same_compute():
    # compute reads a C-contiguous float64 (24,) state in place and every other layout
    # through the general conversion: a strided view, a non-native byte order, a list and a
    # read-only array hold the same 24 numbers, so the result is the same to the bit (a fresh
    # controller for each call: compute advances the controller's memory).
    def fresh():
        return oq.OffsetController(oq.Params.paper(), oq.Circle(3.0, 0.3))

    s = np.asarray(S, dtype=float)
    wide = np.zeros(48)
    wide[::2] = s
    swapped = s.astype(">f8")
    frozen = s.copy()
    frozen.flags.writeable = False
    f0, m0 = fresh().compute(1.234, s)
    for other in (wide[::2], swapped, list(s), frozen, _unaligned(s), s.view(_Sub)):
        f, m = fresh().compute(1.234, other)
        assert f == f0 and np.array_equal(m, m0), type(other)
    with pytest.raises(ValueError, match=r"state must have shape \(24,\)"):
        fresh().compute(1.234, wide[:46:2])
    for shape in [(1, 24), (24, 1)]:   # 24 contiguous entries, but not the shape (24,)
        with pytest.raises(ValueError, match=r"state must have shape \(24,\), got shape \(" + str(shape[0])):
            fresh().compute(1.234, s.reshape(shape))


class _Sub(np.ndarray):
    """An ndarray subclass: read by the general conversion, not the exact-type path."""


def _unaligned(a: np.ndarray) -> np.ndarray:
    """A float64 array holding ``a``'s entries at an odd address (NumPy flags it unaligned)."""
    buf = bytearray(a.nbytes + 1)
    out = np.frombuffer(buf, dtype=np.float64, count=a.size, offset=1).reshape(a.shape)
    out[...] = a
    assert not out.flags.aligned
    return out


def test_the_returned_moment_is_a_new_float64_array_of_its_own():
    # compute's moment is built from NumPy's array type and float64 descriptor looked up once:
    # an exact, writeable, C-contiguous float64 ndarray of shape (3,) that owns its buffer,
    # a new one each call (writing into one changes neither the next nor the controller).
    c = oq.OffsetController(oq.Params.paper(), oq.Circle(3.0, 0.3))
    _, m1 = c.compute(1.0, S, advance=False)
    _, m2 = c.compute(1.0, S, advance=False)
    for m in (m1, m2):
        assert type(m) is np.ndarray and m.dtype == np.float64 and m.shape == (3,)
        assert m.flags.c_contiguous and m.flags.writeable and m.flags.owndata
    assert m1 is not m2 and np.array_equal(m1, m2)
    m1[:] = 7.0
    assert np.array_equal(c.compute(1.0, S, advance=False)[1], m2) and not np.array_equal(m1, m2)


def test_every_layout_of_a_small_array_gives_the_same_step():
    # Every layout of the same numbers (a subclass, unaligned, strided, non-native byte order,
    # a list, a NumPy scalar thrust, a Fortran-ordered batch) is read by the general
    # conversion (numpy's typed path, or a conversion): the same step to the bit. Shapes are
    # checked the same way.
    s = np.asarray(S, dtype=float)
    f, m = P.hover_input()
    m = np.asarray(m, dtype=float) + np.array([1e-3, -2e-3, 3e-4])
    x0 = oq.step(P, s, f, m, 1e-3)
    wide = np.zeros(6)
    wide[::2] = m
    for mm in (m.view(_Sub), _unaligned(m), wide[::2], m.astype(">f8"), list(m)):
        assert np.array_equal(oq.step(P, s, f, mm, 1e-3), x0), type(mm)
    for ss in (s.view(_Sub), _unaligned(s)):
        assert np.array_equal(oq.step(P, ss, f, m, 1e-3), x0), type(ss)
    assert np.array_equal(oq.step(P, s, np.float64(f), m, 1e-3), x0)
    two = np.stack([s, s])
    want = oq.step(P, two, f, m, 1e-3)
    assert np.array_equal(want[0], x0) and np.array_equal(want[1], x0)
    for tt in (np.asfortranarray(two), _unaligned(two), two.view(_Sub)):
        assert np.array_equal(oq.step(P, tt, f, m, 1e-3), want), type(tt)
    with pytest.raises(ValueError, match="moment"):
        oq.step(P, s, f, m[:2], 1e-3)
    with pytest.raises(ValueError, match="state"):
        oq.step(P, s[:23], f, m, 1e-3)
