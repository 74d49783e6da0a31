//! `pushbench rollout` end to end: JSON lines a user (or another implementation) can replay.

use std::process::Command;

fn pushbench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pushbench"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .output()
        .expect("run pushbench")
}

#[test]
fn rollout_prints_one_json_line_per_step_and_is_reproducible() {
    let args = ["rollout", "--seeds", "3", "--actions", "3,3,1,0,8"];
    let a = pushbench(&args);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = pushbench(&args);
    assert_eq!(a.stdout, b.stdout, "same seed and actions → same bytes");
    let lines: Vec<serde_json::Value> =
        String::from_utf8(a.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 1 + 5, "a reset line and one line per action");
    assert!(lines[0]["reset"]["goal"].is_array());
    let step = &lines[1];
    assert_eq!(step["action_name"], "push_pos_y");
    for field in ["grip_pos", "obj_pos_seen", "goal_minus_obj", "grip_load", "finger_gap"] {
        assert!(!step["obs"][field].is_null(), "obs field {field} missing");
    }
    let terms: f64 = ["progress", "reach", "success", "collision", "force_spike"]
        .iter()
        .map(|t| step["terms"][t].as_f64().unwrap())
        .sum();
    assert!((terms - step["reward"].as_f64().unwrap()).abs() < 1e-12);
    assert_eq!(lines[5]["action_name"], "nudge_neg_y");
}

#[test]
fn rollout_summary_reports_scripted_success() {
    let out = pushbench(&["rollout", "--policy", "scripted", "--seeds", "1000..1010", "--summary"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let last = text.lines().last().unwrap();
    assert!(last.contains("10 seeds: success"), "{last}");
    let pct: f64 = last.split(" = ").nth(1).unwrap().split('%').next().unwrap().parse().unwrap();
    assert!(pct >= 90.0, "{last}");
}

#[test]
fn rollout_bad_input_is_a_clear_error() {
    for (args, needle) in [
        (vec!["rollout", "--actions", "1,99"], "action id 99 is out of range"),
        (vec!["rollout", "--seeds", "9..2"], "empty"),
        (vec!["rollout", "--action-set", "planar-3"], "unknown action set 'planar-3'"),
        (vec!["rollout", "--scene", "/nonexistent.xml"], "/nonexistent.xml"),
        (vec!["rollout", "--init", "{\"gripper\": 1}"], "--init"),
    ] {
        let out = pushbench(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: expected '{needle}' in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
