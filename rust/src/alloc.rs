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
/// [`try_with_capacity`] (so a reused buffer is not touched again), advised to use huge
/// pages when it is big ([`advise_huge`]).
pub fn reserve_empty<T>(field: &str, v: &mut Vec<T>, len: usize) -> Result<()> {
    if v.capacity() < len {
        *v = try_with_capacity(field, len)?;
        advise_huge(v);
    }
    Ok(())
}

/// Smallest buffer [`advise_huge`] advises: 4 MiB (a smaller one seldom holds a whole
/// aligned 2-MiB page, the only part the kernel can back with one).
pub const HUGE_MIN_BYTES: usize = 4 << 20;

/// Asks the kernel to back the reserved memory of `v` (its whole capacity) with transparent
/// huge pages, when it is at least [`HUGE_MIN_BYTES`]: a buffer of megabytes written once
/// (a run's record, issue 15) then takes a few 2-MiB page faults instead of one per 4-KiB
/// page (THP is often `madvise`-only). Advice only: the allocation, its contents and every
/// result are unchanged. Returns whether the kernel took the advice (`false` on other
/// systems, for small buffers, or when the kernel has no THP).
pub fn advise_huge<T>(v: &mut Vec<T>) -> bool {
    let bytes = v.capacity().saturating_mul(std::mem::size_of::<T>());
    if bytes < HUGE_MIN_BYTES {
        return false;
    }
    #[cfg(target_os = "linux")]
    {
        // The whole 4-KiB pages inside the buffer (on a kernel with bigger pages the start
        // may be misaligned: the call then fails with EINVAL and changes nothing).
        const PAGE: usize = 4096;
        let start = v.as_mut_ptr() as usize;
        let lo = start.next_multiple_of(PAGE);
        let hi = (start + bytes) / PAGE * PAGE;
        #[allow(unsafe_code)]
        // SAFETY: [lo, hi) lies inside the live allocation of `v` (its capacity, which we
        // hold `&mut`), so it is mapped and ours; MADV_HUGEPAGE only sets how the kernel may
        // back those pages (it never changes their contents, their mapping or their
        // protection), so no memory Rust can observe changes. A refusal is reported.
        let r = unsafe { libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE) };
        r == 0
    }
    #[cfg(not(target_os = "linux"))]
    false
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
    fn huge_page_advice_changes_no_content_and_marks_the_mapping() {
        // Small buffers are not advised; a big one keeps what it holds and stays writable.
        assert!(!advise_huge(&mut vec![1.0f64; 1000]));
        let n = 3 * HUGE_MIN_BYTES / 8;
        let mut v: Vec<f64> = (0..n / 2).map(|i| i as f64).collect();
        v.reserve_exact(n - v.len());
        let taken = advise_huge(&mut v);
        assert!((0..n / 2).all(|i| v[i] == i as f64), "the advice changed the buffer");
        v.extend((n / 2..n).map(|i| i as f64));
        assert!((0..n).all(|i| v[i] == i as f64));
        // Where the kernel took it, the mapping holding the buffer is flagged `hg` (Linux
        // smaps' VmFlags for MADV_HUGEPAGE).
        #[cfg(target_os = "linux")]
        if taken {
            let mid = v.as_ptr() as usize + n * 4;
            let smaps = std::fs::read_to_string("/proc/self/smaps").unwrap();
            let mut inside = false;
            let mut flagged = None;
            for line in smaps.lines() {
                if let Some((range, _)) = line.split_once(' ').filter(|(r, _)| r.contains('-') && !r.ends_with(':')) {
                    let (a, b) = range.split_once('-').unwrap();
                    let (a, b) = (usize::from_str_radix(a, 16).unwrap(), usize::from_str_radix(b, 16).unwrap());
                    inside = a <= mid && mid < b;
                } else if inside && line.starts_with("VmFlags:") {
                    flagged = Some(line.split_whitespace().any(|f| f == "hg"));
                }
            }
            assert_eq!(flagged, Some(true), "the advised mapping is not flagged hg");
        }
        #[cfg(not(target_os = "linux"))]
        assert!(!taken);
    }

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
