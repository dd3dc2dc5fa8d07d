//! E1 — decomposition recovery by SKL's Gibbs sampler (spec ch. 8 §6 E1, Tables 8.1–8.3).
//!
//! For every `(D, N, repeat)`: a §5.1 function (gp-core/bo-benchmarks `AdditiveGpDraw` with
//! the SKL kernel `s_m = 5`, `1/ℓ² = 50`; redrawn until it has at least two groups, as the
//! thesis' §8.5.1 says), `N` uniform points with noise-free values, the
//! collapsed Gibbs sampler of §2.2 (`α`, `M = D`, no size cap, all points) from a prior
//! draw; the statistics are averaged over the post-burn-in samples of the chain and then
//! reported as mean ± sd over repeats.

use super::jobs::{
    finish_gated, nan_f64, of_n, prefix_repeats, profile_name, stem, JobId, Store, Tally,
};
use super::util::{
    labels_of, md_table, mean_sd, pair_agreement, pm, uniform_points, write_csv, JsonlSink,
};
use super::{Prof, THESIS_T81, THESIS_T82, THESIS_T83};
use crate::reproduce::{experiment_dir, progress, sub_seed, Claim, ReproduceArgs};
use bo_acquisition::Objective;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw};
use faer::Mat;
use gp_core::structure::{learn_structure_gibbs, GibbsOptions, StructureHypers};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The §5.1 function of one E1 chain: the first of the draws named by `fseed`, then
/// `sub_seed(fseed, "e1-redraw", k)` for k = 1, 2, …, whose decomposition has at least two
/// groups. The thesis (§8.5.1) samples "decomposition settings that have at least two groups
/// in the decomposition and at most 3 dimensions in each group"; the §5.1 group rule alone
/// gives a single group for D = 2 with probability 5/6 (D = 3: 1/3), which leaves Table 8.2's
/// D = 2 cell without any apart pair. For D ≥ 4 the first draw always qualifies, so those
/// functions are unchanged.
fn draw_function(fc: &AdditiveDrawConfig, fseed: u64) -> anyhow::Result<AdditiveGpDraw> {
    anyhow::ensure!(
        fc.dim >= 2,
        "E1 needs D >= 2 for a decomposition with two groups"
    );
    for k in 0..1000u64 {
        let seed = if k == 0 {
            fseed
        } else {
            sub_seed(fseed, "e1-redraw", k)
        };
        let f = AdditiveGpDraw::new(fc, seed)?;
        if f.groups().len() >= 2 {
            return Ok(f);
        }
    }
    anyhow::bail!(
        "no §5.1 draw with at least two groups in 1000 tries (D = {})",
        fc.dim
    )
}

/// The §5.1 draw settings of an E1 chain in `D` dimensions (values only, no max search).
fn e1_draw_config(d: usize, noise_free_support: bool) -> AdditiveDrawConfig {
    // E1 needs the function values only, not its maximum: skip the per-group max search.
    let mut fc = AdditiveDrawConfig::ch8_skl(d);
    fc.grid_points = [2, 2, 2, 2];
    fc.n_refine = 1;
    if noise_free_support {
        fc.value_noise_std = 0.0;
    }
    fc
}

/// The seed of the function of chain `(D, N, repeat)` (also seeds its points and its chain).
fn e1_function_seed(seed: u64, d: usize, n: usize, repeat: usize) -> u64 {
    sub_seed(seed, "e1-fn", (d * 100_000 + n * 10 + repeat) as u64)
}

/// The sampler settings of an E1 chain (§2.2: `α`, `M = D`, no size cap, all points).
fn e1_gibbs(alpha: f64, prof: &Prof, seed: u64, fseed: u64, split_merge: usize) -> GibbsOptions {
    GibbsOptions {
        alpha,
        sweeps: prof.e1_sweeps,
        burn_in: prof.e1_burn_in,
        max_group_size: None,
        size_cap_from_sweep: 0,
        max_points: None,
        split_merge,
        seed: sub_seed(seed, "e1-chain", fseed ^ alpha.to_bits()),
        ..GibbsOptions::default()
    }
}

