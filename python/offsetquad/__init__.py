"""offsetquad: a quadrotor carrying a load on a cable hung from an offset suspension point.

Dynamics and geometric control of the system of Zeng & Sreenath, "Geometric Control of a
Quadrotor with a Load Suspended from an Offset", with a Rust core. SI units; z up, gravity
-g e3; ``R`` maps body to world; ``Omega`` is the body angular velocity; ``q`` is the unit
vector from the suspension point to the load and ``omega`` its angular velocity (world).

The taut state is the ``(24,)`` array ``x_L v_L q omega R(row-major) Omega``; every function
that takes a state also takes a batch ``(N, 24)``.
"""

from __future__ import annotations

from . import _core, sweep  # noqa: F401  (_core: the compiled module, also public)
from ._core import (
    Circle,
    Controller,
    ControllerBatch,
    Disturbance,
    Drag,
    Fourier,
    Gains,
    Hover,
    Lissajous,
    LoadAttitudeController,
    MinSnap,
    OffsetController,
    QuadAttitudeController,
    Rotors,
    Sensing,
    Trajectory,
    Wind,
    ZeroOffsetController,
    angular_momentum,
    derivative,
    energy,
    hover_state,
    hybrid_step,
    impact,
    linear_momentum,
    paper_initial_state,
    quad_position,
    quad_velocity,
    slack_derivative,
    slack_energy,
    step,
    step_external,
    step_slack,
    tension,
    to_slack,
    to_taut,
)
from ._version import __version__
from .batch import Batch, ManyResult, simulate_many
from .diagnostics import Diagnostics
from .errors import (
    ChatterWarning,
    DivergenceError,
    NegativeThrustWarning,
    OffsetQuadError,
    OffsetQuadWarning,
    SaturationWarning,
    SimulationInterrupted,
    SlackTensionWarning,
)
from .linear import (
    Stability,
    closed_loop_eigenvalues,
    closed_loop_jacobian,
    floquet,
    linearize,
    step_jacobian,
)
from .params import Params
from .reproduce import reproduce
from .scenario import Scenario, ScenarioError, load_result, save_result
from .sim import Event, SimResult, simulate
from .state import STATE_TOL, StateParts, state, unpack
from .trajectories import SplineTrajectory, sampled_trajectory

__all__ = [
    "__version__",
    "Circle", "Controller", "Event", "Gains", "Hover", "Lissajous", "LoadAttitudeController", "OffsetController", "QuadAttitudeController",
    "SimResult", "Trajectory", "ZeroOffsetController", "simulate",
    "Batch", "ManyResult", "simulate_many", "reproduce", "Scenario", "ScenarioError",
    "load_result", "save_result", "sweep", "Fourier", "SplineTrajectory", "sampled_trajectory",
    "DivergenceError", "OffsetQuadError", "SimulationInterrupted", "OffsetQuadWarning", "ChatterWarning",
    "NegativeThrustWarning", "SaturationWarning", "SlackTensionWarning", "Params", "STATE_TOL", "StateParts",
    "angular_momentum", "derivative", "energy", "hover_state", "linear_momentum",
    "paper_initial_state", "quad_position", "quad_velocity", "state", "step", "tension",
    "unpack", "hybrid_step", "impact", "slack_derivative", "slack_energy", "step_slack",
    "to_slack", "to_taut", "Diagnostics",
    "MinSnap",
    "Stability", "closed_loop_eigenvalues", "closed_loop_jacobian", "floquet", "linearize", "step_jacobian",
    "ControllerBatch",
    "Rotors", "Wind", "Drag", "Sensing", "Disturbance", "step_external",
]

del annotations  # the __future__ import's name, not part of the package
