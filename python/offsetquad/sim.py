"""Closed-loop simulation: :func:`simulate` and its result, :class:`SimResult`."""

from __future__ import annotations

import inspect
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np

from . import _core, report
from .diagnostics import Diagnostics
from .errors import (
    ChatterWarning,
    DivergenceError,
    NegativeThrustWarning,
    RunWarning,
    SaturationWarning,
    SimulationInterrupted,
    attach_partial_result,
)
from .state import as_bool, as_choice

__all__ = ["Event", "SimResult", "simulate", "FINAL_WINDOW", "RESULT_ARRAYS", "final_window", "thrust_warnings"]

#: The paper's "final error" averages the load error over the last 5 s (``crate::sim::FINAL_WINDOW``,
#: read from the core: one source).
FINAL_WINDOW = _core.FINAL_WINDOW
#: Slack on the window's start, s: a sample at exactly ``t[-1] - FINAL_WINDOW`` is in it
#: despite rounding of the sample times (``crate::sim::FINAL_WINDOW_TOL``).
WINDOW_SLACK = _core.FINAL_WINDOW_TOL
#: The run options' defaults (``record_every``, ``envelope`` m, ``restitution``), read from the
#: core's signature (the binding's ``text_signature``: one source); :func:`simulate`,
#: :func:`offsetquad.simulate_many` and the scenario schema take them from here.
RUN_DEFAULTS: Dict[str, Any] = {k: inspect.signature(_core.simulate).parameters[k].default
                                for k in ("record_every", "envelope", "restitution")}


@dataclass(frozen=True)
class Event:
    """A cable event of a hybrid run.

    ``time`` (s) when it happened; ``kind`` is ``"slack"`` (the tension reached zero) or
    ``"taut"`` (the cable snapped taut); ``impulse`` (N s) is the cable impulse of a
    ``"taut"`` event (0 for ``"slack"``).
    """

    time: float
    kind: str
    impulse: float = 0.0


