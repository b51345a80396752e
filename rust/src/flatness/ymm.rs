//! The cheap steps of [`super::solve_y`], the load side ([`super::LoadSide::new`]) and the
//! final pass's frame and rates ([`super::rates`]) on AVX2 registers: each 3-vector in one `ymm` register (x, y, z and a zero lane), for the AVX2
//! build of the unrecorded map ([`super::flat_reference_unrecorded`]). LLVM's vectoriser
//! leaves these 3-vectors in scalars and pairs (two or three instructions per vector
//! operation, and the shuffles between them); here a sum, difference or scaling of 3-vectors
//! is one instruction, a cross product six (`(a ∘ b.yzx − a.yzx ∘ b).yzx`: three lane
//! permutations, two products, one difference), a dot product five (the product, then two
//! scalar additions with a shuffle and a lane extraction).
//!
//! The same IEEE operations on the same numbers in the same order as the portable code
//! ([`super::FrameParts::at`], `unit_to_order_4`, with nalgebra's `dot` `(a₀b₀ + a₁b₁) + a₂b₂`,
//! `cross`, `norm`, and the 6-vector's `norm` summed in index order), so the same bits:
//! `the_unrecorded_map_is_the_recorded_one` compares this build with the portable recorded
//! map (paper's circle, 0.5 Hz, random cases, edge cases with signed zeros and non-finite
//! inputs). The zero lane stays zero (every operation maps zeros to zero) and is never read.
//! Every function is a safe `#[target_feature(enable = "avx2")]` function, callable from the
//! AVX2 build of the map only.
use super::{newton, offset_free_y, FixedPointInfo, Frame, LoadSide, Rates, CHEAP_RATIO, FAST_RATIO, MAX_CHEAP, MAX_PASSES};
use crate::params::Params;
use nalgebra::{Matrix3, Vector3, Vector6};
use std::arch::x86_64::*;

/// A 3-vector (x, y, z, 0).
type V = __m256d;

#[target_feature(enable = "avx2")]
#[inline]
fn load(v: &Vector3<f64>) -> V {
    bytemuck::cast([v[0], v[1], v[2], 0.0])
}

#[target_feature(enable = "avx2")]
#[inline]
fn store(v: V) -> Vector3<f64> {
    let a: [f64; 4] = bytemuck::cast(v);
    Vector3::new(a[0], a[1], a[2])
}

#[target_feature(enable = "avx2")]
#[inline]
fn splat(x: f64) -> V {
    _mm256_set1_pd(x)
}

#[target_feature(enable = "avx2")]
#[inline]
fn add(a: V, b: V) -> V {
    _mm256_add_pd(a, b)
}

#[target_feature(enable = "avx2")]
#[inline]
fn sub(a: V, b: V) -> V {
    _mm256_sub_pd(a, b)
}

#[target_feature(enable = "avx2")]
#[inline]
fn mul(a: V, b: V) -> V {
    _mm256_mul_pd(a, b)
}

/// (y, z, x, pad).
#[target_feature(enable = "avx2")]
#[inline]
fn yzx(a: V) -> V {
    _mm256_permute4x64_pd::<0b11_00_10_01>(a)
}

/// `a × b` as nalgebra's `cross` (`(a_y b_z − a_z b_y, a_z b_x − a_x b_z, a_x b_y − a_y b_x)`):
/// `t = a ∘ b.yzx − a.yzx ∘ b` holds those entries in the order (z, x, y), and `t.yzx` puts
/// them in place.
#[target_feature(enable = "avx2")]
#[inline]
fn cross(a: V, b: V) -> V {
    yzx(sub(mul(a, yzx(b)), mul(yzx(a), b)))
}

/// `(p₀ + p₁) + p₂` of `p = a ∘ b`, as nalgebra's `dot` of 3-vectors.
#[target_feature(enable = "avx2")]
#[inline]
fn dot(a: V, b: V) -> f64 {
    let p = mul(a, b);
    let lo = _mm256_castpd256_pd128(p);
    let s = _mm_add_sd(lo, _mm_unpackhi_pd(lo, lo));
    _mm_cvtsd_f64(_mm_add_sd(s, _mm256_extractf128_pd::<1>(p)))
}

