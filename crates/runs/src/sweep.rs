//! Sweeps: ablation grids. A sweep is a list of independent cells (variant × seed);
//! a cell is a pure function of its config and seed — train, then evaluate on the panel — and
//! writes a self-describing run directory `OUT/cells/VARIANT/seed-N/` with a `cell.json`.
//!
//! Execution: locally, cells run as child processes (`pushbench sweep-cell`), as many at once
//! as `--jobs`; a crash costs one cell, re-running skips finished cells and resumes interrupted
//! ones. With `--slurm` the same cells are submitted as one job array (each array task runs the
//! cell `SLURM_ARRAY_TASK_ID`); running the same command after the array finished merges.
//! Merging is only reading the cells: the table comes from the report's code ([`build_report`]).
//!
//! Concurrency: the sweep holds `OUT/.sweep.lock` while it runs cells and each cell holds its
//! own `.lock`, so two sweeps on one directory never run (or write) the same cell twice.
//!
//! Learners: a variant is any learner [`AgentConfig`] parses — DQN, or DDPG/TD3/SAC — on its own
//! action set, so one grid can compare learners (sweeps/learners.toml) as well as ablate one
//! (sweeps/stabilizers.toml, sweeps/continuous.toml). An axis value may name its own
//! `base_config` (replacing the sweep's for that variant, before any patch) and `action_set`; a
//! variant acts in its axis value's set, else the sweep's `action_set`, else its config's
//! natural set, and a learner on a set of the other kind is refused when the sweep loads.
//!
//! Patches: a variant's config is its base config, then the sweep's `patch`, then each axis
//! value's `patch` in axis order. A patch key replaces the base's value, except that a table
//! merges into the base's table of that name key by key (recursively), so
//! `{ td3 = { twin_critics = false } }` keeps the base's other `[td3]` keys. A patch table with
//! a `kind` key is a tagged choice (the DQN's `target = { kind = "hard", period = 1000 }`) and
//! replaces the base's table whole: the keys of one kind mean nothing to another. Arrays
//! (`training_conditions`, `hidden`) replace whole.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};

use rundir::{CellState, CellStatus};
use serde::Deserialize;
use task::ActionSet;

use crate::error::io;
use crate::{AgentConfig, Finish, Progress, RunsError, Unit};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    base_config: PathBuf,
    panel: PathBuf,
    seeds: Vec<u64>,
    total_timesteps: Option<u64>,
    eval_every: Option<u64>,
    eval_seeds: Option<u64>,
    checkpoint_every: Option<u64>,
    /// Action set of every variant whose axis values name none (default: each config's natural
    /// set, `AgentConfig::natural_action_set`).
    action_set: Option<String>,
    /// A patch every variant gets, applied to the base config before the axes' patches (a
    /// published sweep pins settings whose default moved, e.g. `{ collector = "sequential" }`).
    #[serde(default)]
    patch: toml::Table,
    #[serde(default)]
    axis: Vec<Axis>,
    /// Combinations left out of the product: a variant is dropped when it matches every
    /// `axis = "label"` pair of one entry (a fractional design, e.g. one replay-off variant).
    #[serde(default)]
    exclude: Vec<BTreeMap<String, String>>,
    /// Variant the table's probability of improvement compares against (default: the first).
    baseline: Option<String>,
    /// Readable names of variants for tables and plots (`"replay-on_target-hard_double-off" =
    /// "DQN"`); every key must be a variant of the grid.
    #[serde(default)]
    labels: BTreeMap<String, String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Axis {
    name: String,
    value: Vec<AxisValue>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisValue {
    label: String,
    /// This variant's base config instead of the sweep's (another learner), before the patches.
    base_config: Option<PathBuf>,
    /// This variant's action set instead of the sweep's.
    action_set: Option<String>,
    #[serde(default)]
    patch: toml::Table,
}

/// One variant of a grid: its whole config and the action set its runs act in.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// Variant name (`AXIS-LABEL_AXIS-LABEL…`, or `base` without axes).
    pub name: String,
    /// The learner's whole config (base config + patches + the sweep's step count).
    pub config: AgentConfig,
    /// The action set its cells train and are evaluated in (checked against the learner).
    pub action_set: ActionSet,
}

/// Writes `patch` into `base`: see the module docs (tables merge key by key, a table with a
/// `kind` key or any other value replaces).
fn apply_patch(base: &mut toml::Table, patch: &toml::Table) {
    for (key, value) in patch {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(into)), toml::Value::Table(from)) if !from.contains_key("kind") => {
                apply_patch(into, from)
            }
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// A loaded, validated sweep: every cell's config has been built and checked.
#[derive(Debug)]
pub struct Sweep {
    /// Sweep name.
    pub name: String,
    /// Panel to evaluate every cell on.
    pub panel: PathBuf,
    /// The variants in grid order.
    pub variants: Vec<Variant>,
    /// Seeds, each run for every variant.
    pub seeds: Vec<u64>,
    /// The sweep file's baseline variant, if it names one.
    pub baseline: Option<String>,
    /// Readable names, by variant.
    pub labels: BTreeMap<String, String>,
    /// Variants of the grid left out because their effective config
    /// ([`AgentConfig::effective`]) and action set equal an earlier variant's: kept variant → the
    /// ones it stands for. They would train the same weights; the grid runs them once and says so.
    pub same_as: BTreeMap<String, Vec<String>>,
    eval_every: u64,
    eval_seeds: u64,
    checkpoint_every: u64,
}

/// One cell of the grid.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Index in grid order (the Slurm array index).
    pub index: usize,
    /// Variant name.
    pub variant: String,
    /// Run seed.
    pub seed: u64,
}

