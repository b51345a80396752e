"""One run's canonical scenario: the base with the axis values applied, checked by
:class:`~offsetquad.scenario.Scenario`, and its stable id."""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Dict, Optional, Tuple

import numpy as np

from ..params import Params
from ..scenario import Scenario
from .common import floats

if TYPE_CHECKING:
    from .spec import Axis

#: The paper's initial state (control.md §5) as a ``type = "state"`` table: what a
#: ``type = "paper"`` state becomes when an axis sweeps one of its parts.
PAPER_STATE = {"type": "state", "x_load": [-1.0, -1.0, 1.0], "v_load": [0.0, 0.0, 0.0],
                "q": [-1.0, 0.0, 0.0], "omega": [0.0, 0.0, 0.0],
                "euler_deg": [30.0, 0.0, 0.0], "Omega": [0.0, 0.0, 0.0]}


def _apply(target: Dict[str, Any], key: str, idx: Optional[int], op: str, v: Any, start: Any) -> None:
    cur = start
    if idx is not None:
        if not isinstance(cur, list) or idx >= len(cur):
            raise IndexError(f"{key}[{idx}]: {key} is {cur!r}")
        cur = cur[idx]
    if op == "set":
        new = copy.deepcopy(v)
    else:
        arr = np.asarray(cur, dtype=float)
        new = {"relative": arr * (1.0 + v), "factor": arr * v, "add": arr + v}[op]
        new = new.tolist() if arr.ndim else float(new)
    if idx is None:
        target[key] = new
    else:
        target[key] = list(start)
        target[key][idx] = new


def resolve(base: Mapping[str, Any], assigned: Sequence[Tuple[Axis, Any]]) -> Dict[str, Any]:
    """The canonical scenario of one run (checked by :class:`Scenario`): plain JSON data,
    floats where numbers, the full controller model."""
    if any(k[0][0] == "initial_state" for a, _ in assigned for k in a.keys) and \
            base["initial_state"]["type"] == "paper":
        base = {**base, "initial_state": {**PAPER_STATE, "mode": base["initial_state"]["mode"]}}
    d = copy.deepcopy(dict(base))
    later = []
    for axis, v in assigned:
        for path, idx in axis.keys:
            if path[:2] == ("controller", "model"):
                later.append((path[2], idx, axis.op, v))
            elif len(path) == 1:
                _apply(d, path[0], idx, axis.op, v, d[path[0]])
            else:
                table = d[path[0]]
                if path[1] not in table and axis.op != "set":
                    raise KeyError(f"{'.'.join(path)} is not in the base scenario; op "
                                   f"{axis.op!r} needs a value to start from")
                _apply(table, path[1], idx, axis.op, v, table.get(path[1]))
    if d["controller"].get("type") in ("zero_offset", "C_Z"):
        d["controller"].pop("variant", None)   # C_Z has one design (a swept type may land here)
    model = dict(d["controller"].get("model", {}))
    for fld, idx, op, v in later:      # the belief starts from this run's plant
        _apply(model, fld, idx, op, v, model.get(fld, d["params"][fld]))
    d["controller"]["model"] = floats(Params.from_dict({**d["params"], **model}).to_dict())
    s = d["initial_state"]
    if s["type"] == "state" and s.get("mode", "taut") == "taut" and "q" in s and \
            any(p[0] == ("initial_state", k) for a, _ in assigned for p in a.keys for k in ("q", "omega")):
        q = np.asarray(s["q"], float)
        q = q / np.linalg.norm(q)
        w = np.asarray(s["omega"], float)
        s["q"], s["omega"] = q.tolist(), (w - w.dot(q) * q).tolist()
    canon = Scenario.from_dict(d).to_dict()
    canon.pop("name", None)
    canon.pop("description", None)
    return _floats_deep(canon)


def _floats_deep(d: Any) -> Any:
    if isinstance(d, Mapping):
        return {k: (v if k == "record_every" else _floats_deep(v)) for k, v in d.items()}
    return floats(d)


def run_id(canonical: Mapping[str, Any]) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of a run's scenario."""
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


