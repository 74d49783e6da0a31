//! A run's training conditions as push-v1 conditions: the agent config's
//! `[[training_conditions]]` (generic numbers, see [`agent::conditions`]) checked against the
//! task's perturbation fields and turned into the [`task::Condition`] each training episode
//! resets under.
//!
//! Why here: the agent crate knows nothing of friction or cameras, the task crate nothing of
//! configs; this driver knows both. The field names are the panel's (`friction_scale`,
//! `camera_translation`, …), so a training distribution and an evaluation panel speak the same
//! language, and the same [`task::Condition::validate`] refuses an impossible value in either.

use agent::conditions::{self, ConditionSchedule, DrawnCondition, FieldValue, TrainingCondition};
use agent::{AgentError, DqnConfig};
use task::Condition;

/// Checks every field of every training condition against push-v1: an unknown field, a value
/// of the wrong shape, or a range whose bound is impossible (a friction or mass scale ≤ 0, a
/// negative noise, an offset off the table) is an error naming `training_conditions[i].field`.
/// Each constraint is an interval per field, so checking both bounds checks the whole range.
pub fn check(config: &DqnConfig) -> Result<(), AgentError> {
    check_list(config.training_conditions.as_deref())
}

/// [`check`] of a list of training conditions (an actor-critic config's too).
pub fn check_list(conditions: Option<&[TrainingCondition]>) -> Result<(), AgentError> {
    let Some(list) = conditions else { return Ok(()) };
    for (i, c) in list.iter().enumerate() {
        for (field, spec) in &c.fields {
            let at = format!("training_conditions[{i}].{field}");
            let (lo, hi) = spec.bounds();
            for (which, value) in [("min", lo), ("max", hi)] {
                let mut one = std::collections::BTreeMap::new();
                one.insert(field.clone(), value.clone());
                let cond = task_condition(&c.name, &one).map_err(|e| AgentError::config(&at, e))?;
                cond.validate().map_err(|e| {
                    let reason = match e {
                        task::TaskError::InvalidCondition { value, reason, .. } => {
                            if spec.is_random() {
                                format!("{which} {value} {reason}")
                            } else {
                                format!("{value} {reason}")
                            }
                        }
                        other => other.to_string(),
                    };
                    AgentError::config(&at, reason)
                })?;
            }
        }
    }
    Ok(())
}

/// The push-v1 condition named `name` with `values` set (every other field nominal).
fn task_condition(
    name: &str,
    values: &std::collections::BTreeMap<String, FieldValue>,
) -> Result<Condition, String> {
    let mut map = serde_json::Map::new();
    map.insert("name".into(), serde_json::Value::String(name.into()));
    for (k, v) in values {
        if k == "name" {
            return Err("`name` is the condition's name, not a perturbation".into());
        }
        map.insert(k.clone(), v.to_json());
    }
    serde_json::from_value(serde_json::Value::Object(map)).map_err(|e| {
        let msg = e.to_string();
        if msg.contains("unknown field") {
            format!(
                "{msg} (a training condition sets the fields a panel condition does: \
                 docs/push-v1.md §Perturbations)"
            )
        } else {
            msg
        }
    })
}

/// Which condition each training episode of a run resets under.
#[derive(Debug, Clone)]
pub struct TrainingSchedule {
    conditions: Option<Vec<TrainingCondition>>,
    seed: u64,
}

impl TrainingSchedule {
    /// The schedule of `config` for run seed `seed` (`config` validated and [`check`]ed).
    pub fn new(config: &DqnConfig, seed: u64) -> Self {
        Self::of(config.training_conditions.as_deref(), seed)
    }

    /// The schedule of a list of training conditions ([`check_list`]ed) for run seed `seed`.
    pub fn of(conditions: Option<&[TrainingCondition]>, seed: u64) -> Self {
        Self { conditions: conditions.map(<[TrainingCondition]>::to_vec), seed }
    }

