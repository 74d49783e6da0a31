//! The 21-value observation as a named layout (docs/push-v1.md §Observation). Logs, the audit
//! and the TD diagnostics name values by these fields, never by bare index.

/// One named field of the observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsField {
    /// Field name as docs/push-v1.md spells it.
    pub name: &'static str,
    /// Index of its first value.
    pub offset: usize,
    /// Number of values.
    pub len: usize,
}

/// Observation length.
pub const OBS_DIM: usize = 21;

/// The fields in order; offsets are contiguous and cover `0..OBS_DIM`.
pub const OBS_FIELDS: [ObsField; 10] = [
    ObsField { name: "grip_pos", offset: 0, len: 3 },
    ObsField { name: "grip_vel", offset: 3, len: 3 },
    ObsField { name: "obj_pos_seen", offset: 6, len: 3 },
    ObsField { name: "obj_yaw_seen", offset: 9, len: 2 },
    ObsField { name: "goal_xy", offset: 11, len: 2 },
    ObsField { name: "obj_minus_grip", offset: 13, len: 3 },
    ObsField { name: "goal_minus_obj", offset: 16, len: 2 },
    ObsField { name: "contact", offset: 18, len: 1 },
    ObsField { name: "grip_load", offset: 19, len: 1 },
    ObsField { name: "finger_gap", offset: 20, len: 1 },
];

/// Looks a field up by name.
pub fn field(name: &str) -> Option<ObsField> {
    OBS_FIELDS.iter().copied().find(|f| f.name == name)
}

/// The values of field `f` in `obs`.
pub fn values<'a>(obs: &'a [f32], f: &ObsField) -> &'a [f32] {
    &obs[f.offset..f.offset + f.len]
}

/// A name for every scalar: `grip_pos.x`, ..., `obj_yaw_seen.sin`, `obj_yaw_seen.cos`, `contact`.
pub fn scalar_names() -> Vec<String> {
    let mut names = Vec::with_capacity(OBS_DIM);
    for f in OBS_FIELDS {
        let suffixes: &[&str] = match (f.name, f.len) {
            ("obj_yaw_seen", _) => &["sin", "cos"],
            (_, 1) => &[""],
            (_, 2) => &["x", "y"],
            _ => &["x", "y", "z"],
        };
        for s in suffixes {
            names.push(if s.is_empty() { f.name.to_string() } else { format!("{}.{s}", f.name) });
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_contiguous_and_complete() {
        let mut next = 0;
        for f in OBS_FIELDS {
            assert_eq!(f.offset, next, "{} starts at {}", f.name, f.offset);
            next += f.len;
        }
        assert_eq!(next, OBS_DIM);
        assert_eq!(scalar_names().len(), OBS_DIM);
        assert_eq!(scalar_names()[9], "obj_yaw_seen.sin");
    }
}
