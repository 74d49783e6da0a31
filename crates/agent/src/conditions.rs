//! Training conditions: the distribution each training episode's condition is drawn from.
//!
//! Why here, and generic: the agent config must say everything that shaped a run, and a sweep
//! patches that config, so the distribution is a section of it (`[[training_conditions]]`) and
//! an ablation axis like any other key. What a field *means* (friction, camera pose, …) belongs
//! to the task; this module only knows named components with weights whose fields are fixed
//! numbers, fixed vectors, or uniform ranges `{ min, max }` over either. The driver that knows
//! the task turns a [`DrawnCondition`] into the environment's condition and checks the field
//! names and physical ranges.
//!
//! Why counter-based: the condition of training episode `i` is a pure function of
//! `(run seed, i)` ([`draw`]), seeded from its own stream and the episode index, not a position
//! in a shared generator. So resuming a run, the number of matrix-product threads and how long
//! earlier episodes lasted cannot change which episode got which condition.
//!
//! ```toml
//! [[training_conditions]]
//! name = "nominal"
//! weight = 0.25
//!
//! [[training_conditions]]
//! name = "randomized"
//! weight = 0.75
//! friction_scale = { min = 0.3, max = 2.0 }
//! camera_translation = { min = [-0.02, -0.02, 0.0], max = [0.02, 0.02, 0.0] }
//! ```
//!
//! A range whose `min` equals its `max` is that fixed value (it draws nothing the label would
//! name). A config without the section trains every episode under the task's nominal condition,
//! exactly as one component named `nominal` without fields does.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::AgentError;
use crate::seeding::{derive_seed, splitmix64};

/// Stream tag of the training-condition draws (see [`crate::seeding`]).
pub const STREAM_CONDITIONS: u64 = 5;

/// Name of the implied single component of a config without `[[training_conditions]]`.
pub const NOMINAL: &str = "nominal";

/// One named component of the training distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingCondition {
    /// Shown in training metrics (`train/<name>/…`) and audit sources (`replay: <name>`).
    pub name: String,
    /// Relative probability of this component (finite, ≥ 0; the weights must not sum to 0).
    #[serde(default = "one")]
    pub weight: f64,
    /// Perturbation fields, named as the task's panel conditions name them.
    #[serde(flatten)]
    pub fields: BTreeMap<String, FieldSpec>,
}

fn one() -> f64 {
    1.0
}

/// A number or a list of numbers.
#[derive(Debug, Clone, PartialEq)]
pub enum FieldValue {
    /// One number.
    Scalar(f64),
    /// A fixed-length list (e.g. a camera translation `[x, y, z]`).
    Vector(Vec<f64>),
}

/// A field of a component: a fixed value, or uniform between `min` and `max` (per element).
#[derive(Debug, Clone, PartialEq)]
pub enum FieldSpec {
    /// Always this value.
    Fixed(FieldValue),
    /// Uniform in `[min, max]`, each element independently.
    Uniform {
        /// Lower bound.
        min: FieldValue,
        /// Upper bound (same shape as `min`).
        max: FieldValue,
    },
}

impl FieldValue {
    fn elements(&self) -> &[f64] {
        match self {
            FieldValue::Scalar(x) => std::slice::from_ref(x),
            FieldValue::Vector(v) => v,
        }
    }

    fn from_toml(v: &toml::Value) -> Result<Self, String> {
        let number = |v: &toml::Value| match v {
            toml::Value::Float(x) => Some(*x),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        };
        match v {
            toml::Value::Array(items) => items
                .iter()
                .map(|x| number(x).ok_or(()))
                .collect::<Result<Vec<_>, _>>()
                .map(FieldValue::Vector)
                .map_err(|()| "a list must hold numbers only".to_string()),
            other => number(other)
                .map(FieldValue::Scalar)
                .ok_or_else(|| "expected a number, a list of numbers, or { min = …, max = … }".to_string()),
        }
    }

