//! The report's files as a reader gets them: run directories whose variant, condition and
//! failure names hold every character that breaks a table (`|`, `\`, `,`, `"`) and variant names
//! as long as the published sweep's, through `collect` → `build` → `Report::write`; then
//! table.md read by a GFM Markdown parser, table.csv by an RFC 4180 reader, and both SVGs laid
//! out by usvg (a real SVG library: parsing, text shaping with the system's fonts) to check that
//! every text lies inside the canvas and that no two texts overlap.

mod support {
    pub mod tables;
}

use std::path::{Path, PathBuf};

use report::{AGGREGATE_CONDITION, build, collect};
use serde_json::json;
use support::tables::{csv_field, csv_records, markdown_tables};

const AWKWARD_VARIANT: &str = r#"dqn | "double", on \| x"#;
const AWKWARD_CONDITION: &str = r#"wet, "cold" | 2"#;
const FAILURE: &str = r#"NaN in loss | step 5, "td""#;

/// A temporary directory removed on drop.
struct Tmp(PathBuf);

impl Tmp {
    fn new(name: &str) -> Tmp {
        let p = std::env::temp_dir().join(format!("pushbench-report-outputs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Tmp(p)
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A sweep cell as `pushbench sweep` leaves it: run.json, status.json, config, metrics.jsonl
/// with periodic evaluations, cell.json and (unless `error`) eval/metrics.json.
fn write_cell(dir: &Path, variant: &str, seed: u64, conditions: &[(&str, f64)], error: Option<&str>) {
    std::fs::create_dir_all(dir.join("eval")).unwrap();
    let put = |name: &str, v: serde_json::Value| {
        std::fs::write(dir.join(name), serde_json::to_string_pretty(&v).unwrap()).unwrap();
    };
    put(
        "run.json",
        json!({"format":"pushbench-run-v1","spec_version":"push-v1","mujoco_version":"3.17.0",
               "commit":"c0ffee","seed":seed,"action_set":"planar-9","config_source":"configs/dqn.toml"}),
    );
    put("status.json", json!({"state": "complete", "progress": 10, "total": 10}));
    std::fs::write(dir.join("config.toml"), "lr = 0.001\n").unwrap();
    let mut lines = String::new();
    for step in [1000u64, 2000, 3000] {
        let success = (step as f64 / 3000.0) * (0.5 + 0.1 * seed as f64);
        lines += &format!(
            "{}\n",
            json!({"global_step": step, "eval/success_rate": success, "eval/episodic_return": 1.0,
                   "eval/episodic_length": 50.0, "eval/seeds": 5})
        );
    }
    std::fs::write(dir.join("metrics.jsonl"), lines).unwrap();
    let state = if error.is_some() { "failed" } else { "complete" };
    put("cell.json", json!({"sweep":"s","variant":variant,"seed":seed,"state":state,"error":error}));
    if error.is_some() {
        return;
    }
    let q = json!({"p05": 0.01, "p25": 0.05, "p50": 0.1 + 0.01 * seed as f64, "p75": 0.2, "p95": 0.5, "p99": 0.9});
    let conditions: Vec<_> = conditions
        .iter()
        .map(|(name, success)| {
            json!({"condition": name, "episodes": 10, "transitions": 400,
                   "successes": (success * 10.0).round() as u64, "success_rate": success,
                   "success_ci95": [0.0, 1.0], "return_mean": 2.0 * success, "return_ci95": [0.0, 3.0],
                   "reward_terms": {"progress": 1.0, "reach": 0.1, "success": 1.0, "collision": 0.0, "force_spike": 0.0},
                   "collisions_per_episode": 0.5, "force_spikes_per_episode": 1.5, "mean_length": 40.0,
                   "td_error_quantiles": q, "abs_td_error_quantiles": q,
                   "value_bias": 0.25, "mean_max_q": 1.4,
                   "action_histogram": {"hold": 3}, "end_reasons": {"success": 5, "time_limit": 5}})
        })
        .collect();
    put(
        "eval/metrics.json",
        json!({"format":"pushbench-eval-v1","complete":true,"panel":"default",
               "panel_hash":"sha256:aaaa","seeds":[1000,1001],"policy":"dqn","action_set":"planar-9",
               "spec_version":"push-v1","mujoco_version":"3.17.0","gamma":0.98,"bootstrap_source":"target",
               "provenance":{"checkpoint":format!("checkpoints/step-{seed}.safetensors"),
                             "checkpoint_sha256":format!("sha256:ck{seed}"),"commit":"beef"},
               "conditions":conditions}),
    );
}

/// Writes a sweep of `variants` (two complete seeds each) into `root`, plus a failed cell of the
/// first; returns the written report's folder.
fn write_report(root: &Path, variants: &[&str], conditions: &[&str]) -> PathBuf {
    let sweep = root.join("sweep");
    for (i, v) in variants.iter().enumerate() {
        for seed in 0..2u64 {
            let conds: Vec<(&str, f64)> = conditions
                .iter()
                .enumerate()
                .map(|(j, c)| (*c, 0.1 * (i + j) as f64 + 0.05 * seed as f64))
                .collect();
            write_cell(&sweep.join(format!("v{i}/seed-{seed}")), v, seed, &conds, None);
        }
    }
    write_cell(&sweep.join("v0/seed-2"), variants[0], 2, &[], Some(FAILURE));
    let report = build(&collect(&[sweep]).unwrap(), Some(variants[0])).unwrap();
    let out = root.join("out");
    report.write(&out).unwrap();
    out
}

#[test]
fn table_md_and_csv_parse_and_keep_awkward_names() {
    let t = Tmp::new("tables");
    let variants = ["base", AWKWARD_VARIANT];
    let conditions = ["nominal", AWKWARD_CONDITION];
    let out = write_report(&t.0, &variants, &conditions);
    let expected_rows: Vec<(&str, &str)> = variants
        .iter()
        .flat_map(|v| conditions.iter().chain([&AGGREGATE_CONDITION]).map(move |c| (*v, *c)))
        .collect();

    let md = std::fs::read_to_string(out.join("table.md")).unwrap();
    let tables = markdown_tables(&md);
    assert_eq!(tables.len(), 2, "the panel's table and the failed runs' table:\n{md}");
    let main = &tables[0];
    assert_eq!(main.header.len(), 13, "{:?}", main.header);
    assert_eq!(&main.header[7..11], ["length", "|δ| p50", "|δ| p95", "|δ| p99"]);
    let mut found: Vec<(String, String)> = (0..main.rows.len())
        .map(|i| (main.cell(i, "variant").into(), main.cell(i, "condition").into()))
        .collect();
    let mut want: Vec<(String, String)> =
        expected_rows.iter().map(|(v, c)| (v.to_string(), c.to_string())).collect();
    found.sort();
    want.sort();
    assert_eq!(found, want);
    let failed = &tables[1];
    assert_eq!(failed.header, ["variant", "seed", "status", "reason", "directory"]);
    assert_eq!((failed.cell(0, "variant"), failed.cell(0, "status")), ("base", "failed"));
    assert!(failed.cell(0, "reason").contains(FAILURE), "{:?}", failed.rows[0]);

    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let (header, rows) = csv_records(&csv);
    let mut found: Vec<(String, String)> = rows
        .iter()
        .map(|r| (csv_field(&header, r, "variant").into(), csv_field(&header, r, "condition").into()))
        .collect();
    found.sort();
    assert_eq!(found, want);
    for r in &rows {
        assert_eq!(csv_field(&header, r, "baseline"), "base");
        assert_eq!(csv_field(&header, r, "n_used"), "2");
    }
}

// ---------------------------------------------------------------- SVG layout

/// Every text element of an SVG as laid out: its characters and its box on the canvas.
struct Layout {
    width: f32,
    height: f32,
    texts: Vec<(String, usvg::Rect)>,
}

fn fonts() -> std::sync::Arc<usvg::fontdb::Database> {
    let mut db = usvg::fontdb::Database::new();
    db.load_system_fonts();
    // The figures ask for Helvetica, Arial, sans-serif; DejaVu Sans (Debian's fonts-dejavu-core)
    // is the fallback they are sized for, and the widest of the three.
    assert!(
        db.faces().any(|f| f.families.iter().any(|(name, _)| name == "DejaVu Sans")),
        "the SVG layout tests need the DejaVu Sans font (Debian package fonts-dejavu-core)"
    );
    db.set_sans_serif_family("DejaVu Sans");
    std::sync::Arc::new(db)
}

fn layout(svg: &str, fonts: &std::sync::Arc<usvg::fontdb::Database>) -> Layout {
    let opt = usvg::Options { fontdb: fonts.clone(), ..usvg::Options::default() };
    let tree = usvg::Tree::from_str(svg, &opt).unwrap_or_else(|e| panic!("usvg refuses the SVG: {e}"));
    fn walk(g: &usvg::Group, out: &mut Vec<(String, usvg::Rect)>) {
        for node in g.children() {
            match node {
                usvg::Node::Group(g) => walk(g, out),
                usvg::Node::Text(t) => {
                    let s: String = t.chunks().iter().map(|c| c.text()).collect();
                    out.push((s, t.abs_bounding_box()));
                }
                _ => {}
            }
        }
    }
    let mut texts = Vec::new();
    walk(tree.root(), &mut texts);
    assert_eq!(texts.len(), svg.matches("<text").count(), "a text element was dropped (no font?)");
    for (s, b) in &texts {
        assert!(b.width() > 0.0 && b.height() > 0.0, "{s:?} laid out with no glyphs: {b:?}");
    }
    Layout { width: tree.size().width(), height: tree.size().height(), texts }
}

/// Every text inside the canvas; no two texts overlap.
fn assert_texts_fit(name: &str, l: &Layout) {
    for (s, b) in &l.texts {
        assert!(
            b.left() >= 0.0 && b.top() >= 0.0 && b.right() <= l.width && b.bottom() <= l.height,
            "{name}: {s:?} at {b:?} runs off the {}×{} canvas",
            l.width,
            l.height
        );
    }
    for (i, (s, a)) in l.texts.iter().enumerate() {
        for (z, b) in &l.texts[i + 1..] {
            let overlap =
                a.left() < b.right() && b.left() < a.right() && a.top() < b.bottom() && b.top() < a.bottom();
            assert!(!overlap, "{name}: {s:?} at {a:?} overlaps {z:?} at {b:?}");
        }
    }
}

#[test]
fn svg_texts_fit_the_canvas_and_do_not_overlap() {
    let fonts = fonts();
    let t = Tmp::new("svg");
    // The published sweep's names, and two that differ only at their end.
    let variants = [
        "replay-on_target-polyak_double-off",
        "replay-on_target-polyak_double-on",
        "replay-off_target-hard_double-off",
        "a very long variant name, lr = 0.0003, γ = 0.95, n-step 3, Polyak τ = 0.005, double-Q on",
        AWKWARD_VARIANT,
    ];
    let out = write_report(&t.0, &variants, &["nominal", "low-friction, heavy object (mass × 2)"]);

    let curves = layout(&std::fs::read_to_string(out.join("learning_curves.svg")).unwrap(), &fonts);
    assert_texts_fit("learning_curves.svg", &curves);
    // Each legend label is there whole, in its own box.
    for v in variants {
        let label = format!("{v} (n = 2)");
        assert!(curves.texts.iter().any(|(s, _)| *s == label), "no legend label {label:?}");
    }

    let td = layout(&std::fs::read_to_string(out.join("td_quantiles.svg")).unwrap(), &fonts);
    assert_texts_fit("td_quantiles.svg", &td);
    for v in variants {
        assert_eq!(td.texts.iter().filter(|(s, _)| s == v).count(), 2, "row label {v:?} once per facet");
    }

    let heat_svg = std::fs::read_to_string(out.join("heatmap.svg")).unwrap();
    let heat = layout(&heat_svg, &fonts);
    assert_texts_fit("heatmap.svg", &heat);
    // Every row of table.json is a cell: its IQM and its interval, as the table has them (to the
    // two decimals the cell shows; table.json's values are themselves rounded).
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
    let rows = table["panels"][0]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), variants.len() * 3, "two conditions and the aggregate per variant");
    for row in rows {
        let e = &row["success_iqm"];
        let near = |text: &str, want: &serde_json::Value| {
            text.parse::<f64>().is_ok_and(|x| (x - want.as_f64().unwrap()).abs() <= 0.005 + 1e-9)
        };
        let interval = |text: &str| {
            let inner = text.strip_prefix('[').and_then(|t| t.strip_suffix(']'));
            inner
                .and_then(|t| t.split_once(", "))
                .is_some_and(|(a, b)| near(a, &e["ci95"][0]) && near(b, &e["ci95"][1]))
        };
        assert!(heat.texts.iter().any(|(s, _)| near(s, &e["value"])), "no cell for {row}");
        assert!(heat.texts.iter().any(|(s, _)| interval(s)), "no interval for {row}");
    }
    for v in variants {
        assert_eq!(heat.texts.iter().filter(|(s, _)| s == v).count(), 1, "row label {v:?} once");
    }
    // The colour follows the value: the fills of the lowest and the highest cell differ.
    let fills: std::collections::BTreeSet<&str> =
        heat_svg.split("fill=\"#").skip(1).map(|f| &f[..6]).filter(|f| *f != "ffffff").collect();
    assert!(fills.len() > 3, "cells are not coloured by value: {fills:?}");
}

#[test]
fn svgs_of_an_empty_report_fit_too() {
    let fonts = fonts();
    let t = Tmp::new("empty-svg");
    let dir = t.0.join("r");
    write_cell(&dir, "dqn", 0, &[], None);
    std::fs::remove_file(dir.join("eval/metrics.json")).unwrap();
    let report = build(&collect(std::slice::from_ref(&t.0)).unwrap(), None).unwrap();
    assert!(report.panels.is_empty());
    assert_texts_fit("learning_curves.svg", &layout(&report.learning_curves_svg(), &fonts));
    assert_texts_fit("td_quantiles.svg", &layout(&report.td_quantiles_svg(), &fonts));
    assert_texts_fit("heatmap.svg", &layout(&report.heatmap_svg(), &fonts));
}
