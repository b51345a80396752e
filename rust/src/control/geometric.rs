//! The geometric controller of Section IV (Steps 1-5, eq. 23-31) as corrected in
//! control.md §3, for the offset model (C_O) and, with r = 0 in its model, the zero-offset
//! controller C_Z (§4). The exact variant of control.md §7 swaps the feed-forward map and
//! the Ω̇ estimate; the hold compensation of §7 (3) is available to both.

use super::attitude::Base;
use super::errors::TrackingErrors;
use super::steps;
use super::table::Ahead;
use super::{Cancel, Controller, Gains, Internals, LawOutput, Memory};
use crate::error::{fmt_real, Error, Result};
use crate::flatness::{flat_reference_of, FlatReference};
use crate::math::{e3, lift3, lift33, re, Real};
use crate::params::Params;
use crate::state::TautState;
use crate::trajectory::Trajectory;
use nalgebra::{Matrix3, Vector3};
use std::sync::Arc;

/// Which form of the offset controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// control.md §3: the low-angular-acceleration flat map, W2 from the previous step,
    /// the Ω̇ term of eq. 26 dropped.
    Paper,
    /// control.md §7: the exact flat map, the feedback-free Ω̇ estimate in Steps 2 and 3.
    Exact,
}

/// Which `W2` Step 1 uses (control.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum W2 {
    /// The previous sample's `W2c` (the paper variant's default; eq. 23 with the flat
    /// `R_d` at the first sample). A discrete loop whose gain exceeds 1 in some transient
    /// states: the thrust then flips up and down on alternate samples.
    Previous,
    /// The feedback-free estimate `w = −Ω × (RᵀR_dΩ_d) + RᵀR_dΩ̇_d` of control.md §7 (2)
    /// (flat `R_d`): no memory, no alternation. The exact variant always uses it.
    Estimate,
}

/// A source of the flat feed-forward along the desired trajectory.
pub trait ReferenceMap: Send + Sync {
    /// The nominal state and input at time `t` (s).
    fn at(&self, t: f64) -> FlatReference;

    /// Whether [`ReferenceMap::at`] may be evaluated on worker threads, ahead of time (a
    /// map over a trajectory that calls back into an interpreter may not).
    fn parallel_safe(&self) -> bool {
        true
    }
}

/// The paper's flat map (control.md §1) of a trajectory, with the offset `r` of the
/// controller's model (zero for C_Z).
pub struct PaperMap {
    /// The controller's model.
    pub model: Params,
    /// The desired load trajectory.
    pub traj: Arc<dyn Trajectory>,
}

impl ReferenceMap for PaperMap {
    fn at(&self, t: f64) -> FlatReference {
        flat_reference_of(&self.model, &*self.traj, t, &self.model.offset)
    }

    fn parallel_safe(&self) -> bool {
        self.traj.parallel_safe()
    }
}

pub use super::table::ReferenceTable;

/// Runs longer than this many grid points evaluate the feed-forward on the fly.
const MAX_TABLE: usize = 4_000_000;

/// The exact flat map of control.md §7 (1) (the boundary-value solve of
/// [`crate::exact::ExactFlatMap`]), evaluated with the trajectory's own derivatives.
pub struct ExactMap {
    /// The periodic solution.
    pub map: crate::exact::ExactFlatMap,
    /// The desired load trajectory it was solved for.
    pub traj: Arc<dyn Trajectory>,
}

impl ReferenceMap for ExactMap {
    fn at(&self, t: f64) -> FlatReference {
        self.map.eval_with_derivatives(t, &self.traj.derivatives(t))
    }

    fn parallel_safe(&self) -> bool {
        self.traj.parallel_safe()
    }
}

/// The exact flat map of control.md §7 (1) for a reference at rest outside a finite
/// interval (the finite-horizon solve of [`crate::exact::finite::FiniteExactFlatMap`]),
/// evaluated with the trajectory's own derivatives.
pub struct ExactFiniteMap {
    /// The finite-horizon solution.
    pub map: crate::exact::finite::FiniteExactFlatMap,
    /// The desired load trajectory it was solved for.
    pub traj: Arc<dyn Trajectory>,
}

