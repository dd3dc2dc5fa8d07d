//! Dense kernels for the small matrices of the leaf sampler (ch. 8 §3.4 "Speed": one Cholesky
//! and one triangular solve per Gibbs candidate; leaves of S ≈ 100–150 points, and up to
//! several hundred once E6's `N_p` binds).
//!
//! Both work on a column-major lower triangle with leading dimension `ld` (a faer `Mat`'s
//! storage). The Cholesky is blocked on two levels: outer blocks of [`NBO`] columns (one block
//! up to [`ONE_BLOCK`]) are factored left-looking in panels of [`NB`] columns — the update of a
//! panel by the block's columns left of it runs as a register-blocked product (`R` rows × `NB`
//! columns of accumulators per pass over `k`), then the panel is factored column by column —
//! and each factored block is then subtracted from the trailing matrix by the same
//! register-blocked product (a rank-`NBO` update whose operands stay in L1/L2, where the
//! one-level left-looking scheme re-read the whole factored part from memory per panel once
//! the matrix left L2). Every entry still receives its updates `a_ij − l_i0 l_j0 − l_i1 l_j1 −
//! …` one fused multiply-add at a time in increasing `k`, so the factor is bit-for-bit the one
//! of the plain left-looking column algorithm (`tests::reference`), whatever the blocking or
//! the instruction set (AVX2 + FMA is used when the CPU has it: the same IEEE operations, four
//! lanes wide).

/// Panel width (columns updated together).
const NB: usize = 4;

/// Outer block width (a multiple of [`NB`]): the columns factored left-looking together
/// before their rank-`NBO` update of the trailing matrix.
const NBO: usize = 48;

/// Up to this order the factorisation is one outer block.
const ONE_BLOCK: usize = 128;

/// Whether the CPU runs the AVX2 versions (runtime detection, cached by std).
#[inline(always)]
fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `a[i0..i0+R, j0..j0+NB] −= Σ_{kbeg≤k<kend} a[i0..i0+R, k] · a[j0..j0+NB, k]ᵀ`, each
/// entry updated in increasing `k`.
#[inline(always)]
fn panel_block<const R: usize>(
    a: &mut [f64],
    ld: usize,
    i0: usize,
    j0: usize,
    kbeg: usize,
    kend: usize,
) {
    let mut acc = [[0.0f64; R]; NB];
    for (c, col) in acc.iter_mut().enumerate() {
        col.copy_from_slice(&a[(j0 + c) * ld + i0..][..R]);
    }
    for col in a.chunks_exact(ld).take(kend).skip(kbeg) {
        let x: &[f64; R] = col[i0..i0 + R].try_into().expect("R rows");
        let b: &[f64; NB] = col[j0..j0 + NB].try_into().expect("NB columns");
        for c in 0..NB {
            for r in 0..R {
                acc[c][r] = (-x[r]).mul_add(b[c], acc[c][r]);
            }
        }
    }
    for (c, col) in acc.iter().enumerate() {
        a[(j0 + c) * ld + i0..][..R].copy_from_slice(col);
    }
}

/// The rows `i0..i0+R` of a full panel below its factored diagonal block: column `c` gets
/// `fma(−l_{j0+c, j0+k}, l_{i, j0+k}, ·)` for `k < c` in increasing `k`, then `· inv[c]`.
#[inline(always)]
fn panel_solve<const R: usize>(a: &mut [f64], ld: usize, i0: usize, j0: usize, inv: &[f64; NB]) {
    let mut x = [[0.0f64; R]; NB];
    for (c, col) in x.iter_mut().enumerate() {
        col.copy_from_slice(&a[(j0 + c) * ld + i0..][..R]);
    }
    for c in 0..NB {
        for k in 0..c {
            let l = a[(j0 + k) * ld + j0 + c];
            let (done, rest) = x.split_at_mut(c);
            for r in 0..R {
                rest[0][r] = (-l).mul_add(done[k][r], rest[0][r]);
            }
        }
        for v in x[c].iter_mut() {
            *v *= inv[c];
        }
    }
    for (c, col) in x.iter().enumerate() {
        a[(j0 + c) * ld + i0..][..R].copy_from_slice(col);
    }
}

