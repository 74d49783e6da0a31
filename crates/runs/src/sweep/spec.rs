//! The grid a sweep file describes: its variants (base config, patches, action set), seeds,
//! exclusions, and the merging of variants that would train the same weights.
//!
//! Learners: a variant is any learner [`AgentConfig`] parses — DQN, or DDPG/TD3/SAC — on its own
//! action set, so one grid can compare learners (sweeps/learners.toml) as well as ablate one
//! (sweeps/stabilizers.toml, sweeps/continuous.toml). An axis value may name its own
//! `base_config` (replacing the sweep's for that variant, before any patch) and `action_set`; a
//! variant acts in its axis value's set, else the sweep's `action_set`, else its config's
//! natural set, and a learner on a set of the other kind is refused when the sweep loads.
//!
//! Patches: a variant's config is its base config, then the sweep's `patch`, then each axis
//! value's `patch` in axis order. A patch key replaces the base's value, except that a table
//! merges into the base's table of that name key by key (recursively), so
//! `{ td3 = { twin_critics = false } }` keeps the base's other `[td3]` keys. A patch table with
//! a `kind` key is a tagged choice (the DQN's `target = { kind = "hard", period = 1000 }`) and
//! replaces the base's table whole: the keys of one kind mean nothing to another. Arrays
//! (`training_conditions`, `hidden`) replace whole.

use crate::AgentConfigExt;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use task::ActionSet;

use crate::error::io;
use crate::{AgentConfig, RunsError};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    base_config: PathBuf,
    panel: PathBuf,
    seeds: Vec<u64>,
    total_timesteps: Option<u64>,
    eval_every: Option<u64>,
    eval_seeds: Option<u64>,
    checkpoint_every: Option<u64>,
    /// Action set of every variant whose axis values name none (default: each config's natural
    /// set, `AgentConfig::natural_action_set`).
    action_set: Option<String>,
    /// A patch every variant gets, applied to the base config before the axes' patches (a
    /// published sweep pins settings whose default moved, e.g. `{ collector = "sequential" }`).
    #[serde(default)]
    patch: toml::Table,
    #[serde(default)]
    axis: Vec<Axis>,
    /// Combinations left out of the product: a variant is dropped when it matches every
    /// `axis = "label"` pair of one entry (a fractional design, e.g. one replay-off variant).
    #[serde(default)]
    exclude: Vec<BTreeMap<String, String>>,
    /// Variant the table's probability of improvement compares against (default: the first).
    baseline: Option<String>,
    /// Readable names of variants for tables and plots (`"replay-on_target-hard_double-off" =
    /// "DQN"`); every key must be a variant of the grid.
    #[serde(default)]
    labels: BTreeMap<String, String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Axis {
    name: String,
    value: Vec<AxisValue>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisValue {
    label: String,
    /// This variant's base config instead of the sweep's (another learner), before the patches.
    base_config: Option<PathBuf>,
    /// This variant's action set instead of the sweep's.
    action_set: Option<String>,
    #[serde(default)]
    patch: toml::Table,
}

/// One variant of a grid: its whole config and the action set its runs act in.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// Variant name (`AXIS-LABEL_AXIS-LABEL…`, or `base` without axes).
    pub name: String,
    /// The learner's whole config (base config + patches + the sweep's step count).
    pub config: AgentConfig,
    /// The action set its cells train and are evaluated in (checked against the learner).
    pub action_set: ActionSet,
}

