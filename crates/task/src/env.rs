//! push-v1 as a [`gym::Env`]: reset draws, control loop, observation, reward terms, events,
//! termination vs truncation (docs/push-v1.md §Control loop, §Events).
//!
//! Every action set steps through [`Env::step`]: an id for a discrete set, a vector for
//! `planar-box`, as the set's [`gym::ActionSpace`] declares. Both kinds end in one target update
//! (`move_target`) and one control period (`advance`), so they differ only in how an action
//! becomes a delta ([`crate::box_delta`] for both).
//!
//! Choices the definition leaves open, fixed here (all listed in docs/push-v1.md, "Choices this
//! implementation fixes"):
//! - The goal's minimum distance (0.10 m) is checked against the *drawn* object position, before
//!   a condition's `object_offset`: the same seed gives the same goal under every condition.
//! - Reset draws use ChaCha8 stream 0 of the episode seed; observation noise uses stream 1 —
//!   the definition's "stream seeded by (episode seed, 1)".
//! - Priority when several endings coincide: unstable, then object lost, then success, then the
//!   time limit. A step that ends `unstable` has all reward terms 0 and returns the previous
//!   (finite) observation, so no NaN ever reaches a learner.
//! - [`PushEnv::reset_to`] from an explicit initial state applies the condition's physics,
//!   camera and noise but not its object offsets: an explicit state is the whole truth.
//! - A `planar-box` action outside [−1, 1]² is clipped to the box before it moves the target
//!   (`StepInfo::action_clipped`); it is not a collision (only the *workspace* clip is), and a
//!   NaN/infinite value is refused, not clipped.
//! - Every value read after an action (observation, distances, events) describes the state
//!   after its last physics step: poses come from qpos, or from the kinematics that
//!   [`Sim::step`] recomputes after its loop (the arrays `mj_step` fills lag one physics step).

use gym::{ActionRef, ActionSpace, Env, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use sim::{InitialState, Sim};

use crate::obs::OBS_DIM;
use crate::{ActionSet, Condition, Perception, RewardTerms, TaskError};

/// Episode limit in actions; reaching it is a truncation.
pub const MAX_STEPS: usize = 100;
/// Success radius for the object–goal xy distance, m.
pub const SUCCESS_RADIUS: f64 = 0.03;
/// Gripper home (fingertip centre).
pub const HOME: [f64; 3] = [0.0, -0.15, 0.025];
/// Workspace bounds for the gripper target: |x|, |y| ≤ 0.30, 0.005 ≤ z ≤ 0.20.
pub const WORKSPACE_XY: f64 = 0.30;
/// Table-contact normal force above which a collision is counted, N.
pub const COLLISION_FORCE: f64 = 1.0;
/// Gripper–object normal force above which a force spike is counted, N.
pub const FORCE_SPIKE: f64 = 25.0;
/// Object-lost bounds: |x| or |y| beyond this, m.
pub const TABLE_HALF: f64 = 0.4;
/// Object-lost bound: z below this, m.
pub const LOST_Z: f64 = -0.02;

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// d < 0.03: terminated.
    Success,
    /// The object left the table: terminated.
    ObjectLost,
    /// NaN/Inf or a MuJoCo instability warning: terminated.
    Unstable,
    /// 100 actions: truncated (the TD target bootstraps through it).
    TimeLimit,
}

impl EndReason {
    /// Stable lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Success => "success",
            Self::ObjectLost => "object_lost",
            Self::Unstable => "unstable",
            Self::TimeLimit => "time_limit",
        }
    }
}

/// The events of one step (docs/push-v1.md §Events).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Events {
    /// d < 0.03 after the action.
    pub success: bool,
    /// A collision began this step.
    pub collision_onset: bool,
    /// A force spike began this step.
    pub force_spike_onset: bool,
    /// The object left the table.
    pub object_lost: bool,
    /// The simulation became unstable.
    pub unstable: bool,
}

