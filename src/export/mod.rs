//! Trained policies as ONNX models (docs/deploy.md): the teacher's actor (its mean action) and the
//! student in inference mode (BatchNorm with its running statistics, no dropout), each with what a
//! robot program needs to drive it in the model's metadata.
//!
//! | model   | input        | shape           | output   | shape   |
//! |---------|--------------|-----------------|----------|---------|
//! | teacher | observations | (batch, 14)     | action   | (batch, 6) |
//! | student | images       | (batch, 6, H, W) | action  | (batch, 6) |
//! |         | hand         | (batch, 7)      | box_pose | (batch, 7) |

pub mod onnx;

use crate::config::{BcConfig, Config};
use crate::ops::keypoints::grid;
use crate::ops::vals;
use crate::rl::networks::Mlp;
use crate::rl::networks::student::{Encoder, Student};
use anyhow::{Result, bail};
use burn::nn::Linear;
use onnx::{Attr, Graph};

/// One dense layer (Burn keeps the weight as (in, out), Gemm's B without transposing).
fn linear(g: &mut Graph, l: &Linear, x: &str, relu: bool) -> String {
    let [i, o] = l.weight.dims();
    let w = g.floats("weight", &[i, o], &vals(l.weight.val()));
    let b = match &l.bias {
        Some(b) => g.floats("bias", &[o], &vals(b.val())),
        None => g.floats("bias", &[o], &vec![0.0; o]),
    };
    let y = g.op("Gemm", &[x, &w, &b], &[]);
    if relu { g.op("Relu", &[&y], &[]) } else { y }
}

/// An MLP, ReLU between its layers.
fn mlp(g: &mut Graph, m: &Mlp, x: &str) -> String {
    let layers = m.layers();
    layers.iter().enumerate().fold(x.to_string(), |h, (i, l)| linear(g, l, &h, i + 1 < layers.len()))
}

/// The teacher's actor: observations (batch, 14) -> action (batch, 6).
pub fn teacher(actor: &Mlp, metadata: &[(String, String)]) -> Vec<u8> {
    let mut g = Graph::default();
    let a = mlp(&mut g, actor, "observations");
    g.node("Identity", &[&a], "action", &[]);
    let obs = actor.layers()[0].weight.dims()[0];
    g.model("teacher", &[("observations", vec![None, Some(obs)])], &[("action", vec![None, Some(6)])], metadata)
}

/// One view's CNN: (m, 3, H, W) -> (m, features), as `Encoder::forward` in inference mode.
fn encoder(g: &mut Graph, e: &Encoder, x: &str) -> Result<String> {
    let mut h = x.to_string();
    for (c, n) in e.convs.iter().zip(&e.norms) {
        let w = c.weight.val();
        let dims = w.dims();
        let w = g.floats("conv_weight", &dims, &vals(w));
        let Some(bias) = &c.bias else { bail!("a convolution without a bias") };
        let b = g.floats("conv_bias", &[dims[0]], &vals(bias.val()));
        let s = c.stride[0] as i64;
        h = g.op(
            "Conv",
            &[&h, &w, &b],
            &[("kernel_shape", Attr::Ints(vec![3, 3])), ("pads", Attr::Ints(vec![1; 4])), ("strides", Attr::Ints(vec![s, s]))],
        );
        // BatchNormalization's inputs in its order: scale, bias, running mean, running variance
        let stats = [n.gamma.val(), n.beta.val(), n.running_mean.value(), n.running_var.value()].map(vals);
        let [gamma, beta, mean, var] = stats.map(|v| g.floats("batch_norm", &[dims[0]], &v));
        h = g.op("BatchNormalization", &[&h, &gamma, &beta, &mean, &var], &[("epsilon", Attr::Float(n.epsilon as f32))]);
        h = g.op("Relu", &[&h], &[]);
    }
    Ok(h)
}

