use super::super::scores::{
    fast_log_norm_cdf, fast_mes_g, fast_mes_g_and_prime, fast_mills_and_log_cdf, mills_and_log_cdf,
};
use super::super::{mes_g, mes_g_and_prime, mes_g_prime};
use super::*;
use gp_core::stats::{inv_mills, log_norm_cdf, norm_cdf};

/// The exact `(r, log Ψ)` of the mean-field CDF, every branch.
fn exact_mills(u: f64) -> (f64, f64) {
    if u < TABLE_LO {
        (inv_mills(u), log_norm_cdf(u))
    } else {
        mills_and_log_cdf(u)
    }
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs()
    }
}

/// The left edge of cell `i` (the right end of the table for `i = N_CELLS`).
fn cell_boundary(i: usize) -> f64 {
    TABLE_LO + i as f64 * H
}

/// A sweep of `[lo, hi]` with step `h` plus every cell boundary and its neighbours.
fn sweep(lo: f64, hi: f64, h: f64) -> Vec<f64> {
    let mut us: Vec<f64> = (0..)
        .map(|i| lo + i as f64 * h)
        .take_while(|&u| u <= hi)
        .collect();
    for i in 0..=N_CELLS {
        let b = cell_boundary(i);
        us.extend([b, b.next_down(), b.next_up(), b - 1e-9, b + 1e-9]);
    }
    us
}

#[test]
fn fast_normal_matches_the_exact_forms() {
    // Every u in [−45, 45] (the table covers [−30, 8); outside it the exact forms are
    // returned bit for bit), with an irrational step so cells are hit at all offsets, and
    // every cell boundary.
    let mut worst = [0.0f64; 4];
    let mut worst_direct = 0.0f64;
    for u in sweep(-45.0, 45.0, 0.000_731) {
        let (g, gp) = fast_mes_g_and_prime(u);
        let (ge, gpe) = mes_g_and_prime(u);
        assert_eq!(g, fast_mes_g(u), "g({u}): pair and single differ");
        assert!(g.is_finite() && gp.is_finite() && gp <= 0.0, "u = {u}");
        let (r, l) = fast_mills_and_log_cdf(u);
        assert_eq!(
            l,
            fast_log_norm_cdf(u),
            "log Ψ({u}): pair and single differ"
        );
        if !(TABLE_LO..TABLE_HI).contains(&u) {
            assert_eq!((g, gp), (ge, gpe), "u = {u} outside the table");
            assert_eq!((r, l), exact_mills(u), "u = {u} outside the table");
            continue;
        }
        // Against the references (the exact forms for u > −2, their cancellation-free
        // continued-fraction arrangement below).
        let (gr, gpr) = mes_reference(u);
        let (rr, lr) = mills_reference(u);
        for (slot, (a, b)) in worst.iter_mut().zip([(g, gr), (gp, gpr), (r, rr), (l, lr)]) {
            // Values below 1e-290 (g for u ≳ 37, outside the table anyway) carry no
            // relative precision.
            if b.abs() > 1e-290 {
                *slot = slot.max(rel(a, b));
            } else {
                assert!(a.abs() <= 1e-290, "u = {u}: {a} vs {b}");
            }
        }
        // And against the direct forms `½ u r − log Ψ`, `−½ r (1 + u² + u r)` and
        // `ψ/Ψ`, `log Ψ` as the crate evaluated them before: equal up to their own
        // rounding, which grows like u⁴ε in g (the u²/2 exponents of ψ and Ψ are rounded
        // separately) and like u²ε in r.
        // (Plus 4e-16 absolute: ln Ψ of a Ψ near 1, as the direct log Ψ up to u = 5.)
        let direct_tol = |b: f64| 1e-13 * (1.0 + u * u) * b.abs() + 4e-16;
        let (re, le) = exact_mills(u);
        let mut pairs = vec![(g, ge), (r, re), (l, le)];
        if u > -5.0 {
            // (The direct g' cancels catastrophically further left.)
            pairs.push((gp, gpe));
        }
        for (a, b) in pairs {
            worst_direct = worst_direct.max((a - b).abs() / direct_tol(b));
        }
    }
    for (what, w) in ["g", "g'", "r", "log Ψ"].iter().zip(worst) {
        assert!(w < 1e-13, "{what}: max relative difference {w:e}");
    }
    assert!(
        worst_direct < 1.0,
        "direct forms: {worst_direct} of the tolerance"
    );
    // Far tails and non-finite input still take the exact forms.
    for u in [-1e150, -1e6, -40.0, 40.0, 1e6] {
        assert_eq!(fast_mes_g(u), mes_g(u));
        assert_eq!(fast_mes_g_and_prime(u).1, mes_g_prime(u));
    }
    assert!(fast_mes_g(f64::NAN).is_nan() && fast_log_norm_cdf(f64::NAN).is_nan());
}

