//! Progress of long work (`eval`, `record`, `soak`, `eval rollout`, `bench`, `synth`): a bar
//! with rate and ETA on stderr when stderr is a terminal, nothing at all when it is not (a log
//! file or a pipe gets the final summary line only).

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar, or nothing.
#[derive(Debug, Clone)]
pub struct Progress(ProgressBar);

impl Progress {
    /// A bar over `len` units named `what` (e.g. "eval scenes"); drawn only on a terminal.
    pub fn new(len: u64, what: &str) -> Progress {
        // indicatif draws to stderr and stays silent when stderr is not a terminal.
        let bar = ProgressBar::new(len);
        let style = ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} ETA {eta} {msg}")
            .expect("the template is valid")
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(what.to_string());
        Progress(bar)
    }

    /// No output at all (tests, `--json` runs).
    pub fn hidden() -> Progress {
        Progress(ProgressBar::hidden())
    }

    /// Units done so far.
    pub fn set_position(&self, done: u64) {
        self.0.set_position(done);
    }

    /// One more unit done.
    pub fn inc(&self) {
        self.0.inc(1);
    }

    /// Text after the bar (e.g. "3 succeeded").
    pub fn set_message(&self, msg: String) {
        self.0.set_message(msg);
    }

    /// Clears the bar: the command's summary line takes its place.
    pub fn finish(&self) {
        self.0.finish_and_clear();
    }
}
