//! `pushbench sweep`: ablation grids. A sweep is a list of independent cells (variant × seed);
//! a cell is a pure function of its config and seed — train, then evaluate on the panel — and
//! writes a self-describing run directory `OUT/cells/VARIANT/seed-N/` with a `cell.json`.
//!
//! Execution: locally, cells run as child processes (`pushbench sweep-cell`), as many at once
//! as `--jobs`; a crash costs one cell, re-running skips finished cells and resumes interrupted
//! ones. With `--slurm` the same cells are submitted as one job array (each array task runs the
//! cell `SLURM_ARRAY_TASK_ID`); running the same command after the array finished merges.
//! Merging is only reading the cells: the table comes from `pushbench report`'s code.
//!
//! Concurrency: the sweep holds `OUT/.sweep.lock` while it runs cells and each cell holds its
//! own `.lock`, so two sweeps on one directory never run (or write) the same cell twice.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};

use agent::DqnConfig;
use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Deserialize;

use crate::rundir;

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
    #[serde(default)]
    axis: Vec<Axis>,
    /// Combinations left out of the product: a variant is dropped when it matches every
    /// `axis = "label"` pair of one entry (a fractional design, e.g. one replay-off variant).
    #[serde(default)]
    exclude: Vec<BTreeMap<String, String>>,
    /// Variant the table's probability of improvement compares against (default: the first).
    baseline: Option<String>,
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
    #[serde(default)]
    patch: toml::Table,
}

/// A loaded, validated sweep: every cell's config has been built and checked.
#[derive(Debug)]
pub struct Sweep {
    /// Sweep name.
    pub name: String,
    /// Panel to evaluate every cell on.
    pub panel: PathBuf,
    /// (variant name, full config) in grid order.
    pub variants: Vec<(String, DqnConfig)>,
    /// Seeds, each run for every variant.
    pub seeds: Vec<u64>,
    /// The sweep file's baseline variant, if it names one.
    pub baseline: Option<String>,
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

pub use ::rundir::CellStatus;

impl Sweep {
    /// Reads and validates a sweep file (every cell config is built and validated here).
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading sweep {}", path.display()))?;
        let file: SweepFile =
            toml::from_str(&text).with_context(|| format!("parsing sweep {}", path.display()))?;
        let ctx = |what: String| format!("sweep {}: {what}", path.display());
        if file.seeds.is_empty() {
            bail!(ctx("field `seeds` is empty".into()));
        }
        let base_text = std::fs::read_to_string(&file.base_config)
            .with_context(|| ctx(format!("reading base_config {}", file.base_config.display())))?;
        let base: toml::Table = toml::from_str(&base_text)
            .with_context(|| ctx(format!("parsing {}", file.base_config.display())))?;
        if !file.panel.is_file() {
            bail!(ctx(format!("panel {} does not exist", file.panel.display())));
        }
        eval::Panel::load(&file.panel).with_context(|| ctx("loading its panel".into()))?;
        // Cartesian product of axis values, first axis slowest.
        let mut combos: Vec<Vec<&AxisValue>> = vec![vec![]];
        for axis in &file.axis {
            if axis.value.is_empty() {
                bail!(ctx(format!("axis '{}' has no values", axis.name)));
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
                bail!(ctx(format!("exclude[{i}] is empty (it would drop every variant)")));
            }
            for (axis_name, label) in rule {
                let Some(axis) = file.axis.iter().find(|a| &a.name == axis_name) else {
                    bail!(ctx(format!(
                        "exclude[{i}] names axis '{axis_name}', which the sweep does not have"
                    )));
                };
                if !axis.value.iter().any(|v| &v.label == label) {
                    bail!(ctx(format!("exclude[{i}]: axis '{axis_name}' has no value labelled '{label}'")));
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
            bail!(ctx("`exclude` drops every variant".into()));
        }
        let mut variants = Vec::new();
        for combo in combos {
            let mut table = base.clone();
            let mut name_parts = Vec::new();
            for (axis, value) in file.axis.iter().zip(&combo) {
                name_parts.push(format!("{}-{}", axis.name, value.label));
                for (k, v) in &value.patch {
                    table.insert(k.clone(), v.clone());
                }
            }
            if let Some(t) = file.total_timesteps {
                table.insert("total_timesteps".into(), toml::Value::Integer(t as i64));
            }
            let name = if name_parts.is_empty() { "base".to_string() } else { name_parts.join("_") };
            let text = toml::to_string(&table)?;
            let config = DqnConfig::from_toml_str(&text).with_context(|| ctx(format!("variant {name}")))?;
            variants.push((name, config));
        }
        if let Some(b) = &file.baseline
            && !variants.iter().any(|(n, _)| n == b)
        {
            let names: Vec<&str> = variants.iter().map(|(n, _)| n.as_str()).collect();
            bail!(ctx(format!("baseline `{b}` is not a variant (variants: {})", names.join(", "))));
        }
        Ok(Self {
            name: file.name,
            panel: file.panel,
            variants,
            seeds: file.seeds,
            baseline: file.baseline,
            eval_every: file.eval_every.unwrap_or(25_000),
            eval_seeds: file.eval_seeds.unwrap_or(50),
            checkpoint_every: file.checkpoint_every.unwrap_or(25_000),
        })
    }

    /// Every cell, variant-major.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for (variant, _) in &self.variants {
            for &seed in &self.seeds {
                out.push(Cell { index: out.len(), variant: variant.clone(), seed });
            }
        }
        out
    }

