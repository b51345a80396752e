"""Side by side: the 3-D animation before (matplotlib's PillowWriter, every frame drawn in
full and saved through ``savefig``) and now (blitting, frames straight to Pillow / ffmpeg).

``python benches/animation_speed.py [--old-commit REV] [--duration S] [--out FILE]`` renders the same
12 s paper run (30 fps, 361 frames) with both, at the old default size (480 x 400) and
at the new default (640 x 540; new code only), and prints a Markdown table of wall and CPU
times with the ratio old / new. The old module is read from git (``REV``, default
956541d, the commit before the change) into a temporary module. Not part of the package;
no test asserts a timing.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time


def _old_module(rev: str):
    src = subprocess.run(["git", "show", f"{rev}:python/offsetquad/animation.py"], check=True,
                         capture_output=True, text=True).stdout
    src = src.replace("from .files import atomic_path", "from offsetquad.files import atomic_path")
    path = os.path.join(tempfile.mkdtemp(), "animation_old.py")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(src)
    spec = importlib.util.spec_from_file_location("animation_old", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _time(fn, repeat: int):
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old-commit", default="956541d")
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", default=None, help="also write the table to this file "
                    "(benches/results/animation.md is what BENCHMARKS.md includes)")
    args = ap.parse_args(argv)
    import offsetquad as oq
    from offsetquad import animation as new

    old = _old_module(args.old_commit)
    res = oq.Scenario.paper(duration=args.duration).run(record_every=10, warn=False)
    out = tempfile.mkdtemp()
    rows = []
    small = dict(dpi=80, figsize=(6.0, 5.0), scale=2.0)
    o = _time(lambda: old.animate(res, out=os.path.join(out, "old.gif"), **small), args.repeat)
    n = _time(lambda: new.animate(res, out=os.path.join(out, "new.gif"), **small), args.repeat)
    rows.append(("GIF 480 x 400 (old default size)", o, n))
    d = _time(lambda: new.animate(res, out=os.path.join(out, "new_default.gif")), args.repeat)
    rows.append(("GIF 640 x 540 (new default), new only", None, d))
    f = _time(lambda: new.animate(res, out=os.path.join(out, "follow.gif"), camera="follow"), args.repeat)
    rows.append(("GIF 640 x 540, camera='follow', new only", None, f))
    if new._ffmpeg():
        m = _time(lambda: new.animate(res, out=os.path.join(out, "new.mp4")), args.repeat)
        rows.append(("MP4 640 x 540 (ffmpeg), new only", None, m))
    frames = int(args.duration * 30) + 1
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [f"{args.duration:g} s paper run, 30 fps ({frames} frames), median of {args.repeat}; "
             f"old = {args.old_commit}'s animation.py; {os.cpu_count()} CPUs, load average {load}", "",
             "| animation | old wall [s] | old CPU [s] | new wall [s] | new CPU [s] | old / new (CPU) |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, o, n in rows:
        if o is None:
            lines.append(f"| {name} | | | {n[0]:.1f} | {n[1]:.1f} | |")
        else:
            lines.append(f"| {name} | {o[0]:.1f} | {o[1]:.1f} | {n[0]:.1f} | {n[1]:.1f} | {o[1] / n[1]:.1f}x |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
