"""Every `offsetquad.<name>` or `oq.<name>` that a comment, docstring or page names exists
(issue 14: "fix the stale references", fixed as a class): a name that was renamed or removed
fails here with the file that still names it."""

from __future__ import annotations

import importlib
import pathlib
import re

import offsetquad

ROOT = pathlib.Path(__file__).resolve().parents[1]
GLOBS = ["rust/**/*.rs", "python/offsetquad/**/*.py", "python/offsetquad/*.pyi", "*.md", "docs/**/*.md",
         "examples/*.py", "benches/*.py", "tests/*.py"]
NAME = re.compile(r"(?<![\w/.-])(offsetquad|oq)\.([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)")
#: Dotted strings that are not Python names: the Parquet metadata keys of a sweep's parts.
NOT_NAMES = {"offsetquad.rows", "offsetquad.sha256"}


def resolves(dotted: str) -> bool:
    """`dotted` (after `offsetquad.`) is an attribute chain or an importable submodule path."""
    obj, module = offsetquad, "offsetquad"
    for part in dotted.split("."):
        if hasattr(obj, part):
            obj, module = getattr(obj, part), f"{module}.{part}"
            continue
        try:
            obj = importlib.import_module(f"{module}.{part}")
        except ImportError:
            return False
        module = f"{module}.{part}"
    return True


def references():
    for pattern in GLOBS:
        for path in sorted(ROOT.glob(pattern)):
            if "target" in path.relative_to(ROOT).parts:
                continue
            for m in NAME.finditer(path.read_text()):
                yield m.group(0), m.group(2), path.relative_to(ROOT)


def test_the_checker_can_fail():
    assert resolves("Params.paper") and resolves("reference.flat") and resolves("sim.final_window")
    assert not resolves("SampledTrajectory") and not resolves("Params.no_such") and not resolves("reference.nope")


def test_every_named_offsetquad_object_exists():
    found = list(references())
    assert len(found) > 100  # the scan sees the tree
    stale = sorted({(text, str(path)) for text, dotted, path in found if text not in NOT_NAMES and not resolves(dotted)})
    assert not stale, f"names that no longer exist: {stale}"
    texts = {text for text, _, _ in found}
    assert NOT_NAMES <= texts, f"unused exceptions: {NOT_NAMES - texts}"


# --- repo paths ------------------------------------------------------------------------------
# Every file path a test, page, docstring or Rust doc comment names (`python/offsetquad/x.py`,
# `rust/src/y.rs`, `dynamics/hybrid.rs`, a bare `x.py`) is a file of the repo: a path with a
# folder must end an existing file's path, a bare name must be some file's name.
PATH = re.compile(r"(?<![\w/.:-])((?:[\w-]+/)*[\w-]+\.(?:py|rs|pyi))(?![\w/(-])")
PATH_GLOBS = GLOBS + ["tests/*.rs", "examples/*.rs", "benches/*.rs"]
#: Named files that are not in the repo by design: build.rs's generated docstring table (in
#: cargo's OUT_DIR) and the temporary copy of the old animation module the benchmark writes.
NOT_PATHS = {"OUT_DIR/pydoc.rs", "animation_old.py"}
SKIP_DIRS = {"target", ".git", "node_modules", "__pycache__"}


def repo_files() -> list:
    return [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*")
            if p.is_file() and not SKIP_DIRS & set(p.relative_to(ROOT).parts)]


def path_exists(named: str, files: list) -> bool:
    if "/" not in named:
        return any(f.rsplit("/", 1)[-1] == named for f in files)
    return any(f == named or f.endswith("/" + named) for f in files)


def path_references():
    for pattern in dict.fromkeys(PATH_GLOBS):
        for path in sorted(ROOT.glob(pattern)):
            if SKIP_DIRS & set(path.relative_to(ROOT).parts) or path == pathlib.Path(__file__).resolve():
                continue   # this file names missing paths on purpose (the checker's own test)
            for m in PATH.finditer(path.read_text()):
                yield m.group(1), path.relative_to(ROOT).as_posix()


def test_the_path_checker_can_fail():
    files = repo_files()
    assert path_exists("python/offsetquad/sim.py", files) and path_exists("dynamics/hybrid.rs", files)
    assert path_exists("conftest.py", files)
    assert not path_exists("python/offsetquad/sweep.py", files) and not path_exists("bench.py", files)
    assert [m.group(1) for m in PATH.finditer("see `rust/src/lib.rs`, obj.py() and x.pyc")] == ["rust/src/lib.rs"]


def test_every_named_repo_path_exists():
    files = repo_files()
    found = list(path_references())
    assert len(found) > 200  # the scan sees the tree
    stale = sorted({(named, where) for named, where in found if named not in NOT_PATHS
                    and not path_exists(named, files)})
    assert not stale, f"paths that do not exist (renamed or removed files): {stale}"
    assert NOT_PATHS <= {named for named, _ in found}, "unused exceptions"


def _extras() -> dict:
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        import tomli as tomllib
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]


def test_every_extra_named_in_messages_and_docs_is_declared_with_what_it_installs():
    """Every `offsetquad[X]` that an error message or the docs tell a user to install is an
    extra of pyproject.toml, and the modules the message says it is for are in it."""
    extras = _extras()
    files = [*sorted((ROOT / "python" / "offsetquad").rglob("*.py")), ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    named = {m for f in files for m in re.findall(r"offsetquad\[([a-z_-]+)\]", f.read_text())}
    assert {"spline", "sweep"} <= named, named   # the checker sees the two that exist
    missing = sorted(named - set(extras))
    assert not missing, f"extras named but not declared: {missing}"
    assert any(r.startswith("scipy") for r in extras["spline"])
    assert {"pyarrow", "pandas"} <= {re.split(r"[<>=\[]", r)[0] for r in extras["sweep"]}


def test_sampled_trajectory_without_scipy_names_its_extra(monkeypatch):
    """sampled_trajectory(periodic=False) without SciPy says which extra installs it."""
    import sys

    import numpy as np
    import pytest
    monkeypatch.setitem(sys.modules, "scipy.interpolate", None)
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ImportError, match=r"pip install 'offsetquad\[spline\]'"):
        offsetquad.sampled_trajectory(t, np.stack([t, t, t], axis=1), periodic=False)
