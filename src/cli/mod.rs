//! The command line (`args`), the one match that runs it (`dispatch`), and the subcommands
//! behind it, as library functions that write to a `Write`; `src/main.rs` only calls `dispatch`.

pub mod args;
pub mod bench;
pub mod dispatch;
pub mod eval;
pub mod infer;
pub mod inspect;
pub mod paths;
pub mod record;
pub mod rerun;
pub mod rollout;
pub mod run;
pub mod soak;
pub mod synth;
pub mod teleop;
pub mod term_view;

/// Any error a subcommand reports; `main` prints it and exits non-zero.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CliError {
    /// A bundle failed to load or verify.
    #[error(transparent)]
    Bundle(#[from] crate::bundle::BundleError),
    /// The golden parity run failed to run.
    #[error(transparent)]
    Parity(#[from] crate::golden::ParityError),
    /// The localization kernel cannot be chosen.
    #[error(transparent)]
    Kernel(#[from] crate::localize::KernelError),
    /// The step failed.
    #[error(transparent)]
    Step(#[from] crate::engine::StepError),
    /// An image could not be read or written.
    #[error("{path}: {source}")]
    Image {
        /// The image file.
        path: std::path::PathBuf,
        /// The decoder's error.
        source: image::ImageError,
    },
    /// A command-line value is invalid.
    #[error("{flag}: {why}")]
    Usage {
        /// The flag at fault.
        flag: &'static str,
        /// What is wrong.
        why: String,
    },
    /// The model was refused before it could drive the (simulated) arm.
    #[error("model refused: {0}")]
    Model(#[from] crate::swap::SwapError),
    /// A task episode could not run.
    #[error(transparent)]
    Episode(#[from] crate::sim::episode::EpisodeError),
    /// A simulated arm could not be started (no pseudo-terminal, no UDP socket).
    #[error("cannot start the simulated {arm}: {source}")]
    SimArm {
        /// Which arm.
        arm: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// Keyboard teleoperation needs an interactive terminal.
    #[error("--teleop needs an interactive terminal on standard input: {0}")]
    Terminal(std::io::Error),
    /// A run finished but broke an invariant it checks (the report has the details).
    #[error("{run}: {what} (see the report)")]
    Invariant {
        /// Which run.
        run: &'static str,
        /// What failed.
        what: String,
    },
    /// A path given on the command line cannot be used as asked.
    #[error("{}: {why}", path.display())]
    Path {
        /// The path.
        path: std::path::PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// The deployment could not be brought up.
    #[error(transparent)]
    Rig(#[from] crate::rig::RigError),
    /// The profile is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The bundle cannot drive an arm.
    #[error(transparent)]
    Heads(#[from] crate::pipeline::brain::HeadsMismatch),
    /// The loop stopped on an error (the arm was stopped).
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    /// Writing the output failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}
