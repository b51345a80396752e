"""The :class:`Scenario`: one closed-loop run, read from and written to TOML, built into
the native objects and run."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .. import _core, report
from ..files import atomic_write
from ..params import OFFSETS, Params
from ..sim import RUN_DEFAULTS as _RUN
from ..sim import SimResult, simulate
from ..state import as_bool
from .schema import (
    CONTROLLER_ALIASES,
    CONTROLLER_LABELS,
    RUN_DEFAULTS,
    TRAJECTORY_BUILDERS,
    Checker,
    ScenarioError,
    ScenarioTypeError,
    build_disturbance,
    build_drag,
    build_rotors,
    build_sensing,
    build_wind,
    initial_state_array,
)
from .toml_io import check_depth, dumps_toml, key_lines, parse_toml, read_text

PathLike = Union[str, "os.PathLike[str]"]
#: The optional vehicle tables of a scenario (issue 16), in the order of the keywords.
VEHICLE_TABLES = ("rotors", "wind", "drag", "sensing", "disturbance")

_BUILTIN_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "scenarios")


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run: plant, gains, trajectory, controller, cable, initial state, time.

    ``trajectory``, ``controller`` and ``initial_state`` are the (checked) tables of the
    scenario file, e.g. ``{"type": "circle", "radius": 3.0, "frequency": 0.3, "height": 0.0}``;
    every field is checked on construction (:class:`ScenarioError`). Times in s.
    ``thrust_limits`` ((min, max) N or None), ``restitution`` and ``envelope`` (m) are the
    keywords of :func:`offsetquad.simulate` of the same names, and so is ``diagnostics``
    (record the controller's internals in ``result.diagnostics``). ``rotors`` is the checked
    ``[rotors]`` table (None: no rotors), e.g. ``{"layout": "quad_x", "arm_length": 0.2,
    "thrust_max": 3.0, "yaw_coeff": 0.02, "time_constant": 0.03}``; :meth:`build_rotors`
    makes the :class:`offsetquad.Rotors`.
    """

    params: _core.Params = field(default_factory=Params.paper)
    gains: _core.Gains = field(default_factory=_core.Gains)
    trajectory: Dict[str, Any] = field(default_factory=lambda: {"type": "circle"})
    controller: Dict[str, Any] = field(default_factory=lambda: {"type": "offset"})
    initial_state: Dict[str, Any] = field(default_factory=lambda: {"type": "paper"})
    duration: float = 40.0
    dt: float = 1e-3
    cable: str = "taut"
    record_every: int = _RUN["record_every"]
    thrust_limits: Optional[Tuple[float, float]] = None
    restitution: float = _RUN["restitution"]
    envelope: float = _RUN["envelope"]
    diagnostics: bool = False
    rotors: Optional[Dict[str, Any]] = None
    wind: Optional[Dict[str, Any]] = None
    drag: Optional[Dict[str, Any]] = None
    sensing: Optional[Dict[str, Any]] = None
    disturbance: Optional[Dict[str, Any]] = None
    name: str = "scenario"
    description: str = ""
    source: Optional[str] = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.params, _core.Params):
            raise ScenarioError(f"must be an oq.Params, got {self.params!r}", "params")
        if not isinstance(self.gains, _core.Gains):
            raise ScenarioError(f"must be an oq.Gains, got {self.gains!r}", "gains")
        checked = Checker(self.source, {}).scenario(self._raw())
        for k in ("trajectory", "controller", "initial_state", "duration", "dt", "cable",
                  "record_every", "name", "description"):
            object.__setattr__(self, k, checked[k])
        for k, default in RUN_DEFAULTS.items():
            v = checked.get(k, default)
            object.__setattr__(self, k, tuple(v) if isinstance(v, list) else v)
        for k in VEHICLE_TABLES:
            object.__setattr__(self, k, checked.get(k))

    def _raw(self) -> Dict[str, Any]:
        return {"name": self.name, "description": self.description,
                "duration": self.duration, "dt": self.dt, "cable": self.cable,
                "record_every": self.record_every, "params": self.params.to_dict(),
                "gains": self.gains.to_dict(), "trajectory": dict(self.trajectory),
                "controller": dict(self.controller), "initial_state": dict(self.initial_state),
                # the run options only when set: a scenario without them keeps its old dict
                **{k: (list(v) if isinstance(v, tuple) else v) for k, v in
                   ((k, getattr(self, k)) for k in RUN_DEFAULTS) if v != RUN_DEFAULTS[k]},
                **{k: dict(getattr(self, k)) for k in VEHICLE_TABLES if getattr(self, k) is not None}}

    # -- reading and writing ------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: Optional[str] = None,
                  lines: Optional[Mapping[Tuple[str, ...], int]] = None) -> "Scenario":
        """Builds a scenario from a dict with the layout of the TOML file. ``source`` names
        it in error messages and ``lines`` (:func:`key_lines` of its text) gives the line of
        each key for them."""
        if not isinstance(data, Mapping):
            raise ScenarioTypeError(f"a scenario must be a table, got {type(data).__name__}",
                                    path=source)
        check_depth(data, source)
        c = Checker(source, lines or {}).scenario(data)
        return cls(source=source, **c)

    @classmethod
    def from_toml(cls, path: PathLike) -> "Scenario":
        """Reads a scenario file. Errors name the file, the line and the key."""
        path = os.fspath(path)
        return cls.from_toml_string(read_text(path), source=path)

    @classmethod
    def from_toml_string(cls, text: str, source: Optional[str] = "<string>") -> "Scenario":
        """Reads a scenario from TOML text; ``source`` names it in error messages."""
        return cls.from_dict(parse_toml(text, source), source=source, lines=key_lines(text))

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
        kind = CONTROLLER_ALIASES.get(controller, controller)
        ctrl: Dict[str, Any] = {"type": kind}
        if kind == "offset":
            ctrl["variant"] = variant
        label = CONTROLLER_LABELS.get(kind, kind)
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
        if kind in TRAJECTORY_BUILDERS:
            return TRAJECTORY_BUILDERS[kind](self.trajectory)
        return _core.Lissajous(**t)

    def build_controller(self, trajectory: Optional[Any] = None) -> _core.Controller:
        """A fresh controller of the scenario (on ``trajectory``, default its own)."""
        c = dict(self.controller)
        traj = self.build_trajectory() if trajectory is None else trajectory
        kwargs: Dict[str, Any] = {"gains": self.gains}
        if "hold_compensation" in c:
            kwargs["hold_compensation"] = c["hold_compensation"]
        if "w2" in c:
            kwargs["w2"] = c["w2"]
        if "model" in c:
            kwargs["model"] = self.params.replace(**c["model"])
        if c["type"] == "offset":
            return _core.OffsetController(self.params, traj, variant=c["variant"], **kwargs)
        return _core.ZeroOffsetController(self.params, traj, **kwargs)

    def build_rotors(self) -> Optional[_core.Rotors]:
        """The rotors of the scenario (None without a ``[rotors]`` table)."""
        return None if self.rotors is None else build_rotors(self.rotors)

    def build_vehicle(self) -> Dict[str, Any]:
        """The vehicle keywords of :func:`offsetquad.simulate` (``rotors``, ``wind``, ``drag``,
        ``sensing``, ``disturbance``) of the scenario's tables (None where absent)."""
        builds = {"rotors": build_rotors, "wind": build_wind, "drag": build_drag, "sensing": build_sensing,
                  "disturbance": build_disturbance}
        return {k: (None if getattr(self, k) is None else builds[k](getattr(self, k))) for k in VEHICLE_TABLES}

    def build_initial_state(self, controller: Optional[_core.Controller] = None) -> np.ndarray:
        """The initial state, (24,), in the layout of ``initial_state["mode"]``; a hover
        without ``x_load`` hovers at the reference's start x_L^d(0); ``type = "reference"``
        is ``controller.reference_state(0.0)`` (``controller`` default: a new
        :meth:`build_controller`)."""
        if self.initial_state["type"] == "reference":
            return (controller or self.build_controller()).reference_state(0.0)
        start = None
        if self.initial_state["type"] == "hover" and "x_load" not in self.initial_state:
            start = np.asarray(self.build_trajectory().position(0.0), dtype=float).reshape(3).tolist()
        return initial_state_array(self.initial_state, self.params, start)

    def run(self, warn: bool = True, **overrides: Any) -> SimResult:
        """Runs the scenario with :func:`offsetquad.simulate` (``warn`` as there); keyword
        arguments override ``duration``, ``dt``, ``record_every``, ``cable``,
        ``thrust_limits``, ``restitution``, ``envelope``, ``diagnostics`` or a vehicle table
        (``rotors``, ``wind``, ``drag``, ``sensing``, ``disturbance``) for this run only."""
        warn = as_bool("warn", warn)
        allowed = ("duration", "dt", "record_every", "cable") + VEHICLE_TABLES + tuple(RUN_DEFAULTS)
        bad = set(overrides) - set(allowed)
        if bad:
            raise TypeError(f"run() got unexpected keyword argument(s) {sorted(bad)}; "
                            f"expected {', '.join(allowed)}")
        sc = self.replace(**overrides) if overrides else self
        ctrl = sc.build_controller()
        res = simulate(sc.params, ctrl, duration=sc.duration, dt=sc.dt,
                       initial_state=sc.build_initial_state(ctrl), cable=sc.cable,
                       initial_mode=sc.initial_state["mode"], record_every=sc.record_every,
                       thrust_limits=sc.thrust_limits, restitution=sc.restitution,
                       envelope=sc.envelope, diagnostics=sc.diagnostics, warn=False, **sc.build_vehicle())
        if warn:
            report.emit(res.warnings, stacklevel=2)
        return res

