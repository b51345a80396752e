"""`reproduce` writes every figure and the table of the paper's Section V, and the offset
controller C_O beats the zero-offset controller C_Z at f = 0.3 Hz (quick runs, 12 s)."""

import csv
import os
import subprocess
import sys

import numpy as np
import pytest

from offsetquad.reproduce import reproduce

FIGURES = ["fig3_snapshots.png", "fig4_top_view.png", "fig5_final_error.png",
           "fig5_final_error_log.png", "remark7_top_view.png", "errors_r1.png",
           "tension_r1.png"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("reproduce")
    return out_dir, reproduce(out_dir, quick=True, progress=False)


def expected_files(out):
    files = FIGURES + ["table.md", "table.csv"]
    if out["available"]["exact"]:
        files.append("exact_dt_convergence.png")
    if out["available"]["hybrid"]:
        files.append("rigid_vs_hybrid.png")
    return files


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_expected_file_is_written(quick_run):
    out_dir, out = quick_run
    for name in expected_files(out):
        path = out_dir / name
        assert path.is_file() and path.stat().st_size > 0, f"missing or empty: {name}"
    assert set(os.path.basename(p) for p in out["paths"].values()) >= set(expected_files(out))


def test_figures_are_real_images(quick_run):
    import matplotlib.image as mpimg

    out_dir, out = quick_run
    for name in expected_files(out):
        if not name.endswith(".png"):
            continue
        img = mpimg.imread(out_dir / name)
        h, w = img.shape[:2]
        variance = float(np.var(img[..., :3]))
        assert h >= 300 and w >= 400, f"{name}: {w}x{h} px, expected at least 400x300"
        assert variance > 1e-3, f"{name}: pixel variance {variance:.2e}, looks blank"


def test_table_compares_c_o_and_c_z_at_0_3_hz(quick_run):
    out_dir, out = quick_run
    rows = [r for r in read_rows(out_dir / "table.csv")
            if r["experiment"] == "sweep" and r["offset"] == "r1" and float(r["f_hz"]) == 0.3]
    errors = {r["controller"]: float(r["final_error_m"]) for r in rows}
    assert {"C_O", "C_Z"} <= set(errors), f"controllers in the table: {sorted(errors)}"
    assert errors["C_O"] < errors["C_Z"], f"C_O {errors['C_O']:.4g} m, C_Z {errors['C_Z']:.4g} m"
    paper = {r["controller"]: r["paper_text"] for r in rows}
    spec = control_md_table()
    assert paper["C_O"] == spec[("r1", 0.3)]["paper C_O"] and paper["C_Z"] == spec[("r1", 0.3)]["paper C_Z"]
    md = (out_dir / "table.md").read_text(encoding="utf-8")
    assert "| r1 | 0.3 | C_O |" in md and "| r1 | 0.3 | C_Z |" in md


def control_md_table():
    """The table of docs/spec/control.md §6, {(offset, f): {column: text}}: the source the
    constants of offsetquad.reproduce are copied from."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(root, "docs", "spec", "control.md"), encoding="utf-8") as fh:
        text = fh.read()
    rows = [line.strip().strip("|").split("|") for line in text[text.index("## 6."):].splitlines()
            if line.startswith("| r")]
    head = ["offset", "f", "C_O", "C_Z", "paper C_O", "paper C_Z"]
    out = {}
    for cells in rows:
        row = dict(zip(head, (c.strip() for c in cells)))
        out[(row["offset"], float(row["f"]))] = row
    assert len(out) == 3, out
    return out


def test_the_paper_and_spec_numbers_are_those_of_control_md():
    """reproduce.PAPER (the paper's numbers) and reproduce.SPEC (control.md §6) hold what the
    spec's table says, for every row of it (a typo in either would put a wrong number beside
    the results)."""
    from offsetquad.reproduce import C_O, C_Z, PAPER, SPEC

    for (offset, f), row in control_md_table().items():
        for name in (C_O, C_Z):
            value, printed = PAPER[(offset, f, name)]
            assert printed == row[f"paper {name}"], (offset, f, name)
            if value is not None and printed[0].isdigit():
                assert value == float(printed)
            mean, std = SPEC[(offset, f, name)]
            numbers = row[name].lstrip("~").split()[0::2]     # "0.032 ± 0.009" -> 0.032, 0.009
            assert mean == float(numbers[0]), (offset, f, name, row[name])
            if std is not None:
                assert std == float(numbers[1]), (offset, f, name, row[name])


def test_cli_reproduce_quick(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "offsetquad", "reproduce", "--out",
                           str(tmp_path), "--quick", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "table.md").is_file() and (tmp_path / "table.csv").is_file()
    assert "table.md" in proc.stdout


@pytest.mark.parametrize("argv", [["--help"], ["reproduce", "--help"]])
def test_cli_help(argv):
    proc = subprocess.run([sys.executable, "-m", "offsetquad", *argv],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "reproduce" in proc.stdout


def test_the_run_count_of_table_md_names_every_run_its_wall_time_includes(quick_run):
    # The wall time covers the table's runs and the real-vehicle and waypoint experiments, so
    # the count beside it names all three (it once gave the table's alone).
    out_dir, out = quick_run
    last = (out_dir / "table.md").read_text(encoding="utf-8").strip().splitlines()[-1]
    n, vehicle, waypoint = len(out["rows"]), len(out["real_vehicle"]), len(out["waypoint"])
    assert vehicle and waypoint
    assert last.startswith(f"{n} runs in this table (plus {vehicle} real-vehicle and {waypoint} waypoint runs), ")
    assert last.endswith(" s wall time.")
