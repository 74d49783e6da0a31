//! Property-based fuzzing of every text format pushbench reads (agent configs, panels,
//! conditions): arbitrary bytes, and valid files with random edits (truncation, deletion,
//! duplication, byte flips, number swaps), must give `Ok` or a typed error — never a panic.
//! A parse that succeeds must also survive its own validation and round trip where one exists.

use std::path::Path;

use proptest::prelude::*;

const DQN: &str = include_str!("../configs/dqn.toml");
const PANEL: &str = include_str!("../panels/default.toml");

/// A valid document with one random edit.
fn mutated(base: &'static str) -> impl Strategy<Value = String> {
    let n = base.len();
    (
        0..n,
        0..n,
        any::<u8>(),
        0usize..6,
        prop::sample::select(vec!["-1", "0", "nan", "inf", "1e309", "\"x\"", "[]", "{}", "true", "-0.0"]),
    )
        .prop_map(move |(a, b, byte, kind, token)| {
            let (lo, hi) = (a.min(b), a.max(b));
            let mut bytes = base.as_bytes().to_vec();
            match kind {
                0 => bytes.truncate(lo),
                1 => {
                    bytes.drain(lo..hi);
                }
                2 => {
                    let dup = bytes[lo..hi].to_vec();
                    bytes.splice(hi..hi, dup);
                }
                3 => bytes[lo] ^= byte | 1,
                4 => {
                    // Replace the number (or word) at `lo` with a hostile token.
                    let end =
                        (lo..n).find(|&i| !bytes[i].is_ascii_alphanumeric() && bytes[i] != b'.').unwrap_or(n);
                    bytes.splice(lo..end, token.bytes());
                }
                _ => bytes.insert(lo, byte),
            }
            String::from_utf8_lossy(&bytes).into_owned()
        })
}

fn check_config(text: &str) {
    if let Ok(c) = agent::DqnConfig::from_toml_str(text) {
        c.validate().expect("a parsed config is valid");
        let again = agent::DqnConfig::from_toml_str(&c.to_toml_string().unwrap()).unwrap();
        assert_eq!(again, c, "round trip");
    }
}

fn check_panel(text: &str) {
    if let Ok(p) = eval::Panel::parse(text, Path::new("fuzz.toml")) {
        assert!(!p.seeds.is_empty() && !p.conditions.is_empty());
        for c in &p.conditions {
            c.validate().expect("a parsed panel's conditions are valid");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn agent_config_never_panics_on_edits(text in mutated(DQN)) {
        check_config(&text);
    }

    #[test]
    fn panel_never_panics_on_edits(text in mutated(PANEL)) {
        check_panel(&text);
    }

    #[test]
    fn parsers_never_panic_on_arbitrary_text(text in "\\PC{0,300}") {
        check_config(&text);
        check_panel(&text);
        let _ = toml::from_str::<task::Condition>(&text).map(|c| c.validate());
    }

    #[test]
    fn conditions_with_any_numbers_validate_or_refuse(f in any::<f64>(), m in any::<f64>(), n in any::<f64>(), o in any::<[f64; 2]>(), r in any::<[f64; 3]>()) {
        let c = task::Condition {
            name: "fuzz".into(), friction_scale: f, object_mass_scale: m, obs_noise_std: n,
            object_offset: o, camera_rotation_deg: r, ..task::Condition::nominal()
        };
        if c.validate().is_ok() {
            prop_assert!(f > 0.0 && f.is_finite() && m > 0.0 && m.is_finite() && n >= 0.0 && n.is_finite());
            prop_assert!(o.iter().chain(&r).all(|x| x.is_finite()));
        }
    }
}
