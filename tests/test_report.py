"""Users see what happened (issue 18.1-18.2): short reprs, summary(), _repr_html_, run
warnings with filterable categories, and warnings kept through save_result/load_result.

Search for the class of "result-like objects that print arrays or <object at 0x>":
``grep -n "^class \\|@dataclass" python/offsetquad/{sim,batch}.py python/offsetquad/scenario/*.py``
(SimResult, ManyResult, Batch; Scenario keeps its dataclass repr, which has no arrays)."""

import warnings

import numpy as np
import pytest

import offsetquad as oq

P = oq.Params.paper()


def paper_run(duration=3.0, **kw):
    return oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=duration, warn=False, **kw)


@pytest.fixture(scope="module")
def res():
    # 3 s of the paper variant from the paper's state: it chatters, commands a negative thrust
    # and the rigid cable's tension goes negative (README, "The paper variant's chatter").
    return paper_run(thrust_limits=(0.0, 12.0))


def test_repr_is_one_short_line(res):
    text = repr(res)
    assert "\n" not in text and len(text) < 200 and "array" not in text
    assert text.startswith("SimResult(3001 samples") and "4 warnings" in text


def test_summary_reports_every_item(res):
    text = res.summary()
    for label in ("final error", "max load error", "min tension", "thrust range", "slack time",
                  "events", "saturation"):
        assert f"{label}:" in text
    assert f"{res.saturated_steps} steps" in text
    low = res.tension[res.mode == 0].min()
    assert f"{low:.4g} N" in text
    assert all(w in text for w in res.warnings)
    html = res._repr_html_()
    assert html.startswith("<div>") and "<table>" in html and "min tension" in html


def test_summary_of_a_hybrid_run_counts_slack_time_and_events():
    r = paper_run(duration=1.0, cable="hybrid")
    assert r.events
    slack = float(np.sum(np.diff(r.t)[r.mode[:-1] == 1]))
    assert slack > 0
    kinds = [e.kind for e in r.events]
    text = r.summary()
    assert f"slack time:     {slack:.4g} s" in text
    assert f"{kinds.count('slack')} slack, {kinds.count('taut')} taut" in text


def test_many_and_batch_reprs():
    x0 = np.stack([oq.paper_initial_state()] * 3)
    out = oq.simulate_many(P, oq.OffsetController(P, oq.Circle()), x0, duration=2.0, warn=False)
    text = repr(out)
    assert "\n" not in text and len(text) < 200 and text.startswith("ManyResult(3 systems x 2001 samples")
    assert out.summary().count("\n  system ") == 3 and "<table>" in out._repr_html_()
    b = oq.Batch(P, x0)
    assert repr(b) == "Batch(3 systems, one shared Params, threads=None)"
    assert "a Params each" in repr(oq.Batch([P, P.replace(load_mass=0.1), P], x0, threads=2))


def test_warning_categories_match_the_messages(res):
    expected = {"alternated": oq.ChatterWarning, "negative in": oq.NegativeThrustWarning,
                "saturated": oq.SaturationWarning, "tension went negative": oq.SlackTensionWarning}
    cats = []
    for w in res.warnings:
        (cat,) = [c for key, c in expected.items() if key in w]
        assert w.category is cat
        cats.append(cat)
    assert sorted(c.__name__ for c in cats) == sorted(c.__name__ for c in expected.values())
    assert all(issubclass(c, oq.OffsetQuadWarning) and issubclass(c, UserWarning) for c in cats)


def test_simulate_emits_each_warning_once_with_its_category():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = oq.simulate(P, oq.OffsetController(P, oq.Circle()), duration=3.0, thrust_limits=(0.0, 12.0))
    ours = [w for w in caught if issubclass(w.category, oq.OffsetQuadWarning)]
    assert [(w.category, str(w.message)) for w in ours] == [(w.category, str(w)) for w in r.warnings]
    assert all(w.filename == __file__ for w in ours)          # points at the caller's line


def test_warnings_can_be_filtered_and_turned_off():
    c = oq.OffsetController(P, oq.Circle())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.filterwarnings("ignore", category=oq.ChatterWarning)
        oq.simulate(P, c, duration=3.0)
        oq.simulate(P, c, duration=3.0, warn=False)
        oq.Scenario.paper(duration=3.0).run(warn=False)
    cats = [w.category for w in caught]
    assert oq.ChatterWarning not in cats and oq.NegativeThrustWarning in cats
    assert len(cats) == 2                                    # only the first run warns
    with pytest.warns(oq.ChatterWarning):
        oq.Scenario.paper(duration=3.0).run()


def test_simulate_many_aggregates_one_warning_per_category():
    x0 = np.stack([oq.paper_initial_state(), oq.hover_state(P, [0.0, 0.0, 0.0]),
                   oq.paper_initial_state()])
    c = oq.OffsetController(P, oq.Circle())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = oq.simulate_many(P, c, x0, duration=3.0)
    ours = [w for w in caught if issubclass(w.category, oq.OffsetQuadWarning)]
    cats = [w.category for w in ours]
    assert len(cats) == len(set(cats)) and oq.SlackTensionWarning in cats
    hits = sum(any(w.category is oq.SlackTensionWarning for w in ws) for ws in out.warnings)
    msg = str(next(w.message for w in ours if w.category is oq.SlackTensionWarning))
    assert msg.startswith(f"{hits} of 3 systems; system 0:")
    # the per-system tension warning is the one a single run gives
    single = paper_run()
    assert [w for w in out.warnings[0] if w.category is oq.SlackTensionWarning] == \
        [w for w in single.warnings if w.category is oq.SlackTensionWarning]


