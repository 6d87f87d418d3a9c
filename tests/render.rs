//! The rasterizer on the GPU: against its CPU twin, the pinhole geometry of the box, depth order, and
//! batched launches.

mod common;

use common::{Rng, random_qpos};
use grasp_gpu::config::Config;
use grasp_gpu::layout::render::Camera;
use grasp_gpu::render::{Renderer, Views, camera};
use grasp_gpu::sim::{Sim, State};
use grasp_gpu::twin;

struct Scene {
    sim: Sim,
    state: State,
    renderer: Renderer,
    cfg: Config,
}

fn scene(n: usize) -> Scene {
    let cfg = Config::default();
    let sim = Sim::new(&cfg).unwrap();
    let state = sim.state(n).unwrap();
    let renderer = Renderer::new(&sim, &cfg).unwrap();
    Scene { sim, state, renderer, cfg }
}

impl Scene {
    /// Sets qpos (n, nq) and box poses (n, 7), refreshes the link poses.
    fn pose(&self, qpos: &[f32], box_pose: &[f32]) {
        self.state.set_qpos(self.sim.gpu, qpos);
        self.sim.gpu.write(&self.state.box_pose, box_pose);
        self.sim.forward(&self.state);
    }

    /// Renders `v` on the GPU (its images first filled with NaN, so an unwritten pixel fails).
    fn gpu(&self, v: &Views) -> Vec<f32> {
        for l in &v.launches {
            self.sim.gpu.write(&l.image, &vec![f32::NAN; l.shape.iter().product()]);
        }
        self.renderer.render(&self.state, v);
        v.read(self.sim.gpu).unwrap()
    }

    /// The same views through the CPU twin, launch by launch.
    fn cpu(&self, v: &Views) -> Vec<f32> {
        let f = self.state.read(self.sim.gpu).unwrap();
        let box_pose: Vec<f32> = self.sim.gpu.read(&self.state.box_pose).unwrap();
        let mut out = Vec::new();
        for l in &v.launches {
            let mut part = vec![f32::NAN; l.shape.iter().product()];
            twin::raster::raster(&l.opt, &v.cams, &self.renderer.tris, &f.xpos, &f.xquat, &box_pose, &mut part);
            out.extend(part);
        }
        out
    }
}

fn random_boxes(n: usize, rng: &mut Rng) -> Vec<f32> {
    (0..n)
        .flat_map(|_| {
            let q = common::random_quat(rng);
            [rng.uniform(0.2, 0.6), rng.uniform(-0.25, 0.25), rng.uniform(0.02, 0.3), q[0], q[1], q[2], q[3]]
        })
        .collect()
}

/// Mean |a - b| and the share of values further apart than 8/255; NaN anywhere fails.
fn image_diff(a: &[f32], b: &[f32]) -> (f32, f32) {
    assert_eq!(a.len(), b.len());
    assert!(a.iter().chain(b).all(|x| x.is_finite()), "a pixel was not written");
    let mean = a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / a.len() as f32;
    let far = a.iter().zip(b).filter(|(x, y)| (*x - *y).abs() > 8.0 / 255.0).count() as f32 / a.len() as f32;
    (mean, far)
}

