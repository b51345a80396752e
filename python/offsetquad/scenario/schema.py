"""The scenario schema: every table, its keys and their checks, and the errors that name
the file, line and key (:class:`ScenarioError`, :class:`ScenarioTypeError`)."""

from __future__ import annotations

import math
import re
import reprlib
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from .. import _core
from ..errors import OffsetQuadError
from ..params import PARAM_KEYS, Params
from ..sim import RUN_DEFAULTS as _SIM_DEFAULTS
from ..state import STATE_TOL
from ..state import state as pack
from ..trajectories import sampled_trajectory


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


_GAIN_KEYS = ("kx", "kv", "kq", "kw", "kR", "kOmega", "eps")
_PARAMS_SCHEMA = {k: _native(_core.Params, k) for k in PARAM_KEYS}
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


def _points(v: Any) -> List[List[float]]:
    """A list of [x, y, z] (m, world)."""
    if not isinstance(v, (list, tuple)):
        raise TypeError(f"must be a list of [x, y, z] points, got {type(v).__name__} {_show(v)}")
    return [_vec3(p) for p in v]


def _reals(v: Any) -> List[float]:
    if not isinstance(v, (list, tuple)):
        raise TypeError(f"must be a list of numbers, got {type(v).__name__} {_show(v)}")
    return [_real(x) for x in v]


def _harmonics(v: Any) -> int:
    return _count(v)


#: A key without a default: required (``_REQUIRED``) or left out when absent (``_OPTIONAL``).
_REQUIRED, _OPTIONAL = object(), object()

# The trajectories from data (issue 17): waypoints, a Fourier series, samples.
_TRAJECTORIES.update({
    # times, or max_speed and max_acceleration (time allocation, MinSnap.through)
    "min_snap": {"points": (_points, _REQUIRED), "times": (_reals, _OPTIONAL),
                 "rest": (_boolean, True), "max_speed": (_positive, _OPTIONAL),
                 "max_acceleration": (_positive, _OPTIONAL), "order": (_count, 4)},
    "fourier": {"period": (_positive, _REQUIRED), "mean": (_vec3, [0.0, 0.0, 0.0]),
                "cos": (_points, []), "sin": (_points, [])},
    "sampled": {"t": (_reals, _REQUIRED), "x": (_points, _REQUIRED), "periodic": (_boolean, True),
                "harmonics": (_harmonics, _OPTIONAL)},
})


def _min_snap(d: Mapping[str, Any]) -> Any:
    if "times" in d:
        for k in ("max_speed", "max_acceleration"):
            if k in d:
                raise KeyError(k, "cannot be given together with 'times'")
        return _core.MinSnap(d["points"], d["times"], rest=d["rest"], order=d["order"])
    for k in ("max_speed", "max_acceleration"):
        if k not in d:
            raise KeyError(k, "missing: give times, or max_speed and max_acceleration")
    if not d["rest"]:
        raise KeyError("rest", "must be true with max_speed/max_acceleration (the time "
                       "allocation is rest to rest)")
    return _core.MinSnap.through(d["points"], d["max_speed"], d["max_acceleration"], order=d["order"])


def _fourier(d: Mapping[str, Any]) -> Any:
    return _core.Fourier(d["period"], d["mean"], np.reshape(np.asarray(d["cos"], float), (-1, 3)),
                         np.reshape(np.asarray(d["sin"], float), (-1, 3)))


def _sampled(d: Mapping[str, Any]) -> Any:
    return sampled_trajectory(d["t"], np.reshape(np.asarray(d["x"], float), (-1, 3)),
                              periodic=d["periodic"], harmonics=d.get("harmonics"))


#: type -> the builder of the trajectories that need more than their keys' own checks.
TRAJECTORY_BUILDERS: Dict[str, Callable[[Mapping[str, Any]], Any]] = {
    "min_snap": _min_snap, "fourier": _fourier, "sampled": _sampled}

_CONTROLLERS = {"offset": ("variant", "hold_compensation", "w2", "model"),
                "zero_offset": ("hold_compensation", "w2", "model")}
CONTROLLER_ALIASES = {"C_O": "offset", "C_Z": "zero_offset"}
#: The paper's label of each controller type (``"offset"`` -> ``"C_O"``).
CONTROLLER_LABELS = {kind: label for label, kind in CONTROLLER_ALIASES.items()}
_STATE_PARTS = {"taut": ("x_load", "v_load", "q", "omega", "R", "Omega"),
                "slack": ("x_load", "v_load", "x_quad", "v_quad", "R", "Omega")}
