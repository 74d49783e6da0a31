//! What re-running does, end to end with the real binary on real MuJoCo: a sweep reuses a
//! finished cell only when it is what the grid now asks for (a changed patch, base config or
//! panel is refused, naming the keys; `--rerun-stale` retrains and keeps the old cell; new seeds
//! run beside valid old ones), and `pushbench eval` never replaces a complete evaluation of
//! something else without `--force`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).canonicalize().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pushbench-rerun-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pushbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushbench")).current_dir(root()).args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", text(&o));
    text(&o)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A one-variant sweep in `dir`: base config `base`, panel `panel`, `patch`, `seeds`; 1500 steps.
fn write_sweep(dir: &Path, base: &Path, panel: &Path, patch: &str, seeds: &str) -> PathBuf {
    let f = dir.join("sweep.toml");
    std::fs::write(
        &f,
        format!(
            "name = \"rerun\"\nbase_config = \"{}\"\npanel = \"{}\"\nseeds = {seeds}\ntotal_timesteps = 1500\n\
             eval_every = 1500\neval_seeds = 2\ncheckpoint_every = 1500\npatch = {patch}\n",
            base.display(),
            panel.display()
        ),
    )
    .unwrap();
    f
}

fn sweep(file: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["sweep", s(file), "--out", s(out), "--jobs", "1"];
    args.extend_from_slice(extra);
    pushbench(&args)
}

fn checkpoint(cell: &Path) -> Vec<u8> {
    std::fs::read(cell.join("checkpoints/step-000001500.safetensors")).unwrap()
}

fn tiny() -> PathBuf {
    root().join("tests/fixtures/tiny-dqn.toml")
}

fn smoke() -> PathBuf {
    root().join("panels/smoke.toml")
}

/// Refused before anything starts: the error names the cell and each differing key, and the
/// cell (its checkpoint, its table row) is what it was.
fn assert_refused(file: &Path, out: &Path, cell: &Path, needles: &[&str]) {
    let before = (checkpoint(cell), std::fs::read(out.join("report/table.md")).unwrap());
    let o = sweep(file, out, &[]);
    assert!(!o.status.success(), "a stale cell was reused: {}", text(&o));
    let t = text(&o);
    assert!(t.contains(s(cell)) && t.contains("--rerun-stale"), "{t}");
    for n in needles {
        assert!(t.contains(n), "missing `{n}` in: {t}");
    }
    assert_eq!((checkpoint(cell), std::fs::read(out.join("report/table.md")).unwrap()), before);
}

#[test]
fn a_changed_patch_is_refused_naming_the_key_and_rerun_stale_retrains_keeping_the_old_cell() {
    let d = tmp("patch");
    let out = d.join("out");
    let f = write_sweep(&d, &tiny(), &smoke(), "{ lr = 0.00025 }", "[0]");
    ok(sweep(&f, &out, &[]));
    let cell = out.join("cells/base/seed-0");
    let old = checkpoint(&cell);
    // The same file again reuses the cell.
    assert!(ok(sweep(&f, &out, &[])).contains("1 finished, 0 to run"));

    write_sweep(&d, &tiny(), &smoke(), "{ lr = 0.001 }", "[0]");
    assert_refused(&f, &out, &cell, &["lr: 0.00025 in the cell, 0.001 in the grid"]);
    // The report of the directory lists the cell as stale, not as a row of the grid.
    let r = pushbench(&["report", s(&out), "--out", s(&d.join("report"))]);
    let t = text(&r);
    assert!(t.contains("stale") && t.contains("lr: 0.00025 in the cell, 0.001 in the grid"), "{t}");

    let t = ok(sweep(&f, &out, &["--rerun-stale"]));
    assert!(t.contains("moved 1 stale cell(s)"), "{t}");
    let kept: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_str().unwrap().starts_with("stale-"))
        .collect();
    assert_eq!(kept.len(), 1, "{kept:?}");
    let moved = kept[0].join("cells/base/seed-0");
    assert_eq!(checkpoint(&moved), old, "the old cell is kept whole");
    assert!(std::fs::read_to_string(moved.join("config.toml")).unwrap().contains("lr = 0.00025"));
    assert!(std::fs::read_to_string(cell.join("config.toml")).unwrap().contains("lr = 0.001"));
    assert_ne!(checkpoint(&cell), old, "retrained with the new learning rate");
    // Retrained, the directory is consistent again: the same command reuses it.
    assert!(ok(sweep(&f, &out, &[])).contains("1 finished, 0 to run"));
}

