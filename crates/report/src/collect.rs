//! Reading run directories into [`RunRecord`]s.
//!
//! A directory with `run.json` or `cell.json` is a run; any other directory is searched for
//! runs in its subdirectories, up to three levels down (a sweep output folder, a folder of
//! sweeps, …). Problems with one run never stop the others: they become its [`RunStatus`].
//!
//! A sweep cell (`OUT/cells/VARIANT/seed-N`) of a sweep directory that holds `grid.json` is
//! checked against it: a cell whose identity (effective config, action set, panel, scene) is not
//! what the grid last asked for, or whose variant or seed the grid no longer has, is listed as
//! stale (incomplete, naming the keys that differ), never tabulated under the grid's name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ReportError;

/// How deep below a given directory to look for runs.
const MAX_DEPTH: usize = 3;

/// What became of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "state", content = "reason", rename_all = "lowercase")]
pub enum RunStatus {
    /// Trained, evaluated on a whole panel: enters the statistics.
    Complete,
    /// The sweep cell failed, or one of its files does not parse (the reason names it).
    Failed(String),
    /// Not finished: a missing file (named), still running / interrupted, not evaluated, or
    /// an incomplete evaluation.
    Incomplete(String),
}

impl RunStatus {
    /// `complete`, `failed` or `incomplete`.
    pub fn label(&self) -> &'static str {
        match self {
            RunStatus::Complete => "complete",
            RunStatus::Failed(_) => "failed",
            RunStatus::Incomplete(_) => "incomplete",
        }
    }

    /// The reason, for a run that is not complete.
    pub fn reason(&self) -> Option<&str> {
        match self {
            RunStatus::Complete => None,
            RunStatus::Failed(r) | RunStatus::Incomplete(r) => Some(r),
        }
    }
}

/// `run.json` (the format's home is `rundir`).
pub type RunInfo = rundir::RunMeta;

/// `cell.json`, in sweep cells (the format's home is `rundir`).
pub type CellInfo = rundir::CellStatus;

/// One condition of `eval/metrics.json` (the fields the report uses; others are ignored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionEval {
    /// Condition name.
    pub condition: String,
    /// Episodes.
    #[serde(default)]
    pub episodes: u64,
    /// Success rate over the episodes.
    pub success_rate: f64,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Collision onsets per episode.
    pub collisions_per_episode: f64,
    /// Force-spike onsets per episode.
    pub force_spikes_per_episode: f64,
    /// Mean episode length, actions (absent from hand-written files that predate it).
    #[serde(default)]
    pub mean_length: Option<f64>,
    /// Quantiles of |δ| (`p05` … `p99`); `None` for a policy without Q-values.
    #[serde(default)]
    pub abs_td_error_quantiles: Option<BTreeMap<String, f64>>,
    /// Mean of Q(s, a) − G; `None` without Q-values.
    #[serde(default)]
    pub value_bias: Option<f64>,
    /// Mean of max_a Q(s, a); `None` without Q-values.
    #[serde(default)]
    pub mean_max_q: Option<f64>,
    /// Distributional values: mean predicted standard deviation of the return at the taken
    /// action; `None` otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_std: Option<f64>,
}

/// `eval/metrics.json` (the fields the report uses).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalMetrics {
    /// Format tag (`pushbench-eval-v1`).
    pub format: String,
    /// True only when every episode of the panel ran.
    pub complete: bool,
    /// Panel name.
    pub panel: String,
    /// Panel hash.
    pub panel_hash: String,
    /// Episode seeds.
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Policy name.
    #[serde(default)]
    pub policy: String,
    /// Task version.
    #[serde(default)]
    pub spec_version: String,
    /// MuJoCo version.
    #[serde(default)]
    pub mujoco_version: String,
    /// Action set the policy acted in.
    #[serde(default)]
    pub action_set: String,
    /// Checkpoint, its hash, commit, …
    #[serde(default)]
    pub provenance: BTreeMap<String, serde_json::Value>,
    /// Per-condition metrics, in panel order.
    pub conditions: Vec<ConditionEval>,
}

/// One periodic greedy evaluation from `metrics.jsonl`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Environment steps.
    pub step: u64,
    /// Success rate on the nominal seeds.
    pub success: f64,
}

