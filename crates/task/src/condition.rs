//! A panel condition: push-v1's perturbation fields, as data (docs/push-v1.md §Perturbations).
//!
//! `sim` applies the physical ones (friction, mass); this crate applies the rest (object pose
//! offsets at reset, the camera calibration error in perception, observation noise). The
//! camera offset and the lighting fields also act on rendered images ([`crate::PushEnv::view`]);
//! the lighting fields act on nothing else.

use serde::{Deserialize, Serialize};

use crate::TaskError;

/// One evaluation condition. Every field defaults to "no perturbation"; a condition with all
/// defaults is `nominal`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Condition {
    /// Name shown in tables and audit records.
    #[serde(default = "nominal_name")]
    pub name: String,
    /// Scales the sliding friction of the `object_table` pair (> 0).
    #[serde(default = "one")]
    pub friction_scale: f64,
    /// Added to the drawn initial object position (x, y), m.
    #[serde(default)]
    pub object_offset: [f64; 2],
    /// Added to the drawn initial object yaw, degrees.
    #[serde(default)]
    pub object_yaw_deg: f64,
    /// Scales the object's mass (> 0).
    #[serde(default = "one")]
    pub object_mass_scale: f64,
    /// Actual camera position offset in the nominal camera frame (x, y, z), m.
    #[serde(default)]
    pub camera_translation: [f64; 3],
    /// Actual camera rotation offset (roll, pitch, yaw), degrees; R = Rz(yaw)·Ry(pitch)·Rx(roll).
    #[serde(default)]
    pub camera_rotation_deg: [f64; 3],
    /// Standard deviation of Gaussian noise on `obj_pos_seen`, m (≥ 0).
    #[serde(default)]
    pub obs_noise_std: f64,
    /// Scales the diffuse colour of the scene's lights, the headlight's included (≥ 0, at
    /// most 10; images only). Left out of the serialised form at its default, so panels from
    /// before lighting keep their hash.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub light_diffuse_scale: f64,
    /// Scales the ambient colour of the scene's lights, the headlight's included (≥ 0, at
    /// most 10; images only). Omitted at its default, as above.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub light_ambient_scale: f64,
    /// Direction of the scene's light, world frame (non-zero; images only); absent: the
    /// scene's, straight down. Omitted when absent, as above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light_dir: Option<[f64; 3]>,
}

fn nominal_name() -> String {
    "nominal".into()
}
fn one() -> f64 {
    1.0
}
#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes a reference
fn is_one(v: &f64) -> bool {
    *v == 1.0
}

impl Default for Condition {
    fn default() -> Self {
        Self::nominal()
    }
}

impl Condition {
    /// No perturbation.
    pub fn nominal() -> Self {
        Self {
            name: nominal_name(),
            friction_scale: 1.0,
            object_offset: [0.0; 2],
            object_yaw_deg: 0.0,
            object_mass_scale: 1.0,
            camera_translation: [0.0; 3],
            camera_rotation_deg: [0.0; 3],
            obs_noise_std: 0.0,
            light_diffuse_scale: 1.0,
            light_ambient_scale: 1.0,
            light_dir: None,
        }
    }

    /// The physical part, for `sim`.
    pub fn physics(&self) -> sim::PhysicsParams {
        sim::PhysicsParams { friction_scale: self.friction_scale, object_mass_scale: self.object_mass_scale }
    }

    /// True when the camera pose differs from nominal.
    pub fn has_camera_offset(&self) -> bool {
        self.camera_translation.iter().chain(&self.camera_rotation_deg).any(|v| *v != 0.0)
    }

    /// Refuses impossible values, naming the condition and the field.
    pub fn validate(&self) -> Result<(), TaskError> {
        let bad = |field: &'static str, value: String, reason: &'static str| TaskError::InvalidCondition {
            condition: self.name.clone(),
            field,
            value,
            reason,
        };
        let positive =
            [("friction_scale", self.friction_scale), ("object_mass_scale", self.object_mass_scale)];
        for (field, v) in positive {
            if !v.is_finite() || v <= 0.0 {
                return Err(bad(field, v.to_string(), "must be a finite number > 0"));
            }
        }
        if !self.obs_noise_std.is_finite() || self.obs_noise_std < 0.0 {
            return Err(bad("obs_noise_std", self.obs_noise_std.to_string(), "must be a finite number ≥ 0"));
        }
        if !self.object_yaw_deg.is_finite() {
            return Err(bad("object_yaw_deg", self.object_yaw_deg.to_string(), "must be finite"));
        }
        let vectors: [(&'static str, &[f64]); 3] = [
            ("object_offset", &self.object_offset),
            ("camera_translation", &self.camera_translation),
            ("camera_rotation_deg", &self.camera_rotation_deg),
        ];
        for (field, v) in vectors {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(field, format!("{v:?}"), "every component must be finite"));
            }
        }
        if self.object_offset.iter().any(|o| o.abs() > 0.2) {
            return Err(bad(
                "object_offset",
                format!("{:?}", self.object_offset),
                "must be within ±0.2 m (the object would start off the reachable table)",
            ));
        }
        for (field, v) in [
            ("light_diffuse_scale", self.light_diffuse_scale),
            ("light_ambient_scale", self.light_ambient_scale),
        ] {
            if !v.is_finite() || !(0.0..=10.0).contains(&v) {
                return Err(bad(field, v.to_string(), "must be a finite number in [0, 10]"));
            }
        }
        if let Some(d) = self.light_dir
            && (d.iter().any(|x| !x.is_finite()) || d.iter().all(|x| *x == 0.0))
        {
            return Err(bad("light_dir", format!("{d:?}"), "must be a finite, non-zero direction"));
        }
        if self.camera_translation.iter().any(|t| t.abs() > 0.5) {
            return Err(bad(
                "camera_translation",
                format!("{:?}", self.camera_translation),
                "must be within ±0.5 m",
            ));
        }
        Ok(())
    }
}
