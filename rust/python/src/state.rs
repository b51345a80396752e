//! The functions of one taut state or a batch of them (`(24,)` or `(N, 24)`): conversion of
//! `(params, state[, thrust, moment])` through [`StateCall`], then one call of the core.

use crate::args_sim::to_py;
use crate::convert::{self, array, bad_shape, float, opt_float, opt_vec3, Any, Arr1, Arr2, Opt};
use crate::errors::{value_error, PyResult};
use crate::interrupt;
use crate::params::Par;
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use offsetquad::batch::{collect_rows, derivative_many_as, read_state, step_many_as, tension_many_as, Inputs};
use offsetquad::cancel::{Cancel, NEVER};
use offsetquad::dynamics::{angular_momentum as ang_mom, energy as energy_of, linear_momentum as lin_mom};
use offsetquad::state::{Systems, TautState, STATE_DIM};
use pyo3::prelude::*;

/// A state argument: `(24,)` (one system) or `(N, 24)` (a batch), named `name` in errors.
pub struct States<'py> {
    pub arr: convert::Arr<'py>,
    pub n: usize,
    pub batch: bool,
    name: &'static str,
}

impl<'py> States<'py> {
    fn read(obj: &Any<'py>, name: &'static str) -> PyResult<Self> {
        let arr = array(obj, name)?;
        let Systems { n, batch } = Systems::of(name, &arr.shape)?;
        Ok(States { arr, n, batch, name })
    }

    /// The name of an output of `width` entries per system, for allocation errors.
    pub fn output(&self, width: usize) -> String {
        self.systems().output_name(self.name, width)
    }

    /// The core's `Systems` of this argument.
    fn systems(&self) -> Systems {
        Systems { n: self.n, batch: self.batch }
    }

    /// An `(N, width)` float64 array (`(width,)` for one system, `(N,)` for width 1) of `data`.
    pub fn rows<'a>(&self, py: Python<'a>, data: Vec<f64>, width: usize) -> PyResult<Bound<'a, PyAny>> {
        to_py(py, self.systems().rows(data, width))
    }

    /// A float for one system, an `(N,)` array for a batch.
    pub fn scalars<'a>(&self, py: Python<'a>, out: Vec<f64>) -> PyResult<Bound<'a, PyAny>> {
        to_py(py, self.systems().scalars(out))
    }
}

/// The converted arguments `(params, state[, thrust, moment])` of a state function.
pub struct StateCall<'py> {
    pub p: offsetquad::Params,
    pub st: States<'py>,
    pub u: InputArgs,
}

impl<'py> StateCall<'py> {
    /// Reads `state` (named `name`) as `(24,)`/`(N, 24)` and, if given, the inputs for it.
    pub fn read(params: &Par, state: &Any<'py>, name: &'static str, input: Option<(&Any, &Any)>) -> PyResult<Self> {
        let st = States::read(state, name)?;
        let u = match input {
            Some((thrust, moment)) => InputArgs::read(thrust, moment, st.n, st.batch)?,
            None => InputArgs { one: [0.0], thrust: Some(Vec::new()), moment: Vec::new() },
        };
        Ok(StateCall { p: params.get().inner, st, u })
    }

