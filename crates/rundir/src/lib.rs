//! Run directories: the one home of their format, shared by the writers (`runs`: train, eval,
//! sweep) and the reader (`report`).
//!
//! Why a crate of its own: the format is a contract between programs (a Python caller, the
//! `pushbench` binary, the report), so it lives where none of them can drift from it, and it
//! needs neither MuJoCo nor a command line.
//!
//! Self-describing, written so that a crash never leaves a file that passes for complete: every
//! file is written to a temporary file of its own, synced and renamed into place
//! ([`write_atomic`]); `status.json` says
//! `running`, `complete` or `interrupted`; a checkpoint's sidecar carries its sha256 and a
//! checkpoint whose bytes do not match is refused ([`load_checkpoint`]).
//!
//! Reading is lenient where the report always was (fields a reader does not need default), so
//! older or hand-written directories still read; writing always writes every field.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Format tag of `run.json` ([`RunMeta`]).
pub const RUN_FORMAT: &str = "pushbench-run-v1";
/// Format tag of a checkpoint sidecar ([`CheckpointMeta`]).
pub const CHECKPOINT_FORMAT: &str = "pushbench-checkpoint-v1";
/// Format tag of `eval/metrics.json` (written by the `eval` crate, checked by the report).
pub const EVAL_FORMAT: &str = "pushbench-eval-v1";

/// The run's identity: seed, action set, versions, commit.
pub const RUN_FILE: &str = "run.json";
/// The lifecycle marker ([`Status`]).
pub const STATUS_FILE: &str = "status.json";
/// A sweep cell's marker ([`CellStatus`]).
pub const CELL_FILE: &str = "cell.json";
/// A sweep cell's CPU time (`CellCpu`), written by the pool that ran its processes.
pub const CELL_CPU_FILE: &str = "cpu.json";
/// The whole agent config of a run, as TOML.
pub const CONFIG_FILE: &str = "config.toml";
/// Training metrics, one JSON object per line (deterministic).
pub const METRICS_FILE: &str = "metrics.jsonl";
/// Training speed, one JSON object per line (wall-clock: not deterministic).
pub const TIMING_FILE: &str = "timing.jsonl";
/// The folder of checkpoints.
pub const CHECKPOINTS_DIR: &str = "checkpoints";
/// In [`CHECKPOINTS_DIR`]: which checkpoint is the latest ([`LatestCheckpoint`]).
pub const LATEST_FILE: &str = "latest.json";
/// Everything resume needs (networks, Adam moments, replay, RNGs, counters).
pub const TRAINER_STATE_FILE: &str = "trainer_state.safetensors";
/// The step of [`TRAINER_STATE_FILE`] and the log lengths at that step ([`TrainerStateMeta`]).
pub const TRAINER_STATE_META_FILE: &str = "trainer_state.json";
/// The evaluation's output folder inside a run directory.
pub const EVAL_DIR: &str = "eval";
/// The evaluation's metrics inside [`EVAL_DIR`].
pub const EVAL_METRICS_FILE: &str = "metrics.json";
/// In a sweep's output directory: what the grid asked for when the sweep last ran
/// ([`SweepGrid`]).
pub const GRID_FILE: &str = "grid.json";
/// Format tag of [`GRID_FILE`].
pub const GRID_FORMAT: &str = "pushbench-sweep-grid-v1";

/// What can go wrong reading or writing a run directory; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// A file could not be created, written, synced, renamed or read.
    #[error("{action} {}", path.display())]
    Io {
        /// What was being done (`creating`, `reading`, …).
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file does not parse into its type (the cause names the field and line).
    #[error("parsing {}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// A value could not be serialised (never for the types of this crate).
    #[error("serializing {}", path.display())]
    Serialize {
        /// The file it was meant for.
        path: PathBuf,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// A file's `format` field is not the tag this build reads.
    #[error("{}: format '{found}' is not {expected}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// Its tag.
        found: String,
        /// The tag expected.
        expected: &'static str,
    },
    /// A directory given as a checkpoint has no `checkpoints/latest.json`.
    #[error("{} is a directory without {}", dir.display(), latest.display())]
    NoLatest {
        /// The directory.
        dir: PathBuf,
        /// The file looked for.
        latest: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint without its `.json` sidecar.
    #[error("checkpoint {} has no sidecar {}", checkpoint.display(), sidecar.display())]
    NoSidecar {
        /// The checkpoint.
        checkpoint: PathBuf,
        /// The sidecar looked for.
        sidecar: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint whose bytes do not hash to its sidecar's `sha256`.
    #[error(
        "checkpoint {} is corrupt or truncated: its sha256 is {actual}, the sidecar says {expected} ({len} bytes read); refusing to load it",
        path.display()
    )]
    Corrupt {
        /// The checkpoint.
        path: PathBuf,
        /// The hash of the bytes read.
        actual: String,
        /// The sidecar's hash.
        expected: String,
        /// Bytes read.
        len: usize,
    },
}

