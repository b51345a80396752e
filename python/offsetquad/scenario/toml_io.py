"""Reading TOML text safely (scenario and sweep files), where each key is written, and
writing TOML (``tomli_w``)."""

from __future__ import annotations

import os
import re
import sys
from typing import Any, Dict, Mapping, Optional, Tuple

import tomli_w

from .schema import ScenarioError, ScenarioTypeError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python < 3.11 only
    import tomli as tomllib

#: Largest scenario or sweep file read, bytes (the shipped ones are < 4 KB).
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of tables and lists in a scenario or sweep (the schema needs 4).
MAX_DEPTH = 16


def read_text(path: str) -> str:
    """The text of a scenario or sweep file: refused (:class:`ScenarioError`, naming the
    file) when it is not a regular file, exceeds :data:`MAX_FILE_BYTES`, or is not UTF-8
    (with the line of the first bad byte); a leading UTF-8 byte-order mark is dropped.
    ``OSError`` when it cannot be opened."""
    if os.path.isdir(path):
        raise ScenarioError("is a directory, not a TOML file", path=path)
    with open(path, "rb") as fh:
        raw = fh.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"larger than {MAX_FILE_BYTES} bytes; not a scenario file", path=path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ScenarioError(f"not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
                            f"{exc.start})", path=path, line=line) from None
    return text[1:] if text.startswith("\ufeff") else text      # a UTF-8 BOM (Windows editors)


def parse_toml(text: Any, source: Optional[str]) -> Dict[str, Any]:
    """``tomllib.loads`` with every failure a :class:`ScenarioError` naming ``source`` and
    the line: bad syntax, text over :data:`MAX_FILE_BYTES`, nesting past :data:`MAX_DEPTH`."""
    if not isinstance(text, str):
        raise ScenarioTypeError(f"TOML text must be a str, got {type(text).__name__}", path=source)
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(f"longer than {MAX_FILE_BYTES} characters; not a scenario",
                            path=source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(f"not valid TOML: {exc}", path=source,
                            line=int(m.group(1)) if m else None) from None
    except RecursionError:
        raise ScenarioError(f"nested too deeply (at most {MAX_DEPTH} levels)", path=source) from None
    check_depth(data, source)
    return data


def check_depth(data: Any, source: Optional[str]) -> None:
    """Refuses tables and lists nested deeper than :data:`MAX_DEPTH` (iteratively, so
    that the check itself cannot overflow the stack)."""
    stack = [(data, 0)]
    while stack:
        v, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"nested too deeply (at most {MAX_DEPTH} levels)", path=source)
        if isinstance(v, Mapping):
            stack.extend((x, depth + 1) for x in v.values())
        elif isinstance(v, (list, tuple)):
            stack.extend((x, depth + 1) for x in v)


_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_ARRAY_HEADER = re.compile(r"^\s*\[\[\s*([^\[\]]+?)\s*\]\]\s*(#.*)?$")
_PART = r'(?:[A-Za-z0-9_-]+|"[^"]*"|\'[^\']*\')'          # a bare or quoted key part
_KEY = re.compile(rf"^\s*({_PART}(?:\s*\.\s*{_PART})*)\s*=")
# Unrolled (no repeated group), so a long string costs no regex backtracking memory.
_STRINGS = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|\'[^\']*\'')
_KEY_SCAN = 1024


def _split_key(k: str) -> Tuple[str, ...]:
    return tuple(part.strip("\"'") for part in re.findall(r'"[^"]*"|\'[^\']*\'|[A-Za-z0-9_-]+', k))


def key_lines(text: str) -> Dict[Tuple[Any, ...], int]:
    """Maps each dotted key and table header of a TOML text to its (1-based) line.

    A plain scan (tables, ``key =`` lines, multi-line strings skipped), enough to point an
    error at the line a key is written on. The i-th (0-based) ``[[name]]`` of an array of
    tables is the table ``(name, i)``: its keys are ``(name, i, key)``."""
    out: Dict[Tuple[Any, ...], int] = {}
    table: Tuple[Any, ...] = ()
    arrays: Dict[Tuple[str, ...], int] = {}    # tables of each [[name]] so far
    in_string: Optional[str] = None            # inside a multi-line string
    depth = 0                                  # open brackets of a multi-line array
    for n, line in enumerate(text.splitlines(), start=1):
        if in_string:
            if in_string in line:
                in_string = None
            continue
        head = line[:_KEY_SCAN]                # a key or header longer than this is no schema key
        if depth == 0:
            m = _ARRAY_HEADER.match(head)
            if m:
                name = _split_key(m.group(1))
                arrays[name] = arrays.get(name, -1) + 1
                table = name + (arrays[name],)
                out.setdefault(table, n)
                continue
            m = _HEADER.match(head)
            if m:
                table = _split_key(m.group(1))
                out.setdefault(table, n)
                continue
            m = _KEY.match(head)
            if m:
                out.setdefault(table + _split_key(m.group(1)), n)
        for quote in ('"""', "'''"):
            if line.count(quote) % 2 == 1:
                in_string = quote
        code = _STRINGS.sub("", line).split("#", 1)[0]
        depth = max(0, depth + code.count("[") - code.count("]"))
    return out




def dumps_toml(data: Mapping[str, Any]) -> str:
    """TOML text of a dict of TOML values and nested tables (``tomli_w.dumps``)."""
    return tomli_w.dumps(data)
