"""The compiled core of offsetquad (Rust, PyO3).

Conventions (everywhere): SI units; world frame z up, gravity -g e3; ``R`` maps body to
world; ``Omega`` is the body angular velocity; ``q`` is the unit vector from the suspension
point S to the load and ``omega`` its angular velocity in the world frame
(``q_dot = omega x q``, ``omega . q = 0``); ``x_Q = x_L - L q - R r`` with the offset ``r``
in the body frame. The ``thrust`` (N) acts along ``b3 = R e3``; the ``moment`` (N m) is in
the body frame.

The taut state is a ``(24,)`` float64 array ``x_L(3) v_L(3) q(3) omega(3) R(9, row-major)
Omega(3)``; every function that takes a state also takes a batch ``(N, 24)`` with thrust
``(N,)`` (or a scalar) and moment ``(N, 3)`` (or ``(3,)``). Bad input raises ``ValueError``
(or ``TypeError``) naming the argument.

Docstrings: this stub is their one source. ``rust/python/build.rs`` reads the docstring of every
class, function, method and property here into the extension (``#[doc = pydoc!(Key)]`` in the
binding), so edit them here only; the build fails on a docstring it cannot parse (write
triple-double-quoted strings, plain or ``r``) and on a name the binding documents that this file lacks.
"""

from typing import Any, Callable, ClassVar, Dict, List, Optional, Protocol, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import disjoint_base, final

_F64 = NDArray[np.float64]
_Vec3 = Union[ArrayLike, Tuple[float, float, float]]

class _HasDerivatives(Protocol):
    def derivatives(self, t: float, /) -> ArrayLike: ...

class _HasCompute(Protocol):
    def compute(self, t: float, state: _F64, /) -> Tuple[float, ArrayLike]: ...

_TrajectoryLike = Union["Trajectory", _HasDerivatives, Callable[[float], ArrayLike]]
_ControllerLike = Union["Controller", _HasCompute, Callable[[float, _F64], Tuple[float, ArrayLike]]]

__all__ = [
    "Fourier",
    "slack_derivative", "step_slack", "to_slack", "to_taut", "impact", "slack_energy", "hybrid_step",
    "Params", "STATE_DIM", "MANIFOLD_TOL", "STATE_TOL", "MAX_BUFFER_BYTES", "MAX_SENSING_DELAY_STEPS",
    "FINAL_WINDOW", "FINAL_WINDOW_TOL", "RECORD_FIELDS", "PARAMS_KEYS", "derivative", "step", "tension",
    "energy", "quad_position", "quad_velocity", "linear_momentum", "angular_momentum", "hover_state",
    "paper_initial_state", "check_state", "Gains", "Trajectory", "Circle", "Hover",
    "Lissajous", "Controller", "OffsetController", "ZeroOffsetController", "LoadAttitudeController", "QuadAttitudeController",
    "simulate", "simulate_many", "step_inplace", "rows_copy", "set_rows", "as_real", "as_int",
    "DIAGNOSTIC_FIELDS",
    "MinSnap",
    "linearize", "step_jacobian", "closed_loop_jacobian", "closed_loop_eigenvalues", "floquet",
    "TANGENT_NAMES", "INPUT_NAMES", "MAX_ORBIT_SAMPLES", "HYBRID_DEFAULTS",
    "ControllerBatch", "EnvStepper",
    "Rotors", "rotors_step", "Wind", "Drag", "Sensing", "Disturbance", "step_external", "ExternalBatch",
]

#: Length of the flat state, 24.
STATE_DIM: int
#: Tolerance (1e-6) to which states given to the controllers must lie on the manifold.
MANIFOLD_TOL: float
#: Default tolerance (1e-9) of ``check_state`` and ``offsetquad.state`` on the same three quantities.
STATE_TOL: float
#: The most samples per period (1e7) that ``floquet`` takes.
MAX_ORBIT_SAMPLES: float
#: The hybrid cable's option defaults of ``hybrid_step`` (restitution, event_tol s, tension_tol N,
#: contact_speed m/s, max_events_per_step): the core's, one source for the signature's literals.
HYBRID_DEFAULTS: Dict[str, float]
#: Largest buffer (bytes, 4 GiB) one call may allocate for its arguments; beyond: MemoryError.
MAX_BUFFER_BYTES: int
#: The longest sensing delay, in steps of dt (the delay line's length).
MAX_SENSING_DELAY_STEPS: int
#: The final-error window (5.0 s): ``final_error`` averages ``load_error`` over ``t >= t[-1] - FINAL_WINDOW - FINAL_WINDOW_TOL``.
FINAL_WINDOW: float
#: Slack (1e-9 s) on the start of the final-error window (a sample on the boundary counts).
FINAL_WINDOW_TOL: float
#: The per-sample fields of a simulation record, in order: t, states, thrust, moment, tension, desired, load_error, mode.
RECORD_FIELDS: Tuple[str, ...]
#: The keywords of ``Params`` and the keys of ``Params.to_dict`` / ``from_dict``, in order.
PARAMS_KEYS: Tuple[str, ...]

