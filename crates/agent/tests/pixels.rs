//! A pixel learner through the one training loop: on a chain whose state only the image shows,
//! the convolutional Q-network learns the greedy path; a run saved and resumed mid-way (frames
//! in the replay's state, DrQ shifts drawn from its stream) ends byte for byte as a straight
//! one; a state learner is refused the image environment.
mod common;

use agent::config::{Observation, PixelSettings};
use agent::encoder::ConvLayer;
use agent::{DqnConfig, DqnTrainer, ExplorationConfig, QNetwork, TargetConfig};
use common::ImageChain;

const N: usize = 6;

fn config(total: u64, random_shift: usize) -> DqnConfig {
    DqnConfig {
        total_timesteps: total,
        gamma: 0.9,
        batch_size: 16,
        hidden: vec![16],
        learning_starts: 200,
        train_freq: 1,
        gradient_steps: 1,
        lr: 3e-3,
        exploration: ExplorationConfig::epsilon(1.0, 0.05, 0.4),
        target: TargetConfig::Hard { period: 100 },
        replay: agent::ReplayConfig::uniform(true, 1500),
        observation: Observation::Pixels,
        pixels: Some(PixelSettings {
            width: N,
            height: 1,
            frames: 2,
            random_shift,
            conv: vec![ConvLayer { filters: 4, kernel: 1, stride: 1 }],
        }),
        ..DqnConfig::default()
    }
}

#[test]
fn the_pixel_network_learns_a_chain_it_can_only_see() {
    let config = config(4000, 0);
    let mut env = ImageChain::new(N, 12, 2);
    let mut trainer = DqnTrainer::for_env(&config, &env, 3).unwrap();
    trainer.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap();
    let net = trainer.dqn_mut().online_mut();
    let mut q = [0.0f32; 2];
    let mut right = 0;
    let mut previous = f32::NEG_INFINITY;
    for s in 0..N - 1 {
        net.forward(&env.obs_of(s), 1, &mut q);
        right += usize::from(q[1] > q[0]);
        let want = env.chain.q_star(s, 1, 0.9);
        // Q* ranges over 0.66..1.0: a network blind to the image could not be within 0.05 of
        // every state's value, nor rise with the state.
        assert!((f64::from(q[1]) - want).abs() < 0.05, "state {s}: Q(s, right) {} vs Q* {want}", q[1]);
        assert!(q[1] > previous, "Q(s, right) rises towards the goal");
        previous = q[1];
    }
    assert_eq!(right, N - 1, "greedy action is `right` in every state");
}

#[test]
fn a_resumed_pixel_run_equals_a_straight_one_byte_for_byte() {
    let config = config(1200, 1);
    let straight = {
        let mut env = ImageChain::new(N, 12, 2);
        let mut t = DqnTrainer::for_env(&config, &env, 8).unwrap();
        t.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap();
        (t.checkpoint_bytes().unwrap(), t.state_bytes().unwrap())
    };
    let mut env = ImageChain::new(N, 12, 2);
    let mut first = DqnTrainer::for_env(&config, &env, 8).unwrap();
    first.run_until(&mut env, &(), 777, |_| {}).unwrap();
    let state = first.state_bytes().unwrap();
    let mut resumed = DqnTrainer::from_state_bytes(&state).unwrap();
    let mut env = ImageChain::new(N, 12, 2);
    resumed.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap();
    assert_eq!(resumed.checkpoint_bytes().unwrap(), straight.0, "checkpoint");
    assert_eq!(resumed.state_bytes().unwrap(), straight.1, "trainer state, replay frames included");
    // The shift is drawn: without it the same seed trains other weights.
    let mut env = ImageChain::new(N, 12, 2);
    let mut unshifted = DqnTrainer::for_env(&self::config(1200, 0), &env, 8).unwrap();
    unshifted.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap();
    assert_ne!(unshifted.dqn().online().parameters(), resumed.dqn().online().parameters());
}

#[test]
fn observation_modes_must_match_the_environment() {
    let env = ImageChain::new(N, 12, 2);
    let state = DqnConfig { total_timesteps: 100, ..DqnConfig::default() };
    let mut t = DqnTrainer::for_env(&state, &env, 0).unwrap();
    let err = t.run_until(&mut ImageChain::new(N, 12, 2), &(), 10, |_| {}).unwrap_err().to_string();
    assert!(err.contains("expects observations of a vector of 37, the environment gives a vector of 1 and 2 stacked 1×6 RGB frames"), "{err}");
    let mut chain = common::Chain::new(N, 12);
    let pixels = config(100, 0);
    let err = match DqnTrainer::for_env(&pixels, &chain, 0) {
        Err(e) => e.to_string(),
        Ok(mut t) => t.run_until(&mut chain, &(), 10, |_| {}).unwrap_err().to_string(),
    };
    assert!(err.contains("obs_dim") || err.contains("stacked"), "{err}");
}
