"""The BENCHMARKS.md blocks computed from the stored benchmark outputs (standard library only).

``benches/results/benchmarks.json`` is written by ``benches/compare.py --out benches/results``
(benches/sidebyside.py: the side-by-side rounds, the machine, and the criterion medians of the
``cargo bench`` run just before, read from ``target/criterion``); ``benches/results/profile.json``
holds the callgrind instruction counts (see :func:`profile_table`). ``docs/blocks.py`` calls the
functions here; nothing in this file measures anything, and every verdict ("yes"/"no") is
computed from the stored numbers against issue 15's goals (:data:`GOALS`).
"""

from __future__ import annotations

import json
import pathlib
import statistics
from typing import Callable, Dict, List, Optional, Tuple

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
#: `uptime`'s 1-min load average (and the other processes' CPU use, in cores) below which the
#: machine counts as idle (issue 15).
IDLE_LOAD = 0.3


def load(root: Optional[pathlib.Path] = None, name: str = "benchmarks.json") -> dict:
    base = RESULTS if root is None else root / "benches" / "results"
    return json.loads((base / name).read_text(encoding="utf-8"))


def fmt_s(x: Optional[float]) -> str:
    """Seconds with a unit, three significant digits (as benches/sidebyside.py prints them)."""
    if x is None or x != x:
        return "-"
    for unit, f in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if x >= f or unit == "ns":
            v = x / f
            return f"{v:.3g} {unit}" if v < 1000 else f"{v:.0f} {unit}"
    return f"{x:g} s"


def _rate(x: float) -> str:
    """Per second, as mantissa e exponent (2.25e6 /s)."""
    m, e = f"{x:.2e}".split("e")
    return f"{float(m):.3g}e{int(e)} /s"


def _ratio(x: float) -> str:
    return f"{x:.3g}×" if x < 1000 else f"{x:.0f}×"


def _load(x) -> str:
    return "?" if not x else " / ".join(f"{v:.2f}" for v in x)


def idle(d: dict) -> Tuple[Optional[bool], str]:
    """The idle verdict of a run: the 1-min load average below :data:`IDLE_LOAD` when the
    Python run started, and the other processes' CPU use during it below the same (the load
    average at its end includes the benchmark itself, so it cannot be below 0.3)."""
    m = d.get("machine", {})
    start, others = m.get("loadavg"), m.get("others_cpu_cores")
    if not start or others is None:
        return None, "not recorded (benchmarks.json predates the idle check: rerun)"
    ok = start[0] < IDLE_LOAD and others < IDLE_LOAD
    return ok, "yes" if ok else "no"


def _probe(p: Optional[dict]) -> str:
    """One machine probe (examples/machine_probe.rs): 'FP ×a, lanes ×b, fresh writes ×c,
    hand-over d ns' (fresh writes: not in probes taken before it measured them)."""
    if not p:
        return "not measured"
    writes = f"fresh writes {_ratio(p['fresh_writes']['median'])}, " if "fresh_writes" in p else ""
    return (f"FP {_ratio(p['fp']['median'])}, lanes {_ratio(p['lanes']['median'])}, {writes}"
            f"hand-over {p['handover_ns']['median']:.0f} ns")


#: The probes of a run, in the order they were taken, and what each was taken around.
PROBES = (("criterion_before", "before the criterion run"), ("criterion_after", "after it"),
          ("start", "at the start of the Python run"), ("threads_before", "before its thread rows"),
          ("threads_after", "after them"), ("end", "at its end"))


def probe_lines(d: dict) -> List[str]:
    """The machine's own 1 -> 2 thread scaling around the runs (medians of the probe's
    rounds), or a note that this run has none."""
    probes = d.get("machine", {}).get("probes")
    if probes is None:
        return ["- the machine's own thread scaling: not recorded (benchmarks.json predates the probe)"]
    return ["- the machine's own 1 → 2 thread scaling and hand-over time (`examples/machine_probe.rs`: "
            "work in registers, the lane kernel on private data, fresh memory written once, a cache "
            "line passed between the two threads): " + "; ".join(f"{what}: {_probe(probes.get(k))}" for k, what in PROBES)]