fn io<'a>(action: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> RunDirError + 'a {
    move |source| RunDirError::Io { action, path: path.to_path_buf(), source }
}

/// Writes `bytes` to `path` atomically and durably: a reader sees the old file or the new one,
/// never half of one, and once this returns the new file survives a power loss.
///
/// The bytes go to a temporary file of a name no other writer uses ([`temp_path`]: the
/// process id and a per-process counter, created with `O_EXCL`) in the same folder; the file
/// is synced, renamed over `path`, and the folder is synced so the rename itself is on disk.
/// So two writers of one file (threads or processes) each publish their own whole content, the
/// last rename winning; and a temporary file left by a crash is never renamed over `path` (a
/// writer that finds its name taken takes the next one). On an error the temporary file is
/// removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
    static ATTEMPTS: AtomicU64 = AtomicU64::new(0);
    write_atomic_counting(path, bytes, &ATTEMPTS)
}

/// [`write_atomic`] numbering its temporary names from `attempts` (tests give their own).
fn write_atomic_counting(path: &Path, bytes: &[u8], attempts: &AtomicU64) -> Result<(), RunDirError> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let (tmp, mut f) = create_temp(path, attempts)?;
    let written = (|| {
        f.write_all(bytes).map_err(io("writing the temporary file for", path))?;
        f.sync_all().map_err(io("syncing the temporary file for", path))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io("renaming into place", path))
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    // The rename is an entry of the folder: it is durable once the folder is synced.
    std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(io("syncing the folder of", path))
}

/// The temporary name of the `n`-th [`write_atomic`] attempt of process `pid` on `path`:
/// `.NAME.PID.N.tmp` beside it (hidden, so a folder listing shows only published files).
pub fn temp_path(path: &Path, pid: u32, n: u64) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{pid}.{n}.tmp"))
}

/// Creates a fresh temporary file for `path`, skipping names already taken (a crashed
/// writer's leftover whose process id this process now has, or another live writer's).
fn create_temp(path: &Path, attempts: &AtomicU64) -> Result<(PathBuf, std::fs::File), RunDirError> {
    let pid = std::process::id();
    loop {
        let tmp = temp_path(path, pid, attempts.fetch_add(1, Ordering::Relaxed));
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io("creating a temporary file for", path)(e)),
        }
    }
}

/// `value` as pretty JSON, written with [`write_atomic`] (the layout every JSON file of a run
/// directory has).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), RunDirError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|source| RunDirError::Serialize { path: path.to_path_buf(), source })?;
    write_atomic(path, text.as_bytes())
}

/// Reads and parses the JSON file `path`; `Ok(None)` when it does not exist.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>, RunDirError> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(io("reading", path))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|source| RunDirError::Parse { path: path.to_path_buf(), source })
}

/// Like [`read_json`], but a missing file is an error too.
fn read_json_required<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, RunDirError> {
    let text = std::fs::read_to_string(path).map_err(io("reading", path))?;
    serde_json::from_str(&text).map_err(|source| RunDirError::Parse { path: path.to_path_buf(), source })
}

/// `sha256:` + hex digest.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    format!("sha256:{}", d.iter().map(|b| format!("{b:02x}")).collect::<String>())
}

/// How [`RunMeta::training_conditions`] of a policy that was never trained begins (the
/// scripted reference records `not trained (scripted)`); the report names no training
/// conditions for such a row.
pub const NOT_TRAINED: &str = "not trained";

