//! The push scene on real, headless MuJoCo: loading, names, and basic physics.

use sim::{InitialState, MUJOCO_VERSION, PhysicsParams, Sim, SimError};

fn nominal_state() -> InitialState {
    InitialState {
        gripper: [0.0, -0.15, 0.025],
        object_pos: [0.0, 0.0, 0.025],
        object_yaw: 0.0,
        goal: [0.1, 0.1],
    }
}

#[test]
fn linked_mujoco_is_the_pinned_version() {
    assert_eq!(sim::check_mujoco_version().unwrap(), MUJOCO_VERSION);
}

#[test]
fn dropped_block_lands_on_the_table_and_rests_at_half_its_size() {
    let mut sim = Sim::load_default().unwrap();
    let mut init = nominal_state();
    init.object_pos = [0.05, 0.02, 0.15];
    sim.set_initial_state(&init);
    // 1.5 s: fall (~0.17 s), impact, settle.
    sim.step(750);
    let p = sim.object_pos();
    assert!((p[2] - 0.025).abs() < 1e-3, "resting height {} m, expected 0.025 ± 0.001", p[2]);
    assert!((p[0] - 0.05).abs() < 5e-3 && (p[1] - 0.02).abs() < 5e-3, "block drifted to {p:?}");
    let v = sim.object_linear_velocity();
    assert!(v.iter().all(|c| c.abs() < 1e-3), "block still moving: {v:?}");
    assert!(sim.instability().is_none());
}

#[test]
fn gripper_holds_its_target_height_against_gravity() {
    let mut sim = Sim::load_default().unwrap();
    sim.set_initial_state(&nominal_state());
    sim.step(200);
    let g = sim.grip_pos();
    assert!((g[2] - 0.025).abs() < 2e-4, "gripper sagged to z = {}", g[2]);
    assert!((g[1] + 0.15).abs() < 2e-4 && g[0].abs() < 2e-4, "gripper moved to {g:?}");
}

#[test]
fn missing_scene_file_is_named() {
    let err = Sim::load("/nonexistent/scene.xml").unwrap_err();
    assert!(matches!(err, SimError::Load { .. }));
    assert!(err.to_string().contains("/nonexistent/scene.xml"), "{err}");
}

