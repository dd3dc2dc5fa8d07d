//! Shared machinery for the stationary ARD kernels whose value depends only on the scaled
//! distance `r² = Σ_j (a_j − b_j)² / ℓ_j²` (SE-ARD and Matérn-ARD).
//!
//! Each such kernel is `k = s² f(r)` for a unit profile `f`. Writing `g(r) = −f'(r) / r` (finite
//! at `r = 0` for all profiles used here), the chain rule gives
//! `∂k/∂a_j = −s² g(r) (a_j − b_j) / ℓ_j²` and `∂k/∂log ℓ_j = s² g(r) (a_j − b_j)² / ℓ_j²`,
//! with `∂k/∂log s² = k`. This is what lets one matrix-form gradient contraction serve all of
//! them (the ML-II hot path, thesis ch. 6 §1.3). The fused pairwise contraction also serves
//! the product Laplace kernel, whose exponent is the L1 analogue `Σ_j λ_j |a_j − b_j|`.

use crate::vexp::exp_in_place;
use faer::linalg::matmul::matmul;
use faer::prelude::ReborrowMut;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use serde::Deserialize;

/// The serialised form of an ARD kernel (`signal_var`, `lengthscales`, optional `bounds`),
/// deserialised first and then validated by the kernel's constructor (`serde(try_from)`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ArdSpec {
    pub signal_var: f64,
    pub lengthscales: Vec<f64>,
    #[serde(default)]
    pub bounds: Option<Vec<(f64, f64)>>,
}

/// A unit radial profile `f(r)` with `g(r) = −f'(r)/r`, written as `f = P(r) e^{a(r²)}` so that
/// the exponentials of a whole column of pairs can be taken at once ([`crate::vexp`]): the hot
/// loops first write `a(r²)` for a block of pairs, exponentiate the block, then finish each
/// pair with [`Profile::with_exp`]. The profiles are zero-sized types so that the loops
/// inline them.
pub(crate) trait Profile: Copy {
    /// The exponent `a(r²)` (`≤ 0`).
    fn exponent(self, r2: f64) -> f64;
    /// `(f(r), g(r))` from `r²` and `e = exp(a(r²))`.
    fn with_exp(self, r2: f64, e: f64) -> (f64, f64);
    /// `(f(r), g(r))` for one pair (the standard library's `exp`).
    #[inline]
    fn eval(self, r2: f64) -> (f64, f64) {
        self.with_exp(r2, self.exponent(r2).exp())
    }
}

/// Squared-exponential profile: `f = exp(−r²/2)`, `g = f`.
#[derive(Clone, Copy)]
pub(crate) struct SeProfile;

impl Profile for SeProfile {
    #[inline(always)]
    fn exponent(self, r2: f64) -> f64 {
        -0.5 * r2
    }
    #[inline(always)]
    fn with_exp(self, _r2: f64, e: f64) -> (f64, f64) {
        (e, e)
    }
}

/// Matérn ν = 3/2 profile: `f = (1 + √3 r) e^{−√3 r}`, `g = 3 e^{−√3 r}`.
#[derive(Clone, Copy)]
pub(crate) struct Matern32Profile;

impl Profile for Matern32Profile {
    #[inline(always)]
    fn exponent(self, r2: f64) -> f64 {
        -(3.0 * r2).sqrt()
    }
    #[inline(always)]
    fn with_exp(self, r2: f64, e: f64) -> (f64, f64) {
        ((1.0 + (3.0 * r2).sqrt()) * e, 3.0 * e)
    }
}

/// Matérn ν = 5/2 profile: `f = (1 + √5 r + 5r²/3) e^{−√5 r}`, `g = (5/3)(1 + √5 r) e^{−√5 r}`.
#[derive(Clone, Copy)]
pub(crate) struct Matern52Profile;

impl Profile for Matern52Profile {
    #[inline(always)]
    fn exponent(self, r2: f64) -> f64 {
        -(5.0 * r2).sqrt()
    }
    #[inline(always)]
    fn with_exp(self, r2: f64, e: f64) -> (f64, f64) {
        let sr = (5.0 * r2).sqrt();
        ((1.0 + sr + 5.0 * r2 / 3.0) * e, 5.0 / 3.0 * (1.0 + sr) * e)
    }
}

/// The product Laplace kernel's profile in the L1 distance `r₁ = Σ_j λ_j |Δ_j|` (the argument
/// takes the place of `r²`): `f = e^{−r₁}`, and `g = −f` so that the fused contraction's
/// `s² g(r) δ_j` is `∂k/∂log λ_j = −k λ_j |Δ_j|`.
#[derive(Clone, Copy)]
pub(crate) struct L1Profile;

