"""The fuzz loop of ``test_fuzz_subprocess.py``, run in a child process so that a segfault
or an abort in the compiled core is caught by the parent as a non-zero exit.

``python _fuzz_worker.py SECONDS SEED LOGFILE``: calls random public functions of
offsetquad with random arguments (valid, perturbed, special floats, wrong types, shapes and
dtypes, non-contiguous views) until SECONDS have passed. Before each call the input is
written (and flushed) to LOGFILE, so the parent can print the one that crashed. Allowed
outcomes: a finite result, ``ValueError``/``TypeError``/``MemoryError``, or
``DivergenceError``. Anything else (a Rust panic surfaces as ``PanicException``), or a
NaN/inf in a result, exits with status 3. On success prints one JSON line of counts.
"""

from __future__ import annotations

import json
import os
import random
import sys
import time

import numpy as np

import offsetquad as oq

SPECIAL = [0.0, -0.0, 1.0, -1.0, float("nan"), float("inf"), float("-inf"), 1e-310, 1e308,
           -1e308, 1e-12, 1e12, 5e-324, 2.2250738585072014e-308]


def rfloat(r: random.Random) -> float:
    k = r.random()
    if k < 0.15:
        return r.choice(SPECIAL)
    if k < 0.35:
        return r.choice([-1, 1]) * 10 ** r.uniform(-15, 15)
    return r.uniform(-3, 3)


def garbage(r: random.Random):
    return r.choice([None, "abc", b"\x00", 1j, [], [1, 2], {}, object(), True, 10 ** 400,
                     np.zeros(0), np.zeros((2, 3, 4)), np.zeros(24, dtype=complex),
                     np.array(["1.0"] * 24), np.zeros(24, dtype=bool), np.zeros(24, dtype=object),
                     np.zeros(23), np.zeros((2, 25)), np.float32(1.5), np.int64(3)])


