//! Shared fixtures: consistent records with non-trivial f64 values, temp paths.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use audit::{RewardTermsRecord, ScenePoses, TransitionRecord, obs_hash};

/// A fresh path under cargo's per-test-target temp dir.
pub fn temp_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("audit-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}-{}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&path);
    path
}

/// Deterministic "random" f64 in [-1, 1) with full mantissas (so JSON round trips are tested on
/// values like 0.1234567890123457, not 0.5).
pub fn noise(i: u64, salt: u64) -> f64 {
    let mut x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt.wrapping_mul(0xD1B5_4A32_D192_ED03);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

pub const N_ACTIONS: usize = 9;

/// A record whose arithmetic is consistent (`verify` passes on it). Every 7th is terminal.
pub fn valued_record(i: u64) -> TransitionRecord {
    let episode = i / 40;
    let step = (i % 40) as u32;
    let terms = RewardTermsRecord {
        progress: noise(i, 1),
        reach: noise(i, 2) * 0.1,
        success: if i.is_multiple_of(13) { 10.0 } else { 0.0 },
        collision: -noise(i, 3).abs() * 0.01,
        force_spike: 0.0,
    };
    let reward = terms.sum();
    let q_all: Vec<f64> = (0..N_ACTIONS as u64).map(|a| noise(i, 10 + a) * 5.0).collect();
    let greedy = q_all.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(a, _)| a as u32).unwrap();
    let action_id = (i % N_ACTIONS as u64) as u32;
    let online_q = q_all[action_id as usize];
    let gamma = 0.99;
    let terminated = i % 7 == 6;
    let next_value = noise(i, 4) * 5.0;
    let bootstrap = gamma * if terminated { 0.0 } else { 1.0 } * next_value;
    let target_y = reward + bootstrap;
    TransitionRecord {
        run: "dqn-seed3".to_string(),
        episode,
        step,
        seed: 1000 + episode,
        condition: if episode.is_multiple_of(2) { "nominal" } else { "low-friction" }.to_string(),
        source: if episode.is_multiple_of(3) {
            "replay: low-friction".to_string()
        } else {
            "rollout: nominal".to_string()
        },
        obs_hash: obs_hash(&[i as f32, 1.0]),
        next_obs_hash: obs_hash(&[i as f32 + 1.0, 1.0]),
        action_id: Some(action_id),
        action_name: Some(format!("move_{action_id}")),
        action: None,
        critic_q: None,
        bootstrap_next_action: None,
        reward,
        terms: Some(terms),
        terminated,
        truncated: step == 39 && !terminated,
        gamma: Some(gamma),
        online_q: Some(online_q),
        q_all: Some(q_all),
        next_value: Some(next_value),
        bootstrap_action: Some((i % 5) as u32),
        bootstrap_source: Some("target".to_string()),
        bootstrap: Some(bootstrap),
        target_y: Some(target_y),
        td_error: Some(target_y - online_q),
        epsilon: 0.05,
        greedy_action: Some(greedy),
        priority: None,
        importance_weight: None,
        value_std: None,
        pixels_hash: None,
        next_pixels_hash: None,
    }
}

/// A record of a policy without values (scripted): every value field absent.
pub fn scripted_record(i: u64) -> TransitionRecord {
    let mut r = valued_record(i);
    r.source = "rollout: nominal".to_string();
    r.gamma = None;
    r.online_q = None;
    r.q_all = None;
    r.next_value = None;
    r.bootstrap_action = None;
    r.bootstrap_source = None;
    r.bootstrap = None;
    r.target_y = None;
    r.td_error = None;
    r.greedy_action = None;
    r.epsilon = 0.0;
    r
}

pub fn scene(i: u64) -> ScenePoses {
    ScenePoses {
        episode: i / 40,
        step: (i % 40) as u32,
        gripper: [noise(i, 20), noise(i, 21), 0.1 + noise(i, 22).abs()],
        object_pos: [noise(i, 23), noise(i, 24), 0.025],
        object_quat_wxyz: [0.9, noise(i, 25) * 0.1, noise(i, 26) * 0.1, 0.4],
        goal: [noise(i, 27), noise(i, 28)],
    }
}

pub fn metadata() -> BTreeMap<String, String> {
    BTreeMap::from([
        ("spec_version".to_string(), "1".to_string()),
        ("mujoco_version".to_string(), "3.3.7".to_string()),
        ("panel_hash".to_string(), "abcdef0123456789".to_string()),
        ("commit".to_string(), "deadbeef".to_string()),
    ])
}
