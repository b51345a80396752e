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

use crate::lane_kernel::{self, Mask, Params4, State4, L, M, V};
use crate::params::Params;
use crate::state::STATE_DIM;
use nalgebra::{Matrix3, Vector3};

/// Systems per lane group.
pub const LANES: usize = 4;

#[inline(always)]
fn pack3(v: [&Vector3<f64>; LANES]) -> V {
    std::array::from_fn(|r| std::array::from_fn(|k| v[k][r]))
}

#[inline(always)]
fn pack33(m: [&Matrix3<f64>; LANES]) -> M {
    std::array::from_fn(|r| std::array::from_fn(|c| std::array::from_fn(|k| m[k][(r, c)])))
}

/// Four parameter sets, one per lane.
#[inline]
pub fn pack_params(p: [&Params; LANES]) -> Params4 {
    let f = |g: fn(&Params) -> f64| -> L { std::array::from_fn(|k| g(p[k])) };
    Params4 {
        quad_mass: f(|p| p.quad_mass),
        load_mass: f(|p| p.load_mass),
        inertia: pack33(p.map(|p| &p.inertia)),
        inertia_inv: pack33(p.map(|p| &p.inertia_inv)),
        cable_length: f(|p| p.cable_length),
        offset: pack3(p.map(|p| &p.offset)),
        gravity: f(|p| p.gravity),
    }
}

/// Four thrusts and moments, one per lane.
#[inline]
pub fn pack_inputs(u: &[(f64, Vector3<f64>); LANES]) -> (L, V) {
    (std::array::from_fn(|k| u[k].0), pack3([&u[0].1, &u[1].1, &u[2].1, &u[3].1]))
}

/// Four consecutive rows of a flat `(N, 24)` buffer (`x[..96]`), one system per lane.
#[inline(always)]
pub fn pack_rows(x: &[f64]) -> State4 {
    let x = &x[..LANES * STATE_DIM];
    let a = |j: usize| -> L { std::array::from_fn(|k| x[k * STATE_DIM + j]) };
    let v = |j: usize| -> V { [a(j), a(j + 1), a(j + 2)] };
    State4 { x_l: v(0), v_l: v(3), q: v(6), omega: v(9), rot: [v(12), v(15), v(18)], big_omega: v(21) }
}

/// Writes the four lanes of `s` as four consecutive rows of a flat buffer (`out[..96]`),
/// the layout of [`crate::state::TautState::write_to`].
#[inline(always)]
pub fn write_rows(s: &State4, out: &mut [f64]) {
    let out = &mut out[..LANES * STATE_DIM];
    let vs = [&s.x_l, &s.v_l, &s.q, &s.omega, &s.rot[0], &s.rot[1], &s.rot[2], &s.big_omega];
    for k in 0..LANES {
        for (j, v) in vs.iter().enumerate() {
            for r in 0..3 {
                out[k * STATE_DIM + 3 * j + r] = v[r][k];
            }
        }
    }
}

/// Which build of the kernel runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// AVX2 when the CPU has it, else portable (what the batches use).
    Auto,
    /// The portable build (SSE2 on x86-64), for tests and comparisons.
    Portable,
}

#[inline(always)]
fn step_body(p: &Params4, x: &[f64], thrust: L, moment: &V, dt: f64, out: &mut [f64]) -> Mask {
    let (y, far) = lane_kernel::step(p, &pack_rows(x), thrust, moment, dt);
    write_rows(&y, out);
    far
}

#[inline(always)]
fn derivative_body(p: &Params4, x: &[f64], thrust: L, moment: &V, out: &mut [f64]) {
    write_rows(&lane_kernel::derivative(p, &pack_rows(x), thrust, moment), out);
}

#[inline(never)]
fn step_portable(p: &Params4, x: &[f64], thrust: L, moment: &V, dt: f64, out: &mut [f64]) -> Mask {
    step_body(p, x, thrust, moment, dt, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_avx2(p: &Params4, x: &[f64], thrust: L, moment: &V, dt: f64, out: &mut [f64]) -> Mask {
    step_body(p, x, thrust, moment, dt, out)
}

#[inline(never)]
fn derivative_portable(p: &Params4, x: &[f64], thrust: L, moment: &V, out: &mut [f64]) {
    derivative_body(p, x, thrust, moment, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn derivative_avx2(p: &Params4, x: &[f64], thrust: L, moment: &V, out: &mut [f64]) {
    derivative_body(p, x, thrust, moment, out)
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
/// returns the lanes that must be recomputed by the scalar path (their rotation left the
/// Newton–Schulz range). Lanes not flagged have the scalar path's bits.
#[inline]
pub fn step_rows(kernel: Kernel, p: &Params4, x: &[f64], thrust: L, moment: &V, dt: f64, out: &mut [f64]) -> Mask {
    #[cfg(target_arch = "x86_64")]
    if avx2(kernel) {
        // SAFETY: `step_avx2` needs only AVX2, which `avx2` has just checked the CPU has.
        #[allow(unsafe_code)]
        return unsafe { step_avx2(p, x, thrust, moment, dt, out) };
    }
    step_portable(p, x, thrust, moment, dt, out)
}

/// [`crate::dynamics::taut_derivative`] (the derivatives) of the four systems in rows
/// `x[..96]` into `out[..96]`.
#[inline]
pub fn derivative_rows(kernel: Kernel, p: &Params4, x: &[f64], thrust: L, moment: &V, out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if avx2(kernel) {
        // SAFETY: `derivative_avx2` needs only AVX2, which `avx2` has just checked the CPU has.
        #[allow(unsafe_code)]
        return unsafe { derivative_avx2(p, x, thrust, moment, out) };
    }
    derivative_portable(p, x, thrust, moment, out)
}

#[cfg(test)]
mod tests {
    //! Lanes equal the scalar functions bit for bit (the batch-level tests over random
    //! states and parameters, both kernel builds, are in `batch.rs`).
    use super::*;
    use crate::dynamics::{step_taut, taut_derivative};
    use crate::math::rot_x;
    use crate::state::TautState;

    #[test]
    fn pack_and_write_are_inverse_and_a_far_rotation_is_flagged() {
        let p = Params::paper();
        let mut s = [TautState::paper_initial(); LANES];
        for (k, x) in s.iter_mut().enumerate() {
            x.rot = rot_x(0.1 * k as f64);
            x.big_omega = Vector3::new(0.1 * k as f64, -0.3, 2.0);
        }
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let mut back = vec![0.0; rows.len()];
        write_rows(&pack_rows(&rows), &mut back);
        assert_eq!(back, rows);
        let u = [(5.0, Vector3::new(1e-3, 0.0, -2e-3)); LANES];
        let (f, m) = pack_inputs(&u);
        let p4 = pack_params([&p; LANES]);
        for kernel in [Kernel::Auto, Kernel::Portable] {
            let (mut y, mut d) = (vec![0.0; rows.len()], vec![0.0; rows.len()]);
            let far = step_rows(kernel, &p4, &rows, f, &m, 1e-2, &mut y);
            derivative_rows(kernel, &p4, &rows, f, &m, &mut d);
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
