//! The drivers' errors: one enum, each variant naming the file, field or value at fault; the
//! cause (a library's own typed error) is its `source`.

use std::path::{Path, PathBuf};

/// A cell on disk that is not what the grid asks for; carried by [`RunsError::StaleCells`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StaleCell {
    /// Its directory (`OUT/cells/VARIANT/seed-N`).
    pub dir: PathBuf,
    /// Why: the keys that differ (`lr: 0.00025 in the cell, 0.001 in the grid`), or that its
    /// variant or seed is not in the grid.
    pub reasons: Vec<String>,
}

/// Everything a driver can fail with.
#[derive(Debug, thiserror::Error)]
pub enum RunsError {
    /// Reading or writing the run-directory format.
    #[error(transparent)]
    RunDir(#[from] rundir::RunDirError),
    /// A file or folder operation outside the format's own files.
    #[error("{action} {}", path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The agent (config, trainer, checkpoint) refused.
    #[error(transparent)]
    Agent(#[from] agent::AgentError),
    /// The task (action set, condition, episode) refused.
    #[error(transparent)]
    Task(#[from] task::TaskError),
    /// A continuous action set where DQN training, a DQN checkpoint or a per-id policy needs a
    /// discrete one.
    #[error(
        "{what}: action set `{name}` is continuous; DQN and id-returning policies need a discrete set (planar-9, planar-5); a DDPG/TD3/SAC config (`algorithm`) acts in it"
    )]
    ContinuousActionSet {
        /// The set named.
        name: String,
        /// What needed a discrete set (`train`, `eval`, …).
        what: &'static str,
    },
    /// A learner paired with an action set of the other kind (DQN on `planar-box`, TD3 on
    /// `planar-9`).
    #[error("{what}: {algorithm} cannot act in the action set `{action_set}` ({})", if *algorithm == "dqn" { "planar-box is continuous; DQN needs a discrete set: planar-9, planar-5" } else { "the actor-critics act in the continuous set planar-box, not a discrete one" })]
    LearnerActionSet {
        /// The learner (`dqn`, `td3`, …).
        algorithm: &'static str,
        /// The set named.
        action_set: String,
        /// What was asked (`train`, `eval`, …).
        what: &'static str,
    },
    /// `--action-set` names a set other than the one the checkpoint was trained in.
    #[error(
        "eval: this {algorithm} checkpoint was trained in the action set `{trained}`, not `{asked}` (its network has that set's shape)"
    )]
    CheckpointActionSet {
        /// The learner.
        algorithm: &'static str,
        /// The set it was trained in.
        trained: String,
        /// The set asked for.
        asked: String,
    },
    /// Videos were asked of an evaluation that writes no audit log (videos are replays of it).
    #[error("eval: videos are replayed from the audit log; --videos needs it (drop --no-audit)")]
    VideosNeedAudit,
    /// An audit log cannot be replayed: a metadata field, the panel, the scene or the episode
    /// it names is missing or differs.
    #[error("replaying {}: {message}", audit.display())]
    ReplayInput {
        /// The audit log.
        audit: PathBuf,
        /// What is missing or differs (names the field or file).
        message: String,
    },
    /// A replayed episode left the logged one: the video would not show the logged episode.
    #[error(
        "replaying episode {episode} of {}: at step {step} the replay's {field} is {replayed}, the log's {logged}; refusing to render an episode other than the one logged",
        audit.display()
    )]
    ReplayMismatch {
        /// The audit log.
        audit: PathBuf,
        /// Episode id.
        episode: u64,
        /// Step of the first disagreement.
        step: u32,
        /// The field compared (`obs_hash`, `next_obs_hash`, `terminated`, …).
        field: &'static str,
        /// The log's value.
        logged: String,
        /// The replay's value.
        replayed: String,
    },
    /// MuJoCo refused (version check).
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// The scene file could not be loaded.
    #[error("loading scene {}", path.display())]
    Scene {
        /// The scene.
        path: PathBuf,
        /// The cause.
        #[source]
        source: sim::SimError,
    },
    /// `--resume` where another renderer draws the frames than drew the run's so far.
    #[error("{}: the run's frames were drawn by {recorded}, here by {now}; resume it where its renderer is", dir.display())]
    RendererChanged {
        /// The run directory.
        dir: PathBuf,
        /// The renderer in run.json.
        recorded: String,
        /// The renderer here.
        now: String,
    },
    /// `--resume` on another scene than the run started on.
    #[error("{}: the run was trained on {recorded}, not on {given}; resume it with its own scene", dir.display())]
    SceneChanged {
        /// The run directory.
        dir: PathBuf,
        /// The scene in run.json.
        recorded: String,
        /// The scene given now.
        given: String,
    },
    /// An agent config file is invalid (the cause names the field).
    #[error("config {}", path.display())]
    Config {
        /// The config file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: agent::AgentError,
    },
    /// The `total_timesteps` override is invalid.
    #[error("--total-timesteps")]
    TotalTimesteps {
        /// The cause.
        #[source]
        source: agent::AgentError,
    },
    /// A new run into a directory that already holds one.
    #[error(
        "{} already holds a run; use --resume {} to continue it, or choose another --out",
        dir.display(),
        dir.display()
    )]
    RunExists {
        /// The directory.
        dir: PathBuf,
    },
    /// The resumable state could not be loaded.
    #[error("loading {}", path.display())]
    LoadState {
        /// `trainer_state.safetensors`.
        path: PathBuf,
        /// The cause.
        #[source]
        source: agent::AgentError,
    },
    /// `trainer_state.json` and the state file disagree on the step.
    #[error("{}: trainer_state.json says step {meta_step}, the state file holds step {state_step}", dir.display())]
    StateMismatch {
        /// The run directory.
        dir: PathBuf,
        /// The step `trainer_state.json` names.
        meta_step: u64,
        /// The step the state file holds.
        state_step: u64,
    },
    /// Training stopped on request; the run is resumable.
    #[error(
        "interrupted at step {step}; `pushbench train --resume {}` continues from the last saved state",
        dir.display()
    )]
    TrainInterrupted {
        /// Steps done.
        step: u64,
        /// The run directory.
        dir: PathBuf,
    },
    /// The training audit log could not be written.
    #[error("writing the training audit log")]
    TrainAudit {
        /// The cause.
        #[source]
        source: audit::AuditError,
    },
    /// An audit log could not be created or written.
    #[error(transparent)]
    Audit(#[from] audit::AuditError),
    /// An audit log could not be finished.
    #[error("finishing {}", path.display())]
    AuditFinish {
        /// The log.
        path: PathBuf,
        /// The cause.
        #[source]
        source: audit::AuditError,
    },
    /// The panel or the evaluator refused.
    #[error(transparent)]
    Eval(#[from] eval::EvalError),
    /// A checkpoint's networks could not be built from its bytes.
    #[error("loading the checkpoint's networks")]
    CheckpointNetworks {
        /// The cause.
        #[source]
        source: agent::AgentError,
    },
    /// A video condition the panel does not have.
    #[error("--video-conditions: panel {panel} has no condition '{name}'")]
    UnknownVideoCondition {
        /// Panel name.
        panel: String,
        /// The condition asked for.
        name: String,
    },
    /// Videos were asked for without a recorder.
    #[error("videos asked for, but this front end records none (no VideoRecorder given)")]
    NoVideoRecorder,
    /// The evaluation stopped before every episode ran (cancelled or failed).
    #[error("evaluation into {} is incomplete", out.display())]
    EvalIncomplete {
        /// The output directory.
        out: PathBuf,
        /// The cause.
        #[source]
        source: eval::EvalError,
    },
    /// The video recorder failed.
    #[error(transparent)]
    Video(Box<dyn std::error::Error + Send + Sync>),
    /// A sweep file that is not valid TOML of the sweep's shape (the cause names the field).
    #[error("parsing sweep {}", path.display())]
    SweepParse {
        /// The sweep file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: toml::de::Error,
    },
    /// A sweep file whose content is refused.
    #[error("sweep {}: {what}", path.display())]
    Sweep {
        /// The sweep file.
        path: PathBuf,
        /// What is wrong (names the field, axis, label or variant).
        what: String,
        /// The cause, where another library refused.
        #[source]
        source: Option<Box<dyn std::error::Error + Send + Sync>>,
    },
    /// No cell index given and none in the environment.
    #[error("--index not given and SLURM_ARRAY_TASK_ID not set")]
    NoCellIndex,
    /// `SLURM_ARRAY_TASK_ID` is not a number.
    #[error("SLURM_ARRAY_TASK_ID is not a number: '{value}'")]
    BadSlurmTaskId {
        /// Its value.
        value: String,
    },
    /// A cell index past the grid.
    #[error("cell index {index} out of range (sweep has {cells})")]
    CellIndexOutOfRange {
        /// The index given.
        index: usize,
        /// Cells in the grid.
        cells: usize,
    },
    /// Another process holds the cell's lock.
    #[error("cell {index} ({variant} seed {seed}) is being run by another process")]
    CellBusy {
        /// Cell index.
        index: usize,
        /// Its variant.
        variant: String,
        /// Its seed.
        seed: u64,
    },
    /// Another sweep holds the output directory's lock.
    #[error("another sweep is running in {} (it holds .sweep.lock); refusing to run a second one", out.display())]
    SweepBusy {
        /// The sweep output directory.
        out: PathBuf,
    },
    /// Cells on disk that are not what the grid now asks for (the sweep file changed since they
    /// ran): nothing was started, resumed or merged.
    #[error(
        "{} cell(s) in {} are not what the grid now asks for; refusing to start, resume or merge anything:\n{}\nrestore the sweep file, or re-run with --rerun-stale to retrain them (the old cells are moved to {}/stale-<UTC time>/ and kept)",
        cells.len(),
        out.display(),
        cells.iter().map(|c| format!("  {}: {}", c.dir.display(), c.reasons.join("; "))).collect::<Vec<_>>().join("\n"),
        out.display()
    )]
    StaleCells {
        /// The sweep output directory.
        out: PathBuf,
        /// The stale cells, with why.
        cells: Vec<StaleCell>,
    },
    /// A stale cell to move aside is held by another process (its `.lock`).
    #[error("cell {} is being run by another process (it holds .lock); refusing to move it aside", dir.display())]
    CellDirBusy {
        /// The cell directory.
        dir: PathBuf,
    },
    /// The output directory holds a complete evaluation of something else: it is not replaced
    /// unless asked (`--force`, Python `overwrite=True`).
    #[error(
        "{} holds a complete evaluation of something else ({}); refusing to replace it: evaluate into another directory, or replace it on purpose (pushbench eval --force; Python: overwrite=True)",
        out.display(),
        differences.join("; ")
    )]
    EvalWouldReplace {
        /// The evaluation directory.
        out: PathBuf,
        /// What differs (`checkpoint_sha256: sha256:… in the directory, sha256:… now`).
        differences: Vec<String>,
    },
    /// The local sweep stopped on request.
    #[error("sweep interrupted; finished cells are kept, re-run the same command to continue")]
    SweepInterrupted,
    /// A cell process could not be started or waited for.
    #[error("starting a sweep cell ({})", exe.display())]
    Spawn {
        /// The executable.
        exe: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// `sbatch` could not be run.
    #[error("running sbatch (is Slurm installed and SLURM_CONF set?)")]
    SbatchMissing {
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// `sbatch` refused the job array.
    #[error("sbatch failed: {stderr}")]
    SbatchFailed {
        /// What it printed.
        stderr: String,
    },
    /// The report could not be built from the run directories.
    #[error(transparent)]
    Report(Box<report::ReportError>),
    /// The report could not be written.
    #[error("writing the report into {}", out.display())]
    ReportWrite {
        /// The folder.
        out: PathBuf,
        /// The cause.
        #[source]
        source: Box<report::ReportError>,
    },
    /// Writing a ROS 2 bag.
    #[error(transparent)]
    Bag(#[from] rosbag2::BagError),
    /// Writing or reading a TensorBoard event file.
    #[error(transparent)]
    TensorBoard(#[from] tfevents::TfEventsError),
    /// A line of a run's JSON log that does not parse.
    #[error("{}: line {line}: {message}", path.display())]
    LogLine {
        /// The log.
        path: PathBuf,
        /// Its line number, from 1.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl From<report::ReportError> for RunsError {
    fn from(e: report::ReportError) -> Self {
        RunsError::Report(Box::new(e))
    }
}

/// `error` and its causes joined by `: ` (the form `anyhow` prints with `{:#}`; what a failed
/// sweep cell records in `cell.json`).
pub fn error_chain(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut next = error.source();
    while let Some(e) = next {
        text.push_str(": ");
        text.push_str(&e.to_string());
        next = e.source();
    }
    text
}

/// `RunsError::Io` for `path`, for `map_err`.
pub(crate) fn io<'a>(action: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> RunsError + 'a {
    move |source| RunsError::Io { action, path: path.to_path_buf(), source }
}
