//! `pushbench rollout`: play episodes from a seed (or an explicit initial state) with a list of
//! action ids or a policy, printing every step as one JSON line. It is how a user reproduces a
//! failure, and how another implementation of push-v1 can be checked against this one.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use gym::{Env, Policy};
use serde::Deserialize;
use serde_json::{Map, Value, json};
use task::{ActionSet, Condition, PushEnv, RandomPolicy, ScriptedPolicy, Start, StepInfo, obs};

/// Which policy picks the actions when `--actions` is not given.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyKind {
    /// The scripted reference policy.
    Scripted,
    /// Uniform random actions from the episode seed.
    Random,
}

#[derive(Args, Debug)]
pub struct RolloutArgs {
    /// Episode seeds: `7`, `1000..1050` (end exclusive), `1000..=1049`, or `1,5,9`.
    #[arg(long, default_value = "0")]
    seeds: String,
    /// Condition as a TOML file of push-v1's perturbation fields (docs/push-v1.md §Perturbations) (default: nominal).
    #[arg(long)]
    condition: Option<PathBuf>,
    /// Start from this initial state (JSON: {"gripper":[x,y,z],"object_pos":[x,y,z],"object_yaw":r,"goal":[x,y]})
    /// instead of the seed's draw; the seed still seeds observation noise.
    #[arg(long)]
    init: Option<String>,
    /// Comma-separated action ids to play (stops early if the episode ends).
    #[arg(long, conflicts_with = "policy")]
    actions: Option<String>,
    /// Policy to play when no --actions are given.
    #[arg(long, value_enum, default_value = "scripted")]
    policy: PolicyKind,
    /// Action set.
    #[arg(long, default_value = "planar-9")]
    action_set: String,
    /// MJCF scene.
    #[arg(long, default_value = sim::DEFAULT_SCENE)]
    scene: PathBuf,
    /// Print one line per episode and a total instead of one JSON line per step.
    #[arg(long)]
    summary: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InitJson {
    gripper: [f64; 3],
    object_pos: [f64; 3],
    object_yaw: f64,
    goal: [f64; 2],
}

/// Parses `7`, `a..b`, `a..=b` or `a,b,c`.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let text = text.trim();
    let num = |s: &str| {
        s.trim().parse::<u64>().with_context(|| format!("seed '{s}' is not a non-negative integer"))
    };
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..=") {
        (num(a)?..=num(b)?).collect()
    } else if let Some((a, b)) = text.split_once("..") {
        (num(a)?..num(b)?).collect()
    } else {
        text.split(',').map(num).collect::<Result<_>>()?
    };
    if seeds.is_empty() {
        bail!("the seed list '{text}' is empty");
    }
    Ok(seeds)
}

/// Reads a condition from a TOML file, naming the file in every error.
pub fn load_condition(path: &Path) -> Result<Condition> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading condition {}", path.display()))?;
    let cond: Condition =
        toml::from_str(&text).with_context(|| format!("parsing condition {}", path.display()))?;
    cond.validate().with_context(|| format!("in {}", path.display()))?;
    Ok(cond)
}

fn obs_json(o: &[f32]) -> Value {
    let mut m = Map::new();
    for f in obs::OBS_FIELDS {
        let v = obs::values(o, &f);
        m.insert(f.name.into(), if v.len() == 1 { json!(v[0]) } else { json!(v) });
    }
    Value::Object(m)
}

fn step_json(
    seed: u64,
    cond: &str,
    actions: ActionSet,
    a: usize,
    s: &gym::Step<StepInfo>,
    env: &PushEnv,
) -> Value {
    let i = &s.info;
    json!({
        "seed": seed,
        "condition": cond,
        "step": i.step,
        "action_id": a,
        "action_name": actions.get(a).map(|x| x.name).unwrap_or("?"),
        "obs": obs_json(&s.obs),
        "reward": s.reward,
        "terms": i.terms,
        "events": i.events,
        "terminated": s.terminated,
        "truncated": s.truncated,
        "end": i.end.map(|e| e.name()),
        "clipped": i.clipped,
        "peak_table_force": i.peak_table_force,
        "peak_object_force": i.peak_object_force,
        "goal_distance": i.goal_distance,
        "state_hash": format!("{:016x}", env.sim().state_hash()),
    })
}

