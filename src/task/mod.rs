//! Tasks: what the robot is asked to do, on top of the engine. One file (and one shader) per task.

pub mod grasp;
pub mod script;
pub mod stereo;