impl Profile for L1Profile {
    #[inline(always)]
    fn exponent(self, r1: f64) -> f64 {
        -r1
    }
    #[inline(always)]
    fn with_exp(self, _r1: f64, e: f64) -> (f64, f64) {
        (e, -e)
    }
}

/// `r² = Σ_j ((a_j − b_j)/ℓ_j)²` for one pair.
#[inline]
pub(crate) fn scaled_sqdist(a: &[f64], b: &[f64], lengthscales: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(lengthscales)
        .map(|((x, y), l)| {
            let r = (x - y) / l;
            r * r
        })
        .sum()
}

/// Column means of the union of the rows of `a` and `b` (the centre used before the GEMM form:
/// differences are unchanged by a common shift, while the cancellation error of
/// `‖u‖² + ‖v‖² − 2uᵀv` scales with `‖u‖²`).
fn common_centre(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Vec<f64> {
    let n = (a.nrows() + b.nrows()).max(1) as f64;
    (0..a.ncols())
        .map(|j| {
            let sa: f64 = (0..a.nrows()).map(|i| a[(i, j)]).sum();
            let sb: f64 = (0..b.nrows()).map(|i| b[(i, j)]).sum();
            (sa + sb) / n
        })
        .collect()
}

/// Rows of `x`, shifted by `centre` and divided by the lengthscales.
fn scaled_centred(x: MatRef<'_, f64>, centre: &[f64], lengthscales: &[f64]) -> Mat<f64> {
    Mat::from_fn(x.nrows(), x.ncols(), |i, j| {
        (x[(i, j)] - centre[j]) / lengthscales[j]
    })
}

fn row_sqnorms(s: &Mat<f64>) -> Vec<f64> {
    (0..s.nrows())
        .map(|i| (0..s.ncols()).map(|j| s[(i, j)] * s[(i, j)]).sum())
        .collect()
}

/// The columns of a matrix as slices, copying it into `storage` first if its columns are not
/// contiguous.
fn columns<'a>(x: MatRef<'a, f64>, storage: &'a mut Option<Mat<f64>>) -> Vec<&'a [f64]> {
    let cm = match x.try_as_col_major() {
        Some(cm) => cm,
        None => storage
            .insert(x.to_owned())
            .as_ref()
            .try_as_col_major()
            .expect("an owned faer matrix has unit row stride"),
    };
    (0..cm.ncols()).map(|j| cm.col(j).as_slice()).collect()
}

/// Clears the upper halves of the AVX registers after a faer GEMM.
///
/// faer's x86 micro-kernels (AVX2/AVX-512) return with the upper register state dirty; until
/// something executes `vzeroupper`, every SSE instruction of the (baseline-x86-64) code that
/// follows, including libm's `exp`, pays a false-dependency penalty. Measured here: the
/// elementwise profile loop after a 500×6×500 GEMM ran 3–4× slower without this call.
#[inline]
pub(crate) fn clear_avx_upper_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: AVX support was checked at run time, and `vzeroupper` only zeroes the
            // upper halves of ymm0–15, which hold no live values in this non-AVX function.
            unsafe { std::arch::x86_64::_mm256_zeroupper() }
        }
    }
}

/// `−2 u vᵀ` for the scaled, centred point sets (sequential GEMM: with `k = d` small it is
/// memory-bound, far cheaper than the elementwise profile, and deterministic).
fn minus_two_gram(u: &Mat<f64>, v: &Mat<f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(u.nrows(), v.nrows());
    matmul(
        out.as_mut(),
        Accum::Replace,
        u.as_ref(),
        v.as_ref().transpose(),
        -2.0,
        Par::Seq,
    );
    clear_avx_upper_state();
    out
}

