//! Wind: the air velocity (m/s, world frame) as a function of time, constant, sinusoidal or
//! Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797), and the small deterministic random number
//! generator behind it.
//!
//! **Held per step.** The simulator samples the wind at each control sample `t_k` and holds
//! it over the step (as it holds the controller's input); the drag it causes depends on the
//! state and is evaluated at every RK4 stage ([`super::aero`]).
//!
//! **Dryden.** The gust `u_g` is added to the mean wind in the frame of the mean wind:
//! `e_u = mean/|mean|` (longitudinal), `e_v = e3 × e_u / |e3 × e_u|` (lateral; `e2` when the
//! mean wind is vertical), `e_w = e_u × e_v` (≈ vertical). With `V = |mean|` (Taylor's frozen
//! turbulence, carried past the vehicle by the mean wind), intensities `σ_i` (m/s) and scale
//! lengths `L_i` (m), the one-sided power spectral densities in the temporal frequency `ω`
//! (rad/s; `∫₀^∞ Φ dω = σ²`) are MIL-F-8785C's
//!
//! ```text
//! Φ_u(ω) = σ_u² (2 L_u / (π V)) / (1 + (L_u ω / V)²)
//! Φ_v(ω) = σ_v² (L_v / (π V)) (1 + 3 (L_v ω / V)²) / (1 + (L_v ω / V)²)²    (and w alike)
//! ```
//!
//! the spectra of the forming filters `σ_u √(2L_u/(πV)) / (1 + (L_u/V) s)` and
//! `σ_v √(L_v/(πV)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)²`. Each filter is discretised
//! **exactly** (no Euler step): with `λ = V/L`, the longitudinal state is the
//! Ornstein–Uhlenbeck process `u_{k+1} = e^{−λh} u_k + σ √(1 − e^{−2λh}) ξ_k`; the lateral and
//! vertical ones are the second-order system `ẋ1 = x2, ẋ2 = −λ² x1 − 2λ x2 + n` (unit white
//! noise `n`, output `y = (σ/√λ)(λ² x1 + √3 λ x2)`) stepped by its exact transition
//! `Φ = e^{−λh} [[1 + λh, h], [−λ²h, 1 − λh]]` and its exact step covariance
//! `Q = P∞ − Φ P∞ Φᵀ` (stationary covariance `P∞ = diag(1/(4λ³), 1/(4λ))`). The filters start
//! in their stationary distribution, so the gust is stationary from `t = 0`. The sampled
//! sequence is therefore the continuous Dryden process at the sample times (no
//! discretisation error, only aliasing of the spectrum above the Nyquist frequency).
//!
//! **Random numbers.** xoshiro256** (Blackman & Vigna), seeded through splitmix64 from a
//! `u64`; normal deviates by the Box–Muller transform. The generator is part of the run's
//! state, created from the seed at the start of every run: a run depends only on its
//! arguments, and a seeded run is bit-identical on the same platform (libm's `ln`/`cos` may
//! differ in the last bit between platforms). `simulate_many` gives system `i` the seed
//! `seed + i` (wrapping): each system its own stream, independent of threads.

use crate::error::{check_finite, check_positive, Error, Result};
use nalgebra::{Matrix2, Vector2, Vector3};

/// The xoshiro256** generator (period 2²⁵⁶ − 1), seeded by splitmix64.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Xoshiro256 {
    s: [u64; 4],
}

impl Xoshiro256 {
    /// A generator seeded from `seed` (splitmix64 fills the state; never all zero).
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Xoshiro256 { s: [next(), next(), next(), next()] }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// A uniform deviate in the open interval (0, 1) (53 random bits).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Two independent standard normal deviates (Box–Muller).
    #[inline]
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let a = std::f64::consts::TAU * self.uniform();
        (r * a.cos(), r * a.sin())
    }
}

/// The Dryden turbulence parameters (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dryden {
    /// Mean wind, m/s, world (|mean| > 0: the speed that carries the turbulence).
    pub mean: Vector3<f64>,
    /// Intensities `σ_u, σ_v, σ_w`, m/s (≥ 0), along the mean-wind axes.
    pub intensity: Vector3<f64>,
    /// Scale lengths `L_u, L_v, L_w`, m (> 0).
    pub length_scale: Vector3<f64>,
    /// Seed of the random stream.
    pub seed: u64,
    /// The axes `e_u, e_v, e_w` (columns), world.
    axes: nalgebra::Matrix3<f64>,
}

