//! The one error type of the crate.
//!
//! Every fallible entry point returns [`Result<T>`]. Messages name the field, the value
//! and what was expected, so that the Python layer can pass them on unchanged
//! (`cable_length must be finite and > 0, got -1`).

use std::fmt;

/// Errors raised by offsetquad.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An argument (parameter, state entry, input, option) is out of its domain.
    #[error("{field} must be {expected}, got {value}")]
    Invalid {
        /// The argument's name, as the user spells it (`cable_length`, `state[3:6]`).
        field: String,
        /// The offending value, formatted.
        value: String,
        /// What was expected (`finite and > 0`).
        expected: String,
    },
    /// The simulated state became non-finite or left the sane envelope.
    #[error("simulation diverged at t = {} s (step {step}): {reason}", fmt_time(*.time))]
    Diverged {
        /// Simulated time of the first bad step, s.
        time: f64,
        /// Index of the first bad step.
        step: usize,
        /// What went wrong.
        reason: String,
    },
    /// The computation was stopped through its [`crate::cancel::Cancel`] flag (Ctrl-C).
    #[error("interrupted at t = {} s (step {step})", fmt_time(*.time))]
    Interrupted {
        /// Simulated time reached, s (0 where the computation has no time).
        time: f64,
        /// Steps (or systems) completed.
        step: usize,
    },
    /// A buffer that the arguments ask for is over [`crate::alloc::MAX_BUFFER_BYTES`] or
    /// was refused by the allocator (Python: `MemoryError`).
    #[error("{field} needs {bytes} bytes ({detail})")]
    TooBig {
        /// The argument whose size asked for the buffer (`state`, `duration/(dt*record_every)`).
        field: String,
        /// The size of the buffer, bytes.
        bytes: u128,
        /// Why it was refused (over the limit, or the allocation failed).
        detail: String,
    },
}

/// Shorthand for `std::result::Result<T, offsetquad::Error>`.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Builds [`Error::Invalid`] from anything printable.
    pub fn invalid(field: impl Into<String>, value: impl fmt::Display, expected: impl Into<String>) -> Self {
        Error::Invalid { field: field.into(), value: compact(value.to_string()), expected: expected.into() }
    }
}

/// Checks that a buffer `name` of `len` entries holds the row-major entries of `shape` (the
/// `(data, shape)` pairs of the core's array-reading functions: an inconsistent pair is an
/// error, never an out-of-bounds panic).
pub fn check_len(name: &str, len: usize, shape: &[usize]) -> Result<()> {
    let want = shape.iter().try_fold(1usize, |a, &n| a.checked_mul(n));
    match want == Some(len) {
        true => Ok(()),
        false => Err(Error::invalid(
            name,
            format!("{len} entries"),
            format!("the {} entries of shape {}", want.map_or("overflowing".into(), |n| n.to_string()), fmt_shape(shape)),
        )),
    }
}

/// An array argument (or a callback's result) of the wrong shape: a type of its own, not an
/// [`Error`] variant, so that code matching every [`Error`] is unaffected (Python: `ValueError`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}, got shape {}", fmt_shape(got))]
pub struct ShapeError {
    /// What was expected, naming the argument (`moment must have shape (3,)`).
    pub what: String,
    /// The shape given.
    pub got: Vec<usize>,
}

impl ShapeError {
    /// `what` (naming the argument) was expected, `got` given.
    pub fn new(what: impl fmt::Display, got: &[usize]) -> Self {
        ShapeError { what: what.to_string(), got: got.to_vec() }
    }
}

/// Formats a shape the way NumPy prints it: `(5,)`, `(2, 24)`.
pub fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// A real number as errors print it: Rust's shortest round-trip form, in exponent form when
/// that is long (`1e308`, not 309 digits).
pub fn fmt_real(x: f64) -> String {
    compact(x.to_string())
}

