"""The ``offsetquad`` command line: ``offsetquad <command> [options]``.

Each command is a function ``_add_<command>(subparsers)`` that declares its arguments and
sets ``func``, the function that runs it and returns the exit status. Add a command by
writing one such pair and listing it in :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, List, Optional, Sequence


def bounded(kind: type, low: float, high: float, low_open: bool = False) -> Callable[[str], Any]:
    """An argparse ``type``: ``kind`` (int or float) in [low, high] (``(low, high]`` with
    ``low_open``), else an argparse error naming the argument; checked before any work."""
    def parse(text: str) -> Any:
        what = f"{'an integer' if kind is int else 'a number'} in {'(' if low_open else '['}{low:g}, {high:g}]"
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text[:40]!r}") from None
        if not (low < v if low_open else low <= v) or not v <= high:   # also refuses nan
            raise argparse.ArgumentTypeError(f"must be {what}, got {text[:40]!r}")
        return v
    return parse


def out_dir(text: str) -> str:
    """An argparse ``type`` for ``--out DIR``: refused when it names an existing non-directory."""
    from .files import check_out_dir

    try:
        return check_out_dir(text, "")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).strip()) from None


def _run_reproduce(args: argparse.Namespace) -> int:
    from .files import make_out_dir
    from .reproduce import reproduce

    why = make_out_dir(args.out)
    if why:
        print(f"offsetquad reproduce: --out: {why}", file=sys.stderr)
        return 2
    out = reproduce(args.out, quick=args.quick, progress=not args.quiet)
    rows = {(r["offset"], r["f_hz"], r["controller"]): r for r in out["rows"]
            if r["experiment"] == "sweep"}
    f = out["plan"].f_main
    print(f"table: {out['paths']['table_md']}")
    for offset in ("r1", "r2"):
        parts = []
        for name in ("C_O", "C_Z", "C_O exact"):
            row = rows.get((offset, f, name))
            if row is not None:
                parts.append(f"{name} {row['final_error_m']:.3g} m")
        if parts:
            print(f"final error, {offset}, f = {f:g} Hz: " + ", ".join(parts))
    hybrid = out["hybrid"].get("hybrid")
    if hybrid:
        print(f"hybrid cable (C_O, r1): final error {hybrid['final_error_m']:.3g} m, "
              f"{hybrid['slack_events']} slack / {hybrid['taut_events']} taut events")
    from .reproduce import chatter_markdown
    print("paper variant, Step 1's W2 from the previous sample or the estimate:")
    print(chatter_markdown(out["rows"]), end="")
    for what, why in out["unavailable"].items():
        print(f"not run ({what}): {why}")
    from .reproduce import run_count
    others = {"real-vehicle": len(out["real_vehicle"]), "waypoint": len(out["waypoint"])}
    print(f"{run_count(len(out['rows']), others)}, {len(out['paths'])} files in {args.out} "
          f"({out['runtime_s']:.1f} s)")
    return 0


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce", help="run the experiments of the paper (Fig. 3-5, Remark 7)",
        description="Runs the experiments of Section V of the paper and writes the figures "
                    "(PNG) and the comparison table (table.md, table.csv) into --out.")
    p.add_argument("--out", default="results", metavar="DIR", type=out_dir,
                   help="output directory (default: %(default)s)")
    p.add_argument("--quick", action="store_true",
                   help="12 s runs at f = 0 and 0.3 Hz only (a few seconds; numbers not final)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run_reproduce)


def _add_scenario_commands(sub) -> None:
    from . import cli_scenario

    cli_scenario.register(sub)


def _add_sweep(sub) -> None:
    from . import cli_sweep

    cli_sweep.register(sub)


COMMANDS: List[Callable] = [_add_reproduce, _add_scenario_commands, _add_sweep]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2 (the usage is
    one ``--help`` away); its subcommands' parsers are of the same class."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every command of :data:`COMMANDS`."""
    from ._version import __version__

    parser = OneLineParser(
        prog="offsetquad",
        description="Quadrotor with a load suspended from an offset: simulation and the "
                    "paper's experiments.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    sub.required = True
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``offsetquad`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
