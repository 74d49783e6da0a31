//! Evaluation panels: a named list of conditions and a fixed list of episode seeds, read from
//! TOML and identified by a hash of their canonical content.
//!
//! Canonical content is the panel's name, its expanded seed list and every condition with every
//! field filled in (defaults included), serialised as JSON in a fixed field order and hashed
//! with SHA-256. So formatting, comments, key order and spelling a default out do not change the
//! hash; any value does. The `description` is documentation and is not hashed.
//!
//! ```toml
//! name = "smoke"
//! seeds = { start = 1000, count = 3 }   # or seeds = [1000, 1001, 1002]
//! [[condition]]
//! name = "nominal"
//! [[condition]]
//! name = "low-friction"
//! friction_scale = 0.3
//! ```

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use task::Condition;

use crate::EvalError;

/// First seed of the tuning panel (`panels/tune.toml`: nominal, seeds 2000..2049). Training-time
/// greedy evaluation and tuning sweeps use these seeds, which no published panel uses; the
/// published panel's seeds are for the final evaluation only.
pub const TUNING_SEED_START: u64 = 2000;

/// Most seeds a panel may list (each runs under every condition).
pub const MAX_SEEDS: u64 = 100_000;
/// Most episodes (conditions × seeds) a panel may hold: ~10⁶ episodes is already hours of
/// evaluation here; a typo such as `count = 100000000` is refused with its field named rather
/// than started silently.
pub const MAX_EPISODES: u64 = 1_000_000;

/// A loaded, validated panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Panel name.
    pub name: String,
    /// Free text, not part of the hash.
    pub description: String,
    /// Episode seeds, each run under every condition.
    pub seeds: Vec<u64>,
    /// Conditions, in table order.
    pub conditions: Vec<Condition>,
    /// `sha256:` + hex digest of the canonical content.
    pub hash: String,
    /// Where it was read from.
    pub path: PathBuf,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PanelFile {
    name: String,
    #[serde(default)]
    description: String,
    seeds: Seeds,
    #[serde(default)]
    condition: Vec<Condition>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Seeds {
    List(Vec<u64>),
    Range(SeedRange),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SeedRange {
    start: u64,
    count: u64,
}

#[derive(Serialize)]
struct Canonical<'a> {
    name: &'a str,
    seeds: &'a [u64],
    conditions: &'a [Condition],
}

impl Panel {
    /// Reads and validates a panel file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, EvalError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| EvalError::PanelIo { path: path.into(), source })?;
        Self::parse(&text, path)
    }

    /// Parses panel TOML; `path` is only used to name the panel in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, EvalError> {
        let err = |message: String| EvalError::Panel { path: path.into(), message };
        let file: PanelFile = toml::from_str(text).map_err(|e| {
            let msg = e.to_string();
            if msg.contains("data did not match any variant") {
                err("field `seeds` must be a list of non-negative integers or { start = N, count = M }"
                    .into())
            } else {
                err(msg.trim_end().to_string())
            }
        })?;
        let seeds: Vec<u64> = match file.seeds {
            Seeds::List(v) => v,
            Seeds::Range(r) if r.count > MAX_SEEDS => {
                return Err(err(format!(
                    "field `seeds`: count = {} is more than a panel may hold ({MAX_SEEDS}); at a few \
                     milliseconds per episode that many seeds per condition would run for days",
                    r.count
                )));
            }
            Seeds::Range(r) => {
                let end = r
                    .start
                    .checked_add(r.count)
                    .ok_or_else(|| err("field `seeds`: start + count overflows".into()))?;
                (r.start..end).collect()
            }
        };
        if file.name.trim().is_empty() {
            return Err(err("field `name` must not be empty".into()));
        }
        if seeds.is_empty() {
            return Err(err("field `seeds` is empty: a panel needs at least one seed".into()));
        }
        let mut seen = BTreeSet::new();
        if let Some(dup) = seeds.iter().find(|s| !seen.insert(**s)) {
            return Err(err(format!("field `seeds`: seed {dup} is listed twice")));
        }
        if file.condition.is_empty() {
            return Err(err("no [[condition]]: a panel needs at least one condition".into()));
        }
        if seeds.len() as u64 > MAX_SEEDS {
            return Err(err(format!(
                "field `seeds`: {} seeds is more than a panel may hold ({MAX_SEEDS})",
                seeds.len()
            )));
        }
        let episodes = seeds.len() as u64 * file.condition.len() as u64;
        if episodes > MAX_EPISODES {
            return Err(err(format!(
                "{} conditions × {} seeds = {episodes} episodes, more than a panel may hold ({MAX_EPISODES}); \
                 the published panel has 500",
                file.condition.len(),
                seeds.len()
            )));
        }
        let mut names = BTreeSet::new();
        for c in &file.condition {
            if c.name.trim().is_empty() {
                return Err(err("a [[condition]] has an empty `name`".into()));
            }
            if !names.insert(c.name.as_str()) {
                return Err(err(format!("condition '{}' is defined twice", c.name)));
            }
            c.validate().map_err(|e| err(e.to_string()))?;
        }
        let hash = canonical_hash(&file.name, &seeds, &file.condition);
        Ok(Self {
            name: file.name,
            description: file.description,
            seeds,
            conditions: file.condition,
            hash,
            path: path.into(),
        })
    }

    /// Number of episodes one evaluation runs.
    pub fn episodes(&self) -> usize {
        self.seeds.len() * self.conditions.len()
    }
}

fn canonical_hash(name: &str, seeds: &[u64], conditions: &[Condition]) -> String {
    let json = serde_json::to_vec(&Canonical { name, seeds, conditions })
        .expect("serialising plain numbers and strings cannot fail");
    let digest = Sha256::digest(&json);
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("sha256:{hex}")
}