#[test]
fn continued_fraction_references_match_the_tail_series_and_the_direct_forms() {
    // At u = −30 the asymptotic branch of mes_g (the Mills series to u⁻⁸) takes over; it
    // is accurate to its truncation there (about 2e-10 in g and 7e-7 in g' at u = −30,
    // shrinking like u⁻⁶ and u⁻⁴), and the reference meets it within that.
    let (g30, gp30) = mes_reference(-30.0);
    assert!(
        rel(g30, mes_g(-30.0 - 1e-12)) < 1e-9,
        "{g30} vs {}",
        mes_g(-30.0)
    );
    assert!(rel(gp30, mes_g_prime(-30.0 - 1e-12)) < 2e-6);
    // (gp-core's Mills series for r there is truncated after u⁻⁸: ~1.6e-12 relative.)
    let (r30, l30) = mills_reference(-30.0);
    assert!(rel(r30, inv_mills(-30.0 - 1e-12)) < 1e-11);
    assert!(rel(l30, log_norm_cdf(-30.0 - 1e-12)) < 1e-13);
    // At moderate u (−4 ≤ u ≤ −2, 0 ≤ u ≤ 2) the direct forms are accurate to ~1e-14.
    let mut u = -4.0;
    while u <= -2.0 {
        let (g, gp) = mes_reference(u);
        assert!(
            rel(g, mes_g(u)) < 1e-13 && rel(gp, mes_g_prime(u)) < 1e-12,
            "u = {u}"
        );
        let (r, l) = mills_reference(u);
        assert!(rel(r, inv_mills(u)) < 1e-13 && rel(l, log_norm_cdf(u)) < 1e-13);
        u += 0.0371;
    }
    let mut u = 0.0;
    while u <= 2.0 {
        let (g, gp) = mes_reference(u);
        assert!(
            rel(g, mes_g(u)) < 1e-13 && rel(gp, mes_g_prime(u)) < 1e-13,
            "u = {u}"
        );
        let (r, l) = mills_reference(u);
        assert!(rel(r, inv_mills(u)) < 1e-13 && rel(l, log_norm_cdf(u)) < 1e-13);
        u += 0.0371;
    }
}

