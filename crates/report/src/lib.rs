//! The benchmark report: reads run directories (as `pushbench train` / `eval` / `sweep` write
//! them) and turns them into tables and figures.
//!
//! ```text
//! collect(dirs) -> Vec<RunRecord>      one record per run / sweep cell, never dropped
//! build(records, baseline) -> Report   IQM table per panel × variant × condition
//! Report::write(out)                   table.md, table.csv, table.json,
//!                                      learning_curves.svg, td_quantiles.svg,
//!                                      heatmap.svg
//! contact::contact_sheet_plans(..)     which episode each sheet cell shows (the
//!                                      front end that links the renderer draws them)
//! ```
//!
//! Policy decisions:
//! - **Bad runs are kept, not dropped.** A missing required file, a status other than
//!   `complete`, an unevaluated or interrupted evaluation make the run *incomplete*; a
//!   `cell.json` that says `failed` or a file that does not parse make it *failed*, with a
//!   reason naming the file. Such runs are listed in the report and counted in every row of
//!   their variant (`n = 4 of 5 seeds (1 failed)`); only *complete* runs enter the statistics.
//! - **Panels are never mixed.** Variants are grouped by the panel hash their runs were
//!   evaluated on, one table per panel hash. A variant whose complete runs were evaluated on
//!   two different panel hashes is refused ([`ReportError::MixedPanels`], naming both hashes
//!   and the runs). Probability of improvement is only computed against a baseline on the same
//!   panel.
//! - **Determinism.** Records are sorted (variant, seed, directory); every bootstrap uses its
//!   own ChaCha8 stream seeded from a hash of what it estimates, so outputs are byte-identical
//!   for the same inputs and do not depend on the order directories were given in.

mod collect;
pub mod contact;
mod publish;
mod render;
pub mod stats;
mod svg;
mod table;

use std::path::PathBuf;

pub use collect::{
    CellInfo, CollectOptions, ConditionEval, CurvePoint, EvalMetrics, RunInfo, RunRecord, RunStatus, collect,
    collect_with,
};
pub use publish::publish_evidence;
pub use render::{csv_field, csv_record, markdown_cell};
pub use stats::{BOOTSTRAP_RESAMPLES, CONFIDENCE};
pub use table::{
    AGGREGATE_CONDITION, BOOTSTRAP_BASE_SEED, BootstrapSettings, CurveSummary, Estimate, MissingRun,
    PanelTable, Poi, REPORT_FORMAT, Report, Row, RunSummary, SeedCount, TdQuantiles, UnevaluatedVariant,
    VariantCurve, build,
};

/// What can stop a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A directory given on the command line does not exist.
    #[error("{0}: no such directory")]
    NotFound(PathBuf),
    /// A directory could not be listed.
    #[error("{path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A directory holds no run directory (no `run.json` / `cell.json`) within three levels.
    #[error("{0}: no run directories found (looked for run.json or cell.json up to three levels down)")]
    NoRuns(PathBuf),
    /// Two different directories claim the same variant and seed.
    #[error("variant `{variant}` seed {seed} appears twice: {first} and {second}")]
    DuplicateRun {
        /// Variant.
        variant: String,
        /// Seed.
        seed: u64,
        /// One directory.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// The complete runs of one variant were evaluated on different panels.
    #[error(
        "variant `{variant}` mixes panels: {hash_a} ({}) and {hash_b} ({}); re-evaluate on one panel",
        join_paths(runs_a),
        join_paths(runs_b)
    )]
    MixedPanels {
        /// Variant.
        variant: String,
        /// One panel hash.
        hash_a: String,
        /// Its runs.
        runs_a: Vec<PathBuf>,
        /// The other panel hash.
        hash_b: String,
        /// Its runs.
        runs_b: Vec<PathBuf>,
    },
    /// The complete runs of one variant differ in what made them (scene, action set, task
    /// version, MuJoCo version): they cannot be one row.
    #[error(
        "variant `{variant}` mixes runs with different {field}: {} ({}) and {} ({}); \
         a row must come from one scene, action set, task version and MuJoCo version",
        runs[0].0,
        runs[0].1.display(),
        runs[1].0,
        runs[1].1.display()
    )]
    MixedIdentity {
        /// Variant.
        variant: String,
        /// What differs.
        field: &'static str,
        /// The two values, each with a run that has it.
        runs: Box<[(String, PathBuf); 2]>,
    },
    /// Two runs on the same panel hash list different conditions.
    #[error("panel {panel_hash}: {run} has conditions [{found}] but {first} has [{expected}]")]
    InconsistentConditions {
        /// Panel hash.
        panel_hash: String,
        /// The first run seen on this panel.
        first: PathBuf,
        /// Its conditions, comma-separated.
        expected: String,
        /// The disagreeing run.
        run: PathBuf,
        /// Its conditions, comma-separated.
        found: String,
    },
    /// `--baseline` names no variant of the records.
    #[error("baseline `{name}` is not a variant of these runs (variants: {})", variants.join(", "))]
    UnknownBaseline {
        /// The name given.
        name: String,
        /// The variants there are.
        variants: Vec<String>,
    },
    /// An output file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// An output file could not be written in place (`rundir::write_atomic`; names the file).
    #[error(transparent)]
    WriteInPlace(#[from] rundir::RunDirError),
}

fn join_paths(p: &[PathBuf]) -> String {
    p.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
}
