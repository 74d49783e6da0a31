//! Uniform experience replay that stores each observation once yet keeps true final states.
//!
//! Why this design: like SB3's `optimize_memory_usage`, the next observation of transition `i` is
//! the observation of transition `i + 1`, so memory is one observation per transition. SB3's
//! version is wrong at episode ends (the next episode's first observation overwrites the final
//! one). Here a transition that ends an episode (terminated *or* truncated) keeps its true final
//! observation in a separate slot, and the newest transition keeps its next observation in a
//! one-row tail, so a sampled `next_obs` is always exactly what the environment returned —
//! across episode boundaries and wrap-around.
//!
//! n-step returns are assembled at sampling time by walking forward from the sampled index:
//! the walk stops at a termination (no bootstrap), at a truncation (bootstrap from the stored
//! final observation) and at the newest transition (a shorter, still correct, return).
//!
//! An observation with an image ([`gym::ObsLayout`]) keeps its vector here and its frames in a
//! [`FrameStore`], each frame once, as bytes; a sampled row holds the whole observation again.

use crate::error::ReplayError;
use crate::frames::{FrameSnapshot, FrameStore};
use gym::ObsLayout;
use rand::Rng;

const NO_SLOT: u32 = u32::MAX;

/// A fixed-capacity ring of transitions.
/// Provenance of a stored transition: (training episode, step within it, training condition
/// tag). The trainer fills it; the condition tag is what its
/// training-condition schedule returned for the episode (the component index of a
/// `[[training_conditions]]` list, 0 without one).
pub type Tag = [u32; TAG_LEN];
/// Values in a [`Tag`].
pub const TAG_LEN: usize = 3;

#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    layout: ObsLayout,
    obs_dim: usize,
    /// Values of a stored row: the whole observation, or its vector part with an image.
    row_dim: usize,
    capacity: usize,
    /// `obs[i]`: the observation at which action `i` was taken (its vector part with an image).
    obs: Vec<f32>,
    /// The frames of image observations.
    frames: Option<FrameStore>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    /// Slot in `final_obs` of an episode-ending transition's next observation, else `NO_SLOT`.
    final_slot: Vec<u32>,
    final_obs: Vec<f32>,
    free_slots: Vec<u32>,
    /// Final slots made so far (`final_obs` holds this many rows).
    slots_made: u32,
    /// Next observation of the newest transition when it did not end its episode.
    tail_next_obs: Vec<f32>,
    /// Caller-chosen provenance of each transition ([`Tag`]), for audit records of sampled
    /// batches.
    tags: Vec<Tag>,
    head: usize,
    len: usize,
    /// Transitions pushed since this buffer was made or restored ([`ReplayBuffer::pushed`]).
    pushed: u64,
}

/// A sampled minibatch, row-major, with the n-step target's parts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Minibatch {
    /// Observations `batch × obs_dim`.
    pub obs: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<usize>,
    /// Discounted reward sum `Σ_{k<m} γᵏ r_{t+k}` over the `m ≤ n` steps used.
    pub rewards: Vec<f32>,
    /// Observation to bootstrap from (`batch × obs_dim`): the env's next observation after `m`
    /// steps (the true final observation at an episode end).
    pub next_obs: Vec<f32>,
    /// 1 where the walk hit a termination (no bootstrap), 0 otherwise (truncation bootstraps).
    pub terminated: Vec<f32>,
    /// `γᵐ`, the bootstrap's discount.
    pub discounts: Vec<f32>,
    /// Buffer index of each row's first transition.
    pub indices: Vec<usize>,
}

