//! TensorBoard event files beside a run's logs, so `tensorboard --logdir runs` (and
//! `wandb sync`) show training curves while a run or a sweep goes on.
//!
//! `RUN/tensorboard/events.out.tfevents.SECS.pushbench` holds every numeric value of
//! `metrics.jsonl` and `timing.jsonl` under the same name at the line's `global_step`
//! ([`scalars_of`], the one conversion). The JSON logs are the record; the event file is
//! derived from them, which is what makes resuming simple and exact: on opening, the file is
//! cut back to its intact records at steps the (already truncated) logs still hold, and every
//! scalar the logs hold that the file does not — a crash between the two writes, a session
//! run with `--no-tensorboard` — is written from the logs before training goes on. No
//! `(tag, step)` is ever written twice.
//!
//! `pushbench eval` writes its per-condition figures ([`write_eval`]) into `OUT/tensorboard/`
//! at the checkpoint's step, one file replaced whole on every evaluation: an event file of its
//! own directory, so a TensorBoard that follows the training file never skips past it.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use tfevents::{Event, EventWriter, Scalar};

use crate::RunsError;
use crate::error::io;

/// The folder of event files in a run directory (and in an evaluation's output).
pub const TENSORBOARD_DIR: &str = "tensorboard";

/// The suffix of the event files training writes (TensorBoard reads any name holding
/// `tfevents`).
const TRAIN_SUFFIX: &str = ".pushbench";
/// The suffix of an evaluation's event file.
const EVAL_SUFFIX: &str = ".pushbench-eval";

/// The scalars of one log line: every numeric value but `global_step`, under its own key, at
/// `global_step`, as float32 (TensorBoard's `simple_value`); `None` for a line without a
/// step. Non-numeric and `null` values are left out.
pub fn scalars_of(line: &serde_json::Value) -> Option<(i64, Vec<Scalar>)> {
    let obj = line.as_object()?;
    let step = obj.get("global_step")?.as_i64()?;
    let scalars = obj
        .iter()
        .filter(|(k, _)| k.as_str() != "global_step")
        .filter_map(|(k, v)| Some(Scalar { tag: k.clone(), value: v.as_f64()? as f32 }))
        .collect();
    Some((step, scalars))
}

/// The training event file of a run, open for appending.
#[derive(Debug)]
pub(crate) struct TrainBoard {
    writer: EventWriter,
}

impl TrainBoard {
    /// Opens (or creates) `dir/tensorboard/` for a run whose `metrics.jsonl` and
    /// `timing.jsonl` already hold exactly what the run keeps (a resumed run's are cut back to
    /// its saved state first): the file keeps its intact records at steps the logs hold, and
    /// gets every scalar of the logs it lacks.
    pub(crate) fn open(dir: &Path) -> Result<Self, RunsError> {
        let lines = log_lines(dir)?;
        let board = dir.join(TENSORBOARD_DIR);
        std::fs::create_dir_all(&board).map_err(io("creating", &board))?;
        let last_step = lines.iter().map(|(step, _)| *step).max();
        let (mut writer, held) = match existing(&board)? {
            Some(path) => {
                let bytes = std::fs::read(&path).map_err(io("reading", &path))?;
                let prefix = tfevents::read_prefix(&path, &bytes);
                // Kept: the version record, then records up to the first at a step the logs
                // no longer hold (written after the saved state) or the first damaged one.
                let mut keep_end = 0;
                let mut held = HashSet::new();
                for (i, (at, event)) in prefix.records.iter().enumerate() {
                    let is_version = i == 0 && event.file_version.is_some();
                    if i == 0 && !is_version {
                        break;
                    }
                    if !is_version && last_step.is_none_or(|last| event.step > last) {
                        keep_end = *at;
                        break;
                    }
                    keep_end = prefix.records.get(i + 1).map_or(prefix.end, |(next, _)| *next);
                    held.extend(event.scalars.iter().map(|s| (s.tag.clone(), event.step)));
                }
                if keep_end == 0 {
                    // Not even the version record is intact: start the file over.
                    std::fs::remove_file(&path).map_err(io("removing", &path))?;
                    (EventWriter::create(&path, tfevents::wall_time_now())?, HashSet::new())
                } else {
                    (EventWriter::append(&path, keep_end)?, held)
                }
            }
            None => {
                let secs = tfevents::wall_time_now() as u64;
                let path = board.join(format!("events.out.tfevents.{secs:010}{TRAIN_SUFFIX}"));
                (EventWriter::create(&path, tfevents::wall_time_now())?, HashSet::new())
            }
        };
        for (step, scalars) in lines {
            let missing: Vec<Scalar> =
                scalars.into_iter().filter(|s| !held.contains(&(s.tag.clone(), step))).collect();
            if !missing.is_empty() {
                writer.write(&event(step, missing))?;
            }
        }
        Ok(Self { writer })
    }

