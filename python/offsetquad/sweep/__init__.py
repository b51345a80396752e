"""Robustness and parameter sweeps: thousands of closed-loop runs on a Dask cluster.

A sweep is a base scenario (:mod:`offsetquad.scenario`) plus axes. :func:`run` expands it
into runs, each with a stable id (a hash of its canonical scenario), cuts the runs not yet
in the output into chunks, sends one Dask task per chunk (each chunk steps its runs with the
Rust core: one ``oq.simulate_many`` call per group of runs that share their time grid and
options, ``oq.simulate`` for the others, such as hybrid starts and thrust limits) and
writes one Parquet file per finished chunk into the output directory, atomically. Running
the same sweep again computes only the missing runs. :func:`load` reads the results; the
``plot_*`` functions draw the robustness figures from them.

Spec format: a scenario file (same tables and keys, same checks) plus three more tables::

    [sweep]
    name = "fig5"          # label (progress bar, metadata); default the file name
    base = "paper_circle"  # optional: a scenario file (path relative to this file) or a
                           # built-in scenario name; this file's own tables override it
    seed = 1               # seeds the random axes
    samples = 1            # joint draws of all random axes (crossed with the grid)
    chunk_size = 16        # runs per Dask task (default: about 2 s of work per task)

    duration = 40.0        # ... then any scenario keys and tables: [params], [gains],
    [params]               # [trajectory], [controller] (with [controller.model]: what the
    offset = [0.05, 0.05, -0.05]   # controller believes), [initial_state]

    [[axis]]               # one per swept quantity
    name = "offset_error"  # the result column holding the axis value
    key = "controller.model.offset"   # a scenario key: table.key, table.key[i], a top-level
                           # key (duration, dt, cable), or a list of keys moved together
    op = "relative"        # set (default) | relative: base*(1+v) | factor: base*v | add: base+v
    values = [-0.3, 0.0, 0.3]   # a grid; or linspace = [start, stop, n];
                                # or uniform = [low, high] / normal = [mean, std] (random)
    labels = ["r1", "r2"]       # required when the values are vectors

    [[plot]]               # figures that ``offsetquad sweep`` draws into OUT/_plots/
    kind = "error_vs_parameter"   # | "controller_comparison" | "success_heatmap"
    file = "name.png"      # the other keys are the plot function's arguments

Mis-estimation: ``controller.model.X`` starts from the base ``[controller.model]`` value if
given, else from this run's plant value (after the ``params`` axes), so ``op = "relative"``
on ``controller.model.offset`` is "the controller believes r off by v". To keep the belief
at the nominal while the plant varies, write the nominal values in ``[controller.model]``.
Axes on ``initial_state`` keys turn a ``type = "paper"`` state into the equivalent
``type = "state"`` table (x_L = (-1, -1, 1), q = (-1, 0, 0), euler_deg = (30, 0, 0)); after
the axes, q is normalised and omega made perpendicular to q.

Grid axes form a Cartesian product (the first axis outermost); random axes are drawn
jointly ``samples`` times with ``numpy.random.default_rng((seed, crc32(name)))`` and the
same draws are used at every grid point (so C_O and C_Z meet the same perturbations).

Each record (one row per run): ``run_id``, the axis columns, every input of the canonical
scenario as ``table.key`` / ``table.key[i]`` (``controller.model.*`` is the full model the
controller believes), and ``status`` ("ok" | "diverged" | "error"), ``message``,
``diverged``, ``diverged_time`` (s), ``final_error``, ``final_error_std``,
``final_error_max`` (mean, std, max of |x_L - x_L^d| over the last 5 s, m; NaN unless ok),
``max_error`` (m), ``min_tension`` (N), ``thrust_min``, ``thrust_max`` (N), ``slack_time``
(s slack, hybrid cable), ``negative_tension_time`` (s taut with T < 0), ``slack_events``.
Runs the build refuses (e.g. ``cable = "hybrid"`` before it lands) are kept as ``status =
"error"`` with the refusal in ``message``: they are never silently run with another model.
"""

from __future__ import annotations

from .common import MAX_RUNS, OUTPUTS, TOP_INPUTS
from .dask import SweepLocked, SweepReport, run, run_serial
from .figures import check_plots, plot_spec
from .plots import (
           plot_controller_comparison,
           plot_error_vs_parameter,
           plot_success_heatmap,
)
from .resolve import run_id
from .runs import Run, expand
from .spec import Axis, SpecError, SpecTooLarge, Sweep, load_spec
from .store import build_id, load
from .tasks import evaluate, run_chunk

__all__ = [
           "MAX_RUNS",
           "OUTPUTS",
           "TOP_INPUTS",
           "Axis",
           "Run",
           "SpecError",
           "SpecTooLarge",
           "Sweep",
           "SweepLocked",
           "SweepReport",
           "build_id",
           "check_plots",
           "evaluate",
           "expand",
           "load",
           "load_spec",
           "plot_controller_comparison",
           "plot_error_vs_parameter",
           "plot_spec",
           "plot_success_heatmap",
           "run",
           "run_chunk",
           "run_id",
           "run_serial",
]
