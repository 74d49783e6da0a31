//! `table.md`, `table.csv`, `table.json` and writing every output.
//!
//! Also the one home of the quoting rules for every table pushbench writes ([`csv_record`],
//! [`markdown_cell`]): eval's `metrics.csv` / `metrics.md` use them too. They live here because
//! `report` depends on no other project crate, so `eval` can use them without a cycle.

use std::borrow::Cow;
use std::fmt::Write as _;
use std::path::Path;

use crate::table::{AGGREGATE_CONDITION, Estimate, Report, Row};
use crate::{ReportError, stats};

/// What Markdown and CSV show for a value no run had.
pub(crate) const ABSENT: &str = "absent";

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| ABSENT.into())
}

fn est(e: &Estimate, digits: usize) -> String {
    format!("{:.digits$} [{:.digits$}, {:.digits$}]", e.value, e.ci95[0], e.ci95[1])
}

/// Text safe inside a Markdown (GFM) table cell: `|` would end the cell and a line break the
/// row, so `|` becomes `\|`, a backslash `\\` (else `a\|b` would turn into an escaped
/// backslash and a cell border), and CR/LF become spaces. Everything else is left as written.
pub fn markdown_cell(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' => o.push_str("\\\\"),
            '|' => o.push_str("\\|"),
            '\n' | '\r' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// One CSV field as RFC 4180 writes it: quoted when it holds `,`, `"`, CR or LF, with every
/// inner `"` doubled; otherwise as is.
pub fn csv_field(f: &str) -> Cow<'_, str> {
    if f.contains([',', '"', '\n', '\r']) {
        Cow::Owned(format!("\"{}\"", f.replace('"', "\"\"")))
    } else {
        Cow::Borrowed(f)
    }
}

/// One CSV record: the fields quoted by [`csv_field`], joined by `,`, ended by `\n` (RFC 4180
/// says CRLF; every CSV reader takes LF, and the files stay diff-friendly).
pub fn csv_record<S: AsRef<str>>(fields: impl IntoIterator<Item = S>) -> String {
    let mut line = String::new();
    for (i, f) in fields.into_iter().enumerate() {
        if i > 0 {
            line.push(',');
        }
        line.push_str(&csv_field(f.as_ref()));
    }
    line.push('\n');
    line
}

fn poi_cell(r: &Row, has_base: bool) -> String {
    match &r.poi {
        Some(p) => format!("{:.3} [{:.3}, {:.3}]", p.value, p.ci95[0], p.ci95[1]),
        None if r.is_baseline => "baseline".into(),
        None if has_base => "n/a".into(),
        None => "—".into(),
    }
}

/// The component names of a training-condition description (`nominal (p 0.25); randomized
/// (p 0.75): friction_scale ∈ 0.3…2` → `nominal + randomized`).
fn training_components(description: &str) -> String {
    description.split("; ").map(|c| c.split([' ', ':']).next().unwrap_or(c)).collect::<Vec<_>>().join(" + ")
}

/// `n = 5 of 5 seeds`, and the checkpoint step the evaluations used (`@ step 300000`).
fn seeds_cell(r: &crate::Row) -> String {
    let steps: Vec<String> = r.checkpoint_steps.iter().map(u64::to_string).collect();
    match steps.len() {
        0 => r.seeds.describe(),
        _ => format!("{} @ step {}", r.seeds.describe(), steps.join("/")),
    }
}

