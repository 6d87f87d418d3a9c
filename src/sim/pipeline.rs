//! The order of the stages. `forward` is what every later step starts from: poses, then the
//! Jacobian the IK needs. A fixed list of dispatches, no readback.

use super::{Sim, State};

impl Sim {
    pub fn forward(&self, s: &State) {
        self.kinematics(s);
        self.hand_jacobian(s);
    }
}
