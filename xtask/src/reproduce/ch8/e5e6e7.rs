//! E5 (50-D synthetic additive Laplace, Fig. 8-13), E6 (robot pushing 14-D, Fig. 8-14) and
//! E7 (rover 60-D, Fig. 8-16): batch BO through the common ask/tell interface (spec ch. 8 §6,
//! §7). Function evaluation time is excluded from the algorithm time.

use super::bo::{run_suite, select_methods, Arms, Factory, Method, SuiteSpec};
use super::util::{median, BatchTrace};
use super::Prof;
use crate::reproduce::{experiment_dir, sub_seed, write_report_rows, Claim, ReproduceArgs};
use bo_acquisition::Objective;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw};
use ebo_ensemble::{BatchOptimizer, Cem, CemConfig, EboConfig, EboOptimizer, Turbo, TurboConfig};
use std::time::Instant;

fn ebo_factory(cfg: EboConfig) -> Factory {
    Box::new(move |b, seed| {
        let c = EboConfig {
            seed,
            ..cfg.clone()
        };
        Ok(Box::new(EboOptimizer::new(b, c)?) as Box<dyn BatchOptimizer>)
    })
}

fn cem_factory() -> Factory {
    Box::new(|b, seed| {
        Ok(Box::new(Cem::new(
            b,
            CemConfig {
                seed,
                ..CemConfig::default()
            },
        )?) as Box<dyn BatchOptimizer>)
    })
}

fn turbo_factory() -> Factory {
    Box::new(|b, seed| {
        Ok(Box::new(Turbo::new(
            b,
            TurboConfig {
                seed,
                ..TurboConfig::default()
            },
        )?) as Box<dyn BatchOptimizer>)
    })
}

/// The profile's reductions of an EBO configuration (acquisition effort).
fn reduce(mut c: EboConfig, prof: &Prof) -> EboConfig {
    c.opt_n = c.opt_n.min(prof.bo_opt_n);
    c.local_max_evals = c.local_max_evals.min(prof.bo_local_evals);
    c
}

fn config_note(cfg: &EboConfig) -> String {
    format!(
        "EBO configuration: `{}`\n\n",
        serde_json::to_string(cfg).unwrap_or_default()
    )
}

/// Writes the report with its claim rows (a row with a reason is NOT RUN) and returns the
/// checked claims, the ones that go into `claims.json` and the outcome.
fn finish(
    dir: &std::path::Path,
    title: &str,
    args: &ReproduceArgs,
    body: &str,
    rows: Vec<(Claim, Option<String>)>,
    seconds: f64,
) -> anyhow::Result<Vec<Claim>> {
    write_report_rows(dir, title, args, body, &rows, seconds)?;
    Ok(rows
        .into_iter()
        .filter(|(_, why)| why.is_none())
        .map(|(c, _)| c)
        .collect())
}

/// E5's arms for a function with optimum `f_star` and EBO configuration `cfg` (`None`: the
/// EBO/PBO arms as labels only, for checking `--methods` before anything is drawn).
fn e5_methods(prof: &Prof, f_star: f64, cfg: Option<&EboConfig>) -> Vec<Method> {
    let mut methods = super::svi_methods(prof, 0.01, f_star, 100);
    for (label, pbo) in [("PBO", true), ("EBO", false)] {
        methods.push(match cfg {
            Some(c) => Method::Run {
                label: label.into(),
                make: ebo_factory(if pbo { c.clone().pbo() } else { c.clone() }),
            },
            None => Method::NotRun {
                label: label.into(),
                reason: "label only".into(),
            },
        });
    }
    methods
}

