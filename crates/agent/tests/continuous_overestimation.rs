//! Maximisation bias with a continuous action, on two-step problems (A → B → end, the reward at
//! B noisy) whose true values are known exactly: DDPG's critic overestimates the value of its
//! own greedy action, and TD3 values it measurably lower.
//!
//! Why two problems: trained online on `NoisyTwoStep`, DDPG's single critic fits the noise
//! smoothly in the action and its bias is within its seed spread, so there only TD3 < DDPG is
//! asserted. The hand-filled problem makes Fujimoto et al.'s mechanism strong — a small fixed
//! replay covering the whole action box, refit many times, so the critic's fit of the noise has
//! peaks for the actor to climb — and there DDPG's overestimation itself is asserted.
mod continuous_common;

use agent::continuous::{
    ActorCritic, Algorithm, ContinuousConfig, ContinuousReplay, ContinuousTrainer, standard_normal,
};
use agent::seeding::stream_rng;
use continuous_common::NoisyTwoStep;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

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
/// (the single critic's fit of the noise is smooth in `a`, so the actor finds little to exploit;
/// the hand-filled test below is where it is asserted).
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

/// The hand-filled problem's true mean reward at B: `−0.25 Σ a_j²`, gently curved (best at 0,
/// within 0.25 of the best everywhere in the box), so many actions are near-equal under σ = 1.
const CURVATURE: f32 = 0.25;
const REWARD_NOISE: f32 = 1.0;
const GAMMA: f32 = 0.99;
/// Transitions per state in the hand-filled replay, and gradient steps on it.
const TRANSITIONS: usize = 16;
const UPDATES: u64 = 1500;
/// Actions at which the critic's error at B is averaged (a grid over the box).
const GRID: usize = 41;

fn true_reward_b(action: &[f32]) -> f32 {
    -CURVATURE * action.iter().map(|a| a * a).sum::<f32>()
}

fn hand_filled_config(algorithm: Algorithm) -> ContinuousConfig {
    let mut c = ContinuousConfig::new(algorithm);
    c.gamma = f64::from(GAMMA);
    c.actor_lr = 3e-3;
    c.critic_lr = 1e-3;
    c.batch_size = 32;
    c.actor_hidden = vec![32];
    c.critic_hidden = vec![64, 64];
    c.tau = 0.05;
    c
}

/// The replay of one seed: `TRANSITIONS` episodes A → B → end, each action drawn uniformly
/// from the box, the reward at B `true_reward_b(a) + σ·ε` with the ε centred on their sample
/// mean, so the data's mean reward is the true one and no bias can come from an unlucky
/// draw of the noise's mean: what is left is the critic's fit of the noise *as a function of
/// the action*, each value of which is as likely high as low.
fn hand_filled_replay(seed: u64) -> ContinuousReplay {
    let mut rng = stream_rng(seed, 77);
    let uniform = |rng: &mut ChaCha8Rng| vec![rng.random_range(-1.0f32..=1.0)];
    let mut noise: Vec<f32> = (0..TRANSITIONS).map(|_| REWARD_NOISE * standard_normal(&mut rng)).collect();
    let noise_mean = noise.iter().sum::<f32>() / TRANSITIONS as f32;
    noise.iter_mut().for_each(|e| *e -= noise_mean);
    let mut replay = ContinuousReplay::new(2 * TRANSITIONS, 2, 1);
    for e in noise {
        let (a_at_a, a_at_b) = (uniform(&mut rng), uniform(&mut rng));
        replay.push(&NoisyTwoStep::A, &a_at_a, 0.0, &NoisyTwoStep::B, false, false).unwrap();
        let reward = f64::from(true_reward_b(&a_at_b) + e);
        replay.push(&NoisyTwoStep::B, &a_at_b, reward, &NoisyTwoStep::B, true, false).unwrap();
    }
    replay
}

/// Errors of the first critic, averaged over the last two thirds of training (every 50 steps).
#[derive(Debug, Clone, Copy)]
struct CriticErrors {
    /// `Q_1(A, π(A)) − γ·true_reward_b(π(B))`: the value at A against the true value of the
    /// current policy (A pays 0 and leads to B, whose reward ends the episode).
    at_a: f64,
    /// `Q_1(B, π(B)) − true_reward_b(π(B))`: at the action the actor chose.
    at_b_policy: f64,
    /// Mean over a grid of actions of `Q_1(B, a) − true_reward_b(a)`: where nothing chose.
    at_b_grid: f64,
}