/// `out[i, j] = s² f(r(a_i, b_j))`: the GEMM-form cross-covariance of a radial kernel, with
/// `r² = ‖u_i‖² + ‖v_j‖² − 2 u_iᵀ v_j` on centred, lengthscale-scaled points, clamped at 0
/// (rounding can make it slightly negative).
pub(crate) fn radial_cross(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    lengthscales: &[f64],
    signal_var: f64,
    profile: impl Profile,
    mut out: MatMut<'_, f64>,
) {
    let centre = common_centre(a, b);
    let (sa, sb) = (
        scaled_centred(a, &centre, lengthscales),
        scaled_centred(b, &centre, lengthscales),
    );
    let (na, nb) = (row_sqnorms(&sa), row_sqnorms(&sb));
    let finish = |mut o: MatMut<'_, f64>| {
        matmul(
            o.rb_mut(),
            Accum::Replace,
            sa.as_ref(),
            sb.as_ref().transpose(),
            -2.0,
            Par::Seq,
        );
        clear_avx_upper_state();
        let mut o = o
            .try_as_col_major_mut()
            .expect("finish is only called on column-major storage");
        // Per column: r² in place, then the exponent, one vectorised exp, then the profile;
        // `r2` keeps r² for the profiles that need it after the exp.
        let mut r2 = vec![0.0; na.len()];
        for (j, &nb_j) in nb.iter().enumerate() {
            let col = o.rb_mut().col_mut(j).as_slice_mut();
            for ((v, r), &na_i) in col.iter_mut().zip(&mut r2).zip(&na) {
                *r = (*v + na_i + nb_j).max(0.0);
                *v = profile.exponent(*r);
            }
            exp_in_place(col);
            for (v, &r) in col.iter_mut().zip(&r2) {
                *v = signal_var * profile.with_exp(r, *v).0;
            }
        }
    };
    if out.rb_mut().try_as_col_major_mut().is_some() {
        finish(out);
    } else {
        let mut tmp = Mat::<f64>::zeros(out.nrows(), out.ncols());
        finish(tmp.as_mut());
        out.copy_from(&tmp);
    }
}

/// From this input dimension on, the contraction uses the GEMM form; below it, a fused
/// pairwise loop. Timed at n = 500 (2-core x86-64, AVX-512): the two tie for d ≤ 12 (≈1.5 ms
/// at d = 6, against ≈3 ms at opt-level 3 and ≈10 ms at opt-level 1 for the trait's per-pair
/// default), and the GEMM form wins from d ≈ 20 (2.3 ms vs 3.5 ms; 8 ms vs 13–24 ms at d = 50).
/// The fused loop is kept for small d because it needs no n×n buffers and has no
/// cancellation.
const GEMM_CONTRACT_MIN_DIM: usize = 16;

/// `Σ_ik w_ik ∂K_ik/∂ξ_p` for `ξ = [log s², log ℓ_1..ℓ_d]` in O(n² d), the ML-II hot path
/// (ch. 6 §1.3).
///
/// Every `∂K_ik/∂ξ_p` is symmetric in `(i, k)`, so only the symmetric part `S = ½(W + Wᵀ)`
/// matters, and only pairs `i ≥ k` are visited (one profile evaluation per pair). With
/// `M = S ⊙ (s² g(R))` the entries are `Σ S ⊙ K` for `log s²` and
/// `Σ_ik M_ik (z_ij − z_kj)²` for `log ℓ_j`, `z_ij = x_ij/ℓ_j`. For small `d` this is summed
/// directly in one fused pass; for larger `d` by the contract's matrix form
/// `2 Σ_i z_ij² (M1)_i − 2 z_jᵀ M z_j` on centred points, with `R` and `MZ` from GEMMs.
pub(crate) fn radial_grad_contract(
    x: MatRef<'_, f64>,
    w: MatRef<'_, f64>,
    lengthscales: &[f64],
    signal_var: f64,
    profile: impl Profile,
) -> Vec<f64> {
    // The caller has typically just run faer kernels (K⁻¹ for W); see clear_avx_upper_state.
    clear_avx_upper_state();
    let mut w_storage = None;
    let wc = columns(w, &mut w_storage);
    if x.ncols() < GEMM_CONTRACT_MIN_DIM {
        let inv: Vec<f64> = lengthscales.iter().map(|l| 1.0 / l).collect();
        contract_fused::<false>(x, &wc, &inv, signal_var, profile)
    } else {
        contract_gemm(x, &wc, lengthscales, signal_var, profile)
    }
}

/// The same contraction for the product Laplace kernel `s² exp(−Σ_j λ_j |x_j − x'_j|)`
/// (ch. 8 §1.4): `ξ = [log s², log λ_1..λ_d]`, `∂k/∂log λ_j = −k λ_j |Δ_j|`, summed by the
/// fused pairwise loop (`|·|` has no matrix-product form).
pub(crate) fn l1_grad_contract(
    x: MatRef<'_, f64>,
    w: MatRef<'_, f64>,
    rates: &[f64],
    signal_var: f64,
) -> Vec<f64> {
    clear_avx_upper_state();
    let mut w_storage = None;
    let wc = columns(w, &mut w_storage);
    contract_fused::<true>(x, &wc, rates, signal_var, L1Profile)
}

/// Width of the chunks the fused loop works in (the scaled points are zero-padded to a
/// multiple of it, so the inner loops have a fixed trip count and vectorise).
const LANES: usize = 4;

