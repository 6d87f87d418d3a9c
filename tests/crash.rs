//! Crash safety: `train` killed (SIGKILL) at random moments, some while it writes a checkpoint (a
//! checkpoint every iteration, and networks large enough that writing one takes a while), then
//! resumed: each time the newest checkpoint on disk loads and the run goes on from it.

mod common;

use common::{Rng, bin, stderr, tmp};
use grasp_gpu::rl::checkpoint;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

/// Runs `train --stage <stage> --resume` `rounds` times, each killed at a random moment up to `wait`
/// seconds after it wrote its first checkpoint, and checks after each kill that the next run resumes
/// from the newest checkpoint; returns how many kills left a checkpoint half-written (its temporary
/// file).
fn kill_and_resume(stage: &str, cfg: &Path, logs: &Path, prefix: &str, rounds: usize, wait: f32, seed: u64) -> usize {
    let dir = logs.join(format!("grasp_{stage}"));
    let mut rng = Rng(seed);
    let (mut torn, mut newest): (usize, Option<(usize, PathBuf)>) = (0, None);
    for round in 0..rounds {
        let log = logs.with_extension(format!("round{round}.log"));
        let mut child = bin()
            .args(["train", "--stage", stage, "--resume", "--save-interval", "1", "--max-iterations", "100000", "--config"])
            .arg(cfg)
            .arg("--logs")
            .arg(logs)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        while checkpoint::list(&dir, prefix).pop() == newest {
            assert!(t0.elapsed() < Duration::from_secs(300) && child.try_wait().unwrap().is_none(), "round {round}: no new checkpoint");
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_secs_f32(rng.uniform(0.0, wait)));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        let said = std::fs::read_to_string(&log).unwrap();
        match &newest {
            Some((iter, path)) => {
                assert!(said.contains(&format!("resuming from {} (iteration {iter}", path.display())), "round {round}: {said}")
            }
            None => assert!(said.contains("--resume: no checkpoint"), "round {round}: {said}"),
        }
        torn += std::fs::read_dir(&dir).map_or(0, |d| d.flatten().filter(|e| e.path().extension().is_some_and(|x| x == "partial")).count());
        newest = checkpoint::list(&dir, prefix).pop();
    }
    // The last kill's newest checkpoint: one more iteration from it, to the end.
    let (iter, path) = newest.unwrap();
    let o = bin()
        .args(["train", "--stage", stage, "--resume", "--max-iterations", &(iter + 1).to_string(), "--config"])
        .arg(cfg)
        .arg("--logs")
        .arg(logs)
        .output()
        .unwrap();
    assert!(o.status.success() && stderr(&o).contains(&format!("resuming from {} (iteration {iter}", path.display())), "{}", stderr(&o));
    assert!(checkpoint::path(&dir, prefix, iter + 1).exists());
    torn
}

#[test]
fn killed_training_resumes_from_its_newest_checkpoint() {
    let logs = tmp("crash", "rl");
    let cfg = logs.with_extension("toml");
    // 64 environments, [512, 512] networks: a ~6.5 MB checkpoint (networks and Adam) every iteration.
    std::fs::write(&cfg, "[ppo]\nnum_envs = 64\nsteps_per_env = 4\nactor_hidden = [512, 512]\ncritic_hidden = [512, 512]\n").unwrap();
    let torn = kill_and_resume("rl", &cfg, &logs, checkpoint::TEACHER, 6, 2.0, 11);
    eprintln!("stage 1: {torn} of 6 kills left a half-written checkpoint behind");
}

#[test]
fn killed_distillation_resumes_from_its_newest_checkpoint() {
    let logs = tmp("crash", "bc");
    let cfg = logs.with_extension("toml");
    let small = "[ppo]\nnum_envs = 64\nsteps_per_env = 4\nactor_hidden = [16]\ncritic_hidden = [16]\n\n[bc]\nnum_envs = 2\nsteps_per_env = 4\nbuffer_steps = 6\nepochs = 1\nmini_batches = 2\nconv_channels = [4, 4]\nfusion = 1024\naction_hidden = [1024]\npose_hidden = [8]\n";
    // A student of ~1.2 M parameters: a ~14 MB checkpoint (networks and Adam) every iteration.
    std::fs::write(&cfg, small).unwrap();
    let o =
        bin().args(["train", "--stage", "rl", "--max-iterations", "1", "--config"]).arg(&cfg).arg("--logs").arg(&logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let torn = kill_and_resume("bc", &cfg, &logs, checkpoint::STUDENT, 4, 2.0, 12);
    eprintln!("stage 2: {torn} of 4 kills left a half-written checkpoint behind");
}
