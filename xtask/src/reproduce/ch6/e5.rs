//! E5 — Fig. 6-5: synthetic additive-GP draws (`d ∈ {10, 20, 30, 50, 100}`, groups of ≤ 3
//! dims, SE `s² = 5`, `ℓ = 0.1`), known structure and hyperparameters, one random initial
//! point, noise-free; Add-GP-UCB (`β = |A_m| log 2t / 5`), Add-MES-G and Add-MES-R with `K = 1`
//! per group (§5.1–5.2), each optimising every group over its own sub-box. Best-sample simple
//! regret against the exact `f* = Σ_m max f^{(m)}`.
//!
//! The runs go through `BoOptimizer` with `BoConfig::additive` (a known structure), like every
//! other experiment.

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::runner::{self, gate_all, ClaimRow, Experiment, Problem, ReportText};
use bo_acquisition::prelude::*;
use bo_acquisition::{AdditiveModel, StructureLearning};
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw, ComponentKernel};
use gp_core::{SeArd, StructureHypers};
use std::sync::Arc;

/// The rows of Fig. 6-5 and their loop methods (on an additive model).
pub(super) const METHODS: [(&str, Method); 3] = [
    ("Add-GP-UCB", Method::Ucb),
    ("Add-MES-G", Method::MesGumbel { k: 1 }),
    ("Add-MES-R", Method::MesRff { k: 1 }),
];

/// Per-group noise variance of the model (the draw's support diagonal, δ = 1e−4 per group).
const GROUP_NOISE: f64 = 1e-4;

/// Add-MES-R random features in all: min(10 000 ([C]), max(1000, 200·M)).
pub(super) fn rff_features(n_groups: usize) -> usize {
    10_000.min(200 * n_groups).max(1000)
}

