//! Timing of the DQN update and of greedy action selection, and the GEMM-rate floor.
//!
//! Why: the harness reports how far the update is from what the machine's matrix multiply
//! allows. The floor is `FLOPs of one update ÷ sgemm rate`, with the update's FLOPs being the
//! online forward, the backward (`δᵀX` for every layer, `δW` for all but the first) and the
//! target forward (plus an online forward of s' with double-Q). Elementwise work (bias, ReLU,
//! loss, Adam) is not counted, so the floor is a lower bound. No timing is asserted in tests.

use crate::config::DqnConfig;
use crate::dqn::Dqn;
use crate::error::AgentError;
use crate::mlp::Mlp;
use crate::replay::ReplayBuffer;
use crate::seeding::stream_rng;
use gym::Policy;
use rand::Rng;
use std::time::Instant;

/// Measured cost of the update and of one greedy action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateTiming {
    /// Mean wall-clock µs of one DQN gradient step (sample, target forward, forward, backward,
    /// clip, Adam).
    pub us_per_update: f64,
    /// Mean µs of one single-observation greedy action (forward of batch 1 + argmax).
    pub us_per_action: f64,
    /// GEMM FLOPs of one update (see [`update_flops`]).
    pub flops_per_update: u64,
    /// Updates timed.
    pub iters: usize,
}

/// GEMM FLOPs of one plain-DQN update (online forward + backward + target forward).
pub fn update_flops(hidden: &[usize], batch: usize, obs_dim: usize, n_actions: usize) -> u64 {
    let mlp = Mlp::new(obs_dim, hidden, n_actions, 0);
    2 * mlp.forward_flops(batch) + mlp.backward_flops(batch)
}

/// Times `iters` plain-DQN updates (default hyperparameters, Huber, clip 10, hard target) on
/// a replay buffer of 10 000 random transitions, after 5 warm-up updates, with as many threads
/// as matrixmultiply was given (`pushbench bench agent` prints how many).
pub fn time_updates(
    hidden: &[usize],
    batch: usize,
    obs_dim: usize,
    n_actions: usize,
    iters: usize,
) -> Result<UpdateTiming, AgentError> {
    let config = DqnConfig { hidden: hidden.to_vec(), batch_size: batch, ..DqnConfig::default() };
    time_updates_for(&config, obs_dim, n_actions, iters)
}

/// Times `iters` updates of the learner `config` describes (its network, batch, loss, input
/// scaling, double-Q, target kind) on a replay buffer of 10 000 random transitions, after 5
/// warm-up updates, with as many threads as matrixmultiply was given; and single-observation
/// greedy actions. `pushbench bench train` runs it in a child process with one product thread
/// for the sequential floor.
pub fn time_updates_for(
    config: &DqnConfig,
    obs_dim: usize,
    n_actions: usize,
    iters: usize,
) -> Result<UpdateTiming, AgentError> {
    let mut dqn = Dqn::new(config, obs_dim, n_actions, 0)?;
    let mut rng = stream_rng(0, 99);
    let capacity = 10_000;
    let mut replay = ReplayBuffer::new(capacity, obs_dim);
    let mut obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
    for t in 0..capacity {
        let next: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let done = t % 200 == 199;
        replay.push(&obs, rng.random_range(0..n_actions), rng.random_range(-1.0..1.0), &next, false, done)?;
        obs = next;
    }
    for _ in 0..5 {
        dqn.update(&replay, &mut rng);
    }
    let start = Instant::now();
    for _ in 0..iters {
        dqn.update(&replay, &mut rng);
    }
    let us_per_update = start.elapsed().as_secs_f64() * 1e6 / iters.max(1) as f64;
    let mut policy = dqn.greedy_policy();
    let n_actions_timed = (iters * 20).max(100);
    let mut sink = 0usize;
    let start = Instant::now();
    for k in 0..n_actions_timed {
        obs[k % obs_dim] += 1e-3;
        sink = sink.wrapping_add(policy.act(&obs));
    }
    let us_per_action = start.elapsed().as_secs_f64() * 1e6 / n_actions_timed as f64;
    std::hint::black_box(sink);
    let flops = update_flops(&config.hidden, config.batch_size, obs_dim, n_actions);
    // Double-Q adds an online forward of s'.
    let flops_per_update = if config.double_q {
        flops + Mlp::new(obs_dim, &config.hidden, n_actions, 0).forward_flops(config.batch_size)
    } else {
        flops
    };
    Ok(UpdateTiming { us_per_update, us_per_action, flops_per_update, iters })
}

/// Single-threaded sgemm rate in GFLOP/s on an `n × n × n` product (best of `reps`).
pub fn sgemm_gflops(n: usize, reps: usize) -> f64 {
    let mut rng = stream_rng(0, 98);
    let a: Vec<f32> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let b: Vec<f32> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut c = vec![0.0f32; n * n];
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let start = Instant::now();
        // SAFETY: a, b, c are n×n row-major and c does not alias a or b.
        unsafe {
            matrixmultiply::sgemm(
                n,
                n,
                n,
                1.0,
                a.as_ptr(),
                n as isize,
                1,
                b.as_ptr(),
                n as isize,
                1,
                0.0,
                c.as_mut_ptr(),
                n as isize,
                1,
            );
        }
        best = best.min(start.elapsed().as_secs_f64());
        std::hint::black_box(&c);
    }
    2.0 * (n as f64).powi(3) / best / 1e9
}

/// The GEMM floor of one update in µs: `flops / (gflops · 10⁹)`.
pub fn update_floor_us(flops_per_update: u64, gflops: f64) -> f64 {
    flops_per_update as f64 / (gflops * 1e9) * 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flop_count_of_the_reference_update() {
        // 24→256→256→9, batch 256: forward 2·256·(24·256 + 256·256 + 256·9) = 37,945,344;
        // backward = 2·forward − first layer's δW (2·256·24·256 = 3,145,728).
        let forward = 2 * 256 * (24 * 256 + 256 * 256 + 256 * 9);
        let expected = forward + (2 * forward - 2 * 256 * 24 * 256) + forward;
        assert_eq!(update_flops(&[256, 256], 256, 24, 9), expected as u64);
    }

    #[test]
    fn timing_runs_and_reports_positive_numbers() {
        let t = time_updates(&[8], 4, 3, 2, 3).unwrap();
        assert!(t.us_per_update > 0.0 && t.us_per_action > 0.0 && t.iters == 3);
        assert!(sgemm_gflops(32, 2) > 0.0);
        assert!((update_floor_us(2_000, 1.0) - 2.0).abs() < 1e-12);
    }
}