    /// Runs `f(states, out, parallel, cancel)` for a `(24,)`/`(N, 24)` output, in parallel
    /// without the GIL (and interruptible) for big batches, and returns the caller's shape.
    pub fn map<F>(&self, py: Python<'py>, f: F) -> PyResult<Bound<'py, PyAny>>
    where
        F: Fn(&[f64], &mut [f64], bool, &Cancel) -> offsetquad::Result<()> + Send + Sync,
    {
        let (st, data) = (&self.st, self.st.arr.data());
        // The output's name is for allocation errors: one system's 24 entries cannot be one.
        let name = if st.batch { st.output(STATE_DIM) } else { String::new() };
        let systems = st.systems();
        let run = |cancel: &Cancel| systems.map_rows(&name, &data, cancel, &f);
        let out = match systems.parallel() {
            false => run(&NEVER)?,
            true => interrupt::run(py, st.n as f64, run)?,
        };
        st.rows(py, out, STATE_DIM)
    }

    /// Applies `f` to every checked taut state: `W` outputs per state (a float or `(N,)` for
    /// `W = 1`; `(3,)` or `(N, 3)` for `W = 3`).
    fn per_state<const W: usize>(&self, py: Python<'py>, f: impl Fn(&TautState) -> [f64; W]) -> PyResult<Bound<'py, PyAny>> {
        let out = collect_rows(&self.st.arr.data(), self.st.batch, &self.st.output(W), read_state, f)?;
        match W {
            1 => self.st.scalars(py, out),
            _ => self.st.rows(py, out, W),
        }
    }
}

/// Thrust and moment for `n` systems: a scalar and a (3,) shared by all, or `(N,)`, `(N, 3)`.
/// Copied while the GIL is held: the core reads them without it, and a borrowed array could
/// be written by another Python thread meanwhile (a data race: an entry checked finite, then
/// read as NaN), or be a view of the states an in-place step overwrites.
pub struct InputArgs {
    /// A thrust given as a number (`thrust` is then None).
    one: [f64; 1],
    thrust: Option<Vec<f64>>,
    moment: Vec<f64>,
}

impl InputArgs {
    pub fn read(thrust: &Any, moment: &Any, n: usize, batch: bool) -> PyResult<Self> {
        let systems = Systems { n, batch };
        let (one, thrust) = match thrust.cast::<pyo3::types::PyFloat>().is_ok() || !convert::is_array_like(thrust) {
            true => ([float(thrust, "thrust")?], None),
            false => {
                let a = array(thrust, "thrust")?;
                systems.check_thrust(&a.shape)?;
                ([0.0], Some(a.into_vec()))
            }
        };
        let m = array(moment, "moment")?;
        systems.check_moment(&m.shape)?;
        Ok(InputArgs { one, thrust, moment: m.into_vec() })
    }

    pub fn inputs(&self) -> Inputs<'_> {
        Inputs { thrust: self.thrust.as_deref().unwrap_or(&self.one), moment: &self.moment }
    }
}

#[doc = pydoc!(derivative)]
#[pyfunction]
pub fn derivative<'py>(py: Python<'py>, params: Par, state: &Any<'py>, thrust: &Any, moment: &Any) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", Some((thrust, moment)))?;
    c.map(py, |x, out, par, cancel| derivative_many_as(&c.p, x, Some(c.st.batch), c.u.inputs(), out, par, cancel))
}

#[doc = pydoc!(step)]
#[pyfunction]
pub fn step<'py>(py: Python<'py>, params: Par, state: &Any<'py>, thrust: &Any, moment: &Any, dt: &Any) -> PyResult<Any<'py>> {
    let dt = float(dt, "dt")?;
    let c = StateCall::read(&params, state, "state", Some((thrust, moment)))?;
    c.map(py, |x, out, par, cancel| step_many_as(&c.p, x, Some(c.st.batch), c.u.inputs(), dt, out, par, cancel))
}

#[doc = pydoc!(tension)]
#[pyfunction]
pub fn tension<'py>(py: Python<'py>, params: Par, state: &Any<'py>, thrust: &Any, moment: &Any) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", Some((thrust, moment)))?;
    let mut out = offsetquad::alloc::try_filled(&c.st.output(1), c.st.n, 0.0)?;
    let data = c.st.arr.data();
    interrupt::run(py, c.st.n as f64, |cancel| tension_many_as(&c.p, &data, Some(c.st.batch), c.u.inputs(), &mut out, cancel))?;
    c.st.scalars(py, out)
}

#[doc = pydoc!(energy)]
#[pyfunction]
pub fn energy<'py>(py: Python<'py>, params: Par, state: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", None)?;
    c.per_state(py, |x| [energy_of(&c.p, x)])
}

#[doc = pydoc!(quad_position)]
#[pyfunction]
pub fn quad_position<'py>(py: Python<'py>, params: Par, state: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", None)?;
    c.per_state(py, |x| x.quad_position(&c.p).into())
}

#[doc = pydoc!(quad_velocity)]
#[pyfunction]
pub fn quad_velocity<'py>(py: Python<'py>, params: Par, state: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", None)?;
    c.per_state(py, |x| x.quad_velocity(&c.p).into())
}