/// `run.json`: what produced the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    /// Format tag ([`RUN_FORMAT`]).
    pub format: String,
    /// Task definition version.
    #[serde(default)]
    pub spec_version: String,
    /// MuJoCo version.
    #[serde(default)]
    pub mujoco_version: String,
    /// Git commit of the code that trained it.
    #[serde(default)]
    pub commit: String,
    /// Run seed.
    pub seed: u64,
    /// Action set name.
    #[serde(default)]
    pub action_set: String,
    /// The config file it was created from (a label for the report: its file stem).
    #[serde(default)]
    pub config_source: String,
    /// The scene it trained on: [`SceneRecord`] (absent in runs made before scenes were
    /// recorded).
    #[serde(default)]
    pub scene: Option<SceneRecord>,
    /// What trained it: `pushbench dqn` here, or another program (`stable-baselines3 2.9.2
    /// DQN`) for a run trained elsewhere and evaluated by pushbench. Empty in older runs.
    #[serde(default)]
    pub trainer: String,
    /// The training-condition distribution, in one line (`agent::conditions::describe`):
    /// `nominal`, or each component with its probability and ranges; [`NOT_TRAINED`]… for a
    /// policy that was never trained (the scripted reference). Empty in runs made before
    /// training conditions existed (they trained on nominal only).
    #[serde(default)]
    pub training_conditions: String,
    /// What the learner observed, beside the action set part of a result's identity: absent
    /// for the state vector; `pixels 64×64 RGB, 3 frames stacked, and proprioception` for
    /// images (`task::pixels::PixelConfig::label`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observation: Option<String>,
    /// Who drew an image run's frames: the GL vendor, renderer and version
    /// (`sim::FrameRenderer::gl_identity`); another renderer may round differently.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub renderer: Option<String>,
}

/// Which scene produced a result: its path, the hash of its MJCF and every file it references
/// (`sim::SceneIdentity`), and the task label that hash allows (`push-v1` only for the shipped
/// scene).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct SceneRecord {
    /// The MJCF file, as given.
    pub path: String,
    /// Hex SHA-256 of the scene and the files it references.
    pub sha256: String,
    /// `push-v1`, or `push-v1 on a modified scene (sha256 …)`.
    pub task: String,
}

impl RunMeta {
    /// Reads `dir/run.json` (a missing file is an error; the format tag is not checked, see
    /// [`RunMeta::check_format`]).
    pub fn read(dir: &Path) -> Result<Self, RunDirError> {
        read_json_required(&dir.join(RUN_FILE))
    }

    /// Writes `dir/run.json`.
    pub fn write(&self, dir: &Path) -> Result<(), RunDirError> {
        write_json(&dir.join(RUN_FILE), self)
    }

    /// `Err` unless the format tag is [`RUN_FORMAT`]; `dir` names the file in the error.
    pub fn check_format(&self, dir: &Path) -> Result<(), RunDirError> {
        if self.format == RUN_FORMAT {
            Ok(())
        } else {
            Err(RunDirError::Format {
                path: dir.join(RUN_FILE),
                found: self.format.clone(),
                expected: RUN_FORMAT,
            })
        }
    }
}

/// The states `status.json` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    /// Started and not finished (or killed without a chance to say so).
    Running,
    /// Finished: every step trained, or every episode evaluated.
    Complete,
    /// Stopped on request (Ctrl-C): resumable.
    Interrupted,
}

impl RunState {
    /// The name written into `status.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            RunState::Running => "running",
            RunState::Complete => "complete",
            RunState::Interrupted => "interrupted",
        }
    }
}

/// `status.json`: the run's lifecycle marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// A [`RunState`] name; kept as text so a reader can report a state it does not know.
    pub state: String,
    /// Environment steps done (train) or episodes done (eval); always written.
    #[serde(default)]
    pub progress: Option<u64>,
    /// Target of `progress`; always written.
    #[serde(default)]
    pub total: Option<u64>,
}

impl Status {
    /// True when the state is `complete`.
    pub fn is_complete(&self) -> bool {
        self.state == RunState::Complete.as_str()
    }
}

/// Reads `dir/status.json`; `Ok(None)` when there is none.
pub fn read_status(dir: &Path) -> Result<Option<Status>, RunDirError> {
    read_json(&dir.join(STATUS_FILE))
}

/// Writes `dir/status.json`.
pub fn write_status(dir: &Path, state: RunState, progress: u64, total: u64) -> Result<(), RunDirError> {
    let s = Status { state: state.as_str().into(), progress: Some(progress), total: Some(total) };
    write_json(&dir.join(STATUS_FILE), &s)
}

/// True when `dir/status.json` says `complete` (false when it is missing or unreadable).
pub fn is_complete(dir: &Path) -> bool {
    read_status(dir).ok().flatten().is_some_and(|s| s.is_complete())
}

/// The states `cell.json` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// A process is running the cell (or died doing so).
    Running,
    /// Trained and evaluated.
    Complete,
    /// Failed; `error` says why.
    Failed,
}

impl CellState {
    /// The name written into `cell.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            CellState::Running => "running",
            CellState::Complete => "complete",
            CellState::Failed => "failed",
        }
    }
}