def machine_line(root: Optional[pathlib.Path] = None) -> str:
    """The machine block: CPU, flags, nproc, versions, load before/after, idle verdict."""
    d = load(root)
    m = d["machine"]
    flags = m.get("cpu_flags")
    flags_txt = ", ".join(flags) if flags else "not recorded"
    others = m.get("others_cpu_cores")
    _, verdict = idle(d)
    lines = [
        f"- CPU: {m.get('cpu', '?')}; `nproc` = {m.get('nproc', '?')}; SIMD flags: {flags_txt}",
        f"- {m.get('platform', '?')}; Python {m.get('python', '?')}, NumPy {m.get('numpy', '?')}, "
        f"offsetquad {m.get('offsetquad', '?')}, MuJoCo {m.get('mujoco', '?')}, udaan {m.get('udaan', '?')}, "
        f"{m.get('rustc', 'rustc: not recorded')}",
        f"- OpenBLAS overrides: OPENBLAS_CORETYPE={m.get('OPENBLAS_CORETYPE', '?')}, "
        f"OPENBLAS_L2_SIZE={m.get('OPENBLAS_L2_SIZE', '?')}",
        f"- load average (1, 5, 15 min) at the start of the Python run {_load(m.get('loadavg'))}, at its "
        f"end {_load(m.get('loadavg_end'))}; other processes' CPU during the run: "
        + (f"{others:.2f} cores" if others is not None else "not recorded"),
        *probe_lines(d),
        f"- idle (start load and others' CPU < {IDLE_LOAD:g}): {verdict}; plan `{d['plan']['name']}`, "
        f"Python run {d.get('runtime_s', 0):.0f} s; criterion results: "
        + (f"{len(d['criterion'])} benches" if d.get("criterion") else "none in benchmarks.json"),
    ]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------
# issue 15's goals
# ---------------------------------------------------------------------------------------

def _crit(d: dict, key: str) -> Optional[float]:
    c = (d.get("criterion") or {}).get(key)
    return None if c is None else c["median"]


def _paper_plan(d: dict) -> bool:
    """The run and sweep rows are the goals' workloads only with the full plan's 40 s runs
    and 7 frequencies (--quick shortens both)."""
    plan = d.get("plan", {})
    return plan.get("run_s") == 40.0 and len(plan.get("sweep_freqs", ())) == 7


def _row(d: dict, key: str, col: str, what: str = "median_s") -> Optional[float]:
    if key in ("run", "sweep") and not _paper_plan(d):
        return None
    for r in d.get("rows", []):
        if r["key"] == key and col in r["cells"]:
            return r["cells"][col][what]
    return None


def _batch(d: dict, col: str, n: int) -> Optional[float]:
    c = d.get("batch", {}).get(col, {}).get(str(n))
    return None if c is None else c["median_s"]


def many_key(record_every: int, threads: int) -> str:
    """The key of an interleaved ``simulate_many`` row of the side-by-side run's thread rows
    (``sidebyside.MANY_CASES``)."""
    return f"simulate_many, record_every={record_every}, threads={threads}"


def _paired_ratio(one: str, two: str):
    """The median per-round ratio of the side-by-side run's interleaved thread rows ``one`` /
    ``two`` (None for a --quick plan, which measures N = 100, not 1000, or a missing row)."""
    def ratio(d: dict) -> Optional[float]:
        th = d.get("threads", {})
        if d.get("plan", {}).get("name") != "full" or one not in th or two not in th:
            return None
        return statistics.median(a / b for a, b in zip(th[one]["samples_s"], th[two]["samples_s"]))
    return ratio


_thread_ratio = _paired_ratio("threads=1", "threads=2")


def _many_ratio(record_every: int):
    """The 1 -> 2 thread ratio of the ``simulate_many`` rows recording every
    ``record_every``-th step."""
    return _paired_ratio(many_key(record_every, 1), many_key(record_every, 2))


