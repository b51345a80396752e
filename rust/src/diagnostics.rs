//! The controller's internals per recorded sample (issue 18.4): the tracking errors of
//! eq. 19-22 and the commanded quantities of Steps 1-4 (control.md §3), recorded by the
//! simulator when [`crate::sim::SimOptions::diagnostics`] is on.
//!
//! Each sample holds what the law computed for the input held from that sample, so the
//! recorded input is exactly the one applied (recording only copies). With hold
//! compensation (control.md §7 (3)) the law is evaluated at `t + dt/2` on the model's
//! prediction of the state there, and so are these values. A quantity that the controller
//! does not compute is NaN (the load errors of an attitude-only goal, everything of a
//! Python controller).

use crate::control::LawOutput;
use crate::error::{Error, Result};
use nalgebra::{Matrix3, Vector3};

/// The recorded fields, in order, with their width per sample, frames and units:
/// `e_x` (m, world) and `e_v` (m/s, world), eq. 22; `e_q` (world, dimensionless) and
/// `e_qdot` (1/s, world) against `q_c`, eq. 21; `e_R` (body, dimensionless) and `e_Omega`
/// (rad/s, body) against `R_c`, eq. 20; `q_c` (unit, world); `R_c` (9, row-major, body to
/// world); `W2c` (rad/s², body); `u_par` and `u_perp` (1/s², world), eq. 25-26.
pub const DIAGNOSTIC_FIELDS: [(&str, usize); 11] = [
    ("e_x", 3),
    ("e_v", 3),
    ("e_q", 3),
    ("e_qdot", 3),
    ("e_R", 3),
    ("e_Omega", 3),
    ("q_c", 3),
    ("R_c", 9),
    ("W2c", 3),
    ("u_par", 3),
    ("u_perp", 3),
];

/// Memory of one sample's diagnostics: 39 f64s.
pub const DIAGNOSTIC_BYTES_PER_SAMPLE: usize = 39 * 8;

/// The diagnostics of a run, one row per recorded sample: `columns[i]` holds the field
/// `DIAGNOSTIC_FIELDS[i]`, flat row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Diagnostics {
    /// The values of each field of [`DIAGNOSTIC_FIELDS`], in its order.
    pub columns: [Vec<f64>; 11],
}

const NAN3: [f64; 3] = [f64::NAN; 3];

fn opt3(v: Option<Vector3<f64>>) -> [f64; 3] {
    v.map_or(NAN3, |v| [v.x, v.y, v.z])
}

fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    let mut out = [0.0; 9];
    for (k, o) in out.iter_mut().enumerate() {
        *o = m[(k / 3, k % 3)];
    }
    out
}

/// Refuses diagnostics for `samples` recorded samples when the record and its diagnostics
/// together would exceed [`crate::alloc::MAX_BUFFER_BYTES`].
pub fn check_samples(samples: f64) -> Result<()> {
    let per = (crate::sim::BYTES_PER_SAMPLE + DIAGNOSTIC_BYTES_PER_SAMPLE) as f64;
    if samples * per > crate::alloc::MAX_BUFFER_BYTES as f64 {
        return Err(Error::TooBig {
            field: "diagnostics".to_string(),
            bytes: (samples * per) as u128,
            detail: format!("{samples:e} recorded samples with diagnostics, over the limit of 4 GiB; raise record_every"),
        });
    }
    Ok(())
}

impl Diagnostics {
    /// Room for exactly `n` samples, reserved fallibly (recording then never allocates).
    pub fn with_capacity(n: usize) -> Result<Self> {
        let mut d = Diagnostics::default();
        d.reserve(n)?;
        Ok(d)
    }

    /// Empties the columns and makes room for `n` samples, keeping buffers big enough.
    pub fn reserve(&mut self, n: usize) -> Result<()> {
        for (col, (_, w)) in self.columns.iter_mut().zip(DIAGNOSTIC_FIELDS) {
            col.clear();
            crate::alloc::reserve_empty("diagnostics", col, w * n)?;
        }
        Ok(())
    }

    /// Number of recorded samples.
    pub fn len(&self) -> usize {
        self.columns[0].len() / 3
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.columns[0].is_empty()
    }

