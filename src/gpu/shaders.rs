//! The shader registry: every stage shader, assembled and validated by build.rs, embedded here.

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));

/// The source of a stage shader by its file stem (`kinematics` for shaders/kinematics.wgsl).
pub fn source(stage: &str) -> &'static str {
    SHADERS
        .iter()
        .find(|(name, _)| *name == stage)
        .map(|(_, src)| *src)
        .unwrap_or_else(|| panic!("no shader stage `{stage}` under shaders/"))
}