/// Per-chain statistics: mean over post-burn-in samples of (together, apart, rand).
/// `split_merge` split-merge proposals per sweep (0: the thesis' sampler); `noise_free_support`:
/// the §5.1 functions without the extra unit noise on their support values.
#[allow(clippy::too_many_arguments)]
fn chain_stats(
    d: usize,
    n: usize,
    alpha: f64,
    repeat: usize,
    prof: &Prof,
    seed: u64,
    split_merge: usize,
    noise_free_support: bool,
) -> anyhow::Result<(f64, f64, f64)> {
    let fseed = e1_function_seed(seed, d, n, repeat);
    let fc = e1_draw_config(d, noise_free_support);
    let f = draw_function(&fc, fseed)?;
    let truth = labels_of(f.groups(), d);
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, "e1-x", fseed));
    let xs = uniform_points(n, d, &mut rng);
    let y: Vec<f64> = xs.iter().map(|x| f.eval(x)).collect::<Result<_, _>>()?;
    let x = Mat::from_fn(n, d, |i, j| xs[i][j]);
    let opts = e1_gibbs(alpha, prof, seed, fseed, split_merge);
    let res = learn_structure_gibbs(x.as_ref(), &y, &StructureHypers::skl(d)?, &opts)?;
    let mut acc = [Vec::new(), Vec::new(), Vec::new()];
    for z in &res.samples {
        let (t, a, r) = pair_agreement(z, &truth);
        acc[0].push(t);
        acc[1].push(a);
        acc[2].push(r);
    }
    let m = |v: &[f64]| {
        let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        mean_sd(&f).0
    };
    Ok((m(&acc[0]), m(&acc[1]), m(&acc[2])))
}

/// One chain's statistics (a job of the E1 store): the means over its post-burn-in samples.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct ChainResult {
    #[serde(with = "nan_f64")]
    together: f64,
    #[serde(with = "nan_f64")]
    apart: f64,
    #[serde(with = "nan_f64")]
    rand: f64,
}

/// Runs E1 and writes `table8_1.csv`, `table8_2.csv`, `table8_3.csv`, their markdown in
/// `report.md`, and `runs.jsonl` (one line per chain). At `--profile full` every chain is a
/// job of the experiment's store ([`super::jobs`]): finished chains are kept and loaded by
/// later runs. `--repeats k` runs the first `k` repeats of every cell; a cell with fewer than
/// the profile's repeats says so, and the claims are then NOT RUN.
pub fn run(args: &ReproduceArgs, prof: &Prof) -> anyhow::Result<Vec<Claim>> {
    run_with(args, prof, args.profile == crate::reproduce::Profile::Full)
}