@dataclass
class SimResult:
    """What a closed-loop run recorded, one row per recorded sample.

    Attributes
    ----------
    t : (N,) sample times, s.
    states : (N, 24) states; row i in the layout of ``mode[i]`` (taut:
        ``x_L v_L q omega R Omega``; slack: ``x_L v_L x_Q v_Q R Omega``). x_L and v_L are
        the first six entries in both.
    thrust : (N,) thrust held from each sample, N.
    moment : (N, 3) moment held from each sample, N m, body frame.
    tension : (N,) cable tension under the held input, N (0 while slack).
    desired : (N, 3) desired load position x_L^d(t), m, world (NaN without a reference).
    load_error : (N,) ``|x_L - x_L^d|``, m.
    mode : (N,) 0 taut, 1 slack.
    events : list of :class:`Event`.
    final_error, final_error_std : mean and standard deviation of ``load_error`` over the
        last 5 s, m (NaN without a reference; ``repr`` and :meth:`summary` then say "n/a").
    saturated_steps, first_saturation : steps whose thrust was clamped to
        ``thrust_limits`` and the time (s) of the first one.
    thrust_stats : the commanded thrust at every control sample (not only the recorded
        ones), before any limit: ``min``, ``max`` (N), ``negative`` (samples with a
        negative command; no rotor pulls) and ``first_negative`` (s), ``alternations``
        (samples where two consecutive thrust changes have opposite signs and both exceed
        5 % of the hover thrust (m_Q + m_L) g: the signature of the paper variant's chatter) and
        ``first_alternation`` (s), ``samples``.
    tension_stats : the taut cable's tension at every control sample (not only the recorded
        ones): ``min`` (N), ``min_time`` (s), ``samples`` (taut samples).
    rotor_thrust : (N, k) the actual rotor thrusts at each sample, N (``None`` without
        ``rotors``). With rotors, ``thrust``/``moment`` are the wrench the body received
        (the rotors'), and ``thrust_stats`` still counts the controller's commands.
    rotor_stats : with rotors, their tally over every control sample: ``samples``,
        ``saturated`` (samples where a rotor's unconstrained thrust was outside its
        limits), ``saturated_fraction``, ``first_saturation`` (s), ``negative`` (samples
        with a negative rotor command), ``first_negative`` (s), ``min_command``,
        ``max_command`` (N, unconstrained rotor thrusts); ``None`` without rotors.
    warnings : what the run hit that a user should know: thrust saturation, negative or
        alternating thrust commands, a negative tension of the rigid cable (a real cable
        would have gone slack). Each entry is a ``str`` with a ``category`` (a subclass of
        :class:`offsetquad.OffsetQuadWarning`); :func:`simulate` also emits each as a Python
        warning of that category.
    diagnostics : the controller's internals at each sample (tracking errors, ``q_c``,
        ``R_c``, ``W2c``, ``u_par``, ``u_perp``; :class:`offsetquad.diagnostics.Diagnostics`)
        when run with ``diagnostics=True``, else None.

    ``repr(res)`` is one line; :meth:`summary` says what happened in a few lines (also shown
    as a table in notebooks).
    """

    t: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    moment: np.ndarray
    tension: np.ndarray
    desired: np.ndarray
    load_error: np.ndarray
    mode: np.ndarray
    events: List[Event] = field(default_factory=list)
    final_error: float = float("nan")
    final_error_std: float = float("nan")
    params: Any = None
    saturated_steps: int = 0
    first_saturation: Optional[float] = None
    warnings: List[str] = field(default_factory=list)
    thrust_stats: Dict[str, Any] = field(default_factory=dict)
    tension_stats: Dict[str, Any] = field(default_factory=dict)
    diagnostics: Optional[Diagnostics] = None
    rotor_thrust: Optional[np.ndarray] = None
    rotor_stats: Optional[Dict[str, Any]] = None

    @classmethod
    def _from_raw(cls, raw: Dict[str, Any], params: Any = None) -> "SimResult":
        events = [Event(*e) if not isinstance(e, Event) else e for e in raw.get("events", [])]
        res = cls(*(raw[k] for k in RESULT_ARRAYS), events, params=params)
        if "final_error" in raw:
            res.final_error, res.final_error_std = float(raw["final_error"]), float(raw["final_error_std"])
        else:
            res.final_error, res.final_error_std = final_error(res.t, res.load_error)
        res.saturated_steps = int(raw.get("saturated_steps", 0))
        res.first_saturation = raw.get("first_saturation")
        res.thrust_stats = dict(raw.get("thrust_stats", {}))
        res.tension_stats = dict(raw.get("tension_stats", {}))
        if raw.get("diagnostics") is not None:
            res.diagnostics = Diagnostics(raw["diagnostics"])
        res.rotor_thrust = raw.get("rotor_thrust")
        res.rotor_stats = raw.get("rotor_stats")
        res.warnings.extend(run_warnings(res.thrust_stats, res.tension_stats, res.saturated_steps,
                                         res.first_saturation, res.t, res.tension, res.mode,
                                         res.rotor_stats))
        return res

    @property
    def x_load(self) -> np.ndarray:
        """(N, 3) load positions, m, world."""
        return self.states[:, 0:3]

    @property
    def quad_position(self) -> np.ndarray:
        """(N, 3) quadrotor CoM positions, m, world (from either layout)."""
        out = np.empty((len(self.t), 3))
        taut = np.asarray(self.mode) == 0
        if taut.any():
            if self.params is None:
                raise ValueError("quad_position needs the result's params (run through oq.simulate)")
            out[taut] = _core.quad_position(self.params, np.ascontiguousarray(self.states[taut]))
        out[~taut] = self.states[~taut, 6:9]
        return out

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        span = f"t = {self.t[0]:.4g}..{self.t[-1]:.4g} s" if len(self.t) else "no samples"
        return (f"SimResult({report.plural(len(self.t), 'sample')}, {span}, final error "
                f"{self._final_error_text()}, {report.plural(len(self.events), 'event')}, "
                f"{report.plural(len(self.warnings), 'warning')})")

    def _final_error_text(self, std: bool = False) -> str:
        """The final error for repr and summary; never a bare "nan": a run whose controller
        has no desired load position (a Python callable, the attitude controllers) has no
        error to measure, and says so."""
        if np.isfinite(self.final_error):
            if not std:
                return f"{self.final_error:.4g} m"
            return f"{self.final_error:.4g} ± {self.final_error_std:.2g} m ({self._window_text()})"
        if not np.isfinite(np.asarray(self.desired, dtype=float)).any():
            return ("n/a (no reference: the controller gives no desired load position x_L^d)" if std
                    else "n/a (no reference)")
        return "n/a (no finite load error recorded)" if std else "n/a"

    def _window_text(self) -> str:
        """What the final error averages: the last FINAL_WINDOW s, or the whole run (its
        samples) when it is shorter."""
        span = float(self.t[-1] - self.t[0]) if len(self.t) else 0.0
        if span + WINDOW_SLACK >= FINAL_WINDOW:
            return f"mean |x_L - x_L^d| over the last {FINAL_WINDOW:g} s"
        return (f"mean |x_L - x_L^d| over the whole {span:.4g} s run, shorter than the "
                f"{FINAL_WINDOW:g} s window" if len(self.t) > 1 else "|x_L - x_L^d| of the one sample")

    def _summary_items(self) -> List[report.Item]:
        n = len(self.t)
        items = [("samples", f"{n}" + (f", t = {self.t[0]:.4g}..{self.t[-1]:.4g} s" if n else "")),
                 ("final error", self._final_error_text(std=True))]
        if n:
            worst = np.max(self.load_error)
            items.append(("max load error", f"{worst:.4g} m" if np.isfinite(worst) else "n/a"))
        low = report.min_tension(self.t, self.tension, self.mode)
        items.append(("min tension", "no taut sample" if low is None else f"{low[0]:.4g} N at t = {low[1]:.4g} s"))
        if self.thrust_stats.get("samples"):
            st = self.thrust_stats
            items.append(("thrust range", f"{st['min']:.4g}..{st['max']:.4g} N commanded "
                                          f"({st['samples']} control samples)"))
        elif n:
            items.append(("thrust range", f"{np.min(self.thrust):.4g}..{np.max(self.thrust):.4g} N (recorded)"))
        items.append(("slack time", f"{report.slack_time(self.t, self.mode):.4g} s"))
        kinds = [e.kind for e in self.events]
        items.append(("events", f"{kinds.count('slack')} slack, {kinds.count('taut')} taut"
                                + report.at(self.events[0].time if self.events else None)))
        items.append(("saturation", f"{self.saturated_steps} steps" + report.at(self.first_saturation)))
        if self.rotor_stats:
            st = self.rotor_stats
            items.append(("rotor saturation", f"{st['saturated_fraction']:.2%} of {st['samples']} samples"
                                              + report.at(st["first_saturation"])))
        return items

    def summary(self) -> str:
        """What happened, in a few lines: samples, final error, max load error, min
        tension, thrust range, slack time, events, saturation and the warnings."""
        return report.text("SimResult", self._summary_items(), self.warnings)

    def _repr_html_(self) -> str:
        return report.html_table("SimResult", self._summary_items(), self.warnings)

    def to_dict(self) -> Dict[str, Any]:
        """The result as a dict of arrays and plain values."""
        return {
            **{k: getattr(self, k) for k in RESULT_ARRAYS},
            "events": [(e.time, e.kind, e.impulse) for e in self.events],
            "final_error": self.final_error, "final_error_std": self.final_error_std,
        }


