//! Replay for continuous actions: the DQN's buffer plus one action vector per transition.
//!
//! Why a wrapper and not a second buffer: the shared [`ReplayBuffer`] already stores each
//! observation once, keeps true final observations across episode ends and wrap-around, and
//! walks n-step returns. Only the action differs, so this keeps the vectors in a parallel ring
//! indexed by the same buffer index (the index a push writes is the buffer's `head` before it)
//! and gathers them by the sampled rows' `indices`. The shared buffer's action slot holds 0.

use crate::error::ReplayError;
use crate::replay::{Minibatch, ReplayBuffer, ReplaySnapshot, Tag};
use rand::Rng;

/// `Ok` when `action` has `action_dim` finite values; else [`ReplayError::Shape`] or
/// [`ReplayError::NonFiniteAction`] naming `what` (where the action was given).
/// The check is [`gym::ActionSpace::check`] on the box `[−1, 1]^action_dim`.
pub fn check_action(what: &str, action: &[f32], action_dim: usize) -> Result<(), ReplayError> {
    let space = gym::ActionSpace::Box { dim: action_dim, low: -1.0, high: 1.0 };
    match space.check(gym::ActionRef::Vector(action)) {
        Ok(()) => Ok(()),
        Err(gym::ActionError::Length { expected, got }) => {
            Err(ReplayError::shape(format!("{what} action"), expected, got))
        }
        Err(gym::ActionError::NonFinite { index, value }) => {
            Err(ReplayError::NonFiniteAction { what: what.to_string(), index, value })
        }
        Err(other) => Err(ReplayError::Action(other)),
    }
}

/// A [`ReplayBuffer`] with an `action_dim`-long action per transition.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousReplay {
    inner: ReplayBuffer,
    action_dim: usize,
    actions: Vec<f32>,
}

impl ContinuousReplay {
    /// An empty buffer for `capacity` transitions.
    pub fn new(capacity: usize, obs_dim: usize, action_dim: usize) -> Self {
        Self {
            inner: ReplayBuffer::new(capacity, obs_dim),
            action_dim,
            actions: vec![0.0; capacity * action_dim],
        }
    }

    /// The shared buffer (observations, rewards, flags, tags).
    pub fn inner(&self) -> &ReplayBuffer {
        &self.inner
    }