    fn to_toml(&self) -> toml::Value {
        match self {
            FieldValue::Scalar(x) => toml::Value::Float(*x),
            FieldValue::Vector(v) => toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect()),
        }
    }

    /// The value as JSON (a number or an array), for building the task's condition.
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            FieldValue::Scalar(x) => serde_json::json!(x),
            FieldValue::Vector(v) => serde_json::json!(v),
        }
    }

    fn label(&self) -> String {
        let f = |x: f64| {
            let s = format!("{x:.4}");
            let s = s.trim_end_matches('0').trim_end_matches('.');
            if s == "-0" { "0".to_string() } else { s.to_string() }
        };
        match self {
            FieldValue::Scalar(x) => f(*x),
            FieldValue::Vector(v) => format!("[{}]", v.iter().map(|x| f(*x)).collect::<Vec<_>>().join(", ")),
        }
    }
}

impl FieldSpec {
    /// `true` for a range that can draw more than one value.
    pub fn is_random(&self) -> bool {
        match self {
            FieldSpec::Fixed(_) => false,
            FieldSpec::Uniform { min, max } => min != max,
        }
    }

    /// The lower and upper corner of the values it can take (equal for a fixed value).
    pub fn bounds(&self) -> (&FieldValue, &FieldValue) {
        match self {
            FieldSpec::Fixed(v) => (v, v),
            FieldSpec::Uniform { min, max } => (min, max),
        }
    }
}

impl<'de> Deserialize<'de> for FieldSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = toml::Value::deserialize(d)?;
        match &v {
            toml::Value::Table(t) => {
                if let Some(k) = t.keys().find(|k| *k != "min" && *k != "max") {
                    return Err(D::Error::custom(format!(
                        "unknown key `{k}` in a range (a range is {{ min = …, max = … }})"
                    )));
                }
                let bound = |k: &str| {
                    t.get(k)
                        .ok_or_else(|| {
                            D::Error::custom(format!(
                                "a range needs `{k}` (a range is {{ min = …, max = … }})"
                            ))
                        })
                        .and_then(|x| {
                            FieldValue::from_toml(x).map_err(|e| D::Error::custom(format!("`{k}`: {e}")))
                        })
                };
                Ok(FieldSpec::Uniform { min: bound("min")?, max: bound("max")? })
            }
            other => FieldValue::from_toml(other).map(FieldSpec::Fixed).map_err(D::Error::custom),
        }
    }
}

impl Serialize for FieldSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            FieldSpec::Fixed(v) => v.to_toml().serialize(s),
            FieldSpec::Uniform { min, max } => {
                let mut t = toml::Table::new();
                t.insert("min".into(), min.to_toml());
                t.insert("max".into(), max.to_toml());
                toml::Value::Table(t).serialize(s)
            }
        }
    }
}

/// The condition one training episode ran under.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnCondition {
    /// Index of its component in the config's list (what replay keeps with each transition).
    pub component: u32,
    /// The component's name.
    pub name: String,
    /// The component's name, followed by the drawn value of each random field:
    /// `randomized(friction_scale=0.8342, camera_translation=[0.0123, -0.004, 0])`.
    pub label: String,
    /// Every field's value for this episode (fixed ones included), by field name.
    pub values: BTreeMap<String, FieldValue>,
}

