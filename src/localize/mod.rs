//! The localization layer: spatial softmax over g with an appended prior (paper §III).
//!
//! Every prior reduces to the one formula of docs/bundles.md,
//! `logits(i,j) = Σ_k w_k·g_k(i,j) + P(i,j)`, softmax over cells, `f = Σ p(i,j)·(x_j, y_i)`,
//! with P precomputed per cell when the localizer is built. The preference order of the
//! score map is therefore data: [`Localizer::set_order`] rebuilds P, and the trained weights
//! stay as they are.
//!
//! Kernels: [`reference`] is the scalar formula with `f32::exp`; the vector kernel
//! (`vector.rs`) is one generic source instantiated per instruction set. The best kernel is
//! chosen once ([`Kernel::detect`]), and `MIAL_LOCALIZE_KERNEL=scalar|avx2|avx512|neon`
//! forces one.

#[cfg(target_arch = "aarch64")]
mod aarch64_neon;
pub mod reference;
pub mod refine;
pub mod track;
mod vector;
#[cfg(target_arch = "x86_64")]
mod x86_avx2;
#[cfg(target_arch = "x86_64")]
mod x86_avx512;

use std::sync::OnceLock;

pub use refine::{Centre as RefineCentre, Refine};
pub use track::Track;

/// The positional prior appended to g before the 1×1 bottleneck.
#[derive(Debug, Clone, PartialEq)]
pub enum Prior {
    /// Plain spatial softmax (P = 0).
    None,
    /// One-hot position: the bottleneck's weights on the Hg·Wg one-hot channels, i.e. a
    /// learned value per cell.
    OneHot(Vec<f32>),
    /// 2D coordinate map: `P = a·x + b·y` at the cell centres.
    Coord {
        /// Weight of the x channel.
        a: f32,
        /// Weight of the y channel.
        b: f32,
    },
    /// The paper's score map: `P = weight · S(i,j)`, S frozen (0 at the first cell in the
    /// preference order, 1 at the last).
    Score {
        /// Learned weight of the score channel (negative: earlier cells preferred).
        weight: f32,
    },
}

impl Prior {
    /// Manifest names of the priors.
    pub const NAMES: &'static [&'static str] = &["none", "one-hot", "coord", "score"];

    /// The manifest name of this prior.
    pub fn name(&self) -> &'static str {
        match self {
            Prior::None => "none",
            Prior::OneHot(_) => "one-hot",
            Prior::Coord { .. } => "coord",
            Prior::Score { .. } => "score",
        }
    }

    /// The learned parameters, for validation and reporting.
    pub fn parameters(&self) -> Box<dyn Iterator<Item = &f32> + '_> {
        match self {
            Prior::None => Box::new(std::iter::empty()),
            Prior::OneHot(t) => Box::new(t.iter()),
            Prior::Coord { a, b } => Box::new([a, b].into_iter()),
            Prior::Score { weight } => Box::new(std::iter::once(weight)),
        }
    }
}

/// Preference order of the score map: which instance wins when several are in view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// Row by row from the top left (the paper's raster scan).
    Raster,
    /// Column by column from the top left.
    ColumnMajor,
    /// Raster order backwards: the bottom-right instance wins.
    ReverseRaster,
}

impl Order {
    /// Manifest and CLI names of the orders.
    pub const NAMES: &'static [&'static str] = &["raster", "column-major", "reverse-raster"];

    /// Parses a manifest/CLI name.
    pub fn from_name(name: &str) -> Option<Order> {
        match name {
            "raster" => Some(Order::Raster),
            "column-major" => Some(Order::ColumnMajor),
            "reverse-raster" => Some(Order::ReverseRaster),
            _ => None,
        }
    }

    /// The manifest/CLI name.
    pub fn name(self) -> &'static str {
        Order::NAMES[self as usize]
    }

    /// Score S of cell (i, j) on an h×w map: 0.0 for the first cell in this order, 1.0 for the last.
    pub fn score(self, i: usize, j: usize, h: usize, w: usize) -> f32 {
        let rank = match self {
            Order::Raster => i * w + j,
            Order::ColumnMajor => j * h + i,
            Order::ReverseRaster => h * w - 1 - (i * w + j),
        };
        rank as f32 / (h * w - 1).max(1) as f32
    }
}

/// Feature-map geometry and the coordinate of each row and column (`unit-cell-centre`:
/// `(j + 0.5) / Wg`, so f is in image fractions whatever the map size).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Rows Hg.
    pub height: usize,
    /// Columns Wg.
    pub width: usize,
    /// x of each column.
    pub xs: Vec<f32>,
    /// y of each row.
    pub ys: Vec<f32>,
}

impl Grid {
    /// The unit-cell-centre grid of an h×w map.
    pub fn new(height: usize, width: usize) -> Grid {
        let centre = |n: usize| (0..n).map(move |k| (k as f32 + 0.5) / n as f32);
        Grid { height, width, xs: centre(width).collect(), ys: centre(height).collect() }
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.height * self.width
    }

