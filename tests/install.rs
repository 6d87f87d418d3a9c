//! `cargo install` gives a binary that runs from any folder with nothing of the checkout beside it: the
//! default configuration and the robot are compiled in, logs go to ./logs of the working directory.

mod common;

use common::stderr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Installs into a temporary root, reusing this build (same profile, lock file and target folder).
fn install(root: &Path) -> PathBuf {
    let o = Command::new(env!("CARGO"))
        .args(["install", "--path", env!("CARGO_MANIFEST_DIR"), "--offline", "--locked", "--quiet", "--root"])
        .arg(root)
        .output()
        .unwrap();
    assert!(o.status.success(), "cargo install: {}", stderr(&o));
    root.join("bin/grasp-gpu")
}

fn run(exe: &Path, dir: &Path, args: &[&str]) -> Output {
    let o = Command::new(exe).args(args).current_dir(dir).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    o
}

#[test]
fn installed_binary_runs_from_an_empty_folder() {
    let tmp = std::env::temp_dir().join(format!("grasp-gpu-install-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let (root, work) = (tmp.join("root"), tmp.join("work"));
    std::fs::create_dir_all(&work).unwrap();
    let exe = install(&root);

    run(&exe, &work, &["info"]);
    // The built-in configuration, written out, is a config file like any other.
    let printed = String::from_utf8(run(&exe, &work, &["config", "--print"]).stdout).unwrap();
    assert_eq!(grasp_gpu::config::Config::from_toml(&printed).unwrap(), grasp_gpu::config::Config::default());

    run(&exe, &work, &["render", "--envs", "1"]);
    assert!(work.join("renders/env0_left.png").is_file() && work.join("renders/scene.png").is_file());

    // A user's config in the working folder, smaller than the default run; the robot stays built in.
    std::fs::write(work.join("small.toml"), "[ppo]\nnum_envs = 64\nsteps_per_env = 4\nactor_hidden = [16]\ncritic_hidden = [16]\n")
        .unwrap();
    run(&exe, &work, &["train", "--stage", "rl", "--max-iterations", "2", "--config", "small.toml"]);
    assert!(work.join("logs/grasp_rl/model_2.ckpt").is_file() && work.join("logs/grasp_rl/config.toml").is_file());

    std::fs::remove_dir_all(&tmp).unwrap();
}
