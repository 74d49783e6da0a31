//! Analyses over transition records: per-condition summaries, worst TD errors, one episode,
//! and re-verification of every record's arithmetic.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::{self, Write as _};

use crate::record::TransitionRecord;

/// The quantile levels [`Quantiles`] reports.
pub const QUANTILE_LEVELS: [f64; 6] = [0.05, 0.25, 0.50, 0.75, 0.95, 0.99];

/// Quantile `p` (in `[0, 1]`) of `sorted` (ascending, no NaN) by linear interpolation between
/// order statistics — numpy's default `method="linear"` (Hyndman & Fan type 7): with
/// `h = (n − 1)·p`, the result is `x[⌊h⌋] + (h − ⌊h⌋)·(x[⌊h⌋+1] − x[⌊h⌋])`. `None` if `sorted`
/// is empty.
pub fn quantile(sorted: &[f64], p: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let p = p.clamp(0.0, 1.0);
    let h = (n - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    let frac = h - lo as f64;
    Some(if frac == 0.0 { sorted[lo] } else { sorted[lo] + frac * (sorted[hi] - sorted[lo]) })
}

/// Quantiles at [`QUANTILE_LEVELS`] (see [`quantile`] for the definition).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantiles {
    pub p05: f64,
    pub p25: f64,
    pub p50: f64,
    pub p75: f64,
    pub p95: f64,
    pub p99: f64,
}

impl Quantiles {
    /// Quantiles of `values` (any order; NaN must have been removed). `None` if empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let q = |p| quantile(&sorted, p);
        Some(Self {
            p05: q(0.05)?,
            p25: q(0.25)?,
            p50: q(0.50)?,
            p75: q(0.75)?,
            p95: q(0.95)?,
            p99: q(0.99)?,
        })
    }

    /// The values in [`QUANTILE_LEVELS`] order.
    pub fn as_array(&self) -> [f64; 6] {
        [self.p05, self.p25, self.p50, self.p75, self.p95, self.p99]
    }
}

/// Summary of the records of one (source kind, condition) group.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionSummary {
    /// `TransitionRecord::source_kind()`: `"rollout"`, `"replay"`, ...
    pub source_kind: String,
    pub condition: String,
    pub transitions: usize,
    /// Distinct episode ids.
    pub episodes: usize,
    pub mean_reward: f64,
    /// Records with a finite `td_error` (the quantiles are over these).
    pub td_count: usize,
    /// Records whose `td_error` is NaN or infinite (left out of the quantiles).
    pub td_nonfinite: usize,
    /// Quantiles of δ = `td_error`; `None` ("absent") when no record has one.
    pub td: Option<Quantiles>,
    /// Quantiles of |δ|; `None` ("absent") when no record has one.
    pub abs_td: Option<Quantiles>,
}

/// One [`ConditionSummary`] per (source kind, condition), sorted by source kind then condition.
pub fn summary(records: &[TransitionRecord]) -> Vec<ConditionSummary> {
    let mut groups: BTreeMap<(&str, &str), Vec<&TransitionRecord>> = BTreeMap::new();
    for r in records {
        groups.entry((r.source_kind(), r.condition.as_str())).or_default().push(r);
    }
    groups
        .into_iter()
        .map(|((kind, condition), recs)| {
            let episodes: BTreeSet<u64> = recs.iter().map(|r| r.episode).collect();
            let mean_reward = recs.iter().map(|r| r.reward).sum::<f64>() / recs.len() as f64;
            let tds: Vec<f64> = recs.iter().filter_map(|r| r.td_error).collect();
            let finite: Vec<f64> = tds.iter().copied().filter(|x| x.is_finite()).collect();
            let abs: Vec<f64> = finite.iter().map(|x| x.abs()).collect();
            ConditionSummary {
                source_kind: kind.to_string(),
                condition: condition.to_string(),
                transitions: recs.len(),
                episodes: episodes.len(),
                mean_reward,
                td_count: finite.len(),
                td_nonfinite: tds.len() - finite.len(),
                td: Quantiles::of(&finite),
                abs_td: Quantiles::of(&abs),
            }
        })
        .collect()
}