impl Dryden {
    /// Checks the parameters (the errors name the field) and builds the axes.
    pub fn new(mean: Vector3<f64>, intensity: Vector3<f64>, length_scale: Vector3<f64>, seed: u64) -> Result<Self> {
        check_finite("mean", mean.as_slice())?;
        let v = mean.norm();
        if v == 0.0 {
            return Err(Error::invalid(
                "mean",
                "[0, 0, 0]",
                "a nonzero mean wind, m/s (it carries the turbulence past the vehicle: V = |mean|)",
            ));
        }
        if let Some(i) = intensity.iter().position(|s| !(s.is_finite() && *s >= 0.0)) {
            return Err(Error::invalid(format!("intensity[{i}]"), intensity[i], "finite and >= 0, m/s"));
        }
        for i in 0..3 {
            check_positive(&format!("length_scale[{i}]"), length_scale[i])?;
        }
        let e_u = mean / v;
        let side = Vector3::z().cross(&e_u);
        let e_v = if side.norm() > 1e-9 { side.normalize() } else { Vector3::y() };
        let e_w = e_u.cross(&e_v);
        Ok(Dryden { mean, intensity, length_scale, seed, axes: nalgebra::Matrix3::from_columns(&[e_u, e_v, e_w]) })
    }

    /// The one-sided PSD `Φ_i(ω)` of gust axis `i` (0 u, 1 v, 2 w) at `omega` (rad/s),
    /// (m/s)² per rad/s, MIL-F-8785C (module documentation).
    pub fn psd(&self, i: usize, omega: f64) -> f64 {
        let (s, l, v) = (self.intensity[i], self.length_scale[i], self.mean.norm());
        let x = l * omega / v;
        // y = 1/(1 + x²) keeps every finite ω finite: (1 + 3x²)/(1 + x²)² = 3y − 2y², which
        // tends to 0 where x² overflows (the quotient form gives inf/inf = NaN there).
        let y = 1.0 / (1.0 + x * x);
        if i == 0 {
            s * s * 2.0 * l / (std::f64::consts::PI * v) * y
        } else {
            s * s * l / (std::f64::consts::PI * v) * (3.0 * y - 2.0 * y * y)
        }
    }

    /// The axes `e_u, e_v, e_w` of the gust components (columns), world.
    pub fn axes(&self) -> nalgebra::Matrix3<f64> {
        self.axes
    }
}

/// A wind field uniform in space: the air velocity as a function of time (m/s, world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wind {
    /// A constant air velocity, m/s, world.
    Constant(Vector3<f64>),
    /// `mean + amplitude ⊙ sin(2π frequency t + phase)` per world axis: m/s, Hz, rad.
    Sinusoid {
        /// Mean, m/s.
        mean: Vector3<f64>,
        /// Amplitude per axis, m/s.
        amplitude: Vector3<f64>,
        /// Frequency per axis, Hz (≥ 0).
        frequency: Vector3<f64>,
        /// Phase per axis, rad.
        phase: Vector3<f64>,
    },
    /// The mean wind plus Dryden turbulence.
    Dryden(Dryden),
}

impl Wind {
    /// Checks a sinusoidal wind (finite entries, frequencies ≥ 0).
    pub fn sinusoid(mean: Vector3<f64>, amplitude: Vector3<f64>, frequency: Vector3<f64>, phase: Vector3<f64>) -> Result<Self> {
        for (name, v) in [("mean", &mean), ("amplitude", &amplitude), ("frequency", &frequency), ("phase", &phase)] {
            check_finite(name, v.as_slice())?;
        }
        if let Some(i) = frequency.iter().position(|f| *f < 0.0) {
            return Err(Error::invalid(format!("frequency[{i}]"), frequency[i], ">= 0, Hz"));
        }
        Ok(Wind::Sinusoid { mean, amplitude, frequency, phase })
    }

    /// Checks a constant wind (finite).
    pub fn constant(v: Vector3<f64>) -> Result<Self> {
        check_finite("wind", v.as_slice())?;
        Ok(Wind::Constant(v))
    }

    /// The mean air velocity, m/s, world.
    pub fn mean(&self) -> Vector3<f64> {
        match self {
            Wind::Constant(v) => *v,
            Wind::Sinusoid { mean, .. } => *mean,
            Wind::Dryden(d) => d.mean,
        }
    }