_STATE_DEFAULTS = {"x_load": [0.0, 0.0, 0.0], "v_load": [0.0, 0.0, 0.0], "q": [0.0, 0.0, -1.0],
                   "omega": [0.0, 0.0, 0.0], "x_quad": [0.0, 0.0, 1.0],
                   "v_quad": [0.0, 0.0, 0.0], "Omega": [0.0, 0.0, 0.0]}
def _restitution(v: Any) -> float:
    x = _real(v)
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"must be in [0, 1] (0 inelastic, 1 elastic), got {v!r}")
    return x


def _thrust_limits(v: Any) -> List[float]:
    """The core's rule (``SimOptions::steps``): numbers, not NaN, ``min <= max``, infinite
    bounds allowed (``[0, inf]``: no upper limit) but not ``min = inf`` or ``max = -inf``."""
    if not isinstance(v, (list, tuple)):
        raise TypeError(f"must be [min, max] in N, got {type(v).__name__} {_show(v)}")
    if len(v) != 2:
        raise ValueError(f"must be [min, max] in N, got {_show(v)}")
    bounds = []
    for x in v:
        if isinstance(x, float) and math.isinf(x):
            bounds.append(x)
        else:
            bounds.append(_real(x))
    low, high = bounds
    if low > high or low == math.inf or high == -math.inf:
        raise ValueError(f"must be [min, max] with min <= max, got {_show(v)}")
    return [low, high]


def _steps(x: float) -> float:
    """``x >= 0`` rounded half away from zero, as Rust's ``f64::round`` (Python's ``round``
    rounds half to even): the sensing delay in steps exactly as the core counts it."""
    r = math.floor(x)
    return r + 1.0 if x - r >= 0.5 else float(r)


_TOP = {"name": _string, "description": _string, "duration": _positive, "dt": _positive,
        "cable": _choice("taut", "hybrid"), "record_every": _count, "thrust_limits": _thrust_limits,
        "restitution": _restitution, "envelope": _positive, "diagnostics": _boolean}
#: The run options of :func:`offsetquad.simulate` a scenario may set, with their defaults;
#: a scenario's dict and file show them only when set to something else.
RUN_DEFAULTS: Dict[str, Any] = {"thrust_limits": None, "restitution": _SIM_DEFAULTS["restitution"],
                                "envelope": _SIM_DEFAULTS["envelope"], "diagnostics": False}
_TABLES = ("params", "gains", "trajectory", "controller", "initial_state", "rotors", "wind", "drag",
           "sensing", "disturbance")


def _count_or_zero(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"must be an integer, got {type(v).__name__} {_show(v)}")
    if not 0 <= v <= _INT_MAX:
        raise ValueError(f"must be in [0, 2**63 - 1], got {_show(v)}")
    return v


def _nonnegative(v: Any) -> float:
    x = _real(v)
    if x < 0:
        raise ValueError(f"must be >= 0, got {v!r}")
    return x


#: The ``[rotors]`` table (optional): ``layout = "quad_x"`` (``arm_length`` m) or
#: ``"custom"`` (``positions`` [[x, y, z], ...] m body, ``spin`` [±1, ...], ``thrust_min`` N),
#: and ``thrust_max`` (N per rotor), ``yaw_coeff`` (m), ``time_constant`` (s, default 0).
ROTOR_KEYS = {"quad_x": ("layout", "arm_length", "thrust_max", "yaw_coeff", "time_constant"),
              "custom": ("layout", "positions", "spin", "thrust_max", "thrust_min", "yaw_coeff",
                         "time_constant")}
_ROTOR_REQUIRED = {"quad_x": ("arm_length", "thrust_max", "yaw_coeff"),
                   "custom": ("positions", "spin", "thrust_max", "yaw_coeff")}
_ROTOR_CHECKS: Dict[str, Callable[[Any], Any]] = {
    "arm_length": _positive, "thrust_max": _positive, "thrust_min": _real, "yaw_coeff": _positive,
    "time_constant": _nonnegative, "positions": _numbers, "spin": _numbers}


#: The ``[wind]`` table: ``type = "constant"`` (``velocity``), ``"sinusoid"`` (``mean``,
#: ``amplitude``, ``frequency``, ``phase``) or ``"dryden"`` (``mean``, ``intensity``,
#: ``length_scale``, ``seed``); ``[drag]``: the keywords of :class:`offsetquad.Drag`;
#: ``[sensing]``: ``noise`` (a table by state part), ``delay``, ``rate``, ``seed``.
WIND_KEYS = {"constant": ("velocity",), "sinusoid": ("mean", "amplitude", "frequency", "phase"),
             "dryden": ("mean", "intensity", "length_scale", "seed")}
