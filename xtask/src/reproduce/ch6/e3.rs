//! E3 — Fig. 6-4a,b, Table 6.3 (Boston, cancer columns): tuning the four Levenberg–Marquardt
//! hyperparameters of a one-hidden-layer network (bo-benchmarks `nn_tuning`), H-slice
//! (every 10 iterations, |E| = 10), 10 shared random initial points, EST with the known upper
//! bounds 20 and 1. Regret against `f_ref` (P9): the best score seen by any run (Boston) and
//! `1` (cancer, in %, i.e. the validation error).

use super::super::{
    experiment_dir, progress, sub_seed, write_report, Claim, Profile, ReproduceArgs,
};
use super::common::*;
use bo_acquisition::prelude::*;
use bo_benchmarks::nn_tuning::{LmConfig, NnTuning};
use gp_core::SeArd;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Table 6.3, inference regret (Boston; cancer in %).
const THESIS: &[(&str, [(f64, f64); 2])] = &[
    ("UCB", [(1.64, 0.43), (3.83, 0.01)]),
    ("PI", [(2.15, 0.99), (4.40, 0.01)]),
    ("EI", [(1.99, 1.03), (4.40, 0.01)]),
    ("EST", [(1.65, 0.57), (3.93, 0.01)]),
    ("ES", [(1.79, 0.61), (4.14, 0.00)]),
    ("PES", [(1.52, 0.32), (3.84, 0.01)]),
    ("MES-R", [(1.54, 0.56), (3.96, 0.01)]),
    ("MES-G", [(1.51, 0.61), (3.83, 0.01)]),
];

/// An objective that memoises its noise-free values (the NN score is a deterministic function
/// of the hidden count and the three real hyperparameters), with an optional reference optimum.
struct Cached {
    inner: NnTuning,
    cache: Mutex<HashMap<[u64; 4], f64>>,
    optimum: Option<f64>,
}

