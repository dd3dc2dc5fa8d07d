//! Benchmark domains shipped with the crate, and generators for their problems. They are the
//! test fixtures and benchmark inputs; users can also run them with `cargo xtask plan`.
//!
//! Every generator is deterministic for its arguments (and seed).

pub mod classic;
pub mod coffee;
pub mod pick_place_2d;
