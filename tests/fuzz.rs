//! Fuzzing every file the program reads: a valid config TOML, trace JSON, URDF, our checkpoints
//! (teacher and student), stage 2's saved buffer and an rsl_rl `.pt`, mutated by proptest (lines dropped, numbers replaced
//! by NaN, infinities, huge, negative or wrongly typed values, truncation, random bytes, flipped
//! bits). Every case must end in a value or an error, never a panic (and a changed checkpoint never
//! loads: its checksum refuses it); the readers' errors are what the
//! command line turns into exit code 2 and one line (tests/cli.rs, tests/bc.rs check that path).
//! Command-line values get a table of bad ones per flag, run through the binary.

mod common;

use burn::tensor::Device;
use common::{bin, rejected};
use grasp_gpu::config::{BcConfig, Config, PpoConfig};
use grasp_gpu::rl::algorithms::Ppo;
use grasp_gpu::rl::checkpoint;
use grasp_gpu::rl::networks::Student;
use grasp_gpu::rl::runners::distill;
use proptest::prelude::*;
use proptest::test_runner::{Config as Runner, TestRunner};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grasp-gpu-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Values that break numbers and types.
const BAD: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e39",
    "-1e39",
    "1e400",
    "0",
    "-1",
    "-0.0",
    "1.5",
    "18446744073709551616",
    "4294967296",
    "9999999999",
    "\"x\"",
    "\"\"",
    "[]",
    "[1, 2]",
    "[[]]",
    "true",
    "{}",
    "null",
    "",
];

#[derive(Debug, Clone)]
enum Edit {
    /// Drop the line at (index mod lines).
    DropLine(usize),
    /// Replace the number-like token at (index mod tokens) by BAD[k].
    Token(usize, usize),
    /// Keep the first (index mod len) bytes.
    Truncate(usize),
    /// Insert bytes at (index mod len).
    Insert(usize, Vec<u8>),
    /// XOR a byte at (index mod len).
    Flip(usize, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        any::<usize>().prop_map(Edit::DropLine),
        (any::<usize>(), 0..BAD.len()).prop_map(|(i, k)| Edit::Token(i, k)),
        any::<usize>().prop_map(Edit::Truncate),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1..=255u8).prop_map(|(i, b)| Edit::Flip(i, b)),
    ]
}

/// Byte ranges of number-like tokens (digits, sign, point, exponent).
fn tokens(b: &[u8]) -> Vec<(usize, usize)> {
    let num = |c: u8| c.is_ascii_digit() || matches!(c, b'-' | b'+' | b'.' | b'e' | b'E');
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric()) {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut end = i;
            while end < b.len() && num(b[end]) {
                end += 1;
            }
            out.push((start, end));
            i = end;
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = text.to_vec();
    for e in edits {
        let n = b.len().max(1);
        match e {
            Edit::DropLine(i) => {
                let lines: Vec<&[u8]> = b.split(|&c| c == b'\n').collect();
                let k = i % lines.len();
                b = lines.iter().enumerate().filter(|(j, _)| *j != k).map(|(_, l)| *l).collect::<Vec<_>>().join(&b'\n');
            }
            Edit::Token(i, k) => {
                let t = tokens(&b);
                if !t.is_empty() {
                    let (s, e) = t[i % t.len()];
                    b.splice(s..e, BAD[*k].bytes());
                }
            }
            Edit::Truncate(i) => b.truncate(i % n),
            Edit::Insert(i, bytes) => {
                let at = i % n;
                b.splice(at.min(b.len())..at.min(b.len()), bytes.iter().copied());
            }
            Edit::Flip(i, x) if !b.is_empty() => b[i % n] ^= x,
            Edit::Flip(..) => {}
        }
    }
    b
}