#: The per-sample arrays of a result, in order: the one list that the result files and
#: :class:`ManyResult` follow (the array fields of :class:`SimResult`).
RESULT_ARRAYS = tuple(f.name for f in fields(SimResult) if f.type == "np.ndarray")


def run_warnings(thrust_stats: Dict[str, Any], tension_stats: Dict[str, Any], saturated_steps: int,
                 first_saturation: Optional[float], t: np.ndarray, tension: np.ndarray,
                 mode: np.ndarray, rotor_stats: Optional[Dict[str, Any]] = None) -> List[RunWarning]:
    """Everything one run hit that a user should know, from its tallies over every control
    sample (the recorded ``t``/``tension``/``mode`` only when a tally is missing)."""
    out = thrust_warnings(thrust_stats)
    if saturated_steps:
        out.append(RunWarning(
            f"thrust saturated at the limits in {saturated_steps} steps "
            f"(first at t = {first_saturation:.4g} s)", SaturationWarning))
    return out + rotor_warnings(rotor_stats) + report.tension_warning(t, tension, mode, tension_stats)


def quiet_tallies(thrust_stats: Optional[Dict[str, Any]], tension_stats: Optional[Dict[str, Any]],
                  saturated_steps: int, rotor_stats: Optional[Dict[str, Any]] = None) -> bool:
    """Whether :func:`run_warnings` of these tallies is empty, decided from the tallies alone
    (a few lookups; ``False`` also when the recorded arrays would decide: no tension tally)."""
    ts = thrust_stats or {}
    if ts.get("alternations") or ts.get("negative") or saturated_steps:
        return False
    if rotor_stats and (rotor_stats["saturated"] or rotor_stats["negative"]):
        return False
    return bool(tension_stats and tension_stats.get("samples")) and tension_stats["min"] >= 0.0