/// `a[i, j] −= Σ_{kbeg≤k<kend} a[i, k] a[j, k]` for one entry, in increasing `k`.
#[inline(always)]
fn entry_update(a: &mut [f64], ld: usize, i: usize, j: usize, kbeg: usize, kend: usize) {
    let mut s = a[j * ld + i];
    for k in kbeg..kend {
        s = (-a[k * ld + i]).mul_add(a[k * ld + j], s);
    }
    a[j * ld + i] = s;
}

/// `a[i, j] −= Σ_{kbeg≤k<kend} a[i, k] a[j, k]` for every `j ≥ kend`, `i ≥ j` (the trailing
/// update by the outer block `kbeg..kend`), in `NB`-column strips of `R`-row register blocks;
/// each entry in increasing `k`.
#[inline(always)]
fn trailing_update<const R: usize>(a: &mut [f64], n: usize, ld: usize, kbeg: usize, kend: usize) {
    let mut j0 = kend;
    while j0 < n {
        let jb = NB.min(n - j0);
        if jb == NB {
            // Whole blocks only: the last one runs into the padding rows, which only ever
            // feed padding rows.
            let mut i0 = j0;
            while i0 < n {
                panel_block::<R>(a, ld, i0, j0, kbeg, kend);
                i0 += R;
            }
        } else {
            for c in 0..jb {
                for i in j0 + c..n {
                    entry_update(a, ld, i, j0 + c, kbeg, kend);
                }
            }
        }
        j0 += jb;
    }
}

/// Left-looking factorisation of the columns `kbeg..kend` (rows to `n`), already updated by
/// every column left of `kbeg`, in panels of [`NB`] with `R`-row register blocks; `false` at
/// a non-positive or non-finite pivot. Zeroes the strict upper triangle of these columns.
#[inline(always)]
fn factor_block<const R: usize>(
    a: &mut [f64],
    n: usize,
    ld: usize,
    kbeg: usize,
    kend: usize,
) -> bool {
    let mut j0 = kbeg;
    while j0 < kend {
        let jb = NB.min(kend - j0);
        if j0 > kbeg {
            if jb == NB {
                let mut i0 = j0;
                while i0 < n {
                    panel_block::<R>(a, ld, i0, j0, kbeg, j0);
                    i0 += R;
                }
            } else {
                for c in 0..jb {
                    for i in j0 + c..n {
                        entry_update(a, ld, i, j0 + c, kbeg, j0);
                    }
                }
            }
        }
        // The diagonal block (rows j0..j0+jb), column by column.
        let mut inv = [0.0f64; NB];
        for j in j0..j0 + jb {
            for k in j0..j {
                let ljk = a[k * ld + j];
                for i in j..j0 + jb {
                    a[j * ld + i] = (-ljk).mul_add(a[k * ld + i], a[j * ld + i]);
                }
            }
            let d = a[j * ld + j];
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let sq = d.sqrt();
            a[j * ld + j] = sq;
            let v = 1.0 / sq;
            inv[j - j0] = v;
            for i in j + 1..j0 + jb {
                a[j * ld + i] *= v;
            }
            a[j * ld..j * ld + j].fill(0.0);
        }
        // The rows below it: `l_ij = (a_ij − Σ_{j0≤k<j} l_ik l_jk) · (1/l_jj)`, whole blocks
        // of R rows (into the padding) for a full panel.
        if jb == NB {
            let mut i0 = j0 + NB;
            while i0 < n {
                panel_solve::<R>(a, ld, i0, j0, &inv);
                i0 += R;
            }
        } else {
            for i in j0 + jb..n {
                for c in 0..jb {
                    let mut x = a[(j0 + c) * ld + i];
                    for k in 0..c {
                        let l = a[(j0 + k) * ld + j0 + c];
                        x = (-l).mul_add(a[(j0 + k) * ld + i], x);
                    }
                    a[(j0 + c) * ld + i] = x * inv[c];
                }
            }
        }
        j0 += jb;
    }
    true
}

