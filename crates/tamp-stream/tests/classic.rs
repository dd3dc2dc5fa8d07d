//! Classic domains: plans are found by every search configuration and accepted by the
//! independent validator; optimal costs match closed forms or uniform-cost search.

use std::time::Duration;
use tamp_stream::domains::classic::*;
use tamp_stream::planner::{Outcome, PddlTask};
use tamp_stream::search::{Algorithm, HeuristicKind, Limit, SearchOptions};

fn solve(
    domain: &str,
    problem: &str,
    opts: &SearchOptions,
) -> (PddlTask, Outcome<tamp_stream::planner::Plan>) {
    let task = PddlTask::parse(domain, problem).expect("parses");
    let sol = task.solve(opts).expect("grounds");
    (task, sol.outcome)
}

/// Solves, validates, and returns the validated cost.
fn solve_valid(domain: &str, problem: &str, opts: &SearchOptions) -> f64 {
    let (task, outcome) = solve(domain, problem, opts);
    let plan = outcome
        .plan()
        .unwrap_or_else(|| panic!("no plan: {}", outcome.describe()))
        .clone();
    let report = task
        .validate(&plan.steps)
        .expect("validator accepts the plan");
    assert!(
        (report.cost - plan.cost).abs() < 1e-9,
        "planner cost {} != validated {}",
        plan.cost,
        report.cost
    );
    plan.cost
}

fn configs() -> Vec<SearchOptions> {
    let mut v = Vec::new();
    for heuristic in [HeuristicKind::FF, HeuristicKind::Add, HeuristicKind::Max] {
        for lazy in [false, true] {
            for helpful_actions in [false, true] {
                v.push(SearchOptions {
                    heuristic,
                    lazy,
                    helpful_actions,
                    ..SearchOptions::default()
                });
            }
        }
    }
    v.push(SearchOptions::optimal());
    v.push(SearchOptions {
        algorithm: Algorithm::WeightedAstar(2.0),
        heuristic: HeuristicKind::FF,
        ..SearchOptions::default()
    });
    v
}

const SUSSMAN: &str = "(define (problem sussman) (:domain blocksworld) (:objects a b c)
  (:init (on c a) (ontable a) (ontable b) (clear c) (clear b) (handempty))
  (:goal (and (on a b) (on b c))))";

#[test]
fn sussman_anomaly_optimal_is_six() {
    assert_eq!(
        solve_valid(BLOCKSWORLD, SUSSMAN, &SearchOptions::optimal()),
        6.0
    );
    let blind = SearchOptions {
        heuristic: HeuristicKind::Blind,
        ..SearchOptions::optimal()
    };
    assert_eq!(solve_valid(BLOCKSWORLD, SUSSMAN, &blind), 6.0);
}

#[test]
fn blocksworld_all_configurations() {
    for seed in 0..3 {
        let p = blocksworld_problem(7, seed);
        for opts in configs() {
            if opts.algorithm != Algorithm::Gbfs && seed > 0 {
                continue;
            }
            solve_valid(BLOCKSWORLD, &p, &opts);
        }
    }
}

#[test]
fn blocksworld_astar_hmax_equals_uniform_cost() {
    for seed in 0..3 {
        let p = blocksworld_problem(5, seed);
        let hmax = solve_valid(BLOCKSWORLD, &p, &SearchOptions::optimal());
        let blind = SearchOptions {
            heuristic: HeuristicKind::Blind,
            ..SearchOptions::optimal()
        };
        assert_eq!(hmax, solve_valid(BLOCKSWORLD, &p, &blind), "seed {seed}");
        // Greedy plans are never cheaper than optimal ones.
        assert!(solve_valid(BLOCKSWORLD, &p, &SearchOptions::default()) >= hmax);
    }
}

#[test]
fn gripper_optimal_matches_closed_form() {
    // Two balls per round trip: 3n - 1 steps for even n, 3n for odd n.
    for n in 1..=5usize {
        let cost = solve_valid(GRIPPER, &gripper_problem(n), &SearchOptions::optimal());
        let expected = if n % 2 == 0 { 3 * n - 1 } else { 3 * n };
        assert_eq!(cost, expected as f64, "n = {n}");
    }
    // Larger instances with greedy search: valid, and never below the optimum.
    let cost = solve_valid(GRIPPER, &gripper_problem(20), &SearchOptions::default());
    assert!(cost >= 59.0);
}

#[test]
fn logistics_costs_and_optimality() {
    let p = logistics_problem(2, 1, 2, 7);
    let opt = solve_valid(LOGISTICS, &p, &SearchOptions::optimal());
    let blind = SearchOptions {
        heuristic: HeuristicKind::Blind,
        ..SearchOptions::optimal()
    };
    assert_eq!(opt, solve_valid(LOGISTICS, &p, &blind));
    for opts in configs() {
        assert!(solve_valid(LOGISTICS, &p, &opts) >= opt - 1e-9);
    }
    let big = logistics_problem(4, 2, 6, 3);
    solve_valid(LOGISTICS, &big, &SearchOptions::default());
}

#[test]
fn derived_predicates_blocksworld() {
    for seed in 0..3 {
        let p = blocksworld_derived_problem(5, seed);
        let opt = solve_valid(BLOCKSWORLD_DERIVED, &p, &SearchOptions::optimal());
        let blind = SearchOptions {
            heuristic: HeuristicKind::Blind,
            ..SearchOptions::optimal()
        };
        assert_eq!(opt, solve_valid(BLOCKSWORLD_DERIVED, &p, &blind));
        for opts in configs() {
            solve_valid(BLOCKSWORLD_DERIVED, &p, &opts);
        }
    }
}

