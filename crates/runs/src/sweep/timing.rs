//! A local sweep's wall time against its floor (Σ cells' CPU time ÷ cores), and where each
//! cell's CPU time comes from: the kernel's account of the reaped child (`wait4`'s rusage), taken
//! in the same call that reaps it, so no read can race the child's exit (reading `/proc/PID/stat`
//! before reaping did: a child that exited between the read and the reap was counted unfinished).

use std::path::{Path, PathBuf};

/// File name of a sweep's timing report, in its output directory.
pub const TIMING_FILE: &str = "timing.json";

/// Where a cell's work figure came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WorkSource {
    /// User + system CPU seconds of the cell's process and the children it reaped: the rusage
    /// `wait4` returned when it was reaped.
    CpuTime,
    /// No rusage (not a Unix): the cell's wall time × the product threads it was given (an
    /// upper bound: the physics and the rest of a step run on one thread).
    WallTimesThreads,
}

/// One cell of a [`SweepTiming`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CellTiming {
    /// Cell index in grid order.
    pub index: usize,
    /// Its variant.
    pub variant: String,
    /// Its seed.
    pub seed: u64,
    /// Seconds from its process's start to its exit.
    pub wall_s: f64,
    /// Its work in core-seconds (see `source`).
    pub work_s: f64,
    /// How `work_s` was measured.
    pub source: WorkSource,
}

/// A local sweep run's wall time against the least time its cells' work needs on this machine.
///
/// - `wall_s`: seconds from the first cell's start to the last cell's exit, in this invocation
///   (cells finished by an earlier invocation are not counted; merging the table is not counted).
/// - `work_s`: the sum over the cells run of each cell's work: its process's CPU time (user +
///   system, of all its threads and of the children it reaped), the seconds of a core it kept busy;
///   where the platform gives no rusage, its wall × its product threads instead (see [`WorkSource`]).
/// - `floor_s = work_s ÷ cores`: the wall time if the cores were busy with cells' work all the
///   time and nothing else ran; `wall_over_floor = wall_s ÷ floor_s` (1.0 is the floor; a
///   machine shared with other jobs, idle cores at the tail, or cells waiting for the pool raise it).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SweepTiming {
    /// What the fields mean (the definition above, in one line, for a reader of the file).
    pub definition: &'static str,
    /// Cells run in this invocation.
    pub cells_run: usize,
    /// Cells run at once.
    pub jobs: usize,
    /// Cores of this machine (available to this process).
    pub cores: usize,
    /// Wall seconds of the cells' run.
    pub wall_s: f64,
    /// Sum of the cells' work, core-seconds.
    pub work_s: f64,
    /// `work_s ÷ cores`.
    pub floor_s: f64,
    /// `wall_s ÷ floor_s` (`None` when no work was measured).
    pub wall_over_floor: Option<f64>,
    /// Per cell, in the order they finished.
    pub cells: Vec<CellTiming>,
}

const TIMING_DEFINITION: &str = "wall_s: first cell start to last cell exit in this invocation; \
work_s: sum over the cells run of each cell process's CPU time (user + system, all threads and reaped \
children, from wait4's rusage; wall x product threads where the platform gives none); floor_s = work_s / cores; \
wall_over_floor = wall_s / floor_s";

impl SweepTiming {
    /// The totals of `cells` run in `wall_s` on `cores` cores, `jobs` at a time.
    pub fn new(wall_s: f64, jobs: usize, cores: usize, cells: Vec<CellTiming>) -> Self {
        let work_s: f64 = cells.iter().map(|c| c.work_s).sum();
        let floor_s = work_s / cores.max(1) as f64;
        Self {
            definition: TIMING_DEFINITION,
            cells_run: cells.len(),
            jobs,
            cores,
            wall_s,
            work_s,
            floor_s,
            wall_over_floor: (floor_s > 0.0).then(|| wall_s / floor_s),
            cells,
        }
    }

    /// Where a sweep with output directory `out` writes its timing: `OUT/timing.json`.
    pub fn file_in(out: &Path) -> PathBuf {
        out.join(TIMING_FILE)
    }

    /// [`SweepTiming::file_in`], for a front end holding the value.
    pub fn written_to(&self, out: &Path) -> PathBuf {
        Self::file_in(out)
    }

