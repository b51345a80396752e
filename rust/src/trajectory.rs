//! Desired load trajectories x_L^d(t) (the flat output of Lemma 1) with analytic
//! derivatives up to order 6, as the flat map of control.md §1 needs them.
//!
//! World frame, z up; positions in m, the k-th derivative in m/sᵏ; t in s.
use core::f64::consts::TAU;
use nalgebra::Vector3;

/// A desired load trajectory (world frame).
pub trait Trajectory: Send + Sync {
    /// `[x_L^d, ẋ_L^d, ẍ_L^d, …, x_L^d⁽⁶⁾]` at time `t` (s): world frame, m/sᵏ.
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7];

    /// Desired heading b1d (world frame, unit, not parallel to e3) at `t`; e1 = yaw 0
    /// (eq. 42). The flat map treats it as constant over the jet (its derivatives are
    /// not used).
    fn yaw_direction(&self, _t: f64) -> Vector3<f64> {
        Vector3::x()
    }

    /// The period P (s) if the reference is periodic, `x_L^d(t + P) = x_L^d(t)` and
    /// `yaw_direction(t + P) = yaw_direction(t)` for all t; `None` if it is not (the
    /// default). A constant reference is periodic with any period and returns some P > 0.
    /// The exact flat map ([`crate::exact`]) needs it.
    fn period(&self) -> Option<f64> {
        None
    }

    /// `Some((t0, t1))` (s, `t0 <= t1`, finite) if the reference is at rest outside
    /// `[t0, t1]`: for `t <= t0` every derivative of order 1-6 is zero and `x_L^d(t) =
    /// x_L^d(t0)`, likewise after `t1` with `x_L^d(t1)`, and `yaw_direction` is constant on
    /// each side (rest to rest, hover to hover). `None` (the default) if it is not. The exact
    /// flat map solves such a reference as a two-point boundary-value problem
    /// ([`crate::exact::finite`]).
    fn rest_interval(&self) -> Option<(f64, f64)> {
        None
    }

    /// Why the exact variant cannot use this reference, if the reference knows better than
    /// the generic message (e.g. `MinSnap(rest=False)`, whose velocity jumps at its ends).
    /// `None` (the default): the generic message.
    fn exact_refusal(&self) -> Option<String> {
        None
    }

    /// Whether [`Trajectory::derivatives`] may be called from worker threads, ahead of
    /// time (true for every trajectory of this crate; false for one that calls back into an
    /// interpreter, which is then evaluated on the caller's thread only, when needed).
    fn parallel_safe(&self) -> bool {
        true
    }
}

/// The smart pointers forward every method of [`Trajectory`], the provided ones included (a
/// wrapper that fell back to a default would silently change what the wrapped reference says:
/// `parallel_safe`, `period`, ...). One list of the methods, for every wrapper; the test
/// `wrappers_forward_every_method` checks it.
macro_rules! forward_trajectory {
    ($($wrapper:ident)::+) => {
        impl<T: Trajectory + ?Sized> Trajectory for $($wrapper)::+<T> {
            fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
                (**self).derivatives(t)
            }
            fn yaw_direction(&self, t: f64) -> Vector3<f64> {
                (**self).yaw_direction(t)
            }
            fn period(&self) -> Option<f64> {
                (**self).period()
            }
            fn rest_interval(&self) -> Option<(f64, f64)> {
                (**self).rest_interval()
            }
            fn exact_refusal(&self) -> Option<String> {
                (**self).exact_refusal()
            }
            fn parallel_safe(&self) -> bool {
                (**self).parallel_safe()
            }
        }
    };
}
forward_trajectory!(std::sync::Arc);
forward_trajectory!(Box);

