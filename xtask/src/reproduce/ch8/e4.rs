//! E4 — scalability of the structure sampler (spec ch. 8 §6 E4, Fig. 8-12).
//!
//! 20-D fully separable additive Laplace function (§5.2, `|A_m| = 1`), `N` uniform noisy
//! observations. SKL: the §2 collapsed Gibbs sampler (z only) on all `N` points, one thread.
//! EBO: a Mondrian partition (`N_p = 1000`, `S = 100`, `ε = 0`) and the joint `(z, k)` leaf
//! sampler of §3.4 (10 sweeps) in every leaf, in parallel, then the §3.8 synchronisation.
//! Times are for 10 sweeps; where SKL runs fewer sweeps (profile) its time is scaled to 10
//! (per-sweep cost is constant), and where it does not reach `N = 1500` its time there is
//! extrapolated from a log-log fit, both said in the report.
//!
//! Where the profile reaches `N = 30 000`, the report also times one whole EBO iteration at
//! that size (issue #5): 30 000 uniform observations of a 14-D additive Laplace draw (groups of
//! ≤ 3), the push-14 settings with `N_p = 1000`, `S = 150`, `ε = 0`, `B = 100`, on all cores,
//! with where its time goes (partition, Gibbs, acquisition, synchronisation + filter).

use super::util::{md_table, mean_sd, pair_agreement, plot_lines, write_csv, JsonlSink, Panel};
use super::Prof;
use crate::reproduce::{experiment_dir, progress, sub_seed, write_report, Claim, ReproduceArgs};
use bo_acquisition::Objective;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw, GroupRule};
use ebo_ensemble::gibbs::{leaf_gibbs, prior_draw};
use ebo_ensemble::mondrian::mondrian_partition;
use ebo_ensemble::rng::{stream, Purpose};
use ebo_ensemble::sync::sync_z;
use ebo_ensemble::{simulated_makespan, BatchOptimizer, EboConfig, EboOptimizer, Local};
use faer::Mat;
use gp_core::cpu_time::ThreadStopwatch;
use gp_core::structure::{learn_structure_gibbs, GibbsOptions, StructureHypers};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::time::Instant;

const D: usize = 20;

/// One EBO structure-inference pass: per-leaf task seconds (the worker thread's CPU time, so
/// other processes on the machine do not inflate them), wall seconds, Rand index of the
/// synchronised z against the truth, number of leaves.
struct EboPass {
    task_s: Vec<f64>,
    wall_s: f64,
    rand: f64,
    leaves: usize,
}