    /// Appends the scalars of a log line just written.
    pub(crate) fn line(&mut self, line: &serde_json::Value) -> Result<(), RunsError> {
        if let Some((step, scalars)) = scalars_of(line).filter(|(_, s)| !s.is_empty()) {
            self.writer.write(&event(step, scalars))?;
        }
        Ok(())
    }

    /// Flushes the file to the disk (before the run's state is saved).
    pub(crate) fn sync(&mut self) -> Result<(), RunsError> {
        Ok(self.writer.sync()?)
    }
}

fn event(step: i64, scalars: Vec<Scalar>) -> Event {
    Event { wall_time: tfevents::wall_time_now(), step, file_version: None, scalars }
}

/// The training event file in `board`, if there is one (the first by name).
fn existing(board: &Path) -> Result<Option<PathBuf>, RunsError> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(board)
        .map_err(io("listing", board))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("events.out.tfevents.") && n.ends_with(TRAIN_SUFFIX))
        })
        .collect();
    found.sort();
    Ok(found.into_iter().next())
}

/// The lines of `metrics.jsonl` then `timing.jsonl` in `dir`, as scalars (a missing log is
/// empty; a line that does not parse is an error naming the file and line).
fn log_lines(dir: &Path) -> Result<Vec<(i64, Vec<Scalar>)>, RunsError> {
    let mut out = Vec::new();
    for name in [rundir::METRICS_FILE, rundir::TIMING_FILE] {
        let path = dir.join(name);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(io("reading", &path)(e)),
        };
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let value: serde_json::Value = serde_json::from_str(line).map_err(|e| RunsError::LogLine {
                path: path.clone(),
                line: i + 1,
                message: e.to_string(),
            })?;
            out.extend(scalars_of(&value));
        }
    }
    Ok(out)
}

/// The scalars of an evaluation: per condition `panel/CONDITION/NAME` (success rate, return,
/// length, collisions, force spikes, each reward term, and the value figures a policy with
/// values has), at `step`.
pub fn eval_scalars(report: &eval::EvalReport) -> Vec<Scalar> {
    let mut out = Vec::new();
    for c in &report.conditions {
        let mut push = |name: &str, v: Option<f64>| {
            if let Some(v) = v {
                out.push(Scalar { tag: format!("panel/{}/{name}", c.condition), value: v as f32 });
            }
        };
        push("success_rate", Some(c.success_rate));
        push("return_mean", Some(c.return_mean));
        push("mean_length", Some(c.mean_length));
        push("collisions_per_episode", Some(c.collisions_per_episode));
        push("force_spikes_per_episode", Some(c.force_spikes_per_episode));
        for (term, v) in &c.reward_terms {
            push(&format!("reward_terms/{term}"), Some(*v));
        }
        push("value_bias", c.value_bias);
        push("mean_max_q", c.mean_max_q);
        push("value_std", c.value_std);
        push("return_within_std", c.return_within_std);
        for (q, v) in c.abs_td_error_quantiles.iter().flatten() {
            push(&format!("abs_td_error_{q}"), Some(*v));
        }
    }
    out
}

/// The step an evaluation's scalars are shown at: its checkpoint's (provenance
/// `checkpoint_step`), 0 for a built-in policy.
pub fn eval_step(report: &eval::EvalReport) -> i64 {
    report.provenance.get("checkpoint_step").and_then(|s| s.parse().ok()).unwrap_or(0)
}

