//! The camera perception model (docs/push-v1.md §Observation, "What the camera sees").
//!
//! The object's true pose is expressed in the *actual* camera frame, then mapped back to the
//! world with the *nominal* camera pose, as a calibrated robot would:
//! `T_seen = T_nominal · T_actual⁻¹ · T_true`, with `T_actual = T_nominal · T_offset` and the
//! offset rotation `Rz(yaw)·Ry(pitch)·Rx(roll)`. The whole map is one fixed isometry per
//! episode, `C = T_nominal · T_offset⁻¹ · T_nominal⁻¹`, computed once at reset.
//! [`actual_camera`] is `T_actual` itself, the pose images are rendered from: the camera a
//! pixel observation sees through is the one the calibration model assumes.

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
        let (nominal, offset) = camera_poses(cam_pos, cam_xmat, translation, rotation_deg);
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

/// `(T_nominal, T_offset)` from the nominal camera pose (position; rotation matrix row-major,
/// columns = camera axes) and the calibration error in the nominal camera's frame.
fn camera_poses(
    cam_pos: [f64; 3],
    cam_xmat: [f64; 9],
    translation: [f64; 3],
    rotation_deg: [f64; 3],
) -> (Isometry3<f64>, Isometry3<f64>) {
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&cam_xmat));
    let nominal =
        Isometry3::from_parts(Translation3::from(Vector3::from(cam_pos)), UnitQuaternion::from(rot));
    let [roll, pitch, yaw] = rotation_deg.map(f64::to_radians);
    // Rz(yaw)·Ry(pitch)·Rx(roll): nalgebra's from_euler_angles composes exactly this.
    let offset = Isometry3::from_parts(
        Translation3::from(Vector3::from(translation)),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    );
    (nominal, offset)
}

