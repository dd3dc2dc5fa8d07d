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
//! * `e6`: Fig. 6-6, 14-D two-robot pushing and the 25-D planar biped walker with S-random
//!   structure learning.
//!
//! E1–E6 share one runner (`runner`): an experiment file states its functions, methods,
//! budgets and pass criteria; every BO job checkpoints after each iteration under
//! `<out>/ch6/<exp>/jobs/` (`jobs`), so a rerun resumes and loads finished jobs; the job
//! folder is locked by one process at a time (`lock`) and keeps the set-up a later process
//! loads instead of recomputing (`setup`: E2's H-once fits). Each worker runs its jobs on a
//! one-thread rayon pool of its own (`workers`), so every selection is timed by wall and by
//! thread CPU clock with nothing but its own work on that thread. PES and ES
//! (§2.7) run when xtask is built with its feature `entropy-baselines` (default-on); without
//! it their rows say "not run".

mod common;
mod e0;
mod e1;
mod e2;
mod e3;
mod e4;
mod e5;
mod e6;
mod jobs;
mod runner;
mod setup;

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
        "Fig. 6-6: 14-D pushing and 25-D walker (S-random Add-GP)",
    ),
];

/// Runs the experiments named by `--exp` (default: all).
pub fn run(args: &ReproduceArgs) -> anyhow::Result<Outcome> {
    let wanted: Vec<String> = match args.exp.as_deref() {
        None | Some("all") => EXPERIMENTS.iter().map(|(e, _)| e.to_string()).collect(),
        Some(list) => list.split(',').map(|s| s.trim().to_lowercase()).collect(),
    };
    if let Some(filter) = args.method_filter() {
        check_filter(&wanted, &filter)?;
    }
    if let Some(other) = wanted
        .iter()
        .find(|e| args.repeats.is_some() && !["e1", "e2", "e3", "e4"].contains(&e.as_str()))
    {
        anyhow::bail!("--repeats is honoured by ch6 e1-e4 only, not {other}");
    }
    let mut outcome = Outcome::default();
    for exp in &wanted {
        let rows = match exp.as_str() {
            "e0" => e0::run(args)?.into_iter().map(|c| (c, None)).collect(),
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
        let claims = runner::checked(&rows);
        super::print_claims(&args.out.join("ch6").join(exp), &claims);
        for (c, why) in &rows {
            if let Some(why) = why {
                println!("  [NOT RUN] {} — {why}", c.claim);
            }
        }
        outcome.claims.extend(claims);
    }
    Ok(outcome)
}

/// The method rows of experiment `exp` (none for E0, which runs no BO).
fn method_labels(exp: &str) -> Vec<String> {
    let specs = match exp {
        "e1" => e1::methods(),
        "e2" | "e3" => common::table_methods(bo_acquisition::prelude::EstTarget::Estimate),
        "e4" => common::table_methods(bo_acquisition::prelude::EstTarget::Known(5.0)),
        "e5" | "e6" => e5::METHODS
            .iter()
            .map(|(l, m)| common::run_spec(l, *m))
            .collect(),
        _ => Vec::new(),
    };
    specs.iter().map(|m| m.label().to_string()).collect()
}

/// `--methods`: every label must be a row of at least one of the experiments `wanted`, and
/// the filter must not be empty; the error names the label and lists the valid ones.
fn check_filter(wanted: &[String], filter: &[String]) -> anyhow::Result<()> {
    let mut valid: Vec<String> = Vec::new();
    for exp in wanted {
        for l in method_labels(exp) {
            if !valid.contains(&l) {
                valid.push(l);
            }
        }
    }
    if filter.is_empty() {
        anyhow::bail!(
            "--methods names no method; valid rows of {}: {}",
            wanted.join(", "),
            valid.join(", ")
        );
    }
    for l in filter {
        if !valid.contains(l) {
            anyhow::bail!(
                "unknown method {l:?} for --methods (ch6 {}); valid rows: {}",
                wanted.join(", "),
                valid.join(", ")
            );
        }
    }
    Ok(())
}

/// The ch. 6 profile knobs.
pub(crate) fn is_smoke(p: Profile) -> bool {
    p == Profile::Smoke
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ReproduceArgs` of a smoke-profile ch6 run of `exp` (`None`: all).
    fn smoke_args(exp: Option<&str>, seed: u64, out: &std::path::Path) -> ReproduceArgs {
        ReproduceArgs::smoke("ch6", exp, seed, out)
    }

    /// A test-sized E1 (one draw, two iterations, 60 candidates) through the shared runner
    /// with `--methods` naming the cheap rows including PES 1 and ES: every artefact is
    /// written (log with one line per run and iteration of the named rows only, every table
    /// row, figures), PES/ES ran rather than "not run", the per-selection and per-tell times
    /// are recorded, the report lists the rows run and left out, and each claim is checked
    /// exactly when every row it needs ran (the others say NOT RUN and name a missing row).
    #[test]
    fn tiny_e1_runs_the_runner_and_writes_every_artefact() {
        let out = std::env::temp_dir().join(format!("sp-ch6-tiny-{}", std::process::id()));
        let only = ["UCB", "EI", "PES 1", "ES", "MES-G 100", "MES-G 1"];
        let args = ReproduceArgs {
            methods: Some(only.join(", ")),
            ..smoke_args(Some("e1"), 11, &out)
        };
        let settings = e1::Settings {
            repeats: 1,
            budget: common::Budget {
                iterations: 2,
                candidates: 60,
                rec_every: 1,
            },
            n_features: 200,
            grid: 9,
        };
        let rows = e1::run_with(&args, settings).expect("tiny E1");
        assert!(rows.len() >= 10, "{} claims", rows.len());
        let dir = out.join("ch6").join("e1");
        for fig in ["fig6-2.png", "fig6-2-k-sensitivity.png"] {
            let png = std::fs::metadata(dir.join(fig)).expect("figure written");
            assert!(png.len() > 5_000, "{fig}: {} bytes", png.len());
        }
        let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
        assert!(report.contains("master seed `11`"));
        assert!(report.contains("--methods 'UCB, EI, PES 1, ES, MES-G 100, MES-G 1'"));
        let summary = std::fs::read_to_string(dir.join("summary.csv")).expect("summary.csv");
        // Header + every row of Table 6.1; the rows left out say so.
        let all = e1::methods();
        assert_eq!(summary.lines().count(), 1 + all.len(), "{summary}");
        for m in &all {
            let line = summary
                .lines()
                .find(|l| l.starts_with(&format!("{},", m.label())))
                .unwrap_or_else(|| panic!("{} missing: {summary}", m.label()));
            assert_eq!(
                line.contains("not run"),
                !only.contains(&m.label()),
                "{line}"
            );
        }
        let left_out: Vec<&str> = all
            .iter()
            .map(|m| m.label())
            .filter(|l| !only.contains(l))
            .collect();
        assert!(
            report.contains(&format!(
                "**Methods run:** {}. **Left out by `--methods`:** {}.",
                all.iter()
                    .map(|m| m.label())
                    .filter(|l| only.contains(l))
                    .collect::<Vec<_>>()
                    .join(", "),
                left_out.join(", ")
            )),
            "{report}"
        );
        let log = std::fs::read_to_string(dir.join("runs.jsonl")).expect("runs.jsonl");
        let n_ran = if cfg!(feature = "entropy-baselines") {
            only.len()
        } else {
            only.len() - 2
        };
        assert_eq!(log.lines().count(), n_ran * 2);
        let mut methods = std::collections::BTreeSet::new();
        for line in log.lines() {
            let v: serde_json::Value = serde_json::from_str(line).expect("JSON line");
            assert!(v["select_s"].as_f64().is_some_and(|t| t > 0.0), "{line}");
            assert!(v["update_s"].as_f64().is_some_and(|t| t >= 0.0), "{line}");
            if cfg!(target_os = "linux") {
                assert!(
                    v["select_cpu_s"].as_f64().is_some_and(|t| t > 0.0),
                    "{line}"
                );
                assert!(
                    v["update_cpu_s"].as_f64().is_some_and(|t| t >= 0.0),
                    "{line}"
                );
            }
            methods.insert(v["method"].as_str().expect("method").to_string());
        }
        if cfg!(feature = "entropy-baselines") {
            let want: std::collections::BTreeSet<String> =
                only.iter().map(|s| s.to_string()).collect();
            assert_eq!(methods, want);
            assert!(!report.contains("**Not run:**"), "PES/ES must have run");
        } else {
            assert!(report.contains("**Not run:**"));
        }
        // Every claim whose rows all ran has a verdict; the others are NOT RUN in the report
        // and absent from claims.json. Which rows a claim needs is read off its rule/ours text
        // independently of the gating code: the ratio claims name their two rows.
        let line_of = |claim: &str| {
            report
                .lines()
                .find(|l| l.starts_with(&format!("| {claim} |")))
                .unwrap_or_else(|| panic!("{claim} missing: {report}"))
                .to_string()
        };
        let ran_both = cfg!(feature = "entropy-baselines");
        for (claim, verdict) in [
            ("Table 6.1: MES-G(100)/EI", true),
            ("Table 6.1: MES-G(100)/MES-G(1)", true),
            ("Table 6.1: ES ≫ MES-G (ES/MES-G(100))", ran_both),
            (
                "Table 6.1: MES-R(100)/MES-R(1) (roughly linear in K)",
                false,
            ),
            ("Table 6.1: EST/PI (EST has the extra m̂ integral)", false),
            ("E1: PES gets worse as K goes 100 → 10 → 1", false),
            ("E1: MES has the best simple regret", false),
            (
                "E1: MES-G with K = 1 or 10 stays near its K = 100 curve",
                false,
            ),
        ] {
            let line = line_of(claim);
            if verdict {
                assert!(
                    line.ends_with("| PASS |") || line.ends_with("| FAIL |"),
                    "{line}"
                );
            } else {
                assert!(line.ends_with("| NOT RUN |"), "{line}");
                assert!(line.contains("not run: needs "), "{line}");
                if ran_both || !claim.contains("ES ≫") {
                    assert!(line.contains("left out by `--methods`"), "{line}");
                }
            }
        }
        let json: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(dir.join("claims.json")).unwrap())
                .expect("claims.json");
        let n_checked = rows.iter().filter(|(_, n)| n.is_none()).count();
        assert_eq!(json.len(), n_checked);
        assert_eq!(
            n_checked,
            report
                .lines()
                .filter(|l| l.ends_with("| PASS |") || l.ends_with("| FAIL |"))
                .count()
        );
        assert!(n_checked >= 2 && n_checked < rows.len(), "{n_checked}");
        std::fs::remove_dir_all(&out).ok();
    }

    /// The whole smoke profile of every experiment (E0–E6) end to end.
    #[test]
    #[ignore = "minutes at opt-level 1 on 2 loaded cores; run with --ignored, or `cargo xtask reproduce ch6 --profile smoke`"]
    fn full_smoke_run_writes_every_report() {
        let out = std::env::temp_dir().join(format!("sp-ch6-smoke-{}", std::process::id()));
        let args = smoke_args(None, 11, &out);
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
        assert!(e6.contains("| Walker 25-D (ours) |") && !e6.contains("not run"));
        std::fs::remove_dir_all(&out).ok();
    }

    #[test]
    fn unknown_experiment_is_an_error_naming_it() {
        let args = smoke_args(Some("e9"), 1, &std::env::temp_dir());
        let e = run(&args).unwrap_err().to_string();
        assert!(e.contains("\"e9\""), "{e}");
    }

    /// `--repeats` is honoured by E1-E4; asking it of another experiment (or `--repeats 0`)
    /// is an error before anything runs, naming the experiment.
    #[test]
    fn repeats_outside_e1_to_e4_is_an_error_naming_the_experiment() {
        let out = std::env::temp_dir().join(format!("sp-ch6-badr-{}", std::process::id()));
        let args = |exp: &str, repeats: usize| ReproduceArgs {
            repeats: Some(repeats),
            ..smoke_args(Some(exp), 1, &out)
        };
        for exp in ["e0", "e5", "e6"] {
            let e = run(&args(exp, 2)).unwrap_err().to_string();
            assert!(e.contains(exp) && e.contains("e1-e4"), "{e}");
        }
        // `--repeats 0` is refused by the chapter-independent checks (ch8 E5-E7 too).
        let e = super::super::run(&args("e4", 0)).unwrap_err().to_string();
        assert!(e.contains("at least 1"), "{e}");
        assert!(!out.exists());
    }

    /// An unknown `--methods` label is an error before anything runs, naming the label and
    /// listing the rows of the experiments asked for (E2's `MES-G`, not E1's `MES-G 100`);
    /// a label of another experiment is unknown here too, and an empty list is an error.
    #[test]
    fn unknown_method_label_is_an_error_listing_the_valid_ones() {
        let out = std::env::temp_dir().join(format!("sp-ch6-badm-{}", std::process::id()));
        let args = |exp: &str, methods: &str| ReproduceArgs {
            methods: Some(methods.into()),
            ..smoke_args(Some(exp), 1, &out)
        };
        let e = run(&args("e2", "UCB, MES-X")).unwrap_err().to_string();
        assert!(e.contains("\"MES-X\""), "{e}");
        for l in ["UCB", "PI", "EI", "EST", "ES", "PES", "MES-R", "MES-G"] {
            assert!(e.contains(l), "{l}: {e}");
        }
        assert!(!e.contains("MES-G 100"), "{e}");
        let e = run(&args("e2", "MES-G 100")).unwrap_err().to_string();
        assert!(e.contains("\"MES-G 100\""), "{e}");
        let e = run(&args("e1", "MES-G")).unwrap_err().to_string();
        assert!(e.contains("\"MES-G\"") && e.contains("MES-G 100"), "{e}");
        assert!(run(&args("e2", " , ")).is_err());
        let mut ch2 = args("e2", "UCB");
        ch2.chapter = "ch2".into();
        let e = super::super::run(&ch2).unwrap_err().to_string();
        assert!(e.contains("--methods"), "{e}");
        // Nothing ran: no results folder was created.
        assert!(!out.exists());
    }

    /// `--latent-variance` reaches the report (variant note, regenerate line) and is refused
    /// outside ch6.
    #[test]
    fn latent_variance_is_reported_and_ch6_only() {
        let out = std::env::temp_dir().join(format!("sp-ch6-latent-{}", std::process::id()));
        let args = ReproduceArgs {
            methods: Some("EI".into()),
            latent_variance: true,
            ..smoke_args(Some("e1"), 3, &out)
        };
        let settings = e1::Settings {
            repeats: 1,
            budget: common::Budget {
                iterations: 2,
                candidates: 40,
                rec_every: 1,
            },
            n_features: 100,
            grid: 5,
        };
        e1::run_with(&args, settings).expect("tiny E1");
        let report =
            std::fs::read_to_string(out.join("ch6").join("e1").join("report.md")).expect("report");
        assert!(report.contains("--latent-variance`"), "regenerate line");
        assert!(
            report.contains("**Variant (`--latent-variance`):**"),
            "variant note"
        );
        let _ = std::fs::remove_dir_all(&out);
        let mut ch8 = args.clone();
        ch8.chapter = "ch8".into();
        ch8.methods = None;
        let e = super::super::run(&ch8).unwrap_err().to_string();
        assert!(e.contains("--latent-variance"), "{e}");
    }
}
