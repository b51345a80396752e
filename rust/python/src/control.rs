//! Python classes for gains and controllers (Section IV of the paper).

use crate::args_sim::dict;
use crate::convert::{fixed, float, given, name_of, opt_bool, opt_choice, vec3, Any, Arr1, Opt};
use crate::errors::{type_error, value_error, Fail, PyResult};
use crate::macros_control::{ctor, read_fields, value_class};
use crate::params::{params_of, Par, PyParams};
use crate::trajectory::{finite_time, trajectory_arg, v3py, Held, Slot};
use crate::value::Ctor;
use nalgebra::{Matrix3, Vector3};
use numpy::PyArray1;
use offsetquad::callback::FnReference;
use offsetquad::control::{AnyController, Controller, Gains, GeometricController, LoadAttitudeController, QuadAttitudeController, Variant};
use offsetquad::present::{self, pack_memory, unpack_memory, MemoryState, GAIN_FIELDS, VARIANTS, W2S};
use offsetquad::state::{TautState, MANIFOLD_TOL, STATE_DIM};
use offsetquad::trajectory::Trajectory;
use pyo3::exceptions::{PyAttributeError, PyKeyboardInterrupt};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple, PyType};
use pyo3::{PyTraverseError, PyVisit};
use std::sync::Arc;

type Init<T> = PyClassInitializer<T>;

#[doc = pydoc!(Gains)]
#[pyclass(frozen, name = "Gains", module = "offsetquad._core")]
pub struct PyGains {
    pub inner: Gains,
}

value_class! {
    PyGains(Gains, GAIN_FIELDS) {
        get kx = kx;
        get kv = kv;
        get kq = kq;
        get kw = kw;
        get kR = k_r;
        get kOmega = k_omega;
        get eps = eps;
    }

    #[new]
    #[pyo3(signature = (kx=None, kv=None, kq=None, kw=None, kR=None, kOmega=None, eps=None))]
    #[allow(non_snake_case)]
    fn new(kx: Opt, kv: Opt, kq: Opt, kw: Opt, kR: Opt, kOmega: Opt, eps: Opt) -> PyResult<Self> {
        let f = read_fields([kx, kv, kq, kw, kR, kOmega, eps], &GAIN_FIELDS)?;
        Ok(PyGains { inner: Gains::from_fields(&f)? })
    }

    #[doc = pydoc!(Gains.exact)]
    #[staticmethod]
    fn exact() -> Self {
        PyGains { inner: Gains::exact() }
    }
}

fn gains_arg(g: Opt) -> PyResult<Gains> {
    match crate::convert::given(g) {
        None => Ok(Gains::default()),
        Some(g) => g
            .cast::<PyGains>()
            .map(|g| g.get().inner)
            .map_err(|_| type_error(format!("gains must be an offsetquad.Gains, got {}", crate::convert::type_name(g)))),
    }
}

fn model_arg(p: &Par, model: Opt) -> PyResult<offsetquad::Params> {
    match crate::convert::given(model) {
        None => Ok(p.get().inner),
        Some(m) => Ok(params_of(m, "model")?.get().inner),
    }
}

/// A taut `(24,)` state argument, checked to lie on the manifold to `MANIFOLD_TOL`.
pub fn read_taut_state(s: &Any) -> PyResult<TautState> {
    // The usual argument, a C-contiguous float64 np.ndarray of shape (24,), read without a
    // buffer after a pointer test of its type and dtype; anything else (subclasses, other
    // dtypes and layouts, the shape error) through `fixed`, as before.
    let x = match crate::convert::small_vector::<STATE_DIM>(s) {
        Some(a) => TautState::from_array(&a),
        // 24 entries either way; check_manifold refuses a non-finite one with from_slice's error.
        None => TautState::from_array(&fixed(s, "state", &[STATE_DIM])?),
    };
    x.check_manifold(MANIFOLD_TOL)?;
    Ok(x)
}

#[doc = pydoc!(Controller)]
#[pyclass(subclass, name = "Controller", module = "offsetquad._core")]
pub struct PyController {
    pub inner: AnyController,
    plant: offsetquad::Params,
    pub(crate) traj_error: Option<Slot>,
    /// The Python objects the core calls back (for the garbage collector).
    held: Option<Held>,
    ctor: Ctor,
}

