"""Issue 14's rules for the binding (rust/python/src), checked: it only converts, so it stays
small against the core (rust/src), and no function in it is over 40 lines.

Counted honestly: every line (code, comments, blank) of the extension crate's Rust
(rust/python/src/*.rs and its build script rust/python/build.rs, which turns the stub's
docstrings into the binding's) against every line of rust/src/**/*.rs (tests included: they
are Rust the project maintains). A function's
length runs from its `fn` line to its closing brace, macros' bodies included."""

from __future__ import annotations

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
BINDING, CORE = ROOT / "rust" / "python" / "src", ROOT / "rust" / "src"
#: The extension crate's build script (counted with the binding).
BUILD_SCRIPT = ROOT / "rust" / "python" / "build.rs"

#: The goal of issue 14: the binding at most 15 % of all Rust lines.
GOAL = 0.15
#: The ratchet: the share after session 6 (14.99 % with the build script, which generates the
#: docstrings from the stub; 17.0 % after session 5, 20.8 % after session 4). At most GOAL;
#: lower it whenever the binding shrinks; never raise it: new binding code must be paid for by
#: moving logic to the core.
CEILING = 0.1499
#: The longest function allowed in the binding (lines).
MAX_FN_LINES = 40

_FN = re.compile(r"^\s*(pub(\([a-z]+\))?\s+)?(const\s+)?(unsafe\s+)?fn\s+(\w+)")


def _lines(folder: pathlib.Path) -> int:
    return sum(len(p.read_text().splitlines()) for p in sorted(folder.rglob("*.rs")))


def _code(line: str) -> str:
    """The line without string/char literals and its `//` comment (braces in them don't count)."""
    line = re.sub(r'"([^"\\]|\\.)*"', '""', line)
    line = re.sub(r"'([^'\\]|\\.)'", "''", line)
    return line.split("//")[0]


def functions(text: str):
    """(name, first line, length) of every function with a body in Rust source `text`."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = _FN.match(line)
        if not m:
            continue
        depth, opened = 0, False
        for j in range(i, len(lines)):
            code = _code(lines[j])
            if not opened and ";" in code and "{" not in code:
                break  # a declaration without a body (trait method)
            depth += code.count("{") - code.count("}")
            opened = opened or "{" in code
            if opened and depth <= 0:
                yield m.group(5), i + 1, j - i + 1
                break


def test_the_function_finder_measures_what_it_should():
    """The checker itself can fail: a 3-line function, one with braces in strings, a
    signature over several lines, a bodiless declaration."""
    src = 'fn a() {\n    x\n}\npub(crate) fn b(\n    y: u8,\n) -> u8 {\n    let s = "}{";\n    y\n}\nfn c();\n'
    assert list(functions(src)) == [("a", 1, 3), ("b", 4, 6)]


def test_no_binding_function_is_over_40_lines():
    long = [f"{p.name}:{line} {name} ({n} lines)" for p in [*sorted(BINDING.glob("*.rs")), BUILD_SCRIPT]
            for name, line, n in functions(p.read_text()) if n > MAX_FN_LINES]
    assert not long, f"binding functions over {MAX_FN_LINES} lines: {long}"


def test_the_binding_share_of_the_rust_lines_meets_the_goal_and_does_not_grow():
    binding, core = _lines(BINDING) + len(BUILD_SCRIPT.read_text().splitlines()), _lines(CORE)
    share = binding / (binding + core)
    assert CEILING <= GOAL, f"the ratchet {CEILING:.2%} must not be above the goal {GOAL:.0%}"
    assert share <= GOAL, (
        f"the binding is {binding} lines, {share:.1%} of {binding + core} Rust lines: over issue 14's goal "
        f"{GOAL:.0%}; move logic into the core instead of growing the binding")
    assert share <= CEILING, (
        f"the binding is {binding} lines, {share:.1%} of {binding + core} Rust lines: over the ratchet "
        f"{CEILING:.2%} (goal {GOAL:.0%}); move logic into the core instead of growing the binding")
