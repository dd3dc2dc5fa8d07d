//! E5 — Fig. 6-5: synthetic additive-GP draws (`d ∈ {10, 20, 30, 50, 100}`, groups of ≤ 3
//! dims, SE `s² = 5`, `ℓ = 0.1`), known structure and hyperparameters, one random initial
//! point, noise-free; Add-GP-UCB (`β = |A_m| log 2t / 5`), Add-MES-G and Add-MES-R with `K = 1`
//! per group (§5.1–5.2), each optimising every group over its own sub-box. Best-sample simple
//! regret against the exact `f* = Σ_m max f^{(m)}`.
//!
//! The loop is written here on bo-acquisition's per-group API (`additive::select_per_group`,
//! the group samplers) because `BoOptimizer` has no additive methods yet.

use super::super::{
    experiment_dir, progress, sub_seed, write_report, Claim, Profile, ReproduceArgs,
};
use super::common::*;
use bo_acquisition::acquisition::MesScore;
use bo_acquisition::additive::{
    add_ucb_rules, samplers::component_cdf, select_per_group, AddGumbelSampler, AddRffSampler,
    Component,
};
use bo_acquisition::prelude::*;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw};
use faer::Mat;
use gp_core::{AdditiveGp, FitOptions, VarianceMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Instant;

const METHODS: [&str; 3] = ["Add-GP-UCB", "Add-MES-G", "Add-MES-R"];

/// Per-group noise variance of the model (the draw's support diagonal, δ = 1e−4 per group).
const GROUP_NOISE: f64 = 1e-4;

fn add_run(
    f: &AdditiveGpDraw,
    method: usize,
    x0: &[f64],
    budget: &Budget,
    seed: u64,
    tag: &RunTag<'_>,
    log: &JsonlSink,
) -> anyhow::Result<Trace> {
    let d = f.dim();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut xs = vec![x0.to_vec()];
    let mut ys = vec![f.eval(x0)?];
    let mut trace = Trace {
        best_init: ys[0],
        ..Default::default()
    };
    let cfg = AcqOptimizerConfig {
        n_random: budget.candidates,
        ..Default::default()
    };
    let n_groups = f.groups().len();
    for t in 1..=budget.iterations {
        let start = Instant::now();
        let xm = Mat::from_fn(xs.len(), d, |i, j| xs[i][j]);
        let gp = AdditiveGp::fit(
            f.kernel().clone(),
            xm.as_ref(),
            &ys,
            vec![GROUP_NOISE; n_groups],
            FitOptions::default(),
        )?;
        let next =
            match method {
                0 => select_per_group(
                    &gp,
                    add_ucb_rules(&gp, t)?,
                    VarianceMode::Noisy,
                    xm.as_ref(),
                    &cfg,
                    &mut rng,
                )?,
                1 => {
                    let mut rules = Vec::with_capacity(n_groups);
                    for m in 0..n_groups {
                        let c = Component::new(&gp, m, VarianceMode::Noisy)?;
                        let g = c.group();
                        // X̂_m: random points of the sub-box ∪ the observed sub-inputs ([C]).
                        let n_c = budget.candidates + xs.len();
                        let cands = Mat::from_fn(n_c, g.len(), |i, j| {
                            if i < xs.len() {
                                xs[i][g[j]]
                            } else {
                                0.0
                            }
                        });
                        let mut cands = cands;
                        for i in xs.len()..n_c {
                            for j in 0..g.len() {
                                cands[(i, j)] = rng.random::<f64>();
                            }
                        }
                        let cdf = component_cdf(&c, cands.as_ref())?;
                        let noise = gp.component_noise_var(m)?;
                        rules.push(MesScore {
                            samples: AddGumbelSampler::default()
                                .sample(&cdf, noise, 1, &mut rng)?,
                        });
                    }
                    select_per_group(&gp, rules, VarianceMode::Noisy, xm.as_ref(), &cfg, &mut rng)?
                }
                _ => {
                    let sampler = AddRffSampler {
                        n_features_total: 10_000.min(200 * n_groups).max(1000),
                        optimizer: cfg,
                    };
                    let s = sampler.sample(&gp, 1, &mut rng)?;
                    let rules = s.into_iter().map(|samples| MesScore { samples }).collect();
                    select_per_group(&gp, rules, VarianceMode::Noisy, xm.as_ref(), &cfg, &mut rng)?
                }
            };
        let select = start.elapsed().as_secs_f64();
        let y = f.eval(&next)?;
        log.write(&serde_json::json!({
            "problem": tag.problem, "method": tag.method, "repeat": tag.repeat, "t": t,
            "f_x": y, "select_s": select,
        }))?;
        trace.f_x.push(y);
        trace.f_rec.push(None);
        trace.select_s.push(select);
        xs.push(next);
        ys.push(y);
    }
    Ok(trace)
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    use rayon::prelude::*;
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", "e5")?;
    let (dims, repeats, budget, n_support): (Vec<usize>, usize, Budget, usize) = match args.profile
    {
        Profile::Smoke => (
            vec![10],
            1,
            Budget {
                iterations: 4,
                candidates: 200,
                rec_every: 1,
            },
            200,
        ),
        Profile::Quick => (
            vec![10, 20, 30, 50, 100],
            2,
            Budget {
                iterations: 40,
                candidates: 500,
                rec_every: 1,
            },
            1000,
        ),
        Profile::Full => (
            vec![10, 20, 30, 50, 100],
            50,
            Budget {
                iterations: 500,
                candidates: 10_000,
                rec_every: 1,
            },
            1000,
        ),
    };
    let draws: Vec<Vec<Arc<AdditiveGpDraw>>> = dims
        .iter()
        .enumerate()
        .map(|(di, &d)| {
            (0..repeats)
                .into_par_iter()
                .map(|r| {
                    let mut c = AdditiveDrawConfig::ch6(d);
                    c.n_support = n_support;
                    AdditiveGpDraw::new(
                        &c,
                        sub_seed(args.seed, "ch6/e5/draw", (di * 1000 + r) as u64),
                    )
                    .map(Arc::new)
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<_, _>>()?;
    let jobs: Vec<(usize, usize, usize)> = (0..dims.len())
        .flat_map(|di| (0..repeats).flat_map(move |r| (0..METHODS.len()).map(move |m| (di, r, m))))
        .collect();
    let bar = progress(args, jobs.len() as u64, "ch6 e5");
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let problems: Vec<String> = dims.iter().map(|d| format!("d={d}")).collect();
    let results: Vec<Keyed> = jobs
        .par_iter()
        .map(|&(di, r, m)| {
            let f = &draws[di][r];
            let x0 = random_points(
                &f.bounds(),
                1,
                sub_seed(args.seed, "ch6/e5/init", (di * 1000 + r) as u64),
            )
            .remove(0);
            let tag = RunTag {
                problem: &problems[di],
                method: METHODS[m],
                repeat: r,
            };
            let seed = sub_seed(args.seed, "ch6/e5/bo", (di * 100_000 + r * 10 + m) as u64);
            let out = add_run(f, m, &x0, &budget, seed, &tag, &log).map_err(|e| format!("{e:#}"));
            bar.inc(1);
            ((di, m, r), out)
        })
        .collect();
    bar.finish_and_clear();
    let mut traces = vec![vec![vec![None; repeats]; METHODS.len()]; dims.len()];
    for ((di, m, r), t) in results {
        traces[di][m][r] = Some(t);
    }
    let f_star: Vec<Vec<f64>> = draws
        .iter()
        .map(|ds| ds.iter().map(|f| f.optimum().unwrap_or(f64::NAN)).collect())
        .collect();
    let suite = Suite {
        problems: problems.clone(),
        methods: METHODS.iter().map(|l| run_spec(l, Method::Ucb)).collect(),
        traces,
        f_star,
    };
    let (header, rows) = suite.regret_table(false, None);
    std::fs::write(dir.join("summary.csv"), csv_table(&header, &rows))?;
    write_curves_csv(&dir.join("curves.csv"), &suite.curve_rows())?;
    let panels: Vec<_> = suite
        .panels(None)
        .into_iter()
        .filter(|p| p.1.starts_with("simple"))
        .collect();
    plot_panels(&dir.join("fig6-5.png"), &panels, 3)?;

    let f = |p: usize, l: &str| suite.final_mean(p, l, false).unwrap_or(f64::NAN);
    let mut claims = Vec::new();
    let detail: Vec<String> = (0..dims.len())
        .map(|p| {
            format!(
                "{}: UCB {:.3}, MES-G {:.3}, MES-R {:.3}",
                problems[p],
                f(p, "Add-GP-UCB"),
                f(p, "Add-MES-G"),
                f(p, "Add-MES-R")
            )
        })
        .collect();
    claims.push(Claim {
        claim: "E5: at final T the best Add-MES has mean r_T ≤ Add-GP-UCB for every d".into(),
        reference: "thesis Fig. 6-5".into(),
        ours: detail.join("; "),
        rule: "min(Add-MES-G, Add-MES-R) ≤ Add-GP-UCB at every d [A]".into(),
        pass: (0..dims.len())
            .all(|p| f(p, "Add-MES-G").min(f(p, "Add-MES-R")) <= f(p, "Add-GP-UCB")),
    });
    let both: Vec<usize> = (0..dims.len()).filter(|&p| dims[p] != 100).collect();
    claims.push(Claim {
        claim: "E5: both Add-MES variants beat Add-GP-UCB (except Add-MES-G at d = 100)".into(),
        reference: "thesis Fig. 6-5".into(),
        ours: format!(
            "checked at {}",
            both.iter()
                .map(|&p| problems[p].clone())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        rule: "Add-MES-G ≤ UCB and Add-MES-R ≤ UCB (Add-MES-R only at d = 100)".into(),
        pass: (0..dims.len()).all(|p| {
            f(p, "Add-MES-R") <= f(p, "Add-GP-UCB")
                && (dims[p] == 100 || f(p, "Add-MES-G") <= f(p, "Add-GP-UCB"))
        }),
    });
    let best_at = |p: usize| {
        METHODS
            .iter()
            .min_by(|a, b| f(p, a).total_cmp(&f(p, b)))
            .copied()
            .unwrap_or("?")
    };
    let expect = |d: usize| if d <= 30 { "Add-MES-G" } else { "Add-MES-R" };
    claims.push(Claim {
        claim: "E5: Add-MES-G is best at d = 10, 20, 30; Add-MES-R at d = 50, 100".into(),
        reference: "thesis Fig. 6-5".into(),
        ours: (0..dims.len())
            .map(|p| format!("{}: {}", problems[p], best_at(p)))
            .collect::<Vec<_>>()
            .join(", "),
        rule: "lowest mean r_T per d is the thesis' method".into(),
        pass: (0..dims.len()).all(|p| best_at(p) == expect(dims[p])),
    });
    let groups: Vec<String> = draws
        .iter()
        .zip(&dims)
        .map(|(ds, d)| format!("d={d}: {} groups", ds[0].groups().len()))
        .collect();
    let body = format!(
        "{repeats} draws per d, {n_support} support points (the [C] construction; the thesis \
         uses 1000), T = {} iterations, {} random candidates per group (also |X̂_m|), noise-free \
         observations, model noise {GROUP_NOISE} per group, known groups and hyperparameters. \
         Add-MES-R uses min(10 000, max(1000, 200·M)) random features in all. Groups (first \
         draw): {}.\n\n### Final simple regret r_T\n\n{}\nFigure: `fig6-5.png` (r_t, mean ± 1 \
         SD).\n\n{}",
        budget.iterations,
        budget.candidates,
        groups.join(", "),
        md_table(&header, &rows),
        suite.failure_notes()
    );
    write_report(
        &dir,
        "Chapter 6 — E5: additive GPs in high dimension (Fig. 6-5)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}
