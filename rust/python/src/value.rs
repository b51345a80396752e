//! What the native classes share: their constructor arguments as one ordered dict of plain
//! Python values (`Params`/`Gains`: their `to_dict`; trajectories and controllers: the
//! arguments they were built from, kept as [`Ctor`]), from which `repr`, `from_dict`,
//! `replace` and pickling are derived. `__reduce__` is what `pickle`, `copy.copy` and
//! `copy.deepcopy` use: `type(obj)(*values)`, the values in the constructor's order.

use crate::convert::Any;
use crate::errors::{type_error, value_error, PyResult};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple, PyType};
use pyo3::BoundObject;
use std::sync::Mutex;

/// The keyword arguments a native object was built from, in the constructor's order, and
/// the part of them (plus summaries) that its `repr` shows.
pub struct Ctor {
    args: Py<PyDict>,
    shown: Py<PyDict>,
}

impl Ctor {
    /// Records `args` (name, plain Python value) in the constructor's order; `repr` shows them all.
    pub fn new<'py>(py: Python<'py>, args: impl IntoIterator<Item = (&'static str, Any<'py>)>) -> PyResult<Self> {
        let args = dict_of(py, args)?;
        Ok(Ctor { shown: args.copy()?.unbind(), args: args.unbind() })
    }

    /// `repr` shows only the arguments `keys`, then `extra`.
    pub fn show<'py>(self, py: Python<'py>, keys: &[&str], extra: impl IntoIterator<Item = (&'static str, Any<'py>)>) -> PyResult<Self> {
        let (args, shown) = (self.args.bind(py), PyDict::new(py));
        for k in keys {
            shown.set_item(k, args.get_item(k)?)?;
        }
        shown.update(dict_of(py, extra)?.as_mapping())?;
        Ok(Ctor { args: self.args, shown: shown.unbind() })
    }

    /// `Name(key=value, ...)` of `obj`.
    pub fn repr(&self, obj: &Any<'_>) -> PyResult<String> {
        repr(obj, self.shown.bind(obj.py()), &[])
    }

    /// The arguments.
    pub fn args<'py>(&self, py: Python<'py>) -> &Bound<'py, PyDict> {
        self.args.bind(py)
    }

    /// Visits the arguments for the garbage collector.
    pub fn visit(&self, visit: &pyo3::PyVisit<'_>) -> Result<(), pyo3::PyTraverseError> {
        visit.call(&self.args)?;
        visit.call(&self.shown)
    }

    /// Empties the argument dicts (`__clear__`: breaks the cycles through them).
    pub fn clear(&self) {
        Python::attach(|py| {
            self.args.bind(py).clear();
            self.shown.bind(py).clear();
        })
    }

    /// `(type(obj), arguments)`, see [`reduce`].
    pub fn reduce<'py>(&self, obj: &Any<'py>) -> PyResult<(Bound<'py, PyType>, Bound<'py, PyTuple>)> {
        reduce(obj, self.args.bind(obj.py()))
    }
}

/// A dict of `items`, in order.
pub fn dict_of<'py>(py: Python<'py>, items: impl IntoIterator<Item = (&'static str, Any<'py>)>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in items {
        d.set_item(key(py, k), v)?;
    }
    Ok(d)
}

/// The interned Python string of the dict key `k`, made once per key and process: a result
/// of N systems has N dicts with the same keys (`thrust_stats`, `tension_stats`), and a new
/// string per key and dict (its allocation, UTF-8 decoding and hash) was most of their cost,
/// serial after the parallel runs.
pub fn key<'py>(py: Python<'py>, k: &'static str) -> Bound<'py, PyString> {
    // Sorted by the literal's address and length (a `&'static str` lives as long as its
    // entry); the same text at two addresses gets two entries of one interned string. Few
    // distinct keys (the result fields' names): a binary search, no hashing.
    static KEYS: Mutex<Vec<((usize, usize), Py<PyString>)>> = Mutex::new(Vec::new());
    // A poisoned lock only means a panic elsewhere while it was held: the entries stay valid.
    let mut keys = KEYS.lock().unwrap_or_else(|e| e.into_inner());
    let id = (k.as_ptr() as usize, k.len());
    match keys.binary_search_by_key(&id, |(i, _)| *i) {
        Ok(at) => keys[at].1.bind(py).clone(),
        Err(at) => {
            let s = PyString::intern(py, k);
            keys.insert(at, (id, s.clone().unbind()));
            s
        }
    }
}

/// A plain Python value (float, int, str, list, None, object) of a Rust value.
pub fn plain<'py>(py: Python<'py>, v: impl IntoPyObject<'py>) -> PyResult<Any<'py>> {
    Ok(v.into_pyobject(py).map_err(|e| crate::errors::Fail(e.into()))?.into_bound().into_any())
}

/// `Name(key=value, ...)` of `obj` from its arguments `d`, leaving out `hide` and Nones.
pub fn repr(obj: &Any<'_>, d: &Bound<'_, PyDict>, hide: &[&str]) -> PyResult<String> {
    let mut parts = Vec::new();
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        if !v.is_none() && !hide.contains(&key.as_str()) {
            parts.push(format!("{key}={}", v.repr()?));
        }
    }
    Ok(format!("{}({})", obj.get_type().name()?, parts.join(", ")))
}

/// `(type(obj), values)`: `obj` rebuilt by its constructor from the arguments `d`.
pub fn reduce<'py>(obj: &Any<'py>, d: &Bound<'py, PyDict>) -> PyResult<(Bound<'py, PyType>, Bound<'py, PyTuple>)> {
    Ok((obj.get_type(), PyTuple::new(obj.py(), d.values())?))
}

/// `cls(**d)` after checking that `d` is a dict whose keys are among `keys`.
pub fn from_dict<'py>(cls: &Bound<'py, PyType>, d: &Any<'py>, keys: &[&str]) -> PyResult<Any<'py>> {
    let name = cls.name()?;
    let d = d.cast::<PyDict>().map_err(|_| type_error(format!("{name}.from_dict expects a dict")))?;
    for k in d.keys() {
        let key: String = k.extract().map_err(|_| type_error(format!("{name} keys must be strings, got {k}")))?;
        if !keys.contains(&key.as_str()) {
            return Err(value_error(format!("unknown {name} key '{key}'; expected one of {}", keys.join(", "))));
        }
    }
    Ok(cls.call((), Some(d))?)
}

/// A copy of `obj` (arguments `d`) with `changes` applied, through [`from_dict`].
pub fn replace<'py>(obj: &Any<'py>, d: Bound<'py, PyDict>, changes: Option<&Bound<'py, PyDict>>, keys: &[&str]) -> PyResult<Any<'py>> {
    if let Some(c) = changes {
        d.update(c.as_mapping())?;
    }
    from_dict(&obj.get_type(), d.as_any(), keys)
}
