#!/usr/bin/env python3
"""MuJoCo as the reference for grasp-gpu (pip install mujoco).

  mujoco_ref.py goldens [--n 64] [--seed 0]
      tests/data/kinematics_golden.json: random configurations within joint ranges -> poses of hand,
      left_finger, right_finger and the 6 x 9 hand Jacobian (linear rows first);
      tests/data/dynamics_golden.json: mass matrix and bias forces at random states, and PD
      trajectories (1 s) from the default pose towards random reachable targets.
  mujoco_ref.py sample --n 100 [--seed 1] [--steps K] --out IN.json
      a `grasp-gpu trace` input: random configurations within joint ranges, or with --steps K, PD
      trajectories of K control steps from the default pose towards random reachable targets (ones
      whose MuJoCo trajectory never touches a joint limit: MuJoCo's limits are soft, ours hard).
  mujoco_ref.py trace IN.json OUT.json
      the reference's answer to a `grasp-gpu trace` input, in the same OUT format.

The PD model is the reference model with the menagerie's finger tendon, equality and actuators
replaced by one PD position actuator per dof with configs/grasp.toml's gains, force limits and
control ranges = joint ranges, the implicitfast integrator at dt / substeps, contacts off.
  mujoco_ref.py compare OURS.json REF.json [--tol 1e-4]
      the largest position, rotation and Jacobian differences; exit 1 when any exceeds --tol.
  mujoco_ref.py box
      tests/data/box_golden.json: the task's box (configs/grasp.toml task.box_size, density 600 kg/m^3,
      friction 1, MuJoCo's default contact parameters) as a free body on the ground plane, 12 s at
      dt / substeps with implicitfast: dropped flat from 0.1 m, dropped tilted, and tossed. Every
      0.1 s: centre, quaternion, kinetic and potential energy.

The Panda is MuJoCo Menagerie's (Apache 2.0, never copied into this repository): clone
https://github.com/google-deepmind/mujoco_menagerie and pass --model
mujoco_menagerie/franka_emika_panda/panda.xml (or set GRASP_GPU_PANDA_XML). Its meshes are stripped
on loading (every body's inertia is explicit in the file), so only the XML is read.
"""
import argparse
import json
import math
import os
import re
import sys
import tomllib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
MODEL = os.environ.get("GRASP_GPU_PANDA_XML", "")  # set by --model
DATA = os.path.join(HERE, "..", "tests", "data")
LINKS = ("hand", "left_finger", "right_finger")


CONFIG = os.path.join(HERE, "..", "configs", "grasp.toml")
with open(CONFIG, "rb") as _f:
    DEFAULT_QPOS = tomllib.load(_f)["control"]["default_qpos"]


def panda_xml():
    """The Panda's MJCF without meshes: mesh assets and mesh geoms (visual and collision shells) dropped,
    the primitive fingertip pads kept; masses and inertias are the bodies' <inertial> elements."""
    if not MODEL or not os.path.isfile(MODEL):
        sys.exit("mujoco_ref.py: the Panda model %r not found: pass --model .../franka_emika_panda/panda.xml "
                 "(MuJoCo Menagerie) or set GRASP_GPU_PANDA_XML" % MODEL)
    xml = open(MODEL).read()
    xml = re.sub(r"<mesh\b[^>]*/>", "", xml)
    xml = re.sub(r"<geom\b[^>]*\bmesh=\"[^\"]*\"[^>]*/>", "", xml)
    return re.sub(r'<option integrator="implicitfast"\s*/>', '<option integrator="implicitfast"/>', xml)


def load():
    import mujoco

    model = mujoco.MjModel.from_xml_string(panda_xml(), {})
    assert model.nq == 9 and model.nv == 9, (model.nq, model.nv)
    return mujoco, model, mujoco.MjData(model)


def load_pd():
    """The reference model driven as SPEC drives it: one PD actuator per dof (gains from our config)."""
    import mujoco

    with open(CONFIG, "rb") as f:
        cfg = tomllib.load(f)
    sim, ctl = cfg["sim"], cfg["control"]
    xml = panda_xml()
    for tag in ("tendon", "equality", "actuator", "keyframe"):
        xml = re.sub(r"<%s>.*?</%s>" % (tag, tag), "", xml, flags=re.S)
    joints = ["joint%d" % i for i in range(1, 8)] + ["finger_joint1", "finger_joint2"]
    base = mujoco.MjModel.from_xml_string(xml, {})
    acts = "".join(
        '<general joint="%s" biastype="affine" gainprm="%r" biasprm="0 %r %r" forcerange="%r %r" ctrlrange="%r %r"/>'
        % (j, kp, -kp, -kv, -fl, fl, float(lo), float(hi))
        for j, kp, kv, fl, (lo, hi) in zip(joints, ctl["kp"], ctl["kv"], ctl["force_limit"], base.jnt_range))
    xml = xml.replace("</mujoco>", "<actuator>%s</actuator></mujoco>" % acts)
    h = sim["dt"] / sim["substeps"]
    xml = xml.replace('<option integrator="implicitfast"/>',
                      '<option integrator="implicitfast" timestep="%r" gravity="%r %r %r"><flag contact="disable"/></option>'
                      % ((h,) + tuple(sim["gravity"])))
    model = mujoco.MjModel.from_xml_string(xml, {})
    assert model.nu == 9 and model.opt.timestep == h
    return mujoco, model, mujoco.MjData(model), sim["substeps"]


