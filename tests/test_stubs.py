"""The type stub of the native module matches it (mypy.stubtest), ships with py.typed, is the
one source of its docstrings (rust/python/build.rs builds them into the extension; the binding
keeps no copy), and its argument names are the keywords every native function takes.

When a function or class is added to the Rust bindings, add it to
python/offsetquad/_core.pyi (signature, docstring with units and frames) and give the Rust item
`#[doc = pydoc!(Name)]`; this test names whatever is missing or different.
"""

from __future__ import annotations

import ast
import inspect
import os
import re
import subprocess
import sys

import numpy as np
import pytest

import offsetquad
import offsetquad._core as core

PKG = os.path.dirname(offsetquad.__file__)


def test_stub_and_marker_are_in_the_package():
    assert os.path.isfile(os.path.join(PKG, "_core.pyi"))
    assert os.path.isfile(os.path.join(PKG, "py.typed"))


def test_every_public_native_name_is_in_the_stub():
    """A quick check with a readable message before the full stubtest."""
    with open(os.path.join(PKG, "_core.pyi"), encoding="utf-8") as fh:
        stub = fh.read()
    missing = [n for n in core.__all__
               if f"def {n}(" not in stub and f"class {n}" not in stub and f"\n{n}:" not in stub]
    assert missing == [], f"add these to _core.pyi: {missing}"


def test_stubtest_passes(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "offsetquad._core",
         "--mypy-config-file", os.devnull],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={**os.environ, "MYPY_CACHE_DIR": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stdout + proc.stderr


# ---------------------------------------------------------------- one source of docstrings

def _stub_tree():
    with open(os.path.join(PKG, "_core.pyi"), encoding="utf-8") as fh:
        return ast.parse(fh.read())


def _stub_items(nodes, owner, prefix=""):
    """(qualified name, stub node, runtime object) of every class, function and method."""
    for n in nodes:
        if not isinstance(n, (ast.FunctionDef, ast.ClassDef)):
            continue
        if n.name.startswith("_") and not n.name.startswith("__"):   # typing helpers of the stub
            continue
        obj = getattr(owner, n.name, None)
        yield prefix + n.name, n, obj
        if isinstance(n, ast.ClassDef) and obj is not None:
            yield from _stub_items(n.body, obj, prefix + n.name + ".")


def test_stub_docstrings_are_the_runtime_docstrings():
    """The stub is the one source: every class, function, method and property of the stub has
    a docstring, and it is the native object's ``__doc__`` (what build.rs's ``pydoc!`` put
    there: this checks that pipeline, parser and ``cleandoc`` included). Dunder methods
    that Python implements as slots (``__eq__``, ``__call__``, ...) carry Python's own text and
    have none in the stub."""
    missing, differ = [], []
    for name, node, obj in _stub_items(_stub_tree().body, core):
        assert obj is not None, f"{name} is in the stub but not in the module"
        stub_doc = ast.get_docstring(node)
        slot = node.name.startswith("__") and type(obj).__name__ != "method_descriptor"
        if slot or node.name == "__new__":
            assert stub_doc is None, f"{name}: Python gives a slot its own docstring, not the stub's; drop it from the stub"
            continue
        runtime_doc = inspect.cleandoc(obj.__doc__) if obj.__doc__ else None
        if stub_doc is None and node.name.startswith("__") and runtime_doc is None:
            continue
        if stub_doc is None:
            missing.append(name)
        elif stub_doc != runtime_doc:
            differ.append(f"{name}:\n  stub: {stub_doc!r}\n  rust: {runtime_doc!r}")
    assert missing == [], f"add docstrings to the stub (and #[doc = pydoc!(Name)] to the binding) for: {missing}"
    assert differ == [], "stub docstrings differ from the native __doc__:\n" + "\n".join(differ)


# The binding carries no copy: its Python docstrings are `#[doc = pydoc!(Key)]`, which
# rust/python/build.rs fills from the stub (so the test above checks that pipeline).

BINDING = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "rust", "python", "src")
#: Attributes that make the item after them Python-visible (its doc comment a docstring). (The
#: module's own docstring, lib.rs's `#[pymodule]`, is not one of the stub's: not checked.)
_EXPOSING = ("#[pyfunction", "#[pyclass", "#[getter", "#[setter", "#[staticmethod", "#[classmethod")


