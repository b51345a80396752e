"""Many systems at once: :func:`simulate_many` (whole closed loops in parallel in Rust) and
:class:`Batch` (a stepping object for your own loop, stepped in place)."""

from __future__ import annotations

import copy
import dataclasses
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, make_dataclass
from typing import List, Optional, Tuple

import numpy as np

from . import _core, report
from .diagnostics import Diagnostics
from .errors import RunWarning, SimulationInterrupted, attach_partial_result
from .sim import RESULT_ARRAYS, RUN_DEFAULTS, Event, check_restitution, quiet_tallies, run_warnings
from .state import as_bool, as_choice, real_array, shape_error

__all__ = ["Batch", "ManyResult", "simulate_many"]


# The fields: the per-sample arrays are ``sim.RESULT_ARRAYS`` (the core's record fields: one
# source), stacked with a leading axis N; the per-system values follow.
_ManyResultFields = make_dataclass(
    "_ManyResultFields",
    [(name, np.ndarray) for name in RESULT_ARRAYS]
    + [("events", list), ("final_error", np.ndarray), ("final_error_std", np.ndarray), ("diverged", np.ndarray),
       ("diverged_time", np.ndarray), ("messages", List[Optional[str]]),
       ("thrust_stats", List[dict], field(default_factory=list)),
       ("tension_stats", List[dict], field(default_factory=list)),
       ("saturated_steps", List[int], field(default_factory=list)),
       ("first_saturation", List[Optional[float]], field(default_factory=list)),
       ("warnings", Optional[List[List[RunWarning]]], field(default=None)),
       ("rotor_thrust", Optional[np.ndarray], field(default=None)),
       ("rotor_stats", List[Optional[dict]], field(default_factory=list)),
       ("diagnostics", Optional[Diagnostics], field(default=None))],
    repr=False, namespace={"__module__": __name__})


