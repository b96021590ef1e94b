//! Changing models while the arm runs. A new bundle is opened (every file checksummed),
//! checked against the running pipeline's contract (the camera frame it will get, the action
//! heads, the state layout), run on its PyTorch golden pairs — which also warms it up — and
//! only then handed to the inference thread, which switches at a frame boundary. All of it
//! happens off the hot threads; a bundle failing any step is refused and the running model
//! keeps driving the arm.
//!
//! [`Watcher`] turns the two triggers into swaps: SIGHUP (re-read the profile's bundle path)
//! and, with `mial run --watch`, a change of the bundle directory's files (polled: a
//! fingerprint of names, sizes and modification times every 250 ms, which needs no
//! platform notification crate and cannot miss an event).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use crossbeam_channel::Sender;

use crate::bundle::{Bundle, BundleError, HeadSpec, Manifest, Precision};
use crate::golden::{check_bundle, ParityError};
use crate::localize::{Kernel, Order};
use crate::pipeline::brain::{EngineBrain, HeadsMismatch};
use crate::pipeline::Brain;
use crate::policy::Draw;

impl SwapError {
    /// The refusal a parity run amounts to, if it fails (no cases count as a failure).
    pub fn from_parity(dir: &Path, parity: &crate::golden::Parity) -> Result<(), SwapError> {
        if parity.passes() {
            return Ok(());
        }
        if parity.cases == 0 {
            return Err(SwapError::NoGolden { bundle: dir.to_path_buf() });
        }
        let d = &parity.max_diff;
        Err(SwapError::ParityMismatch {
            bundle: dir.to_path_buf(),
            dg: d.g,
            df: d.f.max(parity.kernel_vs_graph),
            dlogits: d.logits,
            equal: parity.actions_equal,
            cases: parity.cases,
        })
    }
}

/// What a replacement model must match.
#[derive(Debug, Clone, PartialEq)]
pub struct Contract {
    /// The camera frame size the pipeline delivers.
    pub frame: (usize, usize),
    /// Action heads (names and values, in order).
    pub heads: Vec<HeadSpec>,
    /// State layout.
    pub state_layout: Vec<String>,
    /// Preference-order override of the profile, applied to the new model too.
    pub order: Option<Order>,
    /// The vision graph the profile runs (`model.precision`): a replacement must have it.
    pub precision: Precision,
    /// The profile's sampling rule (`model.temperature`), given to the new model too;
    /// `None`: the most probable action.
    pub draw: Option<Draw>,
}

impl Contract {
    /// The contract of a running bundle fed `frame`-sized images, greedy (see [`Contract::drawn`]).
    pub fn of(manifest: &Manifest, frame: (usize, usize), order: Option<Order>, precision: Precision) -> Contract {
        Contract {
            frame,
            heads: manifest.heads.clone(),
            state_layout: manifest.state_layout.clone(),
            order,
            precision,
            draw: None,
        }
    }

    /// The same contract with a replacement sampling as `draw` does.
    pub fn drawn(self, draw: Option<Draw>) -> Contract {
        Contract { draw, ..self }
    }
}

