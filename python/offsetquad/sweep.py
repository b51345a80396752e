"""Robustness and parameter sweeps: thousands of closed-loop runs on a Dask cluster.

A sweep is a base scenario (:mod:`offsetquad.scenario`) plus axes. :func:`run` expands it
into runs, each with a stable id (a hash of its canonical scenario), cuts the runs not yet
in the output into chunks, sends one Dask task per chunk (each chunk steps its runs with the
Rust core: ``oq.simulate_many`` when the build has it, else ``oq.simulate`` in a loop) and
writes one Parquet file per finished chunk into the output directory, atomically. Running
the same sweep again computes only the missing runs. :func:`load` reads the results; the
``plot_*`` functions draw the robustness figures from them.

Spec format: a scenario file (same tables and keys, same checks) plus three more tables::

    [sweep]
    name = "fig5"          # label (progress bar, metadata); default the file name
    base = "paper_circle"  # optional: a scenario file (path relative to this file) or a
                           # built-in scenario name; this file's own tables override it
    seed = 1               # seeds the random axes
    samples = 1            # joint draws of all random axes (crossed with the grid)
    chunk_size = 16        # runs per Dask task (default: about 2 s of work per task)

    duration = 40.0        # ... then any scenario keys and tables: [params], [gains],
    [params]               # [trajectory], [controller] (with [controller.model]: what the
    offset = [0.05, 0.05, -0.05]   # controller believes), [initial_state]

    [[axis]]               # one per swept quantity
    name = "offset_error"  # the result column holding the axis value
    key = "controller.model.offset"   # a scenario key: table.key, table.key[i], a top-level
                           # key (duration, dt, cable), or a list of keys moved together
    op = "relative"        # set (default) | relative: base*(1+v) | factor: base*v | add: base+v
    values = [-0.3, 0.0, 0.3]   # a grid; or linspace = [start, stop, n];
                                # or uniform = [low, high] / normal = [mean, std] (random)
    labels = ["r1", "r2"]       # required when the values are vectors

    [[plot]]               # figures that ``offsetquad sweep`` draws into OUT/_plots/
    kind = "error_vs_parameter"   # | "controller_comparison" | "success_heatmap"
    file = "name.png"      # the other keys are the plot function's arguments

Mis-estimation: ``controller.model.X`` starts from the base ``[controller.model]`` value if
given, else from this run's plant value (after the ``params`` axes), so ``op = "relative"``
on ``controller.model.offset`` is "the controller believes r off by v". To keep the belief
at the nominal while the plant varies, write the nominal values in ``[controller.model]``.
Axes on ``initial_state`` keys turn a ``type = "paper"`` state into the equivalent
``type = "state"`` table (x_L = (-1, -1, 1), q = (-1, 0, 0), euler_deg = (30, 0, 0)); after
the axes, q is normalised and omega made perpendicular to q.

Grid axes form a Cartesian product (the first axis outermost); random axes are drawn
jointly ``samples`` times with ``numpy.random.default_rng((seed, crc32(name)))`` and the
same draws are used at every grid point (so C_O and C_Z meet the same perturbations).

Each record (one row per run): ``run_id``, the axis columns, every input of the canonical
scenario as ``table.key`` / ``table.key[i]`` (``controller.model.*`` is the full model the
controller believes), and ``status`` ("ok" | "diverged" | "error"), ``message``,
``diverged``, ``diverged_time`` (s), ``final_error``, ``final_error_std``,
``final_error_max`` (mean, std, max of |x_L - x_L^d| over the last 5 s, m; NaN unless ok),
``max_error`` (m), ``min_tension`` (N), ``thrust_min``, ``thrust_max`` (N), ``slack_time``
(s slack, hybrid cable), ``negative_tension_time`` (s taut with T < 0), ``slack_events``.
Runs the build refuses (e.g. ``cable = "hybrid"`` before it lands) are kept as ``status =
"error"`` with the refusal in ``message``: they are never silently run with another model.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
import sys
import time
import warnings
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

import offsetquad as oq

from .files import atomic_write, check_out_dir, inside, save_figure
from .scenario import Scenario, ScenarioError, check_depth, key_lines, parse_toml, read_text
from .sim import final_error as _final_error_stats

__all__ = ["Axis", "MAX_RUNS", "OUTPUTS", "Run", "SpecError", "SpecTooLarge", "Sweep",
           "SweepLocked", "SweepReport", "evaluate",
           "check_plots", "expand", "load", "load_spec", "plot_controller_comparison",
           "plot_error_vs_parameter", "plot_spec", "plot_success_heatmap", "run", "run_id",
           "run_serial"]

PathLike = Union[str, "os.PathLike[str]"]

_PARAM_KEYS = ("quad_mass", "load_mass", "inertia", "cable_length", "offset", "gravity")
_TOP_SWEPT = ("duration", "dt", "cable")
_TABLES = ("params", "gains", "trajectory", "controller", "initial_state")
_NOT_SWEPT = {("trajectory", "type"), ("initial_state", "type"), ("initial_state", "mode"),
              ("gains", "preset")}
_PAPER_STATE = {"type": "state", "x_load": [-1.0, -1.0, 1.0], "v_load": [0.0, 0.0, 0.0],
                "q": [-1.0, 0.0, 0.0], "omega": [0.0, 0.0, 0.0],
                "euler_deg": [30.0, 0.0, 0.0], "Omega": [0.0, 0.0, 0.0]}   # control.md §5
_OPS = ("set", "relative", "factor", "add")
#: Input columns outside tables (the scenario's top-level keys).
TOP_INPUTS = ("duration", "dt", "cable", "record_every")
OUTPUTS = ("status", "message", "diverged", "diverged_time", "final_error", "final_error_std",
           "final_error_max", "max_error", "min_tension", "thrust_min", "thrust_max",
           "slack_time", "negative_tension_time", "slack_events")
CONTROLLER_LABELS = {"offset": "C_O", "zero_offset": "C_Z"}
_FILE_RE = re.compile(r"^part-[0-9a-f]{16}\.parquet$")
#: Most runs one sweep expands to (about 2 KB of memory each while it runs); a bigger grid
#: is refused before any work. Split it into several sweeps.
MAX_RUNS = 200_000
_LOCK = ".offsetquad-sweep.lock"


# ---------------------------------------------------------------------------------------
# The spec
# ---------------------------------------------------------------------------------------

class SpecError(ValueError):
    """A bad sweep description; the message starts with ``FILE:LINE:`` (when found) and
    names the table and key."""

    def __init__(self, message: str, key: str = "", source: str = "", line: Optional[int] = None):
        where = source + (f":{line}" if line else "")
        super().__init__(f"{where}: {message}" if where else message)
        self.key, self.source, self.line = key, source, line


class SpecTooLarge(SpecError, MemoryError):
    """A sweep that would expand to more than :data:`MAX_RUNS` runs."""


class SweepLocked(RuntimeError):
    """Another sweep is writing into the same output directory."""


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


def _locate(text: str, table: str, index: int, key: Optional[str]) -> Optional[int]:
    """The 1-based line of ``key`` in the index-th ``[[table]]``, else of its header."""
    count, inside, header = -1, False, None
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if re.match(r"^\[", s):
            inside = bool(re.match(rf"^\[\[\s*{re.escape(table)}\s*\]\]", s))
            if inside:
                count += 1
                header = n if count == index else header
            continue
        if inside and count == index and key is not None:
            if re.match(rf'^["\']?{re.escape(key)}["\']?\s*=', s):
                return n
    return header


class _Ctx:
    def __init__(self, source: str, text: str):
        self.source, self.text = source, text
        self.lines = key_lines(text) if text else {}

    def error(self, message: str, table: str, key: Optional[str] = None, index: Optional[int] = None,
              kind: type = SpecError):
        if index is not None:       # an array of tables: [[axis]], [[plot]]
            label, line = f"[[{table}]] #{index + 1}", _locate(self.text, table, index, key)
        else:
            label = f"[{table}]"
            line = self.lines.get((table, key)) or self.lines.get((table,))
        what = f"{label} key {key!r}" if key else label
        return kind(f"{what}: {message}", key=f"{table}.{key}" if key else table,
                         source=self.source, line=line)


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _finite_num(x: Any) -> bool:
    """A number (not a bool) that is finite and converts to a float exactly enough."""
    if not _is_num(x):
        return False
    return abs(x) <= 2 ** 63 - 1 if isinstance(x, int) else math.isfinite(x)


def _all_finite(x: Any) -> bool:
    """Every number in ``x`` (a value or nested lists) is :func:`_finite_num`; other
    values (strings, bools) are left to the scenario schema."""
    if isinstance(x, list):
        return all(_all_finite(v) for v in x)
    return _finite_num(x) if _is_num(x) else True


def _short(v: Any) -> str:
    """A short repr for messages (never a huge integer in full)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 64:
        return f"an integer of {v.bit_length()} bits"
    if isinstance(v, list) and any(isinstance(x, int) and x.bit_length() > 64 for x in v
                                   if not isinstance(x, bool)):
        return "[" + ", ".join(_short(x) for x in v[:6]) + (", ...]" if len(v) > 6 else "]")
    import reprlib

    return reprlib.repr(v)


