//! Streams: declarations (checked against the domain), the Rust interface streams implement,
//! the registry that binds declarations to implementations, and statistics.

mod api;
mod check;
mod learned;
mod registry;
mod value;

pub use api::{Batch, Feedback, ListStream, PlanContext, Sampler, StreamFn, StreamInstance};
pub use check::{check_streams, effective_polarity, FunctionInfo, StreamInfo};
pub use learned::{LearnedSamplerStream, MakeSampler, ParamSampler, ToOutputs};
pub use registry::{CostFn, RegisteredCost, RegisteredStream, StreamRegistry, StreamStats};
pub use value::Value;
pub(crate) use value::{format_values, ValueKey};
