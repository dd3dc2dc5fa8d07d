//! PDDL semantics checked against answers computed independently of the planner: static
//! action costs from `:init` against Dijkstra's shortest paths, and toggling conditional
//! effects, existential preconditions and quantified goals against closed-form plan lengths.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;
use tamp_stream::planner::{Outcome, PddlTask};
use tamp_stream::search::{Algorithm, HeuristicKind, SearchOptions};

/// Solves, checks the plan with the independent validator, returns the outcome and the cost.
fn solve(domain: &str, problem: &str, opts: &SearchOptions) -> Option<f64> {
    let task = PddlTask::parse(domain, problem).expect("parses");
    let sol = task.solve(opts).expect("grounds");
    match &sol.outcome {
        Outcome::Solved(plan) => {
            let report = task.validate(&plan.steps).expect("validator accepts");
            assert!((report.cost - plan.cost).abs() < 1e-9);
            Some(plan.cost)
        }
        Outcome::Unsolvable => None,
        other => panic!("{}", other.describe()),
    }
}

fn all_configs() -> Vec<SearchOptions> {
    let mut v = vec![
        SearchOptions::optimal(),
        SearchOptions {
            heuristic: HeuristicKind::Blind,
            ..SearchOptions::optimal()
        },
        SearchOptions {
            algorithm: Algorithm::WeightedAstar(3.0),
            heuristic: HeuristicKind::Add,
            ..SearchOptions::default()
        },
    ];
    for heuristic in [HeuristicKind::FF, HeuristicKind::Add, HeuristicKind::Max] {
        for lazy in [false, true] {
            v.push(SearchOptions {
                heuristic,
                lazy,
                ..SearchOptions::default()
            });
        }
    }
    v
}

const ROADS: &str = "(define (domain roads) (:requirements :strips :typing :action-costs)
  (:types node)
  (:predicates (at ?n - node) (road ?a ?b - node))
  (:functions (len ?a ?b - node) - number (total-cost) - number)
  (:action drive :parameters (?a ?b - node)
    :precondition (and (at ?a) (road ?a ?b))
    :effect (and (at ?b) (not (at ?a)) (increase (total-cost) (len ?a ?b)))))";

/// A random directed graph on `n` nodes; lengths are multiples of `step` in [0, 5].
fn random_graph(n: usize, seed: u64, step: f64) -> Vec<(usize, usize, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut edges = Vec::new();
    for a in 0..n {
        for b in 0..n {
            if a != b && rng.random_bool(0.25) {
                let len = (rng.random_range(0.0..5.0) / step).round() * step;
                edges.push((a, b, len));
            }
        }
    }
    edges
}

fn roads_problem(n: usize, edges: &[(usize, usize, f64)], goal: usize) -> String {
    let mut s = String::from("(define (problem r) (:domain roads) (:objects");
    for i in 0..n {
        let _ = write!(s, " n{i}");
    }
    s.push_str(" - node) (:init (at n0) (= (total-cost) 0)");
    for &(a, b, len) in edges {
        let _ = write!(s, " (road n{a} n{b}) (= (len n{a} n{b}) {len})");
    }
    let _ = write!(s, ") (:goal (at n{goal})) (:metric minimize (total-cost)))");
    s
}

/// Dijkstra's algorithm, written here independently of the planner.
fn dijkstra(n: usize, edges: &[(usize, usize, f64)], from: usize) -> Vec<f64> {
    let mut dist = vec![f64::INFINITY; n];
    let mut done = vec![false; n];
    dist[from] = 0.0;
    for _ in 0..n {
        let Some(u) = (0..n)
            .filter(|&i| !done[i] && dist[i].is_finite())
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        else {
            break;
        };
        done[u] = true;
        for &(a, b, len) in edges {
            if a == u && dist[u] + len < dist[b] {
                dist[b] = dist[u] + len;
            }
        }
    }
    dist
}

#[test]
fn static_costs_give_shortest_paths() {
    // Integer lengths (bucket queue in the heuristics, zero-cost roads included) and
    // fractional ones (binary heap).
    for (step, seeds) in [(1.0, 0..4u64), (0.25, 4..8u64)] {
        for seed in seeds {
            let n = 9;
            let edges = random_graph(n, seed, step);
            let dist = dijkstra(n, &edges, 0);
            for (goal, &d) in dist.iter().enumerate().skip(1) {
                let p = roads_problem(n, &edges, goal);
                let optimal = solve(ROADS, &p, &SearchOptions::optimal());
                match optimal {
                    Some(c) => assert!(
                        (c - d).abs() < 1e-9,
                        "seed {seed} goal {goal}: A* {c} vs Dijkstra {d}"
                    ),
                    None => assert!(d.is_infinite(), "seed {seed} goal {goal}"),
                }
                if goal == n - 1 {
                    for opts in all_configs() {
                        let c = solve(ROADS, &p, &opts);
                        match c {
                            Some(c) => assert!(c >= d - 1e-9),
                            None => assert!(d.is_infinite()),
                        }
                        if matches!(opts.algorithm, Algorithm::Astar) {
                            assert_eq!(c.is_some(), d.is_finite());
                            if let Some(c) = c {
                                assert!((c - d).abs() < 1e-9, "{opts:?}");
                            }
                        }
                    }
                }
            }
        }
    }
}

