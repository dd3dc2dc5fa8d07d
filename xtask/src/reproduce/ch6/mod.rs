//! Chapter 6 — Bayesian optimisation guided by max-values (MES, EST, Add-MES): experiments
//! E0–E6 of spec ch. 6 §8, each under `results/ch6/<exp>/` with `runs.jsonl`, `summary.csv`
//! (laid out like the thesis table), `curves.csv`, figures and `report.md`.
//!
//! * `e0`: Fig. 6-1, the Gumbel fit of the mean-field CDF of `y*`;
//! * `e1`: Fig. 6-2 / Table 6.1, synthetic 3-D GP draws, regrets and per-selection times;
//! * `e2`: Fig. 6-3 / Table 6.2, optimisation test functions;
//! * `e3`: Fig. 6-4a,b / Table 6.3, NN tuning (Boston, breast cancer);
//! * `e5`: Fig. 6-5, synthetic additive GPs, `d = 10 … 100`;
//! * `e4`: Fig. 6-4c,d / Table 6.3, robot pushing 3-D/4-D (kitchen-sim);
//! * `e6`: Fig. 6-6, 14-D two-robot pushing with S-random structure learning (the 25-D walker
//!   is reported as not run, see [`e6::WALKER_NOT_RUN`]).
//!
//! E1–E6 share one runner (`runner`): an experiment file states its functions, methods,
//! budgets and pass criteria. PES and ES (§2.7) run when xtask is built with its feature
//! `entropy-baselines` (default-on); without it their rows say "not run".

mod common;
mod e0;
mod e1;
mod e2;
mod e3;
mod e4;
mod e5;
mod e6;
mod runner;

use super::{Outcome, Profile, ReproduceArgs};

/// The experiments, in order, with a one-line description.
pub const EXPERIMENTS: &[(&str, &str)] = &[
    ("e0", "Fig. 6-1: Gumbel fit of the mean-field CDF of y*"),
    (
        "e1",
        "Fig. 6-2, Table 6.1: 3-D GP draws, regret and selection time",
    ),
    ("e2", "Fig. 6-3, Table 6.2: optimisation test functions"),
    ("e3", "Fig. 6-4a,b, Table 6.3: NN tuning (Boston, cancer)"),
    ("e4", "Fig. 6-4c,d, Table 6.3: robot pushing 3-D/4-D"),
    ("e5", "Fig. 6-5: additive GPs, d = 10 … 100"),
    (
        "e6",
        "Fig. 6-6: 14-D pushing (S-random Add-GP); 25-D walker not run",
    ),
];

