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


# --- the closed loop ----------------------------------------------------------------------


def retract(x, z):
    """The state at tangent coordinates z from x (q normalised, omega made tangent, R exp)."""
    y = x + tangent(x, z)
    q = y[6:9] / np.linalg.norm(y[6:9])
    w = y[9:12] - q * (q @ y[9:12])
    th = z[10:13]
    a = np.linalg.norm(th)
    k = hat(th)
    rot = x[12:21].reshape(3, 3) @ (np.eye(3) + np.sin(a) / a * k + (1 - np.cos(a)) / a ** 2 * k @ k)
    return np.concatenate([y[0:6], q, w, rot.ravel(), y[21:24]])


def difference(x, y):
    """Coordinates at x of the nearby state y (vee of R_x^T R_y for the attitude)."""
    d = y - x
    d[12:21] = y[12:21]
    return coords(x, d)


@pytest.mark.parametrize("offset", sorted(OFFSETS))
@pytest.mark.parametrize("frequency", [0.05, 0.1, 0.2, 0.3])
def test_the_slowest_floquet_multiplier_predicts_the_decay_of_a_perturbed_paper_run(frequency, offset):
    p = oq.Params.paper().replace(offset=OFFSETS[offset])
    c = oq.OffsetController(p, oq.Circle(frequency=frequency))
    period = 1.0 / frequency
    s = oq.floquet(p, c, period_dt(period, 2e-3))
    assert s.residual < 1e-9 and s.stable
    # The multipliers are the eigenvalues of the monodromy matrix returned with them.
    ev = np.linalg.eigvals(s.monodromy)
    np.seterr(divide="ignore")  # exact zero multipliers (memory the loop overwrites) have rate inf
    # Both eigensolvers are backward stable: eigenvalues of M + E with ‖E‖ ≈ n eps ‖M‖ (n the
    # size). A well-separated multiplier moves by that times its condition number (rtol); the
    # rounding-level ones (~1e-15, a cluster at 0: memory the loop overwrites) are noise of
    # size ‖E‖ in each solver, so the absolute tolerance is 100 n eps ‖M‖ (a 1e-16 change of
    # the feed-forward moved one from 3e-16 to 1.1e-14 against a fixed 1e-14).
    n = s.monodromy.shape[0]
    atol = 100 * n * np.finfo(float).eps * np.linalg.norm(s.monodromy, 2)
    assert np.allclose(np.sort(np.abs(ev))[::-1], np.abs(s.multipliers), rtol=1e-9, atol=atol)
    # Perturb the orbit, run both nonlinear loops, and read the perturbation at t = k period in
    # the modes of the slow cluster (rates within 20 % of the slowest: the x and y pairs are
    # nearly equal), whose real basis the state coordinates resolve.
    rates = -np.log(np.abs(ev)) / period
    vals, vecs = np.linalg.eig(s.monodromy)
    slow = np.abs(-np.log(np.abs(vals)) / period - s.slowest_rate) < 0.2 * s.slowest_rate
    fast = rates[rates > 1.2 * s.slowest_rate].min()
    top = int(np.argmax(np.abs(vals)))
    cols = [vecs[:16, top].real, vecs[:16, top].imag]
    others = [i for i in np.flatnonzero(slow) if i != top and not np.isclose(vals[i], np.conj(vals[top]))]
    for i in others:
        cols += [vecs[:16, i].real, vecs[:16, i].imag]
    basis = np.stack(cols, axis=1)
    n_periods = max(3, int(np.ceil(20.0 / (s.slowest_rate * period))) + 1)
    x0 = s.state
    x1 = retract(x0, np.random.default_rng(19).normal(size=16) * 1e-3)
    runs = [oq.simulate(p, c, duration=n_periods * period, dt=s.dt, initial_state=x, warn=False) for x in (x0, x1)]
    amps = []
    for k in range(n_periods + 1):
        d = difference(runs[0].states[k * s.steps], runs[1].states[k * s.steps])
        coef = np.linalg.lstsq(basis, d, rcond=None)[0]
        amps.append(np.hypot(coef[0], coef[1]))
    amps = np.array(amps)
    # Use the periods after the faster modes fell below 1e-3 of the slow ones and before the
    # perturbation reaches 1e-11 (rounding of the two runs' difference is ~1e-15).
    k0 = int(np.ceil(np.log(1e3) / ((fast - s.slowest_rate) * period)))
    ks = np.array([k for k in range(k0, n_periods + 1) if amps[k] > 1e-11])
    assert len(ks) >= 2, amps
    measured = -np.polyfit(ks * period, np.log(amps[ks]), 1)[0]
    assert abs(measured - s.slowest_rate) <= 0.05 * s.slowest_rate, (measured, s.slowest_rate, amps)


