//! The focused algorithm (STRIPStream / PDDLStream "focused" with binding; Garrett et al.
//! 2020 §5.2-5.3; thesis ch. 3 footnote: the algorithm used for the coffee task).
//!
//! Each iteration plans over real plus optimistic facts. The optimistic plan names a stream
//! plan; its instances are evaluated in dependency order, cheapest likely-failure first
//! (statistics), binding real outputs into the placeholders downstream. A failed instance is
//! disabled and its producers get feedback; then the planner re-plans. When the optimistic
//! problem has no plan, disabled instances are re-enabled (a *reset*: their next call is a
//! request for another sample) and the level limit grows. The adaptive variant also
//! evaluates a share of cheap pending instances eagerly in every iteration.

use super::engine::Engine;
use super::optimistic::{instantiate, stream_plan, Optimistic};
use super::{RunStats, TampPlan, TampProblem, TampSolution};
use crate::error::Error;
use crate::fxhash::FxMap;
use crate::ground::Task;
use crate::model::ObjId;
use crate::planner::Outcome;
use crate::search::{search, Limit, SearchOptions, SearchStatus};
use crate::stream::StreamRegistry;
use std::time::{Duration, Instant};

/// Options of [`solve_focused`] and [`solve_adaptive`].
#[derive(Clone, Debug)]
pub struct FocusedOptions {
    /// Options of each search (default: lazy greedy search with h_FF and helpful actions,
    /// which suits the large branching factor of motion actions).
    pub search: SearchOptions,
    /// Seed for every stream instance's generator.
    pub seed: u64,
    /// Overall wall-clock limit.
    pub time_limit: Option<Duration>,
    /// Most stream evaluations.
    pub max_evaluations: u64,
    /// Most iterations (searches).
    pub max_iterations: u32,
    /// Initial level limit for optimistic instantiation (stream applications deep).
    pub initial_level: u32,
    /// Most optimistic instances per iteration.
    pub max_optimistic: usize,
    /// Adaptive only: eager evaluations per iteration, as a multiple of the iteration's
    /// skeleton evaluations (at least one per iteration).
    pub eager_ratio: f64,
    /// The caller promises that no stream ever returns the value of an object that already
    /// exists (PDDLStream's assumption behind its "unique" optimistic objects). Then the
    /// algorithm may report `Unsolvable` as soon as the goal is unreachable in the delete
    /// relaxation of the complete optimistic problem. Without the promise (the default) an
    /// output may identify with a known object and make more facts true than the optimistic
    /// problem shows, so `Unsolvable` is reported only once every stream instance is
    /// exhausted and the real search space is exhausted too.
    pub fresh_outputs: bool,
}

impl Default for FocusedOptions {
    fn default() -> Self {
        FocusedOptions {
            search: SearchOptions {
                lazy: true,
                ..SearchOptions::default()
            },
            seed: 0,
            time_limit: Some(Duration::from_secs(60)),
            max_evaluations: 100_000,
            max_iterations: 10_000,
            initial_level: 1,
            max_optimistic: 200_000,
            eager_ratio: 1.0,
            fresh_outputs: false,
        }
    }
}

enum Binding {
    /// Every instance of the stream plan yielded; placeholders -> real objects.
    Bound(FxMap<ObjId, ObjId>),
    /// Some instance failed (or could not be called).
    Failed,
}

/// Evaluates the stream plan `sp`, binding placeholders to real outputs as they appear.
fn bind(eng: &mut Engine<'_>, opt: &Optimistic, sp: &[u32]) -> Result<Binding, Error> {
    let mut mapping: FxMap<ObjId, ObjId> = FxMap::default();
    // Real object -> (instance that produced it in this binding, its output tuple).
    let mut produced_by: FxMap<ObjId, (u32, Box<[ObjId]>)> = FxMap::default();
    let mut remaining: Vec<u32> = sp.to_vec();
    while !remaining.is_empty() {
        let map = |o: ObjId, mapping: &FxMap<ObjId, ObjId>| -> Option<ObjId> {
            if o < opt.first_opt {
                Some(o)
            } else {
                mapping.get(&o).copied()
            }
        };
        let mut best: Option<(usize, Vec<ObjId>, f64)> = None;
        for (k, &i) in remaining.iter().enumerate() {
            let inst = &opt.insts[i as usize];
            let Some(inputs) = inst
                .inputs
                .iter()
                .map(|&o| map(o, &mapping))
                .collect::<Option<Vec<_>>>()
            else {
                continue;
            };
            if !eng.domain_holds(inst.stream, &inputs) {
                continue;
            }
            let key = match eng.find_instance(inst.stream, &inputs) {
                Some(id) => eng.order_key(id),
                None => {
                    let id = eng.instance_for(inst.stream, &inputs);
                    eng.order_key(id)
                }
            };
            if best.as_ref().is_none_or(|b| key < b.2) {
                best = Some((k, inputs, key));
            }
        }
        let Some((k, inputs, _)) = best else {
            return Ok(Binding::Failed);
        };
        let oi = remaining.remove(k);
        let inst = &opt.insts[oi as usize];
        let id = eng.instance_for(inst.stream, &inputs);
        if eng.instances[id as usize].exhausted || eng.timed_out() {
            return Ok(Binding::Failed);
        }
        let outs = eng.evaluate(id)?;
        eng.instances[id as usize].disabled = true;
        let Some(first) = outs.first() else {
            let failed = eng.p.streams[inst.stream as usize].decl.name.clone();
            for o in &inputs {
                if let Some((producer, tuple)) = produced_by.get(o).cloned() {
                    eng.feedback_downstream(producer, &tuple, &failed)?;
                }
            }
            return Ok(Binding::Failed);
        };
        for (&ph, &real) in inst.outputs.iter().zip(first.iter()) {
            mapping.insert(ph, real);
            produced_by.insert(real, (id, first.clone()));
        }
    }
    Ok(Binding::Bound(mapping))
}

