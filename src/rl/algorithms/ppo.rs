//! PPO (the rsl_rl recipe): GAE with time-out bootstrapping over a rollout (storage/rollout.rs),
//! clipped surrogate and clipped value loss, epochs x mini-batches of Adam with global grad-norm
//! clipping, and the KL-adaptive learning rate.

use super::optim::{adam, clip_grad_norm, permutation};
use crate::config::PpoConfig;
use crate::rl::distributed::Ranks;
use crate::rl::networks::actor_critic::{ActorCritic, entropy, kl_mean, log_prob};
use crate::rl::storage::Rollout;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Distribution, Tensor};

/// What the policy did in one state: sampled actions, their log-probability, V(s), the mean.
pub struct Act {
    pub actions: Tensor<2>,
    pub log_prob: Tensor<1>,
    pub value: Tensor<1>,
    pub mean: Tensor<2>,
}

/// Means over the update's mini-batches.
#[derive(Debug, Clone, Copy, Default)]
pub struct UpdateStats {
    pub value_loss: f32,
    pub surrogate_loss: f32,
    pub entropy: f32,
    pub kl: f32,
}

pub struct Ppo {
    pub cfg: PpoConfig,
    /// The trainable networks, on the autodiff variant of `device`.
    pub model: ActorCritic,
    pub opt: ModuleOptimizer,
    pub lr: f64,
    pub device: Device,
    /// The ranks this update is shared with (docs/distributed.md): one by default.
    pub ranks: Ranks,
    rng: u64,
}

/// rsl_rl's learning-rate bounds under the adaptive schedule.
const LR_MIN: f64 = 1e-5;
const LR_MAX: f64 = 1e-2;

impl Ppo {
    pub fn new(cfg: &PpoConfig, num_obs: usize, num_actions: usize, device: &Device, seed: u64) -> Self {
        let ad = device.clone().autodiff();
        let model = ActorCritic::new(num_obs, num_actions, &cfg.actor_hidden, &cfg.critic_hidden, cfg.init_std, &ad);
        Self {
            cfg: cfg.clone(),
            model,
            opt: adam().init(),
            lr: cfg.learning_rate,
            device: device.clone(),
            ranks: Ranks::default(),
            rng: seed ^ 0x9E37_79B9_7F4A_7C15,
        }
    }

    /// Samples actions from the policy for `obs` (on `device`), without building a graph.
    pub fn act(&self, policy: &ActorCritic, obs: Tensor<2>) -> Act {
        let (mean, std) = policy.policy(obs.clone());
        let noise = Tensor::<2>::random(mean.dims(), Distribution::Normal(0.0, 1.0), &self.device);
        let actions = mean.clone() + noise * std.clone().unsqueeze::<2>();
        Act { log_prob: log_prob(actions.clone(), mean.clone(), std), value: policy.value(obs), actions, mean }
    }

    /// One PPO update over the rollout; `last_values` = V(s) after its last step.
    pub fn update(&mut self, r: &Rollout, last_values: Tensor<1>) -> UpdateStats {
        let c = self.cfg.clone();
        let (returns, advantages) = gae(&r.rewards, &r.values, &r.dones, last_values, c.gamma, c.lam);
        let cat1 = |v: &[Tensor<1>]| Tensor::cat(v.to_vec(), 0);
        let cat2 = |v: &[Tensor<2>]| Tensor::cat(v.to_vec(), 0);
        let (obs, actions, old_lp, old_v, old_mean) = (cat2(&r.obs), cat2(&r.actions), cat1(&r.log_probs), cat1(&r.values), cat2(&r.means));
        let (returns, advantages) = (cat1(&returns), cat1(&advantages));
        // advantages normalised over the whole batch (rsl_rl's default), every rank's together
        let advantages = normalise(advantages, &self.ranks);
        let old_std = self.model.std.val().clamp_min(1e-4).detach().without_autodiff();

        let n = obs.dims()[0];
        let batch = n / c.mini_batches;
        let mut sums = [Tensor::<1>::zeros([1], &self.device), Tensor::zeros([1], &self.device), Tensor::zeros([1], &self.device)];
        let mut kl_sum = 0f32;
        let updates = (c.epochs * c.mini_batches) as f32;
        for _ in 0..c.epochs {
            let perm = permutation(&mut self.rng, n, &self.device);
            for b in 0..c.mini_batches {
                let idx = perm.clone().slice([b * batch..(b + 1) * batch]);
                let pick2 = |t: &Tensor<2>| t.clone().select(0, idx.clone());
                let pick1 = |t: &Tensor<1>| t.clone().select(0, idx.clone());
                let (o, a, olp, ov, om, ret, adv) =
                    (pick2(&obs), pick2(&actions), pick1(&old_lp), pick1(&old_v), pick2(&old_mean), pick1(&returns), pick1(&advantages));

                let (mean, std) = self.model.policy(o.clone());
                // every rank adapts its learning rate to the same (mean) KL
                let mut kl = [kl_mean(om, old_std.clone(), mean.clone().detach(), std.clone().detach()).into_scalar::<f32>()];
                self.ranks.mean(&mut kl);
                let [kl] = kl;
                kl_sum += kl;
                if c.schedule == "adaptive" {
                    if kl > 2.0 * c.desired_kl {
                        self.lr = (self.lr / 1.5).max(LR_MIN);
                    } else if kl < 0.5 * c.desired_kl && kl > 0.0 {
                        self.lr = (self.lr * 1.5).min(LR_MAX);
                    }
                }
                let ratio = (log_prob(a, mean, std.clone()) - olp).exp();
                let surrogate = (adv.clone().neg() * ratio.clone()).max_pair(adv.neg() * ratio.clamp(1.0 - c.clip, 1.0 + c.clip)).mean();
                let v = self.model.value(o);
                let value_loss = if c.clipped_value_loss {
                    let vc = ov.clone() + (v.clone() - ov).clamp(-c.clip, c.clip);
                    (v - ret.clone()).square().max_pair((vc - ret).square()).mean()
                } else {
                    (v - ret).square().mean()
                };
                let ent = entropy(std);
                let loss = surrogate.clone() + value_loss.clone() * c.value_loss_coef - ent.clone() * c.entropy_coef;
                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                let grads = self.ranks.mean_gradients(&self.model, grads);
                let grads = clip_grad_norm(&self.model, grads, c.max_grad_norm);
                self.model = self.opt.step(self.lr, self.model.clone(), grads);
                for (s, t) in sums.iter_mut().zip([value_loss, surrogate, ent]) {
                    *s = s.clone() + t.detach().without_autodiff();
                }
            }
        }
        let read = |t: Tensor<1>| t.into_scalar::<f32>() / updates;
        let [vl, sl, en] = sums;
        UpdateStats { value_loss: read(vl), surrogate_loss: read(sl), entropy: read(en), kl: kl_sum / updates }
    }
}

