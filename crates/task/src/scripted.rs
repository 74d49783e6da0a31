//! The scripted reference policy: the sanity check that push-v1 is solvable with its actions,
//! and a row in every table.
//!
//! It reads only the observation (what a learner sees): pick the axis with the larger
//! object→goal error, get behind the block on that axis (going around it, never through it),
//! line up, push with coarse steps far from the goal and nudges near it. It keeps one piece of
//! state, the axis being worked, so it does not dither between two nearly equal errors. On
//! `planar-box` it plays each of its `planar-9` choices as that action's point of the box, so it
//! plays the same episodes on both sets.

use gym::{Action, Policy};

use crate::ActionSet;

/// Half-extent of the cube, m.
const CUBE_HALF: f64 = 0.025;
/// Half-size of the closed fingers' footprint along x and y, m (two 10×5 mm half-size boxes,
/// 4 mm apart along y).
const FINGERS_HALF: [f64; 2] = [0.010, 0.012];

/// Get behind the block relative to the goal, push it there.
#[derive(Debug, Clone)]
pub struct ScriptedPolicy {
    /// The discrete set it chooses from (`planar-9` for `planar-box`).
    actions: ActionSet,
    /// Plays each choice as its point of the box (`planar-box`).
    as_box: bool,
    axis: Option<usize>,
}

impl ScriptedPolicy {
    /// A scripted policy for `actions` (it uses nudges only when the set has them; on
    /// `planar-box`, `planar-9`'s choices as points of the box).
    pub fn new(actions: ActionSet) -> Self {
        let as_box = actions.is_continuous();
        Self { actions: if as_box { ActionSet::Planar9 } else { actions }, as_box, axis: None }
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
    fn act(&mut self, obs: &[f32]) -> Result<Action, String> {
        let id = self.choose(obs);
        Ok(if self.as_box {
            Action::Vector(self.actions.actions()[id].box_action.to_vec())
        } else {
            Action::Index(id)
        })
    }

    fn reset(&mut self, _episode_seed: u64) {
        self.axis = None;
    }

    fn name(&self) -> &str {
        "scripted"
    }
}

impl ScriptedPolicy {
    /// The id, in its discrete set, of the action for `obs`.
    fn choose(&mut self, obs: &[f32]) -> usize {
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
}

/// Uniformly random actions, drawn from the episode seed (ChaCha8 stream 2), so a random
/// baseline row is as reproducible as any other: an index of a discrete set, or each value of a
/// `planar-box` action uniform in [−1, 1].
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    actions: ActionSet,
    rng: rand_chacha::ChaCha8Rng,
}

impl RandomPolicy {
    /// A random policy over `actions`.
    pub fn new(actions: ActionSet) -> Self {
        use rand::SeedableRng;
        Self { actions, rng: rand_chacha::ChaCha8Rng::seed_from_u64(0) }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _obs: &[f32]) -> Result<Action, String> {
        use rand::Rng;
        Ok(match self.actions.action_dim() {
            Some(dim) => Action::Vector((0..dim).map(|_| self.rng.random_range(-1.0f32..=1.0)).collect()),
            None => Action::Index(self.rng.random_range(0..self.actions.len())),
        })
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
