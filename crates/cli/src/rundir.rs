//! Run directories: self-describing, written so that a crash never leaves a file that passes
//! for complete. Every file is written to `NAME.tmp` and renamed into place; `status.json`
//! says `running`, `complete` or `interrupted`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Writes `bytes` to `path` atomically (temp file in the same folder, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes).with_context(|| format!("writing {}", tmp.display()))?;
    f.sync_all().with_context(|| format!("syncing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} into place", tmp.display()))?;
    Ok(())
}

/// `sha256:` + hex digest.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    format!("sha256:{}", d.iter().map(|b| format!("{b:02x}")).collect::<String>())
}

/// The git commit of the working tree the binary runs in, `+dirty` if it has changes.
pub fn git_commit() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(c) if !c.is_empty() => {
            let dirty =
                run(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}+dirty") } else { c }
        }
        _ => "unknown".into(),
    }
}

/// The sidecar written next to every checkpoint: what produced it, and its hash.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CheckpointMeta {
    /// Format tag.
    pub format: String,
    /// Task definition version.
    pub spec_version: String,
    /// MuJoCo version.
    pub mujoco_version: String,
    /// Git commit of the code that trained it.
    pub commit: String,
    /// Run seed.
    pub seed: u64,
    /// Environment steps at the checkpoint.
    pub step: u64,
    /// Action set name.
    pub action_set: String,
    /// SHA-256 of the safetensors file.
    pub sha256: String,
    /// The whole agent config, as TOML.
    pub config_toml: String,
}

/// Format tag of [`CheckpointMeta`].
pub const CHECKPOINT_FORMAT: &str = "pushbench-checkpoint-v1";

/// A checkpoint file and its sidecar, loaded and verified.
#[derive(Debug)]
pub struct VerifiedCheckpoint {
    /// The safetensors bytes.
    pub bytes: Vec<u8>,
    /// The sidecar.
    pub meta: CheckpointMeta,
    /// Where it was read from.
    pub path: PathBuf,
}

/// Resolves a checkpoint argument: a `.safetensors` file, or a run directory (its latest
/// checkpoint).
pub fn resolve_checkpoint(arg: &Path) -> Result<PathBuf> {
    if arg.is_dir() {
        let latest = arg.join("checkpoints").join("latest.json");
        let text = std::fs::read_to_string(&latest)
            .with_context(|| format!("{} is a directory without {}", arg.display(), latest.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", latest.display()))?;
        let name = v["file"].as_str().with_context(|| format!("{}: no field `file`", latest.display()))?;
        Ok(arg.join("checkpoints").join(name))
    } else {
        Ok(arg.to_path_buf())
    }
}

/// Reads a checkpoint and its `.json` sidecar and refuses it unless the bytes hash to the
/// sidecar's `sha256` (a truncated or bit-flipped file is never loaded).
pub fn load_checkpoint(arg: &Path) -> Result<VerifiedCheckpoint> {
    let path = resolve_checkpoint(arg)?;
    let bytes = std::fs::read(&path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    let side = path.with_extension("json");
    let text = std::fs::read_to_string(&side)
        .with_context(|| format!("checkpoint {} has no sidecar {}", path.display(), side.display()))?;
    let meta: CheckpointMeta =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", side.display()))?;
    if meta.format != CHECKPOINT_FORMAT {
        bail!("{}: format '{}' is not {CHECKPOINT_FORMAT}", side.display(), meta.format);
    }
    let got = sha256_hex(&bytes);
    if got != meta.sha256 {
        bail!(
            "checkpoint {} is corrupt or truncated: its sha256 is {got}, the sidecar says {} ({} bytes read); refusing to load it",
            path.display(),
            meta.sha256,
            bytes.len()
        );
    }
    Ok(VerifiedCheckpoint { bytes, meta, path })
}

/// The run's lifecycle marker.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Status {
    /// `running`, `complete` or `interrupted`.
    pub state: String,
    /// Environment steps done (train) or episodes done (eval).
    pub progress: u64,
    /// Target of `progress`.
    pub total: u64,
}

/// True when `dir/status.json` says `complete`.
pub fn is_complete(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("status.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Status>(&t).ok())
        .is_some_and(|s| s.state == "complete")
}

/// Parses `argv` (after the subcommand name) into the clap struct `A`, so programmatic callers
/// get exactly the command line's defaults. `argv` is built by the caller and always valid.
pub fn args_from<A: clap::Args + clap::FromArgMatches>(name: &'static str, argv: &[std::ffi::OsString]) -> A {
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    let matches = cmd.try_get_matches_from(argv).unwrap_or_else(|e| panic!("internal {name} arguments: {e}"));
    A::from_arg_matches(&matches).unwrap_or_else(|e| panic!("internal {name} arguments: {e}"))
}

/// Writes `status.json` in `dir`.
pub fn write_status(dir: &Path, state: &str, progress: u64, total: u64) -> Result<()> {
    let s = Status { state: state.into(), progress, total };
    write_atomic(&dir.join("status.json"), serde_json::to_string_pretty(&s)?.as_bytes())
}
