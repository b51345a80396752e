//! Physical parameters of the quadrotor–cable–load system (Table I/II of the paper).

use crate::error::{check_finite, check_positive, fmt_vec, Error, Result};
use nalgebra::{Matrix3, SimdRealField, Vector3};

/// Physical parameters, validated on construction. SI units throughout.
///
/// | field | meaning | unit / frame |
/// |---|---|---|
/// | `quad_mass` | quadrotor mass `m_Q` | kg |
/// | `load_mass` | load mass `m_L` | kg |
/// | `inertia` | quadrotor inertia `J` about its CoM (symmetric positive definite) | kg m², body |
/// | `inertia_inv` | `J⁻¹`, kept so that the step never inverts | 1/(kg m²), body |
/// | `cable_length` | cable length `L` | m |
/// | `offset` | `r`, from the quadrotor CoM to the suspension point `S` | m, body |
/// | `gravity` | `g`; gravity is `−g e3` | m/s² |
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Quadrotor mass `m_Q`, kg.
    pub quad_mass: f64,
    /// Load mass `m_L`, kg.
    pub load_mass: f64,
    /// Quadrotor inertia `J`, kg m², body frame.
    pub inertia: Matrix3<f64>,
    /// `J⁻¹`, body frame.
    pub inertia_inv: Matrix3<f64>,
    /// Cable length `L`, m.
    pub cable_length: f64,
    /// Offset `r` from the quadrotor CoM to the suspension point, m, body frame.
    pub offset: Vector3<f64>,
    /// Gravitational acceleration `g`, m/s² (gravity is `−g e3`).
    pub gravity: f64,
}

/// The parameter names, in order: the keywords of the Python `Params` and the keys of its
/// `to_dict` / `from_dict` (`inertia` as 3 principal moments or a 3x3 matrix).
pub const KEYS: [&str; 6] = ["quad_mass", "load_mass", "inertia", "cable_length", "offset", "gravity"];

/// The smallest principal moment of inertia accepted, kg m² (1e-3 [`TINY`]).
const MIN_INERTIA: f64 = 1e-12;

/// Upper bound on any mass, length, gravity, offset or inertia entry; beyond it a value
/// is a unit slip.
pub const ABSURD: f64 = 1e9;

/// Lower bound on masses, the cable length and gravity (and, in kg m², on the smallest
/// principal moment of inertia times 1e-3); below it `1/m` and `J⁻¹` lose all meaning
/// (a subnormal mass makes `1/m` infinite).
pub const TINY: f64 = 1e-9;

/// Largest accepted condition number of the inertia (largest / smallest principal
/// moment); a nearly singular `J` makes `J⁻¹` and the angular acceleration meaningless.
pub const MAX_INERTIA_CONDITION: f64 = 1e12;

/// The fields of [`Params`] in the scalar `T` of the generic dynamics and control (see
/// [`crate::math::Real`]), built by [`Params::cast`]; same names, units and frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamsOf<T> {
    /// Quadrotor mass `m_Q`, kg.
    pub quad_mass: T,
    /// Load mass `m_L`, kg.
    pub load_mass: T,
    /// Quadrotor inertia `J`, kg m², body frame.
    pub inertia: Matrix3<T>,
    /// `J⁻¹`, body frame.
    pub inertia_inv: Matrix3<T>,
    /// Cable length `L`, m.
    pub cable_length: T,
    /// Offset `r` from the quadrotor CoM to the suspension point, m, body frame.
    pub offset: Vector3<T>,
    /// Gravitational acceleration `g`, m/s².
    pub gravity: T,
}

