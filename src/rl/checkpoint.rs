//! Checkpoints: one file holds the networks, the optimizer state, the iteration, the learning rate and
//! the architecture it was made for; written to a temporary file and renamed, so a crash never leaves
//! a half-written checkpoint under the final name. The teacher's are model_<iter>.ckpt, the student's
//! checkpoint_<iter>.ckpt (src/rl/runners/distill.rs), in the same layout.
//!
//! Layout: b"GRASPCK1", then length-prefixed (u64 little-endian) blocks: a JSON header, the
//! networks (Burn's module record bytes), the optimizer (Burn's optimizer record bytes) and, in a
//! student whose networks are a moving average of its weights, the trained weights (a record);
//! then the CRC-32C (u32 little-endian) of all the bytes before it, so that a corrupted file is
//! refused, not loaded with damaged weights (files written before the checksum existed end after
//! the blocks).

use super::algorithms::Ppo;
use super::algorithms::optim::adam;
use super::crc32c::crc32c;
use super::networks::ActorCritic;
use crate::config::{Config, InputError, PpoConfig};
use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"GRASPCK1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub iteration: usize,
    pub learning_rate: f64,
    pub std: Vec<f32>,
    pub num_obs: usize,
    pub num_actions: usize,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
}

pub fn save(path: &Path, ppo: &Ppo, iteration: usize, num_obs: usize, num_actions: usize) -> Result<()> {
    let header = Header {
        iteration,
        learning_rate: ppo.lr,
        std: ppo.model.std.val().into_data().try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("{e:?}"))?,
        num_obs,
        num_actions,
        actor_hidden: ppo.cfg.actor_hidden.clone(),
        critic_hidden: ppo.cfg.critic_hidden.clone(),
    };
    write(path, &header, ppo.model.clone(), &ppo.opt, None)
}

/// Writes `header`, `model`, the optimizer `opt` and, where `model` is their moving average, the
/// `trained` weights training continues from, atomically (temporary file, then rename).
pub fn write<M: Module>(
    path: &Path,
    header: &impl Serialize,
    model: M,
    opt: &burn::optim::ModuleOptimizer,
    trained: Option<M>,
) -> Result<()> {
    let record = |m: M| m.into_record().into_bytes().map_err(|e| anyhow::anyhow!("cannot serialise the networks: {e:?}"));
    let (header, model, trained) = (serde_json::to_vec(header)?, record(model)?, trained.map(record).transpose()?);
    let optim = opt.into_bytes().map_err(|e| anyhow::anyhow!("cannot serialise the optimizer: {e:?}"))?;
    let mut blocks: Vec<&[u8]> = vec![&header, &model, &optim];
    blocks.extend(trained.as_deref());
    write_file(path, MAGIC, &blocks)
}

/// A file of this layout: `magic`, length-prefixed `blocks`, their CRC-32C; written atomically.
pub(crate) fn write_file(path: &Path, magic: &[u8; 8], blocks: &[&[u8]]) -> Result<()> {
    let mut out = magic.to_vec();
    for block in blocks {
        out.extend((block.len() as u64).to_le_bytes());
        out.extend(*block);
    }
    out.extend(crc32c(&out).to_le_bytes());
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, &out).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// The blocks of a file `write_file` wrote with `magic`, as many as `counts` allows (checksum
/// checked where there is one).
pub(crate) fn read_file(path: &Path, magic: &[u8; 8], counts: std::ops::RangeInclusive<usize>) -> Result<Vec<Vec<u8>>> {
    let file = path.display();
    let data = std::fs::read(path).with_context(|| format!("cannot read {file}"))?;
    if data.len() < 8 || &data[..8] != magic {
        bail!("{file} is not a grasp-gpu {}", if magic == MAGIC { "checkpoint" } else { "file of this kind" });
    }
    let mut at = 8;
    let mut blocks = Vec::new();
    // a block's length takes 8 bytes, the checksum 4: more than 4 bytes left is another block
    while data.len() - at > 4 {
        let len = data
            .get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()) as usize)
            .with_context(|| format!("{file} is truncated"))?;
        blocks.push(data.get(at + 8..at.saturating_add(8).saturating_add(len)).with_context(|| format!("{file} is truncated"))?.to_vec());
        at += 8 + len;
    }
    match &data[at..] {
        [] => {} // written before the checksum
        crc if crc.len() == 4 && crc32c(&data[..at]).to_le_bytes() == crc => {}
        crc if crc.len() == 4 => bail!("{file} is corrupt (its checksum does not match)"),
        _ => bail!("{file} is corrupt ({} unexpected bytes after its blocks)", data.len() - at),
    }
    match blocks.len() {
        n if n < *counts.start() => bail!("{file} is truncated ({n} blocks where at least {} belong)", counts.start()),
        n if n > *counts.end() => bail!("{file} holds {n} blocks where at most {} belong (written by a newer grasp-gpu?)", counts.end()),
        _ => Ok(blocks),
    }
}

/// A checkpoint's blocks: its header `H`, the networks' and the optimizer's bytes, and the trained
/// weights' where the networks are their moving average.
pub struct Blocks<H> {
    pub header: H,
    pub model: Vec<u8>,
    pub optim: Vec<u8>,
    pub trained: Option<Vec<u8>>,
}

