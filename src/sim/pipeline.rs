//! The order of the stages: each entry point is a fixed list of dispatches, with no readback.

use super::{Sim, State};

impl Sim {
    /// Poses, then the hand Jacobian: what observations and the IK read.
    pub fn forward(&self, s: &State) {
        self.kinematics(s);
        self.hand_jacobian(s);
    }

    /// The physics substeps of one control step towards the PD targets in `s.ctrl`: smooth
    /// dynamics, contacts (unless switched off), then limits and contacts solved and the step taken.
    pub fn physics(&self, s: &State) {
        for _ in 0..self.substeps {
            self.dynamics(s);
            if self.contacts {
                self.collide(s);
            }
            self.solve(s);
        }
    }

    /// One control step: `physics`, then `forward`.
    pub fn step(&self, s: &State) {
        self.physics(s);
        self.forward(s);
    }
}