/// `‖(a, b)‖` of the 6-vector, its squares summed in index order as nalgebra's `norm`.
#[target_feature(enable = "avx2")]
#[inline]
fn norm6(a: V, b: V) -> f64 {
    let (pa, pb) = (mul(a, a), mul(b, b));
    let (la, lb) = (_mm256_castpd256_pd128(pa), _mm256_castpd256_pd128(pb));
    let mut s = _mm_add_sd(la, _mm_unpackhi_pd(la, la));
    s = _mm_add_sd(s, _mm256_extractf128_pd::<1>(pa));
    s = _mm_add_sd(s, lb);
    s = _mm_add_sd(s, _mm_unpackhi_pd(lb, lb));
    s = _mm_add_sd(s, _mm256_extractf128_pd::<1>(pb));
    _mm_cvtsd_f64(s).sqrt()
}

/// The frame at y = (F, Ḟ) = (`f0`, `f1`): [`super::FrameParts::at`]'s operations, keeping
/// what the step and the final frame need.
struct Parts {
    b1: V,
    b2: V,
    b3: V,
    omega: V,
    oo: f64,
    v2: V,
    v3: V,
}

#[target_feature(enable = "avx2")]
#[inline]
fn at(f0: V, f1: V, b1d: V, r: &[V; 3]) -> Parts {
    let n_inv = dot(f0, f0).sqrt().recip();
    let b3 = mul(f0, splat(n_inv));
    let c = cross(f0, b1d);
    let c_inv = dot(c, c).sqrt().recip();
    let b2 = mul(c, splat(c_inv));
    let b1 = cross(b2, b3);
    let k = dot(b3, b1d);
    let yaw = -(k * dot(b2, f1)) * c_inv;
    let omega = add(mul(cross(b3, f1), splat(n_inv)), mul(b3, splat(yaw)));
    let rho = add(add(mul(b1, r[0]), mul(b2, r[1])), mul(b3, r[2]));
    let oo = dot(omega, omega);
    let v1 = cross(omega, rho);
    let v2 = sub(mul(omega, splat(dot(omega, rho))), mul(rho, splat(oo)));
    let v3 = mul(v1, splat(-oo));
    Parts { b1, b2, b3, omega, oo, v2, v3 }
}

/// [`super::solve_y`] without the record (`RECORD = false`), its cheap steps on AVX2
/// registers; Newton, where they contract slowly, is the portable code's.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn solve_y(
    p: &Params,
    derivs: &[Vector3<f64>; 7],
    load: &LoadSide,
    b1d: &Vector3<f64>,
    r: &Vector3<f64>,
) -> Option<(Frame, FixedPointInfo)> {
    let m_q = p.quad_mass;
    let c = offset_free_y(p, derivs, load);
    let (c0, c1) = (self::load(&Vector3::new(c[0], c[1], c[2])), self::load(&Vector3::new(c[3], c[4], c[5])));
    let (mut y0, mut y1) = (c0, c1);
    let mut info = FixedPointInfo { passes: 0, change: [0.0; MAX_PASSES], omega_change: [0.0; MAX_PASSES], newton: true, jacobians: 0 };
    let (mut step, mut ratio, mut last_ratio) = (f64::INFINITY, 1.0, 1.0);
    let scale = f64::EPSILON * c.norm();
    let (b1d_v, rv, mq) = (self::load(b1d), [splat(r[0]), splat(r[1]), splat(r[2])], splat(m_q));
    for k in 0..=MAX_CHEAP {
        let fr = at(y0, y1, b1d_v, &rv);
        if k > 0 {
            info.passes = k;
            let q = if ratio > last_ratio { ratio } else { last_ratio };
            let left = if q <= FAST_RATIO { step * q * q } else { step * ratio };
            if step <= scale || (ratio < 0.5 && left <= scale * (1.0 - ratio)) {
                let (b1, b2, b3) = (store(fr.b1), store(fr.b2), store(fr.b3));
                let frame = Frame {
                    rot: Matrix3::from_columns(&[b1, b2, b3]),
                    omega: Vector3::new(dot(fr.b1, fr.omega), dot(fr.b2, fr.omega), dot(fr.b3, fr.omega)),
                    w: [store(fr.v2), store(fr.v3), store(mul(fr.v2, splat(-fr.oo)))],
                };
                return Some((frame, info));
            }
            if (ratio > CHEAP_RATIO && k > 1) || k == MAX_CHEAP {
                break;
            }
        }
        let (n0, n1) = (sub(c0, mul(fr.v2, mq)), sub(c1, mul(fr.v3, mq)));
        let last_step = step;
        last_ratio = ratio;
        step = norm6(sub(n0, y0), sub(n1, y1));
        if !step.is_finite() {
            return None;
        }
        ratio = if k == 0 { 1.0 } else { step / last_step };
        (y0, y1) = (n0, n1);
    }
    let (a, b) = (store(y0), store(y1));
    newton(b1d, r, m_q, &c, Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2]), info)
}

