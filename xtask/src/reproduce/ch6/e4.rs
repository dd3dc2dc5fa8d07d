//! E4 — Fig. 6-4c,d, Table 6.3 (Push columns): robot pushing 3-D and 4-D (bo-benchmarks'
//! kitchen-sim adapters), one random goal per repeat, H-slice (every 10, |E| = 10), 1 (3-D) or
//! 50 (4-D) shared random initial points, noisy execution, EST with the known `f* = 5`.
//! Regret is the final goal distance `5 − f(x̃_T)`.

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::runner::{
    self, gate_all, no_worse_claim, thesis_text, ClaimRow, Experiment, Problem, ReportText,
};
use bo_acquisition::prelude::*;
use bo_benchmarks::{push3_random_goal, push4_random_goal};
use gp_core::SeArd;
use std::sync::Arc;

/// Table 6.3, inference regret (Push 3-D, Push 4-D).
const THESIS: &[(&str, [(f64, f64); 2])] = &[
    ("UCB", [(1.10, 0.66), (0.56, 0.44)]),
    ("PI", [(2.03, 1.77), (0.16, 0.20)]),
    ("EI", [(1.89, 1.87), (0.30, 0.33)]),
    ("EST", [(0.70, 0.90), (0.24, 0.17)]),
    ("ES", [(0.62, 0.59), (0.25, 0.20)]),
    ("PES", [(0.81, 1.27), (0.38, 0.38)]),
    ("MES-R", [(0.61, 1.23), (0.16, 0.10)]),
    ("MES-G", [(0.61, 1.26), (0.24, 0.25)]),
];

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    // (repeats = goals, iterations, candidates, recommendation period, 4-D initial points)
    let (repeats, iterations, candidates, rec_every, n_init4) = match args.profile {
        Profile::Smoke => (1, 3, 200, 1, 5),
        Profile::Quick => (3, 30, 1_000, 5, 20),
        Profile::Full => (20, 150, 10_000, 1, 50),
    };
    let (repeats, repeats_note) = repeats_override(args, repeats);
    let budget = Budget::new(iterations, candidates, rec_every);
    let goals = |tag: &str, make: &dyn Fn(u64) -> Arc<dyn Objective>| -> Vec<Arc<dyn Objective>> {
        (0..repeats)
            .map(|r| make(sub_seed(args.seed, tag, r as u64)))
            .collect()
    };
    let problems = vec![
        Problem {
            name: "Push 3-D".into(),
            objectives: goals("ch6/e4/goal3", &|s| Arc::new(push3_random_goal(s))),
            n_init: 1,
            noise_free: false,
        },
        Problem {
            name: "Push 4-D".into(),
            objectives: goals("ch6/e4/goal4", &|s| Arc::new(push4_random_goal(s))),
            n_init: n_init4,
            noise_free: false,
        },
    ];
    let config = |p: usize, _r: usize, m: &Method| {
        bo_config(
            *m,
            SeArd::isotropic(1.0, 0.3, 3 + p).expect("valid kernel"),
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
            exp: "e4",
            problems,
            methods: table_methods(EstTarget::Known(5.0)),
            repeats,
            budget,
            config: &config,
        },
    )?;
    let th = |l: &str, p: usize| thesis_text(THESIS, l, p);
    let table = run.suite.regret_table(true, Some(&th));
    let mut claims = vec![
        no_worse_claim(
            &run,
            0,
            "MES-G",
            &["UCB", "PI", "EI"],
            true,
            "E4: MES-G's R_T ≤ UCB, PI and EI on Push 3-D",
            "Table 6.3 (0.61 vs 1.10, 2.03, 1.89)",
        ),
        no_worse_claim(
            &run,
            1,
            "PI",
            &["UCB"],
            true,
            "E4: PI's R_T ≤ UCB's on Push 4-D",
            "Table 6.3 (0.16 vs 0.56)",
        ),
    ];
    let all = ["UCB", "PI", "EI", "EST", "ES", "PES", "MES-R", "MES-G"];
    let ran: Vec<&str> = all
        .iter()
        .copied()
        .filter(|l| run.final_mean(0, l, true).is_finite())
        .collect();
    let best = |p: usize| {
        ran.iter()
            .copied()
            .min_by(|a, b| {
                run.final_mean(p, a, true)
                    .total_cmp(&run.final_mean(p, b, true))
            })
            .unwrap_or("?")
    };
    claims.push(Claim {
        claim: "E4: MES is best on Push 3-D".into(),
        reference: "Table 6.3 (MES-R, MES-G 0.61, lowest)".into(),
        ours: format!("lowest mean R_T: {}", best(0)),
        rule: "the lowest mean R_T of the methods that ran is MES-G's or MES-R's".into(),
        pass: best(0).starts_with("MES"),
    });
    claims.push(Claim {
        claim: "E4: PI ends lowest on Push 4-D".into(),
        reference: "Table 6.3 (PI 0.16, tied with MES-R)".into(),
        ours: format!("lowest mean R_T: {}", best(1)),
        rule: "PI has the lowest mean R_T of the methods that ran (ties count)".into(),
        pass: ran
            .iter()
            .all(|l| run.final_mean(1, "PI", true) <= run.final_mean(1, l, true)),
    });
    let half = iterations.div_ceil(2);
    let at_half = |l: &str| {
        run.suite
            .method(l)
            .and_then(|m| run.suite.stats(1, m))
            .and_then(|s| s.big_r_curve.0.get(half - 1).copied())
            .unwrap_or(f64::NAN)
    };
    let mes_half = at_half("MES-G").min(at_half("MES-R"));
    claims.push(Claim {
        claim: "E4: on Push 4-D MES reaches low regret faster (than PI)".into(),
        reference: "thesis Fig. 6-4d (no numbers)".into(),
        ours: format!(
            "R_t at t = {half}: best MES {mes_half:.3}, PI {:.3}",
            at_half("PI")
        ),
        rule: "min(MES-G, MES-R) mean R_t ≤ PI's at t = T/2 [A]".into(),
        pass: mes_half <= at_half("PI"),
    });
    let claims = gate_all(
        &run.suite,
        claims,
        &[
            &["MES-G", "UCB", "PI", "EI"],
            &["PI", "UCB"],
            &all,
            &all,
            &["MES-G", "MES-R", "PI"],
        ],
    );
    let setting = format!(
        "kitchen-sim pushing worlds (rapier2d) through bo-benchmarks' adapters; one random goal \
         per repeat ({repeats} goals{repeats_note}), noisy execution (the task's velocity noise), f* = 5. \
         H-slice (every 10, |E| = 10), initial design 1 (3-D) / {n_init4} (4-D) shared random \
         points, T = {iterations} iterations, {candidates} random candidates, PES with {PES_K} \
         x*; the recommendation is scored (noise-free) every {rec_every} iterations. Regret = \
         final goal distance of the recommendation. Physics differ from the thesis' Box2D, so \
         only the orderings are targets.",
    );
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E4: robot pushing 3-D / 4-D (Fig. 6-4c,d, Table 6.3)",
            setting,
            table_title: "Table 6.3 (Push columns): inference regret R_T",
            table,
            extra: String::new(),
            figure: ("fig6-4cd.png", 2),
            simple_only: false,
        },
        &claims,
    )?;
    Ok(claims)
}
