//! Sobol' low-discrepancy sequence (Sobol' 1967; Bratley & Fox 1988; Joe & Kuo 2008) with
//! nested uniform (Owen 1995) scrambling, for the Thompson candidates of TuRBO-1 (Eriksson et
//! al. 2019, ch. 8 §7; BoTorch's `SobolEngine(scramble=True)`), or linear matrix scrambling
//! with a random digital shift (Matoušek 1998).
//!
//! Construction: coordinate `j` has 32 direction numbers `v_{j,k} = m_{j,k} / 2^k`
//! (`k = 1..32`, kept as 32-bit integers `m_{j,k} << (32 − k)`). Coordinate 1 uses
//! `m_{1,k} = 1` (van der Corput); coordinate `j ≥ 2` uses a primitive polynomial
//! `x^s + a_1 x^{s−1} + … + a_{s−1} x + 1` over GF(2) and initial odd `m_{j,1..s}`
//! (`m_{j,k} < 2^k`) from Joe & Kuo's `new-joe-kuo-6.21201` table, continued by the recurrence
//! `v_k = v_{k−s} ⊕ (v_{k−s} >> s) ⊕ ⊕_{i=1}^{s−1} a_i v_{k−i}`. Points come in Gray-code
//! order (Antonov & Saleev 1979): `x_0 = 0` and `x_n = x_{n−1} ⊕ v_{c(n−1)}`, `c(i)` the
//! position of the lowest zero bit of `i`.
//!
//! Owen scrambling ([`Sobol::owen`], what TuRBO uses): digit `k` (`k = 1..32`, most
//! significant first) of coordinate `j` is flipped iff `π_j(k, a_1 … a_{k−1}) = 1`, a random
//! bit per node of the binary tree of digit prefixes (the base-2 nested uniform scramble:
//! every node's permutation of `{0, 1}` is the identity or the swap with probability 1/2,
//! independently). The node bits are a keyed hash (SplitMix64 finaliser, one 64-bit key per
//! coordinate drawn from the caller's rng) of the node's depth and prefix, i.e. the hash-based
//! form of the scramble (Laine & Karras 2011, Burley 2020) but with one hash per digit instead
//! of their one-permutation-per-word approximation, so the node bits are as independent as
//! the hash. The scramble maps every dyadic interval `[i 2^{−k}, (i+1) 2^{−k})` onto another
//! one, so the first `2^m` points keep the (t, m, s)-net property with the unscrambled `t`,
//! while each point is marginally uniform on `[0, 1)^s`; unlike the linear scramble it is not
//! linear over GF(2) (tested).
//!
//! Linear matrix scrambling ([`Sobol::scrambled`]): each coordinate's generator matrix `C_j` is
//! replaced by `L_j C_j` with a random lower-triangular GF(2) matrix `L_j` of unit diagonal,
//! and the points are XOR-ed with a random 32-bit shift `e_j`. It also keeps the nets and the
//! marginal uniformity, but only reaches the linear subset of Owen's permutations (the XOR of
//! any points whose unscrambled XOR is zero stays zero). All randomness comes from the
//! caller's rng.
//!
//! Limits: at most [`MAX_DIM`] coordinates and `2^32` points; beyond either the generator
//! returns an error (no silent fallback to another sequence).

use crate::error::{ensure, Result};
use rand::Rng;

/// Number of bits of every coordinate.
const BITS: usize = 32;

/// Largest supported dimension (the rover benchmark needs 60).
pub const MAX_DIM: usize = 1 + JOE_KUO.len();

