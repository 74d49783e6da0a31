//! Proportional prioritized experience replay (Schaul et al., 2016): a sum tree over the replay
//! buffer's slots and the sampler state that lives beside a [`ReplayBuffer`].
//!
//! Why beside the buffer and not a second buffer: transitions, n-step rows and the buffer's resume
//! format stay those of [`ReplayBuffer`]; prioritization changes only which buffer indices are
//! drawn and adds importance weights. The learner owns a [`PrioritizedReplay`], calls
//! [`PrioritizedReplay::sync`] after pushes (new transitions enter at the largest priority ever
//! assigned), samples through it and feeds the batch's TD errors back with
//! [`PrioritizedReplay::update_priorities`].
//!
//! Why every ancestor is recomputed as `left + right` rather than shifted by a delta: the tree is
//! then a pure function of its leaves, so a tree rebuilt from saved leaves has the same bits and
//! a resumed run draws exactly what the uninterrupted run would have drawn.

use crate::error::ReplayError;
use crate::replay::{Minibatch, ReplayBuffer};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Name of the `u32` tensor of [`PrioritizedState::leaf_bits`] in a trainer-state file (its
/// [`PrioritizedMeta`] goes into the file's metadata JSON).
pub const LEAF_TENSOR: &str = "per/leaf_bits";

/// A binary tree of `f64` sums over `capacity` non-negative leaves.
#[derive(Debug, Clone, PartialEq)]
pub struct SumTree {
    capacity: usize,
    /// Leaf count padded to a power of two (padding leaves stay 0).
    width: usize,
    /// Heap layout: node 1 is the root, node `k` has children `2k` and `2k + 1`, leaf `i` is node
    /// `width + i`; node 0 is unused.
    nodes: Vec<f64>,
}

impl SumTree {
    /// A tree of `capacity` zero leaves.
    pub fn new(capacity: usize) -> Self {
        let width = capacity.max(1).next_power_of_two();
        Self { capacity, width, nodes: vec![0.0; 2 * width] }
    }

    /// The tree whose first `leaves.len()` leaves are `leaves` and the rest 0: the same bits as
    /// any sequence of [`SumTree::set`] calls that ends with those leaves.
    ///
    /// # Panics
    /// If there are more leaves than `capacity` or one is negative or not finite.
    pub fn from_leaves(capacity: usize, leaves: &[f64]) -> Self {
        assert!(leaves.len() <= capacity, "{} leaves for a sum tree of {capacity}", leaves.len());
        let mut tree = Self::new(capacity);
        for (i, &p) in leaves.iter().enumerate() {
            tree.nodes[tree.width + i] = checked_leaf(i, p);
        }
        for k in (1..tree.width).rev() {
            tree.nodes[k] = tree.nodes[2 * k] + tree.nodes[2 * k + 1];
        }
        tree
    }

    /// Number of leaves.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sum of all leaves (the root).
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// Leaf `i`.
    pub fn get(&self, i: usize) -> f64 {
        assert!(i < self.capacity, "leaf {i} of a sum tree of {}", self.capacity);
        self.nodes[self.width + i]
    }

    /// Sets leaf `i` to `p` and recomputes each ancestor from its two children.
    ///
    /// # Panics
    /// If `i` is out of range or `p` is negative or not finite (callers validate their input:
    /// [`PrioritizedReplay::update_priorities`] returns an error instead).
    pub fn set(&mut self, i: usize, p: f64) {
        assert!(i < self.capacity, "leaf {i} of a sum tree of {}", self.capacity);
        let mut k = self.width + i;
        self.nodes[k] = checked_leaf(i, p);
        while k > 1 {
            k /= 2;
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1];
        }
    }

    /// The leaf whose prefix-sum interval `[Σ_{j<i} p_j, Σ_{j≤i} p_j)` holds `mass`, by descent
    /// from the root. A mass at or past the total gives the last non-zero leaf, a negative (or
    /// NaN) mass the first; a leaf of priority 0 is never returned. `None` when the total is 0.
    pub fn find(&self, mass: f64) -> Option<usize> {
        // Not `> 0` (a NaN total included).
        if self.total().partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let past_end = mass >= self.total();
        let mut mass = if mass > 0.0 { mass } else { 0.0 };
        let mut k = 1;
        // Only nodes with a positive sum are entered: a node's sum is positive only if one of its
        // children's is, and the right child is taken only when its sum is positive.
        while k < self.width {
            let (left, right) = (self.nodes[2 * k], self.nodes[2 * k + 1]);
            if right == 0.0 || (!past_end && mass < left) {
                k *= 2;
            } else {
                mass -= left;
                k = 2 * k + 1;
            }
        }
        Some(k - self.width)
    }
}