    fn cell_dir(out: &Path, c: &Cell) -> PathBuf {
        out.join("cells").join(&c.variant).join(format!("seed-{}", c.seed))
    }
}

fn read_status(dir: &Path) -> Option<CellStatus> {
    ::rundir::read_cell(dir).ok().flatten()
}

fn write_cell(dir: &Path, sweep: &Sweep, c: &Cell, state: &str, error: Option<String>) -> Result<()> {
    let s = CellStatus {
        sweep: sweep.name.clone(),
        variant: c.variant.clone(),
        seed: c.seed,
        state: state.into(),
        error,
    };
    Ok(::rundir::write_cell(dir, &s)?)
}

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Sweep grid (TOML), e.g. sweeps/stabilizers.toml.
    pub sweep: PathBuf,
    /// Output directory: cells/VARIANT/seed-N/ and report/.
    #[arg(long)]
    pub out: PathBuf,
    /// Cells run at once locally (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Submit the unfinished cells to Slurm as one job array instead of running them here;
    /// when every cell is finished, merge instead.
    #[arg(long)]
    pub slurm: bool,
    /// Extra argument passed to sbatch (repeatable), e.g. --sbatch-arg=--partition=gpu.
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// Baseline variant for probability of improvement (default: the sweep file's `baseline`,
    /// else its first variant).
    #[arg(long)]
    pub baseline: Option<String>,
}

#[derive(Args, Debug)]
pub struct SweepCellArgs {
    /// Sweep grid (TOML).
    pub sweep: PathBuf,
    /// The sweep's output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Cell index in grid order (Slurm: $SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    pub index: Option<usize>,
}

/// Runs one cell in this process: train (or resume), evaluate, mark complete or failed.
pub fn run_cell(args: &SweepCellArgs, interrupted: &'static AtomicBool) -> Result<()> {
    let sweep = Sweep::load(&args.sweep)?;
    let index = match args.index {
        Some(i) => i,
        None => std::env::var("SLURM_ARRAY_TASK_ID")
            .context("--index not given and SLURM_ARRAY_TASK_ID not set")?
            .parse()
            .context("SLURM_ARRAY_TASK_ID is not a number")?,
    };
    let cells = sweep.cells();
    let cell = cells
        .get(index)
        .with_context(|| format!("cell index {index} out of range (sweep has {})", cells.len()))?;
    let dir = Sweep::cell_dir(&args.out, cell);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let lock = File::create(dir.join(".lock"))?;
    if lock.try_lock().is_err() {
        bail!("cell {} ({} seed {}) is being run by another process", index, cell.variant, cell.seed);
    }
    if read_status(&dir).is_some_and(|s| s.state == "complete") {
        eprintln!("cell {index} ({} seed {}) is already complete", cell.variant, cell.seed);
        return Ok(());
    }
    write_cell(&dir, &sweep, cell, "running", None)?;
    let result = (|| -> Result<()> {
        let config = &sweep.variants.iter().find(|(n, _)| *n == cell.variant).expect("variant of a cell").1;
        let config_path = dir.join("cell-config.toml");
        rundir::write_atomic(&config_path, config.to_toml_string()?.as_bytes())?;
        if !rundir::is_complete(&dir) {
            let opts = runs::TrainOptions {
                eval_every: sweep.eval_every,
                eval_seeds: sweep.eval_seeds,
                checkpoint_every: sweep.checkpoint_every,
                ..runs::TrainOptions::default()
            };
            let target = runs::TrainTarget::new_or_resume(&dir, &config_path, cell.seed);
            runs::train(&target, &opts, &mut crate::progress::Bars::default(), interrupted)?;
        }
        let opts =
            runs::EvalOptions { threads: 1, ..runs::EvalOptions::new(&sweep.panel, &dir.join("eval")) };
        crate::evalcmd::evaluate(&runs::PolicySpec::Checkpoint(dir.clone()), &opts, interrupted)?;
        Ok(())
    })();
    match result {
        Ok(()) => write_cell(&dir, &sweep, cell, "complete", None),
        Err(e) if interrupted.load(Ordering::SeqCst) => {
            // Leave it `running`-free for the next attempt: resumable, not failed.
            let _ = std::fs::remove_file(dir.join("cell.json"));
            Err(e)
        }
        Err(e) => {
            write_cell(&dir, &sweep, cell, "failed", Some(format!("{e:#}")))?;
            Err(e)
        }
    }
}

