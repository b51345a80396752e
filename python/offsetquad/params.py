"""Physical parameters (:class:`Params`), validated in Rust, with file loading on top."""

from __future__ import annotations

import os
import sys
from typing import Any, Mapping, Union

from . import _core

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python < 3.11 only
    import tomli as tomllib

__all__ = ["Params", "PARAM_KEYS", "OFFSETS"]

#: The keys of :class:`Params` (its keywords, ``to_dict`` keys, scenario ``[params]`` keys),
#: as the Rust core lists them.
PARAM_KEYS = tuple(_core.PARAMS_KEYS)
#: The paper's two offsets, m, body frame: r1 of Table II (the default of ``Params.paper()``)
#: and r2 of Remark 7.
OFFSETS = {"r1": tuple(float(x) for x in _core.Params.paper().offset), "r2": (0.0, 0.0, -0.05)}


class Params(_core.Params):
    """Physical parameters of the quadrotor, cable and load. SI units; immutable.

    Parameters
    ----------
    quad_mass : float
        Quadrotor mass m_Q, kg (> 0). Default 0.5 (Table II).
    load_mass : float
        Load mass m_L, kg (> 0). Default 0.087.
    inertia : sequence
        Quadrotor inertia J about its CoM in the body frame, kg m²: three principal moments
        or a full 3x3 symmetric positive-definite matrix. Default diag(2.32, 2.32, 0.4)e-3.
    cable_length : float
        Cable length L, m (> 0). Default 1.
    offset : sequence of 3 floats
        Offset r from the quadrotor CoM to the suspension point, body frame, m. Zero is the
        plain slung-load model. Default (0.05, 0.05, -0.05).
    gravity : float
        g, m/s² (> 0); gravity is -g e3 (z up). Default 9.81.

    Every bad value raises ``ValueError`` naming the field, e.g.
    ``cable_length must be finite and > 0, got -1``.
    """

    __slots__ = ()

    @classmethod
    def from_toml(cls, path: Union[str, "os.PathLike[str]"], table: str = "params") -> "Params":
        """Reads parameters from a TOML file: the ``[params]`` table if present, else the
        top level. Unknown keys are refused with the key and the file named."""
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        section: Mapping[str, Any] = data.get(table, data) if isinstance(data, dict) else data
        try:
            return cls.from_dict(dict(section))
        except (ValueError, TypeError) as exc:
            raise type(exc)(f"{os.fspath(path)} [{table}]: {exc}") from None
