//! What an evaluation reports: each episode's success or failure by the rule below, the success
//! rate's interval, and eval.json (docs/eval.md; a public format, extended compatibly).

use crate::task::script::{Script, Snapshot, between};
use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;

/// A "pose" failure: the policy's episode moved the box by more than this (m) ...
pub const MOVED_M: f32 = 0.01;
/// ... or turned it by more than this (degrees), or ended without the box between the open fingers.
pub const TURNED_DEG: f32 = 10.0;
/// A "grasp" failure: the box rose less than this (m) by the end of the lift. Otherwise an episode
/// that did not lift (`Script::lifted`) is a "slip": it rose, but not high enough or not between the
/// fingers at the end of the lift.
pub const ROSE_M: f32 = 0.02;

/// eval.json (documented in docs/eval.md; keep it compatible).
#[derive(Serialize)]
pub struct Report {
    pub format: u32,
    pub stage: &'static str,
    pub checkpoint: String,
    pub seed: u32,
    pub num_envs: usize,
    /// Episodes evaluated (envs holds one entry each): rounds of num_envs environments.
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// The success rate's 95% Wilson score interval, [low, high].
    pub success_interval: [f64; 2],
    pub policy_steps: usize,
    pub script_steps: usize,
    pub nonfinite_resets: u32,
    pub wall_time_s: f64,
    /// --box-error (m): how far the teacher observed each box from where it was.
    pub box_error: f64,
    /// With --teacher: the teacher that acted on the student's estimate of the box.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub teacher: Option<String>,
    pub envs: Vec<EnvReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub videos: Option<VideoReport>,
    /// The student only: "average" (the moving average of its weights) or "trained".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<&'static str>,
}

#[derive(Serialize)]
pub struct EnvReport {
    /// The box's pose after reset (m, quaternion w x y z).
    pub box_start: [f32; 7],
    /// The box centre's height at the end of each phase (m).
    pub box_height: PhaseHeights,
    /// How far the policy moved the box (m) and turned it (degrees) during its episode.
    pub box_moved: f32,
    pub box_turned_deg: f32,
    /// The reward's keypoint distance at the end of the policy's episode (m, summed over 7 points).
    pub keypoint_distance: f32,
    /// The hand pose the policy reached (the close phase's target).
    pub hand_reached: [f32; 7],
    /// The joint positions there (nq: the Panda's 7 arm joints, then its 2 fingers; rad, m): which
    /// joint a stalled arm stopped at.
    pub joints_reached: Vec<f32>,
    /// Box centre height at the end of the lift phase above its start (m).
    pub lift: f32,
    pub success: bool,
    /// null, or why it failed (`failure`): "pose", "grasp" or "slip".
    pub failure: Option<&'static str>,
    /// The student only: where its pose head placed the box at the policy's last step (position, m,
    /// and quaternion; `StudentOut::box_estimate`), and how far (m) that was from the box's centre.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_seen: Option<[f32; 7]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_seen_error: Option<f32>,
    /// With --box-error: where the teacher observed the box, from where it was (m, x and y).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_offset: Option<[f32; 2]>,
}

#[derive(Serialize)]
pub struct PhaseHeights {
    pub policy: f32,
    pub close: f32,
    pub lift: f32,
    pub carry: f32,
    pub home: f32,
}

#[derive(Serialize)]
pub struct VideoReport {
    pub scene: String,
    pub left: String,
    pub right: String,
    pub fps: f32,
    pub frames: u64,
    /// The scene camera's image at the end of the lift phase as a PNG, and its frame in the video.
    pub still: String,
    pub still_frame: u64,
}

