"""Gain study of the paper variant of C_O (issue 19, item 4): the slowest decay rate and the
largest Floquet multiplier along the paper's 0.3 Hz circle (offset r1) over a grid of
(k_q, k_omega, eps, k_x, k_v), the gains that maximise the slowest rate with every multiplier
inside the unit circle, and their final errors in the paper's 40 s experiments.

    python docs/stability/gain_study.py        # writes gain_study.json and gain_study.png here

tests/test_linear.py checks that README's numbers are this file's JSON and recomputes the
best point.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

import offsetquad as oq
from offsetquad.linear import period_dt
from offsetquad.params import OFFSETS

HERE = Path(__file__).resolve().parent
FREQUENCY = 0.3
DT = period_dt(1.0 / FREQUENCY, 2e-3)
GRID = {
    "kq": (9.0, 16.0, 25.0),
    "kw": (4.0, 6.0, 8.0),
    "eps": (0.07, 0.1, 0.14),
    "kx_scale": (1.0, 2.0),   # times the paper's k_x = (2, 2, 4)
    "kv_scale": (1.0, 1.5),   # times the paper's k_v = (2.5, 2.5, 4)
}


def gains(point: dict) -> oq.Gains:
    base = oq.Gains()
    return base.replace(kq=point["kq"], kw=point["kw"], eps=point["eps"],
                        kx=np.asarray(base.kx) * point["kx_scale"], kv=np.asarray(base.kv) * point["kv_scale"])


def evaluate(point: dict, offset: str = "r1") -> dict:
    p = oq.Params.paper().replace(offset=OFFSETS[offset])
    try:
        s = oq.floquet(p, oq.OffsetController(p, oq.Circle(frequency=FREQUENCY), gains=gains(point)), DT)
        return {**point, "slowest_rate": s.slowest_rate, "largest_multiplier": abs(s.largest_multiplier)}
    except ValueError:  # no orbit found (unstable loop)
        return {**point, "slowest_rate": float("nan"), "largest_multiplier": float("nan")}


def final_errors(point: dict) -> dict:
    """The paper's experiment (40 s at dt = 1 ms from its initial state) at 0.3 Hz for both offsets."""
    out = {}
    for off in sorted(OFFSETS):
        p = oq.Params.paper().replace(offset=OFFSETS[off])
        res = oq.simulate(p, oq.OffsetController(p, oq.Circle(frequency=FREQUENCY), gains=gains(point)), warn=False)
        out[off] = res.final_error
    return out


def markdown(result: dict) -> str:
    """The README summary of a study's JSON: the paper's and the best gains, their slowest
    rate and largest multiplier (0.3 Hz, r1), and their final errors (m) in the 40 s runs."""
    lines = ["| gains | k_q | k_ω | ε | k_x | k_v | slowest rate [1/s] | largest multiplier |"
             " final error r1 [m] | final error r2 [m] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name in ("paper", "best"):
        r, fe = result[name], result["final_error"][name]
        lines.append(f"| {name} | {r['kq']:g} | {r['kw']:g} | {r['eps']:g} | ×{r['kx_scale']:g} | ×{r['kv_scale']:g} | "
                     f"{r['slowest_rate']:.3g} | {r['largest_multiplier']:.3g} | {fe['r1']:.3g} | {fe['r2']:.3g} |")
    stable = sum(1 for r in result["rows"] if r["largest_multiplier"] < 1.0)
    lines.append("")
    lines.append(f"{stable} of the {len(result['rows'])} grid points have every multiplier inside the unit circle.")
    return "\n".join(lines) + "\n"


def main() -> None:
    keys = list(GRID)
    rows = [evaluate(dict(zip(keys, v))) for v in itertools.product(*GRID.values())]
    ok = [r for r in rows if r["largest_multiplier"] < 1.0]
    best = max(ok, key=lambda r: r["slowest_rate"])
    paper = {"kq": 16.0, "kw": 6.0, "eps": 0.1, "kx_scale": 1.0, "kv_scale": 1.0}
    paper_row = next(r for r in rows if all(r[k] == paper[k] for k in keys))
    result = {"frequency": FREQUENCY, "dt": DT, "grid": GRID, "rows": rows, "best": best, "paper": paper_row,
              "final_error": {"best": final_errors(best), "paper": final_errors(paper)}}
    (HERE / "gain_study.json").write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    r = np.array([[x["slowest_rate"], x["largest_multiplier"], x["kq"]] for x in rows])
    sc = ax.scatter(r[:, 1], r[:, 0], c=r[:, 2], cmap="viridis", s=18)
    ax.scatter([paper_row["largest_multiplier"]], [paper_row["slowest_rate"]], marker="s", facecolor="none",
               edgecolor="k", s=80, label="paper gains")
    ax.scatter([best["largest_multiplier"]], [best["slowest_rate"]], marker="*", color="r", s=120, label="best")
    ax.set_xlabel("largest |Floquet multiplier| (0.3 Hz circle, r1)")
    ax.set_ylabel("slowest decay rate [1/s]")
    fig.colorbar(sc, label="k_q")
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / "gain_study.png", dpi=120)


if __name__ == "__main__":
    main()
