//! Name → id resolution, done once at load. Every element push-v1 names (docs/push-v1.md
//! §Scene, row `names`) is looked up here; a missing one is an error naming it and the file,
//! never a panic later.

use std::path::Path;

use mujoco_rs::mujoco_c::mjtJoint;
use mujoco_rs::prelude::{MjModel, MjtObjBase};

use crate::SimError;

/// Ids and addresses of every element push-v1 uses.
#[derive(Debug, Clone)]
pub struct SceneIds {
    /// Body `object`.
    pub object_body: usize,
    /// The object's single geom (first geom of body `object`).
    pub object_geom: usize,
    /// qpos address of the object's free joint (x, y, z, qw, qx, qy, qz).
    pub object_qpos: usize,
    /// qvel address of the object's free joint (vx, vy, vz, wx, wy, wz).
    pub object_dof: usize,
    /// Body `gripper`.
    pub gripper_body: usize,
    /// Geom `table`.
    pub table_geom: usize,
    /// Mocap index of the body carrying site `goal`.
    pub goal_mocap: usize,
    /// Site `grip_center`.
    pub grip_center_site: usize,
    /// qpos addresses of joints `x`, `y`, `z`.
    pub gripper_qpos: [usize; 3],
    /// qvel addresses of joints `x`, `y`, `z`.
    pub gripper_dof: [usize; 3],
    /// qpos addresses of joints `finger_left`, `finger_right`.
    pub finger_qpos: [usize; 2],
    /// Actuators `x`, `y`, `z`.
    pub gripper_actuators: [usize; 3],
    /// Actuator `fingers`.
    pub finger_actuator: usize,
    /// Camera `overhead`.
    pub overhead_camera: usize,
    /// Contact pair `object_table`.
    pub object_table_pair: usize,
    /// Gap between the fingers' inner faces with both finger joints at 0, m.
    pub closed_finger_gap: f64,
    /// `gripper_body[b]` is true when body `b` lies in the subtree of body `gripper`.
    gripper_bodies: Vec<bool>,
    /// `gripper_geom[g]` is true when geom `g` lies in the subtree of body `gripper`.
    gripper_geom: Vec<bool>,
}

impl SceneIds {
    /// Resolves every required element of `model` (loaded from `path`, named in errors).
    pub fn resolve(model: &MjModel, path: &Path) -> Result<Self, SimError> {
        let find = |ty: MjtObjBase, kind: &'static str, name: &'static str| {
            model.name_to_id(ty, name).ok_or_else(|| SimError::MissingElement {
                path: path.to_path_buf(),
                kind,
                name,
            })
        };
        let bad = |kind: &'static str, name: &'static str, problem: String| SimError::BadElement {
            path: path.to_path_buf(),
            kind,
            name,
            problem,
        };
        let body = |n| find(MjtObjBase::mjOBJ_BODY, "body", n);
        let joint = |n| find(MjtObjBase::mjOBJ_JOINT, "joint", n);
        let actuator = |n| find(MjtObjBase::mjOBJ_ACTUATOR, "actuator", n);

        let object_body = body("object")?;
        let gripper_body = body("gripper")?;
        let table_geom = find(MjtObjBase::mjOBJ_GEOM, "geom", "table")?;
        let goal_site = find(MjtObjBase::mjOBJ_SITE, "site", "goal")?;
        let grip_center_site = find(MjtObjBase::mjOBJ_SITE, "site", "grip_center")?;
        let overhead_camera = find(MjtObjBase::mjOBJ_CAMERA, "camera", "overhead")?;
        let object_table_pair = find(MjtObjBase::mjOBJ_PAIR, "pair", "object_table")?;

        let jnt_type = model.jnt_type();
        let jnt_qposadr = model.jnt_qposadr();
        let jnt_dofadr = model.jnt_dofadr();
        let slide = |name: &'static str| -> Result<usize, SimError> {
            let id = joint(name)?;
            if jnt_type[id] != mjtJoint::mjJNT_SLIDE {
                return Err(bad("joint", name, "must be a slide joint".into()));
            }
            Ok(id)
        };
        let [jx, jy, jz] = [slide("x")?, slide("y")?, slide("z")?];
        let fingers = [slide("finger_left")?, slide("finger_right")?];

        // The object's free joint: the first joint of body `object`.
        let body_jntadr = model.body_jntadr();
        let body_jntnum = model.body_jntnum();
        if body_jntnum[object_body] != 1
            || jnt_type[body_jntadr[object_body] as usize] != mjtJoint::mjJNT_FREE
        {
            return Err(bad("body", "object", "must have exactly one free joint".into()));
        }
        let object_joint = body_jntadr[object_body] as usize;
        if model.body_geomnum()[object_body] < 1 {
            return Err(bad("body", "object", "has no geom".into()));
        }
        let object_geom = model.body_geomadr()[object_body] as usize;

        let goal_body = model.site_bodyid()[goal_site] as usize;
        let goal_mocap = model.body_mocapid()[goal_body];
        if goal_mocap < 0 {
            return Err(bad("site", "goal", "must sit on a mocap body so resets can move it".into()));
        }

        // Gripper subtree: every body whose chain of parents reaches `gripper`.
        let parent = model.body_parentid();
        let in_gripper = |mut b: usize| loop {
            if b == gripper_body {
                return true;
            }
            if b == 0 {
                return false;
            }
            b = parent[b] as usize;
        };
        let gripper_bodies: Vec<bool> = (0..parent.len()).map(in_gripper).collect();
        let gripper_geom: Vec<bool> =
            model.geom_bodyid().iter().map(|&b| gripper_bodies[b as usize]).collect();

        // Closed gap: distance between the inner faces of the two finger geoms at qpos0.
        let finger_geom = |n: &'static str| find(MjtObjBase::mjOBJ_GEOM, "geom", n);
        let (gl, gr) = (finger_geom("finger_left")?, finger_geom("finger_right")?);
        let left_body = model.geom_bodyid()[gl] as usize;
        let right_body = model.geom_bodyid()[gr] as usize;
        let body_pos = model.body_pos();
        let geom_size = model.geom_size();
        let closed_finger_gap =
            (body_pos[left_body][1] - body_pos[right_body][1]).abs() - geom_size[gl][1] - geom_size[gr][1];

        Ok(Self {
            object_body,
            object_geom,
            object_qpos: jnt_qposadr[object_joint] as usize,
            object_dof: jnt_dofadr[object_joint] as usize,
            gripper_body,
            table_geom,
            goal_mocap: goal_mocap as usize,
            grip_center_site,
            gripper_qpos: [jx, jy, jz].map(|j| jnt_qposadr[j] as usize),
            gripper_dof: [jx, jy, jz].map(|j| jnt_dofadr[j] as usize),
            finger_qpos: fingers.map(|j| jnt_qposadr[j] as usize),
            gripper_actuators: [actuator("x")?, actuator("y")?, actuator("z")?],
            finger_actuator: actuator("fingers")?,
            overhead_camera,
            object_table_pair,
            closed_finger_gap,
            gripper_bodies,
            gripper_geom,
        })
    }

    /// True when body `b` belongs to the gripper's subtree.
    pub fn body_in_gripper(&self, b: usize) -> bool {
        self.gripper_bodies.get(b).copied().unwrap_or(false)
    }

    /// True when geom `g` belongs to the gripper's subtree.
    pub fn is_gripper_geom(&self, g: usize) -> bool {
        self.gripper_geom.get(g).copied().unwrap_or(false)
    }
}
