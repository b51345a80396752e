"""Issue 14, one source per fact in the Python package: the final error is the core's, the
run defaults are the core's signature, one TOML line scanner, ``Params`` is documented by the
core, and the scenario schema's copies of run-time core checks accept and refuse exactly what
the core does."""

from __future__ import annotations

import ast
import inspect
import math
import pathlib

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import _core, sim
from offsetquad.scenario import key_lines
from offsetquad.scenario.schema import RUN_DEFAULTS as SCENARIO_DEFAULTS

ROOT = pathlib.Path(__file__).resolve().parents[1]
P = oq.Params.paper()


def _ctrl():
    return oq.OffsetController(P, oq.Circle())


def _bits(x: float) -> str:
    return float(x).hex()


# ---------------------------------------------------------------------------------------
# the final error: computed once, by the core
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("duration, kw", [(7.0, {}), (6.0, {"record_every": 3}),
                                          (5.5, {"cable": "hybrid"}), (0.02, {})])
def test_simulate_and_simulate_many_give_the_same_final_error_bits(duration, kw):
    one = oq.simulate(P, _ctrl(), duration=duration, warn=False, **kw)
    many = oq.simulate_many(P, _ctrl(), oq.paper_initial_state()[None], duration=duration, warn=False, **kw)
    assert _bits(one.final_error) == _bits(many.final_error[0])
    assert _bits(one.final_error_std) == _bits(many.final_error_std[0])
    # the Python formula (for a result without the field) gives the core's bits
    mean, std = sim.final_error(one.t, one.load_error)
    assert (_bits(mean), _bits(std)) == (_bits(one.final_error), _bits(one.final_error_std))
    # and is independent of NumPy's pairwise sums only in the last bits: same value to
    # rounding (a 5 s window holds <= 5001 samples of O(1) m; the sums differ by at most
    # ~n eps relative)
    tail = one.load_error[sim.final_window(one.t)]
    assert math.isclose(mean, float(np.mean(tail)), rel_tol=len(tail) * 2.3e-16)
    assert math.isclose(std, float(np.std(tail)), rel_tol=len(tail) * 1e-15, abs_tol=1e-300)


def test_python_final_error_on_an_empty_record_is_nan():
    assert all(math.isnan(x) for x in sim.final_error(np.array([]), np.array([])))


def test_a_result_without_the_field_gets_the_same_bits():
    """A result built by hand has no final error: the package's formula (sim.final_error, used
    for it and by the plot labels) gives the core's bits."""
    one = oq.simulate(P, _ctrl(), duration=6.0, warn=False)
    mean, std = sim.final_error(one.t, one.load_error)
    assert (_bits(mean), _bits(std)) == (_bits(one.final_error), _bits(one.final_error_std))


def test_the_plot_label_uses_the_results_final_error():
    import matplotlib

    matplotlib.use("Agg")
    from offsetquad import plotting

    one = oq.simulate(P, _ctrl(), duration=6.0, warn=False)
    as_dict = {k: getattr(one, k) for k in sim.RESULT_ARRAYS}   # no field: the same formula
    for res in (one, as_dict):
        fig = plotting.plot_errors(res)
        assert f"final error {one.final_error:.3g} m" in fig.axes[0].get_title()
        matplotlib.pyplot.close(fig)


# ---------------------------------------------------------------------------------------
# run defaults: the core's signature, everywhere
# ---------------------------------------------------------------------------------------

def _stub_defaults(name: str):
    tree = ast.parse((ROOT / "python" / "offsetquad" / "_core.pyi").read_text())
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name)
    args = fn.args.args[len(fn.args.args) - len(fn.args.defaults):]
    return {a.arg: ast.literal_eval(d) for a, d in zip(args, fn.args.defaults)}


@pytest.mark.parametrize("name", ["simulate", "simulate_many"])
def test_run_defaults_are_the_cores_in_stub_signature_and_wrappers(name):
    runtime = inspect.signature(getattr(_core, name)).parameters
    stub = _stub_defaults(name)
    wrapper = inspect.signature(getattr(oq, name)).parameters
    for key, value in sim.RUN_DEFAULTS.items():
        assert runtime[key].default == stub[key] == wrapper[key].default == value, key
        assert type(runtime[key].default) is type(stub[key]), key
    sc = oq.Scenario()
    assert (sc.record_every, sc.envelope, sc.restitution) == tuple(
        sim.RUN_DEFAULTS[k] for k in ("record_every", "envelope", "restitution"))
    assert SCENARIO_DEFAULTS["envelope"] == sim.RUN_DEFAULTS["envelope"]
    assert SCENARIO_DEFAULTS["restitution"] == sim.RUN_DEFAULTS["restitution"]


# ---------------------------------------------------------------------------------------
# one TOML line scanner (scenario and sweep)
# ---------------------------------------------------------------------------------------

def test_key_lines_numbers_the_tables_of_an_array():
    text = ("duration = 2.0\n[sweep]\nname = 'x'\n[[axis]]\nname = 'a'\n"
            "values = [1,\n  2]\n[[axis]]\n'name' = 'b'\n[params]\nload_mass = 1.0\n")
    lines = key_lines(text)
    assert lines[("duration",)] == 1 and lines[("sweep", "name")] == 3
    assert lines[("axis", 0)] == 4 and lines[("axis", 0, "name")] == 5 and lines[("axis", 0, "values")] == 6
    assert lines[("axis", 1)] == 8 and lines[("axis", 1, "name")] == 9
    assert lines[("params", "load_mass")] == 11
    assert ("sweep", "values") not in lines            # an [[axis]] key is not the table's before