/// One run directory (or sweep cell), whatever state it is in.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRecord {
    /// The directory.
    pub dir: PathBuf,
    /// `cell.json` variant, else the file stem of `run.json` `config_source`, else the
    /// directory name.
    pub variant: String,
    /// `cell.json` seed, else `run.json` seed; `None` when neither could be read.
    pub seed: Option<u64>,
    /// Sweep name, for a sweep cell.
    pub sweep: Option<String>,
    /// Complete, failed or incomplete (with why).
    pub status: RunStatus,
    /// `run.json`, when it parsed.
    pub run: Option<RunInfo>,
    /// `eval/metrics.json`, when it parsed (also for an incomplete evaluation).
    pub eval: Option<EvalMetrics>,
    /// Learning curve from the `eval/…` lines of `metrics.jsonl`, by step.
    pub curve: Vec<CurvePoint>,
    /// The variant's readable name (`cell.json` `label`), if it has one.
    pub label: Option<String>,
    /// Variants this run also stands for (`cell.json` `same_as`: same effective config).
    pub same_as: Vec<String>,
    /// The checkpoint step its evaluation used (`provenance.checkpoint_step`), when it was a
    /// checkpoint.
    pub checkpoint_step: Option<u64>,
    /// CPU seconds its processes took (a sweep cell's `cpu.json`), when it was measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
}

/// How runs are read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CollectOptions {
    /// Accept an evaluation of a checkpoint other than the run's final one (by default such a
    /// run is incomplete: a row must describe the trained agent, not an earlier snapshot).
    pub any_checkpoint: bool,
}

/// Finds and reads every run under `dirs`. Records are sorted by (variant, seed, directory);
/// a directory reached twice is read once.
///
/// Errors only for a directory that does not exist or cannot be listed, one that holds no
/// run, or two directories claiming the same variant and seed; everything wrong *inside* a
/// run becomes its [`RunStatus`].
pub fn collect(dirs: &[PathBuf]) -> Result<Vec<RunRecord>, ReportError> {
    collect_with(dirs, CollectOptions::default())
}

/// [`collect`] with options.
pub fn collect_with(dirs: &[PathBuf], opts: CollectOptions) -> Result<Vec<RunRecord>, ReportError> {
    let mut found = Vec::new();
    for d in dirs {
        if !d.is_dir() {
            return Err(ReportError::NotFound(d.clone()));
        }
        let before = found.len();
        find_runs(d, 0, &mut found)?;
        if found.len() == before {
            return Err(ReportError::NoRuns(d.clone()));
        }
    }
    // One record per directory, however it was reached.
    let mut seen = std::collections::BTreeSet::new();
    found.retain(|d: &PathBuf| seen.insert(std::fs::canonicalize(d).unwrap_or_else(|_| d.clone())));
    let mut records: Vec<RunRecord> = found.iter().map(|d| read_run(d, opts)).collect();
    records.sort_by(|a, b| (&a.variant, a.seed, &a.dir).cmp(&(&b.variant, b.seed, &b.dir)));
    for w in records.windows(2) {
        if let (Some(s), true) = (w[0].seed, w[0].variant == w[1].variant && w[0].seed == w[1].seed) {
            return Err(ReportError::DuplicateRun {
                variant: w[0].variant.clone(),
                seed: s,
                first: w[0].dir.clone(),
                second: w[1].dir.clone(),
            });
        }
    }
    Ok(records)
}

fn is_run_dir(d: &Path) -> bool {
    d.join(rundir::RUN_FILE).is_file() || d.join(rundir::CELL_FILE).is_file()
}

