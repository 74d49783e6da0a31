//! The benchmark table: [`build`] turns [`RunRecord`]s into a [`Report`].

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use serde::Serialize;

use crate::ReportError;
use crate::collect::{EvalMetrics, RunRecord, RunStatus};
use crate::stats::{self, BOOTSTRAP_RESAMPLES, CONFIDENCE};

/// Format tag of `table.json`.
pub const REPORT_FORMAT: &str = "pushbench-report-v1";
/// The `condition` of a variant's aggregate row.
pub const AGGREGATE_CONDITION: &str = "all conditions";
/// Base seed of every bootstrap (each mixes in a hash of what it estimates).
pub const BOOTSTRAP_BASE_SEED: u64 = 0x7075_7368_6265_6e63;

/// A point estimate with its 95% percentile bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// Point estimate.
    pub value: f64,
    /// `[2.5%, 97.5%]` bootstrap percentiles.
    pub ci95: [f64; 2],
}

/// How many of a variant's runs a row is over, and why the others are not in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct SeedCount {
    /// Complete runs, in the statistics.
    pub used: usize,
    /// All runs of the variant found.
    pub total: usize,
    /// Failed runs.
    pub failed: usize,
    /// Incomplete runs.
    pub incomplete: usize,
}

impl SeedCount {
    /// `n = 4 of 5 seeds (1 failed)`.
    pub fn describe(&self) -> String {
        let mut why = Vec::new();
        if self.failed > 0 {
            why.push(format!("{} failed", self.failed));
        }
        if self.incomplete > 0 {
            why.push(format!("{} incomplete", self.incomplete));
        }
        let why = if why.is_empty() { String::new() } else { format!(" ({})", why.join(", ")) };
        format!("n = {} of {} seeds{why}", self.used, self.total)
    }
}

/// |δ| quantiles, averaged over runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TdQuantiles {
    /// Median |δ|.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// Probability of improvement over the baseline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Poi {
    /// The baseline variant.
    pub baseline: String,
    /// `P(X > Y)`, averaged over conditions in an aggregate row.
    pub value: f64,
    /// 95% bootstrap interval.
    pub ci95: [f64; 2],
}

/// One line of the table: a variant on one condition, or over all conditions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Variant.
    pub variant: String,
    /// Condition, or [`AGGREGATE_CONDITION`].
    pub condition: String,
    /// True for the "all conditions" row.
    pub aggregate: bool,
    /// Panel hash of every run in the row.
    pub panel_hash: String,
    /// Runs in the row, and those left out.
    pub seeds: SeedCount,
    /// IQM of the success rate over runs (over (run, condition) pairs in the aggregate row).
    pub success_iqm: Estimate,
    /// Mean over runs of the mean return.
    pub return_mean: f64,
    /// Mean over runs of collisions per episode.
    pub collisions_per_episode: f64,
    /// Mean over runs of force spikes per episode.
    pub force_spikes_per_episode: f64,
    /// Mean over the runs that have it of the mean episode length (actions); `None` when no
    /// run's evaluation recorded it.
    pub mean_length: Option<f64>,
    /// Mean over the runs that have them of the |δ| quantiles; `None` (absent) when no run
    /// has Q-values.
    pub abs_td: Option<TdQuantiles>,
    /// Mean over the runs that have it of the value bias; `None` when absent.
    pub value_bias: Option<f64>,
    /// Distributional values: mean over the runs that have it of the predicted return's
    /// standard deviation (`value_std`); `None` (and not written) otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value_std: Option<f64>,
    /// Mean over the runs that have it of the CPU seconds a run took (a sweep cell's
    /// `cpu.json`: training and evaluation); `None` (and not written) when none was measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// Runs that had Q-values (|δ|, value bias).
    pub runs_with_values: usize,
    /// Against the baseline; `None` without a baseline, for the baseline itself, or when the
    /// baseline has no complete run on this panel.
    pub poi: Option<Poi>,
    /// True for the baseline's rows.
    pub is_baseline: bool,
    /// Seeds of the runs in the row.
    pub run_seeds: Vec<u64>,
    /// Directories of the runs in the row.
    pub run_dirs: Vec<PathBuf>,
    /// The checkpoint steps the row's evaluations used (one value when every run was
    /// evaluated at the same step; empty for policies that are no checkpoint).
    pub checkpoint_steps: Vec<u64>,
    /// The task its runs ran (`push-v1`, or `push-v1 on a modified scene (sha256 …)`; one
    /// value: a row never mixes scenes).
    pub task: Option<String>,
    /// The training-condition distribution its runs trained under (`nominal`, or each
    /// component with its probability and ranges; one value: a row never mixes them).
    pub training_conditions: Option<String>,
    /// The action set its runs acted in (one value: a row never mixes them).
    pub action_set: Option<String>,
    /// What trained its runs (`run.json`'s `trainer`: `pushbench dqn`, `pushbench td3`, an
    /// external trainer's name); `None` for policies that were not trained here.
    pub trainer: Option<String>,
}

