//! Seeded random streams: every draw of a network (initialisation, noise) comes from a stream
//! derived from one seed, and a stream's exact position can be saved and restored.
//!
//! Why here: determinism (same seed → same bytes) and exact resume need each consumer of
//! randomness to have its own stream whose position can be saved. Streams are ChaCha8
//! generators seeded by SplitMix64 of a seed and a fixed stream tag; which tags a run uses is
//! its learner's business.

use crate::error::NnError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// SplitMix64 (Steele et al.): a bijective 64-bit mixer.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of stream `stream` of run `run_seed`.
pub fn derive_seed(run_seed: u64, stream: u64) -> u64 {
    splitmix64(splitmix64(run_seed) ^ splitmix64(stream.wrapping_mul(0x2545_f491_4f6c_dd1d)))
}

/// A ChaCha8 generator for stream `stream` of run `run_seed`.
pub fn stream_rng(run_seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(run_seed, stream))
}

/// A ChaCha8 generator's exact position, as strings (JSON has no 128-bit integers).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte key, hex.
    pub seed_hex: String,
    /// The stream number.
    pub stream: u64,
    /// The word position, decimal.
    pub word_pos: String,
}

impl RngState {
    /// Captures `rng`'s position.
    pub fn capture(rng: &ChaCha8Rng) -> Self {
        Self {
            seed_hex: rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// A generator at exactly the captured position.
    pub fn restore(&self) -> Result<ChaCha8Rng, NnError> {
        let bad = || NnError::Metadata(format!("malformed RNG state {self:?}"));
        if self.seed_hex.len() != 64 {
            return Err(bad());
        }
        let mut seed = [0u8; 32];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&self.seed_hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        let pos: u128 = self.word_pos.parse().map_err(|_| bad())?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn restored_rng_continues_the_same_sequence() {
        let mut rng = stream_rng(42, 3);
        for _ in 0..13 {
            let _: u32 = rng.random();
        }
        let state = RngState::capture(&rng);
        let mut restored = state.restore().unwrap();
        let a: Vec<u64> = (0..20).map(|_| rng.random()).collect();
        let b: Vec<u64> = (0..20).map(|_| restored.random()).collect();
        assert_eq!(a, b);
        let broken = RngState { seed_hex: "zz".into(), ..state };
        assert!(broken.restore().unwrap_err().to_string().contains("malformed RNG state"));
    }

    #[test]
    fn streams_differ() {
        assert_ne!(derive_seed(1, 1), derive_seed(1, 2));
        assert_ne!(derive_seed(1, 1), derive_seed(2, 1));
    }
}
