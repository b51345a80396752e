//! Rounding bounds for the tests (issue 12): a tolerance near machine precision is
//! `factor * n_ops * EPSILON * magnitude`, derived from the operation count and the size of the
//! numbers involved, never from what passed on one machine. Rust's f64 arithmetic is IEEE and
//! never contracted to FMA, so the same code on the same inputs gives the same bits everywhere;
//! but libm's sin/cos/exp/powf/atan2 differ in the last bits between glibc, musl, macOS and
//! aarch64, so any expected value that goes through libm, or any comparison of two formulas,
//! needs a bound from here. Comparisons of one code path with itself (threads, batch vs single,
//! determinism) stay bit-exact. The audit that found the tight tolerances:
//!   grep -rnE '1e-1[3-9]|e-1[3-9]\b|EPSILON|ulp|assert_eq!\(.*f64|epsilon = 0' \
//!       tests/ fuzz/ rust/src examples --include='*.rs'
//! (the Python side, tests/conftest.py, has the same helper and grep). Public but hidden so the
//! integration tests (tests/*.rs) use this one helper too; not part of the API.

/// `factor * n_ops * f64::EPSILON * magnitude`: `n_ops` chained operations on numbers of size
/// `magnitude`, each rounding by ≤ eps/2 (a k-term dot product counts k, a norm k + 1, a libm
/// call 1 — they are faithful to ≤ 1 ulp); `factor` covers other summation orders and the two
/// sides of a comparison.
#[doc(hidden)]
pub fn rounding_bound(n_ops: f64, magnitude: f64, factor: f64) -> f64 {
    factor * n_ops * f64::EPSILON * magnitude
}

/// The manifold error of a state after one projection ([`crate::state::TautState::project`]
/// or `project_far`): |q| from one normalisation and the check's norm (9 ops), ω·q from the
/// tangent projection and its check (17, relative to |ω|), R from Newton-Schulz (9) or its
/// SVD fallback (`U D Vᵀ`: 12 ops, factor 8 for the Givens sweeps) — the largest of these.
#[doc(hidden)]
pub fn projected_tol() -> f64 {
    rounding_bound(17.0, 1.0, 2.0).max(rounding_bound(12.0, 1.0, 8.0))
}

/// The rounding of the taut derivative at a hanging hover (q = −e3, rates zero). Rᵀq, b3
/// and ρ are exact there for any yaw (products with 0 and ±1), so libm's sin/cos do not
/// enter. T: f (2), f/m_Q (1), ρ·J⁻¹ρ and ρ·α0 (6 + 6), the sums (3), the division (1):
/// 20 ops on m_L g. The accelerations (a_Q = (f − T)/m_Q − g: 4 more on f/m_Q; a_S adds
/// R(Ω̇ × r): 6; q̈ = (a_L − a_S)/L: 2; ω̇ = q × q̈: 3): 35 ops on (f/m_Q + |J⁻¹M| |r|)/L,
/// and Ω̇ = J⁻¹(M + ρT) itself: 20 + 4 ops on |J⁻¹M|. The tension alone: [`hover_tension_tol`].
#[doc(hidden)]
pub fn hover_derivative_tol(p: &crate::params::Params, f: f64, m: &nalgebra::Vector3<f64>) -> f64 {
    // |J⁻¹| |M| entrywise: the rounding of M + ρT is not along M, so J⁻¹'s anisotropy counts.
    let jm = (p.inertia_inv.abs() * m.abs()).amax();
    rounding_bound(35.0, (f / p.quad_mass + p.gravity + jm * p.offset.norm()) / p.cable_length, 2.0).max(rounding_bound(24.0, jm, 2.0))
}

/// The tension at a hanging hover with the trim input: 20 ops on `m_L g` (see above; the
/// numerator's and denominator's terms are all positive, no cancellation).
#[doc(hidden)]
pub fn hover_tension_tol(p: &crate::params::Params) -> f64 {
    rounding_bound(20.0, p.load_mass * p.gravity, 2.0)
}

/// A test reference moving along e1 at 1 m/s forever: neither periodic nor at rest.
#[doc(hidden)]
pub struct Line;

impl crate::trajectory::Trajectory for Line {
    fn derivatives(&self, t: f64) -> [nalgebra::Vector3<f64>; 7] {
        let mut d = [nalgebra::Vector3::zeros(); 7];
        d[0] = nalgebra::Vector3::new(t, 0.0, 0.0);
        d[1] = nalgebra::Vector3::x();
        d
    }
}

/// A test reference: 1 m along e1 in 2 s by the degree-7 smoothstep `35u⁴ − 84u⁵ + 70u⁶ −
/// 20u⁷` (u = t/2), at rest outside [0, 2] s; C³ where it joins its rest (x_L⁽⁴⁾ jumps).
#[doc(hidden)]
pub struct Ramp;

impl crate::trajectory::Trajectory for Ramp {
    fn derivatives(&self, t: f64) -> [nalgebra::Vector3<f64>; 7] {
        let u = (t / 2.0).clamp(0.0, 1.0);
        let mut c = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];
        let mut d = [nalgebra::Vector3::zeros(); 7];
        for (k, dk) in d.iter_mut().enumerate() {
            if k == 0 || (0.0 < u && u < 1.0) {
                dk.x = c.iter().rev().fold(0.0, |acc, ci| acc * u + ci) / 2f64.powi(k as i32);
            }
            c = core::array::from_fn(|i| if i + 1 < 8 { c[i + 1] * (i + 1) as f64 } else { 0.0 });
        }
        d
    }

    fn rest_interval(&self) -> Option<(f64, f64)> {
        Some((0.0, 2.0))
    }
}

/// `n` taut states in a row-major `(n, 24)` buffer, the paper's initial state with the body
/// turned by `1e-4 i` rad about e1 and a body rate that changes with `i`: the batches of the
/// benches and the probes (examples/*.rs), every row different, all on the manifold.
#[doc(hidden)]
pub fn bench_states(n: usize) -> Vec<f64> {
    use crate::state::{TautState, STATE_DIM};
    let mut x = vec![0.0; n * STATE_DIM];
    for i in 0..n {
        let mut s = TautState::paper_initial();
        s.rot = crate::math::rot_x(1e-4 * i as f64);
        s.big_omega = nalgebra::Vector3::new(0.1, -2e-5 * i as f64, 0.3);
        s.write_to(&mut x[i * STATE_DIM..]);
    }
    x
}
