"""The README's numbers are the code's output: the quick start, pasted as a whole, prints what
its comments say, and the chatter table is what ``reproduce`` writes."""

from __future__ import annotations

import contextlib
import io
import pathlib
import re

from offsetquad.reproduce import chatter_markdown, chatter_rows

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


def test_the_chatter_table_is_the_current_output():
    start, end = "<!-- chatter-table:start -->\n", "<!-- chatter-table:end -->"
    table = README.split(start, 1)[1].split(end, 1)[0]
    assert table == chatter_markdown(chatter_rows()), "regenerate the README chatter table"
