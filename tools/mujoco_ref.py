#!/usr/bin/env python3
"""MuJoCo as the reference for grasp-gpu (pip install mujoco).

  mujoco_ref.py goldens [--n 64] [--seed 0] [--out tests/data/kinematics_golden.json]
      random configurations within joint ranges -> poses of hand, left_finger, right_finger and the
      6 x 9 hand Jacobian (linear rows first), the kinematics golden file of the Rust tests.
  mujoco_ref.py sample --n 100 [--seed 1] --out IN.json
      a `grasp-gpu trace` input of random configurations within joint ranges.
  mujoco_ref.py trace IN.json OUT.json
      the reference's answer to a `grasp-gpu trace` input, in the same OUT format (kinematics only).
  mujoco_ref.py compare OURS.json REF.json [--tol 1e-4]
      the largest position, rotation and Jacobian differences; exit 1 when any exceeds --tol.

The model is ../shared/reference/panda_nomesh.xml (never copied into the repository).
"""
import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
MODEL = os.path.join(HERE, "..", "..", "shared", "reference", "panda_nomesh.xml")
LINKS = ("hand", "left_finger", "right_finger")


def load():
    import mujoco

    model = mujoco.MjModel.from_xml_path(MODEL)
    assert model.nq == 9 and model.nv == 9, (model.nq, model.nv)
    return mujoco, model, mujoco.MjData(model)


def sample(model, rng, n):
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    return [list(map(float, rng.uniform(lo, hi))) for _ in range(n)]


def evaluate(mujoco, model, data, qpos):
    data.qpos[:] = qpos
    data.qvel[:] = 0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    links = {}
    for name in LINKS:
        b = model.body(name).id
        links[name] = {"pos": data.xpos[b].tolist(), "quat": data.xquat[b].tolist()}
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    mujoco.mj_jacBody(model, data, jacp, jacr, model.body("hand").id)
    return links, np.vstack([jacp, jacr]).tolist()


def cmd_goldens(a):
    mujoco, model, data = load()
    rng = np.random.default_rng(a.seed)
    cases = []
    for q in sample(model, rng, a.n):
        links, jac = evaluate(mujoco, model, data, q)
        cases.append({"qpos": q, "links": links, "hand_jacobian": jac})
    doc = {"source": "MuJoCo %s on panda_nomesh.xml (tools/mujoco_ref.py goldens --n %d --seed %d)"
           % (mujoco.__version__, a.n, a.seed), "cases": cases}
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)


def cmd_sample(a):
    _, model, _ = load()
    rng = np.random.default_rng(a.seed)
    with open(a.out, "w") as f:
        json.dump({"envs": [{"qpos": q} for q in sample(model, rng, a.n)]}, f)


def cmd_trace(a):
    mujoco, model, data = load()
    with open(a.input) as f:
        inp = json.load(f)
    envs = []
    for env in inp["envs"]:
        links, jac = evaluate(mujoco, model, data, env["qpos"])
        step = {"qpos": list(env["qpos"]), "qvel": [0.0] * 9, "links": links}
        envs.append({"hand_jacobian": jac, "steps": [step]})
    with open(a.output, "w") as f:
        json.dump({"envs": envs}, f)


def rot_angle(qa, qb):
    """Angle of the rotation between two unit quaternions (w, x, y, z), sign-independent."""
    wa, va = qa[0], np.array(qa[1:])
    wb, vb = qb[0], np.array(qb[1:])
    # vector part of conj(qa) * qb; asin of its norm is well conditioned for small angles
    v = wa * vb - wb * va - np.cross(va, vb)
    return 2.0 * math.asin(min(1.0, float(np.linalg.norm(v))))


def cmd_compare(a):
    with open(a.ours) as f:
        ours = json.load(f)["envs"]
    with open(a.ref) as f:
        ref = json.load(f)["envs"]
    if len(ours) != len(ref):
        sys.exit("env counts differ: %d vs %d" % (len(ours), len(ref)))
    dpos = drot = djac = 0.0
    for eo, er in zip(ours, ref):
        djac = max(djac, float(np.abs(np.array(eo["hand_jacobian"]) - np.array(er["hand_jacobian"])).max()))
        for so, sr in zip(eo["steps"], er["steps"]):
            for name in LINKS:
                lo, lr = so["links"][name], sr["links"][name]
                dpos = max(dpos, float(np.abs(np.array(lo["pos"]) - np.array(lr["pos"])).max()))
                drot = max(drot, rot_angle(lo["quat"], lr["quat"]))
    print("envs %d  max |dpos| %.3g m  max rotation %.3g rad  max |dJ| %.3g" % (len(ours), dpos, drot, djac))
    if max(dpos, drot, djac) > a.tol:
        sys.exit(1)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("goldens")
    g.add_argument("--n", type=int, default=64)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", default=os.path.join(HERE, "..", "tests", "data", "kinematics_golden.json"))
    s = sub.add_parser("sample")
    s.add_argument("--n", type=int, default=100)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--out", required=True)
    t = sub.add_parser("trace")
    t.add_argument("input")
    t.add_argument("output")
    c = sub.add_parser("compare")
    c.add_argument("ours")
    c.add_argument("ref")
    c.add_argument("--tol", type=float, default=1e-4)
    a = p.parse_args()
    {"goldens": cmd_goldens, "sample": cmd_sample, "trace": cmd_trace, "compare": cmd_compare}[a.cmd](a)


if __name__ == "__main__":
    main()