/// `cell.json`: a sweep cell's marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellStatus {
    /// Sweep name.
    #[serde(default)]
    pub sweep: String,
    /// Variant name.
    pub variant: String,
    /// Run seed.
    pub seed: u64,
    /// A [`CellState`] name (text, so a reader can report one it does not know).
    pub state: String,
    /// The error of a failed cell.
    #[serde(default)]
    pub error: Option<String>,
    /// The variant's readable name for tables and plots (the sweep file's `labels`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Other variants of the grid whose effective config (`agent::DqnConfig::effective`) is
    /// this one's: they train the same weights, so they ran once, here.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub same_as: Vec<String>,
    /// What the cell was trained and evaluated as ([`Identity`]: its effective config, action
    /// set, panel hash, scene hash); empty in cells made before it was recorded.
    #[serde(default, skip_serializing_if = "Identity::is_empty")]
    pub identity: Identity,
}

/// What a result is, as flat `key → value` text (a sweep cell: every key of its effective
/// config, dotted, `lr`, `replay.capacity`, …, plus `action_set`, `panel_hash`, `scene_sha256`):
/// two results are the same thing when their identities are equal, and [`differences`] names
/// the keys where they are not.
pub type Identity = std::collections::BTreeMap<String, String>;

/// One key where two [`Identity`]s differ (`None`: the key is absent on that side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// The key.
    pub key: String,
    /// Its value in the existing result.
    pub have: Option<String>,
    /// Its value in what is asked for now.
    pub want: Option<String>,
}

impl Difference {
    /// `KEY: HAVE in the HAVE_NAME, WANT in the WANT_NAME` (`lr: 0.00025 in the cell, 0.001 in
    /// the grid`).
    pub fn describe(&self, have_name: &str, want_name: &str) -> String {
        let v = |x: &Option<String>| x.clone().unwrap_or_else(|| "absent".into());
        format!("{}: {} in the {have_name}, {} in the {want_name}", self.key, v(&self.have), v(&self.want))
    }
}

/// The keys where `have` and `want` differ, in key order.
pub fn differences(have: &Identity, want: &Identity) -> Vec<Difference> {
    let keys: std::collections::BTreeSet<&String> = have.keys().chain(want.keys()).collect();
    keys.into_iter()
        .filter(|k| have.get(*k) != want.get(*k))
        .map(|k| Difference { key: k.clone(), have: have.get(k).cloned(), want: want.get(k).cloned() })
        .collect()
}

/// `grid.json` in a sweep's output directory: what its grid asked for when the sweep last ran,
/// so that a report of the directory can list the cells that are not that (stale cells).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepGrid {
    /// Format tag ([`GRID_FORMAT`]).
    pub format: String,
    /// Sweep name.
    pub sweep: String,
    /// The sweep file, as given.
    pub file: String,
    /// Seeds, each run for every variant.
    pub seeds: Vec<u64>,
    /// Every variant the grid runs, with the identity its cells must have.
    pub variants: Vec<GridVariant>,
}

/// One variant of a [`SweepGrid`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridVariant {
    /// Variant name.
    pub name: String,
    /// The identity each of its cells must have ([`CellStatus::identity`]).
    pub identity: Identity,
}

impl SweepGrid {
    /// Reads `out/grid.json`; `Ok(None)` when there is none.
    pub fn read(out: &Path) -> Result<Option<Self>, RunDirError> {
        read_json(&out.join(GRID_FILE))
    }

    /// Writes `out/grid.json`.
    pub fn write(&self, out: &Path) -> Result<(), RunDirError> {
        write_json(&out.join(GRID_FILE), self)
    }

    /// Why the cell `status` is not what this grid asks for (empty when it is): its variant or
    /// seed is not in the grid, it records no identity, or the keys where it differs.
    pub fn stale_reasons(&self, status: &CellStatus) -> Vec<String> {
        let Some(v) = self.variants.iter().find(|v| v.name == status.variant) else {
            return vec![format!("variant {} is not in the grid of sweep {}", status.variant, self.sweep)];
        };
        if !self.seeds.contains(&status.seed) {
            return vec![format!("seed {} is not among the grid's seeds", status.seed)];
        }
        if status.identity.is_empty() {
            return vec!["its cell.json records no identity (made before cells were checked against the grid): run the sweep again to check it".into()];
        }
        differences(&status.identity, &v.identity).iter().map(|d| d.describe("cell", "grid")).collect()
    }
}

impl CellStatus {
    /// True when the state is `state`.
    pub fn is(&self, state: CellState) -> bool {
        self.state == state.as_str()
    }
}

/// Reads `dir/cell.json`; `Ok(None)` when there is none.
pub fn read_cell(dir: &Path) -> Result<Option<CellStatus>, RunDirError> {
    read_json(&dir.join(CELL_FILE))
}

/// Writes `dir/cell.json`.
pub fn write_cell(dir: &Path, status: &CellStatus) -> Result<(), RunDirError> {
    write_json(&dir.join(CELL_FILE), status)
}

