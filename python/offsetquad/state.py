"""Packing and unpacking the 24-entry state.

Taut layout: ``x_L(3) v_L(3) q(3) omega(3) R(9, row-major) Omega(3)``; slack layout:
``x_L(3) v_L(3) x_Q(3) v_Q(3) R(9, row-major) Omega(3)``. World frame, except ``Omega``
(body); ``R`` maps body to world; SI units.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Tuple

import numpy as np

from . import _core

__all__ = ["state", "unpack", "StateParts", "STATE_TOL", "real_array", "check_finite_entries", "as_bool", "as_choice"]

#: Tolerance of :func:`state`: ``| |q| - 1 |``, ``|omega . q|`` and ``max|R^T R - I|``.
STATE_TOL: float = _core.STATE_TOL


class StateParts(NamedTuple):
    """The named fields of a taut state (arrays of shape (3,)/(3, 3), or (N, 3)/(N, 3, 3))."""

    x_load: np.ndarray
    """Load position x_L, m, world."""
    v_load: np.ndarray
    """Load velocity v_L, m/s, world."""
    q: np.ndarray
    """Unit cable direction from the suspension point to the load, world."""
    omega: np.ndarray
    """Cable angular velocity (q_dot = omega x q), rad/s, world."""
    R: np.ndarray
    """Quadrotor attitude, body to world."""
    Omega: np.ndarray
    """Quadrotor angular velocity, rad/s, body."""


def real_array(name: str, x: object, **kwargs) -> np.ndarray:
    """``x`` as a float64 array; bool, complex, string and object dtypes are refused with a
    ``TypeError`` naming ``name`` (a cast would drop an imaginary part or parse strings); a
    conversion that does not fit in memory is a ``MemoryError`` naming ``name``."""
    try:
        raw = np.asarray(x)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of real numbers, got {x!r}") from None
    if raw.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be an array of real numbers (float or int dtype), "
                        f"got dtype {raw.dtype}")
    if raw.size * 8 > _core.MAX_BUFFER_BYTES:
        raise MemoryError(f"{name} needs {raw.size * 8} bytes as float64 (over the limit of "
                          f"{_core.MAX_BUFFER_BYTES} bytes (4 GiB) for one buffer)")
    try:
        return np.array(raw, dtype=float, **kwargs)
    except MemoryError as exc:
        raise MemoryError(f"{name}: {exc}") from None
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{name} must be an array of real numbers, got {x!r}") from None


def check_finite_entries(name: str, a: np.ndarray, rows: bool = False) -> None:
    """ValueError naming the first non-finite entry of ``a`` (``name[i, j] must be finite,
    got nan``), or with ``rows`` the first row of a 2-D ``a`` that holds one, with its values
    (``name[i] must be finite, got [...]``)."""
    bad = np.argwhere(~np.isfinite(a))
    if not len(bad):
        return
    i = tuple(int(k) for k in bad[0])
    if rows:
        where, value = f"{name}[{i[0]}]", (a[i[0]].tolist() if a.ndim == 2 else a[i[0]])
    else:
        where, value = f"{name}[{', '.join(map(str, i))}]", a[i]
    raise ValueError(f"{where} must be finite, got {value}")


def as_choice(name: str, value: Any, choices: Tuple[str, ...], extra: str = "") -> str:
    """``value`` if it is one of ``choices``: TypeError when not a str, ValueError otherwise."""
    quoted = [repr(c) for c in choices]
    if extra:
        quoted.append(extra)
    options = quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a str ({options}), got {type(value).__name__} {value!r}")
    if value not in choices:
        raise ValueError(f"{name} must be {options}, got {value!r}")
    return value


def as_bool(name: str, value: Any) -> bool:
    """``value`` as a bool; only ``bool`` and ``np.bool_`` are accepted (TypeError otherwise:
    a truthy string such as ``"no"`` must not switch an option on)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {type(value).__name__} {value!r}")
    return bool(value)


def shape_error(name: str, expected: str, shape: Tuple[int, ...]) -> ValueError:
    """The error for ``name`` given with ``shape`` where ``expected`` (text, e.g. "(24,)")
    was wanted; an empty input is said to be one (as the core says it)."""
    empty = ", not an empty list or array" if 0 in shape else ""
    return ValueError(f"{name} must have shape {expected}{empty}, got shape {shape}")


def _vec(name: str, x: object, shape: tuple) -> np.ndarray:
    try:
        a = real_array(name, x)
    except TypeError:
        raise TypeError(f"{name} must be an array of real numbers of shape {shape}, got {x!r}") from None
    if a.shape != shape:
        raise shape_error(name, str(shape), a.shape)
    return a


def state(x_load, v_load, q, omega, R, Omega, project: bool = False) -> np.ndarray:
    """Packs a taut state into the flat ``(24,)`` layout and checks it.

    Checks (tolerance ``STATE_TOL`` = 1e-9): every entry finite, ``|q| = 1``,
    ``omega . q = 0``, ``R`` in SO(3). With ``project=True`` the state is pulled onto the
    manifold instead (q normalised, omega's part along q removed, R replaced by the nearest
    rotation) and only a zero q or a singular R is refused.
    """
    parts = [
        _vec("x_load", x_load, (3,)), _vec("v_load", v_load, (3,)), _vec("q", q, (3,)),
        _vec("omega", omega, (3,)), _vec("R", R, (3, 3)).reshape(9), _vec("Omega", Omega, (3,)),
    ]
    return _core.check_state(np.concatenate(parts), STATE_TOL, project)


def unpack(s) -> StateParts:
    """Splits a ``(24,)`` or ``(N, 24)`` state into named fields (views, not copies, of a
    float64 array). Bool, complex, string and object arrays are refused (``TypeError``):
    ``None`` would become NaN and a complex entry would lose its imaginary part."""
    a = np.asarray(s) if isinstance(s, np.ndarray) and s.dtype == np.float64 else real_array("state", s)
    if a.shape[-1:] != (24,) or a.ndim not in (1, 2):
        raise shape_error("state", "(24,) or (N, 24)", a.shape)
    lead = a.shape[:-1]
    return StateParts(
        a[..., 0:3], a[..., 3:6], a[..., 6:9], a[..., 9:12],
        a[..., 12:21].reshape(lead + (3, 3)), a[..., 21:24],
    )
