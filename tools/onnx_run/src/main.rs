//! onnx_run MODEL SPEC OUT: runs MODEL in tract on the inputs SPEC names (a JSON list of
//! {"name", "file": raw little-endian f32, "shape"}, in the model's input order) and writes OUT:
//! {"outputs": {name: values}, "order": [names], "metadata": {key: value}}, the format of
//! tests/export.rs's ONNX Runtime script.

use anyhow::{Context, Result};
use serde_json::{Value, json};
use tract_onnx::prelude::*;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, spec, out] = &args[..] else { anyhow::bail!("usage: onnx_run MODEL SPEC OUT") };
    let spec: Vec<Value> = serde_json::from_str(spec).context("SPEC")?;
    let onnx = tract_onnx::onnx();
    let mut m = onnx.model_for_path(model)?;
    let mut feed = TVec::new();
    for (i, input) in spec.iter().enumerate() {
        let shape: Vec<usize> = serde_json::from_value(input["shape"].clone())?;
        let bytes = std::fs::read(input["file"].as_str().context("file")?)?;
        let v: Vec<f32> = bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
        m = m.with_input_fact(i, f32::fact(&shape).into())?;
        feed.push(Tensor::from_shape(&shape, &v)?.into_tvalue());
    }
    let plan = m.into_optimized()?.into_runnable()?;
    let names: Vec<String> = plan
        .model()
        .output_outlets()?
        .iter()
        .map(|o| plan.model().outlet_label(*o).map_or_else(|| plan.model().node(o.node).name.clone(), str::to_string))
        .collect();
    let results = plan.run(feed)?;
    let mut outputs = serde_json::Map::new();
    for (name, r) in names.iter().zip(&results) {
        outputs.insert(name.clone(), json!(r.as_slice::<f32>()?));
    }
    let proto = onnx.proto_model_for_path(model)?;
    let metadata: serde_json::Map<String, Value> = proto.metadata_props.into_iter().map(|p| (p.key, Value::String(p.value))).collect();
    std::fs::write(out, json!({"outputs": outputs, "order": names, "metadata": metadata}).to_string())?;
    Ok(())
}
