//! Fault injection across the harness: crashes, damaged files, bad configs, broken scenes,
//! unstable physics, full or unwritable disks, concurrent sweeps. Each case asserts the specific
//! error or recovery, not merely "did not crash". (Checkpoint corruption and kill -9 during
//! training are in cli_train_eval.rs; truncated and bit-flipped MCAP files in the audit crate.)

mod tables;

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pushbench-faults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pushbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushbench")).current_dir(root()).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let o = pushbench(args);
    assert!(!o.status.success(), "{args:?} should fail");
    let e = stderr(&o);
    assert!(!e.contains("panicked"), "{args:?} panicked: {e}");
    for n in needles {
        assert!(e.contains(n), "{args:?}: expected '{n}' in:\n{e}");
    }
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// `text` with the value of the first `key = …` line replaced by `value` (panics if absent, so
/// a case can never silently test the unmodified file).
fn set_key(text: &str, key: &str, value: &str) -> String {
    let prefix = format!("{key} =");
    let mut done = false;
    let out: Vec<String> = text
        .lines()
        .map(|l| {
            if !done && l.trim_start().starts_with(&prefix) {
                done = true;
                format!("{prefix} {value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(done, "no `{key} =` line to replace");
    out.join("\n")
}

#[test]
fn bad_agent_configs_name_file_and_field() {
    let dir = tmp("configs");
    let base = std::fs::read_to_string(root().join("configs/dqn.toml")).unwrap();
    let cases = [
        ("malformed.toml", set_key(&base, "gamma", "= 0.98"), vec!["malformed.toml", "line"]),
        ("unknown.toml", base.replacen("gamma =", "gama =", 1), vec!["unknown.toml", "gama"]),
        ("type.toml", set_key(&base, "batch_size", "\"big\""), vec!["type.toml", "batch_size"]),
        ("capacity.toml", set_key(&base, "capacity", "-5"), vec!["capacity.toml", "capacity"]),
        ("gamma.toml", set_key(&base, "gamma", "1.5"), vec!["gamma.toml", "gamma"]),
        ("nan.toml", set_key(&base, "lr", "nan"), vec!["nan.toml", "lr"]),
        ("scale.toml", base.replacen("0.04,", "-0.04,", 1), vec!["scale.toml", "obs_scale"]),
        // A replay that cannot fit: refused before allocating, with both sizes, not an abort.
        (
            "huge.toml",
            set_key(&base, "capacity", "100000000000"),
            vec!["huge.toml", "replay.capacity", "33.0 TB", "available"],
        ),
    ];
    for (name, text, needles) in cases {
        assert_ne!(text, base, "{name}: the edit must change the file");
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        let out = dir.join(format!("run-{name}"));
        fails_with(&["train", "--config", p(&f), "--out", p(&out)], &needles);
        assert!(!out.join("run.json").exists(), "{name}: a refused config must not leave a run behind");
    }
    fails_with(
        &["train", "--config", "/nonexistent/dqn.toml", "--out", p(&dir.join("x"))],
        &["/nonexistent/dqn.toml"],
    );
    // DQN on the continuous action set: refused by name, before a run directory exists.
    let out = dir.join("run-box");
    fails_with(
        &["train", "--config", "configs/dqn.toml", "--action-set", "planar-box", "--out", p(&out)],
        &["planar-box", "continuous", "planar-9"],
    );
    assert!(!out.exists(), "a refused action set must not leave a run behind");
}

#[test]
fn bad_panels_and_sweeps_name_file_condition_and_field() {
    let dir = tmp("panels");
    let smoke = std::fs::read_to_string(root().join("panels/smoke.toml")).unwrap();
    let cases = [
        (
            "empty-seeds.toml",
            smoke.replace("seeds = [1000, 1001, 1002]", "seeds = []"),
            vec!["empty-seeds.toml", "seeds"],
        ),
        (
            "neg-friction.toml",
            smoke.replace("friction_scale = 0.3", "friction_scale = -0.3"),
            vec!["friction-x0.3", "friction_scale"],
        ),
        (
            "zero-friction.toml",
            smoke.replace("friction_scale = 0.3", "friction_scale = 0.0"),
            vec!["friction_scale"],
        ),
        ("typo.toml", smoke.replace("friction_scale = 0.3", "friction_scle = 0.3"), vec!["friction_scle"]),
        ("nan.toml", smoke.replace("friction_scale = 0.3", "obs_noise_std = nan"), vec!["obs_noise_std"]),
        (
            "huge-panel.toml",
            smoke.replace("seeds = [1000, 1001, 1002]", "seeds = { start = 0, count = 100000000 }"),
            vec!["seeds", "100000000"],
        ),
    ];
    for (name, text, needles) in cases {
        assert_ne!(text, smoke, "{name}: the edit must change the file");
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        let mut needles = needles.clone();
        needles.push(name);
        fails_with(
            &["eval", "--policy", "scripted", "--panel", p(&f), "--out", p(&dir.join("out"))],
            &needles,
        );
    }
    let sweep = std::fs::read_to_string(root().join("sweeps/smoke.toml")).unwrap();
    for (name, text, needle) in [
        ("grid-seeds.toml", sweep.replace("seeds = [0, 1]", "seeds = []"), "seeds"),
        ("grid-key.toml", sweep.replace("double_q = true", "double_qq = true"), "double_qq"),
        ("grid-field.toml", sweep.replace("eval_every = 1000", "eval_evry = 1000"), "eval_evry"),
    ] {
        assert_ne!(text, sweep, "{name}: the edit must change the file");
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        fails_with(&["sweep", p(&f), "--out", p(&dir.join("sweep-out"))], &[name, needle]);
    }
}

#[test]
fn broken_scenes_are_named() {
    let dir = tmp("scenes");
    let scene = std::fs::read_to_string(root().join("models/push/scene.xml")).unwrap();
    for (name, text, needles) in [
        ("truncated.xml", scene[..scene.len() / 2].to_string(), vec!["truncated.xml"]),
        (
            "no-object.xml",
            scene.replace("name=\"object\"", "name=\"block\""),
            vec!["no-object.xml", "body", "'object'"],
        ),
        ("no-goal.xml", scene.replace("name=\"goal\"", "name=\"target\""), vec!["site", "'goal'"]),
        ("no-joint.xml", scene.replace("<joint name=\"z\"", "<joint name=\"lift\""), vec!["joint", "'z'"]),
    ] {
        assert_ne!(text, scene, "{name}: the edit must change the file");
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        fails_with(&["rollout", "--scene", p(&f), "--actions", "0"], &needles);
    }
}

/// The shipped scene with an absurd, unlimited actuator gain: every episode blows up.
fn unstable_scene(dir: &Path) -> PathBuf {
    let scene = std::fs::read_to_string(root().join("models/push/scene.xml")).unwrap();
    let bad = scene.replace("kp=\"5000\" kv=\"100\" forcerange=\"-150 150\"", "kp=\"1e9\" kv=\"100\"");
    assert_ne!(bad, scene);
    // Keep the file next to the real one's meshes-free folder layout: a scene has no assets.
    let f = dir.join("unstable.xml");
    std::fs::write(&f, bad).unwrap();
    f
}

#[test]
fn instability_ends_episodes_as_unstable_and_runs_continue() {
    let dir = tmp("unstable");
    let scene = unstable_scene(&dir);
    let out = dir.join("eval");
    let o = pushbench(&[
        "eval",
        "--policy",
        "scripted",
        "--panel",
        "panels/smoke.toml",
        "--scene",
        p(&scene),
        "--out",
        p(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["complete"], true);
    for c in m["conditions"].as_array().unwrap() {
        assert_eq!(c["end_reasons"]["unstable"], 3, "every episode counted as unstable: {c}");
        assert_eq!(c["success_rate"], 0.0);
    }
    // Training on it goes on too: every episode ends unstable, the run completes.
    let run = dir.join("run");
    let o = pushbench(&[
        "train",
        "--config",
        "tests/fixtures/tiny-dqn.toml",
        "--total-timesteps",
        "400",
        "--eval-seeds=2",
        "--scene",
        p(&scene),
        "--out",
        p(&run),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(run.join("status.json")).unwrap().contains("complete"));
    let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let line: serde_json::Value = serde_json::from_str(metrics.lines().next().unwrap()).unwrap();
    let (len, episodes) =
        (line["charts/episodic_length"].as_f64().unwrap(), line["charts/episodes"].as_u64().unwrap());
    assert!(len < 2.0 && episodes > 100, "episodes end at the first move (unstable): {metrics}");
}

#[test]
fn unwritable_or_full_outputs_fail_clearly_and_keep_earlier_results() {
    let dir = tmp("disk");
    // Not writable even for root: a folder under /proc.
    fails_with(
        &["eval", "--policy", "scripted", "--panel", "panels/smoke.toml", "--out", "/proc/pushbench-out"],
        &["/proc/pushbench-out"],
    );
    // A full disk mid-run: the audit log lands on /dev/full, which fails every write (ENOSPC).
    let out = dir.join("eval");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("metrics.md"), "earlier result\n").unwrap();
    std::os::unix::fs::symlink("/dev/full", out.join("audit.mcap")).unwrap();
    fails_with(
        &["eval", "--policy", "scripted", "--panel", "panels/smoke.toml", "--out", p(&out)],
        &["audit.mcap", "No space left"],
    );
    assert_eq!(
        std::fs::read_to_string(out.join("previous/metrics.md")).unwrap(),
        "earlier result\n",
        "earlier results intact, moved aside"
    );
    assert!(!out.join("metrics.md").exists(), "no stale table next to a failed pass");
    assert!(!out.join("metrics.json").exists(), "no metrics.json passes for complete");
    let status = std::fs::read_to_string(out.join("status.json")).unwrap_or_default();
    assert!(!status.contains("complete"), "{status}");
}

/// Starts `pushbench ARGS` in its own process group and returns it.
fn spawn_group(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_pushbench"))
        .current_dir(root())
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap()
}

fn kill_group(child: &mut std::process::Child) {
    let pgid = child.id() as i32;
    // SAFETY: signalling a process group we created.
    unsafe {
        libc_kill(-pgid, 9);
    }
    let _ = child.wait();
}

unsafe extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

fn wait_until(what: &str, secs: u64, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(secs), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_killed_evaluation_is_marked_incomplete_and_its_audit_log_is_readable() {
    let dir = tmp("eval-kill");
    let out = dir.join("eval");
    let mut child = spawn_group(&[
        "eval",
        "--policy",
        "scripted",
        "--panel",
        "panels/default.toml",
        "--threads",
        "1",
        "--out",
        p(&out),
    ]);
    wait_until("the audit log to hold a chunk", 60, || {
        std::fs::metadata(out.join("audit.mcap")).map(|m| m.len() > 600_000).unwrap_or(false)
    });
    kill_group(&mut child);
    assert!(!out.join("metrics.json").exists(), "a killed evaluation has no metrics.json");
    let status = std::fs::read_to_string(out.join("status.json")).unwrap();
    assert!(status.contains("running"), "status says it never finished: {status}");
    let o = pushbench(&["audit", p(&out.join("audit.mcap"))]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("incomplete") || e.contains("lost"), "the reader says the file was cut: {e}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("nominal"), "records before the cut are read");
    // Re-running replaces it with a complete one.
    let o = pushbench(&["eval", "--policy", "scripted", "--panel", "panels/smoke.toml", "--out", p(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(out.join("status.json")).unwrap().contains("complete"));
}

fn sweep_file(dir: &Path, steps: u64) -> PathBuf {
    let text = std::fs::read_to_string(root().join("sweeps/smoke.toml"))
        .unwrap()
        .replace("total_timesteps = 2000", &format!("total_timesteps = {steps}"));
    assert!(text.contains(&format!("total_timesteps = {steps}")), "sweeps/smoke.toml changed shape");
    let f = dir.join("sweep.toml");
    std::fs::write(&f, text).unwrap();
    f
}

#[test]
fn a_killed_sweep_costs_at_most_its_running_cells_and_ends_with_the_same_table() {
    let dir = tmp("sweep-kill");
    let grid = sweep_file(&dir, 6000);
    let straight = dir.join("straight");
    let o = pushbench(&["sweep", p(&grid), "--out", p(&straight), "--jobs", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let crashed = dir.join("crashed");
    let mut child = spawn_group(&["sweep", p(&grid), "--out", p(&crashed), "--jobs", "2"]);
    let first_cell = crashed.join("cells/double-off/seed-0/trainer_state.json");
    wait_until("a cell to save state", 120, || first_cell.exists());
    kill_group(&mut child); // the sweep and its running cells, all at once
    let o = pushbench(&["sweep", p(&grid), "--out", p(&crashed), "--jobs", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The same results; the killed cells' processes add CPU time, so that column may differ.
    assert_eq!(tables::result_rows(&straight), tables::result_rows(&crashed));
}

#[test]
fn a_second_sweep_on_the_same_directory_is_refused() {
    let dir = tmp("sweep-lock");
    let grid = sweep_file(&dir, 20000);
    let out = dir.join("out");
    let mut first = spawn_group(&["sweep", p(&grid), "--out", p(&out), "--jobs", "1"]);
    wait_until("the first sweep to start a cell", 60, || {
        out.join("cells/double-off/seed-0/cell.json").exists()
    });
    fails_with(&["sweep", p(&grid), "--out", p(&out)], &["another sweep is running"]);
    // A cell being run elsewhere is refused too.
    fails_with(
        &["sweep-cell", p(&grid), "--out", p(&out), "--index", "0"],
        &["being run by another process"],
    );
    kill_group(&mut first);
}
