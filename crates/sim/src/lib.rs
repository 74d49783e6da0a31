//! The push scene on real MuJoCo 3.17.0.
//!
//! This is the only crate that names `mujoco-rs` types. It gives the task layer physical facts,
//! not task meaning: load the scene and check MuJoCo's version ([`Sim::load`]), resolve every
//! id once ([`SceneIds`]), set an initial state, apply physical perturbations
//! ([`PhysicsParams`]: the `object_table` pair friction and the object mass), step one control
//! period and report the contact forces seen during it ([`ActionReadings`]), detect NaN/Inf and
//! MuJoCo's instability warnings, and hash the state.
//!
//! Why the friction perturbation scales the explicit `object_table` pair: for a dynamic contact
//! MuJoCo combines two geoms' friction by maximum, so scaling one geom would do nothing once the
//! other is larger. The pair's friction is exactly what acts.

mod error;
mod identity;
#[cfg(feature = "render")]
mod render;
mod scene;
mod view;

use std::path::{Path, PathBuf};

use mujoco_rs::mujoco_c::mjtWarning;
use mujoco_rs::prelude::{MjData, MjModel};

pub use error::SimError;
pub use identity::{SHIPPED_SCENE_SHA256, SceneIdentity};
#[cfg(feature = "render")]
pub use render::{FrameRenderer, FrameServer, GHOST_MARGIN, GHOST_RGBA, Ghost};
pub use scene::SceneIds;
pub use view::View;

/// The MuJoCo version every result of this build is computed with.
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Physics steps per action (0.04 s control period at dt = 0.002 s).
pub const PHYSICS_STEPS_PER_ACTION: usize = 20;

/// The scene shipped with the project, relative to the repository root.
pub const DEFAULT_SCENE: &str = "models/push/scene.xml";

/// Absolute path of the shipped scene (resolved at compile time from this crate's location).
pub fn default_scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(DEFAULT_SCENE)
}

/// Returns the loaded MuJoCo library's version, or an error if it is not [`MUJOCO_VERSION`].
pub fn check_mujoco_version() -> Result<&'static str, SimError> {
    let found = mujoco_rs::mujoco_version();
    if found == MUJOCO_VERSION {
        Ok(found)
    } else {
        Err(SimError::MujocoVersion { found: found.to_string(), expected: MUJOCO_VERSION })
    }
}

/// MuJoCo appends every warning to `MUJOCO_LOG.TXT` in the working directory by default; a
/// harness run in a user's folder must not litter it. Warnings still go to stderr, and
/// instability is reported through [`ActionReadings::unstable`].
fn quiet_log_file() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let config = mujoco_rs::wrappers::mj_logging::log_config().with_logto_file(false);
        // SAFETY: runs once, before this process loads its first model (every load passes
        // here first), so no other thread is inside MuJoCo.
        unsafe { mujoco_rs::wrappers::mj_logging::set_log_config(config) };
    });
}

/// Physical perturbations that live in the MuJoCo model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsParams {
    /// Multiplies the sliding (and torsional/rolling) friction of the `object_table` pair.
    pub friction_scale: f64,
    /// Multiplies the object's mass and inertia.
    pub object_mass_scale: f64,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        Self { friction_scale: 1.0, object_mass_scale: 1.0 }
    }
}

impl PhysicsParams {
    /// Rejects non-finite or non-positive scales, naming the field.
    pub fn validate(&self) -> Result<(), SimError> {
        for (field, value) in
            [("friction_scale", self.friction_scale), ("object_mass_scale", self.object_mass_scale)]
        {
            if !value.is_finite() {
                return Err(SimError::InvalidParameter { field, value, reason: "must be finite" });
            }
            if value <= 0.0 {
                return Err(SimError::InvalidParameter { field, value, reason: "must be > 0" });
            }
        }
        Ok(())
    }
}

/// Where everything starts: gripper fingertip centre, object pose, goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialState {
    /// `grip_center` position (world); also the initial position target.
    pub gripper: [f64; 3],
    /// Object centre (world).
    pub object_pos: [f64; 3],
    /// Object yaw about world z, radians.
    pub object_yaw: f64,
    /// Goal position on the table plane.
    pub goal: [f64; 2],
}

/// What happened during one control period (the physics steps of one action).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActionReadings {
    /// Peak over the period of the summed gripper–table contact normal force, N.
    pub peak_gripper_table_force: f64,
    /// Peak over the period of the summed gripper–object contact normal force, N.
    pub peak_gripper_object_force: f64,
    /// Summed gripper–object contact normal force at the last physics step, N.
    pub last_gripper_object_force: f64,
    /// Any gripper geom touched the object at the last physics step.
    pub last_contact: bool,
    /// The state became non-finite or MuJoCo warned of instability.
    pub unstable: Option<Instability>,
}