def _floats(x: Any) -> Any:
    """Numbers (and nested lists of them) as floats; other values unchanged."""
    if _is_num(x):
        return float(x)
    if isinstance(x, (list, tuple)):
        return [_floats(v) for v in x]
    return x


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
        data, ctx = copy.deepcopy(dict(spec)), _Ctx("<dict>", "")
    else:
        path = os.fspath(spec)
        try:
            text = read_text(path)
            data = parse_toml(text, path)
        except ScenarioError as exc:
            raise SpecError(exc.reason, source=path, line=exc.line) from None
        ctx = _Ctx(path, text)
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
            raise ctx.error(f"expected an integer in [{low}, {high}], got {_short(v)}"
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
    base = Scenario.from_dict(data, source=src, _lines=ctx.lines).to_dict()
    base.pop("description", None)
    scenario_name = base.pop("name", "scenario")
    axes = [_parse_axis(a, i, base, ctx) for i, a in enumerate(axes_raw)]
    if any(k[0][0] == "initial_state" for a in axes for k in a.keys) and \
            base["initial_state"]["type"] == "paper":
        base["initial_state"] = {**_PAPER_STATE, "mode": base["initial_state"]["mode"]}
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
                           key="axis", source=ctx.source, line=ctx.lines.get(("axis",)))
    plots = [_parse_plot(p, i, ctx) for i, p in enumerate(plots_raw)]
    name = head.get("name") or (os.path.splitext(os.path.basename(ctx.source))[0]
                                if src else scenario_name)
    return Sweep(name=str(name), base=base, axes=axes, seed=head.get("seed", 0),
                 samples=head.get("samples", 1), chunk_size=head.get("chunk_size"),
                 plots=plots, source=ctx.source, text=ctx.text)


_KEY_RE = re.compile(r"^([A-Za-z_]+(?:\.[A-Za-z_]+)*)(?:\[(\d+)\])?$")


def _parse_key(k: Any, i: int, ctx: _Ctx) -> Tuple[Tuple[str, ...], Optional[int]]:
    m = _KEY_RE.match(k) if isinstance(k, str) else None
    if not m:
        raise ctx.error(f"expected 'table.key', 'table.key[i]' or a top-level key, got {k!r}",
                        "axis", "key", i)
    path = tuple(m.group(1).split("."))
    ok = (len(path) == 1 and path[0] in _TOP_SWEPT) or (
        len(path) == 2 and path[0] in _TABLES and path not in _NOT_SWEPT
        and path[1] != "model") or (
        len(path) == 3 and path[:2] == ("controller", "model") and path[2] in _PARAM_KEYS)
    if not ok:
        raise ctx.error(f"{k!r} is not a sweepable scenario key (top-level {list(_TOP_SWEPT)}, "
                        f"a key of {list(_TABLES)}, or controller.model.<param>)", "axis", "key", i)
    return path, None if m.group(2) is None else int(m.group(2))


def _parse_axis(a: Mapping[str, Any], i: int, base: Dict[str, Any], ctx: _Ctx) -> Axis:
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
            raise ctx.error(f"expected a non-empty list, got {_short(values)}", "axis", "values", i)
        if not _all_finite(values):
            raise ctx.error(f"numbers must be finite, of magnitude < 2**63, got {_short(values)}",
                            "axis", "values", i)
        values = _floats(values)
        if op != "set" and not all(_is_num(v) for v in values):
            raise ctx.error(f"op {op!r} needs numbers, got {values!r}", "axis", "values", i)
    elif kind == "linspace":
        ls = a["linspace"]
        if not (isinstance(ls, list) and len(ls) == 3 and all(_is_num(v) for v in ls)
                and isinstance(ls[2], int) and 1 <= ls[2] and all(_finite_num(v) for v in ls[:2])):
            raise ctx.error(f"expected [start, stop, count] (finite numbers, an integer count >= 1), "
                            f"got {_short(ls)}", "axis", "linspace", i)
        if ls[2] > MAX_RUNS:
            raise ctx.error(f"{_short(ls[2])} values; a sweep has at most {MAX_RUNS} runs (split it)",
                            "axis", "linspace", i, kind=SpecTooLarge)
        values = [float(v) for v in np.linspace(ls[0], ls[1], ls[2])]
    else:
        d = a[kind]
        if not (isinstance(d, list) and len(d) == 2 and all(_finite_num(v) for v in d)
                and (d[0] <= d[1] if kind == "uniform" else d[1] >= 0)):
            what = "low, high], low <= high" if kind == "uniform" else "mean, std], std >= 0"
            raise ctx.error(f"expected [{what} (finite numbers), got {_short(d)}", "axis", kind, i)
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
            _resolve(base, [(axis, v)])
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


