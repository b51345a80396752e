"""The slack cable and the hybrid switching (equations.md §3; paper eq. 12-14, Remark 2).

Each test states the physics it checks: free flight conserves energy, the impact loses
exactly (1 - e^2) v_rel^2 / (2 m_eff^-1) of kinetic energy and conserves linear and
angular momentum, a load dropped inside the cable sphere snaps at the free-fall time,
located event times converge with dt, and chattering cannot stall a run. Dynamics and
maps run against both the Rust core and the NumPy reference (offsetquad.reference).
"""

import math
import re
import time

import numpy as np
import pytest
from conftest import random_params, random_rotation, random_taut_state, rounding_bound

import offsetquad as oq
from offsetquad import reference as ref

E3 = np.array([0.0, 0.0, 1.0])


@pytest.fixture(params=["rust", "numpy"])
def slack_impl(request):
    """The slack-cable functions of one implementation, with the same signatures."""
    if request.param == "rust":
        return oq
    return ref


def random_slack(rng):
    return ref.pack(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) + E3,
                    rng.normal(size=3), random_rotation(rng), rng.normal(size=3))


def suspension(p, xs):
    _, _, x_Q, v_Q, R, Om = ref.unpack_slack(xs)
    r = np.asarray(p.offset)
    return x_Q + R @ r, v_Q + R @ np.cross(Om, r)


def at_full_length(p, rng, separating=1.5):
    """A slack state with |x_L - x_S| = L, separating at `separating` m/s, with spin."""
    xs = np.asarray(oq.to_slack(p, random_taut_state(rng)))
    x_S, v_S = suspension(p, xs)
    q = (xs[0:3] - x_S) / np.linalg.norm(xs[0:3] - x_S)
    xs[3:6] += separating * q + np.cross(q, rng.normal(size=3))
    return xs


def kinetic_and_potential(p, xs):
    return ref.slack_energy(p, xs)


@pytest.mark.rounding
def test_slack_energy_is_the_references_expression():
    """oq.slack_energy == the NumPy reference's kinetic + potential energy of a slack state."""
    rng = np.random.default_rng(9)
    for _ in range(20):
        p = random_params(rng)
        xs = random_slack(rng)
        _, v_L, x_Q, v_Q, _, Om = ref.unpack_slack(xs)
        # Five terms (squares 3 ops, Omega J Omega 9 ops, two products): 20 ops on the sum of
        # the terms' sizes, in any order on either side.
        size = (0.5 * (p.load_mass * v_L @ v_L + p.quad_mass * v_Q @ v_Q + abs(Om @ p.inertia @ Om))
                + p.gravity * (p.quad_mass * abs(x_Q[2]) + p.load_mass * abs(xs[2])))
        assert abs(oq.slack_energy(p, xs) - ref.slack_energy(p, xs)) <= rounding_bound(20, size)


def momenta(p, xs):
    x_L, v_L, x_Q, v_Q, R, Om = ref.unpack_slack(xs)
    mQ, mL = p.quad_mass, p.load_mass
    com = (mQ * x_Q + mL * x_L) / (mQ + mL)
    lin = mQ * v_Q + mL * v_L
    ang = mQ * np.cross(x_Q - com, v_Q) + mL * np.cross(x_L - com, v_L) + R @ (p.inertia @ Om)
    return lin, ang, com


# ---------------------------------------------------------------------------------------
# Parity with the independent NumPy reference
# ---------------------------------------------------------------------------------------

