//! `--rerun FILE.rrd` and `--rerun-connect ADDR` for the commands that take them: a tap for the
//! run's hot threads and the logger thread behind it (`crate::rerun_log`, cargo feature
//! `rerun`). Built without the feature, asking for a recording is refused up front.

use super::CliError;
use crate::pipeline::watch::{RerunSummary, RerunTarget, Tap};

/// The logger of one run; [`Session::finish`] once every tap is dropped.
pub struct Session {
    #[cfg(feature = "rerun")]
    logger: crate::rerun_log::Logger,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// The recording `--rerun`/`--rerun-connect` ask for, from the two flags' values.
pub fn target(file: Option<std::path::PathBuf>, connect: Option<String>) -> Option<RerunTarget> {
    file.map(RerunTarget::File).or(connect.map(RerunTarget::Connect))
}

/// Starts recording to `target` (nothing when `None`), as application `app`.
pub fn start(target: Option<&RerunTarget>, app: &str) -> Result<Option<(Tap, Session)>, CliError> {
    let Some(target) = target else { return Ok(None) };
    #[cfg(feature = "rerun")]
    {
        if let RerunTarget::File(path) = target {
            super::paths::output_file("--rerun", path, &["rrd"])?;
        }
        let (tap, observer) = crate::pipeline::watch::tap();
        let dropped = observer.dropped.clone();
        let logger = crate::rerun_log::Logger::start(target, observer, app)
            .map_err(|e| CliError::Usage { flag: "--rerun", why: e.to_string() })?;
        Ok(Some((tap, Session { logger, dropped })))
    }
    #[cfg(not(feature = "rerun"))]
    {
        let _unused = (target, app);
        Err(CliError::Usage {
            flag: "--rerun",
            why: "this mial was built without Rerun; build it with `cargo build --release --features rerun`".into(),
        })
    }
}

impl Session {
    /// Waits for the logger to write everything and says what the recording holds.
    pub fn finish(self) -> RerunSummary {
        let dropped = self.dropped.load(std::sync::atomic::Ordering::Relaxed);
        #[cfg(feature = "rerun")]
        {
            self.logger.finish(dropped)
        }
        #[cfg(not(feature = "rerun"))]
        {
            RerunSummary { logged: 0, dropped }
        }
    }
}