def _parse_plot(p: Mapping[str, Any], i: int, ctx: _Ctx) -> Dict[str, Any]:
    """A checked [[plot]] table: a known kind, a file name inside the figure folder, the
    plot function's arguments only, each of its type."""
    import inspect

    if p.get("kind") not in _PLOTS:
        raise ctx.error(f"expected one of {sorted(_PLOTS)}, got {_short(p.get('kind'))}", "plot", "kind", i)
    try:
        inside(".", p.get("file"), "file")
    except (TypeError, ValueError) as exc:
        raise ctx.error(f"{exc} (such as 'error_vs_offset.png')", "plot", "file", i) from None
    sig = inspect.signature(_PLOTS[p["kind"]]).parameters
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
            ok = _finite_num(v)
        if ok and k == "bins":
            ok = 1 <= v <= 1000
        if not ok:
            raise ctx.error(f"expected {what}, got {_short(v)}", "plot", k, i)
    for k in args:
        if sig[k].default is inspect.Parameter.empty and k not in p:
            raise ctx.error(f"kind {p['kind']!r} needs {k!r}", "plot", k, i)
    return dict(p)


# ---------------------------------------------------------------------------------------
# Expansion: runs with stable ids
# ---------------------------------------------------------------------------------------

def _apply(target: Dict[str, Any], key: str, idx: Optional[int], op: str, v: Any, start: Any) -> None:
    cur = start
    if idx is not None:
        if not isinstance(cur, list) or idx >= len(cur):
            raise IndexError(f"{key}[{idx}]: {key} is {cur!r}")
        cur = cur[idx]
    if op == "set":
        new = copy.deepcopy(v)
    else:
        arr = np.asarray(cur, dtype=float)
        new = {"relative": arr * (1.0 + v), "factor": arr * v, "add": arr + v}[op]
        new = new.tolist() if arr.ndim else float(new)
    if idx is None:
        target[key] = new
    else:
        target[key] = list(start)
        target[key][idx] = new


def _resolve(base: Mapping[str, Any], assigned: Sequence[Tuple[Axis, Any]]) -> Dict[str, Any]:
    """The canonical scenario of one run (checked by :class:`Scenario`): plain JSON data,
    floats where numbers, the full controller model."""
    if any(k[0][0] == "initial_state" for a, _ in assigned for k in a.keys) and \
            base["initial_state"]["type"] == "paper":
        base = {**base, "initial_state": {**_PAPER_STATE, "mode": base["initial_state"]["mode"]}}
    d = copy.deepcopy(dict(base))
    later = []
    for axis, v in assigned:
        for path, idx in axis.keys:
            if path[:2] == ("controller", "model"):
                later.append((path[2], idx, axis.op, v))
            elif len(path) == 1:
                _apply(d, path[0], idx, axis.op, v, d[path[0]])
            else:
                table = d[path[0]]
                if path[1] not in table and axis.op != "set":
                    raise KeyError(f"{'.'.join(path)} is not in the base scenario; op "
                                   f"{axis.op!r} needs a value to start from")
                _apply(table, path[1], idx, axis.op, v, table.get(path[1]))
    if d["controller"].get("type") in ("zero_offset", "C_Z"):
        d["controller"].pop("variant", None)   # C_Z has one design (a swept type may land here)
    model = dict(d["controller"].get("model", {}))
    for fld, idx, op, v in later:      # the belief starts from this run's plant
        _apply(model, fld, idx, op, v, model.get(fld, d["params"][fld]))
    d["controller"]["model"] = _floats(oq.Params.from_dict({**d["params"], **model}).to_dict())
    s = d["initial_state"]
    if s["type"] == "state" and s.get("mode", "taut") == "taut" and "q" in s and \
            any(p[0] == ("initial_state", k) for a, _ in assigned for p in a.keys for k in ("q", "omega")):
        q = np.asarray(s["q"], float)
        q = q / np.linalg.norm(q)
        w = np.asarray(s["omega"], float)
        s["q"], s["omega"] = q.tolist(), (w - w.dot(q) * q).tolist()
    canon = Scenario.from_dict(d).to_dict()
    canon.pop("name", None)
    canon.pop("description", None)
    return _floats_deep(canon)


def _floats_deep(d: Any) -> Any:
    if isinstance(d, Mapping):
        return {k: (v if k == "record_every" else _floats_deep(v)) for k, v in d.items()}
    return _floats(d)


def run_id(canonical: Mapping[str, Any]) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of a run's scenario."""
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Run:
    """One run: its ``id``, canonical ``scenario`` (what the id hashes) and axis values."""

    id: str
    scenario: Dict[str, Any]
    axes: Dict[str, Any]


def expand(spec: Union[PathLike, Mapping[str, Any], Sweep]) -> List[Run]:
    """Every run of the sweep, in order; runs with identical scenarios appear once."""
    sw = load_spec(spec)
    grid = [a for a in sw.axes if not a.random]
    rand = [a for a in sw.axes if a.random]
    draws = {}
    for a in rand:
        rng = np.random.default_rng((sw.seed, zlib.crc32(a.name.encode())))
        kind, x, y = a.dist
        draws[a.name] = (rng.uniform(x, y, sw.samples) if kind == "uniform"
                         else rng.normal(x, y, sw.samples)).tolist()
    runs: List[Run] = []
    seen = set()
    for point in _product([range(len(a.values)) for a in grid]):
        for k in range(sw.samples if rand else 1):
            assigned = [(a, a.values[j]) for a, j in zip(grid, point)]
            assigned += [(a, draws[a.name][k]) for a in rand]
            try:
                scenario = _resolve(sw.base, assigned)
            except (TypeError, ValueError, IndexError, KeyError) as exc:
                where = ", ".join(f"{a.name}={v!r}" for a, v in assigned)
                raise SpecError(f"run ({where}): {exc}", source=sw.source) from None
            rid = run_id(scenario)
            if rid in seen:
                continue
            seen.add(rid)
            labels = {a.name: (a.labels[j] if a.labels else a.values[j]) for a, j in zip(grid, point)}
            labels.update({a.name: draws[a.name][k] for a in rand})
            runs.append(Run(rid, scenario, labels))
    return runs


