//! summary / worst / episode / verify against hand-computed expectations.

mod common;

use std::collections::BTreeSet;

use audit::{
    Check, TransitionRecord, episode, quantile, render_records, render_summary, summary, verify, worst,
};
use common::*;

#[track_caller]
fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-12, "{a} vs {b}");
}

#[test]
fn quantile_is_numpy_linear() {
    // numpy.quantile([1, 2, 3, 4], [.05, .25, .5, .75, .95, .99])
    //   = [1.15, 1.75, 2.5, 3.25, 3.85, 3.97]
    let x = [1.0, 2.0, 3.0, 4.0];
    let want = [1.15, 1.75, 2.5, 3.25, 3.85, 3.97];
    for (p, w) in audit::QUANTILE_LEVELS.iter().zip(want) {
        close(quantile(&x, *p).unwrap(), w);
    }
    close(quantile(&x, 0.0).unwrap(), 1.0);
    close(quantile(&x, 1.0).unwrap(), 4.0);
    assert_eq!(quantile(&[7.0], 0.99), Some(7.0));
    assert_eq!(quantile(&[], 0.5), None);
}

fn with_td(i: u64, td: f64) -> TransitionRecord {
    let mut r = valued_record(i);
    r.td_error = Some(td);
    r
}

#[test]
fn summary_groups_and_quantiles() {
    let mut recs = Vec::new();
    // Group A: replay / nominal, δ = [-3, 1, 2, -0.5, 10] over episodes 5, 5, 6, 6, 7.
    for (k, td) in [-3.0, 1.0, 2.0, -0.5, 10.0].into_iter().enumerate() {
        let mut r = with_td(k as u64, td);
        r.source = "replay: low-friction".into();
        r.condition = "nominal".into();
        r.episode = [5, 5, 6, 6, 7][k];
        r.reward = k as f64; // mean 2
        recs.push(r);
    }
    // Group B: rollout / nominal, no values at all.
    for k in 0..3 {
        let mut r = scripted_record(100 + k);
        r.source = "rollout: nominal".into();
        r.condition = "nominal".into();
        r.episode = 9;
        r.reward = -1.0;
        recs.push(r);
    }
    // Group C: rollout / low-friction, one δ and one NaN δ.
    let mut r = with_td(200, -4.0);
    r.source = "rollout: low-friction".into();
    r.condition = "low-friction".into();
    recs.push(r.clone());
    r.td_error = Some(f64::NAN);
    recs.push(r);

    let s = summary(&recs);
    let keys: Vec<(&str, &str)> = s.iter().map(|g| (g.source_kind.as_str(), g.condition.as_str())).collect();
    assert_eq!(keys, [("replay", "nominal"), ("rollout", "low-friction"), ("rollout", "nominal")]);

    let a = &s[0];
    assert_eq!((a.transitions, a.episodes, a.td_count, a.td_nonfinite), (5, 3, 5, 0));
    close(a.mean_reward, 2.0);
    // sorted δ = [-3, -0.5, 1, 2, 10]; h = 4p.
    let td = a.td.unwrap().as_array();
    for (got, want) in td.iter().zip([-2.5, -0.5, 1.0, 2.0, 8.4, 9.68]) {
        close(*got, want);
    }
    // sorted |δ| = [0.5, 1, 2, 3, 10].
    let abs = a.abs_td.unwrap().as_array();
    for (got, want) in abs.iter().zip([0.6, 1.0, 2.0, 3.0, 8.6, 9.72]) {
        close(*got, want);
    }

    let c = &s[1];
    assert_eq!((c.transitions, c.td_count, c.td_nonfinite), (2, 1, 1));
    close(c.td.unwrap().p50, -4.0);
    close(c.abs_td.unwrap().p99, 4.0);

    let b = &s[2];
    assert_eq!((b.transitions, b.episodes, b.td_count), (3, 1, 0));
    assert_eq!(b.td, None);
    assert_eq!(b.abs_td, None);
    close(b.mean_reward, -1.0);

    let table = render_summary(&s);
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 4, "{table}");
    assert!(lines[0].contains("|δ|_p99"), "{table}");
    assert!(lines[3].starts_with("rollout") && lines[3].contains("absent"), "{table}");
    assert!(lines[1].contains("9.6800") && lines[1].contains("9.7200"), "{table}");
    assert!(b.to_string().contains("absent"));
}