fn train_on_hand_filled_replay(algorithm: Algorithm, seed: u64) -> CriticErrors {
    let replay = hand_filled_replay(seed);
    let mut learner = ActorCritic::new(&hand_filled_config(algorithm), 2, 1, seed).unwrap();
    let mut rng = stream_rng(seed, 78);
    let grid: Vec<f32> = (0..GRID).map(|j| -1.0 + 2.0 * j as f32 / (GRID - 1) as f32).collect();
    let grid_obs: Vec<f32> = grid.iter().flat_map(|_| NoisyTwoStep::B).collect();
    let (mut sum, mut n) = (CriticErrors { at_a: 0.0, at_b_policy: 0.0, at_b_grid: 0.0 }, 0.0);
    for t in 1..=UPDATES {
        learner.update(&replay, &mut rng);
        if t > UPDATES / 3 && t % 50 == 0 {
            let pi_a = learner.greedy_action(&NoisyTwoStep::A).unwrap();
            let pi_b = learner.greedy_action(&NoisyTwoStep::B).unwrap();
            let v_b = true_reward_b(&pi_b);
            let q_a = learner.critic_values(&NoisyTwoStep::A, &pi_a, 1).unwrap()[0][0];
            let q_b = learner.critic_values(&NoisyTwoStep::B, &pi_b, 1).unwrap()[0][0];
            let q_grid = learner.critic_values(&grid_obs, &grid, GRID).unwrap().swap_remove(0);
            let grid_error: f32 =
                q_grid.iter().zip(&grid).map(|(q, &a)| q - true_reward_b(&[a])).sum::<f32>() / GRID as f32;
            sum.at_a += f64::from(q_a - GAMMA * v_b);
            sum.at_b_policy += f64::from(q_b - v_b);
            sum.at_b_grid += f64::from(grid_error);
            n += 1.0;
        }
    }
    CriticErrors { at_a: sum.at_a / n, at_b_policy: sum.at_b_policy / n, at_b_grid: sum.at_b_grid / n }
}

/// Mean and its standard error (sample standard deviation / √n) across seeds.
fn mean_and_se(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Fujimoto et al. (2018, §4) on a problem whose true values are known exactly: the actor
/// climbs the critic's gradient at B, so it settles where the critic's fit of the reward noise
/// is high; the bootstrap `Q′(B, π′(B))` carries that error back to A. Asserted, on the mean
/// over 24 seeds with the standard error across them (each seed its own data, networks and
/// sampling; DDPG and TD3 share a seed's data, so their difference is paired):
/// - DDPG's `Q(A, π(A))` exceeds the true value by more than 4 standard errors;
/// - the mechanism: at B the critic's error at the actor's action exceeds its error averaged
///   over a grid of actions by more than 4 standard errors (the fit is not high everywhere,
///   it is high where the actor looked);
/// - TD3's overestimation at A is below DDPG's by more than 4 standard errors of the paired
///   difference.
///
/// Measured when written (seeds 0–23): DDPG at A +1.069 ± 0.116 (9.3 SE); TD3 +0.575 ± 0.091;
/// DDPG − TD3 +0.495 ± 0.075 (6.6 SE); DDPG at B, error at π(B) +0.991 ± 0.093 against
/// −0.016 ± 0.036 over the grid (difference 11.4 SE). Four other sets of 24 seeds (from 100,
/// 200, 300, 400) gave DDPG 7.1–11.6 SE and DDPG − TD3 4.7–8.9 SE. TD3 still overestimates
/// here, and most of its reduction comes from target smoothing, not the twin minimum: on seeds
/// 0–23 TD3 with twin critics only (no smoothing, no delay) is below DDPG by +0.117 ± 0.041
/// (2.8 SE, not asserted), with smoothing only (one critic, no delay) by +0.359 ± 0.051 — on
/// one shared replay both critics fit the same noise, so their minimum removes little of it.
#[test]
fn ddpg_overestimates_and_td3_less_on_a_hand_filled_noisy_two_step() {
    let seeds: Vec<u64> = (0..24).collect();
    let ddpg: Vec<CriticErrors> =
        seeds.iter().map(|&s| train_on_hand_filled_replay(Algorithm::Ddpg, s)).collect();
    let td3: Vec<CriticErrors> =
        seeds.iter().map(|&s| train_on_hand_filled_replay(Algorithm::Td3, s)).collect();
    let stat = |runs: &[CriticErrors], f: fn(&CriticErrors) -> f64| {
        mean_and_se(&runs.iter().map(f).collect::<Vec<_>>())
    };
    let (ddpg_a, ddpg_a_se) = stat(&ddpg, |e| e.at_a);
    let (td3_a, td3_a_se) = stat(&td3, |e| e.at_a);
    let (ddpg_policy, ddpg_policy_se) = stat(&ddpg, |e| e.at_b_policy);
    let (ddpg_grid, ddpg_grid_se) = stat(&ddpg, |e| e.at_b_grid);
    let (selection, selection_se) = stat(&ddpg, |e| e.at_b_policy - e.at_b_grid);
    let paired: Vec<f64> = ddpg.iter().zip(&td3).map(|(d, t)| d.at_a - t.at_a).collect();
    let (gap, gap_se) = mean_and_se(&paired);
    eprintln!(
        "hand-filled two-step, {} seeds: DDPG Q(A) bias {ddpg_a:+.4} ± {ddpg_a_se:.4} ({:.1} SE); \
         TD3 {td3_a:+.4} ± {td3_a_se:.4}; DDPG − TD3 {gap:+.4} ± {gap_se:.4} ({:.1} SE)",
        seeds.len(),
        ddpg_a / ddpg_a_se,
        gap / gap_se
    );
    eprintln!(
        "DDPG at B: error at π(B) {ddpg_policy:+.4} ± {ddpg_policy_se:.4}, over the grid \
         {ddpg_grid:+.4} ± {ddpg_grid_se:.4}, difference {selection:+.4} ± {selection_se:.4} ({:.1} SE)",
        selection / selection_se
    );
    assert!(ddpg_a > 4.0 * ddpg_a_se, "DDPG Q(A) bias {ddpg_a} ± {ddpg_a_se}");
    assert!(
        selection > 4.0 * selection_se,
        "DDPG error at π(B) − over the grid: {selection} ± {selection_se}"
    );
    assert!(gap > 4.0 * gap_se, "DDPG − TD3 Q(A) bias {gap} ± {gap_se}");
}
