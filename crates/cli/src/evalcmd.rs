//! `pushbench eval`: one greedy pass of a checkpoint — DQN, or the deterministic actor of a
//! DDPG/TD3/SAC one (SAC: its mean action), with its critics' values — or of the scripted /
//! random policy over a panel; writes metrics.json/.md/.csv and the audit log `audit.mcap` (one record per
//! transition, plus the scene channel) from the same pass, and prints the table. The driver is
//! `runs::evaluate`; this module is its command line and films the videos (the renderer is
//! linked here only).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::Args;

use crate::rollout::PolicyKind;

#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// Checkpoint to evaluate: a .safetensors file (with its .json sidecar) or a run directory
    /// (its latest checkpoint).
    #[arg(long, conflicts_with = "policy", required_unless_present = "policy")]
    pub checkpoint: Option<PathBuf>,
    /// Evaluate a built-in policy instead of a checkpoint.
    #[arg(long, value_enum)]
    pub policy: Option<PolicyKind>,
    /// Evaluation panel.
    #[arg(long, default_value = "panels/default.toml")]
    pub panel: PathBuf,
    /// Output directory (metrics.json, metrics.md, metrics.csv).
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (results do not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// MJCF scene.
    #[arg(long, default_value = sim::DEFAULT_SCENE)]
    pub scene: PathBuf,
    /// Skip the audit log (audit.mcap); the metrics are the same.
    #[arg(long)]
    pub no_audit: bool,
    /// Render an MP4 of the first K seeds of each video condition into OUT/videos/ (headless,
    /// 640×480 from the overhead camera, replayed from the audit log with the decision overlay
    /// and the perceived-pose ghost; needs ffmpeg and the audit log, skipped with a note
    /// without a GL context). Any other logged episode: `pushbench video`.
    #[arg(long, default_value_t = 0)]
    pub videos: usize,
    /// Conditions to film (comma-separated names; default: all).
    #[arg(long, value_delimiter = ',')]
    pub video_conditions: Vec<String>,
    /// Action set (default: the checkpoint's own, planar-9 for a built-in policy). A checkpoint
    /// is evaluated only in the set it was trained in: a DQN one on planar-box or a TD3 one on
    /// planar-9 is refused, naming both.
    #[arg(long)]
    pub action_set: Option<String>,
    /// Replace a complete evaluation of something else in OUT. Without it, an OUT holding a
    /// complete evaluation of another policy, checkpoint (sha256), panel (hash), scene or action
    /// set is refused, naming what differs. Re-evaluating the same one needs no flag: the new
    /// pass is written to OUT/.next/ and replaces the old files (kept in OUT/previous/) only
    /// once complete, so an interruption leaves the previous result whole.
    #[arg(long)]
    pub force: bool,
}

impl EvalArgs {
    /// The policy these arguments name.
    pub fn policy_spec(&self) -> runs::PolicySpec {
        match (&self.checkpoint, self.policy) {
            (Some(path), _) => runs::PolicySpec::Checkpoint(path.clone()),
            (None, Some(PolicyKind::Random)) => runs::PolicySpec::Random,
            (None, _) => runs::PolicySpec::Scripted,
        }
    }

    /// The library's evaluation options.
    pub fn options(&self) -> runs::EvalOptions {
        runs::EvalOptions {
            panel: self.panel.clone(),
            out: self.out.clone(),
            threads: self.threads,
            scene: self.scene.clone(),
            audit: !self.no_audit,
            videos: self.videos,
            video_conditions: self.video_conditions.clone(),
            action_set: self.action_set.clone(),
            force: self.force,
        }
    }
}

/// Films evaluation videos with the renderer (`video.rs`): replays of the audit log just written.
#[derive(Debug)]
pub struct Videos;

impl runs::VideoRecorder for Videos {
    fn record(&self, job: &runs::VideoJob<'_>) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        let files = crate::video::record_panel(job)?;
        if !files.is_empty() {
            eprintln!("videos: {} files in {}", files.len(), job.dir.display());
        }
        Ok(())
    }
}

/// Evaluates `policy` per `opts`, with bars and videos; its figures also go to
/// `OUT/tensorboard/` (`runs::tensorboard::write_eval`).
pub fn evaluate(
    policy: &runs::PolicySpec,
    opts: &runs::EvalOptions,
    cancel: &AtomicBool,
) -> Result<eval::EvalReport> {
    let report = runs::evaluate(policy, opts, Some(&Videos), &mut crate::progress::Bars::default(), cancel)?;
    // The panel's figures as TensorBoard scalars at the checkpoint's step.
    runs::tensorboard::write_eval(&report, &opts.out)?;
    Ok(report)
}

/// Runs the evaluation; returns the report (also written to `args.out`).
pub fn run(args: &EvalArgs, cancel: &AtomicBool) -> Result<eval::EvalReport> {
    evaluate(&args.policy_spec(), &args.options(), cancel)
}

/// Prints a report's table.
pub fn print(report: &eval::EvalReport, out: &Path) {
    println!("{}", eval::output::markdown(report));
    println!("written: {}/metrics.{{json,md,csv}}", out.display());
}