/// E5: regret `r_t = f* − max f(x)` (noise-free values) vs iteration and algorithm time.
pub fn e5(args: &ReproduceArgs, prof: &Prof) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    // `--methods` is checked against E5's arms before any function is drawn.
    select_methods(
        e5_methods(prof, 0.0, None),
        args.method_filter().as_deref(),
        "e5",
    )?;
    let dir = experiment_dir(args, "ch8", "e5")?;
    let mut problems: Vec<(String, Box<dyn Objective>)> = Vec::new();
    let mut cfgs = Vec::new();
    for i in 0..prof.e5_functions {
        let mut fc = AdditiveDrawConfig::ebo_laplace(prof.e5_dim, prof.e5_support);
        fc.grid_points = prof.e5_grid;
        let f = AdditiveGpDraw::new(&fc, sub_seed(args.seed, "e5-fn", i as u64))?;
        let z = super::util::labels_of(f.groups(), prof.e5_dim);
        let f_star = f.optimum().unwrap_or(0.0);
        let cfg = EboConfig {
            batch_size: prof.e5_batch,
            ..EboConfig::synthetic50(z, vec![10; prof.e5_dim], f_star)
        };
        cfgs.push(reduce(cfg, prof));
        problems.push((format!("f{i} ({}-D)", prof.e5_dim), Box::new(f)));
    }
    // One configuration per function (its own z and f*): run each function as its own suite.
    let repeats = args.repeats.unwrap_or(prof.e5_repeats);
    let mut body = String::new();
    let mut claims = Vec::new();
    let mut arms = Arms::default();
    let mut ebo_better_pbo = (0, 0);
    let mut ebo_better_svi = (0, 0);
    let mut first_dir_written = false;
    let log_all = dir.join("runs.jsonl");
    let mut all_log = String::new();
    for (i, ((name, obj), cfg)) in problems.into_iter().zip(cfgs).enumerate() {
        let f_star = obj.optimum().unwrap_or(0.0);
        let methods = e5_methods(prof, f_star, Some(&cfg));
        let methods = select_methods(methods, args.method_filter().as_deref(), "e5")?;
        arms = Arms::of(&methods);
        let sub = dir.join(format!("f{i}"));
        std::fs::create_dir_all(&sub)?;
        let suite = run_suite(
            args,
            SuiteSpec {
                exp: &format!("e5-f{i}"),
                problems: vec![(name.clone(), obj)],
                methods,
                repeats,
                n_init: 0,
                iterations: prof.e5_iterations,
                batch: prof.e5_batch,
                noise_free: false,
                progress_lines: false,
                checkpoint: args.profile == crate::reproduce::Profile::Full,
            },
            &sub,
        )?;
        all_log.push_str(&std::fs::read_to_string(sub.join("runs.jsonl"))?);
        let regret = move |t: &BatchTrace| -> Vec<f64> {
            let mut best = f64::NEG_INFINITY;
            t.batch_f
                .iter()
                .map(|&f| {
                    best = best.max(f);
                    f_star - best
                })
                .collect()
        };
        let table =
            suite.write_outputs(&sub, "fig8-13.png", "regret r_t", &regret, &arms.not_run)?;
        if !first_dir_written {
            std::fs::copy(sub.join("fig8-13.png"), dir.join("fig8-13.png"))?;
            first_dir_written = true;
        }
        body.push_str(&format!("### {name} (f* = {f_star:.4})\n\n{table}\n"));
        let fin = |l: &str| {
            suite
                .method(l)
                .map(|m| median(&suite.finals(0, m, &regret)))
                .filter(|v| v.is_finite())
        };
        if let (Some(e), Some(p)) = (fin("EBO"), fin("PBO")) {
            ebo_better_pbo.1 += 1;
            if e < p {
                ebo_better_pbo.0 += 1;
            }
        }
        if let (Some(a), Some(s)) = (fin("BO-Add-SVI"), fin("BO-SVI")) {
            ebo_better_svi.1 += 1;
            if a < s {
                ebo_better_svi.0 += 1;
            }
        }
        if i == 0 {
            body.insert_str(0, &config_note(&cfg));
        }
    }
    std::fs::write(&log_all, all_log)?;
    let all = (1, repeats);
    claims.push(arms.gate(
        &["EBO", "PBO"],
        all,
        Claim {
            claim: "E5: EBO ≪ PBO (randomised partitions matter) — qualitative".into(),
            reference: "Fig. 8-13: EBO lower regret than PBO on every function".into(),
            ours: format!(
                "EBO final median regret < PBO on {}/{} functions",
                ebo_better_pbo.0, ebo_better_pbo.1
            ),
            rule: "EBO < PBO on every function".into(),
            pass: ebo_better_pbo.1 > 0 && ebo_better_pbo.0 == ebo_better_pbo.1,
        },
    ));
    claims.push(arms.gate(
        &["BO-SVI", "BO-Add-SVI"],
        all,
        Claim {
            claim: "E5: BO-Add-SVI < BO-SVI, BO-SVI worst — qualitative".into(),
            reference: "Fig. 8-13".into(),
            ours: if ebo_better_svi.1 == 0 {
                "not run (SVI arms not in this profile/build)".into()
            } else {
                format!(
                    "BO-Add-SVI < BO-SVI on {}/{} functions",
                    ebo_better_svi.0, ebo_better_svi.1
                )
            },
            rule: "on every function".into(),
            pass: ebo_better_svi.1 > 0 && ebo_better_svi.0 == ebo_better_svi.1,
        },
    ));
    body.insert_str(
        0,
        &format!(
            "{} function(s), D = {}, {} support points, B = {}, {} iterations, {} repeat(s), no \
             initial points; EBO/PBO with the known z, k = 10, Gibbs off (§3.10 synthetic row). \
             Regret uses noise-free values of the queried points. Per-function results under \
             `f<i>/`.\n\n",
            prof.e5_functions,
            prof.e5_dim,
            prof.e5_support,
            prof.e5_batch,
            prof.e5_iterations,
            repeats
        ),
    );
    finish(
        &dir,
        "Chapter 8 — E5: EBO on 50-D synthetic functions (Fig. 8-13)",
        args,
        &body,
        claims,
        t0.elapsed().as_secs_f64(),
    )
}