impl ReferenceMap for ExactFiniteMap {
    fn at(&self, t: f64) -> FlatReference {
        self.map.eval_with_derivatives(t, &self.traj.derivatives(t))
    }

    fn parallel_safe(&self) -> bool {
        self.traj.parallel_safe()
    }
}

/// The offset controller C_O (or, with a zero-offset model, C_Z).
#[derive(Clone)]
pub struct GeometricController {
    base: Base,
    table: Option<Arc<ReferenceTable>>,
    traj: Arc<dyn Trajectory>,
    map: Arc<dyn ReferenceMap>,
    variant: Variant,
    w2: W2,
}

impl GeometricController {
    /// C_O with the paper's flat map (control.md §3). `model` is what the controller
    /// believes about the plant (its offset enters Steps 2, 3, 5 and the flat map).
    pub fn paper(model: Params, traj: Arc<dyn Trajectory>, gains: Gains) -> Result<Self> {
        let map: Arc<dyn ReferenceMap> = Arc::new(PaperMap { model, traj: traj.clone() });
        Self::with_map(model, traj, map, gains, Variant::Paper)
    }

    /// C_Z (control.md §4): the same design with r = 0 inside (model and flat map).
    pub fn zero_offset(model: Params, traj: Arc<dyn Trajectory>, gains: Gains) -> Result<Self> {
        let m0 = model.with_offset(Vector3::zeros())?;
        Self::paper(m0, traj, gains)
    }

    /// The exact offset controller of control.md §7: the exact flat map (solved once,
    /// here), the feedback-free Ω̇ estimate in Steps 2-3, and hold compensation on.
    /// A periodic reference (`traj.period()` is `Some`) is solved over one period
    /// ([`crate::exact::ExactFlatMap`]), one at rest outside a finite interval
    /// (`traj.rest_interval()` is `Some`) as a two-point boundary-value problem
    /// ([`crate::exact::finite::FiniteExactFlatMap`]); any other reference is refused.
    pub fn exact(model: Params, traj: Arc<dyn Trajectory>, gains: Gains) -> Result<Self> {
        let map: Arc<dyn ReferenceMap> = if traj.period().is_some() {
            let (map, _) = crate::exact::ExactFlatMap::solve(&model, traj.as_ref(), &crate::exact::ExactOptions::default())?;
            Arc::new(ExactMap { map, traj: traj.clone() })
        } else if traj.rest_interval().is_some() {
            let opts = crate::exact::finite::FiniteOptions::default();
            let (map, _) = crate::exact::finite::FiniteExactFlatMap::solve(&model, traj.as_ref(), &opts)?;
            Arc::new(ExactFiniteMap { map, traj: traj.clone() })
        } else if let Some(why) = traj.exact_refusal() {
            return Err(Error::invalid(
                "trajectory",
                why,
                "for variant='exact', a periodic reference or one at rest outside a finite interval",
            ));
        } else {
            return Err(Error::invalid(
                "trajectory",
                "a reference with neither a period nor a rest interval",
                "for variant='exact', a periodic reference (Circle, Hover, Fourier, a `period`) or one at rest outside \
                 a finite interval (a `rest_interval` (t0, t1))",
            ));
        };
        Self::with_map(model, traj, map, gains, Variant::Exact)
    }

    /// A controller with any feed-forward map (the exact map of §7 for `Variant::Exact`).
    pub fn with_map(model: Params, traj: Arc<dyn Trajectory>, map: Arc<dyn ReferenceMap>, gains: Gains, variant: Variant) -> Result<Self> {
        Ok(GeometricController {
            base: Base::new(model, gains, variant == Variant::Exact)?,
            table: None,
            traj,
            map,
            variant,
            w2: if variant == Variant::Exact { W2::Estimate } else { W2::Previous },
        })
    }

