"""benches/sidebyside.py in its quickest mode produces a well-formed table (no timing is
asserted: timings live only in the benchmarks), and benches/compare.py parses its options."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benches"))

import compare  # noqa: E402  (benches/compare.py)
import sidebyside as bench  # noqa: E402  (benches/sidebyside.py)
import summary  # noqa: E402  (benches/summary.py)


def test_quick_bench_produces_a_well_formed_table(tmp_path):
    plan = dataclasses.replace(bench.QUICK, rounds=2, sample_s=0.0005, run_s=0.05,
                               sweep_freqs=(0.3,), batch_ns=(1, 4), loop_max_n=1,
                               durations=(0.02,), prefix_s=0.005, budget_s=0.0)
    report = bench.run(plan=plan, out=str(tmp_path), progress=False, plots=False)

    lines = report.table().splitlines()
    width = len(bench.COLUMNS) + 2
    assert all(line.startswith("|") and line.count("|") == width for line in lines), lines
    assert [r.key for r in report.rows] == ["derivative", "open_loop", "closed_loop", "run", "sweep"]
    assert len(lines) == 2 + len(report.rows)
    for row in report.rows:
        for key, _, base in bench.COLUMNS:
            if key in report.unavailable:
                continue
            cell = row.cells.get(key)
            if cell is None:  # not applicable (e.g. bare MuJoCo calls in a closed loop)
                assert key == "mjc", (row.key, key)
                continue
            assert cell.median > 0 and math.isfinite(cell.median), (row.key, key)
            if base:
                assert cell.ratio is not None and cell.ratio > 0, (row.key, key)
    assert "n/a" not in report.table() or report.unavailable
    assert "≤ 2 µs" in report.targets_table() and "≥ 1.8×" in report.targets_table()
    md = (tmp_path / "benchmarks.md").read_text()
    assert report.table() in md
    data = json.loads((tmp_path / "benchmarks.json").read_text())
    assert {r["key"] for r in data["rows"]} == {r.key for r in report.rows}
    # what BENCHMARKS.md's machine block and idle verdict read
    m = data["machine"]
    assert {"cpu", "cpu_flags", "nproc", "loadavg", "loadavg_end", "rustc"} <= set(m), m
    if os.path.exists("/proc/stat"):  # Linux: the other processes' CPU during the run
        assert m["others_cpu_cores"] >= 0
    assert "criterion" in data


def _estimates(root, name, median_ns):
    d = root.joinpath(*name.split("/"), "new")
    d.mkdir(parents=True)
    d.joinpath("estimates.json").write_text(json.dumps({"median": {
        "point_estimate": median_ns,
        "confidence_interval": {"lower_bound": 0.9 * median_ns, "upper_bound": 1.1 * median_ns}}}))


def test_criterion_results_are_read_from_the_estimates_and_judged_against_the_goals(tmp_path):
    """criterion_results reads target/criterion/<group>/<bench>/new/estimates.json (ns -> s);
    summary.goal_rows turns them into issue 15's verdicts: checked against throughputs and
    ratios computed here by hand from the same made-up medians."""
    crit = tmp_path / "criterion"
    # (criterion writes a "/" inside a bench id as "_": the ids below are its directory names)
    stacked = "simulate_many_stacked_1000x0.25s/record_every_{}_threads_{}"
    made_up = {"flat_map_offset": 400.0, "closed_loop_step_table": 600.0,
               "batch_step_1000/lanes_threads_1": 1.0e6, "batch_step_1000/lanes_threads_2": 0.5e6,
               stacked.format(1, 1): 150e6, stacked.format(1000, 1): 100e6,
               stacked.format(1, 2): 50e6, stacked.format(1000, 2): 60e6}
    for name, ns in made_up.items():
        _estimates(crit, name, ns)
    res = bench.criterion_results(str(crit))
    assert set(res) == set(made_up)
    assert math.isclose(res["flat_map_offset"]["median"], 400e-9) and math.isclose(res["flat_map_offset"]["hi"], 440e-9)
    rows = {(g, by): (v, met) for g, by, v, _, met in summary.goal_rows({"criterion": res})}
    by_goal = {g: (v, met) for (g, by), (v, met) in rows.items() if by.startswith("criterion")}
    assert by_goal["3. `flat_map_offset`"] == (res["flat_map_offset"]["median"], True)  # 400 ns <= 500 ns
    assert by_goal["4. closed-loop step (table C_O + RK4)"][1] is False  # 600 ns > 500 ns
    v, met = by_goal["2. `simulate_many` closed loop, `record_every=1000`, 2 threads"]
    assert math.isclose(v, 1000 * 250 / 60e-3) and met is True  # 4.17e6 >= 4e6
    assert by_goal["2. recording cost: every step / every 1000th, 1 thread"][1] is True  # 1.5 < 2
    # Goal 6 is judged on the interleaved Python rounds only (criterion's thread rows are
    # separate benches measured apart): paired per round, median of the ratios.
    assert not any(g.startswith("6.") for g in by_goal)
    threads = {f"simulate_many, record_every={re}, threads={k}": {"samples_s": s}
               for re, k, s in [(1, 1, [3.0, 2.0, 4.0]), (1, 2, [1.5, 1.0, 2.5]),
                                (1000, 1, [2.0, 2.0, 2.0]), (1000, 2, [1.0, 1.25, 1.5])]}
    py = {g: (v, met) for g, by, v, _, met in summary.goal_rows({"plan": {"name": "full"}, "threads": threads})
          if g.startswith("6. ") and "simulate_many" in g}
    assert py["6. thread scaling 1 → 2, `simulate_many` N = 1000, every step recorded"] == (2.0, True)  # 2, 2, 1.6
    v, met = py["6. thread scaling 1 → 2, `simulate_many` N = 1000, `record_every=1000`"]
    assert math.isclose(v, 1.6) and met is False  # ratios 2, 1.6, 1.33
    # Not measured stays empty, not "no".
    assert by_goal["5. vector env, per env-step at 256 envs (Rust core, 10 substeps)"] == (None, None)
    # The Python run row judges a 40 s run only: a --quick plan's shorter run is not measured.
    run_row = {"key": "run", "cells": {"oq": {"median_s": 0.02}}}
    for plan, expect in (({"name": "full", "run_s": 40.0, "sweep_freqs": [0] * 7}, (0.02, True)),
                         ({"name": "quick", "run_s": 0.5, "sweep_freqs": [0, 0.3]}, (None, None))):
        got = {(g, by): (v, met) for g, by, v, _, met in summary.goal_rows({"plan": plan, "rows": [run_row]})}
        assert got[("3. fresh 40 s paper run", "Python `oq.simulate` (side by side)")] == expect


def test_compare_script_parses_its_options():
    args = compare.parser().parse_args(["--quick", "--out", "x"])
    assert args.quick and args.out == "x" and not args.quiet and args.wait_idle == 0
    assert compare.parser().parse_args(["--wait-idle", "60"]).wait_idle == 60


def test_wait_idle_returns_at_once_when_idle_and_gives_up_after_its_limit():
    # thresholds above / below any possible load average, so the outcome does not depend on
    # what else runs on the machine
    # (and a stand-in for the machine probe: None is "not built", not checked)
    assert compare.wait_idle(0.0, threshold=float("inf"), say=lambda m: None, probe=lambda: None) is True
    said = []
    assert compare.wait_idle(0.0, threshold=-1.0, poll_s=0.0, say=said.append, probe=lambda: None) is False
    assert said and "not idle" in said[-1]


def test_wait_idle_waits_while_the_host_shares_the_cpus():
    # A VM's load average cannot see the host: the probe's scaling below 1.9 (of its work in
    # registers, or of the lane kernel alone) is not idle, waited out until it is back (here
    # on the third probe).
    scalings, said = iter([(1.4, 1.99), (1.99, 1.7), (1.98, 1.95)]), []

    def probe():
        fp, lanes = next(scalings)
        return {"fp": {"median": fp}, "lanes": {"median": lanes}}

    assert compare.wait_idle(10.0, threshold=float("inf"), poll_s=0.0, say=said.append, probe=probe) is True
    assert len(said) == 2 and all("1.9" in m and "waiting" in m for m in said), said
    low = lambda: {"fp": {"median": 1.5}}  # noqa: E731
    said.clear()
    assert compare.wait_idle(0.0, threshold=float("inf"), poll_s=0.0, say=said.append, probe=low) is False
    assert "not idle" in said[-1] and "scaling 1.50" in said[-1]


def test_wait_scaling_gates_the_thread_rows_on_the_probe_alone():
    # Mid-run the load average counts the run itself: the gate before the thread rows waits on
    # the probe's scaling only, returns the probe it waited for, and gives up after its limit
    # with the last probe (None: the probe is not built, nothing to wait for).
    seq, said = iter([(1.5, 1.99), (1.99, 1.62), (1.97, 1.93)]), []

    def probe():
        fp, lanes = next(seq)
        return {"fp": {"median": fp}, "lanes": {"median": lanes}}

    got = compare.wait_scaling(10.0, say=said.append, probe=probe, poll_s=0.0)
    assert got["lanes"]["median"] == 1.93 and len(said) == 2 and all("waiting" in m for m in said), said
    said.clear()
    low = lambda: {"fp": {"median": 1.6}}  # noqa: E731
    assert compare.wait_scaling(0.0, say=said.append, probe=low, poll_s=0.0)["fp"]["median"] == 1.6
    assert "anyway" in said[-1]
    assert compare.wait_scaling(0.0, say=said.append, probe=lambda: None) is None


def test_the_udaan_adapter_sets_the_private_attributes_it_names():
    # udaan is optional (the bench extra), so CI may never run its columns: the one class
    # that touches its private attributes is checked on a stand-in object instead (a
    # refactor once made set_substeps call itself).
    import types

    model = types.SimpleNamespace(_inner_loop_steps=4, h=bench.DT / 4)
    bench.UdaanPrivate.set_substeps(model, 40)
    assert model._inner_loop_steps == 40 and model.h == bench.DT / 40


def test_the_machine_block_shows_each_probe_of_the_run_or_that_it_is_missing():
    p = {"fp": {"median": 1.987}, "lanes": {"median": 1.71}, "fresh_writes": {"median": 1.234},
         "handover_ns": {"median": 412.6}}
    (line,) = summary.probe_lines({"machine": {"probes": {"start": p, "threads_after": None}}})
    assert "at the start of the Python run: FP 1.99×, lanes 1.71×, fresh writes 1.23×, hand-over 413 ns" in line
    assert "after them: not measured" in line and "before the criterion run: not measured" in line
    (old,) = summary.probe_lines({"machine": {}})
    assert "not recorded" in old
