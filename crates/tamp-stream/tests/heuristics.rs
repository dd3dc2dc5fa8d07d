//! Heuristic values against hand-computed closed forms on small tasks.

use tamp_stream::planner::PddlTask;
use tamp_stream::search::{Heuristic, HeuristicKind};

/// From the empty state: `make-p` gives p; `g1` and `g2` each need p; `g3` needs g1 and g2.
/// Costs with the metric: make-p 2, to-g1 3, to-g2 5, to-g3 1.
const DOMAIN: &str = "(define (domain h) (:requirements :strips :action-costs)
  (:predicates (p) (g1) (g2) (g3))
  (:functions (total-cost))
  (:action make-p :effect (and (p) (increase (total-cost) 2)))
  (:action to-g1 :precondition (p) :effect (and (g1) (increase (total-cost) 3)))
  (:action to-g2 :precondition (p) :effect (and (g2) (increase (total-cost) 5)))
  (:action to-g3 :precondition (and (g1) (g2)) :effect (and (g3) (increase (total-cost) 1))))";

fn value(goal: &str, kind: HeuristicKind, metric: bool) -> Option<f64> {
    let metric = if metric {
        "(:metric minimize (total-cost))"
    } else {
        ""
    };
    let problem = format!("(define (problem h1) (:domain h) (:init) (:goal {goal}) {metric})");
    let task = PddlTask::parse(DOMAIN, &problem).unwrap();
    let t = task.ground(&Default::default()).unwrap();
    let mut h = Heuristic::new(&t, kind, false);
    let mut helpful = Vec::new();
    let v = h.eval(&t, &t.init, Some(&mut helpful));
    if kind == HeuristicKind::FF && v.is_some_and(|v| v > 0.0) {
        // The only applicable action of the relaxed plan is make-p.
        assert_eq!(helpful.len(), 1);
        assert_eq!(task.step(&t, helpful[0]).action, "make-p");
    }
    v
}

#[test]
fn closed_form_values() {
    // goal g1 and g2: h_max = max(2+3, 2+5) = 7; h_add = (2+3) + (2+5) = 12;
    // h_FF = cost of {make-p, to-g1, to-g2} = 10.
    assert_eq!(
        value("(and (g1) (g2))", HeuristicKind::Max, true),
        Some(7.0)
    );
    assert_eq!(
        value("(and (g1) (g2))", HeuristicKind::Add, true),
        Some(12.0)
    );
    assert_eq!(
        value("(and (g1) (g2))", HeuristicKind::FF, true),
        Some(10.0)
    );
    // goal g3: h_max = max(5, 7) + 1 = 8; h_add = (5 + 7) + 1 = 13; h_FF = 11.
    assert_eq!(value("(g3)", HeuristicKind::Max, true), Some(8.0));
    assert_eq!(value("(g3)", HeuristicKind::Add, true), Some(13.0));
    assert_eq!(value("(g3)", HeuristicKind::FF, true), Some(11.0));
    // Without a metric every action costs 1: h_max 3, h_add 5, h_FF 4 for g3.
    assert_eq!(value("(g3)", HeuristicKind::Max, false), Some(3.0));
    assert_eq!(value("(g3)", HeuristicKind::Add, false), Some(5.0));
    assert_eq!(value("(g3)", HeuristicKind::FF, false), Some(4.0));
    // Goal already true.
    assert_eq!(value("(and)", HeuristicKind::FF, false), Some(0.0));
}

#[test]
fn dead_ends_are_infinite() {
    // `waste` consumes a, which `make-c` needs and nothing restores.
    let domain = "(define (domain d) (:predicates (a) (c))
      (:action waste :precondition (a) :effect (not (a)))
      (:action make-c :precondition (a) :effect (c)))";
    let problem = "(define (problem p) (:domain d) (:init (a)) (:goal (c)))";
    let task = PddlTask::parse(domain, problem).unwrap();
    let t = task.ground(&Default::default()).unwrap();
    assert!(t.goal_reachable);
    let waste = (0..t.actions.len())
        .find(|&a| task.step(&t, a as u32).action == "waste")
        .unwrap();
    let (mut after, mut scratch) = (Vec::new(), Vec::new());
    t.apply(&t.init, waste, &mut after, &mut scratch);
    for kind in [HeuristicKind::Max, HeuristicKind::Add, HeuristicKind::FF] {
        let mut h = Heuristic::new(&t, kind, false);
        assert_eq!(h.eval(&t, &t.init, None), Some(1.0));
        assert_eq!(h.eval(&t, &after, None), None, "{kind:?}");
    }
}
