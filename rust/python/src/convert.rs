//! The one conversion layer of Python arguments, used by every entry point: array-likes to
//! flat `f64` buffers, real numbers, integers in a range, thread counts. No silent casts:
//! bool, complex, str and object values are a `TypeError`; out-of-range values a
//! `ValueError`; too-big buffers a `MemoryError`. Every message names the argument.

use crate::errors::PyResult;
use numpy::{AllowTypeChange, PyArrayDescrMethods, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyMemoryError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::borrow::Cow;
use std::sync::atomic::{AtomicPtr, Ordering};

pub use offsetquad::present::{choice, name_of};

/// Any Python argument.
pub type Any<'py> = Bound<'py, PyAny>;
/// An optional argument (absent: None, or a default).
pub type Opt<'a, 'py> = Option<&'a Any<'py>>;
/// A float64 NumPy vector / matrix result.
pub type Arr1<'py> = Bound<'py, numpy::PyArray1<f64>>;
pub type Arr2<'py> = Bound<'py, numpy::PyArray2<f64>>;

/// A float64 array argument and its shape. [`Arr::data`] borrows the entries when the
/// array is C-contiguous float64 (zero-copy); other arrays are copied in row-major order
/// once, when read (the copy checked against [`offsetquad::alloc::MAX_BUFFER_BYTES`]). Small
/// float64 arrays (a single state, a moment) are copied at once, which is cheaper than
/// NumPy's borrow tracking.
pub struct Arr<'py> {
    inner: ArrInner<'py>,
    pub shape: Vec<usize>,
}

enum ArrInner<'py> {
    /// A float64 array, borrowed as it is.
    Borrowed(numpy::PyReadonlyArrayDyn<'py, f64>),
    /// Another array or a sequence, converted to float64 by NumPy.
    Converted(PyArrayLikeDyn<'py, f64, AllowTypeChange>),
    Owned(Vec<f64>),
}

/// Arrays up to this many entries take the copying fast path.
const SMALL: usize = 64;

impl Arr<'_> {
    /// The entries, row-major.
    pub fn data(&self) -> Cow<'_, [f64]> {
        match &self.inner {
            ArrInner::Owned(v) => Cow::Borrowed(v),
            ArrInner::Borrowed(a) => Cow::Borrowed(a.as_slice().expect("only C-contiguous arrays are borrowed")),
            ArrInner::Converted(a) => Cow::Borrowed(a.as_slice().expect("only C-contiguous arrays are borrowed")),
        }
    }

    /// The entries, row-major, as a vector (a copied array's own, not a second copy).
    pub fn into_vec(self) -> Vec<f64> {
        match self.inner {
            ArrInner::Owned(v) => v,
            ArrInner::Borrowed(_) | ArrInner::Converted(_) => self.data().into_owned(),
        }
    }
}

pub(crate) fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// The NumPy dtype kind (`b'f'`, `b'b'`, `b'c'`, ...) and name of a NumPy array or scalar.
fn numpy_kind(obj: &Bound<'_, PyAny>) -> Option<(u8, String)> {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        let d = a.dtype();
        let name = d.getattr("name").and_then(|n| n.extract::<String>()).unwrap_or_default();
        return Some((d.kind(), name));
    }
    let np = obj.py().import("numpy").ok()?;
    if !obj.is_instance(&np.getattr("generic").ok()?).ok()? {
        return None;
    }
    let d = obj.getattr("dtype").ok()?;
    let kind: String = d.getattr("kind").ok()?.extract().ok()?;
    Some((kind.bytes().next().unwrap_or(b'?'), d.getattr("name").and_then(|s| s.extract()).unwrap_or_default()))
}