def _product(ranges: List[range]):
    if not ranges:
        yield ()
        return
    for i in ranges[0]:
        for rest in _product(ranges[1:]):
            yield (i,) + rest


# ---------------------------------------------------------------------------------------
# Evaluating runs (inside the Dask tasks)
# ---------------------------------------------------------------------------------------

def _metrics(sc: Mapping[str, Any], t, load_error, tension, thrust, mode, diverged: bool,
             diverged_time: float) -> Dict[str, Any]:
    t = np.asarray(t, float)
    keep = t < diverged_time if diverged else np.ones(len(t), bool)
    t, err = t[keep], np.asarray(load_error, float)[keep]
    tension, thrust = np.asarray(tension, float)[keep], np.asarray(thrust, float)[keep]
    mode = np.zeros(len(t), int) if mode is None else np.asarray(mode, int)[keep]
    h = sc["dt"] * sc["record_every"]
    nan = math.nan
    out = dict(status="diverged" if diverged else "ok",
               message=f"diverged at t = {diverged_time:.6g} s" if diverged else "",
               diverged=bool(diverged), diverged_time=float(diverged_time) if diverged else nan,
               final_error=nan, final_error_std=nan, final_error_max=nan,
               max_error=float(err.max()) if len(t) else nan,
               min_tension=float(tension.min()) if len(t) else nan,
               thrust_min=float(thrust.min()) if len(t) else nan,
               thrust_max=float(thrust.max()) if len(t) else nan,
               slack_time=float(np.sum(mode == 1) * h),
               negative_tension_time=float(np.sum((mode == 0) & (tension < 0)) * h),
               slack_events=int(np.sum(np.diff(mode) == 1)) if len(mode) > 1 else 0)
    if not diverged and len(t):
        out["final_error"], out["final_error_std"] = _final_error_stats(t, err)
        out["final_error_max"] = float(err[t >= t[-1] - 5.0 - 1e-9].max())
    return out


def _error(exc: BaseException) -> Dict[str, Any]:
    out = {k: math.nan for k in OUTPUTS}
    out.update(status="error", message=f"{type(exc).__name__}: {exc}", diverged=False,
               slack_events=0)
    return out


_REFUSED = (ValueError, TypeError, NotImplementedError)


def evaluate(scenario: Mapping[str, Any]) -> Dict[str, Any]:
    """The output record of one run (a canonical scenario dict), by ``Scenario.run``, that
    is ``oq.simulate``: the serial reference path."""
    try:
        res = Scenario.from_dict(scenario).run()
        diverged, t_div = False, math.nan
    except oq.DivergenceError as exc:
        res, diverged, t_div = exc.result, True, float(exc.time)
    except _REFUSED as exc:
        return _error(exc)
    return _metrics(scenario, res.t, res.load_error, res.tension, res.thrust,
                    getattr(res, "mode", None), diverged, t_div)


def _field(out: Any, name: str) -> Any:
    return out[name] if isinstance(out, Mapping) else getattr(out, name)


def _evaluate_batch(group: List[Mapping[str, Any]], threads: int) -> List[Dict[str, Any]]:
    """Output records of runs sharing duration, dt, cable, record_every and the initial
    mode, in one ``oq.simulate_many`` call (samples after a divergence are ignored)."""
    sc0 = group[0]
    built, records = [], [None] * len(group)
    for k, scenario in enumerate(group):
        try:
            sc = Scenario.from_dict(scenario)
            built.append((k, (sc.params, sc.build_controller(), sc.build_initial_state())))
        except _REFUSED as exc:
            records[k] = _error(exc)
    if not built:
        return records
    try:
        out = oq.simulate_many([b[0] for _, b in built], [b[1] for _, b in built],
                               np.stack([b[2] for _, b in built]), duration=sc0["duration"],
                               dt=sc0["dt"], cable=sc0["cable"], threads=threads,
                               record_every=sc0["record_every"])
    except _REFUSED as exc:
        for k, _ in built:
            records[k] = _error(exc)
        return records
    t = np.asarray(_field(out, "t"))
    has_mode = ("mode" in out) if isinstance(out, Mapping) else hasattr(out, "mode")
    mode = _field(out, "mode") if has_mode else None
    for j, (k, _) in enumerate(built):
        records[k] = _metrics(sc0, t[j] if t.ndim == 2 else t, _field(out, "load_error")[j],
                              _field(out, "tension")[j], _field(out, "thrust")[j],
                              None if mode is None else mode[j],
                              bool(_field(out, "diverged")[j]),
                              float(_field(out, "diverged_time")[j]))
    return records


def _run_chunk(runs: List[Tuple[str, Dict[str, Any]]], batch: str = "auto",
               threads: int = 1) -> List[Dict[str, Any]]:
    """The Dask task: output records (with ``run_id``) of a chunk of runs."""
    use_batch = batch == "always" or (batch == "auto" and hasattr(oq, "simulate_many"))
    groups: Dict[str, List[int]] = {}
    for k, (_, sc) in enumerate(runs):
        if use_batch and sc["initial_state"]["mode"] == "taut":   # simulate_many: taut starts
            key = json.dumps([sc[x] for x in TOP_INPUTS])
            groups.setdefault(key, []).append(k)
    by_index: Dict[int, Dict[str, Any]] = {}
    for idx in groups.values():
        for k, rec in zip(idx, _evaluate_batch([runs[k][1] for k in idx], threads)):
            by_index[k] = rec
    return [{"run_id": rid, **(by_index[k] if k in by_index else evaluate(sc))}
            for k, (rid, sc) in enumerate(runs)]


# ---------------------------------------------------------------------------------------
# Records and the Parquet dataset
# ---------------------------------------------------------------------------------------

