"""Records and the Parquet dataset: the schema of a sweep's table, part files written
atomically with a checksum, and :func:`load`."""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Dict, List, Tuple

import numpy as np

from .. import _core
from .._version import __version__
from ..files import atomic_write
from .common import OUTPUTS, PathLike, is_num

if TYPE_CHECKING:
    from .runs import Run
    from .spec import Sweep

_FILE_RE = re.compile(r"^part-[0-9a-f]{16}\.parquet$")


def _flatten(d: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    """``{"params": {"offset": [a, b, c]}}`` -> ``{"params.offset[0]": a, ...}``; matrices
    are flattened row-major."""
    flat: Dict[str, Any] = {}
    for k, v in d.items():
        name = prefix + k
        if isinstance(v, Mapping):
            flat.update(_flatten(v, name + "."))
        elif isinstance(v, list):
            for i, x in enumerate(np.ravel(np.asarray(v, dtype=float)).tolist()):
                flat[f"{name}[{i}]"] = x
        else:
            flat[name] = v
    return flat


def record_schema(sw: Sweep, runs: List[Run]):
    import pyarrow as pa

    def typ(values):
        vals = [v for v in values if v is not None]
        if all(isinstance(v, bool) for v in vals):
            return pa.bool_()
        if all(is_num(v) for v in vals):
            return pa.int64() if vals and all(isinstance(v, int) for v in vals) else pa.float64()
        return pa.string()

    fields = [pa.field("run_id", pa.string())]
    for a in sw.axes:
        fields.append(pa.field(a.name, typ([r.axes[a.name] for r in runs])))
    flats = [_flatten(r.scenario) for r in runs]
    keys = list(flats[0]) if flats else []
    for f in flats:
        keys += [k for k in f if k not in keys]
    fields += [pa.field(k, typ([f.get(k) for f in flats])) for k in keys]
    out_types = dict(status=pa.string(), message=pa.string(), diverged=pa.bool_(),
                     slack_events=pa.int64())
    fields += [pa.field(k, out_types.get(k, pa.float64())) for k in OUTPUTS]
    meta = {"offsetquad.sweep": json.dumps({"name": sw.name, "axes": [a.name for a in sw.axes],
                                            "offsetquad_version": __version__,
                                            "build": build_id()})}
    return pa.schema(fields, metadata=meta)


def record_table(schema, runs: Mapping[str, Run], records: List[Dict[str, Any]]):
    import pyarrow as pa

    rows = []
    for rec in records:
        r = runs[rec["run_id"]]
        rows.append({"run_id": r.id, **r.axes, **_flatten(r.scenario),
                     **{k: rec[k] for k in OUTPUTS}})
    return pa.Table.from_pylist(rows, schema=schema)


def _parts(out: PathLike) -> List[str]:
    if not os.path.isdir(out):
        return []
    return sorted(os.path.join(out, f) for f in os.listdir(out) if _FILE_RE.match(f))


def _digest(table) -> str:
    """SHA-256 over every column's values (JSON, floats exact): what a part's footer
    records at write time and what :func:`_read_part` recomputes."""
    h = hashlib.sha256()
    for name in table.column_names:
        h.update(json.dumps([name, table.column(name).to_pylist()], default=str).encode())
    return h.hexdigest()


def _part_name(ids: Sequence[str]) -> str:
    return f"part-{hashlib.sha256(','.join(sorted(ids)).encode()).hexdigest()[:16]}.parquet"


def _read_part(path: str):
    """(table, None) for a sound part, (None, why) for a corrupt one: unreadable or
    truncated, a row count or checksum that differs from the one its footer recorded, or
    run ids that do not hash to its name. Parts of older versions carry no checksum: they
    are checked by reading them whole."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:   # noqa: BLE001 - pyarrow raises many kinds on a bad file
        return None, f"unreadable ({type(exc).__name__}: {str(exc)[:200]})"
    meta = table.schema.metadata or {}
    rows, digest = meta.get(b"offsetquad.rows"), meta.get(b"offsetquad.sha256")
    if "run_id" not in table.column_names:
        return None, "no run_id column"
    if rows is not None and int(rows) != table.num_rows:
        return None, f"{table.num_rows} rows, {int(rows)} written"
    if digest is not None and digest.decode() != _digest(table):
        return None, "checksum mismatch"
    if _part_name(table.column("run_id").to_pylist()) != os.path.basename(path):
        return None, "its run ids do not match its name"
    return table, None


def sound_parts(out: str) -> Tuple[List[Any], List[str]]:
    """The tables of the sound parts of ``out``, and the corrupt ones, each moved aside to
    ``NAME.corrupt`` (kept for inspection; their runs are missing, so a resume recomputes
    them)."""
    tables, bad = [], []
    for path in _parts(out):
        table, why = _read_part(path)
        if table is None:
            os.replace(path, path + ".corrupt")
            bad.append(f"{os.path.basename(path)}: {why}")
        else:
            tables.append(table)
    return tables, bad


def write_part(out: str, table) -> str:
    import pyarrow.parquet as pq

    path = os.path.join(out, _part_name(table.column("run_id").to_pylist()))
    meta = {**(table.schema.metadata or {}), b"offsetquad.rows": str(table.num_rows).encode(),
            b"offsetquad.sha256": _digest(table).encode()}
    table = table.replace_schema_metadata(meta)
    atomic_write(path, lambda fh: pq.write_table(table, fh))
    return path


def load(out: PathLike, pandas: bool = True):
    """The records of a sweep directory (every ``part-*.parquet``), sorted by ``run_id``:
    a pandas DataFrame (``pandas=False``: a pyarrow Table)."""
    import pyarrow as pa

    parts = _parts(out)
    if not parts:
        raise FileNotFoundError(f"out: no sweep results (part-*.parquet) in {os.fspath(out)!r}")
    tables = []
    for p in parts:
        t, why = _read_part(p)
        if t is None:
            raise ValueError(f"{p}: a corrupt sweep part ({why}); run the sweep again to "
                             "recompute its runs")
        tables.append(t)
    table = pa.concat_tables(tables, promote_options="default")
    seen: set = set()
    first = [i for i, r in enumerate(table.column("run_id").to_pylist())
             if not (r in seen or seen.add(r))]
    if len(first) < table.num_rows:     # the same run in two parts (written by hand): once
        table = table.take(pa.array(first, pa.int64()))
    table = table.sort_by("run_id")
    if not pandas:
        return table
    df = table.to_pandas()
    meta = (table.schema.metadata or {}).get(b"offsetquad.sweep")
    if meta:
        df.attrs.update(json.loads(meta))
    return df.reset_index(drop=True)


_BUILD: List[str] = []


def build_id() -> str:
    """Version and SHA-256 (12 hex digits) of the loaded Rust extension: run ids hash the
    inputs only, so this is what tells results of two builds apart."""
    if not _BUILD:
        with open(_core.__file__, "rb") as fh:
            _BUILD.append(f"{__version__}+{hashlib.sha256(fh.read()).hexdigest()[:12]}")
    return _BUILD[0]