/// Refuses arrays whose dtype is not a real number (bool, complex, str, bytes, object,
/// datetime, ...): a cast would silently drop an imaginary part or parse strings.
fn check_real_dtype(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<()> {
    let arr = match obj.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        Err(_) if holds_bool(obj) => {
            return Err(crate::errors::type_error(format!("{name} must be an array of real numbers, got a bool among its entries")))
        }
        Err(_) => {
            // A list, tuple or scalar: let NumPy infer its dtype first (no cast).
            let np = obj.py().import("numpy")?;
            match np.call_method1("asarray", (obj,)) {
                Ok(a) => match a.cast_into::<PyUntypedArray>() {
                    Ok(a) => a,
                    Err(_) => return Ok(()),
                },
                Err(e) if e.is_instance_of::<PyMemoryError>(obj.py()) => {
                    return Err(crate::errors::Fail(PyMemoryError::new_err(format!("{name}: {e}"))))
                }
                Err(_) => {
                    return Err(crate::errors::type_error(format!("{name} must be an array of real numbers, got {}", type_name(obj))))
                }
            }
        }
    };
    let kind = arr.dtype().kind();
    if !matches!(kind, b'f' | b'i' | b'u') {
        return Err(crate::errors::type_error(format!(
            "{name} must be an array of real numbers (float or int dtype), got dtype {}",
            arr.dtype().str().map(|s| s.to_string()).unwrap_or_else(|_| (kind as char).to_string())
        )));
    }
    // A cast to float64 allocates a new buffer: check its size first.
    if kind != b'f' || arr.dtype().itemsize() != 8 {
        offsetquad::alloc::check_buffer(name, arr.len(), 8)?;
    }
    Ok(())
}

/// Whether the list or tuple `obj` (nested to any depth) holds a bool (also `np.bool_`, or
/// a bool array): NumPy would read `[True, 2]` as the integers `[1, 2]`.
fn holds_bool(obj: &Bound<'_, PyAny>) -> bool {
    let items = match (obj.cast::<PyList>(), obj.cast::<PyTuple>()) {
        (Ok(l), _) => l.iter().collect::<Vec<_>>(),
        (_, Ok(t)) => t.iter().collect(),
        _ if obj.is_instance_of::<PyBool>() => return true,
        _ if obj.is_instance_of::<PyFloat>() || obj.is_instance_of::<PyInt>() => return false,
        _ => return matches!(numpy_kind(obj), Some((b'b', _))),
    };
    items.iter().any(holds_bool)
}

/// Reads a bool argument: only `bool` and `np.bool_` (a truthy string such as `"no"` must
/// not switch an option on); a `TypeError` naming `name` otherwise.
pub fn boolean(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<bool> {
    match obj.is_instance_of::<PyBool>()
        || matches!(numpy_kind(obj), Some((b'b', _))) && obj.getattr("ndim").and_then(|n| n.extract::<usize>()).ok() == Some(0)
    {
        true => Ok(obj.is_truthy()?),
        false => Err(crate::errors::type_error(format!(
            "{name} must be a bool, got {} {}",
            type_name(obj),
            obj.repr().map(|s| s.to_string()).unwrap_or_default()
        ))),
    }
}

/// [`boolean`] of an optional argument, `default` when absent or None.
pub fn opt_bool(obj: Opt, name: &str, default: bool) -> PyResult<bool> {
    or_default(obj, default, |x| boolean(x, name))
}

/// Reads a string option `name` among `choices`: the core's [`choice`] error for an unknown
/// string, a `TypeError` naming `name`, the choices and what was given for a non-str.
pub fn choice_arg<T: Clone>(obj: &Any, name: &str, choices: &[(&str, T)]) -> PyResult<T> {
    match obj.cast::<PyString>() {
        Ok(s) => Ok(choice(name, &s.to_cow()?, choices)?),
        Err(_) => {
            let names: Vec<String> = choices.iter().map(|(k, _)| format!("'{k}'")).collect();
            let got = obj.repr().map(|s| s.to_string()).unwrap_or_default();
            Err(crate::errors::type_error(format!("{name} must be a str, {}, got {} {got}", names.join(" or "), type_name(obj))))
        }
    }
}

/// [`choice_arg`] of an optional argument, the choice named `default` when absent or None.
pub fn opt_choice<T: Clone>(obj: Opt, name: &str, choices: &[(&str, T)], default: &str) -> PyResult<T> {
    match given(obj) {
        Some(x) => choice_arg(x, name, choices),
        None => Ok(choice(name, default, choices)?),
    }
}

/// `a` borrowed for reading; an array that another call is writing (a Batch's states while
/// another Python thread steps it) is refused with a `ValueError` naming it, where the numpy
/// crate's own borrow would panic.
fn not_being_written<'py>(a: &Bound<'py, PyArrayDyn<f64>>, name: &str) -> PyResult<numpy::PyReadonlyArrayDyn<'py, f64>> {
    a.try_readonly().map_err(|_| {
        crate::errors::value_error(format!(
            "{name} is being written by another call (another Python thread): read it when that call has returned"
        ))
    })
}