#[test]
fn worst_orders_by_abs_td_error() {
    let mut recs: Vec<TransitionRecord> =
        [0.5, -7.0, 3.0, -0.1, 6.5].iter().enumerate().map(|(k, &td)| with_td(k as u64, td)).collect();
    recs.push(scripted_record(50)); // no δ: never "worst"
    let w = worst(&recs, 3);
    let tds: Vec<f64> = w.iter().map(|r| r.td_error.unwrap()).collect();
    assert_eq!(tds, [-7.0, 6.5, 3.0]);
    assert_eq!(worst(&recs, 100).len(), 5);
    assert!(worst(&recs, 0).is_empty());
    let text = render_records(&w);
    assert!(text.starts_with("#1  episode 0 step 1  |δ| 7.0000"), "{text}");
    assert!(text.contains("\"td_error\": -7.0"), "{text}");
    assert!(text.contains("\"next_value\""), "all fields shown: {text}");
}

#[test]
fn episode_is_in_step_order() {
    let mut recs = Vec::new();
    for step in [3u32, 0, 2, 1] {
        let mut r = valued_record(step as u64);
        r.episode = 42;
        r.step = step;
        recs.push(r);
        let mut other = valued_record(99);
        other.episode = 43;
        other.step = step;
        recs.push(other);
    }
    let e = episode(&recs, 42);
    let steps: Vec<u32> = e.iter().map(|r| r.step).collect();
    assert_eq!(steps, [0, 1, 2, 3]);
    assert!(e.iter().all(|r| r.episode == 42));
    assert!(episode(&recs, 7).is_empty());
}

#[test]
fn verify_passes_consistent_records() {
    let recs: Vec<TransitionRecord> =
        (0..300).map(|i| if i % 5 == 4 { scripted_record(i) } else { valued_record(i) }).collect();
    let report = verify(&recs);
    assert!(report.ok(), "{report}");
    assert_eq!(report.records, 300);
    assert_eq!(report.with_values, 240);
    // 60 scripted × 1 check + 240 valued × 7 checks.
    assert_eq!(report.checks_run, 60 + 240 * 7);
    assert!(report.to_string().contains("all agree"));
    // A difference far below the tolerance still agrees.
    let mut r = valued_record(1);
    r.td_error = Some(r.td_error.unwrap() * (1.0 + 1e-13));
    assert!(verify(&[r]).ok());
}

/// The checks `verify` reports for one tampered record.
fn failed(r: TransitionRecord) -> BTreeSet<Check> {
    let report = verify(&[r]);
    assert_eq!(report.ok(), report.failures.is_empty());
    report.failed_checks(0)
}

#[test]
fn verify_names_the_check_each_tamper_breaks() {
    use Check::*;
    let base = valued_record(1);
    assert!(!base.terminated);
    assert!(failed(base.clone()).is_empty());

    let mut r = base.clone();
    r.target_y = Some(r.target_y.unwrap() + 0.5);
    assert_eq!(failed(r), BTreeSet::from([TargetY, TdError]));

    let mut r = base.clone();
    r.td_error = Some(r.td_error.unwrap() + 1e-6);
    assert_eq!(failed(r), BTreeSet::from([TdError]));

    let mut r = base.clone();
    r.bootstrap = Some(r.bootstrap.unwrap() * 0.5);
    assert_eq!(failed(r), BTreeSet::from([Bootstrap, TargetY]));

    let mut r = base.clone();
    r.reward += 0.1;
    assert_eq!(failed(r), BTreeSet::from([RewardSum, TargetY]));

    let mut r = scripted_record(1);
    r.reward += 0.1;
    assert_eq!(failed(r), BTreeSet::from([RewardSum]));

    let mut r = base.clone();
    r.online_q = Some(r.online_q.unwrap() + 1.0);
    assert_eq!(failed(r), BTreeSet::from([TdError, OnlineQ]));

    let mut r = base.clone();
    let q = r.q_all.clone().unwrap();
    let not_greedy = (0..q.len()).find(|&a| q[a] < q[r.greedy_action.unwrap() as usize]).unwrap();
    r.greedy_action = Some(not_greedy as u32);
    assert_eq!(failed(r), BTreeSet::from([GreedyAction]));

    let mut r = base.clone();
    r.td_error = None;
    assert_eq!(failed(r), BTreeSet::from([ValuePresence]));
}

