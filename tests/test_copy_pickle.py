"""Native objects have short reprs and survive copy.copy, copy.deepcopy and pickling: the copy
computes and simulates bit for bit like the original (memory included)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import offsetquad as oq

P = oq.Params.paper()
S = oq.paper_initial_state()


def circle_derivatives(t):
    """A module-level (picklable) Python trajectory."""
    return oq.Circle(radius=1.0, frequency=0.25).derivatives(t)


def load_reference(t):
    return np.array([0.1 * np.sin(t), 0.0, -np.sqrt(1 - (0.1 * np.sin(t)) ** 2)]), np.zeros(3), np.zeros(3)


def quad_reference(t):
    return np.eye(3), np.zeros(3), np.zeros(3), 5.76


TRAJECTORIES = {
    "circle": lambda: oq.Circle(radius=2.0, frequency=0.2, height=1.0),
    "hover": lambda: oq.Hover((1.0, 0.5, 0.2)),
    "lissajous": lambda: oq.Lissajous(amplitude=(1.0, 0.5, 0.1), phase=(0.0, 0.3, 0.0)),
    "fourier": lambda: oq.Fourier(10.0, (0, 0, 1), [[1.0, 0, 0], [0.1, 0.2, 0]], [[0, 1.0, 0], [0, 0, 0.1]]),
}

CONTROLLERS = {
    "offset": lambda: oq.OffsetController(P, oq.Circle()),
    "offset_exact": lambda: oq.OffsetController(P, oq.Circle(), gains=oq.Gains.exact(), variant="exact"),
    "offset_options": lambda: oq.OffsetController(P, oq.Lissajous(), gains=oq.Gains(kx=3.0), w2="estimate",
                                                  hold_compensation=True, model=P.replace(load_mass=0.1)),
    "offset_fourier_exact": lambda: oq.OffsetController(P, TRAJECTORIES["fourier"](), gains=oq.Gains.exact(),
                                                        variant="exact"),
    "offset_python_trajectory": lambda: oq.OffsetController(P, circle_derivatives),
    "zero_offset": lambda: oq.ZeroOffsetController(P, oq.Hover((0.5, 0.0, 0.0)), hold_compensation=True),
    "load_attitude": lambda: oq.LoadAttitudeController(P, load_reference),
    "quad_attitude": lambda: oq.QuadAttitudeController(P, quad_reference, hold_compensation=True),
}

COPIES = {"copy": copy.copy, "deepcopy": copy.deepcopy, "pickle": lambda x: pickle.loads(pickle.dumps(x))}


@pytest.mark.parametrize("name", TRAJECTORIES)
@pytest.mark.parametrize("how", COPIES)
def test_trajectory_copies_evaluate_bit_for_bit(name, how):
    traj = TRAJECTORIES[name]()
    dup = COPIES[how](traj)
    assert type(dup) is type(traj) and dup is not traj
    for t in (0.0, 0.37, 12.5):
        assert np.array_equal(dup.derivatives(t), traj.derivatives(t))
    assert repr(dup) == repr(traj)


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_trajectory_reprs_are_short_and_name_the_arguments(name):
    text = repr(TRAJECTORIES[name]())
    assert text.startswith(type(TRAJECTORIES[name]()).__name__ + "(") and " at 0x" not in text and len(text) < 160


def test_trajectory_repr_rebuilds_the_trajectory():
    for name in ("circle", "hover", "lissajous"):
        traj = TRAJECTORIES[name]()
        again = eval(repr(traj), {"Circle": oq.Circle, "Hover": oq.Hover, "Lissajous": oq.Lissajous})
        assert np.array_equal(again.derivatives(1.3), traj.derivatives(1.3))


def _advance(c, steps=5):
    """Runs the controller a few samples so that its memory is not the initial one."""
    s = S.copy()
    for k in range(steps):
        f, m = c.compute(0.002 * k, s, dt=0.002)
        s = oq.step(P, s, f, m, 0.002)
    return s


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("how", COPIES)
def test_controller_copies_compute_and_simulate_bit_for_bit(name, how):
    c = CONTROLLERS[name]()
    s = _advance(c)
    dup = COPIES[how](c)
    assert type(dup) is type(c) and dup is not c
    assert repr(dup) == repr(c)
    mem, mem_dup = c.memory, dup.memory
    assert (mem["W2c"] is None) == (mem_dup["W2c"] is None)
    if mem["W2c"] is not None:
        assert np.array_equal(mem["W2c"], mem_dup["W2c"])
    for k, v in c.errors.items():
        assert np.array_equal(dup.errors[k], v), k
    # The next sample depends on the memory carried over.
    f0, m0 = c.compute(0.01, s, dt=0.002)
    f1, m1 = dup.compute(0.01, s, dt=0.002)
    assert f0 == f1 and np.array_equal(m0, m1)
    r0 = oq.simulate(P, c, duration=0.3, dt=2e-3, warn=False)
    r1 = oq.simulate(P, dup, duration=0.3, dt=2e-3, warn=False)
    for field in ("states", "thrust", "moment", "tension"):
        assert np.array_equal(getattr(r0, field), getattr(r1, field)), field


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_reprs_are_short(name):
    text = repr(CONTROLLERS[name]())
    assert text.startswith(type(CONTROLLERS[name]()).__name__ + "(")
    assert " object at 0x" not in text and len(text) < 200, text


def test_controller_with_an_unpicklable_callable_is_refused_by_pickle_not_silently_changed():
    c = oq.OffsetController(P, lambda t: circle_derivatives(t))
    with pytest.raises((pickle.PicklingError, AttributeError, TypeError), match="lambda"):
        pickle.dumps(c)
    # copy.copy keeps the same callable.
    dup = copy.copy(c)
    assert np.array_equal(dup.compute(0.3, S)[1], c.compute(0.3, S)[1])


@pytest.mark.parametrize("obj", [P, P.replace(inertia=[[2e-3, 1e-5, 0], [1e-5, 2e-3, 0], [0, 0, 4e-4]]),
                                 oq.Gains(), oq.Gains(kx=(1.0, 2.0, 3.0), eps=0.2)])
def test_params_and_gains_copies_are_equal_and_reprs_rebuild_them(obj):
    for how in COPIES.values():
        assert how(obj) == obj
    assert eval(repr(obj), {"Params": oq.Params, "Gains": oq.Gains}) == obj
    assert type(pickle.loads(pickle.dumps(obj))) is type(obj)


@pytest.mark.parametrize("how", ["copy", "deepcopy", "pickle"])
@pytest.mark.parametrize("kwargs", [{}, {"wind": oq.Wind.dryden([3.0, 0.0, 0.0], 1.0, 20.0, seed=3)}])
def test_batch_copies_are_independent_and_their_states_follow_their_steps(how, kwargs):
    """A copy of a Batch steps bit for bit like the original and is independent of it: its
    `states` is a read-only view of its own states (updated by its steps, never writeable),
    and stepping one leaves the other as it was; with wind, each copy's streams go on from
    where the original's were (the same gusts)."""
    n = 3
    hover = np.full(n, (P.quad_mass + P.load_mass) * P.gravity)
    b = oq.Batch(P, np.tile(S, (n, 1)), **kwargs)
    b.step(hover, np.ones(3) * 1e-3, 0.01)
    if kwargs and how == "pickle":
        # The wind streams' state is not picklable: refused, not silently restarted.
        with pytest.raises(TypeError, match=r"^a Batch with wind, drag or a disturbance cannot be pickled "
                                            r"\(the state of its wind streams is not serialisable\); "
                                            r"copy.deepcopy copies it$"):
            pickle.dumps(b)
        return
    c = {"copy": copy.copy, "deepcopy": copy.deepcopy, "pickle": lambda x: pickle.loads(pickle.dumps(x))}[how](b)
    before = b.states.copy()
    c.step(hover, np.ones(3) * 1e-3, 0.01)
    assert np.array_equal(b.states, before)                 # the original did not move
    assert not np.array_equal(c.states, before)              # the copy's view shows its step
    b.step(hover, np.ones(3) * 1e-3, 0.01)
    assert np.array_equal(c.states, b.states)                # the same step, bit for bit
    for batch in (b, c):
        with pytest.raises(ValueError, match="WRITEABLE"):
            batch.states.flags.writeable = True
        with pytest.raises(ValueError, match="read-only"):
            batch.states[0, 0] = 1.0


