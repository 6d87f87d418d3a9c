//! The student's 3 x 3 convolution (padding 1, stride 1 or 2) as a Burn backend extension, for the
//! CPU backend (Flex): forward and backward kernels that work one image at a time (its im2col
//! columns, a few hundred KiB, stay in cache) and run the images in parallel. Burn's own conv2d on
//! Flex builds the weight gradient as one convolution whose "kernel" is the whole output gradient:
//! a single thread over a gigabyte of columns, most of the student's update (docs in README,
//! "Stage 2"). Other backends (the GPU) keep Burn's conv2d.
//!
//! | tensor | shape                     | meaning                                 |
//! |--------|---------------------------|-----------------------------------------|
//! | x      | (n, c, h, w)              | input images or activations             |
//! | weight | (co, c, 3, 3)             | Burn's Conv2d layout                    |
//! | bias   | (co)                      |                                         |
//! | out    | (n, co, ho, wo)           | ho = (h - 1) / stride + 1, likewise wo  |
//! | col    | (9 c, ho wo) per image    | im2col: row c 9 + ky 3 + kx             |
//! | phased | (c, h, s l) per image     | stride s > 1: row column s i + r at r l + i, l = ceil(w / s) |

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{lane_sum, matmul, on_flex, tensor, values};

#[backend_extension(Flex, Autodiff)]
pub trait Conv3x3Backend: Backend {
    /// The convolution (n, c, h, w) -> (n, co, ho, wo).
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, stride: usize) -> FloatTensor<Self>;
    /// The weight's and the bias's gradients, given the output's.
    fn conv3x3_grad_params(x: FloatTensor<Self>, grad: FloatTensor<Self>, stride: usize) -> (FloatTensor<Self>, FloatTensor<Self>);
    /// The input's gradient (n, c, h, w), given the output's.
    fn conv3x3_grad_input(weight: FloatTensor<Self>, grad: FloatTensor<Self>, h: usize, w: usize, stride: usize) -> FloatTensor<Self>;
}

/// `c` (3 x 3, padding 1, a bias) applied to x: our kernels on Flex, Burn's conv2d elsewhere.
pub fn conv(c: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match (&c.bias, on_flex(&x.device())) {
        (Some(b), true) => conv3x3(x, c.weight.val(), b.val(), c.stride[0]),
        _ => c.forward(x),
    }
}

/// The convolution on Flex tensors; differentiable with respect to all three inputs.
pub fn conv3x3(x: Tensor<4>, weight: Tensor<4>, bias: Tensor<1>, stride: usize) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as Conv3x3Backend>::conv3x3(x.into_dispatch(), weight.into_dispatch(), bias.into_dispatch(), stride))
}

/// Output size of a 3 x 3 convolution with padding 1.
fn out_len(len: usize, stride: usize) -> usize {
    (len - 1) / stride + 1
}

/// The sizes of one convolution.
#[derive(Clone, Copy)]
struct Dims {
    c: usize,
    h: usize,
    w: usize,
    s: usize,
    ho: usize,
    wo: usize,
}

impl Dims {
    fn new(c: usize, h: usize, w: usize, s: usize) -> Self {
        Self { c, h, w, s, ho: out_len(h, s), wo: out_len(w, s) }
    }

    /// Rows (9 c) and columns (ho wo) of an image's im2col.
    fn col(&self) -> (usize, usize) {
        (9 * self.c, self.ho * self.wo)
    }

    /// The input row of output row `oy` under kernel row `ky`, if inside the image.
    fn iy(&self, oy: usize, ky: usize) -> Option<usize> {
        (oy * self.s + ky).checked_sub(1).filter(|&i| i < self.h)
    }

    /// Columns of one phase of an input row: a row's columns s i + r (phase r) go to r l + i.
    fn l(&self) -> usize {
        self.w.div_ceil(self.s)
    }

    /// Kernel column kx reads input column s ox + kx - 1 = s (ox + q) + r, at r l + ox + q of a
    /// phased row: the output columns whose input lies inside the row, and where in the phased row
    /// the first of them reads (the rest follow contiguously).
    fn tap(&self, kx: usize) -> (std::ops::Range<usize>, usize) {
        let (off, s) = (kx as isize - 1, self.s as isize);
        let q = off.div_euclid(s);
        let r = (off - q * s) as usize;
        let len = self.w.saturating_sub(r).div_ceil(self.s) as isize; // columns in phase r
        let start = (-q).max(0) as usize;
        // start + q >= 0: the first output column reads inside the row
        (start..((len - q).max(0) as usize).clamp(start, self.wo), r * self.l() + (start as isize + q) as usize)
    }

