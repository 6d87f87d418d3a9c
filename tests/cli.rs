//! The command line as a user meets it: the example trace, bad inputs, a missing robot, no GPU.

mod common;

use common::{bin, stderr};
use std::path::PathBuf;
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grasp-gpu-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Our own diagnostic lines (drivers may print their own noise to stderr too).
fn our_errors(o: &Output) -> Vec<String> {
    stderr(o).lines().filter(|l| l.starts_with("error: ") && !l.contains("XDG_RUNTIME_DIR")).map(String::from).collect()
}

#[test]
fn trace_of_the_example_writes_every_required_field() {
    let out = tmp("example.json");
    let o = bin()
        .args(["trace", "--input", "examples/trace_input.json", "--output"])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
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
fn trace_drops_a_free_box_and_keeps_a_fixed_one() {
    let (input, out) = (tmp("box_in.json"), tmp("box_out.json"));
    let q = "[0, -0.785, 0, -2.356, 0, 1.571, 0.785, 0.04, 0.04]";
    let ctrl = vec![q; 100].join(", ");
    let env = |extra: &str| format!(r#"{{"qpos": {q}, "box_pos": [0.4, 0.0, 0.2], "box_quat": [1, 0, 0, 0], "ctrl": [{ctrl}]{extra}}}"#);
    let text = format!(
        r#"{{"envs": [{}, {}, {}]}}"#,
        env(""),
        env(r#", "box_free": true"#),
        env(r#", "box_free": true, "box_size": [0.1, 0.1, 0.1], "box_mass": 0.5"#)
    );
    std::fs::write(&input, text).unwrap();
    let o = bin().args(["trace", "--input"]).arg(&input).arg("--output").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let z = |e: usize, k: usize| doc["envs"][e]["steps"][k]["links"]["box"]["pos"][2].as_f64().unwrap();
    // 1 s: the fixed box hangs where it was put; the free ones fall and rest on the ground, on half
    // their own height.
    assert_eq!((z(0, 0), z(0, 100)), (0.2f32 as f64, 0.2f32 as f64));
    assert!(z(1, 50) < z(1, 0) && (z(1, 100) - 0.03).abs() < 1e-3, "free box: {} -> {}", z(1, 0), z(1, 100));
    assert!((z(2, 100) - 0.05).abs() < 1e-3, "larger free box ends at {}", z(2, 100));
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
    let o = bin()
        .args(["trace", "-i", "examples/trace_input.json", "-o"])
        .arg(tmp("x.json"))
        .arg("--config")
        .arg(&cfg)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let errs = our_errors(&o);
    assert_eq!(errs.len(), 1, "{}", stderr(&o));
    assert!(errs[0].contains("/nonexistent/panda.urdf"), "{}", errs[0]);
    assert!(!stderr(&o).contains("panicked"));
}

#[test]
fn no_adapter_exits_2_naming_the_software_driver() {
    // An ICD list that names no driver: the Vulkan loader then offers no adapter at all.
    let o = bin()
        .arg("info")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let errs = our_errors(&o);
    assert_eq!(errs.len(), 1, "{}", stderr(&o));
    assert!(errs[0].contains("no GPU adapter") && errs[0].contains("mesa-vulkan-drivers"), "{}", errs[0]);
    assert!(!stderr(&o).contains("panicked"));
}

/// A build without MPI that mpiexec starts as several processes (MPICH's PMI_SIZE, Open MPI's
/// OMPI_COMM_WORLD_SIZE) would train each alone into the same folder: it refuses.
#[cfg(not(feature = "mpi"))]
#[test]
fn a_build_without_mpi_started_as_several_ranks_or_a_bad_rank_timeout_refuses_to_train() {
    for var in ["PMI_SIZE", "OMPI_COMM_WORLD_SIZE"] {
        let logs = tmp(&format!("ranks-{var}"));
        let o = bin().args(["train", "--stage", "rl", "--logs"]).arg(&logs).env(var, "2").output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let errs = our_errors(&o);
        assert!(errs.len() == 1 && errs[0].contains("one of 2 processes") && errs[0].contains("--features mpi"), "{}", stderr(&o));
        assert!(!logs.exists(), "nothing written");
    }
    let logs = tmp("ranks-timeout");
    let o = bin().args(["train", "--stage", "rl", "--rank-timeout", "0", "--logs"]).arg(&logs).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(our_errors(&o).len() == 1 && our_errors(&o)[0].contains("--rank-timeout must be positive"), "{}", stderr(&o));
    assert!(!logs.exists(), "nothing written");
}

#[test]
fn info_names_the_adapter() {
    let o = bin().arg("info").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.lines().any(|l| l.starts_with("adapter: ") && l.len() > "adapter: ".len()), "{text}");
    assert!(text.contains("max storage buffer binding"), "{text}");
}

fn bench_json(what: &str, rate: &str, extra: &[&str]) -> serde_json::Value {
    let o = bin().args(["bench", what, "--envs", "64", "--steps", "2", "--warmup", "1", "--json"]).args(extra).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["envs", "steps", "seconds", rate, "adapter"] {
        assert!(!v[k].is_null(), "missing {k}: {v}");
    }
    assert_eq!((v["bench"].as_str(), v["envs"].as_u64(), v["steps"].as_u64()), (Some(what), Some(64), Some(2)));
    assert!(v[rate].as_f64().unwrap() > 0.0);
    v
}

#[test]
fn bench_json_has_the_contract_fields() {
    let v = bench_json("physics", "env_steps_per_s", &["--cpu-seconds", "0.01"]);
    for k in ["cpu_env_steps_per_s", "speedup"] {
        assert!(!v[k].is_null(), "missing {k}: {v}");
    }
    let v = bench_json("env", "env_steps_per_s", &["--repeat", "2"]);
    assert_eq!(v["repeat"].as_u64(), Some(2), "{v}");
    assert!(v["stages_ms"]["dynamics"].as_f64().unwrap() > 0.0, "{v}");
    let v = bench_json("render", "frames_per_s", &[]);
    assert_eq!(
        (v["frames"].as_u64(), v["width"].as_u64(), v["height"].as_u64(), v["cameras"].as_u64()),
        (Some(128), Some(64), Some(64), Some(2))
    );
    let v = bench_json("bc", "collect_steps_per_s", &["--batch", "8"]);
    assert!(v["update_ms"].as_f64().unwrap() > 0.0 && v["batch"].as_u64() == Some(8) && v["device"].as_str().is_some(), "{v}");
    assert!(v["forward_ms"].as_f64().unwrap() > 0.0, "{v}");
    let o = bin().args(["bench", "ppo", "--envs", "64", "--json"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // 64 x 24 steps in 4 mini-batches, 5 epochs
    assert!(
        v["update_ms"].as_f64().unwrap() > 0.0
            && v["batch"].as_u64() == Some(384)
            && v["updates"].as_u64() == Some(20)
            && v["device"].as_str().is_some(),
        "{v}"
    );
}

#[test]
fn bench_env_under_a_teacher_names_it_and_refuses_one_of_other_sizes() {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/rsl_rl");
    let pt = data.join("model_v5.pt");
    let v =
        bench_json("env", "env_steps_per_s", &["--policy", pt.to_str().unwrap(), "--config", data.join("config.toml").to_str().unwrap()]);
    assert_eq!(v["policy"].as_str(), Some(pt.to_str().unwrap()), "{v}");
    assert!(bench_json("env", "env_steps_per_s", &[])["policy"].is_null());
    // without that config the defaults' sizes apply, which the fixture's actor does not have
    let o = bin().args(["bench", "env", "--envs", "8", "--steps", "1", "--policy"]).arg(&pt).output().unwrap();
    common::rejected(&o, "a teacher of other sizes", "model_v5.pt");
}

#[test]
fn bench_all_prints_one_object_per_benchmark() {
    let o = bin()
        .args(["bench", "all", "--envs", "8", "--steps", "2", "--warmup", "1", "--batch", "8", "--cpu-seconds", "0.01", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let names: Vec<String> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["bench"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["physics", "env", "render", "ppo", "bc"]);
}

#[test]
fn render_writes_the_student_and_scene_views_as_pngs() {
    let dir = tmp("render");
    let o = bin().args(["render", "--envs", "2", "--out"]).arg(&dir).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    for (name, size) in [("env0_left", 256), ("env0_right", 256), ("env1_left", 256), ("env1_right", 256), ("scene", 640)] {
        let file = std::fs::File::open(dir.join(format!("{name}.png"))).unwrap_or_else(|e| panic!("{name}.png: {e}"));
        let mut reader = png::Decoder::new(std::io::BufReader::new(file)).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.color_type), (size, png::ColorType::Rgb), "{name}");
        // Not a flat image: ground, arm and box give many colours.
        let colours: std::collections::BTreeSet<&[u8]> = buf[..info.buffer_size()].chunks(3).collect();
        assert!(colours.len() > 10, "{name}: {} colours", colours.len());
    }
}

#[test]
fn a_degenerate_camera_is_a_config_error() {
    let cases = [
        ("look_at = [1.25, 0.3, 0.3]", "look_at must differ"),
        ("look_at = [1.25, 0.3, 0.0]", "parallel"),
        ("fovy_deg = 180.0", "fovy_deg"),
        ("width = 0", "width and height"),
        ("height = 100000", "width and height"),
    ];
    for (i, (line, msg)) in cases.iter().enumerate() {
        let cfg = tmp(&format!("camera{i}.toml"));
        let mut cam = String::from("pos = [1.25, 0.3, 0.3]\nlook_at = [0.0, 0.0, 0.0]\nfovy_deg = 60.0\nwidth = 64\nheight = 64\n");
        let key = line.split(" = ").next().unwrap();
        cam = cam.lines().filter(|l| !l.starts_with(key)).map(|l| format!("{l}\n")).collect::<String>() + line + "\n";
        std::fs::write(&cfg, format!("[[render.cameras]]\n{cam}")).unwrap();
        let o = bin().args(["render", "--envs", "1", "--out"]).arg(tmp(&format!("camera{i}"))).arg("--config").arg(&cfg).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{line}: {}", stderr(&o));
        let errors = our_errors(&o);
        assert!(errors.len() == 1 && errors[0].contains(msg) && errors[0].contains("render.cameras[0]"), "{line}: {errors:?}");
    }
}

/// A small training config for CLI runs: 64 environments, tiny networks, 4 steps per iteration.
fn small_train_config(name: &str, hidden: &str) -> PathBuf {
    let cfg = tmp(&format!("{name}.toml"));
    std::fs::write(&cfg, format!("[ppo]\nnum_envs = 64\nsteps_per_env = 4\nactor_hidden = {hidden}\ncritic_hidden = {hidden}\n")).unwrap();
    cfg
}

fn train(cfg: &PathBuf, logs: &PathBuf, extra: &[&str]) -> Output {
    bin().args(["train", "--stage", "rl", "--config"]).arg(cfg).arg("--logs").arg(logs).args(extra).output().unwrap()
}

#[test]
fn train_resume_continues_from_the_saved_iteration_and_learning_rate() {
    let (cfg, logs) = (small_train_config("resume", "[16]"), tmp("logs-resume"));
    let _ = std::fs::remove_dir_all(&logs);
    let o = train(&cfg, &logs, &["--max-iterations", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // the first iteration compiles the shaders, so it gives no ETA (on a first run it would be hours)
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("iteration 1 compiles the shaders"), "{out}");
    let lines: Vec<&str> = out.lines().filter(|l| l.contains(" | ")).collect();
    assert!(lines.len() == 2 && lines[0].ends_with(" ETA after the next iteration") && lines[1].ends_with(" ETA 00:00:00"), "{out}");
    let dir = logs.join("grasp_rl");
    assert!(dir.join("model_2.ckpt").exists() && dir.join("config.toml").exists());
    assert!(std::fs::read_dir(&dir).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().starts_with("events.out.tfevents.")));
    // the learning rate as saved, read back from the checkpoint's JSON header
    let bytes = std::fs::read(dir.join("model_2.ckpt")).unwrap();
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + len]).unwrap();
    let lr = header["learning_rate"].as_f64().unwrap();

    let o = train(&cfg, &logs, &["--max-iterations", "3", "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("model_2.ckpt (iteration 2") && err.contains(&format!("learning rate {lr:.2e}")), "{err}");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("1/3 |"), "continues at iteration 3: {out}");
    // Off a terminal: no bar, one plain line for the iteration with its progress.
    let lines: Vec<&str> = out.lines().filter(|l| l.contains(" | ")).collect();
    assert!(lines.len() == 1 && lines[0].starts_with("3/3 | ") && lines[0].ends_with(" ETA 00:00:00"), "{out}");
    assert!(dir.join("model_3.ckpt").exists());

    // without --config, the run goes on with the configuration saved in its folder (the build's
    // defaults would give the actor another architecture than the checkpoint's, and fail)
    let o = bin().args(["train", "--stage", "rl", "--max-iterations", "4", "--resume", "--logs"]).arg(&logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("the configuration of") && err.contains("model_3.ckpt (iteration 3"), "{err}");
    assert!(dir.join("model_4.ckpt").exists());
}

#[test]
fn train_rejects_bad_input_with_exit_2_and_overwrites_nothing() {
    let logs = tmp("logs-bad");
    let _ = std::fs::remove_dir_all(&logs);
    let unknown = tmp("unknown-key.toml");
    std::fs::write(&unknown, "[ppo]\nnum_env = 64\n").unwrap();
    let o = train(&unknown, &logs, &[]);
    assert_eq!(o.status.code(), Some(2), "unknown key: {}", stderr(&o));
    assert!(stderr(&o).contains("num_env"));
    let o = train(&small_train_config("zero", "[16]"), &logs, &["-B", "0"]);
    assert_eq!(o.status.code(), Some(2), "0 envs: {}", stderr(&o));
    let o = train(&PathBuf::from("/nonexistent/grasp.toml"), &logs, &[]);
    assert_eq!(o.status.code(), Some(2), "unreadable config: {}", stderr(&o));
    assert!(!logs.exists(), "nothing written for bad input");

    // a log folder holding another architecture's checkpoint
    let o = train(&small_train_config("arch-a", "[16]"), &logs, &["--max-iterations", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = logs.join("grasp_rl/model_1.ckpt");
    let before = std::fs::read(&ckpt).unwrap();
    let o = train(&small_train_config("arch-b", "[32, 32]"), &logs, &["--max-iterations", "2", "--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("actor [16]") && stderr(&o).contains("[32, 32]"), "{}", stderr(&o));
    let o = train(&small_train_config("arch-b2", "[32, 32]"), &logs, &["--max-iterations", "2"]);
    assert_eq!(o.status.code(), Some(2), "a folder with checkpoints needs --resume: {}", stderr(&o));
    assert_eq!(std::fs::read(&ckpt).unwrap(), before, "the checkpoint is untouched");
    assert!(!logs.join("grasp_rl/model_2.ckpt").exists());

    // --resume on a run already at its max_iterations: an error, and no new event file
    let files = || std::fs::read_dir(logs.join("grasp_rl")).unwrap().count();
    let before = files();
    let o = train(&small_train_config("arch-a2", "[16]"), &logs, &["--max-iterations", "1", "--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("already reached iteration 1") && stderr(&o).contains("--max-iterations above 1"), "{}", stderr(&o));
    assert_eq!(files(), before, "nothing written");
}

#[test]
fn ctrl_c_during_training_saves_a_checkpoint() {
    let (cfg, logs) = (small_train_config("sigint", "[16]"), tmp("logs-sigint"));
    let _ = std::fs::remove_dir_all(&logs);
    let mut child = bin()
        .args(["train", "--stage", "rl", "--max-iterations", "100000", "--config"])
        .arg(&cfg)
        .arg("--logs")
        .arg(&logs)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // wait for the first iteration's summary (after the note on shader compilation), then interrupt
    use std::io::BufRead;
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.by_ref().map(|l| l.unwrap()).find(|l| l.contains(" | ")).unwrap();
    assert!(first.contains("/100000"), "{first}");
    let status = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    assert!(child.wait().unwrap().success());
    assert!(rest.iter().any(|l| l.contains("interrupted")), "{rest:?}");
    let saved = std::fs::read_dir(logs.join("grasp_rl"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("model_"))
        .count();
    assert_eq!(saved, 1, "one checkpoint, at the interrupted iteration");
}

/// Every scalar but the wall-clock ones (Perf/) of a run's event files, with its bits.
fn scalars(dir: &std::path::Path) -> Vec<(String, i64, u32)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()) {
        if e.file_name().unwrap().to_string_lossy().starts_with("events.out.tfevents.") {
            let all = grasp_gpu::rl::tensorboard::read_scalars(&e).unwrap();
            out.extend(all.into_iter().filter(|(tag, ..)| !tag.starts_with("Perf/")).map(|(tag, step, v)| (tag, step, v.to_bits())));
        }
    }
    out
}

#[test]
fn train_with_one_seed_repeats_its_scalars_bit_for_bit() {
    let cfg = small_train_config("determinism", "[16]");
    let run = |name: &str, seed: &str| {
        let logs = tmp(name);
        let _ = std::fs::remove_dir_all(&logs);
        let o = train(&cfg, &logs, &["--max-iterations", "3", "--seed", seed]);
        assert!(o.status.success(), "{}", stderr(&o));
        scalars(&logs.join("grasp_rl"))
    };
    let (a, b, other) = (run("det-a", "7"), run("det-b", "7"), run("det-c", "8"));
    assert!(a.iter().any(|(tag, step, _)| tag == "Loss/value_function" && *step == 3), "{a:?}");
    // and, beside them, the process's resident memory (wall-clock and memory figures: not compared)
    let events = std::fs::read_dir(tmp("det-a").join("grasp_rl"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("tfevents"))
        .unwrap();
    let memory: Vec<f32> = grasp_gpu::rl::tensorboard::read_scalars(&events)
        .unwrap()
        .into_iter()
        .filter(|(t, ..)| t == "Perf/resident_mib")
        .map(|(.., v)| v)
        .collect();
    assert!(memory.len() == 3 && memory.iter().all(|&m| m > 1.0), "{memory:?}");
    assert_eq!(a, b, "the same seed, configuration and device");
    assert_ne!(a, other, "another seed, another run");
}

#[test]
fn more_environments_than_the_device_holds_is_bad_input() {
    // Refused before anything is allocated (they aborted or hung before) or written.
    let work = tmp("huge");
    std::fs::create_dir_all(&work).unwrap();
    for args in [
        &["soak", "--envs", "4000000000"][..],
        &["render", "--envs", "100000000"],
        &["bench", "env", "--envs", "100000000"],
        &["train", "--stage", "rl", "-B", "100000000"],
    ] {
        let o = bin().args(args).current_dir(&work).output().unwrap();
        common::rejected(&o, &format!("{args:?}"), "environments: ");
    }
    assert_eq!(std::fs::read_dir(&work).unwrap().count(), 0, "nothing written");
}
