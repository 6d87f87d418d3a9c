"""Times one PPO update in torch on the CPU, the reference for `grasp-gpu bench ppo`.

    pip install torch && python3 tools/bench_ppo_torch.py [--batch 12288] [--steps 20] [--threads 2] [--json]

The teacher of docs/recipe.md (stage 1) and the update of src/rl/algorithms/ppo.rs on one mini-batch: actor and
critic MLPs 14 -> [256, 256, 128] -> 6 and -> 1 with ReLU, one learned std per action; the clipped
surrogate (clip 0.2), the clipped value loss (coefficient 1.0), no entropy bonus; the KL to the
previous policy (as the adaptive learning rate reads it every mini-batch); backward, one global
grad-norm clip 1.0, Adam at 3e-4. Random observations, actions, advantages and returns, as the
bench. Prints the median over --steps updates after two warm-up ones.
"""
import json
import statistics

import torch
from torch import nn

from torch_bench import mlp, parse, timed


def main():
    a = parse(batch=12288, steps=20)
    torch.manual_seed(1)
    hidden = [256, 256, 128]
    actor, critic = mlp(14, hidden, 6), mlp(14, hidden, 1)
    log_std = nn.Parameter(torch.zeros(6))
    params = list(actor.parameters()) + list(critic.parameters()) + [log_std]
    opt = torch.optim.Adam(params, lr=3e-4)
    b = a.batch
    obs = torch.rand(b, 14) * 2 - 1
    with torch.no_grad():
        old_mean, old_std = actor(obs), log_std.exp().expand(b, 6)
        dist = torch.distributions.Normal(old_mean, old_std)
        actions = dist.sample()
        old_lp, old_v = dist.log_prob(actions).sum(1), critic(obs).squeeze(1)
    adv, ret = torch.randn(b), torch.randn(b)

    def update():
        mean = actor(obs)
        std = log_std.exp().expand(b, 6)
        kl = (torch.log(std / old_std) + (old_std ** 2 + (old_mean - mean) ** 2) / (2 * std ** 2) - 0.5).sum(1).mean()
        kl.item()  # the adaptive learning rate reads it on the host
        d = torch.distributions.Normal(mean, std)
        ratio = torch.exp(d.log_prob(actions).sum(1) - old_lp)
        surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(0.8, 1.2)).mean()
        v = critic(obs).squeeze(1)
        vc = old_v + (v - old_v).clamp(-0.2, 0.2)
        value_loss = torch.max((v - ret) ** 2, (vc - ret) ** 2).mean()
        loss = surrogate + value_loss
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()

    ms = statistics.median(timed(update, a.steps, warmup=2))
    if a.json:
        print(json.dumps({"bench": "ppo_torch", "update_ms": ms, "batch": b, "threads": a.threads, "torch": torch.__version__}))
    else:
        print(f"torch {torch.__version__}, {a.threads} threads: {ms:.1f} ms per update of {b} samples (median of {a.steps})")


if __name__ == "__main__":
    main()
