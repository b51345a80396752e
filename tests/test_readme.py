"""The docs' numbers are the code's output: every generated block of README.md, BENCHMARKS.md and
docs/*.md (docs/blocks.py, the quick start's printout included) is the current output of what
produces it, the prose outside those blocks types no result-like number, and every Python
snippet of the README runs as printed."""

from __future__ import annotations

import os
import pathlib
import re
import warnings

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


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
            "bench-batch", "bench-targets", "bench-criterion", "bench-animation", "finite-table",
            "quick-start-output", "reproduction-paper-prose", "reproduction-exact-prose",
            "reproduction-hybrid-prose", "bench-machine", "bench-goals", "bench-goals-summary",
            "bench-profile", "bench-profile-run"} <= names, names
    assert blocks.stale() == []
    # The blocks a Rust test checks instead name a test that exists and reads that block.
    for name, where in blocks.CHECKED_BY_CARGO.items():
        path, test = where.split("::")
        src = (blocks.ROOT / path).read_text(encoding="utf-8")
        assert f"fn {test}()" in src and f"<!-- {name}:start -->" in src, where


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


#: What a typed result tends to look like (docs/blocks.py's generated blocks are exempt): an
#: approximate value, a factor, a compute time (not a `dt = ...`), a share, a mantissa other than 1 (tolerances and
#: bounds are powers of ten), a decimal with three or more significant digits or with two
#: decimals after a non-zero integer part (4.00: a printed ratio), or a count of
#: passes / iterations / impacts / cycles. Inputs (dt, gains, frequencies, parameters) are mostly
#: one- or two-digit decimals and pass; the few that look like results are in ALLOWED.
RESULT_LIKE = re.compile(r"""
    (?:[~≈]\s?|\babout\s)\d[\d.,]*(?:e[-−+]?\d+)?
  | (?<![\w.])\d+(?:\.\d+)?(?:e[-−+]?\d+)?\s?[×x](?![\w\d(])
  | (?<![\w.])\d+(?:[ \u202f]\d{3})+\s?×
  | (?<![\w.])(?<!dt\ =\ )\d+(?:\.\d+)?\s?(?:ns|µs|us|ms)\b
  | (?<![\w.])\d+(?:\.\d+)?\s?%
  | (?<![\w.])(?:[2-9]|\d\.\d+)e[-−+]?\d+
  | (?<![\w.])\d*\.\d*[1-9]\d*[1-9]\d*(?![\d\w])
  | (?<![\w.])[1-9]\d*\.\d{2,}(?![\d\w])
  | (?<![\w.])\d+\s(?:passes|iterations|impacts|cycles|slack\sintervals|alternations)\b
""", re.X)

#: (file, text around the number): numbers that are inputs, settings, targets, quotes or
#: derived constants, not outputs. Each entry must still occur (a stale entry fails).
ALLOWED = [
    ("README.md", "m_L 0.087 kg"),                                  # Table II
    ("README.md", "Python ≥ 3.10"),                                 # pyproject's requires-python (an input)
    ("README.md", "exceed 5 % of the hover thrust"),                # the alternation threshold
    ("README.md", "1 % threshold instead of 5 %"),
    ("README.md", "(`e^{−40}` = 4e-18)"),                           # arithmetic
    ("README.md", "about 3 m in 8 s"),                              # the manoeuvre (input)
    ("README.md", "ratio ≈ 4"),                                     # issue 17's acceptance
    ("README.md", "paper ≥ 100× worse"),                            # issue 17's acceptance
    ("README.md", "0.2 s + 1/3 ms"),                                # the shift (input)
    ("README.md", "(within 5 %,"),                                  # a test's tolerance
    ("README.md", "sampled at about 2 ms"),                         # the sample time chosen
    ("README.md", "(4 × k,"),                                       # a matrix size
    ("README.md", "(0.05, 0.12), \"cable_length\""),                 # randomisation ranges
    ("README.md", '"inertia_scale": (0.8, 1.25)'),
    ("README.md", "30 ms lag"),                                     # the real vehicle (input)
    ("README.md", "seen 10 ms late"),
    ("README.md", "substeps of 1 ms"),
    ("README.md", "±30 %"),                                         # the sweep's axes
    ("README.md", "at most ~1.6e7 samples"),                        # 4 GiB / bytes per sample
    ("README.md", "every 20 ms"),                                   # the signal-check period
    ("README.md", "within ~0.1 s"),                                 # 4096 steps, 20 ms: a promise
    ("README.md", "(~8 min in three runs)"),                        # a campaign's log, not an output
    ("README.md", "steps of 0.6048 s"),                             # a week / 10⁶
    ("README.md", "and 20x more hypothesis"),                       # a setting
    ("README.md", "≤ 0.25 µs"),                                     # issue 5's targets
    ("README.md", "≤ 1 µs"),
    ("README.md", "≤ 2 µs"),
    ("README.md", "≥ 1.8×"),
    ("README.md", "in 4 passes"),                                   # control.md's claim
    ("README.md", "so 4 passes"),
    ("README.md", "agree to 3e-15"),                                # §7's claim, quoted
    ("reproduction.md", "exceed 5 % of the hover thrust"),
    ("BENCHMARKS.md", "dt = 0.25 ms"),                              # udaan's substep (input)
    ("BENCHMARKS.md", "dt = 1.25 ms"),                              # udaan's default (input)
    ("BENCHMARKS.md", "step (1 ms)"),                               # the bench's dt (input)
    ("BENCHMARKS.md", "40 s at 1 ms each"),
    ("BENCHMARKS.md", "1 ms control period"),
    ("BENCHMARKS.md", "their 95 % interval"),                       # criterion's setting
]

