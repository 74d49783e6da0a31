//! Contact sheets: which episodes a table's picture shows. For every table (panel), variant
//! and condition, the worst episode (lowest return) over the row's runs, found in each run's
//! evaluation audit log (`eval/audit.mcap`).
//!
//! Why here and not with the renderer: which episode stands for a row is a reporting decision,
//! made from run directories like every number in the table; the front end that links the
//! renderer (crates/cli) only draws the episodes this plan names, replayed from those logs.
//! A published report's run copies carry no audit logs, so the plan looks the logs up in the
//! runs as collected, before publishing.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::{Report, RunRecord};

/// The picture's file name for a table: `contact_sheet.png`, or with the panel name when the
/// report has several tables.
pub fn contact_sheet_file(report: &Report, panel: &crate::PanelTable) -> String {
    let same_name = report.panels.iter().filter(|p| p.panel == panel.panel).count();
    match (report.panels.len(), same_name) {
        (1, _) => "contact_sheet.png".into(),
        (_, 1) => format!("contact_sheet-{}.png", panel.panel),
        _ => format!("contact_sheet-{}-{}.png", panel.panel, short_hash(&panel.panel_hash)),
    }
}

fn short_hash(hash: &str) -> &str {
    let hex = hash.strip_prefix("sha256:").unwrap_or(hash);
    &hex[..hex.len().min(8)]
}

/// The episode a cell shows.
#[derive(Debug, Clone, PartialEq)]
pub struct SheetPick {
    /// The run's evaluation audit log.
    pub audit: PathBuf,
    /// The run's seed.
    pub run_seed: Option<u64>,
    /// The episode: id, seed, steps, return.
    pub episode: audit::EpisodeSummary,
}

/// One (variant, condition) cell of a sheet: the worst episode, or why there is none.
#[derive(Debug, Clone, PartialEq)]
pub struct SheetCell {
    /// Variant.
    pub variant: String,
    /// Condition.
    pub condition: String,
    /// The worst episode over the row's runs, or why none could be picked.
    pub pick: Result<SheetPick, String>,
}

/// One table's sheet: variants (columns) × conditions (rows).
#[derive(Debug, Clone, PartialEq)]
pub struct SheetPlan {
    /// Panel name.
    pub panel: String,
    /// Panel hash.
    pub panel_hash: String,
    /// File name inside the report folder.
    pub file: String,
    /// Variants in table order, with their display names.
    pub variants: Vec<(String, String)>,
    /// Conditions in panel order.
    pub conditions: Vec<String>,
    /// Cells, variant-major in the order above.
    pub cells: Vec<SheetCell>,
}

impl SheetPlan {
    /// The cell of `variant` under `condition`.
    pub fn cell(&self, variant: &str, condition: &str) -> Option<&SheetCell> {
        self.cells.iter().find(|c| c.variant == variant && c.condition == condition)
    }

    /// True when at least one cell has an episode to draw.
    pub fn has_picks(&self) -> bool {
        self.cells.iter().any(|c| c.pick.is_ok())
    }
}

/// The sheets of `report`'s tables. `records` are the runs as collected (their directories
/// hold the audit logs); a row's runs are found among them by (variant, seed).
pub fn contact_sheet_plans(report: &Report, records: &[RunRecord]) -> Vec<SheetPlan> {
    let mut logs: BTreeMap<PathBuf, Result<Vec<audit::EpisodeSummary>, String>> = BTreeMap::new();
    let mut plans = Vec::new();
    for table in &report.panels {
        let mut cells = Vec::new();
        for variant in &table.variants {
            for condition in &table.conditions {
                let Some(row) = table
                    .rows
                    .iter()
                    .find(|r| !r.aggregate && &r.variant == variant && &r.condition == condition)
                else {
                    continue;
                };
                let mut best: Option<SheetPick> = None;
                let mut why = Vec::new();
                for seed in &row.run_seeds {
                    let Some(rec) = records.iter().find(|r| &r.variant == variant && r.seed == Some(*seed))
                    else {
                        why.push(format!("seed {seed}: run not found"));
                        continue;
                    };
                    let path = audit_path(&rec.dir);
                    let eps = logs.entry(path.clone()).or_insert_with(|| read_episodes(&path));
                    let eps = match eps {
                        Ok(e) => e,
                        Err(e) => {
                            why.push(format!("seed {seed}: {e}"));
                            continue;
                        }
                    };
                    for e in eps.iter().filter(|e| &e.condition == condition) {
                        let worse = best.as_ref().is_none_or(|b| e.ret.total_cmp(&b.episode.ret).is_lt());
                        if worse {
                            best = Some(SheetPick {
                                audit: path.clone(),
                                run_seed: Some(*seed),
                                episode: e.clone(),
                            });
                        }
                    }
                }
                let pick = best.ok_or_else(|| {
                    if why.is_empty() {
                        "no episode of this condition in the runs' audit logs".into()
                    } else {
                        why.join("; ")
                    }
                });
                cells.push(SheetCell { variant: variant.clone(), condition: condition.clone(), pick });
            }
        }
        plans.push(SheetPlan {
            panel: table.panel.clone(),
            panel_hash: table.panel_hash.clone(),
            file: contact_sheet_file(report, table),
            variants: table
                .variants
                .iter()
                .map(|v| (v.clone(), report.display_name(v).to_string()))
                .collect(),
            conditions: table.conditions.clone(),
            cells,
        });
    }
    plans
}

/// A run's evaluation audit log.
pub fn audit_path(run_dir: &Path) -> PathBuf {
    run_dir.join(rundir::EVAL_DIR).join("audit.mcap")
}

fn read_episodes(path: &Path) -> Result<Vec<audit::EpisodeSummary>, String> {
    if !path.is_file() {
        return Err(format!("no audit log {}", path.display()));
    }
    let file = audit::read_audit(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(audit::episodes(&file.transitions))
}