def test_reading_a_batch_while_another_thread_steps_it_is_a_clear_error():
    """Batch.derivative / tension from one thread while another steps the batch: the states
    are being written without the GIL, so reading them is refused with a ValueError naming
    them (never the numpy crate's PanicException, a BaseException `except Exception` misses)."""
    import threading

    n = 20000
    b = oq.Batch(P, np.tile(S, (n, 1)), threads=1)
    f0, stop, seen = P.total_mass * P.gravity, threading.Event(), []

    def stepper():
        for _ in range(100):
            b.step(f0, np.zeros(3), 1e-4)
        stop.set()

    t = threading.Thread(target=stepper)
    t.start()
    while not stop.is_set():
        for call in (b.derivative, b.tension):
            try:
                call(f0, np.zeros(3))
            except BaseException as e:  # noqa: B036 (a PanicException is what must not happen)
                seen.append(e)
    t.join()
    for e in seen:
        assert type(e) is ValueError and "is being written by another call (another Python thread)" in str(e), repr(e)


@pytest.mark.parametrize("how", ["copy", "deepcopy", "set_states", "set_own_view", "set_own_reversed",
                                 "set_own_row_views"])
def test_copying_or_setting_a_batch_while_another_thread_steps_it_never_tears_its_rows(how):
    """All rows of the batch start equal, so after every whole step they are equal. A copy
    (copy.copy, copy.deepcopy) or a set_states from one thread while another steps the batch
    either waits for no step and is refused with the Batch's ValueError, or sees (writes)
    whole rows: never a snapshot half stepped, and never rows written under a running step.
    set_states given the batch's own view reads it under the same rule."""
    import threading
    import time

    n = 20000
    b = oq.Batch(P, np.tile(S, (n, 1)), threads=1)
    f0, stop, done, refused = P.total_mass * P.gravity, threading.Event(), [], []

    def stepper():
        for _ in range(60):
            b.step(f0 * 1.01, np.zeros(3), 1e-4)
            time.sleep(0.002)                # a gap between steps, for a copy to go through
        stop.set()

    t = threading.Thread(target=stepper)
    t.start()
    while not stop.is_set():
        try:
            if how == "set_states":
                b.set_states(np.tile(S, (n, 1)))
                rows = None
            elif how.startswith("set_own"):
                # The batch's own live view (or a view of it): read under the step's borrow,
                # not while the step writes it (hostile trial helper-74, item 4).
                # A list of its row views too (hostile trial helper-75).
                views = {"set_own_view": lambda: b.states, "set_own_reversed": lambda: b.states[::-1],
                         "set_own_row_views": lambda: list(b.states)}
                b.set_states(views[how]())
                rows = None
            else:
                rows = (copy.copy if how == "copy" else copy.deepcopy)(b).states
        except ValueError as e:
            assert str(e).startswith("the Batch is in use by another call (another Python thread)"), e
            refused.append(e)
            continue
        if rows is not None:
            assert (rows == rows[0]).all(), "a copy holds rows of two different steps"
        done.append(how)
    t.join()
    assert (b.states == b.states[0]).all(), "the batch's rows were written by two calls at once"
    assert done, "no copy or set_states went through between the steps"


