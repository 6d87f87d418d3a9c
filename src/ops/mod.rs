//! The networks' heavy ops, each one function that runs Burn's ops on any backend and, on Burn's
//! CPU backend (Flex), a kernel of ours with its backward pass as a Burn backend extension: Burn's
//! composed ops there make many passes over each activation, each into a fresh allocation, and its
//! conv2d's weight gradient runs on a single thread. Each file tests its kernel against Burn's ops.
//!
//! - conv.rs: the student's 3 x 3 convolutions;
//! - norm.rs: BatchNorm (training mode) then ReLU;
//! - keypoints.rs: the spatial softmax;
//! - linear.rs: a dense layer with an optional ReLU (the teacher's MLPs and the student's heads).

pub mod conv;
pub mod keypoints;
pub mod linear;
pub mod norm;

use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::{DType, Device, Shape};

/// Whether tensors on `dev` run on Flex (with or without autodiff): where this convolution applies.
pub fn on_flex(dev: &Device) -> bool {
    *dev == Device::flex() || *dev == Device::flex().autodiff()
}

/// The contiguous f32 values of a Flex tensor, and its shape.
fn values(t: &FlexTensor) -> (Vec<usize>, std::borrow::Cow<'_, [f32]>) {
    assert_eq!(t.dtype(), DType::F32, "the student's convolution runs in f32");
    let shape = t.layout().shape().to_vec();
    match t.as_slice::<f32>() {
        Some(s) => (shape, std::borrow::Cow::Borrowed(s)),
        None => (shape, std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().expect("contiguous").to_vec())),
    }
}

fn tensor(v: Vec<f32>, shape: &[usize]) -> FlexTensor {
    FlexTensor::new(burn::tensor::Bytes::from_elems(v), Layout::contiguous(Shape::from(shape.to_vec())), DType::F32)
}

/// Lanes of the per-slice sums: independent f32 accumulators, so that the loops vectorise.
const LANES: usize = 8;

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

/// One sum of g(k) for k in 0..len, in `LANES` lanes (lane_sums' one-value case): the caller adds
/// the lanes up, in f32 or f64.
#[inline(always)]
fn lane_sum(len: usize, g: impl Fn(usize) -> f32) -> [f32; LANES] {
    let mut sum = [[0f32; LANES]; 1];
    lane_sums(len, &mut sum, |k| [g(k)]);
    sum[0]
}

/// dst (m, n) = a (m, k) b (k, n) [+ dst], every matrix given by its row and column strides.
#[allow(clippy::too_many_arguments)]
fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], a: (&[f32], isize, isize), b: (&[f32], isize, isize), accumulate: bool) {
    let (a, a_rs, a_cs) = a;
    let (b, b_rs, b_cs) = b;
    // Bounds: the last element each operand touches lies inside it.
    let last = |rs: isize, cs: isize, r: usize, c: usize| (r.saturating_sub(1) as isize * rs + c.saturating_sub(1) as isize * cs) as usize;
    assert!(dst.len() >= m * n && a.len() > last(a_rs, a_cs, m, k) && b.len() > last(b_rs, b_cs, k, n));
    // SAFETY: the pointers and strides stay inside the slices (checked above); dst is borrowed
    // mutably, so nothing aliases it.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// A tensor's values as f32, row-major (the exporter's weights, the tests' comparisons).
pub fn vals<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 values")
}
