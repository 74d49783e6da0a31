//! What a rendered frame sees beyond the physical state (the actual camera, the light): data
//! the renderer (feature `render`) applies to its own copy of the model, never to the physics.

use crate::SimError;

/// What a frame sees beyond the physical state: where the `overhead` camera actually is and
/// how the scene is lit. [`View::nominal`] is the model as written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The actual camera's position, world frame, m (`None`: the model's).
    pub camera_pos: Option<[f64; 3]>,
    /// The actual camera's orientation (w, x, y, z), world frame (`None`: the model's).
    pub camera_quat: Option<[f64; 4]>,
    /// Scales the diffuse colour of every light, the headlight's included (≥ 0; 1: the model's).
    pub light_diffuse_scale: f64,
    /// Scales the ambient colour of every light, the headlight's included (≥ 0; 1: the
    /// model's).
    pub light_ambient_scale: f64,
    /// Direction of every light, world frame (`None`: the model's); normalised when applied.
    pub light_dir: Option<[f64; 3]>,
}

impl View {
    /// The model's camera and lights.
    pub fn nominal() -> Self {
        Self {
            camera_pos: None,
            camera_quat: None,
            light_diffuse_scale: 1.0,
            light_ambient_scale: 1.0,
            light_dir: None,
        }
    }

    /// `Ok` when every value is finite, the scales ≥ 0 and a light direction non-zero.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |what: &str| Err(SimError::Render(format!("view: {what}")));
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&self.camera_pos.unwrap_or_default())
            || !finite(&self.camera_quat.unwrap_or([1.0, 0.0, 0.0, 0.0]))
        {
            return bad("the camera pose must be finite");
        }
        if self.camera_quat.is_some_and(|q| q.iter().map(|x| x * x).sum::<f64>() < 1e-12) {
            return bad("the camera quaternion must be non-zero");
        }
        for (name, v) in [
            ("light_diffuse_scale", self.light_diffuse_scale),
            ("light_ambient_scale", self.light_ambient_scale),
        ] {
            if !v.is_finite() || v < 0.0 {
                return bad(&format!("{name} must be a finite number ≥ 0, got {v}"));
            }
        }
        if let Some(d) = self.light_dir
            && (!finite(&d) || d.iter().map(|x| x * x).sum::<f64>() < 1e-12)
        {
            return bad(&format!("light_dir must be a finite non-zero vector, got {d:?}"));
        }
        Ok(())
    }
}

impl Default for View {
    fn default() -> Self {
        Self::nominal()
    }
}

/// `v / |v|` (callers validated |v| > 0).
#[cfg_attr(not(feature = "render"), allow(dead_code))]
pub(crate) fn normalised<const N: usize>(v: [f64; N]) -> [f64; N] {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.map(|x| x / norm)
}
