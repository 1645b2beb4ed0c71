// Counter-based randomness: a pure function of (seed, trial, step, stream).
// Mirrors src/rng.rs line by line; 32-bit integer arithmetic only.

const STREAM_ACTOR_NOISE: u32 = 0x100u;
const STREAM_INITIAL_STATE: u32 = 0x200u;

// lowbias32 (Wellons' hash-prospector).
fn hash32(x_in: u32) -> u32 {
    var x = x_in;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

fn rng_key(seed: u32, trial: u32, step: u32, stream: u32) -> u32 {
    var h = hash32(seed ^ 0x9e3779b9u);
    h = hash32(h ^ trial);
    h = hash32(h ^ step);
    return hash32(h ^ stream);
}

// Uniform in (0, 1) from the top 24 bits.
fn unit_open(h: u32) -> f32 {
    return (f32(h >> 8u) + 0.5) * (1.0 / 16777216.0);
}

// Standard normal by Box–Muller. -2 ln u1 is clamped at 0 (as in src/rng.rs): WGSL lets `log`
// err by 2^-21 near 1, which could make it positive for u1 = 1 - 2^-25 and the root NaN.
fn normal(seed: u32, trial: u32, step: u32, stream: u32) -> f32 {
    let h1 = rng_key(seed, trial, step, stream);
    let h2 = hash32(h1 ^ 0x68e31da4u);
    let u1 = unit_open(h1);
    let u2 = unit_open(h2);
    return sqrt(max(-2.0 * log(u1), 0.0)) * cos(6.283185307179586 * u2);
}