def test_slack_functions_match_the_numpy_reference_at_random_states():
    """Rust and NumPy agree to 1e-12 (relative to the entry scale) on random inputs."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(200):
        p = random_params(rng)
        xs, s = random_slack(rng), random_taut_state(rng)
        f, M = rng.uniform(-5, 15), rng.normal(size=3) * 1e-2
        e = rng.uniform(0, 1)
        pairs = [
            (oq.slack_derivative(p, xs, f, M), ref.slack_derivative(p, xs, f, M)),
            (oq.to_slack(p, s), ref.to_slack(p, s)),
            (oq.to_taut(p, xs), ref.to_taut(p, xs)),
            (oq.impact(p, xs, restitution=e)[0], ref.impact(p, xs, restitution=e)[0]),
            (np.array([oq.impact(p, xs, e)[1]]), np.array([ref.impact(p, xs, e)[1]])),
        ]
        for a, b in pairs:
            worst = max(worst, np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))
    print(f"worst relative difference Rust vs NumPy: {worst:.2e} (bound 1e-12)")
    assert worst < 1e-12


def test_batches_equal_single_calls():
    rng = np.random.default_rng(3)
    p = oq.Params.paper()
    xs = np.stack([random_slack(rng) for _ in range(5)])
    f, M = rng.uniform(0, 10, 5), rng.normal(size=(5, 3)) * 1e-2
    d = oq.slack_derivative(p, xs, f, M)
    after, P = oq.impact(p, xs, 0.3)
    assert d.shape == (5, 24) and after.shape == (5, 24) and P.shape == (5,)
    for i in range(5):
        np.testing.assert_array_equal(d[i], oq.slack_derivative(p, xs[i], f[i], M[i]))
        a1, p1 = oq.impact(p, xs[i], 0.3)
        np.testing.assert_array_equal(after[i], a1)
        assert P[i] == p1
    np.testing.assert_array_equal(oq.to_taut(p, xs)[2], oq.to_taut(p, xs[2]))


# ---------------------------------------------------------------------------------------
# Physics of the maps and the slack flight, for both implementations
# ---------------------------------------------------------------------------------------

@pytest.mark.rounding
def test_to_taut_inverts_to_slack_on_a_taut_state(slack_impl):
    rng = np.random.default_rng(11)
    p = random_params(rng)
    for _ in range(20):
        s = random_taut_state(rng)
        back = slack_impl.to_taut(p, slack_impl.to_slack(p, s))
        err = np.max(np.abs(back - s))
        # x_Q = x_L - L q - R r and back (R r 3, differences 4, norm and division 5), the
        # velocities likewise (crosses 6, differences 4, the rate 3): 13 ops on the largest
        # position |x_L| + L + |r| or velocity |v_L| + L|omega| + |Omega||r|.
        r = np.linalg.norm(p.offset)
        pos = np.linalg.norm(s[0:3]) + p.cable_length + r
        vel = np.linalg.norm(s[3:6]) + p.cable_length * np.linalg.norm(s[9:12]) + np.linalg.norm(s[21:24]) * r
        tol = rounding_bound(13, max(pos, vel))
        assert err < tol, f"|to_taut(to_slack(s)) - s| = {err:.1e} (bound {tol:.1e})"


def test_to_taut_keeps_only_the_perpendicular_relative_velocity(slack_impl):
    """omega = q x (v_L - v_S)/L: a radial relative velocity leaves q and omega unchanged
    (v_L itself is copied; the taut state then implies a different v_Q)."""
    rng = np.random.default_rng(12)
    p = oq.Params.paper()
    xs = at_full_length(p, rng, separating=0.0)
    x_S, _ = suspension(p, xs)
    q = (xs[0:3] - x_S) / p.cable_length
    pushed = xs.copy()
    pushed[3:6] += 2.0 * q
    np.testing.assert_allclose(slack_impl.to_taut(p, pushed)[6:], slack_impl.to_taut(p, xs)[6:], atol=1e-14)
    np.testing.assert_array_equal(slack_impl.to_taut(p, pushed)[3:6], pushed[3:6])


def test_free_flight_conserves_energy(slack_impl):
    """f = M = 0: load and quadrotor in free fall, torque-free spin; RK4 dt = 1e-3, 2 s."""
    rng = np.random.default_rng(5)
    p = oq.Params.paper()
    xs = random_slack(rng)
    e0 = slack_impl.slack_energy(p, xs)
    h = 1e-3
    for _ in range(2000):
        k1 = slack_impl.slack_derivative(p, xs, 0.0, np.zeros(3))
        k2 = slack_impl.slack_derivative(p, xs + 0.5 * h * k1, 0.0, np.zeros(3))
        k3 = slack_impl.slack_derivative(p, xs + 0.5 * h * k2, 0.0, np.zeros(3))
        k4 = slack_impl.slack_derivative(p, xs + h * k3, 0.0, np.zeros(3))
        xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[12:21] = ref.nearest_rotation(xs[12:21].reshape(3, 3)).reshape(9)
    drift = abs(slack_impl.slack_energy(p, xs) - e0) / abs(e0)
    print(f"relative energy drift over 2 s of free flight: {drift:.1e}")
    assert drift < 1e-10


def test_rust_slack_step_conserves_energy():
    rng = np.random.default_rng(6)
    p = oq.Params.paper()
    xs = random_slack(rng)
    e0 = oq.slack_energy(p, xs)
    for _ in range(2000):
        xs = oq.step_slack(p, xs, 0.0, np.zeros(3), 1e-3)
    assert abs(oq.slack_energy(p, xs) - e0) / abs(e0) < 1e-10


@pytest.mark.rounding
@pytest.mark.parametrize("e", [0.0, 0.25, 0.5, 1.0])
def test_impact_loses_the_closed_form_energy_and_conserves_momentum(slack_impl, e):
    """dE = -(1 - e^2) v_rel^2 / (2 (1/m_L + 1/m_Q + c^T J^-1 c)), c = r x q_b; linear
    momentum and angular momentum about the centre of mass are unchanged."""
    rng = np.random.default_rng(int(100 * e) + 1)
    for _ in range(10):
        p = random_params(rng)
        xs = at_full_length(p, rng)
        x_S, v_S = suspension(p, xs)
        q = (xs[0:3] - x_S) / np.linalg.norm(xs[0:3] - x_S)
        R = xs[12:21].reshape(3, 3)
        c = np.cross(p.offset, R.T @ q)
        m_inv = 1 / p.load_mass + 1 / p.quad_mass + c @ np.linalg.solve(p.inertia, c)
        v_rel = q @ (xs[3:6] - v_S)
        after, P = slack_impl.impact(p, xs, restitution=e)
        drop = slack_impl.slack_energy(p, xs) - slack_impl.slack_energy(p, after)
        want = (1 - e * e) * v_rel ** 2 / (2 * m_inv)
        # Sizes: the kinetic energy, the speeds |v_L| + |v_S|, the momenta m |v|, the moment arms.
        x_L, v_L, x_Q, v_Q, _, Om0 = ref.unpack_slack(xs)
        speed = np.linalg.norm(v_L) + np.linalg.norm(v_S)
        mom = p.load_mass * np.linalg.norm(v_L) + p.quad_mass * np.linalg.norm(v_Q) + abs(P)
        # The difference of two energies, each ~10 terms (squares 3, inertia 9, potential) of
        # size E_kin + |E|, against the closed form.
        kin = 0.5 * (p.load_mass * v_L @ v_L + p.quad_mass * v_Q @ v_Q + Om0 @ p.inertia @ Om0)
        e_size = kin + abs(slack_impl.slack_energy(p, xs))
        assert drop == pytest.approx(want, abs=rounding_bound(20, e_size)), f"drop {drop} vs closed form {want}"
        # v_rel: q (norm 4, division 1), v_S (R (Omega x r): 5), dot 3, relative to |v|/|v_rel|;
        # m_inv: c (cross 2, R^T q 3) and the 3x3 solve (9): ~13 + 13 ops per side.
        P_rel = rounding_bound(13, speed / abs(v_rel)) + rounding_bound(13)
        assert P == pytest.approx((1 + e) * v_rel / m_inv, rel=P_rel)
        lin0, ang0, com = momenta(p, xs)
        lin1, ang1, _ = momenta(p, after)
        # m v + (impulse P q)/m per velocity (3 ops), the two-term momentum sum (2): size m |v|.
        assert np.max(np.abs(lin1 - lin0)) < rounding_bound(5, mom)
        # About the same (pre-impact) centre of mass: positions do not jump.
        x_L, v_L, x_Q, v_Q, R1, Om = ref.unpack_slack(after)
        ang1 = (p.quad_mass * np.cross(x_Q - com, v_Q) + p.load_mass * np.cross(x_L - com, v_L)
                + R1 @ (p.inertia @ Om))
        # Besides the linear part (5): crosses with arms |x - com| (2), R J Omega (6) of size |J Omega|.
        arm = max(np.linalg.norm(x_L - com), np.linalg.norm(x_Q - com))
        ang_tol = rounding_bound(7, arm * mom) + rounding_bound(6, np.linalg.norm(p.inertia @ Om0) + abs(P) * np.linalg.norm(p.offset))
        assert np.max(np.abs(ang1 - ang0)) < ang_tol, f"angular momentum change {ang1 - ang0}"
        # The separating speed becomes -e v_rel: the update v + P q / m (3), v_S1 (5), the
        # difference and dot (4), this test's q against the implementation's (2): 14 ops on |v|.
        _, v_S1 = suspension(p, after)
        assert q @ (after[3:6] - v_S1) == pytest.approx(-e * v_rel, abs=rounding_bound(14, speed))


# ---------------------------------------------------------------------------------------
# Hybrid switching (Rust core)
# ---------------------------------------------------------------------------------------

def hanging_inside(p, d):
    """Quadrotor level at rest at (0, 0, 2); the load at rest d straight below S."""
    x_Q = np.array([0.0, 0.0, 2.0])
    x_S = x_Q + np.asarray(p.offset)
    return ref.pack(x_S - d * E3, np.zeros(3), x_Q, np.zeros(3), np.eye(3), np.zeros(3))


def run(p, x, mode, thrust, moment, dt, duration, **opts):
    events = []
    n = int(round(duration / dt))
    for k in range(n):
        x, mode, ev = oq.hybrid_step(p, x, mode, thrust, moment, dt, t=k * dt, **opts)
        events += ev
    return x, mode, events


def test_a_dropped_load_snaps_at_the_free_fall_time():
    """Quadrotor held by f = m_Q g, load released at rest d < L below S: the cable snaps
    after a free fall of L - d, at t* = sqrt(2 (L - d)/g)."""
    p = oq.Params.paper()
    d = 0.3
    t_star = math.sqrt(2 * (p.cable_length - d) / p.gravity)
    x, mode, ev = run(p, hanging_inside(p, d), "slack", p.quad_mass * p.gravity, np.zeros(3),
                      1e-3, 0.5)
    err = abs(ev[0][0] - t_star)
    print(f"snap at {ev[0][0]:.12f} s, closed form {t_star:.12f} s, error {err:.1e} s")
    assert ev[0][1] == "taut" and err < 1e-9
    assert mode == "taut" and len(ev) == 1


def test_event_times_converge_as_dt_shrinks():
    """A spinning, thrusting quadrotor: the located snap time converges at RK4's order."""
    p = oq.Params.paper()
    xs = hanging_inside(p, 0.5)
    xs[12:21] = ref.nearest_rotation(np.array([[1, 0, 0], [0, 0.9553, -0.2955],
                                               [0, 0.2955, 0.9553]])).reshape(9)
    xs[21:24] = (2.0, -1.0, 3.0)
    f, M = 1.3 * p.quad_mass * p.gravity, np.array([1e-3, 0.0, -5e-4])

    def first(dt):
        x, mode = xs, "slack"
        for k in range(int(1.0 / dt)):
            x, mode, ev = oq.hybrid_step(p, x, mode, f, M, dt, t=k * dt, event_tol=1e-13)
            if ev:
                return ev[0][0]
        raise AssertionError("no event")

    t_ref = first(1e-3 / 32)
    errs = [abs(first(dt) - t_ref) for dt in (16e-3, 8e-3, 4e-3)]
    print("event-time errors for dt = 16, 8, 4 ms:", ", ".join(f"{e:.1e}" for e in errs))
    assert errs[0] / errs[1] > 8 and errs[1] / errs[2] > 8


