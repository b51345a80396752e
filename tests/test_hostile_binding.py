"""Hostile-user finds of session 3 in the binding's area (issue 14 follow-up): what a Python
trajectory claims about itself is checked, malformed claims and bad arguments are refused
with the field named, values print compactly, bools are never reals, MinSnap compares by
value, and a controller in a reference cycle is freed by the garbage collector."""

from __future__ import annotations

import gc
import math
import re
import weakref

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core
from offsetquad.linear import MAX_ORBIT_SAMPLES, period_dt

P = oq.Params()
CIRCLE = oq.Circle()  # radius 3 m, 0.3 Hz: period 1/0.3 s
TRUE_PERIOD = 1.0 / 0.3


class PyCircle:
    """The native circle as a Python trajectory, claiming `period` (or other attributes)."""

    def __init__(self, **claims):
        self.__dict__.update(claims)

    def derivatives(self, t):
        return CIRCLE.derivatives(t)


# --- a Python trajectory's period is checked against its derivatives --------------------------

@pytest.mark.parametrize("factor", [0.9, 0.5, 2.0 / 3.0, 1.5])
def test_a_false_period_is_refused_by_the_exact_variant(factor):
    """The exact map of a periodic reference solves one period: a wrong period would solve
    another problem silently. x(t + P) - x(t) is O(radius) for these factors (none is a
    multiple of the true period)."""
    with pytest.raises(ValueError, match=r"trajectory\.period must be the reference's period"):
        oq.OffsetController(P, PyCircle(period=factor * TRUE_PERIOD), variant="exact")


def test_a_false_period_is_refused_by_floquet():
    c = oq.OffsetController(P, PyCircle(period=0.9 * TRUE_PERIOD))
    with pytest.raises(ValueError, match=r"trajectory\.period"):
        oq.linear.floquet(P, c, dt=0.9 * TRUE_PERIOD / 100)


def test_the_true_period_gives_the_native_exact_reference():
    """The check accepts the true period (and its double: periodic with 2P too), and the
    solve then is the native circle's: same derivatives at the same sample times, so the
    same Newton iterations, bit for bit."""
    native = oq.OffsetController(P, CIRCLE, variant="exact")
    py = oq.OffsetController(P, PyCircle(period=TRUE_PERIOD), variant="exact")
    oq.OffsetController(P, PyCircle(period=2 * TRUE_PERIOD), variant="exact")
    for t in (0.0, 0.7, 2.9):
        np.testing.assert_array_equal(py.reference_state(t), native.reference_state(t))


# --- malformed claims are refused, not dropped ------------------------------------------------

@pytest.mark.parametrize("claims, exc, match", [
    ({"period": -1.0}, ValueError, r"trajectory\.period must be finite and > 0, got -1"),
    ({"period": math.inf}, ValueError, r"trajectory\.period must be finite and > 0, got inf"),
    ({"period": "3"}, TypeError, r"trajectory\.period must be a real number, got str"),
    ({"period": True}, TypeError, r"trajectory\.period must be a real number, got bool"),
    ({"rest_interval": "ab"}, TypeError, r"trajectory\.rest_interval must be a pair \(t0, t1\)"),
    ({"rest_interval": (1.0, 0.0)}, ValueError, r"trajectory\.rest_interval must be finite times .*got \(1, 0\)"),
    ({"rest_interval": (0.0, math.nan)}, ValueError, r"trajectory\.rest_interval must be finite times"),
    ({"rest_interval": (0.0, "1")}, TypeError, r"trajectory\.rest_interval\[1\] must be a real number"),
    ({"duration": -2.0}, ValueError, r"trajectory\.duration must be finite times .*got \(0, -2\)"),
    ({"duration": [1.0]}, TypeError, r"trajectory\.duration must be a real number"),
], ids=lambda v: repr(v)[:40])
def test_malformed_claims_are_refused(claims, exc, match):
    """Every controller that takes the trajectory reads the claims once and refuses a bad
    one (they used to be dropped, and the exact variant then said the reference was neither
    periodic nor at rest)."""
    for variant in ("paper", "exact"):
        with pytest.raises(exc, match=match):
            oq.OffsetController(P, PyCircle(**claims), variant=variant)
    with pytest.raises(exc, match=match):
        oq.ZeroOffsetController(P, PyCircle(**claims))


