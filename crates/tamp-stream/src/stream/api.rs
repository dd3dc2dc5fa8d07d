//! The stream interface (thesis ch. 3 §1.4): a stream is a conditional generator; for each
//! tuple of inputs satisfying its domain facts it is *instantiated*, and the instance then
//! yields output tuples lazily, batch by batch, until it is exhausted. The planner tells an
//! instance when its samples led nowhere ([`Feedback`]), the hook for learned samplers.

use super::value::Value;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// What the planner knows when it asks an instance for more outputs.
#[derive(Clone, Debug)]
pub struct PlanContext {
    /// How many times this instance was called before.
    pub calls: u32,
    /// The planner's deadline, if any (long-running samplers may stop early).
    pub deadline: Option<Instant>,
}

/// One answer of an instance.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Output tuples (one value per declared output; empty tuples for a test that holds).
    pub outputs: Vec<Vec<Value>>,
    /// True when the instance will never yield anything more.
    pub exhausted: bool,
}

impl Batch {
    /// Nothing now, maybe later (a failed sampling attempt).
    pub fn none() -> Self {
        Batch::default()
    }

    /// Nothing now or ever.
    pub fn done() -> Self {
        Batch {
            outputs: Vec::new(),
            exhausted: true,
        }
    }

    /// One tuple; more may follow.
    pub fn one(tuple: Vec<Value>) -> Self {
        Batch {
            outputs: vec![tuple],
            exhausted: false,
        }
    }

    /// Tuples and whether the instance is now exhausted.
    pub fn many(outputs: Vec<Vec<Value>>, exhausted: bool) -> Self {
        Batch { outputs, exhausted }
    }
}

/// Feedback from the planner to an instance.
#[derive(Clone, Debug)]
pub enum Feedback {
    /// The planner asks again: the earlier outputs (the last one is `last`) did not lead to
    /// a plan. This is the only feedback STRIPStream gives a sampler (§1.4).
    Rejected {
        /// The most recent output tuple.
        last: Vec<Value>,
        /// How many tuples this instance has yielded so far.
        yielded: u32,
    },
    /// A stream that consumed `output` failed on it while the planner bound a plan skeleton.
    DownstreamFailure {
        /// The output tuple of this instance that was used.
        output: Vec<Value>,
        /// The stream that failed.
        stream: String,
    },
}

/// A stream instance: a generator for fixed inputs.
pub trait StreamInstance: Send {
    /// The next outputs. Return [`Batch::none`] when this attempt failed but later ones may
    /// succeed, [`Batch::done`] when nothing more will come.
    fn next_batch(&mut self, ctx: &PlanContext) -> Batch;

    /// Receives planner feedback; the default ignores it.
    fn feedback(&mut self, _feedback: &Feedback) {}
}

/// A stream implementation: creates an instance for given input values. `seed` is derived
/// from the planner seed, the stream name and the input objects, so sampling is
/// reproducible and independent of evaluation order.
pub trait StreamFn: Send + Sync {
    /// A new instance for `inputs`.
    fn instantiate(&self, inputs: &[Value], seed: u64) -> Box<dyn StreamInstance>;
}

/// A stream from a sampling closure: each call draws once with the instance's random
/// generator; `None` is a failed attempt. Optionally limited to `max_calls` calls.
pub struct Sampler<F> {
    f: std::sync::Arc<F>,
    max_calls: Option<u32>,
}

impl<F> Sampler<F>
where
    F: Fn(&[Value], &mut ChaCha8Rng) -> Option<Vec<Value>> + Send + Sync + 'static,
{
    /// An unlimited sampler.
    pub fn new(f: F) -> Self {
        Sampler {
            f: std::sync::Arc::new(f),
            max_calls: None,
        }
    }

    /// A sampler exhausted after `n` calls.
    pub fn max_calls(mut self, n: u32) -> Self {
        self.max_calls = Some(n);
        self
    }
}

struct SamplerInstance<F> {
    f: std::sync::Arc<F>,
    inputs: Vec<Value>,
    rng: ChaCha8Rng,
    calls: u32,
    max_calls: Option<u32>,
}

impl<F> StreamInstance for SamplerInstance<F>
where
    F: Fn(&[Value], &mut ChaCha8Rng) -> Option<Vec<Value>> + Send + Sync + 'static,
{
    fn next_batch(&mut self, _ctx: &PlanContext) -> Batch {
        self.calls += 1;
        let exhausted = self.max_calls.is_some_and(|m| self.calls >= m);
        let outputs = (self.f)(&self.inputs, &mut self.rng).into_iter().collect();
        Batch { outputs, exhausted }
    }
}

impl<F> StreamFn for Sampler<F>
where
    F: Fn(&[Value], &mut ChaCha8Rng) -> Option<Vec<Value>> + Send + Sync + 'static,
{
    fn instantiate(&self, inputs: &[Value], seed: u64) -> Box<dyn StreamInstance> {
        Box::new(SamplerInstance {
            f: self.f.clone(),
            inputs: inputs.to_vec(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            calls: 0,
            max_calls: self.max_calls,
        })
    }
}

/// A stream from a closure returning all output tuples at once (a function stream when it
/// returns at most one tuple, a test when tuples are empty); exhausted after one call.
pub struct ListStream<F> {
    f: std::sync::Arc<F>,
}

impl<F> ListStream<F>
where
    F: Fn(&[Value]) -> Vec<Vec<Value>> + Send + Sync + 'static,
{
    /// Wraps the closure.
    pub fn new(f: F) -> Self {
        ListStream {
            f: std::sync::Arc::new(f),
        }
    }
}

struct ListInstance<F> {
    f: std::sync::Arc<F>,
    inputs: Vec<Value>,
}

impl<F> StreamInstance for ListInstance<F>
where
    F: Fn(&[Value]) -> Vec<Vec<Value>> + Send + Sync + 'static,
{
    fn next_batch(&mut self, _ctx: &PlanContext) -> Batch {
        Batch::many((self.f)(&self.inputs), true)
    }
}

impl<F> StreamFn for ListStream<F>
where
    F: Fn(&[Value]) -> Vec<Vec<Value>> + Send + Sync + 'static,
{
    fn instantiate(&self, inputs: &[Value], _seed: u64) -> Box<dyn StreamInstance> {
        Box::new(ListInstance {
            f: self.f.clone(),
            inputs: inputs.to_vec(),
        })
    }
}
