//! Every kind of bad input gives a clear error (with line and column where it comes from a
//! file) or a clear result, never a panic or a hang.

use std::time::Duration;
use tamp_stream::algorithms::{
    solve_focused, solve_incremental, FocusedOptions, IncrementalOptions, TampProblem,
};
use tamp_stream::error::{Error, ModelError, StreamError};
use tamp_stream::pddl::Pos;
use tamp_stream::planner::{Outcome, PddlTask};
use tamp_stream::search::{Limit, SearchOptions};
use tamp_stream::stream::{Batch, PlanContext, StreamFn, StreamInstance, StreamRegistry, Value};

const DOMAIN: &str = "(define (domain d)
  (:requirements :strips :typing)
  (:types thing)
  (:predicates (p ?x - thing) (q ?x - thing))
  (:action a :parameters (?x - thing) :precondition (p ?x) :effect (q ?x)))";
const PROBLEM: &str =
    "(define (problem pr) (:domain d) (:objects o - thing) (:init (p o)) (:goal (q o)))";

fn parse_err(domain: &str, problem: &str) -> Error {
    PddlTask::parse(domain, problem).expect_err("must be rejected")
}

fn pos(line: u32, col: u32) -> Pos {
    Pos { line, col }
}

#[test]
fn sanity_the_good_files_solve() {
    let t = PddlTask::parse(DOMAIN, PROBLEM).unwrap();
    assert!(t
        .solve(&SearchOptions::default())
        .unwrap()
        .outcome
        .plan()
        .is_some());
}

#[test]
fn syntax_errors_have_line_and_column() {
    let e = parse_err("(define (domain d)\n  (:predicates (p ?x)\n", PROBLEM);
    match e {
        Error::Parse(p) => {
            // The innermost unclosed list is `(:predicates` on line 2.
            assert_eq!(p.pos, pos(2, 3), "{p}");
            assert!(p.to_string().starts_with("line 2, column 3:"));
        }
        other => panic!("{other}"),
    }
    let e = parse_err("(define (domain d))\n)", PROBLEM);
    assert!(
        matches!(e, Error::Parse(ref p) if p.pos == pos(2, 1)),
        "{e}"
    );
    let e = parse_err("(define (domain d)\n   (:predikates (p)))", PROBLEM);
    assert!(
        matches!(e, Error::Parse(ref p) if p.pos == pos(2, 4) && p.message.contains(":predikates")),
        "{e}"
    );
    let e = parse_err(
        "(define (domain d) (:predicates (p))\n (:action a :parameters () :precondition (p)))",
        PROBLEM,
    );
    assert!(
        matches!(e, Error::Parse(ref p) if p.pos == pos(2, 2) && p.message.contains("no :effect")),
        "{e}"
    );
    let e = parse_err(
        "(define (domain d) (:predicates (p))\n (:action a :precondition (< 1 2) :effect (p)))",
        PROBLEM,
    );
    assert!(
        matches!(e, Error::Parse(ref p) if p.pos == pos(2, 27) && p.message.contains("numeric")),
        "{e}"
    );
    let e = parse_err("(define (domain d) (:predicates (p ?x - )))", PROBLEM);
    assert!(
        matches!(e, Error::Parse(ref p) if p.message.contains("type after '-'")),
        "{e}"
    );
    let e = parse_err(DOMAIN, "(define (problem pr) (:domain d) (:init (p o)))");
    assert!(
        matches!(e, Error::Parse(ref p) if p.message.contains("no (:goal")),
        "{e}"
    );
}

