//! Rotors: the mixer between the controller's `(f, M)` and the rotor thrusts, their limits
//! (saturation with a stated priority) and their first-order lag.
//!
//! Rotor `i` sits at `p_i` (m, body frame, from the quadrotor's centre of mass) and pulls
//! with thrust `T_i` (N) along `b3`. Its reaction (drag) torque on the body is
//! `spin_i · c · T_i` about `b3`, with `c` the yaw coefficient (m, the ratio of the rotor's
//! drag torque to its thrust; rotorpy's `k_m / k_eta`) and `spin_i = ±1` (`+1`: the rotor
//! turns clockwise seen from above, about `−b3`, so its reaction torque is about `+b3`;
//! rotorpy's `rotor_directions`). The body wrench of the thrusts `T` is `w = B T`:
//!
//! ```text
//! f   = Σ T_i
//! M_x = Σ  p_i,y T_i          (p_i × T_i e3 = T_i (p_i,y, −p_i,x, 0))
//! M_y = Σ −p_i,x T_i
//! M_z = Σ spin_i c T_i
//! ```
//!
//! `B` (4 × k, the allocation matrix) must have rank 4; the mixer is its pseudo-inverse
//! `B⁺ = Bᵀ (B Bᵀ)⁻¹` (the inverse for k = 4), the minimum-norm thrusts for a wrench.
//!
//! **Saturation priority** ([`Rotors::allocate`]): when the unconstrained thrusts `B⁺ w` are
//! all in `[thrust_min, thrust_max]` they are used unchanged. Otherwise the wrench is split
//! into its collective, roll/pitch and yaw parts, `B⁺ w = u_f + u_rp + u_yaw` with
//! `u_f = B⁺(f, 0, 0, 0)`, `u_rp = B⁺(0, M_x, M_y, 0)`, `u_yaw = B⁺(0, 0, 0, M_z)`, and
//! built up in that order of priority: (1) the collective `u_f`, each rotor's share clamped
//! to the limits (for a symmetric layout, where the shares are equal, this clamps `f` to
//! `[k T_min, k T_max]` and keeps `M = 0`); (2) roll/pitch `α u_rp` with the largest
//! `α ∈ [0, 1]` that keeps every rotor within its limits; (3) yaw `β u_yaw`, the largest
//! `β ∈ [0, 1]` likewise. The roll/pitch moment keeps its direction (only its size is cut)
//! and yaw is what gives first: collective thrust, then roll/pitch, then yaw.
//!
//! **Lag**: each rotor follows its (allocated, limited) command `c_i` with
//! `τ Ṫ_i = c_i − T_i`. The command is held over a step of length `h`, so the thrust is
//! integrated exactly: `T_i(t + s) = c_i + (T_i(t) − c_i) e^{−s/τ}`. The body receives over
//! the step the wrench of the step's **mean** rotor thrusts,
//! `T̄_i = c_i + (T_i(t) − c_i) (τ/h) (1 − e^{−h/τ})`, held like any input: the impulse of
//! the rotors over each step is exact, the plant stays a held-input system (so the hybrid
//! cable's event location is unchanged), and the difference from the continuously varying
//! wrench has zero mean over each step, so the state's error is `O(h³ |Ṫ|)` per step and
//! `O(h²)` over a run (second order, tested against the continuous lag by refining `h`).
//! With `τ = 0` the thrusts are the commands.
//! The rotors start at the first sample's command (no start-up transient).
//!
//! **Exactness**: whenever no rotor saturates and `τ = 0`, the body receives the commanded
//! `(f, M)` itself (which `B B⁺ w` equals in exact arithmetic): unlimited rotors without lag
//! reproduce a run without rotors bit for bit.

use crate::error::{Error, Result};
use nalgebra::{Matrix4, Vector3, Vector4};

/// Most rotors a [`Rotors`] may have (an octocopter); the arrays are fixed-size so that the
/// loop never allocates.
pub const MAX_ROTORS: usize = 8;

/// Fewest rotors: four independent controls `(f, M)` need at least four.
pub const MIN_ROTORS: usize = 4;