/// Issue #5's cost target for E6's full protocol, from the EBO traces of its repeats: the
/// slowest repeat's algorithm CPU time (all threads) must stay under 90 min. A process that
/// always has a runnable thread takes no longer in wall time than in CPU time on an otherwise
/// idle machine, so the CPU time bounds the idle 2-core wall time whatever else shared the
/// machine during the run; the measured wall time is reported beside it (`load`: the machine
/// load to quote).
fn protocol_time_claim(ebo_runs: &[&BatchTrace], load: &str) -> Claim {
    let slowest =
        |v: &dyn Fn(&BatchTrace) -> f64| ebo_runs.iter().map(|t| v(t)).fold(f64::NAN, f64::max);
    let wall = slowest(&|t| t.algo_s.last().copied().unwrap_or(f64::NAN));
    let cpu = slowest(&|t| t.algo_cpu_s.last().copied().unwrap_or(f64::NAN));
    Claim {
        claim: "E6 (issue #5): one repeat of the full protocol (10⁴ + 2·10⁴ observations, 200 \
                iterations) in under 90 minutes on 2 cores"
            .into(),
        reference: "issue #5 target (thesis: minutes on 240 cores)".into(),
        ours: format!(
            "EBO algorithm time (evaluations excluded), slowest of {} repeat(s): {:.1} min CPU \
             (all threads), {:.1} min wall on this machine (load when this report was written, \
             not necessarily while the runs ran: {load})",
            ebo_runs.len(),
            cpu / 60.0,
            wall / 60.0,
        ),
        rule: "CPU time < 90 min (it bounds the wall time on an idle machine: wall ≤ CPU for a \
               process that always has a runnable thread)"
            .into(),
        pass: cpu < 90.0 * 60.0,
    }
}

/// E6 (push 14-D) or E7 (rover 60-D): median best reward per iteration.
///
/// The leaf overlap is `ε = 0`, what the thesis ran ("We used ε = 0 in our experiments", ch. 8
/// discussion of EBO's failure modes; the authors' public EBO code fixes the overlap at 0 in its
/// Mondrian node whatever the configuration says), not the §3.10 table's 0.05 (push) / 0.01
/// (rover): see docs/reproduction/ch8.md, "DECISION: leaf overlap".
pub fn e6e7(args: &ReproduceArgs, prof: &Prof, rover: bool) -> anyhow::Result<Vec<Claim>> {
    e6e7_arms(args, prof, rover, None)
}

