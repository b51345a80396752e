//! What the Python layer shows of the value types and controllers, decided here so that
//! the binding only converts (issue 14): the named fields of [`Gains`] and [`Params`] (the
//! constructor's keywords, their kinds, the defaults of omitted ones, the `to_dict`
//! content), the names of the tracking errors and of the flat feed-forward, the packing of
//! a controller's memory for pickling, the columns of a batch's row-major outputs; and the
//! choices the Python constructors make (a controller's options, a batch's thread policy and
//! size bound, an environment's action mode).

use crate::control::{Gains, GeometricController, Memory, TrackingErrors, Variant, W2};
use crate::controller_batch::ActionMode;
use crate::error::{Error, Result, ShapeError};
use crate::fields::Value;
use crate::flatness::FlatReference;
use crate::min_snap::MinSnap;
use crate::params::{Params, KEYS};
use crate::trajectory::Lissajous;
use nalgebra::{Matrix3, Vector3};

/// A named value: a number, a 3-vector or a 3x3 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Field {
    /// A number.
    Num(f64),
    /// A 3-vector.
    Vec3(Vector3<f64>),
    /// A 3x3 matrix.
    Mat3(Matrix3<f64>),
}

impl From<f64> for Field {
    fn from(x: f64) -> Self {
        Field::Num(x)
    }
}

impl From<Vector3<f64>> for Field {
    fn from(v: Vector3<f64>) -> Self {
        Field::Vec3(v)
    }
}

impl From<Matrix3<f64>> for Field {
    fn from(m: Matrix3<f64>) -> Self {
        Field::Mat3(m)
    }
}

/// What a constructor keyword accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A real number.
    Num,
    /// A real number (every entry of a diagonal) or a length-3 vector.
    NumOrVec3,
    /// A length-3 vector.
    Vec3,
    /// An array of shape (3,) (a diagonal) or (3, 3); the text is what the error expects.
    Vec3OrMat3(&'static str),
}

impl Kind {
    /// The field of an array of `shape` (row-major `data`) for a [`Kind::Vec3OrMat3`]
    /// keyword `name`; any other shape is refused naming `name`, the shape and the expectation.
    pub fn from_array(self, name: &str, shape: &[usize], data: &[f64]) -> Result<Field> {
        crate::error::check_len(name, data.len(), shape)?;
        match (self, shape) {
            (Kind::Vec3OrMat3(_), [3]) => Ok(Field::Vec3(Vector3::from_row_slice(data))),
            (Kind::Vec3OrMat3(_), [3, 3]) => Ok(Field::Mat3(Matrix3::from_row_slice(data))),
            (Kind::Vec3OrMat3(what), s) => Err(Error::invalid(name, format!("shape {}", crate::error::fmt_shape(s)), what)),
            (kind, _) => Err(Error::invalid(name, "an array", format!("a {kind:?} value"))),
        }
    }
}

impl Field {
    /// The number (NaN for a vector or matrix, which validation then refuses; the binding
    /// reads every keyword as its [`Kind`], so this does not happen).
    pub fn num(&self) -> f64 {
        match self {
            Field::Num(x) => *x,
            _ => f64::NAN,
        }
    }

    /// The vector: a number is repeated, a matrix gives its diagonal.
    pub fn vec3(&self) -> Vector3<f64> {
        match self {
            Field::Num(x) => Vector3::repeat(*x),
            Field::Vec3(v) => *v,
            Field::Mat3(m) => m.diagonal(),
        }
    }

    /// The matrix: a vector is a diagonal, a number a multiple of the identity.
    pub fn mat3(&self) -> Matrix3<f64> {
        match self {
            Field::Num(x) => Matrix3::identity() * *x,
            Field::Vec3(v) => Matrix3::from_diagonal(v),
            Field::Mat3(m) => *m,
        }
    }

