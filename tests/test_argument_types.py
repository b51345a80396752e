"""The guide's rule 4 for the arguments the binding types itself (trial finding B6: pyo3's
"'None' is not an instance of 'Params'" named the argument only in a note that ``str(e)``
does not show): a wrong type is a TypeError whose message names the argument, the type it
must have and the type it got, for every native function and option of the class (params,
controller, model, gains, bool and string options).

Independent of the implementation: each case states the argument's name, what it must be and
the type of the value given, from the public signatures (``_core.pyi``)."""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core

P = oq.Params()
S = oq.paper_initial_state()
XS = oq.to_slack(P, S)
M0 = np.zeros(3)


def c_o(**kw):
    return oq.OffsetController(P, oq.Circle(), **kw)


def c_z(**kw):
    return oq.ZeroOffsetController(P, oq.Circle(), **kw)


def load_att(**kw):
    return oq.LoadAttitudeController(P, lambda t: ([0, 0, -1], [0, 0, 0], [0, 0, 0]), **kw)


def quad_att(**kw):
    return oq.QuadAttitudeController(P, lambda t: (np.eye(3), M0, M0, 20.0), **kw)


#: `params` first: every function of a state, the controllers, the analyses, the runs.
PARAMS_CALLS = {
    "derivative": lambda p: oq.derivative(p, S, 20.0, M0),
    "step": lambda p: oq.step(p, S, 20.0, M0, 1e-3),
    "tension": lambda p: oq.tension(p, S, 20.0, M0),
    "energy": lambda p: oq.energy(p, S),
    "quad_position": lambda p: oq.quad_position(p, S),
    "quad_velocity": lambda p: oq.quad_velocity(p, S),
    "linear_momentum": lambda p: oq.linear_momentum(p, S),
    "angular_momentum": lambda p: oq.angular_momentum(p, S),
    "hover_state": lambda p: oq.hover_state(p),
    "slack_derivative": lambda p: oq.slack_derivative(p, XS, 20.0, M0),
    "step_slack": lambda p: oq.step_slack(p, XS, 20.0, M0, 1e-3),
    "to_slack": lambda p: oq.to_slack(p, S),
    "to_taut": lambda p: oq.to_taut(p, XS),
    "impact": lambda p: oq.impact(p, XS),
    "slack_energy": lambda p: oq.slack_energy(p, XS),
    "hybrid_step": lambda p: oq.hybrid_step(p, S, "taut", 20.0, M0, 1e-3),
    "linearize": lambda p: oq.linearize(p, S, 20.0, M0),
    "step_jacobian": lambda p: oq.step_jacobian(p, S, 20.0, M0, 1e-3),
    "closed_loop_jacobian": lambda p: oq.closed_loop_jacobian(p, c_o(), 0.0, S, 1e-3),
    "closed_loop_eigenvalues": lambda p: oq.closed_loop_eigenvalues(p, c_o(), 1e-3),
    "floquet": lambda p: oq.floquet(p, c_o(), 1e-2),
    "simulate": lambda p: oq.simulate(p, c_o(), 0.01, 1e-3, S),
    "simulate_many": lambda p: oq.simulate_many(p, [c_o()], S, 0.01, 1e-3),
    "OffsetController": lambda p: oq.OffsetController(p, oq.Circle()),
    "ZeroOffsetController": lambda p: oq.ZeroOffsetController(p, oq.Circle()),
    "LoadAttitudeController": lambda p: oq.LoadAttitudeController(p, lambda t: None),
    "QuadAttitudeController": lambda p: oq.QuadAttitudeController(p, lambda t: None),
}

#: (case, call, argument name, what the message must say it must be, the given type's name)
CASES = [(f"{name}-params-{type(bad).__name__}", (lambda f, b: lambda: f(b))(f, bad), "params", "Params",
          type(bad).__name__)
         for name, f in PARAMS_CALLS.items() for bad in (None, "p")]