def _div(a: Optional[float], b: Optional[float]) -> Optional[float]:
    return None if a is None or b is None or b == 0 else a / b


STACKED = "simulate_many_stacked_1000x0.25s/record_every_{}_threads_{}"
#: system-steps of one iteration of the stacked simulate_many bench (1000 systems × 250 steps).
STACKED_STEPS = 1000 * 250

#: (goal, measured by, value(d) -> number or None, format, comparison, threshold).
GOALS: List[Tuple[str, str, Callable[[dict], Optional[float]], Callable[[float], str], str, float]] = [
    ("1. `Batch.step` throughput, N = 10 000, all cores", "Python (side by side)",
     lambda d: _div(1.0, _batch(d, "oq", 10000)), _rate, ">=", 1e7),
    ("1. `Batch.step` throughput, N = 10 000, lanes, 2 threads", "criterion `batch_step_10000/lanes_threads_2`",
     lambda d: _div(10000.0, _crit(d, "batch_step_10000/lanes_threads_2")), _rate, ">=", 1e7),
    ("1. one `mj_step` / one system-step of `Batch.step` (N = 10 000)", "Python (side by side)",
     lambda d: _div(_row(d, "open_loop", "mjc"), _batch(d, "oq", 10000)), _ratio, ">=", 100.0),
    ("2. `simulate_many` closed loop, `record_every=1000`, 2 threads", "criterion `" + STACKED.format(1000, 2) + "`",
     lambda d: _div(STACKED_STEPS, _crit(d, STACKED.format(1000, 2))), _rate, ">=", 4e6),
    ("2. recording cost: every step / every 1000th, 1 thread", "criterion (the stacked `simulate_many`)",
     lambda d: _div(_crit(d, STACKED.format(1, 1)), _crit(d, STACKED.format(1000, 1))), _ratio, "<", 2.0),
    ("2. recording cost: every step / every 1000th, 2 threads", "criterion (the stacked `simulate_many`)",
     lambda d: _div(_crit(d, STACKED.format(1, 2)), _crit(d, STACKED.format(1000, 2))), _ratio, "<", 2.0),
    ("3. `flat_map_offset`", "criterion `flat_map_offset`",
     lambda d: _crit(d, "flat_map_offset"), fmt_s, "<=", 0.5e-6),
    ("3. C_O `compute` from Python (flat map on the fly)", "Python (targets, median)",
     lambda d: d.get("targets", {}).get("compute C_O", {}).get("median_s"), fmt_s, "<=", 1.2e-6),
    ("3. fresh 40 s paper run", "Python `oq.simulate` (side by side)",
     lambda d: _row(d, "run", "oq"), fmt_s, "<=", 30e-3),
    ("3. fresh 40 s paper run", "criterion `simulate_40s/fresh_controller`",
     lambda d: _crit(d, "simulate_40s/fresh_controller"), fmt_s, "<=", 30e-3),
    ("3. NumPy reference / offsetquad, 40 s paper run", "Python (side by side)",
     lambda d: _row(d, "run", "ref", "ratio"), _ratio, ">=", 1000.0),
    ("3. Fig. 5 sweep (7 f × C_O, C_Z)", "Python `oq.simulate_many` (side by side)",
     lambda d: _row(d, "sweep", "oq"), fmt_s, "<=", 0.3),
    ("4. closed-loop step (table C_O + RK4)", "criterion `closed_loop_step_table`",
     lambda d: _crit(d, "closed_loop_step_table"), fmt_s, "<=", 0.5e-6),
    ("5. vector env, per env-step at 256 envs (Rust core, 10 substeps)", "criterion `env_step_256_pool` / 256",
     lambda d: _div(_crit(d, "env_step_256_pool"), 256.0), fmt_s, "<=", 3e-6),
    ("6. thread scaling 1 → 2, `Batch.step` N = 1000", "Python (targets, median per-round ratio)",
     _thread_ratio, _ratio, ">=", 1.8),
    ("6. thread scaling 1 → 2, `simulate_many` N = 1000, every step recorded", "Python (targets, median per-round ratio)",
     _many_ratio(1), _ratio, ">=", 1.8),
    ("6. thread scaling 1 → 2, `simulate_many` N = 1000, `record_every=1000`", "Python (targets, median per-round ratio)",
     _many_ratio(1000), _ratio, ">=", 1.8),
]

