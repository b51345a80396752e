"""The sweep spec: parsing a TOML file or dict into a checked :class:`Sweep` (its base
scenario, axes and plots), with ``FILE:LINE:`` errors."""

from __future__ import annotations

import copy
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from ..files import inside
from ..params import PARAM_KEYS
from ..scenario import (
    Scenario,
    ScenarioError,
    check_depth,
    key_lines,
    parse_toml,
    read_text,
)
from .common import (
    MAX_RUNS,
    OUTPUTS,
    TOP_INPUTS,
    PathLike,
    all_finite,
    finite_num,
    floats,
    is_num,
    short,
)
from .plots import PLOTS
from .resolve import PAPER_STATE, resolve

_TOP_SWEPT = ("duration", "dt", "cable")
_TABLES = ("params", "gains", "trajectory", "controller", "initial_state")
_NOT_SWEPT = {("trajectory", "type"), ("initial_state", "type"), ("initial_state", "mode"),
              ("gains", "preset")}
_OPS = ("set", "relative", "factor", "add")


class SpecError(ValueError):
    """A bad sweep description; the message starts with ``FILE:LINE:`` (when found) and
    names the table and key."""

    def __init__(self, message: str, key: str = "", source: str = "", line: Optional[int] = None):
        where = source + (f":{line}" if line else "")
        super().__init__(f"{where}: {message}" if where else message)
        self.key, self.source, self.line = key, source, line


class SpecTooLarge(SpecError, MemoryError):
    """A sweep that would expand to more than :data:`MAX_RUNS` runs."""


@dataclass(frozen=True)
class Axis:
    """One swept quantity: ``keys`` (paths into the scenario dict, with an optional vector
    index) set by ``op`` to each of ``values`` (grid) or to draws of ``dist`` =
    ("uniform", low, high) | ("normal", mean, std) (random)."""

    name: str
    keys: Tuple[Tuple[Tuple[str, ...], Optional[int]], ...]
    op: str = "set"
    values: Optional[Tuple[Any, ...]] = None
    dist: Optional[Tuple[str, float, float]] = None
    labels: Optional[Tuple[str, ...]] = None

    @property
    def random(self) -> bool:
        return self.dist is not None


@dataclass
class Sweep:
    """A parsed sweep: the base scenario (checked, as :meth:`Scenario.to_dict` gives it),
    the axes, the plots and where it came from."""

    name: str
    base: Dict[str, Any]
    axes: List[Axis]
    seed: int = 0
    samples: int = 1
    chunk_size: Optional[int] = None
    plots: List[Dict[str, Any]] = field(default_factory=list)
    source: str = ""
    text: str = ""


class SpecContext:
    def __init__(self, source: str, text: str):
        self.source, self.text = source, text
        self.lines = key_lines(text) if text else {}

    def error(self, message: str, table: str, key: Optional[str] = None, index: Optional[int] = None,
              kind: type = SpecError):
        if index is not None:       # an array of tables: [[axis]], [[plot]]
            label = f"[[{table}]] #{index + 1}"
            line = self.lines.get((table, index, key)) or self.lines.get((table, index))
        else:
            label = f"[{table}]"
            line = self.lines.get((table, key)) or self.lines.get((table,))
        what = f"{label} key {key!r}" if key else label
        return kind(f"{what}: {message}", key=f"{table}.{key}" if key else table,
                         source=self.source, line=line)


