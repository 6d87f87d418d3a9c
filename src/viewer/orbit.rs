//! The viewer's camera: the scene camera orbiting its look-at point about the vertical (z), moved by
//! the mouse: drag to orbit, scroll to zoom, right- or shift-drag to pan.

use crate::config::CameraConfig;
use glam::Vec3;

/// Radians of orbit per pixel dragged.
const TURN: f32 = 0.008;
/// Distance factor per scroll line.
const ZOOM: f32 = 0.9;

#[derive(Debug, Clone)]
pub struct Orbit {
    pub target: Vec3,
    pub distance: f32,
    /// Of the camera about the target: azimuth from +x towards +y, elevation above the ground plane.
    pub azimuth: f32,
    pub elevation: f32,
    pub fovy_deg: f32,
}

impl Orbit {
    pub fn new(c: &CameraConfig) -> Self {
        let target = Vec3::from(c.look_at);
        let d = Vec3::from(c.pos) - target;
        let distance = d.length().max(1e-3);
        Self { target, distance, azimuth: d.y.atan2(d.x), elevation: (d.z / distance).clamp(-1.0, 1.0).asin(), fovy_deg: c.fovy_deg }
    }

    /// The camera for an image of `width` x `height` pixels.
    pub fn camera(&self, width: u32, height: u32) -> CameraConfig {
        let (ce, se) = (self.elevation.cos(), self.elevation.sin());
        let pos = self.target + self.distance * Vec3::new(ce * self.azimuth.cos(), ce * self.azimuth.sin(), se);
        CameraConfig { pos: pos.into(), look_at: self.target.into(), up: [0.0, 0.0, 1.0], fovy_deg: self.fovy_deg, width, height }
    }

    /// Dragging by (dx, dy) pixels turns the scene with the mouse.
    pub fn rotate(&mut self, dx: f32, dy: f32) {
        self.azimuth -= dx * TURN;
        // Short of the poles, where the view's up direction would flip.
        self.elevation = (self.elevation + dy * TURN).clamp(-1.55, 1.55);
    }

    /// `lines` scroll lines towards the target (negative: away).
    pub fn zoom(&mut self, lines: f32) {
        self.distance = (self.distance * ZOOM.powf(lines)).clamp(0.05, 100.0);
    }

    /// Moves the target (and the camera with it) so that the scene follows a drag of (dx, dy) pixels
    /// in an image `height` pixels high.
    pub fn pan(&mut self, dx: f32, dy: f32, height: u32) {
        let c = self.camera(1, height);
        let fwd = (self.target - Vec3::from(c.pos)).normalize();
        let right = fwd.cross(Vec3::Z).normalize();
        let up = right.cross(fwd);
        // Metres per pixel at the target's depth.
        let m = 2.0 * self.distance * (0.5 * self.fovy_deg.to_radians()).tan() / height as f32;
        self.target += (up * dy - right * dx) * m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> CameraConfig {
        CameraConfig { pos: [2.5, -1.0, 2.5], look_at: [0.5, -0.3, 0.1], up: [0.0, 0.0, 1.0], fovy_deg: 55.0, width: 640, height: 480 }
    }

    fn close(a: [f32; 3], b: [f32; 3]) -> bool {
        (Vec3::from(a) - Vec3::from(b)).length() < 1e-5
    }

    #[test]
    fn starts_at_the_configured_camera() {
        let c = Orbit::new(&cam()).camera(640, 480);
        assert!(close(c.pos, cam().pos) && close(c.look_at, cam().look_at), "{c:?}");
    }

    #[test]
    fn orbiting_keeps_target_and_distance_zooming_keeps_direction() {
        let mut o = Orbit::new(&cam());
        let (d0, dir0) = (o.distance, (Vec3::from(cam().pos) - o.target).normalize());
        o.rotate(120.0, -40.0);
        let c = o.camera(640, 480);
        assert!(close(c.look_at, cam().look_at));
        assert!(((Vec3::from(c.pos) - o.target).length() - d0).abs() < 1e-5);
        assert!(!close(c.pos, cam().pos));
        o.rotate(1e6, 1e6);
        assert!(o.elevation < 1.56, "clamped short of the pole");
        let mut z = Orbit::new(&cam());
        z.zoom(3.0);
        let p = Vec3::from(z.camera(640, 480).pos) - z.target;
        assert!((p.length() - d0 * 0.729).abs() < 1e-4 && (p.normalize() - dir0).length() < 1e-5);
    }

    #[test]
    fn panning_moves_camera_and_target_alike_in_the_image_plane() {
        let mut o = Orbit::new(&cam());
        let before = o.camera(640, 480);
        o.pan(100.0, 0.0, 480);
        let after = o.camera(640, 480);
        let moved = Vec3::from(after.look_at) - Vec3::from(before.look_at);
        assert!((moved - (Vec3::from(after.pos) - Vec3::from(before.pos))).length() < 1e-5);
        let fwd = (Vec3::from(before.look_at) - Vec3::from(before.pos)).normalize();
        assert!(moved.dot(fwd).abs() < 1e-5 && moved.length() > 0.0, "in the image plane");
        // Dragging right moves the scene right: the camera goes left (-right).
        assert!(moved.dot(fwd.cross(Vec3::Z)) < 0.0);
    }
}
