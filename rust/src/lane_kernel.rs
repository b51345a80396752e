//! The taut derivative, RK4 and projection of four systems at once, written out on plain
//! `[f64; 4]` lanes (structure of arrays within a group of 4), for [`crate::lanes`].
//!
//! Every function is `#[inline(always)]` and loop-free over the lanes' entries (each lane
//! operation is one expression per lane), so that the whole step inlines into one body
//! which LLVM vectorises: two SSE2 halves in the portable build, one `ymm` register per
//! lane value inside the AVX2 entry of [`crate::lanes`].
//!
//! **Bits.** This is a transcription of [`crate::dynamics::taut::taut_derivative_of`],
//! [`crate::integrate::rk4`], [`crate::state::TautState::axpy`] and
//! [`crate::state::TautState::project_lanes`] with nalgebra's operations spelled out in
//! nalgebra's order: a 3-vector dot product is `(a0 b0 + a1 b1) + a2 b2`, a matrix product
//! entry `(a_i0 b_0j + a_i1 b_1j) + a_i2 b_2j` (its gemv, column by column; the
//! multiplications by its `alpha = 1` are exact), the cross product
//! `(a_y b_z − a_z b_y, a_z b_x − a_x b_z, a_x b_y − a_y b_x)`, `‖v‖ = sqrt(v·v)`, a vector
//! divided by a scalar entry by entry, `Ṙ = R hat(Ω)` a full product with hat's zeros. Each
//! lane operation is the IEEE operation of the scalar code (no FMA: Rust never contracts
//! `a * b + c`, and neither path enables `fma`), so a lane has the bits of the scalar step
//! of its system; `batch.rs` tests this on random systems, in both builds of the kernel.
//! A change to the scalar arithmetic must be made here too (that test fails otherwise).

/// One value per system of a group of 4.
pub type L = [f64; 4];
/// A 3-vector of lanes.
pub type V = [L; 3];
/// A 3x3 matrix of lanes, `m[row][col]`.
pub type M = [[L; 3]; 3];
/// One mask bit per lane.
pub type Mask = [bool; 4];

/// A taut state of 4 systems (the fields of [`crate::state::TautState`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State4 {
    /// Load positions, m, world.
    pub x_l: V,
    /// Load velocities, m/s, world.
    pub v_l: V,
    /// Cable directions (unit).
    pub q: V,
    /// Cable angular velocities, rad/s.
    pub omega: V,
    /// Attitudes.
    pub rot: M,
    /// Body rates, rad/s.
    pub big_omega: V,
}

/// The parameters of 4 systems (the fields of [`crate::params::ParamsOf`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params4 {
    /// `m_Q`, kg.
    pub quad_mass: L,
    /// `m_L`, kg.
    pub load_mass: L,
    /// `J`, kg m², body.
    pub inertia: M,
    /// `J⁻¹`.
    pub inertia_inv: M,
    /// `L`, m.
    pub cable_length: L,
    /// `r`, m, body.
    pub offset: V,
    /// `g`, m/s².
    pub gravity: L,
}

#[inline(always)]
pub(crate) fn splat(x: f64) -> L {
    [x; 4]
}

#[inline(always)]
fn add(a: L, b: L) -> L {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
}

#[inline(always)]
fn sub(a: L, b: L) -> L {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3]]
}

#[inline(always)]
fn mul(a: L, b: L) -> L {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]]
}

#[inline(always)]
fn div(a: L, b: L) -> L {
    [a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3]]
}

#[inline(always)]
fn neg(a: L) -> L {
    [-a[0], -a[1], -a[2], -a[3]]
}

#[inline(always)]
fn sqrt(a: L) -> L {
    [a[0].sqrt(), a[1].sqrt(), a[2].sqrt(), a[3].sqrt()]
}

#[inline(always)]
fn vadd(a: &V, b: &V) -> V {
    [add(a[0], b[0]), add(a[1], b[1]), add(a[2], b[2])]
}

#[inline(always)]
fn vsub(a: &V, b: &V) -> V {
    [sub(a[0], b[0]), sub(a[1], b[1]), sub(a[2], b[2])]
}

/// `a * s` (nalgebra's vector times scalar).
#[inline(always)]
fn vscale(a: &V, s: L) -> V {
    [mul(a[0], s), mul(a[1], s), mul(a[2], s)]
}

/// `a / s`, entry by entry.
#[inline(always)]
fn vdiv(a: &V, s: L) -> V {
    [div(a[0], s), div(a[1], s), div(a[2], s)]
}

#[inline(always)]
fn vneg(a: &V) -> V {
    [neg(a[0]), neg(a[1]), neg(a[2])]
}

