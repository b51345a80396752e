"""Fuzzing the whole public Python API in a subprocess (issue 8).

The loop (``tests/_fuzz_worker.py``) runs in a child interpreter, so a segfault or an
abort in the compiled core shows up here as a non-zero exit status, with the input that
was being tried printed. CI runs ``OFFSETQUAD_FUZZ_SECONDS`` (default 12) seconds; a longer
run: ``OFFSETQUAD_FUZZ_SECONDS=3600 OFFSETQUAD_FUZZ_SEED=1 pytest tests/test_fuzz_subprocess.py -s``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

WORKER = os.path.join(os.path.dirname(__file__), "_fuzz_worker.py")
#: The families outside the numerical core (issue 13): scenario TOML text, sweep specs,
#: oq.unpack, the Gymnasium env (constructor and step), output-folder names, and the CLI
#: (simulate with mutated scenario files, animate with bit-flipped/truncated .npz files),
#: where exit 2 must come with exactly one message line.
OUTSIDE_FAMILIES = ("scenario_toml", "sweep_spec", "unpack", "env_init", "env_step", "inside",
                    "cli_simulate", "cli_animate")


def test_the_public_api_survives_random_garbage(tmp_path):
    seconds = float(os.environ.get("OFFSETQUAD_FUZZ_SECONDS", "12"))
    seed = int(os.environ.get("OFFSETQUAD_FUZZ_SEED", "20260808"))
    log = tmp_path / "last_input.txt"
    proc = subprocess.run([sys.executable, WORKER, str(seconds), str(seed), str(log)],
                          capture_output=True, text=True, timeout=seconds + 120,
                          env={**os.environ, "RAYON_NUM_THREADS": "2"})
    last = log.read_text() if log.exists() else "<none>"
    assert proc.returncode == 0, (
        f"fuzz worker exited with status {proc.returncode} (negative = killed by a signal)\n"
        f"last input: {last}\nstderr:\n{proc.stderr[-4000:]}")
    counts = json.loads(proc.stdout.strip().splitlines()[-1])
    families = counts.pop("families")
    print(f"\nfuzz (seed {seed}, {seconds:g} s): {counts}")
    for name, c in sorted(families.items()):
        print(f"  {name:26s} {c['inputs']:6d} calls: {c['ok']:6d} ok, {c['refused']:6d} refused, "
              f"{c['diverged']:4d} diverged")
    assert counts["crashes"] == 0 and counts["nans"] == 0
    assert counts["inputs"] > 100 and counts["ok"] > 0 and counts["refused"] > 0
    # Every family of issue 13 was tried, and each refused something (the garbage reached it).
    for name in OUTSIDE_FAMILIES:
        assert families.get(name, {}).get("inputs", 0) > 0, f"family {name} never tried"
        assert families[name]["refused"] > 0, f"family {name} refused nothing"


KNOWN_CRASHERS = """
import offsetquad as oq
p = oq.Params.paper()
c = oq.OffsetController(p, oq.Circle())
for call in (lambda: oq.simulate(p, c, 1e6, 1e-3),                 # 1e9 samples: aborted (OOM)
             lambda: oq.simulate_many(p, c, oq.paper_initial_state()[None].repeat(200, 0), 1e3, 1e-3)):
    try:
        call()
    except MemoryError as exc:
        assert "recorded samples" in str(exc), exc
    else:
        raise SystemExit("not refused")
print("ok")
"""


def test_inputs_that_once_aborted_the_process_are_refused():
    proc = subprocess.run([sys.executable, "-c", KNOWN_CRASHERS], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
