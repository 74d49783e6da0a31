//! `pushbench export rosbag2`: an evaluation's audit log as a ROS 2 bag, for the robotics
//! stack (`ros2 bag`, Foxglove, RViz through Foxglove, the pure-Python `rosbags`).
//!
//! Every exported episode is replayed from the log ([`crate::replay`]: seed, condition, logged
//! actions, every step's hashes checked), so what the bag shows is the logged episode, and the
//! perceived pose (in the observation, which the log keeps only as a hash) comes from the
//! replay. Transition `t` of an episode is published on every per-step topic with header
//! stamp `t ×` the control period (simulated time from the episode's reset); bag times place
//! the episodes one after another, each its own span, which `metadata.yaml`'s
//! `custom_data["pushbench.episodes"]` lists (episode, seed, condition, steps, first and last
//! bag time in ns). Topics (frame `world`; per step unless said):
//!
//! - `/pushbench/gripper/pose`, `/pushbench/object/pose`, `/pushbench/object/pose_seen`
//!   (`obj_pos_seen` and the seen yaw about z), `/pushbench/goal/pose` — PoseStamped of state
//!   `s_t`, where action `t` was chosen;
//! - `/pushbench/values` — Float32MultiArray of `Q(s_t, ·)` (label `q`) or the critics'
//!   `Q_i(s_t, a_t)` (label `critic_q`); absent for a policy without values;
//! - `/pushbench/action` — `[action_id]` (label `action_id`) or the action vector (`action`);
//! - `/pushbench/reward` — `[reward, progress, reach, success, collision, force_spike]`;
//! - `/pushbench/events` — String, JSON: `episode`, `step`, the step's `events`, `end`;
//! - `/pushbench/condition` — String, JSON, once per episode at its first step: `episode`,
//!   `seed`, the panel's `condition` with its parameters;
//! - `/pushbench/camera/image` (with images) — Image `rgb8` of `s_t` through the episode's
//!   actual camera, rendered by the front end ([`FrameSource`]: no renderer is linked here).
//!
//! An episode the log holds only in part (cut short by a crash) is left out and named in
//! [`ExportSummary::incomplete`]; the front end decides whether that is a failure.

use std::path::{Path, PathBuf};

use rosbag2::{BagWriter, msgs};
use serde_json::json;

use crate::RunsError;
use crate::replay::{AuditLog, Replay, ReplaySource};

/// The frame every pose is given in.
pub const WORLD_FRAME: &str = "world";
/// The frame of the camera images.
pub const CAMERA_FRAME: &str = "camera";
/// Bag time between one exported episode's last message and the next one's first.
pub const EPISODE_GAP_NS: u64 = 1_000_000_000;
/// The labels of `/pushbench/reward`'s values, in order.
pub const REWARD_LABEL: &str = "reward,progress,reach,success,collision,force_spike";

/// Renders a replayed state for the bag's images (the front end's renderer).
pub trait FrameSource {
    /// The state `replay` is at, through its episode's actual camera: (width, height, RGB
    /// bytes, rows top first).
    fn frame(
        &mut self,
        replay: &mut Replay<'_>,
    ) -> Result<(u32, u32, Vec<u8>), Box<dyn std::error::Error + Send + Sync>>;
}

/// What to export.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportOptions {
    /// The audit log, its panel and scene (default: the paths the log records).
    pub source: ReplaySource,
    /// The bag directory to create (refused if it exists).
    pub out: PathBuf,
    /// Episode ids to export (`None`: every episode).
    pub episodes: Option<Vec<u64>>,
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportSummary {
    /// The bag.
    pub bag: rosbag2::BagSummary,
    /// The episodes exported, in order.
    pub episodes: Vec<u64>,
    /// Their transitions.
    pub steps: u64,
    /// Asked-for episodes the log holds only in part (not exported).
    pub incomplete: Vec<u64>,
}

/// Exports the episodes `opts` names as a rosbag2 directory; images when `frames` is given.
/// On an error nothing is left behind (a bag directory begun is removed).
pub fn export_rosbag2(
    opts: &ExportOptions,
    frames: Option<&mut dyn FrameSource>,
) -> Result<ExportSummary, RunsError> {
    if opts.out.exists() {
        return Err(rosbag2::BagError::Exists { dir: opts.out.clone() }.into());
    }
    let result = write_bag(opts, frames);
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&opts.out);
    }
    result
}

