//! The adapter that turns a learned conditional sampler (thesis ch. 3 §3.6-3.8: ADAPTIVE or
//! DIVERSE samplers over a GP's high-probability super-level set) into a stream. The
//! planner's request for another sample is forwarded as [`ParamSampler::reject_last`], the
//! only feedback the thesis gives a sampler (§1.4; it drives kernel learning, Alg. 5).

use super::api::{Batch, Feedback, PlanContext, StreamFn, StreamInstance};
use super::value::Value;
use std::sync::Arc;

/// A sampler of continuous parameters θ for one context (the shape of the spec's
/// `ConditionalSampler`; implemented by the ch. 3 samplers, which live in crates this one does
/// not depend on).
pub trait ParamSampler: Send {
    /// The next θ, or `None` when the sampler's budget is exhausted.
    fn next(&mut self) -> Option<Vec<f64>>;
    /// The planner asked for another sample: the last one led nowhere.
    fn reject_last(&mut self) {}
}

/// Builds a sampler for the stream inputs (the context); `None` if the context is invalid.
pub type MakeSampler = dyn Fn(&[Value]) -> Option<Box<dyn ParamSampler>> + Send + Sync;
/// Maps inputs and a sampled θ to the stream's output tuple; `None` when this θ cannot be
/// used (for example its pre-pose collides), which counts as a failed attempt.
pub type ToOutputs = dyn Fn(&[Value], &[f64]) -> Option<Vec<Value>> + Send + Sync;

/// A stream backed by a learned sampler.
pub struct LearnedSamplerStream {
    make: Arc<MakeSampler>,
    to_outputs: Arc<ToOutputs>,
}

impl LearnedSamplerStream {
    /// Wraps a sampler factory and the map from θ to output values.
    pub fn new(
        make: impl Fn(&[Value]) -> Option<Box<dyn ParamSampler>> + Send + Sync + 'static,
        to_outputs: impl Fn(&[Value], &[f64]) -> Option<Vec<Value>> + Send + Sync + 'static,
    ) -> Self {
        LearnedSamplerStream {
            make: Arc::new(make),
            to_outputs: Arc::new(to_outputs),
        }
    }
}

struct LearnedInstance {
    sampler: Option<Box<dyn ParamSampler>>,
    inputs: Vec<Value>,
    to_outputs: Arc<ToOutputs>,
}

impl StreamInstance for LearnedInstance {
    fn next_batch(&mut self, _ctx: &PlanContext) -> Batch {
        let Some(sampler) = self.sampler.as_mut() else {
            return Batch::done();
        };
        let Some(theta) = sampler.next() else {
            return Batch::done();
        };
        match (self.to_outputs)(&self.inputs, &theta) {
            Some(tuple) => Batch::one(tuple),
            None => {
                sampler.reject_last();
                Batch::none()
            }
        }
    }

    fn feedback(&mut self, feedback: &Feedback) {
        if let (Feedback::Rejected { .. }, Some(s)) = (feedback, self.sampler.as_mut()) {
            s.reject_last();
        }
    }
}

impl StreamFn for LearnedSamplerStream {
    fn instantiate(&self, inputs: &[Value], _seed: u64) -> Box<dyn StreamInstance> {
        Box::new(LearnedInstance {
            sampler: (self.make)(inputs),
            inputs: inputs.to_vec(),
            to_outputs: self.to_outputs.clone(),
        })
    }
}
