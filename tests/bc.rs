//! Stage 2 as a user runs it: `train --stage bc` distils a (tiny) teacher into a (tiny) student,
//! writes its logs and checkpoints, resumes, and `eval --stage bc` evaluates the student; bad input
//! exits with code 2 and writes nothing.

mod common;

use common::{bin, rejected, stderr, tmp};
use std::path::{Path, PathBuf};
use std::process::Output;

/// A small teacher and student: 2 environments, 4 steps per iteration into a 6-step buffer, a
/// 4-channel CNN and narrow heads (the images stay the cameras' 64 x 64).
const SMALL: &str = "[ppo]\nnum_envs = 64\nsteps_per_env = 4\nactor_hidden = [16]\ncritic_hidden = [16]\n\n[bc]\nnum_envs = 2\nsteps_per_env = 4\nbuffer_steps = 6\nepochs = 2\nmini_batches = 2\nconv_channels = [4, 4]\nfusion = 16\naction_hidden = [16]\npose_hidden = [8]\nema_decay = 0.0\nlog_interval = 2\n";

/// Writes the small config into `logs`.toml and trains its teacher for one iteration.
fn teacher(logs: &Path) -> PathBuf {
    let cfg = logs.with_extension("toml");
    std::fs::write(&cfg, SMALL).unwrap();
    let o = bin().args(["train", "--stage", "rl", "--max-iterations", "1", "--config"]).arg(&cfg).arg("--logs").arg(logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    cfg
}

fn train_bc(cfg: &Path, logs: &Path, extra: &[&str]) -> Output {
    bin().args(["train", "--stage", "bc", "--config"]).arg(cfg).arg("--logs").arg(logs).args(extra).output().unwrap()
}

fn ckpts(dir: &Path) -> Vec<usize> {
    grasp_gpu::rl::checkpoint::list(dir, grasp_gpu::rl::checkpoint::STUDENT).into_iter().map(|(i, _)| i).collect()
}

/// The scalar tags of every TensorBoard event file in `dir`, with their steps.
fn scalars(dir: &Path) -> Vec<(String, i64)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with("events.out.tfevents") {
            out.extend(grasp_gpu::rl::tensorboard::read_scalars(&e.path()).unwrap().into_iter().map(|(tag, step, _)| (tag, step)));
        }
    }
    out
}

/// Stage 2 starts (and resumes) with every environment at its own phase of an episode: a reset
/// puts every arm at home and spreads only the counters, so the teacher first acts alone for one
/// episode length, after which each environment has been reset once, by its time limit, and its
/// counter counts the steps its arm has moved since.
#[test]
fn distillation_starts_with_the_environments_spread_over_their_episodes() {
    use grasp_gpu::layout::task::{Episode, N_OBS};
    use grasp_gpu::rl::{algorithms::Bc, env::VecEnv, networks::Mlp, runners::Distiller};
    let mut cfg = grasp_gpu::config::Config::default();
    cfg.bc.buffer_steps = 2;
    // the untrained teacher can push a box 5 mm, and a knock ends its episode early: this test
    // counts the time limits' resets only
    cfg.task.knock_m = 0.0;
    let n = 32;
    let mut env = grasp_gpu::task::stereo::StereoGrasp::new(&cfg, n).unwrap();
    let gpu = env.env.sim.gpu;
    let home = cfg.control.default_qpos.clone();
    let moved = |env: &grasp_gpu::task::stereo::StereoGrasp| -> Vec<f32> {
        let q = gpu.read::<f32>(&env.env.state.qpos).unwrap();
        q.chunks(home.len()).map(|q| q.iter().zip(&home).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)).collect()
    };
    let episodes = |env: &grasp_gpu::task::stereo::StereoGrasp| gpu.read::<Episode>(&env.env.episode).unwrap();
    env.reset(true).unwrap();
    let before = episodes(&env);
    assert!(moved(&env).iter().all(|&d| d == 0.0), "a reset puts every arm at home");
    let steps = env.episode_steps();
    let nn = burn::tensor::Device::flex();
    let teacher = Mlp::new(N_OBS, &[16], 6, &nn);
    let dir = tmp("bc", "spread");
    let mut d = Distiller::new(env, Bc::new(&cfg, &nn), teacher, dir, gpu.device.clone(), 1).unwrap();
    let mut lines = Vec::new();
    d.spread(&mut |l: &str| lines.push(l.to_string())).unwrap();
    assert!(lines.iter().any(|l| l.contains(&format!("the teacher acted alone for {steps} steps"))), "{lines:?}");
    let (after, moved) = (episodes(&d.env), moved(&d.env));
    for i in 0..n {
        assert_eq!(after[i].resets, before[i].resets + 2, "env {i}: the spread's reset, then one by its time limit");
        assert!(after[i].len == 0 || moved[i] > 1e-3, "env {i}: {} steps into its episode, its arm has left home", after[i].len);
    }
    let mut lens: Vec<u32> = after.iter().map(|e| e.len).collect();
    lens.sort();
    assert!(lens[n - 1] - lens[0] > steps as u32 / 2, "the counters cover most of an episode: {lens:?}");
}

