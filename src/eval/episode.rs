//! The stepper: every environment's policy episode, then the script, one control step at a time, so
//! that the viewer can pace it (headless, it simply runs to the end); `--episodes` repeats it in
//! rounds of the same environments, each round on the boxes the next reset draws.

use super::policy::Policy;
use super::recorder::Recorder;
use super::report::{self, EnvReport};
use crate::config::Config;
use crate::rl::Stage;
use crate::rl::env::VecEnv;
use crate::task::grasp::{GraspEnv, with_box};
use crate::task::script::{Phase, Script, Snapshot, snapshot};
use anyhow::Result;
use burn::tensor::{Device, Tensor, TensorData};
use std::time::Instant;

/// An evaluation in progress.
pub struct Evaluation {
    pub stage: Stage,
    pub env: GraspEnv,
    pub policy: Policy,
    nn: Device,
    pub script: Script,
    pub recorder: Option<Recorder>,
    pub policy_steps: usize,
    /// Control steps of a round: the policy's, then the script's.
    pub total: usize,
    /// Control steps done this round.
    pub k: usize,
    obs: Tensor<2>,
    /// With --box-error: added to the box pose (n, 7) the teacher observes.
    box_offset: Option<Tensor<2>>,
    /// Every environment after reset, and at the end of each phase so far.
    start: Vec<Snapshot>,
    ends: Vec<Vec<Snapshot>>,
    reached: Vec<[f32; 7]>,
    /// The student's: Policy::act's box estimate (n x 7) and its error (n) at the policy's last step.
    seen: Option<(Vec<f32>, Vec<f32>)>,
    pub bar: indicatif::ProgressBar,
    pub t0: Instant,
}

impl Evaluation {
    /// Before the first round (`begin` starts it); `bar` counts a round's control steps.
    pub fn new(
        stage: Stage,
        env: GraspEnv,
        policy: Policy,
        nn: Device,
        cfg: &Config,
        recorder: Option<Recorder>,
        bar: indicatif::ProgressBar,
    ) -> Self {
        let policy_steps = cfg.task.max_len(cfg.sim.dt) as usize;
        let obs = Tensor::zeros([1, 1], &env.sim.gpu.device);
        Self {
            stage,
            env,
            policy,
            nn,
            script: Script::new(&cfg.eval),
            recorder,
            policy_steps,
            total: policy_steps + cfg.eval.script_steps,
            k: 0,
            obs,
            box_offset: None,
            start: vec![],
            ends: vec![],
            reached: vec![],
            seen: None,
            bar,
            t0: Instant::now(),
        }
    }

    /// From the next round on, the box the teacher observes is this far (m, x and y per
    /// environment) from where it is (--box-error).
    pub fn offset_boxes(&mut self, offsets: Option<&[[f32; 2]]>) {
        self.box_offset = offsets.map(|d| {
            let rows: Vec<f32> = d.iter().flat_map(|&[x, y]| [x, y, 0.0, 0.0, 0.0, 0.0, 0.0]).collect();
            Tensor::<2>::from_data(TensorData::new(rows, [d.len(), 7]), &self.env.sim.gpu.device)
        });
    }

    /// Resets every environment and starts a round at step 0.
    pub fn begin(&mut self) -> Result<()> {
        self.obs = self.env.reset(false)?.policy()?;
        self.policy.restart();
        self.start = snapshot(&self.env.sim, &self.env.state, &self.env.opt)?;
        self.ends.clear();
        self.k = 0;
        self.bar.set_position(0);
        self.bar.set_prefix(Phase::Policy.name());
        Ok(())
    }

    pub fn phase(&self) -> Phase {
        match self.k.checked_sub(self.policy_steps) {
            None => Phase::Policy,
            Some(j) => self.script.phase(j.min(self.script.cfg.script_steps - 1)),
        }
    }

    /// Off a terminal the bar is hidden: one line per phase instead.
    fn phase_done(&self, phase: Phase) {
        if self.bar.is_hidden() {
            eprintln!("{} done: {}/{} steps, {:.1} s", phase.name(), self.k + 1, self.total, self.t0.elapsed().as_secs_f64());
        }
    }