def test_a_negative_tension_input_slackens_the_cable_at_once():
    p = oq.Params.paper()
    x, mode, ev = oq.hybrid_step(p, oq.hover_state(p), "taut", -1.0, np.zeros(3), 1e-3, t=2.0)
    assert mode == "slack" and ev == [(2.0, "slack", 0.0)]


def test_a_bouncing_load_finishes_in_bounded_time():
    """Zeno: with e = 0.8 the impacts v, e v, e^2 v, ... accumulate at a finite time; the
    rule 'rebounds below contact_speed are inelastic' ends the cascade in taut contact."""
    p = oq.Params.paper().replace(offset=(0.0, 0.0, -0.05))
    start = time.perf_counter()
    x, mode, ev = run(p, hanging_inside(p, 0.6), "slack", 1.5 * p.quad_mass * p.gravity,
                      np.zeros(3), 1e-3, 3.0, restitution=0.8)
    wall = time.perf_counter() - start
    impacts = [e for e in ev if e[1] == "taut"]
    print(f"{len(impacts)} impacts, contact at {impacts[-1][0]:.6f} s, wall {wall:.2f} s")
    assert mode == "taut" and 20 < len(impacts) < 60
    assert all(a[1] != b[1] for a, b in zip(ev, ev[1:])), "events must alternate"
    # (No wall-clock bound: timings live in the benchmarks. Bounded time is the event count
    # above, and the per-step cap of 64 events, tested in the core.)