fn ebo_pass(
    xs: &[Vec<f64>],
    y: &[f64],
    truth: &[usize],
    threads: usize,
    seed: u64,
) -> anyhow::Result<EboPass> {
    let cfg = EboConfig {
        seed,
        ..EboConfig::gibbs_timing()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let t0 = Instant::now();
    let mut prng = stream(seed, 1, 0, Purpose::Partition);
    let leaves = mondrian_partition(
        xs,
        D,
        cfg.max_leaves,
        cfg.split_threshold,
        cfg.leaf_overlap,
        &mut prng,
    );
    let (z0, k0) = prior_draw(D, &cfg, &mut stream(seed, 0, 0, Purpose::Prior));
    let fits: Vec<anyhow::Result<(Option<Vec<usize>>, f64)>> = pool.install(|| {
        leaves
            .par_iter()
            .enumerate()
            .map(|(j, leaf)| {
                let ts = ThreadStopwatch::start();
                if leaf.points.is_empty() {
                    return Ok((None, 0.0));
                }
                let lx: Vec<f64> = leaf
                    .points
                    .iter()
                    .flat_map(|&i| xs[i].iter().copied())
                    .collect();
                let ly: Vec<f64> = leaf.points.iter().map(|&i| y[i]).collect();
                let mut rng = stream(seed, 1, j as u64, Purpose::Leaf);
                let fit = leaf_gibbs(&lx, D, &ly, &z0, &k0, &cfg, &mut rng)?;
                Ok((Some(fit.z), ts.seconds()))
            })
            .collect()
    });
    let mut zs = Vec::new();
    let mut task_s = Vec::new();
    for f in fits {
        let (z, s) = f?;
        task_s.push(s);
        if let Some(z) = z {
            zs.push(z);
        }
    }
    let votes: Vec<&[usize]> = zs.iter().map(|z| z.as_slice()).collect();
    let mut frng = stream(seed, 1, 0, Purpose::Filter);
    let z = sync_z(&votes, D, cfg.dim_limit, &mut frng).unwrap_or(z0);
    let wall_s = t0.elapsed().as_secs_f64();
    Ok(EboPass {
        task_s,
        wall_s,
        rand: pair_agreement(&z, truth).2,
        leaves: leaves.len(),
    })
}

/// SKL on all points: seconds for `sweeps` sweeps and the Rand index of its best sample.
fn skl_pass(
    xs: &[Vec<f64>],
    y: &[f64],
    truth: &[usize],
    sweeps: usize,
    seed: u64,
) -> anyhow::Result<(f64, f64)> {
    let n = xs.len();
    let x = Mat::from_fn(n, D, |i, j| xs[i][j]);
    let opts = GibbsOptions {
        sweeps,
        burn_in: 0,
        max_group_size: None,
        size_cap_from_sweep: 0,
        max_points: None,
        seed,
        ..GibbsOptions::default()
    };
    let t0 = Instant::now();
    let res = learn_structure_gibbs(x.as_ref(), y, &StructureHypers::skl(D)?, &opts)?;
    Ok((
        t0.elapsed().as_secs_f64(),
        pair_agreement(&res.best_z, truth).2,
    ))
}

/// One EBO iteration (`ask_with(100)`) at 30 000 observations in 14-D (issue #5's target (a)):
/// the report section and its claim.
fn iteration_30k(
    args: &ReproduceArgs,
    prof: &Prof,
    cores: usize,
) -> anyhow::Result<(String, Claim)> {
    const D14: usize = 14;
    const N: usize = 30_000;
    let mut fcfg = AdditiveDrawConfig::ebo_laplace(D14, prof.e4_support);
    fcfg.groups = GroupRule::UpToThree;
    fcfg.grid_points = [201, 41, 11, 5];
    fcfg.n_refine = 1;
    let f = AdditiveGpDraw::new(&fcfg, sub_seed(args.seed, "e4-30k-fn", 0))?;
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "e4-30k-x", 0));
    let xs: Vec<Vec<f64>> = (0..N)
        .map(|_| (0..D14).map(|_| rng.random::<f64>()).collect())
        .collect();
    let ys: Vec<f64> = xs
        .par_iter()
        .enumerate()
        .map(|(i, x)| {
            let mut r = super::util::noise_rng(sub_seed(args.seed, "e4-30k-noise", 0), 0, i as u64);
            f.eval_noisy(x, &mut r)
        })
        .collect::<Result<_, _>>()?;
    let cfg = EboConfig {
        max_leaves: 1000,
        split_threshold: 150,
        leaf_overlap: 0.0,
        noise_sd: 0.01,
        f_star: ebo_ensemble::FStar::ObservedMaxPlusSd(1.0),
        seed: sub_seed(args.seed, "e4-30k-ebo", 0),
        ..EboConfig::push14()
    };
    let mut opt = EboOptimizer::new(vec![(0.0, 1.0); D14], cfg)?;
    for (x, y) in xs.iter().zip(&ys) {
        opt.tell(x, *y)?;
    }
    let t0 = Instant::now();
    let batch = opt.ask_with(100, &Local::new())?;
    let wall = t0.elapsed().as_secs_f64();
    let t = opt
        .state()
        .timings
        .last()
        .ok_or_else(|| anyhow::anyhow!("EBO recorded no timings"))?;
    let max_leaf = t.leaf_sizes.iter().copied().max().unwrap_or(0);
    let mean_leaf = t.leaf_sizes.iter().sum::<usize>() as f64 / t.leaf_sizes.len().max(1) as f64;
    let header: Vec<String> = ["phase", "seconds"].iter().map(|s| s.to_string()).collect();
    let rows = vec![
        vec![
            "partition + task assembly (wall)".into(),
            format!("{:.3}", t.partition_s),
        ],
        vec![
            format!("leaf workers (wall, {cores} threads)"),
            format!("{:.2}", t.leaves_wall_s),
        ],
        vec![
            "leaf workers (process CPU, all threads)".into(),
            format!("{:.2}", t.leaves_cpu_s),
        ],
        vec![
            "  Gibbs, summed over leaves (thread CPU)".into(),
            format!("{:.2}", t.gibbs_cpu_s),
        ],
        vec![
            "  acquisition, summed over leaves (thread CPU)".into(),
            format!("{:.2}", t.acq_cpu_s),
        ],
        vec![
            "synchronisation + filter (wall)".into(),
            format!("{:.3}", t.filter_s),
        ],
        vec!["whole iteration (wall)".into(), format!("{wall:.2}")],
    ];
    let body = format!(
        "\n### One EBO iteration at N = 30 000 (14-D)\n\n30 000 uniform observations of a \
         14-D additive Laplace draw (groups of ≤ 3); push-14 settings with N_p = 1000, S = 150, \
         ε = 0, B = 100; {} leaves (mean {mean_leaf:.1}, max {max_leaf} points), {} points \
         proposed. The process CPU of the leaf phase counts every thread's work and none of \
         the time other processes took; the per-leaf sums are each worker thread's CPU time \
         inside its Gibbs / acquisition call (a fanned-out Gibbs step is counted where it \
         ran).\n\n{}\n",
        t.n_leaves,
        batch.len(),
        md_table(&header, &rows)
    );
    let claim = Claim {
        claim: "E4 (issue #5): one EBO iteration at 30 000 observations in 14-D under 30 s".into(),
        reference: "issue #5 target on the 2-core reference machine".into(),
        ours: format!("{wall:.1} s on {cores} threads ({} leaves)", t.n_leaves),
        rule: "wall < 30 s, excluding function evaluation".into(),
        pass: wall < 30.0,
    };
    Ok((body, claim))
}

