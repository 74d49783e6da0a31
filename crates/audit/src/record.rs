//! The record schema: one [`TransitionRecord`] per transition, one [`ScenePoses`] per scene
//! frame.

use serde::{Deserialize, Serialize};

/// The five reward terms of the push task. A record's `reward` is their sum
/// (`progress + reach + success + collision + force_spike`, in that order).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RewardTermsRecord {
    #[serde(with = "json_f64")]
    pub progress: f64,
    #[serde(with = "json_f64")]
    pub reach: f64,
    #[serde(with = "json_f64")]
    pub success: f64,
    #[serde(with = "json_f64")]
    pub collision: f64,
    #[serde(with = "json_f64")]
    pub force_spike: f64,
}

impl RewardTermsRecord {
    /// `progress + reach + success + collision + force_spike`, summed in that order.
    pub fn sum(&self) -> f64 {
        self.progress + self.reach + self.success + self.collision + self.force_spike
    }
}

/// One transition `(s, a, r, s')` with everything needed to recompute its TD target.
///
/// Value fields (`gamma` .. `greedy_action`, except `epsilon`) are `None` (JSON `null`) for
/// policies without values (scripted, random): absent, never 0.
///
/// Non-finite floats are written as the JSON strings `"NaN"`, `"Infinity"`, `"-Infinity"` (plain
/// JSON has no such numbers, and serde_json would otherwise write `null`, which reads back as
/// "absent") and read back as the same non-finite value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionRecord {
    /// Run name.
    pub run: String,
    /// Episode id, unique within the file.
    pub episode: u64,
    /// Action index within the episode, from 0.
    pub step: u32,
    /// Episode seed.
    pub seed: u64,
    /// Panel condition name.
    pub condition: String,
    /// Where the transition came from: `"rollout: <condition>"` (evaluation) or
    /// `"replay: <condition>"` (a sampled replay transition, naming the condition it was
    /// collected under). The part before the first `:` is the source kind.
    pub source: String,
    /// [`obs_hash`] of `s`.
    pub obs_hash: String,
    /// [`obs_hash`] of `s'`.
    pub next_obs_hash: String,
    /// Action index, for a discrete action set; `None` for a continuous one (see `action`).
    pub action_id: Option<u32>,
    /// Action name, for a discrete action set; `None` for a continuous one.
    pub action_name: Option<String>,
    /// The action vector, for a continuous action set (`planar-box`: the two components in
    /// `[−1, 1]` the policy chose, before the env clips them to the box); `None` for a
    /// discrete one.
    #[serde(with = "json_f64_vec_opt")]
    pub action: Option<Vec<f64>>,
    #[serde(with = "json_f64")]
    pub reward: f64,
    /// `reward == terms.sum()`. `None` for a sampled replay transition: the buffer keeps the
    /// (n-step, discounted) reward the learner used, not its terms.
    pub terms: Option<RewardTermsRecord>,
    pub terminated: bool,
    pub truncated: bool,
    #[serde(with = "json_f64_opt")]
    pub gamma: Option<f64>,
    /// `Q_online(s, a)`.
    #[serde(with = "json_f64_opt")]
    pub online_q: Option<f64>,
    /// `Q_online(s, ·)`, indexed by action id.
    #[serde(with = "json_f64_vec_opt")]
    pub q_all: Option<Vec<f64>>,
    /// Each online critic's `Q_i(s, a)` for a continuous learner (twins: two, `online_q` the
    /// first); `None` otherwise.
    #[serde(with = "json_f64_vec_opt")]
    pub critic_q: Option<Vec<f64>>,
    /// `B(s')`: double-Q `Q_target(s', argmax Q_online(s', ·))` or plain `max Q_target(s', ·)`.
    #[serde(with = "json_f64_opt")]
    pub next_value: Option<f64>,
    /// The action the max / argmax chose for `B`.
    pub bootstrap_action: Option<u32>,
    /// The next action a continuous learner's `B` was computed at (TD3: the smoothed target
    /// action; SAC: a sample of the policy at `s'`; DDPG: the target actor's); `None` otherwise.
    #[serde(with = "json_f64_vec_opt")]
    pub bootstrap_next_action: Option<Vec<f64>>,
    /// Which network supplied `B`: `"target"` or `"online"` (no target network).
    pub bootstrap_source: Option<String>,
    /// `γ·(1 − terminated)·B`.
    #[serde(with = "json_f64_opt")]
    pub bootstrap: Option<f64>,
    /// `reward + bootstrap`.
    #[serde(with = "json_f64_opt")]
    pub target_y: Option<f64>,
    /// `target_y − online_q`.
    #[serde(with = "json_f64_opt")]
    pub td_error: Option<f64>,
    #[serde(with = "json_f64")]
    pub epsilon: f64,
    /// `argmax Q_online(s, ·)`.
    pub greedy_action: Option<u32>,
    /// Prioritized replay: the priority `|δ| + ε` the update gave this sampled row (absent
    /// otherwise; not written, so logs without prioritized replay keep their bytes).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "json_f64_opt")]
    pub priority: Option<f64>,
    /// Prioritized replay: the row's importance weight `(N·P(i))^−β / max` in the update's loss.
    #[serde(default, skip_serializing_if = "Option::is_none", with = "json_f64_opt")]
    pub importance_weight: Option<f64>,
    /// Distributional values (C51, HL-Gauss): the standard deviation of the predicted return
    /// distribution at the taken action, whose mean is `online_q` (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "json_f64_opt")]
    pub value_std: Option<f64>,
    /// A pixel policy's evaluation: the FNV-1a hash (`gym::stable_hash`, 16 hex digits) of the
    /// stacked frames it was shown at `s` (absent otherwise). `obs_hash` stays the state's, so
    /// the log still replays from its seed, condition and actions; the frames are a function of
    /// that state, the condition and the renderer (`provenance.renderer`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixels_hash: Option<String>,
    /// The same for `s'`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub next_pixels_hash: Option<String>,
}

