"""The docs' numbers are the code's output: the README's quick start, pasted as a whole, prints
what its comments say, and every generated block of README.md, BENCHMARKS.md and docs/*.md
(docs/blocks.py) is the current output of what produces it."""

from __future__ import annotations

import contextlib
import io
import pathlib
import re

README = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
NUMBER = re.compile(r"(\w+=)?([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)")


def _quick_start() -> str:
    return README.split("## Quick start", 1)[1].split("```python", 1)[1].split("```", 1)[0]


def _significant(text: str) -> int:
    mantissa = text.lower().split("e")[0].lstrip("+-").replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


def test_the_quick_start_prints_what_it_documents():
    """Each ``print(...)  # -> value`` line: every documented number equals the printed one
    rounded to the digits shown (``key=number`` is matched with the printed number of the
    same key, in order; the documented line may leave keys out)."""
    block = _quick_start()
    documented = [line.split("# ->", 1)[1].split(";", 1)[0] for line in block.splitlines()
                  if line.startswith("print(") and "# ->" in line]
    assert len(documented) >= 3
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README quick start", "exec"), {})
    printed = [line for line in out.getvalue().splitlines() if line.strip()]
    assert len(printed) == len(documented)
    for doc, got in zip(documented, printed):
        have = NUMBER.findall(got)
        i = 0
        for key, w in NUMBER.findall(doc):
            while i < len(have) and have[i][0] != key:
                i += 1
            assert i < len(have), f"documented {key}{w} not printed: {got}"
            h = have[i][1]
            i += 1
            digits = _significant(w)
            assert float(f"{float(h):.{digits}g}") == float(w), f"documented {key}{w}, printed {h} ({got})"


def _blocks_module():
    import importlib.util

    path = pathlib.Path(__file__).resolve().parents[1] / "docs" / "blocks.py"
    spec = importlib.util.spec_from_file_location("docs_blocks", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_generated_block_in_the_docs_is_the_current_output():
    """Every ``<!-- name:start -->…<!-- name:end -->`` block of README.md, BENCHMARKS.md and
    docs/*.md has a generator (docs/blocks.py) and holds exactly its current output: the
    reproduction tables (the runs of ``offsetquad reproduce``) and the benchmark tables (the
    stored output of the benchmark scripts). ``python docs/blocks.py`` regenerates them."""
    blocks = _blocks_module()
    found = [(p.name, name) for p in blocks.doc_files() for name, _ in blocks.blocks_in(p.read_text(encoding="utf-8"))]
    names = {n for _, n in found}
    # The tables that come from outputs are all marked (a removed marker would hide them).
    assert {"chatter-table", "reproduction-paper", "reproduction-exact", "reproduction-comparison",
            "reproduction-fig5", "reproduction-dt", "reproduction-hybrid", "bench-side-by-side",
            "bench-batch", "bench-targets", "bench-criterion", "bench-animation"} <= names, names
    assert blocks.stale() == []


def test_a_stale_or_unknown_block_is_reported(tmp_path):
    blocks = _blocks_module()
    (tmp_path / "docs").mkdir()
    (tmp_path / "benches" / "results").mkdir(parents=True)
    (tmp_path / "benches" / "results" / "benchmarks.md").write_text("x\n\n| workload | a |\n|---|---|\n| one | 1 |\n\nmore\n")
    (tmp_path / "BENCHMARKS.md").write_text("<!-- bench-side-by-side:start -->\n| workload | a |\n|---|---|\n"
                                            "| one | 2 |\n<!-- bench-side-by-side:end -->\n")
    (tmp_path / "README.md").write_text("<!-- nonsense:start -->\n1\n<!-- nonsense:end -->\n")
    problems = blocks.stale(tmp_path)
    assert problems == ["README.md: block 'nonsense' has no generator in docs/blocks.py",
                        "BENCHMARKS.md: block 'bench-side-by-side' is stale (python docs/blocks.py)"]
    (tmp_path / "README.md").write_text("")
    assert blocks.write(tmp_path) == [tmp_path / "BENCHMARKS.md"]
    assert blocks.stale(tmp_path) == []
    assert "| one | 1 |" in (tmp_path / "BENCHMARKS.md").read_text()