/// Why the simulation is considered unstable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Instability {
    /// A NaN or Inf appeared in `qpos` or `qvel`.
    NonFinite,
    /// MuJoCo raised `mjWARN_BADQPOS`, `mjWARN_BADQVEL` or `mjWARN_BADQACC` (it then resets the
    /// data itself, so the state after this is not a continuation of the episode).
    MujocoWarning,
}

/// Kind of a scene joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Prismatic (`slide`).
    Slide,
    /// Revolute (`hinge`).
    Hinge,
    /// Ball.
    Ball,
    /// Free (6-DoF).
    Free,
}

/// A joint as the compiled model describes it (for checks against the URDF).
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    /// Joint name.
    pub name: String,
    /// Joint kind.
    pub kind: JointKind,
    /// Axis in the parent body frame.
    pub axis: [f64; 3],
    /// Position limits, if the joint is limited.
    pub range: Option<[f64; 2]>,
    /// Force range of the actuator driving this joint directly, if any.
    pub actuator_force_range: Option<[f64; 2]>,
    /// Name of the body the joint moves.
    pub body: String,
}

/// The push scene: a MuJoCo model and data plus the ids push-v1 needs, resolved once.
#[derive(Debug)]
pub struct Sim {
    data: MjData<Box<MjModel>>,
    ids: SceneIds,
    path: PathBuf,
    nominal_pair_friction: [f64; 5],
    nominal_object_mass: f64,
    nominal_object_inertia: [f64; 3],
    params: PhysicsParams,
}