/// Why a bundle was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SwapError {
    /// It failed to open or verify (missing file, checksum, graph shapes).
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// Its golden pairs could not be run.
    #[error(transparent)]
    Parity(#[from] ParityError),
    /// Its golden pairs ran but did not match PyTorch's outputs (a non-finite value on
    /// either side counts as an infinite difference).
    #[error("{}: golden parity fails (max |Δg| {dg:.2e}, |Δf| {df:.2e}, logits {dlogits:.2e}, actions equal {equal}/{cases}); the bundle computes something else than the model PyTorch exported", bundle.display())]
    ParityMismatch {
        /// Bundle directory.
        bundle: PathBuf,
        /// Largest feature-map difference.
        dg: f32,
        /// Largest keypoint difference.
        df: f32,
        /// Largest relative logit difference.
        dlogits: f32,
        /// Cases whose actions matched.
        equal: usize,
        /// Cases.
        cases: usize,
    },
    /// It has no golden pairs, so nothing shows it computes what PyTorch exported.
    #[error("{}/manifest.toml: no `[golden]` pairs; a model drives an arm only after it reproduces its PyTorch outputs", bundle.display())]
    NoGolden {
        /// Bundle directory.
        bundle: PathBuf,
    },
    /// It cannot take the camera's frames (crop outside the frame, size without a resize rule).
    #[error("{}: cannot take the camera's {}×{} frames: {why}", bundle.display(), frame.0, frame.1)]
    Input {
        /// Bundle directory.
        bundle: PathBuf,
        /// The frame size.
        frame: (usize, usize),
        /// The preprocessor's reason.
        why: String,
    },
    /// It does not fit the running pipeline.
    #[error("{}: {what} differs from the running model's ({why})", bundle.display())]
    Contract {
        /// Bundle directory.
        bundle: PathBuf,
        /// Which part of the contract.
        what: &'static str,
        /// The two sides.
        why: String,
    },
    /// Its heads are not the four the arm needs.
    #[error(transparent)]
    Heads(#[from] HeadsMismatch),
}

pub use crate::pipeline::Prepared;

/// Opens, checks and warms up the bundle in `dir` against `contract`.
pub fn prepare(dir: &Path, contract: &Contract, kernel: Kernel, requested_at: Instant) -> Result<Prepared, SwapError> {
    let expect = Expect { heads: &contract.heads, state_layout: &contract.state_layout };
    let want = Want {
        frame: contract.frame,
        order: contract.order,
        precision: contract.precision,
        expect: Some(expect),
        draw: contract.draw,
    };
    let (name, brain) = admit(dir, &want, kernel)?;
    Ok(Prepared { brain: Box::new(brain), name, requested_at })
}

/// The action space and state layout a replacement must keep.
#[derive(Debug, Clone, Copy)]
pub struct Expect<'a> {
    /// Action heads (names and values, in order).
    pub heads: &'a [HeadSpec],
    /// State layout.
    pub state_layout: &'a [String],
}

/// What [`admit`] holds a bundle to.
#[derive(Debug, Clone, Copy)]
pub struct Want<'a> {
    /// The camera frame size it will be fed.
    pub frame: (usize, usize),
    /// Preference-order override (score-prior bundles), if any.
    pub order: Option<Order>,
    /// Which vision graph to run.
    pub precision: Precision,
    /// For a swap: the running model's action space and state layout.
    pub expect: Option<Expect<'a>>,
    /// How its actions are drawn; `None`: the most probable one.
    pub draw: Option<Draw>,
}

impl Want<'_> {
    /// A start-up admission: no running model to match.
    pub fn start(frame: (usize, usize), order: Option<Order>, precision: Precision) -> Want<'static> {
        Want { frame, order, precision, expect: None, draw: None }
    }

    /// The same admission with actions drawn as `draw` says (default: greedy).
    pub fn drawn(self, draw: Option<Draw>) -> Self {
        Want { draw, ..self }
    }
}

/// Holds the bundle in `dir` to everything a model must pass before it may drive an arm,
/// at start-up and for a swap alike: every file checksummed and inside the bundle, the
/// graphs checked against the manifest, frames of `frame` size accepted by its crop and
/// resize rule, the action space and state layout of `expect` (a swap), the PyTorch golden
/// pairs reproduced within [`crate::golden::TOLERANCE`] (the int8 graph: within
/// [`crate::golden::INT8_TOLERANCE`] of onnxruntime's int8 outputs) with every value finite,
/// and one warm-up step at the camera's size. Returns the bundle's name and the model.
pub fn admit(dir: &Path, want: &Want<'_>, kernel: Kernel) -> Result<(String, EngineBrain), SwapError> {
    let Want { frame, order, precision, expect, draw } = *want;
    let bundle = Bundle::open_with(dir, precision)?;
    let m = &bundle.manifest;
    if let Some(expect) = expect {
        check_expect(dir, m, expect)?;
    }
    let input = &m.input;
    let (fw, fh) = frame;
    let probe = crate::preprocess::Preprocess::new(input);
    let mut x = vec![0.0; 3 * input.width * input.height];
    if let Err(e) = probe.run(&vec![0; fw * fh * 3], fw, fh, &mut x) {
        return Err(SwapError::Input { bundle: dir.to_path_buf(), frame, why: e.to_string() });
    }
    let name = m.name.clone();
    if m.golden.is_none() {
        return Err(SwapError::NoGolden { bundle: dir.to_path_buf() });
    }
    let (parity, mut engine) = check_bundle(dir, bundle, kernel)?;
    SwapError::from_parity(dir, &parity)?;
    if let (Some(order), Some(loc)) = (order, engine.localizer_mut()) {
        loc.set_order(order).map_err(|e| SwapError::Contract {
            bundle: dir.to_path_buf(),
            what: "the preference order",
            why: e.to_string(),
        })?;
    }
    let state_len = engine.manifest().state_layout.len();
    let mut brain = EngineBrain::new(engine)?;
    // One step at the camera's size, so the first tick runs warm.
    // Its result is no test of the model (a blank frame); the golden parity above was.
    let _ = brain.decide(&crate::capture::Frame::new(fw, fh), &vec![0.0; state_len]);
    // Parity and the warm-up ran greedy; the generator starts here, so the first tick's
    // draw is the seed's first.
    if let (Some(draw), Some(policy)) = (draw, brain.engine_mut().policy_mut()) {
        policy.set_sampling(draw.sampling());
    }
    Ok((name, brain))
}

