#!/usr/bin/env python3
"""Plots scalars of a grasp-gpu log folder from its TensorBoard event files (read by TensorBoard itself).

  plot_tensorboard.py LOG_DIR [LOG_DIR ...] OUT.png [--tags Episode/rew_keypoints Train/mean_reward] [--logy]
  plot_tensorboard.py logs/grasp_bc bc_loss.png --tags Loss/action Loss/pose --logy   # the student
  plot_tensorboard.py s1/grasp_rl s2/grasp_rl s3/grasp_rl seeds.png                    # runs side by side

Needs `pip install tensorboard matplotlib`.
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", metavar="LOG_DIR ... OUT.png", help="log folders, then the image to write")
    p.add_argument("--tags", nargs="+", default=["Episode/rew_keypoints"])
    p.add_argument("--logy", action="store_true", help="logarithmic y axis (losses)")
    a = p.parse_args()
    if len(a.paths) < 2:
        p.error("give at least one log folder and the image to write")
    dirs, out = a.paths[:-1], a.paths[-1]
    fig, ax = plt.subplots(figsize=(7, 4))
    for d in dirs:
        acc = EventAccumulator(d, size_guidance={"scalars": 0})
        acc.Reload()
        for tag in a.tags:
            s = acc.Scalars(tag)
            ax.plot([e.step for e in s], [e.value for e in s], label=tag if len(dirs) == 1 else f"{d}: {tag}")
    ax.set_xlabel("iteration")
    if a.logy:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(", ".join(dirs))
    fig.tight_layout()
    fig.savefig(out, dpi=100)


if __name__ == "__main__":
    main()