/// (a - mean) / (std + 1e-8) over every rank's advantages `a` (the standard deviation unbiased,
/// torch's), from their sums: the same numbers on one rank as on the ranks that hold its parts.
fn normalise(a: Tensor<1>, ranks: &Ranks) -> Tensor<1> {
    // one rank: Burn's ops, as before (the recipe is chaotic: a change of rounding moves whole runs)
    if ranks.size() == 1 {
        return (a.clone() - a.clone().mean()) / (a.var(0).sqrt() + 1e-8);
    }
    let v: Vec<f32> = a.clone().into_data().iter::<f32>().collect();
    // two passes (the mean, then the squares about it), as the variance of one rank is taken
    let mut s = [v.len() as f64, v.iter().map(|&x| x as f64).sum()];
    ranks.sum(&mut s);
    let [n, sum] = s;
    let mean = sum / n;
    let mut sq = [v.iter().map(|&x| (x as f64 - mean).powi(2)).sum()];
    ranks.sum(&mut sq);
    let std = (sq[0] / (n - 1.0)).sqrt();
    (a - mean as f32) / (std as f32 + 1e-8)
}

/// Generalised advantage estimation over a rollout (rsl_rl's): returns and advantages per step.
pub fn gae(
    rewards: &[Tensor<1>],
    values: &[Tensor<1>],
    dones: &[Tensor<1>],
    last_values: Tensor<1>,
    gamma: f32,
    lam: f32,
) -> (Vec<Tensor<1>>, Vec<Tensor<1>>) {
    let t = rewards.len();
    let (mut returns, mut advantages) = (vec![None; t], vec![None; t]);
    let mut adv = last_values.clone().zeros_like();
    for k in (0..t).rev() {
        let next = if k + 1 == t { last_values.clone() } else { values[k + 1].clone() };
        let not_done = dones[k].clone().neg() + 1.0;
        let delta = rewards[k].clone() + not_done.clone() * next * gamma - values[k].clone();
        adv = delta + not_done * adv * (gamma * lam);
        returns[k] = Some(adv.clone() + values[k].clone());
        advantages[k] = Some(adv.clone());
    }
    (returns.into_iter().map(Option::unwrap).collect(), advantages.into_iter().map(Option::unwrap).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn t(v: &[f32]) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), &Device::flex())
    }

    fn vals(t: &Tensor<1>) -> Vec<f32> {
        t.clone().into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn gae_matches_hand_computed_numbers() {
        // two steps, one env that ends after step 0; gamma 0.9, lambda 0.5
        let (g, l) = (0.9f32, 0.5f32);
        let rewards = [t(&[1.0]), t(&[2.0])];
        let values = [t(&[0.5]), t(&[1.0])];
        let dones = [t(&[1.0]), t(&[0.0])];
        let (ret, adv) = gae(&rewards, &values, &dones, t(&[3.0]), g, l);
        // step 1: delta = 2 + 0.9 * 3 - 1 = 3.7, adv = 3.7
        // step 0: done, so delta = 1 - 0.5 = 0.5 and nothing flows back: adv = 0.5
        assert!((vals(&adv[1])[0] - 3.7).abs() < 1e-6);
        assert!((vals(&adv[0])[0] - 0.5).abs() < 1e-6);
        assert!((vals(&ret[1])[0] - 4.7).abs() < 1e-6 && (vals(&ret[0])[0] - 1.0).abs() < 1e-6);
        // without the episode end, step 0 takes 0.9 * 1 - 0.5 + 1 = 1.4 plus 0.45 * 3.7
        let (_, adv) = gae(&rewards, &values, &[t(&[0.0]), t(&[0.0])], t(&[3.0]), g, l);
        assert!((vals(&adv[0])[0] - (1.4 + 0.45 * 3.7)).abs() < 1e-5);
    }
}
