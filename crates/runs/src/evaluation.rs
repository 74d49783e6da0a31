//! Evaluation: one greedy pass of a policy over a panel; writes metrics.json/.md/.csv and the
//! audit log `audit.mcap` (one record per transition, plus the scene channel) from the same
//! pass.
//!
//! Two entry points: [`evaluate`] for a policy named by a [`PolicySpec`] (a checkpoint, or a
//! built-in policy), and [`evaluate_with`] for a policy a caller has already built (factories
//! and the provenance to record), which is what a caller with its own policies uses.
//!
//! Videos need the renderer, which this crate does not link: a front end that records them
//! passes a [`VideoRecorder`].
//!
//! Re-running into a directory: an evaluation never replaces a *different* complete one (another
//! policy, checkpoint sha256, panel hash, scene or action set) unless asked
//! ([`EvalOptions::force`]), so one wrong `--out` cannot erase a finished result. Over a complete
//! evaluation (the same one, or a forced replacement) the new pass is written beside it, in
//! `OUT/.next/`, and moved in only once complete, the old files going to `OUT/previous/`: an
//! interruption leaves the previous result whole, never a mix. A directory without a complete
//! evaluation is evaluated in place, as before.

use crate::AgentConfigExt;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use agent::{Dqn, MlpQNetwork, QNetwork};
use eval::{Panel, ValueModel};
use gym::Policy;
use rundir::RunState;
use task::{ActionSet, RandomPolicy, ScriptedPolicy};

use crate::error::io;
use crate::{Finish, Progress, RunsError, Unit};

/// The policy to evaluate, by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicySpec {
    /// A `.safetensors` checkpoint (with its `.json` sidecar) or a run directory (its latest
    /// checkpoint): greedy on the online network, with Q-values and bootstraps.
    Checkpoint(PathBuf),
    /// The scripted reference policy (no values).
    Scripted,
    /// Uniform random actions from the episode seed (no values).
    Random,
}

/// Where and how to evaluate (the defaults are the command line's).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Evaluation panel.
    pub panel: PathBuf,
    /// Output directory (metrics.json, metrics.md, metrics.csv, audit.mcap, status.json).
    pub out: PathBuf,
    /// Worker threads (results do not depend on it).
    pub threads: usize,
    /// MJCF scene.
    pub scene: PathBuf,
    /// Write the audit log (audit.mcap); the metrics are the same without it.
    pub audit: bool,
    /// Videos of the first K seeds of each video condition into OUT/videos/ (0 = none; needs
    /// a [`VideoRecorder`]).
    pub videos: usize,
    /// Conditions to film (default: all).
    pub video_conditions: Vec<String>,
    /// The action set to evaluate a checkpoint in (default: the one it was trained in). A
    /// learner on a set of the other kind (a DQN checkpoint on `planar-box`, a TD3 one on
    /// `planar-9`) or a DQN on a discrete set of another size is refused, naming both.
    pub action_set: Option<String>,
    /// Replace a complete evaluation of something else in `out` (by default refused, naming
    /// what differs; see the module docs).
    pub force: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            panel: PathBuf::from("panels/default.toml"),
            out: PathBuf::from("eval"),
            threads: 2,
            scene: PathBuf::from(sim::DEFAULT_SCENE),
            audit: true,
            videos: 0,
            video_conditions: Vec::new(),
            action_set: None,
            force: false,
        }
    }
}

impl EvalOptions {
    /// An evaluation on `panel` into `out`, everything else at its default.
    pub fn new(panel: &Path, out: &Path) -> Self {
        Self { panel: panel.to_path_buf(), out: out.to_path_buf(), ..Self::default() }
    }
}

/// A policy already built: what [`evaluate_with`] evaluates.
#[derive(Clone, Copy)]
pub struct EvalRequest<'a> {
    /// Builds one policy per worker thread.
    pub policy: eval::PolicyFactory<'a>,
    /// Builds one value model per worker thread (Q-values of a discrete set, critics of a
    /// box), for a policy with values.
    pub values: eval::Values<'a>,
    /// The action set the policy acts in.
    pub actions: ActionSet,
    /// The `run` field of every audit record (default: the policy's name).
    pub run_name: Option<&'a str>,
    /// Recorded in metrics.json's `provenance` (checkpoint, its hash, …); `commit` and
    /// `panel_path` are added unless given.
    pub provenance: &'a BTreeMap<String, String>,
    /// The frames the policy observes (`None`: the state vector).
    pub pixels: Option<task::pixels::PixelConfig>,
}