@dataclass(repr=False)
class ManyResult(_ManyResultFields):
    """Stacked results of :func:`simulate_many` (leading axis N = number of systems).

    ``t (M,)``, ``states (N, M, 24)``, ``thrust (N, M)``, ``moment (N, M, 3)``,
    ``tension (N, M)``, ``desired (N, M, 3)``, ``load_error (N, M)``, ``mode (N, M)``,
    ``events`` (a list of N lists of :class:`Event`),
    ``final_error (N,)`` and ``final_error_std (N,)`` (over the last 5 s), ``diverged (N,)``
    and ``diverged_time (N,)`` (s; NaN where the run did not diverge). A diverged run's
    rows after its last good sample are NaN and its ``final_error`` is NaN; ``messages[i]``
    says why it stopped. A run refused before its first sample (what :func:`simulate` raises
    as a ``ValueError``, e.g. a flat reference the controller refuses at t = 0) has
    ``diverged[i]`` True, ``diverged_time[i]`` NaN, no samples (all NaN) and the refusal in
    ``messages[i]``. ``thrust_stats[i]``, ``tension_stats[i]``, ``saturated_steps[i]``
    and ``first_saturation[i]`` are system i's tallies over every control sample (as in
    :class:`SimResult`), and ``warnings[i]`` lists what it hit, as :attr:`SimResult.warnings`
    does. With ``rotors``, ``rotor_thrust (N, M, k)`` (N, NaN-padded) and ``rotor_stats[i]``
    are as in :class:`SimResult` (``None`` and ``[]`` without). With ``diagnostics=True``,
    ``diagnostics`` is a :class:`Diagnostics` whose fields have the leading axes ``(N, M)``
    (NaN-padded like the other fields; ``None`` without). ``repr`` is one line,
    :meth:`summary` a few (one per system up to 20).
    """

    # ``warnings`` is built from the tallies when first read (``warn=True`` reads it at once):
    # N systems' messages are serial Python after the parallel runs, so a call with
    # ``warn=False`` whose warnings are never read does not pay for them. The dataclass's
    # ``__init__`` assigns the field through this property: None (the default) means "from
    # the tallies"; a list given (or assigned later) is kept as it is.
    @property
    def warnings(self) -> List[List[RunWarning]]:
        if self._warnings is None:
            self._warnings = [self._system_warnings(i) for i in range(len(self.final_error))]
        return self._warnings

    @warnings.setter
    def warnings(self, value) -> None:
        self._warnings = None if value is None else list(value)

    def _system_warnings(self, i: int) -> List[RunWarning]:
        stats = self.tension_stats[i] if self.tension_stats else {}
        thrust = self.thrust_stats[i] if self.thrust_stats else {}
        saturated = self.saturated_steps[i] if self.saturated_steps else 0
        rotors = self.rotor_stats[i] if self.rotor_stats else None
        if quiet_tallies(thrust, stats, saturated, rotors):
            # Nothing to warn about, from the tallies alone: N quiet systems cost a few
            # lookups each (serial Python after the parallel runs; issue 15's thread scaling).
            return []
        if stats and stats.get("samples"):
            # The tally decides (report.tension_warning): the recorded arrays are not read.
            t = tension = mode = np.empty(0)
        else:
            ok = np.isfinite(self.tension[i])
            t, tension, mode = self.t[ok], self.tension[i][ok], self.mode[i][ok]
        return run_warnings(thrust, stats, saturated, self.first_saturation[i] if self.first_saturation else None,
                            t, tension, mode, rotors)

    def __len__(self) -> int:
        return len(self.final_error)

    def __repr__(self) -> str:
        span = f"t = {self.t[0]:.4g}..{self.t[-1]:.4g} s" if len(self.t) else "no samples"
        return (f"ManyResult({report.plural(len(self), 'system')} x {report.plural(len(self.t), 'sample')}, "
                f"{span}, final error {self._error_range()}, {int(np.sum(self.diverged))} diverged, "
                f"{report.plural(sum(map(len, self.warnings)), 'warning')})")

    def _error_range(self) -> str:
        fe = np.asarray(self.final_error, dtype=float)
        fe = fe[np.isfinite(fe)]
        if not len(fe):
            return "n/a"
        return f"median {np.median(fe):.4g} m (min {fe.min():.4g}, max {fe.max():.4g})"

    def _summary_items(self) -> List[report.Item]:
        n_events = [len(e) for e in self.events]
        items = [("systems", f"{len(self)} x {len(self.t)} samples"
                             + (f", t = {self.t[0]:.4g}..{self.t[-1]:.4g} s" if len(self.t) else "")),
                 ("final error", self._error_range()),
                 ("diverged", f"{int(np.sum(self.diverged))}"),
                 ("events", f"{sum(n_events)} in {sum(1 for k in n_events if k)} systems")]
        if len(self) <= 20:
            for i in range(len(self)):
                low = report.min_tension(self.t, self.tension[i], self.mode[i])
                why = f"; {self.messages[i]}" if self.messages[i] else ""
                fe = self.final_error[i]
                items.append((f"system {i}", "final error " + (f"{fe:.4g} m" if np.isfinite(fe) else "n/a") + ", min tension "
                              + ("n/a" if low is None else f"{low[0]:.4g} N")
                              + f", slack {report.slack_time(self.t, self.mode[i]):.4g} s, "
                              + f"{report.plural(n_events[i], 'event')}, "
                              + f"{report.plural(len(self.warnings[i]), 'warning')}{why}"))
        return items

    def _warning_lines(self, most: int = 20) -> List[str]:
        lines = [f"system {i}: {w}" for i, ws in enumerate(self.warnings) for w in ws]
        return lines[:most] + ([f"... and {len(lines) - most} more"] if len(lines) > most else [])

    def summary(self) -> str:
        """What happened, in a few lines: final errors, divergences, events, one line per
        system (up to 20) and every warning with its system."""
        return report.text("ManyResult", self._summary_items(), self._warning_lines())

    def _repr_html_(self) -> str:
        return report.html_table("ManyResult", self._summary_items(), self._warning_lines())

    def to_dict(self) -> dict:
        """The result as a dict of its fields (``ManyResult(**d)`` rebuilds it), ``warnings``
        built."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}



def emit_many(result: ManyResult, stacklevel: int) -> None:
    """One Python warning per category for the whole batch: how many systems hit it and the
    first system's message."""
    first: dict = {}
    for i, ws in enumerate(result.warnings):
        for w in ws:
            first.setdefault(w.category, []).append((i, w))
    for category, hits in first.items():
        i, w = hits[0]
        warnings.warn(f"{len(hits)} of {len(result)} systems; system {i}: {w}", category, stacklevel=stacklevel + 1)