def rotor_warnings(stats: Optional[Dict[str, Any]]) -> List[RunWarning]:
    """The warnings that the rotor tally ``stats`` (``SimResult.rotor_stats``) calls for:
    saturated rotors and negative rotor commands."""
    out: List[RunWarning] = []
    if not stats:
        return out
    n = max(int(stats["samples"]), 1)
    if stats["saturated"]:
        out.append(RunWarning(
            f"a rotor saturated in {stats['saturated'] / n:.2%} of the samples (first at t = "
            f"{stats['first_saturation']:.4g} s; unconstrained rotor thrusts {stats['min_command']:.3g} .. "
            f"{stats['max_command']:.3g} N): collective thrust, then roll/pitch, then yaw were kept",
            SaturationWarning))
    if stats["negative"]:
        out.append(RunWarning(
            f"a rotor was commanded a negative thrust in {stats['negative'] / n:.2%} of the samples "
            f"(min {stats['min_command']:.3g} N, first at t = {stats['first_negative']:.4g} s)",
            NegativeThrustWarning))
    return out


def thrust_warnings(stats: Dict[str, Any]) -> List[RunWarning]:
    """The warnings that the commanded-thrust tally ``stats`` (``SimResult.thrust_stats``) calls for."""
    out = []
    n = max(int(stats.get("samples", 0)), 1)
    if stats.get("alternations"):
        out.append(RunWarning(
            f"the thrust command alternated up and down on consecutive samples {stats['alternations']} times "
            f"(first at t = {stats['first_alternation']:.4g} s; range {stats['min']:.3g} .. {stats['max']:.3g} N): "
            "a discrete loop with gain beyond -1; w2='estimate' removes it for the paper variant", ChatterWarning))
    if stats.get("negative"):
        out.append(RunWarning(
            f"the commanded thrust was negative in {stats['negative'] / n:.2%} of the samples "
            f"(min {stats['min']:.3g} N, first at t = {stats['first_negative']:.4g} s): no rotor pulls; "
            "thrust_limits=(0, f_max) clamps it", NegativeThrustWarning))
    return out


def final_window(t: np.ndarray, window: float = FINAL_WINDOW) -> np.ndarray:
    """Boolean mask of the samples of ``t`` (s) in the final-error window: the last
    ``window`` s (default :data:`FINAL_WINDOW`), start included to :data:`WINDOW_SLACK`."""
    t = np.asarray(t, dtype=float)
    return t >= t[-1] - window - WINDOW_SLACK


def final_error(t: np.ndarray, load_error: np.ndarray, window: float = FINAL_WINDOW):
    """Mean and (population) standard deviation of ``load_error`` over :func:`final_window`
    (NaN, NaN when empty). The core's formula (``crate::sim::final_error``: sums taken in
    sample order, not NumPy's pairwise sums), so it gives the bits of a result's own
    ``final_error`` for an array that has none (a loaded or user-built result)."""
    if len(t) == 0:
        return float("nan"), float("nan")
    tail = np.asarray(load_error, dtype=float)[final_window(t, window)]
    n = float(len(tail))
    mean = float(np.cumsum(tail)[-1]) / n
    dev = tail - mean
    return mean, float(np.sqrt(float(np.cumsum(dev * dev)[-1]) / n))