    fn snapshot(&self) -> Result<Vec<Snapshot>> {
        snapshot(&self.env.sim, &self.env.state, &self.env.opt)
    }

    pub fn step_once(&mut self) -> Result<()> {
        let k = self.k;
        if let Some(r) = self.recorder.as_mut() {
            r.frame(&self.env, k)?;
        }
        if k < self.policy_steps {
            let obs = match &self.box_offset {
                Some(d) => with_box(self.obs.clone(), self.obs.clone().narrow(1, 7, 7) + d.clone()),
                None => self.obs.clone(),
            };
            let (action, seen) = self.policy.act(&self.env, obs, &self.nn);
            let gpu = self.env.sim.gpu;
            self.obs = self.env.step(action.to_device(&gpu.device))?.obs.policy()?;
            if k + 1 == self.policy_steps {
                let read = |t: TensorData| t.try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("{e:?}"));
                self.seen = seen.map(|(at, off)| Ok::<_, anyhow::Error>((read(at.into_data())?, read(off.into_data())?))).transpose()?;
                self.ends.push(self.snapshot()?);
                self.reached = self.ends[0].iter().map(|s| s.hand).collect();
                self.phase_done(Phase::Policy);
            }
        } else {
            let j = k - self.policy_steps;
            let phase = self.script.phase(j);
            self.bar.set_prefix(phase.name());
            self.script.step(&self.env.sim, &self.env.state, &self.reached, j);
            if j + 1 == self.script.cfg.script_steps || self.script.phase(j + 1) != phase {
                self.ends.push(self.snapshot()?);
                self.phase_done(phase);
            }
        }
        self.k += 1;
        self.bar.inc(1);
        Ok(())
    }

    /// The rest of the round, then each environment's episode; `offsets` are its --box-error offsets.
    pub fn finish_round(&mut self, offsets: Option<&[[f32; 2]]>) -> Result<Vec<EnvReport>> {
        while self.k < self.total {
            self.step_once()?;
        }
        let seen = |i: usize| self.seen.as_ref().map(|(at, off)| (std::array::from_fn(|k| at[7 * i + k]), off[i]));
        let ends = |i: usize| std::array::from_fn(|p| &self.ends[p][i]);
        Ok((0..self.env.state.n_env)
            .map(|i| report::episode(&self.script, &self.start[i], ends(i), seen(i), offsets.map(|d| d[i])))
            .collect())
    }

    /// Boxes lifted so far: none before the lift phase, the boxes up during it, then the result.
    pub fn lifted(&self) -> Result<usize> {
        let count = |at: &[Snapshot]| self.start.iter().zip(at).filter(|(s0, s)| self.script.lifted(s0.box_pose[2], s)).count();
        Ok(match self.ends.get(2) {
            Some(end_of_lift) => count(end_of_lift),
            None if self.phase() == Phase::Lift => count(&self.snapshot()?),
            None => 0,
        })
    }
}

impl crate::viewer::Show for Evaluation {
    fn env(&self) -> &GraspEnv {
        &self.env
    }

    fn step(&mut self) -> Result<()> {
        self.step_once()
    }

    fn done(&self) -> bool {
        self.k == self.total
    }

    fn restart(&mut self) -> Result<bool> {
        if self.recorder.is_some() {
            eprintln!("viewer: no restart while --record writes the videos");
            return Ok(false);
        }
        self.begin()?;
        Ok(true)
    }

    fn status(&self) -> Result<String> {
        Ok(format!(
            "grasp-gpu eval {} | {} | step {}/{} | lifted {}/{}",
            self.stage.name(),
            self.phase().name(),
            self.k,
            self.total,
            self.lifted()?,
            self.env.state.n_env
        ))
    }
}

/// Per episode, the box's offset (m, x and y) at distance `r` in a direction drawn from `seed`.
pub fn box_offsets(seed: u32, n: usize, r: f64) -> Vec<[f32; 2]> {
    (0..n as u32)
        .map(|i| {
            let a = std::f32::consts::TAU * crate::twin::rng::rand01(seed, i, 0xB0E5);
            [r as f32 * a.cos(), r as f32 * a.sin()]
        })
        .collect()
}