@disjoint_base
class Params:
    """Physical parameters (SI units; frames as in the paper). Immutable.

    ``Params(quad_mass=0.5, load_mass=0.087, inertia=(2.32e-3, 2.32e-3, 0.4e-3),
    cable_length=1.0, offset=(0.05, 0.05, -0.05), gravity=9.81)``: masses in kg, inertia
    (kg m², body frame, about the CoM) as three principal moments or a 3x3 symmetric
    positive-definite matrix, cable length in m, offset r from the CoM to the suspension
    point in m (body frame; zero is the plain slung-load model), gravity in m/s². Omitted
    values are Table II's. Masses, L and g must be finite and > 0.
    """

    def __new__(
        cls,
        quad_mass: Optional[float] = None,
        load_mass: Optional[float] = None,
        inertia: Optional[ArrayLike] = None,
        cable_length: Optional[float] = None,
        offset: Optional[_Vec3] = None,
        gravity: Optional[float] = None,
    ) -> "Params": ...
    @classmethod
    def paper(cls) -> "Params":
        """Table II of the paper: m_Q = 0.5 kg, m_L = 0.087 kg, J = diag(2.32, 2.32, 0.4)e-3 kg m²,
        L = 1 m, r = (0.05, 0.05, -0.05) m (body), g = 9.81 m/s²."""
    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "Params":
        """Builds parameters from a dict with the constructor's keys; unknown keys are refused."""
    def to_dict(self) -> Dict[str, Any]:
        """The parameters as a plain dict (floats and lists), the inverse of `from_dict`.
        A diagonal inertia is written as its 3 principal moments."""
    def replace(self, **changes: Any) -> "Params":
        """A copy with some fields changed: `p.replace(offset=(0, 0, -0.05))`."""
    def hover_input(self) -> Tuple[float, _F64]:
        """The hover input `(thrust, moment)`: (m_Q + m_L) g (N) and the trim moment
        m_L g (r × e3) (N m, body) that holds the level quadrotor with the load below S."""
    @property
    def quad_mass(self) -> float:
        """Quadrotor mass m_Q, kg."""
    @property
    def load_mass(self) -> float:
        """Load mass m_L, kg."""
    @property
    def inertia(self) -> _F64:
        """Quadrotor inertia J about its CoM, kg m², body frame, as a (3, 3) array."""
    @property
    def cable_length(self) -> float:
        """Cable length L, m."""
    @property
    def offset(self) -> _F64:
        """Offset r from the quadrotor CoM to the suspension point, m, body frame, (3,)."""
    @property
    def gravity(self) -> float:
        """Gravitational acceleration g, m/s² (gravity is -g e3)."""
    @property
    def total_mass(self) -> float:
        """m_Q + m_L, kg."""
    def __eq__(self, value: object, /) -> bool: ...
    def __ne__(self, value: object, /) -> bool: ...
    def __lt__(self, value: object, /) -> bool: ...
    def __le__(self, value: object, /) -> bool: ...
    def __gt__(self, value: object, /) -> bool: ...
    def __ge__(self, value: object, /) -> bool: ...
    def __hash__(self, /) -> int: ...
    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling (multiprocessing, Dask) and `copy` go through the constructor."""

@final
class Gains:
    """Controller gains (control.md §5). All acceleration-level.

    ``Gains(kx=(2, 2, 4), kv=(2.5, 2.5, 4), kq=16, kw=6, kR=4, kOmega=4, eps=0.1)``: ``kx``,
    ``kv`` the diagonal load position and velocity gains (1/s², 1/s), ``kq``, ``kw`` the
    cable-attitude PD gains, ``kR``, ``kOmega`` and ``eps`` the attitude loop (feedback
    ``kR/eps² e_R + kOmega/eps e_Omega``). Omitted values are the defaults above; all must
    be finite and > 0.
    """

    __hash__: ClassVar[None]  # type: ignore[assignment]
    def __new__(
        cls,
        kx: Optional[_Vec3] = None,
        kv: Optional[_Vec3] = None,
        kq: Optional[float] = None,
        kw: Optional[float] = None,
        kR: Optional[float] = None,
        kOmega: Optional[float] = None,
        eps: Optional[float] = None,
    ) -> "Gains": ...
    @staticmethod
    def exact() -> "Gains":
        """Gains C1 of control.md §7 (4) for the exact variant: kq = 25, kw = 8, eps = 0.07."""
    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "Gains":
        """Builds gains from a dict with the constructor's keys; unknown keys are refused."""
    def to_dict(self) -> Dict[str, Any]:
        """The gains as a dict of plain floats and lists (the constructor's keywords)."""
    def replace(self, **changes: Any) -> "Gains":
        """A copy with some gains changed."""
    @property
    def kx(self) -> _F64:
        """Load position gains, diagonal, (3,), 1/s²."""
    @property
    def kv(self) -> _F64:
        """Load velocity gains, diagonal, (3,), 1/s."""
    @property
    def kq(self) -> float:
        """Cable attitude gain k_q, 1/s²."""
    @property
    def kw(self) -> float:
        """Cable angular-rate gain k_ω, 1/s."""
    @property
    def kR(self) -> float:
        """Attitude gain k_R (used as k_R/ε²)."""
    @property
    def kOmega(self) -> float:
        """Angular-rate gain k_Ω (used as k_Ω/ε)."""
    @property
    def eps(self) -> float:
        """Time-scale separation ε of the attitude loop."""
    def __eq__(self, value: object, /) -> bool: ...
    def __ne__(self, value: object, /) -> bool: ...
    def __lt__(self, value: object, /) -> bool: ...
    def __le__(self, value: object, /) -> bool: ...
    def __gt__(self, value: object, /) -> bool: ...
    def __ge__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the constructor."""

@disjoint_base
class Trajectory:
    """A desired load trajectory x_L^d(t) (world frame, m) with its derivatives up to order 6.

    The native trajectories are :class:`Circle`, :class:`Hover`, :class:`Lissajous` and
    :class:`Fourier`. Controllers also take any Python object with ``derivatives(t) -> (7, 3)``
    or a callable ``f(t) -> (7, 3)``.
    """

    def derivatives(self, t: float) -> _F64:
        """The derivatives of x_L^d at t (s) as a (7, 3) array: row k is d^k x / dt^k (m/s^k)."""
    def position(self, t: Union[float, ArrayLike]) -> _F64:
        """x_L^d(t), m, world. Also accepts an array of times and returns shape ``t.shape + (3,)``
        ((n, 3) for n times)."""
    def yaw_direction(self, t: float) -> _F64:
        """The heading b1d(t) (world, unit) used for the quadrotor yaw; e1 by default."""
    @property
    def period(self) -> Optional[float]:
        """The period (s) if the trajectory is periodic, else None. A Python trajectory may
        give one as its ``period`` attribute (the exact variant needs it, or else a
        ``rest_interval = (t0, t1)`` attribute, or ``duration = T`` for ``(0, T)``: the
        reference is at rest outside that interval)."""
    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the constructor."""

@final
class Circle(Trajectory):
    """The circle of eq. 41: x = [A(1 - cos 2πft), A sin 2πft, height] (starts at (0, 0, height)).

    ``radius`` A (m, >= 0, default 3), ``frequency`` f (Hz, >= 0, default 0.3; 0 holds the
    start point), ``height`` (m, default 0).
    """

    def __new__(cls, radius: Optional[float] = None, frequency: Optional[float] = None,
                height: Optional[float] = None) -> "Circle": ...
    @property
    def radius(self) -> float:
        """Radius A, m."""
    @property
    def frequency(self) -> float:
        """Frequency f, Hz."""
    @property
    def height(self) -> float:
        """Height of the circle's plane, m."""

@final
class Hover(Trajectory):
    """Holding the load still at `point` (m, world; default the origin)."""

    def __new__(cls, point: Optional[_Vec3] = None) -> "Hover": ...
    @property
    def point(self) -> _F64:
        """The held load position, m, world, (3,)."""

