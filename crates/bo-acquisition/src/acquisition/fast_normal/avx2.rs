use super::{PairTable, BLOCK, H, N_CELLS, TABLE_HI, TABLE_LO, W};
use std::arch::x86_64::*;

/// Both functions of `table` (`MASK = 3`; the first alone `1`, the second alone `2`, the
/// other slot left zero) at the four `u` if all lie in `[−30, 8)`. Coefficients: one
/// broadcast per coefficient when the four share a cell (the common case: the samples of
/// one candidate are close), a gather otherwise.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn eval4<const MASK: u8>(table: &PairTable, u: __m256d) -> Option<[__m256d; 2]> {
    let lo = _mm256_set1_pd(TABLE_LO);
    let inside = _mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GE_OQ>(u, lo),
        _mm256_cmp_pd::<_CMP_LT_OQ>(u, _mm256_set1_pd(TABLE_HI)),
    );
    if _mm256_movemask_pd(inside) != 0xF {
        return None;
    }
    // The cell index (truncation, then at most N_CELLS − 1), centre and local variable,
    // as `locate`.
    let x = _mm256_mul_pd(_mm256_sub_pd(u, lo), _mm256_set1_pd(1.0 / H));
    let i = _mm256_min_pd(
        _mm256_round_pd::<{ _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC }>(x),
        _mm256_set1_pd((N_CELLS - 1) as f64),
    );
    let c = _mm256_add_pd(
        lo,
        _mm256_mul_pd(_mm256_add_pd(i, _mm256_set1_pd(0.5)), _mm256_set1_pd(H)),
    );
    let t = _mm256_mul_pd(_mm256_sub_pd(u, c), _mm256_set1_pd(2.0 / H));
    let t2 = _mm256_mul_pd(t, t);
    let t4 = _mm256_mul_pd(t2, t2);
    let t8 = _mm256_mul_pd(t4, t4);
    let base = table.coefs.as_ptr() as *const f64;
    let same = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_EQ_OQ>(
        i,
        _mm256_permute4x64_pd::<0>(i),
    )) == 0xF;
    let mut out = [_mm256_setzero_pd(); 2];
    for (comp, slot) in out.iter_mut().enumerate() {
        if MASK & (1 << comp) == 0 {
            continue;
        }
        let mut a = [_mm256_setzero_pd(); W];
        if same {
            let row = base.add(_mm256_cvtsd_f64(i) as usize * W * 2 + comp);
            for (k, ak) in a.iter_mut().enumerate() {
                *ak = _mm256_broadcast_sd(&*row.add(2 * k));
            }
        } else {
            // Four rows, loaded lane by lane (faster than a hardware gather on the CPUs
            // measured).
            let mut cells = [0.0f64; 4];
            _mm256_storeu_pd(cells.as_mut_ptr(), i);
            let rows = cells.map(|c| base.add(c as usize * W * 2 + comp));
            for (k, ak) in a.iter_mut().enumerate() {
                *ak = _mm256_set_pd(
                    *rows[3].add(2 * k),
                    *rows[2].add(2 * k),
                    *rows[1].add(2 * k),
                    *rows[0].add(2 * k),
                );
            }
        }
        // Estrin, as the scalar `estrin`.
        let q = |k: usize| _mm256_add_pd(a[k], _mm256_mul_pd(a[k + 1], t));
        let r0 = _mm256_add_pd(q(0), _mm256_mul_pd(q(2), t2));
        let r1 = _mm256_add_pd(q(4), _mm256_mul_pd(q(6), t2));
        let r2 = _mm256_add_pd(q(8), _mm256_mul_pd(q(10), t2));
        let s0 = _mm256_add_pd(r0, _mm256_mul_pd(r1, t4));
        let s1 = _mm256_add_pd(r2, _mm256_mul_pd(a[12], t4));
        *slot = _mm256_add_pd(s0, _mm256_mul_pd(s1, t8));
    }
    Some(out)
}

/// [`super::fill_g`] with AVX2.
///
/// # Safety
/// The CPU must support AVX2; `out` at least as long as `ys`.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn fill_g(
    table: &PairTable,
    ys: &[f64],
    mean: f64,
    inv_sd: f64,
    out: &mut [f64],
) {
    let n = ys.len().min(out.len());
    let (m, s) = (_mm256_set1_pd(mean), _mm256_set1_pd(inv_sd));
    let mut j = 0;
    while j + 4 <= n {
        let u = _mm256_mul_pd(_mm256_sub_pd(_mm256_loadu_pd(ys.as_ptr().add(j)), m), s);
        match eval4::<1>(table, u) {
            Some([g, _]) => _mm256_storeu_pd(out.as_mut_ptr().add(j), g),
            None => super::fill_g_scalar(&ys[j..j + 4], mean, inv_sd, &mut out[j..j + 4]),
        }
        j += 4;
    }
    super::fill_g_scalar(&ys[j..n], mean, inv_sd, &mut out[j..n]);
}

