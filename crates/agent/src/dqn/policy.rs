//! The greedy policy an evaluation plays: argmax of a Q-network, with its last Q-values for
//! the evaluator's value fields.

use crate::error::AgentError;
use crate::nets::mlp::MlpQNetwork;
use crate::nets::qnet::{QNetwork, argmax};

/// Greedy evaluation policy over a Q-network.
#[derive(Debug, Clone)]
pub struct GreedyPolicy<Q: QNetwork = MlpQNetwork> {
    net: Q,
    q: Vec<f32>,
}

impl<Q: QNetwork> GreedyPolicy<Q> {
    /// Acts greedily with `net`.
    pub fn new(net: Q) -> Self {
        let q = vec![0.0; net.n_actions()];
        Self { net, q }
    }

    /// Q-values of the last observation acted on.
    pub fn last_q_values(&self) -> &[f32] {
        &self.q
    }

    /// The network.
    pub fn network(&self) -> &Q {
        &self.net
    }
}

impl<Q: QNetwork> gym::Policy for GreedyPolicy<Q> {
    /// `argmax_a Q(obs, a)`; an observation of another length than the network's is an error.
    fn act(&mut self, obs: &[f32]) -> Result<gym::Action, String> {
        if obs.len() != self.net.obs_dim() {
            return Err(AgentError::shape("observation", self.net.obs_dim(), obs.len()).to_string());
        }
        self.net.forward(obs, 1, &mut self.q);
        Ok(gym::Action::Index(argmax(&self.q)))
    }

    fn name(&self) -> &str {
        "dqn"
    }
}
