//! Rendering: cameras, the tessellated scene, and the dispatcher of shaders/raster.wgsl (twin:
//! src/twin/raster.rs). The rasterizer reads link poses from the kinematics buffers (xpos, xquat) and
//! the box's pose from box_pose, so the caller runs `sim.forward` (or `kinematics`) first.
//!
//! | buffer | shape                              | meaning                                   | unit |
//! |--------|------------------------------------|-------------------------------------------|------|
//! | tris   | (n_tri) Tri                        | scene triangles in their body frames      | m    |
//! | radii  | (n_body + 1)                       | each body's (then the box's) farthest vertex from its origin | m |
//! | cams   | (n_cam) Camera                     | a view set's cameras, precomputed         |      |
//! | image  | (n_env / per_view, 3 n_cam, H, W)  | RGB in [0, 1]: camera c in channels 3c..  |      |
//!
//! The student's image tensor (n, 6, 64, 64) is one view set: every environment through the left
//! and the right camera. The scene camera is another: one view of several environments on a grid.
//! A set larger than the device's biggest buffer (128 MiB on lavapipe: 2048 stereo pairs of 64 x 64
//! are 192 MiB) is split by environments into several images, one launch each.

pub mod image;
pub mod mesh;
pub mod video;

use crate::config::{CameraConfig, Config, RenderConfig};
use crate::gpu::Gpu;
use crate::layout::render::{self as layout, Camera, RasterOpt, TILE, Tri};
use crate::sim::{Sim, State};
use anyhow::{Result, bail};
use burn::tensor::Tensor;
use cubecl::server::Handle;

/// The scene's triangles on the GPU, and the options every view set shares.
pub struct Renderer {
    gpu: &'static Gpu,
    pub tris: Vec<Tri>,
    tris_buf: Handle,
    radii: Handle,
    n_body: u32,
    cfg: RenderConfig,
}

/// A set of views rendered by one call: cameras, and the launches that fill its image.
pub struct Views {
    pub cams: Vec<Camera>,
    cams_buf: Handle,
    pub launches: Vec<Launch>,
    /// The whole set's shape (views / cameras, 3 * cameras, height, width); launch k holds rows
    /// launches[k].opt.view0 / cameras ..
    pub shape: [usize; 4],
}

/// One dispatch: its options, workgroups, and the image part it fills (its own buffer).
pub struct Launch {
    pub opt: RasterOpt,
    groups: u32,
    opt_buf: Handle,
    pub image: Handle,
    pub shape: [usize; 4],
}

/// Pinhole camera of a checked config: orthonormal basis, focal length in pixels, principal point.
pub fn camera(c: &CameraConfig) -> Camera {
    use glam::Vec3;
    let fwd = (Vec3::from(c.look_at) - Vec3::from(c.pos)).normalize();
    let right = fwd.cross(c.up.into()).normalize();
    let up = right.cross(fwd);
    let f = 0.5 * c.height as f32 / (0.5 * c.fovy_deg.to_radians()).tan();
    Camera {
        pos: c.pos,
        fx: f,
        right: right.into(),
        fy: f,
        up: up.into(),
        cx: 0.5 * c.width as f32,
        fwd: fwd.into(),
        cy: 0.5 * c.height as f32,
    }
}

impl Renderer {
    /// Tessellates the model's visual geoms and the task's box (config `task.box_size`).
    pub fn new(sim: &Sim, cfg: &Config) -> Result<Self> {
        let half = cfg.task.box_size.map(|x| 0.5 * x);
        let tris = mesh::scene(&sim.model, half, cfg.render.box_rgb);
        if tris.len() > layout::MAX_TRI {
            bail!("{} triangles in the scene; the rasterizer holds at most {}", tris.len(), layout::MAX_TRI);
        }
        let n_body = sim.model.n_body();
        if n_body + 1 > 32 * layout::MASK_WORDS {
            bail!("{n_body} bodies; the rasterizer culls at most {} (the box included)", 32 * layout::MASK_WORDS);
        }
        let mut radii = vec![0f32; n_body + 1];
        for t in &tris {
            let r = [t.a, t.b, t.c].iter().map(|&v| glam::Vec3::from(v).length()).fold(0.0, f32::max);
            radii[t.body as usize] = radii[t.body as usize].max(r);
        }
        let have = sim.gpu.limits.max_compute_workgroup_storage_size;
        if have < layout::WORKGROUP_BYTES {
            bail!("the rasterizer needs {} bytes of workgroup memory; this device has {have}", layout::WORKGROUP_BYTES);
        }
        Ok(Self {
            gpu: sim.gpu,
            tris_buf: sim.gpu.upload(&tris),
            radii: sim.gpu.upload(&radii),
            tris,
            n_body: n_body as u32,
            cfg: cfg.render.clone(),
        })
    }

    /// The student's view set: each of `n_env` environments through every `render.cameras` camera.
    pub fn student(&self, n_env: usize) -> Result<Views> {
        self.views(&self.cfg.cameras, n_env, 1, None)
    }