fn fmt_num(x: f64) -> String {
    format!("{x:.4}")
}

fn quantile_cells(q: &Option<Quantiles>) -> Vec<String> {
    match q {
        Some(q) => q.as_array().iter().map(|&x| fmt_num(x)).collect(),
        None => vec!["absent".to_string(); 6],
    }
}

impl fmt::Display for ConditionSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} / {}: {} transitions, {} episodes, mean reward {}",
            self.source_kind,
            self.condition,
            self.transitions,
            self.episodes,
            fmt_num(self.mean_reward)
        )?;
        let head = "p05 p25 p50 p75 p95 p99";
        writeln!(f, "  δ   ({head}, n={}): {}", self.td_count, quantile_cells(&self.td).join(" "))?;
        write!(f, "  |δ| ({head}, n={}): {}", self.td_count, quantile_cells(&self.abs_td).join(" "))?;
        if self.td_nonfinite > 0 {
            write!(f, "\n  {} non-finite δ left out", self.td_nonfinite)?;
        }
        Ok(())
    }
}

/// Renders an aligned text table with one row per [`ConditionSummary`]; quantile cells read
/// `absent` for groups without TD errors.
pub fn render_summary(rows: &[ConditionSummary]) -> String {
    let mut header: Vec<String> =
        ["source", "condition", "n", "episodes", "mean_r", "n_δ"].iter().map(|s| s.to_string()).collect();
    for p in ["p05", "p25", "p50", "p75", "p95", "p99"] {
        header.push(format!("δ_{p}"));
    }
    for p in ["p05", "p25", "p50", "p75", "p95", "p99"] {
        header.push(format!("|δ|_{p}"));
    }
    let mut table = vec![header];
    for r in rows {
        let mut row = vec![
            r.source_kind.clone(),
            r.condition.clone(),
            r.transitions.to_string(),
            r.episodes.to_string(),
            fmt_num(r.mean_reward),
            r.td_count.to_string(),
        ];
        row.extend(quantile_cells(&r.td));
        row.extend(quantile_cells(&r.abs_td));
        table.push(row);
    }
    render_table(&table)
}

