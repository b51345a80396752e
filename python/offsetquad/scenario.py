"""Scenario files: one TOML file describes a whole closed-loop run.

A scenario holds the plant parameters, the controller gains, the desired load trajectory,
the controller, the cable model, the initial state, the duration and the step::

    name = "paper circle, C_O, r1"
    duration = 40.0            # s
    dt = 0.001                 # s, RK4 step with the input held over it
    cable = "taut"             # "taut" (rigid rod) or "hybrid" (the cable may go slack)
    record_every = 1

    [params]                   # keywords of oq.Params; missing ones are Table II's
    offset = [0.05, 0.05, -0.05]

    [gains]                    # keywords of oq.Gains; preset = "default" or "exact" (C1)
    kq = 16.0

    [trajectory]               # type = "circle" | "hover" | "lissajous"
    type = "circle"
    radius = 3.0               # m
    frequency = 0.3            # Hz

    [controller]               # type = "offset" (C_O) | "zero_offset" (C_Z)
    type = "offset"
    variant = "paper"          # "paper" | "exact" (C_O only)

    [initial_state]            # type = "paper" | "hover" | "state"
    type = "paper"

:meth:`Scenario.from_toml` reads and checks such a file: an unknown key or a bad value
raises :class:`ScenarioError`, whose message starts with ``FILE:LINE: key:``.
:meth:`Scenario.to_toml` writes one back, :meth:`Scenario.run` runs it
(:func:`offsetquad.simulate`), and :meth:`Scenario.paper` / :meth:`Scenario.builtin` give
the paper's experiments (control.md §5) without any file. :func:`save_result` and
:func:`load_result` keep a result, its parameters and its scenario in one ``.npz``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import reprlib
import sys
import zipfile
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from .errors import OffsetQuadError
from .files import atomic_write
from .params import Params
from .sim import Event, SimResult, simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python < 3.11 only
    import tomli as tomllib

__all__ = ["Scenario", "ScenarioError", "ScenarioTypeError", "OFFSETS", "save_result", "load_result", "atomic_write"]

PathLike = Union[str, "os.PathLike[str]"]

#: The two offsets of the paper, m, body frame: Table II and Remark 7.
OFFSETS = {"r1": (0.05, 0.05, -0.05), "r2": (0.0, 0.0, -0.05)}

_BUILTIN_DIR = os.path.join(os.path.dirname(__file__), "scenarios")


class ScenarioError(OffsetQuadError, ValueError):
    """A scenario with an unknown key or a bad value.

    ``key`` is the dotted key (``"trajectory.radius"``), ``line`` its line in ``path``
    (1-based; None when not read from a file), and the message starts with
    ``path:line: key:``.
    """

    def __init__(self, message: str, key: str = "", path: Optional[str] = None,
                 line: Optional[int] = None) -> None:
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(f"{where}{key}: {message}" if key else f"{where}{message}")
        self.key, self.path, self.line, self.reason = key, path, line, message


class ScenarioTypeError(ScenarioError, TypeError):
    """A scenario value of the wrong type (``kx = true`` where a number is expected, a
    string where a list is): a :class:`ScenarioError` that is also a ``TypeError``."""


#: Largest scenario or sweep file read, bytes (the shipped ones are < 4 KB).
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of tables and lists in a scenario or sweep (the schema needs 4).
MAX_DEPTH = 16
#: Most RK4 steps and recorded samples of one run (what ``oq.simulate`` accepts).
MAX_STEPS, MAX_SAMPLES = 1e9, 1e8


# ---------------------------------------------------------------------------------------
# The schema: every table, its keys and their checks
# ---------------------------------------------------------------------------------------

#: Largest integer a number key accepts: past it a float would not hold it exactly.
_INT_MAX = 2 ** 63 - 1


def _show(v: Any) -> str:
    """A short repr for messages (a huge integer or a long list is not printed whole)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 64:
        return f"an integer of {v.bit_length()} bits"
    text = reprlib.repr(v) if not isinstance(v, int) else repr(v)
    return text


def _real(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"must be a number, got {type(v).__name__} {_show(v)}")
    if isinstance(v, int) and abs(v) > _INT_MAX:
        raise ValueError(f"must be a number of magnitude <= 2**63 - 1, got {_show(v)}")
    if not math.isfinite(v):
        raise ValueError(f"must be finite, got {v!r}")
    return float(v)


