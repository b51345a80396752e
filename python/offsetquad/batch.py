"""Many systems at once: :func:`simulate_many` (whole closed loops in parallel in Rust) and
:class:`Batch` (a stepping object for your own loop, stepped in place)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from . import _core
from .errors import SimulationInterrupted
from .sim import Event
from .state import real_array

__all__ = ["Batch", "ManyResult", "simulate_many"]


@dataclass
class ManyResult:
    """Stacked results of :func:`simulate_many` (leading axis N = number of systems).

    ``t (M,)``, ``states (N, M, 24)``, ``thrust (N, M)``, ``moment (N, M, 3)``,
    ``tension (N, M)``, ``desired (N, M, 3)``, ``load_error (N, M)``, ``mode (N, M)``,
    ``events`` (a list of N lists of :class:`Event`),
    ``final_error (N,)`` and ``final_error_std (N,)`` (over the last 5 s), ``diverged (N,)``
    and ``diverged_time (N,)`` (s; NaN where the run did not diverge). A diverged run's
    rows after its last good sample are NaN and its ``final_error`` is NaN; ``messages[i]``
    says why it stopped.
    """

    t: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    moment: np.ndarray
    tension: np.ndarray
    desired: np.ndarray
    load_error: np.ndarray
    mode: np.ndarray
    events: list
    final_error: np.ndarray
    final_error_std: np.ndarray
    diverged: np.ndarray
    diverged_time: np.ndarray
    messages: List[Optional[str]]

    def __len__(self) -> int:
        return len(self.final_error)

    def to_dict(self) -> dict:
        """The result as a dict of arrays."""
        return dict(self.__dict__)


def simulate_many(params, controllers, initial_states, duration: float = 40.0,
                  dt: float = 1e-3, cable: str = "taut", threads: Optional[int] = None,
                  record_every: int = 1, envelope: float = 1e4, restitution: float = 0.0) -> ManyResult:
    """Runs N closed loops in parallel (rayon, GIL released), each exactly as
    :func:`offsetquad.simulate` would: the results are bit-identical to N single runs for
    any ``threads``.

    ``params`` and ``controllers`` are one (shared by every system) or a list of N;
    ``initial_states`` is ``(N, 24)`` (or ``(24,)``, shared). The controllers passed in are
    not changed: every system runs its own copy, starting from the initial memory (so the
    results do not depend on what the controllers did before). A shared controller has its
    flat feed-forward tabulated once for all the copies. Ctrl-C stops every run within
    ~0.1 s with :class:`SimulationInterrupted` carrying the partial :class:`ManyResult`. Controllers must be
    native (:class:`OffsetController`, :class:`ZeroOffsetController`, ...). Diverging runs
    do not raise: see ``diverged``. ``threads=None`` uses every core. Memory: the states
    take ``N * (duration / dt / record_every) * 24 * 8`` bytes, so raise ``record_every``
    for big batches.
    """
    if cable not in ("taut", "hybrid"):
        raise ValueError(f"cable must be 'taut' or 'hybrid', got {cable!r}")
    # Numbers go to the native conversion layer unconverted (no silent casts).
    raw = _core.simulate_many(params, controllers, initial_states, duration, dt,
                              record_every, envelope, threads, cable, restitution)
    raw["events"] = [[Event(*e) for e in ev] for ev in raw["events"]]
    interrupted = raw.pop("interrupted", False)
    result = ManyResult(**raw)
    if interrupted:
        t_end = float(np.nanmax(result.diverged_time)) if np.isfinite(result.diverged_time).any() else 0.0
        raise SimulationInterrupted(f"simulate_many interrupted at t = {t_end} s", t_end, result)
    return result


class Batch:
    """N taut systems stepped together in place, for your own loop.

    ``Batch(params, initial_states, threads=None)``: ``params`` is one :class:`Params` or a
    list of N, ``initial_states`` ``(N, 24)``. ``batch.step(thrust, moment, dt)`` advances
    every system by one RK4 step (``thrust`` scalar or ``(N,)`` N, ``moment`` ``(3,)`` or
    ``(N, 3)`` N m body), in parallel with the GIL released, writing into
    ``batch.states`` (a read-only view for you; no copy per step). Results are
    bit-identical to :func:`offsetquad.step` on each row, for any thread count.
    """

    def __init__(self, params, initial_states, threads: Optional[int] = None) -> None:
        states = real_array("initial_states", initial_states, order="C", copy=True)
        if states.ndim != 2 or states.shape[1] != 24:
            raise ValueError(f"initial_states must have shape (N, 24), got shape {states.shape}")
        n = states.shape[0]
        plist = params if isinstance(params, _core.Params) else list(params)
        if not isinstance(plist, _core.Params) and len(plist) not in (1, n):
            raise ValueError(f"params must be one Params or a list of {n}, got {len(plist)}")
        if threads is not None:
            threads = _core.as_int("threads", threads, 1, 4096)
        # Checks every state (finite, on the manifold) once, up front.
        _core.derivative(plist if isinstance(plist, _core.Params) else plist[0], states, 0.0, np.zeros(3))
        self._params = plist
        self._states = states
        self._scratch = np.empty_like(states)   # each step is computed here first
        self._threads = threads
        self._view = states.view()
        self._view.flags.writeable = False

    @property
    def states(self) -> np.ndarray:
        """The current states ``(N, 24)``, a read-only view that each step updates."""
        return self._view

    @property
    def params(self):
        """The parameters (one Params or the list)."""
        return self._params

    def __len__(self) -> int:
        return self._states.shape[0]

    def step(self, thrust, moment, dt: float) -> np.ndarray:
        """Advances every system by ``dt`` (s) with the inputs held; returns :attr:`states`.

        All or nothing: on a bad input, an overflowing step or Ctrl-C (``KeyboardInterrupt``)
        every state is left as it was."""
        _core.step_inplace(self._params, self._states, thrust, moment, dt, self._threads,
                           self._scratch)
        return self._view

    def derivative(self, thrust, moment) -> np.ndarray:
        """Time derivatives ``(N, 24)`` at the current states (one shared Params only)."""
        return _core.derivative(self._shared_params(), self._states, thrust, moment)

    def tension(self, thrust, moment) -> np.ndarray:
        """Cable tensions ``(N,)`` (N) at the current states (one shared Params only)."""
        return _core.tension(self._shared_params(), self._states, thrust, moment)

    def set_states(self, states) -> None:
        """Replaces the states (same shape), checking them."""
        new = real_array("states", states)
        if new.shape != self._states.shape:
            raise ValueError(f"states must have shape {self._states.shape}, got shape {new.shape}")
        _core.derivative(self._shared_params() if isinstance(self._params, _core.Params) else self._params[0],
                         np.ascontiguousarray(new), 0.0, np.zeros(3))
        self._states[...] = new

    def _shared_params(self):
        if isinstance(self._params, _core.Params):
            return self._params
        if len(self._params) == 1:
            return self._params[0]
        raise ValueError("derivative/tension of a Batch need one shared Params; use oq.derivative per system")
