//! One integration-test binary, a module per area, as ripgrep keeps its tests.

mod util;

/// Counts allocations per thread, for the allocation tests.
#[global_allocator]
static ALLOC: mial::telemetry::CountingAlloc = mial::telemetry::CountingAlloc;

mod allocations;
mod bundle_errors;
mod capture;
mod cli;
mod config;
mod eval;
mod fake_magician;
mod fused_ops;
mod hostile;
mod hses;
mod int8;
mod localize_kernels;
mod parity;
mod pipeline;
mod policy;
mod preprocess;
mod queued_motion;
mod robot_protocol;
mod safety;
mod soak;
mod swap;
mod synth;
mod tasks;