/// Empties the callback slot `slot`, returning the exception a Python callback left there.
fn take_slot(slot: &Option<Slot>) -> Option<PyErr> {
    take_slot_row(slot).map(|(_, e)| e)
}

/// [`take_slot`] with the batch row the exception was raised for (`usize::MAX`: not in a
/// batch row; see `offsetquad::callback::with_row`).
fn take_slot_row(slot: &Option<Slot>) -> Option<(usize, PyErr)> {
    slot.as_ref().and_then(|e| e.lock().unwrap_or_else(|p| p.into_inner()).take())
}

/// The TypeError of a `__setstate__` whose `state` is not the shape `__reduce__` gives.
pub(crate) fn bad_state(state: &Any<'_>, shape: &str) -> Fail {
    type_error(format!("state must be a controller memory as __reduce__ gives it, {shape}, got {}", crate::convert::type_name(state)))
}

/// A Python callback's exception `e` with a note of what the core was computing when it
/// raised (from the core's error `res`: the row of a batch and the time).
pub(crate) fn noted<R>(e: PyErr, res: &offsetquad::Result<R>) -> PyErr {
    if let Err(offsetquad::Error::Invalid { field, .. }) = res {
        Python::attach(|py| drop(e.value(py).call_method1("add_note", (format!("raised by the Python callback for {field}"),))));
    }
    e
}

impl PyController {
    /// Takes the exception a Python trajectory or reference raised during a Rust call.
    pub fn take_callback_error(&self) -> Option<PyErr> {
        take_slot(&self.traj_error)
    }

    /// [`Self::take_callback_error`] with the batch row it was raised for.
    pub fn take_callback_error_row(&self) -> Option<(usize, PyErr)> {
        take_slot_row(&self.traj_error)
    }

    /// Runs `f` with a clean callback slot: an exception a Python callback raises inside
    /// is returned instead of `f`'s own error, and none outlives the call.
    pub(crate) fn with_callbacks<R>(slot: &Option<Slot>, f: impl FnOnce() -> offsetquad::Result<R>) -> PyResult<R> {
        drop(take_slot(slot));
        let out = f();
        match take_slot(slot) {
            Some(e) => Err(noted(e, &out).into()),
            None => Ok(out?),
        }
    }

    pub(crate) fn geometric(&self) -> PyResult<&GeometricController> {
        self.inner.geometric().ok_or_else(|| {
            Fail(PyAttributeError::new_err("only OffsetController and ZeroOffsetController have a flat reference, gains and a variant"))
        })
    }
}

#[pymethods]
impl PyController {
    /// Garbage-collector support: the Python objects a controller holds (its arguments and
    /// the trajectory or reference it calls), so that cycles through them are freed.
    fn __traverse__(&self, visit: PyVisit<'_>) -> Result<(), PyTraverseError> {
        self.ctor.visit(&visit)?;
        self.held.as_ref().map_or(Ok(()), |h| h.visit(&visit))
    }

    fn __clear__(&mut self) {
        self.ctor.clear();
        if let Some(h) = &self.held {
            h.clear();
        }
        drop(take_slot(&self.traj_error));
    }

