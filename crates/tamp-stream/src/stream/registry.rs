//! Registration of stream and cost-function implementations by name, and per-stream
//! statistics.

use super::api::{ListStream, Sampler, StreamFn};
use super::value::Value;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::sync::Arc;

/// A cost function: `None` means undefined (the action is not applicable).
pub type CostFn = dyn Fn(&[Value]) -> Option<f64> + Send + Sync;

/// A registered stream.
#[derive(Clone)]
pub struct RegisteredStream {
    /// The implementation.
    pub imp: Arc<dyn StreamFn>,
    /// Declared cost of one call, in arbitrary units (default 1); steers evaluation order
    /// deterministically.
    pub overhead: f64,
}

/// A registered cost function.
#[derive(Clone)]
pub struct RegisteredCost {
    /// The implementation.
    pub imp: Arc<CostFn>,
    /// Value used when an argument is an optimistic placeholder (a lower bound keeps the
    /// focused algorithm's plans optimistic).
    pub optimistic: f64,
}

/// Implementations of the streams and functions of a stream file, by name.
#[derive(Clone, Default)]
pub struct StreamRegistry {
    pub(crate) streams: BTreeMap<String, RegisteredStream>,
    pub(crate) costs: BTreeMap<String, RegisteredCost>,
}

impl StreamRegistry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers a stream implementation under `name` (lower case, as in the stream file).
    pub fn stream(&mut self, name: &str, imp: impl StreamFn + 'static) -> &mut Self {
        self.streams.insert(
            name.to_lowercase(),
            RegisteredStream {
                imp: Arc::new(imp),
                overhead: 1.0,
            },
        );
        self
    }

    /// Registers a sampler: each call draws one output tuple (or fails with `None`).
    pub fn sampler<F>(&mut self, name: &str, f: F) -> &mut Self
    where
        F: Fn(&[Value], &mut ChaCha8Rng) -> Option<Vec<Value>> + Send + Sync + 'static,
    {
        self.stream(name, Sampler::new(f))
    }

    /// Registers a deterministic function stream with at most one output tuple.
    pub fn function<F>(&mut self, name: &str, f: F) -> &mut Self
    where
        F: Fn(&[Value]) -> Option<Vec<Value>> + Send + Sync + 'static,
    {
        self.stream(
            name,
            ListStream::new(move |x: &[Value]| f(x).into_iter().collect()),
        )
    }

    /// Registers a test (a stream with no outputs).
    pub fn test<F>(&mut self, name: &str, f: F) -> &mut Self
    where
        F: Fn(&[Value]) -> bool + Send + Sync + 'static,
    {
        self.stream(
            name,
            ListStream::new(move |x: &[Value]| if f(x) { vec![Vec::new()] } else { Vec::new() }),
        )
    }

    /// Registers a cost function with its optimistic lower bound.
    pub fn cost<F>(&mut self, name: &str, optimistic: f64, f: F) -> &mut Self
    where
        F: Fn(&[Value]) -> Option<f64> + Send + Sync + 'static,
    {
        self.costs.insert(
            name.to_lowercase(),
            RegisteredCost {
                imp: Arc::new(f),
                optimistic,
            },
        );
        self
    }

    /// Sets the declared per-call overhead of a registered stream.
    pub fn overhead(&mut self, name: &str, overhead: f64) -> &mut Self {
        if let Some(s) = self.streams.get_mut(&name.to_lowercase()) {
            s.overhead = overhead;
        }
        self
    }

    /// Names of the registered streams.
    pub fn stream_names(&self) -> impl Iterator<Item = &str> {
        self.streams.keys().map(String::as_str)
    }
}

/// Statistics of one stream over a planning run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamStats {
    /// Instances created.
    pub instances: u64,
    /// Calls (evaluations).
    pub calls: u64,
    /// Calls that yielded at least one tuple.
    pub successes: u64,
    /// Tuples yielded.
    pub outputs: u64,
    /// Wall-clock seconds inside the stream.
    pub seconds: f64,
    /// Times a plan skeleton failed because of this stream.
    pub skeleton_failures: u64,
}

impl StreamStats {
    /// Estimated success probability with a uniform prior: (successes + 1) / (calls + 2).
    pub fn p_success(&self) -> f64 {
        (self.successes as f64 + 1.0) / (self.calls as f64 + 2.0)
    }

    /// Mean seconds per call (0 before the first call).
    pub fn mean_seconds(&self) -> f64 {
        if self.calls == 0 {
            0.0
        } else {
            self.seconds / self.calls as f64
        }
    }
}
