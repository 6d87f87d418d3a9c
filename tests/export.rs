//! `grasp-gpu export`: the ONNX models give our outputs in tract (a pure-Rust runtime) and in ONNX
//! Runtime (from PyPI; .ci/run installs it), their metadata round-trips, docs/deploy.md's example
//! runs against an exported student, and bad input writes nothing.

mod common;

use burn::tensor::{Device, Distribution, Tensor};
use common::{bin, rejected};
use grasp_gpu::config::{BcConfig, CameraConfig, Config};
use grasp_gpu::ops::vals;
use grasp_gpu::rl::algorithms::{Bc, Ppo};
use grasp_gpu::rl::checkpoint;
use grasp_gpu::rl::networks::Student;
use grasp_gpu::rl::runners::distill;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// An empty folder of its own for `name`.
fn tmp(name: &str) -> PathBuf {
    let dir = common::tmp("export", name);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Whether python3 can import onnxruntime and numpy; where it cannot, says so (and fails under CI).
fn have_onnxruntime() -> bool {
    let ok = Command::new("python3").args(["-c", "import onnxruntime, numpy"]).output().is_ok_and(|o| o.status.success());
    if !ok {
        common::missing("ONNX Runtime", "pip install onnxruntime");
    }
    ok
}

/// What a runtime gives for a model: each output's name and values, in the model's order, and the
/// model's metadata as a JSON object.
type Run = (Vec<(String, Vec<f32>)>, serde_json::Value);

/// Runs `cmd MODEL SPEC OUT`: a runtime on the named inputs (f32 values and shapes, written beside
/// the model; SPEC lists them as JSON), which writes OUT as
/// {"outputs": {name: values}, "order": [names], "metadata": {key: value}}.
fn run(mut cmd: Command, what: &str, model: &Path, inputs: &[(&str, &[f32], Vec<usize>)]) -> Run {
    let dir = model.parent().unwrap();
    let mut spec = vec![];
    for (name, v, shape) in inputs {
        let f = dir.join(format!("{name}.f32"));
        std::fs::write(&f, bytes(v)).unwrap();
        spec.push(serde_json::json!({"name": name, "file": f, "shape": shape}));
    }
    let out = dir.join(format!("{what}.json"));
    let o = cmd.arg(model).arg(serde_json::Value::Array(spec).to_string()).arg(&out).output().unwrap();
    assert!(o.status.success(), "{what}: {}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let outs = r["order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            let n = n.as_str().unwrap().to_string();
            let v = r["outputs"][&n].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
            (n, v)
        })
        .collect();
    (outs, r["metadata"].clone())
}

/// The model in ONNX Runtime (Python).
fn onnxruntime(model: &Path, inputs: &[(&str, &[f32], Vec<usize>)]) -> Run {
    let script = r#"
import json, sys
import numpy as np, onnxruntime as ort
model, spec, out = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
s = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
feed = {i["name"]: np.fromfile(i["file"], dtype="<f4").reshape(i["shape"]) for i in spec}
names = [o.name for o in s.get_outputs()]
res = s.run(names, feed)
json.dump({"outputs": {n: r.astype("<f4").ravel().tolist() for n, r in zip(names, res)},
           "order": names, "metadata": s.get_modelmeta().custom_metadata_map}, open(out, "w"))
"#;
    let mut cmd = Command::new("python3");
    cmd.args(["-c", script]);
    run(cmd, "onnxruntime", model, inputs)
}

/// The model in tract, a pure-Rust runtime: tools/onnx_run, a crate of its own (its Cargo.toml says
/// why), built once per test process into the tests' target folder.
fn tract(model: &Path, inputs: &[(&str, &[f32], Vec<usize>)]) -> Run {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    let bin = BIN.get_or_init(|| {
        let target = Path::new(env!("CARGO_TARGET_TMPDIR")).join("onnx_run");
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/onnx_run/Cargo.toml");
        let o = Command::new(std::env::var("CARGO").unwrap_or("cargo".into()))
            .args(["build", "--release", "--locked", "--quiet", "--manifest-path"])
            .arg(&manifest)
            .env("CARGO_TARGET_DIR", &target)
            .output()
            .unwrap();
        assert!(o.status.success(), "building tools/onnx_run: {}", String::from_utf8_lossy(&o.stderr));
        target.join("release/onnx_run")
    });
    run(Command::new(bin), "tract", model, inputs)
}

