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


def test_cli_simulate_prints_the_runs_warnings(tmp_path, capsys):
    """The paper's run chatters from 2.5 s and commands negative thrust at once: both show."""
    rc = cli_scenario.main(["simulate", EXAMPLE, "--duration", "3", "--out", str(tmp_path), "--quiet",
                            "--no-plots"])
    out = capsys.readouterr().out
    assert rc == 0
    warnings = Scenario.from_toml(EXAMPLE).run(duration=3.0).warnings
    assert warnings, "the paper run has warnings"
    for w in warnings:
        assert f"warning: {w}" in out
    assert "alternated" in out and "negative" in out


def test_cli_simulate_reports_bad_files_with_the_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[trajectory]\ntype = "circle"\nradius = "three"\n')
    assert cli_scenario.main(["simulate", str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert f"{bad}:4: trajectory.radius:" in capsys.readouterr().err
    assert cli_scenario.main(["simulate", "--list"]) == 0
    assert "paper_circle" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------
# Issue 13, class 3 (TOML) and 7: no silent casts, no tracebacks on bad files.
# Class search: every check in the schema, `grep -n "_real\|_vec3\|_count\|_positive\|
# _native\|_matrix3\|_boolean\|_string\|_choice" python/offsetquad/scenario/schema.py`; every
# number/vector key of every table is listed in NUMBER_KEYS and tried with each bad value.
# ---------------------------------------------------------------------------------------

from offsetquad.scenario import MAX_FILE_BYTES  # noqa: E402

# (table header lines, key, a vector key?)
_HOVER = "[initial_state]\ntype = 'hover'\n"
_STATE = "[initial_state]\ntype = 'state'\n"
_SLACK = "[initial_state]\ntype = 'state'\nmode = 'slack'\n"
NUMBER_KEYS = (
    [("", k, False) for k in ("duration", "dt", "record_every")]
    + [("[params]\n", k, k in ("inertia", "offset")) for k in
       ("quad_mass", "load_mass", "inertia", "cable_length", "offset", "gravity")]
    + [("[controller]\ntype = 'offset'\n[controller.model]\n", k, k in ("inertia", "offset"))
       for k in ("quad_mass", "load_mass", "inertia", "cable_length", "offset", "gravity")]
    + [("[gains]\n", k, k in ("kx", "kv")) for k in ("kx", "kv", "kq", "kw", "kR", "kOmega", "eps")]
    + [("[trajectory]\ntype = 'circle'\n", k, False) for k in ("radius", "frequency", "height")]
    + [("[trajectory]\ntype = 'hover'\n", "point", True)]
    + [("[trajectory]\ntype = 'lissajous'\n", k, True) for k in ("center", "amplitude", "frequency", "phase")]
    + [(_HOVER, "x_load", True), (_HOVER, "yaw", False)]
    + [(_STATE, k, True) for k in ("x_load", "v_load", "q", "omega", "R", "Omega", "euler_deg", "values")]
    + [(_SLACK, k, True) for k in ("x_quad", "v_quad")]
)
BAD_SCALARS = ["true", "false", '"1.0"', "[1.0]", "{a = 1}", "1979-05-27"]
BAD_VECTORS = ["true", '"1.0"', "[true, 0.0, 0.0]", '["0", 0.0, 0.0]', "[[true], 0.0, 0.0]", "{a = 1}"]


@pytest.mark.parametrize("header, key, vector", NUMBER_KEYS,
                         ids=[f"{h.splitlines()[0] if h else 'top'}.{k}" for h, k, _ in NUMBER_KEYS])
def test_a_bool_or_string_where_a_number_is_expected_is_a_type_error(header, key, vector):
    table = [ln for ln in header.splitlines() if ln.startswith("[")]
    dotted = (table[-1].strip("[]") + "." if table else "") + key
    line = len(header.splitlines()) + 1
    tried = 0
    for bad in (BAD_VECTORS if vector else BAD_SCALARS):
        if key == "values" and bad.startswith("["):
            bad = "[" + ", ".join([bad[1:-1].split(",")[0]] * 24) + "]"
        if key == "R" and bad.startswith("[["):          # a matrix with a bool in it
            bad = "[[true, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"
        with pytest.raises(ScenarioError) as info:
            Scenario.from_toml_string(header + f"{key} = {bad}\n", source="s.toml")
        exc = info.value
        assert str(exc).startswith(f"s.toml:{line}: {dotted}:"), (bad, str(exc))
        if bad != "[1.0]" and "{" not in bad:   # a list or table in place of a number: wrong type too
            assert isinstance(exc, TypeError), (bad, str(exc))
        tried += 1
    assert tried == 6


@pytest.mark.parametrize("text, key", [
    ("record_every = %d" % 10 ** 30, "record_every"),
    ("duration = %d" % 10 ** 400, "duration"),
    ("[params]\nquad_mass = %d" % 10 ** 30, "params.quad_mass"),
    ("[gains]\nkx = [%d, 1, 1]" % 10 ** 500, "gains.kx"),
    ("duration = 1e9\ndt = 1e-6", "duration"),                     # 1e15 steps
    ("duration = 1e5\ndt = 1e-4", "record_every"),                 # 1e9 samples
])
def test_huge_numbers_are_refused_with_the_key(text, key):
    with pytest.raises(ScenarioError, match=key) as info:
        Scenario.from_toml_string(text + "\n", source="h.toml")
    assert str(info.value).startswith("h.toml:") and len(str(info.value)) < 400


def test_files_that_are_not_scenarios_are_refused_with_the_file_and_line(tmp_path):
    import tracemalloc

    cases = {
        "latin1.toml": "name = 'caf\xe9'\n".encode("latin-1"),
        "deep.toml": b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n",
        "deep_tables.toml": b"x = " + b"{a = " * 400 + b"1" + b"}" * 400 + b"\n",
        "big.toml": b'name = "' + b"a" * (MAX_FILE_BYTES + 10) + b'"\n',
        "nul.toml": b"name = 'a\x00'\n",
        "binary.toml": bytes(range(256)) * 4,
    }
    for name, raw in cases.items():
        path = tmp_path / name
        path.write_bytes(raw)
        with pytest.raises(ScenarioError) as info:
            Scenario.from_toml(path)
        assert str(info.value).startswith(str(path)), (name, str(info.value)[:200])
    with pytest.raises(ScenarioError, match=r"latin1.toml:1: not UTF-8"):
        Scenario.from_toml(tmp_path / "latin1.toml")
    with pytest.raises(ScenarioError, match="is a directory"):
        Scenario.from_toml(tmp_path)
    # The line-number map costs O(line length) memory, not 120 bytes per character: a
    # one-line file just under the limit stays below 20 bytes per character of peak.
    text = 'name = "' + "a" * (MAX_FILE_BYTES - 20) + '"\n'
    tracemalloc.start()
    key_lines(text)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20 * len(text), f"key_lines peak {peak / 1e6:.1f} MB for {len(text) / 1e6:.1f} MB"


def _simulate(args, capsys):
    from offsetquad import cli

    try:
        status = cli.main(["simulate", *args, "--quiet"])
    except SystemExit as exc:      # argparse refuses an argument
        status = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    return status, [ln for ln in err if not ln.startswith("usage:") and not ln.startswith("  ")]


def test_cli_bad_inputs_exit_2_with_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    """Every bad input of simulate/animate: exit 2, one line naming the file/line/key or the
    argument, no output folder created, no simulation started."""
    monkeypatch.chdir(tmp_path)
    ran = []
    monkeypatch.setattr(Scenario, "run", lambda self, **kw: ran.append(1))
    files = {"latin1.toml": "name = 'caf\xe9'\n".encode("latin-1"),
             "kx.toml": b"[gains]\nkx = true\n",
             "deep.toml": b"x = " + b"[" * 3000 + b"]" * 3000 + b"\n",
             "huge.toml": b"record_every = 1" + b"0" * 40 + b"\n"}
    for name, raw in files.items():
        (tmp_path / name).write_bytes(raw)
    (tmp_path / "afile").write_text("x")
    cases = [
        (["latin1.toml"], "latin1.toml:1"), (["kx.toml"], "kx.toml:2: gains.kx"),
        (["deep.toml"], "deep.toml"), (["huge.toml"], "huge.toml:1: record_every"),
        (["missing.toml"], "missing.toml"), (["no_such_builtin"], "no_such_builtin"),
        (["paper_circle", "--out", "afile"], "not a directory"),
        (["paper_circle", "--fps", "0", "--animate"], "--fps"),
        (["paper_circle", "--fps", "10" * 30], "--fps"),
        (["paper_circle", "--speed", "nan"], "--speed"),
        (["paper_circle", "--speed", "-1"], "--speed"),
        (["paper_circle", "--duration", "inf"], "--duration"),
        (["paper_circle", "--dt", "0"], "--dt"),
        (["paper_circle", "--duration", "1e8", "--dt", "1e-3"], "duration"),
    ]
    for args, where in cases:
        status, err = _simulate(args + ["--out", "o"] if "--out" not in args else args, capsys)
        assert status == 2, (args, status, err)
        assert len(err) == 1 and where in err[0], (args, err)
    assert not ran and not (tmp_path / "o").exists()


def test_animate_refuses_bad_results_and_arguments_with_exit_2(tmp_path, capsys):
    from offsetquad import cli

    sc = Scenario.paper(duration=0.2)
    res = sc.run()
    good = save_result(tmp_path / "r.npz", res, scenario=sc)
    with np.load(good) as z:
        data = {k: z[k] for k in z.files}
    bad_files = {"nan.npz": {**data, "states": np.where(np.arange(24) == 3, np.nan, data["states"])},
                 "fe.npz": {**data, "final_error": np.zeros(3)}}
    for name, d in bad_files.items():
        np.savez(tmp_path / name, **d)
    cases = [([str(tmp_path / "nan.npz"), "--out", str(tmp_path / "a.gif")], "non-finite"),
             ([str(tmp_path / "fe.npz"), "--out", str(tmp_path / "a.gif")], "final_error"),
             ([good, "--out", str(tmp_path / "a.txt")], "--out"),
             ([good, "--out", str(tmp_path)], "--out"),
             ([good, "--out", str(tmp_path / "a.gif"), "--fps", "0"], "--fps"),
             ([good, "--out", str(tmp_path / "a.gif"), "--dpi", "-3"], "--dpi"),
             ([good, "--out", str(tmp_path / "a.gif"), "--start", "nan"], "--start"),
             ([good, "--out", str(tmp_path / "a.gif"), "--speed", "1e-9"], "frames")]
    for args, where in cases:
        try:
            status = cli.main(["animate", *args, "--quiet"])
        except SystemExit as exc:
            status = exc.code
        err = [ln for ln in capsys.readouterr().err.strip().splitlines()
               if not ln.startswith(("usage:", "  "))]
        assert status == 2 and len(err) == 1 and where in err[0], (args, status, err)
    assert not (tmp_path / "a.gif").exists()


# -- every option reachable (issue 18.3) ---------------------------------------------------
# Search for the run options of oq.simulate and the controller keywords that a scenario
# could not set: ``grep -n "def simulate\|def __new__" python/offsetquad/sim.py
# python/offsetquad/_core.pyi`` against the keys of scenario/schema.py (_TOP, _CONTROLLERS).

def test_run_options_reach_simulate():
    text = ('thrust_limits = [0.0, 12.0]\nrestitution = 0.5\nenvelope = 2.5\nduration = 3.0\n'
            'cable = "hybrid"\nrecord_every = 10\n[trajectory]\ntype = "circle"\n')
    sc = Scenario.from_toml_string(text)
    assert (sc.thrust_limits, sc.restitution, sc.envelope) == ((0.0, 12.0), 0.5, 2.5)
    assert Scenario.from_toml_string(sc.to_toml()) == sc
    res = sc.run(warn=False, envelope=1e4)
    assert res.saturated_steps > 0 and res.thrust.max() <= 12.0 and res.thrust.min() >= 0.0
    assert res.t[1] - res.t[0] == pytest.approx(0.01, rel=1e-12)
    ref = oq.simulate(sc.params, sc.build_controller(), duration=3.0, cable="hybrid", record_every=10,
                      thrust_limits=(0.0, 12.0), restitution=0.5, warn=False)
    np.testing.assert_array_equal(res.states, ref.states)       # restitution reached simulate
    with pytest.raises(oq.DivergenceError):                      # the envelope of 2.5 m is left
        sc.run(warn=False)


def test_run_options_are_omitted_at_their_defaults():
    d = Scenario.paper().to_dict()
    assert not {"thrust_limits", "restitution", "envelope"} & set(d)   # sweep run ids unchanged


@pytest.mark.parametrize("text,key", [
    ("thrust_limits = [5.0, 1.0]\n", "thrust_limits"),
    ("thrust_limits = [5.0]\n", "thrust_limits"),
    ("thrust_limits = 5.0\n", "thrust_limits"),
    ("restitution = 1.5\n", "restitution"),
    ("envelope = 0.0\n", "envelope"),
    ('[controller]\ntype = "zero_offset"\nw2 = "later"\n', "controller.w2"),
    ('[trajectory]\nradius = 2.0\n', "trajectory.type"),
])
def test_bad_run_options_name_the_key(text, key):
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml_string(text, source="bad.toml")
    assert info.value.key == key


@pytest.mark.parametrize("kind", ["offset", "zero_offset"])
def test_w2_and_hold_compensation_reach_every_controller(kind):
    sc = Scenario.from_toml_string(f'[controller]\ntype = "{kind}"\nw2 = "estimate"\nhold_compensation = true\n')
    c = sc.build_controller()
    assert (c.w2, c.hold_compensation) == ("estimate", True)
    c = Scenario.from_toml_string(f'[controller]\ntype = "{kind}"\nhold_compensation = false\n').build_controller()
    assert (c.w2, c.hold_compensation) == ("previous", False)


def test_hover_starts_at_the_reference_start():
    lis = {"type": "lissajous", "center": [1.0, 2.0, 3.0], "amplitude": [1.0, 1.0, 0.0],
           "frequency": [0.2, 0.4, 0.0], "phase": [0.5, 0.0, 0.0]}
    sc = Scenario(trajectory=lis, initial_state={"type": "hover"})
    start = np.asarray(sc.build_trajectory().position(0.0))
    assert np.linalg.norm(start - [1.0, 2.0, 3.0]) > 0.4          # not the origin, not the center
    s = sc.build_initial_state()
    np.testing.assert_array_equal(s, oq.hover_state(sc.params, start.tolist(), 0.0))
    assert "x_load" not in sc.to_dict()["initial_state"]           # follows a new trajectory
    moved = sc.replace(trajectory={"type": "hover", "point": [4.0, 5.0, 6.0]})
    np.testing.assert_array_equal(moved.build_initial_state()[:3], [4.0, 5.0, 6.0])
    given = sc.replace(initial_state={"type": "hover", "x_load": [0.0, 0.0, 0.0]})
    np.testing.assert_array_equal(given.build_initial_state()[:3], [0.0, 0.0, 0.0])


def test_cli_sets_every_run_option(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["simulate", "paper_circle", "--duration", "2", "--quiet", "--no-plots", "--out", str(out),
            "--cable", "hybrid", "--record-every", "10", "--thrust-limits", "0", "12",
            "--restitution", "0.5", "--envelope", "100", "--w2", "estimate", "--hold-compensation"]
    assert cli_scenario.main(argv) == 0
    sc = Scenario.from_toml(out / "scenario.toml")
    assert (sc.cable, sc.record_every, sc.thrust_limits, sc.restitution, sc.envelope) == \
        ("hybrid", 10, (0.0, 12.0), 0.5, 100.0)
    assert (sc.controller["w2"], sc.controller["hold_compensation"]) == ("estimate", True)
    res = oq.load_result(out / "result.npz")
    assert len(res.t) == 201 and res.warnings          # saved warnings are the printed ones
    printed = capsys.readouterr().out
    assert all(f"warning: {w}" in printed for w in res.warnings)
    argv[argv.index("--hold-compensation")] = "--no-hold-compensation"
    assert cli_scenario.main(argv) == 0
    assert Scenario.from_toml(out / "scenario.toml").controller["hold_compensation"] is False
    assert cli_scenario.main(argv[:2] + ["--thrust-limits", "5", "1", "--quiet", "--out", str(out)]) == 2
    assert "--thrust-limits: must be [min, max] with min <= max" in capsys.readouterr().err


# -- review: what the CLI's ChatterWarning advises (w2='estimate') works from a file, and a
# UTF-8 file with a byte-order mark (Windows editors write one) is read with the mark dropped.
# Class search: every reader of scenario/sweep files, `grep -rn "read_text(" python/offsetquad`.

def _bom_and_w2(tmp_path, bom):
    path = tmp_path / ("bom.toml" if bom else "plain.toml")
    text = 'duration = 0.02\n[controller]\ntype = "offset"\nw2 = "estimate"\n'
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


@pytest.mark.parametrize("bom", [False, True])
def test_w2_estimate_file_with_or_without_bom(tmp_path, bom):
    path = _bom_and_w2(tmp_path, bom)
    sc = Scenario.from_toml(path)
    assert sc.controller["w2"] == "estimate" and sc.duration == 0.02
    assert sc.build_controller().w2 == "estimate"
    assert cli_scenario.main(["simulate", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 0


def test_bom_keeps_line_numbers_and_only_a_leading_bom_is_dropped(tmp_path):
    path = tmp_path / "b.toml"
    path.write_bytes(b"\xef\xbb\xbfduration = 0.02\ndt = 'x'\n")
    with pytest.raises(Exception, match=r"b.toml:2:.*dt"):
        Scenario.from_toml(path)
    path.write_bytes(b"duration = 0.02\n\xef\xbb\xbfdt = 0.001\n")     # a BOM mid-file is text
    with pytest.raises(ScenarioError, match="b.toml:2"):
        Scenario.from_toml(path)


def test_sweep_spec_with_bom_is_read(tmp_path):
    from offsetquad import sweep

    path = tmp_path / "s.toml"
    path.write_bytes(b"\xef\xbb\xbfduration = 0.02\n[[axis]]\nname = 'f'\nkey = 'trajectory.frequency'\n"
                     b"values = [0.1, 0.2]\n")
    assert len(sweep.expand(sweep.load_spec(path))) == 2


@pytest.mark.parametrize("argv", [["simulate", "paper", "--fps", "0"], ["reproduce", "--bogus"],
                                  ["simulate", "paper", "--duration", "-1"], ["sweep"], ["nope"]])
def test_cli_argument_errors_are_one_line_with_status_2(argv, capsys):
    from offsetquad import cli
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2 and len(err.strip().splitlines()) == 1, err
