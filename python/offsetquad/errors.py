"""The exceptions of offsetquad.

Bad input raises the built-in ``ValueError`` or ``TypeError`` with a message that names the
argument, the value and what was expected. A simulation that diverges raises
:class:`DivergenceError`, which keeps what was computed up to then; one stopped by Ctrl-C
raises :class:`SimulationInterrupted` (a ``KeyboardInterrupt``), which keeps it too.
"""

from __future__ import annotations

from typing import Any, Optional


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
