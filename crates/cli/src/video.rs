//! Evaluation videos: the first K seeds of chosen conditions, replayed (episodes are
//! deterministic, so the replay is the evaluated episode) and rendered headless from the
//! `overhead` camera, one frame per action (the 25 Hz control rate, so the video plays in real
//! time), streamed as raw RGB to `ffmpeg` (libx264, yuv420p).
//!
//! Where no GL context can be made or `ffmpeg` is missing, it says so once and the evaluation
//! goes on without videos.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use gym::{Env, Policy};
use task::{ActionSet, Condition, PushEnv};

/// Frame size of evaluation videos.
pub const WIDTH: usize = 320;
/// Frame size of evaluation videos.
pub const HEIGHT: usize = 240;

/// Records one episode (seed under condition, played by `policy`) into `path` (MP4); returns
/// the number of frames written.
pub fn record(
    scene: &Path,
    actions: ActionSet,
    cond: &Condition,
    seed: u64,
    policy: &mut dyn Policy,
    path: &Path,
) -> Result<usize> {
    let sim = sim::Sim::load(scene)?;
    let mut env = PushEnv::with_scene(sim, actions)?;
    let mut obs = env.reset(seed, cond)?;
    policy.reset(seed);
    let mut renderer =
        sim::FrameRenderer::new(env.sim(), WIDTH, HEIGHT).context("no offscreen GL context")?;
    let mut ffmpeg = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
        .arg(format!("{WIDTH}x{HEIGHT}"))
        .args([
            "-r",
            "25",
            "-i",
            "-",
            "-vf",
            "vflip",
            "-c:v",
            "libx264",
            "-preset",
            "veryfast",
            "-pix_fmt",
            "yuv420p",
            "-movflags",
            "+faststart",
        ])
        .arg(path)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting ffmpeg (apt-get install ffmpeg)")?;
    let mut stdin = ffmpeg.stdin.take().expect("piped");
    let mut frames = 0;
    let result = (|| -> Result<()> {
        loop {
            stdin.write_all(renderer.render(env.sim_mut())?)?;
            frames += 1;
            let s = env.step(policy.act(&obs))?;
            if s.done() {
                stdin.write_all(renderer.render(env.sim_mut())?)?;
                frames += 1;
                return Ok(());
            }
            obs = s.obs;
        }
    })();
    drop(stdin);
    let out = ffmpeg.wait_with_output()?;
    result?;
    if !out.status.success() {
        bail!("ffmpeg failed on {}: {}", path.display(), String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(frames)
}

/// Records the first `k` seeds of each condition named in `conditions` (all when empty) into
/// `dir`; returns the files written. Says once and returns nothing if rendering is unavailable.
pub fn record_panel(
    panel: &eval::Panel,
    scene: &Path,
    actions: ActionSet,
    k: usize,
    conditions: &[String],
    policy_factory: &dyn Fn() -> Box<dyn Policy + Send>,
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    for name in conditions {
        if !panel.conditions.iter().any(|c| &c.name == name) {
            bail!("--video-conditions: panel {} has no condition '{name}'", panel.name);
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    for cond in panel.conditions.iter().filter(|c| conditions.is_empty() || conditions.contains(&c.name)) {
        for &seed in panel.seeds.iter().take(k) {
            let path = dir.join(format!("{}-seed{seed}.mp4", cond.name));
            let mut policy = policy_factory();
            match record(scene, actions, cond, seed, policy.as_mut(), &path) {
                Ok(_) => written.push(path),
                Err(e) => {
                    let _ = std::fs::remove_file(&path);
                    eprintln!("note: no evaluation videos: {e:#}");
                    return Ok(written);
                }
            }
        }
    }
    Ok(written)
}
