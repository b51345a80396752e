"""Quick start: the paper's experiment in a few lines.

The offset controller C_O and the zero-offset controller C_Z track the circle of eq. 41
(A = 3 m, f = 0.3 Hz) with the load hung from the offset r1 of Table II, from the paper's
initial state (control.md §5). C_O knows the offset; C_Z ignores it.

    python examples/quickstart.py            # 40 s runs, as in the paper (about 1 s)
    python examples/quickstart.py --quick    # 12 s runs (the numbers are not final)
"""

import argparse
import os

import numpy as np

import offsetquad as oq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", default=bool(os.environ.get("OFFSETQUAD_QUICK")),
                    help="short runs (also OFFSETQUAD_QUICK=1)")
    args = ap.parse_args()
    duration = 12.0 if args.quick else 40.0

    p = oq.Params.paper()                       # m_Q 0.5 kg, m_L 0.087 kg, L 1 m, r = (0.05, 0.05, -0.05) m
    s0 = oq.paper_initial_state()               # x_L = (-1, -1, 1), cable horizontal, R = R_x(30 deg)
    print("state layout: x_L v_L q omega R(row-major) Omega, shape", s0.shape)
    f, M = p.hover_input()
    print(f"hover thrust {f:.3f} N, trim moment {np.round(M, 4)} N m (body)")
    print(f"tension at the initial state under the hover input: {oq.tension(p, s0, f, M):.3f} N")

    traj = oq.Circle(radius=3.0, frequency=0.3)
    for name, controller in [("C_O", oq.OffsetController(p, traj)),
                             ("C_Z", oq.ZeroOffsetController(p, traj))]:
        res = oq.simulate(p, controller, duration=duration, dt=1e-3)
        print(f"{name}: final error {res.final_error:.4f} ± {res.final_error_std:.4f} m "
              f"(mean |x_L - x_L^d| over the last 5 s of {duration:g} s), "
              f"min tension {res.tension[res.t > 2].min():.2f} N")
        print("     errors of the last control step: "
              + ", ".join(f"|{k}| = {np.linalg.norm(v):.2e}" for k, v in controller.errors.items()))


if __name__ == "__main__":
    main()
