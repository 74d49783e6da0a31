//! Maximisation bias: the plain max bootstrap overestimates, double-Q much less.
mod common;

use agent::{DqnConfig, DqnTrainer, Loss, TargetConfig, TransitionBatch};
use common::MaxBias;

/// Mean over the last two thirds of training of (B(s'=B) for the A → B transition, mean_a Q(A, a)).
fn measure(double_q: bool, seed: u64) -> (f64, f64) {
    let n_actions = 10;
    let config = DqnConfig {
        total_timesteps: 6000,
        gamma: 1.0,
        lr: 1e-2,
        batch_size: 8,
        hidden: vec![32],
        loss: Loss::Mse,
        max_grad_norm: f64::INFINITY,
        learning_starts: 200,
        train_freq: 1,
        double_q,
        target: TargetConfig::Hard { period: 500 },
        ..DqnConfig::default()
    };
    let mut env = MaxBias::new(n_actions, 1.0);
    let mut trainer = DqnTrainer::for_env(&config, &env, seed).unwrap();
    let (mut boot, mut q_a, mut n) = (0.0, 0.0, 0.0);
    for k in 1..=60 {
        trainer.run_until(&mut env, &(), k * 100, |_| {}).unwrap();
        if k > 20 {
            let audit = trainer
                .dqn_mut()
                .audit(&TransitionBatch {
                    obs: &MaxBias::A,
                    actions: &[0],
                    rewards: &[0.0],
                    next_obs: &MaxBias::B,
                    terminated: &[false],
                })
                .unwrap();
            boot += f64::from(audit[0].bootstrap);
            q_a += audit[0].q_values.iter().map(|&q| f64::from(q)).sum::<f64>() / n_actions as f64;
            n += 1.0;
        }
    }
    (boot / n, q_a / n)
}

/// Van Hasselt's setup: from A (reward 0) to B, where each of 10 actions pays zero-mean noise
/// (σ = 1) and terminates, so the true values are all 0. Averaged over seeds 0–2:
/// measured when written, plain DQN B(B) ≈ 0.13 and Q(A) ≈ 0.13; double DQN B(B) ≈ 0.04 and
/// Q(A) ≈ 0.01. Asserted: plain > 0.08 on both, double < 0.5 × plain on both.
#[test]
fn plain_max_overestimates_and_double_q_much_less() {
    let seeds = [0, 1, 2];
    let mean = |double: bool| {
        let runs: Vec<(f64, f64)> = seeds.iter().map(|&s| measure(double, s)).collect();
        let n = runs.len() as f64;
        (runs.iter().map(|r| r.0).sum::<f64>() / n, runs.iter().map(|r| r.1).sum::<f64>() / n)
    };
    let (plain_b, plain_qa) = mean(false);
    let (double_b, double_qa) = mean(true);
    eprintln!("plain: B {plain_b:.4} Q(A) {plain_qa:.4}; double: B {double_b:.4} Q(A) {double_qa:.4}");
    assert!(plain_b > 0.08 && plain_qa > 0.08, "plain max overestimates: B {plain_b}, Q(A) {plain_qa}");
    assert!(double_b < 0.5 * plain_b, "double-Q bootstrap {double_b} vs plain {plain_b}");
    assert!(double_qa < 0.5 * plain_qa, "double-Q Q(A) {double_qa} vs plain {plain_qa}");
}