/// None when `a` is C-contiguous (borrowed as it is), else its entries copied in logical
/// row-major order (Fortran-ordered or strided), fallibly.
fn copy_unless_contiguous(a: &numpy::PyReadonlyArrayDyn<'_, f64>, name: &str) -> PyResult<Option<Vec<f64>>> {
    if a.is_c_contiguous() && a.as_slice().is_ok() {
        return Ok(None);
    }
    let mut v = offsetquad::alloc::try_with_capacity::<f64>(name, a.len())?;
    v.extend(a.as_array().iter().copied());
    Ok(Some(v))
}

/// Reads `obj` as a float64 array (converting lists and integer dtypes), named `name` in
/// errors; bool, complex, string and object dtypes are refused with a `TypeError`, a
/// conversion or copy over [`offsetquad::alloc::MAX_BUFFER_BYTES`] or beyond the memory with a
/// `MemoryError`.
pub fn array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Arr<'py>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        if !a.is_aligned() {
            // Misaligned data or strides that are not multiples of 8 bytes (a view at an odd
            // offset of a buffer): numpy's views of them would misread it; NumPy copies it.
            offsetquad::alloc::check_buffer(name, a.len(), 8)?;
            let copy = obj.py().import("numpy")?.call_method1("array", (obj, "float64"))?;
            return array(&copy, name);
        }
        if a.len() <= SMALL && a.is_c_contiguous() {
            if let Ok(v) = a.to_vec() {
                return Ok(Arr { shape: a.shape().to_vec(), inner: ArrInner::Owned(v) });
            }
        }
        let a = not_being_written(a, name)?;
        let shape = a.shape().to_vec();
        let inner = copy_unless_contiguous(&a, name)?.map_or(ArrInner::Borrowed(a), ArrInner::Owned);
        return Ok(Arr { inner, shape });
    }
    check_real_dtype(obj, name)?;
    let a: PyArrayLikeDyn<'py, f64, AllowTypeChange> = obj.extract().map_err(|e: PyErr| {
        if e.is_instance_of::<PyMemoryError>(obj.py()) {
            crate::errors::Fail(PyMemoryError::new_err(format!("{name}: converting to float64: {e}")))
        } else {
            crate::errors::type_error(format!("{name} must be an array of real numbers, got {}", type_name(obj)))
        }
    })?;
    let shape = a.shape().to_vec();
    let inner = copy_unless_contiguous(&a, name)?.map_or(ArrInner::Converted(a), ArrInner::Owned);
    Ok(Arr { inner, shape })
}

/// NumPy's array type and its float64 descriptor, as pointers: looked up once per process
/// (the numpy crate looks both up, through NumPy's API table, at every typed cast and every
/// new array). Stored racily: two threads that look them up at once store the same
/// pointers (the descriptor's one reference each is kept for the process; it is NumPy's
/// static float64 descriptor).
struct NumpyPtrs {
    array_type: AtomicPtr<pyo3::ffi::PyTypeObject>,
    f64_descr: AtomicPtr<numpy::npyffi::PyArray_Descr>,
}

static NUMPY: NumpyPtrs = NumpyPtrs { array_type: AtomicPtr::new(std::ptr::null_mut()), f64_descr: AtomicPtr::new(std::ptr::null_mut()) };

/// [`NUMPY`]'s pointers (`np.ndarray`, float64), looked up on the first call.
#[allow(unsafe_code)]
fn numpy_ptrs(py: Python<'_>) -> (*mut pyo3::ffi::PyTypeObject, *mut numpy::npyffi::PyArray_Descr) {
    let (ty, descr) = (NUMPY.array_type.load(Ordering::Acquire), NUMPY.f64_descr.load(Ordering::Acquire));
    if !ty.is_null() && !descr.is_null() {
        return (ty, descr);
    }
    // SAFETY: the numpy crate's own lookup of `np.ndarray` (a static type object of NumPy's,
    // alive while NumPy is loaded, which it stays once imported).
    let ty = unsafe { numpy::npyffi::get_type_object(py, numpy::npyffi::NpyTypes::PyArray_Type) };
    // A reference kept for the process (never released), so the pointer stays valid.
    let descr = numpy::dtype::<f64>(py).into_ptr().cast::<numpy::npyffi::PyArray_Descr>();
    NUMPY.f64_descr.store(descr, Ordering::Release);
    NUMPY.array_type.store(ty, Ordering::Release);
    (ty, descr)
}