impl std::fmt::Debug for EvalRequest<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvalRequest")
            .field("values", &!matches!(self.values, eval::Values::None))
            .field("actions", &self.actions)
            .field("run_name", &self.run_name)
            .field("provenance", &self.provenance)
            .finish_non_exhaustive()
    }
}

/// What a [`VideoRecorder`] is asked to film, after the metrics and the audit log are written:
/// episodes of that log, replayed from it (see [`crate::replay`]), so any policy, discrete or
/// continuous, is filmed the same way and the video is the logged episode.
pub struct VideoJob<'a> {
    /// The panel evaluated.
    pub panel: &'a Panel,
    /// MJCF scene.
    pub scene: &'a Path,
    /// The evaluation's audit log.
    pub audit: &'a Path,
    /// First K seeds of each condition.
    pub per_condition: usize,
    /// Conditions to film (all when empty; every name is one of the panel's).
    pub conditions: &'a [String],
    /// Folder for the videos.
    pub dir: PathBuf,
}

impl std::fmt::Debug for VideoJob<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoJob")
            .field("panel", &self.panel.name)
            .field("per_condition", &self.per_condition)
            .field("conditions", &self.conditions)
            .field("dir", &self.dir)
            .finish_non_exhaustive()
    }
}

/// Records evaluation videos (the renderer lives with the front end).
pub trait VideoRecorder {
    /// Films `job`; an error fails the evaluation (unavailable rendering should be a note
    /// and `Ok`).
    fn record(&self, job: &VideoJob<'_>) -> Result<(), Box<dyn std::error::Error + Send + Sync>>;
}

/// A DQN checkpoint's values, per docs/push-v1.md §"What an evaluation reports": Q from the online net, B from the target net
/// (double-Q: the target's value at the online argmax; plain: the target's max).
#[derive(Debug)]
pub struct DqnValues {
    dqn: Dqn<MlpQNetwork>,
    buf: Vec<f32>,
    /// `n × A` of the last `q_values` call (the network's buffers may be longer).
    last_rows: usize,
}

impl DqnValues {
    /// From checkpoint bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, agent::AgentError> {
        let info = agent::checkpoint::checkpoint_info(bytes)?;
        let config = info.config()?;
        let dqn = agent::checkpoint::load_checkpoint(bytes, &config, info.obs_dim, info.n_actions)?;
        Ok(Self { dqn, buf: Vec::new(), last_rows: 0 })
    }
}

impl ValueModel for DqnValues {
    fn gamma(&self) -> f64 {
        self.dqn.config().gamma
    }

    fn q_values(&mut self, obs: &[f32], n: usize) -> Vec<f64> {
        let a = self.dqn.online().n_actions();
        self.buf.resize(n * a, 0.0);
        self.last_rows = n * a;
        self.dqn.online_mut().forward(obs, n, &mut self.buf);
        self.buf.iter().map(|&v| f64::from(v)).collect()
    }

    /// The learner's own bootstrap (`Dqn::bootstrap_with_actions`): the checkpoint is scored
    /// with exactly the `B` it was trained with.
    fn bootstrap(&mut self, next_obs: &[f32], n: usize) -> Vec<(f64, usize)> {
        self.dqn.bootstrap_with_actions(next_obs, n).into_iter().map(|(b, a)| (f64::from(b), a)).collect()
    }

    fn bootstrap_source(&self) -> &'static str {
        if self.dqn.target().is_some() { "target" } else { "online" }
    }

    fn has_spread(&self) -> bool {
        self.dqn.online().distribution().is_some()
    }

    /// The spread of each predicted return of the last forward pass: its distribution's std.
    fn q_std(&mut self) -> Option<Vec<f64>> {
        let (support, probs) = self.dqn.online().distribution()?;
        let probs = &probs[..self.last_rows * support.len()];
        Some(probs.chunks_exact(support.len()).map(|p| f64::from(support.std(p))).collect())
    }
}