#[test]
fn undefined_names_and_arity() {
    let undefined_pred = DOMAIN.replace(":precondition (p ?x)", ":precondition (r ?x)");
    match parse_err(&undefined_pred, PROBLEM) {
        Error::Model(ModelError::UndefinedPredicate { name, pos: at }) => {
            assert_eq!(name, "r");
            assert_eq!(at, pos(5, 53));
        }
        other => panic!("{other}"),
    }
    let undefined_type =
        DOMAIN.replace("(?x - thing) :precondition", "(?x - widget) :precondition");
    assert!(
        matches!(parse_err(&undefined_type, PROBLEM), Error::Model(ModelError::UndefinedType { ref name, .. }) if name == "widget")
    );
    let arity = DOMAIN.replace(":effect (q ?x)", ":effect (q ?x ?x)");
    assert!(matches!(
        parse_err(&arity, PROBLEM),
        Error::Model(ModelError::ArityMismatch { ref name, expected: 1, got: 2, .. }) if name == "q"
    ));
    let unbound = DOMAIN.replace(":effect (q ?x)", ":effect (q ?y)");
    assert!(
        matches!(parse_err(&unbound, PROBLEM), Error::Model(ModelError::UnboundVariable { ref name, .. }) if name == "?y")
    );
    let bad_obj = PROBLEM.replace("(:init (p o))", "(:init (p z))");
    assert!(
        matches!(parse_err(DOMAIN, &bad_obj), Error::Model(ModelError::UndefinedObject { ref name, .. }) if name == "z")
    );
    let bad_arity_init = PROBLEM.replace("(:init (p o))", "(:init (p o o))");
    assert!(matches!(
        parse_err(DOMAIN, &bad_arity_init),
        Error::Model(ModelError::ArityMismatch { .. })
    ));
    let other_domain = PROBLEM.replace("(:domain d)", "(:domain e)");
    assert!(matches!(
        parse_err(DOMAIN, &other_domain),
        Error::Model(ModelError::DomainMismatch { .. })
    ));
    let dup = DOMAIN.replace("(q ?x - thing))", "(q ?x - thing) (p ?y))");
    assert!(matches!(
        parse_err(&dup, PROBLEM),
        Error::Model(ModelError::Duplicate {
            what: "predicate",
            ..
        })
    ));
    let wrong_type = PROBLEM.replace("o - thing", "o");
    assert!(matches!(
        parse_err(DOMAIN, &wrong_type),
        Error::Model(ModelError::TypeMismatch { .. })
    ));
}

#[test]
fn unsupported_and_ill_formed_models() {
    let durative = DOMAIN.replace(":strips :typing", ":strips :durative-actions");
    assert!(matches!(
        parse_err(&durative, PROBLEM),
        Error::Model(ModelError::Unsupported { .. })
    ));
    let cyclic = DOMAIN.replace("(:types thing)", "(:types thing - widget widget - thing)");
    assert!(matches!(
        parse_err(&cyclic, PROBLEM),
        Error::Model(ModelError::CyclicType { .. })
    ));
    let derived_effect = "(define (domain d) (:requirements :derived-predicates)
      (:predicates (p) (q)) (:derived (q) (p)) (:action a :effect (q)))";
    let pr = "(define (problem pr) (:domain d) (:goal (q)))";
    assert!(matches!(
        parse_err(derived_effect, pr),
        Error::Model(ModelError::DerivedMisused { .. })
    ));
    let negative_cost = "(define (domain d) (:requirements :action-costs) (:predicates (p))
      (:functions (total-cost)) (:action a :effect (and (p) (increase (total-cost) -1))))";
    let pr = "(define (problem pr) (:domain d) (:goal (p)) (:metric minimize (total-cost)))";
    assert!(matches!(
        parse_err(negative_cost, pr),
        Error::Model(ModelError::BadNumber { .. })
    ));
    // p <- not q, q <- not p: no stratification exists; grounding reports it.
    let unstratified = "(define (domain d) (:requirements :derived-predicates)
      (:predicates (p) (q) (r)) (:derived (p) (not (q))) (:derived (q) (not (p)))
      (:action a :precondition (p) :effect (r)))";
    let pr = "(define (problem pr) (:domain d) (:goal (r)))";
    let t = PddlTask::parse(unstratified, pr).unwrap();
    assert!(matches!(
        t.solve(&SearchOptions::default()),
        Err(Error::Model(ModelError::NotStratifiable { .. }))
    ));
}

// ---------------------------------------------------------------------------------------------
// Streams.

const LINE_DOMAIN: &str = "(define (domain line) (:requirements :strips :existential-preconditions)
  (:predicates (point ?x) (link ?x ?y) (at ?x) (good ?x) (visited ?x) (spare ?x))
  (:action go :parameters (?x ?y) :precondition (and (link ?x ?y) (at ?x)) :effect (and (at ?y) (not (at ?x))))
  (:action mark :parameters (?x) :precondition (and (at ?x) (good ?x)) :effect (visited ?x)))";
const LINE_STREAMS: &str = "(define (stream line)
  (:stream next-point :inputs (?x) :domain (point ?x) :outputs (?y) :certified (and (point ?y) (link ?x ?y)))
  (:stream test-good :inputs (?x) :domain (point ?x) :certified (good ?x)))";
const LINE_PROBLEM: &str =
    "(define (problem l) (:domain line) (:objects p0) (:init (point p0) (at p0))
  (:goal (exists (?x) (visited ?x))))";

fn line_problem(streams: &str) -> Result<TampProblem, Error> {
    let mut p = TampProblem::parse(LINE_DOMAIN, streams, LINE_PROBLEM)?;
    p.set_value("p0", Value::real([0.0]))?;
    Ok(p)
}