def simulate_many(params, controllers, initial_states, duration: float = 40.0,
                  dt: float = 1e-3, cable: str = "taut", threads: Optional[int] = None,
                  record_every: int = RUN_DEFAULTS["record_every"], envelope: float = RUN_DEFAULTS["envelope"],
                  restitution: float = RUN_DEFAULTS["restitution"],
                  warn: bool = True, rotors: Optional[_core.Rotors] = None,
                  wind: Optional[_core.Wind] = None, drag: Optional[_core.Drag] = None,
                  sensing: Optional[_core.Sensing] = None,
                  disturbance: Optional[_core.Disturbance] = None,
                  diagnostics: bool = False) -> ManyResult:
    """Runs N closed loops in parallel (rayon, GIL released), each exactly as
    :func:`offsetquad.simulate` would: the results are bit-identical to N single runs for
    any ``threads``.

    ``params`` and ``controllers`` are one (shared by every system) or a list of N;
    ``initial_states`` is ``(N, 24)`` (or ``(24,)``, shared). The controllers passed in are
    not changed: every system runs its own copy, starting from the initial memory (so the
    results do not depend on what the controllers did before). A shared controller has its
    flat feed-forward tabulated once for all the copies. Ctrl-C stops every run within
    ~0.1 s with :class:`SimulationInterrupted` carrying the partial :class:`ManyResult`.
    Controllers must be native (:class:`OffsetController`, :class:`ZeroOffsetController`,
    ...). Diverging runs do not raise: see ``diverged``. A bad start does, before any run
    is stepped: ``ValueError`` naming ``initial_states[i]`` (``initial_states`` when shared)
    for a row off the manifold, non-finite or outside ``|x_L| <= envelope``.
    ``threads=None`` uses every core. Memory: the states
    take ``N * (duration / dt / record_every) * 24 * 8`` bytes, so raise ``record_every``
    for big batches. With ``warn=True`` the systems' ``warnings`` are emitted as Python
    warnings, one per category for the whole batch (how many systems, the first one's
    message); ``warn=False`` only records them. ``rotors`` (one :class:`Rotors`, shared by
    every system), ``wind`` and ``drag`` as in :func:`offsetquad.simulate`; a Dryden wind
    gives system i the seed ``seed + i`` (its own stream, whatever the threads), and so does
    ``sensing``; ``disturbance`` (shared) as in :func:`offsetquad.simulate`.
    ``diagnostics=True`` records the controllers' internals per sample as
    :func:`offsetquad.simulate` does, in :attr:`ManyResult.diagnostics` (axes ``(N, M, ...)``).
    """
    as_choice("cable", cable, ("taut", "hybrid"))
    warn = as_bool("warn", warn)
    diagnostics = as_bool("diagnostics", diagnostics)
    check_params(params)
    check_restitution(restitution, cable)
    for i, c in enumerate(controllers if isinstance(controllers, (list, tuple)) else [controllers]):
        if callable(c) and not isinstance(c, _core.Controller):
            where = "controllers" if not isinstance(controllers, (list, tuple)) else f"controllers[{i}]"
            raise TypeError(f"{where} must be a native controller (OffsetController, ZeroOffsetController, "
                            f"...), got the Python callable {c!r}: simulate_many runs its systems without "
                            "the GIL; run a Python controller with oq.simulate")
    # Numbers go to the native conversion layer unconverted (no silent casts).
    try:
        raw = _core.simulate_many(params, controllers, initial_states, duration, dt,
                                  record_every, envelope, threads, cable, restitution, rotors, wind, drag, sensing,
                                  disturbance, diagnostics)
    except Exception as exc:
        # A Python trajectory's exception out of a run it stopped keeps its type and carries
        # every system's samples as `result`.
        attach_partial_result(exc, lambda raw: _many_result(raw)[0])
        raise
    result, interrupted = _many_result(raw)
    if warn:
        emit_many(result, stacklevel=2)
    if interrupted:
        t_end = float(np.nanmax(result.diverged_time)) if np.isfinite(result.diverged_time).any() else 0.0
        raise SimulationInterrupted(f"simulate_many interrupted at t = {t_end} s", t_end, result)
    return result


