//! E8 (Fig. 8-17): BlockOpt against per-component acquisitions on additive GPs with known
//! structure and hyperparameters (spec ch. 8 §6 E8, §3.5, §7; ch. 6 §5).
//!
//! * BlockOpt: EBO's acquisition `η(x) = (f* − μ(x))/σ(x)` (σ with the noise, §9 item 14) with
//!   the true `f*`, minimised by one pass of block-coordinate search over the groups in random
//!   order on the FULL additive GP (§3.5 with one query per iteration: `opt_n` uniform block
//!   points, then projected L-BFGS-B with central differences from the best). EBO's own
//!   `block_coordinate_batch` is tied to its Laplace leaf GP; the same algorithm is written
//!   here on gp-core's SE [`AdditiveGp`] (the §5.1 functions' kernel).
//! * Add-GP-UCB (`β_t = |A_m| log(2t)/5`), Add-MES-R and Add-MES-G (one max-value sample per
//!   group): bo-acquisition's BO loop with [`AdditiveModel::known`].
//!
//! Every arm starts from the same uniform initial point (per function) and observes the
//! noise-free function; metric: simple regret `r_t = f* − max_{τ≤t} f(x_τ)`.

use super::e2e3::{
    draw_needed, skl_function, skl_function_config, skl_function_seed, within_noise,
};
use super::jobs::{
    finish_gated, nan_f64, nan_vec, of_n, prefix_repeats, profile_name, stem, JobId, Store, Tally,
};
use super::util::{band_of, labels_of, md_table, mean_sd, plot_bands, pm, regrets, write_csv};
use super::util::{BandPanel, JsonlSink};
use super::Prof;
use crate::reproduce::{experiment_dir, progress, sub_seed, Claim, ReproduceArgs};
use anyhow::Context;
use bo_acquisition::{AdditiveModel, BoConfig, BoOptimizer, Method, Objective, ProblemSpec};
use bo_benchmarks::synthetic::AdditiveGpDraw;
use faer::Mat;
use gp_core::optim::{minimize_bounded, LbfgsbOptions};
use gp_core::structure::{fit_structure, groups_from_labels, StructureHypers};
use gp_core::{AdditiveGp, FitOptions, SeArd, Surrogate};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

const ARMS: [&str; 4] = ["BlockOpt", "Add-GP-UCB", "Add-MES-R", "Add-MES-G"];

/// `η` at every row of `xs`: `(f* − μ)/sqrt(v_f + σ²)`.
fn eta_many(gp: &AdditiveGp<SeArd>, xs: &Mat<f64>, f_star: f64) -> anyhow::Result<Vec<f64>> {
    let (m, v) = gp.predict_many(xs.as_ref())?;
    let noise = gp.noise_var();
    Ok(m.iter()
        .zip(&v)
        .map(|(&mu, &var)| (f_star - mu) / (var.max(0.0) + noise).max(1e-300).sqrt())
        .collect())
}

