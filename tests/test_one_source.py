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


def test_hybrid_steps_literal_defaults_are_the_cores():
    """pyo3 needs literals in `signature`: hybrid_step's option defaults, in its runtime
    signature and in the stub, must be the core's HybridOptions::default()."""
    import inspect

    assert set(_core.HYBRID_DEFAULTS) == {"restitution", "event_tol", "tension_tol", "contact_speed",
                                         "max_events_per_step"}
    sig = inspect.signature(_core.hybrid_step).parameters
    for name, value in _core.HYBRID_DEFAULTS.items():
        assert sig[name].default == value, name
        assert _stub_default("hybrid_step", name) == value, name


def test_the_variant_default_is_the_paper_one():
    """OffsetController's `variant` default ("paper") is the variant a controller built
    without it reports, in the runtime signature and in the stub alike."""
    import inspect

    c = oq.OffsetController(oq.Params.paper(), oq.Circle())
    default = inspect.signature(_core.OffsetController).parameters["variant"].default
    assert default == _stub_default_init("OffsetController", "variant") == c.variant == "paper"


def _stub_default_init(cls: str, arg: str):
    """The default of `arg` in the stub's `class cls: def __new__/__init__(...)`."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(_core.__file__).with_name("_core.pyi").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and node.name == cls:
            for f in node.body:
                if isinstance(f, ast.FunctionDef) and f.name in ("__new__", "__init__"):
                    a = f.args
                    if arg in [x.arg for x in a.kwonlyargs]:
                        return ast.literal_eval(a.kw_defaults[[x.arg for x in a.kwonlyargs].index(arg)])
                    return ast.literal_eval(a.defaults[[x.arg for x in a.args].index(arg) - (len(a.args) - len(a.defaults))])
    raise AssertionError(f"{cls} not in the stub")


def test_the_zero_offset_literal_defaults_are_the_designs_defaults():
    """pyo3 needs literals in `signature`: ZeroOffsetController's `hold_compensation=False`
    and `w2="previous"` must be what the core's design takes when they are not given (the
    OffsetController's None)."""
    import inspect

    sig = inspect.signature(_core.ZeroOffsetController).parameters
    p = oq.Params.paper()
    c = _core.OffsetController(p, oq.Circle())
    assert (sig["hold_compensation"].default, sig["w2"].default) == (c.hold_compensation, c.w2)


def _top_level_names(path) -> set[str]:
    """The functions, classes and constants a module defines at its top level."""
    import ast

    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        names.add(n.id)
    return names


def test_no_test_module_redefines_a_conftest_helper():
    """A helper, fixture or constant of tests/conftest.py has one definition: a test module
    that needs a variant parametrises conftest's helper instead of shadowing its name."""
    from pathlib import Path

    tests = Path(__file__).parent
    shared = {n for n in _top_level_names(tests / "conftest.py") if not n.startswith("_")}
    assert shared >= {"random_rotation", "random_params", "random_taut_state", "R1", "R2"}
    clashes = {p.name: sorted(_top_level_names(p) & shared) for p in sorted(tests.glob("test_*.py"))}
    clashes = {k: v for k, v in clashes.items() if v}
    assert not clashes, f"test modules redefining conftest helpers (import them instead): {clashes}"


# Private names of the package that tests may use, each because no public route exists:
# `_core` is the native module itself (maturin's module name): the binding's own tests
# (stubs, conversion, hostile input) must call it directly.
PRIVATE_ALLOWED = {"_core"}


def _private_uses(path) -> list:
    """Every `module._name` access (and `from offsetquad... import _name`) in a test file,
    where `module` is offsetquad or one of its modules as that file imports them."""
    import ast

    tree = ast.parse(path.read_text())
    aliases, found = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases |= {(a.asname or a.name).split(".")[0] for a in node.names if a.name.startswith("offsetquad")}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("offsetquad"):
            for a in node.names:
                aliases.add(a.asname or a.name)
                if a.name.startswith("_") and a.name not in PRIVATE_ALLOWED:
                    found.append(f"{path.name}:{node.lineno}: from {node.module} import {a.name}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            chain, v = [node.attr], node.value
            while isinstance(v, ast.Attribute):
                chain.append(v.attr)
                v = v.value
            if isinstance(v, ast.Name) and v.id in aliases:
                name = node.attr
                if name.startswith("_") and not name.startswith("__") and name not in PRIVATE_ALLOWED:
                    found.append(f"{path.name}:{node.lineno}: {v.id}.{'.'.join(reversed(chain))}")
    return found


def test_tests_use_only_the_public_api():
    """Tests exercise what users can call: no `module._private` of offsetquad (the allow-list
    PRIVATE_ALLOWED says why each exception cannot be avoided)."""
    from pathlib import Path

    tests = Path(__file__).parent
    found = [u for p in sorted(tests.glob("*.py")) for u in _private_uses(p)]
    assert not found, "tests reaching private names:\n" + "\n".join(found)
