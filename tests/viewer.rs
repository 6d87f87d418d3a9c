//! The viewer under Xvfb: `eval --stage rl` opens a window that shows the scene as our renderer draws
//! it, answers the keys, survives a resize, and ends with the usual summary when `q` is pressed or
//! the window is closed mid-episode. Skipped, with a message, where Xvfb is not installed,
//! except under CI=true (.ci/run installs it), where that fails.
#![cfg(all(unix, not(target_os = "macos")))]

mod common;

use common::{bin, stderr, tmp, trained};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use x11rb::connection::Connection;
use x11rb::protocol::xproto::*;
use x11rb::rust_connection::RustConnection;
use x11rb::{CURRENT_TIME, NONE};

/// A private X server, killed when dropped.
struct Xvfb {
    server: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.server.kill();
        let _ = self.server.wait();
    }
}

fn xvfb() -> Option<Xvfb> {
    if Command::new("Xvfb").arg("-help").stderr(Stdio::null()).status().is_err() {
        common::missing("Xvfb", "apt-get install xvfb");
        return None;
    }
    // A display number no other server here uses: the tests of this process run side by side, each
    // with its own server.
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let free = |n: &u32| !Path::new(&format!("/tmp/.X11-unix/X{n}")).exists() && !Path::new(&format!("/tmp/.X{n}-lock")).exists();
    let n = std::iter::repeat_with(|| 100 + (std::process::id() % 100) * 8 + NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst))
        .take(50)
        .find(free)?;
    let display = format!(":{n}");
    let server = Command::new("Xvfb")
        .args([display.as_str(), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let x = Xvfb { server, display };
    let t0 = Instant::now();
    while !Path::new(&format!("/tmp/.X11-unix/X{n}")).exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "Xvfb did not start");
        std::thread::sleep(Duration::from_millis(100));
    }
    Some(x)
}

/// `eval` in a window on `x`, its output going to files in `logs`.
fn eval_in(x: &Xvfb, logs: &Path) -> Child {
    let out = |name: &str| std::fs::File::create(logs.join(name)).unwrap();
    bin()
        .env("DISPLAY", &x.display)
        .args(["eval", "--stage", "rl", "-B", "4", "--logs"])
        .arg(logs)
        .stdout(out("stdout"))
        .stderr(out("stderr"))
        .spawn()
        .unwrap()
}

struct Screen {
    conn: RustConnection,
    root: Window,
    net_wm_name: Atom,
}

impl Screen {
    fn open(x: &Xvfb) -> Self {
        let (conn, screen) = x11rb::connect(Some(&x.display)).expect("connect to Xvfb");
        let root = conn.setup().roots[screen].root;
        let net_wm_name = conn.intern_atom(false, b"_NET_WM_NAME").unwrap().reply().unwrap().atom;
        Self { conn, root, net_wm_name }
    }

    fn title(&self, w: Window) -> String {
        for name in [self.net_wm_name, AtomEnum::WM_NAME.into()] {
            if let Ok(r) = self.conn.get_property(false, w, name, AtomEnum::ANY, 0, 1024).unwrap().reply()
                && !r.value.is_empty()
            {
                return String::from_utf8_lossy(&r.value).into_owned();
            }
        }
        String::new()
    }

