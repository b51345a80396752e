"""Scenario files: the paper's experiments as data, checked with the key and the line of
every mistake, written back losslessly, and run exactly as oq.simulate runs them."""

from __future__ import annotations

import os

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import cli_scenario
from offsetquad.scenario import Scenario, ScenarioError, key_lines, load_result, save_result

EXAMPLE = os.path.join(os.path.dirname(__file__), os.pardir, "examples", "scenarios",
                       "paper_circle.toml")


def test_builtins_are_the_paper_experiments():
    """Each shipped file is the experiment Scenario.paper builds (control.md §5)."""
    expected = {
        "paper_circle": Scenario.paper(),
        "paper_circle_zero_offset": Scenario.paper(controller="zero_offset"),
        "paper_hover": Scenario.paper(frequency=0.0),
        "remark7_r2": Scenario.paper(offset="r2"),
        "paper_circle_exact": Scenario.paper(variant="exact"),
    }
    assert set(Scenario.builtins()) == set(expected)
    for name, sc in expected.items():
        b = Scenario.builtin(name)
        assert b.replace(name=sc.name) == sc, name
    assert Scenario.from_toml(EXAMPLE) == Scenario.paper()
    p = Scenario.paper().params
    assert p == oq.Params.paper()
    assert Scenario.paper(variant="exact").gains == oq.Gains.exact()


@pytest.mark.parametrize("sc", [
    Scenario.paper(),
    Scenario.paper(controller="C_Z", offset=(0.01, -0.02, -0.03), frequency=0.15, duration=3.0),
    Scenario(trajectory={"type": "lissajous", "amplitude": [1.0, 0.5, 0.25]},
             initial_state={"type": "hover", "x_load": [0.1, 0.2, 0.3], "yaw": 0.5},
             controller={"type": "offset", "hold_compensation": True,
                         "model": {"load_mass": 0.1}},
             gains=oq.Gains(kq=20.0), description="a \"quoted\" description", record_every=5),
    Scenario(trajectory={"type": "hover", "point": [1.0, 2.0, 3.0]},
             initial_state={"type": "state", "x_load": [-1, -1, 1], "q": [-1, 0, 0],
                            "euler_deg": [30, 0, 0]},
             params=oq.Params(inertia=[[2e-3, 1e-4, 0], [1e-4, 2e-3, 0], [0, 0, 4e-4]])),
])
def test_toml_round_trip_is_lossless(sc, tmp_path):
    path = tmp_path / "s.toml"
    text = sc.to_toml(path)
    assert path.read_text() == text
    back = Scenario.from_toml(path)
    assert back == sc
    assert back.source == str(path)


BAD = [
    # (file text, dotted key, line)
    ('name = "x"\nduration = 10\n\n[params]\ncable_length = -1.0\n', "params.cable_length", 5),
    ("durration = 3\n", "durration", 1),
    ('[trajectory]\ntype = "circle"\nradius = -2\n', "trajectory.radius", 3),
    ('[trajectory]\ntype = "hover"\nradius = 2\n', "trajectory.radius", 3),
    ('[trajectory]\ntype = "spiral"\n', "trajectory.type", 2),
    ('[controller]\ntype = "zero_offset"\nvariant = "paper"\n', "controller.variant", 3),
    ('[controller]\nvariant = "exct"\n', "controller.variant", 2),
    ("dt = 0.1\nduration = 0.01\n", "dt", 1),
    ('# comment\n[initial_state]\ntype = "state"\nq = [1, 1, 0]\n', "initial_state.q", 4),
    ('[gains]\nkx = [1, 2]\n', "gains.kx", 2),
    ("[params]\ninertia = [\n  1.0,\n  2.0,\n]\nfoo = 1\n", "params.foo", 6),
    ('cable = "slack"\n', "cable", 1),
    ("[controller.model]\nquad_mass = -1\n", "controller.model.quad_mass", 2),
    ("[controller]\nmodel = { quad_mass = -1 }\n", "controller.model.quad_mass", 2),
    ("record_every = 1.5\n", "record_every", 1),
    ("params = 3\n", "params", 1),
    ('[initial_state]\ntype = "hover"\nx_load = [0, 0]\n', "initial_state.x_load", 3),
    ('[initial_state]\ntype = "state"\nvalues = [0, 0]\n', "initial_state.values", 3),
    ('name = """two\nlines"""\n[gains]\n"kq" = "high"\n', "gains.kq", 4),
]


@pytest.mark.parametrize("text,key,line", BAD)
def test_errors_name_the_key_and_the_line(text, key, line):
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml_string(text, source="bad.toml")
    err = info.value
    assert (err.key, err.line) == (key, line), str(err)
    assert str(err).startswith(f"bad.toml:{line}: {key}: ")
    assert isinstance(err, ValueError)


