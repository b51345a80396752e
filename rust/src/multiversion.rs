//! Function multiversioning of the scalar hot paths (the closed-loop step: RK4 + projection
//! of [`crate::dynamics::step_taut`], C_O's `compute` and the flat map, whose AVX2 build has
//! its cheap steps and load side written with AVX2 intrinsics: [`run_either`]).
//!
//! The crate is built for baseline x86-64 (wheels run on any x86-64 CPU), i.e. SSE2, whose
//! two-operand instructions overwrite a source: callgrind's per-instruction count of the step
//! shows about a third of its instructions to be register copies and stack spills. [`run`]
//! compiles its closure twice, portable and inside a `#[target_feature(enable = "avx2")]`
//! function (three-operand VEX instructions), and picks one at run time by
//! `is_x86_feature_detected!` (which caches its answer). Both are the same IEEE operations in
//! the same order: `fma` is never enabled and Rust does not contract `a * b + c`, so the two
//! give the same bits (as the lane kernel's two builds do, [`crate::lanes`]); the tests
//! compare the dispatched calls with undispatched evaluations of the same code.

/// True when the AVX2 build may run on this CPU.
#[inline(always)]
fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `f()`, compiled for AVX2 when the CPU has it, else the portable build. `f` should be an
/// `#[inline(always)]` closure whose callees inline into it: a call that is not inlined runs
/// its portable build (correct, just not faster).
#[inline(always)]
pub(crate) fn run<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if avx2() {
        // SAFETY: `on_avx2` needs only AVX2, which `avx2` has just checked the CPU has.
        #[allow(unsafe_code)]
        return unsafe { on_avx2(f) };
    }
    f()
}

/// `avx2(args)` when the CPU has AVX2, else `portable(args)`: for a call whose AVX2 build
/// is written apart (with AVX2 intrinsics: [`crate::flatness`]'s cheap steps), where [`run`]
/// compiles one closure both ways. `avx2` must be a safe `#[target_feature(enable =
/// "avx2")]` function (coerced to an `unsafe fn` pointer; it needs nothing but AVX2) giving
/// the same results as `portable`.
#[inline(always)]
pub(crate) fn run_either<A, R>(args: A, portable: impl FnOnce(A) -> R, #[cfg(target_arch = "x86_64")] avx2_build: unsafe fn(A) -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if avx2() {
        // SAFETY: `avx2_build` is a safe function that needs only AVX2, which `avx2` has
        // just checked the CPU has.
        #[allow(unsafe_code)]
        return unsafe { avx2_build(args) };
    }
    portable(args)
}

/// `f()` inside an AVX2 function: the closure and what inlines into it are compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn on_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    //! The dispatched step (the AVX2 build on a CPU with AVX2) gives the bits of the same code
    //! called here undispatched (the portable build); C_O's dispatched `compute` against its
    //! portable `compute_output` is `control::geometric`'s
    //! `compute_gives_the_bits_and_memory_of_compute_output`.
    use crate::dynamics::taut::{rk4_taut, step_taut, step_taut_with_tension, tension};
    use crate::math::{rot_x, rot_z};
    use crate::{Params, TautState};
    use nalgebra::Vector3;

    #[test]
    fn the_dispatched_step_has_the_portable_bits() {
        let p = Params::paper();
        let pc = p.cast::<f64>();
        let mut s = TautState::paper_initial();
        for i in 0..500 {
            let a = i as f64 * 0.137;
            s.rot = rot_z(a) * rot_x(0.9 - 0.3 * a);
            s.q = Vector3::new(a.sin(), -0.3, -1.0).normalize();
            s.omega = s.q.cross(&Vector3::new(0.2 * a, 1.0, -0.5));
            s.big_omega = Vector3::new(a.cos(), -0.2 * a, 0.7);
            s.v_l = Vector3::new(0.1 * a, -a.sin(), 0.5);
            let (f, m) = (5.0 + a.sin(), Vector3::new(1e-3 * a, -2e-3, 1e-3 * a.cos()));
            let portable = rk4_taut(&pc, &s, f, &m, 1e-3).project();
            let bits = |x: &TautState| x.to_array().map(f64::to_bits);
            assert_eq!(bits(&step_taut(&p, &s, f, &m, 1e-3)), bits(&portable), "sample {i}");
            let (y, t) = step_taut_with_tension(&p, &s, f, &m, 1e-3);
            assert_eq!((bits(&y), t.to_bits()), (bits(&portable), tension(&p, &s, f, &m).to_bits()), "sample {i}");
        }
    }
}