    /// Every input row an image's im2col reads: for channel c, kernel row ky and output row oy,
    /// `f(at, line)` gets the start of its three segments in the columns (kx = 0, 1, 2, each wo
    /// values, ho wo apart) and the row's start in the phased image (rows of s l; None: padding).
    fn rows(&self, mut f: impl FnMut(usize, Option<usize>)) {
        let row = self.s * self.l();
        for c in 0..self.c {
            for ky in 0..3 {
                for oy in 0..self.ho {
                    f((c * 9 + ky * 3) * self.ho * self.wo + oy * self.wo, self.iy(oy, ky).map(|iy| (c * self.h + iy) * row));
                }
            }
        }
    }

    /// One image's columns (9 c, ho wo) from its (c, h, w) values. With stride 2 each row is first
    /// split into its even and odd columns (`phased`), once per image, so that every tap copies a
    /// contiguous run instead of gathering every other value (which does not vectorise) three times.
    fn im2col(&self, x: &[f32], col: &mut [f32], scratch: &mut Vec<f32>) {
        let x = self.phased(x, scratch);
        let (p, wo) = (self.ho * self.wo, self.wo);
        let taps = [0, 1, 2].map(|kx| self.tap(kx));
        self.rows(|at, line| {
            for (kx, (ox, from)) in taps.iter().cloned().enumerate() {
                let out = &mut col[at + kx * p..][..wo];
                match line {
                    None => out.fill(0.0),
                    Some(line) => {
                        out[..ox.start].fill(0.0);
                        out[ox.end..].fill(0.0);
                        out[ox.clone()].copy_from_slice(&x[line + from..][..ox.len()]);
                    }
                }
            }
        });
    }

    /// The image with each row's columns grouped by phase (rows of s l values); stride 1: itself.
    fn phased<'a>(&self, x: &'a [f32], scratch: &'a mut Vec<f32>) -> &'a [f32] {
        if self.s == 1 {
            return x;
        }
        let (s, l) = (self.s, self.l());
        scratch.clear();
        scratch.resize(self.c * self.h * s * l, 0.0);
        for (row, out) in x.chunks(self.w).zip(scratch.chunks_mut(s * l)) {
            for r in 0..s {
                out[r * l..][..l].iter_mut().zip(row[r..].iter().step_by(s)).for_each(|(o, v)| *o = *v);
            }
        }
        scratch
    }

    /// One image's input gradient (c, h, w), zero on entry, from its column gradients (9 c, ho wo):
    /// summed per tap into the phased layout, then (stride 2) put back in column order.
    fn col2im(&self, col: &[f32], dx: &mut [f32], scratch: &mut Vec<f32>) {
        if self.s == 1 {
            return self.add_cols(col, dx);
        }
        let (s, l) = (self.s, self.l());
        scratch.clear();
        scratch.resize(self.c * self.h * s * l, 0.0);
        self.add_cols(col, scratch);
        for (row, phased) in dx.chunks_mut(self.w).zip(scratch.chunks(s * l)) {
            for r in 0..s {
                row[r..].iter_mut().step_by(s).zip(&phased[r * l..][..l]).for_each(|(d, g)| *d = *g);
            }
        }
    }

    /// Adds every column gradient into the (phased) input gradient `dx` it came from.
    fn add_cols(&self, col: &[f32], dx: &mut [f32]) {
        let p = self.ho * self.wo;
        let taps = [0, 1, 2].map(|kx| self.tap(kx));
        self.rows(|at, line| {
            let Some(line) = line else { return };
            for (kx, (ox, from)) in taps.iter().cloned().enumerate() {
                let g = &col[at + kx * p..][ox];
                dx[line + from..][..g.len()].iter_mut().zip(g).for_each(|(d, g)| *d += g);
            }
        });
    }
}

impl Conv3x3Backend for Flex {
    fn conv3x3(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, stride: usize) -> FlexTensor {
        let ((xs, x), (ws, w), (_, b)) = (values(&x), values(&weight), values(&bias));
        let (n, co) = (xs[0], ws[0]);
        let d = Dims::new(xs[1], xs[2], xs[3], stride);
        assert_eq!(&ws[1..], &[d.c, 3, 3], "weight (co, c, 3, 3) for {} input channels", d.c);
        let (k, p) = d.col();
        let mut out = vec![0f32; n * co * p];
        out.par_chunks_mut(co * p).enumerate().for_each_init(
            || (vec![0f32; k * p], Vec::new()),
            |(col, scratch), (i, out)| {
                d.im2col(&x[i * d.c * d.h * d.w..][..d.c * d.h * d.w], col, scratch);
                matmul(co, p, k, out, (&w, k as isize, 1), (col, p as isize, 1), false);
                for (row, &bias) in out.chunks_mut(p).zip(b.iter()) {
                    row.iter_mut().for_each(|v| *v += bias);
                }
            },
        );
        tensor(out, &[n, co, d.ho, d.wo])
    }