DRAG_KEYS = ("quad_linear", "quad_quadratic", "load_cd_area", "air_density")
#: The ``[disturbance]`` table (one term of :class:`offsetquad.Disturbance`): ``type =
#: "constant"``, ``"sinusoid"`` (``frequency`` Hz, ``phase`` rad) or ``"pulse"`` (``start``,
#: ``duration`` s), with ``force_quad`` (N, world), ``moment`` (N m, body), ``force_load`` (N,
#: world), each [x, y, z] (default zero).
_FORCES = ("force_quad", "moment", "force_load")
DISTURBANCE_KEYS = {"constant": _FORCES, "sinusoid": ("frequency", "phase") + _FORCES,
                    "pulse": ("start", "duration") + _FORCES}
SENSING_KEYS = ("noise", "delay", "rate", "seed")
#: The keys each kind of ``[wind]`` / ``[disturbance]`` cannot do without (the native
#: constructors' required arguments).
_VEHICLE_REQUIRED = {"wind": {"constant": ("velocity",), "sinusoid": ("mean", "amplitude", "frequency"),
                              "dryden": ("mean", "intensity", "length_scale")},
                     "disturbance": {"constant": (), "sinusoid": ("frequency",), "pulse": ("start", "duration")}}


def build_wind(d: Mapping[str, Any]) -> Any:
    """The :class:`offsetquad.Wind` of a checked ``[wind]`` table."""
    kw = {k: v for k, v in d.items() if k != "type"}
    if d["type"] == "constant":
        return _core.Wind.constant(kw["velocity"])
    return getattr(_core.Wind, d["type"])(**kw)


def build_disturbance(d: Mapping[str, Any]) -> Any:
    """The :class:`offsetquad.Disturbance` of a checked ``[disturbance]`` table."""
    kw = {k: v for k, v in d.items() if k != "type"}
    return getattr(_core.Disturbance, d["type"])(**kw)


def build_drag(d: Mapping[str, Any]) -> Any:
    """The :class:`offsetquad.Drag` of a checked ``[drag]`` table."""
    return _core.Drag(**d)


def build_sensing(d: Mapping[str, Any]) -> Any:
    """The :class:`offsetquad.Sensing` of a checked ``[sensing]`` table."""
    return _core.Sensing(**d)


def build_rotors(d: Mapping[str, Any]) -> Any:
    """The :class:`offsetquad.Rotors` of a checked ``[rotors]`` table."""
    kw = {k: v for k, v in d.items() if k != "layout"}
    if d["layout"] == "quad_x":
        return _core.Rotors.quad_x(**kw)
    return _core.Rotors(**kw)


