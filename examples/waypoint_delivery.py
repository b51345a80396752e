"""Waypoint delivery: carry the load through 4 waypoints over 3 m in 8 s and stop.

The load path is ``oq.MinSnap(WAYPOINTS, TIMES, order=7)``: at rest at both ends and C^6 where
it joins its rest (``order=4``, plain minimum snap, is only C^3 there; ``--order 4`` flies
that). The offset controller C_O (paper variant with default gains, exact variant with gains
C1) and the zero-offset controller C_Z fly it with the rigid cable and with the hybrid
(taut/slack) cable, each started on its own flat reference (``initial_state="reference"``).
Writes the error against time and a 3-D view of the paths. ``offsetquad.reproduce`` runs the
same manoeuvre (``offsetquad.waypoint``) with both orders and a dt study.

    python examples/waypoint_delivery.py                 # 20 s runs, figures in ./waypoint_delivery
    python examples/waypoint_delivery.py --quick --out DIR
"""

import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import offsetquad as oq  # noqa: E402

WAYPOINTS = np.array([[0.0, 0.0, 1.0], [1.0, 0.7, 1.4], [2.0, 0.7, 1.4], [3.0, 0.0, 1.0]])  # m, world
TIMES = np.array([0.0, 2.7, 5.3, 8.0])                                                     # s


def controllers(p, traj):
    """(label, controller): C_O paper, C_O exact (the finite boundary-value problem), C_Z."""
    return [("C_O paper", oq.OffsetController(p, traj)),
            ("C_O exact", oq.OffsetController(p, traj, gains=oq.Gains.exact(), variant="exact")),
            ("C_Z", oq.ZeroOffsetController(p, traj))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", default=bool(os.environ.get("OFFSETQUAD_QUICK")),
                    help="12 s runs (also OFFSETQUAD_QUICK=1)")
    ap.add_argument("--out", default="waypoint_delivery", help="folder for the figures")
    ap.add_argument("--order", type=int, default=7, help="MinSnap order (7: C^6 rest ends; 4: minimum snap)")
    args = ap.parse_args()
    duration = 12.0 if args.quick else 20.0
    os.makedirs(args.out, exist_ok=True)

    p = oq.Params.paper()
    traj = oq.MinSnap(WAYPOINTS, TIMES, order=args.order)   # rest: derivatives 1..order-1 zero at the ends
    end = traj.times[-1]
    print(f"{traj!r}: max speed <= {traj.bound(1):.3f} m/s, max acceleration <= {traj.bound(2):.3f} m/s^2")
    labels = [label for label, _ in controllers(p, traj)]

    runs = {}
    for cable in ("taut", "hybrid"):
        for label, c in controllers(p, traj):
            res = oq.simulate(p, c, duration=duration, dt=1e-3, initial_state="reference",
                              cable=cable, record_every=10, warn=False)
            runs[cable, label] = res
            moving = res.t <= end
            print(f"{cable:6s} {label:9s}: max error {res.load_error[moving].max():.2e} m while moving, "
                  f"{res.load_error.max():.2e} m overall, {res.load_error[-1]:.2e} m at t = {duration:g} s, "
                  f"min tension {np.nanmin(res.tension):.3f} N, {len(res.events)} cable events")
    for label in labels:
        same = np.array_equal(runs["taut", label].states, runs["hybrid", label].states)
        print(f"{label}: hybrid run {'equals' if same else 'differs from'} the rigid one "
              f"({'the cable stays taut' if same else 'the cable went slack'})")

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, cable in zip(axes, ("taut", "hybrid")):
        for (cab, label), res in runs.items():
            if cab == cable:
                ax.semilogy(res.t, np.maximum(res.load_error, 1e-12), label=label)
        ax.axvline(end, color="k", lw=0.6, ls=":")
        ax.set(title=f"{'rigid' if cable == 'taut' else 'hybrid'} cable", xlabel="t (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("|x_L - x_L^d| (m)")
    axes[0].legend()
    fig.suptitle(f"waypoint delivery (MinSnap order {args.order}, 4 waypoints, 3 m, {end:.1f} s), started on the reference")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "error.png"), dpi=110)

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ts = np.linspace(0.0, end, 400)
    xd = traj.position(ts)
    ax.plot(*xd.T, "k--", lw=1.5, label=f"x_L^d (MinSnap, order {args.order})")
    ax.scatter(*WAYPOINTS.T, color="k", s=30, label="waypoints")
    for (cable, label), res in runs.items():
        if cable == "taut":
            ax.plot(*res.states[:, :3].T, lw=1, label=f"load, {label}")
            quad = oq.quad_position(p, res.states)
            if label == "C_O paper":
                ax.plot(*quad.T, lw=0.8, alpha=0.6, label="quadrotor, C_O paper")
                for k in np.searchsorted(res.t, np.linspace(0.0, end, 9)):   # cable, load to S
                    s_point = res.states[k, :3] - p.cable_length * res.states[k, 6:9]
                    ax.plot(*np.c_[res.states[k, :3], s_point], color="0.4", lw=0.7)
                ax.set_box_aspect(np.ptp(np.vstack([quad, xd]), axis=0))
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="rigid cable: load paths")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "paths3d.png"), dpi=110)
    print(f"figures: {os.path.join(args.out, 'error.png')}, {os.path.join(args.out, 'paths3d.png')}")


if __name__ == "__main__":
    main()