/// One table: every variant evaluated on one panel hash.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PanelTable {
    /// Panel name.
    pub panel: String,
    /// Panel hash.
    pub panel_hash: String,
    /// Conditions, in panel order.
    pub conditions: Vec<String>,
    /// Variants, baseline first, then by name.
    pub variants: Vec<String>,
    /// Per variant: one row per condition, then the aggregate row.
    pub rows: Vec<Row>,
    /// Remarks (e.g. why there is no probability of improvement).
    pub notes: Vec<String>,
    /// The table's contact sheet (a PNG beside the table, [`crate::contact`]), when one was
    /// drawn.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_sheet: Option<String>,
}

/// A run not in the statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MissingRun {
    /// Variant.
    pub variant: String,
    /// Seed, if known.
    pub seed: Option<u64>,
    /// `failed` or `incomplete`.
    pub status: String,
    /// Why.
    pub reason: String,
    /// Directory.
    pub dir: PathBuf,
}

/// Provenance of one run (every run, whatever its status).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Directory.
    pub dir: PathBuf,
    /// Variant.
    pub variant: String,
    /// Seed.
    pub seed: Option<u64>,
    /// Sweep, for a sweep cell.
    pub sweep: Option<String>,
    /// `complete`, `failed`, `incomplete`.
    pub status: String,
    /// Why not complete.
    pub reason: Option<String>,
    /// Commit that trained it (`run.json`).
    pub train_commit: Option<String>,
    /// Config it was created from (`run.json`).
    pub config_source: Option<String>,
    /// Panel name of its evaluation.
    pub panel: Option<String>,
    /// Panel hash of its evaluation.
    pub panel_hash: Option<String>,
    /// Evaluated policy.
    pub policy: Option<String>,
    /// Task version of the evaluation.
    pub spec_version: Option<String>,
    /// MuJoCo version of the evaluation.
    pub mujoco_version: Option<String>,
    /// Checkpoint evaluated (`provenance.checkpoint`).
    pub checkpoint: Option<String>,
    /// Its hash (`provenance.checkpoint_sha256`).
    pub checkpoint_sha256: Option<String>,
    /// Commit that evaluated it (`provenance.commit`).
    pub eval_commit: Option<String>,
    /// The evaluation's whole provenance block.
    pub provenance: BTreeMap<String, serde_json::Value>,
    /// Periodic evaluations in `metrics.jsonl`.
    pub curve_points: usize,
}

/// A variant with no complete run: it has no table row, only this count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnevaluatedVariant {
    /// Variant.
    pub variant: String,
    /// Its runs (`used` is 0).
    pub seeds: SeedCount,
}

/// One step of a learning curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurveSummary {
    /// Environment steps.
    pub step: u64,
    /// Runs with an evaluation at this step.
    pub n: usize,
    /// IQM of their success rates, with its bootstrap interval over runs.
    pub success_iqm: Estimate,
}

/// The learning curve of a variant over its complete runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariantCurve {
    /// Variant.
    pub variant: String,
    /// Complete runs that contribute.
    pub runs: usize,
    /// By step.
    pub points: Vec<CurveSummary>,
}

/// How the intervals were computed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BootstrapSettings {
    /// Resamples per interval.
    pub resamples: usize,
    /// Coverage.
    pub confidence: f64,
    /// Interval method.
    pub method: String,
    /// Random stream.
    pub rng: String,
    /// Base seed.
    pub base_seed: u64,
    /// IQM definition.
    pub iqm: String,
}