/// A set of rotors: layout, limits, yaw coefficient and lag (see the module documentation
/// for the frames, the mixer and the saturation priority).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotors {
    count: usize,
    positions: [Vector3<f64>; MAX_ROTORS],
    spin: [f64; MAX_ROTORS],
    thrust_min: f64,
    thrust_max: f64,
    yaw_coeff: f64,
    time_constant: f64,
    /// Column `i` of `B`: the wrench `(f, M_x, M_y, M_z)` of a unit thrust of rotor `i`.
    unit_wrench: [Vector4<f64>; MAX_ROTORS],
    /// Row `i` of `B⁺`: `T_i = mix[i] · w`.
    mix: [Vector4<f64>; MAX_ROTORS],
}

/// The outcome of [`Rotors::allocate`] for one commanded wrench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// The rotor thrusts (N), the first [`Rotors::count`] entries used.
    pub thrusts: [f64; MAX_ROTORS],
    /// True when a rotor's unconstrained thrust `B⁺ w` was outside `[thrust_min, thrust_max]`
    /// (the thrusts were then built by the priority of the module documentation).
    pub saturated: bool,
    /// True when a rotor's unconstrained thrust was negative (no rotor pulls).
    pub negative: bool,
}

impl Rotors {
    /// Rotors at `positions` (m, body, from the centre of mass) with the reaction-torque
    /// signs `spin` (±1), per-rotor thrust limits `[thrust_min, thrust_max]` (N;
    /// `thrust_max` may be `+inf`, `thrust_min` `−inf`, for no limit), the yaw coefficient
    /// `yaw_coeff` (m, > 0) and the lag `time_constant` (s, ≥ 0; 0 for none).
    ///
    /// Errors name the field: 4 to [`MAX_ROTORS`] rotors, finite positions, `spin` ±1 and as
    /// many as the positions, `thrust_min < thrust_max`, and a layout whose allocation
    /// matrix has rank 4 (independent control of `f, M_x, M_y, M_z`).
    pub fn new(
        positions: &[Vector3<f64>],
        spin: &[f64],
        thrust_max: f64,
        thrust_min: f64,
        yaw_coeff: f64,
        time_constant: f64,
    ) -> Result<Self> {
        let k = positions.len();
        if !(MIN_ROTORS..=MAX_ROTORS).contains(&k) {
            return Err(Error::invalid("positions", format!("{k} rotors"), format!("{MIN_ROTORS} to {MAX_ROTORS} rotors, shape (k, 3)")));
        }
        if spin.len() != k {
            return Err(Error::invalid("spin", format!("{} entries", spin.len()), format!("{k} entries (one per rotor), each +1 or -1")));
        }
        for (i, p) in positions.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return Err(Error::invalid(format!("positions[{i}]"), crate::error::fmt_vec(p.as_slice()), "finite, m"));
            }
        }
        if let Some(i) = spin.iter().position(|s| *s != 1.0 && *s != -1.0) {
            return Err(Error::invalid(format!("spin[{i}]"), spin[i], "+1 or -1"));
        }
        if thrust_min.is_nan() || thrust_min == f64::INFINITY {
            return Err(Error::invalid("thrust_min", thrust_min, "a number, N (-inf for no limit)"));
        }
        if thrust_max.is_nan() || thrust_max <= thrust_min {
            return Err(Error::invalid("thrust_max", thrust_max, format!("a number > thrust_min = {thrust_min}, N (inf for no limit)")));
        }
        crate::error::check_positive("yaw_coeff", yaw_coeff)?;
        if !(time_constant.is_finite() && time_constant >= 0.0) {
            return Err(Error::invalid("time_constant", time_constant, "finite and >= 0, s"));
        }
        let mut r = Rotors {
            count: k,
            positions: [Vector3::zeros(); MAX_ROTORS],
            spin: [0.0; MAX_ROTORS],
            thrust_min,
            thrust_max,
            yaw_coeff,
            time_constant,
            unit_wrench: [Vector4::zeros(); MAX_ROTORS],
            mix: [Vector4::zeros(); MAX_ROTORS],
        };
        let mut bbt = Matrix4::zeros();
        for i in 0..k {
            r.positions[i] = positions[i];
            r.spin[i] = spin[i];
            let p = positions[i];
            r.unit_wrench[i] = Vector4::new(1.0, p.y, -p.x, spin[i] * yaw_coeff);
            bbt += r.unit_wrench[i] * r.unit_wrench[i].transpose();
        }
        // Rank 4 ⇔ B Bᵀ invertible; judged relative to its size so that units do not matter.
        let scale = bbt.diagonal().iter().fold(0.0f64, |m, x| m.max(*x));
        if !(scale.powi(4).is_finite()) {
            // Not a layout on one line: entries whose squares (or the test's fourth powers of
            // them) overflow, which the rank test below cannot judge.
            let big = positions.iter().flat_map(|p| p.iter()).fold(yaw_coeff, |m, x| m.max(x.abs()));
            return Err(Error::invalid(
                "positions and yaw_coeff",
                format!("entries up to {big:e}"),
                "sizes whose allocation matrix B B^T can be inverted in f64 (entries below about 1e38, m)",
            ));
        }
        let inv = bbt.try_inverse().filter(|_| bbt.determinant().abs() > 1e-12 * scale.powi(4));
        let Some(inv) = inv else {
            return Err(Error::invalid(
                "positions",
                "a layout without independent control of (f, M_x, M_y, M_z)",
                "rotors whose allocation matrix has rank 4 (not all on one line through the centre of mass)",
            ));
        };
        for i in 0..k {
            r.mix[i] = inv * r.unit_wrench[i]; // row i of Bᵀ (B Bᵀ)⁻¹, (B Bᵀ)⁻¹ symmetric
        }
        Ok(r)
    }

    /// The common X layout: four rotors at `arm_length` (m, > 0) from the centre of mass on
    /// the diagonals, `p_i = (a/√2)(±1, ±1, 0)` in the order front-left `(+, +)`, rear-left
    /// `(−, +)`, rear-right `(−, −)`, front-right `(+, −)` (b1 forward, b2 left), spins
    /// `+1, −1, +1, −1` (diagonal rotors turn the same way), `thrust_min = 0`.
    pub fn quad_x(arm_length: f64, thrust_max: f64, yaw_coeff: f64, time_constant: f64) -> Result<Self> {
        crate::error::check_positive("arm_length", arm_length)?;
        let a = arm_length / 2f64.sqrt();
        let positions = [Vector3::new(a, a, 0.0), Vector3::new(-a, a, 0.0), Vector3::new(-a, -a, 0.0), Vector3::new(a, -a, 0.0)];
        // The layout is fixed: a refused one is refused for its size, which is arm_length's
        // (and yaw_coeff's, which sets the scale of the yaw column), not for the positions the
        // caller never gave.
        Rotors::new(&positions, &[1.0, -1.0, 1.0, -1.0], thrust_max, 0.0, yaw_coeff, time_constant).map_err(|e| match e {
            Error::Invalid { field, .. } if field.starts_with("positions") => Error::invalid(
                "arm_length",
                format!("{arm_length:e} (yaw_coeff = {yaw_coeff:e})"),
                "a length, m, for which the X layout's allocation matrix B B^T = diag(4, 2 l^2, 2 l^2, 4 yaw_coeff^2) \
                 can be inverted in f64 (l^2 neither overflowing nor negligible beside 1 and yaw_coeff^2)",
            ),
            other => other,
        })
    }

    /// Number of rotors `k`.
    pub fn count(&self) -> usize {
        self.count
    }
    /// Rotor positions, m, body frame.
    pub fn positions(&self) -> &[Vector3<f64>] {
        &self.positions[..self.count]
    }
    /// Reaction-torque signs, ±1.
    pub fn spin(&self) -> &[f64] {
        &self.spin[..self.count]
    }
    /// Per-rotor lower thrust limit, N.
    pub fn thrust_min(&self) -> f64 {
        self.thrust_min
    }
    /// Per-rotor upper thrust limit, N.
    pub fn thrust_max(&self) -> f64 {
        self.thrust_max
    }
    /// Yaw coefficient (reaction torque per thrust), m.
    pub fn yaw_coeff(&self) -> f64 {
        self.yaw_coeff
    }
    /// First-order lag time constant, s (0: none).
    pub fn time_constant(&self) -> f64 {
        self.time_constant
    }

    /// The allocation matrix `B` (4 × k), column `i` the wrench `(f, M_x, M_y, M_z)` (N, N m
    /// body) of a unit thrust of rotor `i`.
    pub fn allocation_column(&self, i: usize) -> Vector4<f64> {
        self.unit_wrench[i]
    }

    /// Row `i` of the mixer `B⁺` (k × 4): rotor `i`'s thrust per unit `(f, M_x, M_y, M_z)`.
    pub fn mixer_row(&self, i: usize) -> Vector4<f64> {
        self.mix[i]
    }

    /// The unconstrained thrusts `B⁺ (f, M)` (N), the first [`Rotors::count`] entries used.
    #[inline]
    pub fn mix(&self, thrust: f64, moment: &Vector3<f64>) -> [f64; MAX_ROTORS] {
        let w = Vector4::new(thrust, moment.x, moment.y, moment.z);
        let mut out = [0.0; MAX_ROTORS];
        for (o, m) in out.iter_mut().zip(&self.mix[..self.count]) {
            *o = m.dot(&w);
        }
        out
    }

    /// The body wrench `B T` of the thrusts `thrusts` (N; the first [`Rotors::count`]
    /// entries): thrust `f` (N, along `b3`) and moment `M` (N m, body).
    #[inline]
    pub fn wrench(&self, thrusts: &[f64]) -> (f64, Vector3<f64>) {
        let mut w = Vector4::zeros();
        for (t, u) in thrusts[..self.count].iter().zip(&self.unit_wrench[..self.count]) {
            w += u * *t;
        }
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }

    /// The rotor thrusts for the commanded `thrust` (N) and `moment` (N m, body) within the
    /// limits, by the priority of the module documentation (collective thrust, then
    /// roll/pitch, then yaw).
    #[inline]
    pub fn allocate(&self, thrust: f64, moment: &Vector3<f64>) -> Allocation {
        let raw = self.mix(thrust, moment);
        let k = self.count;
        let negative = raw[..k].iter().any(|t| *t < 0.0);
        let (lo, hi) = (self.thrust_min, self.thrust_max);
        if raw[..k].iter().all(|t| *t >= lo && *t <= hi) {
            return Allocation { thrusts: raw, saturated: false, negative };
        }
        let mut out = [0.0; MAX_ROTORS];
        let mut rp = [0.0; MAX_ROTORS];
        let mut yaw = [0.0; MAX_ROTORS];
        for i in 0..k {
            let m = &self.mix[i];
            out[i] = (m[0] * thrust).clamp(lo, hi);
            rp[i] = m[1] * moment.x + m[2] * moment.y;
            yaw[i] = m[3] * moment.z;
        }
        for part in [&rp, &yaw] {
            let s = self.largest_scale(&out, part);
            if s == 0.0 {
                // Nothing of this part fits (also when it overflowed to ±inf: 0 · inf would be
                // NaN); out + 0 · part is out for every finite part, so the bits are unchanged.
                continue;
            }
            for i in 0..k {
                // Clamped again against rounding in `out + s part` at an active limit.
                out[i] = (out[i] + s * part[i]).clamp(lo, hi);
            }
        }
        Allocation { thrusts: out, saturated: true, negative }
    }

    /// The largest `s ∈ [0, 1]` with `base + s d` within the limits for every rotor
    /// (`base` within them).
    #[inline]
    fn largest_scale(&self, base: &[f64; MAX_ROTORS], d: &[f64; MAX_ROTORS]) -> f64 {
        let mut s = 1.0f64;
        for i in 0..self.count {
            if d[i] > 0.0 {
                s = s.min((self.thrust_max - base[i]) / d[i]);
            } else if d[i] < 0.0 {
                s = s.min((self.thrust_min - base[i]) / d[i]);
            }
        }
        s.max(0.0)
    }

    /// The lag over a step of `h` s (> 0) with the commands `cmd` held, from the thrusts
    /// `thrusts` (N, updated in place to those at the step's end): returns the step's mean
    /// thrusts `T̄_i = c_i + (T_i − c_i)(τ/h)(1 − e^{−h/τ})` (the module documentation).
    #[inline]
    pub fn lag_step(&self, thrusts: &mut [f64], cmd: &[f64], h: f64) -> [f64; MAX_ROTORS] {
        let mut mean = [0.0; MAX_ROTORS];
        if self.time_constant == 0.0 {
            thrusts[..self.count].copy_from_slice(&cmd[..self.count]);
            mean[..self.count].copy_from_slice(&cmd[..self.count]);
            return mean;
        }
        let x = h / self.time_constant;
        let decay = (-x).exp();
        let mean_decay = -(-x).exp_m1() / x; // (1 − e^{−x})/x, accurate for small x
        for i in 0..self.count {
            let gap = thrusts[i] - cmd[i];
            mean[i] = cmd[i] + gap * mean_decay;
            thrusts[i] = cmd[i] + gap * decay;
        }
        mean
    }
}

