//! E2 (Figs 8-8/8-10: Add-GP-UCB with learned structure on the §5.1 synthetic additive GP
//! draws) and E3 (Fig. 8-11: the same on robot pushing 14-D), spec ch. 8 §6 E2/E3, §2, §7.
//!
//! Every arm is [`ebo_ensemble::SklOptimizer`] (SKL + Add-GP-UCB, §2.3, one query per
//! iteration, 1 uniform initial point [I]) with the structure from
//! [`StructureSource`]: Known (true `z`, E2 only), NP (one group), FP (all singletons),
//! Gibbs (§2.2, max-likelihood sample), PL-1 (as many prior draws of `z` as the Gibbs run
//! samples, `sweeps · D`, best by likelihood) and PL-2 (5 prior draws). The structure is
//! re-learned every `relearn` iterations (50 [T]). E2 uses the known kernel hyperparameters of
//! the draw; E3 re-fits them by per-group ML-II at each re-learning [I].
//!
//! Metrics (§6): simple regret `r_t = f* − max_{τ≤t} f(x_τ)` and averaged cumulative regret
//! `R_t`, with noise-free values; `t` counts queries including the initial one.

use super::jobs::{
    finish_gated, nan_f64, nan_vec, of_n, prefix_repeats, profile_name, stem, JobId, Store, Tally,
};
use super::util::{
    band_of, labels_of, md_table, mean_sd, plot_bands, pm, regrets, write_csv, BandPanel, JsonlSink,
};
use super::Prof;
use crate::reproduce::{experiment_dir, progress, sub_seed, Claim, ReproduceArgs};
use anyhow::Context;
use bo_acquisition::Objective;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw};
use ebo_ensemble::skl::{gibbs_visits, Ml2Settings, StructureSource};
use ebo_ensemble::{BatchOptimizer, SklConfig, SklOptimizer};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

/// One finished run: the noise-free value of every query (a job of the E2/E3 store).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct SeqRun {
    #[serde(with = "nan_vec")]
    pub values: Vec<f64>,
    pub failures: usize,
    #[serde(with = "nan_f64")]
    pub secs: f64,
    pub final_z: Option<Vec<usize>>,
}

/// An E2 job's result: the run and what the report needs of its function (so a loaded job
/// does not redraw it).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct E2Job {
    run: SeqRun,
    #[serde(with = "nan_f64")]
    f_star: f64,
    true_z: Vec<usize>,
}

/// Runs `opt` for `t_max` queries on `obj`: observations from `eval_noisy` with the noise
/// stream of query `t` (the same for every arm), regret values from the noise-free `eval`.
/// A failed evaluation is told as a failure and contributes the worst value seen so far.
fn run_seq(
    opt: &mut SklOptimizer,
    obj: &dyn Objective,
    t_max: usize,
    noise_seed: u64,
) -> anyhow::Result<SeqRun> {
    let t0 = Instant::now();
    let mut values = Vec::with_capacity(t_max);
    let mut failures = 0;
    for t in 0..t_max {
        let x = opt.ask(1)?.remove(0);
        let mut rng = super::util::noise_rng(noise_seed, t as u64, 0);
        match obj.eval_noisy(&x, &mut rng) {
            Ok(y) if y.is_finite() => {
                opt.tell(&x, y)?;
                values.push(obj.eval(&x).unwrap_or(y));
            }
            other => {
                failures += 1;
                opt.tell_failure(&x, &format!("{other:?}"))?;
                let worst = values.iter().copied().fold(f64::INFINITY, f64::min);
                values.push(if worst.is_finite() { worst } else { f64::NAN });
            }
        }
    }
    Ok(SeqRun {
        values,
        failures,
        secs: t0.elapsed().as_secs_f64(),
        final_z: opt.state().z.clone(),
    })
}

/// The arms of §6 E2 (without Known for E3).
fn arms(d: usize, truth: Option<Vec<usize>>, cfg: &SklConfig) -> Vec<(String, StructureSource)> {
    let mut v = Vec::new();
    if let Some(z) = truth {
        v.push(("Known".to_string(), StructureSource::Fixed(z)));
    }
    v.push(("NP".into(), StructureSource::Fixed(vec![0; d])));
    v.push(("FP".into(), StructureSource::Fixed((0..d).collect())));
    v.push(("Gibbs".into(), StructureSource::Gibbs));
    v.push((
        "PL-1".into(),
        StructureSource::RandomBest {
            n: gibbs_visits(&cfg.gibbs, d),
        },
    ));
    v.push(("PL-2".into(), StructureSource::RandomBest { n: 5 }));
    v
}

