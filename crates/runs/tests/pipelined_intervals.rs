//! A pipelined run whose log, evaluation or checkpoint interval ends chunks inside a
//! collection round (not a multiple of `train_freq`) is told that its bytes depend on those
//! intervals; one whose intervals are multiples is not.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

#[derive(Default)]
struct Notes(Vec<String>);

impl runs::Progress for Notes {
    fn note(&mut self, message: &str) {
        self.0.push(message.to_string());
    }
}

fn notes(log_every: u64) -> Vec<String> {
    let tmp =
        std::env::temp_dir().join(format!("runs-pipelined-intervals-{}-{log_every}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let base = std::fs::read_to_string(root().join("tests/fixtures/tiny-dqn.toml")).unwrap();
    let config = tmp.join("config.toml");
    std::fs::write(&config, format!("collector = \"pipelined\"\n{base}")).unwrap();
    let opts = runs::TrainOptions {
        eval_every: 400,
        eval_seeds: 1,
        checkpoint_every: 400,
        log_every,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    };
    let new = runs::NewRun { total_timesteps: Some(400), ..runs::NewRun::new(&config, &tmp.join("run")) };
    let mut progress = Notes::default();
    runs::train(&runs::TrainTarget::New(new), &opts, &mut progress, &AtomicBool::new(false)).unwrap();
    let _ = std::fs::remove_dir_all(&tmp);
    progress.0
}

#[test]
fn intervals_inside_a_round_are_named_in_a_warning() {
    // tiny-dqn trains every 4 steps.
    let warned = notes(250);
    let w = warned.iter().find(|n| n.contains("train_freq")).unwrap_or_else(|| panic!("{warned:?}"));
    assert!(w.contains("--log-every 250") && w.contains("multiple of train_freq 4"), "{w}");
    assert!(!w.contains("--eval-every") && !w.contains("--checkpoint-every"), "{w}");
    let quiet = notes(200);
    assert!(quiet.iter().all(|n| !n.contains("train_freq")), "{quiet:?}");
}
