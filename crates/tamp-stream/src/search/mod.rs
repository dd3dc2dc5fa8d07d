//! Heuristic state-space search over a grounded [`Task`]: greedy best-first search (eager or
//! lazy, with helpful actions) and A* / weighted A*. Every search runs under an expansion
//! limit and an optional deadline, and reports whether it found a plan, proved that none
//! exists (the reachable space was exhausted), or stopped at a limit.

mod engines;
pub mod heuristic;
pub mod registry;

pub use heuristic::{Heuristic, HeuristicKind};

use crate::ground::Task;
use std::time::{Duration, Instant};

/// The search algorithm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Algorithm {
    /// Greedy best-first search on h (fast, not optimal).
    Gbfs,
    /// A* on g + h (optimal with an admissible heuristic: `Max` or `Blind`).
    Astar,
    /// A* on g + w·h with w >= 1 (cost within a factor w of optimal with h_max).
    WeightedAstar(f64),
}

impl std::str::FromStr for Algorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "gbfs" => Ok(Algorithm::Gbfs),
            "astar" | "a*" => Ok(Algorithm::Astar),
            _ => {
                if let Some(w) = s.strip_prefix("wastar") {
                    let w: f64 = w
                        .trim_start_matches([':', '='])
                        .parse()
                        .map_err(|_| format!("bad weight in '{s}'"))?;
                    if w.is_finite() && w >= 1.0 {
                        return Ok(Algorithm::WeightedAstar(w));
                    }
                }
                Err(format!(
                    "unknown search '{s}' (expected gbfs, astar or wastar:<w>=1..)"
                ))
            }
        }
    }
}

/// Options of one search.
#[derive(Clone, Debug)]
pub struct SearchOptions {
    /// Algorithm.
    pub algorithm: Algorithm,
    /// Heuristic.
    pub heuristic: HeuristicKind,
    /// Greedy search only: a second open list with the successors reached by helpful
    /// actions (h_FF's relaxed-plan actions), preferred after progress.
    pub helpful_actions: bool,
    /// Greedy search only: lazy (deferred) evaluation, i.e. successors inherit their
    /// parent's value and are evaluated when expanded.
    pub lazy: bool,
    /// Most node expansions.
    pub max_expansions: u64,
    /// Wall-clock limit for this search.
    pub time_limit: Option<Duration>,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            algorithm: Algorithm::Gbfs,
            heuristic: HeuristicKind::FF,
            helpful_actions: true,
            lazy: false,
            max_expansions: 10_000_000,
            time_limit: None,
        }
    }
}

impl SearchOptions {
    /// A* with h_max: optimal plans.
    pub fn optimal() -> Self {
        SearchOptions {
            algorithm: Algorithm::Astar,
            heuristic: HeuristicKind::Max,
            helpful_actions: false,
            ..SearchOptions::default()
        }
    }
}

/// Which limit stopped a search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Limit {
    /// The time limit.
    Time,
    /// The expansion limit.
    Expansions,
    /// An iteration or evaluation limit of a stream algorithm.
    Iterations,
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Limit::Time => "time limit",
            Limit::Expansions => "expansion limit",
            Limit::Iterations => "iteration limit",
        })
    }
}

/// How a search ended.
#[derive(Clone, Debug, PartialEq)]
pub enum SearchStatus {
    /// A plan: ground action indices and total cost.
    Solved {
        /// Ground actions in order.
        actions: Vec<u32>,
        /// Sum of their costs.
        cost: f64,
    },
    /// The reachable state space holds no goal state.
    Unsolvable,
    /// Stopped by a limit.
    LimitReached(Limit),
}

/// Counters of one search.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SearchStats {
    /// States expanded.
    pub expanded: u64,
    /// States generated (new ones).
    pub generated: u64,
    /// Heuristic evaluations.
    pub evaluated: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Result of [`search`].
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    /// Outcome.
    pub status: SearchStatus,
    /// Counters.
    pub stats: SearchStats,
}

/// Searches `task`. `deadline` (if any) is combined with `opts.time_limit`.
pub fn search(task: &Task, opts: &SearchOptions, deadline: Option<Instant>) -> SearchResult {
    let start = Instant::now();
    let own = opts.time_limit.map(|d| start + d);
    let deadline = match (own, deadline) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    let mut result = if !task.goal_reachable {
        SearchResult {
            status: SearchStatus::Unsolvable,
            stats: SearchStats::default(),
        }
    } else {
        match opts.algorithm {
            Algorithm::Gbfs => engines::gbfs(task, opts, deadline),
            Algorithm::Astar => engines::astar(task, opts, 1.0, deadline),
            Algorithm::WeightedAstar(w) => engines::astar(task, opts, w, deadline),
        }
    };
    result.stats.seconds = start.elapsed().as_secs_f64();
    result
}