    /// Chooses Step 1's `W2` (default: [`W2::Previous`] for the paper variant). The exact
    /// variant needs [`W2::Estimate`] (its Step 3 uses the same estimate).
    pub fn set_w2(&mut self, w2: W2) -> Result<()> {
        if self.variant == Variant::Exact && w2 == W2::Previous {
            return Err(Error::invalid("w2", "'previous'", "'estimate' for variant='exact' (control.md §7 (2))"));
        }
        self.w2 = w2;
        Ok(())
    }

    /// Step 1's `W2`.
    pub fn w2(&self) -> W2 {
        self.w2
    }

    /// Turns the zero-order-hold compensation of control.md §7 (3) on or off (default: on
    /// for the exact variant, off for the paper's).
    pub fn set_hold_compensation(&mut self, on: bool) {
        self.base.hold_compensation = on;
    }

    /// Whether hold compensation is on.
    pub fn hold_compensation(&self) -> bool {
        self.base.hold_compensation
    }

    /// The controller's model of the plant.
    pub fn model(&self) -> &Params {
        &self.base.model
    }

    /// The gains.
    pub fn gains(&self) -> &Gains {
        &self.base.gains
    }

    /// The variant.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// The desired load trajectory.
    pub fn trajectory(&self) -> &Arc<dyn Trajectory> {
        &self.traj
    }

    /// The flat feed-forward at `t` (from the precomputed table when `t` is on its grid).
    pub fn reference(&self, t: f64) -> FlatReference {
        match self.table.as_ref().and_then(|tab| tab.peek(t)) {
            Some(r) => *r,
            None => self.map.at(t),
        }
    }

    /// The state on the controller's flat reference at `t` ([`FlatReference::state`]: the
    /// load on x_L^d, the cable along q_d, the quadrotor at R_d, Ω_d; for the exact variant
    /// its exact map); an error if the reference is not finite there.
    pub fn reference_state(&self, t: f64) -> Result<TautState> {
        Ok(self.reference_checked(t)?.state())
    }

    /// [`Self::reference`], refused where it is not finite (the error says why it can be).
    pub fn reference_checked(&self, t: f64) -> Result<FlatReference> {
        let fr = self.reference(t);
        if !fr.is_finite() {
            return Err(super::refusal::refused_reference(&self.base.model, self.traj.as_ref(), t, &fr));
        }
        Ok(fr)
    }

    /// `e` with the diagnosis of a refused reference ([`refused_at`]'s error, which names only
    /// the time) added: the causes that apply to [`Self::reference`] there. Other errors
    /// pass unchanged.
    #[cold]
    #[inline(never)]
    fn explained(&self, e: Error) -> Error {
        match &e {
            Error::Invalid { field, value, .. } if value == REFUSED => match field.strip_prefix(REFUSED_AT).map(str::parse::<f64>) {
                Some(Ok(t)) => super::refusal::refused_reference(&self.base.model, self.traj.as_ref(), t, &self.reference(t)),
                _ => e,
            },
            _ => e,
        }
    }

    /// The precomputed feed-forward table, if any (shared by clones).
    pub fn table(&self) -> Option<&Arc<ReferenceTable>> {
        self.table.as_ref()
    }

    /// Steps 1-5 at time `t` on state `s`, from the memory `mem`.
    #[inline]
    fn steps(&self, t: f64, s: &TautState, mem: &Memory) -> Result<LawOutput> {
        let out = self.steps_f64(t, s, mem).map_err(|e| self.explained(e))?;
        Ok(LawOutput { thrust: out.thrust, moment: out.moment, w2c: Some(out.w2c), errors: out.errors, internals: out.internals })
    }

