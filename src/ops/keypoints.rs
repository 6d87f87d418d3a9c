//! The student's keypoints (a spatial softmax, `keypoints`), on Flex as one Burn backend extension op
//! on the CPU backend (Flex). Composed of Burn's ops, the softmax, the two expectations and their
//! backward make about two dozen passes over the last convolution's maps, each into a new tensor; here
//! a map's 16 x 16 values stay in cache: the forward reads the maps once and writes only the
//! coordinates, the backward reads them once more (recomputing the softmax) and writes their
//! gradient. Other backends keep Burn's ops (`spatial_softmax`), which the tests hold it to.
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
use burn::tensor::activation::softmax;
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

use super::{LANES, lane_sum, lane_sums, on_flex, tensor, values};

/// A spatial softmax (Levine et al., 2016): for each channel of x (n, c, h, w), the expected
/// (column, row) position, in [-1, 1], under a softmax of gain * x over the map: (n, 2c), all columns
/// first. Average pooling keeps how much of a feature each cell holds, not where in the cell it is;
/// this keeps the position to a fraction of a cell (10 cm of the box's depth is about 2 pixels of a view).
/// On the CPU one fused op (`fused`), elsewhere Burn's.
pub fn keypoints(x: Tensor<4>, gain: Tensor<1>) -> Tensor<2> {
    if on_flex(&x.device()) {
        return fused(x, gain);
    }
    spatial_softmax(x, gain)
}

/// The keypoints of Burn's ops.
fn spatial_softmax(x: Tensor<4>, gain: Tensor<1>) -> Tensor<2> {
    let [n, c, h, w] = x.dims();
    let p = softmax(x.reshape([n, c, h * w]) * gain.reshape([1, c, 1]), 2);
    let map = |g: Vec<f32>| Tensor::<3>::from_data(TensorData::new(g, [1, 1, h * w]), &p.device());
    let (u, v) = grid(h, w);
    let (u, v) = (map(u), map(v));
    let expect = |g: Tensor<3>| (p.clone() * g).sum_dim(2).reshape([n, c]);
    Tensor::cat(vec![expect(u), expect(v)], 1)
}

#[backend_extension(Flex, Autodiff)]
pub trait KeypointsBackend: Backend {
    /// (n, c, h, w) maps and (c) gains -> (n, 2 c) expected positions.
    fn keypoints(x: FloatTensor<Self>, gain: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The gradients of x and of the gains, given the positions'.
    fn keypoints_backward(x: FloatTensor<Self>, gain: FloatTensor<Self>, grad: FloatTensor<Self>)
    -> (FloatTensor<Self>, FloatTensor<Self>);
}

/// The keypoints of Flex tensors; differentiable with respect to x and the gains.
fn fused(x: Tensor<4>, gain: Tensor<1>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as KeypointsBackend>::keypoints(x.into_dispatch(), gain.into_dispatch()))
}

/// Position i of m along an axis, in [-1, 1] (the middle for m = 1).
fn coordinate(i: usize, m: usize) -> f32 {
    if m > 1 { 2.0 * i as f32 / (m - 1) as f32 - 1.0 } else { 0.0 }
}

/// One map's softmax weights (into p, unnormalised) and their sum, and the expected (column, row).
/// Each pass runs in `LANES` independent lanes (or elementwise), so that it vectorises.
fn softmax_expect(x: &[f32], gain: f32, u: &[f32], v: &[f32], p: &mut [f32]) -> (f32, f32, f32) {
    let (u, v, p) = (&u[..x.len()], &v[..x.len()], &mut p[..x.len()]); // one length: no checks inside
    let mut top = [f32::NEG_INFINITY; LANES];
    x.chunks(LANES).for_each(|x| top.iter_mut().zip(x).for_each(|(t, &x)| *t = t.max(gain * x)));
    let top = top.into_iter().fold(f32::NEG_INFINITY, f32::max);
    p.iter_mut().zip(x).for_each(|(p, &x)| *p = exp_nonpositive(gain * x - top));
    let mut sums = [[0f32; LANES]; 3];
    lane_sums(p.len(), &mut sums, |k| [p[k], p[k] * u[k], p[k] * v[k]]);
    let [sum, eu, ev] = sums.map(|s| s.iter().sum::<f32>());
    (sum, eu / sum, ev / sum)
}