/// The two-level Cholesky: outer blocks of [`NBO`] columns, each factored left-looking by
/// [`factor_block`] (`R`-row blocks) and then subtracted from the trailing matrix by
/// [`trailing_update`] (`RT`-row blocks, a rank-`NBO` update that keeps the block's columns
/// in cache). Every entry still receives `a_ij − l_i0 l_j0 − l_i1 l_j1 − …` one fused
/// multiply-add at a time in increasing `k`, so the factor is bit-for-bit the plain column
/// algorithm's. `false` at a non-positive or non-finite pivot.
#[inline(always)]
fn cholesky_body<const R: usize, const RT: usize>(a: &mut [f64], n: usize, ld: usize) -> bool {
    // Small matrices sit in L1/L2 whole: one block (the plain panel algorithm) is faster.
    let nbo = if n <= ONE_BLOCK { n } else { NBO };
    let mut k0 = 0;
    while k0 < n {
        let k1 = (k0 + nbo).min(n);
        if !factor_block::<R>(a, n, ld, k0, k1) {
            return false;
        }
        trailing_update::<RT>(a, n, ld, k0, k1);
        k0 = k1;
    }
    true
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn cholesky_avx2(a: &mut [f64], n: usize, ld: usize) -> bool {
    cholesky_body::<8, 12>(a, n, ld)
}

/// The portable path of [`cholesky_in_place`].
fn cholesky_portable(a: &mut [f64], n: usize, ld: usize) -> bool {
    cholesky_body::<4, 4>(a, n, ld)
}

/// The leading dimension [`cholesky_in_place`] needs for `n × n` matrices: `n` rounded up to
/// a multiple of 4 plus [`PAD`] padding rows, so that every register block is whole.
pub(crate) fn padded_ld(n: usize) -> usize {
    n.div_ceil(4) * 4 + PAD
}

/// Padding rows below the matrix in every column (at least the largest row block).
const PAD: usize = 12;

/// `A = LLᵀ` in place on the lower triangle of the column-major `n × n` matrix in `a`
/// (leading dimension `ld ≥ n + 12`, e.g. [`padded_ld`], and `a.len() ≥ ld·n`; the padding
/// rows are scratch); zeroes the strict upper triangle. `false` (matrix partly overwritten)
/// when `A` is not numerically positive definite.
pub(crate) fn cholesky_in_place(a: &mut [f64], n: usize, ld: usize) -> bool {
    if n == 0 {
        return true;
    }
    assert!(ld >= n + PAD && a.len() >= ld * n, "padded matrix storage");
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: AVX2 is available on this CPU (checked at run time).
        return unsafe { cholesky_avx2(a, n, ld) };
    }
    cholesky_portable(a, n, ld)
}