/// Checks a plan (lifted action index + real arguments) on the real problem; returns it as
/// ground actions of `task` if it is applicable step by step and reaches the goal.
fn check_real(task: &Task, steps: &[(u32, Vec<ObjId>)]) -> Option<(Vec<u32>, f64)> {
    let mut index: FxMap<(u32, &[ObjId]), Vec<u32>> = FxMap::default();
    for (i, a) in task.actions.iter().enumerate() {
        index.entry((a.action, &a.args)).or_default().push(i as u32);
    }
    let mut state = task.init.clone();
    let (mut next, mut counters) = (Vec::new(), Vec::new());
    let mut out = Vec::new();
    let mut cost = 0.0;
    for (action, args) in steps {
        let cands = index.get(&(*action, args.as_slice()))?;
        let &a = cands
            .iter()
            .find(|&&a| task.applicable(&state, a as usize))?;
        task.apply(&state, a as usize, &mut next, &mut counters);
        std::mem::swap(&mut state, &mut next);
        cost += task.actions[a as usize].cost;
        out.push(a);
    }
    task.is_goal(&state).then_some((out, cost))
}

fn finish(
    eng: &Engine<'_>,
    outcome: Outcome<TampPlan>,
    mut stats: RunStats,
    start: Instant,
    level: u32,
) -> TampSolution {
    stats.level = level;
    eng.finish_stats(&mut stats, start);
    TampSolution {
        outcome,
        stats,
        evidence: eng.evidence(),
    }
}

/// Solves `p` with the focused algorithm.
pub fn solve_focused(
    p: &TampProblem,
    reg: &StreamRegistry,
    opts: &FocusedOptions,
) -> Result<TampSolution, Error> {
    run(p, reg, opts, false)
}

/// Solves `p` with the adaptive variant of the focused algorithm.
pub fn solve_adaptive(
    p: &TampProblem,
    reg: &StreamRegistry,
    opts: &FocusedOptions,
) -> Result<TampSolution, Error> {
    run(p, reg, opts, true)
}