/// Runs (or submits, or merges) a sweep.
pub fn run(args: &SweepArgs, interrupted: &'static AtomicBool) -> Result<()> {
    let sweep = Sweep::load(&args.sweep)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let lock = File::create(args.out.join(".sweep.lock"))?;
    if lock.try_lock().is_err() {
        bail!(
            "another sweep is running in {} (it holds .sweep.lock); refusing to run a second one",
            args.out.display()
        );
    }
    let cells = sweep.cells();
    let todo: Vec<&Cell> = cells
        .iter()
        .filter(|c| read_status(&Sweep::cell_dir(&args.out, c)).is_none_or(|s| s.state != "complete"))
        .collect();
    eprintln!(
        "sweep {}: {} variants × {} seeds = {} cells, {} finished, {} to run",
        sweep.name,
        sweep.variants.len(),
        sweep.seeds.len(),
        cells.len(),
        cells.len() - todo.len(),
        todo.len()
    );
    if args.slurm && !todo.is_empty() {
        drop(lock);
        return submit_slurm(&sweep, args, &todo);
    }
    let failed = if todo.is_empty() { 0 } else { run_local(&sweep, args, &todo, interrupted)? };
    drop(lock);
    merge(&sweep, args)?;
    if failed > 0 {
        bail!(
            "{failed} cell(s) failed; see their cell.json and log.txt; re-run the same command to retry them"
        );
    }
    Ok(())
}

fn run_local(sweep: &Sweep, args: &SweepArgs, todo: &[&Cell], interrupted: &AtomicBool) -> Result<usize> {
    let jobs = args.jobs.unwrap_or_else(crate::gemm_threads::cores).max(1);
    let exe = std::env::current_exe()?;
    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} cells  {msg}").expect("template"),
    );
    let mut queue: std::collections::VecDeque<&Cell> = todo.iter().copied().collect();
    let mut running: BTreeMap<usize, (std::process::Child, &Cell)> = BTreeMap::new();
    let (mut done, mut failed) = (0usize, 0usize);
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < jobs && !interrupted.load(Ordering::SeqCst) {
            let Some(c) = queue.pop_front() else { break };
            let dir = Sweep::cell_dir(&args.out, c);
            std::fs::create_dir_all(&dir)?;
            let log = File::create(dir.join("log.txt"))?;
            let child = Command::new(&exe)
                .arg("sweep-cell")
                .arg(&args.sweep)
                .arg("--out")
                .arg(&args.out)
                .arg("--index")
                .arg(c.index.to_string())
                .stdout(Stdio::from(log.try_clone()?))
                .stderr(Stdio::from(log))
                .spawn()
                .context("starting a sweep cell")?;
            running.insert(c.index, (child, c));
        }
        if interrupted.load(Ordering::SeqCst) && running.is_empty() {
            bail!("sweep interrupted; finished cells are kept, re-run the same command to continue");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        let finished: Vec<usize> = running
            .iter_mut()
            .filter_map(|(i, (child, _))| child.try_wait().ok().flatten().map(|_| *i))
            .collect();
        for i in finished {
            let (mut child, c) = running.remove(&i).expect("present");
            let ok = child.wait()?.success();
            done += 1;
            if !ok {
                failed += 1;
                let dir = Sweep::cell_dir(&args.out, c);
                if read_status(&dir).is_none_or(|s| s.state != "failed")
                    && !interrupted.load(Ordering::SeqCst)
                {
                    // The process died without recording why (killed, crashed): record it.
                    write_cell(
                        &dir,
                        sweep,
                        c,
                        "failed",
                        Some("the cell's process exited abnormally; see log.txt".into()),
                    )?;
                }
                bar.println(format!(
                    "cell {} ({} seed {}) FAILED: see {}",
                    c.index,
                    c.variant,
                    c.seed,
                    dir.join("log.txt").display()
                ));
            }
            bar.set_position(done as u64);
            bar.set_message(format!("{} running · {failed} failed", running.len()));
        }
    }
    bar.finish_and_clear();
    eprintln!("sweep {}: {done} cells run, {failed} failed", sweep.name);
    Ok(failed)
}

