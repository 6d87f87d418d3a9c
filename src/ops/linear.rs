//! A dense layer, y = x W + b with an optional ReLU, as one Burn backend extension op on the CPU
//! backend (Flex): forward and backward work on blocks of rows in parallel, one matrix product per
//! block and operand taken by its strides. Composed of Burn's ops on Flex, a layer costs a
//! transposed copy per product, a tensor for the bias sum, one for the ReLU and one for its mask,
//! each allocated and zeroed afresh: over a third of the teacher's PPO update went there, around the
//! products themselves (README, "Figures"). Other backends (the GPU) keep Burn's ops.
//!
//! | tensor | shape  | meaning                                     |
//! |--------|--------|---------------------------------------------|
//! | x      | (n, k) | the layer's input                           |
//! | weight | (k, o) | Burn's Linear layout                        |
//! | bias   | (o)    |                                             |
//! | y      | (n, o) | x W + b, through max(0, .) where relu is on |

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::Linear;
use burn::tensor::Tensor;
use burn::tensor::activation;
use rayon::prelude::*;

use super::{fill_rows, matmul, matmul_into, on_flex, tensor, values};
use std::mem::MaybeUninit;

#[backend_extension(Flex, Autodiff)]
pub trait DenseBackend: Backend {
    /// y (n, o) from x (n, k), weight (k, o), bias (o).
    fn dense(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self>;
    /// The gradients of x (empty unless `input_grad`), weight and bias, given y and y's gradient.
    fn dense_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        y: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        relu: bool,
        input_grad: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// `layer` applied to x (n, k), then ReLU where `relu`: our op on Flex, Burn's elsewhere.
pub fn dense(layer: &Linear, x: Tensor<2>, relu: bool) -> Tensor<2> {
    match (&layer.bias, on_flex(&x.device())) {
        (Some(b), true) => Tensor::from_dispatch(<Dispatch as DenseBackend>::dense(
            x.into_dispatch(),
            layer.weight.val().into_dispatch(),
            b.val().into_dispatch(),
            relu,
        )),
        _ => {
            let y = layer.forward(x);
            if relu { activation::relu(y) } else { y }
        }
    }
}

/// Rows per block: one block's activations and gradients stay in cache.
const ROWS: usize = 512;
/// The backward pass gives each of this many lanes a run of consecutive blocks, whose weight and bias
/// gradients it sums; the lanes are added in order, so the sums are the same on every run, whatever
/// the threads do.
const LANES: usize = 8;

impl DenseBackend for Flex {
    fn dense(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, relu: bool) -> FlexTensor {
        let ((xs, x), (ws, w), (_, b)) = (values(&x), values(&weight), values(&bias));
        let (n, k, o) = (xs[0], xs[1], ws[1]);
        assert_eq!(ws[0], k, "weight (k, o) for inputs of {k}");
        let mut y = Vec::with_capacity(n * o);
        y.spare_capacity_mut()[..n * o].par_chunks_mut(ROWS * o).zip(x.par_chunks(ROWS * k)).for_each(|(y, x)| {
            // the bias rows, which the product accumulates onto
            let y = fill_rows(y, &b);
            matmul(y.len() / o, o, k, y, (x, k as isize, 1), (&w, o as isize, 1), true);
            if relu {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        });
        // SAFETY: the chunks above cover all n * o values, and fill_rows wrote each.
        unsafe { y.set_len(n * o) };
        tensor(y, &[n, o])
    }

    fn dense_backward(
        x: FlexTensor,
        weight: FlexTensor,
        y: FlexTensor,
        grad: FlexTensor,
        relu: bool,
        input_grad: bool,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let ((xs, x), (ws, w), (_, y), (_, g)) = (values(&x), values(&weight), values(&y), values(&grad));
        let (n, k, o) = (xs[0], xs[1], ws[1]);
        let dx_len = if input_grad { n * k } else { 0 };
        let mut dx = Vec::with_capacity(dx_len);
        let per_lane = n.div_ceil(ROWS).div_ceil(LANES).max(1);
        let lanes: Vec<Option<&mut [MaybeUninit<f32>]>> = if input_grad {
            dx.spare_capacity_mut()[..dx_len].chunks_mut(per_lane * ROWS * k).map(Some).collect()
        } else {
            (0..n.div_ceil(per_lane * ROWS)).map(|_| None).collect()
        };
        let partial: Vec<(Vec<f32>, Vec<f32>)> = lanes
            .into_par_iter()
            .enumerate()
            .map(|(lane, mut dx)| {
                let (mut dw, mut db, mut buf) = (vec![0f32; k * o], vec![0f32; o], vec![0f32; if relu { ROWS * o } else { 0 }]);
                let first = lane * per_lane * ROWS;
                for (j, at) in (first..n.min(first + per_lane * ROWS)).step_by(ROWS).enumerate() {
                    let rows = ROWS.min(n - at);
                    // dz: the gradient before ReLU
                    let g = &g[at * o..][..rows * o];
                    let dz: &[f32] = if relu {
                        let dz = &mut buf[..rows * o];
                        dz.iter_mut().zip(g).zip(&y[at * o..][..rows * o]).for_each(|((d, &g), &y)| *d = if y > 0.0 { g } else { 0.0 });
                        dz
                    } else {
                        g
                    };
                    // dW (k, o) += x^T (k, rows) dz (rows, o)
                    matmul(k, o, rows, &mut dw, (&x[at * k..][..rows * k], 1, k as isize), (dz, o as isize, 1), j > 0);
                    dz.chunks(o).for_each(|row| db.iter_mut().zip(row).for_each(|(b, v)| *b += v));
                    if let Some(dx) = dx.as_deref_mut() {
                        // dx (rows, k) = dz (rows, o) W^T (o, k)
                        matmul_into(rows, k, o, &mut dx[j * ROWS * k..], (dz, o as isize, 1), (&w, 1, o as isize));
                    }
                }
                (dw, db)
            })
            .collect();
        // SAFETY: the lanes' blocks cover all dx_len values, and matmul_into wrote each.
        unsafe { dx.set_len(dx_len) };
        let (mut dw, mut db) = (vec![0f32; k * o], vec![0f32; o]);
        for (pw, pb) in partial {
            dw.iter_mut().zip(&pw).for_each(|(a, b)| *a += b);
            db.iter_mut().zip(&pb).for_each(|(a, b)| *a += b);
        }
        (tensor(dx, &[if input_grad { n } else { 0 }, k]), tensor(dw, &[k, o]), tensor(db, &[o]))
    }
}

/// The node y records: parents x, weight, bias.
#[derive(Debug)]
struct DenseNode;

#[derive(Clone, Debug)]
struct NodeState<T> {
    x: NodeId,
    weight: NodeId,
    y: T,
    relu: bool,
}

impl<B: Backend + DenseBackend> Backward<B, 3> for DenseNode {
    type State = NodeState<B::FloatTensorPrimitive>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let mut get = |id| checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(id);
        let (x, weight) = (get(s.x), get(s.weight));
        // The first layer's input (observations) has none to take.
        let [x_node, weight_node, bias_node] = ops.parents;
        let (dx, dw, db) = B::dense_backward(x, weight, s.y, grad, s.relu, x_node.is_some());
        for (node, g) in [x_node, weight_node, bias_node].into_iter().zip([dx, dw, db]) {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: Backend + DenseBackend, C: CheckpointStrategy> DenseBackend for Autodiff<B, C> {
    fn dense(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self> {
        let y = B::dense(x.primitive().clone(), weight.primitive().clone(), bias.primitive().clone(), relu);
        match DenseNode.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = NodeState { x: prep.checkpoint(&x), weight: prep.checkpoint(&weight), y: y.clone(), relu };
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }

    fn dense_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        y: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        relu: bool,
        input_grad: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        // Gradients of gradients are never asked for: the inner backend on constants.
        let i = Self::inner;
        let (dx, dw, db) = B::dense_backward(i(x), i(weight), i(y), i(grad), relu, input_grad);
        (Self::from_inner(dx), Self::from_inner(dw), Self::from_inner(db))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Module;
    use burn::nn::LinearConfig;
    use burn::tensor::{Device, Distribution};

    fn close(a: Tensor<2>, b: Tensor<2>, what: &str) {
        let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap(), b.into_data().try_to_vec::<f32>().unwrap());
        assert_eq!(a.len(), b.len(), "{what}");
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst <= 1e-5 * scale, "{what}: off by {worst} (values up to {scale})");
    }

    fn burns(layer: &Linear, x: Tensor<2>, relu: bool) -> Tensor<2> {
        let y = layer.forward(x);
        if relu { activation::relu(y) } else { y }
    }

    #[test]
    fn matches_burns_linear_and_relu_and_their_gradients() {
        let dev = Device::flex().autodiff();
        let u = Distribution::Uniform(-1.0, 1.0);
        // One block, a block boundary with a short last block (1100 = 2 x 512 + 76), the teacher's
        // first layer (14 inputs), and lanes of two blocks each, the last lane one short block
        // (4400 rows: 9 blocks over 8 lanes).
        for (n, k, o, relu) in [(5, 3, 4, true), (1100, 37, 19, true), (1100, 37, 19, false), (600, 14, 256, true), (4400, 7, 5, true)] {
            let layer = LinearConfig::new(k, o).init(&dev);
            let x = Tensor::<2>::random([n, k], u, &dev).require_grad();
            let (ours, theirs) = (dense(&layer, x.clone(), relu), burns(&layer, x.clone(), relu));
            let what = format!("{n} x {k} -> {o}, relu {relu}");
            close(ours.clone(), theirs.clone(), &format!("output of {what}"));
            if relu {
                let zeros = ours.clone().lower_equal_elem(0.0).int().sum().into_scalar::<i64>();
                assert!(zeros > 0 && zeros < (n * o) as i64, "{what}: ReLU cut {zeros} of {} outputs", n * o);
            }
            // A random weighting of the outputs, so every output's gradient differs.
            let probe = Tensor::<2>::random([n, o], u, &dev);
            let (g_ours, g_burn) = ((ours * probe.clone()).sum().backward(), (theirs * probe).sum().backward());
            close(x.grad(&g_ours).unwrap(), x.grad(&g_burn).unwrap(), &format!("input gradient of {what}"));
            close(layer.weight.grad(&g_ours).unwrap(), layer.weight.grad(&g_burn).unwrap(), &format!("weight gradient of {what}"));
            let bias = layer.bias.as_ref().unwrap();
            close(bias.grad(&g_ours).unwrap().unsqueeze(), bias.grad(&g_burn).unwrap().unsqueeze(), &format!("bias gradient of {what}"));
        }
    }

    #[test]
    fn untracked_inputs_get_no_gradient_and_inference_needs_no_graph() {
        let dev = Device::flex().autodiff();
        let u = Distribution::Uniform(-1.0, 1.0);
        let layer = LinearConfig::new(6, 5).init(&dev);
        let x = Tensor::<2>::random([700, 6], u, &dev);
        let g = dense(&layer, x.clone(), true).sum().backward();
        assert!(x.grad(&g).is_none() && layer.weight.grad(&g).is_some());
        // Without autodiff (acting, evaluation) it is a plain forward.
        let plain = layer.valid();
        close(dense(&plain, x.clone().inner(), true), burns(&plain, x.inner(), true), "inference");
    }
}
