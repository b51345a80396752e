"""The figures of offsetquad.plotting (issue 18.4): what each panel draws is the result's
data (read back from the matplotlib artists), the parameters come from the result, limits,
events, snapshot labels and dt guides are where they belong."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import R1  # noqa: E402

import offsetquad as oq  # noqa: E402
from offsetquad import plotting as pl  # noqa: E402


@pytest.fixture(scope="module")
def runs():
    p = oq.Params(offset=R1)
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    hyb = oq.simulate(p, c, duration=5.0, record_every=5, cable="hybrid", thrust_limits=(0.0, 12.0),
                      diagnostics=True, warn=False)
    rig = oq.simulate(p, c, duration=5.0, record_every=5, warn=False)
    return p, hyb, rig


def _lines(ax, label_part):
    return [ln for ln in ax.get_lines() if label_part in str(ln.get_label())]


def _axes_with_ylabel(fig, text):
    return [a for a in fig.axes if a.name != "3d" and a.get_ylabel().startswith(text)]


def test_overview_panels_draw_the_results_data(runs):
    p, hyb, _ = runs
    fig = pl.plot_overview(hyb, thrust_limits=(0.0, 12.0))     # params from the result
    try:
        for k, name in enumerate("xyz"):
            (ax,) = _axes_with_ylabel(fig, f"{name} [m]")
            (load,) = _lines(ax, "load")
            (des,) = _lines(ax, "desired")
            assert np.array_equal(load.get_ydata(), hyb.states[:, k])
            assert np.array_equal(des.get_ydata(), hyb.desired[:, k])
        (thr,) = _axes_with_ylabel(fig, "f [N]")
        limits = sorted(ln.get_ydata()[0] for ln in thr.get_lines() if ln.get_linestyle() == "--")
        assert limits == [0.0, 12.0]
        (mom,) = _axes_with_ylabel(fig, "M [N m]")
        for k, name in enumerate("xyz"):
            (ln,) = _lines(mom, f"$M_{name}$")
            assert np.array_equal(ln.get_ydata(), hyb.moment[:, k])
        (err,) = _axes_with_ylabel(fig, "errors")
        (eq,) = _lines(err, "e_q")                             # from the diagnostics
        assert np.array_equal(eq.get_ydata(), np.maximum(np.linalg.norm(hyb.diagnostics.e_q, axis=1), 1e-16))
        (ten,) = _axes_with_ylabel(fig, "T [N]")
        marks = {str(ln.get_label()): len(ln.get_xdata()) for ln in ten.get_lines() if "events" in str(ln.get_label())}
        n_slack = sum(e.kind == "slack" for e in hyb.events)
        assert len(hyb.events) > pl.MAX_EVENT_LINES and marks[f"{n_slack} slack events"] == n_slack
    finally:
        plt.close(fig)


def test_params_come_from_the_result_or_the_error_says_how(runs):
    p, hyb, _ = runs
    x_q = hyb.quad_position
    far = np.linalg.norm(x_q[np.searchsorted(hyb.t, 2.5)] - x_q[0]) > 1.2
    assert far                                               # the two places are apart
    fig = pl.plot_snapshots_3d(hyb, times=[0.0, 2.5, 2.5])
    try:
        texts = sorted(t.get_text() for t in fig.axes[0].texts)
        # every snapshot labelled with its time; the two at one place share one label
        assert texts == ["0 s", "2.5, 2.5 s"]
    finally:
        plt.close(fig)
    bare = hyb.to_dict()                                    # a dict: no params
    with pytest.raises(ValueError, match="pass p="):
        pl.plot_overview(bare)
    plt.close(pl.plot_overview(bare, p=p))


def test_tension_plot_zooms_on_the_densest_burst_of_events(runs):
    _, hyb, rig = runs
    fig = pl.plot_tension(hyb)
    try:
        assert len(fig.axes) == 3
        t0, t1 = fig.axes[2].get_xlim()
        times = np.array([e.time for e in hyb.events])
        inside = ((times >= t0) & (times <= t1)).sum()
        for s in times:                                     # no 1 s window holds more (to 0.7 s slack)
            assert ((times >= s) & (times <= s + 0.7)).sum() <= inside
    finally:
        plt.close(fig)
    fig = pl.plot_tension(rig)                              # no events: no zoom panel
    try:
        assert len(fig.axes) == 2
    finally:
        plt.close(fig)


def test_dt_guide_has_the_order_and_sits_below_the_data():
    dts = np.array([0.5e-3, 1e-3, 2e-3, 4e-3])
    errs = 3.0 * dts ** 2
    fig = pl.plot_dt_convergence(dts, errs, order=2.0)
    try:
        ax = fig.axes[0]
        (guide,) = _lines(ax, "guide")
        x, y = np.asarray(guide.get_xdata()), np.asarray(guide.get_ydata())
        slope = np.polyfit(np.log(x), np.log(y), 1)[0]
        assert abs(slope - 2.0) < 1e-9
        # At the smallest dt, GUIDE_OFFSET below the data point (so both are visible).
        assert y[0] == pytest.approx(errs[0] / pl.GUIDE_OFFSET, rel=1e-12)
    finally:
        plt.close(fig)


def test_compare_and_per_axis_and_inputs(runs):
    _, hyb, rig = runs
    fig = pl.plot_compare({"hybrid": hyb, "rigid": rig})
    try:
        ax = fig.axes[1]
        assert [np.array_equal(ln.get_ydata(), r.tension) for ln, r in
                zip([ln for ln in ax.get_lines() if ln.get_label() in ("hybrid", "rigid")], (hyb, rig))] == [True, True]
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="at least one"):
        pl.plot_compare({})
    for fig in (pl.plot_tracking(hyb), pl.plot_inputs(hyb, thrust_limits=(0.0, 12.0))):
        plt.close(fig)


def test_sweep_axis_units():
    from offsetquad.sweep.plots import axis_units, column_unit
    from offsetquad.sweep.spec import load_spec

    sw = load_spec("examples/sweeps/fig5_misestimation.toml")
    units = axis_units(sw.axes)
    assert units == {"f": "Hz", "offset_error": "relative error", "mass_error": "relative error"}
    assert column_unit("final_error") == "m" and column_unit("params.offset[2]") == "m"
    assert column_unit("min_tension") == "N" and column_unit("nonsense") is None
