//! Named action sets. The action set is part of a result's identity, so it travels by name
//! (`planar-9`, `planar-5`, `planar-box`) and every discrete action has a name the logs print.
//!
//! Why one conversion for both kinds: push-v1 defines the discrete actions as points of the
//! continuous box (`hold` is a = (0, 0), `push_pos_x` is a = (1, 0), a nudge is a component of
//! ±0.25), so a discrete and a continuous agent must move the gripper target through the same
//! arithmetic. [`box_delta`] is that arithmetic: every discrete action's `delta` is computed by
//! it at compile time from the action's `box_action`, and the env applies a continuous action
//! through it too. Because 0.25 is a power of two, `0.02 · 0.25` is exactly the f64 nearest to
//! 0.005: the deltas are the same bits as the decimal constants of the definition.

use crate::TaskError;

/// Target move per axis for a box component of 1, m (docs/push-v1.md §Actions: a coarse push).
pub const BOX_STEP_M: f64 = 0.02;
/// Length of a `planar-box` action: (x, y).
pub const BOX_DIM: usize = 2;
/// Box component of a nudge (0.005 m = 0.25 · 0.02 m).
const NUDGE: f32 = 0.25;

/// The gripper-target delta (x, y) of a box action `a`, m: `0.02 · a` per axis. The one place
/// that turns an action into a target move, for the discrete and the continuous sets alike.
pub const fn box_delta(a: [f32; 2]) -> [f64; 2] {
    [BOX_STEP_M * a[0] as f64, BOX_STEP_M * a[1] as f64]
}

/// A `planar-box` action checked and clipped to [−1, 1]²: the values applied and whether any
/// was outside the box. A wrong length or a NaN/infinite value is an error naming it.
pub fn clip_to_box(action: &[f32]) -> Result<([f32; 2], bool), TaskError> {
    let set = ActionSet::PlanarBox.name();
    // The one action check (gym's), its errors named for this set.
    ActionSet::PlanarBox.space().check(gym::ActionRef::Vector(action)).map_err(|e| match e {
        gym::ActionError::Length { expected, got } => TaskError::ActionLength { set, expected, got },
        gym::ActionError::NonFinite { index, value } => TaskError::NonFiniteAction { set, index, value },
        other => TaskError::ActionKind { set, expected: "2 finite values", got: other.to_string() },
    })?;
    let (x, y) = (action[0], action[1]); // checked: exactly BOX_DIM values
    let clipped = [x.clamp(-1.0, 1.0), y.clamp(-1.0, 1.0)];
    Ok((clipped, clipped != [x, y]))
}

/// One discrete action: a named change of the gripper's (x, y) position target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// Stable name (`push_pos_x`, ...).
    pub name: &'static str,
    /// The action as a point of the `planar-box` set (`push_pos_x` is (1, 0)).
    pub box_action: [f32; 2],
    /// Target delta in x and y, m: `box_delta(box_action)`.
    pub delta: [f64; 2],
}

impl Action {
    const fn at(name: &'static str, box_action: [f32; 2]) -> Self {
        Self { name, box_action, delta: box_delta(box_action) }
    }
}

const PLANAR_9: [Action; 9] = [
    Action::at("hold", [0.0, 0.0]),
    Action::at("push_pos_x", [1.0, 0.0]),
    Action::at("push_neg_x", [-1.0, 0.0]),
    Action::at("push_pos_y", [0.0, 1.0]),
    Action::at("push_neg_y", [0.0, -1.0]),
    Action::at("nudge_pos_x", [NUDGE, 0.0]),
    Action::at("nudge_neg_x", [-NUDGE, 0.0]),
    Action::at("nudge_pos_y", [0.0, NUDGE]),
    Action::at("nudge_neg_y", [0.0, -NUDGE]),
];

/// The action sets push-v1 defines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ActionSet {
    /// The default: hold, four coarse pushes (2 cm), four nudges (5 mm). Ids as in docs/push-v1.md.
    #[default]
    Planar9,
    /// hold and the four coarse pushes only (ids 0–4 of `planar-9`).
    Planar5,
    /// Continuous: a ∈ [−1, 1]² (float32) moves the target by 0.02·a m; it has no discrete
    /// actions (`actions()` is empty) and is stepped with a vector.
    PlanarBox,
}

impl ActionSet {
    /// Looks a set up by its name.
    pub fn from_name(name: &str) -> Result<Self, TaskError> {
        match name {
            "planar-9" => Ok(Self::Planar9),
            "planar-5" => Ok(Self::Planar5),
            "planar-box" => Ok(Self::PlanarBox),
            other => Err(TaskError::UnknownActionSet(other.to_string())),
        }
    }

