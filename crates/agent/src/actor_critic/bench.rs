//! Timing of one TD3 and one SAC update against the GEMM floor (as [`crate::dqn::bench`] for DQN).
//!
//! Why: an update's speed is only meaningful beside what the machine's matrix multiply allows,
//! measured in the same run. An update's FLOPs are [`ActorCritic::cycle_flops`] over its
//! `policy_delay`-update cycle ÷ the delay (GEMMs only: elementwise work is not counted, so
//! the floor is a lower bound). No timing is asserted in tests.

use super::config::{Algorithm, ContinuousConfig};
use super::update::ActorCritic;
use crate::error::AgentError;
use crate::seeding::stream_rng;
use rand::Rng;
use replay::continuous::ContinuousReplay;
use std::time::Instant;

/// Measured cost of the update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousUpdateTiming {
    /// Mean wall-clock µs of one gradient step (critic steps every time, the actor and targets
    /// every `policy_delay`-th), averaged over whole cycles.
    pub us_per_update: f64,
    /// GEMM FLOPs of one gradient step (the cycle's ÷ `policy_delay`).
    pub flops_per_update: u64,
    /// Gradient steps timed.
    pub iters: usize,
}

/// Times `iters` (rounded up to whole delay cycles) updates of `algorithm` with its default
/// config at `hidden` for both networks and `batch`, on a replay of 10 000 random transitions,
/// after a warm-up cycle, with as many threads as matrixmultiply was given.
pub fn time_continuous_updates(
    algorithm: Algorithm,
    hidden: &[usize],
    batch: usize,
    obs_dim: usize,
    action_dim: usize,
    iters: usize,
) -> Result<ContinuousUpdateTiming, AgentError> {
    let mut config = ContinuousConfig::new(algorithm);
    config.actor_hidden = hidden.to_vec();
    config.critic_hidden = hidden.to_vec();
    config.batch_size = batch;
    time_continuous_updates_for(&config, obs_dim, action_dim, iters)
}

/// [`time_continuous_updates`] for any config.
pub fn time_continuous_updates_for(
    config: &ContinuousConfig,
    obs_dim: usize,
    action_dim: usize,
    iters: usize,
) -> Result<ContinuousUpdateTiming, AgentError> {
    let mut learner = ActorCritic::new(config, obs_dim, action_dim, 0)?;
    let mut rng = stream_rng(0, 99);
    let capacity = 10_000;
    let mut replay = ContinuousReplay::new(capacity, obs_dim, action_dim);
    let mut obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
    for t in 0..capacity {
        let next: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let action: Vec<f32> = (0..action_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        replay.push(&obs, &action, rng.random_range(-1.0..1.0), &next, false, t % 200 == 199)?;
        obs = next;
    }
    let delay = learner.mechanisms().policy_delay as usize;
    for _ in 0..delay.max(5) {
        learner.update(&replay, &mut rng);
    }
    // Start on a cycle boundary so the timed steps hold whole cycles.
    while !learner.gradient_steps().is_multiple_of(delay as u64) {
        learner.update(&replay, &mut rng);
    }
    let iters = iters.max(1).div_ceil(delay) * delay;
    let start = Instant::now();
    for _ in 0..iters {
        learner.update(&replay, &mut rng);
    }
    let us_per_update = start.elapsed().as_secs_f64() * 1e6 / iters as f64;
    let flops_per_update = learner.cycle_flops() / delay as u64;
    Ok(ContinuousUpdateTiming { us_per_update, flops_per_update, iters })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::mlp::Mlp;

    #[test]
    fn flop_count_of_the_td3_and_sac_cycles() {
        // Hand count at obs 21, action 2, [256, 256], batch 256.
        let b = 256;
        let actor = Mlp::new(21, &[256, 256], 2, 0);
        let gauss = Mlp::new(21, &[256, 256], 4, 0);
        let critic = Mlp::new(23, &[256, 256], 1, 0);
        let fwd = |m: &Mlp| m.forward_flops(b);
        let bwd = |m: &Mlp| m.backward_flops(b);
        // TD3: 2 updates of (target actor fwd + 2 × (target critic fwd + critic fwd + bwd)),
        // then actor fwd, critic fwd + input grad (= fwd), actor bwd.
        let td3 = 2 * (fwd(&actor) + 2 * (2 * fwd(&critic) + bwd(&critic)))
            + fwd(&actor)
            + 2 * fwd(&critic)
            + bwd(&actor);
        let l = ActorCritic::new(&ContinuousConfig::new(Algorithm::Td3), 21, 2, 0).unwrap();
        assert_eq!(l.cycle_flops(), td3);
        let sac = (fwd(&gauss) + 2 * (2 * fwd(&critic) + bwd(&critic)))
            + fwd(&gauss)
            + 2 * 2 * fwd(&critic)
            + bwd(&gauss);
        let l = ActorCritic::new(&ContinuousConfig::new(Algorithm::Sac), 21, 2, 0).unwrap();
        assert_eq!(l.cycle_flops(), sac);
    }

    #[test]
    fn timing_runs_and_reports_positive_numbers() {
        for a in [Algorithm::Td3, Algorithm::Sac, Algorithm::Ddpg] {
            let t = time_continuous_updates(a, &[8], 4, 3, 2, 3).unwrap();
            assert!(t.us_per_update > 0.0 && t.flops_per_update > 0);
            assert!(t.iters >= 3);
        }
    }
}
