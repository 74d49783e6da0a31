//! Replaying a logged evaluation episode: the seed, the condition (from the panel the log
//! names, checked against its hash) and the logged actions, stepped again on the scene the log
//! names (checked against its sha256), with every step's observation hash, reward and ending
//! compared to the log.
//!
//! Why: a video or a picture of an episode is evidence only if it is the episode that produced
//! the number. Episodes are deterministic, so the replay of the logged actions *is* the logged
//! episode, and the hashes prove it step by step; at the first disagreement the replay stops
//! with [`RunsError::ReplayMismatch`] naming the step. The renderer is not linked here: a front
//! end steps a [`Replay`] and draws `Replay::sim_mut()` at each state.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use audit::TransitionRecord;
use eval::Panel;
use gym::Env;
use task::pixels::PixelConfig;
use task::{ActionSet, Condition, PushEnv, StepInfo};

use crate::RunsError;

/// The audit-log metadata key naming the action set an evaluation acted in.
pub const ACTION_SET_KEY: &str = "action_set";

/// Where to find what a log was made with; `None` means the path the log records.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplaySource {
    /// The audit log.
    pub audit: PathBuf,
    /// The panel (default: the log's `panel_path`); its hash must be the log's `panel_hash`.
    pub panel: Option<PathBuf>,
    /// The scene (default: the log's `scene`); its sha256 must be the log's `scene_sha256`.
    pub scene: Option<PathBuf>,
}

/// An evaluation's audit log, with the panel and scene it was made with, ready to replay.
#[derive(Debug)]
pub struct AuditLog {
    path: PathBuf,
    transitions: Vec<TransitionRecord>,
    metadata: BTreeMap<String, String>,
    panel: Panel,
    scene: PathBuf,
    actions: ActionSet,
    pixels: Option<PixelConfig>,
}

