//! `grasp-gpu trace --input IN.json --output OUT.json`: runs configurations through the engine and
//! writes what a comparison with another simulator needs; the format, a public contract, is
//! src/trace.rs's.

use crate::config::Config;
use crate::sim::Sim;
use crate::trace::{parse, trace};
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
#[command(after_long_help = FORMAT)]
pub struct Args {
    /// Input JSON (the format: `grasp-gpu trace --help`).
    #[arg(long, short)]
    pub input: PathBuf,
    /// Output JSON; written only when the whole trace succeeded.
    #[arg(long, short)]
    pub output: PathBuf,
}

const FORMAT: &str = "\
IN  = {\"envs\": [{\"qpos\": [9], \"qvel\": [9]?, \"box_pos\": [3]?, \"box_quat\": [4]?, \"box_free\": false?,
                 \"box_size\": [3]?, \"box_mass\": kg?, \"ctrl\": [[9], ...]?}, ...]}
OUT = {\"envs\": [{\"hand_jacobian\": [[9] x 6, linear rows first],
                 \"steps\": [{\"qpos\": [9], \"qvel\": [9], \"links\": {NAME: {\"pos\": [3], \"quat\": [4]}}}, ...]}, ...]}
NAME: hand, left_finger, right_finger, box (its centre). steps[0] is the initial state, then one entry
per ctrl row (the PD joint targets of one control step). The box is fixed unless box_free (a free body
on the ground); contacts as the config's sim.contacts; box_size (full extents) defaults to the config's, box_mass to its density x volume.
Metres, radians, kilograms, quaternions (w, x, y, z).";

pub fn run(cfg: &Config, args: &Args) -> Result<()> {
    let text = std::fs::read_to_string(&args.input)
        .with_context(|| format!("cannot read {}", args.input.display()))
        .map_err(crate::config::InputError::wrap)?;
    let sim = Sim::new(cfg)?;
    let (nq, nv) = (sim.model.nq, sim.model.nv);
    let envs = parse(&text, nq, nv)
        .with_context(|| format!("invalid trace input {}", args.input.display()))
        .map_err(crate::config::InputError::wrap)?;
    let out = trace(&sim, &cfg.task, &envs)?;
    let tmp = args.output.with_extension("json.partial");
    std::fs::write(&tmp, serde_json::to_string(&out)?).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &args.output).with_context(|| format!("cannot write {}", args.output.display()))?;
    eprintln!("trace: {} envs -> {}", envs.len(), args.output.display());
    Ok(())
}
