//! `ControllerBatch` (N copies of a native controller, evaluated on an (N, 24) batch in
//! one call, GIL released, on threads) and `EnvStepper` (the vector environment's whole
//! step in Rust), issue 15 item 5. Conversion only: the logic is
//! `offsetquad::controller_batch`.

use crate::args_sim::to_py;
use crate::control::PyController;
use crate::convert::{self, array, bad_shape, fixed, float};
use crate::errors::{type_error, value_error, PyResult};
use crate::trajectory::PyTrajectory;
use nalgebra::Vector3;
use numpy::PyReadonlyArray1;
use offsetquad::controller_batch::{env_row, ActionMode, ControllerBatch, EnvStepper};
use offsetquad::fields;
use offsetquad::present::{runs_parallel, MemoryState, MAX_BATCH};
use offsetquad::state::STATE_DIM;
use pyo3::prelude::*;
use pyo3::types::PyDict;

#[doc = pydoc!(ControllerBatch)]
#[pyclass(name = "ControllerBatch", module = "offsetquad._core")]
pub struct PyControllerBatch {
    inner: ControllerBatch,
    threads: Option<usize>,
    /// The controller the copies were made from: its Python trajectory or reference (shared
    /// by the copies) leaves its exceptions in that controller's slot.
    proto: Py<PyController>,
}

/// `states` as (n, 24), `times` as a number or (n,).
fn batch_args(states: &Bound<'_, PyAny>, t: &Bound<'_, PyAny>, n: usize) -> PyResult<(Vec<f64>, Vec<f64>)> {
    let st = fixed(states, "states", &[n, STATE_DIM])?;
    let times = if convert::is_array_like(t) {
        let a = array(t, "t")?;
        if a.shape != [n] {
            return Err(bad_shape(format!("t must be a number or shape ({n},)"), &a.shape));
        }
        let times = a.data().into_owned();
        // Entries named `t[i]` (the core names one shared time `t`, which this is not).
        offsetquad::error::check_finite("t", &times)?;
        times
    } else {
        vec![float(t, "t")?]
    };
    Ok((st, times))
}

impl PyControllerBatch {
    /// Runs `work` without the GIL (interruptible), on the batch's threads (`run_batch`), with the callback
    /// slot of the controllers' Python trajectory or reference checked afterwards.
    fn run<R: Send>(
        &mut self,
        py: Python<'_>,
        size: f64,
        work: impl FnOnce(&mut ControllerBatch, bool, &offsetquad::cancel::Cancel) -> Result<R, (Option<usize>, offsetquad::Error)> + Send,
    ) -> PyResult<R> {
        let parallel = runs_parallel(self.inner.len(), self.threads);
        let (threads, inner) = (self.threads, &mut self.inner);
        let proto = self.proto.bind(py).borrow();
        drop(proto.take_callback_error());
        let (res, signal) = crate::interrupt::detach_interruptible(py, size, |cancel| match parallel {
            true => offsetquad::parallel::run_batch(threads, true, |par| work(inner, par, cancel)).map_err(|e| (None, e)).and_then(|r| r),
            false => work(inner, false, cancel),
        });
        // The row the error is of (None: of the arguments).
        let (res, failed) = match res {
            Ok(r) => (Ok(r), None),
            Err((row, e)) => (Err(e), row),
        };
        if let Some((row, e)) = proto.take_callback_error_row() {
            // The exception of the lowest row that raised (the rows run on any threads, in
            // any order); the batch's error is the lowest failing row's: where that row is
            // lower, it failed otherwise (a bad state, say), and its error is the answer.
            match (&res, failed) {
                (Err(_), Some(failed)) if failed < row => {}
                _ => return Err(super::control::noted(e, &res).into()),
            }
        }
        if let Some(e) = signal {
            return Err(e.into());
        }
        Ok(res?)
    }
}

#[pymethods]
impl PyControllerBatch {
    #[new]
    #[pyo3(signature = (controller, n, threads=None))]
    fn new(controller: &Bound<'_, PyAny>, n: &Bound<'_, PyAny>, threads: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let c = controller.cast::<PyController>().map_err(|_| type_error("controller must be a native offsetquad controller"))?;
        let n = convert::int(n, "n", 1, MAX_BATCH)? as usize;
        let inner = ControllerBatch::new(&c.try_borrow().map_err(|_| value_error("controller is in use"))?.inner, n)?;
        Ok(PyControllerBatch { inner, threads: convert::threads(threads)?, proto: c.clone().unbind() })
    }

