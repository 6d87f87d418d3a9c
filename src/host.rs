//! What the operating system says of this process and machine (Linux's /proc; None elsewhere).

/// A `Field:   N kB` line of a /proc file, in KiB.
fn proc_kib(file: &str, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(file).ok()?;
    text.lines().find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))?.trim().strip_suffix("kB")?.trim().parse().ok()
}

/// This process's resident memory (MiB).
pub fn resident_mib() -> Option<f64> {
    proc_kib("/proc/self/status", "VmRSS").map(|k| k as f64 / 1024.0)
}

/// Memory the machine can still give (bytes).
pub fn available_bytes() -> Option<u64> {
    proc_kib("/proc/meminfo", "MemAvailable").map(|k| k * 1024)
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(target_os = "linux")]
    fn linux_tells_resident_and_available_memory() {
        assert!(super::resident_mib().is_some_and(|m| m > 1.0));
        assert!(super::available_bytes().is_some_and(|b| b > 1 << 20));
    }
}
