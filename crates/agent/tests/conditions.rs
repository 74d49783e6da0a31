//! Training conditions through the trainer: episode `i` resets under the condition drawn for
//! `(run seed, i)`, whatever the resume points and however long earlier episodes lasted, and
//! replay keeps each transition's condition.
mod common;

use std::sync::{Arc, Mutex};

use agent::conditions::{TrainingCondition, draw};
use agent::{AgentError, ConditionSchedule, DqnConfig, DqnTrainer, ExplorationConfig};
use common::{Chain, TestEnvError};
use gym::{Env, Step};

const TOTAL: u64 = 2500;

/// The chain, its observation extended by the condition (so the condition shapes what is
/// stored, and a replayed episode under the wrong one would diverge), recording the condition
/// of every reset.
struct Shifted {
    chain: Chain,
    condition: u32,
    resets: Arc<Mutex<Vec<u32>>>,
}

impl Env for Shifted {
    type Condition = u32;
    type Info = ();
    type Error = TestEnvError;
    fn obs_dim(&self) -> usize {
        self.chain.obs_dim() + 1
    }
    fn action_space(&self) -> gym::ActionSpace {
        gym::ActionSpace::Discrete { n: 2 }
    }
    fn reset(&mut self, seed: u64, c: &u32) -> Result<Vec<f32>, TestEnvError> {
        self.resets.lock().unwrap().push(*c);
        self.condition = *c;
        let mut obs = self.chain.reset(seed, &())?;
        obs.push(*c as f32);
        Ok(obs)
    }
    fn step(&mut self, a: gym::ActionRef<'_>) -> Result<Step<()>, TestEnvError> {
        let mut s = self.chain.step(a)?;
        s.obs.push(self.condition as f32);
        Ok(s)
    }
}

struct Drawn {
    list: Vec<TrainingCondition>,
    seed: u64,
}

impl ConditionSchedule<u32> for Drawn {
    fn episode_condition(&self, episode: u64) -> Result<(u32, u32), AgentError> {
        let d = draw(&self.list, self.seed, episode);
        Ok((d.component, d.component))
    }
}

fn config() -> DqnConfig {
    let text = "[[training_conditions]]\nname = \"a\"\nweight = 1\n\
                [[training_conditions]]\nname = \"b\"\nweight = 1\n\
                [[training_conditions]]\nname = \"c\"\nweight = 2\n";
    let with = DqnConfig::from_toml_str(text).unwrap();
    DqnConfig {
        total_timesteps: TOTAL,
        gamma: 0.9,
        batch_size: 16,
        hidden: vec![16],
        learning_starts: 100,
        train_freq: 2,
        replay: agent::ReplayConfig::uniform(true, 600),
        exploration: ExplorationConfig::epsilon(1.0, 0.1, 0.5),
        ..with
    }
}

fn env(time_limit: usize) -> (Shifted, Arc<Mutex<Vec<u32>>>) {
    let resets = Arc::new(Mutex::new(Vec::new()));
    (Shifted { chain: Chain::new(5, time_limit), condition: 0, resets: resets.clone() }, resets)
}

fn schedule(c: &DqnConfig, seed: u64) -> Drawn {
    Drawn { list: c.training_conditions.clone().unwrap(), seed }
}

/// Each replay row's condition tag is the one drawn for its episode.
fn assert_replay_tags_match(t: &DqnTrainer, s: &Drawn) {
    let r = t.replay();
    assert!(r.len() > 100);
    for i in 0..r.len() {
        let [episode, _, condition] = r.tag(i);
        assert_eq!(condition, draw(&s.list, s.seed, u64::from(episode)).component, "row {i}");
    }
}

#[test]
fn episode_conditions_do_not_depend_on_episode_lengths() {
    let c = config();
    let s = schedule(&c, 9);
    let mut seen = Vec::new();
    for time_limit in [9, 3] {
        let (mut e, resets) = env(time_limit);
        let mut t = DqnTrainer::for_env(&c, &e, 9).unwrap();
        t.run_until_scheduled(&mut e, &s, TOTAL, |_| {}).unwrap();
        let resets = resets.lock().unwrap().clone();
        for (i, got) in resets.iter().enumerate() {
            assert_eq!(*got, draw(&s.list, 9, i as u64).component, "episode {i}, time limit {time_limit}");
        }
        assert_replay_tags_match(&t, &s);
        seen.push(resets);
    }
    assert!(seen[1].len() > seen[0].len() + 100, "shorter episodes, more of them: {}", seen[1].len());
    assert_eq!(seen[0][..], seen[1][..seen[0].len()], "episode i's condition is the same in both");
    let counts = (0..3).map(|k| seen[1].iter().filter(|&&c| c == k).count()).collect::<Vec<_>>();
    assert!(counts.iter().all(|&n| n > 50), "every condition is drawn: {counts:?}");
}

#[test]
fn resume_keeps_each_episodes_condition_and_the_bytes() {
    let c = config();
    let s = schedule(&c, 4);
    let (mut e, straight_resets) = env(9);
    let mut straight = DqnTrainer::for_env(&c, &e, 4).unwrap();
    straight.run_until_scheduled(&mut e, &s, TOTAL, |_| {}).unwrap();

    let (mut e, first_resets) = env(9);
    let mut first = DqnTrainer::for_env(&c, &e, 4).unwrap();
    let mut k = 1111;
    first.run_until_scheduled(&mut e, &s, k, |_| {}).unwrap();
    while first.episode_steps() < 2 {
        k += 1;
        first.run_until_scheduled(&mut e, &s, k, |_| {}).unwrap();
    }
    let in_progress = first.progress().episodes;
    let saved = first.state_bytes().unwrap();
    let (mut e2, resumed_resets) = env(9);
    let mut resumed = <DqnTrainer>::from_state_bytes(&saved).unwrap();
    resumed.run_until_scheduled(&mut e2, &s, TOTAL, |_| {}).unwrap();
    assert_eq!(resumed.state_bytes().unwrap(), straight.state_bytes().unwrap(), "resume changed the bytes");
    assert_replay_tags_match(&resumed, &s);

    // The resumed run first replays the in-progress episode under its own condition.
    let mut joined = first_resets.lock().unwrap().clone();
    let after = resumed_resets.lock().unwrap();
    assert_eq!(after[0], draw(&s.list, 4, in_progress).component);
    joined.extend_from_slice(&after[1..]);
    assert_eq!(joined, *straight_resets.lock().unwrap());

    // Non-vacuous: the tags are in the saved state (another schedule, other bytes).
    struct AllC;
    impl ConditionSchedule<u32> for AllC {
        fn episode_condition(&self, _: u64) -> Result<(u32, u32), AgentError> {
            Ok((2, 2))
        }
    }
    let (mut e3, _) = env(9);
    let mut other = DqnTrainer::for_env(&c, &e3, 4).unwrap();
    other.run_until_scheduled(&mut e3, &AllC, TOTAL, |_| {}).unwrap();
    assert_ne!(other.state_bytes().unwrap(), straight.state_bytes().unwrap());
}
