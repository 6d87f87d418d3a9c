//! `grasp-gpu render [--envs 4] [--out DIR] [--scale 4]`: what the student sees, as PNGs. Resets the
//! grasp task (random box placements), then writes, for each environment, the student's cameras
//! (`env<i>_left.png`, `env<i>_right.png`; a third camera on is `env<i>_cam<c>.png`) and one scene
//! camera view of all of them side by side (`scene.png`).

use crate::config::Config;
use crate::render::{Renderer, image::write_png};
use crate::task::grasp::GraspEnv;
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Environments to reset and show.
    #[arg(long, default_value_t = 4)]
    pub envs: usize,
    /// Folder for the PNGs (created if missing).
    #[arg(long, default_value = "renders")]
    pub out: PathBuf,
    /// Student images are blown up this many times (nearest pixel) so a person can see them.
    #[arg(long, default_value_t = 4)]
    pub scale: usize,
}

/// The student cameras' file names: left, right, then cam2, cam3, ...
fn camera_name(c: usize) -> String {
    match c {
        0 => "left".into(),
        1 => "right".into(),
        _ => format!("cam{c}"),
    }
}

/// `n` grasp environments just reset (random box placements), link poses refreshed, and a renderer.
pub(super) fn reset_scene(cfg: &Config, n: usize) -> Result<(GraspEnv, Renderer)> {
    let env = GraspEnv::new(cfg, n)?;
    env.reset_all(false);
    env.sim.forward(&env.state);
    let renderer = Renderer::new(&env.sim, cfg)?;
    Ok((env, renderer))
}

pub fn run(cfg: &Config, args: &Args) -> Result<()> {
    if args.envs == 0 || args.scale == 0 || args.scale > 64 {
        return Err(crate::config::InputError::msg("--envs must be at least 1 and --scale in 1..=64"));
    }
    let (env, renderer) = reset_scene(cfg, args.envs)?;
    let (student, scene) = (renderer.student(args.envs)?, renderer.scene(args.envs)?);
    renderer.render(&env.state, &student);
    renderer.render(&env.state, &scene);
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let gpu = env.sim.gpu;
    let mut written = Vec::new();
    let [n, ch, h, w] = student.shape;
    let pixels = student.read(gpu)?;
    for i in 0..n {
        for c in 0..ch / 3 {
            let path = args.out.join(format!("env{i}_{}.png", camera_name(c)));
            let start = (i * ch + 3 * c) * h * w;
            write_png(&path, &pixels[start..start + 3 * h * w], w, h, args.scale)?;
            written.push(path);
        }
    }
    let [_, _, h, w] = scene.shape;
    let path = args.out.join("scene.png");
    write_png(&path, &scene.read(gpu)?, w, h, 1)?;
    written.push(path);
    println!(
        "wrote {} images to {} ({} triangles; student {w0} x {h0} shown {s}x)",
        written.len(),
        args.out.display(),
        renderer.tris.len(),
        w0 = student.shape[3],
        h0 = student.shape[2],
        s = args.scale
    );
    Ok(())
}
