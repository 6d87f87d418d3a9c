//! The student's BatchNorm (training mode) followed by ReLU as one Burn backend extension op on the
//! CPU backend (Flex). Composed of Burn's elementwise ops, the pair makes half a dozen passes over
//! each activation, every one into a freshly allocated tensor (262 MB for the first layer of a
//! 1000-sample batch, both views), and the page faults of those allocations were the largest single
//! cost left in the update; fused, the forward writes one tensor and the backward one. The backward
//! recomputes the normalised input from the input (no saved copy). Other backends keep Burn's ops.
//! Tested against that composition in src/rl/bc.rs.
//!
//! | tensor      | shape         | meaning                                            |
//! |-------------|---------------|----------------------------------------------------|
//! | x           | (n, c, h, w)  | the convolution's output                           |
//! | gamma, beta | (c)           | BatchNorm's scale and shift                        |
//! | mean, var   | (c)           | the batch's statistics (biased variance, as Burn's) |
//! | y           | (n, c, h, w)  | max(0, (x - mean) gamma / sqrt(var + eps) + beta)  |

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
pub trait BnReluBackend: Backend {
    /// (y, batch mean, batch variance).
    fn bn_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
    /// The gradients of x, gamma and beta given y's, from the forward's inputs and statistics.
    #[allow(clippy::too_many_arguments)]
    fn bn_relu_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        var: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        eps: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// BatchNorm with the batch's statistics, then ReLU, on Flex tensors: (y, mean, var); y is
/// differentiable with respect to x, gamma and beta.
pub fn bn_relu(x: Tensor<4>, gamma: Tensor<1>, beta: Tensor<1>, eps: f32) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    let (y, mean, var) = <Dispatch as BnReluBackend>::bn_relu(x.into_dispatch(), gamma.into_dispatch(), beta.into_dispatch(), eps);
    (Tensor::from_dispatch(y), Tensor::from_dispatch(mean), Tensor::from_dispatch(var))
}

/// Lanes of the per-slice sums: independent f32 accumulators, so that the loops vectorise.
const LANES: usize = 8;

/// Per-channel sums of `f` over every image's (channel) slice, in f64 across slices: `f(ch, i,
/// sums)` adds slice (image i, channel ch) into `LANES`-wide f32 partial sums.
fn channel_sums<const K: usize>(n: usize, c: usize, f: impl Fn(usize, usize, &mut [[f32; LANES]; K]) + Sync) -> Vec<[f64; K]> {
    (0..n)
        .into_par_iter()
        .fold(
            || vec![[0f64; K]; c],
            |mut acc, i| {
                for (ch, a) in acc.iter_mut().enumerate() {
                    let mut lanes = [[0f32; LANES]; K];
                    f(ch, i, &mut lanes);
                    a.iter_mut().zip(lanes).for_each(|(a, l)| *a += l.iter().map(|&v| v as f64).sum::<f64>());
                }
                acc
            },
        )
        .reduce(
            || vec![[0f64; K]; c],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(a, b)| a.iter_mut().zip(b).for_each(|(a, b)| *a += b));
                a
            },
        )
}

/// Adds g(k) for k in 0..len into lane k % LANES of each of the K sums.
#[inline(always)]
fn lane_sums<const K: usize>(len: usize, sums: &mut [[f32; LANES]; K], g: impl Fn(usize) -> [f32; K]) {
    let whole = len / LANES * LANES;
    for base in (0..whole).step_by(LANES) {
        for l in 0..LANES {
            let v = g(base + l);
            for k in 0..K {
                sums[k][l] += v[k];
            }
        }
    }
    for j in whole..len {
        let v = g(j);
        for k in 0..K {
            sums[k][0] += v[k];
        }
    }
}

impl BnReluBackend for Flex {
    fn bn_relu(x: FlexTensor, gamma: FlexTensor, beta: FlexTensor, eps: f32) -> (FlexTensor, FlexTensor, FlexTensor) {
        let ((xs, x), (_, g), (_, b)) = (values(&x), values(&gamma), values(&beta));
        let (n, c, p) = (xs[0], xs[1], xs[2] * xs[3]);
        let m = (n * p) as f64;
        let sums = channel_sums(n, c, |ch, i, sums| {
            let xs = &x[(i * c + ch) * p..][..p];
            lane_sums(p, sums, |j| [xs[j], xs[j] * xs[j]]);
        });
        let mean: Vec<f32> = sums.iter().map(|s| (s[0] / m) as f32).collect();
        let var: Vec<f32> = sums.iter().map(|s| (s[1] / m - (s[0] / m).powi(2)).max(0.0) as f32).collect();
        let scale: Vec<f32> = (0..c).map(|ch| g[ch] / (var[ch] + eps).sqrt()).collect();
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(c * p).zip(x.par_chunks(c * p)).for_each(|(y, x)| {
            for ch in 0..c {
                let (s, t, mu) = (scale[ch], b[ch], mean[ch]);
                y[ch * p..][..p].iter_mut().zip(&x[ch * p..][..p]).for_each(|(y, &x)| *y = ((x - mu) * s + t).max(0.0));
            }
        });
        (tensor(y, &xs), tensor(mean, &[c]), tensor(var, &[c]))
    }