#[test]
fn fast_g_prime_is_the_derivative_of_fast_g_and_g_decreases() {
    // Central differences of the table's own g (step ≪ cell width), on every cell.
    let mut u = TABLE_LO + 0.01;
    while u < TABLE_HI - 0.01 {
        let h = 1e-5;
        let fd = (fast_mes_g(u + h) - fast_mes_g(u - h)) / (2.0 * h);
        let gp = fast_mes_g_and_prime(u).1;
        assert!(
            (fd - gp).abs() < 1e-8 * (1.0 + gp.abs()) + 1e-6 * gp.abs(),
            "g'({u}) = {gp} vs FD {fd}"
        );
        // r = d log Ψ / du likewise.
        let fd = (fast_log_norm_cdf(u + h) - fast_log_norm_cdf(u - h)) / (2.0 * h);
        let r = fast_mills_and_log_cdf(u).0;
        assert!(
            (fd - r).abs() < 1e-8 * (1.0 + r.abs()) + 1e-6 * r.abs(),
            "r({u}) = {r} vs FD {fd}"
        );
        u += 0.013;
    }
    // g stays finite, positive and decreasing on [−40, 40] (as the exact g), across every
    // cell boundary included.
    // (Points 1e-7 either side of each boundary: g changes by far more than the rounding
    // there, while neighbours one ulp apart may tie or swap at the rounding level.)
    let mut prev = f64::INFINITY;
    let mut us: Vec<f64> = (0..=8000).map(|i| -40.0 + i as f64 * 0.01).collect();
    for i in 0..=N_CELLS {
        let b = cell_boundary(i);
        us.extend([b - 1e-7, b + 1e-7]);
    }
    us.sort_by(f64::total_cmp);
    for u in us {
        let g = fast_mes_g(u);
        assert!(g.is_finite() && g >= 0.0, "g({u}) = {g}");
        assert!(
            g < prev || (g <= prev && g < 1e-300),
            "g not decreasing at {u}: {g} after {prev}"
        );
        prev = g;
    }
}

#[test]
fn fast_g_matches_the_direct_formula() {
    // The textbook form uψ/(2Ψ) − log Ψ from gp-core's Ψ and ψ, where it has no
    // cancellation (|u| ≤ 3) — independent of the Mills-ratio arrangement of mes_g.
    let mut u = -3.0;
    while u <= 3.0 {
        let (pdf, cdf) = (norm_pdf(u), norm_cdf(u));
        let direct = u * pdf / (2.0 * cdf) - cdf.ln();
        let r = pdf / cdf;
        let direct_prime = -0.5 * r * (1.0 + u * u + u * r);
        assert!(rel(fast_mes_g(u), direct) < 1e-13, "g({u})");
        assert!(
            (fast_mes_g_and_prime(u).1 - direct_prime).abs() < 1e-13 * direct_prime.abs(),
            "g'({u})"
        );
        u += 0.0173;
    }
}

/// Sample sets for the batched sums: random Gumbel-like samples around `mean`, plus
/// points that put `γ` in the far tails (below −30, above 8), on and next to every cell
/// boundary, and lengths that are not multiples of four (or of the block).
fn sample_sets(seed: u64) -> Vec<(Vec<f64>, f64, f64)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut sets = Vec::new();
    // (300 > MAX_SORTED: the blocked path.)
    for &k in &[1usize, 3, 4, 5, 10, 63, 64, 65, 100, 131, 300] {
        for _ in 0..40 {
            let mean = 4.0 * rng.random::<f64>() - 2.0;
            let sd = 10f64.powf(-3.0 + 4.0 * rng.random::<f64>());
            let a = mean + sd * (6.0 * rng.random::<f64>() - 1.0);
            let b = sd * 10f64.powf(-2.0 + 2.5 * rng.random::<f64>());
            let ys: Vec<f64> = (0..k)
                .map(|_| {
                    let r: f64 = rng.random::<f64>().max(1e-300);
                    match rng.random_range(0..10) {
                        // γ far below the table (to −1e4), far above (to 1e3).
                        0 => mean - sd * 10f64.powf(1.5 + 2.5 * rng.random::<f64>()),
                        1 => mean + sd * (8.0 + 1e3 * rng.random::<f64>()),
                        // On or next to a cell boundary.
                        2 => {
                            let i = rng.random_range(0..=N_CELLS) as f64;
                            let u = (TABLE_LO + i * H).next_up().next_down();
                            let u = [u, u.next_up(), u.next_down()][rng.random_range(0..3)];
                            mean + sd * u
                        }
                        _ => a - b * (-r.ln()).ln(),
                    }
                })
                .collect();
            sets.push((ys, mean, sd));
        }
    }
    // All equal (the degenerate Gumbel fit), and one NaN sample.
    sets.push((vec![2.5; 100], 0.3, 0.7));
    sets.push((vec![2.5; 7], 2.5, 0.7));
    let mut with_nan = vec![1.0, 2.0, 3.0, f64::NAN, 4.0, 5.0];
    sets.push((with_nan.clone(), 0.5, 1.5));
    with_nan.truncate(4);
    sets.push((with_nan, 0.5, 1.5));
    sets
}