#: The docs the rule covers (besides docs/*.md). BENCHMARKS.md's numbers are all generated
#: blocks (benches/summary.py and the stored results of the benchmark scripts).
PROSE_FILES = ("README.md", "BENCHMARKS.md")


def _prose_lines(text: str):
    """``(line number, text)`` of the prose: generated blocks blanked, code blocks reduced to
    their comments (the code itself is input; a comment can state a result)."""
    blocks = _blocks_module()
    text = blocks.MARK.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    fence = False
    for i, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fence = not fence
            continue
        if fence:
            if "#" not in line:
                continue
            line = " " * line.index("#") + line[line.index("#"):]
        yield i, line


def typed_numbers(name: str, text: str, allowed=()):
    """``(hits, used)``: each result-like number outside generated blocks not covered by an
    allowed context of ``name``, and the allowed contexts that covered one."""
    contexts = [c for f, c in allowed if f == name]
    hits, used = [], set()
    for i, line in _prose_lines(text):
        spans = [(m.start(), m.end(), c) for c in contexts for m in re.finditer(re.escape(c), line)]
        for m in RESULT_LIKE.finditer(line):
            cover = [c for a, b, c in spans if a <= m.start() and m.end() <= b]
            if cover:
                used.add(cover[0])
            else:
                hits.append(f"{name}:{i}: {m.group(0)!r} in: {line.strip()[:120]}")
    return hits, used


def _covered_docs():
    blocks = _blocks_module()
    return [p for p in blocks.doc_files()
            if str(p.relative_to(blocks.ROOT)) in PROSE_FILES or p.relative_to(blocks.ROOT).parts[0] == "docs"]


def test_the_prose_types_no_result_numbers():
    """README.md, BENCHMARKS.md and docs/*.md: a number that comes from an output is in a
    generated block."""
    hits, used = [], set()
    for path in _covered_docs():
        h, u = typed_numbers(path.name, path.read_text(encoding="utf-8"), ALLOWED)
        hits += h
        used |= {(path.name, c) for c in u}
    assert hits == [], "typed result-like numbers (generate them in docs/blocks.py or remove):\n" + "\n".join(hits)
    assert [a for a in ALLOWED if a not in used] == [], "allowed contexts that no longer occur"


def test_the_number_check_catches_typed_results():
    """The examples issue 18 names are caught; inputs and generated blocks are not."""
    caught = ["15x at 0.3 Hz", "a residual 5× larger", "at hover (7e-7 m)", "1.5e-2 → 4.3e-5",
              "takes 7-14 ms", "10 000× closer", "divides it by 4.00", "is 1.26 N",
              "print(x)   # -> 1.75e-06", "7-10 passes here", "about 75 s", "51 % RK4"]
    for text in caught:
        body = f"```python\n{text}\n```\n" if text.startswith("print") else text + "\n"
        assert typed_numbers("README.md", body)[0], text
    fine = ("dt = 1 ms, kq = 16, eps = 0.1, f = 0.3 Hz, r = (0.05, 0.05, -0.05) m, eq. 7-11, "
            "bound 1e-6, Python ≥ 3.9\n<!-- x:start -->\n0.0320 m, 15×\n<!-- x:end -->\n"
            "```python\nres = oq.simulate(p, c, duration=40.0, dt=1.234e-3)\n```\n")
    assert typed_numbers("README.md", fine)[0] == []
    assert typed_numbers("README.md", "dt = 1.25 ms\n", [("README.md", "dt = 1.25 ms")]) == \
        ([], {"dt = 1.25 ms"})


def test_every_python_snippet_of_the_readme_runs_as_printed(tmp_path):
    """The README's ```python blocks, in order, in one namespace (as a reader pasting them into
    one session), from a scratch folder that has the repository's examples/: none raises."""
    blocks = _blocks_module()
    snippets = blocks.python_snippets(README)
    assert len(snippets) >= 8
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    cwd, ns = os.getcwd(), {}
    try:
        os.chdir(tmp_path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for i, code in enumerate(snippets):
                try:
                    exec(compile(code, f"README python block {i + 1}", "exec"), ns)
                except Exception as exc:
                    raise AssertionError(f"README python block {i + 1} fails:\n{code}") from exc
    finally:
        os.chdir(cwd)
