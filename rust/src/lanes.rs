//! Four systems at once: the taut dynamics, RK4 and projection on `f64x4` lanes
//! ([`F64x4`], simba's `wide` type, the AoSoA layout of rapier/parry), for the batches of
//! [`crate::batch`].
//!
//! There is no lane copy of the physics: [`rk4_taut`], [`taut_derivative_of`] and
//! [`TautState::project_lanes`] are the generic functions the `f64` path runs, instantiated
//! on [`F64x4`]. Every lane operation is the IEEE operation of the scalar code on each lane
//! (add, sub, mul, div, sqrt, abs, max, comparisons; Rust never contracts `a * b + c` into an
//! FMA), in the same order, so a lane's result has the bits of the scalar call on that
//! system. The projection's data-dependent loop runs lane by lane under a mask
//! ([`crate::math::reorthonormalize_lanes`]); a lane that needs what has no lane form (the
//! SVD fallback of a rotation far from SO(3)) or whose result is not finite is recomputed by
//! the scalar path, so errors are the scalar path's too.

use crate::dynamics::taut::{rk4_taut, taut_derivative_of};
use crate::params::{Params, ParamsOf};
use crate::state::{TautState, STATE_DIM};
use nalgebra::{Matrix3, SimdBool, SimdValue, Vector3};

/// Four `f64` lanes (SSE2 pairs or AVX, as the target allows).
pub type F64x4 = simba::simd::WideF64x4;

/// Systems per lane group.
pub const LANES: usize = 4;

#[inline(always)]
fn pack(x: [f64; LANES]) -> F64x4 {
    F64x4::from(x)
}

#[inline(always)]
fn pack3(v: [&Vector3<f64>; LANES]) -> Vector3<F64x4> {
    Vector3::from_fn(|r, _| pack([v[0][r], v[1][r], v[2][r], v[3][r]]))
}

#[inline(always)]
fn pack33(m: [&Matrix3<f64>; LANES]) -> Matrix3<F64x4> {
    Matrix3::from_fn(|r, c| pack([m[0][(r, c)], m[1][(r, c)], m[2][(r, c)], m[3][(r, c)]]))
}

/// Four parameter sets, one per lane.
#[inline]
pub fn pack_params(p: [&Params; LANES]) -> ParamsOf<F64x4> {
    let f = |g: fn(&Params) -> f64| pack([g(p[0]), g(p[1]), g(p[2]), g(p[3])]);
    ParamsOf {
        quad_mass: f(|p| p.quad_mass),
        load_mass: f(|p| p.load_mass),
        inertia: pack33([&p[0].inertia, &p[1].inertia, &p[2].inertia, &p[3].inertia]),
        inertia_inv: pack33([&p[0].inertia_inv, &p[1].inertia_inv, &p[2].inertia_inv, &p[3].inertia_inv]),
        cable_length: f(|p| p.cable_length),
        offset: pack3([&p[0].offset, &p[1].offset, &p[2].offset, &p[3].offset]),
        gravity: f(|p| p.gravity),
    }
}

/// Four consecutive rows of a flat `(N, 24)` buffer (`x[..96]`), one system per lane.
#[inline]
pub fn pack_rows(x: &[f64]) -> TautState<F64x4> {
    let x = &x[..LANES * STATE_DIM];
    let a = |j: usize| pack([x[j], x[STATE_DIM + j], x[2 * STATE_DIM + j], x[3 * STATE_DIM + j]]);
    let v = |j: usize| Vector3::new(a(j), a(j + 1), a(j + 2));
    let rot = Matrix3::new(a(12), a(13), a(14), a(15), a(16), a(17), a(18), a(19), a(20));
    TautState { x_l: v(0), v_l: v(3), q: v(6), omega: v(9), rot, big_omega: v(21) }
}

/// Writes the four lanes of `s` as four consecutive rows of a flat buffer (`out[..96]`),
/// the layout of [`TautState::write_to`].
#[inline]
pub fn write_rows(s: &TautState<F64x4>, out: &mut [f64]) {
    let out = &mut out[..LANES * STATE_DIM];
    let mut put = |j: usize, x: &F64x4| {
        let x = x.0.to_array();
        for k in 0..LANES {
            out[k * STATE_DIM + j] = x[k];
        }
    };
    for (j, v) in [&s.x_l, &s.v_l, &s.q, &s.omega].into_iter().enumerate() {
        for r in 0..3 {
            put(3 * j + r, &v[r]);
        }
    }
    for r in 0..3 {
        for c in 0..3 {
            put(12 + 3 * r + c, &s.rot[(r, c)]);
        }
    }
    for r in 0..3 {
        put(21 + r, &s.big_omega[r]);
    }
}