    /// The prior P per cell, flat in raster layout.
    pub fn prior_table(&self, prior: &Prior, order: Order) -> Vec<f32> {
        let (h, w) = (self.height, self.width);
        (0..h)
            .flat_map(|i| (0..w).map(move |j| (i, j)))
            .map(|(i, j)| match prior {
                Prior::None => 0.0,
                Prior::OneHot(table) => table[i * w + j],
                Prior::Coord { a, b } => a * self.xs[j] + b * self.ys[i],
                Prior::Score { weight } => weight * order.score(i, j, h, w),
            })
            .collect()
    }
}

/// A localization kernel implementation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// [`reference::localize`].
    Scalar,
    /// Eight lanes, x86_64 with AVX2 and FMA.
    Avx2,
    /// Sixteen lanes, x86_64 with AVX-512F.
    Avx512,
    /// Four lanes, aarch64 NEON.
    Neon,
}

/// Why a kernel could not be chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum KernelError {
    /// `MIAL_LOCALIZE_KERNEL` names no kernel.
    #[error("MIAL_LOCALIZE_KERNEL names no kernel (expected one of scalar, avx2, avx512, neon, auto)")]
    UnknownName,
    /// The named kernel needs instructions this CPU lacks.
    #[error("the {0:?} localization kernel is not supported by this CPU")]
    Unsupported(Kernel),
}

/// Operand lengths that disagree with the localizer's geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("feature map has {got} values, the localizer expects {expected} (channels × Hg × Wg)")]
pub struct FeatureMapSize {
    /// channels × Hg × Wg.
    pub expected: usize,
    /// Length passed in.
    pub got: usize,
}

impl Kernel {
    /// Every kernel, best last.
    pub const ALL: [Kernel; 4] = [Kernel::Scalar, Kernel::Neon, Kernel::Avx2, Kernel::Avx512];

