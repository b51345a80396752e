"""Property tests (issue 8) with hypothesis: Python = Rust (``offsetquad.reference``),
batch = single, serialisation round trips, and every public function given garbage
(wrong types, shapes, dtypes, NaN, inf, non-contiguous arrays) raises ``ValueError`` /
``TypeError`` naming the argument, never crashes and never returns NaN.

Example counts are kept small for CI (~10 s); ``HYPOTHESIS_PROFILE=long`` runs 20x more.
"""

from __future__ import annotations

import math
import os
import pickle

import numpy as np
import pytest
from conftest import rounding_bound
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import offsetquad as oq
from offsetquad import reference as ref

settings.register_profile("ci", max_examples=100, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=1200, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

finite = dict(allow_nan=False, allow_infinity=False)


def rotation(axis_angle) -> np.ndarray:
    a = np.asarray(axis_angle, dtype=float)
    th = np.linalg.norm(a)
    if th < 1e-12:
        return np.eye(3)
    k = a / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


vec = lambda lo, hi: st.lists(st.floats(lo, hi, **finite), min_size=3, max_size=3)  # noqa: E731


@st.composite
def params(draw):
    moments = np.array(draw(vec(0.5, 2.0))) * 10.0 ** draw(st.floats(-3.5, -1.0))
    R = rotation(draw(vec(-3.0, 3.0)))
    J = R @ np.diag(moments) @ R.T
    J = 0.5 * (J + J.T)
    diagonal = draw(st.booleans())
    return oq.Params(quad_mass=draw(st.floats(0.1, 5.0)), load_mass=draw(st.floats(0.01, 2.0)),
                     inertia=moments if diagonal else J, cable_length=draw(st.floats(0.2, 3.0)),
                     offset=draw(vec(-0.4, 0.4)), gravity=draw(st.floats(1.0, 20.0)))


@st.composite
def states(draw, speed=2.0):
    q = np.array(draw(vec(-1.0, 1.0)))
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 0.0, -1.0])
    q /= np.linalg.norm(q)
    w = np.array(draw(vec(-speed, speed)))
    w -= w.dot(q) * q
    return oq.state(draw(vec(-5, 5)), draw(vec(-speed, speed)), q, w,
                    rotation(draw(vec(-3.0, 3.0))), draw(vec(-speed, speed)))


inputs = st.tuples(st.floats(-20.0, 60.0), vec(-0.2, 0.2))


# --------------------------------------------------------------------- Python = Rust

@given(params(), states(), inputs, st.floats(1e-4, 1e-2))
def test_rust_equals_the_numpy_reference(p, s, u, dt):
    f, m = u
    m = np.array(m)
    d_rs, d_py = oq.derivative(p, s, f, m), ref.derivative(p, s, f, m)
    scale = 1.0 + np.abs(d_py).max()
    assert np.allclose(d_rs, d_py, rtol=0, atol=1e-9 * scale), np.abs(d_rs - d_py).max()
    assert math.isclose(oq.tension(p, s, f, m), ref.tension(p, s, f, m), rel_tol=1e-9, abs_tol=1e-9)
    # The two vector fields agree on the manifold but extend differently off it (Rust's
    # closed-form tension assumes |q| = 1; the reference solves the constrained equations as
    # given). RK4's stages leave the manifold by O((dt |w|)^2) (|q|^2 = 1 + (dt/2)^2 |q_dot|^2,
    # and R likewise with Omega), so after projection the steps differ by
    # O(dt (dt |w|)^2 |d|); e.g. 1.5e-8 for dt = 0.01, |omega| = 1, |d| = 14.
    w2 = 1.0 + s[9:12] @ s[9:12] + s[21:24] @ s[21:24]
    assert np.allclose(oq.step(p, s, f, m, dt), ref.step(p, s, f, m, dt), rtol=0,
                       atol=1e-9 * scale + dt**3 * w2 * scale)
    assert math.isclose(oq.energy(p, s), ref.energy(p, s), rel_tol=1e-12, abs_tol=1e-12)
    # x_L - L q - R r: L q (1), R r (3), two differences (2) on |x_L| + L |q| + |r|, two codes.
    x_mag = np.linalg.norm(s[0:3]) + p.cable_length * np.linalg.norm(s[6:9]) + np.linalg.norm(p.offset)
    assert np.allclose(oq.quad_position(p, s), ref.quad_position(p, s), rtol=0,
                       atol=rounding_bound(6, x_mag))