/// Checks a rest interval `(t0, t1)` (s) that a reference claims, named `field`: finite
/// and `t0 <= t1`.
pub fn check_rest_interval(field: &str, t0: f64, t1: f64) -> crate::Result<(f64, f64)> {
    match t0.is_finite() && t1.is_finite() && t0 <= t1 {
        true => Ok((t0, t1)),
        false => Err(crate::Error::invalid(
            field,
            format!("({}, {})", crate::error::fmt_real(t0), crate::error::fmt_real(t1)),
            "finite times (t0, t1) with t0 <= t1 (s; duration T: (0, T), T >= 0)",
        )),
    }
}

/// The relative tolerance of [`check_period`]. Error analysis: a reference evaluated at
/// `t + P` instead of `t` differs by the rounding of its phase, `|δφ| <= 2 ε ω (|t| + P)`
/// (ε = 2^-53, t and P within a period: `|δφ| < 10 ε · 2π`), so the k-th derivative moves by
/// at most its scale times `|δφ| ≈ 1.4e-14`; a table or spline wrapped by `rem_euclid` moves
/// by the next derivative times the rounding of `t mod P`, the same order. 1e-8 leaves six
/// orders of margin, and a wrong period moves x by O(its scale).
pub const PERIOD_TOL: f64 = 1e-8;

/// Checks the period `period` (s) that `traj` claims: finite, > 0, and `x_L^d(t + P) =
/// x_L^d(t)` with every derivative to order 6 and the heading, to [`PERIOD_TOL`] of each
/// row's scale (`max |x⁽ᵏ⁾|` over the samples, plus `max |x| (2π/P)ᵏ`), at four times in
/// `[0, P)`. Non-finite values are left to the caller's own check.
pub fn check_period(traj: &dyn Trajectory, period: f64) -> crate::Result<()> {
    if !(period.is_finite() && period > 0.0) {
        return Err(crate::Error::invalid("trajectory.period", period, "finite and > 0 s"));
    }
    let times = [0.0, 0.29, 0.61, 0.83].map(|f| f * period);
    let pairs = times.map(|t| (traj.derivatives(t), traj.derivatives(t + period)));
    let scale = |k: usize| pairs.iter().map(|(a, b)| a[k].amax().max(b[k].amax())).fold(0.0, f64::max);
    let w = TAU / period;
    for k in 0..7 {
        let bound = PERIOD_TOL * (scale(k) + scale(0) * w.powi(k as i32));
        for (&t, (a, b)) in times.iter().zip(&pairs) {
            let gap = (b[k] - a[k]).amax();
            if gap > bound {
                let what = format!(
                    "the reference's period: x_L^d(t + P) = x_L^d(t), but derivative {k} differs by {} at t = {} s \
                     (bound {}); give the true period or none",
                    crate::error::fmt_real(gap),
                    crate::error::fmt_real(t),
                    crate::error::fmt_real(bound)
                );
                return Err(crate::Error::invalid("trajectory.period", period, what));
            }
        }
    }
    match times.iter().map(|&t| (traj.yaw_direction(t + period) - traj.yaw_direction(t)).amax()).find(|g| *g > PERIOD_TOL) {
        Some(g) => Err(crate::Error::invalid(
            "trajectory.period",
            period,
            format!("the reference's period: its heading at t + P differs by {} from the one at t", crate::error::fmt_real(g)),
        )),
        None => Ok(()),
    }
}

/// `d^k/dt^k sin θ(t) = wᵏ sin(θ + kπ/2)`, k = 0..=6, θ = w t + φ, from `(s, c) = (sin θ, cos θ)`:
/// the cycle `s, c, −s, −c` times `wᵏ` (one sine and cosine for every order; issue 15).
fn sin_derivatives_of(w: f64, s: f64, c: f64) -> [f64; 7] {
    let cycle = [s, c, -s, -c];
    let mut wk = 1.0;
    core::array::from_fn(|k| {
        let v = wk * cycle[k % 4];
        wk *= w;
        v
    })
}