@final
class Lissajous(Trajectory):
    """x = center + amplitude ∘ sin(2π frequency t + phase), per axis (m, Hz, rad).

    Defaults: center (0, 0, 0) m, amplitude (2, 1, 0) m, frequency (0.2, 0.4, 0) Hz (a
    figure eight), phase (0, 0, 0) rad.
    """

    def __new__(cls, center: Optional[_Vec3] = None, amplitude: Optional[_Vec3] = None,
                frequency: Optional[_Vec3] = None, phase: Optional[_Vec3] = None) -> "Lissajous": ...

@disjoint_base
class Controller:
    """Base class of the native controllers: `compute(t, state, dt=None) -> (thrust, moment)`.

    Memory: a controller carries :attr:`memory` from one sample to the next (Step 4's W2c,
    used by ``w2="previous"``, and the previous input, used by the hold compensation).
    :meth:`compute` advances it, ``compute(..., advance=False)`` does not, :meth:`reset`
    restores the initial memory. ``simulate`` resets the controller first and runs it in
    place; ``simulate_many`` runs copies and leaves it unchanged. ``copy.copy``,
    ``copy.deepcopy`` and pickling rebuild the controller from its constructor's arguments
    and carry the memory over (a Python trajectory or reference must be picklable itself).
    """

    def compute(self, t: float, state: ArrayLike, dt: Optional[float] = None,
                advance: bool = True) -> Tuple[float, _F64]:
        """The input to hold from time `t` (s) at the taut `state` (24,): `(thrust N, moment (3,) N m body)`.
        `dt` (s): the input will be held that long, and the hold compensation (if on) is applied
        as in `simulate`; `None`: no hold compensation. `advance=False` evaluates without
        advancing the memory."""
    def __call__(self, t: float, state: ArrayLike, dt: Optional[float] = None) -> Tuple[float, _F64]: ...  # compute(t, state, dt)
    @property
    def memory(self) -> Dict[str, Any]:
        """What the controller carries to its next sample: `{"W2c": (3,) or None, "input":
        (thrust, moment (3,)) or None}` (rad/s² body; N, N m body). Read-only."""
    @property
    def errors(self) -> Dict[str, _F64]:
        """Tracking errors of the last `compute` (e_x, e_v, e_q, e_qdot, e_R, e_Omega; e_R and
        e_Omega against the commanded R_c, Omega_c, e_q against q_c). (3,) arrays: e_x m,
        e_v m/s, world; e_R, e_Omega body."""
    def reset(self) -> None:
        """Restores the initial memory (no previous W2c, no previous input) and clears `errors`."""
    def reference(self, t: float) -> Dict[str, Any]:
        """The flat feed-forward at time t: x_load, v_load, a_load, q, q_dot, q_ddot, x_quad, R,
        Omega, Omega_dot, thrust (world frame except Omega, Omega_dot: body)."""
    def desired_position(self, t: float) -> Optional[_F64]:
        """The desired load position at t (m, world); None for the attitude-only controllers."""
    def reference_state(self, t: float) -> _F64:
        """The (24,) taut state on the controller's flat reference at t (s): x_L^d, v_L^d (world),
        q_d, omega_d = q_d x q_d_dot (world), R_d (row-major), Omega_d (body); for the exact
        variant its exact map. On the manifold. ``simulate(..., initial_state="reference")``
        starts there. AttributeError for the attitude-only controllers (no flat reference)."""
    @property
    def gains(self) -> Gains:
        """The gains."""
    @property
    def variant(self) -> str:
        """"paper" or "exact"."""
    @property
    def w2(self) -> str:
        """Step 1's W2 of C_O / C_Z: "previous" (the previous sample's W2c, control.md §3) or
        "estimate" (the feedback-free estimate of §7 (2))."""
    @property
    def hold_compensation(self) -> bool:
        """Whether the zero-order-hold compensation of control.md §7 (3) is on (it acts when
        `compute` is given `dt`, and in every simulation)."""
    @property
    def model(self) -> Params:
        """The controller's own model of the plant (its offset is zero for C_Z)."""
    @property
    def params(self) -> Params:
        """The plant parameters the controller was built for."""
    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...], Any]:
        """Pickling and `copy`: the constructor's arguments and the memory (see `__setstate__`)."""
    def __setstate__(self, state: Any) -> None:
        """Restores the memory and errors that `__reduce__` kept (each entry must be finite: else ValueError naming it)."""

@final
class OffsetController(Controller):
    """C_O, the offset controller of the paper (control.md §3), or its exact variant (§7).

    ``params`` the plant, ``trajectory`` the desired load trajectory (native or Python),
    ``gains`` (default :class:`Gains`), ``variant`` ``"paper"`` or ``"exact"``,
    ``hold_compensation`` (None: the variant's default), ``model`` the controller's own
    :class:`Params` (default ``params``), ``w2`` Step 1's W2: ``"previous"`` (default of the
    paper variant: the previous sample's W2c) or ``"estimate"`` (the feedback-free estimate of
    control.md §7 (2); the only choice of the exact variant).
    """

    def __new__(cls, params: Params, trajectory: _TrajectoryLike, gains: Optional[Gains] = None,
                variant: str = "paper", hold_compensation: Optional[bool] = None,
                model: Optional[Params] = None, w2: Optional[str] = None) -> "OffsetController": ...

@final
class ZeroOffsetController(Controller):
    """C_Z, the zero-offset controller (control.md §4): the same design with r = 0 inside.

    Arguments as :class:`OffsetController`; the plant keeps its true offset.
    """

    def __new__(cls, params: Params, trajectory: _TrajectoryLike, gains: Optional[Gains] = None,
                hold_compensation: bool = False,
                model: Optional[Params] = None, w2: str = "previous") -> "ZeroOffsetController": ...

@final
class LoadAttitudeController(Controller):
    """Tracks a load attitude q_d(t) (goal (b) of the paper): Steps 2-5 of C_O with the
    commanded cable direction q_c = q_d(t); no load-position loop (W1 = g e3).

    ``reference(t) -> (q_d, q_d_dot, q_d_ddot)``: a Python callable returning the desired
    unit cable direction and its first two derivatives (world frame; unit, 1/s, 1/s²);
    ``q_d`` must be unit and ``q_d_dot`` perpendicular to it to the states' tolerance 1e-6
    (a ``ValueError`` naming them and the time otherwise).
    ``gains`` and ``model`` as in :class:`OffsetController`.
    """

    def __new__(cls, params: Params, reference: Callable[[float], Tuple[ArrayLike, ArrayLike, ArrayLike]],
                gains: Optional[Gains] = None,
                model: Optional[Params] = None, hold_compensation: bool = False) -> "LoadAttitudeController": ...

