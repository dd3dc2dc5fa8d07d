//! Random small ADL tasks (negative and disjunctive preconditions, existential and universal
//! quantifiers, conditional and quantified effects, a derived predicate, equality) solved by
//! the planner and, independently, by an exhaustive breadth-first search whose successor
//! function is the validator's simulation of the PDDL semantics. Optimal costs, solvability and
//! "proved unsolvable" must agree.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeSet, VecDeque};
use std::fmt::Write;
use tamp_stream::ground::{ground, GroundOptions, StaticCosts};
use tamp_stream::normalize::normalize_with_axioms;
use tamp_stream::pddl::ast::{Domain, Formula, InitItem, Term};
use tamp_stream::planner::{Outcome, PddlTask};
use tamp_stream::search::{search, Algorithm, HeuristicKind, SearchOptions, SearchStatus};
use tamp_stream::validate::{simulate_plan, validate_plan, PlanStep, StrAtom, ValidationInput};

const OBJECTS: [&str; 2] = ["o1", "o2"];

/// A random literal over the variables `vars` (or objects), negated with probability 0.35.
fn literal(rng: &mut ChaCha8Rng, vars: &[&str], fluent_only: bool) -> String {
    let preds: &[&str] = if fluent_only {
        &["a", "b", "r"]
    } else {
        &["a", "b", "r", "s", "d"]
    };
    let p = preds[rng.random_range(0..preds.len())];
    let arg = |rng: &mut ChaCha8Rng| vars[rng.random_range(0..vars.len())].to_string();
    let atom = if p == "r" {
        format!("(r {} {})", arg(rng), arg(rng))
    } else {
        format!("({p} {})", arg(rng))
    };
    if rng.random_bool(0.35) {
        format!("(not {atom})")
    } else {
        atom
    }
}

fn random_task(seed: u64) -> (String, String) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut d = String::from(
        "(define (domain rnd) (:requirements :adl :derived-predicates)
  (:predicates (a ?x) (b ?x) (r ?x ?y) (s ?x) (d ?x))\n",
    );
    // The derived predicate: one or two rules from templates.
    let rules = [
        "(:derived (d ?x) (and (a ?x) (not (b ?x))))",
        "(:derived (d ?x) (exists (?y) (and (r ?x ?y) (s ?y))))",
        "(:derived (d ?x) (forall (?y) (imply (r ?x ?y) (b ?y))))",
        "(:derived (d ?x) (or (s ?x) (and (b ?x) (r ?x ?x))))",
    ];
    let first = rng.random_range(0..rules.len());
    d.push_str(rules[first]);
    if rng.random_bool(0.4) {
        d.push_str(rules[(first + 1) % rules.len()]);
    }
    for i in 0..3 {
        let two = rng.random_bool(0.5);
        let vars: Vec<&str> = if two { vec!["?x", "?y"] } else { vec!["?x"] };
        let _ = write!(d, "\n  (:action act{i} :parameters ({})", vars.join(" "));
        let mut pre = vec![literal(&mut rng, &vars, false)];
        if rng.random_bool(0.5) {
            pre.push(literal(&mut rng, &vars, false));
        }
        if rng.random_bool(0.3) {
            pre.push(format!(
                "(or {} {})",
                literal(&mut rng, &vars, false),
                literal(&mut rng, &vars, false)
            ));
        }
        if rng.random_bool(0.2) {
            pre.push("(exists (?z) (and (r ?x ?z) (not (a ?z))))".to_string());
        }
        if rng.random_bool(0.15) {
            pre.push("(forall (?z) (imply (s ?z) (not (r ?z ?x))))".to_string());
        }
        if two && rng.random_bool(0.3) {
            pre.push("(not (= ?x ?y))".to_string());
        }
        let _ = write!(d, "\n    :precondition (and {})", pre.join(" "));
        let mut eff = Vec::new();
        for _ in 0..rng.random_range(1..=2) {
            eff.push(literal(&mut rng, &vars, true));
        }
        if rng.random_bool(0.4) {
            eff.push(format!(
                "(when {} {})",
                literal(&mut rng, &vars, false),
                literal(&mut rng, &vars, true)
            ));
        }
        if rng.random_bool(0.2) {
            eff.push("(forall (?z) (when (r ?x ?z) (not (b ?z))))".to_string());
        }
        let _ = write!(d, "\n    :effect (and {}))", eff.join(" "));
    }
    d.push(')');
    let mut p = String::from("(define (problem rp) (:domain rnd) (:objects o1 o2) (:init");
    for o in OBJECTS {
        for pred in ["a", "b", "s"] {
            if rng.random_bool(0.4) {
                let _ = write!(p, " ({pred} {o})");
            }
        }
        for o2 in OBJECTS {
            if rng.random_bool(0.3) {
                let _ = write!(p, " (r {o} {o2})");
            }
        }
    }
    let mut goal = vec![literal(&mut rng, &OBJECTS, false)];
    if rng.random_bool(0.6) {
        goal.push(literal(&mut rng, &OBJECTS, false));
    }
    let _ = write!(p, ") (:goal (and {})))", goal.join(" "));
    (d, p)
}

fn no_costs(_: &str, _: &[String]) -> Option<f64> {
    None
}

/// The validator's view of `state` (no costs).
fn input<'a>(
    domain: &'a Domain,
    objects: &'a [(String, Vec<String>)],
    goal: &'a Formula,
    state: &'a [StrAtom],
) -> ValidationInput<'a> {
    ValidationInput {
        domain,
        objects,
        init: state,
        goal,
        use_costs: false,
        function_value: &no_costs,
    }
}