def test_toml_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nduration = = 3\n')
    with pytest.raises(ScenarioError, match=r"broken.toml:2: not valid TOML"):
        Scenario.from_toml(path)


def test_key_lines_follow_tables_and_skip_strings():
    text = '[a]\nx = 1\ns = """\ny = 2\n"""\n[a.b]\n"q.r" = 3\narr = [\n  1,\n]\nz = 4\n'
    lines = key_lines(text)
    assert lines[("a", "x")] == 2 and ("a", "y") not in lines
    assert lines[("a", "b")] == 6 and lines[("a", "b", "q.r")] == 7 and lines[("a", "b", "z")] == 11


def test_construction_in_code_is_checked_too():
    with pytest.raises(ScenarioError, match=r"^trajectory.frequency: "):
        Scenario(trajectory={"type": "circle", "frequency": -1.0})
    with pytest.raises(ScenarioError, match=r"^duration: "):
        Scenario.paper(duration=0.0)
    with pytest.raises(ScenarioError, match="controller.type"):
        Scenario.paper(controller="pid")


def test_run_is_oq_simulate_of_the_same_pieces():
    """A scenario run is exactly the run written out by hand (bit for bit)."""
    sc = Scenario.paper(frequency=0.2, offset="r2", duration=2.0)
    res = sc.run()
    p = oq.Params.paper().replace(offset=(0.0, 0.0, -0.05))
    ref = oq.simulate(p, oq.OffsetController(p, oq.Circle(3.0, 0.2)), duration=2.0, dt=1e-3)
    np.testing.assert_array_equal(res.states, ref.states)
    np.testing.assert_array_equal(res.thrust, ref.thrust)
    short = sc.run(duration=0.5, record_every=10)
    assert len(short.t) == 51 and short.t[-1] == pytest.approx(0.5)
    with pytest.raises(TypeError, match="unexpected keyword"):
        sc.run(frequency=0.1)


def test_variant_and_cable_pass_through():
    """variant="exact" and cable="hybrid" reach the controller and simulate: a build that
    lacks them refuses with ValueError, one that has them runs."""
    for sc in (Scenario.builtin("paper_circle_exact").replace(duration=0.2),
               Scenario.paper(cable="hybrid", duration=0.2)):
        try:
            res = sc.run()
        except ValueError as exc:
            assert "exact" in str(exc) or "hybrid" in str(exc)
        else:
            assert np.isfinite(res.states).all()


def test_initial_state_kinds():
    p = oq.Params.paper()
    hover = Scenario(initial_state={"type": "hover", "x_load": [1, 2, 3], "yaw": 0.2})
    np.testing.assert_array_equal(hover.build_initial_state(), oq.hover_state(p, (1, 2, 3), 0.2))
    paper = Scenario(initial_state={"type": "state", "x_load": [-1, -1, 1], "q": [-1, 0, 0],
                                    "euler_deg": [30.0, 0.0, 0.0]})
    np.testing.assert_allclose(paper.build_initial_state(), oq.paper_initial_state(), atol=1e-15)
    values = Scenario(initial_state={"type": "state",
                                     "values": oq.paper_initial_state().tolist()})
    np.testing.assert_array_equal(values.build_initial_state(), oq.paper_initial_state())


def test_results_round_trip_through_npz(tmp_path):
    sc = Scenario.paper(duration=1.0)
    res = sc.run(record_every=10)
    path = save_result(tmp_path / "r.npz", res, scenario=sc)
    back = load_result(path)
    for k in ("t", "states", "thrust", "moment", "tension", "desired", "load_error", "mode"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    assert back.params == sc.params and back.scenario == sc.replace()
    assert back.final_error == res.final_error
    np.testing.assert_array_equal(back.quad_position, res.quad_position)


def test_cli_simulate_writes_result_scenario_and_plots(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli_scenario.main(["simulate", EXAMPLE, "--duration", "1.5", "--out", str(out), "--quiet"])
    assert rc == 0
    names = set(os.listdir(out))
    assert {"result.npz", "scenario.toml"} <= names
    assert any(n.endswith(".png") for n in names)
    assert Scenario.from_toml(out / "scenario.toml") == Scenario.paper(duration=1.5)
    assert load_result(out / "result.npz").t[-1] == pytest.approx(1.5)
    assert "final error" in capsys.readouterr().out


def test_cli_simulate_reports_bad_files_with_the_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[trajectory]\nradius = "three"\n')
    assert cli_scenario.main(["simulate", str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert f"{bad}:3: trajectory.radius:" in capsys.readouterr().err
    assert cli_scenario.main(["simulate", "--list"]) == 0
    assert "paper_circle" in capsys.readouterr().out
