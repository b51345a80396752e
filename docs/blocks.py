"""The blocks of the docs that are program output, not typed text.

A block is the text between ``<!-- name:start -->`` and ``<!-- name:end -->`` in README.md,
BENCHMARKS.md or docs/*.md. Each name has a generator here: the reproduction tables come from
:func:`offsetquad.reproduce.doc_blocks` (the same runs ``offsetquad reproduce`` makes, without
the figures), the benchmark tables from the stored output of the benchmark scripts
(``benches/results/benchmarks.md`` and ``benchmarks.json`` of ``benches/compare.py``, through
``benches/summary.py`` for the machine and the goals' verdicts; ``benches/results/profile.json``
for the instruction counts; ``benches/results/animation.md`` of ``benches/animation_speed.py``).

    python docs/blocks.py           # rewrite every block with the current output
    python docs/blocks.py --check   # list the stale blocks (exit 1), write nothing

``tests/test_readme.py`` fails when a block is stale or has no generator.
"""

from __future__ import annotations

import argparse
import functools
import pathlib
import re
import sys
from typing import Callable, Dict, List, Tuple

ROOT = pathlib.Path(__file__).resolve().parents[1]
MARK = re.compile(r"<!-- ([a-z0-9-]+):start -->\n(.*?)<!-- \1:end -->", re.S)


def doc_files(root: pathlib.Path = ROOT) -> List[pathlib.Path]:
    """README.md, BENCHMARKS.md, docs/*.md and docs/api/*.md (not the spec, which is input)."""
    return [root / "README.md", root / "BENCHMARKS.md", *sorted((root / "docs").glob("*.md")),
            *sorted((root / "docs" / "api").glob("*.md"))]


def blocks_in(text: str) -> List[Tuple[str, str]]:
    """``(name, content)`` of every block of ``text``, in order."""
    return [(m.group(1), m.group(2)) for m in MARK.finditer(text)]


@functools.lru_cache(maxsize=None)
def _reproduction() -> Dict[str, str]:
    import offsetquad  # noqa: F401  (the module, not the function oq.reproduce)

    r = sys.modules["offsetquad.reproduce"]
    return r.doc_blocks(r.reproduction_rows(r.FULL), r.FULL)


@functools.lru_cache(maxsize=None)
def _waypoint() -> Dict[str, str]:
    from offsetquad import waypoint

    return waypoint.markdown(waypoint.run())


def _table(path: pathlib.Path, header: str) -> str:
    """The Markdown table of ``path`` whose first line starts with ``header``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if line.startswith(header):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            return "\n".join(lines[i:j]) + "\n"
    raise ValueError(f"{path}: no table starting with {header!r}")


def _bench(file: str, header: str) -> Callable[[pathlib.Path], str]:
    return lambda root: _table(root / "benches" / "results" / file, header)


def _first_line(file: str) -> Callable[[pathlib.Path], str]:
    return lambda root: (root / "benches" / "results" / file).read_text(encoding="utf-8").splitlines()[0] + "\n"


def _stability_table() -> str:
    from offsetquad.linear import stability_markdown, stability_rows

    return stability_markdown(stability_rows())


def _gain_study(root: pathlib.Path) -> str:
    """The gain study's table from its stored result (docs/stability/gain_study.json of
    docs/stability/gain_study.py; tests/test_linear.py recomputes its best point)."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("gain_study", root / "docs" / "stability" / "gain_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)  # type: ignore[union-attr]
    return study.markdown(json.loads((root / "docs" / "stability" / "gain_study.json").read_text(encoding="utf-8")))


def python_snippets(text: str) -> List[str]:
    """The ```python code blocks of ``text``, in order."""
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


def _quick_start_output(root: pathlib.Path) -> str:
    """What the README's quick start prints, run as printed (from ``root``, in a fresh
    namespace, warnings not shown: they go to stderr)."""
    import contextlib
    import io
    import os
    import warnings

    text = (root / "README.md").read_text(encoding="utf-8")
    code = python_snippets(text.split("## Quick start", 1)[1])[0]
    out, cwd = io.StringIO(), os.getcwd()
    try:
        os.chdir(root)
        with contextlib.redirect_stdout(out), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exec(compile(code, "README quick start", "exec"), {})
    finally:
        os.chdir(cwd)
    return "```text\n" + out.getvalue() + "```\n"