/// Per-step detail in [`Step::info`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepInfo {
    /// Index of this action in the episode, from 0.
    pub step: usize,
    /// The reward term by term; `Step::reward == terms.total()`.
    pub terms: RewardTerms,
    /// Events of this step.
    pub events: Events,
    /// Set on the last step of an episode.
    pub end: Option<EndReason>,
    /// The action's target was clipped at the workspace boundary.
    pub clipped: bool,
    /// The action applied as a point of the `planar-box` set: the clipped vector for
    /// `planar-box`, the action's `box_action` for a discrete set (`push_pos_x` is (1, 0)).
    pub action: [f32; 2],
    /// `planar-box` only: the action given had a value outside [−1, 1] and was clipped to the
    /// box (always false for a discrete set, whose actions lie in it).
    pub action_clipped: bool,
    /// Peak gripper–table normal force during the action, N.
    pub peak_table_force: f64,
    /// Peak gripper–object normal force during the action, N.
    pub peak_object_force: f64,
    /// True object–goal xy distance after the action, m.
    pub goal_distance: f64,
}

/// The drawn or given start of an episode, in world terms.
pub type Start = InitialState;

/// push-v1 on one MuJoCo scene.
#[derive(Debug)]
pub struct PushEnv {
    sim: Sim,
    actions: ActionSet,
    condition: Condition,
    perception: Perception,
    noise: ChaCha8Rng,
    goal: [f64; 2],
    step_index: usize,
    finished: Option<EndReason>,
    started: bool,
    collision_prev: bool,
    spike_prev: bool,
    last_contact: bool,
    last_load: f64,
    obs: [f32; OBS_DIM],
}

impl PushEnv {
    /// push-v1 with the shipped scene and the default action set.
    pub fn new() -> Result<Self, TaskError> {
        Self::with_scene(sim::Sim::load_default()?, ActionSet::default())
    }

    /// push-v1 on a loaded scene with the given action set.
    pub fn with_scene(sim: Sim, actions: ActionSet) -> Result<Self, TaskError> {
        Ok(Self {
            sim,
            actions,
            condition: Condition::nominal(),
            perception: Perception::exact(),
            noise: ChaCha8Rng::seed_from_u64(0),
            goal: [0.0; 2],
            step_index: 0,
            finished: None,
            started: false,
            collision_prev: false,
            spike_prev: false,
            last_contact: false,
            last_load: 0.0,
            obs: [0.0; OBS_DIM],
        })
    }

    /// The action set.
    pub fn action_set(&self) -> ActionSet {
        self.actions
    }

    /// The simulation underneath (read-only: poses, forces, hashes).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Mutable access to the simulation, for tests that inject faults (e.g. a NaN velocity).
    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    /// The condition of the current episode.
    pub fn condition(&self) -> &Condition {
        &self.condition
    }

    /// The goal of the current episode.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// The start that `seed` draws under `condition` (docs/push-v1.md §Control loop, Reset),
    /// without touching the simulation.
    pub fn draw_start(seed: u64, condition: &Condition) -> Start {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let drawn = [rng.random_range(-0.10..=0.10), rng.random_range(-0.10..=0.10)];
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let goal = loop {
            let g: [f64; 2] = [rng.random_range(-0.15..=0.15), rng.random_range(-0.15..=0.15)];
            if (g[0] - drawn[0]).hypot(g[1] - drawn[1]) >= 0.10 {
                break g;
            }
        };
        Start {
            gripper: HOME,
            object_pos: [drawn[0] + condition.object_offset[0], drawn[1] + condition.object_offset[1], 0.025],
            object_yaw: yaw + condition.object_yaw_deg.to_radians(),
            goal,
        }
    }

    /// What an image of this episode sees besides the state (`sim::View`): the actual camera,
    /// nominal ∘ the condition's calibration error (the pose [`Perception`] assumes), and the
    /// condition's light. Nominal before the first reset.
    pub fn view(&self) -> sim::View {
        let c = &self.condition;
        let (camera_pos, camera_quat) = if c.has_camera_offset() {
            let (pos, mat) = self.sim.camera_pose();
            let (p, q) =
                crate::perception::actual_camera(pos, mat, c.camera_translation, c.camera_rotation_deg);
            (Some(p), Some(q))
        } else {
            (None, None)
        };
        sim::View {
            camera_pos,
            camera_quat,
            light_diffuse_scale: c.light_diffuse_scale,
            light_ambient_scale: c.light_ambient_scale,
            light_dir: c.light_dir,
        }
    }