/// Least-squares slope and intercept of `log t` on `log n`.
fn loglog_fit(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let p: Vec<(f64, f64)> = pts
        .iter()
        .filter(|(a, b)| *a > 0.0 && *b > 0.0)
        .map(|(a, b)| (a.ln(), b.ln()))
        .collect();
    if p.len() < 2 {
        return None;
    }
    let n = p.len() as f64;
    let mx = p.iter().map(|v| v.0).sum::<f64>() / n;
    let my = p.iter().map(|v| v.1).sum::<f64>() / n;
    let sxx = p.iter().map(|v| (v.0 - mx).powi(2)).sum::<f64>();
    let sxy = p.iter().map(|v| (v.0 - mx) * (v.1 - my)).sum::<f64>();
    let slope = sxy / sxx;
    Some((slope, my - slope * mx))
}

pub fn run(args: &ReproduceArgs, prof: &Prof) -> anyhow::Result<Vec<Claim>> {
    let t_start = Instant::now();
    let dir = experiment_dir(args, "ch8", "e4")?;
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let cores = std::thread::available_parallelism()
        .map(|c| c.get())
        .unwrap_or(1);
    let mut fcfg = AdditiveDrawConfig::ebo_laplace(D, prof.e4_support);
    fcfg.groups = GroupRule::Fixed((0..D).map(|j| vec![j]).collect());
    fcfg.grid_points = [201, 11, 5, 3];
    fcfg.n_refine = 1;
    let f = AdditiveGpDraw::new(&fcfg, sub_seed(args.seed, "e4-fn", 0))?;
    let truth: Vec<usize> = (0..D).collect();
    let n_max = *prof.e4_ns.iter().max().unwrap_or(&100);
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "e4-x", 0));
    let xs_all: Vec<Vec<f64>> = (0..n_max)
        .map(|_| (0..D).map(|_| rng.random::<f64>()).collect())
        .collect();
    let y_all: Vec<f64> = xs_all
        .par_iter()
        .enumerate()
        .map(|(i, x)| {
            let mut r = super::util::noise_rng(sub_seed(args.seed, "e4-noise", 0), 0, i as u64);
            f.eval_noisy(x, &mut r)
        })
        .collect::<Result<_, _>>()?;
    let bar = progress(args, (prof.e4_ns.len() * 2) as u64, "ch8 e4");
    let mut rows = Vec::new();
    let mut ebo_pts = Vec::new();
    let mut skl_pts = Vec::new();
    let mut ebo_rand = Vec::new();
    let mut skl_rand: Vec<(usize, f64)> = Vec::new();
    let mut ebo_at = std::collections::BTreeMap::new();
    for (i, &n) in prof.e4_ns.iter().enumerate() {
        let xs = &xs_all[..n];
        let y = &y_all[..n];
        let seed = sub_seed(args.seed, "e4-ebo", i as u64);
        let e = ebo_pass(xs, y, &truth, cores, seed)?;
        bar.inc(1);
        ebo_pts.push((n as f64, e.wall_s));
        ebo_rand.push((n, e.rand));
        let skl = if n <= prof.e4_skl_max_n {
            let (s, r) = skl_pass(xs, y, &truth, prof.e4_skl_sweeps, seed)?;
            let s10 = s * 10.0 / prof.e4_skl_sweeps as f64;
            skl_pts.push((n as f64, s10));
            skl_rand.push((n, r));
            Some((s10, r))
        } else {
            None
        };
        bar.inc(1);
        log.write(&serde_json::json!({
            "N": n, "leaves": e.leaves, "ebo_wall_s": e.wall_s, "ebo_threads": cores,
            "ebo_task_sum_s": e.task_s.iter().sum::<f64>(), "ebo_rand": e.rand,
            "skl_s_10_sweeps": skl.map(|s| s.0), "skl_sweeps_run": prof.e4_skl_sweeps,
            "skl_rand": skl.map(|s| s.1),
        }))?;
        rows.push(vec![
            n.to_string(),
            e.leaves.to_string(),
            format!("{:.3}", e.wall_s),
            format!("{:.3}", e.task_s.iter().sum::<f64>()),
            format!("{:.3}", e.rand),
            skl.map(|s| format!("{:.2}", s.0))
                .unwrap_or_else(|| "not run".into()),
            skl.map(|s| format!("{:.3}", s.1))
                .unwrap_or_else(|| "–".into()),
        ]);
        ebo_at.insert(n, e);
    }
    bar.finish_and_clear();
    let header: Vec<String> = [
        "N",
        "leaves",
        "EBO wall s (all cores)",
        "EBO sum of leaf tasks s",
        "EBO Rand",
        "SKL s (10 sweeps)",
        "SKL Rand",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    write_csv(&dir.join("timing.csv"), &header, &rows)?;
    let mut body = format!(
        "20-D separable Laplace function ({} support points), noisy observations (σ = 0.01). \
         EBO: N_p = 1000, S = 100, ε = 0, 10 sweeps of the (z, k) sampler per leaf on {cores} \
         threads. SKL: §2 sampler on all points, one thread, {} sweep(s) run and scaled to 10. \
         Machine load at start: `{}`.\n\n{}\n",
        prof.e4_support,
        prof.e4_skl_sweeps,
        super::uptime(),
        md_table(&header, &rows)
    );
    let mut claims = Vec::new();
    // Speed-up at N = 1500.
    let n_cmp = 1500usize;
    let ebo_1500 = ebo_at.get(&n_cmp).map(|e| e.wall_s);
    let skl_fit = loglog_fit(&skl_pts);
    let (skl_1500, how) = match skl_pts.iter().find(|p| p.0 as usize == n_cmp) {
        Some(p) => (Some(p.1), "measured"),
        None => (
            skl_fit.map(|(s, c)| (c + s * (n_cmp as f64).ln()).exp()),
            "extrapolated (log-log fit of the measured N)",
        ),
    };
    let ratio = match (skl_1500, ebo_1500) {
        (Some(s), Some(e)) if e > 0.0 => Some(s / e),
        _ => None,
    };
    claims.push(Claim {
        claim: "E4: EBO structure inference ≥ 100× faster than SKL at N = 1500 (all cores)".into(),
        reference: "thesis > 390× on 240 cores".into(),
        ours: match ratio {
            Some(r) => format!(
                "{r:.0}× (SKL {:.1} s {how}, EBO {:.3} s on {cores} threads)",
                skl_1500.unwrap_or(f64::NAN),
                ebo_1500.unwrap_or(f64::NAN)
            ),
            None => "N = 1500 not in this profile".into(),
        },
        rule: "ratio ≥ 100".into(),
        pass: ratio.is_some_and(|r| r >= 100.0),
    });
    // Rand index: compare at the largest N where SKL ran.
    let rand_cmp = skl_rand.last().and_then(|&(n, rs)| {
        ebo_rand
            .iter()
            .find(|(m, _)| *m == n)
            .map(|&(_, re)| (n, rs, re))
    });
    claims.push(Claim {
        claim: "E4: EBO Rand index within 2 points of SKL".into(),
        reference: "thesis at N = 1500: SKL 96.3 %, EBO 96.8 %".into(),
        ours: match rand_cmp {
            Some((n, rs, re)) => {
                format!("N = {n}: SKL {:.1} %, EBO {:.1} %", 100.0 * rs, 100.0 * re)
            }
            None => "no N with both".into(),
        },
        rule: "EBO ≥ SKL − 2 points".into(),
        pass: rand_cmp.is_some_and(|(_, rs, re)| re >= rs - 0.02),
    });
    let lin: Vec<(f64, f64)> = ebo_pts.iter().copied().filter(|p| p.0 >= 1000.0).collect();
    let slope = loglog_fit(&lin).map(|f| f.0);
    claims.push(Claim {
        claim: "E4: EBO time grows ~linearly in N".into(),
        reference: "Fig. 8-12, up to N = 50 000".into(),
        ours: match slope {
            Some(s) => format!(
                "log-log slope {s:.2} over N ∈ [1000, {}]",
                lin.last().map(|p| p.0).unwrap_or(0.0)
            ),
            None => "fewer than 2 sizes ≥ 1000".into(),
        },
        rule: "slope in [0.7, 1.3]".into(),
        pass: slope.is_some_and(|s| (0.7..=1.3).contains(&s)),
    });
    // Real speed-up for 1..cores threads and the simulated one, at the speed-up size.
    let n_sp = prof.e4_speedup_n.min(n_max);
    let xs = &xs_all[..n_sp];
    let y = &y_all[..n_sp];
    let mut sp_rows = Vec::new();
    let mut t1 = None;
    let mut tasks = Vec::new();
    for p in 1..=cores {
        let e = ebo_pass(xs, y, &truth, p, sub_seed(args.seed, "e4-speedup", 0))?;
        let base = *t1.get_or_insert(e.wall_s);
        sp_rows.push(vec![
            "measured".into(),
            p.to_string(),
            format!("{:.3}", e.wall_s),
            format!("{:.2}", base / e.wall_s),
        ]);
        log.write(&serde_json::json!({"speedup_N": n_sp, "threads": p, "wall_s": e.wall_s}))?;
        // The simulation takes its task times from the one-thread pass: there a leaf's thread
        // CPU time is all of its work and nothing else (with more threads a fanned-out Gibbs
        // step runs partly on other threads, and a waiting thread may run another leaf).
        if p == 1 {
            tasks = e.task_s;
        }
    }
    let serial: f64 = tasks.iter().sum();
    let mk = |p: usize| simulated_makespan(&tasks, p);
    for p in [1usize, 10, 100, 240, 500] {
        sp_rows.push(vec![
            "simulated".into(),
            p.to_string(),
            format!("{:.4}", mk(p)),
            format!("{:.2}", serial / mk(p)),
        ]);
    }
    let sp_header: Vec<String> = ["kind", "workers", "leaf-phase s", "speed-up vs 1"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    write_csv(&dir.join("speedup.csv"), &sp_header, &sp_rows)?;
    body.push_str(&format!(
        "\n### Speed-up at N = {n_sp} ({} leaf tasks)\n\nMeasured: wall time of the whole \
         structure-inference pass with a rayon pool of p threads on this machine (shared, \
         loaded cores). Simulated: the per-leaf task times of the one-thread pass (each leaf's \
         thread CPU time) assigned greedily (longest first) to P single-core workers, one \
         synchronous round.\n\n{}\n",
        tasks.len(),
        md_table(&sp_header, &sp_rows)
    ));
    let r240_10 = mk(10) / mk(240);
    let r500_240 = mk(240) / mk(500);
    claims.push(Claim {
        claim: "E4: simulated 240-core vs 10-core speed-up".into(),
        reference: "thesis ≈ 20× at N = 30 000".into(),
        ours: format!("{r240_10:.1}× at N = {n_sp}"),
        rule: "in [10, 30]".into(),
        pass: (10.0..=30.0).contains(&r240_10),
    });
    claims.push(Claim {
        claim: "E4: 500 cores not much faster than 240".into(),
        reference: "thesis: not much faster".into(),
        ours: format!("{r500_240:.2}× at N = {n_sp}"),
        rule: "< 1.5×".into(),
        pass: r500_240 < 1.5,
    });
    if n_max >= 30_000 {
        let (section, claim) = iteration_30k(args, prof, cores)?;
        body.push_str(&section);
        claims.push(claim);
    }
    let (rm, _) = mean_sd(&ebo_rand.iter().map(|r| r.1).collect::<Vec<_>>());
    body.push_str(&format!(
        "\nMean EBO Rand index over all N: {:.1} %.\n",
        100.0 * rm
    ));
    plot_lines(
        &dir.join("fig8-12.png"),
        &[Panel {
            title: "E4: time of 10 Gibbs sweeps".into(),
            xlabel: "N".into(),
            ylabel: "seconds".into(),
            curves: vec![
                (format!("EBO ({cores} threads)"), ebo_pts.clone()),
                ("SKL (1 thread)".into(), skl_pts.clone()),
            ],
            loglog: true,
        }],
        1,
    )?;
    write_report(
        &dir,
        "Chapter 8 — E4: scalability of the structure sampler (Fig. 8-12)",
        args,
        &body,
        &claims,
        t_start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}
