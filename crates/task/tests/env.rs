//! push-v1 on real MuJoCo: the control loop, events, termination vs truncation, determinism,
//! and every perturbation measured by the effect it must have.

use gym::{ActionRef, Env, Step};
use task::{
    ActionSet, Condition, EndReason, HOME, MAX_STEPS, PushEnv, Start, StepInfo, TaskError, VecEnv, obs,
};

fn env() -> PushEnv {
    PushEnv::new().unwrap()
}

fn start(object: [f64; 2], goal: [f64; 2]) -> Start {
    Start { gripper: HOME, object_pos: [object[0], object[1], 0.025], object_yaw: 0.0, goal }
}

fn id(name: &str) -> usize {
    ActionSet::Planar9.id_of(name).unwrap()
}

fn run(env: &mut PushEnv, actions: &[usize]) -> Vec<Step<StepInfo>> {
    actions.iter().map(|&a| env.step(ActionRef::Index(a)).unwrap()).collect()
}

fn field<'a>(o: &'a [f32], name: &str) -> &'a [f32] {
    obs::values(o, &obs::field(name).unwrap())
}

#[test]
fn one_push_moves_the_fingertips_2cm_within_the_control_period_without_overshoot() {
    let mut env = env();
    // Object far away so nothing is touched.
    env.reset_to(&start([0.1, 0.1], [-0.1, 0.1]), &Condition::nominal(), 0).unwrap();
    let x0 = env.sim().grip_pos()[0];
    env.step(ActionRef::Index(id("push_pos_x"))).unwrap();
    let moved = env.sim().grip_pos()[0] - x0;
    eprintln!("one push_pos_x: {moved:.5} m within the period");
    assert!((0.018..=0.022).contains(&moved), "one push moved {moved} m, expected 0.02 ± 10%");
    let mut peak: f64 = 0.0;
    for _ in 0..10 {
        env.step(ActionRef::Index(id("hold"))).unwrap();
        peak = peak.max(env.sim().grip_pos()[0] - x0);
    }
    // The axis is critically damped (kp 5000, kv 100, 0.5 kg): measured, it overshoots a
    // 0.02 m step by 14 µm (0.07%), the discrete integrator's doing; docs/push-v1.md states
    // "at most 0.1%", and this is that claim.
    assert!(peak <= 0.02 * 1.001, "overshoot: peaked at {peak} m for a 0.02 m step (more than 0.1%)");
    assert!((env.sim().grip_pos()[0] - x0 - 0.02).abs() < 5e-4, "settles at the target");
}

#[test]
fn same_seed_and_actions_give_byte_identical_observations_and_rewards() {
    let actions: Vec<usize> = (0..60).map(|i| (i * 7 + 3) % 9).collect();
    let trace = || {
        let mut env = env();
        let mut bytes = Vec::new();
        for &v in &env.reset(42, &Condition::nominal()).unwrap() {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        for s in run(&mut env, &actions) {
            s.obs.iter().for_each(|v| bytes.extend_from_slice(&v.to_le_bytes()));
            bytes.extend_from_slice(&s.reward.to_le_bytes());
        }
        bytes
    };
    assert_eq!(trace(), trace());
}

#[test]
fn different_seeds_draw_different_episodes_within_the_spec_ranges() {
    for seed in 0..200 {
        let s = PushEnv::draw_start(seed, &Condition::nominal());
        assert!(s.object_pos[0].abs() <= 0.10 && s.object_pos[1].abs() <= 0.10);
        assert!(s.goal[0].abs() <= 0.15 && s.goal[1].abs() <= 0.15);
        assert!((s.goal[0] - s.object_pos[0]).hypot(s.goal[1] - s.object_pos[1]) >= 0.10);
        assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&s.object_yaw));
    }
    assert_ne!(PushEnv::draw_start(1, &Condition::nominal()), PushEnv::draw_start(2, &Condition::nominal()));
}

