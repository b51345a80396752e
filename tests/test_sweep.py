"""Sweeps on a real Dask LocalCluster (2 worker processes) give the serial numbers bit for
bit, each run exactly once, through worker deaths, interruptions and resumes."""

from __future__ import annotations

import glob
import os
import signal
import threading
import time

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import dask_client, write_spec

import offsetquad as oq
from offsetquad import sweep
from offsetquad.sweep.plots import PLOTS

# 2 controllers x 4 frequencies x 3 offset errors x 12 random draws = 288 runs of 2 s.
SPEC = """
duration = 2.0
dt = 2e-3

[sweep]
name = "test"
seed = 7
samples = 12

[[axis]]
name = "controller"
key = "controller.type"
values = ["C_O", "C_Z"]

[[axis]]
name = "f"
key = "trajectory.frequency"
linspace = [0.0, 0.3, 4]

[[axis]]
name = "offset_error"
key = "controller.model.offset"
op = "relative"
values = [-0.3, 0.0, 0.3]

[[axis]]
name = "dx0"
key = "initial_state.x_load[0]"
op = "add"
normal = [0.0, 0.3]

[[axis]]
name = "mass_error"
key = ["controller.model.quad_mass", "controller.model.load_mass"]
op = "relative"
uniform = [-0.2, 0.2]
"""
N_RUNS = 2 * 4 * 3 * 12


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    return write_spec(tmp_path_factory, "sweep.toml", SPEC)


@pytest.fixture(scope="module")
def serial(spec_path):
    return sweep.run_serial(spec_path)


@pytest.fixture(scope="module")
def client():
    yield from dask_client(2)


def assert_once_and_equal(df: pd.DataFrame, serial: pd.DataFrame) -> None:
    dup = df["run_id"][df["run_id"].duplicated()].tolist()
    assert not dup, f"runs recorded twice: {dup[:5]}"
    missing = set(serial["run_id"]) - set(df["run_id"])
    assert not missing, f"{len(missing)} runs missing"
    pd.testing.assert_frame_equal(df, serial, check_exact=True)


def test_serial_reference_is_sane(serial):
    assert len(serial) == N_RUNS and serial["run_id"].is_unique
    assert (serial["status"] == "ok").all(), serial["message"].unique()
    # common random numbers: the draws do not depend on the grid point
    per_point = serial.groupby(["controller", "f", "offset_error"])["dx0"].apply(sorted)
    assert set(serial["controller.type"]) == {"offset", "zero_offset"}
    assert serial["controller.variant"].isna().sum() == N_RUNS // 2      # C_Z has none
    assert all(v == per_point.iloc[0] for v in per_point)
    assert serial["dx0"].nunique() == 12


def test_dask_equals_serial_bit_for_bit(client, spec_path, serial, tmp_path):
    rep = sweep.run(spec_path, client=client, out=tmp_path, chunk_size=12, progress=False)
    assert rep.complete and rep.computed == N_RUNS and rep.chunks_written == 24, rep.summary()
    assert len(glob.glob(str(tmp_path / "part-*.parquet"))) == 24
    assert_once_and_equal(sweep.load(tmp_path), serial)
    # a second call finds everything done and computes nothing
    again = sweep.run(spec_path, client=client, out=tmp_path, progress=False)
    assert again.skipped == N_RUNS and again.computed == 0


def test_killed_worker_still_gives_every_run_once(client, spec_path, serial, tmp_path):
    before = client.run(os.getpid)
    killed = {}

    def kill_one(report):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys] or list(before)
        killed[busy[0]] = before[busy[0]]
        os.kill(before[busy[0]], signal.SIGKILL)       # mid-task: it is processing a chunk

    rep = sweep.run(spec_path, client=client, out=tmp_path, chunk_size=24, progress=False,
                    callback=kill_one)
    assert killed, "no worker was killed"
    assert rep.complete and not rep.failed_chunks, rep.summary()
    assert_once_and_equal(sweep.load(tmp_path), serial)
    deadline = time.time() + 30                        # the nanny brings a worker back
    while len(client.scheduler_info()["workers"]) < 2 and time.time() < deadline:
        time.sleep(0.2)
    after = client.run(os.getpid)
    assert set(after.values()) != set(before.values()), "the killed worker is still there"


def test_interrupted_then_resumed_equals_uninterrupted(client, spec_path, serial, tmp_path):
    first = sweep.run(spec_path, client=client, out=tmp_path, chunk_size=12, progress=False,
                      max_chunks=3)
    assert first.interrupted and first.chunks_written == 3 and first.computed == 36
    assert len(sweep.load(tmp_path)) == 36

    class Stop(Exception):
        pass

    def crash(report):          # an interruption that is not polite (like Ctrl-C)
        if report.chunks_written == 2:
            raise Stop

    with pytest.raises(Stop):
        sweep.run(spec_path, client=client, out=tmp_path, chunk_size=12, progress=False,
                  callback=crash)
    partial = len(sweep.load(tmp_path))
    assert partial == 36 + 24
    last = sweep.run(spec_path, client=client, out=tmp_path, chunk_size=12, progress=False)
    assert last.skipped == partial and last.computed == N_RUNS - partial and last.complete
    assert_once_and_equal(sweep.load(tmp_path), serial)


