"""Plots of closed-loop runs: the figures of the paper (Fig. 3-5) and diagnostics.

Every function takes results of :func:`offsetquad.simulate` (an object with attributes, or
its ``.to_dict()``), returns the :class:`matplotlib.figure.Figure` and, with ``save=path``,
also writes it. Units are SI: positions in m, times in s, forces in N. World frame, z up.
Functions that need the plant parameters take them from the result (``res.params``, set by
:func:`offsetquad.simulate` and :func:`offsetquad.load_result`) unless ``p`` is given.

:func:`plot_overview` draws everything about one run on one page; :func:`plot_compare`
overlays several runs.

Matplotlib falls back to the non-interactive Agg backend when there is no display, so these
functions work on headless machines and in tests. Figures are made with ``pyplot`` (so they
show in notebooks and ``plt.show()``); close them with ``plt.close(fig)`` in loops.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Mapping, Optional, Sequence, Union

import matplotlib

if (sys.platform.startswith("linux") and "matplotlib.pyplot" not in sys.modules
        and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
    matplotlib.use("Agg")   # headless: never try a GUI backend

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from .files import save_figure  # noqa: E402
from .sim import FINAL_WINDOW  # noqa: E402
from .sim import final_error as _final_error  # noqa: E402
from .sim import final_window as _final_window

__all__ = [
    "plot_snapshots_3d", "plot_top_view", "plot_final_error_vs_frequency", "plot_errors",
    "plot_tension", "plot_rigid_vs_hybrid", "plot_dt_convergence", "quad_positions",
    "final_window", "plot_overview", "plot_tracking", "plot_inputs", "plot_compare",
]

PathLike = Union[str, "os.PathLike[str]"]

EXECUTED = "tab:blue"     # the paper: executed motion in blue, desired in red
DESIRED = "tab:red"
SLACK_SHADE = dict(color="tab:orange", alpha=0.25, lw=0)


# ---------------------------------------------------------------------------------------
# Access to result fields (attribute objects and dicts alike)
# ---------------------------------------------------------------------------------------

def _field(res: Any, name: str, default: Any = None) -> Any:
    if isinstance(res, Mapping):
        return res.get(name, default)
    return getattr(res, name, default)


def _array(res: Any, name: str) -> np.ndarray:
    value = _field(res, name)
    if value is None:
        raise ValueError(f"result has no field {name!r}; expected a result of "
                         "offsetquad.simulate (or its to_dict())")
    return np.asarray(value, dtype=float)


def _mode(res: Any) -> np.ndarray:
    """Cable mode per sample: 0 taut, 1 slack (all taut if the result has no ``mode``)."""
    mode = _field(res, "mode")
    n = len(_array(res, "t"))
    return np.zeros(n, dtype=int) if mode is None else np.asarray(mode, dtype=int)


def _rotations(states: np.ndarray) -> np.ndarray:
    """(N, 3, 3) body-to-world rotations from rows ``states[:, 12:21]`` (row-major)."""
    return states[:, 12:21].reshape(-1, 3, 3)


def _params(res: Any, p: Any = None, what: str = "this plot") -> Any:
    """``p`` if given, else the result's own ``params``; a ValueError naming ``what`` if neither."""
    p = p if p is not None else _field(res, "params")
    if p is None:
        raise ValueError(f"{what} needs the plant parameters: the result has no params "
                         "(run it through oq.simulate or load it with oq.load_result), so pass p=")
    return p


def quad_positions(res: Any, p: Any = None) -> np.ndarray:
    """Quadrotor CoM positions x_Q (N, 3), world, m.

    Computed from the states and the parameters ``p`` (default: ``res.params``; taut rows:
    ``x_Q = x_L - L q - R r``; slack rows carry x_Q in entries 6:9), or taken from a
    ``quad_position`` entry of a dict result.
    """
    if isinstance(res, Mapping) and res.get("quad_position") is not None:
        return np.asarray(res["quad_position"], dtype=float)
    if p is None and not isinstance(res, Mapping) and getattr(res, "params", None) is not None:
        return np.asarray(res.quad_position, dtype=float)   # SimResult: the core's x_Q
    p = _params(res, p, "quad_positions")
    states = _array(res, "states")
    R = _rotations(states)
    taut = (states[:, 0:3] - p.cable_length * states[:, 6:9]
            - R @ np.asarray(p.offset, dtype=float))
    return np.where((_mode(res) == 1)[:, None], states[:, 6:9], taut)


def final_window(res: Any, last: float = FINAL_WINDOW) -> np.ndarray:
    """Boolean mask of the samples in the last ``last`` seconds of the run (t >= t_end - last),
    the window of the paper's final error (:func:`offsetquad.sim.final_window`)."""
    return _final_window(_array(res, "t"), last)


