//! The Python binding layer: the only code that knows Python. It converts and checks
//! arguments once, calls the core, and maps errors ([`errors`]); it holds no physics.

mod control;
mod convert;
mod errors;
mod hybrid;
mod interrupt;
mod params;
mod sim;
// Vehicle effects (issue 16).
mod vehicle;

use crate::errors::PyResult;
use convert::{array, float, opt_float, vec3, Arr};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods};
use offsetquad::batch::{collect_rows, derivative_many, read_state, step_many, tension_many, Inputs};
use offsetquad::cancel::{Cancel, NEVER};
use offsetquad::dynamics::{angular_momentum as ang_mom, energy as energy_of, linear_momentum as lin_mom};
use offsetquad::error::Error;
use offsetquad::state::{TautState, STATE_DIM};
use params::PyParams;
use pyo3::prelude::*;

/// Batches at least this large run in parallel with the GIL released.
const PARALLEL_MIN: usize = 256;

/// A state argument: `(24,)` (one system) or `(N, 24)` (a batch).
struct States<'py> {
    arr: Arr<'py>,
    n: usize,
    batch: bool,
    /// The argument's name, for errors.
    name: String,
}

impl States<'_> {
    /// The name of an output of `width` entries per system, for allocation errors.
    fn output(&self, width: usize) -> String {
        let shape = if !self.batch {
            vec![width]
        } else if width == 1 {
            vec![self.n]
        } else {
            vec![self.n, width]
        };
        format!("the output for {} of shape {}", self.name, convert::shape_str(&shape))
    }
}

/// A fresh `(n, width)` float64 array (or `(width,)` for a single system) from a Rust
/// buffer, without the panicking NumPy constructors.
fn output_array<'py>(py: Python<'py>, st: &States<'_>, data: Vec<f64>, width: usize) -> PyResult<Bound<'py, PyAny>> {
    let arr = PyArray1::from_vec(py, data);
    if st.batch && width > 1 {
        Ok(arr.reshape([st.n, width])?.into_any())
    } else {
        Ok(arr.into_any())
    }
}

fn states_arg<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<States<'py>> {
    let arr = array(obj, name)?;
    let (n, batch) = match arr.shape.as_slice() {
        [STATE_DIM] => (1, false),
        [n, STATE_DIM] => (*n, true),
        s => {
            return Err(crate::errors::value_error(format!("{name} must have shape (24,) or (N, 24), got shape {}", convert::shape_str(s))))
        }
    };
    Ok(States { arr, n, batch, name: name.to_string() })
}

/// The converted arguments `(p, states[, thrust, moment])` of a state function.
struct StateCall<'py> {
    p: offsetquad::Params,
    st: States<'py>,
    u: InputArgs,
}

impl<'py> StateCall<'py> {
    /// Reads `s` (named `name`) as `(24,)`/`(N, 24)` and, if given, the inputs for it.
    fn read(
        p: &Bound<'py, PyParams>,
        s: &Bound<'py, PyAny>,
        name: &str,
        input: Option<(&Bound<'py, PyAny>, &Bound<'py, PyAny>)>,
    ) -> PyResult<Self> {
        let st = states_arg(s, name)?;
        let u = match input {
            Some((thrust, moment)) => InputArgs::read(thrust, moment, &st)?,
            None => InputArgs { thrust: Vec::new(), moment: Vec::new() },
        };
        Ok(StateCall { p: p.get().inner, st, u })
    }
}

/// The batch size seen by [`InputArgs::read_n`].
struct NB {
    n: usize,
    batch: bool,
}

/// Thrust and moment for `n` systems: a scalar and a (3,) shared by all, or `(N,)`, `(N, 3)`.
struct InputArgs {
    thrust: Vec<f64>,
    moment: Vec<f64>,
}

impl InputArgs {
    fn read(thrust: &Bound<'_, PyAny>, moment: &Bound<'_, PyAny>, st: &States<'_>) -> PyResult<Self> {
        Self::read_n(thrust, moment, st.n, st.batch)
    }

    fn read_n(thrust: &Bound<'_, PyAny>, moment: &Bound<'_, PyAny>, n: usize, batch: bool) -> PyResult<Self> {
        let st = NB { n, batch };
        let thrust = match convert::is_array_like(thrust) {
            false => vec![float(thrust, "thrust")?],
            true => {
                let a = array(thrust, "thrust")?;
                if !st.batch || a.shape != [st.n] {
                    let want = if st.batch { format!("a number or shape ({},)", st.n) } else { "a number".to_string() };
                    return Err(crate::errors::value_error(format!("thrust must be {want}, got shape {}", convert::shape_str(&a.shape))));
                }
                a.data().into_owned()
            }
        };
        let m = array(moment, "moment")?;
        let ok = m.shape == [3] || (st.batch && m.shape == [st.n, 3]);
        if !ok {
            let want = if st.batch { format!("shape (3,) or ({}, 3)", st.n) } else { "shape (3,)".to_string() };
            return Err(crate::errors::value_error(format!("moment must have {want}, got shape {}", convert::shape_str(&m.shape))));
        }
        let moment = m.data().into_owned();
        Ok(InputArgs { thrust, moment })
    }

