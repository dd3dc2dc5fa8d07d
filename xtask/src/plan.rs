//! `cargo xtask plan --domain d.pddl --problem p.pddl`: classical planning on plain PDDL with
//! the tamp-stream search core. Prints the plan in the IPC plan format (one `(action args)`
//! per line, then `; cost = ...`), validated by the crate's independent validator, so it can be
//! compared with other planners' output.

use anyhow::{bail, Context};
use std::path::PathBuf;
use std::time::Duration;
use tamp_stream::planner::{Outcome, PddlTask};
use tamp_stream::search::{Algorithm, HeuristicKind, SearchOptions};

/// Arguments of `cargo xtask plan`.
#[derive(clap::Args)]
pub struct PlanArgs {
    /// The PDDL domain file.
    #[arg(long)]
    domain: PathBuf,
    /// The PDDL problem file.
    #[arg(long)]
    problem: PathBuf,
    /// Search algorithm: gbfs, astar or wastar:<w> (w >= 1).
    #[arg(long, default_value = "gbfs")]
    search: String,
    /// Heuristic: ff, add, max or blind.
    #[arg(long, default_value = "ff")]
    heuristic: String,
    /// Lazy (deferred) heuristic evaluation in greedy search.
    #[arg(long)]
    lazy: bool,
    /// Disable the preferred-operator queue of helpful actions in greedy search.
    #[arg(long)]
    no_helpful: bool,
    /// Wall-clock limit in seconds.
    #[arg(long, default_value_t = 300.0)]
    time_limit: f64,
    /// Most node expansions.
    #[arg(long, default_value_t = 50_000_000)]
    max_expansions: u64,
    /// Also write the plan to this file.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs the planner and prints the plan.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    let domain = std::fs::read_to_string(&args.domain)
        .with_context(|| format!("reading {}", args.domain.display()))?;
    let problem = std::fs::read_to_string(&args.problem)
        .with_context(|| format!("reading {}", args.problem.display()))?;
    if !(args.time_limit.is_finite() && args.time_limit >= 0.0) {
        bail!(
            "--time-limit must be a non-negative number of seconds, got {}",
            args.time_limit
        );
    }
    let algorithm: Algorithm = args.search.parse().map_err(anyhow::Error::msg)?;
    let heuristic: HeuristicKind = args.heuristic.parse().map_err(anyhow::Error::msg)?;
    let task = PddlTask::parse(&domain, &problem).map_err(|e| {
        anyhow::anyhow!(
            "{} / {}: {e}",
            args.domain.display(),
            args.problem.display()
        )
    })?;
    let opts = SearchOptions {
        algorithm,
        heuristic,
        helpful_actions: !args.no_helpful,
        lazy: args.lazy,
        max_expansions: args.max_expansions,
        time_limit: Some(Duration::from_secs_f64(args.time_limit)),
    };
    let sol = task.solve(&opts)?;
    println!(
        "; grounded: {} facts, {} actions, {} axioms in {:.3} s",
        sol.ground.facts, sol.ground.actions, sol.ground.axioms, sol.ground.seconds
    );
    println!(
        "; search: {} expanded, {} generated, {} evaluated in {:.3} s ({:.0} expansions/s)",
        sol.search.expanded,
        sol.search.generated,
        sol.search.evaluated,
        sol.search.seconds,
        sol.search.expanded as f64 / sol.search.seconds.max(1e-9)
    );
    match &sol.outcome {
        Outcome::Solved(plan) => {
            let report = task.validate(&plan.steps).map_err(|e| {
                anyhow::anyhow!("internal error: the validator rejects the plan: {e}")
            })?;
            println!("{plan}");
            println!("; validated: {} steps, cost {}", report.steps, report.cost);
            if let Some(out) = &args.out {
                std::fs::write(out, format!("{plan}\n"))
                    .with_context(|| format!("writing {}", out.display()))?;
            }
            Ok(())
        }
        other => bail!("{}", other.describe()),
    }
}