    /// [`Self::steps`] as a [`GenericLaw`]: what [`Controller::compute`] reads without
    /// building (and copying) a [`LawOutput`].
    #[inline(always)]
    fn steps_f64(&self, t: f64, s: &TautState, mem: &Memory) -> Result<GenericLaw<f64>> {
        // The table's entry is borrowed, not copied (a reference is 296 bytes), and not
        // checked again (`ReferenceTable::build` keeps only finite tables).
        match self.table.as_ref().and_then(|tab| tab.get(t)) {
            Some(fr) => self.steps_of(t, fr, s, mem.w2c, false),
            None => self.steps_of(t, &self.map.at(t), s, mem.w2c, true),
        }
    }

    /// Steps 1-5 at time `t` (s) on the state `s`, with the previous sample's `W2c`
    /// (rad/s², body; `None` at the first sample), in any scalar `T` (`f64`, or dual numbers
    /// for [`crate::linear`]); `fr` is the `f64` feed-forward [`Self::reference`] at `t`.
    /// `W2c` is read only with [`W2::Previous`].
    pub fn steps_generic<T: Real>(
        &self,
        t: f64,
        fr: &FlatReference,
        s: &TautState<T>,
        w2c_prev: Option<Vector3<T>>,
    ) -> Result<GenericLaw<T>> {
        self.steps_of(t, fr, s, w2c_prev, true).map_err(|e| self.explained(e))
    }

    /// [`Self::steps_generic`]; `check = false` skips the finiteness check of `fr` (for a
    /// reference known to be finite).
    #[inline(always)]
    fn steps_of<T: Real>(
        &self,
        t: f64,
        fr: &FlatReference,
        s: &TautState<T>,
        w2c_prev: Option<Vector3<T>>,
        check: bool,
    ) -> Result<GenericLaw<T>> {
        let (p, k) = (&self.base.model.cast::<T>(), &self.base.gains_of::<T>());
        if check && !fr.is_finite() {
            return Err(refused_at(t));
        }
        let (fr_x_l, fr_v_l, fr_a_l) = (lift3::<T>(&fr.x_l), lift3::<T>(&fr.v_l), lift3::<T>(&fr.a_l));
        let (fr_rot_d, fr_omega_d, fr_omega_d_dot) = (lift33::<T>(&fr.rot_d), lift3::<T>(&fr.omega_d), lift3::<T>(&fr.omega_d_dot));
        // Step 1 (eq. 23): feed-forward and PD wrench.
        let e_x = s.x_l - fr_x_l;
        let e_v = s.v_l - fr_v_l;
        let w1 = fr_a_l + e3() * p.gravity - k.kx.component_mul(&e_x) - k.kv.component_mul(&e_v);
        let w2 = match self.w2 {
            // The previous step's W2c; eq. 23 with the flat R_d at the first step.
            W2::Previous => w2c_prev.unwrap_or_else(|| steps::attitude_wrench(k, s, &fr_rot_d, &fr_omega_d, &fr_omega_d_dot).0),
            // control.md §7 (2): the feedback-free estimate of Ω̇.
            W2::Estimate => steps::feedforward_wrench(s, &fr_rot_d, &fr_omega_d, &fr_omega_d_dot),
        };

        // Step 2 (eq. 24-25, with A11 evaluated at q = q_c as control.md §3 explains).
        let c = steps::cable_terms(p, s);
        let (n, u_par) = steps::parallel_input(p, s, &c, &w1, &w2);
        let n_norm = n.norm();
        if !(re(n_norm) > 0.0 && re(n_norm).is_finite()) {
            return Err(wrench_refused(t, fr, re(n_norm)));
        }
        let q_c = -n * (T::one() / n_norm); // one division (see steps::thrust_and_attitude)

        // Step 3 (eq. 26, PD sign fixed): cancel the load-acceleration effects on q.
        let (mut u_perp, e_q, e_qdot) = steps::perpendicular_input(k, p, s, &c, &q_c, &lift3(&fr.q_d_dot), &lift3(&fr.q_d_ddot));
        if self.variant == Variant::Exact {
            // The term (1/L) q̂² R hat(Ω̇) r that the paper drops, with Ω̇ estimated by w.
            u_perp += steps::hat_q2(&s.q, &(s.rot * w2.cross(&p.offset))) / p.cable_length;
        }

        // Step 4 (eq. 27-30): thrust and commanded attitude.
        let b1d = lift3(&self.traj.yaw_direction(t));
        let (thrust, rot_c) = steps::thrust_and_attitude(p, s, &u_par, &u_perp, &b1d, "the heading b1d")?;
        let (w2c, e_r, e_omega) = steps::attitude_wrench(k, s, &rot_c, &fr_omega_d, &fr_omega_d_dot);

        // Step 5 (eq. 31, expanded): M = Ω×JΩ + A21 W1 + A22 W2c − G2 u∥ − d2.
        let moment = steps::moment(p, s, &c, &w1, &w2c, &u_par);

        super::check_input(thrust, &moment)?;
        let errors = TrackingErrors { e_x, e_v, e_q, e_qdot, e_r, e_omega }.real();
        let (r3, r33) = (|v: &Vector3<T>| v.map(re), |m: &Matrix3<T>| m.map(re));
        let internals = Internals {
            position_loop: true,
            q_c: Some(r3(&q_c)),
            rot_c: Some(r33(&rot_c)),
            w2c: Some(r3(&w2c)),
            u_par: Some(r3(&u_par)),
            u_perp: Some(r3(&u_perp)),
        };
        Ok(GenericLaw { thrust, moment, w2c, errors, internals })
    }
}

