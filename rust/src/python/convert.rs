//! Conversion of Python arguments: array-likes to flat `f64` buffers, checked once.

use numpy::{AllowTypeChange, PyArrayDescrMethods, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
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

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// Refuses arrays whose dtype is not a real number (bool, complex, str, bytes, object,
/// datetime, ...): a cast would silently drop an imaginary part or parse strings.
fn check_real_dtype(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<()> {
    let arr = match obj.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        Err(_) => {
            // A list, tuple or scalar: let NumPy infer its dtype first (no cast).
            let np = obj.py().import("numpy")?;
            match np.call_method1("asarray", (obj,)) {
                Ok(a) => match a.cast_into::<PyUntypedArray>() {
                    Ok(a) => a,
                    Err(_) => return Ok(()),
                },
                Err(_) => return Err(PyTypeError::new_err(format!("{name} must be an array of real numbers, got {}", type_name(obj)))),
            }
        }
    };
    let kind = arr.dtype().kind();
    if !matches!(kind, b'f' | b'i' | b'u') {
        return Err(PyTypeError::new_err(format!(
            "{name} must be an array of real numbers (float or int dtype), got dtype {}",
            arr.dtype().str().map(|s| s.to_string()).unwrap_or_else(|_| (kind as char).to_string())
        )));
    }
    Ok(())
}

/// Reads `obj` as a float64 array (converting lists and integer dtypes), named `name` in
/// errors; bool, complex, string and object dtypes are refused with a `TypeError`.
pub fn array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Arr<'py>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        if a.len() <= SMALL && a.is_c_contiguous() {
            if let Ok(v) = a.to_vec() {
                return Ok(Arr { shape: a.shape().to_vec(), inner: ArrInner::Small(v) });
            }
        }
    } else {
        check_real_dtype(obj, name)?;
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

/// Reads a float, naming the argument on a type error (bools are refused; an int too
/// large for a float is a `ValueError`).
pub fn float(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!("{name} must be a real number, got bool")));
    }
    if obj.is_instance_of::<pyo3::types::PyInt>() {
        return obj.extract::<f64>().map_err(|_| {
            PyValueError::new_err(format!(
                "{name} must be a real number that fits a float64, got an int of {} bits",
                obj.call_method0("bit_length").and_then(|b| b.extract::<u64>()).unwrap_or(0)
            ))
        });
    }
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
