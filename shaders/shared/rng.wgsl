// Counter-based random numbers: a value depends only on (seed, stream, counter), so an
// environment's draws are reproducible from the seed whatever the number of environments.
// CPU twin: src/twin/rng.rs.

// PCG's output permutation as a 32-bit hash.
fn pcg_hash(v: u32) -> u32 {
    let s = v * 747796405u + 2891336453u;
    let w = ((s >> ((s >> 28u) + 4u)) ^ s) * 277803737u;
    return (w >> 22u) ^ w;
}

// Uniform in [0, 1), 24 bits.
fn rand01(seed: u32, stream: u32, counter: u32) -> f32 {
    let h = pcg_hash(pcg_hash(pcg_hash(counter) + stream) ^ seed);
    return f32(h >> 8u) * (1.0 / 16777216.0);
}