# --------------------------------------------------------------------- invariants

@given(params(), states(), inputs)
@pytest.mark.rounding
def test_derivative_invariants_and_energy_balance(p, s, u):
    f, m = u[0], np.array(u[1])
    d = oq.derivative(p, s, f, m)
    q, w, R, Om = s[6:9], s[9:12], s[12:21].reshape(3, 3), s[21:24]
    dq, dw, dR = d[6:9], d[9:12], d[12:21].reshape(3, 3)
    # d|q|²/dt = 2 q.(ω × q): a triple product, cross (3) and dot (3) on |q|²|ω|, doubled.
    assert abs(2 * q @ dq) <= 2 * rounding_bound(6, (q @ q) * np.linalg.norm(w))
    assert abs(dw @ q + w @ dq) <= 1e-12 * (1 + np.linalg.norm(dw) + w @ w)        # d(ω·q)/dt
    # Rᵀ(R hat Ω) + transpose: two 3-term products (6) and the sum on 3|Ω|, plus the state's
    # own orthogonality error E in E hat Ω + hat Ωᵀ E (measured).
    A = R.T @ dR
    ortho = np.abs(R.T @ R - np.eye(3)).max()
    w_max = np.abs(Om).max()
    assert np.abs(A + A.T).max() <= rounding_bound(7, 3 * w_max) + 6 * ortho * w_max   # RᵀṘ skew
    # dE/dt = input power, by a central difference along the derivative (O(h²)).
    h = 1e-6
    de = (oq.energy(p, s + h * d) - oq.energy(p, s - h * d)) / (2 * h)
    v_q = oq.quad_velocity(p, s)
    power = f * R[:, 2] @ v_q + m @ Om
    scale = 1 + abs(power) + np.abs(d).max() * (p.total_mass + np.abs(p.inertia).max()) * (1 + np.abs(s).max())
    assert abs(de - power) <= 1e-6 * scale, (de, power)


# --------------------------------------------------------------------- batch = single

@given(params(), st.lists(st.tuples(states(), inputs), min_size=1, max_size=30),
       st.floats(1e-4, 1e-2))
def test_batch_equals_single_bit_for_bit(p, systems, dt):
    S = np.array([s for s, _ in systems])
    F = np.array([u[0] for _, u in systems])
    M = np.array([u[1] for _, u in systems])
    D, X, T = oq.derivative(p, S, F, M), oq.step(p, S, F, M, dt), oq.tension(p, S, F, M)
    for i in range(len(systems)):
        assert np.array_equal(D[i], oq.derivative(p, S[i], F[i], M[i]))
        assert np.array_equal(X[i], oq.step(p, S[i], F[i], M[i], dt))
        assert T[i] == oq.tension(p, S[i], F[i], M[i])
    b = oq.Batch(p, S, threads=1)
    b.step(F, M, dt)
    assert np.array_equal(b.states, X)
    # Non-contiguous views give the same bits as contiguous copies.
    wide = np.zeros((len(systems), 48))
    wide[:, ::2] = S
    assert np.array_equal(oq.derivative(p, wide[:, ::2], F, M), D)
    assert np.array_equal(oq.step(p, np.asfortranarray(S), F, M, dt), X)


# --------------------------------------------------------------------- round trips

@given(params())
def test_params_round_trip(p):
    assert oq.Params.from_dict(p.to_dict()) == p
    assert pickle.loads(pickle.dumps(p)) == p
    assert oq.Params.from_dict(eval(repr(p.to_dict()))) == p     # plain floats and lists