    /// The field `name` of [`DIAGNOSTIC_FIELDS`] (flat row-major); `None` for another name.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        DIAGNOSTIC_FIELDS.iter().position(|(n, _)| *n == name).map(|i| self.columns[i].as_slice())
    }

    /// Appends one sample: the internals of the law evaluation `out` (NaN where undefined).
    #[inline]
    pub fn push(&mut self, out: &LawOutput) {
        let (e, i) = (&out.errors, &out.internals);
        let pos = |v: Vector3<f64>| opt3(i.position_loop.then_some(v));
        let by_q = |v: Vector3<f64>| opt3(i.q_c.map(|_| v));
        let by_r = |v: Vector3<f64>| opt3(i.rot_c.map(|_| v));
        let rows: [&[f64]; 11] = [
            &pos(e.e_x),
            &pos(e.e_v),
            &by_q(e.e_q),
            &by_q(e.e_qdot),
            &by_r(e.e_r),
            &by_r(e.e_omega),
            &opt3(i.q_c),
            &i.rot_c.map_or([f64::NAN; 9], |r| row_major(&r)),
            &opt3(i.w2c),
            &opt3(i.u_par),
            &opt3(i.u_perp),
        ];
        for (col, row) in self.columns.iter_mut().zip(rows) {
            col.extend_from_slice(row);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{Internals, TrackingErrors};

    #[test]
    fn undefined_quantities_are_nan_and_r_c_is_row_major() {
        let rot = Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0);
        let errors = TrackingErrors { e_x: Vector3::new(1.0, 2.0, 3.0), e_r: Vector3::new(4.0, 5.0, 6.0), ..Default::default() };
        let internals = Internals { rot_c: Some(rot), ..Default::default() };
        let out = LawOutput { thrust: 1.0, moment: Vector3::zeros(), w2c: None, errors, internals };
        let mut d = Diagnostics::with_capacity(1).unwrap();
        d.push(&out);
        assert_eq!(d.len(), 1);
        assert!(d.column("e_x").unwrap().iter().all(|x| x.is_nan()), "no position loop: e_x undefined");
        assert!(d.column("e_q").unwrap().iter().all(|x| x.is_nan()), "no q_c: e_q undefined");
        assert_eq!(d.column("e_R").unwrap(), &[4.0, 5.0, 6.0]);
        assert_eq!(d.column("R_c").unwrap(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        assert!(d.column("nope").is_none());
        let widths: usize = DIAGNOSTIC_FIELDS.iter().map(|f| f.1).sum();
        assert_eq!(widths * 8, DIAGNOSTIC_BYTES_PER_SAMPLE);
    }

    #[test]
    fn recording_changes_no_bit_of_the_run_and_e_x_is_the_recorded_error() {
        use crate::control::{Gains, GeometricController};
        use crate::sim::{simulate, SimOptions};
        use crate::state::TautState;
        use crate::trajectory::{Circle, Trajectory};
        use std::sync::Arc;
        let p = crate::Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(3.0, 0.3));
        let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
        let off = SimOptions { duration: 0.5, record_every: 7, ..SimOptions::default() };
        let on = SimOptions { diagnostics: true, ..off };
        let a = simulate(&p, &mut c, &TautState::paper_initial(), &off).unwrap();
        let mut b = simulate(&p, &mut c, &TautState::paper_initial(), &on).unwrap();
        let d = b.diagnostics.take().expect("diagnostics recorded");
        assert!(a.diagnostics.is_none());
        assert_eq!(a, b, "the run is the same bit for bit");
        assert_eq!(d.len(), b.len());
        // e_x = x_L − x_L^d, the same subtraction as the recorded load error's.
        for (k, e) in d.column("e_x").unwrap().chunks(3).enumerate() {
            let x_l = &b.states[24 * k..24 * k + 3];
            let x_d = &b.desired[3 * k..3 * k + 3];
            assert_eq!([x_l[0] - x_d[0], x_l[1] - x_d[1], x_l[2] - x_d[2]], [e[0], e[1], e[2]]);
        }
    }
}
