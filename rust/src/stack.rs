//! A record's per-sample fields by name ([`RECORD_FIELDS`], the keys of the Python result),
//! and the stacking of many runs' records into `(N, M, width)` buffers padded with NaN after
//! a run's last sample ([`stack_records`], what `simulate_many` returns).

use crate::dynamics::hybrid::Event;
use crate::error::{Error, Result};
use crate::sim::{SimFailure, SimRecord, FINAL_WINDOW};
use crate::state::STATE_DIM;

/// The per-sample fields of a [`SimRecord`], in order, with their width per sample:
/// `t` (s), `states` (24, the layout of the sample's mode), `thrust` (N), `moment`
/// (3, N m, body), `tension` (N), `desired` (3, m, world), `load_error` (m), `mode` (0 taut,
/// 1 slack).
pub const RECORD_FIELDS: [(&str, usize); 8] =
    [("t", 1), ("states", STATE_DIM), ("thrust", 1), ("moment", 3), ("tension", 1), ("desired", 3), ("load_error", 1), ("mode", 1)];

/// The values of one per-sample field, flat row-major (`width` entries per sample).
#[derive(Debug, Clone, PartialEq)]
pub enum Column<T, U> {
    /// A float field, SI units.
    F64(T),
    /// The cable mode (0 taut, 1 slack).
    U8(U),
}

/// A borrowed column of one record.
pub type ColumnRef<'a> = Column<&'a [f64], &'a [u8]>;

/// An owned, stacked column.
pub type ColumnBuf = Column<Vec<f64>, Vec<u8>>;

impl SimRecord {
    /// The field `name` of [`RECORD_FIELDS`]; `None` for another name.
    pub fn column(&self, name: &str) -> Option<ColumnRef<'_>> {
        Some(match name {
            "t" => Column::F64(&self.t),
            "states" => Column::F64(&self.states),
            "thrust" => Column::F64(&self.thrust),
            "moment" => Column::F64(&self.moment),
            "tension" => Column::F64(&self.tension),
            "desired" => Column::F64(&self.desired),
            "load_error" => Column::F64(&self.load_error),
            "mode" => Column::U8(&self.mode),
            _ => return None,
        })
    }

    /// The per-sample fields by value, in the order of [`RECORD_FIELDS`] (name, width, values).
    pub fn into_columns(self) -> [(&'static str, usize, ColumnBuf); 8] {
        let f = |i: usize, v: Vec<f64>| (RECORD_FIELDS[i].0, RECORD_FIELDS[i].1, Column::F64(v));
        [
            f(0, self.t),
            f(1, self.states),
            f(2, self.thrust),
            f(3, self.moment),
            f(4, self.tension),
            f(5, self.desired),
            f(6, self.load_error),
            (RECORD_FIELDS[7].0, RECORD_FIELDS[7].1, Column::U8(self.mode)),
        ]
    }
}