/// The actor of a DDPG/TD3/SAC checkpoint, deterministic (SAC: its mean action).
#[derive(Debug)]
pub struct ContinuousActor {
    name: String,
    policy: agent::continuous::CheckpointActor,
}

impl ContinuousActor {
    /// From checkpoint bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, agent::AgentError> {
        let mut policy = agent::continuous::load_checkpoint_actor(bytes)?;
        let name = policy.learner_mut().config().algorithm.name().to_string();
        Ok(Self { name, policy })
    }
}

impl Policy for ContinuousActor {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&mut self, obs: &[f32]) -> Result<gym::Action, String> {
        self.policy.act(obs).map(gym::Action::Vector).map_err(|e| e.to_string())
    }
}

/// A DDPG/TD3/SAC checkpoint's critics, per the spec's continuous record: each online
/// critic's `Q_i(s, a)`, and `B` exactly as the learner bootstraps (its own bootstrap code,
/// `ActorCritic::audit`), its randomness drawn from the episode seed's
/// [`agent::seeding::STREAM_EVAL_BOOTSTRAP`] stream.
#[derive(Debug)]
pub struct CheckpointCritics {
    policy: agent::continuous::CheckpointActor,
    gamma: f64,
    bootstrap_source: String,
}

impl CheckpointCritics {
    /// From checkpoint bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, agent::AgentError> {
        let mut policy = agent::continuous::load_checkpoint_actor(bytes)?;
        let learner = policy.learner_mut();
        let (gamma, bootstrap_source) =
            (learner.config().gamma, learner.mechanisms().bootstrap_description());
        Ok(Self { policy, gamma, bootstrap_source })
    }
}

impl eval::CriticModel for CheckpointCritics {
    fn gamma(&self) -> f64 {
        self.gamma
    }

    fn values(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rewards: &[f64],
        next_obs: &[f32],
        terminated: &[bool],
        _n: usize,
        episode_seed: u64,
    ) -> Result<Vec<eval::CriticValues>, String> {
        let mut rng = agent::seeding::stream_rng(episode_seed, agent::seeding::STREAM_EVAL_BOOTSTRAP);
        let rewards: Vec<f32> = rewards.iter().map(|&r| r as f32).collect();
        let rows = self
            .policy
            .learner_mut()
            .audit(obs, actions, &rewards, next_obs, terminated, &mut rng)
            .map_err(|e| e.to_string())?;
        Ok(rows
            .into_iter()
            .map(|r| eval::CriticValues {
                critic_q: r.q.iter().map(|&q| f64::from(q)).collect(),
                next_value: f64::from(r.bootstrap),
                next_action: r.next_action,
            })
            .collect())
    }

    fn bootstrap_source(&self) -> String {
        self.bootstrap_source.clone()
    }
}

/// The audit record of one evaluation transition.
fn record(
    run: &str,
    ep: &eval::Episode,
    cond: &task::Condition,
    t: &eval::EvalTransition,
    actions: ActionSet,
    gamma: Option<f64>,
    source: Option<&str>,
) -> audit::TransitionRecord {
    let source = source.map(String::from);
    let v = t.values.as_ref();
    audit::TransitionRecord {
        run: run.to_string(),
        episode: ep.id,
        step: t.step as u32,
        seed: ep.seed,
        condition: cond.name.clone(),
        source: format!("rollout: {}", cond.name),
        // The same hash audit::obs_hash gives for the observation itself.
        obs_hash: audit::hash_hex(t.obs_hash),
        next_obs_hash: audit::hash_hex(t.next_obs_hash),
        action_id: t.action.index().map(|a| a as u32),
        action_name: t.action.index().map(|a| actions.get(a).map(|a| a.name).unwrap_or("?").to_string()),
        action: t.action.vector().map(|v| v.iter().map(|&x| f64::from(x)).collect()),
        reward: t.reward,
        terms: Some(audit::RewardTermsRecord {
            progress: t.terms.progress,
            reach: t.terms.reach,
            success: t.terms.success,
            collision: t.terms.collision,
            force_spike: t.terms.force_spike,
        }),
        terminated: t.terminated,
        truncated: t.truncated,
        gamma: v.and(gamma),
        online_q: v.map(|v| v.online_q),
        q_all: v.and_then(|v| v.q_all.clone()),
        critic_q: v.and_then(|v| v.critic_q.clone()),
        next_value: v.map(|v| v.next_value),
        bootstrap_action: v.and_then(|v| v.bootstrap_action.map(|a| a as u32)),
        bootstrap_next_action: v
            .and_then(|v| v.bootstrap_next_action.as_ref())
            .map(|a| a.iter().map(|&x| f64::from(x)).collect()),
        bootstrap_source: v.and(source),
        bootstrap: v.map(|v| v.bootstrap),
        target_y: v.map(|v| v.target_y),
        td_error: v.map(|v| v.td_error),
        epsilon: 0.0,
        greedy_action: v.and_then(|v| v.greedy_action.map(|a| a as u32)),
        priority: None,
        importance_weight: None,
        value_std: v.and_then(|v| v.value_std),
        pixels_hash: t.pixels_hash.map(|[h, _]| audit::hash_hex(h)),
        next_pixels_hash: t.pixels_hash.map(|[_, h]| audit::hash_hex(h)),
    }
}