#[test]
fn batched_mes_sums_equal_the_scalar_sums_bit_for_bit() {
    for (ys, mean, sd) in sample_sets(71) {
        let inv_sd = 1.0 / sd;
        // The scalar value of MesScore before this batching: one fast_mes_g per sample,
        // summed in order.
        let reference: f64 = ys.iter().map(|&y| fast_mes_g((y - mean) * inv_sd)).sum();
        let order = SampleOrder::new(&ys);
        assert!(order.is_order_of(&ys));
        let batched = mes_g_sum(&ys, &order, mean, inv_sd);
        assert_eq!(
            batched.to_bits(),
            reference.to_bits(),
            "value sum: {batched} vs {reference} (K = {}, μ = {mean}, σ = {sd})",
            ys.len()
        );
        // The scalar score loop.
        let (mut v, mut dm, mut ds) = (0.0f64, 0.0f64, 0.0f64);
        for &y in &ys {
            let gamma = (y - mean) / sd;
            let (g, gp) = fast_mes_g_and_prime(gamma);
            v += g;
            dm -= gp / sd;
            ds -= gp * gamma / sd;
        }
        let (bv, bdm, bds) = mes_score_sums(&ys, &order, mean, sd);
        for (what, a, b) in [("value", bv, v), ("∂μ", bdm, dm), ("∂σ", bds, ds)] {
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "score {what}: {a} vs {b} (K = {})",
                ys.len()
            );
        }
        // Each element of the fills, the vector path (where the CPU has it) and the
        // scalar one.
        let n = ys.len();
        let mut out = vec![0.0; n];
        fill_g(&ys, mean, inv_sd, &mut out);
        let mut scalar = vec![0.0; n];
        fill_g_scalar(&ys, mean, inv_sd, &mut scalar);
        for j in 0..n {
            let direct = fast_mes_g((ys[j] - mean) * inv_sd);
            assert_eq!(out[j].to_bits(), direct.to_bits(), "fill_g lane {j}");
            assert_eq!(
                scalar[j].to_bits(),
                direct.to_bits(),
                "fill_g_scalar lane {j}"
            );
        }
        let (mut g, mut a, mut b) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        fill_score(&ys, mean, sd, &mut g, &mut a, &mut b);
        let (mut gs, mut as_, mut bs) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        fill_score_scalar(&ys, mean, sd, &mut gs, &mut as_, &mut bs);
        for j in 0..n {
            let gamma = (ys[j] - mean) / sd;
            let (gd, gpd) = fast_mes_g_and_prime(gamma);
            let direct = [gd, gpd / sd, gpd * gamma / sd];
            for (lane, d) in [[g[j], a[j], b[j]], [gs[j], as_[j], bs[j]]]
                .iter()
                .zip([0, 1])
            {
                for c in 0..3 {
                    assert_eq!(
                        lane[c].to_bits(),
                        direct[c].to_bits(),
                        "score lane {j} ({d})"
                    );
                }
            }
        }
    }
}