/// Writes `patch` into `base`: see the module docs (tables merge key by key, a table with a
/// `kind` key or any other value replaces).
fn apply_patch(base: &mut toml::Table, patch: &toml::Table) {
    for (key, value) in patch {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(into)), toml::Value::Table(from)) if !from.contains_key("kind") => {
                apply_patch(into, from)
            }
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// A loaded, validated sweep: every cell's config has been built and checked.
#[derive(Debug)]
pub struct Sweep {
    /// Sweep name.
    pub name: String,
    /// Panel to evaluate every cell on.
    pub panel: PathBuf,
    /// The variants in grid order.
    pub variants: Vec<Variant>,
    /// Seeds, each run for every variant.
    pub seeds: Vec<u64>,
    /// The sweep file's baseline variant, if it names one.
    pub baseline: Option<String>,
    /// Readable names, by variant.
    pub labels: BTreeMap<String, String>,
    /// Variants of the grid left out because their effective config
    /// ([`AgentConfig::effective`]) and action set equal an earlier variant's: kept variant → the
    /// ones it stands for. They would train the same weights; the grid runs them once and says so.
    pub same_as: BTreeMap<String, Vec<String>>,
    pub(super) eval_every: u64,
    pub(super) eval_seeds: u64,
    pub(super) checkpoint_every: u64,
}

/// One cell of the grid.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Index in grid order (the Slurm array index).
    pub index: usize,
    /// Variant name.
    pub variant: String,
    /// Run seed.
    pub seed: u64,
}

