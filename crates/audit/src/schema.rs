//! The channel schemas (JSON Schema, draft 2020-12 keywords only) and the scene message
//! encoding.

use serde_json::{Map, Value, json};

use crate::record::{OptionalFields, ScenePoses, f64_from_json, f64_to_json};

/// Topic of the transition channel.
pub const TRANSITIONS_TOPIC: &str = "/transitions";
/// Schema name of the transition channel.
pub const TRANSITIONS_SCHEMA_NAME: &str = "pushbench.Transition";
/// Topic of the scene channel.
pub const SCENE_TOPIC: &str = "/scene";
/// Schema name of the scene channel (Foxglove's well-known transform tree message).
pub const SCENE_SCHEMA_NAME: &str = "foxglove.FrameTransforms";
/// Schema encoding of both channels.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of both channels.
pub const MESSAGE_ENCODING: &str = "json";
/// Name of the metadata record the writer stores the caller's key/values under.
pub const METADATA_NAME: &str = "pushbench";

/// Parent frame of every scene transform.
pub const WORLD_FRAME: &str = "world";
/// Child frames of the scene transforms.
pub const GRIPPER_FRAME: &str = "gripper";
pub const OBJECT_FRAME: &str = "object";
pub const GOAL_FRAME: &str = "goal";

const NON_FINITE_NOTE: &str =
    " Non-finite values are written as the strings \"NaN\", \"Infinity\", \"-Infinity\".";

fn number(description: &str) -> Value {
    json!({"type": "number", "description": format!("{description}{NON_FINITE_NOTE}")})
}

fn nullable_number(description: &str) -> Value {
    json!({
        "type": ["number", "null"],
        "description": format!("{description} null (absent) for policies without values.{NON_FINITE_NOTE}")
    })
}

fn nullable_integer(description: &str) -> Value {
    json!({
        "type": ["integer", "null"],
        "minimum": 0,
        "description": format!("{description} null (absent) for policies without values.")
    })
}

/// The JSON Schema of [`crate::TransitionRecord`] without optional fields (the `/transitions`
/// channel's schema of every log that declares none).
pub fn transition_json_schema() -> Value {
    transition_json_schema_with(OptionalFields::NONE)
}