/// Lane `k` of a lane state.
#[inline]
pub fn lane(s: &TautState<F64x4>, k: usize) -> TautState {
    let v = |v: &Vector3<F64x4>| v.map(|x| x.extract(k));
    TautState {
        x_l: v(&s.x_l),
        v_l: v(&s.v_l),
        q: v(&s.q),
        omega: v(&s.omega),
        rot: s.rot.map(|x| x.extract(k)),
        big_omega: v(&s.big_omega),
    }
}

/// Four thrusts and moments, one per lane.
#[inline]
pub fn pack_inputs(u: &[(f64, Vector3<f64>); LANES]) -> (F64x4, Vector3<F64x4>) {
    (pack([u[0].0, u[1].0, u[2].0, u[3].0]), pack3([&u[0].1, &u[1].1, &u[2].1, &u[3].1]))
}

/// [`crate::dynamics::step_taut`] of four systems at once: the lane results, and per lane
/// whether it must be recomputed by the scalar path (its rotation left the Newton–Schulz
/// range). Lanes not flagged have the scalar path's bits.
#[inline]
pub fn step4(
    p: &ParamsOf<F64x4>,
    s: &TautState<F64x4>,
    thrust: F64x4,
    moment: &Vector3<F64x4>,
    dt: f64,
) -> (TautState<F64x4>, [bool; LANES]) {
    let (y, far) = rk4_taut(p, s, thrust, moment, dt).project_lanes();
    let mask = far.bitmask();
    (y, std::array::from_fn(|k| mask & (1 << k) != 0))
}

/// [`crate::dynamics::taut_derivative`] of four systems at once (the derivatives only).
#[inline]
pub fn derivative4(p: &ParamsOf<F64x4>, s: &TautState<F64x4>, thrust: F64x4, moment: &Vector3<F64x4>) -> TautState<F64x4> {
    taut_derivative_of(p, s, thrust, moment, None).0
}

#[cfg(test)]
mod tests {
    //! Lanes equal the scalar functions bit for bit (the batch-level tests over random
    //! states and parameters are in `batch.rs`).
    use super::*;
    use crate::dynamics::{step_taut, taut_derivative};
    use crate::math::rot_x;

    #[test]
    fn pack_and_lane_are_inverse_and_a_far_rotation_is_flagged() {
        let p = Params::paper();
        let mut s = [TautState::paper_initial(); LANES];
        for (k, x) in s.iter_mut().enumerate() {
            x.rot = rot_x(0.1 * k as f64);
            x.big_omega = Vector3::new(0.1 * k as f64, -0.3, 2.0);
        }
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let x = pack_rows(&rows);
        let mut back = vec![0.0; rows.len()];
        write_rows(&x, &mut back);
        assert_eq!(back, rows);
        for k in 0..LANES {
            assert_eq!(lane(&x, k), s[k]);
        }
        let u = [(5.0, Vector3::new(1e-3, 0.0, -2e-3)); LANES];
        let (f, m) = pack_inputs(&u);
        let p4 = pack_params([&p; LANES]);
        let (y, far) = step4(&p4, &x, f, &m, 1e-2);
        let d = derivative4(&p4, &x, f, &m);
        for k in 0..LANES {
            assert!(!far[k]);
            assert_eq!(lane(&y, k), step_taut(&p, &s[k], u[k].0, &u[k].1, 1e-2));
            assert_eq!(lane(&d, k), taut_derivative(&p, &s[k], u[k].0, &u[k].1).0);
        }
        // A huge spin over a long step takes RK4's R far from SO(3): flagged, not guessed.
        s[2].big_omega = Vector3::new(300.0, 0.0, 0.0);
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let (_, far) = step4(&p4, &pack_rows(&rows), f, &m, 0.1);
        assert_eq!(far, [false, false, true, false]);
    }
}
