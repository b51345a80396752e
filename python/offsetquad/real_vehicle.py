"""The "real vehicle" experiment of issue 16: the paper's 0.3 Hz run (control.md §5) with
what a real vehicle adds, for C_O (paper and exact variants) and C_Z, rigid and hybrid cable.

The vehicle (:data:`VEHICLE`, all stated here and written into the table):

* X-layout rotors, arm 0.2 m, per-rotor limit :data:`LIMIT_HOVER` times the hover thrust
  ``(m_Q + m_L) g / 4`` (``thrust_min = 0``), yaw coefficient 0.016 m, lag 30 ms;
* Dryden wind (MIL-F-8785C) of mean 3 m/s along x, intensities 1.0 / 0.7 / 0.5 m/s, scale
  lengths 20 / 10 / 5 m, and drag: quadratic 0.05 N s²/m² per body axis on the quadrotor,
  ``C_d A`` = 0.005 m² on the load;
* motion-capture/IMU-level sensing: position 1 mm, velocity 1 cm/s, cable direction and
  attitude 0.5° (0.0087 rad), cable rate 0.05 rad/s, body rate 0.01 rad/s (standard
  deviations), measured at 200 Hz, seen 10 ms late.

Each controller also runs on the ideal plant (the paper's) for comparison. The numbers
(final error, saturation, slack time, negative thrust commands, divergence) are computed,
never typed: :func:`run` returns them and :func:`write` puts them in ``real_vehicle.md`` /
``.csv`` and the figure ``real_vehicle.png``.
"""

from __future__ import annotations

import csv
import io
import os
from typing import Any, Callable, Dict, List, Optional

import numpy as np

from . import _core
from .errors import DivergenceError
from .files import atomic_write, save_figure
from .params import Params
from .sim import simulate

__all__ = ["LIMIT_HOVER", "VEHICLE", "CONTROLLERS", "run", "write", "vehicle"]

#: Per-rotor thrust limit as a multiple of the per-rotor hover thrust.
LIMIT_HOVER = 2.5
#: The stated vehicle (see the module documentation).
VEHICLE: Dict[str, Any] = {
    "arm_length": 0.2, "yaw_coeff": 0.016, "time_constant": 0.03,
    "wind_mean": (3.0, 0.0, 0.0), "wind_intensity": (1.0, 0.7, 0.5), "wind_length_scale": (20.0, 10.0, 5.0),
    "quad_quadratic": 0.05, "load_cd_area": 0.005,
    "noise": {"x_load": 0.001, "v_load": 0.01, "q": 0.0087, "omega": 0.05, "R": 0.0087, "Omega": 0.01},
    "rate": 200.0, "delay": 0.01, "seed": 1,
}
CONTROLLERS = ("C_O", "C_O w2=estimate", "C_O exact", "C_Z")
#: The reference circle's radius (m).
RADIUS = 3.0
#: A run whose final error exceeds this (m) is lost: the load is farther from its reference
#: than the circle's radius, so it does not follow the path at all (the envelope that stops a
#: run as diverged is kilometres).
LOST_ERROR = RADIUS
#: The effects one at a time (rigid cable), to say which one a controller does not survive.
ABLATION = ("rotor limits only", "rotor lag only", "wind and drag only", "sensing only")


def _controller(name: str, p):
    traj = _core.Circle(radius=RADIUS, frequency=0.3)
    if name == "C_O":
        return _core.OffsetController(p, traj, gains=_core.Gains())
    if name == "C_O w2=estimate":
        return _core.OffsetController(p, traj, gains=_core.Gains(), w2="estimate")
    if name == "C_O exact":
        return _core.OffsetController(p, traj, gains=_core.Gains.exact(), variant="exact")
    return _core.ZeroOffsetController(p, traj, gains=_core.Gains())