def test_a_sweep_error_in_the_second_axis_names_its_line(tmp_path):
    from offsetquad import sweep

    path = tmp_path / "bad.toml"
    path.write_text("[[axis]]\nname = 'a'\nkey = 'params.load_mass'\nvalues = [1.0]\n"
                    "[[axis]]\nname = 'b'\nkey = 'params.load_mass'\nvalues = [-1.0]\n")
    with pytest.raises(ValueError) as info:
        sweep.load_spec(path)
    assert "bad.toml:8:" in str(info.value), str(info.value)


# ---------------------------------------------------------------------------------------
# Params is documented by the core; the CLI takes the version without the package
# ---------------------------------------------------------------------------------------

def test_params_doc_is_the_cores_and_the_stubs():
    tree = ast.parse((ROOT / "python" / "offsetquad" / "_core.pyi").read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Params")
    assert oq.Params.__doc__ == _core.Params.__doc__
    assert inspect.cleandoc(oq.Params.__doc__) == ast.get_docstring(cls)


def test_the_cli_does_not_import_the_package_namespace():
    from offsetquad import cli

    tree = ast.parse(inspect.getsource(cli))
    bad = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 1
           and n.module is None and any(a.name == "__version__" for a in n.names)]
    assert not bad, bad
    parser = cli.build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["--version"])


# ---------------------------------------------------------------------------------------
# the schema's copies of run-time core checks: the same values accepted and refused
# ---------------------------------------------------------------------------------------

def _core_accepts(dt: float = 1e-3, **kw) -> bool:
    try:
        oq.simulate(P, _ctrl(), duration=2 * dt, dt=dt, warn=False, **kw)
    except (ValueError, TypeError):
        return False
    except oq.DivergenceError:      # the checks passed; a 0.5 s step does not track
        return True
    return True


def _schema_accepts(**kw) -> bool:
    dt = kw.pop("dt", 1e-3)
    try:
        oq.Scenario.from_dict({"duration": 2 * dt, "dt": dt, **kw})
    except (ValueError, TypeError):
        return False
    return True


TINY = 2.0 ** -52


@pytest.mark.parametrize("e", [0.0, 1.0, -5e-324, 1.0 + TINY, TINY, 1.0 - TINY / 2, math.nan])
@pytest.mark.parametrize("cable", ["taut", "hybrid"])
def test_restitution_rule_is_the_cores(e, cable):
    assert _schema_accepts(restitution=e, cable=cable) == _core_accepts(restitution=e, cable=cable)


INF = math.inf


@pytest.mark.parametrize("limits", [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0 + TINY), (1.0 + TINY, 1.0),
                                    (0.0, INF), (-INF, 0.0), (-INF, INF), (INF, INF),
                                    (-INF, -INF), (math.nan, 1.0), (0.0, math.nan)])
def test_thrust_limit_rule_is_the_cores(limits):
    assert _schema_accepts(thrust_limits=list(limits)) == _core_accepts(thrust_limits=limits)


M = _core.MAX_SENSING_DELAY_STEPS


@pytest.mark.parametrize("dt, sensing", [
    (1e-3, {"rate": 1000.0}), (1e-3, {"rate": 1000.0 * (1 + 2e-9)}), (1e-3, {"rate": 1000.0 * (1 + 5e-10)}),
    # delay / dt exactly M + 0.5 (dt = 0.5 and 0.25 make it exact): the core rounds half away
    # from zero (refused), Python's round() would round to even (M: accepted)
    (0.5, {"delay": (M + 0.5) * 0.5}), (0.25, {"delay": (M + 0.5) * 0.25}),
    (0.5, {"delay": (M + 0.25) * 0.5}), (0.5, {"delay": (M - 0.5) * 0.5}), (0.5, {"delay": M * 0.5}),
])
def test_sensing_rate_and_delay_rules_are_the_cores(dt, sensing):
    assert _schema_accepts(dt=dt, sensing=dict(sensing)) == _core_accepts(dt=dt, sensing=oq.Sensing(**sensing))


def test_result_file_shapes_are_those_of_a_run(tmp_path):
    """The result file's shape rules accept a real run of every field and refuse any field one
    column wider (the widths the loader checks are those of the core's record)."""
    from offsetquad.scenario import results

    one = oq.simulate(P, _ctrl(), duration=0.01, warn=False)
    results.save_result(tmp_path / "ok.npz", one)
    back = results.load_result(tmp_path / "ok.npz")
    assert all(np.array_equal(getattr(back, k), getattr(one, k)) for k in _core.RECORD_FIELDS)
    for k in _core.RECORD_FIELDS:
        with np.load(tmp_path / "ok.npz") as z:
            files = {f: z[f] for f in z.files}
        a = files[k]
        files[k] = np.concatenate([a.reshape(len(a), -1), a.reshape(len(a), -1)[:, :1]], axis=1)
        np.savez(tmp_path / "bad.npz", **files)
        with pytest.raises(ValueError, match=k):
            results.load_result(tmp_path / "bad.npz")