impl Objective for Cached {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn dim(&self) -> usize {
        4
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        self.inner.bounds()
    }
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        let key = [
            x[0].floor().to_bits(),
            x[1].to_bits(),
            x[2].to_bits(),
            x[3].to_bits(),
        ];
        if let Some(v) = self.cache.lock().expect("cache").get(&key) {
            return Ok(*v);
        }
        let v = self.inner.eval(x)?;
        self.cache.lock().expect("cache").insert(key, v);
        Ok(v)
    }
    fn optimum(&self) -> Option<f64> {
        self.optimum
    }
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", "e3")?;
    let (repeats, budget, n_init, max_epochs) = match args.profile {
        Profile::Smoke => (
            1,
            Budget {
                iterations: 2,
                candidates: 200,
                rec_every: 1,
            },
            2,
            8,
        ),
        Profile::Quick => (
            2,
            Budget {
                iterations: 20,
                candidates: 1_000,
                rec_every: 5,
            },
            10,
            100,
        ),
        Profile::Full => (
            20,
            Budget {
                iterations: 100,
                candidates: 10_000,
                rec_every: 1,
            },
            10,
            1000,
        ),
    };
    let lm = LmConfig {
        max_epochs,
        ..LmConfig::default()
    };
    let init_seed = sub_seed(args.seed, "ch6/e3/weights", 0);
    let boston = NnTuning::boston(init_seed)?.with_lm_config(lm);
    let cancer = NnTuning::cancer(init_seed)?.with_lm_config(lm);
    let bounds_ub = [boston.score_upper_bound(), cancer.score_upper_bound()];
    let objs: Vec<Arc<dyn Objective>> = vec![
        Arc::new(Cached {
            inner: boston,
            cache: Mutex::default(),
            optimum: None,
        }),
        Arc::new(Cached {
            inner: cancer,
            cache: Mutex::default(),
            optimum: Some(1.0),
        }),
    ];
    let methods = table_methods(EstTarget::Estimate);
    let init: Vec<Vec<Vec<Vec<f64>>>> = objs
        .iter()
        .enumerate()
        .map(|(p, o)| {
            (0..repeats)
                .map(|r| {
                    random_points(
                        &o.bounds(),
                        n_init,
                        sub_seed(args.seed, "ch6/e3/init", (p * 1000 + r) as u64),
                    )
                })
                .collect()
        })
        .collect();
    let n_run = methods
        .iter()
        .filter(|m| matches!(m, MethodSpec::Run { .. }))
        .count();
    let bar = progress(args, (objs.len() * repeats * n_run) as u64, "ch6 e3");
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let seed = args.seed;
    let config = |p: usize, r: usize, m: &Method| {
        let method = match m {
            Method::Est(_) => Method::Est(EstTarget::Known(bounds_ub[p])),
            other => *other,
        };
        bo_config(
            method,
            SeArd::isotropic(1.0, 0.3, 4).expect("valid kernel"),
            1e-2,
            HyperRegime::Slice {
                every: 10,
                n_samples: 10,
            },
            n_init,
            sub_seed(seed, "ch6/e3/bo", (p * 1000 + r) as u64),
            &budget,
        )
    };
    let noise_seed = |_p: usize, _r: usize| 0;
    let problems = vec!["Boston".to_string(), "Cancer".to_string()];
    let suite = run_suite(
        SuiteSpec {
            problems,
            methods,
            repeats,
            budget,
            objectives: objs.iter().map(|o| vec![o.clone(); repeats]).collect(),
            init,
            noise_free: vec![true, true],
            config: &config,
            noise_seed: &noise_seed,
        },
        &log,
        &bar,
    )?;
    bar.finish_and_clear();

    // Cancer regrets in %.
    let scale = [1.0, 100.0];
    let mut header = vec!["method".to_string()];
    for p in &suite.problems {
        header.push(format!("{p} R_T (ours)"));
        header.push(format!("{p} R_T (thesis)"));
        header.push(format!("{p} r_T (ours)"));
    }
    let mut rows = Vec::new();
    for (m, ms) in suite.methods.iter().enumerate() {
        let mut row = vec![ms.label().to_string()];
        for p in 0..2 {
            let th = THESIS
                .iter()
                .find(|(l, _)| *l == ms.label())
                .map(|(_, v)| format!("{:.2}±{:.2}", v[p].0, v[p].1))
                .unwrap_or_else(|| "–".into());
            match suite.stats(p, m) {
                None => row.extend(["not run".to_string(), th, "not run".to_string()]),
                Some(s) if s.n == 0 => row.extend(["failed".to_string(), th, "failed".to_string()]),
                Some(s) => row.extend([
                    pm(scale[p] * s.big_r_final.0, scale[p] * s.big_r_final.1),
                    th,
                    pm(scale[p] * s.r_final.0, scale[p] * s.r_final.1),
                ]),
            }
        }
        rows.push(row);
    }
    std::fs::write(dir.join("summary.csv"), csv_table(&header, &rows))?;
    write_curves_csv(&dir.join("curves.csv"), &suite.curve_rows())?;
    plot_panels(&dir.join("fig6-4ab.png"), &suite.panels(None), 2)?;

    let claims = claims(&suite);
    let body = format!(
        "Networks: one `tanh` hidden layer, Levenberg–Marquardt (MATLAB `trainlm` semantics, \
         at most {max_epochs} epochs, 10 validation failures), fixed weight-init seed \
         {init_seed}, fixed splits (Boston interleaved 80/10/10; cancer: the original Wisconsin \
         699 × 9 set, seeded random 70/20/10). Inputs: hidden units [1, 100] (floored), μ ∈ \
         [1e-6, 100], μ_dec ∈ [0.01, 1], μ_inc ∈ [1.01, 20]. {repeats} repeats, {n_init} shared \
         random initial points, T = {} iterations, H-slice (every 10, |E| = 10), {} random \
         candidates; the recommendation is scored every {} iterations (R_t carried forward in \
         between). Boston regret is against f_ref = the best score {:.4} seen in any run; cancer \
         regret is the validation error in % (f_ref = 1, P9). Scores depend on our trainer, \
         so, as the spec says, only the orderings are targets.\n\n{}\n### Table 6.3 (Boston, \
         Cancer %)\n\n{}\nFigure: `fig6-4ab.png` (regret vs iteration, mean ± 1 SD; cancer \
         unscaled).\n\n{}",
        budget.iterations,
        budget.candidates,
        budget.rec_every,
        suite.f_star[0].first().copied().unwrap_or(f64::NAN),
        not_run_notes(&suite.methods),
        md_table(&header, &rows),
        suite.failure_notes()
    );
    write_report(
        &dir,
        "Chapter 6 — E3: neural-network hyperparameter tuning (Fig. 6-4a,b, Table 6.3)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}

fn claims(suite: &Suite) -> Vec<Claim> {
    let f = |p: usize, l: &str, inf: bool| suite.final_mean(p, l, inf).unwrap_or(f64::NAN);
    let mut out = Vec::new();
    let (mg, u, pi, ei) = (
        f(0, "MES-G", true),
        f(0, "UCB", true),
        f(0, "PI", true),
        f(0, "EI", true),
    );
    out.push(Claim {
        claim: "E3: MES-G's R_T ≤ UCB, PI and EI on Boston".into(),
        reference: "Table 6.3 (1.51 vs 1.64, 2.15, 1.99)".into(),
        ours: format!("MES-G {mg:.3}, UCB {u:.3}, PI {pi:.3}, EI {ei:.3}"),
        rule: "MES-G ≤ each of UCB, PI, EI".into(),
        pass: mg <= u && mg <= pi && mg <= ei,
    });
    let mes = f(0, "MES-G", false).min(f(0, "MES-R", false));
    let rest = ["UCB", "PI", "EI", "EST"]
        .iter()
        .map(|l| f(0, l, false))
        .fold(f64::INFINITY, f64::min);
    out.push(Claim {
        claim: "E3: on Boston, MES has the lowest simple regret (PES not run)".into(),
        reference: "thesis Fig. 6-4a".into(),
        ours: format!("best MES r_T {mes:.3}, best of UCB/PI/EI/EST {rest:.3}"),
        rule: "min(MES-G, MES-R) ≤ min(UCB, PI, EI, EST)".into(),
        pass: mes <= rest,
    });
    let labels = ["UCB", "PI", "EI", "EST", "MES-R", "MES-G"];
    let best = labels
        .iter()
        .filter_map(|l| {
            suite
                .method(l)
                .and_then(|m| suite.stats(1, m))
                .filter(|s| s.n > 0)
                .map(|s| s.big_r_final)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f64::NAN, f64::NAN));
    let tol = best.1.max(1e-9);
    let (cg, cu) = (f(1, "MES-G", true), f(1, "UCB", true));
    out.push(Claim {
        claim: "E3: on cancer, MES-G and UCB are similar and best (PES not run)".into(),
        reference: "Table 6.3 (3.83 % and 3.83 %, best)".into(),
        ours: format!(
            "MES-G {:.2} %, UCB {:.2} %, best {:.2} ± {:.2} %",
            100.0 * cg,
            100.0 * cu,
            100.0 * best.0,
            100.0 * best.1
        ),
        rule: "MES-G and UCB mean R_T ≤ best mean + 1 SD of the best".into(),
        pass: cg <= best.0 + tol && cu <= best.0 + tol,
    });
    out
}