@final
class QuadAttitudeController(Controller):
    """Tracks a quadrotor attitude R_d(t) with a given thrust (goal (a), Prop. 1), cancelling
    the cable's moment on the body.

    ``reference(t) -> (R_d, Omega_d, Omega_d_dot, thrust)``: a Python callable returning the
    desired attitude (3x3, body to world), its body angular velocity (rad/s) and
    acceleration (rad/s²), and the thrust to apply (N); ``R_d`` must be a rotation to the
    states' tolerance (``max|R_dᵀR_d − I| <= 1e-6``, ``det R_d > 0``; a ``ValueError`` naming
    it and the time otherwise). ``gains`` and ``model`` as in :class:`OffsetController`.
    """

    def __new__(cls, params: Params,
                reference: Callable[[float], Tuple[ArrayLike, ArrayLike, ArrayLike, float]],
                gains: Optional[Gains] = None,
                model: Optional[Params] = None, hold_compensation: bool = False) -> "QuadAttitudeController": ...

def derivative(params: Params, state: ArrayLike, thrust: Union[float, ArrayLike],
               moment: ArrayLike) -> _F64:
    """Time derivative of the taut state(s) (paper eq. 7-11, corrected): `(24,)` or `(N, 24)`.

    ``thrust`` N, ``moment`` N m (body frame).
    """

def step(params: Params, state: ArrayLike, thrust: Union[float, ArrayLike], moment: ArrayLike,
         dt: float) -> _F64:
    """One RK4 step of `dt` seconds with the inputs held, then projection onto the manifold.

    ``(24,)`` or ``(N, 24)``; batches run in parallel with the GIL released.
    """

def tension(params: Params, state: ArrayLike, thrust: Union[float, ArrayLike],
            moment: ArrayLike) -> Union[float, _F64]:
    """Cable tension T (N; positive pulls, negative means a real cable would go slack).

    A float for one state, ``(N,)`` for a batch.
    """

def energy(params: Params, state: ArrayLike) -> Union[float, _F64]:
    """Total mechanical energy, J (kinetic + potential, zero at z = 0)."""

def quad_position(params: Params, state: ArrayLike) -> _F64:
    """Quadrotor CoM position x_Q = x_L - L q - R r (eq. 1), m, world frame. (3,) or (N, 3)."""

def quad_velocity(params: Params, state: ArrayLike) -> _F64:
    """Quadrotor CoM velocity v_Q = v_L - L q_dot - R hat(Omega) r, m/s, world frame."""

def linear_momentum(params: Params, state: ArrayLike) -> _F64:
    """Total linear momentum m_Q v_Q + m_L v_L, kg m/s, world frame."""

def angular_momentum(params: Params, state: ArrayLike, point: Optional[_Vec3] = None) -> _F64:
    """Total angular momentum about the world point `point` (m, default the origin), kg m²/s, world frame."""

def hover_state(params: Params, x_load: Optional[_Vec3] = None, yaw: float = 0.0) -> _F64:
    """The load hanging still below the suspension point, quadrotor level with `yaw` (rad).

    ``x_load`` the load position, m, world (default the origin). Returns a (24,) state.
    """

def paper_initial_state() -> _F64:
    """The initial state of the paper experiments (control.md §5): x_L = (-1, -1, 1) m, at
    rest, cable horizontal q = (-1, 0, 0), R = R_x(30°), Omega = 0."""

def check_state(state: ArrayLike, tol: float = 1e-9, project: bool = False) -> _F64:
    """Checks a packed state: finite and on the manifold to `tol`; or, with `project`, pulls it
    onto the manifold (normalise q, remove omega's part along q, nearest rotation)."""

def simulate(params: Params, controller: _ControllerLike, duration: float, dt: float,
             initial_state: ArrayLike, record_every: int = 1,
             envelope: float = 1e4, cable: str = "taut", initial_mode: str = "taut",
             restitution: float = 0.0,
             thrust_limits: Optional[Tuple[float, float]] = None,
             diagnostics: bool = False,
             rotors: Optional[Rotors] = None, wind: Optional[Wind] = None,
             drag: Optional[Drag] = None,
             sensing: Optional[Sensing] = None,
             disturbance: Optional[Disturbance] = None) -> Tuple[Dict[str, Any], Optional[Tuple[str, str, float, int]]]:
    """Runs the closed loop. Returns `(record_dict, failure)` where `failure` is `None` or
    `(kind, message, time, step)`, kind "diverged" or "interrupted" (Ctrl-C); the Python
    wrapper turns it into `DivergenceError` / `SimulationInterrupted` with the partial record.

    ``duration`` and ``dt`` in s; the run stops when ``|x_L|`` exceeds ``envelope`` (m)
    (a start beyond it is refused).
    Use :func:`offsetquad.simulate`, which returns a ``SimResult``.
    """

def simulate_many(params: Union[Params, Sequence[Params]],
                  controllers: Union[Controller, Sequence[Controller]],
                  initial_states: ArrayLike, duration: float, dt: float, record_every: int = 1,
                  envelope: float = 1e4, threads: Optional[int] = None, cable: str = "taut",
                  restitution: float = 0.0, rotors: Optional[Rotors] = None,
                  wind: Optional[Wind] = None, drag: Optional[Drag] = None,
                  sensing: Optional[Sensing] = None,
                  disturbance: Optional[Disturbance] = None,
                  diagnostics: bool = False) -> Dict[str, Any]:
    """Runs N closed loops in parallel in Rust (GIL released). Returns a dict of stacked arrays
    (leading axis N; runs that diverged are padded with NaN after their last sample) plus
    `diverged (N,)`, `diverged_time (N,)` (NaN where not diverged) and `messages`; with
    ``diagnostics=True`` a dict ``diagnostics`` of ``(N, M, ...)`` arrays (else None).

    ``params`` and ``controllers`` (native ones) are one shared by all or a list of N;
    ``initial_states`` is ``(N, 24)``; ``duration`` and ``dt`` in s; ``threads=None`` uses
    every core. A start off the manifold or outside ``|x_L| <= envelope`` is refused
    (``ValueError`` naming ``initial_states[i]``). Use :func:`offsetquad.simulate_many`,
    which returns a ``ManyResult``.
    """