/// One BlockOpt query (§3.5 with `n_bo = 1`): block-coordinate minimisation of `η` from a
/// uniform anchor, groups in random order.
pub(crate) fn blockopt_next(
    gp: &AdditiveGp<SeArd>,
    f_star: f64,
    opt_n: usize,
    local_evals: usize,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Vec<f64>> {
    let d = gp.dim();
    let mut anchor: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
    let groups = gp.groups().to_vec();
    let mut order: Vec<usize> = (0..groups.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    for &m in &order {
        let dims = &groups[m];
        let rows = |us: &[Vec<f64>], anchor: &[f64]| {
            Mat::from_fn(us.len(), d, |i, j| {
                match dims.iter().position(|&k| k == j) {
                    Some(p) => us[i][p],
                    None => anchor[j],
                }
            })
        };
        let us: Vec<Vec<f64>> = (0..opt_n.max(1))
            .map(|_| dims.iter().map(|_| rng.random::<f64>()).collect())
            .collect();
        let g = eta_many(gp, &rows(&us, &anchor), f_star)?;
        let best0 = (0..us.len())
            .min_by(|&a, &b| g[a].total_cmp(&g[b]))
            .expect("opt_n >= 1");
        let (mut best_u, mut best_g) = (us[best0].clone(), g[best0]);
        let bounds = vec![(0.0, 1.0); dims.len()];
        let opts = LbfgsbOptions {
            max_evals: local_evals.max(2),
            ..LbfgsbOptions::default()
        };
        let anchor_now = anchor.clone();
        let mut f = |u: &[f64], grad: &mut [f64]| -> f64 {
            let h = 1e-6;
            let mut pts = vec![u.to_vec()];
            for j in 0..u.len() {
                let mut a = u.to_vec();
                let mut b = u.to_vec();
                a[j] = (u[j] + h).min(1.0);
                b[j] = (u[j] - h).max(0.0);
                pts.push(a);
                pts.push(b);
            }
            let v = match eta_many(gp, &rows(&pts, &anchor_now), f_star) {
                Ok(v) => v,
                Err(_) => return f64::INFINITY,
            };
            for j in 0..u.len() {
                let step = pts[1 + 2 * j][j] - pts[2 + 2 * j][j];
                grad[j] = if step > 0.0 {
                    (v[1 + 2 * j] - v[2 + 2 * j]) / step
                } else {
                    0.0
                };
            }
            v[0]
        };
        if local_evals > 0 {
            if let Ok(res) = minimize_bounded(&mut f, &best_u, &bounds, &opts) {
                if res.f.is_finite() && res.f < best_g {
                    (best_u, best_g) = (res.x, res.f);
                }
            }
        }
        let _ = best_g;
        for (p, &j) in dims.iter().enumerate() {
            anchor[j] = best_u[p].clamp(0.0, 1.0);
        }
    }
    Ok(anchor)
}

/// One E8 run: the noise-free value of every query (query 1 = the shared initial point).
fn run_arm(
    arm: &str,
    f: &AdditiveGpDraw,
    z: &[usize],
    prof: &Prof,
    seed: u64,
) -> anyhow::Result<(Vec<f64>, f64)> {
    let t0 = Instant::now();
    let d = f.dim();
    let f_star = f.optimum().unwrap_or(f64::NAN);
    let mut init_rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, "e8-init", 0));
    let x0: Vec<f64> = (0..d).map(|_| init_rng.random::<f64>()).collect();
    let y0 = f.eval(&x0)?;
    let mut values = vec![y0];
    let t_max = prof.e8_iterations;
    if arm == "BlockOpt" {
        let hypers = StructureHypers::skl(d)?;
        let mut xs = vec![x0];
        let mut ys = vec![y0];
        let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, "e8-blockopt", 0));
        while values.len() < t_max {
            let x = Mat::from_fn(ys.len(), d, |i, j| xs[i][j]);
            let gp = fit_structure(x.as_ref(), &ys, z, &hypers, FitOptions::default())?;
            let next = blockopt_next(&gp, f_star, prof.e8_opt_n, prof.e8_local_evals, &mut rng)?;
            let y = f.eval(&next)?;
            xs.push(next);
            ys.push(y);
            values.push(y);
        }
    } else {
        let method = match arm {
            "Add-GP-UCB" => Method::Ucb,
            "Add-MES-R" => Method::MesRff { k: 1 },
            _ => Method::MesGumbel { k: 1 },
        };
        let mut cfg = BoConfig::new(method, d);
        cfg.n_init = 1;
        cfg.seed = sub_seed(seed, "e8-bo", 0);
        cfg.n_candidates = prof.e8_candidates;
        cfg.optimizer.n_random = prof.e8_opt_n;
        cfg.optimizer.max_evals = prof.e8_local_evals.max(2);
        let mut add = AdditiveModel::known(z.to_vec())?;
        add.rff.n_features_total = prof.e8_rff_features;
        add.rff.optimizer = cfg.optimizer;
        cfg.additive = Some(add);
        let mut opt = BoOptimizer::new(ProblemSpec::of(f), cfg)?;
        opt.tell(&x0, y0)?;
        while values.len() < t_max {
            let x = opt.ask()?;
            let y = f.eval(&x)?;
            opt.tell(&x, y)?;
            values.push(y);
        }
    }
    Ok((values, t0.elapsed().as_secs_f64()))
}

/// An E8 job's result: the run and what the report needs of its function (so a loaded job
/// does not redraw it).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct E8Job {
    #[serde(with = "nan_vec")]
    values: Vec<f64>,
    #[serde(with = "nan_f64")]
    seconds: f64,
    #[serde(with = "nan_f64")]
    f_star: f64,
    /// The function's decomposition as labels (`z`).
    z: Vec<usize>,
}

