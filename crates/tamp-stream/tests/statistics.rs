//! Stream statistics and declared overheads steer the order in which the focused algorithm
//! evaluates the instances of a plan skeleton (Simon & Kadane's order for a conjunction of
//! independent tests: smallest overhead / P(failure) first, with P estimated from the counts).

use std::sync::{Arc, Mutex};
use tamp_stream::algorithms::{solve_focused, FocusedOptions, TampProblem};
use tamp_stream::stream::{StreamRegistry, Value};

const DOMAIN: &str = "(define (domain two-tests) (:requirements :strips)
  (:predicates (origin ?o) (sample ?o ?x) (a-ok ?x) (b-ok ?x) (done))
  (:action commit :parameters (?o ?x)
    :precondition (and (sample ?o ?x) (a-ok ?x) (b-ok ?x)) :effect (done)))";
const STREAMS: &str = "(define (stream two-tests)
  (:stream sample-x :inputs (?o) :domain (origin ?o) :outputs (?x) :certified (sample ?o ?x))
  (:stream test-a :inputs (?o ?x) :domain (sample ?o ?x) :certified (a-ok ?x))
  (:stream test-b :inputs (?o ?x) :domain (sample ?o ?x) :certified (b-ok ?x)))";
const PROBLEM: &str =
    "(define (problem p) (:domain two-tests) (:objects o) (:init (origin o)) (:goal (done)))";

/// Runs the focused algorithm with samples x = 1, 2, 3, ...; test-a always holds, test-b
/// only for x >= 4. Returns the tests' calls in order, such as "b3".
fn run(b_overhead: Option<f64>) -> Vec<String> {
    let p = TampProblem::parse(DOMAIN, STREAMS, PROBLEM).unwrap();
    let log = Arc::new(Mutex::new(Vec::new()));
    let next = Arc::new(Mutex::new(0.0));
    let mut reg = StreamRegistry::new();
    reg.sampler("sample-x", move |_, _| {
        let mut n = next.lock().unwrap();
        *n += 1.0;
        Some(vec![Value::real([*n])])
    });
    let l = log.clone();
    reg.test("test-a", move |x| {
        let v = x[1].as_real().unwrap()[0];
        l.lock().unwrap().push(format!("a{v}"));
        true
    });
    let l = log.clone();
    reg.test("test-b", move |x| {
        let v = x[1].as_real().unwrap()[0];
        l.lock().unwrap().push(format!("b{v}"));
        v >= 4.0
    });
    if let Some(o) = b_overhead {
        reg.overhead("test-b", o);
    }
    let sol = solve_focused(&p, &reg, &FocusedOptions::default()).unwrap();
    sol.validate(&p).unwrap();
    let x = sol.plan().unwrap().steps[0].values[1].as_real().unwrap()[0];
    assert_eq!(x, 4.0);
    let calls = log.lock().unwrap().clone();
    calls
}

#[test]
fn failure_statistics_move_the_failing_test_first() {
    // First skeleton: no statistics, equal overheads, declaration order: a1 then b1 (fails).
    // Then test-a's estimate is 2/3, test-b's 1/3, so b (key 1.5) goes before a (key 3) and a
    // is only called once b has passed.
    assert_eq!(run(None), ["a1", "b1", "b2", "b3", "b4", "a4"]);
}

#[test]
fn declared_overhead_keeps_an_expensive_test_last() {
    // test-b declared 10x as expensive: 10 / (1 - P_b) stays above 1 / (1 - P_a) for these
    // counts, so the cheap test always goes first.
    assert_eq!(
        run(Some(10.0)),
        ["a1", "b1", "a2", "b2", "a3", "b3", "a4", "b4"]
    );
}
