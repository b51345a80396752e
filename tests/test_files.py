"""Files (issue 8): results are written atomically and read safely (``allow_pickle=False``,
shapes and dtypes checked); scenario TOML goes through the schema only."""

from __future__ import annotations

import io
import os
import pickle
import zipfile

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import scenario as scn


@pytest.fixture(scope="module")
def result():
    sc = oq.Scenario.paper(duration=0.2)
    return sc, sc.run()


def test_a_result_round_trips(tmp_path, result):
    sc, res = result
    path = oq.save_result(tmp_path / "run", res, scenario=sc)
    assert path.endswith(".npz") and os.path.exists(path)
    back = oq.load_result(path)
    for k in ("t", "states", "thrust", "moment", "tension", "desired", "load_error", "mode"):
        assert np.array_equal(getattr(back, k), getattr(res, k), equal_nan=True)
    assert back.params == res.params and back.scenario == sc
    assert [f for f in os.listdir(tmp_path)] == ["run.npz"]      # no temporary file left


def test_saving_is_atomic_a_failed_write_leaves_the_old_file(tmp_path, result, monkeypatch):
    sc, res = result
    path = oq.save_result(tmp_path / "run.npz", res)
    before = open(path, "rb").read()

    def boom(*args, **kwargs):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        oq.save_result(path, res)
    assert open(path, "rb").read() == before
    assert os.listdir(tmp_path) == ["run.npz"]


def test_the_write_goes_through_a_temporary_file_and_a_rename(tmp_path, result, monkeypatch):
    sc, res = result
    seen = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (seen.append((a, b)), real(a, b)))
    path = oq.save_result(tmp_path / "x.npz", res)
    sc.to_toml(tmp_path / "x.toml")
    assert [os.path.basename(b) for _, b in seen] == ["x.npz", "x.toml"]
    assert all(os.path.dirname(a) == os.path.dirname(b) for a, b in seen)
    assert oq.Scenario.from_toml(tmp_path / "x.toml") == sc
    assert oq.load_result(path).states.shape == res.states.shape


def _rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data.update(changes)
    np.savez(path, **data)


def test_an_object_array_is_refused_and_never_unpickled(tmp_path, result):
    sc, res = result
    path = oq.save_result(tmp_path / "evil.npz", res)
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))
    _rewrite(path, states=np.array([Evil()], dtype=object))
    with pytest.raises(ValueError, match="states.*Python objects"):
        oq.load_result(path)
    assert not marker.exists()
    # A plain pickle file and a .npy are refused too.
    pk = tmp_path / "p.npz"
    pk.write_bytes(pickle.dumps({"t": np.zeros(3)}))
    with pytest.raises(ValueError, match="not a valid offsetquad result"):
        oq.load_result(pk)
    npy = tmp_path / "a.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(ValueError, match="single .npy"):
        oq.load_result(npy)


@pytest.mark.parametrize("change", [
    {"states": np.zeros((3, 23))}, {"mode": np.full(3, 7)}, {"t": np.zeros((2, 2))},
    {"thrust": np.array(["a", "b"])}, {"params_json": np.array("[1, 2]")},
    {"params_json": np.array("{not json")}, {"event_kinds": np.array(["boom"])},
])
def test_malformed_results_are_refused_with_the_file_named(tmp_path, result, change):
    sc, res = result
    path = oq.save_result(tmp_path / "bad.npz", res)
    if "event_kinds" in change:
        change["event_values"] = np.zeros((1, 2))
    _rewrite(path, **change)
    with pytest.raises(ValueError, match="bad.npz"):
        oq.load_result(path)


def test_a_truncated_file_is_refused(tmp_path, result):
    sc, res = result
    path = oq.save_result(tmp_path / "cut.npz", res)
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.npz"):
        oq.load_result(path)


def test_scenario_toml_with_unknown_keys_is_refused(tmp_path):
    good = oq.Scenario.paper().to_toml()
    for text in [good + "\nbogus = 1\n", good.replace("[params]", "[params]\nmass = 3.0"),
                 good + "\n[extra]\nx = 1\n", good.replace("[trajectory]", "[trajectory]\nspeed = 2")]:
        with pytest.raises(oq.ScenarioError, match="unknown key"):
            oq.Scenario.from_toml_string(text)
    # Wrong types and non-finite values are refused through the schema as well.
    for text in [good.replace("duration = 40.0", "duration = nan"),
                 good.replace("duration = 40.0", 'duration = "long"'),
                 good.replace("duration = 40.0", "duration = -1.0")]:
        with pytest.raises(oq.ScenarioError, match="duration"):
            oq.Scenario.from_toml_string(text)