/// E8: BlockOpt vs Add-GP-UCB, Add-MES-R, Add-MES-G for every D of the profile. At
/// `--profile full` every run is a job of the experiment's store ([`super::jobs`]);
/// `--repeats k` runs the first `k` functions per D (claims NOT RUN below the profile's).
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
    let functions = prefix_repeats(args, "e8", prof.e8_functions)?;
    let dir = experiment_dir(args, "ch8", "e8")?;
    let store = Store::open(args, "e8", "", store)?;
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let fjobs: Vec<(usize, usize)> = prof
        .e8_dims
        .iter()
        .flat_map(|&d| (0..functions).map(move |r| (d, r)))
        .collect();
    let jobs: Vec<(usize, &str)> = (0..fjobs.len())
        .flat_map(|fi| ARMS.iter().map(move |&a| (fi, a)))
        .collect();
    let ids: Vec<JobId> = jobs
        .iter()
        .map(|&(fi, arm)| {
            let (d, r) = fjobs[fi];
            JobId {
                stem: stem(&[&format!("D{d}"), &format!("f{r}"), arm]),
                key: serde_json::json!({
                    "experiment": "e8", "profile": profile_name(args.profile),
                    "master_seed": args.seed, "D": d, "function": r, "method": arm,
                    "iterations": prof.e8_iterations, "opt_n": prof.e8_opt_n,
                    "local_evals": prof.e8_local_evals, "candidates": prof.e8_candidates,
                    "rff_features": prof.e8_rff_features,
                    "function_config": format!("{:?}", skl_function_config(d, prof.e2_support,
                        prof.e2_grid)),
                    "function_seed": skl_function_seed(args.seed, "e8-fn", d, r),
                    "run_seed": sub_seed(args.seed, "e8-run", (d * 1000 + r) as u64),
                }),
            }
        })
        .collect();
    let bar = progress(args, jobs.len() as u64, "ch8 e8");
    let order: Vec<usize> = (0..jobs.len()).collect();
    let done = store.run_all(
        &ids,
        &order,
        |pending| {
            draw_needed(
                &fjobs,
                pending,
                |j| jobs[j].0,
                |d, r| skl_function(d, r, prof.e2_support, prof.e2_grid, args.seed, "e8-fn"),
            )
        },
        |funcs, i| {
            let (fi, arm) = jobs[i];
            let (d, r) = fjobs[fi];
            let f = funcs[fi].as_ref().context("E8 function not drawn")?;
            let z = labels_of(f.groups(), d);
            let seed = sub_seed(args.seed, "e8-run", (d * 1000 + r) as u64);
            let (values, seconds) = run_arm(arm, f, &z, prof, seed)?;
            Ok(E8Job {
                values,
                seconds,
                f_star: f.optimum().unwrap_or(f64::NAN),
                z,
            })
        },
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    // (D, arm) -> regret curves over functions.
    let mut curves: BTreeMap<(usize, &str), Vec<Vec<f64>>> = BTreeMap::new();
    let mut secs: BTreeMap<(usize, &str), Vec<f64>> = BTreeMap::new();
    let mut tally = Tally::default();
    for (&(fi, arm), job) in jobs.iter().zip(&done) {
        let (d, r) = fjobs[fi];
        tally.add(&format!("D = {d} {arm}"), job);
        let E8Job {
            values,
            seconds: s,
            f_star: fs,
            z,
        } = &job.result;
        log.write(&serde_json::json!({
            "exp": "e8", "D": d, "function": r, "method": arm, "f_star": fs,
            "values": values, "seconds": s,
            "groups": groups_from_labels(z), "cpu_s": job.cpu_s, "loaded": job.loaded,
        }))?;
        curves
            .entry((d, arm))
            .or_default()
            .push(regrets(*fs, values).0);
        secs.entry((d, arm)).or_default().push(*s);
    }
    let header: Vec<String> = ["D", "method", "functions", "r_T", "seconds/run"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut rows = Vec::new();
    let mut curve_rows = Vec::new();
    let mut figs = Vec::new();
    let mut claims = Vec::new();
    let final_r = |d: usize, arm: &str| -> Vec<f64> {
        curves
            .get(&(d, arm))
            .map(|c| c.iter().map(|r| *r.last().unwrap_or(&f64::NAN)).collect())
            .unwrap_or_default()
    };
    for &d in &prof.e8_dims {
        let mut panel = BandPanel {
            title: format!("D = {d}: simple regret r_t"),
            xlabel: "t".into(),
            ylabel: "r_t".into(),
            curves: Vec::new(),
        };
        for arm in ARMS {
            let c = curves.get(&(d, arm)).cloned().unwrap_or_default();
            let (m, s) = mean_sd(&final_r(d, arm));
            rows.push(vec![
                d.to_string(),
                arm.to_string(),
                of_n(c.len(), prof.e8_functions),
                pm(m, s),
                format!("{:.2}", mean_sd(&secs[&(d, arm)]).0),
            ]);
            let band = band_of(&c);
            for p in &band {
                curve_rows.push(vec![
                    d.to_string(),
                    arm.to_string(),
                    format!("{}", p.0),
                    format!("{:.6}", p.1),
                    format!("{:.6}", p.2),
                ]);
            }
            panel.curves.push((arm.to_string(), band));
        }
        figs.push(panel);
        // BlockOpt's r_T ≤ the best of the other three, within noise.
        let bo = final_r(d, "BlockOpt");
        let (best_arm, best) = ARMS[1..]
            .iter()
            .map(|&a| (a, final_r(d, a)))
            .min_by(|a, b| mean_sd(&a.1).0.total_cmp(&mean_sd(&b.1).0))
            .expect("three arms");
        let (pass, mb, mo, se) = within_noise(&bo, &best);
        claims.push(Claim {
            claim: format!(
                "E8 D={d}: BlockOpt's regret ≤ the best of Add-GP-UCB/Add-MES-R/Add-MES-G"
            ),
            reference: "figure-only ordering (Fig. 8-17)".into(),
            ours: format!(
                "BlockOpt {mb:.4}, best other {best_arm} {mo:.4} (2·SE {:.4})",
                2.0 * se
            ),
            rule: "[A] mean r_T(BlockOpt) ≤ mean r_T(best other) + 2·SE of the difference".into(),
            pass,
        });
    }
    write_csv(&dir.join("summary.csv"), &header, &rows)?;
    let ch: Vec<String> = ["D", "method", "t", "r_mean", "r_sd"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    write_csv(&dir.join("curves.csv"), &ch, &curve_rows)?;
    plot_bands(&dir.join("fig8-17.png"), &figs, 2)?;
    let body = format!(
        "§5.1 functions (SE, `s² = 5`, `1/ℓ² = 50`), known structure and hyperparameters, \
         noise-free observations. Sizes of this profile: D ∈ {:?}, {} functions per D, T = {} \
         queries (1 shared uniform initial point), {} random candidates (BlockOpt: per block; \
         others: per group) + one L-BFGS run of ≤ {} evaluations, {} candidates for the \
         Add-MES-G CDF, {} random features for Add-MES-R, {} support points per function. \
         Spec (full): D ∈ {{10,20,30,50,100}}, 20 functions, T = 200.\n\n\
         Regret at T (mean±sd over functions):\n\n{}\n\nFigure: `fig8-17.png` (mean ± 1 sd). \
         BlockOpt is §3.5's block-coordinate search re-implemented on the SE additive GP \
         (EBO's version is bound to its Laplace leaf GP).\n\n{}",
        prof.e8_dims,
        of_n(functions, prof.e8_functions),
        prof.e8_iterations,
        prof.e8_opt_n,
        prof.e8_local_evals,
        prof.e8_candidates,
        prof.e8_rff_features,
        prof.e2_support,
        md_table(&header, &rows),
        tally.note(&store)
    );
    finish_gated(
        &dir,
        "Chapter 8 — E8: BlockOpt vs per-component acquisitions (Fig. 8-17)",
        args,
        &body,
        claims,
        (functions, prof.e8_functions),
        t0.elapsed().as_secs_f64(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use gp_core::structure::StructureHypers;

    /// With one group BlockOpt is random search plus L-BFGS-B on the whole box: its query
    /// must reach the minimum of `η` on a dense grid (independent search) and lie in the box.
    #[test]
    fn blockopt_reaches_the_grid_minimum_of_eta_with_one_block() {
        let d = 2;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 12;
        let xs: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
            .collect();
        let ys: Vec<f64> = xs.iter().map(|x| (5.0 * x[0] * x[1]).sin()).collect();
        let x = Mat::from_fn(n, d, |i, j| xs[i][j]);
        let gp = fit_structure(
            x.as_ref(),
            &ys,
            &[0, 0],
            &StructureHypers::skl(d).unwrap(),
            FitOptions::default(),
        )
        .unwrap();
        let f_star = 3.0;
        let q = blockopt_next(&gp, f_star, 300, 100, &mut rng).unwrap();
        assert!(q.iter().all(|v| (0.0..=1.0).contains(v)));
        let eta_q = eta_many(&gp, &Mat::from_fn(1, d, |_, j| q[j]), f_star).unwrap()[0];
        let g = 201;
        let grid = Mat::from_fn(g * g, d, |i, j| {
            let k = if j == 0 { i / g } else { i % g };
            k as f64 / (g - 1) as f64
        });
        let grid_min = eta_many(&gp, &grid, f_star)
            .unwrap()
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        assert!(eta_q <= grid_min + 1e-3, "{eta_q} vs grid {grid_min}");
    }
}
