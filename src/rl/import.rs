//! Teachers trained elsewhere: the actor of an rsl_rl PyTorch checkpoint (`.pt`) into our
//! `ActorCritic`, through Burn's own PyTorch reader (burn-store), which also transposes the Linear
//! weights (torch stores them (out, in)). Both layouts rsl_rl writes are read:
//!
//! | rsl_rl | actor layers                                        | std                                        |
//! |--------|-----------------------------------------------------|--------------------------------------------|
//! | 2.x    | model_state_dict.actor.{0,2,4,6}.{weight,bias}      | model_state_dict.std                       |
//! | newer  | actor_state_dict.mlp.{0,2,4,6}.{weight,bias}        | actor_state_dict.distribution.std_param    |
//!
//! (the odd indices are the ReLUs of torch's nn.Sequential; the store renumbers them 0, 1, 2, 3). The
//! critic is not read: evaluation and distillation only need the policy.

use super::networks::ActorCritic;
use anyhow::{Result, bail};
use burn::store::{ModuleSnapshot, PytorchStore};
use std::path::Path;

/// Whether `path` names a PyTorch checkpoint (by its extension, .pt or .pth).
pub fn is_pytorch(path: &Path) -> bool {
    matches!(path.extension().and_then(|e| e.to_str()), Some("pt" | "pth"))
}

/// Loads the actor and its std from the rsl_rl checkpoint at `path` into `model`, whose shape (from
/// the configuration) the file must match.
pub fn load_rsl_rl(path: &Path, mut model: ActorCritic) -> Result<ActorCritic> {
    let file = path.display();
    let mut store = PytorchStore::from_file(path)
        .with_key_remapping(r"^(model_state_dict\.actor|actor_state_dict\.mlp)\.(\d+)\.", "actor.layers.${2}.")
        .with_key_remapping(r"^(model_state_dict\.std|actor_state_dict\.distribution\.std_param)$", "std")
        .allow_partial(true)
        .validate(false);
    let result = model
        .load_from(&mut store)
        .map_err(|e| anyhow::anyhow!("{file} is not a readable PyTorch checkpoint: {}", first_line(&e.to_string())))?;
    if !result.errors.is_empty() {
        let errors: Vec<String> = result.errors.iter().map(|e| first_line(&e.to_string())).collect();
        bail!(
            "{file} holds an actor of another architecture than this configuration's {:?} hidden layers: {}",
            model.actor.hidden(),
            errors.join("; ")
        );
    }
    let missing: Vec<&str> = result.missing.iter().map(|(path, _)| path.as_str()).filter(|p| !p.starts_with("critic.")).collect();
    if !missing.is_empty() {
        let found = if result.applied.is_empty() { "none of it".to_string() } else { format!("only {}", result.applied.join(", ")) };
        bail!(
            "{file} is not an rsl_rl checkpoint of this actor (hidden layers {:?}): it lacks {} (found {found}); expected model_state_dict.actor.* and .std (rsl_rl 2.x) or actor_state_dict.mlp.* and .distribution.std_param",
            model.actor.hidden(),
            missing.join(", ")
        );
    }
    Ok(model)
}

fn first_line(s: &str) -> String {
    s.lines().map(str::trim).filter(|l| !l.is_empty()).take(3).collect::<Vec<_>>().join(" ")
}