/// Everything the report shows; `table.json` is this, serialised.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// [`REPORT_FORMAT`].
    pub format: String,
    /// `--baseline`.
    pub baseline: Option<String>,
    /// Interval settings.
    pub bootstrap: BootstrapSettings,
    /// Every variant found, sorted (colours in the figures follow this order).
    pub variants: Vec<String>,
    /// One table per panel hash, by (panel name, hash).
    pub panels: Vec<PanelTable>,
    /// Variants with no complete run.
    pub unevaluated: Vec<UnevaluatedVariant>,
    /// Every run not in the statistics.
    pub missing: Vec<MissingRun>,
    /// Every run, with provenance.
    pub runs: Vec<RunSummary>,
    /// Learning curves, by variant.
    pub curves: Vec<VariantCurve>,
    /// Readable names of variants (from their sweep cells' `label`), by variant.
    pub labels: BTreeMap<String, String>,
    /// Variants a variant's runs also stand for (same effective config, run once), by variant.
    pub same_as: BTreeMap<String, Vec<String>>,
}

impl Report {
    /// The name tables and plots show for `variant`: its label, else the variant itself.
    pub fn display_name<'a>(&'a self, variant: &'a str) -> &'a str {
        self.labels.get(variant).map_or(variant, String::as_str)
    }
}

/// What a result's identity is made of, besides its panel: the scene it ran on, its action
/// set, the task version, the MuJoCo version and the training conditions. Runs that differ in any of these are never
/// one row.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Identity {
    scene_sha256: Option<String>,
    task: Option<String>,
    action_set: Option<String>,
    spec_version: Option<String>,
    mujoco_version: Option<String>,
    training_conditions: Option<String>,
}

fn identity(r: &RunRecord, e: &EvalMetrics) -> Identity {
    let nonempty = |s: &str| (!s.is_empty()).then(|| s.to_string());
    let scene = r.run.as_ref().and_then(|m| m.scene.as_ref());
    Identity {
        scene_sha256: prov(e, "scene_sha256").or_else(|| scene.map(|s| s.sha256.clone())),
        task: prov(e, "task").or_else(|| scene.map(|s| s.task.clone())),
        action_set: nonempty(&e.action_set).or_else(|| r.run.as_ref().and_then(|m| nonempty(&m.action_set))),
        spec_version: nonempty(&e.spec_version),
        mujoco_version: nonempty(&e.mujoco_version),
        // Runs from before training conditions were recorded all trained on nominal.
        training_conditions: prov(e, "training_conditions")
            .or_else(|| r.run.as_ref().and_then(|m| nonempty(&m.training_conditions)))
            .or_else(|| Some("nominal".into())),
    }
}

fn prov(e: &EvalMetrics, key: &str) -> Option<String> {
    e.provenance.get(key).map(|v| match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    })
}

fn summary(r: &RunRecord) -> RunSummary {
    let e = r.eval.as_ref();
    RunSummary {
        dir: r.dir.clone(),
        variant: r.variant.clone(),
        seed: r.seed,
        sweep: r.sweep.clone(),
        status: r.status.label().into(),
        reason: r.status.reason().map(String::from),
        train_commit: r.run.as_ref().map(|x| x.commit.clone()),
        config_source: r.run.as_ref().map(|x| x.config_source.clone()),
        panel: e.map(|e| e.panel.clone()),
        panel_hash: e.map(|e| e.panel_hash.clone()),
        policy: e.map(|e| e.policy.clone()),
        spec_version: e.map(|e| e.spec_version.clone()),
        mujoco_version: e.map(|e| e.mujoco_version.clone()),
        checkpoint: e.and_then(|e| prov(e, "checkpoint")),
        checkpoint_sha256: e.and_then(|e| prov(e, "checkpoint_sha256")),
        eval_commit: e.and_then(|e| prov(e, "commit")),
        provenance: e.map(|e| e.provenance.clone()).unwrap_or_default(),
        curve_points: r.curve.len(),
    }
}

