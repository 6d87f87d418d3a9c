//! Evaluation (docs/eval.md): a trained policy's episode with the box free, then the scripted close
//! and lift (src/task/script.rs), in rounds of environments; what counts as a success and why an
//! episode failed; eval.json; the videos. `grasp-gpu eval` and `view` parse the options and print.
//!
//! - inputs.rs: which log folder, configuration and checkpoint;
//! - policy.rs: the teacher, the student, and the teacher acting on the student's estimate;
//! - episode.rs: the stepper, one control step at a time (the viewer paces it);
//! - report.rs: the success and failure rule, the Wilson interval, eval.json;
//! - recorder.rs: the videos.

pub mod episode;
pub mod inputs;
pub mod policy;
pub mod recorder;
pub mod report;

pub use episode::Evaluation;
pub use inputs::{Inputs, Select, inputs, settle};
pub use policy::Policy;
pub use report::wilson;
