//! Why a flat reference is not finite: the error of the controllers' refusal
//! ([`super::geometric::GeometricController`]) names the cause(s) that apply at that time,
//! with their numbers, instead of every possible one. Cold code: run once, when a reference
//! has already been refused, so it re-evaluates what it needs.

use crate::error::{fmt_real, fmt_vec, Error};
use crate::flatness::{flat_reference, flat_reference_with_offset, FlatReference, DERIVATIVE_LIMIT, FALLBACK_TOL};
use crate::params::Params;
use crate::trajectory::Trajectory;
use nalgebra::Vector3;

/// Below this fraction of its scale a vector the flat map normalises is called zero, and a
/// heading within this sine of the thrust direction parallel to it: at `√ε` of the scale the
/// direction of `v/‖v‖` (and of `b1d − b3 (b3·b1d)`) is set by rounding (each entry carries
/// errors of a few ε of the scale, so the direction's error is ε/(that fraction) ≳ √ε), and
/// the derivatives, which divide by its powers, leave the f64 range.
pub const DEGENERATE: f64 = 1.5e-8;

fn vec(v: &Vector3<f64>) -> String {
    fmt_vec(v.as_slice())
}

/// The field prefix of a refusal's error: `the flat reference at t = {t}`.
pub(crate) const REFUSED_AT: &str = "the flat reference at t = ";
/// What a refusal's error says was expected of the reference.
pub(crate) const DEFINED: &str = "defined";

/// Whether `e` is a controller's refusal of its flat reference ([`refused_reference`], or the
/// hot path's marker of one): an error of the time alone, not of the state.
pub fn is_refusal(e: &Error) -> bool {
    matches!(e, Error::Invalid { field, expected, .. } if expected == DEFINED && field.starts_with(REFUSED_AT))
}

/// `‖v‖` without the underflow or overflow of the sum of squares (`[1e-300, 0, 0]` has norm
/// 1e-300, not 0): what the messages print. The tests of a cause use `norm()`, as the map
/// does: its underflow to 0 is one way the map meets free fall.
fn norm(v: &Vector3<f64>) -> f64 {
    let m = v.amax();
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    m * (v / m).norm()
}

/// The error of the flat reference `fr` refused at `t` (not finite), for the controller whose
/// model is `model` (its offset is the map's: zero for C_Z) on `traj`: each cause that
/// applies — the trajectory's derivatives or heading not finite, a derivative too large for
/// the map's norms, free fall (the load's
/// ẍ_L^d + g e3 or the thrust vector F ≈ 0), the heading b1d parallel to the thrust
/// direction, the flat map with the offset not converging — with its numbers.
#[cold]
#[inline(never)]
pub fn refused_reference(model: &Params, traj: &dyn Trajectory, t: f64, fr: &FlatReference) -> Error {
    let field = format!("{REFUSED_AT}{t}");
    let causes = causes(model, traj, t, fr);
    Error::invalid(field, format!("none: {}", causes.join("; ")), DEFINED)
}

