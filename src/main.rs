//! `grasp-gpu`: the command line. Each command lives in src/cli/.

use clap::Parser;

fn main() -> std::process::ExitCode {
    grasp_gpu::cli::run(grasp_gpu::cli::Cli::parse())
}
