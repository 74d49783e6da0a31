//! Train → checkpoint → resume → evaluate, end to end on real MuJoCo with the real binary.
//! Includes the crash test: a run killed with SIGKILL at several points and resumed ends with
//! the same bytes as a run straight through.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pushbench-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn pushbench() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pushbench"));
    c.current_dir(root());
    c
}

const TRAIN: [&str; 12] = [
    "train",
    "--config",
    "tests/fixtures/tiny-dqn.toml",
    "--seed",
    "7",
    "--total-timesteps",
    "6000",
    "--checkpoint-every",
    "500",
    "--eval-every",
    "2000",
    "--eval-seeds=3",
];

fn train(out: &Path) {
    let o = pushbench().args(TRAIN).args(["--log-every", "250", "--out"]).arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn state_step(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("trainer_state.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["env_steps"].as_u64())
        .unwrap_or(0)
}

#[test]
fn a_run_killed_and_resumed_ends_with_the_same_bytes_as_a_straight_run() {
    let straight = tmp("straight");
    train(&straight);
    let crashed = tmp("crashed");
    let mut kills = 0;
    let mut first = true;
    for kill_after in [1000u64, 2500, 4000] {
        let mut cmd = pushbench();
        if first {
            cmd.args(TRAIN).args(["--log-every", "250", "--out"]).arg(&crashed);
        } else {
            cmd.arg("train").arg("--resume").arg(&crashed);
            cmd.args([
                "--checkpoint-every",
                "500",
                "--eval-every",
                "2000",
                "--eval-seeds=3",
                "--log-every",
                "250",
            ]);
        }
        first = false;
        let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        let t0 = Instant::now();
        loop {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            if state_step(&crashed) >= kill_after {
                child.kill().unwrap(); // SIGKILL: no chance to clean up
                child.wait().unwrap();
                kills += 1;
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(120), "training hung");
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    let o = pushbench()
        .args(["train", "--resume"])
        .arg(&crashed)
        .args(["--checkpoint-every", "500", "--eval-every", "2000", "--eval-seeds=3", "--log-every", "250"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(kills >= 2, "the test must actually kill the run mid-way ({kills} kills)");
    for f in ["checkpoints/step-000006000.safetensors", "trainer_state.safetensors", "metrics.jsonl"] {
        let a = std::fs::read(straight.join(f)).unwrap();
        let b = std::fs::read(crashed.join(f)).unwrap();
        assert!(a == b, "{f} differs between the straight and the killed-and-resumed run");
    }
    let status = std::fs::read_to_string(crashed.join("status.json")).unwrap();
    assert!(status.contains("complete"), "{status}");
    // The event files, cut at any point by the kills: every (tag, step) once, with the straight
    // run's values (charts/SPS is wall-clock).
    let board = |dir: &Path| {
        let folder = dir.join("tensorboard");
        let files: Vec<PathBuf> = std::fs::read_dir(&folder).unwrap().map(|e| e.unwrap().path()).collect();
        assert_eq!(files.len(), 1, "{}: {files:?}", folder.display());
        let (events, _) = tfevents::read_events(&files[0]).unwrap();
        let mut seen = std::collections::BTreeMap::new();
        for e in &events[1..] {
            for s in &e.scalars {
                let value = if s.tag == "charts/SPS" { 0.0 } else { s.value };
                assert!(
                    seen.insert((s.tag.clone(), e.step), value.to_bits()).is_none(),
                    "{} at {} twice",
                    s.tag,
                    e.step
                );
            }
        }
        seen
    };
    assert_eq!(board(&crashed), board(&straight));

    // Sampled replay minibatches were audited: records that verify on their own fields.
    let train_audit = straight.join("train-audit-from-000000000.mcap");
    let o = pushbench().arg("audit").arg(&train_audit).arg("--verify").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("all agree") && text.contains("16 records"), "{text}");
    let o = pushbench().arg("audit").arg(&train_audit).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("replay  nominal"), "source names the condition");

    // A new run into an existing run directory is refused, not overwritten.
    let o = pushbench().args(TRAIN).arg("--out").arg(&straight).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("already holds a run"));

    // Evaluate the checkpoint on the smoke panel: values present, provenance recorded.
    let eval_dir = straight.join("eval");
    let o = pushbench()
        .args(["eval", "--panel", "panels/smoke.toml", "--threads", "2", "--checkpoint"])
        .arg(&straight)
        .arg("--out")
        .arg(&eval_dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8(o.stdout).unwrap();
    assert!(table.contains("| nominal |"), "{table}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(eval_dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["complete"], true);
    assert_eq!(m["policy"], "dqn");
    assert!(m["conditions"][0]["td_error_quantiles"]["p50"].is_f64());
    assert!(m["provenance"]["checkpoint_sha256"].as_str().unwrap().starts_with("sha256:"));

    // `audit --traps` counts, per condition, the truncated episodes stuck in a repeating tail.
    let o =
        pushbench().arg("audit").arg(eval_dir.join("audit.mcap")).args(["--traps", "5"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().skip(1).take(3).map(|l| l.split_whitespace().collect()).collect();
    assert!(text.starts_with("condition") && rows.iter().any(|r| r[0] == "nominal"), "{text}");
    let listed = text.lines().filter(|l| l.starts_with("episode ")).count();
    let mut trapped = 0;
    for r in &rows {
        let n: Vec<usize> = r[1..].iter().map(|x| x.parse().unwrap()).collect();
        assert!(n[0] == 3 && n[2] <= n[1] && n[1] <= n[0], "episodes ≥ truncated ≥ trapped: {text}");
        trapped += n[2];
    }
    assert_eq!(trapped, listed, "{text}");

    // A bit-flipped or truncated checkpoint is refused by its hash, never loaded.
    let ck = straight.join("checkpoints/step-000006000.safetensors");
    let bytes = std::fs::read(&ck).unwrap();
    for (name, damaged) in [
        ("flipped", {
            let mut b = bytes.clone();
            let i = b.len() / 2;
            b[i] ^= 0x01;
            b
        }),
        ("truncated", bytes[..bytes.len() - 100].to_vec()),
    ] {
        let dir = tmp(name);
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("ck.safetensors");
        std::fs::write(&f, damaged).unwrap();
        std::fs::copy(ck.with_extension("json"), f.with_extension("json")).unwrap();
        let o = pushbench()
            .args(["eval", "--panel", "panels/smoke.toml", "--checkpoint"])
            .arg(&f)
            .arg("--out")
            .arg(dir.join("eval"))
            .output()
            .unwrap();
        assert!(!o.status.success(), "{name} checkpoint must be refused");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("corrupt or truncated"), "{name}: {err}");
    }
}

#[test]
fn scripted_evaluation_marks_value_columns_absent() {
    let dir = tmp("scripted");
    let o = pushbench()
        .args(["eval", "--policy", "scripted", "--panel", "panels/smoke.toml", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).unwrap()).unwrap();
    assert!(m["conditions"][0]["td_error_quantiles"].is_null());
    assert!(m["conditions"][0]["value_bias"].is_null());
    let md = std::fs::read_to_string(dir.join("metrics.md")).unwrap();
    assert!(md.contains("absent"));
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3);
}

/// The trained bytes do not depend on how many threads the matrix products use: the published
/// network size (where matrixmultiply does split the products) trained with 1, 2 and 3 threads,
/// under a distribution of training conditions (so which episode got which condition, kept in
/// the replay tags of the state file, does not depend on them either).
#[test]
fn product_threads_do_not_change_the_trained_bytes() {
    let dir = tmp("gemm-threads");
    std::fs::create_dir_all(&dir).unwrap();
    let fixture = std::fs::read_to_string(root().join("tests/fixtures/tiny-dqn.toml")).unwrap();
    let wide = fixture
        .replace("batch_size = 32", "batch_size = 256")
        .replace("hidden = [32, 32]", "hidden = [256, 256]");
    assert_ne!(wide, fixture, "tests/fixtures/tiny-dqn.toml changed shape");
    let wide = wide
        + "\n[[training_conditions]]\nname = \"nominal\"\n[[training_conditions]]\nname = \"randomized\"\n\
           friction_scale = { min = 0.3, max = 2.0 }\ncamera_translation = { min = [-0.02, -0.02, 0], max = [0.02, 0.02, 0] }\n";
    let sequential = dir.join("wide.toml");
    std::fs::write(&sequential, &wide).unwrap();
    // The pipelined collector adds a thread of its own; its bytes must not depend on the
    // product threads either (nor on which of its two threads finishes a round first).
    let pipelined = dir.join("wide-pipelined.toml");
    std::fs::write(&pipelined, format!("collector = \"pipelined\"\n{wide}")).unwrap();
    let run = |config: &Path, threads: &str| {
        let name = config.file_stem().unwrap().to_string_lossy();
        let out = dir.join(format!("{name}-threads-{threads}"));
        let o = pushbench()
            .env("MATMUL_NUM_THREADS", threads)
            .args([
                "train",
                "--seed",
                "3",
                "--total-timesteps",
                "2000",
                "--eval-every",
                "0",
                "--eval-seeds=1",
            ])
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(out.join("trainer_state.safetensors")).unwrap()
    };
    let mut first = Vec::new();
    for config in [&sequential, &pipelined] {
        let one = run(config, "1");
        assert!(one == run(config, "2"), "{}: 2 product threads changed the trained bytes", config.display());
        assert!(one == run(config, "3"), "{}: 3 product threads changed the trained bytes", config.display());
        first.push(one);
    }
    assert!(first[0] != first[1], "the collector setting reaches the trainer");
}
