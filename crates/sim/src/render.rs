//! Offscreen frames of the `overhead` camera (feature `render`), for evaluation videos.
//!
//! mujoco-rs renders through an EGL pbuffer context; with Mesa's software EGL this works on
//! machines without a display or GPU. Where no context can be made, [`FrameRenderer::new`]
//! returns an error (it never aborts), and callers go on without video.

use mujoco_rs::prelude::MjvCamera;
use mujoco_rs::renderer::MjRenderer;

use crate::{Sim, SimError};

/// Renders RGB frames (row-major, top row first, 3 bytes a pixel) of the `overhead` camera.
#[derive(Debug)]
pub struct FrameRenderer {
    renderer: MjRenderer,
    width: usize,
    height: usize,
}

impl FrameRenderer {
    /// A renderer for `sim`'s model at `width × height` (at most the model's offscreen buffer,
    /// 640 × 480 for the shipped scene).
    pub fn new(sim: &Sim, width: usize, height: usize) -> Result<Self, SimError> {
        let model = sim.data.model();
        let renderer = MjRenderer::builder()
            .width(width as u32)
            .height(height as u32)
            .camera(MjvCamera::new_fixed(sim.ids.overhead_camera))
            .rgb(true)
            .depth(false)
            .build(model)
            .map_err(|e| SimError::Render(e.to_string()))?;
        Ok(Self { renderer, width, height })
    }

    /// Frame size (width, height).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Renders the current state of `sim`; returns its RGB bytes.
    pub fn render(&mut self, sim: &mut Sim) -> Result<&[u8], SimError> {
        self.renderer.sync_data(sim.data_mut()).map_err(|e| SimError::Render(e.to_string()))?;
        self.renderer.render().map_err(|e| SimError::Render(e.to_string()))?;
        self.renderer.rgb_flat().ok_or_else(|| SimError::Render("the renderer produced no RGB frame".into()))
    }
}