def test_a_freely_falling_taut_system_does_not_chatter():
    """f = M = 0 from hover: the tension stays 0 up to rounding; hysteresis holds it taut."""
    p = oq.Params.paper()
    _, mode, ev = run(p, oq.hover_state(p), "taut", 0.0, np.zeros(3), 1e-3, 0.5)
    assert mode == "taut" and ev == []


# ---------------------------------------------------------------------------------------
# Argument checks
# ---------------------------------------------------------------------------------------

def test_bad_arguments_raise_value_errors_that_name_them():
    p = oq.Params.paper()
    xs = oq.to_slack(p, oq.hover_state(p))
    with pytest.raises(ValueError, match=r"restitution must be in \[0, 1\].*got 1.5"):
        oq.impact(p, xs, restitution=1.5)
    with pytest.raises(ValueError, match=r"xs must have shape \(24,\) or \(N, 24\)"):
        oq.slack_derivative(p, np.zeros(23), 1.0, np.zeros(3))
    bad = xs.copy()
    bad[12] = 2.0
    with pytest.raises(ValueError, match=r"R \(xs\[12:21\]\)"):     # the argument's name
        oq.to_taut(p, bad)
    on_s = xs.copy()
    on_s[0:3] = suspension(p, xs)[0]
    with pytest.raises(ValueError, match="x_L - x_S"):
        oq.to_taut(p, on_s)
    with pytest.raises(ValueError, match="mode must be 'taut' or 'slack'"):
        oq.hybrid_step(p, xs, "loose", 1.0, np.zeros(3), 1e-3)
    with pytest.raises(ValueError, match="dt must be"):
        oq.hybrid_step(p, xs, "slack", 1.0, np.zeros(3), -1.0)
    nan = xs.copy()
    nan[4] = np.nan
    with pytest.raises(ValueError, match=r"^xs\[4\]"):
        oq.slack_derivative(p, nan, 1.0, np.zeros(3))


