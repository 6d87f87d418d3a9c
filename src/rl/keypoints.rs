//! The student's keypoints (a spatial softmax, see `bc::keypoints`) as one Burn backend extension op
//! on the CPU backend (Flex). Composed of Burn's ops, the softmax, the two expectations and their
//! backward make about two dozen passes over the last convolution's maps, each into a new tensor; here
//! a map's 16 x 16 values stay in cache: the forward reads the maps once and writes only the
//! coordinates, the backward reads them once more (recomputing the softmax) and writes their
//! gradient. Other backends keep Burn's ops; tested against them in src/rl/bc.rs.
//!
//! | tensor | shape         | meaning                                                        |
//! |--------|---------------|----------------------------------------------------------------|
//! | x      | (n, c, h, w)  | the maps                                                       |
//! | gain   | (c)           | each channel's inverse temperature                             |
//! | out    | (n, 2 c)      | per channel, the expected column, then (after all c) the row, in [-1, 1] |

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::conv::{tensor, values};

#[backend_extension(Flex, Autodiff)]
pub trait KeypointsBackend: Backend {
    /// (n, c, h, w) maps and (c) gains -> (n, 2 c) expected positions.
    fn keypoints(x: FloatTensor<Self>, gain: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The gradients of x and of the gains, given the positions'.
    fn keypoints_backward(x: FloatTensor<Self>, gain: FloatTensor<Self>, grad: FloatTensor<Self>)
    -> (FloatTensor<Self>, FloatTensor<Self>);
}

/// The keypoints of Flex tensors; differentiable with respect to x and the gains.
pub fn keypoints(x: Tensor<4>, gain: Tensor<1>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as KeypointsBackend>::keypoints(x.into_dispatch(), gain.into_dispatch()))
}

/// Position i of m along an axis, in [-1, 1] (the middle for m = 1).
fn coordinate(i: usize, m: usize) -> f32 {
    if m > 1 { 2.0 * i as f32 / (m - 1) as f32 - 1.0 } else { 0.0 }
}

/// One map's softmax weights (into p, unnormalised) and their sum, and the expected (column, row).
fn softmax_expect(x: &[f32], gain: f32, u: &[f32], v: &[f32], p: &mut [f32]) -> (f32, f32, f32) {
    let top = x.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(gain * x));
    let (mut sum, mut eu, mut ev) = (0f32, 0f32, 0f32);
    for (((p, &x), &u), &v) in p.iter_mut().zip(x).zip(u).zip(v) {
        *p = (gain * x - top).exp();
        sum += *p;
        eu += *p * u;
        ev += *p * v;
    }
    (sum, eu / sum, ev / sum)
}

/// The maps' coordinates: column, then row, of every position (h w each).
pub(super) fn grid(h: usize, w: usize) -> (Vec<f32>, Vec<f32>) {
    ((0..h * w).map(|k| coordinate(k % w, w)).collect(), (0..h * w).map(|k| coordinate(k / w, h)).collect())
}

impl KeypointsBackend for Flex {
    fn keypoints(x: FlexTensor, gain: FlexTensor) -> FlexTensor {
        let ((xs, x), (_, g)) = (values(&x), values(&gain));
        let (n, c, p) = (xs[0], xs[1], xs[2] * xs[3]);
        let (u, v) = grid(xs[2], xs[3]);
        let mut out = vec![0f32; n * 2 * c];
        out.par_chunks_mut(2 * c).zip(x.par_chunks(c * p)).for_each_init(
            || vec![0f32; p],
            |w, (out, x)| {
                for ch in 0..c {
                    let (_, eu, ev) = softmax_expect(&x[ch * p..][..p], g[ch], &u, &v, w);
                    (out[ch], out[c + ch]) = (eu, ev);
                }
            },
        );
        tensor(out, &[n, 2 * c])
    }

    fn keypoints_backward(x: FlexTensor, gain: FlexTensor, grad: FlexTensor) -> (FlexTensor, FlexTensor) {
        let ((xs, x), (_, g), (_, d)) = (values(&x), values(&gain), values(&grad));
        let (c, p) = (xs[1], xs[2] * xs[3]);
        let (u, v) = grid(xs[2], xs[3]);
        // With z = gain x and q the softmax of z: dz_k = q_k (du (u_k - U) + dv (v_k - V)), then
        // dx = gain dz and dgain = sum of x dz (summed over the images in f64).
        let mut dx = vec![0f32; x.len()];
        let dgain = dx
            .par_chunks_mut(c * p)
            .zip(x.par_chunks(c * p).zip(d.par_chunks(2 * c)))
            .fold(
                || (vec![0f64; c], vec![0f32; p]),
                |(mut dgain, mut q), (dx, (x, d))| {
                    for ch in 0..c {
                        let (x, dx) = (&x[ch * p..][..p], &mut dx[ch * p..][..p]);
                        let (sum, eu, ev) = softmax_expect(x, g[ch], &u, &v, &mut q);
                        let (du, dv) = (d[ch] / sum, d[c + ch] / sum);
                        let mut dg = 0f32;
                        for ((((dx, &x), &q), &u), &v) in dx.iter_mut().zip(x).zip(&q).zip(&u).zip(&v) {
                            let dz = q * (du * (u - eu) + dv * (v - ev));
                            *dx = g[ch] * dz;
                            dg += x * dz;
                        }
                        dgain[ch] += dg as f64;
                    }
                    (dgain, q)
                },
            )
            .map(|(dgain, _)| dgain)
            .reduce(
                || vec![0f64; c],
                |mut a, b| {
                    a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
                    a
                },
            );
        (tensor(dx, &xs), tensor(dgain.into_iter().map(|g| g as f32).collect(), &[c]))
    }
}

/// The node the keypoints record: parents x and gain.
#[derive(Debug)]
struct KeypointsNode;

#[derive(Clone, Debug)]
struct NodeState {
    x: NodeId,
    gain: NodeId,
}

impl<B: Backend + KeypointsBackend> Backward<B, 2> for KeypointsNode {
    type State = NodeState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let x: B::FloatTensorPrimitive = checkpointer.retrieve_node_output(ops.state.x);
        let gain: B::FloatTensorPrimitive = checkpointer.retrieve_node_output(ops.state.gain);
        let (dx, dgain) = B::keypoints_backward(x, gain, grad);
        for (node, g) in ops.parents.into_iter().zip([dx, dgain]) {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: Backend + KeypointsBackend, C: CheckpointStrategy> KeypointsBackend for Autodiff<B, C> {
    fn keypoints(x: FloatTensor<Self>, gain: FloatTensor<Self>) -> FloatTensor<Self> {
        match KeypointsNode.prepare::<C>([x.node(), gain.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = NodeState { x: prep.checkpoint(&x), gain: prep.checkpoint(&gain) };
                prep.finish(state, B::keypoints(x.into_primitive(), gain.into_primitive()))
            }
            OpsKind::UnTracked(prep) => prep.finish(B::keypoints(x.into_primitive(), gain.into_primitive())),
        }
    }

    // Gradients of gradients are never asked for: the inner backend on constants.
    fn keypoints_backward(
        x: FloatTensor<Self>,
        gain: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let (dx, dgain) = B::keypoints_backward(Self::inner(x), Self::inner(gain), Self::inner(grad));
        (Self::from_inner(dx), Self::from_inner(dgain))
    }
}
