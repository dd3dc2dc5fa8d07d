//! Helpers for states stored as packed bit sets (`[u64]`).

/// Number of 64-bit words for `n` bits.
#[inline]
pub fn words(n: usize) -> usize {
    n.div_ceil(64)
}

/// Tests bit `i`.
#[inline]
pub fn get(s: &[u64], i: u32) -> bool {
    (s[(i >> 6) as usize] >> (i & 63)) & 1 == 1
}

/// Sets bit `i`.
#[inline]
pub fn set(s: &mut [u64], i: u32) {
    s[(i >> 6) as usize] |= 1 << (i & 63);
}

/// Clears bit `i`.
#[inline]
pub fn clear(s: &mut [u64], i: u32) {
    s[(i >> 6) as usize] &= !(1 << (i & 63));
}

/// Iterates the set bits in increasing order.
pub fn ones(s: &[u64]) -> impl Iterator<Item = u32> + '_ {
    s.iter().enumerate().flat_map(|(w, &word)| {
        let mut bits = word;
        std::iter::from_fn(move || {
            if bits == 0 {
                return None;
            }
            let t = bits.trailing_zeros();
            bits &= bits - 1;
            Some((w as u32) * 64 + t)
        })
    })
}