def test_claims_may_be_methods_and_a_raising_one_propagates():
    class Raises(PyCircle):
        def period(self):
            raise RuntimeError("no period today")

    oq.OffsetController(P, PyCircle(period=lambda: TRUE_PERIOD), variant="exact")
    with pytest.raises(RuntimeError, match="no period today"):
        oq.OffsetController(P, Raises())


# --- period_dt and floquet's cap ----------------------------------------------------------------

@pytest.mark.parametrize("period, dt, exc", [
    (0.0, 1e-3, ValueError), (-1.0, 1e-3, ValueError), (math.nan, 1e-3, ValueError),
    (1.0, 0.0, ValueError), (1.0, -1e-3, ValueError), (1.0, math.inf, ValueError),
    (True, 1e-3, TypeError), (1.0, "1e-3", TypeError), (1.0, None, TypeError),
    (1.0, 1.0 / (10 * MAX_ORBIT_SAMPLES), ValueError),
])
def test_period_dt_refuses_bad_arguments(period, dt, exc):
    with pytest.raises(exc, match="period|dt"):
        period_dt(period, dt)


def test_period_dt_divides_the_period():
    """The nearest whole number of samples: 1/0.3 s at 2 ms is 1667 samples (1666.67 rounded)."""
    dt = period_dt(TRUE_PERIOD, 2e-3)
    assert dt == TRUE_PERIOD / 1667
    assert period_dt(1.0, 5.0) == 1.0  # at least one sample


def test_floquet_cap_message_says_what_the_cap_is_and_what_to_change():
    c = oq.OffsetController(P, CIRCLE)
    with pytest.raises(ValueError) as e:
        oq.linear.floquet(P, c, dt=TRUE_PERIOD / (2 * MAX_ORBIT_SAMPLES))
    msg = str(e.value)
    assert "more than 1e7 samples" in msg and "larger dt" in msg and "whole number" not in msg


# --- MinSnap: blame, compact values, bools, equality --------------------------------------------

def test_min_snap_huge_points_blame_the_points_compactly():
    with pytest.raises(ValueError) as e:
        oq.MinSnap([[0, 0, 0], [1e308, 0, 0], [0, 1e308, 0]], [0.0, 1.0, 2.0])
    msg = str(e.value)
    assert msg.startswith("points must be") and "1e308" in msg and len(msg) < 200


def test_errors_print_huge_numbers_compactly():
    """Rust's f64 Display writes 1e300 with 301 digits; errors use the exponent form."""
    with pytest.raises(ValueError) as e:
        oq.Params(cable_length=-1e300)
    assert "got -1e300" in str(e.value)
    with pytest.raises(ValueError) as e:
        oq._core.as_int("n", 10**400, 0, 5)
    assert "an int of 1329 bits" in str(e.value) and len(str(e.value)) < 100


def test_min_snap_rest_must_be_a_bool():
    pts, ts = [[0, 0, 0], [1, 0, 0], [2, 1, 0]], [0.0, 1.0, 2.0]
    with pytest.raises(TypeError, match=r"rest must be a bool, got str 'no'"):
        oq.MinSnap(pts, ts, rest="no")
    with pytest.raises(TypeError, match=r"rest must be a bool, got int 1"):
        oq.MinSnap(pts, ts, rest=1)
    assert not oq.MinSnap([*pts, [3, 0, 0]], [*ts, 3.0], rest=np.bool_(False)).rest


def test_min_snap_and_trajectories_compare_by_value():
    pts, ts = [[0, 0, 0], [1, 0, 0], [2, 1, 0]], [0.0, 1.0, 2.0]
    a, b = oq.MinSnap(pts, ts), oq.MinSnap(np.array(pts, float), np.array(ts))
    assert a == b and hash(a) == hash(b)
    assert a != oq.MinSnap(pts, [0.0, 1.0, 3.0]) and a != oq.MinSnap(pts, ts, order=5)
    assert oq.Circle() == oq.Circle(radius=3.0) and oq.Circle() != oq.Circle(radius=2.0)
    assert oq.Circle(frequency=0.0) != oq.Hover() and a != "MinSnap"
    assert len({oq.Circle(), oq.Circle(), oq.Hover()}) == 2


PTS = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 1.0, 0.0]]


