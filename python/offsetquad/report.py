"""Short text and HTML accounts of results (``SimResult.summary()``, ``_repr_html_``), and
the Python warnings a run emits (:func:`emit`)."""

from __future__ import annotations

import html
import warnings
from typing import Any, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from .errors import RunWarning, SlackTensionWarning

#: One line of a summary: (label, text).
Item = Tuple[str, str]


def plural(n: int, word: str) -> str:
    """``"1 event"``, ``"3 events"``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def at(time: Optional[float]) -> str:
    """``" (first at t = 1.23 s)"``, or nothing without a time."""
    return "" if time is None else f" (first at t = {time:.4g} s)"


def slack_time(t: np.ndarray, mode: np.ndarray) -> float:
    """Time (s) spent slack: the sample intervals ``[t_i, t_i+1)`` that start slack."""
    t, mode = np.asarray(t, dtype=float), np.asarray(mode)
    if len(t) < 2:
        return 0.0
    return float(np.sum(np.diff(t)[mode[:-1] == 1]))


def min_tension(t: np.ndarray, tension: np.ndarray, mode: np.ndarray) -> Optional[Tuple[float, float]]:
    """The least tension (N) of the taut samples and its time (s); None without taut samples."""
    taut = np.asarray(mode) == 0
    if not len(t) or not taut.any():
        return None
    i = int(np.argmin(np.where(taut, tension, np.inf)))
    return float(tension[i]), float(t[i])


def tension_warning(t: np.ndarray, tension: np.ndarray, mode: np.ndarray,
                    stats: Optional[dict] = None) -> List[RunWarning]:
    """The :class:`SlackTensionWarning` of a run whose rigid cable's tension went negative.
    ``stats`` (``SimResult.tension_stats``: every control sample, not only the recorded ones)
    is used when given; otherwise the recorded samples."""
    if stats and stats.get("samples"):
        low = (stats["min"], stats["min_time"])
    else:
        low = min_tension(t, tension, mode)
    if low is None or low[0] >= 0.0:
        return []
    return [RunWarning(f"the rigid cable's tension went negative (min {low[0]:.3g} N at t = {low[1]:.4g} s): "
                       "a real cable goes slack there; cable='hybrid' models it", SlackTensionWarning)]


def text(title: str, items: Sequence[Item], warnings_: Iterable[str]) -> str:
    """A plain-text summary: the title, one ``label: text`` line per item, the warnings."""
    width = max((len(k) for k, _ in items), default=0)
    lines = [title] + [f"  {k + ':':{width + 1}s} {v}" for k, v in items]
    lines += [f"  warning: {w}" for w in warnings_]
    return "\n".join(lines)


def html_table(title: str, items: Sequence[Item], warnings_: Iterable[str]) -> str:
    """The same as :func:`text`, as an HTML table (for notebooks)."""
    rows = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td style='text-align:left'>"
                   f"{html.escape(v)}</td></tr>" for k, v in items)
    rows += "".join(f"<tr><th style='text-align:left'>warning</th><td style='text-align:left'>"
                    f"{html.escape(w)}</td></tr>" for w in warnings_)
    return f"<div><strong>{html.escape(title)}</strong><table>{rows}</table></div>"


def emit(entries: Iterable[Any], stacklevel: int) -> None:
    """``warnings.warn`` each entry of a result's ``warnings`` with its category
    (``stacklevel`` counted from the caller of this function)."""
    for w in entries:
        category = getattr(w, "category", None) or UserWarning
        warnings.warn(str(w), category, stacklevel=stacklevel + 1)
