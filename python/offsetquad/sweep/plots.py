"""The robustness figures drawn from a sweep's records."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, List, Optional

import numpy as np

from ..files import save_figure
from ..scenario.schema import CONTROLLER_LABELS
from .common import TOP_INPUTS, PathLike, is_num
from .store import load


def _data(data: Any):
    import pandas as pd

    if isinstance(data, pd.DataFrame):
        return data
    if isinstance(data, (str, os.PathLike)):
        return load(data)
    return data.to_pandas()


def _where(df, where: Optional[Mapping[str, Any]]):
    if not where:
        return df
    mask = np.ones(len(df), bool)
    for col, val in where.items():
        if col not in df.columns:
            raise ValueError(f"where: no column {col!r}; columns: {list(df.columns)}")
        vals = val if isinstance(val, (list, tuple)) else [val]
        hit = np.zeros(len(df), bool)
        for v in vals:
            hit |= (np.isclose(df[col].astype(float), float(v), rtol=1e-9, atol=1e-12)
                    if is_num(v) else (df[col] == v).to_numpy())
        mask &= hit
    out = df[mask]
    if out.empty:
        raise ValueError(f"where: no run matches {dict(where)}")
    return out


def _axes(ax, figsize=(6.0, 4.0)):
    import matplotlib.pyplot as plt

    from .. import plotting  # noqa: F401  (headless backend choice)

    if ax is None:
        fig, ax = plt.subplots(figsize=figsize)
    return ax.figure, ax


def _finish(fig, save: Optional[PathLike]):
    if save is not None:
        save_figure(fig, save, dpi=150, bbox_inches="tight")
    return fig


def _label(v: Any) -> str:
    return CONTROLLER_LABELS.get(v, str(v)) if isinstance(v, str) else f"{v:g}"


#: SI units of the result columns and of the scenario keys an axis may set (the last part
#: of a column such as ``controller.model.load_mass`` or ``params.offset[2]``).
UNITS = {"final_error": "m", "final_error_std": "m", "final_error_max": "m", "max_error": "m",
         "min_tension": "N", "thrust_min": "N", "thrust_max": "N", "slack_time": "s",
         "negative_tension_time": "s", "diverged_time": "s", "slack_events": "count",
         "duration": "s", "dt": "s", "quad_mass": "kg", "load_mass": "kg", "inertia": "kg m²",
         "cable_length": "m", "offset": "m", "gravity": "m/s²", "frequency": "Hz", "radius": "m",
         "height": "m", "kx": "1/s²", "kq": "1/s²", "kR": "1/s²", "kv": "1/s", "kw": "1/s",
         "kOmega": "1/s", "eps": "1", "restitution": "1", "envelope": "m"}
#: The unit of an axis that changes its keys by ``op`` (``set``/``add`` keep the key's unit).
_OP_UNITS = {"relative": "relative error", "factor": "factor"}


def axis_units(axes: Any) -> dict:
    """``{axis name: unit}`` for the axes of a sweep (:class:`Sweep.axes`): a ``relative``
    axis is a relative error, a ``factor`` axis a factor, else the unit of its first key."""
    out = {}
    for a in axes:
        unit = (_OP_UNITS.get(a.op) or column_unit(".".join(a.keys[0][0]))) if a.keys else None
        if unit:
            out[a.name] = unit
    return out


def column_unit(col: str, units: Optional[Mapping[str, str]] = None) -> Optional[str]:
    """The unit of the column ``col``: ``units[col]`` if given, else from :data:`UNITS` by
    its last part (``params.offset[2]`` -> m); None when unknown."""
    if units and col in units:
        return units[col]
    return UNITS.get(col.split(".")[-1].split("[")[0])


def _axis_label(col: str, units: Optional[Mapping[str, str]] = None) -> str:
    unit = column_unit(col, units)
    return f"{col} [{unit}]" if unit else col


def _inputs(df) -> List[str]:
    """The columns that describe a run's scenario (not the axis labels, not outputs)."""
    return [c for c in df.columns if "." in c or c in TOP_INPUTS]