fn causes(model: &Params, traj: &dyn Trajectory, t: f64, fr: &FlatReference) -> Vec<String> {
    let (d, b1d) = (traj.derivatives(t), traj.yaw_direction(t));
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    let mut out: Vec<String> = d
        .iter()
        .enumerate()
        .filter(|(_, v)| !finite(v))
        .map(|(k, v)| format!("the trajectory's derivative x_L^({k}) = {} is not finite", vec(v)))
        .collect();
    if !finite(&b1d) || b1d == Vector3::zeros() {
        out.push(format!("the heading b1d = {} is not a finite nonzero vector", vec(&b1d)));
    }
    if !out.is_empty() {
        return out;
    }
    // Finite but so large that the map's norms overflow (|x| > ~1e154 squares to inf).
    out.extend(d.iter().enumerate().filter(|(_, v)| !v.norm().is_finite()).map(|(k, v)| {
        format!(
            "the trajectory's derivative x_L^({k}) = {} is too large for the map (its norm {} overflows when squared)",
            vec(v),
            fmt_real(norm(v))
        )
    }));
    if !out.is_empty() {
        return out;
    }
    // Beyond the map's limit: refused for that alone (the causes below would read garbage).
    if let Some(big) = too_large(&d) {
        return vec![big];
    }
    let g = model.gravity;
    let a = d[2] + Vector3::new(0.0, 0.0, g);
    if a.norm() <= DEGENERATE * g {
        return vec![format!(
            "free fall: the load's ẍ_L^d + g e3 = {} m/s² (norm {}), so the cable direction q_d = −(ẍ_L^d + g e3)/‖ẍ_L^d + g e3‖ is undefined",
            vec(&a),
            fmt_real(norm(&a))
        )];
    }
    // The zero-offset map's thrust vector F = m_Q (ẍ_L − L q̈_d + g e3) + m_L (ẍ_L + g e3)
    // (the load side, q̈_d, does not depend on the heading).
    let z = flat_reference(model, &d, &b1d, true);
    let f = (d[2] - z.q_d_ddot * model.cable_length + Vector3::new(0.0, 0.0, g)) * model.quad_mass + a * model.load_mass;
    let scale = model.total_mass() * g;
    if finite(&f) && f.norm() <= DEGENERATE * scale {
        out.push(format!("free fall (thrust ≈ 0): the thrust vector F = {} N (norm {}) vanishes", vec(&f), fmt_real(norm(&f))));
    } else if finite(&f) {
        let (b3, h) = (f / norm(&f), b1d / norm(&b1d));
        let sin = b3.cross(&h).norm();
        if sin <= DEGENERATE {
            out.push(format!(
                "the heading b1d = {} is parallel to the thrust direction b3 = {} (sine of the angle {}), so the desired frame (b1 along b1d − b3 (b3·b1d)) is undefined",
                vec(&b1d),
                vec(&b3),
                fmt_real(sin)
            ));
        }
    }
    // The paper's map with the offset refuses an iterate that has not converged (its thrust NaN).
    if out.is_empty() && model.offset != Vector3::zeros() && z.is_finite() {
        let (pm, info) = flat_reference_with_offset(model, &d, &b1d, &model.offset);
        if pm.is_finite() {
            return out_or_unknown(out, &a, &f, &b1d, fr);
        }
        let last = if info.passes > 0 { info.change[info.passes - 1] } else { f64::NAN };
        out.push(format!(
            "the flat map with the offset r = {} m did not converge (the fixed-point iteration still changed R_d by {} after {} passes, \
             more than {FALLBACK_TOL:e}; |ẍ_L^d| = {} m/s², |x_L^d⁽⁴⁾| = {} m/s⁴): the reference is too fast for the offset, \
             slow it down or use the zero-offset controller",
            vec(&model.offset),
            fmt_real(last),
            info.passes,
            fmt_real(d[2].norm()),
            fmt_real(d[4].norm())
        ));
    }
    out_or_unknown(out, &a, &f, &b1d, fr)
}

/// The cause "a derivative too large for the map's products", naming the largest one, when
/// one is above [`DERIVATIVE_LIMIT`].
fn too_large(d: &[Vector3<f64>; 7]) -> Option<String> {
    let (k, v) = d.iter().enumerate().max_by(|a, b| a.1.amax().total_cmp(&b.1.amax()))?;
    (v.amax() > DERIVATIVE_LIMIT).then(|| {
        format!(
            "the trajectory's derivative x_L^({k}) = {} (norm {}) is too large for the map: its products with the other \
             derivatives overflow the f64 range or give absurd values (an entry beyond {DERIVATIVE_LIMIT:e} in SI units is refused); a \
             physical reference is many orders of magnitude smaller",
            vec(v),
            fmt_real(norm(v))
        )
    })
}

