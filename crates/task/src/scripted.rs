//! The scripted reference policy: the sanity check that push-v1 is solvable with its actions,
//! and a row in every table.
//!
//! It reads only the observation (what a learner sees): pick the axis with the larger
//! object→goal error, get behind the block on that axis (going around it, never through it),
//! line up, push with coarse steps far from the goal and nudges near it. It keeps one piece of
//! state, the axis being worked, so it does not dither between two nearly equal errors.

use gym::Policy;

use crate::ActionSet;

/// Half-extent of the cube, m.
const CUBE_HALF: f64 = 0.025;
/// Half-size of the closed fingers' footprint along x and y, m (two 10×5 mm half-size boxes,
/// 4 mm apart along y).
const FINGERS_HALF: [f64; 2] = [0.010, 0.012];

/// Get behind the block relative to the goal, push it there.
#[derive(Debug, Clone)]
pub struct ScriptedPolicy {
    actions: ActionSet,
    axis: Option<usize>,
}

impl ScriptedPolicy {
    /// A scripted policy for `actions` (it uses nudges only when the set has them).
    pub fn new(actions: ActionSet) -> Self {
        Self { actions, axis: None }
    }

    /// The action that moves the gripper by about `delta` along `axis`, if any is needed.
    fn move_along(&self, axis: usize, delta: f64) -> Option<usize> {
        let has_nudge = self.actions.len() > 5;
        let coarse = if has_nudge { 0.012 } else { 0.008 };
        let name = if delta.abs() >= coarse {
            ["push_pos_x", "push_neg_x", "push_pos_y", "push_neg_y"][2 * axis + usize::from(delta < 0.0)]
        } else if has_nudge && delta.abs() >= 0.0025 {
            ["nudge_pos_x", "nudge_neg_x", "nudge_pos_y", "nudge_neg_y"][2 * axis + usize::from(delta < 0.0)]
        } else {
            return None;
        };
        self.actions.id_of(name)
    }
}

impl Policy for ScriptedPolicy {
    fn act(&mut self, obs: &[f32]) -> usize {
        let v = |i: usize| f64::from(obs[i]);
        let grip = [v(0), v(1)];
        let obj = [v(6), v(7)];
        let yaw = v(9).atan2(v(10));
        let goal = [v(11), v(12)];
        let err = [goal[0] - obj[0], goal[1] - obj[1]];

        // Work one axis until its error is small, then the other.
        let larger = if err[0].abs() >= err[1].abs() { 0 } else { 1 };
        let k = match self.axis {
            Some(k) if err[k].abs() > 0.008 => k,
            _ => larger,
        };
        self.axis = Some(k);
        let p = 1 - k;
        let dir = if err[k] >= 0.0 { 1.0 } else { -1.0 };

        // Half-extent of the (yawed) cube along the world axes.
        let extent = CUBE_HALF * (yaw.cos().abs() + yaw.sin().abs());
        let contact = extent + FINGERS_HALF[k];
        let clear = extent + FINGERS_HALF[p] + 0.012;
        let rel_k = (grip[k] - obj[k]) * dir; // < 0: behind the block
        let rel_p = grip[p] - obj[p];

        let hold = 0;
        if rel_k > -(contact - 0.004) {
            // Level with or ahead of the block: go around it.
            if rel_p.abs() < clear {
                let side = if rel_p >= 0.0 { 1.0 } else { -1.0 };
                return self.move_along(p, obj[p] + side * (clear + 0.006) - grip[p]).unwrap_or(hold);
            }
            let behind = obj[k] - dir * (contact + 0.012);
            return self.move_along(k, behind - grip[k]).unwrap_or(hold);
        }
        if rel_p.abs() > 0.006 {
            // Behind but off-centre: back off if touching, then line up.
            if rel_k > -(contact + 0.004) {
                return self.move_along(k, -dir * 0.01).unwrap_or(hold);
            }
            return self.move_along(p, -rel_p).unwrap_or(hold);
        }
        // Lined up behind the block: push, coarse far from the goal, fine near it.
        let step = if err[k].abs() > 0.035 { dir * 0.02 } else { dir * 0.005 };
        self.move_along(k, step).unwrap_or(hold)
    }