fn run(
    p: &TampProblem,
    reg: &StreamRegistry,
    opts: &FocusedOptions,
    adaptive: bool,
) -> Result<TampSolution, Error> {
    if !opts.eager_ratio.is_finite() || opts.eager_ratio < 0.0 {
        return Err(Error::BadOption {
            name: "eager_ratio",
            value: opts.eager_ratio.to_string(),
            why: "must be finite and >= 0",
        });
    }
    let start = Instant::now();
    let deadline = opts.time_limit.map(|d| start + d);
    let mut eng = Engine::new(p, reg, opts.seed, deadline)?;
    let mut stats = RunStats::default();
    let mut level = opts.initial_level;
    // Negated certified predicates break the relaxation argument behind the early
    // unsolvability proof (optimistic tests assume success).
    let negated_certified = p.streams.iter().any(|s| {
        s.eager
            || s.certified
                .iter()
                .any(|a| p.domain.preds[a.pred as usize].negated)
    });
    loop {
        stats.iterations += 1;
        if eng.timed_out() {
            return Ok(finish(
                &eng,
                Outcome::LimitReached(Limit::Time),
                stats,
                start,
                level,
            ));
        }
        if stats.iterations > opts.max_iterations || eng.evaluations >= opts.max_evaluations {
            return Ok(finish(
                &eng,
                Outcome::LimitReached(Limit::Iterations),
                stats,
                start,
                level,
            ));
        }
        eng.discover();
        eng.evaluate_tests(true)?;
        let evals_before = eng.evaluations;
        let opt = instantiate(&mut eng, level, opts.max_optimistic);
        let task = eng.ground_over(&opt.universe, &opt.init, opt.first_opt)?;
        let result = search(&task, &opts.search, deadline);
        tracing::debug!(
            iteration = stats.iterations,
            level,
            optimistic = opt.insts.len(),
            fixpoint = opt.fixpoint,
            actions = task.actions.len(),
            expanded = result.stats.expanded,
            evaluations = eng.evaluations,
            status = ?result.status,
            "focused search"
        );
        stats.searches += 1;
        stats.expanded += result.stats.expanded;
        stats.search_seconds += result.stats.seconds;
        match result.status {
            SearchStatus::Solved { actions, .. } => {
                let sp = stream_plan(&eng, &opt, &task, &actions);
                let mapping = if sp.is_empty() {
                    Some(FxMap::default())
                } else {
                    stats.skeletons += 1;
                    match bind(&mut eng, &opt, &sp)? {
                        Binding::Bound(m) => Some(m),
                        Binding::Failed => None,
                    }
                };
                if let Some(mapping) = mapping {
                    let steps: Option<Vec<(u32, Vec<ObjId>)>> = actions
                        .iter()
                        .map(|&a| {
                            let act = &task.actions[a as usize];
                            let args = act
                                .args
                                .iter()
                                .map(|&o| {
                                    if o < opt.first_opt {
                                        Some(o)
                                    } else {
                                        mapping.get(&o).copied()
                                    }
                                })
                                .collect::<Option<Vec<_>>>()?;
                            Some((act.action, args))
                        })
                        .collect();
                    if let Some(steps) = steps {
                        eng.evaluate_tests(true)?;
                        let real = eng.ground_real()?;
                        if let Some((ground, cost)) = check_real(&real, &steps) {
                            let plan = eng.plan_from(&real, &ground, cost);
                            return Ok(finish(&eng, Outcome::Solved(plan), stats, start, level));
                        }
                    }
                }
            }
            SearchStatus::LimitReached(Limit::Time) => {
                return Ok(finish(
                    &eng,
                    Outcome::LimitReached(Limit::Time),
                    stats,
                    start,
                    level,
                ));
            }
            status => {
                let exhaustive = status == SearchStatus::Unsolvable;
                let any_disabled = eng.instances.iter().any(|i| i.disabled && !i.exhausted);
                if exhaustive
                    && opt.fixpoint
                    && !any_disabled
                    && opts.fresh_outputs
                    && !task.goal_reachable
                    && !negated_certified
                {
                    // Even assuming every stream succeeds with new values, the goal is
                    // unreachable (sound only under the `fresh_outputs` promise).
                    return Ok(finish(&eng, Outcome::Unsolvable, stats, start, level));
                }
                if any_disabled {
                    for i in eng.instances.iter_mut() {
                        i.disabled = false;
                    }
                    stats.resets += 1;
                }
                if !opt.fixpoint {
                    level += 1;
                } else if !any_disabled {
                    // Everything reachable is already optimistic and nothing is disabled, yet
                    // no plan: make progress by calling every live instance once.
                    let live: Vec<u32> = (0..eng.instances.len() as u32)
                        .filter(|&i| !eng.instances[i as usize].exhausted)
                        .collect();
                    if live.is_empty() && exhaustive {
                        return Ok(finish(&eng, Outcome::Unsolvable, stats, start, level));
                    }
                    if live.is_empty() {
                        return Ok(finish(
                            &eng,
                            Outcome::LimitReached(Limit::Expansions),
                            stats,
                            start,
                            level,
                        ));
                    }
                    for id in live {
                        if eng.timed_out() {
                            break;
                        }
                        eng.evaluate(id)?;
                    }
                }
            }
        }
        if adaptive {
            // Eagerly evaluate the cheapest never-called instances with real inputs.
            let budget = ((eng.evaluations - evals_before) as f64 * opts.eager_ratio)
                .ceil()
                .max(1.0) as usize;
            eng.discover();
            let mut pending: Vec<u32> = (0..eng.instances.len() as u32)
                .filter(|&i| {
                    let inst = &eng.instances[i as usize];
                    inst.calls == 0 && !inst.exhausted
                })
                .collect();
            pending.sort_by(|&a, &b| {
                let (ia, ib) = (&eng.instances[a as usize], &eng.instances[b as usize]);
                ia.level
                    .cmp(&ib.level)
                    .then(eng.order_key(a).total_cmp(&eng.order_key(b)))
                    .then(a.cmp(&b))
            });
            for id in pending.into_iter().take(budget) {
                if eng.timed_out() {
                    break;
                }
                eng.evaluate(id)?;
            }
        }
    }
}
