#!/usr/bin/env python3
"""Plots scalars of a grasp-gpu log folder from its TensorBoard event files (read by TensorBoard itself).

  plot_tensorboard.py LOG_DIR OUT.png [--tags Episode/rew_keypoints Train/mean_reward] [--logy]
  plot_tensorboard.py logs/grasp_bc bc_loss.png --tags Loss/action Loss/pose --logy   # the student

Needs `pip install tensorboard matplotlib`.
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log_dir")
    p.add_argument("out")
    p.add_argument("--tags", nargs="+", default=["Episode/rew_keypoints"])
    p.add_argument("--logy", action="store_true", help="logarithmic y axis (losses)")
    a = p.parse_args()
    acc = EventAccumulator(a.log_dir, size_guidance={"scalars": 0})
    acc.Reload()
    fig, ax = plt.subplots(figsize=(7, 4))
    for tag in a.tags:
        s = acc.Scalars(tag)
        ax.plot([e.step for e in s], [e.value for e in s], label=tag)
    ax.set_xlabel("iteration")
    if a.logy:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(a.log_dir)
    fig.tight_layout()
    fig.savefig(a.out, dpi=100)


if __name__ == "__main__":
    main()
