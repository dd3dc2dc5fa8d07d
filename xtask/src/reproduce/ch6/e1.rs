//! E1 — Fig. 6-2, Table 6.1: synthetic 3-D GP draws (s² = 5, ℓ = 0.0625, noise 0.01²),
//! H-fixed with the true hyperparameters, one random initial point; UCB, PI, EI, EST (m̂) and
//! MES-G / MES-R with K ∈ {1, 10, 100}; regrets, K-sensitivity and per-selection times.

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::runner::{self, needs, ClaimRow, Experiment, Problem, ReportText};
use bo_acquisition::prelude::*;
use bo_benchmarks::synthetic::{GpDrawConfig, GpPriorDraw, MaxSearch};
use std::sync::Arc;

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

/// The rows of Table 6.1, in its order.
pub(super) fn methods() -> Vec<MethodSpec> {
    let mut m = vec![
        run_spec("UCB", Method::Ucb),
        run_spec("PI", Method::Pi),
        run_spec("EI", Method::Ei),
        run_spec("EST", Method::Est(EstTarget::Estimate)),
        entropy_spec("ES", Method::Es),
    ];
    for k in [100, 10, 1] {
        m.push(entropy_spec(&format!("PES {k}"), Method::Pes { k }));
    }
    for k in [100, 10, 1] {
        m.push(run_spec(&format!("MES-R {k}"), Method::MesRff { k }));
    }
    for k in [100, 10, 1] {
        m.push(run_spec(&format!("MES-G {k}"), Method::MesGumbel { k }));
    }
    m
}

/// The E1 budget of a profile.
pub struct Settings {
    /// GP draws (repeats).
    pub repeats: usize,
    /// BO budget.
    pub budget: Budget,
    /// Random features of each draw.
    pub n_features: usize,
    /// Grid points per dimension of the draw's exact-maximum search.
    pub grid: usize,
}

impl Settings {
    /// Smoke, quick and full (§8: 100 draws, T = 200, 10 000 candidates).
    pub fn of(profile: Profile) -> Self {
        let (repeats, iterations, candidates, n_features, grid) = match profile {
            Profile::Smoke => (2, 6, 300, 1_000, 25),
            Profile::Quick => (5, 30, 1_000, 10_000, 65),
            Profile::Full => (100, 200, 10_000, 10_000, 65),
        };
        Self {
            repeats,
            budget: Budget::new(iterations, candidates, 1),
            n_features,
            grid,
        }
    }
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    let mut s = Settings::of(args.profile);
    if let Some(r) = args.repeats {
        s.repeats = r;
    }
    run_with(args, s)
}

pub fn run_with(args: &ReproduceArgs, s: Settings) -> anyhow::Result<Vec<ClaimRow>> {
    let Settings {
        repeats,
        budget,
        n_features,
        grid,
    } = s;
    // The job folder's lock first: a second process fails before building the draws.
    let session = runner::open(args, "e1")?;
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
    let methods = methods();
    let config = |_p: usize, _r: usize, m: &Method| {
        bo_config(*m, kernel.clone(), noise_var, HyperRegime::Fixed, &budget)
    };
    let run = runner::run_in(
        args,
        session,
        Experiment {
            exp: "e1",
            problems: vec![Problem {
                name: "GP 3-D".into(),
                objectives: draws,
                n_init: 1,
                noise_free: false,
            }],
            methods,
            repeats,
            budget,
            config: &config,
        },
    )?;
    let suite = &run.suite;

    // Table 6.1 (timing) and the final regrets.
    let (header, rows) = table_6_1(suite);
    plot_panels(
        &run.dir.join("fig6-2-k-sensitivity.png"),
        &suite.panels(Some(&[
            "MES-G 100",
            "MES-G 10",
            "MES-G 1",
            "MES-R 100",
            "MES-R 10",
            "MES-R 1",
            "PES 100",
            "PES 10",
            "PES 1",
        ])),
        2,
    )?;
    let claims = claims(suite);
    let setting = format!(
        "{repeats} GP draws (3-D, s² = 5, ℓ = 0.0625, {n_features} random features, exact maximum \
         on a {grid}³ grid + L-BFGS), observation noise N(0, 0.01²), H-fixed (true \
         hyperparameters), 1 random initial point, T = {} iterations, |X̂| = random candidates \
         of the acquisition optimiser = {}. Regret against the draw's exact maximum.\n\n\
         **Timing (§6.4).** The thesis times \"selecting the next input\" with fixed \
         hyperparameters, function evaluation excluded (its footnote 4); the [C] `gpopt.m` \
         `choose_time` brackets the acquisition's preparation and optimisation and the \
         posterior refit (`chol2invchol`), and keeps the mean optimisation for x̃ apart \
         (`extra_time`). Our *s/selection* is one `BoOptimizer::ask`: the GP posterior on the \
         data so far (Cholesky of every hyperparameter sample), the `y*`/`x*`/`m̂` sampling and \
         the acquisition optimisation, i.e. the same work for every method. The *s/tell* columns \
         are what `tell` costs after the evaluation (hyperparameter refresh when due, none in \
         E1; the recommendation x̃_t = argmax μ_t): shown, not part of the selection time. Jobs \
         run side by side, one per worker thread, each on a one-thread rayon pool of its own, \
         so a selection's nested loops never run another job's work. *CPU* is the thread CPU \
         time of the selection: its own work only, whatever else loads the machine. *Wall* \
         also holds the waits for the cores (other processes, the other workers) and so grows \
         with the machine's load. The ratio claims use CPU times where every selection of \
         both rows has one (the *CPU-timed* column counts them; jobs resumed or loaded from \
         records of older builds lack them), else wall times of both rows, as the claim says.",
        budget.iterations, budget.candidates,
    );
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E1: synthetic 3-D GP functions (Fig. 6-2, Table 6.1)",
            setting,
            table_title: "Table 6.1 (seconds per selection) and final regrets",
            table: (header, rows),
            extra: "Also `fig6-2-k-sensitivity.png` (MES and PES with K = 1, 10, 100).\n".into(),
            figure: ("fig6-2.png", 2),
            simple_only: false,
        },
        &claims,
    )?;
    Ok(claims)
}

