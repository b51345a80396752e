"""Running a scenario file.

``examples/scenarios/paper_circle.toml`` describes the paper's main experiment in full
(parameters, gains, trajectory, controller, cable, initial state, duration, step).
This script reads it, runs it, changes it in code (the offset of Remark 7 and the
zero-offset controller), writes the changed scenario back as TOML and saves each result
as ``.npz``; ``offsetquad simulate FILE.toml --out DIR`` does the same from the shell.

    python examples/scenario_run.py [--quick] [--out DIR]
"""

import argparse
import os
import tempfile

import offsetquad as oq
from offsetquad.scenario import Scenario, load_result, save_result

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", default=bool(os.environ.get("OFFSETQUAD_QUICK")))
    ap.add_argument("--out", default=None, help="output directory (default: a temporary one)")
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="offsetquad-scenarios-")
    os.makedirs(out, exist_ok=True)

    base = Scenario.from_toml(os.path.join(HERE, "scenarios", "paper_circle.toml"))
    if args.quick:
        base = base.replace(duration=12.0)
    print(f"{base.name}: {base.duration:g} s at dt = {base.dt:g} s, "
          f"controller {base.controller}, trajectory {base.trajectory}")
    print("identical to the built-in Scenario.paper():",
          base.replace(duration=40.0) == Scenario.paper())

    variants = {
        "paper_circle": base,
        "remark7_r2": base.replace(params=base.params.replace(offset=(0.0, 0.0, -0.05)),
                                   name="Remark 7 (r2), C_O"),
        "zero_offset": base.replace(controller={"type": "zero_offset"}, name="C_Z, r1"),
    }
    for key, sc in variants.items():
        res = sc.run()
        path = save_result(os.path.join(out, key + ".npz"), res, scenario=sc)
        sc.to_toml(os.path.join(out, key + ".toml"))
        back = load_result(path)
        print(f"{sc.name:22s} final error {res.final_error:.4f} m -> {path} "
              f"(reloaded: {back.final_error:.4f} m, scenario {back.scenario.name!r})")
    print(f"the scenarios as TOML are next to the results in {out}; run one with\n"
          f"  offsetquad simulate {os.path.join(out, 'remark7_r2.toml')} --out {os.path.join(out, 'r2')}")
    assert isinstance(res, oq.SimResult)


if __name__ == "__main__":
    main()
