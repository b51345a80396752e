"""Issue 14, one source per fact: replaces every `///` block of the binding (rust/python/src)
that repeats a docstring of python/offsetquad/_core.pyi by `#[doc = pydoc!(Key)]` (the macro
rust/python/build.rs generates from the stub).

A block is converted when its text, as pyo3 makes it (`///` and one space dropped, lines
joined, then `inspect.cleandoc`), equals the stub's `ast.get_docstring` of a class, function,
method or property. The same text under several names (`Gains.__reduce__` and
`Trajectory.__reduce__`) is resolved by the Python class around the block (`impl PyGains`,
`value_class! { PyGains ...`, mapped by the `#[pyclass(name = ...)]` of the struct). Blocks
that match nothing are Rust-only docs and stay. Idempotent: converted blocks are no longer
`///`. Prints what it converted and what it could not resolve.

    python tools/convert_docs.py [FILE.rs ...]     (default: every rust/python/src/*.rs)
"""

from __future__ import annotations

import ast
import collections
import inspect
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
STUB = ROOT / "python" / "offsetquad" / "_core.pyi"
BINDING = ROOT / "rust" / "python" / "src"

_PYCLASS = re.compile(r'#\[pyclass\([^\]]*\bname\s*=\s*"(\w+)"')
_STRUCT = re.compile(r"^\s*pub(?:\([a-z]+\))?\s+struct\s+(\w+)")
_CONTEXT = re.compile(r"^\s*(?:impl(?:<[^>]*>)?\s+(\w+)\b|value_class!\s*\{?\s*(\w*))")
_DOC = re.compile(r"^(\s*)///(?!/)(.*)$")


def stub_docs() -> dict[str, list[str]]:
    """Cleaned docstring -> the qualified names that carry it."""
    by_text = collections.defaultdict(list)

    def walk(nodes, prefix=""):
        for n in nodes:
            if isinstance(n, (ast.FunctionDef, ast.ClassDef)):
                doc = ast.get_docstring(n)
                if doc is not None:
                    by_text[doc].append(prefix + n.name)
                if isinstance(n, ast.ClassDef):
                    walk(n.body, prefix + n.name + ".")

    walk(ast.parse(STUB.read_text(encoding="utf-8")).body)
    return by_text


def python_names(files) -> dict[str, str]:
    """Rust struct -> Python class name, from `#[pyclass(name = "X")]` before `struct Y`."""
    names, pending = {}, None
    for f in files:
        for line in f.read_text(encoding="utf-8").splitlines():
            m = _PYCLASS.search(line)
            if m:
                pending = m.group(1)
            m = _STRUCT.match(line)
            if m and pending:
                names[m.group(1)], pending = pending, None
    return names


def convert(path: pathlib.Path, by_text, names) -> tuple[int, list[str]]:
    """Rewrites `path`; returns (blocks converted, blocks left because ambiguous)."""
    lines = path.read_text(encoding="utf-8").split("\n")
    out, done, unresolved, context, i, opened = [], 0, [], None, 0, False
    while i < len(lines):
        m = _CONTEXT.match(lines[i])
        if m:
            context = names.get(m.group(1) or m.group(2), context)
            opened = m.group(1) is None and not m.group(2)  # `value_class! {`: the struct is next
        elif opened and lines[i].strip():
            context, opened = names.get(re.match(r"\s*(\w*)", lines[i]).group(1), context), False
        if not _DOC.match(lines[i]):
            out.append(lines[i])
            i += 1
            continue
        j = i
        while j < len(lines) and _DOC.match(lines[j]):
            j += 1
        block = [_DOC.match(x).group(2) for x in lines[i:j]]
        text = inspect.cleandoc("\n".join(x[1:] if x.startswith(" ") else x for x in block))
        keys = by_text.get(text, [])
        if len(keys) > 1:
            keys = [k for k in keys if k.rsplit(".", 1)[0] == context]
        if len(keys) == 1:
            out.append(f"{_DOC.match(lines[i]).group(1)}#[doc = pydoc!({keys[0]})]")
            done += 1
        else:
            if by_text.get(text):
                unresolved.append(f"{path.name}:{i + 1}: {by_text[text]} (class here: {context})")
            out.extend(lines[i:j])
        i = j
    if done:
        path.write_text("\n".join(out), encoding="utf-8")
    return done, unresolved


def main(argv) -> int:
    every = sorted(BINDING.glob("*.rs"))
    files = [pathlib.Path(a).resolve() for a in argv] or every
    by_text, names = stub_docs(), python_names(every)
    total, left = 0, []
    for f in files:
        n, u = convert(f, by_text, names)
        total += n
        left += u
        if n:
            print(f"{f.relative_to(ROOT)}: {n} docstrings -> pydoc!")
    print(f"converted {total} blocks; unresolved: {len(left)}")
    for u in left:
        print("  " + u)
    return 1 if left else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