def reference_start(controller: Any, initial_state: str, initial_mode: str = "taut") -> np.ndarray:
    """The state ``initial_state="reference"`` stands for: ``controller.reference_state(0.0)``
    (24,), the taut state on the controller's flat reference at t = 0."""
    if initial_state != "reference":
        raise TypeError(f"initial_state must be an array (24,) or 'reference', got {initial_state!r}")
    if initial_mode != "taut":
        raise ValueError("initial_state='reference' is a taut state: it needs initial_mode='taut'")
    why = ""
    get = getattr(controller, "reference_state", None)
    if get is not None:
        try:
            return get(0.0)
        except AttributeError as e:  # a native attitude-only controller: no flat reference
            why = f" ({e})"
    raise ValueError("initial_state='reference' needs a controller with a flat reference "
                     "(OffsetController, ZeroOffsetController, or a reference_state(t) method), "
                     f"got {type(controller).__name__}{why}")


def check_restitution(restitution: Any, cable: Any) -> None:
    """A ``restitution`` other than the default 0 with the rigid cable is refused: only the
    hybrid cable's slack to taut snap uses it, so a taut run would ignore it silently."""
    real = isinstance(restitution, numbers.Real) and not isinstance(restitution, (bool, np.bool_))
    if cable == "taut" and real and restitution != RUN_DEFAULTS["restitution"]:   # others: the core's TypeError
        raise ValueError(f"restitution needs cable='hybrid' (the coefficient of a slack cable's snap taut; "
                         f"the rigid cable never snaps), got restitution={restitution!r} with cable='taut'")


ControllerLike = Union[_core.Controller, Callable[[float, np.ndarray], Any], Any]