/// What the rotors did over a run, at every control sample (not only the recorded ones).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorStats {
    /// Control samples seen.
    pub samples: usize,
    /// Samples where a rotor's unconstrained thrust was outside its limits.
    pub saturated: usize,
    /// Time (s) of the first saturated sample.
    pub first_saturation: Option<f64>,
    /// Samples where a rotor's unconstrained thrust was negative.
    pub negative: usize,
    /// Time (s) of the first negative rotor command.
    pub first_negative: Option<f64>,
    /// Smallest unconstrained rotor thrust commanded, N (+inf before any sample).
    pub min_command: f64,
    /// Largest unconstrained rotor thrust commanded, N (−inf before any sample).
    pub max_command: f64,
}

impl RotorStats {
    /// An empty tally.
    pub fn new() -> Self {
        RotorStats { min_command: f64::INFINITY, max_command: f64::NEG_INFINITY, ..Default::default() }
    }

    /// Fraction of the samples that saturated (0 without samples).
    pub fn saturated_fraction(&self) -> f64 {
        if self.samples == 0 {
            0.0
        } else {
            self.saturated as f64 / self.samples as f64
        }
    }

    /// Counts the allocation `a` of the commanded wrench at time `t` (s), whose
    /// unconstrained thrusts are `raw` (the first `k` used).
    #[inline]
    fn observe(&mut self, t: f64, a: &Allocation, raw: &[f64]) {
        self.samples += 1;
        for r in raw {
            self.min_command = self.min_command.min(*r);
            self.max_command = self.max_command.max(*r);
        }
        if a.saturated {
            self.saturated += 1;
            self.first_saturation.get_or_insert(t);
        }
        if a.negative {
            self.negative += 1;
            self.first_negative.get_or_insert(t);
        }
    }
}

