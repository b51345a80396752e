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
