//! Errors of the simulation layer. Each names the file and the element or field at fault.

use std::path::PathBuf;

/// Everything that can go wrong loading or driving the push scene.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The linked MuJoCo library is not the version this build was made for.
    #[error(
        "MuJoCo version mismatch: the loaded library is {found}, pushbench needs {expected} \
         (run scripts/setup-mujoco.sh, and check LD_LIBRARY_PATH does not point at another libmujoco)"
    )]
    MujocoVersion {
        /// Version string reported by the loaded library.
        found: String,
        /// Version this build requires.
        expected: &'static str,
    },
    /// MuJoCo could not parse or compile the scene file.
    #[error("cannot load MJCF scene {path}: {message}")]
    Load {
        /// Scene file.
        path: PathBuf,
        /// MuJoCo's own message (it usually names the line and element).
        message: String,
    },
    /// A part that push-v1 requires by name is absent from the scene.
    #[error(
        "scene {path} has no {kind} named '{name}' (push-v1 requires it; see docs/push-v1.md §Scene, row `names`)"
    )]
    MissingElement {
        /// Scene file.
        path: PathBuf,
        /// MuJoCo object kind (`body`, `geom`, `joint`, ...).
        kind: &'static str,
        /// The required name.
        name: &'static str,
    },
    /// A required element exists but has the wrong type or shape.
    #[error("scene {path}: {kind} '{name}' {problem}")]
    BadElement {
        /// Scene file.
        path: PathBuf,
        /// MuJoCo object kind.
        kind: &'static str,
        /// Element name.
        name: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// Offscreen rendering failed (no EGL context, buffer too small, ...).
    #[error("rendering: {0}")]
    Render(String),
    /// A frame size the scene's offscreen buffer cannot hold.
    #[error(
        "a {width}×{height} frame does not fit the offscreen buffer of {scene}: 1×1 to {max_width}×{max_height} (its <visual><global offwidth offheight>)"
    )]
    FrameSize {
        /// Requested width.
        width: usize,
        /// Requested height.
        height: usize,
        /// The buffer's width.
        max_width: usize,
        /// The buffer's height.
        max_height: usize,
        /// The scene file.
        scene: String,
    },
    /// A physical parameter was given an impossible value.
    #[error("invalid physics parameter `{field}` = {value}: {reason}")]
    InvalidParameter {
        /// Field name as a panel condition spells it.
        field: &'static str,
        /// Offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
}
