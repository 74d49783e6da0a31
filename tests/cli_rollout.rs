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

fn json_lines(out: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn rollout_planar_box_pairs_replay_the_discrete_actions_and_report_clipping() {
    // push_pos_x, nudge_pos_x, push_neg_y, hold as box points; then the same ids on planar-9.
    let boxed = pushbench(&[
        "rollout",
        "--seeds",
        "3",
        "--action-set",
        "planar-box",
        "--actions",
        "1,0; 0.25,0;0,-1;0,0",
    ]);
    let discrete = pushbench(&["rollout", "--seeds", "3", "--actions", "1,5,4,0"]);
    let (b, d) = (json_lines(&boxed), json_lines(&discrete));
    assert_eq!(b.len(), 5);
    assert_eq!(b.len(), d.len());
    for (k, (b, d)) in b.iter().zip(&d).enumerate() {
        for field in ["obs", "reward", "terms", "events", "clipped", "state_hash"] {
            assert_eq!(b[field], d[field], "line {k}: {field}");
        }
    }
    assert_eq!(b[2]["action"], serde_json::json!([0.25, 0.0]));
    assert_eq!(b[2]["action_clipped"], false);
    assert!(b[2]["action_id"].is_null(), "a box line names no discrete id");

    let clipped = json_lines(&pushbench(&[
        "rollout",
        "--seeds",
        "3",
        "--action-set",
        "planar-box",
        "--actions",
        "3,-2;1,-1",
    ]));
    assert_eq!(clipped[1]["action"], serde_json::json!([3.0, -2.0]));
    assert_eq!(clipped[1]["action_applied"], serde_json::json!([1.0, -1.0]));
    assert_eq!(clipped[1]["action_clipped"], true);
    assert_eq!(clipped[2]["action_clipped"], false);
    let edge = json_lines(&pushbench(&[
        "rollout",
        "--seeds",
        "3",
        "--action-set",
        "planar-box",
        "--actions",
        "1,-1",
    ]));
    assert_eq!(clipped[1]["obs"], edge[1]["obs"], "(3, -2) plays as (1, -1)");
    assert_eq!(clipped[1]["state_hash"], edge[1]["state_hash"]);
}

#[test]
fn rollout_planar_box_policies_are_seeded_and_stay_in_the_box() {
    let args =
        |seed: &'static str| ["rollout", "--seeds", seed, "--action-set", "planar-box", "--policy", "random"];
    let a = pushbench(&args("8"));
    assert_eq!(a.stdout, pushbench(&args("8")).stdout, "same seed → same bytes");
    let lines = json_lines(&a);
    assert_eq!(lines.len(), 101, "a random policy runs to the time limit");
    let mut values = Vec::new();
    for l in &lines[1..] {
        for v in l["action"].as_array().unwrap() {
            values.push(v.as_f64().unwrap());
        }
        assert_eq!(l["action_clipped"], false);
    }
    assert!(values.iter().all(|v| (-1.0..=1.0).contains(v)));
    assert!(values.iter().any(|v| *v < -0.5) && values.iter().any(|v| *v > 0.5), "spread over the box");
    assert_ne!(lines[1]["action"], json_lines(&pushbench(&args("9")))[1]["action"]);

    // The scripted policy on planar-box plays planar-9's episodes.
    let summary = |set: &str| {
        let out = pushbench(&[
            "rollout",
            "--policy",
            "scripted",
            "--seeds",
            "1000..1003",
            "--action-set",
            set,
            "--summary",
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap().replace(set, "SET")
    };
    assert_eq!(summary("planar-box"), summary("planar-9"));
}

#[test]
fn rollout_planar_box_bad_pairs_are_named() {
    for (actions, needle) in [
        ("1,0;0.5", "pair 2 '0.5' is not two numbers"),
        ("1,0;x,1", "pair 2 'x,1' has 'x', not a number"),
        ("nan,0", "pair 1 'nan,0' has a value that is not finite"),
        ("1,2,3", "pair 1 '1,2,3' is not two numbers"),
    ] {
        let out = pushbench(&["rollout", "--action-set", "planar-box", "--actions", actions]);
        assert!(!out.status.success(), "{actions} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{actions}: expected '{needle}' in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // A pair on a discrete set is not an id.
    let out = pushbench(&["rollout", "--actions", "1,0;0,1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not an action id"));
}