def test_save_and_load_keep_warnings_and_thrust_stats(res, tmp_path):
    path = oq.save_result(tmp_path / "r.npz", res)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                        # loading warns about nothing
        back = oq.load_result(path)
    assert back.warnings == res.warnings and len(back.warnings) == 4
    assert [w.category for w in back.warnings] == [w.category for w in res.warnings]
    assert back.thrust_stats == res.thrust_stats and back.thrust_stats["alternations"] > 0
    assert (back.saturated_steps, back.first_saturation) == (res.saturated_steps, res.first_saturation)
    assert back.summary() == res.summary()


def test_load_refuses_bad_warning_entries(res, tmp_path):
    path = oq.save_result(tmp_path / "r.npz", res)
    with np.load(path) as z:
        data = dict(z)
    for change, why in [({"warning_categories": np.array(["Nope"] * 4)}, "unknown categories"),
                        ({"warnings": np.array(["a"])}, "one length"),
                        ({"thrust_stats_json": np.array("[1]")}, "must be an object"),
                        ({"saturated_steps": np.array(-1)}, "saturated_steps")]:
        bad = tmp_path / "bad.npz"
        np.savez(bad, **{**data, **change})
        with pytest.raises(ValueError, match=why):
            oq.load_result(bad)


def test_quiet_tallies_is_exactly_run_warnings_being_empty():
    # ManyResult skips run_warnings for the systems quiet_tallies calls quiet: over every
    # combination of the tallies' conditions (each alone and together), "quiet" must mean
    # run_warnings gives nothing, and "not quiet" with a tension tally must mean it warns.
    import itertools

    from offsetquad.sim import quiet_tallies, run_warnings

    def thrust(alt, neg):
        return {"samples": 10, "min": -1.0 if neg else 1.0, "max": 9.0, "negative": neg,
                "first_negative": 0.1 if neg else None, "alternations": alt,
                "first_alternation": 0.2 if alt else None}

    def rotor(sat, neg):
        return {"samples": 10, "saturated": sat, "saturated_fraction": sat / 10, "first_saturation": 0.3,
                "negative": neg, "first_negative": 0.4, "min_command": -1.0, "max_command": 5.0}

    tensions = [None, {}, {"samples": 0, "min": 1.0, "min_time": 0.0},
                *({"samples": 10, "min": m, "min_time": 0.5} for m in (2.0, 0.0, -0.0, -1e-300, -3.0, np.nan))]
    rotors = [None, rotor(0, 0), rotor(2, 0), rotor(0, 3), rotor(1, 1)]
    t, tension, mode = np.array([0.0, 0.1]), np.array([1.0, -1.0]), np.array([0, 0], dtype=np.uint8)
    quiet_seen = loud_seen = 0
    for (alt, neg, sat), ten, rot in itertools.product(itertools.product((0, 3), (0, 2), (0, 5)), tensions, rotors):
        ts = thrust(alt, neg)
        out = run_warnings(ts, ten, sat, 0.7 if sat else None, t, tension, mode, rot)
        if quiet_tallies(ts, ten, sat, rot):
            quiet_seen += 1
            assert out == [], (ts, ten, sat, rot, out)
        elif ten and ten.get("samples"):
            loud_seen += 1
            assert out, (ts, ten, sat, rot)
    assert quiet_seen and loud_seen


def test_many_result_warnings_built_when_read_equal_single_runs():
    # warn=False builds no warnings until they are read; then they are each system's single
    # run's, for quiet and warning systems alike, and they survive copies and pickling.
    import copy
    import dataclasses
    import pickle

    c = oq.OffsetController(P, oq.Circle())
    x0 = np.stack([c.reference_state(0.0), oq.paper_initial_state()])   # quiet, then warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")                        # warn=False emits nothing
        out = oq.simulate_many(P, c, x0, duration=1.0, warn=False)
    singles = [oq.simulate(P, c, duration=1.0, initial_state=x, warn=False) for x in x0]
    assert [[str(w) for w in ws] for ws in out.warnings] == [[str(w) for w in s.warnings] for s in singles]
    assert [[w.category for w in ws] for ws in out.warnings] == [[w.category for w in s.warnings] for s in singles]
    assert out.warnings[0] == [] and out.warnings[1]
    assert out.warnings is out.warnings                       # built once
    for other in (pickle.loads(pickle.dumps(out)), copy.deepcopy(out), dataclasses.replace(out)):
        assert other.warnings == out.warnings
    from offsetquad.errors import RunWarning
    given = [[], [RunWarning("given", oq.ChatterWarning)]]
    assert dataclasses.replace(out, warnings=given).warnings == given
    assert f"{sum(map(len, out.warnings))} warnings)" in repr(out)
    # to_dict holds the fields (warnings built) and rebuilds the result (hostile trial
    # helper-75: it held the private cache, None until read); an assigned list is kept.
    fresh = oq.simulate_many(P, c, x0, duration=1.0, warn=False)
    d = fresh.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(fresh)} and d["warnings"] == out.warnings
    assert oq.ManyResult(**d).warnings == out.warnings
    fresh.warnings = []
    assert fresh.warnings == []
    fresh.warnings = None                                     # None: from the tallies again
    assert fresh.warnings == out.warnings