#[test]
fn malformed_scene_error_names_file_and_problem() {
    let dir = std::env::temp_dir().join(format!("pushbench-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("broken.xml");
    std::fs::write(&file, "<mujoco><worldbody><body name='object'></worldbody></mujoco>").unwrap();
    let err = Sim::load(&file).unwrap_err().to_string();
    assert!(err.contains("broken.xml"), "{err}");
}

#[test]
fn scene_missing_a_required_element_names_it() {
    let scene = std::fs::read_to_string(sim::default_scene_path()).unwrap();
    let dir = std::env::temp_dir().join(format!("pushbench-sim-missing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Rename the fingertip site: a scene without `grip_center` must be refused by name.
    let file = dir.join("no_grip_center.xml");
    std::fs::write(&file, scene.replace("name=\"grip_center\"", "name=\"tip\"")).unwrap();
    match Sim::load(&file).unwrap_err() {
        SimError::MissingElement { kind, name, path } => {
            assert_eq!((kind, name), ("site", "grip_center"));
            assert_eq!(path, file);
        }
        other => panic!("expected MissingElement, got {other}"),
    }
}

#[test]
fn impossible_physics_parameters_are_refused_by_field() {
    let mut sim = Sim::load_default().unwrap();
    for (params, field) in [
        (PhysicsParams { friction_scale: -1.0, ..Default::default() }, "friction_scale"),
        (PhysicsParams { friction_scale: f64::NAN, ..Default::default() }, "friction_scale"),
        (PhysicsParams { object_mass_scale: 0.0, ..Default::default() }, "object_mass_scale"),
    ] {
        let err = sim.set_params(params).unwrap_err();
        assert!(matches!(err, SimError::InvalidParameter { field: f, .. } if f == field), "{err}");
    }
    assert_eq!(sim.params(), PhysicsParams::default(), "a refused change must change nothing");
}

#[test]
fn friction_scale_acts_on_the_object_table_pair() {
    // The same kick slides the block measurably farther at friction 0.3 than at 1.0.
    let slide = |scale: f64| {
        let mut sim = Sim::load_default().unwrap();
        sim.set_params(PhysicsParams { friction_scale: scale, ..Default::default() }).unwrap();
        assert!((sim.object_table_friction() - scale).abs() < 1e-12);
        let mut init = nominal_state();
        init.object_pos = [-0.1, 0.1, 0.025];
        init.gripper = [0.0, -0.25, 0.025];
        sim.set_initial_state(&init);
        sim.set_object_linear_velocity([1.0, 0.0, 0.0]);
        sim.step(1000);
        sim.object_pos()[0] - (-0.1)
    };
    let (low, nominal) = (slide(0.3), slide(1.0));
    assert!(low > 2.5 * nominal, "slide at 0.3: {low:.4} m, at 1.0: {nominal:.4} m");
    assert!(nominal > 0.01, "nominal slide {nominal}");
}

#[test]
fn mass_scale_changes_the_object_mass() {
    let mut sim = Sim::load_default().unwrap();
    assert!((sim.object_mass() - 0.2).abs() < 1e-12);
    sim.set_params(PhysicsParams { object_mass_scale: 2.5, ..Default::default() }).unwrap();
    assert!((sim.object_mass() - 0.5).abs() < 1e-12);
    sim.set_params(PhysicsParams::default()).unwrap();
    assert!((sim.object_mass() - 0.2).abs() < 1e-12, "scales are relative to nominal, not compounding");
}

#[test]
fn nan_in_the_state_is_reported_as_unstable() {
    let mut sim = Sim::load_default().unwrap();
    sim.set_initial_state(&nominal_state());
    sim.set_object_linear_velocity([f64::NAN, 0.0, 0.0]);
    let r = sim.step(20);
    assert!(r.unstable.is_some(), "NaN velocity must be flagged, got {r:?}");
}

#[test]
fn same_initial_state_gives_identical_state_hashes() {
    let run = || {
        let mut sim = Sim::load_default().unwrap();
        sim.set_initial_state(&nominal_state());
        sim.set_gripper_target([0.0, -0.05, 0.025]);
        sim.step(100);
        sim.state_hash()
    };
    assert_eq!(run(), run());
}

/// Every reading after an action describes the state after its last physics step. `mj_step`
/// fills `site_xpos` before it integrates, so a reading taken from it straight after the loop
/// lags one physics step (≈ 0.3 mm at push speed); qpos does not lag. The gantry's joint qpos
/// is the fingertip centre's world coordinate on this scene, so the two must agree exactly.
#[test]
fn gripper_position_after_a_step_is_not_one_physics_step_stale() {
    let mut sim = Sim::load_default().unwrap();
    sim.set_initial_state(&nominal_state());
    sim.set_gripper_target([0.02, -0.15, 0.025]);
    for _ in 0..3 {
        sim.step(5);
        let (site, joints) = (sim.grip_pos(), sim.gripper_joint_pos());
        let speed = sim.grip_vel()[0];
        assert!(speed > 0.05, "the gripper should be moving at push speed, got {speed} m/s");
        for axis in 0..3 {
            assert!(
                (site[axis] - joints[axis]).abs() < 1e-12,
                "axis {axis}: grip_pos {} vs joint qpos {} (a lag of {:.2e} m is {:.2} physics steps at {speed} m/s)",
                site[axis],
                joints[axis],
                joints[axis] - site[axis],
                (joints[axis] - site[axis]) / (speed * sim.timestep()),
            );
        }
    }
}

#[test]
fn the_shipped_scene_hash_is_pinned_and_only_it_is_push_v1() {
    let shipped = sim::SceneIdentity::of(&sim::default_scene_path()).unwrap();
    assert_eq!(shipped.files, vec!["scene.xml".to_string()]);
    assert_eq!(
        shipped.sha256,
        sim::SHIPPED_SCENE_SHA256,
        "models/push/scene.xml changed: if on purpose, update SHIPPED_SCENE_SHA256 and revisit the task version"
    );
    assert!(shipped.is_shipped());
    assert_eq!(shipped.task_label("push-v1"), "push-v1");

    // One changed number is another scene, and never called push-v1.
    let dir = std::env::temp_dir().join(format!("pushbench-sim-ident-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(sim::default_scene_path()).unwrap();
    let modified = dir.join("scene.xml");
    std::fs::write(&modified, text.replace("timestep=\"0.002\"", "timestep=\"0.0021\"")).unwrap();
    let other = sim::SceneIdentity::of(&modified).unwrap();
    assert_ne!(other.sha256, shipped.sha256);
    assert!(!other.is_shipped());
    assert!(other.task_label("push-v1").contains("modified scene"), "{}", other.task_label("push-v1"));
}

#[test]
fn the_scene_hash_covers_included_files_and_names_a_missing_one() {
    let dir = std::env::temp_dir().join(format!("pushbench-sim-include-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let main = dir.join("main.xml");
    std::fs::write(
        &main,
        r#"<mujoco><!-- <include file="ghost.xml"/> --><include file="part.xml"/></mujoco>"#,
    )
    .unwrap();
    std::fs::write(dir.join("part.xml"), "<mujoco><worldbody/></mujoco>").unwrap();
    let a = sim::SceneIdentity::of(&main).unwrap();
    assert_eq!(a.files, vec!["main.xml".to_string(), "part.xml".to_string()]);
    std::fs::write(dir.join("part.xml"), "<mujoco><worldbody></worldbody></mujoco>").unwrap();
    let b = sim::SceneIdentity::of(&main).unwrap();
    assert_ne!(a.sha256, b.sha256, "changing an included file changes the hash");
    std::fs::remove_file(dir.join("part.xml")).unwrap();
    let err = sim::SceneIdentity::of(&main).unwrap_err().to_string();
    assert!(err.contains("part.xml"), "{err}");
}
