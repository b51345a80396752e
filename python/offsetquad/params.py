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
    # The class is documented once, by the core (its Rust doc comment, the stub's
    # docstring); this subclass only adds file loading.
    __doc__ = _core.Params.__doc__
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
