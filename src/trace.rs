//! The trace (`grasp-gpu trace`): configurations run through the engine, and what a comparison with
//! another simulator needs of them. The format is a public contract:
//!
//! ```text
//!     IN  = {"envs": [{"qpos": [9], "qvel": [9]?, "box_pos": [3]?, "box_quat": [4]?, "box_free": bool?,
//!                      "box_size": [3]?, "box_mass": kg?, "ctrl": [[9], ...]?}, ...]}
//!     OUT = {"envs": [{"hand_jacobian": [[9] x 6, linear rows first],
//!                      "steps": [{"qpos": [9], "qvel": [9],
//!                                 "links": {"hand"|"left_finger"|"right_finger"|"box": {"pos": [3], "quat": [4]}}}]}]}
//! ```
//!
//! `steps[0]` is the initial state, then one entry per control step. Extra keys are allowed in and out.
//! The box is fixed unless `box_free` (then a free body); the arm touches it and the ground unless the
//! config's `sim.contacts` is false;
//! `box_size` (full extents, m) defaults to the config's, `box_mass` to its density times the volume.

use crate::config::TaskConfig;
use crate::layout::model::FreeBox;
use crate::sim::Sim;
use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

/// The box's pose when the input gives none: the centre of the reset distribution, lying face down.
const BOX_POS: [f32; 3] = [0.4, 0.0, 0.025];
const BOX_QUAT: [f32; 4] = [0.0, 1.0, 0.0, 0.0];

#[derive(Debug, Clone, PartialEq)]
pub struct EnvIn {
    pub qpos: Vec<f32>,
    pub qvel: Vec<f32>,
    pub box_pos: [f32; 3],
    pub box_quat: [f32; 4],
    pub box_free: bool,
    pub box_size: Option<[f32; 3]>,
    pub box_mass: Option<f32>,
    pub ctrl: Vec<Vec<f32>>,
}

/// Runs every environment at once on the GPU: the initial state, then one control step per `ctrl` row.
/// An environment whose `ctrl` ends early holds its last targets while the others go on; its
/// `steps` stop at its own length.
pub fn trace(sim: &Sim, task: &TaskConfig, envs: &[EnvIn]) -> Result<Value> {
    let m = &sim.model;
    let (nb, nq, nv) = (m.n_body(), m.nq, m.nv);
    let cat = |f: &dyn Fn(&EnvIn) -> &[f32]| envs.iter().flat_map(|e| f(e).iter().copied()).collect::<Vec<f32>>();
    let state = sim.state(envs.len())?;
    state.set_qpos(sim.gpu, &cat(&|e| &e.qpos));
    state.set_qvel(sim.gpu, &cat(&|e| &e.qvel));
    let pose: Vec<f32> = envs.iter().flat_map(|e| e.box_pos.into_iter().chain(e.box_quat)).collect();
    sim.gpu.write(&state.box_pose, &pose);
    let boxes: Vec<FreeBox> = envs
        .iter()
        .map(|e| {
            let size = e.box_size.unwrap_or(task.box_size);
            let mass = e.box_mass.unwrap_or(task.box_density * size.iter().product::<f32>());
            FreeBox::solid(size, mass, task.box_friction, e.box_free)
        })
        .collect();
    sim.gpu.write(&state.boxes, &boxes);
    sim.forward(&state);
    let read = || -> Result<(crate::sim::Frame, Vec<f32>)> { Ok((state.read(sim.gpu)?, sim.gpu.read(&state.box_pose)?)) };
    let mut frames = vec![read()?];
    let n_steps = envs.iter().map(|e| e.ctrl.len()).max().unwrap_or(0);
    for k in 0..n_steps {
        state.set_ctrl(sim.gpu, &cat(&|e| e.ctrl.get(k).or(e.ctrl.last()).map_or(&e.qpos[..], |c| &c[..])));
        sim.step(&state);
        frames.push(read()?);
    }

    let out: Vec<Value> = envs
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let link = |f: &crate::sim::Frame, b: usize| {
                let o = i * nb + b;
                json!({"pos": &f.xpos[o * 3..o * 3 + 3], "quat": &f.xquat[o * 4..o * 4 + 4]})
            };
            let steps: Vec<Value> = frames[..=e.ctrl.len()]
                .iter()
                .map(|(f, box_pose)| {
                    json!({
                        "qpos": &f.qpos[i * nq..(i + 1) * nq],
                        "qvel": &f.qvel[i * nv..(i + 1) * nv],
                        "links": {
                            "hand": link(f, m.hand),
                            "left_finger": link(f, m.left_finger),
                            "right_finger": link(f, m.right_finger),
                            "box": {"pos": &box_pose[i * 7..i * 7 + 3], "quat": &box_pose[i * 7 + 3..i * 7 + 7]},
                        },
                    })
                })
                .collect();
            let jac = &frames[0].0.hand_jacobian[i * 6 * nv..(i + 1) * 6 * nv];
            json!({ "hand_jacobian": jac.chunks(nv).collect::<Vec<_>>(), "steps": steps })
        })
        .collect();
    Ok(json!({ "envs": out }))
}

