//! `pushbench eval`: one greedy pass of a checkpoint (or the scripted / random policy) over a
//! panel; writes metrics.json/.md/.csv and the audit log `audit.mcap` (one record per
//! transition, plus the scene channel) from the same pass, and prints the table.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use agent::{Dqn, MlpQNetwork, QNetwork};
use anyhow::{Context, Result};
use clap::Args;
use eval::{EvalOptions, Panel, ValueModel};
use gym::Policy;
use indicatif::{ProgressBar, ProgressStyle};
use task::{ActionSet, RandomPolicy, ScriptedPolicy};

use crate::rollout::PolicyKind;
use crate::rundir;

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
    /// 320×240 from the overhead camera; needs ffmpeg, skipped with a note without a GL context).
    #[arg(long, default_value_t = 0)]
    pub videos: usize,
    /// Conditions to film (comma-separated names; default: all).
    #[arg(long, value_delimiter = ',')]
    pub video_conditions: Vec<String>,
}

impl EvalArgs {
    /// An evaluation on `panel` into `out` with every other flag at its command-line default
    /// (the caller sets `checkpoint` or `policy`; scripted until then).
    pub fn defaults(panel: &Path, out: &Path) -> Self {
        rundir::args_from(
            "eval",
            &[
                "--policy".into(),
                "scripted".into(),
                "--panel".into(),
                panel.into(),
                "--out".into(),
                out.into(),
            ],
        )
    }
}

/// A DQN checkpoint's values, per the spec: Q from the online net, B from the target net
/// (double-Q: the target's value at the online argmax; plain: the target's max).
pub struct DqnValues {
    dqn: Dqn<MlpQNetwork>,
    buf: Vec<f32>,
    buf2: Vec<f32>,
}

impl DqnValues {
    /// From checkpoint bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let info = agent::checkpoint::checkpoint_info(bytes)?;
        let config = info.config()?;
        let dqn = agent::checkpoint::load_checkpoint(bytes, &config, info.obs_dim, info.n_actions)?;
        Ok(Self { dqn, buf: Vec::new(), buf2: Vec::new() })
    }
}

fn argmax(row: &[f32]) -> usize {
    (0..row.len()).fold(0, |b, i| if row[i] > row[b] { i } else { b })
}

impl ValueModel for DqnValues {
    fn gamma(&self) -> f64 {
        self.dqn.config().gamma
    }

    fn q_values(&mut self, obs: &[f32], n: usize) -> Vec<f64> {
        let a = self.dqn.online().n_actions();
        self.buf.resize(n * a, 0.0);
        self.dqn.online_mut().forward(obs, n, &mut self.buf);
        self.buf.iter().map(|&v| f64::from(v)).collect()
    }

    fn bootstrap(&mut self, next_obs: &[f32], n: usize) -> Vec<(f64, usize)> {
        let a = self.dqn.online().n_actions();
        let double = self.dqn.config().double_q;
        self.buf.resize(n * a, 0.0);
        self.buf2.resize(n * a, 0.0);
        self.dqn.online_mut().forward(next_obs, n, &mut self.buf);
        let online = &self.buf;
        let target = match self.dqn.target_mut() {
            Some(t) => {
                t.forward(next_obs, n, &mut self.buf2);
                &self.buf2
            }
            None => online,
        };
        (0..n)
            .map(|i| {
                let (o, t) = (&online[i * a..(i + 1) * a], &target[i * a..(i + 1) * a]);
                let pick = if double { argmax(o) } else { argmax(t) };
                (f64::from(t[pick]), pick)
            })
            .collect()
    }

    fn bootstrap_source(&self) -> &'static str {
        if self.dqn.target().is_some() { "target" } else { "online" }
    }
}

