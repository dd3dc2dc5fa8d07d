//! E1 — Fig. 6-2, Table 6.1: synthetic 3-D GP draws (s² = 5, ℓ = 0.0625, noise 0.01²),
//! H-fixed with the true hyperparameters, one random initial point; UCB, PI, EI, EST (m̂) and
//! MES-G / MES-R with K ∈ {1, 10, 100}; regrets, K-sensitivity and per-selection times.

use super::super::{
    experiment_dir, progress, sub_seed, write_report, Claim, Profile, ReproduceArgs,
};
use super::common::*;
use bo_acquisition::prelude::*;
use bo_benchmarks::synthetic::{GpDrawConfig, GpPriorDraw, MaxSearch};
use std::sync::Arc;
use std::time::Instant;

/// Table 6.1, seconds per selection (MATLAB, Xeon E5-2680 v4).
const THESIS_TIME: &[(&str, f64, f64)] = &[
    ("UCB", 0.08, 0.05),
    ("PI", 0.10, 0.02),
    ("EI", 0.07, 0.03),
    ("EST", 0.15, 0.02),
    ("ES", 8.07, 3.02),
    ("PES 100", 15.24, 4.44),
    ("PES 10", 1.61, 0.50),
    ("PES 1", 0.20, 0.06),
    ("MES-R 100", 5.85, 0.86),
    ("MES-R 10", 0.67, 0.11),
    ("MES-R 1", 0.13, 0.03),
    ("MES-G 100", 0.12, 0.02),
    ("MES-G 10", 0.09, 0.02),
    ("MES-G 1", 0.09, 0.03),
];