    fn inputs(&self) -> Inputs<'_> {
        Inputs { thrust: &self.thrust, moment: &self.moment }
    }
}

/// Runs `f(states, out)` for a (24,)/(N, 24) output, in parallel without the GIL for big
/// batches, and returns the array of the caller's shape.
fn map_states<'py, F>(py: Python<'py>, st: &States<'py>, f: F) -> PyResult<Bound<'py, PyAny>>
where
    F: Fn(&[f64], &mut [f64], bool, &Cancel) -> offsetquad::Result<()> + Send + Sync,
{
    let data = st.arr.data();
    if !st.batch {
        let mut out = [0.0; STATE_DIM];
        f(&data, &mut out, false, &NEVER)?;
        return Ok(PyArray1::from_slice(py, &out).into_any());
    }
    let len = st.n * STATE_DIM;
    let mut buf = offsetquad::alloc::try_with_capacity(&st.output(STATE_DIM), len)?;
    let src: &[f64] = &data;
    if st.n >= PARALLEL_MIN {
        // The first touch of a big output is part of the interruptible work.
        let (out, signal) = interrupt::detach_interruptible(py, st.n as f64, |cancel| {
            offsetquad::alloc::fill_cancellable(&mut buf, len, 0.0, cancel)?;
            f(src, &mut buf, true, cancel)
        });
        if let Some(e) = signal {
            return Err(e.into());
        }
        out?;
    } else {
        buf.resize(len, 0.0);
        f(src, &mut buf, false, &NEVER)?;
    }
    output_array(py, st, buf, STATE_DIM)
}

/// Time derivative of the taut state(s) (paper eq. 7-11, corrected): `(24,)` or `(N, 24)`.
#[pyfunction]
fn derivative<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    s: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let c = StateCall::read(p, s, "state", Some((thrust, moment)))?;
    map_states(py, &c.st, |x, out, par, cancel| derivative_many(&c.p, x, c.u.inputs(), out, par, cancel))
}

/// One RK4 step of `dt` seconds with the inputs held, then projection onto the manifold.
#[pyfunction]
fn step<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    s: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let dt = float(dt, "dt")?;
    let c = StateCall::read(p, s, "state", Some((thrust, moment)))?;
    map_states(py, &c.st, |x, out, par, cancel| step_many(&c.p, x, c.u.inputs(), dt, out, par, cancel))
}

/// Cable tension T (N; positive pulls, negative means a real cable would go slack).
#[pyfunction]
fn tension<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    s: &Bound<'py, PyAny>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let c = StateCall::read(p, s, "state", Some((thrust, moment)))?;
    let mut out = offsetquad::alloc::try_filled(&c.st.output(1), c.st.n, 0.0)?;
    let data = c.st.arr.data();
    let (res, signal) =
        interrupt::detach_interruptible(py, c.st.n as f64, |cancel| tension_many(&c.p, &data, c.u.inputs(), &mut out, cancel));
    if let Some(e) = signal {
        return Err(e.into());
    }
    res?;
    scalar_or_array(py, &c.st, out)
}

/// A float for one system, an `(N,)` array for a batch.
fn scalar_or_array<'py>(py: Python<'py>, st: &States<'py>, out: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
    match st.batch {
        true => Ok(PyArray1::from_vec(py, out).into_any()),
        false => Ok(out[0].into_pyobject(py)?.into_any()),
    }
}

/// Applies `f` to every checked taut state and returns its `W` outputs per state
/// (a float or `(N,)` for `W = 1`; `(3,)` or `(N, 3)` for `W = 3`).
fn per_state<'py, const W: usize>(py: Python<'py>, st: &States<'py>, f: impl Fn(&TautState) -> [f64; W]) -> PyResult<Bound<'py, PyAny>> {
    let out = collect_rows(&st.arr.data(), st.batch, &st.output(W), read_state, f)?;
    match W {
        1 => scalar_or_array(py, st, out),
        _ => output_array(py, st, out, W),
    }
}

/// Total mechanical energy, J (kinetic + potential, zero at z = 0).
#[pyfunction]
fn energy<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let p = p.get().inner;
    per_state(py, &states_arg(s, "state")?, |x| [energy_of(&p, x)])
}

/// Quadrotor CoM position x_Q = x_L - L q - R r (eq. 1), m, world frame.
#[pyfunction]
fn quad_position<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let p = p.get().inner;
    per_state(py, &states_arg(s, "state")?, |x| x.quad_position(&p).into())
}

