"""Times the student's update in torch on the CPU, the reference for `grasp-gpu bench bc`.

    pip install torch && python3 tools/bench_bc_torch.py [--batch 1000] [--steps 3] [--threads 2] [--json]

The same network and update as src/rl/networks/student.rs and src/rl/algorithms/bc.rs (docs/recipe.md,
stage 2): a CNN shared by the left and the right 64 x 64 view (3->8 s1, 8->16 s2, 16->32 s2, each
with BatchNorm and ReLU, adaptive average pooling to 4 x 4), fusion 1024 -> 512 with ReLU and dropout 0.1, the action head [128, 128, 64] on the fused
features plus the 7-float hand pose, the pose head [64, 64] on each view; loss = action MSE + both
views' pose losses; backward, global grad-norm clip 1.0, Adam lr 1e-3. Random data, as bench bc.
"""
import json

import torch
from torch import nn

from torch_bench import mlp, parse, timed


class Student(nn.Module):
    def __init__(self):
        super().__init__()
        chans, convs = [3, 8, 16, 32], []
        for k, (a, b) in enumerate(zip(chans, chans[1:])):
            convs += [nn.Conv2d(a, b, 3, stride=1 if k == 0 else 2, padding=1), nn.BatchNorm2d(b), nn.ReLU()]
        self.encoder = nn.Sequential(*convs, nn.AdaptiveAvgPool2d(4), nn.Flatten())
        self.fusion = nn.Sequential(nn.Linear(1024, 512), nn.ReLU(), nn.Dropout(0.1))
        self.action = mlp(512 + 7, [128, 128, 64], 6)
        self.pose = mlp(512, [64, 64], 7)

    def forward(self, images, hand):
        n, _, h, w = images.shape
        f = self.encoder(images.reshape(2 * n, 3, h, w)).reshape(n, 1024)
        fused = self.fusion(f)
        return self.action(torch.cat([fused, hand], 1)), self.pose(f[:, :512]), self.pose(f[:, 512:])


def pose_loss(pred, target):
    q = pred[:, 3:] / (pred[:, 3:].norm(dim=1, keepdim=True) + 1e-8)
    return ((pred[:, :3] - target[:, :3]) ** 2).mean() + (1 - (q * target[:, 3:]).sum(1).abs()).mean()


def main():
    a = parse(batch=1000, steps=3)
    torch.manual_seed(0)
    model = Student()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    b = a.batch
    images, hand, box, teacher = torch.rand(b, 6, 64, 64), torch.rand(b, 7) * 2 - 1, torch.rand(b, 7) * 2 - 1, torch.rand(b, 6) * 2 - 1

    def losses():
        action, left, right = model(images, hand)
        return ((action - teacher) ** 2).mean() + pose_loss(left, box) + pose_loss(right, box)

    def update():
        loss = losses()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    times = timed(update, a.steps, warmup=1)
    ms = sum(times) / len(times)
    # the forward pass and the losses alone (training mode, graph recorded), as bench bc's forward_ms
    fwd = sum(timed(lambda: losses().item(), a.steps, warmup=0)) / a.steps
    if a.json:
        print(json.dumps({"bench": "bc_torch", "update_ms": ms, "forward_ms": fwd, "batch": b, "threads": a.threads, "torch": torch.__version__}))
    else:
        print(f"torch {torch.__version__} on {a.threads} threads: {ms:.0f} ms per {b}-sample student update (mean of {a.steps}; forward and losses {fwd:.0f} ms)")


if __name__ == "__main__":
    main()