@pytest.mark.parametrize("call", [
    lambda: oq.MinSnap([[True, 0.0, 0.0], *PTS[1:]], [0.0, 1.0, 2.0]),
    lambda: oq.MinSnap([[np.True_, 0.0, 0.0], *PTS[1:]], [0.0, 1.0, 2.0]),
    lambda: oq.MinSnap([np.array([True, False, True]), *PTS[1:]], [0.0, 1.0, 2.0]),
    lambda: oq.MinSnap(PTS, [0, True, 2]),
    lambda: oq.MinSnap.through(PTS, True, 1.0),
    lambda: oq.Fourier(1.0, [0, 0, 0], [[True, 0, 0]], [[0, 0, 0]]),
    lambda: oq.Params(inertia=[True, 1e-3, 1e-3]),
    lambda: oq.Params(offset=(0.0, False, 0.0)),
    lambda: oq.Lissajous(center=[0, True, 0]),
    lambda: oq.Gains(kx=[2, 2, True]),
    lambda: oq.energy(P, [*oq.paper_initial_state()[:23], True]),
    lambda: oq.step(P, oq.paper_initial_state(), 10.0, [True, 0.0, 0.0], 0.01),
    lambda: oq.linearize(P, oq.paper_initial_state(), 10.0, [0.0, True, 0.0]),
], ids=["minsnap-point", "minsnap-np-bool", "minsnap-bool-row", "minsnap-time", "through", "fourier",
        "inertia", "offset", "lissajous", "gains", "state", "moment", "linearize-moment"])
def test_bools_are_never_reals(call):
    """NumPy reads [True, 2] as the integers [1, 2]: every real-valued argument refuses a bool
    anywhere in it (a list entry, a NumPy bool scalar, a bool row)."""
    with pytest.raises(TypeError, match="bool"):
        call()


# --- a controller in a reference cycle is collected ---------------------------------------------

@pytest.mark.parametrize("kind", ["offset", "zero", "load-attitude"])
def test_a_controller_in_a_cycle_is_freed(kind):
    """A Python trajectory (or reference) that holds its own controller forms a cycle through
    the native object; without __traverse__/__clear__ it would never be freed."""

    class Traj(PyCircle):
        def __call__(self, t):
            return (np.array([0.0, 0.0, -1.0]), np.zeros(3), np.zeros(3))

    obj = Traj()
    if kind == "offset":
        obj.controller = oq.OffsetController(P, obj)
    elif kind == "zero":
        obj.controller = oq.ZeroOffsetController(P, obj)
    else:
        obj.controller = oq.LoadAttitudeController(P, obj)
    alive = weakref.ref(obj)
    del obj
    gc.collect()
    assert alive() is None


# ---- session 4 review: overflowed rotor commands, in-place buffers of the wrong layout


def test_an_overflowing_rotor_command_saturates_instead_of_giving_nan():
    r = oq.Rotors.quad_x(arm_length=0.2, thrust_max=3.0, yaw_coeff=0.02)
    for moment in ([0.0, 0.0, 1e308], [1e308, 0.0, 0.0], [0.0, -1e308, 1e308]):
        thrusts, saturated = r.allocate(5.0, moment)
        # The collective part fits (5 N over 4 rotors of 3 N) and has priority, so it is kept
        # (to the rounding of a few additions of 1.25-sized terms); what is left of the huge
        # moment is scaled into the limits, and a part that overflowed to ±inf cannot fit at
        # all, so it is dropped.
        assert saturated and np.isfinite(thrusts).all(), (moment, thrusts)
        assert (thrusts >= 0.0).all() and (thrusts <= 3.0).all(), (moment, thrusts)
        assert abs(thrusts.sum() - 5.0) <= 8 * np.finfo(float).eps * 5.0, (moment, thrusts)
    assert np.array_equal(r.allocate(5.0, [0.0, 0.0, 1e308])[0], np.full(4, 1.25))   # yaw: ±inf
    for thrust, moment in ((float("nan"), [0.0, 0.0, 0.0]), (5.0, [0.0, float("inf"), 0.0])):
        with pytest.raises(ValueError, match="thrust must be finite|moment\\[1\\] must be finite"):
            r.allocate(thrust, moment)


@pytest.mark.parametrize("layout", ["fortran", "float32", "int"])
def test_in_place_batch_buffers_must_be_c_ordered_float64(layout):
    p = oq.Params.paper()
    x = np.stack([oq.hover_state(p, yaw=0.1 * i) for i in range(3)])
    bad = {"fortran": np.asfortranarray(x), "float32": x.astype(np.float32), "int": x.astype(int)}[layout]
    before = bad.copy()
    with pytest.raises(ValueError, match="states must be (C-contiguous )?(a )?float64"):
        _core.step_inplace(p, bad, 5.0, np.zeros(3), 1e-3)
    with pytest.raises(ValueError, match="states must be (C-contiguous )?(a )?float64"):
        _core.ExternalBatch(3).step(p, bad, np.full(3, 5.0), np.zeros((3, 3)), 1e-3)
    assert np.array_equal(bad, before), "a refused buffer is not written"