def _doc_blocks(text):
    """(first line, pyo3's docstring text, the lines after it) of every `///` block of Rust `text`."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if not lines[i].lstrip().startswith("///") or lines[i].lstrip().startswith("////"):
            i += 1
            continue
        j = i
        while j < len(lines) and lines[j].lstrip().startswith("///"):
            j += 1
        body = [x.lstrip()[3:] for x in lines[i:j]]
        yield i + 1, inspect.cleandoc("\n".join(x[1:] if x.startswith(" ") else x for x in body)), lines[j:]
        i = j


def _methods_regions(text):
    """Line numbers (1-based) inside `#[pymethods]` impls and `value_class!` invocations."""
    inside, depth, opened, armed = set(), 0, False, False
    for n, line in enumerate(text.splitlines(), 1):
        code = line.split("//")[0]
        armed = armed or "#[pymethods]" in code or code.lstrip().startswith("value_class! {")
        if armed:
            inside.add(n)
            depth += code.count("{") - code.count("}")
            opened = opened or "{" in code
            if opened and depth <= 0:
                armed, opened, depth = False, False, 0
    return inside


def leftover_docstrings(text, stub_texts, dunders=("__reduce__",)):
    """`///` blocks of Rust `text` that are Python docstrings: on an item with a pyo3
    attribute, on a fn of a `#[pymethods]` impl (a dunder only if in `dunders`, the ones with
    a docstring in the stub: pyo3 drops the doc of a slot such as `__eq__`), or repeating a
    docstring of the stub."""
    bad, methods = [], _methods_regions(text)
    for line, doc, after in _doc_blocks(text):
        attrs = []
        for x in after:
            if not x.strip().startswith("#["):
                break
            attrs.append(x.strip())
        item = after[len(attrs)].strip() if len(attrs) < len(after) else ""
        exposed = any(a.startswith(_EXPOSING) for a in attrs)
        fn = re.match(r"(pub(\([a-z]+\))?\s+)?fn\s+(\w+)", item)
        method = line in methods and fn is not None and (not fn.group(3).startswith("__") or fn.group(3) in dunders)
        if exposed or method or doc in stub_texts:
            bad.append(f"line {line}: {doc.splitlines()[0] if doc else ''!r}")
    return bad


def _documented():
    return [n for n in ast.walk(_stub_tree()) if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and ast.get_docstring(n)]


def test_the_leftover_finder_finds_what_it_should():
    """The checker itself can fail: a `///` docstring on a pyfunction, on a getter of a
    #[pymethods] impl, one repeating the stub's text; not a Rust-only doc or a pydoc! line."""
    sample = """/// Rust only.
fn helper() {}

/// The load.
#[pyfunction]
#[pyo3(signature = (x))]
fn f(x: f64) {}

#[pymethods]
impl PyX {
    /// A getter.
    #[getter]
    fn kx(&self) {}
    /// A method.
    fn m(&self) {}
    /// A slot: pyo3 drops this doc.
    fn __eq__(&self) {}
    /// Pickling.
    fn __reduce__(&self) {}
}

#[doc = pydoc!(f)]
#[pyfunction]
fn g() {}

/// Copied text.
struct S;
"""
    assert leftover_docstrings(sample, {"Copied text."}) == [
        "line 4: 'The load.'", "line 11: 'A getter.'", "line 14: 'A method.'", "line 18: 'Pickling.'",
        "line 26: 'Copied text.'"]


def test_the_binding_has_no_docstring_of_its_own():
    """No `///` docstring on a Python-exposed item of rust/python/src: the text lives in the
    stub only (tools/convert_docs.py turns a copy into `#[doc = pydoc!(Key)]`)."""
    nodes, bad = _documented(), []
    texts, dunders = {ast.get_docstring(n) for n in nodes}, {n.name for n in nodes if n.name.startswith("__")}
    for f in sorted(os.listdir(BINDING)):
        if f.endswith(".rs"):
            with open(os.path.join(BINDING, f), encoding="utf-8") as fh:
                bad += [f"{f}:{b}" for b in leftover_docstrings(fh.read(), texts, dunders)]
    assert bad == [], "docstrings in the binding (write them in _core.pyi, use pydoc!):\n" + "\n".join(bad)


