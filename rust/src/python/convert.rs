//! Conversion of Python arguments: array-likes to flat `f64` buffers, checked once.

use numpy::{AllowTypeChange, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use std::borrow::Cow;

/// A float64 array argument and its shape. [`Arr::data`] borrows the entries when the
/// array is C-contiguous float64 (zero-copy) and copies them in row-major order otherwise.
/// Small float64 arrays (a single state, a moment) are copied at once, which is cheaper
/// than NumPy's borrow tracking.
pub struct Arr<'py> {
    inner: ArrInner<'py>,
    pub shape: Vec<usize>,
}

enum ArrInner<'py> {
    Borrowed(PyArrayLikeDyn<'py, f64, AllowTypeChange>),
    Small(Vec<f64>),
}

/// Arrays up to this many entries take the copying fast path.
const SMALL: usize = 64;

impl Arr<'_> {
    /// The entries, row-major.
    pub fn data(&self) -> Cow<'_, [f64]> {
        match &self.inner {
            ArrInner::Small(v) => Cow::Borrowed(v),
            // `as_slice` also accepts Fortran-ordered arrays (in memory order), so borrow
            // only C-contiguous ones and copy the rest in logical row-major order.
            ArrInner::Borrowed(a) => match a.as_slice() {
                Ok(s) if a.is_c_contiguous() => Cow::Borrowed(s),
                _ => Cow::Owned(a.as_array().iter().copied().collect()),
            },
        }
    }
}

/// Reads `obj` as a float64 array (converting lists and other dtypes), named `name` in errors.
pub fn array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Arr<'py>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        if a.len() <= SMALL && a.is_c_contiguous() {
            if let Ok(v) = a.to_vec() {
                return Ok(Arr { shape: a.shape().to_vec(), inner: ArrInner::Small(v) });
            }
        }
    }
    let a: PyArrayLikeDyn<'py, f64, AllowTypeChange> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name} must be an array of real numbers, got {}",
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
        ))
    })?;
    let shape = a.shape().to_vec();
    Ok(Arr { inner: ArrInner::Borrowed(a), shape })
}

/// Reads a length-3 vector (tuple, list or array).
pub fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 3]> {
    if let Ok(v) = obj.extract::<[f64; 3]>() {
        return Ok(v);
    }
    let a = array(obj, name)?;
    if a.shape != [3] {
        return Err(PyValueError::new_err(format!("{name} must have shape (3,), got shape {}", shape_str(&a.shape))));
    }
    let d = a.data();
    Ok([d[0], d[1], d[2]])
}

/// Reads a float, naming the argument on a type error.
pub fn float(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    obj.extract::<f64>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name} must be a real number, got {}",
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
        ))
    })
}

/// Formats a shape the way NumPy prints it: `(5,)`, `(2, 24)`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")),
    }
}