const LIGHTS: &str = "(define (domain lights) (:requirements :adl)
  (:types light switch)
  (:predicates (on ?l - light) (wired ?s - switch ?l - light) (working ?s - switch))
  (:action toggle :parameters (?l - light)
    :precondition (exists (?s - switch) (and (wired ?s ?l) (working ?s)))
    :effect (and (when (on ?l) (not (on ?l))) (when (not (on ?l)) (on ?l)))))";

/// `n` lights, each wired to two of `m` switches; `goal_on[i]` says whether light i must end on
/// (None: don't care).
fn lights_problem(
    on: &[bool],
    wiring: &[(usize, usize)],
    working: &[bool],
    goal_on: &[Option<bool>],
) -> String {
    let mut s = String::from("(define (problem l) (:domain lights) (:objects");
    for i in 0..on.len() {
        let _ = write!(s, " l{i}");
    }
    s.push_str(" - light");
    for j in 0..working.len() {
        let _ = write!(s, " s{j}");
    }
    s.push_str(" - switch) (:init");
    for (i, &o) in on.iter().enumerate() {
        if o {
            let _ = write!(s, " (on l{i})");
        }
    }
    for &(sw, l) in wiring {
        let _ = write!(s, " (wired s{sw} l{l})");
    }
    for (j, &w) in working.iter().enumerate() {
        if w {
            let _ = write!(s, " (working s{j})");
        }
    }
    // The "must be on" lights as a universally quantified goal over an `imply`, the "must be
    // off" ones as literals.
    s.push_str(") (:goal (and");
    let _ = write!(s, " (forall (?l - light) (imply (or");
    for (i, g) in goal_on.iter().enumerate() {
        if *g == Some(true) {
            let _ = write!(s, " (= ?l l{i})");
        }
    }
    s.push_str(") (on ?l)))");
    for (i, g) in goal_on.iter().enumerate() {
        if *g == Some(false) {
            let _ = write!(s, " (not (on l{i}))");
        }
    }
    s.push_str(")))");
    s
}

#[test]
fn toggling_conditional_effects_and_quantified_goals() {
    for seed in 0..6u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, m) = (7, 5);
        let on: Vec<bool> = (0..n).map(|_| rng.random_bool(0.5)).collect();
        let working: Vec<bool> = (0..m).map(|_| rng.random_bool(0.6)).collect();
        let wiring: Vec<(usize, usize)> = (0..n)
            .flat_map(|l| {
                let a = rng.random_range(0..m);
                let b = rng.random_range(0..m);
                [(a, l), (b, l)]
            })
            .collect();
        let goal_on: Vec<Option<bool>> = (0..n)
            .map(|_| match rng.random_range(0..3) {
                0 => None,
                1 => Some(true),
                _ => Some(false),
            })
            .collect();
        // Closed form: each light in the wrong state needs one toggle, possible iff one of its
        // switches works; toggling twice never helps.
        let mut expected = Some(0.0);
        for (l, (goal, &now)) in goal_on.iter().zip(&on).enumerate() {
            let wrong = goal.is_some_and(|g| g != now);
            if wrong {
                let usable = wiring.iter().any(|&(s, x)| x == l && working[s]);
                expected = if usable {
                    expected.map(|c| c + 1.0)
                } else {
                    None
                };
            }
        }
        let p = lights_problem(&on, &wiring, &working, &goal_on);
        for opts in all_configs() {
            let c = solve(LIGHTS, &p, &opts);
            if matches!(opts.algorithm, Algorithm::Astar) {
                assert_eq!(c, expected, "seed {seed} {opts:?}");
            } else {
                assert_eq!(c.is_some(), expected.is_some(), "seed {seed} {opts:?}");
                if let (Some(c), Some(e)) = (c, expected) {
                    assert!(c >= e);
                }
            }
        }
    }
}

#[test]
fn stream_output_equal_to_a_known_object_is_that_object_with_the_output_type() {
    use tamp_stream::algorithms::{solve_focused, solve_incremental, TampProblem};
    use tamp_stream::stream::{StreamRegistry, Value};
    // `home` is declared a `place`; the stream's typed output `?y - spot` returns home's value,
    // so home must become a spot for `go` (typed over spots) to reach it.
    let domain = "(define (domain typed-out) (:requirements :strips :typing)
      (:types place spot)
      (:predicates (at ?x - spot) (link ?x - spot ?y - spot) (seed ?x - spot) (final ?x)
        (done))
      (:action go :parameters (?x - spot ?y - spot) :precondition (and (at ?x) (link ?x ?y))
        :effect (and (at ?y) (not (at ?x))))
      (:action arrive :parameters (?x - spot) :precondition (and (at ?x) (final ?x))
        :effect (done)))";
    let streams = "(define (stream typed-out)
      (:stream next :inputs (?x - spot) :domain (seed ?x) :outputs (?y - spot)
        :certified (link ?x ?y)))";
    let problem = "(define (problem t) (:domain typed-out) (:objects s0 - spot home - place)
      (:init (seed s0) (at s0) (final home)) (:goal (done)))";
    let p = TampProblem::parse(domain, streams, problem).unwrap();
    let mut reg = StreamRegistry::new();
    reg.function("next", |_| Some(vec![Value::sym("home")]));
    let inc = solve_incremental(&p, &reg, &Default::default()).unwrap();
    let foc = solve_focused(&p, &reg, &Default::default()).unwrap();
    for sol in [inc, foc] {
        let plan = sol.plan().expect("solved");
        assert_eq!(plan.steps[0].step.to_string(), "(go s0 home)");
        sol.validate(&p).unwrap();
    }
}

