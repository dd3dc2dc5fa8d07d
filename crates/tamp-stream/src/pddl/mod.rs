//! The PDDL language layer: s-expression reader, AST and file parsers.

pub mod ast;
pub mod parse_common;
mod parse_files;
pub mod sexpr;

pub use parse_files::{parse_domain, parse_problem, parse_streams, SUPPORTED_REQUIREMENTS};
pub use sexpr::Pos;