/// Exhaustive breadth-first search with the validator as the model: the length of a shortest
/// plan, or `None` when no goal state is reachable.
fn bfs(task: &PddlTask) -> Option<usize> {
    let dom = &task.domain.ast;
    let objects: Vec<(String, Vec<String>)> = OBJECTS
        .iter()
        .map(|o| (o.to_string(), vec!["object".to_string()]))
        .collect();
    let init: Vec<StrAtom> = task
        .problem
        .ast
        .init
        .iter()
        .filter_map(|i| match i {
            InitItem::Atom(a) => Some((
                a.pred.clone(),
                a.args.iter().map(|t| Term::name(t).to_string()).collect(),
            )),
            InitItem::FuncValue(..) => None,
        })
        .collect();
    let goal = &task.problem.ast.goal;
    let mut steps = Vec::new();
    for a in &dom.actions {
        let n = a.params.len();
        for k in 0..OBJECTS.len().pow(n as u32) {
            let args = (0..n)
                .map(|j| OBJECTS[(k / OBJECTS.len().pow(j as u32)) % OBJECTS.len()].to_string())
                .collect();
            steps.push(PlanStep {
                action: a.name.clone(),
                args,
            });
        }
    }
    let mut start = init.clone();
    start.sort();
    let mut seen = BTreeSet::from([start.clone()]);
    let mut queue = VecDeque::from([(start, 0usize)]);
    while let Some((state, depth)) = queue.pop_front() {
        if validate_plan(&input(dom, &objects, goal, &state), &[]).is_ok() {
            return Some(depth);
        }
        for s in &steps {
            if let Ok((next, _)) =
                simulate_plan(&input(dom, &objects, goal, &state), std::slice::from_ref(s))
            {
                if seen.insert(next.clone()) {
                    queue.push_back((next, depth + 1));
                }
            }
        }
    }
    None
}

#[test]
fn planner_agrees_with_exhaustive_search_on_random_adl_tasks() {
    let mut unsolvable = 0;
    let mut nontrivial = 0;
    for seed in 0..500u64 {
        let (d, p) = random_task(seed);
        let task = PddlTask::parse(&d, &p).unwrap_or_else(|e| panic!("{e}\n{d}\n{p}"));
        let truth = bfs(&task);
        match truth {
            Some(0) => {}
            Some(_) => nontrivial += 1,
            None => unsolvable += 1,
        }
        let configs = [
            SearchOptions::optimal(),
            SearchOptions {
                heuristic: HeuristicKind::Blind,
                ..SearchOptions::optimal()
            },
            SearchOptions::default(),
            SearchOptions {
                lazy: true,
                ..SearchOptions::default()
            },
            SearchOptions {
                heuristic: HeuristicKind::Add,
                helpful_actions: false,
                ..SearchOptions::default()
            },
        ];
        // The same task with every universal quantifier compiled into an auxiliary axiom.
        let normal =
            normalize_with_axioms(&task.domain, &task.problem.universe, &task.problem.ast.goal)
                .unwrap();
        let ground_task = ground(
            &task.domain,
            &task.problem.universe,
            &task.problem.init,
            &normal,
            task.problem.use_costs,
            &mut StaticCosts(&task.problem.func_values),
            &GroundOptions::default(),
        )
        .unwrap();
        for opts in [
            SearchOptions::optimal(),
            SearchOptions {
                lazy: true,
                ..SearchOptions::default()
            },
        ] {
            match (search(&ground_task, &opts, None).status, truth) {
                (SearchStatus::Solved { actions, .. }, Some(len)) => {
                    let steps: Vec<PlanStep> = actions
                        .iter()
                        .map(|&a| task.step(&ground_task, a))
                        .collect();
                    task.validate(&steps)
                        .unwrap_or_else(|e| panic!("seed {seed} (axioms): {e}\n{d}\n{p}"));
                    if opts.algorithm == Algorithm::Astar {
                        assert_eq!(steps.len(), len, "seed {seed} (axioms)\n{d}\n{p}");
                    }
                }
                (SearchStatus::Unsolvable, None) => {}
                (other, truth) => {
                    panic!("seed {seed} (axioms): planner {other:?}, BFS {truth:?}\n{d}\n{p}")
                }
            }
        }
        for opts in configs {
            let sol = task.solve(&opts).expect("grounds");
            match (&sol.outcome, truth) {
                (Outcome::Solved(plan), Some(len)) => {
                    let report = task
                        .validate(&plan.steps)
                        .unwrap_or_else(|e| panic!("seed {seed}: {e}\n{d}\n{p}"));
                    assert_eq!(report.steps, plan.steps.len());
                    if opts.algorithm == Algorithm::Astar {
                        assert_eq!(plan.steps.len(), len, "seed {seed} {opts:?}\n{d}\n{p}");
                    } else {
                        assert!(plan.steps.len() >= len);
                    }
                }
                (Outcome::Unsolvable, None) => {}
                (other, truth) => {
                    panic!("seed {seed} {opts:?}: planner {other:?}, BFS {truth:?}\n{d}\n{p}")
                }
            }
        }
    }
    // The generator must produce a real mix, or the test proves little.
    eprintln!("{nontrivial} tasks need a plan, {unsolvable} are unsolvable, of 500");
    assert!(nontrivial >= 40, "{nontrivial} tasks need a plan");
    assert!(unsolvable >= 40, "{unsolvable} unsolvable tasks");
}