def step_inplace(params: Union[Params, Sequence[Params]], states: NDArray[np.float64],
                 thrust: Union[float, ArrayLike], moment: ArrayLike, dt: float,
                 threads: Optional[int] = None, scratch: Optional[NDArray[np.float64]] = None) -> None:
    """Steps a batch in place: `states` (N, 24) C-contiguous float64 is overwritten with one
    RK4 step of `dt` (s). `params` is one Params or a list of N; runs on `threads` threads
    (None: every core) with the GIL released. Used by `offsetquad.Batch`, which passes its
    own `scratch` rows (same shape) so that no step allocates. Ctrl-C raises
    KeyboardInterrupt with `states` unchanged.

    ``thrust`` N, scalar or ``(N,)``; ``moment`` N m (body frame), ``(3,)`` or ``(N, 3)``.
    """

def rows_copy(rows: NDArray[np.float64], of: Any = None) -> NDArray[Any]:
    """A copy of a batch's float64 ``rows`` (N, 24: states in the flat layout, SI units), taken under the same borrow as a step of
    them: while another Python thread steps them it raises ValueError ("the Batch is in use by
    another call") instead of copying rows half stepped. Used by ``Batch``'s copies. With
    ``of`` (anything that may alias ``rows``' memory where the borrows do not see it: the
    Batch's read-only ``states``, a view of it, a list of its row views), the copy is of
    ``of``, made under the same borrow of ``rows``: a float64 array of 2 dimensions is copied
    C-ordered, anything else by ``numpy.array(of)`` (any dtype; the caller checks it). Used by
    ``Batch.set_states``."""

def set_rows(rows: NDArray[np.float64], new: NDArray[np.float64]) -> None:
    """``rows[...] = new`` for a batch's float64 rows (N, 24) and a float64 ``new`` of that
    shape, under the same borrow as a step of them: while another Python thread steps them it
    raises ValueError ("the Batch is in use by another call") and writes nothing. Used by
    ``Batch.set_states``."""

def as_real(name: str, x: float) -> float:
    """The conversion layer's check of a real number, for the Python layer: ``x`` as a float.
    ``TypeError`` naming ``name`` for bool (also ``np.bool_``), complex, str, None and arrays
    with dimensions; ``ValueError`` for an int too large for a float64."""

def as_int(name: str, x: int, lo: int = -9223372036854775808, hi: int = 9223372036854775807) -> int:
    """The conversion layer's check of an integer in ``[lo, hi]`` (default the int64 range),
    for the Python layer. ``TypeError`` naming ``name`` for anything but an int or a NumPy
    integer (bool and float refused); ``ValueError`` when out of the range."""


# ---------------------------------------------------------------- slack cable and hybrid model

def slack_derivative(params: Params, xs: ArrayLike, thrust: Union[float, ArrayLike], moment: ArrayLike) -> _F64:
    """Time derivative of slack state(s) (eq. 12-14): the load falls freely, the quadrotor
    flies with the thrust (N, along b3) and the moment (N m, body). Slack layout
    ``x_L v_L x_Q v_Q R(row-major) Omega``; ``(24,)`` or ``(N, 24)``."""

def step_slack(params: Params, xs: ArrayLike, thrust: Union[float, ArrayLike], moment: ArrayLike,
               dt: Union[float, ArrayLike]) -> _F64:
    """One RK4 step of ``dt`` s of slack flight with the input held, then R re-orthonormalised."""

def to_slack(params: Params, state: ArrayLike) -> _F64:
    """Taut layout -> slack layout (exact): x_Q = x_L - L q - R r, v_Q = v_L - L q_dot - R hat(Omega) r."""

def to_taut(params: Params, xs: ArrayLike) -> _F64:
    """Slack layout -> taut layout: q = (x_L - x_S)/|x_L - x_S| and omega = q x (v_L - v_S)/L
    (the radial relative speed and the gap L - |x_L - x_S| are dropped). Raises ValueError
    when the load is at S."""

def impact(params: Params, xs: ArrayLike, restitution: float = 0.0) -> Tuple[_F64, Union[float, _F64]]:
    """The slack -> taut impact map (equations.md §3): returns ``(xs_after, impulse)``, the
    impulse P (N s) along the cable, ``-P q`` on the load and ``+P q`` at S; restitution
    e in [0, 1] (default 0, inelastic). ``(N, 24)`` gives ``(N, 24)`` and ``(N,)``."""

def slack_energy(params: Params, xs: ArrayLike) -> Union[float, _F64]:
    """Total mechanical energy (J) of slack state(s), the same expression as ``energy``."""

def hybrid_step(params: Params, state: ArrayLike, mode: str, thrust: float, moment: ArrayLike, dt: float,
                t: float = 0.0, restitution: float = 0.0, event_tol: float = 1e-9,
                tension_tol: float = 1e-9, contact_speed: float = 1e-3,
                max_events_per_step: int = 64) -> Tuple[_F64, str, List[Tuple[float, str, float]]]:
    """One hybrid step of ``dt`` s from time ``t`` with the input held (equations.md §3):
    located taut <-> slack switches, the impact map, the Zeno rule. ``state`` is a ``(24,)``
    state in the layout of ``mode`` ("taut" or "slack"). Returns ``(state_new, mode_new,
    events)``, ``events`` a list of ``(time, kind, impulse)`` with kind "slack" or "taut".
    A step too long for its flight (a slack flight that would end beyond the cable with no
    impact located, or an impact located with the load moving inward) is taken in pieces,
    each kept when it agrees with its two halves to 1e-6 (down to ``dt / 1024``), before it
    is refused naming ``dt``."""


@final
class Fourier(Trajectory):
    """A periodic trajectory from its Fourier series (world frame, m; period in s):
    ``x = mean + sum_k cos[k-1] cos(k w t) + sin[k-1] sin(k w t)``, ``w = 2 pi / period``.
    Exact derivatives; works with ``variant="exact"``. See ``offsetquad.sampled_trajectory``."""

    def __new__(cls, period: float, mean: ArrayLike, cos: ArrayLike, sin: ArrayLike) -> Fourier: ...
    @property
    def harmonics(self) -> int:
        """Number of harmonics K."""


# --- issue 18.4: controller diagnostics ---------------------------------------------------

