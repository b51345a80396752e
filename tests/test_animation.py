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
