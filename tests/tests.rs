//! One integration-test binary, a module per area (see STYLE.md).

mod util;

mod bundle_errors;
mod cli;
mod eval;
mod localize_kernels;
mod parity;
mod policy;
mod preprocess;
mod synth;
