"""Side-by-side timings of offsetquad and its alternatives, in one process (issue 5).

``python benches/compare.py [--quick] [--out DIR]`` calls :func:`run`. This is benchmark
machinery, not part of the installed package (the private attributes of udaan that it needs
are set in one adapter, :class:`UdaanPrivate`). The same work goes through

- **offsetquad** (the Rust core through its Python API, and its native loops),
- the **NumPy reference** (:mod:`offsetquad.reference`),
- **MuJoCo** (the MJCF model of the tests, :mod:`offsetquad.mjcf`, RK4 at the same dt),
  once through the project's glue (``apply_input``, ``from_mujoco``) and once as the bare
  C calls (``data.ctrl[:] = u``, ``mj_step``/``mj_forward``, ``mujoco.rollout``),
- **udaan** (its rigid-body quadrotor with a cable-suspended point mass,
  ``udaan.models.quadrotor_cspayload.QuadrotorCsPayloadBase``, and its controllers), a
  zero-offset model, compared against offsetquad with ``r = 0``.

Every row is measured by interleaving the implementations: round after round, each one
runs a calibrated loop (rotating who goes first), and the table gives the median over the
rounds and the median of the per-round ratios ``alternative / offsetquad``, so slow drifts
of a noisy machine cancel. Runs of an alternative longer than :attr:`Plan.budget_s` are
timed over a prefix of the same run and extrapolated linearly (marked ``~`` in the
table; per-step cost does not depend on the simulated time once the run is under way).

No timings are asserted anywhere; the tests only check that a table comes out.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import summary  # noqa: E402  (benches/summary.py, next to this file)

__all__ = ["Plan", "FULL", "QUICK", "Report", "run", "machine_info", "criterion_results"]

DT = 1e-3
FIG5_FREQS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
F_MAIN = 0.3
RADIUS = 3.0

#: Implementation columns of the main table, in order. ``base`` is the column the ratio
#: is taken against.
COLUMNS = (
    ("oq", "offsetquad", None),
    ("ref", "NumPy reference", "oq"),
    ("mj", "MuJoCo (project glue)", "oq"),
    ("mjc", "MuJoCo (bare C calls)", "oq"),
    ("oq0", "offsetquad, r = 0", None),
    ("ud", "udaan (r = 0)", "oq0"),
)


@dataclasses.dataclass(frozen=True)
class Plan:
    """How much to measure."""

    name: str
    rounds: int                 # interleaved rounds per row (median taken over them)
    sample_s: float             # wall time of one timed loop (the loop count is calibrated)
    run_s: float                # simulated seconds of "the paper run" (40 in the paper)
    sweep_freqs: Tuple[float, ...]
    batch_ns: Tuple[int, ...]   # N of the batch-throughput curve
    loop_max_n: int             # largest N a per-system Python loop is measured at
    durations: Tuple[float, ...]  # simulated seconds of the cost-vs-duration curve
    budget_s: float             # an alternative's run longer than this is extrapolated
    prefix_s: float             # simulated seconds of the probe that estimates a run's cost
    prefix_wall_s: float        # wall time of the prefix timed for an extrapolated run
    sweep_rounds: int


FULL = Plan("full", rounds=7, sample_s=0.05, run_s=40.0, sweep_freqs=FIG5_FREQS,
            batch_ns=(1, 3, 10, 30, 100, 300, 1000, 3000, 10000), loop_max_n=100,
            durations=(0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0), budget_s=5.0, prefix_s=0.05,
            prefix_wall_s=0.5, sweep_rounds=7)
QUICK = Plan("quick", rounds=3, sample_s=0.003, run_s=0.5, sweep_freqs=(0.0, 0.3),
             batch_ns=(1, 10, 100), loop_max_n=10, durations=(0.05, 0.1, 0.2),
             budget_s=0.05, prefix_s=0.01, prefix_wall_s=0.0, sweep_rounds=1)


# ---------------------------------------------------------------------------------------
# timing primitives
# ---------------------------------------------------------------------------------------

def _loop(fn: Callable[[], object], number: int) -> float:
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


def _calibrate(fn: Callable[[], object], sample_s: float) -> int:
    """Loop count that makes one timed sample last about ``sample_s`` (1 for
    ``sample_s <= 0``: whole runs, no warm-up call)."""
    if sample_s <= 0:
        return 1
    fn()
    once = _loop(fn, 1)
    if once < sample_s / 20:
        once = _loop(fn, max(1, int(sample_s / 20 / max(once, 1e-9))))
    return int(min(max(1, round(sample_s / max(once, 1e-9))), 10_000_000))


@dataclasses.dataclass
class Cell:
    """One implementation in one row: seconds per unit of work."""

    median: float
    samples: List[float]
    ratio: Optional[float] = None     # median of per-round ratios against the base column
    extrapolated: Optional[str] = None  # how, if the time was extrapolated
    note: str = ""

    @property
    def spread(self) -> float:
        """Relative half-width of the middle half of the samples."""
        if len(self.samples) < 4:
            return float("nan")
        q = np.percentile(self.samples, [25, 75])
        return float((q[1] - q[0]) / 2 / self.median) if self.median > 0 else float("nan")


def interleaved(cases: Dict[str, Callable[[], object]], plan: Plan, rounds: Optional[int] = None,
                scale: Optional[Dict[str, float]] = None) -> Dict[str, Cell]:
    """Times every case in ``rounds`` interleaved rounds; per-call seconds times ``scale``."""
    rounds = plan.rounds if rounds is None else rounds
    scale = scale or {}
    numbers = {k: _calibrate(fn, plan.sample_s) for k, fn in cases.items()}
    samples: Dict[str, List[float]] = {k: [] for k in cases}
    keys = list(cases)
    for r in range(rounds):
        for k in keys[r % len(keys):] + keys[:r % len(keys)]:
            samples[k].append(_loop(cases[k], numbers[k]) * scale.get(k, 1.0))
    return {k: Cell(statistics.median(v), v) for k, v in samples.items()}


def _ratios(cells: Dict[str, Cell]) -> None:
    for key, _, base in COLUMNS:
        if base and key in cells and base in cells:
            a, b = cells[key].samples, cells[base].samples
            if len(a) == len(b) and not cells[key].extrapolated and not cells[base].extrapolated:
                cells[key].ratio = statistics.median(x / y for x, y in zip(a, b))
            else:
                cells[key].ratio = cells[key].median / cells[base].median


# ---------------------------------------------------------------------------------------
# the systems
# ---------------------------------------------------------------------------------------

class _Setup:
    """Everything the cases share: parameters, states, models, controllers."""

    def __init__(self) -> None:
        import offsetquad as oq
        from offsetquad import reference as ref

        self.oq, self.ref = oq, ref
        self.p = oq.Params.paper()
        self.p0 = self.p.replace(offset=(0.0, 0.0, 0.0))
        self.s = np.asarray(oq.paper_initial_state(), dtype=float)
        self.f, self.M = self.p.hover_input()
        self.f0, self.M0 = self.p0.hover_input()
        self.M = np.asarray(self.M, dtype=float)
        self.M0 = np.asarray(self.M0, dtype=float)
        self.m = ref.model(self.p)
        self.m0 = ref.model(self.p0)
        self.mujoco = _try_import("mujoco")
        self.udaan = _try_import("udaan")
        self.unavailable: Dict[str, str] = {}
        if self.mujoco is None:
            self.unavailable["mj"] = self.unavailable["mjc"] = "mujoco is not installed"
        if self.udaan is None:
            self.unavailable["ud"] = "udaan is not installed"

    # offsetquad ---------------------------------------------------------------------
    def controller(self, p, freq=F_MAIN, zero_offset=False):
        oq = self.oq
        cls = oq.ZeroOffsetController if zero_offset else oq.OffsetController
        return cls(p, oq.Circle(RADIUS, freq))

    # NumPy reference ----------------------------------------------------------------
    def ref_controller(self, model, freq=F_MAIN, zero_offset=False):
        ref = self.ref
        cls = ref.ZeroOffsetController if zero_offset else ref.OffsetController
        return cls(model, lambda t: ref.circle(t, RADIUS, freq))

    # MuJoCo -------------------------------------------------------------------------
    def mujoco_system(self, p):
        from offsetquad import mjcf

        mj = self.mujoco
        model = mjcf.build_model(p, DT, integrator="RK4")
        data = mj.MjData(model)
        mjcf.to_mujoco(p, model, data, self.s)
        ids = [model.actuator(n).id for n in ("thrust", "moment_x", "moment_y", "moment_z")]
        spec = mj.mjtState.mjSTATE_FULLPHYSICS
        state0 = np.empty(mj.mj_stateSize(model, spec))
        mj.mj_getState(model, data, state0, spec)
        return model, data, ids, state0, spec

    # udaan --------------------------------------------------------------------------
    def udaan_system(self, p, freq=F_MAIN, wrench=False):
        """udaan's quadrotor + cable-suspended point mass with offsetquad's parameters,
        initial state and desired load circle; ``(model, reset)``."""
        from udaan.manif import S2, SO3, TS2, TSO3
        from udaan.models.quadrotor_cspayload import QuadrotorCsPayloadBase

        kw = dict(dt=DT, inner_loop_steps=4, verbose=0)
        if wrench:
            kw["input"] = "wrench"
        model = QuadrotorCsPayloadBase(**kw)
        J = np.asarray(p.inertia, dtype=float)
        model.mass, model.payload_mass, model.cable_length = p.quad_mass, p.load_mass, p.cable_length
        model.inertia = J
        model.attitude_controller.inertia = J
        UdaanPrivate.set_gravity_and_payload_model(model, p, J)
        pc = model.payload_controller
        w = 2.0 * math.pi * freq

        def setpoint(t, A=RADIUS, w=w):
            c, s = math.cos(w * t), math.sin(w * t)
            return (np.array([A * (1.0 - c), A * s, 0.0]), np.array([A * w * s, A * w * c, 0.0]),
                    np.array([A * w * w * c, -A * w * w * s, 0.0]))

        pc.setpoint = setpoint
        x = self.s
        parts = dict(payload_position=(np.array, x[0:3]), payload_velocity=(np.array, x[3:6]),
                     cable_attitude=(S2, x[6:9]), cable_angular_velocity=(TS2, x[9:12]),
                     orientation=(SO3, x[12:21].reshape(3, 3)), angular_velocity=(TSO3, x[21:24]))

        def init():  # fresh objects: udaan updates some of them in place
            return {k: ctor(np.array(a, dtype=float)) for k, (ctor, a) in parts.items()}

        def reset():
            model.reset(**init())

        reset()
        return model, reset, init


class UdaanPrivate:
    """The one place that touches udaan's private attributes; everything else here uses its
    public API (the constructor, ``reset``, ``step``, ``state``, ``simulate``, the
    controllers' ``setpoint``/``compute``).

    Why: udaan has no public way to (1) set gravity (its model and payload controller keep
    ``_g``/``_ge3``), (2) give its payload controller the plant's masses, cable length and
    inertia (they are read once from its defaults into private fields), (3) change the number
    of Euler substeps after construction (``_inner_loop_steps``, used by the agreement check),
    and (4) take one bare Euler substep of its vector field (``_zoh``, the "one derivative"
    row). Without them the comparison would run udaan on different parameters. If a udaan
    release renames these, only this class needs to change (udaan is optional: a missing or
    different udaan makes its columns "unavailable", the rest of the benchmark runs)."""

    @staticmethod
    def set_gravity_and_payload_model(model, p, J) -> None:
        """Gravity of the model, and the plant parameters inside its payload controller."""
        model._g, model._ge3 = p.gravity, np.array([0.0, 0.0, p.gravity])
        pc = model.payload_controller
        pc._quad_mass, pc._payload_mass, pc._cable_length = p.quad_mass, p.load_mass, p.cable_length
        pc._quad_inertia, pc._quad_inertia_inv = J, np.linalg.inv(J)
        pc._g, pc._ge3 = p.gravity, np.array([0.0, 0.0, p.gravity])

    @staticmethod
    def set_substeps(model, k: int) -> None:
        """``k`` Euler substeps per control step of ``DT``."""
        model._inner_loop_steps, model.h = k, DT / k

    @staticmethod
    def euler_substep(model, thrust, moment) -> None:
        """One Euler substep of the held input (udaan's vector field and update only)."""
        model._zoh(thrust, moment, model.h)


def _try_import(name):
    try:
        return __import__(name)
    except Exception:  # pragma: no cover - optional dependency missing or broken
        return None


def udaan_state(model) -> np.ndarray:
    """udaan's state as an offsetquad taut state (24,) (r = 0: the suspension point is the
    centre of mass)."""
    st = model.state
    q = np.asarray(st.cable_attitude, dtype=float)
    om = np.asarray(st.cable_angular_velocity, dtype=float)
    return np.concatenate([st.payload_position, st.payload_velocity, q, om,
                           np.asarray(st.orientation, dtype=float).reshape(9),
                           np.asarray(st.angular_velocity, dtype=float)])


def udaan_agreement(S: _Setup, duration: float = 0.5, substeps: Sequence[int] = (4, 40)) -> Dict[str, float]:
    """Max |x_L| and |R| difference, over an open-loop swing of ``duration`` s with the hover
    thrust and a small constant moment, between udaan (Euler, ``k`` substeps per ms) and offsetquad (RK4 at 1 ms), r = 0.
    First order in the substep if the two are the same system."""
    oq = S.oq
    n = int(round(duration / DT))
    moment = np.array([1e-3, -2e-3, 5e-4])
    s = S.s.copy()
    ours = [s]
    for _ in range(n):
        s = oq.step(S.p0, s, S.f0, moment, DT)
        ours.append(s)
    ours = np.array(ours)
    out = {}
    for k in substeps:
        model, reset, _ = S.udaan_system(S.p0, wrench=True)
        UdaanPrivate.set_substeps(model, k)
        reset()
        u = np.array([S.f0, *moment])
        err_x = err_r = 0.0
        for i in range(n):
            model.step(u.copy())
            x = udaan_state(model)
            err_x = max(err_x, float(np.linalg.norm(x[0:3] - ours[i + 1, 0:3])))
            err_r = max(err_r, float(np.abs(x[12:21] - ours[i + 1, 12:21]).max()))
        out[f"x_L, {k} substeps/ms"] = err_x
        out[f"R, {k} substeps/ms"] = err_r
    return out


# ---------------------------------------------------------------------------------------
# the rows
# ---------------------------------------------------------------------------------------

@dataclasses.dataclass
class Row:
    key: str
    label: str
    cells: Dict[str, Cell]
    note: str = ""


def _row_derivative(S: _Setup, plan: Plan) -> Row:
    oq, ref = S.oq, S.ref
    p, p0, s, f, M = S.p, S.p0, S.s, S.f, S.M
    cases = {
        "oq": lambda: oq.derivative(p, s, f, M),
        "ref": lambda: ref.derivative(S.m, s, f, M),
        "oq0": lambda: oq.derivative(p0, s, S.f0, S.M0),
    }
    if S.mujoco is not None:
        from offsetquad import mjcf
        mj = S.mujoco
        model, data, ids, _, _ = S.mujoco_system(p)

        def glue():  # the derivative at a given (24,) state: to_mujoco runs mj_forward
            mjcf.apply_input(p, model, data, f, M)
            mjcf.to_mujoco(p, model, data, s)
            return data.qacc

        u = np.array([f, *M])
        data.ctrl[ids] = u
        cases["mj"] = glue
        cases["mjc"] = lambda: mj.mj_forward(model, data)
    if S.udaan is not None:
        um, reset, _ = S.udaan_system(p0, wrench=True)
        counter = [0]
        f0 = np.float64(S.f0)  # udaan's _zoh needs a NumPy scalar (float * SO3 fails)

        def ud():  # one Euler substep: udaan's vector field and update, nothing else
            counter[0] += 1
            if counter[0] % 4000 == 0:
                reset()
            UdaanPrivate.euler_substep(um, f0, S.M0)

        cases["ud"] = ud
    return Row("derivative", "one derivative", interleaved(cases, plan),
               "MuJoCo: mj_forward at the current MjData (glue: apply_input + to_mujoco of the "
               "(24,) state, which runs mj_forward); udaan has no "
               "derivative function: one `_zoh` Euler substep (vector field + update)")


def _row_open_loop(S: _Setup, plan: Plan) -> Row:
    oq, ref = S.oq, S.ref
    p, p0, s, f, M = S.p, S.p0, S.s, S.f, S.M
    cases = {
        "oq": lambda: oq.step(p, s, f, M, DT),
        "ref": lambda: ref.step(S.m, s, f, M, DT),
        "oq0": lambda: oq.step(p0, s, S.f0, S.M0, DT),
    }
    if S.mujoco is not None:
        from offsetquad import mjcf
        mj = S.mujoco
        model, data, ids, state0, spec = S.mujoco_system(p)
        u = np.array([f, *M])
        k = [0]

        def bare():
            k[0] += 1
            if k[0] % 4000 == 0:
                mj.mj_setState(model, data, state0, spec)
            data.ctrl[ids] = u
            mj.mj_step(model, data)

        def glue():
            k[0] += 1
            if k[0] % 4000 == 0:
                mj.mj_setState(model, data, state0, spec)
            mjcf.apply_input(p, model, data, f, M)
            mj.mj_step(model, data)

        cases["mj"], cases["mjc"] = glue, bare
    if S.udaan is not None:
        um, reset, _ = S.udaan_system(p0, wrench=True)
        u0 = np.array([S.f0, *S.M0])
        c = [0]

        def ud():
            c[0] += 1
            if c[0] % 4000 == 0:
                reset()
            um.step(u0.copy())

        cases["ud"] = ud
    return Row("open_loop", "one open-loop step (1 ms)", interleaved(cases, plan),
               "RK4 + projection (offsetquad, NumPy), MuJoCo RK4 at 1 ms; udaan: 4 Euler "
               "substeps of 0.25 ms (its default is 4 per outer step), the same 4 vector-field "
               "evaluations per ms")


class _ClosedLoop:
    """A closed loop stepped one control period per call, restarted every ``period_s``."""

    def __init__(self, step: Callable[[float], None], reset: Callable[[], None], period_s: float = 20.0):
        self.k, self.n, self._step, self._reset = 0, int(period_s / DT), step, reset
        reset()

    def __call__(self) -> None:
        self._step(self.k * DT)
        self.k += 1
        if self.k >= self.n:
            self.k = 0
            self._reset()


def _closed_loops(S: _Setup, freq: float = F_MAIN, zero_offset: bool = False) -> Dict[str, Callable[[], None]]:
    """One closed-loop step per call, for every implementation (C_O, or C_Z)."""
    oq, ref = S.oq, S.ref
    p, p0 = S.p, S.p0
    out: Dict[str, Callable[[], None]] = {}

    def oq_loop(pp, ctrl):
        box = [S.s]

        def step(t):
            f, M = ctrl.compute(t, box[0])
            box[0] = oq.step(pp, box[0], f, M, DT)

        def reset():
            box[0] = S.s
            ctrl.reset()

        return _ClosedLoop(step, reset)

    out["oq"] = oq_loop(p, S.controller(p, freq, zero_offset))
    out["oq0"] = oq_loop(p0, S.controller(p0, freq))
    rbox = [S.s]
    rc = S.ref_controller(S.m, freq, zero_offset)

    def rstep(t):
        f, M = rc.compute(t, rbox[0])
        rbox[0] = ref.step(S.m, rbox[0], f, M, DT)

    def rreset():
        rbox[0] = S.s
        rc.reset()

    out["ref"] = _ClosedLoop(rstep, rreset)
    if S.mujoco is not None:
        from offsetquad import mjcf
        mj = S.mujoco
        model, data, ids, state0, spec = S.mujoco_system(p)
        mc = S.controller(p, freq, zero_offset)

        def mstep(t):
            f, M = mc.compute(t, mjcf.from_mujoco(p, model, data))
            mjcf.apply_input(p, model, data, f, M)
            mj.mj_step(model, data)

        def mreset():
            mj.mj_setState(model, data, state0, spec)
            mc.reset()

        out["mj"] = _ClosedLoop(mstep, mreset)
    if S.udaan is not None:
        um, ureset, _ = S.udaan_system(p0, freq)
        pc = um.payload_controller

        def ustep(t):
            um.step(pc.compute(um.t, um.state))

        out["ud"] = _ClosedLoop(ustep, ureset)
    return out


def _row_closed_loop(S: _Setup, plan: Plan) -> Row:
    cells = interleaved(_closed_loops(S), plan)
    return Row("closed_loop", "one closed-loop step (1 ms, Python loop)", cells,
               "controller + step driven from Python. offsetquad, NumPy: C_O, r1, 0.3 Hz; "
               "MuJoCo: from_mujoco + offsetquad's C_O + apply_input + mj_step; udaan: its "
               "QuadCSPayloadController + GeometricAttitudeController + 4 Euler substeps")


def _run_cases(S: _Setup, duration: float, freq: float = F_MAIN, zero_offset: bool = False,
               fresh: bool = True) -> Dict[str, Callable[[], object]]:
    """A whole closed-loop run of ``duration`` s per call."""
    oq, ref = S.oq, S.ref
    p, p0 = S.p, S.p0
    cases: Dict[str, Callable[[], object]] = {
        "oq": lambda: oq.simulate(p, S.controller(p, freq, zero_offset), duration, DT),
        "oq0": lambda: oq.simulate(p0, S.controller(p0, freq), duration, DT),
        "ref": lambda: ref.simulate(S.m, S.ref_controller(S.m, freq, zero_offset), duration, DT,
                                    initial_state=S.s),
    }
    if S.mujoco is not None:
        from offsetquad import mjcf
        mj = S.mujoco
        model, data, ids, state0, spec = S.mujoco_system(p)

        def mrun():
            mc = S.controller(p, freq, zero_offset)
            mj.mj_setState(model, data, state0, spec)
            n = int(round(duration / DT))
            for k in range(n):
                f, M = mc.compute(k * DT, mjcf.from_mujoco(p, model, data))
                mjcf.apply_input(p, model, data, f, M)
                mj.mj_step(model, data)
            return mjcf.from_mujoco(p, model, data)

        cases["mj"] = mrun
    if S.udaan is not None:
        def urun():
            um, _, init = S.udaan_system(p0, freq)
            um.simulate(duration - 1e-9, **init())
            return um.state

        cases["ud"] = urun
    return cases


def _timed_runs(S: _Setup, plan: Plan, duration: float, freq: float = F_MAIN,
                zero_offset: bool = False, rounds: Optional[int] = None,
                keys: Optional[Sequence[str]] = None) -> Dict[str, Cell]:
    """Whole runs, interleaved. An alternative whose run would exceed ``plan.budget_s``
    (estimated from a ``plan.prefix_s`` probe) is timed on the prefix of the same run
    that takes about ``plan.prefix_wall_s`` and extrapolated linearly."""
    rounds = plan.rounds if rounds is None else rounds
    full = _run_cases(S, duration, freq, zero_offset)
    probe_d = min(plan.prefix_s, duration)
    probe = _run_cases(S, probe_d, freq, zero_offset)
    cases, scale, how = {}, {}, {}
    for k, fn in full.items():
        if keys is not None and k not in keys:
            continue
        if k in ("oq", "oq0"):
            cases[k] = fn
            continue
        est = _loop(probe[k], 1) * duration / probe_d
        if est <= plan.budget_s:
            cases[k] = fn
            continue
        pre = min(duration, max(probe_d, round(duration * plan.prefix_wall_s / est / DT) * DT))
        cases[k] = _run_cases(S, pre, freq, zero_offset)[k] if pre != probe_d else probe[k]
        scale[k] = duration / pre
        how[k] = f"first {pre:g} s of the run timed, x{scale[k]:.4g}"
    sub = dataclasses.replace(plan, sample_s=0.0)  # one run per sample
    cells = interleaved(cases, sub, rounds=rounds, scale=scale)
    for k, h in how.items():
        cells[k].extrapolated = h
    return cells


def _row_run(S: _Setup, plan: Plan) -> Row:
    cells = _timed_runs(S, plan, plan.run_s)
    return Row("run", f"a {plan.run_s:g} s paper run (C_O, 1 ms)", cells,
               "`oq.simulate` with a fresh controller (its feed-forward table filled during the run, "
               "every step recorded); NumPy: `reference.simulate`; MuJoCo: the Python loop of "
               "the closed-loop row; udaan: `simulate(tf)`")


def _row_sweep(S: _Setup, plan: Plan) -> Row:
    """The Fig. 5 sweep: every frequency x (C_O, C_Z), ``run_s`` at 1 ms."""
    oq = S.oq
    p, p0 = S.p, S.p0
    freqs = plan.sweep_freqs
    n_runs = 2 * len(freqs)

    def oq_sweep(pp, zero_both=False):
        ctrls = [S.controller(pp, f, z and not zero_both) for f in freqs for z in (False, True)]
        return oq.simulate_many(pp, ctrls, S.s, plan.run_s, DT, record_every=10)

    def oq_serial():
        for f in freqs:
            for z in (False, True):
                oq.simulate(p, S.controller(p, f, z), plan.run_s, DT)

    cases = {"oq": lambda: oq_sweep(p), "oq0": lambda: oq_sweep(p0, zero_both=True),
             "oq_serial": oq_serial}
    sub = dataclasses.replace(plan, sample_s=0.0)
    cells = interleaved(cases, sub, rounds=plan.sweep_rounds)
    serial = cells.pop("oq_serial")
    cells["oq"].note = f"serial loop of oq.simulate: {_fmt_s(serial.median)}"
    # The alternatives: every (frequency, controller) run timed as in the run row at the
    # frequencies' extremes, the sweep the sum (extrapolated, never run in full).
    for k in ("ref", "mj", "ud"):
        if k in S.unavailable:
            continue
        total = 0.0
        for z in (False, True):
            if k == "ud" and z:
                continue  # one udaan controller: its run counted twice below
            per_f = []
            for f in (freqs[0], freqs[-1]):
                c = _timed_runs(S, dataclasses.replace(plan, budget_s=0.0), plan.run_s, f, z,
                                rounds=1, keys=(k,))
                per_f.append(c[k].median)
            total += statistics.mean(per_f) * len(freqs) * (2 if k == "ud" else 1)
        cells[k] = Cell(total, [total], extrapolated=f"the sum of {n_runs} runs, each timed on a "
                        f"prefix as in the run row, at f = {freqs[0]:g} and {freqs[-1]:g} Hz")
    return Row("sweep", f"Fig. 5 sweep ({len(freqs)} f x C_O, C_Z, {plan.run_s:g} s each)", cells,
               "offsetquad: one `simulate_many` call (every core, record_every=10); udaan has one "
               "controller (r = 0: C_O = C_Z), run 2 x per frequency")


# ---------------------------------------------------------------------------------------
# batches and scaling
# ---------------------------------------------------------------------------------------

def _batch_states(S: _Setup, n: int) -> np.ndarray:
    oq = S.oq
    x = np.tile(S.s, (n, 1))
    # the same state rotated a little, so that no two systems are equal
    a = 1e-4 * np.arange(n)
    c, s = np.cos(a), np.sin(a)
    R = x[:, 12:21].reshape(n, 3, 3)
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    x[:, 12:21] = (Rz @ R).reshape(n, 9)
    x[:, 6:9] = np.einsum("nij,j->ni", Rz, S.s[6:9])
    x[:, 9:12] = np.einsum("nij,j->ni", Rz, S.s[9:12])
    oq.derivative(S.p, x, 0.0, np.zeros(3))  # checks them
    return x


def batch_curve(S: _Setup, plan: Plan) -> Dict[str, Dict[int, Cell]]:
    """Seconds per system-step of one batch step of N systems, for every N of the plan."""
    oq, ref = S.oq, S.ref
    p, p0, f, M = S.p, S.p0, S.f, S.M
    out: Dict[str, Dict[int, Cell]] = {}
    nthreads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    for n in plan.batch_ns:
        x = _batch_states(S, n)
        cases: Dict[str, Callable[[], object]] = {}
        batches = {f"oq_t{t}": oq.Batch(p, x, threads=t) for t in (1, 2)}
        batches["oq"] = oq.Batch(p, x)
        batches["oq0"] = oq.Batch(p0, x)
        fn = {"oq0": S.f0}
        for k, b in batches.items():
            cases[k] = (lambda b=b, ff=fn.get(k, f), mm=(S.M0 if k == "oq0" else M): b.step(ff, mm, 1e-6))
        cases["oq_func"] = lambda x=x: oq.step(p, x, f, M, DT)
        if n <= plan.loop_max_n:
            rows = list(x)
            cases["ref"] = lambda rows=rows: [ref.step(S.m, r, f, M, DT) for r in rows]
        if S.mujoco is not None:
            mj = S.mujoco
            from mujoco import rollout
            model, data, ids, state0, spec = S.mujoco_system(p)
            datas = [mj.MjData(model) for _ in range(nthreads)]
            init = np.tile(state0, (n, 1))
            ctrl = np.zeros((n, 1, model.nu))
            ctrl[:, 0, ids] = np.array([f, *M])
            st = np.empty((n, 1, init.shape[1]))
            sens = np.empty((n, 1, model.nsensordata))
            cases["mjc"] = (lambda init=init, ctrl=ctrl, st=st, sens=sens, model=model, datas=datas:
                            rollout.rollout(model, datas, init, ctrl, nstep=1, state=st,
                                            sensordata=sens, persistent_pool=True))
            if n <= plan.loop_max_n:
                mdatas = []
                for _ in range(n):
                    d = mj.MjData(model)
                    mj.mj_setState(model, d, state0, spec)
                    mdatas.append(d)
                u = np.array([f, *M])

                def mloop(mdatas=mdatas, model=model, u=u):
                    for d in mdatas:
                        d.ctrl[ids] = u
                        mj.mj_step(model, d)
                cases["mj"] = mloop
        if S.udaan is not None and n <= plan.loop_max_n:
            models = [S.udaan_system(p0, wrench=True)[0] for _ in range(n)]
            u0 = np.array([S.f0, *S.M0])
            cases["ud"] = lambda models=models, u0=u0: [m.step(u0.copy()) for m in models]
        cells = interleaved(cases, plan, scale={k: 1.0 / n for k in cases})
        for k, c in cells.items():
            out.setdefault(k, {})[n] = c
        if S.mujoco is not None:
            from mujoco import rollout
            try:
                rollout.shutdown_persistent_pool()
            except Exception:  # pragma: no cover - older mujoco
                pass
    return out


BATCH_LABELS = {
    "oq": "offsetquad Batch.step (all cores)",
    "oq_t1": "offsetquad Batch.step, threads=1",
    "oq_t2": "offsetquad Batch.step, threads=2",
    "oq_func": "offsetquad oq.step(p, (N,24), ...) (allocates)",
    "oq0": "offsetquad Batch.step, r = 0",
    "ref": "NumPy reference, loop of step",
    "mj": "MuJoCo, loop of mj_step (N MjData)",
    "mjc": "MuJoCo rollout.rollout, nstep=1 (all cores)",
    "ud": "udaan, loop of step (N models, r = 0)",
}


def duration_curve(S: _Setup, plan: Plan) -> Dict[str, Dict[float, Cell]]:
    """Seconds of one closed-loop run against the simulated duration."""
    out: Dict[str, Dict[float, Cell]] = {}
    for d in plan.durations:
        cells = _timed_runs(S, plan, d, rounds=2)
        for k, c in cells.items():
            out.setdefault(k, {})[d] = c
    return out


def python_targets(S: _Setup, plan: Plan) -> Dict[str, Cell]:
    """The per-call Python targets, interleaved: oq.step on one state, compute of C_O and
    C_Z at an arbitrary time (flat map on the fly) and at a grid time after a run has
    tabulated the feed-forward, the bare call overhead of a trivial binding."""
    oq = S.oq
    p, s, f, M = S.p, S.s, S.f, S.M
    c_o = S.controller(p)
    c_z = S.controller(p, zero_offset=True)
    c_tab = S.controller(p)
    oq.simulate(p, c_tab, plan.run_s, DT, record_every=max(1, int(plan.run_s / DT)))
    n_tab = int(plan.run_s / DT)
    k = [0]

    def tab():
        k[0] = (k[0] + 1) % n_tab
        return c_tab.compute(k[0] * DT, s)

    t = [0.0]

    def on_the_fly(c):
        def call():
            t[0] += 1.2345e-4
            return c.compute(t[0], s)
        return call

    cases = {
        "step": lambda: oq.step(p, s, f, M, DT),
        "derivative": lambda: oq.derivative(p, s, f, M),
        "compute C_O": on_the_fly(c_o),
        "compute C_Z": on_the_fly(c_z),
        "compute C_O (table)": tab,
        "total_mass (bare binding call)": lambda: p.total_mass,
    }
    return interleaved(cases, dataclasses.replace(plan, sample_s=plan.sample_s / 2),
                       rounds=2 * plan.rounds + 1)


#: The interleaved simulate_many rows of :func:`thread_scaling`: N systems sharing one C_O for
#: 0.25 s (as criterion's stacked rows), every step recorded and every 1000th.
MANY_CASES = {summary.many_key(re, k): (re, k) for re in (1, 1000) for k in (1, 2)}


def thread_scaling(S: _Setup, plan: Plan, n: int = 1000) -> Dict[str, Cell]:
    """Batch stepping at N on 1 and 2 threads, interleaved (the 1.8x target, goal 6); then
    ``oq.simulate_many`` of N systems (0.25 s, ``warn=False``: no Python warnings emitted,
    the result built as always) every step recorded and every 1000th on 1 and 2 threads,
    interleaved in rounds of their own (calls of ~0.1 s between the batch's microsecond
    steps would leave the team's helper parked at each batch sample)."""
    oq = S.oq
    x = _batch_states(S, n)
    b1, b2, ball = oq.Batch(S.p, x, threads=1), oq.Batch(S.p, x, threads=2), oq.Batch(S.p, x)
    x1 = x[:1].copy()
    s1, sall = oq.Batch(S.p, x1, threads=1), oq.Batch(S.p, x1)
    f, M = S.f, S.M
    cases = {"threads=1": lambda: b1.step(f, M, 1e-6), "threads=2": lambda: b2.step(f, M, 1e-6),
             "threads=None": lambda: ball.step(f, M, 1e-6),
             "N=1, threads=1": lambda: s1.step(f, M, 1e-6),
             "N=1, threads=None": lambda: sall.step(f, M, 1e-6)}
    out = interleaved(cases, dataclasses.replace(plan, sample_s=plan.sample_s / 2),
                      rounds=2 * plan.rounds + 1)
    ctrl, x0 = oq.OffsetController(S.p, oq.Circle(3.0, 0.3)), np.tile(S.s, (n, 1))
    many = {name: (lambda re=re, k=k: oq.simulate_many(S.p, ctrl, x0, duration=0.25, dt=1e-3,
                                                       record_every=re, threads=k, warn=False))
            for name, (re, k) in MANY_CASES.items()}
    return {**out, **interleaved(many, plan, rounds=2 * plan.rounds + 1)}


# ---------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------

def _scaling_line(label: str, one: Cell, two: Cell) -> str:
    """A targets-table row of a 1 -> 2 thread pair: medians and the median per-round ratio,
    best rounds and their ratio, each against the 1.8x target."""
    a, b = one.samples, two.samples
    sp, best = statistics.median(x / y for x, y in zip(a, b)), min(a) / min(b)
    return (f"| {label} | {_fmt_s(one.median)} → {_fmt_s(two.median)}: {sp:.2f}× | {_fmt_s(min(a))} → "
            f"{_fmt_s(min(b))}: {best:.2f}× | ≥ 1.8× | {'yes' if sp >= 1.8 else 'no'}/{'yes' if best >= 1.8 else 'no'} |")


# Seconds with a unit, three significant digits: one definition, in benches/summary.py (which
# docs/blocks.py imports without this heavy module).
_fmt_s = summary.fmt_s


def _fmt_load(x) -> str:
    return "?" if not x else "/".join(f"{v:.1f}" for v in x)


def _fmt_ratio(r: Optional[float]) -> str:
    if r is None:
        return ""
    return f"{r:.2g}×" if r < 10 else f"{r:.0f}×"


def machine_info() -> Dict[str, object]:
    """nproc, CPU model, OS, library versions and the OpenBLAS variables of this process."""
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover - not Linux
        cpu = platform.processor() or "unknown"
    flags: List[str] = []
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    flags = [f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f") if f in have]
                    break
    except OSError:  # pragma: no cover - not Linux
        pass
    info: Dict[str, object] = {
        "cpu_flags": flags,
        "nproc": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "cpu": cpu, "python": platform.python_version(), "platform": platform.platform(),
        "numpy": np.__version__,
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE", "(unset)"),
        "OPENBLAS_L2_SIZE": os.environ.get("OPENBLAS_L2_SIZE", "(unset)"),
    }
    for name in ("offsetquad", "mujoco", "udaan"):
        try:
            from importlib.metadata import version
            info[name] = version(name)
        except Exception:
            info[name] = "not installed"
    try:
        import subprocess
        info["rustc"] = subprocess.run(["rustc", "--version"], capture_output=True, text=True,
                                       timeout=10).stdout.strip() or "rustc: not found"
    except (OSError, subprocess.SubprocessError):
        info["rustc"] = "rustc: not found"
    try:
        info["loadavg"] = os.getloadavg()
    except OSError:  # pragma: no cover
        pass
    return info


def _target_dir() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    return os.environ.get("CARGO_TARGET_DIR") or os.path.join(here, "..", "target")


def machine_probe() -> Optional[Dict[str, object]]:
    """What ``examples/machine_probe.rs`` prints (the machine's own 1 -> 2 thread scaling of
    register-only floating-point work and of the lane kernel on private data, and the
    hand-over time of a cache line between the two threads), or None when its binary is not
    built (``cargo build --release --example machine_probe``)."""
    import subprocess
    exe = os.path.join(_target_dir(), "release", "examples", "machine_probe")
    if not os.path.exists(exe):
        return None
    try:
        out = subprocess.run([exe], capture_output=True, text=True, timeout=120, check=True).stdout
        return json.loads(out.strip().splitlines()[-1])
    except (OSError, subprocess.SubprocessError, ValueError, IndexError):
        return None


def criterion_probes() -> Dict[str, object]:
    """The machine probes stored around the last ``cargo bench`` (``target/machine_probe_
    criterion_{before,after}.json``, written by the benchmark commands of BENCHMARKS.md)."""
    out: Dict[str, object] = {}
    for when in ("before", "after"):
        try:
            with open(os.path.join(_target_dir(), f"machine_probe_criterion_{when}.json")) as fh:
                out[f"criterion_{when}"] = json.loads(fh.read().strip().splitlines()[-1])
        except (OSError, ValueError, IndexError):
            pass
    return out


def busy_cpu_s() -> Optional[float]:
    """CPU seconds the whole machine has been busy (all CPUs, /proc/stat), or None."""
    try:
        with open("/proc/stat") as fh:
            f = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):  # pragma: no cover - not Linux
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = (f + [0] * 8)[:8]
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def own_cpu_s() -> float:
    """CPU seconds of this process (all its threads)."""
    t = os.times()
    return t.user + t.system


def criterion_results(target_dir: Optional[str] = None) -> Dict[str, Dict[str, float]]:
    """Median and 95 % interval (s) of every criterion bench found under
    ``target/criterion`` (from the last ``cargo bench``; a separate process)."""
    if target_dir is None:
        here = os.path.dirname(os.path.abspath(__file__))
        target_dir = os.path.join(os.environ.get("CARGO_TARGET_DIR") or os.path.join(here, "..", "target"),
                                  "criterion")
    out: Dict[str, Dict[str, float]] = {}
    if not os.path.isdir(target_dir):
        return out
    for root, dirs, files in os.walk(target_dir):
        if os.path.basename(root) == "new" and "estimates.json" in files:
            name = os.path.relpath(os.path.dirname(root), target_dir)
            try:
                with open(os.path.join(root, "estimates.json")) as fh:
                    est = json.load(fh)
                med = est["median"]
                out[name.replace(os.sep, "/")] = {
                    "median": med["point_estimate"] * 1e-9,
                    "lo": med["confidence_interval"]["lower_bound"] * 1e-9,
                    "hi": med["confidence_interval"]["upper_bound"] * 1e-9}
            except (OSError, KeyError, ValueError):
                continue
    return out


#: The Rust-side targets: criterion bench id, what it is, target (s) or None.
RUST_TARGETS = (
    ("derivative", "one taut derivative", 0.25e-6),
    ("rk4_step", "one RK4 step + projection (4 derivatives)", None),
    ("controller_table", "one C_O call, feed-forward from the table", None),
    ("closed_loop_step_table", "one closed-loop step as simulate runs it (table C_O + RK4)", 1e-6),
    ("controller_paper", "one C_O call, flat map on the fly", None),
    ("closed_loop_step", "one closed-loop step, flat map on the fly", None),
    ("flat_map_offset", "flat map with the offset (r1)", None),
    ("flat_map_offset_fixed_point", "flat map with the offset, the previous fixed-point solver", None),
    ("flat_map_zero_offset", "flat map, r = 0 (one pass)", None),
    ("trajectory_derivatives", "Circle: 7 derivatives", None),
    ("exact_map_eval_with_derivatives", "exact flat map, one evaluation", None),
    ("simulate_40s/fresh_controller", "40 s paper run, fresh controller (table filled during the run)", None),
    ("simulate_40s/table_reused", "40 s paper run, table reused, every step recorded", None),
    ("simulate_40s/table_reused_record_every_1000", "40 s paper run, table reused, every 1000th step recorded", None),
    ("batch_step_1000/scalar_serial", "N = 1000 batch step, one system at a time, serial", None),
    ("batch_step_1000/scalar_threads_1", "N = 1000 batch step, one system at a time, 1-thread pool", None),
    ("batch_step_1000/scalar_threads_2", "N = 1000 batch step, one system at a time, 2-thread pool", None),
    ("batch_step_1000/lanes_serial", "N = 1000 batch step, lane kernel, serial", None),
    ("batch_step_1000/lanes_threads_1", "N = 1000 batch step, lane kernel, 1-thread pool", None),
    ("batch_step_1000/lanes_threads_2", "N = 1000 batch step, lane kernel, 2-thread pool", None),
    ("batch_step_1000/lanes_team_2", "N = 1000 batch step, lane kernel, 2 threads on the team (from outside any pool)", None),
    ("batch_step_10000/scalar_serial", "N = 10 000 batch step, one system at a time, serial", None),
    ("batch_step_10000/scalar_threads_1", "N = 10 000 batch step, one system at a time, 1-thread pool", None),
    ("batch_step_10000/scalar_threads_2", "N = 10 000 batch step, one system at a time, 2-thread pool", None),
    ("batch_step_10000/lanes_serial", "N = 10 000 batch step, lane kernel, serial", None),
    ("batch_step_10000/lanes_threads_1", "N = 10 000 batch step, lane kernel, 1-thread pool", None),
    ("batch_step_10000/lanes_threads_2", "N = 10 000 batch step, lane kernel, 2-thread pool", None),
    ("batch_step_10000/lanes_team_2", "N = 10 000 batch step, lane kernel, 2 threads on the team (from outside any pool)", None),
    ("batch_step_inplace_1000/threads_1_from_outside", "N = 1000, Batch.step's native call (in place, from outside the pool), 1 thread", None),
    ("batch_step_inplace_1000/threads_2_from_outside", "the same, 2 threads (on the team)", None),
    ("batch_step_inplace_1000/threads_2_pool_from_outside", "the same, 2 threads handed to the pool (the path before the team)", None),
    ("batch_step_inplace_10000/threads_1_from_outside", "N = 10 000, Batch.step's native call (in place, from outside the pool), 1 thread", None),
    ("batch_step_inplace_10000/threads_2_from_outside", "the same, 2 threads (on the team)", None),
    ("batch_step_inplace_10000/threads_2_pool_from_outside", "the same, 2 threads handed to the pool (the path before the team)", None),
    ("controller_batch_256_serial", "ControllerBatch::compute, 256 systems, serial", None),
    ("controller_batch_256_pool", "ControllerBatch::compute, 256 systems, the pool", None),
    ("env_step_256_pool", "EnvStepper::step, 256 envs, 10 substeps, the pool", None),
    ("simulate_many_8x4s/threads_1", "simulate_many, 8 runs of 4 s, 1 thread", None),
    ("simulate_many_8x4s/threads_2", "simulate_many, 8 runs of 4 s, 2 threads", None),
    ("simulate_many_stacked_1000x0.25s/record_every_1_threads_1", "simulate_many into the stacked output, N = 1000, every step recorded, 1 thread", None),
    ("simulate_many_stacked_1000x0.25s/record_every_1_threads_2", "the same, 2 threads", None),
    ("simulate_many_stacked_1000x0.25s/record_every_1000_threads_1", "simulate_many into the stacked output, N = 1000, record_every=1000, 1 thread", None),
    ("simulate_many_stacked_1000x0.25s/record_every_1000_threads_2", "the same, 2 threads (goal: 4e6 system-steps/s = 62.5 ms)", 0.0625),
)


def criterion_table(results: Optional[Dict[str, Dict[str, float]]] = None) -> str:
    """The criterion medians (with their 95 % interval) of :data:`RUST_TARGETS`, and the
    1 → 2 thread and lanes-vs-scalar speedups of the batch step (N = 1000 and 10 000)."""
    res = criterion_results() if results is None else results
    lines = ["| criterion bench | what | median [95 % CI] | target | met |", "|---|---|---|---|---|"]
    if not res:  # still a table, so that BENCHMARKS.md's block can be generated
        return "\n".join(lines + ["| (none) | no criterion results under target/criterion: run `cargo bench` "
                                   "first | | | |"])
    for key, what, goal in RUST_TARGETS:
        if key not in res:
            continue
        r = res[key]
        met = "" if goal is None else ("yes" if r["median"] <= goal else "no")
        lines.append(f"| `{key}` | {what} | {_fmt_s(r['median'])} [{_fmt_s(r['lo'])}, {_fmt_s(r['hi'])}] | "
                     f"{'≤ ' + _fmt_s(goal) if goal else ''} | {met} |")
    for n in (1000, 10000):
        for mode in ("scalar", "lanes"):
            a = res.get(f"batch_step_{n}/{mode}_threads_1")
            b = res.get(f"batch_step_{n}/{mode}_threads_2")
            if a and b:
                sp = a["median"] / b["median"]
                lines.append(f"| 1 → 2 threads, N = {n}, {mode} | speedup | {sp:.2f}× | ≥ 1.8× | "
                             f"{'yes' if sp >= 1.8 else 'no'} |")
        a = res.get(f"batch_step_{n}/scalar_threads_1")
        b = res.get(f"batch_step_{n}/lanes_threads_1")
        if a and b:
            lines.append(f"| lanes vs scalar, N = {n}, 1 thread | speedup | {a['median'] / b['median']:.2f}× | | |")
    return "\n".join(lines)


@dataclasses.dataclass
class Report:
    plan: Plan
    machine: Dict[str, object]
    rows: List[Row]
    batch: Dict[str, Dict[int, Cell]]
    durations: Dict[str, Dict[float, Cell]]
    targets: Dict[str, Cell]
    threads: Dict[str, Cell]
    agreement: Dict[str, float]
    unavailable: Dict[str, str]
    runtime_s: float = 0.0
    plots: Dict[str, str] = dataclasses.field(default_factory=dict)

    def table(self) -> str:
        """The main markdown table: time per unit of work (ratio against offsetquad)."""
        head = "| workload | " + " | ".join(label for _, label, _ in COLUMNS) + " |"
        lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
        for row in self.rows:
            cells = []
            for key, _, base in COLUMNS:
                c = row.cells.get(key)
                if c is None:
                    cells.append("n/a" if key in self.unavailable else "-")
                    continue
                txt = ("~" if c.extrapolated else "") + _fmt_s(c.median)
                if base and c.ratio is not None:
                    txt += f" ({_fmt_ratio(c.ratio)})"
                cells.append(txt)
            lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def batch_table(self) -> str:
        ns = sorted({n for v in self.batch.values() for n in v})
        lines = ["| per system-step | " + " | ".join(f"N = {n}" for n in ns) + " |",
                 "|" + "---|" * (len(ns) + 1)]
        for k, label in BATCH_LABELS.items():
            if k not in self.batch:
                continue
            vals = [(_fmt_s(self.batch[k][n].median) if n in self.batch[k] else "-") for n in ns]
            lines.append(f"| {label} | " + " | ".join(vals) + " |")
        return "\n".join(lines)

    def targets_table(self) -> str:
        """The Python-side targets: median and best (minimum) of the interleaved rounds; the
        best is the closest to the cost on an otherwise idle machine."""
        t, th = self.targets, self.threads
        lines = ["| Python-side target | median | best round | target | met (median / best) |",
                 "|---|---|---|---|---|"]
        goals = {"step": 2e-6, "compute C_O": 2e-6, "compute C_Z": 2e-6, "compute C_O (table)": 2e-6}
        for name in ("step", "compute C_O", "compute C_Z", "compute C_O (table)", "derivative",
                     "total_mass (bare binding call)"):
            if name not in t:
                continue
            c, goal = t[name], goals.get(name)
            met = "" if goal is None else "/".join("yes" if v <= goal else "no" for v in (c.median, min(c.samples)))
            lines.append(f"| `{name}` per Python call | {_fmt_s(c.median)} | {_fmt_s(min(c.samples))} | "
                         f"{'≤ 2 µs' if goal else '(context)'} | {met} |")
        if "threads=1" in th and "threads=2" in th:
            n = 1000 if self.plan.name != "quick" else 100
            lines.append(_scaling_line(f"Batch.step N = {n}, threads 1 → 2", th["threads=1"], th["threads=2"]))
            if "threads=None" in th:
                lines.append(f"| Batch.step N = {n}, threads=None (global pool, "
                             f"{self.machine['nproc']} threads) | {_fmt_s(th['threads=None'].median)} | "
                             f"{_fmt_s(min(th['threads=None'].samples))} | (context) | |")
            for re in (1, 1000):
                a_key, b_key = summary.many_key(re, 1), summary.many_key(re, 2)
                if a_key in th and b_key in th:
                    lines.append(_scaling_line(f"`simulate_many` N = {n} × 0.25 s, `record_every={re}`, threads 1 → 2",
                                               th[a_key], th[b_key]))
            if "N=1, threads=1" in th and "N=1, threads=None" in th:
                d = th["N=1, threads=1"].median - th["N=1, threads=None"].median
                lines.append(f"| pool built per call (`threads=k`): Batch.step N = 1, threads=1 minus "
                             f"threads=None | {_fmt_s(d)} | | (context) | |")
        return "\n".join(lines)

    def markdown(self) -> str:
        m = self.machine
        out = [f"plan: {self.plan.name}; {m['nproc']} CPUs, {m['cpu']}; Python {m['python']}, "
               f"NumPy {m['numpy']}, MuJoCo {m['mujoco']}, udaan {m['udaan']}; "
               f"OPENBLAS_CORETYPE={m['OPENBLAS_CORETYPE']}, OPENBLAS_L2_SIZE={m['OPENBLAS_L2_SIZE']}; "
               f"load average (1, 5, 15 min) at start {_fmt_load(m.get('loadavg'))}, at the end "
               f"{_fmt_load(m.get('loadavg_end'))}", "",
               "Time per unit of work, median of interleaved rounds; in brackets the median "
               "per-round ratio against offsetquad (udaan: against offsetquad with r = 0). "
               "`~`: extrapolated from a prefix of the same run (see notes).", "",
               self.table(), "", "Notes:", ""]
        for row in self.rows:
            ext = [f"{k}: {c.extrapolated}" for k, c in row.cells.items() if c.extrapolated]
            extra = [c.note for c in row.cells.values() if c.note]
            out.append(f"- *{row.label}*: {row.note}" + ("; " + "; ".join(extra) if extra else "")
                       + (" (extrapolated: " + "; ".join(ext) + ")" if ext else ""))
        for k, why in self.unavailable.items():
            out.append(f"- {k}: not run ({why})")
        out += ["", "Batch step, seconds per system and step (offsetquad's in-place Batch at dt = 1e-6 so "
                "that thousands of repeated steps do not drift; the cost does not depend on dt):", "", self.batch_table(),
                "", self.targets_table()]
        if self.agreement:
            out += ["", "udaan vs offsetquad (r = 0), open-loop swing from the paper's initial "
                    "state (hover thrust, moment (1, -2, 0.5) mN m), max difference over "
                    f"{0.02 if self.plan.name == 'quick' else 0.5:g} s (first order in udaan's "
                    "Euler substep if the two are the same system):", ""]
            out += [f"- {k}: {v:.3g}" for k, v in self.agreement.items()]
        out += ["", "Rust side, from the last `cargo bench` (criterion, a separate process; "
                "read from target/criterion):", "", criterion_table(criterion_results())]
        out += ["", f"runtime {self.runtime_s:.1f} s"]
        return "\n".join(out)

    def to_dict(self) -> Dict[str, object]:
        def cell(c: Cell):
            return dict(median_s=c.median, samples_s=c.samples, ratio=c.ratio,
                        extrapolated=c.extrapolated, note=c.note)
        return dict(
            plan=dataclasses.asdict(self.plan), machine=self.machine, runtime_s=self.runtime_s,
            rows=[dict(key=r.key, label=r.label, note=r.note, cells={k: cell(c) for k, c in r.cells.items()})
                  for r in self.rows],
            batch={k: {str(n): cell(c) for n, c in v.items()} for k, v in self.batch.items()},
            durations={k: {str(d): cell(c) for d, c in v.items()} for k, v in self.durations.items()},
            targets={k: cell(c) for k, c in self.targets.items()},
            threads={k: cell(c) for k, c in self.threads.items()},
            agreement=self.agreement, unavailable=self.unavailable, plots=self.plots,
            criterion=criterion_results())


def plot(report: Report, out: str) -> Dict[str, str]:
    """Writes batch_throughput.png and scaling.png into ``out``; returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out, exist_ok=True)
    paths = {}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, label in BATCH_LABELS.items():
        if k not in report.batch:
            continue
        ns = sorted(report.batch[k])
        ax.loglog(ns, [1.0 / report.batch[k][n].median for n in ns], "o-", label=label, ms=4)
    ax.set_xlabel("N (systems per step call)")
    ax.set_ylabel("throughput [system-steps / s]")
    ax.set_title(f"Batch stepping, one process ({report.machine['nproc']} CPUs)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths["batch_throughput"] = os.path.join(out, "batch_throughput.png")
    fig.savefig(paths["batch_throughput"], dpi=120)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for k, label in BATCH_LABELS.items():
        if k not in report.batch:
            continue
        ns = sorted(report.batch[k])
        a1.loglog(ns, [report.batch[k][n].median * n for n in ns], "o-", label=label, ms=4)
    a1.set_xlabel("N")
    a1.set_ylabel("wall time of one step of N systems [s]")
    a1.set_title("cost vs N")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=6)
    names = {k: label for k, label, _ in COLUMNS}
    for k, v in report.durations.items():
        ds = sorted(v)
        style = "o--" if any(v[d].extrapolated for d in ds) else "o-"
        a2.loglog(ds, [v[d].median for d in ds], style, label=names.get(k, k), ms=4)
    a2.set_xlabel("simulated duration [s] (dt = 1 ms)")
    a2.set_ylabel("wall time of one closed-loop run [s]")
    a2.set_title("cost vs duration (dashed: partly extrapolated)")
    a2.grid(True, which="both", alpha=0.3)
    a2.legend(fontsize=7)
    fig.tight_layout()
    paths["scaling"] = os.path.join(out, "scaling.png")
    fig.savefig(paths["scaling"], dpi=120)
    plt.close(fig)
    return paths


def run(quick: bool = False, out: Optional[str] = None, progress: bool = True,
        plan: Optional[Plan] = None, plots: bool = True,
        gate: Optional[Callable[[], Optional[Dict[str, object]]]] = None) -> Report:
    """Runs the whole comparison and returns the :class:`Report`; with ``out``, also
    writes ``benchmarks.md``, ``benchmarks.json`` and the plots there. ``gate``, when given,
    is called just before the thread rows and returns the machine probe it waited for (the
    two CPUs scaling as idle ones, ``compare.py --wait-idle``); the rows start after it."""
    plan = plan or (QUICK if quick else FULL)
    t0 = time.perf_counter()
    machine = machine_info()
    probes = {**criterion_probes(), "start": machine_probe()}
    busy0, own0 = busy_cpu_s(), own_cpu_s()
    S = _Setup()

    def say(msg):
        if progress:
            print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    rows = []
    for name, fn in (("derivative", _row_derivative), ("open-loop step", _row_open_loop),
                     ("closed-loop step", _row_closed_loop), ("paper run", _row_run),
                     ("Fig. 5 sweep", _row_sweep)):
        say(name)
        row = fn(S, plan)
        _ratios(row.cells)
        rows.append(row)
    say("Python-call targets")
    targets = python_targets(S, plan)
    say("thread scaling")
    quick = plan.name == "quick"
    probes["threads_before"] = (gate() if gate is not None else None) or machine_probe()
    threads = thread_scaling(S, plan, 100 if quick else 1000)
    probes["threads_after"] = machine_probe()
    say("batch throughput vs N")
    batch = batch_curve(S, plan)
    say("cost vs duration")
    durations = duration_curve(S, plan)
    agreement = {}
    if S.udaan is not None:
        say("udaan agreement check")
        agreement = udaan_agreement(S, 0.02 if quick else 0.5, (4,) if quick else (4, 40))
    report = Report(plan, machine, rows, batch, durations, targets, threads, agreement,
                    S.unavailable)
    probes["end"] = machine_probe()
    report.machine["probes"] = probes
    report.runtime_s = time.perf_counter() - t0
    try:
        report.machine["loadavg_end"] = os.getloadavg()
    except OSError:  # pragma: no cover
        pass
    busy1 = busy_cpu_s()
    if busy0 is not None and busy1 is not None and report.runtime_s > 0:
        # the other processes' average CPU use during the run, in cores (the load average at
        # the end includes this process, so it cannot tell whether the machine was idle)
        report.machine["others_cpu_cores"] = max(0.0, (busy1 - busy0) - (own_cpu_s() - own0)) / report.runtime_s
    if out:
        os.makedirs(out, exist_ok=True)
        if plots:
            report.plots = plot(report, out)
        with open(os.path.join(out, "benchmarks.md"), "w") as fh:
            fh.write(report.markdown() + "\n")
        with open(os.path.join(out, "benchmarks.json"), "w") as fh:
            json.dump(report.to_dict(), fh, indent=1)
    say("done")
    return report