/// `out`, or where it names no cause, the numbers of a refusal none of them explains (a map
/// that overflowed, say).
fn out_or_unknown(mut out: Vec<String>, a: &Vector3<f64>, f: &Vector3<f64>, b1d: &Vector3<f64>, fr: &FlatReference) -> Vec<String> {
    if out.is_empty() {
        out.push(format!(
            "no known cause applies (finite trajectory derivatives, ẍ_L^d + g e3 = {}, F = {} N, heading b1d = {}); \
             the map gave R_d = {}, Ω_d = {}, thrust {}",
            vec(a),
            vec(f),
            vec(b1d),
            fmt_vec(fr.rot_d.as_slice()),
            vec(&fr.omega_d),
            fmt_real(fr.thrust_d)
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Circle;

    /// A trajectory with the same derivatives and heading at every time.
    struct Fixed {
        d: [Vector3<f64>; 7],
        b1d: Vector3<f64>,
    }

    impl Trajectory for Fixed {
        fn derivatives(&self, _t: f64) -> [Vector3<f64>; 7] {
            self.d
        }
        fn yaw_direction(&self, _t: f64) -> Vector3<f64> {
            self.b1d
        }
    }

    /// Hovering with the load acceleration `a` (m/s², world) and heading `b1d`.
    fn fixed(a: Vector3<f64>, b1d: Vector3<f64>) -> Fixed {
        let mut d = [Vector3::zeros(); 7];
        d[2] = a;
        Fixed { d, b1d }
    }

    const CAUSES: [&str; 6] =
        ["is not finite", "free fall: the load", "free fall (thrust", "is parallel to the thrust", "did not converge", "is too large"];

    /// The message for `traj` at t = 0.25 names exactly the cause `want` (an entry of `CAUSES`).
    fn says_only(p: &Params, traj: &dyn Trajectory, want: &str) -> String {
        let e = refused_reference(p, traj, 0.25, &FlatReference::nan()).to_string();
        assert!(e.starts_with("the flat reference at t = 0.25 must be defined, got none: "), "{e}");
        for c in CAUSES {
            assert_eq!(e.contains(c), c == want, "{c:?} in {e}");
        }
        e
    }

    #[test]
    fn each_cause_is_named_alone_with_its_numbers() {
        let p = Params::paper();
        let g = p.gravity;
        // A non-finite derivative (order 3): named with its order and value.
        let mut t = fixed(Vector3::zeros(), Vector3::x());
        t.d[3] = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(says_only(&p, &t, CAUSES[0]).contains("x_L^(3) = [NaN, 0, 0]"));
        // The load in free fall: ẍ_L^d = −g e3.
        let e = says_only(&p, &fixed(Vector3::new(0.0, 0.0, -g), Vector3::x()), CAUSES[1]);
        assert!(e.contains("ẍ_L^d + g e3 = [0, 0, 0]"), "{e}");
        // A huge but finite acceleration, whose norm overflows in the map.
        let e = says_only(&p, &fixed(Vector3::new(1e300, 1e300, 0.0), Vector3::x()), CAUSES[5]);
        assert!(e.contains("x_L^(2) = [1e300, 1e300, 0] is too large") && e.contains("its norm 1.4142135623730952e300"), "{e}");
        // A tiny ẍ_L^d + g e3, whose sum of squares underflows (the map's norm 0): the
        // message prints its true norm.
        for tiny in [1e-300, 3e-170, 5e-324] {
            let e = says_only(&p, &fixed(Vector3::new(tiny, 0.0, -g), Vector3::x()), CAUSES[1]);
            assert!(e.contains(&format!("(norm {})", fmt_real(tiny))), "{e}");
        }
        // Thrust along e1 = b1d: ẍ_L^d + g e3 = 5 e1 (the cable swings out along e1, F ∥ e1).
        let e = says_only(&p, &fixed(Vector3::new(5.0, 0.0, -g), Vector3::x()), CAUSES[3]);
        assert!(e.contains("b1d = [1, 0, 0]") && e.contains("b3 = [1, 0, 0]"), "{e}");
        // The same with the heading off by a few degrees: not parallel, nothing else applies.
        let e = refused_reference(&p, &fixed(Vector3::new(5.0, 0.0, -g), Vector3::new(1.0, 0.1, 0.0)), 0.25, &FlatReference::nan());
        assert!(e.to_string().contains("no known cause"), "{e}");
        // F = m_Q (ẍ_L − L q̈_d + g e3) + m_L (ẍ_L + g e3) = 0 with the load not in free fall:
        // ẍ_L + g e3 = n b, b turning at w about e2 with w² = (m_Q + m_L) n / (m_Q L), so that
        // −L q̈_d = −L w² b cancels the rest.
        let n = 2.0;
        let w2 = p.total_mass() * n / (p.quad_mass * p.cable_length);
        let mut t = fixed(Vector3::new(n, 0.0, -g), Vector3::y());
        (t.d[3], t.d[4]) = (Vector3::new(0.0, 0.0, n * w2.sqrt()), Vector3::new(-n * w2, 0.0, 0.0));
        let e = says_only(&p, &t, CAUSES[2]);
        assert!(e.contains("the thrust vector F = ["), "{e}");
        // A 3 m circle at 0.8 Hz is too fast for the paper's offset at t = 0: the map does not
        // converge; the zero-offset model's map does (no offset: no convergence to fail).
        let fast = Circle::new(3.0, 0.8);
        let e = refused_reference(&p, &fast, 0.0, &crate::flatness::flat_reference_at(&p, &fast, 0.0, false)).to_string();
        assert!(e.contains("did not converge") && e.contains("r = [0.05, 0.05, -0.05] m"), "{e}");
        assert!(!crate::flatness::flat_reference_at(&p, &fast, 0.0, false).is_finite());
        let z = p.with_offset(Vector3::zeros()).unwrap();
        let e = refused_reference(&z, &fast, 0.0, &FlatReference::nan()).to_string();
        assert!(e.contains("no known cause"), "{e}");
    }

    /// Derivatives each of whose norms squares finely but whose products in the map overflow
    /// (hostile trial helper-74: "no known cause", "did not converge ... by NaN") are named
    /// as too large, the largest one with its norm; and a finite reference that overflows
    /// the controller's wrench says so, not "free fall".
    #[test]
    fn derivatives_whose_products_overflow_are_named_too_large() {
        use crate::control::geometric::GeometricController;
        use crate::control::{Controller, Gains};
        use std::sync::Arc;
        let p = Params::paper();
        let mut named = 0;
        for (k, v) in [(3, 1e100), (5, 1e100), (3, 1e120), (5, 1e150)] {
            let mut t = fixed(Vector3::zeros(), Vector3::x());
            t.d[k] = Vector3::new(v, 0.0, 0.0);
            let fr = crate::flatness::flat_reference_at(&p, &t, 0.25, false);
            if fr.is_finite() {
                continue; // (this map survives it: nothing to explain)
            }
            let e = says_only(&p, &t, CAUSES[5]);
            assert!(e.contains(&format!("x_L^({k}) = [{}, 0, 0] (norm {})", fmt_real(v), fmt_real(v))) && e.contains("products"), "{e}");
            named += 1;
        }
        assert!(named >= 3, "only {named} of the cases were refused by the map");
        // Below the limit nothing is blamed on the size: a refusal there has another cause.
        assert!(too_large(&[Vector3::new(1e37, 0.0, 0.0); 7]).is_none());
        assert!(too_large(&[Vector3::new(1e39, 0.0, 0.0); 7]).is_some());
        // Sideways entries beyond the limit, in every order (position included) and for both
        // controllers: refused naming the derivative (hostile trial helper-75: C_O gave a
        // thrust of 1e77 N for a jerk of 1e40 m/s³, C_Z moments of 1e296 N m).
        for k in 0..7 {
            for v in [1e40, 1e150, -1e300] {
                let mut t = fixed(Vector3::zeros(), Vector3::x());
                t.d[k] = Vector3::new(v, 0.0, 0.0);
                let traj: Arc<dyn Trajectory> = Arc::new(t);
                for mut c in [
                    GeometricController::paper(p, traj.clone(), Gains::default()).unwrap(),
                    GeometricController::zero_offset(p, traj.clone(), Gains::default()).unwrap(),
                ] {
                    let e = c.compute(0.0, &crate::state::TautState::paper_initial(), None).unwrap_err().to_string();
                    assert!(e.contains(&format!("x_L^({k}) = [{}, 0, 0]", fmt_real(v))) && e.contains("too large"), "{e}");
                }
            }
        }
    }

    /// The refusal of a controller (`reference_state`, and `compute` through its law) is this
    /// message: the controllers call [`refused_reference`].
    #[test]
    fn the_controllers_refuse_with_the_cause() {
        use crate::control::geometric::GeometricController;
        use crate::control::{Controller, Gains};
        use std::sync::Arc;
        let p = Params::paper();
        let traj: Arc<dyn Trajectory> = Arc::new(fixed(Vector3::new(5.0, 0.0, -p.gravity), Vector3::x()));
        for mut c in [
            GeometricController::paper(p, traj.clone(), Gains::default()).unwrap(),
            GeometricController::zero_offset(p, traj.clone(), Gains::default()).unwrap(),
        ] {
            let e = c.reference_state(0.5).unwrap_err().to_string();
            assert!(e.contains("is parallel to the thrust direction"), "{e}");
            let e = c.compute(0.5, &crate::state::TautState::paper_initial(), None).unwrap_err().to_string();
            assert!(
                e.starts_with("the flat reference at t = 0.5 must be defined, got none: ")
                    && e.contains("is parallel to the thrust direction"),
                "{e}"
            );
        }
    }
}
