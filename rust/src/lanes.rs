//! Four systems at once: the taut step and derivative on `[f64; 4]` lanes
//! ([`crate::lane_kernel`]), for the batches of [`crate::batch`].
//!
//! The kernel is compiled twice: portable (SSE2 on x86-64) and inside an
//! `#[target_feature(enable = "avx2")]` function (one `ymm` register per lane value), chosen
//! at run time by `is_x86_feature_detected!`. Both are the same IEEE operations in the same
//! order as the scalar step (no FMA: `fma` is never enabled and Rust does not contract
//! `a * b + c`), so every lane has the bits of [`crate::dynamics::step_taut`] of its system
//! (tested in `batch.rs` for both builds). A lane that needs what has no lane form (the
//! SVD fallback of a rotation far from SO(3)) or whose result is not finite is recomputed by
//! the scalar path, so errors are the scalar path's too.
//!
//! The entry points take and write the flat `(N, 24)` rows themselves, so the packing of
//! 4 rows into lanes and back runs inside the AVX2 body as well.

use crate::lane_kernel::{self, Lanes, Soa};
use crate::params::Params;
use nalgebra::{Matrix3, Vector3};

/// Systems per lane group.
pub const LANES: usize = 4;

#[inline(always)]
fn pack3(v: [&Vector3<f64>; LANES]) -> [Lanes; 3] {
    std::array::from_fn(|r| std::array::from_fn(|k| v[k][r]))
}

#[inline(always)]
fn pack33(m: [&Matrix3<f64>; LANES]) -> [[Lanes; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| std::array::from_fn(|k| m[k][(r, c)])))
}

/// Four parameter sets, one per lane.
#[inline]
pub fn pack_params(p: [&Params; LANES]) -> Soa {
    let f = |g: fn(&Params) -> f64| -> Lanes { std::array::from_fn(|k| g(p[k])) };
    Soa {
        quad_mass: f(|p| p.quad_mass),
        load_mass: f(|p| p.load_mass),
        inertia: pack33(p.map(|p| &p.inertia)),
        inertia_inv: pack33(p.map(|p| &p.inertia_inv)),
        cable_length: f(|p| p.cable_length),
        offset: pack3(p.map(|p| &p.offset)),
        gravity: f(|p| p.gravity),
        inertia_diagonal: p.map(|p| p.inertia_diagonal),
    }
}

/// Four thrusts and moments, one per lane.
#[inline]
pub fn pack_inputs(u: &[(f64, Vector3<f64>); LANES]) -> (Lanes, [Lanes; 3]) {
    (std::array::from_fn(|k| u[k].0), pack3([&u[0].1, &u[1].1, &u[2].1, &u[3].1]))
}

/// Which build of the kernel runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// AVX2 when the CPU has it, else portable (what the batches use).
    Auto,
    /// The portable build ([`lane_kernel::portable`]), for tests and comparisons.
    Portable,
}

/// True when the AVX2 build may run (`is_x86_feature_detected!` caches its answer).
#[inline]
fn avx2(kernel: Kernel) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        kernel == Kernel::Auto && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = kernel;
        false
    }
}

/// [`crate::dynamics::step_taut`] of the four systems in rows `x[..96]` into `out[..96]`;
/// returns the lanes that must be recomputed by the scalar path: those whose rotation left
/// the Newton–Schulz range, or all four when a row is not finite or not on the manifold to
/// [`crate::state::MANIFOLD_TOL`] (the scalar path then reports it). Lanes not flagged have
/// the scalar path's bits.
///
/// # Panics
/// If `x` or `out` is shorter than 96 entries (4 rows of 24).
#[inline]
pub fn step_rows(kernel: Kernel, p: &Soa, x: &[f64], thrust: Lanes, moment: &[Lanes; 3], dt: f64, out: &mut [f64]) -> [bool; LANES] {
    #[cfg(target_arch = "x86_64")]
    if avx2(kernel) {
        // SAFETY: the AVX2 build needs only AVX2, which `avx2` has just checked the CPU has.
        #[allow(unsafe_code)]
        return unsafe { lane_kernel::avx2::step_rows(p, x, thrust, moment, dt, out) };
    }
    lane_kernel::portable::step_rows(p, x, thrust, moment, dt, out)
}

/// [`crate::dynamics::taut_derivative`] (the derivatives) of the four systems in rows
/// `x[..96]` into `out[..96]`; the lanes to recompute as for [`step_rows`].
///
/// # Panics
/// If `x` or `out` is shorter than 96 entries (4 rows of 24).
#[inline]
pub fn derivative_rows(kernel: Kernel, p: &Soa, x: &[f64], thrust: Lanes, moment: &[Lanes; 3], out: &mut [f64]) -> [bool; LANES] {
    #[cfg(target_arch = "x86_64")]
    if avx2(kernel) {
        // SAFETY: the AVX2 build needs only AVX2, which `avx2` has just checked the CPU has.
        #[allow(unsafe_code)]
        return unsafe { lane_kernel::avx2::derivative_rows(p, x, thrust, moment, out) };
    }
    lane_kernel::portable::derivative_rows(p, x, thrust, moment, out)
}

#[cfg(test)]
mod tests {
    //! Lanes equal the scalar functions bit for bit (the batch-level tests over random
    //! states and parameters, both kernel builds, are in `batch.rs`).
    use super::*;
    use crate::dynamics::{step_taut, taut_derivative};
    use crate::math::rot_x;
    use crate::state::{TautState, STATE_DIM};

    #[test]
    fn both_builds_equal_the_scalar_step_and_a_far_rotation_is_flagged() {
        let p = Params::paper();
        let mut s = [TautState::paper_initial(); LANES];
        for (k, x) in s.iter_mut().enumerate() {
            x.rot = rot_x(0.1 * k as f64);
            x.big_omega = Vector3::new(0.1 * k as f64, -0.3, 2.0);
        }
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let u = [(5.0, Vector3::new(1e-3, 0.0, -2e-3)); LANES];
        let (f, m) = pack_inputs(&u);
        let p4 = pack_params([&p; LANES]);
        for kernel in [Kernel::Auto, Kernel::Portable] {
            let (mut y, mut d) = (vec![0.0; rows.len()], vec![0.0; rows.len()]);
            let far = step_rows(kernel, &p4, &rows, f, &m, 1e-2, &mut y);
            assert_eq!(derivative_rows(kernel, &p4, &rows, f, &m, &mut d), [false; LANES]);
            assert_eq!(far, [false; LANES]);
            for k in 0..LANES {
                let row = k * STATE_DIM..(k + 1) * STATE_DIM;
                assert_eq!(y[row.clone()], step_taut(&p, &s[k], u[k].0, &u[k].1, 1e-2).to_array());
                assert_eq!(d[row], taut_derivative(&p, &s[k], u[k].0, &u[k].1).0.to_array());
            }
            // A huge spin over a long step takes RK4's R far from SO(3): flagged, not guessed.
            let mut s2 = s;
            s2[2].big_omega = Vector3::new(300.0, 0.0, 0.0);
            let rows: Vec<f64> = s2.iter().flat_map(|x| x.to_array()).collect();
            assert_eq!(step_rows(kernel, &p4, &rows, f, &m, 0.1, &mut y), [false, false, true, false]);
        }
    }
}