/// `p` as a leaf value (a negative zero made positive, so equal trees have equal bits).
fn checked_leaf(i: usize, p: f64) -> f64 {
    assert!(p.is_finite() && p >= 0.0, "sum tree leaf {i} set to {p}");
    p + 0.0
}

/// Importance-sampling weight of a transition of leaf value `leaf` among `n` stored transitions
/// whose leaves sum to `total`: `(N · P(i))^(−β)` with `P(i) = leaf / total`, before the batch's
/// normalization by its largest weight.
fn importance_weight(n: f64, leaf: f64, total: f64, beta: f64) -> f64 {
    (n * (leaf / total)).powf(-beta)
}

/// The prioritized sampler's state beside one [`ReplayBuffer`]: the sum tree over the buffer's
/// slots (leaf = priority^α), the largest priority ever assigned, and how many of the buffer's
/// pushes it has seen.
#[derive(Debug, Clone, PartialEq)]
pub struct PrioritizedReplay {
    tree: SumTree,
    /// `p_max`: the largest priority `|δ| + ε` ever assigned, 1 before any (as Schaul et al.).
    max_priority: f64,
    /// [`ReplayBuffer::pushed`] at the last [`PrioritizedReplay::sync`].
    seen: u64,
    alpha: f64,
    priority_eps: f64,
}

/// What a trainer-state file records about a [`PrioritizedReplay`] besides its leaves (a JSON
/// value in the state's metadata).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PrioritizedMeta {
    /// The largest priority ever assigned, as `f64::to_bits` (a JSON number need not
    /// round-trip every `f64` exactly).
    pub max_priority_bits: u64,
    /// Pushes to the buffer that the sampler had not synced at the save (at most the buffer's
    /// `len`): the restored sampler gives them the maximum priority at its next sync, as the
    /// uninterrupted one would have.
    pub pending: u64,
}

/// A [`PrioritizedReplay`]'s saved state: its metadata and the leaves of the buffer's `len`
/// stored slots (slots `0..len`, the buffer's own indices, which
/// [`ReplayBuffer::from_snapshot`] restores unchanged).
#[derive(Debug, Clone, PartialEq)]
pub struct PrioritizedState {
    /// Maximum priority and unsynced pushes.
    pub meta: PrioritizedMeta,
    /// Leaf `i` as `f64::to_bits`, split into two `u32` words, low word first: `2 · len`
    /// words. Bits, not values, so the restore is exact (safetensors has no `f64` path here and
    /// `f32` cannot hold the leaves).
    pub leaf_bits: Vec<u32>,
}

impl PrioritizedReplay {
    /// An empty sampler for a buffer of `capacity` slots with priority exponent `alpha` (0 =
    /// uniform) and priority offset `priority_eps` (so no transition's priority is 0).
    /// Errors name the config fields `replay.alpha` and `replay.priority_eps`.
    pub fn new(capacity: usize, alpha: f64, priority_eps: f64) -> Result<Self, ReplayError> {
        if !(alpha.is_finite() && alpha >= 0.0) {
            return Err(ReplayError::config(
                "replay.alpha",
                format!("must be a finite number ≥ 0, got {alpha}"),
            ));
        }
        if !(priority_eps.is_finite() && priority_eps > 0.0) {
            return Err(ReplayError::config(
                "replay.priority_eps",
                format!("must be a finite number > 0, got {priority_eps}"),
            ));
        }
        if capacity == 0 {
            return Err(ReplayError::config("replay.capacity", "must be at least 1"));
        }
        Ok(Self { tree: SumTree::new(capacity), max_priority: 1.0, seen: 0, alpha, priority_eps })
    }

