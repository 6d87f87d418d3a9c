//! What both learners' updates share: Adam with torch's settings, global grad-norm clipping, and the
//! mini-batches' random permutation.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};

/// Adam as torch (and rsl_rl) set it.
pub fn adam() -> AdamConfig {
    // torch's Adam epsilon (Burn's default is 1e-5)
    AdamConfig::new().with_epsilon(1e-8)
}

/// A random permutation of 0..n (Fisher-Yates on the splitmix64 stream `rng`), as indices on `device`.
pub fn permutation(rng: &mut u64, n: usize, device: &Device) -> Tensor<1, Int> {
    let mut idx: Vec<i64> = (0..n as i64).collect();
    for i in (1..n).rev() {
        *rng = rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        idx.swap(i, ((z ^ (z >> 31)) % (i as u64 + 1)) as usize);
    }
    Tensor::from_data(TensorData::new(idx, [n]), device)
}

/// Scales all gradients together so their global L2 norm is at most `max_norm` (torch's
/// clip_grad_norm_; Burn's own clipping works per parameter).
pub fn clip_grad_norm<M: Module>(m: &M, mut grads: GradientsParams, max_norm: f32) -> GradientsParams {
    struct SqNorm<'a> {
        grads: &'a GradientsParams,
        acc: Option<Tensor<1>>,
    }
    impl ModuleVisitor for SqNorm<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(p.id) {
                let s = g.square().sum();
                self.acc = Some(match self.acc.take() {
                    Some(a) => a + s,
                    None => s,
                });
            }
        }
    }
    struct Scale<'a> {
        grads: &'a mut GradientsParams,
        coef: Tensor<1>,
    }
    impl ModuleVisitor for Scale<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.remove::<D>(p.id) {
                let shape = [1; D];
                self.grads.register::<D>(p.id, g * self.coef.clone().reshape(shape));
            }
        }
    }
    let mut v = SqNorm { grads: &grads, acc: None };
    m.visit(&mut v);
    let Some(sq) = v.acc else { return grads };
    // on the device, no sync: coef = min(1, max_norm / (norm + 1e-6))
    let coef = (sq.sqrt() + 1e-6).recip().mul_scalar(max_norm).clamp_max(1.0);
    m.visit(&mut Scale { grads: &mut grads, coef });
    grads
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::networks::ActorCritic;

    #[test]
    fn grad_norm_clipping_scales_all_gradients_together() {
        let dev = Device::flex().autodiff();
        let m = ActorCritic::new(2, 1, &[3], &[3], 1.0, &dev);
        let x = Tensor::<2>::ones([4, 2], &dev) * 10.0;
        let loss = m.value(x.clone()).sum() * 100.0 + m.policy(x).0.sum();
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        let clipped = clip_grad_norm(&m, grads, 1.0);
        let mut v = NormOf { grads: &clipped, sq: 0.0 };
        m.visit(&mut v);
        assert!((v.sq.sqrt() - 1.0).abs() < 1e-3, "global norm after clipping {}", v.sq.sqrt());
    }

    struct NormOf<'a> {
        grads: &'a GradientsParams,
        sq: f32,
    }

    impl ModuleVisitor for NormOf<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(p.id) {
                self.sq += g.square().sum().into_scalar::<f32>();
            }
        }
    }
}