/// `d^k/dt^k sin(w t + φ) = wᵏ sin(w t + φ + kπ/2)`, k = 0..=6.
fn sin_derivatives(w: f64, phase: f64, t: f64) -> [f64; 7] {
    let (s, c) = (w * t + phase).sin_cos();
    sin_derivatives_of(w, s, c)
}

/// The circle of eq. 41 in the horizontal plane:
/// `x_L^d(t) = center + [−A cos wt, A sin wt, 0]`, `w = 2π f`.
///
/// `center` is the geometric centre (world, m). The paper's eq. 41,
/// `[A(1 − cos wt), A sin wt, A_z]`, is `center = (A, 0, A_z)`: that is what
/// [`Circle::new`] and [`Circle::eq41`] build, and it starts at `(0, 0, A_z)`.
/// `frequency = 0` holds the start point `center − A e1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    /// Radius A, m.
    pub radius: f64,
    /// Revolutions per second f, Hz (w = 2π f rad/s); 0 holds the start point.
    pub frequency: f64,
    /// Geometric centre of the circle, world frame, m.
    pub center: Vector3<f64>,
}

impl Circle {
    /// The keywords of the Python `Circle` and their defaults: `radius` A (m), `frequency`
    /// f (Hz), `height` `A_z` (m), in [`Circle::checked`]'s order.
    pub const FIELDS: [(&'static str, f64); 3] = [("radius", 3.0), ("frequency", 0.3), ("height", 0.0)];

    /// [`Circle::checked`] from [`Circle::FIELDS`]' values, each `None` taking its default.
    pub fn given(given: [Option<f64>; 3]) -> crate::Result<Self> {
        let [radius, frequency, height] = core::array::from_fn(|i| given[i].unwrap_or(Self::FIELDS[i].1));
        Self::checked(radius, frequency, height)
    }

    /// Eq. 41 with `A_x = A_y = radius`, `A_z = 0`: starts at the origin.
    pub fn new(radius: f64, frequency: f64) -> Self {
        Self::eq41(radius, frequency, 0.0)
    }

    /// Eq. 41 with `A_x = A_y = radius` (m), frequency f (Hz), height `A_z` (m).
    pub fn eq41(radius: f64, frequency: f64, altitude: f64) -> Self {
        Circle { radius, frequency, center: Vector3::new(radius, 0.0, altitude) }
    }

    /// [`Circle::eq41`] with its arguments checked: `radius` (m) and `frequency` (Hz) finite
    /// and `>= 0`, `altitude` (m) finite; errors name the argument.
    pub fn checked(radius: f64, frequency: f64, altitude: f64) -> crate::Result<Self> {
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(crate::Error::invalid("radius", radius, "finite and >= 0 (m)"));
        }
        if !(frequency.is_finite() && frequency >= 0.0) {
            return Err(crate::Error::invalid("frequency", frequency, "finite and >= 0 (Hz)"));
        }
        if !altitude.is_finite() {
            return Err(crate::Error::invalid("height", altitude, "finite (m)"));
        }
        Ok(Self::eq41(radius, frequency, altitude))
    }
}

impl Trajectory for Circle {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let w = TAU * self.frequency;
        // One sine and cosine of wt for both axes: A sin wt, and −A cos wt = A sin(wt − π/2),
        // whose sine and cosine are (−cos wt, sin wt).
        let (s, c) = (w * t).sin_cos();
        let x = sin_derivatives_of(w, -c, s);
        let y = sin_derivatives_of(w, s, c);
        let mut d: [Vector3<f64>; 7] = core::array::from_fn(|k| Vector3::new(x[k], y[k], 0.0) * self.radius);
        d[0] += self.center;
        d
    }

    /// `1/|f|`; at `f = 0` the reference is constant and any period fits: 1 s.
    fn period(&self) -> Option<f64> {
        Some(if self.frequency != 0.0 { 1.0 / self.frequency.abs() } else { 1.0 })
    }
}

/// Holding still at `point` (world, m): all derivatives zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hover {
    /// Load position, world frame, m.
    pub point: Vector3<f64>,
}