    fn __len__(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(slf.try_borrow().map_err(|_| in_use())?.inner.len())
    }

    /// `ControllerBatch(<the controller's repr>, n=N, threads=K)`.
    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        let this = slf.try_borrow().map_err(|_| in_use())?;
        let threads = this.threads.map_or_else(|| "None".to_string(), |k| k.to_string());
        Ok(format!("ControllerBatch({}, n={}, threads={threads})", this.proto.bind(slf.py()).repr()?, this.inner.len()))
    }

    #[doc = pydoc!(ControllerBatch.compute)]
    #[pyo3(signature = (t, states, dt=None))]
    fn compute<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        states: &Bound<'py, PyAny>,
        dt: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut this = slf.try_borrow_mut().map_err(|_| in_use())?;
        let n = this.inner.len();
        let (x, times) = batch_args(states, t, n)?;
        let hold = crate::convert::opt_real(dt, "dt")?;
        let mut out = offsetquad::alloc::try_filled(&format!("the output for {n} systems"), 4 * n, 0.0)?;
        // A (1,) array of times for a batch of one is the row's own time, not a shared one.
        let own = n == 1 && convert::is_array_like(t);
        this.run(py, n as f64 * 10.0, |b, par, cancel| {
            b.compute_rows(&times, &x, hold, &mut out, par, cancel).map_err(|(row, e)| {
                match own && offsetquad::control::refusal::is_refusal(&e) {
                    true => (row, offsetquad::batch::prefix_as(e, "t", 0, true)),
                    false => (row, e),
                }
            })
        })?;
        to_py(py, fields::thrust_moment(&out, n))
    }

    #[doc = pydoc!(ControllerBatch.reset)]
    #[pyo3(signature = (rows=None))]
    fn reset(slf: &Bound<'_, Self>, rows: convert::Opt) -> PyResult<()> {
        let mut this = slf.try_borrow_mut().map_err(|_| in_use())?;
        let r = convert::given(rows).map(|o| bool_rows(o, this.inner.len())).transpose()?;
        Ok(this.inner.reset(r.as_deref())?)
    }

    #[doc = pydoc!(ControllerBatch.__reduce__)]
    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, pyo3::types::PyType>, (Py<PyController>, usize, Option<usize>), Vec<MemoryState>)> {
        let this = slf.try_borrow().map_err(|_| in_use())?;
        Ok((slf.get_type(), (this.proto.clone_ref(slf.py()), this.inner.len(), this.threads), this.inner.memories()))
    }

    #[doc = pydoc!(ControllerBatch.__setstate__)]
    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let rows = state.extract().map_err(|_| super::control::bad_state(state, "a list of one per row"))?;
        Ok(self.inner.set_memories(rows)?)
    }

    #[doc = pydoc!(ControllerBatch.memory)]
    fn memory<'py>(slf: &Bound<'py, Self>, i: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let this = slf.try_borrow().map_err(|_| in_use())?;
        let i = convert::int(i, "i", 0, this.inner.len() as i64 - 1)? as usize;
        crate::args_sim::dict(slf.py(), offsetquad::control::Controller::memory(this.inner.get(i).expect("checked index")).value())
    }
}

/// The error of a call on a batch that another call is using (pyo3 would say "Already borrowed").
fn in_use() -> crate::errors::Fail {
    value_error(offsetquad::present::BATCH_IN_USE)
}

