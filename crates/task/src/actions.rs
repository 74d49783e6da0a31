//! Named discrete action sets. The action set is part of a result's identity, so it travels by
//! name (`planar-9`, `planar-5`) and every action has a name the logs print.

use crate::TaskError;

/// One discrete action: a named change of the gripper's (x, y) position target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// Stable name (`push_pos_x`, ...).
    pub name: &'static str,
    /// Target delta in x and y, m.
    pub delta: [f64; 2],
}

const COARSE: f64 = 0.02;
const FINE: f64 = 0.005;

const PLANAR_9: [Action; 9] = [
    Action { name: "hold", delta: [0.0, 0.0] },
    Action { name: "push_pos_x", delta: [COARSE, 0.0] },
    Action { name: "push_neg_x", delta: [-COARSE, 0.0] },
    Action { name: "push_pos_y", delta: [0.0, COARSE] },
    Action { name: "push_neg_y", delta: [0.0, -COARSE] },
    Action { name: "nudge_pos_x", delta: [FINE, 0.0] },
    Action { name: "nudge_neg_x", delta: [-FINE, 0.0] },
    Action { name: "nudge_pos_y", delta: [0.0, FINE] },
    Action { name: "nudge_neg_y", delta: [0.0, -FINE] },
];

/// The action sets push-v1 defines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ActionSet {
    /// The default: hold, four coarse pushes (2 cm), four nudges (5 mm). Ids as in docs/push-v1.md.
    #[default]
    Planar9,
    /// hold and the four coarse pushes only (ids 0–4 of `planar-9`).
    Planar5,
}

impl ActionSet {
    /// Looks a set up by its name.
    pub fn from_name(name: &str) -> Result<Self, TaskError> {
        match name {
            "planar-9" => Ok(Self::Planar9),
            "planar-5" => Ok(Self::Planar5),
            other => Err(TaskError::UnknownActionSet(other.to_string())),
        }
    }

    /// The set's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Planar9 => "planar-9",
            Self::Planar5 => "planar-5",
        }
    }

    /// The actions, indexed by id.
    pub fn actions(self) -> &'static [Action] {
        match self {
            Self::Planar9 => &PLANAR_9,
            Self::Planar5 => &PLANAR_9[..5],
        }
    }

    /// Number of actions.
    pub fn len(self) -> usize {
        self.actions().len()
    }

    /// Always false: every set has at least `hold`.
    pub fn is_empty(self) -> bool {
        false
    }

    /// The action with id `id`, or an error naming the set and the valid range.
    pub fn get(self, id: usize) -> Result<Action, TaskError> {
        self.actions().get(id).copied().ok_or(TaskError::ActionOutOfRange {
            id,
            set: self.name(),
            n: self.len(),
        })
    }

    /// The id of the action named `name`, if the set has it.
    pub fn id_of(self, name: &str) -> Option<usize> {
        self.actions().iter().position(|a| a.name == name)
    }
}