impl Hover {
    /// Holding `point` (world, m), which must be finite; the error names `point`.
    pub fn checked(point: Vector3<f64>) -> crate::Result<Self> {
        crate::error::check_finite("point", point.as_slice())?;
        Ok(Hover { point })
    }
}

impl Trajectory for Hover {
    fn derivatives(&self, _t: f64) -> [Vector3<f64>; 7] {
        let mut d = [Vector3::zeros(); 7];
        d[0] = self.point;
        d
    }

    /// Constant, so periodic with any period: 1 s.
    fn period(&self) -> Option<f64> {
        Some(1.0)
    }
}

/// A Lissajous curve, per axis `x_i(t) = center_i + a_i sin(2π f_i t + φ_i)`.
/// A figure eight is `f = (f, 2f, 0)`, see [`Lissajous::figure8`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lissajous {
    /// Centre, world frame, m.
    pub center: Vector3<f64>,
    /// Amplitudes a_i per world axis, m.
    pub amplitude: Vector3<f64>,
    /// Frequencies f_i per world axis, Hz.
    pub frequency: Vector3<f64>,
    /// Phases φ_i per world axis, rad.
    pub phase: Vector3<f64>,
}

impl Lissajous {
    /// Horizontal figure eight through `center` at t = 0: `x = a sin wt`,
    /// `y = (a/2) sin 2wt`, `w = 2π f` (a in m, f in Hz).
    pub fn figure8(center: Vector3<f64>, amplitude: f64, frequency: f64) -> Self {
        Lissajous {
            center,
            amplitude: Vector3::new(amplitude, 0.5 * amplitude, 0.0),
            frequency: Vector3::new(frequency, 2.0 * frequency, 0.0),
            phase: Vector3::zeros(),
        }
    }
}

impl Trajectory for Lissajous {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let axes: [[f64; 7]; 3] = core::array::from_fn(|i| sin_derivatives(TAU * self.frequency[i], self.phase[i], t));
        let mut d: [Vector3<f64>; 7] =
            core::array::from_fn(|k| Vector3::new(axes[0][k], axes[1][k], axes[2][k]).component_mul(&self.amplitude));
        d[0] += self.center;
        d
    }

    /// The common period `1/f0`, f0 the largest frequency of which every |f_i| (of the
    /// axes with a non-zero amplitude and frequency) is an integer multiple, the multiples
    /// at most [`MAX_HARMONIC`] and integral to 1e-9 relative; `None` if there is no such
    /// f0 (incommensurate frequencies). A constant curve returns 1 s.
    fn period(&self) -> Option<f64> {
        let active = (0..3).filter(|&i| self.amplitude[i] != 0.0 && self.frequency[i] != 0.0).map(|i| self.frequency[i].abs());
        common_period(active)
    }
}

/// Largest harmonic number [`Lissajous::period`] accepts: frequency ratios with larger
/// denominators count as incommensurate.
pub const MAX_HARMONIC: f64 = 1000.0;

/// `1/f0` with f0 the approximate greatest common divisor of the (positive) frequencies;
/// see [`Lissajous::period`].
fn common_period(freqs: impl Iterator<Item = f64> + Clone) -> Option<f64> {
    let fmax = freqs.clone().fold(0.0, f64::max);
    if !fmax.is_finite() {
        return None;
    }
    if fmax == 0.0 {
        return Some(1.0);
    }
    // Euclid on reals, stopping once the remainder is rounding.
    let tol = 1e-9 * fmax;
    let f0 = freqs.clone().fold(fmax, |mut a, mut b| {
        while b > tol {
            (a, b) = (b, a % b);
        }
        a
    });
    let harmonic_ok = |f: f64| {
        let n = f / f0;
        n <= MAX_HARMONIC && (n - n.round()).abs() <= 1e-9 * n
    };
    (f0 > tol && freqs.into_iter().all(harmonic_ok)).then(|| 1.0 / f0)
}

