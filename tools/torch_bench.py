"""What tools/bench_bc_torch.py and tools/bench_ppo_torch.py share: their command line, the MLPs,
the timing loop."""
import argparse
import time

import torch
from torch import nn


def parse(batch, steps):
    """--batch, --steps, --threads (torch's, set here), --json."""
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=batch)
    p.add_argument("--steps", type=int, default=steps)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    return a


def mlp(i, hidden, o):
    """Linear layers with ReLU between them: i -> hidden... -> o."""
    layers, d = [], i
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    return nn.Sequential(*layers, nn.Linear(d, o))


def timed(f, steps, warmup):
    """Milliseconds of each of `steps` calls of f, after `warmup` untimed ones."""
    for _ in range(warmup):
        f()
    out = []
    for _ in range(steps):
        t0 = time.perf_counter()
        f()
        out.append((time.perf_counter() - t0) * 1e3)
    return out