#[test]
fn verify_catches_bootstrapping_through_a_terminal_state() {
    // A terminated transition whose target still adds γ·B, consistently all the way down:
    // only the bootstrap equation can notice.
    let mut r = valued_record(6);
    assert!(r.terminated);
    let b = r.gamma.unwrap() * r.next_value.unwrap();
    assert!(b != 0.0);
    r.bootstrap = Some(b);
    r.target_y = Some(r.reward + b);
    r.td_error = Some(r.target_y.unwrap() - r.online_q.unwrap());
    let report = verify(std::slice::from_ref(&r));
    assert_eq!(report.failed_checks(0), BTreeSet::from([Check::Bootstrap]));
    let f = &report.failures[0];
    assert_eq!(f.check.name(), "bootstrap");
    assert_eq!(f.recomputed, Some(0.0));
    assert!(f.detail.contains("terminated"), "{}", f.detail);
    assert!(report.to_string().contains("bootstrap"), "{report}");
    // The same record, truncated instead of terminated, is fine: truncation bootstraps.
    r.terminated = false;
    r.truncated = true;
    assert!(verify(&[r]).ok());
}

/// One episode of `actions` (names from planar-9's ids), truncated at the end unless
/// `terminated`; the last step's Q-values make `hold` lead `nudge_neg_y` by 0.001.
fn episode_of(id: u64, actions: &[u32], terminated: bool) -> Vec<TransitionRecord> {
    let names = ["hold", "push_pos_x", "push_neg_x", "push_pos_y", "push_neg_y", "nudge_pos_x"];
    actions
        .iter()
        .enumerate()
        .map(|(k, &a)| {
            let mut r = valued_record(id * 1000 + k as u64);
            r.episode = id;
            r.step = k as u32;
            r.seed = 1000 + id;
            r.condition = "nominal".into();
            r.action_id = Some(a);
            r.action_name = Some(names[a as usize].into());
            let last = k + 1 == actions.len();
            r.terminated = last && terminated;
            r.truncated = last && !terminated;
            let mut q = vec![1.0; N_ACTIONS];
            q[a as usize] = 1.042;
            q[8] = 1.041;
            r.q_all = Some(q);
            r
        })
        .collect()
}

#[test]
fn traps_are_repeating_tails_of_truncated_episodes() {
    let mut records = Vec::new();
    // 0: moves, then `hold` for the last 12 steps: a trap with the measured action gap.
    records.extend(episode_of(0, &[[1, 3, 2, 4].repeat(3), vec![0; 12]].concat(), false));
    // 1: a back-and-forth for 10 steps.
    records.extend(episode_of(1, &[vec![1, 1, 2], [3, 4].repeat(5)].concat(), false));
    // 2: holds for 12 steps but then succeeds: not a trap (terminated).
    records.extend(episode_of(2, &[vec![1; 5], vec![0; 12]].concat(), true));
    // 3: truncated, but its tail repeats for only 5 steps: below the threshold.
    records.extend(episode_of(3, &[[1, 3, 2, 4].repeat(4), vec![0; 5]].concat(), false));
    // 4: truncated wandering without a cycle.
    records.extend(episode_of(4, &[1, 3, 2, 4].repeat(6), false));
    let found = audit::traps(&records, 8);
    assert_eq!(found.iter().map(|t| t.episode).collect::<Vec<_>>(), [0, 1]);
    assert_eq!(
        (found[0].cycle.clone(), found[0].from_step, found[0].steps),
        (vec!["hold".to_string()], 12, 12)
    );
    close(found[0].action_gap.unwrap(), 1.042 - 1.041);
    assert_eq!(found[1].cycle, ["push_pos_y", "push_neg_y"]);
    assert_eq!((found[1].from_step, found[1].steps), (3, 10));
    // A lower threshold catches episode 3's short tail too.
    assert_eq!(audit::traps(&records, 5).len(), 3);
    let text = audit::render_traps(&records, &found);
    assert!(text.contains("nominal") && text.contains("hold from step 12 for 12 steps"), "{text}");
    assert!(text.contains("push_pos_y ↔ push_neg_y"), "{text}");
}