/// The student: images (batch, 6, H, W) and hand (batch, 7) -> action (batch, 6) and its estimate
/// of the box, box_pose (batch, 7) (`StudentOut::box_estimate`).
pub fn student(s: &Student, cfg: &BcConfig, image: [usize; 3], metadata: &[(String, String)]) -> Result<Vec<u8>> {
    let [ch, h, w] = image;
    if ch != 6 {
        bail!("the student reads two RGB views (6 channels), not {ch}");
    }
    let mut g = Graph::default();
    // both views through the shared CNN as one batch: rows 2i (left) and 2i + 1 (right)
    let views = g.ints("shape", &[-1, 3, h as i64, w as i64]);
    let x = g.op("Reshape", &["images", &views], &[]);
    let maps = encoder(&mut g, &s.encoder, &x)?;
    let c = Encoder::channels(cfg);
    // the last maps' size: each stride-2 convolution after the first halves it (padding 1)
    let (mut mh, mut mw) = (h, w);
    for conv in s.encoder.convs.iter().skip(1) {
        (mh, mw) = ((mh - 1) / conv.stride[0] + 1, (mw - 1) / conv.stride[1] + 1);
    }
    if mh % cfg.pool != 0 || mw % cfg.pool != 0 {
        bail!("maps of {mh} x {mw} do not divide into {} x {} cells: ONNX has no adaptive pooling", cfg.pool, cfg.pool);
    }
    let k = [(mh / cfg.pool) as i64, (mw / cfg.pool) as i64];
    let pooled = g.op("AveragePool", &[&maps], &[("kernel_shape", Attr::Ints(k.to_vec())), ("strides", Attr::Ints(k.to_vec()))]);
    let mut per_view = g.op("Flatten", &[&pooled], &[("axis", Attr::Int(1))]);
    if let Some(gain) = &s.encoder.keypoint_gain {
        // the spatial softmax: expected (column, row) of each channel, all columns first
        let flat = g.ints("shape", &[-1, c as i64, (mh * mw) as i64]);
        let flat = g.op("Reshape", &[&maps, &flat], &[]);
        let gain = g.floats("keypoint_gain", &[1, c, 1], &vals(gain.val()));
        let scaled = g.op("Mul", &[&flat, &gain], &[]);
        let p = g.op("Softmax", &[&scaled], &[("axis", Attr::Int(2))]);
        let (u, v) = grid(mh, mw);
        let uv: Vec<f32> = u.iter().zip(&v).flat_map(|(a, b)| [*a, *b]).collect();
        let uv = g.floats("grid", &[mh * mw, 2], &uv);
        let e = g.op("MatMul", &[&p, &uv], &[]);
        let e = g.op("Transpose", &[&e], &[("perm", Attr::Ints(vec![0, 2, 1]))]);
        let rows = g.ints("shape", &[-1, 2 * c as i64]);
        let kp = g.op("Reshape", &[&e, &rows], &[]);
        per_view = g.op("Concat", &[&per_view, &kp], &[("axis", Attr::Int(1))]);
    }
    let features = s.fusion.weight.dims()[0] / 2;
    let pair = g.ints("shape", &[-1, 2 * features as i64]);
    let both = g.op("Reshape", &[&per_view, &pair], &[]);
    let fused = linear(&mut g, &s.fusion, &both, true);
    let with_hand = g.op("Concat", &[&fused, "hand"], &[("axis", Attr::Int(1))]);
    let action = mlp(&mut g, &s.action, &with_hand);
    g.node("Identity", &[&action], "action", &[]);
    // the pose head's estimates (batch, views, 7)
    let (poses, n_views) = match cfg.stereo_pose {
        true => (mlp(&mut g, &s.pose, &fused), 1),
        false => (mlp(&mut g, &s.pose, &per_view), 2),
    };
    let shape = g.ints("shape", &[-1, n_views, 7]);
    let poses = g.op("Reshape", &[&poses, &shape], &[]);
    box_estimate(&mut g, &poses, n_views as usize);
    let io = |n: usize| vec![None, Some(n)];
    Ok(g.model(
        "student",
        &[("images", vec![None, Some(6), Some(h), Some(w)]), ("hand", io(7))],
        &[("action", io(6)), ("box_pose", io(7))],
        metadata,
    ))
}