fn scene(ep: &eval::Episode, step: u32, p: &eval::Poses) -> audit::ScenePoses {
    audit::ScenePoses {
        episode: ep.id,
        step,
        gripper: p.gripper,
        object_pos: p.object_pos,
        object_quat_wxyz: p.object_quat,
        goal: p.goal,
    }
}

/// Evaluates the policy `policy` names per `opts`; returns the report (also written to
/// `opts.out`). A checkpoint is verified (sha256) before anything runs; its networks give the
/// values.
pub fn evaluate(
    policy: &PolicySpec,
    opts: &EvalOptions,
    videos: Option<&dyn VideoRecorder>,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<eval::EvalReport, RunsError> {
    let panel = load_panel(opts)?;
    let mut provenance = BTreeMap::new();
    let mut pixels = None;
    let (actions, checkpoint) = match policy {
        PolicySpec::Checkpoint(path) => {
            let ck = rundir::load_checkpoint(path)?;
            provenance.insert("checkpoint".into(), ck.path.display().to_string());
            provenance.insert("checkpoint_sha256".into(), ck.meta.sha256.clone());
            provenance.insert("checkpoint_step".into(), ck.meta.step.to_string());
            provenance.insert("checkpoint_commit".into(), ck.meta.commit.clone());
            provenance.insert("train_seed".into(), ck.meta.seed.to_string());
            // Checkpoints from before training conditions were recorded trained on nominal.
            let training = &ck.meta.training_conditions;
            provenance.insert(
                "training_conditions".into(),
                if training.is_empty() { "nominal".into() } else { training.clone() },
            );
            let learner = crate::AgentConfig::from_toml_str(&ck.meta.config_toml)
                .map_err(|source| RunsError::CheckpointNetworks { source })?;
            let trained = learner.action_set(Some(&ck.meta.action_set), "eval")?;
            pixels = crate::train::pixel_config(learner.pixel_settings());
            let actions = match &opts.action_set {
                Some(name) => {
                    let asked = learner.action_set(Some(name), "eval")?;
                    if asked != trained {
                        return Err(RunsError::CheckpointActionSet {
                            algorithm: learner.algorithm(),
                            trained: trained.name().into(),
                            asked: asked.name().into(),
                        });
                    }
                    asked
                }
                None => trained,
            };
            if learner.action_space() == crate::ActionSpaceKind::Box {
                return evaluate_continuous(
                    &panel,
                    &ck.bytes,
                    path,
                    &provenance,
                    opts,
                    videos,
                    progress,
                    cancel,
                );
            }
            (actions, Some(ck.bytes))
        }
        PolicySpec::Scripted | PolicySpec::Random => {
            let actions = match &opts.action_set {
                Some(name) => crate::discrete_action_set(name, "eval")?,
                None => ActionSet::Planar9,
            };
            (actions, None)
        }
    };
    if let Some(bytes) = &checkpoint {
        // Fail here, once, with context, rather than in every worker.
        DqnValues::from_bytes(bytes).map_err(|source| RunsError::CheckpointNetworks { source })?;
        agent::checkpoint::load_greedy_policy(bytes)
            .map_err(|source| RunsError::CheckpointNetworks { source })?;
    }
    let random = *policy == PolicySpec::Random;
    let bytes = checkpoint.clone();
    let policy_factory = move || -> Box<dyn Policy + Send> {
        match &bytes {
            Some(b) => Box::new(agent::checkpoint::load_greedy_policy(b).expect("verified above")),
            None if random => Box::new(RandomPolicy::new(actions)),
            None => Box::new(ScriptedPolicy::new(actions)),
        }
    };
    let value_bytes = checkpoint.clone();
    let value_factory = move || -> Box<dyn ValueModel + Send> {
        Box::new(
            DqnValues::from_bytes(value_bytes.as_ref().expect("only with a checkpoint"))
                .expect("verified above"),
        )
    };
    let run_name = match policy {
        PolicySpec::Checkpoint(p) => {
            Some(p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
        }
        _ => None,
    };
    let request = EvalRequest {
        policy: &policy_factory,
        values: if checkpoint.is_some() { eval::Values::Q(&value_factory) } else { eval::Values::None },
        actions,
        run_name: run_name.as_deref(),
        provenance: &provenance,
        pixels,
    };
    run(&panel, Player::PerEpisode(&request), opts, videos, progress, cancel)
}

/// A DDPG/TD3/SAC checkpoint's deterministic actor over the panel, its critics giving the
/// values (checked here, once, before any worker builds its own).
#[allow(clippy::too_many_arguments)]
fn evaluate_continuous(
    panel: &Panel,
    bytes: &[u8],
    path: &Path,
    provenance: &BTreeMap<String, String>,
    opts: &EvalOptions,
    videos: Option<&dyn VideoRecorder>,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<eval::EvalReport, RunsError> {
    ContinuousActor::from_bytes(bytes).map_err(|source| RunsError::CheckpointNetworks { source })?;
    CheckpointCritics::from_bytes(bytes).map_err(|source| RunsError::CheckpointNetworks { source })?;
    let policy = || -> Box<dyn Policy + Send> {
        Box::new(ContinuousActor::from_bytes(bytes).expect("verified above"))
    };
    let critics = || -> Box<dyn eval::CriticModel + Send> {
        Box::new(CheckpointCritics::from_bytes(bytes).expect("verified above"))
    };
    let run_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let request = EvalRequest {
        policy: &policy,
        values: eval::Values::Critics(&critics),
        actions: ActionSet::PlanarBox,
        run_name: Some(&run_name),
        provenance,
        pixels: None,
    };
    run(panel, Player::PerEpisode(&request), opts, videos, progress, cancel)
}

/// Evaluates an already-built policy per `opts`; returns the report (also written to
/// `opts.out`).
pub fn evaluate_with(
    request: &EvalRequest<'_>,
    opts: &EvalOptions,
    videos: Option<&dyn VideoRecorder>,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<eval::EvalReport, RunsError> {
    let panel = load_panel(opts)?;
    run(&panel, Player::PerEpisode(request), opts, videos, progress, cancel)
}

/// The panel, with the video conditions checked against it.
fn load_panel(opts: &EvalOptions) -> Result<Panel, RunsError> {
    let panel = Panel::load(&opts.panel)?;
    if let Some(bad) = opts.video_conditions.iter().find(|n| !panel.conditions.iter().any(|c| &c.name == *n))
    {
        return Err(RunsError::UnknownVideoCondition { panel: panel.name.clone(), name: bad.clone() });
    }
    Ok(panel)
}

/// Who plays the panel: a policy built per worker (the per-episode evaluator, any action set),
/// or one batch policy called once per round for every live episode.
enum Player<'p, 'a> {
    PerEpisode(&'p EvalRequest<'a>),
    Batched(&'p mut BatchedRequest<'a>),
}

/// A batch policy to evaluate: what [`evaluate_batched`] takes.
pub struct BatchedRequest<'a> {
    /// The policy (a Python callable behind `pushbench.evaluate`, say).
    pub policy: &'a mut dyn eval::BatchPolicy,
    /// Batch size and the γ for the TD targets when the policy returns values.
    pub batch: eval::BatchOptions,
    /// The action set the policy acts in.
    pub actions: ActionSet,
    /// The `run` field of every audit record (default: the policy's name).
    pub run_name: Option<&'a str>,
    /// Recorded in metrics.json's `provenance` (which policy, which package version, …);
    /// `commit` and `panel_path` are added unless given.
    pub provenance: &'a BTreeMap<String, String>,
}

impl std::fmt::Debug for BatchedRequest<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BatchedRequest")
            .field("policy", &self.policy.name())
            .field("batch", &self.batch)
            .field("actions", &self.actions)
            .field("provenance", &self.provenance)
            .finish_non_exhaustive()
    }
}

/// Evaluates a batch policy per `opts` through the batched evaluator: the same files, the
/// same metrics, status and audit log as [`evaluate`]; interrupted (`cancel`), the output
/// directory is marked `interrupted`. Videos are not filmed for a batch policy (its episodes
/// can only be replayed by calling it again): `opts.videos` must be 0.
pub fn evaluate_batched(
    request: &mut BatchedRequest<'_>,
    opts: &EvalOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<eval::EvalReport, RunsError> {
    if opts.videos > 0 {
        return Err(RunsError::NoVideoRecorder);
    }
    let panel = load_panel(opts)?;
    run(&panel, Player::Batched(request), opts, None, progress, cancel)
}

fn run(
    panel: &Panel,
    mut player: Player<'_, '_>,
    opts: &EvalOptions,
    videos: Option<&dyn VideoRecorder>,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<eval::EvalReport, RunsError> {
    let out = &opts.out;
    let (actions, policy_name, run_name, provenance) = match &player {
        Player::PerEpisode(r) => {
            let name = (r.policy)().name().to_string();
            (r.actions, name.clone(), r.run_name.map_or(name, String::from), r.provenance.clone())
        }
        Player::Batched(r) => {
            let name = r.policy.name().to_string();
            (r.actions, name.clone(), r.run_name.map_or(name, String::from), r.provenance.clone())
        }
    };
    if opts.videos > 0 && videos.is_none() {
        return Err(RunsError::NoVideoRecorder);
    }
    if opts.videos > 0 && !opts.audit {
        return Err(RunsError::VideosNeedAudit);
    }
    // Every evaluation records the commit it was built from and the panel file, unless the
    // caller gave them, and which scene ran: part of every result's identity (the report
    // refuses to mix scenes). One place for all three entry points.
    let scene_id = crate::scene_record(&opts.scene)?;
    let mut provenance = provenance;
    provenance.entry("commit".to_string()).or_insert_with(crate::git_commit);
    provenance.entry("panel_path".to_string()).or_insert_with(|| opts.panel.display().to_string());
    provenance.insert("scene".into(), scene_id.path);
    provenance.insert("scene_sha256".into(), scene_id.sha256);
    provenance.insert("task".into(), scene_id.task);
    let identity = eval_identity(&policy_name, &provenance, &panel.hash, actions);
    std::fs::create_dir_all(out).map_err(io("creating", out))?;
    // Over a complete evaluation: refuse another one unless forced, and write the new pass
    // beside it. Otherwise evaluate in place.
    let staging = out.join(STAGING_DIR);
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(io("removing an unfinished pass", &staging))?;
    }
    let dir = match complete_identity(out)? {
        Some(have) => {
            let mut want = identity.clone();
            // Evaluations from before scenes were recorded: nothing to compare.
            if !have.contains_key("scene_sha256") {
                want.remove("scene_sha256");
            }
            let differences = rundir::differences(&have, &want);
            if !differences.is_empty() && !opts.force {
                return Err(RunsError::EvalWouldReplace {
                    out: out.clone(),
                    differences: differences
                        .iter()
                        .map(|d| d.describe("directory", "new evaluation"))
                        .collect(),
                });
            }
            std::fs::create_dir_all(&staging).map_err(io("creating", &staging))?;
            staging.clone()
        }
        None => {
            move_aside(out, out)?;
            out.clone()
        }
    };
    let out = &dir;
    let episodes = panel.episodes() as u64;
    rundir::write_status(out, RunState::Running, 0, episodes)?;
    progress.begin(Unit::Episodes, episodes, 0);
    let eval_opts = eval::EvalOptions { threads: opts.threads, scene: &opts.scene, actions, cancel };
    let mut meta = provenance.clone();
    meta.insert("spec_version".into(), task::SPEC_VERSION.into());
    meta.insert("mujoco_version".into(), sim::MUJOCO_VERSION.into());
    meta.insert("panel".into(), panel.name.clone());
    meta.insert("panel_hash".into(), panel.hash.clone());
    meta.insert("policy".into(), policy_name);
    meta.insert(crate::replay::ACTION_SET_KEY.into(), actions.name().into());
    let audit_path = out.join("audit.mcap");
    let (gamma, source, spread) = match &player {
        Player::PerEpisode(r) => match r.values.summary() {
            Some(v) => (Some(v.gamma), Some(v.bootstrap_source), v.spread),
            None => (None, None, false),
        },
        // Used only for transitions that carry values, i.e. when the policy returned Q.
        Player::Batched(r) => (Some(r.batch.gamma), Some(eval::BATCH_BOOTSTRAP_SOURCE.to_string()), false),
    };
    let pixels = match &player {
        Player::Batched(r) => r.batch.pixels,
        Player::PerEpisode(r) => r.pixels,
    };
    if let Some(config) = pixels {
        meta.extend(config.metadata().map(|(k, v)| (k.to_string(), v)));
    }
    let optional =
        audit::OptionalFields { prioritized: false, value_spread: spread, pixels: pixels.is_some() };
    let mut writer = if opts.audit {
        Some(audit::AuditWriter::create_declaring(&audit_path, &meta, optional)?)
    } else {
        None
    };
    let mut on_episode = |ep: &eval::Episode, cond: &task::Condition| {
        let write = |w: &mut audit::AuditWriter| -> Result<(), audit::AuditError> {
            w.write_scene(&scene(ep, 0, &ep.start), audit::episode_log_time(ep.id, 0))?;
            for t in &ep.transitions {
                let time = audit::episode_log_time(ep.id, t.step as u32 + 1);
                w.write_transition(&record(&run_name, ep, cond, t, actions, gamma, source.as_deref()), time)?;
                w.write_scene(&scene(ep, t.step as u32 + 1, &t.poses), time)?;
            }
            Ok(())
        };
        match writer.as_mut() {
            Some(w) => write(w).map_err(|e| e.to_string()),
            None => Ok(()),
        }
    };
    let mut on_progress = |done: usize, _total: usize| progress.set_position(done as u64);
    let result = match &mut player {
        Player::PerEpisode(r) => eval::evaluate(
            panel,
            eval::Actor { policy: r.policy, values: r.values, pixels: r.pixels },
            &eval_opts,
            &mut on_episode,
            &mut on_progress,
        ),
        Player::Batched(r) => {
            eval::evaluate_batched(panel, r.policy, &eval_opts, &r.batch, &mut on_episode, &mut on_progress)
        }
    };
    progress.finish(Finish::Clear);
    // Finished on success, failure or Ctrl-C alike: the log holds every episode that ran.
    if let Some(w) = writer {
        w.finish().map_err(|source| RunsError::AuditFinish { path: audit_path.clone(), source })?;
    }
    let mut report = match result {
        Ok(r) => r,
        Err(source) => {
            let _ = rundir::write_status(out, RunState::Interrupted, 0, episodes);
            return Err(RunsError::EvalIncomplete { out: out.clone(), source });
        }
    };
    // What the evaluator itself recorded (the renderer of a pixel policy's images) beside the
    // caller's provenance, which wins on a shared key.
    for (key, value) in std::mem::take(&mut report.provenance) {
        provenance.entry(key).or_insert(value);
    }
    report.provenance = provenance;
    eval::output::write_report(out, &report)?;
    if opts.videos > 0
        && let Some(recorder) = videos
    {
        let job = VideoJob {
            panel,
            scene: &opts.scene,
            audit: &audit_path,
            per_condition: opts.videos,
            conditions: &opts.video_conditions,
            dir: out.join("videos"),
        };
        recorder.record(&job).map_err(RunsError::Video)?;
    }
    rundir::write_status(out, RunState::Complete, episodes, episodes)?;
    if dir == staging {
        replace_with_staged(&opts.out, &staging)?;
    }
    Ok(report)
}

/// Where a pass over a complete evaluation is written until it is complete.
const STAGING_DIR: &str = ".next";

/// The files of one pass, besides `status.json`.
const PASS_FILES: [&str; 5] = ["metrics.json", "metrics.md", "metrics.csv", "audit.mcap", "videos"];

/// What an evaluation is, for the refusal to replace another: the policy, its checkpoint's
/// sha256 (when a checkpoint), the panel's hash, the scene's hash and the action set.
fn eval_identity(
    policy: &str,
    provenance: &BTreeMap<String, String>,
    panel_hash: &str,
    actions: ActionSet,
) -> rundir::Identity {
    let mut id = rundir::Identity::new();
    id.insert("policy".into(), policy.into());
    id.insert("panel_hash".into(), panel_hash.into());
    id.insert("action_set".into(), actions.name().into());
    for key in ["checkpoint_sha256", "scene_sha256"] {
        if let Some(v) = provenance.get(key) {
            id.insert(key.into(), v.clone());
        }
    }
    id
}

/// The identity of the complete evaluation in `out` ([`eval_identity`]'s keys, from its
/// metrics.json); `None` when `out` holds none (no status, not complete, no metrics.json).
fn complete_identity(out: &Path) -> Result<Option<rundir::Identity>, RunsError> {
    if !rundir::is_complete(out) {
        return Ok(None);
    }
    let Some(m) = rundir::read_json::<serde_json::Value>(&out.join(rundir::EVAL_METRICS_FILE))? else {
        return Ok(None);
    };
    let text = |v: Option<&serde_json::Value>| v.and_then(|v| v.as_str()).map(String::from);
    let provenance = m.get("provenance");
    let mut id = rundir::Identity::new();
    for (key, value) in [
        ("policy", text(m.get("policy"))),
        ("panel_hash", text(m.get("panel_hash"))),
        ("action_set", text(m.get("action_set"))),
        ("checkpoint_sha256", text(provenance.and_then(|p| p.get("checkpoint_sha256")))),
        ("scene_sha256", text(provenance.and_then(|p| p.get("scene_sha256")))),
    ] {
        if let Some(v) = value {
            id.insert(key.into(), v);
        }
    }
    Ok(Some(id))
}

/// Moves the pass files in `from` to `out/previous/` (replacing what was there): results of an
/// earlier pass are kept, and a file in `out` is always from the pass its status.json describes.
fn move_aside(out: &Path, from: &Path) -> Result<(), RunsError> {
    let previous = out.join("previous");
    for name in PASS_FILES {
        let f = from.join(name);
        if f.is_symlink() || !f.exists() || (name != "videos" && !f.is_file()) {
            continue;
        }
        std::fs::create_dir_all(&previous).map_err(io("creating", &previous))?;
        let to = previous.join(name);
        if to.is_dir() {
            std::fs::remove_dir_all(&to).map_err(io("removing", &to))?;
        }
        std::fs::rename(&f, &to).map_err(io("moving aside", &f))?;
    }
    Ok(())
}

/// Replaces the evaluation in `out` with the complete one in `staging`: `out` is marked
/// running first, so that a crash among the renames leaves it incomplete (re-run to evaluate
/// again), never a mix marked complete; its old files go to `out/previous/`.
fn replace_with_staged(out: &Path, staging: &Path) -> Result<(), RunsError> {
    let total = rundir::read_status(staging)?.and_then(|s| s.total).unwrap_or(0);
    rundir::write_status(out, RunState::Running, 0, total)?;
    move_aside(out, out)?;
    for name in PASS_FILES {
        let f = staging.join(name);
        if f.exists() {
            std::fs::rename(&f, out.join(name)).map_err(io("moving into place", &f))?;
        }
    }
    let from = staging.join(rundir::STATUS_FILE);
    std::fs::rename(&from, out.join(rundir::STATUS_FILE)).map_err(io("moving into place", &from))?;
    std::fs::remove_dir_all(staging).map_err(io("removing", staging))?;
    Ok(())
}