    /// The top-level window whose title starts with `prefix`, waiting for it.
    fn find(&self, prefix: &str, child: &mut Child, logs: &Path) -> Window {
        let t0 = Instant::now();
        loop {
            let tree = self.conn.query_tree(self.root).unwrap().reply().unwrap();
            if let Some(&w) = tree.children.iter().find(|&&w| self.title(w).starts_with(prefix)) {
                return w;
            }
            if let Some(status) = child.try_wait().unwrap() {
                panic!("eval ended ({status}) without a window: {}", log(logs, "stderr"));
            }
            assert!(t0.elapsed() < Duration::from_secs(300), "no window titled {prefix}...");
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Waits until the window's title says `what`, and returns the title.
    fn wait_title(&self, w: Window, what: impl Fn(&str) -> bool) -> String {
        let t0 = Instant::now();
        loop {
            // (Read while the viewer sets it, a title can come back empty.)
            let t = self.title(w);
            if !t.is_empty() && what(&t) {
                return t;
            }
            assert!(t0.elapsed() < Duration::from_secs(120), "title stays {t:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Presses and releases the key that types `keysym`, as the keyboard's mapping says.
    fn key(&self, w: Window, keysym: u32) {
        let setup = self.conn.setup();
        let (min, max) = (setup.min_keycode, setup.max_keycode);
        let map = self.conn.get_keyboard_mapping(min, max - min + 1).unwrap().reply().unwrap();
        let per = map.keysyms_per_keycode as usize;
        let code =
            (0..=(max - min) as usize).find(|&i| map.keysyms[i * per] == keysym).map(|i| min + i as u8).expect("a keycode for the keysym");
        self.conn.set_input_focus(InputFocus::POINTER_ROOT, w, CURRENT_TIME).unwrap();
        for kind in [KEY_PRESS_EVENT, KEY_RELEASE_EVENT] {
            let e = KeyPressEvent {
                response_type: kind,
                detail: code,
                sequence: 0,
                time: CURRENT_TIME,
                root: self.root,
                event: w,
                child: NONE,
                root_x: 10,
                root_y: 10,
                event_x: 10,
                event_y: 10,
                state: KeyButMask::default(),
                same_screen: true,
            };
            self.conn.send_event(true, w, EventMask::KEY_PRESS | EventMask::KEY_RELEASE, e).unwrap();
        }
        self.conn.flush().unwrap();
    }

    /// Drags the mouse with `button` held from the window's centre by (dx, dy) pixels in steps, as
    /// a person does (XTEST: real input events), or turns the wheel (buttons 4, 5) once.
    fn drag(&self, w: Window, button: u8, dx: i16, dy: i16) {
        use x11rb::protocol::xtest::ConnectionExt as _;
        let g = self.conn.get_geometry(w).unwrap().reply().unwrap();
        let (x0, y0) = (g.x + g.width as i16 / 2, g.y + g.height as i16 / 2);
        let fake = |kind: u8, detail: u8, x: i16, y: i16| {
            self.conn.xtest_fake_input(kind, detail, CURRENT_TIME, self.root, x, y, 0).unwrap();
            self.conn.flush().unwrap();
            std::thread::sleep(Duration::from_millis(30));
        };
        fake(MOTION_NOTIFY_EVENT, 0, x0, y0);
        fake(BUTTON_PRESS_EVENT, button, 0, 0);
        for k in 1..=10 {
            fake(MOTION_NOTIFY_EVENT, 0, x0 + dx * k / 10, y0 + dy * k / 10);
        }
        fake(BUTTON_RELEASE_EVENT, button, 0, 0);
    }

    /// What the window shows: (width, height, RGB bytes).
    fn picture(&self, w: Window) -> (u32, u32, Vec<u8>) {
        let g = self.conn.get_geometry(w).unwrap().reply().unwrap();
        let img = self.conn.get_image(ImageFormat::Z_PIXMAP, w, 0, 0, g.width, g.height, !0).unwrap().reply().unwrap();
        assert_eq!(img.data.len(), 4 * g.width as usize * g.height as usize, "a 24-bit screen has 4 bytes a pixel");
        // Little-endian 32-bit pixels: blue, green, red, unused.
        (g.width as u32, g.height as u32, img.data.chunks(4).flat_map(|p| [p[2], p[1], p[0]]).collect())
    }

    /// Asks the window to close, as a window manager's close button does.
    fn close(&self, w: Window) {
        let atom = |n: &[u8]| self.conn.intern_atom(false, n).unwrap().reply().unwrap().atom;
        let e = ClientMessageEvent::new(32, w, atom(b"WM_PROTOCOLS"), [atom(b"WM_DELETE_WINDOW"), CURRENT_TIME, 0, 0, 0]);
        self.conn.send_event(false, w, EventMask::NO_EVENT, e).unwrap();
        self.conn.flush().unwrap();
    }
}

fn log(logs: &Path, name: &str) -> String {
    std::fs::read_to_string(logs.join(name)).unwrap_or_default()
}

/// The step the title shows ("... | step 123/750 | ...").
fn step_of(title: &str) -> usize {
    let s = title.split(" | ").find_map(|p| p.strip_prefix("step ")).unwrap_or_else(|| panic!("no step in {title:?}"));
    s.split('/').next().unwrap().parse().unwrap()
}

fn read_png(p: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn wait_exit(child: &mut Child, within: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > within {
            let _ = child.kill();
            panic!("eval did not end within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

const SPACE: u32 = 0x20;
const PERIOD: u32 = 0x2e;
const Q: u32 = 0x71;
const S: u32 = 0x73;
const C: u32 = 0x63;

/// The PNG `s` writes, once it is there.
fn saved(png: &Path, logs: &Path) -> (u32, u32, Vec<u8>) {
    let t0 = Instant::now();
    while !png.is_file() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no {}: {}", png.display(), log(logs, "stderr"));
        std::thread::sleep(Duration::from_millis(100));
    }
    // Written in full by then: the viewer says so after the file is closed.
    let t0 = Instant::now();
    while !log(logs, "stderr").contains(&format!("saved {}", png.display())) {
        assert!(t0.elapsed() < Duration::from_secs(30));
        std::thread::sleep(Duration::from_millis(50));
    }
    read_png(png)
}

/// A trained teacher's `eval` in a window on a private X server. (Fields drop in order: the
/// connection before its server.)
struct Run {
    child: Child,
    scr: Screen,
    w: Window,
    logs: PathBuf,
    dir: PathBuf,
    _x: Xvfb,
}

fn eval_window(name: &str) -> Option<Run> {
    let x = xvfb()?;
    let logs = tmp("viewer", name);
    let dir = trained(&logs);
    let mut child = eval_in(&x, &logs);
    let scr = Screen::open(&x);
    let w = scr.find("grasp-gpu eval rl", &mut child, &logs);
    Some(Run { child, scr, w, logs, dir, _x: x })
}

#[test]
fn eval_shows_the_scene_live_and_ends_with_its_summary() {
    let Some(Run { mut child, scr, w, logs, dir, _x }) = eval_window("q") else { return };
    // It runs: the title's step advances, in the policy's phase.
    let t = scr.wait_title(w, |t| t.contains("| policy |") && step_of(t) >= 10);
    assert!(t.contains("lifted 0/4"), "{t}");

    // Paused, the title says so and the step stands still; `.` steps once.
    scr.key(w, SPACE);
    let paused = scr.wait_title(w, |t| t.ends_with("| paused"));
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(step_of(&scr.wait_title(w, |_| true)), step_of(&paused), "paused: no steps");
    scr.key(w, PERIOD);
    let stepped = scr.wait_title(w, |t| step_of(t) == step_of(&paused) + 1);
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(scr.wait_title(w, |_| true), stepped, "one step for one `.`");

    // The window shows the renderer's image of this step: `s` writes it, as the renderer drew it.
    scr.key(w, S);
    let (pw, ph, want) = saved(&dir.join(format!("frame_{:06}_scene.png", step_of(&stepped))), &logs);
    let (ww, wh, got) = scr.picture(w);
    assert_eq!((ww, wh), (pw, ph), "the window opens at the scene camera's size (config render.scene_camera)");
    let off = want.iter().zip(&got).filter(|(a, b)| a != b).count();
    assert!(off == 0, "{off} of {} bytes differ between the window and the renderer's image", want.len());
    // ... and that image is the scene: the ground's two checker colours and the red box.
    let px: Vec<&[u8]> = got.chunks(3).collect();
    let red = px.iter().filter(|p| p[0] > 120 && p[1] < 40 && p[2] < 40).count();
    assert!(red > 50, "the box shows ({red} red pixels)");
    let mut colours: Vec<&[u8]> = px.clone();
    colours.sort();
    colours.dedup();
    assert!(colours.len() > 20, "a scene, not a flat fill ({} colours)", colours.len());

    // The mouse moves the camera, paused or not: a drag orbits, the wheel zooms, a right drag pans.
    let mut before = got.clone();
    for (button, dx, dy) in [(1u8, 150i16, 40i16), (4, 0, 0), (3, 120, 0)] {
        scr.drag(w, button, dx, dy);
        std::thread::sleep(Duration::from_millis(700));
        let (_, _, now) = scr.picture(w);
        let changed = now.iter().zip(&before).filter(|(a, b)| a != b).count();
        assert!(changed > now.len() / 20, "button {button}: the view moved ({changed} bytes changed)");
        before = now;
    }

    // `c`: the student's two views of each environment, tiled, enlarged to the window (nearest
    // pixel, centred), as the renderer drew them.
    scr.key(w, C);
    scr.wait_title(w, |t| t.contains("| student cameras"));
    scr.key(w, S);
    let (tw, th, tiles) = saved(&dir.join(format!("frame_{:06}_cameras.png", step_of(&stepped))), &logs);
    assert_eq!((tw, th), (2 * 2 * 64, 2 * 64), "4 environments on 2 columns, left and right 64 x 64 each");
    let (_, _, got) = scr.picture(w);
    let scale = (ww as f32 / tw as f32).min(wh as f32 / th as f32);
    let (x0, y0) = (0.5 * (ww as f32 - tw as f32 * scale), 0.5 * (wh as f32 - th as f32 * scale));
    let mut compared = 0;
    for y in 0..wh as usize {
        for x in 0..ww as usize {
            let (mx, my) = (((x as f32 + 0.5 - x0) / scale).floor(), ((y as f32 + 0.5 - y0) / scale).floor());
            if mx >= 0.0 && my >= 0.0 && (mx as u32) < tw && (my as u32) < th {
                let at = 3 * (my as usize * tw as usize + mx as usize);
                assert_eq!(&got[3 * (y * ww as usize + x)..][..3], &tiles[at..at + 3], "window pixel ({x}, {y})");
                compared += 1;
            }
        }
    }
    assert!(compared > (ww * wh) as usize / 3, "the tiles fill the window ({compared} pixels)");
    scr.key(w, C);
    scr.wait_title(w, |t| !t.contains("| student cameras"));

    // A resize keeps it drawing (the surface is reconfigured), then it runs on.
    scr.conn.configure_window(w, &ConfigureWindowAux::new().width(800).height(500)).unwrap();
    scr.conn.flush().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    scr.key(w, PERIOD);
    scr.wait_title(w, |t| step_of(t) == step_of(&stepped) + 1);
    let (ww, wh, big) = scr.picture(w);
    assert_eq!((ww, wh), (800, 500));
    assert!(big.chunks(3).filter(|p| p[0] > 120 && p[1] < 40 && p[2] < 40).count() > 50, "the resized window shows the scene");
    scr.key(w, SPACE);
    scr.wait_title(w, |t| !t.ends_with("| paused") && step_of(t) > step_of(&stepped) + 5);

    // `q` ends the viewer; the evaluation finishes without it and prints its summary.
    scr.key(w, Q);
    let status = wait_exit(&mut child, Duration::from_secs(300));
    let (out, err) = (log(&logs, "stdout"), log(&logs, "stderr"));
    assert!(status.success(), "{err}");
    assert!(out.contains("boxes") && out.contains("/4 boxes"), "the summary: {out}");
    assert!(err.contains("viewer: ") && err.contains("real time"), "{err}");
    assert!(err.contains("viewer closed at step"), "{err}");
    assert!(dir.join("eval.json").is_file());
}

#[test]
fn closing_the_window_mid_episode_keeps_the_summary() {
    let Some(Run { mut child, scr, w, logs, dir, _x }) = eval_window("close") else { return };
    scr.wait_title(w, |t| step_of(t) >= 5);
    scr.close(w);
    let status = wait_exit(&mut child, Duration::from_secs(300));
    let (out, err) = (log(&logs, "stdout"), log(&logs, "stderr"));
    assert!(status.success(), "{err}");
    assert!(out.contains("/4 boxes"), "the summary: {out}");
    assert!(err.contains("viewer closed at step"), "{err}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(report["num_envs"], 4);
}

#[test]
fn view_runs_the_teacher_until_q() {
    let Some(x) = xvfb() else { return };
    let logs = tmp("viewer", "view");
    trained(&logs);
    let out = |name: &str| std::fs::File::create(logs.join(name)).unwrap();
    let mut child = bin()
        .env("DISPLAY", &x.display)
        .args(["view", "--policy", "rl", "-B", "2", "--speed", "2", "--logs"])
        .arg(&logs)
        .stdout(out("stdout"))
        .stderr(out("stderr"))
        .spawn()
        .unwrap();
    let scr = Screen::open(&x);
    let w = scr.find("grasp-gpu view rl", &mut child, &logs);
    scr.wait_title(w, |t| step_of(t) >= 20);
    scr.key(w, 0x72); // r: a new episode; the run goes on
    let t = step_of(&scr.wait_title(w, |_| true));
    scr.wait_title(w, |s| step_of(s) > t + 10);
    scr.key(w, Q);
    let status = wait_exit(&mut child, Duration::from_secs(60));
    assert!(status.success(), "{}", log(&logs, "stderr"));
    assert!(log(&logs, "stderr").contains("real time"), "{}", log(&logs, "stderr"));
}

#[test]
fn without_a_display_eval_runs_headless_and_view_refuses() {
    let logs = tmp("viewer", "none");
    trained(&logs);
    let o = bin().args(["eval", "--stage", "rl", "-B", "2", "--logs"]).arg(&logs).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert_eq!(err.matches("no display").count(), 1, "said once: {err}");
    let o = bin().args(["eval", "--stage", "rl", "-B", "2", "--headless", "--logs"]).arg(&logs).output().unwrap();
    assert!(o.status.success() && !stderr(&o).contains("display"), "--headless says nothing: {}", stderr(&o));
    let o = bin().args(["view"]).output().unwrap();
    common::rejected(&o, "view without a display", "no display");
    let o = bin().args(["eval", "--stage", "rl", "--speed", "0", "--logs"]).arg(&logs).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