def perturb(r: random.Random, a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    for _ in range(r.randint(0, 3)):
        i = r.randrange(a.size)
        a.flat[i] = rfloat(r) if r.random() < 0.5 else a.flat[i] * (1 + 10 ** r.uniform(-12, 0))
    if r.random() < 0.15:                          # a non-contiguous view of the same values
        wide = np.zeros(a.shape[:-1] + (2 * a.shape[-1],))
        wide[..., ::2] = a
        a = wide[..., ::2]
    if r.random() < 0.1:
        a = np.asfortranarray(a)
    return a


class Gen:
    def __init__(self, r: random.Random) -> None:
        self.r = r
        self.p = oq.Params.paper()
        self.s = oq.paper_initial_state()
        self.xs = oq.to_slack(self.p, self.s)

    def maybe(self, valid, kind="vec"):
        r = self.r
        k = r.random()
        if k < 0.6:
            return valid
        if k < 0.75:
            return garbage(r)
        if isinstance(valid, np.ndarray):
            return perturb(r, valid)
        if isinstance(valid, float):
            return rfloat(r)
        return valid

    def state(self, slack=False):
        r = self.r
        base = self.xs if slack else self.s
        if r.random() < 0.5:
            try:
                base = oq.state(*(r.uniform(-2, 2, ) * np.ones(3) if False else np.array([r.uniform(-2, 2) for _ in range(3)])
                                  for _ in range(2)),
                                np.array([r.gauss(0, 1) for _ in range(3)]),
                                np.array([r.gauss(0, 1) for _ in range(3)]),
                                np.linalg.qr(np.array([[r.gauss(0, 1) for _ in range(3)] for _ in range(3)]))[0],
                                np.array([r.gauss(0, 2) for _ in range(3)]), project=True)
                if slack:
                    base = oq.to_slack(self.p, base)
            except ValueError:
                pass
        if r.random() < 0.2:
            base = np.stack([base] * r.randint(1, 4))
        return self.maybe(base)


def calls(g: Gen):
    r, p, z = g.r, g.p, np.zeros(3)
    f = lambda: g.maybe(5.7, "f")          # noqa: E731
    m = lambda: g.maybe(np.array([1e-3, -2e-3, 0.0]))  # noqa: E731
    dt = lambda: g.maybe(1e-3, "f")        # noqa: E731
    traj = lambda: r.choice([oq.Circle(), oq.Hover((0, 0, 1)), oq.Lissajous()])  # noqa: E731
    params_kw = lambda: {k: g.maybe(v) for k, v in oq.Params.paper().to_dict().items()  # noqa: E731
                         if r.random() < 0.5}
    table = [
        ("derivative", lambda: (g.state(), f(), m()), oq.derivative),
        ("step", lambda: (g.state(), f(), m(), dt()), oq.step),
        ("tension", lambda: (g.state(), f(), m()), oq.tension),
        ("energy", lambda: (g.state(),), oq.energy),
        ("quad_position", lambda: (g.state(),), oq.quad_position),
        ("linear_momentum", lambda: (g.state(),), oq.linear_momentum),
        ("angular_momentum", lambda: (g.state(), g.maybe(z)), oq.angular_momentum),
        ("slack_derivative", lambda: (g.state(True), f(), m()), oq.slack_derivative),
        ("step_slack", lambda: (g.state(True), f(), m(), dt()), oq.step_slack),
        ("to_taut", lambda: (g.state(True),), oq.to_taut),
        ("to_slack", lambda: (g.state(),), oq.to_slack),
        ("impact", lambda: (g.state(True), g.maybe(0.5)), oq.impact),
        ("slack_energy", lambda: (g.state(True),), oq.slack_energy),
    ]
    name, args, fn = r.choice(table + [None] * 6) or (None, None, None)
    if name is not None:
        a = args()
        return name, repr(a), lambda: fn(p, *a)
    k = r.randrange(8)
    if k == 0:
        kw = params_kw()
        return "Params", repr(kw), lambda: oq.Params(**kw)
    if k == 1:
        kw = {n: g.maybe(v) for n, v in oq.Gains().to_dict().items() if r.random() < 0.4}
        return "Gains", repr(kw), lambda: oq.Gains(**kw)
    if k == 2:
        mode = r.choice(["taut", "slack", "bogus"])
        a = (g.state(mode == "slack"), mode, f(), m(), dt())
        kw = {"restitution": g.maybe(0.3), "event_tol": g.maybe(1e-9), "tension_tol": g.maybe(1e-9),
              "contact_speed": g.maybe(1e-3), "t": g.maybe(0.0)}
        return "hybrid_step", repr((a, kw)), lambda: oq.hybrid_step(p, *a, **kw)
    if k == 3:
        c = oq.OffsetController(p, traj(), variant="paper")
        a = (g.maybe(0.5), g.state())
        return "OffsetController.compute", repr(a), lambda: c.compute(*a)
    if k == 4:
        t = traj()
        a = g.maybe(1.0)
        return "Trajectory.derivatives", repr((t, a)), lambda: t.derivatives(a)
    if k == 5:
        c = oq.ZeroOffsetController(p, traj())
        a = dict(duration=g.maybe(0.02), dt=g.maybe(1e-3), initial_state=g.state(),
                 cable=r.choice(["taut", "hybrid", "x"]), envelope=g.maybe(1e4))
        a = short(a)
        return "simulate", repr(a), lambda: oq.simulate(p, c, **a)
    if k == 6:
        c = oq.OffsetController(p, traj())
        a = dict(initial_states=g.state(), duration=g.maybe(0.02), dt=g.maybe(1e-3),
                 threads=r.choice([None, 1, 2, 0, -1, 10 ** 6]))
        a = short(a)
        return "simulate_many", repr(a), lambda: oq.simulate_many(p, c, **a)
    a = (g.state(), f(), m(), dt(), r.choice([None, 1, 2]))
    def batch():
        b = oq.Batch(p, a[0] if np.ndim(a[0]) == 2 else np.atleast_2d(a[0]), threads=a[4])
        return b.step(a[1], a[2], a[3])
    return "Batch.step", repr(a), batch


def short(kw: dict) -> dict:
    """Keeps valid runs short (<= 200 steps) so the loop tries many inputs; absurd step
    counts (> 1e9, or too many samples) are left in, since they must be refused at once."""
    d, h = kw.get("duration"), kw.get("dt")
    if all(isinstance(x, float) and np.isfinite(x) and x > 0 for x in (d, h)) and 200 < d / h < 1e10:
        kw["duration"] = 200 * h if d / h < 1e8 else d
    return kw


def finite(out) -> bool:
    if isinstance(out, oq.StateParts):
        out = tuple(out)
    items = out if isinstance(out, (tuple, list)) else (out,)
    for x in items:
        if isinstance(x, oq.SimResult):
            x = x.states
        if isinstance(x, oq.ManyResult):
            ok = ~x.diverged
            x = x.states[ok]
        if isinstance(x, (float, np.floating, np.ndarray)) and np.asarray(x).dtype.kind == "f":
            if not np.isfinite(x).all():
                return False
    return True


# ---------------------------------------------------------------------------------------
# Issue 13: the families outside the numerical core (scenario TOML, sweep specs, unpack,
# the Gymnasium envs, output-folder names, the CLI). Each gives (name, description, call);
# besides ValueError/TypeError/OverflowError a call may raise MemoryError (a request too
# big, refused before any work); the CLI must exit 0/1, or 2 with exactly one message line.
# ---------------------------------------------------------------------------------------

TOML_GARBAGE = ["true", "false", '"x"', "1e400", "-1e400", "nan", "inf", str(10 ** 30),
                str(-10 ** 30), "0", "-1.0", "[]", "{}", "[true, 1, 1]", '["a", 1, 2]',
                "[[1, 2, 3]]", "[" * 60 + "]" * 60, "1979-05-27", '"""x"""', '"\\u0000"',
                "{a = {b = 1}}", "[1.0, 2.0]", "[1, 2, 3, 4]", "0.0", "1e-320"]


def mutate_toml(r: random.Random, text: str) -> str:
    lines = text.splitlines()
    for _ in range(r.randint(1, 3)):
        k = r.random()
        i = r.randrange(len(lines))
        if k < 0.55 and "=" in lines[i]:
            lines[i] = lines[i].split("=", 1)[0] + "= " + r.choice(TOML_GARBAGE)
        elif k < 0.7:
            del lines[i]
            lines = lines or ["x = 1"]
        elif k < 0.8:
            lines.insert(i, lines[i])
        elif k < 0.9:
            lines.insert(i, r.choice(["[params]", "[[axis]]", "[bogus]", "x = 1", "= 3",
                                      "[controller.model]", "offset = [0, 0]"]))
        else:
            j = r.randrange(len(lines[i]) + 1)
            lines[i] = lines[i][:j] + r.choice(["\x00", "\ufffd", "é", "[", "]", '"', "#"]) + lines[i][j:]
    return "\n".join(lines) + "\n"


SWEEP_TEXT = """duration = 0.05
dt = 0.01

[sweep]
name = "fuzz"
seed = 1
samples = 2

[[axis]]
name = "f"
key = "trajectory.frequency"
values = [0.0, 0.2]

[[axis]]
name = "m"
key = "controller.model.load_mass"
op = "relative"
uniform = [-0.1, 0.1]

[[axis]]
name = "n"
key = "params.cable_length"
linspace = [0.8, 1.2, 2]

[[plot]]
kind = "error_vs_parameter"
file = "e.png"
x = "f"
"""


def unpack_views(a):
    """oq.unpack splits, it computes nothing: its parts must hold the input's values (NaN
    in, NaN out is not a silent NaN), so they are compared instead of checked finite."""
    parts = oq.unpack(a)
    flat = np.concatenate([p.reshape(p.shape[: np.ndim(a) - 1] + (-1,)) for p in parts], axis=-1)
    if not np.array_equal(flat, np.asarray(a, dtype=float), equal_nan=True):
        raise RuntimeError("unpack changed the values")
    return None


class Refused(Exception):
    """The CLI exited 2 (a bad input, reported on one line)."""


def run_cli(cli, argv):
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            status = cli.main(argv)
    except SystemExit as exc:          # argparse: a usage line and one error line
        status = exc.code
    if status == 2:
        lines = [ln for ln in err.getvalue().splitlines() if ln and not ln.startswith(("usage:", "  "))]
        if len(lines) != 1:
            raise RuntimeError(f"exit 2 with {len(lines)} message lines: {lines[:3]}")
        raise Refused(lines[0])
    if status not in (0, 1):
        raise RuntimeError(f"exit status {status!r}")
    return status


class Outside:
    """Inputs for the scenario, sweep, state, env, file and CLI families."""

    def __init__(self, r: random.Random, tmp: str) -> None:
        self.r, self.tmp = r, tmp
        sc = oq.Scenario.paper(duration=0.05, dt=0.01)
        self.toml = sc.to_toml()
        self.npz = oq.save_result(os.path.join(tmp, "good.npz"), sc.run(), scenario=sc)
        with open(self.npz, "rb") as fh:
            self.npz_bytes = fh.read()
        self.n = 0

    def path(self, suffix: str, data: bytes) -> str:
        self.n += 1
        p = os.path.join(self.tmp, f"in{self.n % 8}{suffix}")
        with open(p, "wb") as fh:
            fh.write(data)
        return p

    def calls(self):
        from offsetquad import cli, files, sweep
        from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv

        r = self.r
        k = r.randrange(8)
        if k == 0:
            text = mutate_toml(r, self.toml)
            return "scenario_toml", repr(text[:300]), lambda: oq.Scenario.from_toml_string(text)
        if k == 1:
            text = mutate_toml(r, SWEEP_TEXT)
            path = self.path(".toml", text.encode("utf-8", "replace"))
            return "sweep_spec", repr(text[:300]), lambda: (sweep.check_plots(path), len(sweep.expand(path)))[1]
        if k == 2:
            a = garbage(r) if r.random() < 0.6 else perturb(r, np.zeros((r.randint(1, 3), 24)))
            return "unpack", repr(a)[:300], lambda: unpack_views(a)
        if k == 3:
            kw = {name: r.choice([rfloat(r), garbage(r), -5.0, 0.0])
                  for name in r.sample(["max_thrust", "moment_scale", "action_cost", "dt",
                                        "crash_penalty", "reward_scale", "max_tilt_deg",
                                        "residual_scale", "init_noise"], r.randint(0, 2))}
            return "env_init", repr(kw), lambda: OffsetQuadLoadEnv(**kw)
        if k == 4:
            vec = r.random() < 0.4
            shape = (2, 4) if vec else (4,)
            a = r.choice([perturb(r, np.zeros(shape)), garbage(r),
                          np.array([rfloat(r) for _ in range(8)]).reshape(shape if vec else (8,))[:4 if not vec else None]])

            def step():
                env = OffsetQuadLoadVectorEnv(num_envs=2) if vec else OffsetQuadLoadEnv()
                env.reset(seed=0)
                return env.step(a)[:2]
            return "env_step", repr(a)[:300], step
        if k == 5:
            name = r.choice(["../x", "/etc/x", "a/../../x", "", "ok.png", "a/b.png", "..", "x\x00",
                             "a\\..\\..\\x", garbage(r)])
            return "inside", repr(name), lambda: files.inside(self.tmp, name)
        if k == 6:
            data = bytearray(self.npz_bytes)
            for _ in range(r.randint(0, 4)):
                data[r.randrange(len(data))] ^= 1 << r.randrange(8)
            if r.random() < 0.3:
                data = data[: r.randrange(len(data))]
            path = self.path(".npz", bytes(data))
            argv = ["animate", path, "--out", os.path.join(self.tmp, "a.gif"),
                    *r.choice([[], ["--fps", r.choice(["0", "-1", "x", "1e9", "3"])],
                               ["--speed", r.choice(["nan", "0", "-1", "inf"])],
                               ["--dpi", r.choice(["0", "99999"])]]),
                    "--speed", "50", "--dpi", "10", "--quiet"]
            return "cli_animate", repr(argv), lambda: run_cli(cli, argv)
        text = mutate_toml(r, self.toml)
        path = self.path(".toml", text.encode("utf-8", "replace") if r.random() < 0.8 else
                         text.encode("latin-1", "replace"))
        argv = ["simulate", path, *r.choice([[], ["--fps", "0", "--animate"], ["--dt", "nan"],
                                             ["--out", self.npz], ["--duration", "-1"]]),
                "--no-plots", "--quiet"]
        if "--out" not in argv:
            argv += ["--out", os.path.join(self.tmp, "sim")]
        return "cli_simulate", repr(argv + [text[:200]]), lambda: run_cli(cli, argv)


def main() -> int:
    import tempfile
    import warnings

    warnings.simplefilter("ignore")
    seconds, seed, log = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    r = random.Random(seed)
    g = Gen(r)
    tmp = tempfile.mkdtemp(prefix="oq-fuzz-")
    outside = Outside(r, tmp)
    counts = {"inputs": 0, "ok": 0, "refused": 0, "diverged": 0, "crashes": 0, "nans": 0}
    families: dict = {}
    deadline = time.monotonic() + seconds
    with open(log, "w") as fh:
        while time.monotonic() < deadline:
            name, desc, call = calls(g) if r.random() < 0.6 else outside.calls()
            fam = families.setdefault(name, {"inputs": 0, "ok": 0, "refused": 0, "diverged": 0})
            fh.seek(0)
            fh.write(f"{name}: {desc}\n")
            fh.truncate()
            fh.flush()
            os.fsync(fh.fileno())
            counts["inputs"] += 1
            fam["inputs"] += 1
            try:
                out = call()
            except oq.DivergenceError:
                counts["diverged"] += 1
                fam["diverged"] += 1
                continue
            except (ValueError, TypeError, MemoryError, Refused) as exc:
                if type(exc).__module__.startswith("pyarrow"):    # ArrowInvalid is a ValueError
                    print(f"CRASH (pyarrow leaked) {type(exc).__name__}: {exc}\nin {name}: {desc}",
                          file=sys.stderr)
                    return 3
                counts["refused"] += 1
                fam["refused"] += 1
                continue
            except BaseException as exc:  # noqa: BLE001 - a PanicException is a BaseException
                print(f"CRASH {type(exc).__name__}: {exc}\nin {name}: {desc}", file=sys.stderr)
                return 3
            if not finite(out):
                print(f"NaN/inf returned by {name}: {desc}\n-> {out!r}", file=sys.stderr)
                return 3
            counts["ok"] += 1
            fam["ok"] += 1
    counts["families"] = families
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
