r"""Sweep integrity (issue 13, class 6): one writer per output folder, every part verified
on resume (row count and checksum recorded in its footer), corrupt or truncated parts
recomputed, ``load()`` never returns a run twice, absurd grids refused before any work,
and every [[axis]]/[[sweep]]/[[plot]] key that expects a number refuses bools and strings.

Class searches:
  * ways a part can be bad: grep -n "read_table\|ParquetFile\|_parts(" python/offsetquad/sweep/*.py
    (every reader goes through _read_part: resume and load);
  * keys expecting a number: [sweep] seed/samples/chunk_size, [[axis]] values/linspace/
    uniform/normal, [[plot]] threshold/bins/logy, and every scenario key (test_scenario.py);
  * sizes: grid product, samples, linspace count, chunk_size.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import sys
import tracemalloc

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import dask_client, write_spec

from offsetquad import cli, sweep

SMALL = """
duration = 0.2
dt = 2e-3

[[axis]]
name = "f"
key = "trajectory.frequency"
values = [0.0, 0.1, 0.2]

[[axis]]
name = "controller"
key = "controller.type"
values = ["C_O", "C_Z"]
"""


@pytest.fixture(scope="module")
def client():
    yield from dask_client(1)


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return write_spec(tmp_path_factory, "small.toml", SMALL)


@pytest.fixture(scope="module")
def serial(spec):
    return sweep.run_serial(spec)


def parts(out):
    return sorted(p for p in os.listdir(out) if p.startswith("part-") and p.endswith(".parquet"))


def test_corrupt_and_truncated_parts_are_found_and_recomputed(client, spec, serial, tmp_path, capsys):
    out = tmp_path / "out"
    sweep.run(spec, client=client, out=out, chunk_size=2, progress=False)
    names = parts(out)
    assert len(names) == 3
    # 1. silent corruption: other values under the footer that recorded the checksum
    t = pq.read_table(out / names[0])
    col = t.column_names.index("final_error")
    t = t.set_column(col, "final_error", pa.array([1.0, 2.0]))
    pq.write_table(t.replace_schema_metadata(pq.read_table(out / names[0]).schema.metadata),
                   out / names[0])
    # 2. flipped bytes inside the data pages (footer intact)
    raw = bytearray((out / names[1]).read_bytes())
    for i in range(40, 240):
        raw[i] ^= 0xFF
    (out / names[1]).write_bytes(bytes(raw))
    # 3. truncated (a writer without atomic rename, a full disk)
    raw = (out / names[2]).read_bytes()
    (out / names[2]).write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="corrupt sweep part"):   # never an ArrowInvalid
        sweep.load(out)
    with pytest.warns(UserWarning, match="3 corrupt part"):
        assert cli.main(["sweep", spec, "--out", str(out), "--scheduler",
                         client.scheduler.address, "--quiet", "--chunk-size", "2"]) == 0
    printed = capsys.readouterr().out
    assert "6 computed" in printed and "3 corrupt part file(s)" in printed, printed
    assert sorted(f[:-len(".corrupt")] for f in os.listdir(out) if f.endswith(".corrupt")) == names
    df = sweep.load(out)
    pd.testing.assert_frame_equal(df, serial, check_exact=True)
    # a sound folder resumes with nothing to do
    rep = sweep.run(spec, client=client, out=out, progress=False)
    assert rep.skipped == 6 and rep.computed == 0 and not rep.corrupt_parts


def test_load_returns_each_run_once_even_if_two_writers_raced(client, spec, serial, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    sweep.run(spec, client=client, out=a, chunk_size=2, progress=False)
    sweep.run(spec, client=client, out=b, chunk_size=3, progress=False)
    for name in parts(b):          # what two unlocked sweeps into one folder used to leave
        shutil.copy(b / name, a / name)
    assert len(parts(a)) == 5
    df = sweep.load(a)
    assert not df["run_id"].duplicated().any()
    pd.testing.assert_frame_equal(df, serial, check_exact=True)


def test_a_second_sweep_into_the_same_folder_is_refused(spec, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".offsetquad-sweep.lock", "a+") as fh:     # a sweep that is running
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        fh.write("pid 4242 on elsewhere")
        fh.flush()
        with pytest.raises(sweep.SweepLocked, match="pid 4242.*another --out"):
            sweep.run(spec, out=out, progress=False)
        assert cli.main(["sweep", spec, "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "another sweep" in err[0], err
    assert parts(out) == []


@pytest.mark.parametrize("axes, samples", [
    ("linspace = [1, 2, 100000000]", None),
    ("values = [%s]" % ", ".join(["0.1"] * 1000), None),      # crossed three times: 1e9
    ("uniform = [0.0, 0.1]", 10 ** 7),
])
def test_grids_too_big_for_memory_are_refused_before_any_work(tmp_path, axes, samples):
    text = "duration = 0.2\n"
    if samples:
        text += f"[sweep]\nsamples = {samples}\n"
    n = 3 if axes.startswith("values") else 1
    for i in range(n):
        text += f"[[axis]]\nname = 'a{i}'\nkey = 'trajectory.frequency'\n{axes}\n"
    path = tmp_path / "big.toml"
    path.write_text(text)
    # "Before any work" is a memory fact, not a timing: the smallest of these grids holds 1e7
    # samples (80 MB of floats), so refusing it must never have allocated more than 16 MB.
    tracemalloc.start()
    try:
        with pytest.raises(MemoryError) as info:
            sweep.load_spec(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16e6, f"{peak / 1e6:.1f} MB allocated before refusing"
    assert "big.toml:" in str(info.value) and "at most" in str(info.value)
    assert isinstance(info.value, sweep.SpecError)            # also a ValueError, with the line
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


AXIS = "[[axis]]\nname = 'a'\nkey = 'params.cable_length'\n"
PLOT = "[[axis]]\nname = 'f'\nkey = 'trajectory.frequency'\nvalues = [0.1]\n[[plot]]\n"
BAD_TYPES = [
    (AXIS + "values = [true]", "cable_length"),
    (AXIS + "values = ['1.0']", "cable_length"),
    (AXIS + "op = 'relative'\nvalues = [true]", "values"),
    (AXIS + "linspace = [true, 2, 3]", "linspace"),
    (AXIS + "linspace = [1, 2, 3.0]", "linspace"),
    (AXIS + "linspace = [1, 2, true]", "linspace"),
    (AXIS + "linspace = [1, nan, 3]", "linspace"),
    (AXIS + "uniform = ['a', 1]", "uniform"),
    (AXIS + "normal = [1.0, true]", "normal"),
    (AXIS + "normal = [1.0, -1.0]", "normal"),
    (AXIS + "uniform = [2.0, 1.0]", "uniform"),
    (AXIS + "values = [%d]" % 10 ** 30, "values"),
    ("[sweep]\nseed = true\n", "seed"),
    ("[sweep]\nsamples = 1.5\n", "samples"),
    ("[sweep]\nchunk_size = %d\n" % 10 ** 30, "chunk_size"),
    ("axis = 3\n", "axis"),
    ("plot = [1, 2]\n", "plot"),
    (PLOT + "kind = 'success_heatmap'\nfile = 'h.png'\nx = 'f'\ny = 'f'\nthreshold = true", "threshold"),
    (PLOT + "kind = 'success_heatmap'\nfile = 'h.png'\nx = 'f'\ny = 'f'\nbins = 0", "bins"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = 'e.png'\nx = 'f'\nlogy = 1", "logy"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = 'e.png'\nx = 3", "'x'"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = 'e.png'", "needs 'x'"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = 'e.png'\nx = 'f'\ncolour = 'f'", "colour"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = '../../x.png'\nx = 'f'", "file"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = '/tmp/x.png'\nx = 'f'", "file"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = 'a/../../x.png'\nx = 'f'", "file"),
    (PLOT + "kind = 'error_vs_parameter'\nfile = 7\nx = 'f'", "file"),
]


@pytest.mark.parametrize("text, key", BAD_TYPES)
def test_spec_keys_refuse_silent_casts_and_absurd_values(tmp_path, text, key, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("duration = 0.2\n" + text + "\n")
    with pytest.raises(ValueError) as info:       # SpecError, or ScenarioError for a run
        sweep.load_spec(path)
    msg = str(info.value)
    assert key in msg and "bad.toml" in msg, msg
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0], err
    assert not (tmp_path / "o").exists()


def test_plot_columns_are_checked_before_any_run(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text("duration = 0.2\n" + PLOT + "kind = 'error_vs_parameter'\nfile = 'e.png'\n"
                    "x = 'frequency'\n")
    with pytest.raises(sweep.SpecError, match="p.toml:9:.*no result column 'frequency'"):
        sweep.check_plots(path)
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_plot_files_stay_inside_the_figure_folder(client, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text("duration = 0.2\n" + PLOT + "kind = 'error_vs_parameter'\nfile = 'sub/e.png'\n"
                    "x = 'f'\n")
    out = tmp_path / "out"
    sweep.run(spec, client=client, out=out, progress=False)
    assert sweep.plot_spec(spec, out) == [os.path.join(out, "_plots", "sub/e.png")]
    assert (out / "_plots" / "sub" / "e.png").stat().st_size > 0
    # a symlinked sub-folder that leads out is refused at write time
    shutil.rmtree(out / "_plots" / "sub")
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", out / "_plots" / "sub")
    with pytest.raises(ValueError, match="symlink"):
        sweep.plot_spec(spec, out)
    assert os.listdir(tmp_path / "elsewhere") == []


# Review: a [[plot]] file that leads out of OUT/_plots (a symlinked sub-folder there, made
# before the sweep) is refused before the first run (exit 2, one line), not with a traceback
# after all runs; names that are a folder ("." / "a/.") are refused; a name without an
# extension is reported with the extension actually written. Class search: every place a
# figure path is made or printed, `grep -n "inside(\|save_figure\|figure:" -r python/`.

@pytest.mark.parametrize("name", ["linkdir/x.png", "linkdir/deeper/x.png", "linkdir/x"])
def test_plot_file_through_a_symlink_is_refused_before_any_run(tmp_path, capsys, name):
    spec = tmp_path / "s.toml"
    spec.write_text("duration = 0.2\n" + PLOT + "kind = 'error_vs_parameter'\n"
                    f"file = '{name}'\nx = 'f'\n")
    out = tmp_path / "out"
    (out / "_plots").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", out / "_plots" / "linkdir")
    with pytest.raises(sweep.SpecError, match="s.toml:.*file.*symlink"):
        sweep.check_plots(spec, out=out)
    assert cli.main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "symlink" in err[0] and "s.toml" in err[0], err
    assert sorted(os.listdir(out)) == ["_plots"]          # no run, no part file
    assert os.listdir(tmp_path / "elsewhere") == []


@pytest.mark.parametrize("name", [".", "./.", "sub/.", "..", "sub/..", "./"])
def test_plot_file_naming_a_folder_is_refused(tmp_path, name):
    spec = tmp_path / "s.toml"
    spec.write_text("duration = 0.2\n" + PLOT + "kind = 'error_vs_parameter'\n"
                    f"file = '{name}'\nx = 'f'\n")
    with pytest.raises(sweep.SpecError, match="file"):
        sweep.load_spec(spec)


def test_plot_paths_returned_are_the_files_written(client, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text("duration = 0.2\n" + PLOT + "kind = 'error_vs_parameter'\nfile = 'x'\n"
                    "x = 'f'\n[[plot]]\nkind = 'error_vs_parameter'\nfile = 'd/y.svg'\nx = 'f'\n")
    out = tmp_path / "out"
    sweep.run(spec, client=client, out=out, progress=False)
    paths = sweep.plot_spec(spec, out)
    assert paths == [os.path.join(out, "_plots", "x.png"), os.path.join(out, "_plots", "d/y.svg")]
    assert all(os.path.getsize(p) > 0 for p in paths)
    assert sorted(os.listdir(out / "_plots")) == ["d", "x.png"]


def test_out_naming_a_file_is_refused(spec, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        sweep.run(spec, out=f, progress=False)
    with pytest.raises(SystemExit) as info:
        cli.main(["sweep", spec, "--out", str(f)])
    assert info.value.code == 2 and "not a directory" in capsys.readouterr().err
    assert f.read_text() == "x"


@pytest.mark.parametrize("absent", ["pyarrow", "pandas", "dask.distributed"])
def test_sweep_without_its_extra_says_what_to_install(absent, monkeypatch, tmp_path, capsys):
    """Without one of the [sweep] extra's modules the command refuses in one line that names
    the module and the install command (exit 2), instead of a traceback from deep inside."""
    monkeypatch.setitem(sys.modules, absent, None)   # `import absent` now raises ImportError
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "x"\n')
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and absent in err[0] and "pip install 'offsetquad[sweep]'" in err[0], err