def _numbers(v: Any) -> Any:
    """A number or a (nested) list of numbers, checked as :func:`_real` does; the value is
    returned as given (the native constructor converts it)."""
    if isinstance(v, (list, tuple)):
        for x in v:
            _numbers(x)
        return v
    _real(v)
    return v


def _positive(v: Any) -> float:
    x = _real(v)
    if x <= 0:
        raise ValueError(f"must be > 0, got {v!r}")
    return x


def _vec3(v: Any) -> List[float]:
    if not isinstance(v, (list, tuple)):
        raise TypeError(f"must be a list of 3 numbers, got {type(v).__name__} {_show(v)}")
    if len(v) != 3:
        raise ValueError(f"must be a list of 3 numbers, got {_show(v)}")
    return [_real(x) for x in v]


def _choice(*options: str, aliases: Optional[Mapping[str, str]] = None) -> Callable[[Any], str]:
    aliases = dict(aliases or {})

    def check(v: Any) -> str:
        if not isinstance(v, str):
            raise TypeError(f"must be one of {', '.join(map(repr, options))}, got "
                            f"{type(v).__name__} {_show(v)}")
        v = aliases.get(v, v)
        if v not in options:
            raise ValueError(f"must be one of {', '.join(map(repr, options))}, got {_show(v)}")
        return v
    return check


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise TypeError(f"must be a string, got {type(v).__name__} {_show(v)}")
    return v


def _boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise TypeError(f"must be true or false, got {type(v).__name__} {_show(v)}")
    return v


def _count(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"must be an integer >= 1, got {type(v).__name__} {_show(v)}")
    if not 1 <= v <= _INT_MAX:
        raise ValueError(f"must be an integer in [1, 2**63 - 1], got {_show(v)}")
    return v


def _native(build: Callable[..., Any], key: str) -> Callable[[Any], Any]:
    """A check that hands one keyword to a native constructor, which validates it."""
    def check(v: Any) -> Any:
        _numbers(v)              # bool, str, ...: TypeError here, never a native cast
        try:
            build(**{key: v})
        except (TypeError, ValueError, OverflowError) as exc:
            kind = TypeError if isinstance(exc, TypeError) else ValueError
            raise kind(str(exc).replace(f"{key} ", "", 1)
                       if str(exc).startswith(f"{key} ") else str(exc)) from None
        return v
    return check


_PARAM_KEYS = ("quad_mass", "load_mass", "inertia", "cable_length", "offset", "gravity")
_GAIN_KEYS = ("kx", "kv", "kq", "kw", "kR", "kOmega", "eps")
_PARAMS_SCHEMA = {k: _native(_core.Params, k) for k in _PARAM_KEYS}
_GAINS_SCHEMA = {"preset": _choice("default", "exact"),
                 **{k: _native(_core.Gains, k) for k in _GAIN_KEYS}}

_TRAJECTORIES: Dict[str, Dict[str, Any]] = {
    # type -> {key: (check, default)}
    "circle": {"radius": (_native(_core.Circle, "radius"), 3.0),
               "frequency": (_native(_core.Circle, "frequency"), 0.3),
               "height": (_native(_core.Circle, "height"), 0.0)},
    "hover": {"point": (_vec3, [0.0, 0.0, 0.0])},
    "lissajous": {"center": (_vec3, [0.0, 0.0, 0.0]), "amplitude": (_vec3, [2.0, 1.0, 0.0]),
                  "frequency": (_vec3, [0.2, 0.4, 0.0]), "phase": (_vec3, [0.0, 0.0, 0.0])},
}
_CONTROLLERS = {"offset": ("variant", "hold_compensation", "model"),
                "zero_offset": ("hold_compensation", "model")}
_CONTROLLER_ALIASES = {"C_O": "offset", "C_Z": "zero_offset"}
_STATE_PARTS = {"taut": ("x_load", "v_load", "q", "omega", "R", "Omega"),
                "slack": ("x_load", "v_load", "x_quad", "v_quad", "R", "Omega")}
_STATE_DEFAULTS = {"x_load": [0.0, 0.0, 0.0], "v_load": [0.0, 0.0, 0.0], "q": [0.0, 0.0, -1.0],
                   "omega": [0.0, 0.0, 0.0], "x_quad": [0.0, 0.0, 1.0],
                   "v_quad": [0.0, 0.0, 0.0], "Omega": [0.0, 0.0, 0.0]}
_TOP = {"name": _string, "description": _string, "duration": _positive, "dt": _positive,
        "cable": _choice("taut", "hybrid"), "record_every": _count}
