//! The scripted reference policy solves push-v1: all 50 nominal seeds, as the README says.

use gym::{Env, Policy};
use task::{ActionSet, Condition, EndReason, PushEnv, ScriptedPolicy};

#[test]
fn scripted_policy_succeeds_on_all_50_nominal_seeds() {
    let mut env = PushEnv::new().unwrap();
    let mut policy = ScriptedPolicy::new(ActionSet::Planar9);
    let nominal = Condition::nominal();
    let (mut successes, mut steps, mut collisions, mut spikes) = (0, 0, 0, 0);
    let mut failures = Vec::new();
    for seed in 1000..1050u64 {
        let mut obs = env.reset(seed, &nominal).unwrap();
        policy.reset(seed);
        loop {
            let s = env.step(policy.act(&obs).unwrap().as_ref()).unwrap();
            collisions += usize::from(s.info.events.collision_onset);
            spikes += usize::from(s.info.events.force_spike_onset);
            steps += 1;
            obs = s.obs;
            if let Some(end) = s.info.end {
                if end == EndReason::Success {
                    successes += 1;
                } else {
                    failures.push((seed, end, s.info.goal_distance));
                }
                break;
            }
        }
    }
    eprintln!(
        "scripted: {successes}/50 successes, {:.1} actions/episode, {collisions} collisions, {spikes} force spikes; failures {failures:?}",
        steps as f64 / 50.0
    );
    assert_eq!(successes, 50, "{successes}/50 successes; failures: {failures:?}");
}
