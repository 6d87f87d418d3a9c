//! The command line as a user meets it: the example trace, bad inputs, a missing robot, no GPU.

use std::path::PathBuf;
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grasp-gpu"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grasp-gpu-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Our own diagnostic lines (drivers may print their own noise to stderr too).
fn our_errors(o: &Output) -> Vec<String> {
    stderr(o).lines().filter(|l| l.starts_with("error: ") && !l.contains("XDG_RUNTIME_DIR")).map(String::from).collect()
}

#[test]
fn trace_of_the_example_writes_every_required_field() {
    let out = tmp("example.json");
    let o = bin().args(["trace", "--input", "examples/trace_input.json", "--output"]).arg(&out).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let envs = doc["envs"].as_array().unwrap();
    assert_eq!(envs.len(), 3);
    for e in envs {
        let jac = e["hand_jacobian"].as_array().unwrap();
        assert_eq!(jac.len(), 6);
        assert!(jac.iter().all(|r| r.as_array().unwrap().len() == 9));
        let step = &e["steps"][0];
        assert_eq!(step["qpos"].as_array().unwrap().len(), 9);
        assert_eq!(step["qvel"].as_array().unwrap().len(), 9);
        for link in ["hand", "left_finger", "right_finger", "box"] {
            assert_eq!(step["links"][link]["pos"].as_array().unwrap().len(), 3, "{link}");
            assert_eq!(step["links"][link]["quat"].as_array().unwrap().len(), 4, "{link}");
        }
    }
    assert_eq!(envs[2]["steps"][0]["links"]["box"]["pos"], serde_json::json!([0.3f32, -0.1f32, 0.025f32]));
    // env 1 has 20 control steps: initial state + one entry each, moving towards its targets
    let steps: Vec<usize> = envs.iter().map(|e| e["steps"].as_array().unwrap().len()).collect();
    assert_eq!(steps, [1, 21, 1]);
    let q = |k: usize| envs[1]["steps"][k]["qpos"][0].as_f64().unwrap();
    assert!(q(0) == 0.0 && q(20) > 0.05 && q(20) < 0.3, "joint 1 moves towards 0.3: {} -> {}", q(0), q(20));
    // The hand of the default pose (MuJoCo: 0.30702, 0, 0.59027) hangs straight down, fingers open.
    let hand = &envs[0]["steps"][0]["links"]["hand"]["pos"];
    assert!((hand[0].as_f64().unwrap() - 0.30702).abs() < 1e-4 && (hand[2].as_f64().unwrap() - 0.59027).abs() < 1e-4, "{hand}");
}

#[test]
fn bad_trace_input_names_the_field_and_writes_nothing() {
    let (inp, out) = (tmp("bad.json"), tmp("bad-out.json"));
    std::fs::write(&inp, r#"{"envs": [{"qpos": [0, 0, 0]}]}"#).unwrap();
    let o = bin().args(["trace", "-i"]).arg(&inp).arg("-o").arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let errs = our_errors(&o);
    assert_eq!(errs.len(), 1, "{}", stderr(&o));
    assert!(errs[0].contains("envs[0].qpos") && errs[0].contains("expected 9"), "{}", errs[0]);
    assert!(!out.exists());
}

#[test]
fn missing_urdf_is_one_clear_line() {
    let cfg = tmp("missing-urdf.toml");
    std::fs::write(&cfg, "[robot]\nurdf = \"/nonexistent/panda.urdf\"\n").unwrap();
    let o = bin().args(["trace", "-i", "examples/trace_input.json", "-o"]).arg(tmp("x.json")).arg("--config").arg(&cfg).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let errs = our_errors(&o);
    assert_eq!(errs.len(), 1, "{}", stderr(&o));
    assert!(errs[0].contains("/nonexistent/panda.urdf"), "{}", errs[0]);
    assert!(!stderr(&o).contains("panicked"));
}

#[test]
fn no_adapter_exits_2_naming_the_software_driver() {
    // An ICD list that names no driver: the Vulkan loader then offers no adapter at all.
    let o = bin().arg("info").env("VK_ICD_FILENAMES", "/nonexistent/icd.json").env("VK_DRIVER_FILES", "/nonexistent/icd.json").output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let errs = our_errors(&o);
    assert_eq!(errs.len(), 1, "{}", stderr(&o));
    assert!(errs[0].contains("no GPU adapter") && errs[0].contains("mesa-vulkan-drivers"), "{}", errs[0]);
    assert!(!stderr(&o).contains("panicked"));
}

#[test]
fn info_names_the_adapter() {
    let o = bin().arg("info").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.lines().any(|l| l.starts_with("adapter: ") && l.len() > "adapter: ".len()), "{text}");
    assert!(text.contains("max storage buffer binding"), "{text}");
}

fn bench_json(what: &str, extra: &[&str]) -> serde_json::Value {
    let o = bin().args(["bench", what, "--envs", "64", "--steps", "2", "--warmup", "1", "--json"]).args(extra).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["envs", "steps", "seconds", "env_steps_per_s", "adapter"] {
        assert!(!v[k].is_null(), "missing {k}: {v}");
    }
    assert_eq!((v["envs"].as_u64(), v["steps"].as_u64()), (Some(64), Some(2)));
    assert!(v["env_steps_per_s"].as_f64().unwrap() > 0.0);
    v
}

#[test]
fn bench_json_has_the_contract_fields() {
    let v = bench_json("physics", &["--cpu-seconds", "0.01"]);
    for k in ["cpu_env_steps_per_s", "speedup"] {
        assert!(!v[k].is_null(), "missing {k}: {v}");
    }
    assert_eq!(bench_json("env", &[])["bench"], "env");
}
