"""Controllers outside ``simulate``: a run depends only on its arguments, a hand-written loop
gets exactly what ``simulate`` gets, and the paper variant's chatter is measured.

The class of defects is "state carried from one call to the next": every entry point that runs
a controller (simulate, simulate_many, Scenario.run, the Gymnasium env's reset) is tried after
the controller was used before, for every controller kind. The search that listed the entry
points: ``grep -n "compute(\\|\\.reset()" python/offsetquad/*.py python/offsetquad/envs/*.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq

P = oq.Params.paper()
CIRCLE = oq.Circle(radius=3.0, frequency=0.3)


def _q_reference(t):
    """A slowly swinging cable direction for the load-attitude controller (unit, 1/s, 1/s^2)."""
    a, w = 0.2, 1.0
    q = np.array([np.sin(a * np.sin(w * t)), 0.0, -np.cos(a * np.sin(w * t))])
    th, thd, thdd = a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t)
    e = np.array([np.cos(th), 0.0, np.sin(th)])
    qd = thd * e
    qdd = thdd * e - thd * thd * q
    return q, qd, qdd


def _r_reference(t):
    """A level attitude with a slow yaw rate and the hover thrust."""
    psi = 0.1 * t
    c, s = np.cos(psi), np.sin(psi)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R, np.array([0.0, 0.0, 0.1]), np.zeros(3), (P.quad_mass + P.load_mass) * P.gravity


def controllers():
    """Every controller kind, with and without hold compensation."""
    return {
        "C_O paper": lambda: oq.OffsetController(P, CIRCLE),
        "C_O paper estimate": lambda: oq.OffsetController(P, CIRCLE, w2="estimate"),
        "C_O paper hold": lambda: oq.OffsetController(P, CIRCLE, hold_compensation=True),
        "C_O exact": lambda: oq.OffsetController(P, CIRCLE, gains=oq.Gains.exact(), variant="exact"),
        "C_Z": lambda: oq.ZeroOffsetController(P, CIRCLE),
        "C_Z hold": lambda: oq.ZeroOffsetController(P, CIRCLE, hold_compensation=True),
        "load attitude": lambda: oq.LoadAttitudeController(P, _q_reference),
        "load attitude hold": lambda: oq.LoadAttitudeController(P, _q_reference, hold_compensation=True),
        "quad attitude": lambda: oq.QuadAttitudeController(P, _r_reference),
        "quad attitude hold": lambda: oq.QuadAttitudeController(P, _r_reference, hold_compensation=True),
    }


KINDS = list(controllers())


def _start(kind):
    """The paper's initial state for the trackers; hanging under the hover point otherwise."""
    return oq.paper_initial_state() if kind.startswith("C_") else oq.hover_state(P)


@pytest.mark.parametrize("kind", KINDS)
def test_a_run_does_not_depend_on_what_the_controller_did_before(kind):
    """Twice the same run, and once after stray calls: the same bits."""
    c = controllers()[kind]()
    s0 = _start(kind)
    first = oq.simulate(P, c, duration=3.0, initial_state=s0)
    again = oq.simulate(P, c, duration=3.0, initial_state=s0)
    for t in (0.0, 0.7, 5.0):                           # stray calls with other states and times
        c.compute(t, oq.hover_state(P, x_load=(0.3, -0.2, 0.1)), dt=1e-3)
    after = oq.simulate(P, c, duration=3.0, initial_state=s0)
    fresh = oq.simulate(P, controllers()[kind](), duration=3.0, initial_state=s0)
    for name, r in [("again", again), ("after stray calls", after), ("fresh controller", fresh)]:
        assert np.array_equal(r.states, first.states), f"{kind}: {name} differs"
        assert np.array_equal(r.thrust, first.thrust), f"{kind}: {name} thrust differs"


@pytest.mark.parametrize("kind", ["C_O paper", "C_O exact", "C_Z", "load attitude"])
def test_simulate_many_starts_every_copy_from_the_initial_memory(kind):
    """A controller with stale memory, shared by all systems or one per system, gives the
    runs of fresh controllers; the objects passed in are not changed."""
    s0 = _start(kind)
    ref = oq.simulate(P, controllers()[kind](), duration=1.0, initial_state=s0)
    stale = controllers()[kind]()
    stale.compute(0.3, oq.hover_state(P, x_load=(1.0, 0.0, 0.0)))
    memory_before = stale.memory
    shared = oq.simulate_many(P, stale, np.stack([s0] * 3), duration=1.0)
    per = oq.simulate_many(P, [stale, controllers()[kind](), stale], np.stack([s0] * 3), duration=1.0)
    for out in (shared, per):
        for i in range(3):
            assert np.array_equal(out.states[i], ref.states), f"{kind}: system {i} differs from a fresh run"
    after = stale.memory
    assert memory_before["input"][0] == after["input"][0], "simulate_many changed the controller passed in"