/// [`LoadSide::new`] on AVX2 registers (`unit_to_order_4`'s operations in its order).
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn load_side(p: &Params, derivs: &[Vector3<f64>; 7]) -> LoadSide {
    let d: [V; 7] = core::array::from_fn(|k| load(&derivs[k]));
    let v = [add(d[2], load(&Vector3::new(0.0, 0.0, p.gravity))), d[3], d[4], d[5], d[6]];
    let n_inv = splat(dot(v[0], v[0]).sqrt().recip());
    let b0 = mul(v[0], n_inv);
    let n1 = dot(b0, v[1]);
    let b1 = mul(sub(v[1], mul(b0, splat(n1))), n_inv);
    let n2 = dot(b1, v[1]) + dot(b0, v[2]);
    let b2 = mul(sub(sub(v[2], mul(b1, splat(2.0 * n1))), mul(b0, splat(n2))), n_inv);
    let n3 = dot(b2, v[1]) + 2.0 * dot(b1, v[2]) + dot(b0, v[3]);
    let b3 = mul(sub(sub(sub(v[3], mul(b2, splat(3.0 * n1))), mul(b1, splat(3.0 * n2))), mul(b0, splat(n3))), n_inv);
    let n4 = dot(b3, v[1]) + 3.0 * (dot(b2, v[2]) + dot(b1, v[3])) + dot(b0, v[4]);
    let b4 = mul(
        sub(sub(sub(sub(v[4], mul(b3, splat(4.0 * n1))), mul(b2, splat(6.0 * n2))), mul(b1, splat(4.0 * n3))), mul(b0, splat(n4))),
        n_inv,
    );
    // q = −b (the sign flipped), x_S = x_L − L q.
    let q = [b0, b1, b2, b3, b4].map(|b| _mm256_xor_pd(b, splat(-0.0)));
    let l = splat(p.cable_length);
    LoadSide { q: q.map(|b| store(b)), x_s: core::array::from_fn(|k| store(sub(d[k], mul(q[k], l)))) }.within(derivs)
}

/// [`super::rates`] (the final pass's frame and rates from F, Ḟ, F̈) on AVX2 registers.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn rates(f: &[Vector3<f64>; 3], b1d: &Vector3<f64>) -> Rates {
    let (f0, f1, f2, b1d) = (load(&f[0]), load(&f[1]), load(&f[2]), load(b1d));
    // `super::first_order`.
    let n = dot(f0, f0).sqrt();
    let n_inv = n.recip();
    let b3 = mul(f0, splat(n_inv));
    let n1 = dot(b3, f1);
    let b3_1 = mul(sub(f1, mul(b3, splat(n1))), splat(n_inv));
    let k0 = dot(b3, b1d);
    let u = sub(b1d, mul(b3, splat(k0)));
    let m_inv = dot(u, u).sqrt().recip();
    let b1 = mul(u, splat(m_inv));
    let b2 = cross(b3, b1);
    let w1 = -dot(b2, b3_1);
    let w2 = dot(b1, b3_1);
    let w3 = k0 * w1 * m_inv;
    let k1 = dot(b3_1, b1d);
    let b2_b3_2 = (dot(b2, f2) + 2.0 * n1 * w1) * n_inv;
    let b1_b3_2 = (dot(b1, f2) - 2.0 * n1 * w2) * n_inv;
    let b2_u2 = -(k0 * b2_b3_2 - 2.0 * k1 * w1);
    let m1 = -(k0 * w2);
    let b2_b1_2 = (b2_u2 - 2.0 * m1 * w3) * m_inv;
    Rates {
        rot_d: Matrix3::from_columns(&[store(b1), store(b2), store(b3)]),
        omega_d: Vector3::new(w1, w2, w3),
        omega_d_dot: Vector3::new(w2 * w3 - b2_b3_2, b1_b3_2 - w1 * w3, b2_b1_2 - w1 * w2),
        thrust_d: n,
    }
}
