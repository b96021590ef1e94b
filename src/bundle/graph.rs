//! One ONNX graph loaded by tract at concrete shapes, with its reusable run state.
//!
//! The graph is optimised once, at load; the same [`TypedSimpleState`] serves every call
//! (no per-call `spawn`), and the input tensors are owned here and refilled in place.

use std::path::Path;
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

use super::BundleError;

/// What the contract says a graph's inputs and outputs are: names and shapes, all f32.
pub struct GraphSpec<'a> {
    file: &'a str,
    inputs: &'a [(&'a str, &'a [usize])],
    outputs: &'a [(&'a str, &'a [usize])],
}

impl<'a> GraphSpec<'a> {
    /// A spec for `file` with the given (name, shape) inputs and outputs.
    pub fn new(file: &'a str, inputs: &'a [(&'a str, &'a [usize])], outputs: &'a [(&'a str, &'a [usize])]) -> Self {
        GraphSpec { file, inputs, outputs }
    }
}

/// A loaded graph. Not `Clone`: each owner runs its own state.
pub struct Graph {
    file: String,
    plan: Arc<TypedRunnableModel>,
    state: TypedSimpleState,
    inputs: Vec<Arc<Tensor>>,
}

impl std::fmt::Debug for Graph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Graph").field("file", &self.file).finish()
    }
}

fn describe(shape: &[usize]) -> String {
    format!("f32 {shape:?}")
}

impl Graph {
    /// Parses `bytes` (the checksummed contents of `bundle/spec.file`), checks the graph
    /// against `spec`, optimises it. A panic inside tract is caught and reported as the
    /// graph's error: a hostile graph must not take the process down.
    pub fn load(bundle: &Path, bytes: &[u8], spec: &GraphSpec<'_>) -> Result<Graph, BundleError> {
        let onnx_err = |source: TractError| BundleError::Onnx {
            bundle: bundle.to_path_buf(),
            file: spec.file.to_string(),
            source,
        };
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| Graph::load_unguarded(bundle, bytes, spec))) {
            Ok(result) => result,
            Err(panic) => {
                let what = panic
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| panic.downcast_ref::<&str>().copied())
                    .unwrap_or("a panic");
                Err(onnx_err(TractError::msg(format!("tract panicked while loading the graph: {what}"))))
            }
        }
    }

    fn load_unguarded(bundle: &Path, bytes: &[u8], spec: &GraphSpec<'_>) -> Result<Graph, BundleError> {
        let file = spec.file.to_string();
        let onnx_err =
            |source: TractError| BundleError::Onnx { bundle: bundle.to_path_buf(), file: file.clone(), source };
        let onnx = super::fused::onnx();
        let proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(onnx_err)?;
        if let Some((tensor, location)) = proto.graph.as_ref().and_then(external_tensor) {
            return Err(BundleError::ExternalData { bundle: bundle.to_path_buf(), file, tensor, location });
        }
        // No model directory: tract then has nowhere to read external data from, a second
        // guard behind the check above.
        let mut model = onnx.model_for_proto_model(&proto).map_err(onnx_err)?;
        let name_err = |role, index, expected: &str, got: Option<&str>| BundleError::Name {
            bundle: bundle.to_path_buf(),
            file: spec.file.to_string(),
            role,
            index,
            expected: expected.to_string(),
            got: got.unwrap_or("<absent>").to_string(),
        };
        let shape_err = |role, name: &str, expected: String, got: String| BundleError::Shape {
            bundle: bundle.to_path_buf(),
            file: spec.file.to_string(),
            role,
            name: name.to_string(),
            expected,
            got,
        };

        let inputs = model.input_outlets().map_err(onnx_err)?.to_vec();
        for index in 0..inputs.len().max(spec.inputs.len()) {
            let got = inputs.get(index).map(|o| model.node(o.node).name.as_str());
            let expected = spec.inputs.get(index).map(|(n, _)| *n);
            if got != expected {
                return Err(name_err("input", index, expected.unwrap_or("<nothing>"), got));
            }
        }
        for (index, (name, shape)) in spec.inputs.iter().enumerate() {
            let fact = model.input_fact(index).map_err(onnx_err)?;
            if let Some(dt) = fact.datum_type.concretize() {
                if dt != f32::datum_type() {
                    return Err(shape_err("input", name, describe(shape), format!("{dt:?}")));
                }
            }
            // Exported graphs declare their input shapes; a graph traced at another size than
            // the manifest's is refused here rather than producing a feature map of the wrong size.
            if let Ok(Some(declared)) = fact.shape.as_concrete_finite() {
                if declared.as_slice() != *shape {
                    return Err(shape_err("input", name, describe(shape), describe(&declared)));
                }
            }
            model.set_input_fact(index, f32::fact(*shape).into()).map_err(onnx_err)?;
        }
        let outputs = model.output_outlets().map_err(onnx_err)?.to_vec();
        for index in 0..outputs.len().max(spec.outputs.len()) {
            let got = outputs.get(index).map(|o| model.outlet_label(*o).unwrap_or(&model.node(o.node).name));
            let expected = spec.outputs.get(index).map(|(n, _)| *n);
            if got != expected {
                return Err(name_err("output", index, expected.unwrap_or("<nothing>"), got));
            }
        }
        let typed = model.into_optimized().map_err(onnx_err)?;
        for (index, (name, shape)) in spec.outputs.iter().enumerate() {
            let fact = typed.output_fact(index).map_err(onnx_err)?;
            if fact.rank() != shape.len() {
                return Err(shape_err("output rank", name, shape.len().to_string(), fact.rank().to_string()));
            }
            if fact.datum_type != f32::datum_type() {
                return Err(shape_err("output", name, describe(shape), format!("{:?}", fact.datum_type)));
            }
            match fact.shape.as_concrete() {
                Some(got) if got == *shape => {}
                got => return Err(shape_err("output", name, describe(shape), format!("{got:?}"))),
            }
        }
        let plan = typed.into_runnable().map_err(onnx_err)?;
        let state = TypedSimpleState::new(&plan).map_err(onnx_err)?;
        let inputs = spec
            .inputs
            .iter()
            .map(|(_, shape)| Tensor::zero::<f32>(shape).map(Arc::new))
            .collect::<TractResult<Vec<_>>>()
            .map_err(onnx_err)?;
        Ok(Graph { file: spec.file.to_string(), plan, state, inputs })
    }

    /// The graph's file name inside its bundle.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The typed, optimised model (for `inspect`).
    pub fn model(&self) -> &TypedModel {
        self.plan.model()
    }

    /// Input `index` as a mutable slice, to be filled before [`Graph::run`].
    pub fn input_mut(&mut self, index: usize) -> &mut [f32] {
        let slot = &mut self.inputs[index];
        if Arc::get_mut(slot).is_none() {
            // tract still holds the previous call's input: detach rather than race it.
            *slot = Arc::new(slot.as_ref().clone());
        }
        Arc::get_mut(slot)
            .and_then(|t| t.to_plain_array_view_mut::<f32>().ok())
            .and_then(|v| v.into_slice())
            .expect("inputs are f32 tensors owned by this graph")
    }

    /// Runs the graph on the current inputs and returns its outputs.
    pub fn run(&mut self) -> TractResult<TVec<TValue>> {
        let inputs: TVec<TValue> = self.inputs.iter().map(|t| TValue::from_const(Arc::clone(t))).collect();
        self.state.run(inputs)
    }
}