/// The direct form on `z_ij = x_ij · scale_j`: per pair `i ≥ k`, per-dimension distances
/// `δ_j = (z_ij − z_kj)²` (or `|z_ij − z_kj|` when `L1`), `r = Σ_j δ_j`, `(f, g)` from the profile,
/// then `acc_0 += S_ik s² f` and `acc_j += S_ik s² g δ_j`. O(n d) memory.
fn contract_fused<const L1: bool>(
    x: MatRef<'_, f64>,
    wc: &[&[f64]],
    scale: &[f64],
    signal_var: f64,
    profile: impl Profile,
) -> Vec<f64> {
    let (n, d) = (x.nrows(), x.ncols());
    let dp = d.div_ceil(LANES).max(1) * LANES;
    let mut z = vec![0.0; n * dp];
    for (i, zi) in z.chunks_exact_mut(dp).enumerate() {
        for (j, v) in zi.iter_mut().take(d).enumerate() {
            *v = x[(i, j)] * scale[j];
        }
    }
    let dist = |a: f64, b: f64| {
        let t = a - b;
        if L1 {
            t.abs()
        } else {
            t * t
        }
    };
    let mut acc_k = 0.0;
    let mut acc_l = vec![0.0; dp];
    let mut s_col = vec![0.0; n];
    let mut t_col = vec![0.0; n];
    let (mut r_col, mut e_col) = (vec![0.0; n], vec![0.0; n]);
    for k in 0..n {
        let zk = &z[k * dp..(k + 1) * dp];
        let rows = &z[k * dp..];
        // Column k of S on and below the diagonal, doubled below it for the (k, i) mirror.
        s_col[k] = wc[k][k];
        for ((s, &w_ik), col_i) in s_col[k + 1..]
            .iter_mut()
            .zip(&wc[k][k + 1..])
            .zip(&wc[k + 1..])
        {
            *s = w_ik + col_i[k];
        }
        // Pass 1: r and the profile's exponent for the whole column, one vectorised exp, then
        // the log s² term and t_i = S_ik g(r_ik).
        for ((zi, r), e) in rows
            .chunks_exact(dp)
            .zip(&mut r_col[k..])
            .zip(&mut e_col[k..])
        {
            let mut q = [0.0; LANES];
            for (a, b) in zi.chunks_exact(LANES).zip(zk.chunks_exact(LANES)) {
                for l in 0..LANES {
                    q[l] += dist(a[l], b[l]);
                }
            }
            *r = (q[0] + q[1]) + (q[2] + q[3]);
            *e = profile.exponent(*r);
        }
        exp_in_place(&mut e_col[k..]);
        for (((&r, &e), &s_ik), t) in r_col[k..]
            .iter()
            .zip(&e_col[k..])
            .zip(&s_col[k..])
            .zip(&mut t_col[k..])
        {
            let (f, g) = profile.with_exp(r, e);
            acc_k += s_ik * f;
            *t = s_ik * g;
        }
        // Pass 2, one chunk of dimensions at a time so the accumulator stays in registers:
        // acc_j += Σ_i t_i δ_j(i, k).
        for (c, acc_c) in acc_l.chunks_exact_mut(LANES).enumerate() {
            let zkc = &zk[c * LANES..(c + 1) * LANES];
            let mut q = [0.0; LANES];
            for (zi, &t) in rows.chunks_exact(dp).zip(&t_col[k..]) {
                let zic = &zi[c * LANES..(c + 1) * LANES];
                for l in 0..LANES {
                    q[l] += t * dist(zic[l], zkc[l]);
                }
            }
            for l in 0..LANES {
                acc_c[l] += q[l];
            }
        }
    }
    let mut out = Vec::with_capacity(d + 1);
    out.push(signal_var * acc_k);
    out.extend(acc_l[..d].iter().map(|a| signal_var * a));
    out
}