impl Sweep {
    /// Reads and validates a sweep file (every cell config is built and validated here).
    pub fn load(path: &Path) -> Result<Self, RunsError> {
        let text = std::fs::read_to_string(path).map_err(io("reading sweep", path))?;
        let file: SweepFile = toml::from_str(&text)
            .map_err(|source| RunsError::SweepParse { path: path.to_path_buf(), source })?;
        let ctx = |what: String| RunsError::Sweep { path: path.to_path_buf(), what, source: None };
        let ctx_by = |what: String, source: Box<dyn std::error::Error + Send + Sync>| RunsError::Sweep {
            path: path.to_path_buf(),
            what,
            source: Some(source),
        };
        if file.seeds.is_empty() {
            return Err(ctx("field `seeds` is empty".into()));
        }
        // Base configs by path: the sweep's, and each axis value's own.
        let mut bases: BTreeMap<&Path, toml::Table> = BTreeMap::new();
        let axis_bases = file.axis.iter().flat_map(|a| &a.value).filter_map(|v| v.base_config.as_deref());
        for path in std::iter::once(file.base_config.as_path()).chain(axis_bases) {
            if bases.contains_key(path) {
                continue;
            }
            let text = std::fs::read_to_string(path)
                .map_err(|e| ctx_by(format!("reading base_config {}", path.display()), e.into()))?;
            let table: toml::Table =
                toml::from_str(&text).map_err(|e| ctx_by(format!("parsing {}", path.display()), e.into()))?;
            bases.insert(path, table);
        }
        if !file.panel.is_file() {
            return Err(ctx(format!("panel {} does not exist", file.panel.display())));
        }
        eval::Panel::load(&file.panel).map_err(|e| ctx_by("loading its panel".into(), e.into()))?;
        // Cartesian product of axis values, first axis slowest.
        let mut combos: Vec<Vec<&AxisValue>> = vec![vec![]];
        for axis in &file.axis {
            if axis.value.is_empty() {
                return Err(ctx(format!("axis '{}' has no values", axis.name)));
            }
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    axis.value.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push(v);
                        c
                    })
                })
                .collect();
        }
        for (i, rule) in file.exclude.iter().enumerate() {
            if rule.is_empty() {
                return Err(ctx(format!("exclude[{i}] is empty (it would drop every variant)")));
            }
            for (axis_name, label) in rule {
                let Some(axis) = file.axis.iter().find(|a| &a.name == axis_name) else {
                    return Err(ctx(format!(
                        "exclude[{i}] names axis '{axis_name}', which the sweep does not have"
                    )));
                };
                if !axis.value.iter().any(|v| &v.label == label) {
                    return Err(ctx(format!(
                        "exclude[{i}]: axis '{axis_name}' has no value labelled '{label}'"
                    )));
                }
            }
        }
        let excluded = |combo: &[&AxisValue]| {
            file.exclude.iter().any(|rule| {
                rule.iter().all(|(axis_name, label)| {
                    file.axis.iter().zip(combo).any(|(a, v)| &a.name == axis_name && &v.label == label)
                })
            })
        };
        combos.retain(|c| !excluded(c));
        if combos.is_empty() {
            return Err(ctx("`exclude` drops every variant".into()));
        }
        let mut variants: Vec<Variant> = Vec::new();
        for combo in combos {
            let name_parts: Vec<String> = file
                .axis
                .iter()
                .zip(&combo)
                .map(|(axis, value)| format!("{}-{}", axis.name, value.label))
                .collect();
            let name = if name_parts.is_empty() { "base".to_string() } else { name_parts.join("_") };
            // An axis value's base config or action set applies to its variant; two axes naming
            // one for the same variant would make the grid's meaning depend on axis order.
            let only_one = |what: &str, picked: Vec<(&str, &str)>| match picked.as_slice() {
                [] => Ok(None),
                [(_, v)] => Ok(Some(v.to_string())),
                [(a, _), (b, _), ..] => {
                    Err(ctx(format!("variant {name}: axes '{a}' and '{b}' both set {what}")))
                }
            };
            let pick = |get: fn(&AxisValue) -> Option<&str>| -> Vec<(&str, &str)> {
                file.axis.iter().zip(&combo).filter_map(|(a, v)| Some((a.name.as_str(), get(v)?))).collect()
            };
            let base_path = only_one("base_config", pick(|v| v.base_config.as_deref()?.to_str()))?
                .map_or_else(|| file.base_config.clone(), PathBuf::from);
            let set_name =
                only_one("action_set", pick(|v| v.action_set.as_deref()))?.or(file.action_set.clone());
            let mut table = bases[base_path.as_path()].clone();
            apply_patch(&mut table, &file.patch);
            for value in &combo {
                apply_patch(&mut table, &value.patch);
            }
            if let Some(t) = file.total_timesteps {
                table.insert("total_timesteps".into(), toml::Value::Integer(t as i64));
            }
            let at = format!("variant {name} (base config {})", base_path.display());
            let text = toml::to_string(&table).map_err(|e| ctx_by(at.clone(), e.into()))?;
            let config = AgentConfig::from_toml_str(&text).map_err(|e| ctx_by(at.clone(), e.into()))?;
            let conditions = config.training_conditions();
            crate::conditions::check_list(conditions).map_err(|e| ctx_by(at.clone(), e.into()))?;
            let action_set =
                config.action_set(set_name.as_deref(), "sweep").map_err(|e| ctx_by(at.clone(), e.into()))?;
            variants.push(Variant { name, config, action_set });
        }
        if let Some(bad) = file.labels.keys().find(|k| !variants.iter().any(|v| &v.name == *k)) {
            let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
            return Err(ctx(format!("labels: `{bad}` is not a variant (variants: {})", names.join(", "))));
        }
        // Variants that would train the same weights run once: the first in grid order stays.
        let mut kept: Vec<Variant> = Vec::new();
        let mut same_as: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for variant in variants {
            let effective = variant.config.effective();
            match kept
                .iter()
                .find(|k| k.action_set == variant.action_set && k.config.effective() == effective)
            {
                Some(first) => same_as.entry(first.name.clone()).or_default().push(variant.name),
                None => kept.push(variant),
            }
        }
        let variants = kept;
        if let Some(b) = &file.baseline
            && !variants.iter().any(|v| &v.name == b)
        {
            let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
            let merged = same_as.iter().find(|(_, v)| v.contains(b)).map(|(k, _)| k.as_str());
            return Err(ctx(match merged {
                Some(k) => {
                    format!("baseline `{b}` trains the same weights as `{k}` and is run as `{k}`: name `{k}`")
                }
                None => format!("baseline `{b}` is not a variant (variants: {})", names.join(", ")),
            }));
        }
        Ok(Self {
            name: file.name,
            panel: file.panel,
            variants,
            seeds: file.seeds,
            baseline: file.baseline,
            labels: file.labels,
            same_as,
            eval_every: file.eval_every.unwrap_or(25_000),
            eval_seeds: file.eval_seeds.unwrap_or(50),
            checkpoint_every: file.checkpoint_every.unwrap_or(25_000),
        })
    }

    /// Every cell, variant-major.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for variant in &self.variants {
            for &seed in &self.seeds {
                out.push(Cell { index: out.len(), variant: variant.name.clone(), seed });
            }
        }
        out
    }

    /// The run directory of cell `c` under the sweep output `out`.
    pub fn cell_dir(out: &Path, c: &Cell) -> PathBuf {
        out.join("cells").join(&c.variant).join(format!("seed-{}", c.seed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
    }

    /// Writes a sweep with replay × double axes (base config and panel from the repo) and `extra`.
    fn load_with(name: &str, extra: &str) -> Result<Sweep, RunsError> {
        let r = root();
        let dir = std::env::temp_dir().join(format!("pushbench-sweep-unit-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = format!(
            "name = \"t\"\nbase_config = \"{}\"\npanel = \"{}\"\nseeds = [0]\n{extra}\n\
             [[axis]]\nname = \"replay\"\nvalue = [{{ label = \"on\" }}, \
             {{ label = \"off\", patch = {{ replay = {{ enabled = false, capacity = 10 }} }} }}]\n\
             [[axis]]\nname = \"double\"\nvalue = [{{ label = \"off\" }}, \
             {{ label = \"on\", patch = {{ double_q = true }} }}]\n",
            r.join("configs/dqn.toml").display(),
            r.join("panels/smoke.toml").display(),
        );
        let f = dir.join("sweep.toml");
        std::fs::write(&f, text).unwrap();
        Sweep::load(&f)
    }

    fn names(s: &Sweep) -> Vec<&str> {
        s.variants.iter().map(|v| v.name.as_str()).collect()
    }

    #[test]
    fn exclude_drops_exactly_the_matching_combinations() {
        let full = load_with("full", "").unwrap();
        assert_eq!(
            names(&full),
            ["replay-on_double-off", "replay-on_double-on", "replay-off_double-off", "replay-off_double-on"]
        );
        let pruned = load_with("pruned", "exclude = [{ replay = \"off\", double = \"on\" }]").unwrap();
        assert_eq!(names(&pruned), ["replay-on_double-off", "replay-on_double-on", "replay-off_double-off"]);
        let AgentConfig::Dqn(off) = &pruned.variants[2].config else { panic!("a DQN variant") };
        assert!(!off.replay.enabled && !off.double_q, "the kept variant keeps its patch");
        let one_axis = load_with("one-axis", "exclude = [{ replay = \"off\" }]").unwrap();
        assert_eq!(names(&one_axis), ["replay-on_double-off", "replay-on_double-on"]);
    }

    /// Every shipped sweep loads; the published one is the 6-variant target × double factorial
    /// with replay plus the one replay-off variant, 5 seeds each.
    #[test]
    fn shipped_sweeps_load() {
        let r = root();
        let tmp = std::env::temp_dir().join(format!("pushbench-sweep-unit-{}-shipped", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        // Sweep files name their config and panel repo-relative; resolve them against the repo.
        let repo = format!("\"{}/", r.display());
        let loaded: Vec<(String, Result<Sweep, RunsError>)> = std::fs::read_dir(r.join("sweeps"))
            .unwrap()
            .filter_map(|e| {
                let p = e.unwrap().path();
                (p.extension()? == "toml").then_some(p)
            })
            .map(|p| {
                let text = std::fs::read_to_string(&p).unwrap();
                let text = text
                    .replace("\"configs/", &format!("{repo}configs/"))
                    .replace("\"panels/", &format!("{repo}panels/"))
                    .replace("\"tests/", &format!("{repo}tests/"));
                let copy = tmp.join(p.file_name().unwrap());
                std::fs::write(&copy, text).unwrap();
                (p.display().to_string(), Sweep::load(&copy))
            })
            .collect();
        assert!(loaded.len() >= 3);
        for (path, sweep) in &loaded {
            let sweep = sweep.as_ref().unwrap_or_else(|e| panic!("{path}: {}", crate::error_chain(e)));
            if path.ends_with("stabilizers.toml") {
                assert_eq!(sweep.seeds, [0, 1, 2, 3, 4]);
                let names = names(sweep);
                // 7 combinations; double-Q without a target is plain DQN, so 6 distinct runs.
                assert_eq!(names.len(), 6, "{names:?}");
                assert_eq!(names.iter().filter(|n| n.starts_with("replay-on")).count(), 5);
                assert!(names.contains(&"replay-off_target-hard_double-off"));
                assert_eq!(
                    sweep.same_as.get("replay-on_target-none_double-off"),
                    Some(&vec!["replay-on_target-none_double-on".to_string()])
                );
                assert_eq!(sweep.baseline.as_deref(), Some("replay-on_target-hard_double-off"));
                for n in &names {
                    assert!(sweep.labels.contains_key(*n), "{n} has no readable label");
                }
            }
            // The published sweeps ran the sequential loop; their sweep-wide patch keeps them
            // reproducible now that configs/dqn.toml pipelines.
            if path.ends_with("stabilizers.toml") || path.ends_with("training-conditions.toml") {
                for v in &sweep.variants {
                    assert_eq!(dqn(v).collector, agent::Collector::Sequential, "{path}: {}", v.name);
                }
            }
            if path.ends_with("rainbow.toml") {
                // 17 distinct variants × 5 seeds; the `rainbow` cell is configs/rainbow.toml
                // exactly, and each leave-one-out differs from it in its one part.
                assert_eq!(sweep.seeds, [0, 1, 2, 3, 4]);
                assert_eq!(sweep.variants.len(), 17, "{:?}", names(sweep));
                assert!(sweep.same_as.is_empty(), "{:?}", sweep.same_as);
                assert_eq!(sweep.baseline.as_deref(), Some("variant-dqn"));
                let by_name = |n: &str| dqn(sweep.variants.iter().find(|v| v.name == n).unwrap()).clone();
                let rainbow = agent::DqnConfig::from_toml_file(r.join("configs/rainbow.toml")).unwrap();
                assert_eq!(by_name("variant-rainbow"), rainbow);
                let dqn_base = agent::DqnConfig::from_toml_file(r.join("configs/dqn.toml")).unwrap();
                assert_eq!(by_name("variant-dqn"), dqn_base);
                let minus = |n: &str| by_name(&format!("variant-rainbow-no-{n}"));
                assert_eq!(minus("per").replay, dqn_base.replay);
                assert_eq!(minus("dueling").head, dqn_base.head);
                assert_eq!(minus("nstep").n_step, dqn_base.n_step);
                assert_eq!(minus("c51").value, dqn_base.value);
                assert_eq!(minus("noisy").exploration, dqn_base.exploration);
                assert_eq!(minus("double").double_q, dqn_base.double_q);
                for n in &names(sweep) {
                    assert!(sweep.labels.contains_key(*n), "{n} has no readable label");
                }
            }
            if path.ends_with("collector.toml") {
                let kinds: Vec<_> = sweep.variants.iter().map(|v| dqn(v).collector).collect();
                assert_eq!(kinds, [agent::Collector::Sequential, agent::Collector::Pipelined]);
            }
            if path.ends_with("continuous.toml") {
                assert_eq!(sweep.seeds, [0, 1, 2, 3, 4]);
                // 2 × 2 × 2 switches of configs/td3.toml, none the same run as another.
                assert_eq!(sweep.variants.len(), 8, "{:?}", names(sweep));
                let base = AgentConfig::from_toml_file(&r.join("configs/td3.toml")).unwrap();
                let AgentConfig::ActorCritic(base) = base else { panic!("configs/td3.toml is TD3") };
                let mut corners = std::collections::BTreeSet::new();
                for v in &sweep.variants {
                    assert_eq!(v.action_set, ActionSet::PlanarBox, "{}", v.name);
                    let AgentConfig::ActorCritic(c) = &v.config else { panic!("{} is not TD3", v.name) };
                    let td3 = c.td3.as_ref().expect("[td3]");
                    let base_td3 = base.td3.as_ref().expect("[td3]");
                    corners.insert((td3.twin_critics, td3.target_smoothing, td3.policy_delay));
                    // Only the three switches move; the rest of [td3] is the base's.
                    assert_eq!(
                        (td3.exploration_noise, td3.target_noise, td3.target_noise_clip),
                        (base_td3.exploration_noise, base_td3.target_noise, base_td3.target_noise_clip),
                        "{}",
                        v.name
                    );
                    assert_eq!((c.train_freq, c.total_timesteps), (4, 300_000), "{}", v.name);
                    assert!(sweep.labels.contains_key(&v.name), "{} has no readable label", v.name);
                }
                assert_eq!(corners.len(), 8, "every corner of the cube");
                let ddpg_like = sweep.variants.iter().find(|v| v.name == "twin-off_smoothing-off_delay-1");
                let AgentConfig::ActorCritic(c) = &ddpg_like.expect("the all-off corner").config else {
                    panic!()
                };
                let td3 = c.td3.as_ref().unwrap();
                assert!(!td3.twin_critics && !td3.target_smoothing && td3.policy_delay == 1);
                assert_eq!(sweep.baseline.as_deref(), Some("twin-on_smoothing-on_delay-2"));
            }
        }
        let by_name = |n: &str| {
            let (_, s) = loaded.iter().find(|(p, _)| p.ends_with(n)).unwrap_or_else(|| panic!("{n} shipped"));
            s.as_ref().unwrap()
        };
        let (learners, stabilizers) = (by_name("learners.toml"), by_name("stabilizers.toml"));
        // The learners table's DQN row is the published stabilizer table's plain DQN.
        let published = stabilizers.variants.iter().find(|v| Some(&v.name) == stabilizers.baseline.as_ref());
        let dqn9 = learners.variants.iter().find(|v| v.name == "learner-dqn-planar-9").unwrap();
        let published = published.unwrap();
        assert_eq!((&dqn9.config, dqn9.action_set), (&published.config, published.action_set));
        assert_eq!(learners.seeds, stabilizers.seeds);
    }

    fn dqn(v: &Variant) -> &agent::DqnConfig {
        match &v.config {
            AgentConfig::Dqn(c) => c,
            AgentConfig::ActorCritic(_) => panic!("{} is not a DQN variant", v.name),
        }
    }

    /// Writes sweep `body` (`ROOT/` stands for the repository) and loads it.
    fn load_text(name: &str, body: &str) -> Result<Sweep, RunsError> {
        let dir = std::env::temp_dir().join(format!("pushbench-sweep-unit-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("sweep.toml");
        std::fs::write(&f, body.replace("ROOT/", &format!("{}/", root().display()))).unwrap();
        Sweep::load(&f)
    }

    /// A one-axis sweep on configs/td3.toml with the axis values `values`.
    fn td3_sweep(name: &str, values: &str) -> Result<Sweep, RunsError> {
        load_text(
            name,
            &format!(
                "name = \"t\"\nbase_config = \"ROOT/configs/td3.toml\"\npanel = \"ROOT/panels/smoke.toml\"\n\
                 seeds = [0]\n[[axis]]\nname = \"a\"\nvalue = [{values}]\n"
            ),
        )
    }

    /// The issue-13 table: five learners, each on its own action set, 5 seeds each; the two DQN
    /// variants have equal configs and differ only in their set, so both run.
    #[test]
    fn the_learners_sweep_is_five_learners_on_their_own_sets() {
        let r = root();
        let text = std::fs::read_to_string(r.join("sweeps/learners.toml"))
            .unwrap()
            .replace("\"configs/", "\"ROOT/configs/")
            .replace("\"panels/", "\"ROOT/panels/");
        let s = load_text("learners", &text).unwrap();
        let got: Vec<(&str, &str, ActionSet)> =
            s.variants.iter().map(|v| (v.name.as_str(), v.config.algorithm(), v.action_set)).collect();
        assert_eq!(
            got,
            [
                ("learner-dqn-planar-9", "dqn", ActionSet::Planar9),
                ("learner-dqn-planar-5", "dqn", ActionSet::Planar5),
                ("learner-ddpg", "ddpg", ActionSet::PlanarBox),
                ("learner-td3", "td3", ActionSet::PlanarBox),
                ("learner-sac", "sac", ActionSet::PlanarBox),
            ]
        );
        assert_eq!(s.seeds, [0, 1, 2, 3, 4]);
        assert_eq!(s.cells().len(), 25);
        assert!(s.same_as.is_empty(), "{:?}", s.same_as);
        assert_eq!(s.variants[0].config, s.variants[1].config, "one DQN config, on two sets");
        assert_eq!(s.baseline.as_deref(), Some("learner-dqn-planar-9"));
        for v in &s.variants {
            assert_eq!(v.config.total_timesteps(), 300_000, "{}", v.name);
            assert!(s.labels.contains_key(&v.name), "{} has no readable label", v.name);
            match &v.config {
                AgentConfig::Dqn(c) => assert_eq!(c.collector, agent::Collector::Sequential, "{}", v.name),
                AgentConfig::ActorCritic(c) => assert_eq!(c.train_freq, 4, "{}", v.name),
            }
        }
        let labels: Vec<&str> = s.variants.iter().map(|v| s.labels[&v.name].as_str()).collect();
        assert_eq!(labels, ["DQN planar-9", "DQN planar-5", "DDPG", "TD3", "SAC"]);
    }

    /// A patch table merges into the base's table: the base's other keys stay.
    #[test]
    fn a_nested_patch_keeps_the_base_tables_other_keys() {
        let s =
            td3_sweep("nested", "{ label = \"one\", patch = { td3 = { twin_critics = false } } }").unwrap();
        let AgentConfig::ActorCritic(mut expected) =
            AgentConfig::from_toml_file(&root().join("configs/td3.toml")).unwrap()
        else {
            panic!("configs/td3.toml is TD3")
        };
        let td3 = expected.td3.as_mut().unwrap();
        assert!(td3.twin_critics, "the base has twin critics on, so the patch changes something");
        td3.twin_critics = false;
        assert_eq!(s.variants[0].config, AgentConfig::ActorCritic(expected));
    }

    /// A patch table with a `kind` key is a tagged choice: it replaces the base's table whole.
    #[test]
    fn a_patch_table_with_a_kind_replaces_the_base_table() {
        let mut base: toml::Table =
            toml::from_str("[target]\nkind = \"hard\"\nperiod = 1000\n[td3]\na = 1\nb = 2\n").unwrap();
        let patch: toml::Table =
            toml::from_str("target = { kind = \"polyak\", tau = 0.005 }\ntd3 = { b = 3 }").unwrap();
        apply_patch(&mut base, &patch);
        let want: toml::Table =
            toml::from_str("[target]\nkind = \"polyak\"\ntau = 0.005\n[td3]\na = 1\nb = 3\n").unwrap();
        assert_eq!(base, want);
        // Through a sweep: the polyak target of a DQN variant carries no hard-target period.
        let s = load_with(
            "kind",
            "[[axis]]\nname = \"target\"\nvalue = [{ label = \"polyak\", patch = { target = { kind = \"polyak\", tau = 0.01 } } }]",
        )
        .unwrap();
        let text = s.variants[0].config.to_toml_string().unwrap();
        let written: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(written["target"].as_table().unwrap().get("period"), None, "{text}");
    }

    #[test]
    fn a_dqn_key_on_a_td3_variant_is_an_error_naming_variant_and_key() {
        let e = td3_sweep("dqn-key", "{ label = \"td3\", patch = { double_q = true } }").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("variant a-td3") && e.contains("double_q"), "{e}");
        let e = td3_sweep("dqn-table", "{ label = \"td3\", patch = { target = { kind = \"hard\" } } }")
            .unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("variant a-td3") && e.contains("target"), "{e}");
    }

    #[test]
    fn a_learner_on_the_wrong_kind_of_set_is_refused_naming_variant_learner_and_set() {
        let e = td3_sweep("td3-planar-9", "{ label = \"td3\", action_set = \"planar-9\" }").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(e.contains("variant a-td3") && e.contains("td3") && e.contains("planar-9"), "{e}");
        // The sweep-wide set applies where the axis value names none; the axis value's wins.
        let e = load_with("dqn-box", "action_set = \"planar-box\"").unwrap_err();
        let e = crate::error_chain(&e);
        assert!(
            e.contains("variant replay-on_double-off") && e.contains("dqn") && e.contains("planar-box"),
            "{e}"
        );
        let s = load_with("dqn-5", "action_set = \"planar-5\"").unwrap();
        assert!(s.variants.iter().all(|v| v.action_set == ActionSet::Planar5));
    }

    /// An axis value's base config replaces the sweep's for its variant, and the sweep-wide
    /// patch still applies; two axes both naming one are refused.
    #[test]
    fn an_axis_value_s_base_config_is_its_variant_s() {
        let body = "name = \"t\"\nbase_config = \"ROOT/configs/dqn.toml\"\npanel = \"ROOT/panels/smoke.toml\"\n\
                    seeds = [0]\npatch = { gamma = 0.9 }\n[[axis]]\nname = \"l\"\nvalue = [{ label = \"dqn\" }, \
                    { label = \"sac\", base_config = \"ROOT/configs/sac.toml\" }]\n";
        let s = load_text("axis-base", body).unwrap();
        let got: Vec<(&str, ActionSet)> =
            s.variants.iter().map(|v| (v.config.algorithm(), v.action_set)).collect();
        assert_eq!(got, [("dqn", ActionSet::Planar9), ("sac", ActionSet::PlanarBox)]);
        let AgentConfig::ActorCritic(sac) = &s.variants[1].config else { panic!() };
        assert_eq!(sac.gamma, 0.9);
        let two = format!(
            "{body}[[axis]]\nname = \"m\"\nvalue = [{{ label = \"td3\", base_config = \"ROOT/configs/td3.toml\" }}]\n"
        );
        let e = crate::error_chain(&load_text("two-bases", &two).unwrap_err());
        assert!(e.contains("axes 'l' and 'm' both set base_config"), "{e}");
    }

    /// Variants that train the same weights run once: the grid keeps the first, says which it
    /// stands for, and a label or baseline naming a variant that is not in the grid is refused.
    #[test]
    fn variants_with_the_same_effective_config_run_once() {
        let s = load_with(
            "merge",
            "[[axis]]\nname = \"target\"\nvalue = [{ label = \"none\", patch = { target = { kind = \"none\" } } }]",
        )
        .unwrap();
        // replay on/off × double off/on, all without a target: double-Q is plain DQN there.
        assert_eq!(names(&s), ["target-none_replay-on_double-off", "target-none_replay-off_double-off"]);
        assert_eq!(s.same_as["target-none_replay-on_double-off"], ["target-none_replay-on_double-on"]);
        assert_eq!(s.same_as["target-none_replay-off_double-off"], ["target-none_replay-off_double-on"]);
        assert_eq!(s.cells().len(), 2);
        let err = load_with("bad-label", "labels = { \"replay-on_double-of\" = \"DQN\" }").unwrap_err();
        assert!(crate::error_chain(&err).contains("`replay-on_double-of` is not a variant"), "{err}");
    }

    #[test]
    fn bad_exclusions_are_errors_naming_axis_and_label() {
        for (extra, needle) in [
            ("exclude = [{ replai = \"off\" }]", "axis 'replai'"),
            ("exclude = [{ replay = \"of\" }]", "no value labelled 'of'"),
            ("exclude = [{}]", "exclude[0] is empty"),
            ("baseline = \"replay-of_double-off\"", "baseline `replay-of_double-off` is not a variant"),
            ("exclude = [{ replay = \"off\" }, { replay = \"on\" }]", "drops every variant"),
        ] {
            let e = crate::error_chain(&load_with("bad", extra).unwrap_err());
            assert!(e.contains(needle) && e.contains("sweep.toml"), "{extra}: {e}");
        }
    }
}