fn render_table(table: &[Vec<String>]) -> String {
    let cols = table.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..cols)
        .map(|c| table.iter().filter_map(|row| row.get(c)).map(|s| s.chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in table {
        let cells: Vec<String> = row
            .iter()
            .enumerate()
            .map(|(c, s)| {
                let pad = widths[c] - s.chars().count();
                // Text columns left-aligned, numbers right-aligned.
                if c < 2 { format!("{s}{}", " ".repeat(pad)) } else { format!("{}{s}", " ".repeat(pad)) }
            })
            .collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
    }
    out
}

/// An episode that ran into the time limit repeating a short cycle of actions: one action over
/// and over (`hold`, a push into a wall), or two actions back and forth. Under a deterministic greedy policy such a tail is a
/// trap the episode never leaves: the state barely changes, so the argmax does not either.
#[derive(Debug, Clone, PartialEq)]
pub struct Trap {
    pub episode: u64,
    pub seed: u64,
    pub condition: String,
    /// First step of the repeating tail.
    pub from_step: u32,
    /// Steps in the tail (up to the time limit).
    pub steps: usize,
    /// The repeated actions: one name, or two for a back-and-forth.
    pub cycle: Vec<String>,
    /// At the last step, Q of the chosen action minus the best other action's Q: how close the
    /// policy was to leaving (absent without values).
    pub action_gap: Option<f64>,
}

/// Episodes that ended truncated (time limit, not terminated) whose last `min_steps` or more
/// actions repeat with period 1 or 2, in episode order.
pub fn traps(records: &[TransitionRecord], min_steps: usize) -> Vec<Trap> {
    let mut episodes: BTreeMap<u64, Vec<&TransitionRecord>> = BTreeMap::new();
    for r in records {
        episodes.entry(r.episode).or_default().push(r);
    }
    let min_steps = min_steps.max(2);
    let mut out = Vec::new();
    for (id, mut steps) in episodes {
        steps.sort_by_key(|r| r.step);
        let Some(last) = steps.last() else { continue };
        if !last.truncated || last.terminated {
            continue;
        }
        let labels: Vec<String> = steps.iter().map(|r| r.action_label()).collect();
        let names: Vec<&str> = labels.iter().map(String::as_str).collect();
        // Length of the longest suffix in which every action equals the one `period` before it.
        let tail = |period: usize| {
            let mut len = period.min(names.len());
            while len < names.len() && names[names.len() - 1 - len] == names[names.len() - 1 - len + period] {
                len += 1;
            }
            len
        };
        let (period, len) = match (tail(1), tail(2)) {
            (l1, _) if l1 >= min_steps => (1, l1),
            (_, l2) if l2 >= min_steps => (2, l2),
            _ => continue,
        };
        let from = names.len() - len;
        let action_gap = last.q_all.as_ref().and_then(|q| {
            let id = last.action_id? as usize;
            let chosen = *q.get(id)?;
            let other = q
                .iter()
                .enumerate()
                .filter(|&(a, _)| a != id)
                .map(|(_, &v)| v)
                .fold(f64::NEG_INFINITY, f64::max);
            other.is_finite().then_some(chosen - other)
        });
        out.push(Trap {
            episode: id,
            seed: last.seed,
            condition: last.condition.clone(),
            from_step: steps[from].step,
            steps: len,
            cycle: names[from..from + period].iter().map(|s| s.to_string()).collect(),
            action_gap,
        });
    }
    out
}

/// Per condition: trapped / truncated / all episodes, then one line per trap.
pub fn render_traps(records: &[TransitionRecord], traps: &[Trap]) -> String {
    let mut per: BTreeMap<&str, (usize, BTreeSet<u64>, BTreeSet<u64>)> = BTreeMap::new();
    for r in records {
        let e = per.entry(r.condition.as_str()).or_default();
        e.2.insert(r.episode);
        if r.truncated && !r.terminated {
            e.1.insert(r.episode);
        }
    }
    for t in traps {
        if let Some(e) = per.get_mut(t.condition.as_str()) {
            e.0 += 1;
        }
    }
    let mut table = vec![["condition", "episodes", "truncated", "trapped"].map(String::from).to_vec()];
    for (condition, (trapped, truncated, all)) in &per {
        table.push(vec![
            condition.to_string(),
            all.len().to_string(),
            truncated.len().to_string(),
            trapped.to_string(),
        ]);
    }
    let mut out = render_table(&table);
    for t in traps {
        let gap = t.action_gap.map(|g| format!(", action gap {g:.4}")).unwrap_or_default();
        out.push_str(&format!(
            "episode {} (seed {}, {}): {} from step {} for {} steps{gap}\n",
            t.episode,
            t.seed,
            t.condition,
            t.cycle.join(" ↔ "),
            t.from_step,
            t.steps
        ));
    }
    out
}

/// The `n` records with the largest |`td_error`|, largest first (records without a TD error are
/// left out; a NaN δ ranks above every number; ties keep file order).
pub fn worst(records: &[TransitionRecord], n: usize) -> Vec<&TransitionRecord> {
    let mut with_td: Vec<(f64, &TransitionRecord)> =
        records.iter().filter_map(|r| r.td_error.map(|d| (d.abs(), r))).collect();
    with_td.sort_by(|a, b| b.0.total_cmp(&a.0));
    with_td.into_iter().take(n).map(|(_, r)| r).collect()
}

/// The records of episode `id` in step order (ties keep file order).
pub fn episode(records: &[TransitionRecord], id: u64) -> Vec<&TransitionRecord> {
    let mut recs: Vec<&TransitionRecord> = records.iter().filter(|r| r.episode == id).collect();
    recs.sort_by_key(|r| r.step);
    recs
}

/// One episode of a log, in brief: what picking an episode to look at (the worst of a
/// condition, say) needs.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    /// Episode id.
    pub id: u64,
    /// Episode seed.
    pub seed: u64,
    /// Condition name.
    pub condition: String,
    /// Transitions logged.
    pub steps: usize,
    /// Undiscounted return: the logged rewards summed in step order.
    pub ret: f64,
}

