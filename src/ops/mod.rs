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
use std::mem::MaybeUninit;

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

/// `dst`, memory not yet written, filled with copies of `row` (dst's length a multiple of row's):
/// an output that starts as rows of a bias, written block by block in cache rather than zeroed
/// whole first.
fn fill_rows<'a>(dst: &'a mut [MaybeUninit<f32>], row: &[f32]) -> &'a mut [f32] {
    assert_eq!(dst.len() % row.len().max(1), 0, "whole rows");
    dst.chunks_mut(row.len().max(1)).for_each(|d| d.iter_mut().zip(row).for_each(|(d, &v)| _ = d.write(v)));
    // SAFETY: every element was written just above.
    unsafe { &mut *(dst as *mut [MaybeUninit<f32>] as *mut [f32]) }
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
    assert!(dst.len() >= m * n);
    // SAFETY: dst holds m x n values (checked above) and is borrowed mutably, so nothing aliases it.
    unsafe { gemm_into(m, n, k, dst.as_mut_ptr(), a, b, accumulate) }
}

/// dst (m, n) = a (m, k) b (k, n) into memory not yet written (`Vec::spare_capacity_mut`): the
/// product writes every value and reads none, so a fresh output needs no zeroing pass first (for
/// the teacher's input gradients, 12,288 x 256 values a layer, that pass was 4% of its update).
/// Returns dst's m x n values, now written.
fn matmul_into<'a>(
    m: usize,
    n: usize,
    k: usize,
    dst: &'a mut [MaybeUninit<f32>],
    a: (&[f32], isize, isize),
    b: (&[f32], isize, isize),
) -> &'a mut [f32] {
    let dst = &mut dst[..m * n];
    // SAFETY: as matmul's; without accumulate gemm reads nothing of dst and writes all of it, so
    // its values are initialised when the slice is reborrowed as f32.
    unsafe {
        gemm_into(m, n, k, dst.as_mut_ptr().cast(), a, b, false);
        &mut *(dst as *mut [MaybeUninit<f32>] as *mut [f32])
    }
}

/// gemm on a row-major dst (m, n) at `dst`, which must hold m x n values (read only with accumulate).
unsafe fn gemm_into(m: usize, n: usize, k: usize, dst: *mut f32, a: (&[f32], isize, isize), b: (&[f32], isize, isize), accumulate: bool) {
    let (a, a_rs, a_cs) = a;
    let (b, b_rs, b_cs) = b;
    // Bounds: the last element each operand touches lies inside it.
    let last = |rs: isize, cs: isize, r: usize, c: usize| (r.saturating_sub(1) as isize * rs + c.saturating_sub(1) as isize * cs) as usize;
    assert!(a.len() > last(a_rs, a_cs, m, k) && b.len() > last(b_rs, b_cs, k, n));
    // SAFETY: the operands' pointers and strides stay inside their slices (checked above); dst's
    // extent is the caller's promise.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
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
