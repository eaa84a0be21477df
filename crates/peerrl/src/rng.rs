//! Seeded random number generators.
//!
//! Every random draw in peerrl comes from a [`Rng`] made here from a user seed, so that a run is
//! reproducible from its seed alone. Independent streams (network initialisation, batch sampling,
//! exploration noise, evaluation episodes) are derived from one seed with [`stream`], so adding a
//! draw to one of them never shifts the others.

use rand::SeedableRng;

/// The generator used throughout peerrl: ChaCha with 8 rounds, portable and serialisable.
pub type Rng = rand_chacha::ChaCha8Rng;

/// A generator seeded with `seed`.
pub fn seeded(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// The generator for the independent stream `stream` of `seed`.
pub fn stream(seed: u64, stream: u64) -> Rng {
    let mut rng = seeded(seed);
    rng.set_stream(stream);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn same_seed_gives_same_draws() {
        assert_eq!(seeded(7).next_u64(), seeded(7).next_u64());
    }

    #[test]
    fn streams_of_one_seed_differ() {
        assert_ne!(stream(7, 1).next_u64(), stream(7, 2).next_u64());
    }
}