    fn conv3x3_grad_params(x: FlexTensor, grad: FlexTensor, stride: usize) -> (FlexTensor, FlexTensor) {
        let ((xs, x), (gs, g)) = (values(&x), values(&grad));
        let (n, co) = (xs[0], gs[1]);
        let d = Dims::new(xs[1], xs[2], xs[3], stride);
        let (k, p) = d.col();
        // Each worker sums its images' (dW^T, db), then the workers' sums are added.
        let (dw, db) = (0..n)
            .into_par_iter()
            .fold(
                || (vec![0f32; co * k], vec![0f32; co], vec![0f32; k * p], Vec::new()),
                |(mut dw, mut db, mut col, mut scratch), i| {
                    d.im2col(&x[i * d.c * d.h * d.w..][..d.c * d.h * d.w], &mut col, &mut scratch);
                    let gi = &g[i * co * p..][..co * p];
                    // dW^T (k, co) += col (k, p) dOut^T (p, co): gemm runs this about three times
                    // faster than dW (co, k) += dOut col^T for the 8 -> 16 layer (measured; that
                    // layer's weight gradient was a quarter of the update).
                    matmul(k, co, p, &mut dw, (&col, p as isize, 1), (gi, 1, p as isize), true);
                    for (b, row) in db.iter_mut().zip(gi.chunks(p)) {
                        *b += lane_sum(row.len(), |j| row[j]).iter().sum::<f32>();
                    }
                    (dw, db, col, scratch)
                },
            )
            .map(|(dw, db, _, _)| (dw, db))
            .reduce(
                || (vec![0f32; co * k], vec![0f32; co]),
                |(mut a, mut b), (c, e)| {
                    a.iter_mut().zip(&c).for_each(|(a, c)| *a += c);
                    b.iter_mut().zip(&e).for_each(|(b, e)| *b += e);
                    (a, b)
                },
            );
        let dw: Vec<f32> = (0..co * k).map(|i| dw[(i % k) * co + i / k]).collect(); // (co, k)
        (tensor(dw, &[co, d.c, 3, 3]), tensor(db, &[co]))
    }

    fn conv3x3_grad_input(weight: FlexTensor, grad: FlexTensor, h: usize, w: usize, stride: usize) -> FlexTensor {
        let ((ws, wt), (gs, g)) = (values(&weight), values(&grad));
        let (n, co) = (gs[0], gs[1]);
        let d = Dims::new(ws[1], h, w, stride);
        let (k, p) = d.col();
        let mut dx = vec![0f32; n * d.c * h * w];
        dx.par_chunks_mut(d.c * h * w).enumerate().for_each_init(
            || (vec![0f32; k * p], Vec::new()),
            |(col, scratch), (i, dx)| {
                // dcol (k, p) = W^T (k, co) dOut (co, p)
                matmul(k, p, co, col, (&wt, 1, k as isize), (&g[i * co * p..][..co * p], p as isize, 1), false);
                d.col2im(col, dx, scratch);
            },
        );
        tensor(dx, &[n, d.c, h, w])
    }
}

/// The node the convolution records: parents x, weight, bias.
#[derive(Debug)]
struct Conv3x3Node;

#[derive(Clone, Debug)]
struct NodeState {
    x: NodeId,
    weight: NodeId,
    h: usize,
    w: usize,
    stride: usize,
}

impl<B: Backend + Conv3x3Backend> Backward<B, 3> for Conv3x3Node {
    type State = NodeState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let [x_node, weight_node, bias_node] = ops.parents;
        let x: B::FloatTensorPrimitive = checkpointer.retrieve_node_output(s.x);
        let weight: B::FloatTensorPrimitive = checkpointer.retrieve_node_output(s.weight);
        if let Some(node) = x_node {
            // The first layer's input (the camera images) has none to take.
            grads.register::<B>(node.id, B::conv3x3_grad_input(weight, grad.clone(), s.h, s.w, s.stride));
        }
        if weight_node.is_some() || bias_node.is_some() {
            let (dw, db) = B::conv3x3_grad_params(x, grad, s.stride);
            if let Some(node) = weight_node {
                grads.register::<B>(node.id, dw);
            }
            if let Some(node) = bias_node {
                grads.register::<B>(node.id, db);
            }
        }
    }
}