def _slack_intervals(t: np.ndarray, mode: np.ndarray):
    """(start, end) times, s, of the maximal runs of samples with mode == 1."""
    slack = np.asarray(mode) == 1
    if not slack.any():
        return []
    edges = np.diff(np.concatenate([[0], slack.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(t[a], t[min(b, len(t) - 1)]) for a, b in zip(starts, ends)]


def _shade_slack(ax, t, mode, label: Optional[str] = "slack") -> None:
    for i, (a, b) in enumerate(_slack_intervals(t, mode)):
        ax.axvspan(a, b, label=label if i == 0 else None, **SLACK_SHADE)


def _finish(fig: Figure, save: Optional[PathLike], dpi: int = 120) -> Figure:
    if save is not None:
        save_figure(fig, save, dpi=dpi, bbox_inches="tight")
    return fig


def _label_final_error(res: Any, last: float = FINAL_WINDOW) -> str:
    fe = _field(res, "final_error")
    if fe is None:
        fe = _final_error(_array(res, "t"), _array(res, "load_error"), last)[0]
    return f"final error {fe:.3g} m"


# ---------------------------------------------------------------------------------------
# Fig. 3: snapshots in 3-D
# ---------------------------------------------------------------------------------------

def _draw_quadrotor(ax, x_q, R, r, x_l, arm: float, scale: float, color: str) -> None:
    """One snapshot: the X-frame body (two arms along body (±1, ±1, 0)/√2, length ``arm``
    each side) and its body z-axis, the offset arm CoM -> suspension point S, the cable
    S -> load. The body and the offset arm are drawn ``scale`` times their size."""
    c = np.sqrt(0.5)
    for d in (np.array([c, c, 0.0]), np.array([c, -c, 0.0])):
        a, b = x_q - scale * arm * (R @ d), x_q + scale * arm * (R @ d)
        ax.plot(*np.column_stack([a, b]), color=color, lw=1.6)
    up = x_q + scale * 0.5 * arm * R[:, 2]
    ax.plot(*np.column_stack([x_q, up]), color=color, lw=0.8)
    s_pt = x_q + scale * (R @ r)
    ax.plot(*np.column_stack([x_q, s_pt]), color="tab:green", lw=2.0)
    ax.plot(*np.column_stack([s_pt, x_l]), color="0.35", lw=0.8)
    ax.scatter(*x_l, color="k", s=8)


def _place_labels(ax, labels, near: float = 1.2) -> None:
    """Writes each ``(point, time)`` label at its 3-D point; snapshots closer than ``near``
    (m) to an earlier one (the same place on a periodic path) share its label
    (``"2.86, 10, 20 s"``) instead of overprinting it."""
    groups: list = []
    for at, ts in labels:
        for g in groups:
            if np.linalg.norm(g[0] - at) < near:
                g[1].append(ts)
                break
        else:
            groups.append((at, [ts]))
    for at, times in groups:
        ax.text(*at, ", ".join(f"{x:.3g}" for x in times) + " s", fontsize=7, ha="center",
                va="bottom", color="0.2", bbox=dict(fc="white", ec="none", alpha=0.75, pad=0.6))


def plot_snapshots_3d(res: Any, p: Any = None, times: Optional[Sequence[float]] = None,
                      n_snapshots: int = 9, until: Optional[float] = None,
                      arm: float = 0.175, scale: float = 2.0, ax=None,
                      title: Optional[str] = None,
                      save: Optional[PathLike] = None) -> Figure:
    """Fig. 3 of the paper: the executed load path (blue), the desired one (red), snapshots
    of the quadrotor at fixed times and a star at the initial load position.

    Parameters
    ----------
    res : simulation result
        Needs ``t`` (s), ``states`` (N, 24), ``desired`` (N, 3) x_L^d (m); uses
        ``quad_position`` (m) and ``mode`` when present.
    p : offsetquad.Params, optional
        The plant parameters (cable length L, offset r in the body frame, m); default
        ``res.params``.
    times : sequence of float, optional
        Snapshot times, s; default ``n_snapshots`` times spread over the first half of the
        run (where the motion converges), the last at its end.
    until : float, optional
        Draw the paths only up to this time, s (default: the whole run).
    arm : float
        Drawn rotor-arm half-length, m (the paper's airframe has none; 0.175 m is typical).
    scale : float
        Drawing magnification of the airframe and of the offset arm (green) so that the
        5 cm offset is visible at the 6 m scale of the circle; the cable (grey) is drawn
        from the magnified suspension point to the load.
    ax : mpl_toolkits.mplot3d.Axes3D, optional
        Axes to draw in; a new figure otherwise.

    Each snapshot is labelled with its time (s); snapshots at nearly the same place share
    one label.
    """
    p = _params(res, p, "plot_snapshots_3d")
    t, states = _array(res, "t"), _array(res, "states")
    x_l, x_d = states[:, 0:3], _array(res, "desired")
    x_q, mode, R = quad_positions(res, p), _mode(res), _rotations(states)
    if until is not None:
        keep = t <= until + 1e-9
        t, states, x_l, x_d, x_q, mode, R = (a[keep] for a in (t, states, x_l, x_d, x_q,
                                                                 mode, R))
    r = np.asarray(p.offset, dtype=float)
    if times is None:
        times = list(np.linspace(t[0], t[0] + 0.5 * (t[-1] - t[0]), n_snapshots - 1))
        times.append(t[-1])
    if ax is None:
        fig = plt.figure(figsize=(7.5, 6.5))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    ax.plot(*x_d.T, color=DESIRED, lw=1.2, label="desired load path $x_L^d$")
    ax.plot(*x_l.T, color=EXECUTED, lw=1.0, label="executed load path $x_L$")
    labels = []
    for ts in times:
        i = int(np.clip(np.searchsorted(t, ts), 0, len(t) - 1))
        _draw_quadrotor(ax, x_q[i], R[i], r, x_l[i], arm, scale,
                        color="tab:purple" if mode[i] == 1 else "k")
        labels.append((x_q[i] + np.array([0.0, 0.0, 0.25 + scale * arm * 0.5]), t[i]))
    ax.scatter(*x_l[0], marker="*", s=180, color="gold", edgecolor="k", zorder=5,
               label="initial load position")
    ax.plot([], [], color="tab:green", lw=2, label=f"offset arm r (×{scale:g})")
    ax.plot([], [], color="0.35", lw=0.8, label="cable")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    pts = np.vstack([x_l, x_d, x_q])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(np.max(hi - lo)) / 2 + 0.3
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(lo[2] - 0.3, hi[2] + 0.3)
    try:
        ax.set_box_aspect((1, 1, max((hi[2] - lo[2] + 0.6) / (2 * span), 0.25)))
    except AttributeError:  # pragma: no cover - matplotlib < 3.3
        pass
    _place_labels(ax, labels)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or f"load tracking, {len(times)} snapshots (labelled with t); "
                 f"{_label_final_error(res)}", fontsize=9)
    return _finish(fig, save)


# ---------------------------------------------------------------------------------------
# Fig. 4: top view of the last seconds
# ---------------------------------------------------------------------------------------

def plot_top_view(results: Mapping[str, Any], last: float = FINAL_WINDOW, magnify: float = 1.0,
                  title: Optional[str] = None, save: Optional[PathLike] = None) -> Figure:
    """Fig. 4 of the paper: x-y of the load over the last ``last`` seconds (blue) against the
    desired path (red), one panel per result.

    Parameters
    ----------
    results : dict label -> result
        Results with ``t`` (s), ``states`` (N, 24) and ``desired`` (N, 3), m.
    last : float
        Length of the final window, s (the paper's final error uses 5 s).
    magnify : float
        Draws ``x_L^d + magnify (x_L - x_L^d)``: 1 is the true path; larger values make
        millimetre errors visible at the 3 m radius (the title says so).
    """
    if not results:
        raise ValueError("results must hold at least one labelled result, got none")
    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.4), squeeze=False)
    for ax, (label, res) in zip(axes[0], results.items()):
        w = final_window(res, last)
        x_l, x_d = _array(res, "states")[w, 0:3], _array(res, "desired")[w]
        shown = x_d + magnify * (x_l - x_d)
        ax.plot(x_d[:, 0], x_d[:, 1], color=DESIRED, lw=2.0, label="desired")
        ax.plot(shown[:, 0], shown[:, 1], color=EXECUTED, lw=1.0,
                label="executed" + (f" (error ×{magnify:g})" if magnify != 1 else ""))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{label}\n{_label_final_error(res, last)}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(title or f"top view, last {last:g} s", fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


# ---------------------------------------------------------------------------------------
# Fig. 5: final error against the orbit frequency
# ---------------------------------------------------------------------------------------

def _mean_std(entry: Any):
    if isinstance(entry, Mapping):
        mean, std = entry["mean"], entry.get("std")
    elif isinstance(entry, tuple) and len(entry) == 2:
        mean, std = entry
    else:
        mean, std = entry, None
    mean = np.asarray(mean, dtype=float)
    std = np.zeros_like(mean) if std is None else np.asarray(std, dtype=float)
    return mean, std


def plot_final_error_vs_frequency(freqs: Sequence[float], table: Mapping[str, Any],
                                  log: bool = False,
                                  reference: Optional[Mapping[str, Any]] = None,
                                  styles: Optional[Mapping[str, Mapping[str, Any]]] = None,
                                  title: Optional[str] = None, ax=None,
                                  save: Optional[PathLike] = None) -> Figure:
    """Fig. 5 of the paper: final load-position error (mean ‖e_x‖ over the last 5 s, m)
    against the orbit frequency f (Hz), error bars ± its standard deviation over that window.

    Parameters
    ----------
    freqs : sequence of float
        Orbit frequencies, Hz (the x axis, shared by every curve).
    table : dict label -> (mean, std) | {"mean": ..., "std": ...} | mean
        Per curve, arrays of the same length as ``freqs``, m. NaN (a diverged run) is left
        out of the curve.
    log : bool
        Logarithmic error axis (needed once the exact variant, ~1e-6 m, is on the plot);
        lower error bars are clipped at the axis.
    reference : dict label -> (freqs, values) or (freqs, values, style), optional
        Points to mark for comparison (e.g. the paper's numbers), drawn as open stars;
        ``style`` updates the keyword arguments of :meth:`~matplotlib.axes.Axes.plot`.
    styles : dict label -> dict, optional
        Extra keyword arguments of :meth:`~matplotlib.axes.Axes.errorbar` per curve
        (``color``, ``ls``, ``marker``, ...).
    """
    f = np.asarray(freqs, dtype=float)
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
    else:
        fig = ax.figure
    markers = "osD^v<>ph"
    for k, (label, entry) in enumerate(table.items()):
        mean, std = _mean_std(entry)
        if mean.shape != f.shape:
            raise ValueError(f"table[{label!r}] has {mean.size} values, expected "
                             f"{f.size} (one per frequency)")
        ok = np.isfinite(mean)
        if log:
            ok &= mean > 0
            lower = np.minimum(std, mean * (1 - 1e-3))   # keep the bar above zero
        else:
            lower = std
        style = dict(marker=markers[k % 9], ms=5, capsize=3, lw=1.2)
        style.update((styles or {}).get(label, {}))
        ax.errorbar(f[ok], mean[ok], yerr=[lower[ok], std[ok]], label=label, **style)
    for label, ref in (reference or {}).items():
        style = dict(ls="none", marker="*", ms=11, mfc="none")
        style.update(ref[2] if len(ref) > 2 else {})
        ax.plot(np.atleast_1d(ref[0]), np.atleast_1d(ref[1]), label=label, **style)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("orbit frequency f [Hz]")
    ax.set_ylabel("final load position error [m]")
    ax.grid(alpha=0.3, which="both" if log else "major")
    ax.legend(fontsize=8)
    ax.set_title(title or "final error (mean over the last 5 s, bars: ± std)", fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


# ---------------------------------------------------------------------------------------
# Diagnostics over time
# ---------------------------------------------------------------------------------------

def _extra_error_series(res: Any):
    """Error series the result carries besides load_error: fields ``e_*`` of shape (N,) or
    (N, 3), at the top level or in a dict ``errors``."""
    n = len(_array(res, "t"))
    found = {}
    sources = [res.to_dict() if hasattr(res, "to_dict") else res]
    nested = _field(res, "errors")
    if isinstance(nested, Mapping):
        sources.append(nested)
    for src in sources:
        items = src.items() if isinstance(src, Mapping) else ()
        for key, value in items:
            if not (isinstance(key, str) and key.startswith("e_")) or key in found:
                continue
            arr = np.asarray(value, dtype=float) if value is not None else None
            if arr is None or arr.shape[:1] != (n,):
                continue
            found[key] = arr if arr.ndim == 1 else np.linalg.norm(arr.reshape(n, -1), axis=1)
    return found


def plot_errors(res: Any, title: Optional[str] = None,
                save: Optional[PathLike] = None) -> Figure:
    """Tracking errors over time.

    Panels: ‖e_x‖ = ‖x_L − x_L^d‖ (m, log scale) with the final-error window marked; the
    components of e_x (m); and the attitudes: the cable angle from the downward vertical
    and the quadrotor tilt (angle of b3 from e3), deg, from the states, plus the norms of any
    other ``e_*`` series the result carries (e_q, e_R, ... dimensionless). Slack intervals
    are shaded.
    """
    t, states, err = _array(res, "t"), _array(res, "states"), _array(res, "load_error")
    mode = _mode(res)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    ax = axes[0]
    ax.semilogy(t, np.maximum(err, 1e-16), color=EXECUTED, lw=1.0, label="‖e_x‖")
    w = final_window(res)
    ax.axvspan(t[w][0], t[-1], color="0.9", lw=0, label="final-error window")
    ax.set_ylabel("‖e_x‖ [m]")
    ax.set_title(title or f"load position error; {_label_final_error(res)}", fontsize=10)

    desired = _field(res, "desired")
    if desired is not None:
        e = states[:, 0:3] - np.asarray(desired, dtype=float)
        for k, name in enumerate("xyz"):
            axes[1].plot(t, e[:, k], lw=1.0, label=f"$e_{{x,{name}}}$")
    axes[1].set_ylabel("e_x components [m]")
    axes[1].axhline(0.0, color="k", lw=0.5)

    ax = axes[2]
    R = _rotations(states)
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
    ax.plot(t, tilt, lw=1.0, label="quadrotor tilt ∠(b3, e3) [deg]")
    taut = mode == 0
    q_z = np.where(taut, states[:, 8], np.nan)
    ax.plot(t, np.degrees(np.arccos(np.clip(-q_z, -1, 1))), lw=1.0,
            label="cable angle ∠(q, −e3) [deg]")
    ax.set_ylabel("angle [deg]")
    extra = _extra_error_series(res)
    if extra:
        ax2 = ax.twinx()
        for key, series in extra.items():
            ax2.semilogy(t, np.maximum(series, 1e-16), lw=0.8, ls="--", label=f"‖{key}‖")
        ax2.set_ylabel("other errors (norm)")
        ax2.legend(fontsize=7, loc="center right")
    for a in axes:
        _shade_slack(a, t, mode)
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return _finish(fig, save)


def _events(res: Any, kind: str):
    """Event times, s, of one kind; events are ``oq.Event`` or the ``(time, kind, impulse)``
    tuples of ``to_dict()``."""
    out = []
    for e in _field(res, "events") or []:
        t, k = (e[0], e[1]) if isinstance(e, (tuple, list)) else (e.time, e.kind)
        if k == kind:
            out.append(float(t))
    return out


#: With more events than this, events are drawn as ticks on the top edge, not full lines.
MAX_EVENT_LINES = 12


def _mark_events(ax, res: Any, window: Optional[Sequence[float]] = None) -> None:
    """Slack (▼) and taut (▲) events: dotted/dashed lines when few, else ticks along the
    top edge of the axes (with head room above the data, so that a burst of events does
    not hide the curve). ``window``: only the events in it."""
    slack, taut = _events(res, "slack"), _events(res, "taut")
    if window is not None:
        slack, taut = ([e for e in ev if window[0] <= e <= window[1]] for ev in (slack, taut))
    if len(slack) + len(taut) <= MAX_EVENT_LINES:
        for kind, times, style in (("slack", slack, ":"), ("taut", taut, "--")):
            for i, ev in enumerate(times):
                ax.axvline(ev, color="0.4", ls=style, lw=0.7,
                           label=f"{kind} event" if i == 0 else None)
        return
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.12 * (hi - lo))
    trans = ax.get_xaxis_transform()
    for kind, times, y, marker, color in (("slack", slack, 0.975, "v", "tab:orange"),
                                          ("taut", taut, 0.935, "^", "tab:purple")):
        if times:
            ax.plot(times, np.full(len(times), y), ls="none", marker=marker, ms=4, color=color,
                    transform=trans, label=f"{len(times)} {kind} events")


def _event_zoom(res: Any, t: np.ndarray, span: float = 1.0):
    """(t0, t1), ``span`` s long, around the densest burst of events (the window that holds
    the most events), or None without events."""
    ev = np.sort(np.asarray(_events(res, "slack") + _events(res, "taut"), dtype=float))
    if not ev.size or len(t) < 2:
        return None
    counts = np.searchsorted(ev, ev + 0.7 * span, side="right") - np.arange(ev.size)
    t0 = max(t[0], ev[int(np.argmax(counts))] - 0.15 * span)
    return t0, min(t[-1], t0 + span)


def plot_tension(res: Any, zoom: Union[bool, Sequence[float]] = True, title: Optional[str] = None,
                 save: Optional[PathLike] = None) -> Figure:
    """Cable tension T and thrust f over time, N, slack intervals (``res.mode == 1``)
    shaded and slack/taut events marked (as lines when there are at most
    :data:`MAX_EVENT_LINES`, else as ticks on the top edge). A negative T of a rigid-cable run
    is where a real cable would go slack.

    ``zoom``: a third panel with T over ``(t0, t1)`` (s); ``True`` (default) picks the
    1 s around the densest burst of events (no panel without events), ``False`` draws none.
    """
    t, tension, thrust = _array(res, "t"), _array(res, "tension"), _array(res, "thrust")
    mode = _mode(res)
    window = _event_zoom(res, t) if zoom is True else (None if zoom is False else tuple(zoom))
    rows = 3 if window else 2
    fig = plt.figure(figsize=(7.5, 2.75 * rows))
    gs = fig.add_gridspec(rows, 1)
    axes = [fig.add_subplot(gs[0])]
    axes.append(fig.add_subplot(gs[1], sharex=axes[0]))
    axes[0].plot(t, tension, color="tab:brown", lw=1.0, label="tension T")
    axes[0].set_ylabel("T [N]")
    axes[1].plot(t, thrust, color="tab:blue", lw=1.0, label="thrust f")
    axes[1].set_ylabel("f [N]")
    if window:
        z = fig.add_subplot(gs[2])
        keep = (t >= window[0]) & (t <= window[1])
        z.plot(t[keep], tension[keep], color="tab:brown", lw=1.0, marker=".", ms=2,
               label=f"T, {window[0]:.3g}..{window[1]:.3g} s")
        z.set_xlim(*window)
        z.set_ylabel("T [N] (zoom)")
        axes[0].axvspan(*window, color="0.85", lw=0, zorder=0, label="zoom below")
        axes.append(z)
    for i, a in enumerate(axes):
        _shade_slack(a, t, mode)
        _mark_events(a, res, window if i == 2 else None)
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    for a in (axes[0], axes[-1]):
        a.axhline(0.0, color="k", lw=0.6)
    axes[-1].set_xlabel("t [s]")
    n_slack = len(_events(res, "slack"))
    axes[0].set_title(title or f"tension and thrust; min T {np.min(tension):.3g} N, "
                      f"{n_slack} slack event(s)", fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


def plot_rigid_vs_hybrid(res_rigid: Any, res_hybrid: Any, title: Optional[str] = None,
                         save: Optional[PathLike] = None) -> Figure:
    """The same run with a rigid cable (``cable="taut"``) and with a cable that can go slack
    (``cable="hybrid"``): load error (m, log), tension (N), thrust (N) over time; the
    hybrid run's slack intervals shaded."""
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    runs = (("rigid cable", res_rigid, "tab:blue", "-"),
            ("hybrid cable", res_hybrid, "tab:red", "--"))
    for label, res, color, ls in runs:
        t = _array(res, "t")
        axes[0].semilogy(t, np.maximum(_array(res, "load_error"), 1e-16), color=color, ls=ls,
                         lw=1.0, label=f"{label}: {_label_final_error(res)}")
        axes[1].plot(t, _array(res, "tension"), color=color, ls=ls, lw=1.0, label=label)
        axes[2].plot(t, _array(res, "thrust"), color=color, ls=ls, lw=1.0, label=label)
    t_h = _array(res_hybrid, "t")
    for a in axes:
        _shade_slack(a, t_h, _mode(res_hybrid), label="slack (hybrid)")
        _mark_events(a, res_hybrid)
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    axes[1].axhline(0.0, color="k", lw=0.6)
    axes[0].set_ylabel("‖e_x‖ [m]")
    axes[1].set_ylabel("tension T [N]")
    axes[2].set_ylabel("thrust f [N]")
    axes[2].set_xlabel("t [s]")
    n_s, n_t = len(_events(res_hybrid, "slack")), len(_events(res_hybrid, "taut"))
    axes[0].set_title(title or f"rigid vs hybrid cable ({n_s} slack, {n_t} taut events)",
                      fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


# ---------------------------------------------------------------------------------------
# Convergence in the step size
# ---------------------------------------------------------------------------------------

#: How far (a factor) below the data :func:`plot_dt_convergence` draws its guide line.
GUIDE_OFFSET = 2.0


def plot_dt_convergence(dts: Sequence[float], errors: Sequence[float], order: float = 2.0,
                        label: str = "final error", color: Optional[str] = None,
                        title: Optional[str] = None, ax=None,
                        save: Optional[PathLike] = None) -> Figure:
    """Log-log plot of a residual (m) against the step size dt (s, shown in ms), with a
    dt^``order`` guide line (dashed, :data:`GUIDE_OFFSET` times below the smallest-dt point,
    so that it stays visible) and the least-squares slope in the legend. Call it again with the same ``ax`` to add curves.

    ``dts`` and ``errors`` are equally long; non-positive or non-finite errors are left out
    (and the slope is fitted on the rest).
    """
    dts, errors = np.asarray(dts, dtype=float), np.asarray(errors, dtype=float)
    if dts.shape != errors.shape or dts.ndim != 1 or dts.size == 0:
        raise ValueError(f"dts and errors must be 1-D and equally long, got shapes "
                         f"{dts.shape} and {errors.shape}")
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.6, 4.4))
    else:
        fig = ax.figure
    ok = np.isfinite(errors) & (errors > 0) & (dts > 0)
    slope = (np.polyfit(np.log(dts[ok]), np.log(errors[ok]), 1)[0]
             if ok.sum() >= 2 else float("nan"))
    (line,) = ax.loglog(dts[ok] * 1e3, errors[ok], "o-", color=color,
                        label=f"{label} (slope {slope:.2f})")
    if ok.any():
        # The guide runs a factor GUIDE_OFFSET below the smallest-dt point, so that it stays
        # visible next to a curve of exactly that slope instead of hiding under it.
        i = int(np.argmin(np.where(ok, dts, np.inf)))
        grid = np.geomspace(dts[ok].min(), dts[ok].max(), 20)
        ax.loglog(grid * 1e3, errors[i] / GUIDE_OFFSET * (grid / dts[i]) ** order, ls="--",
                  lw=1.3, color=line.get_color(), alpha=0.6,
                  label=f"guide ∝ dt$^{{{order:g}}}$ (÷{GUIDE_OFFSET:g})")
        ticks = sorted({round(float(x), 12) for ln in ax.get_lines() if ln.get_marker() == "o"
                        for x in ln.get_xdata()})        # every dt on these axes, in ms
        ax.set_xticks(ticks)
        ax.set_xticks([], minor=True)
        ax.set_xticklabels([f"{x:g}" for x in ticks])
    ax.set_xlabel("dt [ms]")
    ax.set_ylabel(f"{label} [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title or "convergence in the step size", fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


# ---------------------------------------------------------------------------------------
# Per-axis tracking, inputs, several runs, and the one-page overview
# ---------------------------------------------------------------------------------------

def _tilt_deg(R: np.ndarray) -> np.ndarray:
    """Angle of b3 = R e3 from e3, deg."""
    return np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))