/// Builds the table. Only [`RunStatus::Complete`] runs enter the statistics; the others are
/// listed in [`Report::missing`] and counted in their variant's rows.
///
/// Errors: a variant whose complete runs were evaluated on two panel hashes
/// ([`ReportError::MixedPanels`]), runs on one panel hash listing different conditions, a
/// `baseline` that is no variant of `records`.
pub fn build(records: &[RunRecord], baseline: Option<&str>) -> Result<Report, ReportError> {
    let mut records: Vec<&RunRecord> = records.iter().collect();
    records.sort_by(|a, b| (&a.variant, a.seed, &a.dir).cmp(&(&b.variant, b.seed, &b.dir)));
    let variants: Vec<String> =
        records.iter().map(|r| r.variant.clone()).collect::<BTreeSet<_>>().into_iter().collect();
    if let Some(b) = baseline
        && !variants.iter().any(|v| v == b)
    {
        return Err(ReportError::UnknownBaseline { name: b.into(), variants });
    }

    let mut counts: BTreeMap<&str, SeedCount> = BTreeMap::new();
    for r in &records {
        let c = counts.entry(&r.variant).or_insert(SeedCount { used: 0, total: 0, failed: 0, incomplete: 0 });
        c.total += 1;
        match r.status {
            RunStatus::Complete => c.used += 1,
            RunStatus::Failed(_) => c.failed += 1,
            RunStatus::Incomplete(_) => c.incomplete += 1,
        }
    }

    // Complete runs by variant, and the one panel hash of each variant.
    let mut by_variant: BTreeMap<&str, Vec<(&RunRecord, &EvalMetrics)>> = BTreeMap::new();
    for r in &records {
        if let (RunStatus::Complete, Some(e)) = (&r.status, &r.eval) {
            by_variant.entry(&r.variant).or_default().push((r, e));
        }
    }
    for (v, runs) in &by_variant {
        let hashes: BTreeSet<&str> = runs.iter().map(|(_, e)| e.panel_hash.as_str()).collect();
        if hashes.len() > 1 {
            let mut it = hashes.into_iter();
            let (a, b) = (it.next().expect("two"), it.next().expect("two"));
            let dirs = |h: &str| {
                runs.iter().filter(|(_, e)| e.panel_hash == h).map(|(r, _)| r.dir.clone()).collect()
            };
            return Err(ReportError::MixedPanels {
                variant: (*v).into(),
                hash_a: a.into(),
                runs_a: dirs(a),
                hash_b: b.into(),
                runs_b: dirs(b),
            });
        }
    }

    for (v, runs) in &by_variant {
        let (first_run, first_eval) = runs[0];
        let first = identity(first_run, first_eval);
        for (r, e) in &runs[1..] {
            let this = identity(r, e);
            let fields = [
                ("scene (sha256)", &first.scene_sha256, &this.scene_sha256),
                ("action set", &first.action_set, &this.action_set),
                ("task version", &first.spec_version, &this.spec_version),
                ("MuJoCo version", &first.mujoco_version, &this.mujoco_version),
                ("training conditions", &first.training_conditions, &this.training_conditions),
            ];
            if let Some((field, a, b)) = fields.into_iter().find(|(_, a, b)| a != b) {
                let show = |x: &Option<String>| x.clone().unwrap_or_else(|| "unrecorded".into());
                return Err(ReportError::MixedIdentity {
                    variant: (*v).into(),
                    field,
                    runs: Box::new([(show(a), first_run.dir.clone()), (show(b), r.dir.clone())]),
                });
            }
        }
    }

    // Panels: hash -> (name, conditions, first run, variants).
    let mut panel_variants: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    let mut panel_def: BTreeMap<&str, (&str, Vec<String>, &PathBuf)> = BTreeMap::new();
    for (v, runs) in &by_variant {
        for (r, e) in runs {
            let conds: Vec<String> = e.conditions.iter().map(|c| c.condition.clone()).collect();
            let def = panel_def.entry(&e.panel_hash).or_insert((&e.panel, conds.clone(), &r.dir));
            if def.1 != conds {
                return Err(ReportError::InconsistentConditions {
                    panel_hash: e.panel_hash.clone(),
                    first: def.2.clone(),
                    expected: def.1.join(", "),
                    run: r.dir.clone(),
                    found: conds.join(", "),
                });
            }
        }
        panel_variants.entry(&runs[0].1.panel_hash).or_default().push(v);
    }

    let mut panels = Vec::new();
    for (hash, (name, conditions, _)) in &panel_def {
        let mut vs = panel_variants[hash].clone();
        vs.sort_by_key(|v| (Some(*v) != baseline, *v));
        let base_runs = baseline.and_then(|b| vs.contains(&b).then(|| &by_variant[b]));
        let mut notes = Vec::new();
        if let (Some(b), None) = (baseline, base_runs) {
            notes.push(format!(
                "baseline `{b}` has no complete run on this panel: no probability of improvement"
            ));
        }
        let mut rows = Vec::new();
        for v in &vs {
            let runs = &by_variant[v];
            let ctx = RowCtx { hash, variant: v, count: counts[v], runs, baseline, base_runs };
            for (ci, c) in conditions.iter().enumerate() {
                rows.push(ctx.row(c, &[ci]));
            }
            let all: Vec<usize> = (0..conditions.len()).collect();
            rows.push(ctx.row(AGGREGATE_CONDITION, &all));
        }
        panels.push(PanelTable {
            panel: (*name).into(),
            panel_hash: (*hash).into(),
            conditions: conditions.clone(),
            variants: vs.iter().map(|v| (*v).into()).collect(),
            rows,
            notes,
            contact_sheet: None,
        });
    }
    panels.sort_by(|a, b| (&a.panel, &a.panel_hash).cmp(&(&b.panel, &b.panel_hash)));

    let unevaluated = counts
        .iter()
        .filter(|(_, c)| c.used == 0)
        .map(|(v, c)| UnevaluatedVariant { variant: (*v).into(), seeds: *c })
        .collect();
    let missing = records
        .iter()
        .filter_map(|r| {
            r.status.reason().map(|reason| MissingRun {
                variant: r.variant.clone(),
                seed: r.seed,
                status: r.status.label().into(),
                reason: reason.into(),
                dir: r.dir.clone(),
            })
        })
        .collect();
    let curves = by_variant.iter().map(|(v, runs)| curve(v, runs)).collect();

    Ok(Report {
        format: REPORT_FORMAT.into(),
        baseline: baseline.map(String::from),
        bootstrap: BootstrapSettings {
            resamples: BOOTSTRAP_RESAMPLES,
            confidence: CONFIDENCE,
            method: "percentile; stratified over conditions in aggregate rows".into(),
            rng: "ChaCha8".into(),
            base_seed: BOOTSTRAP_BASE_SEED,
            iqm: stats::IQM_DEFINITION.into(),
        },
        variants,
        panels,
        unevaluated,
        missing,
        runs: records.iter().map(|r| summary(r)).collect(),
        curves,
        labels: records
            .iter()
            .filter_map(|r| r.label.as_ref().map(|l| (r.variant.clone(), l.clone())))
            .collect(),
        same_as: records
            .iter()
            .filter(|r| !r.same_as.is_empty())
            .map(|r| (r.variant.clone(), r.same_as.clone()))
            .collect(),
    })
}