#[test]
fn briefcase_conditional_effects() {
    let p = briefcase_problem(4);
    let opt = solve_valid(BRIEFCASE, &p, &SearchOptions::optimal());
    // put-in o1, put-in o3, move home office, finish office: o1 and o3 reach the office only
    // through the quantified conditional effect of `move`, and `finish` needs the implication
    // "everything in the briefcase is at ?home" with ?home = office.
    assert_eq!(opt, 4.0);
    let (_, o) = solve(BRIEFCASE, &p, &SearchOptions::optimal());
    let plan = o.plan().unwrap();
    assert_eq!(plan.steps[2].to_string(), "(move home office)");
    for opts in configs() {
        solve_valid(BRIEFCASE, &p, &opts);
    }
}

#[test]
fn validator_rejects_broken_plans() {
    let (task, outcome) = solve(BLOCKSWORLD, SUSSMAN, &SearchOptions::optimal());
    let plan = outcome.plan().unwrap().steps.clone();
    use tamp_stream::validate::ValidationError as V;
    let mut missing = plan.clone();
    missing.remove(0);
    assert!(matches!(
        task.validate(&missing),
        Err(V::PreconditionFalse { step: 0, .. })
    ));
    let short = &plan[..plan.len() - 1];
    assert_eq!(task.validate(short), Err(V::GoalFalse));
    let mut unknown = plan.clone();
    unknown[2].action = "teleport".into();
    assert!(matches!(
        task.validate(&unknown),
        Err(V::UnknownAction { step: 2, .. })
    ));
    let mut arity = plan.clone();
    arity[0].args.push("a".into());
    assert!(matches!(
        task.validate(&arity),
        Err(V::WrongArity { step: 0, .. })
    ));
    let mut bad_obj = plan.clone();
    bad_obj[0].args[0] = "zz".into();
    assert!(matches!(
        task.validate(&bad_obj),
        Err(V::BadArgument { step: 0, .. })
    ));
}

#[test]
fn unsolvable_problems_are_proved() {
    // `(on a a)` needs `(stack a a)`, i.e. holding a while a is clear: reachable in the delete
    // relaxation, impossible for real; a cycle of `on` likewise. The search exhausts the
    // reachable states and reports Unsolvable, for greedy and A* search.
    let self_on = "(define (problem u1) (:domain blocksworld) (:objects a b)
      (:init (ontable a) (ontable b) (clear a) (clear b) (handempty)) (:goal (on a a)))";
    let cycle = "(define (problem u2) (:domain blocksworld) (:objects a b)
      (:init (ontable a) (ontable b) (clear a) (clear b) (handempty)) (:goal (and (on a b) (on b a))))";
    for p in [self_on, cycle] {
        for opts in configs() {
            let (_, outcome) = solve(BLOCKSWORLD, p, &opts);
            assert_eq!(outcome, Outcome::Unsolvable, "{opts:?}");
        }
    }
    // A ball that is nowhere cannot be carried: reachability analysis alone proves it.
    let unreachable =
        "(define (problem u3) (:domain gripper) (:objects ra - room g - gripper b - ball)
      (:init (at-robby ra) (free g)) (:goal (carry b g)))";
    let task = PddlTask::parse(GRIPPER, unreachable).unwrap();
    assert!(!task.ground(&Default::default()).unwrap().goal_reachable);
    let (_, outcome) = solve(GRIPPER, unreachable, &SearchOptions::default());
    assert_eq!(outcome, Outcome::Unsolvable);
}

#[test]
fn limits_are_reported() {
    let p = blocksworld_problem(12, 1);
    let few = SearchOptions {
        max_expansions: 3,
        heuristic: HeuristicKind::Blind,
        ..SearchOptions::default()
    };
    let (_, outcome) = solve(BLOCKSWORLD, &p, &few);
    assert_eq!(outcome, Outcome::LimitReached(Limit::Expansions));
    let no_time = SearchOptions {
        time_limit: Some(Duration::ZERO),
        heuristic: HeuristicKind::Blind,
        ..SearchOptions::default()
    };
    let (_, outcome) = solve(BLOCKSWORLD, &p, &no_time);
    assert_eq!(outcome, Outcome::LimitReached(Limit::Time));
}

#[test]
fn deterministic() {
    let p = logistics_problem(3, 1, 4, 11);
    let (_, a) = solve(LOGISTICS, &p, &SearchOptions::default());
    let (_, b) = solve(LOGISTICS, &p, &SearchOptions::default());
    assert_eq!(a, b);
}

#[test]
fn shipped_problem_files_solve() {
    // The files `cargo xtask plan` is demonstrated on (docs/tamp-stream.md).
    let files = [
        (
            BLOCKSWORLD,
            include_str!("../domains/problems/blocksworld-sussman.pddl"),
        ),
        (
            LOGISTICS,
            include_str!("../domains/problems/logistics-2c-4pkg.pddl"),
        ),
        (
            BRIEFCASE,
            include_str!("../domains/problems/briefcase-3.pddl"),
        ),
    ];
    for (domain, problem) in files {
        let opt = solve_valid(domain, problem, &SearchOptions::optimal());
        let blind = SearchOptions {
            heuristic: HeuristicKind::Blind,
            ..SearchOptions::optimal()
        };
        assert_eq!(opt, solve_valid(domain, problem, &blind));
        assert!(solve_valid(domain, problem, &SearchOptions::default()) >= opt);
    }
    // Sussman: 6 steps; briefcase-3: put-in o1, put-in o3, move, finish.
    assert_eq!(
        solve_valid(BLOCKSWORLD, files[0].1, &SearchOptions::optimal()),
        6.0
    );
    assert_eq!(
        solve_valid(BRIEFCASE, files[2].1, &SearchOptions::optimal()),
        4.0
    );
}