def _cable_angle_deg(states: np.ndarray, mode: np.ndarray) -> np.ndarray:
    """Angle of q from -e3, deg (NaN while slack: q is not a state then)."""
    q_z = np.where(mode == 0, states[:, 8], np.nan)
    return np.degrees(np.arccos(np.clip(-q_z, -1, 1)))


def _thrust_limits(res: Any, thrust_limits: Any) -> Optional[Sequence[float]]:
    """``thrust_limits`` if given, else the result's scenario's (a loaded result), else None."""
    if thrust_limits is not None:
        return thrust_limits
    sc = _field(res, "scenario")
    return getattr(sc, "thrust_limits", None) if sc is not None else None


def _draw_axis(ax, t, actual, desired, k: int, mode) -> None:
    name = "xyz"[k]
    if desired is not None:
        ax.plot(t, desired[:, k], color=DESIRED, lw=1.6, label=f"desired $x^d_{{L,{name}}}$")
    ax.plot(t, actual[:, k], color=EXECUTED, lw=1.0, label=f"load $x_{{L,{name}}}$")
    ax.set_ylabel(f"{name} [m]")
    _shade_slack(ax, t, mode)
    ax.grid(alpha=0.3)
    lo, hi = ax.get_ylim()   # headroom for the legend: a periodic path fills every corner
    ax.set_ylim(lo, hi + 0.3 * (hi - lo))
    ax.legend(fontsize=7, loc="upper center", ncol=3)


