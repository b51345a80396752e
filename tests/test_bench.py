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


def test_compare_script_parses_its_options():
    args = compare.parser().parse_args(["--quick", "--out", "x"])
    assert args.quick and args.out == "x" and not args.quiet


def test_the_udaan_adapter_sets_the_private_attributes_it_names():
    # udaan is optional (the bench extra), so CI may never run its columns: the one class
    # that touches its private attributes is checked on a stand-in object instead (a
    # refactor once made set_substeps call itself).
    import types

    model = types.SimpleNamespace(_inner_loop_steps=4, h=bench.DT / 4)
    bench.UdaanPrivate.set_substeps(model, 40)
    assert model._inner_loop_steps == 40 and model.h == bench.DT / 40