/// Every episode of `records`, in order of first appearance.
pub fn episodes(records: &[TransitionRecord]) -> Vec<EpisodeSummary> {
    let mut order: Vec<u64> = Vec::new();
    let mut by_id: std::collections::BTreeMap<u64, Vec<&TransitionRecord>> =
        std::collections::BTreeMap::new();
    for r in records {
        by_id
            .entry(r.episode)
            .or_insert_with(|| {
                order.push(r.episode);
                Vec::new()
            })
            .push(r);
    }
    order
        .into_iter()
        .map(|id| {
            let mut recs = by_id.remove(&id).expect("every id was entered");
            recs.sort_by_key(|r| r.step);
            EpisodeSummary {
                id,
                seed: recs[0].seed,
                condition: recs[0].condition.clone(),
                steps: recs.len(),
                ret: recs.iter().map(|r| r.reward).sum(),
            }
        })
        .collect()
}

/// One record as pretty JSON, all fields, in declaration order.
pub fn render_record(record: &TransitionRecord) -> String {
    serde_json::to_string_pretty(record).expect("a TransitionRecord always serializes")
}

/// Records as pretty JSON blocks, each headed `#k  episode E step S`.
pub fn render_records(records: &[&TransitionRecord]) -> String {
    let mut out = String::new();
    for (k, r) in records.iter().enumerate() {
        let _ = writeln!(
            out,
            "#{}  episode {} step {}  |δ| {}",
            k + 1,
            r.episode,
            r.step,
            r.td_error.map(|d| fmt_num(d.abs())).unwrap_or_else(|| "absent".to_string())
        );
        out.push_str(&render_record(r));
        out.push('\n');
    }
    out
}

/// Default tolerance of [`verify`]: `|a − b| ≤ 1e-9 · (1 + max(|a|, |b|))`.
pub const VERIFY_TOLERANCE: f64 = 1e-9;

/// Whether `a` and `b` agree within `tol` (relative + absolute:
/// `|a − b| ≤ tol · (1 + max(|a|, |b|))`); equal infinities and two NaNs agree.
pub fn agrees(a: f64, b: f64, tol: f64) -> bool {
    if a == b || (a.is_nan() && b.is_nan()) {
        return true;
    }
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// A check [`verify`] runs on a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Check {
    /// `reward == Σ terms`.
    RewardSum,
    /// `gamma`, `online_q`, `next_value`, `bootstrap`, `target_y`, `td_error` are all present
    /// or all absent.
    ValuePresence,
    /// `bootstrap == gamma·(1 − terminated)·next_value`.
    Bootstrap,
    /// `target_y == reward + bootstrap`.
    TargetY,
    /// `td_error == target_y − online_q`.
    TdError,
    /// `online_q == q_all[action_id]` (discrete), `online_q == critic_q[0]` (continuous).
    OnlineQ,
    /// `greedy_action` is an argmax of `q_all` (ties accepted).
    GreedyAction,
}

