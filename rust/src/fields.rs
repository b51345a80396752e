//! Results as the bindings hand them out: a tree of plain values ([`Value`]: numbers, strings,
//! arrays with their shape, lists, tuples and ordered dicts), built here from the core's
//! records ([`SimRecord`], [`Stacked`], [`Stability`], the stats), so that the field lists,
//! the shapes and the key order live in the core and the binding converts one tree.

use crate::control::Memory;
use crate::controller_batch::env_row;
use crate::diagnostics::{Diagnostics, DIAGNOSTIC_FIELDS};
use crate::dynamics::hybrid::Event;
use crate::linear::Stability;
use crate::present::columns;
use crate::sim::{SimRecord, TensionStats, ThrustStats, FINAL_WINDOW};
use crate::stack::{Column, ColumnBuf, Stacked};
use crate::state::{Systems, STATE_DIM};
use crate::vehicle::RotorStats;
use nalgebra::{Complex, DMatrix, Vector3};

/// The values of an array, flat row-major.
#[derive(Debug, Clone, PartialEq)]
pub enum Data {
    /// float64.
    F64(Vec<f64>),
    /// uint8 (the cable mode).
    U8(Vec<u8>),
    /// bool.
    Bool(Vec<bool>),
}

/// A plain value: what a Python result is made of.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// A bool.
    Bool(bool),
    /// An int.
    Int(u64),
    /// A float.
    F64(f64),
    /// A str.
    Str(String),
    /// An array of `shape` (its values flat row-major).
    Array(Data, Vec<usize>),
    /// A list.
    List(Vec<Value>),
    /// A tuple.
    Tuple(Vec<Value>),
    /// A dict, in this order.
    Dict(Vec<(&'static str, Value)>),
}

impl From<f64> for Value {
    fn from(x: f64) -> Self {
        Value::F64(x)
    }
}

impl From<usize> for Value {
    fn from(n: usize) -> Self {
        Value::Int(n as u64)
    }
}

impl From<bool> for Value {
    fn from(b: bool) -> Self {
        Value::Bool(b)
    }
}

impl From<String> for Value {
    fn from(s: String) -> Self {
        Value::Str(s)
    }
}

impl<T: Into<Value>> From<Option<T>> for Value {
    fn from(v: Option<T>) -> Self {
        v.map_or(Value::None, Into::into)
    }
}

impl<T: Into<Value>> From<Vec<T>> for Value {
    /// A list.
    fn from(v: Vec<T>) -> Self {
        Value::List(v.into_iter().map(Into::into).collect())
    }
}

impl Value {
    /// A float array of `shape`.
    pub fn array(v: Vec<f64>, shape: &[usize]) -> Self {
        Value::Array(Data::F64(v), shape.to_vec())
    }

    /// A 1-d float array.
    pub fn array1(v: Vec<f64>) -> Self {
        let n = v.len();
        Value::Array(Data::F64(v), vec![n])
    }

    /// A 1-d bool array.
    pub fn bools(v: Vec<bool>) -> Self {
        let n = v.len();
        Value::Array(Data::Bool(v), vec![n])
    }

    /// A `(3,)` float array.
    pub fn vec3(v: &Vector3<f64>) -> Self {
        Value::array(v.as_slice().to_vec(), &[3])
    }

    /// A matrix as a float array of the same shape.
    pub fn matrix(m: &DMatrix<f64>) -> Self {
        Value::array(m.transpose().as_slice().to_vec(), &[m.nrows(), m.ncols()])
    }

    /// `(re, im)` float arrays of complex numbers.
    pub fn complex(z: &[Complex<f64>]) -> Self {
        let part = |f: fn(&Complex<f64>) -> f64| Value::array(z.iter().map(f).collect(), &[z.len()]);
        Value::Tuple(vec![part(|c| c.re), part(|c| c.im)])
    }

    /// The entry `key` of a dict (`None` for another value or key).
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items.iter().find(|(k, _)| *k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The keys of a dict, in order (empty for another value).
    pub fn keys(&self) -> Vec<&'static str> {
        match self {
            Value::Dict(items) => items.iter().map(|(k, _)| *k).collect(),
            _ => Vec::new(),
        }
    }

    /// The shape of an array (`None` for another value).
    pub fn shape(&self) -> Option<&[usize]> {
        match self {
            Value::Array(_, shape) => Some(shape),
            _ => None,
        }
    }
}

/// A per-sample column of shape `lead + (width,)` (a width of 1 dropped).
fn column(col: ColumnBuf, lead: &[usize], width: usize) -> Value {
    let shape = if width == 1 { lead.to_vec() } else { [lead, &[width]].concat() };
    match col {
        Column::F64(v) => Value::Array(Data::F64(v), shape),
        Column::U8(v) => Value::Array(Data::U8(v), shape),
    }
}

/// The cable events as a list of `(time, kind, impulse)`.
pub fn events(events: &[Event]) -> Value {
    let one = |e: &Event| Value::Tuple(vec![e.time.into(), Value::Str(e.kind.name().into()), e.impulse.into()]);
    Value::List(events.iter().map(one).collect())
}

impl ThrustStats {
    /// The tally as a dict.
    pub fn value(&self) -> Value {
        Value::Dict(vec![
            ("samples", self.samples.into()),
            ("min", self.min.into()),
            ("max", self.max.into()),
            ("negative", self.negative.into()),
            ("first_negative", self.first_negative.into()),
            ("alternations", self.alternations.into()),
            ("first_alternation", self.first_alternation.into()),
        ])
    }
}

impl TensionStats {
    /// The tally as a dict.
    pub fn value(&self) -> Value {
        Value::Dict(vec![("samples", self.samples.into()), ("min", self.min.into()), ("min_time", self.min_time.into())])
    }
}

impl RotorStats {
    /// The tally as a dict (with `saturated_fraction`).
    pub fn value(&self) -> Value {
        Value::Dict(vec![
            ("samples", self.samples.into()),
            ("saturated", self.saturated.into()),
            ("saturated_fraction", self.saturated_fraction().into()),
            ("first_saturation", self.first_saturation.into()),
            ("negative", self.negative.into()),
            ("first_negative", self.first_negative.into()),
            ("min_command", self.min_command.into()),
            ("max_command", self.max_command.into()),
        ])
    }
}

/// A rotor tally or `None`.
fn rotor_stats(st: Option<&RotorStats>) -> Value {
    st.map_or(Value::None, RotorStats::value)
}

/// `rotor_thrust` of shape `lead + (k,)` (`None` without rotors).
fn rotor_thrust(thrust: Vec<f64>, lead: &[usize], k: usize) -> Value {
    match k {
        0 => Value::None,
        _ => Value::array(thrust, &[lead, &[k]].concat()),
    }
}

/// The controller diagnostics as a dict of `lead + (3,)` arrays (`R_c`: `lead + (3, 3)`).
pub fn diagnostics(cols: impl IntoIterator<Item = (&'static str, usize, Vec<f64>)>, lead: &[usize]) -> Value {
    let one = |(name, width, col): (&'static str, usize, Vec<f64>)| {
        let tail: &[usize] = if width == 9 { &[3, 3] } else { &[width] };
        (name, Value::array(col, &[lead, tail].concat()))
    };
    Value::Dict(cols.into_iter().map(one).collect())
}

impl Diagnostics {
    /// The samples as a dict of `(n, 3)` arrays (`R_c`: `(n, 3, 3)`) keyed by the field names.
    pub fn value(self) -> Value {
        let n = self.len();
        diagnostics(DIAGNOSTIC_FIELDS.into_iter().zip(self.columns).map(|((name, w), col)| (name, w, col)), &[n])
    }
}

impl SimRecord {
    /// What `simulate` returns: the diagnostics (or `None`), the rotor items, the columns of
    /// [`crate::stack::RECORD_FIELDS`] (`(n, width)`, a width of 1 dropped), the events and
    /// the tallies, and the final error (mean, std over [`FINAL_WINDOW`]; NaN when empty).
    pub fn into_value(mut self) -> Value {
        let n = self.len();
        let (fe, fe_std) = self.final_error(FINAL_WINDOW);
        let mut d = vec![
            ("final_error", fe.into()),
            ("final_error_std", fe_std.into()),
            ("diagnostics", self.diagnostics.take().map_or(Value::None, Diagnostics::value)),
            ("rotor_thrust", rotor_thrust(std::mem::take(&mut self.rotor_thrust), &[n], self.rotor_count)),
            ("rotor_stats", rotor_stats(self.rotor_stats.as_ref())),
        ];
        let tallies = [
            ("events", events(&self.events)),
            ("saturated_steps", self.saturated_steps.into()),
            ("first_saturation", self.first_saturation.into()),
            ("thrust_stats", self.thrust_stats.value()),
            ("tension_stats", self.tension_stats.value()),
        ];
        d.extend(self.into_columns().into_iter().map(|(name, w, col)| (name, column(col, &[n], w))));
        d.extend(tallies);
        Value::Dict(d)
    }
}

impl Stacked {
    /// What `simulate_many` returns (without `interrupted`): the rotor items, the
    /// diagnostics (`(N, M, ...)` or `None`), `t`, the columns `(N, M, width)`, the per-run
    /// events, final errors, divergence and tallies.
    pub fn into_value(self) -> Value {
        let lead = [self.runs, self.samples];
        let diag = (!self.diagnostics.is_empty()).then(|| diagnostics(self.diagnostics, &lead));
        let list = |v: Vec<Value>| Value::List(v);
        let mut d = vec![
            ("rotor_thrust", rotor_thrust(self.rotor_thrust, &lead, self.rotor_count)),
            ("rotor_stats", list(self.rotor_stats.iter().map(|s| rotor_stats(s.as_ref())).collect())),
            ("diagnostics", diag.into()),
            ("t", Value::array1(self.t)),
        ];
        d.extend(self.columns.into_iter().map(|(name, w, col)| (name, column(col, &lead, w))));
        let (sat, first): (Vec<usize>, Vec<Option<f64>>) = self.saturation.into_iter().unzip();
        d.extend([
            ("events", list(self.events.iter().map(|e| events(e)).collect())),
            ("final_error", Value::array1(self.final_error)),
            ("final_error_std", Value::array1(self.final_error_std)),
            ("diverged", Value::bools(self.diverged)),
            ("diverged_time", Value::array1(self.diverged_time)),
            ("messages", self.messages.into()),
            ("thrust_stats", list(self.thrust_stats.iter().map(ThrustStats::value).collect())),
            ("tension_stats", list(self.tension_stats.iter().map(TensionStats::value).collect())),
            ("saturated_steps", sat.into()),
            ("first_saturation", first.into()),
        ]);
        Value::Dict(d)
    }
}

impl Memory {
    /// `{"W2c": (3,) array or None, "input": (thrust, moment (3,)) or None}`.
    pub fn value(&self) -> Value {
        let input = self.input.map(|(f, m)| Value::Tuple(vec![f.into(), Value::vec3(&m)]));
        Value::Dict(vec![("W2c", self.w2c.as_ref().map(Value::vec3).into()), ("input", input.into())])
    }
}

impl Stability {
    /// The analysis as a dict (`memory`: `W2c` and the held `input`; complex values as
    /// `(re, im)`).
    pub fn value(&self) -> Value {
        Value::Dict(vec![
            ("period", self.period.into()),
            ("dt", self.dt.into()),
            ("steps", self.steps.into()),
            ("names", self.names.clone().into()),
            ("state", Value::array1(self.state.to_array().to_vec())),
            ("memory", self.memory.value()),
            ("monodromy", Value::matrix(&self.monodromy)),
            ("multipliers", Value::complex(&self.multipliers)),
            ("mode", Value::complex(&self.mode)),
            ("slowest_rate", self.slowest_rate.into()),
            ("residual", self.residual.into()),
        ])
    }
}

impl Systems {
    /// An output of `width` entries per system, `data` row-major: `(N, width)` for a batch
    /// (`(N,)` for width 1), `(width,)` for one system.
    pub fn rows(&self, data: Vec<f64>, width: usize) -> Value {
        match self.batch && width > 1 {
            true => Value::array(data, &[self.n, width]),
            false => Value::array1(data),
        }
    }

    /// One number per system: an `(N,)` array for a batch, a float for one system.
    pub fn scalars(&self, out: Vec<f64>) -> Value {
        match self.batch {
            true => Value::array1(out),
            false => Value::F64(out[0]),
        }
    }
}

/// `ControllerBatch.compute`'s result from its `(n, 4)` rows `[f, M]`: the thrusts `(n,)`
/// and the moments `(n, 3)`.
pub fn thrust_moment(out: &[f64], n: usize) -> Value {
    Value::Tuple(vec![Value::array1(columns(out, 4, 0, 1)), Value::array(columns(out, 4, 1, 3), &[n, 3])])
}

/// `EnvStepper.step`'s result from its `n` rows ([`env_row`]): the states `(n, 24)`, the
/// thrusts `(n,)`, the moments `(n, 3)`, whether each failed `(n,)`, the tensions `(n,)`,
/// the desired load states `(n, 3, 3)`, whether each failed because its controller refused
/// its state `(n,)` (`EnvStepper.refusal` says why).
pub fn env_outputs(out: &[f64], n: usize) -> Value {
    let part = |lo: usize, w: usize| columns(out, env_row::WIDTH, lo, w);
    let flag = |code: Option<f64>| {
        out.chunks(env_row::WIDTH).map(|r| code.map_or(r[env_row::FAILED] != 0.0, |c| r[env_row::FAILED] == c)).collect()
    };
    Value::Tuple(vec![
        Value::array(part(env_row::STATE, STATE_DIM), &[n, STATE_DIM]),
        Value::array1(part(env_row::THRUST, 1)),
        Value::array(part(env_row::MOMENT, 3), &[n, 3]),
        Value::bools(flag(None)),
        Value::array1(part(env_row::TENSION, 1)),
        Value::array(part(env_row::DESIRED, 9), &[n, 3, 3]),
        Value::bools(flag(Some(crate::controller_batch::REFUSED))),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stack::RECORD_FIELDS;

    /// A matrix comes out row-major with its shape (checked against its entries).
    #[test]
    fn matrix_is_row_major() {
        let m = DMatrix::from_fn(2, 3, |i, j| (10 * i + j) as f64);
        assert_eq!(Value::matrix(&m), Value::array(vec![0.0, 1.0, 2.0, 10.0, 11.0, 12.0], &[2, 3]));
    }

    /// A record of `n` samples gives every field of `RECORD_FIELDS` with shape `(n, width)`
    /// (`(n,)` for width 1), the tallies, and no rotor items without rotors.
    #[test]
    fn record_fields_and_shapes() {
        let n = 4;
        let rec = SimRecord {
            t: vec![0.0; n],
            states: vec![0.0; 24 * n],
            mode: vec![0; n],
            thrust: vec![0.0; n],
            moment: vec![0.0; 3 * n],
            tension: vec![0.0; n],
            desired: vec![0.0; 3 * n],
            load_error: vec![0.0; n],
            ..Default::default()
        };
        assert_eq!(rec.len(), n);
        let v = rec.into_value();
        for (name, w) in RECORD_FIELDS {
            let want: Vec<usize> = if w == 1 { vec![n] } else { vec![n, w] };
            assert_eq!(v.get(name).and_then(Value::shape), Some(want.as_slice()), "{name}");
        }
        assert!(matches!(v.get("mode"), Some(Value::Array(Data::U8(_), _))));
        for key in ["diagnostics", "rotor_thrust", "rotor_stats", "first_saturation"] {
            assert_eq!(v.get(key), Some(&Value::None), "{key}");
        }
        assert_eq!(v.get("saturated_steps"), Some(&Value::Int(0)));
        assert_eq!(v.get("events"), Some(&Value::List(vec![])));
        assert_eq!(v.get("tension_stats").map(Value::keys), Some(vec!["samples", "min", "min_time"]));
        // the final error is the record's own (zero errors: mean and std 0); none when empty
        assert_eq!((v.get("final_error"), v.get("final_error_std")), (Some(&Value::F64(0.0)), Some(&Value::F64(0.0))));
        let empty = SimRecord::default().into_value();
        assert!(matches!(empty.get("final_error"), Some(Value::F64(x)) if x.is_nan()));
    }

    /// Rotor thrusts get the shape `lead + (k,)`; the rotor tally its fraction.
    #[test]
    fn rotor_items() {
        assert_eq!(rotor_thrust(vec![1.0; 12], &[3], 4).shape(), Some([3, 4].as_slice()));
        let st = RotorStats { samples: 4, saturated: 1, ..RotorStats::new() };
        assert_eq!(st.value().get("saturated_fraction"), Some(&Value::F64(0.25)));
    }

    /// A state function's outputs keep the caller's shape: rows for a batch, one row or one
    /// float for one system.
    #[test]
    fn outputs_of_one_system_or_a_batch() {
        let (one, two) = (Systems { n: 1, batch: false }, Systems { n: 2, batch: true });
        assert_eq!(two.rows(vec![0.0; 6], 3).shape(), Some([2, 3].as_slice()));
        assert_eq!(two.rows(vec![0.0; 2], 1).shape(), Some([2].as_slice()));
        assert_eq!(one.rows(vec![0.0; 3], 3).shape(), Some([3].as_slice()));
        assert_eq!((one.scalars(vec![2.5]), two.scalars(vec![1.0, 2.0]).shape()), (Value::F64(2.5), Some([2].as_slice())));
    }

    /// The batch outputs are cut from their rows by column, each row's entries in order.
    #[test]
    fn batch_outputs_by_column() {
        let out: Vec<f64> = (0..8).map(f64::from).collect();
        let want = Value::Tuple(vec![Value::array1(vec![0.0, 4.0]), Value::array(vec![1.0, 2.0, 3.0, 5.0, 6.0, 7.0], &[2, 3])]);
        assert_eq!(thrust_moment(&out, 2), want);
        let mut rows = vec![0.0; 2 * env_row::WIDTH];
        rows[env_row::WIDTH + env_row::FAILED] = crate::controller_batch::STEP_FAILED;
        rows[env_row::WIDTH + env_row::TENSION] = 7.0;
        let Value::Tuple(items) = env_outputs(&rows, 2) else { panic!("a tuple") };
        assert_eq!(
            items.iter().map(|v| v.shape().unwrap().to_vec()).collect::<Vec<_>>(),
            [vec![2, 24], vec![2], vec![2, 3], vec![2], vec![2], vec![2, 3, 3], vec![2]]
        );
        assert_eq!(items[3], Value::bools(vec![false, true]));
        assert_eq!(items[4], Value::array1(vec![0.0, 7.0]));
        // A failed step is not a refusal; a refusal is both a failure and a refusal.
        assert_eq!(items[6], Value::bools(vec![false, false]));
        rows[env_row::FAILED] = crate::controller_batch::REFUSED;
        let Value::Tuple(items) = env_outputs(&rows, 2) else { panic!("a tuple") };
        assert_eq!((&items[3], &items[6]), (&Value::bools(vec![true, true]), &Value::bools(vec![true, false])));
    }

    /// The diagnostics' `R_c` (width 9) is `(.., 3, 3)`; the others `(.., width)`.
    #[test]
    fn diagnostics_shapes() {
        let d = diagnostics([("R_c", 9, vec![0.0; 18]), ("e_x", 3, vec![0.0; 6])], &[2]);
        assert_eq!(d.get("R_c").and_then(Value::shape), Some([2, 3, 3].as_slice()));
        assert_eq!(d.get("e_x").and_then(Value::shape), Some([2, 3].as_slice()));
    }
}
