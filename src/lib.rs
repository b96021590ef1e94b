//! # mial — a real-time runtime for multi-instance-aware imitation-learning policies
//!
//! mial runs the network of *Multi-Instance Aware Localization for End-to-End Imitation
//! Learning* on a robot controller: a CNN (`vision.onnx`, run by tract) turns the camera
//! image into a feature map g; a hand-written SIMD spatial softmax with an appended score
//! map ([`localize`]) picks **one** instance when several objects of interest are in view;
//! a small MLP (`policy.onnx`) samples four discrete actions autoregressively
//! ([`policy`]).
//!
//! The pieces are stages that own their buffers: [`preprocess`], [`graph`] (one tract
//! graph with its reusable state), [`localize`], [`policy`]; [`engine`] chains them for
//! one frame. [`bundle`] loads and verifies a model bundle (the contract with training,
//! `docs/bundles.md`), and [`golden`] proves parity with the PyTorch that exported it.
//!
//! ```no_run
//! use mial::{bundle::Bundle, engine::Engine, localize::Kernel, policy::Sampling};
//! let bundle = Bundle::open("models/paper-score-120")?;
//! let mut engine = Engine::new(bundle, Kernel::detect()?, Sampling::Greedy);
//! let frame = vec![255u8; 120 * 120 * 3];
//! let step = engine.step(&frame, 120, 120, &[0.0, 0.0, 5.0, 0.0])?;
//! println!("f = {:?}, actions = {:?}", step.f, step.actions);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod bundle;
pub mod capture;
#[cfg(feature = "inference")]
pub mod cli;
pub mod clock;
pub mod config;
#[cfg(feature = "inference")]
pub mod engine;
#[cfg(feature = "inference")]
pub mod golden;
/// One tract graph of a bundle (it lives with the bundle it is loaded from).
#[cfg(feature = "inference")]
pub use bundle::graph;
#[cfg(feature = "inference")]
pub mod heap;
#[cfg(feature = "inference")]
pub mod heatmap;
pub mod localize;
#[cfg(feature = "inference")]
pub mod pipeline;
#[cfg(feature = "inference")]
pub mod policy;
pub mod preprocess;
pub mod progress;
#[cfg(feature = "inference")]
pub mod realtime;
#[cfg(feature = "rerun")]
pub mod rerun_log;
#[cfg(feature = "inference")]
pub mod rig;
pub mod robot;
pub mod safety;
#[cfg(feature = "inference")]
pub mod sim;
#[cfg(feature = "inference")]
pub mod swap;
#[cfg(feature = "inference")]
pub mod synth;
pub mod telemetry;