# ---------------------------------------------------------------- keyword names

P = core.Params()
S = core.paper_initial_state()
XS = core.to_slack(P, S)
Z3 = np.zeros(3)
CTRL = core.OffsetController(P, core.Circle())

# One valid value per argument name (one name per quantity across the module).
VALUES = {
    "params": P, "state": S, "xs": XS, "thrust": 5.7, "moment": Z3, "dt": 1e-3, "point": (0.0, 0.0, 1.0),
    "x_load": (0.0, 0.0, 1.0), "yaw": 0.1, "tol": 1e-6, "project": False, "mode": "taut", "t": 0.0,
    "restitution": 0.0, "event_tol": 1e-9, "tension_tol": 1e-9, "contact_speed": 1e-3, "max_events_per_step": 64,
    "controller": CTRL, "duration": 0.01, "initial_state": S, "record_every": 1, "envelope": 1e4, "cable": "taut",
    "initial_mode": "taut", "thrust_limits": (0.0, 20.0), "controllers": CTRL, "initial_states": S[None],
    "threads": 1, "name": "value", "x": 3, "lo": 0, "hi": 10,
    "quad_mass": 0.6, "load_mass": 0.1, "inertia": (2e-3, 2e-3, 4e-4), "cable_length": 0.8, "offset": (0.0, 0.0, -0.05),
    "gravity": 9.8, "kx": (2.0, 2.0, 3.0), "kv": 2.5, "kq": 15.0, "kw": 5.0, "kR": 4.0, "kOmega": 4.0, "eps": 0.1,
    "radius": 2.0, "height": 1.0, "center": Z3, "amplitude": (1.0, 0.5, 0.0), "phase": Z3, "period": 10.0,
    "mean": Z3, "cos": np.ones((1, 3)), "sin": np.zeros((1, 3)), "trajectory": core.Circle(), "gains": core.Gains(),
    "variant": "paper", "hold_compensation": True, "model": P, "w2": "estimate", "diagnostics": True,
    "rotors": None, "wind": None, "drag": None, "sensing": None, "disturbance": None,
    "positions": [[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [-0.2, 0.0, 0.0], [0.0, -0.2, 0.0]], "spin": [1.0, -1.0, 1.0, -1.0],
    "thrust_max": 5.0, "thrust_min": 0.0, "yaw_coeff": 0.02, "time_constant": 0.03,
    "quad_linear": 0.1, "quad_quadratic": 0.05, "load_cd_area": 0.01, "air_density": 1.225,
    "noise": {"x_load": 0.01}, "delay": 0.0, "rate": None, "seed": 3,
    "points": [[0.0, 0.0, 0.0], [1.0, 0.5, 0.2], [2.0, 0.0, 0.0]], "times": [0.0, 2.0, 4.0], "rest": True, "order": 5,
}
# Where a name's value depends on the callee.
OVERRIDES = {
    "Circle": {"frequency": 0.2}, "Lissajous": {"frequency": (0.2, 0.4, 0.0)}, "ZeroOffsetController": {"w2": "previous"},
    "LoadAttitudeController": {"reference": lambda t: (np.array([0.0, 0.0, -1.0]), Z3, Z3)},
    "QuadAttitudeController": {"reference": lambda t: (np.eye(3), Z3, Z3, 5.7)},
    "as_real": {"x": 1.5},
    "closed_loop_eigenvalues": {"controller": core.OffsetController(P, core.Hover())},
    "floquet": {"controller": core.OffsetController(P, core.Circle(radius=0.2, frequency=0.5)), "dt": 0.01},
    "rotors_step": {"rotors": core.Rotors.quad_x(0.2, 5.0, 0.02, 0.0), "rotor_thrust": None, "thrust": np.array([5.7]),
                    "moment": np.zeros((1, 3))},
    "step_external": {"states": S, "thrust": np.array([5.7]), "moment": np.zeros((1, 3)), "wind": Z3,
                      "external": np.zeros(9), "drag": core.Drag(quad_linear=0.1)},
    "ExternalBatch": {"n": 2},
    "rows_copy": {"rows": S[None].copy(), "of": S[None].copy()},
    "set_rows": {"rows": np.zeros((1, 24)), "new": S[None].copy()},
    # issue 15
    "ControllerBatch": {"n": 2},
    "EnvStepper": {"dt": 0.01, "substeps": 2, "f_hover": 5.7, "m_trim": Z3, "max_thrust": 17.0,
                   "residual_scale": np.ones(4), "moment_scale": 0.1},
}


#: The keyword-only arguments of each callable of the stub (passed by keyword in the "positional" call).
_KWONLY = {}


def _arguments(node, skip_self, name=None):
    a = node.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs][1 if skip_self else 0:]
    if name is not None:
        _KWONLY[name] = {x.arg for x in a.kwonlyargs}
    return names


