//! The thin vector trait every instruction set implements, and the one generic kernel.
//!
//! The kernel below is the only SIMD source: x86 (AVX2+FMA, AVX-512) and aarch64 (NEON)
//! each contribute one small file that implements [`F32Vec`] and a `#[target_feature]`
//! entry point. What is tested on x86 is therefore the same kernel text that runs on ARM;
//! only the dozen lane primitives differ. Tails shorter than a vector run through the same
//! code with the one-lane [`Lane1`] implementation, so no element takes another path.

/// A vector of `LANES` f32 values.
///
/// # Safety
/// Implementations may use instructions that not every CPU has. Every method may be called
/// only on a CPU that supports the instruction set the implementation names; callers
/// establish that by run-time detection before the first call (see `super::Kernel`).
pub(crate) unsafe trait F32Vec: Copy {
    /// Number of f32 lanes.
    const LANES: usize;
    /// Loads `LANES` values from the start of `src`; `src.len() >= LANES`.
    unsafe fn load(src: &[f32]) -> Self;
    /// Stores `LANES` values to the start of `dst`; `dst.len() >= LANES`.
    unsafe fn store(self, dst: &mut [f32]);
    /// All lanes set to `v`.
    unsafe fn splat(v: f32) -> Self;
    /// Lane-wise `self + o`.
    unsafe fn add(self, o: Self) -> Self;
    /// Lane-wise `self - o`.
    unsafe fn sub(self, o: Self) -> Self;
    /// Lane-wise `self * o`.
    unsafe fn mul(self, o: Self) -> Self;
    /// Lane-wise `self * a + b`, fused where the ISA has it.
    unsafe fn mul_add(self, a: Self, b: Self) -> Self;
    /// Lane-wise maximum.
    unsafe fn max(self, o: Self) -> Self;
    /// Lane-wise minimum.
    unsafe fn min(self, o: Self) -> Self;
    /// Round to nearest, ties to even.
    unsafe fn round(self) -> Self;
    /// `2^n` for lanes holding integers `n` in [-126, 127].
    unsafe fn pow2i(self) -> Self;
    /// Sum of the lanes.
    unsafe fn reduce_add(self) -> f32;
    /// Maximum of the lanes.
    unsafe fn reduce_max(self) -> f32;
}

/// One lane in a plain `f32`: the tail of every vector kernel, and the portable kernel.
#[derive(Clone, Copy)]
pub(crate) struct Lane1(f32);

// SAFETY: plain scalar arithmetic, valid on every CPU.
unsafe impl F32Vec for Lane1 {
    const LANES: usize = 1;
    #[inline(always)]
    unsafe fn load(src: &[f32]) -> Self {
        Lane1(src[0])
    }
    #[inline(always)]
    unsafe fn store(self, dst: &mut [f32]) {
        dst[0] = self.0;
    }
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        Lane1(v)
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        Lane1(self.0 + o.0)
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        Lane1(self.0 - o.0)
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        Lane1(self.0 * o.0)
    }
    #[inline(always)]
    unsafe fn mul_add(self, a: Self, b: Self) -> Self {
        // Not `f32::mul_add`: without FMA hardware that is a slow libm call.
        Lane1(self.0 * a.0 + b.0)
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        Lane1(self.0.max(o.0))
    }
    #[inline(always)]
    unsafe fn min(self, o: Self) -> Self {
        Lane1(self.0.min(o.0))
    }
    #[inline(always)]
    unsafe fn round(self) -> Self {
        Lane1(self.0.round_ties_even())
    }
    #[inline(always)]
    unsafe fn pow2i(self) -> Self {
        Lane1(f32::from_bits((((self.0 as i32) + 127) as u32) << 23))
    }
    #[inline(always)]
    unsafe fn reduce_add(self) -> f32 {
        self.0
    }
    #[inline(always)]
    unsafe fn reduce_max(self) -> f32 {
        self.0
    }
}

/// `exp(x)` to about 2 ulp (Cephes' expf: range reduction by ln 2, degree-5 polynomial).
/// Inputs are clamped to [-87.3, 88], so the result never goes subnormal or infinite.
#[inline(always)]
unsafe fn exp<V: F32Vec>(x: V) -> V {
    // SAFETY: the caller guarantees V's instruction set (trait contract).
    unsafe {
        let x = x.min(V::splat(88.0)).max(V::splat(-87.336_55));
        let n = x.mul(V::splat(std::f32::consts::LOG2_E)).round();
        let r = n.mul_add(V::splat(-0.693_359_4), x);
        let r = n.mul_add(V::splat(2.121_944_4e-4), r);
        let mut p = V::splat(1.987_569_1e-4);
        p = p.mul_add(r, V::splat(1.398_199_9e-3));
        p = p.mul_add(r, V::splat(8.333_452e-3));
        p = p.mul_add(r, V::splat(4.166_579_6e-2));
        p = p.mul_add(r, V::splat(1.666_666_5e-1));
        p = p.mul_add(r, V::splat(0.5));
        let y = p.mul_add(r.mul(r), r).add(V::splat(1.0));
        y.mul(n.pow2i())
    }
}

/// Borrowed operands of one localization, all flat over the Hg×Wg cells.
pub(crate) struct Operands<'a> {
    /// Feature map, channel-major: `channels × cells`.
    pub g: &'a [f32],
    /// Bottleneck weight per channel.
    pub weights: &'a [f32],
    /// The prior P per cell.
    pub prior: &'a [f32],
    /// x coordinate of each cell.
    pub xs: &'a [f32],
    /// y coordinate of each cell.
    pub ys: &'a [f32],
}

