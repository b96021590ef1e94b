//! NEON (Advanced SIMD): four lanes in a `float32x4_t`.
//!
//! Not compiled on the x86 machines this project is developed on (no aarch64 standard
//! library is available there); the kernel it instantiates is the one tested on x86.

use std::arch::aarch64::*;

use super::vector::{self, F32Vec, Operands};

#[derive(Clone, Copy)]
pub(crate) struct Neon(float32x4_t);

// SAFETY: every method uses NEON only; the entry point is reached only after
// `std::arch::is_aarch64_feature_detected!("neon")` held (super::Kernel::detect).
unsafe impl F32Vec for Neon {
    const LANES: usize = 4;
    #[inline(always)]
    unsafe fn load(src: &[f32]) -> Self {
        assert!(src.len() >= 4);
        // SAFETY: four readable floats checked above; vld1q has no alignment need.
        Neon(unsafe { vld1q_f32(src.as_ptr()) })
    }
    #[inline(always)]
    unsafe fn store(self, dst: &mut [f32]) {
        assert!(dst.len() >= 4);
        // SAFETY: four writable floats checked above.
        unsafe { vst1q_f32(dst.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vdupq_n_f32(v) })
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vaddq_f32(self.0, o.0) })
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vsubq_f32(self.0, o.0) })
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vmulq_f32(self.0, o.0) })
    }
    #[inline(always)]
    unsafe fn mul_add(self, a: Self, b: Self) -> Self {
        // vfmaq_f32(acc, x, y) = acc + x·y.
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vfmaq_f32(b.0, self.0, a.0) })
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vmaxq_f32(self.0, o.0) })
    }
    #[inline(always)]
    unsafe fn min(self, o: Self) -> Self {
        // SAFETY: NEON is available (trait contract).
        Neon(unsafe { vminq_f32(self.0, o.0) })
    }
    #[inline(always)]
    unsafe fn round(self) -> Self {
        // SAFETY: NEON is available (trait contract); vrndnq rounds ties to even.
        Neon(unsafe { vrndnq_f32(self.0) })
    }
    #[inline(always)]
    unsafe fn pow2i(self) -> Self {
        // SAFETY: NEON is available (trait contract).
        unsafe {
            let n = vaddq_s32(vcvtq_s32_f32(self.0), vdupq_n_s32(127));
            Neon(vreinterpretq_f32_s32(vshlq_n_s32::<23>(n)))
        }
    }
    #[inline(always)]
    unsafe fn reduce_add(self) -> f32 {
        // SAFETY: NEON is available (trait contract).
        unsafe { vaddvq_f32(self.0) }
    }
    #[inline(always)]
    unsafe fn reduce_max(self) -> f32 {
        // SAFETY: NEON is available (trait contract).
        unsafe { vmaxvq_f32(self.0) }
    }
}

/// # Safety
/// The CPU must support NEON.
#[target_feature(enable = "neon")]
pub(crate) unsafe fn localize(op: &Operands<'_>, heat: &mut [f32]) -> (f32, f32) {
    // SAFETY: this function's contract is the kernel's.
    unsafe { vector::localize::<Neon>(op, heat) }
}

/// The ELU kernel on Neon.
///
/// # Safety
/// The CPU must support NEON.
#[target_feature(enable = "neon")]
pub(crate) unsafe fn elu(x: &mut [f32], alpha: f32) {
    // SAFETY: this function's contract is the kernel's.
    unsafe { vector::elu::<Neon>(x, alpha) }
}
