//! The student's BatchNorm (training mode) followed by ReLU as one Burn backend extension op on the
//! CPU backend (Flex). Composed of Burn's elementwise ops, the pair makes half a dozen passes over
//! each activation, every one into a freshly allocated tensor (262 MB for the first layer of a
//! 1000-sample batch, both views), and the page faults of those allocations were the largest single
//! cost left in the update; fused, the forward writes one tensor and the backward one. The backward
//! recomputes the normalised input from the input (no saved copy). Other backends keep Burn's ops
//! (`batch_norm`, then ReLU), which the tests hold it to.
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
use burn::nn::BatchNorm;
use burn::tensor::Tensor;
use burn::tensor::activation::relu;
use rayon::prelude::*;

use super::{LANES, lane_sums, on_flex, tensor, values};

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

/// BatchNorm with given statistics (its running ones, at inference), then ReLU: on Flex only, for
/// tensors without a graph (collection and evaluation), where Burn's inference BatchNorm makes four
/// passes over the activation and ReLU a fifth.
#[backend_extension(Flex)]
pub trait NormReluBackend: Backend {
    /// max(0, (x - mean) scale + shift), x (n, c, h, w) and the others (c).
    fn norm_relu_with(
        x: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// `norm.forward(x)`, whose training path computes the batch statistics as means over the
/// contiguous pixels, then over the batch: Burn's op swaps the batch and channel axes first, which
/// copies the whole activation (twice forward, twice backward). Without the copies a 1000-sample
/// update took 5.25 s instead of 5.69 s on 2 cores (bench bc, alternated twice).
pub fn batch_norm(norm: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    if !trains(norm, &x) {
        return norm.forward(x);
    }
    let [n, c, h, w] = x.dims();
    let flat = x.reshape([n, c, h * w]);
    let mean = flat.clone().mean_dim(2).mean_dim(0); // (1, c, 1)
    let centred = flat - mean.clone();
    let var = centred.clone().square().mean_dim(2).mean_dim(0); // biased, as Burn's
    let scale = (var.clone() + norm.epsilon).sqrt().recip() * norm.gamma.val().reshape([1, c, 1]);
    let out = centred * scale + norm.beta.val().reshape([1, c, 1]);
    update_running(norm, mean.reshape([c]), var.reshape([c]));
    out.reshape([n, c, h, w])
}

/// A layer's BatchNorm, then ReLU. On the CPU backend one fused op: training, bn_relu below; at
/// inference (no graph), the running statistics through `norm_relu_with`. Elsewhere Burn's ops
/// (`batch_norm`, `relu`).
pub fn norm_relu(norm: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    let dev = x.device();
    if on_flex(&dev) && trains(norm, &x) {
        let (y, mean, var) = bn_relu(x, norm.gamma.val(), norm.beta.val(), norm.epsilon as f32);
        update_running(norm, mean, var);
        return y;
    }
    // Not `!trains`: a frozen layer on a training device needs the gradient through it, which
    // the inference op, Flex's alone, has not.
    if on_flex(&dev) && !dev.is_autodiff() {
        let (mean, var) = (norm.running_mean.value().to_device(&dev), norm.running_var.value().to_device(&dev));
        let scale = norm.gamma.val() / (var + norm.epsilon).sqrt();
        let d = |t: Tensor<1>| t.into_dispatch();
        return Tensor::from_dispatch(<Dispatch as NormReluBackend>::norm_relu_with(
            x.into_dispatch(),
            d(mean),
            d(scale),
            d(norm.beta.val()),
        ));
    }
    relu(batch_norm(norm, x))
}

/// Whether `norm` takes the batch's statistics for `x` (training, with a graph), not its running ones.
fn trains(norm: &BatchNorm, x: &Tensor<4>) -> bool {
    x.device().is_autodiff() && norm.training.is_enabled()
}

/// BatchNorm's running averages after a training batch with these statistics (c).
fn update_running(norm: &BatchNorm, mean: Tensor<1>, var: Tensor<1>) {
    let m = norm.momentum;
    let running = |state: &burn::module::RunningState<Tensor<1>>, batch: Tensor<1>| {
        let old = state.value_sync().to_device(&batch.device());
        state.update((old.mul_scalar(1.0 - m) + batch.detach().mul_scalar(m)).detach());
    };
    running(&norm.running_mean, mean);
    running(&norm.running_var, var);
}

/// BatchNorm with the batch's statistics, then ReLU, on Flex tensors: (y, mean, var); y is
/// differentiable with respect to x, gamma and beta.
pub fn bn_relu(x: Tensor<4>, gamma: Tensor<1>, beta: Tensor<1>, eps: f32) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    let (y, mean, var) = <Dispatch as BnReluBackend>::bn_relu(x.into_dispatch(), gamma.into_dispatch(), beta.into_dispatch(), eps);
    (Tensor::from_dispatch(y), Tensor::from_dispatch(mean), Tensor::from_dispatch(var))
}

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

/// max(0, (x - mean) scale + shift) per channel, over images of `len` values (c contiguous channel
/// maps each): the normalisation and the ReLU in one pass.
fn apply(x: &[f32], len: usize, mean: &[f32], scale: &[f32], shift: &[f32]) -> Vec<f32> {
    let p = len / mean.len();
    let mut y = vec![0f32; x.len()];
    y.par_chunks_mut(len).zip(x.par_chunks(len)).for_each(|(y, x)| {
        for ch in 0..mean.len() {
            let (s, t, mu) = (scale[ch], shift[ch], mean[ch]);
            y[ch * p..][..p].iter_mut().zip(&x[ch * p..][..p]).for_each(|(y, &x)| *y = ((x - mu) * s + t).max(0.0));
        }
    });
    y
}

impl NormReluBackend for Flex {
    fn norm_relu_with(x: FlexTensor, mean: FlexTensor, scale: FlexTensor, shift: FlexTensor) -> FlexTensor {
        let ((xs, x), (_, mean), (_, scale), (_, shift)) = (values(&x), values(&mean), values(&scale), values(&shift));
        tensor(apply(&x, xs[1..].iter().product(), &mean, &scale, &shift), &xs)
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
        (tensor(apply(&x, c * p, &mean, &scale, &b), &xs), tensor(mean, &[c]), tensor(var, &[c]))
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
        let chans: Vec<Gate> =
            (0..c).map(|ch| Gate { mean: mu[ch], inv: 1.0 / (var[ch] + eps).sqrt(), gamma: g[ch], beta: b[ch] }).collect();
        let sums = channel_sums(n, c, |ch, i, sums| {
            let (gate, xs, ds) = (chans[ch], &x[(i * c + ch) * p..][..p], &dy[(i * c + ch) * p..][..p]);
            lane_sums(p, sums, |j| {
                let (h, d) = gate.apply(xs[j], ds[j]);
                [d, d * h]
            });
        });
        let (dbeta, dgamma): (Vec<f32>, Vec<f32>) = sums.iter().map(|s| (s[0] as f32, s[1] as f32)).unzip();
        let m = (n * p) as f32;
        let mut dx = vec![0f32; x.len()];
        dx.par_chunks_mut(c * p).zip(x.par_chunks(c * p).zip(dy.par_chunks(c * p))).for_each(|(dx, (x, dy))| {
            for (ch, &gate) in chans.iter().enumerate() {
                let (k, s1, s2) = (gate.gamma * gate.inv / m, dbeta[ch], dgamma[ch]);
                let (dx, x, dy) = (&mut dx[ch * p..][..p], &x[ch * p..][..p], &dy[ch * p..][..p]);
                for ((dx, &x), &dy) in dx.iter_mut().zip(x).zip(dy) {
                    let (h, d) = gate.apply(x, dy);
                    *dx = k * (m * d - s1 - h * s2);
                }
            }
        });
        (tensor(dx, &xs), tensor(dgamma, &[c]), tensor(dbeta, &[c]))
    }
}

/// One channel's numbers for the backward pass, copied out of their tensors before the loops over
/// its pixels: indexed per pixel inside them, they kept those loops scalar (the backward took 6
/// times the forward's time; `bench bc` with the ops timed).
#[derive(Clone, Copy)]
struct Gate {
    mean: f32,
    inv: f32,
    gamma: f32,
    beta: f32,
}

impl Gate {
    /// The normalised input h, and the output's gradient where ReLU passed it (else 0).
    #[inline(always)]
    fn apply(self, x: f32, dy: f32) -> (f32, f32) {
        let h = (x - self.mean) * self.inv;
        (h, if h * self.gamma + self.beta > 0.0 { dy } else { 0.0 })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::vals;
    use burn::nn::BatchNormConfig;
    use burn::tensor::{Device, Distribution, TensorData};

    /// Runs `ours` and `reference` on one input of `shape` through two equal BatchNorms (gamma and
    /// beta off their defaults when `custom`, so that a ReLU cuts some outputs and not others) and
    /// checks the outputs, the input, gamma and beta gradients and both running statistics agree
    /// within `tol` (|a - b| < tol (1 + |b|)); returns the reference's output.
    fn compare_norms(
        shape: [usize; 4],
        custom: bool,
        tol: f32,
        ours: impl Fn(&BatchNorm, Tensor<4>) -> Tensor<4>,
        reference: impl Fn(&BatchNorm, Tensor<4>) -> Tensor<4>,
    ) -> Vec<f32> {
        let dev = Device::flex().autodiff();
        let c = shape[1];
        let init = || {
            let mut b = BatchNormConfig::new(c).init(&dev);
            if custom {
                let param = |f: fn(f32) -> f32| {
                    Tensor::<1>::from_data(TensorData::new((0..c).map(|i| f(i as f32)).collect::<Vec<_>>(), [c]), &dev).require_grad()
                };
                b.gamma = b.gamma.map(|_| param(|i| 0.5 + i * 0.3));
                b.beta = b.beta.map(|_| param(|i| i * 0.2 - 0.3));
            }
            b
        };
        let (a_norm, b_norm) = (init(), init());
        let x = Tensor::<4>::random(shape, Distribution::Normal(0.7, 2.0), &dev).require_grad();
        let weight = Tensor::<4>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        let grads = |out: Tensor<4>| (out * weight.clone()).sum().backward();
        let (a, b) = (ours(&a_norm, x.clone()), reference(&b_norm, x.clone()));
        let close = |a: Vec<f32>, b: Vec<f32>, what: &str| {
            let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs() / (1.0 + q.abs())).fold(0f32, f32::max);
            assert!(worst < tol, "{what} ({shape:?}): off by {worst}");
        };
        let out = vals(b.clone().without_autodiff());
        close(vals(a.clone().without_autodiff()), out.clone(), "output");
        let (ga, gb) = (grads(a), grads(b));
        close(vals(x.grad(&ga).unwrap()), vals(x.grad(&gb).unwrap()), "input gradient");
        close(vals(a_norm.gamma.val().grad(&ga).unwrap()), vals(b_norm.gamma.val().grad(&gb).unwrap()), "gamma gradient");
        close(vals(a_norm.beta.val().grad(&ga).unwrap()), vals(b_norm.beta.val().grad(&gb).unwrap()), "beta gradient");
        // value_sync: `value()` gives what the state held before this thread's updates.
        close(
            vals(a_norm.running_mean.value_sync().without_autodiff()),
            vals(b_norm.running_mean.value_sync().without_autodiff()),
            "running mean",
        );
        close(
            vals(a_norm.running_var.value_sync().without_autodiff()),
            vals(b_norm.running_var.value_sync().without_autodiff()),
            "running variance",
        );
        out
    }