/// A time (s) in a message: rounded to 12 significant digits, so a sum of steps shows as
/// the time it is meant to be (`0.3`, not `0.30000000000000004`); the exact value is in
/// the error's fields.
pub fn fmt_time(t: f64) -> String {
    let rounded: f64 = format!("{t:.11e}").parse().unwrap_or(t);
    fmt_real(rounded)
}

/// `s` unchanged, unless it is a number written with more than 24 characters: then in
/// exponent form (the same value, round-trip).
fn compact(s: String) -> String {
    match s.parse::<f64>() {
        Ok(x) if s.len() > 24 && x.is_finite() => format!("{x:e}"),
        _ => s,
    }
}

/// Formats a slice as `[a, b, c]` for error messages.
pub fn fmt_vec(xs: &[f64]) -> String {
    let parts: Vec<String> = xs.iter().map(|&x| fmt_real(x)).collect();
    format!("[{}]", parts.join(", "))
}

/// Checks that `x` is finite and strictly positive.
pub fn check_positive(field: &str, x: f64) -> Result<f64> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(Error::invalid(field, x, "finite and > 0"))
    }
}

/// Checks that every entry of `xs` is finite.
pub fn check_finite(field: &str, xs: &[f64]) -> Result<()> {
    // The branch-free sum first (a batch's inputs are thousands of entries), the search for
    // the first bad entry only when there is one.
    if crate::math::all_finite(xs) {
        return Ok(());
    }
    match xs.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(format!("{field}[{i}]"), xs[i], "finite")),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn check_len_refuses_inconsistent_pairs() {
        use super::check_len;
        assert!(check_len("a", 6, &[2, 3]).is_ok() && check_len("a", 1, &[]).is_ok() && check_len("a", 0, &[0, 24]).is_ok());
        let e = check_len("a", 5, &[2, 3]).unwrap_err().to_string();
        assert!(e.contains("a") && e.contains("5 entries") && e.contains("6 entries of shape (2, 3)"), "{e}");
        assert!(check_len("a", 0, &[usize::MAX, 2]).unwrap_err().to_string().contains("overflowing"));
    }

    #[test]
    fn the_core_array_readers_refuse_short_data_instead_of_panicking() {
        let short = [0.0; 5];
        assert!(crate::run_spec::initial_states(&short, &[2, crate::state::STATE_DIM]).is_err());
        assert!(crate::callback::derivative_rows(&[7, 3], &short).is_err());
        let kind = crate::present::PARAMS_FIELDS.iter().find(|(_, k)| matches!(k, crate::present::Kind::Vec3OrMat3(_))).unwrap().1;
        assert!(kind.from_array("inertia", &[3, 3], &short).is_err());
    }

    use super::*;

    /// Huge and tiny values print in exponent form and read back as the same number; short
    /// ones (every message the tests spell out) are unchanged.
    #[test]
    fn errors_print_values_compactly() {
        assert_eq!(Error::invalid("x", 1e308, "finite").to_string(), "x must be finite, got 1e308");
        assert_eq!(fmt_vec(&[-1.5, 1e300, 1.234e-200]), "[-1.5, 1e300, 1.234e-200]");
        assert_eq!(fmt_real(-1.0), "-1");
        assert_eq!(Error::invalid("x", 0.25, "finite").to_string(), "x must be finite, got 0.25");
        // Shapes as NumPy prints them (the one-element tuple keeps its comma).
        assert_eq!(ShapeError::new("m must have shape (3,)", &[2, 24]).to_string(), "m must have shape (3,), got shape (2, 24)");
        assert_eq!(fmt_shape(&[5]), "(5,)");
        assert_eq!(fmt_shape(&[]), "()");
        for x in [f64::MAX, -f64::MIN_POSITIVE, 3.0e-7, 1.0 / 3.0e20] {
            assert!(fmt_real(x).len() <= 24);
            assert_eq!(fmt_real(x).parse::<f64>(), Ok(x));
        }
    }
}