def load_reach(p, xs):
    """|x_L - x_S| of the slack state xs (m)."""
    return np.linalg.norm(xs[0:3] - suspension(p, xs)[0])


def test_no_hybrid_step_leaves_the_load_beyond_the_cable():
    """A long step or a fast spin can carry the slack load inside and back out between the
    step's end points (the hostile trial's hybrid_step(p, s, "taut", f, [30, 10, 0], 0.1)
    returned the load 1.42 m from S with L = 1). The impact must be located, or the step
    refused naming dt: never a slack state beyond the cable that the next call refuses.
    Many members: taut and slack starts x moments x step lengths."""
    p = oq.Params.paper()
    rng = np.random.default_rng(15)
    f = p.hover_input()[0]
    starts = [("taut", np.asarray(oq.paper_initial_state(), dtype=float)), ("taut", oq.hover_state(p)),
              ("slack", hanging_inside(p, 0.9)), ("slack", hanging_inside(p, 0.99))]
    starts += [("taut", random_taut_state(rng)) for _ in range(3)]
    moments = [(30.0, 10.0, 0.0), (3.0, 1.0, 0.0), (0.3, -0.2, 0.05), (0.0, 0.0, 5.0), (-10.0, 20.0, 1.0)]
    located = refused = 0
    for mode0, x0 in starts:
        for M in moments:
            for dt in (0.1, 0.05, 0.02, 0.005):
                try:
                    x, mode, ev = oq.hybrid_step(p, x0, mode0, f, M, dt)
                except ValueError as e:
                    # The reach refusal, or the one for a step that overflows (huge spins).
                    refused += 1
                    assert str(e).startswith(("dt must be short enough to locate the taut event",
                                              "state after the step must be finite (the step overflowed")), e
                    continue
                located += sum(kind == "taut" for _, kind, _ in ev)
                if mode == "slack":
                    assert load_reach(p, x) <= (1 + 1e-3) * p.cable_length, (mode0, M, dt, ev)
                try:                                                # the next call takes it
                    oq.hybrid_step(p, x, mode, f, np.zeros(3), 1e-4)
                except ValueError as e:                             # (or overflows: 1e15 rad/s)
                    assert "reach" not in str(e), e
    print(f"{located} taut events located, {refused} steps refused")
    assert located > 0