    /// The current state rendered by `renderer` as this episode's camera sees it, under its
    /// condition's [`PushEnv::view`]: RGB bytes, row-major, top row first. The physics is not
    /// touched, so rendering never changes a state observation.
    pub fn render<'r>(&mut self, renderer: &'r mut sim::FrameRenderer) -> Result<&'r [u8], TaskError> {
        renderer.set_view(&self.view())?;
        Ok(renderer.render(&mut self.sim)?)
    }

    /// Starts an episode from an explicit state under `condition`; `seed` seeds the noise.
    pub fn reset_to(
        &mut self,
        start: &Start,
        condition: &Condition,
        seed: u64,
    ) -> Result<Vec<f32>, TaskError> {
        condition.validate()?;
        self.sim.set_params(condition.physics())?;
        self.sim.set_initial_state(start);
        self.perception = if condition.has_camera_offset() {
            let (pos, mat) = self.sim.camera_pose();
            Perception::new(pos, mat, condition.camera_translation, condition.camera_rotation_deg)
        } else {
            Perception::exact()
        };
        self.noise = ChaCha8Rng::seed_from_u64(seed);
        self.noise.set_stream(1);
        self.condition = condition.clone();
        self.goal = start.goal;
        self.step_index = 0;
        self.finished = None;
        self.started = true;
        self.collision_prev = false;
        self.spike_prev = false;
        self.last_contact = false;
        self.last_load = 0.0;
        self.observe();
        Ok(self.obs.to_vec())
    }

    /// Object–goal xy distance and gripper–object 3-D distance, from the true state.
    fn distances(&self) -> (f64, f64) {
        let o = self.sim.object_pos();
        let g = self.sim.grip_pos();
        let d = (o[0] - self.goal[0]).hypot(o[1] - self.goal[1]);
        let e = ((o[0] - g[0]).powi(2) + (o[1] - g[1]).powi(2) + (o[2] - g[2]).powi(2)).sqrt();
        (d, e)
    }

    /// Fills `self.obs` from the current state (docs/push-v1.md §Observation, in order).
    fn observe(&mut self) {
        let grip = self.sim.grip_pos();
        let vel = self.sim.grip_vel();
        let (mut seen, yaw) = self.perception.see(self.sim.object_pos(), self.sim.object_quat());
        let std = self.condition.obs_noise_std;
        if std > 0.0 {
            for v in seen.iter_mut() {
                let z: f64 = StandardNormal.sample(&mut self.noise);
                *v += std * z;
            }
        }
        let o = &mut self.obs;
        for i in 0..3 {
            o[i] = grip[i] as f32;
            o[3 + i] = vel[i] as f32;
            o[6 + i] = seen[i] as f32;
            o[13 + i] = (seen[i] - grip[i]) as f32;
        }
        o[9] = yaw.sin() as f32;
        o[10] = yaw.cos() as f32;
        o[11] = self.goal[0] as f32;
        o[12] = self.goal[1] as f32;
        o[16] = (self.goal[0] - seen[0]) as f32;
        o[17] = (self.goal[1] - seen[1]) as f32;
        o[18] = if self.last_contact { 1.0 } else { 0.0 };
        o[19] = self.last_load as f32;
        o[20] = self.sim.finger_gap() as f32;
    }
}

impl Env for PushEnv {
    type Condition = Condition;
    type Info = StepInfo;
    type Error = TaskError;

    fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    fn action_space(&self) -> ActionSpace {
        self.actions.space()
    }

    fn reset(&mut self, seed: u64, condition: &Condition) -> Result<Vec<f32>, TaskError> {
        condition.validate()?;
        let start = Self::draw_start(seed, condition);
        self.reset_to(&start, condition, seed)
    }

    /// An id of a discrete set, or a `planar-box` action a ∈ [−1, 1]² (docs/push-v1.md
    /// §Continuous set `planar-box`): values outside the box are clipped to it
    /// (`StepInfo::action_clipped` says so), then the target moves by 0.02·a m exactly as a
    /// discrete action's delta does. An out-of-range id, a vector of the wrong length, a
    /// NaN/infinite value, or an action of the other kind is an error, never a panic.
    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<StepInfo>, TaskError> {
        match action {
            ActionRef::Index(id) => {
                self.check_steppable()?;
                let a = self.actions.get(id)?;
                self.advance(a.delta, a.box_action, false)
            }
            ActionRef::Vector(v) => {
                if !self.actions.is_continuous() {
                    return Err(TaskError::ActionKind {
                        set: self.actions.name(),
                        expected: "a discrete action id",
                        got: format!("the continuous action {v:?}"),
                    });
                }
                self.check_steppable()?;
                let (a, action_clipped) = crate::actions::clip_to_box(v)?;
                self.advance(crate::actions::box_delta(a), a, action_clipped)
            }
        }
    }
}

