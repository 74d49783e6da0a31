//! The continuous set `planar-box` on real MuJoCo: it must play the discrete sets' episodes bit
//! for bit where its action is a discrete action's point (docs/push-v1.md: `push_pos_x` is
//! a = (1, 0), a nudge is ±0.25), clip and report out-of-box values, keep the workspace clip,
//! and refuse bad input with named errors.

use gym::{ActionRef, Env, Policy, Step};
use task::{ActionSet, Condition, HOME, PushEnv, RandomPolicy, ScriptedPolicy, Start, StepInfo, TaskError};

fn env(set: ActionSet) -> PushEnv {
    PushEnv::with_scene(sim::Sim::load_default().unwrap(), set).unwrap()
}

fn id(name: &str) -> usize {
    ActionSet::Planar9.id_of(name).unwrap()
}

/// Everything a learner or a log sees of a step, as bits: observation, reward, every info
/// value, and the MuJoCo state hash after it.
fn fingerprint(s: &Step<StepInfo>, env: &PushEnv) -> (Vec<u32>, u64, bool, bool, String, u64) {
    (
        s.obs.iter().map(|v| v.to_bits()).collect(),
        s.reward.to_bits(),
        s.terminated,
        s.truncated,
        format!("{:?}", s.info),
        env.sim().state_hash(),
    )
}

/// A mixed sequence of planar-9 ids: every action, coarse runs that reach the block and the
/// workspace edge, nudges, holds.
fn mixed_ids() -> Vec<usize> {
    let mut ids = Vec::new();
    for k in 0..100 {
        ids.push(match k {
            0..=5 => id("push_pos_y"),
            6..=9 => id("nudge_pos_x"),
            10..=17 => id("push_pos_x"),
            18..=21 => id("nudge_neg_y"),
            22..=24 => id("hold"),
            25..=29 => id("push_neg_x"),
            30..=47 => id("push_neg_y"),
            _ => (k * 7 + 3) % 9,
        });
    }
    ids
}

#[test]
fn box_points_of_the_discrete_actions_replay_planar_9_bit_for_bit_over_whole_episodes() {
    for seed in [3u64, 42, 1000] {
        let mut discrete = env(ActionSet::Planar9);
        let mut continuous = env(ActionSet::PlanarBox);
        let cond = Condition::nominal();
        let o_d = discrete.reset(seed, &cond).unwrap();
        let o_c = continuous.reset(seed, &cond).unwrap();
        assert_eq!(o_d, o_c);
        let (mut steps, mut clipped, mut touching) = (0, 0, 0);
        for a in mixed_ids() {
            let point = ActionSet::Planar9.get(a).unwrap().box_action;
            let d = discrete.step(ActionRef::Index(a)).unwrap();
            let c = continuous.step(ActionRef::Vector(&point)).unwrap();
            assert_eq!(fingerprint(&d, &discrete), fingerprint(&c, &continuous), "seed {seed} step {steps}");
            assert!(!c.info.action_clipped);
            assert_eq!(c.info.action, point);
            steps += 1;
            clipped += usize::from(c.info.clipped);
            touching += usize::from(c.obs[18] > 0.5);
            if d.done() {
                break;
            }
        }
        eprintln!(
            "seed {seed}: {steps} identical steps, {clipped} at the workspace edge, {touching} touching"
        );
        assert!(steps >= 50 && clipped > 0, "seed {seed}: {steps} steps compared, {clipped} clipped");
    }
}

#[test]
fn named_points_are_the_discrete_actions() {
    let set = ActionSet::Planar9;
    assert_eq!(set.get(id("hold")).unwrap().box_action, [0.0, 0.0]);
    assert_eq!(set.get(id("push_pos_x")).unwrap().box_action, [1.0, 0.0]);
    assert_eq!(set.get(id("nudge_pos_x")).unwrap().box_action, [0.25, 0.0]);
    assert_eq!(set.get(id("nudge_neg_y")).unwrap().box_action, [0.0, -0.25]);
    // (0.25, 0) from the box equals nudge_pos_x, independent of the mapping above.
    let mut discrete = env(ActionSet::Planar9);
    let mut continuous = env(ActionSet::PlanarBox);
    discrete.reset(7, &Condition::nominal()).unwrap();
    continuous.reset(7, &Condition::nominal()).unwrap();
    for _ in 0..5 {
        let d = discrete.step(ActionRef::Index(id("nudge_pos_x"))).unwrap();
        let c = continuous.step(ActionRef::Vector(&[0.25, 0.0])).unwrap();
        assert_eq!(fingerprint(&d, &discrete), fingerprint(&c, &continuous));
    }
}