#[test]
fn focused_unsolvability_by_relaxation_needs_the_fresh_outputs_promise() {
    use tamp_stream::algorithms::{solve_focused, FocusedOptions, TampProblem};
    use tamp_stream::search::Limit;
    use tamp_stream::stream::{StreamRegistry, Value};
    // Nothing makes `blessed` true, so no plan exists; the sampler never runs dry (each call
    // draws a new point one step from the origin, so the optimistic problem is complete at
    // level 1).
    let domain = "(define (domain walk) (:requirements :strips :existential-preconditions)
      (:predicates (origin ?x) (link ?x ?y) (at ?x) (blessed ?x) (done))
      (:action go :parameters (?x ?y) :precondition (and (link ?x ?y) (at ?x))
        :effect (and (at ?y) (not (at ?x))))
      (:action finish :parameters (?x) :precondition (and (at ?x) (blessed ?x)) :effect (done)))";
    let streams = "(define (stream walk)
      (:stream step :inputs (?x) :domain (origin ?x) :outputs (?y)
        :certified (link ?x ?y)))";
    let problem = "(define (problem w) (:domain walk) (:objects p0)
      (:init (origin p0) (at p0)) (:goal (done)))";
    let mut p = TampProblem::parse(domain, streams, problem).unwrap();
    p.set_value("p0", Value::real([0.0])).unwrap();
    let mut reg = StreamRegistry::new();
    reg.sampler("step", |_, rng| {
        Some(vec![Value::real([rng.random_range(-1.0..1.0)])])
    });
    let default = solve_focused(
        &p,
        &reg,
        &FocusedOptions {
            max_evaluations: 40,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(default.outcome, Outcome::LimitReached(Limit::Iterations));
    let promised = solve_focused(
        &p,
        &reg,
        &FocusedOptions {
            fresh_outputs: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(promised.outcome, Outcome::Unsolvable);
    assert_eq!(promised.stats.evaluations, 0);
}

#[test]
fn universal_preconditions_over_disjunctions_fall_back_to_axioms() {
    use tamp_stream::domains::classic::{briefcase_problem, BRIEFCASE};
    use tamp_stream::error::{Error, ModelError};
    // `finish` needs (forall o: not in o) or (forall o: in o -> at o home): 2^n + 1 DNF
    // clauses. Up to n = 11 they are expanded; from n = 12 (4097 clauses) the quantifiers are
    // compiled into auxiliary derived predicates instead. Optimal plans put the ceil(n/2)
    // office-bound objects in, move, and finish.
    for n in [5usize, 6, 12] {
        let c = solve(BRIEFCASE, &briefcase_problem(n), &SearchOptions::optimal());
        assert_eq!(c, Some((n.div_ceil(2) + 2) as f64), "n = {n}");
        let g = solve(BRIEFCASE, &briefcase_problem(n), &SearchOptions::default());
        assert!(g.is_some_and(|g| g >= (n.div_ceil(2) + 2) as f64));
    }
    let task = PddlTask::parse(BRIEFCASE, &briefcase_problem(12)).unwrap();
    let t = task.ground(&Default::default()).unwrap();
    assert!(
        t.axioms.rules.len() >= 2,
        "auxiliary axioms for the two quantifiers"
    );
    // Thirteen independent binary disjunctions (8192 clauses, no quantifier to compile) are
    // still a clear error naming the action, not a hang.
    let mut pre = String::new();
    let mut preds = String::new();
    for i in 0..13 {
        let _ = write!(pre, " (or (p{i}) (q{i}))");
        let _ = write!(preds, " (p{i}) (q{i})");
    }
    let domain = format!(
        "(define (domain wide) (:requirements :adl) (:predicates (done){preds})
          (:action go :precondition (and{pre}) :effect (done)))"
    );
    let problem = "(define (problem w) (:domain wide) (:goal (done)))";
    let task = PddlTask::parse(&domain, problem).unwrap();
    match task.solve(&SearchOptions::default()) {
        Err(Error::Model(ModelError::TooLarge { name, limit, .. })) => {
            assert_eq!((name.as_str(), limit), ("go", 4096));
        }
        other => panic!("expected TooLarge, got {other:?}"),
    }
}
