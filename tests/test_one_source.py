"""One source per fact (issue 14): the facts that Python needs are read from the core, and
what Python derives from its own classes matches the core's list."""

from __future__ import annotations

import offsetquad as oq
from offsetquad import _core, params, sim


def test_the_result_arrays_are_the_cores_record_fields_in_order():
    assert sim.RESULT_ARRAYS == tuple(_core.RECORD_FIELDS)


def test_window_keys_and_tolerances_come_from_the_core():
    assert (sim.FINAL_WINDOW, sim.WINDOW_SLACK) == (_core.FINAL_WINDOW, _core.FINAL_WINDOW_TOL)
    assert params.PARAM_KEYS == tuple(_core.PARAMS_KEYS) == tuple(oq.Params.paper().to_dict())


def test_many_result_stacks_the_record_fields_and_simulate_many_fills_every_field():
    import dataclasses

    import numpy as np

    names = [f.name for f in dataclasses.fields(oq.ManyResult)]
    assert tuple(names[:len(_core.RECORD_FIELDS)]) == tuple(_core.RECORD_FIELDS)
    p = oq.Params.paper()
    raw = _core.simulate_many(p, oq.OffsetController(p, oq.Circle()), oq.paper_initial_state()[None], 0.01, 1e-3)
    assert set(raw) - {"interrupted"} == set(names) - {"warnings"}
    res = oq.simulate_many(p, oq.OffsetController(p, oq.Circle()), oq.paper_initial_state()[None], duration=0.01, warn=False)
    one = oq.simulate(p, oq.OffsetController(p, oq.Circle()), duration=0.01, warn=False)
    for k in _core.RECORD_FIELDS[1:]:
        assert np.array_equal(getattr(res, k)[0], getattr(one, k), equal_nan=True), k


def _stub_default(func: str, arg: str):
    """The default of `arg` in the stub's `def func(...)` (a literal there, read with ast)."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(_core.__file__).with_name("_core.pyi").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == func:
            a = node.args
            names = [x.arg for x in a.args]
            return ast.literal_eval(a.defaults[names.index(arg) - (len(names) - len(a.defaults))])
    raise AssertionError(f"{func} not in the stub")


def test_the_state_tolerance_is_the_cores_in_the_stub_the_signature_and_oq_state():
    import inspect

    assert oq.STATE_TOL == _core.STATE_TOL
    assert inspect.signature(_core.check_state).parameters["tol"].default == _core.STATE_TOL
    assert _stub_default("check_state", "tol") == _core.STATE_TOL


def test_the_zero_offset_literal_defaults_are_the_designs_defaults():
    """pyo3 needs literals in `signature`: ZeroOffsetController's `hold_compensation=False`
    and `w2="previous"` must be what the core's design takes when they are not given (the
    OffsetController's None)."""
    import inspect

    sig = inspect.signature(_core.ZeroOffsetController).parameters
    p = oq.Params.paper()
    c = _core.OffsetController(p, oq.Circle())
    assert (sig["hold_compensation"].default, sig["w2"].default) == (c.hold_compensation, c.w2)
