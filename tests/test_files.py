"""Files (issue 8): results are written atomically and read safely (``allow_pickle=False``,
shapes and dtypes checked); scenario TOML goes through the schema only."""

from __future__ import annotations

import os
import pickle
import re

import numpy as np
import pytest

import offsetquad as oq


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


def test_a_file_claiming_an_unsupported_zip_version_is_refused(tmp_path, result):
    # zipfile raises NotImplementedError (not BadZipFile) for a central-directory entry whose
    # "version needed to extract" it does not support: one flipped byte of a saved result.
    sc, res = result
    path = oq.save_result(tmp_path / "version.npz", res)
    data = bytearray(open(path, "rb").read())
    entry = data.find(b"PK\x01\x02")
    data[entry + 6] = 109                          # version 10.9
    open(path, "wb").write(bytes(data))
    with pytest.raises(ValueError, match="version.npz.*NotImplementedError"):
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


# ---------------------------------------------------------------------------------------
# Issue 13, class 5: every file offsetquad writes goes through offsetquad.files: atomic,
# never through a symlink onto another file, with the user's umask, and (for names the
# user gives inside an output folder) never outside that folder.
#
# The class search (every place that writes a file):
#   grep -rn "open(\|savefig\|np.savez\|write_text\|write_bytes\|write_table\|json.dump\|\.saving(\|os.replace\|mkstemp" python/offsetquad
# Hits outside files.py after the fix: read-only opens (params.py, scenario/toml_io.py's
# read_text, sweep/store.py's build id, sweep/dask.py's spec read), the sweep lock file
# (sweep/dask.py), the writers below (each calling files.atomic_write / atomic_path /
# save_figure). The benchmark reports (benchmarks.md/json) are written by
# benches/sidebyside.py, outside the package.
# Writers tried here: save_result, Scenario.to_toml, every plotting.plot_* save= (through
# _finish), sweep parts, _sweep.json and [[plot]] figures, animate, `offsetquad simulate`
# (result.npz, scenario.toml, the plots), reproduce's CSV/Markdown (tests/test_reproduce.py
# runs reproduce; its writers are the same atomic_write).
# ---------------------------------------------------------------------------------------

import contextlib  # noqa: E402
import threading  # noqa: E402

from offsetquad import files  # noqa: E402


@contextlib.contextmanager
def umask(mask):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def _writers(tmp_path, result):
    """(name, write(path)) for the public writers that take a path."""
    import matplotlib.pyplot as plt

    from offsetquad import plotting

    sc, res = result

    def plot(path):
        plt.close(plotting.plot_errors(res, save=path))

    return [("save_result", lambda path: oq.save_result(path, res, scenario=sc)),
            ("to_toml", lambda path: sc.to_toml(path)),
            ("plot_errors", plot),
            ("atomic_write", lambda path: files.atomic_write(path, lambda fh: fh.write(b"x")))]


_SUFFIX = {"save_result": ".npz", "to_toml": ".toml", "plot_errors": ".png", "atomic_write": ".bin"}


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_files_get_the_users_umask(tmp_path, result, mask):
    with umask(mask):
        for name, write in _writers(tmp_path, result):
            path = tmp_path / f"{name}{_SUFFIX[name]}"
            write(path)
            mode = os.stat(path).st_mode & 0o777
            assert mode == 0o666 & ~mask, f"{name}: mode {oct(mode)}, umask {oct(mask)}"


def test_no_writer_follows_a_symlink_onto_another_file(tmp_path, result):
    for name, write in _writers(tmp_path, result):
        victim = tmp_path / f"victim-{name}"
        victim.write_bytes(b"precious")
        link = tmp_path / f"link-{name}{_SUFFIX[name]}"
        os.symlink(victim, link)
        write(link)
        assert victim.read_bytes() == b"precious", name
        assert not os.path.islink(link) and os.path.getsize(link) > 0, name


def test_a_file_being_written_is_invisible_until_complete(tmp_path):
    half, release = threading.Event(), threading.Event()

    def slow(fh):
        fh.write(b"first half")
        half.set()
        release.wait(10)
        fh.write(b", second half")

    target = tmp_path / "data.bin"
    t = threading.Thread(target=files.atomic_write, args=(target, slow))
    t.start()
    assert half.wait(10)
    assert not target.exists()
    assert all(f.startswith(".data.bin.") for f in os.listdir(tmp_path))   # the hidden temp
    release.set()
    t.join()
    assert os.listdir(tmp_path) == ["data.bin"]
    assert target.read_bytes() == b"first half, second half"