    /// Action length.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.inner.len()
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// The action of transition `i` (buffer index).
    pub fn action_of(&self, i: usize) -> &[f32] {
        &self.actions[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Stores one transition (see [`ReplayBuffer::push`]); an action of the wrong length or with
    /// a non-finite value is refused before anything is written.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f64,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<(), ReplayError> {
        check_action("replay push", action, self.action_dim)?;
        let i = self.inner.head();
        self.inner.push(obs, 0, reward, next_obs, terminated, truncated)?;
        self.actions[i * self.action_dim..(i + 1) * self.action_dim].copy_from_slice(action);
        Ok(())
    }

    /// Tags the newest transition.
    pub fn tag_newest(&mut self, tag: Tag) {
        self.inner.tag_newest(tag);
    }

    /// Uniform sample with replacement (the shared sampler), the rows' actions into `actions`
    /// (`out.len() × action_dim`).
    pub fn sample_into<R: Rng>(
        &self,
        rng: &mut R,
        n_step: u32,
        gamma: f64,
        out: &mut Minibatch,
        actions: &mut [f32],
    ) {
        self.inner.sample_into(rng, n_step, gamma, out);
        let k = self.action_dim;
        for (row, &i) in actions.chunks_exact_mut(k).zip(&out.indices) {
            row.copy_from_slice(self.action_of(i));
        }
    }

    /// The contents, oldest first: the shared snapshot and the actions (`len × action_dim`).
    pub fn snapshot(&self) -> (ReplaySnapshot, Vec<f32>) {
        let mut actions = Vec::with_capacity(self.len() * self.action_dim);
        for i in self.inner.indices_oldest_first() {
            actions.extend_from_slice(self.action_of(i));
        }
        (self.inner.snapshot(), actions)
    }

    /// Rebuilds a buffer from [`ContinuousReplay::snapshot`] at the same buffer indices.
    pub fn from_snapshot(
        capacity: usize,
        obs_dim: usize,
        action_dim: usize,
        head: usize,
        snap: &ReplaySnapshot,
        actions: &[f32],
    ) -> Result<Self, ReplayError> {
        let inner = ReplayBuffer::from_snapshot(capacity, obs_dim, head, snap)?;
        if actions.len() != inner.len() * action_dim {
            return Err(ReplayError::shape(
                "replay/continuous_actions",
                inner.len() * action_dim,
                actions.len(),
            ));
        }
        let mut buf = Self { inner, action_dim, actions: vec![0.0; capacity * action_dim] };
        for (k, i) in buf.inner.indices_oldest_first().into_iter().enumerate() {
            buf.actions[i * action_dim..(i + 1) * action_dim]
                .copy_from_slice(&actions[k * action_dim..(k + 1) * action_dim]);
        }
        Ok(buf)
    }

    /// Index where the next transition will be written.
    pub fn head(&self) -> usize {
        self.inner.head()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::seed::stream_rng;

    #[test]
    fn check_action_names_length_and_non_finite_values() {
        assert!(check_action("env step", &[0.5, -1.0], 2).is_ok());
        let err = check_action("env step", &[0.5], 2).unwrap_err();
        assert!(matches!(err, ReplayError::Shape { expected: 2, got: 1, .. }), "{err}");
        let err = check_action("env step", &[0.5, f32::NAN], 2).unwrap_err();
        assert!(matches!(err, ReplayError::NonFiniteAction { index: 1, .. }), "{err}");
        assert!(err.to_string().contains("env step"), "{err}");
        assert!(check_action("x", &[f32::INFINITY, 0.0], 2).is_err());
    }

    #[test]
    fn sampled_actions_belong_to_their_rows_across_wraparound_and_resume() {
        let mut buf = ContinuousReplay::new(8, 1, 2);
        // Transition t: obs [t], action [t/10, −t/10], episodes of 3 steps.
        let push = |buf: &mut ContinuousReplay, t: usize| {
            let x = t as f32;
            let end = t % 3 == 2;
            buf.push(&[x], &[x / 10.0, -x / 10.0], 0.0, &[x + 1.0], end, false).unwrap();
        };
        for t in 0..21 {
            push(&mut buf, t);
        }
        let mut rng = stream_rng(1, 9);
        let mut mb = Minibatch::new(32, 1);
        let mut acts = vec![0.0; 64];
        buf.sample_into(&mut rng, 1, 0.9, &mut mb, &mut acts);
        for r in 0..32 {
            let x = mb.obs[r];
            assert!(x >= 13.0, "only the last 8 transitions remain: {x}");
            assert_eq!(&acts[2 * r..2 * r + 2], &[x / 10.0, -x / 10.0]);
        }
        let (snap, a) = buf.snapshot();
        let restored = ContinuousReplay::from_snapshot(8, 1, 2, buf.head(), &snap, &a).unwrap();
        // Slot numbering of final observations is not part of the state: compare contents.
        assert_eq!(restored.snapshot(), buf.snapshot());
        let (mut m1, mut m2) = (Minibatch::new(16, 1), Minibatch::new(16, 1));
        let (mut a1, mut a2) = (vec![0.0; 32], vec![0.0; 32]);
        buf.sample_into(&mut stream_rng(2, 9), 2, 0.9, &mut m1, &mut a1);
        restored.sample_into(&mut stream_rng(2, 9), 2, 0.9, &mut m2, &mut a2);
        assert_eq!((m1, a1), (m2, a2));
        let err = ContinuousReplay::from_snapshot(8, 1, 2, buf.head(), &snap, &a[1..]).unwrap_err();
        assert!(err.to_string().contains("replay/continuous_actions"), "{err}");
    }

    #[test]
    fn bad_actions_are_refused_before_anything_is_stored() {
        let mut buf = ContinuousReplay::new(4, 1, 2);
        let err = buf.push(&[0.0], &[f32::NAN, 0.0], 0.0, &[1.0], false, false).unwrap_err();
        assert!(matches!(err, ReplayError::NonFiniteAction { index: 0, .. }), "{err}");
        let err = buf.push(&[0.0], &[0.0], 0.0, &[1.0], false, false).unwrap_err();
        assert!(matches!(err, ReplayError::Shape { expected: 2, got: 1, .. }), "{err}");
        assert!(buf.is_empty());
    }
}