    #[doc = pydoc!(Controller.compute)]
    #[pyo3(signature = (t, state, dt=None, advance=None), text_signature = "($self, t, state, dt=None, advance=True)")]
    fn compute<'py>(&mut self, py: Python<'py>, t: &Any, state: &Any, dt: Opt, advance: Opt) -> PyResult<(f64, Arr1<'py>)> {
        let (t, advance) = (finite_time(t)?, opt_bool(advance, "advance", true)?);
        let hold = present::hold(crate::convert::opt_real(dt, "dt")?)?;
        let s = read_taut_state(state)?;
        let inner = &mut self.inner;
        let (f, m) =
            Self::with_callbacks(&self.traj_error, || if advance { inner.compute(t, &s, hold) } else { inner.evaluate(t, &s, hold) })?;
        Ok((f, v3py(py, &m)))
    }

    /// Same as `compute(t, state, dt)`.
    #[pyo3(signature = (t, state, dt=None))]
    fn __call__<'py>(&mut self, py: Python<'py>, t: &Any, state: &Any, dt: Opt) -> PyResult<(f64, Arr1<'py>)> {
        self.compute(py, t, state, dt, None)
    }

    #[doc = pydoc!(Controller.memory)]
    #[getter]
    fn memory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        dict(py, self.inner.memory().value())
    }

    #[doc = pydoc!(Controller.errors)]
    #[getter]
    fn errors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        dict(py, present::dict(self.inner.errors().fields(), true))
    }

    #[doc = pydoc!(Controller.reset)]
    fn reset(&mut self) {
        self.inner.reset();
    }

    #[doc = pydoc!(Controller.reference)]
    fn reference<'py>(&self, py: Python<'py>, t: &Any) -> PyResult<Bound<'py, PyDict>> {
        let (t, g) = (finite_time(t)?, self.geometric()?);
        dict(py, present::dict(Self::with_callbacks(&self.traj_error, || g.reference_checked(t))?.fields(), true))
    }

    #[doc = pydoc!(Controller.desired_position)]
    fn desired_position<'py>(&self, py: Python<'py>, t: &Any) -> PyResult<Option<Arr1<'py>>> {
        let t = finite_time(t)?;
        let x = Self::with_callbacks(&self.traj_error, || Ok(self.inner.desired_load_position(t)))?;
        Ok(x.map(|v| v3py(py, &v)))
    }

    #[doc = pydoc!(Controller.reference_state)]
    fn reference_state<'py>(&self, py: Python<'py>, t: &Any) -> PyResult<Arr1<'py>> {
        let (t, g) = (finite_time(t)?, self.geometric()?);
        Ok(PyArray1::from_slice(py, &Self::with_callbacks(&self.traj_error, || g.reference_state(t))?.to_array()))
    }

    #[doc = pydoc!(Controller.gains)]
    #[getter]
    fn gains(&self) -> PyResult<PyGains> {
        Ok(PyGains { inner: *self.geometric()?.gains() })
    }

    #[doc = pydoc!(Controller.variant)]
    #[getter]
    fn variant(&self) -> PyResult<&'static str> {
        Ok(name_of(self.geometric()?.variant(), &VARIANTS))
    }

    #[doc = pydoc!(Controller.w2)]
    #[getter]
    fn w2(&self) -> PyResult<&'static str> {
        Ok(name_of(self.geometric()?.w2(), &W2S))
    }

    #[doc = pydoc!(Controller.hold_compensation)]
    #[getter]
    fn hold_compensation(&self) -> bool {
        Controller::hold_compensation(&self.inner)
    }

    #[doc = pydoc!(Controller.model)]
    #[getter]
    fn model(&self) -> PyResult<PyParams> {
        let m = Controller::model(&self.inner).ok_or_else(|| Fail(PyAttributeError::new_err("this controller has no model")))?;
        Ok(PyParams::wrap(*m))
    }

    #[doc = pydoc!(Controller.params)]
    #[getter]
    fn params(&self) -> PyParams {
        PyParams::wrap(self.plant)
    }

    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        slf.try_borrow()?.ctor.repr(slf.as_any())
    }

    #[doc = pydoc!(Controller.__reduce__)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyType>, Bound<'py, PyTuple>, MemoryState)> {
        let c = slf.try_borrow()?;
        let (cls, args) = c.ctor.reduce(slf.as_any())?;
        Ok((cls, args, pack_memory(&c.inner.memory(), &c.inner.errors())))
    }

    #[doc = pydoc!(Controller.__setstate__)]
    fn __setstate__(&mut self, state: &Any<'_>) -> PyResult<()> {
        let state = state.extract().map_err(|_| bad_state(state, "(W2c or None, (thrust, moment) or None, the 6 errors)"))?;
        let (mem, errors) = unpack_memory("state", state)?;
        self.inner.set_memory(mem, errors);
        Ok(())
    }
}

/// The base-class part of a native controller built for the plant `p` from the arguments `ctor`.
fn base(p: &Bound<'_, PyParams>, inner: AnyController, callback: Option<(Slot, Held)>, ctor: Ctor) -> PyClassInitializer<PyController> {
    let (traj_error, held) = callback.unzip();
    PyClassInitializer::from(PyController { inner, plant: p.get().inner, traj_error, held, ctor })
}