/// Quadrotor CoM velocity v_Q = v_L - L q_dot - R hat(Omega) r, m/s, world frame.
#[pyfunction]
fn quad_velocity<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let p = p.get().inner;
    per_state(py, &states_arg(s, "state")?, |x| x.quad_velocity(&p).into())
}

/// Total linear momentum m_Q v_Q + m_L v_L, kg m/s, world frame.
#[pyfunction]
fn linear_momentum<'py>(py: Python<'py>, p: &Bound<'py, PyParams>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let p = p.get().inner;
    per_state(py, &states_arg(s, "state")?, |x| lin_mom(&p, x).into())
}

/// Total angular momentum about the world point `point` (m), kg m²/s, world frame.
#[pyfunction]
#[pyo3(signature = (p, s, point=None))]
fn angular_momentum<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    s: &Bound<'py, PyAny>,
    point: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let p = p.get().inner;
    let o = match point {
        Some(x) => Vector3::from(vec3(x, "point")?),
        None => Vector3::zeros(),
    };
    per_state(py, &states_arg(s, "state")?, |x| ang_mom(&p, x, &o).into())
}

/// The load hanging still below the suspension point, quadrotor level with `yaw` (rad).
#[pyfunction]
#[pyo3(signature = (p, x_load=None, yaw=None), text_signature = "(p, x_load=None, yaw=0.0)")]
fn hover_state<'py>(
    py: Python<'py>,
    p: &Bound<'py, PyParams>,
    x_load: Option<&Bound<'py, PyAny>>,
    yaw: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let _ = p.get();
    let yaw = opt_float(yaw, "yaw", 0.0)?;
    let x = match x_load {
        Some(x) => Vector3::from(vec3(x, "x_load")?),
        None => Vector3::zeros(),
    };
    offsetquad::error::check_finite("x_load", x.as_slice())?;
    if !yaw.is_finite() {
        return Err(Error::invalid("yaw", yaw, "finite").into());
    }
    Ok(PyArray1::from_slice(py, &TautState::hover(x, yaw).to_array()))
}

/// The initial state of the paper experiments (control.md §5).
#[pyfunction]
fn paper_initial_state(py: Python<'_>) -> Bound<'_, PyArray1<f64>> {
    PyArray1::from_slice(py, &TautState::paper_initial().to_array())
}

/// Checks a packed state: finite and on the manifold to `tol`; or, with `project`, pulls it
/// onto the manifold (normalise q, remove omega's part along q, nearest rotation).
#[pyfunction]
#[pyo3(signature = (s, tol=None, project=false), text_signature = "(s, tol=1e-9, project=False)")]
fn check_state<'py>(
    py: Python<'py>,
    s: &Bound<'py, PyAny>,
    tol: Option<&Bound<'py, PyAny>>,
    project: bool,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let tol = opt_float(tol, "tol", 1e-9)?;
    let a = array(s, "state")?;
    if a.shape != [STATE_DIM] {
        return Err(crate::errors::value_error(format!("state must have shape (24,), got shape {}", convert::shape_str(&a.shape))));
    }
    if !(tol.is_finite() && tol >= 0.0) {
        return Err(Error::invalid("tol", tol, "finite and >= 0").into());
    }
    let x = TautState::from_slice(&a.data())?;
    let x = if project { x.project_far()? } else { x };
    x.check_manifold(tol)?;
    Ok(PyArray1::from_slice(py, &x.to_array()))
}

/// Steps a batch in place: `states` (N, 24) C-contiguous float64 is overwritten with one
/// RK4 step of `dt` (s). `params` is one Params or a list of N; runs on `threads` threads
/// (None: every core) with the GIL released. Used by `offsetquad.Batch`, which passes its
/// own `scratch` rows (same shape) so that no step allocates. Ctrl-C raises
/// KeyboardInterrupt with `states` unchanged.
#[pyfunction]
#[pyo3(signature = (params, states, thrust, moment, dt, threads=None, scratch=None))]
fn step_inplace<'py>(
    py: Python<'py>,
    params: &Bound<'py, PyAny>,
    states: &Bound<'py, numpy::PyArray2<f64>>,
    thrust: &Bound<'py, PyAny>,
    moment: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
    threads: Option<&Bound<'py, PyAny>>,
    scratch: Option<&Bound<'py, numpy::PyArray2<f64>>>,
) -> PyResult<()> {
    let dt = float(dt, "dt")?;
    let threads = convert::threads(threads)?;
    let plants = sim::params_list(params)?;
    let shape = numpy::PyUntypedArrayMethods::shape(states).to_vec();
    if shape.len() != 2 || shape[1] != STATE_DIM {
        return Err(crate::errors::value_error(format!("states must have shape (N, 24), got shape {}", convert::shape_str(&shape))));
    }
    let u = InputArgs::read_n(thrust, moment, shape[0], true)?;
    let mut rw = states.try_readwrite().map_err(|_| crate::errors::value_error("states must be writeable (not borrowed elsewhere)"))?;
    let buf = rw.as_slice_mut().map_err(|_| crate::errors::value_error("states must be C-contiguous float64 of shape (N, 24)"))?;
    let size = shape[0] as f64;
    let mut sw = scratch.map(|s| s.try_readwrite().map_err(|_| crate::errors::value_error("scratch must be writeable"))).transpose()?;
    let next = sw
        .as_mut()
        .map(|w| w.as_slice_mut().map_err(|_| crate::errors::value_error("scratch must be C-contiguous float64")))
        .transpose()?;
    let (res, signal) = interrupt::detach_interruptible(py, size, |cancel| {
        offsetquad::parallel::with_threads(threads, || match next {
            Some(next) => offsetquad::batch::step_in_place_with(&plants, buf, next, u.inputs(), dt, true, cancel),
            None => offsetquad::batch::step_in_place(&plants, buf, u.inputs(), dt, true, cancel),
        })
    });
    // Ctrl-C: the batch is unchanged (every row is stepped into the scratch first).
    if let Some(e) = signal {
        return Err(e.into());
    }
    res??;
    Ok(())
}

