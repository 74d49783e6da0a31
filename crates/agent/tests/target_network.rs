//! Bootstrapping from the online net oscillates and grows; a target network keeps it bounded.
mod common;

use agent::{DqnConfig, DqnTrainer, Loss, QNetwork, TargetConfig};
use common::TwoState;

/// (max |Q| at init, max |Q| seen over training) for Tsitsiklis & Van Roy's w → 2w pair.
fn run(target: TargetConfig, seed: u64) -> (f32, f32) {
    run_with(target, false, seed)
}

/// [`run`] with LayerNorm after the hidden layer when `layer_norm`.
fn run_with(target: TargetConfig, layer_norm: bool, seed: u64) -> (f32, f32) {
    let config = DqnConfig {
        layer_norm,
        total_timesteps: 4000,
        gamma: 0.99,
        lr: 1e-3,
        batch_size: 32,
        hidden: vec![16],
        loss: Loss::Mse,
        max_grad_norm: f64::INFINITY,
        learning_starts: 100,
        train_freq: 1,
        target,
        ..DqnConfig::default()
    };
    let mut env = TwoState::new(20);
    let mut trainer = DqnTrainer::for_env(&config, &env, seed).unwrap();
    let max_abs_q = |t: &mut DqnTrainer| {
        let mut q = [0.0f32; 2];
        t.dqn_mut().online_mut().forward(&[1.0, 2.0], 2, &mut q);
        q[0].abs().max(q[1].abs())
    };
    let init = max_abs_q(&mut trainer);
    let mut worst = init;
    for k in 1..=40 {
        trainer.run_until(&mut env, &(), k * 100, |_| {}).unwrap();
        worst = worst.max(max_abs_q(&mut trainer));
    }
    (init, worst)
}

/// True Q is 0 (all rewards 0). Without a target network the TD target γQ(B) moves with every
/// step and, through the shared hidden layer, Q swings in sign and grows; measured when
/// written, max |Q| / initial max |Q| over seeds 0–5: 67, 7.9, 14, 54, 2.2, 6.2. With a hard
/// target (period 100) each period is a regression onto a frozen γ-contraction of the last
/// snapshot, so |Q| never exceeds its initial size (measured ratios ≤ 1.004). Asserted: target
/// ratio ≤ 1.05 on every seed; no-target ratio > 2 on at least 5 of 6 seeds and > 5 on average.
#[test]
fn target_network_keeps_q_bounded_where_online_bootstrap_grows() {
    let mut none_ratios = Vec::new();
    for seed in 0..6 {
        let (init_none, worst_none) = run(TargetConfig::None, seed);
        let (init_hard, worst_hard) = run(TargetConfig::Hard { period: 100 }, seed);
        assert_eq!(init_none, init_hard, "same seed, same initial network");
        assert!(worst_hard <= 1.05 * init_hard, "seed {seed}: target net grew {init_hard} → {worst_hard}");
        none_ratios.push(worst_none / init_none);
    }
    eprintln!("no-target max|Q| / initial: {none_ratios:?}");
    let grew = none_ratios.iter().filter(|&&r| r > 2.0).count();
    let mean = none_ratios.iter().sum::<f32>() / none_ratios.len() as f32;
    assert!(grew >= 5 && mean > 5.0, "online bootstrap ratios {none_ratios:?}");
}

/// PQN's claim (Gallici et al. 2024): LayerNorm makes TD without a target network stable. The
/// same learner as above without a target network, with LayerNorm after its hidden layer: its
/// max |Q| stays within 1.5× its initial size on every seed, where the plain learner grows (the
/// test above, and asserted again here on the same seeds so the comparison can fail).
#[test]
fn layer_norm_keeps_q_bounded_without_a_target_network() {
    let (mut plain, mut normed) = (Vec::new(), Vec::new());
    for seed in 0..6 {
        let (init, worst) = run_with(TargetConfig::None, true, seed);
        normed.push(worst / init);
        let (init, worst) = run_with(TargetConfig::None, false, seed);
        plain.push(worst / init);
    }
    eprintln!("no target, max|Q| / initial: plain {plain:?}, LayerNorm {normed:?}");
    assert!(normed.iter().all(|&r| r <= 1.5), "LayerNorm without a target grew: {normed:?}");
    assert!(plain.iter().filter(|&&r| r > 2.0).count() >= 5, "the plain learner did not diverge: {plain:?}");
}
