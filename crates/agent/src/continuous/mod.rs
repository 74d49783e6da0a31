//! Off-policy continuous control beside DQN: DDPG, TD3 and SAC as one actor-critic with switches.
//!
//! Why one learner with switches: DDPG, TD3 and SAC are DQN's replay and target networks
//! carried into an actor-critic, and they differ by a handful of mechanisms — twin critics with
//! the clipped minimum, target policy smoothing, a delayed actor, and a stochastic
//! maximum-entropy actor with a temperature. Each is a config switch here
//! ([`ContinuousConfig::mechanisms`]), so DDPG is TD3 with its switches off and the sweep
//! machinery can ablate any one of them on the same code path.
//!
//! What is shared with DQN, not copied: the [`crate::mlp::Mlp`] backend (plus its input
//! gradient, which the actor update needs for ∂Q/∂a), [`crate::adam::Adam`] and gradient
//! clipping, Polyak averaging ([`crate::mlp::polyak_update`]), the replay buffer's storage,
//! n-step walk and sampling ([`ContinuousReplay`] keeps only the action vectors beside it),
//! the seeding streams and RNG state capture, the safetensors reader/writer, the MSE loss.
//!
//! The environment is any [`gym::Env`] whose action space is a box in `[−1, 1]` (push-v1's
//! `planar-box`). The training loop is the one every learner runs ([`crate::Trainer`] over
//! [`crate::learner::Learner`]: collectors, training conditions, save and resume).

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod learner;
pub mod nets;
pub mod replay;

pub use checkpoint::{
    CONTINUOUS_CHECKPOINT_FORMAT, CONTINUOUS_STATE_FORMAT, CheckpointActor, load_checkpoint_actor,
};
pub use config::{Algorithm, ContinuousConfig, DdpgConfig, Mechanisms, PolicyKind, SacConfig, Td3Config};
pub use learner::{ActorCritic, ContinuousAudit, ContinuousUpdateStats};
pub use nets::{Actor, ActorKind, Critic};
pub use replay::ContinuousReplay;

/// The one training loop ([`crate::Trainer`]) over an actor-critic.
pub type ContinuousTrainer = crate::trainer::Trainer<ActorCritic>;
/// What [`ContinuousTrainer::run_until`] reports as it goes.
pub type ContinuousEvent<'a, I = ()> = crate::trainer::TrainEvent<'a, ActorCritic, I>;

use crate::error::AgentError;
use rand::Rng;

/// `Ok` when `action` has `action_dim` finite values; else [`AgentError::Shape`] or
/// [`AgentError::NonFiniteAction`] naming `what` (where the action was given).
/// The check is [`gym::ActionSpace::check`] on the box `[−1, 1]^action_dim`.
pub fn check_action(what: &str, action: &[f32], action_dim: usize) -> Result<(), AgentError> {
    let space = gym::ActionSpace::Box { dim: action_dim, low: -1.0, high: 1.0 };
    match space.check(gym::ActionRef::Vector(action)) {
        Ok(()) => Ok(()),
        Err(gym::ActionError::Length { expected, got }) => {
            Err(AgentError::shape(format!("{what} action"), expected, got))
        }
        Err(gym::ActionError::NonFinite { index, value }) => {
            Err(AgentError::NonFiniteAction { what: what.to_string(), index, value })
        }
        Err(other) => Err(AgentError::Env(other.into())),
    }
}

/// One standard normal draw by Box–Muller (two uniforms per draw, the sine half discarded, so a
/// draw's RNG consumption is fixed and the stream position is a function of the draw count).
pub fn standard_normal<R: Rng>(rng: &mut R) -> f32 {
    // 1 − u ∈ (0, 1]: the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeding::stream_rng;

    #[test]
    fn check_action_names_length_and_non_finite_values() {
        assert!(check_action("env step", &[0.5, -1.0], 2).is_ok());
        let err = check_action("env step", &[0.5], 2).unwrap_err();
        assert!(matches!(err, AgentError::Shape { expected: 2, got: 1, .. }), "{err}");
        let err = check_action("env step", &[0.5, f32::NAN], 2).unwrap_err();
        assert!(matches!(err, AgentError::NonFiniteAction { index: 1, .. }), "{err}");
        assert!(err.to_string().contains("env step"), "{err}");
        assert!(check_action("x", &[f32::INFINITY, 0.0], 2).is_err());
    }

    #[test]
    fn standard_normal_has_unit_moments() {
        let mut rng = stream_rng(3, 77);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| f64::from(standard_normal(&mut rng))).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let within_one = xs.iter().filter(|x| x.abs() < 1.0).count() as f64 / n as f64;
        // Standard errors: mean 0.0022, variance 0.0032; P(|z| < 1) = 0.6827 ± 0.001.
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.015, "mean {mean} var {var}");
        assert!((within_one - 0.6827).abs() < 0.005, "{within_one}");
    }
}