impl TransitionRecord {
    /// The action taken, as the environment takes it: the index of a discrete action set, or
    /// the vector of a continuous one (each value the f32 the policy chose: the record keeps
    /// it as an f64 widened from that f32, so the narrowing is exact). `None` when the record
    /// has neither.
    pub fn taken_action(&self) -> Option<gym::Action> {
        match (self.action_id, &self.action) {
            (Some(id), _) => Some(gym::Action::Index(id as usize)),
            (None, Some(v)) => Some(gym::Action::Vector(v.iter().map(|&x| x as f32).collect())),
            (None, None) => None,
        }
    }

    /// The action as a label: its name (discrete), or its vector `(0.25, -1)` (continuous).
    pub fn action_label(&self) -> String {
        match (&self.action_name, &self.action) {
            (Some(name), _) => name.clone(),
            (None, Some(v)) => {
                let parts: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
                format!("({})", parts.join(", "))
            }
            (None, None) => "?".to_string(),
        }
    }

    /// The source kind: the part of `source` before the first `:`, trimmed
    /// (`"replay: low-friction"` → `"replay"`); the whole `source` if it has no `:`.
    pub fn source_kind(&self) -> &str {
        source_kind(&self.source)
    }

    /// The optional fields this record holds (each one a log must declare: [`OptionalFields`]).
    pub fn optional_fields(&self) -> OptionalFields {
        OptionalFields {
            prioritized: self.priority.is_some() || self.importance_weight.is_some(),
            value_spread: self.value_std.is_some(),
            pixels: self.pixels_hash.is_some() || self.next_pixels_hash.is_some(),
        }
    }