impl<B: Backend + Conv3x3Backend, C: CheckpointStrategy> Conv3x3Backend for Autodiff<B, C> {
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, stride: usize) -> FloatTensor<Self> {
        let shape = x.primitive().shape();
        match Conv3x3Node.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = NodeState { x: prep.checkpoint(&x), weight: prep.checkpoint(&weight), h: shape[2], w: shape[3], stride };
                prep.finish(state, B::conv3x3(x.into_primitive(), weight.into_primitive(), bias.into_primitive(), stride))
            }
            OpsKind::UnTracked(prep) => prep.finish(B::conv3x3(x.into_primitive(), weight.into_primitive(), bias.into_primitive(), stride)),
        }
    }

    // Gradients of gradients are never asked for: these run the inner backend on constants.
    fn conv3x3_grad_params(x: FloatTensor<Self>, grad: FloatTensor<Self>, stride: usize) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let (dw, db) = B::conv3x3_grad_params(Self::inner(x), Self::inner(grad), stride);
        (Self::from_inner(dw), Self::from_inner(db))
    }

    fn conv3x3_grad_input(weight: FloatTensor<Self>, grad: FloatTensor<Self>, h: usize, w: usize, stride: usize) -> FloatTensor<Self> {
        Self::from_inner(B::conv3x3_grad_input(Self::inner(weight), Self::inner(grad), h, w, stride))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use burn::tensor::Distribution;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;

    fn close<const D: usize>(a: Tensor<D>, b: Tensor<D>, what: &str) {
        let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap(), b.into_data().try_to_vec::<f32>().unwrap());
        assert_eq!(a.len(), b.len(), "{what}");
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst <= 1e-5 * scale * 10.0, "{what}: off by {worst} (values up to {scale})");
    }

    #[test]
    fn matches_burns_conv2d_and_its_gradients() {
        let dev = Device::flex().autodiff();
        assert!(on_flex(&dev) && on_flex(&Device::flex()));
        // The student's layers (3 -> 8 stride 1, 8 -> 16 stride 2), odd sizes where stride 2
        // leaves a last row and column, and stride 3 (three phases a row, one of them short).
        for (c, co, h, w, stride) in [(3, 8, 12, 12, 1), (8, 16, 12, 12, 2), (2, 3, 7, 9, 2), (4, 5, 5, 6, 1), (2, 3, 8, 7, 3)] {
            let u = Distribution::Uniform(-1.0, 1.0);
            let x = Tensor::<4>::random([3, c, h, w], u, &dev).require_grad();
            let weight = Tensor::<4>::random([co, c, 3, 3], u, &dev).require_grad();
            let bias = Tensor::<1>::random([co], u, &dev).require_grad();
            let ours = conv3x3(x.clone(), weight.clone(), bias.clone(), stride);
            let burns = conv2d(x.clone(), weight.clone(), Some(bias.clone()), ConvOptions::new([stride, stride], [1, 1], [1, 1], 1));
            assert_eq!(ours.dims(), burns.dims());
            let what = format!("{c} -> {co}, {h} x {w}, stride {stride}");
            close(ours.clone(), burns.clone(), &format!("output of {what}"));
            // A random weighting of the outputs, so every output's gradient differs.
            let probe = Tensor::<4>::random(ours.dims(), u, &dev);
            let g_ours = (ours * probe.clone()).sum().backward();
            let g_burn = (burns * probe).sum().backward();
            close(x.grad(&g_ours).unwrap(), x.grad(&g_burn).unwrap(), &format!("input gradient of {what}"));
            close(weight.grad(&g_ours).unwrap(), weight.grad(&g_burn).unwrap(), &format!("weight gradient of {what}"));
            close(bias.grad(&g_ours).unwrap(), bias.grad(&g_burn).unwrap(), &format!("bias gradient of {what}"));
        }
    }

    #[test]
    fn untracked_inputs_get_no_gradient_and_inference_needs_no_graph() {
        let dev = Device::flex().autodiff();
        let u = Distribution::Uniform(-1.0, 1.0);
        // Camera images: no gradient asked for; the weight still gets one.
        let x = Tensor::<4>::random([2, 3, 8, 8], u, &dev);
        let weight = Tensor::<4>::random([4, 3, 3, 3], u, &dev).require_grad();
        let bias = Tensor::<1>::random([4], u, &dev);
        let g = conv3x3(x.clone(), weight.clone(), bias.clone(), 1).sum().backward();
        assert!(x.grad(&g).is_none() && bias.grad(&g).is_none() && weight.grad(&g).is_some());
        // Without autodiff (evaluation) it is a plain forward.
        let plain = conv3x3(x.clone().inner(), weight.clone().inner(), bias.clone().inner(), 2);
        let burns = conv2d(x.inner(), weight.inner(), Some(bias.inner()), ConvOptions::new([2, 2], [1, 1], [1, 1], 1));
        close(plain, burns, "inference");
    }
}