/// [`run`] with the job store on or off (`store`).
pub(crate) fn run_with(
    args: &ReproduceArgs,
    prof: &Prof,
    store: bool,
) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let repeats = prefix_repeats(args, "e1", prof.e1_repeats)?;
    let dir = experiment_dir(args, "ch8", "e1")?;
    let variant = format!(
        "{}{}",
        if args.split_merge > 0 {
            format!("-sm{}", args.split_merge)
        } else {
            String::new()
        },
        if args.noise_free_support { "-nfs" } else { "" }
    );
    let store = Store::open(args, "e1", &variant, store)?;
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    // Jobs: (table, D, N, alpha, repeat).
    let mut jobs = Vec::new();
    for &d in &prof.e1_dims {
        for &n in &prof.e1_ns {
            for r in 0..repeats {
                jobs.push((12u8, d, n, 1.0, r));
            }
        }
    }
    for &alpha in &[0.2, 0.5, 1.0, 2.0, 5.0] {
        for &n in &prof.e1_ns_alpha {
            for r in 0..repeats {
                jobs.push((3u8, 10, n, alpha, r));
            }
        }
    }
    let ids: Vec<JobId> = jobs
        .iter()
        .map(|&(tab, d, n, alpha, r)| {
            let fseed = e1_function_seed(args.seed, d, n, r);
            let table = if tab == 3 { "8.3" } else { "8.1-8.2" };
            Ok(JobId {
                stem: stem(&[
                    &format!("t{table}"),
                    &format!("D{d}"),
                    &format!("N{n}"),
                    &format!("a{alpha}"),
                    &format!("r{r}"),
                ]),
                key: serde_json::json!({
                    "experiment": "e1", "profile": profile_name(args.profile),
                    "master_seed": args.seed, "table": table, "D": d, "N": n, "alpha": alpha,
                    "repeat": r, "split_merge": args.split_merge,
                    "noise_free_support": args.noise_free_support,
                    "function": format!("{:?}", e1_draw_config(d, args.noise_free_support)),
                    "function_seed": fseed,
                    "gibbs": serde_json::to_value(e1_gibbs(alpha, prof, args.seed, fseed,
                        args.split_merge))?,
                }),
            })
        })
        .collect::<anyhow::Result<_>>()?;
    // Cheapest chains first (by D·N: a chain's cost rises with both, from ~0.03 s per sweep at
    // D = 2-5, N = 450 to several s at D = 100, N = 450), so a process stopped early leaves
    // as many finished chains as it can. Only the order of running: results are per job.
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by_key(|&i| jobs[i].1 * jobs[i].2);
    let bar = progress(args, jobs.len() as u64, "ch8 e1");
    let results = store.run_all(
        &ids,
        &order,
        |_| Ok(()),
        |_, i| {
            let (_, d, n, alpha, r) = jobs[i];
            let (together, apart, rand) = chain_stats(
                d,
                n,
                alpha,
                r,
                prof,
                args.seed,
                args.split_merge,
                args.noise_free_support,
            )?;
            Ok(ChainResult {
                together,
                apart,
                rand,
            })
        },
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    type Cells = std::collections::BTreeMap<(u8, usize, usize, u64), Vec<(f64, f64, f64)>>;
    let mut cells: Cells = Default::default();
    let mut tally = Tally::default();
    for (&(tab, d, n, alpha, r), done) in jobs.iter().zip(&results) {
        let ChainResult {
            together: t,
            apart: a,
            rand: ri,
        } = done.result;
        log.write(
            &serde_json::json!({"table": if tab == 3 {"8.3"} else {"8.1/8.2"}, "D": d, "N": n,
            "alpha": alpha, "repeat": r, "together": t, "apart": a, "rand": ri,
            "cpu_s": done.cpu_s, "loaded": done.loaded}),
        )?;
        let group = if tab == 3 {
            "Table 8.3 (D = 10)".to_string()
        } else {
            format!("Tables 8.1/8.2 D = {d}")
        };
        tally.add(&group, done);
        cells
            .entry((tab, d, n, alpha.to_bits()))
            .or_default()
            .push((t, a, ri));
    }
    // A cell computed on a prefix of the profile's repeats says so.
    let partial = if repeats < prof.e1_repeats {
        format!(" ({repeats} of {} repeats)", prof.e1_repeats)
    } else {
        String::new()
    };
    let stat = |tab: u8, d: usize, n: usize, alpha: f64, which: usize| {
        let v: Vec<f64> = cells
            .get(&(tab, d, n, alpha.to_bits()))
            .map(|c| {
                c.iter()
                    .map(|x| [x.0, x.1, x.2][which])
                    .filter(|v| v.is_finite())
                    .collect()
            })
            .unwrap_or_default();
        mean_sd(&v)
    };
    let thesis_ns = [50usize, 150, 250, 450];
    let mut claims = Vec::new();
    let mut body = format!(
        "Gibbs: {} sweeps, {} burn-in (thesis 100/50), {} repeats (thesis 10 [I]), α = 1, \
         M = D, no size cap, all N points, noise-free observations of §5.1 functions (each with at \
         least two groups, thesis §8.5.1).\n\n{}",
        prof.e1_sweeps,
        prof.e1_burn_in,
        of_n(repeats, prof.e1_repeats),
        tally.note(&store)
    );
    if args.split_merge > 0 {
        body.push_str(&format!(
            "**Variant (not the thesis' sampler): `--split-merge {}`**, that many split-merge \
             Metropolis–Hastings proposals after every sweep (gp-core's opt-in move; same \
             posterior).\n\n",
            args.split_merge
        ));
    }
    if args.noise_free_support {
        body.push_str(
            "**Variant [A]: `--noise-free-support`**, the §5.1 functions without the extra unit \
             noise ε' on their support values (y_s = chol(K_ss)ᵀ ε), so each function is a \
             draw of the additive GP the sampler assumes.\n\n",
        );
    }
    let mut all_within = (0usize, 0usize);
    let mut worst = (0.0f64, String::new());
    for (which, name, thesis, file) in [
        (
            0usize,
            "Table 8.1 — fraction of together pairs recovered",
            THESIS_T81,
            "table8_1.csv",
        ),
        (
            1,
            "Table 8.2 — fraction of apart pairs recovered",
            THESIS_T82,
            "table8_2.csv",
        ),
    ] {
        let mut header = vec!["D".to_string()];
        for &n in &prof.e1_ns {
            header.push(format!("N={n} ours"));
            header.push(format!("N={n} thesis"));
        }
        let mut rows = Vec::new();
        for &d in &prof.e1_dims {
            let mut row = vec![d.to_string()];
            for &n in &prof.e1_ns {
                let (m, s) = stat(12, d, n, 1.0, which);
                row.push(format!("{}{partial}", pm(m, s)));
                let th = thesis
                    .iter()
                    .find(|(td, _)| *td == d)
                    .and_then(|(_, v)| thesis_ns.iter().position(|&x| x == n).map(|i| v[i]));
                match th {
                    Some((tm, ts)) => {
                        row.push(pm(tm, ts));
                        if m.is_finite() {
                            let tol = if which == 1 && d == 5 { 0.25 } else { 0.15 };
                            let dev = (m - tm).abs();
                            all_within.1 += 1;
                            if dev <= tol {
                                all_within.0 += 1;
                            }
                            if dev - tol > worst.0 {
                                worst =
                                    (dev - tol, format!("{name} D={d} N={n}: {m:.2} vs {tm:.2}"));
                            }
                        }
                    }
                    None => row.push("–".into()),
                }
            }
            rows.push(row);
        }
        write_csv(&dir.join(file), &header, &rows)?;
        body.push_str(&format!("### {name}\n\n{}\n", md_table(&header, &rows)));
    }
    // Table 8.3.
    let alphas = [0.2, 0.5, 1.0, 2.0, 5.0];
    let mut header = vec!["alpha".to_string()];
    for &n in &prof.e1_ns_alpha {
        header.push(format!("N={n} ours"));
        header.push(format!("N={n} thesis"));
    }
    let t83_ns = [50usize, 150, 250, 350, 450];
    let mut rows = Vec::new();
    for (ai, &alpha) in alphas.iter().enumerate() {
        let mut row = vec![format!("{alpha}")];
        for &n in &prof.e1_ns_alpha {
            let (m, s) = stat(3, 10, n, alpha, 2);
            row.push(format!("{m:.3}±{s:.3}{partial}"));
            match t83_ns.iter().position(|&x| x == n) {
                Some(i) => {
                    let (tm, ts) = THESIS_T83[ai][i];
                    row.push(format!("{tm:.3}±{ts:.3}"));
                    if m.is_finite() {
                        all_within.1 += 1;
                        let dev = (m - tm).abs();
                        if dev <= 0.15 {
                            all_within.0 += 1;
                        }
                        if dev - 0.15 > worst.0 {
                            worst = (
                                dev - 0.15,
                                format!("Table 8.3 α={alpha} N={n}: {m:.3} vs {tm:.3}"),
                            );
                        }
                    }
                }
                None => row.push("–".into()),
            }
        }
        rows.push(row);
    }
    write_csv(&dir.join("table8_3.csv"), &header, &rows)?;
    body.push_str(&format!(
        "### Table 8.3 — Rand index vs α (D = 10)\n\n{}\n",
        md_table(&header, &rows)
    ));
    claims.push(Claim {
        claim: "E1: every Table 8.1–8.3 cell near the thesis mean".into(),
        reference: "±0.15 (±0.25 for Table 8.2, D=5)".into(),
        ours: format!(
            "{}/{} cells within{}",
            all_within.0,
            all_within.1,
            if worst.1.is_empty() {
                String::new()
            } else {
                format!("; worst: {}", worst.1)
            }
        ),
        rule: "all cells within tolerance".into(),
        pass: all_within.1 > 0 && all_within.0 == all_within.1,
    });
    // Trends: together rises with N (for each D with > 1 N), falls with D (for each N).
    let ns = &prof.e1_ns;
    let dims = &prof.e1_dims;
    let mut rise = (0, 0);
    for &d in dims.iter().filter(|&&d| d > 2) {
        if ns.len() >= 2 {
            let a = stat(12, d, ns[0], 1.0, 0).0;
            let b = stat(12, d, *ns.last().unwrap(), 1.0, 0).0;
            rise.1 += 1;
            if b >= a - 0.02 {
                rise.0 += 1;
            }
        }
    }
    let mut fall = (0, 0);
    let dd: Vec<usize> = dims.iter().copied().filter(|&d| d > 2).collect();
    for &n in ns {
        if dd.len() >= 2 {
            let a = stat(12, dd[0], n, 1.0, 0).0;
            let b = stat(12, *dd.last().unwrap(), n, 1.0, 0).0;
            fall.1 += 1;
            if b <= a + 0.02 {
                fall.0 += 1;
            }
        }
    }
    claims.push(Claim {
        claim: "E1: together-rate rises with N and falls with D".into(),
        reference: "Table 8.1 trends".into(),
        ours: format!(
            "rises with N for {}/{} D; falls with D for {}/{} N (first vs last, 0.02 slack)",
            rise.0, rise.1, fall.0, fall.1
        ),
        rule: "all comparisons hold".into(),
        pass: rise.1 + fall.1 > 0 && rise.0 == rise.1 && fall.0 == fall.1,
    });
    let mut spread_max = 0.0f64;
    let mut rand_rise = true;
    for &n in &prof.e1_ns_alpha {
        let v: Vec<f64> = alphas.iter().map(|&a| stat(3, 10, n, a, 2).0).collect();
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        spread_max = spread_max.max(hi - lo);
    }
    if prof.e1_ns_alpha.len() >= 2 {
        for &a in &alphas {
            let first = stat(3, 10, prof.e1_ns_alpha[0], a, 2).0;
            let last = stat(3, 10, *prof.e1_ns_alpha.last().unwrap(), a, 2).0;
            rand_rise &= last >= first - 0.01;
        }
    }
    claims.push(Claim {
        claim: "E1: Rand index rises with N and is insensitive to α".into(),
        reference: "Table 8.3: spread across α ≤ 0.02 per N".into(),
        ours: format!(
            "largest spread across α {spread_max:.3}; rises with N for every α: {rand_rise}"
        ),
        rule: "spread ≤ 0.02 and rises with N".into(),
        pass: spread_max <= 0.02 && rand_rise,
    });
    finish_gated(
        &dir,
        "Chapter 8 — E1: decomposition recovery (Tables 8.1–8.3)",
        args,
        &body,
        claims,
        (repeats, prof.e1_repeats),
        t0.elapsed().as_secs_f64(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Thesis §8.5.1: every E1 function has at least two groups (so Table 8.2 has an apart pair
    /// for D = 2), and at most 3 dims per group.
    #[test]
    fn e1_functions_have_at_least_two_groups() {
        for d in [2usize, 3, 5] {
            let mut fc = AdditiveDrawConfig::ch8_skl(d);
            fc.n_support = 40;
            fc.grid_points = [2, 2, 2, 2];
            fc.n_refine = 1;
            let mut first_draw_single = 0;
            for r in 0..12u64 {
                let fseed = sub_seed(7, "e1-test", r);
                let f = draw_function(&fc, fseed).unwrap();
                assert!(f.groups().len() >= 2, "D={d}: {:?}", f.groups());
                assert!(f.groups().iter().all(|g| g.len() <= 3));
                let plain = AdditiveGpDraw::new(&fc, fseed).unwrap();
                if plain.groups().len() < 2 {
                    first_draw_single += 1;
                } else {
                    // A qualifying first draw is kept as it is.
                    assert_eq!(plain.groups(), f.groups());
                }
            }
            if d == 2 {
                // The plain §5.1 rule gives one group w.p. 5/6: the redraw is exercised.
                assert!(first_draw_single > 0);
            }
        }
        let mut fc = AdditiveDrawConfig::ch8_skl(1);
        fc.n_support = 10;
        assert!(draw_function(&fc, 1).is_err());
    }

    /// The two E1 variants run: split-merge proposals after each sweep and support values
    /// without the extra unit noise give valid pair fractions, and the noise-free support
    /// changes the function the chain sees (a different draw from the same seed).
    #[test]
    fn e1_variants_run_and_change_what_they_say() {
        let mut prof = Prof::of(crate::reproduce::Profile::Smoke);
        prof.e1_sweeps = 3;
        prof.e1_burn_in = 1;
        for (split_merge, noise_free) in [(0, false), (2, false), (0, true)] {
            let (t, a, r) = chain_stats(5, 25, 1.0, 0, &prof, 3, split_merge, noise_free).unwrap();
            for v in [a, r] {
                assert!((0.0..=1.0).contains(&v), "{split_merge} {noise_free}: {v}");
            }
            assert!(t.is_nan() || (0.0..=1.0).contains(&t));
        }
        let mut fc = AdditiveDrawConfig::ch8_skl(5);
        fc.n_support = 40;
        fc.grid_points = [2, 2, 2, 2];
        fc.n_refine = 1;
        let noisy = draw_function(&fc, 11).unwrap();
        fc.value_noise_std = 0.0;
        let clean = draw_function(&fc, 11).unwrap();
        assert_eq!(noisy.groups(), clean.groups());
        let x = [0.3; 5];
        assert_ne!(noisy.eval(&x).unwrap(), clean.eval(&x).unwrap());
    }
}
