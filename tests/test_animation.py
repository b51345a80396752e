"""The 3-D animation: a small GIF with several distinct frames, the clear error for .mp4
without ffmpeg, and the `animate` command on a saved result."""

from __future__ import annotations

import os

import numpy as np
import pytest
from PIL import Image

import offsetquad as oq
from offsetquad import animation, cli_scenario
from offsetquad.scenario import Scenario, save_result


@pytest.fixture(scope="module")
def result():
    return Scenario.paper(duration=2.0).run(record_every=10)


def test_writes_a_gif_with_several_frames(result, tmp_path):
    out = animation.animate(result, out=tmp_path / "run.gif", fps=4, speed=1.0, dpi=50)
    assert out == str(tmp_path / "run.gif")
    assert os.path.getsize(out) > 10_000
    with Image.open(out) as im:
        assert im.n_frames == 9                     # 0, 0.25, ..., 2 s
        frames = []
        for k in (0, im.n_frames - 1):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=float))
    assert np.abs(frames[0] - frames[1]).mean() > 0.1   # the system moved


def test_window_and_geometry(result, tmp_path):
    out = animation.animate(result, out=tmp_path / "w.gif", fps=2, start=0.5, end=1.5, dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 3
    x_l, x_q, R = animation.system_geometry(result.params, result.states, result.mode)
    np.testing.assert_allclose(x_q, result.quad_position, atol=1e-12)
    np.testing.assert_allclose(x_l, result.x_load)


def test_mp4_without_ffmpeg_is_a_clear_error(result, tmp_path, monkeypatch):
    monkeypatch.setattr(animation.shutil, "which", lambda name: None)
    monkeypatch.setattr(animation.mpl_animation.writers, "is_available", lambda name: False)
    with pytest.raises(RuntimeError, match="needs ffmpeg"):
        animation.animate(result, out=tmp_path / "x.mp4")
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        animation.animate(result, out=tmp_path / "x.avi")
    with pytest.raises(ValueError, match="params"):
        animation.animate(oq.SimResult(**{k: getattr(result, k) for k in (
            "t", "states", "thrust", "moment", "tension", "desired", "load_error", "mode")}),
            out=tmp_path / "y.gif")


def test_animate_command(result, tmp_path, capsys):
    npz = save_result(tmp_path / "result.npz", result)
    gif = tmp_path / "cli.gif"
    rc = cli_scenario.main(["animate", npz, "--out", str(gif), "--fps", "2", "--dpi", "40",
                            "--quiet"])
    assert rc == 0 and gif.exists() and "animation:" in capsys.readouterr().out
    assert cli_scenario.main(["animate", str(tmp_path / "none.npz"), "--out", str(gif),
                              "--quiet"]) == 2


# --- issue 18.5: blitting, size, follow camera, MP4 pipe, MuJoCo replay ------------------

def test_blitted_frames_leave_nothing_behind(result):
    """A frame drawn again at the same instant after another one is the same image: the
    background restored under the moving artists holds nothing of the previous frame."""
    a, b, a2 = animation.frames(result, times=[0.3, 1.7, 0.3])
    assert a.shape == (540, 640, 3)                    # the default size
    assert np.abs(a.astype(int) - b).mean() > 0.1      # the system moved
    assert np.array_equal(a, a2)


def test_title_is_inside_the_frame_and_follow_camera_centres_the_vehicle(result, monkeypatch):
    r = animation.FrameRenderer(result.params, ((0, 1), (0, 1), (0, 1)), title="x" * 60, blit=True)
    r.rgb()
    box = r.fig.texts[0].get_window_extent(r.canvas.get_renderer())
    assert box.y1 <= r.fig.bbox.y1 and box.x0 >= 0 and box.x1 <= r.fig.bbox.x1
    _, x_q, _ = animation.system_geometry(result.params, result.states, result.mode)
    # The limits the follow camera sets at sample 5 (recorded from the renderer's public
    # set_limits): a cube of side 2 view around x_Q, lowered by half the cable length (0.5 m).
    seen = []
    set_limits = animation.FrameRenderer.set_limits
    monkeypatch.setattr(animation.FrameRenderer, "set_limits",
                        lambda self, lim: (seen.append(lim), set_limits(self, lim))[1])
    animation.frames(result, times=[result.t[5]], camera="follow", view=1.5, dpi=20)
    monkeypatch.undo()
    assert result.params.cable_length == 1.0
    lim = seen[-1]                     # after the renderer's initial (fixed) limits
    assert np.allclose([np.mean(v) for v in lim[:2]], x_q[5, :2])
    assert np.isclose(np.mean(lim[2]), x_q[5, 2] - 0.5) and all(np.isclose(v[1] - v[0], 3.0) for v in lim)
    fixed, follow = (animation.frames(result, times=[1.0], camera=c)[0] for c in ("fixed", "follow"))
    assert np.abs(fixed.astype(int) - follow).mean() > 1.0
    with pytest.raises(ValueError, match="camera"):
        animation.animate(result, out="x.gif", camera="orbit")


def test_mp4_frames_are_piped_to_ffmpeg(result, tmp_path, monkeypatch):
    """A stand-in ffmpeg on the PATH records its arguments and the bytes it receives: every
    frame arrives whole as rgb24 of the announced size."""
    import sys

    fake = tmp_path / "bin" / "ffmpeg"
    fake.parent.mkdir()
    fake.write_text(f"#!{sys.executable}\n"
                    "import sys, json\n"
                    "data = sys.stdin.buffer.read()\n"
                    "open(sys.argv[-1], 'wb').write(b'mp4')\n"
                    f"open({str(tmp_path / 'log.json')!r}, 'w').write(json.dumps([sys.argv[1:], len(data)]))\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setattr(animation.mpl_animation.writers, "is_available", lambda name: False)
    out = animation.animate(result, out=tmp_path / "run.mp4", fps=5, dpi=50, figsize=(4.0, 3.0))
    import json

    args, size = json.loads((tmp_path / "log.json").read_text())
    assert open(out, "rb").read() == b"mp4"
    w, h = (int(v) for v in args[args.index("-s") + 1].split("x"))
    assert (w, h) == (200, 150) and args[args.index("-pix_fmt") + 1] == "rgb24"
    assert size == 11 * w * h * 3                     # 0, 0.2, ..., 2 s: 11 frames


def test_mujoco_replay_poses_are_the_recorded_states(result):
    mujoco = pytest.importorskip("mujoco")
    from offsetquad import mjcf

    model, t, qpos = mjcf.replay(result.params, result, every=3)
    assert np.array_equal(t, result.t[::3]) and qpos.shape == (len(t), model.nq)
    data = mujoco.MjData(model)
    back = []
    for pose in qpos:                  # through the public reader, one pose at a time
        data.qpos[:], data.qvel[:] = pose, 0.0
        back.append(mjcf.from_mujoco(result.params, model, data))
    back = np.array(back)
    # Positions and attitudes round-trip through quaternions (a few ulp of O(1) values).
    np.testing.assert_allclose(back[:, 0:3], result.states[::3, 0:3], atol=1e-12)
    np.testing.assert_allclose(back[:, 6:9], result.states[::3, 6:9], atol=1e-12)
    np.testing.assert_allclose(back[:, 12:21], result.states[::3, 12:21], atol=1e-12)
    # The visual geoms change no mass, inertia or step.
    plain = mjcf.build_model(result.params)
    assert np.array_equal(plain.body_mass, model.body_mass)
    assert np.array_equal(plain.body_inertia, model.body_inertia)
    steps = []
    for m in (plain, model):
        d = mujoco.MjData(m)
        mjcf.to_mujoco(result.params, m, d, result.states[0])
        mjcf.apply_input(result.params, m, d, 6.0, [0.01, 0.0, 0.0])
        for _ in range(20):
            mujoco.mj_step(m, d)
        steps.append(d.qpos.copy())
    assert np.array_equal(*steps)


def test_mujoco_renders_the_replay_headless(result, tmp_path):
    """In a child with MUJOCO_GL=egl (osmesa as a second try): two frames that differ and
    both show the vehicle (pixels of its blue body; the floor is grey, the sky black)."""
    pytest.importorskip("mujoco")
    import subprocess
    import sys

    npz = save_result(tmp_path / "r.npz", result)
    code = ("import numpy as np, offsetquad as oq\n"
            "from offsetquad import mjcf\n"
            f"res = oq.load_result({npz!r})\n"
            "a, b = mjcf.render(res.params, res, times=[0.2, 1.8], width=160, height=120)\n"
            "blue = lambda x: int(((x[..., 2].astype(int) - x[..., 0]) > 40).sum())\n"
            "print(a.shape, float(np.abs(a.astype(int) - b).mean()), min(blue(a), blue(b)))\n")
    errors = []
    for gl in ("egl", "osmesa"):
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                              env={**os.environ, "MUJOCO_GL": gl})
        if proc.returncode == 0:
            shape, diff, dark = proc.stdout.strip().rsplit(" ", 2)
            assert shape == "(120, 160, 3)" and float(diff) > 0.1 and int(dark) >= 2
            return
        errors.append(f"{gl}: {proc.stderr.strip().splitlines()[-1:]}")
    pytest.skip(f"no headless OpenGL for MuJoCo here ({'; '.join(errors)}); the replay data path is tested above")