/// The exact variant; an exception the user's trajectory raised during the solve is kept,
/// chained under a ValueError that says where it happened.
fn exact_arg(m: offsetquad::Params, traj: Arc<dyn Trajectory>, g: Gains, slot: &Option<Slot>) -> PyResult<GeometricController> {
    drop(take_slot(slot));
    let out = GeometricController::of_variant(Variant::Exact, m, traj, g);
    match (out, take_slot(slot)) {
        (Ok(c), None) => Ok(c),
        (Err(e), None) => Err(e.into()),
        (_, Some(user)) if Python::attach(|py| user.is_instance_of::<PyKeyboardInterrupt>(py)) => Err(user.into()),
        (out, Some(user)) => Python::attach(|py| {
            let why = out.err().map(|e| format!(" ({e})")).unwrap_or_default();
            let outer = value_error(format!("variant='exact': the trajectory raised while the exact flat map was solved{why}"));
            outer.0.set_cause(py, Some(user));
            Err(outer)
        }),
    }
}

#[doc = pydoc!(OffsetController)]
#[pyclass(extends = PyController, name = "OffsetController", module = "offsetquad._core")]
pub struct PyOffsetController {}

#[pymethods]
impl PyOffsetController {
    #[new]
    #[pyo3(
        signature = (params, trajectory, gains=None, variant=None, hold_compensation=None, model=None, w2=None),
        text_signature = "(params, trajectory, gains=None, variant='paper', hold_compensation=None, model=None, w2=None)"
    )]
    fn new(params: Par, trajectory: &Any, gains: Opt, variant: Opt, hold_compensation: Opt, model: Opt, w2: Opt) -> PyResult<Init<Self>> {
        let ((traj, callback), g, m) = (trajectory_arg(trajectory)?, gains_arg(gains)?, model_arg(&params, model)?);
        let (v, hold) = (opt_choice(variant, "variant", &VARIANTS, "paper")?, given(hold_compensation));
        let (hold_compensation, w) = (hold.map(|h| crate::convert::boolean(h, "hold_compensation")).transpose()?, given(w2));
        let w = w.map(|w| crate::convert::choice_arg(w, "w2", &W2S)).transpose()?;
        // The exact variant solves its flat map now: a Python trajectory raising there is chained.
        let inner = match v {
            Variant::Exact => exact_arg(m, traj, g, &callback.as_ref().map(|c| c.0.clone()))?,
            v => GeometricController::of_variant(v, m, traj, g)?,
        };
        let inner = inner.with_options(hold_compensation, w)?;
        // The constructor's arguments as read (the names, not the objects given).
        let (variant, w2, params) = (name_of(v, &VARIANTS), w.map(|w| name_of(w, &W2S)), &*params);
        let py = params.py();
        let ctor =
            ctor!(py; params, trajectory, gains, variant, hold_compensation, model, w2; show trajectory, variant, hold_compensation, w2)?;
        Ok(base(params, AnyController::Geometric(inner), callback, ctor).add_subclass(PyOffsetController {}))
    }
}

#[doc = pydoc!(ZeroOffsetController)]
#[pyclass(extends = PyController, name = "ZeroOffsetController", module = "offsetquad._core")]
pub struct PyZeroOffsetController {}

#[pymethods]
impl PyZeroOffsetController {
    #[new]
    #[pyo3(
        signature = (params, trajectory, gains=None, hold_compensation=None, model=None, w2=None),
        text_signature = "(params, trajectory, gains=None, hold_compensation=False, model=None, w2='previous')"
    )]
    fn new(params: Par, trajectory: &Any, gains: Opt, hold_compensation: Opt, model: Opt, w2: Opt) -> PyResult<Init<Self>> {
        let (traj, callback) = trajectory_arg(trajectory)?;
        let inner = GeometricController::zero_offset(model_arg(&params, model)?, traj, gains_arg(gains)?)?;
        let hold_compensation = opt_bool(hold_compensation, "hold_compensation", false)?;
        let w = opt_choice(w2, "w2", &W2S, "previous")?;
        let inner = inner.with_options(Some(hold_compensation), Some(w))?;
        let (w2, params) = (name_of(w, &W2S), &*params);
        let py = params.py();
        let ctor = ctor!(py; params, trajectory, gains, hold_compensation, model, w2; show trajectory, hold_compensation, w2)?;
        Ok(base(params, AnyController::Geometric(inner), callback, ctor).add_subclass(PyZeroOffsetController {}))
    }
}