#[test]
fn vec_env_results_do_not_depend_on_the_thread_count() {
    let trace = |threads: usize| {
        let mut v = VecEnv::new(4, threads, ActionSet::Planar9).unwrap();
        let seeds = [1, 2, 3, 4];
        let conds = vec![Condition::nominal(); 4];
        let mut out: Vec<Vec<f32>> = v.reset_all(&seeds, &conds).unwrap();
        for t in 0..30 {
            let actions: Vec<ActionRef<'_>> = (0..4).map(|i| ActionRef::Index((t + i * 2) % 9)).collect();
            for s in v.step_all(&actions) {
                let s = s.unwrap();
                out.push(s.obs);
                out.push(vec![s.reward as f32]);
            }
        }
        out
    };
    let (one, two) = (trace(1), trace(2));
    assert!(one.iter().flatten().zip(two.iter().flatten()).all(|(a, b)| a.to_bits() == b.to_bits()));
    assert_eq!(one.len(), two.len());
}

#[test]
fn reward_is_the_sum_of_its_terms_and_uses_the_true_state() {
    let mut env = env();
    env.reset(7, &Condition::nominal()).unwrap();
    for s in run(&mut env, &[1, 3, 3, 3, 3, 5, 0, 2]) {
        assert_eq!(s.reward, s.info.terms.total());
        assert!(s.info.terms.as_array().iter().all(|t| t.is_finite()));
    }
    // Pure reach: moving toward the object (nothing else happening) gives +2·Δe.
    env.reset_to(&start([0.0, 0.0], [0.12, 0.0]), &Condition::nominal(), 0).unwrap();
    let s = env.step(ActionRef::Index(id("push_pos_y"))).unwrap();
    assert!(s.info.terms.reach > 0.02 && s.info.terms.progress.abs() < 1e-6, "{:?}", s.info.terms);
}

#[test]
fn the_time_limit_truncates_and_does_not_terminate_and_the_env_never_auto_resets() {
    let mut env = env();
    env.reset_to(&start([0.1, 0.1], [-0.1, 0.1]), &Condition::nominal(), 0).unwrap();
    let steps = run(&mut env, &[0; MAX_STEPS]);
    assert!(steps[..MAX_STEPS - 1].iter().all(|s| !s.done()));
    let last = &steps[MAX_STEPS - 1];
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.info.end, Some(EndReason::TimeLimit));
    assert!(matches!(env.step(ActionRef::Index(0)), Err(TaskError::EpisodeOver("time_limit"))));
}

#[test]
fn reaching_the_goal_terminates_with_the_success_bonus() {
    let mut env = env();
    env.reset_to(&start([0.0, 0.0], [0.0, 0.02]), &Condition::nominal(), 0).unwrap();
    let s = env.step(ActionRef::Index(0)).unwrap();
    assert!(s.terminated && !s.truncated && s.info.events.success);
    assert_eq!(s.info.terms.success, 1.0);
    assert_eq!(s.info.end, Some(EndReason::Success));
}

#[test]
fn clipping_at_the_workspace_is_a_collision_onset_once_per_contact_episode() {
    let mut env = env();
    let mut s0 = start([0.0, 0.1], [0.1, 0.1]);
    s0.gripper = [0.29, -0.15, 0.025];
    env.reset_to(&s0, &Condition::nominal(), 0).unwrap();
    let steps = run(&mut env, &[id("push_pos_x"), id("push_pos_x"), id("hold"), id("push_pos_x")]);
    let onsets: Vec<bool> = steps.iter().map(|s| s.info.events.collision_onset).collect();
    assert_eq!(onsets, [true, false, false, true]);
    assert!(steps[0].info.clipped && !steps[2].info.clipped);
    assert!((steps[0].info.terms.collision + 0.1).abs() < 1e-12);
    assert!(env.sim().gripper_target()[0] <= 0.30);
}