/// The audit record of one evaluation transition.
fn record(
    run: &str,
    ep: &eval::Episode,
    cond: &task::Condition,
    t: &eval::EvalTransition,
    actions: ActionSet,
    gamma: Option<f64>,
    source: Option<&str>,
) -> audit::TransitionRecord {
    let v = t.values.as_ref();
    audit::TransitionRecord {
        run: run.to_string(),
        episode: ep.id,
        step: t.step as u32,
        seed: ep.seed,
        condition: cond.name.clone(),
        source: format!("rollout: {}", cond.name),
        // The same hash audit::obs_hash gives for the observation itself.
        obs_hash: format!("{:016x}", t.obs_hash),
        next_obs_hash: format!("{:016x}", t.next_obs_hash),
        action_id: t.action as u32,
        action_name: actions.get(t.action).map(|a| a.name).unwrap_or("?").to_string(),
        reward: t.reward,
        terms: Some(audit::RewardTermsRecord {
            progress: t.terms.progress,
            reach: t.terms.reach,
            success: t.terms.success,
            collision: t.terms.collision,
            force_spike: t.terms.force_spike,
        }),
        terminated: t.terminated,
        truncated: t.truncated,
        gamma: v.and(gamma),
        online_q: v.map(|v| v.online_q),
        q_all: v.map(|v| v.q_all.clone()),
        next_value: v.map(|v| v.next_value),
        bootstrap_action: v.map(|v| v.bootstrap_action as u32),
        bootstrap_source: v.and(source).map(String::from),
        bootstrap: v.map(|v| v.bootstrap),
        target_y: v.map(|v| v.target_y),
        td_error: v.map(|v| v.td_error),
        epsilon: 0.0,
        greedy_action: v.map(|v| v.greedy_action as u32),
    }
}

fn scene(ep: &eval::Episode, step: u32, p: &eval::Poses) -> audit::ScenePoses {
    audit::ScenePoses {
        episode: ep.id,
        step,
        gripper: p.gripper,
        object_pos: p.object_pos,
        object_quat_wxyz: p.object_quat,
        goal: p.goal,
    }
}

