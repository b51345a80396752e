"""A 3-D animation of a run: quadrotor, offset arm, cable and load.

:func:`animate` writes a ``.gif`` (Pillow) or an ``.mp4`` (ffmpeg, when it is on the PATH)
of a :class:`~offsetquad.SimResult`; :class:`FrameRenderer` draws one frame and is what the
Gymnasium environment's ``render()`` uses. World frame, z up, m. The quadrotor is drawn as
an X frame (two arms along body (±1, ±1, 0)/√2) with its body z axis, the offset arm from
the CoM to the suspension point S = x_Q + R r in green, the cable S → load in grey (dashed
while slack), the load in black with its recent path in blue and the desired path in red.
The body and the offset arm are drawn ``scale`` times their size so that they can be seen
next to a 1 m cable.
"""

from __future__ import annotations

import os
import shutil
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib import animation as mpl_animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .files import atomic_path

#: Most frames one animation renders (an hour at 30 fps).
MAX_FRAMES = 108_000

__all__ = ["animate", "FrameRenderer", "system_geometry"]

PathLike = Union[str, "os.PathLike[str]"]

_ROTOR = np.stack([np.cos(np.linspace(0, 2 * np.pi, 17)), np.sin(np.linspace(0, 2 * np.pi, 17)),
                   np.zeros(17)], axis=1)