#[test]
fn coarse_pushes_into_the_block_raise_force_spikes_and_nudges_do_not() {
    let spikes = |action: &str| {
        let mut env = env();
        env.reset_to(&start([0.0, -0.06], [0.0, 0.15]), &Condition::nominal(), 0).unwrap();
        let mut n = 0;
        let mut peak: f64 = 0.0;
        for _ in 0..(if action.starts_with("push") { 6 } else { 24 }) {
            let s = env.step(ActionRef::Index(id(action))).unwrap();
            n += usize::from(s.info.events.force_spike_onset);
            peak = peak.max(s.info.peak_object_force);
        }
        (n, peak)
    };
    let (coarse, coarse_peak) = spikes("push_pos_y");
    let (fine, fine_peak) = spikes("nudge_pos_y");
    eprintln!("spikes: coarse {coarse} (peak {coarse_peak:.1} N), nudge {fine} (peak {fine_peak:.1} N)");
    assert!(coarse >= 1, "coarse pushes: {coarse} spikes, peak {coarse_peak} N");
    assert_eq!(fine, 0, "nudges: peak {fine_peak} N");
    assert!(fine_peak > 0.0, "nudging must touch the block");
}

#[test]
fn an_object_leaving_the_table_terminates_as_lost() {
    let mut env = env();
    env.reset_to(&start([0.1, 0.1], [-0.1, 0.1]), &Condition::nominal(), 0).unwrap();
    env.sim_mut().set_object_linear_velocity([4.0, 0.0, 0.0]);
    let mut end = None;
    for _ in 0..50 {
        let s = env.step(ActionRef::Index(0)).unwrap();
        if s.done() {
            assert!(s.terminated && s.info.events.object_lost);
            end = s.info.end;
            break;
        }
    }
    assert_eq!(end, Some(EndReason::ObjectLost));
}

#[test]
fn an_unstable_state_ends_the_episode_as_unstable_with_finite_observation() {
    let mut env = env();
    let first = env.reset(3, &Condition::nominal()).unwrap();
    env.sim_mut().set_object_linear_velocity([f64::NAN, 0.0, 0.0]);
    let s = env.step(ActionRef::Index(0)).unwrap();
    assert!(s.terminated && s.info.events.unstable);
    assert_eq!(s.info.end, Some(EndReason::Unstable));
    assert_eq!(s.reward, 0.0);
    assert!(s.obs.iter().all(|v| v.is_finite()));
    assert_eq!(s.obs, first, "the last finite observation is returned");
    // The env recovers on the next reset.
    env.reset(3, &Condition::nominal()).unwrap();
    assert!(!env.step(ActionRef::Index(0)).unwrap().info.events.unstable);
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let mut env = env();
    assert!(matches!(env.step(ActionRef::Index(0)), Err(TaskError::NotReset)));
    env.reset(0, &Condition::nominal()).unwrap();
    let err = env.step(ActionRef::Index(9)).unwrap_err();
    assert!(matches!(err, TaskError::ActionOutOfRange { id: 9, n: 9, .. }), "{err}");
    assert!(matches!(ActionSet::from_name("planar-7"), Err(TaskError::UnknownActionSet(_))));
    for (cond, field) in [
        (Condition { friction_scale: -0.5, ..Condition::nominal() }, "friction_scale"),
        (Condition { friction_scale: f64::NAN, ..Condition::nominal() }, "friction_scale"),
        (Condition { object_mass_scale: 0.0, ..Condition::nominal() }, "object_mass_scale"),
        (Condition { obs_noise_std: -1.0, ..Condition::nominal() }, "obs_noise_std"),
        (
            Condition { camera_rotation_deg: [0.0, f64::INFINITY, 0.0], ..Condition::nominal() },
            "camera_rotation_deg",
        ),
        (Condition { object_offset: [0.5, 0.0], ..Condition::nominal() }, "object_offset"),
    ] {
        match env.reset(0, &cond).unwrap_err() {
            TaskError::InvalidCondition { field: f, condition, .. } => {
                assert_eq!(f, field);
                assert_eq!(condition, "nominal");
            }
            other => panic!("expected InvalidCondition for {field}, got {other}"),
        }
    }
    let mut planar5 = PushEnv::with_scene(sim::Sim::load_default().unwrap(), ActionSet::Planar5).unwrap();
    planar5.reset(0, &Condition::nominal()).unwrap();
    assert!(planar5.step(ActionRef::Index(5)).is_err(), "planar-5 has no nudges");
    assert_eq!(planar5.action_space(), gym::ActionSpace::Discrete { n: 5 });
    let boxed = PushEnv::with_scene(sim::Sim::load_default().unwrap(), ActionSet::PlanarBox).unwrap();
    assert_eq!(boxed.action_space(), gym::ActionSpace::Box { dim: 2, low: -1.0, high: 1.0 });
}