/// `SampleOrder` is the increasing order of the samples with their ranks (checked against a
/// brute-force count), `is_order_of` (the sums' debug check) rejects the order of another
/// set, and every set above `MAX_SORTED` samples takes the blocked path.
#[test]
fn sample_order_is_the_sorted_order_with_ranks() {
    for (ys, _, _) in sample_sets(73) {
        let order = SampleOrder::new(&ys);
        assert!(order.is_order_of(&ys));
        let equal = ys.iter().all(|y| y.to_bits() == ys[0].to_bits());
        assert_eq!(order.all_equal, equal);
        if ys.len() > MAX_SORTED {
            assert!(order.sorted_path().is_none());
            continue;
        }
        let (sorted, rank) = order.sorted_path().expect("sorted path");
        for (j, y) in ys.iter().enumerate() {
            // Rank = number of samples before y in the total order (ties by index).
            let before = ys
                .iter()
                .enumerate()
                .filter(|&(i, z)| z.total_cmp(y).is_lt() || (z.total_cmp(y).is_eq() && i < j))
                .count();
            assert_eq!(rank[j] as usize, before, "K = {}", ys.len());
            assert_eq!(sorted[before].to_bits(), y.to_bits());
        }
        if ys.len() > 1 && !equal {
            let mut other = ys.clone();
            other.swap(0, ys.len() - 1);
            if other[0].to_bits() != ys[0].to_bits() {
                assert!(!order.is_order_of(&other));
            }
            assert!(!order.is_order_of(&ys[1..]));
        }
    }
}

#[test]
fn batched_mes_sum_matches_the_exact_g() {
    // Independently of the table's polynomials: the sum against the references it
    // interpolates (continued fraction and upper-tail forms, accurate to rounding) on
    // [−30, 8) and the exact forms outside, within the table's 1e-13 relative accuracy
    // per term (all terms ≥ 0, so the sums inherit it). (The direct mes_g loses up to
    // ~2e-11 near γ = −30.) No NaN sets: those are checked above.
    let exact_g = |u: f64| {
        if (TABLE_LO..TABLE_HI).contains(&u) {
            mes_reference(u).0
        } else {
            mes_g(u)
        }
    };
    for (ys, mean, sd) in sample_sets(72) {
        if ys.iter().any(|y| y.is_nan()) {
            continue;
        }
        let inv_sd = 1.0 / sd;
        let exact: f64 = ys.iter().map(|&y| exact_g((y - mean) * inv_sd)).sum();
        let order = SampleOrder::new(&ys);
        let batched = mes_g_sum(&ys, &order, mean, inv_sd);
        assert!(
            (batched - exact).abs() <= 1e-13 * exact.abs() + 1e-300,
            "{batched} vs exact {exact} (K = {})",
            ys.len()
        );
        // −Σ g'/σ: all g' ≤ 0, so again no cancellation (the direct g' cancels left of
        // γ = −5, hence the references there too).
        let exact_dm: f64 = ys
            .iter()
            .map(|&y| {
                let gamma = (y - mean) / sd;
                let gp = if (TABLE_LO..TABLE_HI).contains(&gamma) {
                    mes_reference(gamma).1
                } else {
                    mes_g_prime(gamma)
                };
                -gp / sd
            })
            .sum();
        let dm = mes_score_sums(&ys, &order, mean, sd).1;
        assert!(
            (dm - exact_dm).abs() <= 1e-13 * exact_dm.abs() + 1e-300,
            "∂μ sum {dm} vs {exact_dm}"
        );
    }
}