/// One evaluation of [`GeometricController::steps_generic`] in the scalar `T`.
#[derive(Debug, Clone, Copy)]
pub struct GenericLaw<T> {
    /// Thrust, N (along b3).
    pub thrust: T,
    /// Moment, N m, body.
    pub moment: Vector3<T>,
    /// Step 4's `W2c` (rad/s², body): the next sample's memory.
    pub w2c: Vector3<T>,
    /// The tracking errors (real parts).
    pub errors: TrackingErrors,
    /// The law's internals q_c, R_c, W2c, u∥, u⊥ (real parts; [`Internals`]).
    pub internals: Internals,
}

impl Controller for GeometricController {
    super::attitude::base_methods!();

    #[inline]
    fn law(&self, t: f64, s: &TautState, mem: &Memory) -> Result<LawOutput> {
        self.steps(t, s, mem)
    }

    /// The provided [`Controller::compute`] (the law where [`Controller::law_held`]
    /// evaluates it, then the same memory update as [`Controller::compute_output`]) without
    /// the [`LawOutput`]: the same input and memory, bit for bit, and the internals that
    /// nobody reads are never stored (the closed loop's step between recorded samples).
    /// Compiled for AVX2 too, chosen at run time (the same bits; `crate::multiversion`).
    #[inline]
    fn compute(&mut self, t: f64, s: &TautState, hold: Option<f64>) -> Result<(f64, Vector3<f64>)> {
        crate::multiversion::run(
            #[inline(always)]
            || {
                let mem = self.base.memory;
                let out = match super::hold_point(hold, self.base.hold_compensation, Some(&self.base.model), t, s, mem.input)? {
                    Some((t_mid, predicted)) => self.steps_f64(t_mid, &predicted, &mem)?,
                    None => self.steps_f64(t, s, &mem)?,
                };
                self.base.memory = Memory { w2c: Some(out.w2c), input: Some((out.thrust, out.moment)) };
                self.base.errors = out.errors;
                Ok((out.thrust, out.moment))
            },
        )
        .map_err(|e| self.explained(e))
    }

    fn desired_load_position(&self, t: f64) -> Option<Vector3<f64>> {
        // On the table's grid the map's x_L (from the table when filled), so that which
        // samples a helper had reached changes nothing even for a map whose x_L is not the
        // trajectory's position (the paper's and the exact maps copy it).
        match self.table.as_ref().and_then(|tab| tab.on_grid(t)) {
            Some(Some(r)) => Some(r.x_l),
            Some(None) => Some(self.map.at(t).x_l),
            None => Some(self.traj.derivatives(t)[0]),
        }
    }