// ---------------------------------------------------------------- perturbations

/// Pushes the block in +x with coarse pushes, backs off, and returns how far it travelled.
fn push_then_release(cond: &Condition) -> f64 {
    let mut env = env();
    let mut s0 = start([-0.1, 0.0], [0.15, 0.15]);
    s0.gripper = [-0.145, 0.0, 0.025];
    env.reset_to(&s0, cond, 0).unwrap();
    let x0 = env.sim().object_pos()[0];
    run(&mut env, &[1, 1, 1, 1]);
    run(&mut env, &[2, 2, 2, 0, 0, 0, 0, 0, 0, 0]);
    env.sim().object_pos()[0] - x0
}

#[test]
fn low_friction_lets_the_block_slide_farther_after_the_same_push() {
    let nominal = push_then_release(&Condition::nominal());
    let slippery = push_then_release(&Condition { friction_scale: 0.3, ..Condition::nominal() });
    eprintln!("travel after the same push: friction 0.3 {slippery:.4} m, 1.0 {nominal:.4} m");
    assert!(slippery > nominal + 0.01, "travel at friction 0.3: {slippery:.4} m, at 1.0: {nominal:.4} m");
}

#[test]
fn heavier_object_needs_more_force_to_push() {
    let load = |scale: f64| {
        let mut env = env();
        let mut s0 = start([-0.1, 0.0], [0.15, 0.15]);
        s0.gripper = [-0.145, 0.0, 0.025];
        env.reset_to(&s0, &Condition { object_mass_scale: scale, ..Condition::nominal() }, 0).unwrap();
        let steps = run(&mut env, &[5; 16]);
        let loads: Vec<f64> = steps[4..].iter().map(|s| f64::from(field(&s.obs, "grip_load")[0])).collect();
        loads.iter().sum::<f64>() / loads.len() as f64
    };
    let (light, heavy) = (load(1.0), load(3.0));
    eprintln!("mean push load: mass x1 {light:.2} N, x3 {heavy:.2} N");
    // Sliding friction μ·m·g: 0.2 kg → ~2 N, 0.6 kg → ~6 N while pushing steadily.
    assert!(heavy > 2.0 * light && light > 0.5, "mean push load: mass×1 {light:.2} N, mass×3 {heavy:.2} N");
}

#[test]
fn object_offset_and_yaw_shift_the_drawn_start_exactly() {
    let nominal = PushEnv::draw_start(11, &Condition::nominal());
    let cond = Condition { object_offset: [0.03, -0.02], object_yaw_deg: 30.0, ..Condition::nominal() };
    let shifted = PushEnv::draw_start(11, &cond);
    assert!((shifted.object_pos[0] - nominal.object_pos[0] - 0.03).abs() < 1e-12);
    assert!((shifted.object_pos[1] - nominal.object_pos[1] + 0.02).abs() < 1e-12);
    assert!((shifted.object_yaw - nominal.object_yaw - 30f64.to_radians()).abs() < 1e-12);
    assert_eq!(shifted.goal, nominal.goal, "the goal does not move with the object offset");
    // And the simulation really starts there.
    let mut env = env();
    let o = env.reset(11, &cond).unwrap();
    let p = env.sim().object_pos();
    assert!((p[0] - shifted.object_pos[0]).abs() < 1e-9 && (p[1] - shifted.object_pos[1]).abs() < 1e-9);
    let seen_yaw = f64::from(field(&o, "obj_yaw_seen")[0]).atan2(f64::from(field(&o, "obj_yaw_seen")[1]));
    let want = shifted.object_yaw.sin().atan2(shifted.object_yaw.cos());
    assert!((seen_yaw - want).abs() < 1e-5, "seen yaw {seen_yaw}, drawn {want}");
}

