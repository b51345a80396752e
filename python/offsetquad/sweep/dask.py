"""Running a sweep on Dask (resumable, one Parquet part per finished chunk), and the
serial reference :func:`run_serial`."""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Union

import numpy as np

from .. import _core
from .._version import __version__
from ..files import atomic_write, check_out_dir
from ..state import as_bool, as_choice
from .common import PathLike
from .runs import Run, expand
from .spec import Sweep, load_spec
from .store import build_id, record_schema, record_table, sound_parts, write_part
from .tasks import evaluate, run_chunk

_LOCK = ".offsetquad-sweep.lock"


class SweepLocked(RuntimeError):
    """Another sweep is writing into the same output directory."""


@dataclass
class SweepReport:
    """What :func:`run` did. ``runs`` in the sweep; ``skipped`` already in ``out``;
    ``computed`` this time; of those ``diverged`` and ``errors`` (refused by the build, with
    the first ``error_message``); ``failed_chunks`` lost after every retry (rerun to resume);
    ``interrupted`` when stopped early (``max_chunks`` or a callback); ``corrupt_parts`` the
    part files found corrupt (moved aside to ``*.corrupt``; their runs were recomputed)."""

    out: str
    runs: int = 0
    skipped: int = 0
    computed: int = 0
    chunks: int = 0
    chunks_written: int = 0
    diverged: int = 0
    errors: int = 0
    error_message: str = ""
    failed_chunks: List[str] = field(default_factory=list)
    corrupt_parts: List[str] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        return self.skipped + self.computed == self.runs

    def summary(self) -> str:
        s = (f"{self.runs} runs: {self.skipped} already done, {self.computed} computed "
             f"({self.diverged} diverged, {self.errors} refused) in {self.chunks_written} "
             f"chunk files, {self.wall_s:.1f} s -> {self.out}")
        if self.errors:
            s += f"\nrefused runs: {self.error_message}"
        if self.corrupt_parts:
            s += (f"\n{len(self.corrupt_parts)} corrupt part file(s) moved aside (*.corrupt), "
                  "their runs recomputed")
        if self.failed_chunks:
            s += f"\n{len(self.failed_chunks)} chunks failed after retries; run again to resume"
        elif self.interrupted:
            s += "\ninterrupted; run again to resume"
        return s


def _auto_chunk(runs: List[Run], slots: int) -> int:
    """About 2 s of work per task (3.75 µs per RK4 step), at least 4 tasks per slot."""
    if not runs:
        return 1
    steps = np.mean([r.scenario["duration"] / r.scenario["dt"] for r in runs])
    by_time = max(1, int(2.0 / (steps * 3.75e-6)))
    by_balance = max(1, math.ceil(len(runs) / (4 * max(slots, 1))))
    return int(min(by_time, by_balance, 256))


def _progress(total: int, initial: int, desc: str, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, initial=initial, desc=desc, unit="run", file=sys.stderr)


def _lock(out: str):
    """Holds ``out/.offsetquad-sweep.lock`` (``flock``, released when the process ends, so
    a killed sweep leaves no stale lock); :class:`SweepLocked` when another sweep holds it."""
    import fcntl

    fh = open(os.path.join(out, _LOCK), "a+")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        who = fh.read().strip() or "another process"
        fh.close()
        raise SweepLocked(f"another sweep ({who}) is writing into {out}; wait for it to "
                          "finish or give another --out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()} on {os.uname().nodename}, started {time.ctime()}")
    fh.flush()
    return fh