    /// The scene camera's single view of environments 0 .. n_show on a grid.
    pub fn scene(&self, n_show: usize) -> Result<Views> {
        self.views(std::slice::from_ref(&self.cfg.scene_camera), n_show, n_show, None)
    }

    /// Views of `n_env` environments, `per_view` of them in each view, through each of `cams` (all
    /// one size); `max_views` caps the views of one launch (`None`: as many as the device binds).
    pub fn views(&self, cams: &[CameraConfig], n_env: usize, per_view: usize, max_views: Option<usize>) -> Result<Views> {
        let Some(first) = cams.first() else { bail!("no camera to render through") };
        let (w, h) = (first.width, first.height);
        if n_env == 0 || per_view == 0 {
            bail!("nothing to render: {n_env} environments, {per_view} per view");
        }
        if cams.iter().any(|c| (c.width, c.height) != (w, h)) {
            bail!("the cameras of one view set must share one image size");
        }
        let n_view = n_env.div_ceil(per_view) * cams.len();
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let tiles = (tiles_x * tiles_y) as usize;
        // A launch's views: whole environments (all cameras), as many as one buffer holds and one
        // dispatch dimension counts.
        let view_bytes = 3 * (w * h) as u64 * 4;
        let limits = &self.gpu.limits;
        let max_bytes = self.gpu.max_binding_bytes();
        let fit = (max_bytes / view_bytes).min(limits.max_compute_workgroups_per_dimension as u64 / tiles as u64);
        let per_launch = (max_views.map_or(fit, |m| fit.min(m as u64)) as usize / cams.len()) * cams.len();
        if per_launch == 0 {
            bail!("{} views of {w} x {h} are larger than this device's biggest buffer ({max_bytes} bytes)", cams.len());
        }
        let cols = (per_view as f64).sqrt().ceil() as u32;
        let r = &self.cfg;
        let norm = (r.light_dir.iter().map(|x| x * x).sum::<f32>()).sqrt();
        let base = RasterOpt {
            light: r.light_dir.map(|x| x / norm),
            ambient: r.ambient,
            ground_a: r.ground_rgb[0],
            checker: r.checker_size,
            ground_b: r.ground_rgb[1],
            far: r.far,
            background: r.background_rgb,
            spacing: r.env_spacing,
            n_env: n_env as u32,
            n_body: self.n_body,
            n_tri: self.tris.len() as u32,
            n_cam: cams.len() as u32,
            width: w,
            height: h,
            tiles_x,
            tiles_y,
            env_per_view: per_view as u32,
            grid_cols: cols,
            grid_rows: (per_view as u32).div_ceil(cols),
            view0: 0,
            n_view: 0,
            pad0: 0,
            pad1: 0,
            pad2: 0,
        };
        let n_cam = cams.len();
        let launches = (0..n_view)
            .step_by(per_launch)
            .map(|v0| {
                let n = per_launch.min(n_view - v0);
                let opt = RasterOpt { view0: v0 as u32, n_view: n as u32, ..base };
                let shape = [n / n_cam, 3 * n_cam, h as usize, w as usize];
                let image = self.gpu.upload(&vec![0f32; shape.iter().product()]);
                Launch { opt, groups: (n * tiles) as u32, opt_buf: self.gpu.upload(&[opt]), image, shape }
            })
            .collect();
        let cams: Vec<Camera> = cams.iter().map(camera).collect();
        Ok(Views { cams_buf: self.gpu.upload(&cams), cams, launches, shape: [n_view / n_cam, 3 * n_cam, h as usize, w as usize] })
    }

    /// Renders every view of `v` from the poses in `s`, into its images.
    pub fn render(&self, s: &State, v: &Views) {
        let shown = v.launches.first().map_or(0, |l| l.opt.n_env as usize);
        assert!(shown <= s.n_env, "views of {shown} environments, but the state holds {}", s.n_env);
        for l in &v.launches {
            self.gpu.launch_groups(
                "raster",
                l.groups,
                &[&l.opt_buf, &v.cams_buf, &self.tris_buf, &s.xpos, &s.xquat, &s.box_pose, &l.image, &self.radii],
            );
        }
    }

    /// The view set's images as Burn tensors (views, 3 * cameras, height, width) sharing the buffers:
    /// one tensor, unless the set is larger than the device's biggest buffer.
    pub fn images(&self, v: &Views) -> Vec<Tensor<4>> {
        v.launches.iter().map(|l| self.gpu.tensor(&l.image, l.shape)).collect()
    }
}

impl Views {
    /// Points the set's cameras elsewhere (same count; sizes as the set was made with).
    pub fn set_cameras(&mut self, gpu: &Gpu, cams: &[CameraConfig]) {
        let cams: Vec<Camera> = cams.iter().map(camera).collect();
        assert_eq!(cams.len(), self.cams.len(), "a view set keeps its number of cameras");
        gpu.write(&self.cams_buf, &cams);
        self.cams = cams;
    }

    /// The whole set's pixels on the host, launch parts in order: (views, 3 * cameras, H, W).
    pub fn read(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(self.shape.iter().product());
        for l in &self.launches {
            out.extend(gpu.read::<f32>(&l.image)?);
        }
        Ok(out)
    }
}
