"""Session 11, trial 5: user-facing reliability, by defect class.

* A refused flat reference in the Gymnasium envs is its own termination reason,
  "reference_refused", with the controller's message (single env, vector env on its Rust
  stepper and on per-copy controllers, equal to SyncVectorEnv of single envs).
* The refusal message names the cause that applies (non-finite derivatives, free fall,
  heading parallel to the thrust, no convergence with the offset) and no other, everywhere it
  reaches the user (reference, compute, simulate, simulate_many, floquet, sweeps).
* A (1, 24) batch names its row (`states[0]: ...`) like any batch, in every function that
  takes one; hybrid_step's messages name its argument.
* Vectors in every layout NumPy makes (misaligned, strided, negative strides, Fortran,
  read-only, big-endian, float32, int, subclasses, lists, tuples, memoryviews): the result of
  the same values as a plain float64 array, bit for bit, or an error naming the field.
* Sweeps of references the flat map refuses: the serial and the batched path give the same
  records, which say why.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core, sweep
from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv
from offsetquad.envs.offset_quad_load import TERMINATION_REASONS

P = oq.Params.paper()
G = P.gravity
#: A 3 m circle at 0.6 Hz: too fast for the paper's offset at t = 0 (the flat map does not
#: converge there, nor at some later phases); at 0.56 Hz the first refusal is at t = 5 ms.
FAST, LATE = oq.Circle(3.0, 0.6), oq.Circle(3.0, 0.56)
#: The phrase of each cause in the refusal message (exactly one applies in each case below).
CAUSES = {"derivatives": "is not finite", "free_fall": "free fall: the load", "thrust": "free fall (thrust",
          "heading": "is parallel to the thrust", "convergence": "did not converge"}


class Constant:
    """A Python trajectory with the same derivatives at every time (x_L^d at 1 m height)."""

    def __init__(self, accel=(0.0, 0.0, 0.0), order=None, value=None) -> None:
        self.d = np.zeros((7, 3))
        self.d[0, 2] = 1.0
        self.d[2] = accel
        if order is not None:
            self.d[order] = value

    def derivatives(self, t):
        return self.d

    def position(self, t):
        return self.d[0] + 0.0 * np.asarray(t)[..., None]


#: One trajectory per cause (Python trajectories keep the heading e1).
REFUSED = {"derivatives": Constant(order=3, value=(np.nan, 0.0, 0.0)),
           "free_fall": Constant(accel=(0.0, 0.0, -G)),
           "heading": Constant(accel=(5.0, 0.0, -G)),     # ẍ_L + g e3 = 5 e1: thrust along e1 = b1d
           "convergence": FAST}


def assert_says_only(message: str, cause: str) -> None:
    assert "the flat reference at t = " in message, message
    for k, phrase in CAUSES.items():
        assert (phrase in message) == (k == cause), (k, message)


# -- F8: the refusal names its cause ---------------------------------------------------------


@pytest.mark.parametrize("cause", sorted(REFUSED))
@pytest.mark.parametrize("ctrl", [oq.OffsetController, oq.ZeroOffsetController])
def test_the_refusal_names_only_the_cause_that_applies(cause, ctrl):
    c = ctrl(P, REFUSED[cause])
    if cause == "convergence" and ctrl is oq.ZeroOffsetController:
        c.reference_state(0.0)          # no offset: an explicit map, nothing to converge
        return
    with pytest.raises(ValueError) as ref:
        c.reference_state(0.0)
    assert_says_only(str(ref.value), cause)
    assert str(ref.value).startswith("the flat reference at t = 0 must be defined, got none: ")
    with pytest.raises(ValueError) as comp:
        c.compute(0.0, oq.hover_state(P, [0.0, 0.0, 1.0]), 1e-3)
    assert str(comp.value) == str(ref.value)
    with pytest.raises(ValueError) as sim:
        oq.simulate(P, ctrl(P, REFUSED[cause]), 0.01, 1e-3, oq.hover_state(P, [0.0, 0.0, 1.0]))
    assert str(ref.value) in str(sim.value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        many = oq.simulate_many(P, ctrl(P, REFUSED[cause]), oq.hover_state(P, [0.0, 0.0, 1.0])[None], 0.01, 1e-3)
    assert many.diverged[0] and np.isnan(many.diverged_time[0]) and many.messages[0] == str(ref.value)
    assert np.isnan(many.states[0]).all()


def test_the_messages_carry_the_numbers():
    e = lambda traj: pytest.raises(ValueError, oq.OffsetController(P, traj).reference_state, 0.0).value  # noqa: E731
    assert "x_L^(3) = [NaN, 0, 0]" in str(e(REFUSED["derivatives"]))
    assert "ẍ_L^d + g e3 = [0, 0, 0] m/s² (norm 0)" in str(e(REFUSED["free_fall"]))
    assert "b1d = [1, 0, 0] is parallel to the thrust direction b3 = [1, 0, 0]" in str(e(REFUSED["heading"]))
    m = str(e(FAST))
    r = ", ".join(f"{x:g}" for x in P.offset)
    assert f"the flat map with the offset r = [{r}] m did not converge" in m and "after 10 passes" in m


def test_a_refusal_mid_run_keeps_the_cause_and_floquet_says_the_same():
    with pytest.raises(oq.DivergenceError, match=r"diverged at t = 0.005 s .*did not converge") as e:
        oq.simulate(P, oq.OffsetController(P, LATE), 0.05, 1e-3)
    assert_says_only(str(e.value), "convergence")
    with pytest.raises(ValueError) as fl:
        oq.floquet(P, oq.OffsetController(P, FAST), 1 / 600)
    assert_says_only(str(fl.value), "convergence")


# -- F6: the envs ------------------------------------------------------------------------------


def test_termination_reasons_list_the_refusal_after_non_finite():
    assert TERMINATION_REASONS == ("non_finite", "reference_refused", "distance", "tilt", "slack")


@pytest.mark.parametrize("traj", [FAST, REFUSED["free_fall"]], ids=["native", "python"])
def test_the_single_env_ends_on_a_refused_reference_with_the_message(traj):
    env = OffsetQuadLoadEnv(trajectory=traj, initial_state="hover")
    env.reset(seed=0)
    before = env.state.copy()
    want = pytest.raises(ValueError, env.controller.reference_state, 0.0).value
    obs, reward, terminated, truncated, info = env.step(np.zeros(4))
    assert terminated and not truncated and info["failed"]
    assert info["termination"] == "reference_refused" and info["refusal"] == str(want)
    np.testing.assert_array_equal(env.state, before)        # the state is kept, finite
    assert np.isfinite(obs).all() and reward <= 1.0 - env.core.crash_penalty


def test_a_step_that_goes_on_has_no_refusal():
    env = OffsetQuadLoadEnv()
    env.reset(seed=0)
    info = env.step(np.zeros(4))[4]
    assert info["termination"] is None and info["refusal"] is None and not info["failed"]


@pytest.mark.parametrize("path", ["stepper", "per-copy", "python"])
def test_the_vector_env_says_refused_with_the_message_as_the_single_envs(path):
    kw = {"trajectory": _PyCircle(LATE) if path == "python" else LATE, "initial_state": "hover",
          **({"randomize": {"load_mass": (0.08, 0.09)}} if path == "per-copy" else {})}
    n = 3
    vec = OffsetQuadLoadVectorEnv(num_envs=n, **kw)
    assert (vec.stepper is not None) == (path == "stepper")
    ref = gym.vector.SyncVectorEnv([lambda: OffsetQuadLoadEnv(**kw) for _ in range(n)])
    vec.reset(seed=1)
    ref.reset(seed=1)
    seen = 0
    for _ in range(3):
        got, want = vec.step(np.zeros((n, 4))), ref.step(np.zeros((n, 4)))
        np.testing.assert_array_equal(got[2], want[2])
        refused = got[2] & (got[4]["termination"] == "reference_refused")
        seen += int(refused.sum())
        for i in range(n):
            w = want[4]["refusal"][i] if want[4].get("_refusal", np.zeros(n, bool))[i] else None
            assert got[4]["termination"][i] == (want[4].get("termination", [None] * n)[i] or "")
            assert got[4]["refusal"][i] == (w or ""), (got[4]["refusal"][i], w)
            if refused[i]:
                assert_says_only(got[4]["refusal"][i], "convergence")
    assert seen == n           # each refused at its second step (t = 10 ms: LATE is refused at 5-25 ms)


class _PyCircle:
    """A native trajectory seen through Python (the vector env then uses per-copy controllers)."""

    def __init__(self, traj) -> None:
        self.traj = traj

    def derivatives(self, t):
        return self.traj.derivatives(t)

    def position(self, t):
        return self.traj.position(t)


def test_env_stepper_refusal_is_none_where_the_controller_computes():
    vec = OffsetQuadLoadVectorEnv(num_envs=2)
    vec.reset(seed=0)
    assert vec.stepper.refusal(vec.batch, 1, vec.states[1], 0.0) is None
    with pytest.raises(ValueError, match=r"^i must be"):
        vec.stepper.refusal(vec.batch, 2, vec.states[1], 0.0)


# -- a (1, 24) batch names its row ------------------------------------------------------------

S = oq.paper_initial_state()
F, M = P.hover_input()
BAD = S.copy()
BAD[6:9] = [0.0, 0.0, 2.0]
XS = oq.to_slack(P, S)
BAD_XS = XS.copy()
BAD_XS[3] = np.nan
C = oq.OffsetController(P, oq.Circle(3.0, 0.3))
TAUT_CALLS = {
    "derivative": lambda x: oq.derivative(P, x, F, M),
    "step": lambda x: oq.step(P, x, F, M, 1e-3),
    "tension": lambda x: oq.tension(P, x, F, M),
    "energy": lambda x: oq.energy(P, x),
    "quad_position": lambda x: oq.quad_position(P, x),
    "quad_velocity": lambda x: oq.quad_velocity(P, x),
    "linear_momentum": lambda x: oq.linear_momentum(P, x),
    "angular_momentum": lambda x: oq.angular_momentum(P, x),
    "to_slack": lambda x: oq.to_slack(P, x),
    "step_external": lambda x: oq.step_external(P, x, F, M, 1e-3),
    "Batch": lambda x: oq.Batch(P, x).step(F, M, 1e-3),
    "step_inplace": lambda x: _core.step_inplace(P, np.array(x), F, M, 1e-3),
    "ControllerBatch": lambda x: oq.ControllerBatch(C, len(x)).compute(0.0, x),
    "simulate_many": lambda x: oq.simulate_many(P, C, x, 0.01, 1e-3),
}
SLACK_CALLS = {
    "to_taut": lambda x: oq.to_taut(P, x),
    "slack_derivative": lambda x: oq.slack_derivative(P, x, F, M),
    "step_slack": lambda x: oq.step_slack(P, x, F, M, 1e-3),
    "impact": lambda x: oq.impact(P, x),
    "slack_energy": lambda x: oq.slack_energy(P, x),
}
#: The functions that also take one (24,) state (the others take (N, 24) only).
ONE_STATE = {"derivative", "step", "tension", "energy", "quad_position", "quad_velocity", "linear_momentum",
             "angular_momentum", "to_slack", "step_external", *SLACK_CALLS}


@pytest.mark.parametrize("name", sorted(TAUT_CALLS))
@pytest.mark.parametrize("n, row", [(1, 0), (3, 2)])
def test_a_batch_names_its_row_also_for_one_system(name, n, row):
    x = np.tile(S, (n, 1))
    x[row] = BAD
    with pytest.raises(ValueError) as e:
        TAUT_CALLS[name](x)
    # simulate_many and a Batch name their rows by their argument (initial_states[i]).
    prefix = {"simulate_many": "initial_states", "Batch": "initial_states"}.get(name, "states")
    assert str(e.value).startswith(f"{prefix}[{row}]: q (state[6:9]) must be a unit vector"), str(e.value)
    if name in ONE_STATE:
        with pytest.raises(ValueError, match=r"^q \(state\[6:9\]\) must be a unit vector"):
            TAUT_CALLS[name](BAD)


@pytest.mark.parametrize("bad, said", [(BAD, "q (state[6:9]) must be a unit vector"),
                                       (np.r_[np.nan, S[1:]], "state[0] must be finite, got NaN")])
def test_simulate_many_names_its_argument_for_a_shared_start_as_for_its_rows(bad, said):
    """One (24,) start shared by the runs: the refusal names ``initial_states`` (it named no
    argument), as a row's names ``initial_states[i]`` and ``simulate``'s ``initial_state``."""
    c = oq.OffsetController(P, oq.Circle(3.0, 0.3))
    with pytest.raises(ValueError) as e:
        oq.simulate_many(P, [c, c], bad, duration=0.01, warn=False)
    assert str(e.value).startswith(f"initial_states: {said}"), str(e.value)
    with pytest.raises(ValueError) as e:
        oq.simulate_many(P, [c, c], np.stack([S, bad]), duration=0.01, warn=False)
    assert str(e.value).startswith(f"initial_states[1]: {said}"), str(e.value)
    with pytest.raises(ValueError) as e:
        oq.simulate(P, c, duration=0.01, initial_state=bad, warn=False)
    assert str(e.value).startswith(f"initial_state: {said}"), str(e.value)


@pytest.mark.parametrize("name", sorted(SLACK_CALLS))
@pytest.mark.parametrize("n, row", [(1, 0), (2, 1)])
def test_a_slack_batch_names_its_row_also_for_one_system(name, n, row):
    x = np.tile(XS, (n, 1))
    x[row] = BAD_XS
    with pytest.raises(ValueError, match=rf"^xs\[{row}\]: xs\[3\] must be finite, got NaN"):
        SLACK_CALLS[name](x)
    with pytest.raises(ValueError, match=r"^xs\[3\] must be finite, got NaN"):
        SLACK_CALLS[name](BAD_XS)


def test_hybrid_step_names_its_state_argument():
    far = XS.copy()
    far[0:3] += [0.0, 0.0, -5.0]          # the load 5 m further below: beyond the cable's reach
    with pytest.raises(ValueError, match=r"^\|x_L - x_S\| of the slack state \(x_L = state\[0:3\], "
                                         r"x_S = state\[6:9\] \+ R r\) must be at most the cable length"):
        oq.hybrid_step(P, far, "slack", F, M, 1e-3)
    with pytest.raises(ValueError, match=r"^state\[3\] must be finite, got NaN"):
        oq.hybrid_step(P, BAD_XS, "slack", F, M, 1e-3)
    with pytest.raises(ValueError, match=r"^q \(state\[6:9\]\)"):
        oq.hybrid_step(P, BAD, "taut", F, M, 1e-3)


# -- vectors in every layout ------------------------------------------------------------------


def strided(x: np.ndarray, step: int = 12, offset: int = 0) -> np.ndarray:
    """`x` (float64) in a buffer whose rows are `step` bytes apart (not a multiple of 8: not
    aligned), starting at byte `offset`."""
    x = np.asarray(x, float)
    flat = x.reshape(-1)
    buf = bytearray(offset + step * len(flat) + 8)
    a = np.ndarray(shape=(len(flat),), dtype=np.float64, buffer=buf, offset=offset, strides=(step,))
    a[:] = flat
    if x.ndim == 2:
        a = np.ndarray(shape=x.shape, dtype=np.float64, buffer=buf, offset=offset, strides=(step * x.shape[1], step))
    return a


class Sub(np.ndarray):
    pass


def layouts(x: np.ndarray):
    """(label, the same values in another layout or type, whether the values are exactly x)."""
    x = np.asarray(x, float)
    ro = x.copy()
    ro.flags.writeable = False
    out = [("misaligned", np.frombuffer(bytearray(b"\0" + x.tobytes()), dtype=np.float64, offset=1).reshape(x.shape), True),
           ("stride12", strided(x), True), ("stride12_odd", strided(x, 20, 3), True),
           ("noncontig", np.repeat(x, 2, axis=-1)[..., ::2], True),
           ("negstride", x[::-1].copy()[::-1], True), ("fortran", np.asfortranarray(x), True),
           ("readonly", ro, True), ("bigendian", x.astype(">f8"), True), ("subclass", x.view(Sub), True),
           ("list", x.tolist(), True), ("memoryview", memoryview(x.copy()), True),
           ("memoryview_ro", memoryview(x.tobytes()).cast("d", x.shape), True),
           ("float32", x.astype(np.float32), False), ("int", np.round(x).astype(np.int64), False)]
    if x.ndim == 1:
        out += [("tuple", tuple(x.tolist()), True)]
    return out


def _first(r):
    return np.asarray(r[0] if isinstance(r, tuple) else r, dtype=float)


VECTOR_CALLS = {
    # "function.field": (function of the vector, a valid vector)
    "compute.state": (lambda v: oq.OffsetController(P, oq.Circle(3.0, 0.3)).compute(0.0, v), S),
    "derivative.state": (lambda v: oq.derivative(P, v, F, M), S),
    "derivative2d.state": (lambda v: oq.derivative(P, v, F, M), np.stack([S, S])),
    "step.moment": (lambda v: oq.step(P, S, F, v, 1e-3), np.asarray(M)),
    "tension.state": (lambda v: oq.tension(P, v, F, M), S),
    "Params.offset": (lambda v: P.replace(offset=v).offset, np.array([0.02, -0.01, -0.1])),
    "Params.inertia": (lambda v: P.replace(inertia=v).inertia, np.array([0.01, 0.02, 0.03])),
    "Params.inertia3x3": (lambda v: P.replace(inertia=v).inertia, np.diag([0.01, 0.02, 0.03])),
    "Hover.point": (lambda v: oq.Hover(v).position(0.5), np.array([1.0, 2.0, 3.0])),
    "Lissajous.center": (lambda v: oq.Lissajous(center=v).derivatives(0.3), np.array([1.0, 2.0, 3.0])),
    "MinSnap.points": (lambda v: oq.MinSnap(v, [0.0, 1.0, 2.0]).derivatives(0.7),
                       np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 1.0], [2.0, 0.0, 3.0]])),
    "hover_state.x_load": (lambda v: oq.hover_state(P, v), np.array([1.0, 2.0, 3.0])),
    "simulate_many.initial_states": (lambda v: oq.simulate_many(P, C, v, 0.003, 1e-3, warn=False).states,
                                     np.stack([S, S])),
    "simulate.initial_state": (lambda v: oq.simulate(P, oq.OffsetController(P, oq.Circle(3.0, 0.3)), 0.003, 1e-3, v,
                                                     warn=False).states, S),
    "ControllerBatch.states": (lambda v: oq.ControllerBatch(C, 2).compute(0.0, v), np.stack([S, S])),
    "Fourier.cos": (lambda v: oq.Fourier(2.0, [0.0, 0.0, 1.0], v, np.zeros((2, 3))).derivatives(0.3),
                    np.array([[1.0, 0.5, 0.0], [0.2, 0.0, 0.1]])),
    "position.t": (lambda v: oq.Circle(3.0, 0.3).position(v), np.array([0.0, 0.25, 1.5])),
    "sampled_trajectory.x": (lambda v: oq.sampled_trajectory(np.arange(8) * 0.25, v).derivatives(0.1),
                             np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4),
                                       np.ones(8)], axis=1)),
}


@pytest.mark.parametrize("name", sorted(VECTOR_CALLS))
def test_vectors_in_any_layout_give_the_plain_arrays_result(name):
    fn, x = VECTOR_CALLS[name]
    for label, v, exact in layouts(x):
        plain = np.array(v, dtype=float)          # NumPy's own reading of the same values
        try:
            want = _first(fn(plain))
        except ValueError:
            with pytest.raises(ValueError):       # values the function refuses: refused alike
                fn(v)
            continue
        got = _first(fn(v))
        assert np.array_equal(got, want, equal_nan=True), (name, label)
        if exact:
            assert np.array_equal(plain, x), (name, label)


@pytest.mark.parametrize("name", sorted(VECTOR_CALLS))
@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")     # np.matrix
def test_vectors_of_no_real_dtype_or_shape_name_the_field(name):
    fn, x = VECTOR_CALLS[name]
    field = name.split(".")[1].removesuffix("3x3")
    for bad in (x.astype(object), x.astype(complex), x.astype(bool)):
        with pytest.raises(TypeError, match=rf"{field}.*(real|dtype)"):
            fn(bad)
    if name == "position.t":
        return                                    # any shape of times is valid (t.shape + (3,))
    with pytest.raises((ValueError, TypeError), match=rf"{field}|shape"):
        fn(np.array(1.0))
    with pytest.raises((ValueError, TypeError), match=rf"{field}|shape"):
        fn(np.matrix(x.reshape(-1)[:5]))


def test_a_misaligned_state_is_read_not_misread():
    # Before: numpy's view of a 12-byte-strided float64 array divided the stride by 8, so
    # the core read entries 0, 1, 3, 4, ... of the wrong bytes: a wrong hover point, silently.
    point = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(oq.Hover(strided(point)).point, point)
    np.testing.assert_array_equal(oq.derivative(P, strided(S), F, strided(np.asarray(M))),
                                  oq.derivative(P, S, F, M))


# -- sweeps of refused references -------------------------------------------------------------


def on_both_paths(runs):
    """The records of the sweep runs ``runs`` on the serial path, checked equal, key by key
    (NaN equal to NaN), to the batched path's."""
    runs = [(f"r{i}", r.scenario) for i, r in enumerate(runs)]
    serial, batched = sweep.run_chunk(runs, batch="never"), sweep.run_chunk(runs, batch="always")
    for a, b in zip(serial, batched):
        assert a.keys() == b.keys()
        for k in a:
            same = a[k] == b[k] or (isinstance(a[k], float) and np.isnan(a[k]) and np.isnan(b[k]))
            assert same, (k, a[k], b[k])
    return serial