@pytest.mark.parametrize("kwargs", [{}, {"rotors": "quad"}, {"drag": "drag"}])
def test_batch_time_is_the_sum_of_the_steps_taken(kwargs):
    """batch.time is the sum of the steps taken, with or without vehicle effects (it stayed
    0.0 without wind, drag or a disturbance); a refused step adds nothing; copies carry it."""
    kw = {"rotors": {"rotors": oq.Rotors.quad_x(0.2, 5.0, 0.02, 0.0)}, "drag": {"drag": oq.Drag(quad_linear=0.1)}}
    b = oq.Batch(P, np.tile(S, (3, 1)), **kw.get(next(iter(kwargs.values()), ""), {}))
    assert b.time == 0.0
    total = 0.0
    for dt in (1e-3, 2e-3, 5e-4):
        b.step(P.total_mass * P.gravity, np.zeros(3), dt)
        total += dt
    assert b.time == total
    with pytest.raises(ValueError):
        b.step(np.nan, np.zeros(3), 1e-3)
    assert b.time == total
    assert copy.deepcopy(b).time == total and copy.copy(b).time == total


def test_rows_copy_of_a_view_is_an_independent_c_ordered_copy_of_the_view():
    # What Batch.set_states uses for the batch's own view: the copy is of the view given
    # (reversed, strided or the read-only states), owned, writeable and C-ordered.
    from offsetquad import _core

    rows = np.tile(S, (4, 1))
    rows[:, 0] += 1e-3 * np.arange(4)                       # the load's x tells the rows apart
    b = oq.Batch(P, rows)
    for view in (b.states, b.states[::-1], b.states[::2], b.states[:, :5]):
        c = _core.rows_copy(b._states, view)
        assert np.array_equal(c, view) and c.flags.c_contiguous and c.flags.writeable
        assert not np.may_share_memory(c, b._states)
    b.set_states(b.states[::-1])
    assert np.array_equal(b.states, rows[::-1])
    b.set_states(list(b.states[::-1]))                        # a list of its row views
    assert np.array_equal(b.states, rows)
    ragged = [[1.0] * 24, [1.0] * 3]
    for bad, err in [(None, TypeError), ("abc", TypeError), ([[1j] * 24] * 4, TypeError), ([[1.0, 2.0]], ValueError),
                     (ragged, TypeError)]:
        with pytest.raises(err, match="^states must"):
            b.set_states(bad)
    assert np.array_equal(b.states, rows)

    class Exporter:                                           # read once, under the borrow
        calls = 0

        def __array__(self, dtype=None, copy=None):
            Exporter.calls += 1
            raise ValueError("refuses to export")
    with pytest.raises(TypeError, match="^states must be an array of real numbers, got .*refuses to export"):
        b.set_states(Exporter())
    assert Exporter.calls == 1, "set_states read its input again outside the step's borrow"
