//! Every random stream of a run, derived from one run seed, and their saved states.
//!
//! Why: determinism (same config + seed → same bytes) and exact resume need each consumer of
//! randomness to have its own stream whose position can be saved. Streams are ChaCha8 generators
//! seeded by SplitMix64 of the run seed and a fixed stream tag; episode seeds are a pure function
//! of the run seed and the episode index, so they need no state at all.

pub use nn::seed::{RngState, derive_seed, splitmix64, stream_rng};

/// Stream tag of the network initialisation.
pub const STREAM_INIT: u64 = 1;
/// Stream tag of ε-greedy exploration.
pub const STREAM_EXPLORE: u64 = 2;
/// Stream tag of replay sampling.
pub const STREAM_REPLAY: u64 = 3;
/// Stream tag of training-episode seeds.
pub const STREAM_EPISODES: u64 = 4;
/// Stream tag of the randomness in a continuous learner's bootstrap during evaluation (TD3's
/// smoothing noise, SAC's next-action sample), seeded by the episode seed: an evaluation's
/// `B` is reproducible and independent of the thread count. (5 is
/// [`crate::conditions::STREAM_CONDITIONS`].)
pub const STREAM_EVAL_BOOTSTRAP: u64 = 6;

/// The reset seed of training episode `episode` (0-based) of run `run_seed`.
pub fn episode_seed(run_seed: u64, episode: u64) -> u64 {
    splitmix64(derive_seed(run_seed, STREAM_EPISODES) ^ splitmix64(episode))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_and_episodes_differ() {
        assert_ne!(derive_seed(1, STREAM_INIT), derive_seed(1, STREAM_EXPLORE));
        assert_ne!(derive_seed(1, STREAM_INIT), derive_seed(2, STREAM_INIT));
        assert_ne!(episode_seed(1, 0), episode_seed(1, 1));
        assert_eq!(episode_seed(9, 3), episode_seed(9, 3));
    }
}