struct RowCtx<'a> {
    hash: &'a str,
    variant: &'a str,
    count: SeedCount,
    runs: &'a [(&'a RunRecord, &'a EvalMetrics)],
    baseline: Option<&'a str>,
    base_runs: Option<&'a Vec<(&'a RunRecord, &'a EvalMetrics)>>,
}

/// `scores[c][run]`: success rates of `runs` on each condition of `conds`.
fn success(runs: &[(&RunRecord, &EvalMetrics)], conds: &[usize]) -> Vec<Vec<f64>> {
    conds.iter().map(|&c| runs.iter().map(|(_, e)| e.conditions[c].success_rate).collect()).collect()
}

impl RowCtx<'_> {
    fn row(&self, condition: &str, conds: &[usize]) -> Row {
        let strata = success(self.runs, conds);
        let key = format!("success|{}|{}|{condition}", self.hash, self.variant);
        let (value, ci95) = stats::stratified_bootstrap_iqm(
            &strata,
            BOOTSTRAP_RESAMPLES,
            stats::seed_for(BOOTSTRAP_BASE_SEED, &key),
        )
        .expect("a variant on a panel has complete runs");
        let cells: Vec<_> =
            self.runs.iter().flat_map(|(_, e)| conds.iter().map(|&c| &e.conditions[c])).collect();
        let avg = |f: &dyn Fn(&crate::ConditionEval) -> f64| {
            stats::mean(&cells.iter().map(|c| f(c)).collect::<Vec<_>>()).expect("non-empty")
        };
        let tds: Vec<TdQuantiles> = cells
            .iter()
            .filter_map(|c| {
                let q = c.abs_td_error_quantiles.as_ref()?;
                Some(TdQuantiles { p50: *q.get("p50")?, p95: *q.get("p95")?, p99: *q.get("p99")? })
            })
            .collect();
        let abs_td = (!tds.is_empty()).then(|| {
            let n = tds.len() as f64;
            TdQuantiles {
                p50: tds.iter().map(|t| t.p50).sum::<f64>() / n,
                p95: tds.iter().map(|t| t.p95).sum::<f64>() / n,
                p99: tds.iter().map(|t| t.p99).sum::<f64>() / n,
            }
        });
        let biases: Vec<f64> = cells.iter().filter_map(|c| c.value_bias).collect();
        let with_values = self
            .runs
            .iter()
            .filter(|(_, e)| {
                conds.iter().any(|&c| {
                    e.conditions[c].abs_td_error_quantiles.is_some() || e.conditions[c].value_bias.is_some()
                })
            })
            .count();
        let is_baseline = Some(self.variant) == self.baseline;
        let poi = match (self.baseline, self.base_runs) {
            (Some(b), Some(base)) if !is_baseline => {
                let key = format!("poi|{}|{}|{b}|{condition}", self.hash, self.variant);
                stats::bootstrap_poi(
                    &strata,
                    &success(base, conds),
                    BOOTSTRAP_RESAMPLES,
                    stats::seed_for(BOOTSTRAP_BASE_SEED, &key),
                )
                .map(|(value, ci95)| Poi { baseline: b.into(), value, ci95 })
            }
            _ => None,
        };
        Row {
            variant: self.variant.into(),
            condition: condition.into(),
            aggregate: condition == AGGREGATE_CONDITION,
            panel_hash: self.hash.into(),
            seeds: self.count,
            success_iqm: Estimate { value, ci95 },
            return_mean: avg(&|c| c.return_mean),
            collisions_per_episode: avg(&|c| c.collisions_per_episode),
            force_spikes_per_episode: avg(&|c| c.force_spikes_per_episode),
            mean_length: stats::mean(&cells.iter().filter_map(|c| c.mean_length).collect::<Vec<_>>()),
            abs_td,
            value_bias: stats::mean(&biases),
            value_std: stats::mean(&cells.iter().filter_map(|c| c.value_std).collect::<Vec<_>>()),
            cpu_s: stats::mean(&self.runs.iter().filter_map(|(r, _)| r.cpu_s).collect::<Vec<_>>()),
            runs_with_values: with_values,
            poi,
            is_baseline,
            run_seeds: self.runs.iter().filter_map(|(r, _)| r.seed).collect(),
            run_dirs: self.runs.iter().map(|(r, _)| r.dir.clone()).collect(),
            checkpoint_steps: self
                .runs
                .iter()
                .filter_map(|(r, _)| r.checkpoint_step)
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect(),
            task: self.runs.first().and_then(|(r, e)| identity(r, e).task),
            training_conditions: self.runs.first().and_then(|(r, e)| identity(r, e).training_conditions),
            action_set: self.runs.first().and_then(|(r, e)| identity(r, e).action_set),
            trainer: self.runs.first().and_then(|(r, _)| r.run.as_ref()).map(|m| m.trainer.clone()),
        }
    }
}

fn curve(variant: &str, runs: &[(&RunRecord, &EvalMetrics)]) -> VariantCurve {
    let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for (r, _) in runs {
        for p in &r.curve {
            by_step.entry(p.step).or_default().push(p.success);
        }
    }
    let points = by_step
        .into_iter()
        .map(|(step, scores)| {
            let key = format!("curve|{variant}|{step}");
            let (value, ci95) = stats::stratified_bootstrap_iqm(
                std::slice::from_ref(&scores),
                BOOTSTRAP_RESAMPLES,
                stats::seed_for(BOOTSTRAP_BASE_SEED, &key),
            )
            .expect("non-empty");
            CurveSummary { step, n: scores.len(), success_iqm: Estimate { value, ci95 } }
        })
        .collect();
    VariantCurve {
        variant: variant.into(),
        runs: runs.iter().filter(|(r, _)| !r.curve.is_empty()).count(),
        points,
    }
}