    /// The same kind of wind with its mean, and for Dryden its intensity and seed, replaced
    /// where given (checked like the constructors; an intensity or a seed for a wind without
    /// turbulence is refused).
    pub fn replace(&self, mean: Option<Vector3<f64>>, intensity: Option<Vector3<f64>>, seed: Option<u64>) -> Result<Self> {
        match *self {
            Wind::Dryden(d) => {
                Dryden::new(mean.unwrap_or(d.mean), intensity.unwrap_or(d.intensity), d.length_scale, seed.unwrap_or(d.seed))
                    .map(Wind::Dryden)
            }
            _ if intensity.is_some() || seed.is_some() => {
                let kind = if matches!(self, Wind::Constant(_)) { "a constant wind" } else { "a sinusoid wind" };
                let field = if seed.is_some() { "seed" } else { "intensity" };
                Err(crate::error::Error::invalid(field, kind, "given only for a Wind.dryden (only it has turbulence)"))
            }
            Wind::Constant(v) => Wind::constant(mean.unwrap_or(v)),
            Wind::Sinusoid { mean: m, amplitude, frequency, phase } => Wind::sinusoid(mean.unwrap_or(m), amplitude, frequency, phase),
        }
    }

    /// The same wind with the Dryden seed `seed + offset` (wrapping), so that system
    /// `offset` of a batch has its own stream; other winds unchanged.
    pub fn with_seed_offset(&self, offset: u64) -> Self {
        match self {
            Wind::Dryden(d) => Wind::Dryden(Dryden { seed: d.seed.wrapping_add(offset), ..*d }),
            w => *w,
        }
    }
}

/// The wind over one run: where its random filters are (allocation-free, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindState {
    wind: Wind,
    rng: Xoshiro256,
    /// Longitudinal OU state, m/s.
    u: f64,
    /// Lateral and vertical filter states `(x1, x2)`.
    x: [Vector2<f64>; 2],
    t: f64,
}

impl WindState {
    /// The wind at `t = 0`, its filters drawn from their stationary distribution.
    pub fn new(wind: &Wind) -> Self {
        let mut st = WindState { wind: *wind, rng: Xoshiro256::new(0), u: 0.0, x: [Vector2::zeros(); 2], t: 0.0 };
        if let Wind::Dryden(d) = wind {
            st.rng = Xoshiro256::new(d.seed);
            let (a, b) = st.rng.normal_pair();
            let (c, e) = st.rng.normal_pair();
            let (f, _) = st.rng.normal_pair();
            st.u = d.intensity[0] * a;
            for (k, (n1, n2)) in [(b, c), (e, f)].into_iter().enumerate() {
                let lam = d.mean.norm() / d.length_scale[k + 1];
                st.x[k] = Vector2::new(n1 / (4.0 * lam.powi(3)).sqrt(), n2 / (4.0 * lam).sqrt());
            }
        }
        st
    }

    /// The air velocity now (m/s, world).
    #[inline]
    pub fn velocity(&self) -> Vector3<f64> {
        match &self.wind {
            Wind::Constant(v) => *v,
            Wind::Sinusoid { mean, amplitude, frequency, phase } => {
                let t = self.t;
                Vector3::from_fn(|i, _| mean[i] + amplitude[i] * (std::f64::consts::TAU * frequency[i] * t + phase[i]).sin())
            }
            Wind::Dryden(d) => {
                let mut g = Vector3::new(self.u, 0.0, 0.0);
                for k in 0..2 {
                    let lam = d.mean.norm() / d.length_scale[k + 1];
                    g[k + 1] = d.intensity[k + 1] / lam.sqrt() * (lam * lam * self.x[k][0] + 3f64.sqrt() * lam * self.x[k][1]);
                }
                d.mean + d.axes * g
            }
        }
    }

