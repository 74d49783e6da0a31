//! Merging: the table is built from the cells' run directories alone (the report's code), with
//! the scripted reference evaluated on the sweep's panel as its reference row.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use super::options::SweepOptions;
use super::spec::Sweep;
use crate::error::io;
use crate::{Progress, RunsError};

pub(super) fn merge(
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
    let panel_hash = eval::Panel::load(&sweep.panel)?.hash;
    let metrics = dir.join(rundir::EVAL_DIR).join(rundir::EVAL_METRICS_FILE);
    let evaluated_on = rundir::read_json::<serde_json::Value>(&metrics)
        .ok()
        .flatten()
        .and_then(|m| m.get("panel_hash")?.as_str().map(String::from));
    if rundir::is_complete(&dir) && evaluated_on.as_deref() == Some(panel_hash.as_str()) {
        return Ok(dir);
    }
    std::fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
    let never = AtomicBool::new(false);
    // Derived data: a reference evaluated on another panel (the sweep file's panel changed) is
    // replaced (its files kept in eval/previous/).
    let opts = crate::EvalOptions {
        force: true,
        ..crate::EvalOptions::new(&sweep.panel, &dir.join(rundir::EVAL_DIR))
    };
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