impl Sweep {
    /// Reads and validates a sweep file (every cell config is built and validated here).
    pub fn load(path: &Path) -> Result<Self, RunsError> {
        let text = std::fs::read_to_string(path).map_err(io("reading sweep", path))?;
        let file: SweepFile = toml::from_str(&text)
            .map_err(|source| RunsError::SweepParse { path: path.to_path_buf(), source })?;
        let ctx = |what: String| RunsError::Sweep { path: path.to_path_buf(), what, source: None };
        let ctx_by = |what: String, source: Box<dyn std::error::Error + Send + Sync>| RunsError::Sweep {
            path: path.to_path_buf(),
            what,
            source: Some(source),
        };
        if file.seeds.is_empty() {
            return Err(ctx("field `seeds` is empty".into()));
        }
        // Base configs by path: the sweep's, and each axis value's own.
        let mut bases: BTreeMap<&Path, toml::Table> = BTreeMap::new();
        let axis_bases = file.axis.iter().flat_map(|a| &a.value).filter_map(|v| v.base_config.as_deref());
        for path in std::iter::once(file.base_config.as_path()).chain(axis_bases) {
            if bases.contains_key(path) {
                continue;
            }
            let text = std::fs::read_to_string(path)
                .map_err(|e| ctx_by(format!("reading base_config {}", path.display()), e.into()))?;
            let table: toml::Table =
                toml::from_str(&text).map_err(|e| ctx_by(format!("parsing {}", path.display()), e.into()))?;
            bases.insert(path, table);
        }
        if !file.panel.is_file() {
            return Err(ctx(format!("panel {} does not exist", file.panel.display())));
        }
        eval::Panel::load(&file.panel).map_err(|e| ctx_by("loading its panel".into(), e.into()))?;
        // Cartesian product of axis values, first axis slowest.
        let mut combos: Vec<Vec<&AxisValue>> = vec![vec![]];
        for axis in &file.axis {
            if axis.value.is_empty() {
                return Err(ctx(format!("axis '{}' has no values", axis.name)));
            }
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    axis.value.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push(v);
                        c
                    })
                })
                .collect();
        }
        for (i, rule) in file.exclude.iter().enumerate() {
            if rule.is_empty() {
                return Err(ctx(format!("exclude[{i}] is empty (it would drop every variant)")));
            }
            for (axis_name, label) in rule {
                let Some(axis) = file.axis.iter().find(|a| &a.name == axis_name) else {
                    return Err(ctx(format!(
                        "exclude[{i}] names axis '{axis_name}', which the sweep does not have"
                    )));
                };
                if !axis.value.iter().any(|v| &v.label == label) {
                    return Err(ctx(format!(
                        "exclude[{i}]: axis '{axis_name}' has no value labelled '{label}'"
                    )));
                }
            }
        }
        let excluded = |combo: &[&AxisValue]| {
            file.exclude.iter().any(|rule| {
                rule.iter().all(|(axis_name, label)| {
                    file.axis.iter().zip(combo).any(|(a, v)| &a.name == axis_name && &v.label == label)
                })
            })
        };
        combos.retain(|c| !excluded(c));
        if combos.is_empty() {
            return Err(ctx("`exclude` drops every variant".into()));
        }
        let mut variants: Vec<Variant> = Vec::new();
        for combo in combos {
            let name_parts: Vec<String> = file
                .axis
                .iter()
                .zip(&combo)
                .map(|(axis, value)| format!("{}-{}", axis.name, value.label))
                .collect();
            let name = if name_parts.is_empty() { "base".to_string() } else { name_parts.join("_") };
            // An axis value's base config or action set applies to its variant; two axes naming
            // one for the same variant would make the grid's meaning depend on axis order.
            let only_one = |what: &str, picked: Vec<(&str, &str)>| match picked.as_slice() {
                [] => Ok(None),
                [(_, v)] => Ok(Some(v.to_string())),
                [(a, _), (b, _), ..] => {
                    Err(ctx(format!("variant {name}: axes '{a}' and '{b}' both set {what}")))
                }
            };
            let pick = |get: fn(&AxisValue) -> Option<&str>| -> Vec<(&str, &str)> {
                file.axis.iter().zip(&combo).filter_map(|(a, v)| Some((a.name.as_str(), get(v)?))).collect()
            };
            let base_path = only_one("base_config", pick(|v| v.base_config.as_deref()?.to_str()))?
                .map_or_else(|| file.base_config.clone(), PathBuf::from);
            let set_name =
                only_one("action_set", pick(|v| v.action_set.as_deref()))?.or(file.action_set.clone());
            let mut table = bases[base_path.as_path()].clone();
            apply_patch(&mut table, &file.patch);
            for value in &combo {
                apply_patch(&mut table, &value.patch);
            }
            if let Some(t) = file.total_timesteps {
                table.insert("total_timesteps".into(), toml::Value::Integer(t as i64));
            }
            let at = format!("variant {name} (base config {})", base_path.display());
            let text = toml::to_string(&table).map_err(|e| ctx_by(at.clone(), e.into()))?;
            let config = AgentConfig::from_toml_str(&text).map_err(|e| ctx_by(at.clone(), e.into()))?;
            if let AgentConfig::Dqn(dqn) = &config {
                crate::conditions::check(dqn).map_err(|e| ctx_by(at.clone(), e.into()))?;
            }
            let action_set =
                config.action_set(set_name.as_deref(), "sweep").map_err(|e| ctx_by(at.clone(), e.into()))?;
            variants.push(Variant { name, config, action_set });
        }
        if let Some(bad) = file.labels.keys().find(|k| !variants.iter().any(|v| &v.name == *k)) {
            let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
            return Err(ctx(format!("labels: `{bad}` is not a variant (variants: {})", names.join(", "))));
        }
        // Variants that would train the same weights run once: the first in grid order stays.
        let mut kept: Vec<Variant> = Vec::new();
        let mut same_as: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for variant in variants {
            let effective = variant.config.effective();
            match kept
                .iter()
                .find(|k| k.action_set == variant.action_set && k.config.effective() == effective)
            {
                Some(first) => same_as.entry(first.name.clone()).or_default().push(variant.name),
                None => kept.push(variant),
            }
        }
        let variants = kept;
        if let Some(b) = &file.baseline
            && !variants.iter().any(|v| &v.name == b)
        {
            let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
            let merged = same_as.iter().find(|(_, v)| v.contains(b)).map(|(k, _)| k.as_str());
            return Err(ctx(match merged {
                Some(k) => {
                    format!("baseline `{b}` trains the same weights as `{k}` and is run as `{k}`: name `{k}`")
                }
                None => format!("baseline `{b}` is not a variant (variants: {})", names.join(", ")),
            }));
        }
        Ok(Self {
            name: file.name,
            panel: file.panel,
            variants,
            seeds: file.seeds,
            baseline: file.baseline,
            labels: file.labels,
            same_as,
            eval_every: file.eval_every.unwrap_or(25_000),
            eval_seeds: file.eval_seeds.unwrap_or(50),
            checkpoint_every: file.checkpoint_every.unwrap_or(25_000),
        })
    }

    /// Every cell, variant-major.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for variant in &self.variants {
            for &seed in &self.seeds {
                out.push(Cell { index: out.len(), variant: variant.name.clone(), seed });
            }
        }
        out
    }

    /// The run directory of cell `c` under the sweep output `out`.
    pub fn cell_dir(out: &Path, c: &Cell) -> PathBuf {
        out.join("cells").join(&c.variant).join(format!("seed-{}", c.seed))
    }
}

fn read_status(dir: &Path) -> Option<CellStatus> {
    rundir::read_cell(dir).ok().flatten()
}

fn write_cell(
    dir: &Path,
    sweep: &Sweep,
    c: &Cell,
    state: CellState,
    error: Option<String>,
) -> Result<(), RunsError> {
    let s = CellStatus {
        sweep: sweep.name.clone(),
        variant: c.variant.clone(),
        seed: c.seed,
        state: state.as_str().into(),
        error,
        label: sweep.labels.get(&c.variant).cloned(),
        same_as: sweep.same_as.get(&c.variant).cloned().unwrap_or_default(),
    };
    Ok(rundir::write_cell(dir, &s)?)
}

