//! E3 — Fig. 6-4a,b, Table 6.3 (Boston, cancer columns): tuning the four Levenberg–Marquardt
//! hyperparameters of a one-hidden-layer network (bo-benchmarks `nn_tuning`), H-slice
//! (every 10 iterations, |E| = 10), 10 shared random initial points, EST with the known upper
//! bounds 20 and 1. Regret against `f_ref` (P9): the best score seen by any run (Boston) and
//! `1` (cancer, in %, i.e. the validation error).

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::runner::{self, gate_all, thesis_text, ClaimRow, Experiment, Problem, ReportText};
use bo_acquisition::prelude::*;
use bo_benchmarks::nn_tuning::{LmConfig, NnTuning};
use gp_core::SeArd;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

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

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    // (repeats, iterations, candidates, recommendation period, initial points, LM epochs)
    let (repeats, iterations, candidates, rec_every, n_init, max_epochs) = match args.profile {
        Profile::Smoke => (1, 2, 200, 1, 2, 8),
        Profile::Quick => (2, 20, 1_000, 5, 10, 100),
        Profile::Full => (20, 100, 10_000, 1, 10, 1000),
    };
    let (repeats, repeats_note) = repeats_override(args, repeats);
    let budget = Budget::new(iterations, candidates, rec_every);
    let lm = LmConfig {
        max_epochs,
        ..LmConfig::default()
    };
    let init_seed = sub_seed(args.seed, "ch6/e3/weights", 0);
    let boston = NnTuning::boston(init_seed)?.with_lm_config(lm);
    let cancer = NnTuning::cancer(init_seed)?.with_lm_config(lm);
    let bounds_ub = [boston.score_upper_bound(), cancer.score_upper_bound()];
    let cached = |inner: NnTuning, optimum: Option<f64>| -> Arc<dyn Objective> {
        Arc::new(Cached {
            inner,
            cache: Mutex::default(),
            optimum,
        })
    };
    let problems = vec![
        Problem::same("Boston", cached(boston, None), repeats, n_init, true),
        Problem::same("Cancer", cached(cancer, Some(1.0)), repeats, n_init, true),
    ];
    let config = |p: usize, _r: usize, m: &Method| {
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
            &budget,
        )
    };
    let run = runner::run(
        args,
        Experiment {
            exp: "e3",
            problems,
            methods: table_methods(EstTarget::Estimate),
            repeats,
            budget,
            config: &config,
        },
    )?;
    let suite = &run.suite;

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
        for (p, sc) in scale.iter().enumerate() {
            let th = thesis_text(THESIS, ms.label(), p).unwrap_or_else(|| "–".into());
            match suite.stats(p, m) {
                None => row.extend(["not run".to_string(), th, "not run".to_string()]),
                Some(s) if s.n == 0 => row.extend(["failed".to_string(), th, "failed".to_string()]),
                Some(s) => row.extend([
                    pm(sc * s.big_r_final.0, sc * s.big_r_final.1),
                    th,
                    pm(sc * s.r_final.0, sc * s.r_final.1),
                ]),
            }
        }
        rows.push(row);
    }
    let claims = claims(suite);
    let setting = format!(
        "Networks: one `tanh` hidden layer, Levenberg–Marquardt (MATLAB `trainlm` semantics, \
         at most {max_epochs} epochs, 10 validation failures), fixed weight-init seed \
         {init_seed}, fixed splits (Boston interleaved 80/10/10; cancer: the original Wisconsin \
         699 × 9 set, seeded random 70/20/10). Inputs: hidden units [1, 100] (floored), μ ∈ \
         [1e-6, 100], μ_dec ∈ [0.01, 1], μ_inc ∈ [1.01, 20]. {repeats} repeats{repeats_note}, {n_init} shared \
         random initial points, T = {iterations} iterations, H-slice (every 10, |E| = 10), \
         {candidates} random candidates, PES with {PES_K} x*; the recommendation is scored \
         every {rec_every} iterations (R_t carried forward in between). Boston regret is \
         against f_ref = the best score {:.4} seen in any run; cancer regret is the validation \
         error in % (f_ref = 1, P9). Scores depend on our trainer, so, as the spec says, only \
         the orderings are targets.",
        suite.f_star[0].first().copied().unwrap_or(f64::NAN),
    );
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E3: neural-network hyperparameter tuning (Fig. 6-4a,b, Table 6.3)",
            setting,
            table_title: "Table 6.3 (Boston, Cancer %)",
            table: (header, rows),
            extra: "The figure shows cancer regret unscaled (fraction, not %).\n".into(),
            figure: ("fig6-4ab.png", 2),
            simple_only: false,
        },
        &claims,
    )?;
    Ok(claims)
}

fn claims(suite: &Suite) -> Vec<ClaimRow> {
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
    let pes = f(0, "PES", false);
    let rest = ["UCB", "PI", "EI", "EST", "ES"]
        .iter()
        .map(|l| f(0, l, false))
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    out.push(Claim {
        claim: "E3: on Boston, MES and PES have the lowest simple regret".into(),
        reference: "thesis Fig. 6-4a".into(),
        ours: format!("best MES r_T {mes:.3}, PES {pes:.3}, best of UCB/PI/EI/EST/ES {rest:.3}"),
        rule: "min(MES-G, MES-R) ≤ min(UCB, PI, EI, EST, ES) and PES ≤ the same".into(),
        pass: mes <= rest && pes <= rest,
    });
    let labels = ["UCB", "PI", "EI", "EST", "ES", "PES", "MES-R", "MES-G"];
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
    let (cg, cu, cp) = (f(1, "MES-G", true), f(1, "UCB", true), f(1, "PES", true));
    out.push(Claim {
        claim: "E3: on cancer, MES-G, PES and UCB are similar and best".into(),
        reference: "Table 6.3 (3.83 %, 3.84 %, 3.83 %; best)".into(),
        ours: format!(
            "MES-G {:.2} %, PES {:.2} %, UCB {:.2} %, best {:.2} ± {:.2} %",
            100.0 * cg,
            100.0 * cp,
            100.0 * cu,
            100.0 * best.0,
            100.0 * best.1
        ),
        rule: "MES-G, PES and UCB mean R_T ≤ best mean + 1 SD of the best".into(),
        pass: cg <= best.0 + tol && cu <= best.0 + tol && cp <= best.0 + tol,
    });
    gate_all(
        suite,
        out,
        &[&["MES-G", "UCB", "PI", "EI"], &labels, &labels],
    )
}