/// next-point yields x + 1 up to 3 (then it is exhausted); test-good holds for x >= `good`.
fn line_registry(good: f64) -> StreamRegistry {
    let mut reg = StreamRegistry::new();
    reg.function("next-point", |x| {
        let v = x[0].as_real()?[0];
        (v < 3.0).then(|| vec![Value::real([v + 1.0])])
    });
    reg.test("test-good", move |x| {
        x[0].as_real().is_some_and(|v| v[0] >= good)
    });
    reg
}

#[test]
fn stream_declaration_errors() {
    let unused = LINE_STREAMS.replace(
        "(and (point ?y) (link ?x ?y))",
        "(and (point ?y) (link ?x ?y) (spare ?y))",
    );
    match line_problem(&unused).unwrap_err() {
        Error::Model(ModelError::UnusedCertified {
            stream, predicate, ..
        }) => {
            assert_eq!(
                (stream.as_str(), predicate.as_str()),
                ("next-point", "spare")
            );
        }
        other => panic!("{other}"),
    }
    let fluent = LINE_STREAMS.replace(":certified (good ?x)", ":certified (at ?x)");
    assert!(matches!(
        line_problem(&fluent).unwrap_err(),
        Error::Model(ModelError::CertifiedFluent { .. })
    ));
    let undefined = LINE_STREAMS.replace(
        ":domain (point ?x) :outputs",
        ":domain (pointy ?x) :outputs",
    );
    assert!(matches!(
        line_problem(&undefined).unwrap_err(),
        Error::Model(ModelError::UndefinedPredicate { .. })
    ));
    let arity = LINE_STREAMS.replace("(link ?x ?y))", "(link ?x))");
    assert!(matches!(
        line_problem(&arity).unwrap_err(),
        Error::Model(ModelError::ArityMismatch { .. })
    ));
    let free_input = LINE_STREAMS.replace(
        ":inputs (?x) :domain (point ?x) :certified",
        ":inputs (?x ?z) :domain (point ?x) :certified",
    );
    assert!(matches!(
        line_problem(&free_input).unwrap_err(),
        Error::Model(ModelError::UnboundVariable { .. })
    ));
    let unknown_var = LINE_STREAMS.replace("(link ?x ?y)", "(link ?x ?w)");
    assert!(matches!(
        line_problem(&unknown_var).unwrap_err(),
        Error::Model(ModelError::UnboundVariable { .. })
    ));
    let syntax = LINE_STREAMS.replace(":outputs (?y)", ":outputs ?y");
    assert!(matches!(
        line_problem(&syntax).unwrap_err(),
        Error::Parse(_)
    ));
}

#[test]
fn registry_must_match_declarations() {
    let p = line_problem(LINE_STREAMS).unwrap();
    let mut reg = StreamRegistry::new();
    reg.test("test-good", |_| true);
    let err = solve_focused(&p, &reg, &FocusedOptions::default()).unwrap_err();
    assert_eq!(
        err,
        Error::Stream(StreamError::NotRegistered {
            name: "next-point".into()
        })
    );
    let mut reg = line_registry(2.0);
    reg.test("test-extra", |_| true);
    let err = solve_incremental(&p, &reg, &IncrementalOptions::default()).unwrap_err();
    assert_eq!(
        err,
        Error::Stream(StreamError::NotDeclared {
            name: "test-extra".into()
        })
    );
}

#[test]
fn misbehaving_streams_are_errors_not_panics() {
    let p = line_problem(LINE_STREAMS).unwrap();
    let mut panicking = line_registry(2.0);
    panicking.function("next-point", |_| panic!("boom in a user stream"));
    for err in [
        solve_focused(&p, &panicking, &FocusedOptions::default()).unwrap_err(),
        solve_incremental(&p, &panicking, &IncrementalOptions::default()).unwrap_err(),
    ] {
        match err {
            Error::Stream(StreamError::Panicked {
                stream, message, ..
            }) => {
                assert_eq!(stream, "next-point");
                assert!(message.contains("boom"));
            }
            other => panic!("{other}"),
        }
    }
    let mut arity = line_registry(2.0);
    arity.function("next-point", |_| {
        Some(vec![Value::real([1.0]), Value::real([2.0])])
    });
    assert_eq!(
        solve_focused(&p, &arity, &FocusedOptions::default()).unwrap_err(),
        Error::Stream(StreamError::WrongArity {
            stream: "next-point".into(),
            expected: 1,
            got: 2
        })
    );
    let mut nan = line_registry(2.0);
    nan.function("next-point", |_| Some(vec![Value::real([f64::NAN])]));
    assert!(matches!(
        solve_incremental(&p, &nan, &IncrementalOptions::default()).unwrap_err(),
        Error::Stream(StreamError::NonFinite { .. })
    ));
    // A test's tuple must be empty.
    let mut bad_test = line_registry(2.0);
    bad_test.function("test-good", |_| Some(vec![Value::real([1.0])]));
    assert!(matches!(
        solve_incremental(&p, &bad_test, &IncrementalOptions::default()).unwrap_err(),
        Error::Stream(StreamError::WrongArity { expected: 0, .. })
    ));
    // Bad values bound to objects.
    let mut p2 = line_problem(LINE_STREAMS).unwrap();
    assert!(p2.set_value("p0", Value::real([f64::INFINITY])).is_err());
    assert!(matches!(
        p2.set_value("nowhere", Value::real([0.0])),
        Err(Error::Model(ModelError::UndefinedObject { .. }))
    ));
}