def simulate(params, controller: ControllerLike, duration: float = 40.0, dt: float = 1e-3,
             initial_state: Union[np.ndarray, str, None] = None, cable: str = "taut",
             initial_mode: str = "taut", record_every: int = RUN_DEFAULTS["record_every"],
             envelope: float = RUN_DEFAULTS["envelope"], restitution: float = RUN_DEFAULTS["restitution"],
             thrust_limits: Optional[Tuple[float, float]] = None, warn: bool = True,
             diagnostics: bool = False,
             rotors: Optional[_core.Rotors] = None, wind: Optional[_core.Wind] = None,
             drag: Optional[_core.Drag] = None, sensing: Optional[_core.Sensing] = None,
             disturbance: Optional[_core.Disturbance] = None) -> SimResult:
    """Runs the closed loop and returns a :class:`SimResult`.

    The plant ``params`` (:class:`Params`) is stepped by RK4 at ``dt`` (s) with the controller's
    input held over each step (zero-order hold) for ``duration`` (s): ``ceil(duration/dt)``
    steps on the grid ``t_k = k dt``, the last one shortened to end at ``duration`` when
    ``dt`` does not divide it (one step of length ``duration`` when ``dt > duration``), from
    ``initial_state`` (default :func:`paper_initial_state`; ``"reference"``: the state on the
    controller's flat reference at t = 0, ``controller.reference_state(0.0)``, for
    :class:`OffsetController` and :class:`ZeroOffsetController` or any object with that
    method; taut only). ``controller`` is a native
    controller (:class:`OffsetController`, :class:`ZeroOffsetController`; the whole loop
    then runs in Rust without the GIL), any object with ``compute(t, state) -> (thrust,
    moment)``, or a callable with that signature.

    Controller memory: the run starts from the controller's initial memory, so the same
    arguments give the same bits whatever was called before. A native controller is reset
    (``controller.reset()``) and runs in place: afterwards its ``memory`` is that of the last
    applied input (the final sample, at ``duration``, is evaluated without advancing it, so a
    loop continued from ``result.states[-1]`` goes on exactly as one longer run) and its
    ``errors`` are the final sample's. A Python object's ``reset()`` is called first if it has
    one. At each sample the controller is called as ``compute(t_k, x_k, dt=dt)``, so a
    hand-written loop that does the same reproduces the run bit for bit.

    ``cable="taut"`` is the rigid-rod model;
    ``cable="hybrid"`` lets the cable go slack when its tension reaches zero and snap taut
    again (impact with coefficient of restitution ``restitution``, default 0 = inelastic;
    another value with ``cable="taut"``, which never snaps, is refused rather than ignored), with
    every event located to 1e-9 s and listed in ``result.events``. While slack, the
    controller sees the state mapped by :func:`to_taut`. ``initial_mode="slack"`` starts a
    hybrid run from ``initial_state`` in the slack layout. ``thrust_limits=(min, max)`` (N)
    clamps the controller's thrust; clamped steps are counted in ``saturated_steps`` and
    reported in ``warnings``, as is a negative tension of the rigid cable.
    ``rotors`` (:class:`Rotors`) puts rotors between the controller and the body (after
    ``thrust_limits``): the commanded ``(f, M)`` is mixed into rotor thrusts, limited by the
    priority collective thrust, then roll/pitch, then yaw, lagged, and the body receives the
    rotors' wrench; ``result.rotor_thrust`` and ``result.rotor_stats`` record them, and
    saturated or negative rotor commands are warned. Unlimited rotors without lag give the
    run without rotors bit for bit. ``drag`` (:class:`Drag`) adds drag on the quadrotor and
    the load in the air velocity of ``wind`` (:class:`Wind`; still air without), evaluated at
    every RK4 stage with the wind sampled at each step and held over it (with
    ``cable="hybrid"``: evaluated at each step's start and held over the step).
    ``sensing`` (:class:`Sensing`): the controller sees a noisy, delayed, possibly slower
    sampled state instead of the true one (the record keeps the true state).
    ``disturbance`` (:class:`Disturbance`): forces on the quadrotor and the load and a moment
    on the quadrotor as functions of time, sampled at each step and held over it.
    A run whose state becomes non-finite or whose ``|x_L|`` exceeds ``envelope`` (m)
    raises :class:`DivergenceError` with ``.time`` and ``.result`` (the samples until then;
    a start outside the envelope is refused with ``ValueError``). So does a controller that
    fails after the first sample (a non-finite output, a reference it cannot follow); an
    exception raised by a Python callback (controller, trajectory, disturbance) after the
    first sample propagates with its own type, a note saying when, and the samples until
    then as its ``.result``.
    Ctrl-C stops a run within ~0.1 s with :class:`SimulationInterrupted` (a
    ``KeyboardInterrupt``), which carries ``.result`` too.

    With ``warn=True`` each entry of ``result.warnings`` is also emitted once, at the end of
    the run (diverged runs included), by ``warnings.warn`` with its category
    (:class:`ChatterWarning`, :class:`NegativeThrustWarning`, :class:`SaturationWarning`,
    :class:`SlackTensionWarning`, all :class:`OffsetQuadWarning`), so that the usual warning
    filters select them; ``warn=False`` only records them.

    ``diagnostics=True`` also records the controller's internals at every recorded sample
    in ``result.diagnostics`` (:class:`offsetquad.diagnostics.Diagnostics`: the errors
    e_x, e_v, e_q, e_qdot, e_R, e_Omega and the commanded q_c, R_c, W2c, u_par, u_perp); the
    run itself is bit for bit the same, and with the default ``False`` nothing is recorded.
    """
    as_choice("cable", cable, ("taut", "hybrid"))      # a str (TypeError), then a choice
    as_choice("initial_mode", initial_mode, ("taut", "slack"))
    warn = as_bool("warn", warn)
    diagnostics = as_bool("diagnostics", diagnostics)
    if initial_mode == "slack" and cable != "hybrid":
        raise ValueError("initial_mode='slack' needs cable='hybrid'")
    check_restitution(restitution, cable)
    if initial_state is None:
        initial_state = _core.paper_initial_state()
    elif isinstance(initial_state, str):
        initial_state = reference_start(controller, initial_state, initial_mode)
    # The numbers go to the native conversion layer unconverted: it refuses bool, complex
    # and str values (no silent casts) and names the argument.
    try:
        raw, failure = _core.simulate(params, controller, duration, dt, initial_state, record_every,
                                      envelope, cable, initial_mode, restitution, thrust_limits,
                                      diagnostics, rotors, wind, drag, sensing, disturbance)
    except Exception as exc:
        # A Python callback's exception out of a run it stopped keeps its type and carries
        # the samples until then as `result`.
        attach_partial_result(exc, lambda raw: SimResult._from_raw(raw, params=params))
        raise
    result = SimResult._from_raw(raw, params=params)
    if warn:
        report.emit(result.warnings, stacklevel=2)
    if failure is not None:
        kind, message, time, step = failure
        if kind == "interrupted":
            raise SimulationInterrupted(message, time, result)
        raise DivergenceError(message, time, step, result)
    return result