/// [`super::log_cdf_sum`] with AVX2 (`table` the `(r, log Ψ)` table).
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn log_cdf_sum(table: &PairTable, z: f64, ms: &[f64], ss: &[f64]) -> f64 {
    let n = ms.len().min(ss.len());
    let zv = _mm256_set1_pd(z);
    let mut buf = [0.0; BLOCK];
    let mut total = -0.0;
    let mut start = 0;
    while start < n {
        let len = BLOCK.min(n - start);
        let (m, s) = (&ms[start..start + len], &ss[start..start + len]);
        let mut j = 0;
        while j + 4 <= len {
            let sv = _mm256_loadu_pd(s.as_ptr().add(j));
            let u = _mm256_div_pd(_mm256_sub_pd(zv, _mm256_loadu_pd(m.as_ptr().add(j))), sv);
            match eval4::<2>(table, u) {
                Some([_, l]) => _mm256_storeu_pd(buf.as_mut_ptr().add(j), l),
                None => {
                    for k in j..j + 4 {
                        buf[k] = super::super::fast_log_norm_cdf((z - m[k]) / s[k]);
                    }
                }
            }
            j += 4;
        }
        for k in j..len {
            buf[k] = super::super::fast_log_norm_cdf((z - m[k]) / s[k]);
        }
        for &l in &buf[..len] {
            total += l;
        }
        start += len;
    }
    total
}

/// [`super::log_cdf_and_slope_sum`] with AVX2 (`table` the `(r, log Ψ)` table).
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn log_cdf_and_slope_sum(
    table: &PairTable,
    z: f64,
    ms: &[f64],
    ss: &[f64],
) -> (f64, f64) {
    let n = ms.len().min(ss.len());
    let zv = _mm256_set1_pd(z);
    let mut lb = [0.0; BLOCK];
    let mut rb = [0.0; BLOCK];
    let (mut lf, mut sl) = (0.0, 0.0);
    let mut start = 0;
    while start < n {
        let len = BLOCK.min(n - start);
        let (m, s) = (&ms[start..start + len], &ss[start..start + len]);
        let mut j = 0;
        while j + 4 <= len {
            let sv = _mm256_loadu_pd(s.as_ptr().add(j));
            let u = _mm256_div_pd(_mm256_sub_pd(zv, _mm256_loadu_pd(m.as_ptr().add(j))), sv);
            match eval4::<3>(table, u) {
                Some([r, l]) => {
                    _mm256_storeu_pd(lb.as_mut_ptr().add(j), l);
                    _mm256_storeu_pd(rb.as_mut_ptr().add(j), _mm256_div_pd(r, sv));
                }
                None => {
                    for k in j..j + 4 {
                        let (r, l) = super::super::fast_mills_and_log_cdf((z - m[k]) / s[k]);
                        (lb[k], rb[k]) = (l, r / s[k]);
                    }
                }
            }
            j += 4;
        }
        for k in j..len {
            let (r, l) = super::super::fast_mills_and_log_cdf((z - m[k]) / s[k]);
            (lb[k], rb[k]) = (l, r / s[k]);
        }
        for k in 0..len {
            lf += lb[k];
            sl += rb[k];
        }
        start += len;
    }
    (lf, sl)
}

/// [`super::fill_g_div`] with AVX2 (`table` the `(g, g')` table).
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn fill_g_div<const DIV: bool>(
    table: &PairTable,
    z: f64,
    ms: &[f64],
    ss: &[f64],
    out: &mut [f64],
) {
    let n = ms.len().min(ss.len()).min(out.len());
    let zv = _mm256_set1_pd(z);
    let mut j = 0;
    while j + 4 <= n {
        let sv = _mm256_loadu_pd(ss.as_ptr().add(j));
        let d = _mm256_sub_pd(zv, _mm256_loadu_pd(ms.as_ptr().add(j)));
        let u = if DIV {
            _mm256_div_pd(d, sv)
        } else {
            _mm256_mul_pd(d, sv)
        };
        match eval4::<1>(table, u) {
            Some([g, _]) => _mm256_storeu_pd(out.as_mut_ptr().add(j), g),
            None => {
                super::fill_g_div_scalar::<DIV>(z, &ms[j..j + 4], &ss[j..j + 4], &mut out[j..j + 4])
            }
        }
        j += 4;
    }
    super::fill_g_div_scalar::<DIV>(z, &ms[j..n], &ss[j..n], &mut out[j..n]);
}

/// [`super::fill_score`] with AVX2.
///
/// # Safety
/// The CPU must support AVX2; `g`, `a`, `b` at least as long as `ys`.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn fill_score(
    table: &PairTable,
    ys: &[f64],
    mean: f64,
    sd: f64,
    g: &mut [f64],
    a: &mut [f64],
    b: &mut [f64],
) {
    let n = ys.len().min(g.len()).min(a.len()).min(b.len());
    let (m, s) = (_mm256_set1_pd(mean), _mm256_set1_pd(sd));
    let mut j = 0;
    while j + 4 <= n {
        let gamma = _mm256_div_pd(_mm256_sub_pd(_mm256_loadu_pd(ys.as_ptr().add(j)), m), s);
        match eval4::<3>(table, gamma) {
            Some([gv, gp]) => {
                _mm256_storeu_pd(g.as_mut_ptr().add(j), gv);
                _mm256_storeu_pd(a.as_mut_ptr().add(j), _mm256_div_pd(gp, s));
                let gg = _mm256_mul_pd(gp, gamma);
                _mm256_storeu_pd(b.as_mut_ptr().add(j), _mm256_div_pd(gg, s));
            }
            None => super::fill_score_scalar(
                &ys[j..j + 4],
                mean,
                sd,
                &mut g[j..j + 4],
                &mut a[j..j + 4],
                &mut b[j..j + 4],
            ),
        }
        j += 4;
    }
    super::fill_score_scalar(
        &ys[j..n],
        mean,
        sd,
        &mut g[j..n],
        &mut a[j..n],
        &mut b[j..n],
    );
}