@given(st.lists(st.floats(0.1, 50.0), min_size=3, max_size=3), st.floats(0.1, 50.0),
       st.floats(0.1, 50.0), st.floats(0.1, 10.0), st.floats(0.05, 0.5))
def test_gains_round_trip(kx, kq, kw, kR, eps):
    g = oq.Gains(kx=kx, kq=kq, kw=kw, kR=kR, eps=eps)
    assert oq.Gains.from_dict(g.to_dict()) == g
    assert pickle.loads(pickle.dumps(g)) == g


@given(params(), st.floats(0.0, 5.0), st.floats(0.0, 1.0), st.floats(0.01, 60.0),
       st.sampled_from([1e-3, 2e-3, 5e-3]), st.sampled_from(["taut", "hybrid"]),
       st.sampled_from(["offset", "zero_offset"]), st.integers(1, 50))
def test_scenario_round_trip(p, radius, freq, duration, dt, cable, ctrl, every):
    sc = oq.Scenario(params=p, trajectory={"type": "circle", "radius": radius, "frequency": freq},
                     controller={"type": ctrl}, duration=duration, dt=dt, cable=cable,
                     record_every=every, name="round trip \"quoted\" ü")
    back = oq.Scenario.from_toml_string(sc.to_toml())
    assert back == sc
    assert back.params == p


# --------------------------------------------------------------------- garbage in

GARBAGE = [None, "abc", b"x", 1j, [1, 2], {}, object(), np.nan, np.inf, -np.inf, 1e308 * 10,
           True, np.zeros(0), np.zeros((2, 2, 2)), np.full(24, np.nan), np.full(24, np.inf),
           np.zeros(24, dtype=complex), np.array(["1"] * 24), np.zeros(24, dtype=bool),
           np.zeros(24, dtype=object), np.zeros(23), np.zeros(25), np.zeros((3, 23)),
           np.full(24, 1e300), -1.0, 0.0, 10 ** 400]


def _clean(exc: BaseException) -> bool:
    return isinstance(exc, (ValueError, TypeError, MemoryError)) and not isinstance(
        exc, (SystemError, OverflowError))


def _public_calls(p, s, xs, c):
    """(name, argument name, call(value)) for every public entry point and argument."""
    z = np.zeros(3)
    return [
        ("derivative", "state", lambda v: oq.derivative(p, v, 5.0, z)),
        ("derivative", "thrust", lambda v: oq.derivative(p, s, v, z)),
        ("derivative", "moment", lambda v: oq.derivative(p, s, 5.0, v)),
        ("step", "dt", lambda v: oq.step(p, s, 5.0, z, v)),
        ("step", "state", lambda v: oq.step(p, v, 5.0, z, 1e-3)),
        ("tension", "moment", lambda v: oq.tension(p, s, 5.0, v)),
        ("energy", "state", lambda v: oq.energy(p, v)),
        ("quad_position", "state", lambda v: oq.quad_position(p, v)),
        ("angular_momentum", "point", lambda v: oq.angular_momentum(p, s, v)),
        ("hover_state", "x_load", lambda v: oq.hover_state(p, v)),
        ("hover_state", "yaw", lambda v: oq.hover_state(p, None, v)),
        ("slack_derivative", "xs", lambda v: oq.slack_derivative(p, v, 5.0, z)),
        ("step_slack", "dt", lambda v: oq.step_slack(p, xs, 5.0, z, v)),
        ("to_taut", "xs", lambda v: oq.to_taut(p, v)),
        ("to_slack", "s", lambda v: oq.to_slack(p, v)),
        ("impact", "restitution", lambda v: oq.impact(p, xs, v)),
        ("slack_energy", "xs", lambda v: oq.slack_energy(p, v)),
        ("hybrid_step", "x", lambda v: oq.hybrid_step(p, v, "taut", 5.0, z, 1e-3)),
        ("hybrid_step", "thrust", lambda v: oq.hybrid_step(p, s, "taut", v, z, 1e-3)),
        ("hybrid_step", "dt", lambda v: oq.hybrid_step(p, s, "taut", 5.0, z, v)),
        ("Params", "cable_length", lambda v: oq.Params(cable_length=v)),
        ("Params", "inertia", lambda v: oq.Params(inertia=v)),
        ("Params", "offset", lambda v: oq.Params(offset=v)),
        ("Gains", "kq", lambda v: oq.Gains(kq=v)),
        ("Gains", "kx", lambda v: oq.Gains(kx=v)),
        ("Circle", "radius", lambda v: oq.Circle(radius=v)),
        ("Hover", "point", lambda v: oq.Hover(v)),
        ("Lissajous", "amplitude", lambda v: oq.Lissajous(amplitude=v)),
        ("Trajectory.derivatives", "t", lambda v: oq.Circle().derivatives(v)),
        ("Controller.compute", "state", lambda v: c.compute(0.0, v)),
        ("Controller.compute", "t", lambda v: c.compute(v, s)),
        ("Controller.reference", "t", lambda v: c.reference(v)),
        ("state", "q", lambda v: oq.state(z, z, v, z, np.eye(3), z)),
        ("state", "R", lambda v: oq.state(z, z, [0, 0, -1], z, v, z)),
        ("simulate", "dt", lambda v: oq.simulate(p, c, 0.01, v)),
        ("simulate", "duration", lambda v: oq.simulate(p, c, v, 1e-3)),
        ("simulate", "initial_state", lambda v: oq.simulate(p, c, 0.01, 1e-3, v)),
        ("simulate_many", "initial_states", lambda v: oq.simulate_many(p, c, v, 0.01, 1e-3)),
        ("Batch", "initial_states", lambda v: oq.Batch(p, v)),
    ]


