//! The teacher's networks (docs/recipe.md, stage 1): separate actor and critic MLPs with ReLU, and a Gaussian
//! policy with one learned standard deviation per action dimension ("scalar" std, as rsl_rl).

use crate::ops::linear::dense;
use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};

const LN_2PI: f32 = 1.837_877_1;
/// The std is a free parameter: keep it off zero so log-probabilities stay finite.
const MIN_STD: f32 = 1e-4;

#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// input -> hidden... -> output, ReLU between layers, none after the last.
    pub fn new(input: usize, hidden: &[usize], output: usize, dev: &Device) -> Self {
        let dims: Vec<usize> = std::iter::once(input).chain(hidden.iter().copied()).chain(std::iter::once(output)).collect();
        Self { layers: dims.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(dev)).collect() }
    }

    /// Its layers, input first.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// The widths of the hidden layers.
    pub fn hidden(&self) -> Vec<usize> {
        self.layers.iter().skip(1).map(|l| l.weight.dims()[0]).collect()
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        self.layers.iter().enumerate().fold(x, |h, (i, l)| dense(l, h, i < last))
    }
}

#[derive(Module, Debug)]
pub struct ActorCritic {
    pub actor: Mlp,
    pub critic: Mlp,
    /// (num_actions) action standard deviation.
    pub std: Param<Tensor<1>>,
}

impl ActorCritic {
    pub fn new(obs: usize, actions: usize, actor_hidden: &[usize], critic_hidden: &[usize], init_std: f32, dev: &Device) -> Self {
        Self {
            actor: Mlp::new(obs, actor_hidden, actions, dev),
            critic: Mlp::new(obs, critic_hidden, 1, dev),
            std: Param::from_tensor(Tensor::ones([actions], dev) * init_std),
        }
    }

    /// Policy mean (n, a) and std (a).
    pub fn policy(&self, obs: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        (self.actor.forward(obs), self.std.val().clamp_min(MIN_STD))
    }

    /// V(obs), (n).
    pub fn value(&self, obs: Tensor<2>) -> Tensor<1> {
        self.critic.forward(obs).squeeze_dim::<1>(1)
    }
}

/// log N(a; mean, std), summed over action dimensions: (n).
pub fn log_prob(a: Tensor<2>, mean: Tensor<2>, std: Tensor<1>) -> Tensor<1> {
    let s = std.unsqueeze::<2>();
    let z = (a - mean) / s.clone();
    let per_dim = z.square() * (-0.5) - s.log() - 0.5 * LN_2PI;
    per_dim.sum_dim(1).squeeze_dim::<1>(1)
}

/// Entropy of the Gaussian, summed over action dimensions (the same for every sample): (1).
pub fn entropy(std: Tensor<1>) -> Tensor<1> {
    (std.log() + 0.5 + 0.5 * LN_2PI).sum()
}

/// KL(old || new) per sample, summed over action dimensions, averaged over the batch: (1).
pub fn kl_mean(old_mean: Tensor<2>, old_std: Tensor<1>, mean: Tensor<2>, std: Tensor<1>) -> Tensor<1> {
    let (os, s) = (old_std.unsqueeze::<2>(), std.unsqueeze::<2>());
    let kl = (s.clone() / os.clone()).log() + (os.square() + (old_mean - mean).square()) / (s.square() * 2.0) - 0.5;
    kl.sum_dim(1).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn t2(v: &[f32], shape: [usize; 2]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v.to_vec(), shape), &Device::flex())
    }

    fn t1(v: &[f32]) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), &Device::flex())
    }

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().try_to_vec::<f32>().unwrap()[0]
    }

    #[test]
    fn gaussian_log_prob_entropy_and_kl_match_hand_computed_values() {
        // a = (1, -1), mean = (0, 0), std = (1, 2): log p = -0.5 - 0.125 - ln 2 - ln(2 pi)
        let lp = scalar(log_prob(t2(&[1.0, -1.0], [1, 2]), t2(&[0.0, 0.0], [1, 2]), t1(&[1.0, 2.0])));
        let want = -0.5 - 0.125 - 2f32.ln() - LN_2PI;
        assert!((lp - want).abs() < 1e-5, "{lp} vs {want}");
        // H = sum(ln std) + d (1 + ln 2 pi) / 2
        let h = scalar(entropy(t1(&[1.0, 2.0])));
        assert!((h - (2f32.ln() + 1.0 + LN_2PI)).abs() < 1e-5, "{h}");
        // KL of N(0,1) || N(1,2) per dim: ln 2 + (1 + 1) / 8 - 0.5
        let kl = scalar(kl_mean(t2(&[0.0], [1, 1]), t1(&[1.0]), t2(&[1.0], [1, 1]), t1(&[2.0])));
        assert!((kl - (2f32.ln() + 0.25 - 0.5)).abs() < 1e-5, "{kl}");
    }
}