    /// One line for the terminal.
    pub fn summary(&self) -> String {
        let ratio = self.wall_over_floor.map_or("n/a".to_string(), |r| format!("{r:.2}"));
        let estimated = self.cells.iter().filter(|c| c.source == WorkSource::WallTimesThreads).count();
        let note =
            if estimated > 0 { format!(" ({estimated} cell(s) as wall × threads)") } else { String::new() };
        format!(
            "{} cells in {:.1} s wall, {} at a time; work {:.1} core-s (Σ cells' CPU time{note}) ÷ {} cores = floor {:.1} s; wall = {ratio} × floor",
            self.cells_run, self.wall_s, self.jobs, self.work_s, self.cores, self.floor_s
        )
    }
}

/// A cell process that has exited, reaped: how it ended and the CPU time it used.
#[derive(Debug)]
pub(super) struct Reaped {
    /// Its exit status.
    pub status: std::process::ExitStatus,
    /// User + system seconds of its threads and of the children it reaped (`None`: the platform
    /// gives no rusage).
    pub cpu_s: Option<f64>,
}

/// Reaps `child` if it has exited (`Ok(None)` while it runs), taking its rusage in the same
/// `wait4` call. After `Some`, `child` must not be waited for again: it is gone.
#[cfg(unix)]
pub(super) fn try_reap(child: &mut std::process::Child) -> std::io::Result<Option<Reaped>> {
    use std::os::unix::process::ExitStatusExt;
    let pid = libc::pid_t::try_from(child.id()).map_err(std::io::Error::other)?;
    let mut status: libc::c_int = 0;
    // SAFETY: an all-zero rusage is a valid value of this plain C struct.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: both pointers are to live locals of the right types; `pid` is our own child,
        // which std has not reaped (it reaps only in its wait/try_wait, never called on it).
        let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        match r {
            0 => return Ok(None),
            r if r == pid => break,
            _ => {
                let e = std::io::Error::last_os_error();
                if e.kind() != std::io::ErrorKind::Interrupted {
                    return Err(e);
                }
            }
        }
    }
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Ok(Some(Reaped {
        status: std::process::ExitStatus::from_raw(status),
        cpu_s: Some(seconds(usage.ru_utime) + seconds(usage.ru_stime)),
    }))
}

/// Without `wait4`: reaped by std, no CPU time.
#[cfg(not(unix))]
pub(super) fn try_reap(child: &mut std::process::Child) -> std::io::Result<Option<Reaped>> {
    Ok(child.try_wait()?.map(|status| Reaped { status, cpu_s: None }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    /// A busy child's CPU time comes with its reaping; once reaped it is gone (a second reap is
    /// an error, not a figure of some other process).
    #[test]
    fn a_busy_child_s_cpu_time_comes_with_its_reaping() {
        let mut child = Command::new("sh")
            .args(["-c", "i=0; while [ $i -lt 300000 ]; do i=$((i+1)); done; exit 3"])
            .spawn()
            .expect("sh");
        let started = std::time::Instant::now();
        let (reaped, wall) = loop {
            if let Some(r) = try_reap(&mut child).expect("wait4") {
                break (r, started.elapsed().as_secs_f64());
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        assert_eq!(reaped.status.code(), Some(3), "the exit status is the child's");
        let secs = reaped.cpu_s.expect("rusage on Unix");
        assert!(secs >= 0.05 && secs <= wall + 0.02, "cpu {secs} s, wall {wall} s");
        assert!(try_reap(&mut child).is_err(), "reaped: no such child any more");
    }

    #[test]
    fn the_floor_is_the_cells_work_over_the_cores() {
        let cell = |index, work_s, source| CellTiming {
            index,
            variant: "v".into(),
            seed: index as u64,
            wall_s: 10.0,
            work_s,
            source,
        };
        let t = SweepTiming::new(
            12.0,
            2,
            2,
            vec![cell(0, 9.0, WorkSource::CpuTime), cell(1, 11.0, WorkSource::WallTimesThreads)],
        );
        assert_eq!((t.work_s, t.floor_s, t.wall_over_floor), (20.0, 10.0, Some(1.2)));
        assert!(
            t.summary().contains("wall = 1.20 × floor")
                && t.summary().contains("1 cell(s) as wall × threads")
        );
        assert_eq!(SweepTiming::new(1.0, 1, 2, vec![]).wall_over_floor, None);
    }
}
