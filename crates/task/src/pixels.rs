//! What a pixel agent observes: the last `frames` images of the episode through its actual
//! camera, stacked along the channels, and the proprioception vector beside them
//! (docs/push-v1.md §Images).
//!
//! Why proprioception is these fields: the gripper's own position and velocity, whether it
//! touches something, how hard, and how far apart its fingers are come from the robot's own
//! sensors, so a camera offset or the light cannot change them. Nothing about the object or the
//! goal is in it: those the agent must see. Stacking, oldest frame first, gives the image the
//! velocities one frame cannot show; at reset the first frame fills every slot.

use std::collections::VecDeque;

use gym::{ActionRef, Env, ImageShape, ObsLayout, Step};
use sim::{FrameRenderer, FrameServer};

use crate::obs::{self, ObsField};
use crate::{Condition, PushEnv, StepInfo, TaskError};

/// The state observation's fields the pixel agent gets beside the image.
pub const PROPRIO_FIELDS: [&str; 5] = ["grip_pos", "grip_vel", "contact", "grip_load", "finger_gap"];

/// The proprioception of a state observation: [`PROPRIO_FIELDS`]' values, in that order.
pub fn proprioception(state: &[f32]) -> Vec<f32> {
    proprio_fields().flat_map(|f| obs::values(state, &f).iter().copied()).collect()
}

/// Length of [`proprioception`]'s vector.
pub fn proprio_dim() -> usize {
    proprio_fields().map(|f| f.len).sum()
}

fn proprio_fields() -> impl Iterator<Item = ObsField> {
    PROPRIO_FIELDS
        .iter()
        .map(|name| obs::field(name).expect("every proprioception field is an observation field"))
}

/// Image size and stack depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelConfig {
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, pixels.
    pub height: usize,
    /// Frames stacked (≥ 1).
    pub frames: usize,
}

impl Default for PixelConfig {
    /// 64 × 64 RGB, the last 3 frames.
    fn default() -> Self {
        Self { width: 64, height: 64, frames: 3 }
    }
}

impl PixelConfig {
    /// `pixels 64×64 RGB, 3 frames stacked, and proprioception`: how run.json and a report's
    /// provenance name what a pixel policy observes.
    pub fn label(&self) -> String {
        format!(
            "pixels {}×{} RGB, {} frames stacked, and proprioception",
            self.width, self.height, self.frames
        )
    }

    /// The stacked image, as an observation layout names it.
    pub fn image(&self) -> ImageShape {
        ImageShape { height: self.height, width: self.width, frames: self.frames }
    }

    /// Bytes of one stacked observation ([`ImageShape::stacked_len`]).
    pub fn stacked_len(&self) -> usize {
        self.image().stacked_len()
    }