/// `reference(t)` of the Python callable in `cell`, unpacked into `N` items read by `read`
/// (else a TypeError: "the `what`").
fn call_reference<const N: usize, R>(cell: &Held, t: f64, what: &str, read: Read<N, R>) -> Result<R, PyErr> {
    let r = Python::attach(|py| {
        let out = cell.get(py)?.call1((t,))?;
        let items = out.try_iter().and_then(|i| i.collect::<Result<Vec<_>, _>>()).ok().and_then(|v| <[Any<'_>; N]>::try_from(v).ok());
        read(items.ok_or_else(|| type_error(format!("the {what}")))?)
    });
    r.map_err(|e: Fail| e.0)
}

/// What a reference returns: `N` items, read into `R`.
type Read<const N: usize, R> = for<'py> fn([Any<'py>; N]) -> PyResult<R>;

fn load_reference([a, b, c]: [Any<'_>; 3]) -> PyResult<[Vector3<f64>; 3]> {
    Ok([vec3(&a, "q_d")?, vec3(&b, "q_d_dot")?, vec3(&c, "q_d_ddot")?].map(Vector3::from))
}

fn quad_reference([a, b, c, f]: [Any<'_>; 4]) -> PyResult<(Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64)> {
    let rot = Matrix3::from_row_slice(&fixed(&a, "R_d", &[3, 3])?);
    Ok((rot, Vector3::from(vec3(&b, "Omega_d")?), Vector3::from(vec3(&c, "Omega_d_dot")?), float(&f, "thrust")?))
}

/// The reference argument of an attitude controller (the core's `FnReference` of its call;
/// `what`: "... reference must return `returns`"), with the slot of its exceptions and its
/// object's cell.
#[allow(clippy::type_complexity)]
fn callback_arg<const N: usize, R>(
    obj: &Any,
    (what, returns): (&'static str, &str),
    read: Read<N, R>,
) -> PyResult<(Arc<FnReference<impl Fn(f64) -> Result<R, PyErr> + Send + Sync, PyErr>>, (Slot, Held))> {
    if !obj.is_callable() {
        return Err(type_error(format!("reference must be a callable t -> {returns}")));
    }
    let held = Held::new(obj);
    let cell = held.clone();
    let (reference, error) = FnReference::new(move |t| call_reference(&cell, t, what, read));
    Ok((Arc::new(reference), (error, held)))
}

/// The two attitude-only controllers: one constructor around the core controller `$core`
/// and the reference it calls (`reference(t) -> $returns`).
macro_rules! attitude_controller {
    ($(#[$doc:meta])* $py:ident, $name:literal, $core:ident, $any:ident, $read:ident, $kind:literal, $returns:literal) => {
        $(#[$doc])*
        #[pyclass(extends = PyController, name = $name, module = "offsetquad._core")]
        pub struct $py {}

        #[pymethods]
        impl $py {
            #[new]
            #[pyo3(
                signature = (params, reference, gains=None, model=None, hold_compensation=None),
                text_signature = "(params, reference, gains=None, model=None, hold_compensation=False)"
            )]
            fn new(params: Par, reference: &Any, gains: Opt, model: Opt, hold_compensation: Opt) -> PyResult<Init<Self>> {
                let (cb, callback) = callback_arg(reference, (concat!($kind, " reference must return ", $returns), $returns), $read)?;
                let mut inner = $core::new(model_arg(&params, model)?, cb, gains_arg(gains)?)?;
                let hold_compensation = opt_bool(hold_compensation, "hold_compensation", false)?;
                inner.set_hold_compensation(hold_compensation);
                let (py, params) = (params.py(), &*params);
                let ctor = ctor!(py; params, reference, gains, model, hold_compensation; show reference, hold_compensation)?;
                Ok(base(params, AnyController::$any(inner), Some(callback), ctor).add_subclass($py {}))
            }
        }
    };
}

attitude_controller!(
    #[doc = pydoc!(LoadAttitudeController)]
    PyLoadAttitudeController,
    "LoadAttitudeController",
    LoadAttitudeController,
    LoadAttitude,
    load_reference,
    "load-attitude",
    "(q_d, q_d_dot, q_d_ddot)"
);

attitude_controller!(
    #[doc = pydoc!(QuadAttitudeController)]
    PyQuadAttitudeController,
    "QuadAttitudeController",
    QuadAttitudeController,
    QuadAttitude,
    quad_reference,
    "attitude",
    "(R_d, Omega_d, Omega_d_dot, thrust)"
);

/// Gains and the controller classes.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_classes!(m, PyGains, PyController, PyOffsetController, PyZeroOffsetController, PyLoadAttitudeController);
    m.add_class::<PyQuadAttitudeController>()
}