/// `cpu.json`: the CPU time a sweep cell's processes took, summed over every process of it the
/// local pool reaped (an interrupted cell resumed later counts both; a process whose pool was
/// killed with it is not counted). Written by the pool from each reaped process's rusage (user +
/// system, every thread and reaped child); a cell run by Slurm, or by a pool that could not
/// measure it, has none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellCpu {
    /// User + system CPU seconds, summed over `processes`.
    pub cpu_s: f64,
    /// Processes counted.
    pub processes: u32,
}

/// Reads `dir/cpu.json`; `Ok(None)` when there is none.
pub fn read_cell_cpu(dir: &Path) -> Result<Option<CellCpu>, RunDirError> {
    read_json(&dir.join(CELL_CPU_FILE))
}

/// Adds one reaped process's `cpu_s` to `dir/cpu.json` (created at the first).
pub fn add_cell_cpu(dir: &Path, cpu_s: f64) -> Result<CellCpu, RunDirError> {
    let mut c = read_cell_cpu(dir)?.unwrap_or(CellCpu { cpu_s: 0.0, processes: 0 });
    c.cpu_s += cpu_s;
    c.processes += 1;
    write_json(&dir.join(CELL_CPU_FILE), &c)?;
    Ok(c)
}

/// The sidecar written next to every checkpoint: what produced it, and its hash.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CheckpointMeta {
    /// Format tag ([`CHECKPOINT_FORMAT`]).
    pub format: String,
    /// Task definition version.
    pub spec_version: String,
    /// MuJoCo version.
    pub mujoco_version: String,
    /// Git commit of the code that trained it.
    pub commit: String,
    /// Run seed.
    pub seed: u64,
    /// Environment steps at the checkpoint.
    pub step: u64,
    /// Action set name.
    pub action_set: String,
    /// SHA-256 of the safetensors file ([`sha256_hex`]).
    pub sha256: String,
    /// The whole agent config, as TOML.
    pub config_toml: String,
    /// The scene it was trained on (absent in older sidecars).
    #[serde(default)]
    pub scene: Option<SceneRecord>,
    /// The training-condition distribution of the run it came from (as [`RunMeta`]'s).
    #[serde(default)]
    pub training_conditions: String,
}

/// `checkpoints/latest.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LatestCheckpoint {
    /// File name inside `checkpoints/`.
    pub file: String,
    /// Its step.
    pub step: u64,
}

/// `trainer_state.json`: the step of the resumable state and the byte length of the logs at
/// that step (resume truncates them there and writes the rest again).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainerStateMeta {
    /// Environment steps in the saved state.
    pub env_steps: u64,
    /// Length of `metrics.jsonl` in bytes.
    pub metrics_len: u64,
    /// Length of `timing.jsonl` in bytes.
    pub timing_len: u64,
}

/// The checkpoint file name of `step`.
pub fn checkpoint_file_name(step: u64) -> String {
    format!("step-{step:09}.safetensors")
}

/// Writes a checkpoint of run `dir`: `checkpoints/step-N.safetensors`, its `.json` sidecar,
/// then `checkpoints/latest.json` (in that order, so `latest` never names a missing file).
/// `meta.sha256` must be [`sha256_hex`] of `bytes`. Returns the checkpoint's path.
pub fn write_checkpoint(dir: &Path, bytes: &[u8], meta: &CheckpointMeta) -> Result<PathBuf, RunDirError> {
    let name = checkpoint_file_name(meta.step);
    let ckpt = dir.join(CHECKPOINTS_DIR).join(&name);
    write_atomic(&ckpt, bytes)?;
    write_json(&ckpt.with_extension("json"), meta)?;
    write_json(
        &dir.join(CHECKPOINTS_DIR).join(LATEST_FILE),
        &LatestCheckpoint { file: name, step: meta.step },
    )?;
    Ok(ckpt)
}

/// A checkpoint file and its sidecar, loaded and verified.
#[derive(Debug)]
pub struct VerifiedCheckpoint {
    /// The safetensors bytes.
    pub bytes: Vec<u8>,
    /// The sidecar.
    pub meta: CheckpointMeta,
    /// Where it was read from.
    pub path: PathBuf,
}