#[test]
fn batched_table_build_equals_the_pointwise_build() {
    // The continued fractions run side by side give the same node values, hence the
    // same coefficients, as one reference call per node.
    let nodes = PairTable::node_points();
    for (reference, many) in [
        (
            mes_reference as fn(f64) -> (f64, f64),
            reference_many(&nodes, mes_reference, mes_from_cf),
        ),
        (
            mills_reference,
            reference_many(&nodes, mills_reference, |t, cf| mills_from_cf(t, cf.0)),
        ),
    ] {
        for (&u, &(a, b)) in nodes.iter().zip(&many) {
            let (ra, rb) = reference(u);
            assert_eq!(
                (a.to_bits(), b.to_bits()),
                (ra.to_bits(), rb.to_bits()),
                "u = {u}"
            );
        }
    }
    let pointwise = PairTable::build(mes_reference);
    let shared = mes_table();
    assert_eq!(pointwise.coefs.len(), shared.coefs.len());
    for (p, q) in pointwise.coefs.iter().zip(&shared.coefs) {
        assert_eq!(
            (p[0].to_bits(), p[1].to_bits()),
            (q[0].to_bits(), q[1].to_bits())
        );
    }
    let pointwise = PairTable::build(mills_reference);
    for (p, q) in pointwise.coefs.iter().zip(&mills_table().coefs) {
        assert_eq!(
            (p[0].to_bits(), p[1].to_bits()),
            (q[0].to_bits(), q[1].to_bits())
        );
    }
}

#[test]
fn batched_mean_field_sums_equal_the_scalar_sums_bit_for_bit() {
    // The candidate moments of the sample sets, read as (μ_x, σ_x) pairs: γ_z(x) over the
    // whole table, both tails and the cell boundaries; lengths around the block size.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(73);
    for (ys, mean, sd) in sample_sets(74) {
        let ms: Vec<f64> = ys.clone();
        let ss: Vec<f64> = ys
            .iter()
            .map(|_| sd * 10f64.powf(-1.0 + 2.0 * rng.random::<f64>()))
            .collect();
        for z in [mean, mean + 3.0 * sd, ys[0] + 1e3 * sd] {
            let reference: f64 = ms
                .iter()
                .zip(&ss)
                .map(|(&m, &s)| fast_log_norm_cdf((z - m) / s))
                .sum();
            let batched = log_cdf_sum(z, &ms, &ss);
            assert_eq!(
                batched.to_bits(),
                reference.to_bits(),
                "{batched} vs {reference}"
            );
            // The MES bounds' fill: each lane as fast_mes_g.
            let mut out = vec![0.0; ms.len()];
            fill_g_div::<true>(z, &ms, &ss, &mut out);
            let mut scalar = vec![0.0; ms.len()];
            fill_g_div_scalar::<true>(z, &ms, &ss, &mut scalar);
            for (c, (&o, &q)) in out.iter().zip(&scalar).enumerate() {
                let direct = fast_mes_g((z - ms[c]) / ss[c]);
                assert_eq!(
                    (o.to_bits(), q.to_bits()),
                    (direct.to_bits(), direct.to_bits())
                );
            }
            // And the multiplying form (`ss` read as 1/σ).
            fill_g_div::<false>(z, &ms, &ss, &mut out);
            fill_g_div_scalar::<false>(z, &ms, &ss, &mut scalar);
            for (c, (&o, &q)) in out.iter().zip(&scalar).enumerate() {
                let direct = fast_mes_g((z - ms[c]) * ss[c]);
                assert_eq!(
                    (o.to_bits(), q.to_bits()),
                    (direct.to_bits(), direct.to_bits())
                );
            }
            let (rl, rs) = log_cdf_and_slope_sum_scalar(z, &ms, &ss);
            let (bl, bs) = log_cdf_and_slope_sum(z, &ms, &ss);
            assert_eq!((bl.to_bits(), bs.to_bits()), (rl.to_bits(), rs.to_bits()));
            // And against the exact forms (log Ψ and r from gp-core), within the table's
            // accuracy (all terms of each sum have one sign).
            if ms.iter().all(|m| m.is_finite()) {
                let (el, es) = ms.iter().zip(&ss).fold((0.0, 0.0), |(a, b), (&m, &s)| {
                    let u = (z - m) / s;
                    (a + log_norm_cdf(u), b + inv_mills(u) / s)
                });
                assert!((bl - el).abs() <= 1e-9 * el.abs() + 1e-300, "{bl} vs {el}");
                assert!((bs - es).abs() <= 1e-11 * es.abs() + 1e-300, "{bs} vs {es}");
            }
        }
    }
}