    /// The field names every record has, in declaration (and JSON) order; the optional ones
    /// ([`OptionalFields`]) follow them when present.
    pub const FIELD_NAMES: [&'static str; 28] = [
        "run",
        "episode",
        "step",
        "seed",
        "condition",
        "source",
        "obs_hash",
        "next_obs_hash",
        "action_id",
        "action_name",
        "action",
        "reward",
        "terms",
        "terminated",
        "truncated",
        "gamma",
        "online_q",
        "q_all",
        "critic_q",
        "next_value",
        "bootstrap_action",
        "bootstrap_next_action",
        "bootstrap_source",
        "bootstrap",
        "target_y",
        "td_error",
        "epsilon",
        "greedy_action",
    ];
}

/// The optional record fields a log declares in its schema. They are written only when set, so
/// a log that declares none keeps the bytes (schema included) of logs written before they
/// existed; a log's writer refuses a record holding a field its schema does not declare.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OptionalFields {
    /// `priority` and `importance_weight` (training audits of prioritized replay).
    pub prioritized: bool,
    /// `value_std` (evaluations of distributional values).
    pub value_spread: bool,
    /// `pixels_hash` and `next_pixels_hash` (evaluations of pixel policies).
    pub pixels: bool,
}

impl OptionalFields {
    /// No optional field.
    pub const NONE: Self = Self { prioritized: false, value_spread: false, pixels: false };

    /// Whether every field `other` holds is declared here.
    pub fn covers(self, other: Self) -> bool {
        (self.prioritized || !other.prioritized)
            && (self.value_spread || !other.value_spread)
            && (self.pixels || !other.pixels)
    }

    /// The JSON names of the declared fields, in record order.
    pub fn names(self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.prioritized {
            names.extend(["priority", "importance_weight"]);
        }
        if self.value_spread {
            names.push("value_std");
        }
        if self.pixels {
            names.extend(["pixels_hash", "next_pixels_hash"]);
        }
        names
    }
}

/// The part of a `source` string before the first `:`, trimmed.
pub fn source_kind(source: &str) -> &str {
    source.split(':').next().unwrap_or(source).trim()
}

/// The poses one scene frame shows, in the world frame (metres; quaternion `w, x, y, z` as
/// MuJoCo stores it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScenePoses {
    pub episode: u64,
    pub step: u32,
    pub gripper: [f64; 3],
    pub object_pos: [f64; 3],
    pub object_quat_wxyz: [f64; 4],
    /// Goal position on the table plane (x, y).
    pub goal: [f64; 2],
}

/// Stable 16-hex-digit hash of an observation: the project's one observation hash,
/// [`gym::hash_f32s`] (FNV-1a 64 over the little-endian bytes of the `f32`s), as lowercase hex.
/// Same on every platform; `-0.0` and `0.0` (and different NaN payloads) hash differently.
pub fn obs_hash(obs: &[f32]) -> String {
    hash_hex(gym::hash_f32s(obs))
}

/// `pixels_hash` of a stacked image's bytes, as a record holds it (16 hex digits of
/// `gym::stable_hash`).
pub fn pixels_hash(stacked: &[u8]) -> String {
    hash_hex(gym::stable_hash(stacked))
}

/// A 64-bit hash as a record holds it: 16 lowercase hex digits (for hashes computed elsewhere,
/// e.g. by the batched evaluator).
pub fn hash_hex(hash: u64) -> String {
    format!("{hash:016x}")
}

/// The JSON value for an `f64`: a number when finite, else the string `"NaN"`, `"Infinity"` or
/// `"-Infinity"`.
pub fn f64_to_json(x: f64) -> serde_json::Value {
    match serde_json::Number::from_f64(x) {
        Some(n) => serde_json::Value::Number(n),
        None => serde_json::Value::String(non_finite_name(x).to_string()),
    }
}

/// The inverse of [`f64_to_json`]: a number, or one of the three non-finite names.
pub fn f64_from_json(v: &serde_json::Value) -> Option<f64> {
    match v {
        serde_json::Value::Number(n) => n.as_f64(),
        serde_json::Value::String(s) => non_finite_from_name(s),
        _ => None,
    }
}

