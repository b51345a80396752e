"""Linearisation and stability of the taut system and its closed loop (the core's
``offsetquad::linear``; exact Jacobians by forward-mode automatic differentiation).

Tangent coordinates of a taut state (16, names in :data:`TANGENT_NAMES`): ``dx_L`` (3, m,
world), ``dv_L`` (3, m/s), ``dq = a b1 + b b2`` (2) in the basis of T_qS² given by the rule
``e`` = the world axis with the smallest ``|q_i|`` (the first of equals),
``b1 = (e - (e.q) q)/|...|``, ``b2 = q x b1``; ``domega = c b1 + d b2 - (omega.dq) q`` (2,
rad/s); ``dtheta`` (3, rad, body) with ``R exp(hat(dtheta))``; ``dOmega`` (3, rad/s, body).
Input coordinates (4, :data:`INPUT_NAMES`): thrust (N) and moment (N m, body).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Tuple

import numpy as np

from . import _core

TANGENT_NAMES: Tuple[str, ...] = tuple(_core.TANGENT_NAMES)
INPUT_NAMES: Tuple[str, ...] = tuple(_core.INPUT_NAMES)


@dataclass(frozen=True)
class Stability:
    """The stability of a closed-loop orbit (a hover fixed point or a periodic orbit).

    ``multipliers``: eigenvalues of the monodromy matrix (complex, by decreasing modulus);
    ``rates``: their decay rates ``-ln|mu| / period`` (1/s); ``slowest_rate`` the smallest
    (negative: unstable); ``mode``: the eigenvector of the largest multiplier by coordinate
    name (complex, largest entry 1); ``names`` the coordinates (:data:`TANGENT_NAMES`, then the
    controller memory it reads: ``W2c.*`` rad/s² body, ``prev_f`` N, ``prev_M.*`` N m);
    ``state`` (24,) and ``memory`` the orbit at ``t = 0``; ``period`` (s), ``dt`` (s),
    ``steps`` per period; ``monodromy`` (n, n); ``residual`` of the orbit's Newton solve;
    ``constant``: the reference does not move (``Hover``, a circle of frequency 0), so the
    "orbit" is a fixed point and ``period`` only the window the multipliers are taken over
    (a constant trajectory reports ``period = 1`` s: every period fits it).
    """

    multipliers: np.ndarray
    rates: np.ndarray
    slowest_rate: float
    mode: Dict[str, complex]
    names: Tuple[str, ...]
    state: np.ndarray
    memory: dict
    period: float
    dt: float
    steps: int
    monodromy: np.ndarray
    residual: float
    constant: bool = False

    @property
    def largest_multiplier(self) -> complex:
        """The multiplier of largest modulus."""
        return complex(self.multipliers[0])

    @property
    def stable(self) -> bool:
        """Every multiplier strictly inside the unit circle."""
        return bool(np.abs(self.multipliers[0]) < 1.0)

    def __repr__(self) -> str:
        window = (f"constant reference (a fixed point; multipliers over {self.period:g} s)" if self.constant
                  else f"period={self.period:g} s")
        return (f"Stability({window}, steps={self.steps}, slowest_rate={self.slowest_rate:.4g} 1/s, "
                f"largest multiplier={self.largest_multiplier:.4g})")


def _stability(d: dict, constant: bool = False) -> Stability:
    mult = d["multipliers"][0] + 1j * d["multipliers"][1]
    mode = d["mode"][0] + 1j * d["mode"][1]
    names = tuple(d["names"])
    with np.errstate(divide="ignore"):
        rates = -np.log(np.abs(mult)) / d["period"]
    return Stability(
        multipliers=mult, rates=rates, slowest_rate=float(d["slowest_rate"]),
        mode={n: complex(z) for n, z in zip(names, mode)}, names=names, state=d["state"],
        memory=d["memory"], period=float(d["period"]), dt=float(d["dt"]), steps=int(d["steps"]),
        monodromy=d["monodromy"], residual=float(d["residual"]), constant=constant,
    )


def linearize(params, state, thrust: float, moment) -> Tuple[np.ndarray, np.ndarray]:
    """``(A (16, 16), B (16, 4))`` of the taut dynamics at ``(state, thrust N, moment N m body)``:
    ``d(zeta)/dt = A zeta + B du`` in the tangent coordinates of this module (the moving frame
    of the basis rule, so that a step's Jacobian is ``I + dt A + O(dt²)``)."""
    return _core.linearize(params, state, thrust, moment)


def step_jacobian(params, state, thrust: float, moment, dt: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One RK4 + projection step (:func:`offsetquad.step`) of ``dt`` s and its exact Jacobians:
    ``(Phi (16, 16), Gamma (16, 4), end_state (24,))``, from the tangent coordinates at
    ``state`` (and the input) to those at the end state."""
    return _core.step_jacobian(params, state, thrust, moment, dt)


def closed_loop_jacobian(params, controller, t: float, state, dt: float) -> Tuple[np.ndarray, Tuple[str, ...]]:
    """The exact Jacobian of one closed-loop sample (``controller.compute(t, state, dt=dt)``
    then :func:`offsetquad.step`) with respect to the state and the controller memory it
    reads, from the controller's current ``memory`` (not advanced): ``(J (n, n), names)``.
    Memory the controller reads but does not have yet (before its first sample) has zero
    columns. ``controller``: :class:`OffsetController` or :class:`ZeroOffsetController`."""
    j, names = _core.closed_loop_jacobian(params, controller, t, state, dt)
    return j, tuple(names)


def closed_loop_eigenvalues(params, controller, dt: float) -> Stability:
    """The closed loop at hover, sampled every ``dt`` s: its fixed point (found by Newton's
    method, so C_Z's offset equilibrium too) and the eigenvalues of the sample Jacobian there
    (``period = dt``). The controller's reference must be constant (:class:`Hover`)."""
    return _stability(_core.closed_loop_eigenvalues(params, controller, dt), constant=True)


def floquet(params, controller, dt: float) -> Stability:
    """The Floquet multipliers of the closed loop along its periodic orbit (from ``t = 0``) for
    a periodic reference, sampled every ``dt`` s; the period must be a whole number of samples
    (else a ValueError suggests a ``dt``). A constant reference (:class:`Hover`) reports a
    1-s period, so its "orbit" is the hover fixed point and the multipliers are those of 1 s
    of samples (``Stability.constant`` is True; :func:`closed_loop_eigenvalues` gives one
    sample's)."""
    d = _core.floquet(params, controller, dt)
    return _stability(d, constant=_is_constant(controller, d["period"]))


def _is_constant(controller, period: float) -> bool:
    """True when the controller's desired load position is the same at 8 times of the period
    (a constant reference; a moving periodic one differs somewhere on that grid)."""
    xs = [controller.desired_position(k * period / 8) for k in range(8)]
    return all(x is not None and np.array_equal(x, xs[0]) for x in xs)


def period_dt(period: float, dt: float) -> float:
    """The sample time nearest ``dt`` (s) that divides ``period`` (s) into whole samples.

    Both must be finite and > 0 (``ValueError``; bools and non-numbers: ``TypeError``), and
    ``period/dt`` at most ``floquet``'s cap of 1e7 samples per period.
    """
    period, dt = _core.as_real("period", period), _core.as_real("dt", dt)
    for name, x in (("period", period), ("dt", dt)):
        if not (np.isfinite(x) and x > 0):
            raise ValueError(f"{name} must be finite and > 0 (s), got {x!r}")
    n = round(period / dt) if np.isfinite(period / dt) else np.inf
    if n > MAX_ORBIT_SAMPLES:
        raise ValueError(f"dt must be at least period/{MAX_ORBIT_SAMPLES:g} = {period / MAX_ORBIT_SAMPLES!r} s "
                         f"(floquet takes at most {MAX_ORBIT_SAMPLES:g} samples per period), got {dt!r}")
    return period / max(1, n)


#: The most samples per period that ``floquet`` takes (the core's ``MAX_ORBIT_SAMPLES``).
MAX_ORBIT_SAMPLES = _core.MAX_ORBIT_SAMPLES


__all__ = ["INPUT_NAMES", "TANGENT_NAMES", "Stability", "closed_loop_eigenvalues", "closed_loop_jacobian",
           "floquet", "linearize", "MAX_ORBIT_SAMPLES", "period_dt", "step_jacobian"]


# --- the README's "How stable is it?" table -------------------------------------------------

#: The frequencies (Hz) of the paper's circle in the stability table (0: hover).
TABLE_FREQUENCIES = (0.0, 0.05, 0.1, 0.2, 0.3)
#: The sample time (s) the table aims at; each period is a whole number of samples near it.
TABLE_DT = 2e-3


def _table_controllers(p):
    """(label, offset label, plant, controller factory) of the table's rows."""
    from ._core import Circle, Gains, Hover, OffsetController, ZeroOffsetController
    from .params import OFFSETS

    def traj(f):
        return Hover() if f == 0.0 else Circle(frequency=f)

    rows = []
    for off in sorted(OFFSETS):
        plant = p.replace(offset=OFFSETS[off])
        rows.append(("C_O paper variant, paper gains", off, plant, lambda f, q=plant: OffsetController(q, traj(f))))
        rows.append(("C_O exact variant, C1 gains", off, plant,
                     lambda f, q=plant: OffsetController(q, traj(f), gains=Gains.exact(), variant="exact")))
        rows.append(("C_Z, paper gains", off, plant, lambda f, q=plant: ZeroOffsetController(q, traj(f))))
    return rows


def stability_rows(p=None):
    """The table's numbers: ``(controller, offset, frequency, slowest rate 1/s, |largest multiplier|)``
    per row and frequency (hover: eigenvalues of the sample map; else Floquet multipliers)."""
    from .params import Params

    p = Params.paper() if p is None else p
    out = []
    for label, off, plant, make in _table_controllers(p):
        for f in TABLE_FREQUENCIES:
            c = make(f)
            if f == 0.0:
                s = closed_loop_eigenvalues(plant, c, TABLE_DT)
            else:
                s = floquet(plant, c, period_dt(1.0 / f, TABLE_DT))
            out.append((label, off, f, s.slowest_rate, abs(s.largest_multiplier)))
    return out


def stability_markdown(rows) -> str:
    """The README table of :func:`stability_rows`: the slowest rate (1/s) and its time
    constant per controller, offset and frequency."""
    freqs = sorted({r[2] for r in rows})
    head = "| controller | offset | " + " | ".join("hover" if f == 0 else f"{f:g} Hz" for f in freqs) + " |\n"
    head += "|---|---|" + "---|" * len(freqs) + "\n"
    body = ""
    keys = list(dict.fromkeys((r[0], r[1]) for r in rows))
    for key in keys:
        cells = {r[2]: r for r in rows if (r[0], r[1]) == key}
        body += f"| {key[0]} | {key[1]} | " + " | ".join(
            f"{cells[f][3]:.3g} (τ {1 / cells[f][3]:.2f} s)" for f in freqs) + " |\n"
    return head + body