    /// The sum tree (leaf `i` = priority of buffer slot `i` to the power α).
    pub fn tree(&self) -> &SumTree {
        &self.tree
    }

    /// The largest priority `|δ| + ε` ever assigned (1 before any update).
    pub fn max_priority(&self) -> f64 {
        self.max_priority
    }

    /// The priority exponent α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The priority offset ε.
    pub fn priority_eps(&self) -> f64 {
        self.priority_eps
    }

    fn check_buffer(&self, replay: &ReplayBuffer) {
        assert_eq!(
            replay.capacity(),
            self.tree.capacity(),
            "prioritized replay over {} slots used with a buffer of {}",
            self.tree.capacity(),
            replay.capacity()
        );
    }

    /// Gives every transition pushed since the last sync the leaf `max_priority^α`: new
    /// transitions enter at the largest priority so far, so each is likely drawn soon.
    pub fn sync(&mut self, replay: &ReplayBuffer) {
        self.check_buffer(replay);
        let pushed = replay.pushed();
        assert!(pushed >= self.seen, "replay buffer has {pushed} pushes, the sampler saw {}", self.seen);
        let cap = replay.capacity();
        // Only the newest `capacity` pushes are still stored; they sit just before `head`.
        let new = (pushed - self.seen).min(cap as u64) as usize;
        let leaf = self.max_priority.powf(self.alpha);
        for k in 1..=new {
            self.tree.set((replay.head() + cap - k) % cap, leaf);
        }
        self.seen = pushed;
    }

    /// Draws `indices.len()` buffer indices with probability `leaf_i / total`, stratified: the
    /// total mass is cut into as many equal segments as rows and row `r` takes one uniform draw
    /// from `rng` in segment `r`, in row order. Writes each row's importance weight
    /// `(N · P(i))^(−β)` divided by the batch's largest (`N` = transitions stored), computed in
    /// `f64`, into `weights`.
    ///
    /// # Panics
    /// If the buffer is empty, not synced since its last push, of another capacity, or the
    /// slices differ in length.
    pub fn draw_into<R: Rng>(
        &self,
        replay: &ReplayBuffer,
        rng: &mut R,
        beta: f64,
        indices: &mut [usize],
        weights: &mut [f32],
    ) {
        self.check_buffer(replay);
        assert!(!replay.is_empty(), "sampling an empty replay buffer");
        assert_eq!(self.seen, replay.pushed(), "prioritized replay not synced after a push");
        assert_eq!(indices.len(), weights.len(), "one weight per sampled row");
        let total = self.tree.total();
        let segment = total / indices.len() as f64;
        for (r, i) in indices.iter_mut().enumerate() {
            let u: f64 = rng.random();
            // A synced non-empty buffer has positive leaves (ε > 0), so the total is positive.
            *i = self.tree.find(segment * (r as f64 + u)).expect("positive total");
        }
        let n = replay.len() as f64;
        let weight = |i: usize| importance_weight(n, self.tree.get(i), total, beta);
        let max = indices.iter().map(|&i| weight(i)).fold(0.0f64, f64::max);
        for (w, &i) in weights.iter_mut().zip(indices.iter()) {
            *w = (weight(i) / max) as f32;
        }
    }

