//! The Bellman backup in its two forms: tabular (the textbook rule, as a reference) and the
//! bootstrap values DQN uses (plain max and double-Q).
//!
//! Why here: these few lines are the definition everything else must agree with; keeping them
//! apart from buffers and networks makes them easy to read and to test by hand.

/// Result of one tabular Q-learning update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TabularUpdate {
    /// `y = r + γ · (1 − terminated) · max_a' Q(s', a')`.
    pub target: f64,
    /// `δ = y − Q(s, a)`.
    pub td_error: f64,
    /// `Q(s, a) + α · δ`.
    pub updated_q: f64,
}

/// One tabular Q-learning step (Watkins): `Q(s, a) ← Q(s, a) + α (r + γ max_a' Q(s', a') − Q(s, a))`,
/// with no bootstrap when the transition `terminated` (a truncation still bootstraps).
///
/// ```
/// use agent::bellman::tabular_q_update;
/// let u = tabular_q_update(0.40, -0.10, &[0.20, 0.80, 0.35], false, 0.90, 0.25);
/// assert!((u.target - 0.62).abs() < 1e-12);     // −0.10 + 0.90 · 0.80
/// assert!((u.td_error - 0.22).abs() < 1e-12);   // 0.62 − 0.40
/// assert!((u.updated_q - 0.455).abs() < 1e-12); // 0.40 + 0.25 · 0.22
/// ```
pub fn tabular_q_update(
    q: f64,
    reward: f64,
    next_q: &[f64],
    terminated: bool,
    gamma: f64,
    alpha: f64,
) -> TabularUpdate {
    let best_next = next_q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let target = if terminated || next_q.is_empty() { reward } else { reward + gamma * best_next };
    let td_error = target - q;
    TabularUpdate { target, td_error, updated_q: q + alpha * td_error }
}

/// Plain DQN bootstrap: `max_a Q_target(s', a)`.
pub fn max_bootstrap(q_target_next: &[f32]) -> f32 {
    q_target_next.iter().copied().fold(f32::NEG_INFINITY, f32::max)
}

/// Double-Q bootstrap (van Hasselt et al. 2016): the online net picks the action, the target
/// net values it: `Q_target(s', argmax_a Q_online(s', a))`.
pub fn double_bootstrap(q_online_next: &[f32], q_target_next: &[f32]) -> f32 {
    q_target_next[crate::nets::qnet::argmax(q_online_next)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn termination_drops_the_bootstrap_truncation_keeps_it() {
        let next = [1.0, 3.0];
        let truncated = tabular_q_update(0.0, 1.0, &next, false, 0.5, 1.0);
        let terminated = tabular_q_update(0.0, 1.0, &next, true, 0.5, 1.0);
        assert_eq!(truncated.target, 2.5);
        assert_eq!(terminated.target, 1.0);
    }

    #[test]
    fn double_bootstrap_uses_the_online_argmax() {
        let online = [0.1, 0.9, 0.5];
        let target = [2.0, -1.0, 3.0];
        assert_eq!(max_bootstrap(&target), 3.0);
        assert_eq!(double_bootstrap(&online, &target), -1.0);
    }
}