def test_sweeps_of_refused_references_say_why_on_both_paths():
    runs = []
    for f in (0.3, 0.56, 0.6):
        runs += sweep.expand({"duration": 0.05, "dt": 1e-3,
                              "trajectory": {"type": "circle", "radius": 3.0, "frequency": f}})
    serial = on_both_paths(runs)
    ok, late, first = serial
    assert ok["status"] == "ok" and ok["message"] == ""
    assert late["status"] == "diverged" and late["diverged_time"] == 0.005
    assert late["message"].startswith("simulation diverged at t = 0.005 s (step 5): the controller failed: ")
    assert_says_only(late["message"], "convergence")
    assert first["status"] == "error" and first["message"].startswith("ValueError: the flat reference at t = 0 ")
    assert_says_only(first["message"], "convergence")


def test_a_sweep_member_starting_outside_the_envelope_is_refused_alone_on_both_paths():
    """One start beyond the envelope in a batched group: that run is an error naming the
    start, the others run, and the batched path gives the serial path's records."""
    runs = []
    for x in (0.0, 1.0, 3.5, 2.0):
        runs += sweep.expand({"duration": 0.05, "dt": 1e-3, "envelope": 3.0,
                              "initial_state": {"type": "state", "x_load": [x, 0.0, 0.0]}})
    serial = on_both_paths(runs)
    assert [r["status"] for r in serial] == ["ok", "ok", "error", "ok"], serial
    assert serial[2]["message"].startswith("ValueError: initial_state: x_L (state[0:3]) must be inside "
                                           "the envelope |x_L| <= 3 m"), serial[2]["message"]