def _summary(root: pathlib.Path):
    """benches/summary.py of ``root``: BENCHMARKS.md's blocks computed from benchmarks.json
    (machine, issue 15's goals with their verdicts) and profile.json (instruction counts)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_summary", root / "benches" / "summary.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


_SUMMARY_BLOCKS = ("bench-machine", "bench-goals", "bench-goals-summary", "bench-udaan-agreement",
                   "bench-profile-run", "bench-profile")


#: name -> generator(root) -> the block's text.
GENERATORS: Dict[str, Callable[[pathlib.Path], str]] = {
    **{name: (lambda root, name=name: _reproduction()[name])
       for name in ("reproduction-paper", "reproduction-exact", "reproduction-comparison",
                    "reproduction-fig5", "chatter-table", "reproduction-dt", "reproduction-hybrid",
                    "reproduction-paper-prose", "reproduction-exact-prose", "reproduction-hybrid-prose")},
    **{name: (lambda root, name=name: _waypoint()[name]) for name in ("waypoint-delivery", "waypoint-dt")},
    "bench-side-by-side": _bench("benchmarks.md", "| workload |"),
    "bench-batch": _bench("benchmarks.md", "| per system-step |"),
    "bench-targets": _bench("benchmarks.md", "| Python-side target |"),
    "bench-criterion": _bench("benchmarks.md", "| criterion bench |"),
    **{name: (lambda root, name=name: _summary(root).GENERATORS[name](root)) for name in _SUMMARY_BLOCKS},
    "bench-animation-run": _first_line("animation.md"),
    "bench-animation": _bench("animation.md", "| animation |"),
    "stability-table": lambda root: _stability_table(),
    "quick-start-output": _quick_start_output,
    "gain-study": lambda root: _gain_study(root),
}


#: Blocks generated and checked by a Rust test (too slow to recompute here): name -> the test.
#: ``cargo test --release`` fails when such a block is not the current output.
CHECKED_BY_CARGO: Dict[str, str] = {
    "finite-table": "rust/src/exact/finite/tests.rs::the_readme_table_is_the_current_output",
}


def stale(root: pathlib.Path = ROOT) -> List[str]:
    """One message per block that is not its generator's current output (or has none)."""
    out = []
    for path in doc_files(root):
        for name, content in blocks_in(path.read_text(encoding="utf-8")):
            if name in CHECKED_BY_CARGO:
                continue
            if name not in GENERATORS:
                out.append(f"{path.relative_to(root)}: block {name!r} has no generator in docs/blocks.py")
            elif content != GENERATORS[name](root):
                out.append(f"{path.relative_to(root)}: block {name!r} is stale (python docs/blocks.py)")
    return out


def write(root: pathlib.Path = ROOT) -> List[pathlib.Path]:
    """Rewrites every block with its generator's output; returns the files changed."""
    changed = []
    for path in doc_files(root):
        text = path.read_text(encoding="utf-8")

        def fill(m: "re.Match[str]") -> str:
            name = m.group(1)
            if name in CHECKED_BY_CARGO:
                return m.group(0)
            if name not in GENERATORS:
                raise ValueError(f"{path}: block {name!r} has no generator")
            return f"<!-- {name}:start -->\n{GENERATORS[name](root)}<!-- {name}:end -->"

        new = MARK.sub(fill, text)
        if new != text:
            path.write_text(new, encoding="utf-8")
            changed.append(path)
    return changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Regenerate (or --check) the generated blocks of the docs.")
    ap.add_argument("--check", action="store_true", help="list stale blocks, write nothing")
    args = ap.parse_args(argv)
    if args.check:
        problems = stale()
        print("\n".join(problems) or "every block is current")
        return 1 if problems else 0
    for path in write():
        print(f"updated {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