def _many_result(raw: dict) -> Tuple[ManyResult, bool]:
    """The :class:`ManyResult` of the core's record dict, and whether Ctrl-C stopped it."""
    if raw["diagnostics"] is not None:
        raw["diagnostics"] = Diagnostics(raw["diagnostics"])
    raw["events"] = [[Event(*e) for e in ev] for ev in raw["events"]]
    interrupted = raw.pop("interrupted", False)
    return ManyResult(**raw), interrupted


def check_params(params):
    """``params`` if it is one :class:`Params` or a sequence (list, tuple) of them;
    ``TypeError`` naming ``params`` otherwise (a bool or a float is not "a list of one")."""
    if isinstance(params, _core.Params):
        return params
    if isinstance(params, (str, bytes)) or not isinstance(params, Sequence):
        raise TypeError(f"params must be an oq.Params or a list of them, got "
                        f"{type(params).__name__} {params!r}")
    for i, p in enumerate(params):
        if not isinstance(p, _core.Params):
            raise TypeError(f"params[{i}] must be an oq.Params, got {type(p).__name__} {p!r}")
    return list(params)


def _check_rows(params, states: np.ndarray, name: str) -> None:
    """Checks every row of ``states`` (finite, on the manifold, a finite time derivative),
    naming the rows ``name[i]`` (the Batch's own argument, not the check's internal call)."""
    try:
        _core.derivative(params, states, 0.0, np.zeros(3))
    except ValueError as e:
        msg = str(e)
        big = re.match(r"derivative of system (\d+) must be finite", msg)
        if big:
            raise ValueError(f"{name}[{big[1]}] must be a state small enough for a finite time derivative "
                             f"(the derivative overflows: an entry is too large), got "
                             f"max |entry| {np.abs(states[int(big[1])]).max():g}") from None
        if msg.startswith("states["):
            raise ValueError(name + msg[len("states"):]) from None
        raise


