//! Command-line interface: one file per command.

pub mod bench;
pub mod eval;
mod export;
mod info;
mod progress;
mod render;
pub mod soak;
pub mod trace;
mod train;
mod view;

pub use crate::config::InputError;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(name = "grasp-gpu", version, about = "A GPU engine that teaches a Franka Panda to grasp")]
pub struct Cli {
    /// Configuration file (TOML); missing keys keep the built-in configuration's values, which
    /// `config --print` shows (configs/reference_recipe.toml: the reference recipe's).
    #[arg(long, short = 'c', global = true)]
    pub config: Option<PathBuf>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Print the GPU adapter, backend, driver and the limits that matter.
    Info,
    /// Run configurations and PD control sequences through the engine and write joint states, link
    /// poses and the hand Jacobian as JSON, for comparison with other simulators.
    Trace(trace::Args),
    /// Measure throughput (env-steps per second) on the GPU and of the CPU twin.
    Bench(bench::Args),
    /// Write PNGs of the student's cameras and of the scene camera after a reset.
    Render(render::Args),
    /// Train a policy: --stage rl, the PPO teacher on privileged state; --stage bc, the stereo-vision
    /// student distilled from it.
    Train(train::Args),
    /// Evaluate a trained policy: its episode, then the scripted grasp-and-lift; success rate,
    /// eval.json and (--record) MP4 videos in the log folder. Where a display exists, a window shows
    /// it live (--headless: none).
    Eval(eval::Args),
    /// Write the teacher's actor or the student as an ONNX model, with what a robot program needs to
    /// drive it in its metadata (docs/deploy.md).
    Export(export::Args),
    /// Show the scene live in a window, driven by no policy, the teacher or the student (keys and
    /// mouse as in eval's viewer).
    View(view::Args),
    /// Step the grasp task under random (optionally huge) actions and count what went non-finite.
    Soak(soak::Args),
    /// Show the configuration in effect.
    Config(ConfigArgs),
}

#[derive(clap::Args, Debug)]
pub struct ConfigArgs {
    /// Write the configuration as TOML to stdout: without --config the built-in default, documented
    /// key by key; with it, every value that file resolves to.
    #[arg(long, required = true)]
    print: bool,
}

/// `config --print`.
fn print_config(cfg: &crate::config::Config, from_file: bool) -> anyhow::Result<()> {
    print!("{}", if from_file { cfg.to_toml() } else { crate::config::DEFAULT_TOML.to_string() });
    Ok(())
}

/// Runs a command; errors print as one line. Exit codes: 0 ok, 1 failure, 2 bad input (config,
/// arguments, input files) or no usable GPU adapter.
pub fn run(cli: Cli) -> ExitCode {
    let result = crate::config::Config::load_or_default(cli.config.as_deref()).and_then(|cfg| match &cli.command {
        Command::Info => info::run(),
        Command::Trace(args) => trace::run(&cfg, args),
        Command::Bench(args) => bench::run(&cfg, args),
        Command::Render(args) => render::run(&cfg, args),
        Command::Train(args) => train::run(&cfg, cli.config.is_some(), args),
        Command::Eval(args) => eval::run(&cfg, args),
        Command::Export(args) => export::run(&cfg, args),
        Command::Soak(args) => soak::run(&cfg, args),
        Command::View(args) => view::run(&cfg, args),
        Command::Config(_) => print_config(&cfg, cli.config.is_some()),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// 2 for bad input or no usable GPU adapter, else 1.
fn exit_code(e: &anyhow::Error) -> u8 {
    let usage = e.chain().any(|c| c.is::<crate::gpu::NoAdapter>() || c.is::<InputError>());
    if usage { 2 } else { 1 }
}
