//! A pixel DQN end to end on real push-v1 and MuJoCo's renderer: it trains through the same
//! driver as a state run (the pipelined collector stepping the pixel environment on its second
//! thread), run.json names what it observed and who drew it, and its checkpoint evaluates
//! through the same evaluator, each record's obs_hash the state's and its pixels_hash the
//! frames the policy saw, every TD target recomputing from the log. Fails where no GL context
//! can be made, unless PUSHBENCH_SKIP_VIDEO=1.

#[path = "../../../tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

/// The tiny pixel DQN both end-to-end tests train (Rust here, Python in test_pixels.py).
fn pixels_config() -> String {
    std::fs::read_to_string(root().join("tests/fixtures/tiny-dqn-pixels.toml")).unwrap()
}

#[test]
fn a_pixel_run_trains_records_its_renderer_and_evaluates_through_the_same_evaluator() {
    let test = "a_pixel_run_trains_records_its_renderer_and_evaluates_through_the_same_evaluator";
    if let Err(e) = sim::FrameRenderer::new(&sim::Sim::load_default().unwrap(), 24, 16) {
        common::cannot_run(test, "PUSHBENCH_SKIP_VIDEO", &format!("no offscreen GL context: {e}"));
        return;
    }
    let tmp = std::env::temp_dir().join(format!("runs-pixels-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let config = tmp.join("pixels.toml");
    std::fs::write(&config, pixels_config()).unwrap();
    let run = tmp.join("run");
    let train = runs::TrainOptions {
        eval_every: 800,
        eval_seeds: 1,
        checkpoint_every: 800,
        audit_every: 50,
        audit_rows: 4,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    };
    let never = AtomicBool::new(false);
    let new = runs::NewRun { seed: 1, ..runs::NewRun::new(&config, &run) };
    runs::train(&runs::TrainTarget::New(new), &train, &mut runs::Silent, &never)
        .unwrap_or_else(|e| panic!("{}", runs::error_chain(&e)));
    let meta = rundir::RunMeta::read(&run).unwrap();
    assert_eq!(meta.observation.as_deref(), Some("pixels 24×16 RGB, 2 frames stacked, and proprioception"));
    let renderer = meta.renderer.clone().expect("run.json names the renderer");
    assert_eq!(renderer.split(" / ").count(), 3, "{renderer}");

    let out = tmp.join("eval");
    let opts = runs::EvalOptions {
        scene: root().join(sim::DEFAULT_SCENE),
        threads: 2,
        ..runs::EvalOptions::new(&root().join("panels/smoke.toml"), &out)
    };
    let report =
        runs::evaluate(&runs::PolicySpec::Checkpoint(run.clone()), &opts, None, &mut runs::Silent, &never)
            .unwrap_or_else(|e| panic!("{}", runs::error_chain(&e)));
    assert_eq!(report.provenance.get("renderer"), Some(&renderer));
    assert_eq!(
        report.provenance.get("observation").map(String::as_str),
        Some("pixels 24×16 RGB, 2 frames stacked, and proprioception")
    );
    let records = audit::read_audit(out.join("audit.mcap")).unwrap().transitions;
    assert!(audit::verify(&records).failures.is_empty(), "the TD targets recompute");

    // The first record: obs_hash the state's at reset, pixels_hash the frames the policy saw
    // beside the proprioception (the first frame in both slots, through the condition's camera).
    let panel = eval::Panel::load(root().join("panels/smoke.toml")).unwrap();
    let first = &records[0];
    let condition = panel.conditions.iter().find(|c| c.name == first.condition).unwrap();
    let env = task::PushEnv::with_scene(sim::Sim::load_default().unwrap(), task::ActionSet::Planar9).unwrap();
    let pixels = task::pixels::PixelConfig { width: 24, height: 16, frames: 2 };
    let mut pixel_env = task::pixels::PixelPushEnv::new(env, pixels).unwrap();
    let obs = gym::Env::reset(&mut pixel_env, first.seed, condition).unwrap();
    assert_eq!(obs.len(), task::pixels::proprio_dim() + 24 * 16 * 6);
    assert_eq!(first.obs_hash, audit::obs_hash(pixel_env.state_obs()), "obs_hash is the state's");
    let frames = audit::pixels_hash(pixel_env.stacked());
    assert_eq!(first.pixels_hash.as_deref(), Some(frames.as_str()), "pixels_hash is the frames shown");
    assert!(records.iter().all(|r| r.pixels_hash.is_some() && r.next_pixels_hash.is_some()));

    let _ = std::fs::remove_dir_all(&tmp);
}

/// A frame the scene's offscreen buffer cannot hold is refused at start, naming both sizes,
/// and leaves no run directory.
#[test]
fn a_pixel_run_whose_frames_cannot_be_rendered_is_refused_before_its_directory_exists() {
    let tmp = std::env::temp_dir().join(format!("runs-pixels-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let config = tmp.join("too-wide.toml");
    std::fs::write(&config, pixels_config().replace("width = 24", "width = 700")).unwrap();
    let run = tmp.join("run");
    let opts = runs::TrainOptions { scene: root().join(sim::DEFAULT_SCENE), ..runs::TrainOptions::default() };
    let new = runs::NewRun::new(&config, &run);
    let err = runs::train(&runs::TrainTarget::New(new), &opts, &mut runs::Silent, &AtomicBool::new(false))
        .unwrap_err();
    let chain = runs::error_chain(&err);
    let no_gl = chain.contains("EGL") || chain.contains("GL context");
    assert!(no_gl || (chain.contains("700×16") && chain.contains("640×480")), "{chain}");
    assert!(!run.exists(), "no run directory is left");
    let _ = std::fs::remove_dir_all(&tmp);
}