    #[test]
    fn batch_norm_matches_burns_forward_gradients_and_running_statistics() {
        compare_norms([5, 3, 4, 6], false, 1e-4, batch_norm, |b, x| b.forward(x));
    }

    #[test]
    fn at_inference_the_fused_norm_and_relu_match_burns_with_the_running_statistics() {
        let dev = Device::flex();
        let c = 8;
        let param = |f: fn(f32) -> f32| Tensor::<1>::from_data(TensorData::new((0..c).map(|i| f(i as f32)).collect::<Vec<_>>(), [c]), &dev);
        let mut norm = BatchNormConfig::new(c).init(&dev);
        norm.gamma = norm.gamma.map(|_| param(|i| 0.5 + i * 0.3));
        norm.beta = norm.beta.map(|_| param(|i| i * 0.2 - 0.3));
        norm.running_mean = burn::module::RunningState::new(param(|i| i * 0.1 - 0.2));
        norm.running_var = burn::module::RunningState::new(param(|i| 0.5 + i * 0.25));
        let x = Tensor::<4>::random([3, c, 5, 7], Distribution::Normal(0.0, 1.5), &dev);
        assert!(on_flex(&dev) && !dev.is_autodiff(), "the inference path");
        let (ours, burns) = (vals(norm_relu(&norm, x.clone())), vals(relu(norm.forward(x))));
        assert!(burns.contains(&0.0) && burns.iter().any(|&v| v > 0.0), "ReLU cuts some, not all");
        let worst = ours.iter().zip(&burns).map(|(p, q)| (p - q).abs() / (1.0 + q.abs())).fold(0f32, f32::max);
        assert!(worst < 1e-5, "off by {worst}");
    }

    #[test]
    fn the_fused_norm_and_relu_match_burns_batch_norm_then_relu() {
        for shape in [[5, 3, 4, 6], [4, 8, 16, 16]] {
            let out = compare_norms(shape, true, 2e-4, norm_relu, |b, x| relu(b.forward(x)));
            assert!(out.contains(&0.0), "ReLU cuts some");
        }
    }
}
