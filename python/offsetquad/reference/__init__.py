"""Plain-NumPy reference of the offset quadrotor-load model and its paper controllers.

This module is the readable definition of what offsetquad computes, written independently
of the Rust core so that the core can be checked against it. It is slow and validates
little: it is a reference, not an API.

Conventions (``docs/spec/equations.md`` §1; paper Zeng & Sreenath, Table I):

- World frame z up, gravity ``-g e3``; SI units throughout (m, s, kg, N, N m, rad).
- ``R`` maps body vectors to world vectors; ``Omega`` is the quadrotor angular velocity in
  the body frame; ``r`` the offset from the quadrotor CoM to the suspension point ``S``,
  body frame.
- ``q`` is the unit vector from ``S`` to the load (world); ``omega`` the load angular
  velocity (world), ``q_dot = omega x q``, ``omega . q = 0``.
- Geometry (eq. 1): ``x_Q = x_L - L q - R r``.
- Taut state ``(24,)``: ``x_L(3) v_L(3) q(3) omega(3) R(9, row-major) Omega(3)``.
- Slack state ``(24,)``: ``x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)``.

The taut dynamics are derived here as Newton-Euler with the cable tension as a Lagrange
multiplier (one 10x10 linear solve), not from the paper's eq. 7-11, so that agreement with
an implementation of eq. 7-11 is a real check.

Parameters ``p`` may be any object with attributes ``quad_mass, load_mass, inertia,
cable_length, offset, gravity`` (such as ``offsetquad.Params``) or a dict with those keys.
``inertia`` is three principal moments or a 3x3 matrix (body frame, kg m^2).
"""

from __future__ import annotations

from .control import DEFAULT_GAINS, OffsetController, ZeroOffsetController, errors
from .experiment import FINAL_WINDOW, paper_initial_state, simulate
from .flat import circle, flat_reference
from .jets import Jet, jcross, jdot, jnormalize, jpow
from .rigid import (
                    E1,
                    E3,
                    angular_momentum,
                    cross,
                    derivative,
                    energy,
                    hat,
                    hover_state,
                    linear_momentum,
                    model,
                    nearest_rotation,
                    pack,
                    project,
                    quad_position,
                    quad_velocity,
                    step,
                    tension,
                    unpack,
                    unpack_slack,
                    vee,
)
from .slack import impact, slack_derivative, slack_energy, to_slack, to_taut

__all__ = [
    "hat", "vee", "cross", "unpack", "pack", "unpack_slack", "model",
    "derivative", "tension", "quad_position", "quad_velocity", "energy",
    "linear_momentum", "angular_momentum", "hover_state", "nearest_rotation", "project", "step",
    "slack_derivative", "to_slack", "to_taut", "impact", "slack_energy",
    "Jet", "jdot", "jcross", "jpow", "jnormalize",
    "circle", "flat_reference", "errors", "DEFAULT_GAINS", "E1", "E3", "FINAL_WINDOW",
    "OffsetController", "ZeroOffsetController", "paper_initial_state", "simulate",
]