def run(spec: Union[PathLike, Mapping[str, Any], Sweep], client: Any = None,
        out: PathLike = "results.parquet", workers: Optional[int] = None,
        chunk_size: Optional[int] = None, progress: bool = True, retries: int = 3,
        batch: str = "auto", max_chunks: Optional[int] = None,
        callback: Optional[Callable[[SweepReport], Any]] = None) -> SweepReport:
    """Runs the sweep ``spec`` on Dask and writes its records into the directory ``out``.

    ``client`` is a ``distributed.Client``, a scheduler address (``"tcp://host:8786"``), or
    None for a fresh ``LocalCluster(n_workers=workers, processes=True,
    threads_per_worker=1)`` that is closed afterwards. Runs already in ``out`` are skipped
    (resume); the rest go in chunks of ``chunk_size`` runs (default: the spec's, else about
    2 s of work) as tasks with ``retries``; a chunk whose worker dies is rerun by the
    scheduler. Each finished chunk becomes one Parquet file, written atomically by this
    process (workers need no shared filesystem). ``batch`` = "auto" | "always" | "never"
    chooses ``simulate_many`` inside the tasks. ``max_chunks`` stops after that many
    files; ``callback(report)`` is called after each file and stops the sweep by returning
    True. Returns a :class:`SweepReport`; runs refused by the build are recorded with
    ``status = "error"`` and counted in it.
    """
    as_choice("batch", batch, ("auto", "always", "never"))
    progress = as_bool("progress", progress)
    if chunk_size is not None:
        chunk_size = _core.as_int("chunk_size", chunk_size, 1)     # bool/float: TypeError
    start = time.perf_counter()
    sw = load_spec(spec)
    runs = expand(sw)
    out = check_out_dir(out, "out")
    os.makedirs(out, exist_ok=True)
    lock = _lock(out)
    try:
        for f in os.listdir(out):   # temp files of an interrupted writer: never visible, drop them
            if f.startswith(".part-") and ".tmp" in f:
                os.remove(os.path.join(out, f))
        tables, bad = sound_parts(out)
        if bad:
            warnings.warn(f"{out}: {len(bad)} corrupt part(s) moved aside (*.corrupt) and their "
                          f"runs recomputed: {'; '.join(bad)}", stacklevel=3)
        done = {r for t in tables for r in t.column("run_id").to_pylist()}
        if done:
            _check_build(out)
        todo = [r for r in runs if r.id not in done]
        report = SweepReport(out=out, runs=len(runs), skipped=len(runs) - len(todo),
                             corrupt_parts=bad)
        meta = {"name": sw.name, "source": sw.source, "spec": sw.text, "runs": len(runs),
                "offsetquad_version": __version__, "build": build_id()}
        atomic_write(os.path.join(out, "_sweep.json"),
                     lambda fh: fh.write(json.dumps(meta, indent=1).encode("utf-8")))
        if not todo:
            report.wall_s = time.perf_counter() - start
            return report

        from distributed import Client, LocalCluster, as_completed

        own_cluster = own_client = None
        if client is None:
            own_cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, processes=True,
                                       threads_per_worker=1, dashboard_address=None)
            client = own_client = Client(own_cluster)
        elif isinstance(client, str):
            client = own_client = Client(client)
        futures: List[Any] = []
        bar = None
        try:
            _check_workers(client)
            slots = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            size = chunk_size or sw.chunk_size or _auto_chunk(todo, slots)
            chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
            report.chunks = len(chunks)
            by_id = {r.id: r for r in todo}
            schema = record_schema(sw, runs)
            for ch in chunks:
                key = "offsetquad-sweep-" + hashlib.sha256(",".join(r.id for r in ch).encode()).hexdigest()[:16]
                futures.append(client.submit(run_chunk, [(r.id, r.scenario) for r in ch], batch, 1,
                                             key=key, retries=retries))
            bar = _progress(len(runs), report.skipped, sw.name, progress)
            for fut in as_completed(futures):
                try:
                    records = fut.result()
                except Exception as exc:  # lost after every retry: leave it for the resume
                    report.failed_chunks.append(f"{fut.key}: {type(exc).__name__}: {exc}")
                    continue
                finally:
                    fut.release()
                write_part(out, record_table(schema, by_id, records))
                report.chunks_written += 1
                report.computed += len(records)
                for rec in records:
                    report.diverged += rec["diverged"]
                    if rec["status"] == "error":
                        report.errors += 1
                        report.error_message = report.error_message or rec["message"]
                if bar is not None:
                    bar.update(len(records))
                stop = callback(report) if callback is not None else False
                if stop is True or (max_chunks is not None and report.chunks_written >= max_chunks):
                    report.interrupted = report.chunks_written < report.chunks
                    break
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                client.cancel(pending)
            if bar is not None:
                bar.close()
            if own_client is not None:
                own_client.close()
            if own_cluster is not None:
                own_cluster.close()
        report.wall_s = time.perf_counter() - start
        return report

    finally:
        lock.close()   # closing the file releases the lock


def _worker_version() -> str:
    return build_id()


def _check_workers(client) -> None:
    """Every worker must import offsetquad at this version; another build of the extension
    (another binary of the same version) is only warned about: it may give other bits."""
    import warnings

    try:
        builds = client.run(_worker_version)
    except Exception as exc:
        raise RuntimeError(f"the Dask workers cannot import offsetquad ({exc}); install it "
                           "(same version) where the workers run") from None
    mine = build_id()
    bad = {w: b for w, b in builds.items() if b.split("+")[0] != __version__}
    if bad:
        raise RuntimeError(f"workers run other offsetquad versions than {__version__}: {bad}")
    other = {w: b for w, b in builds.items() if b != mine}
    if other:
        warnings.warn(f"workers run other builds of offsetquad than this process ({mine}): "
                      f"{other}; results may differ in the last bits", stacklevel=3)


def _check_build(out: str) -> None:
    """Warns when ``out`` holds results of another build: resuming would mix them."""
    import warnings

    path = os.path.join(out, "_sweep.json")
    if os.path.exists(path):
        try:
            with open(path, encoding="utf-8") as fh:
                old = json.load(fh).get("build")
        except (OSError, ValueError, AttributeError):   # unreadable: rewritten below
            old = None
        if old and old != build_id():
            warnings.warn(f"{out} holds results of build {old}; this is {build_id()}: the "
                          "resumed runs come from another build (use a new --out to avoid "
                          "mixing)", stacklevel=3)


def run_serial(spec: Union[PathLike, Mapping[str, Any], Sweep], pandas: bool = True):
    """Every run of the sweep in this process with ``oq.simulate``, as :func:`load` returns
    them (the reference the Dask path must match bit for bit)."""
    sw = load_spec(spec)
    runs = expand(sw)
    records = [{"run_id": r.id, **evaluate(r.scenario)} for r in runs]
    table = record_table(record_schema(sw, runs), {r.id: r for r in runs}, records).sort_by("run_id")
    return table.to_pandas().reset_index(drop=True) if pandas else table