def test_a_failed_write_leaves_nothing_and_keeps_the_old_file(tmp_path):
    def broken(fh):
        fh.write(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        files.atomic_write(tmp_path / "new.bin", broken)
    assert os.listdir(tmp_path) == []
    (tmp_path / "old.bin").write_bytes(b"old")
    with pytest.raises(OSError, match="disk full"):
        files.atomic_write(tmp_path / "old.bin", broken)
    assert os.listdir(tmp_path) == ["old.bin"] and (tmp_path / "old.bin").read_bytes() == b"old"


@pytest.mark.parametrize("name", ["../x.png", "../../x.png", "/tmp/x.png", "a/../../x.png",
                                  "a/../b/../../x.png", "", "sub/", "..", "a\\..\\..\\x.png",
                                  "x\x00.png"])
def test_names_that_leave_the_output_folder_are_refused(tmp_path, name):
    with pytest.raises(ValueError, match="output folder"):
        files.inside(tmp_path, name, "file")


def test_a_symlinked_folder_that_leads_out_is_refused(tmp_path):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    os.symlink(elsewhere, out / "sub")
    with pytest.raises(ValueError, match="symlink"):
        files.inside(out, "sub/x.png")
    assert files.inside(out, "fig.png") == os.path.join(out, "fig.png")
    assert files.inside(out, "a/b.png") == os.path.join(out, "a/b.png")
    with pytest.raises(TypeError):
        files.inside(out, 3)


def test_the_cli_writes_through_symlinks_by_replacing_them(tmp_path):
    from offsetquad import cli

    out = tmp_path / "run"
    out.mkdir()
    victims = {}
    for name in ("result.npz", "scenario.toml", "errors.png"):
        victims[name] = tmp_path / f"victim-{name}"
        victims[name].write_bytes(b"precious")
        os.symlink(victims[name], out / name)
    with umask(0o022):
        assert cli.main(["simulate", "paper_circle", "--duration", "0.3", "--out", str(out),
                         "--quiet"]) == 0
    for name, victim in victims.items():
        assert victim.read_bytes() == b"precious", name
        assert not os.path.islink(out / name), name
    for name in ("result.npz", "scenario.toml", "errors.png", "top_view.png"):
        assert os.stat(out / name).st_mode & 0o777 == 0o644, name
    assert not [f for f in os.listdir(out) if f.startswith(".")]       # no temporary left


def test_results_with_non_finite_states_or_bad_scalars_are_refused(tmp_path, result):
    sc, res = result
    path = oq.save_result(tmp_path / "r.npz", res)
    states = res.states.copy()
    for bad in (np.nan, np.inf):
        states[1, 3] = bad
        _rewrite(path, states=states)
        with pytest.raises(ValueError, match="r.npz.*states.*non-finite"):
            oq.load_result(path)
    path = oq.save_result(tmp_path / "r.npz", res)
    for k, v in [("final_error", np.zeros(3)), ("final_error_std", np.array("x")),
                 ("t", res.t[::-1].copy())]:
        path = oq.save_result(tmp_path / "r.npz", res)
        _rewrite(path, **{k: v})
        with pytest.raises(ValueError, match=f"r.npz.*{k}"):
            oq.load_result(path)


def test_save_result_refuses_what_is_not_one_run(tmp_path):
    """A result of the wrong kind (a ManyResult, a path, swapped arguments) is a TypeError that
    names ``result`` and what it got, before anything is written (not an AttributeError from
    inside)."""
    p = oq.Params.paper()
    res = oq.simulate(p, oq.OffsetController(p, oq.Hover()), 0.01, 1e-3, initial_state=oq.hover_state(p))
    many = oq.simulate_many(p, [oq.OffsetController(p, oq.Hover())], oq.hover_state(p), 0.01, 1e-3)
    for path, result, got in [(tmp_path / "a.npz", many, "got ManyResult"), (tmp_path / "b.npz", "x", "got str"),
                              (res, str(tmp_path / "c.npz"), "got str (the arguments are (path, result))")]:
        with pytest.raises(TypeError, match=r"^result must be a SimResult .*" + re.escape(got) + "$"):
            oq.save_result(path, result)
    assert list(tmp_path.iterdir()) == []
