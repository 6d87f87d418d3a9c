//! Evaluation: the scripted grasp-and-lift from a reached pose, `grasp-gpu eval` as a user runs it
//! (eval.json, the summary, determinism, bad input), its videos read back by an independent decoder,
//! and rsl_rl checkpoints of both layouts.

mod common;

use common::{Rng, bin, down, rejected, stderr, tmp, trained, walk};
use grasp_gpu::config::Config;
use grasp_gpu::rl::import::load_rsl_rl;
use grasp_gpu::rl::networks::ActorCritic;
use grasp_gpu::sim::Sim;
use grasp_gpu::task::script::{Script, snapshot};
use grasp_gpu::twin::tree::Tree;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rsl_rl")
}

fn eval(logs: &Path, extra: &[&str]) -> Output {
    bin().args(["eval", "--stage", "rl", "--logs"]).arg(logs).args(extra).output().unwrap()
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn the_scripted_pick_lifts_boxes_from_the_pose_the_reward_trains_for() {
    // What the reward trains the policy to leave behind: the open gripper straddling the box, the
    // fingers' midpoint task.tip_offset above its centre, closing across its short side. The default
    // puts the pads' centres at the height of the box's centre (the reference's 0.06 pinches the box
    // 1.5 cm above it; docs/recipe.md has what that costs). From there the script alone must close,
    // lift, carry and bring the hand home.
    let mut cfg = Config::default();
    cfg.task.box_free = true;
    let sim = Sim::new(&cfg).unwrap();
    let (gpu, m) = (sim.gpu, &sim.model);
    let pads = cfg.task.tip_offset - m.fingertip(m.left_finger)[2];
    assert!(pads.abs() < 2e-3, "the default's pads sit {pads} m above the box's centre");
    let n = 64;
    let mut rng = Rng(5);
    let boxes: Vec<[f32; 7]> = (0..n)
        .map(|_| {
            let (x, y, yaw) = (rng.uniform(0.3, 0.6), rng.uniform(-0.25, 0.25), rng.uniform(-0.7, 0.7));
            let q = down(yaw);
            [x, y, sim.free_box.half[2], q[0], q[1], q[2], q[3]]
        })
        .collect();
    // The hand points down: the fingers' origins sit their joint's offset below it.
    let hand_z = sim.free_box.half[2] + cfg.task.tip_offset + m.bodies[m.left_finger].pos[2];
    let hand: Vec<f32> = boxes.iter().flat_map(|b| [b[0], b[1], hand_z, b[3], b[4], b[5], b[6]]).collect();
    let s = sim.state(n).unwrap();
    s.set_qpos(gpu, &cfg.control.default_qpos.repeat(n));
    gpu.write(&s.ik_goal, &hand);
    for _ in 0..3 {
        sim.reach(&s, false);
        s.set_qpos(gpu, &gpu.read::<f32>(&s.ik_solution).unwrap());
    }
    let q: Vec<f32> = gpu.read(&s.ik_solution).unwrap();
    s.set_ctrl(gpu, &q);
    gpu.write(&s.box_pose, &boxes.concat());
    let task = grasp_gpu::task::grasp::GraspEnv::new(&cfg, 1).unwrap().opt;
    let reached: Vec<[f32; 7]> = snapshot(&sim, &s, &task).unwrap().iter().map(|x| x.hand).collect();
    let off =
        reached.iter().zip(hand.chunks(7)).map(|(r, h)| (0..3).map(|k| (r[k] - h[k]).powi(2)).sum::<f32>().sqrt()).fold(0f32, f32::max);
    assert!(off < 5e-3, "the IK put a hand {off} m from its grasp pose");
    let script = Script::new(&cfg.eval);
    let mut lifted = Vec::new();
    for k in 0..cfg.eval.script_steps {
        script.step(&sim, &s, &reached, k);
        if k + 1 == cfg.eval.script_steps / 2 {
            let end = snapshot(&sim, &s, &task).unwrap();
            lifted = (0..n).map(|i| script.lifted(boxes[i][2], &end[i])).collect();
            let heights: Vec<f32> = end.iter().map(|e| e.box_pose[2]).collect();
            println!("box heights at the end of the lift: {heights:.3?}");
        }
    }
    let ok = lifted.iter().filter(|&&l| l).count();
    // Home with the gripper open: every box is let go and falls back to the ground.
    let end = snapshot(&sim, &s, &task).unwrap();
    let dropped = end.iter().filter(|e| e.box_pose[2] < 0.05).count();
    println!("{ok} of {n} lifted at the end of the lift phase; {dropped} back on the ground after the home phase");
    assert!(ok * 100 >= 95 * n, "only {ok} of {n} lifted");
    assert!(dropped * 100 >= 95 * n, "only {dropped} of {n} let go at home");
}

#[test]
fn eval_reports_every_environment_and_repeats_itself_for_one_seed() {
    let logs = tmp("eval", "logs-eval");
    let dir = trained(&logs);
    let model = common::model();
    let o = eval(&logs, &["-B", "3", "--seed", "4"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let doc = read_json(&dir.join("eval.json"));
    let envs = doc["envs"].as_array().unwrap();
    assert_eq!((doc["stage"].as_str(), doc["num_envs"].as_u64(), doc["seed"].as_u64(), envs.len()), (Some("rl"), Some(3), Some(4), 3));
    assert!(doc["checkpoint"].as_str().unwrap().ends_with("model_1.ckpt"));
    assert_eq!((doc["policy_steps"].as_u64(), doc["script_steps"].as_u64()), (Some(300), Some(500)));
    let successes = envs.iter().filter(|e| e["success"].as_bool().unwrap()).count();
    assert_eq!(doc["successes"].as_u64(), Some(successes as u64));
    assert!(out.contains(&format!("lifted {successes}/3 boxes")), "{out}");
    for e in envs {
        assert_eq!(e["box_start"].as_array().unwrap().len(), 7);
        let z0 = e["box_start"][2].as_f64().unwrap();
        assert!((z0 - 0.025).abs() < 1e-6, "the box starts where reset puts it: {z0}");
        for p in ["policy", "close", "lift", "carry", "home"] {
            assert!(e["box_height"][p].as_f64().unwrap().is_finite(), "{p}");
        }
        let lift = e["lift"].as_f64().unwrap();
        assert!((lift - (e["box_height"]["lift"].as_f64().unwrap() - z0)).abs() < 1e-6);
        assert!(e["keypoint_distance"].as_f64().unwrap() > 0.0);
        assert!(e.get("box_seen_error").is_none(), "the teacher has no pose head");
        assert_eq!(e["success"].as_bool().unwrap(), e["failure"].is_null());
        // the joints it reached put the hand where hand_reached says
        let q: Vec<f32> = e["joints_reached"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
        let mut t = Tree::new(&model.bodies, model.nq);
        t.q.copy_from_slice(&q);
        t.fk(&model.bodies);
        let hand = e["hand_reached"].as_array().unwrap();
        let off = (0..3).map(|k| (t.xp[model.hand][k] - hand[k].as_f64().unwrap() as f32).powi(2)).sum::<f32>().sqrt();
        assert!(off < 1e-5, "joints_reached puts the hand {off} m from hand_reached");
    }
    // the same seed, the same evaluation
    let o = eval(&logs, &["-B", "3", "--seed", "4"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read_json(&dir.join("eval.json"))["envs"], doc["envs"]);
    assert_eq!(doc["box_error"].as_f64(), Some(0.0));
    assert!(envs.iter().all(|e| e.get("box_offset").is_none()));
    // the teacher shown each box 3 cm off: the same boxes, each offset 3 cm, and the policy acts on it
    let o = eval(&logs, &["-B", "3", "--seed", "4", "--box-error", "0.03"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let off = read_json(&dir.join("eval.json"));
    assert_eq!(off["box_error"].as_f64(), Some(0.03));
    for (e, plain) in off["envs"].as_array().unwrap().iter().zip(envs) {
        assert_eq!(e["box_start"], plain["box_start"]);
        let d: Vec<f64> = e["box_offset"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!((d[0].hypot(d[1]) - 0.03).abs() < 1e-6, "{d:?}");
        assert_ne!(e["hand_reached"], plain["hand_reached"], "the teacher acts on the box it is shown");
    }
    // another seed, other boxes
    let o = eval(&logs, &["-B", "3", "--seed", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(read_json(&dir.join("eval.json"))["envs"][0]["box_start"], doc["envs"][0]["box_start"]);
}

#[test]
fn eval_runs_its_episodes_in_rounds_and_gives_the_rates_interval() {
    let logs = tmp("eval", "logs-rounds");
    let dir = trained(&logs);
    let one = eval(&logs, &["-B", "2", "--seed", "4"]);
    assert!(one.status.success(), "{}", stderr(&one));
    let first = read_json(&dir.join("eval.json"));
    let k = first["successes"].as_u64().unwrap() as usize;
    let interval: Vec<f64> = first["success_interval"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(interval, grasp_gpu::eval::wilson(k, 2).to_vec(), "the interval of {k} of 2");
    assert!(String::from_utf8_lossy(&one.stdout).contains("95% interval"), "{}", String::from_utf8_lossy(&one.stdout));
    // 5 episodes on 2 environments: 3 rounds, the last cut to one episode; the first round is the
    // evaluation above, and each round has new boxes
    let o = eval(&logs, &["-B", "2", "--seed", "4", "--episodes", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("5 episodes, 3 rounds of 2 environments"), "{}", stderr(&o));
    let doc = read_json(&dir.join("eval.json"));
    let envs = doc["envs"].as_array().unwrap();
    assert_eq!((doc["num_envs"].as_u64(), doc["episodes"].as_u64(), envs.len()), (Some(2), Some(5), 5));
    assert_eq!(envs[..2], first["envs"].as_array().unwrap()[..]);
    let starts: std::collections::HashSet<String> = envs.iter().map(|e| e["box_start"].to_string()).collect();
    assert_eq!(starts.len(), 5, "five placements");
    let successes = envs.iter().filter(|e| e["success"].as_bool().unwrap()).count();
    assert_eq!((doc["successes"].as_u64(), doc["success_rate"].as_f64()), (Some(successes as u64), Some(successes as f64 / 5.0)));
    rejected(&eval(&logs, &["-B", "2", "--episodes", "0"]), "no episodes", "--episodes must be at least 1");
    rejected(&eval(&logs, &["-B", "2", "--episodes", "3", "--record"]), "--record over rounds", "--record films one round");
}

#[test]
fn eval_rejects_bad_input_with_exit_2_and_writes_nothing() {
    let logs = tmp("eval", "logs-bad");
    let check = |o: Output, what: &str, says: &str| rejected(&o, what, says);
    check(eval(&logs, &[]), "no log folder", "no log folder");
    check(bin().args(["eval", "--stage", "xyz"]).output().unwrap(), "unknown stage", "xyz");
    let dir = trained(&logs);
    let ckpt = dir.join("model_1.ckpt");
    let bytes = std::fs::read(&ckpt).unwrap();
    check(eval(&logs, &["-B", "0"]), "0 environments", "at least 1");
    check(eval(&logs, &["--box-error=-0.01"]), "a negative box error", "not a number >= 0");
    check(
        bin().args(["eval", "--stage", "bc", "--box-error", "0.02", "--logs"]).arg(&logs).output().unwrap(),
        "--box-error for the student",
        "--stage rl",
    );
    check(
        eval(&logs, &["--record", "--video-path", "/nonexistent/folder/clip"]),
        "unwritable video folder",
        "cannot write into /nonexistent/folder",
    );
    // a checkpoint of another architecture than its saved configuration
    let cfg_text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    std::fs::write(dir.join("config.toml"), cfg_text.replace("actor_hidden = [16]", "actor_hidden = [32]")).unwrap();
    check(eval(&logs, &[]), "another architecture", "actor [16]");
    std::fs::write(dir.join("config.toml"), &cfg_text).unwrap();
    // truncated: ours, and an rsl_rl file
    std::fs::write(&ckpt, &bytes[..bytes.len() / 2]).unwrap();
    check(eval(&logs, &[]), "truncated checkpoint", "truncated");
    let pt = logs.join("pt");
    std::fs::create_dir_all(&pt).unwrap();
    let v2 = std::fs::read(fixtures().join("model_v2.pt")).unwrap();
    std::fs::write(pt.join("cut.pt"), &v2[..v2.len() / 2]).unwrap();
    std::fs::copy(fixtures().join("config.toml"), pt.join("config.toml")).unwrap();
    check(eval(&logs, &["--checkpoint", pt.join("cut.pt").to_str().unwrap()]), "truncated .pt", "cut.pt");
    // an rsl_rl actor of other sizes than the defaults that apply without a config beside it
    let alone = logs.join("alone");
    std::fs::create_dir_all(&alone).unwrap();
    std::fs::copy(fixtures().join("model_v5.pt"), alone.join("model_v5.pt")).unwrap();
    check(
        eval(&logs, &["--checkpoint", alone.join("model_v5.pt").to_str().unwrap()]),
        "another architecture (.pt)",
        "another architecture",
    );
    check(eval(&logs, &["--checkpoint", "/nonexistent/model.pt"]), "missing checkpoint file", "not found");
    // no checkpoint, then no saved config
    std::fs::remove_file(&ckpt).unwrap();
    check(eval(&logs, &[]), "no checkpoint", "no checkpoint");
    std::fs::write(&ckpt, &bytes).unwrap();
    std::fs::remove_file(dir.join("config.toml")).unwrap();
    check(eval(&logs, &[]), "no saved config", "config.toml");
    let written: Vec<String> =
        walk(&logs).into_iter().filter(|p| p.ends_with("eval.json") || p.ends_with(".mp4") || p.ends_with(".png")).collect();
    assert!(written.is_empty(), "nothing written for bad input: {written:?}");
}

#[test]
fn rsl_rl_checkpoints_of_both_layouts_give_the_generators_outputs_and_evaluate() {
    let doc = read_json(&fixtures().join("outputs.json"));
    let rows = |k: &str| -> Vec<Vec<f32>> {
        doc[k].as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()).collect()
    };
    let (obs, want) = (rows("obs"), rows("mean"));
    let std_want: Vec<f32> = doc["std"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
    let dev = burn::tensor::Device::flex();
    for file in ["model_v2.pt", "model_v5.pt"] {
        let model = ActorCritic::new(14, 6, &[32, 32, 16], &[32, 32, 16], 1.0, &dev);
        let model = load_rsl_rl(&fixtures().join(file), model).unwrap_or_else(|e| panic!("{file}: {e:#}"));
        let x = burn::tensor::Tensor::<2>::from_data(burn::tensor::TensorData::new(obs.concat(), [obs.len(), 14]), &dev);
        let got: Vec<f32> = model.actor.forward(x).into_data().try_to_vec::<f32>().unwrap();
        let err = got.iter().zip(want.concat()).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err < 1e-5, "{file}: actor outputs {err} from torch's");
        let std: Vec<f32> = model.std.val().into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(std, std_want, "{file}: std");
        let logs = tmp("eval", &format!("logs-{file}"));
        let o = eval(&logs, &["-B", "2", "--checkpoint", fixtures().join(file).to_str().unwrap()]);
        assert!(o.status.success(), "{file}: {}", stderr(&o));
        let report = read_json(&logs.join("grasp_rl/eval.json"));
        assert!(report["checkpoint"].as_str().unwrap().ends_with(file) && report["envs"].as_array().unwrap().len() == 2);
    }
}

/// PyAV (FFmpeg's decoder) through tools/decode_video.py: its JSON summary, and frame `k` as RGB24.
fn decode(video: &str, frame: Option<(usize, &Path)>) -> Option<serde_json::Value> {
    let mut cmd = Command::new("python3");
    cmd.arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/decode_video.py")).arg(video);
    if let Some((k, out)) = frame {
        cmd.arg("--frame").arg(k.to_string()).arg("--out").arg(out);
    }
    let o = cmd.output().ok()?;
    assert!(o.status.success(), "decoding {video}: {}", stderr(&o));
    Some(serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap())
}

#[test]
fn eval_record_writes_mp4s_that_an_independent_decoder_reads_back() {
    let logs = tmp("eval", "logs-record");
    let dir = trained(&logs);
    let o = eval(&logs, &["-B", "2", "--record", "--video-path", "clip"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc = read_json(&dir.join("eval.json"));
    let v = &doc["videos"];
    assert_eq!((v["frames"].as_u64(), v["fps"].as_f64(), v["still_frame"].as_u64()), (Some(400), Some(50.0), Some(275)));
    for name in ["scene", "left", "right"] {
        assert_eq!(v[name].as_str().unwrap(), dir.join(format!("clip_{name}.mp4")).to_str().unwrap());
    }
    let has_av = Command::new("python3").args(["-c", "import av"]).output().is_ok_and(|o| o.status.success());
    if !has_av {
        common::missing("PyAV, the decoder checks' reader", "pip install av");
        return;
    }
    let raw = logs.join("frame.rgb");
    let scene = decode(v["scene"].as_str().unwrap(), Some((275, &raw))).unwrap();
    assert_eq!((scene["codec"].as_str(), scene["pix_fmt"].as_str()), (Some("h264"), Some("yuv420p")));
    assert_eq!((scene["frames"].as_u64(), scene["width"].as_u64(), scene["height"].as_u64()), (Some(400), Some(640), Some(480)));
    assert!((scene["fps"].as_f64().unwrap() - 50.0).abs() < 1e-6, "{scene}");
    // 2 environments on a 2-wide grid of 64 x 64 views, 4x: 512 x 256
    for cam in ["left", "right"] {
        let d = decode(v[cam].as_str().unwrap(), None).unwrap();
        assert_eq!((d["frames"].as_u64(), d["width"].as_u64(), d["height"].as_u64()), (Some(400), Some(512), Some(256)), "{cam}");
    }
    // the decoded frame at the end of the lift is the renderer's own image of that step
    let decoded = std::fs::read(&raw).unwrap();
    let png = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(v["still"].as_str().unwrap()).unwrap()));
    let mut reader = png.read_info().unwrap();
    let mut still = vec![0; reader.output_buffer_size().unwrap()];
    reader.next_frame(&mut still).unwrap();
    assert_eq!(decoded.len(), still.len());
    let mad = decoded.iter().zip(&still).map(|(&a, &b)| (a as f64 - b as f64).abs()).sum::<f64>() / still.len() as f64;
    println!("decoded frame 275 vs the renderer's PNG: mean absolute difference {mad:.2} of 255");
    assert!(mad < 3.0, "the video's frame is {mad} of 255 from the renderer's image");
}