/// The shape of `obj` when it is exactly an `np.ndarray` (not a subclass), C-contiguous,
/// with NumPy's own float64 descriptor and at most `max` entries, its entries copied into
/// the slice that `dest` gives for their count; None for anything else (or when `dest`
/// gives none: the caller's general path reads it). Pointer tests of the type and of the
/// dtype (against [`numpy_ptrs`]) and reads of the array's fields, instead of numpy's typed
/// cast (its `PyArray_Check`, its API-table look-ups and dtype equivalence).
#[allow(unsafe_code)]
fn exact_f64<'s, 'd>(
    obj: &Any<'_>,
    max: usize,
    shape: &'s mut [usize; 8],
    dest: impl FnOnce(usize) -> Option<&'d mut [f64]>,
) -> Option<&'s [usize]> {
    let (array_type, f64_descr) = numpy_ptrs(obj.py());
    let p = obj.as_ptr();
    // SAFETY: `p` is a live object (borrowed from `obj`, GIL held); only once its type is
    // exactly `np.ndarray` are its fields read as NumPy's `PyArrayObject` (the layout the
    // numpy crate reads too): `dimensions` holds `nd` sizes. C-contiguous and float64 mean
    // that `data` holds their product of consecutive f64, copied bytewise (no alignment of
    // the source assumed) into `dest`'s slice of exactly that length, while the GIL is held
    // and no Python code runs, so nothing can resize or free the array meanwhile.
    unsafe {
        if pyo3::ffi::Py_TYPE(p) != array_type {
            return None;
        }
        let a = &(*p.cast::<numpy::npyffi::PyArrayObject>()).fields;
        let nd = usize::try_from(a.nd).ok().filter(|&nd| nd <= shape.len())?;
        if a.flags & numpy::npyffi::NPY_ARRAY_C_CONTIGUOUS == 0 || a.descr != f64_descr {
            return None;
        }
        let mut len = 1usize;
        for (i, d) in shape.iter_mut().enumerate().take(nd) {
            *d = usize::try_from(*a.dimensions.add(i)).ok()?;
            len = len.saturating_mul(*d);
        }
        if len > max {
            return None;
        }
        let out = dest(len).filter(|d| d.len() == len)?;
        if len > 0 {
            std::ptr::copy_nonoverlapping(a.data.cast::<u8>(), out.as_mut_ptr().cast::<u8>(), len * std::mem::size_of::<f64>());
        }
        Some(&shape[..nd])
    }
}

/// The `N` entries of `obj` when it is exactly an `np.ndarray` of shape `(N,)`, C-contiguous
/// float64 ([`exact_f64`]; None for anything else: the caller's general path reads it).
pub fn small_vector<const N: usize>(obj: &Any<'_>) -> Option<[f64; N]> {
    let (mut v, mut shape) = ([0.0f64; N], [0usize; 8]);
    let ok = exact_f64(obj, N, &mut shape, |len| (len == N).then_some(&mut v[..]))? == [N];
    ok.then_some(v)
}

/// A new float64 `np.ndarray` of shape `(N,)` holding `v` (what `PyArray1::from_slice`
/// makes), created with [`numpy_ptrs`]'s type and descriptor instead of their look-ups.
#[allow(unsafe_code)]
pub fn small_array<'py, const N: usize>(py: Python<'py>, v: &[f64; N]) -> Arr1<'py> {
    let (array_type, f64_descr) = numpy_ptrs(py);
    let mut dims = [N as numpy::npyffi::npy_intp];
    // SAFETY: as the numpy crate's `PyArray::new` (then `from_slice`'s copy): the descriptor
    // reference that `PyArray_NewFromDescr` steals is a new one (INCREF), the array it returns
    // (a new reference, checked by `from_owned_ptr`) owns a fresh C-contiguous buffer of N
    // float64, into which `v` is copied before anyone else can see the array.
    unsafe {
        pyo3::ffi::Py_INCREF(f64_descr.cast());
        let ptr = numpy::npyffi::PY_ARRAY_API.PyArray_NewFromDescr(
            py,
            array_type,
            f64_descr,
            1,
            dims.as_mut_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            0,
            std::ptr::null_mut(),
        );
        let a: Arr1<'py> = Bound::from_owned_ptr(py, ptr).cast_into_unchecked();
        std::ptr::copy_nonoverlapping(v.as_ptr(), (*ptr.cast::<numpy::npyffi::PyArrayObject>()).fields.data.cast::<f64>(), N);
        a
    }
}