/// `StudentOut::box_estimate` of the estimates (batch, views, 7), written to "box_pose".
fn box_estimate(g: &mut Graph, poses: &str, views: usize) {
    let slice = |g: &mut Graph, x: &str, from: i64, to: i64, axis: i64| {
        let (a, b, ax) = (g.ints("start", &[from]), g.ints("end", &[to]), g.ints("axis", &[axis]));
        g.op("Slice", &[x, &a, &b, &ax], &[])
    };
    let sum = |g: &mut Graph, x: &str, axis: i64, keep: bool| {
        let ax = g.ints("axes", &[axis]);
        g.op("ReduceSum", &[x, &ax], &[("keepdims", Attr::Int(keep as i64))])
    };
    // x / (|x| + 1e-8) along `axis`
    let unit = |g: &mut Graph, x: &str, axis: i64| {
        let sq = g.op("Mul", &[x, x], &[]);
        let norm = sum(g, &sq, axis, true);
        let norm = g.op("Sqrt", &[&norm], &[]);
        let eps = g.floats("eps", &[1], &[1e-8]);
        let norm = g.op("Add", &[&norm, &eps], &[]);
        g.op("Div", &[x, &norm], &[])
    };
    // 1 where d >= 0, else -1
    let sign = |g: &mut Graph, d: &str| {
        let (zero, one, minus) = (g.floats("zero", &[1], &[0.0]), g.floats("one", &[1], &[1.0]), g.floats("minus_one", &[1], &[-1.0]));
        let ge = g.op("GreaterOrEqual", &[d, &zero], &[]);
        g.op("Where", &[&ge, &one, &minus], &[])
    };
    let pos = slice(g, poses, 0, 3, 2);
    let pos = sum(g, &pos, 1, false);
    let mean = g.floats("inverse_views", &[1], &[1.0 / views as f32]);
    let pos = g.op("Mul", &[&pos, &mean], &[]);
    let q = slice(g, poses, 3, 7, 2);
    let q = unit(g, &q, 2);
    // each view's quaternion turned to the first's sign, summed, normalised, then x >= 0
    let first = slice(g, &q, 0, 1, 1);
    let dot = g.op("Mul", &[&q, &first], &[]);
    let dot = sum(g, &dot, 2, true);
    let s = sign(g, &dot);
    let q = g.op("Mul", &[&q, &s], &[]);
    let q = sum(g, &q, 1, false);
    let q = unit(g, &q, 1);
    let x = slice(g, &q, 1, 2, 1);
    let s = sign(g, &x);
    let q = g.op("Mul", &[&q, &s], &[]);
    g.node("Concat", &[&pos, &q], "box_pose", &[("axis", Attr::Int(1))]);
}

/// What a robot program needs to drive the model, as the model's metadata.
pub fn metadata(cfg: &Config, stage: &str, checkpoint: &str) -> Vec<(String, String)> {
    let cams = serde_json::to_string(&cfg.render.cameras).expect("cameras as JSON");
    let mut m = vec![
        ("stage", stage.to_string()),
        ("checkpoint", checkpoint.to_string()),
        ("config", cfg.to_toml()),
        ("control_period_s", format!("{}", cfg.sim.dt)),
        (
            "action",
            format!(
                "(batch, 6): per control step, a change of the hand's position (3, m) and orientation (3, axis-angle, rad), both in the world frame, each action times control.action_scale = {}; joint targets by damped least squares (ik.damping = {}), the fingers open",
                cfg.control.action_scale, cfg.ik.damping
            ),
        ),
    ];
    match stage {
        "rl" => m.push((
            "observations",
            "(batch, 14), unscaled: the fingers' midpoint minus the box's centre (3, m), the left finger's quaternion (4, w x y z), the box's centre (3, m) and quaternion (4, w x y z), world frame".into(),
        )),
        _ => {
            m.push((
                "images",
                "(batch, 6, H, W), channels first: the left camera's RGB, then the right's, each in [0, 1] (8-bit colour / 255), no other normalisation".into(),
            ));
            m.push(("hand", "(batch, 7): the hand link's position (m) and quaternion (w x y z), world frame".into()));
            m.push(("box_pose", "(batch, 7): where the student sees the box: its centre (m) and quaternion (w x y z), world frame".into()));
            m.push(("cameras", cams));
        }
    }
    m.into_iter().map(|(k, v)| (format!("grasp_gpu.{k}"), v)).collect()
}