/// The first tensor of `graph` (initializers, constants, sub-graphs) whose data lives outside
/// the ONNX file: its name and the location it names.
fn external_tensor(graph: &tract_onnx::pb::GraphProto) -> Option<(String, String)> {
    use tract_onnx::pb::TensorProto;
    let external = |t: &TensorProto| {
        let location = t.external_data.iter().find(|e| e.key == "location").map(|e| e.value.clone());
        (!t.external_data.is_empty() || t.data_location == Some(1))
            .then(|| (t.name.clone(), location.unwrap_or_else(|| "<unnamed>".into())))
    };
    let sparse = graph.sparse_initializer.iter().filter_map(|s| s.values.as_ref());
    if let Some(hit) = graph.initializer.iter().chain(sparse).find_map(external) {
        return Some(hit);
    }
    for node in &graph.node {
        for a in &node.attribute {
            if let Some(hit) = a.t.iter().chain(&a.tensors).find_map(external) {
                return Some(hit);
            }
            if let Some(hit) = a.g.iter().chain(&a.graphs).find_map(external_tensor) {
                return Some(hit);
            }
        }
    }
    None
}

/// The values of an f32 output tensor.
pub fn f32_values(v: &Tensor) -> TractResult<&[f32]> {
    v.try_as_plain_ram()?.as_slice::<f32>()
}

/// Threads for tract's matrix products when `MIAL_THREADS` is not set: with the
/// `multithread` feature every core but one (the capture and control threads keep one; on a
/// 4-core ARM board that is 3, what a 5 Hz paper trunk needs there: docs/arm.md), else 1.
pub fn default_threads() -> usize {
    if cfg!(feature = "multithread") {
        std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1).max(1))
    } else {
        1
    }
}

/// Sets how many threads tract's matrix products may use (process-wide, before graphs run).
/// Without the `multithread` feature, anything but 1 is refused.
pub fn set_threads(n: usize) -> Result<(), String> {
    #[cfg(feature = "multithread")]
    {
        use tract_linalg::multithread::{set_default_executor, set_threading_panel_threshold, Executor};
        set_default_executor(if n <= 1 { Executor::SingleThread } else { Executor::multithread(n) });
        // tract threads a product only above 64 panels; the paper trunk's convolutions are
        // smaller than that, so the gate is lowered (MIAL_PANEL_THRESHOLD overrides, for tuning).
        let panels = std::env::var("MIAL_PANEL_THRESHOLD").ok().and_then(|v| v.parse().ok()).unwrap_or(8);
        set_threading_panel_threshold(panels);
        Ok(())
    }
    #[cfg(not(feature = "multithread"))]
    match n {
        1 => Ok(()),
        _ => Err(format!("MIAL_THREADS={n}: this mial was built without the `multithread` feature")),
    }
}
