//! `manifest.toml`: parsed with serde into raw structs, then validated into typed specs.
//!
//! Enumerated fields are read as strings and checked here, so that an unknown value is
//! reported with its dotted field name and the values that are allowed, not as a serde
//! message about an enum.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::BundleError;
use crate::localize::{refine, track, Kernel, Localizer, Order, Prior, Refine, RefineCentre, Track};

/// The newest manifest schema this runtime understands.
pub const SCHEMA_VERSION: u32 = 1;

/// Most classes one action head may have: fixed so an action fits on the stack.
pub const MAX_CLASSES: usize = 4;
/// Most action heads.
pub const MAX_HEADS: usize = 4;

/// Largest input side in pixels (the paper's images are 64 and 120; a camera frame is
/// resized to the input, so nothing needs more). Every size is bounded before tract sees it.
pub const MAX_INPUT_SIDE: usize = 1024;
/// Most channels of g.
pub const MAX_CHANNELS: usize = 1024;
/// Largest feature-map side.
pub const MAX_MAP_SIDE: usize = 256;
/// Most golden cases.
pub const MAX_GOLDEN_CASES: usize = 100;
/// Most entries of the state vector.
pub const MAX_STATE: usize = 64;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawManifest {
    #[allow(dead_code)] // checked from the raw table before this struct is parsed
    pub schema: u32,
    pub name: String,
    pub input: RawInput,
    pub localization: RawLocalization,
    pub actions: Option<RawActions>,
    pub state: Option<RawState>,
    pub golden: Option<RawGolden>,
    pub int8: Option<RawInt8>,
    #[serde(default)]
    pub source: toml::Table,
    pub files: BTreeMap<String, String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawInput {
    pub width: u32,
    pub height: u32,
    pub channel_order: String,
    pub resize: String,
    pub mean: [f32; 3],
    pub std: [f32; 3],
    /// [x, y, width, height] of the frame region the model sees, in frame pixels.
    pub crop: Option<[u32; 4]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLocalization {
    pub kind: String,
    pub method: Option<String>,
    pub prior: Option<String>,
    pub order: Option<String>,
    pub coordinates: String,
    pub channels: Option<usize>,
    pub height: Option<usize>,
    pub width: Option<usize>,
    #[serde(default)]
    pub weights: Vec<f32>,
    #[serde(default)]
    pub bias: f32,
    pub table: Option<Vec<f32>>,
    pub a: Option<f32>,
    pub b: Option<f32>,
    pub score_weight: Option<f32>,
    pub refine_radius: Option<usize>,
    pub refine_weights: Option<Vec<f32>>,
    pub refine_centre: Option<String>,
    pub track_weight: Option<f32>,
    pub track_sigma: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawActions {
    pub autoregressive: bool,
    pub head: Vec<RawHead>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawHead {
    pub name: String,
    pub values: Vec<i32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawState {
    pub layout: Vec<String>,
    /// Documentation for people reading the manifest; the runtime does not convert units.
    #[serde(default)]
    #[allow(dead_code)]
    pub units: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawGolden {
    pub cases: usize,
    pub dir: String,
}

/// `[int8]`: the two names mial reads; every other key is the quantizer's provenance
/// (calibration data, frames, method), kept for `mial inspect` like `[source]`.
#[derive(Debug, Deserialize)]
pub(crate) struct RawInt8 {
    pub vision: String,
    pub golden: String,
    #[serde(flatten)]
    pub provenance: toml::Table,
}

/// The optional int8 vision graph (`python -m mial_train.quantize`, docs/bundles.md "int8").
#[derive(Debug, Clone, PartialEq)]
pub struct Int8Spec {
    /// The quantized graph, a drop-in replacement of `vision.onnx` (same input and output).
    pub vision: String,
    /// Folder of golden outputs computed by onnxruntime on the quantized graph, for the same
    /// cases (images, `x`, state) as `[golden]`.
    pub golden: String,
    /// Calibration provenance, free-form.
    pub provenance: toml::Table,
}

/// Channel order of the image tensor `x`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelOrder {
    /// Red, green, blue (what PyTorch image pipelines usually feed).
    Rgb,
    /// Blue, green, red (OpenCV's order).
    Bgr,
}

/// How a camera frame of another size is brought to the model's input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resize {
    /// Frames must already have the model's size.
    None,
    /// Nearest-neighbour sampling at pixel centres (`src = floor((dst + 0.5) * scale)`).
    Nearest,
}

/// What the vision graph expects as input.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSpec {
    /// Width of `x` in pixels.
    pub width: usize,
    /// Height of `x` in pixels.
    pub height: usize,
    /// Channel order of `x`.
    pub channel_order: ChannelOrder,
    /// Resize rule for frames of another size.
    pub resize: Resize,
    /// Per-channel mean subtracted after scaling pixels to [0, 1].
    pub mean: [f32; 3],
    /// Per-channel divisor applied after the mean.
    pub std: [f32; 3],
    /// The frame region `[x, y, width, height]` (pixels) cut out before the resize rule
    /// applies; `None` takes the whole frame.
    pub crop: Option<[usize; 4]>,
}

/// The spatial-softmax layer's learned parameters, folded into the one formula of docs/bundles.md.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftmaxSpec {
    /// Number of channels of `g`.
    pub channels: usize,
    /// Feature-map height `Hg`.
    pub height: usize,
    /// Feature-map width `Wg`.
    pub width: usize,
    /// The 1×1 bottleneck weight of each channel of `g`.
    pub weights: Vec<f32>,
    /// The bottleneck bias; it cancels in the softmax and is kept only for reporting.
    pub bias: f32,
    /// The prior appended to `g`.
    pub prior: Prior,
    /// The preference order the bundle was trained with.
    pub order: Order,
    /// f refined inside the chosen instance's window (`refine_radius`, `refine_weights`;
    /// beyond the paper, absent: off).
    pub refine: Option<Refine>,
    /// The last frame's instance kept ahead on the next (`track_weight`, `track_sigma`;
    /// beyond the paper, absent: off).
    pub track: Option<Track>,
}

impl SoftmaxSpec {
    /// The localizer this spec describes, run by `kernel` (the kernels themselves know nothing
    /// of bundles: the dependency points from the bundle format down to the stage).
    pub fn localizer(&self, kernel: Kernel) -> Localizer {
        let mut loc = Localizer::new(
            self.channels,
            self.height,
            self.width,
            self.weights.clone(),
            self.prior.clone(),
            self.order,
            kernel,
        );
        loc.set_refine(self.refine.clone());
        loc.set_track(self.track);
        loc
    }
}

/// How the bundle turns `g` into `f`.
#[derive(Debug, Clone, PartialEq)]
pub enum LocalizationSpec {
    /// Spatial softmax (with a prior) run by mial's SIMD kernel.
    SpatialSoftmax(SoftmaxSpec),
    /// `f` is computed inside `vision.onnx` (the FC and conv baselines of Table I).
    Regression {
        /// The baseline's name (`fc` or `conv`).
        method: String,
    },
}

/// One action head: its name and the value each class stands for.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadSpec {
    /// Name, such as `dx` or `gripper`.
    pub name: String,
    /// Value of each class, in logit order.
    pub values: Vec<i32>,
}

/// A validated manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct Manifest {
    /// The bundle's name.
    pub name: String,
    /// Input tensor description.
    pub input: InputSpec,
    /// Localization layer.
    pub localization: LocalizationSpec,
    /// Action heads in autoregressive order; empty for localization-only bundles.
    pub heads: Vec<HeadSpec>,
    /// Names of the state vector entries fed to the policy.
    pub state_layout: Vec<String>,
    /// Number of golden cases and the directory they live in.
    pub golden: Option<(usize, String)>,
    /// The int8 vision graph, if the bundle has one.
    pub int8: Option<Int8Spec>,
    /// Where the bundle came from (free-form, reported by `inspect`).
    pub source: toml::Table,
    /// sha256 (hex) of every file in the bundle, by relative path.
    pub files: BTreeMap<String, String>,
}