/// `e6ebo`: E6's EBO arm alone, one repeat (repeat 0 of E6: the same initial design and seeds,
/// written to `ch8/e6ebo/`), with one progress line per iteration: the cost test of the full
/// protocol (issue #5). The claims that need the other arms or several repeats are NOT RUN.
/// `table_overlap`: the §3.10 push row's `ε = 0.05` instead of the `ε = 0` the thesis ran,
/// written to `ch8/e6ebo-table-eps/`.
pub fn e6_ebo_only(
    args: &ReproduceArgs,
    prof: &Prof,
    table_overlap: bool,
) -> anyhow::Result<Vec<Claim>> {
    e6e7_arms(args, prof, false, Some(table_overlap))
}

/// E6/E7 with every arm (`ebo_only = None`) or the EBO arm alone for one repeat
/// (`Some(table_overlap)`, see [`e6_ebo_only`]).
fn e6e7_arms(
    args: &ReproduceArgs,
    prof: &Prof,
    rover: bool,
    ebo_only: Option<bool>,
) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let exp = if rover { "e7" } else { "e6" };
    let dir = experiment_dir(
        args,
        "ch8",
        match ebo_only {
            None => exp,
            Some(false) => "e6ebo",
            Some(true) => "e6ebo-table-eps",
        },
    )?;
    let (obj, mut cfg, n_init, iters, batch, repeats): (Box<dyn Objective>, _, _, _, _, _) =
        if rover {
            (
                Box::new(bo_benchmarks::Rover60::new()),
                EboConfig::rover60(),
                prof.e7_init,
                prof.e7_iterations,
                prof.e7_batch,
                prof.e7_repeats,
            )
        } else {
            (
                Box::new(bo_benchmarks::push14()),
                EboConfig::push14(),
                prof.e6_init,
                prof.e6_iterations,
                prof.e6_batch,
                prof.e6_repeats,
            )
        };
    cfg.batch_size = batch;
    if ebo_only != Some(true) {
        cfg.leaf_overlap = 0.0;
    }
    let repeats = match ebo_only {
        Some(_) => 1,
        None => args.repeats.unwrap_or(repeats),
    };
    let cfg = reduce(cfg, prof);
    let mut methods = vec![
        Method::Run {
            label: "EBO".into(),
            make: ebo_factory(cfg.clone()),
        },
        Method::Run {
            label: "CEM".into(),
            make: cem_factory(),
        },
    ];
    methods.extend(super::svi_methods(
        prof,
        cfg.noise_sd,
        match cfg.f_star {
            ebo_ensemble::FStar::Known(v) => v,
            _ => 0.0,
        },
        500,
    ));
    if prof.turbo {
        methods.push(Method::Run {
            label: "TuRBO-1".into(),
            make: turbo_factory(),
        });
    }
    let methods = match ebo_only {
        // The EBO arm alone (the first): the others are listed as not run, with why.
        Some(_) => methods
            .into_iter()
            .enumerate()
            .map(|(i, m)| match m {
                Method::Run { label, .. } if i > 0 => Method::NotRun {
                    label,
                    reason: "`e6ebo` runs the EBO arm alone, once".into(),
                },
                other => other,
            })
            .collect(),
        None => select_methods(methods, args.method_filter().as_deref(), exp)?,
    };
    let arms = Arms::of(&methods);
    let name = if rover { "rover 60-D" } else { "push 14-D" };
    let suite = run_suite(
        args,
        SuiteSpec {
            exp,
            problems: vec![(name.into(), obj)],
            methods,
            repeats,
            n_init,
            iterations: iters,
            batch,
            noise_free: true,
            progress_lines: ebo_only.is_some(),
            checkpoint: ebo_only.is_some() || args.profile == crate::reproduce::Profile::Full,
        },
        &dir,
    )?;
    let best = |t: &BatchTrace| t.best.clone();
    let fig = if rover { "fig8-16.png" } else { "fig8-14.png" };
    let table = suite.write_outputs(&dir, fig, "best reward", &best, &arms.not_run)?;
    let fin = |l: &str| {
        suite
            .method(l)
            .map(|m| suite.finals(0, m, &best))
            .filter(|v| !v.is_empty())
    };
    let overall_best =
        |l: &str| fin(l).map(|v| v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    let spread = |l: &str| {
        fin(l).map(|v| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            hi - lo
        })
    };
    let med = |l: &str| fin(l).map(|v| median(&v));
    let mut claims = Vec::new();
    let (e, c) = (med("EBO"), med("CEM"));
    let svi: Vec<f64> = ["BO-SVI", "BO-Add-SVI"]
        .iter()
        .filter_map(|l| med(l))
        .collect();
    let fmt = |v: Option<f64>| {
        v.map(|x| format!("{x:.3}"))
            .unwrap_or_else(|| "not run".into())
    };
    let all = (1, repeats);
    if rover {
        claims.push(arms.gate(
            &["EBO", "CEM", "BO-SVI", "BO-Add-SVI"],
            all,
            Claim {
                claim: "E7: CEM best; EBO clearly above BO-SVI and BO-Add-SVI — qualitative".into(),
                reference: "Fig. 8-16; all rewards < 5".into(),
                ours: format!(
                    "median final: EBO {}, CEM {}, BO-SVI {}, BO-Add-SVI {}",
                    fmt(e),
                    fmt(c),
                    fmt(med("BO-SVI")),
                    fmt(med("BO-Add-SVI"))
                ),
                rule: "CEM ≥ EBO > both SVI arms".into(),
                pass: match (e, c) {
                    (Some(e), Some(c)) => c >= e && svi.len() == 2 && svi.iter().all(|&s| e > s),
                    _ => false,
                },
            },
        ));
        let all_below = ["EBO", "CEM", "BO-SVI", "BO-Add-SVI", "TuRBO-1"]
            .iter()
            .filter_map(|l| overall_best(l))
            .all(|b| b < 5.0);
        claims.push(arms.gate(
            &["EBO", "CEM"],
            all,
            Claim {
                claim: "E7: all rewards < 5".into(),
                reference: "Fig. 8-16".into(),
                ours: format!(
                    "best EBO {}, best CEM {}",
                    fmt(overall_best("EBO")),
                    fmt(overall_best("CEM"))
                ),
                rule: "every best < 5 (the reward's upper bound)".into(),
                pass: all_below,
            },
        ));
    } else {
        claims.push(arms.gate(
            &["EBO", "CEM"],
            all,
            Claim {
                claim: "E6: final median EBO and CEM within 1.0".into(),
                reference: "Fig. 8-14: CEM ≈ EBO".into(),
                ours: format!("EBO {}, CEM {}", fmt(e), fmt(c)),
                rule: "abs(EBO − CEM) ≤ 1.0".into(),
                pass: matches!((e, c), (Some(e), Some(c)) if (e - c).abs() <= 1.0),
            },
        ));
        claims.push(arms.gate(
            &["EBO", "CEM", "BO-SVI", "BO-Add-SVI"],
            all,
            Claim {
                claim: "E6: EBO and CEM both ≥ 1.0 above both SVI arms".into(),
                reference: "Fig. 8-14: CEM ≈ EBO ≫ BO-SVI, BO-Add-SVI".into(),
                ours: format!(
                    "BO-SVI {}, BO-Add-SVI {}",
                    fmt(med("BO-SVI")),
                    fmt(med("BO-Add-SVI"))
                ),
                rule: "min(EBO, CEM) ≥ max(SVI) + 1.0".into(),
                pass: match (e, c) {
                    (Some(e), Some(c)) => {
                        svi.len() == 2 && svi.iter().all(|&s| e.min(c) >= s + 1.0)
                    }
                    _ => false,
                },
            },
        ));
        claims.push(arms.gate(
            &["EBO"],
            all,
            Claim {
                claim: "E6 (soft): best EBO reward ≥ 8.5".into(),
                reference: "thesis best single reward EBO 9.50, CEM 10.19 (Box2D)".into(),
                ours: format!(
                    "best EBO {}, best CEM {}",
                    fmt(overall_best("EBO")),
                    fmt(overall_best("CEM"))
                ),
                rule: "best EBO ≥ 8.5".into(),
                pass: overall_best("EBO").is_some_and(|b| b >= 8.5),
            },
        ));
        // Issue #5's cost target, checked only when the run is the full protocol.
        if n_init == 10_000 && iters == 200 && batch == 100 {
            let ebo_runs: Vec<&BatchTrace> = suite
                .method("EBO")
                .map(|m| suite.ok(0, m))
                .unwrap_or_default();
            claims.push(arms.gate(
                &["EBO"],
                all,
                protocol_time_claim(&ebo_runs, &super::uptime()),
            ));
        }
        claims.push(arms.gate(
            &["EBO", "CEM"],
            (2, repeats),
            Claim {
                claim: "E6: EBO has smaller spread across runs than CEM".into(),
                reference: "thesis text".into(),
                ours: format!(
                    "range of final best over {repeats} repeat(s): EBO {}, CEM {}",
                    fmt(spread("EBO")),
                    fmt(spread("CEM"))
                ),
                rule: "EBO range < CEM range (needs ≥ 2 repeats)".into(),
                pass: repeats >= 2
                    && matches!((spread("EBO"), spread("CEM")), (Some(a), Some(b)) if a < b),
            },
        ));
    }
    let body = format!(
        "{name}: {n_init} shared uniform initial points, B = {batch}, {iters} iterations, \
         {repeats} repeat(s) (thesis: 10⁴ initial points, {} ). Algorithm time excludes \
         evaluations. Leaf overlap ε = {} ({}). {}\n{table}\n",
        if rover {
            "B = 500, 5 repeats, T unstated"
        } else {
            "B = 100, 200 iterations, 10 repeats"
        },
        cfg.leaf_overlap,
        if ebo_only == Some(true) {
            "the §3.10 table's value; the thesis ran ε = 0"
        } else {
            "what the thesis ran: \"We used ε = 0 in our experiments\"; the §3.10 table's \
             0.05 / 0.01 is `--exp e6ebo-table-eps`"
        },
        config_note(&cfg)
    );
    let title = format!(
        "Chapter 8 — {}: {name} with EBO ({})",
        exp.to_uppercase(),
        if rover { "Fig. 8-16" } else { "Fig. 8-14" }
    );
    // A claim whose arms did not all run (`--methods`, `e6ebo`) or that needs more repeats
    // is NOT RUN, not FAIL, and stays out of claims.json and the outcome.
    finish(
        &dir,
        &title,
        args,
        &body,
        claims,
        t0.elapsed().as_secs_f64(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(wall_s: f64, cpu_s: f64) -> BatchTrace {
        BatchTrace {
            algo_s: vec![wall_s / 2.0, wall_s],
            algo_cpu_s: vec![cpu_s / 2.0, cpu_s],
            ..Default::default()
        }
    }

    /// The cost claim passes on the slowest repeat's CPU time under 90 min, whatever the wall
    /// time on a loaded machine, fails above it, and names both numbers.
    #[test]
    fn protocol_time_claim_uses_the_slowest_repeat_cpu_time() {
        let (fast, loaded, slow) = (
            trace(3000.0, 2900.0),
            trace(7000.0, 5000.0),
            trace(5000.0, 5500.0),
        );
        let c = protocol_time_claim(&[&fast, &loaded], "load 1");
        assert!(c.pass, "{}", c.ours);
        assert!(
            c.ours.contains("83.3 min CPU") && c.ours.contains("116.7 min wall"),
            "{}",
            c.ours
        );
        let c = protocol_time_claim(&[&fast, &slow], "load 1");
        assert!(!c.pass, "{}", c.ours);
        assert!(c.ours.contains("91.7 min CPU"), "{}", c.ours);
        assert!(!protocol_time_claim(&[], "-").pass);
    }
}