def _frozen_view(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` that cannot be made writeable: its base is a read-only
    memoryview, not ``a`` (NumPy lets ``flags.writeable = True`` through whenever an array in
    the base chain is writeable). Same memory, no copy: each step's update shows through."""
    v = np.frombuffer(memoryview(a).toreadonly(), dtype=a.dtype).reshape(a.shape)
    return v


class Batch:
    """N taut systems stepped together in place, for your own loop.

    ``Batch(params, initial_states, threads=None)``: ``params`` is one :class:`Params` or a
    list of N, ``initial_states`` ``(N, 24)``. ``batch.step(thrust, moment, dt)`` advances
    every system by one RK4 step (``thrust`` scalar or ``(N,)`` N, ``moment`` ``(3,)`` or
    ``(N, 3)`` N m body), in parallel with the GIL released, writing into
    ``batch.states`` (a read-only view for you; no copy per step). Results are
    bit-identical to :func:`offsetquad.step` on each row, for any thread count.

    ``rotors`` (one :class:`Rotors`, shared): each step's ``(thrust, moment)`` is the command,
    mixed, limited and lagged exactly as in :func:`offsetquad.simulate` (the rotors start at
    the first step's command); the body receives the rotors' wrench. ``batch.rotor_thrust``
    ``(N, k)`` holds the actual rotor thrusts (N) after the last step (``None`` before the
    first), ``batch.rotor_saturated`` ``(N,)`` whether each system saturated in it.

    ``wind`` (:class:`Wind`; each system its own Dryden stream, seed + i, as in
    :func:`simulate_many`), ``drag`` (:class:`Drag`) and ``disturbance`` (:class:`Disturbance`,
    native terms, evaluated at ``batch.time``, the sum of the steps taken) act as in
    :func:`offsetquad.simulate`: a step of the batch is then the step of ``simulate`` with
    those options (:func:`offsetquad.step_external`), system by system, not threaded.
    """

    def __init__(self, params, initial_states, threads: Optional[int] = None, rotors=None,
                 wind=None, drag=None, disturbance=None) -> None:
        states = real_array("initial_states", initial_states, order="C", copy=True)
        if states.ndim != 2 or states.shape[1] != 24:
            raise shape_error("initial_states", "(N, 24)", states.shape)
        n = states.shape[0]
        plist = check_params(params)
        if not isinstance(plist, _core.Params) and len(plist) not in (1, n):
            raise ValueError(f"params must be one Params or a list of {n}, got {len(plist)}")
        if threads is not None:
            threads = _core.as_int("threads", threads, 1, 4096)
        # Checks every state (finite, on the manifold) once, up front.
        _check_rows(plist if isinstance(plist, _core.Params) else plist[0], states, "initial_states")
        self._params = plist
        self._states = states
        self._scratch = np.empty_like(states)   # each step is computed here first
        self._threads = threads
        self._view = _frozen_view(states)
        if rotors is not None and not isinstance(rotors, _core.Rotors):
            raise TypeError(f"rotors must be None or an oq.Rotors, got {type(rotors).__name__}")
        self._rotors = rotors
        self._external = None if wind is None and drag is None and disturbance is None else \
            _core.ExternalBatch(n, wind, drag, disturbance)
        self.rotor_thrust: Optional[np.ndarray] = None
        self.rotor_saturated: Optional[np.ndarray] = None
        self._time = 0.0

    @property
    def states(self) -> np.ndarray:
        """The current states ``(N, 24)``, a read-only view that each step updates."""
        return self._view

    # Copies (copy.copy, copy.deepcopy, pickle) are independent batches: their own states,
    # scratch and wind streams, and a `states` view of their own states (a copied view
    # would be a frozen snapshot, or writeable).
    def __getstate__(self) -> dict:
        if self._external is not None:
            raise TypeError("a Batch with wind, drag or a disturbance cannot be pickled (the state of "
                            "its wind streams is not serialisable); copy.deepcopy copies it")
        return self._state()

    def _state(self) -> dict:
        # The states copied under the step's borrow (never rows half stepped by another
        # thread); the scratch's contents are never read, so a copy gets a fresh one.
        state = self.__dict__.copy()
        del state["_view"]
        state["_states"] = _core.rows_copy(self._states)
        state["_scratch"] = np.empty_like(self._states)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update({"_time": 0.0, **state})     # (a pickle from before `time` counted)
        self._view = _frozen_view(self._states)

    def __deepcopy__(self, memo: dict) -> "Batch":
        new = Batch.__new__(Batch)
        memo[id(self)] = new
        new.__setstate__(copy.deepcopy(self._state(), memo))
        return new

    def __copy__(self) -> "Batch":
        return copy.deepcopy(self)

    @property
    def time(self) -> float:
        """The sum of the steps taken, s (0.0 before the first; a refused step adds nothing).
        With wind, drag or a disturbance it is the time they are evaluated at."""
        return self._time if self._external is None else self._external.time

    @property
    def params(self):
        """The parameters (one Params or the list)."""
        return self._params

    def __len__(self) -> int:
        return self._states.shape[0]

    def __repr__(self) -> str:
        shared = isinstance(self._params, _core.Params) or len(self._params) == 1
        return (f"Batch({report.plural(len(self), 'system')}, {'one shared Params' if shared else 'a Params each'}, "
                f"threads={self._threads})")

    def step(self, thrust, moment, dt: float) -> np.ndarray:
        """Advances every system by ``dt`` (s) with the inputs held; returns :attr:`states`.

        All or nothing: on a bad input, an overflowing step or Ctrl-C (``KeyboardInterrupt``)
        every state is left as it was."""
        if self._rotors is None and self._external is None:
            self._step_inplace(thrust, moment, dt)
            self._time += float(dt)
            return self._view
        n = len(self)
        f = np.ascontiguousarray(np.broadcast_to(real_array("thrust", thrust), (n,)))
        m = np.ascontiguousarray(np.broadcast_to(real_array("moment", moment), (n, 3)))
        fb, mb, rotor, sat = (f, m, None, None) if self._rotors is None else \
            _core.rotors_step(self._rotors, self.rotor_thrust, f, m, dt)
        if self._external is not None:
            self._external.step(self._params, self._states, fb, mb, dt)
            if self._rotors is None:
                return self._view
        else:
            self._step_inplace(fb, mb, dt)
            self._time += float(dt)
        self.rotor_thrust, self.rotor_saturated = rotor, np.asarray(sat)   # only after the step succeeded
        return self._view

    def _step_inplace(self, thrust, moment, dt) -> None:
        try:
            _core.step_inplace(self._params, self._states, thrust, moment, dt, self._threads, self._scratch)
        except ValueError as exc:
            # The batch's own arrays are borrowed: only another call on this batch holds them.
            if str(exc).startswith(("states must be writeable", "scratch must be writeable")):
                raise ValueError("the Batch is in use by another call (another Python thread): a Batch "
                                 "steps one call at a time; give each thread its own") from None
            raise

    def derivative(self, thrust, moment) -> np.ndarray:
        """Time derivatives ``(N, 24)`` at the current states (one shared Params only)."""
        return _core.derivative(self._shared_params(), self._states, thrust, moment)

    def tension(self, thrust, moment) -> np.ndarray:
        """Cable tensions ``(N,)`` (N) at the current states (one shared Params only)."""
        return _core.tension(self._shared_params(), self._states, thrust, moment)

    def set_states(self, states) -> None:
        """Replaces the states (same shape), checking them."""
        if states is not None and (not isinstance(states, np.ndarray) or np.may_share_memory(states, self._states)):
            # What may alias the batch's rows (its own view, a view of it, a list of its row
            # views) is read under the step's borrow: read while another thread steps the
            # batch, it would mix rows of two steps.
            try:
                states = _core.rows_copy(self._states, states)
            except (TypeError, ValueError) as exc:
                if str(exc).startswith("the Batch is in use"):
                    raise
                # Not convertible. Said without converting it again: a second read would be
                # outside the borrow (hostile trial helper-76).
                raise TypeError(f"states must be an array of real numbers, got {states!r} ({exc})") from None
        new = real_array("states", states)     # a copy: the caller's array is not kept
        if new.shape != self._states.shape:
            raise shape_error("states", str(self._states.shape), new.shape)
        _check_rows(self._shared_params() if isinstance(self._params, _core.Params) else self._params[0],
                    new, "states")
        _core.set_rows(self._states, new)     # refused while another thread steps the batch

    def _shared_params(self):
        if isinstance(self._params, _core.Params):
            return self._params
        if len(self._params) == 1:
            return self._params[0]
        raise ValueError("derivative/tension of a Batch need one shared Params; use oq.derivative per system")
