"""Expanding a sweep into its runs: the grid product crossed with the random draws."""

from __future__ import annotations

import itertools
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Dict, List, Union

import numpy as np

from .common import PathLike
from .resolve import resolve, run_id
from .spec import SpecError, Sweep, load_spec


@dataclass(frozen=True)
class Run:
    """One run: its ``id``, canonical ``scenario`` (what the id hashes) and axis values."""

    id: str
    scenario: Dict[str, Any]
    axes: Dict[str, Any]


def expand(spec: Union[PathLike, Mapping[str, Any], Sweep]) -> List[Run]:
    """Every run of the sweep, in order; runs with identical scenarios appear once."""
    sw = load_spec(spec)
    grid = [a for a in sw.axes if not a.random]
    rand = [a for a in sw.axes if a.random]
    draws = {}
    for a in rand:
        rng = np.random.default_rng((sw.seed, zlib.crc32(a.name.encode())))
        kind, x, y = a.dist
        draws[a.name] = (rng.uniform(x, y, sw.samples) if kind == "uniform"
                         else rng.normal(x, y, sw.samples)).tolist()
    runs: List[Run] = []
    seen = set()
    for point in itertools.product(*(range(len(a.values)) for a in grid)):
        for k in range(sw.samples if rand else 1):
            assigned = [(a, a.values[j]) for a, j in zip(grid, point)]
            assigned += [(a, draws[a.name][k]) for a in rand]
            try:
                scenario = resolve(sw.base, assigned)
            except (TypeError, ValueError, IndexError, KeyError) as exc:
                where = ", ".join(f"{a.name}={v!r}" for a, v in assigned)
                raise SpecError(f"run ({where}): {exc}", source=sw.source) from None
            rid = run_id(scenario)
            if rid in seen:
                continue
            seen.add(rid)
            labels = {a.name: (a.labels[j] if a.labels else a.values[j]) for a, j in zip(grid, point)}
            labels.update({a.name: draws[a.name][k] for a in rand})
            runs.append(Run(rid, scenario, labels))
    return runs