    fn bn_relu_backward(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        mean: FlexTensor,
        var: FlexTensor,
        grad: FlexTensor,
        eps: f32,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let ((xs, x), (_, g), (_, b), (_, mu), (_, var), (_, dy)) =
            (values(&x), values(&gamma), values(&beta), values(&mean), values(&var), values(&grad));
        let (n, c, p) = (xs[0], xs[1], xs[2] * xs[3]);
        let inv: Vec<f32> = (0..c).map(|ch| 1.0 / (var[ch] + eps).sqrt()).collect();
        // Per element: the normalised input h, and the output's gradient d where ReLU passed it.
        let gated = |ch: usize, x: f32, dy: f32| {
            let h = (x - mu[ch]) * inv[ch];
            (h, if h * g[ch] + b[ch] > 0.0 { dy } else { 0.0 })
        };
        let sums = channel_sums(n, c, |ch, i, sums| {
            let (xs, ds) = (&x[(i * c + ch) * p..][..p], &dy[(i * c + ch) * p..][..p]);
            lane_sums(p, sums, |j| {
                let (h, d) = gated(ch, xs[j], ds[j]);
                [d, d * h]
            });
        });
        let (dbeta, dgamma): (Vec<f32>, Vec<f32>) = sums.iter().map(|s| (s[0] as f32, s[1] as f32)).unzip();
        let m = (n * p) as f32;
        let mut dx = vec![0f32; x.len()];
        dx.par_chunks_mut(c * p).zip(x.par_chunks(c * p).zip(dy.par_chunks(c * p))).for_each(|(dx, (x, dy))| {
            for ch in 0..c {
                let (k, s1, s2) = (g[ch] * inv[ch] / m, dbeta[ch], dgamma[ch]);
                let (dx, x, dy) = (&mut dx[ch * p..][..p], &x[ch * p..][..p], &dy[ch * p..][..p]);
                for ((dx, &x), &dy) in dx.iter_mut().zip(x).zip(dy) {
                    let (h, d) = gated(ch, x, dy);
                    *dx = k * (m * d - s1 - h * s2);
                }
            }
        });
        (tensor(dx, &xs), tensor(dgamma, &[c]), tensor(dbeta, &[c]))
    }
}

/// The node y records: parents x, gamma, beta.
#[derive(Debug)]
struct BnReluNode;

#[derive(Clone, Debug)]
struct NodeState<T> {
    x: NodeId,
    gamma: NodeId,
    beta: NodeId,
    mean: T,
    var: T,
    eps: f32,
}

impl<B: Backend + BnReluBackend> Backward<B, 3> for BnReluNode {
    type State = NodeState<B::FloatTensorPrimitive>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let mut get = |id| checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(id);
        let (x, gamma, beta) = (get(s.x), get(s.gamma), get(s.beta));
        let (dx, dgamma, dbeta) = B::bn_relu_backward(x, gamma, beta, s.mean, s.var, grad, s.eps);
        for (node, g) in ops.parents.into_iter().zip([dx, dgamma, dbeta]) {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: Backend + BnReluBackend, C: CheckpointStrategy> BnReluBackend for Autodiff<B, C> {
    fn bn_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let (inner_x, inner_g, inner_b) = (x.primitive().clone(), gamma.primitive().clone(), beta.primitive().clone());
        let (y, mean, var) = B::bn_relu(inner_x, inner_g, inner_b, eps);
        let y = match BnReluNode.prepare::<C>([x.node(), gamma.node(), beta.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = NodeState {
                    x: prep.checkpoint(&x),
                    gamma: prep.checkpoint(&gamma),
                    beta: prep.checkpoint(&beta),
                    mean: mean.clone(),
                    var: var.clone(),
                    eps,
                };
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(y),
        };
        // The statistics are constants (the running averages take them detached).
        (y, Self::from_inner(mean), Self::from_inner(var))
    }

    fn bn_relu_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        var: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        eps: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        // Gradients of gradients are never asked for: the inner backend on constants.
        let i = Self::inner;
        let (dx, dg, db) = B::bn_relu_backward(i(x), i(gamma), i(beta), i(mean), i(var), i(grad), eps);
        (Self::from_inner(dx), Self::from_inner(dg), Self::from_inner(db))
    }
}
