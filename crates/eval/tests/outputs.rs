//! metrics.md and metrics.csv as a reader gets them: written by `write_report` from a real
//! evaluation (MuJoCo, a random policy with a value model, so no column is absent) on a panel
//! whose condition name holds every character that breaks a table (`|`, `\|`, `,`, `"`), then
//! read back with a GFM Markdown parser and an RFC 4180 CSV reader.

#[path = "../../report/tests/support/tables.rs"]
mod tables;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use eval::{EvalOptions, Panel, ValueModel, evaluate};
use gym::Policy;
use task::{ActionSet, RandomPolicy};

use tables::{csv_field, csv_records, markdown_tables};

/// A condition name that is one cell and one field only if both writers quote it.
const AWKWARD: &str = r#"wet, "cold" | 2 \| x"#;

/// Q(s, a) = 0.1·a everywhere: every value column has a number.
struct Linear;

impl ValueModel for Linear {
    fn gamma(&self) -> f64 {
        0.9
    }
    fn q_values(&mut self, _obs: &[f32], n: usize) -> Vec<f64> {
        (0..n).flat_map(|_| (0..9).map(|a| 0.1 * a as f64)).collect()
    }
    fn bootstrap(&mut self, _next: &[f32], n: usize) -> Vec<(f64, usize)> {
        vec![(0.8, 8); n]
    }
    fn bootstrap_source(&self) -> &'static str {
        "target"
    }
}

fn report() -> eval::EvalReport {
    let toml = format!(
        "name = \"t\"\nseeds = [1000, 1001]\n[[condition]]\nname = \"nominal\"\n[[condition]]\nname = '{AWKWARD}'\nfriction_scale = 0.3\n"
    );
    let panel = Panel::parse(&toml, Path::new("<test>")).unwrap();
    assert_eq!(panel.conditions[1].name, AWKWARD);
    let cancel = AtomicBool::new(false);
    let scene = sim::default_scene_path();
    let opts = EvalOptions { threads: 2, scene: &scene, actions: ActionSet::Planar9, cancel: &cancel };
    let policy = || -> Box<dyn Policy + Send> { Box::new(RandomPolicy::new(ActionSet::Planar9)) };
    let values = || -> Box<dyn ValueModel + Send> { Box::new(Linear) };
    evaluate(
        &panel,
        eval::Actor { policy: &policy, values: eval::Values::Q(&values), pixels: None },
        &opts,
        &mut |_, _| Ok(()),
        &mut |_, _| {},
    )
    .unwrap()
}

struct Tmp(PathBuf);

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn metrics_md_and_csv_parse_and_keep_awkward_condition_names() {
    let r = report();
    let dir = Tmp(std::env::temp_dir().join(format!("pushbench-eval-outputs-{}", std::process::id())));
    eval::output::write_report(&dir.0, &r).unwrap();

    // metrics.md: one table, one row per condition, each cell where it belongs.
    let md = std::fs::read_to_string(dir.0.join("metrics.md")).unwrap();
    let t = markdown_tables(&md);
    assert_eq!(t.len(), 1, "{md}");
    let t = &t[0];
    assert_eq!(t.header.len(), 10, "{:?}", t.header);
    assert_eq!(&t.header[5..8], ["|δ| p50", "|δ| p95", "|δ| p99"]);
    assert_eq!(t.rows.len(), r.conditions.len());
    for (i, c) in r.conditions.iter().enumerate() {
        assert_eq!(t.cell(i, "condition"), c.condition);
        assert_eq!(t.cell(i, "mean max-Q"), format!("{:.4}", c.mean_max_q.unwrap()));
        assert_eq!(t.cell(i, "|δ| p99"), format!("{:.4}", c.abs_td_error_quantiles.as_ref().unwrap()["p99"]));
    }
    assert_eq!(t.cell(1, "condition"), AWKWARD);

    // metrics.csv: as many fields in every record as in the header; the name round-trips.
    let csv = std::fs::read_to_string(dir.0.join("metrics.csv")).unwrap();
    let (header, rows) = csv_records(&csv);
    assert_eq!(rows.len(), r.conditions.len());
    for (row, c) in rows.iter().zip(&r.conditions) {
        assert_eq!(csv_field(&header, row, "condition"), c.condition);
        assert_eq!(csv_field(&header, row, "policy"), r.policy);
        assert_eq!(csv_field(&header, row, "success_rate").parse::<f64>().unwrap(), c.success_rate);
        let max_q: f64 = csv_field(&header, row, "mean_max_q").parse().unwrap();
        assert_eq!(Some(max_q), c.mean_max_q);
    }
    assert_eq!(csv_field(&header, &rows[1], "condition"), AWKWARD);
}