#: The fields of ``simulate(..., diagnostics=True)``'s ``record_dict["diagnostics"]``, in
#: order: e_x, e_v, e_q, e_qdot, e_R, e_Omega, q_c, R_c, W2c, u_par, u_perp (frames and
#: units: ``offsetquad.diagnostics.Diagnostics``).
DIAGNOSTIC_FIELDS: Tuple[str, ...]
# ---------------------------------------------------------------- waypoint trajectories (issue 17)

@final
class MinSnap(Trajectory):
    """The load trajectory through ``points`` (N, 3) (m, world) at ``times`` (N,) (s, strictly
    increasing) minimising the integral of |d^k x/dt^k|^2, k = ``order`` (4: minimum snap, the
    default; 4..7): piecewise degree 2k-1, continuous to the (2k-2)-th derivative at the
    interior waypoints (``order=None``: 4). ``rest=True``: derivatives 1..k-1 zero at both ends (the k-th is free);
    ``rest=False``: the natural ends (derivatives k..2k-2 zero; needs N >= k). Constant (the
    end points, at rest) before ``times[0]`` and from ``times[-1]`` on: C^(k-1) at the ends
    with ``rest=True`` (``order=7``: C^6, every derivative the flat maps use is continuous).
    Not periodic; with ``rest=True`` at rest outside [times[0], times[-1]] (its rest interval),
    so the exact variant accepts it; ``rest=False`` is refused there (the velocity jumps)."""

    def __new__(cls, points: ArrayLike, times: ArrayLike, rest: bool = True, order: Optional[int] = None) -> MinSnap: ...
    @staticmethod
    def through(points: ArrayLike, max_speed: float, max_acceleration: float, order: Optional[int] = None) -> MinSnap:
        """Time allocation: ``rest=True``, starting at t = 0; segment durations from a
        rest-to-rest trapezoidal profile at the limits (m/s, m/s^2), all times then scaled by
        one factor so that the speed and acceleration stay within the limits (a guaranteed
        upper bound, ``bound``) and the binding one is reached."""
    def bound(self, order: int) -> float:
        """An upper bound (m/s^k) of max |d^k x/dt^k| over [times[0], times[-1]], k = 1..2 order - 1
        (the Bernstein control points of each of 16 pieces per segment)."""
    @property
    def order(self) -> int:
        """The order k of the minimised derivative (4: snap; 7: C^6 rest ends)."""
    @property
    def duration(self) -> float:
        """times[-1] - times[0] (s)."""
    @property
    def times(self) -> _F64:
        """The waypoint times (N,), s."""
    @property
    def points(self) -> _F64:
        """The waypoints (N, 3), m, world."""
    @property
    def rest(self) -> bool:
        """Whether the ends are at rest (zero derivatives 1..order-1)."""
# ---------------------------------------------------------------- linearisation (issue 19)
# Wrapped by offsetquad.linear (which documents the tangent coordinates).

#: Names of the 16 tangent coordinates of a taut state (see offsetquad.linear).
TANGENT_NAMES: Tuple[str, ...]
#: Names of the 4 input coordinates: thrust (N), moment (N m, body).
INPUT_NAMES: Tuple[str, ...]

def linearize(params: Params, state: ArrayLike, thrust: float, moment: _Vec3) -> Tuple[_F64, _F64]:
    """`(A (16, 16), B (16, 4))` of the continuous dynamics at `(state, thrust, moment)`."""

def step_jacobian(params: Params, state: ArrayLike, thrust: float, moment: _Vec3, dt: float) -> Tuple[_F64, _F64, _F64]:
    """`(Phi (16, 16), Gamma (16, 4), end state (24,))` of one RK4 + projection step."""

def closed_loop_jacobian(params: Params, controller: Controller, t: float, state: ArrayLike,
                         dt: float) -> Tuple[_F64, List[str]]:
    """`(J (n, n), names)` of one closed-loop sample from the controller's current memory."""

def closed_loop_eigenvalues(params: Params, controller: Controller, dt: float) -> Dict[str, Any]:
    """The closed loop's fixed point at hover and its sample Jacobian's eigenvalues (a dict)."""

def floquet(params: Params, controller: Controller, dt: float) -> Dict[str, Any]:
    """The closed loop's periodic orbit and its Floquet multipliers (a dict)."""

# ---- issue 15: batched controllers and the vector environment's step -------------------

@final
class ControllerBatch:
    """`N` copies of a native controller, each with its own memory (starting from the initial
    one): `compute(t, states (N, 24), dt=None) -> (thrust (N,), moment (N, 3))` evaluates
    all of them in one call with the GIL released, on `threads` threads (None: every core),
    bit-identical to N separate controllers."""

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...], Any]:
        """Pickling and `copy`: the controller, `n`, `threads` and every system's memory (see `__setstate__`)."""
    def __setstate__(self, state: Any) -> None:
        """Restores the memories that `__reduce__` kept (one per system, each entry finite: else ValueError naming it; nothing changed)."""

    def __new__(cls, controller: Controller, n: int, threads: Optional[int] = None) -> ControllerBatch: ...
    def __len__(self) -> int: ...
    def __repr__(self) -> str: ...
    def compute(self, t: Union[float, ArrayLike], states: ArrayLike,
                dt: Optional[float] = None) -> Tuple[_F64, _F64]:
        """The inputs of every system: `(thrust (N,) N, moment (N, 3) N m body)`. `t` a number
        or (N,) (s); `dt` as in `Controller.compute`. All or nothing: on an error (naming
        `states[i]`) no memory has advanced."""
    def reset(self, rows: Optional[NDArray[np.bool_]] = None) -> None:
        """Restores the initial memory of every system, or of the rows where `rows` (bool (N,)) is True."""
    def memory(self, i: int) -> Dict[str, Any]:
        """The memory of system `i` (as `Controller.memory`)."""