/// |a - b| <= 1e-5 (1 + |b|) everywhere.
fn agree(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}");
    let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs() / (1.0 + y.abs())).fold(0f32, f32::max);
    assert!(worst <= 1e-5, "{what}: off by {worst}");
}

fn export(args: &[&str]) -> std::process::Output {
    bin().arg("export").args(args).output().unwrap()
}

/// A log folder logs/grasp_rl with an untrained teacher of `cfg` at iteration 1.
fn teacher_folder(logs: &Path, cfg: &Config) -> PathBuf {
    let dir = logs.join("grasp_rl");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
    let ppo = Ppo::new(&cfg.ppo, 14, 6, &Device::flex(), 7);
    checkpoint::save(&dir.join("model_1.ckpt"), &ppo, 1, 14, 6).unwrap();
    dir
}

#[test]
fn the_exported_teacher_gives_our_actions_in_tract_and_onnx_runtime() {
    let logs = tmp("teacher");
    let cfg = Config::default();
    let dir = teacher_folder(&logs, &cfg);
    let o = export(&["--stage", "rl", "--logs", logs.to_str().unwrap()]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let model = dir.join("policy.onnx");
    let dev = Device::flex();
    let actor = checkpoint::load_teacher(&dir.join("model_1.ckpt"), &cfg.ppo, 14, 6, &dev).unwrap().actor;
    // a batch of 5 (the batch is dynamic), observations on the scale the task gives
    let obs = Tensor::<2>::random([5, 14], Distribution::Uniform(-0.6, 0.6), &dev);
    let ours = vals(actor.forward(obs.clone()));
    let inputs = [("observations", &vals(obs)[..], vec![5, 14])];
    for (runtime, (outs, meta)) in runs(&model, &inputs, have_onnxruntime()) {
        assert_eq!(outs.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["action"], "{runtime}");
        agree(&format!("{runtime}: the teacher's action"), &outs[0].1, &ours);
        teacher_metadata(&meta, &cfg);
    }
}

/// The model in tract, and in ONNX Runtime where `ort`.
fn runs(model: &Path, inputs: &[(&str, &[f32], Vec<usize>)], ort: bool) -> Vec<(&'static str, Run)> {
    let mut r = vec![("tract", tract(model, inputs))];
    if ort {
        r.push(("ONNX Runtime", onnxruntime(model, inputs)));
    }
    r
}

/// The teacher's metadata round-trips: the configuration it came from, the control period, the
/// meaning of the numbers.
fn teacher_metadata(meta: &serde_json::Value, cfg: &Config) {
    assert_eq!(meta["grasp_gpu.stage"], "rl");
    assert_eq!(&Config::from_toml(meta["grasp_gpu.config"].as_str().unwrap()).unwrap(), cfg);
    assert_eq!(meta["grasp_gpu.control_period_s"].as_str().unwrap().parse::<f32>().unwrap(), cfg.sim.dt);
    assert!(meta["grasp_gpu.checkpoint"].as_str().unwrap().ends_with("model_1.ckpt"));
    assert!(meta["grasp_gpu.observations"].as_str().unwrap().contains("(batch, 14)"));
    assert!(meta["grasp_gpu.action"].as_str().unwrap().contains("action_scale = 0.05"));
}

/// A log folder logs/grasp_bc holding a student of `bc` after two updates (so that BatchNorm's
/// running statistics are its own), at iteration 2.
fn student_folder(logs: &Path, bc: &BcConfig) -> (PathBuf, Config) {
    let cfg = Config { bc: bc.clone(), ..Config::default() };
    let dir = logs.join("grasp_bc");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
    let dev = Device::flex().autodiff();
    let mut student = Bc::new(&cfg, &dev);
    let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
    for _ in 0..2 {
        let images = Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev);
        student.update(images, r([4, 7]), r([4, 7]), r([4, 6])).unwrap();
    }
    let path = dir.join("checkpoint_2.ckpt");
    checkpoint::write(&path, &distill::Header::new(bc, [6, 64, 64], 2), student.model.clone(), &student.opt, None).unwrap();
    (dir, cfg)
}