def test_readers_only_ever_see_whole_files(client, spec_path, serial, tmp_path):
    out = tmp_path / "out"
    os.makedirs(out)
    stale = out / ".part-0123456789abcdef.parquet.k2j3h4.tmp.parquet"
    stale.write_bytes(b"half a parquet file")          # left by a writer that crashed
    seen, bad, stop = set(), [], threading.Event()

    def reader():
        while not stop.is_set():
            for f in os.listdir(out):
                if f.startswith("part-"):
                    try:
                        pq.read_table(out / f)
                        seen.add(f)
                    except Exception as exc:          # noqa: BLE001 - recorded, asserted
                        bad.append((f, repr(exc)))

    t = threading.Thread(target=reader)
    t.start()
    try:
        sweep.run(spec_path, client=client, out=out, chunk_size=8, progress=False)
    finally:
        stop.set()
        t.join()
    assert not bad, bad[:3]
    assert seen, "the reader saw no file"
    assert sorted(os.listdir(out)) == sorted(
        ["_sweep.json", ".offsetquad-sweep.lock"]
        + [os.path.basename(p) for p in glob.glob(str(out / "part-*.parquet"))])
    assert_once_and_equal(sweep.load(out), serial)


# The atomic writer itself (invisible until complete, nothing left on failure) is tested
# in test_files.py: every file of offsetquad goes through offsetquad.files.


def test_cli_against_a_scheduler_address(client, spec_path, serial, tmp_path, capsys):
    import argparse

    from offsetquad import cli_sweep

    parser = argparse.ArgumentParser(prog="offsetquad")
    cli_sweep.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["sweep", spec_path, "--scheduler", client.scheduler.address,
                              "--out", str(tmp_path), "--quiet"])
    assert args.func(args) == 0
    assert f"{N_RUNS} runs" in capsys.readouterr().out
    assert_once_and_equal(sweep.load(tmp_path), serial)


# ---------------------------------------------------------------------------------------
# Ids, the spec, refused runs, plots (no cluster needed)
# ---------------------------------------------------------------------------------------

def test_ids_are_stable_and_follow_the_parameters():
    spelled = lambda d: sweep.expand({"duration": d, "dt": 2e-3})[0].id  # noqa: E731
    assert spelled(2) == spelled(2.0)                  # 2 and 2.0 are the same run
    assert spelled(2.0) != spelled(2.002)
    a = {"axis": [{"name": "f", "key": "trajectory.frequency", "values": [0.1, 0.2]},
                  {"name": "c", "key": "controller.type", "values": ["C_O", "C_Z"]}]}
    b = {"axis": a["axis"][::-1]}
    assert {r.id for r in sweep.expand(a)} == {r.id for r in sweep.expand(b)}
    # and not on the run's position or the sweep's name
    assert sweep.expand({"sweep": {"name": "x"}})[0].id == sweep.expand({})[0].id


def test_controller_model_differs_from_plant():
    runs = sweep.expand({"axis": [{"name": "e", "key": "controller.model.offset",
                                   "op": "relative", "values": [0.3]},
                                  {"name": "m", "key": "params.load_mass", "op": "factor",
                                   "values": [2.0]}]})
    sc = runs[0].scenario
    assert sc["params"]["offset"] == [0.05, 0.05, -0.05]
    assert np.allclose(sc["controller"]["model"]["offset"], [0.065, 0.065, -0.065], rtol=0,
                       atol=1e-15)
    # the belief starts from this run's plant: m_L doubled in both, r only in the model
    assert sc["params"]["load_mass"] == sc["controller"]["model"]["load_mass"] == 0.174


BAD = [
    ("[[axis]]\nname = 'e'\nkey = 'controller.model.ofset'\nvalues = [0.1]\n", "'key'", 3),
    ("[[axis]]\nname = 'e'\nkey = 'params.offset'\nop = 'scale'\nvalues = [0.1]\n", "'op'", 4),
    ("[[axis]]\nname = 'e'\nkey = 'params.offset'\n", "'values'", 1),
    ("[[axis]]\nname = 'a'\nkey = 'params.load_mass'\nvalues = [-1.0]\n", "'values'", 4),
    ("[[axis]]\nname = 'f'\nkey = 'trajectory.point'\nvalues = [1.0]\n", "point", 4),
    ("[sweep]\nname = 'x'\nsamples = 0\n", "'samples'", 3),
    ("[sweep]\nname = 'x'\nduration = 2.0\n", "'duration'", 3),   # top-level keys go first
    ("[params]\nquad_mass = 0.5\ncable_length = -1.0\n", "cable_length", 3),
    ("duration = 2.0\ncable = 'rope'\n", "cable", 2),
    ("[trajectory]\ntype = 'circle'\npoint = [0, 0, 1]\n", "point", 3),
    ("[plants]\nquad_mass = 1.0\n", "plants", 1),
]