@final
class EnvStepper:
    """The fixed part of the vector environment's step: plant, trajectory, control period `dt`
    (s) with `substeps` RK4 steps, the action map (`residual_scale` (4,) for the residual
    mode, else the direct mode with `moment_scale`), `f_hover` (N), `m_trim` (3,) N m and
    `max_thrust` (N)."""

    def __new__(cls, params: Params, trajectory: Trajectory, dt: float, substeps: int, f_hover: float,
                m_trim: ArrayLike, max_thrust: float, residual_scale: Optional[ArrayLike] = None,
                moment_scale: Optional[float] = None) -> EnvStepper: ...
    def step(self, batch: ControllerBatch, states: ArrayLike, t: ArrayLike, actions: ArrayLike,
             active: NDArray[np.bool_]) -> Tuple[_F64, _F64, _F64, NDArray[np.bool_], _F64, _F64, NDArray[np.bool_]]:
        """One step of every system with `active` (bool (N,)) True: returns `(states (N, 24),
        thrust (N,), moment (N, 3), failed (N,) bool, tension (N,), desired (N, 3, 3),
        refused (N,) bool)`, desired = x_L^d, v_L^d, a_L^d at the new time, refused where a
        system failed because its controller refused its (valid) state (`refusal` says why).
        `actions` (N, 4) in [−1, 1]."""
    def refusal(self, batch: ControllerBatch, i: int, state: ArrayLike, t: float) -> Optional[str]:
        """The message of the refusal of system `i`'s controller in `batch` at `(t, state)` (a
        system `step` flagged refused, with the state and time it was called with): its
        compute run again on a copy; None where it computes."""
# ---------------------------------------------------------------------------------------
# Vehicle effects (issue 16): rotors
# ---------------------------------------------------------------------------------------

@final
class Rotors:
    """Rotors: positions (m, body), spins (±1), per-rotor thrust limits (N), yaw coefficient
    (m) and first-order lag (s); the mixer between `(f, M)` and the rotor thrusts."""

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the constructor: the copy behaves the same."""

    def __new__(cls, positions: ArrayLike, spin: ArrayLike, thrust_max: float,
                thrust_min: Optional[float] = None, *, yaw_coeff: float,
                time_constant: Optional[float] = None) -> Rotors: ...
    @staticmethod
    def quad_x(arm_length: float, thrust_max: float, yaw_coeff: float,
               time_constant: Optional[float] = None) -> Rotors:
        """The X layout: four rotors at `arm_length` (m) on the diagonals (front-left, rear-left,
        rear-right, front-right; spins +1, -1, +1, -1), thrust in [0, thrust_max] N."""
    @property
    def count(self) -> int:
        """Number of rotors k."""
    @property
    def positions(self) -> _F64:
        """Rotor positions (k, 3), m, body frame."""
    @property
    def spin(self) -> _F64:
        """Reaction-torque signs (k,): +1 puts the rotor's drag torque about +b3."""
    @property
    def thrust_max(self) -> float:
        """Per-rotor upper thrust limit, N."""
    @property
    def thrust_min(self) -> float:
        """Per-rotor lower thrust limit, N."""
    @property
    def yaw_coeff(self) -> float:
        """Reaction torque per thrust, m."""
    @property
    def time_constant(self) -> float:
        """First-order lag time constant, s (0: none)."""
    @property
    def allocation_matrix(self) -> _F64:
        """The allocation matrix B (4, k): (f, M_x, M_y, M_z) = B @ thrusts."""
    @property
    def mixer(self) -> _F64:
        """The mixer B⁺ (k, 4): the unconstrained thrusts of (f, M_x, M_y, M_z)."""
    def mix(self, thrust: float, moment: ArrayLike) -> _F64:
        """The unconstrained rotor thrusts (k,) N for thrust (N) and moment (3,) N m body."""
    def allocate(self, thrust: float, moment: ArrayLike) -> Tuple[_F64, bool]:
        """`(thrusts (k,), saturated)`: the rotor thrusts within the limits by the priority
        collective thrust, then roll/pitch, then yaw."""
    def wrench(self, thrusts: ArrayLike) -> Tuple[float, _F64]:
        """`(thrust, moment)`: the body wrench (N; (3,) N m body) of rotor thrusts (k,) N."""
    def __eq__(self, value: object, /) -> bool: ...

def rotors_step(rotors: Rotors, rotor_thrust: Optional[ArrayLike], thrust: ArrayLike,
                moment: ArrayLike, dt: float) -> Tuple[_F64, _F64, _F64, List[bool]]:
    """One control sample of a batch's rotors: `(thrust (N,), moment (N, 3), rotor_thrust (N, k),
    saturated (N,))` from the actual rotor thrusts `rotor_thrust` (N, k; None: not started,
    each starts at its command), commands `thrust` (N,) and `moment` (N, 3), step `dt` (s)."""


# ---------------------------------------------------------------------------------------
# Vehicle effects (issue 16): wind and drag
# ---------------------------------------------------------------------------------------

@final
class Wind:
    """The air velocity as a function of time (m/s, world): constant, sinusoid or Dryden."""

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the factory that made it: the copy behaves the same."""

    @staticmethod
    def constant(v: ArrayLike) -> Wind:
        """A constant air velocity `v` (3,) m/s, world."""
    @staticmethod
    def sinusoid(mean: Union[float, ArrayLike], amplitude: Union[float, ArrayLike],
                 frequency: Union[float, ArrayLike], phase: Optional[Union[float, ArrayLike]] = None) -> Wind:
        """`mean + amplitude * sin(2 pi frequency t + phase)` per world axis (m/s, Hz, rad)."""
    @staticmethod
    def dryden(mean: ArrayLike, intensity: Union[float, ArrayLike], length_scale: Union[float, ArrayLike],
               seed: Optional[int] = None) -> Wind:
        """The mean wind (3,) m/s plus Dryden turbulence of `intensity` (sigma_u, v, w) m/s and
        `length_scale` (L_u, v, w) m (each a number or 3), from the random stream `seed`
        (None: stream 0, so that a run is reproducible; every seed gives its own stream)."""
    def sample(self, dt: float, n: int) -> _F64:
        """The air velocities (n, 3) m/s at t = 0, dt, ..., (n-1) dt: what a run with step `dt`
        holds over its steps."""
    def psd(self, axis: int, omega: float) -> float:
        """Dryden only: the one-sided PSD of gust axis `axis` (0 u, 1 v, 2 w) at `omega` rad/s,
        (m/s)^2 / (rad/s) (MIL-F-8785C); `omega` must be finite."""
    @property
    def mean(self) -> _F64:
        """The mean air velocity (3,) m/s, world."""
    @property
    def intensity(self) -> Optional[_F64]:
        """Dryden only: the turbulence intensities (sigma_u, v, w) (3,) m/s (None otherwise)."""
    @property
    def seed(self) -> Optional[int]:
        """Dryden only: the seed of the gust stream (None otherwise)."""
    def replace(self, mean: Optional[ArrayLike] = None, intensity: Optional[Union[float, ArrayLike]] = None,
                seed: Optional[int] = None) -> Wind:
        """The same wind with `mean` (3,) m/s, and for Dryden `intensity` (a number or 3) m/s
        and `seed`, replaced where given."""
    @property
    def axes(self) -> Optional[_F64]:
        """Dryden only: the gust axes e_u, e_v, e_w as the columns of a (3, 3) array (world)."""
    def __eq__(self, value: object, /) -> bool: ...

@final
class Drag:
    """Drag: linear (N s/m) and quadratic (N s^2/m^2) on the quadrotor per body axis, the load's
    C_d A (m^2), the air density (kg/m^3)."""

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the constructor: the copy behaves the same."""

    def __new__(cls, quad_linear: Optional[Union[float, ArrayLike]] = None,
                quad_quadratic: Optional[Union[float, ArrayLike]] = None,
                load_cd_area: Optional[float] = None, air_density: Optional[float] = None) -> Drag: ...
    def forces(self, p: Params, state: ArrayLike, wind: ArrayLike) -> Tuple[_F64, _F64]:
        """`(force_quad (3,) N world, force_load (3,) N world)` at the taut state `state` in the
        air velocity `wind` (3,) m/s."""
    def __eq__(self, value: object, /) -> bool: ...


