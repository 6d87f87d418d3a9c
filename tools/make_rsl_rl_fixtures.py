"""Writes small rsl_rl-style PyTorch checkpoints of the teacher's actor for grasp-gpu's import tests.

    pip install torch && python3 tools/make_rsl_rl_fixtures.py [tests/data/rsl_rl]

Both layouts that rsl_rl writes, with one set of weights (seeded):
  model_v2.pt  rsl_rl 2.x: {"model_state_dict": {actor.0.weight ... actor.6.bias, critic.*, std}, "iter", ...}
  model_v5.pt  newer:      {"actor_state_dict": {mlp.0.weight ... mlp.6.bias, distribution.std_param},
                            "critic_state_dict": {mlp.*}, "iter", ...}
The actor is the recipe's shape (14 -> hidden -> 6, ReLU) with small hidden layers so the files stay small;
config.toml beside them tells grasp-gpu that size. outputs.json holds the actor's mean for a few fixed
observations: the Rust test checks that our actor, loaded from either file, gives the same numbers.
"""
import json
import os
import sys

import torch
from torch import nn

HIDDEN = [32, 32, 16]
NUM_OBS, NUM_ACTIONS = 14, 6


def mlp(out):
    dims = [NUM_OBS] + HIDDEN
    layers = []
    for a, b in zip(dims, dims[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(dims[-1], out))
    return nn.Sequential(*layers)


def main(out_dir):
    torch.manual_seed(7)
    actor, critic = mlp(NUM_ACTIONS), mlp(1)
    std = torch.linspace(0.3, 0.8, NUM_ACTIONS)
    os.makedirs(out_dir, exist_ok=True)
    v2 = {f"actor.{k}": v for k, v in actor.state_dict().items()}
    v2.update({f"critic.{k}": v for k, v in critic.state_dict().items()})
    v2["std"] = std.clone()
    torch.save({"model_state_dict": v2, "iter": 300, "infos": None}, os.path.join(out_dir, "model_v2.pt"))
    a5 = {f"mlp.{k}": v for k, v in actor.state_dict().items()}
    a5["distribution.std_param"] = std.clone()
    c5 = {f"mlp.{k}": v for k, v in critic.state_dict().items()}
    torch.save({"actor_state_dict": a5, "critic_state_dict": c5, "iter": 300, "infos": None}, os.path.join(out_dir, "model_v5.pt"))

    g = torch.Generator().manual_seed(11)
    obs = torch.rand(4, NUM_OBS, generator=g) * 2.0 - 1.0
    with torch.no_grad():
        mean = actor(obs)
    with open(os.path.join(out_dir, "outputs.json"), "w") as f:
        json.dump({"obs": obs.tolist(), "mean": mean.tolist(), "std": std.tolist()}, f, indent=1)
    with open(os.path.join(out_dir, "config.toml"), "w") as f:
        f.write(f"# The fixtures' network sizes (tools/make_rsl_rl_fixtures.py).\n[ppo]\nactor_hidden = {HIDDEN}\ncritic_hidden = {HIDDEN}\n")
    print(f"wrote {out_dir}: model_v2.pt, model_v5.pt, outputs.json, config.toml (torch {torch.__version__})")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "tests", "data", "rsl_rl"))