impl AuditLog {
    /// Reads the log and resolves its panel, scene and action set.
    pub fn open(src: &ReplaySource) -> Result<Self, RunsError> {
        let path = src.audit.clone();
        let bad = |message: String| RunsError::ReplayInput { audit: path.clone(), message };
        let file = audit::read_audit(&path)?;
        let meta = file.metadata;
        let field =
            |key: &str| meta.get(key).cloned().ok_or_else(|| bad(format!("its metadata has no `{key}`")));
        let panel_path = match &src.panel {
            Some(p) => p.clone(),
            None => PathBuf::from(field("panel_path")?),
        };
        let panel = Panel::load(&panel_path).map_err(|e| {
            bad(format!(
                "cannot load its panel {} ({e}); pass the panel it was made with",
                panel_path.display()
            ))
        })?;
        let logged_hash = field("panel_hash")?;
        if panel.hash != logged_hash {
            return Err(bad(format!(
                "panel {} has hash {}, the log's `panel_hash` is {logged_hash}",
                panel_path.display(),
                panel.hash
            )));
        }
        let scene = match &src.scene {
            Some(p) => p.clone(),
            None => PathBuf::from(field("scene")?),
        };
        let identity = sim::SceneIdentity::of(&scene).map_err(|e| {
            bad(format!(
                "cannot read its scene {} ({e}); give the scene it ran on (--scene)",
                scene.display()
            ))
        })?;
        if let Some(logged) = meta.get("scene_sha256")
            && *logged != identity.sha256
        {
            return Err(bad(format!(
                "scene {} has sha256 {}, the log's `scene_sha256` is {logged}",
                scene.display(),
                identity.sha256
            )));
        }
        let actions = match meta.get(ACTION_SET_KEY) {
            Some(name) => ActionSet::from_name(name).map_err(|e| bad(format!("`{ACTION_SET_KEY}`: {e}")))?,
            None => infer_action_set(&file.transitions).ok_or_else(|| {
                bad(format!("its metadata has no `{ACTION_SET_KEY}` and its actions fit no set"))
            })?,
        };
        let pixels = task::pixels::PixelConfig::from_metadata(&meta).map_err(bad)?;
        Ok(Self { path, transitions: file.transitions, metadata: meta, panel, scene, actions, pixels })
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The panel the log was made with.
    pub fn panel(&self) -> &Panel {
        &self.panel
    }

    /// The scene it was made on.
    pub fn scene(&self) -> &Path {
        &self.scene
    }

    /// The action set its policy acted in.
    pub fn actions(&self) -> ActionSet {
        self.actions
    }

    /// The log's metadata record.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Every episode, in the order of first appearance.
    pub fn episodes(&self) -> Vec<audit::EpisodeSummary> {
        audit::episodes(&self.transitions)
    }

    /// Episode `id`, ready to replay: its records must run from step 0 without a gap, and its
    /// condition must be one of the panel's.
    pub fn episode(&self, id: u64) -> Result<LoggedEpisode, RunsError> {
        let bad = |message: String| RunsError::ReplayInput { audit: self.path.clone(), message };
        let records: Vec<TransitionRecord> =
            audit::episode(&self.transitions, id).into_iter().cloned().collect();
        let first = records.first().ok_or_else(|| {
            let ids: Vec<u64> = self.episodes().iter().map(|e| e.id).collect();
            bad(format!("no episode {id} (it holds {} episodes: {})", ids.len(), id_ranges(&ids)))
        })?;
        for (i, r) in records.iter().enumerate() {
            if r.step as usize != i {
                return Err(bad(format!(
                    "episode {id}: step {i} is missing (the log was cut short or edited)"
                )));
            }
            if r.seed != first.seed || r.condition != first.condition {
                return Err(bad(format!("episode {id}: step {i} names another seed or condition")));
            }
        }
        let condition =
            self.panel.conditions.iter().find(|c| c.name == first.condition).cloned().ok_or_else(|| {
                bad(format!(
                    "episode {id}: condition `{}` is not in panel {}",
                    first.condition, self.panel.name
                ))
            })?;
        Ok(LoggedEpisode {
            audit: self.path.clone(),
            id,
            seed: first.seed,
            condition,
            actions: self.actions,
            scene: self.scene.clone(),
            pixels: self.pixels,
            records,
        })
    }
}

/// The action set a log without `action_set` used: `planar-box` if its actions are vectors,
/// else the first discrete set in which every logged id has its logged name.
fn infer_action_set(records: &[TransitionRecord]) -> Option<ActionSet> {
    if records.iter().any(|r| r.action_id.is_none() && r.action.is_some()) {
        return Some(ActionSet::PlanarBox);
    }
    [ActionSet::Planar9, ActionSet::Planar5].into_iter().find(|set| {
        records.iter().all(|r| match (r.action_id, &r.action_name) {
            (Some(id), Some(name)) => set.get(id as usize).is_ok_and(|a| a.name == name),
            _ => false,
        })
    })
}

/// `1000-1004, 1010`: ids as ranges, for messages.
pub(crate) fn id_ranges(ids: &[u64]) -> String {
    let mut sorted = ids.to_vec();
    sorted.sort_unstable();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j] + 1 {
            j += 1;
        }
        parts.push(if i == j { sorted[i].to_string() } else { format!("{}-{}", sorted[i], sorted[j]) });
        i = j + 1;
    }
    parts.join(", ")
}

/// One logged episode: what to replay and what the replay must match.
#[derive(Debug, Clone)]
pub struct LoggedEpisode {
    /// The log it came from.
    pub audit: PathBuf,
    /// Episode id.
    pub id: u64,
    /// Episode seed.
    pub seed: u64,
    /// Its condition, from the panel.
    pub condition: Condition,
    /// Action set.
    pub actions: ActionSet,
    /// Scene.
    pub scene: PathBuf,
    /// The frames its policy observed (a pixel policy's log; `None`: the state vector).
    pub pixels: Option<PixelConfig>,
    /// Its records, step 0 first.
    pub records: Vec<TransitionRecord>,
}

impl LoggedEpisode {
    /// Number of transitions.
    pub fn steps(&self) -> usize {
        self.records.len()
    }

    /// Replays the whole episode once without looking at it: `Ok` when every step matches.
    pub fn verify(&self) -> Result<(), RunsError> {
        let mut r = Replay::start(self)?;
        while r.advance()? {}
        Ok(())
    }
}