/// Runs the experiments named by `--exp` (default: all).
pub fn run(args: &ReproduceArgs) -> anyhow::Result<Outcome> {
    let wanted: Vec<String> = match args.exp.as_deref() {
        None | Some("all") => EXPERIMENTS.iter().map(|(e, _)| e.to_string()).collect(),
        Some(list) => list.split(',').map(|s| s.trim().to_lowercase()).collect(),
    };
    let mut outcome = Outcome::default();
    for exp in &wanted {
        let claims = match exp.as_str() {
            "e0" => e0::run(args)?,
            "e1" => e1::run(args)?,
            "e2" => e2::run(args)?,
            "e3" => e3::run(args)?,
            "e4" => e4::run(args)?,
            "e5" => e5::run(args)?,
            "e6" => e6::run(args)?,
            other => anyhow::bail!(
                "unknown ch6 experiment {other:?}; known: {}",
                EXPERIMENTS
                    .iter()
                    .map(|(e, _)| *e)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        super::print_claims(&args.out.join("ch6").join(exp), &claims);
        outcome.claims.extend(claims);
    }
    Ok(outcome)
}

/// The ch. 6 profile knobs.
pub(crate) fn is_smoke(p: Profile) -> bool {
    p == Profile::Smoke
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test-sized E1 (one draw, two iterations, 60 candidates, the cheap rows including PES 1
    /// and ES) through the shared runner: every artefact is written (log with one line per
    /// run and iteration, tables, figures, report with a verdict per claim), PES/ES ran rather
    /// than "not run", and the per-selection and per-tell times are recorded.
    #[test]
    fn tiny_e1_runs_the_runner_and_writes_every_artefact() {
        let out = std::env::temp_dir().join(format!("sp-ch6-tiny-{}", std::process::id()));
        let args = ReproduceArgs {
            chapter: "ch6".into(),
            profile: Profile::Smoke,
            exp: Some("e1".into()),
            seed: 11,
            out: out.clone(),
            quiet: true,
        };
        let only = vec!["UCB", "EI", "PES 1", "ES", "MES-R 1", "MES-G 1"];
        let settings = e1::Settings {
            repeats: 1,
            budget: common::Budget {
                iterations: 2,
                candidates: 60,
                rec_every: 1,
            },
            n_features: 200,
            grid: 9,
            only: Some(only.clone()),
        };
        let claims = e1::run_with(&args, settings).expect("tiny E1");
        assert!(claims.len() >= 10, "{} claims", claims.len());
        let dir = out.join("ch6").join("e1");
        for fig in ["fig6-2.png", "fig6-2-k-sensitivity.png"] {
            let png = std::fs::metadata(dir.join(fig)).expect("figure written");
            assert!(png.len() > 5_000, "{fig}: {} bytes", png.len());
        }
        let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
        assert!(report.contains("| PASS |") || report.contains("| FAIL |"));
        assert!(report.contains("master seed `11`"));
        let summary = std::fs::read_to_string(dir.join("summary.csv")).expect("summary.csv");
        // Header + the 6 rows asked for.
        assert_eq!(summary.lines().count(), 1 + only.len(), "{summary}");
        let log = std::fs::read_to_string(dir.join("runs.jsonl")).expect("runs.jsonl");
        assert_eq!(log.lines().count(), only.len() * 2);
        let mut methods = std::collections::BTreeSet::new();
        for line in log.lines() {
            let v: serde_json::Value = serde_json::from_str(line).expect("JSON line");
            assert!(v["select_s"].as_f64().is_some_and(|t| t > 0.0), "{line}");
            assert!(v["update_s"].as_f64().is_some_and(|t| t >= 0.0), "{line}");
            methods.insert(v["method"].as_str().expect("method").to_string());
        }
        if cfg!(feature = "entropy-baselines") {
            assert!(
                methods.contains("PES 1") && methods.contains("ES"),
                "{methods:?}"
            );
            assert!(!report.contains("**Not run:**"), "PES/ES must have run");
        } else {
            assert!(report.contains("**Not run:**"));
        }
        std::fs::remove_dir_all(&out).ok();
    }

    /// The whole smoke profile of every experiment (E0–E6) end to end.
    #[test]
    #[ignore = "minutes at opt-level 1 on 2 loaded cores; run with --ignored, or `cargo xtask reproduce ch6 --profile smoke`"]
    fn full_smoke_run_writes_every_report() {
        let out = std::env::temp_dir().join(format!("sp-ch6-smoke-{}", std::process::id()));
        let args = ReproduceArgs {
            chapter: "ch6".into(),
            profile: Profile::Smoke,
            exp: None,
            seed: 11,
            out: out.clone(),
            quiet: true,
        };
        let outcome = run(&args).expect("ch6 smoke run");
        assert!(!outcome.claims.is_empty());
        for (exp, figure) in [
            ("e0", "fig6-1.png"),
            ("e1", "fig6-2.png"),
            ("e2", "fig6-3.png"),
            ("e3", "fig6-4ab.png"),
            ("e4", "fig6-4cd.png"),
            ("e5", "fig6-5.png"),
            ("e6", "fig6-6.png"),
        ] {
            let dir = out.join("ch6").join(exp);
            assert!(
                std::fs::metadata(dir.join(figure)).is_ok(),
                "{exp}: {figure}"
            );
            let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
            assert!(
                report.contains("| PASS |") || report.contains("| FAIL |"),
                "{exp}"
            );
        }
        let e6 = std::fs::read_to_string(out.join("ch6/e6/report.md")).unwrap();
        assert!(e6.contains("Walker (25-D): not run"));
        std::fs::remove_dir_all(&out).ok();
    }

    #[test]
    fn unknown_experiment_is_an_error_naming_it() {
        let args = ReproduceArgs {
            chapter: "ch6".into(),
            profile: Profile::Smoke,
            exp: Some("e9".into()),
            seed: 1,
            out: std::env::temp_dir(),
            quiet: true,
        };
        let e = run(&args).unwrap_err().to_string();
        assert!(e.contains("\"e9\""), "{e}");
    }
}
