//! The eval driver's two entry points write the same run directory: a policy named by
//! `PolicySpec` and the same policy handed over as a factory (what a Python caller does).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use gym::Policy;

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
        values: None,
        actions: task::ActionSet::Planar9,
        run_name: None,
        provenance: &provenance,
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