#[doc = pydoc!(linear_momentum)]
#[pyfunction]
pub fn linear_momentum<'py>(py: Python<'py>, params: Par, state: &Any<'py>) -> PyResult<Any<'py>> {
    let c = StateCall::read(&params, state, "state", None)?;
    c.per_state(py, |x| lin_mom(&c.p, x).into())
}

#[doc = pydoc!(angular_momentum)]
#[pyfunction]
#[pyo3(signature = (params, state, point=None))]
pub fn angular_momentum<'py>(py: Python<'py>, params: Par, state: &Any<'py>, point: Opt) -> PyResult<Any<'py>> {
    let o = opt_vec3(point, "point", [0.0; 3])?;
    offsetquad::error::check_finite("point", o.as_slice())?;
    let c = StateCall::read(&params, state, "state", None)?;
    c.per_state(py, |x| ang_mom(&c.p, x, &o).into())
}

#[doc = pydoc!(hover_state)]
#[pyfunction]
#[pyo3(signature = (params, x_load=None, yaw=None), text_signature = "(params, x_load=None, yaw=0.0)")]
pub fn hover_state<'py>(py: Python<'py>, params: Par, x_load: Opt, yaw: Opt) -> PyResult<Arr1<'py>> {
    let _ = params.get();
    let yaw = opt_float(yaw, "yaw", 0.0)?;
    let x = TautState::hover_checked(opt_vec3(x_load, "x_load", [0.0; 3])?, yaw)?;
    Ok(PyArray1::from_slice(py, &x.to_array()))
}

#[doc = pydoc!(paper_initial_state)]
#[pyfunction]
pub fn paper_initial_state(py: Python<'_>) -> Bound<'_, PyArray1<f64>> {
    PyArray1::from_slice(py, &TautState::paper_initial().to_array())
}

#[doc = pydoc!(check_state)]
#[pyfunction]
#[pyo3(signature = (state, tol=None, project=None), text_signature = "(state, tol=1e-9, project=False)")]
pub fn check_state<'py>(py: Python<'py>, state: &Any<'py>, tol: Opt, project: Opt) -> PyResult<Arr1<'py>> {
    let (tol, project) = (opt_float(tol, "tol", offsetquad::state::STATE_TOL)?, convert::opt_bool(project, "project", false)?);
    let x = TautState::checked(&convert::fixed(state, "state", &[STATE_DIM])?, tol, project)?;
    Ok(PyArray1::from_slice(py, &x.to_array()))
}

/// The rows of a writeable C-contiguous `(N, 24)` float64 array, named `name` in errors.
/// `obj` as a float64 `(N, 24)` array to write into, or an error naming `name` (a float32 or
/// integer array is refused here, not converted: the caller's buffer is written in place).
pub fn rows_arg<'py>(obj: &Any<'py>, name: &str) -> PyResult<Arr2<'py>> {
    obj.cast::<numpy::PyArray2<f64>>().cloned().map_err(|_| {
        let what = obj.getattr("dtype").map_or_else(|_| obj.get_type().to_string(), |d| format!("an array of dtype {d}"));
        value_error(format!("{name} must be a float64 array of shape (N, 24), got {what}"))
    })
}

/// (numpy's `as_slice_mut` also takes a Fortran-ordered array, whose memory is not rows.)
pub fn rows_mut<'a>(rw: &'a mut numpy::PyReadwriteArray2<'_, f64>, name: &str) -> PyResult<&'a mut [f64]> {
    let refuse = || value_error(format!("{name} must be C-contiguous float64 of shape (N, 24)"));
    if !rw.is_c_contiguous() {
        return Err(refuse());
    }
    rw.as_slice_mut().map_err(|_| refuse())
}

/// The numpy crate's borrow of a batch's own `rows` for `what` (reading or writing): taken
/// while a step of it runs on another Python thread (the step holds its rows' borrow with the
/// GIL released), it is refused with the Batch's message instead of reading or writing rows
/// that are being written.
fn batch_in_use(what: &str) -> crate::errors::Fail {
    value_error(format!(
        "the Batch is in use by another call (another Python thread): {what} waits for no step; a Batch steps one call at a time, give each thread its own"
    ))
}

