//! Sizes a caller controls: checked arithmetic and fallible allocation.
//!
//! Every buffer whose length comes from a caller's argument (a batch size, a node bound, a
//! product bound) is sized with [`len_of`] and allocated with [`zeroed`] or [`copied`], so that
//! a huge request is an [`Error`] (a `ValueError` or `MemoryError` in Python) instead of an
//! overflow or an aborting allocation.

use crate::error::{Error, Result};

/// The product of `dims`, or [`Error::Invalid`] naming `arg` if it overflows `usize`.
///
/// # Errors
/// [`Error::Invalid`] on overflow.
pub fn len_of(arg: &'static str, dims: &[usize]) -> Result<usize> {
    dims.iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| {
            Error::invalid(
                arg,
                format!("a buffer of shape {dims:?} has more elements than fit in memory"),
            )
        })
}

/// Reserves room for `extra` more elements of `v`, or [`Error::OutOfMemory`] naming `arg`.
///
/// # Errors
/// [`Error::OutOfMemory`] when the allocator refuses.
pub fn reserve<T>(v: &mut Vec<T>, extra: usize, arg: &'static str) -> Result<()> {
    v.try_reserve(extra).map_err(|_| Error::OutOfMemory {
        arg,
        bytes: (v.len() as u128 + extra as u128) * std::mem::size_of::<T>() as u128,
    })
}

/// A vector of `len` default values (zeros), allocated fallibly.
///
/// # Errors
/// [`Error::OutOfMemory`] when the allocator refuses.
pub fn zeroed<T: Clone + Default>(len: usize, arg: &'static str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    reserve(&mut v, len, arg)?;
    v.resize(len, T::default());
    Ok(v)
}

/// A copy of `src`, allocated fallibly.
///
/// # Errors
/// [`Error::OutOfMemory`] when the allocator refuses.
pub fn copied<T: Clone>(src: &[T], arg: &'static str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    reserve(&mut v, src.len(), arg)?;
    v.extend_from_slice(src);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_sizes_are_errors() {
        assert!(matches!(
            len_of("x", &[1 << 40, 1 << 40]),
            Err(Error::Invalid { arg: "x", .. })
        ));
        assert_eq!(len_of("x", &[3, 4, 5]).unwrap(), 60);
        assert!(matches!(
            zeroed::<f32>(usize::MAX / 8, "y"),
            Err(Error::OutOfMemory { arg: "y", .. })
        ));
        assert_eq!(zeroed::<u8>(3, "y").unwrap(), vec![0, 0, 0]);
    }
}