    fn prepare(&mut self, t0: f64, dt: f64, steps: usize, cancel: &Cancel) {
        if let Some((tab, n)) = self.table_for(t0, dt, steps) {
            tab.fill_all(n, cancel);
        }
    }

    fn prepare_ahead(&mut self, t0: f64, dt: f64, steps: usize, _cancel: &Cancel) -> Ahead {
        if rayon::current_thread_index().is_some() {
            // On a pool worker (simulate_many's runs, each a whole system): no extra worker is
            // held and no table built; a fitting one (the shared prototype's) is used.
            return Ahead::default();
        }
        match self.table_for(t0, dt, steps) {
            Some((tab, n)) if rayon::current_num_threads() > 1 && !tab.is_filled(n) => Ahead::spawn(tab, n),
            _ => Ahead::default(), // one thread: the loop fills the table itself as it goes
        }
    }
}

impl GeometricController {
    /// The table for the grid of a run of `steps` steps of `dt` from `t0` (the fitting one
    /// this controller holds, else a new empty one, kept), and how many of its points the
    /// run reads; `None` for a map that must stay on the caller's thread or a run too long.
    fn table_for(&mut self, t0: f64, dt: f64, steps: usize) -> Option<(Arc<ReferenceTable>, usize)> {
        if !self.map.parallel_safe() {
            return None; // evaluated on the fly, on the caller's thread
        }
        // With hold compensation the law is evaluated at mid-step too.
        let (h, n) = if self.base.hold_compensation { (0.5 * dt, 2 * steps + 2) } else { (dt, steps + 1) };
        if !self.table.as_ref().is_some_and(|tab| tab.fits(t0, h, n)) {
            self.table = (n <= MAX_TABLE).then(|| ReferenceTable::new(self.map.clone(), t0, h, n).map(Arc::new)).flatten();
        }
        self.table.clone().map(|tab| (tab, n))
    }
}

/// The value of [`refused_at`]'s error (its field: [`REFUSED_AT`] and the time).
const REFUSED: &str = "none";
use super::refusal::{DEFINED, REFUSED_AT};

/// The error of the law's reference refused at `t` (s), naming only the time: the law's
/// entry points add the causes ([`GeometricController::explained`]). Out of line and given
/// only `t`, because with more arguments this branch kept LLVM from inlining the law into
/// the AVX2 build of `compute` (7 % more instructions per call). `{t}` prints the shortest
/// decimal that parses back to the same `f64`, so the entry points read the time back exactly.
#[cold]
#[inline(never)]
fn refused_at(t: f64) -> Error {
    Error::invalid(format!("{REFUSED_AT}{t}"), REFUSED, DEFINED)
}

/// The error of a controller wrench `N` of norm `n` that is zero (free fall) or not finite
/// (a finite flat reference at `t` whose numbers overflow it). Cold: kept out of the step.
#[cold]
#[inline(never)]
fn wrench_refused(t: f64, fr: &FlatReference, n: f64) -> Error {
    let why = if n == 0.0 {
        "nonzero (the desired load acceleration must not be free fall)".to_string()
    } else {
        format!(
            "finite (it overflowed: the flat reference at t = {t} is too large for the controller, |ẍ_L^d| = {} m/s², |Ω_d| = {} rad/s, |Ω̇_d| = {} rad/s²)",
            fmt_real(fr.a_l.norm()),
            fmt_real(fr.omega_d.norm()),
            fmt_real(fr.omega_d_dot.norm())
        )
    };
    Error::invalid("controller wrench N", n, why)
}

#[cfg(test)]
mod tests {
    //! At the hover equilibrium C_O returns the equilibrium input: f = (m_Q + m_L) g and the
    //! trim moment m_L g (r × e3).
    use super::*;
    use crate::trajectory::Hover;

