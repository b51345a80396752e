//! A periodic load trajectory given by its Fourier series, with exact derivatives: the
//! general periodic reference (for example a sampled periodic path, see
//! `offsetquad.sampled_trajectory`), usable by every controller including the exact variant.

use crate::error::{check_finite, check_positive, Error, Result};
use crate::trajectory::Trajectory;
use nalgebra::Vector3;
use std::f64::consts::TAU;

/// `x_L^d(t) = mean + Σ_{k=1..K} (a_k cos kωt + b_k sin kωt)`, `ω = 2π/period`
/// (world frame, m; `period` in s).
#[derive(Debug, Clone, PartialEq)]
pub struct Fourier {
    period: f64,
    mean: Vector3<f64>,
    cos: Vec<Vector3<f64>>,
    sin: Vec<Vector3<f64>>,
}

impl Fourier {
    /// Builds the series; `cos[k-1]`, `sin[k-1]` are the coefficients of harmonic k.
    pub fn new(period: f64, mean: Vector3<f64>, cos: Vec<Vector3<f64>>, sin: Vec<Vector3<f64>>) -> Result<Self> {
        check_positive("period", period)?;
        check_finite("mean", mean.as_slice())?;
        if cos.len() != sin.len() {
            return Err(Error::invalid("sin", format!("{} harmonics", sin.len()), format!("as many as cos ({})", cos.len())));
        }
        if cos.len() > 4096 {
            return Err(Error::invalid("cos", format!("{} harmonics", cos.len()), "at most 4096"));
        }
        for (name, vs) in [("cos", &cos), ("sin", &sin)] {
            for (k, v) in vs.iter().enumerate() {
                check_finite(&format!("{name}[{k}]"), v.as_slice())?;
            }
        }
        Ok(Fourier { period, mean, cos, sin })
    }

    /// Number of harmonics.
    pub fn harmonics(&self) -> usize {
        self.cos.len()
    }
}

impl Trajectory for Fourier {
    fn derivatives(&self, t: f64) -> [Vector3<f64>; 7] {
        let w = TAU / self.period;
        let mut d = [Vector3::zeros(); 7];
        d[0] = self.mean;
        // e^{i k w t} by recurrence: one sin/cos, then complex products (no allocation).
        let (s1, c1) = (w * t).sin_cos();
        let (mut s, mut c) = (0.0, 1.0);
        for (k, (a, b)) in self.cos.iter().zip(&self.sin).enumerate() {
            let (sn, cn) = (s * c1 + c * s1, c * c1 - s * s1);
            s = sn;
            c = cn;
            let kw = (k + 1) as f64 * w;
            // d^n/dt^n of a cos + b sin cycles through (a c + b s), kw (b c − a s), −kw² (a c + b s), ...
            let even = a * c + b * s;
            let odd = b * c - a * s;
            let mut scale = 1.0;
            for (n, dn) in d.iter_mut().enumerate() {
                let term = match n % 4 {
                    0 => even,
                    1 => odd,
                    2 => -even,
                    _ => -odd,
                };
                *dn += term * scale;
                scale *= kw;
            }
        }
        d
    }

    fn period(&self) -> Option<f64> {
        Some(self.period)
    }
}

#[cfg(test)]
mod tests {
    //! The series reproduces the circle of eq. 41 and its derivatives exactly.
    use super::*;
    use crate::trajectory::Circle;

    #[test]
    fn a_one_harmonic_series_is_the_circle_of_eq_41() {
        let f = 0.3;
        let circle = Circle::new(3.0, f);
        let fourier =
            Fourier::new(1.0 / f, Vector3::new(3.0, 0.0, 0.0), vec![Vector3::new(-3.0, 0.0, 0.0)], vec![Vector3::new(0.0, 3.0, 0.0)])
                .unwrap();
        for &t in &[0.0, 0.4, 2.7, 11.1] {
            let (a, b) = (circle.derivatives(t), fourier.derivatives(t));
            for k in 0..7 {
                assert!((a[k] - b[k]).norm() < 1e-12 * a[k].norm().max(1.0), "order {k} at t = {t}: {} vs {}", a[k], b[k]);
            }
        }
        assert_eq!(fourier.period(), Some(1.0 / f));
        assert!(Fourier::new(-1.0, Vector3::zeros(), vec![], vec![]).is_err());
    }
}