def test_rotor_mix_and_wrench_refuse_overflow_instead_of_returning_inf():
    r = oq.Rotors.quad_x(arm_length=0.2, thrust_max=3.0, yaw_coeff=0.02)
    with pytest.raises(ValueError, match="moment .*do not overflow"):
        r.mix(5.0, [0.0, 0.0, 1e308])
    with pytest.raises(ValueError, match="thrusts .*does not overflow"):
        r.wrench([1e308] * 4)
    # Ordinary commands: mix and wrench are inverse (independent of the limits).
    t = r.mix(5.0, [0.01, -0.02, 0.003])
    f, m = r.wrench(t)
    assert abs(f - 5.0) <= 1e-14 * 5 and np.allclose(m, [0.01, -0.02, 0.003], rtol=0, atol=1e-15)


# --- messages of the "<field> must be <expected>, got <value>" template read as sentences ----------

def test_overflow_and_sampling_messages_read_as_sentences():
    """One phrase per kind of refusal, at every place that raises it: a step that overflows (the
    single step, a batch row, the hybrid step), a floquet sample time that does not divide the
    period, a spectrum at a non-finite frequency. Each names the field and what it must be."""
    p = oq.Params.paper()
    s = oq.hover_state(p)
    overflowing = [
        ("step", lambda: oq.step(p, s, 1e308, np.zeros(3), 1e-3)),
        ("step of system 1", lambda: oq.step(p, np.stack([s, s]), np.array([5.0, 1e308]), np.zeros(3), 1e-3)),
        ("state after the step", lambda: oq.hybrid_step(p, s, "taut", 1e308, np.zeros(3), 1e-3)),
    ]
    for field, call in overflowing:
        with pytest.raises(ValueError) as e:
            call()
        assert str(e.value).startswith(f"{field} must be finite (the step overflowed"), str(e.value)
    # A derivative or a tension that overflows is named as such, not as a step.
    for what, call in [("derivative", lambda: oq.derivative(p, np.stack([s, s]), 5.6, np.full((2, 3), 1e308))),
                       ("tension", lambda: oq.tension(p, np.stack([s, s]), 5.6, np.full((2, 3), 1e308)))]:
        with pytest.raises(ValueError) as e:
            call()
        assert str(e.value).startswith(f"{what} of system 0 must be finite (the {what} overflowed"), str(e.value)
    with pytest.raises(ValueError, match=r"^dt must be a whole fraction of the period \(3\.33"):
        oq.linear.floquet(p, oq.OffsetController(p, CIRCLE), dt=1.1e-3)
    w = oq.Wind.dryden([3.0, 0.0, 0.0], [1.0, 1.0, 1.0], [40.0, 20.0, 10.0], seed=1)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match=r"^omega must be finite \(rad/s\), got"):
            w.psd(1, bad)
    assert math.isfinite(w.psd(1, 1e300)) and w.psd(0, -2.0) == w.psd(0, 2.0)  # even in omega


# --- a run that fails after its first sample says when and keeps what it computed ------------

def _hover_input(p):
    return (p.quad_mass + p.load_mass) * p.gravity, p.load_mass * p.gravity * np.cross(p.offset, [0, 0, 1])


class _FailingCircle:
    """The native circle as a Python trajectory that, from t > 0.5 s, returns NaN or raises."""

    def __init__(self, how):
        self.how = how

    def derivatives(self, t):
        if t > 0.5 and self.how == "nan":
            return np.full((7, 3), np.nan)
        if t > 0.5:
            raise KeyError("trajectory table ended")
        return CIRCLE.derivatives(t)