fn check_expect(dir: &Path, m: &Manifest, expect: Expect<'_>) -> Result<(), SwapError> {
    let differs = |what, why: String| SwapError::Contract { bundle: dir.to_path_buf(), what, why };
    if m.heads != expect.heads {
        let names =
            |h: &[HeadSpec]| h.iter().map(|h| format!("{}{:?}", h.name, h.values)).collect::<Vec<_>>().join(" ");
        return Err(differs(
            "the action space",
            format!("new: [{}], running: [{}]", names(&m.heads), names(expect.heads)),
        ));
    }
    if m.state_layout != expect.state_layout {
        return Err(differs(
            "the state layout",
            format!("new: {:?}, running: {:?}", m.state_layout, expect.state_layout),
        ));
    }
    Ok(())
}

/// Names, sizes and modification times of a directory's files, recursively.
pub fn fingerprint(dir: &Path) -> Vec<(PathBuf, u64, Option<SystemTime>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let Ok(meta) = e.metadata() else { continue };
            if meta.is_dir() {
                stack.push(e.path());
            } else {
                out.push((e.path(), meta.len(), meta.modified().ok()));
            }
        }
    }
    out.sort();
    out
}

/// Watches for swap triggers on its own thread.
#[derive(Debug)]
pub struct Watcher {
    quit: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Where the watcher finds the bundle to load: a fixed directory, or the profile's
/// `model.bundle` re-read at each trigger.
pub type BundleSource = Box<dyn FnMut() -> Result<PathBuf, String> + Send>;

impl Watcher {
    /// Starts watching. `hup` is set by SIGHUP; `watch` also polls the bundle directory.
    /// Every outcome is reported to `log` (one line); prepared models go to `swaps`.
    pub fn spawn(
        mut bundle: BundleSource,
        contract: Contract,
        kernel: Kernel,
        hup: Arc<AtomicBool>,
        watch: bool,
        swaps: Sender<Prepared>,
        mut log: Box<dyn FnMut(String) + Send>,
    ) -> Watcher {
        let quit = Arc::new(AtomicBool::new(false));
        let stop = quit.clone();
        let thread = std::thread::Builder::new()
            .name("mial-swap".into())
            .spawn(move || {
                let mut seen = bundle().map(|d| fingerprint(&d)).unwrap_or_default();
                while !stop.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(250));
                    let hupped = hup.swap(false, Ordering::AcqRel);
                    let dir = match bundle() {
                        Ok(d) => d,
                        Err(why) => {
                            if hupped {
                                log(format!("swap refused: {why}; the running model keeps the arm"));
                            }
                            continue;
                        }
                    };
                    let now = fingerprint(&dir);
                    let changed = watch && now != seen;
                    if !(hupped || changed) {
                        continue;
                    }
                    if changed {
                        // Let a copy in progress finish: wait until two polls agree.
                        std::thread::sleep(Duration::from_millis(250));
                        if fingerprint(&dir) != now {
                            continue;
                        }
                    }
                    seen = now;
                    let asked = Instant::now();
                    match prepare(&dir, &contract, kernel, asked) {
                        Ok(p) => {
                            log(format!(
                                "swap: {} ({}) checked in {:.0} ms; switching at the next frame",
                                p.name,
                                dir.display(),
                                asked.elapsed().as_secs_f64() * 1e3
                            ));
                            if swaps.send(p).is_err() {
                                return;
                            }
                        }
                        Err(e) => log(format!("swap refused: {e}; the running model keeps the arm")),
                    }
                }
            })
            .expect("spawning a thread");
        Watcher { quit, thread: Some(thread) }
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