def vehicle(p) -> Dict[str, Any]:
    """The keyword arguments of :func:`offsetquad.simulate` for :data:`VEHICLE` on plant ``p``."""
    v = VEHICLE
    hover = (p.quad_mass + p.load_mass) * p.gravity / 4
    return dict(
        rotors=_core.Rotors.quad_x(v["arm_length"], LIMIT_HOVER * hover, v["yaw_coeff"], v["time_constant"]),
        wind=_core.Wind.dryden(v["wind_mean"], v["wind_intensity"], v["wind_length_scale"], seed=v["seed"]),
        drag=_core.Drag(quad_quadratic=v["quad_quadratic"], load_cd_area=v["load_cd_area"]),
        sensing=_core.Sensing(noise=v["noise"], delay=v["delay"], rate=v["rate"], seed=v["seed"]))


def _ablation(p, which: str) -> Dict[str, Any]:
    full = vehicle(p)
    r = full["rotors"]
    if which == "rotor limits only":
        return {"rotors": _core.Rotors(r.positions, r.spin, r.thrust_max, r.thrust_min, yaw_coeff=r.yaw_coeff)}
    if which == "rotor lag only":
        return {"rotors": _core.Rotors(r.positions, r.spin, float("inf"), float("-inf"), yaw_coeff=r.yaw_coeff,
                                       time_constant=r.time_constant)}
    if which == "wind and drag only":
        return {"wind": full["wind"], "drag": full["drag"]}
    return {"sensing": full["sensing"]}


def _cases(p):
    for name in CONTROLLERS:
        for cable in ("taut", "hybrid"):
            for plant in ("ideal", "real"):
                yield name, cable, plant, (vehicle(p) if plant == "real" else {})
        for which in ABLATION:
            yield name, "taut", which, _ablation(p, which)


#: The number of rows (runs) of :func:`run`.
ROWS = len(CONTROLLERS) * (4 + len(ABLATION))


def run(duration: float = 40.0, dt: float = 1e-3,
        on_row: Optional[Callable[[str], None]] = None) -> List[Dict[str, Any]]:
    """Every controller, rigid and hybrid, ideal and real, and each effect alone (rigid): one
    row each (the table's columns). ``on_row(what)`` is called after each run (a progress bar)."""
    p = Params.paper()
    rows = []
    for name, cable, plant, kw in _cases(p):
        rows.append(_row(p, name, cable, plant, kw, duration, dt))
        if on_row is not None:
            on_row(f"real vehicle: {name}, {cable}, {plant}")
    return rows


def _row(p, name: str, cable: str, plant: str, kw: Dict[str, Any], duration: float, dt: float) -> Dict[str, Any]:
    diverged = None
    try:
        res = simulate(p, _controller(name, p), duration=duration, dt=dt, cable=cable, warn=False, **kw)
    except DivergenceError as exc:
        res, diverged = exc.result, float(exc.time)
    st, rs = res.thrust_stats, res.rotor_stats or {}
    slack = float(np.sum(np.diff(res.t)[np.asarray(res.mode)[:-1] == 1])) if len(res.t) > 1 else 0.0
    return {
        "controller": name, "cable": cable, "plant": plant,
        "final_error_m": float("nan") if diverged is not None else res.final_error,
        "final_error_std_m": float("nan") if diverged is not None else res.final_error_std,
        "max_error_m": float(np.max(res.load_error)),
        "diverged_at_s": diverged,
        "lost": outcome(res.final_error, diverged) != "tracks",
        "negative_thrust_fraction": st["negative"] / max(st["samples"], 1),
        "thrust_min_N": st["min"], "thrust_max_N": st["max"],
        "rotor_saturated_fraction": rs.get("saturated_fraction", 0.0),
        "slack_time_s": slack, "events": len(res.events), "result": res,
    }


