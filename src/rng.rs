//! Seeded random streams: one episode seed split into named, independent streams.
//!
//! Rank 0. Every random draw in `rally` comes from a [`Stream`] of one seed, so changing what a
//! policy draws never changes the scene (spawn, obstacles, targets stay put), and the same seed
//! gives the same episode bit for bit on every machine (ChaCha8 is portable and versioned).

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

/// The random generator used everywhere.
pub type Rng = ChaCha8Rng;

/// The named streams of one episode seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stream {
    /// UAV spawn positions.
    Spawn,
    /// Obstacle placement.
    Obstacles,
    /// Initial targets and their resampling.
    Targets,
    /// Pursuer spawn and any pursuer-policy noise.
    Pursuer,
    /// High-level policy draws (tie-breaking, sampling).
    Policy,
    /// Exploration and learning draws.
    Learn,
}

impl Stream {
    /// Stable per-stream salt; never reorder, only append, or old seeds change meaning.
    const fn salt(self) -> u64 {
        match self {
            Stream::Spawn => 0x5350_4157_4e00_0001,
            Stream::Obstacles => 0x4f42_5354_0000_0002,
            Stream::Targets => 0x5441_5247_0000_0003,
            Stream::Pursuer => 0x5055_5253_0000_0004,
            Stream::Policy => 0x504f_4c49_0000_0005,
            Stream::Learn => 0x4c45_524e_0000_0006,
        }
    }
}

/// SplitMix64 finaliser: decorrelates nearby seeds (seed 7 and seed 8 share no stream state).
const fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of stream `stream` of episode seed `seed`.
pub fn stream(seed: u64, stream: Stream) -> Rng {
    Rng::seed_from_u64(mix(mix(seed) ^ stream.salt()))
}

/// The generator of sub-stream `index` of a stream (for example agent `i`'s policy draws).
pub fn substream(seed: u64, stream: Stream, index: u64) -> Rng {
    Rng::seed_from_u64(mix(mix(mix(seed) ^ stream.salt()) ^ mix(index)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn same_seed_same_draws_and_streams_differ() {
        let a: Vec<u64> =
            (0..4).map(|_| 0).scan(stream(7, Stream::Spawn), |r, _: u64| Some(r.random())).collect();
        let b: Vec<u64> =
            (0..4).map(|_| 0).scan(stream(7, Stream::Spawn), |r, _: u64| Some(r.random())).collect();
        let c: Vec<u64> =
            (0..4).map(|_| 0).scan(stream(7, Stream::Targets), |r, _: u64| Some(r.random())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut s0 = substream(7, Stream::Policy, 0);
        let mut s1 = substream(7, Stream::Policy, 1);
        assert_ne!(s0.random::<u64>(), s1.random::<u64>());
    }
}