/// Partial sums of pass 2 over a range of cells.
#[derive(Clone, Copy)]
struct Sums {
    total: f32,
    x: f32,
    y: f32,
}

/// Pass 1 over `range`: logits into `out`, returns their maximum.
#[inline(always)]
unsafe fn logits_pass<V: F32Vec>(op: &Operands<'_>, out: &mut [f32], start: usize, end: usize) -> f32 {
    let cells = op.prior.len();
    // SAFETY: V's instruction set is guaranteed by the caller; every slice passed to
    // load/store starts at `i` with `i + LANES <= end <= cells`, so it holds LANES values.
    unsafe {
        let mut vmax = V::splat(f32::NEG_INFINITY);
        let mut i = start;
        while i + V::LANES <= end {
            let mut acc = V::load(&op.prior[i..]);
            for (k, w) in op.weights.iter().enumerate() {
                acc = V::splat(*w).mul_add(V::load(&op.g[k * cells + i..]), acc);
            }
            acc.store(&mut out[i..]);
            vmax = vmax.max(acc);
            i += V::LANES;
        }
        vmax.reduce_max()
    }
}

/// Pass 2 over `range`: `out` ← exp(out − max), and the weighted sums.
#[inline(always)]
unsafe fn exp_pass<V: F32Vec>(op: &Operands<'_>, out: &mut [f32], max: f32, start: usize, end: usize) -> Sums {
    // SAFETY: as in `logits_pass`; ranges never reach past `end`.
    unsafe {
        let m = V::splat(max);
        let (mut s, mut sx, mut sy) = (V::splat(0.0), V::splat(0.0), V::splat(0.0));
        let mut i = start;
        while i + V::LANES <= end {
            let e = exp(V::load(&out[i..]).sub(m));
            e.store(&mut out[i..]);
            s = s.add(e);
            sx = e.mul_add(V::load(&op.xs[i..]), sx);
            sy = e.mul_add(V::load(&op.ys[i..]), sy);
            i += V::LANES;
        }
        Sums { total: s.reduce_add(), x: sx.reduce_add(), y: sy.reduce_add() }
    }
}

/// Pass 3: `out` ← out · k (turns exp values into the normalised map ĝ).
#[inline(always)]
unsafe fn scale_pass<V: F32Vec>(out: &mut [f32], k: f32, start: usize, end: usize) {
    // SAFETY: as in `logits_pass`.
    unsafe {
        let kv = V::splat(k);
        let mut i = start;
        while i + V::LANES <= end {
            V::load(&out[i..]).mul(kv).store(&mut out[i..]);
            i += V::LANES;
        }
    }
}

/// The kernel: `logits = Σ_k w_k g_k + P`, softmax over cells, `f = Σ p·(x, y)`.
/// Writes ĝ into `heat` and returns `(fx, fy)`.
///
/// # Safety
/// The CPU must support `V`'s instruction set. Slice lengths are checked by the caller
/// (`super::Localizer`) and again by the slice indexing here.
#[inline(always)]
pub(crate) unsafe fn localize<V: F32Vec>(op: &Operands<'_>, heat: &mut [f32]) -> (f32, f32) {
    let cells = op.prior.len();
    let body = cells - cells % V::LANES;
    // SAFETY: forwarded from this function's contract; Lane1 runs on every CPU.
    unsafe {
        let max = logits_pass::<V>(op, heat, 0, body).max(logits_pass::<Lane1>(op, heat, body, cells));
        let a = exp_pass::<V>(op, heat, max, 0, body);
        let b = exp_pass::<Lane1>(op, heat, max, body, cells);
        let total = a.total + b.total;
        let inv = 1.0 / total;
        scale_pass::<V>(heat, inv, 0, body);
        scale_pass::<Lane1>(heat, inv, body, cells);
        ((a.x + b.x) * inv, (a.y + b.y) * inv)
    }
}

/// ELU in place, `x` if `x > 0` else `alpha · (exp(x) − 1)`, written without a branch or a
/// lane select: `max(x, 0) + alpha · (exp(min(x, 0)) − 1)`, since `exp(0)` is exactly 1 here.
/// x86's max/min and `f32::max` return the other operand for a NaN, so `x − x` (0, or NaN for
/// a NaN or infinite x) is added to keep a non-finite value from turning into a finite one.
#[inline(always)]
unsafe fn elu_range<V: F32Vec>(x: &mut [f32], alpha: f32, start: usize, end: usize) {
    // SAFETY: as in `logits_pass`: every load/store starts at `i` with `i + LANES <= end`.
    unsafe {
        let (zero, one, a) = (V::splat(0.0), V::splat(1.0), V::splat(alpha));
        let mut i = start;
        while i + V::LANES <= end {
            let v = V::load(&x[i..]);
            let neg = exp(v.min(zero)).sub(one).mul(a);
            v.max(zero).add(neg).add(v.sub(v)).store(&mut x[i..]);
            i += V::LANES;
        }
    }
}

/// The fused ELU of the vision graph (`crate::bundle::fused`) over all of `x`.
///
/// # Safety
/// The CPU must support `V`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn elu<V: F32Vec>(x: &mut [f32], alpha: f32) {
    let body = x.len() - x.len() % V::LANES;
    let len = x.len();
    // SAFETY: forwarded from this function's contract; Lane1 runs on every CPU.
    unsafe {
        elu_range::<V>(x, alpha, 0, body);
        elu_range::<Lane1>(x, alpha, body, len);
    }
}