/// Checks a distribution; errors name the field as `training_conditions[i].<field>`.
pub fn validate(conditions: &[TrainingCondition]) -> Result<(), AgentError> {
    let bad = |field: String, reason: String| Err(AgentError::config(field, reason));
    if conditions.is_empty() {
        return bad("training_conditions".into(), "must list at least one condition (or be left out)".into());
    }
    let mut names = std::collections::BTreeSet::new();
    for (i, c) in conditions.iter().enumerate() {
        let at = |f: &str| format!("training_conditions[{i}].{f}");
        if c.name.trim().is_empty() {
            return bad(at("name"), "must not be empty".into());
        }
        if !names.insert(c.name.as_str()) {
            return bad(at("name"), format!("`{}` is used by two conditions", c.name));
        }
        if !c.weight.is_finite() || c.weight < 0.0 {
            return bad(at("weight"), format!("{} must be a finite number ≥ 0", c.weight));
        }
        for (field, spec) in &c.fields {
            let (lo, hi) = spec.bounds();
            let (lo_e, hi_e) = (lo.elements(), hi.elements());
            if lo_e.iter().chain(hi_e).any(|x| !x.is_finite()) {
                return bad(at(field), "every value must be finite (no NaN or inf)".into());
            }
            if std::mem::discriminant(lo) != std::mem::discriminant(hi) || lo_e.len() != hi_e.len() {
                return bad(at(field), format!("min {} and max {} differ in shape", lo.label(), hi.label()));
            }
            if let Some(k) = (0..lo_e.len()).find(|&k| lo_e[k] > hi_e[k]) {
                let which = if matches!(lo, FieldValue::Vector(_)) {
                    format!(" (element {k})")
                } else {
                    String::new()
                };
                return bad(at(field), format!("min {} > max {}{which}", lo.label(), hi.label()));
            }
        }
    }
    let total: f64 = conditions.iter().map(|c| c.weight).sum();
    if total <= 0.0 || !total.is_finite() {
        return bad(
            "training_conditions".into(),
            format!("the weights sum to {total}: at least one must be > 0"),
        );
    }
    Ok(())
}

/// The condition of training episode `episode` of run `run_seed`: a pure function of the two
/// (see the module docs). `conditions` must have passed [`validate`].
pub fn draw(conditions: &[TrainingCondition], run_seed: u64, episode: u64) -> DrawnCondition {
    let mut rng =
        ChaCha8Rng::seed_from_u64(splitmix64(derive_seed(run_seed, STREAM_CONDITIONS) ^ splitmix64(episode)));
    let total: f64 = conditions.iter().map(|c| c.weight).sum();
    let u = rng.random::<f64>() * total;
    let mut acc = 0.0;
    let mut component = conditions.iter().rposition(|c| c.weight > 0.0).unwrap_or(0);
    for (i, c) in conditions.iter().enumerate() {
        acc += c.weight;
        if c.weight > 0.0 && u < acc {
            component = i;
            break;
        }
    }
    let c = &conditions[component];
    let mut values = BTreeMap::new();
    let mut drawn = Vec::new();
    for (field, spec) in &c.fields {
        let value = match spec {
            FieldSpec::Fixed(v) => v.clone(),
            FieldSpec::Uniform { min, max } => {
                let pick = |lo: f64, hi: f64, rng: &mut ChaCha8Rng| {
                    let t = rng.random::<f64>();
                    if lo == hi { lo } else { lo + t * (hi - lo) }
                };
                match (min, max) {
                    (FieldValue::Scalar(lo), FieldValue::Scalar(hi)) => {
                        FieldValue::Scalar(pick(*lo, *hi, &mut rng))
                    }
                    (lo, hi) => FieldValue::Vector(
                        lo.elements()
                            .iter()
                            .zip(hi.elements())
                            .map(|(&l, &h)| pick(l, h, &mut rng))
                            .collect(),
                    ),
                }
            }
        };
        if spec.is_random() {
            drawn.push(format!("{field}={}", value.label()));
        }
        values.insert(field.clone(), value);
    }
    let label = if drawn.is_empty() { c.name.clone() } else { format!("{}({})", c.name, drawn.join(", ")) };
    DrawnCondition { component: component as u32, name: c.name.clone(), label, values }
}

