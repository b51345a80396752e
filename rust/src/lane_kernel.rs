//! The taut derivative, RK4 and projection of four systems at once, written out on plain
//! `[f64; 4]` lanes (structure of arrays within a group of 4), for [`crate::lanes`].
//!
//! The kernel is written once (the `kernel!` macro) over a handful of lane operations and
//! instantiated twice: [`portable`] on `[f64; 4]` (what LLVM makes of it: mostly scalar SSE2
//! code) and, on x86-64, [`avx2`] on `__m256d` (one `ymm` register per lane value; every
//! function there is a safe `#[target_feature(enable = "avx2")]` function, so the only
//! `unsafe` is the one call into it in [`crate::lanes`], after `is_x86_feature_detected!`).
//!
//! **Bits.** This is a transcription of [`crate::dynamics::taut::taut_derivative_of`],
//! [`crate::integrate::rk4`], [`crate::state::TautState::axpy`] and
//! [`crate::state::TautState::project_lanes`] with nalgebra's operations spelled out in
//! nalgebra's order: a 3-vector dot product is `(a0 b0 + a1 b1) + a2 b2`, a matrix product
//! entry `(a_i0 b_0j + a_i1 b_1j) + a_i2 b_2j` (its gemv, column by column; the
//! multiplications by its `alpha = 1` are exact), the cross product
//! `(a_y b_z − a_z b_y, a_z b_x − a_x b_z, a_x b_y − a_y b_x)`, `‖v‖ = sqrt(v·v)`, a vector
//! divided by a scalar entry by entry, `Ṙ = R hat(Ω)` row by row as `rᵢ × Ω` (the scalar
//! code's `rot_hat`). Each
//! lane operation is the IEEE operation of the scalar code (no FMA: Rust never contracts
//! `a * b + c`, and neither path enables `fma`), so a lane has the bits of the scalar step
//! of its system; `batch.rs` tests this on random systems, in both builds of the kernel.
//! A change to the scalar arithmetic must be made here too (that test fails otherwise).