def test_scenario_run_and_the_environment_reset_start_from_the_initial_memory():
    sc = oq.Scenario.paper()
    a = sc.run(duration=1.0)
    b = sc.run(duration=1.0)
    assert np.array_equal(a.states, b.states)
    gym = pytest.importorskip("gymnasium")
    from offsetquad.envs import OffsetQuadLoadEnv
    env = OffsetQuadLoadEnv()
    rewards = []
    for _ in range(2):
        env.reset(seed=3)
        rewards.append([env.step(np.full(4, 0.1))[1] for _ in range(20)])
    assert rewards[0] == rewards[1]
    assert gym is not None


@pytest.mark.parametrize("kind", KINDS)
def test_your_own_loop_reproduces_simulate_bit_for_bit(kind):
    """The README recipe: reset, then compute(k dt, s, dt=dt) and step, n times."""
    dt, n = 1e-3, 1500
    s0 = _start(kind)
    c = controllers()[kind]()
    res = oq.simulate(P, c, duration=n * dt, dt=dt, initial_state=s0)
    c.reset()
    s, states, thrust = s0, [s0], []
    for k in range(n):
        f, M = c.compute(k * dt, s, dt=dt)
        thrust.append(f)
        s = oq.step(P, s, f, M, dt)
        states.append(s)
    assert np.array_equal(np.array(states), res.states), f"{kind}: own loop differs from simulate"
    assert np.array_equal(np.array(thrust), res.thrust[:-1])


def test_hold_compensation_acts_in_compute_only_with_dt():
    """With dt the exact variant evaluates at mid-hold on the predicted state; without, not."""
    c = oq.OffsetController(P, CIRCLE, gains=oq.Gains.exact(), variant="exact")
    s = oq.paper_initial_state()
    f0, m0 = c.compute(0.0, s)                    # no dt: the law at (0, s)
    c.reset()
    f1, m1 = c.compute(0.0, s, dt=1e-2)           # first sample: the law at (dt/2, s)
    c.reset()
    plain = oq.OffsetController(P, CIRCLE, gains=oq.Gains.exact(), variant="exact", hold_compensation=False)
    f2, m2 = plain.compute(0.005, s)
    assert f1 == f2 and np.array_equal(m1, m2), "compute(0, s, dt) is the law at t + dt/2"
    assert f0 != f1
    plain.reset()
    assert plain.compute(0.0, s, dt=1e-2)[0] == f0, "without hold compensation dt changes nothing"
    with pytest.raises(ValueError, match="dt"):
        c.compute(0.0, s, dt=-1.0)


@pytest.mark.parametrize("kind", ["C_O paper", "C_O exact", "load attitude"])
def test_compute_without_advancing_leaves_the_memory_alone(kind):
    c = controllers()[kind]()
    s = _start(kind)
    c.compute(0.0, s, dt=1e-3)
    mem = c.memory
    s1 = oq.step(P, s, *c.compute(0.0, s, advance=False, dt=1e-3), 1e-3)
    peek = [c.compute(1e-3, s1, dt=1e-3, advance=False) for _ in range(3)]
    assert all(p[0] == peek[0][0] and np.array_equal(p[1], peek[0][1]) for p in peek)
    assert c.memory["input"][0] == mem["input"][0]
    real = c.compute(1e-3, s1, dt=1e-3)
    assert real[0] == peek[0][0] and np.array_equal(real[1], peek[0][1])
    assert c.memory["input"][0] == real[0]


def test_a_python_trajectory_that_raised_once_does_not_poison_the_controller():
    """A trajectory that raises while a flag is set: once cleared, every call works again,
    and no old exception comes back."""
    class Flaky:
        period = None

        def __init__(self):
            self.fail = False

        def derivatives(self, t):
            if self.fail and t > 0.05:
                raise RuntimeError(f"flaky at {t}")
            return CIRCLE.derivatives(t)

    traj = Flaky()
    c = oq.OffsetController(P, traj)
    good = oq.simulate(P, c, duration=0.2)
    traj.fail = True
    with pytest.raises(RuntimeError, match="flaky"):
        oq.simulate(P, c, duration=0.2)
    with pytest.raises(RuntimeError, match="flaky"):
        c.desired_position(1.0)
    with pytest.raises(RuntimeError, match="flaky"):
        c.compute(1.0, oq.paper_initial_state())
    traj.fail = False
    assert np.all(np.isfinite(c.desired_position(1.0)))
    c.compute(1.0, oq.paper_initial_state())
    c.reset()
    again = oq.simulate(P, c, duration=0.2)
    assert np.array_equal(again.states, good.states)
    # simulate_many with a Python trajectory (once a deadlock): runs, and equals simulate.
    many = oq.simulate_many(P, c, np.stack([oq.paper_initial_state()] * 2), duration=0.2)
    assert np.array_equal(many.states[1], good.states)


def test_the_exact_variant_keeps_the_trajectory_exception():
    class Broken:
        period = 10.0 / 3.0

        def derivatives(self, t):
            raise KeyError("my trajectory is broken")

    with pytest.raises(ValueError, match="exact") as info:
        oq.OffsetController(P, Broken(), variant="exact")
    assert isinstance(info.value.__cause__, KeyError), "the user's exception is chained"


