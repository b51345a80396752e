"""Controller diagnostics (issue 18.4): ``simulate(..., diagnostics=True)`` records the
controller's internals per sample without changing the run, and the recorded values are
what the NumPy reference controller (offsetquad.reference.control) computes at that sample."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import R1

import offsetquad as oq
from offsetquad import reference as ref
from offsetquad.diagnostics import DIAGNOSTIC_FIELDS, Diagnostics

# The bound of test_control.py::test_rust_controllers_match_the_numpy_reference_at_random_states
# (the same law in NumPy and Rust, relative to the size of the quantity).
REL = 1e-9


def _close(a, b, what):
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(np.asarray(a) - np.asarray(b))) <= REL * scale, what


@pytest.mark.parametrize("zero_offset", [False, True])
def test_recorded_internals_equal_the_numpy_reference_at_several_samples(zero_offset):
    """At samples k of a 2 s paper run (every step recorded), the reference controller
    started from the recorded W2c of sample k-1 (its memory, control.md §3) returns the
    recorded thrust and moment, errors, q_c, R_c, W2c, u_par and u_perp."""
    p = oq.Params(offset=R1)
    cls, ref_cls = ((oq.ZeroOffsetController, ref.ZeroOffsetController) if zero_offset
                    else (oq.OffsetController, ref.OffsetController))
    res = oq.simulate(p, cls(p, oq.Circle(3.0, 0.3)), duration=2.0, dt=1e-3,
                      diagnostics=True, warn=False)
    d = res.diagnostics
    assert d.samples == len(res.t) == 2001
    for k in (0, 1, 2, 750, 1999, 2000):
        c = ref_cls(p, lambda t: ref.circle(t, 3.0, 0.3))
        c._W2 = None if k == 0 else d.W2c[k - 1]
        f, m = c.compute(res.t[k], res.states[k])
        _close(res.thrust[k], f, f"thrust at k={k}")
        _close(res.moment[k], m, f"moment at k={k}")
        for name in ("e_x", "e_v", "e_q", "e_qdot", "e_R", "e_Omega"):
            _close(d[name][k], c.errors[name], f"{name} at k={k}")
        for name, key in (("q_c", "q_c"), ("R_c", "R_c"), ("W2c", "W2c"),
                          ("u_par", "u_par"), ("u_perp", "u_perp")):
            _close(d[name][k], c.internals[key], f"{name} at k={k}")


def _runs(diagnostics):
    p = oq.Params(offset=R1)
    traj = oq.Circle(3.0, 0.3)
    out = []
    for c, kw in ((oq.OffsetController(p, traj), {}),
                  (oq.OffsetController(p, traj, w2="estimate", hold_compensation=True), {}),
                  (oq.OffsetController(p, traj, variant="exact"), {}),
                  (oq.ZeroOffsetController(p, traj), {"cable": "hybrid", "thrust_limits": (0.0, 8.0)})):
        out.append(oq.simulate(p, c, duration=3.0, dt=2e-3, record_every=7, warn=False,
                               diagnostics=diagnostics, **kw))
    return out


def test_recording_changes_no_bit_of_the_run():
    for off, on in zip(_runs(False), _runs(True)):
        assert off.diagnostics is None and on.diagnostics is not None
        for k in oq.sim.RESULT_ARRAYS:
            assert np.array_equal(getattr(off, k), getattr(on, k), equal_nan=True), k
        assert off.events == on.events and off.thrust_stats == on.thrust_stats
        assert on.diagnostics.samples == len(on.t)


def test_fields_frames_and_nan_for_what_a_controller_does_not_compute():
    p = oq.Params(offset=R1)
    res = oq.simulate(p, oq.OffsetController(p, oq.Circle(3.0, 0.3)), duration=1.0,
                      record_every=50, diagnostics=True, warn=False)
    d = res.diagnostics
    assert tuple(d) == DIAGNOSTIC_FIELDS == tuple(oq._core.DIAGNOSTIC_FIELDS)
    # e_x is x_L - x_L^d, the same subtraction as the recorded desired position.
    assert np.array_equal(d.e_x, res.x_load - res.desired)
    assert np.array_equal(np.linalg.norm(d.e_x, axis=1), res.load_error)
    # q_c is a unit vector and R_c a rotation (to rounding of one normalisation).
    assert np.allclose(np.linalg.norm(d.q_c, axis=1), 1.0, rtol=0, atol=1e-14)
    rtr = np.einsum("nji,njk->nik", d.R_c, d.R_c)
    assert np.allclose(rtr, np.eye(3), rtol=0, atol=1e-14)
    # b3c = R_c e3 is along v = m_Q L (u_par + u_perp) (eq. 27-30).
    v = d.u_par + d.u_perp
    assert np.allclose(d.R_c[:, :, 2], v / np.linalg.norm(v, axis=1)[:, None], atol=1e-14)
    # The load-attitude goal has no load-position loop: e_x and e_v are NaN, the rest is not.
    def swing(t):   # q_d = (sin a, 0, -cos a) with a = 0.1 sin t: unit, and its derivatives
        a, da, dda = 0.1 * math.sin(t), 0.1 * math.cos(t), -0.1 * math.sin(t)
        along, across = np.array([math.cos(a), 0, math.sin(a)]), np.array([-math.sin(a), 0, math.cos(a)])
        return [math.sin(a), 0, -math.cos(a)], da * along, dda * along + da * da * across

    la = oq.LoadAttitudeController(p, swing)
    d = oq.simulate(p, la, duration=0.5, initial_state=oq.hover_state(p), record_every=100,
                    diagnostics=True, warn=False).diagnostics
    assert np.isnan(d.e_x).all() and np.isnan(d.e_v).all()
    assert all(np.isfinite(d[k]).all() for k in DIAGNOSTIC_FIELDS if k not in ("e_x", "e_v"))
    # A Python controller computes none of them.
    hover = p.hover_input()
    d = oq.simulate(p, lambda t, s: hover, duration=0.01, initial_state=oq.hover_state(p),
                    diagnostics=True, warn=False).diagnostics
    assert all(np.isnan(d[k]).all() for k in DIAGNOSTIC_FIELDS)


def test_diagnostics_flag_is_checked_and_the_object_is_read_only():
    p = oq.Params()
    c = oq.OffsetController(p, oq.Circle())
    with pytest.raises(TypeError, match="diagnostics"):
        oq.simulate(p, c, duration=0.01, diagnostics=1)
    d = oq.simulate(p, c, duration=0.01, diagnostics=True, warn=False).diagnostics
    with pytest.raises(AttributeError):
        d.e_x = 0
    with pytest.raises(AttributeError, match="fields"):
        d.e_y  # noqa: B018
    with pytest.raises(ValueError, match="missing"):
        Diagnostics({"e_x": np.zeros((1, 3))})


def test_scenario_cli_and_result_files_keep_the_diagnostics(tmp_path):
    from offsetquad.cli import main

    sc = oq.Scenario.from_toml_string('duration = 0.5\ndiagnostics = true\n[trajectory]\ntype = "circle"\n')
    res = sc.run(warn=False)
    assert res.diagnostics is not None and sc.to_dict()["diagnostics"] is True
    path = oq.save_result(tmp_path / "r.npz", res, scenario=sc)
    back = oq.load_result(path)
    assert back.scenario.diagnostics is True
    for k in DIAGNOSTIC_FIELDS:
        assert np.array_equal(back.diagnostics[k], res.diagnostics[k], equal_nan=True), k
    # Off by default: no entries, None back.
    plain = oq.Scenario.from_toml_string('duration = 0.5\n[trajectory]\ntype = "circle"\n').run(warn=False)
    assert oq.load_result(oq.save_result(tmp_path / "p.npz", plain)).diagnostics is None
    # An incomplete set is refused with the missing entry named.
    with np.load(path) as z:
        entries = {k: z[k] for k in z.files if k != "diag_u_perp"}
    np.savez(tmp_path / "bad.npz", **entries)
    with pytest.raises(ValueError, match="diag_u_perp"):
        oq.load_result(tmp_path / "bad.npz")
    # The command line.
    out = tmp_path / "cli"
    assert main(["simulate", "paper_circle", "--duration", "0.2", "--diagnostics", "--no-plots",
                 "--quiet", "--out", str(out)]) == 0
    assert oq.load_result(out / "result.npz").diagnostics.samples == 201
    with pytest.raises(Exception, match="diagnostics"):
        oq.Scenario.from_toml_string('diagnostics = "yes"\n')


def test_simulate_many_diagnostics_equal_single_runs_bit_for_bit():
    """``simulate_many(..., diagnostics=True)``: system i's diagnostics are those of
    ``simulate(..., diagnostics=True)`` on system i, bit for bit (same loop in Rust), for a
    shared controller and per-system ones, 1 and 2 threads; a system that diverges early is
    NaN after its last sample, like the other fields; without it ``diagnostics`` is None."""
    p = oq.Params(offset=R1)
    s0 = oq.paper_initial_state()
    states = np.stack([s0] * 4)
    states[2, 0] += 25.0       # near the edge and thrown out: leaves the 30 m envelope within the run
    states[2, 3] += 100.0
    ctrls = [oq.OffsetController(p, oq.Circle(3.0, 0.3)), oq.ZeroOffsetController(p, oq.Circle(3.0, 0.3))]
    kw = dict(duration=0.5, dt=1e-3, record_every=3, envelope=30.0)
    for controllers in (ctrls[0], [ctrls[0], ctrls[1], ctrls[0], ctrls[1]]):
        singles = []
        for i in range(4):
            c = controllers if not isinstance(controllers, list) else controllers[i]
            try:
                singles.append(oq.simulate(p, c, initial_state=states[i], diagnostics=True, warn=False, **kw))
            except oq.DivergenceError as e:
                singles.append(e.result)
        for threads in (1, 2):
            many = oq.simulate_many(p, controllers, states, diagnostics=True, threads=threads, warn=False, **kw)
            assert many.diverged.tolist() == [False, False, True, False]
            assert isinstance(many.diagnostics, Diagnostics)
            m = len(many.t)
            for name in DIAGNOSTIC_FIELDS:
                got = many.diagnostics[name]
                assert got.shape[:2] == (4, m)
                for i, single in enumerate(singles):
                    k = len(single.t)
                    assert np.array_equal(got[i, :k], single.diagnostics[name], equal_nan=True), (name, i)
                    assert np.isnan(got[i, k:]).all(), (name, i)
            # The rest of the result is unchanged by recording the diagnostics.
            plain = oq.simulate_many(p, controllers, states, threads=threads, warn=False, **kw)
            assert plain.diagnostics is None
            assert np.array_equal(plain.states, many.states, equal_nan=True)