fn non_finite_name(x: f64) -> &'static str {
    if x.is_nan() {
        "NaN"
    } else if x > 0.0 {
        "Infinity"
    } else {
        "-Infinity"
    }
}

fn non_finite_from_name(s: &str) -> Option<f64> {
    match s {
        "NaN" => Some(f64::NAN),
        "Infinity" => Some(f64::INFINITY),
        "-Infinity" => Some(f64::NEG_INFINITY),
        _ => None,
    }
}

/// A JSON number, or a non-finite name; serde adapter for one `f64`.
struct JsonF64(f64);

impl Serialize for JsonF64 {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_finite() { s.serialize_f64(self.0) } else { s.serialize_str(non_finite_name(self.0)) }
    }
}

impl<'de> Deserialize<'de> for JsonF64 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = JsonF64;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a number or one of \"NaN\", \"Infinity\", \"-Infinity\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<JsonF64, E> {
                Ok(JsonF64(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<JsonF64, E> {
                Ok(JsonF64(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<JsonF64, E> {
                Ok(JsonF64(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<JsonF64, E> {
                non_finite_from_name(v)
                    .map(JsonF64)
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_any(V)
    }
}

mod json_f64 {
    use super::JsonF64;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        JsonF64(*x).serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        JsonF64::deserialize(d).map(|v| v.0)
    }
}

mod json_f64_opt {
    use super::JsonF64;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        x.map(JsonF64).serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<JsonF64>::deserialize(d).map(|v| v.map(|v| v.0))
    }
}

mod json_f64_vec_opt {
    use super::JsonF64;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(x: &Option<Vec<f64>>, s: S) -> Result<S::Ok, S::Error> {
        x.as_ref().map(|v| v.iter().map(|&x| JsonF64(x)).collect::<Vec<_>>()).serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
        Option::<Vec<JsonF64>>::deserialize(d).map(|v| v.map(|v| v.into_iter().map(|x| x.0).collect()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obs_hash_is_16_hex_digits_and_stable() {
        let h = obs_hash(&[0.0, 1.5, -2.25]);
        assert_eq!(h.len(), 16);
        assert!(h.chars().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()));
        assert_eq!(h, obs_hash(&[0.0, 1.5, -2.25]));
        assert_ne!(h, obs_hash(&[0.0, 1.5, -2.0]));
        // Pinned: FNV-1a 64 of the empty input is its offset basis.
        assert_eq!(obs_hash(&[]), "cbf29ce484222325");
    }

    #[test]
    fn source_kind_is_prefix_before_colon() {
        assert_eq!(source_kind("replay: low-friction"), "replay");
        assert_eq!(source_kind("rollout: nominal"), "rollout");
        assert_eq!(source_kind("scripted"), "scripted");
    }

    #[test]
    fn non_finite_values_round_trip_as_strings() {
        let terms = RewardTermsRecord {
            progress: f64::NAN,
            reach: f64::INFINITY,
            success: f64::NEG_INFINITY,
            collision: 0.1,
            force_spike: 3.0,
        };
        let text = serde_json::to_string(&terms).unwrap();
        assert_eq!(
            text,
            r#"{"progress":"NaN","reach":"Infinity","success":"-Infinity","collision":0.1,"force_spike":3.0}"#
        );
        let back: RewardTermsRecord = serde_json::from_str(&text).unwrap();
        assert!(back.progress.is_nan());
        assert_eq!(back.reach, f64::INFINITY);
        assert_eq!(back.success, f64::NEG_INFINITY);
        assert_eq!(back.collision, 0.1);
        // An integer-looking number reads as f64 too.
        let back: RewardTermsRecord =
            serde_json::from_str(r#"{"progress":1,"reach":-2,"success":0,"collision":0,"force_spike":0}"#)
                .unwrap();
        assert_eq!(back.sum(), -1.0);
        assert!(
            serde_json::from_str::<RewardTermsRecord>(
                r#"{"progress":"nan","reach":0,"success":0,"collision":0,"force_spike":0}"#
            )
            .is_err()
        );
    }
}