def _failing_runs(p):
    """Every kind of failure after the first sample: (name, simulate's keyword arguments, the
    exception type, the same run's arguments that do not fail)."""
    f0, m0 = _hover_input(p)

    def nan_after(t, s):
        return (np.nan if t > 0.5 else f0), m0

    def raise_after(t, s):
        if t > 0.5:
            raise KeyError("controller table ended")
        return f0, m0

    def steady(t, s):
        return f0, m0

    hover = dict(initial_state=oq.hover_state(p))
    return [
        ("python controller output NaN", dict(controller=nan_after, **hover), oq.DivergenceError, dict(controller=steady, **hover)),
        ("python controller raises", dict(controller=raise_after, **hover), KeyError, dict(controller=steady, **hover)),
        ("python trajectory returns NaN", dict(controller=oq.OffsetController(p, _FailingCircle("nan"))),
         oq.DivergenceError, dict(controller=oq.OffsetController(p, CIRCLE))),
        ("python trajectory raises", dict(controller=oq.OffsetController(p, _FailingCircle("raise"))), KeyError,
         dict(controller=oq.OffsetController(p, CIRCLE))),
    ]


@pytest.mark.parametrize("case", range(4))
def test_a_run_failing_after_its_first_sample_says_when_and_keeps_its_samples(case):
    """Rule: a run that cannot go on stops with an error that says when and keeps what it
    computed. The kept samples are checked against the same run with a reference/controller
    that does not fail (bit for bit: the run is deterministic and identical up to the failure)."""
    p = oq.Params.paper()
    name, kwargs, exc_type, good = _failing_runs(p)[case]
    with pytest.raises(exc_type) as e:
        oq.simulate(p, duration=1.0, dt=1e-3, warn=False, **kwargs)
    exc = e.value
    said = str(exc) + " ".join(getattr(exc, "__notes__", []))
    assert "t = 0.501 s (step 501)" in said, (name, said)
    res = exc.result
    assert len(res.t) == 501 and res.t[-1] == 0.5, name
    ref = oq.simulate(p, duration=0.5, dt=1e-3, warn=False, **good)
    assert np.array_equal(res.states, ref.states) and np.array_equal(res.thrust, ref.thrust), name


def test_a_controller_failing_at_the_first_sample_is_a_plain_error():
    """Nothing has run at the first sample: the controller's own error, no partial result."""
    p = oq.Params.paper()
    with pytest.raises(ValueError, match=r"^controller output must be finite, got thrust = NaN, moment = \[0, 0, 0\]$"):
        oq.simulate(p, lambda t, s: (np.nan, np.zeros(3)), 1.0, 1e-3, initial_state=oq.hover_state(p), warn=False)
    late = _FailingCircle("raise")
    late.derivatives = lambda t: (_ for _ in ()).throw(KeyError("no table at all"))
    with pytest.raises(KeyError, match="no table at all") as e:
        oq.simulate(p, oq.OffsetController(p, late), 1.0, 1e-3, initial_state=oq.hover_state(p), warn=False)
    assert not hasattr(e.value, "result")


@pytest.mark.parametrize("how", ["nan", "raise"])
def test_simulate_many_keeps_every_system_when_one_fails_after_its_first_sample(how):
    """One system's reference fails at t > 0.5 s: that row stops there (diverged, with the
    time), the other runs to the end, and both equal their runs alone. A Python exception
    keeps its type and carries the whole batch as ``result``."""
    p = oq.Params.paper()
    x0 = oq.paper_initial_state()
    ctrls = [oq.OffsetController(p, _FailingCircle(how)), oq.OffsetController(p, CIRCLE)]
    if how == "nan":
        many = oq.simulate_many(p, ctrls, x0, 1.0, 1e-3, warn=False)
    else:
        with pytest.raises(KeyError, match="trajectory table ended") as e:
            oq.simulate_many(p, ctrls, x0, 1.0, 1e-3, warn=False)
        assert any("result" in n for n in e.value.__notes__)
        many = e.value.result
    assert list(many.diverged) == [True, False] and many.diverged_time[0] == 0.501
    alone = oq.simulate(p, oq.OffsetController(p, CIRCLE), 1.0, 1e-3, warn=False)
    assert np.array_equal(many.states[1], alone.states)
    assert np.array_equal(many.states[0][:501], alone.states[:501]) and np.isnan(many.states[0][501:]).all()



# --- attitude references off their manifold are refused, not silently used -----------------------