#[test]
fn a_box_action_moves_the_target_by_two_centimetres_per_unit() {
    let mut env = env(ActionSet::PlanarBox);
    let start = Start { gripper: HOME, object_pos: [0.1, 0.1, 0.025], object_yaw: 0.0, goal: [-0.1, 0.1] };
    env.reset_to(&start, &Condition::nominal(), 0).unwrap();
    let a = [0.3f32, -0.7f32];
    let s = env.step(ActionRef::Vector(&a)).unwrap();
    let t = env.sim().gripper_target();
    assert!((t[0] - (HOME[0] + 0.006)).abs() < 1e-9, "x target {}", t[0]);
    assert!((t[1] - (HOME[1] - 0.014)).abs() < 1e-9, "y target {}", t[1]);
    assert_eq!(t[2], 0.025, "z stays at the cube's mid-height");
    assert!(!s.info.action_clipped && !s.info.clipped);
    // The fingertips follow within the control period as for a discrete push (≥ 90%).
    let moved = [env.sim().grip_pos()[0] - HOME[0], env.sim().grip_pos()[1] - HOME[1]];
    assert!(moved[0] > 0.0054 && moved[1] < -0.0126, "moved {moved:?}");
}

#[test]
fn out_of_box_values_are_clipped_to_the_box_and_reported() {
    let mut clipped = env(ActionSet::PlanarBox);
    let mut edge = env(ActionSet::PlanarBox);
    clipped.reset(11, &Condition::nominal()).unwrap();
    edge.reset(11, &Condition::nominal()).unwrap();
    for (given, inside) in
        [([3.0f32, -2.0], [1.0f32, -1.0]), ([-1.5, 0.5], [-1.0, 0.5]), ([0.0, 9.0], [0.0, 1.0])]
    {
        let c = clipped.step(ActionRef::Vector(&given)).unwrap();
        let e = edge.step(ActionRef::Vector(&inside)).unwrap();
        assert!(c.info.action_clipped, "{given:?} was outside the box");
        assert!(!e.info.action_clipped, "{inside:?} is inside the box");
        assert_eq!(c.info.action, inside);
        // Everything but the clipping flag is the step of the clipped action.
        let mut c_info = c.info;
        c_info.action_clipped = false;
        assert_eq!(format!("{c_info:?}"), format!("{:?}", e.info));
        assert_eq!(c.obs, e.obs);
        assert_eq!(c.reward.to_bits(), e.reward.to_bits());
        assert_eq!(clipped.sim().state_hash(), edge.sim().state_hash());
    }
}

#[test]
fn the_workspace_clip_still_applies_and_is_a_collision_onset() {
    let mut env = env(ActionSet::PlanarBox);
    let mut s0 = Start { gripper: HOME, object_pos: [0.0, 0.1, 0.025], object_yaw: 0.0, goal: [0.1, 0.1] };
    s0.gripper = [0.29, -0.15, 0.025];
    env.reset_to(&s0, &Condition::nominal(), 0).unwrap();
    // +x from 0.29: 0.30 after clipping (1.0 → 0.02 m wanted); a box-clipped (5, 0) too.
    let s = env.step(ActionRef::Vector(&[1.0, 0.0])).unwrap();
    assert!(s.info.clipped && !s.info.action_clipped && s.info.events.collision_onset);
    assert_eq!(env.sim().gripper_target()[0], 0.30);
    let s = env.step(ActionRef::Vector(&[5.0, 0.0])).unwrap();
    assert!(s.info.clipped && s.info.action_clipped && !s.info.events.collision_onset, "onset only once");
    assert_eq!(env.sim().gripper_target()[0], 0.30);
    let s = env.step(ActionRef::Vector(&[-0.5, 0.0])).unwrap();
    assert!(!s.info.clipped);
    assert!((env.sim().gripper_target()[0] - 0.29).abs() < 1e-12);
    let s = env.step(ActionRef::Vector(&[0.75, 0.0])).unwrap();
    assert!(s.info.clipped && s.info.events.collision_onset, "a new contact episode");
}