#[cfg(test)]
mod tests {
    #[test]
    fn absurdly_large_panels_are_refused_naming_the_field() {
        let text =
            "name = \"big\"\nseeds = { start = 0, count = 100000000 }\n[[condition]]\nname = \"nominal\"\n";
        let e = super::Panel::parse(text, std::path::Path::new("big.toml")).unwrap_err().to_string();
        assert!(e.contains("big.toml") && e.contains("seeds") && e.contains("100000000"), "{e}");
        let conds: String = (0..20).map(|i| format!("[[condition]]\nname = \"c{i}\"\n")).collect();
        let text = format!("name = \"wide\"\nseeds = {{ start = 0, count = 60000 }}\n{conds}");
        let e = super::Panel::parse(&text, std::path::Path::new("wide.toml")).unwrap_err().to_string();
        assert!(e.contains("20 conditions × 60000 seeds = 1200000 episodes"), "{e}");
    }

    use super::*;

    const SMOKE: &str = r#"
name = "t"
seeds = { start = 5, count = 3 }
[[condition]]
name = "nominal"
[[condition]]
name = "slippery"
friction_scale = 0.3
"#;

    fn parse(text: &str) -> Result<Panel, EvalError> {
        Panel::parse(text, Path::new("panels/t.toml"))
    }

    #[test]
    fn formatting_key_order_and_spelled_out_defaults_do_not_change_the_hash() {
        let a = parse(SMOKE).unwrap();
        let b = parse(
            r#"
# same panel, other formatting
seeds = [5, 6, 7]
name  = "t"

[[condition]]
friction_scale = 1.0
name = "nominal"
object_offset = [0.0, 0.0]

[[condition]]
friction_scale = 0.30
name = "slippery"
"#,
        )
        .unwrap();
        assert_eq!(a.seeds, vec![5, 6, 7]);
        assert_eq!(a.hash, b.hash);
        assert!(a.hash.starts_with("sha256:") && a.hash.len() == 7 + 64);
    }

    #[test]
    fn any_value_changes_the_hash() {
        let a = parse(SMOKE).unwrap().hash;
        for changed in [
            SMOKE.replace("0.3", "0.31"),
            SMOKE.replace("count = 3", "count = 4"),
            SMOKE.replace("\"slippery\"", "\"slick\""),
            SMOKE.replace("friction_scale = 0.3", "friction_scale = 0.3\nobs_noise_std = 0.001"),
            SMOKE.replace("friction_scale = 0.3", "friction_scale = 0.3\nlight_diffuse_scale = 0.5"),
            SMOKE.replace("friction_scale = 0.3", "friction_scale = 0.3\nlight_ambient_scale = 2.0"),
            SMOKE.replace("friction_scale = 0.3", "friction_scale = 0.3\nlight_dir = [0.3, 0.0, -1.0]"),
        ] {
            assert_ne!(parse(&changed).unwrap().hash, a, "{changed}");
        }
        // Lighting spelled out at its defaults is the panel without it.
        let spelled =
            SMOKE.replace("friction_scale = 0.3", "friction_scale = 0.3\nlight_diffuse_scale = 1.0");
        assert_eq!(parse(&spelled).unwrap().hash, a);
    }

    #[test]
    fn bad_panels_are_refused_naming_file_condition_and_field() {
        let cases = [
            (SMOKE.replace("friction_scale = 0.3", "friction_scale = -0.3"), "friction_scale"),
            (SMOKE.replace("friction_scale = 0.3", "frcition_scale = 0.3"), "frcition_scale"),
            (SMOKE.replace("friction_scale = 0.3", "light_diffuse_scale = -1.0"), "light_diffuse_scale"),
            (SMOKE.replace("friction_scale = 0.3", "light_ambient_scale = nan"), "light_ambient_scale"),
            (SMOKE.replace("friction_scale = 0.3", "light_dir = [0.0, 0.0, 0.0]"), "light_dir"),
            (SMOKE.replace("friction_scale = 0.3", "friction_scale = \"low\""), "friction_scale"),
            (SMOKE.replace("{ start = 5, count = 3 }", "[]"), "seeds"),
            (SMOKE.replace("{ start = 5, count = 3 }", "[1, 1]"), "seed 1"),
            (SMOKE.replace("{ start = 5, count = 3 }", "[-1]"), "seeds"),
            (SMOKE.replace("\"slippery\"", "\"nominal\""), "defined twice"),
            (SMOKE.replace("friction_scale = 0.3", "obs_noise_std = nan"), "obs_noise_std"),
            ("name = \"t\"\nseeds = [1]\n".to_string(), "condition"),
            (SMOKE.replace("name = \"t\"", "name = \"t\"\ncolour = 1"), "colour"),
        ];
        for (text, needle) in cases {
            let msg = parse(&text).unwrap_err().to_string();
            assert!(msg.contains("panels/t.toml"), "{msg}");
            assert!(msg.contains(needle), "expected '{needle}' in: {msg}");
        }
        let msg =
            parse(&SMOKE.replace("friction_scale = 0.3", "friction_scale = -0.3")).unwrap_err().to_string();
        assert!(msg.contains("slippery"), "names the condition: {msg}");
    }

    #[test]
    fn shipped_panels_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../panels");
        let default = Panel::load(dir.join("default.toml")).unwrap();
        assert!(default.conditions.len() >= 10, "{}", default.conditions.len());
        assert_eq!(default.seeds.len(), 50);
        assert_eq!(default.conditions[0].name, "nominal");
        let smoke = Panel::load(dir.join("smoke.toml")).unwrap();
        assert!(smoke.episodes() <= 12);
    }
}
