//! mial's own fused ops for tract, applied where a bundle's graph is parsed.
//!
//! tract expands ONNX `Elu` into five typed nodes (exp, subtract one, multiply by alpha, a
//! comparison and a select), four of which write a frame-sized buffer of their own; on the
//! paper trunk that was about a tenth of a frame. [`FusedElu`] is one in-place element-wise
//! op whose kernel is the localizer's SIMD `exp` (`crate::localize::Kernel::elu`: AVX-512,
//! AVX2 or NEON from the same source, the scalar reference elsewhere), chosen once by
//! [`Kernel::detect`]. `MIAL_FUSED_ELU=0` keeps tract's own expansion, so the two can be timed
//! side by side from one binary (`models/train/compare_vision.sh`).

use tract_onnx::model::ParsingContext;
use tract_onnx::pb::NodeProto;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::{bail, tvec, Cost};
use tract_onnx::tract_core::ops::element_wise::{ElementWiseMiniOp, ElementWiseOp};
use tract_onnx::tract_hir::infer::InferenceOp;
use tract_onnx::tract_hir::ops::element_wise::ElementWiseIntoHir;
use tract_onnx::Onnx;

use crate::localize::Kernel;

/// ONNX `Elu(alpha)` as one pass over the tensor, in place.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedElu {
    /// The slope of the negative side, ONNX's `alpha` (1.0 when the node does not say).
    pub alpha: f32,
}

// `alpha` is never NaN (the parser refuses a non-finite one), so equality is reflexive.
impl Eq for FusedElu {}

impl ElementWiseMiniOp for FusedElu {
    fn name(&self) -> String {
        "MialFusedElu".to_string()
    }

    fn eval_in_place(&self, t: &mut Tensor, _out_dt: Option<DatumType>) -> TractResult<()> {
        let kernel = Kernel::detect().unwrap_or(Kernel::Scalar);
        kernel.elu(t.try_as_plain_ram_mut()?.as_slice_mut::<f32>()?, self.alpha);
        Ok(())
    }

    fn eval_out_of_place(&self, t: &Tensor, out_dt: Option<DatumType>) -> TractResult<Tensor> {
        let mut out = t.clone();
        self.eval_in_place(&mut out, out_dt)?;
        Ok(out)
    }

    fn output_type(&self, input_type: DatumType) -> Option<DatumType> {
        // f32 only: a graph of another type is refused at load, not computed wrongly.
        (input_type == f32::datum_type()).then_some(input_type)
    }

    fn cost_per_element(&self, dt: DatumType) -> TVec<(Cost, usize)> {
        tvec!((Cost::FMA(dt), 8))
    }
}

/// Whether bundles load with the fused ELU: on unless `MIAL_FUSED_ELU=0`.
pub fn enabled() -> bool {
    std::env::var("MIAL_FUSED_ELU").map(|v| v != "0").unwrap_or(true)
}

/// The ONNX parser mial loads graphs with: [`onnx_with`]`(`[`enabled`]`())`.
pub fn onnx() -> Onnx {
    onnx_with(enabled())
}

/// tract's ONNX parser, with `Elu` parsed into [`FusedElu`] when `fuse` holds.
pub fn onnx_with(fuse: bool) -> Onnx {
    let mut onnx = tract_onnx::onnx();
    if fuse {
        onnx.op_register.insert("Elu", elu);
    }
    onnx
}

fn elu(_ctx: &ParsingContext, node: &NodeProto) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    let alpha = node.get_attr_opt("alpha")?.unwrap_or(1.0f32);
    if !alpha.is_finite() {
        bail!("Elu node {:?} has alpha {alpha}", node.name);
    }
    Ok((ElementWiseOp(Box::new(FusedElu { alpha }), None).into_hir(), vec![]))
}