def test_a_step_whose_flight_overshoots_the_cable_is_taken_in_pieces():
    """Long steps from fast swings or spins whose slack flight RK4 carried beyond the cable
    with no crossing found were refused naming dt (69 of these 3000 members; helper-75's
    item 7): splitting would locate the impact, and the step is now taken in pieces, each
    kept when it agrees with its two halves. None is refused for the reach; every result is
    within the reach or taut, its events are in time order inside the step, no impact
    pushes, and the next call takes it. (That a step taken whole is unchanged, bit for bit,
    and that a split one agrees with the interval in 4096 steps, is the core's test
    `steps_in_pieces_equal_advance_where_it_succeeds_and_resolve_its_flight_refusals`.)
    What is still refused is a step that overflows or leaves SO(3) (too long for RK4 even
    in pieces), or whose pieces of dt/1024 still disagree with their halves (a spin too
    fast for that), each with its own message."""
    p = oq.Params.paper()
    rng = np.random.default_rng(1)
    f = p.hover_input()[0]
    taken = overflow = pieces = 0
    for trial in range(3000):
        x0 = hanging_inside(p, rng.uniform(0.5, 0.999)) if trial % 2 else random_taut_state(rng)
        mode0 = "slack" if trial % 2 else "taut"
        x0 = np.array(x0)
        x0[3:6] += rng.normal(0, 3, 3)
        M, dt, thrust = rng.normal(0, 3, 3), rng.choice([0.2, 0.1, 0.05, 0.02]), f * rng.uniform(0, 3)
        try:
            x, mode, ev = oq.hybrid_step(p, x0, mode0, thrust, M, dt)
        except ValueError as e:
            if str(e).startswith("dt must be short enough for RK4 on the flight: the step was split"):
                assert str(e).endswith(f"take a smaller dt, got {dt} s"), e
                pieces += 1
            else:
                assert str(e).startswith("state after the step must be finite (the step overflowed or left SO(3)"), e
                overflow += 1
            continue
        taken += 1
        if mode == "slack":
            assert load_reach(p, x) <= (1 + 1e-3) * p.cable_length, (trial, ev)
        times = [t for t, _, _ in ev]
        assert times == sorted(times) and all(0.0 <= t <= dt for t in times), (trial, ev)
        assert all(k == "slack" or j >= -p.load_mass * 1e-3 for _, k, j in ev), (trial, ev)
        try:                                                # the next call takes it
            oq.hybrid_step(p, x, mode, thrust, np.zeros(3), 1e-4)
        except ValueError as e:                             # (or overflows: a huge spin)
            assert "reach" not in str(e), e
    print(f"{taken} steps taken, {overflow} refused as overflowing, {pieces} as too fast for pieces")
    assert taken > 2000


# The three members of hostile trial helper-77 that found the split steps' flaws.
_TAUT_OVERFLOW = [-1.780639897263705, -0.7995834678077132, 3.222664668752511, 0.3354421305038132,
                  -0.18904657416632772, -0.10530658465079472, -0.011005852855355732, 0.9411609724024198,
                  -0.3377793587972152, -0.5368533347149008, -0.05070460513459629, -0.12378692059771546,
                  0.17001628421642612, -0.22262615526879348, -0.9599646129370992, 0.8775104255913776,
                  0.47747140643442343, 0.04468231211534446, 0.4484082025115943, -0.8499756767271454,
                  0.2765346865992626, 9.740473583799217, 7.681529784031764, 3.787542251416788]