    fn reset(&mut self, _episode_seed: u64) {
        self.axis = None;
    }

    fn name(&self) -> &str {
        "scripted"
    }
}

/// Uniformly random actions, drawn from the episode seed (ChaCha8 stream 2), so a random
/// baseline row is as reproducible as any other.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    n_actions: usize,
    rng: rand_chacha::ChaCha8Rng,
}

impl RandomPolicy {
    /// A random policy over `actions`. On the continuous set (no ids) it always answers 0,
    /// which the env refuses with a named error; [`BoxRandomPolicy`] is that set's random policy.
    pub fn new(actions: ActionSet) -> Self {
        use rand::SeedableRng;
        Self { n_actions: actions.len().max(1), rng: rand_chacha::ChaCha8Rng::seed_from_u64(0) }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _obs: &[f32]) -> usize {
        use rand::Rng;
        self.rng.random_range(0..self.n_actions)
    }

    fn reset(&mut self, episode_seed: u64) {
        use rand::SeedableRng;
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(episode_seed);
        self.rng.set_stream(2);
    }

    fn name(&self) -> &str {
        "random"
    }
}

/// A policy for the continuous set `planar-box`: the counterpart of [`gym::Policy`], whose
/// `act` returns an id and so cannot carry a vector.
pub trait BoxPolicy {
    /// The action a ∈ [−1, 1]² for observation `obs`.
    fn act(&mut self, obs: &[f32]) -> [f32; 2];
    /// Called at the start of each episode.
    fn reset(&mut self, _episode_seed: u64) {}
    /// Stable name for logs and reports.
    fn name(&self) -> &str;
}

/// Uniform actions in [−1, 1]² from the episode seed (ChaCha8 stream 2, as [`RandomPolicy`]),
/// so a random `planar-box` row is as reproducible as any other.
#[derive(Debug, Clone)]
pub struct BoxRandomPolicy {
    rng: rand_chacha::ChaCha8Rng,
}

impl Default for BoxRandomPolicy {
    fn default() -> Self {
        Self::new()
    }
}

impl BoxRandomPolicy {
    /// A uniform random `planar-box` policy (reseeded by every `reset`).
    pub fn new() -> Self {
        use rand::SeedableRng;
        Self { rng: rand_chacha::ChaCha8Rng::seed_from_u64(0) }
    }
}

impl BoxPolicy for BoxRandomPolicy {
    fn act(&mut self, _obs: &[f32]) -> [f32; 2] {
        use rand::Rng;
        [self.rng.random_range(-1.0f32..=1.0), self.rng.random_range(-1.0f32..=1.0)]
    }

    fn reset(&mut self, episode_seed: u64) {
        use rand::SeedableRng;
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(episode_seed);
        self.rng.set_stream(2);
    }

    fn name(&self) -> &str {
        "random"
    }
}

/// The scripted reference policy on `planar-box`: [`ScriptedPolicy`] over `planar-9`, each
/// choice played as its point of the box, so it plays the same episodes as on `planar-9`.
#[derive(Debug, Clone)]
pub struct BoxScriptedPolicy {
    inner: ScriptedPolicy,
}

impl Default for BoxScriptedPolicy {
    fn default() -> Self {
        Self::new()
    }
}

impl BoxScriptedPolicy {
    /// The scripted policy with `planar-9`'s choices.
    pub fn new() -> Self {
        Self { inner: ScriptedPolicy::new(ActionSet::Planar9) }
    }
}

impl BoxPolicy for BoxScriptedPolicy {
    fn act(&mut self, obs: &[f32]) -> [f32; 2] {
        let id = self.inner.act(obs);
        ActionSet::Planar9.actions()[id].box_action
    }

    fn reset(&mut self, episode_seed: u64) {
        self.inner.reset(episode_seed);
    }

    fn name(&self) -> &str {
        "scripted"
    }
}