#[test]
fn train_bc_distils_checkpoints_resumes_and_evaluates() {
    let logs = tmp("bc", "logs");
    let cfg = teacher(&logs);
    let o = train_bc(&cfg, &logs, &["--max-iterations", "3", "--save-interval", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let dir = logs.join("grasp_bc");
    assert!(stderr(&o).contains("grasp_rl/model_1.ckpt"), "the newest teacher of logs/grasp_rl: {}", stderr(&o));
    assert_eq!(out.lines().filter(|l| l.contains("/3 |")).count(), 3, "one summary line per iteration: {out}");
    // 8 samples after iteration 1 (4 steps x 2 envs); the 12-sample buffer is full from iteration 2 on
    assert!(out.contains("buffer 8 ") && out.contains("buffer 12 "), "{out}");
    assert_eq!(ckpts(&dir), vec![2, 3], "every 2 iterations and at the end");
    assert!(dir.join("config.toml").is_file());
    let tags = scalars(&dir);
    for tag in [
        "Loss/action",
        "Loss/pose",
        "Loss/action_new",
        "Loss/total",
        "Loss/learning_rate",
        "Buffer/size",
        "Perf/collection_time",
        "Perf/update_time",
        "Perf/total_fps",
        "Perf/resident_mib",
        "Train/student_action_fraction",
        "Train/near_box_fraction",
    ] {
        let steps: Vec<i64> = tags.iter().filter(|(t, _)| t == tag).map(|(_, s)| *s).collect();
        assert_eq!(steps, vec![1, 2, 3], "{tag}: the first iteration, every log_interval (2), the last");
    }

    // an existing run needs --resume; with it, the run goes on from the newest checkpoint
    let o = train_bc(&cfg, &logs, &["--max-iterations", "4"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = train_bc(&cfg, &logs, &["--max-iterations", "4", "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("checkpoint_3.ckpt (iteration 3), with its buffer (12 samples, saved at iteration 3)"), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().filter(|l| l.contains("/4 |")).count(), 1);
    assert_eq!(ckpts(&dir), vec![2, 3, 4]);

    // the student evaluates through its cameras
    let o = bin().args(["eval", "--stage", "bc", "-B", "2", "--logs"]).arg(&logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(doc["stage"], "bc");
    assert_eq!(doc["weights"], "trained", "a student of one set of weights");
    assert!(doc["checkpoint"].as_str().unwrap().ends_with("checkpoint_4.ckpt"));
    assert_eq!(doc["envs"].as_array().unwrap().len(), 2);
    for e in doc["envs"].as_array().unwrap() {
        let seen = e["box_seen_error"].as_f64().unwrap_or_else(|| panic!("the student's box error in {e}"));
        assert!(seen.is_finite() && seen > 0.0, "{seen}");
    }
    // a student of one set of weights has no trained weights besides them
    let o = bin().args(["eval", "--stage", "bc", "-B", "2", "--trained-weights", "--logs"]).arg(&logs).output().unwrap();
    rejected(&o, "--trained-weights without a moving average", "holds one set of weights");

    // --teacher: the teacher acts on the box the student sees, on the same boxes
    let teacher = logs.join("grasp_rl/model_1.ckpt");
    let o = bin().args(["eval", "--stage", "bc", "-B", "2", "--teacher"]).arg(&teacher).arg("--logs").arg(&logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("acts on the box the student sees"), "{}", stderr(&o));
    let ctl: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    assert!(ctl["teacher"].as_str().unwrap().ends_with("model_1.ckpt"), "{}", ctl["teacher"]);
    assert!(doc.get("teacher").is_none(), "no teacher in the student's own evaluation");
    for (c, e) in ctl["envs"].as_array().unwrap().iter().zip(doc["envs"].as_array().unwrap()) {
        assert_eq!(c["box_start"], e["box_start"]);
        assert_ne!(c["hand_reached"], e["hand_reached"], "another policy acted");
    }
    let o =
        bin().args(["eval", "--stage", "bc", "-B", "2", "--teacher", "/nonexistent/model_1.ckpt", "--logs"]).arg(&logs).output().unwrap();
    rejected(&o, "a missing teacher", "not found");
    let o = bin().args(["eval", "--stage", "rl", "-B", "2", "--teacher"]).arg(&teacher).arg("--logs").arg(&logs).output().unwrap();
    rejected(&o, "--teacher for a teacher", "--stage bc");
}

/// The box-pose errors eval.json gives for each environment, and which weights acted.
fn seen_errors(dir: &Path) -> (Vec<f64>, String) {
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    (
        doc["envs"].as_array().unwrap().iter().map(|e| e["box_seen_error"].as_f64().unwrap()).collect(),
        doc["weights"].as_str().unwrap().to_string(),
    )
}

#[test]
fn an_averaged_student_keeps_its_trained_weights_resumes_and_evaluates_either() {
    let logs = tmp("bc", "logs-ema");
    let cfg = teacher(&logs);
    std::fs::write(&cfg, std::fs::read_to_string(&cfg).unwrap().replace("ema_decay = 0.0\n", "ema_decay = 0.9\n")).unwrap();
    let o = train_bc(&cfg, &logs, &["--max-iterations", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = logs.join("grasp_bc");
    let ckpt = dir.join("checkpoint_2.ckpt");
    let b: grasp_gpu::rl::checkpoint::Blocks<serde_json::Value> = grasp_gpu::rl::checkpoint::read_blocks(&ckpt).unwrap();
    let trained = b.trained.expect("the trained weights beside their average");
    assert_ne!(trained, b.model, "the average differs from the trained weights");

    let o = train_bc(&cfg, &logs, &["--max-iterations", "3", "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("checkpoint_2.ckpt (iteration 2)"), "{}", stderr(&o));
    assert_eq!(ckpts(&dir), vec![2, 3]);

    // the average acts by default; --trained-weights evaluates the other set, on the same boxes
    let eval = |extra: &[&str]| {
        let o = bin().args(["eval", "--stage", "bc", "-B", "2", "--logs"]).arg(&logs).args(extra).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        seen_errors(&dir)
    };
    let (average, trained) = (eval(&[]), eval(&["--trained-weights"]));
    assert_eq!((average.1.as_str(), trained.1.as_str()), ("average", "trained"), "eval.json's weights");
    assert_ne!(average.0, trained.0, "two sets of weights see the box alike");
    assert_eq!(average, eval(&[]), "evaluation is deterministic");
    let o = bin().args(["eval", "--stage", "rl", "--trained-weights", "--logs"]).arg(&logs).output().unwrap();
    rejected(&o, "--trained-weights for a teacher", "--stage bc");
}

#[test]
fn train_bc_rejects_bad_input_with_exit_2_and_writes_nothing() {
    let logs = tmp("bc", "logs-bad");
    let check = |o: Output, what: &str, says: &str| {
        rejected(&o, what, says);
        assert!(!logs.join("grasp_bc").exists(), "{what}: no log folder written");
    };
    let cfg = logs.with_extension("toml");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::write(&cfg, SMALL).unwrap();
    check(train_bc(&cfg, &logs, &[]), "no teacher", "no teacher");
    check(train_bc(&cfg, &logs, &["--teacher", "/nonexistent/model_1.ckpt"]), "missing teacher file", "not found");
    teacher(&logs);
    // a teacher of another architecture: an rsl_rl actor [32, 32, 16], alone, where the config says [16]
    let alone = logs.join("alone");
    std::fs::create_dir_all(&alone).unwrap();
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rsl_rl/model_v2.pt"), alone.join("model_v2.pt")).unwrap();
    check(
        train_bc(&cfg, &logs, &["--teacher", alone.join("model_v2.pt").to_str().unwrap()]),
        "teacher of another architecture",
        "model_v2.pt",
    );
    let bad = |extra: &str| {
        let p = logs.with_extension("bad.toml");
        std::fs::write(&p, SMALL.replace("[bc]\n", &format!("[bc]\n{extra}\n")).replace("mini_batches = 2\n", "")).unwrap();
        p
    };
    check(train_bc(&bad("mini_batches = 0"), &logs, &[]), "0 mini-batches", "at least 1");
    check(train_bc(&bad("mini_batches = 20"), &logs, &[]), "a buffer smaller than a mini-batch", "fewer than bc.mini_batches");
    check(train_bc(&bad("pose_weight = -1.0"), &logs, &[]), "a negative pose weight", "bc.pose_weight must be finite and >= 0");
    check(train_bc(&cfg, &logs, &["--save-interval", "0"]), "--save-interval 0", "at least 1");
    // a buffer no machine holds (2 x 10^9 samples of 49 KB) is refused before it is allocated
    let huge = logs.with_extension("huge.toml");
    std::fs::write(&huge, SMALL.replace("buffer_steps = 6", "buffer_steps = 1000000000")).unwrap();
    check(train_bc(&huge, &logs, &[]), "a buffer larger than memory", "lower bc.buffer_steps or -B");
    check(bin().args(["eval", "--stage", "bc", "--logs"]).arg(&logs).output().unwrap(), "eval without a student", "no log folder");
}