_TABLES = ("params", "gains", "trajectory", "controller", "initial_state")


class _Checker:
    """Validates a scenario dict, raising ScenarioError with the key and the file line."""

    def __init__(self, path: Optional[str], lines: Mapping[Tuple[str, ...], int]) -> None:
        self.path, self.lines = path, lines

    def fail(self, key: Tuple[str, ...], message: str, kind: type = ScenarioError) -> None:
        line = None
        for n in range(len(key), 0, -1):      # the key, else the nearest table it is in
            if key[:n] in self.lines:
                line = self.lines[key[:n]]
                break
        raise kind(message, ".".join(key), self.path, line)

    def check(self, key: Tuple[str, ...], fn: Callable[[Any], Any], v: Any) -> Any:
        try:
            return fn(v)
        except TypeError as exc:
            self.fail(key, str(exc), ScenarioTypeError)
        except (ValueError, OverflowError) as exc:
            self.fail(key, str(exc))

    def table(self, key: Tuple[str, ...], v: Any) -> Dict[str, Any]:
        if not isinstance(v, Mapping):
            self.fail(key, f"must be a table, got {type(v).__name__} {_show(v)}", ScenarioTypeError)
        return dict(v)

    def keys(self, key: Tuple[str, ...], d: Mapping[str, Any], allowed: Sequence[str]) -> None:
        for k in d:
            if k not in allowed:
                self.fail(key + (k,), f"unknown key; expected one of {', '.join(allowed)}")

    def section(self, key: Tuple[str, ...], d: Mapping[str, Any],
                schema: Mapping[str, Callable[[Any], Any]]) -> Dict[str, Any]:
        self.keys(key, d, list(schema))
        return {k: self.check(key + (k,), schema[k], v) for k, v in d.items()}

    def scenario(self, data: Mapping[str, Any]) -> Dict[str, Any]:
        self.keys((), data, list(_TOP) + list(_TABLES))
        out = {k: self.check((k,), _TOP[k], v) for k, v in data.items() if k in _TOP}
        duration, dt = out.get("duration", 40.0), out.get("dt", 1e-3)
        if dt > duration:
            self.fail(("dt",), f"must be <= duration ({duration} s), got {dt}")
        if duration / dt > MAX_STEPS:
            self.fail(("duration",), f"duration / dt = {duration / dt:.3g} steps; at most "
                      f"{MAX_STEPS:.0e} steps are run")
        if duration / dt / out.get("record_every", 1) > MAX_SAMPLES:
            self.fail(("record_every",), f"{duration / dt / out.get('record_every', 1):.3g} "
                      f"recorded samples; at most {MAX_SAMPLES:.0e} (raise record_every)")
        params = self.section(("params",), self.table(("params",), data.get("params", {})),
                              _PARAMS_SCHEMA)
        out["params"] = self.build(("params",), Params.from_dict, params)
        gains = self.section(("gains",), self.table(("gains",), data.get("gains", {})),
                             _GAINS_SCHEMA)
        base = _core.Gains.exact() if gains.pop("preset", "default") == "exact" else _core.Gains()
        out["gains"] = self.build(("gains",), lambda g: base.replace(**g), gains)
        out["trajectory"] = self.trajectory(self.table(("trajectory",), data.get("trajectory", {})))
        out["controller"] = self.controller(self.table(("controller",), data.get("controller", {})))
        out["initial_state"] = self.initial_state(
            self.table(("initial_state",), data.get("initial_state", {})), out["params"])
        return out

    def build(self, key: Tuple[str, ...], fn: Callable[[Any], Any], v: Any) -> Any:
        try:
            return fn(v)
        except (TypeError, ValueError, OverflowError) as exc:   # a combination no single key explains
            self.fail(key, str(exc), ScenarioTypeError if isinstance(exc, TypeError) else ScenarioError)

    def trajectory(self, d: Dict[str, Any]) -> Dict[str, Any]:
        kind = self.check(("trajectory", "type"), _choice(*_TRAJECTORIES), d.pop("type", "circle"))
        spec = _TRAJECTORIES[kind]
        self.keys(("trajectory",), d, ["type"] + list(spec))
        out: Dict[str, Any] = {"type": kind}
        for k, (check, default) in spec.items():
            out[k] = self.check(("trajectory", k), check, d.get(k, default))
        return out

    def controller(self, d: Dict[str, Any]) -> Dict[str, Any]:
        kind = self.check(("controller", "type"),
                          _choice(*_CONTROLLERS, aliases=_CONTROLLER_ALIASES),
                          d.pop("type", "offset"))
        self.keys(("controller",), d, ["type"] + list(_CONTROLLERS[kind]))
        out: Dict[str, Any] = {"type": kind}
        if kind == "offset":
            # "exact" passes through: a build without it refuses it when the run starts.
            out["variant"] = self.check(("controller", "variant"), _choice("paper", "exact"),
                                        d.get("variant", "paper"))
        if "hold_compensation" in d:
            out["hold_compensation"] = self.check(("controller", "hold_compensation"),
                                                  _boolean, d["hold_compensation"])
        if "model" in d:
            model = self.section(("controller", "model"),
                                 self.table(("controller", "model"), d["model"]), _PARAMS_SCHEMA)
            self.build(("controller", "model"), Params.from_dict, model)
            out["model"] = model
        return out

    def initial_state(self, d: Dict[str, Any], p: _core.Params) -> Dict[str, Any]:
        key = ("initial_state",)
        kind = self.check(key + ("type",), _choice("paper", "hover", "state"), d.pop("type", "paper"))
        mode = self.check(key + ("mode",), _choice("taut", "slack"), d.pop("mode", "taut"))
        out: Dict[str, Any] = {"type": kind, "mode": mode}
        if kind == "paper":
            self.keys(key, d, ["type", "mode"])
        elif kind == "hover":
            self.keys(key, d, ["type", "mode", "x_load", "yaw"])
            out["x_load"] = self.check(key + ("x_load",), _vec3, d.get("x_load", [0.0, 0.0, 0.0]))
            out["yaw"] = self.check(key + ("yaw",), _real, d.get("yaw", 0.0))
        else:
            parts = _STATE_PARTS[mode]
            self.keys(key, d, ["type", "mode", "values", "euler_deg"] + list(parts))
            if "values" in d:
                extra = [k for k in d if k != "values"]
                if extra:
                    self.fail(key + (extra[0],), "cannot be given together with 'values'")
                vals = d["values"]
                if not isinstance(vals, list) or len(vals) != 24:
                    self.fail(key + ("values",), f"must be a list of 24 numbers, got {_show(vals)}",
                              ScenarioError if isinstance(vals, list) else ScenarioTypeError)
                out["values"] = [self.check(key + ("values",), _real, v) for v in vals]
            else:
                if "R" in d and "euler_deg" in d:
                    self.fail(key + ("euler_deg",), "give either R or euler_deg, not both")
                for k in parts:
                    if k == "R":
                        if "euler_deg" in d:
                            out["euler_deg"] = self.check(key + ("euler_deg",), _vec3, d["euler_deg"])
                        else:
                            out["R"] = self.check(key + ("R",), _matrix3, d.get("R", np.eye(3).tolist()))
                    else:
                        out[k] = self.check(key + (k,), _vec3, d.get(k, _STATE_DEFAULTS[k]))
            if mode == "taut":
                try:
                    _initial_state(out, p)
                except (TypeError, ValueError) as exc:   # names the part: "q (state[6:9]) ..."
                    m = re.match(r"(\w+) \(state\[", str(exc))
                    part = m.group(1) if m and m.group(1) in out else ("values" if "values" in out else "")
                    self.fail(key + ((part,) if part else ()), str(exc))
        return out


