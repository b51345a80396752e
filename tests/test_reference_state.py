"""Starting on the reference (issue 17.2): ``Controller.reference_state(t)``,
``simulate(..., initial_state="reference")`` and ``[initial_state] type = "reference"``."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import R1, UNIT_NORM_TOL, rounding_bound

import offsetquad as oq
from offsetquad import reference as ref
from offsetquad.scenario import Scenario, ScenarioError


def numpy_flat_state(p, derivs, zero_offset):
    d = ref.flat_reference(p.to_dict(), derivs, zero_offset=zero_offset)
    return ref.pack(d["x_L"], d["v_L"], d["q_d"], d["omega_d"], d["R_d"], d["Omega_d"])


@pytest.mark.parametrize("cls, zero_offset", [(oq.OffsetController, False), (oq.ZeroOffsetController, True)])
@pytest.mark.parametrize("traj", ["circle", "min_snap"])
def test_reference_state_is_the_numpy_flat_map(cls, zero_offset, traj):
    """The paper variant's reference state equals offsetquad.reference.flat_reference (the
    same map, another implementation): both iterate to 1e-15 and differ by the rounding of
    jets to order 4 of normalisations (~60 ops per entry, each on |entry| + 1), and the
    projection of the Rust state (UNIT_NORM_TOL)."""
    p = oq.Params(offset=R1)
    if traj == "circle":
        tr, derivs = oq.Circle(3.0, 0.3), (lambda t: ref.circle(t, 3.0, 0.3))
    else:
        tr = oq.MinSnap([[0, 0, 1], [1, 0.5, 1.5], [2.5, 2, 1.2], [3, 0, 1]], [0, 2, 5, 8])
        derivs = tr.derivatives
    c = cls(p, tr)
    for t in (0.0, 0.77, 2.9, 6.1):
        ours, theirs = c.reference_state(t), numpy_flat_state(p, derivs(t), zero_offset)
        tol = rounding_bound(60, np.abs(theirs).max() + 1.0) + UNIT_NORM_TOL
        assert np.abs(ours - theirs).max() <= tol, (t, np.abs(ours - theirs).max(), tol)


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_reference_state_lies_on_the_manifold(variant):
    p = oq.Params(offset=R1)
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3), variant=variant)
    for t in (0.0, 1.234, 3.3):
        s = oq.unpack(c.reference_state(t))
        r = c.reference(t)
        assert abs(np.linalg.norm(s.q) - 1) <= UNIT_NORM_TOL
        assert abs(s.omega @ s.q) <= rounding_bound(17, np.linalg.norm(s.omega) + 1)
        assert np.abs(s.R.T @ s.R - np.eye(3)).max() <= rounding_bound(12, 1.0, 8.0)
        # The entries are the reference's (the projection moves them by rounding only).
        np.testing.assert_allclose(s.x_load, r["x_load"], rtol=0, atol=0)
        np.testing.assert_allclose(np.cross(s.omega, s.q), r["q_dot"], atol=rounding_bound(12, 1.0))
        np.testing.assert_allclose(s.R, r["R"], atol=rounding_bound(12, 1.0, 8.0))
        np.testing.assert_allclose(s.Omega, r["Omega"], rtol=0, atol=0)


def test_exact_variant_started_on_the_periodic_circle_shows_only_the_discretisation_error():
    """From the reference state the exact variant's error is at the discretisation level from
    t = 0 (the paper's initial state starts 1.7 m away): the max over the whole run falls
    as dt^2 (ratio 4 per halving, as the steady state of control.md §7)."""
    p = oq.Params(offset=R1)
    worst = []
    for dt in (1e-3, 5e-4):
        c = oq.OffsetController(p, oq.Circle(3.0, 0.3), gains=oq.Gains.exact(), variant="exact")
        res = oq.simulate(p, c, duration=10.0, dt=dt, initial_state="reference",
                          record_every=round(1e-3 / dt))
        assert res.load_error[0] == 0.0
        worst.append(res.load_error.max())
    assert worst[0] < 1e-5, worst
    assert 3.5 < worst[0] / worst[1] < 4.5, worst


def test_simulate_from_reference_equals_the_explicit_state_and_refuses_what_has_none():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    a = oq.simulate(p, c, duration=2.0, initial_state="reference")
    b = oq.simulate(p, c, duration=2.0, initial_state=c.reference_state(0.0))
    np.testing.assert_array_equal(a.states, b.states)

    class Hold:
        def compute(self, t, s, dt=None):
            return p.hover_input()

    with pytest.raises(ValueError, match="needs a controller with a flat reference .* got Hold"):
        oq.simulate(p, Hold(), duration=0.1, initial_state="reference")
    att = oq.LoadAttitudeController(p, lambda t: (np.array([0, 0, -1.0]), np.zeros(3), np.zeros(3)))
    with pytest.raises(AttributeError, match="flat reference"):
        att.reference_state(0.0)
    with pytest.raises(ValueError, match="got LoadAttitudeController"):
        oq.simulate(p, att, duration=0.1, initial_state="reference")
    with pytest.raises(TypeError, match="initial_state must be an array .* or 'reference', got 'paper'"):
        oq.simulate(p, c, duration=0.1, initial_state="paper")
    with pytest.raises(ValueError, match="initial_mode='taut'"):
        oq.simulate(p, c, duration=0.1, initial_state="reference", cable="hybrid", initial_mode="slack")
    with pytest.raises(ValueError, match="t must be finite"):
        c.reference_state(np.nan)


def _scenario(tmp_path, initial: str):
    path = tmp_path / "s.toml"
    path.write_text('duration = 2.0\n[trajectory]\ntype = "circle"\n[controller]\ntype = "offset"\n'
                    f'[initial_state]\n{initial}\n', encoding="utf-8")
    return path


def test_scenario_initial_state_reference(tmp_path):
    sc = Scenario.from_toml(_scenario(tmp_path, 'type = "reference"'))
    res = sc.run()
    c = sc.build_controller()
    np.testing.assert_array_equal(res.states[0], c.reference_state(0.0))
    np.testing.assert_array_equal(sc.build_initial_state(), c.reference_state(0.0))
    assert Scenario.from_dict(sc.to_dict()) == sc
    with pytest.raises(ScenarioError, match=r"s.toml:8: initial_state.mode: must be 'taut' with type = 'reference'"):
        Scenario.from_toml(_scenario(tmp_path, 'type = "reference"\nmode = "slack"'))
    with pytest.raises(ScenarioError, match=r"s.toml:8: initial_state.x_load: "):
        Scenario.from_toml(_scenario(tmp_path, 'type = "reference"\nx_load = [0, 0, 0]'))
    with pytest.raises(ScenarioError, match=r"initial_state.type: .*'reference'"):
        Scenario.from_toml(_scenario(tmp_path, 'type = "refrence"'))
