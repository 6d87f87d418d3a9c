#!/usr/bin/env python3
"""One line per `eval.json` (what `grasp-gpu eval` writes): where a policy's failures come from.

    python3 tools/eval_summary.py logs/grasp_bc/eval.json [more eval.json ...]

Per file: boxes lifted; failures, and how many of them were knocks (the policy's episode moved the
box by more than 1 cm or turned it by more than 10 degrees); over the boxes the policy left in place,
the spread (standard deviation) of the hand's reach from the box centre along x (the cameras' line of
sight: depth) and along y (across it); and for the student, the median distance at which its pose
head placed the box (and per axis, where eval.json has `box_seen`), over the boxes left in place (a knocked box is seen at the policy's last step,
often tipped, a pose training never shows), and over those of them that failed, with the median
distance of the hand's reach from the box there. No dependencies.
"""
import json
import statistics
import sys


def summary(path):
    d = json.load(open(path))
    envs = d["envs"]
    failed = [e for e in envs if not e["success"]]
    knocked = [e for e in failed if e["box_moved"] > 0.01 or e["box_turned_deg"] > 10.0]
    still = [e for e in envs if e["box_moved"] <= 0.01 and e["box_turned_deg"] <= 10.0]
    spread = [100 * statistics.pstdev(e["hand_reached"][k] - e["box_start"][k] for e in still) if len(still) > 1 else float("nan") for k in (0, 1)]
    line = f"{path}: {d['stage']} seed {d['seed']}: lifted {d['successes']}/{d.get('episodes', d['num_envs'])}, knocks {len(knocked)} of {len(failed)} failures"
    line += f", reach spread x {spread[0]:.1f} cm, y {spread[1]:.1f} cm over {len(still)} boxes left in place"
    seen = [e["box_seen_error"] for e in still if e.get("box_seen_error") is not None]
    if seen:
        line += f", box seen {100 * statistics.median(seen):.1f} cm off (median)"
    at = [e for e in still if e.get("box_seen") is not None]
    if at:
        axes = [100 * statistics.median(abs(e["box_seen"][k] - e["box_start"][k]) for e in at) for k in range(3)]
        line += f" (x {axes[0]:.1f}, y {axes[1]:.1f}, z {axes[2]:.1f} cm)"
    missed = [e for e in still if not e["success"]]
    if missed:
        reach = statistics.median(sum((e["hand_reached"][k] - e["box_start"][k]) ** 2 for k in (0, 1)) ** 0.5 for e in missed)
        line += f"; {len(missed)} failed in place, reached {100 * reach:.1f} cm off in x-y"
        if seen:
            line += f", seen {100 * statistics.median(e['box_seen_error'] for e in missed):.1f} cm off"
    return line


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for path in sys.argv[1:]:
        print(summary(path))


if __name__ == "__main__":
    main()