#[cfg(test)]
mod tests {
    //! Each analytic derivative is the central finite difference of the one below it.
    use super::*;
    use crate::test_support::rounding_bound;
    use approx::assert_relative_eq;

    /// Max over k = 1..=6 and a few t of |x⁽ᵏ⁾ − FD(x⁽ᵏ⁻¹⁾)|, relative to max(1, |x⁽ᵏ⁾|).
    fn fd_mismatch(traj: &dyn Trajectory) -> f64 {
        let h = 1e-5;
        let mut worst: f64 = 0.0;
        for &t in &[0.0, 0.37, 1.9, 4.2] {
            let (dp, d0, dm) = (traj.derivatives(t + h), traj.derivatives(t), traj.derivatives(t - h));
            for k in 1..7 {
                let fd = (dp[k - 1] - dm[k - 1]) / (2.0 * h);
                worst = worst.max((fd - d0[k]).norm() / d0[k].norm().max(1.0));
            }
        }
        worst
    }

    /// A reference whose every method differs from the trait's default.
    struct Unusual;
    impl Trajectory for Unusual {
        fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
            [Vector3::repeat(t); 7]
        }
        fn yaw_direction(&self, _t: f64) -> Vector3<f64> {
            Vector3::y()
        }
        fn period(&self) -> Option<f64> {
            Some(2.5)
        }
        fn rest_interval(&self) -> Option<(f64, f64)> {
            Some((1.0, 2.0))
        }
        fn exact_refusal(&self) -> Option<String> {
            Some("unusual".into())
        }
        fn parallel_safe(&self) -> bool {
            false
        }
    }

    /// Every wrapper says what the wrapped reference says, for every method (a method not
    /// forwarded would return the default, which `Unusual` never does).
    #[test]
    fn wrappers_forward_every_method() {
        let wrapped: [Box<dyn Trajectory>; 3] =
            [Box::new(Box::new(Unusual)), Box::new(std::sync::Arc::new(Unusual)), Box::new(std::sync::Arc::new(Box::new(Unusual)))];
        for w in &wrapped {
            assert_eq!(w.derivatives(0.5), Unusual.derivatives(0.5));
            assert_eq!(w.yaw_direction(0.0), Vector3::y());
            assert_eq!((w.period(), w.rest_interval()), (Some(2.5), Some((1.0, 2.0))));
            assert_eq!((w.exact_refusal().as_deref(), w.parallel_safe()), (Some("unusual"), false));
        }
    }

    #[test]
    fn circle_is_eq41() {
        let c = Circle::new(3.0, 0.3);
        let w = TAU * 0.3;
        for &t in &[0.0, 0.5, 2.0] {
            let x = c.derivatives(t)[0];
            let eq41 = Vector3::new(3.0 * (1.0 - (w * t).cos()), 3.0 * (w * t).sin(), 0.0);
            // Two formulas on cos wt: −A cos wt + A (sin_cos of the argument wt, the same one
            // as here; cos ≤ 1 ulp, scale and shift 2) vs A (1 − cos wt) (cos, subtract, scale:
            // 3): 6 ops on A, and the arguments' rounding (1 op each), A eps wt.
            let tol = rounding_bound(6.0, 3.0, 2.0) + rounding_bound(2.0, 3.0 * w * t, 2.0);
            assert_relative_eq!(x, eq41, epsilon = tol);
        }
        // −A cos 0 + A: cos within 1 ulp of 1 on any libm, and the sum (2 ops on A).
        assert_relative_eq!(c.derivatives(0.0)[0], Vector3::zeros(), epsilon = rounding_bound(2.0, 3.0, 2.0));
        // Centripetal acceleration A w² toward the centre.
        let d = c.derivatives(1.1);
        assert_relative_eq!(d[2], (c.center - d[0]) * w * w, epsilon = 1e-12);
        assert_eq!(c.yaw_direction(1.0), Vector3::x());
    }

    #[test]
    fn circle_derivatives_match_finite_differences() {
        let e = fd_mismatch(&Circle::eq41(3.0, 0.3, 1.5));
        assert!(e < 1e-8, "circle FD mismatch {e:e} (bound 1e-8)");
    }

    #[test]
    fn circle_at_zero_frequency_holds_the_start() {
        let c = Circle::eq41(3.0, 0.0, 2.0);
        for &t in &[0.0, 10.0] {
            let d = c.derivatives(t);
            // sin(−π/2) ≈ −1 (1 ulp on any libm) times A plus A (2 ops on A = 3).
            assert_relative_eq!(d[0], Vector3::new(0.0, 0.0, 2.0), epsilon = rounding_bound(2.0, 3.0, 2.0));
            for k in 1..7 {
                assert_eq!(d[k], Vector3::zeros());
            }
        }
    }

    #[test]
    fn hover_is_still() {
        let p = Vector3::new(1.0, -2.0, 3.0);
        let d = Hover { point: p }.derivatives(5.0);
        assert_eq!(d[0], p);
        assert!(d[1..].iter().all(|v| *v == Vector3::zeros()));
    }

    #[test]
    fn lissajous_derivatives_match_finite_differences() {
        let mut l = Lissajous::figure8(Vector3::new(0.0, 0.0, 1.0), 2.0, 0.2);
        // sin(0) = 0 on every libm; scale and shift (2 ops) on the amplitude and centre.
        assert_relative_eq!(l.derivatives(0.0)[0], l.center, epsilon = rounding_bound(2.0, 2.0 + l.center.norm(), 2.0));
        l.frequency.z = 0.1;
        l.amplitude.z = 0.5;
        l.phase = Vector3::new(0.1, 0.2, 0.3);
        let e = fd_mismatch(&l);
        assert!(e < 1e-8, "lissajous FD mismatch {e:e} (bound 1e-8)");
        let shared: std::sync::Arc<dyn Trajectory> = std::sync::Arc::new(l);
        assert_eq!(shared.derivatives(0.4), l.derivatives(0.4));
    }

    #[test]
    fn periods_repeat_the_reference() {
        // x_L^d(t + P) = x_L^d(t) for every reference that reports a period P.
        let mut l = Lissajous::figure8(Vector3::zeros(), 2.0, 0.2);
        l.frequency.z = 0.3;
        l.amplitude.z = 0.1;
        let refs: [Box<dyn Trajectory>; 5] = [
            Box::new(Circle::new(3.0, 0.3)),
            Box::new(Circle::new(3.0, 0.0)),
            Box::new(Hover { point: Vector3::new(1.0, 2.0, 3.0) }),
            Box::new(Lissajous::figure8(Vector3::zeros(), 2.0, 0.2)),
            Box::new(l),
        ];
        let expected = [1.0 / 0.3, 1.0, 1.0, 5.0, 10.0];
        for (traj, want) in refs.iter().zip(expected) {
            let p = traj.period().expect("periodic");
            assert_relative_eq!(p, want, max_relative = 1e-12);
            for t in [0.0, 0.7, 3.1] {
                let (a, b) = (traj.derivatives(t), traj.derivatives(t + p));
                for k in 0..7 {
                    assert_relative_eq!(a[k], b[k], epsilon = 1e-10 * a[k].norm().max(1.0));
                }
            }
        }
        // Incommensurate frequencies: no period.
        l.frequency.z = 0.2 * core::f64::consts::SQRT_2;
        assert_eq!(l.period(), None);
        // 0.1 and 0.3 Hz (not exact in binary): f0 = 0.1 Hz, P = 10 s.
        let p = Lissajous { frequency: Vector3::new(0.1, 0.3, 0.0), ..l }.period();
        assert_relative_eq!(p.expect("commensurate"), 10.0, max_relative = 1e-12);
    }
}
