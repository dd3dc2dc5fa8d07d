//! Profiles one MES-G(K) selection against one EI selection (thesis ch. 6 §6.4, Table 6.1
//! ratio MES-G(100)/EI) at two sizes and breaks MES-G into its stages:
//! `cargo run --release -p bo-acquisition --example profile_mes [bench|e1] [reps]`.
//!
//! * `bench`: the criterion bench `bo_selection_6d_n50_m10000` (6-D, 50 observations, 10 000
//!   candidates, SE ℓ = 0.3, noise 1e-3);
//! * `e1`: the E1 quick sizes of the ch. 6 reproduction (3-D, SE s² = 5, ℓ = 0.0625, noise
//!   0.01², 20 observations, 1000 candidates).
//!
//! Every time is the minimum over `reps` repetitions (CPU time of all threads and wall time),
//! which is what survives a shared machine.
//!
//! `replay <runs.jsonl> [reps] [method label]` instead replays the observations of one method
//! of an E1 run (`results/ch6/e1/runs.jsonl`, default label `MES-G 100`): for every repeat and
//! every step `t`, the E1 configuration (H-fixed, true hyperparameters) told the first `t`
//! observations, then one selection of EI, MES-G(100) and MES-G(1) on that same state. Prints
//! the summed minimum selection times (and their ratios) and a line per state with the selected
//! points to 17 digits, for A/B checks of selections and times on realistic states
//! (`REPLAY_ONLY=0|1|2` runs EI, MES-G(100) or MES-G(1) alone).

mod support;

use bo_acquisition::acquisition::{ei, mes, Acquisition, Ensemble};
use bo_acquisition::max_value::MeanFieldCdf;
use bo_acquisition::optimize::{maximize, maximize_from_candidates, uniform_points};
use bo_acquisition::{BoConfig, BoOptimizer, Method, ProblemSpec};
use faer::Mat;
use gp_core::{ExactGp, FitOptions, SeArd, Surrogate};
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// Minimum (wall ms, CPU ms) of `reps` runs of `f`.
fn min_time(reps: usize, mut f: impl FnMut()) -> (f64, f64) {
    let (mut wall, mut cpu) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..reps {
        let (w, c) = (Instant::now(), support::cpu_ns());
        f();
        wall = wall.min(w.elapsed().as_secs_f64() * 1e3);
        cpu = cpu.min((support::cpu_ns() - c) as f64 / 1e6);
    }
    (wall, cpu)
}

struct Size {
    d: usize,
    n: usize,
    m: usize,
    kernel: SeArd,
    noise_var: f64,
    objective: fn(&[f64]) -> f64,
    seed: u64,
}

fn bench_objective(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(j, &v)| (3.0 * v + j as f64).sin() * (-(v - 0.4).powi(2)).exp())
        .sum()
}

