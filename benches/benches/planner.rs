//! tamp-stream benchmarks: grounding and search on the classic domains (nodes expanded per
//! second), and the continuous 2-D pick-and-place problem end to end with the incremental and
//! focused algorithms. The sizes and counts of every problem are printed first (they are
//! deterministic), then criterion times each case. Results: `docs/performance.md`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;
use tamp_stream::algorithms::{
    solve_focused, solve_incremental, FocusedOptions, IncrementalOptions,
};
use tamp_stream::domains::classic::*;
use tamp_stream::domains::pick_place_2d::World2d;
use tamp_stream::ground::GroundOptions;
use tamp_stream::planner::PddlTask;
use tamp_stream::search::{search, HeuristicKind, SearchOptions, SearchStatus};

fn problems() -> Vec<(&'static str, PddlTask)> {
    let p = |d: &str, prob: String| PddlTask::parse(d, &prob).expect("benchmark problem parses");
    vec![
        ("blocksworld-20", p(BLOCKSWORLD, blocksworld_problem(20, 1))),
        ("gripper-30", p(GRIPPER, gripper_problem(30))),
        (
            "logistics-6c-2p-12pkg",
            p(LOGISTICS, logistics_problem(6, 2, 12, 1)),
        ),
        (
            "blocksworld-derived-10",
            p(BLOCKSWORLD_DERIVED, blocksworld_derived_problem(10, 1)),
        ),
        // `finish` has a universal precondition over a disjunction: its DNF has 2^n + 1
        // clauses (n portables), so n = 8 gives 257 schemas; from n = 12 the 4096-clause
        // limit is exceeded and the quantifiers become auxiliary derived predicates.
        ("briefcase-8", p(BRIEFCASE, briefcase_problem(8))),
    ]
}

/// The search configurations; A* runs are capped so they measure throughput, not solve.
fn configs() -> Vec<(&'static str, SearchOptions)> {
    vec![
        ("gbfs-ff-helpful", SearchOptions::default()),
        (
            "gbfs-ff-lazy",
            SearchOptions {
                lazy: true,
                ..SearchOptions::default()
            },
        ),
        (
            "gbfs-add",
            SearchOptions {
                heuristic: HeuristicKind::Add,
                helpful_actions: false,
                max_expansions: 20_000,
                ..SearchOptions::default()
            },
        ),
        (
            "astar-hmax-20k",
            SearchOptions {
                max_expansions: 20_000,
                ..SearchOptions::optimal()
            },
        ),
        (
            "astar-blind-100k",
            SearchOptions {
                heuristic: HeuristicKind::Blind,
                max_expansions: 100_000,
                ..SearchOptions::optimal()
            },
        ),
    ]
}

fn bench_classic(c: &mut Criterion) {
    let probs = problems();
    let mut g = c.benchmark_group("planner_ground");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for (name, task) in &probs {
        let t = task.ground(&GroundOptions::default()).expect("grounds");
        eprintln!(
            "[size] {name}: {} objects, {} facts, {} ground actions, {} ground axioms",
            task.problem.universe.len(),
            t.facts.len(),
            t.actions.len(),
            t.axioms.rules.len()
        );
        g.throughput(Throughput::Elements(t.actions.len() as u64));
        g.bench_function(*name, |b| {
            b.iter(|| {
                black_box(
                    task.ground(&GroundOptions::default())
                        .unwrap()
                        .actions
                        .len(),
                )
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("planner_search");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for (name, task) in &probs {
        let t = task.ground(&GroundOptions::default()).expect("grounds");
        for (label, opts) in configs() {
            let r = search(&t, &opts, None);
            let outcome = match &r.status {
                SearchStatus::Solved { actions, cost } => {
                    format!("plan of {} steps, cost {cost}", actions.len())
                }
                other => format!("{other:?}"),
            };
            eprintln!(
                "[search] {name} {label}: {} expanded, {} evaluated, {outcome}",
                r.stats.expanded, r.stats.evaluated
            );
            g.throughput(Throughput::Elements(r.stats.expanded.max(1)));
            g.bench_with_input(BenchmarkId::new(label, name), &t, |b, t| {
                b.iter(|| black_box(search(t, &opts, None).stats.expanded))
            });
        }
    }
    g.finish();
}

fn bench_tamp(c: &mut Criterion) {
    let mut g = c.benchmark_group("planner_tamp2d");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(3));
    for targets in [2usize, 3] {
        let world = World2d::random(targets, 1);
        let p = world.problem().expect("problem");
        let reg = world.registry();
        let inc_opts = IncrementalOptions {
            seed: 1,
            ..Default::default()
        };
        let foc_opts = FocusedOptions {
            seed: 1,
            ..Default::default()
        };
        for (label, sol) in [
            (
                "incremental",
                solve_incremental(&p, &reg, &inc_opts).unwrap(),
            ),
            ("focused", solve_focused(&p, &reg, &foc_opts).unwrap()),
        ] {
            let s = &sol.stats;
            let non_test: u64 = s
                .streams
                .iter()
                .filter(|(n, _)| n != "test-cfree")
                .map(|(_, st)| st.calls)
                .sum();
            eprintln!(
                "[tamp] {targets} targets + 1 obstacle, {label}: {}; {} stream evaluations ({} samplers/functions, {} collision tests), {} searches, {} expanded, {} objects, plan of {} steps, {:.4} s",
                sol.outcome.describe(),
                s.evaluations,
                non_test,
                s.evaluations - non_test,
                s.searches,
                s.expanded,
                s.objects,
                sol.plan().map_or(0, |p| p.steps.len()),
                s.seconds
            );
        }
        g.bench_function(BenchmarkId::new("incremental", targets), |b| {
            b.iter(|| {
                black_box(
                    solve_incremental(&p, &reg, &inc_opts)
                        .unwrap()
                        .stats
                        .evaluations,
                )
            })
        });
        g.bench_function(BenchmarkId::new("focused", targets), |b| {
            b.iter(|| {
                black_box(
                    solve_focused(&p, &reg, &foc_opts)
                        .unwrap()
                        .stats
                        .evaluations,
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_classic, bench_tamp);
criterion_main!(benches);