_SLACK_SPIN = [1.1275969424745833, -1.5186480222201273, 1.1193216941455915, -0.24217577297833964,
               -4.285702299580137, 2.412392164797363, 1.5806585268228053, -1.11113604031372,
               1.5249673738896379, 6.802600698027861, -2.944200941893642, 0.11918851675922817,
               -0.5190585789877327, 0.06539225748402125, -0.852233562024155, 0.8547385898725434,
               0.03928295118202822, -0.5175700848475756, -0.0003668268416984947, -0.9970861058141238,
               -0.07628343876946242, -5.345941393606136, -25.443937258581766, -19.621226642461703]


@pytest.mark.parametrize("dt", [0.2, 0.1])
def test_an_overflow_inside_a_step_is_said_as_one_not_as_a_bad_argument(dt):
    """A finite start on the manifold whose step overflows part-way (a spin pumped up by a
    large moment): the message is the overflow's, at any dt, not "state must be a load away
    from the suspension point ... NaN" (a NaN sub-step taken for the argument)."""
    p = oq.Params.paper()
    M = [7.7757277894997765, 1.812096774216566, -7.478351472109102]
    with pytest.raises(ValueError, match=re.escape("state after the step must be finite (the step overflowed")):
        oq.hybrid_step(p, np.array(_TAUT_OVERFLOW), "taut", 5.75847, M, dt, t=1234.5, restitution=1.0)


def test_no_impact_is_applied_while_the_load_moves_inward():
    """A 0.05 s slack step with a fast spin: the long step's RK4 path crossed L with the load
    moving inward, and the impulse came out negative (-0.42 N s at 46.8 ms, the cable
    pushing). Now the step is taken in pieces and agrees with the interval in 500 steps: the
    same impact, pulling, at the same time, and the same end state."""
    p = oq.Params.paper()
    th, M, e = 10.18221526752848, [1.8028014901653713, -0.04258431628059775, 1.6263704721388292], 0.5
    x, mode, ev = oq.hybrid_step(p, np.array(_SLACK_SPIN), "slack", th, M, 0.05, restitution=e)
    fine, fine_mode, fine_ev = run(p, np.array(_SLACK_SPIN), "slack", th, M, 1e-4, 0.05, restitution=e)
    assert mode == fine_mode and [k for _, k, _ in ev] == [k for _, k, _ in fine_ev], (ev, fine_ev)
    assert all(j >= 0.0 for _, k, j in ev if k == "taut"), ev
    # event times to the located tolerance plus the 1e-4 s run's error; impulses and the end
    # state to RK4's error at the pieces (<= 1e-6 relative per piece, about 1/15 of it kept)
    np.testing.assert_allclose([t for t, _, _ in ev], [t for t, _, _ in fine_ev], rtol=0, atol=1e-7)
    np.testing.assert_allclose([j for _, _, j in ev], [j for _, _, j in fine_ev], rtol=1e-5)
    np.testing.assert_allclose(x, fine, rtol=0, atol=1e-3 * (1 + np.abs(fine)).max())


@pytest.mark.parametrize("speed, dt", [(300.0, 0.2), (100.0, 0.5), (1000.0, 0.05)])
def test_a_step_too_fast_for_its_flight_is_accurate_or_refused_not_nonsense(speed, dt):
    """A slack load 0.5 m below S thrown sideways at `speed` with e = 0.9 under hover thrust:
    split into plain halves, these steps came back finite with the energy grown by up to
    1e12 (7e15 J from 3.9e3 J). Now each is refused naming dt, or agrees with the interval in
    4000 steps."""
    p = oq.Params(offset=[0.0, 0.0, 0.0])
    f = (p.quad_mass + p.load_mass) * p.gravity
    x0 = np.array(hanging_inside(p, 0.5))
    x0[3] = speed
    try:
        x, mode, _ = oq.hybrid_step(p, x0, "slack", f, np.zeros(3), dt, restitution=0.9)
    except ValueError as e:
        assert str(e).startswith("dt must be short enough") and str(e).endswith(f"got {dt} s"), e
        return
    fine, fine_mode, _ = run(p, x0, "slack", f, np.zeros(3), dt / 4000, dt, restitution=0.9)
    assert mode == fine_mode
    np.testing.assert_allclose(x, fine, rtol=0, atol=1e-3 * (1 + np.abs(fine)).max())


