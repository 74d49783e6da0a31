//! On a one-step problem with a known optimal action `a*(x) = 0.5·x − 0.2`, each learner's
//! deterministic action (SAC: the mean action) converges to it; SAC's learned temperature
//! drives the policy's entropy to the target −|A|.
mod continuous_common;

use agent::continuous::{Algorithm, ContinuousConfig, ContinuousTrainer};
use continuous_common::Quadratic;

const PROBES: [f32; 5] = [-0.9, -0.45, 0.0, 0.45, 0.9];

fn config(algorithm: Algorithm) -> ContinuousConfig {
    let mut c = ContinuousConfig::new(algorithm);
    c.total_timesteps = 6000;
    c.actor_lr = 1e-3;
    c.critic_lr = 3e-3;
    c.batch_size = 32;
    c.actor_hidden = vec![32, 32];
    c.critic_hidden = vec![32, 32];
    c.learning_starts = 300;
    c.replay.capacity = 6000;
    if let Some(s) = c.sac.as_mut() {
        s.alpha_lr = 3e-3;
    }
    c
}

fn trained(config: &ContinuousConfig, seed: u64) -> ContinuousTrainer {
    let mut env = Quadratic::default();
    let mut trainer = ContinuousTrainer::for_env(config, &env, seed).unwrap();
    trainer.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap();
    trainer
}

/// Worst |greedy(x) − a*(x)| over the probe observations.
fn worst_error(trainer: &mut ContinuousTrainer) -> f32 {
    let learner = trainer.learner_mut();
    PROBES
        .iter()
        .map(|&x| (learner.greedy_action(&[x]).unwrap()[0] - Quadratic::optimum(x)).abs())
        .fold(0.0, f32::max)
}

/// Measured when written (worst error over the probes, seeds 0 / 1): DDPG 0.006 / 0.026,
/// TD3 0.026 / 0.068 (its actor steps half as often), SAC 0.030 / 0.033. Asserted: ≤ 0.08
/// for each, and the untrained actor is off by more than 0.24 (measured 0.51; SAC 0.66), so
/// the check can fail.
#[test]
fn greedy_action_converges_to_the_known_optimum() {
    for (algorithm, tolerance) in [(Algorithm::Ddpg, 0.08), (Algorithm::Td3, 0.08), (Algorithm::Sac, 0.08)] {
        let mut untrained = ContinuousTrainer::new(&config(algorithm), 1, 1, 0).unwrap();
        let before = worst_error(&mut untrained);
        for seed in [0, 1] {
            let err = worst_error(&mut trained(&config(algorithm), seed));
            eprintln!("{algorithm:?} seed {seed}: worst |a − a*| {err:.4} (untrained {before:.3})");
            assert!(err <= tolerance, "{algorithm:?} seed {seed}: worst error {err} > {tolerance}");
            assert!(before > 3.0 * tolerance, "{algorithm:?}: untrained error {before} already small");
        }
    }
}

/// The entropy estimate `−mean log π(a|s)` over 4096 samples at each probe, after training,
/// against the target −|A| = −1. The optimum is known: the reward's maximiser is interior, so
/// only the temperature keeps the policy from collapsing onto it. Measured when written
/// (seeds 0 / 1): −1.038 / −1.026 nats with α 0.016;
/// asserted within ±0.25 nats of −1, with α learned down from its start of 1.0 below 0.5.
#[test]
fn sac_temperature_drives_entropy_to_the_target() {
    use agent::continuous::standard_normal;
    let target = -1.0f64;
    for seed in [0, 1] {
        let mut trainer = trained(&config(Algorithm::Sac), seed);
        let alpha = trainer.learner().alpha();
        let actor = trainer.learner_mut().actor_mut();
        let mut rng = agent::seeding::stream_rng(seed, 4321);
        let n = 4096;
        let mut total = 0.0f64;
        for &x in &PROBES {
            let obs = vec![x; n];
            let eps: Vec<f32> = (0..n).map(|_| standard_normal(&mut rng)).collect();
            let (mut a, mut lp) = (vec![0.0; n], vec![0.0; n]);
            actor.sample(&obs, n, &eps, &mut a, &mut lp);
            total += lp.iter().map(|&l| -f64::from(l)).sum::<f64>() / n as f64;
        }
        let entropy = total / PROBES.len() as f64;
        eprintln!("SAC seed {seed}: entropy {entropy:.3} (target {target}), α {alpha:.4}");
        assert!((entropy - target).abs() < 0.25, "seed {seed}: entropy {entropy} vs target {target}");
        assert!(alpha < 0.5, "α was learned down from 1.0: {alpha}");
    }
}
