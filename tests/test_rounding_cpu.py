"""Issue 12: the rounding-level bounds hold on "another CPU". NumPy picks its SIMD kernels at
import time from the CPU, so a machine without AVX2 (or with AVX-512, or aarch64 without SVE)
computes other last bits. NPY_DISABLE_CPU_FEATURES switches every dispatched kernel back to the
baseline build here, and the tests marked ``rounding`` (the bounds of conftest.rounding_bound)
must still pass. OPENBLAS_CORETYPE is deliberately left alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent

_PROBE = ("import json, numpy as np; "
          "m = getattr(np, '_core', None) or np.core; m = m._multiarray_umath; "
          "print(json.dumps({k: bool(m.__cpu_features__.get(k)) for k in m.__cpu_dispatch__}))")


def _dispatched() -> list[str]:
    """The CPU features NumPy dispatches to beyond its baseline build (NumPy 1.x: AVX2, FMA3,
    AVX512F, ...; NumPy 2.x: X86_V3, X86_V4, ...; aarch64: ASIMDHP, SVE, ...)."""
    core = getattr(np, "_core", None) or np.core
    return list(core._multiarray_umath.__cpu_dispatch__)


def _run(args: list[str], features: list[str]) -> subprocess.CompletedProcess:
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(features))
    return subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          timeout=120, env=env, cwd=TESTS.parent)


def test_rounding_bounds_hold_with_numpys_simd_dispatch_disabled():
    features = _dispatched()
    probe = _run(["-c", _PROBE], features)
    assert probe.returncode == 0, probe.stderr
    active = json.loads(probe.stdout)
    # The variable really took effect: no dispatched kernel is active in the child.
    assert not any(active.values()), f"still active under NPY_DISABLE_CPU_FEATURES: {active}"
    files = sorted(str(f) for f in TESTS.glob("test_*.py")
                   if f.name != Path(__file__).name and "mark.rounding" in f.read_text(encoding="utf-8"))
    proc = _run(["-m", "pytest", "-q", "-m", "rounding", "-p", "no:cacheprovider", *files], features)
    tail = proc.stdout[-3000:] + proc.stderr[-2000:]
    # Exit 0 (not 5): marked tests were collected and all of them passed.
    assert proc.returncode == 0, tail
    summary = proc.stdout.strip().splitlines()[-1]
    assert " passed" in summary and "failed" not in summary and "skipped" not in summary, summary