/// A replay in progress: the environment at state `index` of the episode (0: after reset).
#[derive(Debug)]
pub struct Replay<'e> {
    episode: &'e LoggedEpisode,
    env: PushEnv,
    obs: Vec<f32>,
    index: usize,
    info: Option<StepInfo>,
}

impl<'e> Replay<'e> {
    /// Loads the scene and resets to the episode's seed and condition; the observation must
    /// hash to step 0's `obs_hash`.
    pub fn start(episode: &'e LoggedEpisode) -> Result<Self, RunsError> {
        let sim = sim::Sim::load(&episode.scene)
            .map_err(|source| RunsError::Scene { path: episode.scene.clone(), source })?;
        let mut env = PushEnv::with_scene(sim, episode.actions)?;
        let obs = env.reset(episode.seed, &episode.condition)?;
        let r = Self { episode, env, obs, index: 0, info: None };
        if let Some(first) = episode.records.first() {
            r.check(0, "obs_hash", &first.obs_hash, &audit::obs_hash(&r.obs))?;
        }
        Ok(r)
    }

    fn check(&self, step: u32, field: &'static str, logged: &str, replayed: &str) -> Result<(), RunsError> {
        if logged == replayed {
            return Ok(());
        }
        Err(RunsError::ReplayMismatch {
            audit: self.episode.audit.clone(),
            episode: self.episode.id,
            step,
            field,
            logged: logged.to_string(),
            replayed: replayed.to_string(),
        })
    }

    /// Plays the next logged action; `false` (and nothing played) when every logged step has
    /// been. The new observation, reward and ending must be the log's.
    pub fn advance(&mut self) -> Result<bool, RunsError> {
        let Some(rec) = self.episode.records.get(self.index) else { return Ok(false) };
        let step = rec.step;
        let bad = |message: String| RunsError::ReplayInput { audit: self.episode.audit.clone(), message };
        self.check(step, "obs_hash", &rec.obs_hash, &audit::obs_hash(&self.obs))?;
        let what = if self.episode.actions.is_continuous() { "`action` vector" } else { "`action_id`" };
        let action = rec
            .taken_action()
            .ok_or_else(|| bad(format!("episode {} step {step}: no {what}", self.episode.id)))?;
        let s = self.env.step(action.as_ref())?;
        self.check(step, "next_obs_hash", &rec.next_obs_hash, &audit::obs_hash(&s.obs))?;
        self.check(step, "reward", &format!("{:?}", rec.reward), &format!("{:?}", s.reward))?;
        self.check(step, "terminated", &rec.terminated.to_string(), &s.terminated.to_string())?;
        self.check(step, "truncated", &rec.truncated.to_string(), &s.truncated.to_string())?;
        self.obs = s.obs;
        self.info = Some(s.info);
        self.index += 1;
        Ok(true)
    }

    /// The state's index: 0 after reset, `k` after the k-th action.
    pub fn index(&self) -> usize {
        self.index
    }

    /// The episode being replayed.
    pub fn episode(&self) -> &LoggedEpisode {
        self.episode
    }

    /// The observation at this state (the perceived object pose is in it).
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The logged record and the replay's step detail of the action that led to this state
    /// (`None` at reset).
    pub fn last_step(&self) -> Option<(&TransitionRecord, &StepInfo)> {
        let info = self.info.as_ref()?;
        Some((&self.episode.records[self.index - 1], info))
    }

    /// The simulation, to draw.
    pub fn sim_mut(&mut self) -> &mut sim::Sim {
        self.env.sim_mut()
    }

    /// The environment at this state (its actual camera and light: [`PushEnv::view`]).
    pub fn env(&self) -> &PushEnv {
        &self.env
    }

    /// The log's hash of the frames its pixel policy was shown at this state (`None` for a
    /// state policy's log, or a record without it).
    pub fn logged_pixels_hash(&self) -> Option<&str> {
        let records = &self.episode.records;
        match records.get(self.index) {
            Some(rec) => rec.pixels_hash.as_deref(),
            None => records.last()?.next_pixels_hash.as_deref(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_join_consecutive_ids() {
        assert_eq!(id_ranges(&[3, 1, 2, 7, 9, 10]), "1-3, 7, 9-10");
        assert_eq!(id_ranges(&[]), "");
    }
}