    /// Every entry point of the law that can meet a refused reference (compute, its hold
    /// point, compute_output, law, steps_generic, reference_checked) names the cause, not
    /// only the time that the hot path's `refused_at` carries.
    #[test]
    fn every_entry_point_explains_a_refused_reference() {
        use crate::trajectory::Circle;
        let p = Params::paper();
        let mut c = GeometricController::paper(p, Arc::new(Circle::new(3.0, 2.0)), Gains::default()).unwrap();
        let s = TautState::paper_initial();
        let mem = Memory::default();
        let fr = c.reference(0.25);
        let msgs = [
            c.compute(0.25, &s, None).unwrap_err(),
            c.compute(0.25, &s, Some(1e-3)).unwrap_err(),
            c.compute_output(0.25, &s, None).unwrap_err(),
            c.law(0.25, &s, &mem).unwrap_err(),
            c.steps_generic(0.25, &fr, &s, None).unwrap_err(),
            c.reference_checked(0.25).unwrap_err(),
        ]
        .map(|e| e.to_string());
        for m in &msgs {
            assert!(m.contains("the flat reference at t = 0.25") && m.contains("did not converge"), "{m}");
        }
        assert_eq!(refused_at(0.1 + 0.2).to_string(), format!("{REFUSED_AT}{} must be defined, got {REFUSED}", 0.1 + 0.2));
        assert!(msgs.iter().all(|m| m.contains("must be defined, got none: the flat map")), "{msgs:?}");
    }
    #[test]
    fn offset_controller_returns_the_trim_input_at_hover() {
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Hover { point: Vector3::new(1.0, 2.0, 3.0) });
        let mut c = GeometricController::paper(p, traj, Gains::default()).unwrap();
        let s = TautState::hover(Vector3::new(1.0, 2.0, 3.0), 0.0);
        let (f, m) = c.compute(0.0, &s, None).unwrap();
        let (f0, m0) = p.hover_input();
        assert!((f - f0).abs() < 1e-12, "f = {f}, expected {f0}");
        assert!((m - m0).norm() < 1e-12, "M = {m}, expected {m0}");
        // The zero-offset controller does not know the trim moment.
        let traj: Arc<dyn Trajectory> = Arc::new(Hover { point: Vector3::new(1.0, 2.0, 3.0) });
        let mut z = GeometricController::zero_offset(p, traj, Gains::default()).unwrap();
        let (_, mz) = z.compute(0.0, &s, None).unwrap();
        assert!(mz.norm() < 1e-12, "C_Z moment {mz}");
    }

    #[test]
    fn compute_gives_the_bits_and_memory_of_compute_output() {
        // `GeometricController::compute` skips the `LawOutput` of the provided method: on and
        // off the table, with and without the hold compensation, both must return the same
        // input and leave the same memory and errors, sample after sample.
        use crate::trajectory::Circle;
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(Circle::new(1.0, 0.3));
        let dt = 1e-3;
        for (hold, table) in [(false, false), (false, true), (true, false), (true, true)] {
            let mut a = GeometricController::paper(p, traj.clone(), Gains::default()).unwrap();
            a.set_hold_compensation(hold);
            if table {
                a.prepare(0.0, dt, 50, &crate::cancel::NEVER);
            }
            let mut b = a.clone();
            let mut s = TautState::paper_initial();
            for k in 0..50 {
                let t = k as f64 * dt;
                let (f, m) = a.compute(t, &s, Some(dt)).unwrap();
                let out = b.compute_output(t, &s, Some(dt)).unwrap();
                assert_eq!((f.to_bits(), m.map(f64::to_bits)), (out.thrust.to_bits(), out.moment.map(f64::to_bits)), "k = {k}");
                assert_eq!((a.memory(), a.errors()), (b.memory(), b.errors()), "k = {k}");
                s = crate::dynamics::step_taut(&p, &s, f, &m, dt);
            }
        }
    }
}