@pytest.mark.parametrize("text, key, line", BAD)
def test_spec_errors_name_the_key_and_line(tmp_path, text, key, line):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as info:     # SpecError, or ScenarioError for the base
        sweep.load_spec(path)
    msg = str(info.value)
    assert key in msg and f"bad.toml:{line}:" in msg, msg


def test_hybrid_cable_is_run_or_refused_loudly():
    runs = sweep.expand({"duration": 0.1, "dt": 1e-3, "cable": "hybrid"})
    rec = sweep.run_chunk([(r.id, r.scenario) for r in runs])[0]
    try:
        oq.simulate(oq.Params.paper(), lambda t, s: (5.0, np.zeros(3)), duration=1e-3,
                    dt=1e-3, cable="hybrid")
        supported = True
    except ValueError:
        supported = False
    except oq.DivergenceError:
        supported = True
    if supported:
        assert rec["status"] in ("ok", "diverged"), rec
    else:
        assert rec["status"] == "error" and "hybrid" in rec["message"], rec
        assert np.isnan(rec["final_error"])


def test_plots_from_the_records(serial, tmp_path):
    import matplotlib.pyplot as plt

    figs = [
        sweep.plot_error_vs_parameter(serial, "offset_error", where={"f": 0.3}),
        sweep.plot_controller_comparison(serial[serial["f"] > 0], color="f",
                                         where={"offset_error": 0.0}),
        sweep.plot_success_heatmap(serial, "offset_error", "dx0", threshold=0.5,
                                   where={"controller": "C_O"}, bins=4,
                                   save=tmp_path / "h.png"),
    ]
    assert (tmp_path / "h.png").stat().st_size > 0
    for f in figs:
        plt.close(f)
    with pytest.raises(ValueError, match="no run matches"):
        sweep.plot_error_vs_parameter(serial, "f", where={"offset_error": 0.55})


def test_shipped_example_parses():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = sweep.load_spec(os.path.join(root, "examples", "sweeps", "fig5_misestimation.toml"))
    runs = sweep.expand(spec)
    assert len(runs) == 2 * 7 * 7 * 7 and len({r.id for r in runs}) == len(runs)
    assert {r.scenario["controller"]["model"]["load_mass"] for r in runs} == {
        0.087 * (1 + e) for e in (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)}
    assert all(p["kind"] in PLOTS for p in spec.plots)


def test_batch_path_matches_the_serial_path(spec_path, serial):
    """The task's simulate_many branch (the real one: runs grouped by their time grid and
    stepped together in Rust) gives the records of the serial oq.simulate path bit for bit,
    for every output column, on runs of both controllers and every axis."""
    runs = sweep.expand(spec_path)
    runs = runs[:20] + runs[-20:]
    assert len({r.scenario["controller"]["type"] for r in runs}) == 2
    records = sweep.run_chunk([(r.id, r.scenario) for r in runs], batch="always", threads=2)
    expected = serial.set_index("run_id").loc[[r.id for r in runs], list(sweep.OUTPUTS)]
    got = pd.DataFrame(records).set_index("run_id")[list(sweep.OUTPUTS)]
    pd.testing.assert_frame_equal(got, expected, check_exact=True, check_dtype=False,
                                  check_names=False)
    never = sweep.run_chunk([(r.id, r.scenario) for r in runs], batch="never")
    assert pd.DataFrame(never).set_index("run_id")[list(sweep.OUTPUTS)].equals(got)


def test_base_scenario_file_and_initial_state_axes(tmp_path):
    (tmp_path / "hover.toml").write_text(
        "duration = 1.0\n[trajectory]\ntype = 'hover'\npoint = [0, 0, 0]\n"
        "[controller]\ntype = 'zero_offset'\n")
    (tmp_path / "s.toml").write_text(
        "[sweep]\nbase = 'hover.toml'\n[controller]\ntype = 'offset'\n"
        "[[axis]]\nname = 'qy'\nkey = 'initial_state.q[1]'\nop = 'add'\nvalues = [0.0, 0.5]\n")
    runs = sweep.expand(tmp_path / "s.toml")
    sc = [r.scenario for r in runs]
    assert all(s["duration"] == 1.0 and s["trajectory"]["type"] == "hover" for s in sc)
    assert all(s["controller"]["type"] == "offset" for s in sc)     # this file overrides
    assert sc[0]["initial_state"]["type"] == "state"                  # the paper state, spelled out
    assert np.isclose(np.linalg.norm(sc[1]["initial_state"]["q"]), 1.0)   # renormalised
    rec = sweep.evaluate(sc[0])
    paper = oq.simulate(oq.Params.paper(), oq.OffsetController(oq.Params.paper(),
                        oq.Hover((0.0, 0.0, 0.0))), duration=1.0, dt=1e-3)
    assert abs(rec["max_error"] - float(np.max(paper.load_error))) < 1e-9
