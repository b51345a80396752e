"""Scenario files: one TOML file describes a whole closed-loop run.

A scenario holds the plant parameters, the controller gains, the desired load trajectory,
the controller, the cable model, the initial state, the duration and the step::

    name = "paper circle, C_O, r1"
    duration = 40.0            # s
    dt = 0.001                 # s, RK4 step with the input held over it
    cable = "taut"             # "taut" (rigid rod) or "hybrid" (the cable may go slack)
    record_every = 1
    thrust_limits = [0.0, 15.0]  # N, optional: clamps the thrust (default: none)
    restitution = 0.0          # of a taut snap of the hybrid cable, in [0, 1]
    envelope = 1e4             # m: |x_L| beyond it is a divergence
    diagnostics = false        # also record the controller's internals (result.diagnostics)

    [params]                   # keywords of oq.Params; missing ones are Table II's
    offset = [0.05, 0.05, -0.05]

    [gains]                    # keywords of oq.Gains; preset = "default" or "exact" (C1)
    kq = 16.0

    [trajectory]               # type (required) = "circle" | "hover" | "lissajous" |
                               #   "min_snap" (order = 4..7) | "fourier" | "sampled"
    type = "circle"
    radius = 3.0               # m
    frequency = 0.3            # Hz

    [controller]               # type = "offset" (C_O) | "zero_offset" (C_Z)
    type = "offset"
    variant = "paper"          # "paper" | "exact" (C_O only)
    w2 = "previous"            # Step 1's W2: "previous" | "estimate" (optional)
    hold_compensation = false  # optional; default: the variant's

    [initial_state]            # type = "paper" | "hover" | "state" | "reference"
    type = "paper"             # "hover": at rest at x_load (default: the reference's start)

:meth:`Scenario.from_toml` reads and checks such a file: an unknown key or a bad value
raises :class:`ScenarioError`, whose message starts with ``FILE:LINE: key:``.
:meth:`Scenario.to_toml` writes one back, :meth:`Scenario.run` runs it
(:func:`offsetquad.simulate`), and :meth:`Scenario.paper` / :meth:`Scenario.builtin` give
the paper's experiments (control.md §5) without any file. :func:`save_result` and
:func:`load_result` keep a result, its parameters and its scenario in one ``.npz``.
"""

from __future__ import annotations

from ..files import atomic_write
from ..params import OFFSETS
from .results import load_result, save_result
from .scenario import Scenario
from .schema import MAX_SAMPLES, MAX_STEPS, ScenarioError, ScenarioTypeError
from .toml_io import MAX_DEPTH, MAX_FILE_BYTES, check_depth, key_lines, parse_toml, read_text

__all__ = ["Scenario", "ScenarioError", "ScenarioTypeError", "OFFSETS", "save_result", "load_result",
           "atomic_write", "MAX_DEPTH", "MAX_FILE_BYTES", "MAX_SAMPLES", "MAX_STEPS", "check_depth",
           "key_lines", "parse_toml", "read_text"]