/// True for a list, tuple, memoryview or NumPy array with dimensions: read with [`array`], not [`float`].
pub fn is_array_like(obj: &Bound<'_, PyAny>) -> bool {
    obj.is_instance_of::<PyList>()
        || obj.is_instance_of::<PyTuple>()
        || obj.is_instance_of::<pyo3::types::PyMemoryView>()
        || obj.cast::<PyUntypedArray>().map(|a| a.ndim() > 0).unwrap_or(false)
}

/// Reads a length-3 vector (tuple, list or array of real numbers).
pub fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 3]> {
    if obj.is_instance_of::<PyTuple>() || obj.is_instance_of::<PyList>() {
        if let Ok(3) = obj.len() {
            let item = |i: usize| obj.get_item(i).map_err(crate::errors::Fail).and_then(|x| float(&x, &format!("{name}[{i}]")));
            return Ok([item(0)?, item(1)?, item(2)?]);
        }
    }
    let d = fixed(obj, name, &[3])?;
    Ok([d[0], d[1], d[2]])
}

/// [`vec3`] of an optional argument as a vector, `default` when absent or None.
pub fn opt_vec3(obj: Option<&Bound<'_, PyAny>>, name: &str, default: [f64; 3]) -> PyResult<nalgebra::Vector3<f64>> {
    Ok(or_default(obj, default, |x| vec3(x, name))?.into())
}

/// An optional argument: `None` when absent or None.
pub(crate) fn given<'a, 'py>(obj: Opt<'a, 'py>) -> Opt<'a, 'py> {
    obj.filter(|o| !o.is_none())
}

/// `read` of an optional argument, `default` when absent or None.
fn or_default<T>(obj: Opt<'_, '_>, default: T, read: impl FnOnce(&Any<'_>) -> PyResult<T>) -> PyResult<T> {
    given(obj).map_or(Ok(default), read)
}

/// An optional real number ([`float`]): `None` when absent or None (the core applies the default).
pub(crate) fn opt_real(obj: Opt, name: &str) -> PyResult<Option<f64>> {
    given(obj).map(|o| float(o, name)).transpose()
}

/// An optional count in `[lo, hi]` ([`int`]): `None` when absent or None.
pub(crate) fn opt_count(obj: Opt, name: &str, lo: i64, hi: i64) -> PyResult<Option<usize>> {
    given(obj).map(|o| int(o, name, lo, hi).map(|v| v as usize)).transpose()
}

/// Reads an array whose shape `ok` accepts; else the `ValueError` "`what()`, got shape ...".
fn shaped<'py>(obj: &Any<'py>, name: &str, ok: impl Fn(&[usize]) -> bool, what: impl Fn() -> String) -> PyResult<Arr<'py>> {
    let a = array(obj, name)?;
    match ok(&a.shape) {
        true => Ok(a),
        false => Err(bad_shape(what(), &a.shape)),
    }
}

/// Reads an `(N, 3)` array (`(0,)` too: no rows) as rows; the error says `(K, 3)` with `k`
/// for K.
pub fn rows3(obj: &Any<'_>, name: &str, k: char) -> PyResult<Vec<nalgebra::Vector3<f64>>> {
    let a = shaped(obj, name, |s| matches!(s, [_, 3] | [0]), || format!("{name} must have shape ({k}, 3)"))?;
    Ok(a.data().chunks(3).map(nalgebra::Vector3::from_row_slice).collect())
}

/// Reads a one-dimensional array (`(N,)`).
pub fn vector(obj: &Any<'_>, name: &str) -> PyResult<Vec<f64>> {
    Ok(shaped(obj, name, |s| s.len() == 1, || format!("{name} must have shape (N,)"))?.data().into_owned())
}

/// Reads an array of exactly `shape` (row-major entries).
pub fn fixed(obj: &Bound<'_, PyAny>, name: &str, shape: &[usize]) -> PyResult<Vec<f64>> {
    Ok(shaped(obj, name, |s| s == shape, || format!("{name} must have shape {}", offsetquad::error::fmt_shape(shape)))?.data().into_owned())
}

/// The `ValueError` "`what`, got shape `got`".
pub fn bad_shape(what: impl std::fmt::Display, got: &[usize]) -> crate::errors::Fail {
    offsetquad::error::ShapeError::new(what, got).into()
}