/// The records of `N` runs stacked along a leading axis, `M` samples each (the longest run).
#[derive(Debug, Clone, PartialEq)]
pub struct Stacked {
    /// Number of runs `N`.
    pub runs: usize,
    /// Samples per run `M`.
    pub samples: usize,
    /// Sample times `(M,)`, s (those of a run that reached the end).
    pub t: Vec<f64>,
    /// The other fields of [`RECORD_FIELDS`] in order: name, width, `(N, M, width)` values,
    /// NaN (mode: 0) after a run's last sample.
    pub columns: Vec<(&'static str, usize, ColumnBuf)>,
    /// Every run's cable events.
    pub events: Vec<Vec<Event>>,
    /// Mean `load_error` over the last [`FINAL_WINDOW`] of each run, m (NaN if it stopped early).
    pub final_error: Vec<f64>,
    /// Its standard deviation, m (NaN if the run stopped early).
    pub final_error_std: Vec<f64>,
    /// Whether each run stopped early (diverged, a controller error, or Ctrl-C).
    pub diverged: Vec<bool>,
    /// When a run diverged or was interrupted, s (NaN otherwise).
    pub diverged_time: Vec<f64>,
    /// Why each run stopped early, if it did.
    pub messages: Vec<Option<String>>,
    /// Each run's commanded-thrust tally (every control sample).
    pub thrust_stats: Vec<crate::sim::ThrustStats>,
    /// Each run's taut-cable tension tally (every control sample).
    pub tension_stats: Vec<crate::sim::TensionStats>,
    /// Each run's count of clamped thrust samples, and the time of the first.
    pub saturation: Vec<(usize, Option<f64>)>,
    /// Rotors per run (0 without rotors; every run of a call has the same).
    pub rotor_count: usize,
    /// With rotors: the actual rotor thrusts `(N, M, rotor_count)`, N, NaN after a run's
    /// last sample (empty without rotors).
    pub rotor_thrust: Vec<f64>,
    /// Each run's rotor tally (None without rotors).
    pub rotor_stats: Vec<Option<crate::vehicle::RotorStats>>,
    /// With diagnostics ([`crate::many::simulate_many_stacked`]): each field of
    /// [`crate::diagnostics::DIAGNOSTIC_FIELDS`] as `(name, width, (N, M, width) values)`,
    /// NaN after a run's last sample (empty without).
    pub diagnostics: Vec<(&'static str, usize, Vec<f64>)>,
}

/// Stacks the outcomes of [`crate::sim::simulate_many`]. A run that could not reserve its
/// record is an error of the call ([`Error::TooBig`]), not a divergence.
pub fn stack_records(outcomes: Vec<std::result::Result<SimRecord, SimFailure>>) -> Result<Stacked> {
    if let Some(e) = outcomes.iter().find_map(|o| o.as_ref().err().filter(|f| matches!(f.error, Error::TooBig { .. }))) {
        return Err(e.error.clone());
    }
    let n = outcomes.len();
    let m = outcomes.iter().map(|o| o.as_ref().map_or_else(|f| f.record.len(), |r| r.len())).max().unwrap_or(0);
    // The totals were checked against MAX_SAMPLES by simulate_many.
    let field = "runs*duration/(dt*record_every)";
    let mut columns = Vec::with_capacity(RECORD_FIELDS.len() - 1);
    for (name, w) in &RECORD_FIELDS[1..] {
        let buf = match *name {
            "mode" => Column::U8(crate::alloc::try_filled(field, n * m * w, 0u8)?),
            _ => Column::F64(crate::alloc::try_filled(field, n * m * w, f64::NAN)?),
        };
        columns.push((*name, *w, buf));
    }
    let mut out = Stacked {
        runs: n,
        samples: m,
        t: crate::alloc::try_filled(field, m, f64::NAN)?,
        columns,
        events: Vec::with_capacity(n),
        final_error: vec![f64::NAN; n],
        final_error_std: vec![f64::NAN; n],
        diverged: vec![false; n],
        diverged_time: vec![f64::NAN; n],
        messages: vec![None; n],
        thrust_stats: Vec::with_capacity(n),
        tension_stats: Vec::with_capacity(n),
        saturation: Vec::with_capacity(n),
        rotor_count: 0,
        rotor_thrust: Vec::new(),
        rotor_stats: Vec::with_capacity(n),
        diagnostics: Vec::new(),
    };
    let rotors = outcomes.iter().map(|o| o.as_ref().map_or_else(|f| f.record.rotor_count, |r| r.rotor_count)).max().unwrap_or(0);
    if rotors > 0 {
        out.rotor_count = rotors;
        out.rotor_thrust = crate::alloc::try_filled(field, n * m * rotors, f64::NAN)?;
    }
    for (i, o) in outcomes.into_iter().enumerate() {
        let rec = match o {
            Ok(r) => {
                (out.final_error[i], out.final_error_std[i]) = r.final_error(FINAL_WINDOW);
                r
            }
            Err(fail) => {
                out.diverged[i] = true;
                if let Error::Diverged { time, .. } | Error::Interrupted { time, .. } = &fail.error {
                    out.diverged_time[i] = *time;
                }
                out.messages[i] = Some(fail.error.to_string());
                fail.record
            }
        };
        let k = rec.len();
        if k == m {
            out.t.copy_from_slice(&rec.t);
        }
        for (name, w, buf) in &mut out.columns {
            let range = i * m * *w..(i * m + k) * *w;
            match (buf, rec.column(name)) {
                (Column::F64(b), Some(Column::F64(src))) => b[range].copy_from_slice(src),
                (Column::U8(b), Some(Column::U8(src))) => b[range].copy_from_slice(src),
                _ => unreachable!("RECORD_FIELDS and SimRecord::column agree"),
            }
        }
        out.thrust_stats.push(rec.thrust_stats);
        out.tension_stats.push(rec.tension_stats);
        out.saturation.push((rec.saturated_steps, rec.first_saturation));
        if rotors > 0 {
            out.rotor_thrust[i * m * rotors..][..rec.rotor_thrust.len()].copy_from_slice(&rec.rotor_thrust);
        }
        out.rotor_stats.push(rec.rotor_stats);
        out.events.push(rec.events);
    }
    Ok(out)
}
