//! The camera perception model (docs/push-v1.md §Observation, "What the camera sees").
//!
//! The object's true pose is expressed in the *actual* camera frame, then mapped back to the
//! world with the *nominal* camera pose, as a calibrated robot would:
//! `T_seen = T_nominal · T_actual⁻¹ · T_true`, with `T_actual = T_nominal · T_offset` and the
//! offset rotation `Rz(yaw)·Ry(pitch)·Rx(roll)`. The whole map is one fixed isometry per
//! episode, `C = T_nominal · T_offset⁻¹ · T_nominal⁻¹`, computed once at reset.

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Maps true object poses to what the robot believes (identity without a camera offset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perception {
    correction: Isometry3<f64>,
}

impl Perception {
    /// No calibration error: the seen pose is the true pose.
    pub fn exact() -> Self {
        Self { correction: Isometry3::identity() }
    }

    /// From the nominal camera pose (position; rotation matrix row-major, columns = camera axes)
    /// and the calibration error in the nominal camera's frame.
    pub fn new(cam_pos: [f64; 3], cam_xmat: [f64; 9], translation: [f64; 3], rotation_deg: [f64; 3]) -> Self {
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&cam_xmat));
        let nominal =
            Isometry3::from_parts(Translation3::from(Vector3::from(cam_pos)), UnitQuaternion::from(rot));
        let [roll, pitch, yaw] = rotation_deg.map(f64::to_radians);
        // Rz(yaw)·Ry(pitch)·Rx(roll): nalgebra's from_euler_angles composes exactly this.
        let offset = Isometry3::from_parts(
            Translation3::from(Vector3::from(translation)),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        );
        Self { correction: nominal * offset.inverse() * nominal.inverse() }
    }

    /// The seen position and yaw of an object at `pos` with orientation `quat` (w, x, y, z).
    /// Yaw is `atan2(R[1,0], R[0,0])` of the seen rotation (the cube's x axis).
    pub fn see(&self, pos: [f64; 3], quat: [f64; 4]) -> ([f64; 3], f64) {
        let q = UnitQuaternion::from_quaternion(Quaternion::new(quat[0], quat[1], quat[2], quat[3]));
        let truth = Isometry3::from_parts(Translation3::from(Vector3::from(pos)), q);
        let seen = self.correction * truth;
        let r = seen.rotation.to_rotation_matrix();
        let yaw = r[(1, 0)].atan2(r[(0, 0)]);
        let p = seen.translation.vector;
        ([p.x, p.y, p.z], yaw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOWN: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

    #[test]
    fn no_offset_sees_the_truth() {
        let p = Perception::new([0.0, 0.0, 0.6], DOWN, [0.0; 3], [0.0; 3]);
        let half = 0.2f64;
        let (pos, yaw) = p.see([0.05, -0.02, 0.025], [half.cos(), 0.0, 0.0, half.sin()]);
        assert!(
            (pos[0] - 0.05).abs() < 1e-12 && (pos[1] + 0.02).abs() < 1e-12 && (pos[2] - 0.025).abs() < 1e-12
        );
        assert!((yaw - 0.4).abs() < 1e-12);
    }

    #[test]
    fn camera_shifted_along_its_x_sees_the_object_shifted_the_other_way() {
        let p = Perception::new([0.0, 0.0, 0.6], DOWN, [0.02, 0.0, 0.0], [0.0; 3]);
        let (pos, yaw) = p.see([0.05, 0.0, 0.025], [1.0, 0.0, 0.0, 0.0]);
        assert!((pos[0] - 0.03).abs() < 1e-12, "{pos:?}");
        assert!(yaw.abs() < 1e-12);
    }

    #[test]
    fn camera_yawed_turns_the_seen_pose_the_other_way() {
        let p = Perception::new([0.0, 0.0, 0.6], DOWN, [0.0; 3], [0.0, 0.0, 3.0]);
        let (pos, yaw) = p.see([0.1, 0.0, 0.025], [1.0, 0.0, 0.0, 0.0]);
        assert!((yaw + 3f64.to_radians()).abs() < 1e-12, "yaw {yaw}");
        let a = -3f64.to_radians();
        assert!((pos[0] - 0.1 * a.cos()).abs() < 1e-12 && (pos[1] - 0.1 * a.sin()).abs() < 1e-12, "{pos:?}");
    }
}