CASES += [
    # the controller of the analyses
    ("closed_loop_jacobian-controller", lambda: oq.closed_loop_jacobian(P, lambda t, s: None, 0.0, S, 1e-3),
     "controller", "OffsetController", "function"),
    ("closed_loop_eigenvalues-controller", lambda: oq.closed_loop_eigenvalues(P, None, 1e-3),
     "controller", "OffsetController", "NoneType"),
    ("floquet-controller", lambda: oq.floquet(P, lambda t, s: None, 1e-2), "controller", "OffsetController",
     "function"),
    ("floquet-attitude-controller", lambda: oq.floquet(P, load_att(), 1e-2), "controller", "OffsetController",
     "LoadAttitudeController"),
    # the controllers' options
    ("C_O-variant", lambda: c_o(variant=1), "variant", "str", "int"),
    ("C_O-w2", lambda: c_o(w2=2.0), "w2", "str", "float"),
    ("C_Z-w2", lambda: c_z(w2=b"previous"), "w2", "str", "bytes"),
    ("C_O-hold_compensation", lambda: c_o(hold_compensation=1), "hold_compensation", "bool", "int"),
    ("C_Z-hold_compensation", lambda: c_z(hold_compensation="yes"), "hold_compensation", "bool", "str"),
    ("LoadAttitude-hold_compensation", lambda: load_att(hold_compensation=0), "hold_compensation", "bool", "int"),
    ("QuadAttitude-hold_compensation", lambda: quad_att(hold_compensation=[]), "hold_compensation", "bool",
     "list"),
    ("C_O-model", lambda: c_o(model="p"), "model", "Params", "str"),
    ("C_Z-model", lambda: c_z(model=1.0), "model", "Params", "float"),
    ("LoadAttitude-model", lambda: load_att(model=oq.Gains()), "model", "Params", "Gains"),
    ("C_O-gains", lambda: c_o(gains=P), "gains", "Gains", "Params"),
    ("compute-advance", lambda: c_o().compute(0.0, S, advance="no"), "advance", "bool", "str"),
    ("compute-advance-int", lambda: c_z().compute(0.0, S, None, 0), "advance", "bool", "int"),
    ("attitude-compute-advance", lambda: quad_att().compute(0.0, S, advance=1), "advance", "bool", "int"),
    # the string and bool options of the functions
    ("hybrid_step-mode", lambda: oq.hybrid_step(P, S, 1, 20.0, M0, 1e-3), "mode", "str", "int"),
    ("check_state-project", lambda: _core.check_state(S, project="yes"), "project", "bool", "str"),
    ("simulate-cable", lambda: oq.simulate(P, c_o(), 0.01, 1e-3, S, cable=1), "cable", "str", "int"),
    ("simulate-initial_mode", lambda: oq.simulate(P, c_o(), 0.01, 1e-3, S, initial_mode=0),
     "initial_mode", "str", "int"),
    ("simulate-diagnostics", lambda: oq.simulate(P, c_o(), 0.01, 1e-3, S, diagnostics="yes"), "diagnostics",
     "bool", "str"),
    ("simulate_many-cable", lambda: oq.simulate_many(P, [c_o()], S, 0.01, 1e-3, cable=1.5), "cable", "str",
     "float"),
    ("simulate_many-diagnostics", lambda: oq.simulate_many(P, [c_o()], S, 0.01, 1e-3, diagnostics=1),
     "diagnostics", "bool", "int"),
    # integer and class arguments of the vehicle models and the vector env's native stepper
    ("Wind.psd-axis-str", lambda: oq.Wind.dryden([1.0, 0, 0], 0.5, 10.0).psd("x", 1.0), "axis", "integer", "str"),
    ("Wind.psd-axis-float", lambda: oq.Wind.dryden([1.0, 0, 0], 0.5, 10.0).psd(1.5, 1.0), "axis", "integer",
     "float"),
    ("EnvStepper-params", lambda: _core.EnvStepper(None, oq.Circle(), 1e-2, 10, 5.7, M0, 20.0), "params",
     "Params", "NoneType"),
    ("Drag.forces-p-int", lambda: oq.Drag(quad_linear=0.1).forces(5, S, M0), "p", "Params", "int"),
    ("Drag.forces-p-None", lambda: oq.Drag(quad_linear=0.1).forces(None, S, M0), "p", "Params", "NoneType"),
    ("rotors_step-rotors", lambda: _core.rotors_step(None, None, np.ones(1), np.zeros((1, 3)), 1e-3), "rotors",
     "Rotors", "NoneType"),
    ("EnvStepper-trajectory", lambda: _core.EnvStepper(P, lambda t: None, 1e-2, 10, 5.7, M0, 20.0),
     "trajectory", "trajectory", "function"),
]


