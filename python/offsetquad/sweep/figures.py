"""The ``[[plot]]`` tables of a spec: checked against the result columns before any
run, and drawn from the results."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, List, Optional, Union

from ..files import figure_path, inside
from .common import PathLike
from .plots import PLOTS, axis_units
from .runs import Run, expand
from .spec import SpecContext, Sweep, load_spec
from .store import load, record_schema


def check_plots(spec: Union[PathLike, Mapping[str, Any], Sweep],
                runs: Optional[List[Run]] = None, out: Optional[PathLike] = None) -> None:
    """Checks, before any run, that every column a ``[[plot]]`` names (``x``, ``y``,
    ``hue``, ``metric``, ``by``, ``color``, the keys of ``where``) will be in the results,
    and (given the results folder ``out``) that every ``file`` stays inside ``out/_plots``
    as the folder is now (a symlinked sub-folder leading out is refused);
    :class:`SpecError` naming the plot and the key otherwise."""
    sw = load_spec(spec)
    runs = expand(sw) if runs is None else runs
    columns = set(record_schema(sw, runs).names)
    ctx = SpecContext(sw.source, sw.text)
    for i, p in enumerate(sw.plots):
        for k in ("x", "y", "hue", "metric", "by", "color"):
            v = p.get(k)
            if isinstance(v, str) and v and v not in columns:
                raise ctx.error(f"no result column {v!r}; columns: {', '.join(sorted(columns))}",
                                "plot", k, i)
        for col in p.get("where", {}):
            if col not in columns:
                raise ctx.error(f"where: no result column {col!r}", "plot", "where", i)
        if out is not None:
            try:
                inside(os.path.join(os.fspath(out), "_plots"), p["file"], "file")
            except (TypeError, ValueError) as exc:
                raise ctx.error(str(exc), "plot", "file", i) from None


def plot_spec(spec: Union[PathLike, Mapping[str, Any], Sweep], out: PathLike,
              fig_dir: Optional[PathLike] = None) -> List[str]:
    """Draws the spec's ``[[plot]]`` figures from the results in ``out`` into ``fig_dir``
    (default ``out/_plots``); returns the paths written (a ``file`` without an extension
    gets matplotlib's default one, ``.png``)."""
    import matplotlib.pyplot as plt

    sw = load_spec(spec)
    fig_dir = os.fspath(fig_dir or os.path.join(out, "_plots"))
    os.makedirs(fig_dir, exist_ok=True)
    df = load(out)
    units = axis_units(sw.axes)
    paths = []
    for p in sw.plots:
        kw = {k: v for k, v in p.items() if k not in ("kind", "file")}
        kw.setdefault("units", units)
        path = inside(fig_dir, p["file"], "[[plot]] file")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fig = PLOTS[p["kind"]](df, save=path, **kw)
        plt.close(fig)
        paths.append(figure_path(path))
    return paths