def random_targets(model, rng, n):
    """Joint targets well inside the ranges (10% margin), so joint limits stay inactive."""
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    pad = 0.1 * (hi - lo)
    return [list(map(float, rng.uniform(lo + pad, hi - pad))) for _ in range(n)]


def rollout(mujoco, model, data, substeps, qpos, qvel, ctrl_rows, limits=None):
    """steps[0] = initial state, then one entry per control step (links as in `trace`). With a list as
    `limits`, appends the largest number of active constraints (joint limits) seen in any substep."""
    mujoco.mj_resetData(model, data)
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    steps = []
    active = 0

    def record():
        mujoco.mj_kinematics(model, data)
        links = {n: {"pos": data.xpos[model.body(n).id].tolist(), "quat": data.xquat[model.body(n).id].tolist()}
                 for n in LINKS}
        steps.append({"qpos": data.qpos.tolist(), "qvel": data.qvel.tolist(), "links": links})

    record()
    for row in ctrl_rows:
        data.ctrl[:] = row
        for _ in range(substeps):
            mujoco.mj_step(model, data)
            active = max(active, data.nefc)
        record()
    if limits is not None:
        limits.append(active)
    return steps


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
    doc = {"source": "MuJoCo %s on Menagerie's panda.xml without meshes (tools/mujoco_ref.py goldens --n %d --seed %d)"
           % (mujoco.__version__, a.n, a.seed), "cases": cases}
    with open(os.path.join(DATA, "kinematics_golden.json"), "w") as f:
        json.dump(doc, f, indent=1)

    mujoco, model, data, substeps = load_pd()
    mass = []
    for q in sample(model, rng, 32):
        data.qpos[:] = q
        data.qvel[:] = rng.uniform(-1.0, 1.0, model.nv)
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        mass.append({"qpos": q, "qvel": data.qvel.tolist(), "qM": full.tolist(), "qfrc_bias": data.qfrc_bias.tolist()})
    trajs = []
    while len(trajs) < 20:
        # Only trajectories that never touch a joint limit: limits are soft in MuJoCo, hard in ours.
        target = random_targets(model, rng, 1)[0]
        limits = []
        steps = rollout(mujoco, model, data, substeps, DEFAULT_QPOS, [0.0] * 9, [target] * 100, limits)
        if limits[0] > 0:
            continue
        trajs.append({"qpos0": DEFAULT_QPOS, "ctrl": target, "qpos": [s["qpos"] for s in steps],
                      "hand_pos": [s["links"]["hand"]["pos"] for s in steps]})
    doc = {"source": "MuJoCo %s on Menagerie's panda.xml without meshes with per-dof PD actuators (tools/mujoco_ref.py goldens --seed %d)"
           % (mujoco.__version__, a.seed), "mass": mass, "trajectories": trajs}
    with open(os.path.join(DATA, "dynamics_golden.json"), "w") as f:
        json.dump(doc, f)


def cmd_sample(a):
    _, model, _ = load()
    rng = np.random.default_rng(a.seed)
    if a.steps:
        mujoco, pd, data, substeps = load_pd()
        envs = []
        while len(envs) < a.n:  # limit-free trajectories only (see goldens)
            target = random_targets(pd, rng, 1)[0]
            limits = []
            rollout(mujoco, pd, data, substeps, DEFAULT_QPOS, [0.0] * 9, [target] * a.steps, limits)
            if limits[0] == 0:
                envs.append({"qpos": DEFAULT_QPOS, "ctrl": [target] * a.steps})
    else:
        envs = [{"qpos": q} for q in sample(model, rng, a.n)]
    with open(a.out, "w") as f:
        json.dump({"envs": envs}, f)


def cmd_trace(a):
    mujoco, model, data = load()
    _, pd, pd_data, substeps = load_pd()
    with open(a.input) as f:
        inp = json.load(f)
    envs = []
    for env in inp["envs"]:
        _, jac = evaluate(mujoco, model, data, env["qpos"])
        steps = rollout(mujoco, pd, pd_data, substeps, env["qpos"], env.get("qvel", [0.0] * 9), env.get("ctrl", []))
        envs.append({"hand_jacobian": jac, "steps": steps})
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
    dpos = drot = djac = dq = 0.0
    for eo, er in zip(ours, ref):
        djac = max(djac, float(np.abs(np.array(eo["hand_jacobian"]) - np.array(er["hand_jacobian"])).max()))
        if len(eo["steps"]) != len(er["steps"]):
            sys.exit("step counts differ: %d vs %d" % (len(eo["steps"]), len(er["steps"])))
        for so, sr in zip(eo["steps"], er["steps"]):
            dq = max(dq, float(np.abs(np.array(so["qpos"]) - np.array(sr["qpos"])).max()))
            for name in LINKS:
                lo, lr = so["links"][name], sr["links"][name]
                dpos = max(dpos, float(np.abs(np.array(lo["pos"]) - np.array(lr["pos"])).max()))
                drot = max(drot, rot_angle(lo["quat"], lr["quat"]))
    print("envs %d  steps %d  max |dqpos| %.3g  max |dpos| %.3g m  max rotation %.3g rad  max |dJ| %.3g"
          % (len(ours), len(ours[0]["steps"]), dq, dpos, drot, djac))
    if max(dpos, drot, djac) > a.tol or dq > a.qtol:
        sys.exit(1)