fn find_runs(d: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<(), ReportError> {
    if is_run_dir(d) {
        out.push(d.to_path_buf());
        return Ok(());
    }
    if depth >= MAX_DEPTH {
        return Ok(());
    }
    let io = |source| ReportError::Io { path: d.to_path_buf(), source };
    let mut subs = Vec::new();
    for e in std::fs::read_dir(d).map_err(io)? {
        let p = e.map_err(io)?.path();
        if p.is_dir() {
            subs.push(p);
        }
    }
    subs.sort();
    for s in subs {
        find_runs(&s, depth + 1, out)?;
    }
    Ok(())
}

/// Problems found while reading one run, in the order found.
#[derive(Default)]
struct Problems {
    failed: Vec<String>,
    incomplete: Vec<String>,
}

impl Problems {
    fn status(self) -> RunStatus {
        if !self.failed.is_empty() {
            let mut all = self.failed;
            all.extend(self.incomplete);
            RunStatus::Failed(all.join("; "))
        } else if !self.incomplete.is_empty() {
            RunStatus::Incomplete(self.incomplete.join("; "))
        } else {
            RunStatus::Complete
        }
    }
}

/// Reads and parses `dir/name` through `rundir`: `Ok(None)` when it does not exist, a failure
/// when it cannot be read or parsed (message names the file).
fn read_json<T: serde::de::DeserializeOwned>(dir: &Path, name: &str) -> Result<Option<T>, String> {
    rundir::read_json(&dir.join(name)).map_err(|e| match e {
        rundir::RunDirError::Parse { path, source } => format!("{}: malformed: {source}", path.display()),
        rundir::RunDirError::Io { path, source, .. } => format!("{}: {source}", path.display()),
        other => other.to_string(),
    })
}

/// The `grid.json` of the sweep directory holding the cell `dir` (`OUT/cells/VARIANT/seed-N`),
/// if it is one and has one.
fn sweep_grid(dir: &Path) -> Result<Option<rundir::SweepGrid>, String> {
    let Some(cells) = dir.parent().and_then(Path::parent) else { return Ok(None) };
    let Some(out) = cells.parent().filter(|_| cells.file_name().is_some_and(|n| n == "cells")) else {
        return Ok(None);
    };
    read_json(out, rundir::GRID_FILE)
}

fn read_curve(path: &Path) -> Result<Vec<CurvePoint>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut by_step = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| format!("{}: line {}: malformed: {e}", path.display(), i + 1))?;
        let Some(success) = v.get("eval/success_rate") else { continue };
        let bad = |what: &str| format!("{}: line {}: {what}", path.display(), i + 1);
        let success = success.as_f64().ok_or_else(|| bad("eval/success_rate is not a number"))?;
        let step = v
            .get("global_step")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| bad("eval line without an integer global_step"))?;
        // A repeated step (a resumed run re-logging) keeps the last value.
        by_step.insert(step, success);
    }
    Ok(by_step.into_iter().map(|(step, success)| CurvePoint { step, success }).collect())
}