/// Runs a fixed action sequence under `cond`, returning observations and physical state hashes.
fn trace(cond: &Condition) -> (Vec<Vec<f32>>, Vec<u64>, Vec<f64>) {
    let mut env = env();
    let mut obs = vec![env.reset(5, cond).unwrap()];
    let mut hashes = vec![env.sim().state_hash()];
    let mut rewards = vec![];
    for s in run(&mut env, &[3, 3, 3, 1, 1, 7, 7, 0, 4, 2]) {
        obs.push(s.obs);
        hashes.push(env.sim().state_hash());
        rewards.push(s.reward);
    }
    (obs, hashes, rewards)
}

#[test]
fn camera_translation_shifts_what_is_seen_by_the_offset_and_changes_nothing_else() {
    let (o0, h0, r0) = trace(&Condition::nominal());
    let (o1, h1, r1) = trace(&Condition { camera_translation: [0.02, 0.0, 0.0], ..Condition::nominal() });
    assert_eq!(h0, h1, "a calibration error must not change the physics");
    assert_eq!(r0, r1, "reward is computed from the true state");
    let seen = obs::field("obj_pos_seen").unwrap();
    for (a, b) in o0.iter().zip(&o1) {
        for i in 0..obs::OBS_DIM {
            let d = f64::from(b[i] - a[i]);
            match i {
                // obj_pos_seen.x and the derived obj_minus_grip.x, goal_minus_obj.x: the camera
                // moved +2 cm along its x (= world x, looking down), so the object seems 2 cm lower in x.
                6 | 13 => assert!((d + 0.02).abs() < 1e-5, "index {i}: Δ {d}"),
                16 => assert!((d - 0.02).abs() < 1e-5, "index {i}: Δ {d}"),
                _ => assert_eq!(a[i].to_bits(), b[i].to_bits(), "index {i} changed ({} is seen)", seen.name),
            }
        }
    }
}

#[test]
fn camera_rotation_turns_the_seen_yaw_and_position_and_changes_nothing_else() {
    let (o0, h0, _) = trace(&Condition::nominal());
    let (o1, h1, _) = trace(&Condition { camera_rotation_deg: [0.0, 0.0, 3.0], ..Condition::nominal() });
    assert_eq!(h0, h1);
    for (a, b) in o0.iter().zip(&o1) {
        let yaw = |o: &[f32]| f64::from(o[9]).atan2(f64::from(o[10]));
        let mut dy = yaw(b) - yaw(a);
        dy = dy.sin().atan2(dy.cos());
        assert!((dy + 3f64.to_radians()).abs() < 1e-4, "seen yaw turned by {} deg", dy.to_degrees());
        // Position: rotated by −3° about the camera's optical axis (through (0, 0)).
        let (x, y) = (f64::from(a[6]), f64::from(a[7]));
        let t = -3f64.to_radians();
        assert!((f64::from(b[6]) - (x * t.cos() - y * t.sin())).abs() < 1e-5);
        assert!((f64::from(b[7]) - (x * t.sin() + y * t.cos())).abs() < 1e-5);
        for i in (0..6).chain(11..13).chain(18..21) {
            assert_eq!(a[i].to_bits(), b[i].to_bits(), "index {i} changed");
        }
    }
}

