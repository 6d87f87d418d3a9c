//! The live viewer (`eval` where a display exists, and `view`): a window showing the scene camera, or
//! the student's left and right views tiled, drawn by our rasterizer and laid out by
//! shaders/present.wgsl on the same wgpu device, then copied into the window's surface (no second
//! renderer, no trip through the host). The simulation runs on this thread at real-time pace
//! (`speed` / sim.dt control steps per second); a frame is drawn only while the simulation is on
//! schedule, so a slow renderer lowers the frame rate, never the simulation's pace.
//!
//! Keys: space pauses, `.` steps once while paused, `r` restarts the episode, `c` switches between
//! the scene camera and the student's views, `s` saves the frame shown as a PNG, `q` / Esc ends.
//! Mouse: drag to orbit, scroll to zoom, right- or shift-drag to pan.

pub mod orbit;
pub mod present;

use crate::config::Config;
use crate::gpu::Gpu;
use crate::layout::present::PresentOpt;
use crate::render::image::{tile_rgb8, write_rgb8_png};
use crate::render::{Renderer, Views};
use crate::task::grasp::GraspEnv;
use anyhow::{Context, Result, anyhow, bail};
use burn::backend::wgpu::wgpu;
use orbit::Orbit;
use present::Frame;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use winit::application::ApplicationHandler;
use winit::dpi::{PhysicalPosition, PhysicalSize};
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

/// What the viewer shows and advances: an evaluation, or free running episodes.
pub trait Show {
    fn env(&self) -> &GraspEnv;
    /// One control step.
    fn step(&mut self) -> Result<()>;
    /// Nothing left to step (the evaluation's last step is done).
    fn done(&self) -> bool;
    /// Starts the episode again; false where this run cannot (it says why).
    fn restart(&mut self) -> Result<bool>;
    /// The window title's text: what runs, its phase, step and running count.
    fn status(&self) -> Result<String>;
}

pub struct Options {
    /// Control steps per second of wall time, over real time's 1 / sim.dt.
    pub speed: f64,
    /// `s` writes frame_<step>_<scene|cameras>.png into this folder.
    pub shots: PathBuf,
}

/// How the run went: control steps, the seconds it ran unpaused from the first frame on, frames
/// drawn, stalls (fell behind by more than MAX_LAG_S), and whether the person closed the window
/// before the end.
pub struct Summary {
    pub steps: u64,
    pub running_s: f64,
    pub frames: u64,
    pub stalls: u64,
    pub closed: bool,
}

impl Summary {
    /// One line for a person: the pace the simulation kept, and the frame rate.
    pub fn describe(&self, dt: f32) -> String {
        let s = self.running_s.max(1e-9);
        format!(
            "viewer: {} control steps in {:.1} s unpaused ({:.2}x real time, {} stalls), {} frames ({:.0} per s)",
            self.steps,
            self.running_s,
            self.steps as f64 * dt as f64 / s,
            self.stalls,
            self.frames,
            self.frames as f64 / s
        )
    }
}

/// The display's event loop, or why there is none to open a window on.
pub fn display() -> std::result::Result<EventLoop<()>, String> {
    let set = |v: &str| std::env::var_os(v).is_some_and(|s| !s.is_empty());
    if !set("DISPLAY") && !set("WAYLAND_DISPLAY") {
        return Err("no display (DISPLAY and WAYLAND_DISPLAY are unset)".into());
    }
    EventLoop::new().map_err(|e| format!("cannot open the display ({e})"))
}

/// Runs `show` in a window until it is done or the person ends it. A window or surface that cannot
/// be made is said once and ends the viewer (the caller goes on without it).
pub fn run(el: EventLoop<()>, show: &mut dyn Show, cfg: &Config, opt: Options) -> Result<Summary> {
    let mut app = App::new(show, cfg, opt)?;
    el.run_app(&mut app).context("the viewer's event loop failed")?;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    let running_s = app.running_s + if app.paused { 0.0 } else { app.pace_origin.elapsed().as_secs_f64() };
    Ok(Summary { steps: app.steps, running_s, frames: app.frames, stalls: app.stalls, closed: !app.show.done() })
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    Scene,
    Cameras,
}