impl Check {
    /// Stable snake_case name (`"reward_sum"`, `"bootstrap"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Check::RewardSum => "reward_sum",
            Check::ValuePresence => "value_presence",
            Check::Bootstrap => "bootstrap",
            Check::TargetY => "target_y",
            Check::TdError => "td_error",
            Check::OnlineQ => "online_q",
            Check::GreedyAction => "greedy_action",
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One failed check on one record.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyFailure {
    /// Index of the record in the slice given to [`verify`].
    pub index: usize,
    pub run: String,
    pub episode: u64,
    pub step: u32,
    pub check: Check,
    /// The stored value the check compared, if it is a number.
    pub stored: Option<f64>,
    /// The value recomputed from the record's other fields, if it is a number.
    pub recomputed: Option<f64>,
    /// What disagreed, in words.
    pub detail: String,
}

/// Result of [`verify`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VerifyReport {
    /// Records checked.
    pub records: usize,
    /// Records with values (any of the value fields present): these get the full set of checks;
    /// the others only [`Check::RewardSum`].
    pub with_values: usize,
    /// Individual checks run.
    pub checks_run: usize,
    pub tolerance: f64,
    /// Every failed check, in record order.
    pub failures: Vec<VerifyFailure>,
}

impl VerifyReport {
    /// No check failed.
    pub fn ok(&self) -> bool {
        self.failures.is_empty()
    }

    /// The distinct checks that failed on record `index`.
    pub fn failed_checks(&self, index: usize) -> BTreeSet<Check> {
        self.failures.iter().filter(|f| f.index == index).map(|f| f.check).collect()
    }
}

impl fmt::Display for VerifyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "verify: {} records ({} with values), {} checks, tolerance {:e}: ",
            self.records, self.with_values, self.checks_run, self.tolerance
        )?;
        if self.ok() {
            return write!(f, "all agree");
        }
        write!(f, "{} FAILED", self.failures.len())?;
        for x in &self.failures {
            let num = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:e}"));
            write!(
                f,
                "\n  #{} {} episode {} step {}: {} (stored {}, recomputed {}): {}",
                x.index,
                x.run,
                x.episode,
                x.step,
                x.check,
                num(x.stored),
                num(x.recomputed),
                x.detail
            )?;
        }
        Ok(())
    }
}

/// [`verify_with_tolerance`] at [`VERIFY_TOLERANCE`].
pub fn verify(records: &[TransitionRecord]) -> VerifyReport {
    verify_with_tolerance(records, VERIFY_TOLERANCE)
}