/// The JSON Schema of [`crate::TransitionRecord`] with `optional`'s fields as optional
/// (not required) properties.
pub fn transition_json_schema_with(optional: OptionalFields) -> Value {
    let terms = json!({
        "type": ["object", "null"],
        "description": "Reward terms; reward is their sum. Null for a sampled replay transition.",
        "properties": {
            "progress": number("Object progress toward the goal."),
            "reach": number("Gripper reaching term."),
            "success": number("Success bonus."),
            "collision": number("Collision penalty."),
            "force_spike": number("Contact force spike penalty."),
        },
        "required": ["progress", "reach", "success", "collision", "force_spike"],
        "additionalProperties": false
    });
    let properties = json!({
        "run": {"type": "string", "description": "Run name."},
        "episode": {"type": "integer", "minimum": 0, "description": "Episode id, unique within the file."},
        "step": {"type": "integer", "minimum": 0, "description": "Action index within the episode, from 0."},
        "seed": {"type": "integer", "minimum": 0, "description": "Episode seed."},
        "condition": {"type": "string", "description": "Panel condition name."},
        "source": {"type": "string", "description": "\"rollout: <condition>\" (evaluation) or \"replay: <condition>\" (sampled replay transition and the condition it was collected under)."},
        "obs_hash": {"type": "string", "pattern": "^[0-9a-f]{16}$", "description": "First 8 bytes of SHA-256 of the little-endian f32 bytes of s, hex."},
        "next_obs_hash": {"type": "string", "pattern": "^[0-9a-f]{16}$", "description": "Same for s'."},
        "action_id": {"type": ["integer", "null"], "minimum": 0, "description": "Action index; null for a continuous action set (see action)."},
        "action_name": {"type": ["string", "null"], "description": "Action name; null for a continuous action set."},
        "action": {
            "type": ["array", "null"],
            "items": {"type": "number"},
            "description": format!("The action vector of a continuous action set (planar-box: 2 values in [-1, 1], before the env clips them to the box); null for a discrete set.{NON_FINITE_NOTE}")
        },
        "reward": number("Reward; the sum of terms."),
        "terms": terms,
        "terminated": {"type": "boolean", "description": "Episode ended in a terminal state (no bootstrap)."},
        "truncated": {"type": "boolean", "description": "Episode cut by the time limit (bootstraps)."},
        "gamma": nullable_number("Discount."),
        "online_q": nullable_number("Q_online(s, a)."),
        "q_all": {
            "type": ["array", "null"],
            "items": {"type": "number"},
            "description": format!("Q_online(s, ·) by action id; null (absent) for policies without values.{NON_FINITE_NOTE}")
        },
        "critic_q": {
            "type": ["array", "null"],
            "items": {"type": "number"},
            "description": format!("Each online critic's Q_i(s, a) of a continuous learner (twin critics: two; online_q is the first); null otherwise.{NON_FINITE_NOTE}")
        },
        "next_value": nullable_number("B(s'): Q_target(s', argmax Q_online(s', ·)) (double Q) or max Q_target(s', ·)."),
        "bootstrap_action": nullable_integer("The action the max / argmax chose for B."),
        "bootstrap_next_action": {
            "type": ["array", "null"],
            "items": {"type": "number"},
            "description": format!("The next action a continuous learner's B was computed at (TD3: the smoothed target action; SAC: a sample of the policy at s'; DDPG: the target actor's); null otherwise.{NON_FINITE_NOTE}")
        },
        "bootstrap_source": {
            "type": ["string", "null"],
            "description": "Which network supplied B: \"target\" or \"online\" for DQN; for a continuous learner what B is, e.g. \"min of 2 target critics at the smoothed target actor's action\" (TD3) or \"min of 2 target critics at a policy sample, minus alpha·log pi\" (SAC); null (absent) for policies without values."
        },
        "bootstrap": nullable_number("gamma·(1 − terminated)·B."),
        "target_y": nullable_number("reward + bootstrap."),
        "td_error": nullable_number("target_y − online_q."),
        "epsilon": number("Exploration rate when the action was chosen."),
        "greedy_action": nullable_integer("argmax Q_online(s, ·)."),
    });
    let mut properties = properties;
    let described = [
        ("priority", "Prioritized replay: the priority |δ| + ε the update gave this sampled row."),
        (
            "importance_weight",
            "Prioritized replay: the row's importance weight (N·P(i))^−β / max in the update's loss.",
        ),
        (
            "value_std",
            "Distributional values: the standard deviation of the predicted return at the taken action (its mean is online_q).",
        ),
        (
            "pixels_hash",
            "A pixel policy's evaluation: FNV-1a hash (16 hex digits) of the stacked frames it was shown at s; obs_hash stays the state's.",
        ),
        ("next_pixels_hash", "The same for s'."),
    ];
    for name in optional.names() {
        let (_, text) =
            described.iter().find(|(n, _)| *n == name).expect("every optional field is described");
        properties[name] = if name.ends_with("_hash") {
            json!({"type": "string", "pattern": "^[0-9a-f]{16}$", "description": text})
        } else {
            number(text)
        };
    }
    let required: Vec<Value> = crate::TransitionRecord::FIELD_NAMES.iter().map(|&f| Value::from(f)).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TRANSITIONS_SCHEMA_NAME,
        "description": "One pushbench transition (s, a, r, s') with the values that produced its TD target.",
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false
    })
}

/// The JSON Schema of the `/scene` messages: `foxglove.FrameTransforms`, plus the top-level
/// `episode` and `step` this crate adds (Foxglove ignores them) so [`crate::read_audit`] can
/// rebuild [`ScenePoses`].
pub fn scene_json_schema() -> Value {
    let xyz = |title: &str| {
        json!({
            "title": title,
            "type": "object",
            "properties": {
                "x": {"type": "number"},
                "y": {"type": "number"},
                "z": {"type": "number"}
            },
            "required": ["x", "y", "z"]
        })
    };
    json!({
        "title": SCENE_SCHEMA_NAME,
        "description": "Transforms of the pushbench scene frames (gripper, object, goal) in the world frame.",
        "type": "object",
        "properties": {
            "transforms": {
                "type": "array",
                "description": "One transform per frame",
                "items": {
                    "title": "foxglove.FrameTransform",
                    "type": "object",
                    "properties": {
                        "timestamp": {
                            "title": "time",
                            "type": "object",
                            "properties": {
                                "sec": {"type": "integer", "minimum": 0},
                                "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
                            },
                            "required": ["sec", "nsec"]
                        },
                        "parent_frame_id": {"type": "string"},
                        "child_frame_id": {"type": "string"},
                        "translation": xyz("foxglove.Vector3"),
                        "rotation": {
                            "title": "foxglove.Quaternion",
                            "type": "object",
                            "properties": {
                                "x": {"type": "number"},
                                "y": {"type": "number"},
                                "z": {"type": "number"},
                                "w": {"type": "number"}
                            },
                            "required": ["x", "y", "z", "w"]
                        }
                    },
                    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
                }
            },
            "episode": {"type": "integer", "minimum": 0, "description": "pushbench episode id"},
            "step": {"type": "integer", "minimum": 0, "description": "pushbench step within the episode"}
        },
        "required": ["transforms"]
    })
}

