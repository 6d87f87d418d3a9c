//! Shared by the integration tests: a seeded generator, the default model and random configurations.
#![allow(dead_code)] // each test binary uses its own subset

use grasp_gpu::config::Config;
use grasp_gpu::model::Model;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The grasp-gpu binary of this build, without a display: no test opens a window unless it gives one (tests/viewer.rs).
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_grasp-gpu"));
    c.env_remove("DISPLAY").env_remove("WAYLAND_DISPLAY");
    c
}

/// A check that needs a tool this machine lacks: skipped with a message, except in CI (CI=true,
/// set by .ci/run, which installs the tool), where the tool's absence fails the test.
pub fn missing(tool: &str, install: &str) {
    let msg = format!("{tool} is not installed ({install}; .ci/run installs it)");
    assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true: {msg}");
    eprintln!("skipped: {msg}");
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Bad input: exit code 2 and exactly one error line, which says `says`.
pub fn rejected(o: &Output, what: &str, says: &str) {
    assert_eq!(o.status.code(), Some(2), "{what}: {}", stderr(o));
    let err = stderr(o);
    let ours: Vec<&str> = err.lines().filter(|l| l.starts_with("error")).collect();
    assert!(ours.len() == 1 && ours[0].contains(says), "{what}: one line saying {says:?}: {err}");
}

/// SplitMix64: small, seeded, reproducible.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32)
    }
}

/// A uniformly random unit quaternion (w, x, y, z) (normalised 4-vector from the unit cube).
pub fn random_quat(rng: &mut Rng) -> [f32; 4] {
    grasp_gpu::twin::math::quat_normalize([rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)])
}

pub fn model() -> Model {
    Model::load(&Config::default()).expect("the default robot loads")
}

/// `n` configurations (n, nq) uniform within the joint ranges.
pub fn random_qpos(model: &Model, n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng(seed);
    (0..n).flat_map(|_| model.dofs.iter().map(|d| d.range).collect::<Vec<_>>()).map(|[lo, hi]| rng.uniform(lo, hi)).collect()
}

/// Largest |a - b| over two equally long slices; NaN anywhere counts as infinitely far.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| if x.is_nan() || y.is_nan() { f32::INFINITY } else { (x - y).abs() }).fold(0.0, f32::max)
}

/// Angle (rad) of the rotation between two unit quaternions (w, x, y, z), whatever their signs.
pub fn rotation_angle(a: [f64; 4], b: [f64; 4]) -> f64 {
    // vector part of conj(a) * b: its norm is sin(angle / 2), well conditioned for small angles
    let v = [
        a[0] * b[1] - b[0] * a[1] - (a[2] * b[3] - a[3] * b[2]),
        a[0] * b[2] - b[0] * a[2] - (a[3] * b[1] - a[1] * b[3]),
        a[0] * b[3] - b[0] * a[3] - (a[1] * b[2] - a[2] * b[1]),
    ];
    let s = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if s.is_nan() { f64::INFINITY } else { 2.0 * s.min(1.0).asin() }
}

/// The hand (or box) pointing down, turned by `yaw` about z: q_yaw * (0, 1, 0, 0), as the recipe's reset.
pub fn down(yaw: f32) -> [f32; 4] {
    grasp_gpu::twin::math::quat_mul(grasp_gpu::twin::math::quat_axis_angle([0.0, 0.0, 1.0], yaw), [0.0, 1.0, 0.0, 0.0])
}

/// How far below the hand origin the fingertip pads' centres lie when the hand points down.
pub fn fingertip_depth(m: &Model) -> f32 {
    m.bodies[m.left_finger].pos[2] + m.fingertip(m.left_finger)[2]
}

/// A fresh folder `name` under this test binary's own temporary folder (`group`: its name).
/// Every file under `dir`, recursively (none where it does not exist).
pub fn walk(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .flat_map(|e| if e.path().is_dir() { walk(&e.path()) } else { vec![e.path().display().to_string()] })
        .collect()
}

pub fn tmp(group: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grasp-gpu-{group}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// A teacher trained for one iteration (64 environments, a [16] network) in `logs`/grasp_rl.
pub fn trained(logs: &Path) -> PathBuf {
    let cfg = logs.with_extension("toml");
    std::fs::write(&cfg, "[ppo]\nnum_envs = 64\nsteps_per_env = 4\nactor_hidden = [16]\ncritic_hidden = [16]\n").unwrap();
    let o = bin().args(["train", "--stage", "rl", "--max-iterations", "1", "--config"]).arg(&cfg).arg("--logs").arg(logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    logs.join("grasp_rl")
}