    /// The field as a result value ([`Value`], the one tree the binding converts): a float,
    /// and a vector or matrix as a `(3,)` or `(3, 3)` array with `arrays` (the getters, the
    /// controller's dicts), else as a list or a list of rows (`to_dict`, plain values).
    pub fn value(&self, arrays: bool) -> Value {
        let rows = |m: &Matrix3<f64>| (0..3).map(|i| m.row(i).iter().copied().collect()).collect::<Vec<Vec<f64>>>();
        match (self, arrays) {
            (Field::Num(x), _) => Value::F64(*x),
            (Field::Vec3(v), false) => v.as_slice().to_vec().into(),
            (Field::Mat3(m), false) => rows(m).into(),
            (Field::Vec3(v), true) => Value::vec3(v),
            (Field::Mat3(m), true) => Value::array(rows(m).concat(), &[3, 3]),
        }
    }
}

/// The dict of the named `fields`, each shown by [`Field::value`].
pub fn dict(fields: impl IntoIterator<Item = (&'static str, Field)>, arrays: bool) -> Value {
    Value::Dict(fields.into_iter().map(|(k, f)| (k, f.value(arrays))).collect())
}

/// `f`'s number, `default` when omitted.
fn num_or(f: &Option<Field>, default: f64) -> f64 {
    f.as_ref().map_or(default, Field::num)
}

/// The keywords of `Gains`, in order, with their kinds.
pub const GAIN_FIELDS: [(&str, Kind); 7] = [
    ("kx", Kind::NumOrVec3),
    ("kv", Kind::NumOrVec3),
    ("kq", Kind::Num),
    ("kw", Kind::Num),
    ("kR", Kind::Num),
    ("kOmega", Kind::Num),
    ("eps", Kind::Num),
];

/// What the `Params` inertia keyword expects.
const INERTIA: &str = "3 principal moments or a 3x3 symmetric positive-definite matrix";

/// The keywords of `Params` ([`KEYS`]), in order, with their kinds.
pub const PARAMS_FIELDS: [(&str, Kind); 6] = [
    (KEYS[0], Kind::Num),
    (KEYS[1], Kind::Num),
    (KEYS[2], Kind::Vec3OrMat3(INERTIA)),
    (KEYS[3], Kind::Num),
    (KEYS[4], Kind::Vec3),
    (KEYS[5], Kind::Num),
];

/// The names of a controller's modes.
pub const VARIANTS: [(&str, Variant); 2] = [("paper", Variant::Paper), ("exact", Variant::Exact)];
/// The names of Step 1's W2 choices.
pub const W2S: [(&str, W2); 2] = [("previous", W2::Previous), ("estimate", W2::Estimate)];

impl Gains {
    /// Gains from the keywords of [`GAIN_FIELDS`] (omitted: the [`Default`]), validated.
    pub fn from_fields(f: &[Option<Field>; 7]) -> Result<Gains> {
        let d = Gains::default();
        let [kx, kv] = [(&f[0], d.kx), (&f[1], d.kv)].map(|(x, dv)| x.as_ref().map_or(dv, Field::vec3));
        let [kq, kw, k_r, k_omega, eps] = [(2, d.kq), (3, d.kw), (4, d.k_r), (5, d.k_omega), (6, d.eps)].map(|(i, dv)| num_or(&f[i], dv));
        Gains { kx, kv, kq, kw, k_r, k_omega, eps }.validate()
    }

    /// The gains as the keywords of [`GAIN_FIELDS`] (`to_dict`).
    pub fn fields(&self) -> [(&'static str, Field); 7] {
        let v = [Field::Vec3(self.kx), Field::Vec3(self.kv)];
        let n = [self.kq, self.kw, self.k_r, self.k_omega, self.eps].map(Field::Num);
        let mut it = v.into_iter().chain(n);
        GAIN_FIELDS.map(|(k, _)| (k, it.next().expect("7 values")))
    }
}

impl Params {
    /// Parameters from the keywords of [`PARAMS_FIELDS`] (omitted: [`Params::paper`]), validated.
    pub fn from_fields(f: &[Option<Field>; 6]) -> Result<Params> {
        let d = Params::paper();
        let (m_q, m_l, l, g) =
            (num_or(&f[0], d.quad_mass), num_or(&f[1], d.load_mass), num_or(&f[3], d.cable_length), num_or(&f[5], d.gravity));
        let (inertia, offset) = (f[2].as_ref().map_or(d.inertia, Field::mat3), f[4].as_ref().map_or(d.offset, Field::vec3));
        Params::new(m_q, m_l, inertia, l, offset, g)
    }

    /// The parameters as the keywords of [`PARAMS_FIELDS`] (`to_dict`): a diagonal inertia
    /// as its 3 principal moments, any other as the matrix.
    pub fn fields(&self) -> [(&'static str, Field); 6] {
        let j = &self.inertia;
        let diagonal = (0..3).all(|i| (0..3).all(|k| i == k || j[(i, k)] == 0.0));
        let j = if diagonal { Field::Vec3(j.diagonal()) } else { Field::Mat3(*j) };
        let v = [Field::Num(self.quad_mass), Field::Num(self.load_mass), j, Field::Num(self.cable_length)];
        let mut it = v.into_iter().chain([Field::Vec3(self.offset), Field::Num(self.gravity)]);
        KEYS.map(|k| (k, it.next().expect("6 values")))
    }

    /// A hash of the bits of every field (equal parameters hash alike; Python's `__hash__`).
    pub fn bits_hash(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        for x in self.inertia.iter().chain(self.offset.iter()).chain(&[self.quad_mass, self.load_mass, self.cable_length, self.gravity]) {
            x.to_bits().hash(&mut h);
        }
        h.finish()
    }
}

/// The names of [`TrackingErrors`], in the order of [`TrackingErrors::fields`].
pub const ERROR_KEYS: [&str; 6] = ["e_x", "e_v", "e_q", "e_qdot", "e_R", "e_Omega"];

impl TrackingErrors {
    /// The errors as `(name, vector)`, in the order of [`ERROR_KEYS`].
    pub fn fields(&self) -> [(&'static str, Field); 6] {
        let v = self.rows();
        let mut it = v.into_iter();
        ERROR_KEYS.map(|k| (k, Field::Vec3(Vector3::from(it.next().expect("6 errors")))))
    }

    /// The errors as six rows, in the order of [`ERROR_KEYS`].
    pub fn rows(&self) -> [[f64; 3]; 6] {
        [self.e_x, self.e_v, self.e_q, self.e_qdot, self.e_r, self.e_omega].map(Into::into)
    }

    /// The inverse of [`TrackingErrors::rows`].
    pub fn from_rows(rows: [[f64; 3]; 6]) -> Self {
        let [e_x, e_v, e_q, e_qdot, e_r, e_omega] = rows.map(Vector3::from);
        TrackingErrors { e_x, e_v, e_q, e_qdot, e_r, e_omega }
    }
}

/// The names of [`FlatReference::fields`].
pub const REFERENCE_KEYS: [&str; 11] =
    ["x_load", "v_load", "a_load", "q", "q_dot", "q_ddot", "x_quad", "R", "Omega", "Omega_dot", "thrust"];

impl FlatReference {
    /// The flat feed-forward as `(name, value)`, in the order of [`REFERENCE_KEYS`].
    pub fn fields(&self) -> [(&'static str, Field); 11] {
        let v = [self.x_l, self.v_l, self.a_l, self.q_d, self.q_d_dot, self.q_d_ddot, self.x_q].map(Field::Vec3);
        let w = [Field::Mat3(self.rot_d), Field::Vec3(self.omega_d), Field::Vec3(self.omega_d_dot), Field::Num(self.thrust_d)];
        let mut it = v.into_iter().chain(w);
        REFERENCE_KEYS.map(|k| (k, it.next().expect("11 values")))
    }
}

/// A controller's memory and last errors as pickling keeps them: `(W2c, (thrust, moment), errors)`.
pub type MemoryState = (Option<[f64; 3]>, Option<(f64, [f64; 3])>, [[f64; 3]; 6]);

/// Packs `mem` and `errors` into a [`MemoryState`].
pub fn pack_memory(mem: &Memory, errors: &TrackingErrors) -> MemoryState {
    (mem.w2c.map(Into::into), mem.input.map(|(f, m)| (f, m.into())), errors.rows())
}

/// The inverse of [`pack_memory`], refusing a non-finite entry (a corrupted or hand-made
/// pickle) with an error naming `name` and the part: W2c, the held input, the errors.
pub fn unpack_memory(name: &str, state: MemoryState) -> Result<(Memory, TrackingErrors)> {
    let (w2c, input, e) = state;
    let held = input.map(|(f, m)| [f, m[0], m[1], m[2]]);
    let parts: [(&str, &[f64], &str); 3] = [
        ("[0] (W2c)", w2c.as_ref().map_or(&[], |w| w.as_slice()), "None or 3 finite numbers"),
        ("[1] (the held thrust and moment)", held.as_ref().map_or(&[], |h| h.as_slice()), "None or (finite thrust, 3 finite numbers)"),
        ("[2] (the tracking errors)", e.as_flattened(), "6 rows of 3 finite numbers"),
    ];
    for (part, xs, expected) in parts {
        if xs.iter().any(|x| !x.is_finite()) {
            return Err(Error::invalid(format!("{name}{part}"), crate::error::fmt_vec(xs), expected));
        }
    }
    let mem = Memory { w2c: w2c.map(Vector3::from), input: input.map(|(f, m)| (f, Vector3::from(m))) };
    Ok((mem, TrackingErrors::from_rows(e)))
}

/// The constants the Python module exports (`_core.STATE_DIM`, ...), each defined once in the
/// core: name and value (names as tuples of str).
pub fn facts() -> Vec<(&'static str, Value)> {
    let names = |n: &[&str]| Value::Tuple(n.iter().map(|s| Value::Str(s.to_string())).collect());
    let fields = |f: &[(&str, usize)]| names(&f.iter().map(|(n, _)| *n).collect::<Vec<_>>());
    vec![
        ("STATE_DIM", crate::state::STATE_DIM.into()),
        ("MANIFOLD_TOL", crate::state::MANIFOLD_TOL.into()),
        ("STATE_TOL", crate::state::STATE_TOL.into()),
        ("MAX_BUFFER_BYTES", crate::alloc::MAX_BUFFER_BYTES.into()),
        ("MAX_SENSING_DELAY_STEPS", crate::vehicle::sensing::MAX_DELAY_STEPS.into()),
        ("FINAL_WINDOW", crate::sim::FINAL_WINDOW.into()),
        ("FINAL_WINDOW_TOL", crate::sim::FINAL_WINDOW_TOL.into()),
        ("RECORD_FIELDS", fields(&crate::stack::RECORD_FIELDS)),
        ("PARAMS_KEYS", names(&KEYS)),
        ("MAX_ORBIT_SAMPLES", crate::linear::MAX_ORBIT_SAMPLES.into()),
        ("DIAGNOSTIC_FIELDS", fields(&crate::diagnostics::DIAGNOSTIC_FIELDS)),
        ("TANGENT_NAMES", names(&crate::linear::TANGENT_NAMES)),
        ("INPUT_NAMES", names(&crate::linear::INPUT_NAMES)),
        ("HYBRID_DEFAULTS", hybrid_defaults()),
    ]
}

/// The hybrid cable's options as `hybrid_step` defaults them ([`HybridOptions::default`]):
/// `restitution`, `event_tol` (s), `tension_tol` (N), `contact_speed` (m/s),
/// `max_events_per_step`.
fn hybrid_defaults() -> Value {
    let o = crate::dynamics::hybrid::HybridOptions::default();
    Value::Dict(vec![
        ("restitution", o.restitution.into()),
        ("event_tol", o.event_tol.into()),
        ("tension_tol", o.tension_tol.into()),
        ("contact_speed", o.contact_speed.into()),
        ("max_events_per_step", o.max_events_per_step.into()),
    ])
}

/// The keywords of the Python `Lissajous` and their defaults (m, m, Hz, rad per world axis).
pub const LISSAJOUS_FIELDS: [(&str, [f64; 3]); 4] =
    [("center", [0.0; 3]), ("amplitude", [2.0, 1.0, 0.0]), ("frequency", [0.2, 0.4, 0.0]), ("phase", [0.0; 3])];

/// The Python `Lissajous` from its keywords in [`LISSAJOUS_FIELDS`]' order (None: the
/// default), each finite.
pub fn lissajous(given: [Option<Vector3<f64>>; 4]) -> Result<Lissajous> {
    let mut v = [Vector3::zeros(); 4];
    for ((out, x), (name, default)) in v.iter_mut().zip(given).zip(LISSAJOUS_FIELDS) {
        *out = x.unwrap_or(default.into());
        crate::error::check_finite(name, out.as_slice())?;
    }
    let [center, amplitude, frequency, phase] = v;
    Ok(Lissajous { center, amplitude, frequency, phase })
}

/// `rotors_step`'s command count `n` and rotor state from the shapes of its `thrust` (`(n,)`)
/// and `moment` (`(n, 3)`) and its rotor thrusts `started` for `k` rotors (`(n, k)`; zeros
/// when not given); else the shape error naming the argument.
pub fn rotor_state(thrust: &[usize], moment: &[usize], started: Option<(&[f64], &[usize])>, k: usize) -> ShapeResult<(usize, Vec<f64>)> {
    let n = match thrust {
        [n] => *n,
        s => return Err(ShapeError::new("thrust must have shape (N,)", s)),
    };
    match started {
        _ if moment != [n, 3] => Err(ShapeError::new(format!("moment must have shape ({n}, 3)"), moment)),
        None => Ok((n, vec![0.0; n * k])),
        Some((_, s)) if s != [n, k] => Err(ShapeError::new(format!("rotor_thrust must have shape ({n}, {k})"), s)),
        Some((v, _)) => Ok((n, v.to_vec())),
    }
}

/// A result whose error is a [`ShapeError`].
pub type ShapeResult<T> = std::result::Result<T, ShapeError>;

impl MinSnap {
    /// What the Python `repr` shows: `MinSnap(3 points, t = 0 .. 2 s, rest=True, order=4)`.
    pub fn describe(&self) -> String {
        let (t, rest) = (self.times(), if self.rest() { "True" } else { "False" });
        format!("MinSnap({} points, t = {} .. {} s, rest={rest}, order={})", t.len(), t[0], t[t.len() - 1], self.order())
    }
}

/// The value named `s` among the named `choices` (a Python keyword's string options); else
/// the error "`name` must be 'a' or 'b', got 's'".
pub fn choice<T: Clone>(name: &str, s: &str, choices: &[(&str, T)]) -> Result<T> {
    match choices.iter().find(|(k, _)| *k == s) {
        Some((_, v)) => Ok(v.clone()),
        None => {
            let names: Vec<String> = choices.iter().map(|(k, _)| format!("'{k}'")).collect();
            Err(Error::invalid(name, format!("'{s}'"), names.join(" or ")))
        }
    }
}

/// The name of `v` among `choices` (`"?"` for a value they lack).
pub fn name_of<T: PartialEq>(v: T, choices: &[(&'static str, T)]) -> &'static str {
    choices.iter().find(|(_, x)| *x == v).map_or("?", |(k, _)| k)
}

/// Columns `lo..lo + w` of the row-major rows of `width` entries in `out`, row after row.
pub fn columns(out: &[f64], width: usize, lo: usize, w: usize) -> Vec<f64> {
    out.chunks(width).flat_map(|r| r[lo..lo + w].iter().copied()).collect()
}

/// `Controller.compute`'s `dt`, the hold (s) of one call: None, or `> 0`.
pub fn hold(dt: Option<f64>) -> Result<Option<f64>> {
    dt.map(|d| crate::error::check_positive("dt", d)).transpose()
}

impl GeometricController {
    /// The offset controller of `variant` ([`GeometricController::paper`] or
    /// [`GeometricController::exact`]; Python's `variant` names are [`VARIANTS`]).
    pub fn of_variant(
        variant: Variant,
        model: Params,
        traj: std::sync::Arc<dyn crate::trajectory::Trajectory>,
        gains: Gains,
    ) -> Result<Self> {
        match variant {
            Variant::Paper => Self::paper(model, traj, gains),
            Variant::Exact => Self::exact(model, traj, gains),
        }
    }

    /// The controller with the hold compensation and Step 1's `w2` set where given (None:
    /// the design's default); a `w2` the variant does not allow is refused.
    pub fn with_options(mut self, hold_compensation: Option<bool>, w2: Option<W2>) -> Result<Self> {
        if let Some(h) = hold_compensation {
            self.set_hold_compensation(h);
        }
        if let Some(w) = w2 {
            self.set_w2(w)?;
        }
        Ok(self)
    }
}

/// Controller batches at least this large run on the thread pool (the state functions'
/// threshold is [`crate::state::PARALLEL_MIN`]).
pub const BATCH_PARALLEL_MIN: usize = 64;

/// The error of a call on a batch (`ControllerBatch`, `Batch`) that another call is using:
/// one object serves one call at a time.
pub const BATCH_IN_USE: &str =
    "the batch is in use by another call (another Python thread, or a callback of its own rows): a batch serves one call at a time; give each thread its own";

/// The largest controller batch (as the vector environment's `MAX_NUM_ENVS`).
pub const MAX_BATCH: i64 = 1_000_000;

/// Whether a batch of `n` systems on `threads` threads (None: every core) runs on the pool:
/// one thread, or a small batch, runs on the calling thread, without a pool hand-off.
pub fn runs_parallel(n: usize, threads: Option<usize>) -> bool {
    n >= BATCH_PARALLEL_MIN && threads != Some(1)
}

impl ActionMode {
    /// The residual mode with `residual_scale` when given, else the direct mode with `moment_scale`.
    pub fn new(residual_scale: Option<[f64; 4]>, moment_scale: f64) -> Self {
        residual_scale.map_or(ActionMode::Direct(moment_scale), ActionMode::Residual)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Omitted keywords are the defaults; a number for a diagonal is repeated; every
    /// field read back from `fields` rebuilds the same value.
    #[test]
    fn gains_fields_default_repeat_and_round_trip() {
        assert_eq!(Gains::from_fields(&[None; 7]).unwrap(), Gains::default());
        let mut f = [None; 7];
        f[0] = Some(Field::Num(3.0));
        f[6] = Some(Field::Num(0.2));
        let g = Gains::from_fields(&f).unwrap();
        assert_eq!((g.kx, g.eps, g.kv), (Vector3::repeat(3.0), 0.2, Gains::default().kv));
        assert_eq!(Gains::from_fields(&g.fields().map(|(_, v)| Some(v))).unwrap(), g);
        assert_eq!(g.fields().map(|(k, _)| k), GAIN_FIELDS.map(|(k, _)| k));
        f[2] = Some(Field::Num(-1.0));
        assert!(Gains::from_fields(&f).unwrap_err().to_string().starts_with("kq"));
    }

    /// A diagonal inertia is shown as its moments, another as the matrix; both rebuild the
    /// same parameters; the hash follows equality.
    #[test]
    fn params_fields_show_a_diagonal_inertia_as_moments_and_round_trip() {
        let p = Params::paper();
        assert_eq!(Params::from_fields(&[None; 6]).unwrap(), p);
        assert_eq!(p.fields()[2].1, Field::Vec3(p.inertia.diagonal()));
        let mut j = p.inertia;
        j[(0, 1)] = 1e-4;
        j[(1, 0)] = 1e-4;
        let q = Params::new(p.quad_mass, p.load_mass, j, p.cable_length, p.offset, p.gravity).unwrap();
        assert_eq!(q.fields()[2].1, Field::Mat3(j));
        for x in [p, q] {
            assert_eq!(Params::from_fields(&x.fields().map(|(_, v)| Some(v))).unwrap(), x);
        }
        assert_eq!(p.bits_hash(), Params::paper().bits_hash());
        assert_ne!(p.bits_hash(), q.bits_hash());
    }

    /// An inertia array of shape (3,) is a diagonal, (3, 3) a matrix, others are refused
    /// with the shape as NumPy prints it.
    /// A matrix field comes out row by row (checked against its entries), as rows or as a
    /// `(3, 3)` array; a vector as a list or a `(3,)` array; a number as a float either way.
    #[test]
    fn fields_as_values() {
        let m = Matrix3::from_fn(|i, j| (10 * i + j) as f64);
        let rows = |r: [[f64; 3]; 3]| Value::List(r.iter().map(|r| r.to_vec().into()).collect());
        assert_eq!(Field::Mat3(m).value(false), rows([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0], [20.0, 21.0, 22.0]]));
        assert_eq!(Field::Mat3(m).value(true), Value::array(vec![0.0, 1.0, 2.0, 10.0, 11.0, 12.0, 20.0, 21.0, 22.0], &[3, 3]));
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(Field::Vec3(v).value(false), Value::List(vec![1.0.into(), 2.0.into(), 3.0.into()]));
        assert_eq!(Field::Vec3(v).value(true), Value::array(vec![1.0, 2.0, 3.0], &[3]));
        assert_eq!(dict([("k", Field::Num(2.5))], true), Value::Dict(vec![("k", Value::F64(2.5))]));
    }

    /// Omitted Lissajous keywords are the defaults; a non-finite one is refused by name.
    #[test]
    fn lissajous_keywords() {
        let l = lissajous([None, Some(Vector3::new(1.0, 2.0, 3.0)), None, None]).unwrap();
        assert_eq!((l.center, l.amplitude, l.frequency), (Vector3::zeros(), Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.2, 0.4, 0.0)));
        let e = lissajous([None, None, None, Some(Vector3::new(0.0, f64::NAN, 0.0))]).unwrap_err().to_string();
        assert!(e.starts_with("phase[1] must be finite"), "{e}");
    }

    /// `rotors_step`'s shapes: the count from the thrusts, zeros or the given rotor state;
    /// each wrong shape is refused naming its argument and the shape expected.
    #[test]
    fn rotor_state_shapes() {
        assert_eq!(rotor_state(&[2], &[2, 3], None, 4), Ok((2, vec![0.0; 8])));
        assert_eq!(rotor_state(&[1], &[1, 3], Some((&[1.0, 2.0], &[1, 2])), 2), Ok((1, vec![1.0, 2.0])));
        let e = |r: ShapeResult<(usize, Vec<f64>)>| r.unwrap_err().to_string();
        assert_eq!(e(rotor_state(&[2, 1], &[2, 3], None, 4)), "thrust must have shape (N,), got shape (2, 1)");
        assert_eq!(e(rotor_state(&[2], &[3], None, 4)), "moment must have shape (2, 3), got shape (3,)");
        assert_eq!(e(rotor_state(&[1], &[1, 3], Some((&[1.0], &[1])), 2)), "rotor_thrust must have shape (1, 2), got shape (1,)");
    }

    /// The exported constants are the core's, once each, names as tuples of str.
    #[test]
    fn facts_are_the_cores() {
        let f = facts();
        let get = |k: &str| f.iter().find(|(n, _)| *n == k).map(|(_, v)| v.clone());
        assert_eq!(get("STATE_DIM"), Some(Value::Int(24)));
        assert_eq!(get("INPUT_NAMES"), Some(Value::Tuple(["f", "M.x", "M.y", "M.z"].map(|s| Value::Str(s.into())).to_vec())));
        assert!(matches!(get("RECORD_FIELDS"), Some(Value::Tuple(v)) if v.len() == crate::stack::RECORD_FIELDS.len()));
        let mut names: Vec<_> = f.iter().map(|(n, _)| *n).collect();
        names.dedup();
        assert_eq!(names.len(), f.len());
    }

    /// A waypoint trajectory shows its size, its time span, its rest flag and its order.
    #[test]
    fn min_snap_description() {
        let points = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0), Vector3::new(1.0, 1.0, 0.0)];
        let m = MinSnap::with_order(points, vec![0.0, 1.0, 2.5], true, 5).unwrap();
        assert_eq!(m.describe(), "MinSnap(3 points, t = 0 .. 2.5 s, rest=True, order=5)");
    }

    /// A choice is found by its name and named back; another name is refused listing them.
    #[test]
    fn choices_by_name() {
        assert_eq!(choice("variant", "exact", &VARIANTS).map(|v| name_of(v, &VARIANTS)), Ok("exact"));
        let e = choice("w2", "nope", &[("a", 1), ("b", 2)]).unwrap_err().to_string();
        assert_eq!(e, "w2 must be 'a' or 'b', got 'nope'");
    }

    #[test]
    fn inertia_arrays_are_read_by_shape() {
        let k = PARAMS_FIELDS[2].1;
        assert_eq!(k.from_array("inertia", &[3], &[1.0, 2.0, 3.0]).unwrap(), Field::Vec3(Vector3::new(1.0, 2.0, 3.0)));
        let m = k.from_array("inertia", &[3, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]).unwrap();
        assert_eq!(m.mat3()[(0, 1)], 2.0);
        let e = k.from_array("inertia", &[2], &[1.0, 2.0]).unwrap_err().to_string();
        assert_eq!(e, format!("inertia must be {INERTIA}, got shape (2,)"));
        assert_eq!(crate::error::fmt_shape(&[2, 24]), "(2, 24)");
    }

    /// The memory and errors survive packing; the error names follow the fields.
    #[test]
    fn memory_packs_and_unpacks() {
        let mem = Memory { w2c: Some(Vector3::new(1.0, 2.0, 3.0)), input: Some((4.0, Vector3::new(5.0, 6.0, 7.0))) };
        let e = TrackingErrors { e_omega: Vector3::new(8.0, 9.0, 10.0), ..TrackingErrors::default() };
        assert_eq!(unpack_memory("state", pack_memory(&mem, &e)), Ok((mem, e)));
        // A non-finite entry is refused, naming the part (a corrupted pickle).
        let bad = Memory { input: Some((f64::NAN, Vector3::zeros())), ..mem };
        let msg = unpack_memory("state[2]", pack_memory(&bad, &e)).unwrap_err().to_string();
        assert!(msg.starts_with("state[2][1] (the held thrust and moment) must be") && msg.ends_with("got [NaN, 0, 0, 0]"), "{msg}");
        assert_eq!(e.fields()[5], ("e_Omega", Field::Vec3(e.e_omega)));
    }

    /// Options override the design's defaults only where given; the exact variant refuses
    /// `w2 = "previous"`.
    #[test]
    fn controller_options_apply_where_given() {
        let traj: std::sync::Arc<dyn crate::trajectory::Trajectory> = std::sync::Arc::new(crate::trajectory::Circle::new(1.0, 0.3));
        let paper = || GeometricController::paper(Params::paper(), traj.clone(), Gains::default()).unwrap();
        let (h, w) = (paper().hold_compensation(), paper().w2());
        let same = paper().with_options(None, None).unwrap();
        assert_eq!((same.hold_compensation(), same.w2()), (h, w));
        let other = paper().with_options(Some(!h), Some(W2::Estimate)).unwrap();
        assert_eq!((other.hold_compensation(), other.w2()), (!h, W2::Estimate));
        let exact = GeometricController::exact(Params::paper(), traj, Gains::exact()).unwrap();
        assert!(exact.with_options(None, Some(W2::Previous)).is_err());
    }

    /// The pool only for big batches with more than one thread; the action mode by its argument.
    #[test]
    fn batch_policy_and_action_mode() {
        assert!(!runs_parallel(BATCH_PARALLEL_MIN - 1, None) && runs_parallel(BATCH_PARALLEL_MIN, None));
        assert!(!runs_parallel(BATCH_PARALLEL_MIN, Some(1)) && runs_parallel(BATCH_PARALLEL_MIN, Some(2)));
        assert_eq!(ActionMode::new(None, 0.5), ActionMode::Direct(0.5));
        assert_eq!(ActionMode::new(Some([1.0; 4]), 0.5), ActionMode::Residual([1.0; 4]));
    }

    /// The columns of two rows of width 4.
    #[test]
    fn columns_of_rows() {
        let out = [0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.0, 13.0];
        assert_eq!(columns(&out, 4, 0, 1), vec![0.0, 10.0]);
        assert_eq!(columns(&out, 4, 1, 3), vec![1.0, 2.0, 3.0, 11.0, 12.0, 13.0]);
    }
}
