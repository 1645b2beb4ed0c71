//! Counter-based randomness: every random number is a pure function of
//! (seed, trial, step, stream), implemented identically here and in `shaders/rng.wgsl`.
//!
//! Because nothing is carried between draws, results depend neither on the batch size, nor on
//! the thread count, nor on which other learners share a population, and both backends draw
//! the same numbers (up to f32 rounding of `ln`/`cos` in the Gaussian transform).
//!
//! The learner's identity in the key is its *seed*, not its index in the population, so a
//! learner run alone and the same learner inside a population of 64 see the same noise. Two
//! learners with the same seed and different hyperparameters also see the same noise (common
//! random numbers), which makes paired comparisons in sweeps sharper.
//!
//! Only 32-bit integer arithmetic is used, because WGSL has no 64-bit integers.

/// Streams keep independent uses of randomness apart.
pub mod stream {
    /// Exploration noise of the actor, output j uses `ACTOR_NOISE + j`.
    pub const ACTOR_NOISE: u32 = 0x100;
    /// Initial-state noise (when requested).
    pub(crate) const INITIAL_STATE: u32 = 0x200;
    /// The upper level's choices (task `hierarchical-learned`, CPU only).
    pub(crate) const UPPER: u32 = 0x300;
    /// The shifts of a greedy evaluation's perturbed start (trial = the start's index,
    /// stream + the angle's index).
    pub(crate) const EVAL_START: u32 = 0x400;
    /// The shifts of a training trial's start (`robot.train_perturb`; trial = the trial,
    /// stream + the angle's index).
    pub(crate) const TRAIN_START: u32 = 0x500;
}

/// `lowbias32` integer hash (Wellons' hash-prospector): a bijection on u32 with low bias.
#[inline]
pub(crate) fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// The hash of a counter tuple. Each field is mixed in through the bijective hash, so distinct
/// tuples collide only as often as random 32-bit values do.
#[inline]
pub fn key(seed: u32, trial: u32, step: u32, stream: u32) -> u32 {
    let mut h = hash32(seed ^ 0x9e37_79b9);
    h = hash32(h ^ trial);
    h = hash32(h ^ step);
    hash32(h ^ stream)
}

/// Uniform in the open interval (0, 1), from the top 24 bits of a hash.
#[inline]
pub(crate) fn unit_open(h: u32) -> f32 {
    ((h >> 8) as f32 + 0.5) * (1.0 / 16_777_216.0)
}

/// One uniform number in (0, 1) for the counter tuple.
#[inline]
pub(crate) fn uniform(seed: u32, trial: u32, step: u32, stream: u32) -> f32 {
    unit_open(key(seed, trial, step, stream))
}

/// One standard normal number for the counter tuple, by the Box–Muller transform of two
/// uniforms drawn from the tuple's key and its hash. `-2 ln u1` is clamped at 0 before the
/// square root, as in `shaders/rng.wgsl`: a no-op for IEEE `ln` on u1 ∈ (0, 1), and a guard
/// against NaN where a GPU's `log` is approximate (WGSL allows an absolute error of 2^-21
/// near 1, enough to make `ln(1 - 2^-25)` positive).
#[inline]
pub fn normal(seed: u32, trial: u32, step: u32, stream: u32) -> f32 {
    let h1 = key(seed, trial, step, stream);
    let h2 = hash32(h1 ^ 0x68e3_1da4);
    let u1 = unit_open(h1);
    let u2 = unit_open(h2);
    (-2.0 * u1.ln()).max(0.0).sqrt() * (std::f32::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_moments() {
        let n = 200_000u32;
        let (mut s, mut s2, mut s4) = (0f64, 0f64, 0f64);
        for i in 0..n {
            let z = normal(7, 3, i, stream::ACTOR_NOISE) as f64;
            s += z;
            s2 += z * z;
            s4 += z * z * z * z;
        }
        let nf = n as f64;
        let mean = s / nf;
        let var = s2 / nf - mean * mean;
        // Standard errors: mean 1/sqrt(n) = 0.0022, variance sqrt(2/n) = 0.0032.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        assert!((s4 / nf - 3.0).abs() < 0.06, "fourth moment {}", s4 / nf);
    }

    #[test]
    fn streams_and_seeds_are_uncorrelated() {
        let n = 100_000u32;
        let mut c = 0f64;
        for i in 0..n {
            let a = normal(1, 0, i, stream::ACTOR_NOISE) as f64;
            let b = normal(1, 0, i, stream::ACTOR_NOISE + 1) as f64;
            c += a * b;
        }
        assert!((c / n as f64).abs() < 0.015);
        assert_ne!(key(1, 2, 3, 4), key(2, 2, 3, 4));
        assert_ne!(key(1, 2, 3, 4), key(1, 3, 3, 4));
    }
}