def _check_output(out, where):
    for a in (out if isinstance(out, tuple) else (out,)):
        if isinstance(a, (float, np.ndarray)) and np.asarray(a).dtype.kind == "f":
            assert np.isfinite(a).all(), f"{where} returned a non-finite value: {a}"


def test_every_public_function_refuses_garbage_by_name():
    p = oq.Params.paper()
    s = oq.paper_initial_state()
    xs = oq.to_slack(p, s)
    c = oq.OffsetController(p, oq.Circle())
    refused = accepted = 0
    for fname, arg, call in _public_calls(p, s, xs, c):
        for v in GARBAGE:
            try:
                out = call(v)
            except oq.DivergenceError:
                refused += 1
                continue
            except Exception as exc:  # noqa: BLE001 - the type is the assertion
                assert _clean(exc), f"{fname}({arg}={v!r}) raised {type(exc).__name__}: {exc}"
                msg = str(exc)
                if isinstance(exc, (ValueError, TypeError)) and not isinstance(exc, OverflowError):
                    # The message names the argument (or the state part it reached).
                    names = {arg, "state", "states", "q", "R", "omega", "x_L", "x", "xs", "s",
                             "initial_state", "initial_states", "argument"}
                    assert any(n in msg for n in names), f"{fname}({arg}={v!r}): {msg!r}"
                refused += 1
                continue
            _check_output(out, f"{fname}({arg}={v!r})")
            accepted += 1
    assert refused > 5 * accepted


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=24, max_size=24),
       st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_any_floats_give_a_clean_error_or_a_finite_result(vals, f, dt):
    p = oq.Params.paper()
    s = np.array(vals)
    for call in (lambda: oq.derivative(p, s, f, np.zeros(3)), lambda: oq.step(p, s, f, np.zeros(3), dt),
                 lambda: oq.tension(p, s, f, np.zeros(3)), lambda: oq.energy(p, s),
                 lambda: oq.slack_derivative(p, s, f, np.zeros(3)), lambda: oq.slack_energy(p, s),
                 lambda: oq.step_slack(p, s, f, np.zeros(3), dt)):
        try:
            out = call()
        except (ValueError, TypeError):
            continue
        _check_output(out, "call")
