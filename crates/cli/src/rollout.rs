//! `pushbench rollout`: play episodes from a seed (or an explicit initial state) with a list of
//! action ids or a policy, printing every step as one JSON line. It is how a user reproduces a
//! failure, and how another implementation of push-v1 can be checked against this one.
//!
//! On the continuous set `planar-box` the actions are `x,y` pairs separated by `;` (a pair is
//! one action, so the separators cannot be confused with the discrete list's commas), and a
//! step line carries the action given, the action applied (clipped to the box) and whether it
//! was clipped, in place of the discrete id and name.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use gym::{Action, Env, Policy};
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
    /// Actions to play (stops early if the episode ends): comma-separated ids (`3,3,1,0`), or
    /// for `--action-set planar-box` `x,y` pairs separated by `;` (`"1,0;0.25,-1;0,0"`; values
    /// outside [-1, 1] are clipped by the env and reported as `action_clipped`).
    #[arg(long, conflicts_with = "policy")]
    actions: Option<String>,
    /// Policy to play when no --actions are given (on planar-box: random is uniform in the box
    /// from the episode seed; scripted plays planar-9's scripted choices as box points).
    #[arg(long, value_enum, default_value = "scripted")]
    policy: PolicyKind,
    /// Action set: planar-9, planar-5, or the continuous planar-box.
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

/// Parses `--actions` for `actions`: ids for a discrete set, `x,y;x,y;…` for `planar-box`.
/// Errors name the bad id or pair and its position.
fn parse_actions(text: &str, actions: ActionSet) -> Result<Vec<Action>> {
    if !actions.is_continuous() {
        return text
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|s| {
                let id: usize =
                    s.trim().parse().with_context(|| format!("--actions: '{s}' is not an action id"))?;
                actions.get(id).with_context(|| format!("--actions: {id}"))?;
                Ok(Action::Index(id))
            })
            .collect();
    }
    text.split(';')
        .filter(|s| !s.trim().is_empty())
        .enumerate()
        .map(|(k, pair)| {
            let bad = |why: &str| {
                anyhow::anyhow!(
                    "--actions: pair {} '{}' {why} (planar-box actions are x,y pairs separated by ';', e.g. \"1,0;0.25,-1\")",
                    k + 1,
                    pair.trim()
                )
            };
            let values: Vec<&str> = pair.split(',').collect();
            let [x, y] = values[..] else { return Err(bad("is not two numbers x,y")) };
            let num = |v: &str| v.trim().parse::<f32>().map_err(|_| bad(&format!("has '{}', not a number", v.trim())));
            let a = [num(x)?, num(y)?];
            if a.iter().any(|v| !v.is_finite()) {
                return Err(bad("has a value that is not finite"));
            }
            Ok(Action::Vector(a.to_vec()))
        })
        .collect()
}

/// The policy that picks the next action when no `--actions` are given.
fn chooser(kind: PolicyKind, actions: ActionSet) -> Box<dyn Policy> {
    match kind {
        PolicyKind::Scripted => Box::new(ScriptedPolicy::new(actions)),
        PolicyKind::Random => Box::new(RandomPolicy::new(actions)),
    }
}

fn step_json(
    seed: u64,
    cond: &str,
    actions: ActionSet,
    a: &Action,
    s: &gym::Step<StepInfo>,
    env: &PushEnv,
) -> Value {
    let i = &s.info;
    let mut line = json!({
        "seed": seed,
        "condition": cond,
        "step": i.step,
    });
    let fields = line.as_object_mut().expect("a JSON object literal");
    match a {
        Action::Index(id) => {
            fields.insert("action_id".into(), json!(id));
            fields.insert("action_name".into(), json!(actions.get(*id).map(|x| x.name).unwrap_or("?")));
        }
        Action::Vector(given) => {
            fields.insert("action".into(), json!(given));
            fields.insert("action_applied".into(), json!(i.action));
            fields.insert("action_clipped".into(), json!(i.action_clipped));
        }
    }
    let rest = json!({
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
    });
    fields.extend(rest.as_object().expect("a JSON object literal").clone());
    line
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
    let scripted_actions: Option<Vec<Action>> =
        args.actions.as_deref().map(|list| parse_actions(list, actions)).transpose()?;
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
    let mut policy = chooser(args.policy, actions);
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
                    Some(a) => a.clone(),
                    None => break,
                },
                None => policy.act(&o).map_err(|e| anyhow::anyhow!("{}: {e}", policy.name()))?,
            };
            let s = env.step(a.as_ref())?;
            n += 1;
            ret += s.reward;
            collisions += usize::from(s.info.events.collision_onset);
            spikes += usize::from(s.info.events.force_spike_onset);
            if !args.summary {
                writeln!(out, "{}", step_json(seed, &cond.name, actions, &a, &s, &env))?;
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