def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@pytest.mark.parametrize("rot_d, ok", [
    (np.ones((3, 3)), False), (np.zeros((3, 3)), False), (np.diag([1.0, 1.0, -1.0]), False),
    (2 * _rx(0.3), False), (np.full((3, 3), np.nan), False), (_rx(0.3) * (1 + 2e-6), False),
    (_rx(0.3), True), (_rx(0.3) * (1 + 1e-8), True),    # 1e-8: rounding of a user's own R_d
])
def test_quad_attitude_reference_must_be_a_rotation(rot_d, ok):
    """R_d = ones, zeros, a reflection, a scaled rotation used to give a moment as if it were
    a rotation. max|RᵀR − I| of (1+e) R is 2e + e²: 2e-6 scale is beyond the 1e-6 tolerance,
    1e-8 well within."""
    p = oq.Params.paper()
    z = np.zeros(3)
    c = oq.QuadAttitudeController(p, lambda t: (rot_d, z, z, 5.76))
    if ok:
        f, m = c.compute(0.25, oq.hover_state(p))
        assert f == 5.76 and np.isfinite(m).all()
    else:
        with pytest.raises(ValueError, match=r"^R_d \(the reference at t = 0\.25, rows\) must be a rotation"):
            c.compute(0.25, oq.hover_state(p))


@pytest.mark.parametrize("q_d, q_d_dot, field", [
    ([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], "q_d"), ([0.0, 0.0, -1.0 - 2e-6], [0.0, 0.0, 0.0], "q_d"),
    ([np.nan, 0.0, -1.0], [0.0, 0.0, 0.0], "q_d"), ([0.0, 0.0, -1.0], [0.0, 0.1, 0.5], "q_d_dot"),
    ([0.0, 0.0, -1.0], [0.3, 0.1, 0.0], None), ([0.0, 0.0, -1.0 - 1e-9], [0.3, 0.1, 1e-9], None),
])
def test_load_attitude_reference_must_be_on_the_sphere(q_d, q_d_dot, field):
    """A non-unit q_d used to be normalised silently and a q_d_dot along q_d accepted."""
    p = oq.Params.paper()
    c = oq.LoadAttitudeController(p, lambda t: (np.array(q_d), np.array(q_d_dot), np.zeros(3)))
    if field is None:
        assert np.isfinite(c.compute(0.5, oq.hover_state(p))[1]).all()
    else:
        with pytest.raises(ValueError, match=rf"^{field} \(the reference at t = 0\.5\) must be"):
            c.compute(0.5, oq.hover_state(p))


def test_the_smallest_inertia_bound_is_the_one_the_message_states():
    """The bound is 1e-12 kg m² exactly (it was 1e-3 * 1e-9, printed 1.0000000000000002e-12,
    which refused 1e-12 itself)."""
    assert np.allclose(oq.Params(inertia=(1e-12,) * 3).inertia, 1e-12 * np.eye(3), rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"^inertia must be >= 1e-12 kg m\^2, got smallest principal moment 9e-13$"):
        oq.Params(inertia=(9e-13,) * 3)


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_inputs_that_are_views_of_its_own_states_are_read_before_the_step(threads):
    """A batch's input arrays are borrowed, not copied; one that shares memory with the
    batch's states (here contiguous views of its buffer) must still be read as it was before
    the step overwrote the states: the result equals oq.step on copies."""
    p, n = oq.Params.paper(), 300
    x = np.tile(oq.paper_initial_state(), (n, 1))
    x[:, 0] += 1e-3 * np.arange(n)
    for which in ("thrust", "moment"):
        b = oq.Batch(p, x.copy(), threads=threads)
        flat = b.states.reshape(-1)
        thrust = flat[:n] if which == "thrust" else np.full(n, 5.7)
        moment = flat[:3 * n].reshape(n, 3) if which == "moment" else np.zeros((n, 3))
        assert np.shares_memory(thrust if which == "thrust" else moment, b.states)
        expect = oq.step(p, x, np.array(thrust), np.array(moment), 1e-3)
        b.step(thrust, moment, 1e-3)
        assert np.array_equal(b.states, expect), which
        # and the batch is not left borrowed: the next step works
        b.step(np.full(n, 5.7), np.zeros((n, 3)), 1e-3)


def test_step_inplace_inputs_aliasing_the_scratch_are_read_before_it_is_overwritten():
    """The low-level in-place step copies each chunk's rows into `scratch` before stepping:
    an input that is a view of the scratch must be read as it was (copied first)."""
    p, n = oq.Params.paper(), 300
    x = np.tile(oq.paper_initial_state(), (n, 1))
    scratch = np.zeros((n, 24))
    scratch.reshape(-1)[:n] = 5.7 + 1e-3 * np.arange(n)
    thrust = scratch.reshape(-1)[:n]
    expect = oq.step(p, x, np.array(thrust), np.zeros(3), 1e-3)
    states = x.copy()
    oq._core.step_inplace(p, states, thrust, np.zeros(3), 1e-3, 2, scratch)
    assert np.array_equal(states, expect)