fn transform(log_time_ns: u64, child: &str, t: [f64; 3], q_xyzw: [f64; 4]) -> Value {
    json!({
        "timestamp": {"sec": log_time_ns / 1_000_000_000, "nsec": log_time_ns % 1_000_000_000},
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": child,
        "translation": {"x": f64_to_json(t[0]), "y": f64_to_json(t[1]), "z": f64_to_json(t[2])},
        "rotation": {
            "x": f64_to_json(q_xyzw[0]),
            "y": f64_to_json(q_xyzw[1]),
            "z": f64_to_json(q_xyzw[2]),
            "w": f64_to_json(q_xyzw[3])
        }
    })
}

/// The `/scene` message for `poses`: transforms `world → gripper` (identity rotation),
/// `world → object` (MuJoCo's `w,x,y,z` reordered to Foxglove's `x,y,z,w`) and `world → goal`
/// (`z = 0`, identity rotation), all stamped `log_time_ns`.
pub fn scene_message(poses: &ScenePoses, log_time_ns: u64) -> Value {
    let [qw, qx, qy, qz] = poses.object_quat_wxyz;
    let identity = [0.0, 0.0, 0.0, 1.0];
    json!({
        "transforms": [
            transform(log_time_ns, GRIPPER_FRAME, poses.gripper, identity),
            transform(log_time_ns, OBJECT_FRAME, poses.object_pos, [qx, qy, qz, qw]),
            transform(log_time_ns, GOAL_FRAME, [poses.goal[0], poses.goal[1], 0.0], identity),
        ],
        "episode": poses.episode,
        "step": poses.step
    })
}

/// The inverse of [`scene_message`]; `Err` names what is missing or malformed.
pub fn scene_from_message(v: &Value) -> Result<ScenePoses, String> {
    let obj = v.as_object().ok_or("scene message is not an object")?;
    let int = |key: &str| -> Result<u64, String> {
        obj.get(key).and_then(Value::as_u64).ok_or_else(|| format!("missing or non-integer `{key}`"))
    };
    let episode = int("episode")?;
    let step = u32::try_from(int("step")?).map_err(|_| "`step` exceeds u32".to_string())?;
    let transforms = obj.get("transforms").and_then(Value::as_array).ok_or("missing `transforms` array")?;
    let find = |child: &str| -> Result<&Map<String, Value>, String> {
        transforms
            .iter()
            .filter_map(Value::as_object)
            .find(|t| t.get("child_frame_id").and_then(Value::as_str) == Some(child))
            .ok_or_else(|| format!("no transform for frame `{child}`"))
    };
    let num = |t: &Map<String, Value>, part: &str, key: &str| -> Result<f64, String> {
        t.get(part)
            .and_then(|p| p.get(key))
            .and_then(f64_from_json)
            .ok_or_else(|| format!("missing or non-numeric `{part}.{key}`"))
    };
    let xyz = |t: &Map<String, Value>| -> Result<[f64; 3], String> {
        Ok([num(t, "translation", "x")?, num(t, "translation", "y")?, num(t, "translation", "z")?])
    };
    let gripper = xyz(find(GRIPPER_FRAME)?)?;
    let object = find(OBJECT_FRAME)?;
    let object_pos = xyz(object)?;
    let object_quat_wxyz = [
        num(object, "rotation", "w")?,
        num(object, "rotation", "x")?,
        num(object, "rotation", "y")?,
        num(object, "rotation", "z")?,
    ];
    let goal = xyz(find(GOAL_FRAME)?)?;
    Ok(ScenePoses { episode, step, gripper, object_pos, object_quat_wxyz, goal: [goal[0], goal[1]] })
}