def _matrix3(v: Any) -> List[List[float]]:
    if not isinstance(v, (list, tuple)):
        raise TypeError(f"must be 3 rows of 3 numbers (body to world), got {type(v).__name__} {_show(v)}")
    if len(v) != 3:
        raise ValueError(f"must be 3 rows of 3 numbers (body to world), got {_show(v)}")
    return [_vec3(row) for row in v]


def _euler_zyx(deg: Sequence[float]) -> np.ndarray:
    """R = R_z(yaw) R_y(pitch) R_x(roll) from [roll, pitch, yaw] in degrees (body to world)."""
    r, p, y = np.radians(deg)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _initial_state(spec: Mapping[str, Any], p: _core.Params) -> np.ndarray:
    from .state import STATE_TOL, state as pack

    kind, mode = spec["type"], spec.get("mode", "taut")
    if kind == "paper":
        s = _core.paper_initial_state()
    elif kind == "hover":
        s = _core.hover_state(p, spec["x_load"], spec["yaw"])
    elif "values" in spec:
        v = np.asarray(spec["values"], dtype=float)
        return _core.check_state(v, STATE_TOL) if mode == "taut" else v
    else:
        R = _euler_zyx(spec["euler_deg"]) if "euler_deg" in spec else np.asarray(spec["R"], float)
        if mode == "slack":
            return np.concatenate([np.asarray(spec[k], float).ravel() if k != "R" else R.ravel()
                                   for k in _STATE_PARTS["slack"]])
        return pack(spec["x_load"], spec["v_load"], spec["q"], spec["omega"], R, spec["Omega"])
    if mode == "slack":
        to_slack = getattr(_core, "to_slack", None)
        if to_slack is None:
            raise ValueError("mode = 'slack' with a paper/hover state needs oq.to_slack, "
                             "which this build does not have; give type = 'state' instead")
        s = to_slack(p, s)
    return s


