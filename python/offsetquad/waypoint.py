"""The waypoint-delivery experiment (issue 17): a rest-to-rest manoeuvre through 4 waypoints
(3 m, 8 s), the load path from :class:`offsetquad.MinSnap`, flown by C_O (paper and exact
variant) and C_Z with the rigid and the hybrid cable, every run started on its controller's
flat reference (``initial_state="reference"``).

Two load paths: ``order=7`` (minimum "pop+": C^6 everywhere, also where the motion joins its
rest) and the plain minimum-snap ``order=4`` (C^3 at the two ends: the snap steps there).
The convergence rows fly the exact variant at dt = 2, 1, 0.5 ms with the manoeuvre shifted by
:data:`OFF_GRID` s, so that its start and end fall inside an integration step: with ``order=7``
the error falls as dt^2; with ``order=4`` the exact map's moment (Omega_dot_d) steps at the
ends, and a fixed-step RK4 step across a step of its input is only first-order accurate.

:func:`run` returns the rows, :func:`markdown` the README's blocks, :func:`write` the table
and the figures (``waypoint_error.png``, ``waypoint_paths3d.png``); :func:`offsetquad.reproduce`
calls all three. About 5 s.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Dict, List, Optional

import numpy as np

from . import _core
from .files import atomic_write, save_figure
from .params import Params
from .sim import simulate

__all__ = ["WAYPOINTS", "TIMES", "ORDERS", "CONTROLLERS", "OFF_GRID", "DURATION", "trajectory", "run",
           "markdown", "write", "BLOCK_NAMES"]

#: Waypoints (m, world): 3 m along x, up and back down 0.4 m.
WAYPOINTS = np.array([[0.0, 0.0, 1.0], [1.0, 0.7, 1.4], [2.0, 0.7, 1.4], [3.0, 0.0, 1.0]])
#: Their times (s).
TIMES = np.array([0.0, 2.7, 5.3, 8.0])
#: The two load paths: MinSnap orders (7: C^6 rest ends; 4: minimum snap, C^3 rest ends).
ORDERS = (7, 4)
#: The controllers (C_O with the paper variant and default gains, C_O exact with gains C1, C_Z).
CONTROLLERS = ("C_O paper", "C_O exact", "C_Z")
#: Shift (s) of the manoeuvre in the convergence rows: its ends inside an RK4 step.
OFF_GRID = 0.2 + 1e-3 / 3
#: Simulated time (s): the manoeuvre and 4 s of rest after it.
DURATION = 12.0
#: The steps (s) of the convergence rows.
DTS = (2e-3, 1e-3, 5e-4)
#: The number of rows (runs) of :func:`run`.
ROWS = len(ORDERS) * 2 * len(CONTROLLERS) + len(ORDERS) * len(DTS)
#: The blocks of README.md that :func:`markdown` generates.
BLOCK_NAMES = ("waypoint-delivery", "waypoint-dt")


def trajectory(order: int, shift: float = 0.0) -> Any:
    """The manoeuvre's load path: ``MinSnap(WAYPOINTS, TIMES + shift, rest=True, order=order)``."""
    return _core.MinSnap(WAYPOINTS, TIMES + shift, rest=True, order=order)


def _controller(name: str, p, traj):
    if name == "C_O paper":
        return _core.OffsetController(p, traj, gains=_core.Gains())
    if name == "C_O exact":
        return _core.OffsetController(p, traj, gains=_core.Gains.exact(), variant="exact")
    return _core.ZeroOffsetController(p, traj, gains=_core.Gains())


def _row(p, experiment: str, order: int, name: str, cable: str, dt: float, shift: float) -> Dict[str, Any]:
    traj = trajectory(order, shift)
    res = simulate(p, _controller(name, p, traj), duration=DURATION, dt=dt, cable=cable,
                   initial_state="reference", warn=False)
    end = TIMES[-1] + shift
    err = np.asarray(res.load_error)
    moving, after = res.t <= end, res.t > end
    i = int(np.argmax(err))
    return {"experiment": experiment, "order": order, "controller": name, "cable": cable, "dt_s": dt,
            "shift_s": shift, "max_error_m": float(err.max()), "max_error_t_s": float(res.t[i]),
            "max_error_moving_m": float(err[moving].max()), "max_error_after_m": float(err[after].max()),
            "final_m": float(err[-1]), "min_tension_N": float(np.nanmin(res.tension)),
            "events": len(res.events), "result": res}


def run(on_row: Optional[Callable[[str], None]] = None) -> List[Dict[str, Any]]:
    """Every row: ``experiment`` "delivery" (each order, controller and cable at dt = 1 ms, on
    the step grid) and "dt" (the exact variant, rigid cable, each order, :data:`DTS`, shifted by
    :data:`OFF_GRID`). Each row: max error (m) overall, while moving and after arrival, when
    the max occurs (s), the final error, the minimum tension (N), cable events and the result.
    ``on_row(what)`` is called after each run (a progress bar)."""
    p = Params.paper()
    cases = [("delivery", o, c, cable, 1e-3, 0.0) for o in ORDERS for cable in ("taut", "hybrid") for c in CONTROLLERS]
    cases += [("dt", o, "C_O exact", "taut", dt, OFF_GRID) for o in ORDERS for dt in DTS]
    rows = []
    for case in cases:
        rows.append(_row(p, *case))
        if on_row is not None:
            on_row(f"waypoint: {case[0]}, order {case[1]}, {case[2]}, {case[3]}")
    return rows