/// `rows` of `ControllerBatch.reset`: a one-dimensional bool array or sequence (NumPy reads
/// a list); any other dtype is a `TypeError` naming `rows` (a 0/1 integer mask is not a bool one).
fn bool_rows(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<bool>> {
    let a = obj.py().import("numpy")?.call_method1("asarray", (obj,))?;
    let a = a.cast::<numpy::PyArray1<bool>>().map_err(|_| {
        let attr = |k: &str| a.getattr(k).and_then(|x| x.str()).map(|s| s.to_string()).unwrap_or_default();
        type_error(format!(
            "rows must be None or a bool array of shape ({n},), got {} of dtype {} and shape {}",
            convert::type_name(obj),
            attr("dtype"),
            attr("shape")
        ))
    })?;
    Ok(numpy::PyArrayMethods::readonly(a).as_array().iter().copied().collect())
}

#[doc = pydoc!(EnvStepper)]
#[pyclass(frozen, name = "EnvStepper", module = "offsetquad._core")]
pub struct PyEnvStepper {
    inner: EnvStepper,
}

#[pymethods]
impl PyEnvStepper {
    #[new]
    #[pyo3(signature = (params, trajectory, dt, substeps, f_hover, m_trim, max_thrust, residual_scale=None, moment_scale=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        params: crate::params::Par<'_>,
        trajectory: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        substeps: &Bound<'_, PyAny>,
        f_hover: &Bound<'_, PyAny>,
        m_trim: &Bound<'_, PyAny>,
        max_thrust: &Bound<'_, PyAny>,
        residual_scale: Option<&Bound<'_, PyAny>>,
        moment_scale: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let moment_scale = convert::opt_float(moment_scale, "moment_scale", 0.0)?;
        let scale = |r: &Bound<'_, PyAny>| {
            array(r, "residual_scale")?.data().as_ref().try_into().map_err(|_| value_error("residual_scale must have shape (4,)"))
        };
        let mode = ActionMode::new(crate::convert::given(residual_scale).map(scale).transpose()?, moment_scale);
        let inner = EnvStepper {
            plant: params.get().inner,
            traj: trajectory
                .cast::<PyTrajectory>()
                .map_err(|_| {
                    type_error(format!("trajectory must be a native offsetquad trajectory, got {}", crate::convert::type_name(trajectory)))
                })?
                .get()
                .inner
                .clone(),
            dt: float(dt, "dt")?,
            substeps: convert::int(substeps, "substeps", 1, 100_000)? as usize,
            mode,
            f_hover: float(f_hover, "f_hover")?,
            m_trim: Vector3::from(convert::vec3(m_trim, "m_trim")?),
            max_thrust: float(max_thrust, "max_thrust")?,
        };
        Ok(PyEnvStepper { inner: inner.checked()? })
    }

    #[doc = pydoc!(EnvStepper.step)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        batch: &Bound<'py, PyControllerBatch>,
        states: &Bound<'py, PyAny>,
        t: &Bound<'py, PyAny>,
        actions: &Bound<'py, PyAny>,
        active: PyReadonlyArray1<'py, bool>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut b = batch.try_borrow_mut().map_err(|_| in_use())?;
        let n = b.inner.len();
        let (x, times) = batch_args(states, t, n)?;
        let a = array(actions, "actions")?.data().into_owned();
        let act = active.as_slice().map_err(|_| value_error("active must be a contiguous bool array"))?.to_vec();
        let mut out = offsetquad::alloc::try_filled(&format!("the output for {n} systems"), env_row::WIDTH * n, 0.0)?;
        let env = &self.inner;
        let size = (n * env.substeps) as f64;
        b.run(py, size, |b, par, cancel| env.step(b, &x, &times, &a, &act, &mut out, par, cancel).map_err(|e| (None, e)))?;
        to_py(py, fields::env_outputs(&out, n))
    }

    #[doc = pydoc!(EnvStepper.refusal)]
    fn refusal(
        &self,
        batch: &Bound<'_, PyControllerBatch>,
        i: &Bound<'_, PyAny>,
        state: &Bound<'_, PyAny>,
        t: &Bound<'_, PyAny>,
    ) -> PyResult<Option<String>> {
        let b = batch.try_borrow().map_err(|_| in_use())?;
        let i = convert::int(i, "i", 0, b.inner.len() as i64 - 1)? as usize;
        Ok(self.inner.refusal(&b.inner, i, &fixed(state, "state", &[STATE_DIM])?, float(t, "t")?))
    }
}

/// Registers the classes of this file.
pub fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_classes!(m, PyControllerBatch, PyEnvStepper);
    Ok(())
}
