"""Scenario trajectory types from data (issue 17): ``min_snap``, ``fourier``, ``sampled``.
Good files build the same trajectory as the Python API, survive a TOML round trip and run;
bad files are refused with ``FILE:LINE: key: message``."""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq
from offsetquad.scenario import Scenario, ScenarioError
from offsetquad.scenario.schema import ScenarioTypeError

POINTS = [[0.0, 0.0, 1.0], [1.0, 0.7, 1.4], [2.0, 0.7, 1.4], [3.0, 0.0, 1.0]]
TS = np.arange(16) * 0.25
XS = np.c_[np.cos(2 * np.pi * TS / 4), np.sin(2 * np.pi * TS / 4), 0.1 * np.cos(4 * np.pi * TS / 4)]


def _toml(v) -> str:
    return repr(np.asarray(v).tolist()) if not isinstance(v, (bool, str)) else (
        ("true" if v else "false") if isinstance(v, bool) else f'"{v}"')


def write(tmp_path, body: str):
    """A scenario whose [trajectory] table is line 3, its type line 4, its other keys from line 5 on."""
    path = tmp_path / "s.toml"
    path.write_text(f"duration = 1.0\n\n[trajectory]\n{body}\n[controller]\ntype = \"offset\"\n",
                    encoding="utf-8")
    return path


GOOD = {
    "min_snap times": ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 5, 8]",
                       lambda: oq.MinSnap(POINTS, [0, 2, 5, 8])),
    "min_snap natural": ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 5, 8]\nrest = false",
                         lambda: oq.MinSnap(POINTS, [0, 2, 5, 8], rest=False)),
    "min_snap limits": ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\nmax_speed = 1.0\nmax_acceleration = 0.6",
                        lambda: oq.MinSnap.through(POINTS, 1.0, 0.6)),
    "fourier": ('type = "fourier"\nperiod = 4.0\nmean = [0, 0, 1]\ncos = [[1, 0, 0], [0, 0, 0.1]]\n'
                "sin = [[0, 1, 0], [0, 0, 0]]",
                lambda: oq.Fourier(4.0, [0, 0, 1], [[1, 0, 0], [0, 0, 0.1]], [[0, 1, 0], [0, 0, 0]])),
    "sampled periodic": ('type = "sampled"\nt = ' + _toml(TS) + "\nx = " + _toml(XS) + "\nharmonics = 3",
                         lambda: oq.sampled_trajectory(TS, XS, harmonics=3)),
    "sampled spline": ('type = "sampled"\nt = ' + _toml(TS) + "\nx = " + _toml(XS) + "\nperiodic = false",
                       lambda: oq.sampled_trajectory(TS, XS, periodic=False)),
}


@pytest.mark.parametrize("name", list(GOOD))
def test_good_files_build_the_api_trajectory_round_trip_and_run(name, tmp_path):
    body, api = GOOD[name]
    sc = Scenario.from_toml(write(tmp_path, body))
    ours, theirs = sc.build_trajectory(), api()
    for t in (0.0, 0.3, 1.7, 3.6):
        np.testing.assert_array_equal(ours.derivatives(t), theirs.derivatives(t))
    again = tmp_path / "again.toml"
    sc.to_toml(again)
    assert Scenario.from_toml(again) == sc
    res = sc.run(duration=0.2)
    assert np.isfinite(res.load_error).all()


BAD = [
    ('type = "min_snap"\ntimes = [0, 1]', "trajectory", r"s.toml:3: trajectory.points: missing", ScenarioError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS), "", r"s.toml:3: trajectory.max_speed: missing: give times",
     ScenarioError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 5, 8]\nmax_speed = 1.0", "",
     r"s.toml:7: trajectory.max_speed: cannot be given together with 'times'", ScenarioError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 2, 8]", "",
     r"s.toml:6: trajectory.times: times\[2\] must be strictly increasing", ScenarioError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 8]", "",
     r"s.toml:6: trajectory.times: must be one per point \(4\), got 3 entries", ScenarioError),
    ('type = "min_snap"\npoints = [[0, 0, 1], [1, 0]]\ntimes = [0, 1]', "",
     r"s.toml:5: trajectory.points: must be a list of 3 numbers", ScenarioError),
    ('type = "min_snap"\npoints = "here"\ntimes = [0, 1]', "",
     r"s.toml:5: trajectory.points: must be a list of \[x, y, z\] points, got str", ScenarioTypeError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 5, 8]\nrest = 1", "",
     r"s.toml:7: trajectory.rest: must be true or false", ScenarioTypeError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\nmax_speed = 1.0\nmax_acceleration = 0\n", "",
     r"s.toml:7: trajectory.max_acceleration: must be > 0", ScenarioError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\nmax_speed = 1.0\nmax_acceleration = 1.0\nrest = false", "",
     r"s.toml:8: trajectory.rest: must be true with max_speed", ScenarioError),
    ('type = "min_snap"\npoints = [[0, 0, 1]]\ntimes = [0]', "",
     r"s.toml:5: trajectory.points: must be at least 2 points", ScenarioError),
    ('type = "min_snap"\npoints = ' + _toml(POINTS) + "\ntimes = [0, 2, 5, 8]\nradius = 3.0", "",
     r"s.toml:7: trajectory.radius: unknown key; expected one of type, points, times", ScenarioError),
    ('type = "fourier"\nperiod = 0', "", r"s.toml:5: trajectory.period: must be > 0", ScenarioError),
    ('type = "fourier"\nmean = [0, 0, 0]', "", r"s.toml:3: trajectory.period: missing", ScenarioError),
    ('type = "fourier"\nperiod = 2.0\ncos = [[1, 0, 0]]\nsin = []', "",
     r"s.toml:7: trajectory.sin: must be as many as cos \(1\), got 0 harmonics", ScenarioError),
    ('type = "fourier"\nperiod = 2.0\ncos = [[1, 0]]', "",
     r"s.toml:6: trajectory.cos: must be a list of 3 numbers", ScenarioError),
    ('type = "sampled"\nt = [0, 1, 2]\nx = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]', "",
     r"s.toml:5: trajectory.t: must have at least 8 samples, got 3", ScenarioError),
    ('type = "sampled"\nt = ' + _toml(TS) + "\nx = " + _toml(XS) + "\nharmonics = 0", "",
     r"s.toml:7: trajectory.harmonics: must be an integer in \[1,", ScenarioError),
    ('type = "sampled"\nt = ' + _toml(TS) + "\nx = " + _toml(XS[:5]), "",
     r"s.toml:5: trajectory.t: must have shape \(M,\) and x shape \(M, 3\)", ScenarioError),
    ('type = "sampled"\nt = ' + _toml(TS), "", r"s.toml:3: trajectory.x: missing", ScenarioError),
]


@pytest.mark.parametrize("body, _unused, message, kind", BAD)
def test_bad_files_name_the_file_line_and_key(body, _unused, message, kind, tmp_path):
    with pytest.raises(kind, match=message) as info:
        Scenario.from_toml(write(tmp_path, body))
    assert str(info.value).startswith(str(tmp_path / "s.toml"))