/// nalgebra's 3-vector dot: `(a0 b0 + a1 b1) + a2 b2`.
#[inline(always)]
fn dot(a: &V, b: &V) -> L {
    add(add(mul(a[0], b[0]), mul(a[1], b[1])), mul(a[2], b[2]))
}

#[inline(always)]
fn cross(a: &V, b: &V) -> V {
    [sub(mul(a[1], b[2]), mul(a[2], b[1])), sub(mul(a[2], b[0]), mul(a[0], b[2])), sub(mul(a[0], b[1]), mul(a[1], b[0]))]
}

/// `m v` (nalgebra's gemv: `(m_i0 v0 + m_i1 v1) + m_i2 v2`).
#[inline(always)]
fn mv(m: &M, v: &V) -> V {
    let row = |i: usize| add(add(mul(m[i][0], v[0]), mul(m[i][1], v[1])), mul(m[i][2], v[2]));
    [row(0), row(1), row(2)]
}

/// `mᵀ v` (nalgebra's product with the transposed matrix).
#[inline(always)]
fn mtv(m: &M, v: &V) -> V {
    let row = |i: usize| add(add(mul(m[0][i], v[0]), mul(m[1][i], v[1])), mul(m[2][i], v[2]));
    [row(0), row(1), row(2)]
}

/// `a b`.
#[inline(always)]
fn mm(a: &M, b: &M) -> M {
    let e = |i: usize, j: usize| add(add(mul(a[i][0], b[0][j]), mul(a[i][1], b[1][j])), mul(a[i][2], b[2][j]));
    [[e(0, 0), e(0, 1), e(0, 2)], [e(1, 0), e(1, 1), e(1, 2)], [e(2, 0), e(2, 1), e(2, 2)]]
}

/// `aᵀ b`.
#[inline(always)]
fn mtm(a: &M, b: &M) -> M {
    let e = |i: usize, j: usize| add(add(mul(a[0][i], b[0][j]), mul(a[1][i], b[1][j])), mul(a[2][i], b[2][j]));
    [[e(0, 0), e(0, 1), e(0, 2)], [e(1, 0), e(1, 1), e(1, 2)], [e(2, 0), e(2, 1), e(2, 2)]]
}

#[inline(always)]
fn mmap(a: &M, b: &M, f: impl Fn(L, L) -> L) -> M {
    let r = |i: usize| [f(a[i][0], b[i][0]), f(a[i][1], b[i][1]), f(a[i][2], b[i][2])];
    [r(0), r(1), r(2)]
}

/// [`crate::math::hat`]: `[[0, −a_z, a_y], [a_z, 0, −a_x], [−a_y, a_x, 0]]`.
#[inline(always)]
fn hat(a: &V) -> M {
    let z = splat(0.0);
    [[z, neg(a[2]), a[1]], [a[2], z, neg(a[0])], [neg(a[1]), a[0], z]]
}

/// [`crate::dynamics::taut::taut_derivative_of`] without external forces (the derivative).
#[inline(always)]
pub fn derivative(p: &Params4, s: &State4, thrust: L, moment: &V) -> State4 {
    let one = splat(1.0);
    let g = p.gravity;
    let r = &p.offset;
    let q = &s.q;
    let b3 = [s.rot[0][2], s.rot[1][2], s.rot[2][2]];
    let q_b = mtv(&s.rot, q);
    let rho = cross(r, &q_b);
    let q_dot = cross(&s.omega, q);

    let j_rho = mv(&p.inertia_inv, &rho);
    let torque = vsub(moment, &cross(&s.big_omega, &mv(&p.inertia, &s.big_omega)));
    let alpha0 = mv(&p.inertia_inv, &torque);
    let centripetal = cross(&s.big_omega, &cross(&s.big_omega, r));

    let inv_mass = add(add(div(one, p.load_mass), div(one, p.quad_mass)), dot(&rho, &j_rho));
    // `norm_squared` is `0 + v·v`; adding +0 to a sum of squares (never −0) is exact.
    let numerator = sub(
        sub(sub(mul(p.cable_length, dot(&q_dot, &q_dot)), div(mul(thrust, dot(q, &b3)), p.quad_mass)), dot(&q_b, &centripetal)),
        dot(&rho, &alpha0),
    );
    let tension = div(numerator, inv_mass);

    let big_omega_dot = mv(&p.inertia_inv, &vadd(&torque, &vscale(&rho, tension)));
    let zero = splat(0.0);
    let e3g = [mul(zero, g), mul(zero, g), mul(one, g)];
    let a_l = vsub(&vscale(&vneg(q), div(tension, p.load_mass)), &e3g);
    let a_q = vsub(&vdiv(&vadd(&vscale(&b3, thrust), &vscale(q, tension)), p.quad_mass), &e3g);
    let a_s = vadd(&a_q, &mv(&s.rot, &vadd(&centripetal, &cross(&big_omega_dot, r))));
    let q_ddot = vdiv(&vsub(&a_l, &a_s), p.cable_length);

    State4 {
        x_l: s.v_l,
        v_l: a_l,
        q: q_dot,
        omega: cross(q, &q_ddot),
        rot: mm(&s.rot, &hat(&s.big_omega)),
        big_omega: big_omega_dot,
    }
}