#[test]
fn solvable_and_unsolvable_with_finite_streams() {
    let p = line_problem(LINE_STREAMS).unwrap();
    // Solvable: walk to x = 2 and mark it.
    for sol in [
        solve_incremental(&p, &line_registry(2.0), &IncrementalOptions::default()).unwrap(),
        solve_focused(&p, &line_registry(2.0), &FocusedOptions::default()).unwrap(),
    ] {
        sol.validate(&p).unwrap();
        assert_eq!(sol.plan().unwrap().action_names(), ["go", "go", "mark"]);
    }
    // No point is good and the streams run dry: both algorithms prove it.
    let never = line_registry(10.0);
    let inc = solve_incremental(&p, &never, &IncrementalOptions::default()).unwrap();
    assert_eq!(inc.outcome, Outcome::Unsolvable);
    let foc = solve_focused(&p, &never, &FocusedOptions::default()).unwrap();
    assert_eq!(foc.outcome, Outcome::Unsolvable);
    assert_eq!(
        foc.stats.streams[0].1.calls, 4,
        "next-point called for x = 0, 1, 2, 3"
    );
}

/// A sampler that never yields anything and is never exhausted.
struct Hopeless;
struct HopelessInstance;
impl StreamInstance for HopelessInstance {
    fn next_batch(&mut self, _: &PlanContext) -> Batch {
        Batch::none()
    }
}
impl StreamFn for Hopeless {
    fn instantiate(&self, _: &[Value], _: u64) -> Box<dyn StreamInstance> {
        Box::new(HopelessInstance)
    }
}

#[test]
fn infinite_failing_streams_stop_at_the_limits() {
    let p = line_problem(LINE_STREAMS).unwrap();
    let mut reg = line_registry(2.0);
    reg.stream("next-point", Hopeless);
    let inc = solve_incremental(
        &p,
        &reg,
        &IncrementalOptions {
            max_iterations: 50,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(inc.outcome, Outcome::LimitReached(Limit::Iterations));
    let foc = solve_focused(
        &p,
        &reg,
        &FocusedOptions {
            max_evaluations: 200,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(foc.outcome, Outcome::LimitReached(Limit::Iterations));
    let timed = solve_focused(
        &p,
        &reg,
        &FocusedOptions {
            time_limit: Some(Duration::from_millis(50)),
            max_evaluations: u64::MAX,
            max_iterations: u32::MAX,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(timed.outcome, Outcome::LimitReached(Limit::Time));
    assert!(timed.outcome.describe().contains("time limit"));
}

#[test]
fn bad_cost_functions_are_errors() {
    let domain = "(define (domain c) (:requirements :strips :action-costs)
      (:predicates (pt ?x) (at ?x) (edge ?x ?y))
      (:functions (dist ?x ?y) (total-cost))
      (:action go :parameters (?x ?y) :precondition (and (edge ?x ?y) (at ?x))
        :effect (and (at ?y) (not (at ?x)) (increase (total-cost) (dist ?x ?y)))))";
    let streams = "(define (stream c) (:function (dist ?x ?y) (and (pt ?x) (pt ?y))))";
    let problem =
        "(define (problem c) (:domain c) (:objects a b) (:init (pt a) (pt b) (at a) (edge a b))
      (:goal (at b)) (:metric minimize (total-cost)))";
    let p = TampProblem::parse(domain, streams, problem).unwrap();
    let mut reg = StreamRegistry::new();
    reg.cost("dist", 0.0, |_| Some(-2.0));
    assert!(matches!(
        solve_focused(&p, &reg, &FocusedOptions::default()).unwrap_err(),
        Error::Stream(StreamError::BadCost { value, .. }) if value == -2.0
    ));
    let mut reg = StreamRegistry::new();
    reg.cost("dist", 0.0, |_| Some(2.5));
    let sol = solve_incremental(&p, &reg, &IncrementalOptions::default()).unwrap();
    assert_eq!(sol.plan().unwrap().cost, 2.5);
    assert_eq!(sol.validate(&p).unwrap().cost, 2.5);
}