/// Reads a real number: a Python float or int, a NumPy float or integer scalar (or 0-d
/// array), or another `numbers.Real`. Refused with a `TypeError` naming `name`: bool
/// (also `np.bool_`), complex, str, bytes, None, arrays with dimensions, anything else; an
/// int too large for a float64 is a `ValueError`.
pub fn float(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(f.value());
    }
    let refuse = |what: String| crate::errors::type_error(format!("{name} must be a real number, got {what}"));
    if obj.is_instance_of::<PyBool>() {
        return Err(refuse("bool".into()));
    }
    if obj.is_instance_of::<PyInt>() {
        return obj.extract::<f64>().map_err(|_| {
            crate::errors::value_error(format!(
                "{name} must be a real number that fits a float64, got an int of {} bits",
                obj.call_method0("bit_length").and_then(|b| b.extract::<u64>()).unwrap_or(0)
            ))
        });
    }
    if let Some((kind, dtype)) = numpy_kind(obj) {
        let ndim = obj.getattr("ndim").and_then(|n| n.extract::<usize>()).unwrap_or(0);
        if !matches!(kind, b'f' | b'i' | b'u') || ndim != 0 {
            let what = if ndim != 0 { format!("an array of {ndim} dimensions") } else { format!("dtype {dtype}") };
            return Err(refuse(what));
        }
        return obj.extract::<f64>().map_err(|_| refuse(format!("dtype {dtype}")));
    }
    let numbers = obj.py().import("numbers")?;
    if obj.is_instance(&numbers.getattr("Real")?)? {
        return obj.extract::<f64>().map_err(|_| refuse(type_name(obj)));
    }
    Err(refuse(type_name(obj)))
}

/// [`float`] of an optional argument, `default` when absent or None.
pub fn opt_float(obj: Option<&Bound<'_, PyAny>>, name: &str, default: f64) -> PyResult<f64> {
    or_default(obj, default, |x| float(x, name))
}

/// Reads an integer in `[lo, hi]`: a Python int (not bool) or a NumPy integer scalar.
/// Other types are a `TypeError`, an integer out of the range (however large) a
/// `ValueError`; both name `name`.
pub fn int(obj: &Bound<'_, PyAny>, name: &str, lo: i64, hi: i64) -> PyResult<i64> {
    let is_int = if obj.is_instance_of::<PyBool>() {
        false
    } else if obj.is_instance_of::<PyInt>() {
        true
    } else {
        matches!(numpy_kind(obj), Some((b'i' | b'u', _))) && obj.getattr("ndim").and_then(|n| n.extract::<usize>()).unwrap_or(1) == 0
    };
    if !is_int {
        return Err(crate::errors::type_error(format!("{name} must be an integer in [{lo}, {hi}], got {}", type_name(obj))));
    }
    match obj.extract::<i64>() {
        Ok(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(crate::errors::value_error(format!("{name} must be an integer in [{lo}, {hi}], got {}", int_str(obj)))),
    }
}

/// An int as errors print it: its digits, or its size when that is long (`an int of 1024 bits`).
fn int_str(obj: &Bound<'_, PyAny>) -> String {
    let s = obj.str().map(|s| s.to_string()).unwrap_or_default();
    match s.len() > 24 {
        true => format!("an int of {} bits", obj.call_method0("bit_length").and_then(|b| b.extract::<u64>()).unwrap_or(0)),
        false => s,
    }
}

/// [`int`] of an optional argument, `default` when absent or None.
pub fn opt_int(obj: Option<&Bound<'_, PyAny>>, name: &str, lo: i64, hi: i64, default: i64) -> PyResult<i64> {
    or_default(obj, default, |x| int(x, name, lo, hi))
}

/// The thread count of a parallel call: None (every core) or an integer in
/// [1, [`offsetquad::parallel::MAX_THREADS`]].
pub fn threads(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    or_default(obj, None, |x| Ok(Some(int(x, "threads", 1, offsetquad::parallel::MAX_THREADS as i64)? as usize)))
}

#[doc = pydoc!(as_real)]
#[pyfunction]
pub fn as_real(name: &str, x: &Bound<'_, PyAny>) -> PyResult<f64> {
    float(x, name)
}

#[doc = pydoc!(as_int)]
#[pyfunction]
#[pyo3(signature = (name, x, lo=i64::MIN, hi=i64::MAX), text_signature = "(name, x, lo=-9223372036854775808, hi=9223372036854775807)")]
pub fn as_int(name: &str, x: &Bound<'_, PyAny>, lo: i64, hi: i64) -> PyResult<i64> {
    int(x, name, lo, hi)
}
