//! Times a `vision.onnx` in tract as mial loads it (f32), with tract's channel-last rewrite of
//! the convolutions (nhwc), or translated to f16, and can list the optimised graph's ops: the
//! measurements behind README "Latency" (what was tried).
//!
//!     cargo run --release --example vision_variants -- models/paper-score-120/vision.onnx 120 f16
//!
//! Arguments: the graph, the input side (square), `f32` (default), `nhwc` or `f16`. `RUNS=N` sets the
//! timed runs (default 60); `SHOW=1` prints every node of the optimised graph.

use std::sync::Arc;
use std::time::Instant;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::floats::FloatPrecisionTranslator;
use tract_onnx::tract_core::transform::ModelTransform;

fn median_ms(plan: &Arc<TypedRunnableModel>, input: Tensor, runs: usize) -> TractResult<f64> {
    let mut state = TypedSimpleState::new(plan)?;
    let inputs: TVec<TValue> = tvec!(input.into());
    for _ in 0..runs / 10 + 1 {
        state.run(inputs.clone())?;
    }
    let mut ms = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        state.run(inputs.clone())?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok(ms[ms.len() / 2])
}

fn main() -> TractResult<()> {
    // As the mial binary runs (src/heap.rs).
    mial::heap::keep_freed_memory();
    let args: Vec<String> = std::env::args().collect();
    let (Some(path), Some(side)) = (args.get(1), args.get(2).and_then(|s| s.parse::<usize>().ok())) else {
        eprintln!("usage: vision_variants VISION.onnx SIDE [f32|nhwc|f16]");
        std::process::exit(2);
    };
    let variant = args.get(3).map_or("f32", String::as_str);
    let runs = std::env::var("RUNS").ok().and_then(|r| r.parse().ok()).unwrap_or(60);
    let shape = [1, 3, side, side];
    let mut typed =
        tract_onnx::onnx().model_for_path(path)?.with_input_fact(0, f32::fact(shape).into())?.into_typed()?;
    let input = match variant {
        "f32" => Tensor::zero::<f32>(&shape)?,
        "nhwc" => {
            // tract's own layout rewrite: every convolution channel-last, moves around it.
            let nhwc = tract_onnx::tract_core::transform::get_transform("conv_nhwc")?
                .ok_or_else(|| TractError::msg("this tract has no conv_nhwc transform"))?;
            // After declutter: declutter folds a lone Conv's moves straight back.
            typed.declutter()?;
            nhwc.transform(&mut typed)?;
            Tensor::zero::<f32>(&shape)?
        }
        "f16" => {
            FloatPrecisionTranslator::new(f32::datum_type(), f16::datum_type()).transform(&mut typed)?;
            Tensor::zero::<f16>(&shape)?
        }
        other => return Err(TractError::msg(format!("variant {other}: expected f32, nhwc or f16"))),
    };
    let optimised = if variant == "nhwc" {
        typed.optimize()?;
        typed
    } else {
        typed.into_optimized()?
    };
    if std::env::var_os("SHOW").is_some() {
        for node in optimised.nodes() {
            println!("{} {}", node.name, node.op.name());
        }
    }
    let plan = optimised.into_runnable()?;
    println!("{variant}: median {:.2} ms over {runs} runs", median_ms(&plan, input, runs)?);
    Ok(())
}
