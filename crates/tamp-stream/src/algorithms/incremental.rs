//! The incremental algorithm (STRIPStream's "incremental", Garrett et al. 2020 §5.1):
//! repeatedly search the problem grounded with every fact certified so far; when no plan
//! exists, call every non-exhausted stream instance once more (breadth first, by level), so
//! the set of facts grows level by level. Tests are always evaluated before a search.

use super::engine::Engine;
use super::{RunStats, TampProblem, TampSolution};
use crate::error::Error;
use crate::planner::Outcome;
use crate::search::{search, Limit, SearchOptions, SearchStatus};
use crate::stream::StreamRegistry;
use std::time::{Duration, Instant};

/// Options of [`solve_incremental`].
#[derive(Clone, Debug)]
pub struct IncrementalOptions {
    /// Options of each search (default: lazy greedy search with h_FF and helpful actions,
    /// which suits the large branching factor of motion actions).
    pub search: SearchOptions,
    /// Seed for every stream instance's generator.
    pub seed: u64,
    /// Overall wall-clock limit.
    pub time_limit: Option<Duration>,
    /// Most stream evaluations.
    pub max_evaluations: u64,
    /// Most rounds (searches).
    pub max_iterations: u32,
}

impl Default for IncrementalOptions {
    fn default() -> Self {
        IncrementalOptions {
            search: SearchOptions {
                lazy: true,
                ..SearchOptions::default()
            },
            seed: 0,
            time_limit: Some(Duration::from_secs(60)),
            max_evaluations: 100_000,
            max_iterations: 1_000,
        }
    }
}

fn finish(
    eng: &Engine<'_>,
    outcome: Outcome<super::TampPlan>,
    mut stats: RunStats,
    start: Instant,
) -> TampSolution {
    eng.finish_stats(&mut stats, start);
    TampSolution {
        outcome,
        stats,
        evidence: eng.evidence(),
    }
}

/// Solves `p` with the incremental algorithm.
pub fn solve_incremental(
    p: &TampProblem,
    reg: &StreamRegistry,
    opts: &IncrementalOptions,
) -> Result<TampSolution, Error> {
    let start = Instant::now();
    let deadline = opts.time_limit.map(|d| start + d);
    let mut eng = Engine::new(p, reg, opts.seed, deadline)?;
    let mut stats = RunStats::default();
    loop {
        stats.iterations += 1;
        eng.evaluate_tests(false)?;
        if eng.timed_out() {
            return Ok(finish(
                &eng,
                Outcome::LimitReached(Limit::Time),
                stats,
                start,
            ));
        }
        let task = eng.ground_real()?;
        let result = search(&task, &opts.search, deadline);
        stats.searches += 1;
        stats.expanded += result.stats.expanded;
        stats.search_seconds += result.stats.seconds;
        let exhaustive = match result.status {
            SearchStatus::Solved { actions, cost } => {
                let plan = eng.plan_from(&task, &actions, cost);
                return Ok(finish(&eng, Outcome::Solved(plan), stats, start));
            }
            SearchStatus::LimitReached(Limit::Time) => {
                return Ok(finish(
                    &eng,
                    Outcome::LimitReached(Limit::Time),
                    stats,
                    start,
                ));
            }
            SearchStatus::LimitReached(_) => false,
            SearchStatus::Unsolvable => true,
        };
        // One more call of every live instance, shallow levels first, cheap ones first.
        let mut queue: Vec<u32> = (0..eng.instances.len() as u32)
            .filter(|&i| !eng.instances[i as usize].exhausted)
            .collect();
        if queue.is_empty() {
            let outcome = if exhaustive {
                Outcome::Unsolvable
            } else {
                Outcome::LimitReached(Limit::Expansions)
            };
            return Ok(finish(&eng, outcome, stats, start));
        }
        queue.sort_by(|&a, &b| {
            let (ia, ib) = (&eng.instances[a as usize], &eng.instances[b as usize]);
            ia.level
                .cmp(&ib.level)
                .then(eng.order_key(a).total_cmp(&eng.order_key(b)))
                .then(a.cmp(&b))
        });
        for id in queue {
            if eng.timed_out() {
                return Ok(finish(
                    &eng,
                    Outcome::LimitReached(Limit::Time),
                    stats,
                    start,
                ));
            }
            if eng.evaluations >= opts.max_evaluations {
                return Ok(finish(
                    &eng,
                    Outcome::LimitReached(Limit::Iterations),
                    stats,
                    start,
                ));
            }
            eng.evaluate(id)?;
        }
        if stats.iterations >= opts.max_iterations {
            return Ok(finish(
                &eng,
                Outcome::LimitReached(Limit::Iterations),
                stats,
                start,
            ));
        }
    }
}
