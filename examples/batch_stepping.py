"""Stepping many systems at once with one call.

``oq.step(p, states, thrust, moment, dt)`` takes a batch: states ``(N, 24)``, thrust
``(N,)`` (or one scalar for all), moment ``(N, 3)`` (or one ``(3,)``). The batch runs in Rust,
in parallel and without the GIL; each row gives exactly what stepping it alone gives.
Here: N copies of the hovering system, each pushed by a different constant moment for a
short time, then released at the hover input; the energy and the tension are evaluated
for the whole batch in the same way.

    python examples/batch_stepping.py [--quick] [--n N]
"""

import argparse
import os
import time

import numpy as np

import offsetquad as oq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", default=bool(os.environ.get("OFFSETQUAD_QUICK")))
    ap.add_argument("--n", type=int, default=None, help="number of systems (default 4096, quick 256)")
    args = ap.parse_args()
    n = args.n or (256 if args.quick else 4096)
    steps, dt = (200, 1e-3) if args.quick else (2000, 1e-3)

    p = oq.Params.paper()
    rng = np.random.default_rng(0)
    f_hover, m_trim = p.hover_input()
    s = np.tile(oq.hover_state(p, (0.0, 0.0, 0.0)), (n, 1))     # (N, 24)
    kick = m_trim + rng.normal(scale=2e-3, size=(n, 3))         # (N, 3) moments, N m, body
    thrust = np.full(n, f_hover)                                # (N,) thrust, N

    t0 = time.perf_counter()
    for k in range(steps):
        s = oq.step(p, s, thrust, kick if k < steps // 10 else m_trim, dt)
    elapsed = time.perf_counter() - t0
    print(f"{n} systems x {steps} RK4 steps in {elapsed:.3f} s "
          f"({n * steps / elapsed / 1e6:.2f} M system-steps/s)")

    # The same first system stepped on its own gives the same numbers, bit for bit.
    one = oq.hover_state(p, (0.0, 0.0, 0.0))
    for k in range(steps):
        one = oq.step(p, one, f_hover, kick[0] if k < steps // 10 else m_trim, dt)
    print(f"row 0 of the batch vs stepped alone: max difference {np.abs(s[0] - one).max():.1e}")

    parts = oq.unpack(s)                                        # named views, (N, 3) / (N, 3, 3)
    tilt = np.degrees(np.arccos(np.clip(parts.R[:, 2, 2], -1, 1)))
    swing = np.degrees(np.arccos(np.clip(-parts.q[:, 2], -1, 1)))
    tension = oq.tension(p, s, thrust, np.tile(m_trim, (n, 1)))  # (N,), N
    energy = oq.energy(p, s)                                    # (N,), J
    print(f"after {steps * dt:g} s: tilt {tilt.mean():.2f} ± {tilt.std():.2f} deg, cable swing "
          f"{swing.mean():.2f} deg (max {swing.max():.2f}), "
          f"tension {tension.min():.3f}-{tension.max():.3f} N, "
          f"energy spread {energy.max() - energy.min():.2e} J")


if __name__ == "__main__":
    main()
