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
    /// Whether `inertia` and `inertia_inv` are both diagonal (every off-diagonal entry ±0),
    /// decided once by [`inertia_is_diagonal`]; the closed-loop step then multiplies by their
    /// diagonals instead of the full matrices ([`ParamsOf::inertia_times`]). [`Params::new`]
    /// sets it; `false` is always correct (the full products), `true` only when the test holds.
    pub inertia_diagonal: bool,
}

/// True when every off-diagonal entry of `j` and of `j_inv` is zero (of either sign): then
/// [`ParamsOf::inertia_times`] and [`ParamsOf::inertia_inv_times`] multiply by the
/// diagonals alone (and so does each lane of [`crate::lane_kernel`], from the same flag).
pub fn inertia_is_diagonal(j: &Matrix3<f64>, j_inv: &Matrix3<f64>) -> bool {
    (0..3).all(|r| (0..3).all(|c| r == c || (j[(r, c)] == 0.0 && j_inv[(r, c)] == 0.0)))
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
    /// [`Params::inertia_diagonal`].
    pub inertia_diagonal: bool,
}

impl<T: SimdRealField + Copy> ParamsOf<T> {
    /// `J v`: the diagonal `(J_00 v_x, J_11 v_y, J_22 v_z)` when
    /// [`Params::inertia_diagonal`], else the full product.
    ///
    /// **The same numbers.** nalgebra's product entry is `(J_i0 v_0 + J_i1 v_1) + J_i2 v_2`
    /// (its gemv, column by column). With the off-diagonal `J_ij = ±0` and `v` finite each
    /// off-diagonal term `J_ij v_j` is `±0`, and adding `±0` to a number, or a number to
    /// `±0`, gives that number exactly unless it is itself a zero: the entry is `J_ii v_i`
    /// except that, where `J_ii v_i` is `±0`, the full sum may be a zero of the other sign
    /// (`−0 + +0 = +0`). Signed zeros then stay zeros through the step's sums and products
    /// (it divides only by masses, the length and the effective inverse mass, never by a
    /// product by `J`), so results differ from the full products at most in the sign of a
    /// zero entry. (With a non-finite `v` the full product has `0·∞ = NaN` where the diagonal
    /// keeps `J_ii v_i`: both non-finite, which the step's finiteness check reports.)
    /// `tests::diagonal_inertia_products_are_the_full_products` checks this on random and
    /// zero-laden vectors.
    #[inline(always)]
    pub fn inertia_times(&self, v: &Vector3<T>) -> Vector3<T> {
        diagonal_or_full(self.inertia_diagonal, &self.inertia, v)
    }

    /// `J⁻¹ v`, as [`Self::inertia_times`] with the computed `J⁻¹` (its diagonal entries are
    /// those of the inverse computed by [`Params::new`], not `1/J_ii`).
    #[inline(always)]
    pub fn inertia_inv_times(&self, v: &Vector3<T>) -> Vector3<T> {
        diagonal_or_full(self.inertia_diagonal, &self.inertia_inv, v)
    }
}

#[inline(always)]
fn diagonal_or_full<T: SimdRealField + Copy>(diagonal: bool, m: &Matrix3<T>, v: &Vector3<T>) -> Vector3<T> {
    if diagonal {
        Vector3::new(m[(0, 0)] * v.x, m[(1, 1)] * v.y, m[(2, 2)] * v.z)
    } else {
        m * v
    }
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
            inertia_diagonal: self.inertia_diagonal,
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
        let inertia_diagonal = inertia_is_diagonal(&inertia, &inertia_inv);
        Ok(Params { quad_mass, load_mass, inertia, inertia_inv, cable_length, offset, gravity, inertia_diagonal })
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

    /// The diagonal path gives the full products' numbers: bit for bit, except that a zero
    /// entry may be a zero of the other sign (the argument at [`ParamsOf::inertia_times`]).
    #[test]
    fn diagonal_inertia_products_are_the_full_products() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(15);
        let mut signed_zeros = 0;
        for i in 0..2000 {
            let moments = Vector3::from_fn(|_, _| 10f64.powf(rng.random_range(-6.0..2.0)));
            let p = Params::new(0.5, 0.1, Matrix3::from_diagonal(&moments), 1.0, Vector3::zeros(), 9.81).unwrap();
            assert!(p.inertia_diagonal, "sample {i}");
            let (diag, full) = (p.cast::<f64>(), ParamsOf { inertia_diagonal: false, ..p.cast::<f64>() });
            // Entries of either sign, zeros of either sign and tiny entries whose product underflows.
            let v = Vector3::from_fn(|_, _| match rng.random_range(0..4) {
                0 => 0.0,
                1 => -0.0,
                2 => rng.random_range(-1e-320..1e-320),
                _ => rng.random_range(-10.0..10.0),
            });
            for (d, f) in [(diag.inertia_times(&v), full.inertia_times(&v)), (diag.inertia_inv_times(&v), full.inertia_inv_times(&v))] {
                for k in 0..3 {
                    if d[k] == 0.0 {
                        assert_eq!(f[k], 0.0, "sample {i}");
                        signed_zeros += usize::from(d[k].to_bits() != f[k].to_bits());
                    } else {
                        assert_eq!(d[k].to_bits(), f[k].to_bits(), "sample {i}");
                    }
                }
            }
        }
        // The test can see a sign difference (−0 + +0 = +0 in the full sum).
        assert!(signed_zeros > 0);
        // A full inertia takes the full path; the paper's diagonal one keeps its computed inverse.
        let mut j = Matrix3::from_diagonal(&Vector3::new(2.0, 3.0, 4.0));
        (j[(0, 1)], j[(1, 0)]) = (0.5, 0.5);
        assert!(!Params::new(0.5, 0.1, j, 1.0, Vector3::zeros(), 9.81).unwrap().inertia_diagonal);
        let p = Params::paper();
        assert!(p.inertia_diagonal);
        assert_eq!(p.inertia_inv, p.inertia.cholesky().unwrap().inverse());
    }
}
