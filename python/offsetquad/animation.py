"""A 3-D animation of a run: quadrotor, offset arm, cable and load.

:func:`animate` writes a ``.gif`` (Pillow) or an ``.mp4`` (ffmpeg, when it is on the PATH)
of a :class:`~offsetquad.SimResult`; :class:`FrameRenderer` draws one frame and is what the
Gymnasium environment's ``render()`` uses. Frames are drawn by blitting: the axes, the
panes and the desired path are rendered once, and each frame redraws only the moving
artists onto that background (with ``camera="follow"``, whose limits move with the vehicle,
every frame is drawn in full); the frames go straight to Pillow or to an ffmpeg pipe. World frame, z up, m. The quadrotor is drawn as
an X frame (two arms along body (±1, ±1, 0)/√2) with its body z axis, the offset arm from
the CoM to the suspension point S = x_Q + R r in green, the cable S → load in grey (dashed
while slack), the load in black with its recent path in blue and the desired path in red.
The body and the offset arm are drawn ``scale`` times their size so that they can be seen
next to a 1 m cable.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib import animation as mpl_animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .files import atomic_path

#: Most frames one animation renders (an hour at 30 fps).
MAX_FRAMES = 108_000

__all__ = ["animate", "frames", "FrameRenderer", "system_geometry", "CAMERAS"]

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


def _axlim_clip() -> dict:
    """``axlim_clip=True`` where matplotlib has it (>= 3.10): 3-D lines are cut at the axes'
    limits (the follow camera's cube) instead of being drawn across the figure."""
    import matplotlib

    major, minor = (int(x) for x in matplotlib.__version__.split(".")[:2])
    return {"axlim_clip": True} if (major, minor) >= (3, 10) else {}


_CLIP = _axlim_clip()


class FrameRenderer:
    """One matplotlib figure (Agg, no window) that draws the system at one instant.

    ``limits`` is ``((xmin, xmax), (ymin, ymax), (zmin, zmax))`` in m; ``desired`` an
    optional (n, 3) desired load path drawn once. :meth:`draw` moves the artists;
    :meth:`rgb` returns the frame as an ``(H, W, 3)`` uint8 array. ``title`` is written above
    the axes (never clipped). With ``blit=True`` the static part (axes, panes, desired
    path) is rendered once, at the first :meth:`rgb`, and later frames only redraw the
    moving artists over it; :meth:`set_limits` (the follow camera) renders it again.
    """

    def __init__(self, params: Any, limits: Sequence[Sequence[float]],
                 desired: Optional[np.ndarray] = None, figsize: Tuple[float, float] = (6.0, 5.0),
                 dpi: int = 80, scale: float = 2.0, arm: float = 0.175,
                 title: Optional[str] = None, blit: bool = False) -> None:
        self.r = np.asarray(params.offset, dtype=float)
        self.scale, self.arm = float(scale), float(arm)
        self.fig = Figure(figsize=figsize, dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        top = 0.92 if title else 0.99
        self.fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=top)
        if title:
            self.fig.text(0.5, 0.985, title, ha="center", va="top", fontsize=9, wrap=True)
        ax = self.ax = self.fig.add_subplot(projection="3d")
        self.set_limits(limits)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        self.blit, self._background = bool(blit), None
        if desired is not None and len(desired):
            d = np.asarray(desired, dtype=float)
            ok = np.isfinite(d).all(axis=1)
            ax.plot(*d[ok].T, color="tab:red", lw=0.8, ls="--", label="desired", **_CLIP)
        line = lambda **kw: ax.plot([], [], [], **kw, **_CLIP)[0]  # noqa: E731
        self.trail = line(color="tab:blue", lw=1.0, label="load")
        self.arms = [line(color="k", lw=1.8) for _ in range(2)]
        self.rotors = [line(color="0.3", lw=0.8) for _ in range(4)]
        self.body_z = line(color="k", lw=0.8)
        drawn = f" (vehicle ×{self.scale:g})" if self.scale != 1.0 else ""
        self.offset_arm = line(color="tab:green", lw=2.2, label="offset r" + drawn)
        self.cable = line(color="0.4", lw=1.0)
        self.load = line(color="k", marker="o", ms=5, ls="none")
        self.text = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
        self._moving = [self.trail, *self.arms, *self.rotors, self.body_z, self.offset_arm,
                        self.cable, self.load, self.text]
        for art in self._moving:
            art.set_animated(self.blit)

    def set_limits(self, limits: Sequence[Sequence[float]]) -> None:
        """Sets the axes' limits ``((xmin, xmax), (ymin, ymax), (zmin, zmax))`` (m), with
        equal scales on the three axes; the next frame redraws the static part."""
        (x0, x1), (y0, y1), (z0, z1) = limits
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        self.ax.set_zlim(z0, z1)
        self.ax.set_box_aspect((x1 - x0, y1 - y0, z1 - z0))
        self._background = None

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
        if not self.blit:
            self.canvas.draw()
        else:
            if self._background is None:
                self.canvas.draw()          # everything but the animated artists
                self._background = self.canvas.copy_from_bbox(self.fig.bbox)
            else:
                self.canvas.restore_region(self._background)
            for art in self._moving:
                self.ax.draw_artist(art)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _limits(points: np.ndarray, margin: float = 0.3) -> Tuple[Tuple[float, float], ...]:
    lo, hi = np.nanmin(points, axis=0) - margin, np.nanmax(points, axis=0) + margin
    return tuple((float(a), float(b)) for a, b in zip(lo, hi))


def _ffmpeg() -> Optional[str]:
    """The ffmpeg executable: matplotlib's ``animation.ffmpeg_path`` setting if it runs,
    else the one on the PATH; None without one."""
    if mpl_animation.writers.is_available("ffmpeg"):
        import matplotlib

        return str(matplotlib.rcParams["animation.ffmpeg_path"])
    return shutil.which("ffmpeg")


def _writer(out: str, fps: int):
    """A frame sink for ``out``: :class:`_GifWriter` or :class:`_Mp4Writer`."""
    ext = os.path.splitext(out)[1].lower()
    if ext == ".gif":
        return _GifWriter(fps)
    if ext == ".mp4":
        exe = _ffmpeg()
        if exe is None:
            raise RuntimeError(
                f"writing {out!r} needs ffmpeg, which is not on the PATH; install it "
                "(e.g. apt-get install ffmpeg) or write a .gif instead")
        return _Mp4Writer(fps, exe)
    raise ValueError(f"out must end in .gif or .mp4, got {out!r}")


class _GifWriter:
    """Frames to an animated GIF with Pillow: one palette, made from the first frame (the
    colours of a frame are those of the artists), every frame mapped to it."""

    def __init__(self, fps: int) -> None:
        self.fps, self.frames, self.palette = fps, [], None  # type: ignore[var-annotated]

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image

        im = Image.fromarray(rgb)
        if self.palette is None:
            self.palette = im.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        self.frames.append(im.quantize(palette=self.palette, dither=Image.Dither.NONE))

    def finish(self, path: str) -> None:
        first, *rest = self.frames
        first.save(path, format="GIF", save_all=True, append_images=rest, loop=0,
                   duration=round(1000 / self.fps), optimize=False, disposal=1)

    def close(self) -> None:
        self.frames = []


class _Mp4Writer:
    """Frames piped as raw RGB to ffmpeg (H.264, yuv420p: plays everywhere)."""

    def __init__(self, fps: int, exe: str) -> None:
        self.fps, self.exe, self.proc, self.path = fps, exe, None, None  # type: ignore[var-annotated]

    def open(self, path: str, shape: Tuple[int, ...]) -> None:
        h, w = shape[:2]
        cmd = [self.exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{w}x{h}", "-r", str(self.fps), "-i", "-",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
               "-f", "mp4", path]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        self.path = path

    def add(self, rgb: np.ndarray) -> None:
        assert self.proc is not None and self.proc.stdin is not None
        try:
            self.proc.stdin.write(np.ascontiguousarray(rgb).tobytes())
        except BrokenPipeError:
            self.finish(self.path or "")

    def finish(self, path: str) -> None:
        assert self.proc is not None
        _, err = self.proc.communicate()
        if self.proc.returncode != 0:
            raise RuntimeError(f"ffmpeg failed writing {path!r} (status {self.proc.returncode}): "
                               f"{err.decode(errors='replace').strip()[-500:]}")

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


#: Cameras of :func:`animate`.
CAMERAS = ("fixed", "follow")


def _follow_limits(center: np.ndarray, view: float, floor: float) -> Tuple[Tuple[float, float], ...]:
    """A cube of half-width ``view`` (m) around ``center`` (its z range lowered so that the
    load below the vehicle stays in view)."""
    x, y, z = (float(v) for v in center)
    return ((x - view, x + view), (y - view, y + view), (z - view - floor, z + view - floor))


def _check_args(fps: Any, speed: Any, start: Any, end: Any, camera: Any, view: Any) -> None:
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be an integer >= 1, got {fps!r}")
    if not all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
               for v in (speed, start, view) + (() if end is None else (end,))):
        raise TypeError(f"speed, start, end and view must be numbers, got {speed!r}, {start!r}, "
                        f"{end!r}, {view!r}")
    if not (np.isfinite(start) and (end is None or np.isfinite(end))):
        raise ValueError(f"start and end must be finite, got {start!r}, {end!r}")
    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed!r}")
    if not (np.isfinite(view) and view > 0):
        raise ValueError(f"view must be finite and > 0 (m), got {view!r}")
    if not isinstance(camera, str) or camera not in CAMERAS:
        raise ValueError(f"camera must be 'fixed' or 'follow', got {camera!r}")


