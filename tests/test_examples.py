"""Every script in examples/ runs to the end (in its short --quick form) and exits 0."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

EXAMPLES = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "examples")
SCRIPTS = ["quickstart.py", "custom_trajectory.py", "batch_stepping.py", "gym_rollout.py",
           "scenario_run.py", "waypoint_delivery.py"]


def test_every_example_is_tested():
    shipped = sorted(f for f in os.listdir(EXAMPLES) if f.endswith(".py"))
    assert shipped == sorted(SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_runs(script, tmp_path):
    args = [sys.executable, os.path.join(EXAMPLES, script), "--quick"]
    if script in ("scenario_run.py", "waypoint_delivery.py"):
        args += ["--out", str(tmp_path)]
    env = {**os.environ, "OFFSETQUAD_QUICK": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, f"{script} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    assert proc.stdout.strip(), f"{script} printed nothing"