/// One line describing a distribution for tables and run records: `nominal`, or each component
/// as `name` / `name (w 0.75): friction_scale ∈ [0.3, 2], …`.
pub fn describe(conditions: Option<&[TrainingCondition]>) -> String {
    let Some(conditions) = conditions else {
        return NOMINAL.to_string();
    };
    let total: f64 = conditions.iter().map(|c| c.weight).sum();
    conditions
        .iter()
        .map(|c| {
            let mut s = c.name.clone();
            if conditions.len() > 1 {
                s.push_str(&format!(" (p {})", FieldValue::Scalar(c.weight / total).label()));
            }
            let fields: Vec<String> = c
                .fields
                .iter()
                .map(|(f, spec)| match spec {
                    FieldSpec::Fixed(v) => format!("{f} = {}", v.label()),
                    FieldSpec::Uniform { min, max } if min == max => format!("{f} = {}", min.label()),
                    FieldSpec::Uniform { min, max } => format!("{f} ∈ {}…{}", min.label(), max.label()),
                })
                .collect();
            if !fields.is_empty() {
                s.push_str(": ");
                s.push_str(&fields.join(", "));
            }
            s
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// What the trainer asks at each training episode's reset.
pub trait ConditionSchedule<C> {
    /// The condition of training episode `episode` (0-based) and the tag replay keeps with each
    /// of its transitions (the component index for a [`TrainingCondition`] list).
    fn episode_condition(&self, episode: u64) -> Result<(C, u32), AgentError>;
}

/// Every episode under the same condition, tag 0.
#[derive(Debug, Clone, Copy)]
pub struct Always<'a, C>(pub &'a C);

impl<C: Clone> ConditionSchedule<C> for Always<'_, C> {
    fn episode_condition(&self, _episode: u64) -> Result<(C, u32), AgentError> {
        Ok((self.0.clone(), 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<TrainingCondition>, String> {
        #[derive(Deserialize)]
        struct F {
            training_conditions: Vec<TrainingCondition>,
        }
        let f: F = toml::from_str(text).map_err(|e| e.to_string())?;
        validate(&f.training_conditions).map_err(|e| e.to_string())?;
        Ok(f.training_conditions)
    }

    #[test]
    fn draws_are_a_pure_function_of_seed_and_episode() {
        let c = parse(
            "[[training_conditions]]\nname = \"a\"\nweight = 1\nfriction_scale = { min = 0.3, max = 2.0 }\n\
             [[training_conditions]]\nname = \"b\"\nweight = 3\ncamera_translation = { min = [-0.02, -0.02, 0], max = [0.02, 0.02, 0] }\n",
        )
        .unwrap();
        let forward: Vec<_> = (0..50).map(|i| draw(&c, 7, i)).collect();
        let backward: Vec<_> = (0..50).rev().map(|i| draw(&c, 7, i)).collect();
        assert!(forward.iter().eq(backward.iter().rev()), "order of asking must not matter");
        assert_ne!(forward, (0..50).map(|i| draw(&c, 8, i)).collect::<Vec<_>>(), "the seed matters");
        for d in &forward {
            match d.name.as_str() {
                "a" => {
                    let FieldValue::Scalar(f) = d.values["friction_scale"] else { panic!() };
                    assert!((0.3..=2.0).contains(&f));
                    assert!(d.label.starts_with("a(friction_scale="), "{}", d.label);
                }
                "b" => {
                    let FieldValue::Vector(v) = &d.values["camera_translation"] else { panic!() };
                    assert_eq!(v[2], 0.0, "a degenerate element stays fixed");
                    assert!(v[0].abs() <= 0.02 && v[1].abs() <= 0.02);
                }
                other => panic!("{other}"),
            }
        }
    }

    #[test]
    fn bad_ranges_name_the_field() {
        let cases = [
            (
                "name = \"a\"\nfriction_scale = { min = 2.0, max = 0.3 }",
                "training_conditions[0].friction_scale",
                "min 2 > max 0.3",
            ),
            ("name = \"a\"\nfriction_scale = nan", "training_conditions[0].friction_scale", "finite"),
            ("name = \"a\"\nweight = 0", "training_conditions", "sum to 0"),
            ("name = \"a\"\nweight = -1", "training_conditions[0].weight", "≥ 0"),
            (
                "name = \"a\"\ncamera_translation = { min = [0, 0], max = [0, 0, 0] }",
                "camera_translation",
                "shape",
            ),
            ("name = \"a\"\nfriction_scale = { min = 0.3 }", "", "needs `max`"),
            ("name = \"a\"\nfriction_scale = { min = 0.3, max = 1, mean = 2 }", "", "unknown key `mean`"),
            ("name = \"a\"\nfriction_scale = \"low\"", "", "expected a number"),
            ("name = \"\"", "training_conditions[0].name", "empty"),
        ];
        for (body, field, reason) in cases {
            let e = parse(&format!("[[training_conditions]]\n{body}\n")).unwrap_err();
            assert!(e.contains(field) && e.contains(reason), "{body}: {e}");
        }
        let e = parse("[[training_conditions]]\nname = \"a\"\n[[training_conditions]]\nname = \"a\"\n")
            .unwrap_err();
        assert!(e.contains("training_conditions[1].name"), "{e}");
    }

    /// Goodness of fit, significance 0.001 each: component frequencies against their weights
    /// (Pearson χ², 2 degrees of freedom) and a ranged field against the uniform distribution
    /// (Kolmogorov–Smirnov). Each test's p-value is a fixed number (the draws are deterministic);
    /// a broken draw (wrong weights, a range drawn off its bounds or not uniformly) fails them.
    #[test]
    fn draws_follow_the_configured_distribution() {
        let c = parse(
            "[[training_conditions]]\nname = \"a\"\nweight = 0.2\n\
             [[training_conditions]]\nname = \"b\"\nweight = 0.5\nobject_yaw_deg = { min = -10, max = 30 }\n\
             [[training_conditions]]\nname = \"c\"\nweight = 0.3\n\
             [[training_conditions]]\nname = \"never\"\nweight = 0\n",
        )
        .unwrap();
        let n = 20_000u64;
        let mut counts = [0u64; 4];
        let mut yaw = Vec::new();
        for i in 0..n {
            let d = draw(&c, 42, i);
            counts[d.component as usize] += 1;
            if let Some(FieldValue::Scalar(y)) = d.values.get("object_yaw_deg") {
                yaw.push(*y);
            }
        }
        assert_eq!(counts[3], 0, "a zero-weight condition is never drawn");
        let chi2: f64 = [0.2, 0.5, 0.3]
            .iter()
            .zip(&counts)
            .map(|(p, &k)| {
                let e = p * n as f64;
                (k as f64 - e).powi(2) / e
            })
            .sum();
        // χ²(2) upper 0.001 quantile = −2 ln(0.001) = 13.8155.
        assert!(chi2 < 13.8155, "component counts {counts:?}: χ² = {chi2}");
        yaw.sort_by(f64::total_cmp);
        let m = yaw.len() as f64;
        let d_ks = yaw
            .iter()
            .enumerate()
            .map(|(k, &y)| {
                let f = (y + 10.0) / 40.0;
                (f - k as f64 / m).abs().max(((k + 1) as f64 / m - f).abs())
            })
            .fold(0.0, f64::max);
        // KS critical value at 0.001 ≈ 1.9495 / √m.
        assert!(d_ks < 1.9495 / m.sqrt(), "KS distance {d_ks} on {m} draws");
        assert!(yaw.first().unwrap() >= &-10.0 && yaw.last().unwrap() <= &30.0);
    }

    #[test]
    fn toml_round_trips_and_describes() {
        let c = parse(
            "[[training_conditions]]\nname = \"nominal\"\nweight = 1\n\
             [[training_conditions]]\nname = \"r\"\nweight = 3\nfriction_scale = { min = 0.3, max = 2 }\nobject_mass_scale = 1.5\n",
        )
        .unwrap();
        #[derive(Serialize, Deserialize)]
        struct F {
            training_conditions: Vec<TrainingCondition>,
        }
        let text = toml::to_string(&F { training_conditions: c.clone() }).unwrap();
        let back: F = toml::from_str(&text).unwrap();
        assert_eq!(back.training_conditions, c, "{text}");
        assert_eq!(
            describe(Some(&c)),
            "nominal (p 0.25); r (p 0.75): friction_scale ∈ 0.3…2, object_mass_scale = 1.5"
        );
        assert_eq!(describe(None), "nominal");
    }
}