def plot_tracking(res: Any, title: Optional[str] = None,
                  save: Optional[PathLike] = None) -> Figure:
    """Per-axis tracking: the load position x, y, z (m, world) against the desired one,
    over time (s), slack intervals shaded."""
    t, states, mode = _array(res, "t"), _array(res, "states"), _mode(res)
    desired = _field(res, "desired")
    desired = None if desired is None else np.asarray(desired, dtype=float)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    for k, ax in enumerate(axes):
        _draw_axis(ax, t, states[:, 0:3], desired, k, mode)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title or f"load position per axis; {_label_final_error(res)}", fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


def _draw_thrust(ax, res: Any, limits: Optional[Sequence[float]]) -> None:
    t, thrust = _array(res, "t"), _array(res, "thrust")
    ax.plot(t, thrust, color="tab:blue", lw=1.0, label="thrust f (applied)")
    if limits is not None:
        for i, v in enumerate(limits):
            if np.isfinite(v):
                ax.axhline(v, color="tab:red", ls="--", lw=0.9, label="thrust limits" if i == 0 else None)
    stats = _field(res, "thrust_stats") or {}
    if stats.get("samples"):
        ax.set_title(f"commanded thrust {stats['min']:.3g} … {stats['max']:.3g} N", fontsize=8, loc="right")
    ax.set_ylabel("f [N]")


