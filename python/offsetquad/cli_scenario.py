"""The ``simulate`` and ``animate`` commands of the ``offsetquad`` command line.

``offsetquad simulate SCENARIO [--out DIR]`` runs a scenario file (or a built-in scenario by
name, see ``--list``) and writes ``result.npz``, the scenario as run (``scenario.toml``) and
the plots into DIR; ``offsetquad animate RESULT.npz --out FILE.gif|.mp4`` turns a saved
result into a 3-D animation. Long work shows a progress bar (tqdm) unless ``--quiet``.

:func:`register` adds both commands to an ``argparse`` sub-parser set; :func:`main` runs
them on their own (``python -m offsetquad.cli_scenario simulate ...``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

from . import report
from .cli import bounded, out_dir

__all__ = ["register", "main", "run_simulate", "run_animate"]

# Exit status: 0 done, 1 the run diverged (the partial result is still written),
# 2 a bad scenario or argument.
EXIT_DIVERGED, EXIT_BAD_INPUT = 1, 2


class _Stages:
    """A tqdm bar over named stages, or nothing when quiet."""

    def __init__(self, names: Sequence[str], quiet: bool, desc: str) -> None:
        self.bar, self.desc = None, desc
        if not quiet:
            try:
                from tqdm.auto import tqdm
                self.bar = tqdm(total=len(names), desc=desc, unit="step",
                                bar_format="{desc} ({n_fmt}/{total_fmt}, {elapsed})")
            except ImportError:   # pragma: no cover - tqdm comes with the extras
                self.bar = None

    def start(self, name: str) -> None:
        if self.bar is not None:
            self.bar.set_description_str(f"{self.desc}: {name}")

    def done(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def say(self, message: str) -> None:
        """Prints ``message`` to stderr on a line of its own (above the bar, not on it)."""
        if self.bar is not None:
            self.bar.write(message, file=sys.stderr)
        else:
            print(message, file=sys.stderr)


def _fallback_plots(res: Any, out: str) -> Dict[str, str]:
    """Two plain figures when offsetquad.plotting is not there: the load error and the
    top view (x-y) of the executed and desired load paths."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .files import save_figure

    paths = {}
    fig = Figure(figsize=(7, 3.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.semilogy(res.t, res.load_error + 1e-16)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|x_L - x_L^d| [m]")
    ax.grid(True, which="both", alpha=0.3)
    paths["errors"] = save_figure(fig, os.path.join(out, "errors.png"), dpi=120, bbox_inches="tight")
    fig = Figure(figsize=(5, 5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(res.desired[:, 0], res.desired[:, 1], "r--", lw=0.8, label="desired")
    ax.plot(res.states[:, 0], res.states[:, 1], "b", lw=0.8, label="load")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend()
    paths["top_view"] = save_figure(fig, os.path.join(out, "top_view.png"), dpi=120,
                                    bbox_inches="tight")
    return paths


def _plots(res: Any, params: Any, out: str, title: str,
           thrust_limits: Any = None) -> List[Callable[[], Dict[str, str]]]:
    """The plot jobs for ``simulate --out``: offsetquad.plotting's figures when present."""
    plotting: Any
    try:
        from . import plotting
    except ImportError:
        plotting = None
    if plotting is None or not all(hasattr(plotting, f) for f in
                                   ("plot_snapshots_3d", "plot_top_view", "plot_errors", "plot_tension")):
        return [lambda: _fallback_plots(res, out)]

    def one(name: str, make: Callable[[str], Any]) -> Callable[[], Dict[str, str]]:
        def job() -> Dict[str, str]:
            import matplotlib.pyplot as plt
            path = os.path.join(out, name + ".png")
            plt.close(make(path))
            return {name: path}
        return job

    return [
        one("snapshots_3d", lambda path: plotting.plot_snapshots_3d(res, params, title=title, save=path)),
        one("top_view", lambda path: plotting.plot_top_view({title: res}, save=path)),
        one("errors", lambda path: plotting.plot_errors(res, title=title, save=path)),
        one("tension", lambda path: plotting.plot_tension(res, title=title, save=path)),
        one("overview", lambda path: plotting.plot_overview(res, params, thrust_limits=thrust_limits,
                                                            title=title, save=path)),
    ]


def run_simulate(args: argparse.Namespace) -> int:
    """``offsetquad simulate``: runs a scenario and writes result, scenario and plots."""
    from .errors import DivergenceError
    from .files import check_out_dir
    from .scenario import Scenario, ScenarioError, save_result

    if args.list:
        for name in Scenario.builtins():
            print(f"{name:28s} {Scenario.builtin(name).name}")
        return 0
    if not args.scenario:
        print("offsetquad simulate: give a scenario file or a built-in name (see --list)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        sc = _with_overrides(Scenario.load(args.scenario), args)
    except (ScenarioError, OSError, ValueError, TypeError) as exc:
        print(f"offsetquad simulate: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:   # what the run builds, built before any work: its errors are a bad scenario too
        ctrl = sc.build_controller()
        sc.build_initial_state(ctrl), sc.build_vehicle()
    except (OSError, ValueError, TypeError) as exc:
        print(f"offsetquad simulate: {sc.source or args.scenario}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    stem = os.path.splitext(os.path.basename(str(args.scenario)))[0]
    out = args.out or os.path.join("results", stem)
    try:
        os.makedirs(check_out_dir(out), exist_ok=True)
    except (OSError, ValueError) as exc:
        print(f"offsetquad simulate: --out: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    stages = (["simulate", "save"] + ([] if args.no_plots else ["plots"])
              + (["animation"] if args.animate else []))
    bar = _Stages(stages, args.quiet, f"simulate {stem}")
    status, t0 = 0, time.perf_counter()
    res: Any = None
    try:
        bar.start(f"simulate {sc.duration:g} s at dt = {sc.dt:g} s")
        try:
            res = sc.run(warn=False)   # printed below
        except DivergenceError as exc:
            res, status = exc.result, EXIT_DIVERGED
            bar.say(f"offsetquad simulate: {exc}")   # "simulation diverged at t = ...: why"
        except ValueError as exc:      # e.g. a variant or cable model this build lacks
            bar.say(f"offsetquad simulate: {exc}")
            return EXIT_BAD_INPUT
        bar.done()
        bar.start("save")
        files = {"result": save_result(os.path.join(out, "result.npz"), res, scenario=sc),
                 "scenario": os.path.join(out, "scenario.toml")}
        sc.to_toml(files["scenario"])
        bar.done()
        if not args.no_plots and len(res.t) > 1:
            bar.start("plots")
            for job in _plots(res, sc.params, out, sc.name, sc.thrust_limits):
                files.update(job())
            bar.done()
        if args.animate:
            from .animation import animate
            bar.start("animation")
            files["animation"] = animate(res, sc.params, out=os.path.join(out, "animation.gif"),
                                         fps=args.fps, speed=args.speed, progress=not args.quiet)
            bar.done()
    finally:
        bar.close()
    print(f"{sc.name}: final error {res._final_error_text(std=True)}, {report.plural(len(res.t), 'sample')}, "
          f"{time.perf_counter() - t0:.1f} s")
    for what, path in files.items():
        print(f"  {what}: {path}")
    for warning in res.warnings:
        print(f"  warning: {warning}")
    return status


#: The options of ``simulate`` that override a top-level key of the scenario.
_RUN_OVERRIDES = ("duration", "dt", "cable", "record_every", "thrust_limits", "restitution", "envelope",
                  "diagnostics")


def _with_overrides(sc: Any, args: argparse.Namespace) -> Any:
    """The scenario with the command line's overrides applied (checked again by Scenario)."""
    changes: Dict[str, Any] = {k: getattr(args, k) for k in _RUN_OVERRIDES if getattr(args, k) is not None}
    controller = dict(sc.controller)
    if args.hold_compensation is not None:
        controller["hold_compensation"] = args.hold_compensation
    if args.w2 is not None:
        controller["w2"] = args.w2
    if controller != sc.controller:
        changes["controller"] = controller
    if args.no_rotors:
        changes["rotors"] = None
    elif args.rotors is not None:
        changes["rotors"] = args.rotors
    vehicle = _vehicle_overrides(sc, args)
    changes.update(vehicle)
    if not changes:
        return sc
    try:
        return sc.replace(**changes)
    except (ValueError, TypeError) as exc:
        # The scenario file was valid on its own: the options made it invalid. A bad value an
        # option set is that option's error; anything else names the options applied.
        from .scenario import ScenarioError
        key = getattr(exc, "key", "")
        top = key.split(".")[0]
        if isinstance(exc, ScenarioError) and top in changes and (top in _RUN_OVERRIDES or top == "controller"):
            raise type(exc)(exc.reason, _flag(key)) from exc
        if isinstance(exc, ScenarioError) and top in changes and (top in vehicle or top == "rotors"):
            # A table the options set (--rotors, --drag, --wind-*, ...): that option's error,
            # with the table's key (`--rotors thrust_max: missing; ...`).
            flag = _VEHICLE_FLAG.get(top, "--rotors")
            raise type(exc)(exc.reason, f"{flag} {key[len(top) + 1:]}".rstrip()) from exc
        flags = ", ".join(sorted({_VEHICLE_FLAG[k] if k in vehicle else _flag(k) for k in changes}))
        raise type(exc)(f"{exc} (after the command-line options for {flags})") from exc


def _flag(key: str) -> str:
    """The option of ``simulate`` that sets the scenario key ``key`` (``thrust_limits`` ->
    ``--thrust-limits``, ``controller.w2`` -> ``--w2``, ``rotors`` -> ``--rotors``)."""
    if key == "controller":
        return "--hold-compensation/--w2"
    return "--" + (key.split(".")[-1] if key.startswith("controller.") else key).replace("_", "-")


#: The scenario table each group of vehicle options of ``simulate`` sets.
_VEHICLE_FLAG = {"wind": "--wind-*", "drag": "--drag", "sensing": "--sensing-*",
                 "disturbance": "--force-quad/--force-load/--disturbance-moment"}


def _vehicle_overrides(sc: Any, args: argparse.Namespace) -> Dict[str, Any]:
    """The ``[wind]``, ``[drag]``, ``[sensing]`` and ``[disturbance]`` tables the command line
    sets (``--no-X`` drops one; the other options change or add keys of the scenario's)."""
    out: Dict[str, Any] = {}
    _refuse_contradictions(args)
    wind = None if sc.wind is None else dict(sc.wind)
    if sc.wind is None and args.wind_mean is None and (args.wind_intensity is not None or args.wind_seed is not None):
        raise ValueError("--wind-intensity and --wind-seed need --wind-mean: the scenario has no [wind] "
                         "(Dryden turbulence is around a nonzero mean wind)")
    if (args.wind_seed is not None and args.wind_intensity is None
            and (wind or {}).get("type") != "dryden"):
        raise ValueError(f"--wind-seed {args.wind_seed}: only a Dryden wind has a seed; give --wind-intensity "
                         "too (the scenario's wind is not Dryden)")
    if args.wind_mean is not None or args.wind_intensity is not None or args.wind_seed is not None:
        wind = wind or {"type": "constant", "velocity": [0.0, 0.0, 0.0]}
        mean = args.wind_mean or wind.get("mean", wind.get("velocity"))
        if args.wind_intensity is not None or args.wind_seed is not None or wind["type"] == "dryden":
            wind = {"type": "dryden", "mean": mean,
                    "intensity": wind.get("intensity", 0.0) if args.wind_intensity is None else args.wind_intensity,
                    "length_scale": wind.get("length_scale", WIND_LENGTH_SCALE),
                    "seed": wind.get("seed", 0) if args.wind_seed is None else args.wind_seed}
        else:
            wind[("velocity" if wind["type"] == "constant" else "mean")] = mean
        out["wind"] = wind
    if args.no_wind:
        out["wind"] = None
    if args.drag is not None:
        out["drag"] = {**(sc.drag or {}), **args.drag}
    if args.no_drag:
        out["drag"] = None
    if args.sensing_noise is not None or args.sensing_delay is not None or args.sensing_seed is not None:
        sensing = dict(sc.sensing or {})
        for key, v in (("noise", args.sensing_noise), ("delay", args.sensing_delay), ("seed", args.sensing_seed)):
            if v is not None:
                sensing[key] = {**sensing.get("noise", {}), **v} if key == "noise" else v
        out["sensing"] = sensing
    if args.no_sensing:
        out["sensing"] = None
    forces = {"force_quad": args.force_quad, "moment": args.disturbance_moment, "force_load": args.force_load}
    if any(v is not None for v in forces.values()):
        out["disturbance"] = {"type": "constant", **{k: v for k, v in forces.items() if v is not None}}
    if args.no_disturbance:
        out["disturbance"] = None
    return out


def _refuse_contradictions(args: argparse.Namespace) -> None:
    """``--no-X`` together with an option that sets X is a contradiction, not a silent choice."""
    groups = {"--no-wind": ("wind_mean", "wind_intensity", "wind_seed"), "--no-drag": ("drag",),
              "--no-sensing": ("sensing_noise", "sensing_delay", "sensing_seed"),
              "--no-disturbance": ("force_quad", "force_load", "disturbance_moment")}
    for flag, keys in groups.items():
        given = [k for k in keys if getattr(args, k) is not None]
        if getattr(args, flag[2:].replace("-", "_")) and given:
            opts = ", ".join("--" + k.replace("_", "-") for k in given)
            raise ValueError(f"{flag} contradicts {opts}: give one or the other")


#: ``--wind-intensity`` without a Dryden ``[wind]`` in the scenario: the turbulence length
#: scales (L_u, L_v, L_w), m.
WIND_LENGTH_SCALE = [200.0, 200.0, 50.0]


def _key_values(example: str, keys: str, per_axis: Sequence[str] = (),
                strings: Sequence[str] = ()) -> Callable[[str], Dict[str, Any]]:
    """The argparse type of a ``KEY=VALUE,...`` option (``--rotors``, ``--drag``,
    ``--sensing-noise``): numbers, ``X:Y:Z`` (three numbers, per body axis) for the keys in
    ``per_axis``, the text itself for those in ``strings``; a syntax error gives the option's
    own ``example`` and ``keys``. The keys and values are checked by the scenario afterwards."""

    def parse(text: str) -> Dict[str, Any]:
        out: Dict[str, Any] = {}
        for item in text.split(","):
            key, eq, value = item.partition("=")
            if not eq or not key.strip():
                raise argparse.ArgumentTypeError(f"must be KEY=VALUE,... (e.g. {example}; keys: {keys}), "
                                                 f"got {text[:80]!r}")
            key, value = key.strip(), value.strip()
            if key in strings:
                out[key] = value
                continue
            parts = value.split(":") if key in per_axis else [value]
            if len(parts) not in (1, 3):
                raise argparse.ArgumentTypeError(f"{key} must be a number or X:Y:Z (one per body axis), "
                                                 f"got {value[:40]!r}")
            try:
                nums = [float(v) for v in parts]
            except ValueError:
                what = "a number or X:Y:Z (one per body axis)" if key in per_axis else "a number"
                raise argparse.ArgumentTypeError(f"{key} must be {what}, got {value[:40]!r}") from None
            out[key] = nums[0] if len(nums) == 1 else nums
        return out

    return parse


_rotor_table = _key_values("arm_length=0.2,thrust_max=3,yaw_coeff=0.02,time_constant=0.03",
                           "layout (quad_x), arm_length, thrust_max, yaw_coeff, time_constant",
                           strings=("layout",))
_drag_table = _key_values("quad_quadratic=0.05:0.05:0.08,load_cd_area=0.01",
                          "quad_linear, quad_quadratic (a number or X:Y:Z per body axis), load_cd_area, "
                          "air_density", per_axis=("quad_linear", "quad_quadratic"))
_noise_table = _key_values("x_load=0.005,q=0.01", "x_load, v_load, q, omega, R, Omega")


def run_animate(args: argparse.Namespace) -> int:
    """``offsetquad animate``: a saved result to a .gif or .mp4."""
    from .animation import animate
    from .files import make_out_dir
    from .scenario import load_result

    try:
        res = load_result(args.result)
    except (OSError, ValueError) as exc:
        print(f"offsetquad animate: cannot read {args.result}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    title = getattr(getattr(res, "scenario", None), "name", None)
    why = make_out_dir(os.path.dirname(os.path.abspath(args.out)))
    if why:
        print(f"offsetquad animate: --out: {why}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        path = animate(res, out=args.out, fps=args.fps, speed=args.speed, start=args.start,
                       end=args.end, dpi=args.dpi, title=title, progress=not args.quiet)
    except (ValueError, RuntimeError) as exc:
        print(f"offsetquad animate: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"animation: {path}")
    return 0


def _add_video_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fps", type=bounded(int, 1, 240), default=20,
                   help="frames per second, 1-240 (default: %(default)s)")
    p.add_argument("--speed", type=bounded(float, 0.0, 1e6, low_open=True), default=1.0,
                   help="simulated seconds per second of video (default: %(default)s)")


def _add_vehicle_options(p: argparse.ArgumentParser) -> None:
    """The wind, drag, sensing and disturbance overrides of ``simulate`` (issue 16)."""
    g = p.add_argument_group("vehicle overrides (the scenario's [wind], [drag], [sensing], [disturbance])")
    vec = {"type": bounded(float, -1e6, 1e6), "nargs": 3, "default": None, "metavar": ("X", "Y", "Z")}
    g.add_argument("--wind-mean", **vec, help="mean air velocity, m/s world (a constant wind unless Dryden)")
    g.add_argument("--wind-intensity", type=bounded(float, 0.0, 1e3), default=None, metavar="S",
                   help="Dryden turbulence intensity sigma, m/s (makes the wind Dryden; length scales the "
                        f"scenario's or {WIND_LENGTH_SCALE} m)")
    g.add_argument("--wind-seed", type=bounded(int, 0, 2 ** 63 - 1), default=None, metavar="N",
                   help="Dryden random stream")
    g.add_argument("--no-wind", action="store_true", help="drop the scenario's [wind]")
    g.add_argument("--drag", type=_drag_table, default=None, metavar="KEY=VALUE,...",
                   help="drag keys: quad_linear (N s/m), quad_quadratic (N s^2/m^2), each a number or "
                        "X:Y:Z per body axis, load_cd_area (m^2), air_density (kg/m^3); e.g. "
                        "quad_quadratic=0.05:0.05:0.08,load_cd_area=0.01")
    g.add_argument("--no-drag", action="store_true", help="drop the scenario's [drag]")
    g.add_argument("--sensing-noise", type=_noise_table, default=None, metavar="PART=SIGMA,...",
                   help="measurement noise standard deviations by state part: x_load (m), v_load (m/s), "
                        "q (rad), omega (rad/s), R (rad), Omega (rad/s)")
    g.add_argument("--sensing-delay", type=bounded(float, 0.0, 1e3), default=None, metavar="S",
                   help="measurement delay, s")
    g.add_argument("--sensing-seed", type=bounded(int, 0, 2 ** 63 - 1), default=None, metavar="N",
                   help="noise random stream")
    g.add_argument("--no-sensing", action="store_true", help="drop the scenario's [sensing]")
    g.add_argument("--force-quad", **{**vec, "metavar": ("FX", "FY", "FZ")},
                   help="constant force on the quadrotor, N world (replaces the [disturbance])")
    g.add_argument("--force-load", **{**vec, "metavar": ("FX", "FY", "FZ")},
                   help="constant force on the load, N world (replaces the [disturbance])")
    g.add_argument("--disturbance-moment", **{**vec, "metavar": ("MX", "MY", "MZ")},
                   help="constant moment on the quadrotor, N m body (replaces the [disturbance])")
    g.add_argument("--no-disturbance", action="store_true", help="drop the scenario's [disturbance]")


def _video_file(text: str) -> str:
    if os.path.splitext(text)[1].lower() not in (".gif", ".mp4"):
        raise argparse.ArgumentTypeError(f"must end in .gif or .mp4, got {text[:80]!r}")
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, not a file name")
    return text


def register(subparsers: Any) -> None:
    """Adds ``simulate`` and ``animate`` to ``subparsers`` (from ``add_subparsers``)."""
    p = subparsers.add_parser(
        "simulate", help="run a scenario file; save the result (.npz) and plots",
        description="Runs a scenario (a TOML file, or a built-in scenario by name: see "
                    "--list) and writes result.npz, scenario.toml and the plots into --out.")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO",
                   help="scenario file (.toml) or built-in scenario name")
    p.add_argument("--out", metavar="DIR", default=None, type=out_dir,
                   help="output directory (default: results/<scenario name>)")
    p.add_argument("--duration", type=bounded(float, 0.0, 1e9, low_open=True), default=None,
                   metavar="S", help="override the scenario's duration, s")
    p.add_argument("--dt", type=bounded(float, 0.0, 1e3, low_open=True), default=None,
                   metavar="S", help="override the step, s")
    p.add_argument("--cable", choices=("taut", "hybrid"), default=None,
                   help="override the cable model: taut (rigid rod) or hybrid (may go slack)")
    p.add_argument("--record-every", type=bounded(int, 1, 2 ** 63 - 1), default=None, metavar="K",
                   help="record every K-th step (default: the scenario's)")
    p.add_argument("--thrust-limits", type=bounded(float, -1e9, 1e9), nargs=2, default=None,
                   metavar=("MIN", "MAX"), help="clamp the thrust to [MIN, MAX], N")
    p.add_argument("--restitution", type=bounded(float, 0.0, 1.0), default=None, metavar="E",
                   help="coefficient of restitution of a taut snap (hybrid cable), 0-1")
    p.add_argument("--envelope", type=bounded(float, 0.0, 1e300, low_open=True), default=None,
                   metavar="M", help="|x_L| beyond which the run counts as diverged, m")
    p.add_argument("--diagnostics", action="store_true", default=None,
                   help="also record the controller's internals (errors, q_c, R_c, W2c, u_par, "
                        "u_perp) into result.npz")
    rotors = p.add_mutually_exclusive_group()
    rotors.add_argument("--rotors", type=_rotor_table, default=None, metavar="KEY=VALUE,...",
                        help="rotors between controller and body, the [rotors] table of a scenario: "
                             "arm_length (m), thrust_max (N per rotor), yaw_coeff (m), time_constant (s)")
    rotors.add_argument("--no-rotors", action="store_true", help="drop the scenario's [rotors]")
    _add_vehicle_options(p)
    hold = p.add_mutually_exclusive_group()
    hold.add_argument("--hold-compensation", dest="hold_compensation", action="store_true", default=None,
                      help="turn the controller's zero-order-hold compensation on")
    hold.add_argument("--no-hold-compensation", dest="hold_compensation", action="store_false",
                      help="turn it off")
    p.add_argument("--w2", choices=("previous", "estimate"), default=None,
                   help="Step 1's W2 of the controller: the previous sample's or the estimate")
    p.add_argument("--no-plots", action="store_true", help="write the result only")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    _add_video_options(p)
    p.add_argument("--list", action="store_true", help="list the built-in scenarios and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_simulate)

    a = subparsers.add_parser(
        "animate", help="3-D animation (.gif or .mp4) of a saved result",
        description="Animates a result written by 'offsetquad simulate' (result.npz): "
                    "quadrotor, offset arm, cable and load. .mp4 needs ffmpeg.")
    a.add_argument("result", metavar="RESULT.npz")
    a.add_argument("--out", required=True, metavar="FILE", type=_video_file,
                   help="output file, .gif or .mp4")
    _add_video_options(a)
    a.add_argument("--start", type=bounded(float, -1e9, 1e9), default=0.0, metavar="S",
                   help="first time shown, s")
    a.add_argument("--end", type=bounded(float, -1e9, 1e9), default=None, metavar="S",
                   help="last time shown, s")
    a.add_argument("--dpi", type=bounded(int, 1, 1200), default=80,
                   help="resolution, 1-1200 (default: %(default)s)")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=run_animate)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Runs ``simulate`` or ``animate`` without the rest of the command line."""
    from .cli import OneLineParser

    parser = OneLineParser(prog="offsetquad")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    sub.required = True
    register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
