"""Results on disk: :func:`save_result` and :func:`load_result` keep a result, its
parameters and its scenario in one ``.npz``."""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any, Dict, Optional, Tuple

import numpy as np

from .. import _core
from ..diagnostics import DIAGNOSTIC_FIELDS, Diagnostics
from ..errors import WARNING_CATEGORIES, RunWarning
from ..files import atomic_write
from ..params import Params
from ..sim import RESULT_ARRAYS, Event, SimResult
from .scenario import PathLike, Scenario

#: Prefix of the diagnostics' entries in a result file.
_DIAG = "diag_"
#: The widths above 1 of the core's record fields (``crate::stack::RECORD_FIELDS``; the
#: binding exports their names only, ``_core.RECORD_FIELDS``).
_WIDTHS = {"states": _core.STATE_DIM, "moment": 3, "desired": 3}
#: Trailing shape of each result array (the leading axis is the number of samples), for each
#: of the core's record fields (``sim.RESULT_ARRAYS``).
_RESULT_SHAPES = {k: (_WIDTHS[k],) if k in _WIDTHS else () for k in RESULT_ARRAYS}


def save_result(path: PathLike, result: SimResult, params: Optional[Params] = None,
                scenario: Optional[Scenario] = None) -> str:
    """Writes a result to ``path`` (``.npz``) with its parameters and scenario; returns the
    path. :func:`load_result` reads it back. One run: ``result`` must be a :class:`SimResult`
    (a ``TypeError`` otherwise)."""
    if not isinstance(result, SimResult):
        hint = " (the arguments are (path, result))" if isinstance(path, SimResult) else ""
        raise TypeError(f"result must be a SimResult (what oq.simulate returns), got "
                        f"{type(result).__name__}{hint}")
    p = params if params is not None else (result.params if result.params is not None
                                           else (scenario.params if scenario else None))
    ev = np.array([[e.time, e.impulse] for e in result.events], dtype=float).reshape(-1, 2)
    kinds = np.array([e.kind for e in result.events], dtype="U5")
    extra = {"params_json": np.array(json.dumps(p.to_dict() if p is not None else None)),
             "scenario_toml": np.array(scenario.to_toml() if scenario is not None else ""),
             "final_error": np.array(result.final_error),
             "final_error_std": np.array(result.final_error_std),
             "event_values": ev, "event_kinds": kinds, "format": np.array("offsetquad-result-1"),
             "warnings": np.array([str(w) for w in result.warnings], dtype=str).reshape(-1),
             "warning_categories": np.array([getattr(w, "category", UserWarning).__name__
                                             for w in result.warnings], dtype=str).reshape(-1),
             "thrust_stats_json": np.array(json.dumps(result.thrust_stats)),
             "saturated_steps": np.array(int(result.saturated_steps)),
             "first_saturation": np.array(float("nan") if result.first_saturation is None
                                          else float(result.first_saturation))}
    if result.rotor_thrust is not None:       # with rotors (issue 16) only: older files unchanged
        extra["rotor_thrust"] = np.asarray(result.rotor_thrust, dtype=float)
        extra["rotor_stats_json"] = np.array(json.dumps(result.rotor_stats))
    arrays = {k: np.asarray(getattr(result, k)) for k in RESULT_ARRAYS}
    for k, a in arrays.items():
        if a.dtype == object:
            raise TypeError(f"result.{k} has dtype object; a result holds numeric arrays only")
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"                   # what np.savez would do with a file name
    if result.diagnostics is not None:     # entries diag_<field>, only when recorded
        extra.update({_DIAG + k: np.asarray(v) for k, v in result.diagnostics.items()})
    payload: Dict[str, Any] = {**arrays, **extra}
    atomic_write(path, lambda fh: np.savez_compressed(fh, **payload))
    return path