/// The kernel over the lane type `L` and the lane operations of the module that invokes it,
/// every function carrying the attributes given (`#[inline(always)]`, or AVX2's
/// `#[target_feature]` with `#[inline]`).
macro_rules! kernel {
    ($(#[$attr:meta])*) => {
        /// A 3-vector of lanes.
        pub type V = [L; 3];
        /// A 3x3 matrix of lanes, `m[row][col]`.
        pub type M = [[L; 3]; 3];

        /// A taut state of 4 systems (the fields of [`crate::state::TautState`]).
        #[derive(Clone, Copy)]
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

        /// What every derivative of a group's step shares, computed once per group from its
        /// [`Soa`] with the scalar derivative's operations (so the same bits). The other
        /// parameters are read from the `Soa` where they are used (passed by reference,
        /// not copied per group).
        #[derive(Clone, Copy)]
        pub struct Params4 {
            /// `1 / m_L` (the scalar derivative's `1.0 / p.load_mass`).
            pub inv_load_mass: L,
            /// `1 / m_Q`.
            pub inv_quad_mass: L,
            /// `1 / L`.
            pub inv_cable_length: L,
            /// `g e₃` as the scalar derivative forms it: `(0 g, 0 g, 1 g)`.
            pub e3g: V,
            /// The lanes whose inertia is diagonal (each lane's `Params::inertia_diagonal`,
            /// [`Soa::inertia_diagonal`]), and whether all or any are.
            pub diagonal: Mask,
            /// All four lanes are in `diagonal`.
            pub all_diagonal: bool,
            /// Some lane is in `diagonal`.
            pub any_diagonal: bool,
        }

        $(#[$attr])*
        fn vadd(a: &V, b: &V) -> V {
            [add(a[0], b[0]), add(a[1], b[1]), add(a[2], b[2])]
        }

        $(#[$attr])*
        fn vsub(a: &V, b: &V) -> V {
            [sub(a[0], b[0]), sub(a[1], b[1]), sub(a[2], b[2])]
        }

        /// `a * s` (nalgebra's vector times scalar).
        $(#[$attr])*
        fn vscale(a: &V, s: L) -> V {
            [mul(a[0], s), mul(a[1], s), mul(a[2], s)]
        }

        /// `a / s`, entry by entry.
        $(#[$attr])*
        fn vdiv(a: &V, s: L) -> V {
            [div(a[0], s), div(a[1], s), div(a[2], s)]
        }

        $(#[$attr])*
        fn vneg(a: &V) -> V {
            [neg(a[0]), neg(a[1]), neg(a[2])]
        }

        /// nalgebra's 3-vector dot: `(a0 b0 + a1 b1) + a2 b2`.
        $(#[$attr])*
        fn dot(a: &V, b: &V) -> L {
            add(add(mul(a[0], b[0]), mul(a[1], b[1])), mul(a[2], b[2]))
        }

        $(#[$attr])*
        fn cross(a: &V, b: &V) -> V {
            [
                sub(mul(a[1], b[2]), mul(a[2], b[1])),
                sub(mul(a[2], b[0]), mul(a[0], b[2])),
                sub(mul(a[0], b[1]), mul(a[1], b[0])),
            ]
        }

        /// Entry `(i, j)` of `a b` (nalgebra's gemv: `(a_i0 b_0j + a_i1 b_1j) + a_i2 b_2j`),
        /// the rows of `a` and the column of `b` given.
        $(#[$attr])*
        fn dot3(a0: L, a1: L, a2: L, b0: L, b1: L, b2: L) -> L {
            add(add(mul(a0, b0), mul(a1, b1)), mul(a2, b2))
        }

        /// `m v`.
        $(#[$attr])*
        fn mv(m: &M, v: &V) -> V {
            [
                dot3(m[0][0], m[0][1], m[0][2], v[0], v[1], v[2]),
                dot3(m[1][0], m[1][1], m[1][2], v[0], v[1], v[2]),
                dot3(m[2][0], m[2][1], m[2][2], v[0], v[1], v[2]),
            ]
        }

        /// `m v` for `m` the lanes' `J` or `J⁻¹` (`ParamsOf::inertia_times`): the diagonal
        /// product in a lane with a diagonal inertia, the full product in the others, as the
        /// scalar step of each lane's system decides (a group of both kinds computes both and
        /// picks per lane, so that every lane keeps its scalar bits, zero signs included).
        $(#[$attr])*
        fn inertia_mv(p: &Params4, m: &M, v: &V) -> V {
            let diag = || [mul(m[0][0], v[0]), mul(m[1][1], v[1]), mul(m[2][2], v[2])];
            if p.all_diagonal {
                diag()
            } else if !p.any_diagonal {
                mv(m, v)
            } else {
                let (d, f) = (diag(), mv(m, v));
                [select(p.diagonal, d[0], f[0]), select(p.diagonal, d[1], f[1]), select(p.diagonal, d[2], f[2])]
            }
        }

        /// `mᵀ v` (nalgebra's product with the transposed matrix).
        $(#[$attr])*
        fn mtv(m: &M, v: &V) -> V {
            [
                dot3(m[0][0], m[1][0], m[2][0], v[0], v[1], v[2]),
                dot3(m[0][1], m[1][1], m[2][1], v[0], v[1], v[2]),
                dot3(m[0][2], m[1][2], m[2][2], v[0], v[1], v[2]),
            ]
        }

        /// `a b`.
        $(#[$attr])*
        fn mm(a: &M, b: &M) -> M {
            let mut out = [[splat(0.0); 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    out[i][j] = dot3(a[i][0], a[i][1], a[i][2], b[0][j], b[1][j], b[2][j]);
                }
            }
            out
        }

        /// `aᵀ b`.
        $(#[$attr])*
        fn mtm(a: &M, b: &M) -> M {
            let mut out = [[splat(0.0); 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    out[i][j] = dot3(a[0][i], a[1][i], a[2][i], b[0][j], b[1][j], b[2][j]);
                }
            }
            out
        }

        /// [`crate::dynamics::taut::taut_derivative_of`] without external forces (the
        /// derivative).
        $(#[$attr])*
        pub(crate) fn derivative(soa: &Soa, p: &Params4, s: &State4, thrust: L, moment: &V) -> State4 {
            let (inertia, inertia_inv) = (lanes33(&soa.inertia), lanes33(&soa.inertia_inv));
            let cable_length = from_array(soa.cable_length);
            let r = &lanes3(&soa.offset);
            let q = &s.q;
            let q_b = mtv(&s.rot, q);
            let rho = cross(r, &q_b);
            let q_dot = cross(&s.omega, q);

            let j_rho = inertia_mv(p, &inertia_inv, &rho);
            let torque = vsub(moment, &cross(&s.big_omega, &inertia_mv(p, &inertia, &s.big_omega)));
            let alpha0 = inertia_mv(p, &inertia_inv, &torque);
            let centripetal = cross(&s.big_omega, &cross(&s.big_omega, r));

            let (inv_m_l, inv_m_q, inv_len) = (p.inv_load_mass, p.inv_quad_mass, p.inv_cable_length);
            let thrust_accel = mul(thrust, inv_m_q);
            let inv_mass = add(add(inv_m_l, inv_m_q), dot(&rho, &j_rho));
            // `norm_squared` is `0 + v·v`; adding +0 to a sum of squares (never −0) is exact.
            let first = sub(mul(cable_length, dot(&q_dot, &q_dot)), mul(q_b[2], thrust_accel));
            let numerator = sub(sub(first, dot(&q_b, &centripetal)), dot(&rho, &alpha0));
            let tension = div(numerator, inv_mass);

            let big_omega_dot = inertia_mv(p, &inertia_inv, &vadd(&torque, &vscale(&rho, tension)));
            let a_l = vsub(&vscale(&vneg(q), mul(tension, inv_m_l)), &p.e3g);
            let mut body = vadd(&centripetal, &cross(&big_omega_dot, r));
            body[2] = add(body[2], thrust_accel);
            let w = mv(&s.rot, &body);

            State4 {
                x_l: s.v_l,
                v_l: a_l,
                q: q_dot,
                omega: vscale(&cross(&w, q), inv_len),
                rot: [cross(&s.rot[0], &s.big_omega), cross(&s.rot[1], &s.big_omega), cross(&s.rot[2], &s.big_omega)],
                big_omega: big_omega_dot,
            }
        }

        /// `a + b h` (one vector of [`crate::state::TautState::axpy`]).
        $(#[$attr])*
        fn vaxpy(a: &V, h: L, b: &V) -> V {
            vadd(a, &vscale(b, h))
        }

        /// [`crate::state::TautState::axpy`]: `s + h d`.
        $(#[$attr])*
        fn axpy(s: &State4, h: f64, d: &State4) -> State4 {
            let h = splat(h);
            State4 {
                x_l: vaxpy(&s.x_l, h, &d.x_l),
                v_l: vaxpy(&s.v_l, h, &d.v_l),
                q: vaxpy(&s.q, h, &d.q),
                omega: vaxpy(&s.omega, h, &d.omega),
                rot: [vaxpy(&s.rot[0], h, &d.rot[0]), vaxpy(&s.rot[1], h, &d.rot[1]), vaxpy(&s.rot[2], h, &d.rot[2])],
                big_omega: vaxpy(&s.big_omega, h, &d.big_omega),
            }
        }

        /// One vector of [`rk4_sum`]: `x + ((d1 + d4) a + (d2 + d3) b)`.
        $(#[$attr])*
        fn vsum(x: &V, a: L, b: L, [d1, d2, d3, d4]: [&V; 4]) -> V {
            vadd(x, &vadd(&vscale(&vadd(d1, d4), a), &vscale(&vadd(d2, d3), b)))
        }

        /// RK4's combination `s + ((k₁ + k₄) a + (k₂ + k₃) b)` entry by entry (the
        /// [`crate::integrate::Axpy::rk4_sum`] of a taut state).
        $(#[$attr])*
        fn rk4_sum(s: &State4, a: f64, b: f64, [k1, k2, k3, k4]: [&State4; 4]) -> State4 {
            let (a, b) = (splat(a), splat(b));
            let (r, [r1, r2, r3, r4]) = (&s.rot, [&k1.rot, &k2.rot, &k3.rot, &k4.rot]);
            State4 {
                x_l: vsum(&s.x_l, a, b, [&k1.x_l, &k2.x_l, &k3.x_l, &k4.x_l]),
                v_l: vsum(&s.v_l, a, b, [&k1.v_l, &k2.v_l, &k3.v_l, &k4.v_l]),
                q: vsum(&s.q, a, b, [&k1.q, &k2.q, &k3.q, &k4.q]),
                omega: vsum(&s.omega, a, b, [&k1.omega, &k2.omega, &k3.omega, &k4.omega]),
                rot: [
                    vsum(&r[0], a, b, [&r1[0], &r2[0], &r3[0], &r4[0]]),
                    vsum(&r[1], a, b, [&r1[1], &r2[1], &r3[1], &r4[1]]),
                    vsum(&r[2], a, b, [&r1[2], &r2[2], &r3[2], &r4[2]]),
                ],
                big_omega: vsum(&s.big_omega, a, b, [&k1.big_omega, &k2.big_omega, &k3.big_omega, &k4.big_omega]),
            }
        }

        /// [`crate::dynamics::taut::rk4_taut`] followed by
        /// [`crate::state::TautState::project_lanes`]: the stepped states and the lanes
        /// whose rotation left the Newton–Schulz range (the caller recomputes them by the
        /// scalar path, which takes the SVD there).
        $(#[$attr])*
        pub(crate) fn step(soa: &Soa, s: &State4, thrust: L, moment: &V, dt: f64) -> (State4, Mask) {
            let p = &params(soa);
            let k1 = derivative(soa, p, s, thrust, moment);
            let k2 = derivative(soa, p, &axpy(s, 0.5 * dt, &k1), thrust, moment);
            let k3 = derivative(soa, p, &axpy(s, 0.5 * dt, &k2), thrust, moment);
            let k4 = derivative(soa, p, &axpy(s, dt, &k3), thrust, moment);
            let y = rk4_sum(s, dt / 6.0, dt / 3.0, [&k1, &k2, &k3, &k4]);
            project(&y)
        }

        /// [`crate::state::TautState::project_lanes`]: [`crate::math::project_sphere`] and
        /// [`crate::math::reorthonormalize_lanes`].
        $(#[$attr])*
        fn project(y: &State4) -> (State4, Mask) {
            let qn = vdiv(&y.q, sqrt(dot(&y.q, &y.q)));
            let omega = vsub(&y.omega, &vscale(&qn, dot(&qn, &y.omega)));
            let (rot, far) = reorthonormalize(&y.rot);
            (State4 { q: qn, omega, rot, ..*y }, far)
        }

        /// [`crate::math::reorthonormalize_lanes`]: at most
        /// [`crate::math::NEWTON_SCHULZ_PASSES`] Newton–Schulz passes `x ← x − (x/2)(xᵀx − I)`,
        /// each lane frozen once its error (max |entry|) is above 0.1 (then flagged, no pass),
        /// or after the pass made at an error within [`crate::math::NEWTON_SCHULZ_LAST`].
        $(#[$attr])*
        fn reorthonormalize(r: &M) -> (M, Mask) {
            let (far_limit, last_limit, half) = (splat(0.1), splat(crate::math::NEWTON_SCHULZ_LAST), splat(0.5));
            let (mut far, mut done) = (no(), no());
            let mut x = *r;
            for _ in 0..crate::math::NEWTON_SCHULZ_PASSES {
                let (e, err) = orthogonality(&x);
                let now_far = and_not(gt(err, far_limit), done);
                far = or(far, now_far);
                done = or(done, now_far);
                if all(done) {
                    break;
                }
                let mut xh = x;
                for i in 0..3 {
                    for j in 0..3 {
                        xh[i][j] = mul(x[i][j], half);
                    }
                }
                let c = mm(&xh, &e);
                for i in 0..3 {
                    for j in 0..3 {
                        x[i][j] = select(done, x[i][j], sub(x[i][j], c[i][j]));
                    }
                }
                done = or(done, le(err, last_limit));
                if all(done) {
                    break;
                }
            }
            (x, far)
        }

        /// `xᵀx − I` and its max |entry| ([`crate::math::orthogonality_error`]).
        $(#[$attr])*
        fn orthogonality(x: &M) -> (M, L) {
            let mut e = mtm(x, x);
            for i in 0..3 {
                e[i][i] = sub(e[i][i], splat(1.0));
                // (`x − 0` off the diagonal is `x` exactly, so not spelled out.)
            }
            // nalgebra's amax: |first entry|, then max with each |entry| in column-major
            // order (the same for finite entries; a non-finite one makes the lane's result
            // non-finite, and such lanes are recomputed by the caller).
            let mut err = abs(e[0][0]);
            for (i, j) in [(1, 0), (2, 0), (0, 1), (1, 1), (2, 1), (0, 2), (1, 2), (2, 2)] {
                err = max(err, abs(e[i][j]));
            }
            (e, err)
        }

        /// Whether all four (finite) states pass
        /// [`crate::state::TautState::check_manifold`] at [`MANIFOLD_TOL`], with its
        /// operations (`|q|`, `ω·q`, `‖ω‖`, `‖RᵀR − I‖` and nalgebra's 3x3 determinant), so
        /// a group passes exactly when each of its rows would.
        $(#[$attr])*
        fn on_manifold(s: &State4) -> bool {
            let (tol, one, zero) = (splat(MANIFOLD_TOL), splat(1.0), splat(0.0));
            let bad_q = gt(abs(sub(sqrt(dot(&s.q, &s.q)), one)), tol);
            let w_q = dot(&s.omega, &s.q);
            let bad_w = gt(abs(w_q), mul(tol, max(sqrt(dot(&s.omega, &s.omega)), one)));
            let m = &s.rot;
            let minor1 = sub(mul(m[1][1], m[2][2]), mul(m[2][1], m[1][2]));
            let minor2 = sub(mul(m[1][0], m[2][2]), mul(m[2][0], m[1][2]));
            let minor3 = sub(mul(m[1][0], m[2][1]), mul(m[2][0], m[1][1]));
            let det = add(sub(mul(m[0][0], minor1), mul(m[0][1], minor2)), mul(m[0][2], minor3));
            let bad_r = or(gt(orthogonality(m).1, tol), lt(det, zero));
            !any(or(or(bad_q, bad_w), bad_r))
        }

        /// The 24 lane values of four rows `x[..96]` of a flat `(N, 24)` buffer, in the
        /// rows' order: six 4x4 transpositions of the rows' blocks of 4 entries.
        $(#[$attr])*
        fn transpose_rows(x: &[f64]) -> [L; STATE_DIM] {
            let x = &x[..4 * STATE_DIM];
            let mut a = [splat(0.0); STATE_DIM];
            for c in 0..STATE_DIM / 4 {
                let at = |k: usize| load(&x[k * STATE_DIM + 4 * c..]);
                let t = transpose4([at(0), at(1), at(2), at(3)]);
                // (Index loops, not `copy_from_slice` or iterator adapters: a build without
                // LTO does not inline those into this function and calls memcpy.)
                for i in 0..4 {
                    a[4 * c + i] = t[i];
                }
            }
            a
        }

        /// The lanes of 24 lane values in the rows' order.
        $(#[$attr])*
        fn state_of(a: &[L; STATE_DIM]) -> State4 {
            State4 {
                x_l: [a[0], a[1], a[2]],
                v_l: [a[3], a[4], a[5]],
                q: [a[6], a[7], a[8]],
                omega: [a[9], a[10], a[11]],
                rot: [[a[12], a[13], a[14]], [a[15], a[16], a[17]], [a[18], a[19], a[20]]],
                big_omega: [a[21], a[22], a[23]],
            }
        }

        /// The lanes whose entry in one of the 24 lane values is not finite: `v − v` is +0
        /// for a finite `v` and NaN for NaN and ±inf, and a sum of +0s and NaNs (summed as
        /// a tree, 24 → 12 → 6 → 3 → 1) is NaN exactly when one of them is.
        $(#[$attr])*
        fn not_finite(a: &[L; STATE_DIM]) -> Mask {
            let mut d = *a;
            for j in 0..STATE_DIM {
                d[j] = sub(d[j], d[j]);
            }
            let mut half = STATE_DIM / 2;
            while half >= 3 {
                for j in 0..half {
                    d[j] = add(d[j], d[j + half]);
                }
                half /= 2;
            }
            let zero = splat(0.0);
            not_le(add(add(d[0], d[1]), d[2]), zero)
        }

        /// Writes `s` as four rows `out[..96]`, the layout of
        /// [`crate::state::TautState::write_to`] (the transpositions of [`transpose_rows`]
        /// back), and returns the lanes whose row is not finite.
        $(#[$attr])*
        fn write_rows(s: &State4, out: &mut [f64]) -> Mask {
            let out = &mut out[..4 * STATE_DIM];
            let ([x, v, q, w, o], r) = ([&s.x_l, &s.v_l, &s.q, &s.omega, &s.big_omega], &s.rot);
            let a = [
                x[0], x[1], x[2], v[0], v[1], v[2], q[0], q[1], q[2], w[0], w[1], w[2], r[0][0], r[0][1], r[0][2], r[1][0], r[1][1],
                r[1][2], r[2][0], r[2][1], r[2][2], o[0], o[1], o[2],
            ];
            for c in 0..STATE_DIM / 4 {
                let t = transpose4([a[4 * c], a[4 * c + 1], a[4 * c + 2], a[4 * c + 3]]);
                for k in 0..4 {
                    store(t[k], &mut out[k * STATE_DIM + 4 * c..]);
                }
            }
            not_finite(&a)
        }

        $(#[$attr])*
        fn lanes3(v: &[Lanes; 3]) -> V {
            [from_array(v[0]), from_array(v[1]), from_array(v[2])]
        }

        $(#[$attr])*
        fn lanes33(m: &[[Lanes; 3]; 3]) -> M {
            [lanes3(&m[0]), lanes3(&m[1]), lanes3(&m[2])]
        }

        /// The parameters in this module's lanes.
        $(#[$attr])*
        fn params(p: &Soa) -> Params4 {
            let diagonal = p.inertia_diagonal;
            let (one, zero, g) = (splat(1.0), splat(0.0), from_array(p.gravity));
            let flag = |k: usize| if diagonal[k] { 0.0 } else { 1.0 };
            Params4 {
                inv_load_mass: div(one, from_array(p.load_mass)),
                inv_quad_mass: div(one, from_array(p.quad_mass)),
                inv_cable_length: div(one, from_array(p.cable_length)),
                e3g: [mul(zero, g), mul(zero, g), mul(one, g)],
                diagonal: lt(from_array([flag(0), flag(1), flag(2), flag(3)]), splat(0.5)),
                all_diagonal: diagonal == [true; 4],
                any_diagonal: diagonal != [false; 4],
            }
        }

        /// The four rows `x[..96]` in lanes, if they are all finite and on the manifold.
        $(#[$attr])*
        fn checked_rows(x: &[f64]) -> Option<State4> {
            let a = transpose_rows(x);
            let s = state_of(&a);
            (!any(not_finite(&a)) && on_manifold(&s)).then_some(s)
        }

        /// [`crate::dynamics::step_taut`] of the four systems in rows `x[..96]` into
        /// `out[..96]`; returns the lanes that must be recomputed by the scalar path: those
        /// whose rotation left the Newton–Schulz range or whose result is not finite, or all
        /// four (`out` untouched) when a row is not finite or off the manifold (the scalar
        /// path reports it).
        $(#[$attr])*
        pub(crate) fn step_rows(p: &Soa, x: &[f64], thrust: Lanes, moment: &[Lanes; 3], dt: f64, out: &mut [f64]) -> [bool; 4] {
            let Some(s) = checked_rows(x) else { return [true; 4] };
            let (y, far) = step(p, &s, from_array(thrust), &lanes3(moment), dt);
            bits(or(far, write_rows(&y, out)))
        }

        /// [`crate::dynamics::taut_derivative`] (the derivatives) of the four systems in
        /// rows `x[..96]` into `out[..96]`; the lanes to recompute as for [`step_rows`].
        $(#[$attr])*
        pub(crate) fn derivative_rows(p: &Soa, x: &[f64], thrust: Lanes, moment: &[Lanes; 3], out: &mut [f64]) -> [bool; 4] {
            let Some(s) = checked_rows(x) else { return [true; 4] };
            bits(write_rows(&derivative(p, &params(p), &s, from_array(thrust), &lanes3(moment)), out))
        }
    };
}

/// One `f64` per system of a group of 4.
pub type Lanes = [f64; 4];

/// The parameters of 4 systems, one entry per lane (built once per batch when shared).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Soa {
    /// `m_Q`, kg.
    pub quad_mass: Lanes,
    /// `m_L`, kg.
    pub load_mass: Lanes,
    /// `J`, kg m², body, `[row][col]`.
    pub inertia: [[Lanes; 3]; 3],
    /// `J⁻¹`.
    pub inertia_inv: [[Lanes; 3]; 3],
    /// `L`, m.
    pub cable_length: Lanes,
    /// `r`, m, body.
    pub offset: [Lanes; 3],
    /// `g`, m/s².
    pub gravity: Lanes,
    /// Each lane's [`crate::params::Params::inertia_diagonal`]: its step multiplies by the
    /// diagonals of `J` and `J⁻¹`, as the scalar step of its system does.
    pub inertia_diagonal: [bool; 4],
}

/// The kernel on `[f64; 4]`: any CPU.
pub mod portable {
    use super::{Lanes, Soa};
    use crate::state::{MANIFOLD_TOL, STATE_DIM};

    /// A lane value.
    pub type L = [f64; 4];
    /// A lane mask.
    pub type Mask = [bool; 4];

    #[inline(always)]
    fn splat(x: f64) -> L {
        [x; 4]
    }
    #[inline(always)]
    fn from_array(a: Lanes) -> L {
        a
    }
    #[inline(always)]
    fn to_array(a: L) -> Lanes {
        a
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
        a.map(f64::sqrt)
    }
    #[inline(always)]
    fn abs(a: L) -> L {
        a.map(f64::abs)
    }
    /// `f64::max` per lane (nalgebra's `simd_max` on `f64`).
    #[inline(always)]
    fn max(a: L, b: L) -> L {
        [a[0].max(b[0]), a[1].max(b[1]), a[2].max(b[2]), a[3].max(b[3])]
    }
    #[inline(always)]
    fn gt(a: L, b: L) -> Mask {
        [a[0] > b[0], a[1] > b[1], a[2] > b[2], a[3] > b[3]]
    }
    #[inline(always)]
    fn lt(a: L, b: L) -> Mask {
        [a[0] < b[0], a[1] < b[1], a[2] < b[2], a[3] < b[3]]
    }
    #[inline(always)]
    fn le(a: L, b: L) -> Mask {
        [a[0] <= b[0], a[1] <= b[1], a[2] <= b[2], a[3] <= b[3]]
    }
    /// `!(a <= b)` per lane (true where either is NaN).
    #[inline(always)]
    fn not_le(a: L, b: L) -> Mask {
        std::array::from_fn(|k| a[k].partial_cmp(&b[k]).is_none_or(|o| o.is_gt()))
    }
    #[inline(always)]
    fn no() -> Mask {
        [false; 4]
    }
    /// The first 4 entries of `x`.
    #[inline(always)]
    fn load(x: &[f64]) -> L {
        [x[0], x[1], x[2], x[3]]
    }
    /// `v` into the first 4 entries of `out`.
    #[inline(always)]
    fn store(v: L, out: &mut [f64]) {
        let (a, out) = (to_array(v), &mut out[..4]);
        // A loop, not `copy_from_slice` (called out of line in a build without LTO) nor a
        // destructuring assignment (four scalar stores instead of one).
        #[allow(clippy::manual_memcpy)]
        for k in 0..4 {
            out[k] = a[k];
        }
    }
    /// The 4x4 transposition: lane `k` of entry `i` becomes lane `i` of entry `k`.
    #[inline(always)]
    fn transpose4(r: [L; 4]) -> [L; 4] {
        std::array::from_fn(|i| std::array::from_fn(|k| r[k][i]))
    }
    #[inline(always)]
    fn or(a: Mask, b: Mask) -> Mask {
        [a[0] | b[0], a[1] | b[1], a[2] | b[2], a[3] | b[3]]
    }
    /// `a & !b`.
    #[inline(always)]
    fn and_not(a: Mask, b: Mask) -> Mask {
        [a[0] & !b[0], a[1] & !b[1], a[2] & !b[2], a[3] & !b[3]]
    }
    #[inline(always)]
    fn all(a: Mask) -> bool {
        a == [true; 4]
    }
    #[inline(always)]
    fn any(a: Mask) -> bool {
        a != [false; 4]
    }
    #[inline(always)]
    fn bits(a: Mask) -> [bool; 4] {
        a
    }
    /// `m ? a : b` per lane.
    #[inline(always)]
    fn select(m: Mask, a: L, b: L) -> L {
        std::array::from_fn(|k| if m[k] { a[k] } else { b[k] })
    }

    kernel!(#[inline(always)]);
}

/// The kernel on AVX2 registers (`__m256d`, one per lane value). Every function is a safe
/// `#[target_feature(enable = "avx2")]` function: callable only from AVX2 code or, after
/// checking the CPU, through one `unsafe` call ([`crate::lanes`]).
#[cfg(target_arch = "x86_64")]
pub mod avx2 {
    use super::{Lanes, Soa};
    use crate::state::{MANIFOLD_TOL, STATE_DIM};
    use std::arch::x86_64::*;

    /// A lane value.
    pub type L = __m256d;
    /// A lane mask (all bits set in a true lane, as AVX comparisons give).
    pub type Mask = __m256d;

    #[target_feature(enable = "avx2")]
    #[inline]
    fn splat(x: f64) -> L {
        _mm256_set1_pd(x)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn from_array(a: Lanes) -> L {
        bytemuck::cast(a)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn to_array(a: L) -> Lanes {
        bytemuck::cast(a)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn add(a: L, b: L) -> L {
        _mm256_add_pd(a, b)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn sub(a: L, b: L) -> L {
        _mm256_sub_pd(a, b)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn mul(a: L, b: L) -> L {
        _mm256_mul_pd(a, b)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn div(a: L, b: L) -> L {
        _mm256_div_pd(a, b)
    }
    /// `−a`: the sign bit flipped, as Rust's `-x` on `f64`.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn neg(a: L) -> L {
        _mm256_xor_pd(a, _mm256_set1_pd(-0.0))
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn sqrt(a: L) -> L {
        _mm256_sqrt_pd(a)
    }
    /// `|a|`: the sign bit cleared, as `f64::abs`.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn abs(a: L) -> L {
        _mm256_andnot_pd(_mm256_set1_pd(-0.0), a)
    }
    /// `max(a, b)`: `f64::max` on numbers; with a NaN it returns `a` (only the Newton–Schulz
    /// error uses it, and a NaN there makes the lane's result non-finite, recomputed by the
    /// scalar path).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn max(a: L, b: L) -> L {
        _mm256_max_pd(b, a)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn gt(a: L, b: L) -> Mask {
        _mm256_cmp_pd::<_CMP_GT_OQ>(a, b)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn lt(a: L, b: L) -> Mask {
        _mm256_cmp_pd::<_CMP_LT_OQ>(a, b)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn le(a: L, b: L) -> Mask {
        _mm256_cmp_pd::<_CMP_LE_OQ>(a, b)
    }
    /// `!(a <= b)` per lane (true where either is NaN).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn not_le(a: L, b: L) -> Mask {
        _mm256_cmp_pd::<_CMP_NLE_UQ>(a, b)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn no() -> Mask {
        _mm256_setzero_pd()
    }
    /// The first 4 entries of `x` (an unaligned load).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn load(x: &[f64]) -> L {
        let a: Lanes = x[..4].try_into().expect("4 entries");
        from_array(a)
    }
    /// `v` into the first 4 entries of `out` (an unaligned store).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn store(v: L, out: &mut [f64]) {
        let (a, out) = (to_array(v), &mut out[..4]);
        // A loop, not `copy_from_slice` (called out of line in a build without LTO) nor a
        // destructuring assignment (four scalar stores instead of one).
        #[allow(clippy::manual_memcpy)]
        for k in 0..4 {
            out[k] = a[k];
        }
    }
    /// The 4x4 transposition (lane `k` of entry `i` becomes lane `i` of entry `k`): two
    /// unpacks and a 128-bit permutation per entry, data movement only.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn transpose4([r0, r1, r2, r3]: [L; 4]) -> [L; 4] {
        let (lo01, hi01) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
        let (lo23, hi23) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
        [
            _mm256_permute2f128_pd::<0x20>(lo01, lo23),
            _mm256_permute2f128_pd::<0x20>(hi01, hi23),
            _mm256_permute2f128_pd::<0x31>(lo01, lo23),
            _mm256_permute2f128_pd::<0x31>(hi01, hi23),
        ]
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn or(a: Mask, b: Mask) -> Mask {
        _mm256_or_pd(a, b)
    }
    /// `a & !b`.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn and_not(a: Mask, b: Mask) -> Mask {
        _mm256_andnot_pd(b, a)
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn all(a: Mask) -> bool {
        _mm256_movemask_pd(a) == 0b1111
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn any(a: Mask) -> bool {
        _mm256_movemask_pd(a) != 0
    }
    #[target_feature(enable = "avx2")]
    #[inline]
    fn bits(a: Mask) -> [bool; 4] {
        let m = _mm256_movemask_pd(a);
        [m & 1 != 0, m & 2 != 0, m & 4 != 0, m & 8 != 0]
    }
    /// `m ? a : b` per lane.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn select(m: Mask, a: L, b: L) -> L {
        _mm256_blendv_pd(b, a, m)
    }

    kernel!(#[target_feature(enable = "avx2")] #[inline]);
}

#[cfg(test)]
mod tests {
    //! The lanes of one group stop their Newton–Schulz passes at different passes (each where
    //! it would stop alone): a group whose RK4 rotations are at errors on both sides of
    //! [`crate::math::NEWTON_SCHULZ_LAST`] (and one far) gives the scalar step's bits.
    use crate::dynamics::step_taut;
    use crate::dynamics::taut::rk4_taut;
    use crate::lanes::{pack_inputs, pack_params, step_rows, Kernel, LANES};
    use crate::math::{orthogonality_error, rot_x, NEWTON_SCHULZ_LAST};
    use crate::params::Params;
    use crate::state::{TautState, STATE_DIM};
    use nalgebra::Vector3;

    #[test]
    fn lanes_stopping_at_different_passes_equal_the_scalar_step() {
        let p = Params::paper();
        let dt = 0.02;
        // Spins giving RK4 rotation errors from below 1e-8 to far (checked below).
        let spins = [0.0, 10.0, 60.0, 400.0];
        let mut s = [TautState::paper_initial(); LANES];
        for (x, w) in s.iter_mut().zip(spins) {
            x.rot = rot_x(0.3);
            x.big_omega = Vector3::new(w, 0.2 * w, -0.1 * w);
        }
        let u = [(5.0, Vector3::new(1e-3, 0.0, -2e-3)); LANES];
        let errs: Vec<f64> = s.iter().map(|x| orthogonality_error(&rk4_taut(&p.cast::<f64>(), x, u[0].0, &u[0].1, dt).rot)).collect();
        // One pass, then two at ~1e-6 and three or four at ~0.04, then the SVD.
        assert!(errs[0] <= NEWTON_SCHULZ_LAST, "{errs:?}");
        assert!(errs[1..3].iter().all(|&e| e > NEWTON_SCHULZ_LAST && e <= 0.1), "{errs:?}");
        assert!(errs[3] > 0.1, "{errs:?}");
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let (f, m) = pack_inputs(&u);
        let p4 = pack_params([&p; LANES]);
        for kernel in [Kernel::Auto, Kernel::Portable] {
            let mut y = vec![0.0; rows.len()];
            assert_eq!(step_rows(kernel, &p4, &rows, f, &m, dt, &mut y), [false, false, false, true]);
            for k in 0..3 {
                let one = step_taut(&p, &s[k], u[k].0, &u[k].1, dt).to_array();
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&y[k * STATE_DIM..(k + 1) * STATE_DIM]), bits(&one), "lane {k}");
            }
        }
    }

    /// A NaN or an infinity at any of the 24 entries of any row of a group makes the kernel
    /// hand all four systems to the scalar path (which reports the entry) and leaves the
    /// output untouched; a lane whose derivative overflows (a huge body rate) is flagged
    /// alone, the others keeping the scalar bits. Both builds.
    #[test]
    fn non_finite_rows_and_results_are_flagged_in_every_entry_and_lane() {
        use crate::dynamics::taut_derivative;
        use crate::lanes::derivative_rows;
        let p = Params::paper();
        let mut s = [TautState::paper_initial(); LANES];
        for (k, x) in s.iter_mut().enumerate() {
            x.rot = rot_x(0.2 * k as f64);
            x.big_omega = Vector3::new(0.3, -0.1 * k as f64, 0.2);
        }
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let u = [(5.7, Vector3::new(1e-3, 0.0, -2e-3)); LANES];
        let (f, m) = pack_inputs(&u);
        let p4 = pack_params([&p; LANES]);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for kernel in [Kernel::Auto, Kernel::Portable] {
            let mut out = vec![0.0; rows.len()];
            assert_eq!(step_rows(kernel, &p4, &rows, f, &m, 1e-3, &mut out), [false; LANES]);
            assert_eq!(derivative_rows(kernel, &p4, &rows, f, &m, &mut out), [false; LANES]);
            for k in 0..LANES {
                for j in 0..STATE_DIM {
                    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                        let mut x = rows.clone();
                        x[k * STATE_DIM + j] = bad;
                        let mut out = vec![7.0; rows.len()];
                        assert_eq!(step_rows(kernel, &p4, &x, f, &m, 1e-3, &mut out), [true; LANES], "row {k}, entry {j}, {bad}");
                        assert_eq!(derivative_rows(kernel, &p4, &x, f, &m, &mut out), [true; LANES], "row {k}, entry {j}, {bad}");
                        assert!(out.iter().all(|&v| v == 7.0), "row {k}, entry {j}: output written");
                    }
                }
            }
            let mut big = s;
            big[2].big_omega = Vector3::new(0.0, 1e200, 1e200);
            let x: Vec<f64> = big.iter().flat_map(|x| x.to_array()).collect();
            let mut out = vec![0.0; rows.len()];
            assert_eq!(derivative_rows(kernel, &p4, &x, f, &m, &mut out), [false, false, true, false]);
            for k in 0..LANES {
                let one = taut_derivative(&p, &big[k], u[k].0, &u[k].1).0.to_array();
                assert_eq!(one.iter().all(|v| v.is_finite()), k != 2, "lane {k}");
                if k != 2 {
                    assert_eq!(bits(&out[k * STATE_DIM..(k + 1) * STATE_DIM]), bits(&one), "lane {k}");
                }
            }
            assert_eq!(step_rows(kernel, &p4, &x, f, &m, 1e-3, &mut out), [false, false, true, false]);
        }
    }

    /// Each lane takes the inertia product its scalar step takes (`Params::inertia_diagonal`):
    /// groups of diagonal inertias only, full ones only and both, on states with zero body
    /// rates of either sign (where the two products can differ in the sign of a zero), give
    /// the scalar step's bits in every lane and both builds.
    #[test]
    fn lanes_take_the_scalar_inertia_product() {
        let diag = Params::paper();
        let mut j = diag.inertia;
        (j[(0, 1)], j[(1, 0)]) = (1e-4, 1e-4);
        let full = Params::new(diag.quad_mass, diag.load_mass, j, diag.cable_length, diag.offset, diag.gravity).unwrap();
        assert!(diag.inertia_diagonal && !full.inertia_diagonal);
        let mut s = [TautState::paper_initial(); LANES];
        let rates =
            [Vector3::new(-0.0, 0.0, 0.7), Vector3::new(0.0, -0.0, -0.0), Vector3::new(-0.0, 1.5, 0.0), Vector3::new(0.3, -0.0, -0.2)];
        for (x, w) in s.iter_mut().zip(rates) {
            x.big_omega = w;
        }
        let rows: Vec<f64> = s.iter().flat_map(|x| x.to_array()).collect();
        let u = [(5.7, Vector3::new(0.0, -0.0, 1e-3)); LANES];
        let (f, m) = pack_inputs(&u);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for group in [[&diag; LANES], [&full; LANES], [&diag, &full, &full, &diag], [&full, &diag, &diag, &diag]] {
            let p4 = pack_params(group);
            for kernel in [Kernel::Auto, Kernel::Portable] {
                let mut y = vec![0.0; rows.len()];
                assert_eq!(step_rows(kernel, &p4, &rows, f, &m, 0.01, &mut y), [false; LANES]);
                for k in 0..LANES {
                    let one = step_taut(group[k], &s[k], u[k].0, &u[k].1, 0.01).to_array();
                    assert_eq!(bits(&y[k * STATE_DIM..(k + 1) * STATE_DIM]), bits(&one), "lane {k}");
                }
            }
        }
    }
}