/// e^z for z <= 0 (a softmax's exponents less their maximum) in plain arithmetic, which the compiler
/// vectorises where f32::exp is a library call per value (most of this op's time): z = k ln 2 + r
/// with |r| <= ln 2 / 2, e^r by its Taylor polynomial to r^7 (truncation 1e-8, then a few ulp of
/// rounding), and 2^k written into the exponent's bits. Below -87 it gives e^-87 (1.6e-38), a weight of nothing.
#[inline(always)]
fn exp_nonpositive(z: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: a sum with it holds the addend rounded to an integer in its low bits
    let z = z.max(-87.0);
    let t = z * std::f32::consts::LOG2_E + ROUND;
    let k = t - ROUND;
    // ln 2 in two parts (Cody and Waite): 355 / 512 has 9 bits, so k times it is exact
    let r = z - k * (355.0 / 512.0) + k * 2.121_944_4e-4;
    let e = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let two_k = f32::from_bits(((t.to_bits() as i32 - ROUND.to_bits() as i32 + 127) << 23) as u32);
    e * two_k
}

/// The maps' coordinates: column, then row, of every position (h w each).
pub fn grid(h: usize, w: usize) -> (Vec<f32>, Vec<f32>) {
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
                        // dz into q, then dx and dgain from it: each pass vectorises
                        q.iter_mut().zip(&u).zip(&v).for_each(|((q, &u), &v)| *q *= du * (u - eu) + dv * (v - ev));
                        let (gain, dz) = (g[ch], &q[..p]);
                        dx.iter_mut().zip(dz).for_each(|(dx, &dz)| *dx = gain * dz);
                        dgain[ch] += lane_sum(p, |k| x[k] * dz[k]).iter().map(|&s| s as f64).sum::<f64>();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::vals;
    use burn::tensor::{Device, Distribution};

    #[test]
    fn the_softmax_exponential_matches_f64s_over_its_range() {
        // every 1/1000 from -87 to -0, and the smallest magnitude
        let worst = (0..=87_000)
            .map(|i| -(i as f32) / 1000.0)
            .chain([-f32::MIN_POSITIVE])
            .map(|z| ((exp_nonpositive(z) as f64 - (z as f64).exp()) / (z as f64).exp()).abs())
            .fold(0f64, f64::max);
        assert!(worst < 4e-7, "relative error {worst}: a few ulp");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-200.0) > 0.0 && exp_nonpositive(-200.0) < 2e-38, "clamped at e^-87");
    }

    #[test]
    fn fused_keypoints_match_burns_ops_and_their_gradients() {
        let dev = Device::flex().autodiff();
        // A non-square map, gains of both signs and one far from 1, a channel with a sharp peak.
        let (n, c, h, w) = (3, 4, 5, 7);
        let mut x = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.5, 1.5), &dev).into_data().try_to_vec::<f32>().unwrap();
        x[2 * h * w + 9] = 12.0;
        let x = Tensor::<4>::from_data(TensorData::new(x, [n, c, h, w]), &dev).require_grad();
        let gain = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 0.3, 2.5, -0.8], [c]), &dev).require_grad();
        let (ours, burns) = (fused(x.clone(), gain.clone()), spatial_softmax(x.clone(), gain.clone()));
        let close = |a: Vec<f32>, b: Vec<f32>, what: &str| {
            let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs() / (1e-3 + q.abs())).fold(0f32, f32::max);
            assert!(a.len() == b.len() && worst < 1e-4, "{what}: off by {worst}");
        };
        close(vals(ours.clone().without_autodiff()), vals(burns.clone().without_autodiff()), "keypoints");
        // A random weighting of the coordinates, so that every one's gradient differs.
        let probe = Tensor::<2>::random([n, 2 * c], Distribution::Uniform(-1.0, 1.0), &dev);
        let (g_ours, g_burn) = ((ours * probe.clone()).sum().backward(), (burns * probe).sum().backward());
        close(vals(x.grad(&g_ours).unwrap()), vals(x.grad(&g_burn).unwrap()), "the maps' gradient");
        close(vals(gain.grad(&g_ours).unwrap()), vals(gain.grad(&g_burn).unwrap()), "the gains' gradient");
    }
}