/// Runs the evaluation; returns the report (also written to `args.out`).
pub fn run(args: &EvalArgs, cancel: &AtomicBool) -> Result<eval::EvalReport> {
    let panel = Panel::load(&args.panel)?;
    if let Some(bad) = args.video_conditions.iter().find(|n| !panel.conditions.iter().any(|c| &c.name == *n))
    {
        anyhow::bail!("--video-conditions: panel {} has no condition '{bad}'", panel.name);
    }
    let mut provenance = BTreeMap::new();
    provenance.insert("commit".to_string(), rundir::git_commit());
    provenance.insert("panel_path".to_string(), args.panel.display().to_string());
    let (actions, checkpoint) = match &args.checkpoint {
        Some(path) => {
            let ck = rundir::load_checkpoint(path)?;
            provenance.insert("checkpoint".into(), ck.path.display().to_string());
            provenance.insert("checkpoint_sha256".into(), ck.meta.sha256.clone());
            provenance.insert("checkpoint_step".into(), ck.meta.step.to_string());
            provenance.insert("checkpoint_commit".into(), ck.meta.commit.clone());
            provenance.insert("train_seed".into(), ck.meta.seed.to_string());
            (ActionSet::from_name(&ck.meta.action_set)?, Some(ck.bytes))
        }
        None => (ActionSet::Planar9, None),
    };
    if let Some(bytes) = &checkpoint {
        // Fail here, once, with context, rather than in every worker.
        DqnValues::from_bytes(bytes).context("loading the checkpoint's networks")?;
    }
    let kind = args.policy;
    let bytes = checkpoint.clone();
    let policy_factory = move || -> Box<dyn Policy + Send> {
        match (&bytes, kind) {
            (Some(b), _) => Box::new(agent::checkpoint::load_greedy_policy(b).expect("verified above")),
            (None, Some(PolicyKind::Random)) => Box::new(RandomPolicy::new(actions)),
            (None, _) => Box::new(ScriptedPolicy::new(actions)),
        }
    };
    let value_bytes = checkpoint.clone();
    let value_factory = move || -> Box<dyn ValueModel + Send> {
        Box::new(
            DqnValues::from_bytes(value_bytes.as_ref().expect("only with a checkpoint"))
                .expect("verified above"),
        )
    };
    let values: Option<eval::ValueFactory<'_>> =
        if checkpoint.is_some() { Some(&value_factory) } else { None };

    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    // Results of an earlier pass are kept, but moved aside: a metrics file in `out` is always
    // from the pass its status.json describes.
    let previous = args.out.join("previous");
    for name in ["metrics.json", "metrics.md", "metrics.csv", "audit.mcap"] {
        let f = args.out.join(name);
        if f.is_file() && !f.is_symlink() {
            std::fs::create_dir_all(&previous)?;
            std::fs::rename(&f, previous.join(name))
                .with_context(|| format!("moving {} aside", f.display()))?;
        }
    }
    rundir::write_status(&args.out, "running", 0, panel.episodes() as u64)?;
    let bar = ProgressBar::new(panel.episodes() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {elapsed}").expect("static template"),
    );
    let opts = EvalOptions { threads: args.threads, scene: &args.scene, actions, cancel };
    let run_name = match &args.checkpoint {
        Some(p) => p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        None => policy_factory().name().to_string(),
    };
    let mut meta = provenance.clone();
    meta.insert("spec_version".into(), task::SPEC_VERSION.into());
    meta.insert("mujoco_version".into(), sim::MUJOCO_VERSION.into());
    meta.insert("panel".into(), panel.name.clone());
    meta.insert("panel_hash".into(), panel.hash.clone());
    meta.insert("policy".into(), policy_factory().name().to_string());
    let audit_path = args.out.join("audit.mcap");
    let mut writer = if args.no_audit { None } else { Some(audit::AuditWriter::create(&audit_path, &meta)?) };
    let (gamma, source) = match values {
        Some(f) => {
            let v = f();
            (Some(v.gamma()), Some(v.bootstrap_source()))
        }
        None => (None, None),
    };
    let result = eval::evaluate(
        &panel,
        &policy_factory,
        values,
        &opts,
        &mut |ep, cond| {
            let write = |w: &mut audit::AuditWriter| -> Result<(), audit::AuditError> {
                w.write_scene(&scene(ep, 0, &ep.start), audit::episode_log_time(ep.id, 0))?;
                for t in &ep.transitions {
                    let time = audit::episode_log_time(ep.id, t.step as u32 + 1);
                    w.write_transition(&record(&run_name, ep, cond, t, actions, gamma, source), time)?;
                    w.write_scene(&scene(ep, t.step as u32 + 1, &t.poses), time)?;
                }
                Ok(())
            };
            match writer.as_mut() {
                Some(w) => write(w).map_err(|e| e.to_string()),
                None => Ok(()),
            }
        },
        &mut |done, _| bar.set_position(done as u64),
    );
    bar.finish_and_clear();
    // Finished on success, failure or Ctrl-C alike: the log holds every episode that ran.
    if let Some(w) = writer {
        w.finish().with_context(|| format!("finishing {}", audit_path.display()))?;
    }
    let mut report = match result {
        Ok(r) => r,
        Err(e) => {
            let _ = rundir::write_status(&args.out, "interrupted", 0, panel.episodes() as u64);
            return Err(e).context(format!("evaluation into {} is incomplete", args.out.display()));
        }
    };
    report.provenance = provenance;
    eval::output::write_report(&args.out, &report)?;
    if args.videos > 0 {
        let files = crate::video::record_panel(
            &panel,
            &args.scene,
            actions,
            args.videos,
            &args.video_conditions,
            &policy_factory,
            &args.out.join("videos"),
        )?;
        if !files.is_empty() {
            eprintln!("videos: {} files in {}", files.len(), args.out.join("videos").display());
        }
    }
    rundir::write_status(&args.out, "complete", panel.episodes() as u64, panel.episodes() as u64)?;
    Ok(report)
}

/// Prints a report's table.
pub fn print(report: &eval::EvalReport, out: &Path) {
    println!("{}", eval::output::markdown(report));
    println!("written: {}/metrics.{{json,md,csv}}", out.display());
}