@pytest.mark.parametrize("call", ["batch", "step", "derivative", "tension"])
def test_a_bad_moment_entry_of_a_batch_is_named_by_row_and_component(call):
    """An (N, 3) moment's non-finite entry is moment[i][k] (row, component), not its flat index."""
    p, n = oq.Params.paper(), 8
    x = np.tile(oq.paper_initial_state(), (n, 1))
    m = np.zeros((n, 3))
    m[5, 1] = np.nan
    run = {"batch": lambda: oq.Batch(p, x.copy()).step(5.6, m, 1e-3),
           "step": lambda: oq.step(p, x, 5.6, m, 1e-3),
           "derivative": lambda: oq.derivative(p, x, 5.6, m),
           "tension": lambda: oq.tension(p, x, 5.6, m)}[call]
    with pytest.raises(ValueError, match=r"^moment\[5\]\[1\] must be finite, got NaN"):
        run()


@pytest.mark.parametrize("field", ["params", "controllers", "initial_states"])
@pytest.mark.parametrize("empty", ["list", "array"])
def test_simulate_many_refuses_no_systems_naming_the_field(field, empty):
    """No entries in any of simulate_many's per-system arguments is refused by name, for an
    empty list and an empty array alike (an empty (0, 24) array was called "an empty list")."""
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    args = {"params": p, "controllers": c, "initial_states": oq.paper_initial_state()}
    args[field] = [] if empty == "list" or field != "initial_states" else np.zeros((0, 24))
    want = rf"^{field} must be one or N entries, got 0 entries"
    if field == "initial_states" and empty == "list":     # [] reads as an array of shape (0,)
        want = r"^initial_states must have shape \(24,\) or \(N, 24\), not an empty list or array, got shape \(0,\)"
    with pytest.raises(ValueError, match=want):
        oq.simulate_many(args["params"], args["controllers"], args["initial_states"], 0.1, 1e-3)


@pytest.mark.parametrize("value", [5, None, "abc", np.zeros((7, 3))])
def test_a_trajectory_whose_derivatives_is_not_a_method_is_named(value):
    """`derivatives` is an attribute but not callable: a TypeError naming
    trajectory.derivatives and what it is, when the controller is built (not a bare
    "'int' object is not callable" at the first compute)."""

    class A:
        derivatives = value

    with pytest.raises(TypeError, match=r"^trajectory\.derivatives must be a method derivatives\(t\) -> \(7, 3\), got "):
        oq.OffsetController(oq.Params.paper(), A())


@pytest.mark.parametrize("call", ["Batch", "set_states"])
def test_batch_state_errors_name_the_batch_argument_and_row(call):
    """A bad row of a Batch's states is named by the Batch's own argument (`initial_states[i]`
    for the constructor, `states[i]` for set_states), not by its internal check's call
    ("derivative of system i")."""
    p = oq.Params.paper()
    s = oq.hover_state(p)
    name = "initial_states" if call == "Batch" else "states"
    for row, (cols, value, want) in enumerate([(slice(0, 1), np.nan, r"\[0\]: state\[0\] must be finite, got NaN"),
                                               (slice(6, 9), [0, 0, -2], r"\[1\]: q \(state\[6:9\]\) must be a unit vector"),
                                               (slice(21, 24), 1e200, r"\[2\] must be a state small enough for a finite "
                                                                      r"time derivative .*got max \|entry\| 1e\+200")]):
        x = np.stack([s] * 3)
        x[row, cols] = value
        run = (lambda: oq.Batch(p, x)) if call == "Batch" else (lambda: oq.Batch(p, np.stack([s] * 3)).set_states(x))
        with pytest.raises(ValueError, match="^" + name + want):
            run()


def test_packages_export_no_future_feature_names():
    """`from __future__ import annotations` binds `annotations` in a module: the packages a
    user tab-completes (`oq.`, `oq.envs.`) must not show it."""
    import __future__

    import offsetquad.envs
    for mod in (oq, offsetquad.envs):
        stray = [n for n in dir(mod) if not n.startswith("_") and isinstance(getattr(mod, n), __future__._Feature)]
        assert stray == [], f"{mod.__name__} exports {stray}"