def system_geometry(params: Any, states: np.ndarray, mode: Optional[np.ndarray] = None
                    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Load positions x_L, quadrotor positions x_Q (both (N, 3), m, world) and attitudes R
    ((N, 3, 3), body to world) of states ``(N, 24)`` in the layout of ``mode`` (0 taut:
    x_Q = x_L − L q − R r, eq. 1; 1 slack: x_Q is stored)."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    mode = np.zeros(len(s), dtype=int) if mode is None else np.asarray(mode).reshape(-1)
    x_l, R = s[:, 0:3], s[:, 12:21].reshape(-1, 3, 3)
    r, L = np.asarray(params.offset, dtype=float), float(params.cable_length)
    x_q = x_l - L * s[:, 6:9] - R @ r
    slack = mode == 1
    x_q[slack] = s[slack, 6:9]
    return x_l, x_q, R


class FrameRenderer:
    """One matplotlib figure (Agg, no window) that draws the system at one instant.

    ``limits`` is ``((xmin, xmax), (ymin, ymax), (zmin, zmax))`` in m; ``desired`` an
    optional (n, 3) desired load path drawn once. :meth:`draw` moves the artists;
    :meth:`rgb` returns the frame as an ``(H, W, 3)`` uint8 array.
    """

    def __init__(self, params: Any, limits: Sequence[Sequence[float]],
                 desired: Optional[np.ndarray] = None, figsize: Tuple[float, float] = (6.0, 5.0),
                 dpi: int = 80, scale: float = 2.0, arm: float = 0.175,
                 title: Optional[str] = None) -> None:
        self.r = np.asarray(params.offset, dtype=float)
        self.scale, self.arm = float(scale), float(arm)
        self.fig = Figure(figsize=figsize, dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.subplots_adjust(left=0.0, right=0.97, bottom=0.03, top=0.97)
        ax = self.ax = self.fig.add_subplot(projection="3d")
        (x0, x1), (y0, y1), (z0, z1) = limits
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_zlim(z0, z1)
        ax.set_box_aspect((x1 - x0, y1 - y0, z1 - z0))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        if title:
            ax.set_title(title, fontsize=9)
        if desired is not None and len(desired):
            d = np.asarray(desired, dtype=float)
            ok = np.isfinite(d).all(axis=1)
            ax.plot(*d[ok].T, color="tab:red", lw=0.8, ls="--", label="desired")
        line = lambda **kw: ax.plot([], [], [], **kw)[0]  # noqa: E731
        self.trail = line(color="tab:blue", lw=1.0, label="load")
        self.arms = [line(color="k", lw=1.8) for _ in range(2)]
        self.rotors = [line(color="0.3", lw=0.8) for _ in range(4)]
        self.body_z = line(color="k", lw=0.8)
        self.offset_arm = line(color="tab:green", lw=2.2, label="offset r")
        self.cable = line(color="0.4", lw=1.0)
        self.load = line(color="k", marker="o", ms=5, ls="none")
        self.text = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=9)
        ax.legend(loc="upper right", fontsize=7)

    def draw(self, x_l: np.ndarray, x_q: np.ndarray, R: np.ndarray, slack: bool = False,
             trail: Optional[np.ndarray] = None, label: str = "") -> None:
        """Puts the system at load position ``x_l``, quadrotor CoM ``x_q`` (m, world) and
        attitude ``R`` (body to world); ``trail`` (n, 3) is the load path to show."""
        k = self.scale * self.arm
        c = np.sqrt(0.5)
        tips = []
        for art, d in zip(self.arms, (np.array([c, c, 0.0]), np.array([c, -c, 0.0]))):
            a, b = x_q - k * (R @ d), x_q + k * (R @ d)
            art.set_data_3d(*np.column_stack([a, b]))
            tips += [a, b]
        ring = (R @ (0.3 * k * _ROTOR).T).T
        for art, tip in zip(self.rotors, tips):
            art.set_data_3d(*(tip + ring).T)
        self.body_z.set_data_3d(*np.column_stack([x_q, x_q + 0.5 * k * R[:, 2]]))
        s_pt = x_q + self.scale * (R @ self.r)
        self.offset_arm.set_data_3d(*np.column_stack([x_q, s_pt]))
        self.cable.set_data_3d(*np.column_stack([s_pt, x_l]))
        self.cable.set_linestyle("--" if slack else "-")
        self.load.set_data_3d([x_l[0]], [x_l[1]], [x_l[2]])
        if trail is not None and len(trail):
            self.trail.set_data_3d(*np.asarray(trail).T)
        self.text.set_text(label)

    def rgb(self) -> np.ndarray:
        """The current frame, (H, W, 3) uint8."""
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _limits(points: np.ndarray, margin: float = 0.3) -> Tuple[Tuple[float, float], ...]:
    lo, hi = np.nanmin(points, axis=0) - margin, np.nanmax(points, axis=0) + margin
    return tuple((float(a), float(b)) for a, b in zip(lo, hi))


def _writer(out: str, fps: int):
    ext = os.path.splitext(out)[1].lower()
    if ext == ".gif":
        return mpl_animation.PillowWriter(fps=fps)
    if ext == ".mp4":
        if not (mpl_animation.writers.is_available("ffmpeg") or shutil.which("ffmpeg")):
            raise RuntimeError(
                f"writing {out!r} needs ffmpeg, which is not on the PATH; install it "
                "(e.g. apt-get install ffmpeg) or write a .gif instead")
        return mpl_animation.FFMpegWriter(fps=fps)
    raise ValueError(f"out must end in .gif or .mp4, got {out!r}")


def animate(result: Any, params: Any = None, out: PathLike = "animation.gif", fps: int = 30,
            speed: float = 1.0, start: float = 0.0, end: Optional[float] = None,
            trail: float = 3.0, dpi: int = 80, figsize: Tuple[float, float] = (6.0, 5.0),
            scale: float = 2.0, title: Optional[str] = None, progress: bool = False) -> str:
    """Writes a 3-D animation of ``result`` (a :class:`~offsetquad.SimResult`) to ``out``.

    Parameters
    ----------
    result : SimResult
        Needs ``t``, ``states``, ``mode`` and ``desired``; ``params`` defaults to
        ``result.params``.
    out : path ending in ``.gif`` (PillowWriter) or ``.mp4`` (FFMpegWriter; ffmpeg must be
        on the PATH, else ``RuntimeError``).
    fps : frames per second of the file (an integer).
    speed : simulated seconds per second of video (2 plays twice as fast).
    start, end : the simulated time window, s (default: the whole run).
    trail : length of the load path drawn behind the load, s.
    dpi, figsize : size of the frames (pixels = dpi × figsize inches).
    scale : the quadrotor body and the offset arm are drawn ``scale`` times their size.
    progress : show a tqdm progress bar over the frames.

    Returns the path written.
    """
    p = params if params is not None else getattr(result, "params", None)
    if p is None:
        raise ValueError("animate needs params (the result has none): pass params=oq.Params(...)")
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be an integer >= 1, got {fps!r}")
    if not all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
               for v in (speed, start) + (() if end is None else (end,))):
        raise TypeError(f"speed, start and end must be numbers, got {speed!r}, {start!r}, {end!r}")
    if not (np.isfinite(start) and (end is None or np.isfinite(end))):
        raise ValueError(f"start and end must be finite, got {start!r}, {end!r}")
    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed!r}")
    out = os.fspath(out)
    writer = _writer(out, fps)
    t = np.asarray(result.t, dtype=float)
    if len(t) == 0:
        raise ValueError("result has no samples to animate")
    end = float(t[-1]) if end is None else min(float(end), float(t[-1]))
    if not start <= end:
        raise ValueError(f"start must be <= end, got start={start!r}, end={end!r}")
    mode = np.asarray(getattr(result, "mode", np.zeros(len(t))), dtype=int)
    x_l, x_q, R = system_geometry(p, result.states, mode)
    desired = np.asarray(getattr(result, "desired", np.full((len(t), 3), np.nan)), dtype=float)
    window = (t >= start - 1e-12) & (t <= end + 1e-12)
    shown = [x_l[window], x_q[window]]
    if np.isfinite(desired[window]).any():
        shown.append(desired[window])
    pts = np.vstack(shown)
    renderer = FrameRenderer(p, _limits(pts), desired=desired[window], figsize=figsize, dpi=dpi,
                             scale=scale, title=title)
    frames = (end - start) * fps / speed
    if frames > MAX_FRAMES:
        raise ValueError(f"{frames:.3g} frames ((end - start) fps / speed); at most {MAX_FRAMES} "
                         "(raise speed or lower fps)")
    frame_times = np.arange(start, end + 1e-9, speed / fps)
    idx = np.clip(np.searchsorted(t, frame_times), 0, len(t) - 1)
    bar = None
    if progress:
        try:
            from tqdm.auto import tqdm
            bar = tqdm(total=len(idx), unit="frame", desc=os.path.basename(out))
        except ImportError:  # pragma: no cover - tqdm is a dependency of the extras
            bar = None
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    try:
        with atomic_path(out) as tmp, writer.saving(renderer.fig, tmp, dpi):
            for i in idx:
                lo = max(np.searchsorted(t, t[i] - trail), np.searchsorted(t, start - 1e-12))
                renderer.draw(x_l[i], x_q[i], R[i], slack=bool(mode[i] == 1),
                              trail=x_l[lo:i + 1], label=f"t = {t[i]:5.2f} s"
                              + ("  (slack)" if mode[i] == 1 else ""))
                writer.grab_frame()
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out
