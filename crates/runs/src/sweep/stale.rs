//! Whether a cell on disk is what the grid now asks for.
//!
//! A finished cell is reused, and an interrupted one resumed, only when it is the same thing the
//! grid would train now: an edited sweep file (a patch, a base config, the panel) must never
//! publish the old cell's numbers under the new grid's name. A cell's identity is its effective
//! config ([`AgentConfig::effective`], so settings that cannot change training do not make it
//! stale), its action set, seed, the scene it trained on and the panel it was evaluated on,
//! read from the cell's own files (`config.toml`, `run.json`, `eval/metrics.json`), not from
//! anything the sweep wrote about it. `OUT/grid.json` records what the grid asked for when the
//! sweep last ran, and each cell's `cell.json` its identity, so that the report can list stale
//! cells from the directory alone.

use crate::AgentConfigExt;
use std::path::{Path, PathBuf};

use rundir::Identity;

use super::spec::{Sweep, Variant};
use crate::error::StaleCell;
use crate::error::io;
use crate::{AgentConfig, RunsError};

/// What every cell of a grid shares: the panel's hash and the scene's.
#[derive(Debug)]
pub(super) struct GridContext {
    panel_hash: String,
    scene_sha256: String,
}

impl GridContext {
    pub(super) fn new(sweep: &Sweep) -> Result<Self, RunsError> {
        let panel = eval::Panel::load(&sweep.panel)?;
        let scene = crate::scene_record(&crate::TrainOptions::default().scene)?;
        Ok(Self { panel_hash: panel.hash, scene_sha256: scene.sha256 })
    }

    /// The identity every cell of `variant` must have.
    pub(super) fn wanted(&self, variant: &Variant) -> Result<Identity, RunsError> {
        let mut id = config_identity(&variant.config)?;
        id.insert("action_set".into(), variant.action_set.name().into());
        id.insert("panel_hash".into(), self.panel_hash.clone());
        id.insert("scene_sha256".into(), self.scene_sha256.clone());
        Ok(id)
    }

    /// `OUT/grid.json` for `sweep`.
    pub(super) fn grid(&self, sweep: &Sweep, file: &Path) -> Result<rundir::SweepGrid, RunsError> {
        let variants = sweep
            .variants
            .iter()
            .map(|v| Ok(rundir::GridVariant { name: v.name.clone(), identity: self.wanted(v)? }))
            .collect::<Result<_, RunsError>>()?;
        Ok(rundir::SweepGrid {
            format: rundir::GRID_FORMAT.into(),
            sweep: sweep.name.clone(),
            file: file.display().to_string(),
            seeds: sweep.seeds.clone(),
            variants,
        })
    }
}

/// Every key of the effective config, dotted (`lr`, `replay.capacity`), its value as TOML text.
fn config_identity(config: &AgentConfig) -> Result<Identity, RunsError> {
    let text = config.effective().to_toml_string()?;
    let table: toml::Table =
        text.parse().map_err(|e: toml::de::Error| agent::AgentError::ConfigParse(e.to_string()))?;
    let mut out = Identity::new();
    flatten("", &table, &mut out);
    Ok(out)
}

fn flatten(prefix: &str, table: &toml::Table, out: &mut Identity) {
    for (key, value) in table {
        let key = format!("{prefix}{key}");
        match value {
            toml::Value::Table(t) => flatten(&format!("{key}."), t, out),
            v => {
                out.insert(key, v.to_string());
            }
        }
    }
}

/// What the cell in `dir` was trained (and, when evaluated, evaluated) as, from its own files:
/// `Ok(None)` when nothing was trained there yet (no `run.json`). A file that cannot be read
/// or parsed is an `Err` naming it.
pub(super) fn recorded(dir: &Path) -> Result<Option<(u64, Identity)>, RunsError> {
    if !dir.join(rundir::RUN_FILE).is_file() {
        return Ok(None);
    }
    let meta = rundir::RunMeta::read(dir)?;
    let config = AgentConfig::from_toml_file(&dir.join(rundir::CONFIG_FILE))?;
    let mut id = config_identity(&config)?;
    id.insert("action_set".into(), meta.action_set.clone());
    if let Some(scene) = &meta.scene {
        id.insert("scene_sha256".into(), scene.sha256.clone());
    }
    let metrics = dir.join(rundir::EVAL_DIR).join(rundir::EVAL_METRICS_FILE);
    if rundir::is_complete(&dir.join(rundir::EVAL_DIR))
        && let Some(m) = rundir::read_json::<serde_json::Value>(&metrics)?
        && let Some(hash) = m.get("panel_hash").and_then(|h| h.as_str())
    {
        id.insert("panel_hash".into(), hash.to_string());
    }
    Ok(Some((meta.seed, id)))
}