    /// The audit log metadata of a pixel policy's evaluation: the frames' width, height and
    /// count, under [`PixelConfig::METADATA_KEYS`] (what a video needs to re-render its view).
    pub fn metadata(&self) -> [(&'static str, String); 3] {
        let [w, h, f] = Self::METADATA_KEYS;
        [(w, self.width.to_string()), (h, self.height.to_string()), (f, self.frames.to_string())]
    }

    /// [`PixelConfig::metadata`]'s keys.
    pub const METADATA_KEYS: [&'static str; 3] = ["pixels_width", "pixels_height", "pixels_frames"];

    /// The frames a log's metadata names: `None` when it has none of the keys (a state policy's
    /// log), an error naming the key when one is missing or not a whole number ≥ 1.
    pub fn from_metadata(meta: &std::collections::BTreeMap<String, String>) -> Result<Option<Self>, String> {
        if Self::METADATA_KEYS.iter().all(|k| !meta.contains_key(*k)) {
            return Ok(None);
        }
        let value = |key: &str| -> Result<usize, String> {
            let text =
                meta.get(key).ok_or_else(|| format!("its metadata names pixels but has no `{key}`"))?;
            text.parse::<usize>()
                .ok()
                .filter(|&v| v >= 1)
                .ok_or_else(|| format!("metadata `{key}` is `{text}`, not a whole number ≥ 1"))
        };
        let [w, h, f] = Self::METADATA_KEYS;
        Ok(Some(Self { width: value(w)?, height: value(h)?, frames: value(f)? }))
    }
}

/// The last `frames` frames of one episode, stacked (see the module docs). Rendering is the
/// caller's ([`PixelObserver`] renders with its own renderer; the batched evaluator shares one
/// renderer among many episodes' stacks).
#[derive(Debug, Clone)]
pub struct FrameStack {
    config: PixelConfig,
    /// The last `frames` frames, oldest first.
    recent: VecDeque<Vec<u8>>,
    stacked: Vec<u8>,
}

impl FrameStack {
    /// An empty stack for frames of `config`'s size.
    pub fn new(config: PixelConfig) -> Self {
        Self { config, recent: VecDeque::with_capacity(config.frames), stacked: Vec::new() }
    }

    /// An episode's first frame, in every slot; returns the stacked observation.
    pub fn start(&mut self, frame: &[u8]) -> &[u8] {
        self.recent.clear();
        for _ in 0..self.config.frames {
            self.recent.push_back(frame.to_vec());
        }
        self.stack()
    }

    /// The frame after a step: the oldest dropped, this one last; returns the stacked
    /// observation.
    pub fn push(&mut self, frame: &[u8]) -> &[u8] {
        if self.recent.len() == self.config.frames {
            self.recent.pop_front();
        }
        self.recent.push_back(frame.to_vec());
        self.stack()
    }

    /// The newest frame (`None` before [`FrameStack::start`]).
    pub fn newest(&self) -> Option<&[u8]> {
        self.recent.back().map(Vec::as_slice)
    }

    /// The current stacked observation (empty before [`FrameStack::start`]).
    pub fn stacked(&self) -> &[u8] {
        &self.stacked
    }

    /// `height × width × 3·frames`, channels-last: pixel (y, x)'s RGB of every frame in turn,
    /// oldest first.
    fn stack(&mut self) -> &[u8] {
        let pixels = self.config.width * self.config.height;
        self.stacked.resize(self.config.stacked_len(), 0);
        let depth = 3 * self.config.frames;
        for (slot, frame) in self.recent.iter().enumerate() {
            for p in 0..pixels {
                self.stacked[p * depth + 3 * slot..][..3].copy_from_slice(&frame[3 * p..3 * p + 3]);
            }
        }
        &self.stacked
    }
}

/// Renders and stacks one episode's frames (see the module docs).
#[derive(Debug)]
pub struct PixelObserver {
    renderer: FrameRenderer,
    stack: FrameStack,
}

impl PixelObserver {
    /// An observer for `env`'s scene; refused, naming the value, when `frames` is 0 or the
    /// size does not fit the scene's offscreen buffer, and when no GL context can be made.
    pub fn new(env: &PushEnv, config: PixelConfig) -> Result<Self, TaskError> {
        let renderer = renderer_for(env, config)?;
        Ok(Self { renderer, stack: FrameStack::new(config) })
    }

    /// Who draws its frames ([`FrameRenderer::gl_identity`]).
    pub fn gl_identity(&mut self) -> Option<String> {
        self.renderer.gl_identity()
    }

    /// The first stacked observation of an episode `env` was just reset to: its frame in every
    /// slot.
    pub fn reset(&mut self, env: &mut PushEnv) -> Result<&[u8], TaskError> {
        Ok(self.stack.start(env.render(&mut self.renderer)?))
    }

    /// The stacked observation after a step of `env`: the oldest frame dropped, the new one last.
    pub fn observe(&mut self, env: &mut PushEnv) -> Result<&[u8], TaskError> {
        Ok(self.stack.push(env.render(&mut self.renderer)?))
    }
}

/// A renderer of `config`'s frame size for `env`'s scene, `config` checked first (0 frames,
/// a size the offscreen buffer cannot hold, no GL context: named errors).
pub fn renderer_for(env: &PushEnv, config: PixelConfig) -> Result<FrameRenderer, TaskError> {
    check_frames(config)?;
    Ok(FrameRenderer::new(env.sim(), config.width, config.height)?)
}

fn check_frames(config: PixelConfig) -> Result<(), TaskError> {
    if config.frames == 0 {
        return Err(TaskError::Pixels("frames must be at least 1, got 0".into()));
    }
    Ok(())
}

/// push-v1 observed through pixels: each observation is the [`proprioception`] of the state,
/// then the stacked frames' bytes as `f32` ([`gym::ObsLayout`] says so), rendered through the
/// actual camera of the episode's condition. Steps, rewards, ends and infos are [`PushEnv`]'s.
/// Its frames come from a [`FrameServer`], so the environment can move between threads (the
/// pipelined collector's).
#[derive(Debug)]
pub struct PixelPushEnv {
    env: PushEnv,
    server: FrameServer,
    stack: FrameStack,
    config: PixelConfig,
    /// The state observation of the last reset or step (what the audit's `obs_hash` hashes).
    state: Vec<f32>,
}

impl PixelPushEnv {
    /// `env` seen through `config`'s frames; refused, naming the value, when `frames` is 0 or
    /// the size does not fit the scene's offscreen buffer, and when no GL context can be made.
    pub fn new(env: PushEnv, config: PixelConfig) -> Result<Self, TaskError> {
        check_frames(config)?;
        let server = FrameServer::new(env.sim(), config.width, config.height)?;
        Ok(Self { env, server, stack: FrameStack::new(config), config, state: Vec::new() })
    }

    /// The state environment underneath.
    pub fn state_env(&self) -> &PushEnv {
        &self.env
    }

    /// Who draws its frames ([`FrameRenderer::gl_identity`]).
    pub fn gl_identity(&mut self) -> Option<String> {
        self.server.gl_identity()
    }

    /// The state observation of the last reset or step.
    pub fn state_obs(&self) -> &[f32] {
        &self.state
    }

    /// The stacked frames of the last reset or step (the observation's image, as bytes).
    pub fn stacked(&self) -> &[u8] {
        self.stack.stacked()
    }

    fn frame(&mut self) -> Result<&[u8], TaskError> {
        let view = self.env.view();
        Ok(self.server.render(self.env.sim(), &view)?)
    }

    fn observation(state: &[f32], stacked: &[u8]) -> Vec<f32> {
        let mut obs = proprioception(state);
        obs.extend(stacked.iter().map(|&b| f32::from(b)));
        obs
    }
}

impl Env for PixelPushEnv {
    type Condition = Condition;
    type Info = StepInfo;
    type Error = TaskError;

    fn obs_dim(&self) -> usize {
        self.obs_layout().len()
    }

    fn obs_layout(&self) -> ObsLayout {
        ObsLayout { vector: proprio_dim(), image: Some(self.config.image()) }
    }

    fn action_space(&self) -> gym::ActionSpace {
        self.env.action_space()
    }

    fn reset(&mut self, seed: u64, condition: &Condition) -> Result<Vec<f32>, TaskError> {
        let state = self.env.reset(seed, condition)?;
        let frame = self.frame()?.to_vec();
        let obs = Self::observation(&state, self.stack.start(&frame));
        self.state = state;
        Ok(obs)
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<StepInfo>, TaskError> {
        let step = self.env.step(action)?;
        let frame = self.frame()?.to_vec();
        let obs = Self::observation(&step.obs, self.stack.push(&frame));
        self.state = step.obs;
        Ok(Step { obs, ..step })
    }
}

#[cfg(test)]
mod tests {
    /// The pipelined collector steps a training environment on another thread.
    #[test]
    fn a_pixel_environment_can_move_between_threads() {
        fn is_send<T: Send>() {}
        is_send::<super::PixelPushEnv>();
    }

    /// A log's frame size round-trips through its metadata; a state log has none; a partial or
    /// malformed one is an error naming the key.
    #[test]
    fn frame_metadata_round_trips_and_bad_values_name_their_key() {
        use super::PixelConfig;
        let config = PixelConfig { width: 24, height: 16, frames: 2 };
        let mut meta: std::collections::BTreeMap<String, String> =
            config.metadata().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        assert_eq!(PixelConfig::from_metadata(&meta), Ok(Some(config)));
        assert_eq!(PixelConfig::from_metadata(&Default::default()), Ok(None));
        meta.insert("pixels_frames".into(), "0".into());
        assert!(PixelConfig::from_metadata(&meta).unwrap_err().contains("`pixels_frames` is `0`"));
        meta.remove("pixels_height");
        assert!(PixelConfig::from_metadata(&meta).unwrap_err().contains("no `pixels_height`"));
    }
}