/// `mean(a) ≤ mean(b) + 2·SE(a − b)`: "a is as good as b or better, within noise".
pub(crate) fn within_noise(a: &[f64], b: &[f64]) -> (bool, f64, f64, f64) {
    let (ma, sa) = mean_sd(a);
    let (mb, sb) = mean_sd(b);
    let se = (sa * sa / a.len().max(1) as f64 + sb * sb / b.len().max(1) as f64).sqrt();
    (ma <= mb + 2.0 * se, ma, mb, se)
}

/// Final values per (problem, arm): `(r_T, R_T)` of every repeat.
type Finals = BTreeMap<(usize, String), Vec<(f64, f64)>>;

/// Per-problem ordering claims of E2 (`key` = D, or 0 for push in E3).
fn ordering_claims(what: &str, key: usize, finals: &Finals, known: bool) -> Vec<Claim> {
    let get = |arm: &str, which: usize| -> Vec<f64> {
        finals
            .get(&(key, arm.to_string()))
            .map(|v| v.iter().map(|p| [p.0, p.1][which]).collect())
            .unwrap_or_default()
    };
    let mean = |arm: &str, which: usize| mean_sd(&get(arm, which)).0;
    let mut claims = Vec::new();
    let metrics = ["r_T", "R_T"];
    if known {
        let mut ok = true;
        let mut ours = Vec::new();
        for (w, name) in metrics.iter().enumerate() {
            let (pass, mg, mk, se) = within_noise(&get("Gibbs", w), &get("Known", w));
            ok &= pass;
            ours.push(format!(
                "{name}: Gibbs {mg:.4}, Known {mk:.4} (2·SE {:.4})",
                2.0 * se
            ));
        }
        claims.push(Claim {
            claim: format!("{what}: Gibbs ≈ Known (r_T and R_T)"),
            reference: "figure-only ordering (Figs 8-8/8-10)".into(),
            ours: ours.join("; "),
            rule: "[A] mean(Gibbs) ≤ mean(Known) + 2·SE of the difference, both metrics".into(),
            pass: ok,
        });
    }
    for (chain, label) in [
        (vec!["Gibbs", "PL-1", "PL-2"], "Gibbs < PL-1 < PL-2"),
        (vec!["Gibbs", "NP"], "Gibbs < NP"),
    ] {
        let mut ok = true;
        let mut ours = Vec::new();
        for (w, name) in metrics.iter().enumerate() {
            let ms: Vec<f64> = chain.iter().map(|a| mean(a, w)).collect();
            ok &= ms.windows(2).all(|p| p[0] < p[1]);
            ours.push(format!(
                "{name}: {}",
                chain
                    .iter()
                    .zip(&ms)
                    .map(|(a, m)| format!("{a} {m:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        claims.push(Claim {
            claim: format!("{what}: {label} (r_T and R_T)"),
            reference: "figure-only ordering (Figs 8-8/8-10)".into(),
            ours: ours.join("; "),
            rule: "[A] strict order of the means over repeats at T, both metrics".into(),
            pass: ok,
        });
    }
    claims
}

/// Rows `(key, arm, r_T mean±sd, R_T mean±sd, seconds)` and curves for CSV/markdown.
#[allow(clippy::type_complexity)]
fn tables(
    key_name: &str,
    runs: &BTreeMap<(usize, String), Vec<SeqRun>>,
    f_star: &BTreeMap<(usize, usize), f64>,
    profile_repeats: usize,
) -> (Vec<String>, Vec<Vec<String>>, Vec<Vec<String>>, Finals) {
    let header = vec![
        key_name.to_string(),
        "method".into(),
        "repeats".into(),
        "r_T".into(),
        "R_T".into(),
        "failures".into(),
        "seconds/run".into(),
    ];
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    let mut finals = Finals::new();
    for ((key, arm), rs) in runs {
        let mut r_runs = Vec::new();
        let mut big_runs = Vec::new();
        for (rep, run) in rs.iter().enumerate() {
            let fs = f_star[&(*key, rep)];
            let (r, big) = regrets(fs, &run.values);
            finals.entry((*key, arm.clone())).or_default().push((
                *r.last().unwrap_or(&f64::NAN),
                *big.last().unwrap_or(&f64::NAN),
            ));
            r_runs.push(r);
            big_runs.push(big);
        }
        let fin = &finals[&(*key, arm.clone())];
        let (rm, rs_) = mean_sd(&fin.iter().map(|p| p.0).collect::<Vec<_>>());
        let (bm, bs) = mean_sd(&fin.iter().map(|p| p.1).collect::<Vec<_>>());
        let secs = mean_sd(&rs.iter().map(|r| r.secs).collect::<Vec<_>>()).0;
        rows.push(vec![
            key.to_string(),
            arm.clone(),
            of_n(rs.len(), profile_repeats),
            pm(rm, rs_),
            pm(bm, bs),
            rs.iter().map(|r| r.failures).sum::<usize>().to_string(),
            format!("{secs:.2}"),
        ]);
        let (rb, bb) = (band_of(&r_runs), band_of(&big_runs));
        for (a, b) in rb.iter().zip(&bb) {
            curves.push(vec![
                key.to_string(),
                arm.clone(),
                format!("{}", a.0),
                format!("{:.6}", a.1),
                format!("{:.6}", a.2),
                format!("{:.6}", b.1),
                format!("{:.6}", b.2),
            ]);
        }
    }
    (header, rows, curves, finals)
}

fn curve_header(key_name: &str) -> Vec<String> {
    [key_name, "method", "t", "r_mean", "r_sd", "R_mean", "R_sd"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// Band panels (r_t, R_t) per key from the curve rows.
fn panels(title: &str, key: usize, curves: &[Vec<String>], with_big: bool) -> Vec<BandPanel> {
    type Row = (f64, f64, f64, f64, f64);
    let mut by_arm: BTreeMap<String, Vec<Row>> = BTreeMap::new();
    for c in curves.iter().filter(|c| c[0] == key.to_string()) {
        let p = |i: usize| c[i].parse::<f64>().unwrap_or(f64::NAN);
        by_arm
            .entry(c[1].clone())
            .or_default()
            .push((p(2), p(3), p(4), p(5), p(6)));
    }
    let order = ["Known", "Gibbs", "PL-1", "PL-2", "NP", "FP"];
    let mut arms: Vec<&String> = by_arm.keys().collect();
    arms.sort_by_key(|a| order.iter().position(|o| o == a).unwrap_or(99));
    let mk = |ylabel: &str, big: bool| BandPanel {
        title: format!("{title}: {ylabel}"),
        xlabel: "t".into(),
        ylabel: ylabel.into(),
        curves: arms
            .iter()
            .map(|a| {
                (
                    a.to_string(),
                    by_arm[*a]
                        .iter()
                        .map(|v| {
                            if big {
                                (v.0, v.3, v.4)
                            } else {
                                (v.0, v.1, v.2)
                            }
                        })
                        .collect(),
                )
            })
            .collect(),
    };
    let mut v = vec![mk("simple regret r_t", false)];
    if with_big {
        v.push(mk("avg cumulative regret R_t", true));
    }
    v
}

/// The §5.1 function of `(D, repeat)` with the profile's support size and max-search grid.
pub(crate) fn skl_function(
    d: usize,
    repeat: usize,
    support: usize,
    grid: [usize; 4],
    seed: u64,
    tag: &str,
) -> anyhow::Result<AdditiveGpDraw> {
    Ok(AdditiveGpDraw::new(
        &skl_function_config(d, support, grid),
        skl_function_seed(seed, tag, d, repeat),
    )?)
}

/// The draw settings of [`skl_function`].
pub(crate) fn skl_function_config(
    d: usize,
    support: usize,
    grid: [usize; 4],
) -> AdditiveDrawConfig {
    let mut fc = AdditiveDrawConfig::ch8_skl(d);
    fc.n_support = support;
    fc.grid_points = grid;
    fc
}

/// The seed of [`skl_function`]'s draw.
pub(crate) fn skl_function_seed(seed: u64, tag: &str, d: usize, repeat: usize) -> u64 {
    sub_seed(seed, tag, (d * 1000 + repeat) as u64)
}

/// The §5.1 functions `fjobs[i]` (`(D, repeat)`) for every `i` that some pending job in
/// `pending` needs (`fn_of(job)`), drawn in parallel; the others stay `None`.
pub(crate) fn draw_needed(
    fjobs: &[(usize, usize)],
    pending: &[usize],
    fn_of: impl Fn(usize) -> usize,
    draw: impl Fn(usize, usize) -> anyhow::Result<AdditiveGpDraw> + Sync,
) -> anyhow::Result<Vec<Option<AdditiveGpDraw>>> {
    let needed: std::collections::BTreeSet<usize> = pending.iter().map(|&j| fn_of(j)).collect();
    (0..fjobs.len())
        .into_par_iter()
        .map(|fi| {
            needed
                .contains(&fi)
                .then(|| draw(fjobs[fi].0, fjobs[fi].1))
                .transpose()
        })
        .collect()
}

/// E2: Add-GP-UCB with Known / NP / FP / Gibbs / PL-1 / PL-2 structures on §5.1 functions.
/// At `--profile full` every run is a job of the experiment's store ([`super::jobs`]);
/// `--repeats k` runs the first `k` functions per D (claims NOT RUN below the profile's).
pub fn e2(args: &ReproduceArgs, prof: &Prof) -> anyhow::Result<Vec<Claim>> {
    e2_with(args, prof, args.profile == crate::reproduce::Profile::Full)
}

/// [`e2`] with the job store on or off (`store`).
pub(crate) fn e2_with(
    args: &ReproduceArgs,
    prof: &Prof,
    store: bool,
) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let repeats = prefix_repeats(args, "e2", prof.e2_repeats)?;
    let dir = experiment_dir(args, "ch8", "e2")?;
    let store = Store::open(args, "e2", "", store)?;
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let fjobs: Vec<(usize, usize)> = prof
        .e2_dims
        .iter()
        .flat_map(|&d| (0..repeats).map(move |r| (d, r)))
        .collect();
    // Known's structure is the function's own, filled in when the job runs (the key names
    // the function instead).
    let mut jobs = Vec::new();
    let mut ids = Vec::new();
    for (fi, &(d, r)) in fjobs.iter().enumerate() {
        let mut cfg = SklConfig::new(d)?;
        cfg.relearn_every = prof.e2_relearn;
        cfg.gibbs.sweeps = prof.e2_sweeps;
        cfg.gibbs.burn_in = prof.e2_sweeps / 2;
        cfg.acq.n_random = prof.e2_acq_random;
        cfg.seed = sub_seed(args.seed, "e2-run", (d * 1000 + r) as u64);
        for (label, source) in arms(d, Some(Vec::new()), &cfg) {
            let c = SklConfig {
                source,
                ..cfg.clone()
            };
            let mut config = serde_json::to_value(&c)?;
            if label == "Known" {
                config["source"] = serde_json::json!("Fixed(the function's true z)");
            }
            ids.push(JobId {
                stem: stem(&[&format!("D{d}"), &format!("r{r}"), &label]),
                key: serde_json::json!({
                    "experiment": "e2", "profile": profile_name(args.profile),
                    "master_seed": args.seed, "D": d, "repeat": r, "method": label,
                    "iterations": prof.e2_iterations,
                    "function": format!("{:?}", skl_function_config(d, prof.e2_support,
                        prof.e2_grid)),
                    "function_seed": skl_function_seed(args.seed, "e2-fn", d, r),
                    "config": config,
                }),
            });
            jobs.push((fi, d, r, label, c));
        }
    }
    let bar = progress(args, jobs.len() as u64, "ch8 e2");
    let order: Vec<usize> = (0..jobs.len()).collect();
    let done = store.run_all(
        &ids,
        &order,
        |pending| {
            draw_needed(
                &fjobs,
                pending,
                |j| jobs[j].0,
                |d, r| skl_function(d, r, prof.e2_support, prof.e2_grid, args.seed, "e2-fn"),
            )
        },
        |funcs, i| {
            let (fi, d, _, label, cfg) = &jobs[i];
            let f = funcs[*fi].as_ref().context("E2 function not drawn")?;
            let true_z = labels_of(f.groups(), *d);
            let mut cfg = cfg.clone();
            if label == "Known" {
                cfg.source = StructureSource::Fixed(true_z.clone());
            }
            let run = SklOptimizer::new(f.bounds(), cfg.clone())
                .map_err(anyhow::Error::from)
                .and_then(|mut o| run_seq(&mut o, f, prof.e2_iterations, cfg.seed))?;
            Ok(E2Job {
                run,
                f_star: f.optimum().unwrap_or(f64::NAN),
                true_z,
            })
        },
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    let mut runs: BTreeMap<(usize, String), Vec<SeqRun>> = BTreeMap::new();
    let mut f_star = BTreeMap::new();
    let mut tally = Tally::default();
    for ((_, d, r, label, _), job) in jobs.into_iter().zip(done) {
        tally.add(&format!("D = {d}"), &job);
        let E2Job {
            run,
            f_star: fs,
            true_z,
        } = job.result;
        f_star.insert((d, r), fs);
        log.write(&serde_json::json!({
            "exp": "e2", "D": d, "repeat": r, "method": label, "f_star": fs,
            "values": run.values, "failures": run.failures, "seconds": run.secs,
            "final_z": run.final_z, "true_z": true_z, "cpu_s": job.cpu_s,
            "loaded": job.loaded,
        }))?;
        runs.entry((d, label)).or_default().push(run);
    }
    let (header, rows, curves, finals) = tables("D", &runs, &f_star, prof.e2_repeats);
    write_csv(&dir.join("summary.csv"), &header, &rows)?;
    write_csv(&dir.join("curves.csv"), &curve_header("D"), &curves)?;
    let mut figs = Vec::new();
    for &d in &prof.e2_dims {
        figs.extend(panels(&format!("D = {d}"), d, &curves, true));
    }
    plot_bands(&dir.join("fig8-8.png"), &figs, 2)?;
    let mut claims = Vec::new();
    for &d in &prof.e2_dims {
        claims.extend(ordering_claims(&format!("E2 D={d}"), d, &finals, true));
    }
    // Regret drops right after re-learning (t = 100, 150) for D = 20, 30.
    for &d in prof.e2_dims.iter().filter(|&&d| d == 20 || d == 30) {
        let gibbs: Vec<Vec<f64>> = runs
            .get(&(d, "Gibbs".to_string()))
            .map(|rs| {
                rs.iter()
                    .enumerate()
                    .map(|(rep, run)| regrets(f_star[&(d, rep)], &run.values).0)
                    .collect()
            })
            .unwrap_or_default();
        let band = band_of(&gibbs);
        let relearn_ts: Vec<usize> = [100usize, 150]
            .into_iter()
            .filter(|&t| t + 10 <= band.len() && t > 10)
            .collect();
        let (ours, pass) = if relearn_ts.is_empty() {
            (
                format!("not evaluated: T = {} < 160", prof.e2_iterations),
                false,
            )
        } else {
            // r_t is indexed from t = 1; the structure learned at iteration t is used from
            // query t + 1 (one initial point).
            let drop = |a: usize, b: usize| band[a - 1].1 - band[b - 1].1;
            let parts: Vec<(bool, String)> = relearn_ts
                .iter()
                .map(|&t| {
                    let after = drop(t + 1, t + 11);
                    let before = drop(t - 9, t + 1);
                    (
                        after > before,
                        format!("t={t}: drop after {after:.4} vs before {before:.4}"),
                    )
                })
                .collect();
            (
                parts
                    .iter()
                    .map(|p| p.1.clone())
                    .collect::<Vec<_>>()
                    .join("; "),
                parts.iter().all(|p| p.0),
            )
        };
        claims.push(Claim {
            claim: format!("E2 D={d}: visible drop of Gibbs' r_t right after re-learning"),
            reference: "figure-only (Fig. 8-10, t = 100, 150)".into(),
            ours,
            rule: "[A] mean decrease of r over the 10 queries after the re-learning exceeds \
                   the decrease over the 10 before"
                .into(),
            pass,
        });
    }
    let body = format!(
        "Add-GP-UCB (§2.3, `β_t = |A_m| log 2t`, `/5` for D > 10) with SKL's SE components \
         (`s² = 5`, `1/ℓ² = 50`, noise 1e-4 per group, the §5.1 functions' own kernel). \
         Sizes of this profile: D ∈ {:?}, {} repeats (functions) per D, T = {} queries \
         (1 uniform initial point), structure re-learned every {} iterations, Gibbs {} sweeps \
         (burn-in {}), PL-1 = `sweeps·D` prior draws, PL-2 = 5, {} random candidates + one \
         L-BFGS run per group, {} support points per function, max-search grid {:?}. \
         Spec (full): D ∈ {{2,5,10,20,30,50}}, 50 repeats, T = 500, 100 sweeps.\n\n\
         Regret at T (mean±sd over repeats):\n\n{}\n\nFigure: `fig8-8.png` (mean ± 1 sd bands); \
         curves in `curves.csv`; one JSON line per run in `runs.jsonl`.\n\n\
         Rules: the §6 orderings are figure-only; we compare means over repeats at T ([A]).\n\n\
         {}",
        prof.e2_dims,
        of_n(repeats, prof.e2_repeats),
        prof.e2_iterations,
        prof.e2_relearn,
        prof.e2_sweeps,
        prof.e2_sweeps / 2,
        prof.e2_acq_random,
        prof.e2_support,
        prof.e2_grid,
        md_table(&header, &rows),
        tally.note(&store)
    );
    finish_gated(
        &dir,
        "Chapter 8 — E2: Add-GP-UCB with learned structure (Figs 8-8, 8-10)",
        args,
        &body,
        claims,
        (repeats, prof.e2_repeats),
        t0.elapsed().as_secs_f64(),
    )
}

/// E3: NP / FP / Gibbs / PL-1 / PL-2 on push 14-D with ML-II at each re-learning. At
/// `--profile full` every run is a job of the experiment's store ([`super::jobs`]);
/// `--repeats k` runs the first `k` repeats (the claim NOT RUN below the profile's).
pub fn e3(args: &ReproduceArgs, prof: &Prof) -> anyhow::Result<Vec<Claim>> {
    e3_with(args, prof, args.profile == crate::reproduce::Profile::Full)
}

/// [`e3`] with the job store on or off (`store`).
pub(crate) fn e3_with(
    args: &ReproduceArgs,
    prof: &Prof,
    store: bool,
) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let repeats = prefix_repeats(args, "e3", prof.e3_repeats)?;
    let dir = experiment_dir(args, "ch8", "e3")?;
    let store = Store::open(args, "e3", "", store)?;
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let obj = bo_benchmarks::push14();
    let d = obj.dim();
    let f_star_push = obj.optimum().unwrap_or(11.073);
    let mut jobs = Vec::new();
    let mut ids = Vec::new();
    for r in 0..repeats {
        let mut cfg = SklConfig::new(d)?;
        cfg.relearn_every = prof.e2_relearn;
        cfg.gibbs.sweeps = prof.e3_sweeps;
        cfg.gibbs.burn_in = prof.e3_sweeps / 2;
        cfg.acq.n_random = prof.e2_acq_random;
        cfg.ml2 = Some(Ml2Settings {
            n_random: prof.e3_ml2_random,
            ..Ml2Settings::default()
        });
        cfg.seed = sub_seed(args.seed, "e3-run", r as u64);
        for (label, source) in arms(d, None, &cfg) {
            let c = SklConfig {
                source,
                ..cfg.clone()
            };
            ids.push(JobId {
                stem: stem(&[&format!("r{r}"), &label]),
                key: serde_json::json!({
                    "experiment": "e3", "profile": profile_name(args.profile),
                    "master_seed": args.seed, "problem": "push 14-D", "repeat": r,
                    "method": label, "iterations": prof.e3_iterations,
                    "config": serde_json::to_value(&c)?,
                }),
            });
            jobs.push((r, label, c));
        }
    }
    let bar = progress(args, jobs.len() as u64, "ch8 e3");
    let order: Vec<usize> = (0..jobs.len()).collect();
    let done = store.run_all(
        &ids,
        &order,
        |_| Ok(()),
        |_, i| {
            let cfg = &jobs[i].2;
            SklOptimizer::new(obj.bounds(), cfg.clone())
                .map_err(anyhow::Error::from)
                .and_then(|mut o| run_seq(&mut o, &obj, prof.e3_iterations, cfg.seed))
        },
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    let mut runs: BTreeMap<(usize, String), Vec<SeqRun>> = BTreeMap::new();
    let mut f_star = BTreeMap::new();
    let mut tally = Tally::default();
    for ((r, label, _), job) in jobs.into_iter().zip(done) {
        tally.add(&label, &job);
        let run = job.result;
        f_star.insert((0, r), f_star_push);
        log.write(&serde_json::json!({
            "exp": "e3", "repeat": r, "method": label, "f_star": f_star_push,
            "values": run.values, "failures": run.failures, "seconds": run.secs,
            "final_z": run.final_z, "cpu_s": job.cpu_s, "loaded": job.loaded,
        }))?;
        runs.entry((0, label)).or_default().push(run);
    }
    let (header, mut rows, curves, _) = tables("problem", &runs, &f_star, prof.e3_repeats);
    for row in &mut rows {
        row[0] = "push 14-D".into();
    }
    write_csv(&dir.join("summary.csv"), &header, &rows)?;
    write_csv(&dir.join("curves.csv"), &curve_header("problem"), &curves)?;
    plot_bands(
        &dir.join("fig8-11.png"),
        &panels("push 14-D", 0, &curves, false),
        1,
    )?;
    // "Gibbs lowest regret throughout": mean r_t at t = T/4, T/2, 3T/4, T.
    let t_max = prof.e3_iterations;
    let checks: Vec<usize> = [t_max / 4, t_max / 2, 3 * t_max / 4, t_max]
        .into_iter()
        .filter(|&t| t >= 1)
        .collect();
    let mean_r = |arm: &str, t: usize| -> f64 {
        let v: Vec<f64> = runs
            .get(&(0, arm.to_string()))
            .map(|rs| {
                rs.iter()
                    .map(|run| regrets(f_star_push, &run.values).0[t - 1])
                    .collect()
            })
            .unwrap_or_default();
        mean_sd(&v).0
    };
    let others = ["NP", "FP", "PL-1", "PL-2"];
    let mut pass = true;
    let mut ours = Vec::new();
    for &t in &checks {
        let g = mean_r("Gibbs", t);
        let best_other = others
            .iter()
            .map(|a| (a, mean_r(a, t)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("arms");
        pass &= g < best_other.1;
        ours.push(format!(
            "t={t}: Gibbs {g:.3}, best other {} {:.3}",
            best_other.0, best_other.1
        ));
    }
    let claims = vec![Claim {
        claim: "E3 push 14-D: Gibbs has the lowest simple regret throughout".into(),
        reference: "figure-only (Fig. 8-11, r_t ≈ 2…10)".into(),
        ours: ours.join("; "),
        rule: "[A] mean r_t of Gibbs below every other arm's at t = T/4, T/2, 3T/4, T".into(),
        pass,
    }];
    let body = format!(
        "Add-GP-UCB (§2.3, `/5` since D = 14 > 10) on the push 14-D objective (§5.3; noisy \
         observations, regret from the noise-free reward, `f* = {f_star_push:.4}`). Component \
         hyperparameters re-fitted by per-group ML-II (gp-core `fit_group_hypers`: {} random \
         points + L-BFGS-B, [C] bounds) right after each structure choice [I]. Sizes of this \
         profile: {} repeats, T = {} queries (1 uniform initial point), re-learning every {} \
         iterations, Gibbs {} sweeps, PL-1 = `sweeps·D` draws, PL-2 = 5. Spec (full): \
         T = 500.\n\nRegret at T (mean±sd over repeats):\n\n{}\n\nFigure: `fig8-11.png`.\n\n{}",
        prof.e3_ml2_random,
        of_n(repeats, prof.e3_repeats),
        prof.e3_iterations,
        prof.e2_relearn,
        prof.e3_sweeps,
        md_table(&header, &rows),
        tally.note(&store)
    );
    finish_gated(
        &dir,
        "Chapter 8 — E3: Add-GP-UCB with learned structure on robot pushing (Fig. 8-11)",
        args,
        &body,
        claims,
        (repeats, prof.e3_repeats),
        t0.elapsed().as_secs_f64(),
    )
}