BOX_CASES = {
    # name: (centre, quaternion (w, x, y, z), linear velocity, angular velocity), world frame
    "drop_flat": ([0.4, 0.0, 0.13], [0.0, 1.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3),
    "drop_tilted": ([0.4, 0.0, 0.15], [0.9396926, 0.2418448, 0.2418448, 0.0], [0.0] * 3, [0.0] * 3),
    "toss": ([0.4, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0], [0.5, 0.2, 1.0], [3.0, -2.0, 5.0]),
}


def cmd_box(a):
    import mujoco

    with open(CONFIG, "rb") as f:
        cfg = tomllib.load(f)
    size = cfg["task"]["box_size"]
    mass = 600.0 * size[0] * size[1] * size[2]
    dt = cfg["sim"]["dt"] / cfg["sim"]["substeps"]
    xml = f"""<mujoco>
  <option timestep="{dt}" gravity="0 0 -9.81" integrator="implicitfast"><flag energy="enable"/></option>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 1" friction="1 0.005 0.0001"/>
    <body name="box"><freejoint/>
      <geom type="box" size="{size[0] / 2} {size[1] / 2} {size[2] / 2}" mass="{mass}" friction="1 0.005 0.0001"/>
    </body>
  </worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    cases = {}
    every = round(0.1 / dt)
    for name, (pos, quat, vel, omega) in BOX_CASES.items():
        mujoco.mj_resetData(model, data)
        data.qpos[:] = pos + quat
        # free joint velocity: linear (world), angular (body frame)
        q = np.array(quat) / np.linalg.norm(quat)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, q)
        data.qvel[:] = vel + (rot.reshape(3, 3).T @ np.array(omega)).tolist()
        samples = []
        for k in range(round(12.0 / dt) + 1):
            if k % every == 0:
                mujoco.mj_forward(model, data)
                r = lambda v: [round(float(x), 8) for x in v]
                samples.append({"t": round(k * dt, 6), "pos": r(data.qpos[:3]), "quat": r(data.qpos[3:7]),
                                "kinetic": r(data.energy[1:2])[0], "potential": r(data.energy[0:1])[0]})
            mujoco.mj_step(model, data)
        cases[name] = {"pos": pos, "quat": quat, "vel": vel, "omega": omega, "samples": samples}
        last = samples[-1]
        print("%s: final centre %s, penetration of the lowest corner %.2e m" % (name, np.round(last["pos"], 6), lowest(last, size)))
    doc = {"source": "MuJoCo %s, a free box on a plane (tools/mujoco_ref.py box)" % mujoco.__version__,
           "box_size": size, "mass": mass, "friction": 1.0, "timestep": dt, "gravity": [0.0, 0.0, -9.81], "cases": cases}
    with open(os.path.join(DATA, "box_golden.json"), "w") as f:
        json.dump(doc, f)


def lowest(sample, size):
    """Depth of the box's lowest corner below z = 0 (positive: into the ground)."""
    import mujoco

    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.array(sample["quat"]))
    half = np.array(size) / 2
    corners = [np.array(sample["pos"]) + rot.reshape(3, 3) @ (half * np.array([sx, sy, sz]))
               for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    return -min(c[2] for c in corners)


def main():
    global MODEL
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=MODEL, help="MuJoCo Menagerie's franka_emika_panda/panda.xml")
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("goldens")
    g.add_argument("--n", type=int, default=64)
    g.add_argument("--seed", type=int, default=0)

    s = sub.add_parser("sample")
    s.add_argument("--n", type=int, default=100)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--steps", type=int, default=0)
    s.add_argument("--out", required=True)
    t = sub.add_parser("trace")
    t.add_argument("input")
    t.add_argument("output")
    c = sub.add_parser("compare")
    c.add_argument("ours")
    c.add_argument("ref")
    c.add_argument("--tol", type=float, default=1e-4, help="link position (m), rotation (rad), Jacobian")
    c.add_argument("--qtol", type=float, default=1e-3, help="qpos (rad, m)")
    sub.add_parser("box")
    a = p.parse_args()
    MODEL = a.model
    {"goldens": cmd_goldens, "sample": cmd_sample, "trace": cmd_trace, "compare": cmd_compare, "box": cmd_box}[a.cmd](a)


if __name__ == "__main__":
    main()