fn claims(suite: &Suite) -> Vec<ClaimRow> {
    let mut out = Vec::new();
    let all: Vec<String> = methods().iter().map(|m| m.label().to_string()).collect();
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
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
        let rows = [100, 10, 1].map(|k| format!("{fam} {k}"));
        let rows = rows.iter().map(String::as_str).collect::<Vec<_>>();
        out.push(needs(
            suite,
            &rows,
            Claim {
                claim: format!("E1: {fam} with K = 1 or 10 stays near its K = 100 curve"),
                reference: "thesis Fig. 6-2 (qualitative)".into(),
                ours: format!("r_T: K=100 {r100:.4} (SD {s100:.4}), K=10 {r10:.4}, K=1 {r1:.4}"),
                rule: "|r_T(K) − r_T(100)| ≤ 1 SD of K = 100, K ∈ {1, 10} [A]".into(),
                pass: ok,
            },
        ));
    }
    let (g, r) = (f("MES-G 100", false), f("MES-R 100", false));
    out.push(needs(
        suite,
        &["MES-G 100", "MES-R 100"],
        Claim {
            claim: "E1: MES-G is slightly better than MES-R (simple regret)".into(),
            reference: "thesis Fig. 6-2".into(),
            ours: format!("r_T MES-G 100 {g:.4}, MES-R 100 {r:.4}"),
            rule: "mean r_T(MES-G 100) ≤ mean r_T(MES-R 100)".into(),
            pass: g <= r,
        },
    ));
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
    // The non-MES rows that ran (NaN, i.e. not run, drops out of the minimum).
    let rest_of = |labels: &[&str], inf: bool| {
        let ran: Vec<&str> = labels
            .iter()
            .copied()
            .filter(|l| f(l, inf).is_finite())
            .collect();
        let best = ran.iter().map(|l| f(l, inf)).fold(f64::INFINITY, f64::min);
        (best, ran.join("/"))
    };
    let (others, who) = rest_of(
        &["UCB", "PI", "EI", "EST", "ES", "PES 100", "PES 10", "PES 1"],
        false,
    );
    out.push(needs(
        suite,
        &all,
        Claim {
            claim: "E1: MES has the best simple regret".into(),
            reference: "thesis Fig. 6-2".into(),
            ours: format!("best MES r_T {mes_best:.4}, best of {who} {others:.4}"),
            rule: "min over MES variants ≤ min over every other row".into(),
            pass: mes_best <= others,
        },
    ));
    let (mg, est) = (f("MES-G 100", true), f("EST", true));
    let (rest, who) = rest_of(
        &["UCB", "PI", "EI", "ES", "PES 100", "PES 10", "PES 1"],
        true,
    );
    let inference_rows = [
        "MES-G 100",
        "EST",
        "UCB",
        "PI",
        "EI",
        "ES",
        "PES 100",
        "PES 10",
        "PES 1",
    ];
    out.push(needs(
        suite,
        &inference_rows,
        Claim {
            claim: "E1: for inference regret MES ≈ EST, both better than all other methods".into(),
            reference: "thesis Fig. 6-2".into(),
            ours: format!("R_T MES-G 100 {mg:.4}, EST {est:.4}, best of {who} {rest:.4}"),
            rule: "max(R_T MES-G 100, R_T EST) < min(R_T of every other row)".into(),
            pass: mg.max(est) < rest,
        },
    ));
    let (p100, p10, p1) = (f("PES 100", false), f("PES 10", false), f("PES 1", false));
    out.push(needs(
        suite,
        &["PES 100", "PES 10", "PES 1"],
        Claim {
            claim: "E1: PES gets worse as K goes 100 → 10 → 1".into(),
            reference: "thesis Fig. 6-2".into(),
            ours: format!("r_T: PES 100 {p100:.4}, PES 10 {p10:.4}, PES 1 {p1:.4}"),
            rule: "mean r_T(PES 100) < r_T(PES 10) < r_T(PES 1) [A]".into(),
            pass: p100 < p10 && p10 < p1,
        },
    ));
    let ratio = |a: &str, b: &str| selection_ratio(suite, a, b).value;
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
        (
            "Table 6.1: PES(100)/PES(1)",
            "PES 100",
            "PES 1",
            "≥ 30",
            ratio("PES 100", "PES 1") >= 30.0,
        ),
        (
            "Table 6.1: ES ≫ MES-G (ES/MES-G(100))",
            "ES",
            "MES-G 100",
            "≥ 10 [A: \"≫\" read as an order of magnitude]",
            ratio("ES", "MES-G 100") >= 10.0,
        ),
    ] {
        let th = |l: &str| {
            THESIS_TIME
                .iter()
                .find(|x| x.0 == l)
                .map(|x| x.1)
                .unwrap_or(f64::NAN)
        };
        out.push(needs(
            suite,
            &[a, b],
            Claim {
                claim: claim.into(),
                reference: format!("thesis {:.2}", th(a) / th(b)),
                ours: selection_ratio(suite, a, b).text(),
                rule: rule.into(),
                pass,
            },
        ));
    }
    out
}

