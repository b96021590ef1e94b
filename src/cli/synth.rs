//! `mial synth localization`: renders a Table I data set in the data contract.

use std::io::Write;
use std::path::Path;

use super::CliError;
use crate::progress::Progress;
use crate::synth::{Renderer, SceneSpec, Split};

/// Most image bytes `mial synth` renders in one data set (it holds them in memory).
pub const MAX_SYNTH_BYTES: u64 = 2 << 30;

/// What `mial synth localization` renders.
#[derive(Debug, Clone)]
pub struct SynthOptions<'a> {
    /// `train` or `test`.
    pub split: Split,
    /// Scenes.
    pub n: usize,
    /// Stream seed.
    pub seed: u64,
    /// Output directory (created; must not be a file).
    pub out: &'a Path,
    /// Image side in pixels.
    pub size: u32,
    /// Also write the first `png` scenes as PNG files.
    pub png: usize,
}

/// Checks the size and count together (the byte bound needs both), renders, and prints a line.
pub fn command(opts: &SynthOptions<'_>, out: &mut impl Write) -> Result<(), CliError> {
    let (n, size) = (opts.n, opts.size);
    let spec = SceneSpec { size, sprite: size * 3 / 16, grid: size / 4 };
    if let Some(why) = spec.problem() {
        return Err(CliError::Usage { flag: "--size", why });
    }
    let bytes = (n as u64).saturating_mul(u64::from(size) * u64::from(size) * 3);
    if n == 0 || n > super::eval::MAX_SCENES || bytes > MAX_SYNTH_BYTES {
        return Err(CliError::Usage {
            flag: "--n",
            why: format!(
                "{n} scenes of {size}×{size} ({bytes} bytes of images); allowed 1 to {} scenes and {MAX_SYNTH_BYTES} bytes",
                super::eval::MAX_SCENES
            ),
        });
    }
    super::paths::output_dir("--out", opts.out)?;
    let renderer = Renderer::new(spec);
    crate::synth::write::dataset(
        &renderer,
        opts.split,
        n,
        opts.seed,
        opts.out,
        opts.png,
        &Progress::new(n as u64, &format!("synth {}", opts.split.name())),
    )?;
    writeln!(out, "wrote {n} {} scenes to {}", opts.split.name(), opts.out.display())?;
    Ok(())
}