# ---------------------------------------------------------------------------------------
# Reading TOML text safely (scenario and sweep files)
# ---------------------------------------------------------------------------------------

def read_text(path: str) -> str:
    """The text of a scenario or sweep file: refused (:class:`ScenarioError`, naming the
    file) when it is not a regular file, exceeds :data:`MAX_FILE_BYTES`, or is not UTF-8
    (with the line of the first bad byte). ``OSError`` when it cannot be opened."""
    if os.path.isdir(path):
        raise ScenarioError("is a directory, not a TOML file", path=path)
    with open(path, "rb") as fh:
        raw = fh.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"larger than {MAX_FILE_BYTES} bytes; not a scenario file", path=path)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ScenarioError(f"not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
                            f"{exc.start})", path=path, line=line) from None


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


# ---------------------------------------------------------------------------------------
# TOML: where each key is, and a small writer
# ---------------------------------------------------------------------------------------

_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_PART = r'(?:[A-Za-z0-9_-]+|"[^"]*"|\'[^\']*\')'          # a bare or quoted key part
_KEY = re.compile(rf"^\s*({_PART}(?:\s*\.\s*{_PART})*)\s*=")
# Unrolled (no repeated group), so a long string costs no regex backtracking memory.
_STRINGS = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|\'[^\']*\'')
_KEY_SCAN = 1024


def _split_key(k: str) -> Tuple[str, ...]:
    return tuple(part.strip("\"'") for part in re.findall(r'"[^"]*"|\'[^\']*\'|[A-Za-z0-9_-]+', k))