#[test]
fn observation_noise_has_the_requested_spread_and_touches_only_the_seen_position() {
    let std = 0.01;
    let cond = Condition { obs_noise_std: std, ..Condition::nominal() };
    let mut env = env();
    let mut errors = Vec::new();
    for seed in 0..20 {
        let o = env.reset(seed, &cond).unwrap();
        let mut check = |o: &[f32], env: &PushEnv| {
            let truth = env.sim().object_pos();
            for k in 0..3 {
                errors.push(f64::from(o[6 + k]) - truth[k]);
            }
            let g = env.sim().grip_pos();
            assert!((f64::from(o[0]) - g[0]).abs() < 1e-6, "grip_pos is not noised");
        };
        check(&o, &env);
        for _ in 0..10 {
            let s = env.step(ActionRef::Index(0)).unwrap();
            check(&s.obs, &env);
        }
    }
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!((sd - std).abs() < 0.15 * std, "measured noise std {sd}, requested {std}");
    assert!(mean.abs() < 0.2 * std, "noise mean {mean}");
    // The noise stream is separate from the reset draws: the same start as without noise.
    let mut quiet = PushEnv::new().unwrap();
    quiet.reset(3, &Condition::nominal()).unwrap();
    env.reset(3, &cond).unwrap();
    assert_eq!(quiet.sim().state_hash(), env.sim().state_hash());
}

/// The observation describes the state after the action's last physics step: `grip_pos` and
/// `obj_minus_grip` agree with the gantry's qpos (current), not with the position arrays that
/// `mj_step` fills before integrating (one physics step old, ≈ 0.3 mm at push speed).
#[test]
fn observed_gripper_position_is_the_current_one() {
    let mut env = env();
    env.reset_to(&start([0.1, 0.1], [-0.1, 0.1]), &Condition::nominal(), 0).unwrap();
    for a in ["push_pos_x", "push_pos_y", "push_neg_x", "nudge_pos_y"] {
        let s = env.step(ActionRef::Index(id(a))).unwrap();
        let joints = env.sim().gripper_joint_pos();
        let object = env.sim().object_pos();
        let grip = field(&s.obs, "grip_pos");
        let rel = field(&s.obs, "obj_minus_grip");
        for axis in 0..3 {
            assert_eq!(grip[axis], joints[axis] as f32, "grip_pos[{axis}] lags the state");
            assert_eq!(rel[axis], (object[axis] - joints[axis]) as f32, "obj_minus_grip[{axis}]");
        }
    }
}

/// The reward's weights are docs/push-v1.md's numbers (§Reward): 10 on object progress, 2 on gripper approach,
/// −0.05 on a force-spike onset (and −0.1 on a collision onset, 1.0 on success: tested
/// above), each term recomputed here from the true state before and after the action.
#[test]
fn reward_terms_carry_the_spec_weights() {
    let mut env = env();
    let goal = [0.0, 0.15];
    env.reset_to(&start([0.0, -0.06], goal), &Condition::nominal(), 0).unwrap();
    let distances = |env: &PushEnv| {
        let (o, g) = (env.sim().object_pos(), env.sim().gripper_joint_pos());
        let d = (o[0] - goal[0]).hypot(o[1] - goal[1]);
        let e = ((o[0] - g[0]).powi(2) + (o[1] - g[1]).powi(2) + (o[2] - g[2]).powi(2)).sqrt();
        (d, e)
    };
    let mut spike_seen = false;
    for _ in 0..6 {
        let (d0, e0) = distances(&env);
        let s = env.step(ActionRef::Index(id("push_pos_y"))).unwrap();
        let (d1, e1) = distances(&env);
        let t = s.info.terms;
        assert!((t.progress - 10.0 * (d0 - d1)).abs() < 1e-12, "progress {} vs 10·Δd", t.progress);
        assert!((t.reach - 2.0 * (e0 - e1)).abs() < 1e-12, "reach {} vs 2·Δe", t.reach);
        let spike = if s.info.events.force_spike_onset { -0.05 } else { 0.0 };
        assert_eq!(t.force_spike, spike);
        spike_seen |= s.info.events.force_spike_onset;
    }
    assert!(spike_seen, "coarse pushes into the block should raise a force spike");
}