def _pick(rows, **kw) -> Dict[str, Any]:
    return next(r for r in rows if all(r[k] == v for k, v in kw.items()))


def markdown(rows: List[Dict[str, Any]]) -> Dict[str, str]:
    """The README's blocks (:data:`BLOCK_NAMES`) from :func:`run`'s rows."""
    lines = ["| load path | cable | controller | max error (m) | at t (s) | max while moving (m) | "
             "max after arrival (m) | min tension (N) | cable events |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["experiment"] == "delivery":
            lines.append(f"| order {r['order']} | {'rigid' if r['cable'] == 'taut' else 'hybrid'} | "
                         f"{r['controller']} | {r['max_error_m']:.3g} | {r['max_error_t_s']:.2f} | "
                         f"{r['max_error_moving_m']:.3g} | {r['max_error_after_m']:.3g} | "
                         f"{r['min_tension_N']:.3f} | {r['events']} |")
    delivery = "\n".join(lines) + "\n"
    lines = ["| load path | dt (ms) | max error (m) | ratio to the next larger dt |", "|---|---|---|---|"]
    for o in ORDERS:
        prev = None
        for dt in DTS:
            e = _pick(rows, experiment="dt", order=o, dt_s=dt)["max_error_m"]
            lines.append(f"| order {o} | {dt * 1e3:g} | {e:.3g} | {'—' if prev is None else f'{prev / e:.2f}'} |")
            prev = e
    return {"waypoint-delivery": delivery, "waypoint-dt": "\n".join(lines) + "\n"}


def write(rows: List[Dict[str, Any]], out: str) -> Dict[str, str]:
    """``waypoint.md``, ``waypoint_error.png`` and ``waypoint_paths3d.png`` in ``out``; their paths."""
    import matplotlib.pyplot as plt

    paths = {}
    blocks = markdown(rows)
    text = ("## Waypoint delivery (issue 17)\n\n" + blocks["waypoint-delivery"] +
            "\n### Exact variant against dt (manoeuvre off the step grid)\n\n" + blocks["waypoint-dt"])
    paths["waypoint_md"] = os.path.join(out, "waypoint.md")
    atomic_write(paths["waypoint_md"], lambda fh: fh.write(text.encode("utf-8")))

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, sharey=True)
    colors = {"C_O paper": "tab:blue", "C_O exact": "tab:green", "C_Z": "tab:orange"}
    for i, order in enumerate(ORDERS):
        for j, cable in enumerate(("taut", "hybrid")):
            ax = axes[i, j]
            for name in CONTROLLERS:
                res = _pick(rows, experiment="delivery", order=order, cable=cable, controller=name)["result"]
                ax.semilogy(res.t, np.maximum(res.load_error, 1e-12), color=colors[name], label=name)
            for t in TIMES:
                ax.axvline(t, color="k", lw=0.5, ls=":")
            ax.set_title(f"MinSnap order {order} ({'C^6' if order == 7 else 'C^3'} rest ends), "
                         f"{'rigid' if cable == 'taut' else 'hybrid'} cable", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            if j == 0:
                ax.set_ylabel("|x_L - x_L^d| (m)")
            if i == 1:
                ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Waypoint delivery: 4 waypoints, 3 m, 8 s, dt = 1 ms, started on the reference "
                 "(dotted: waypoint times)")
    fig.tight_layout()
    paths["waypoint_error_png"] = save_figure(fig, os.path.join(out, "waypoint_error.png"))
    plt.close(fig)

    p = Params.paper()
    fig = plt.figure(figsize=(7.5, 6))
    ax = fig.add_subplot(projection="3d")
    traj = trajectory(ORDERS[0])
    xd = traj.position(np.linspace(TIMES[0], TIMES[-1], 400))
    ax.plot(*xd.T, "k--", lw=1.5, label="x_L^d (MinSnap, order 7)")
    ax.scatter(*WAYPOINTS.T, color="k", s=30, label="waypoints")
    for name in CONTROLLERS:
        res = _pick(rows, experiment="delivery", order=ORDERS[0], cable="taut", controller=name)["result"]
        ax.plot(*res.states[:, :3].T, lw=1, color=colors[name], label=f"load, {name}")
        if name == "C_O exact":
            quad = _core.quad_position(p, res.states)
            ax.plot(*quad.T, lw=0.8, alpha=0.7, color="tab:purple", label="quadrotor, C_O exact")
            for k in np.searchsorted(res.t, np.linspace(TIMES[0], TIMES[-1], 9)):
                s_point = res.states[k, :3] - p.cable_length * res.states[k, 6:9]
                ax.plot(*np.c_[res.states[k, :3], s_point], color="0.4", lw=0.7)
            ax.set_box_aspect(np.ptp(np.vstack([quad, xd]), axis=0))
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="waypoint delivery, rigid cable (cable every 1 s)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths["waypoint_paths3d_png"] = save_figure(fig, os.path.join(out, "waypoint_paths3d.png"))
    plt.close(fig)
    return paths