/// Resolves a checkpoint argument: a `.safetensors` file, or a run directory (its latest
/// checkpoint).
pub fn resolve_checkpoint(arg: &Path) -> Result<PathBuf, RunDirError> {
    if arg.is_dir() {
        let checkpoints = arg.join(CHECKPOINTS_DIR);
        let latest = checkpoints.join(LATEST_FILE);
        let text = std::fs::read_to_string(&latest).map_err(|source| RunDirError::NoLatest {
            dir: arg.to_path_buf(),
            latest: latest.clone(),
            source,
        })?;
        let l: LatestCheckpoint =
            serde_json::from_str(&text).map_err(|source| RunDirError::Parse { path: latest, source })?;
        Ok(checkpoints.join(l.file))
    } else {
        Ok(arg.to_path_buf())
    }
}

/// Reads a checkpoint and its `.json` sidecar and refuses it unless the bytes hash to the
/// sidecar's `sha256` (a truncated or bit-flipped file is never loaded).
pub fn load_checkpoint(arg: &Path) -> Result<VerifiedCheckpoint, RunDirError> {
    let path = resolve_checkpoint(arg)?;
    let bytes = std::fs::read(&path).map_err(io("reading checkpoint", &path))?;
    let side = path.with_extension("json");
    let text = std::fs::read_to_string(&side).map_err(|source| RunDirError::NoSidecar {
        checkpoint: path.clone(),
        sidecar: side.clone(),
        source,
    })?;
    let meta: CheckpointMeta =
        serde_json::from_str(&text).map_err(|source| RunDirError::Parse { path: side.clone(), source })?;
    if meta.format != CHECKPOINT_FORMAT {
        return Err(RunDirError::Format { path: side, found: meta.format, expected: CHECKPOINT_FORMAT });
    }
    let actual = sha256_hex(&bytes);
    if actual != meta.sha256 {
        return Err(RunDirError::Corrupt { path, actual, expected: meta.sha256, len: bytes.len() });
    }
    Ok(VerifiedCheckpoint { bytes, meta, path })
}

