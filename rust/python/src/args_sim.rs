//! What the simulation, hybrid, linearisation and vehicle bindings share: the core's result
//! trees ([`Value`], built in `offsetquad::fields`) as Python objects.

use crate::convert::Any;
use crate::errors::PyResult;
use crate::value::plain;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::fields::{Data, Value};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

/// A NumPy array of `shape` holding `values`.
fn array<'py, T: numpy::Element>(py: Python<'py>, values: Vec<T>, shape: Vec<usize>) -> PyResult<Any<'py>> {
    // A small result (a state, a vector) is copied: cheaper than handing NumPy the buffer
    // (an owner object per array).
    let a = if values.len() <= 64 { PyArray1::from_slice(py, &values) } else { PyArray1::from_vec(py, values) };
    match shape.len() {
        1 => Ok(a.into_any()),
        _ => Ok(a.reshape(shape)?.into_any()),
    }
}

/// The Python object of `v`: None, bool, int, float, str, NumPy array, list, tuple or dict.
pub(crate) fn to_py(py: Python<'_>, v: Value) -> PyResult<Any<'_>> {
    let all = |items: Vec<Value>| items.into_iter().map(|v| to_py(py, v)).collect::<PyResult<Vec<_>>>();
    match v {
        Value::None => Ok(py.None().into_bound(py)),
        Value::Bool(b) => plain(py, b),
        Value::Int(n) => plain(py, n),
        Value::F64(x) => plain(py, x),
        Value::Str(s) => plain(py, s),
        Value::Array(Data::F64(a), shape) => array(py, a, shape),
        Value::Array(Data::U8(a), shape) => array(py, a, shape),
        Value::Array(Data::Bool(a), shape) => array(py, a, shape),
        Value::List(items) => Ok(PyList::new(py, all(items)?)?.into_any()),
        Value::Tuple(items) => Ok(PyTuple::new(py, all(items)?)?.into_any()),
        Value::Dict(items) => Ok(dict(py, Value::Dict(items))?.into_any()),
    }
}

/// The dict of a [`Value::Dict`] (an empty dict for another value).
pub(crate) fn dict(py: Python<'_>, v: Value) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    if let Value::Dict(items) = v {
        for (k, v) in items {
            d.set_item(crate::value::key(py, k), to_py(py, v)?)?;
        }
    }
    Ok(d)
}
