//! The gripper URDF and the MJCF scene describe the same mechanism: same joints, same types,
//! same axes, same limits, and efforts equal to the MJCF actuators' force ranges.

use sim::{JointKind, Sim};

fn urdf_path() -> std::path::PathBuf {
    sim::default_scene_path().with_file_name("gripper.urdf")
}

#[test]
fn urdf_joints_agree_with_the_mjcf_gripper() {
    let robot = urdf_rs::read_file(urdf_path()).expect("gripper.urdf parses");
    let sim = Sim::load_default().unwrap();
    let mjcf = sim.gripper_joints();
    let names: Vec<&str> = mjcf.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "z", "finger_left", "finger_right"]);

    for mj in &mjcf {
        let u = robot
            .joints
            .iter()
            .find(|j| j.name == mj.name)
            .unwrap_or_else(|| panic!("URDF has no joint '{}'", mj.name));
        assert_eq!(mj.kind, JointKind::Slide, "{}", mj.name);
        assert!(
            matches!(u.joint_type, urdf_rs::JointType::Prismatic),
            "URDF joint {} must be prismatic",
            u.name
        );
        for k in 0..3 {
            assert!(
                (u.axis.xyz[k] - mj.axis[k]).abs() < 1e-9,
                "axis of {}: URDF {:?}, MJCF {:?}",
                mj.name,
                u.axis.xyz,
                mj.axis
            );
        }
        let range = mj.range.unwrap_or_else(|| panic!("MJCF joint {} must be limited", mj.name));
        assert!(
            (u.limit.lower - range[0]).abs() < 1e-9 && (u.limit.upper - range[1]).abs() < 1e-9,
            "limits of {}: URDF [{}, {}], MJCF {:?}",
            mj.name,
            u.limit.lower,
            u.limit.upper,
            range
        );
        if let Some(force) = mj.actuator_force_range {
            assert!(
                (u.limit.effort - force[1]).abs() < 1e-9,
                "effort of {}: URDF {}, MJCF actuator {:?}",
                mj.name,
                u.limit.effort,
                force
            );
        }
    }
    assert_eq!(robot.joints.len(), mjcf.len(), "URDF has joints the MJCF lacks");
    // The fingers are children of the gripper in both descriptions.
    for finger in ["finger_left", "finger_right"] {
        let u = robot.joints.iter().find(|j| j.name == finger).unwrap();
        assert_eq!(u.parent.link, "gripper");
        assert_eq!(u.child.link, finger);
        assert_eq!(mjcf.iter().find(|j| j.name == finger).unwrap().body, finger);
    }
}

#[test]
fn malformed_urdf_is_an_error_not_a_panic() {
    let err = urdf_rs::read_from_string("<robot name='r'><joint name='x' type='prismatic'></robot>");
    assert!(err.is_err());
}
