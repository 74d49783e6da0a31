//! Offscreen frames of the `overhead` camera (feature `render`), for evaluation videos.
//!
//! mujoco-rs renders through an EGL pbuffer context; with Mesa's software EGL this works on
//! machines without a display or GPU. Where no context can be made, [`FrameRenderer::new`]
//! returns an error (it never aborts), and callers go on without video.
//!
//! A frame can carry a [`Ghost`]: a translucent box of the object's size at a pose the caller
//! gives (the pose the robot perceives), added as a decoration geom to the scene MuJoCo draws
//! (`mjv_initGeom` into the renderer's user scene, merged after `mjv_updateScene`). It is drawn
//! a little larger than the object, so where belief and truth coincide it wraps the block
//! instead of fighting it for the same depth.

use mujoco_rs::prelude::{MjtGeom, MjvCamera};
use mujoco_rs::renderer::MjRenderer;

use crate::{Sim, SimError};

/// How much larger than the object the ghost is drawn, per half-size, m.
pub const GHOST_MARGIN: f64 = 0.002;
/// The ghost's colour (RGBA; translucent).
pub const GHOST_RGBA: [f32; 4] = [0.15, 0.55, 1.0, 0.4];

/// A perceived object pose to draw as a translucent box: position (world, m) and yaw about
/// world z (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ghost {
    /// Centre, world frame, m.
    pub pos: [f64; 3],
    /// Yaw about world z, rad.
    pub yaw: f64,
}

/// Renders RGB frames (row-major, top row first, 3 bytes a pixel) of the `overhead` camera.
#[derive(Debug)]
pub struct FrameRenderer {
    renderer: MjRenderer,
    width: usize,
    height: usize,
    object_half: [f64; 3],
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
            .num_visual_user_geom(1)
            .build(model)
            .map_err(|e| SimError::Render(e.to_string()))?;
        let object_half = model.geom_size()[sim.ids.object_geom];
        Ok(Self { renderer, width, height, object_half })
    }

    /// Frame size (width, height).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Renders the current state of `sim`; returns its RGB bytes.
    pub fn render(&mut self, sim: &mut Sim) -> Result<&[u8], SimError> {
        self.render_with(sim, None)
    }

    /// Renders the current state of `sim` with `ghost` drawn in the scene (none: the plain
    /// frame); returns its RGB bytes.
    pub fn render_with(&mut self, sim: &mut Sim, ghost: Option<Ghost>) -> Result<&[u8], SimError> {
        self.renderer.sync_data(sim.data_mut()).map_err(|e| SimError::Render(e.to_string()))?;
        let scene = self.renderer.user_scene_mut();
        scene.clear_geom();
        if let Some(g) = ghost {
            let (s, c) = g.yaw.sin_cos();
            // Row-major rotation about z, as MuJoCo stores geom frames.
            let mat = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0];
            let size = self.object_half.map(|h| h + GHOST_MARGIN);
            // SAFETY: mjv_initGeom leaves matid and texid at -1 (no material, no texture) and a
            // box is neither a flex nor a skin, so the geom indexes nothing in the context.
            unsafe {
                scene.try_create_geom(
                    MjtGeom::mjGEOM_BOX,
                    Some(size),
                    Some(g.pos),
                    Some(mat),
                    Some(GHOST_RGBA),
                )
            }
            .map_err(|e| SimError::Render(e.to_string()))?;
        }
        self.renderer.render().map_err(|e| SimError::Render(e.to_string()))?;
        self.renderer.rgb_flat().ok_or_else(|| SimError::Render("the renderer produced no RGB frame".into()))
    }
}