def test_a_long_steps_first_impact_does_not_depend_on_the_step_length():
    """The located impact is a root of the gap along RK4 steps of every length from the
    step's start, so a step of 0.02, 0.05 or 0.1 s that contains it finds the same time
    (to the event tolerance); with the end points alone the 0.05 and 0.1 s steps found none
    and the 0.02 s step one at a time where the load was inside."""
    p = oq.Params.paper()
    s, f = np.asarray(oq.paper_initial_state(), dtype=float), p.hover_input()[0]
    times = []
    for dt in (0.02, 0.05, 0.1):
        _, _, ev = oq.hybrid_step(p, s, "taut", f, [30.0, 10.0, 0.0], dt, event_tol=1e-12)
        taut = [t for t, kind, _ in ev if kind == "taut"]
        assert taut, (dt, ev)
        times.append(taut[0])
    assert max(times) - min(times) < 1e-10, times


def test_a_long_step_that_ends_inside_finds_the_impact_it_hides():
    """Both end points of a 0.3 s slack step inside the cable, the load out past L and back
    in between (hostile trial helper-75: no event with dt = 0.3 s, an impact at 0.217 s with
    0.1 and 0.03 s): a step long for its motion is probed, and the impact found is within
    the coarse step's accuracy of the fine steps' one."""
    p = oq.Params.paper()
    xs = np.array([-0.10351661682696933, 0.7961076572445133, 0.4360723941942142, 0.8810134021866852,
                   0.5748194759246261, 1.308066646989824, 0, 0, 0, 0.8037708242115854, 0.6306090386144806,
                   1.2584526298660157, -0.032991891837486964, 0.1214732882910084, -0.9920462566356234,
                   0.9994043583887813, -0.006043246127687141, -0.03397657442634555, -0.010122425919331934,
                   -0.9925763040733997, -0.12120155562325885, 0, 0, 0])
    f, M = 5.6, np.array([0.006016496219046117, 0.001063767465208629, 0.028578136993675077])

    def first_taut(dt):
        x, mode, t = xs, "slack", 0.0
        while t < 0.3 - 1e-12:
            x, mode, ev = oq.hybrid_step(p, x, mode, f, M, dt, t=t)
            if mode == "slack":
                assert load_reach(p, x) <= (1 + 1e-3) * p.cable_length
            taut = [e[0] for e in ev if e[1] == "taut"]
            if taut:
                return taut[0]
            t += dt
        return None

    fine = first_taut(0.003)
    assert fine is not None and abs(first_taut(0.03) - fine) < 1e-3
    coarse = first_taut(0.3)
    assert coarse is not None and abs(coarse - fine) < 0.01, (coarse, fine)


@pytest.mark.parametrize("dt, kw", [(0.1, dict(cable="hybrid", restitution=1.0)), (0.07, {}),
                                    (0.03, dict(cable="hybrid")), (0.01, dict(cable="hybrid", restitution=0.9))])
def test_times_in_a_divergence_message_are_the_times_meant_not_float_noise(dt, kw):
    """k * dt sums to 0.30000000000000004 for k = 3, dt = 0.1 (helper-78): the message says
    "t = 0.3 s" (12 significant digits) and ``.time`` keeps the exact value; the times of a
    hybrid refusal inside it are printed the same way."""
    p = oq.Params.paper()
    with pytest.raises(oq.DivergenceError) as info:
        oq.simulate(p, oq.OffsetController(p, oq.Circle(3.0, 0.3)), duration=5.0, dt=dt, warn=False, **kw)
    said, e = str(info.value), info.value
    assert said.startswith(f"simulation diverged at t = {float(f'{e.time:.11e}')!r} s (step {e.step}): "), said
    for t in re.findall(r"t = ([0-9.e+-]+) s", said):
        assert len(t.replace(".", "").lstrip("0")) <= 12, said
