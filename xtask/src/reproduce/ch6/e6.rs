//! E6 — Fig. 6-6: the 14-D two-robot pushing task (bo-benchmarks `push14`, `f* = 11.0727`) with
//! the decomposition learnt by S-random (§5.3: the best of `10⁴` random (structure,
//! hyperparameter) pairs by marginal likelihood on 500 uniform random points, then fixed), and
//! Add-GP-UCB, Add-MES-G and Add-MES-R (`K = 1` per group, as E5). One random initial point per
//! repeat, noisy execution, best-sample simple regret against `f*`.
//!
//! The 25-D walker is not run: see [`WALKER_NOT_RUN`].

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::e5::{additive_config, METHODS};
use super::runner::{self, gate_all, ClaimRow, Experiment, Problem, ReportText};
use bo_acquisition::prelude::*;
use gp_core::{learn_structure_random, StructureBounds, StructureHypers};
use std::sync::Arc;

/// Why the walker column is empty.
pub const WALKER_NOT_RUN: &str = "The 25-D planar biped walker is not run: the spec (§7) names \
     the model (three-link walker of Westervelt et al. 2007 with a feedback-linearising \
     controller, RK45 with event detection) but not its dynamics — masses, link lengths, \
     inertias, the controller's virtual constraints and the impact map — and marks porting the \
     dynamics as a separate, optional task; implementing it from the spec alone would be \
     guesswork, so no number is reported for it.";

/// The S-random structure of one repeat: labels and hyperparameters, and its log-likelihood.
struct Learnt {
    z: Vec<usize>,
    hypers: StructureHypers,
    log_lik: f64,
}

/// S-random (§5.3) on `n_points` uniform random noise-free evaluations of `obj` (unit cube).
fn s_random(
    obj: &dyn Objective,
    n_points: usize,
    n_candidates: usize,
    seed: u64,
) -> anyhow::Result<Learnt> {
    let (x, y) = unit_design(obj, n_points, seed)?;
    let r = learn_structure_random(
        x.as_ref(),
        &y,
        n_candidates,
        &StructureBounds::default(),
        seed,
    )?;
    Ok(Learnt {
        z: r.z,
        hypers: r.hypers,
        log_lik: r.loglik,
    })
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    use rayon::prelude::*;
    // (repeats, iterations, candidates, S-random points, S-random candidates)
    let (repeats, iterations, candidates, n_points, n_structs) = match args.profile {
        Profile::Smoke => (1, 3, 200, 40, 20),
        Profile::Quick => (2, 40, 500, 200, 1_000),
        Profile::Full => (10, 500, 10_000, 500, 10_000),
    };
    let budget = Budget::new(iterations, candidates, iterations);
    let f: Arc<dyn Objective> = Arc::new(bo_benchmarks::push14());
    let learnt: Vec<Learnt> = (0..repeats)
        .into_par_iter()
        .map(|r| {
            s_random(
                f.as_ref(),
                n_points,
                n_structs,
                sub_seed(args.seed, "ch6/e6/structure", r as u64),
            )
        })
        .collect::<anyhow::Result<_>>()?;
    let config = |_p: usize, r: usize, m: &Method| {
        additive_config(*m, learnt[r].z.clone(), learnt[r].hypers.clone(), &budget)
    };
    let run = runner::run(
        args,
        Experiment {
            exp: "e6",
            problems: vec![Problem::same("Push 14-D", f.clone(), repeats, 1, false)],
            methods: METHODS.iter().map(|(l, m)| run_spec(l, *m)).collect(),
            repeats,
            budget,
            config: &config,
        },
    )?;
    let stats = |l: &str| {
        run.suite
            .method(l)
            .and_then(|m| run.suite.stats(0, m))
            .filter(|s| s.n > 0)
            .map(|s| s.r_final)
            .unwrap_or((f64::NAN, f64::NAN))
    };
    let (ucb, ucb_sd) = stats("Add-GP-UCB");
    let (g, r) = (stats("Add-MES-G").0, stats("Add-MES-R").0);
    let claims = vec![Claim {
        claim:
            "E6: Add-MES is competitive with Add-GP-UCB on 14-D pushing (final r_T within one SD)"
                .into(),
        reference: "thesis Fig. 6-6 (qualitative; walker not run)".into(),
        ours: format!(
            "r_T: Add-GP-UCB {ucb:.3} (SD {ucb_sd:.3}), Add-MES-G {g:.3}, Add-MES-R {r:.3}"
        ),
        rule: "mean r_T of Add-MES-G and of Add-MES-R ≤ Add-GP-UCB mean + 1 SD of Add-GP-UCB [A]"
            .into(),
        pass: g <= ucb + ucb_sd && r <= ucb + ucb_sd,
    }];
    let labels = METHODS.map(|(l, _)| l);
    let claims = gate_all(&run.suite, claims, &[&labels]);
    let structures: String = learnt
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let mut groups: Vec<Vec<usize>> = Vec::new();
            for label in 0..l.hypers.n_labels() {
                let g: Vec<usize> = (0..l.z.len()).filter(|&j| l.z[j] == label).collect();
                if !g.is_empty() {
                    groups.push(g);
                }
            }
            format!(
                "* repeat {i}: {} groups {:?}, log-likelihood {:.2}\n",
                groups.len(),
                groups,
                l.log_lik
            )
        })
        .collect();
    let setting = format!(
        "push-14D (two robots, two objects; kitchen-sim through bo-benchmarks), f* = 11.0727, \
         noisy execution (velocity noise N(0, 0.01²)), regret of the best noise-free value. \
         S-random per repeat: the best of {n_structs} random (structure, hyperparameter) \
         candidates by marginal likelihood on {n_points} uniform random evaluations (not part \
         of the BO data), then fixed. {repeats} repeats, 1 shared random initial point, T = \
         {iterations} iterations, {candidates} random candidates per group, K = 1 per group, \
         `BoOptimizer` with the learnt `AdditiveModel`.\n\n**Walker (25-D): not run.** \
         {WALKER_NOT_RUN}"
    );
    let table = run.suite.regret_table(false, None);
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E6: 14-D pushing with learnt additive structure (Fig. 6-6)",
            setting,
            table_title: "Final simple regret r_T",
            table,
            extra: format!("Learnt structures:\n\n{structures}"),
            figure: ("fig6-6.png", 2),
            simple_only: true,
        },
        &claims,
    )?;
    Ok(claims)
}