impl Minibatch {
    /// Empty buffers for `batch` rows of `obs_dim` (reused across updates).
    pub fn new(batch: usize, obs_dim: usize) -> Self {
        Self {
            obs: vec![0.0; batch * obs_dim],
            actions: vec![0; batch],
            rewards: vec![0.0; batch],
            next_obs: vec![0.0; batch * obs_dim],
            terminated: vec![0.0; batch],
            discounts: vec![0.0; batch],
            indices: vec![0; batch],
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// The rows before `mid` and from `mid` on, each as mutable slices (`obs_dim` wide rows).
    fn split_rows(&mut self, mid: usize, obs_dim: usize) -> [MinibatchRows<'_>; 2] {
        let (obs_lo, obs_hi) = self.obs.split_at_mut(mid * obs_dim);
        let (next_lo, next_hi) = self.next_obs.split_at_mut(mid * obs_dim);
        let (actions_lo, actions_hi) = self.actions.split_at_mut(mid);
        let (rewards_lo, rewards_hi) = self.rewards.split_at_mut(mid);
        let (terminated_lo, terminated_hi) = self.terminated.split_at_mut(mid);
        let (discounts_lo, discounts_hi) = self.discounts.split_at_mut(mid);
        let (indices_lo, indices_hi) = self.indices.split_at(mid);
        [
            MinibatchRows {
                obs: obs_lo,
                next_obs: next_lo,
                actions: actions_lo,
                rewards: rewards_lo,
                terminated: terminated_lo,
                discounts: discounts_lo,
                indices: indices_lo,
            },
            MinibatchRows {
                obs: obs_hi,
                next_obs: next_hi,
                actions: actions_hi,
                rewards: rewards_hi,
                terminated: terminated_hi,
                discounts: discounts_hi,
                indices: indices_hi,
            },
        ]
    }
}

/// A range of a [`Minibatch`]'s rows, whose buffer indices are already drawn: one part of
/// [`ReplayBuffer::fill_rows`]'s split.
struct MinibatchRows<'a> {
    obs: &'a mut [f32],
    next_obs: &'a mut [f32],
    actions: &'a mut [usize],
    rewards: &'a mut [f32],
    terminated: &'a mut [f32],
    discounts: &'a mut [f32],
    indices: &'a [usize],
}

/// The arrays of a buffer in chronological order (oldest first), for trainer-state files.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySnapshot {
    /// `len × obs_dim` observations.
    pub obs: Vec<f32>,
    /// Actions.
    pub actions: Vec<u32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Termination flags.
    pub terminated: Vec<u8>,
    /// Truncation flags.
    pub truncated: Vec<u8>,
    /// Final next observations of the episode-ending transitions, in chronological order.
    pub final_obs: Vec<f32>,
    /// Next observation of the newest transition (zeros if it ended its episode or none exist).
    pub tail_next_obs: Vec<f32>,
    /// Tags ([`ReplayBuffer::tag`]), `len × TAG_LEN` values (older state files hold `len × 2`,
    /// without the condition; [`ReplayBuffer::from_snapshot`] reads both).
    pub tags: Vec<u32>,
    /// The frames of image observations (whose rows above hold only the vector part).
    pub frames: Option<FrameSnapshot>,
}

impl ReplayBuffer {
    /// Bytes [`ReplayBuffer::new`] allocates for `capacity` transitions of `obs_dim`-long
    /// observations (the per-transition arrays; final observations of episode ends come on top
    /// as episodes end). `None` when the product overflows `u64`.
    pub fn bytes_needed(capacity: usize, obs_dim: usize) -> Option<u64> {
        use std::mem::size_of;
        let per_transition = obs_dim as u64 * size_of::<f32>() as u64
            + (size_of::<u32>()
                + size_of::<f32>()
                + 2 * size_of::<bool>()
                + size_of::<u32>()
                + size_of::<Tag>()) as u64;
        (capacity as u64).checked_mul(per_transition)
    }

    /// [`ReplayBuffer::bytes_needed`] for observations of `layout`: the vector part as `f32`,
    /// each frame once as bytes.
    pub fn bytes_needed_for(capacity: usize, layout: ObsLayout) -> Option<u64> {
        let rows = Self::bytes_needed(capacity, layout.vector)?;
        match layout.image {
            None => Some(rows),
            Some(image) => rows.checked_add(FrameStore::bytes_needed(image, capacity)?),
        }
    }