/// Recomputes, for each record and from its own fields, each equation of the TD target and
/// reports every record that disagrees beyond `tol` (see [`agrees`]) with the check that failed.
/// Each check is one equation over stored fields, so a tampered field fails the equations it
/// appears in: e.g. a changed `target_y` fails [`Check::TargetY`] and [`Check::TdError`], and
/// bootstrapping through a terminated transition fails [`Check::Bootstrap`].
/// Records without values (scripted, random policies) only get [`Check::RewardSum`].
pub fn verify_with_tolerance(records: &[TransitionRecord], tol: f64) -> VerifyReport {
    let mut report = VerifyReport { records: records.len(), tolerance: tol, ..VerifyReport::default() };
    for (index, r) in records.iter().enumerate() {
        let mut fail = |check: Check, stored: Option<f64>, recomputed: Option<f64>, detail: String| {
            report.failures.push(VerifyFailure {
                index,
                run: r.run.clone(),
                episode: r.episode,
                step: r.step,
                check,
                stored,
                recomputed,
                detail,
            });
        };
        let mut checks = 0;

        if let Some(terms) = &r.terms {
            checks += 1;
            let sum = terms.sum();
            if !agrees(r.reward, sum, tol) {
                fail(
                    Check::RewardSum,
                    Some(r.reward),
                    Some(sum),
                    format!("reward {} ≠ Σ terms {}", r.reward, sum),
                );
            }
        }

        let core = [
            ("gamma", r.gamma),
            ("online_q", r.online_q),
            ("next_value", r.next_value),
            ("bootstrap", r.bootstrap),
            ("target_y", r.target_y),
            ("td_error", r.td_error),
        ];
        let has_values = core.iter().any(|(_, v)| v.is_some())
            || r.q_all.is_some()
            || r.critic_q.is_some()
            || r.greedy_action.is_some()
            || r.bootstrap_action.is_some()
            || r.bootstrap_source.is_some();
        if has_values {
            report.with_values += 1;
            checks += 1;
            let missing: Vec<&str> = core.iter().filter(|(_, v)| v.is_none()).map(|(n, _)| *n).collect();
            if !missing.is_empty() {
                fail(
                    Check::ValuePresence,
                    None,
                    None,
                    format!("value fields absent: {}", missing.join(", ")),
                );
            }
            if let (Some(gamma), Some(next_value), Some(bootstrap)) = (r.gamma, r.next_value, r.bootstrap) {
                checks += 1;
                let continues = if r.terminated { 0.0 } else { 1.0 };
                let expected = gamma * continues * next_value;
                if !agrees(bootstrap, expected, tol) {
                    let detail = if r.terminated {
                        format!(
                            "terminated, so the bootstrap must be 0, but it is {bootstrap} \
                             (bootstraps through the terminal state)"
                        )
                    } else {
                        format!("bootstrap {bootstrap} ≠ γ·B = {gamma}·{next_value} = {expected}")
                    };
                    fail(Check::Bootstrap, Some(bootstrap), Some(expected), detail);
                }
            }
            if let (Some(bootstrap), Some(target_y)) = (r.bootstrap, r.target_y) {
                checks += 1;
                let expected = r.reward + bootstrap;
                if !agrees(target_y, expected, tol) {
                    fail(
                        Check::TargetY,
                        Some(target_y),
                        Some(expected),
                        format!(
                            "target_y {target_y} ≠ reward + bootstrap = {} + {bootstrap} = {expected}",
                            r.reward
                        ),
                    );
                }
            }
            if let (Some(target_y), Some(online_q), Some(td)) = (r.target_y, r.online_q, r.td_error) {
                checks += 1;
                let expected = target_y - online_q;
                if !agrees(td, expected, tol) {
                    fail(
                        Check::TdError,
                        Some(td),
                        Some(expected),
                        format!("td_error {td} ≠ target_y − online_q = {target_y} − {online_q} = {expected}"),
                    );
                }
            }
            if let (Some(critics), Some(online_q)) = (&r.critic_q, r.online_q) {
                checks += 1;
                match critics.first() {
                    Some(&q1) if agrees(online_q, q1, tol) => {}
                    first => fail(
                        Check::OnlineQ,
                        Some(online_q),
                        first.copied(),
                        format!("online_q {online_q} ≠ critic_q[0] = {first:?}"),
                    ),
                }
            }
            if let Some(q_all) = &r.q_all {
                if let Some(online_q) = r.online_q {
                    checks += 1;
                    match r.action_id.and_then(|a| q_all.get(a as usize)) {
                        Some(&qa) if agrees(online_q, qa, tol) => {}
                        Some(&qa) => fail(
                            Check::OnlineQ,
                            Some(online_q),
                            Some(qa),
                            format!("online_q {online_q} ≠ q_all[{}] = {qa}", r.action_label()),
                        ),
                        None => fail(
                            Check::OnlineQ,
                            Some(online_q),
                            None,
                            format!(
                                "action_id {:?} missing or out of range for q_all of length {}",
                                r.action_id,
                                q_all.len()
                            ),
                        ),
                    }
                }
                if let Some(greedy) = r.greedy_action {
                    checks += 1;
                    let max = q_all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let argmax = q_all.iter().position(|&q| q == max).map(|a| a as f64);
                    match q_all.get(greedy as usize) {
                        Some(&qg) if qg == max || agrees(qg, max, tol) => {}
                        Some(&qg) => fail(
                            Check::GreedyAction,
                            Some(f64::from(greedy)),
                            argmax,
                            format!("greedy_action {greedy} has Q {qg} but max Q_online(s, ·) is {max}"),
                        ),
                        None => fail(
                            Check::GreedyAction,
                            Some(f64::from(greedy)),
                            argmax,
                            format!(
                                "greedy_action {greedy} out of range for q_all of length {}",
                                q_all.len()
                            ),
                        ),
                    }
                }
            }
        }
        report.checks_run += checks;
    }
    report
}