fn methods() -> Vec<MethodSpec> {
    let mut m = vec![
        run_spec("UCB", Method::Ucb),
        run_spec("PI", Method::Pi),
        run_spec("EI", Method::Ei),
        run_spec("EST", Method::Est(EstTarget::Estimate)),
        not_run("ES"),
    ];
    for k in [100, 10, 1] {
        m.push(not_run(&format!("PES {k}")));
    }
    for k in [100, 10, 1] {
        m.push(run_spec(&format!("MES-R {k}"), Method::MesRff { k }));
    }
    for k in [100, 10, 1] {
        m.push(run_spec(&format!("MES-G {k}"), Method::MesGumbel { k }));
    }
    m
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", "e1")?;
    let (repeats, budget, n_features, grid) = match args.profile {
        Profile::Smoke => (
            2,
            Budget {
                iterations: 6,
                candidates: 300,
                rec_every: 1,
            },
            1_000,
            25,
        ),
        Profile::Quick => (
            5,
            Budget {
                iterations: 30,
                candidates: 1_000,
                rec_every: 1,
            },
            10_000,
            65,
        ),
        Profile::Full => (
            100,
            Budget {
                iterations: 200,
                candidates: 10_000,
                rec_every: 1,
            },
            10_000,
            65,
        ),
    };
    let mut draw_cfg = GpDrawConfig::thesis_3d()?;
    draw_cfg.n_features = n_features;
    draw_cfg.search = MaxSearch {
        points_per_dim: grid,
        n_refine: 50,
    };
    let kernel = draw_cfg.kernel.clone();
    let noise_var = draw_cfg.noise_std * draw_cfg.noise_std;
    let draws: Vec<Arc<dyn Objective>> = {
        use rayon::prelude::*;
        (0..repeats)
            .into_par_iter()
            .map(|r| {
                GpPriorDraw::new(&draw_cfg, sub_seed(args.seed, "ch6/e1/draw", r as u64))
                    .map(|d| Arc::new(d) as Arc<dyn Objective>)
            })
            .collect::<Result<_, _>>()?
    };
    let init: Vec<Vec<Vec<f64>>> = (0..repeats)
        .map(|r| {
            random_points(
                &draws[r].bounds(),
                1,
                sub_seed(args.seed, "ch6/e1/init", r as u64),
            )
        })
        .collect();
    let methods = methods();
    let n_jobs = repeats
        * methods
            .iter()
            .filter(|m| matches!(m, MethodSpec::Run { .. }))
            .count();
    let bar = progress(args, n_jobs as u64, "ch6 e1");
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let seed = args.seed;
    let config = |_p: usize, r: usize, m: &Method| {
        bo_config(
            *m,
            kernel.clone(),
            noise_var,
            HyperRegime::Fixed,
            1,
            sub_seed(seed, "ch6/e1/bo", r as u64),
            &budget,
        )
    };
    let noise_seed = |_p: usize, r: usize| sub_seed(seed, "ch6/e1/noise", r as u64);
    let suite = run_suite(
        SuiteSpec {
            problems: vec!["GP 3-D".into()],
            methods,
            repeats,
            budget,
            objectives: vec![draws],
            init: vec![init],
            noise_free: vec![false],
            config: &config,
            noise_seed: &noise_seed,
        },
        &log,
        &bar,
    )?;
    bar.finish_and_clear();

    // Table 6.1 (timing) and the regret table.
    let header: Vec<String> = [
        "method",
        "ours s/selection",
        "thesis s/selection",
        "ours r_T",
        "ours R_T",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut rows = Vec::new();
    let mut time_of = std::collections::HashMap::new();
    for (m, ms) in suite.methods.iter().enumerate() {
        let thesis = THESIS_TIME
            .iter()
            .find(|(l, _, _)| *l == ms.label())
            .map(|(_, a, b)| format!("{a:.2}±{b:.2}"))
            .unwrap_or_else(|| "–".into());
        let row = match suite.stats(0, m) {
            None => vec![
                ms.label().into(),
                "not run".into(),
                thesis,
                "not run".into(),
                "not run".into(),
            ],
            Some(s) if s.n == 0 => vec![
                ms.label().into(),
                "failed".into(),
                thesis,
                "failed".into(),
                "failed".into(),
            ],
            Some(s) => {
                time_of.insert(ms.label().to_string(), s.select.0);
                vec![
                    ms.label().into(),
                    format!("{:.4}±{:.4}", s.select.0, s.select.1),
                    thesis,
                    pm(s.r_final.0, s.r_final.1),
                    pm(s.big_r_final.0, s.big_r_final.1),
                ]
            }
        };
        rows.push(row);
    }
    std::fs::write(dir.join("summary.csv"), csv_table(&header, &rows))?;
    write_curves_csv(&dir.join("curves.csv"), &suite.curve_rows())?;
    plot_panels(&dir.join("fig6-2.png"), &suite.panels(None), 2)?;
    plot_panels(
        &dir.join("fig6-2-k-sensitivity.png"),
        &suite.panels(Some(&[
            "MES-G 100",
            "MES-G 10",
            "MES-G 1",
            "MES-R 100",
            "MES-R 10",
            "MES-R 1",
        ])),
        2,
    )?;

    let claims = claims(&suite, &time_of);
    let body = format!(
        "{repeats} GP draws (3-D, s² = 5, ℓ = 0.0625, {n_features} random features, exact maximum \
         on a {grid}³ grid + L-BFGS), observation noise N(0, 0.01²), H-fixed (true \
         hyperparameters), 1 random initial point, T = {} iterations, |X̂| = random candidates \
         of the acquisition optimiser = {}. Regret against the draw's exact maximum. Runs are \
         parallel over (repeat, method) on the rayon pool, so selection times include some \
         contention; each selection itself is single-run.\n\n\
         {}\n\n### Table 6.1 (seconds per selection) and final regrets\n\n{}\n\
         Figures: `fig6-2.png` (r_t and R_t, mean ± 1 SD), `fig6-2-k-sensitivity.png` (MES with \
         K = 1, 10, 100).\n\n{}",
        budget.iterations,
        budget.candidates,
        not_run_notes(&suite.methods),
        md_table(&header, &rows),
        suite.failure_notes()
    );
    write_report(
        &dir,
        "Chapter 6 — E1: synthetic 3-D GP functions (Fig. 6-2, Table 6.1)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}

fn claims(suite: &Suite, time_of: &std::collections::HashMap<String, f64>) -> Vec<Claim> {
    let mut out = Vec::new();
    let f = |l: &str, inf: bool| suite.final_mean(0, l, inf).unwrap_or(f64::NAN);
    let sd = |l: &str| {
        suite
            .method(l)
            .and_then(|m| suite.stats(0, m))
            .map(|s| s.r_final.1)
            .unwrap_or(f64::NAN)
    };
    for fam in ["MES-G", "MES-R"] {
        let (r100, s100) = (f(&format!("{fam} 100"), false), sd(&format!("{fam} 100")));
        let (r10, r1) = (
            f(&format!("{fam} 10"), false),
            f(&format!("{fam} 1"), false),
        );
        let ok = (r10 - r100).abs() <= s100 && (r1 - r100).abs() <= s100;
        out.push(Claim {
            claim: format!("E1: {fam} with K = 1 or 10 stays near its K = 100 curve"),
            reference: "thesis Fig. 6-2 (qualitative)".into(),
            ours: format!("r_T: K=100 {r100:.4} (SD {s100:.4}), K=10 {r10:.4}, K=1 {r1:.4}"),
            rule: "|r_T(K) − r_T(100)| ≤ 1 SD of K = 100, K ∈ {1, 10} [A]".into(),
            pass: ok,
        });
    }
    let (g, r) = (f("MES-G 100", false), f("MES-R 100", false));
    out.push(Claim {
        claim: "E1: MES-G is slightly better than MES-R (simple regret)".into(),
        reference: "thesis Fig. 6-2".into(),
        ours: format!("r_T MES-G 100 {g:.4}, MES-R 100 {r:.4}"),
        rule: "mean r_T(MES-G 100) ≤ mean r_T(MES-R 100)".into(),
        pass: g <= r,
    });
    let mes_best = [
        "MES-G 100",
        "MES-G 10",
        "MES-G 1",
        "MES-R 100",
        "MES-R 10",
        "MES-R 1",
    ]
    .iter()
    .map(|l| f(l, false))
    .fold(f64::INFINITY, f64::min);
    let others = ["UCB", "PI", "EI", "EST"]
        .iter()
        .map(|l| f(l, false))
        .fold(f64::INFINITY, f64::min);
    out.push(Claim {
        claim: "E1: MES has the best simple regret".into(),
        reference: "thesis Fig. 6-2 (PES/ES not run here)".into(),
        ours: format!("best MES r_T {mes_best:.4}, best of UCB/PI/EI/EST {others:.4}"),
        rule: "min over MES variants ≤ min over UCB, PI, EI, EST".into(),
        pass: mes_best <= others,
    });
    let (mg, est) = (f("MES-G 100", true), f("EST", true));
    let rest = ["UCB", "PI", "EI"]
        .iter()
        .map(|l| f(l, true))
        .fold(f64::INFINITY, f64::min);
    out.push(Claim {
        claim: "E1: for inference regret MES ≈ EST, both better than UCB, PI, EI".into(),
        reference: "thesis Fig. 6-2".into(),
        ours: format!("R_T MES-G 100 {mg:.4}, EST {est:.4}, best of UCB/PI/EI {rest:.4}"),
        rule: "max(R_T MES-G 100, R_T EST) < min(R_T UCB, PI, EI)".into(),
        pass: mg.max(est) < rest,
    });
    let t = |l: &str| time_of.get(l).copied().unwrap_or(f64::NAN);
    let ratio = |a: &str, b: &str| t(a) / t(b);
    for (claim, a, b, rule, pass) in [
        (
            "Table 6.1: MES-G(100)/EI",
            "MES-G 100",
            "EI",
            "≤ 2.5",
            ratio("MES-G 100", "EI") <= 2.5,
        ),
        (
            "Table 6.1: MES-G(100)/MES-G(1)",
            "MES-G 100",
            "MES-G 1",
            "≤ 1.5",
            ratio("MES-G 100", "MES-G 1") <= 1.5,
        ),
        (
            "Table 6.1: MES-R(100)/MES-R(1) (roughly linear in K)",
            "MES-R 100",
            "MES-R 1",
            "≥ 20",
            ratio("MES-R 100", "MES-R 1") >= 20.0,
        ),
        (
            "Table 6.1: EST/PI (EST has the extra m̂ integral)",
            "EST",
            "PI",
            "> 1",
            ratio("EST", "PI") > 1.0,
        ),
    ] {
        let th = |l: &str| {
            THESIS_TIME
                .iter()
                .find(|x| x.0 == l)
                .map(|x| x.1)
                .unwrap_or(f64::NAN)
        };
        out.push(Claim {
            claim: claim.into(),
            reference: format!("thesis {:.2}", th(a) / th(b)),
            ours: format!("{:.2} ({:.4} s / {:.4} s)", ratio(a, b), t(a), t(b)),
            rule: rule.into(),
            pass,
        });
    }
    out
}
