//! Model bundles: a directory with `manifest.toml`, three ONNX graphs and golden pairs.
//!
//! [`Bundle::open`] does every check once, at load time, so that nothing on the frame path
//! can discover a bad model: the manifest schema, every file's sha256, each graph's input and
//! output names, ranks, shapes and types against the manifest. Each graph is optimised once
//! at its concrete shapes and keeps one reusable tract state.

mod manifest;

use std::io;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

pub use manifest::{
    ChannelOrder, HeadSpec, InputSpec, LocalizationSpec, Manifest, Resize, SoftmaxSpec, MAX_CLASSES, MAX_HEADS,
    SCHEMA_VERSION,
};

#[cfg(feature = "inference")]
use crate::graph::{Graph, GraphSpec};

/// Everything that can be wrong with a bundle. Each variant names the bundle directory and
/// the file or manifest field at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BundleError {
    /// A file could not be read.
    #[error("{}: cannot read {file}: {source}", bundle.display())]
    Io {
        /// Bundle directory.
        bundle: PathBuf,
        /// File inside the bundle.
        file: String,
        /// The I/O error.
        source: io::Error,
    },
    /// A file the manifest (or the contract) requires is absent.
    #[error("{}: missing file {file}", bundle.display())]
    MissingFile {
        /// Bundle directory.
        bundle: PathBuf,
        /// File inside the bundle.
        file: String,
    },
    /// `manifest.toml` is not valid TOML or does not have the manifest's structure.
    #[error("{}/manifest.toml: {message}", bundle.display())]
    Toml {
        /// Bundle directory.
        bundle: PathBuf,
        /// The parser's message (it names the line and key).
        message: String,
    },
    /// The manifest was written for a newer runtime.
    #[error("{}/manifest.toml: schema = {found} is newer than this runtime supports ({supported}); upgrade mial", bundle.display())]
    SchemaTooNew {
        /// Bundle directory.
        bundle: PathBuf,
        /// Schema found in the manifest.
        found: i64,
        /// Newest schema this runtime reads.
        supported: u32,
    },
    /// A field needed by this kind of bundle is absent.
    #[error("{}/manifest.toml: missing field `{field}`", bundle.display())]
    MissingField {
        /// Bundle directory.
        bundle: PathBuf,
        /// Dotted field name.
        field: &'static str,
    },
    /// An enumerated field holds a value this runtime does not know.
    #[error("{}/manifest.toml: `{field}` = {found:?} is not one of {allowed:?}", bundle.display())]
    InvalidValue {
        /// Bundle directory.
        bundle: PathBuf,
        /// Dotted field name.
        field: &'static str,
        /// The value found.
        found: String,
        /// The values allowed.
        allowed: &'static [&'static str],
    },
    /// A field is present but inconsistent.
    #[error("{}/manifest.toml: `{field}` {why}", bundle.display())]
    Invalid {
        /// Bundle directory.
        bundle: PathBuf,
        /// Dotted field name.
        field: &'static str,
        /// What is wrong with it.
        why: String,
    },
    /// A file's sha256 differs from the manifest's.
    #[error("{}: checksum mismatch for {file}: manifest says {expected}, file has {got}", bundle.display())]
    Checksum {
        /// Bundle directory.
        bundle: PathBuf,
        /// File inside the bundle.
        file: String,
        /// Digest in the manifest.
        expected: String,
        /// Digest of the file.
        got: String,
    },
    /// tract could not parse, type or optimise a graph.
    #[cfg(feature = "inference")]
    #[error("{}/{file}: tract cannot load the graph: {source:#}", bundle.display())]
    Onnx {
        /// Bundle directory.
        bundle: PathBuf,
        /// Graph file.
        file: String,
        /// tract's error chain.
        source: tract_onnx::prelude::TractError,
    },
    /// A graph's inputs or outputs are not the ones the contract names.
    #[error("{}/{file}: {role} {index} is named {got:?}, the contract expects {expected:?}", bundle.display())]
    Name {
        /// Bundle directory.
        bundle: PathBuf,
        /// Graph file.
        file: String,
        /// `input` or `output`.
        role: &'static str,
        /// Position of the tensor.
        index: usize,
        /// Name expected.
        expected: String,
        /// Name found (or `<absent>`).
        got: String,
    },
    /// A graph's declared shape or type disagrees with the manifest.
    #[error("{}/{file}: {role} `{name}` is {got}, the manifest implies {expected}", bundle.display())]
    Shape {
        /// Bundle directory.
        bundle: PathBuf,
        /// Graph file.
        file: String,
        /// `input`, `output` or `output rank`.
        role: &'static str,
        /// Tensor name.
        name: String,
        /// What the manifest implies (e.g. `f32 [1, 3, 32, 48]`).
        expected: String,
        /// What the graph has.
        got: String,
    },
    /// A golden file is unreadable or has the wrong shape.
    #[error("{}/{file}: bad golden data: {why}", bundle.display())]
    Golden {
        /// Bundle directory.
        bundle: PathBuf,
        /// Golden file.
        file: String,
        /// What is wrong.
        why: String,
    },
}

