"""Evaluating runs (inside the Dask tasks): one output record per run, through
``simulate_many`` for batches of runs sharing their time grid, else ``simulate``."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..batch import simulate_many
from ..errors import DivergenceError
from ..scenario import Scenario
from ..sim import RUN_DEFAULTS, final_error, final_window
from .common import OUTPUTS, TOP_INPUTS


def _metrics(sc: Mapping[str, Any], t, load_error, tension, thrust, mode, diverged: bool,
             diverged_time: float, why: Optional[str] = None) -> Dict[str, Any]:
    """The output record of one run; ``why``: what stopped a diverged run (its message,
    "simulation diverged at t = ... s (step k): the controller failed: ...")."""
    t = np.asarray(t, float)
    keep = t < diverged_time if diverged else np.ones(len(t), bool)
    t, err = t[keep], np.asarray(load_error, float)[keep]
    tension, thrust = np.asarray(tension, float)[keep], np.asarray(thrust, float)[keep]
    mode = np.asarray(mode, int)[keep]
    h = sc["dt"] * sc["record_every"]
    nan = math.nan
    out = dict(status="diverged" if diverged else "ok",
               message=(why or f"diverged at t = {diverged_time:.6g} s") if diverged else "",
               diverged=bool(diverged), diverged_time=float(diverged_time) if diverged else nan,
               final_error=nan, final_error_std=nan, final_error_max=nan,
               max_error=float(err.max()) if len(t) else nan,
               min_tension=float(tension.min()) if len(t) else nan,
               thrust_min=float(thrust.min()) if len(t) else nan,
               thrust_max=float(thrust.max()) if len(t) else nan,
               slack_time=float(np.sum(mode == 1) * h),
               negative_tension_time=float(np.sum((mode == 0) & (tension < 0)) * h),
               slack_events=int(np.sum(np.diff(mode) == 1)) if len(mode) > 1 else 0)
    if not diverged and len(t):
        out["final_error"], out["final_error_std"] = final_error(t, err)
        out["final_error_max"] = float(err[final_window(t)].max())
    return out


def _error(exc: BaseException) -> Dict[str, Any]:
    out = {k: math.nan for k in OUTPUTS}
    out.update(status="error", message=f"{type(exc).__name__}: {exc}", diverged=False,
               slack_events=0)
    return out


_REFUSED = (ValueError, TypeError, NotImplementedError)


def evaluate(scenario: Mapping[str, Any]) -> Dict[str, Any]:
    """The output record of one run (a canonical scenario dict), by ``Scenario.run``, that
    is ``oq.simulate``: the serial reference path."""
    try:
        res = Scenario.from_dict(scenario).run(warn=False)     # the records keep the numbers
        diverged, t_div, why = False, math.nan, None
    except DivergenceError as exc:
        res, diverged, t_div, why = exc.result, True, float(exc.time), str(exc)
    except _REFUSED as exc:         # refused before the first sample (a reference refused at t = 0, ...)
        return _error(exc)
    return _metrics(scenario, res.t, res.load_error, res.tension, res.thrust, res.mode,
                    diverged, t_div, why)


def _evaluate_batch(group: List[Mapping[str, Any]], threads: int) -> List[Dict[str, Any]]:
    """Output records of runs sharing duration, dt, cable, record_every and the initial
    mode, in one ``simulate_many`` call (samples after a divergence are ignored)."""
    sc0 = group[0]
    envelope = sc0.get("envelope", RUN_DEFAULTS["envelope"])
    built, records = [], [None] * len(group)
    for k, scenario in enumerate(group):
        try:
            sc = Scenario.from_dict(scenario)
            ctrl = sc.build_controller()
            x0 = sc.build_initial_state(ctrl)
        except _REFUSED as exc:
            records[k] = _error(exc)
            continue
        if not np.linalg.norm(x0[:3]) <= envelope * (1.0 - 1e-12):
            # At (or beyond) the envelope: simulate_many would refuse the whole group for this
            # one start, so it goes the serial way (refused alone, or run, as it would be there).
            records[k] = evaluate(scenario)
            continue
        built.append((k, (sc.params, ctrl, x0)))
    if not built:
        return records
    try:
        out = simulate_many([b[0] for _, b in built], [b[1] for _, b in built],
                            np.stack([b[2] for _, b in built]), duration=sc0["duration"],
                            dt=sc0["dt"], cable=sc0["cable"], threads=threads,
                            record_every=sc0["record_every"], warn=False,
                            restitution=sc0.get("restitution", 0.0), envelope=envelope)
    except _REFUSED as exc:
        for k, _ in built:
            records[k] = _error(exc)
        return records
    for j, (k, _) in enumerate(built):
        if out.diverged[j] and np.isnan(out.diverged_time[j]):
            # Refused before its first sample: simulate raises ValueError(message) there.
            records[k] = _error(ValueError(out.messages[j]))
            continue
        records[k] = _metrics(sc0, out.t, out.load_error[j], out.tension[j], out.thrust[j],
                              out.mode[j], bool(out.diverged[j]), float(out.diverged_time[j]),
                              out.messages[j])
    return records


def run_chunk(runs: List[Tuple[str, Dict[str, Any]]], batch: str = "auto",
              threads: int = 1) -> List[Dict[str, Any]]:
    """The Dask task: the output records (each with its ``run_id``) of ``runs``, a list of
    ``(run_id, canonical scenario)``. ``batch`` = "auto" | "always" steps the runs with a
    taut start and equal duration, dt, cable, record_every, restitution and envelope in one
    ``simulate_many`` call (``threads`` threads); "never" (and hybrid starts, and runs with
    ``thrust_limits`` or ``rotors``) run each with ``simulate``. Both paths
    give the same records bit for bit."""
    use_batch = batch != "never"
    groups: Dict[str, List[int]] = {}
    for k, (_, sc) in enumerate(runs):
        # simulate_many: taut starts, no thrust limits; the same run options in a group
        if use_batch and sc["initial_state"]["mode"] == "taut" and "thrust_limits" not in sc \
                and not {"rotors", "wind", "drag", "sensing"} & set(sc):
            key = json.dumps([sc[x] for x in TOP_INPUTS] + [sc.get("restitution"), sc.get("envelope")])
            groups.setdefault(key, []).append(k)
    by_index: Dict[int, Dict[str, Any]] = {}
    for idx in groups.values():
        for k, rec in zip(idx, _evaluate_batch([runs[k][1] for k in idx], threads)):
            by_index[k] = rec
    return [{"run_id": rid, **(by_index[k] if k in by_index else evaluate(sc))}
            for k, (rid, sc) in enumerate(runs)]