fn pick<T: Copy>(
    bundle: &Path,
    field: &'static str,
    found: &str,
    table: &[(&'static str, T)],
    allowed: &'static [&'static str],
) -> Result<T, BundleError> {
    table.iter().find(|(name, _)| *name == found).map(|(_, v)| *v).ok_or_else(|| BundleError::InvalidValue {
        bundle: bundle.to_path_buf(),
        field,
        found: found.to_string(),
        allowed,
    })
}

fn require<T>(bundle: &Path, field: &'static str, v: Option<T>) -> Result<T, BundleError> {
    v.ok_or_else(|| BundleError::MissingField { bundle: bundle.to_path_buf(), field })
}

fn invalid(bundle: &Path, field: &'static str, why: String) -> BundleError {
    BundleError::Invalid { bundle: bundle.to_path_buf(), field, why }
}

impl Manifest {
    /// Parses and validates manifest text; `bundle` is only used to name errors.
    pub fn parse(bundle: &Path, text: &str) -> Result<Manifest, BundleError> {
        // Read the schema first so that a newer manifest is reported as such, not as
        // whatever field this version happens to not know.
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| BundleError::Toml { bundle: bundle.to_path_buf(), message: e.to_string() })?;
        match table.get("schema").and_then(|v| v.as_integer()) {
            Some(v) if v > SCHEMA_VERSION as i64 => {
                return Err(BundleError::SchemaTooNew {
                    bundle: bundle.to_path_buf(),
                    found: v,
                    supported: SCHEMA_VERSION,
                })
            }
            Some(v) if v >= 1 => {}
            _ => return Err(invalid(bundle, "schema", "must be an integer ≥ 1".into())),
        }
        let raw: RawManifest = toml::from_str(text)
            .map_err(|e| BundleError::Toml { bundle: bundle.to_path_buf(), message: e.to_string() })?;
        Self::validate(bundle, raw)
    }

    fn validate(bundle: &Path, raw: RawManifest) -> Result<Manifest, BundleError> {
        let input = Self::validate_input(bundle, &raw.input)?;
        let localization = Self::validate_localization(bundle, raw.localization)?;
        let (heads, state_layout) = match raw.actions {
            None => (Vec::new(), Vec::new()),
            Some(actions) => {
                if !actions.autoregressive {
                    return Err(invalid(
                        bundle,
                        "actions.autoregressive",
                        "only autoregressive policies are supported".into(),
                    ));
                }
                let bad = |h: &RawHead| h.values.len() < 2 || h.values.len() > MAX_CLASSES;
                if actions.head.is_empty() || actions.head.len() > MAX_HEADS || actions.head.iter().any(bad) {
                    return Err(invalid(
                        bundle,
                        "actions.head",
                        format!("need 1 to {MAX_HEADS} heads, each with 2 to {MAX_CLASSES} values"),
                    ));
                }
                let state = require(bundle, "state", raw.state)?;
                let heads = actions.head.into_iter().map(|h| HeadSpec { name: h.name, values: h.values }).collect();
                (heads, state.layout)
            }
        };
        if state_layout.len() > MAX_STATE {
            return Err(invalid(
                bundle,
                "state.layout",
                format!("has {} entries; at most {MAX_STATE}", state_layout.len()),
            ));
        }
        if raw.files.is_empty() {
            return Err(invalid(bundle, "files", "lists no file".into()));
        }
        for (file, hash) in &raw.files {
            if let Some(why) = super::files::lexical_problem(file) {
                return Err(BundleError::NotInBundle { bundle: bundle.to_path_buf(), file: file.clone(), why });
            }
            if hash.len() != 64 || !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(invalid(bundle, "files", format!("{file}: not a sha256 hex digest")));
            }
        }
        if let Some(g) = &raw.golden {
            if let Some(why) = super::files::lexical_problem(&g.dir) {
                return Err(invalid(
                    bundle,
                    "golden.dir",
                    format!("{:?} {why}; it must name a folder inside the bundle", g.dir),
                ));
            }
            if g.cases > MAX_GOLDEN_CASES {
                return Err(invalid(bundle, "golden.cases", format!("is {}; at most {MAX_GOLDEN_CASES}", g.cases)));
            }
        }
        let int8 = raw.int8.map(|q| Self::validate_int8(bundle, q, &raw.files, raw.golden.is_some())).transpose()?;
        Ok(Manifest {
            name: raw.name,
            input,
            localization,
            heads,
            state_layout,
            golden: raw.golden.map(|g| (g.cases, g.dir)),
            int8,
            source: raw.source,
            files: raw.files,
        })
    }

    fn validate_input(bundle: &Path, input: &RawInput) -> Result<InputSpec, BundleError> {
        let side = 1..=MAX_INPUT_SIDE as u32;
        if !side.contains(&input.width) || !side.contains(&input.height) {
            return Err(invalid(
                bundle,
                "input.width",
                format!("{}×{}: each side must be 1 to {MAX_INPUT_SIDE}", input.width, input.height),
            ));
        }
        if input.std.iter().any(|s| !s.is_finite() || *s == 0.0) || input.mean.iter().any(|m| !m.is_finite()) {
            return Err(invalid(bundle, "input.std", "mean/std must be finite, std non-zero".into()));
        }
        Ok(InputSpec {
            width: input.width as usize,
            height: input.height as usize,
            channel_order: pick(
                bundle,
                "input.channel_order",
                &input.channel_order,
                &[("rgb", ChannelOrder::Rgb), ("bgr", ChannelOrder::Bgr)],
                &["rgb", "bgr"],
            )?,
            resize: pick(
                bundle,
                "input.resize",
                &input.resize,
                &[("none", Resize::None), ("nearest", Resize::Nearest)],
                &["none", "nearest"],
            )?,
            mean: input.mean,
            std: input.std,
            crop: match input.crop {
                Some([_, _, 0, _] | [_, _, _, 0]) => {
                    return Err(invalid(bundle, "input.crop", "width and height must be at least 1".into()))
                }
                Some([x, y, w, h]) if x.saturating_add(w) > 4096 || y.saturating_add(h) > 4096 => {
                    return Err(invalid(
                        bundle,
                        "input.crop",
                        "must lie inside a 4096×4096 frame (the largest camera mial takes)".into(),
                    ))
                }
                c => c.map(|c| c.map(|v| v as usize)),
            },
        })
    }

    fn validate_int8(
        bundle: &Path,
        q: RawInt8,
        files: &BTreeMap<String, String>,
        golden: bool,
    ) -> Result<Int8Spec, BundleError> {
        if !files.contains_key(&q.vision) {
            return Err(invalid(bundle, "int8.vision", format!("{:?} is not listed in `files`", q.vision)));
        }
        if let Some(why) = super::files::lexical_problem(&q.golden) {
            return Err(invalid(
                bundle,
                "int8.golden",
                format!("{:?} {why}; it must name a folder inside the bundle", q.golden),
            ));
        }
        if !golden {
            // The int8 cases reuse `[golden]`'s images and inputs; without them nothing checks the graph.
            return Err(invalid(bundle, "int8", "needs `[golden]`: its cases are the int8 graph's inputs".into()));
        }
        Ok(Int8Spec { vision: q.vision, golden: q.golden, provenance: q.provenance })
    }

    fn validate_localization(bundle: &Path, raw: RawLocalization) -> Result<LocalizationSpec, BundleError> {
        const KINDS: &[&str] = &["spatial-softmax", "regression"];
        let softmax =
            pick(bundle, "localization.kind", &raw.kind, &[("spatial-softmax", true), ("regression", false)], KINDS)?;
        if !softmax {
            return Ok(LocalizationSpec::Regression { method: require(bundle, "localization.method", raw.method)? });
        }
        if raw.coordinates != "unit-cell-centre" {
            return Err(BundleError::InvalidValue {
                bundle: bundle.to_path_buf(),
                field: "localization.coordinates",
                found: raw.coordinates,
                allowed: &["unit-cell-centre"],
            });
        }
        let channels = require(bundle, "localization.channels", raw.channels)?;
        let height = require(bundle, "localization.height", raw.height)?;
        let width = require(bundle, "localization.width", raw.width)?;
        if !(1..=MAX_CHANNELS).contains(&channels) {
            return Err(invalid(
                bundle,
                "localization.channels",
                format!("is {channels}; allowed 1 to {MAX_CHANNELS}"),
            ));
        }
        if !(1..=MAX_MAP_SIDE).contains(&height) || !(1..=MAX_MAP_SIDE).contains(&width) {
            return Err(invalid(
                bundle,
                "localization.height",
                format!("{height}×{width}: each side must be 1 to {MAX_MAP_SIDE}"),
            ));
        }
        if raw.weights.len() != channels {
            return Err(invalid(
                bundle,
                "localization.weights",
                format!("has {} values for {channels} channels", raw.weights.len()),
            ));
        }
        let refine = validate_refine(bundle, raw.refine_radius, raw.refine_weights, raw.refine_centre, channels)?;
        let track = validate_track(bundle, raw.track_weight, raw.track_sigma, height.max(width))?;
        let prior_name = require(bundle, "localization.prior", raw.prior)?;
        let prior = match prior_name.as_str() {
            "none" => Prior::None,
            "one-hot" => {
                let table = require(bundle, "localization.table", raw.table)?;
                if table.len() != height * width {
                    return Err(invalid(
                        bundle,
                        "localization.table",
                        format!("has {} values for a {height}×{width} map", table.len()),
                    ));
                }
                Prior::OneHot(table)
            }
            "coord" => Prior::Coord {
                a: require(bundle, "localization.a", raw.a)?,
                b: require(bundle, "localization.b", raw.b)?,
            },
            "score" => Prior::Score { weight: require(bundle, "localization.score_weight", raw.score_weight)? },
            other => {
                return Err(BundleError::InvalidValue {
                    bundle: bundle.to_path_buf(),
                    field: "localization.prior",
                    found: other.to_string(),
                    allowed: Prior::NAMES,
                })
            }
        };
        let order_name = raw.order.unwrap_or_else(|| "raster".into());
        let order = Order::from_name(&order_name).ok_or_else(|| BundleError::InvalidValue {
            bundle: bundle.to_path_buf(),
            field: "localization.order",
            found: order_name,
            allowed: Order::NAMES,
        })?;
        let finite = raw.weights.iter().chain(prior.parameters()).all(|v| v.is_finite());
        if !finite {
            return Err(invalid(bundle, "localization.weights", "parameters must be finite".into()));
        }
        Ok(LocalizationSpec::SpatialSoftmax(SoftmaxSpec {
            channels,
            height,
            width,
            weights: raw.weights,
            bias: raw.bias,
            prior,
            order,
            refine,
            track,
        }))
    }
}

