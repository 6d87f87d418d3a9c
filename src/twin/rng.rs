//! Twin of shaders/shared/rng.wgsl.

pub fn pcg_hash(v: u32) -> u32 {
    let s = v.wrapping_mul(747796405).wrapping_add(2891336453);
    let w = ((s >> ((s >> 28) + 4)) ^ s).wrapping_mul(277803737);
    (w >> 22) ^ w
}

/// Uniform in [0, 1) from (seed, stream, counter).
pub fn rand01(seed: u32, stream: u32, counter: u32) -> f32 {
    let h = pcg_hash(pcg_hash(pcg_hash(counter).wrapping_add(stream)) ^ seed);
    (h >> 8) as f32 * (1.0 / 16777216.0)
}