/// The clock of a Table 6.1 time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Clock {
    /// Thread CPU seconds (every selection of both rows has one).
    Cpu,
    /// Wall seconds (the fallback).
    Wall,
}

/// A ratio of mean seconds per selection of two rows (§6.4, Table 6.1) with the clock used.
#[derive(Debug, Clone)]
struct SelectionRatio {
    /// `a / b`.
    value: f64,
    /// Mean seconds per selection of `a` and `b` on [`SelectionRatio::clock`].
    seconds: (f64, f64),
    clock: Clock,
    /// Why wall time, naming the rows whose CPU times are incomplete (empty for CPU).
    why_wall: String,
}

impl SelectionRatio {
    /// The claim's *ours* cell: `CPU 2.04 (0.0040 s / 0.0020 s)`, or the wall ratio with the
    /// reason for the fallback.
    fn text(&self) -> String {
        let (a, b) = self.seconds;
        let clock = match self.clock {
            Clock::Cpu => "CPU",
            Clock::Wall => "wall",
        };
        let mut t = format!("{clock} {:.2} ({a:.4} s / {b:.4} s)", self.value);
        if self.clock == Clock::Wall {
            t.push_str(&format!(
                "; wall time, not CPU: {} (CPU-timed selections / all)",
                self.why_wall
            ));
        }
        t
    }
}

/// The ratio of the mean per-selection times of rows `a` and `b`: thread CPU times when every
/// selection of both rows has one ([`CellStats::cpu_complete`]), else the wall times of both
/// (never one clock over the other). NaN when a row did not run.
fn selection_ratio(suite: &Suite, a: &str, b: &str) -> SelectionRatio {
    let stats = |l: &str| {
        suite
            .method(l)
            .and_then(|m| suite.stats(0, m))
            .filter(|s| s.n > 0)
    };
    let (sa, sb) = (stats(a), stats(b));
    let complete = |s: &Option<CellStats>| s.as_ref().is_some_and(CellStats::cpu_complete);
    let clock = if complete(&sa) && complete(&sb) {
        Clock::Cpu
    } else {
        Clock::Wall
    };
    let mean = |s: &Option<CellStats>| {
        s.as_ref().map_or(f64::NAN, |s| match clock {
            Clock::Cpu => s.select_cpu.0,
            Clock::Wall => s.select.0,
        })
    };
    let why_wall = [(a, &sa), (b, &sb)]
        .iter()
        .filter(|(_, s)| !complete(s))
        .map(|(l, s)| match s {
            Some(s) => format!("{l} {}/{}", s.n_select_cpu, s.n_select),
            None => format!("{l} did not run"),
        })
        .collect::<Vec<_>>()
        .join(", ");
    let seconds = (mean(&sa), mean(&sb));
    SelectionRatio {
        value: seconds.0 / seconds.1,
        seconds,
        clock,
        why_wall,
    }
}