#[test]
fn the_exported_student_gives_our_action_and_box_estimate_in_tract_and_onnx_runtime() {
    let ort = have_onnxruntime();
    let small =
        BcConfig { conv_channels: vec![4, 8, 8], fusion: 32, action_hidden: vec![16], pose_hidden: vec![16], ..BcConfig::default() };
    // the default (keypoints, a pose head a view), the stereo pose head, the reference (no keypoints)
    let variants = [
        ("default", BcConfig::default()),
        ("stereo", BcConfig { stereo_pose: true, ..small.clone() }),
        ("reference", BcConfig { keypoints: false, ..small }),
    ];
    for (name, bc) in variants {
        let logs = tmp(&format!("student-{name}"));
        let (dir, cfg) = student_folder(&logs, &bc);
        let out = logs.join("student.onnx");
        let o = export(&["--stage", "bc", "--logs", logs.to_str().unwrap(), "--output", out.to_str().unwrap()]);
        assert!(o.status.success(), "{name}: {}", common::stderr(&o));
        let dev = Device::flex();
        let blocks = distill::read(&dir.join("checkpoint_2.ckpt"), &cfg.bc, [6, 64, 64]).unwrap();
        let student = checkpoint::load_record(&dir.join("checkpoint_2.ckpt"), Student::new(&cfg.bc, &dev), blocks.model).unwrap();
        let images = Tensor::<4>::random([8, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev);
        let hand = Tensor::<2>::random([8, 7], Distribution::Uniform(-0.5, 0.5), &dev);
        let ours = student.forward(images.clone(), hand.clone());
        let want = [vals(ours.action.clone()), vals(ours.box_estimate())];
        let inputs = [("images", &vals(images)[..], vec![8, 6, 64, 64]), ("hand", &vals(hand)[..], vec![8, 7])];
        for (runtime, (outs, meta)) in runs(&out, &inputs, ort) {
            assert_eq!(outs.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["action", "box_pose"], "{runtime}, {name}");
            for (k, what) in ["the action", "the box estimate"].iter().enumerate() {
                agree(&format!("{runtime}, {name}: {what}"), &outs[k].1, &want[k]);
            }
            student_metadata(&meta, &cfg, name);
        }
    }
}

fn student_metadata(meta: &serde_json::Value, cfg: &Config, name: &str) {
    assert_eq!(meta["grasp_gpu.stage"], "bc");
    assert_eq!(&Config::from_toml(meta["grasp_gpu.config"].as_str().unwrap()).unwrap(), cfg, "{name}");
    let cams: Vec<CameraConfig> = serde_json::from_str(meta["grasp_gpu.cameras"].as_str().unwrap()).unwrap();
    assert_eq!(cams, cfg.render.cameras, "{name}: the cameras' poses and field of view");
    assert!(meta["grasp_gpu.images"].as_str().unwrap().contains("in [0, 1]"));
}

#[test]
fn the_deploy_guides_example_runs_against_an_exported_student() {
    if !have_onnxruntime() {
        return;
    }
    let logs = tmp("deploy");
    student_folder(&logs, &BcConfig::default());
    let o = export(&["--stage", "bc", "--logs", logs.to_str().unwrap()]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let guide = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/deploy.md")).unwrap();
    let start = guide.find("```python\n").expect("docs/deploy.md has a Python example") + "```python\n".len();
    let example = &guide[start..start + guide[start..].find("```").unwrap()];
    let o = Command::new("python3").args(["-c", example]).arg(logs.join("grasp_bc/policy.onnx")).output().unwrap();
    assert!(o.status.success(), "the example: {}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("action"), "it prints the action: {}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn bad_input_gives_one_line_exit_code_2_and_writes_nothing() {
    let logs = tmp("bad");
    let l = logs.to_str().unwrap();
    rejected(&export(&["--stage", "rl", "--logs", l]), "no log folder", "no log folder");
    rejected(&export(&["--stage", "rl", "--checkpoint", "/nonexistent/model_1.ckpt"]), "no checkpoint", "not found");
    rejected(&export(&["--stage", "xx", "--logs", l]), "an unknown stage", "invalid value");
    // a teacher trained with other layers than its folder's config.toml says
    let cfg = Config::default();
    let dir = teacher_folder(&logs, &cfg);
    let mut other = cfg.clone();
    other.ppo.actor_hidden = vec![32, 32];
    std::fs::write(dir.join("config.toml"), other.to_toml()).unwrap();
    rejected(&export(&["--stage", "rl", "--logs", l]), "another architecture", "model_1.ckpt");
    // an output path in no folder; a student's checkpoint passed as the teacher's stage's
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
    rejected(&export(&["--stage", "rl", "--logs", l, "--output", "/nonexistent/policy.onnx"]), "an unwritable output", "/nonexistent");
    rejected(&export(&["--stage", "rl", "--logs", l, "--trained-weights"]), "trained weights of a teacher", "--trained-weights");
    let written: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert!(written.iter().all(|f| !f.contains("onnx")), "nothing written: {written:?}");
}
