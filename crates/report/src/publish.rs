//! Published evidence: the files a reader needs to check a row, copied next to the report.
//!
//! Why: a published table that cites `sweeps/out/…` cites files its readers do not have (that
//! folder is git-ignored). `pushbench report --publish` copies, for every run, its
//! `run.json`, `cell.json`, config, `status.json`, the learning curve (the `eval/` lines of
//! `metrics.jsonl`), the final checkpoint's sidecar (its sha256, step, config and versions) and
//! the evaluation's `metrics.json`/`metrics.md`/`status.json` into `OUT/runs/VARIANT/seed-N/`,
//! and the report then cites those copies. They are small (kilobytes per run; no weights, no
//! audit logs), and they are run directories in their own right: `pushbench report
//! OUT/runs --out X` rebuilds the same table from them.

use std::path::{Path, PathBuf};

use crate::{ReportError, RunRecord};

/// Files copied verbatim when they exist, relative to the run directory.
const VERBATIM: [&str; 9] = [
    rundir::RUN_FILE,
    rundir::CELL_FILE,
    rundir::CELL_CPU_FILE,
    rundir::CONFIG_FILE,
    "cell-config.toml",
    rundir::STATUS_FILE,
    "eval/metrics.json",
    "eval/metrics.md",
    "eval/status.json",
];

/// Copies every run's evidence under `out/runs/` and returns the records pointing at the
/// copies (directories relative to `out`, as the report then cites them).
pub fn publish_evidence(records: &[RunRecord], out: &Path) -> Result<Vec<RunRecord>, ReportError> {
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportError::Write { path, source }
    };
    let mut published = Vec::with_capacity(records.len());
    for r in records {
        let rel = PathBuf::from("runs").join(&r.variant).join(match r.seed {
            Some(s) => format!("seed-{s}"),
            None => "run".into(),
        });
        let dest = out.join(&rel);
        std::fs::create_dir_all(dest.join(rundir::EVAL_DIR)).map_err(write_err(&dest))?;
        for name in VERBATIM {
            let from = r.dir.join(name);
            if from.is_file() {
                copy(&from, &dest.join(name))?;
            }
        }
        // The learning curve: the `eval/` lines of metrics.jsonl (training losses stay behind).
        let metrics = r.dir.join(rundir::METRICS_FILE);
        if let Ok(text) = std::fs::read_to_string(&metrics) {
            let curve: String =
                text.lines().filter(|l| l.contains("\"eval/")).map(|l| format!("{l}\n")).collect();
            let to = dest.join(rundir::METRICS_FILE);
            rundir::write_atomic(&to, curve.as_bytes())?;
        }
        // The final checkpoint's sidecar: sha256, step, config, versions (not the weights).
        let latest_rel = format!("{}/{}", rundir::CHECKPOINTS_DIR, rundir::LATEST_FILE);
        if let Ok(Some(latest)) = rundir::read_json::<rundir::LatestCheckpoint>(&r.dir.join(&latest_rel)) {
            let sidecar = Path::new(&latest.file).with_extension("json");
            let from = r.dir.join(rundir::CHECKPOINTS_DIR).join(&sidecar);
            if from.is_file() {
                let dir = dest.join(rundir::CHECKPOINTS_DIR);
                std::fs::create_dir_all(&dir).map_err(write_err(&dir))?;
                copy(&from, &dir.join(&sidecar))?;
                copy(&r.dir.join(&latest_rel), &dest.join(&latest_rel))?;
            }
        }
        published.push(RunRecord { dir: rel, ..r.clone() });
    }
    Ok(published)
}

/// Copies `from` to `to` with `rundir::write_atomic`: a copy cut short never passes for the
/// evidence it copies.
fn copy(from: &Path, to: &Path) -> Result<(), ReportError> {
    let bytes = std::fs::read(from).map_err(|source| ReportError::Io { path: from.to_path_buf(), source })?;
    Ok(rundir::write_atomic(to, &bytes)?)
}