/// The rotors' state over one run: the actual thrusts, and whether they have been started
/// (at the first sample's command).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorState {
    /// The actual rotor thrusts now (after the last [`RotorState::control`]: at the end of
    /// its step), N.
    pub thrusts: [f64; MAX_ROTORS],
    /// The actual rotor thrusts at the last control sample's time, N (with `τ = 0` the
    /// sample's allocation).
    pub at_sample: [f64; MAX_ROTORS],
    started: bool,
}

impl RotorState {
    /// The rotors at rest until the first command (which they then start at).
    pub fn new() -> Self {
        Self::default()
    }

    /// Rotors already running at `thrusts` (N).
    pub fn running(thrusts: &[f64]) -> Self {
        let mut s = Self::default();
        s.thrusts[..thrusts.len()].copy_from_slice(thrusts);
        s.started = true;
        s
    }

    /// One control sample at time `t` (s): allocates the commanded `thrust` (N) and
    /// `moment` (N m, body), counts it in `stats`, and returns the wrench the body receives
    /// over the next step of `h` s (the commanded one itself when nothing saturates and
    /// there is no lag; see the module documentation), advancing the thrusts to the step's
    /// end. With `h = 0` (the final sample) the thrusts are not advanced.
    #[inline]
    pub fn control(
        &mut self,
        r: &Rotors,
        stats: &mut RotorStats,
        t: f64,
        thrust: f64,
        moment: &Vector3<f64>,
        h: f64,
    ) -> (f64, Vector3<f64>) {
        let raw = r.mix(thrust, moment);
        let a = r.allocate(thrust, moment);
        stats.observe(t, &a, &raw[..r.count]);
        if !self.started || r.time_constant == 0.0 {
            self.thrusts = a.thrusts;
            self.started = true;
        }
        self.at_sample = self.thrusts;
        if r.time_constant == 0.0 {
            return if a.saturated { r.wrench(&a.thrusts) } else { (thrust, *moment) };
        }
        if h == 0.0 {
            return r.wrench(&self.thrusts);
        }
        let mean = r.lag_step(&mut self.thrusts, &a.thrusts, h);
        r.wrench(&mean)
    }
}