/// Parses and checks IN; every error names the field (e.g. `envs[3].qpos`).
pub fn parse(text: &str, nq: usize, nv: usize) -> Result<Vec<EnvIn>> {
    let doc: Value = serde_json::from_str(text).context("not valid JSON")?;
    let envs = doc.get("envs").context("missing field `envs`")?.as_array().context("`envs` must be an array")?;
    if envs.is_empty() {
        bail!("`envs` is empty");
    }
    envs.iter()
        .enumerate()
        .map(|(i, e)| {
            let field = |name: &str| e.get(name).filter(|v| !v.is_null());
            let name = |f: &str| format!("envs[{i}].{f}");
            let qpos = numbers(field("qpos").with_context(|| format!("missing field `{}`", name("qpos")))?, nq, &name("qpos"))?;
            let qvel = match field("qvel") {
                Some(v) => numbers(v, nv, &name("qvel"))?,
                None => vec![0.0; nv],
            };
            let box_pos = match field("box_pos") {
                Some(v) => numbers(v, 3, &name("box_pos"))?.try_into().unwrap(),
                None => BOX_POS,
            };
            let box_quat: [f32; 4] = match field("box_quat") {
                Some(v) => numbers(v, 4, &name("box_quat"))?.try_into().unwrap(),
                None => BOX_QUAT,
            };
            let q = crate::model::pose::quat(box_quat);
            if !(q.length() > 1e-6) {
                bail!("`{}` is not a rotation (zero length)", name("box_quat"));
            }
            let ctrl = match field("ctrl") {
                Some(v) => v
                    .as_array()
                    .with_context(|| format!("`{}` must be an array of arrays", name("ctrl")))?
                    .iter()
                    .enumerate()
                    .map(|(k, c)| numbers(c, nq, &format!("{}[{k}]", name("ctrl"))))
                    .collect::<Result<_>>()?,
                None => Vec::new(),
            };
            let box_free = match field("box_free") {
                Some(v) => v.as_bool().with_context(|| format!("`{}` must be true or false", name("box_free")))?,
                None => false,
            };
            let box_size = match field("box_size") {
                Some(v) => {
                    let s: [f32; 3] = numbers(v, 3, &name("box_size"))?.try_into().unwrap();
                    if !s.iter().all(|&x| x > 0.0) {
                        bail!("`{}` must be three positive extents (m)", name("box_size"));
                    }
                    Some(s)
                }
                None => None,
            };
            let box_mass = match field("box_mass") {
                Some(v) => {
                    let m = v.as_f64().with_context(|| format!("`{}` is not a number", name("box_mass")))? as f32;
                    if !(m > 0.0 && m.is_finite()) {
                        bail!("`{}` must be a positive mass (kg)", name("box_mass"));
                    }
                    Some(m)
                }
                None => None,
            };
            Ok(EnvIn { qpos, qvel, box_pos, box_quat: crate::model::pose::wxyz(q.normalize()), box_free, box_size, box_mass, ctrl })
        })
        .collect()
}

fn numbers(v: &Value, len: usize, name: &str) -> Result<Vec<f32>> {
    let a = v.as_array().with_context(|| format!("`{name}` must be an array of {len} numbers"))?;
    if a.len() != len {
        bail!("`{name}` has {} numbers, expected {len}", a.len());
    }
    a.iter()
        .enumerate()
        .map(|(k, x)| {
            let f = x.as_f64().with_context(|| format!("`{name}[{k}]` is not a number"))? as f32;
            if !f.is_finite() {
                bail!("`{name}[{k}]` is not finite in f32");
            }
            Ok(f)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        format!("{:#}", parse(text, 9, 9).unwrap_err())
    }

    #[test]
    fn defaults_fill_optional_fields() {
        let e = &parse(r#"{"envs": [{"qpos": [0,0,0,-2,0,2,0,0.04,0.04], "extra": 1}]}"#, 9, 9).unwrap()[0];
        assert_eq!(e.qvel, vec![0.0; 9]);
        assert_eq!(e.box_pos, BOX_POS);
        assert_eq!(e.box_quat, BOX_QUAT);
        assert_eq!((e.box_free, e.box_size, e.box_mass), (false, None, None));
        assert!(e.ctrl.is_empty());
    }

    #[test]
    fn errors_name_the_field() {
        assert!(err("{").contains("not valid JSON"));
        assert!(err(r#"{"env": []}"#).contains("`envs`"));
        assert!(err(r#"{"envs": [{"qpos": [1,2]}]}"#).contains("`envs[0].qpos` has 2 numbers, expected 9"));
        let q = "[0,0,0,0,0,0,0,0,0]";
        assert!(
            err(&format!(r#"{{"envs": [{{"qpos": {q}}}, {{"qpos": {q}, "box_pos": [1, "a", 2]}}]}}"#))
                .contains("`envs[1].box_pos[1]` is not a number")
        );
        assert!(err(&format!(r#"{{"envs": [{{"qpos": {q}, "ctrl": [{q}, [1]]}}]}}"#)).contains("`envs[0].ctrl[1]` has 1 numbers"));
        assert!(
            err(&format!(r#"{{"envs": [{{"qpos": {q}, "qvel": [1e39,0,0,0,0,0,0,0,0]}}]}}"#)).contains("`envs[0].qvel[0]` is not finite")
        );
        assert!(err(&format!(r#"{{"envs": [{{"qpos": {q}, "box_free": 1}}]}}"#)).contains("`envs[0].box_free` must be true or false"));
        assert!(
            err(&format!(r#"{{"envs": [{{"qpos": {q}, "box_size": [0.1, 0, 0.1]}}]}}"#))
                .contains("`envs[0].box_size` must be three positive")
        );
        assert!(err(&format!(r#"{{"envs": [{{"qpos": {q}, "box_mass": -1}}]}}"#)).contains("`envs[0].box_mass` must be a positive mass"));
    }
}