def _draw_moment(ax, res: Any) -> None:
    t, moment = _array(res, "t"), _array(res, "moment")
    for k, name in enumerate("xyz"):
        ax.plot(t, moment[:, k], lw=0.9, label=f"$M_{name}$")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("M [N m] (body)")


def plot_inputs(res: Any, thrust_limits: Optional[Sequence[float]] = None,
                title: Optional[str] = None, save: Optional[PathLike] = None) -> Figure:
    """The inputs held over each step: thrust f (N) with the thrust limits (dashed; default:
    those of the result's scenario, if any) and the commanded range, and the moment M
    components (N m, body frame), over time (s), slack intervals shaded."""
    t, mode = _array(res, "t"), _mode(res)
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    _draw_thrust(axes[0], res, _thrust_limits(res, thrust_limits))
    _draw_moment(axes[1], res)
    for a in axes:
        _shade_slack(a, t, mode)
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title or "thrust and moment", fontsize=10, loc="left")
    fig.tight_layout()
    return _finish(fig, save)


def plot_compare(results: Mapping[str, Any], title: Optional[str] = None,
                 save: Optional[PathLike] = None) -> Figure:
    """Several runs on shared axes (one colour each): the load error ‖e_x‖ (m, log), the
    tension T (N), the thrust f (N) and the quadrotor tilt (deg) over time (s). ``results``
    maps a label to a result; each legend entry gives the run's final error."""
    if not results:
        raise ValueError("results must hold at least one labelled result, got none")
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9.5), sharex=True)
    styles = ["-", "--", "-.", ":"]
    for k, (label, res) in enumerate(results.items()):
        t = _array(res, "t")
        ls = styles[k % len(styles)]
        (line,) = axes[0].semilogy(t, np.maximum(_array(res, "load_error"), 1e-16), lw=1.0, ls=ls,
                                   label=f"{label}: {_label_final_error(res)}")
        c = line.get_color()
        axes[1].plot(t, _array(res, "tension"), lw=1.0, ls=ls, color=c, label=label)
        axes[2].plot(t, _array(res, "thrust"), lw=1.0, ls=ls, color=c, label=label)
        axes[3].plot(t, _tilt_deg(_rotations(_array(res, "states"))), lw=1.0, ls=ls, color=c,
                     label=label)
    axes[1].axhline(0.0, color="k", lw=0.6)
    for a, ylabel in zip(axes, ("‖e_x‖ [m]", "tension T [N]", "thrust f [N]", "tilt ∠(b3, e3) [deg]")):
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title or f"{len(results)} runs compared", fontsize=10)
    fig.tight_layout()
    return _finish(fig, save)