    /// An empty buffer for `capacity` transitions of `obs_dim`-long observations.
    pub fn new(capacity: usize, obs_dim: usize) -> Self {
        Self::with_layout(capacity, ObsLayout::flat(obs_dim))
    }

    /// An empty buffer for `capacity` transitions of observations of `layout`.
    pub fn with_layout(capacity: usize, layout: ObsLayout) -> Self {
        let row_dim = if layout.image.is_some() { layout.vector } else { layout.len() };
        Self {
            layout,
            obs_dim: layout.len(),
            row_dim,
            capacity,
            obs: vec![0.0; capacity * row_dim],
            frames: layout.image.map(|image| FrameStore::new(image, capacity)),
            actions: vec![0; capacity],
            rewards: vec![0.0; capacity],
            terminated: vec![false; capacity],
            truncated: vec![false; capacity],
            final_slot: vec![NO_SLOT; capacity],
            final_obs: Vec::new(),
            free_slots: Vec::new(),
            slots_made: 0,
            tail_next_obs: vec![0.0; row_dim],
            tags: vec![[0; TAG_LEN]; capacity],
            head: 0,
            len: 0,
            pushed: 0,
        }
    }

    /// Tags the newest transition (see [`ReplayBuffer::tag`]). No-op on an empty buffer.
    pub fn tag_newest(&mut self, tag: Tag) {
        if let Some(i) = self.newest() {
            self.tags[i] = tag;
        }
    }

    /// `(terminated, truncated)` of transition `i`.
    pub fn flags(&self, i: usize) -> (bool, bool) {
        (self.terminated[i], self.truncated[i])
    }