impl Sim {
    /// Loads `path`, checks the MuJoCo version and resolves every required element.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SimError> {
        check_mujoco_version()?;
        quiet_log_file();
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(SimError::Load { path, message: "no such file".into() });
        }
        let model = MjModel::from_xml(&path)
            .map_err(|e| SimError::Load { path: path.clone(), message: e.to_string() })?;
        let ids = SceneIds::resolve(&model, &path)?;
        let nominal_pair_friction = model.pair_friction()[ids.object_table_pair];
        let nominal_object_mass = model.body_mass()[ids.object_body];
        let nominal_object_inertia = model.body_inertia()[ids.object_body];
        let mut data = MjData::new(Box::new(model));
        data.forward();
        Ok(Self {
            data,
            ids,
            path,
            nominal_pair_friction,
            nominal_object_mass,
            nominal_object_inertia,
            params: PhysicsParams::default(),
        })
    }

    /// The MuJoCo model and data, for the renderer.
    #[cfg(feature = "render")]
    pub(crate) fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// Loads the scene shipped in `models/push/`.
    pub fn load_default() -> Result<Self, SimError> {
        Self::load(default_scene_path())
    }

    /// The scene file this simulation was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The resolved element ids.
    pub fn ids(&self) -> &SceneIds {
        &self.ids
    }

    /// Every joint of the gripper's subtree, in model order.
    pub fn gripper_joints(&self) -> Vec<JointInfo> {
        use mujoco_rs::mujoco_c::mjtJoint;
        use mujoco_rs::prelude::MjtObjBase;
        let m = self.data.model();
        let limited = m.jnt_limited();
        let mut out = Vec::new();
        for (j, &is_limited) in limited.iter().enumerate() {
            let body = m.jnt_bodyid()[j] as usize;
            if !self.ids.body_in_gripper(body) {
                continue;
            }
            let kind = match m.jnt_type()[j] {
                mjtJoint::mjJNT_SLIDE => JointKind::Slide,
                mjtJoint::mjJNT_HINGE => JointKind::Hinge,
                mjtJoint::mjJNT_BALL => JointKind::Ball,
                mjtJoint::mjJNT_FREE => JointKind::Free,
            };
            let actuator_force_range = (0..m.ffi().nu as usize)
                .find(|&a| m.actuator_trnid()[a][0] as usize == j && m.actuator_trntype()[a] as u32 == 0)
                .map(|a| m.actuator_forcerange()[a]);
            out.push(JointInfo {
                name: m.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or_default().to_string(),
                kind,
                axis: m.jnt_axis()[j],
                range: is_limited.then(|| m.jnt_range()[j]),
                actuator_force_range,
                body: m.id_to_name(MjtObjBase::mjOBJ_BODY, body).unwrap_or_default().to_string(),
            });
        }
        out
    }

    /// Physics timestep of the model, s.
    pub fn timestep(&self) -> f64 {
        self.data.model().opt().timestep
    }

    /// Simulated time since the last reset, s.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// The physical perturbation currently applied.
    pub fn params(&self) -> PhysicsParams {
        self.params
    }

    /// Applies friction and mass scales relative to the scene's nominal values.
    pub fn set_params(&mut self, params: PhysicsParams) -> Result<(), SimError> {
        params.validate()?;
        if params == self.params {
            return Ok(());
        }
        let ids = self.ids.clone();
        // SAFETY: only float parameters are written (friction, mass, inertia); no index, size or
        // address field changes, which is what `model_mut` is unsafe about. `set_const` then
        // recomputes the derived constants.
        let model = unsafe { self.data.model_mut() };
        let mut friction = self.nominal_pair_friction;
        for f in friction.iter_mut() {
            *f *= params.friction_scale;
        }
        model.pair_friction_mut()[ids.object_table_pair] = friction;
        model.body_mass_mut()[ids.object_body] = self.nominal_object_mass * params.object_mass_scale;
        let mut inertia = self.nominal_object_inertia;
        for i in inertia.iter_mut() {
            *i *= params.object_mass_scale;
        }
        model.body_inertia_mut()[ids.object_body] = inertia;
        self.data.set_const();
        self.params = params;
        Ok(())
    }

    /// Sliding friction of the `object_table` pair as the model now has it.
    pub fn object_table_friction(&self) -> f64 {
        self.data.model().pair_friction()[self.ids.object_table_pair][0]
    }

    /// Object mass as the model now has it, kg.
    pub fn object_mass(&self) -> f64 {
        self.data.model().body_mass()[self.ids.object_body]
    }

    /// Resets MuJoCo's data and places gripper (targets included), object and goal.
    pub fn set_initial_state(&mut self, init: &InitialState) {
        let ids = self.ids.clone();
        self.data.reset();
        {
            let qpos = self.data.qpos_mut();
            for axis in 0..3 {
                qpos[ids.gripper_qpos[axis]] = init.gripper[axis];
            }
            qpos[ids.finger_qpos[0]] = 0.0;
            qpos[ids.finger_qpos[1]] = 0.0;
            let o = ids.object_qpos;
            qpos[o..o + 3].copy_from_slice(&init.object_pos);
            let half = 0.5 * init.object_yaw;
            qpos[o + 3..o + 7].copy_from_slice(&[half.cos(), 0.0, 0.0, half.sin()]);
        }
        {
            let ctrl = self.data.ctrl_mut();
            for axis in 0..3 {
                ctrl[ids.gripper_actuators[axis]] = init.gripper[axis];
            }
            ctrl[ids.finger_actuator] = 0.0;
        }
        self.data.mocap_pos_mut()[ids.goal_mocap] = [init.goal[0], init.goal[1], 0.0];
        self.data.forward();
    }

    /// Sets the gripper's position targets (x, y, z actuators). The caller clips to the workspace.
    pub fn set_gripper_target(&mut self, target: [f64; 3]) {
        let ids = &self.ids;
        let ctrl = self.data.ctrl_mut();
        for axis in 0..3 {
            ctrl[ids.gripper_actuators[axis]] = target[axis];
        }
    }

    /// The gripper's current position targets.
    pub fn gripper_target(&self) -> [f64; 3] {
        let ctrl = self.data.ctrl();
        std::array::from_fn(|axis| ctrl[self.ids.gripper_actuators[axis]])
    }

    /// Runs `n` physics steps and reports the contact forces seen and any instability.
    /// Stops early at the first unstable step.
    pub fn step(&mut self, n: usize) -> ActionReadings {
        let mut out = ActionReadings::default();
        for _ in 0..n {
            self.data.step();
            let (object_force, table_force, contact) = self.gripper_contact_forces();
            out.peak_gripper_object_force = out.peak_gripper_object_force.max(object_force);
            out.peak_gripper_table_force = out.peak_gripper_table_force.max(table_force);
            out.last_gripper_object_force = object_force;
            out.last_contact = contact;
            if let Some(why) = self.instability() {
                out.unstable = Some(why);
                break;
            }
        }
        // `mj_step` computes positions and orientations (xpos, site_xpos, xquat, …) *before* it
        // integrates, so after the loop they describe the state one physics step ago while
        // qpos/qvel are current. Recompute them from the current qpos so that every reading
        // after an action describes the same instant (docs/push-v1.md, §Observation, fixed
        // choices). Costs one `mj_kinematics` per action (`pushbench bench env` measures it);
        // the physics itself is untouched: the next `mj_step` recomputes everything anyway.
        self.data.kinematics();
        out
    }

    /// Runs `n` bare `mj_step`s, reading nothing: the physics floor that benchmarks compare
    /// [`Sim::step`] against.
    pub fn step_raw(&mut self, n: usize) {
        for _ in 0..n {
            self.data.step();
        }
    }

    /// Summed normal forces of gripper–object and gripper–table contacts, and whether any
    /// gripper geom touches the object, at the current step.
    fn gripper_contact_forces(&self) -> (f64, f64, bool) {
        let ids = &self.ids;
        let (mut object_force, mut table_force, mut touching) = (0.0, 0.0, false);
        for (i, c) in self.data.contact().iter().enumerate() {
            let (g1, g2) = (c.geom1 as usize, c.geom2 as usize);
            let gripper = ids.is_gripper_geom(g1) || ids.is_gripper_geom(g2);
            if !gripper {
                continue;
            }
            let other = if ids.is_gripper_geom(g1) { g2 } else { g1 };
            if other == ids.object_geom {
                touching = true;
                object_force += self.data.contact_force(i)[0].abs();
            } else if other == ids.table_geom {
                table_force += self.data.contact_force(i)[0].abs();
            }
        }
        (object_force, table_force, touching)
    }

    /// NaN/Inf in the state, or MuJoCo's own bad-qpos/qvel/qacc warnings since the last reset.
    pub fn instability(&self) -> Option<Instability> {
        let warnings = self.data.warning();
        let warned = [mjtWarning::mjWARN_BADQPOS, mjtWarning::mjWARN_BADQVEL, mjtWarning::mjWARN_BADQACC]
            .iter()
            .any(|w| warnings[*w as usize].number > 0);
        if warned {
            return Some(Instability::MujocoWarning);
        }
        let finite = self.data.qpos().iter().chain(self.data.qvel()).all(|v| v.is_finite());
        if finite { None } else { Some(Instability::NonFinite) }
    }

    /// `grip_center` position, world, at the current state (kinematics are recomputed after
    /// every [`Sim::step`] and at every reset, so this never lags qpos).
    pub fn grip_pos(&self) -> [f64; 3] {
        self.data.site_xpos()[self.ids.grip_center_site]
    }

    /// The gantry joints' positions (qpos of `x`, `y`, `z`). On the shipped scene each joint's
    /// `ref` equals the gripper body's position and `grip_center` sits at the body origin, so
    /// this equals [`Sim::grip_pos`]; tests use it as the independent reading of the same point.
    pub fn gripper_joint_pos(&self) -> [f64; 3] {
        let qpos = self.data.qpos();
        std::array::from_fn(|axis| qpos[self.ids.gripper_qpos[axis]])
    }

    /// Gripper linear velocity (the x, y, z joint velocities: the gantry is Cartesian).
    pub fn grip_vel(&self) -> [f64; 3] {
        let qvel = self.data.qvel();
        std::array::from_fn(|axis| qvel[self.ids.gripper_dof[axis]])
    }

    /// Object centre, world.
    pub fn object_pos(&self) -> [f64; 3] {
        let q = self.data.qpos();
        let o = self.ids.object_qpos;
        [q[o], q[o + 1], q[o + 2]]
    }

    /// Object orientation as a unit quaternion (w, x, y, z), world.
    pub fn object_quat(&self) -> [f64; 4] {
        let q = self.data.qpos();
        let o = self.ids.object_qpos + 3;
        [q[o], q[o + 1], q[o + 2], q[o + 3]]
    }

    /// Object linear velocity, world.
    pub fn object_linear_velocity(&self) -> [f64; 3] {
        let v = self.data.qvel();
        let o = self.ids.object_dof;
        [v[o], v[o + 1], v[o + 2]]
    }

    /// Sets the object's linear velocity (world) and zero angular velocity: a kick.
    /// Non-finite values are accepted on purpose: they are how tests force an instability.
    pub fn set_object_linear_velocity(&mut self, v: [f64; 3]) {
        let o = self.ids.object_dof;
        let qvel = self.data.qvel_mut();
        qvel[o..o + 3].copy_from_slice(&v);
        qvel[o + 3..o + 6].fill(0.0);
    }

    /// Distance between the two fingers' inner faces, m.
    pub fn finger_gap(&self) -> f64 {
        let q = self.data.qpos();
        self.ids.closed_finger_gap + q[self.ids.finger_qpos[0]] + q[self.ids.finger_qpos[1]]
    }

    /// Nominal pose of the `overhead` camera: position and rotation matrix (row-major,
    /// columns = camera axes in world), as the model defines it.
    pub fn camera_pose(&self) -> ([f64; 3], [f64; 9]) {
        let id = self.ids.overhead_camera;
        (self.data.cam_xpos()[id], self.data.cam_xmat()[id])
    }

    /// A stable hash of the physical state (time, qpos, qvel, act, ctrl, mocap): equal hashes
    /// mean bit-identical states on this build.
    pub fn state_hash(&self) -> u64 {
        let d = &self.data;
        let mut v: Vec<f64> = Vec::with_capacity(64);
        v.push(d.time());
        v.extend_from_slice(d.qpos());
        v.extend_from_slice(d.qvel());
        v.extend_from_slice(d.act());
        v.extend_from_slice(d.ctrl());
        for p in d.mocap_pos() {
            v.extend_from_slice(p);
        }
        gym::hash_f64s(&v)
    }
}