def write(rows: List[Dict[str, Any]], out: str) -> Dict[str, str]:
    """``real_vehicle.md``, ``real_vehicle.csv`` and ``real_vehicle.png`` in ``out``; their paths."""
    import matplotlib.pyplot as plt

    cols = [k for k in rows[0] if k != "result"]
    paths = {}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    for r in rows:
        w.writerow({k: r[k] for k in cols})
    paths["real_vehicle_csv"] = os.path.join(out, "real_vehicle.csv")
    atomic_write(paths["real_vehicle_csv"], lambda fh: fh.write(buf.getvalue().encode("utf-8")))
    paths["real_vehicle_md"] = os.path.join(out, "real_vehicle.md")
    text = markdown(rows)
    atomic_write(paths["real_vehicle_md"], lambda fh: fh.write(text.encode("utf-8")))
    fig, axes = plt.subplots(2, len(CONTROLLERS), figsize=(4.2 * len(CONTROLLERS), 6.5), sharex=True, sharey="row")
    for j, name in enumerate(CONTROLLERS):
        for i, cable in enumerate(("taut", "hybrid")):
            ax = axes[i, j]
            for r in rows:
                if r["controller"] == name and r["cable"] == cable and r["plant"] in ("ideal", "real"):
                    res = r["result"]
                    ax.semilogy(res.t, np.maximum(res.load_error, 1e-9), label=r["plant"])
            ax.set_title(f"{name}, {'rigid' if cable == 'taut' else 'hybrid'} cable")
            ax.grid(True, which="both", alpha=0.3)
            if j == 0:
                ax.set_ylabel("|x_L - x_L^d| (m)")
            if i == 1:
                ax.set_xlabel("t (s)")
    axes[0, 0].legend()
    fig.suptitle(f"Paper run (0.3 Hz) on the ideal plant and on a real vehicle (rotors {LIMIT_HOVER:g}x hover, "
                 f"{VEHICLE['time_constant'] * 1e3:g} ms lag, Dryden wind, drag, sensor noise and delay)")
    fig.tight_layout()
    paths["real_vehicle_png"] = save_figure(fig, os.path.join(out, "real_vehicle.png"))
    plt.close(fig)
    return paths


def _fmt(x) -> str:
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return "—"
    return f"{x:.3g}"


def outcome(final_error: float, diverged_at: Optional[float]) -> str:
    """``"diverged at t = ... s"`` (the run left the envelope and stopped), ``"lost"`` (its
    final error, m, is beyond :data:`LOST_ERROR` or not finite) or ``"tracks"``."""
    if diverged_at is not None:
        return f"diverged at t = {diverged_at:.3g} s"
    return "tracks" if final_error <= LOST_ERROR else "lost"


def markdown(rows: List[Dict[str, Any]]) -> str:
    """The table of :func:`run`'s rows (and the stated vehicle)."""
    v = VEHICLE
    lines = ["## Real vehicle (issue 16)", "",
             f"Paper run (circle A = 3 m, 0.3 Hz, 40 s, dt = 1 ms, r1). Real vehicle: X rotors, arm "
             f"{v['arm_length']} m, limit {LIMIT_HOVER:g} × hover thrust per rotor, lag {v['time_constant'] * 1e3:g} ms; "
             f"Dryden wind mean {v['wind_mean']} m/s, σ {v['wind_intensity']} m/s, L {v['wind_length_scale']} m; "
             f"drag {v['quad_quadratic']} N s²/m² (quad), C_d A {v['load_cd_area']} m² (load); sensing noise "
             f"{v['noise']}, {v['rate']:g} Hz, {v['delay'] * 1e3:g} ms delay.", "",
             "| controller | cable | plant | final error (m) | max error (m) | outcome | negative thrust | "
             "thrust range (N) | rotor saturation | slack time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fe = _fmt(r["final_error_m"]) + ("" if np.isnan(r["final_error_m"]) else f" ± {_fmt(r['final_error_std_m'])}")
        lines.append(f"| {r['controller']} | {'rigid' if r['cable'] == 'taut' else 'hybrid'} | {r['plant']} | {fe} | "
                     f"{_fmt(r['max_error_m'])} | {outcome(r['final_error_m'], r['diverged_at_s'])} | {r['negative_thrust_fraction']:.1%} | "
                     f"{_fmt(r['thrust_min_N'])} .. {_fmt(r['thrust_max_N'])} | {r['rotor_saturated_fraction']:.1%} | "
                     f"{_fmt(r['slack_time_s'])} |")
    lines += ["", "Plant \"real\" has every effect above; the other plants one effect at a time (rigid cable). "
              f"A run is lost when its final error exceeds the circle's radius ({LOST_ERROR:g} m): the load does "
              "not follow the path at all; it is diverged when it left the envelope and stopped."]
    return "\n".join(lines) + "\n"