/// Why an episode failed (None: it lifted the box): from its box at reset (`s0`), at the end of the
/// policy's episode (`pol`) and at the end of the lift (`lift`).
pub fn failure(script: &Script, s0: &Snapshot, pol: &Snapshot, lift: &Snapshot) -> Option<&'static str> {
    let (moved, turned) = (moved(s0, pol), turned_deg(&pol.box_pose[3..], &s0.box_pose[3..]));
    let straddled = between([pol.box_pose[0], pol.box_pose[1], pol.box_pose[2]], pol.pads, script.cfg.success_radius);
    match () {
        _ if script.lifted(s0.box_pose[2], lift) => None,
        _ if moved > MOVED_M || turned > TURNED_DEG || !straddled => Some("pose"),
        _ if lift.box_pose[2] - s0.box_pose[2] < ROSE_M => Some("grasp"),
        _ => Some("slip"),
    }
}

/// How far (m) the box's centre moved from `a` to `b`.
fn moved(a: &Snapshot, b: &Snapshot) -> f32 {
    (0..3).map(|k| (b.box_pose[k] - a.box_pose[k]).powi(2)).sum::<f32>().sqrt()
}

/// One episode's entry of eval.json: `ends` holds the snapshot at the end of each phase (policy,
/// close, lift, carry, home); `seen` the student's estimate of the box and its error, `offset` the
/// --box-error offset.
pub fn episode(script: &Script, s0: &Snapshot, ends: [&Snapshot; 5], seen: Option<([f32; 7], f32)>, offset: Option<[f32; 2]>) -> EnvReport {
    let (pol, lift) = (ends[0], ends[2]);
    let failure = failure(script, s0, pol, lift);
    let z = |p: usize| ends[p].box_pose[2];
    EnvReport {
        box_start: s0.box_pose,
        box_height: PhaseHeights { policy: z(0), close: z(1), lift: z(2), carry: z(3), home: z(4) },
        box_moved: moved(s0, pol),
        box_turned_deg: turned_deg(&pol.box_pose[3..], &s0.box_pose[3..]),
        keypoint_distance: pol.keypoint_distance,
        hand_reached: pol.hand,
        joints_reached: pol.qpos.clone(),
        lift: lift.box_pose[2] - s0.box_pose[2],
        success: failure.is_none(),
        failure,
        box_seen: seen.map(|(at, _)| at),
        box_seen_error: seen.map(|(_, off)| off),
        box_offset: offset,
    }
}

/// Writes eval.json through a temporary file, so a crash leaves the previous one whole.
pub fn write(json: &Path, report: &Report) -> Result<()> {
    let tmp = json.with_extension("json.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(report)?).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, json).with_context(|| format!("cannot write {}", json.display()))
}

/// Angle (degrees) between two unit quaternions, whatever their signs.
fn turned_deg(a: &[f32], b: &[f32]) -> f32 {
    use crate::model::pose::quat;
    quat([a[0], a[1], a[2], a[3]]).angle_between(quat([b[0], b[1], b[2], b[3]])).to_degrees()
}

/// The 95% Wilson score interval of a success rate, k of n (n > 0): where the true rate lies,
/// without the normal approximation's overshoot past 0 and 1 at small n or extreme rates.
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    const Z: f64 = 1.959964; // the normal's 97.5% quantile
    let (n, p) = (n as f64, k as f64 / n as f64);
    let centre = (p + Z * Z / (2.0 * n)) / (1.0 + Z * Z / n);
    let half = Z / (1.0 + Z * Z / n) * (p * (1.0 - p) / n + Z * Z / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wilson_interval_matches_known_values() {
        // 85 of 100 is 77 to 91%, 90 of 100 83 to 94%; 450 of 500 87.1 to 92.3%; none of 10 at most
        // 27.75% (the published tables of Wilson's score interval at z = 1.96), all of 10 its mirror
        let close = |k: usize, n: usize, want: [f64; 2], tol: f64| {
            let got = wilson(k, n);
            assert!((got[0] - want[0]).abs() < tol && (got[1] - want[1]).abs() < tol, "{k}/{n}: {got:?}, not {want:?}");
        };
        close(85, 100, [0.7672, 0.9069], 1e-4);
        close(90, 100, [0.8256, 0.9448], 1e-4);
        close(450, 500, [0.8706, 0.9233], 1e-4);
        close(0, 10, [0.0, 0.2775], 1e-4);
        close(10, 10, [0.7225, 1.0], 1e-4);
    }
}