def animate(result: Any, params: Any = None, out: PathLike = "animation.gif", fps: int = 30,
            speed: float = 1.0, start: float = 0.0, end: Optional[float] = None,
            trail: float = 3.0, dpi: int = 100, figsize: Tuple[float, float] = (6.4, 5.4),
            scale: float = 3.0, title: Optional[str] = None, progress: bool = False,
            camera: str = "fixed", view: float = 1.5) -> str:
    """Writes a 3-D animation of ``result`` (a :class:`~offsetquad.SimResult`) to ``out``.

    Parameters
    ----------
    result : SimResult
        Needs ``t``, ``states``, ``mode`` and ``desired``; ``params`` defaults to
        ``result.params``.
    out : path ending in ``.gif`` (Pillow) or ``.mp4`` (H.264 through ffmpeg, which must be
        on the PATH, else ``RuntimeError``).
    fps : frames per second of the file (an integer).
    speed : simulated seconds per second of video (2 plays twice as fast).
    start, end : the simulated time window, s (default: the whole run).
    trail : length of the load path drawn behind the load, s.
    dpi, figsize : size of the frames (pixels = dpi × figsize inches; default 640 × 540).
    scale : the quadrotor body and the offset arm are drawn ``scale`` times their size.
    title : written above the axes.
    camera : ``"fixed"`` (default) shows the whole path in view; ``"follow"`` keeps a cube of
        half-width ``view`` (m) centred on the quadrotor, so the vehicle, its offset arm and
        the cable are large (every frame is then drawn in full: slower).
    progress : show a tqdm progress bar over the frames.

    Returns the path written.
    """
    p = params if params is not None else getattr(result, "params", None)
    if p is None:
        raise ValueError("animate needs params (the result has none): pass params=oq.Params(...)")
    _check_args(fps, speed, start, end, camera, view)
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
    frames = (end - start) * fps / speed
    if frames > MAX_FRAMES:
        raise ValueError(f"{frames:.3g} frames ((end - start) fps / speed); at most {MAX_FRAMES} "
                         "(raise speed or lower fps)")
    follow = camera == "follow"
    floor = 0.5 * float(p.cable_length)
    limits = _follow_limits(x_q[np.argmax(window)], view, floor) if follow else _limits(np.vstack(shown))
    renderer = FrameRenderer(p, limits, desired=desired[window], figsize=figsize, dpi=dpi,
                             scale=scale, title=title, blit=not follow)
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
    first = int(np.searchsorted(t, start - 1e-12))
    try:
        with atomic_path(out) as tmp:
            for n, i in enumerate(idx):
                lo = max(int(np.searchsorted(t, t[i] - trail)), first)
                if follow:
                    renderer.set_limits(_follow_limits(x_q[i], view, floor))
                renderer.draw(x_l[i], x_q[i], R[i], slack=bool(mode[i] == 1),
                              trail=x_l[lo:i + 1], label=f"t = {t[i]:5.2f} s"
                              + ("  (slack)" if mode[i] == 1 else ""))
                frame = renderer.rgb()
                if n == 0 and isinstance(writer, _Mp4Writer):
                    writer.open(tmp, frame.shape)
                writer.add(frame)
                if bar is not None:
                    bar.update(1)
            writer.finish(tmp)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    return out