class Checker:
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
        if out.get("restitution", 0.0) != _SIM_DEFAULTS["restitution"] and out.get("cable", "taut") != "hybrid":   # as oq.simulate
            self.fail(("restitution",), "needs cable = 'hybrid' (the coefficient of a slack cable's snap "
                      f"taut; the rigid cable never snaps), got {out['restitution']} with cable = 'taut'")
        every = out.get("record_every", _SIM_DEFAULTS["record_every"])
        if duration / dt / every > MAX_SAMPLES:
            self.fail(("record_every",), f"{duration / dt / every:.3g} "
                      f"recorded samples; at most {MAX_SAMPLES:.0e} (raise record_every)")
        params = self.section(("params",), self.table(("params",), data.get("params", {})),
                              _PARAMS_SCHEMA)
        out["params"] = self.build(("params",), Params.from_dict, params)
        gains = self.section(("gains",), self.table(("gains",), data.get("gains", {})),
                             _GAINS_SCHEMA)
        base = _core.Gains.exact() if gains.pop("preset", "default") == "exact" else _core.Gains()
        out["gains"] = self.build(("gains",), lambda g: base.replace(**g), gains)
        # No [trajectory] at all: the paper's circle (the Scenario default); a table must say its type.
        out["trajectory"] = self.trajectory(self.table(("trajectory",), data.get("trajectory", {"type": "circle"})))
        out["controller"] = self.controller(self.table(("controller",), data.get("controller", {})))
        out["initial_state"] = self.initial_state(
            self.table(("initial_state",), data.get("initial_state", {})), out["params"])
        if data.get("rotors") is not None:
            out["rotors"] = self.rotors(self.table(("rotors",), data["rotors"]))
        for name, build in (("wind", build_wind), ("drag", build_drag), ("sensing", build_sensing),
                            ("disturbance", build_disturbance)):
            if data.get(name) is not None:
                out[name] = self.vehicle_table(name, self.table((name,), data[name]), build)
        if "sensing" in out:
            self.sensing_steps(out["sensing"], dt)
        return out

    def vehicle_table(self, name: str, d: Dict[str, Any], build: Callable[[Any], Any]) -> Dict[str, Any]:
        """A ``[wind]``, ``[drag]``, ``[sensing]`` or ``[disturbance]`` table: known keys,
        numbers (the native constructor checks the values), ``noise`` a table of numbers."""
        key = (name,)
        out: Dict[str, Any] = {}
        if name in ("wind", "disturbance"):
            kinds = WIND_KEYS if name == "wind" else DISTURBANCE_KEYS
            if "type" not in d:   # as for [trajectory]: no silent default kind
                self.fail(key + ("type",), f"missing; expected one of {', '.join(kinds)}")
            kind = self.check(key + ("type",), _choice(*kinds), d.pop("type"))
            self.keys(key, d, ["type"] + list(kinds[kind]))
            for k in _VEHICLE_REQUIRED[name][kind]:
                if k not in d:
                    self.fail(key + (k,), f"missing; type = {kind!r} needs {', '.join(_VEHICLE_REQUIRED[name][kind])}")
            out["type"] = kind
        else:
            self.keys(key, d, DRAG_KEYS if name == "drag" else SENSING_KEYS)
        for k, v in d.items():
            if k == "noise":
                noise = self.table(key + (k,), v)
                out[k] = {n: self.check(key + (k, n), _real, x) for n, x in noise.items()}
            elif k == "seed":
                out[k] = self.check(key + (k,), _count_or_zero, v)
            else:
                out[k] = self.check(key + (k,), _numbers, v)
        # (Wind.constant calls its velocity "v".)
        self.build(key, build, out, by_key={"v": "velocity"} if name == "wind" else {})
        return out

    def sensing_steps(self, sensing: Mapping[str, Any], dt: float) -> None:
        """The ``[sensing]`` limits that depend on the scenario's ``dt`` (the native check runs
        only when the simulation starts, where it could not name the file's line)."""
        rate, delay = sensing.get("rate"), sensing.get("delay")
        if rate is not None and rate * dt > 1.0 + 1e-9:
            self.fail(("sensing", "rate"), f"must be at most 1/dt = {1.0 / dt:g} Hz (one measurement per step), got {rate:g}")
        if delay is not None and _steps(delay / dt) > _core.MAX_SENSING_DELAY_STEPS:
            self.fail(("sensing", "delay"), f"must be at most {_core.MAX_SENSING_DELAY_STEPS} steps of "
                      f"dt = {dt:g} s, got {delay:g} s ({delay / dt:.3g} steps)")

    def rotors(self, d: Dict[str, Any]) -> Dict[str, Any]:
        key = ("rotors",)
        layout = self.check(key + ("layout",), _choice(*ROTOR_KEYS), d.pop("layout", "quad_x"))
        self.keys(key, d, list(ROTOR_KEYS[layout]))
        for k in _ROTOR_REQUIRED[layout]:
            if k not in d:
                self.fail(key + (k,), f"missing; the {layout!r} layout needs {', '.join(_ROTOR_REQUIRED[layout])}")
        out: Dict[str, Any] = {"layout": layout}
        out.update({k: self.check(key + (k,), _ROTOR_CHECKS[k], v) for k, v in d.items()})
        self.build(key, build_rotors, out)
        return out

    def build(self, key: Tuple[str, ...], fn: Callable[[Any], Any], v: Any,
              by_key: Optional[Mapping[str, str]] = None) -> Any:
        """``fn(v)``; its error is the table's (a combination no single key explains), or with
        ``by_key`` (argument name -> key, where they differ) the key's whose name the native
        message starts with ("rate must be ...", "force_quad[1] ..."), at that key's line."""
        try:
            return fn(v)
        except (TypeError, ValueError, OverflowError) as exc:
            kind, text, where = ScenarioTypeError if isinstance(exc, TypeError) else ScenarioError, str(exc), key
            if by_key is not None:
                first = text.split(" ", 1)[0].split("[", 1)[0].split(".", 1)[0]
                if first in by_key:
                    text, first = by_key[first] + text[len(first):], by_key[first]
                if first in v:
                    where = key + (first,)
            self.fail(where, text, kind)

    def trajectory(self, d: Dict[str, Any]) -> Dict[str, Any]:
        if "type" not in d:
            self.fail(("trajectory", "type"), f"missing; expected one of {', '.join(map(repr, _TRAJECTORIES))}")
        kind = self.check(("trajectory", "type"), _choice(*_TRAJECTORIES), d.pop("type"))
        spec = _TRAJECTORIES[kind]
        self.keys(("trajectory",), d, ["type"] + list(spec))
        out: Dict[str, Any] = {"type": kind}
        for k, (check, default) in spec.items():
            if k not in d and default is _REQUIRED:
                self.fail(("trajectory", k), f"missing (required for type = {kind!r})")
            if k in d or default is not _OPTIONAL:
                out[k] = self.check(("trajectory", k), check, d.get(k, default))
        if kind in TRAJECTORY_BUILDERS:
            self.built_trajectory(kind, out)
        return out

    def built_trajectory(self, kind: str, out: Mapping[str, Any]) -> Any:
        """Builds a trajectory from data; an error names the key it is about (a native
        message starting with a key's name, or a KeyError (key, message) of the builder)."""
        try:
            return TRAJECTORY_BUILDERS[kind](out)
        except KeyError as exc:
            self.fail(("trajectory", exc.args[0]), exc.args[1])
        except (TypeError, ValueError, OverflowError) as exc:
            msg = str(exc)
            keys = sorted(_TRAJECTORIES[kind], key=len, reverse=True)
            key = next((k for k in keys if re.match(rf"{re.escape(k)}\b", msg)), None)
            kind_ = ScenarioTypeError if isinstance(exc, TypeError) else ScenarioError
            if key is None:
                self.fail(("trajectory",), msg, kind_)
            self.fail(("trajectory", key), msg[len(key):].lstrip(" ") if msg.startswith(key + " ") else msg, kind_)

    def controller(self, d: Dict[str, Any]) -> Dict[str, Any]:
        kind = self.check(("controller", "type"),
                          _choice(*_CONTROLLERS, aliases=CONTROLLER_ALIASES),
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
        if "w2" in d:
            out["w2"] = self.check(("controller", "w2"), _choice("previous", "estimate"), d["w2"])
        if "model" in d:
            model = self.section(("controller", "model"),
                                 self.table(("controller", "model"), d["model"]), _PARAMS_SCHEMA)
            self.build(("controller", "model"), Params.from_dict, model)
            out["model"] = model
        return out

    def initial_state(self, d: Dict[str, Any], p: _core.Params) -> Dict[str, Any]:
        key = ("initial_state",)
        kind = self.check(key + ("type",), _choice("paper", "hover", "state", "reference"),
                          d.pop("type", "paper"))
        mode = self.check(key + ("mode",), _choice("taut", "slack"), d.pop("mode", "taut"))
        out: Dict[str, Any] = {"type": kind, "mode": mode}
        if kind == "paper":
            self.keys(key, d, ["type", "mode"])
        elif kind == "reference":       # the controller's flat reference at t = 0 (taut)
            self.keys(key, d, ["type", "mode"])
            if mode != "taut":
                self.fail(key + ("mode",), "must be 'taut' with type = 'reference' (the reference "
                          "state is taut)")
        elif kind == "hover":
            self.keys(key, d, ["type", "mode", "x_load", "yaw"])
            if "x_load" in d:            # else the reference's start, x_L^d(0)
                out["x_load"] = self.check(key + ("x_load",), _vec3, d["x_load"])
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
                    initial_state_array(out, p)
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


def initial_state_array(spec: Mapping[str, Any], p: _core.Params,
                        start: Optional[Sequence[float]] = None) -> np.ndarray:
    """The initial state of an ``[initial_state]`` table, (24,) in its mode's layout; a
    hover without ``x_load`` hovers at ``start`` (m, world: the reference's x_L^d(0))."""
    kind, mode = spec["type"], spec.get("mode", "taut")
    if kind == "reference":
        raise ValueError("initial_state: type = 'reference' is the controller's reference_state(0.0)"
                         " (Scenario.build_initial_state)")
    if kind == "paper":
        s = _core.paper_initial_state()
    elif kind == "hover":
        x_load = spec.get("x_load", start)
        if x_load is None:
            raise ValueError("initial_state: a hover without x_load needs the reference's start")
        s = _core.hover_state(p, list(x_load), spec["yaw"])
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
        s = _core.to_slack(p, s)
    return s