def test_hover_fixed_points_and_eigenvalues_of_every_controller_kind():
    p = oq.Params.paper()
    dt = 1e-3
    kinds = {
        "paper": oq.OffsetController(p, oq.Hover()),
        "estimate": oq.OffsetController(p, oq.Hover(), w2="estimate"),
        "exact": oq.OffsetController(p, oq.Hover(), gains=oq.Gains.exact(), variant="exact"),
        "C_Z": oq.ZeroOffsetController(p, oq.Hover()),
    }
    for name, c in kinds.items():
        s = oq.closed_loop_eigenvalues(p, c, dt)
        assert s.stable and s.steps == 1 and s.residual < 1e-9, (name, s)
        # The fixed point: one nonlinear sample from it returns to it.
        c.reset()
        x = s.state
        for k in range(3):  # settle the memory at the fixed state
            f, m = c.compute(k * dt, x, dt=dt)
        y = oq.step(p, x, f, m, dt)
        assert np.max(np.abs(y - x)) < 1e-9, name
        # The eigenvalues are those of the sample Jacobian there (state columns and rows
        # against central differences of compute + step).
        j, names = oq.closed_loop_jacobian(p, c, 3 * dt, x, dt)
        fd = np.zeros((16, 16))
        for i in range(16):
            e = tangent(x, np.eye(16)[i]) * H
            hi = oq.step(p, x + e, *c.compute(3 * dt, x + e, dt=dt, advance=False), dt)
            lo = oq.step(p, x - e, *c.compute(3 * dt, x - e, dt=dt, advance=False), dt)
            fd[:, i] = coords(y, (hi - lo) / (2 * H))
        assert rel_err(j[:16, :16], fd) < 1e-6, (name, rel_err(j[:16, :16], fd))
        ev = np.sort(np.abs(np.linalg.eigvals(j)))[::-1]
        assert np.allclose(ev, np.abs(s.multipliers), rtol=1e-6, atol=1e-12), name
        assert s.slowest_rate == pytest.approx(-np.log(ev[0]) / dt, rel=1e-6)
    # C_O hovers at the reference with the trim input; C_Z, which ignores the offset, does not.
    assert np.max(np.abs(oq.closed_loop_eigenvalues(p, kinds["paper"], dt).state - oq.hover_state(p))) < 1e-9
    assert np.max(np.abs(oq.closed_loop_eigenvalues(p, kinds["C_Z"], dt).state - oq.hover_state(p))) > 1e-3


def test_floquet_and_eigenvalues_refuse_what_they_cannot_do():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(frequency=0.3))
    with pytest.raises(ValueError, match="dt"):
        oq.floquet(p, c, 1e-3)  # 1/0.3 s is not a whole number of ms
    with pytest.raises(ValueError, match="trajectory"):
        oq.closed_loop_eigenvalues(p, c, 1e-3)
    with pytest.raises(TypeError, match="controller"):
        oq.floquet(p, oq.QuadAttitudeController(p, lambda t: (np.eye(3), np.zeros(3), np.zeros(3), 5.0)), 1e-3)


def test_the_readme_stability_table_is_the_current_output_and_every_multiplier_is_inside():
    from pathlib import Path

    from offsetquad.linear import stability_markdown, stability_rows

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    start, end = "<!-- stability-table:start -->\n", "<!-- stability-table:end -->"
    rows = stability_rows()
    assert all(r[4] < 1.0 for r in rows), rows
    assert readme.split(start, 1)[1].split(end, 1)[0] == stability_markdown(rows), "regenerate the README stability table"


def test_the_readme_gain_study_is_the_studys_output_and_its_best_point_recomputes():
    import importlib.util
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("gain_study", root / "docs" / "stability" / "gain_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    result = json.loads((root / "docs" / "stability" / "gain_study.json").read_text(encoding="utf-8"))
    readme = (root / "README.md").read_text(encoding="utf-8")
    start, end = "<!-- gain-study:start -->\n", "<!-- gain-study:end -->"
    assert readme.split(start, 1)[1].split(end, 1)[0] == study.markdown(result), "rerun docs/stability/gain_study.py"
    for name in ("best", "paper"):
        point = {k: result[name][k] for k in study.GRID}
        again = study.evaluate(point)
        assert again["slowest_rate"] == pytest.approx(result[name]["slowest_rate"], rel=1e-9)
        assert again["largest_multiplier"] < 1.0
    assert result["best"]["slowest_rate"] == max(r["slowest_rate"] for r in result["rows"] if r["largest_multiplier"] < 1.0)


@pytest.mark.parametrize("call", [
    lambda p, x, f, m: oq.linearize(p, x, 1e308, m),
    lambda p, x, f, m: oq.step_jacobian(p, x, 1e155, m, 1e-3),
    lambda p, x, f, m: oq.step_jacobian(p, x, f, m, 1e300),
    lambda p, x, f, m: oq.closed_loop_jacobian(p, oq.OffsetController(p, oq.Hover()), 0.0, x, 1e300),
])
def test_finite_inputs_that_overflow_the_dynamics_are_errors_not_nan(call):
    """A hostile-user find: finite but huge inputs returned Jacobians full of NaN."""
    p = oq.Params.paper()
    x = oq.hover_state(p)
    f, m = p.hover_input()
    with pytest.raises(ValueError, match="finite"):
        call(p, x, f, m)