#[test]
fn a_changed_base_config_file_is_refused_naming_the_key() {
    let d = tmp("base");
    let out = d.join("out");
    let base = d.join("base.toml");
    std::fs::copy(tiny(), &base).unwrap();
    let f = write_sweep(&d, &base, &smoke(), "{}", "[0]");
    ok(sweep(&f, &out, &[]));
    let edited = std::fs::read_to_string(&base).unwrap().replace("gamma = 0.98", "gamma = 0.95");
    std::fs::write(&base, edited).unwrap();
    assert_refused(&f, &out, &out.join("cells/base/seed-0"), &["gamma: 0.98 in the cell, 0.95 in the grid"]);
}

#[test]
fn a_changed_panel_is_refused_naming_its_hash() {
    let d = tmp("panel");
    let out = d.join("out");
    let panel = d.join("panel.toml");
    std::fs::copy(smoke(), &panel).unwrap();
    let f = write_sweep(&d, &tiny(), &panel, "{}", "[0]");
    ok(sweep(&f, &out, &[]));
    let edited = std::fs::read_to_string(&panel)
        .unwrap()
        .replace("seeds = [1000, 1001, 1002]", "seeds = [1000, 1001]");
    std::fs::write(&panel, edited).unwrap();
    assert_refused(&f, &out, &out.join("cells/base/seed-0"), &["panel_hash: "]);
}

#[test]
fn new_seeds_run_and_the_old_cells_stay_valid() {
    let d = tmp("seeds");
    let out = d.join("out");
    let f = write_sweep(&d, &tiny(), &smoke(), "{}", "[0]");
    ok(sweep(&f, &out, &[]));
    let seed0 = out.join("cells/base/seed-0");
    // The pool recorded the cell's CPU time from its reaped process; the table shows it.
    let cpu = rundir::read_cell_cpu(&seed0).unwrap().expect("cpu.json");
    assert!(cpu.cpu_s > 0.0 && cpu.processes == 1, "{cpu:?}");
    let table = std::fs::read_to_string(out.join("report/table.md")).unwrap();
    assert!(table.contains("| CPU s/run |"), "{table}");
    let (ck, cell_json) = (checkpoint(&seed0), std::fs::read(seed0.join("cell.json")).unwrap());
    write_sweep(&d, &tiny(), &smoke(), "{}", "[0, 1]");
    let t = ok(sweep(&f, &out, &[]));
    assert!(t.contains("2 cells, 1 finished, 1 to run"), "{t}");
    assert_eq!((checkpoint(&seed0), std::fs::read(seed0.join("cell.json")).unwrap()), (ck, cell_json));
    assert!(rundir::is_complete(&out.join("cells/base/seed-1")));
    // A seed dropped from the list is no longer the grid's: refused, naming it.
    write_sweep(&d, &tiny(), &smoke(), "{}", "[1]");
    let o = sweep(&f, &out, &[]);
    assert!(!o.status.success() && text(&o).contains("seed 0 is not among the grid's seeds"), "{}", text(&o));
}

fn eval(out: &Path, policy: &[&str], extra: &[&str]) -> Output {
    let mut args = vec!["eval"];
    args.extend_from_slice(policy);
    args.extend_from_slice(&["--panel", "panels/smoke.toml", "--out", s(out)]);
    args.extend_from_slice(extra);
    pushbench(&args)
}

fn files(out: &Path) -> Vec<Vec<u8>> {
    ["metrics.json", "metrics.md", "metrics.csv", "audit.mcap", "status.json"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect()
}

#[test]
fn an_evaluation_of_another_policy_into_the_same_directory_is_refused_unless_forced() {
    let d = tmp("eval");
    let out = d.join("eval");
    ok(eval(&out, &["--policy", "scripted"], &[]));
    let first = files(&out);
    let o = eval(&out, &["--policy", "random"], &[]);
    assert!(!o.status.success(), "replaced silently: {}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("policy: scripted in the directory, random in the new evaluation")
            && t.contains("--force"),
        "{t}"
    );
    assert_eq!(files(&out), first, "the refused evaluation touched nothing");
    // The same policy again is idempotent (the demo relies on it): same metrics.
    ok(eval(&out, &["--policy", "scripted"], &[]));
    assert_eq!(std::fs::read(out.join("metrics.json")).unwrap(), first[0]);
    assert!(!out.join(".next").exists(), "the staged pass was moved in");
    // Forced, the other policy replaces it; the old files are kept in previous/.
    ok(eval(&out, &["--policy", "random"], &["--force"]));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["policy"], "random");
    assert_eq!(std::fs::read(out.join("previous/metrics.json")).unwrap(), first[0]);
    assert!(rundir::is_complete(&out));
}