    /// Name used by `MIAL_LOCALIZE_KERNEL` and the logs.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
            Kernel::Neon => "neon",
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn is_supported(self) -> bool {
        match self {
            Kernel::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon => std::arch::is_aarch64_feature_detected!("neon"),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// The kernel named by `MIAL_LOCALIZE_KERNEL` (`auto` or unset: the best supported).
    pub fn from_env() -> Result<Kernel, KernelError> {
        let name = std::env::var("MIAL_LOCALIZE_KERNEL").unwrap_or_default();
        let wanted = match name.as_str() {
            "" | "auto" => return Ok(Kernel::best()),
            other => Kernel::ALL.into_iter().find(|k| k.name() == other).ok_or(KernelError::UnknownName)?,
        };
        if wanted.is_supported() {
            Ok(wanted)
        } else {
            Err(KernelError::Unsupported(wanted))
        }
    }

    /// The fastest kernel this CPU supports.
    pub fn best() -> Kernel {
        Kernel::ALL.into_iter().rev().find(|k| k.is_supported()).unwrap_or(Kernel::Scalar)
    }

    /// The kernel chosen once per process (environment first, then detection).
    pub fn detect() -> Result<Kernel, KernelError> {
        static CHOSEN: OnceLock<Result<Kernel, KernelError>> = OnceLock::new();
        *CHOSEN.get_or_init(Kernel::from_env)
    }

    /// Runs this kernel. Lengths must already agree (checked by [`Localizer`] and callers).
    pub fn run(self, grid: &Grid, tables: &CellTables, g: &[f32], weights: &[f32], heat: &mut [f32]) -> (f32, f32) {
        let op = vector::Operands { g, weights, prior: &tables.prior, xs: &tables.xs, ys: &tables.ys };
        let cells = grid.cells();
        assert!(g.len() == weights.len() * cells && heat.len() == cells && tables.prior.len() == cells);
        match self {
            Kernel::Scalar => reference::localize(grid, g, weights, &tables.prior, heat),
            // SAFETY: `is_supported` ran the CPU feature detection for this kernel; the
            // assert above and the kernel's own slice indexing keep every access in bounds.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 if self.is_supported() => unsafe { x86_avx2::localize(&op, heat) },
            // SAFETY: as above, for AVX-512F.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 if self.is_supported() => unsafe { x86_avx512::localize(&op, heat) },
            // SAFETY: as above, for NEON.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon if self.is_supported() => unsafe { aarch64_neon::localize(&op, heat) },
            _ => {
                let _ = op;
                reference::localize(grid, g, weights, &tables.prior, heat)
            }
        }
    }
}

impl Kernel {
    /// ELU in place over `x` with this kernel (the vision graph's fused activation,
    /// `crate::bundle::fused`); an unsupported kernel runs the scalar reference.
    pub fn elu(self, x: &mut [f32], alpha: f32) {
        match self {
            // SAFETY: `is_supported` ran the CPU feature detection for this kernel; the
            // kernel indexes only inside `x`.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 if self.is_supported() => unsafe { x86_avx2::elu(x, alpha) },
            // SAFETY: as above, for AVX-512F.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 if self.is_supported() => unsafe { x86_avx512::elu(x, alpha) },
            // SAFETY: as above, for NEON.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon if self.is_supported() => unsafe { aarch64_neon::elu(x, alpha) },
            _ => reference::elu(x, alpha),
        }
    }
}

/// Per-cell tables the vector kernel streams: the prior and each cell's (x, y).
#[derive(Debug, Clone, PartialEq)]
pub struct CellTables {
    /// P per cell.
    pub prior: Vec<f32>,
    /// x per cell.
    pub xs: Vec<f32>,
    /// y per cell.
    pub ys: Vec<f32>,
}

impl CellTables {
    /// Tables for `grid` with the given prior and order.
    pub fn new(grid: &Grid, prior: &Prior, order: Order) -> CellTables {
        let w = grid.width;
        CellTables {
            prior: grid.prior_table(prior, order),
            xs: (0..grid.cells()).map(|n| grid.xs[n % w]).collect(),
            ys: (0..grid.cells()).map(|n| grid.ys[n / w]).collect(),
        }
    }
}

/// Why the order cannot be changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the preference order is learned into the {prior} prior; only the score prior takes a deploy-time order")]
pub struct OrderNotConfigurable {
    /// The bundle's prior.
    pub prior: &'static str,
}

/// The localization stage: owns its tables and the ĝ buffer; [`Localizer::locate`]
/// allocates nothing.
#[derive(Debug, Clone)]
pub struct Localizer {
    grid: Grid,
    prior: Prior,
    order: Order,
    weights: Vec<f32>,
    tables: CellTables,
    heat: Vec<f32>,
    kernel: Kernel,
    refine: Option<Refine>,
    track: Option<Track>,
    /// The last first-softmax f, while tracking; `tracked` holds P plus its bump (allocated once).
    last: Option<(f32, f32)>,
    tracked: CellTables,
}

impl Localizer {
    /// A localizer for `channels` feature channels on an h×w map.
    pub fn new(
        channels: usize,
        height: usize,
        width: usize,
        weights: Vec<f32>,
        prior: Prior,
        order: Order,
        kernel: Kernel,
    ) -> Localizer {
        assert_eq!(weights.len(), channels, "one bottleneck weight per channel");
        let grid = Grid::new(height, width);
        let tables = CellTables::new(&grid, &prior, order);
        let heat = vec![0.0; grid.cells()];
        let tracked = tables.clone();
        Localizer { grid, prior, order, weights, tables, heat, kernel, refine: None, track: None, last: None, tracked }
    }

    /// Refines f inside the chosen instance's window after the softmax ([`Refine`]; default:
    /// none, the paper's f).
    pub fn set_refine(&mut self, refine: Option<Refine>) {
        if let Some(r) = &refine {
            assert_eq!(r.weights.len(), self.weights.len(), "one refine weight per channel");
        }
        self.refine = refine;
    }

    /// Keeps the last frame's instance ahead on the next ([`Track`]; default: none, each
    /// frame on its own as in the paper). Starts afresh, as [`Localizer::reset_track`].
    pub fn set_track(&mut self, track: Option<Track>) {
        self.track = track;
        self.last = None;
    }

    /// Forgets the last f: the next frame is located on its own (a new episode, a scene
    /// unrelated to the last).
    pub fn reset_track(&mut self) {
        self.last = None;
    }

    /// Runs the same tables through another kernel (parity runs compare them on one bundle).
    pub fn set_kernel(&mut self, kernel: Kernel) {
        self.kernel = kernel;
    }

    /// Changes the score map's preference order (rebuilds P; not for the frame path).
    pub fn set_order(&mut self, order: Order) -> Result<(), OrderNotConfigurable> {
        if order == self.order {
            return Ok(());
        }
        if !matches!(self.prior, Prior::Score { .. }) {
            return Err(OrderNotConfigurable { prior: self.prior.name() });
        }
        self.order = order;
        self.tables = CellTables::new(&self.grid, &self.prior, order);
        self.tracked = self.tables.clone();
        Ok(())
    }

    /// Localizes one feature map `g` (`channels × Hg × Wg`, channel-major), returning
    /// f = (x, y) in unit image coordinates. ĝ is kept for [`Localizer::heat`].
    pub fn locate(&mut self, g: &[f32]) -> Result<(f32, f32), FeatureMapSize> {
        let expected = self.weights.len() * self.grid.cells();
        if g.len() != expected {
            return Err(FeatureMapSize { expected, got: g.len() });
        }
        let tables = match (self.track, self.last) {
            (Some(t), Some(last)) => {
                t.add_bump(&self.grid, &self.tables.prior, last, &mut self.tracked.prior);
                &self.tracked
            }
            _ => &self.tables,
        };
        let first = self.kernel.run(&self.grid, tables, g, &self.weights, &mut self.heat);
        let f = match &self.refine {
            Some(r) => r.apply(&self.grid, tables, &self.weights, g, first),
            None => first,
        };
        if self.track.is_some() {
            // The first softmax's f, not the refined one ([`Track`]).
            self.last = Some(first);
        }
        Ok(f)
    }

    /// ĝ of the last [`Localizer::locate`], raster layout.
    pub fn heat(&self) -> &[f32] {
        &self.heat
    }

    /// The map geometry.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The kernel in use.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The preference order in use.
    pub fn order(&self) -> Order {
        self.order
    }
}