def plot_error_vs_parameter(data, x: str, y: str = "final_error", hue: str = "controller.type",
                            where: Optional[Mapping[str, Any]] = None, ax=None, logy: bool = True,
                            title: Optional[str] = None, save: Optional[PathLike] = None,
                            units: Optional[Mapping[str, str]] = None):
    """``y`` (default the final error, m) against the column ``x``, one line per value of
    ``hue``: the median over the other varying inputs with their min-max band; an x marks
    an x value where some run diverged or was refused. ``where`` = {column: value(s)}
    filters first (e.g. the other axes at their nominal values). Axis labels carry the units
    (:func:`column_unit`; ``units`` = {column: unit} overrides). Returns the Figure."""
    df = _where(_data(data), where)
    fig, ax = _axes(ax)
    for name, g in df.groupby(hue, sort=True, dropna=False) if hue else [("", df)]:
        xs, med, lo, hi, bad = [], [], [], [], []
        for xv, gx in g.groupby(x, sort=True):
            ok = gx[gx["status"] == "ok"][y].astype(float)
            if len(ok) < len(gx):
                bad.append(xv)
            if len(ok):
                xs.append(xv)
                med.append(ok.median())
                lo.append(ok.min())
                hi.append(ok.max())
        line, = ax.plot(xs, med, "o-", ms=4, label=_label(name) if hue else None)
        if np.any(np.asarray(hi) > np.asarray(lo)):
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        if bad:
            ax.plot(bad, [max(med or [1.0]) * 1.5] * len(bad), "x", color=line.get_color(), ms=8)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(_axis_label(x, units))
    ax.set_ylabel(_axis_label(y, units))
    ax.grid(True, which="both", alpha=0.3)
    if hue:
        ax.legend(title=hue)
    if title:
        ax.set_title(title)
    return _finish(fig, save)