impl Report {
    /// The tables as Markdown (`table.md`).
    pub fn markdown(&self) -> String {
        let mut s = String::from("# pushbench report\n\n");
        let _ = writeln!(
            s,
            "Success: interquartile mean (IQM) over seeds of each run's success rate, as rliable \
             computes it (`metrics.aggregate_iqm`, i.e. `scipy.stats.trim_mean(scores, 0.25)`: the \
             lowest and highest ⌊n/4⌋ scores dropped, the mean of the rest), with a 95% percentile \
             bootstrap interval over runs ({} resamples, ChaCha8, base seed {:#x}); the \
             \"{AGGREGATE_CONDITION}\" row takes the IQM over every (run, condition) score with a \
             bootstrap of runs stratified by condition (rliable's `StratifiedBootstrap`). Return, collisions, spikes, mean episode length (actions), |δ| \
             quantiles and value bias are means over seeds; \"{ABSENT}\" means no run had that value (a policy without \
             Q-values). P(improvement) is P(variant > baseline) over all pairs of runs, ties count \
             ½, averaged over conditions, with a 95% bootstrap interval. Only complete runs are in \
             the statistics; the others are counted in `n` and listed below.\n",
            stats::BOOTSTRAP_RESAMPLES,
            self.bootstrap.base_seed,
        );
        if self.panels.is_empty() {
            s.push_str("No complete run: nothing to tabulate.\n\n");
        }
        for p in &self.panels {
            let _ = writeln!(s, "## Panel `{}` · `{}`\n", p.panel, p.panel_hash);
            let _ = writeln!(s, "Conditions: {}.\n", p.conditions.join(", "));
            if let Some(file) = &p.contact_sheet {
                let _ = writeln!(
                    s,
                    "Contact sheet: [{file}]({file}), the first and last frame of each variant's worst \
                     episode (lowest return) under each condition, the perceived object pose drawn as a \
                     blue ghost.\n"
                );
            }
            let poi_head = match &self.baseline {
                Some(b) => format!("P(improvement vs {b}) [95% CI]"),
                None => "P(improvement vs baseline)".into(),
            };
            // Columns only some tables have (a table without them keeps its bytes): the predicted
            // return's spread (distributional values) and each run's CPU seconds (sweep cells).
            let spread = p.rows.iter().any(|r| r.value_std.is_some());
            let cpu = p.rows.iter().any(|r| r.cpu_s.is_some());
            let extra_head = format!(
                "{}{}",
                if spread { " value std |" } else { "" },
                if cpu { " CPU s/run |" } else { "" }
            );
            let extra_rule = " --- |".repeat(usize::from(spread) + usize::from(cpu));
            if spread {
                s.push_str(
                    "Value std: mean over seeds of a distributional learner's predicted standard deviation \
                     of the return at the taken action (its mean is Q).\n",
                );
            }
            if cpu {
                s.push_str(
                    "CPU s/run: mean over seeds of the CPU seconds (user + system, every thread) the run's \
                     processes took to train and evaluate it, from each process's rusage (`cpu.json`).\n",
                );
            }
            if spread || cpu {
                s.push('\n');
            }
            let _ = writeln!(
                s,
                "| variant | condition | n seeds | success IQM (rliable) [95% CI] | return | collisions/ep | \
                 spikes/ep | length | \\|δ\\| p50 | \\|δ\\| p95 | \\|δ\\| p99 | value bias | {} |{extra_head}",
                markdown_cell(&poi_head)
            );
            let _ = writeln!(
                s,
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |{extra_rule}"
            );
            let has_base = self.baseline.is_some();
            for r in &p.rows {
                let bold = |t: String| if r.aggregate { format!("**{t}**") } else { t };
                let td = r.abs_td;
                let mut extra = String::new();
                if spread {
                    let _ = write!(extra, " {} |", opt(r.value_std, 4));
                }
                if cpu {
                    let _ = write!(extra, " {} |", opt(r.cpu_s, 1));
                }
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {} |{extra}",
                    markdown_cell(&self.row_name(r)),
                    bold(markdown_cell(&r.condition)),
                    markdown_cell(&seeds_cell(r)),
                    bold(est(&r.success_iqm, 3)),
                    r.return_mean,
                    r.collisions_per_episode,
                    r.force_spikes_per_episode,
                    opt(r.mean_length, 1),
                    opt(td.map(|t| t.p50), 4),
                    opt(td.map(|t| t.p95), 4),
                    opt(td.map(|t| t.p99), 4),
                    opt(r.value_bias, 4),
                    poi_cell(r, has_base),
                );
            }
            s.push_str("\nRuns:\n\n");
            for v in &p.variants {
                let r = p.rows.iter().find(|r| &r.variant == v).expect("every variant has rows");
                let dirs: Vec<String> = r.run_dirs.iter().map(|d| format!("`{}`", d.display())).collect();
                let seeds: Vec<String> = r.run_seeds.iter().map(u64::to_string).collect();
                let name = match self.labels.get(v) {
                    Some(l) => format!("{} = `{v}`", markdown_cell(l)),
                    None => format!("`{v}`"),
                };
                let _ = writeln!(s, "- {name} (seeds {}): {}", seeds.join(", "), dirs.join(", "));
                if let Some(t) = &r.training_conditions {
                    let _ = writeln!(s, "  - trained on: {}", markdown_cell(t));
                }
                let learner: Vec<String> =
                    [("learner", r.trainer.as_deref()), ("action set", r.action_set.as_deref())]
                        .into_iter()
                        .filter_map(|(k, v)| v.map(|v| format!("{k} {}", markdown_cell(v))))
                        .collect();
                if !learner.is_empty() {
                    let _ = writeln!(s, "  - {}", learner.join(", "));
                }
                if let Some(also) = self.same_as.get(v) {
                    let also: Vec<String> = also.iter().map(|a| format!("`{a}`")).collect();
                    let _ = writeln!(
                        s,
                        "  - also stands for {}: the same effective config (it trains the same weights), run once",
                        also.join(", ")
                    );
                }
            }
            for n in &p.notes {
                let _ = writeln!(s, "\nNote: {n}");
            }
            s.push('\n');
        }
        if !self.unevaluated.is_empty() {
            s.push_str("## Variants without a complete run\n\n");
            for u in &self.unevaluated {
                let _ = writeln!(s, "- `{}`: {}", u.variant, u.seeds.describe());
            }
            s.push('\n');
        }
        s.push_str("## Missing or failed runs\n\n");
        if self.missing.is_empty() {
            s.push_str("None: every run is complete.\n");
        } else {
            s.push_str("| variant | seed | status | reason | directory |\n| --- | --- | --- | --- | --- |\n");
            for m in &self.missing {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | `{}` |",
                    markdown_cell(&m.variant),
                    m.seed.map(|x| x.to_string()).unwrap_or_else(|| "?".into()),
                    m.status,
                    markdown_cell(&m.reason),
                    markdown_cell(&m.dir.display().to_string()),
                );
            }
        }
        s
    }

    /// The name a row shows: the variant's label (or the variant), the task when it is not
    /// plain push-v1 (a modified scene is never passed off as push-v1), and the training
    /// conditions' component names when they are not nominal only (the ranges are listed
    /// under the table).
    fn row_name(&self, r: &crate::Row) -> String {
        let mut name = self.display_name(&r.variant).to_string();
        if let Some(t) = r.task.as_deref().filter(|t| *t != "push-v1") {
            name = format!("{name} [{t}]");
        }
        // Untrained policies (the scripted reference) say so in the list under the table.
        if let Some(t) = r
            .training_conditions
            .as_deref()
            .filter(|t| *t != "nominal" && !t.starts_with(rundir::NOT_TRAINED))
        {
            name = format!("{name} (trained on {})", training_components(t));
        }
        name
    }

    /// One CSV row per panel × variant × condition (aggregate rows included, `aggregate`
    /// = true); absent values are empty cells; run directories joined by `;`.
    pub fn csv(&self) -> String {
        let header = [
            "panel",
            "panel_hash",
            "variant",
            "condition",
            "aggregate",
            "n_used",
            "n_total",
            "n_failed",
            "n_incomplete",
            "success_iqm",
            "success_lo",
            "success_hi",
            "return_mean",
            "collisions_per_episode",
            "force_spikes_per_episode",
            "abs_td_p50",
            "abs_td_p95",
            "abs_td_p99",
            "value_bias",
            "baseline",
            "poi",
            "poi_lo",
            "poi_hi",
            "run_seeds",
            "run_dirs",
            "label",
            "task",
            "checkpoint_steps",
            "training_conditions",
            "mean_length",
            "action_set",
            "trainer",
        ];
        // Columns only some reports have, at the end (a report without them keeps its bytes).
        let rows = || self.panels.iter().flat_map(|p| &p.rows);
        let spread = rows().any(|r| r.value_std.is_some());
        let cpu = rows().any(|r| r.cpu_s.is_some());
        let mut header: Vec<&str> = header.to_vec();
        if spread {
            header.push("value_std");
        }
        if cpu {
            header.push("cpu_s");
        }
        let mut s = csv_record(&header);
        let o = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
        for p in &self.panels {
            for r in &p.rows {
                let td = r.abs_td;
                let row = [
                    p.panel.clone(),
                    p.panel_hash.clone(),
                    r.variant.clone(),
                    r.condition.clone(),
                    r.aggregate.to_string(),
                    r.seeds.used.to_string(),
                    r.seeds.total.to_string(),
                    r.seeds.failed.to_string(),
                    r.seeds.incomplete.to_string(),
                    r.success_iqm.value.to_string(),
                    r.success_iqm.ci95[0].to_string(),
                    r.success_iqm.ci95[1].to_string(),
                    r.return_mean.to_string(),
                    r.collisions_per_episode.to_string(),
                    r.force_spikes_per_episode.to_string(),
                    o(td.map(|t| t.p50)),
                    o(td.map(|t| t.p95)),
                    o(td.map(|t| t.p99)),
                    o(r.value_bias),
                    self.baseline.clone().unwrap_or_default(),
                    o(r.poi.as_ref().map(|p| p.value)),
                    o(r.poi.as_ref().map(|p| p.ci95[0])),
                    o(r.poi.as_ref().map(|p| p.ci95[1])),
                    r.run_seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(";"),
                    r.run_dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(";"),
                    self.display_name(&r.variant).to_string(),
                    r.task.clone().unwrap_or_default(),
                    r.checkpoint_steps.iter().map(u64::to_string).collect::<Vec<_>>().join(";"),
                    r.training_conditions.clone().unwrap_or_default(),
                    o(r.mean_length),
                    r.action_set.clone().unwrap_or_default(),
                    r.trainer.clone().unwrap_or_default(),
                ];
                let mut row = row.to_vec();
                if spread {
                    row.push(o(r.value_std));
                }
                if cpu {
                    row.push(o(r.cpu_s));
                }
                s += &csv_record(&row);
            }
        }
        s
    }

    /// `table.json`: the whole report, provenance included; absent values are `null`.
    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report serialises") + "\n"
    }

    /// The learning-curve figure (`learning_curves.svg`).
    pub fn learning_curves_svg(&self) -> String {
        crate::svg::learning_curves(self)
    }

    /// The |δ| quantile figure (`td_quantiles.svg`).
    pub fn td_quantiles_svg(&self) -> String {
        crate::svg::td_quantiles(self)
    }

    /// The success heatmap, variants × conditions (`heatmap.svg`).
    pub fn heatmap_svg(&self) -> String {
        crate::svg::heatmap(self)
    }

    /// Writes `table.md`, `table.csv`, `learning_curves.svg`, `td_quantiles.svg`, `heatmap.svg`
    /// and, last, `table.json` into `out_dir` (created if missing). Each file is written with
    /// `rundir::write_atomic` (a temporary file, synced, renamed into place).
    pub fn write(&self, out_dir: &Path) -> Result<(), ReportError> {
        std::fs::create_dir_all(out_dir)
            .map_err(|source| ReportError::Write { path: out_dir.into(), source })?;
        write(&out_dir.join("table.md"), &self.markdown())?;
        write(&out_dir.join("table.csv"), &self.csv())?;
        write(&out_dir.join("learning_curves.svg"), &self.learning_curves_svg())?;
        write(&out_dir.join("td_quantiles.svg"), &self.td_quantiles_svg())?;
        write(&out_dir.join("heatmap.svg"), &self.heatmap_svg())?;
        write(&out_dir.join("table.json"), &self.json())
    }
}

fn write(path: &Path, text: &str) -> Result<(), ReportError> {
    Ok(rundir::write_atomic(path, text.as_bytes())?)
}