    /// The run seed the draws are made for.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// What training episode `episode` drew (`nominal`, component 0, without the section).
    pub fn drawn(&self, episode: u64) -> DrawnCondition {
        match &self.conditions {
            Some(list) => conditions::draw(list, self.seed, episode),
            None => DrawnCondition {
                component: 0,
                name: conditions::NOMINAL.into(),
                label: conditions::NOMINAL.into(),
                values: Default::default(),
            },
        }
    }

    /// Names of the components, in tag order (what training metrics are grouped by).
    pub fn component_names(&self) -> Vec<String> {
        match &self.conditions {
            Some(list) => list.iter().map(|c| c.name.clone()).collect(),
            None => vec![conditions::NOMINAL.into()],
        }
    }

    /// The push-v1 condition of training episode `episode`, named by its label.
    pub fn condition(&self, episode: u64) -> Result<(Condition, DrawnCondition), AgentError> {
        let d = self.drawn(episode);
        if self.conditions.is_none() {
            // Without the section every episode is nominal: no values to build it from.
            return Ok((Condition::nominal(), d));
        }
        let c = task_condition(&d.label, &d.values)
            .map_err(|e| AgentError::config(format!("training_conditions[{}]", d.component), e))?;
        Ok((c, d))
    }
}

impl ConditionSchedule<Condition> for TrainingSchedule {
    fn episode_condition(&self, episode: u64) -> Result<(Condition, u32), AgentError> {
        let (c, d) = self.condition(episode)?;
        Ok((c, d.component))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(body: &str) -> Result<DqnConfig, String> {
        let c = DqnConfig::from_toml_str(body).map_err(|e| e.to_string())?;
        check(&c).map_err(|e| e.to_string())?;
        Ok(c)
    }

    #[test]
    fn impossible_push_v1_values_are_refused_naming_the_field() {
        let cases = [
            (
                "friction_scale = { min = -0.5, max = 2.0 }",
                "training_conditions[0].friction_scale",
                "min -0.5",
            ),
            ("object_mass_scale = 0", "training_conditions[0].object_mass_scale", "> 0"),
            ("obs_noise_std = { min = -0.001, max = 0.0 }", "obs_noise_std", "≥ 0"),
            ("frction_scale = 1.0", "training_conditions[0].frction_scale", "unknown field"),
            ("camera_translation = 0.02", "camera_translation", "invalid type"),
            ("object_offset = { min = [0, 0], max = [0.5, 0] }", "object_offset", "max"),
        ];
        for (field, at, reason) in cases {
            let e = config(&format!("[[training_conditions]]\nname = \"r\"\n{field}\n")).unwrap_err();
            assert!(e.contains(at) && e.contains(reason), "{field}: {e}");
        }
    }

    #[test]
    fn episodes_get_task_conditions_with_the_drawn_values() {
        let c = config(
            "[[training_conditions]]\nname = \"r\"\nfriction_scale = { min = 0.3, max = 2.0 }\n\
             camera_translation = { min = [-0.02, -0.02, 0], max = [0.02, 0.02, 0] }\nobject_mass_scale = 1.5\n",
        )
        .unwrap();
        let s = TrainingSchedule::new(&c, 3);
        for i in 0..20 {
            let (cond, d) = s.condition(i).unwrap();
            assert!((0.3..=2.0).contains(&cond.friction_scale));
            assert_eq!(cond.object_mass_scale, 1.5);
            assert_eq!(cond.camera_translation[2], 0.0);
            assert!(cond.camera_translation[0] != 0.0);
            assert_eq!(cond.name, d.label);
            assert!(d.label.starts_with("r(camera_translation=[") && d.label.contains("friction_scale="));
            cond.validate().unwrap();
        }
        let nominal = TrainingSchedule::new(&DqnConfig::default(), 3);
        assert_eq!(nominal.condition(5).unwrap().0, Condition::nominal());
    }
}