#[doc = pydoc!(rows_copy)]
#[pyfunction]
#[pyo3(signature = (rows, of=None))]
pub fn rows_copy<'py>(py: Python<'py>, rows: &Any<'py>, of: Option<&Any<'py>>) -> PyResult<Any<'py>> {
    let rows = rows_arg(rows, "rows")?;
    let r = rows.try_readonly().map_err(|_| batch_in_use("a copy"))?;
    let Some(of) = of else {
        return Ok(numpy::PyArray2::from_array(py, &r.as_array()).into_any());
    };
    // Something that may alias the rows' memory without the numpy crate's borrows seeing it
    // (the Batch's read-only `states`, whose base is a memoryview; a view of it; a list of
    // its row views): copied while the rows' own borrow is held, so that no step of them
    // runs during the copy (a step started meanwhile from another thread is refused).
    if let Ok(a) = of.cast::<numpy::PyArray2<f64>>() {
        let v = a.try_readonly().map_err(|_| batch_in_use("a copy"))?;
        return Ok(numpy::PyArray2::from_owned_array(py, v.as_array().as_standard_layout().into_owned()).into_any());
    }
    // Anything else: NumPy's conversion (a copy, any dtype: the caller checks it).
    let copy = py.import("numpy")?.getattr("array")?.call1((of,))?;
    drop(r);
    Ok(copy)
}

#[doc = pydoc!(set_rows)]
#[pyfunction]
pub fn set_rows(rows: &Any, new: &Any) -> PyResult<()> {
    let rows = rows_arg(rows, "rows")?;
    let new = rows_arg(new, "states")?;
    let mut w = rows.try_readwrite().map_err(|_| batch_in_use("set_states"))?;
    let r = new.try_readonly().map_err(|_| batch_in_use("set_states"))?;
    if r.shape() != w.shape() {
        return Err(bad_shape(format!("states must have shape ({}, 24)", w.shape()[0]), r.shape()));
    }
    w.as_array_mut().assign(&r.as_array());
    Ok(())
}

#[doc = pydoc!(step_inplace)]
#[pyfunction]
#[pyo3(signature = (params, states, thrust, moment, dt, threads=None, scratch=None))]
#[allow(clippy::too_many_arguments)]
pub fn step_inplace<'py>(
    py: Python<'py>,
    params: &Any,
    states: &Any<'py>,
    thrust: &Any,
    moment: &Any,
    dt: &Any,
    threads: Opt,
    scratch: Option<&Any<'py>>,
) -> PyResult<()> {
    let states = &rows_arg(states, "states")?;
    let scratch = scratch.map(|s| rows_arg(s, "scratch")).transpose()?;
    let scratch = scratch.as_ref();
    let (dt, threads, plants) = (float(dt, "dt")?, convert::threads(threads)?, crate::sim::params_list(params)?);
    let shape = states.shape().to_vec();
    if shape.len() != 2 || shape[1] != STATE_DIM {
        return Err(bad_shape("states must have shape (N, 24)", &shape));
    }
    let u = InputArgs::read(thrust, moment, shape[0], true)?;
    let mut rw = states.try_readwrite().map_err(|_| value_error("states must be writeable (not borrowed elsewhere)"))?;
    let buf = rows_mut(&mut rw, "states")?;
    let mut sw = scratch.map(|s| s.try_readwrite().map_err(|_| value_error("scratch must be writeable"))).transpose()?;
    let next = sw.as_mut().map(|w| rows_mut(w, "scratch")).transpose()?;
    // Ctrl-C: the batch is unchanged (every row is stepped into the scratch first).
    interrupt::run(py, shape[0] as f64, |cancel| {
        let big = shape[0] >= offsetquad::state::PARALLEL_MIN;
        offsetquad::parallel::run_batch(threads, big, |parallel| match next {
            Some(next) => offsetquad::batch::step_in_place_with(&plants, buf, next, u.inputs(), dt, parallel, cancel),
            None => offsetquad::batch::step_in_place(&plants, buf, u.inputs(), dt, parallel, cancel),
        })?
    })
}

/// The functions of one state or a batch.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    add_functions!(m, derivative, step, tension, energy, quad_position, quad_velocity, linear_momentum);
    add_functions!(m, angular_momentum, hover_state, paper_initial_state, check_state, step_inplace, rows_copy, set_rows);
    Ok(())
}