def test_the_envelope_message_prints_the_envelope_given():
    # "left the envelope 2e0 m" for envelope=1.5 (one significant digit; hostile trial helper-75).
    # The paper's start has |x_L| = sqrt(3) m, inside 1.75 m; the circle of radius 3 leaves it.
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    out = oq.simulate_many(p, c, oq.paper_initial_state(), duration=1.0, envelope=1.75, warn=False)
    assert out.diverged[0] and "left the envelope 1.75 m" in out.messages[0], out.messages[0]
    assert re.search(r"\|x_L\| = 1\.\d+ m left", out.messages[0]), out.messages[0]


def _far(x0, r):
    """`x0` with the whole vehicle moved so that |x_L| = r (the load on the x axis)."""
    x = np.array(x0, dtype=float)
    x[0:3] = (r, 0.0, 0.0)
    return x


@pytest.mark.parametrize("cable", ["taut", "hybrid"])
def test_a_start_outside_the_envelope_is_refused_as_an_argument(cable):
    """A start beyond the envelope was stepped and reported as a divergence at step 1 ("left
    the envelope"), which the run did not cause: it is refused, naming the argument (and the
    row in simulate_many), with |x_L| and the envelope. A start inside it still runs."""
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    x0 = oq.paper_initial_state()
    want = r"x_L \(state\[0:3\]\) must be inside the envelope \|x_L\| <= {env} m .*got \|x_L\| = {r} m"
    for env, r in [(1e4, "20000"), (2.5, "3")]:
        far = _far(x0, 2e4 if env == 1e4 else 3.0)
        with pytest.raises(ValueError, match="^initial_state: " + want.format(env=f"{env:g}", r=r)):
            oq.simulate(p, c, 0.01, 1e-3, initial_state=far, envelope=env, cable=cable, warn=False)
        rows = np.stack([x0, far, x0])
        with pytest.raises(ValueError, match=r"^initial_states\[1\]: " + want.format(env=f"{env:g}", r=r)):
            oq.simulate_many(p, c, rows, 0.01, 1e-3, envelope=env, cable=cable, warn=False)
        with pytest.raises(ValueError, match="^initial_states: " + want.format(env=f"{env:g}", r=r)):
            oq.simulate_many(p, c, far, 0.01, 1e-3, envelope=env, cable=cable, warn=False)
    # A start just inside (1 mm, more than one step of 1 ms moves the load from rest) runs.
    out = oq.simulate(p, c, 1e-3, 1e-3, initial_state=_far(x0, 2.0), envelope=2.001, cable=cable, warn=False)
    assert len(out.t) == 2 and np.linalg.norm(out.x_load[0]) == 2.0


# -- an empty input is said to be empty, on every shape check of the Python layer -----------------

def _empty_refusals():
    from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv
    env, vec = OffsetQuadLoadEnv(), OffsetQuadLoadVectorEnv(num_envs=2)
    env.reset(seed=0)
    vec.reset(seed=0)
    batch = oq.Batch(oq.Params(), np.stack([oq.paper_initial_state()] * 2))
    return {
        "unpack": ("state", lambda: oq.unpack([])),
        "Batch": ("initial_states", lambda: oq.Batch(oq.Params(), [])),
        "Batch.set_states": ("states", lambda: batch.set_states(np.zeros((0, 24)))),
        "env initial_state": ("initial_state", lambda: OffsetQuadLoadEnv(initial_state=[])),
        "env reset state": ('options["state"]', lambda: env.reset(options={"state": []})),
        "env action": ("action", lambda: env.step([])),
        "vector env reset state": ('options["state"]', lambda: vec.reset(options={"state": []})),
        "vector env action": ("action", lambda: vec.step(np.zeros((0, 4)))),
    }


@pytest.mark.parametrize("member", list(_empty_refusals()))
def test_an_empty_input_is_refused_as_empty_naming_the_argument(member):
    name, call = _empty_refusals()[member]
    with pytest.raises(ValueError) as info:
        call()
    said = str(info.value)
    assert said.startswith(f"{name} must have shape "), said
    assert "not an empty list or array, got shape (0" in said, said


def test_the_mujoco_bridge_names_the_non_finite_entry():
    import mujoco  # a test extra

    from offsetquad import mjcf
    p = oq.Params.paper()
    model = mjcf.build_model(p)
    data = mujoco.MjData(model)
    s = oq.paper_initial_state()
    s[14] = math.nan
    for call in (lambda: mjcf.to_mujoco(p, model, data, s), lambda: mjcf.rollout(p, s, 1.0, np.zeros(3), 0.01)):
        with pytest.raises(ValueError, match=re.escape("s must be a finite (24,) taut state, got s[14] = nan")):
            call()
