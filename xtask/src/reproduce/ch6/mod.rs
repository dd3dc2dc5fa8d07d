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
//! * `e6` (14-D pushing, walker): reported as not run (see its report).
//!
//! PES and ES (§2.7) are listed in every table and reported "not run" until bo-acquisition
//! provides them (feature `entropy-baselines`); no number is made up for them.

mod common;
mod e0;
mod e1;
mod e2;
mod e3;
mod e4;
mod e5;

use super::{experiment_dir, write_report, Claim, Outcome, Profile, ReproduceArgs};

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
    ("e6", "Fig. 6-6: 14-D pushing and 25-D walker (not run)"),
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
            "e6" => not_run(args, exp)?,
            other => anyhow::bail!(
                "unknown ch6 experiment {other:?}; known: {}",
                EXPERIMENTS
                    .iter()
                    .map(|(e, _)| *e)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        println!(
            "ch6 {exp}: wrote {}",
            args.out.join("ch6").join(exp).display()
        );
        for c in &claims {
            println!(
                "  [{}] {} — {}",
                if c.pass { "PASS" } else { "FAIL" },
                c.claim,
                c.ours
            );
        }
        outcome.claims.extend(claims);
    }
    Ok(outcome)
}

/// E6: written as a report that says why nothing ran.
fn not_run(args: &ReproduceArgs, exp: &str) -> anyhow::Result<Vec<Claim>> {
    let dir = experiment_dir(args, "ch6", exp)?;
    let body = match exp {
        "e6" => {
            "**Not run.** E6 (14-D two-robot pushing and the 25-D walker with S-random \
              structure learning) needs the 14-D pushing objective wired to the Add-GP loop and \
              a port of the walker dynamics (not part of this project yet). The claim \
              \"Add-MES is competitive with Add-GP-UCB\" is therefore not checked."
        }
        _ => "**Not run.**",
    };
    write_report(
        &dir,
        &format!("Chapter 6 — {exp} (not run)"),
        args,
        body,
        &[],
        0.0,
    )?;
    Ok(Vec::new())
}

/// The ch. 6 profile knobs.
pub(crate) fn is_smoke(p: Profile) -> bool {
    p == Profile::Smoke
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The smoke profile of E0, E3 and E5 runs end to end and writes every artefact (figure,
    /// tables, log, report with a verdict per claim). E1 and E2 are left to `cargo xtask
    /// reproduce ch6 --profile smoke` (release), to keep this test short at opt-level 1.
    #[test]
    #[ignore = "about 150 s at opt-level 1 on 2 loaded cores; run with --ignored, or `cargo xtask reproduce ch6 --profile smoke`"]
    fn smoke_run_writes_figures_tables_and_reports() {
        let out = std::env::temp_dir().join(format!("sp-ch6-test-{}", std::process::id()));
        let args = ReproduceArgs {
            chapter: "ch6".into(),
            profile: Profile::Smoke,
            exp: Some("e0,e3,e5,e6".into()),
            seed: 11,
            out: out.clone(),
            quiet: true,
        };
        let outcome = run(&args).expect("ch6 smoke run");
        assert!(!outcome.claims.is_empty());
        for (exp, figure) in [
            ("e0", "fig6-1.png"),
            ("e3", "fig6-4ab.png"),
            ("e5", "fig6-5.png"),
        ] {
            let dir = out.join("ch6").join(exp);
            let png = std::fs::metadata(dir.join(figure)).expect("figure written");
            assert!(png.len() > 5_000, "{exp}: figure of {} bytes", png.len());
            let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
            assert!(
                report.contains("| PASS |") || report.contains("| FAIL |"),
                "{exp}: no verdicts"
            );
            assert!(report.contains("master seed `11`"));
            let summary = std::fs::read_to_string(dir.join("summary.csv")).expect("summary.csv");
            assert!(summary.lines().count() >= 2, "{exp}: empty summary");
        }
        let e3 = std::fs::read_to_string(out.join("ch6/e3/report.md")).unwrap();
        assert!(
            e3.contains("PES") && e3.contains("not run"),
            "PES must be reported as not run"
        );
        let log = std::fs::read_to_string(out.join("ch6/e3/runs.jsonl")).unwrap();
        // 6 methods × 2 tasks × 1 repeat × 2 iterations.
        assert_eq!(log.lines().count(), 24);
        let e6 = std::fs::read_to_string(out.join("ch6/e6/report.md")).unwrap();
        assert!(e6.contains("Not run"));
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
