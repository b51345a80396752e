"""Writes the figures of the API pages that ``offsetquad reproduce`` does not make:
the overview dashboard, the tension plot of a hybrid run, a follow-camera animation frame,
the Gymnasium env's ``render()`` frame and a MuJoCo replay frame (the last only where MuJoCo
can render headless).

    MUJOCO_GL=egl python docs/make_figures.py
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

import offsetquad as oq
from offsetquad import animation, plotting

OUT = pathlib.Path(__file__).resolve().parent / "figures"


def _env_render(path: pathlib.Path) -> None:
    """The README's ``env.render()`` example: 1.5 s of the residual env with zero actions."""
    import gymnasium as gym
    from PIL import Image

    import offsetquad.envs  # noqa: F401  (registers the env)

    env = gym.make("OffsetQuadLoad-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(150):
        env.step(np.zeros(4, dtype=np.float32))
    Image.fromarray(env.render()).save(path)
    env.close()


def main() -> None:
    import matplotlib.pyplot as plt
    from PIL import Image

    p = oq.Params.paper()
    circle = oq.Circle(3.0, 0.3)
    res = oq.simulate(p, oq.OffsetController(p, circle), duration=20.0, cable="hybrid",
                      thrust_limits=(0.0, 12.0), record_every=10, diagnostics=True, warn=False)
    plt.close(plotting.plot_overview(res, thrust_limits=(0.0, 12.0), save=OUT / "overview.png",
                                     title="C_O, r1, f = 0.3 Hz, hybrid cable, thrust in [0, 12] N"))
    plt.close(plotting.plot_tension(res, save=OUT / "tension_events.png"))
    frame = animation.frames(res, times=[2.0], camera="follow",
                             title="C_O, r1, f = 0.3 Hz (camera='follow')")[0]
    Image.fromarray(frame).save(OUT / "animation_follow.png")
    _env_render(OUT / "env_render.png")
    try:
        from PIL import ImageDraw

        from offsetquad import mjcf

        times = [1.0, 4.0]
        img = Image.fromarray(np.hstack(mjcf.render(p, res, times=times, width=400, height=300)))
        draw = ImageDraw.Draw(img)
        for i, ti in enumerate(times):   # which instant each half shows
            draw.text((400 * i + 10, 8), f"MuJoCo replay, t = {ti:g} s", fill=(255, 255, 255))
        img.save(OUT / "mujoco_replay.png")
    except Exception as exc:  # no OpenGL context: keep the committed image
        print(f"MuJoCo frame not rendered ({type(exc).__name__}: {exc}); set MUJOCO_GL=egl")
    print("figures written to", os.path.relpath(OUT))


if __name__ == "__main__":
    main()
