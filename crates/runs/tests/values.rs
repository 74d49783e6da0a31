//! The evaluator scores a checkpoint with the values the learner trained with: `DqnValues`
//! (Q and B read from a checkpoint file) against the learner's own audit of the same
//! transitions, with double-Q on and a target network that lags the online one. A batch
//! policy through `runs::evaluate_batched` writes the same evaluation directory as the
//! per-episode path.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use eval::ValueModel;
use gym::Env;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

#[test]
fn the_evaluators_bootstrap_is_the_learners_with_double_q() {
    let config = agent::DqnConfig {
        total_timesteps: 3000,
        learning_starts: 500,
        batch_size: 32,
        hidden: vec![32, 32],
        double_q: true,
        target: agent::TargetConfig::Hard { period: 700 }, // last copy at 2800: target ≠ online at 3000
        ..agent::DqnConfig::default()
    };
    let mut env = task::PushEnv::new().unwrap();
    let mut trainer = agent::Trainer::for_env(&config, &env, 7).unwrap();
    trainer.run_until(&mut env, &task::Condition::nominal(), 3000, |_| {}).unwrap();
    let mut values = runs::DqnValues::from_bytes(&trainer.checkpoint_bytes().unwrap()).unwrap();

    // Transitions of a scripted episode: the states a greedy evaluation would visit.
    let (mut obs, mut next, mut actions, mut rewards, mut terminated) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut policy = task::ScriptedPolicy::new(task::ActionSet::Planar9);
    let mut o = env.reset(1000, &task::Condition::nominal()).unwrap();
    for _ in 0..30 {
        let a = gym::Policy::act(&mut policy, &o).unwrap().index().unwrap();
        let s = env.step(gym::ActionRef::Index(a)).unwrap();
        obs.extend_from_slice(&o);
        next.extend_from_slice(&s.obs);
        actions.push(a);
        rewards.push(s.reward as f32);
        terminated.push(s.terminated);
        if s.done() {
            break;
        }
        o = s.obs;
    }
    let n = actions.len();
    let learner = trainer
        .dqn_mut()
        .audit(&agent::TransitionBatch {
            obs: &obs,
            actions: &actions,
            rewards: &rewards,
            next_obs: &next,
            terminated: &terminated,
        })
        .unwrap();
    let evaluator = values.bootstrap(&next, n);
    let q = values.q_values(&obs, n);
    for i in 0..n {
        assert_eq!(evaluator[i].0, f64::from(learner[i].bootstrap), "B at row {i}");
        assert_eq!(q[i * 9 + actions[i]], f64::from(learner[i].q_sa), "Q(s, a) at row {i}");
        // With double-Q the online net picks: the pick must be the online argmax, which a
        // target-argmax implementation would get wrong somewhere.
        let online: Vec<f64> = values.q_values(&next[i * 21..(i + 1) * 21], 1);
        let online_pick = (0..9).fold(0, |b, k| if online[k] > online[b] { k } else { b });
        assert_eq!(evaluator[i].1, online_pick, "a* at row {i}");
    }
    assert_eq!(values.bootstrap_source(), "target");
}

/// The scripted reference as a batch policy (one instance per panel episode).
struct ScriptedBatch(std::collections::HashMap<u64, task::ScriptedPolicy>);
impl eval::BatchPolicy for ScriptedBatch {
    fn decide(
        &mut self,
        obs: &[f32],
        _: Option<&[u8]>,
        n: usize,
        episodes: &[u64],
    ) -> Result<eval::BatchDecision, String> {
        let d = obs.len() / n;
        let actions = episodes
            .iter()
            .enumerate()
            .map(|(i, id)| {
                let p =
                    self.0.entry(*id).or_insert_with(|| task::ScriptedPolicy::new(task::ActionSet::Planar9));
                gym::Policy::act(p, &obs[i * d..(i + 1) * d])
            })
            .collect::<Result<_, String>>()?;
        Ok(eval::BatchDecision { actions, values: None, width: 0 })
    }
    fn name(&self) -> &str {
        "scripted"
    }
}

#[test]
fn a_batch_policy_writes_what_the_named_policy_writes() {
    let tmp = std::env::temp_dir().join(format!("runs-batched-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let never = AtomicBool::new(false);
    let options = |out: &Path| runs::EvalOptions {
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::EvalOptions::new(&root().join("panels/smoke.toml"), out)
    };
    let (named, batched) = (tmp.join("named"), tmp.join("batched"));
    runs::evaluate(&runs::PolicySpec::Scripted, &options(&named), None, &mut runs::Silent, &never).unwrap();
    let provenance = BTreeMap::new();
    let mut policy = ScriptedBatch(Default::default());
    let mut request = runs::BatchedRequest {
        policy: &mut policy,
        batch: eval::BatchOptions { max_live: 4, gamma: 0.95, pixels: None },
        actions: task::ActionSet::Planar9,
        run_name: None,
        provenance: &provenance,
    };
    runs::evaluate_batched(&mut request, &options(&batched), &mut runs::Silent, &never).unwrap();
    for name in ["metrics.json", "metrics.csv", "metrics.md", "audit.mcap", "status.json"] {
        let (x, y) = (std::fs::read(named.join(name)).unwrap(), std::fs::read(batched.join(name)).unwrap());
        assert!(!x.is_empty() && x == y, "{name} differs");
    }
    // Interrupted: marked so, not passed off as complete.
    let cancelled = AtomicBool::new(true);
    let out = tmp.join("cancelled");
    let err =
        runs::evaluate_batched(&mut request, &options(&out), &mut runs::Silent, &cancelled).unwrap_err();
    assert!(err.to_string().contains("incomplete") || err.to_string().contains("interrupted"), "{err}");
    assert!(!rundir::is_complete(&out));
    let status = std::fs::read_to_string(out.join("status.json")).unwrap();
    assert!(status.contains("interrupted"), "{status}");
}