/// Runs `check` on `cases` mutations of `valid` (1 to 4 edits each); a panic fails the test with the
/// shrunk case. Returns how many cases the reader rejected.
fn fuzz(name: &str, valid: &[u8], cases: u32, check: impl Fn(&[u8]) -> bool) -> u32 {
    // A fixed seed: the same cases in every run (CI included).
    let rng = proptest::test_runner::TestRng::deterministic_rng(proptest::test_runner::RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(Runner { cases, failure_persistence: None, ..Runner::default() }, rng);
    let rejected = std::cell::Cell::new(0);
    let result = runner.run(&prop::collection::vec(edit(), 1..5), |edits| {
        let bytes = apply(valid, &edits);
        if !check(&bytes) {
            rejected.set(rejected.get() + 1);
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    eprintln!("{name}: {cases} mutated files, {} rejected with an error", rejected.get());
    rejected.get()
}

#[test]
fn mutated_configs_give_a_config_or_an_error() {
    let valid = grasp_gpu::config::DEFAULT_TOML.as_bytes();
    let path = tmp("config.toml");
    let n = fuzz("config TOML", valid, 3000, |b| {
        std::fs::write(&path, b).unwrap();
        match Config::load(&path) {
            Ok(cfg) => {
                let back = Config::from_toml(&cfg.to_toml()).map(|c| c.to_toml());
                assert_eq!(back.as_ref().map_err(|e| format!("{e:#}")), Ok(&cfg.to_toml()), "what we write back reads back");
                true
            }
            Err(e) => {
                assert!(e.is::<grasp_gpu::config::InputError>(), "bad input (exit 2): {e:#}");
                false
            }
        }
    });
    assert!(n > 100, "most mutations of numbers and types are errors");
}

#[test]
fn mutated_trace_inputs_give_environments_or_an_error() {
    let valid = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/trace_input.json")).unwrap();
    let n = fuzz("trace JSON", &valid, 3000, |b| grasp_gpu::trace::parse(&String::from_utf8_lossy(b), 9, 9).is_ok());
    assert!(n > 100);
}

#[test]
fn mutated_urdfs_give_a_robot_or_an_error() {
    let path = tmp("robot.urdf");
    let mut cfg = Config::default();
    cfg.robot.urdf = Some(path.clone());
    let n = fuzz("URDF", grasp_gpu::config::BUILT_IN_URDF.as_bytes(), 1500, |b| {
        std::fs::write(&path, b).unwrap();
        grasp_gpu::model::Model::load(&cfg).is_ok()
    });
    assert!(n > 100);
}

fn small_ppo() -> PpoConfig {
    PpoConfig { actor_hidden: vec![16], critic_hidden: vec![16], ..PpoConfig::default() }
}

#[test]
fn mutated_teacher_checkpoints_load_or_give_an_error() {
    let (cfg, dev) = (small_ppo(), Device::flex());
    let valid = tmp("model_3.ckpt");
    checkpoint::save(&valid, &Ppo::new(&cfg, 14, 6, &dev, 1), 3, 14, 6).unwrap();
    let (path, bytes) = (tmp("model_4.ckpt"), std::fs::read(&valid).unwrap());
    // A file from before the checksum (the blocks alone) still loads.
    std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
    checkpoint::load_teacher(&path, &cfg, 14, 6, &dev).unwrap();
    fuzz("teacher checkpoint", &bytes, 400, |b| {
        std::fs::write(&path, b).unwrap();
        let teacher = checkpoint::load_teacher(&path, &cfg, 14, 6, &dev).is_ok();
        let resume = checkpoint::load(&path, &mut Ppo::new(&cfg, 14, 6, &dev, 1), 14, 6).is_ok();
        assert!(!(teacher || resume) || b == bytes, "a changed checkpoint loaded");
        teacher && resume
    });
}

#[test]
fn mutated_student_checkpoints_load_or_give_an_error() {
    let dev = Device::flex();
    let cfg = BcConfig { conv_channels: vec![4, 4], fusion: 16, action_hidden: vec![16], pose_hidden: vec![8], ..BcConfig::default() };
    let image = [6, 64, 64];
    let valid = tmp("checkpoint_3.ckpt");
    let bc = grasp_gpu::rl::algorithms::Bc::new(&grasp_gpu::config::Config { bc: cfg.clone(), ..Default::default() }, &dev);
    checkpoint::write(&valid, &distill::Header::new(&cfg, image, 3), bc.model.clone(), &bc.opt, None).unwrap();
    let (path, bytes) = (tmp("checkpoint_4.ckpt"), std::fs::read(&valid).unwrap());
    fuzz("student checkpoint", &bytes, 300, |b| {
        std::fs::write(&path, b).unwrap();
        let ok = distill::read(&path, &cfg, image)
            .and_then(|blocks| checkpoint::load_record(&path, Student::new(&cfg, &dev), blocks.model))
            .is_ok();
        assert!(!ok || b == bytes, "a changed checkpoint loaded");
        ok
    });
}

#[test]
fn mutated_stage_2_buffers_load_or_give_an_error() {
    let dev = Device::flex();
    let valid = tmp("buffer.bin");
    grasp_gpu::rl::storage::Buffer::new(4, [6, 8, 8], &dev).save(&valid, 2).unwrap();
    let (path, bytes) = (tmp("buffer-mutated.bin"), std::fs::read(&valid).unwrap());
    fuzz("stage 2 buffer", &bytes, 300, |b| {
        std::fs::write(&path, b).unwrap();
        let ok = grasp_gpu::rl::storage::Buffer::new(4, [6, 8, 8], &dev).load(&path).is_ok();
        assert!(!ok || b == bytes, "a changed buffer loaded");
        ok
    });
}

#[test]
fn mutated_rsl_rl_checkpoints_load_or_give_an_error() {
    let dev = Device::flex();
    let cfg = PpoConfig { actor_hidden: vec![32, 32, 16], critic_hidden: vec![32, 32, 16], ..PpoConfig::default() };
    let valid = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rsl_rl/model_v2.pt")).unwrap();
    let path = tmp("model.pt");
    let n = fuzz("rsl_rl .pt", &valid, 400, |b| {
        std::fs::write(&path, b).unwrap();
        checkpoint::load_teacher(&path, &cfg, 14, 6, &dev).is_ok()
    });
    assert!(n > 100);
}

#[test]
fn bad_command_line_values_exit_2_and_write_nothing() {
    let work = tmp("cli");
    std::fs::create_dir_all(&work).unwrap();
    let counts = ["0", "-1", "abc", "1.5", "", "99999999999999999999999", "1e3"];
    let flags: &[(&[&str], &str, &[&str])] = &[
        (&["train", "--stage", "rl"], "-B", &counts),
        (&["train", "--stage", "rl"], "--max-iterations", &counts),
        (&["train", "--stage", "rl"], "--save-interval", &counts),
        (&["train", "--stage", "rl"], "--seed", &["-1", "abc", "1.5", "", "4294967296"]),
        (&["train", "--stage", "rl"], "--nn-device", &["", "tpu", "0"]),
        (&["train"], "--stage", &["", "ppo", "0"]),
        (&["eval", "--stage", "rl"], "-B", &counts),
        (&["eval", "--stage", "rl"], "--box-error", &["-1", "abc", "", "nan", "inf"]),
        (&["soak"], "--envs", &counts),
        (&["soak"], "--steps", &counts),
        (&["soak"], "--action-scale", &["0", "-1", "abc", "", "nan", "inf", "1e39"]),
        (&["render"], "--envs", &counts),
        (&["render"], "--scale", &["0", "-1", "abc", "65", "99999999999999999999999"]),
        (&["bench", "env"], "--envs", &counts),
        (&["bench", "env"], "--steps", &counts),
        (&["bench", "env"], "--repeat", &counts),
        (&["trace", "--output", "out.json"], "--input", &["", "missing.json", "/"]),
    ];
    let mut cases = 0;
    for (cmd, flag, values) in flags {
        for v in *values {
            let o = bin().args(*cmd).arg(format!("{flag}={v}")).current_dir(&work).output().unwrap();
            rejected(&o, &format!("{cmd:?} {flag}={v}"), "");
            cases += 1;
        }
    }
    assert_eq!(std::fs::read_dir(&work).unwrap().count(), 0, "nothing written");
    eprintln!("command line: {cases} bad values, each exit 2 with one line");
}