/// Writes `report`'s [`eval_scalars`] at [`eval_step`] as `out/tensorboard/`'s one event
/// file, replacing what an earlier evaluation wrote there; returns the file. An incomplete
/// report writes nothing (`None`): its figures are not the panel's.
pub fn write_eval(report: &eval::EvalReport, out: &Path) -> Result<Option<PathBuf>, RunsError> {
    if !report.complete {
        return Ok(None);
    }
    let board = out.join(TENSORBOARD_DIR);
    std::fs::create_dir_all(&board).map_err(io("creating", &board))?;
    let now = tfevents::wall_time_now();
    let path = board.join(format!("events.out.tfevents.{:010}{EVAL_SUFFIX}", now as u64));
    let version =
        Event { wall_time: now, step: 0, file_version: Some(tfevents::FILE_VERSION.into()), scalars: vec![] };
    let scalars =
        Event { wall_time: now, step: eval_step(report), file_version: None, scalars: eval_scalars(report) };
    let mut bytes = tfevents::frame_record(&version.encode());
    bytes.extend(tfevents::frame_record(&scalars.encode()));
    rundir::write_atomic(&path, &bytes)?;
    for entry in std::fs::read_dir(&board).map_err(io("listing", &board))?.filter_map(Result::ok) {
        let p = entry.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if p != path && name.starts_with("events.out.tfevents.") && name.ends_with(EVAL_SUFFIX) {
            std::fs::remove_file(&p).map_err(io("removing an earlier evaluation's", &p))?;
        }
    }
    Ok(Some(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalars(path: &Path) -> Vec<(String, i64, f32)> {
        let (events, _) = tfevents::read_events(path).unwrap();
        assert_eq!(events[0].file_version.as_deref(), Some(tfevents::FILE_VERSION));
        events[1..].iter().flat_map(|e| e.scalars.iter().map(|s| (s.tag.clone(), e.step, s.value))).collect()
    }

    #[test]
    fn opening_cuts_back_to_the_logs_and_completes_from_them() {
        let dir = std::env::temp_dir().join(format!("pushbench-tb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join(TENSORBOARD_DIR)).unwrap();
        std::fs::write(
            dir.join(rundir::METRICS_FILE),
            "{\"global_step\":100,\"losses/td_loss\":0.5,\"charts/episodic_length\":null}\n{\"global_step\":200,\"losses/td_loss\":0.25,\"eval/success_rate\":1.0}\n",
        )
        .unwrap();
        std::fs::write(dir.join(rundir::TIMING_FILE), "{\"global_step\":100,\"charts/SPS\":900.0}\n")
            .unwrap();
        // What a crashed session left: step 100 whole, step 200 in part, step 300 (past the
        // saved state, cut from the logs), then half a record.
        let path = dir.join(TENSORBOARD_DIR).join("events.out.tfevents.0000000001.pushbench");
        let mut w = EventWriter::create(&path, 1.0).unwrap();
        let at = |step, tags: &[(&str, f32)]| {
            event(step, tags.iter().map(|(t, v)| Scalar { tag: t.to_string(), value: *v }).collect())
        };
        w.write(&at(100, &[("losses/td_loss", 0.5), ("charts/SPS", 800.0)])).unwrap();
        w.write(&at(200, &[("losses/td_loss", 0.25)])).unwrap();
        w.write(&at(300, &[("losses/td_loss", 0.125)])).unwrap();
        drop(w);
        let mut bytes = std::fs::read(&path).unwrap();
        let half = tfevents::frame_record(&at(400, &[("x", 1.0)]).encode());
        bytes.extend_from_slice(&half[..half.len() / 2]);
        std::fs::write(&path, bytes).unwrap();

        let mut board = TrainBoard::open(&dir).unwrap();
        board.line(&serde_json::json!({"global_step": 300, "losses/td_loss": 0.0625})).unwrap();
        drop(board);
        let got = scalars(&path);
        assert_eq!(
            got,
            vec![
                ("losses/td_loss".to_string(), 100, 0.5),
                ("charts/SPS".to_string(), 100, 800.0), // kept: the file's own, at a step the logs hold
                ("losses/td_loss".to_string(), 200, 0.25),
                ("eval/success_rate".to_string(), 200, 1.0), // completed from the logs
                ("losses/td_loss".to_string(), 300, 0.0625), // the resumed run's, once
            ]
        );
        // Opened again when the logs hold the same (the driver writes a line there first):
        // nothing changes; when they were cut back to step 200, neither is step 300 kept.
        let metrics = dir.join(rundir::METRICS_FILE);
        let held = std::fs::read_to_string(&metrics).unwrap();
        std::fs::write(&metrics, format!("{held}{{\"global_step\":300,\"losses/td_loss\":0.0625}}\n"))
            .unwrap();
        drop(TrainBoard::open(&dir).unwrap());
        assert_eq!(scalars(&path), got);
        std::fs::write(&metrics, held).unwrap();
        drop(TrainBoard::open(&dir).unwrap());
        assert_eq!(scalars(&path), got[..4]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