/// Table 6.1 (seconds per selection: thread CPU, wall, the thesis's, and how many selections
/// carry a CPU time; seconds per tell, CPU and wall) beside the final regrets, one row per
/// method of `suite` ("not run" / "failed" where it has no run).
fn table_6_1(suite: &Suite) -> (Vec<String>, Vec<Vec<String>>) {
    let header: Vec<String> = [
        "method",
        "ours CPU s/selection",
        "ours wall s/selection",
        "thesis s/selection",
        "CPU-timed selections",
        "ours CPU s/tell (not timed)",
        "ours wall s/tell (not timed)",
        "ours r_T",
        "ours R_T",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let time = |(m, sd): (f64, f64)| {
        if m.is_finite() {
            format!("{m:.4}±{sd:.4}")
        } else {
            "–".to_string()
        }
    };
    let mut rows = Vec::new();
    for (m, ms) in suite.methods.iter().enumerate() {
        let thesis = THESIS_TIME
            .iter()
            .find(|(l, _, _)| *l == ms.label())
            .map(|(_, a, b)| format!("{a:.2}±{b:.2}"))
            .unwrap_or_else(|| "–".into());
        let cells: [String; 7] = match suite.stats(0, m) {
            None => std::array::from_fn(|_| "not run".to_string()),
            Some(s) if s.n == 0 => std::array::from_fn(|_| "failed".to_string()),
            Some(s) => {
                let mut cpu = time(s.select_cpu);
                if !s.cpu_complete() && s.n_select_cpu > 0 {
                    cpu.push_str(" (partial)");
                }
                [
                    cpu,
                    time(s.select),
                    format!("{}/{}", s.n_select_cpu, s.n_select),
                    time(s.update_cpu),
                    time(s.update),
                    pm(s.r_final.0, s.r_final.1),
                    pm(s.big_r_final.0, s.big_r_final.1),
                ]
            }
        };
        let [cpu, wall, n_cpu, upd_cpu, upd, r, big_r] = cells;
        rows.push(vec![
            ms.label().into(),
            cpu,
            wall,
            thesis,
            n_cpu,
            upd_cpu,
            upd,
            r,
            big_r,
        ]);
    }
    (header, rows)
}

#[cfg(test)]
mod tests {
    use super::super::jobs::JobCounts;
    use super::*;

    /// A 3-iteration trace with every selection taking `wall` s and the CPU times `cpu`.
    fn trace(wall: f64, cpu: [Option<f64>; 3]) -> Trace {
        Trace {
            best_init: 0.0,
            f_x: vec![0.0; 3],
            f_rec: vec![Some(0.0); 3],
            select_s: vec![wall; 3],
            update_s: vec![0.5 * wall; 3],
            select_cpu_s: cpu.to_vec(),
            update_cpu_s: cpu.iter().map(|c| c.map(|c| 0.5 * c)).collect(),
            eval_cpu_s: vec![None; 3],
        }
    }

    /// E1 with EI, MES-G 100 and MES-G 1 run (two repeats each, given traces), the other
    /// rows left out.
    fn suite(rows: &[(&str, [Trace; 2])]) -> Suite {
        let keep: Vec<String> = rows.iter().map(|r| r.0.to_string()).collect();
        let methods = runner::apply_filter(methods(), Some(&keep));
        let traces = methods
            .iter()
            .map(|m| match rows.iter().find(|r| r.0 == m.label()) {
                Some((_, t)) => t.iter().map(|t| Some(Ok(t.clone()))).collect(),
                None => vec![None, None],
            })
            .collect();
        Suite {
            problems: vec!["GP 3-D".into()],
            methods,
            traces: vec![traces],
            f_star: vec![vec![1.0, 1.0]],
            jobs: JobCounts::default(),
            builds: Vec::new(),
        }
    }

    /// The *ours* cell and verdict of the claim named `name`.
    fn claim<'a>(rows: &'a [ClaimRow], name: &str) -> &'a Claim {
        &rows
            .iter()
            .find(|(c, _)| c.claim == name)
            .unwrap_or_else(|| panic!("no claim {name}"))
            .0
    }

    /// A row whose selections all carry CPU times enters a ratio by its CPU mean; a row with
    /// one selection lacking it (an iteration of an older build) makes the ratio fall back to
    /// the wall times of both rows, and the claim and the table say so, with the counts.
    /// The expected ratios are the hand quotients of the traces' (exact binary) times.
    #[test]
    fn ratios_use_cpu_times_only_where_every_selection_has_one() {
        let c = |v: f64| [Some(v); 3];
        let s = suite(&[
            ("EI", [trace(0.125, c(0.0625)), trace(0.125, c(0.0625))]),
            ("MES-G 100", [trace(0.5, c(0.125)), trace(0.5, c(0.125))]),
            (
                "MES-G 1",
                [
                    trace(0.25, [None, Some(0.125), Some(0.125)]),
                    trace(0.25, c(0.125)),
                ],
            ),
        ]);
        let rows = claims(&s);
        // CPU 0.125 / 0.0625 = 2 ≤ 2.5 passes; the wall ratio 0.5 / 0.125 = 4 would fail.
        let g_ei = claim(&rows, "Table 6.1: MES-G(100)/EI");
        assert!(
            g_ei.ours.starts_with("CPU 2.00 (0.1250 s / 0.0625 s)"),
            "{}",
            g_ei.ours
        );
        assert!(!g_ei.ours.contains("wall"), "{}", g_ei.ours);
        assert!(g_ei.pass);
        // MES-G 1 has 5 of 6 CPU times: wall 0.5 / 0.25 = 2 > 1.5 fails, and says why.
        let g_g = claim(&rows, "Table 6.1: MES-G(100)/MES-G(1)");
        assert!(
            g_g.ours.starts_with("wall 2.00 (0.5000 s / 0.2500 s)"),
            "{}",
            g_g.ours
        );
        assert!(
            g_g.ours.contains("wall time, not CPU: MES-G 1 5/6"),
            "{}",
            g_g.ours
        );
        assert!(!g_g.ours.contains("MES-G 100 "), "{}", g_g.ours);
        assert!(!g_g.pass);
        let (header, table) = table_6_1(&s);
        let col = |name: &str| header.iter().position(|h| h == name).expect(name);
        let row = |l: &str| table.iter().find(|r| r[0] == l).expect(l);
        let (cpu, wall, n) = (
            col("ours CPU s/selection"),
            col("ours wall s/selection"),
            col("CPU-timed selections"),
        );
        assert_eq!(row("EI")[cpu], "0.0625±0.0000");
        assert_eq!(row("EI")[wall], "0.1250±0.0000");
        assert_eq!(row("EI")[n], "6/6");
        assert_eq!(row("MES-G 1")[n], "5/6");
        assert!(
            row("MES-G 1")[cpu].ends_with("(partial)"),
            "{:?}",
            row("MES-G 1")
        );
        assert_eq!(row("UCB")[cpu], "not run");
    }

    /// Loaded records of a build before CPU times (no CPU entries at all) fall back to wall
    /// time, counted as 0 of all selections, and the CPU cell shows no number.
    #[test]
    fn rows_without_any_cpu_time_fall_back_to_wall() {
        let old = |w: f64| {
            let mut t = trace(w, [None; 3]);
            t.select_cpu_s.clear();
            t.update_cpu_s.clear();
            t
        };
        let s = suite(&[
            ("EI", [old(0.125), old(0.125)]),
            ("MES-G 100", [old(0.25), old(0.25)]),
        ]);
        let rows = claims(&s);
        let g_ei = claim(&rows, "Table 6.1: MES-G(100)/EI");
        assert!(g_ei.ours.starts_with("wall 2.00"), "{}", g_ei.ours);
        assert!(g_ei.ours.contains("MES-G 100 0/6, EI 0/6"), "{}", g_ei.ours);
        let (header, table) = table_6_1(&s);
        let cpu = header
            .iter()
            .position(|h| h == "ours CPU s/selection")
            .unwrap();
        assert_eq!(table.iter().find(|r| r[0] == "EI").unwrap()[cpu], "–");
    }
}