_CMP = {">=": (lambda v, t: v >= t, "≥"), "<=": (lambda v, t: v <= t, "≤"), "<": (lambda v, t: v < t, "<")}


def goal_rows(d: dict) -> List[Tuple[str, str, Optional[float], str, Optional[bool]]]:
    """``(goal, measured by, value, target text, met)`` for every goal (value None: not measured)."""
    out = []
    for goal, by, value, fmt, cmp, thr in GOALS:
        try:
            v = value(d)
        except (KeyError, TypeError, ValueError):
            v = None
        test, sym = _CMP[cmp]
        out.append((goal, by, v, f"{sym} {fmt(thr)}", None if v is None else bool(test(v, thr))))
    return out


def goals_table(root: Optional[pathlib.Path] = None) -> str:
    """Issue 15's goals, each with the stored value that judges it and the verdict."""
    d = load(root)
    lines = ["| issue 15 goal | measured by | value | target | met |", "|---|---|---|---|---|"]
    for goal, by, v, target, met in goal_rows(d):
        fmt = next(f for g, b, _, f, _, _ in GOALS if g == goal and b == by)
        lines.append(f"| {goal} | {by} | {'not measured' if v is None else fmt(v)} | {target} | "
                     f"{'' if met is None else ('yes' if met else 'no')} |")
    return "\n".join(lines) + "\n"


def goals_summary(root: Optional[pathlib.Path] = None) -> str:
    """One sentence: how many goals are met, missed and not measured in the stored run."""
    rows = goal_rows(load(root))
    met = sum(1 for r in rows if r[4] is True)
    missed = [r[0] for r in rows if r[4] is False]
    none = sum(1 for r in rows if r[4] is None)
    return (f"Of the {len(rows)} rows, {met} are met, {len(missed)} missed and {none} not measured in "
            f"the stored run (not measured: a criterion bench absent from benchmarks.json, or a row that `--quick` "
            f"shortens).\n")


def udaan_agreement(root: Optional[pathlib.Path] = None) -> str:
    """udaan vs offsetquad (r = 0), open-loop swing: the stored max differences."""
    a = load(root).get("agreement") or {}
    if not a:
        return "(udaan was not installed in the stored run)\n"
    return "\n".join(f"- {k}: {v:.2g}" for k, v in a.items()) + "\n"


# ---------------------------------------------------------------------------------------
# the callgrind profile
# ---------------------------------------------------------------------------------------

def _count(x: Optional[float]) -> str:
    if x is None:
        return ""
    return f"{x / 1e6:.3g} M" if x >= 1e6 else f"{x / 1e3:.3g} k"


def profile_run(root: Optional[pathlib.Path] = None) -> str:
    """How and when the stored instruction counts were recorded."""
    p = load(root, "profile.json")
    return (f"Recorded by: {p['command']}; on {p['date']} ({p['commit_note']}). {p['provenance']}\n")


def profile_table(root: Optional[pathlib.Path] = None) -> str:
    """Instructions per call (callgrind), as ``benches/profile.py`` measured them."""
    p = load(root, "profile.json")
    lines = ["| work | instructions per call | note |", "|---|---|---|"]
    for r in p["rows"]:
        lines.append(f"| {r['work']} | {_count(r.get('after'))} | {r.get('note', '')} |")
    return "\n".join(lines) + "\n"


GENERATORS: Dict[str, Callable[[Optional[pathlib.Path]], str]] = {
    "bench-machine": machine_line,
    "bench-goals": goals_table,
    "bench-goals-summary": goals_summary,
    "bench-udaan-agreement": udaan_agreement,
    "bench-profile-run": profile_run,
    "bench-profile": profile_table,
}