/// Forward substitution `L z = y` in place (`y` becomes `z`) with the lower factor `l`
/// (column-major, leading dimension `ld`): panels of [`NB`] columns, every entry updated in
/// increasing column order.
#[inline(always)]
fn solve_body(l: &[f64], n: usize, ld: usize, y: &mut [f64]) {
    let mut j0 = 0;
    while j0 < n {
        let jb = NB.min(n - j0);
        for j in j0..j0 + jb {
            let col = &l[j * ld..j * ld + n];
            let zj = y[j] / col[j];
            y[j] = zj;
            for i in j + 1..j0 + jb {
                y[i] = (-col[i]).mul_add(zj, y[i]);
            }
        }
        let rest = j0 + jb;
        if jb == NB {
            let z: [f64; NB] = y[j0..rest].try_into().expect("NB values");
            let c0 = &l[j0 * ld..j0 * ld + n];
            let c1 = &l[(j0 + 1) * ld..(j0 + 1) * ld + n];
            let c2 = &l[(j0 + 2) * ld..(j0 + 2) * ld + n];
            let c3 = &l[(j0 + 3) * ld..(j0 + 3) * ld + n];
            for (i, v) in y.iter_mut().enumerate().take(n).skip(rest) {
                let mut s = *v;
                s = (-c0[i]).mul_add(z[0], s);
                s = (-c1[i]).mul_add(z[1], s);
                s = (-c2[i]).mul_add(z[2], s);
                s = (-c3[i]).mul_add(z[3], s);
                *v = s;
            }
        } else {
            for j in j0..rest {
                let col = &l[j * ld..j * ld + n];
                let zj = y[j];
                for i in rest..n {
                    y[i] = (-col[i]).mul_add(zj, y[i]);
                }
            }
        }
        j0 = rest;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_avx2(l: &[f64], n: usize, ld: usize, y: &mut [f64]) {
    solve_body(l, n, ld, y)
}

/// `y ← L⁻¹ y` for the lower factor of [`cholesky_in_place`] (same storage convention).
pub(crate) fn solve_lower_in_place(l: &[f64], n: usize, ld: usize, y: &mut [f64]) {
    if n == 0 {
        return;
    }
    assert!(
        ld >= n && l.len() >= ld * (n - 1) + n && y.len() >= n,
        "storage"
    );
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: AVX2 is available on this CPU (checked at run time).
        return unsafe { solve_avx2(l, n, ld, y) };
    }
    solve_body(l, n, ld, y)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The plain left-looking column Cholesky (the reference the panels must reproduce bit
    /// for bit).
    pub(crate) fn reference(a: &mut [f64], n: usize, ld: usize) -> bool {
        for j in 0..n {
            for k in 0..j {
                let ljk = a[k * ld + j];
                for i in j..n {
                    a[j * ld + i] = (-ljk).mul_add(a[k * ld + i], a[j * ld + i]);
                }
            }
            let d = a[j * ld + j];
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let sq = d.sqrt();
            a[j * ld + j] = sq;
            for i in j + 1..n {
                a[j * ld + i] *= 1.0 / sq;
            }
            for i in 0..j {
                a[j * ld + i] = 0.0;
            }
        }
        true
    }

    #[test]
    fn panels_reproduce_the_column_algorithm_bit_for_bit_on_both_paths() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut u = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for n in [1usize, 2, 3, 4, 5, 7, 8, 9, 13, 31, 64, 97, 130] {
            let ld = padded_ld(n) + n % 3;
            let b: Vec<f64> = (0..n * n).map(|_| u() - 0.5).collect();
            let mut a = vec![f64::NAN; ld * n];
            for j in 0..n {
                for i in j..n {
                    let s: f64 = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum();
                    a[j * ld + i] = s + if i == j { 0.1 } else { 0.0 };
                }
                for i in 0..j {
                    a[j * ld + i] = 0.0;
                }
            }
            let mut want = a.clone();
            assert!(reference(&mut want, n, ld));
            let mut fast = a.clone();
            assert!(cholesky_in_place(&mut fast, n, ld));
            let mut portable = a.clone();
            assert!(cholesky_portable(&mut portable, n, ld));
            for j in 0..n {
                for i in 0..n {
                    let (w, f, p) = (want[j * ld + i], fast[j * ld + i], portable[j * ld + i]);
                    assert!(w == f && w == p, "n = {n}, ({i}, {j}): {w} {f} {p}");
                }
            }
            let y: Vec<f64> = (0..n).map(|_| u() - 0.5).collect();
            let mut z = y.clone();
            solve_lower_in_place(&fast, n, ld, &mut z);
            let mut zp = y.clone();
            solve_body(&fast, n, ld, &mut zp);
            let mut zr = y.clone();
            for j in 0..n {
                zr[j] /= want[j * ld + j];
                for i in j + 1..n {
                    zr[i] = (-want[j * ld + i]).mul_add(zr[j], zr[i]);
                }
            }
            assert!(z == zr && zp == zr, "n = {n}: solve");
        }
    }

    /// xorshift uniforms on `[0, 1)` from `seed`.
    fn uniforms(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Column-major lower triangle (leading dimension `ld`) of a leaf-like Gram: the additive
    /// Laplace kernel of two groups on 3-D points with random integer rates, plus `σ² = 0.01`
    /// on the diagonal. The strict upper triangle holds `upper`, the padding rows `pad`.
    fn leaf_gram(
        n: usize,
        ld: usize,
        upper: f64,
        pad: f64,
        u: &mut impl FnMut() -> f64,
    ) -> Vec<f64> {
        let x: Vec<f64> = (0..3 * n).map(|_| u()).collect();
        let k: Vec<f64> = (0..3).map(|_| (1.0 + 9.0 * u()).floor()).collect();
        let mut a = vec![pad; ld * n];
        for j in 0..n {
            for i in 0..n {
                a[j * ld + i] = if i < j {
                    upper
                } else {
                    let d = |t: usize| k[t] * (x[3 * i + t] - x[3 * j + t]).abs();
                    0.5 * ((-d(0)).exp() + (-(d(1) + d(2))).exp()) + if i == j { 0.01 } else { 0.0 }
                };
            }
        }
        a
    }

    /// The lower factor (leading dimension `ld`) agrees with the reference's bit for bit and
    /// its strict upper triangle is zero.
    fn assert_same_factor(got: &[f64], want: &[f64], n: usize, ld: usize, what: &str) {
        for j in 0..n {
            for i in 0..n {
                let (g, w) = (got[j * ld + i], want[j * ld + i]);
                assert!(
                    g.to_bits() == w.to_bits(),
                    "{what}, n = {n}, ({i}, {j}): {g} vs {w}"
                );
            }
        }
    }

    #[test]
    fn two_level_blocking_matches_the_column_algorithm_at_every_order_up_to_260_and_beyond() {
        // Every order 1..=260 covers each remainder of the panel (4), row-block (8, 12) and
        // outer-block (48) widths on both sides of the one-block limit; a few larger orders
        // run several outer blocks. Both paths, bit for bit, and within 1e-12 of faer.
        let mut u = uniforms(0x5851_f42d_4c95_7f2d);
        let sizes: Vec<usize> = (1..=260).chain([301, 389, 450]).collect();
        for n in sizes {
            let ld = padded_ld(n) + n % 5;
            let a = leaf_gram(n, ld, 0.0, f64::NAN, &mut u);
            let mut want = a.clone();
            assert!(reference(&mut want, n, ld), "n = {n}: reference");
            let mut fast = a.clone();
            assert!(cholesky_in_place(&mut fast, n, ld));
            assert_same_factor(&fast, &want, n, ld, "dispatched");
            let mut portable = a.clone();
            assert!(cholesky_portable(&mut portable, n, ld));
            assert_same_factor(&portable, &want, n, ld, "portable");
            if n % 37 == 0 || n > 256 {
                let packed: Vec<f64> = (0..n * n).map(|t| a[(t / n) * ld + t % n]).collect();
                let lf = faer_factor(&packed, n).expect("faer");
                let lmax = (0..n).map(|i| lf[(i, i)]).fold(0.0, f64::max);
                for j in 0..n {
                    for i in j..n {
                        let d = (fast[j * ld + i] - lf[(i, j)]).abs();
                        assert!(d <= 1e-12 * lmax, "n = {n} ({i}, {j}): {d:e} vs faer");
                    }
                }
            }
            // The solve with this factor against plain forward substitution.
            let y: Vec<f64> = (0..n).map(|_| u() - 0.5).collect();
            let mut z = y.clone();
            solve_lower_in_place(&fast, n, ld, &mut z);
            let mut zp = y.clone();
            solve_body(&fast, n, ld, &mut zp);
            let mut zr = y;
            for j in 0..n {
                zr[j] /= want[j * ld + j];
                for i in j + 1..n {
                    zr[i] = (-want[j * ld + i]).mul_add(zr[j], zr[i]);
                }
            }
            assert!(z == zr && zp == zr, "n = {n}: solve");
        }
    }

    #[test]
    fn the_strict_upper_triangle_and_the_padding_rows_are_ignored() {
        let mut u = uniforms(0x1405_7b7e_f767_814f);
        for n in [5usize, 47, 129, 150, 203, 300] {
            let ld = padded_ld(n) + 3;
            let clean = leaf_gram(n, ld, 0.0, 0.0, &mut u);
            let mut want = clean.clone();
            assert!(reference(&mut want, n, ld));
            for (upper, pad) in [(f64::NAN, f64::NAN), (1e300, -1e300), (f64::INFINITY, 7.0)] {
                let mut a = clean.clone();
                for j in 0..n {
                    a[j * ld..j * ld + j].fill(upper);
                    a[j * ld + n..(j + 1) * ld].fill(pad);
                }
                for path in [cholesky_in_place, cholesky_portable] {
                    let mut got = a.clone();
                    assert!(path(&mut got, n, ld), "n = {n}: {upper} / {pad}");
                    assert_same_factor(&got, &want, n, ld, "garbage outside the lower triangle");
                }
            }
        }
    }

    #[test]
    fn a_bad_pivot_or_nan_in_a_late_outer_block_fails_on_both_paths() {
        let mut u = uniforms(0x2127_599b_f432_5c37);
        for n in [130usize, 200, 301] {
            let ld = padded_ld(n);
            let a = leaf_gram(n, ld, 0.0, 0.0, &mut u);
            let mut l = a.clone();
            assert!(reference(&mut l, n, ld));
            // Pivots inside and at the edges of outer blocks (NBO = 48) and the last one.
            for p in [47usize, 48, 49, 100, 127, n - 1] {
                // a_pp set just below Σ_k l_pk² makes the pivot −1e-3: not positive definite.
                let schur: f64 = (0..p).map(|k| l[k * ld + p].powi(2)).sum();
                let mut bad = a.clone();
                bad[p * ld + p] = schur - 1e-3;
                assert!(
                    !reference(&mut bad.clone(), n, ld),
                    "n = {n}, p = {p}: reference"
                );
                for path in [cholesky_in_place, cholesky_portable] {
                    assert!(!path(&mut bad.clone(), n, ld), "n = {n}, p = {p}: not PD");
                }
                // A NaN below the diagonal (row p, an early column) reaches pivot p.
                let mut nan = a.clone();
                nan[3 * ld + p] = f64::NAN;
                for path in [cholesky_in_place, cholesky_portable] {
                    assert!(!path(&mut nan.clone(), n, ld), "n = {n}, p = {p}: NaN");
                }
            }
        }
    }

    /// [`cholesky_in_place`] of the `n × n` matrix `a` (leading dimension `n`) through padded
    /// storage; the factor with leading dimension `n`, `None` if not positive definite.
    fn ours(a: &[f64], n: usize) -> Option<Vec<f64>> {
        let ld = padded_ld(n);
        let mut p = vec![f64::NAN; ld * n];
        for j in 0..n {
            p[j * ld..j * ld + n].copy_from_slice(&a[j * n..(j + 1) * n]);
        }
        if !cholesky_in_place(&mut p, n, ld) {
            return None;
        }
        Some((0..n * n).map(|t| p[(t / n) * ld + t % n]).collect())
    }

    /// faer's Cholesky of the lower triangle of the packed `a` (`None`: not positive definite).
    fn faer_factor(a: &[f64], n: usize) -> Option<faer::Mat<f64>> {
        use faer::dyn_stack::{MemBuffer, MemStack};
        use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
        let mut m = faer::Mat::from_fn(n, n, |i, j| if i >= j { a[j * n + i] } else { 0.0 });
        let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(
            n,
            faer::Par::Seq,
            Default::default(),
        ));
        cholesky_in_place(
            m.as_mut(),
            Default::default(),
            faer::Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .ok()?;
        Some(m)
    }

    /// `max |(LLᵀ − A)_ij| / max |A_ij|` over the lower triangle.
    fn backward_error(l: &[f64], a: &[f64], n: usize) -> f64 {
        let mut err = 0.0f64;
        let mut scale = 0.0f64;
        for j in 0..n {
            for i in j..n {
                let s: f64 = (0..=j).map(|k| l[k * n + i] * l[k * n + j]).sum();
                err = err.max((s - a[j * n + i]).abs());
                scale = scale.max(a[j * n + i].abs());
            }
        }
        err / scale
    }

    /// Packed lower triangle of `exp(−k|x_i − x_j|) + noise·I` on sorted 1-D points: a Laplace
    /// Gram as the leaf sampler builds it, ill-conditioned for close points and tiny noise.
    fn laplace_gram(n: usize, k: f64, noise: f64, u: &mut impl FnMut() -> f64) -> Vec<f64> {
        let mut x: Vec<f64> = (0..n).map(|_| u()).collect();
        x.sort_by(f64::total_cmp);
        let mut a = vec![0.0; n * n];
        for j in 0..n {
            for i in j..n {
                a[j * n + i] = (-k * (x[i] - x[j]).abs()).exp() + if i == j { noise } else { 0.0 };
            }
        }
        a
    }

    #[test]
    fn agrees_with_faer_on_spd_and_ill_conditioned_matrices_and_fails_where_it_fails() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut u = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let eps = f64::EPSILON;
        for n in [1usize, 3, 4, 6, 11, 48, 100, 150, 200, 256] {
            // Well conditioned: BBᵀ/n + 0.1 I. Factors agree entrywise.
            let b: Vec<f64> = (0..n * n).map(|_| u() - 0.5).collect();
            let mut a = vec![0.0; n * n];
            for j in 0..n {
                for i in j..n {
                    let s: f64 = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum();
                    a[j * n + i] = s / n as f64 + if i == j { 0.1 } else { 0.0 };
                }
            }
            let l = ours(&a, n).expect("SPD");
            let lf = faer_factor(&a, n).expect("faer factors an SPD matrix");
            let lmax = (0..n).map(|i| lf[(i, i)]).fold(0.0, f64::max);
            for j in 0..n {
                for i in j..n {
                    let d = (l[j * n + i] - lf[(i, j)]).abs();
                    assert!(
                        d <= 1e3 * n as f64 * eps * lmax,
                        "n = {n} ({i}, {j}): {d:e}"
                    );
                }
                assert!(
                    l[j * n..j * n + j].iter().all(|&v| v == 0.0),
                    "upper zeroed"
                );
            }
            // The solve against faer's.
            let y: Vec<f64> = (0..n).map(|_| u() - 0.5).collect();
            let mut z = y.clone();
            solve_lower_in_place(&l, n, n, &mut z);
            let mut zf = faer::Mat::from_fn(n, 1, |i, _| y[i]);
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                lf.as_ref(),
                zf.as_mut(),
                faer::Par::Seq,
            );
            let zmax = (0..n).map(|i| zf[(i, 0)].abs()).fold(0.0, f64::max);
            for i in 0..n {
                assert!((z[i] - zf[(i, 0)]).abs() <= 1e4 * n as f64 * eps * zmax.max(1.0));
            }
            // Ill-conditioned Laplace Grams (condition numbers up to ~1e10): both succeed and
            // are backward stable.
            for (k, noise) in [(2.0, 1e-6), (1.0, 1e-10)] {
                let a = laplace_gram(n, k, noise, &mut u);
                let l = ours(&a, n).expect("an ill-conditioned SPD matrix still factors");
                let lf = faer_factor(&a, n).expect("faer");
                let packed_faer: Vec<f64> = (0..n * n).map(|t| lf[(t % n, t / n)]).collect();
                let (ours, theirs) = (
                    backward_error(&l, &a, n),
                    backward_error(&packed_faer, &a, n),
                );
                assert!(
                    ours <= 50.0 * n as f64 * eps,
                    "n = {n}: backward error {ours:e}"
                );
                assert!(
                    ours <= 10.0 * theirs.max(n as f64 * eps),
                    "{ours:e} vs faer {theirs:e}"
                );
            }
            // Not positive definite at the last pivot (a tail row of the last panel): the
            // Gram above with its last diagonal entry lowered below the Schur complement.
            let mut a = laplace_gram(n, 3.0, 1e-3, &mut u);
            if n > 1 {
                a[(n - 1) * n + n - 1] = 0.5 * a[(n - 2) * n + n - 1].powi(2);
                assert!(ours(&a, n).is_none(), "n = {n}: not PD");
                assert!(faer_factor(&a, n).is_none(), "faer agrees it is not PD");
            }
            // Indefinite (I − 2uuᵀ/|u|², eigenvalue −1), zero and NaN matrices fail.
            let v: Vec<f64> = (0..n).map(|_| u() + 0.1).collect();
            let vv: f64 = v.iter().map(|t| t * t).sum();
            let mut h = vec![0.0; n * n];
            for j in 0..n {
                for i in j..n {
                    h[j * n + i] = f64::from(u8::from(i == j)) - 2.0 * v[i] * v[j] / vv;
                }
            }
            assert!(ours(&h, n).is_none(), "n = {n}: indefinite");
            assert!(faer_factor(&h, n).is_none());
            assert!(ours(&vec![0.0; n * n], n).is_none());
            let mut nan = a;
            nan[n - 1] = f64::NAN;
            nan[(n - 1) * n + n - 1] = f64::NAN;
            assert!(ours(&nan, n).is_none(), "n = {n}: NaN");
        }
    }
}