/// Reads one run directory; never fails, problems go into the status.
fn read_run(dir: &Path, opts: CollectOptions) -> RunRecord {
    let mut p = Problems::default();
    let cell: Option<CellInfo> = read_json(dir, rundir::CELL_FILE).unwrap_or_else(|e| {
        p.failed.push(e);
        None
    });
    if let Some(c) = &cell {
        match c.state.as_str() {
            s if s == rundir::CellState::Complete.as_str() => {}
            s if s == rundir::CellState::Failed.as_str() => p.failed.push(format!(
                "sweep cell failed: {}",
                c.error.as_deref().filter(|e| !e.is_empty()).unwrap_or("no error message")
            )),
            s => p.incomplete.push(format!("{}: state {s}", rundir::CELL_FILE)),
        }
        match sweep_grid(dir) {
            Ok(Some(grid)) => {
                let reasons = grid.stale_reasons(c);
                if !reasons.is_empty() {
                    p.incomplete.push(format!(
                        "stale: not what the sweep's grid ({}) asks for: {}; re-run the sweep with --rerun-stale",
                        rundir::GRID_FILE,
                        reasons.join("; ")
                    ));
                }
            }
            Ok(None) => {}
            Err(e) => p.failed.push(e),
        }
    }

    let run: Option<RunInfo> = match read_json(dir, rundir::RUN_FILE) {
        Ok(Some(r)) => Some(r),
        Ok(None) => {
            p.incomplete.push(format!("missing {}", rundir::RUN_FILE));
            None
        }
        Err(e) => {
            p.failed.push(e);
            None
        }
    };
    if let Some(r) = &run
        && r.check_format(dir).is_err()
    {
        p.failed.push(format!("{}: unknown format `{}`", dir.join(rundir::RUN_FILE).display(), r.format));
    }

    match read_json::<rundir::Status>(dir, rundir::STATUS_FILE) {
        Ok(Some(s)) if s.is_complete() => {}
        Ok(Some(s)) => p.incomplete.push(match (s.progress, s.total) {
            (Some(a), Some(b)) => format!("{}: state {} ({a} of {b})", rundir::STATUS_FILE, s.state),
            _ => format!("{}: state {}", rundir::STATUS_FILE, s.state),
        }),
        Ok(None) => p.incomplete.push(format!("missing {}", rundir::STATUS_FILE)),
        Err(e) => p.failed.push(e),
    }

    let metrics = dir.join(rundir::METRICS_FILE);
    let curve = if metrics.exists() {
        read_curve(&metrics).unwrap_or_else(|e| {
            p.failed.push(e);
            Vec::new()
        })
    } else {
        p.incomplete.push(format!("missing {}", rundir::METRICS_FILE));
        Vec::new()
    };

    let eval_name = &format!("{}/{}", rundir::EVAL_DIR, rundir::EVAL_METRICS_FILE);
    let eval: Option<EvalMetrics> = match read_json(dir, eval_name) {
        Ok(Some(e)) => Some(e),
        Ok(None) => {
            p.incomplete.push(format!("missing {eval_name} (not evaluated)"));
            None
        }
        Err(e) => {
            p.failed.push(e);
            None
        }
    };
    if let Some(e) = &eval {
        let path = dir.join(eval_name);
        if e.format != rundir::EVAL_FORMAT {
            p.failed.push(format!("{}: unknown format `{}`", path.display(), e.format));
        } else if e.conditions.is_empty() {
            p.failed.push(format!("{}: no conditions", path.display()));
        } else if !e.complete {
            p.incomplete.push(format!("{}: complete = false (evaluation interrupted)", path.display()));
        }
    }

    let variant = cell
        .as_ref()
        .map(|c| c.variant.clone())
        .or_else(|| {
            run.as_ref().and_then(|r| {
                Path::new(&r.config_source).file_stem().map(|s| s.to_string_lossy().into_owned())
            })
        })
        .filter(|v| !v.is_empty())
        .unwrap_or_else(|| {
            dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "unknown".into())
        });
    // Which checkpoint the evaluation used, against the run's final one.
    let checkpoint_step = eval.as_ref().and_then(|e| match e.provenance.get("checkpoint_step") {
        Some(serde_json::Value::String(s)) => s.parse().ok(),
        Some(v) => v.as_u64(),
        None => None,
    });
    if let Some(step) = checkpoint_step
        && !opts.any_checkpoint
    {
        match read_json::<rundir::LatestCheckpoint>(dir, &format!("{}/{}", rundir::CHECKPOINTS_DIR, rundir::LATEST_FILE)) {
            Ok(Some(latest)) if latest.step == step => {}
            Ok(Some(latest)) => p.incomplete.push(format!(
                "its evaluation used the checkpoint at step {step}, not the run's final one (step {}): \
                 re-evaluate the final checkpoint, or report with --any-checkpoint",
                latest.step
            )),
            Ok(None) => p.incomplete.push(format!(
                "evaluated a checkpoint (step {step}) but {}/{} is missing: cannot tell whether it is the final one",
                rundir::CHECKPOINTS_DIR,
                rundir::LATEST_FILE
            )),
            Err(e) => p.failed.push(e),
        }
    }
    let seed = cell.as_ref().map(|c| c.seed).or(run.as_ref().map(|r| r.seed));
    let (label, same_as) = match &cell {
        Some(c) => (c.label.clone(), c.same_as.clone()),
        None => (None, Vec::new()),
    };
    let cpu_s = match rundir::read_cell_cpu(dir) {
        Ok(c) => c.map(|c| c.cpu_s),
        Err(e) => {
            p.failed.push(e.to_string());
            None
        }
    };
    RunRecord {
        dir: dir.to_path_buf(),
        variant,
        seed,
        sweep: cell.map(|c| c.sweep).filter(|s| !s.is_empty()),
        status: p.status(),
        run,
        eval,
        curve,
        label,
        same_as,
        checkpoint_step,
        cpu_s,
    }
}
