//! What the fuzz targets share: reading the fuzzer's bytes as small numbers.

/// Reads bytes one at a time, then zeros (so that every input decodes to something).
pub struct Bytes<'a>(pub &'a [u8]);

impl Bytes<'_> {
    /// The next byte, or 0 once the input is used up.
    pub fn next(&mut self) -> u8 {
        let (b, rest) = self.0.split_first().map_or((0, &[][..]), |(b, r)| (*b, r));
        self.0 = rest;
        b
    }

    /// Whether the input is used up.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// A number in `lo..=hi`.
    pub fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + usize::from(self.next()) % (hi - lo + 1)
    }

    /// A bit.
    pub fn bit(&mut self) -> bool {
        self.next() & 1 == 1
    }
}
