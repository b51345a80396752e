"""A desired load trajectory written in Python.

Any object with ``derivatives(t) -> (7, 3)`` (x_L^d and its first six time derivatives,
world frame, m/s^k) can drive the controllers; so can a plain function ``f(t)`` returning
the same array. Here: a helix around the z axis that climbs at a constant rate,

    x_L^d(t) = (A cos wt, A sin wt, c t),

whose derivatives are exact in closed form (the flat map needs up to the 6th; finite
differences must not be used inside the loop, see control.md §1).

    python examples/custom_trajectory.py [--quick]
"""

import argparse
import os

import numpy as np

import offsetquad as oq


class Helix:
    """x = (A cos wt, A sin wt, c t): radius A (m), frequency f (Hz), climb rate c (m/s)."""

    def __init__(self, radius: float = 1.5, frequency: float = 0.15, climb: float = 0.1) -> None:
        self.A, self.w, self.c = radius, 2 * np.pi * frequency, climb

    def derivatives(self, t: float) -> np.ndarray:
        out = np.zeros((7, 3))
        for k in range(7):
            # d^k/dt^k of A e^{iwt} = A (iw)^k e^{iwt}: the real part is x, the imaginary y.
            z = self.A * (1j * self.w) ** k * np.exp(1j * self.w * t)
            out[k, 0], out[k, 1] = z.real, z.imag
        out[0, 2], out[1, 2] = self.c * t, self.c
        return out

    def position(self, t: float) -> np.ndarray:
        return self.derivatives(t)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", default=bool(os.environ.get("OFFSETQUAD_QUICK")))
    args = ap.parse_args()
    duration = 5.0 if args.quick else 30.0

    p = oq.Params.paper()
    helix = Helix()
    # Check the hand-written derivatives against central differences (only here, never in
    # the loop): row k+1 is the derivative of row k.
    h = 1e-5
    fd = (helix.derivatives(1.0 + h) - helix.derivatives(1.0 - h)) / (2 * h)
    gap = np.abs(fd[:-1] - helix.derivatives(1.0)[1:]).max()
    print(f"max |d/dt row k - row k+1| (finite differences): {gap:.1e}")

    controller = oq.OffsetController(p, helix)
    ref = controller.reference(0.0)             # the flat feed-forward at t = 0
    start = oq.state(ref["x_load"], ref["v_load"], ref["q"], np.cross(ref["q"], ref["q_dot"]),
                     ref["R"], ref["Omega"], project=True)
    res = oq.simulate(p, controller, duration=duration, initial_state=start)
    # The result records x_L^d from the Python trajectory too (res.desired, res.load_error).
    err = res.load_error
    print(f"helix, started on the reference: max error {err.max():.2e} m, "
          f"final {err[-1]:.2e} m after {duration:g} s, climbed to z = {res.x_load[-1, 2]:.2f} m")

    # A plain function works too: a hover point given as a callable.
    hold = oq.OffsetController(p, lambda t: np.vstack([[0.0, 0.0, 1.0], np.zeros((6, 3))]))
    res = oq.simulate(p, hold, duration=duration, initial_state=oq.hover_state(p, (0.3, -0.2, 0.8)))
    print(f"callable hover at (0, 0, 1): final distance {np.linalg.norm(res.x_load[-1] - [0, 0, 1]):.2e} m")


if __name__ == "__main__":
    main()