@pytest.mark.parametrize("call, name, expected, given", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_wrong_type_names_the_argument_what_it_must_be_and_what_it_got(call, name, expected, given):
    with pytest.raises(TypeError) as e:
        call()
    msg = str(e.value)
    assert msg.startswith(name), msg  # "<name> must be ..."
    assert expected in msg, msg
    assert f"got {given}" in msg, msg


@pytest.mark.parametrize("make", [c_o, c_z, load_att, quad_att])
def test_the_default_options_still_read_as_before(make):
    """Omitted and None options are the defaults (None means "the default" in the API);
    the bools and names given are read back (not their truthiness)."""
    c = make()
    assert c.hold_compensation is False or make is c_o
    if make in (c_o, c_z):
        assert c.w2 == "previous"
        assert make(w2=None).w2 == "previous"
        assert make(w2="estimate").w2 == "estimate"
    assert make(hold_compensation=np.bool_(True)).hold_compensation is True
    assert make(hold_compensation=False).hold_compensation is False


def test_an_unknown_option_string_is_still_the_value_error_listing_the_choices():
    with pytest.raises(ValueError, match=r"variant must be 'paper' or 'exact', got 'bogus'"):
        c_o(variant="bogus")
    with pytest.raises(ValueError, match="mode"):
        oq.hybrid_step(P, S, "limp", 20.0, M0, 1e-3)


def test_compute_reads_advance_as_a_bool():
    """advance=False evaluates without advancing the memory: a second call gives the same
    output as the first; advance=True (and np.bool_) moves it (the memory's own test is in
    test_controller_memory.py; here only that the flag is read)."""
    c = c_o()
    a = c.compute(0.0, S, 1e-3, advance=False)
    b = c.compute(0.0, S, 1e-3, advance=np.bool_(False))
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    assert c.memory == c_o().memory


def test_a_bad_trajectory_lists_every_native_trajectory_class():
    """Trial finding B19: the list lacked MinSnap."""
    with pytest.raises(TypeError) as e:
        oq.OffsetController(P, None)
    for cls in ("Circle", "Hover", "Lissajous", "Fourier", "MinSnap"):
        assert cls in str(e.value)
    assert "got NoneType" in str(e.value)


@pytest.mark.parametrize("axis", [-1, 3])
def test_a_psd_axis_out_of_range_is_a_value_error_naming_it(axis):
    with pytest.raises(ValueError, match=rf"axis must be an integer in \[0, 2\], got {axis}"):
        oq.Wind.dryden([1.0, 0, 0], 0.5, 10.0).psd(axis, 1.0)


@pytest.mark.parametrize("shape", [(2, 2), (3, 1, 2), (1,), (0,)])
def test_position_of_an_array_of_times_keeps_its_shape(shape):
    """Trial finding B22: a 2-D t was flattened to (4, 3); now t.shape + (3,), each entry
    the position at that time (compared with the scalar calls)."""
    traj = oq.Lissajous()
    t = np.linspace(0.0, 2.0, int(np.prod(shape))).reshape(shape)
    x = traj.position(t)
    assert x.shape == shape + (3,)
    for idx in np.ndindex(*shape):
        assert np.array_equal(x[idx], traj.position(float(t[idx])))