#[test]
fn gpu_images_match_the_cpu_twin_on_random_states() {
    let n = 48;
    let s = scene(n);
    let mut rng = Rng(5);
    s.pose(&random_qpos(&s.sim.model, n, 6), &random_boxes(n, &mut rng));
    // The student's stereo pair of every environment, and the 640 x 480 scene view (10 x 8 tiles, the
    // last row partial) of 6 environments on a grid.
    for v in [s.renderer.student(n).unwrap(), s.renderer.scene(6).unwrap()] {
        let (gpu, cpu) = (s.gpu(&v), s.cpu(&v));
        let (mean, far) = image_diff(&gpu, &cpu);
        println!("{:?}: mean |gpu - cpu| {mean:.2e}, share beyond 8/255 {far:.2e}", v.shape);
        // Edge pixels where the two round a coverage or a depth test differently.
        assert!(mean < 1.0 / 255.0 && far <= 0.005, "{:?}: mean {mean}, far {far}", v.shape);
        // The Burn tensor over the image buffer holds the same pixels: rendered in place, no copy.
        let t = s.renderer.images(&v);
        assert_eq!((t.len(), t[0].dims()), (1, v.shape));
        assert_eq!(t[0].clone().into_data().try_to_vec::<f32>().unwrap(), gpu);
        // The image is not blank: the arm, the box and the ground all show.
        let distinct: std::collections::BTreeSet<u32> = gpu.iter().map(|x| (x * 255.0).round() as u32).collect();
        assert!(distinct.len() > 20, "{} distinct levels", distinct.len());
    }
}

#[test]
fn launches_split_to_fit_a_binding_give_the_same_image() {
    let n = 7;
    let s = scene(n);
    s.pose(&random_qpos(&s.sim.model, n, 8), &random_boxes(n, &mut Rng(2)));
    let whole = s.renderer.student(n).unwrap();
    // 4 views (2 environments) per launch: 14 views in 4 launches, the last one short.
    let split = s.renderer.views(&s.cfg.render.cameras, n, 1, Some(4)).unwrap();
    assert_eq!((whole.launches.len(), split.launches.len()), (1, 4));
    assert_eq!(split.launches.iter().map(|l| l.shape[0]).collect::<Vec<_>>(), [2, 2, 2, 1]);
    assert_eq!(s.gpu(&whole), s.gpu(&split));
    let tensors = s.renderer.images(&split);
    assert_eq!(tensors.iter().map(|t| t.dims()).collect::<Vec<_>>(), split.launches.iter().map(|l| l.shape).collect::<Vec<_>>());
}

/// Where the pinhole camera puts world point p, in pixel coordinates (pixel centres at k + 0.5).
fn project(cam: &Camera, p: [f32; 3]) -> [f32; 2] {
    let d = twin::math::sub(p, cam.pos);
    let z = twin::math::dot(d, cam.fwd);
    [cam.cx + cam.fx * twin::math::dot(d, cam.right) / z, cam.cy - cam.fy * twin::math::dot(d, cam.up) / z]
}

/// Pixels of a view (3, H, W) that are the box's red, and their centroid (pixel-centre coordinates).
fn red(view: &[f32], w: usize, h: usize) -> (usize, [f64; 2]) {
    let plane = w * h;
    let (mut count, mut sum) = (0, [0.0; 2]);
    for j in 0..plane {
        let (r, g, b) = (view[j], view[plane + j], view[2 * plane + j]);
        if r > 0.2 && r > 2.5 * g && r > 2.5 * b {
            count += 1;
            sum[0] += (j % w) as f64 + 0.5;
            sum[1] += (j / w) as f64 + 0.5;
        }
    }
    (count, sum.map(|x| x / count.max(1) as f64))
}

/// The home pose with the arm turned half a turn about its base: it stands behind the origin, seen
/// from the cameras (at x = 1.25) beyond any box in front of it.
fn arm_turned_away(cfg: &Config) -> Vec<f32> {
    let mut q = cfg.control.default_qpos.clone();
    q[0] = 2.8;
    q
}