# ---------------------------------------------------------------------------------------
# Vehicle effects (issue 16): sensing
# ---------------------------------------------------------------------------------------

@final
class Sensing:
    """Sensing: the controller sees a noisy (standard deviations `noise` by state part), delayed
    (`delay` s), possibly slower-sampled (`rate` Hz) state; noise stream `seed`."""

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the constructor: the copy behaves the same."""

    def __new__(cls, noise: Optional[Dict[str, float]] = None, delay: Optional[float] = None,
                rate: Optional[float] = None, seed: Optional[int] = None) -> Sensing: ...
    @property
    def noise(self) -> Dict[str, float]:
        """The noise standard deviations by state part."""
    @property
    def delay(self) -> float:
        """Delay, s."""
    @property
    def rate(self) -> Optional[float]:
        """Measurement rate, Hz (None: every step)."""
    @property
    def seed(self) -> int:
        """Seed of the noise stream."""
    def measure(self, state: ArrayLike, n: int) -> _F64:
        """`n` noisy measurements (n, 24) of the taut `state` (no delay; for checking the noise)."""
    def __eq__(self, value: object, /) -> bool: ...


# ---------------------------------------------------------------------------------------
# Vehicle effects (issue 16): disturbances
# ---------------------------------------------------------------------------------------

@final
class Disturbance:
    """External forces as functions of time: a sum of terms (constant, sinusoid, pulse), each a
    force on the quadrotor (N, world), a moment on it (N m, body) and a force on the load (N,
    world); `a + b` adds two."""

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        """Pickling and `copy` go through the factories of its terms (their sum): the copy behaves the same."""

    @staticmethod
    def constant(force_quad: Optional[ArrayLike] = None, moment: Optional[ArrayLike] = None,
                 force_load: Optional[ArrayLike] = None) -> Disturbance:
        """Constant forces and moment."""
    @staticmethod
    def sinusoid(frequency: float, force_quad: Optional[ArrayLike] = None, moment: Optional[ArrayLike] = None,
                 force_load: Optional[ArrayLike] = None, phase: Optional[float] = None) -> Disturbance:
        """The given amplitudes times sin(2 pi frequency t + phase): Hz, rad."""
    @staticmethod
    def pulse(start: float, duration: float, force_quad: Optional[ArrayLike] = None,
              moment: Optional[ArrayLike] = None, force_load: Optional[ArrayLike] = None) -> Disturbance:
        """The given values on start <= t < start + duration (s), zero elsewhere."""
    @staticmethod
    def callback(fn: Callable[[float, _F64], Tuple[ArrayLike, ArrayLike, ArrayLike]]) -> Disturbance:
        """`fn(t, state) -> (force_quad (3,) N world, moment (3,) N m body, force_load (3,) N
        world)`, called at each sample with the true state (24,) (slack layout while slack) and
        held over the step; `simulate` only (it calls Python at every step)."""
    @property
    def has_callback(self) -> bool:
        """True for a `Disturbance.callback` (or a sum holding one)."""
    def at(self, t: float) -> Tuple[_F64, _F64, _F64]:
        """`(force_quad, moment, force_load)` at `t` (s), each (3,) (native terms only)."""
    def __add__(self, value: Disturbance, /) -> Disturbance: ...
    def __radd__(self, value: Disturbance, /) -> Disturbance: ...
    def __eq__(self, value: object, /) -> bool: ...


# ---------------------------------------------------------------------------------------
# Vehicle effects (issue 16): the plant step with drag, wind and external forces
# ---------------------------------------------------------------------------------------

def step_external(params: Union[Params, Sequence[Params]], states: ArrayLike, thrust: ArrayLike, moment: ArrayLike,
                  dt: float, drag: Optional[Drag] = None, wind: Optional[ArrayLike] = None,
                  external: Optional[ArrayLike] = None) -> _F64:
    """One taut RK4 step of `dt` (s) with drag (`drag`, an offsetquad.Drag, or None) in the held
    air velocity `wind` ((3,) or (N, 3) m/s, world; None: still air) and the held external
    forces `external` ((9,) or (N, 9): force on the quadrotor N world, moment N m body, force
    on the load N world; None: none), then projection: the plant step of `simulate` with
    those options. `states` (24,) or (N, 24); `params` one Params or a list of N; `thrust` a
    scalar or (N,), `moment` (3,) or (N, 3), as in `step`."""

@final
class ExternalBatch:
    """The wind (each system its own Dryden stream, seed + i), drag and disturbance of `n`
    systems stepped together, for `offsetquad.Batch`; `time` is the sum of the steps taken."""

    def __new__(cls, n: int, wind: Optional[Wind] = None, drag: Optional[Drag] = None,
                disturbance: Optional[Disturbance] = None) -> ExternalBatch: ...
    def step(self, params: Union[Params, Sequence[Params]], states: NDArray[np.float64], thrust: ArrayLike,
             moment: ArrayLike, dt: float) -> None:
        """Steps `states` (N, 24) C-contiguous float64 in place by `dt` (s) with the held
        `thrust` (N,) and `moment` (N, 3); all or nothing."""
    @property
    def time(self) -> float:
        """The time of the steps taken, s."""
    def __copy__(self) -> ExternalBatch:
        """An independent copy: the wind streams where they are, the same time."""
    def __deepcopy__(self, memo: Any) -> ExternalBatch:
        """The same as `__copy__` (nothing in it is shared)."""
