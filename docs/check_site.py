"""The documentation site (mkdocs-material) builds without warnings from the README, the
spec, the API reference (docstrings and the native stub) and the reproduced figures.

Run by CI as its own step (``python3 docs/check_site.py``), not by the unit tests."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def check(tmp_path: pathlib.Path) -> None:
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    index = (tmp_path / "index.html").read_text()
    assert "pip install . &amp;&amp; offsetquad reproduce" in index or "offsetquad reproduce" in index
    api = (tmp_path / "api" / "offsetquad" / "index.html").read_text()
    assert "simulate_many" in api and "Params" in api
    core = (tmp_path / "api" / "core" / "index.html").read_text()
    assert "OffsetController" in core and "tension" in core
    for page, name in (("plotting", "plot_overview"), ("animation", "FrameRenderer"), ("mjcf", "replay"),
                       ("envs", "OffsetQuadLoadEnv"), ("sweep", "plot_success_heatmap"),
                       ("trajectories", "sampled_trajectory"), ("benchmarks", "animation_speed.py")):
        html = (tmp_path / "api" / page / "index.html").read_text()
        assert name in html, f"api/{page}: {name} missing"
    figures = (tmp_path / "figures" / "index.html").read_text()
    for name in ("fig3_snapshots.png", "fig4_top_view.png", "fig5_final_error.png", "rigid_vs_hybrid.png"):
        assert name in figures and (tmp_path / "figures" / name).stat().st_size > 10_000


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        check(pathlib.Path(d))
    print("docs site: built strictly, pages and figures present")