/// [`crate::state::TautState::axpy`]: `s + h d`.
#[inline(always)]
fn axpy(s: &State4, h: f64, d: &State4) -> State4 {
    let h = splat(h);
    let v = |a: &V, b: &V| vadd(a, &vscale(b, h));
    State4 {
        x_l: v(&s.x_l, &d.x_l),
        v_l: v(&s.v_l, &d.v_l),
        q: v(&s.q, &d.q),
        omega: v(&s.omega, &d.omega),
        rot: [v(&s.rot[0], &d.rot[0]), v(&s.rot[1], &d.rot[1]), v(&s.rot[2], &d.rot[2])],
        big_omega: v(&s.big_omega, &d.big_omega),
    }
}

/// [`crate::dynamics::taut::rk4_taut`] followed by [`crate::state::TautState::project_lanes`]:
/// the stepped states and the lanes whose rotation left the Newton–Schulz range (the caller
/// recomputes them by the scalar path, which takes the SVD there).
#[inline(always)]
pub fn step(p: &Params4, s: &State4, thrust: L, moment: &V, dt: f64) -> (State4, Mask) {
    let f = |x: &State4| derivative(p, x, thrust, moment);
    let k1 = f(s);
    let k2 = f(&axpy(s, 0.5 * dt, &k1));
    let k3 = f(&axpy(s, 0.5 * dt, &k2));
    let k4 = f(&axpy(s, dt, &k3));
    let y = axpy(&axpy(&axpy(&axpy(s, dt / 6.0, &k1), dt / 3.0, &k2), dt / 3.0, &k3), dt / 6.0, &k4);
    project(&y)
}

/// [`crate::state::TautState::project_lanes`]: [`crate::math::project_sphere`] and
/// [`crate::math::reorthonormalize_lanes`].
#[inline(always)]
fn project(y: &State4) -> (State4, Mask) {
    let qn = vdiv(&y.q, sqrt(dot(&y.q, &y.q)));
    let omega = vsub(&y.omega, &vscale(&qn, dot(&qn, &y.omega)));
    let (rot, far) = reorthonormalize(&y.rot);
    (State4 { q: qn, omega, rot, ..*y }, far)
}

/// [`crate::math::reorthonormalize_lanes`]: at most 4 Newton–Schulz passes
/// `x ← x − (x/2)(xᵀx − I)`, each lane frozen once its error (max |entry|) is below 1e-16
/// or above 0.1 (then flagged).
#[inline(always)]
fn reorthonormalize(r: &M) -> (M, Mask) {
    let (mut far, mut done) = ([false; 4], [false; 4]);
    let mut x = *r;
    let eye = |i: usize, j: usize| splat(if i == j { 1.0 } else { 0.0 });
    for _ in 0..4 {
        let xtx = mtm(&x, &x);
        let e: M = std::array::from_fn(|i| std::array::from_fn(|j| sub(xtx[i][j], eye(i, j))));
        // nalgebra's amax: |first entry|, then max with each |entry| in column-major order.
        let mut err = e[0][0].map(f64::abs);
        for (i, j) in [(1, 0), (2, 0), (0, 1), (1, 1), (2, 1), (0, 2), (1, 2), (2, 2)] {
            err = std::array::from_fn(|k| err[k].max(e[i][j][k].abs()));
        }
        for k in 0..4 {
            let now_far = err[k] > 0.1 && !done[k];
            far[k] |= now_far;
            done[k] |= now_far || err[k] < 1e-16;
        }
        if done == [true; 4] {
            break;
        }
        let half = splat(0.5);
        let xh: M = std::array::from_fn(|i| std::array::from_fn(|j| mul(x[i][j], half)));
        let next = mmap(&x, &mm(&xh, &e), sub);
        x = mmap(&x, &next, |old, new| std::array::from_fn(|k| if done[k] { old[k] } else { new[k] }));
    }
    (x, far)
}
