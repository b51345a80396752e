"""The experiments of Section V of the paper (Fig. 3-5, Remark 7) in one call.

:func:`reproduce` runs the closed loop of control.md §5 (RK4, zero-order hold, dt = 1 ms,
40 s, the paper's initial state, the circle of eq. 41 with A = 3 m) for the offset
controller C_O and the zero-offset controller C_Z, writes the figures and a table that puts
every number beside the paper's and beside control.md's, and returns the numbers.

It also runs the exact variant of control.md §7 (``variant="exact"`` with gains C1), its
convergence in dt, and the hybrid (slack-capable) cable. :func:`doc_blocks` turns the rows
into the tables that README.md and docs/reproduction.md include (checked by
tests/test_readme.py).

Final error = mean ‖x_L − x_L^d‖ over the last 5 s, m, ± its standard deviation over that
window.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from . import _core
from .errors import DivergenceError
from .files import atomic_write, check_out_dir, save_figure
from .params import OFFSETS, Params
from .sim import final_error, simulate

__all__ = ["reproduce", "Plan", "FULL", "QUICK", "OFFSETS", "PAPER", "SPEC", "chatter_rows",
           "chatter_markdown", "reproduction_rows", "doc_blocks", "BLOCK_NAMES"]


C_O, C_Z, C_EXACT = "C_O", "C_Z", "C_O exact"
C_O_EST = "C_O w2=estimate"     # Step 1's W2 from the feedback-free estimate (control.md §3)
C_O_C1, C_Z_C1 = "C_O (gains C1)", "C_Z (gains C1)"

# The paper's numbers (Section V text, Remark 7): key (offset, f [Hz], controller) ->
# (value in m or None, as printed).
PAPER: Dict[Tuple[str, float, str], Tuple[Optional[float], str]] = {
    ("r1", 0.0, C_O): (0.0, "≈ 0"),
    ("r1", 0.0, C_Z): (None, "non-zero"),
    ("r1", 0.3, C_O): (0.0067, "0.0067"),
    ("r1", 0.3, C_Z): (0.6, "0.6"),
    ("r2", 0.3, C_O): (1e-4, "0.0001"),
    ("r2", 0.3, C_Z): (0.1, "0.1"),
}

# control.md §6 (the paper variant, default gains) and §7 (exact variant and gains C1):
# (mean, std or None), m.
SPEC: Dict[Tuple[str, float, str], Tuple[float, Optional[float]]] = {
    ("r1", 0.0, C_O): (3e-7, None),          # "still decaying"
    ("r1", 0.0, C_Z): (0.23, None),
    ("r1", 0.3, C_O): (0.032, 0.009),
    ("r1", 0.3, C_Z): (0.48, 0.06),
    ("r2", 0.3, C_O): (0.030, 0.004),
    ("r2", 0.3, C_Z): (0.059, 0.003),
    ("r1", 0.0, C_EXACT): (7e-14, None),
    ("r1", 0.3, C_EXACT): (1.75e-6, None),
    ("r2", 0.3, C_EXACT): (1.08e-6, None),
    ("r1", 0.3, C_O_C1): (0.018, None),
    ("r2", 0.3, C_O_C1): (0.017, None),
    ("r1", 0.3, C_Z_C1): (0.166, None),
    ("r2", 0.3, C_Z_C1): (0.028, None),
}


@dataclass(frozen=True)
class Plan:
    """What to run: durations (s), steps (s), frequencies (Hz)."""

    duration: float = 40.0
    dt: float = 1e-3
    freqs: Tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
    dts: Tuple[float, ...] = (4e-3, 2e-3, 1e-3, 5e-4)           # exact-variant convergence
    f_main: float = 0.3                                          # Fig. 3, 4, Remark 7
    snapshot_times: Tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 9.0)
    snapshot_until: float = 10.0


FULL = Plan()
# 12 s puts the final-error window (7-12 s) after the initial transient, whose large-error
# burst near 2.5-4 s (C_O, r1) would otherwise dominate it.
QUICK = Plan(duration=12.0, freqs=(0.0, 0.3), snapshot_times=(0.0, 0.5, 1.0, 2.0, 4.0, 8.0),
             snapshot_until=10.0)


# ---------------------------------------------------------------------------------------
# Feature detection and single runs
# ---------------------------------------------------------------------------------------

def _exact_support(p) -> Optional[str]:
    """None when the exact variant and gains C1 are available, else the reason."""
    try:
        _core.OffsetController(p, _core.Circle(radius=3.0, frequency=0.3),
                               gains=_core.Gains.exact(), variant="exact")
    except (TypeError, ValueError, NotImplementedError) as exc:
        return f"variant='exact' refused: {exc}"
    return None


def _controller_factory(name: str) -> Callable[[Any, Any], Any]:
    if name == C_O:
        return lambda p, traj: _core.OffsetController(p, traj, gains=_core.Gains())
    if name == C_Z:
        return lambda p, traj: _core.ZeroOffsetController(p, traj, gains=_core.Gains())
    if name == C_O_EST:
        return lambda p, traj: _core.OffsetController(p, traj, gains=_core.Gains(), w2="estimate")
    if name == C_EXACT:
        return lambda p, traj: _core.OffsetController(p, traj, gains=_core.Gains.exact(),
                                                   variant="exact")
    if name == C_O_C1:
        return lambda p, traj: _core.OffsetController(p, traj, gains=_core.Gains.exact())
    if name == C_Z_C1:
        return lambda p, traj: _core.ZeroOffsetController(p, traj, gains=_core.Gains.exact())
    raise ValueError(f"controller must be one of {C_O!r}, {C_Z!r}, {C_EXACT!r}, "
                     f"{C_O_C1!r}, {C_Z_C1!r}, got {name!r}")


@dataclass
class _Job:
    experiment: str                 # "sweep", "gains_C1", "dt_convergence", "hybrid"
    offset: str
    freq: float
    controller: str
    dt: float
    duration: float
    cable: str = "taut"
    keep: bool = False              # keep the full result for the figures
    row: Dict[str, Any] = field(default_factory=dict)
    result: Any = None

    @property
    def label(self) -> str:
        extra = "" if self.cable == "taut" else f", {self.cable} cable"
        return (f"{self.experiment}: {self.controller} {self.offset} f={self.freq:g} Hz "
                f"dt={self.dt * 1e3:g} ms{extra}")


def _window_stats(res) -> Tuple[float, float]:
    """The run's final error and its std (computed by :func:`offsetquad.sim.final_error`
    when the result does not carry them)."""
    mean, std = getattr(res, "final_error", None), getattr(res, "final_error_std", None)
    if mean is None or std is None:
        m, s = final_error(np.asarray(res.t), np.asarray(res.load_error))
        mean, std = (m if mean is None else mean), (s if std is None else std)
    return float(mean), float(std)


def _after(res, name: str, t0: float = 10.0) -> np.ndarray:
    t = np.asarray(res.t)
    values = np.asarray(getattr(res, name))
    return values[t >= min(t0, t[-1])]


def _run(job: _Job, plans_params: Dict[str, Any]) -> None:
    """Runs one job and fills ``job.row`` (and ``job.result`` if ``job.keep``)."""
    p = plans_params[job.offset]
    traj = _core.Circle(radius=3.0, frequency=job.freq)
    controller = _controller_factory(job.controller)(p, traj)
    row = dict(experiment=job.experiment, offset=job.offset, f_hz=job.freq,
               controller=job.controller, cable=job.cable, dt_s=job.dt,
               duration_s=job.duration, diverged=False, note="")
    start = time.perf_counter()
    try:
        res = simulate(p, controller, duration=job.duration, dt=job.dt,
                          initial_state=None, cable=job.cable, warn=False)
    except DivergenceError as exc:
        row.update(diverged=True, note=f"diverged at t = {exc.time:.3f} s",
                   final_error_m=math.nan, final_error_std_m=math.nan)
        res = None
    except NotImplementedError as exc:    # a feature announced but not landed yet
        row.update(note=f"not implemented: {exc}", final_error_m=math.nan,
                   final_error_std_m=math.nan)
        res = None
    row["wall_s"] = time.perf_counter() - start
    if res is not None:
        row["final_error_m"], row["final_error_std_m"] = _window_stats(res)
        tension, thrust = _after(res, "tension"), _after(res, "thrust")
        row.update(min_tension_N=float(np.min(np.asarray(res.tension))),
                   min_tension_after_10s_N=float(np.min(tension)),
                   thrust_min_after_10s_N=float(np.min(thrust)),
                   thrust_max_after_10s_N=float(np.max(thrust)))
        events = list(getattr(res, "events", None) or [])
        row["slack_events"] = sum(1 for e in events if e.kind == "slack")
        row["taut_events"] = sum(1 for e in events if e.kind == "taut")
        mode = getattr(res, "mode", None)
        t = np.asarray(res.t)
        row["slack_time_s"] = (float(np.sum(np.asarray(mode) == 1) * (t[1] - t[0]))
                               if mode is not None and len(t) > 1 else 0.0)
        st = res.thrust_stats
        row.update(alternations=st["alternations"], first_alternation_s=st["first_alternation"],
                   thrust_cmd_min_N=st["min"], thrust_cmd_max_N=st["max"],
                   negative_thrust_fraction=st["negative"] / max(st["samples"], 1))
        if job.keep:
            job.result = res
    key = (job.offset, round(job.freq, 6), job.controller)
    if job.experiment in ("sweep", "gains_C1"):
        paper = PAPER.get(key)
        spec = SPEC.get(key)
        row["paper_m"] = "" if paper is None or paper[0] is None else paper[0]
        row["paper_text"] = "" if paper is None else paper[1]
        row["spec_m"] = "" if spec is None else spec[0]
        row["spec_std_m"] = "" if spec is None or spec[1] is None else spec[1]
    job.row = row


# ---------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------

class _Progress:
    """tqdm when installed, plain prints otherwise, nothing when disabled."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.enabled, self.total, self.done, self.bar = enabled, total, 0, None
        if enabled:
            try:
                from tqdm.auto import tqdm
                self.bar = tqdm(total=total, unit="run", desc="reproduce")
            except ImportError:
                self.bar = None

    def update(self, message: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(message[-60:], refresh=False)
            self.bar.update(1)
        else:
            print(f"[{self.done:3d}/{self.total}] {message}", flush=True)

    def note(self, message: str) -> None:
        if self.enabled:
            (self.bar.write if self.bar is not None else print)(message)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ---------------------------------------------------------------------------------------
# The experiment
# ---------------------------------------------------------------------------------------

def _jobs(plan: Plan, exact: bool, hybrid: bool) -> List[_Job]:
    controllers = [C_O, C_O_EST, C_Z] + ([C_EXACT] if exact else [])
    jobs = []
    for offset in OFFSETS:
        for f in plan.freqs:
            for name in controllers:
                jobs.append(_Job("sweep", offset, f, name, plan.dt, plan.duration,
                                 keep=math.isclose(f, plan.f_main)))
    for offset in OFFSETS:
        for name in (C_O_C1, C_Z_C1):
            jobs.append(_Job("gains_C1", offset, plan.f_main, name, plan.dt, plan.duration))
        if exact:
            for dt in plan.dts:
                jobs.append(_Job("dt_convergence", offset, plan.f_main, C_EXACT, dt,
                                 plan.duration))
    if hybrid:
        jobs.append(_Job("hybrid", "r1", plan.f_main, C_O, plan.dt, plan.duration,
                         cable="hybrid", keep=True))
    return jobs


def _hybrid_support(p, plan: Plan) -> Optional[str]:
    """None when ``simulate(..., cable="hybrid")`` runs, else the reason."""
    try:
        simulate(p, _core.OffsetController(p, _core.Circle(radius=3.0, frequency=plan.f_main),
                                           gains=_core.Gains()),
                    duration=10 * plan.dt, dt=plan.dt, cable="hybrid", warn=False)
    except DivergenceError:
        return None
    except (TypeError, ValueError, NotImplementedError) as exc:
        return f"cable='hybrid' refused: {exc}"
    return None


def reproduce(out_dir="results", quick: bool = False, progress: bool = True) -> dict:
    """Runs the experiments of Section V and writes figures and tables into ``out_dir``.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Directory for the outputs (created if needed). Writes ``fig3_snapshots.png``,
        ``fig4_top_view.png``, ``fig5_final_error.png`` (the paper's linear plot, r1),
        ``fig5_final_error_log.png`` (every controller, both offsets, log scale),
        ``remark7_top_view.png``, ``errors_r1.png``, ``tension_r1.png``, ``table.md``,
        ``table.csv``; with the exact variant also ``exact_dt_convergence.png``, with the
        hybrid cable ``rigid_vs_hybrid.png``; and the "real vehicle" experiment
        (:mod:`offsetquad.real_vehicle`): ``real_vehicle.md``, ``real_vehicle.csv``,
        ``real_vehicle.png``; and the waypoint delivery (:mod:`offsetquad.waypoint`):
        ``waypoint.md``, ``waypoint_error.png``, ``waypoint_paths3d.png``.
    quick : bool
        12 s runs at f = 0 and 0.3 Hz only (for tests); the numbers are then not the
        paper's (the errors are still decaying), though C_O < C_Z already holds.
    progress : bool
        Report each run (tqdm if installed, else one printed line per run).

    Returns
    -------
    dict
        ``rows`` (one dict per run, the columns of table.csv), ``sweep``
        (offset -> controller -> {"freqs", "mean", "std"}, m), ``dt_convergence``
        (offset -> {"dts" s, "errors" m, "slope"}), ``hybrid`` (rigid vs hybrid summary),
        ``available`` ({"exact": bool, "hybrid": bool}), ``unavailable`` (reasons),
        ``paths`` (name -> written file), ``runtime_s``, ``plan``.
    """
    import matplotlib.pyplot as plt

    from . import plotting  # matplotlib only when figures are wanted

    start = time.perf_counter()
    plan = QUICK if quick else FULL
    out = check_out_dir(out_dir, "out_dir")
    os.makedirs(out, exist_ok=True)
    params = {name: Params.paper().replace(offset=r) for name, r in OFFSETS.items()}

    unavailable = {}
    reason = _exact_support(params["r1"])
    if reason:
        unavailable["exact"] = reason
    reason = _hybrid_support(params["r1"], plan)
    if reason:
        unavailable["hybrid"] = reason
    available = {"exact": "exact" not in unavailable, "hybrid": "hybrid" not in unavailable}

    jobs = _jobs(plan, available["exact"], available["hybrid"])
    bar = _Progress(len(jobs), progress)
    for what, why in unavailable.items():
        bar.note(f"skipping the {what} experiments: {why}")
    for job in jobs:
        _run(job, params)
        fe = job.row["final_error_m"]
        bar.update(f"{job.label}: final error {fe:.3g} m ({job.row['wall_s']:.2f} s)")
    bar.close()

    rows = [j.row for j in jobs]
    kept = {(j.experiment, j.offset, j.controller): j.result for j in jobs if j.result is not None}
    sweep = _sweep_table(rows, plan)
    dt_conv = _dt_table(rows, plan)
    hybrid = _hybrid_summary(rows)

    paths = {}
    figs = _figures(plotting, plan, params, kept, sweep, dt_conv, out, paths)
    for fig in figs:
        plt.close(fig)
    paths["table_csv"] = _write_csv(os.path.join(out, "table.csv"), rows)
    # The "real vehicle" experiment (issue 16): its own table and figure.
    from . import real_vehicle
    bar = _Progress(real_vehicle.ROWS, progress)
    vehicle_rows = real_vehicle.run(duration=plan.duration, dt=plan.dt, on_row=bar.update)
    bar.close()
    paths.update(real_vehicle.write(vehicle_rows, out))
    # The waypoint-delivery experiment (issue 17): MinSnap rest to rest, exact variant included.
    from . import waypoint
    bar = _Progress(waypoint.ROWS, progress)
    waypoint_rows = waypoint.run(on_row=bar.update)
    bar.close()
    paths.update(waypoint.write(waypoint_rows, out))
    runtime = time.perf_counter() - start
    paths["table_md"] = _write_md(os.path.join(out, "table.md"), rows, sweep, dt_conv,
                                  hybrid, plan, available, unavailable, runtime,
                                  others={"real-vehicle": len(vehicle_rows), "waypoint": len(waypoint_rows)})
    return dict(rows=rows, sweep=sweep, dt_convergence=dt_conv, hybrid=hybrid,
                real_vehicle=[{k: v for k, v in r.items() if k != "result"} for r in vehicle_rows],
                waypoint=[{k: v for k, v in r.items() if k != "result"} for r in waypoint_rows],
                available=available, unavailable=unavailable, paths=paths,
                runtime_s=time.perf_counter() - start, plan=plan, quick=quick)


def _sweep_table(rows, plan: Plan) -> Dict[str, Dict[str, Dict[str, list]]]:
    table: Dict[str, Dict[str, Dict[str, list]]] = {}
    for row in rows:
        if row["experiment"] != "sweep":
            continue
        entry = table.setdefault(row["offset"], {}).setdefault(
            row["controller"], {"freqs": list(plan.freqs), "mean": [math.nan] * len(plan.freqs),
                                "std": [math.nan] * len(plan.freqs)})
        i = plan.freqs.index(row["f_hz"])
        entry["mean"][i], entry["std"][i] = row["final_error_m"], row["final_error_std_m"]
    return table


def _dt_table(rows, plan: Plan) -> Dict[str, Dict[str, Any]]:
    out = {}
    for offset in OFFSETS:
        sel = [r for r in rows if r["experiment"] == "dt_convergence" and r["offset"] == offset]
        if not sel:
            continue
        dts = np.array([r["dt_s"] for r in sel])
        errs = np.array([r["final_error_m"] for r in sel])
        ok = np.isfinite(errs) & (errs > 0)
        slope = (float(np.polyfit(np.log(dts[ok]), np.log(errs[ok]), 1)[0])
                 if ok.sum() >= 2 else math.nan)
        out[offset] = dict(dts=dts.tolist(), errors=errs.tolist(), slope=slope,
                           ratios=(errs[:-1] / errs[1:]).tolist())
    return out


def _hybrid_summary(rows) -> Dict[str, Any]:
    hyb = [r for r in rows if r["experiment"] == "hybrid"]
    if not hyb:
        return {}
    h = hyb[0]
    rigid = next((r for r in rows if r["experiment"] == "sweep" and r["offset"] == h["offset"]
                  and math.isclose(r["f_hz"], h["f_hz"]) and r["controller"] == h["controller"]),
                 {})
    keys = ("final_error_m", "final_error_std_m", "min_tension_N", "min_tension_after_10s_N",
            "slack_events", "taut_events", "slack_time_s", "diverged", "note")
    return {"rigid": {k: rigid.get(k) for k in keys}, "hybrid": {k: h.get(k) for k in keys}}


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------

def _figures(plotting, plan, params, kept, sweep, dt_conv, out, paths):
    import matplotlib.pyplot as plt

    figs = []

    def save(name, fig):
        path = os.path.join(out, name)
        save_figure(fig, path, dpi=120, bbox_inches="tight")
        paths[name.rsplit(".", 1)[0]] = path
        figs.append(fig)

    f = plan.f_main
    co = kept.get(("sweep", "r1", C_O))
    if co is not None:
        save("fig3_snapshots.png", plotting.plot_snapshots_3d(
            co, params["r1"], times=plan.snapshot_times, until=plan.snapshot_until,
            title=f"Fig. 3: C_O, r1, f = {f:g} Hz (first {plan.snapshot_until:g} s)"))
        save("errors_r1.png", plotting.plot_errors(co, title=f"C_O, r1, f = {f:g} Hz"))
        save("tension_r1.png", plotting.plot_tension(
            co, title=f"C_O, r1, f = {f:g} Hz, rigid cable (T < 0: a real cable is slack)"))
    for offset, name, title in (("r1", "fig4_top_view.png", "Fig. 4"),
                                ("r2", "remark7_top_view.png", "Remark 7")):
        runs = {c: kept[("sweep", offset, c)] for c in (C_O, C_Z, C_EXACT)
                if ("sweep", offset, c) in kept}
        if runs:
            save(name, plotting.plot_top_view(
                runs, title=f"{title}: top view of the last 5 s, offset {offset} = "
                            f"{OFFSETS[offset]} m, f = {f:g} Hz"))
    if "r1" in sweep:
        table = {c: (v["mean"], v["std"]) for c, v in sweep["r1"].items() if c in (C_O, C_Z)}
        styles = {C_O: dict(color="tab:blue"), C_Z: dict(color="tab:orange")}
        reference = {"paper C_O": ([0.0, 0.3], [0.0, 0.0067], dict(color="tab:blue")),
                     "paper C_Z": ([0.3], [0.6], dict(color="tab:orange"))}
        save("fig5_final_error.png", plotting.plot_final_error_vs_frequency(
            plan.freqs, table, reference=reference, styles=styles,
            title="Fig. 5: final error, offset r1 (bars: ± std over the last 5 s)"))
        table = {f"{c}, {o}": (v["mean"], v["std"]) for o in sweep for c, v in sweep[o].items()}
        colors = {C_O: "tab:blue", C_Z: "tab:orange", C_EXACT: "tab:green"}
        styles = {f"{c}, {o}": dict(color=colors.get(c), ls="-" if o == "r1" else "--",
                                    marker="o" if o == "r1" else "s")
                  for o in sweep for c in sweep[o]}
        save("fig5_final_error_log.png", plotting.plot_final_error_vs_frequency(
            plan.freqs, table, log=True, styles=styles,
            title="final error, both offsets, log scale"))
    if dt_conv:
        fig, ax = plt.subplots(figsize=(5.6, 4.4))
        for offset, d in dt_conv.items():
            plotting.plot_dt_convergence(d["dts"], d["errors"], ax=ax,
                                         label=f"C_O exact, {offset}")
        ax.set_ylabel("final error [m]")
        ax.set_title(f"exact variant (gains C1): residual vs dt, f = {f:g} Hz", fontsize=10)
        save("exact_dt_convergence.png", fig)
    hyb = kept.get(("hybrid", "r1", C_O))
    if hyb is not None and co is not None:
        save("rigid_vs_hybrid.png", plotting.plot_rigid_vs_hybrid(
            co, hyb, title=None))
    return figs


# ---------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------

CSV_COLUMNS = ["experiment", "offset", "f_hz", "controller", "cable", "dt_s", "duration_s",
               "final_error_m", "final_error_std_m", "paper_m", "paper_text", "spec_m",
               "spec_std_m", "min_tension_N", "min_tension_after_10s_N",
               "thrust_min_after_10s_N", "thrust_max_after_10s_N", "slack_events",
               "taut_events", "slack_time_s", "alternations", "first_alternation_s",
               "thrust_cmd_min_N", "thrust_cmd_max_N", "negative_thrust_fraction", "diverged",
               "note", "wall_s"]


def chatter_rows(plan: Plan = None) -> List[Dict[str, Any]]:
    """Runs only the paper variant with both choices of Step 1's W2 (``"previous"``, the
    paper's, and ``"estimate"``) on the Fig. 5 sweep (both offsets, every frequency of
    ``plan``, default :data:`FULL`) and returns their rows (the columns of table.csv)."""
    plan = FULL if plan is None else plan
    params = {name: Params.paper().replace(offset=r) for name, r in OFFSETS.items()}
    jobs = [_Job("sweep", o, f, c, plan.dt, plan.duration)
            for o in OFFSETS for f in plan.freqs for c in (C_O, C_O_EST)]
    for job in jobs:
        _run(job, params)
    return [j.row for j in jobs]


def chatter_markdown(rows) -> str:
    """The table "paper variant: Step 1's W2 from the previous sample or from the estimate"
    from reproduce's rows (``chatter_rows()`` or ``reproduce(...)["rows"]``), as Markdown."""
    by = {(r["offset"], r["f_hz"], r["controller"]): r for r in rows if r["experiment"] == "sweep"}
    lines = ["| offset | f [Hz] | W2 | final error [m] | alternations (first at) | "
             "commanded thrust [N] | negative thrust | min tension [N] |",
             "|---|---|---|---|---|---|---|---|"]
    for (o, f, c), r in sorted(by.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] != C_O)):
        if c not in (C_O, C_O_EST):
            continue
        if r["diverged"]:
            lines.append(f"| {o} | {f:g} | {'previous' if c == C_O else 'estimate'} | {r['note']} |||||")
            continue
        first = r["first_alternation_s"]
        alt = f"{r['alternations']}" + (f" ({first:.3g} s)" if first is not None else "")
        lines.append(
            f"| {o} | {f:g} | {'previous' if c == C_O else 'estimate'} | "
            f"{_num(r['final_error_m'], r['final_error_std_m'])} | {alt} | "
            f"{r['thrust_cmd_min_N']:.3g} … {r['thrust_cmd_max_N']:.3g} | "
            f"{r['negative_thrust_fraction']:.2%} | {r['min_tension_N']:.3g} |")
    return "\n".join(lines) + "\n"