/// The window and its surface, made when the event loop starts.
struct Surface {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
}

struct App<'a> {
    gpu: &'static Gpu,
    show: &'a mut dyn Show,
    renderer: Renderer,
    /// The scene camera's image size: the window's first size, and its pixel budget (a larger
    /// window is drawn from an image of as many pixels, enlarged).
    scene_size: (u32, u32),
    orbit: Orbit,
    mode: Mode,
    /// The scene view set at its image size, and the student's.
    scene: Option<((u32, u32), Views)>,
    student: Views,
    frame: Option<Frame>,
    out: Option<Surface>,
    background: [f32; 3],
    shots: PathBuf,
    /// Pace: `pace_base` steps at `pace_origin`, then `rate` per second while unpaused.
    rate: f64,
    pace_origin: Instant,
    pace_base: u64,
    running_s: f64,
    steps: u64,
    paused: bool,
    /// Something changed since the last frame (a step, the camera, the window).
    dirty: bool,
    next_frame: Instant,
    last_frame: Instant,
    frames: u64,
    /// Times the simulation fell more than MAX_LAG_S behind and its pace started again.
    stalls: u64,
    title: String,
    cursor: Option<PhysicalPosition<f64>>,
    drag: Option<MouseButton>,
    shift: bool,
    error: Option<anyhow::Error>,
}

/// At most this many frames per second.
const FPS: f64 = 60.0;
/// Further behind schedule than this (a stall: the window dragged, the machine busy) and the pace
/// starts again from now instead of racing to catch up.
const MAX_LAG_S: f64 = 0.25;

impl<'a> App<'a> {
    fn new(show: &'a mut dyn Show, cfg: &Config, opt: Options) -> Result<Self> {
        let env = show.env();
        let gpu = env.sim.gpu;
        let renderer = Renderer::new(&env.sim, cfg)?;
        let student = renderer.student(env.state.n_env)?;
        if student.launches.len() > 1 {
            bail!("{} environments' camera views are more than one image; the viewer shows at most one", env.state.n_env);
        }
        let c = &cfg.render.scene_camera;
        let now = Instant::now();
        Ok(Self {
            gpu,
            renderer,
            scene_size: (c.width, c.height),
            orbit: Orbit::new(c),
            mode: Mode::Scene,
            scene: None,
            student,
            frame: None,
            out: None,
            background: cfg.render.background_rgb,
            shots: opt.shots,
            rate: opt.speed / cfg.sim.dt as f64,
            pace_origin: now,
            pace_base: 0,
            running_s: 0.0,
            steps: 0,
            paused: false,
            dirty: true,
            next_frame: now,
            last_frame: now,
            frames: 0,
            stalls: 0,
            title: String::new(),
            cursor: None,
            drag: None,
            shift: false,
            error: None,
            show,
        })
    }