/// Reads a checkpoint's blocks (any header type; the caller checks the architecture).
pub fn read_blocks<H: serde::de::DeserializeOwned>(path: &Path) -> Result<Blocks<H>> {
    let file = path.display();
    let mut blocks = read_file(path, MAGIC, 3..=4)?.into_iter();
    let header: H =
        serde_json::from_slice(&blocks.next().unwrap()).with_context(|| format!("{file}: bad header (not a checkpoint of this kind?)"))?;
    let (model, optim, trained) = (blocks.next().unwrap(), blocks.next().unwrap(), blocks.next());
    Ok(Blocks { header, model, optim, trained })
}

/// A teacher checkpoint's blocks, its architecture checked against the configuration's.
fn read(path: &Path, cfg: &PpoConfig, num_obs: usize, num_actions: usize) -> Result<Blocks<Header>> {
    let b: Blocks<Header> = read_blocks(path)?;
    let (header, file) = (&b.header, path.display());
    let (actor, critic) = (&cfg.actor_hidden, &cfg.critic_hidden);
    if (header.num_obs, header.num_actions, &header.actor_hidden, &header.critic_hidden) != (num_obs, num_actions, actor, critic) {
        bail!(
            "{file} holds networks for {} observations -> {} actions with actor {:?} and critic {:?}; this configuration asks for {} -> {} with actor {:?} and critic {:?}",
            header.num_obs,
            header.num_actions,
            header.actor_hidden,
            header.critic_hidden,
            num_obs,
            num_actions,
            actor,
            critic
        );
    }
    Ok(b)
}

/// Loads a module record's bytes into `model`.
pub fn load_record<M: Module>(path: &Path, model: M, bytes: Vec<u8>) -> Result<M> {
    let file = path.display();
    let record =
        ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| anyhow::anyhow!("{file}: bad network record: {e:?}"))?;
    model.try_load_record(record).map_err(|e| anyhow::anyhow!("{file}: networks do not fit: {e:?}"))
}

/// Loads an optimizer record's bytes into `opt` (left as a fresh Adam if they do not load).
pub fn load_optimizer(path: &Path, opt: &mut burn::optim::ModuleOptimizer, bytes: Vec<u8>) -> Result<()> {
    let held = std::mem::replace(opt, adam().init());
    *opt = held.from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| anyhow::anyhow!("{}: bad optimizer record: {e:?}", path.display()))?;
    Ok(())
}

/// Reads a checkpoint into `ppo` (whose config gives the expected architecture): networks, optimizer
/// and learning rate; returns its header.
pub fn load(path: &Path, ppo: &mut Ppo, num_obs: usize, num_actions: usize) -> Result<Header> {
    let b = read(path, &ppo.cfg, num_obs, num_actions)?;
    ppo.model = load_record(path, ppo.model.clone(), b.model)?;
    load_optimizer(path, &mut ppo.opt, b.optim)?;
    ppo.lr = b.header.learning_rate;
    Ok(b.header)
}

/// A teacher for `num_obs` -> `num_actions` of the architecture `cfg` gives, on `dev`, from our
/// checkpoint or an rsl_rl PyTorch checkpoint, for evaluation and distillation.
pub fn load_teacher(path: &Path, cfg: &PpoConfig, num_obs: usize, num_actions: usize, dev: &burn::tensor::Device) -> Result<ActorCritic> {
    let model = ActorCritic::new(num_obs, num_actions, &cfg.actor_hidden, &cfg.critic_hidden, cfg.init_std, dev);
    if super::import::is_pytorch(path) {
        return super::import::load_rsl_rl(path, model);
    }
    let b = read(path, cfg, num_obs, num_actions)?;
    load_record(path, model, b.model)
}

/// The teacher's (stage 1) checkpoint files are model_<iter>.ckpt, the student's checkpoint_<iter>.ckpt.
pub const TEACHER: &str = "model";
pub const STUDENT: &str = "checkpoint";

/// <prefix>_<iter>.ckpt files in `dir`, newest (highest iteration) last.
pub fn list(dir: &Path, prefix: &str) -> Vec<(usize, PathBuf)> {
    let mut v: Vec<(usize, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(|e| {
            let p = e.ok()?.path();
            let it = p.file_name()?.to_str()?.strip_prefix(prefix)?.strip_prefix('_')?.strip_suffix(".ckpt")?.parse().ok()?;
            Some((it, p))
        })
        .collect();
    v.sort();
    v
}

pub fn path(dir: &Path, prefix: &str, iteration: usize) -> PathBuf {
    dir.join(format!("{prefix}_{iteration}.ckpt"))
}

/// The teacher to distil and the PPO configuration that sizes it: --teacher, or the newest
/// model_<iter>.ckpt of logs/<exp>_rl; the config.toml beside it where there is one, else `cfg`'s.
pub fn find_teacher(cfg: &Config, teacher: Option<&Path>, logs: &Path) -> Result<(PathBuf, PpoConfig)> {
    let input = |m: String| InputError::msg(m);
    let path = match teacher {
        Some(f) if f.is_file() => f.to_path_buf(),
        Some(f) => return Err(input(format!("teacher {} not found", f.display()))),
        None => {
            let rl = logs.join(format!("{}_rl", cfg.ppo.experiment));
            match list(&rl, TEACHER).pop() {
                Some((_, p)) => p,
                None => {
                    return Err(input(format!(
                        "no teacher: no model_<iter>.ckpt in {}; train one first (grasp-gpu train --stage rl) or pass --teacher FILE",
                        rl.display()
                    )));
                }
            }
        }
    };
    let beside = path.parent().unwrap_or(Path::new(".")).join("config.toml");
    let ppo = if beside.is_file() { Config::load(&beside)?.ppo } else { cfg.ppo.clone() };
    Ok((path, ppo))
}
