//! Model bundles: a directory with `manifest.toml`, three ONNX graphs and golden pairs.
//!
//! [`Bundle::open`] does every check once, at load time, so that nothing on the frame path
//! can discover a bad model: the manifest schema, every file's sha256, each graph's input and
//! output names, ranks, shapes and types against the manifest. Each graph is optimised once
//! at its concrete shapes and keeps one reusable tract state.

mod files;
#[cfg(feature = "inference")]
pub mod fused;
#[cfg(feature = "inference")]
pub mod graph;
mod manifest;

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};

pub(crate) use files::{read_limited, read_verified};
pub use files::{MAX_FILE_BYTES, MAX_MANIFEST_BYTES};

pub use manifest::{
    ChannelOrder, HeadSpec, InputSpec, Int8Spec, LocalizationSpec, Manifest, Resize, SoftmaxSpec, MAX_CLASSES,
    MAX_HEADS, SCHEMA_VERSION,
};

#[cfg(feature = "inference")]
use graph::{Graph, GraphSpec};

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
    /// A path the manifest names is not a regular file inside the bundle directory.
    #[error("{}: `{file}` {why}; a bundle is one directory of regular files", bundle.display())]
    NotInBundle {
        /// Bundle directory.
        bundle: PathBuf,
        /// The path as the manifest gives it.
        file: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// A file is larger than the runtime reads.
    #[error("{}: {file} is {size} bytes, more than the {limit} bytes mial reads", bundle.display())]
    TooLarge {
        /// Bundle directory.
        bundle: PathBuf,
        /// File inside the bundle.
        file: String,
        /// Its size (or how much was read before stopping).
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// A file the runtime needs is not in `[files]`, so no checksum covers it.
    #[error("{}/manifest.toml: `files` does not list {file}; every file mial reads must have a sha256 there", bundle.display())]
    Unlisted {
        /// Bundle directory.
        bundle: PathBuf,
        /// File inside the bundle.
        file: String,
    },
    /// A graph keeps tensor data outside its own file, where no checksum covers it.
    #[cfg(feature = "inference")]
    #[error("{}/{file}: tensor `{tensor}` keeps its data in another file ({location:?}); bundle graphs must carry their weights inline so that the manifest's sha256 covers every byte", bundle.display())]
    ExternalData {
        /// Bundle directory.
        bundle: PathBuf,
        /// Graph file.
        file: String,
        /// Name of the tensor.
        tensor: String,
        /// The external location it names.
        location: String,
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

/// Which vision graph a bundle runs: the exported f32 graph, or the optional int8 one
/// (`[int8]`, quantized after training). Everything after the vision graph is f32 either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// `vision.onnx` (default).
    #[default]
    F32,
    /// `[int8] vision`, checked against `[int8] golden` with [`crate::golden::INT8_TOLERANCE`].
    Int8,
}

impl Precision {
    /// The names the profile and the command line take.
    pub const NAMES: &'static [&'static str] = &["f32", "int8"];

    /// Parses `f32` or `int8`.
    pub fn from_name(name: &str) -> Option<Precision> {
        match name {
            "f32" => Some(Precision::F32),
            "int8" => Some(Precision::Int8),
            _ => None,
        }
    }

    /// The name, as [`Precision::from_name`] takes it.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Int8 => "int8",
        }
    }
}

/// A loaded, verified bundle: the manifest and the optimised graphs.
#[cfg(feature = "inference")]
pub struct Bundle {
    /// Directory the bundle was loaded from.
    pub dir: PathBuf,
    /// The validated manifest.
    pub manifest: Manifest,
    /// The vision graph it runs.
    pub precision: Precision,
    /// `vision.onnx` (or the int8 graph): x → g (or → f for regression bundles).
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

impl Manifest {
    /// Reads and validates `DIR/manifest.toml` without touching any other file.
    pub fn load(dir: &Path) -> Result<Manifest, BundleError> {
        let bytes = read_limited(dir, "manifest.toml", MAX_MANIFEST_BYTES)?;
        let text = String::from_utf8(bytes)
            .map_err(|_| BundleError::Toml { bundle: dir.to_path_buf(), message: "not UTF-8".into() })?;
        Manifest::parse(dir, &text)
    }

