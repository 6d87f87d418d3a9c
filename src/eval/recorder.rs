//! --record: MP4 videos of the scene camera and of the student's left and right cameras, with a
//! still of the scene at the end of the lift (docs/eval.md).

use super::report::VideoReport;
use crate::config::Config;
use crate::render::image::{tile_rgb8, tile_size, write_rgb8_png};
use crate::render::video::Video;
use crate::render::{Renderer, Views};
use crate::task::grasp::GraspEnv;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// The three videos, and the views they are rendered from.
pub struct Recorder {
    renderer: Renderer,
    scene: Views,
    student: Views,
    videos: [Video; 3],
    paths: [PathBuf; 3],
    still: PathBuf,
    still_step: usize,
    every: usize,
    cols: usize,
    scale: usize,
}

impl Recorder {
    pub fn new(env: &GraspEnv, cfg: &Config, prefix: &Path, still_step: usize) -> Result<Self> {
        let renderer = Renderer::new(&env.sim, cfg)?;
        let n = env.state.n_env;
        let (scene, student) = (renderer.scene(n)?, renderer.student(n)?);
        let fps = cfg.eval.video_fps;
        let name = |s: &str| PathBuf::from(format!("{}_{s}", prefix.display()));
        let paths = ["scene.mp4", "left.mp4", "right.mp4"].map(name);
        // Student views tiled on a square-ish grid, enlarged, but no wider than 1280 pixels.
        let [_, _, h, w] = student.shape;
        let cols = (n as f64).sqrt().ceil() as usize;
        let scale = cfg.eval.camera_scale.min((1280 / (cols * w)).max(1));
        let [_, _, sh, sw] = scene.shape;
        let tiled = tile_size(n, cols, w, h, scale);
        let videos = [
            Video::create(&paths[0], sw, sh, fps)?,
            Video::create(&paths[1], tiled.0, tiled.1, fps)?,
            Video::create(&paths[2], tiled.0, tiled.1, fps)?,
        ];
        let every = cfg.eval.frame_every(cfg.sim.dt);
        Ok(Self {
            renderer,
            scene,
            student,
            videos,
            paths,
            still: name("scene.png"),
            still_step: still_step / every * every,
            every,
            cols,
            scale,
        })
    }

    /// Before control step `k`: a frame of every video when k falls on the frame rate.
    pub fn frame(&mut self, env: &GraspEnv, k: usize) -> Result<()> {
        if !k.is_multiple_of(self.every) {
            return Ok(());
        }
        let (sim, s) = (&env.sim, &env.state);
        sim.kinematics(s);
        self.renderer.render(s, &self.scene);
        self.renderer.render(s, &self.student);
        let px = self.scene.read(sim.gpu)?;
        let [_, _, h, w] = self.scene.shape;
        let (rgb, ..) = tile_rgb8(1, 1, w, h, 1, |_| &px);
        self.videos[0].push(&rgb)?;
        if k == self.still_step {
            write_rgb8_png(&self.still, &rgb, w, h)?;
        }
        let st = self.student.read(sim.gpu)?;
        let [n, ch, h, w] = self.student.shape;
        for cam in 0..2 {
            let (rgb, ..) = tile_rgb8(n, self.cols, w, h, self.scale, |i| &st[(i * ch + 3 * cam) * h * w..][..3 * h * w]);
            self.videos[1 + cam].push(&rgb)?;
        }
        Ok(())
    }

    pub fn finish(self, fps: f32) -> Result<VideoReport> {
        let [scene, left, right] = self.videos;
        let frames = scene.finish()?;
        left.finish()?;
        right.finish()?;
        let show = |p: &PathBuf| p.display().to_string();
        Ok(VideoReport {
            scene: show(&self.paths[0]),
            left: show(&self.paths[1]),
            right: show(&self.paths[2]),
            fps,
            frames,
            still: show(&self.still),
            still_frame: (self.still_step / self.every) as u64,
        })
    }
}