/// The actual camera pose `T_actual = T_nominal · T_offset`: its position and orientation
/// (w, x, y, z) in the world, from the nominal pose and the calibration error as in
/// [`Perception::new`].
pub fn actual_camera(
    cam_pos: [f64; 3],
    cam_xmat: [f64; 9],
    translation: [f64; 3],
    rotation_deg: [f64; 3],
) -> ([f64; 3], [f64; 4]) {
    let (nominal, offset) = camera_poses(cam_pos, cam_xmat, translation, rotation_deg);
    let actual = nominal * offset;
    let (p, q) = (actual.translation.vector, actual.rotation.into_inner());
    ([p.x, p.y, p.z], [q.w, q.i, q.j, q.k])
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOWN: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

    /// The actual camera of a pure translation is the nominal one moved along the nominal
    /// camera's axes; a yaw turns it about the nominal optical axis.
    #[test]
    fn the_actual_camera_is_the_nominal_one_moved_by_the_offset() {
        let (p, q) = actual_camera([0.0, 0.0, 0.6], DOWN, [0.02, -0.01, 0.0], [0.0; 3]);
        assert!((p[0] - 0.02).abs() < 1e-15 && (p[1] + 0.01).abs() < 1e-15 && (p[2] - 0.6).abs() < 1e-15);
        assert!((q[0] - 1.0).abs() < 1e-15 && q[1..].iter().all(|v| v.abs() < 1e-15), "{q:?}");
        let (_, q) = actual_camera([0.0, 0.0, 0.6], DOWN, [0.0; 3], [0.0, 0.0, 90.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q[0] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12, "{q:?}");
    }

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

    type M3 = [[f64; 3]; 3];

    fn mul(a: &M3, b: &M3) -> M3 {
        std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
    }
    fn apply(a: &M3, v: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
    }
    fn transpose(a: &M3) -> M3 {
        std::array::from_fn(|i| std::array::from_fn(|j| a[j][i]))
    }
    fn rx(t: f64) -> M3 {
        [[1.0, 0.0, 0.0], [0.0, t.cos(), -t.sin()], [0.0, t.sin(), t.cos()]]
    }
    fn ry(t: f64) -> M3 {
        [[t.cos(), 0.0, t.sin()], [0.0, 1.0, 0.0], [-t.sin(), 0.0, t.cos()]]
    }
    fn rz(t: f64) -> M3 {
        [[t.cos(), -t.sin(), 0.0], [t.sin(), t.cos(), 0.0], [0.0, 0.0, 1.0]]
    }

    /// `p_seen = p_nom + R_nom · R_actᵀ · (p − p_act)` with `R_act = R_nom · R_off`,
    /// `p_act = p_nom + R_nom · t_off`, for an offset rotation `r_off`: written out by hand.
    fn seen_by_hand(nom: &M3, p_nom: [f64; 3], t_off: [f64; 3], r_off: &M3, p: [f64; 3]) -> [f64; 3] {
        let r_act = mul(nom, r_off);
        let shift = apply(nom, t_off);
        let p_act: [f64; 3] = std::array::from_fn(|i| p_nom[i] + shift[i]);
        let rel: [f64; 3] = std::array::from_fn(|i| p[i] - p_act[i]);
        let in_cam = apply(&transpose(&r_act), rel);
        let back = apply(nom, in_cam);
        std::array::from_fn(|i| p_nom[i] + back[i])
    }

    /// The camera-frame rule with a tilted, turned nominal camera and an offset with all three
    /// angles and a translation: only `T_actual = T_nominal · T_offset` with the offset
    /// rotation `Rz(yaw)·Ry(pitch)·Rx(roll)` matches, and the other conventions (`Rx·Ry·Rz`,
    /// or the offset composed in the world frame) are far off — so this test tells them apart.
    #[test]
    fn camera_offset_is_composed_in_the_nominal_frame_as_rz_ry_rx() {
        let nom = mul(&rz(0.7), &rx(2.6)); // looks down and sideways, turned about z
        let p_nom = [0.1, -0.2, 0.6];
        let (t_off, [roll, pitch, yaw]) = ([0.01, -0.02, 0.015], [4.0f64, -3.0, 5.0]);
        let (r, pi, y) = (roll.to_radians(), pitch.to_radians(), yaw.to_radians());
        let flat: [f64; 9] = std::array::from_fn(|k| nom[k / 3][k % 3]);
        let p = Perception::new(p_nom, flat, t_off, [roll, pitch, yaw]);
        let truth = [0.05, 0.03, 0.025];
        let (got, _) = p.see(truth, [1.0, 0.0, 0.0, 0.0]);
        let want = seen_by_hand(&nom, p_nom, t_off, &mul(&mul(&rz(y), &ry(pi)), &rx(r)), truth);
        for i in 0..3 {
            assert!((got[i] - want[i]).abs() < 1e-12, "axis {i}: {got:?} vs {want:?}");
        }
        let far = |other: [f64; 3]| (0..3).map(|i| (other[i] - got[i]).abs()).fold(0.0, f64::max) > 1e-3;
        let xyz = seen_by_hand(&nom, p_nom, t_off, &mul(&mul(&rx(r), &ry(pi)), &rz(y)), truth);
        assert!(far(xyz), "Rx·Ry·Rz would give {xyz:?}, too close to {got:?} to tell apart");
        // World-frame composition: T_actual = T_offset · T_nominal.
        let world = {
            let r_off = mul(&mul(&rz(y), &ry(pi)), &rx(r));
            let r_act = mul(&r_off, &nom);
            let p_act: [f64; 3] = std::array::from_fn(|i| apply(&r_off, p_nom)[i] + t_off[i]);
            let rel: [f64; 3] = std::array::from_fn(|i| truth[i] - p_act[i]);
            let back = apply(&nom, apply(&transpose(&r_act), rel));
            std::array::from_fn(|i| p_nom[i] + back[i])
        };
        assert!(far(world), "a world-frame offset would give {world:?}, too close to {got:?}");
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