/// `refine_radius`, `refine_weights` and `refine_centre`: radius and weights both or neither
/// (the centre only with them), a radius of 1 to MAX_RADIUS cells, one finite weight per
/// channel, a centre of [`RefineCentre::NAMES`] (default `f`).
fn validate_refine(
    bundle: &Path,
    radius: Option<usize>,
    weights: Option<Vec<f32>>,
    centre: Option<String>,
    channels: usize,
) -> Result<Option<Refine>, BundleError> {
    let (radius, weights) = match (radius, weights) {
        (None, None) if centre.is_none() => return Ok(None),
        (Some(r), Some(w)) => (r, w),
        (_, None) => return require(bundle, "localization.refine_weights", None),
        (None, Some(_)) => return require(bundle, "localization.refine_radius", None),
    };
    if !(1..=refine::MAX_RADIUS).contains(&radius) {
        let why = format!("is {radius}; allowed 1 to {} cells", refine::MAX_RADIUS);
        return Err(invalid(bundle, "localization.refine_radius", why));
    }
    if weights.len() != channels || !weights.iter().all(|v| v.is_finite()) {
        let why = format!("needs {channels} finite values (one per channel), has {:?}", weights);
        return Err(invalid(bundle, "localization.refine_weights", why));
    }
    let centre = match centre {
        None => RefineCentre::default(),
        Some(name) => RefineCentre::from_name(&name).ok_or_else(|| BundleError::InvalidValue {
            bundle: bundle.to_path_buf(),
            field: "localization.refine_centre",
            found: name,
            allowed: RefineCentre::NAMES,
        })?,
    };
    Ok(Some(Refine { radius, weights, centre }))
}

/// `track_weight` and `track_sigma`: both or neither, a weight above 0 and at most
/// [`track::MAX_WEIGHT`] logits, a σ above 0 and at most the map's longer side, in cells.
fn validate_track(
    bundle: &Path,
    weight: Option<f32>,
    sigma: Option<f32>,
    side: usize,
) -> Result<Option<Track>, BundleError> {
    let (weight, sigma) = match (weight, sigma) {
        (None, None) => return Ok(None),
        (Some(w), Some(s)) => (w, s),
        (_, None) => return require(bundle, "localization.track_sigma", None),
        (None, Some(_)) => return require(bundle, "localization.track_weight", None),
    };
    if !(weight > 0.0 && weight <= track::MAX_WEIGHT) {
        let why = format!("is {weight}; allowed above 0 up to {} logits", track::MAX_WEIGHT);
        return Err(invalid(bundle, "localization.track_weight", why));
    }
    if !(sigma > 0.0 && sigma <= side as f32) {
        return Err(invalid(
            bundle,
            "localization.track_sigma",
            format!("is {sigma}; allowed above 0 up to {side} cells"),
        ));
    }
    Ok(Some(Track { weight, sigma }))
}
