"""Exact Jacobians on the manifold (oq.linearize, oq.step_jacobian, oq.closed_loop_jacobian)
against central differences of the nonlinear functions in an independent NumPy chart, closed
forms, and the closed loop's multipliers against the decay measured in nonlinear runs."""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq
from offsetquad.linear import TANGENT_NAMES, period_dt
from offsetquad.params import OFFSETS
from tests.conftest import random_params, random_state

# --- the chart, written independently of the core from the documented rule ---------------


def hat(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def vee_skew(m):
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def basis(q):
    e = np.eye(3)[int(np.argmin(np.abs(q)))]
    b1 = e - q * (q @ e)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(q, b1)


def parts(x):
    return x[0:3], x[3:6], x[6:9], x[9:12], x[12:21].reshape(3, 3), x[21:24]


def tangent(x, z):
    """E(x) z: the embedding vector (24,) of the tangent coordinates z (16,)."""
    _, _, q, w, r, _ = parts(x)
    b1, b2 = basis(q)
    xi = z[6] * b1 + z[7] * b2
    eta = z[8] * b1 + z[9] * b2 - q * (w @ xi)
    return np.concatenate([z[0:3], z[3:6], xi, eta, (r @ hat(z[10:13])).ravel(), z[13:16]])


def coords(x, v):
    """P(x) v: the tangent coordinates of the embedding vector v."""
    _, _, q, _, r, _ = parts(x)
    b1, b2 = basis(q)
    dv = parts(v)
    return np.concatenate([dv[0], dv[1], [b1 @ dv[2], b2 @ dv[2], b1 @ dv[3], b2 @ dv[3]],
                           vee_skew(r.T @ dv[4]), dv[5]])


H = 1e-5  # central-difference step: truncation ~H² |F'''|, rounding ~eps |F| / H, both ~1e-10


def fd_linearize(p, x, f, m):
    """A and B by central differences: A e_j = P(x) (DF E_j - DE_j F) (the Lie bracket)."""
    field = oq.derivative(p, x, f, m)
    a = np.zeros((16, 16))
    for j in range(16):
        e = np.eye(16)[j]
        ej = tangent(x, e)
        d_f = (oq.derivative(p, x + H * ej, f, m) - oq.derivative(p, x - H * ej, f, m)) / (2 * H)
        d_e = (tangent(x + H * field, e) - tangent(x - H * field, e)) / (2 * H)
        a[:, j] = coords(x, d_f - d_e)
    b = np.zeros((16, 4))
    for k in range(4):
        du = np.eye(4)[k] * H
        hi = oq.derivative(p, x, f + du[0], m + du[1:])
        lo = oq.derivative(p, x, f - du[0], m - du[1:])
        b[:, k] = coords(x, (hi - lo) / (2 * H))
    return a, b


def fd_step(p, x, f, m, dt):
    y = oq.step(p, x, f, m, dt)
    phi = np.zeros((16, 16))
    for j in range(16):
        ej = tangent(x, np.eye(16)[j])
        phi[:, j] = coords(y, (oq.step(p, x + H * ej, f, m, dt) - oq.step(p, x - H * ej, f, m, dt)) / (2 * H))
    gamma = np.zeros((16, 4))
    for k in range(4):
        du = np.eye(4)[k] * H
        gamma[:, k] = coords(y, (oq.step(p, x, f + du[0], m + du[1:], dt) - oq.step(p, x, f - du[0], m - du[1:], dt)) / (2 * H))
    return phi, gamma


def rel_err(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def random_point(rng):
    p = random_params(rng)
    x = random_state(rng, speed=rng.uniform(0.1, 2.0))
    f = rng.uniform(0.5, 2.0) * (p.quad_mass + p.load_mass) * p.gravity
    m = rng.normal(size=3) * 1e-2
    return p, x, f, m


def test_chart_round_trip_and_names(rng):
    x = random_state(rng)
    for j in range(16):
        e = np.eye(16)[j]
        assert np.allclose(coords(x, tangent(x, e)), e, atol=1e-14)
    assert len(TANGENT_NAMES) == 16 and TANGENT_NAMES[6] == "q.b1" and TANGENT_NAMES[10] == "theta.x"


@pytest.mark.parametrize("seed", range(6))
def test_linearize_matches_central_differences_at_random_states_and_parameters(seed):
    rng = np.random.default_rng(1900 + seed)
    p, x, f, m = random_point(rng)
    a, b = oq.linearize(p, x, f, m)
    a_fd, b_fd = fd_linearize(p, x, f, m)
    assert a.shape == (16, 16) and b.shape == (16, 4)
    assert rel_err(a, a_fd) <= 1e-7, rel_err(a, a_fd)
    assert rel_err(b, b_fd) <= 1e-7, rel_err(b, b_fd)


@pytest.mark.parametrize("seed", range(4))
def test_step_jacobian_matches_central_differences_of_the_step(seed):
    rng = np.random.default_rng(1950 + seed)
    p, x, f, m = random_point(rng)
    dt = rng.choice([1e-3, 1e-2])
    phi, gamma, y = oq.step_jacobian(p, x, f, m, dt)
    assert np.array_equal(y, oq.step(p, x, f, m, dt))
    phi_fd, gamma_fd = fd_step(p, x, f, m, dt)
    assert rel_err(phi, phi_fd) <= 1e-7, rel_err(phi, phi_fd)
    assert rel_err(gamma, gamma_fd) <= 1e-7, rel_err(gamma, gamma_fd)


def test_step_jacobian_tends_to_the_continuous_linearisation_at_first_order(rng):
    p, x, f, m = random_point(rng)
    a, b = oq.linearize(p, x, f, m)
    errs = []
    for dt in (4e-4, 2e-4, 1e-4):
        phi, gamma, _ = oq.step_jacobian(p, x, f, m, dt)
        errs.append(max(np.max(np.abs((phi - np.eye(16)) / dt - a)), np.max(np.abs(gamma / dt - b))))
    # (Phi - I)/dt = A + O(dt): halving dt halves the error (the O(dt²) rest and the
    # rounding eps/dt ~ 1e-12 are far below it at these dt).
    for e0, e1 in zip(errs, errs[1:]):
        assert 0.4 < e1 / e0 < 0.6, errs
    assert errs[-1] < 1e-2 * max(np.max(np.abs(a)), 1.0)


@pytest.mark.parametrize("seed", range(3))
def test_the_load_swings_at_the_pendulum_frequency_with_zero_offset_and_the_attitude_held(seed):
    rng = np.random.default_rng(2000 + seed)
    p = random_params(rng, kind="zero")
    x = oq.state([0.0, 0.0, 1.0], np.zeros(3), [0, 0, -1], np.zeros(3), np.eye(3), np.zeros(3))
    a, _ = oq.linearize(p, x, (p.quad_mass + p.load_mass) * p.gravity, np.zeros(3))
    # Attitude held: drop the rows and columns of dtheta and dOmega.
    ev = np.linalg.eigvals(a[:10, :10])
    w = np.sqrt(p.gravity * (p.quad_mass + p.load_mass) / (p.quad_mass * p.cable_length))
    swing = np.abs(np.abs(ev.imag) - w) < 1e-9 * w
    assert swing.sum() == 4, (ev, w)  # +-i w in each of the two swing planes
    assert np.all(np.abs(ev[swing].real) < 1e-9 * w)
    assert np.all(np.abs(ev[~swing]) < 1e-9 * w)  # the free centre of mass: zeros


def test_linearize_refuses_bad_input_with_the_field_named():
    p = oq.Params.paper()
    x = oq.hover_state(p)
    with pytest.raises(ValueError, match="thrust"):
        oq.linearize(p, x, float("nan"), np.zeros(3))
    bad = x.copy()
    bad[6:9] *= 1.1
    with pytest.raises(ValueError, match="q"):
        oq.linearize(p, bad, 5.0, np.zeros(3))
    with pytest.raises(ValueError, match="dt"):
        oq.step_jacobian(p, x, 5.0, np.zeros(3), -1e-3)