#[test]
fn the_box_centre_projects_where_the_pinhole_model_puts_it_and_shrinks_with_distance() {
    // Well inside both views (a box cut by the image border has its centroid pulled inwards); the
    // last three on one line away from both cameras.
    let xs = [0.8f32, 0.65, 0.5, 0.35, 0.2, 0.9, 0.5, 0.1];
    let ys = [0.0f32, 0.06, -0.06, 0.12, -0.15, 0.0, 0.0, 0.0];
    let n = xs.len();
    let s = scene(n);
    let q = arm_turned_away(&s.cfg).repeat(n);
    let lying = [0.0, 1.0, 0.0, 0.0];
    let boxes: Vec<f32> = xs.iter().zip(&ys).flat_map(|(&x, &y)| [x, y, 0.025, lying[0], lying[1], lying[2], lying[3]]).collect();
    s.pose(&q, &boxes);
    let v = s.renderer.student(n).unwrap();
    let img = s.gpu(&v);
    let [_, ch, h, w] = v.shape;
    for (c, cam_cfg) in s.cfg.render.cameras.iter().enumerate() {
        let cam = camera(cam_cfg);
        let mut areas = Vec::new();
        for i in 0..n {
            let view = &img[(i * ch + 3 * c) * h * w..][..3 * h * w];
            let (count, centroid) = red(view, w, h);
            let predicted = project(&cam, [xs[i], ys[i], 0.025]);
            let err = ((centroid[0] - predicted[0] as f64).powi(2) + (centroid[1] - predicted[1] as f64).powi(2)).sqrt();
            println!(
                "camera {c}, box at ({}, {}): {count} px, centroid {centroid:?}, pinhole {predicted:?}, error {err:.2} px",
                xs[i], ys[i]
            );
            assert!(count > 0 && err < 1.0, "camera {c} env {i}: {count} red pixels, error {err} px");
            areas.push(count);
        }
        // The same box further along the line: fewer pixels.
        assert!(areas[5] > areas[6] && areas[6] > areas[7], "camera {c}: {:?} pixels at x = 0.9, 0.5, 0.1", &areas[5..]);
    }
}

#[test]
fn a_link_in_front_of_the_box_hides_it() {
    let s = scene(2);
    let cfg = &s.cfg;
    let home = cfg.control.default_qpos.clone();
    // Where the hand's box-shaped body (0.03 m out along its z) is at home.
    s.pose(&home.repeat(2), &[0.4f32, 0.0, 0.025, 0.0, 1.0, 0.0, 0.0].repeat(2));
    let f = s.state.read(s.sim.gpu).unwrap();
    let hb = s.sim.model.hand * 3;
    let hq = s.sim.model.hand * 4;
    let hand = twin::math::add(
        [f.xpos[hb], f.xpos[hb + 1], f.xpos[hb + 2]],
        twin::math::quat_rotate([f.xquat[hq], f.xquat[hq + 1], f.xquat[hq + 2], f.xquat[hq + 3]], [0.0, 0.0, 0.03]),
    );
    let cam = camera(&cfg.render.cameras[0]);
    let along = |t: f32| twin::math::add(cam.pos, twin::math::scale(twin::math::sub(hand, cam.pos), t));
    let upright = [1.0, 0.0, 0.0, 0.0];
    // env 0: the box on the line of sight, behind the hand; env 1: in front of it.
    let (behind, in_front) = (along(1.2), along(0.75));
    let boxes: Vec<f32> = [behind, in_front].iter().flat_map(|p| p.iter().chain(&upright).copied().collect::<Vec<_>>()).collect();
    s.pose(&home.repeat(2), &boxes);
    let v = s.renderer.student(2).unwrap();
    let img = s.gpu(&v);
    // Control: the box alone (the twin, without the robot's triangles) covers that pixel.
    let alone: Vec<_> = s.renderer.tris.iter().filter(|t| t.body == s.sim.model.n_body() as u32).copied().collect();
    let f = s.state.read(s.sim.gpu).unwrap();
    let box_pose: Vec<f32> = s.sim.gpu.read(&s.state.box_pose).unwrap();
    let mut bare = vec![0.0; img.len()];
    twin::raster::raster(&v.launches[0].opt, &v.cams, &alone, &f.xpos, &f.xquat, &box_pose, &mut bare);
    let [_, ch, h, w] = v.shape;
    let pixel = |img: &[f32], env: usize, p: [f32; 3]| {
        let [x, y] = project(&cam, p).map(|c| c as usize);
        let base = env * ch * h * w + y * w + x;
        [img[base], img[base + h * w], img[base + 2 * h * w]]
    };
    let is_red = |c: [f32; 3]| c[0] > 0.2 && c[0] > 2.5 * c[1] && c[0] > 2.5 * c[2];
    let (hidden, unhidden, front) = (pixel(&img, 0, behind), pixel(&bare, 0, behind), pixel(&img, 1, in_front));
    println!("box centre {behind:?} behind the hand {hand:?}: pixel {hidden:?}, without the robot {unhidden:?}; box in front: {front:?}");
    assert!(!is_red(hidden), "the box shows through the hand: {hidden:?}");
    assert!(is_red(unhidden), "without the robot the box is at that pixel: {unhidden:?}");
    assert!(is_red(front), "the box in front of the hand is hidden: {front:?}");
    let full_px = red(&bare[..3 * h * w], w, h).0;
    let hidden_px = red(&img[..3 * h * w], w, h).0;
    assert!(hidden_px * 2 < full_px, "{hidden_px} red pixels behind the hand, {full_px} in the open");
}