/// Builds the exact offset controller of control.md §7.
fn exact_controller(
    model: offsetquad::params::Params,
    traj: std::sync::Arc<dyn offsetquad::trajectory::Trajectory>,
    gains: offsetquad::control::Gains,
) -> offsetquad::Result<offsetquad::control::GeometricController> {
    offsetquad::control::GeometricController::exact(model, traj, gains)
}

/// The compiled core of offsetquad.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> pyo3::PyResult<()> {
    m.add_class::<PyParams>()?;
    hybrid::register(m)?;
    m.add("STATE_DIM", STATE_DIM)?;
    m.add("MANIFOLD_TOL", offsetquad::state::MANIFOLD_TOL)?;
    m.add("MAX_BUFFER_BYTES", offsetquad::alloc::MAX_BUFFER_BYTES)?;
    m.add("FINAL_WINDOW", offsetquad::sim::FINAL_WINDOW)?;
    m.add("FINAL_WINDOW_TOL", offsetquad::sim::FINAL_WINDOW_TOL)?;
    m.add("RECORD_FIELDS", pyo3::types::PyTuple::new(m.py(), offsetquad::stack::RECORD_FIELDS.map(|(name, _)| name))?)?;
    m.add("PARAMS_KEYS", pyo3::types::PyTuple::new(m.py(), offsetquad::params::KEYS)?)?;
    m.add_function(wrap_pyfunction!(derivative, m)?)?;
    m.add_function(wrap_pyfunction!(step, m)?)?;
    m.add_function(wrap_pyfunction!(tension, m)?)?;
    m.add_function(wrap_pyfunction!(energy, m)?)?;
    m.add_function(wrap_pyfunction!(quad_position, m)?)?;
    m.add_function(wrap_pyfunction!(quad_velocity, m)?)?;
    m.add_function(wrap_pyfunction!(linear_momentum, m)?)?;
    m.add_function(wrap_pyfunction!(angular_momentum, m)?)?;
    m.add_function(wrap_pyfunction!(hover_state, m)?)?;
    m.add_function(wrap_pyfunction!(paper_initial_state, m)?)?;
    m.add_function(wrap_pyfunction!(check_state, m)?)?;
    m.add_class::<control::PyGains>()?;
    m.add_class::<control::PyTrajectory>()?;
    m.add_class::<control::PyCircle>()?;
    m.add_class::<control::PyHover>()?;
    m.add_class::<control::PyLissajous>()?;
    m.add_class::<control::PyFourier>()?;
    m.add_class::<control::PyController>()?;
    m.add_class::<control::PyOffsetController>()?;
    m.add_class::<control::PyZeroOffsetController>()?;
    m.add_class::<control::PyLoadAttitudeController>()?;
    m.add_class::<control::PyQuadAttitudeController>()?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate_many, m)?)?;
    m.add_function(wrap_pyfunction!(step_inplace, m)?)?;
    // Vehicle effects (issue 16): rotors.
    m.add_class::<vehicle::PyRotors>()?;
    m.add_function(wrap_pyfunction!(vehicle::rotors_step, m)?)?;
    m.add_class::<vehicle::PyWind>()?;
    m.add_class::<vehicle::PyDrag>()?;
    m.add_class::<vehicle::PySensing>()?;
    m.add_class::<vehicle::PyDisturbance>()?;
    m.add_function(wrap_pyfunction!(convert::as_real, m)?)?;
    m.add_function(wrap_pyfunction!(convert::as_int, m)?)?;
    Ok(())
}