/// Joe & Kuo (2008) `new-joe-kuo-6.21201`, dimensions 2..=64: `(s, a, m_1..m_s)` — the degree
/// `s` of the primitive polynomial, its inner coefficients `a` (bit `s−1−i` is `a_i`) and the
/// initial direction numbers. Published data, checked in the tests (primitivity, oddness,
/// range) and against two independent copies when carried over.
const JOE_KUO: [(u32, u32, &[u32]); 63] = [
    (1, 0, &[1]),                                  // 2
    (2, 1, &[1, 3]),                               // 3
    (3, 1, &[1, 3, 1]),                            // 4
    (3, 2, &[1, 1, 1]),                            // 5
    (4, 1, &[1, 1, 3, 3]),                         // 6
    (4, 4, &[1, 3, 5, 13]),                        // 7
    (5, 2, &[1, 1, 5, 5, 17]),                     // 8
    (5, 4, &[1, 1, 5, 5, 5]),                      // 9
    (5, 7, &[1, 1, 7, 11, 19]),                    // 10
    (5, 11, &[1, 1, 5, 1, 1]),                     // 11
    (5, 13, &[1, 1, 1, 3, 11]),                    // 12
    (5, 14, &[1, 3, 5, 5, 31]),                    // 13
    (6, 1, &[1, 3, 3, 9, 7, 49]),                  // 14
    (6, 13, &[1, 1, 1, 15, 21, 21]),               // 15
    (6, 16, &[1, 3, 1, 13, 27, 49]),               // 16
    (6, 19, &[1, 1, 1, 15, 7, 5]),                 // 17
    (6, 22, &[1, 3, 1, 15, 13, 25]),               // 18
    (6, 25, &[1, 1, 5, 5, 19, 61]),                // 19
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),           // 20
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),            // 21
    (7, 7, &[1, 1, 3, 13, 7, 35, 63]),             // 22
    (7, 8, &[1, 3, 5, 9, 1, 25, 53]),              // 23
    (7, 14, &[1, 3, 1, 13, 9, 35, 107]),           // 24
    (7, 19, &[1, 3, 1, 5, 27, 61, 31]),            // 25
    (7, 21, &[1, 1, 5, 11, 19, 41, 61]),           // 26
    (7, 28, &[1, 3, 5, 3, 3, 13, 69]),             // 27
    (7, 31, &[1, 1, 7, 13, 1, 19, 1]),             // 28
    (7, 32, &[1, 3, 7, 5, 13, 19, 59]),            // 29
    (7, 37, &[1, 1, 3, 9, 25, 29, 41]),            // 30
    (7, 41, &[1, 3, 5, 13, 23, 1, 55]),            // 31
    (7, 42, &[1, 3, 7, 3, 13, 59, 17]),            // 32
    (7, 50, &[1, 3, 1, 3, 5, 53, 69]),             // 33
    (7, 55, &[1, 1, 5, 5, 23, 33, 13]),            // 34
    (7, 56, &[1, 1, 7, 7, 1, 61, 123]),            // 35
    (7, 59, &[1, 1, 7, 9, 13, 61, 49]),            // 36
    (7, 62, &[1, 3, 3, 5, 3, 55, 33]),             // 37
    (8, 14, &[1, 3, 1, 15, 31, 13, 49, 245]),      // 38
    (8, 21, &[1, 3, 5, 15, 31, 59, 63, 97]),       // 39
    (8, 22, &[1, 3, 1, 11, 11, 11, 77, 249]),      // 40
    (8, 38, &[1, 3, 1, 11, 27, 43, 71, 9]),        // 41
    (8, 47, &[1, 1, 7, 15, 21, 11, 81, 45]),       // 42
    (8, 49, &[1, 3, 7, 3, 25, 31, 65, 79]),        // 43
    (8, 50, &[1, 3, 1, 1, 19, 11, 3, 205]),        // 44
    (8, 52, &[1, 1, 5, 9, 19, 21, 29, 157]),       // 45
    (8, 56, &[1, 3, 7, 11, 1, 33, 89, 185]),       // 46
    (8, 67, &[1, 3, 3, 3, 15, 9, 79, 71]),         // 47
    (8, 70, &[1, 3, 7, 11, 15, 39, 119, 27]),      // 48
    (8, 84, &[1, 1, 3, 1, 11, 31, 97, 225]),       // 49
    (8, 97, &[1, 1, 1, 3, 23, 43, 57, 177]),       // 50
    (8, 103, &[1, 3, 7, 7, 17, 17, 37, 71]),       // 51
    (8, 115, &[1, 3, 1, 5, 27, 63, 123, 213]),     // 52
    (8, 122, &[1, 1, 3, 5, 11, 43, 53, 133]),      // 53
    (9, 8, &[1, 3, 5, 5, 29, 17, 47, 173, 479]),   // 54
    (9, 13, &[1, 3, 3, 11, 3, 1, 109, 9, 69]),     // 55
    (9, 16, &[1, 1, 1, 5, 17, 39, 23, 5, 343]),    // 56
    (9, 22, &[1, 3, 1, 5, 25, 15, 31, 103, 499]),  // 57
    (9, 25, &[1, 1, 1, 11, 11, 17, 63, 105, 183]), // 58
    (9, 44, &[1, 1, 5, 11, 9, 29, 97, 231, 363]),  // 59
    (9, 47, &[1, 1, 5, 15, 19, 45, 41, 7, 383]),   // 60
    (9, 52, &[1, 3, 7, 7, 31, 19, 83, 137, 221]),  // 61
    (9, 55, &[1, 1, 1, 3, 23, 15, 111, 223, 83]),  // 62
    (9, 59, &[1, 1, 5, 13, 31, 15, 55, 25, 161]),  // 63
    (9, 62, &[1, 1, 3, 13, 25, 47, 39, 87, 257]),  // 64
];

/// The 32 direction numbers of coordinate `j` (0-based, `j < MAX_DIM`), as integers
/// `m_k << (32 − k)` (module docs: the Joe–Kuo recurrence).
pub fn direction_numbers(j: usize) -> Result<[u32; BITS]> {
    ensure(j < MAX_DIM, "Sobol coordinate", || {
        format!("{j}: supported are 0..{MAX_DIM}")
    })?;
    Ok(direction_numbers_unchecked(j))
}