    /// Checks every listed file against its sha256, and that the graphs the bundle's kind
    /// requires are listed at all. Returns the bytes of those graphs (and of the int8 graph,
    /// when there is one), as checked: tract parses exactly what was hashed.
    pub fn verify_checksums(&self, dir: &Path) -> Result<BTreeMap<String, Vec<u8>>, BundleError> {
        let required = required_files(self);
        for file in &required {
            if !self.files.contains_key(*file) {
                return Err(BundleError::Invalid {
                    bundle: dir.to_path_buf(),
                    field: "files",
                    why: format!("does not list {file}"),
                });
            }
        }
        let int8 = self.int8.as_ref().map(|q| q.vision.as_str());
        let mut graphs = BTreeMap::new();
        for file in self.files.keys() {
            let bytes = read_verified(dir, self, file)?;
            if required.contains(&file.as_str()) || int8 == Some(file.as_str()) {
                graphs.insert(file.clone(), bytes);
            }
        }
        Ok(graphs)
    }

    /// Total number of classes over all action heads (the width of `prev` and `logits`).
    pub fn action_width(&self) -> usize {
        self.heads.iter().map(|h| h.values.len()).sum()
    }
}

#[cfg(feature = "inference")]
impl Bundle {
    /// Loads and verifies the bundle in `dir`, running `vision.onnx`.
    pub fn open(dir: impl AsRef<Path>) -> Result<Bundle, BundleError> {
        Bundle::open_with(dir, Precision::F32)
    }

    /// Loads and verifies the bundle in `dir`, running the vision graph of `precision`; a
    /// bundle without `[int8]` is refused for [`Precision::Int8`].
    pub fn open_with(dir: impl AsRef<Path>, precision: Precision) -> Result<Bundle, BundleError> {
        let dir = dir.as_ref();
        let manifest = Manifest::load(dir)?;
        let vision_file = match (precision, &manifest.int8) {
            (Precision::F32, _) => "vision.onnx".to_string(),
            (Precision::Int8, Some(q)) => q.vision.clone(),
            (Precision::Int8, None) => {
                return Err(BundleError::Invalid {
                    bundle: dir.to_path_buf(),
                    field: "int8",
                    why: "is absent, so the bundle has no int8 vision graph (precision = \"int8\" was asked for); \
                          add one with `python -m mial_train.quantize` or run it at f32"
                        .into(),
                })
            }
        };
        let mut graphs = manifest.verify_checksums(dir)?;
        let mut bytes = |file: &str| graphs.remove(file).expect("verify_checksums returns every required graph");
        let input = &manifest.input;
        let x_shape = [1, 3, input.height, input.width];
        let vision_bytes = bytes(&vision_file);
        let (vision, localize) = match &manifest.localization {
            LocalizationSpec::SpatialSoftmax(s) => {
                let g_shape = [1, s.channels, s.height, s.width];
                let vision = Graph::load(
                    dir,
                    &vision_bytes,
                    &GraphSpec::new(&vision_file, &[("x", &x_shape)], &[("g", &g_shape)]),
                )?;
                let localize = Graph::load(
                    dir,
                    &bytes("localize.onnx"),
                    &GraphSpec::new(
                        "localize.onnx",
                        &[("g", &g_shape)],
                        &[("f", &[1, 2]), ("heat", &[1, s.height, s.width])],
                    ),
                )?;
                (vision, Some(localize))
            }
            LocalizationSpec::Regression { .. } => {
                let vision = Graph::load(
                    dir,
                    &vision_bytes,
                    &GraphSpec::new(&vision_file, &[("x", &x_shape)], &[("f", &[1, 2])]),
                )?;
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
                &bytes("policy.onnx"),
                &GraphSpec::new(
                    "policy.onnx",
                    &[("f", &[1, 2]), ("c", &[1, state]), ("prev", &[1, width])],
                    &[("logits", &[1, width])],
                ),
            )?)
        };
        Ok(Bundle { dir: dir.to_path_buf(), manifest, precision, vision, localize, policy })
    }
}