#[test]
fn bad_continuous_input_is_a_named_error_and_changes_nothing() {
    let mut env = env(ActionSet::PlanarBox);
    assert!(matches!(env.step(ActionRef::Vector(&[0.0, 0.0])), Err(TaskError::NotReset)));
    env.reset(0, &Condition::nominal()).unwrap();
    let hash = env.sim().state_hash();
    let cases: [(&[f32], &str); 5] = [
        (&[f32::NAN, 0.0], "value 0 is NaN"),
        (&[0.0, f32::INFINITY], "value 1 is inf"),
        (&[0.5], "2 values, got 1"),
        (&[0.5, 0.5, 0.5], "2 values, got 3"),
        (&[], "2 values, got 0"),
    ];
    for (action, needle) in cases {
        let err = env.step(ActionRef::Vector(action)).unwrap_err();
        assert!(
            matches!(err, TaskError::NonFiniteAction { .. } | TaskError::ActionLength { .. }),
            "{action:?}: {err}"
        );
        assert!(err.to_string().contains(needle), "{action:?}: '{needle}' not in '{err}'");
        assert!(err.to_string().contains("planar-box"), "{err}");
    }
    let err = env.step(ActionRef::Index(0)).unwrap_err();
    assert!(matches!(err, TaskError::ActionKind { set: "planar-box", .. }), "{err}");
    assert_eq!(env.sim().state_hash(), hash, "a refused action does not move the simulation");
    assert_eq!(env.step(ActionRef::Vector(&[0.0, 0.0])).unwrap().info.step, 0, "refusals are not steps");

    let mut discrete = self::env(ActionSet::Planar9);
    discrete.reset(0, &Condition::nominal()).unwrap();
    let err = discrete.step(ActionRef::Vector(&[1.0, 0.0])).unwrap_err();
    assert!(matches!(err, TaskError::ActionKind { set: "planar-9", .. }), "{err}");
    assert!(err.to_string().contains("[1.0, 0.0]"), "{err}");

    // The episode's end is enforced for the continuous step too.
    let mut ended = self::env(ActionSet::PlanarBox);
    ended.reset(0, &Condition::nominal()).unwrap();
    let mut n = 0;
    while !ended.step(ActionRef::Vector(&[0.0, 0.0])).unwrap().done() {
        n += 1;
    }
    assert_eq!(n + 1, task::MAX_STEPS);
    assert!(matches!(ended.step(ActionRef::Vector(&[0.0, 0.0])), Err(TaskError::EpisodeOver("time_limit"))));
}

#[test]
fn box_scripted_policy_plays_the_planar_9_episode() {
    let mut discrete = env(ActionSet::Planar9);
    let mut continuous = env(ActionSet::PlanarBox);
    let mut p9 = ScriptedPolicy::new(ActionSet::Planar9);
    let mut pb = ScriptedPolicy::new(ActionSet::PlanarBox);
    let seed = 1000;
    let mut od = discrete.reset(seed, &Condition::nominal()).unwrap();
    let mut oc = continuous.reset(seed, &Condition::nominal()).unwrap();
    p9.reset(seed);
    pb.reset(seed);
    loop {
        let (ad, ac) = (p9.act(&od).unwrap(), pb.act(&oc).unwrap());
        assert!(ad.index().is_some() && ac.vector().is_some(), "{ad:?} {ac:?}");
        let d = discrete.step(ad.as_ref()).unwrap();
        let c = continuous.step(ac.as_ref()).unwrap();
        assert_eq!(fingerprint(&d, &discrete), fingerprint(&c, &continuous));
        if d.done() {
            assert_eq!(c.info.end, Some(task::EndReason::Success), "the scripted policy solves seed 1000");
            break;
        }
        (od, oc) = (d.obs, c.obs);
    }
}

#[test]
fn box_random_policy_is_uniform_in_the_box_and_seeded_by_the_episode() {
    let draws = |seed: u64, n: usize| {
        let mut p = RandomPolicy::new(ActionSet::PlanarBox);
        p.reset(seed);
        (0..n).map(|_| p.act(&[]).unwrap().vector().unwrap().to_vec()).collect::<Vec<_>>()
    };
    assert_eq!(draws(5, 50), draws(5, 50));
    assert_ne!(draws(5, 50), draws(6, 50));
    let xs = draws(9, 20_000);
    for axis in 0..2 {
        let v: Vec<f64> = xs.iter().map(|a| f64::from(a[axis])).collect();
        assert!(v.iter().all(|x| (-1.0..=1.0).contains(x)));
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        // Uniform on [−1, 1]: mean 0 (s.e. 0.004), variance 1/3 (s.e. 0.0021).
        assert!(mean.abs() < 0.02 && (var - 1.0 / 3.0).abs() < 0.01, "axis {axis}: mean {mean} var {var}");
        let below = v.iter().filter(|x| **x < -0.5).count() as f64 / v.len() as f64;
        assert!((below - 0.25).abs() < 0.015, "axis {axis}: P(a < -0.5) = {below}");
    }
}
