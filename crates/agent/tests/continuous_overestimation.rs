//! Maximisation bias with a continuous action: TD3's clipped double critic values its greedy
//! action measurably lower than DDPG's single critic on a problem with noisy critic targets.
mod continuous_common;

use agent::continuous::{Algorithm, ContinuousConfig, ContinuousTrainer};
use agent::seeding::stream_rng;
use continuous_common::NoisyTwoStep;

const ACTION_DIM: usize = 4;

fn config(algorithm: Algorithm) -> ContinuousConfig {
    let mut c = ContinuousConfig::new(algorithm);
    c.total_timesteps = 6000;
    c.gamma = 1.0;
    c.actor_lr = 1e-2;
    c.critic_lr = 1e-2;
    c.batch_size = 8;
    c.actor_hidden = vec![32];
    c.critic_hidden = vec![64, 64];
    c.tau = 0.05;
    c.learning_starts = 200;
    // Recent data only, so the critic's fit of the noise does not average away.
    c.replay.capacity = 200;
    c
}

/// Mean over the last two thirds of training of the overestimation of the greedy action's
/// value: at A, `Q_1(A, π(A))` minus its true value `max … = −Σ π(B)_j²` (γ = 1; the greedy
/// continuation); and `B − (−Σ a′_j²)` of the bootstrap at the A → B transition.
fn measure(algorithm: Algorithm, seed: u64) -> (f64, f64) {
    let config = config(algorithm);
    let mut env = NoisyTwoStep::new(1.0, ACTION_DIM);
    let mut trainer = ContinuousTrainer::for_env(&config, &env, seed).unwrap();
    let mut audit_rng = stream_rng(seed, 1234);
    let (mut q_a, mut boot, mut n) = (0.0, 0.0, 0.0);
    for k in 1..=60 {
        trainer.run_until(&mut env, &(), k * 100, |_| {}).unwrap();
        if k > 20 {
            let learner = trainer.learner_mut();
            let a = learner.greedy_action(&NoisyTwoStep::A).unwrap();
            let a_b = learner.greedy_action(&NoisyTwoStep::B).unwrap();
            let audit = learner
                .audit(&NoisyTwoStep::A, &a, &[0.0], &NoisyTwoStep::B, &[false], &mut audit_rng)
                .unwrap();
            q_a += f64::from(audit[0].q[0] - NoisyTwoStep::mean_reward(&a_b));
            boot += f64::from(audit[0].bootstrap - NoisyTwoStep::mean_reward(&audit[0].next_action));
            n += 1.0;
        }
    }
    (q_a / n, boot / n)
}

/// Measured when written (seeds 0–2, |A| = 4, σ = 1): DDPG's Q(A) bias +0.011 (per seed
/// −0.006, +0.035, +0.005), TD3's −0.072 (−0.136, −0.043, −0.038). Asserted: TD3's bias is
/// below DDPG's by more than 0.04, and negative (the clipped minimum errs low). DDPG's own
/// overestimation is *not* asserted: on this problem it is +0.01, within its seed spread
/// (the single critic's fit of the noise is smooth in `a`, so the actor finds little to exploit).
#[test]
fn td3_clipped_double_critic_values_lower_than_ddpg() {
    let seeds = [0, 1, 2];
    let mean = |a: Algorithm| {
        let runs: Vec<(f64, f64)> = seeds.iter().map(|&s| measure(a, s)).collect();
        let n = runs.len() as f64;
        (runs.iter().map(|r| r.0).sum::<f64>() / n, runs.iter().map(|r| r.1).sum::<f64>() / n)
    };
    let (ddpg_q, ddpg_b) = mean(Algorithm::Ddpg);
    let (td3_q, td3_b) = mean(Algorithm::Td3);
    eprintln!(
        "DDPG: Q(A) bias {ddpg_q:.4}, B bias {ddpg_b:.4}; TD3: Q(A) bias {td3_q:.4}, B bias {td3_b:.4}"
    );
    assert!(td3_q < ddpg_q - 0.04, "TD3 Q(A) bias {td3_q} vs DDPG {ddpg_q}");
    assert!(td3_q < 0.0, "the clipped minimum errs low: {td3_q}");
}