/// Why the cell in `dir` (variant `variant`, seed `seed`) is not what `wanted` describes; empty
/// when it is, or when nothing was trained there yet. A cell not yet evaluated is compared
/// without the panel (it will be evaluated on the grid's); an unreadable cell is stale, saying
/// why.
pub(super) fn reasons(dir: &Path, seed: u64, wanted: &Identity) -> Vec<String> {
    match recorded(dir) {
        Ok(None) => Vec::new(),
        Ok(Some((run_seed, have))) => {
            let mut wanted = wanted.clone();
            for key in ["panel_hash", "scene_sha256"] {
                if !have.contains_key(key) {
                    wanted.remove(key);
                }
            }
            let mut out = Vec::new();
            if run_seed != seed {
                out.push(format!("seed: {run_seed} in the cell, {seed} in the grid"));
            }
            out.extend(rundir::differences(&have, &wanted).iter().map(|d| d.describe("cell", "grid")));
            out
        }
        Err(e) => vec![format!("unreadable: {}", crate::error_chain(&e))],
    }
}

/// Every cell directory under `OUT/cells/` that is not what `sweep` asks for: a variant or
/// seed the grid does not have, or a cell whose identity differs from its variant's.
pub(super) fn stale_cells(sweep: &Sweep, out: &Path, ctx: &GridContext) -> Result<Vec<StaleCell>, RunsError> {
    let cells = out.join("cells");
    let mut stale = Vec::new();
    for (variant_dir, variant_name) in sorted_dirs(&cells)? {
        let variant = sweep.variants.iter().find(|v| v.name == variant_name);
        let wanted = variant.map(|v| ctx.wanted(v)).transpose()?;
        for (dir, name) in sorted_dirs(&variant_dir)? {
            let Some(seed) = name.strip_prefix("seed-").and_then(|s| s.parse::<u64>().ok()) else { continue };
            let reasons = match &wanted {
                None => vec![format!("variant {variant_name} is not in the grid")],
                Some(_) if !sweep.seeds.contains(&seed) => {
                    vec![format!("seed {seed} is not among the grid's seeds")]
                }
                Some(w) => reasons(&dir, seed, w),
            };
            if !reasons.is_empty() {
                stale.push(StaleCell { dir, reasons });
            }
        }
    }
    Ok(stale)
}

/// The subdirectories of `dir` with their names, sorted (none when `dir` does not exist).
fn sorted_dirs(dir: &Path) -> Result<Vec<(PathBuf, String)>, RunsError> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io("listing", dir))? {
        let p = e.map_err(io("listing", dir))?.path();
        if p.is_dir()
            && let Some(name) = p.file_name().and_then(|n| n.to_str())
        {
            out.push((p.clone(), name.to_string()));
        }
    }
    out.sort();
    Ok(out)
}

/// Moves each stale cell to `OUT/stale-TIMESTAMP/cells/VARIANT/seed-N` (outside `cells/`, so
/// neither the sweep nor the report reads it again) and returns that folder. A cell another
/// process holds (its `.lock`) is refused, not moved.
pub(super) fn move_aside(out: &Path, stale: &[StaleCell]) -> Result<PathBuf, RunsError> {
    let cells = out.join("cells");
    let dest = out.join(format!("stale-{}", utc_timestamp(std::time::SystemTime::now())));
    for cell in stale {
        let lock_path = cell.dir.join(".lock");
        if lock_path.exists() {
            let lock = std::fs::File::open(&lock_path).map_err(io("opening", &lock_path))?;
            if lock.try_lock().is_err() {
                return Err(RunsError::CellDirBusy { dir: cell.dir.clone() });
            }
        }
        let rel = cell.dir.strip_prefix(&cells).unwrap_or(&cell.dir);
        let to = dest.join("cells").join(rel);
        let parent = to.parent().expect("a cell has a parent");
        std::fs::create_dir_all(parent).map_err(io("creating", parent))?;
        std::fs::rename(&cell.dir, &to).map_err(io("moving aside", &cell.dir))?;
    }
    Ok(dest)
}

/// `YYYYMMDDTHHMMSSZ` of `t`, UTC (days to civil date: the proleptic Gregorian calendar).
fn utc_timestamp(t: std::time::SystemTime) -> String {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Shifted so that a year starts on 1 March (the leap day last); 719_468 days from
    // 0000-03-01 to 1970-01-01.
    let z = days + 719_468;
    let era = z / 146_097;
    let doe = z % 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + u64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_timestamps_are_civil_dates() {
        let at = |s: u64| utc_timestamp(std::time::UNIX_EPOCH + std::time::Duration::from_secs(s));
        assert_eq!(at(0), "19700101T000000Z");
        // 2000-02-29 12:34:56 (a leap day of a century leap year), and 2026-12-19 00:30:00.
        assert_eq!(at(951_827_696), "20000229T123456Z");
        assert_eq!(at(1_797_640_200), "20261219T003000Z");
        assert_eq!(at(4_107_542_400), "21000301T000000Z", "2100 is not a leap year");
    }
}