/// One control sample for each of `N` systems sharing the rotors `r` (a batch stepped by
/// the caller): `thrusts` `(N, k)` holds the actual rotor thrusts (N), `started` says
/// whether they run (otherwise each starts at its first command); `u` the commanded
/// wrenches. Writes the body wrench over the next step of `h` s (> 0) into `out_thrust`
/// `(N,)` and `out_moment` `(N, 3)`, the thrusts at the step's end into `thrusts`, and
/// whether each system saturated into `saturated` `(N,)`. Each system exactly as
/// [`RotorState::control`] in a run.
#[allow(clippy::too_many_arguments)]
pub fn control_many(
    r: &Rotors,
    thrusts: &mut [f64],
    started: bool,
    u: crate::batch::Inputs<'_>,
    h: f64,
    out_thrust: &mut [f64],
    out_moment: &mut [f64],
    saturated: &mut [bool],
) -> Result<()> {
    crate::error::check_positive("dt", h)?;
    let (n, k) = (out_thrust.len(), r.count);
    if thrusts.len() != n * k || out_moment.len() != 3 * n || saturated.len() != n {
        return Err(Error::invalid("rotor_thrust", format!("{} entries", thrusts.len()), format!("shape ({n}, {k})")));
    }
    crate::error::check_finite("rotor_thrust", thrusts)?;
    if (u.thrust.len() != 1 && u.thrust.len() != n) || (u.moment.len() != 3 && u.moment.len() != 3 * n) {
        return Err(Error::invalid(
            "thrust/moment",
            format!("{} and {} entries", u.thrust.len(), u.moment.len()),
            format!("shared or one per system ({n})"),
        ));
    }
    u.check_finite()?;
    for i in 0..n {
        let row = &mut thrusts[i * k..(i + 1) * k];
        let mut st = if started { RotorState::running(row) } else { RotorState::new() };
        let mut stats = RotorStats::new();
        let (f, m) = u.get(i);
        let (fb, mb) = st.control(r, &mut stats, 0.0, f, &m, h);
        row.copy_from_slice(&st.thrusts[..k]);
        out_thrust[i] = fb;
        out_moment[3 * i..3 * i + 3].copy_from_slice(mb.as_slice());
        saturated[i] = stats.saturated > 0;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! The mixer inverts the allocation, the priority keeps thrust and roll/pitch before yaw,
    //! the lag matches its closed form.
    use super::*;

    fn quad() -> Rotors {
        Rotors::quad_x(0.15, 3.0, 0.02, 0.0).unwrap()
    }

    #[test]
    fn mixer_inverts_the_allocation_matrix() {
        let r = Rotors::new(
            &[
                Vector3::new(0.2, 0.05, 0.0),
                Vector3::new(-0.1, 0.2, 0.01),
                Vector3::new(-0.15, -0.1, 0.0),
                Vector3::new(0.1, -0.2, 0.0),
                Vector3::new(0.0, 0.3, 0.0),
            ],
            &[1.0, -1.0, 1.0, -1.0, 1.0],
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.013,
            0.0,
        )
        .unwrap();
        let m = Vector3::new(0.03, -0.02, 0.004);
        let t = r.mix(5.0, &m);
        let (f, m2) = r.wrench(&t);
        // B B⁺ = I: relative rounding of a few ulps of the largest term.
        assert!((f - 5.0).abs() < 1e-13 && (m2 - m).norm() < 1e-13, "{f} {m2}");
    }

    #[test]
    fn collective_and_roll_pitch_keep_priority_over_yaw() {
        let r = quad();
        // Each rotor near its limit by the collective; roll fits, yaw does not.
        let (f, m) = (4.0 * 2.5, Vector3::new(0.05, 0.0, 0.5));
        let a = r.allocate(f, &m);
        assert!(a.saturated);
        let (f2, m2) = r.wrench(&a.thrusts);
        assert!((f2 - f).abs() < 1e-12, "collective kept: {f2}");
        assert!((m2.x - m.x).abs() < 1e-12 && m2.y.abs() < 1e-12, "roll kept: {m2}");
        assert!(m2.z > 0.0 && m2.z < m.z, "yaw cut: {m2}");
        assert!(a.thrusts[..4].iter().all(|t| (0.0..=3.0).contains(t)));
        // Roll/pitch beyond the room (rotor 1 up to T_max, rotor 3 down): its direction kept,
        // its size cut, yaw takes what room is left, the collective is kept.
        let a = r.allocate(10.0, &Vector3::new(1.0, 1.0, 0.1));
        let (f3, m3) = r.wrench(&a.thrusts);
        assert!((f3 - 10.0).abs() < 1e-12 && (m3.x - m3.y).abs() < 1e-12 && m3.x > 0.0 && m3.x < 1.0 && m3.z > 0.0 && m3.z <= 0.1, "{m3}");
        assert!((a.thrusts[0] - 3.0).abs() < 1e-12 && a.thrusts[..4].iter().all(|t| (0.0..=3.0).contains(t)));
        // Collective beyond 4 T_max: clamped to 12 N, no moment left.
        let a = r.allocate(15.0, &Vector3::new(0.1, 0.0, 0.0));
        let (f4, m4) = r.wrench(&a.thrusts);
        assert!((f4 - 12.0).abs() < 1e-12 && m4.norm() < 1e-12);
        // Negative command: rotors at 0, flagged.
        let a = r.allocate(-2.0, &Vector3::zeros());
        assert!(a.negative && a.saturated && a.thrusts[..4].iter().all(|t| *t == 0.0));
    }

    #[test]
    fn lag_matches_its_closed_form_and_its_mean() {
        let r = Rotors::quad_x(0.15, 10.0, 0.02, 0.03).unwrap();
        let mut th = [1.0; MAX_ROTORS];
        let cmd = [2.0; MAX_ROTORS];
        let h = 0.01;
        let mean = r.lag_step(&mut th, &cmd, h);
        let exact_end = 2.0 - (-h / 0.03f64).exp();
        assert!((th[0] - exact_end).abs() < 1e-15);
        // Mean by Simpson on the exact exponential: Simpson's error (h/τ)⁴/2880 |T0 − c|.
        let ex = |s: f64| 2.0 - (-s / 0.03f64).exp();
        let simpson = (ex(0.0) + 4.0 * ex(h / 2.0) + ex(h)) / 6.0;
        let bound = (h / 0.03f64).powi(4) / 2880.0;
        assert!((mean[0] - simpson).abs() < bound && (mean[0] - simpson).abs() > 0.1 * bound, "{} {}", mean[0], simpson);
    }

    #[test]
    fn bad_layouts_are_refused_naming_the_field() {
        let line = [Vector3::new(0.1, 0.0, 0.0), Vector3::new(-0.1, 0.0, 0.0), Vector3::new(0.2, 0.0, 0.0), Vector3::new(-0.2, 0.0, 0.0)];
        let e = Rotors::new(&line, &[1.0, -1.0, 1.0, -1.0], 3.0, 0.0, 0.02, 0.0).unwrap_err();
        assert!(e.to_string().starts_with("positions"), "{e}");
        assert!(Rotors::new(&line[..3], &[1.0; 3], 3.0, 0.0, 0.02, 0.0).unwrap_err().to_string().starts_with("positions"));
        let e = Rotors::quad_x(0.15, 3.0, 0.02, -1.0).unwrap_err();
        assert!(e.to_string().starts_with("time_constant"), "{e}");
        let e = Rotors::quad_x(0.15, 0.0, 0.02, 0.0).unwrap_err();
        assert!(e.to_string().starts_with("thrust_max"), "{e}");
        let e = Rotors::new(&line, &[1.0, 2.0, 1.0, -1.0], 3.0, 0.0, 0.02, 0.0).unwrap_err();
        assert!(e.to_string().starts_with("spin[1]"), "{e}");
    }
}
