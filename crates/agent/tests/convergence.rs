//! DQN learns the closed-form Q* of a small deterministic chain, with either training loop.
mod common;

use agent::config::ValueKind;
use agent::{Collector, DqnConfig, DqnTrainer, ExplorationConfig, Loss, QNetwork, TargetConfig};
use common::Chain;

/// Trains the chain below with `collector`; returns the worst |Q − Q*|, the table of values
/// and the number of episodes.
fn fit_chain(collector: Collector) -> (f64, Vec<String>, u64) {
    fit_chain_with(collector, |c| c)
}

/// [`fit_chain`] with the config changed by `adjust`.
fn fit_chain_with(
    collector: Collector,
    adjust: impl FnOnce(DqnConfig) -> DqnConfig,
) -> (f64, Vec<String>, u64) {
    let gamma = 0.9;
    let config = adjust(DqnConfig {
        total_timesteps: 8000,
        gamma,
        lr: 2e-3,
        batch_size: 32,
        hidden: vec![32],
        loss: Loss::Mse,
        learning_starts: 200,
        train_freq: 1,
        target: TargetConfig::Hard { period: 200 },
        exploration: ExplorationConfig::epsilon(1.0, 0.2, 0.3),
        collector,
        ..DqnConfig::default()
    });
    let mut env = Chain::new(5, 12);
    let mut trainer = DqnTrainer::for_env(&config, &env, 7).unwrap();
    let mut episodes = 0;
    let progress = trainer
        .run_until(&mut env, &(), u64::MAX, |e| {
            if let agent::TrainEvent::EpisodeEnd(_) = e {
                episodes += 1;
            }
        })
        .unwrap();
    assert!(progress.finished && progress.env_steps == 8000);
    let mut worst = 0.0f64;
    let mut table = Vec::new();
    for s in 0..4 {
        let mut q = [0.0f32; 2];
        trainer.dqn_mut().online_mut().forward(&env.obs_of(s), 1, &mut q);
        for (a, &q_sa) in q.iter().enumerate() {
            let star = env.q_star(s, a, gamma);
            worst = worst.max((f64::from(q_sa) - star).abs());
            table.push(format!("Q({s},{a}) = {q_sa:.4} vs {star:.4}"));
        }
    }
    (worst, table, episodes)
}

/// 5-state chain (4 non-goal states, reward 1 on reaching the goal, γ = 0.9, truncation after
/// 12 steps), one-hot observations, a [32]-unit MLP. After 8000 env steps every one of the 8
/// learned `Q(s, a)` must be within **0.05** of `Q*(s, a) = γ^k` (values 0.6561 … 1.0).
/// Measured worst error with this seed when written: 1.4e-7 (the deterministic chain is fit
/// essentially exactly; the tolerance leaves room for other float paths).
#[test]
fn dqn_converges_to_closed_form_q_star_on_a_chain() {
    let (worst, table, episodes) = fit_chain(Collector::Sequential);
    assert!(episodes > 500, "{episodes} episodes");
    assert!(worst < 0.05, "worst |Q − Q*| = {worst:.4}: {table:?}");
    eprintln!("chain: worst |Q − Q*| = {worst:.2e}");
}

/// The same with the pipelined collector: the one-round policy lag still learns Q*.
#[test]
fn pipelined_dqn_converges_to_q_star_on_a_chain() {
    let (worst, table, episodes) = fit_chain(Collector::Pipelined);
    assert!(episodes > 500, "{episodes} episodes");
    assert!(worst < 0.05, "worst |Q − Q*| = {worst:.4}: {table:?}");
}

/// C51 (51 atoms on [−0.5, 1.5], Δz = 0.04) learns the chain's Q* as its distribution's mean:
/// every one of the 8 means within **0.05** of Q* (a deterministic return, so the target
/// distribution is the projection of a point mass: its mean is exact unless clipped).
#[test]
fn c51_mean_converges_to_q_star_on_a_chain() {
    let (worst, table, episodes) = fit_chain_with(Collector::Sequential, |c| DqnConfig {
        value: ValueKind::C51,
        atoms: Some(51),
        v_min: Some(-0.5),
        v_max: Some(1.5),
        ..c
    });
    assert!(episodes > 500, "{episodes} episodes");
    eprintln!("chain, C51: worst |Q − Q*| = {worst:.2e}");
    assert!(worst < 0.05, "worst |Q − Q*| = {worst:.4}: {table:?}");
}

/// HL-Gauss (40 bins on [−0.5, 1.5], σ = 0.75 bin widths) learns the chain's Q* as its
/// histogram's mean: every one of the 8 means within **0.05** of Q*.
#[test]
fn hl_gauss_mean_converges_to_q_star_on_a_chain() {
    let (worst, table, episodes) = fit_chain_with(Collector::Sequential, |c| DqnConfig {
        value: ValueKind::HlGauss,
        bins: Some(40),
        v_min: Some(-0.5),
        v_max: Some(1.5),
        ..c
    });
    assert!(episodes > 500, "{episodes} episodes");
    eprintln!("chain, HL-Gauss: worst |Q − Q*| = {worst:.2e}");
    assert!(worst < 0.05, "worst |Q − Q*| = {worst:.4}: {table:?}");
}