impl Params {
    /// The parameters in the scalar `T` (the identity for `f64`; constants for dual numbers).
    #[inline(always)]
    pub fn cast<T: SimdRealField + Copy>(&self) -> ParamsOf<T> {
        use crate::math::{c, lift3, lift33};
        ParamsOf {
            quad_mass: c(self.quad_mass),
            load_mass: c(self.load_mass),
            inertia: lift33(&self.inertia),
            inertia_inv: lift33(&self.inertia_inv),
            cable_length: c(self.cable_length),
            offset: lift3(&self.offset),
            gravity: c(self.gravity),
        }
    }
    /// Validates and builds parameters.
    ///
    /// Masses, cable length and gravity must be finite and in `[1e-9, 1e9]` (SI units);
    /// `inertia` finite, symmetric (to 1e-12 relative), positive definite with principal
    /// moments `>= 1e-12 kg m²`, condition number `<= 1e12` and entries `<= 1e9`;
    /// `offset` finite with entries `<= 1e9 m` (zero is the plain slung-load model).
    /// Values outside these ranges are refused as unit slips; errors name the field.
    pub fn new(
        quad_mass: f64,
        load_mass: f64,
        inertia: Matrix3<f64>,
        cable_length: f64,
        offset: Vector3<f64>,
        gravity: f64,
    ) -> Result<Self> {
        for (name, x) in [("quad_mass", quad_mass), ("load_mass", load_mass), ("cable_length", cable_length), ("gravity", gravity)] {
            check_positive(name, x)?;
            if x > ABSURD {
                return Err(Error::invalid(name, x, format!("<= {ABSURD:e} (SI units)")));
            }
            if x < TINY {
                return Err(Error::invalid(name, x, format!(">= {TINY:e} (SI units)")));
            }
        }
        check_finite("inertia", inertia.as_slice())?;
        check_finite("offset", offset.as_slice())?;
        if offset.amax() > ABSURD {
            return Err(Error::invalid("offset", fmt_vec(offset.as_slice()), format!("entries <= {ABSURD:e} m")));
        }
        let scale = inertia.amax();
        if (inertia - inertia.transpose()).amax() > 1e-12 * scale {
            return Err(Error::invalid("inertia", fmt_vec(inertia.as_slice()), "a symmetric 3x3 matrix"));
        }
        let inertia = 0.5 * (inertia + inertia.transpose());
        let chol = inertia
            .cholesky()
            .ok_or_else(|| Error::invalid("inertia", fmt_vec(inertia.as_slice()), "positive definite (all principal moments > 0)"))?;
        if scale > ABSURD {
            return Err(Error::invalid("inertia", scale, format!("entries <= {ABSURD:e} kg m^2")));
        }
        let moments = inertia.symmetric_eigenvalues();
        let (lo, hi) = (moments.min(), moments.max());
        if lo.is_nan() || lo < MIN_INERTIA {
            return Err(Error::invalid("inertia", format!("smallest principal moment {lo:e}"), format!(">= {MIN_INERTIA:e} kg m^2")));
        }
        if hi > MAX_INERTIA_CONDITION * lo {
            return Err(Error::invalid(
                "inertia",
                format!("principal moments in [{lo:e}, {hi:e}]"),
                format!("condition number (largest / smallest) <= {MAX_INERTIA_CONDITION:e}"),
            ));
        }
        let inertia_inv = chol.inverse();
        if !inertia_inv.iter().all(|x| x.is_finite()) {
            return Err(Error::invalid("inertia", fmt_vec(inertia.as_slice()), "invertible in floating point"));
        }
        Ok(Params { quad_mass, load_mass, inertia, inertia_inv, cable_length, offset, gravity })
    }

    /// Table II of the paper: `m_Q = 0.5`, `m_L = 0.087`, `J = diag(2.32, 2.32, 0.4)·1e-3`,
    /// `L = 1`, `r = (0.05, 0.05, −0.05)`, `g = 9.81`.
    pub fn paper() -> Self {
        Self::new(0.5, 0.087, Matrix3::from_diagonal(&Vector3::new(2.32e-3, 2.32e-3, 0.4e-3)), 1.0, Vector3::new(0.05, 0.05, -0.05), 9.81)
            .expect("the paper's parameters are valid")
    }

    /// The same parameters with another offset `r` (body frame, m).
    pub fn with_offset(&self, offset: Vector3<f64>) -> Result<Self> {
        Self::new(self.quad_mass, self.load_mass, self.inertia, self.cable_length, offset, self.gravity)
    }

    /// `m_Q + m_L`, kg.
    #[inline]
    pub fn total_mass(&self) -> f64 {
        self.quad_mass + self.load_mass
    }

    /// The hover input for the load hanging still below the suspension point with the
    /// quadrotor level: thrust `(m_Q + m_L) g` (N) and the trim moment `m_L g (r × e3)`
    /// (N m, body) that cancels the tension's moment about the CoM.
    pub fn hover_input(&self) -> (f64, Vector3<f64>) {
        (self.total_mass() * self.gravity, self.load_mass * self.gravity * self.offset.cross(&Vector3::z()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_parameters_are_table_two() {
        let p = Params::paper();
        assert_eq!(p.quad_mass, 0.5);
        assert_eq!(p.load_mass, 0.087);
        assert!((p.inertia * p.inertia_inv - Matrix3::identity()).amax() < 1e-12);
    }

    #[test]
    fn bad_parameters_name_the_field_and_the_value() {
        let j = Matrix3::identity();
        let e = Params::new(0.5, 0.1, j, -1.0, Vector3::zeros(), 9.81).unwrap_err();
        assert_eq!(e.to_string(), "cable_length must be finite and > 0, got -1");
        let e = Params::new(f64::NAN, 0.1, j, 1.0, Vector3::zeros(), 9.81).unwrap_err();
        assert!(e.to_string().starts_with("quad_mass"), "{e}");
        let bad_j = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        let e = Params::new(0.5, 0.1, bad_j, 1.0, Vector3::zeros(), 9.81).unwrap_err();
        assert!(e.to_string().contains("positive definite"), "{e}");
        let mut asym = j;
        asym[(0, 1)] = 0.1;
        let e = Params::new(0.5, 0.1, asym, 1.0, Vector3::zeros(), 9.81).unwrap_err();
        assert!(e.to_string().contains("symmetric"), "{e}");
    }
}