    /// The tag of transition `i` (what [`ReplayBuffer::tag_newest`] set; zeros if never set).
    pub fn tag(&self, i: usize) -> Tag {
        self.tags[i]
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum transitions stored.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// What an observation row holds.
    pub fn layout(&self) -> ObsLayout {
        self.layout
    }

    fn newest(&self) -> Option<usize> {
        (self.len > 0).then(|| (self.head + self.capacity - 1) % self.capacity)
    }

    /// The stored row of transition `i`: its observation, or the vector part with an image.
    fn row(&self, i: usize) -> &[f32] {
        &self.obs[i * self.row_dim..(i + 1) * self.row_dim]
    }

    /// The frame number of transition `i`'s observation in the [`FrameStore`].
    fn frame_number(&self, frames: &FrameStore, i: usize) -> u64 {
        let oldest = if self.len == self.capacity { self.head } else { 0 };
        let position = (i + self.capacity - oldest) % self.capacity;
        frames.count() - self.len as u64 + position as u64
    }

    /// Stores one transition. `obs` must be the previous transition's `next_obs` unless that one
    /// ended its episode (else [`ReplayError::ReplayDiscontinuity`]).
    pub fn push(
        &mut self,
        obs: &[f32],
        action: usize,
        reward: f64,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<(), ReplayError> {
        let d = self.obs_dim;
        if obs.len() != d {
            return Err(ReplayError::shape("replay obs", d, obs.len()));
        }
        if next_obs.len() != d {
            return Err(ReplayError::shape("replay next_obs", d, next_obs.len()));
        }
        let action = u32::try_from(action)
            .map_err(|_| ReplayError::ActionOutOfRange { action, n_actions: u32::MAX as usize })?;
        let v = self.row_dim;
        let prev = self.newest();
        let continues = prev.is_some_and(|prev| !(self.terminated[prev] || self.truncated[prev]));
        if continues {
            let same = obs[..v].iter().zip(&self.tail_next_obs).all(|(a, b)| a.to_bits() == b.to_bits());
            if !same {
                return Err(ReplayError::ReplayDiscontinuity);
            }
        }
        let i = self.head;
        // The final slot this transition will take if it ends its episode (a free one, or a
        // new one past the last), decided before the frames are stored.
        let ends = terminated || truncated;
        let reused = if self.final_slot[i] != NO_SLOT { Some(self.final_slot[i]) } else { None };
        let next_slot = reused.or_else(|| self.free_slots.last().copied()).unwrap_or(self.slots_made);
        if let Some(frames) = &mut self.frames {
            frames.push(&obs[v..], &next_obs[v..], continues, ends.then_some(next_slot as usize))?;
        }
        if let Some(slot) = reused {
            self.free_slots.push(slot);
            self.final_slot[i] = NO_SLOT;
        }
        self.obs[i * v..(i + 1) * v].copy_from_slice(&obs[..v]);
        self.actions[i] = action;
        self.rewards[i] = reward as f32;
        self.terminated[i] = terminated;
        self.truncated[i] = truncated;
        if ends {
            let slot = match self.free_slots.pop() {
                Some(s) => s,
                None => {
                    self.final_obs.resize(self.final_obs.len() + v, 0.0);
                    self.slots_made += 1;
                    self.slots_made - 1
                }
            };
            debug_assert_eq!(slot, next_slot, "the final slot the frames were stored under");
            let s = slot as usize;
            self.final_obs[s * v..(s + 1) * v].copy_from_slice(&next_obs[..v]);
            self.final_slot[i] = slot;
        } else {
            self.tail_next_obs.copy_from_slice(&next_obs[..v]);
        }
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
        Ok(())
    }

    /// The stored row of transition `i`'s next observation.
    fn next_row(&self, i: usize) -> &[f32] {
        let v = self.row_dim;
        let slot = self.final_slot[i];
        if slot != NO_SLOT {
            let s = slot as usize;
            &self.final_obs[s * v..(s + 1) * v]
        } else if Some(i) == self.newest() {
            &self.tail_next_obs
        } else {
            self.row((i + 1) % self.capacity)
        }
    }

    /// Writes transition `i`'s observation into `out` (`obs_dim` values).
    fn write_obs(&self, i: usize, out: &mut [f32]) {
        let v = self.row_dim;
        out[..v].copy_from_slice(self.row(i));
        if let Some(frames) = &self.frames {
            frames.write_obs(self.frame_number(frames, i), &mut out[v..]);
        }
    }

    /// Writes transition `i`'s next observation into `out` (`obs_dim` values).
    fn write_next_obs(&self, i: usize, out: &mut [f32]) {
        let v = self.row_dim;
        out[..v].copy_from_slice(self.next_row(i));
        if let Some(frames) = &self.frames {
            let slot = (self.final_slot[i] != NO_SLOT).then_some(self.final_slot[i] as usize);
            let newest = Some(i) == self.newest();
            frames.write_next_obs(self.frame_number(frames, i), slot, newest, &mut out[v..]);
        }
    }

    /// The next observation of transition `i` exactly as the environment returned it.
    pub fn next_obs_of(&self, i: usize) -> Vec<f32> {
        let mut out = vec![0.0; self.obs_dim];
        self.write_next_obs(i, &mut out);
        out
    }

    /// The observation of transition `i` (buffer index).
    pub fn obs_of(&self, i: usize) -> Vec<f32> {
        let mut out = vec![0.0; self.obs_dim];
        self.write_obs(i, &mut out);
        out
    }

    /// Fills row `r` of `out` with the `n`-step transition starting at buffer index `i`.
    fn fill_row(&self, out: &mut MinibatchRows<'_>, r: usize, n: u32, gamma: f64) {
        let d = self.obs_dim;
        let i = out.indices[r];
        self.write_obs(i, &mut out.obs[r * d..(r + 1) * d]);
        out.actions[r] = self.actions[i] as usize;
        let newest = self.newest();
        let mut idx = i;
        let mut ret = 0.0f64;
        let mut discount = 1.0f64;
        let mut terminated = false;
        for k in 0..n {
            ret += discount * f64::from(self.rewards[idx]);
            discount *= gamma;
            if self.terminated[idx] {
                terminated = true;
                break;
            }
            if self.truncated[idx] || Some(idx) == newest || k + 1 == n {
                break;
            }
            idx = (idx + 1) % self.capacity;
        }
        out.rewards[r] = ret as f32;
        out.discounts[r] = discount as f32;
        out.terminated[r] = if terminated { 1.0 } else { 0.0 };
        self.write_next_obs(idx, &mut out.next_obs[r * d..(r + 1) * d]);
    }

    /// Uniform sample with replacement of `out.len()` rows (as SB3), `n`-step returns with `gamma`.
    pub fn sample_into<R: Rng>(&self, rng: &mut R, n_step: u32, gamma: f64, out: &mut Minibatch) {
        assert!(self.len > 0, "sampling an empty replay buffer");
        for i in &mut out.indices {
            // Every index in 0..len is a stored transition (when full, len = capacity).
            *i = rng.random_range(0..self.len);
        }
        self.fill_rows(out, n_step, gamma);
    }

    /// Fills every row of `out` from its drawn buffer index, as two row ranges
    /// ([`nn::parallel::split`]; rows are independent): random reads of the buffer that would
    /// otherwise run on one core while the other waits.
    pub(crate) fn fill_rows(&self, out: &mut Minibatch, n_step: u32, gamma: f64) {
        let mid = nn::parallel::split_point(out.len());
        nn::parallel::split(out.split_rows(mid, self.obs_dim), |mut rows| {
            for r in 0..rows.indices.len() {
                self.fill_row(&mut rows, r, n_step, gamma);
            }
        });
    }

    /// The most recent `out.len()` transitions, oldest first (`replay = off`). Requires that
    /// many stored.
    pub fn recent_into(&self, n_step: u32, gamma: f64, out: &mut Minibatch) {
        let b = out.len();
        assert!(self.len >= b, "recent_into: only {} of {b} transitions stored", self.len);
        for (r, i) in out.indices.iter_mut().enumerate() {
            *i = (self.head + self.capacity - b + r) % self.capacity;
        }
        self.fill_rows(out, n_step, gamma);
    }

    /// Buffer indices in chronological order.
    fn chronological(&self) -> impl Iterator<Item = usize> + '_ {
        let start = if self.len == self.capacity { self.head } else { 0 };
        (0..self.len).map(move |k| (start + k) % self.capacity)
    }

    /// The contents, oldest first (slot numbering is not part of the state).
    pub fn snapshot(&self) -> ReplaySnapshot {
        let d = self.row_dim;
        let mut s = ReplaySnapshot {
            obs: Vec::with_capacity(self.len * d),
            actions: Vec::with_capacity(self.len),
            rewards: Vec::with_capacity(self.len),
            terminated: Vec::with_capacity(self.len),
            truncated: Vec::with_capacity(self.len),
            final_obs: Vec::new(),
            tail_next_obs: self.tail_next_obs.clone(),
            tags: Vec::with_capacity(TAG_LEN * self.len),
            frames: None,
        };
        for i in self.chronological() {
            s.obs.extend_from_slice(self.row(i));
            s.actions.push(self.actions[i]);
            s.rewards.push(self.rewards[i]);
            s.terminated.push(u8::from(self.terminated[i]));
            s.truncated.push(u8::from(self.truncated[i]));
            s.tags.extend_from_slice(&self.tags[i]);
            if self.final_slot[i] != NO_SLOT {
                s.final_obs.extend_from_slice(self.next_row(i));
            }
        }
        s.frames = self.frames.as_ref().map(|frames| {
            let slots = self
                .chronological()
                .filter_map(|i| (self.final_slot[i] != NO_SLOT).then_some(self.final_slot[i] as usize));
            frames.snapshot(self.len, slots)
        });
        s
    }

    /// Rebuilds a buffer from a [`ReplaySnapshot`]: the same transitions at the same buffer
    /// indices, so sampling with the same RNG state draws the same rows.
    pub fn from_snapshot(
        capacity: usize,
        obs_dim: usize,
        head: usize,
        snap: &ReplaySnapshot,
    ) -> Result<Self, ReplayError> {
        Self::from_snapshot_with(capacity, ObsLayout::flat(obs_dim), head, snap)
    }

    /// [`ReplayBuffer::from_snapshot`] for observations of `layout`.
    pub fn from_snapshot_with(
        capacity: usize,
        layout: ObsLayout,
        head: usize,
        snap: &ReplaySnapshot,
    ) -> Result<Self, ReplayError> {
        let mut buf = Self::with_layout(capacity, layout);
        let obs_dim = buf.row_dim;
        let len = snap.actions.len();
        let check = |what: &str, expected: usize, got: usize| {
            if expected == got { Ok(()) } else { Err(ReplayError::shape(what, expected, got)) }
        };
        check("replay/obs", len * obs_dim, snap.obs.len())?;
        check("replay/rewards", len, snap.rewards.len())?;
        check("replay/terminated", len, snap.terminated.len())?;
        check("replay/truncated", len, snap.truncated.len())?;
        check("replay/tail_next_obs", obs_dim, snap.tail_next_obs.len())?;
        let tag_len = if snap.tags.len() == 2 * len && len > 0 { 2 } else { TAG_LEN };
        check("replay/tags", tag_len * len, snap.tags.len())?;
        if len > capacity || head >= capacity.max(1) || (len < capacity && head != len) {
            return Err(ReplayError::Metadata(format!(
                "replay: len {len}, head {head} inconsistent with capacity {capacity}"
            )));
        }
        let ends = snap.terminated.iter().zip(&snap.truncated).filter(|(a, b)| **a != 0 || **b != 0).count();
        check("replay/final_obs", ends * obs_dim, snap.final_obs.len())?;
        buf.frames = match (layout.image, &snap.frames) {
            (None, None) => None,
            (Some(image), Some(frames)) => {
                Some(FrameStore::from_snapshot(image, capacity, len, ends, frames)?)
            }
            (want, _) => {
                return Err(ReplayError::Metadata(format!(
                    "replay: the state holds {} frames, the observations {}",
                    if want.is_some() { "no" } else { "image" },
                    layout
                )));
            }
        };
        buf.len = len;
        buf.head = head;
        buf.pushed = len as u64;
        buf.tail_next_obs.copy_from_slice(&snap.tail_next_obs);
        let order: Vec<usize> = buf.chronological().collect();
        let mut next_final = 0;
        for (k, &i) in order.iter().enumerate() {
            buf.obs[i * obs_dim..(i + 1) * obs_dim]
                .copy_from_slice(&snap.obs[k * obs_dim..(k + 1) * obs_dim]);
            buf.actions[i] = snap.actions[k];
            buf.rewards[i] = snap.rewards[k];
            buf.terminated[i] = snap.terminated[k] != 0;
            buf.truncated[i] = snap.truncated[k] != 0;
            let t = &snap.tags[tag_len * k..tag_len * (k + 1)];
            buf.tags[i] = [t[0], t[1], t.get(2).copied().unwrap_or(0)];
            if buf.terminated[i] || buf.truncated[i] {
                buf.final_slot[i] = next_final as u32;
                next_final += 1;
            }
        }
        buf.final_obs = snap.final_obs.clone();
        buf.slots_made = ends as u32;
        Ok(buf)
    }

    /// Pushes since [`ReplayBuffer::new`], or since [`ReplayBuffer::from_snapshot`], which
    /// counts the restored transitions as pushed (`len`): a monotone counter that tells a sampler
    /// beside the buffer ([`crate::prioritized::PrioritizedReplay::sync`]) how many transitions
    /// are new, which `head` and `len` cannot once the ring wraps. A sampler restored together
    /// with the buffer restores its count relative to this one.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Index where the next transition will be written.
    pub fn head(&self) -> usize {
        self.head
    }

    /// Buffer indices of the stored transitions, oldest first: the order of
    /// [`ReplayBuffer::snapshot`], for stores that keep per-transition data beside this buffer
    /// (the continuous replay's action vectors).
    pub fn indices_oldest_first(&self) -> Vec<usize> {
        self.chronological().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// One recorded env transition: (obs, action, reward, next_obs, terminated, truncated).
    type Recorded = (Vec<f32>, usize, f64, Vec<f32>, bool, bool);

    /// A synthetic stream of episodes of varying length with distinct observations; episode `e`
    /// ends by termination when `e` is even and by truncation when odd.
    fn episodes(n_transitions: usize) -> Vec<Recorded> {
        let mut out = Vec::new();
        let mut e = 0usize;
        let mut counter = 0.0f32;
        while out.len() < n_transitions {
            let len = 1 + (e * 7) % 5;
            let mut obs = vec![counter, -counter];
            for t in 0..len {
                counter += 1.0;
                let next = vec![counter, -counter];
                let end = t + 1 == len;
                out.push((
                    obs.clone(),
                    (e + t) % 3,
                    f64::from(counter) * 0.1,
                    next.clone(),
                    end && e.is_multiple_of(2),
                    end && !e.is_multiple_of(2),
                ));
                obs = next;
            }
            counter += 1000.0; // the next episode's first obs is unrelated to the final obs
            e += 1;
        }
        out.truncate(n_transitions);
        out
    }

    fn push_all(buf: &mut ReplayBuffer, ts: &[Recorded]) {
        for (o, a, r, n, te, tr) in ts {
            buf.push(o, *a, *r, n, *te, *tr).unwrap();
        }
    }

    #[test]
    fn sampled_next_obs_is_what_the_env_returned_across_boundaries_and_wraparound() {
        let ts = episodes(53);
        let capacity = 16;
        let mut buf = ReplayBuffer::new(capacity, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut batch = Minibatch::new(64, 2);
        let mut checked_ends = 0;
        for (k, t) in ts.iter().enumerate() {
            push_all(&mut buf, std::slice::from_ref(t));
            // Every stored transition, one-step: exactly the recorded one.
            let first = (k + 1).saturating_sub(capacity);
            for (j, rec) in ts[first..=k].iter().enumerate() {
                let i = (first + j) % capacity;
                assert_eq!(buf.obs_of(i), rec.0);
                assert_eq!(buf.next_obs_of(i), rec.3, "transition {} after {} pushes", first + j, k + 1);
                if rec.4 || rec.5 {
                    checked_ends += 1;
                }
            }
            buf.sample_into(&mut rng, 1, 0.9, &mut batch);
            for r in 0..batch.len() {
                let i = batch.indices[r];
                // Recover the recorded transition by its (unique) observation.
                let rec = ts[first..=k].iter().find(|t| t.0 == batch.obs[2 * r..2 * r + 2]).unwrap();
                assert_eq!(&batch.next_obs[2 * r..2 * r + 2], &rec.3[..], "sampled index {i}");
                assert_eq!(batch.actions[r], rec.1);
                assert_eq!(batch.terminated[r], if rec.4 { 1.0 } else { 0.0 });
                assert_eq!(batch.rewards[r], rec.2 as f32);
            }
        }
        assert!(buf.len() == capacity && checked_ends > 100, "wrap-around and many episode ends covered");
        // The final-observation store is reused, not grown without bound.
        assert!(buf.final_obs.len() / 2 <= capacity);
    }

    #[test]
    fn n_step_stops_at_termination_and_bootstraps_at_truncation() {
        let mut buf = ReplayBuffer::new(10, 1);
        let g = 0.5;
        // Episode A: 3 steps, terminated. Episode B: 2 steps, truncated. Episode C: 2 steps, open.
        let ep = |buf: &mut ReplayBuffer, start: f32, len: usize, term: bool, trunc: bool| {
            for t in 0..len {
                let end = t + 1 == len;
                buf.push(&[start + t as f32], 0, 1.0, &[start + t as f32 + 1.0], end && term, end && trunc)
                    .unwrap();
            }
        };
        ep(&mut buf, 0.0, 3, true, false);
        ep(&mut buf, 10.0, 2, false, true);
        ep(&mut buf, 20.0, 2, false, false);
        let mut b = Minibatch::new(1, 1);
        let mut at = |i: usize, n: u32| {
            b.indices[0] = i;
            buf.fill_rows(&mut b, n, g);
            (b.rewards[0], b.discounts[0], b.terminated[0], b.next_obs[0])
        };
        // From A's first step, 3-step: 1 + .5 + .25, terminated, no bootstrap.
        assert_eq!(at(0, 3), (1.75, 0.125, 1.0, 3.0));
        // 5-step from A's first step still stops at the termination.
        assert_eq!(at(0, 5), (1.75, 0.125, 1.0, 3.0));
        // 2-step: not terminated, bootstraps from obs 2 with γ².
        assert_eq!(at(0, 2), (1.5, 0.25, 0.0, 2.0));
        // B's first step, 3-step: truncation after 2 steps bootstraps from the final obs 12.
        assert_eq!(at(3, 3), (1.5, 0.25, 0.0, 12.0));
        // C's last (newest) step: the walk stops at the newest transition.
        assert_eq!(at(6, 3), (1.0, 0.5, 0.0, 22.0));
        assert_eq!(at(5, 3), (1.5, 0.25, 0.0, 22.0));
    }

    #[test]
    fn discontinuous_obs_is_an_error() {
        let mut buf = ReplayBuffer::new(4, 1);
        buf.push(&[0.0], 0, 0.0, &[1.0], false, false).unwrap();
        assert!(matches!(
            buf.push(&[5.0], 0, 0.0, &[6.0], false, false),
            Err(ReplayError::ReplayDiscontinuity)
        ));
        buf.push(&[1.0], 0, 0.0, &[2.0], false, true).unwrap();
        buf.push(&[7.0], 0, 0.0, &[8.0], false, false).unwrap(); // new episode: any obs
        assert!(matches!(
            buf.push(&[1.0, 2.0], 0, 0.0, &[8.0], false, false),
            Err(ReplayError::Shape { .. })
        ));
    }

    #[test]
    fn recent_batch_is_the_last_transitions_in_order() {
        let ts = episodes(11);
        let mut buf = ReplayBuffer::new(4, 2);
        push_all(&mut buf, &ts);
        let mut b = Minibatch::new(4, 2);
        buf.recent_into(1, 0.9, &mut b);
        for r in 0..4 {
            assert_eq!(&b.obs[2 * r..2 * r + 2], &ts[7 + r].0[..]);
            assert_eq!(&b.next_obs[2 * r..2 * r + 2], &ts[7 + r].3[..]);
        }
    }

    #[test]
    fn snapshot_round_trip_preserves_sampling() {
        let ts = episodes(80);
        // Stop mid-episode (transition 37 does not end one) so the tail row matters.
        let k = 37;
        assert!(!(ts[k - 1].4 || ts[k - 1].5));
        let mut buf = ReplayBuffer::new(16, 2);
        push_all(&mut buf, &ts[..k]);
        let restored = ReplayBuffer::from_snapshot(16, 2, buf.head(), &buf.snapshot()).unwrap();
        let (mut b1, mut b2) = (Minibatch::new(32, 2), Minibatch::new(32, 2));
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(5), 3, 0.9, &mut b1);
        restored.sample_into(&mut ChaCha8Rng::seed_from_u64(5), 3, 0.9, &mut b2);
        assert_eq!(b1, b2);
        let (mut a, mut c) = (buf, restored);
        push_all(&mut a, &ts[k..]);
        push_all(&mut c, &ts[k..]);
        a.sample_into(&mut ChaCha8Rng::seed_from_u64(6), 2, 0.9, &mut b1);
        c.sample_into(&mut ChaCha8Rng::seed_from_u64(6), 2, 0.9, &mut b2);
        assert_eq!(b1, b2);
        assert_eq!(a.snapshot(), c.snapshot());
    }
}