/// The `replay` mode (see the module docs).
fn replay(path: &str, reps: usize, label: &str) {
    let text = std::fs::read_to_string(path).expect("read runs.jsonl");
    let mut runs: std::collections::BTreeMap<u64, Vec<(u64, Vec<f64>, f64)>> = Default::default();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("json line");
        if v["method"] != label {
            continue;
        }
        let x: Vec<f64> = v["x"]
            .as_array()
            .expect("x")
            .iter()
            .map(|c| c.as_f64().expect("x coordinate"))
            .collect();
        let row = (v["t"].as_u64().expect("t"), x, v["y"].as_f64().expect("y"));
        runs.entry(v["repeat"].as_u64().expect("repeat"))
            .or_default()
            .push(row);
    }
    let methods = [
        Method::Ei,
        Method::MesGumbel { k: 100 },
        Method::MesGumbel { k: 1 },
    ];
    // REPLAY_ONLY=0|1|2: only EI, MES-G(100) or MES-G(1) (e.g. for a per-method callgrind).
    let only: Option<usize> = std::env::var("REPLAY_ONLY")
        .ok()
        .and_then(|v| v.parse().ok());
    let mut total = [(0.0f64, 0.0f64); 3];
    let mut states = 0;
    for (repeat, mut rows) in runs {
        rows.sort_by_key(|r| r.0);
        let mut opts: Vec<BoOptimizer> = methods
            .iter()
            .map(|&method| {
                let mut cfg = BoConfig::new(method, 3);
                cfg.kernel = SeArd::isotropic(5.0, 0.0625, 3).expect("kernel");
                cfg.noise_var = 1e-4;
                cfg.regime = bo_acquisition::HyperRegime::Fixed;
                cfg.n_init = 1;
                cfg.n_candidates = 1000;
                cfg.optimizer.n_random = 1000;
                let spec = ProblemSpec {
                    name: "replay".into(),
                    bounds: vec![(0.0, 1.0); 3],
                };
                BoOptimizer::new(spec, cfg).expect("config")
            })
            .collect();
        for (t, x, y) in &rows {
            for o in &mut opts {
                o.tell(x, *y).expect("tell");
            }
            let mut line = format!("r{repeat} t{t}:");
            for (i, (slot, o)) in total.iter_mut().zip(&opts).enumerate() {
                if only.is_some_and(|k| k != i) {
                    continue;
                }
                let (w, c) = min_time(reps, || {
                    std::hint::black_box(o.clone().ask().expect("ask"));
                });
                slot.0 += w;
                slot.1 += c;
                let sel = o.clone().ask().expect("ask");
                line += &format!(" {sel:.17?}");
            }
            states += 1;
            println!("{line}");
        }
    }
    let n = states as f64;
    println!(
        "replay of {states} states, mean of min-of-{reps} (wall / CPU ms): EI {:.4} / {:.4}, \
         MES-G(100) {:.4} / {:.4}, MES-G(1) {:.4} / {:.4}; MES-G(100)/EI {:.2} / {:.2}, \
         MES-G(100)/MES-G(1) {:.2} / {:.2}",
        total[0].0 / n,
        total[0].1 / n,
        total[1].0 / n,
        total[1].1 / n,
        total[2].0 / n,
        total[2].1 / n,
        total[1].0 / total[0].0,
        total[1].1 / total[0].1,
        total[1].0 / total[2].0,
        total[1].1 / total[2].1
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let which = args.first().map(String::as_str).unwrap_or("bench");
    if which == "replay" {
        let path = args
            .get(1)
            .expect("replay needs the path of an E1 runs.jsonl");
        let reps = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(5);
        let label = args.get(3).map(String::as_str).unwrap_or("MES-G 100");
        return replay(path, reps, label);
    }
    let reps: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let size = match which {
        "e1" => Size {
            d: 3,
            n: 20,
            m: 1000,
            kernel: SeArd::isotropic(5.0, 0.0625, 3).expect("kernel"),
            noise_var: 1e-4,
            objective: support::e1_objective,
            seed: 13,
        },
        _ => Size {
            d: 6,
            n: 50,
            m: 10_000,
            kernel: SeArd::isotropic(1.0, 0.3, 6).expect("kernel"),
            noise_var: 1e-3,
            objective: bench_objective,
            seed: 11,
        },
    };
    let Size {
        d,
        n,
        m,
        ref kernel,
        noise_var,
        objective,
        seed,
    } = size;
    // The bench's points: row by row from ChaCha8(seed).
    let mut prng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let pts: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| prng.random()).collect())
        .collect();
    let unit = vec![(0.0, 1.0); d];
    println!("== {which}: d = {d}, n = {n}, m = {m}, min of {reps} ==");

    let mut whole = Vec::new();
    for method in [
        Method::MesGumbel { k: 100 },
        Method::MesGumbel { k: 1 },
        Method::Ei,
    ] {
        let spec = ProblemSpec {
            name: "profile".into(),
            bounds: unit.clone(),
        };
        let mut cfg = BoConfig::new(method, d);
        cfg.kernel = kernel.clone();
        cfg.noise_var = noise_var;
        cfg.n_init = n;
        cfg.n_candidates = m;
        cfg.optimizer.n_random = m;
        let mut opt = BoOptimizer::new(spec, cfg).expect("config");
        for p in &pts {
            opt.tell(p, objective(p)).expect("tell");
        }
        let (w, c) = min_time(reps, || {
            std::hint::black_box(opt.clone().ask().expect("ask"));
        });
        let x = opt.clone().ask().expect("ask");
        println!("{method:?} whole selection: {w:.3} ms wall, {c:.3} ms CPU; x = {x:.15?}");
        whole.push((w, c));
    }
    println!(
        "ratios (wall / CPU): MES-G(100)/EI {:.2} / {:.2}, MES-G(100)/MES-G(1) {:.2} / {:.2}",
        whole[0].0 / whole[2].0,
        whole[0].1 / whole[2].1,
        whole[0].0 / whole[1].0,
        whole[0].1 / whole[1].1
    );

    // Stages, as `select` runs them.
    let x = Mat::from_fn(n, d, |i, j| pts[i][j]);
    let y: Vec<f64> = pts.iter().map(|p| objective(p)).collect();
    let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let fit = || {
        ExactGp::fit(
            kernel.clone(),
            x.as_ref(),
            &y,
            noise_var,
            FitOptions::default(),
        )
        .expect("fit")
    };
    let (w, c) = min_time(reps, || {
        std::hint::black_box(fit());
    });
    println!("  GP fit: {w:.3} ms wall, {c:.3} ms CPU");
    let gp = fit();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let cands = uniform_points(&unit, m, &mut rng);
    let cands = Mat::from_fn(
        m + n,
        d,
        |i, j| if i < m { cands[(i, j)] } else { x[(i - m, j)] },
    );
    let ens = || Ensemble::single(&gp as &dyn Surrogate, gp_core::VarianceMode::Noisy);
    let (w, c) = min_time(reps, || {
        std::hint::black_box(MeanFieldCdf::from_member(&ens(), 0, cands.as_ref()).expect("cdf"));
    });
    println!(
        "  predict over X̂ ({} points): {w:.3} ms wall, {c:.3} ms CPU",
        m + n
    );
    let cdf = MeanFieldCdf::from_member(&ens(), 0, cands.as_ref()).expect("cdf");
    let sampler = bo_acquisition::GumbelSampler::default();
    {
        let cut = cdf.restricted_above(y_max);
        let z = y_max + cut.max_sd();
        let (w, _) = min_time(reps, || {
            std::hint::black_box(cut.log_cdf(z));
        });
        let (w2, _) = min_time(reps, || {
            std::hint::black_box(cut.log_cdf_and_slope(z));
        });
        let (w3, _) = min_time(reps, || {
            std::hint::black_box(sampler.fit(&cdf, y_max).expect("fit"));
        });
        println!(
            "  Gumbel: {} of {} candidates kept right of y_max; one log F̂ {w:.4} ms, one \
             (log F̂, slope) {w2:.4} ms, fit {w3:.3} ms (≈ {:.1} passes)",
            cut.means().len(),
            cdf.means().len(),
            w3 / w2
        );
    }
    for k in [100usize, 1] {
        let (w, c) = min_time(reps, || {
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            std::hint::black_box(sampler.sample_cdf(&cdf, y_max, k, &mut r).expect("gumbel"));
        });
        println!("  K = {k}: Gumbel fit + sampling: {w:.3} ms wall, {c:.3} ms CPU");
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let samples = sampler.sample_cdf(&cdf, y_max, k, &mut r).expect("gumbel");
        let acq = mes(ens(), vec![samples]).expect("mes");
        let moments = [(cdf.means().to_vec(), cdf.sds().to_vec())];
        let (w, c) = min_time(reps, || {
            std::hint::black_box(acq.values_top_from_moments(&moments, 1).expect("top"));
        });
        let fast = acq.values_top_from_moments(&moments, 1).expect("top");
        let exact = acq.values_many(cands.as_ref()).expect("values");
        let n_exact = fast.iter().zip(&exact).filter(|(a, b)| a == b).count();
        println!(
            "  K = {k}: candidate scoring: {w:.3} ms wall, {c:.3} ms CPU ({n_exact} of {} exact)",
            m + n
        );
        let cfg = bo_acquisition::AcqOptimizerConfig {
            n_random: m,
            ..Default::default()
        };
        let (w, c) = min_time(reps, || {
            std::hint::black_box(
                maximize_from_candidates(&acq, &unit, cands.as_ref(), &fast, &cfg).expect("max"),
            );
        });
        println!("  K = {k}: L-BFGS stage: {w:.3} ms wall, {c:.3} ms CPU");
        let mut g = vec![0.0; d];
        let p: Vec<f64> = (0..d).map(|j| cands[(0, j)]).collect();
        let (w, _) = min_time(reps, || {
            for _ in 0..100 {
                std::hint::black_box(acq.value_grad(&p, &mut g).expect("grad"));
            }
        });
        println!("  K = {k}: 100 × value_grad: {w:.3} ms wall");
    }
    let acq = ei(ens(), y_max).expect("ei");
    let cfg = bo_acquisition::AcqOptimizerConfig {
        n_random: m,
        ..Default::default()
    };
    let seeds: Vec<Vec<f64>> = pts.clone();
    let (w, c) = min_time(reps, || {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        std::hint::black_box(maximize(&acq, &unit, &seeds, &cfg, &mut r).expect("max"));
    });
    println!("  EI maximize (candidates + L-BFGS): {w:.3} ms wall, {c:.3} ms CPU");
    let (w, c) = min_time(reps, || {
        std::hint::black_box(acq.values_many(cands.as_ref()).expect("values"));
    });
    println!("  EI values_many over X̂: {w:.3} ms wall, {c:.3} ms CPU");
    let mut g = vec![0.0; d];
    let p: Vec<f64> = (0..d).map(|j| cands[(0, j)]).collect();
    let (w, _) = min_time(reps, || {
        for _ in 0..100 {
            std::hint::black_box(acq.value_grad(&p, &mut g).expect("grad"));
        }
    });
    println!("  EI 100 × value_grad: {w:.3} ms wall");
}
