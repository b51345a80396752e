//! Checked allocation of the buffers whose size comes from the caller.
//!
//! Every buffer sized by an argument (a batch output, a copy of a non-contiguous input, a
//! simulation record) is checked against [`MAX_BUFFER_BYTES`] first and then allocated with
//! `try_reserve_exact`, so that a too-big request is an [`Error::TooBig`] (Python:
//! `MemoryError` naming the argument and the size) instead of an abort.

use crate::error::{Error, Result};

/// Largest single buffer (bytes) one call may allocate for its arguments: 4 GiB. Fixed (not
/// a fraction of the machine's memory) so that what is refused does not depend on the machine.
pub const MAX_BUFFER_BYTES: usize = 1 << 32;

/// Checks that `len` elements of `elem` bytes fit in [`MAX_BUFFER_BYTES`]; errors name `field`.
pub fn check_buffer(field: &str, len: usize, elem: usize) -> Result<()> {
    let bytes = len as u128 * elem as u128;
    if bytes > MAX_BUFFER_BYTES as u128 {
        return Err(Error::TooBig {
            field: field.to_string(),
            bytes,
            detail: format!("over the limit of {} bytes (4 GiB) for one buffer", MAX_BUFFER_BYTES),
        });
    }
    Ok(())
}

/// An empty vector with room for exactly `len` elements, checked by [`check_buffer`] and
/// reserved fallibly.
pub fn try_with_capacity<T>(field: &str, len: usize) -> Result<Vec<T>> {
    let elem = std::mem::size_of::<T>().max(1);
    check_buffer(field, len, elem)?;
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| Error::TooBig {
        field: field.to_string(),
        bytes: len as u128 * elem as u128,
        detail: "the allocation failed: not enough memory".to_string(),
    })?;
    Ok(v)
}

/// Room for `len` elements in the empty `v`: kept when it has it, else a new buffer from
/// [`try_with_capacity`] (so a reused buffer is not touched again).
pub fn reserve_empty<T>(field: &str, v: &mut Vec<T>, len: usize) -> Result<()> {
    if v.capacity() < len {
        *v = try_with_capacity(field, len)?;
    }
    Ok(())
}

/// `vec![fill; len]`, checked and allocated fallibly (see [`try_with_capacity`]).
pub fn try_filled<T: Clone>(field: &str, len: usize, fill: T) -> Result<Vec<T>> {
    let mut v = try_with_capacity(field, len)?;
    v.resize(len, fill);
    Ok(v)
}

/// Grows `v` to `len` entries of `fill` in blocks, polling `cancel` between blocks (so a
/// buffer of gigabytes, whose first touch costs about a second, can be interrupted).
pub fn fill_cancellable<T: Clone>(v: &mut Vec<T>, len: usize, fill: T, cancel: &crate::cancel::Cancel) -> Result<()> {
    const BLOCK: usize = 1 << 20;
    while v.len() < len {
        cancel.check(0.0, v.len())?;
        let k = (len - v.len()).min(BLOCK);
        v.resize(v.len() + k, fill.clone());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_the_limit_is_refused_without_allocating() {
        let e = try_filled("state", (MAX_BUFFER_BYTES / 8) + 1, 0.0f64).unwrap_err();
        assert!(matches!(&e, Error::TooBig { field, bytes, .. } if field == "state" && *bytes == MAX_BUFFER_BYTES as u128 + 8), "{e}");
        assert!(e.to_string().starts_with("state needs 4294967304 bytes"), "{e}");
        // A product that would overflow usize is still a clean error.
        assert!(matches!(check_buffer("x", usize::MAX, 8), Err(Error::TooBig { .. })));
    }

    #[test]
    fn within_the_limit_gives_exactly_the_length() {
        let v = try_filled("x", 1000, 1.5f64).unwrap();
        assert_eq!((v.len(), v[999]), (1000, 1.5));
        assert_eq!(try_with_capacity::<u8>("x", 10).unwrap().capacity(), 10);
    }
}