pub fn run(args: RolloutArgs) -> Result<()> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let actions = ActionSet::from_name(&args.action_set)?;
    let seeds = parse_seeds(&args.seeds).context("--seeds")?;
    let cond = match &args.condition {
        Some(p) => load_condition(p)?,
        None => Condition::nominal(),
    };
    let scripted_actions: Option<Vec<usize>> = match &args.actions {
        Some(list) => Some(
            list.split(',')
                .filter(|s| !s.trim().is_empty())
                .map(|s| {
                    let id: usize =
                        s.trim().parse().with_context(|| format!("--actions: '{s}' is not an action id"))?;
                    actions.get(id).with_context(|| format!("--actions: {id}"))?;
                    Ok(id)
                })
                .collect::<Result<_>>()?,
        ),
        None => None,
    };
    let init: Option<Start> = match &args.init {
        Some(text) => {
            let j: InitJson =
                serde_json::from_str(text).context("--init is not a valid initial-state JSON")?;
            Some(Start {
                gripper: j.gripper,
                object_pos: j.object_pos,
                object_yaw: j.object_yaw,
                goal: j.goal,
            })
        }
        None => None,
    };
    let sim = sim::Sim::load(&args.scene).with_context(|| format!("loading {}", args.scene.display()))?;
    let mut env = PushEnv::with_scene(sim, actions)?;
    let mut policy: Box<dyn Policy> = match args.policy {
        PolicyKind::Scripted => Box::new(ScriptedPolicy::new(actions)),
        PolicyKind::Random => Box::new(RandomPolicy::new(actions)),
    };
    let who = if scripted_actions.is_some() { "actions".to_string() } else { policy.name().to_string() };

    let (mut successes, mut total_steps, mut collisions, mut spikes, mut ret_sum) =
        (0usize, 0usize, 0usize, 0usize, 0.0);
    for &seed in &seeds {
        let first = match &init {
            Some(s) => env.reset_to(s, &cond, seed)?,
            None => env.reset(seed, &cond)?,
        };
        policy.reset(seed);
        if !args.summary {
            let start = init.unwrap_or_else(|| PushEnv::draw_start(seed, &cond));
            writeln!(
                out,
                "{}",
                json!({"seed": seed, "condition": cond.name, "reset": {
                    "gripper": start.gripper, "object_pos": start.object_pos,
                    "object_yaw": start.object_yaw, "goal": start.goal},
                    "obs": obs_json(&first), "state_hash": format!("{:016x}", env.sim().state_hash())})
            )?;
        }
        let mut o = first;
        let (mut ret, mut n, mut end) = (0.0, 0usize, None);
        loop {
            let a = match &scripted_actions {
                Some(list) => match list.get(n) {
                    Some(&a) => a,
                    None => break,
                },
                None => policy.act(&o),
            };
            let s = env.step(a)?;
            n += 1;
            ret += s.reward;
            collisions += usize::from(s.info.events.collision_onset);
            spikes += usize::from(s.info.events.force_spike_onset);
            if !args.summary {
                writeln!(out, "{}", step_json(seed, &cond.name, actions, a, &s, &env))?;
            }
            o = s.obs;
            if let Some(e) = s.info.end {
                end = Some(e);
                break;
            }
        }
        if let (Some(list), Some(e)) = (&scripted_actions, end)
            && n < list.len()
        {
            eprintln!(
                "note: seed {seed}: the episode ended ({}) after {n} of {} actions",
                e.name(),
                list.len()
            );
        }
        successes += usize::from(end == Some(task::EndReason::Success));
        total_steps += n;
        ret_sum += ret;
        if args.summary {
            writeln!(
                out,
                "seed {seed:>6}  {:<11}  {n:>3} actions  return {ret:>7.3}",
                end.map(|e| e.name()).unwrap_or("running")
            )?;
        }
    }
    if args.summary {
        let k = seeds.len() as f64;
        writeln!(
            out,
            "{who} on {} ({}), {} seeds: success {successes}/{} = {:.1}%, {:.1} actions/episode, mean return {:.3}, {:.2} collisions/episode, {:.2} force spikes/episode",
            cond.name,
            actions.name(),
            seeds.len(),
            seeds.len(),
            100.0 * successes as f64 / k,
            total_steps as f64 / k,
            ret_sum / k,
            collisions as f64 / k,
            spikes as f64 / k
        )?;
    }
    out.flush()?;
    Ok(())
}