fn direction_numbers_unchecked(j: usize) -> [u32; BITS] {
    let mut v = [0u32; BITS];
    if j == 0 {
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1u32 << (BITS - 1 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[j - 1];
    let s = s as usize;
    for k in 0..BITS {
        v[k] = if k < s {
            m[k] << (BITS - 1 - k)
        } else {
            let mut x = v[k - s] ^ (v[k - s] >> s);
            for i in 1..s {
                if (a >> (s - 1 - i)) & 1 == 1 {
                    x ^= v[k - i];
                }
            }
            x
        };
    }
    v
}

/// The Joe–Kuo row `(s, a, m)` of coordinate `j` (0-based, `1 ≤ j < MAX_DIM`); coordinate 0
/// (van der Corput) has none.
pub fn joe_kuo_row(j: usize) -> Option<(u32, u32, &'static [u32])> {
    (1..MAX_DIM).contains(&j).then(|| JOE_KUO[j - 1])
}

/// SplitMix64 finaliser of `node` under `key` (the node bits of the Owen scramble).
fn mix(key: u64, node: u64) -> u64 {
    let mut z = key ^ node.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The base-2 nested uniform (Owen) scramble of the 32-digit fraction `x · 2^{−32}` under the
/// coordinate key `key` (module docs): digit `k` (bit `32 − k`) is flipped iff the top bit of
/// the hash of the node `(k, first k − 1 digits of x)` is set. A bijection of `u32` that maps
/// every dyadic interval of every level onto one of the same level.
pub fn owen_scramble(x: u32, key: u64) -> u32 {
    let mut flips = 0u32;
    for depth in 0..BITS {
        let prefix = if depth == 0 {
            0
        } else {
            u64::from(x >> (BITS - depth))
        };
        // `1 << depth | prefix` numbers the nodes of the prefix tree uniquely.
        let node = (1u64 << depth) | prefix;
        flips |= ((mix(key, node) >> 63) as u32) << (BITS - 1 - depth);
    }
    x ^ flips
}

/// A Sobol' sequence generator in `dim` dimensions (Gray-code order, optionally scrambled).
#[derive(Debug, Clone)]
pub struct Sobol {
    /// Direction numbers per coordinate (linearly scrambled if asked).
    v: Vec<[u32; BITS]>,
    /// Current point as integers (`x · 2^32`), before any Owen scramble.
    state: Vec<u32>,
    /// Index of the next point.
    index: u64,
    /// Owen-scramble keys per coordinate (empty: no Owen scramble).
    owen: Vec<u64>,
}

impl Sobol {
    /// The unscrambled sequence; the first point is the origin.
    pub fn new(dim: usize) -> Result<Self> {
        ensure((1..=MAX_DIM).contains(&dim), "Sobol dimension", || {
            format!("{dim}: supported are 1..={MAX_DIM} (Joe–Kuo table carried)")
        })?;
        Ok(Self {
            v: (0..dim).map(direction_numbers_unchecked).collect(),
            state: vec![0; dim],
            index: 0,
            owen: Vec::new(),
        })
    }

    /// The sequence with the nested uniform (Owen) scramble of the module docs, one 64-bit key
    /// per coordinate drawn from `rng` (what TuRBO-1 uses).
    pub fn owen(dim: usize, rng: &mut impl Rng) -> Result<Self> {
        let mut s = Self::new(dim)?;
        s.owen = (0..dim).map(|_| rng.random::<u64>()).collect();
        Ok(s)
    }

    /// The sequence with linear matrix scrambling and a digital shift drawn from `rng`
    /// (Matoušek 1998; module docs).
    pub fn scrambled(dim: usize, rng: &mut impl Rng) -> Result<Self> {
        let mut s = Self::new(dim)?;
        for (v, x) in s.v.iter_mut().zip(s.state.iter_mut()) {
            // Row r of L (output bit 31 − r) sums input bits 31 − c for c ≤ r.
            let rows: Vec<u32> = (0..BITS)
                .map(|r| {
                    let diag = 1u32 << (BITS - 1 - r);
                    let above = if r == 0 {
                        0
                    } else {
                        rng.random::<u32>() & (u32::MAX << (BITS - r))
                    };
                    diag | above
                })
                .collect();
            for vk in v.iter_mut() {
                let mut out = 0u32;
                for (r, &row) in rows.iter().enumerate() {
                    if (row & *vk).count_ones() % 2 == 1 {
                        out |= 1u32 << (BITS - 1 - r);
                    }
                }
                *vk = out;
            }
            *x = rng.random::<u32>();
        }
        Ok(s)
    }

    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.v.len()
    }

    /// The next point, in `[0, 1)^dim`.
    pub fn next_point(&mut self) -> Result<Vec<f64>> {
        ensure(self.index < 1u64 << BITS, "Sobol index", || {
            format!("{}: at most 2^32 points", self.index)
        })?;
        if self.index > 0 {
            let c = (self.index - 1).trailing_ones() as usize;
            for (x, v) in self.state.iter_mut().zip(&self.v) {
                *x ^= v[c];
            }
        }
        self.index += 1;
        let scale = 1.0 / (1u64 << BITS) as f64;
        if self.owen.is_empty() {
            Ok(self.state.iter().map(|&x| f64::from(x) * scale).collect())
        } else {
            Ok(self
                .state
                .iter()
                .zip(&self.owen)
                .map(|(&x, &key)| f64::from(owen_scramble(x, key)) * scale)
                .collect())
        }
    }

    /// The next `n` points.
    pub fn points(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        (0..n).map(|_| self.next_point()).collect()
    }
}
