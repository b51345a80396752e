"""The type stub of the native module matches it (mypy.stubtest) and ships with py.typed.

When a function or class is added to the Rust bindings, add it to
python/offsetquad/_core.pyi (signature, docstring with units and frames); this test names
whatever is missing or different.
"""

from __future__ import annotations

import os
import subprocess
import sys

import offsetquad
import offsetquad._core as core

PKG = os.path.dirname(offsetquad.__file__)


def test_stub_and_marker_are_in_the_package():
    assert os.path.isfile(os.path.join(PKG, "_core.pyi"))
    assert os.path.isfile(os.path.join(PKG, "py.typed"))


def test_every_public_native_name_is_in_the_stub():
    """A quick check with a readable message before the full stubtest."""
    with open(os.path.join(PKG, "_core.pyi"), encoding="utf-8") as fh:
        stub = fh.read()
    missing = [n for n in core.__all__
               if f"def {n}(" not in stub and f"class {n}" not in stub and f"\n{n}:" not in stub]
    assert missing == [], f"add these to _core.pyi: {missing}"


def test_stubtest_passes(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "offsetquad._core",
         "--mypy-config-file", os.devnull],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={**os.environ, "MYPY_CACHE_DIR": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stdout + proc.stderr