def plot_controller_comparison(data, metric: str = "final_error", by: str = "controller.type",
                               a: Any = "offset", b: Any = "zero_offset", color: Optional[str] = None,
                               where: Optional[Mapping[str, Any]] = None, ax=None,
                               title: Optional[str] = None, save: Optional[PathLike] = None,
                               units: Optional[Mapping[str, str]] = None):
    """``metric`` of the runs with ``by == a`` (default C_O) against their twins with
    ``by == b`` (C_Z): the runs whose other inputs are equal (columns that only one side
    has, such as ``controller.variant``, are left out), log-log, with y = x; points above the
    line favour ``a``. ``color`` names a column to colour by. Runs that did not finish are
    drawn as x at the plot's edge. Returns the Figure."""
    df = _where(_data(data), where)
    A, B = df[df[by] == a], df[df[by] == b]
    inputs = [c for c in _inputs(df) if c != by and not (A[c].isna().all() or B[c].isna().all())]
    if A.empty or B.empty:
        raise ValueError(f"{by}: need runs with {a!r} and {b!r}, found {sorted(df[by].unique())}")
    keep = inputs + [metric, "status"] + ([color] if color and color not in inputs else [])
    m = A[keep].merge(B[inputs + [metric, "status"]], on=inputs, suffixes=("_a", "_b"),
                      validate="one_to_one")
    if m.empty:
        raise ValueError(f"no run of {a!r} has a twin of {b!r} (same inputs outside controller.*)")
    fig, ax = _axes(ax, (5.0, 5.0))
    va, vb = m[f"{metric}_a"].to_numpy(float), m[f"{metric}_b"].to_numpy(float)
    fin = np.isfinite(va) & np.isfinite(vb) & (m["status_a"] == "ok") & (m["status_b"] == "ok")
    pos = np.concatenate([va[fin & (va > 0)], vb[fin & (vb > 0)]])
    lo, hi = (pos.min() / 2, pos.max() * 2) if len(pos) else (1e-3, 1.0)
    kw = {}
    if color:
        kw = dict(c=m[color].astype(float)[fin], cmap="viridis")
    sc = ax.scatter(va[fin], vb[fin], s=14, **kw)
    if color:
        fig.colorbar(sc, ax=ax, label=_axis_label(color, units))
    if (~fin).any():
        ax.plot(np.where(np.isfinite(va[~fin]), va[~fin], hi), np.where(np.isfinite(vb[~fin]), vb[~fin], hi),
                "x", color="tab:red", label="did not finish")
        ax.legend()
    ax.plot([lo, hi], [lo, hi], "k--", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lo, hi * 1.2)
    ax.set_ylim(lo, hi * 1.2)
    unit = column_unit(metric, units)
    ax.set_xlabel(f"{metric} of {_label(a)}" + (f" [{unit}]" if unit else ""))
    ax.set_ylabel(f"{metric} of {_label(b)}" + (f" [{unit}]" if unit else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or f"{_label(a)} vs {_label(b)}, {fin.sum()} paired runs")
    return _finish(fig, save)


def plot_success_heatmap(data, x: str, y: str, threshold: float = 0.1, metric: str = "final_error",
                         where: Optional[Mapping[str, Any]] = None, bins: int = 10, ax=None,
                         title: Optional[str] = None, save: Optional[PathLike] = None,
                         units: Optional[Mapping[str, str]] = None):
    """The success region over two columns: each cell's colour is the fraction of its runs
    that finished (``status == "ok"``) with ``metric < threshold`` (in the metric's unit,
    m for the errors), its label the median ``metric`` and the number of runs. Columns with
    more than 25 distinct values (random axes) are cut into ``bins`` equal bins (labelled
    with their centres). Axis labels carry the units. Returns the Figure."""
    import pandas as pd

    df = _where(_data(data), where).copy()
    df["_ok"] = (df["status"] == "ok") & (df[metric].astype(float) < threshold)
    for c in (x, y):
        if c not in df.columns:
            raise ValueError(f"no column {c!r}; columns: {list(df.columns)}")
    cols = []
    for c in (x, y):
        if df[c].nunique() > 25:
            df["_" + c] = pd.cut(df[c].astype(float), bins).apply(lambda iv: round(iv.mid, 6))
            cols.append("_" + c)
        else:
            cols.append(c)
    groups = df.groupby([cols[1], cols[0]], observed=True)
    grid = groups["_ok"].mean().unstack()
    median = groups[metric].median().unstack().reindex_like(grid)
    fig, ax = _axes(ax, (6.4, 4.8))
    im = ax.imshow(grid.to_numpy(float), origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(grid.shape[1]), [f"{v:g}" if is_num(v) else str(v) for v in grid.columns])
    ax.set_yticks(range(grid.shape[0]), [f"{v:g}" if is_num(v) else str(v) for v in grid.index])
    count = groups["_ok"].size().unstack().reindex_like(grid)
    unit = column_unit(metric, units)
    u = f" {unit}" if unit else ""
    for (i, j), v in np.ndenumerate(median.to_numpy(float)):   # the median metric per cell
        frac = grid.iloc[i, j]
        if np.isfinite(frac):
            ink = "white" if frac < 0.2 or frac > 0.85 else "black"
            ax.text(j, i, (f"{v:.2g}" if np.isfinite(v) else "—") + f"\n({int(count.iloc[i, j])})",
                    ha="center", va="center", fontsize=8, color=ink)
    fig.colorbar(im, ax=ax, label=f"fraction of runs with {metric} < {threshold:g}{u}")
    ax.set_xlabel(_axis_label(x, units))
    ax.set_ylabel(_axis_label(y, units))
    note = f"cell: median {metric}{(' [' + unit + ']') if unit else ''} (runs)"
    ax.set_title((title + "\n" if title else "") + note, fontsize=9)
    return _finish(fig, save)


PLOTS = {"error_vs_parameter": plot_error_vs_parameter,
          "controller_comparison": plot_controller_comparison,
          "success_heatmap": plot_success_heatmap}

