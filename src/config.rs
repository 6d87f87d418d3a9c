//! One typed configuration, TOML in and out. Defaults are the reference recipe (shared/SPEC.md), so an
//! empty file, or no file, gives the reference run.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The default configuration file, relative to the crate root.
pub const DEFAULT_CONFIG: &str = "configs/grasp.toml";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub robot: RobotConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF of the arm; relative paths resolve against the working directory, then the crate root.
    pub urdf: PathBuf,
    /// Rotor inertia added to every joint's diagonal of the mass matrix (kg m^2 or kg).
    pub armature: f32,
    /// Viscous joint damping on every joint (N m s/rad or N s/m).
    pub damping: f32,
    /// End-effector link (IK target, Jacobian).
    pub hand: String,
    pub left_finger: String,
    pub right_finger: String,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            urdf: PathBuf::from("assets/franka_panda.urdf"),
            armature: 0.1,
            damping: 1.0,
            hand: "hand".into(),
            left_finger: "left_finger".into(),
            right_finger: "right_finger".into(),
        }
    }
}

impl Config {
    /// Reads a TOML file; unknown keys are errors (a typo must not silently fall back to a default).
    pub fn load(path: &Path) -> Result<Self> {
        let path = resolve(path)?;
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        Self::from_toml(&text).with_context(|| format!("invalid config {}", path.display()))
    }

    pub fn from_toml(text: &str) -> Result<Self> {
        Ok(toml::from_str(text)?)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a Config always serialises")
    }
}

/// A relative path as the user means it: against the working directory first, then against the crate
/// root (so `grasp-gpu` finds its assets and configs when run from anywhere inside a checkout).
pub fn resolve(path: &Path) -> Result<PathBuf> {
    if path.is_absolute() || path.exists() {
        return Ok(path.to_path_buf());
    }
    let in_crate = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if in_crate.exists() {
        return Ok(in_crate);
    }
    bail!("file not found: {} (looked in the working directory and in {})", path.display(), env!("CARGO_MANIFEST_DIR"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_file_equals_built_in_defaults() {
        assert_eq!(Config::load(Path::new(DEFAULT_CONFIG)).unwrap(), Config::default());
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = Config::default();
        c.robot.damping = 2.5;
        assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn unknown_key_is_an_error() {
        let err = Config::from_toml("[robot]\ndampng = 1.0\n").unwrap_err();
        assert!(format!("{err:#}").contains("dampng"), "{err:#}");
    }
}
