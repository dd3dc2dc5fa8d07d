use super::super::scores::fast_mes_g;
use super::super::{MesScore, Score};
use super::*;
use rand::{Rng, SeedableRng};

fn min_ns(reps: usize, mut f: impl FnMut() -> f64) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = std::time::Instant::now();
        std::hint::black_box(f());
        best = best.min(t.elapsed().as_nanos() as f64);
    }
    best
}

/// Wall-clock timings of the batched kernels against their scalar references (no
/// assertions; a manual check of the four-lane choice on a given CPU):
/// `cargo test --release -p bo-acquisition --lib print_kernel_timings -- --ignored --nocapture`.
#[test]
#[ignore]
fn print_kernel_timings() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let samples: Vec<f64> = (0..100)
        .map(|_| 3.0 - 0.4 * (-rng.random::<f64>().max(1e-300).ln()).ln())
        .collect();
    let rule = MesScore::new(samples.clone());
    let m = 1000;
    let means: Vec<f64> = (0..m).map(|_| rng.random::<f64>()).collect();
    let sds: Vec<f64> = (0..m).map(|_| 0.3 + 2.0 * rng.random::<f64>()).collect();
    let prep = rule.refine_prep();
    let reps = 200;
    let t_ref = min_ns(reps, || {
        (0..m)
            .map(|c| rule.refined_bounds(means[c], sds[c], &prep).unwrap().1)
            .sum()
    });
    let mut hi_many = vec![0.0; m];
    let t_ref_many = min_ns(reps, || {
        rule.add_refined_upper_many(&means, &sds, &prep, 1.0, &mut hi_many);
        hi_many[5]
    });
    let b = (prep.len() - 1) / 2;
    let (edges, counts) = prep.split_at(b + 1);
    let t_ref_scalar = min_ns(reps, || {
        (0..m)
            .map(|c| {
                let inv = 1.0 / sds[c];
                let mut hi = 0.0;
                for (e, n) in edges[..b].iter().zip(counts) {
                    hi += n * fast_mes_g((e - means[c]) * inv);
                }
                hi
            })
            .sum()
    });
    let t_exact = min_ns(reps, || (0..m).map(|c| rule.value(means[c], sds[c])).sum());
    let t_exact_scalar = min_ns(reps, || {
        (0..m)
            .map(|c| {
                let inv = 1.0 / sds[c];
                samples
                    .iter()
                    .map(|&y| fast_mes_g((y - means[c]) * inv))
                    .sum::<f64>()
            })
            .sum()
    });
    let mut sorted = samples.clone();
    sorted.sort_by(f64::total_cmp);
    let mut out = vec![0.0; 100];
    let t_fill_sorted = min_ns(reps, || {
        let mut t = 0.0;
        for c in 0..m {
            fill_g(&sorted, means[c], 1.0 / sds[c], &mut out);
            t += out[7];
        }
        t
    });
    let t_fill_unsorted = min_ns(reps, || {
        let mut t = 0.0;
        for c in 0..m {
            fill_g(&samples, means[c], 1.0 / sds[c], &mut out);
            t += out[7];
        }
        t
    });
    let t_fill_scalar = min_ns(reps, || {
        let mut t = 0.0;
        for c in 0..m {
            fill_g_scalar(&sorted, means[c], 1.0 / sds[c], &mut out);
            t += out[7];
        }
        t
    });
    let t_score = min_ns(reps, || {
        (0..m).map(|c| rule.score(means[c], sds[c]).1).sum()
    });
    let t_score_scalar = min_ns(reps, || {
        (0..m)
            .map(|c| {
                let (mut v, mut dm) = (0.0, 0.0);
                for &y in &samples {
                    let gamma = (y - means[c]) / sds[c];
                    let (g, gp) = super::super::scores::fast_mes_g_and_prime(gamma);
                    v += g;
                    dm -= gp / sds[c];
                }
                v + dm
            })
            .sum()
    });
    let (mut lo, mut hi) = (vec![0.0; m], vec![0.0; m]);
    let p2 = rule.bound_prep();
    let t_bounds = min_ns(reps, || {
        rule.add_bounds_many(&means, &sds, p2, 1.0, &mut lo, &mut hi);
        lo[3]
    });
    let t_bounds_scalar = min_ns(reps, || {
        (0..m)
            .map(|c| rule.bounds(means[c], sds[c], p2).unwrap().0)
            .sum()
    });
    let t_cdf = min_ns(reps, || log_cdf_and_slope_sum(3.5, &means, &sds).0);
    let t_cdf_scalar = min_ns(reps, || log_cdf_and_slope_sum_scalar(3.5, &means, &sds).0);
    let build = |batched: bool| {
        let t = std::time::Instant::now();
        let table = if batched {
            PairTable::build_batched(|us| reference_many(us, mes_reference, mes_from_cf))
        } else {
            PairTable::build(mes_reference)
        };
        std::hint::black_box(table.coefs.len());
        t.elapsed().as_secs_f64() * 1e3
    };
    let (t_batched, t_pointwise) = (
        (0..5).map(|_| build(true)).fold(f64::INFINITY, f64::min),
        (0..5).map(|_| build(false)).fold(f64::INFINITY, f64::min),
    );
    println!("(g, g') table build: {t_batched:.2} ms batched, {t_pointwise:.2} ms pointwise");
    println!(
        "per 1000 candidates (µs, min of {reps}): refined {:.1} (batched {:.1}, scalar \
         {:.1}), exact {:.1} \
         (scalar {:.1}), fill sorted {:.1} / unsorted {:.1} / scalar {:.1}, score {:.1} \
         (scalar {:.1}), bounds {:.1} (scalar {:.1}), cdf+slope {:.1} (scalar {:.1})",
        t_ref / 1e3,
        t_ref_many / 1e3,
        t_ref_scalar / 1e3,
        t_exact / 1e3,
        t_exact_scalar / 1e3,
        t_fill_sorted / 1e3,
        t_fill_unsorted / 1e3,
        t_fill_scalar / 1e3,
        t_score / 1e3,
        t_score_scalar / 1e3,
        t_bounds / 1e3,
        t_bounds_scalar / 1e3,
        t_cdf / 1e3,
        t_cdf_scalar / 1e3
    );
}
