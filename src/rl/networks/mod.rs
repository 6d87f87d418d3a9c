//! The networks: the teacher's actor and critic, the vision student.

pub mod actor_critic;
pub mod student;

pub use actor_critic::{ActorCritic, Mlp};
pub use student::{Student, StudentOut};