def _alternations(thrust, threshold):
    """Independent count: consecutive thrust changes of opposite sign, both above threshold."""
    d = np.diff(thrust)
    return int(np.sum((d[1:] * d[:-1] < 0) & (np.abs(d[1:]) > threshold) & (np.abs(d[:-1]) > threshold)))


def test_the_paper_variants_chatter_is_counted_and_reported():
    """w2='previous' (the paper variant) alternates in the 0.3 Hz run; w2='estimate', the exact
    variant and C_Z do not. The native tally equals a NumPy count on the recorded thrust."""
    threshold = 0.05 * (P.quad_mass + P.load_mass) * P.gravity
    runs = {
        "previous": oq.simulate(P, oq.OffsetController(P, CIRCLE)),
        "estimate": oq.simulate(P, oq.OffsetController(P, CIRCLE, w2="estimate")),
        "C_Z": oq.simulate(P, oq.ZeroOffsetController(P, CIRCLE)),
        "exact": oq.simulate(P, oq.OffsetController(P, CIRCLE, gains=oq.Gains.exact(), variant="exact")),
    }
    for name, r in runs.items():
        st = r.thrust_stats
        assert st["samples"] == len(r.t)
        assert st["alternations"] == _alternations(r.thrust, threshold), name
        assert st["min"] == r.thrust.min() and st["max"] == r.thrust.max()
        assert st["negative"] == int(np.sum(r.thrust < 0))
    prev = runs["previous"]
    assert prev.thrust_stats["alternations"] >= 20
    chatter = [w for w in prev.warnings if "alternated" in w]
    assert chatter and str(prev.thrust_stats["alternations"]) in chatter[0]
    assert f"{prev.thrust_stats['first_alternation']:.4g}" in chatter[0]
    negative = [w for w in prev.warnings if "negative in" in w]
    assert negative and f"{prev.thrust_stats['min']:.3g}" in negative[0]
    for name in ("estimate", "C_Z", "exact"):
        assert runs[name].thrust_stats["alternations"] == 0, name
        assert not [w for w in runs[name].warnings if "alternated" in w], name
    # The same final error within the spread of the paper's residual (control.md §3).
    assert abs(runs["estimate"].final_error - prev.final_error) < 0.1 * prev.final_error
    assert runs["estimate"].thrust.min() > -0.5 and prev.thrust.min() < -5.0


def test_the_tally_sees_every_sample_even_when_few_are_recorded():
    full = oq.simulate(P, oq.OffsetController(P, CIRCLE), duration=5.0)
    sparse = oq.simulate(P, oq.OffsetController(P, CIRCLE), duration=5.0, record_every=100)
    assert sparse.thrust_stats == full.thrust_stats


def test_w2_is_validated():
    with pytest.raises(ValueError, match="w2"):
        oq.OffsetController(P, CIRCLE, w2="later")
    with pytest.raises(ValueError, match="w2"):
        oq.OffsetController(P, CIRCLE, variant="exact", w2="previous")
    assert oq.OffsetController(P, CIRCLE).w2 == "previous"
    assert oq.OffsetController(P, CIRCLE, variant="exact").w2 == "estimate"


def test_a_run_continued_by_hand_is_one_longer_run():
    """The last sample's input is recorded, not applied: it leaves the memory alone, so a
    hand-written loop from the final state goes on exactly as one longer simulate."""
    for make in (lambda: oq.OffsetController(P, CIRCLE),
                 lambda: oq.OffsetController(P, CIRCLE, gains=oq.Gains.exact(), variant="exact")):
        long = oq.simulate(P, make(), duration=0.6)
        c = make()
        short = oq.simulate(P, c, duration=0.3)
        s, dt = short.states[-1], 1e-3
        for k in range(300, 600):
            f, M = c.compute(k * dt, s, dt=dt)
            s = oq.step(P, s, f, M, dt)
        assert np.array_equal(s, long.states[-1])


def test_tallies_see_every_sample_whatever_is_recorded_and_in_batches():
    """The tension warning and the thrust tally do not depend on record_every, and a batch
    reports each system's tallies and warnings as a single run does."""
    runs = [oq.simulate(P, oq.OffsetController(P, CIRCLE), duration=3.0, record_every=r) for r in (1, 10, 500)]
    for r in runs[1:]:
        assert r.tension_stats == runs[0].tension_stats and r.thrust_stats == runs[0].thrust_stats
        assert [str(w) for w in r.warnings] == [str(w) for w in runs[0].warnings]
    assert runs[0].tension_stats["min"] == runs[0].tension.min()
    many = oq.simulate_many(P, oq.OffsetController(P, CIRCLE), np.stack([oq.paper_initial_state()] * 2),
                            duration=3.0, record_every=500)
    for i in range(2):
        assert many.thrust_stats[i] == runs[0].thrust_stats
        assert many.tension_stats[i] == runs[0].tension_stats
        assert [str(w) for w in many.warnings[i]] == [str(w) for w in runs[0].warnings]