def load_result(path: PathLike) -> SimResult:
    """Reads a result written by :func:`save_result` (or ``offsetquad simulate``).

    The returned :class:`SimResult` has ``params`` set; its scenario, when saved, is in
    ``result.scenario`` (else None). ``warnings`` (with their categories), ``thrust_stats``,
    ``saturated_steps``, ``first_saturation`` and ``diagnostics`` (when recorded) come back
    as saved (a file from before they were saved has none); loading emits no Python warning."""
    name = os.fspath(path)

    def bad(why: str) -> ValueError:
        return ValueError(f"{name} is not a valid offsetquad result: {why}")

    try:
        z = np.load(name, allow_pickle=False)
    except ValueError:                   # pickled data (np.save of an object, a pickle file), or
        # not NumPy data at all (np.load then guesses pickle); numpy's own message suggests
        # allow_pickle=True, which is never the way to read a result.
        raise bad("it is not an .npz archive of arrays (offsetquad never unpickles a file)") from None
    # truncated, not a zip, or a zip whose (corrupt) version field says it needs a newer zip
    except (OSError, EOFError, zipfile.BadZipFile, NotImplementedError) as exc:
        raise bad(f"cannot read it as .npz ({type(exc).__name__}: {exc})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise bad("it is a single .npy array, not an .npz archive")

    def get(k: str) -> np.ndarray:
        try:
            return z[k]
        except ValueError:               # an object array: refused, never unpickled
            raise bad(f"entry {k!r} holds Python objects (refused: no pickle)") from None
        except Exception as exc:         # a corrupt member
            raise bad(f"entry {k!r} cannot be read ({type(exc).__name__}: {exc})") from None

    def text(k: str) -> str:
        a = get(k)
        if a.dtype.kind != "U" or a.ndim != 0:
            raise bad(f"entry {k!r} must be a string, got dtype {a.dtype} shape {a.shape}")
        return str(a)

    with z:
        missing = [k for k in RESULT_ARRAYS if k not in z.files]
        if missing:
            raise ValueError(f"{name} is not an offsetquad result: no {', '.join(missing)}")
        arrays = {k: get(k) for k in RESULT_ARRAYS}
        n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
        for k, a in arrays.items():
            if a.dtype.kind not in ("f", "i", "u") or a.shape != (n,) + _RESULT_SHAPES[k]:
                raise bad(f"{k} must be numeric of shape {(n,) + _RESULT_SHAPES[k]}, "
                          f"got dtype {a.dtype} shape {a.shape}")
        if not np.isin(arrays["mode"], (0, 1)).all():
            raise bad("mode must hold 0 (taut) or 1 (slack)")
        for k in ("t", "states"):        # a run stops at its first non-finite state
            if not np.isfinite(arrays[k]).all():
                raise bad(f"{k} holds non-finite values (NaN or inf)")
        if n > 1 and not (np.diff(arrays["t"]) > 0).all():
            raise bad("t must increase")
        try:
            pj = json.loads(text("params_json")) if "params_json" in z.files else None
        except json.JSONDecodeError as exc:
            raise bad(f"params_json is not JSON ({exc})") from None
        if pj is not None and not isinstance(pj, dict):
            raise bad(f"params_json must be an object, got {type(pj).__name__}")
        toml_text = text("scenario_toml") if "scenario_toml" in z.files else ""
        events = []
        if "event_values" in z.files:
            ev, kinds = get("event_values"), get("event_kinds") if "event_kinds" in z.files else None
            if (kinds is None or ev.dtype.kind != "f" or ev.ndim != 2 or ev.shape[1] != 2
                    or kinds.dtype.kind != "U" or kinds.shape != (ev.shape[0],)
                    or not np.isin(kinds, ("slack", "taut")).all()):
                raise bad("event_values/event_kinds must be (k, 2) floats and k of 'slack'/'taut'")
            events = [Event(float(tv[0]), str(k), float(tv[1])) for tv, k in zip(ev, kinds)]
        def scalar(k: str) -> float:
            if k not in z.files:
                return float("nan")
            a = get(k)
            if a.dtype.kind != "f" or a.ndim != 0:
                raise bad(f"{k} must be a float scalar, got dtype {a.dtype} shape {a.shape}")
            return float(a)
        fe, fs = scalar("final_error"), scalar("final_error_std")
        first_sat = scalar("first_saturation")
        run_warnings = _warnings(z.files, get, bad)
        try:
            stats = json.loads(text("thrust_stats_json")) if "thrust_stats_json" in z.files else {}
        except json.JSONDecodeError as exc:
            raise bad(f"thrust_stats_json is not JSON ({exc})") from None
        if not isinstance(stats, dict):
            raise bad(f"thrust_stats_json must be an object, got {type(stats).__name__}")
        sat = get("saturated_steps") if "saturated_steps" in z.files else np.array(0)
        if sat.dtype.kind not in ("i", "u") or sat.ndim != 0 or int(sat) < 0:
            raise bad(f"saturated_steps must be an integer scalar >= 0, got dtype {sat.dtype} shape {sat.shape}")
        diagnostics = _diagnostics(z.files, get, bad, n)
        rotor_thrust, rotor_stats = _rotors(z.files, get, text, n, bad)
    p = Params.from_dict(pj) if pj else None
    res = SimResult(**arrays, events=events, final_error=fe, final_error_std=fs, params=p,
                    saturated_steps=int(sat), first_saturation=None if np.isnan(first_sat) else first_sat,
                    warnings=run_warnings, thrust_stats=stats, rotor_thrust=rotor_thrust,
                    rotor_stats=rotor_stats, diagnostics=diagnostics)
    res.scenario = Scenario.from_toml_string(toml_text, source=os.fspath(path)) if toml_text else None  # type: ignore[attr-defined]
    return res


def _rotors(files: Any, get: Any, text: Any, n: int, bad: Any) -> Tuple[Optional[np.ndarray], Optional[dict]]:
    """``rotor_thrust`` (n, k) and ``rotor_stats`` of a file with rotors, else None, None."""
    if "rotor_thrust" not in files:
        return None, None
    a = get("rotor_thrust")
    if a.dtype.kind != "f" or a.ndim != 2 or a.shape[0] != n or not 4 <= a.shape[1] <= 8 \
            or not np.isfinite(a).all():
        raise bad(f"rotor_thrust must be finite floats of shape ({n}, k), 4 <= k <= 8, "
                  f"got dtype {a.dtype} shape {a.shape}")
    try:
        stats = json.loads(text("rotor_stats_json")) if "rotor_stats_json" in files else None
    except json.JSONDecodeError as exc:
        raise bad(f"rotor_stats_json is not JSON ({exc})") from None
    if stats is not None and not isinstance(stats, dict):
        raise bad(f"rotor_stats_json must be an object, got {type(stats).__name__}")
    return a, stats


def _warnings(files: Any, get: Any, bad: Any) -> list:
    """The saved ``warnings`` with their categories (:class:`RunWarning`)."""
    if "warnings" not in files:
        return []
    text = get("warnings")
    kinds = get("warning_categories") if "warning_categories" in files else None
    if (text.dtype.kind != "U" or text.ndim != 1 or kinds is None or kinds.dtype.kind != "U"
            or kinds.shape != text.shape):
        raise bad("warnings/warning_categories must be two lists of strings of one length")
    unknown = sorted(set(kinds) - set(WARNING_CATEGORIES) - {"UserWarning"})
    if unknown:
        raise bad(f"warning_categories holds unknown categories {unknown}; expected {sorted(WARNING_CATEGORIES)}")
    return [RunWarning(str(m), WARNING_CATEGORIES.get(str(k), UserWarning)) for m, k in zip(text, kinds)]


def _diagnostics(files: Any, get: Any, bad: Any, n: int) -> Optional[Diagnostics]:
    """The saved diagnostics (entries ``diag_<field>``, all or none), checked, else None."""
    present = [k for k in DIAGNOSTIC_FIELDS if _DIAG + k in files]
    if not present:
        return None
    if len(present) != len(DIAGNOSTIC_FIELDS):
        missing = [k for k in DIAGNOSTIC_FIELDS if k not in present]
        raise bad(f"diagnostics are incomplete: no {', '.join(_DIAG + k for k in missing)}")
    data = {k: get(_DIAG + k) for k in DIAGNOSTIC_FIELDS}
    try:
        diag = Diagnostics(data)
    except ValueError as exc:
        raise bad(str(exc)) from None
    if diag.samples != n:
        raise bad(f"diagnostics hold {diag.samples} samples, the result {n}")
    return diag