/// A BoConfig on an additive model with structure `z` and hyperparameters `hypers`, fixed.
pub(super) fn additive_config(
    method: Method,
    z: Vec<usize>,
    hypers: StructureHypers,
    budget: &Budget,
) -> BoConfig {
    let d = z.len();
    let n_groups = hypers.n_labels();
    // The SE-ARD kernel is unused on the additive path; any valid one of dimension d will do.
    let mut c = bo_config(
        method,
        SeArd::isotropic(1.0, 0.3, d).expect("valid kernel"),
        GROUP_NOISE,
        HyperRegime::Fixed,
        budget,
    );
    let mut add = AdditiveModel {
        z,
        hypers,
        learning: StructureLearning::Known,
        gumbel: Default::default(),
        rff: Default::default(),
    };
    add.rff.n_features_total = rff_features(n_groups);
    add.rff.optimizer.n_random = budget.candidates;
    c.additive = Some(add);
    c
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    use rayon::prelude::*;
    let (dims, repeats, iterations, candidates, n_support): (Vec<usize>, _, _, _, _) =
        match args.profile {
            Profile::Smoke => (vec![10], 1, 4, 200, 200),
            Profile::Quick => (vec![10, 20, 30, 50, 100], 2, 40, 500, 1000),
            Profile::Full => (vec![10, 20, 30, 50, 100], 50, 500, 10_000, 1000),
        };
    let budget = Budget::new(iterations, candidates, iterations);
    let draws: Vec<Vec<Arc<AdditiveGpDraw>>> = dims
        .iter()
        .enumerate()
        .map(|(di, &d)| {
            (0..repeats)
                .into_par_iter()
                .map(|r| {
                    let mut c = AdditiveDrawConfig::ch6(d);
                    c.n_support = n_support;
                    AdditiveGpDraw::new(
                        &c,
                        sub_seed(args.seed, "ch6/e5/draw", (di * 1000 + r) as u64),
                    )
                    .map(Arc::new)
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<_, _>>()?;
    // The known structure and hyperparameters of every draw.
    let (ls, s2) = match AdditiveDrawConfig::ch6(1).kernel {
        ComponentKernel::Se {
            lengthscale,
            signal_var,
        } => (lengthscale, signal_var),
        other => anyhow::bail!("E5 expects SE components, the ch6 draw has {other:?}"),
    };
    let known: Vec<Vec<(Vec<usize>, StructureHypers)>> = draws
        .iter()
        .map(|ds| {
            ds.iter()
                .map(|f| {
                    let mut z = vec![0; f.dim()];
                    for (m, g) in f.groups().iter().enumerate() {
                        for &j in g {
                            z[j] = m;
                        }
                    }
                    let h = StructureHypers::shared(
                        f.dim(),
                        f.groups().len(),
                        1.0 / (ls * ls),
                        s2,
                        GROUP_NOISE,
                    )?;
                    Ok((z, h))
                })
                .collect::<anyhow::Result<Vec<_>>>()
        })
        .collect::<anyhow::Result<_>>()?;
    let problems: Vec<Problem> = dims
        .iter()
        .zip(&draws)
        .map(|(d, ds)| Problem {
            name: format!("d={d}"),
            objectives: ds.iter().map(|f| f.clone() as Arc<dyn Objective>).collect(),
            n_init: 1,
            noise_free: true,
        })
        .collect();
    let config = |p: usize, r: usize, m: &Method| {
        let (z, h) = known[p][r].clone();
        additive_config(*m, z, h, &budget)
    };
    let run = runner::run(
        args,
        Experiment {
            exp: "e5",
            problems,
            methods: METHODS.iter().map(|(l, m)| run_spec(l, *m)).collect(),
            repeats,
            budget,
            config: &config,
        },
    )?;
    let suite = &run.suite;
    let problems = &suite.problems;
    let table = suite.regret_table(false, None);
    let f = |p: usize, l: &str| suite.final_mean(p, l, false).unwrap_or(f64::NAN);
    let mut claims = Vec::new();
    let detail: Vec<String> = (0..dims.len())
        .map(|p| {
            format!(
                "{}: UCB {:.3}, MES-G {:.3}, MES-R {:.3}",
                problems[p],
                f(p, "Add-GP-UCB"),
                f(p, "Add-MES-G"),
                f(p, "Add-MES-R")
            )
        })
        .collect();
    claims.push(Claim {
        claim: "E5: at final T the best Add-MES has mean r_T ≤ Add-GP-UCB for every d".into(),
        reference: "thesis Fig. 6-5".into(),
        ours: detail.join("; "),
        rule: "min(Add-MES-G, Add-MES-R) ≤ Add-GP-UCB at every d [A]".into(),
        pass: (0..dims.len())
            .all(|p| f(p, "Add-MES-G").min(f(p, "Add-MES-R")) <= f(p, "Add-GP-UCB")),
    });
    let both: Vec<usize> = (0..dims.len()).filter(|&p| dims[p] != 100).collect();
    claims.push(Claim {
        claim: "E5: both Add-MES variants beat Add-GP-UCB (except Add-MES-G at d = 100)".into(),
        reference: "thesis Fig. 6-5".into(),
        ours: format!(
            "{} (Add-MES-G waived at {})",
            detail.join("; "),
            if both.len() < dims.len() {
                "d=100"
            } else {
                "no d"
            }
        ),
        rule: "Add-MES-G ≤ UCB and Add-MES-R ≤ UCB (Add-MES-R only at d = 100)".into(),
        pass: (0..dims.len()).all(|p| {
            f(p, "Add-MES-R") <= f(p, "Add-GP-UCB")
                && (dims[p] == 100 || f(p, "Add-MES-G") <= f(p, "Add-GP-UCB"))
        }),
    });
    let best_at = |p: usize| {
        METHODS
            .iter()
            .map(|(l, _)| *l)
            .min_by(|a, b| f(p, a).total_cmp(&f(p, b)))
            .unwrap_or("?")
    };
    let expect = |d: usize| if d <= 30 { "Add-MES-G" } else { "Add-MES-R" };
    claims.push(Claim {
        claim: "E5: Add-MES-G is best at d = 10, 20, 30; Add-MES-R at d = 50, 100".into(),
        reference: "thesis Fig. 6-5".into(),
        ours: (0..dims.len())
            .map(|p| format!("{}: {}", problems[p], best_at(p)))
            .collect::<Vec<_>>()
            .join(", "),
        rule: "lowest mean r_T per d is the thesis' method".into(),
        pass: (0..dims.len()).all(|p| best_at(p) == expect(dims[p])),
    });
    let labels = METHODS.map(|(l, _)| l);
    let claims = gate_all(suite, claims, &[&labels, &labels, &labels]);
    let groups: Vec<String> = draws
        .iter()
        .zip(&dims)
        .map(|(ds, d)| format!("d={d}: {} groups", ds[0].groups().len()))
        .collect();
    let setting = format!(
        "{repeats} draws per d, {n_support} support points (the [C] construction; the thesis \
         uses 1000), T = {iterations} iterations, {candidates} random candidates per group \
         (also |X̂_m|), noise-free observations, model noise {GROUP_NOISE} per group, known \
         groups and hyperparameters, `BoOptimizer` with a known `AdditiveModel`. Add-MES-R uses \
         min(10 000, max(1000, 200·M)) random features in all. Groups (first draw): {}.",
        groups.join(", "),
    );
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E5: additive GPs in high dimension (Fig. 6-5)",
            setting,
            table_title: "Final simple regret r_T",
            table,
            extra: String::new(),
            figure: ("fig6-5.png", 3),
            simple_only: true,
        },
        &claims,
    )?;
    Ok(claims)
}
