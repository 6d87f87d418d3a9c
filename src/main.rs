//! `grasp-gpu`: the command line. Each command lives in src/cli/.

use clap::Parser;

fn main() -> std::process::ExitCode {
    keep_freed_memory();
    grasp_gpu::cli::run(grasp_gpu::cli::Cli::parse())
}

/// Burn's CPU backend allocates its large temporaries (hundreds of MB for the student's convolutions)
/// afresh for every op. glibc serves each with a new mmap and returns it on free, so every op paid
/// for page faults and zeroing in the kernel: 55 of 95 CPU seconds of a 1000-sample student update.
/// Served from a heap that is never trimmed, freed memory is reused instead (update 15 s -> 7.7 s).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    unsafe extern "C" {
        fn mallopt(param: i32, value: i32) -> i32;
    }
    const M_TRIM_THRESHOLD: i32 = -1;
    const M_MMAP_MAX: i32 = -4;
    // SAFETY: mallopt only changes the allocator's tunables; called before any thread starts.
    unsafe {
        mallopt(M_MMAP_MAX, 0);
        mallopt(M_TRIM_THRESHOLD, i32::MAX);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