/// SE-ARD's contraction with `K` at hand (ML-II keeps the Gram matrix it factorised, ch. 6
/// §1.3): `∂K_ik/∂log s² = K_ik` and `∂K_ik/∂log ℓ_j = K_ik (z_ij − z_kj)²` with
/// `z_ij = x_ij/ℓ_j`, so per pair `i ≥ k` only the weight `t = m_ik W_ik K_ik` (`m = 1` on the
/// diagonal, 2 below it, for the mirrored pair) and the `d` squared differences are needed.
/// Reads the lower triangles of the symmetric `w` and of `gram`, both by contiguous columns
/// (no exponential, no mirrored copy of `w`, no strided reads).
pub(crate) fn se_contract_given_gram(
    x: MatRef<'_, f64>,
    w: MatRef<'_, f64>,
    gram: MatRef<'_, f64>,
    lengthscales: &[f64],
) -> Vec<f64> {
    clear_avx_upper_state();
    let (n, d) = (x.nrows(), x.ncols());
    let (mut w_storage, mut g_storage) = (None, None);
    let (wc, gc) = (columns(w, &mut w_storage), columns(gram, &mut g_storage));
    let dp = d.div_ceil(LANES).max(1) * LANES;
    let mut z = vec![0.0; n * dp];
    for (i, zi) in z.chunks_exact_mut(dp).enumerate() {
        for (j, v) in zi.iter_mut().take(d).enumerate() {
            *v = x[(i, j)] / lengthscales[j];
        }
    }
    let mut acc_s = 0.0;
    let mut acc_l = vec![0.0; dp];
    let mut t_col = vec![0.0; n];
    for k in 0..n {
        let zk = &z[k * dp..(k + 1) * dp];
        let rows = &z[k * dp..];
        let (wk, gk) = (&wc[k][k..], &gc[k][k..]);
        let t = &mut t_col[k..];
        t[0] = wk[0] * gk[0];
        for ((t, &w_ik), &k_ik) in t[1..].iter_mut().zip(&wk[1..]).zip(&gk[1..]) {
            *t = 2.0 * (w_ik * k_ik);
        }
        acc_s += t.iter().sum::<f64>();
        // One chunk of dimensions at a time so the accumulator stays in registers:
        // acc_j += Σ_i t_i (z_ij − z_kj)².
        for (c, acc_c) in acc_l.chunks_exact_mut(LANES).enumerate() {
            let zkc = &zk[c * LANES..(c + 1) * LANES];
            let mut q = [0.0; LANES];
            for (zi, &t) in rows.chunks_exact(dp).zip(t.iter()) {
                let zic = &zi[c * LANES..(c + 1) * LANES];
                for l in 0..LANES {
                    let diff = zic[l] - zkc[l];
                    q[l] += t * (diff * diff);
                }
            }
            for l in 0..LANES {
                acc_c[l] += q[l];
            }
        }
    }
    let mut out = Vec::with_capacity(d + 1);
    out.push(acc_s);
    out.extend_from_slice(&acc_l[..d]);
    out
}

/// The matrix form: `R` from `−2ZZᵀ` plus norms (centred), `M` stored in full, `MZ` by GEMM.
fn contract_gemm(
    x: MatRef<'_, f64>,
    wc: &[&[f64]],
    lengthscales: &[f64],
    signal_var: f64,
    profile: impl Profile,
) -> Vec<f64> {
    let (n, d) = (x.nrows(), x.ncols());
    let centre = common_centre(x, x);
    let z = scaled_centred(x, &centre, lengthscales);
    let nz = row_sqnorms(&z);
    let cross = minus_two_gram(&z, &z);
    // M, column-major with stride n, filled symmetrically from the lower triangle.
    let mut m = vec![0.0; n * n];
    let mut wk_sum = 0.0;
    let (mut r_col, mut e_col) = (vec![0.0; n], vec![0.0; n]);
    for k in 0..n {
        let (cross_k, w_k) = (cross.col_as_slice(k), wc[k]);
        r_col[k] = 0.0;
        for i in k + 1..n {
            r_col[i] = (cross_k[i] + nz[i] + nz[k]).max(0.0);
        }
        for i in k..n {
            e_col[i] = profile.exponent(r_col[i]);
        }
        exp_in_place(&mut e_col[k..]);
        for i in k..n {
            let (ws, mult) = if i == k {
                (w_k[i], 1.0)
            } else {
                (0.5 * (w_k[i] + wc[i][k]), 2.0)
            };
            let (f, g) = profile.with_exp(r_col[i], e_col[i]);
            wk_sum += mult * ws * f;
            let v = ws * g;
            m[i + k * n] = v;
            m[k + i * n] = v;
        }
    }
    let m = MatRef::from_column_major_slice(&m, n, n);
    let row_sum: Vec<f64> = (0..n).map(|k| m.col(k).sum()).collect();
    let mut mz = Mat::<f64>::zeros(n, d);
    matmul(mz.as_mut(), Accum::Replace, m, z.as_ref(), 1.0, Par::Seq);
    clear_avx_upper_state();
    let mut out = Vec::with_capacity(d + 1);
    out.push(signal_var * wk_sum);
    for j in 0..d {
        let (zj, mzj) = (z.col_as_slice(j), mz.col_as_slice(j));
        let acc: f64 = (0..n)
            .map(|i| 2.0 * zj[i] * (zj[i] * row_sum[i] - mzj[i]))
            .sum();
        out.push(signal_var * acc);
    }
    out
}