    fn open(&mut self, el: &ActiveEventLoop) -> Result<()> {
        let size = PhysicalSize::new(self.scene_size.0, self.scene_size.1);
        let window = Arc::new(el.create_window(Window::default_attributes().with_title("grasp-gpu").with_inner_size(size))?);
        let raw = &self.gpu.raw;
        let surface = raw.instance.create_surface(window.clone()).context("cannot make a surface for the window")?;
        if !raw.adapter.is_surface_supported(&surface) {
            bail!("{} cannot present to this display", self.gpu.adapter.name);
        }
        let caps = surface.get_capabilities(&raw.adapter);
        if !caps.usages.contains(wgpu::TextureUsages::COPY_DST) {
            bail!("the window's surface does not take copies (usages {:?})", caps.usages);
        }
        use wgpu::TextureFormat as F;
        let format = *caps
            .formats
            .iter()
            .find(|f| matches!(f, F::Bgra8Unorm | F::Bgra8UnormSrgb | F::Rgba8Unorm | F::Rgba8UnormSrgb))
            .ok_or_else(|| anyhow!("the window's surface has no 8-bit RGBA format ({:?})", caps.formats))?;
        let inner = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::COPY_DST,
            format,
            color_space: wgpu::SurfaceColorSpace::Auto,
            width: inner.width.max(1),
            height: inner.height.max(1),
            desired_maximum_frame_latency: 2,
            // Our own pacing caps the frame rate; waiting for the display's would stall the steps.
            present_mode: wgpu::PresentMode::AutoNoVsync,
            alpha_mode: caps.alpha_modes[0],
            view_formats: vec![],
        };
        surface.configure(&raw.device, &config);
        self.out = Some(Surface { window, surface, config });
        Ok(())
    }

    fn resize(&mut self, size: PhysicalSize<u32>) {
        if let Some(o) = self.out.as_mut()
            && size.width > 0
            && size.height > 0
        {
            o.config.width = size.width;
            o.config.height = size.height;
            o.surface.configure(&self.gpu.raw.device, &o.config);
            self.dirty = true;
        }
    }

    /// Steps due by now at the pace.
    fn due(&self, now: Instant) -> u64 {
        self.pace_base + (now.duration_since(self.pace_origin).as_secs_f64() * self.rate) as u64
    }

    /// The pace counts from `now` and the steps done.
    fn pace_from(&mut self, now: Instant) {
        self.pace_origin = now;
        self.pace_base = self.steps;
    }

    /// The running time so far is kept, and the pace counts from `now`.
    fn repace(&mut self, now: Instant) {
        self.running_s += now.duration_since(self.pace_origin).as_secs_f64();
        self.pace_from(now);
    }

    fn step(&mut self) -> Result<()> {
        self.show.step()?;
        self.steps += 1;
        self.dirty = true;
        if self.steps == 1 {
            // Its pipelines compile as it runs (half a second on lavapipe): wait for that, then pace.
            self.gpu.sync()?;
            self.start_pace();
        }
        Ok(())
    }

    /// The pace starts after the first frame and the first step, once their pipelines are made.
    fn start_pace(&mut self) {
        self.pace_from(Instant::now());
        self.running_s = 0.0;
    }

    fn key(&mut self, el: &ActiveEventLoop, key: &Key) -> Result<()> {
        match key.as_ref() {
            Key::Named(NamedKey::Escape) | Key::Character("q") => el.exit(),
            Key::Named(NamedKey::Space) => {
                // Paused time is not running time.
                let now = Instant::now();
                if self.paused {
                    self.pace_from(now);
                } else {
                    self.repace(now);
                }
                self.paused = !self.paused;
                self.dirty = true;
            }
            Key::Character(".") if self.paused && !self.show.done() => self.step()?,
            Key::Character("r") => self.dirty |= self.show.restart()?,
            Key::Character("c") => {
                self.mode = if self.mode == Mode::Scene { Mode::Cameras } else { Mode::Scene };
                self.dirty = true;
            }
            Key::Character("s") => self.save()?,
            _ => {}
        }
        Ok(())
    }

    /// The image the current mode shows, rendered from the current state, and its layout.
    fn render(&mut self) -> Result<(cubecl::server::Handle, PresentOpt)> {
        let Some(o) = self.out.as_ref() else { bail!("no window") };
        let (ww, wh) = (o.config.width, o.config.height);
        let bgra = matches!(o.config.format, wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb);
        let env = self.show.env();
        env.sim.kinematics(&env.state);
        let n = env.state.n_env as u32;
        match self.mode {
            Mode::Scene => {
                // The window's size, or within the scene camera's pixel budget at its aspect.
                let k = ((self.scene_size.0 * self.scene_size.1) as f64 / (ww as f64 * wh as f64)).sqrt().min(1.0);
                let size = (((ww as f64 * k) as u32).max(1), ((wh as f64 * k) as u32).max(1));
                let cam = self.orbit.camera(size.0, size.1);
                if self.scene.as_ref().is_none_or(|(s, _)| *s != size) {
                    let views = self.renderer.views(std::slice::from_ref(&cam), env.state.n_env, env.state.n_env, Some(1))?;
                    self.scene = Some((size, views));
                }
                let (_, views) = self.scene.as_mut().unwrap();
                views.set_cameras(self.gpu, &[cam]);
                self.renderer.render(&env.state, views);
                Ok((views.launches[0].image.clone(), PresentOpt::fit(1, 1, size.0, size.1, 1, ww, wh, bgra, self.background)))
            }
            Mode::Cameras => {
                self.renderer.render(&env.state, &self.student);
                let [_, ch, h, w] = self.student.shape;
                let cols = (n as f64).sqrt().ceil() as u32;
                Ok((
                    self.student.launches[0].image.clone(),
                    PresentOpt::fit(n, ch as u32 / 3, w as u32, h as u32, cols, ww, wh, bgra, self.background),
                ))
            }
        }
    }

    fn draw(&mut self) -> Result<()> {
        if self.out.is_none() {
            return Ok(());
        }
        let mode = if self.mode == Mode::Cameras { " | student cameras" } else { "" };
        let title = format!("{}{mode}{}", self.show.status()?, if self.paused { " | paused" } else { "" });
        let (image, opt) = self.render()?;
        if self.frame.as_ref().is_none_or(|f| f.opt != opt) {
            self.frame = Some(Frame::new(self.gpu, opt));
        }
        let frame = self.frame.as_ref().unwrap();
        frame.draw(self.gpu, &image);
        // Our copy goes on the same queue after what CubeCL has queued: submit that first.
        self.gpu.client.flush().map_err(|e| anyhow!("GPU error: {e:?}"))?;
        let pixels = self
            .gpu
            .client
            .get_resource::<cubecl::wgpu::WgpuServer<cubecl::wgpu::AutoCompiler>>(frame.pixels.clone())
            .map_err(|e| anyhow!("the frame's buffer: {e:?}"))?;
        let o = self.out.as_mut().unwrap();
        let texture = match o.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t) => t,
            wgpu::CurrentSurfaceTexture::Suboptimal(t) => {
                // Draw this one; the next frame gets a fresh configuration.
                self.dirty = true;
                t
            }
            wgpu::CurrentSurfaceTexture::Timeout | wgpu::CurrentSurfaceTexture::Occluded | wgpu::CurrentSurfaceTexture::Validation => {
                return Ok(());
            }
            wgpu::CurrentSurfaceTexture::Outdated => {
                o.surface.configure(&self.gpu.raw.device, &o.config);
                self.dirty = true;
                return Ok(());
            }
            wgpu::CurrentSurfaceTexture::Lost => {
                o.surface = self.gpu.raw.instance.create_surface(o.window.clone()).context("cannot remake the lost surface")?;
                o.surface.configure(&self.gpu.raw.device, &o.config);
                self.dirty = true;
                return Ok(());
            }
        };
        if texture.texture.width() != opt.out_width || texture.texture.height() != opt.out_height {
            self.dirty = true; // resized in between: drawn again at the new size
            return Ok(());
        }
        let raw = &self.gpu.raw;
        let r = pixels.resource();
        let mut enc = raw.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("viewer frame") });
        enc.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo {
                buffer: &r.buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: r.offset,
                    bytes_per_row: Some(4 * opt.row),
                    rows_per_image: Some(opt.out_height),
                },
            },
            texture.texture.as_image_copy(),
            wgpu::Extent3d { width: opt.out_width, height: opt.out_height, depth_or_array_layers: 1 },
        );
        raw.queue.submit([enc.finish()]);
        raw.queue.present(texture);
        drop(pixels);
        if title != self.title {
            o.window.set_title(&title);
            self.title = title;
        }
        self.frames += 1;
        if self.frames == 1 {
            self.start_pace();
        }
        Ok(())
    }

    /// `s`: the frame shown, at its image's own size, as frame_<step>_<scene|cameras>.png.
    fn save(&mut self) -> Result<()> {
        let (_, opt) = self.render()?;
        let px = match self.mode {
            Mode::Scene => self.scene.as_ref().unwrap().1.read(self.gpu)?,
            Mode::Cameras => self.student.read(self.gpu)?,
        };
        let (w, h, plane) = (opt.width as usize, opt.height as usize, (opt.width * opt.height) as usize);
        let (n, cams, cols) = (opt.n_view as usize, opt.n_cam as usize, opt.cols as usize);
        // Tile t of the grid is camera t % cams of view t / cams: the present shader's layout.
        let (rgb, tw, th) =
            tile_rgb8(n * cams, cols * cams, w, h, 1, |t| &px[(t / cams * 3 * cams + 3 * (t % cams)) * plane..][..3 * plane]);
        std::fs::create_dir_all(&self.shots).with_context(|| format!("cannot create {}", self.shots.display()))?;
        let path = self.shots.join(format!("frame_{:06}_{}.png", self.steps, if self.mode == Mode::Scene { "scene" } else { "cameras" }));
        write_rgb8_png(&path, &rgb, tw, th)?;
        eprintln!("viewer: saved {} (step {})", path.display(), self.steps);
        Ok(())
    }

    fn advance(&mut self, el: &ActiveEventLoop) -> Result<()> {
        let now = Instant::now();
        if !self.paused && !self.show.done() && self.frames > 0 {
            if self.due(now) as f64 > self.steps as f64 + self.rate * MAX_LAG_S {
                self.stalls += 1;
                self.repace(now);
            }
            // Steps due, within a slice of time that keeps the window responsive.
            let until = now + Duration::from_millis(30);
            while self.steps < self.due(Instant::now()) && !self.show.done() && Instant::now() < until {
                self.step()?;
            }
        }
        if self.show.done() {
            self.draw()?;
            el.exit();
            return Ok(());
        }
        let now = Instant::now();
        let behind = self.frames > 0 && !self.paused && self.steps < self.due(now);
        // On schedule (or starved of frames for long), a frame when one is due.
        let starved = now.duration_since(self.last_frame).as_secs_f64() > MAX_LAG_S;
        if self.dirty && now >= self.next_frame && (!behind || starved) {
            if let Some(o) = &self.out {
                o.window.request_redraw();
            }
            self.next_frame = now + Duration::from_secs_f64(1.0 / FPS);
        }
        let next_step = self.pace_origin + Duration::from_secs_f64((self.steps + 1 - self.pace_base) as f64 / self.rate);
        let wake = if self.paused { self.next_frame.max(now + Duration::from_millis(50)) } else { next_step.min(self.next_frame) };
        el.set_control_flow(ControlFlow::WaitUntil(wake));
        Ok(())
    }

    fn fail(&mut self, el: &ActiveEventLoop, e: anyhow::Error) {
        self.error.get_or_insert(e);
        el.exit();
    }
}