def frames(result: Any, params: Any = None, times: Optional[Sequence[float]] = None,
           **kwargs: Any) -> List[np.ndarray]:
    """The frames :func:`animate` would draw at ``times`` (s; default 0 and the end), as
    ``(H, W, 3)`` uint8 arrays, without writing a file (``kwargs``: ``dpi``, ``figsize``,
    ``scale``, ``title``, ``camera``, ``view``, ``trail``)."""
    p = params if params is not None else getattr(result, "params", None)
    if p is None:
        raise ValueError("frames needs params (the result has none): pass params=oq.Params(...)")
    t = np.asarray(result.t, dtype=float)
    times = [float(t[0]), float(t[-1])] if times is None else list(times)
    camera, view = kwargs.pop("camera", "fixed"), kwargs.pop("view", 1.5)
    trail = kwargs.pop("trail", 3.0)
    _check_args(1, 1.0, 0.0, None, camera, view)
    mode = np.asarray(getattr(result, "mode", np.zeros(len(t))), dtype=int)
    x_l, x_q, R = system_geometry(p, result.states, mode)
    desired = np.asarray(getattr(result, "desired", np.full((len(t), 3), np.nan)), dtype=float)
    shown = [x_l, x_q] + ([desired] if np.isfinite(desired).any() else [])
    floor = 0.5 * float(p.cable_length)
    opts = dict(dpi=100, figsize=(6.4, 5.4), scale=3.0)
    opts.update(kwargs)
    renderer = FrameRenderer(p, _limits(np.vstack(shown)), desired=desired,
                             blit=camera == "fixed", **opts)
    out = []
    for ts in times:
        i = int(np.clip(np.searchsorted(t, ts), 0, len(t) - 1))
        if camera == "follow":
            renderer.set_limits(_follow_limits(x_q[i], view, floor))
        lo = int(np.searchsorted(t, t[i] - trail))
        renderer.draw(x_l[i], x_q[i], R[i], slack=bool(mode[i] == 1), trail=x_l[lo:i + 1],
                      label=f"t = {t[i]:5.2f} s")
        out.append(renderer.rgb())
    return out