def _callables():
    """(name, callable, argument names) for every function and constructor of the stub,
    and for ``step_inplace`` a fresh ``states`` per call."""
    for n in _stub_tree().body:
        if isinstance(n, ast.FunctionDef):
            yield n.name, getattr(core, n.name), _arguments(n, False, n.name)
        elif isinstance(n, ast.ClassDef):
            for m in n.body:
                if isinstance(m, ast.FunctionDef) and m.name == "__new__":
                    yield n.name, getattr(core, n.name), _arguments(m, True, n.name)


def _same(a, b):
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, (float, int, str, bool, type(None))):
        return a == b
    return repr(a) == repr(b)


@pytest.mark.parametrize("name,fn,args", list(_callables()), ids=lambda x: x if isinstance(x, str) else "")
def test_every_native_function_takes_its_documented_keywords(name, fn, args):
    """Called with every argument as a keyword (the names of the stub), each native function
    and constructor gives what the positional call gives."""
    if name == "step_inplace":
        kw = {"params": P, "states": S[None].copy(), "thrust": 5.7, "moment": Z3, "dt": 1e-3, "threads": 1,
              "scratch": np.empty((1, 24))}
        pos = [P, S[None].copy(), 5.7, Z3, 1e-3, 1, np.empty((1, 24))]
        fn(**kw)
        fn(*pos)
        assert np.array_equal(kw["states"], pos[1]) and not np.array_equal(kw["states"], S[None])
        return
    values = {**VALUES, **OVERRIDES.get(name, {})}
    unknown = [a for a in args if a not in values]
    assert unknown == [], f"{name}: no test value for {unknown}"
    by_keyword = fn(**{a: values[a] for a in args})
    kwonly = _KWONLY.get(name, set())
    by_position = fn(*[values[a] for a in args if a not in kwonly], **{a: values[a] for a in args if a in kwonly})
    if name.endswith("Controller"):
        by_keyword, by_position = by_keyword.compute(0.1, S), by_position.compute(0.1, S)
    elif isinstance(by_keyword, core.Trajectory):
        by_keyword, by_position = by_keyword.derivatives(0.7), by_position.derivatives(0.7)
    elif isinstance(by_keyword, core.ControllerBatch):
        by_keyword, by_position = by_keyword.compute(0.1, np.stack([S, S])), by_position.compute(0.1, np.stack([S, S]))
    elif isinstance(by_keyword, core.EnvStepper):
        args1 = (S[None], np.zeros(1), np.zeros((1, 4)), np.ones(1, dtype=bool))
        by_keyword = by_keyword.step(core.ControllerBatch(CTRL, 1), *args1)
        by_position = by_position.step(core.ControllerBatch(CTRL, 1), *args1)
    assert _same(by_keyword, by_position)


def test_the_public_wrappers_take_the_same_keywords():
    import offsetquad as oq

    res = oq.simulate(params=P, controller=CTRL, duration=0.01, dt=1e-3, warn=False)
    assert np.array_equal(res.states, oq.simulate(P, CTRL, 0.01, 1e-3, warn=False).states)
    s1 = oq.step(params=P, state=S, thrust=5.7, moment=Z3, dt=1e-3)
    assert np.array_equal(s1, oq.step(P, S, 5.7, Z3, 1e-3))