fn submit_slurm(sweep: &Sweep, args: &SweepArgs, todo: &[&Cell]) -> Result<()> {
    let out = std::path::absolute(&args.out)?;
    let slurm_dir = out.join("slurm");
    std::fs::create_dir_all(&slurm_dir)?;
    let exe = std::env::current_exe()?;
    let sweep_file = std::path::absolute(&args.sweep)?;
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
    let cwd = std::env::current_dir()?;
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(format!("--array={}", indices.join(",")))
        .arg(format!("--chdir={}", cwd.display()))
        .args(&args.sbatch_args)
        .arg(&script)
        .output()
        .context("running sbatch (is Slurm installed and SLURM_CONF set?)")?;
    if !o.status.success() {
        bail!("sbatch failed: {}", String::from_utf8_lossy(&o.stderr).trim());
    }
    let job = String::from_utf8_lossy(&o.stdout).trim().to_string();
    rundir::write_atomic(&slurm_dir.join("job.txt"), format!("{job}\n").as_bytes())?;
    println!(
        "submitted job array {job} ({} cells); when it has finished, run the same command again to merge",
        todo.len()
    );
    Ok(())
}

fn merge(sweep: &Sweep, args: &SweepArgs) -> Result<()> {
    let baseline = args
        .baseline
        .clone()
        .or_else(|| sweep.baseline.clone())
        .or_else(|| sweep.variants.first().map(|(n, _)| n.clone()));
    let reference = scripted_reference(sweep, &args.out)?;
    crate::reportcmd::report(
        &[args.out.join("cells"), reference],
        &args.out.join("report"),
        baseline.as_deref(),
    )
}

/// The scripted reference policy evaluated on the sweep's panel, as a run directory the report
/// reads like any other (variant `scripted`): the reference row of every table.
fn scripted_reference(sweep: &Sweep, out: &Path) -> Result<PathBuf> {
    let dir = out.join("reference").join("scripted");
    if rundir::is_complete(&dir) {
        return Ok(dir);
    }
    std::fs::create_dir_all(&dir)?;
    let never = AtomicBool::new(false);
    let opts = runs::EvalOptions::new(&sweep.panel, &dir.join("eval"));
    crate::evalcmd::evaluate(&runs::PolicySpec::Scripted, &opts, &never)?;
    let run = serde_json::json!({
        "format": "pushbench-run-v1", "spec_version": task::SPEC_VERSION, "mujoco_version": sim::MUJOCO_VERSION,
        "commit": rundir::git_commit(), "seed": 0, "action_set": "planar-9", "config_source": "scripted",
    });
    rundir::write_atomic(&dir.join("run.json"), serde_json::to_string_pretty(&run)?.as_bytes())?;
    rundir::write_atomic(&dir.join("metrics.jsonl"), b"")?;
    rundir::write_status(&dir, "complete", 0, 0)?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
    }

    /// Writes a sweep with replay × double axes (base config and panel from the repo) and `extra`.
    fn load_with(name: &str, extra: &str) -> Result<Sweep> {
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
        s.variants.iter().map(|(n, _)| n.as_str()).collect()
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
        let (_, off) = &pruned.variants[2];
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
        let loaded: Vec<(String, Result<Sweep>)> = std::fs::read_dir(r.join("sweeps"))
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
            let sweep = sweep.as_ref().unwrap_or_else(|e| panic!("{path}: {e:#}"));
            if path.ends_with("stabilizers.toml") {
                assert_eq!(sweep.seeds, [0, 1, 2, 3, 4]);
                let names = names(sweep);
                assert_eq!(names.len(), 7, "{names:?}");
                assert_eq!(names.iter().filter(|n| n.starts_with("replay-on")).count(), 6);
                assert!(names.contains(&"replay-off_target-hard_double-off"));
                assert_eq!(sweep.baseline.as_deref(), Some("replay-on_target-hard_double-off"));
            }
        }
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
            let e = format!("{:#}", load_with("bad", extra).unwrap_err());
            assert!(e.contains(needle) && e.contains("sweep.toml"), "{extra}: {e}");
        }
    }
}
