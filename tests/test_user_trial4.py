"""Findings of the fourth user trial that are fixed: each test fails on main 783db1a
(each names the argument the caller gave, or says a cause once)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import R1

import offsetquad as oq

P = oq.Params.paper()


# --- floquet on a reference the flat map refuses says why, as the controllers do -------------

def test_floquet_on_a_refused_reference_gives_the_controllers_reason():
    # Circle(3 m, 0.6 Hz) with r1: the flat map has no solution at t = 0 (neither its y-solver
    # nor the fallback iteration converges; the NumPy map's 50 passes do not either).
    c = oq.OffsetController(oq.Params(offset=R1), oq.Circle(3.0, 0.6))
    with pytest.raises(ValueError) as compute_error:
        c.reference(0.0)
    with pytest.raises(ValueError) as floquet_error:
        oq.floquet(oq.Params(offset=R1), c, 1 / 600)
    assert "did not converge" in str(floquet_error.value)
    assert str(floquet_error.value) == str(compute_error.value)


# --- a step that overflows blames the step, not the state --------------------------------------

BIG = 1e300       # finite, but the step's forces (and their squares) overflow


@pytest.mark.parametrize("part", ["thrust", "moment", "wind", "external"])
def test_step_external_overflow_does_not_blame_the_states(part):
    s0 = oq.paper_initial_state()
    f, m = P.hover_input()
    kw = dict(thrust=f, moment=m, wind=None, external=None, drag=oq.Drag(quad_linear=0.1))
    kw[part] = {"thrust": BIG, "moment": np.full(3, BIG), "wind": np.full(3, BIG), "external": np.full(9, BIG)}[part]
    with pytest.raises(ValueError) as e:
        oq.step_external(P, np.array([s0, s0]), kw["thrust"], kw["moment"], 1e-3, drag=kw["drag"],
                         wind=kw["wind"], external=kw["external"])
    msg = str(e.value)
    assert msg.startswith("step of system 0 must be finite (the step overflowed"), msg
    assert part in msg and not msg.startswith("states"), msg


# --- Rotors.quad_x names arm_length, the argument the caller gave ------------------------------

@pytest.mark.parametrize("arm", [1e300, 1e40, 1e-200])
def test_quad_x_refuses_an_arm_length_by_its_name(arm):
    # B B^T = diag(4, 2 l^2, 2 l^2, 4 c^2): l^2 (or its fourth power in the rank test)
    # overflows for l >= 1e40 and l^4 underflows beside 1 for l = 1e-200.
    with pytest.raises(ValueError, match=r"^arm_length must be a length, m, ") as e:
        oq.Rotors.quad_x(arm, 10.0, 0.01, 0.0)
    got = re.search(r"got (\S+) \(yaw_coeff = (\S+)\)$", str(e.value))
    assert got and float(got[1]) == arm and float(got[2]) == 0.01, str(e.value)


def test_quad_x_still_takes_ordinary_arms():
    for arm in (0.1, 0.15, 0.5):
        r = oq.Rotors.quad_x(arm, 10.0, 0.01, 0.0)
        # Closed form: the X layout's allocation matrix maps unit thrusts to f = 4, M_z = 0.
        f, moment = r.wrench(np.ones(4))
        assert f == 4.0 and abs(moment[2]) <= 1e-15


def test_rotors_with_huge_positions_are_not_called_collinear():
    pos = np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]]) * 1e50
    with pytest.raises(ValueError) as e:
        oq.Rotors(pos, [1, -1, 1, -1], 10.0, yaw_coeff=0.01)
    assert str(e.value).startswith("positions and yaw_coeff must be sizes"), str(e.value)
    assert "one line" not in str(e.value)


# --- B24: the slack functions name their argument xs -------------------------------------------

def _slack():
    return oq.to_slack(P, oq.paper_initial_state())


SLACK_CALLS = {
    "to_taut": lambda xs: oq.to_taut(P, xs),
    "impact": lambda xs: oq.impact(P, xs),
    "slack_energy": lambda xs: oq.slack_energy(P, xs),
    "step_slack": lambda xs: oq.step_slack(P, xs, 1.0, np.zeros(3), 1e-3),
    "slack_derivative": lambda xs: oq.slack_derivative(P, xs, 1.0, np.zeros(3)),
}


@pytest.mark.parametrize("name", sorted(SLACK_CALLS))
@pytest.mark.parametrize("entry", [3, 12])
def test_slack_functions_name_xs(name, entry):
    xs = _slack()
    xs[entry] = np.nan
    with pytest.raises(ValueError, match=re.escape(f"xs[{entry}] must be finite")):
        SLACK_CALLS[name](xs)
    xs = _slack()
    xs[12] *= 1.5                         # R no longer a rotation
    with pytest.raises(ValueError, match=re.escape("R (xs[12:21]) must be a rotation")):
        SLACK_CALLS[name](xs)
    batch = np.array([_slack(), _slack()])
    batch[1, entry] = np.inf
    with pytest.raises(ValueError, match=re.escape(f"xs[1]: xs[{entry}] must be finite")):
        SLACK_CALLS[name](batch)


def test_hybrid_step_still_names_state():
    xs = _slack()
    xs[3] = np.nan
    with pytest.raises(ValueError, match=re.escape("state[3] must be finite")):
        oq.hybrid_step(P, xs, "slack", 1.0, np.zeros(3), 1e-3)


# --- a failing disturbance callback is described once ------------------------------------------

def test_a_non_finite_disturbance_is_said_once():
    d = oq.Disturbance.callback(lambda t, s: (np.full(3, np.nan), np.zeros(3), np.zeros(3)))
    with pytest.raises(oq.DivergenceError) as e:
        oq.simulate(P, oq.OffsetController(P, oq.Hover()), duration=0.01, disturbance=d)
    msg = str(e.value)
    assert msg.count("disturbance callback") == 1, msg
    assert "force_quad at t = 0 s must be finite" in msg, msg


# --- a Python trajectory's exception says which row and time it was raised for -------------------

class _Raises:
    """A Python trajectory that raises from t = 0.5 s on (at rest before)."""
    period = 10.0

    def derivatives(self, t):
        if t > 0.5:
            raise KeyError("boom")
        return np.zeros((7, 3))


def test_a_python_trajectorys_exception_notes_the_batch_row_and_time():
    b = oq.ControllerBatch(oq.OffsetController(P, _Raises()), 4)
    states = np.array([oq.paper_initial_state()] * 4)
    with pytest.raises(KeyError) as e:
        b.compute(np.array([0.1, 0.2, 0.7, 0.9]), states)      # rows 2 and 3 raise; 2 first
    notes = getattr(e.value, "__notes__", [])
    # The callback computes the reference at row 2's own time: named t[2] (not states[2]).
    assert any("for t[2]: the flat reference at t = 0.7" in n for n in notes), notes


def test_a_python_trajectorys_exception_notes_the_time_in_compute():
    with pytest.raises(KeyError) as e:
        oq.OffsetController(P, _Raises()).compute(0.7, oq.paper_initial_state())
    assert any("t = 0.7" in n for n in getattr(e.value, "__notes__", [])), e.value


# --- __setstate__ of the wrong type names state ------------------------------------------------

@pytest.mark.parametrize("bad", [None, 5, "memory", [1, 2, 3]])
def test_setstate_of_the_wrong_type_names_state(bad):
    c = oq.OffsetController(P, oq.Circle())
    with pytest.raises(TypeError, match=r"^state must be a controller memory as __reduce__ gives it"):
        c.__setstate__(bad)
    with pytest.raises(TypeError, match=r"^state must be a controller memory as __reduce__ gives it, a list"):
        oq.ControllerBatch(c, 2).__setstate__(bad if bad != [1, 2, 3] else 5)


# --- Wind, Drag, Sensing, Disturbance compare by value ------------------------------------------

VEHICLE_OBJECTS = {
    "wind constant": lambda: oq.Wind.constant([1.0, 0.0, 0.0]),
    "wind dryden": lambda: oq.Wind.dryden([1.0, 0.0, 0.0], 0.5, 10.0, seed=3),
    "drag": lambda: oq.Drag(quad_linear=0.1),
    "sensing": lambda: oq.Sensing(noise={"x_load": 0.01}, delay=0.002, seed=2),
    "disturbance sum": lambda: oq.Disturbance.constant(force_quad=[0.1, 0, 0]) + oq.Disturbance.pulse(1.0, 0.5, moment=[0, 0, 0.01]),
}


@pytest.mark.parametrize("name", sorted(VEHICLE_OBJECTS))
def test_vehicle_objects_compare_by_value(name):
    import copy
    import pickle
    a, b = VEHICLE_OBJECTS[name](), VEHICLE_OBJECTS[name]()
    assert a == b and pickle.loads(pickle.dumps(a)) == a and copy.deepcopy(a) == a
    others = [f() for k, f in VEHICLE_OBJECTS.items() if k != name]
    assert all(a != o for o in others)


def test_values_that_differ_compare_unequal():
    assert oq.Wind.dryden([1.0, 0, 0], 0.5, 10.0, seed=3) != oq.Wind.dryden([1.0, 0, 0], 0.5, 10.0, seed=4)
    assert oq.Drag(quad_linear=0.1) != oq.Drag(quad_linear=0.2)
    f = lambda t, s: (np.zeros(3), np.zeros(3), np.zeros(3))      # noqa: E731
    assert oq.Disturbance.callback(f) == oq.Disturbance.callback(f)
    assert oq.Disturbance.callback(f) != oq.Disturbance.callback(lambda t, s: f(t, s))