    /// The set's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Planar9 => "planar-9",
            Self::Planar5 => "planar-5",
            Self::PlanarBox => "planar-box",
        }
    }

    /// True for the continuous set (`planar-box`), stepped with a vector, not an id.
    pub fn is_continuous(self) -> bool {
        self == Self::PlanarBox
    }

    /// The set's action space: `Discrete(n)`, or `Box(-1, 1, (2,))` for `planar-box`.
    pub fn space(self) -> gym::ActionSpace {
        match self.action_dim() {
            Some(dim) => gym::ActionSpace::Box { dim, low: -1.0, high: 1.0 },
            None => gym::ActionSpace::Discrete { n: self.len() },
        }
    }

    /// Length of a continuous action (`Some(2)` for `planar-box`); `None` for a discrete set.
    pub fn action_dim(self) -> Option<usize> {
        self.is_continuous().then_some(BOX_DIM)
    }

    /// The discrete actions, indexed by id (none for the continuous set).
    pub fn actions(self) -> &'static [Action] {
        match self {
            Self::Planar9 => &PLANAR_9,
            Self::Planar5 => &PLANAR_9[..5],
            Self::PlanarBox => &[],
        }
    }

    /// Number of discrete actions (0 for the continuous set).
    pub fn len(self) -> usize {
        self.actions().len()
    }

    /// True only for the continuous set: every discrete set has at least `hold`.
    pub fn is_empty(self) -> bool {
        self.actions().is_empty()
    }

    /// The action with id `id`, or an error naming the set and the valid range (or, for the
    /// continuous set, saying it takes no ids).
    pub fn get(self, id: usize) -> Result<Action, TaskError> {
        if self.is_continuous() {
            return Err(TaskError::ActionKind {
                set: self.name(),
                expected: "a continuous action (x, y) in [-1, 1]^2",
                got: format!("the discrete action id {id}"),
            });
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_deltas_are_the_definitions_decimal_constants_bit_for_bit() {
        let expect: [(&str, [f64; 2]); 9] = [
            ("hold", [0.0, 0.0]),
            ("push_pos_x", [0.02, 0.0]),
            ("push_neg_x", [-0.02, 0.0]),
            ("push_pos_y", [0.0, 0.02]),
            ("push_neg_y", [0.0, -0.02]),
            ("nudge_pos_x", [0.005, 0.0]),
            ("nudge_neg_x", [-0.005, 0.0]),
            ("nudge_pos_y", [0.0, 0.005]),
            ("nudge_neg_y", [0.0, -0.005]),
        ];
        for (a, (name, delta)) in ActionSet::Planar9.actions().iter().zip(expect) {
            assert_eq!(a.name, name);
            assert_eq!(a.delta.map(f64::to_bits), delta.map(f64::to_bits), "{name}");
        }
    }

    #[test]
    fn planar_box_is_named_continuous_and_has_no_ids() {
        let set = ActionSet::from_name("planar-box").unwrap();
        assert_eq!(set.name(), "planar-box");
        assert!(set.is_continuous() && set.is_empty());
        assert_eq!(set.len(), 0);
        assert_eq!(set.action_dim(), Some(2));
        assert_eq!(ActionSet::Planar9.action_dim(), None);
        let err = set.get(0).unwrap_err();
        assert!(matches!(err, TaskError::ActionKind { set: "planar-box", .. }), "{err}");
        assert!(err.to_string().contains("discrete action id 0"), "{err}");
    }

    #[test]
    fn clip_to_box_clips_reports_and_refuses_bad_input() {
        assert_eq!(clip_to_box(&[0.5, -1.0]).unwrap(), ([0.5, -1.0], false));
        assert_eq!(clip_to_box(&[3.0, -2.0]).unwrap(), ([1.0, -1.0], true));
        assert_eq!(clip_to_box(&[0.0, 1.0001]).unwrap(), ([0.0, 1.0], true));
        let err = clip_to_box(&[0.5]).unwrap_err();
        assert!(matches!(err, TaskError::ActionLength { expected: 2, got: 1, .. }), "{err}");
        let err = clip_to_box(&[0.0, 0.0, 0.0]).unwrap_err();
        assert!(matches!(err, TaskError::ActionLength { got: 3, .. }), "{err}");
        let err = clip_to_box(&[0.0, f32::NAN]).unwrap_err();
        assert!(matches!(err, TaskError::NonFiniteAction { index: 1, .. }), "{err}");
        assert!(err.to_string().contains("NaN"), "{err}");
        let err = clip_to_box(&[f32::NEG_INFINITY, 0.0]).unwrap_err();
        assert!(matches!(err, TaskError::NonFiniteAction { index: 0, .. }), "{err}");
    }
}