/// A loaded, verified bundle: the manifest and the optimised graphs.
#[cfg(feature = "inference")]
pub struct Bundle {
    /// Directory the bundle was loaded from.
    pub dir: PathBuf,
    /// The validated manifest.
    pub manifest: Manifest,
    /// `vision.onnx`: x → g (or → f for regression bundles).
    pub vision: Graph,
    /// `localize.onnx`, the reference localization graph (spatial-softmax bundles only).
    pub localize: Option<Graph>,
    /// `policy.onnx` (bundles with an action space only).
    pub policy: Option<Graph>,
}

#[cfg(feature = "inference")]
impl std::fmt::Debug for Bundle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bundle").field("dir", &self.dir).field("name", &self.manifest.name).finish()
    }
}

/// The graph files every bundle of a kind must contain.
fn required_files(m: &Manifest) -> Vec<&'static str> {
    let mut files = vec!["vision.onnx"];
    if matches!(m.localization, LocalizationSpec::SpatialSoftmax(_)) {
        files.push("localize.onnx");
    }
    if !m.heads.is_empty() {
        files.push("policy.onnx");
    }
    files
}

/// Reads a file of the bundle, mapping errors to the bundle's vocabulary.
pub(crate) fn read_file(bundle: &Path, file: &str) -> Result<Vec<u8>, BundleError> {
    std::fs::read(bundle.join(file)).map_err(|source| {
        if source.kind() == io::ErrorKind::NotFound {
            BundleError::MissingFile { bundle: bundle.to_path_buf(), file: file.to_string() }
        } else {
            BundleError::Io { bundle: bundle.to_path_buf(), file: file.to_string(), source }
        }
    })
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

impl Manifest {
    /// Reads and validates `DIR/manifest.toml` without touching any other file.
    pub fn load(dir: &Path) -> Result<Manifest, BundleError> {
        let bytes = read_file(dir, "manifest.toml")?;
        let text = String::from_utf8(bytes)
            .map_err(|_| BundleError::Toml { bundle: dir.to_path_buf(), message: "not UTF-8".into() })?;
        Manifest::parse(dir, &text)
    }

    /// Checks every listed file against its sha256, and that the graphs the bundle's kind
    /// requires are listed at all.
    pub fn verify_checksums(&self, dir: &Path) -> Result<(), BundleError> {
        for file in required_files(self) {
            if !self.files.contains_key(file) {
                return Err(BundleError::Invalid {
                    bundle: dir.to_path_buf(),
                    field: "files",
                    why: format!("does not list {file}"),
                });
            }
        }
        for (file, expected) in &self.files {
            let got = sha256_hex(&read_file(dir, file)?);
            if !got.eq_ignore_ascii_case(expected) {
                return Err(BundleError::Checksum {
                    bundle: dir.to_path_buf(),
                    file: file.clone(),
                    expected: expected.clone(),
                    got,
                });
            }
        }
        Ok(())
    }

    /// Total number of classes over all action heads (the width of `prev` and `logits`).
    pub fn action_width(&self) -> usize {
        self.heads.iter().map(|h| h.values.len()).sum()
    }
}

#[cfg(feature = "inference")]
impl Bundle {
    /// Loads and verifies the bundle in `dir`.
    pub fn open(dir: impl AsRef<Path>) -> Result<Bundle, BundleError> {
        let dir = dir.as_ref();
        let manifest = Manifest::load(dir)?;
        manifest.verify_checksums(dir)?;
        let input = &manifest.input;
        let x_shape = [1, 3, input.height, input.width];
        let (vision, localize) = match &manifest.localization {
            LocalizationSpec::SpatialSoftmax(s) => {
                let g_shape = [1, s.channels, s.height, s.width];
                let vision = Graph::load(dir, &GraphSpec::new("vision.onnx", &[("x", &x_shape)], &[("g", &g_shape)]))?;
                let localize = Graph::load(
                    dir,
                    &GraphSpec::new(
                        "localize.onnx",
                        &[("g", &g_shape)],
                        &[("f", &[1, 2]), ("heat", &[1, s.height, s.width])],
                    ),
                )?;
                (vision, Some(localize))
            }
            LocalizationSpec::Regression { .. } => {
                let vision = Graph::load(dir, &GraphSpec::new("vision.onnx", &[("x", &x_shape)], &[("f", &[1, 2])]))?;
                (vision, None)
            }
        };
        let policy = if manifest.heads.is_empty() {
            None
        } else {
            let width = manifest.action_width();
            let state = manifest.state_layout.len();
            Some(Graph::load(
                dir,
                &GraphSpec::new(
                    "policy.onnx",
                    &[("f", &[1, 2]), ("c", &[1, state]), ("prev", &[1, width])],
                    &[("logits", &[1, width])],
                ),
            )?)
        };
        Ok(Bundle { dir: dir.to_path_buf(), manifest, vision, localize, policy })
    }
}