impl PushEnv {
    /// `Ok` when an episode is running.
    fn check_steppable(&self) -> Result<(), TaskError> {
        if !self.started {
            return Err(TaskError::NotReset);
        }
        if let Some(end) = self.finished {
            return Err(TaskError::EpisodeOver(end.name()));
        }
        Ok(())
    }

    /// Moves the position target by `delta` (x, y), clipped to the workspace, z at its fixed
    /// height; true when the workspace clipped it. The one target update of every action set.
    fn move_target(&mut self, delta: [f64; 2]) -> bool {
        let target = self.sim.gripper_target();
        let wanted = [target[0] + delta[0], target[1] + delta[1]];
        let clipped_xy = wanted.map(|v| v.clamp(-WORKSPACE_XY, WORKSPACE_XY));
        self.sim.set_gripper_target([clipped_xy[0], clipped_xy[1], HOME[2]]);
        clipped_xy != wanted
    }

    /// Applies a target move of `delta` and plays the control period: events, reward terms,
    /// endings. `action` (the box point applied) and `action_clipped` go to the info as given.
    fn advance(
        &mut self,
        delta: [f64; 2],
        action: [f32; 2],
        action_clipped: bool,
    ) -> Result<Step<StepInfo>, TaskError> {
        let (d0, e0) = self.distances();
        let clipped = self.move_target(delta);
        let readings = self.sim.step(sim::PHYSICS_STEPS_PER_ACTION);
        self.step_index += 1;

        if readings.unstable.is_some() {
            self.finished = Some(EndReason::Unstable);
            let info = StepInfo {
                step: self.step_index - 1,
                terms: RewardTerms::default(),
                events: Events { unstable: true, ..Events::default() },
                end: self.finished,
                clipped,
                action,
                action_clipped,
                peak_table_force: readings.peak_gripper_table_force,
                peak_object_force: readings.peak_gripper_object_force,
                goal_distance: f64::NAN,
            };
            return Ok(Step {
                obs: self.obs.to_vec(),
                reward: 0.0,
                terminated: true,
                truncated: false,
                info,
            });
        }

        let (d1, e1) = self.distances();
        let collision_now = readings.peak_gripper_table_force > COLLISION_FORCE || clipped;
        let spike_now = readings.peak_gripper_object_force > FORCE_SPIKE;
        let o = self.sim.object_pos();
        let object_lost = o[0].abs() > TABLE_HALF || o[1].abs() > TABLE_HALF || o[2] < LOST_Z;
        let events = Events {
            success: !object_lost && d1 < SUCCESS_RADIUS,
            collision_onset: collision_now && !self.collision_prev,
            force_spike_onset: spike_now && !self.spike_prev,
            object_lost,
            unstable: false,
        };
        self.collision_prev = collision_now;
        self.spike_prev = spike_now;
        self.last_contact = readings.last_contact;
        self.last_load = readings.last_gripper_object_force;
        self.observe();

        let terms = RewardTerms::new(
            (d0, d1),
            (e0, e1),
            events.success,
            events.collision_onset,
            events.force_spike_onset,
        );
        let end = if object_lost {
            Some(EndReason::ObjectLost)
        } else if events.success {
            Some(EndReason::Success)
        } else if self.step_index >= MAX_STEPS {
            Some(EndReason::TimeLimit)
        } else {
            None
        };
        self.finished = end;
        let truncated = end == Some(EndReason::TimeLimit);
        let terminated = end.is_some() && !truncated;
        let info = StepInfo {
            step: self.step_index - 1,
            terms,
            events,
            end,
            clipped,
            action,
            action_clipped,
            peak_table_force: readings.peak_gripper_table_force,
            peak_object_force: readings.peak_gripper_object_force,
            goal_distance: d1,
        };
        Ok(Step { obs: self.obs.to_vec(), reward: terms.total(), terminated, truncated, info })
    }
}
