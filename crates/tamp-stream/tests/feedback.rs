//! The learned-sampler hook: a sampler plugged in through `LearnedSamplerStream` is told
//! (through `reject_last`) every time the planner asks it for another sample, and raw stream
//! instances receive the outputs that failed downstream.

use std::sync::{Arc, Mutex};
use tamp_stream::algorithms::{solve_focused, FocusedOptions, TampProblem};
use tamp_stream::stream::{
    Batch, Feedback, LearnedSamplerStream, ParamSampler, PlanContext, StreamFn, StreamInstance,
    StreamRegistry, Value,
};

const DOMAIN: &str = "(define (domain pick-x) (:requirements :strips)
  (:predicates (origin ?o) (sample ?o ?x) (good ?x) (done))
  (:action commit :parameters (?o ?x) :precondition (and (sample ?o ?x) (good ?x)) :effect (done)))";
const STREAMS: &str = "(define (stream pick-x)
  (:stream sample-x :inputs (?o) :domain (origin ?o) :outputs (?x) :certified (sample ?o ?x))
  (:stream test-good :inputs (?o ?x) :domain (sample ?o ?x) :certified (good ?x)))";
const PROBLEM: &str =
    "(define (problem p) (:domain pick-x) (:objects o) (:init (origin o)) (:goal (done)))";

#[derive(Default)]
struct Log {
    drawn: Vec<f64>,
    rejected: usize,
}

/// Deterministic sequence of samples 0.1, 0.2, ...; only x >= 0.45 passes the test.
struct Counting {
    log: Arc<Mutex<Log>>,
    next: f64,
}

impl ParamSampler for Counting {
    fn next(&mut self) -> Option<Vec<f64>> {
        self.next += 0.1;
        self.log.lock().unwrap().drawn.push(self.next);
        Some(vec![self.next])
    }
    fn reject_last(&mut self) {
        self.log.lock().unwrap().rejected += 1;
    }
}

#[test]
fn learned_sampler_hears_every_request_for_another_sample() {
    let p = TampProblem::parse(DOMAIN, STREAMS, PROBLEM).unwrap();
    let log = Arc::new(Mutex::new(Log::default()));
    let mut reg = StreamRegistry::new();
    let l = log.clone();
    reg.stream(
        "sample-x",
        LearnedSamplerStream::new(
            move |_| {
                Some(Box::new(Counting {
                    log: l.clone(),
                    next: 0.0,
                }) as Box<dyn ParamSampler>)
            },
            |_, theta| Some(vec![Value::real(theta)]),
        ),
    );
    reg.test("test-good", |x| {
        x[1].as_real().is_some_and(|v| v[0] >= 0.45)
    });
    let sol = solve_focused(&p, &reg, &FocusedOptions::default()).unwrap();
    sol.validate(&p).unwrap();
    let plan = sol.plan().unwrap();
    let x = plan.steps[0].values[1].as_real().unwrap()[0];
    assert!(x >= 0.45);
    let log = log.lock().unwrap();
    // 0.1 .. 0.5: five draws, the first four rejected by the planner's requests.
    assert_eq!(log.drawn.len(), 5, "{:?}", log.drawn);
    assert_eq!(log.rejected, log.drawn.len() - 1);
    assert_eq!(sol.stats.streams[0].1.calls, 5);
    assert!(sol.stats.resets >= 4, "each new sample needs a reset");
}

/// Records the feedback a raw instance receives.
struct Recorder {
    events: Arc<Mutex<Vec<String>>>,
}
struct RecorderInstance {
    events: Arc<Mutex<Vec<String>>>,
    k: u32,
}
impl StreamInstance for RecorderInstance {
    fn next_batch(&mut self, _: &PlanContext) -> Batch {
        self.k += 1;
        Batch::one(vec![Value::real([self.k as f64 / 10.0])])
    }
    fn feedback(&mut self, f: &Feedback) {
        let e = match f {
            Feedback::Rejected { last, yielded } => {
                format!("rejected {:?} after {yielded}", last[0].as_real().unwrap())
            }
            Feedback::DownstreamFailure { output, stream } => {
                format!("failed {:?} in {stream}", output[0].as_real().unwrap())
            }
        };
        self.events.lock().unwrap().push(e);
    }
}
impl StreamFn for Recorder {
    fn instantiate(&self, _: &[Value], _: u64) -> Box<dyn StreamInstance> {
        Box::new(RecorderInstance {
            events: self.events.clone(),
            k: 0,
        })
    }
}

#[test]
fn raw_instances_get_downstream_failures_and_rejections() {
    let p = TampProblem::parse(DOMAIN, STREAMS, PROBLEM).unwrap();
    let events = Arc::new(Mutex::new(Vec::new()));
    let mut reg = StreamRegistry::new();
    reg.stream(
        "sample-x",
        Recorder {
            events: events.clone(),
        },
    );
    reg.test("test-good", |x| {
        x[1].as_real().is_some_and(|v| v[0] >= 0.25)
    });
    let sol = solve_focused(&p, &reg, &FocusedOptions::default()).unwrap();
    sol.validate(&p).unwrap();
    let events = events.lock().unwrap();
    assert_eq!(
        *events,
        [
            "failed [0.1] in test-good",
            "rejected [0.1] after 1",
            "failed [0.2] in test-good",
            "rejected [0.2] after 2",
        ]
    );
}