def _flatten(d: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    """``{"params": {"offset": [a, b, c]}}`` -> ``{"params.offset[0]": a, ...}``; matrices
    are flattened row-major."""
    flat: Dict[str, Any] = {}
    for k, v in d.items():
        name = prefix + k
        if isinstance(v, Mapping):
            flat.update(_flatten(v, name + "."))
        elif isinstance(v, list):
            for i, x in enumerate(np.ravel(np.asarray(v, dtype=float)).tolist()):
                flat[f"{name}[{i}]"] = x
        else:
            flat[name] = v
    return flat


def _schema(sw: Sweep, runs: List[Run]):
    import pyarrow as pa

    def typ(values):
        vals = [v for v in values if v is not None]
        if all(isinstance(v, bool) for v in vals):
            return pa.bool_()
        if all(_is_num(v) for v in vals):
            return pa.int64() if vals and all(isinstance(v, int) for v in vals) else pa.float64()
        return pa.string()

    fields = [pa.field("run_id", pa.string())]
    for a in sw.axes:
        fields.append(pa.field(a.name, typ([r.axes[a.name] for r in runs])))
    flats = [_flatten(r.scenario) for r in runs]
    keys = list(flats[0]) if flats else []
    for f in flats:
        keys += [k for k in f if k not in keys]
    fields += [pa.field(k, typ([f.get(k) for f in flats])) for k in keys]
    out_types = dict(status=pa.string(), message=pa.string(), diverged=pa.bool_(),
                     slack_events=pa.int64())
    fields += [pa.field(k, out_types.get(k, pa.float64())) for k in OUTPUTS]
    meta = {"offsetquad.sweep": json.dumps({"name": sw.name, "axes": [a.name for a in sw.axes],
                                            "offsetquad_version": oq.__version__,
                                            "build": build_id()})}
    return pa.schema(fields, metadata=meta)


def _table(schema, runs: Mapping[str, Run], records: List[Dict[str, Any]]):
    import pyarrow as pa

    rows = []
    for rec in records:
        r = runs[rec["run_id"]]
        rows.append({"run_id": r.id, **r.axes, **_flatten(r.scenario),
                     **{k: rec[k] for k in OUTPUTS}})
    return pa.Table.from_pylist(rows, schema=schema)


def _parts(out: PathLike) -> List[str]:
    if not os.path.isdir(out):
        return []
    return sorted(os.path.join(out, f) for f in os.listdir(out) if _FILE_RE.match(f))


def _digest(table) -> str:
    """SHA-256 over every column's values (JSON, floats exact): what a part's footer
    records at write time and what :func:`_read_part` recomputes."""
    h = hashlib.sha256()
    for name in table.column_names:
        h.update(json.dumps([name, table.column(name).to_pylist()], default=str).encode())
    return h.hexdigest()


def _part_name(ids: Sequence[str]) -> str:
    return f"part-{hashlib.sha256(','.join(sorted(ids)).encode()).hexdigest()[:16]}.parquet"


def _read_part(path: str):
    """(table, None) for a sound part, (None, why) for a corrupt one: unreadable or
    truncated, a row count or checksum that differs from the one its footer recorded, or
    run ids that do not hash to its name. Parts of older versions carry no checksum: they
    are checked by reading them whole."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:   # noqa: BLE001 - pyarrow raises many kinds on a bad file
        return None, f"unreadable ({type(exc).__name__}: {str(exc)[:200]})"
    meta = table.schema.metadata or {}
    rows, digest = meta.get(b"offsetquad.rows"), meta.get(b"offsetquad.sha256")
    if "run_id" not in table.column_names:
        return None, "no run_id column"
    if rows is not None and int(rows) != table.num_rows:
        return None, f"{table.num_rows} rows, {int(rows)} written"
    if digest is not None and digest.decode() != _digest(table):
        return None, "checksum mismatch"
    if _part_name(table.column("run_id").to_pylist()) != os.path.basename(path):
        return None, "its run ids do not match its name"
    return table, None


def _sound_parts(out: str) -> Tuple[List[Any], List[str]]:
    """The tables of the sound parts of ``out``, and the corrupt ones, each moved aside to
    ``NAME.corrupt`` (kept for inspection; their runs are missing, so a resume recomputes
    them)."""
    tables, bad = [], []
    for path in _parts(out):
        table, why = _read_part(path)
        if table is None:
            os.replace(path, path + ".corrupt")
            bad.append(f"{os.path.basename(path)}: {why}")
        else:
            tables.append(table)
    return tables, bad


def _write_part(out: str, table) -> str:
    import pyarrow.parquet as pq

    path = os.path.join(out, _part_name(table.column("run_id").to_pylist()))
    meta = {**(table.schema.metadata or {}), b"offsetquad.rows": str(table.num_rows).encode(),
            b"offsetquad.sha256": _digest(table).encode()}
    table = table.replace_schema_metadata(meta)
    atomic_write(path, lambda fh: pq.write_table(table, fh))
    return path


def load(out: PathLike, pandas: bool = True):
    """The records of a sweep directory (every ``part-*.parquet``), sorted by ``run_id``:
    a pandas DataFrame (``pandas=False``: a pyarrow Table)."""
    import pyarrow as pa

    parts = _parts(out)
    if not parts:
        raise FileNotFoundError(f"out: no sweep results (part-*.parquet) in {os.fspath(out)!r}")
    tables = []
    for p in parts:
        t, why = _read_part(p)
        if t is None:
            raise ValueError(f"{p}: a corrupt sweep part ({why}); run the sweep again to "
                             "recompute its runs")
        tables.append(t)
    table = pa.concat_tables(tables, promote_options="default")
    seen: set = set()
    first = [i for i, r in enumerate(table.column("run_id").to_pylist())
             if not (r in seen or seen.add(r))]
    if len(first) < table.num_rows:     # the same run in two parts (written by hand): once
        table = table.take(pa.array(first, pa.int64()))
    table = table.sort_by("run_id")
    if not pandas:
        return table
    df = table.to_pandas()
    meta = (table.schema.metadata or {}).get(b"offsetquad.sweep")
    if meta:
        df.attrs.update(json.loads(meta))
    return df.reset_index(drop=True)


# ---------------------------------------------------------------------------------------
# Running on Dask
# ---------------------------------------------------------------------------------------

@dataclass
class SweepReport:
    """What :func:`run` did. ``runs`` in the sweep; ``skipped`` already in ``out``;
    ``computed`` this time; of those ``diverged`` and ``errors`` (refused by the build, with
    the first ``error_message``); ``failed_chunks`` lost after every retry (rerun to resume);
    ``interrupted`` when stopped early (``max_chunks`` or a callback); ``corrupt_parts`` the
    part files found corrupt (moved aside to ``*.corrupt``; their runs were recomputed)."""

    out: str
    runs: int = 0
    skipped: int = 0
    computed: int = 0
    chunks: int = 0
    chunks_written: int = 0
    diverged: int = 0
    errors: int = 0
    error_message: str = ""
    failed_chunks: List[str] = field(default_factory=list)
    corrupt_parts: List[str] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        return self.skipped + self.computed == self.runs

    def summary(self) -> str:
        s = (f"{self.runs} runs: {self.skipped} already done, {self.computed} computed "
             f"({self.diverged} diverged, {self.errors} refused) in {self.chunks_written} "
             f"chunk files, {self.wall_s:.1f} s -> {self.out}")
        if self.errors:
            s += f"\nrefused runs: {self.error_message}"
        if self.corrupt_parts:
            s += (f"\n{len(self.corrupt_parts)} corrupt part file(s) moved aside (*.corrupt), "
                  "their runs recomputed")
        if self.failed_chunks:
            s += f"\n{len(self.failed_chunks)} chunks failed after retries; run again to resume"
        elif self.interrupted:
            s += "\ninterrupted; run again to resume"
        return s


def _auto_chunk(runs: List[Run], slots: int) -> int:
    """About 2 s of work per task (3.75 µs per RK4 step), at least 4 tasks per slot."""
    if not runs:
        return 1
    steps = np.mean([r.scenario["duration"] / r.scenario["dt"] for r in runs])
    by_time = max(1, int(2.0 / (steps * 3.75e-6)))
    by_balance = max(1, math.ceil(len(runs) / (4 * max(slots, 1))))
    return int(min(by_time, by_balance, 256))


def _progress(total: int, initial: int, desc: str, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, initial=initial, desc=desc, unit="run", file=sys.stderr)


def _lock(out: str):
    """Holds ``out/.offsetquad-sweep.lock`` (``flock``, released when the process ends, so
    a killed sweep leaves no stale lock); :class:`SweepLocked` when another sweep holds it."""
    import fcntl

    fh = open(os.path.join(out, _LOCK), "a+")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        who = fh.read().strip() or "another process"
        fh.close()
        raise SweepLocked(f"another sweep ({who}) is writing into {out}; wait for it to "
                          "finish or give another --out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()} on {os.uname().nodename}, started {time.ctime()}")
    fh.flush()
    return fh


def run(spec: Union[PathLike, Mapping[str, Any], Sweep], client: Any = None,
        out: PathLike = "results.parquet", workers: Optional[int] = None,
        chunk_size: Optional[int] = None, progress: bool = True, retries: int = 3,
        batch: str = "auto", max_chunks: Optional[int] = None,
        callback: Optional[Callable[[SweepReport], Any]] = None) -> SweepReport:
    """Runs the sweep ``spec`` on Dask and writes its records into the directory ``out``.

    ``client`` is a ``distributed.Client``, a scheduler address (``"tcp://host:8786"``), or
    None for a fresh ``LocalCluster(n_workers=workers, processes=True,
    threads_per_worker=1)`` that is closed afterwards. Runs already in ``out`` are skipped
    (resume); the rest go in chunks of ``chunk_size`` runs (default: the spec's, else about
    2 s of work) as tasks with ``retries``; a chunk whose worker dies is rerun by the
    scheduler. Each finished chunk becomes one Parquet file, written atomically by this
    process (workers need no shared filesystem). ``batch`` = "auto" | "always" | "never"
    chooses ``oq.simulate_many`` inside the tasks. ``max_chunks`` stops after that many
    files; ``callback(report)`` is called after each file and stops the sweep by returning
    True. Returns a :class:`SweepReport`; runs refused by the build are recorded with
    ``status = "error"`` and counted in it.
    """
    if batch not in ("auto", "always", "never"):
        raise ValueError(f"batch must be 'auto', 'always' or 'never', got {batch!r}")
    if chunk_size is not None and (not isinstance(chunk_size, int) or chunk_size < 1):
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    start = time.perf_counter()
    sw = load_spec(spec)
    runs = expand(sw)
    out = check_out_dir(out, "out")
    os.makedirs(out, exist_ok=True)
    lock = _lock(out)
    try:
        for f in os.listdir(out):   # temp files of an interrupted writer: never visible, drop them
            if f.startswith(".part-") and ".tmp" in f:
                os.remove(os.path.join(out, f))
        tables, bad = _sound_parts(out)
        if bad:
            warnings.warn(f"{out}: {len(bad)} corrupt part(s) moved aside (*.corrupt) and their "
                          f"runs recomputed: {'; '.join(bad)}", stacklevel=3)
        done = {r for t in tables for r in t.column("run_id").to_pylist()}
        if done:
            _check_build(out)
        todo = [r for r in runs if r.id not in done]
        report = SweepReport(out=out, runs=len(runs), skipped=len(runs) - len(todo),
                             corrupt_parts=bad)
        meta = {"name": sw.name, "source": sw.source, "spec": sw.text, "runs": len(runs),
                "offsetquad_version": oq.__version__, "build": build_id()}
        atomic_write(os.path.join(out, "_sweep.json"),
                     lambda fh: fh.write(json.dumps(meta, indent=1).encode("utf-8")))
        if not todo:
            report.wall_s = time.perf_counter() - start
            return report

        from distributed import Client, LocalCluster, as_completed

        own_cluster = own_client = None
        if client is None:
            own_cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, processes=True,
                                       threads_per_worker=1, dashboard_address=None)
            client = own_client = Client(own_cluster)
        elif isinstance(client, str):
            client = own_client = Client(client)
        futures: List[Any] = []
        bar = None
        try:
            _check_workers(client)
            slots = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            size = chunk_size or sw.chunk_size or _auto_chunk(todo, slots)
            chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
            report.chunks = len(chunks)
            by_id = {r.id: r for r in todo}
            schema = _schema(sw, runs)
            for ch in chunks:
                key = "offsetquad-sweep-" + hashlib.sha256(",".join(r.id for r in ch).encode()).hexdigest()[:16]
                futures.append(client.submit(_run_chunk, [(r.id, r.scenario) for r in ch], batch, 1,
                                             key=key, retries=retries))
            bar = _progress(len(runs), report.skipped, sw.name, progress)
            for fut in as_completed(futures):
                try:
                    records = fut.result()
                except Exception as exc:  # lost after every retry: leave it for the resume
                    report.failed_chunks.append(f"{fut.key}: {type(exc).__name__}: {exc}")
                    continue
                finally:
                    fut.release()
                _write_part(out, _table(schema, by_id, records))
                report.chunks_written += 1
                report.computed += len(records)
                for rec in records:
                    report.diverged += rec["diverged"]
                    if rec["status"] == "error":
                        report.errors += 1
                        report.error_message = report.error_message or rec["message"]
                if bar is not None:
                    bar.update(len(records))
                stop = callback(report) if callback is not None else False
                if stop is True or (max_chunks is not None and report.chunks_written >= max_chunks):
                    report.interrupted = report.chunks_written < report.chunks
                    break
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                client.cancel(pending)
            if bar is not None:
                bar.close()
            if own_client is not None:
                own_client.close()
            if own_cluster is not None:
                own_cluster.close()
        report.wall_s = time.perf_counter() - start
        return report

    finally:
        lock.close()   # closing the file releases the lock

_BUILD: List[str] = []


def build_id() -> str:
    """Version and SHA-256 (12 hex digits) of the loaded Rust extension: run ids hash the
    inputs only, so this is what tells results of two builds apart."""
    if not _BUILD:
        with open(oq._core.__file__, "rb") as fh:
            _BUILD.append(f"{oq.__version__}+{hashlib.sha256(fh.read()).hexdigest()[:12]}")
    return _BUILD[0]


def _worker_version() -> str:
    from offsetquad import sweep as _sweep

    return _sweep.build_id()


def _check_workers(client) -> None:
    """Every worker must import offsetquad at this version; another build of the extension
    (another binary of the same version) is only warned about: it may give other bits."""
    import warnings

    try:
        builds = client.run(_worker_version)
    except Exception as exc:
        raise RuntimeError(f"the Dask workers cannot import offsetquad ({exc}); install it "
                           "(same version) where the workers run") from None
    mine = build_id()
    bad = {w: b for w, b in builds.items() if b.split("+")[0] != oq.__version__}
    if bad:
        raise RuntimeError(f"workers run other offsetquad versions than {oq.__version__}: {bad}")
    other = {w: b for w, b in builds.items() if b != mine}
    if other:
        warnings.warn(f"workers run other builds of offsetquad than this process ({mine}): "
                      f"{other}; results may differ in the last bits", stacklevel=3)


def _check_build(out: str) -> None:
    """Warns when ``out`` holds results of another build: resuming would mix them."""
    import warnings

    path = os.path.join(out, "_sweep.json")
    if os.path.exists(path):
        try:
            with open(path, encoding="utf-8") as fh:
                old = json.load(fh).get("build")
        except (OSError, ValueError, AttributeError):   # unreadable: rewritten below
            old = None
        if old and old != build_id():
            warnings.warn(f"{out} holds results of build {old}; this is {build_id()}: the "
                          "resumed runs come from another build (use a new --out to avoid "
                          "mixing)", stacklevel=3)


def run_serial(spec: Union[PathLike, Mapping[str, Any], Sweep], pandas: bool = True):
    """Every run of the sweep in this process with ``oq.simulate``, as :func:`load` returns
    them (the reference the Dask path must match bit for bit)."""
    sw = load_spec(spec)
    runs = expand(sw)
    records = [{"run_id": r.id, **evaluate(r.scenario)} for r in runs]
    table = _table(_schema(sw, runs), {r.id: r for r in runs}, records).sort_by("run_id")
    return table.to_pandas().reset_index(drop=True) if pandas else table


# ---------------------------------------------------------------------------------------
# Analysis: the robustness figures
# ---------------------------------------------------------------------------------------

def _data(data: Any):
    import pandas as pd

    if isinstance(data, pd.DataFrame):
        return data
    if isinstance(data, (str, os.PathLike)):
        return load(data)
    return data.to_pandas()


def _where(df, where: Optional[Mapping[str, Any]]):
    if not where:
        return df
    mask = np.ones(len(df), bool)
    for col, val in where.items():
        if col not in df.columns:
            raise ValueError(f"where: no column {col!r}; columns: {list(df.columns)}")
        vals = val if isinstance(val, (list, tuple)) else [val]
        hit = np.zeros(len(df), bool)
        for v in vals:
            hit |= (np.isclose(df[col].astype(float), float(v), rtol=1e-9, atol=1e-12)
                    if _is_num(v) else (df[col] == v).to_numpy())
        mask &= hit
    out = df[mask]
    if out.empty:
        raise ValueError(f"where: no run matches {dict(where)}")
    return out


def _axes(ax, figsize=(6.0, 4.0)):
    from . import plotting  # noqa: F401  (headless backend choice)
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=figsize)
    return ax.figure, ax


def _finish(fig, save: Optional[PathLike]):
    if save is not None:
        save_figure(fig, save, dpi=150, bbox_inches="tight")
    return fig


def _label(v: Any) -> str:
    return CONTROLLER_LABELS.get(v, str(v)) if isinstance(v, str) else f"{v:g}"


def _inputs(df) -> List[str]:
    """The columns that describe a run's scenario (not the axis labels, not outputs)."""
    return [c for c in df.columns if "." in c or c in TOP_INPUTS]


def plot_error_vs_parameter(data, x: str, y: str = "final_error", hue: str = "controller.type",
                            where: Optional[Mapping[str, Any]] = None, ax=None, logy: bool = True,
                            title: Optional[str] = None, save: Optional[PathLike] = None):
    """``y`` (default the final error, m) against the column ``x``, one line per value of
    ``hue``: the median over the other varying inputs with their min-max band; an x marks
    an x value where some run diverged or was refused. ``where`` = {column: value(s)}
    filters first (e.g. the other axes at their nominal values). Returns the Figure."""
    df = _where(_data(data), where)
    fig, ax = _axes(ax)
    for name, g in df.groupby(hue, sort=True, dropna=False) if hue else [("", df)]:
        xs, med, lo, hi, bad = [], [], [], [], []
        for xv, gx in g.groupby(x, sort=True):
            ok = gx[gx["status"] == "ok"][y].astype(float)
            if len(ok) < len(gx):
                bad.append(xv)
            if len(ok):
                xs.append(xv)
                med.append(ok.median())
                lo.append(ok.min())
                hi.append(ok.max())
        line, = ax.plot(xs, med, "o-", ms=4, label=_label(name) if hue else None)
        if np.any(np.asarray(hi) > np.asarray(lo)):
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        if bad:
            ax.plot(bad, [max(med or [1.0]) * 1.5] * len(bad), "x", color=line.get_color(), ms=8)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(x)
    ax.set_ylabel(y + (" [m]" if "error" in y else ""))
    ax.grid(True, which="both", alpha=0.3)
    if hue:
        ax.legend(title=hue)
    if title:
        ax.set_title(title)
    return _finish(fig, save)


def plot_controller_comparison(data, metric: str = "final_error", by: str = "controller.type",
                               a: Any = "offset", b: Any = "zero_offset", color: Optional[str] = None,
                               where: Optional[Mapping[str, Any]] = None, ax=None,
                               title: Optional[str] = None, save: Optional[PathLike] = None):
    """``metric`` of the runs with ``by == a`` (default C_O) against their twins with
    ``by == b`` (C_Z): the runs whose other inputs are equal (columns that only one side
    has, such as ``controller.variant``, are left out), log-log, with y = x; points above the
    line favour ``a``. ``color`` names a column to colour by. Runs that did not finish are
    drawn as x at the plot's edge. Returns the Figure."""
    df = _where(_data(data), where)
    A, B = df[df[by] == a], df[df[by] == b]
    inputs = [c for c in _inputs(df) if c != by and not (A[c].isna().all() or B[c].isna().all())]
    if A.empty or B.empty:
        raise ValueError(f"{by}: need runs with {a!r} and {b!r}, found {sorted(df[by].unique())}")
    keep = inputs + [metric, "status"] + ([color] if color and color not in inputs else [])
    m = A[keep].merge(B[inputs + [metric, "status"]], on=inputs, suffixes=("_a", "_b"),
                      validate="one_to_one")
    if m.empty:
        raise ValueError(f"no run of {a!r} has a twin of {b!r} (same inputs outside controller.*)")
    fig, ax = _axes(ax, (5.0, 5.0))
    va, vb = m[f"{metric}_a"].to_numpy(float), m[f"{metric}_b"].to_numpy(float)
    fin = np.isfinite(va) & np.isfinite(vb) & (m["status_a"] == "ok") & (m["status_b"] == "ok")
    pos = np.concatenate([va[fin & (va > 0)], vb[fin & (vb > 0)]])
    lo, hi = (pos.min() / 2, pos.max() * 2) if len(pos) else (1e-3, 1.0)
    kw = {}
    if color:
        kw = dict(c=m[color].astype(float)[fin], cmap="viridis")
    sc = ax.scatter(va[fin], vb[fin], s=14, **kw)
    if color:
        fig.colorbar(sc, ax=ax, label=color)
    if (~fin).any():
        ax.plot(np.where(np.isfinite(va[~fin]), va[~fin], hi), np.where(np.isfinite(vb[~fin]), vb[~fin], hi),
                "x", color="tab:red", label="did not finish")
        ax.legend()
    ax.plot([lo, hi], [lo, hi], "k--", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lo, hi * 1.2)
    ax.set_ylim(lo, hi * 1.2)
    ax.set_xlabel(f"{metric} of {_label(a)} [m]")
    ax.set_ylabel(f"{metric} of {_label(b)} [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or f"{_label(a)} vs {_label(b)}, {fin.sum()} paired runs")
    return _finish(fig, save)


def plot_success_heatmap(data, x: str, y: str, threshold: float = 0.1, metric: str = "final_error",
                         where: Optional[Mapping[str, Any]] = None, bins: int = 10, ax=None,
                         title: Optional[str] = None, save: Optional[PathLike] = None):
    """The success region over two columns: each cell's colour is the fraction of its runs
    that finished (``status == "ok"``) with ``metric < threshold`` (m), its label the median
    ``metric``. Columns with more than 25 distinct values (random axes) are cut into
    ``bins`` equal bins. Returns the Figure."""
    import pandas as pd

    df = _where(_data(data), where).copy()
    df["_ok"] = (df["status"] == "ok") & (df[metric].astype(float) < threshold)
    for c in (x, y):
        if c not in df.columns:
            raise ValueError(f"no column {c!r}; columns: {list(df.columns)}")
    cols = []
    for c in (x, y):
        if df[c].nunique() > 25:
            df["_" + c] = pd.cut(df[c].astype(float), bins).apply(lambda iv: round(iv.mid, 6))
            cols.append("_" + c)
        else:
            cols.append(c)
    groups = df.groupby([cols[1], cols[0]], observed=True)
    grid = groups["_ok"].mean().unstack()
    median = groups[metric].median().unstack().reindex_like(grid)
    fig, ax = _axes(ax, (6.4, 4.8))
    im = ax.imshow(grid.to_numpy(float), origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(grid.shape[1]), [f"{v:g}" if _is_num(v) else str(v) for v in grid.columns])
    ax.set_yticks(range(grid.shape[0]), [f"{v:g}" if _is_num(v) else str(v) for v in grid.index])
    for (i, j), v in np.ndenumerate(median.to_numpy(float)):   # the median metric per cell
        if np.isfinite(grid.iloc[i, j]):
            ax.text(j, i, f"{v:.2g}" if np.isfinite(v) else "—", ha="center", va="center",
                    fontsize=7)
    fig.colorbar(im, ax=ax, label=f"fraction with {metric} < {threshold:g} m")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    if title:
        ax.set_title(title)
    return _finish(fig, save)


_PLOTS = {"error_vs_parameter": plot_error_vs_parameter,
          "controller_comparison": plot_controller_comparison,
          "success_heatmap": plot_success_heatmap}


def check_plots(spec: Union[PathLike, Mapping[str, Any], Sweep],
                runs: Optional[List[Run]] = None) -> None:
    """Checks, before any run, that every column a ``[[plot]]`` names (``x``, ``y``,
    ``hue``, ``metric``, ``by``, ``color``, the keys of ``where``) will be in the results;
    :class:`SpecError` naming the plot and the key otherwise."""
    sw = load_spec(spec)
    runs = expand(sw) if runs is None else runs
    columns = set(_schema(sw, runs).names)
    ctx = _Ctx(sw.source, sw.text)
    for i, p in enumerate(sw.plots):
        for k in ("x", "y", "hue", "metric", "by", "color"):
            v = p.get(k)
            if isinstance(v, str) and v and v not in columns:
                raise ctx.error(f"no result column {v!r}; columns: {', '.join(sorted(columns))}",
                                "plot", k, i)
        for col in p.get("where", {}):
            if col not in columns:
                raise ctx.error(f"where: no result column {col!r}", "plot", "where", i)


def plot_spec(spec: Union[PathLike, Mapping[str, Any], Sweep], out: PathLike,
              fig_dir: Optional[PathLike] = None) -> List[str]:
    """Draws the spec's ``[[plot]]`` figures from the results in ``out`` into ``fig_dir``
    (default ``out/_plots``); returns the paths written."""
    import matplotlib.pyplot as plt

    sw = load_spec(spec)
    fig_dir = os.fspath(fig_dir or os.path.join(out, "_plots"))
    os.makedirs(fig_dir, exist_ok=True)
    df = load(out)
    paths = []
    for p in sw.plots:
        kw = {k: v for k, v in p.items() if k not in ("kind", "file")}
        path = inside(fig_dir, p["file"], "[[plot]] file")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fig = _PLOTS[p["kind"]](df, save=path, **kw)
        plt.close(fig)
        paths.append(path)
    return paths