    /// Advances the wind by `h` s (≥ 0).
    #[inline]
    pub fn advance(&mut self, h: f64) {
        self.t += h;
        let Wind::Dryden(d) = self.wind else { return };
        if h == 0.0 {
            return;
        }
        let v = d.mean.norm();
        let (n0, n1) = self.rng.normal_pair();
        let (n2, n3) = self.rng.normal_pair();
        let (n4, _) = self.rng.normal_pair();
        let a = (-v * h / d.length_scale[0]).exp();
        self.u = a * self.u + d.intensity[0] * (-(-2.0 * v * h / d.length_scale[0]).exp_m1()).sqrt() * n0;
        for (k, (z1, z2)) in [(n1, n2), (n3, n4)].into_iter().enumerate() {
            let lam = v / d.length_scale[k + 1];
            let e = (-lam * h).exp();
            let phi = Matrix2::new(1.0 + lam * h, h, -lam * lam * h, 1.0 - lam * h) * e;
            let p = Matrix2::new(1.0 / (4.0 * lam.powi(3)), 0.0, 0.0, 1.0 / (4.0 * lam));
            let q = p - phi * p * phi.transpose();
            // Cholesky of the 2 × 2 step covariance (clamped at 0 against rounding).
            let l11 = q[(0, 0)].max(0.0).sqrt();
            let l21 = if l11 > 0.0 { q[(1, 0)] / l11 } else { 0.0 };
            let l22 = (q[(1, 1)] - l21 * l21).max(0.0).sqrt();
            self.x[k] = phi * self.x[k] + Vector2::new(l11 * z1, l21 * z1 + l22 * z2);
        }
    }
}

#[cfg(test)]
mod tests {
    //! The generator's reference values, the Dryden variance, the stationary start.
    use super::*;

    #[test]
    fn xoshiro_matches_the_reference_sequence() {
        // xoshiro256** from the state {1, 2, 3, 4}, by hand from the algorithm:
        // rotl(5·2, 7)·9 = 11520; then s1 = 0 gives 0; then s1 = 262149 gives
        // rotl(5·262149, 7)·9 = 1509978240.
        let mut r = Xoshiro256 { s: [1, 2, 3, 4] };
        let got: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(got, vec![11520, 0, 1509978240]);
        // Uniform deviates stay in the open interval.
        let mut r = Xoshiro256::new(0);
        assert!((0..10_000).map(|_| r.uniform()).all(|u| u > 0.0 && u < 1.0));
    }

    #[test]
    fn dryden_components_have_the_stated_variance() {
        let d = Dryden::new(Vector3::new(3.0, 4.0, 0.0), Vector3::new(1.0, 0.7, 0.5), Vector3::new(20.0, 10.0, 5.0), 7).unwrap();
        let mut st = WindState::new(&Wind::Dryden(d));
        let n = 400_000;
        let h = 0.05;
        let mut sum = Vector3::zeros();
        let mut sq = Vector3::zeros();
        for _ in 0..n {
            let g = d.axes().transpose() * (st.velocity() - d.mean);
            sum += g;
            sq += g.component_mul(&g);
            st.advance(h);
        }
        for i in 0..3 {
            let var = sq[i] / n as f64 - (sum[i] / n as f64).powi(2);
            // Correlated samples: the variance estimate's relative error is ~ sqrt(2 τ_c / T)
            // with the correlation time τ_c ≈ 2 L/V (≤ 8 s) and T = 2e4 s: ~ 3 %; 5 sigma.
            let tol = 5.0 * (2.0 * 2.0 * d.length_scale[i] / 5.0 / (n as f64 * h)).sqrt();
            assert!((var / d.intensity[i].powi(2) - 1.0).abs() < tol, "axis {i}: var {var} vs {}", d.intensity[i].powi(2));
        }
    }

    #[test]
    fn bad_dryden_and_sinusoid_parameters_name_the_field() {
        let e = Dryden::new(Vector3::zeros(), Vector3::repeat(1.0), Vector3::repeat(10.0), 0).unwrap_err();
        assert!(e.to_string().starts_with("mean"), "{e}");
        let e = Dryden::new(Vector3::x(), Vector3::new(1.0, -1.0, 1.0), Vector3::repeat(10.0), 0).unwrap_err();
        assert!(e.to_string().starts_with("intensity[1]"), "{e}");
        let e = Dryden::new(Vector3::x(), Vector3::repeat(1.0), Vector3::new(1.0, 1.0, 0.0), 0).unwrap_err();
        assert!(e.to_string().starts_with("length_scale[2]"), "{e}");
        let e = Wind::sinusoid(Vector3::zeros(), Vector3::zeros(), Vector3::new(0.0, -1.0, 0.0), Vector3::zeros()).unwrap_err();
        assert!(e.to_string().starts_with("frequency[1]"), "{e}");
    }
}
