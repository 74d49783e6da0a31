//! Evaluation outputs: `metrics.json` (everything, with provenance), `metrics.md` (the table
//! as printed) and `metrics.csv` (one row per condition). Each file is written whole under a
//! temporary name and renamed, so a file that exists is complete.
//!
//! Cell and field quoting follows the project's one rule for tables ([`report::markdown_cell`],
//! [`report::csv_record`]): a condition named `wet, "cold" | 2` stays one cell and one field.

use std::fmt::Write as _;
use std::path::Path;

use crate::{EvalError, EvalReport};

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "absent".into())
}

fn q(map: &Option<std::collections::BTreeMap<String, f64>>, key: &str) -> Option<f64> {
    map.as_ref().and_then(|m| m.get(key).copied())
}

/// The Markdown table of a report.
pub fn markdown(r: &EvalReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "**{}** on panel `{}` ({}), {} seeds × {} conditions, {} · {} · MuJoCo {}{}\n",
        r.policy,
        r.panel,
        &r.panel_hash[..r.panel_hash.len().min(19)],
        r.seeds.len(),
        r.conditions.len(),
        r.spec_version,
        r.action_set,
        r.mujoco_version,
        if r.complete { "" } else { " · **INCOMPLETE**" }
    );
    // Distributional values add their spread's columns (a scalar-valued table keeps its bytes).
    let spread = r.conditions.iter().any(|c| c.value_std.is_some());
    let (spread_head, spread_rule) =
        if spread { (" value std | G within std |", " --- | --- |") } else { ("", "") };
    let _ = writeln!(
        s,
        "| condition | success [95% CI] | return [95% CI] | collisions/ep | spikes/ep | \\|δ\\| p50 | \\|δ\\| p95 | \\|δ\\| p99 | value bias | mean max-Q |{spread_head}",
    );
    let _ = writeln!(s, "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |{spread_rule}");
    for c in &r.conditions {
        let spread_cells = if spread {
            format!(" {} | {} |", fmt_opt(c.value_std, 4), fmt_opt(c.return_within_std, 3))
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "| {} | {:.2} [{:.2}, {:.2}] | {:.3} [{:.3}, {:.3}] | {:.2} | {:.2} | {} | {} | {} | {} | {} |{spread_cells}",
            report::markdown_cell(&c.condition),
            c.success_rate,
            c.success_ci95[0],
            c.success_ci95[1],
            c.return_mean,
            c.return_ci95[0],
            c.return_ci95[1],
            c.collisions_per_episode,
            c.force_spikes_per_episode,
            fmt_opt(q(&c.abs_td_error_quantiles, "p50"), 4),
            fmt_opt(q(&c.abs_td_error_quantiles, "p95"), 4),
            fmt_opt(q(&c.abs_td_error_quantiles, "p99"), 4),
            fmt_opt(c.value_bias, 4),
            fmt_opt(c.mean_max_q, 4),
        );
    }
    s
}

/// The CSV of a report: one row per condition, every scalar metric.
pub fn csv(r: &EvalReport) -> String {
    let levels: Vec<&str> = crate::stats::QUANTILE_LEVELS.iter().map(|(k, _)| *k).collect();
    let mut header = vec![
        "panel",
        "panel_hash",
        "policy",
        "condition",
        "episodes",
        "transitions",
        "successes",
        "success_rate",
        "success_lo",
        "success_hi",
        "return_mean",
        "return_lo",
        "return_hi",
        "collisions_per_episode",
        "force_spikes_per_episode",
        "mean_length",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    header.extend(task::RewardTerms::NAMES.iter().map(|t| format!("term_{t}")));
    header.extend(levels.iter().map(|l| format!("td_{l}")));
    header.extend(levels.iter().map(|l| format!("abs_td_{l}")));
    header.extend(["value_bias", "mean_max_q"].map(String::from));
    // Distributional values' spread: its columns only when a condition has it, so the CSV of
    // a scalar-valued policy keeps its bytes.
    let spread = r.conditions.iter().any(|c| c.value_std.is_some());
    if spread {
        header.extend(["value_std", "return_within_std"].map(String::from));
    }
    let mut s = report::csv_record(&header);
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    for c in &r.conditions {
        let mut row = vec![
            r.panel.clone(),
            r.panel_hash.clone(),
            r.policy.clone(),
            c.condition.clone(),
            c.episodes.to_string(),
            c.transitions.to_string(),
            c.successes.to_string(),
            c.success_rate.to_string(),
            c.success_ci95[0].to_string(),
            c.success_ci95[1].to_string(),
            c.return_mean.to_string(),
            c.return_ci95[0].to_string(),
            c.return_ci95[1].to_string(),
            c.collisions_per_episode.to_string(),
            c.force_spikes_per_episode.to_string(),
            c.mean_length.to_string(),
        ];
        row.extend(task::RewardTerms::NAMES.iter().map(|t| c.reward_terms[*t].to_string()));
        row.extend(levels.iter().map(|l| opt(q(&c.td_error_quantiles, l))));
        row.extend(levels.iter().map(|l| opt(q(&c.abs_td_error_quantiles, l))));
        row.push(opt(c.value_bias));
        row.push(opt(c.mean_max_q));
        if spread {
            row.push(opt(c.value_std));
            row.push(opt(c.return_within_std));
        }
        s += &report::csv_record(&row);
    }
    s
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    Ok(rundir::write_atomic(path, bytes)?)
}

/// Writes `metrics.json`, `metrics.md` and `metrics.csv` into `dir` (created if missing).
pub fn write_report(dir: &Path, r: &EvalReport) -> Result<(), EvalError> {
    std::fs::create_dir_all(dir).map_err(|source| EvalError::Output { path: dir.into(), source })?;
    let json = serde_json::to_string_pretty(r).expect("a report serialises");
    write(&dir.join("metrics.md"), markdown(r).as_bytes())?;
    write(&dir.join("metrics.csv"), csv(r).as_bytes())?;
    // metrics.json last: its presence means the others are there too.
    write(&dir.join("metrics.json"), json.as_bytes())
}