def _draw_path_3d(ax, res: Any, p: Any) -> None:
    states, desired = _array(res, "states"), _field(res, "desired")
    x_l, x_q = states[:, 0:3], quad_positions(res, p)
    if desired is not None:
        ax.plot(*np.asarray(desired, dtype=float).T, color=DESIRED, lw=1.2, label="desired $x_L^d$")
    ax.plot(*x_l.T, color=EXECUTED, lw=1.0, label="load $x_L$")
    ax.plot(*x_q.T, color="0.55", lw=0.6, label="quadrotor $x_Q$")
    ax.scatter(*x_l[0], marker="*", s=90, color="gold", edgecolor="k", zorder=5, label="start")
    pts = np.vstack([x_l, x_q] + ([np.asarray(desired, dtype=float)] if desired is not None else []))
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span, mid = float(np.max(hi - lo)) / 2 + 0.2, (lo + hi) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(lo[2] - 0.2, hi[2] + 0.2)
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.set_zlabel("z [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7, loc="upper left")


def _draw_errors(ax, res: Any) -> None:
    t, err = _array(res, "t"), _array(res, "load_error")
    ax.semilogy(t, np.maximum(err, 1e-16), color="k", lw=1.2, label="‖e_x‖ [m]")
    diag = _field(res, "diagnostics")
    if diag is not None:
        for k, (key, unit) in enumerate((("e_v", "m/s"), ("e_q", "-"), ("e_R", "-"), ("e_Omega", "rad/s"))):
            v = np.linalg.norm(np.asarray(diag[key], dtype=float), axis=1)
            if np.isfinite(v).any():
                ax.semilogy(t, np.maximum(v, 1e-16), lw=0.8, color=f"C{k + 1}", label=f"‖{key}‖ [{unit}]")
    w = final_window(res)
    ax.axvspan(t[w][0], t[-1], color="0.9", lw=0, label="final-error window")
    ax.set_ylabel("errors (norms)")


def _draw_attitude(ax, res: Any) -> None:
    t, states, mode = _array(res, "t"), _array(res, "states"), _mode(res)
    ax.plot(t, _tilt_deg(_rotations(states)), lw=1.0, label="tilt ∠(b3, e3)")
    diag = _field(res, "diagnostics")
    if diag is not None and np.isfinite(diag["R_c"]).any():
        ax.plot(t, _tilt_deg(np.asarray(diag["R_c"], dtype=float)), lw=0.8, ls="--",
                label="commanded tilt ∠(R_c e3, e3)")
    ax.plot(t, _cable_angle_deg(states, mode), lw=1.0, label="cable ∠(q, −e3)")
    ax.set_ylabel("angle [deg]")


def plot_overview(res: Any, p: Any = None, thrust_limits: Optional[Sequence[float]] = None,
                  title: Optional[str] = None, save: Optional[PathLike] = None) -> Figure:
    """Everything about one run on one page: the 3-D paths (load, desired, quadrotor); the
    load position per axis against the desired one (m); the errors (‖e_x‖ m, log, with the
    final-error window, plus ‖e_v‖, ‖e_q‖, ‖e_R‖, ‖e_Ω‖ when the run recorded
    ``diagnostics``); the attitude (tilt of b3 and cable angle, deg, and the commanded tilt
    with diagnostics); the tension (N) with slack intervals shaded and the events marked;
    the thrust (N) with its limits (default: the result's scenario's) and the moment
    (N m, body). Time in s. ``p`` defaults to ``res.params``.
    """
    p = _params(res, p, "plot_overview")
    t, states, mode = _array(res, "t"), _array(res, "states"), _mode(res)
    desired = _field(res, "desired")
    desired = None if desired is None else np.asarray(desired, dtype=float)
    fig = plt.figure(figsize=(15.0, 11.5))
    gs = fig.add_gridspec(3, 3, height_ratios=(1.15, 1.0, 1.0))
    _draw_path_3d(fig.add_subplot(gs[0, 0], projection="3d"), res, p)
    panels = []
    for k, cell in enumerate((gs[0, 1], gs[0, 2], gs[1, 0])):
        ax = fig.add_subplot(cell)
        _draw_axis(ax, t, states[:, 0:3], desired, k, mode)
        panels.append(ax)
    share = panels[0]
    err = fig.add_subplot(gs[1, 1], sharex=share)
    _draw_errors(err, res)
    att = fig.add_subplot(gs[1, 2], sharex=share)
    _draw_attitude(att, res)
    ten = fig.add_subplot(gs[2, 0], sharex=share)
    ten.plot(t, _array(res, "tension"), color="tab:brown", lw=1.0, label="tension T")
    ten.axhline(0.0, color="k", lw=0.6)
    ten.set_ylabel("T [N]")
    _mark_events(ten, res)
    thr = fig.add_subplot(gs[2, 1], sharex=share)
    _draw_thrust(thr, res, _thrust_limits(res, thrust_limits))
    mom = fig.add_subplot(gs[2, 2], sharex=share)
    _draw_moment(mom, res)
    for ax in (err, att, ten, thr, mom):
        _shade_slack(ax, t, mode)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    for ax in (ten, thr, mom):
        ax.set_xlabel("t [s]")
    kinds = [e for e in (_field(res, "events") or [])]
    fig.suptitle(title or f"run overview: {_label_final_error(res)}, {len(t)} samples, "
                 f"t = {t[0]:.3g}..{t[-1]:.3g} s, {len(kinds)} cable events", fontsize=12)
    fig.tight_layout()
    return _finish(fig, save, dpi=100)
