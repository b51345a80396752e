"""The exceptions of offsetquad.

Bad input raises the built-in ``ValueError`` or ``TypeError`` with a message that names the
argument, the value and what was expected. A simulation that diverges raises
:class:`DivergenceError`, which keeps what was computed up to then; one stopped by Ctrl-C
raises :class:`SimulationInterrupted` (a ``KeyboardInterrupt``), which keeps it too.
"""

from __future__ import annotations

from typing import Any, Callable, Optional


class OffsetQuadError(Exception):
    """Base class of the errors specific to offsetquad."""


class DivergenceError(OffsetQuadError, RuntimeError):
    """A simulation whose state became non-finite or left the sane envelope.

    Attributes
    ----------
    time : float
        Simulated time (s) of the first bad step.
    step : int
        Index of the first bad step.
    result : object or None
        Everything computed up to then (a ``SimResult`` for :func:`offsetquad.simulate`).
    """

    def __init__(self, message: str, time: float = float("nan"), step: int = -1,
                 result: Optional[Any] = None) -> None:
        super().__init__(message)
        self.time = float(time)
        self.step = int(step)
        self.result = result


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C (or another signal handler raising ``KeyboardInterrupt``) during a run.

    It is a ``KeyboardInterrupt``, so code that does not catch it stops as usual; code
    that does gets what was computed until then.

    Attributes
    ----------
    time : float
        Simulated time (s) reached.
    result : object or None
        The samples recorded until then (a ``SimResult`` for :func:`offsetquad.simulate`,
        a ``ManyResult`` for :func:`offsetquad.simulate_many`, whose interrupted runs are
        marked in ``diverged``/``messages``).
    """

    def __init__(self, message: str, time: float = float("nan"),
                 result: Optional[Any] = None) -> None:
        super().__init__(message)
        self.time = float(time)
        self.result = result


def attach_partial_result(exc: BaseException, make: Callable[[dict], Any]) -> None:
    """Gives a Python callback's exception out of a native run its partial result: the
    binding attaches the run's record dict as ``_offsetquad_record``
    (``rust/python/src/sim.rs``); this sets ``exc.result = make(record)`` and removes the raw dict. A no-op
    for any other exception."""
    partial = exc.__dict__.pop("_offsetquad_record", None)
    if partial is not None:
        exc.result = make(partial)  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------------------
# Warnings: what a finished run hit that a user should know (``SimResult.warnings``)
# ---------------------------------------------------------------------------------------

class OffsetQuadWarning(UserWarning):
    """Base class of the warnings of offsetquad: filter them all with
    ``warnings.filterwarnings("ignore", category=oq.OffsetQuadWarning)``."""


class ChatterWarning(OffsetQuadWarning):
    """The thrust command alternated up and down on consecutive samples (the paper
    variant's discrete-loop chatter; ``w2="estimate"`` removes it)."""


class NegativeThrustWarning(OffsetQuadWarning):
    """The controller commanded a negative thrust (no rotor pulls; ``thrust_limits``
    clamps it)."""


class SaturationWarning(OffsetQuadWarning):
    """The thrust was clamped to ``thrust_limits``."""


class SlackTensionWarning(OffsetQuadWarning):
    """The rigid cable's tension went negative: a real cable would have gone slack
    (``cable="hybrid"`` models it)."""


#: The warning categories by name (how a saved result keeps them).
WARNING_CATEGORIES = {c.__name__: c for c in (OffsetQuadWarning, ChatterWarning, NegativeThrustWarning,
                                              SaturationWarning, SlackTensionWarning)}


class RunWarning(str):
    """One entry of ``SimResult.warnings``: the message (a ``str``) with its ``category``
    (a subclass of :class:`OffsetQuadWarning`)."""

    category: type

    def __new__(cls, message: str, category: type = OffsetQuadWarning) -> "RunWarning":
        self = super().__new__(cls, message)
        self.category = category
        return self

    def __reduce__(self) -> Any:
        return (RunWarning, (str(self), self.category))