def key_lines(text: str) -> Dict[Tuple[str, ...], int]:
    """Maps each dotted key and table header of a TOML text to its (1-based) line.

    A plain scan (tables, ``key =`` lines, multi-line strings skipped), enough to point an
    error at the line a key is written on."""
    out: Dict[Tuple[str, ...], int] = {}
    table: Tuple[str, ...] = ()
    in_string: Optional[str] = None            # inside a multi-line string
    depth = 0                                  # open brackets of a multi-line array
    for n, line in enumerate(text.splitlines(), start=1):
        if in_string:
            if in_string in line:
                in_string = None
            continue
        head = line[:_KEY_SCAN]                # a key or header longer than this is no schema key
        if depth == 0:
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


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        text = repr(x)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)    # a JSON string is a TOML basic string
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def dumps_toml(data: Mapping[str, Any], _prefix: Tuple[str, ...] = ()) -> str:
    """Writes a dict of TOML values and nested tables (no arrays of tables)."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, Mapping)]
    for k, v in data.items():
        if isinstance(v, Mapping):
            name = _prefix + (k,)
            body = dumps_toml(v, name)
            lines.append(("\n" if lines else "") + f"[{'.'.join(map(_toml_key, name))}]")
            if body:
                lines.append(body)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# The scenario
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    """One closed-loop run: plant, gains, trajectory, controller, cable, initial state, time.

    ``trajectory``, ``controller`` and ``initial_state`` are the (checked) tables of the
    scenario file, e.g. ``{"type": "circle", "radius": 3.0, "frequency": 0.3, "height": 0.0}``;
    every field is checked on construction (:class:`ScenarioError`). Times in s.
    """

    params: _core.Params = field(default_factory=Params.paper)
    gains: _core.Gains = field(default_factory=_core.Gains)
    trajectory: Dict[str, Any] = field(default_factory=lambda: {"type": "circle"})
    controller: Dict[str, Any] = field(default_factory=lambda: {"type": "offset"})
    initial_state: Dict[str, Any] = field(default_factory=lambda: {"type": "paper"})
    duration: float = 40.0
    dt: float = 1e-3
    cable: str = "taut"
    record_every: int = 1
    name: str = "scenario"
    description: str = ""
    source: Optional[str] = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.params, _core.Params):
            raise ScenarioError(f"must be an oq.Params, got {self.params!r}", "params")
        if not isinstance(self.gains, _core.Gains):
            raise ScenarioError(f"must be an oq.Gains, got {self.gains!r}", "gains")
        checked = _Checker(self.source, {}).scenario(self._raw())
        for k in ("trajectory", "controller", "initial_state", "duration", "dt", "cable",
                  "record_every", "name", "description"):
            object.__setattr__(self, k, checked[k])

    def _raw(self) -> Dict[str, Any]:
        return {"name": self.name, "description": self.description,
                "duration": self.duration, "dt": self.dt, "cable": self.cable,
                "record_every": self.record_every, "params": self.params.to_dict(),
                "gains": self.gains.to_dict(), "trajectory": dict(self.trajectory),
                "controller": dict(self.controller), "initial_state": dict(self.initial_state)}

    # -- reading and writing ------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: Optional[str] = None,
                  _lines: Optional[Mapping[Tuple[str, ...], int]] = None) -> "Scenario":
        """Builds a scenario from a dict with the layout of the TOML file."""
        if not isinstance(data, Mapping):
            raise ScenarioTypeError(f"a scenario must be a table, got {type(data).__name__}",
                                    path=source)
        check_depth(data, source)
        c = _Checker(source, _lines or {}).scenario(data)
        return cls(source=source, **c)

    @classmethod
    def from_toml(cls, path: PathLike) -> "Scenario":
        """Reads a scenario file. Errors name the file, the line and the key."""
        path = os.fspath(path)
        return cls.from_toml_string(read_text(path), source=path)

    @classmethod
    def from_toml_string(cls, text: str, source: Optional[str] = "<string>") -> "Scenario":
        """Reads a scenario from TOML text; ``source`` names it in error messages."""
        return cls.from_dict(parse_toml(text, source), source=source, _lines=key_lines(text))

    def to_dict(self) -> Dict[str, Any]:
        """The scenario as plain values and nested dicts (the TOML layout)."""
        d = self._raw()
        if not d["description"]:
            del d["description"]
        return d

    def to_toml(self, path: Optional[PathLike] = None) -> str:
        """The scenario as TOML text; also written to ``path`` when given."""
        text = ("# offsetquad scenario (SI units; see offsetquad.scenario)\n"
                + dumps_toml(self.to_dict()) + "\n")
        if path is not None:
            atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
        return text

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)

    # -- the paper's experiments --------------------------------------------------------

    @classmethod
    def paper(cls, frequency: float = 0.3, controller: str = "offset",
              offset: Union[str, Sequence[float]] = "r1", variant: str = "paper",
              cable: str = "taut", duration: float = 40.0, dt: float = 1e-3) -> "Scenario":
        """An experiment of Section V (control.md §5): the circle of eq. 41 (A = 3 m) at
        ``frequency`` (Hz) from the paper's initial state, C_O (``"offset"``) or C_Z
        (``"zero_offset"``), offset ``"r1"`` (Table II), ``"r2"`` (Remark 7) or a vector (m,
        body). ``variant="exact"`` uses gains C1 (control.md §7)."""
        r = OFFSETS[offset] if isinstance(offset, str) and offset in OFFSETS else offset
        if isinstance(r, str):
            raise ScenarioError(f"must be 'r1', 'r2' or 3 numbers, got {offset!r}", "params.offset")
        kind = _CONTROLLER_ALIASES.get(controller, controller)
        ctrl: Dict[str, Any] = {"type": kind}
        if kind == "offset":
            ctrl["variant"] = variant
        label = {"offset": "C_O", "zero_offset": "C_Z"}.get(kind, kind)
        off = offset if isinstance(offset, str) else "r = " + str(list(r))
        return cls(params=Params.paper().replace(offset=tuple(r)),
                   gains=_core.Gains.exact() if variant == "exact" else _core.Gains(),
                   trajectory={"type": "circle", "radius": 3.0, "frequency": frequency,
                               "height": 0.0},
                   controller=ctrl, initial_state={"type": "paper"}, duration=duration, dt=dt,
                   cable=cable, name=f"paper circle f={frequency:g} Hz, {label}"
                   f"{' exact' if variant == 'exact' else ''}, {off}")

    @staticmethod
    def builtins() -> List[str]:
        """Names of the scenario files shipped with offsetquad (for :meth:`builtin`)."""
        return sorted(f[:-5] for f in os.listdir(_BUILTIN_DIR) if f.endswith(".toml"))

    @classmethod
    def builtin(cls, name: str) -> "Scenario":
        """A scenario file shipped with offsetquad, by name (see :meth:`builtins`)."""
        names = cls.builtins()
        if name not in names:
            raise ScenarioError(f"no built-in scenario {name!r}; expected one of {', '.join(names)}")
        return cls.from_toml(os.path.join(_BUILTIN_DIR, name + ".toml"))

    @classmethod
    def load(cls, spec: PathLike) -> "Scenario":
        """A scenario file path, or the name of a built-in scenario."""
        if os.path.exists(spec) or str(spec).endswith(".toml"):
            return cls.from_toml(spec)
        return cls.builtin(str(spec))

    # -- running ------------------------------------------------------------------------

    def build_trajectory(self) -> _core.Trajectory:
        """The desired load trajectory of the scenario."""
        t = dict(self.trajectory)
        kind = t.pop("type")
        if kind == "circle":
            return _core.Circle(**t)
        if kind == "hover":
            return _core.Hover(t["point"])
        return _core.Lissajous(**t)

    def build_controller(self, trajectory: Optional[Any] = None) -> _core.Controller:
        """A fresh controller of the scenario (on ``trajectory``, default its own)."""
        c = dict(self.controller)
        traj = self.build_trajectory() if trajectory is None else trajectory
        kwargs: Dict[str, Any] = {"gains": self.gains}
        if "hold_compensation" in c:
            kwargs["hold_compensation"] = c["hold_compensation"]
        if "model" in c:
            kwargs["model"] = self.params.replace(**c["model"])
        if c["type"] == "offset":
            return _core.OffsetController(self.params, traj, variant=c["variant"], **kwargs)
        return _core.ZeroOffsetController(self.params, traj, **kwargs)

    def build_initial_state(self) -> np.ndarray:
        """The initial state, (24,), in the layout of ``initial_state["mode"]``."""
        return _initial_state(self.initial_state, self.params)

    def run(self, **overrides: Any) -> SimResult:
        """Runs the scenario with :func:`offsetquad.simulate`; keyword arguments override
        ``duration``, ``dt``, ``record_every`` or ``cable`` for this run only."""
        bad = set(overrides) - {"duration", "dt", "record_every", "cable"}
        if bad:
            raise TypeError(f"run() got unexpected keyword argument(s) {sorted(bad)}; "
                            "expected duration, dt, record_every, cable")
        sc = self.replace(**overrides) if overrides else self
        return simulate(sc.params, sc.build_controller(), duration=sc.duration, dt=sc.dt,
                        initial_state=sc.build_initial_state(), cable=sc.cable,
                        initial_mode=sc.initial_state["mode"], record_every=sc.record_every)


# ---------------------------------------------------------------------------------------
# Results on disk
# ---------------------------------------------------------------------------------------

_RESULT_ARRAYS = ("t", "states", "thrust", "moment", "tension", "desired", "load_error", "mode")
#: Trailing shape of each result array (the leading axis is the number of samples).
_RESULT_SHAPES = {"t": (), "states": (24,), "thrust": (), "moment": (3,), "tension": (),
                  "desired": (3,), "load_error": (), "mode": ()}


def save_result(path: PathLike, result: SimResult, params: Optional[Params] = None,
                scenario: Optional[Scenario] = None) -> str:
    """Writes a result to ``path`` (``.npz``) with its parameters and scenario; returns the
    path. :func:`load_result` reads it back."""
    p = params if params is not None else (result.params if result.params is not None
                                           else (scenario.params if scenario else None))
    ev = np.array([[e.time, e.impulse] for e in result.events], dtype=float).reshape(-1, 2)
    kinds = np.array([e.kind for e in result.events], dtype="U5")
    extra = {"params_json": np.array(json.dumps(p.to_dict() if p is not None else None)),
             "scenario_toml": np.array(scenario.to_toml() if scenario is not None else ""),
             "final_error": np.array(result.final_error),
             "final_error_std": np.array(result.final_error_std),
             "event_values": ev, "event_kinds": kinds, "format": np.array("offsetquad-result-1")}
    arrays = {k: np.asarray(getattr(result, k)) for k in _RESULT_ARRAYS}
    for k, a in arrays.items():
        if a.dtype == object:
            raise TypeError(f"result.{k} has dtype object; a result holds numeric arrays only")
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"                   # what np.savez would do with a file name
    payload: Dict[str, Any] = {**arrays, **extra}
    atomic_write(path, lambda fh: np.savez_compressed(fh, **payload))
    return path


def load_result(path: PathLike) -> SimResult:
    """Reads a result written by :func:`save_result` (or ``offsetquad simulate``).

    The returned :class:`SimResult` has ``params`` set; its scenario, when saved, is in
    ``result.scenario`` (else None)."""
    name = os.fspath(path)

    def bad(why: str) -> ValueError:
        return ValueError(f"{name} is not a valid offsetquad result: {why}")

    try:
        z = np.load(name, allow_pickle=False)
    except ValueError as exc:            # pickled data (np.save of an object, a pickle file)
        raise bad(f"{exc}") from None
    except (OSError, EOFError, zipfile.BadZipFile) as exc:     # truncated or not a zip
        raise bad(f"cannot read it as .npz ({type(exc).__name__}: {exc})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise bad("it is a single .npy array, not an .npz archive")

    def get(k: str) -> np.ndarray:
        try:
            return z[k]
        except ValueError:               # an object array: refused, never unpickled
            raise bad(f"entry {k!r} holds Python objects (refused: no pickle)") from None
        except Exception as exc:         # a corrupt member
            raise bad(f"entry {k!r} cannot be read ({type(exc).__name__}: {exc})") from None

    def text(k: str) -> str:
        a = get(k)
        if a.dtype.kind != "U" or a.ndim != 0:
            raise bad(f"entry {k!r} must be a string, got dtype {a.dtype} shape {a.shape}")
        return str(a)

    with z:
        missing = [k for k in _RESULT_ARRAYS if k not in z.files]
        if missing:
            raise ValueError(f"{name} is not an offsetquad result: no {', '.join(missing)}")
        arrays = {k: get(k) for k in _RESULT_ARRAYS}
        n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
        for k, a in arrays.items():
            if a.dtype.kind not in ("f", "i", "u") or a.shape != (n,) + _RESULT_SHAPES[k]:
                raise bad(f"{k} must be numeric of shape {(n,) + _RESULT_SHAPES[k]}, "
                          f"got dtype {a.dtype} shape {a.shape}")
        if not np.isin(arrays["mode"], (0, 1)).all():
            raise bad("mode must hold 0 (taut) or 1 (slack)")
        for k in ("t", "states"):        # a run stops at its first non-finite state
            if not np.isfinite(arrays[k]).all():
                raise bad(f"{k} holds non-finite values (NaN or inf)")
        if n > 1 and not (np.diff(arrays["t"]) > 0).all():
            raise bad("t must increase")
        try:
            pj = json.loads(text("params_json")) if "params_json" in z.files else None
        except json.JSONDecodeError as exc:
            raise bad(f"params_json is not JSON ({exc})") from None
        if pj is not None and not isinstance(pj, dict):
            raise bad(f"params_json must be an object, got {type(pj).__name__}")
        toml_text = text("scenario_toml") if "scenario_toml" in z.files else ""
        events = []
        if "event_values" in z.files:
            ev, kinds = get("event_values"), get("event_kinds") if "event_kinds" in z.files else None
            if (kinds is None or ev.dtype.kind != "f" or ev.ndim != 2 or ev.shape[1] != 2
                    or kinds.dtype.kind != "U" or kinds.shape != (ev.shape[0],)
                    or not np.isin(kinds, ("slack", "taut")).all()):
                raise bad("event_values/event_kinds must be (k, 2) floats and k of 'slack'/'taut'")
            events = [Event(float(tv[0]), str(k), float(tv[1])) for tv, k in zip(ev, kinds)]
        def scalar(k: str) -> float:
            if k not in z.files:
                return float("nan")
            a = get(k)
            if a.dtype.kind != "f" or a.ndim != 0:
                raise bad(f"{k} must be a float scalar, got dtype {a.dtype} shape {a.shape}")
            return float(a)
        fe, fs = scalar("final_error"), scalar("final_error_std")
    p = Params.from_dict(pj) if pj else None
    res = SimResult(**arrays, events=events, final_error=fe, final_error_std=fs, params=p)
    res.scenario = Scenario.from_toml_string(toml_text, source=os.fspath(path)) if toml_text else None  # type: ignore[attr-defined]
    return res
