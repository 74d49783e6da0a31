//! The eval driver's two entry points write the same run directory: a policy named by
//! `PolicySpec` and the same policy handed over as a factory (what a Python caller does).

mod support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use gym::Policy;

use support::CancelAfter;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn options(out: &Path) -> runs::EvalOptions {
    runs::EvalOptions {
        scene: root().join(sim::DEFAULT_SCENE),
        threads: 2,
        ..runs::EvalOptions::new(&root().join("panels/smoke.toml"), out)
    }
}

#[test]
fn a_policy_given_as_a_factory_writes_what_the_named_policy_writes() {
    let tmp = std::env::temp_dir().join(format!("runs-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let never = AtomicBool::new(false);
    let (named, given) = (tmp.join("named"), tmp.join("given"));
    let a = runs::evaluate(&runs::PolicySpec::Scripted, &options(&named), None, &mut runs::Silent, &never)
        .unwrap();
    let factory =
        || -> Box<dyn Policy + Send> { Box::new(task::ScriptedPolicy::new(task::ActionSet::Planar9)) };
    let provenance = BTreeMap::new();
    let request = runs::EvalRequest {
        policy: &factory,
        values: eval::Values::None,
        actions: task::ActionSet::Planar9,
        run_name: None,
        provenance: &provenance,
        pixels: None,
    };
    let b = runs::evaluate_with(&request, &options(&given), None, &mut runs::Silent, &never).unwrap();
    assert!(a.conditions.len() > 1 && a.conditions.iter().all(|c| c.episodes > 0));
    for name in ["metrics.json", "metrics.csv", "audit.mcap", "status.json"] {
        let (x, y) = (std::fs::read(named.join(name)).unwrap(), std::fs::read(given.join(name)).unwrap());
        assert!(!x.is_empty() && x == y, "{name} differs");
    }
    assert!(rundir::is_complete(&given));
    assert_eq!(
        b.provenance.get("panel_path").map(String::as_str),
        Some(root().join("panels/smoke.toml").to_str().unwrap())
    );
    // A video request without a recorder is refused before anything is written.
    let v = runs::EvalOptions { videos: 1, ..options(&tmp.join("videos")) };
    let e = runs::evaluate(&runs::PolicySpec::Scripted, &v, None, &mut runs::Silent, &never).unwrap_err();
    assert!(matches!(e, runs::RunsError::NoVideoRecorder), "{e}");
    assert!(!tmp.join("videos/status.json").exists());
}

fn pass_files(out: &Path) -> Vec<Vec<u8>> {
    ["metrics.json", "metrics.md", "metrics.csv", "audit.mcap", "status.json"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")))
        .collect()
}

/// Re-evaluating the same checkpoint on the same panel is idempotent, and an interruption of
/// that re-evaluation leaves the previous complete result whole (not a mix of two passes).
#[test]
fn an_interrupted_re_evaluation_of_the_same_checkpoint_leaves_the_previous_result_whole() {
    let tmp = std::env::temp_dir().join(format!("runs-reeval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let run = tmp.join("run");
    let never = AtomicBool::new(false);
    let new = runs::NewRun {
        total_timesteps: Some(1000),
        ..runs::NewRun::new(&root().join("tests/fixtures/tiny-dqn.toml"), &run)
    };
    let train = runs::TrainOptions {
        eval_every: 1000,
        eval_seeds: 1,
        checkpoint_every: 1000,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    };
    runs::train(&runs::TrainTarget::New(new), &train, &mut runs::Silent, &never).unwrap();
    let out = run.join("eval");
    let checkpoint = runs::PolicySpec::Checkpoint(run.clone());
    runs::evaluate(&checkpoint, &options(&out), None, &mut runs::Silent, &never).unwrap();
    let before = pass_files(&out);

    let cancel = AtomicBool::new(false);
    let e = runs::evaluate(
        &checkpoint,
        &options(&out),
        None,
        &mut CancelAfter { after: 3, cancel: &cancel },
        &cancel,
    )
    .unwrap_err();
    assert!(matches!(e, runs::RunsError::EvalIncomplete { .. }), "{e}");
    assert!(cancel.load(std::sync::atomic::Ordering::SeqCst));
    assert_eq!(pass_files(&out), before, "the previous complete result is whole");
    assert!(rundir::is_complete(&out));
    let staged = rundir::read_status(&out.join(".next")).unwrap().expect("the interrupted pass is beside it");
    assert_eq!(staged.state, "interrupted");

    // Run again, it completes and replaces the old files with the same bytes.
    runs::evaluate(&checkpoint, &options(&out), None, &mut runs::Silent, &never).unwrap();
    assert_eq!(pass_files(&out), before);
    assert!(!out.join(".next").exists());
    assert_eq!(std::fs::read(out.join("previous/metrics.json")).unwrap(), before[0]);

    // Another policy into that directory is refused, naming what differs; forced, it replaces.
    let e = runs::evaluate(&runs::PolicySpec::Scripted, &options(&out), None, &mut runs::Silent, &never)
        .unwrap_err();
    let text = runs::error_chain(&e);
    assert!(
        matches!(e, runs::RunsError::EvalWouldReplace { .. })
            && text.contains("checkpoint_sha256: sha256:")
            && text.contains("absent in the new evaluation"),
        "{text}"
    );
    assert_eq!(pass_files(&out), before);
    let forced = runs::EvalOptions { force: true, ..options(&out) };
    let r = runs::evaluate(&runs::PolicySpec::Scripted, &forced, None, &mut runs::Silent, &never).unwrap();
    assert_eq!(r.policy, "scripted");
    assert_eq!(std::fs::read(out.join("previous/metrics.json")).unwrap(), before[0]);
}