    /// [`PrioritizedReplay::draw_into`] into `out.indices`, then the buffer fills the `n_step`
    /// rows with discount `gamma` exactly as for uniform sampling.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_into<R: Rng>(
        &self,
        replay: &ReplayBuffer,
        rng: &mut R,
        n_step: u32,
        gamma: f64,
        beta: f64,
        out: &mut Minibatch,
        weights: &mut [f32],
    ) {
        self.draw_into(replay, rng, beta, &mut out.indices, weights);
        replay.fill_rows(out, n_step, gamma);
    }

    /// Sets the priority of buffer slot `indices[r]` to `p = |td_errors[r]| + ε` (leaf `p^α`),
    /// row by row (a repeated index keeps its last row's), and raises the maximum priority to
    /// `p`. A mismatched length, an index outside the buffer or a TD error that is not finite is
    /// an error and changes nothing.
    pub fn update_priorities(&mut self, indices: &[usize], td_errors: &[f32]) -> Result<(), ReplayError> {
        if indices.len() != td_errors.len() {
            return Err(ReplayError::shape("priority update td_errors", indices.len(), td_errors.len()));
        }
        let cap = self.tree.capacity();
        for (row, (&i, &delta)) in indices.iter().zip(td_errors).enumerate() {
            let reason = if i >= cap {
                format!("buffer index {i} outside a buffer of {cap}")
            } else if !delta.is_finite() {
                format!("TD error {delta} is not a finite number")
            } else if !self.priority(delta).powf(self.alpha).is_finite() {
                format!("priority of TD error {delta} to the power alpha = {} overflows", self.alpha)
            } else {
                continue;
            };
            return Err(ReplayError::PriorityUpdate { row, reason });
        }
        for (&i, &delta) in indices.iter().zip(td_errors) {
            let p = self.priority(delta);
            self.tree.set(i, p.powf(self.alpha));
            self.max_priority = self.max_priority.max(p);
        }
        Ok(())
    }

    /// `|δ| + ε`.
    fn priority(&self, delta: f32) -> f64 {
        f64::from(delta.abs()) + self.priority_eps
    }

    /// The state to save beside `replay`'s snapshot (see [`PrioritizedState`]).
    pub fn state(&self, replay: &ReplayBuffer) -> PrioritizedState {
        self.check_buffer(replay);
        let pending = replay.pushed().saturating_sub(self.seen).min(replay.len() as u64);
        let leaf_bits = (0..replay.len())
            .flat_map(|i| {
                let bits = self.tree.get(i).to_bits();
                [bits as u32, (bits >> 32) as u32]
            })
            .collect();
        PrioritizedState {
            meta: PrioritizedMeta { max_priority_bits: self.max_priority.to_bits(), pending },
            leaf_bits,
        }
    }

    /// The sampler saved as `state` beside `replay`, already restored with
    /// [`ReplayBuffer::from_snapshot`] (whose push count restarts at its `len`; the sampler's
    /// count is restored relative to it). `alpha` and `priority_eps` come from the run's config.
    /// A state that does not fit the buffer, or holds a negative or non-finite leaf, is a
    /// [`ReplayError::Metadata`] error.
    pub fn from_state(
        alpha: f64,
        priority_eps: f64,
        replay: &ReplayBuffer,
        state: &PrioritizedState,
    ) -> Result<Self, ReplayError> {
        let mut per = Self::new(replay.capacity(), alpha, priority_eps)?;
        let len = replay.len();
        if state.leaf_bits.len() != 2 * len {
            return Err(ReplayError::Metadata(format!(
                "{LEAF_TENSOR}: {} words for {len} stored transitions (expected {})",
                state.leaf_bits.len(),
                2 * len
            )));
        }
        let mut leaves = Vec::with_capacity(len);
        for (i, w) in state.leaf_bits.chunks_exact(2).enumerate() {
            let p = f64::from_bits(u64::from(w[0]) | (u64::from(w[1]) << 32));
            if !(p.is_finite() && p >= 0.0) {
                return Err(ReplayError::Metadata(format!(
                    "{LEAF_TENSOR}: leaf {i} is {p}, not a finite number ≥ 0"
                )));
            }
            leaves.push(p);
        }
        let max_priority = f64::from_bits(state.meta.max_priority_bits);
        if !(max_priority.is_finite() && max_priority >= 1.0) {
            return Err(ReplayError::Metadata(format!(
                "prioritized replay: max priority {max_priority} is not a finite number ≥ 1"
            )));
        }
        if state.meta.pending > len as u64 {
            return Err(ReplayError::Metadata(format!(
                "prioritized replay: {} unsynced pushes but {len} stored transitions",
                state.meta.pending
            )));
        }
        per.tree = SumTree::from_leaves(replay.capacity(), &leaves);
        per.max_priority = max_priority;
        per.seen = replay.pushed() - state.meta.pending;
        Ok(per)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::tensors::{TensorReader, TensorWriter};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A buffer of `capacity` slots after `n` pushes of one continuing episode (obs `t`).
    fn pushed(capacity: usize, n: usize) -> ReplayBuffer {
        let mut buf = ReplayBuffer::new(capacity, 1);
        push_more(&mut buf, 0, n);
        buf
    }

    /// Pushes transitions `from..from + n` of the episode of [`pushed`].
    fn push_more(buf: &mut ReplayBuffer, from: usize, n: usize) {
        for t in from..from + n {
            buf.push(&[t as f32], t % 3, t as f64 * 0.01, &[t as f32 + 1.0], false, false).unwrap();
        }
    }

    /// Every internal node equals the sum of its two children, bit for bit.
    fn assert_consistent(tree: &SumTree) {
        for k in 1..tree.width {
            let sum = tree.nodes[2 * k] + tree.nodes[2 * k + 1];
            assert_eq!(tree.nodes[k].to_bits(), sum.to_bits(), "node {k}");
        }
    }

    fn bits(tree: &SumTree) -> Vec<u64> {
        tree.nodes.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn sums_stay_exact_under_random_sets_and_find_never_returns_a_zero_leaf() {
        let capacity = 37; // not a power of two: padding leaves must stay out of the way
        let mut tree = SumTree::new(capacity);
        let mut leaves = vec![0.0f64; capacity];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for step in 0..4000 {
            let i = rng.random_range(0..capacity);
            // A tenth of the sets are zeros; the rest span twelve orders of magnitude.
            let p = if rng.random_range(0..10) == 0 { 0.0 } else { 10f64.powf(rng.random_range(-6.0..6.0)) };
            tree.set(i, p);
            leaves[i] = p;
            if step % 40 != 0 {
                continue;
            }
            assert_consistent(&tree);
            let naive: f64 = leaves.iter().sum();
            assert!(
                (tree.total() - naive).abs() <= 1e-12 * naive,
                "root {} vs Σ leaves {naive}",
                tree.total()
            );
            for (j, &l) in leaves.iter().enumerate() {
                assert_eq!(tree.get(j).to_bits(), l.to_bits());
            }
            let total = tree.total();
            for _ in 0..50 {
                let mass = rng.random_range(0.0..1.1) * total;
                let Some(f) = tree.find(mass) else { panic!("no leaf for a positive total") };
                assert!(leaves[f] > 0.0, "find({mass}) gave leaf {f} of priority 0");
                // Inside its prefix-sum interval up to rounding (the tree adds in another order).
                let before: f64 = leaves[..f].iter().sum();
                let tol = 1e-9 * total;
                if mass < total {
                    assert!(before - tol <= mass && mass < before + leaves[f] + tol, "find({mass}) = {f}");
                }
            }
        }
        // A pure function of the leaves: rebuilding from them gives the same bits.
        assert_eq!(bits(&SumTree::from_leaves(capacity, &leaves)), bits(&tree));
    }

    #[test]
    fn find_clamps_and_skips_zero_leaves() {
        assert_eq!(SumTree::new(5).find(0.0), None);
        let tree = SumTree::from_leaves(6, &[0.0, 2.0, 0.0, 3.0, 0.0, 0.0]);
        assert_eq!(tree.total(), 5.0);
        let cases =
            [(0.0, 1), (-1.0, 1), (f64::NAN, 1), (1.999, 1), (2.0, 3), (4.9, 3), (5.0, 3), (1e300, 3)];
        for (mass, leaf) in cases {
            assert_eq!(tree.find(mass), Some(leaf), "mass {mass}");
        }
        let mut tree = tree;
        tree.set(1, 0.0);
        tree.set(3, -0.0);
        assert_eq!((tree.find(1.0), bits(&tree)), (None, bits(&SumTree::new(6))));
    }

    fn chi2(counts: &[u64], probs: &[f64]) -> f64 {
        let n: u64 = counts.iter().sum();
        counts
            .iter()
            .zip(probs)
            .map(|(&o, &p)| {
                let e = n as f64 * p;
                (o as f64 - e).powi(2) / e
            })
            .sum()
    }

    #[test]
    fn sampling_frequencies_follow_priority_to_the_alpha() {
        // χ²(5)'s upper 0.001 point, as tabulated (NIST/SEMATECH e-Handbook of Statistical
        // Methods, §1.3.6.7.4, "Critical values of the chi-square distribution").
        let critical = 20.515;
        let td = [0.05f32, 0.4, 1.0, 2.5, 0.2, 5.0];
        let (alpha, eps) = (0.7, 0.01);
        let replay = pushed(6, 6);
        let mut per = PrioritizedReplay::new(6, alpha, eps).unwrap();
        per.sync(&replay);
        per.update_priorities(&[0, 1, 2, 3, 4, 5], &td).unwrap();
        let probs_with = |a: f64| {
            let w: Vec<f64> = td.iter().map(|&d| (f64::from(d) + eps).powf(a)).collect();
            let s: f64 = w.iter().sum();
            w.into_iter().map(|x| x / s).collect::<Vec<_>>()
        };
        let probs = probs_with(alpha);
        // Batch 1 is plain proportional sampling (independent draws, so multinomial counts);
        // batch 64 is stratified, whose counts vary less than multinomial ones, so the same test
        // is conservative for it.
        for batch in [1usize, 64] {
            let mut rng = ChaCha8Rng::seed_from_u64(3 + batch as u64);
            let (mut idx, mut w) = (vec![0; batch], vec![0.0; batch]);
            let mut counts = [0u64; 6];
            for _ in 0..200_000 / batch {
                per.draw_into(&replay, &mut rng, 0.4, &mut idx, &mut w);
                for &i in &idx {
                    counts[i] += 1;
                }
            }
            let stat = chi2(&counts, &probs);
            assert!(stat < critical, "batch {batch}: χ² = {stat} ≥ {critical}, counts {counts:?}");
            // The test has power: the same counts reject uniform sampling and α = 1.
            for wrong in [probs_with(0.0), probs_with(1.0)] {
                assert!(chi2(&counts, &wrong) > critical, "batch {batch}: no power against {wrong:?}");
            }
        }
    }

    #[test]
    fn importance_weights_follow_the_formula() {
        // 4 of 8 slots stored, α = 1, ε = 0.5: priorities 1, 2, 3, 4, total 10, N = 4 (the
        // stored count, not the capacity). β = 0.5: w = (4 · p/10)^(−1/2) = √(2.5 / p).
        let replay = pushed(8, 4);
        let mut per = PrioritizedReplay::new(8, 1.0, 0.5).unwrap();
        per.sync(&replay);
        per.update_priorities(&[0, 1, 2, 3], &[0.5, 1.5, 2.5, 3.5]).unwrap();
        let by_hand = [
            1.581_138_830_084_189_8,
            1.118_033_988_749_895,
            0.912_870_929_175_276_9,
            0.790_569_415_042_094_9,
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (mut idx, mut w) = (vec![0; 3], vec![0.0f32; 3]);
        let mut maxima = std::collections::BTreeSet::new();
        for _ in 0..60 {
            per.draw_into(&replay, &mut rng, 0.5, &mut idx, &mut w);
            let max = idx.iter().map(|&i| by_hand[i]).fold(0.0, f64::max);
            maxima.insert(max.to_bits());
            for (r, &i) in idx.iter().enumerate() {
                let want = by_hand[i] / max;
                assert!((f64::from(w[r]) - want).abs() < 1e-6, "row {r} (slot {i}): {} vs {want}", w[r]);
            }
        }
        assert!(maxima.len() >= 2, "batches with different largest weights covered");
        per.draw_into(&replay, &mut rng, 0.0, &mut idx, &mut w);
        assert_eq!(w, [1.0; 3], "β = 0: no correction");
    }

    #[test]
    fn new_transitions_enter_at_max_priority_and_updates_set_abs_td_plus_eps_to_the_alpha() {
        let (alpha, eps) = (0.5, 0.25);
        let mut replay = pushed(4, 3);
        let mut per = PrioritizedReplay::new(4, alpha, eps).unwrap();
        per.sync(&replay);
        let leaves = |per: &PrioritizedReplay| (0..4).map(|i| per.tree().get(i)).collect::<Vec<_>>();
        assert_eq!(leaves(&per), [1.0, 1.0, 1.0, 0.0], "p_max starts at 1");
        // |3.75| + 0.25 = 4, 4^0.5 = 2.
        per.update_priorities(&[1], &[-3.75]).unwrap();
        assert_eq!((leaves(&per), per.max_priority()), (vec![1.0, 2.0, 1.0, 0.0], 4.0));
        push_more(&mut replay, 3, 1);
        per.sync(&replay);
        assert_eq!(leaves(&per), [1.0, 2.0, 1.0, 2.0], "the new slot 3 enters at 4^0.5");
        // Slot 0 twice: the last row wins (|0| + 0.25 = 0.25, leaf 0.5); p_max never falls.
        per.update_priorities(&[0, 2, 0], &[1.75, 0.0, 0.0]).unwrap();
        assert_eq!((leaves(&per), per.max_priority()), (vec![0.5, 2.0, 0.5, 2.0], 4.0));
        // Two pushes wrap onto slots 0 and 1.
        push_more(&mut replay, 4, 2);
        per.sync(&replay);
        assert_eq!(leaves(&per), [2.0, 2.0, 0.5, 2.0]);
        per.update_priorities(&[0, 1, 2, 3], &[0.0; 4]).unwrap();
        // More pushes than slots between two syncs: every slot is new.
        push_more(&mut replay, 6, 9);
        per.sync(&replay);
        assert_eq!(leaves(&per), [2.0; 4]);
        assert_consistent(per.tree());
        // Bad updates are errors and change nothing.
        let before = per.clone();
        let bad = [
            per.update_priorities(&[0, 4], &[1.0, 1.0]),
            per.update_priorities(&[0, 1], &[1.0, f32::NAN]),
            per.update_priorities(&[2], &[f32::INFINITY]),
        ];
        for (e, row) in bad.into_iter().zip([1, 1, 0]) {
            assert!(matches!(e, Err(ReplayError::PriorityUpdate { row: r, .. }) if r == row), "row {row}");
        }
        assert!(matches!(per.update_priorities(&[0, 1], &[1.0]), Err(ReplayError::Shape { .. })));
        assert_eq!(per, before);
        for (a, e, field) in
            [(-1.0, 0.1, "replay.alpha"), (f64::NAN, 0.1, "replay.alpha"), (0.6, 0.0, "replay.priority_eps")]
        {
            let err = PrioritizedReplay::new(4, a, e).unwrap_err();
            assert!(matches!(&err, ReplayError::InvalidConfig { field: f, .. } if f == field), "{err}");
        }
    }

    /// TD errors that depend on the slot and the step, as a learner's would.
    fn td_errors(indices: &[usize], step: usize) -> Vec<f32> {
        indices.iter().map(|&i| ((i * 7919 + step * 31) % 97) as f32 / 9.0 - 5.0).collect()
    }

    /// One learner step: sync, sample 8 three-step rows, feed their TD errors back.
    fn learn(
        per: &mut PrioritizedReplay,
        replay: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
        step: usize,
    ) -> (Minibatch, Vec<f32>) {
        per.sync(replay);
        let (mut batch, mut w) = (Minibatch::new(8, 1), vec![0.0f32; 8]);
        per.sample_into(replay, rng, 3, 0.9, 0.4 + 0.001 * step as f64, &mut batch, &mut w);
        per.update_priorities(&batch.indices, &td_errors(&batch.indices, step)).unwrap();
        (batch, w)
    }

    #[test]
    fn resume_from_saved_state_is_byte_exact() {
        let cap = 50;
        let mut replay = ReplayBuffer::new(cap, 1);
        let mut per = PrioritizedReplay::new(cap, 0.6, 1e-3).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut t = 0;
        for step in 0..35 {
            push_more(&mut replay, t, 2);
            t += 2;
            learn(&mut per, &replay, &mut rng, step);
        }
        // One push the sampler has not synced yet, and the ring has wrapped.
        push_more(&mut replay, t, 1);
        t += 1;
        assert!(replay.pushed() > cap as u64);
        // Through a real safetensors file: leaf bits as a u32 tensor, the rest as metadata JSON.
        let state = per.state(&replay);
        assert_eq!(state.meta.pending, 1);
        let mut w = TensorWriter::default();
        w.u32(LEAF_TENSOR, vec![state.leaf_bits.len()], &state.leaf_bits);
        let bytes = w.finish(serde_json::to_string(&state.meta).unwrap()).unwrap();
        let r = TensorReader::open(&bytes).unwrap();
        let meta: PrioritizedMeta = serde_json::from_str(r.metadata()).unwrap();
        let read = PrioritizedState { meta, leaf_bits: r.u32(LEAF_TENSOR, 2 * replay.len()).unwrap() };
        assert_eq!(read, state);
        let mut replay2 = ReplayBuffer::from_snapshot(cap, 1, replay.head(), &replay.snapshot()).unwrap();
        let mut per2 = PrioritizedReplay::from_state(0.6, 1e-3, &replay2, &read).unwrap();
        assert_eq!(bits(per2.tree()), bits(per.tree()), "rebuilt tree has the saved bits");
        let mut rng2 = rng.clone();
        for step in 35..70 {
            let a = learn(&mut per, &replay, &mut rng, step);
            let b = learn(&mut per2, &replay2, &mut rng2, step);
            assert_eq!(a, b, "step {step}");
            push_more(&mut replay, t, 1);
            push_more(&mut replay2, t, 1);
            t += 1;
        }
        assert_eq!(bits(per2.tree()), bits(per.tree()));
        assert_eq!(per2.max_priority().to_bits(), per.max_priority().to_bits());
        assert_consistent(per2.tree());
    }

    #[test]
    fn a_state_that_does_not_fit_the_buffer_is_an_error() {
        let replay = pushed(10, 6);
        let mut per = PrioritizedReplay::new(10, 0.6, 1e-3).unwrap();
        per.sync(&replay);
        let good = per.state(&replay);
        assert_eq!(PrioritizedReplay::from_state(0.6, 1e-3, &replay, &good).unwrap(), per);
        let mut short = good.clone();
        short.leaf_bits.pop();
        let mut nan = good.clone();
        nan.leaf_bits[6..8].copy_from_slice(&[f64::NAN.to_bits() as u32, (f64::NAN.to_bits() >> 32) as u32]);
        let mut pending = good.clone();
        pending.meta.pending = 7;
        let mut low_max = good.clone();
        low_max.meta.max_priority_bits = 0.5f64.to_bits();
        for (bad, what) in
            [(short, "words"), (nan, "leaf 3"), (pending, "unsynced"), (low_max, "max priority")]
        {
            let err = PrioritizedReplay::from_state(0.6, 1e-3, &replay, &bad).unwrap_err();
            assert!(matches!(&err, ReplayError::Metadata(m) if m.contains(what)), "{err}");
        }
    }
}