fn write_bag(
    opts: &ExportOptions,
    mut frames: Option<&mut dyn FrameSource>,
) -> Result<ExportSummary, RunsError> {
    let log = AuditLog::open(&opts.source)?;
    let all = log.episodes();
    let ids: Vec<u64> = match &opts.episodes {
        None => all.iter().map(|e| e.id).collect(),
        Some(ids) => {
            let known: Vec<u64> = all.iter().map(|e| e.id).collect();
            if let Some(bad) = ids.iter().find(|id| !known.contains(id)) {
                return Err(RunsError::ReplayInput {
                    audit: log.path().to_path_buf(),
                    message: format!(
                        "no episode {bad}: it holds {} episodes, ids {}",
                        known.len(),
                        crate::replay::id_ranges(&known)
                    ),
                });
            }
            // Each once, in the order asked.
            let mut seen = std::collections::HashSet::new();
            ids.iter().copied().filter(|id| seen.insert(*id)).collect()
        }
    };
    // Complete: its records run from step 0 to a last step that ended the episode.
    let mut episodes = Vec::new();
    let mut incomplete = Vec::new();
    for &id in &ids {
        match log.episode(id) {
            Ok(ep) if ep.records.last().is_some_and(|r| r.terminated || r.truncated) => episodes.push(ep),
            _ => incomplete.push(id),
        }
    }
    let period_ns = control_period_ns(log.scene())?;

    let mut bag = BagWriter::create(&opts.out)?;
    let with_values =
        episodes.iter().flat_map(|e| &e.records).any(|r| r.q_all.is_some() || r.critic_q.is_some());
    let t = Topics {
        gripper: bag.add_topic("/pushbench/gripper/pose", msgs::POSE_STAMPED)?,
        object: bag.add_topic("/pushbench/object/pose", msgs::POSE_STAMPED)?,
        seen: bag.add_topic("/pushbench/object/pose_seen", msgs::POSE_STAMPED)?,
        goal: bag.add_topic("/pushbench/goal/pose", msgs::POSE_STAMPED)?,
        values: if with_values {
            Some(bag.add_topic("/pushbench/values", msgs::FLOAT32_MULTI_ARRAY)?)
        } else {
            None
        },
        action: bag.add_topic("/pushbench/action", msgs::FLOAT32_MULTI_ARRAY)?,
        reward: bag.add_topic("/pushbench/reward", msgs::FLOAT32_MULTI_ARRAY)?,
        events: bag.add_topic("/pushbench/events", msgs::STRING)?,
        condition: bag.add_topic("/pushbench/condition", msgs::STRING)?,
        image: if frames.is_some() {
            Some(bag.add_topic("/pushbench/camera/image", msgs::IMAGE)?)
        } else {
            None
        },
    };

    let mut start_ns = 0u64;
    let mut spans = Vec::new();
    let mut steps = 0u64;
    for ep in &episodes {
        let mut replay = Replay::start(ep)?;
        let n = ep.records.len() as u64;
        let cond = serde_json::to_value(&ep.condition).unwrap_or(serde_json::Value::Null);
        let condition = json!({"episode": ep.id, "seed": ep.seed, "condition": cond});
        bag.write(t.condition, start_ns, &msgs::string(&condition.to_string()))?;
        for (i, rec) in ep.records.iter().enumerate() {
            let stamp = i as u64 * period_ns;
            let at = start_ns + stamp;
            let env = replay.env();
            let s = env.sim();
            let pose = |p: [f64; 3], q: [f64; 4]| msgs::pose_stamped(stamp, WORLD_FRAME, p, q);
            let identity = [0.0, 0.0, 0.0, 1.0];
            let [qw, qx, qy, qz] = s.object_quat();
            let seen = perceived(replay.obs());
            let goal = env.goal();
            let (gripper, object) = (pose(s.grip_pos(), identity), pose(s.object_pos(), [qx, qy, qz, qw]));
            let half = seen.1 / 2.0;
            let seen = pose(seen.0, [0.0, 0.0, half.sin(), half.cos()]);
            let goal = pose([goal[0], goal[1], 0.0], identity);
            bag.write(t.gripper, at, &gripper)?;
            bag.write(t.object, at, &object)?;
            bag.write(t.seen, at, &seen)?;
            bag.write(t.goal, at, &goal)?;
            if let Some(topic) = t.values {
                let (label, v) = match (&rec.q_all, &rec.critic_q) {
                    (Some(q), _) => ("q", q.as_slice()),
                    (None, Some(c)) => ("critic_q", c.as_slice()),
                    (None, None) => ("q", &[][..]),
                };
                bag.write(topic, at, &msgs::float32_multi_array(label, &f32s(v)))?;
            }
            let action = match (rec.action_id, &rec.action) {
                (Some(id), _) => msgs::float32_multi_array("action_id", &[id as f32]),
                (None, Some(v)) => msgs::float32_multi_array("action", &f32s(v)),
                (None, None) => msgs::float32_multi_array("action", &[]),
            };
            bag.write(t.action, at, &action)?;
            let terms = rec.terms.unwrap_or_default();
            let reward =
                [rec.reward, terms.progress, terms.reach, terms.success, terms.collision, terms.force_spike];
            bag.write(t.reward, at, &msgs::float32_multi_array(REWARD_LABEL, &f32s(&reward)))?;
            if let (Some(topic), Some(frames)) = (t.image, frames.as_deref_mut()) {
                let (w, h, rgb) = frames.frame(&mut replay).map_err(|e| RunsError::ReplayInput {
                    audit: log.path().to_path_buf(),
                    message: format!("episode {} step {i}: rendering its image: {e}", ep.id),
                })?;
                bag.write(topic, at, &msgs::image_rgb8(stamp, CAMERA_FRAME, w, h, &rgb))?;
            }
            replay.advance()?;
            let (_, info) = replay.last_step().expect("advanced over a logged step");
            let events = json!({
                "episode": ep.id,
                "step": rec.step,
                "events": info.events,
                "end": info.end.map(|e| e.name()),
            });
            bag.write(t.events, at, &msgs::string(&events.to_string()))?;
        }
        let end_ns = start_ns + n.saturating_sub(1) * period_ns;
        spans.push(json!({"episode": ep.id, "seed": ep.seed, "condition": ep.condition.name,
            "steps": n, "start_ns": start_ns, "end_ns": end_ns}));
        steps += n;
        start_ns = end_ns + period_ns + EPISODE_GAP_NS;
    }
    bag.set_custom_data("pushbench.episodes", &serde_json::Value::Array(spans).to_string());
    bag.set_custom_data("pushbench.audit", &log.path().display().to_string());
    bag.set_custom_data("pushbench.control_period_ns", &period_ns.to_string());
    for key in ["spec_version", "mujoco_version", "panel_hash", "checkpoint_sha256", "policy", "scene_sha256"]
    {
        if let Some(v) = log.metadata().get(key) {
            bag.set_custom_data(&format!("pushbench.{key}"), v);
        }
    }
    let bag = bag.finish()?;
    Ok(ExportSummary { bag, episodes: episodes.iter().map(|e| e.id).collect(), steps, incomplete })
}