#[test]
fn the_viewers_frame_matches_its_twin_and_the_video_tiles() {
    use grasp_gpu::layout::present::PresentOpt;
    use grasp_gpu::render::image::tile_rgb8;
    use grasp_gpu::viewer::present::Frame;
    let gpu = grasp_gpu::gpu::Gpu::get().unwrap();
    let mut rng = Rng(11);
    // 5 views of 2 cameras of 24 x 16. The rasterizer writes multiples of 1 / 255 (its colours are
    // 8-bit), where the 8-bit roundings of GPU and host agree exactly; values beyond [0, 1] clamp.
    let (w, h, n, cams) = (24u32, 16u32, 5u32, 2u32);
    let image: Vec<f32> = (0..n * 3 * cams * w * h).map(|_| rng.uniform(-20.0, 275.0).round() / 255.0).collect();
    let handle = gpu.upload(&image);
    let layouts = [
        PresentOpt::fit(n, cams, w, h, 3, 144, 32, false, [0.1, 0.2, 0.3]), // 1:1, an empty cell
        PresentOpt::fit(n, cams, w, h, 2, 301, 203, true, [0.5, 0.0, 1.0]), // enlarged 2.1x, letterboxed
        PresentOpt::fit(n, cams, w, h, 5, 90, 70, false, [0.0; 3]),         // shrunk
    ];
    for opt in layouts {
        let frame = Frame::new(gpu, opt);
        frame.draw(gpu, &handle);
        let got: Vec<u32> = gpu.read(&frame.pixels).unwrap();
        let want = twin::present::present(&opt, &image);
        assert_eq!(got.len(), want.len());
        let bad: Vec<(usize, u32, u32)> = (0..got.len()).filter(|&i| got[i] != want[i]).map(|i| (i, got[i], want[i])).take(5).collect();
        assert!(bad.is_empty(), "{opt:?}: (pixel, gpu, twin) {bad:x?}");
    }
    // At 1:1 the frame's bytes are the video's tiles (the PNG and MP4 path), camera t % 2 of view
    // t / 2, empty cells black as there.
    let opt = layouts[0];
    let frame = Frame::new(gpu, opt);
    frame.draw(gpu, &handle);
    let got: Vec<u32> = gpu.read(&frame.pixels).unwrap();
    let plane = (w * h) as usize;
    let (rgb, tw, th) = tile_rgb8(10, 6, w as usize, h as usize, 1, |t| &image[(t / 2 * 6 + 3 * (t % 2)) * plane..][..3 * plane]);
    assert_eq!((tw, th), (144, 32));
    for y in 0..th {
        for x in 0..tw {
            let p = got[y * opt.row as usize + x].to_le_bytes();
            let inside = (y / h as usize) * 3 + x / (2 * w as usize) < n as usize;
            let want = if inside { &rgb[3 * (y * tw + x)..][..3] } else { &[0u8, 0, 0][..] };
            assert_eq!(&p[..3], want, "pixel ({x}, {y})");
        }
    }
}