/// A sweep to run, submit or merge (the defaults are the command line's).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SweepOptions {
    /// Sweep grid (TOML), e.g. sweeps/stabilizers.toml.
    pub sweep: PathBuf,
    /// Output directory: cells/VARIANT/seed-N/ and report/.
    pub out: PathBuf,
    /// Cells run at once locally (default: the number of cores).
    pub jobs: Option<usize>,
    /// Submit the unfinished cells to Slurm as one job array instead of running them here;
    /// when every cell is finished, merge instead.
    pub slurm: bool,
    /// Extra arguments passed to sbatch, e.g. `--partition=gpu`.
    pub sbatch_args: Vec<String>,
    /// Baseline variant for probability of improvement (default: the sweep file's `baseline`,
    /// else its first variant).
    pub baseline: Option<String>,
    /// The `pushbench` binary that runs a cell (`EXE sweep-cell SWEEP --out OUT --index I`),
    /// locally or in a Slurm task (default: the running executable).
    pub exe: Option<PathBuf>,
}

/// One cell to run in this process.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellOptions {
    /// Sweep grid (TOML).
    pub sweep: PathBuf,
    /// The sweep's output directory.
    pub out: PathBuf,
    /// Cell index in grid order (default: `$SLURM_ARRAY_TASK_ID`).
    pub index: Option<usize>,
}

/// What [`run_sweep`] did.
#[derive(Debug)]
pub enum SweepOutcome {
    /// The unfinished cells were submitted as a Slurm job array; run again after it finished
    /// to merge.
    Submitted {
        /// The job id sbatch printed.
        job: String,
        /// Cells submitted.
        cells: usize,
    },
    /// The cells ran (or had run) and the table was written.
    Merged {
        /// The table.
        report: Box<report::Report>,
        /// Where it was written (`OUT/report`).
        dir: PathBuf,
        /// Cells that failed in this run (recorded in their cell.json; a re-run retries them).
        failed: usize,
        /// This run's wall time against its floor (`None` when every cell had already run);
        /// also written to `OUT/timing.json`.
        timing: Option<SweepTiming>,
    },
}

/// File name of a sweep's timing report, in its output directory.
pub const TIMING_FILE: &str = "timing.json";

/// Where a cell's work figure came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WorkSource {
    /// User + system CPU seconds of the cell's process and the children it reaped, read from
    /// `/proc/PID/stat` as it exited.
    CpuTime,
    /// `/proc` was unreadable: the cell's wall time × the product threads it was given (an
    /// upper bound: the physics and the rest of a step run on one thread).
    WallTimesThreads,
}

/// One cell of a [`SweepTiming`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CellTiming {
    /// Cell index in grid order.
    pub index: usize,
    /// Its variant.
    pub variant: String,
    /// Its seed.
    pub seed: u64,
    /// Seconds from its process's start to its exit.
    pub wall_s: f64,
    /// Its work in core-seconds (see `source`).
    pub work_s: f64,
    /// How `work_s` was measured.
    pub source: WorkSource,
}

/// A local sweep run's wall time against the least time its cells' work needs on this machine.
///
/// - `wall_s`: seconds from the first cell's start to the last cell's exit, in this invocation
///   (cells finished by an earlier invocation are not counted; merging the table is not counted).
/// - `work_s`: the sum over the cells run of each cell's work: its process's CPU time (user +
///   system, of all its threads and of the children it reaped), the seconds of a core it kept busy;
///   where `/proc` could not be read, its wall × its product threads instead (see [`WorkSource`]).
/// - `floor_s = work_s ÷ cores`: the wall time if the cores were busy with cells' work all the
///   time and nothing else ran; `wall_over_floor = wall_s ÷ floor_s` (1.0 is the floor; a
///   machine shared with other jobs, idle cores at the tail, or cells waiting for the pool raise it).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SweepTiming {
    /// What the fields mean (the definition above, in one line, for a reader of the file).
    pub definition: &'static str,
    /// Cells run in this invocation.
    pub cells_run: usize,
    /// Cells run at once.
    pub jobs: usize,
    /// Cores of this machine (available to this process).
    pub cores: usize,
    /// Wall seconds of the cells' run.
    pub wall_s: f64,
    /// Sum of the cells' work, core-seconds.
    pub work_s: f64,
    /// `work_s ÷ cores`.
    pub floor_s: f64,
    /// `wall_s ÷ floor_s` (`None` when no work was measured).
    pub wall_over_floor: Option<f64>,
    /// Per cell, in the order they finished.
    pub cells: Vec<CellTiming>,
}

const TIMING_DEFINITION: &str = "wall_s: first cell start to last cell exit in this invocation; \
work_s: sum over the cells run of each cell process's CPU time (user + system, all threads and reaped \
children; wall x product threads where /proc was unreadable); floor_s = work_s / cores; \
wall_over_floor = wall_s / floor_s";

impl SweepTiming {
    /// The totals of `cells` run in `wall_s` on `cores` cores, `jobs` at a time.
    pub fn new(wall_s: f64, jobs: usize, cores: usize, cells: Vec<CellTiming>) -> Self {
        let work_s: f64 = cells.iter().map(|c| c.work_s).sum();
        let floor_s = work_s / cores.max(1) as f64;
        Self {
            definition: TIMING_DEFINITION,
            cells_run: cells.len(),
            jobs,
            cores,
            wall_s,
            work_s,
            floor_s,
            wall_over_floor: (floor_s > 0.0).then(|| wall_s / floor_s),
            cells,
        }
    }

    /// Where a sweep with output directory `out` writes its timing: `OUT/timing.json`.
    pub fn file_in(out: &Path) -> PathBuf {
        out.join(TIMING_FILE)
    }

    /// [`SweepTiming::file_in`], for a front end holding the value.
    pub fn written_to(&self, out: &Path) -> PathBuf {
        Self::file_in(out)
    }

    /// One line for the terminal.
    pub fn summary(&self) -> String {
        let ratio = self.wall_over_floor.map_or("n/a".to_string(), |r| format!("{r:.2}"));
        let estimated = self.cells.iter().filter(|c| c.source == WorkSource::WallTimesThreads).count();
        let note =
            if estimated > 0 { format!(" ({estimated} cell(s) as wall × threads)") } else { String::new() };
        format!(
            "{} cells in {:.1} s wall, {} at a time; work {:.1} core-s (Σ cells' CPU time{note}) ÷ {} cores = floor {:.1} s; wall = {ratio} × floor",
            self.cells_run, self.wall_s, self.jobs, self.work_s, self.cores, self.floor_s
        )
    }
}

/// `(state, CPU seconds)` of process `pid` from `/proc/PID/stat`: user + system time of its
/// threads and of the children it reaped (fields 14–17, in clock ticks of 1/100 s: Linux's
/// USER_HZ, fixed at 100 for user space). `None` where unreadable (not Linux, already reaped).
fn proc_cpu_seconds(pid: u32) -> Option<(char, f64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_proc_stat(&text)
}

fn parse_proc_stat(text: &str) -> Option<(char, f64)> {
    // `pid (comm) state ppid …`: comm may hold spaces or parentheses, so split after the last ')'.
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let state = fields.first()?.chars().next()?;
    // Field n of the man page is fields[n − 3] here (state is field 3).
    let ticks: Option<Vec<u64>> = (14..=17).map(|n| fields.get(n - 3)?.parse().ok()).collect();
    Some((state, ticks?.iter().sum::<u64>() as f64 / 100.0))
}