impl ApplicationHandler for App<'_> {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.out.is_none()
            && let Err(e) = self.open(el)
        {
            // No window after all: said once, and the caller goes on without the viewer.
            eprintln!("cannot show the viewer ({e:#}): running without it");
            el.exit();
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        let r = match event {
            WindowEvent::CloseRequested => {
                el.exit();
                Ok(())
            }
            WindowEvent::Resized(size) => {
                self.resize(size);
                Ok(())
            }
            WindowEvent::RedrawRequested => {
                self.dirty = false;
                self.last_frame = Instant::now();
                self.draw()
            }
            WindowEvent::ModifiersChanged(m) => {
                self.shift = m.state().shift_key();
                Ok(())
            }
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => self.key(el, &event.logical_key),
            WindowEvent::MouseInput { state, button, .. } => {
                self.drag = (state == ElementState::Pressed).then_some(button);
                Ok(())
            }
            WindowEvent::CursorMoved { position, .. } => {
                if let (Some(b), Some(p)) = (self.drag, self.cursor) {
                    let (dx, dy) = ((position.x - p.x) as f32, (position.y - p.y) as f32);
                    let height = self.scene.as_ref().map_or(1, |((_, h), _)| *h);
                    match b {
                        MouseButton::Right => self.orbit.pan(dx, dy, height),
                        MouseButton::Left if self.shift => self.orbit.pan(dx, dy, height),
                        MouseButton::Left => self.orbit.rotate(dx, dy),
                        _ => {}
                    }
                    self.dirty = true;
                }
                self.cursor = Some(position);
                Ok(())
            }
            WindowEvent::MouseWheel { delta, .. } => {
                self.orbit.zoom(match delta {
                    MouseScrollDelta::LineDelta(_, y) => y,
                    MouseScrollDelta::PixelDelta(p) => p.y as f32 / 40.0,
                });
                self.dirty = true;
                Ok(())
            }
            _ => Ok(()),
        };
        if let Err(e) = r {
            self.fail(el, e);
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        if self.error.is_none()
            && self.out.is_some()
            && let Err(e) = self.advance(el)
        {
            self.fail(el, e);
        }
    }
}
