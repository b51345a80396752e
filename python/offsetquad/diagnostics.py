"""The controller's internals per recorded sample: ``simulate(..., diagnostics=True)``
returns them in :attr:`SimResult.diagnostics` and ``simulate_many(..., diagnostics=True)``
in :attr:`ManyResult.diagnostics` (:class:`Diagnostics`, with a leading axis N there)."""

from __future__ import annotations

from typing import Any, Dict, Iterator, Mapping

import numpy as np

from . import _core

__all__ = ["Diagnostics", "DIAGNOSTIC_FIELDS", "DIAGNOSTIC_SHAPES"]

#: The recorded quantities, in order (``offsetquad::diagnostics::DIAGNOSTIC_FIELDS``, read
#: from the core: one source).
DIAGNOSTIC_FIELDS = tuple(_core.DIAGNOSTIC_FIELDS)
#: Trailing shape of each field (the leading axis is the number of samples).
DIAGNOSTIC_SHAPES = {k: ((3, 3) if k == "R_c" else (3,)) for k in DIAGNOSTIC_FIELDS}


class Diagnostics(Mapping):
    """What the controller computed at each recorded sample, for the input held from it.

    One row per sample of :attr:`SimResult.t`; the input recorded there
    (``thrust``, ``moment``) is exactly the one these values produced (hold compensation: the
    law is evaluated at ``t + dt/2`` on the model's prediction of the state, and so are they;
    thrust limits clamp the applied thrust afterwards). Quantities a controller does not
    compute are NaN (``e_x``/``e_v`` of the attitude-only goals, everything of a Python
    controller). The errors are the paper's (eq. 19-22, control.md §2), measured against
    the *commanded* ``q_c`` and ``R_c``:

    ====================  ==========  ======  =====================================================
    field                 shape       frame   meaning, unit
    ====================  ==========  ======  =====================================================
    ``e_x``               (N, 3)      world   ``x_L - x_L^d``, m (eq. 22)
    ``e_v``               (N, 3)      world   ``v_L - v_L^d``, m/s (eq. 22)
    ``e_q``               (N, 3)      world   ``hat(q)^2 q_c`` (eq. 21), dimensionless
    ``e_qdot``            (N, 3)      world   ``q_dot - (q_c x q_d_dot) x q`` (eq. 21), 1/s
    ``e_R``               (N, 3)      body    ``vee(R_c^T R - R^T R_c)/2`` (eq. 20), dimensionless
    ``e_Omega``           (N, 3)      body    ``Omega - R^T R_c Omega_c`` (eq. 20), rad/s
    ``q_c``               (N, 3)      world   commanded cable direction ``-N/|N|`` (Step 2), unit
    ``R_c``               (N, 3, 3)   -       commanded attitude (Step 4), body to world
    ``W2c``               (N, 3)      body    commanded angular acceleration (Step 4), rad/s^2
    ``u_par``             (N, 3)      world   ``u_par`` of Step 2 (eq. 25), 1/s^2
    ``u_perp``            (N, 3)      world   ``u_perp`` of Step 3 (eq. 26), 1/s^2
    ====================  ==========  ======  =====================================================

    Fields are attributes (``diag.e_x``) and keys (``diag["e_x"]``, ``dict(diag)``).
    """

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, Any]) -> None:
        missing = [k for k in DIAGNOSTIC_FIELDS if k not in data]
        if missing:
            raise ValueError(f"diagnostics need every field of {DIAGNOSTIC_FIELDS}; missing {missing}")
        extra = sorted(set(data) - set(DIAGNOSTIC_FIELDS))
        if extra:
            raise ValueError(f"unknown diagnostics fields {extra}; expected {DIAGNOSTIC_FIELDS}")
        arrays = {k: np.asarray(data[k]) for k in DIAGNOSTIC_FIELDS}
        # The leading axes: (n,) for one run, (N, n) for simulate_many's systems.
        lead = arrays["e_x"].shape[:-1] if arrays["e_x"].ndim in (2, 3) else (-1,)
        for k, a in arrays.items():
            if a.dtype.kind != "f" or a.shape != lead + DIAGNOSTIC_SHAPES[k]:
                raise ValueError(f"diagnostics {k} must be floats of shape {lead + DIAGNOSTIC_SHAPES[k]}, "
                                 f"got dtype {a.dtype} shape {a.shape}")
        object.__setattr__(self, "_data", arrays)

    def __getitem__(self, key: str) -> np.ndarray:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(DIAGNOSTIC_FIELDS)

    def __len__(self) -> int:
        return len(DIAGNOSTIC_FIELDS)

    def __getattr__(self, key: str) -> np.ndarray:
        if key.startswith("_"):
            raise AttributeError(key)
        try:
            return self._data[key]
        except KeyError:
            raise AttributeError(f"Diagnostics has no field {key!r}; fields: {', '.join(DIAGNOSTIC_FIELDS)}") from None

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError("Diagnostics is read-only")

    def __reduce__(self) -> Any:
        return (Diagnostics, (self._data,))

    @property
    def samples(self) -> int:
        """Number of recorded samples (per system for :func:`offsetquad.simulate_many`)."""
        return int(self._data["e_x"].shape[-2])

    def to_dict(self) -> Dict[str, np.ndarray]:
        """The fields as a plain dict of arrays."""
        return dict(self._data)

    def __repr__(self) -> str:
        return f"Diagnostics({self.samples} samples: {', '.join(DIAGNOSTIC_FIELDS)})"