def _write_csv(path, rows) -> str:
    buf = io.StringIO(newline="")
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in CSV_COLUMNS})
    atomic_write(path, lambda fh: fh.write(buf.getvalue().encode("utf-8")))
    return path


def _num(x, std=None) -> str:
    if x is None or x == "" or (isinstance(x, float) and math.isnan(x)):
        return "—"
    s = f"{x:.3g}"
    if std not in (None, "") and not (isinstance(std, float) and math.isnan(std)):
        s += f" ± {std:.2g}"
    return s


def _block(name: str, text: str) -> str:
    """``text`` between the markers that docs/ and README.md include it by."""
    return f"<!-- {name}:start -->\n{text.rstrip()}\n<!-- {name}:end -->"


def _comparison_md(rows) -> str:
    lines = ["| offset | f [Hz] | controller | this run [m] | paper [m] | control.md [m] "
             "| run / control.md |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        if row["experiment"] not in ("sweep", "gains_C1"):
            continue
        if row.get("paper_text", "") == "" and row.get("spec_m", "") == "":
            continue
        fe, spec = row["final_error_m"], row.get("spec_m", "")
        ratio = fe / spec if spec not in ("", None) and spec > 0 and math.isfinite(fe) else None
        measured = _num(fe, row["final_error_std_m"]) + (" (diverged)" if row["diverged"] else "")
        lines.append(f"| {row['offset']} | {row['f_hz']:g} | {row['controller']} | {measured} | "
                     f"{row.get('paper_text') or '—'} | "
                     f"{_num(spec, row.get('spec_std_m'))} | {_num(ratio)} |")
    return "\n".join(lines) + "\n"


def _fig5_md(sweep, plan: Plan) -> str:
    cols = [(o, c) for o in sweep for c in sweep[o]]
    lines = ["| f [Hz] | " + " | ".join(f"{c}, {o}" for o, c in cols) + " |",
             "|---" * (len(cols) + 1) + "|"]
    for i, f in enumerate(plan.freqs):
        cells = [_num(sweep[o][c]["mean"][i], sweep[o][c]["std"][i]) for o, c in cols]
        lines.append(f"| {f:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _dt_md(rows, dt_conv, plan: Plan) -> str:
    lines = ["| dt [ms] | " + " | ".join(f"{o} [m] | ratio" for o in dt_conv) + " |",
             "|---" * (1 + 2 * len(dt_conv)) + "|"]
    for i, dt in enumerate(plan.dts):
        cells = []
        for o, d in dt_conv.items():
            ratio = d["ratios"][i - 1] if i > 0 else None
            cells += [_num(d["errors"][i]), _num(ratio)]
        lines.append(f"| {dt * 1e3:g} | " + " | ".join(cells) + " |")
    cells = [c for d in dt_conv.values() for c in (f"{d['slope']:.2f}", "")]
    lines.append("| fitted slope | " + " | ".join(cells) + " |")
    exact = [r for r in rows if r["experiment"] == "sweep" and r["controller"] == C_EXACT
             and r["f_hz"] == plan.f_main and r["offset"] == "r1"]
    if exact and not exact[0]["diverged"]:
        e = exact[0]
        lines += ["", f"Exact variant, r1, f = {plan.f_main:g} Hz, after 10 s: min tension "
                  f"{e['min_tension_after_10s_N']:.3g} N (control.md: 1.26 N), thrust "
                  f"{e['thrust_min_after_10s_N']:.3g}-{e['thrust_max_after_10s_N']:.3g} N "
                  "(control.md: 7.43-7.68 N)."]
    return "\n".join(lines) + "\n"


def _hybrid_md(hybrid) -> str:
    r, h = hybrid["rigid"], hybrid["hybrid"]
    lines = ["| | rigid | hybrid |", "|---|---|---|",
             f"| final error [m] | {_num(r['final_error_m'], r['final_error_std_m'])} | "
             f"{_num(h['final_error_m'], h['final_error_std_m'])} |",
             f"| min tension [N] | {_num(r['min_tension_N'])} | {_num(h['min_tension_N'])} |",
             f"| min tension after 10 s [N] | {_num(r['min_tension_after_10s_N'])} | "
             f"{_num(h['min_tension_after_10s_N'])} |",
             f"| slack / taut events | — | {h['slack_events']} / {h['taut_events']} |",
             f"| time slack [s] | — | {_num(h['slack_time_s'])} |"]
    if h["diverged"]:
        lines.append(f"| note | | {h['note']} |")
    return "\n".join(lines) + "\n"


def _row(rows, experiment: str, offset: str, f: float, controller: str):
    for r in rows:
        if (r["experiment"], r["offset"], r["controller"]) == (experiment, offset, controller) \
                and math.isclose(r["f_hz"], f):
            return r
    return None


def _cell(r, unit: str = " m") -> str:
    if r is None:
        return "—"
    if r["diverged"]:
        return "diverged"
    return _num(r["final_error_m"], r["final_error_std_m"]) + unit


def _paper_md(rows, plan: Plan) -> str:
    """The README's table: C_O and C_Z (default gains) beside the paper's numbers."""
    lines = ["| offset | f [Hz] | C_O (ours) | C_Z (ours) | C_O paper | C_Z paper |",
             "|---|---|---|---|---|---|"]
    for o, f in (("r1", 0.0), ("r1", plan.f_main), ("r2", plan.f_main)):
        co, cz = _row(rows, "sweep", o, f, C_O), _row(rows, "sweep", o, f, C_Z)
        lines.append(f"| {o} | {f:g} | {_cell(co)} | {_cell(cz)} | {PAPER.get((o, f, C_O), (0, '—'))[1]} "
                     f"| {PAPER.get((o, f, C_Z), (0, '—'))[1]} |")
    return "\n".join(lines) + "\n"


def _exact_md(rows, plan: Plan) -> str:
    """The README's table: the paper variant with gains C1 against the exact variant."""
    lines = ["| offset | f [Hz] | paper's C_O (paper) | paper variant (ours, C1) | exact C_O (ours, C1) |",
             "|---|---|---|---|---|"]
    for o, f in (("r1", plan.f_main), ("r2", plan.f_main), ("r1", 0.0)):
        c1 = _row(rows, "gains_C1", o, f, C_O_C1)
        ex = _row(rows, "sweep", o, f, C_EXACT)
        if c1 is None:   # gains C1 run only at f_main: say so, with the default gains' run
            dflt = _row(rows, "sweep", o, f, C_O)
            c1_cell = (f"not run (C1 only at {plan.f_main:g} Hz); default gains: {_cell(dflt)}"
                       if dflt is not None else "not run")
        else:
            c1_cell = _cell(c1)
        lines.append(f"| {o} | {f:g} | {PAPER.get((o, f, C_O), (0, '—'))[1]} | {c1_cell} | "
                     f"**{_cell(ex)}** |")
    return "\n".join(lines) + "\n"


def _times(x: float) -> str:
    """A ratio to two significant digits with a thin thousands separator: ``10 000×``."""
    if not math.isfinite(x):
        return "—"
    v = float(f"{x:.2g}")
    return (f"{v:,.0f}".replace(",", "\u202f") if v >= 10 else f"{v:g}") + "×"


def _para(text: str) -> str:
    """A generated sentence block, wrapped like the hand-written prose."""
    import textwrap

    return textwrap.fill(text, width=96, break_long_words=False, break_on_hyphens=False) + "\n"


def _fe(r) -> float:
    return math.nan if r is None or r["diverged"] else r["final_error_m"]


def _paper_prose(rows, plan: Plan) -> str:
    """The README's sentences on C_O vs C_Z and vs the paper, from the sweep rows."""
    f = plan.f_main
    co, cz = _fe(_row(rows, "sweep", "r1", f, C_O)), _fe(_row(rows, "sweep", "r1", f, C_Z))
    paper_co, paper_cz = PAPER[("r1", f, C_O)][0], PAPER[("r1", f, C_Z)][0]
    cz_r2_hover = _fe(_row(rows, "sweep", "r2", 0.0, C_Z))
    c1 = [_fe(r) for r in rows if r["experiment"] == "gains_C1" and r["controller"] == C_O_C1]
    best_c1 = min((x for x in c1 if math.isfinite(x)), default=math.nan)
    cz_word = "smaller" if cz < paper_cz else "larger"
    return _para(f"As in the paper, C_O beats C_Z at every frequency ({_times(cz / co)} at {f:g} Hz "
            f"for r1), and at hover C_O converges while C_Z keeps a steady error. These gains "
            f"give C_O a residual {_times(co / paper_co)} the paper's {paper_co:g} m, and C_Z a "
            f"{cz_word} error than the paper's {paper_cz:g} m. No gains we tried bring the paper "
            f"variant below {best_c1:.2g} m (gains C1). With r2, C_Z converges at hover "
            f"({cz_r2_hover:.1g} m).")


def _exact_prose(rows, dt_conv, plan: Plan) -> str:
    """The README's sentences on the exact variant: ratio to the paper variant, dt², tension."""
    f = plan.f_main
    ex = _row(rows, "sweep", "r1", f, C_EXACT)
    c1 = _row(rows, "gains_C1", "r1", f, C_O_C1)
    d = dt_conv.get("r1")
    if ex is None or ex["diverged"] or c1 is None or not d:
        return "The exact variant's runs did not complete here.\n"
    ratios = ", ".join(f"{x:.2f}" for x in d["ratios"])
    errors = " → ".join(f"{x:.3g}" for x in d["errors"])
    dts = ", ".join(f"{x * 1e3:g}" for x in d["dts"])
    return _para(f"On the correct taut model the same controller tracks the f = {f:g} Hz circle "
            f"{_times(_fe(c1) / _fe(ex))} closer than the paper variant does (both with gains "
            f"C1, r1). The remainder is the O(dt²) error of the sampled loop: each halving of dt "
            f"divides it by {ratios} ({errors} m for dt = {dts} ms). After 10 s the minimum "
            f"tension is {ex['min_tension_after_10s_N']:.3g} N and the thrust stays within "
            f"{ex['thrust_min_after_10s_N']:.3g}-{ex['thrust_max_after_10s_N']:.3g} N.")


def _hybrid_prose(hybrid, plan: Plan) -> str:
    """The README's sentence on the hybrid run, from its summary."""
    r, h = hybrid["rigid"], hybrid["hybrid"]
    if h["diverged"]:
        return _para(f"The hybrid run {h['note']}.")
    return _para(f"From the paper's initial state the rigid model's tension falls to "
            f"{r['min_tension_N']:.2g} N in the first second, so a real cable goes slack: the "
            f"hybrid run (C_O, r1, f = {plan.f_main:g} Hz) has {h['slack_events']} slack intervals, "
            f"{h['slack_time_s']:.2g} s slack in all, and then converges like the rigid one "
            f"({h['final_error_m']:.3g} m against {r['final_error_m']:.3g} m).")


#: The blocks of the docs that :func:`doc_blocks` generates (README.md, docs/reproduction.md).
BLOCK_NAMES = ("reproduction-paper", "reproduction-exact", "reproduction-comparison",
               "reproduction-fig5", "chatter-table", "reproduction-dt", "reproduction-hybrid",
               "reproduction-paper-prose", "reproduction-exact-prose", "reproduction-hybrid-prose")


def doc_blocks(rows, plan: Plan = None) -> Dict[str, str]:
    """The Markdown tables of :data:`BLOCK_NAMES` from reproduce's rows (``reproduce(...)["rows"]``
    or :func:`reproduction_rows`): the text the docs hold between ``<!-- name:start -->`` and
    ``<!-- name:end -->`` (tests/test_readme.py checks that they are the current output).
    Blocks whose experiments did not run are left out."""
    plan = FULL if plan is None else plan
    sweep, dt_conv, hybrid = _sweep_table(rows, plan), _dt_table(rows, plan), _hybrid_summary(rows)
    out = {"reproduction-paper": _paper_md(rows, plan), "reproduction-comparison": _comparison_md(rows),
           "reproduction-fig5": _fig5_md(sweep, plan), "chatter-table": chatter_markdown(rows)}
    if dt_conv:
        out["reproduction-exact"] = _exact_md(rows, plan)
        out["reproduction-dt"] = _dt_md(rows, dt_conv, plan)
        out["reproduction-exact-prose"] = _exact_prose(rows, dt_conv, plan)
    out["reproduction-paper-prose"] = _paper_prose(rows, plan)
    if hybrid:
        out["reproduction-hybrid"] = _hybrid_md(hybrid)
        out["reproduction-hybrid-prose"] = _hybrid_prose(hybrid, plan)
    return out


def reproduction_rows(plan: Plan = None) -> List[Dict[str, Any]]:
    """Every run of :func:`reproduce` (``plan``, default :data:`FULL`) without the figures:
    the rows of table.csv (what :func:`doc_blocks` needs)."""
    plan = FULL if plan is None else plan
    params = {name: Params.paper().replace(offset=r) for name, r in OFFSETS.items()}
    jobs = _jobs(plan, _exact_support(params["r1"]) is None, _hybrid_support(params["r1"], plan) is None)
    for job in jobs:
        _run(job, params)
    return [j.row for j in jobs]


def run_count(n_table: int, others: Optional[Dict[str, int]] = None) -> str:
    """"N runs" of table.md's last line and the command's summary: the table's runs, plus
    the runs of the other experiments that the same wall time includes (real_vehicle.md,
    waypoint.md), so that the time is not read as the table's alone."""
    extra = [f"{n} {name}" for name, n in (others or {}).items() if n]
    return f"{n_table} runs" + (f" in this table (plus {' and '.join(extra)} runs)" if extra else "")


def _write_md(path, rows, sweep, dt_conv, hybrid, plan, available, unavailable,
              runtime, others: Optional[Dict[str, int]] = None) -> str:
    blocks = doc_blocks(rows, plan)
    lines = [
        "# Zeng & Sreenath, Section V: reproduction",
        "",
        f"RK4 with zero-order hold, dt = {plan.dt * 1e3:g} ms, {plan.duration:g} s, paper "
        "initial state, circle of eq. 41 (A = 3 m). Final error = mean ‖x_L − x_L^d‖ over the "
        "last 5 s (± std over that window), m. r1 = (0.05, 0.05, −0.05) m (Table II), "
        "r2 = (0, 0, −0.05) m (Remark 7). C_O, C_Z: control.md §3-§5 with its default gains; "
        "C_O exact: control.md §7 with gains C1.",
        "",
    ]
    if plan.duration < FULL.duration:
        lines += ["**Quick run**: short durations; the numbers are not comparable with the "
                  "paper or control.md.", ""]
    for what, why in unavailable.items():
        lines += [f"*Not run ({what}):* {why}", ""]
    lines += ["## Against the paper and control.md", "", _block("reproduction-comparison", blocks["reproduction-comparison"])]
    lines += ["", "## Fig. 5: final error against the orbit frequency [m]", "",
              _block("reproduction-fig5", blocks["reproduction-fig5"])]
    lines += ["", "## The paper variant's chatter: Step 1's W2 from the previous sample or the "
              "estimate", "",
              "Alternations: samples where two consecutive changes of the commanded thrust have "
              "opposite signs and both exceed 5 % of the hover thrust (control.md §3). Commanded "
              "thrust before any limit; tension of the rigid cable.", "",
              _block("chatter-table", blocks["chatter-table"])]
    if dt_conv:
        lines += ["", f"## Exact variant: residual against dt (f = {plan.f_main:g} Hz)", "",
                  "Expected O(dt²): each halving of dt divides the final error by 4.", "",
                  _block("reproduction-dt", blocks["reproduction-dt"])]
    if hybrid:
        lines += ["", f"## Rigid against hybrid cable (C_O, r1, f = {plan.f_main:g} Hz)", "",
                  _block("reproduction-hybrid", blocks["reproduction-hybrid"])]
    lines += ["", f"{run_count(len(rows), others)}, {runtime:.1f} s wall time.", ""]
    atomic_write(path, lambda fh: fh.write("\n".join(lines).encode("utf-8")))
    return path