def _merge(base: Dict[str, Any], over: Mapping[str, Any]) -> Dict[str, Any]:
    """``over`` on ``base``: tables merge key by key, unless ``type`` changes (then the
    table is replaced); ``controller.model`` merges too."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) and \
                v.get("type", out[k].get("type")) == out[k].get("type"):
            merged = dict(out[k])
            for kk, vv in v.items():
                if isinstance(vv, Mapping) and isinstance(merged.get(kk), Mapping):
                    merged[kk] = {**merged[kk], **vv}
                else:
                    merged[kk] = copy.deepcopy(vv)
            out[k] = merged
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_spec(spec: Union[PathLike, Mapping[str, Any], Sweep]) -> Sweep:
    """Parses a sweep from a TOML file path or an already-loaded dict (see the module doc).
    Raises :class:`SpecError` (the scenario part: :class:`ScenarioError`, also a
    ValueError) naming the file, line and key of the first problem."""
    if isinstance(spec, Sweep):
        return spec
    if isinstance(spec, Mapping):
        data, ctx = copy.deepcopy(dict(spec)), SpecContext("<dict>", "")
    else:
        path = os.fspath(spec)
        try:
            text = read_text(path)
            data = parse_toml(text, path)
        except ScenarioError as exc:
            raise SpecError(exc.reason, source=path, line=exc.line) from None
        ctx = SpecContext(path, text)
    try:
        check_depth(data, None)
    except ScenarioError as exc:
        raise SpecError(exc.reason, source=ctx.source) from None
    head = data.pop("sweep", {})
    axes_raw, plots_raw = data.pop("axis", []), data.pop("plot", [])
    if not isinstance(head, Mapping):
        raise ctx.error("must be a table", "sweep")
    for table, raw in (("axis", axes_raw), ("plot", plots_raw)):
        if not isinstance(raw, list) or not all(isinstance(x, Mapping) for x in raw):
            raise ctx.error(f"must be an array of tables ([[{table}]]), got {type(raw).__name__}",
                            table)
    for k in head:
        if k not in ("name", "base", "seed", "samples", "chunk_size"):
            hint = (" (a scenario key: write it above [sweep], since TOML puts keys after a "
                    "header into that table)" if k in TOP_INPUTS + ("name", "description") else "")
            raise ctx.error("unknown key; expected name, base, seed, samples, chunk_size" + hint,
                            "sweep", k)
    for k, low, high in (("seed", 0, 2 ** 63 - 1), ("samples", 1, MAX_RUNS), ("chunk_size", 1, MAX_RUNS)):
        v = head.get(k)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or not low <= v <= high):
            big = isinstance(v, int) and not isinstance(v, bool) and v > high and k != "seed"
            raise ctx.error(f"expected an integer in [{low}, {high}], got {short(v)}"
                            + (" (a sweep has at most that many runs; split it)" if big else ""),
                            "sweep", k, kind=SpecTooLarge if big else SpecError)
    if "base" in head:
        ref = head["base"]
        if not isinstance(ref, str):
            raise ctx.error(f"expected a scenario path or built-in name, got {ref!r}", "sweep", "base")
        near = os.path.join(os.path.dirname(ctx.source), ref) if ctx.source != "<dict>" else ref
        try:
            base_sc = Scenario.load(near if os.path.exists(near) else ref)
        except (OSError, ScenarioError) as exc:
            raise ctx.error(f"cannot load the base scenario: {exc}", "sweep", "base") from None
        data = _merge(base_sc.to_dict(), data)
    src = None if ctx.source == "<dict>" else ctx.source
    base = Scenario.from_dict(data, source=src, lines=ctx.lines).to_dict()
    base.pop("description", None)
    scenario_name = base.pop("name", "scenario")
    axes = [_parse_axis(a, i, base, ctx) for i, a in enumerate(axes_raw)]
    if any(k[0][0] == "initial_state" for a in axes for k in a.keys) and \
            base["initial_state"]["type"] == "paper":
        base["initial_state"] = {**PAPER_STATE, "mode": base["initial_state"]["mode"]}
    names = [a.name for a in axes]
    for i, a in enumerate(axes):
        if names.index(a.name) != i:
            raise ctx.error(f"axis name {a.name!r} used twice", "axis", "name", i)
    size = 1
    for a in axes:
        size *= len(a.values) if a.values is not None else 1
    size *= head.get("samples", 1) if any(a.random for a in axes) else 1
    if size > MAX_RUNS:
        sizes = ", ".join(f"{a.name}: {len(a.values) if a.values else 'random'}" for a in axes)
        raise SpecTooLarge(f"[[axis]]: the sweep expands to {size} runs ({sizes}, samples "
                           f"{head.get('samples', 1)}); at most {MAX_RUNS} (split it)",
                           key="axis", source=ctx.source, line=ctx.lines.get(("axis",)) or ctx.lines.get(("axis", 0)))
    plots = [_parse_plot(p, i, ctx) for i, p in enumerate(plots_raw)]
    name = head.get("name") or (os.path.splitext(os.path.basename(ctx.source))[0]
                                if src else scenario_name)
    return Sweep(name=str(name), base=base, axes=axes, seed=head.get("seed", 0),
                 samples=head.get("samples", 1), chunk_size=head.get("chunk_size"),
                 plots=plots, source=ctx.source, text=ctx.text)


_KEY_RE = re.compile(r"^([A-Za-z_]+(?:\.[A-Za-z_]+)*)(?:\[(\d+)\])?$")


def _parse_key(k: Any, i: int, ctx: SpecContext) -> Tuple[Tuple[str, ...], Optional[int]]:
    m = _KEY_RE.match(k) if isinstance(k, str) else None
    if not m:
        raise ctx.error(f"expected 'table.key', 'table.key[i]' or a top-level key, got {k!r}",
                        "axis", "key", i)
    path = tuple(m.group(1).split("."))
    ok = (len(path) == 1 and path[0] in _TOP_SWEPT) or (
        len(path) == 2 and path[0] in _TABLES and path not in _NOT_SWEPT
        and path[1] != "model") or (
        len(path) == 3 and path[:2] == ("controller", "model") and path[2] in PARAM_KEYS)
    if not ok:
        raise ctx.error(f"{k!r} is not a sweepable scenario key (top-level {list(_TOP_SWEPT)}, "
                        f"a key of {list(_TABLES)}, or controller.model.<param>)", "axis", "key", i)
    return path, None if m.group(2) is None else int(m.group(2))


def _parse_axis(a: Mapping[str, Any], i: int, base: Dict[str, Any], ctx: SpecContext) -> Axis:
    allowed = ("name", "key", "op", "values", "linspace", "uniform", "normal", "labels")
    for k in a:
        if k not in allowed:
            raise ctx.error(f"unknown key; expected one of {list(allowed)}", "axis", k, i)
    name = a.get("name")
    if not isinstance(name, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name):
        raise ctx.error(f"expected an identifier such as 'offset_error', got {name!r}", "axis", "name", i)
    if name in OUTPUTS or name in TOP_INPUTS or name == "run_id":
        raise ctx.error(f"{name!r} is already a result column; choose another name", "axis", "name", i)
    raw = a.get("key")
    raw = [raw] if isinstance(raw, str) else raw
    if not raw or not isinstance(raw, list):
        raise ctx.error("expected a scenario key or a list of them", "axis", "key", i)
    keys = tuple(_parse_key(k, i, ctx) for k in raw)
    op = a.get("op", "set")
    if op not in _OPS:
        raise ctx.error(f"expected one of {list(_OPS)}, got {op!r}", "axis", "op", i)
    kinds = [k for k in ("values", "linspace", "uniform", "normal") if k in a]
    if len(kinds) != 1:
        raise ctx.error("give exactly one of values, linspace, uniform, normal", "axis",
                        kinds[1] if len(kinds) > 1 else "values", i)
    kind = kinds[0]
    values = dist = None
    if kind == "values":
        values = a["values"]
        if not isinstance(values, list) or not values:
            raise ctx.error(f"expected a non-empty list, got {short(values)}", "axis", "values", i)
        if not all_finite(values):
            raise ctx.error(f"numbers must be finite, of magnitude < 2**63, got {short(values)}",
                            "axis", "values", i)
        values = floats(values)
        if op != "set" and not all(is_num(v) for v in values):
            raise ctx.error(f"op {op!r} needs numbers, got {values!r}", "axis", "values", i)
    elif kind == "linspace":
        ls = a["linspace"]
        if not (isinstance(ls, list) and len(ls) == 3 and all(is_num(v) for v in ls)
                and isinstance(ls[2], int) and 1 <= ls[2] and all(finite_num(v) for v in ls[:2])):
            raise ctx.error(f"expected [start, stop, count] (finite numbers, an integer count >= 1), "
                            f"got {short(ls)}", "axis", "linspace", i)
        if ls[2] > MAX_RUNS:
            raise ctx.error(f"{short(ls[2])} values; a sweep has at most {MAX_RUNS} runs (split it)",
                            "axis", "linspace", i, kind=SpecTooLarge)
        values = [float(v) for v in np.linspace(ls[0], ls[1], ls[2])]
    else:
        d = a[kind]
        if not (isinstance(d, list) and len(d) == 2 and all(finite_num(v) for v in d)
                and (d[0] <= d[1] if kind == "uniform" else d[1] >= 0)):
            what = "low, high], low <= high" if kind == "uniform" else "mean, std], std >= 0"
            raise ctx.error(f"expected [{what} (finite numbers), got {short(d)}", "axis", kind, i)
        dist = (kind, float(d[0]), float(d[1]))
    labels = a.get("labels")
    if values is not None and any(isinstance(v, list) for v in values):
        if not (isinstance(labels, list) and len(labels) == len(values)
                and all(isinstance(x, str) for x in labels)):
            raise ctx.error("vector values need labels: a list of as many strings", "axis", "labels", i)
    elif labels is not None:
        raise ctx.error("labels are only for vector values", "axis", "labels", i)
    axis = Axis(name=name, keys=keys, op=op, values=None if values is None else tuple(values),
                dist=dist, labels=None if labels is None else tuple(labels))
    probes = axis.values if axis.values is not None else ((dist[1],) if dist else ())
    for v in probes:     # every grid value must resolve on the base scenario
        try:
            resolve(base, [(axis, v)])
        except (TypeError, ValueError, IndexError, KeyError) as exc:
            raise ctx.error(f"value {v!r}: {exc}", "axis", kind, i) from None
    return axis


#: The type each [[plot]] key must have (the arguments of the plot functions).
_PLOT_TYPES: Dict[str, Tuple[Tuple[type, ...], str]] = {
    **{k: ((str,), "a string") for k in ("x", "y", "hue", "metric", "by", "color", "title")},
    "threshold": ((int, float), "a number"), "bins": ((int,), "an integer >= 1"),
    "logy": ((bool,), "true or false"), "where": ((dict,), "a table {column = value(s)}"),
    "a": ((str, int, float), "a string or a number"), "b": ((str, int, float), "a string or a number"),
}


def _parse_plot(p: Mapping[str, Any], i: int, ctx: SpecContext) -> Dict[str, Any]:
    """A checked [[plot]] table: a known kind, a file name inside the figure folder, the
    plot function's arguments only, each of its type."""
    import inspect

    if p.get("kind") not in PLOTS:
        raise ctx.error(f"expected one of {sorted(PLOTS)}, got {short(p.get('kind'))}", "plot", "kind", i)
    try:
        inside(".", p.get("file"), "file")
    except (TypeError, ValueError) as exc:
        raise ctx.error(f"{exc} (such as 'error_vs_offset.png')", "plot", "file", i) from None
    sig = inspect.signature(PLOTS[p["kind"]]).parameters
    args = [k for k in sig if k not in ("data", "ax", "save")]
    for k, v in p.items():
        if k in ("kind", "file"):
            continue
        if k not in args:
            raise ctx.error(f"unknown key for kind {p['kind']!r}; expected kind, file, "
                            f"{', '.join(args)}", "plot", k, i)
        types, what = _PLOT_TYPES[k]
        ok = isinstance(v, types) and not (isinstance(v, bool) and bool not in types)
        if ok and k == "threshold":
            ok = finite_num(v)
        if ok and k == "bins":
            ok = 1 <= v <= 1000
        if not ok:
            raise ctx.error(f"expected {what}, got {short(v)}", "plot", k, i)
    for k in args:
        if sig[k].default is inspect.Parameter.empty and k not in p:
            raise ctx.error(f"kind {p['kind']!r} needs {k!r}", "plot", k, i)
    return dict(p)


