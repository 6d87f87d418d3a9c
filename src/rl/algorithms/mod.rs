//! The learning algorithms: PPO for the teacher, behaviour cloning for the student, and the
//! optimiser pieces they share.

pub mod bc;
pub mod optim;
pub mod ppo;

pub use bc::Bc;
pub use ppo::Ppo;
