//! The package's data: the shipped scene and panels, found beside the installed extension.
//!
//! Why not compiled-in paths: a wheel is installed away from the clone it was built from, and a
//! path into that clone breaks as soon as the clone moves (or on another machine). The wheel
//! carries `pushbench/data/models/` (the scene and every file it references) and
//! `pushbench/data/panels/` (see pyproject.toml), laid out as in the repository, and the
//! extension looks for them next to its own file (`pushbench._native.__file__`), so a scene hash
//! and a panel hash from an installed wheel are those of the repository's files.

use std::path::{Path, PathBuf};

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// `pushbench/data/` of the installed package.
fn package_data(py: Python<'_>) -> PyResult<PathBuf> {
    let module = py.import("pushbench._native")?;
    let file: PathBuf = module.getattr("__file__")?.extract()?;
    let package = file.parent().ok_or_else(|| {
        PyRuntimeError::new_err(format!(
            "pushbench._native.__file__ is {}, which has no folder",
            file.display()
        ))
    })?;
    Ok(package.join("data"))
}

/// The shipped scene of the installed package (`data/models/push/scene.xml`), canonical (the
/// path a result records).
pub(crate) fn shipped_scene(py: Python<'_>) -> PyResult<PathBuf> {
    let path = package_data(py)?.join(sim::DEFAULT_SCENE);
    Ok(std::fs::canonicalize(&path).unwrap_or(path))
}

/// The scene an env, an evaluation or a run record uses: the caller's, or the shipped one.
pub(crate) fn scene_or_shipped(py: Python<'_>, scene: Option<PathBuf>) -> PyResult<PathBuf> {
    match scene {
        Some(path) => Ok(path),
        None => shipped_scene(py),
    }
}

/// A panel given as a name (`default`, `smoke`, `tune`: `data/panels/NAME.toml` of the
/// installed package) or a path (anything with a `/` or ending in `.toml`).
pub(crate) fn panel_path(py: Python<'_>, panel: &str) -> PyResult<PathBuf> {
    if panel.contains(std::path::MAIN_SEPARATOR) || panel.ends_with(".toml") {
        return Ok(PathBuf::from(panel));
    }
    let dir = package_data(py)?.join("panels");
    let path = dir.join(format!("{panel}.toml"));
    if path.is_file() {
        return Ok(std::fs::canonicalize(&path).unwrap_or(path));
    }
    Err(PyValueError::new_err(format!(
        "panel '{panel}': no {} (known panels: {}; or give a path to a panel .toml)",
        path.display(),
        known_panels(&dir).join(", ")
    )))
}

/// Names of the panels in `dir`, sorted.
fn known_panels(dir: &Path) -> Vec<String> {
    let mut known: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok()?.file_name().to_str()?.strip_suffix(".toml").map(String::from))
                .collect()
        })
        .unwrap_or_default();
    known.sort();
    known
}

/// `_native.panel_path(panel)`: the panel file `pushbench.evaluate(panel=…)` reads.
#[pyfunction]
#[pyo3(name = "panel_path")]
pub(crate) fn py_panel_path(py: Python<'_>, panel: &str) -> PyResult<PathBuf> {
    panel_path(py, panel)
}

/// `_native.data_dir()`: the installed package's data folder (`pushbench/data/`).
#[pyfunction]
pub(crate) fn data_dir(py: Python<'_>) -> PyResult<PathBuf> {
    package_data(py)
}