struct Topics {
    gripper: rosbag2::Topic,
    object: rosbag2::Topic,
    seen: rosbag2::Topic,
    goal: rosbag2::Topic,
    values: Option<rosbag2::Topic>,
    action: rosbag2::Topic,
    reward: rosbag2::Topic,
    events: rosbag2::Topic,
    condition: rosbag2::Topic,
    image: Option<rosbag2::Topic>,
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// The perceived object position and yaw, from an observation (`obj_pos_seen`,
/// `obj_yaw_seen` as sin, cos).
pub fn perceived(obs: &[f32]) -> ([f64; 3], f64) {
    let pos = task::obs::field("obj_pos_seen").expect("a push-v1 field");
    let yaw = task::obs::field("obj_yaw_seen").expect("a push-v1 field");
    let p = task::obs::values(obs, &pos);
    let y = task::obs::values(obs, &yaw);
    ([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])], f64::from(y[0]).atan2(f64::from(y[1])))
}

/// One action's simulated duration on `scene`: its timestep × the physics steps per action.
fn control_period_ns(scene: &Path) -> Result<u64, RunsError> {
    let sim =
        sim::Sim::load(scene).map_err(|source| RunsError::Scene { path: scene.to_path_buf(), source })?;
    Ok((sim.timestep() * sim::PHYSICS_STEPS_PER_ACTION as f64 * 1e9).round() as u64)
}