/// Runs one cell in this process: train (or resume), evaluate, mark complete or failed.
pub fn run_cell(
    opts: &CellOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<(), RunsError> {
    let sweep = Sweep::load(&opts.sweep)?;
    let index = match opts.index {
        Some(i) => i,
        None => {
            let v = std::env::var("SLURM_ARRAY_TASK_ID").map_err(|_| RunsError::NoCellIndex)?;
            v.parse().map_err(|_| RunsError::BadSlurmTaskId { value: v })?
        }
    };
    let cells = sweep.cells();
    let cell = cells.get(index).ok_or(RunsError::CellIndexOutOfRange { index, cells: cells.len() })?;
    let dir = Sweep::cell_dir(&opts.out, cell);
    std::fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
    let lock_path = dir.join(".lock");
    let lock = File::create(&lock_path).map_err(io("creating", &lock_path))?;
    if lock.try_lock().is_err() {
        return Err(RunsError::CellBusy { index, variant: cell.variant.clone(), seed: cell.seed });
    }
    if read_status(&dir).is_some_and(|s| s.is(CellState::Complete)) {
        progress.note(&format!("cell {index} ({} seed {}) is already complete", cell.variant, cell.seed));
        return Ok(());
    }
    write_cell(&dir, &sweep, cell, CellState::Running, None)?;
    let mut run = || -> Result<(), RunsError> {
        let variant = sweep.variants.iter().find(|v| v.name == cell.variant).expect("variant of a cell");
        let config_path = dir.join("cell-config.toml");
        rundir::write_atomic(&config_path, variant.config.to_toml_string()?.as_bytes())?;
        if !rundir::is_complete(&dir) {
            let opts = crate::TrainOptions {
                eval_every: sweep.eval_every,
                eval_seeds: sweep.eval_seeds,
                checkpoint_every: sweep.checkpoint_every,
                ..crate::TrainOptions::default()
            };
            let target = if dir.join(rundir::RUN_FILE).exists() {
                crate::TrainTarget::Resume(dir.clone())
            } else {
                crate::TrainTarget::New(crate::NewRun {
                    seed: cell.seed,
                    action_set: Some(variant.action_set.name().to_string()),
                    ..crate::NewRun::new(&config_path, &dir)
                })
            };
            crate::train(&target, &opts, progress, cancel)?;
        }
        let opts = crate::EvalOptions {
            threads: 1,
            ..crate::EvalOptions::new(&sweep.panel, &dir.join(rundir::EVAL_DIR))
        };
        crate::evaluate(&crate::PolicySpec::Checkpoint(dir.clone()), &opts, None, progress, cancel)?;
        Ok(())
    };
    match run() {
        Ok(()) => write_cell(&dir, &sweep, cell, CellState::Complete, None),
        Err(e) if cancel.load(Ordering::SeqCst) => {
            // Leave it `running`-free for the next attempt: resumable, not failed.
            let _ = std::fs::remove_file(dir.join(rundir::CELL_FILE));
            Err(e)
        }
        Err(e) => {
            write_cell(&dir, &sweep, cell, CellState::Failed, Some(crate::error_chain(&e)))?;
            Err(e)
        }
    }
}

/// Runs (or submits, or merges) a sweep.
pub fn run_sweep(
    opts: &SweepOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<SweepOutcome, RunsError> {
    let sweep = Sweep::load(&opts.sweep)?;
    std::fs::create_dir_all(&opts.out).map_err(io("creating", &opts.out))?;
    let lock_path = opts.out.join(".sweep.lock");
    let lock = File::create(&lock_path).map_err(io("creating", &lock_path))?;
    if lock.try_lock().is_err() {
        return Err(RunsError::SweepBusy { out: opts.out.clone() });
    }
    let cells = sweep.cells();
    let todo: Vec<&Cell> = cells
        .iter()
        .filter(|c| read_status(&Sweep::cell_dir(&opts.out, c)).is_none_or(|s| !s.is(CellState::Complete)))
        .collect();
    progress.note(&format!(
        "sweep {}: {} variants × {} seeds = {} cells, {} finished, {} to run",
        sweep.name,
        sweep.variants.len(),
        sweep.seeds.len(),
        cells.len(),
        cells.len() - todo.len(),
        todo.len()
    ));
    for (kept, merged) in &sweep.same_as {
        progress.note(&format!(
            "sweep {}: {} trains the same weights as {kept} (same effective config): run once, as {kept}",
            sweep.name,
            merged.join(", ")
        ));
    }
    if opts.slurm && !todo.is_empty() {
        drop(lock);
        return submit_slurm(&sweep, opts, &todo);
    }
    let (failed, timing) = if todo.is_empty() {
        (0, None)
    } else {
        let (failed, timing) = run_local(&sweep, opts, &todo, progress, cancel)?;
        let path = SweepTiming::file_in(&opts.out);
        let json = serde_json::to_string_pretty(&timing).expect("timing serialises");
        rundir::write_atomic(&path, format!("{json}\n").as_bytes())?;
        progress.note(&format!("sweep {}: {} ({})", sweep.name, timing.summary(), path.display()));
        (failed, Some(timing))
    };
    drop(lock);
    let (report, dir) = merge(&sweep, opts, progress)?;
    Ok(SweepOutcome::Merged { report: Box::new(report), dir, failed, timing })
}

fn executable(opts: &SweepOptions) -> Result<PathBuf, RunsError> {
    match &opts.exe {
        Some(e) => Ok(e.clone()),
        None => std::env::current_exe().map_err(io("finding", Path::new("the running executable"))),
    }
}

fn run_local(
    sweep: &Sweep,
    opts: &SweepOptions,
    todo: &[&Cell],
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<(usize, SweepTiming), RunsError> {
    let jobs = opts.jobs.unwrap_or_else(crate::gemm_threads::cores).max(1);
    let exe = executable(opts)?;
    progress.begin(Unit::Cells, todo.len() as u64, 0);
    let mut queue: std::collections::VecDeque<&Cell> = todo.iter().copied().collect();
    let mut running: BTreeMap<usize, (std::process::Child, &Cell, std::time::Instant)> = BTreeMap::new();
    let (mut done, mut failed) = (0usize, 0usize);
    let sweep_started = std::time::Instant::now();
    let mut timings = Vec::with_capacity(todo.len());
    // The cells inherit this process's product-thread setting (the binary set it per cell).
    let threads_per_cell = crate::gemm_threads::in_effect();
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < jobs && !cancel.load(Ordering::SeqCst) {
            let Some(c) = queue.pop_front() else { break };
            let dir = Sweep::cell_dir(&opts.out, c);
            std::fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
            let log_path = dir.join("log.txt");
            let log = File::create(&log_path).map_err(io("creating", &log_path))?;
            let log_err = log.try_clone().map_err(io("opening", &log_path))?;
            let child = Command::new(&exe)
                .arg("sweep-cell")
                .arg(&opts.sweep)
                .arg("--out")
                .arg(&opts.out)
                .arg("--index")
                .arg(c.index.to_string())
                .stdout(Stdio::from(log_err))
                .stderr(Stdio::from(log))
                .spawn()
                .map_err(|source| RunsError::Spawn { exe: exe.clone(), source })?;
            running.insert(c.index, (child, c, std::time::Instant::now()));
        }
        if cancel.load(Ordering::SeqCst) && running.is_empty() {
            return Err(RunsError::SweepInterrupted);
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        // CPU time is read just before each reaping try: an exited child is a zombie whose
        // /proc entry still holds its final figures until try_wait reaps it.
        let finished: Vec<(usize, Option<f64>)> = running
            .iter_mut()
            .filter_map(|(i, (child, _, _))| {
                let cpu = proc_cpu_seconds(child.id()).map(|(_, secs)| secs);
                child.try_wait().ok().flatten().map(|_| (*i, cpu))
            })
            .collect();
        for (i, cpu) in finished {
            let (mut child, c, started) = running.remove(&i).expect("present");
            let ok = child.wait().map_err(|source| RunsError::Spawn { exe: exe.clone(), source })?.success();
            let wall_s = started.elapsed().as_secs_f64();
            let (work_s, source) = match cpu {
                Some(secs) => (secs, WorkSource::CpuTime),
                None => (wall_s * threads_per_cell as f64, WorkSource::WallTimesThreads),
            };
            timings.push(CellTiming {
                index: c.index,
                variant: c.variant.clone(),
                seed: c.seed,
                wall_s,
                work_s,
                source,
            });
            done += 1;
            if !ok {
                failed += 1;
                let dir = Sweep::cell_dir(&opts.out, c);
                if read_status(&dir).is_none_or(|s| !s.is(CellState::Failed))
                    && !cancel.load(Ordering::SeqCst)
                {
                    // The process died without recording why (killed, crashed): record it.
                    write_cell(
                        &dir,
                        sweep,
                        c,
                        CellState::Failed,
                        Some("the cell's process exited abnormally; see log.txt".into()),
                    )?;
                }
                progress.note(&format!(
                    "cell {} ({} seed {}) FAILED: see {}",
                    c.index,
                    c.variant,
                    c.seed,
                    dir.join("log.txt").display()
                ));
            }
            progress.set_position(done as u64);
            progress.set_message(&format!("{} running · {failed} failed", running.len()));
        }
    }
    progress.finish(Finish::Clear);
    progress.note(&format!("sweep {}: {done} cells run, {failed} failed", sweep.name));
    let wall_s = sweep_started.elapsed().as_secs_f64();
    Ok((failed, SweepTiming::new(wall_s, jobs, crate::gemm_threads::cores(), timings)))
}

fn submit_slurm(sweep: &Sweep, opts: &SweepOptions, todo: &[&Cell]) -> Result<SweepOutcome, RunsError> {
    let out = std::path::absolute(&opts.out).map_err(io("resolving", &opts.out))?;
    let slurm_dir = out.join("slurm");
    std::fs::create_dir_all(&slurm_dir).map_err(io("creating", &slurm_dir))?;
    let exe = executable(opts)?;
    let sweep_file = std::path::absolute(&opts.sweep).map_err(io("resolving", &opts.sweep))?;
    let script = slurm_dir.join("cell.sbatch");
    let text = format!(
        "#!/bin/bash\n# One pushbench sweep cell per array task (written by `pushbench sweep --slurm`).\n\
         #SBATCH --job-name=pushbench-{name}\n#SBATCH --output={dir}/%A_%a.out\n#SBATCH --error={dir}/%A_%a.err\n\
         # The cell's matrix products use the CPUs Slurm gave the task (one unless --cpus-per-task).\n\
         export MATMUL_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
         exec '{exe}' sweep-cell '{sweep}' --out '{out}' --index \"$SLURM_ARRAY_TASK_ID\"\n",
        name = sweep.name,
        dir = slurm_dir.display(),
        exe = exe.display(),
        sweep = sweep_file.display(),
        out = out.display()
    );
    rundir::write_atomic(&script, text.as_bytes())?;
    let indices: Vec<String> = todo.iter().map(|c| c.index.to_string()).collect();
    let cwd = std::env::current_dir().map_err(io("reading", Path::new("the working directory")))?;
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(format!("--array={}", indices.join(",")))
        .arg(format!("--chdir={}", cwd.display()))
        .args(&opts.sbatch_args)
        .arg(&script)
        .output()
        .map_err(|source| RunsError::SbatchMissing { source })?;
    if !o.status.success() {
        return Err(RunsError::SbatchFailed {
            stderr: String::from_utf8_lossy(&o.stderr).trim().to_string(),
        });
    }
    let job = String::from_utf8_lossy(&o.stdout).trim().to_string();
    rundir::write_atomic(&slurm_dir.join("job.txt"), format!("{job}\n").as_bytes())?;
    Ok(SweepOutcome::Submitted { job, cells: todo.len() })
}

fn merge(
    sweep: &Sweep,
    opts: &SweepOptions,
    progress: &mut dyn Progress,
) -> Result<(report::Report, PathBuf), RunsError> {
    let baseline = opts
        .baseline
        .clone()
        .or_else(|| sweep.baseline.clone())
        .or_else(|| sweep.variants.first().map(|v| v.name.clone()));
    let reference = scripted_reference(sweep, &opts.out, progress)?;
    let dir = opts.out.join("report");
    let report = build_report(&[opts.out.join("cells"), reference], &dir, baseline.as_deref())?;
    Ok((report, dir))
}

/// Collects the runs under `dirs`, builds the benchmark table and writes it into `out`
/// (table.md, table.csv, table.json, learning_curves.svg, td_quantiles.svg).
pub fn build_report(
    dirs: &[PathBuf],
    out: &Path,
    baseline: Option<&str>,
) -> Result<report::Report, RunsError> {
    build_report_with(
        dirs,
        out,
        &ReportOptions { baseline: baseline.map(String::from), ..Default::default() },
    )
}

/// How `pushbench report` reads runs and what it writes besides the table.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReportOptions {
    /// Variant that probability of improvement is measured against.
    pub baseline: Option<String>,
    /// Accept evaluations of a checkpoint other than the run's final one.
    pub any_checkpoint: bool,
    /// Copy every run's evidence into `OUT/runs/` and cite those copies
    /// (`report::publish_evidence`): what a published report in the repository needs.
    pub publish: bool,
}

/// [`build_report`] with options.
pub fn build_report_with(
    dirs: &[PathBuf],
    out: &Path,
    opts: &ReportOptions,
) -> Result<report::Report, RunsError> {
    let (table, _) = prepare_report(dirs, out, opts)?;
    write_report(&table, out)?;
    Ok(table)
}

/// The table of [`build_report_with`], not yet written, with the runs as collected (before
/// publishing: their directories hold the audit logs a contact sheet is drawn from).
pub fn prepare_report(
    dirs: &[PathBuf],
    out: &Path,
    opts: &ReportOptions,
) -> Result<(report::Report, Vec<report::RunRecord>), RunsError> {
    let collected =
        report::collect_with(dirs, report::CollectOptions { any_checkpoint: opts.any_checkpoint })?;
    let published;
    let records = if opts.publish {
        published = report::publish_evidence(&collected, out)
            .map_err(|source| RunsError::ReportWrite { out: out.to_path_buf(), source: Box::new(source) })?;
        &published
    } else {
        &collected
    };
    let table = report::build(records, opts.baseline.as_deref())?;
    Ok((table, collected))
}

/// Writes a table of [`prepare_report`] into `out`.
pub fn write_report(table: &report::Report, out: &Path) -> Result<(), RunsError> {
    table
        .write(out)
        .map_err(|source| RunsError::ReportWrite { out: out.to_path_buf(), source: Box::new(source) })
}

/// The scripted reference policy evaluated on the sweep's panel, as a run directory the report
/// reads like any other (variant `scripted`): the reference row of every table.
fn scripted_reference(sweep: &Sweep, out: &Path, progress: &mut dyn Progress) -> Result<PathBuf, RunsError> {
    let dir = out.join("reference").join("scripted");
    if rundir::is_complete(&dir) {
        return Ok(dir);
    }
    std::fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
    let never = AtomicBool::new(false);
    let opts = crate::EvalOptions::new(&sweep.panel, &dir.join(rundir::EVAL_DIR));
    crate::evaluate(&crate::PolicySpec::Scripted, &opts, None, progress, &never)?;
    crate::record_external_run(
        &dir,
        &crate::ExternalRun {
            variant: "scripted".into(),
            seed: 0,
            trainer: "scripted reference".into(),
            action_set: task::ActionSet::Planar9,
            scene: opts.scene.clone(),
            config_toml: None,
            curve: Vec::new(),
            training_conditions: format!("{} (scripted)", rundir::NOT_TRAINED),
        },
    )?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
    }

    /// Writes a sweep with replay × double axes (base config and panel from the repo) and `extra`.
    fn load_with(name: &str, extra: &str) -> Result<Sweep, RunsError> {
        let r = root();
        let dir = std::env::temp_dir().join(format!("pushbench-sweep-unit-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = format!(
            "name = \"t\"\nbase_config = \"{}\"\npanel = \"{}\"\nseeds = [0]\n{extra}\n\
             [[axis]]\nname = \"replay\"\nvalue = [{{ label = \"on\" }}, \
             {{ label = \"off\", patch = {{ replay = {{ enabled = false, capacity = 10 }} }} }}]\n\
             [[axis]]\nname = \"double\"\nvalue = [{{ label = \"off\" }}, \
             {{ label = \"on\", patch = {{ double_q = true }} }}]\n",
            r.join("configs/dqn.toml").display(),
            r.join("panels/smoke.toml").display(),
        );
        let f = dir.join("sweep.toml");
        std::fs::write(&f, text).unwrap();
        Sweep::load(&f)
    }

    fn names(s: &Sweep) -> Vec<&str> {
        s.variants.iter().map(|v| v.name.as_str()).collect()
    }

    #[test]
    fn proc_stat_fields_14_to_17_are_the_cpu_ticks() {
        // A comm with a space and a parenthesis, as the kernel writes it.
        let line = "4242 (sweep (cell) 1) Z 1 2 3 4 5 6 7 8 9 10 150 50 20 30 0 0 1 0 100";
        assert_eq!(parse_proc_stat(line), Some(('Z', 2.5)));
        assert_eq!(parse_proc_stat("4242 (x) R 1 2"), None, "too few fields");
    }

    #[test]
    fn a_busy_child_s_cpu_time_is_read_before_it_is_reaped() {
        let mut child = Command::new("sh")
            .args(["-c", "i=0; while [ $i -lt 300000 ]; do i=$((i+1)); done"])
            .spawn()
            .expect("sh");
        let started = std::time::Instant::now();
        let (cpu, wall) = loop {
            let cpu = proc_cpu_seconds(child.id());
            if child.try_wait().expect("try_wait").is_some() {
                break (cpu, started.elapsed().as_secs_f64());
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let (state, secs) = cpu.expect("/proc readable on Linux");
        assert_eq!(state, 'Z', "read as a zombie, with its final figures");
        assert!(secs >= 0.05 && secs <= wall + 0.02, "cpu {secs} s, wall {wall} s");
        assert!(proc_cpu_seconds(child.id()).is_none(), "reaped: gone from /proc");
    }

    #[test]
    fn the_floor_is_the_cells_work_over_the_cores() {
        let cell = |index, work_s, source| CellTiming {
            index,
            variant: "v".into(),
            seed: index as u64,
            wall_s: 10.0,
            work_s,
            source,
        };
        let t = SweepTiming::new(
            12.0,
            2,
            2,
            vec![cell(0, 9.0, WorkSource::CpuTime), cell(1, 11.0, WorkSource::WallTimesThreads)],
        );
        assert_eq!((t.work_s, t.floor_s, t.wall_over_floor), (20.0, 10.0, Some(1.2)));
        assert!(
            t.summary().contains("wall = 1.20 × floor")
                && t.summary().contains("1 cell(s) as wall × threads")
        );
        assert_eq!(SweepTiming::new(1.0, 1, 2, vec![]).wall_over_floor, None);
    }

    #[test]
    fn exclude_drops_exactly_the_matching_combinations() {
        let full = load_with("full", "").unwrap();
        assert_eq!(
            names(&full),
            ["replay-on_double-off", "replay-on_double-on", "replay-off_double-off", "replay-off_double-on"]
        );
        let pruned = load_with("pruned", "exclude = [{ replay = \"off\", double = \"on\" }]").unwrap();
        assert_eq!(names(&pruned), ["replay-on_double-off", "replay-on_double-on", "replay-off_double-off"]);
        let AgentConfig::Dqn(off) = &pruned.variants[2].config else { panic!("a DQN variant") };
        assert!(!off.replay.enabled && !off.double_q, "the kept variant keeps its patch");
        let one_axis = load_with("one-axis", "exclude = [{ replay = \"off\" }]").unwrap();
        assert_eq!(names(&one_axis), ["replay-on_double-off", "replay-on_double-on"]);
    }

    /// Every shipped sweep loads; the published one is the 6-variant target × double factorial
    /// with replay plus the one replay-off variant, 5 seeds each.
    #[test]
    fn shipped_sweeps_load() {
        let r = root();
        let tmp = std::env::temp_dir().join(format!("pushbench-sweep-unit-{}-shipped", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        // Sweep files name their config and panel repo-relative; resolve them against the repo.
        let repo = format!("\"{}/", r.display());
        let loaded: Vec<(String, Result<Sweep, RunsError>)> = std::fs::read_dir(r.join("sweeps"))
            .unwrap()
            .filter_map(|e| {
                let p = e.unwrap().path();
                (p.extension()? == "toml").then_some(p)
            })
            .map(|p| {
                let text = std::fs::read_to_string(&p).unwrap();
                let text = text
                    .replace("\"configs/", &format!("{repo}configs/"))
                    .replace("\"panels/", &format!("{repo}panels/"))
                    .replace("\"tests/", &format!("{repo}tests/"));
                let copy = tmp.join(p.file_name().unwrap());
                std::fs::write(&copy, text).unwrap();
                (p.display().to_string(), Sweep::load(&copy))
            })
            .collect();
        assert!(loaded.len() >= 3);
        for (path, sweep) in &loaded {
            let sweep = sweep.as_ref().unwrap_or_else(|e| panic!("{path}: {}", crate::error_chain(e)));
            if path.ends_with("stabilizers.toml") {
                assert_eq!(sweep.seeds, [0, 1, 2, 3, 4]);
                let names = names(sweep);
                // 7 combinations; double-Q without a target is plain DQN, so 6 distinct runs.
                assert_eq!(names.len(), 6, "{names:?}");
                assert_eq!(names.iter().filter(|n| n.starts_with("replay-on")).count(), 5);
                assert!(names.contains(&"replay-off_target-hard_double-off"));
                assert_eq!(
                    sweep.same_as.get("replay-on_target-none_double-off"),
                    Some(&vec!["replay-on_target-none_double-on".to_string()])
                );
                assert_eq!(sweep.baseline.as_deref(), Some("replay-on_target-hard_double-off"));
                for n in &names {
                    assert!(sweep.labels.contains_key(*n), "{n} has no readable label");
                }
            }
            // The published sweeps ran the sequential loop; their sweep-wide patch keeps them
            // reproducible now that configs/dqn.toml pipelines.
            if path.ends_with("stabilizers.toml") || path.ends_with("training-conditions.toml") {
                for v in &sweep.variants {
                    assert_eq!(dqn(v).collector, agent::Collector::Sequential, "{path}: {}", v.name);
                }
            }
            if path.ends_with("collector.toml") {
                let kinds: Vec<_> = sweep.variants.iter().map(|v| dqn(v).collector).collect();
                assert_eq!(kinds, [agent::Collector::Sequential, agent::Collector::Pipelined]);
            }
            if path.ends_with("continuous.toml") {
                assert_eq!(sweep.seeds, [0, 1, 2, 3, 4]);
                // 2 × 2 × 2 switches of configs/td3.toml, none the same run as another.
                assert_eq!(sweep.variants.len(), 8, "{:?}", names(sweep));
                let base = AgentConfig::from_toml_file(&r.join("configs/td3.toml")).unwrap();
                let AgentConfig::Continuous(base) = base else { panic!("configs/td3.toml is TD3") };
                let mut corners = std::collections::BTreeSet::new();
                for v in &sweep.variants {
                    assert_eq!(v.action_set, ActionSet::PlanarBox, "{}", v.name);
                    let AgentConfig::Continuous(c) = &v.config else { panic!("{} is not TD3", v.name) };
                    let td3 = c.td3.as_ref().expect("[td3]");
                    let base_td3 = base.td3.as_ref().expect("[td3]");
                    corners.insert((td3.twin_critics, td3.target_smoothing, td3.policy_delay));
                    // Only the three switches move; the rest of [td3] is the base's.
                    assert_eq!(
                        (td3.exploration_noise, td3.target_noise, td3.target_noise_clip),
                        (base_td3.exploration_noise, base_td3.target_noise, base_td3.target_noise_clip),
                        "{}",
                        v.name
                    );
                    assert_eq!((c.train_freq, c.total_timesteps), (4, 300_000), "{}", v.name);
                    assert!(sweep.labels.contains_key(&v.name), "{} has no readable label", v.name);
                }
                assert_eq!(corners.len(), 8, "every corner of the cube");
                let ddpg_like = sweep.variants.iter().find(|v| v.name == "twin-off_smoothing-off_delay-1");
                let AgentConfig::Continuous(c) = &ddpg_like.expect("the all-off corner").config else {
                    panic!()
                };
                let td3 = c.td3.as_ref().unwrap();
                assert!(!td3.twin_critics && !td3.target_smoothing && td3.policy_delay == 1);
                assert_eq!(sweep.baseline.as_deref(), Some("twin-on_smoothing-on_delay-2"));
            }
        }
        let by_name = |n: &str| {
            let (_, s) = loaded.iter().find(|(p, _)| p.ends_with(n)).unwrap_or_else(|| panic!("{n} shipped"));
            s.as_ref().unwrap()
        };
        let (learners, stabilizers) = (by_name("learners.toml"), by_name("stabilizers.toml"));
        // The learners table's DQN row is the published stabilizer table's plain DQN.
        let published = stabilizers.variants.iter().find(|v| Some(&v.name) == stabilizers.baseline.as_ref());
        let dqn9 = learners.variants.iter().find(|v| v.name == "learner-dqn-planar-9").unwrap();
        let published = published.unwrap();
        assert_eq!((&dqn9.config, dqn9.action_set), (&published.config, published.action_set));
        assert_eq!(learners.seeds, stabilizers.seeds);
    }

    fn dqn(v: &Variant) -> &agent::DqnConfig {
        match &v.config {
            AgentConfig::Dqn(c) => c,
            AgentConfig::Continuous(_) => panic!("{} is not a DQN variant", v.name),
        }
    }

    /// Writes sweep `body` (`ROOT/` stands for the repository) and loads it.
    fn load_text(name: &str, body: &str) -> Result<Sweep, RunsError> {
        let dir = std::env::temp_dir().join(format!("pushbench-sweep-unit-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("sweep.toml");
        std::fs::write(&f, body.replace("ROOT/", &format!("{}/", root().display()))).unwrap();
        Sweep::load(&f)
    }

    /// A one-axis sweep on configs/td3.toml with the axis values `values`.
    fn td3_sweep(name: &str, values: &str) -> Result<Sweep, RunsError> {
        load_text(
            name,
            &format!(
                "name = \"t\"\nbase_config = \"ROOT/configs/td3.toml\"\npanel = \"ROOT/panels/smoke.toml\"\n\
                 seeds = [0]\n[[axis]]\nname = \"a\"\nvalue = [{values}]\n"
            ),
        )
    }

    /// The issue-13 table: five learners, each on its own action set, 5 seeds each; the two DQN
    /// variants have equal configs and differ only in their set, so both run.
    #[test]
    fn the_learners_sweep_is_five_learners_on_their_own_sets() {
        let r = root();
        let text = std::fs::read_to_string(r.join("sweeps/learners.toml"))
            .unwrap()
            .replace("\"configs/", "\"ROOT/configs/")
            .replace("\"panels/", "\"ROOT/panels/");
        let s = load_text("learners", &text).unwrap();
        let got: Vec<(&str, &str, ActionSet)> =
            s.variants.iter().map(|v| (v.name.as_str(), v.config.algorithm(), v.action_set)).collect();
        assert_eq!(
            got,
            [
                ("learner-dqn-planar-9", "dqn", ActionSet::Planar9),
                ("learner-dqn-planar-5", "dqn", ActionSet::Planar5),
                ("learner-ddpg", "ddpg", ActionSet::PlanarBox),
                ("learner-td3", "td3", ActionSet::PlanarBox),
                ("learner-sac", "sac", ActionSet::PlanarBox),
            ]
        );
        assert_eq!(s.seeds, [0, 1, 2, 3, 4]);
        assert_eq!(s.cells().len(), 25);
        assert!(s.same_as.is_empty(), "{:?}", s.same_as);
        assert_eq!(s.variants[0].config, s.variants[1].config, "one DQN config, on two sets");
        assert_eq!(s.baseline.as_deref(), Some("learner-dqn-planar-9"));
        for v in &s.variants {
            assert_eq!(v.config.total_timesteps(), 300_000, "{}", v.name);
            assert!(s.labels.contains_key(&v.name), "{} has no readable label", v.name);
            match &v.config {
                AgentConfig::Dqn(c) => assert_eq!(c.collector, agent::Collector::Sequential, "{}", v.name),
                AgentConfig::Continuous(c) => assert_eq!(c.train_freq, 4, "{}", v.name),
            }
        }
        let labels: Vec<&str> = s.variants.iter().map(|v| s.labels[&v.name].as_str()).collect();
        assert_eq!(labels, ["DQN planar-9", "DQN planar-5", "DDPG", "TD3", "SAC"]);
    }

    /// A patch table merges into the base's table: the base's other keys stay.
    #[test]
    fn a_nested_patch_keeps_the_base_tables_other_keys() {
        let s =
            td3_sweep("nested", "{ label = \"one\", patch = { td3 = { twin_critics = false } } }").unwrap();
        let AgentConfig::Continuous(mut expected) =
            AgentConfig::from_toml_file(&root().join("configs/td3.toml")).unwrap()
        else {
            panic!("configs/td3.toml is TD3")
        };
        let td3 = expected.td3.as_mut().unwrap();
        assert!(td3.twin_critics, "the base has twin critics on, so the patch changes something");
        td3.twin_critics = false;
        assert_eq!(s.variants[0].config, AgentConfig::Continuous(expected));
    }

    /// A patch table with a `kind` key is a tagged choice: it replaces the base's table whole.
    #[test]
    fn a_patch_table_with_a_kind_replaces_the_base_table() {
        let mut base: toml::Table =
            toml::from_str("[target]\nkind = \"hard\"\nperiod = 1000\n[td3]\na = 1\nb = 2\n").unwrap();
        let patch: toml::Table =
            toml::from_str("target = { kind = \"polyak\", tau = 0.005 }\ntd3 = { b = 3 }").unwrap();
        apply_patch(&mut base, &patch);
        let want: toml::Table =
            toml::from_str("[target]\nkind = \"polyak\"\ntau = 0.005\n[td3]\na = 1\nb = 3\n").unwrap();
        assert_eq!(base, want);
        // Through a sweep: the polyak target of a DQN variant carries no hard-target period.
        let s = load_with(
            "kind",
            "[[axis]]\nname = \"target\"\nvalue = [{ label = \"polyak\", patch = { target = { kind = \"polyak\", tau = 0.01 } } }]",
        )
        .unwrap();
        let text = s.variants[0].config.to_toml_string().unwrap();
        let written: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(written["target"].as_table().unwrap().get("period"), None, "{text}");
    }

    #[test]
    fn a_dqn_key_on_a_td3_variant_is_an_error_naming_variant_and_key() {
        let e = td3_sweep("dqn-key", "{ label = \"td3\", patch = { double_q = true } }").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("variant a-td3") && e.contains("double_q"), "{e}");
        let e = td3_sweep("dqn-table", "{ label = \"td3\", patch = { target = { kind = \"hard\" } } }")
            .unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("variant a-td3") && e.contains("target"), "{e}");
    }

    #[test]
    fn a_learner_on_the_wrong_kind_of_set_is_refused_naming_variant_learner_and_set() {
        let e = td3_sweep("td3-planar-9", "{ label = \"td3\", action_set = \"planar-9\" }").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("variant a-td3") && e.contains("td3") && e.contains("planar-9"), "{e}");
        // The sweep-wide set applies where the axis value names none; the axis value's wins.
        let e = load_with("dqn-box", "action_set = \"planar-box\"").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(
            e.contains("variant replay-on_double-off") && e.contains("dqn") && e.contains("planar-box"),
            "{e}"
        );
        let s = load_with("dqn-5", "action_set = \"planar-5\"").unwrap();
        assert!(s.variants.iter().all(|v| v.action_set == ActionSet::Planar5));
    }

    /// An axis value's base config replaces the sweep's for its variant, and the sweep-wide
    /// patch still applies; two axes both naming one are refused.
    #[test]
    fn an_axis_value_s_base_config_is_its_variant_s() {
        let body = "name = \"t\"\nbase_config = \"ROOT/configs/dqn.toml\"\npanel = \"ROOT/panels/smoke.toml\"\n\
                    seeds = [0]\npatch = { gamma = 0.9 }\n[[axis]]\nname = \"l\"\nvalue = [{ label = \"dqn\" }, \
                    { label = \"sac\", base_config = \"ROOT/configs/sac.toml\" }]\n";
        let s = load_text("axis-base", body).unwrap();
        let got: Vec<(&str, ActionSet)> =
            s.variants.iter().map(|v| (v.config.algorithm(), v.action_set)).collect();
        assert_eq!(got, [("dqn", ActionSet::Planar9), ("sac", ActionSet::PlanarBox)]);
        let AgentConfig::Continuous(sac) = &s.variants[1].config else { panic!() };
        assert_eq!(sac.gamma, 0.9);
        let two = format!(
            "{body}[[axis]]\nname = \"m\"\nvalue = [{{ label = \"td3\", base_config = \"ROOT/configs/td3.toml\" }}]\n"
        );
        let e = crate::error_chain(&load_text("two-bases", &two).unwrap_err());
        assert!(e.contains("axes 'l' and 'm' both set base_config"), "{e}");
    }

    /// Variants that train the same weights run once: the grid keeps the first, says which it
    /// stands for, and a label or baseline naming a variant that is not in the grid is refused.
    #[test]
    fn variants_with_the_same_effective_config_run_once() {
        let s = load_with(
            "merge",
            "[[axis]]\nname = \"target\"\nvalue = [{ label = \"none\", patch = { target = { kind = \"none\" } } }]",
        )
        .unwrap();
        // replay on/off × double off/on, all without a target: double-Q is plain DQN there.
        assert_eq!(names(&s), ["target-none_replay-on_double-off", "target-none_replay-off_double-off"]);
        assert_eq!(s.same_as["target-none_replay-on_double-off"], ["target-none_replay-on_double-on"]);
        assert_eq!(s.same_as["target-none_replay-off_double-off"], ["target-none_replay-off_double-on"]);
        assert_eq!(s.cells().len(), 2);
        let err = load_with("bad-label", "labels = { \"replay-on_double-of\" = \"DQN\" }").unwrap_err();
        assert!(crate::error_chain(&err).contains("`replay-on_double-of` is not a variant"), "{err}");
    }

    #[test]
    fn bad_exclusions_are_errors_naming_axis_and_label() {
        for (extra, needle) in [
            ("exclude = [{ replai = \"off\" }]", "axis 'replai'"),
            ("exclude = [{ replay = \"of\" }]", "no value labelled 'of'"),
            ("exclude = [{}]", "exclude[0] is empty"),
            ("baseline = \"replay-of_double-off\"", "baseline `replay-of_double-off` is not a variant"),
            ("exclude = [{ replay = \"off\" }, { replay = \"on\" }]", "drops every variant"),
        ] {
            let e = crate::error_chain(&load_with("bad", extra).unwrap_err());
            assert!(e.contains(needle) && e.contains("sweep.toml"), "{extra}: {e}");
        }
    }
}