/// Reads `dir/trainer_state.json`.
pub fn read_trainer_state_meta(dir: &Path) -> Result<TrainerStateMeta, RunDirError> {
    read_json_required(&dir.join(TRAINER_STATE_META_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rundir-unit-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join(CHECKPOINTS_DIR)).unwrap();
        d
    }

    fn meta(step: u64, bytes: &[u8]) -> CheckpointMeta {
        CheckpointMeta {
            format: CHECKPOINT_FORMAT.into(),
            spec_version: "push-v1".into(),
            mujoco_version: "3.17.0".into(),
            commit: "c0ffee".into(),
            seed: 3,
            step,
            action_set: "planar-9".into(),
            sha256: sha256_hex(bytes),
            config_toml: "gamma = 0.95\n".into(),
            scene: None,
            training_conditions: "nominal".into(),
        }
    }

    #[test]
    fn sha256_matches_the_fips_vector() {
        // FIPS 180-2, appendix B.1: SHA-256("abc").
        assert_eq!(
            sha256_hex(b"abc"),
            "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn checkpoints_round_trip_and_a_flipped_byte_is_refused() {
        let d = tmp("ckpt");
        let bytes = b"not really safetensors".to_vec();
        let path = write_checkpoint(&d, &bytes, &meta(250, &bytes)).unwrap();
        assert_eq!(path, d.join("checkpoints/step-000000250.safetensors"));
        let from_dir = load_checkpoint(&d).unwrap();
        assert_eq!((from_dir.path, from_dir.bytes, from_dir.meta.step), (path.clone(), bytes.clone(), 250));
        let mut bad = bytes.clone();
        bad[0] ^= 1;
        std::fs::write(&path, &bad).unwrap();
        let e = load_checkpoint(&path).unwrap_err().to_string();
        assert!(e.contains("corrupt or truncated") && e.contains("step-000000250"), "{e}");
        std::fs::remove_file(path.with_extension("json")).unwrap();
        assert!(matches!(load_checkpoint(&path), Err(RunDirError::NoSidecar { .. })));
    }

    #[test]
    fn status_and_cell_files_round_trip_and_missing_fields_default() {
        let d = tmp("status");
        assert!(!is_complete(&d) && read_status(&d).unwrap().is_none());
        write_status(&d, RunState::Running, 5, 10).unwrap();
        assert_eq!(
            std::fs::read_to_string(d.join(STATUS_FILE)).unwrap(),
            "{\n  \"state\": \"running\",\n  \"progress\": 5,\n  \"total\": 10\n}"
        );
        assert!(!is_complete(&d));
        write_status(&d, RunState::Complete, 10, 10).unwrap();
        assert!(is_complete(&d));
        std::fs::write(d.join(STATUS_FILE), "{\"state\":\"interrupted\"}").unwrap();
        assert_eq!(read_status(&d).unwrap().unwrap().progress, None);
        std::fs::write(d.join(STATUS_FILE), "{\"stat\":\"complete\"}").unwrap();
        let e = read_status(&d).unwrap_err();
        let chain = format!("{e}: {}", std::error::Error::source(&e).unwrap());
        assert!(chain.contains("status.json") && chain.contains("state"), "{chain}");
        let c = CellStatus {
            sweep: "s".into(),
            variant: "v".into(),
            seed: 1,
            state: CellState::Failed.as_str().into(),
            error: Some("boom".into()),
            label: Some("DQN".into()),
            same_as: vec!["v2".into()],
            identity: [("lr".to_string(), "0.001".to_string())].into(),
        };
        write_cell(&d, &c).unwrap();
        let back = read_cell(&d).unwrap().unwrap();
        assert!(back.is(CellState::Failed) && back == c);
    }

    #[test]
    fn a_cell_is_stale_where_its_identity_or_place_is_not_the_grid_s() {
        let id = |pairs: &[(&str, &str)]| -> Identity {
            pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
        };
        let grid = SweepGrid {
            format: GRID_FORMAT.into(),
            sweep: "s".into(),
            file: "s.toml".into(),
            seeds: vec![0, 1],
            variants: vec![GridVariant {
                name: "v".into(),
                identity: id(&[("lr", "0.001"), ("gamma", "0.99")]),
            }],
        };
        let cell = |variant: &str, seed, identity| CellStatus {
            sweep: "s".into(),
            variant: variant.into(),
            seed,
            state: CellState::Complete.as_str().into(),
            error: None,
            label: None,
            same_as: vec![],
            identity,
        };
        assert!(grid.stale_reasons(&cell("v", 1, id(&[("gamma", "0.99"), ("lr", "0.001")]))).is_empty());
        assert_eq!(
            grid.stale_reasons(&cell("v", 0, id(&[("lr", "0.00025"), ("n_step", "3")]))),
            [
                "gamma: absent in the cell, 0.99 in the grid",
                "lr: 0.00025 in the cell, 0.001 in the grid",
                "n_step: 3 in the cell, absent in the grid"
            ]
        );
        assert!(
            grid.stale_reasons(&cell("w", 0, Identity::new()))[0].contains("variant w is not in the grid")
        );
        assert!(grid.stale_reasons(&cell("v", 7, Identity::new()))[0].contains("seed 7"));
        assert!(grid.stale_reasons(&cell("v", 0, Identity::new()))[0].contains("records no identity"));
    }

    #[test]
    fn run_meta_format_is_checked_and_names_the_file() {
        let d = tmp("run");
        let m = RunMeta {
            format: "pushbench-run-v0".into(),
            spec_version: "push-v1".into(),
            mujoco_version: "3.17.0".into(),
            commit: "x".into(),
            seed: 0,
            action_set: "planar-9".into(),
            config_source: "configs/dqn.toml".into(),
            scene: Some(SceneRecord {
                path: "models/push/scene.xml".into(),
                sha256: "ab".into(),
                task: "push-v1".into(),
            }),
            trainer: "pushbench dqn".into(),
            training_conditions: "nominal".into(),
            observation: None,
            renderer: None,
        };
        m.write(&d).unwrap();
        let back = RunMeta::read(&d).unwrap();
        assert_eq!(back, m);
        let e = back.check_format(&d).unwrap_err().to_string();
        assert!(e.contains("run.json") && e.contains("pushbench-run-v0"), "{e}");
        assert_eq!(leftovers(&d), Vec::<String>::new(), "the temporary file is renamed away");
    }

    /// Names in `dir` that are not published files (temporary files).
    fn leftovers(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect();
        v.sort();
        v
    }

    /// Writer `w`'s content: `len(w)` bytes all equal to `b'a' + w`, so a file holding parts of
    /// two writes, or a short one, has mixed bytes or the wrong length.
    fn content(w: u8) -> Vec<u8> {
        vec![b'a' + w; 200_000 + 37_111 * usize::from(w)]
    }

    /// Panics unless `bytes` is exactly one writer's whole content.
    fn assert_whole(bytes: &[u8], writers: u8) {
        let w = bytes.first().map(|b| b.wrapping_sub(b'a')).expect("never an empty file");
        assert!(w < writers, "unknown first byte {}", bytes[0]);
        assert!(bytes == content(w).as_slice(), "{} bytes, not writer {w}'s whole content", bytes.len());
    }

    /// Sets its flag when dropped: the reader thread stops even when a writer's assert panics.
    struct StopOnDrop<'a>(&'a std::sync::atomic::AtomicBool);

    impl Drop for StopOnDrop<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::SeqCst);
        }
    }

    /// Reads `path` over and over until `done`, checking each read; returns the reads made.
    fn read_while(path: &Path, writers: u8, done: &std::sync::atomic::AtomicBool) -> u64 {
        let mut reads = 0;
        while !done.load(Ordering::SeqCst) {
            if let Ok(bytes) = std::fs::read(path) {
                assert_whole(&bytes, writers);
                reads += 1;
            }
        }
        reads
    }

    #[test]
    fn threads_writing_one_file_never_interleave() {
        let d = tmp("threads");
        let path = d.join("status.json");
        let writers = 4u8;
        let done = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            let reader = s.spawn(|| read_while(&path, writers, &done));
            let stop = StopOnDrop(&done);
            let handles: Vec<_> = (0..writers)
                .map(|w| {
                    let path = &path;
                    s.spawn(move || {
                        for _ in 0..40 {
                            write_atomic(path, &content(w)).unwrap();
                        }
                    })
                })
                .collect();
            for h in handles {
                h.join().unwrap();
            }
            drop(stop);
            assert!(reader.join().unwrap() > 0, "the reader saw the file while it was being written");
        });
        assert_whole(&std::fs::read(&path).unwrap(), writers);
        assert_eq!(leftovers(&d), Vec::<String>::new(), "every temporary file was renamed away");
    }

    /// Set in the child processes of [`processes_writing_one_file_never_interleave`]: the
    /// writer's number and the file.
    const CHILD_WRITER: &str = "RUNDIR_TEST_CHILD_WRITER";
    const CHILD_FILE: &str = "RUNDIR_TEST_CHILD_FILE";

    #[test]
    fn processes_writing_one_file_never_interleave() {
        if let (Ok(w), Ok(file)) = (std::env::var(CHILD_WRITER), std::env::var(CHILD_FILE)) {
            // A child: this test binary run again, writing as writer `w`.
            let w: u8 = w.parse().unwrap();
            for _ in 0..40 {
                write_atomic(Path::new(&file), &content(w)).unwrap();
            }
            return;
        }
        let d = tmp("processes");
        let path = d.join("metrics.json");
        let writers = 3u8;
        let exe = std::env::current_exe().unwrap();
        let children: Vec<_> = (0..writers)
            .map(|w| {
                std::process::Command::new(&exe)
                    .args([
                        "--exact",
                        "tests::processes_writing_one_file_never_interleave",
                        "--test-threads=1",
                    ])
                    .env(CHILD_WRITER, w.to_string())
                    .env(CHILD_FILE, &path)
                    .stdout(std::process::Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let done = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            let reader = s.spawn(|| read_while(&path, writers, &done));
            let stop = StopOnDrop(&done);
            let ok = children.into_iter().map(|mut c| c.wait().unwrap().success()).collect::<Vec<_>>();
            drop(stop);
            reader.join().unwrap();
            assert!(ok.iter().all(|&ok| ok), "a writer process failed: {ok:?}");
        });
        assert_whole(&std::fs::read(&path).unwrap(), writers);
        assert_eq!(leftovers(&d), Vec::<String>::new(), "every temporary file was renamed away");
    }

    #[test]
    fn a_crashed_writers_temporary_file_never_replaces_the_published_one() {
        let d = tmp("crash");
        let path = d.join("status.json");
        write_atomic(&path, b"published").unwrap();
        // Writers that died between writing and renaming, under this process's id (a crashed
        // process whose id was reused): their half-written temporary files stay behind.
        let pid = std::process::id();
        for n in 0..3 {
            std::fs::write(temp_path(&path, pid, n), b"half of a new").unwrap();
        }
        assert_eq!(std::fs::read(&path).unwrap(), b"published", "a crash before the rename changes nothing");
        // A new writer counting from 0 meets their names, skips them, and publishes whole.
        let attempts = AtomicU64::new(0);
        write_atomic_counting(&path, b"the new content", &attempts).unwrap();
        assert_eq!(attempts.load(Ordering::SeqCst), 4, "names 0, 1 and 2 were taken; it used 3");
        assert_eq!(std::fs::read(&path).unwrap(), b"the new content");
        for n in 0..3 {
            let left = std::fs::read(temp_path(&path, pid, n)).unwrap();
            assert_eq!(left, b"half of a new", "a leftover is neither published nor overwritten");
        }
        assert_eq!(leftovers(&d).len(), 3);
        // A failed write (the folder is gone) leaves the published file as it was.
        let gone = d.join("gone").join("status.json");
        let e = write_atomic(&gone, b"x").unwrap_err().to_string();
        assert!(e.contains("creating a temporary file for") && e.contains("gone/status.json"), "{e}");
    }
}
