//! Scale-out on a real Slurm cluster: bring up a one-node cluster from Debian's packages
//! (scripts/slurm-cluster.sh), submit the smoke sweep as a job array, wait, merge, and check the
//! table equals the one from a local run of the same sweep. Every daemon started is stopped.
//!
//! Needs root and the slurm packages (`./dev test` installs them when run as root). Without
//! them the test fails, unless PUSHBENCH_SKIP_SLURM=1 opts out (then the skip is listed in
//! `./dev test`'s summary).

mod common;
mod tables;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

struct Cluster {
    base: PathBuf,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(root().join("scripts/slurm-cluster.sh")).arg("down").arg(&self.base).status();
    }
}

fn sweep(out: &Path, extra: &[&str], slurm_conf: Option<&Path>) -> std::process::Output {
    sweep_file(Path::new("sweeps/smoke.toml"), out, extra, slurm_conf)
}

fn sweep_file(file: &Path, out: &Path, extra: &[&str], slurm_conf: Option<&Path>) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pushbench"));
    c.current_dir(root()).arg("sweep").arg(file).arg("--out").arg(out).args(extra);
    if let Some(conf) = slurm_conf {
        c.env("SLURM_CONF", conf);
    }
    c.output().unwrap()
}

#[test]
fn slurm_job_array_gives_the_same_table_as_a_local_run() {
    let is_root = Command::new("id").arg("-u").output().map(|o| o.stdout.starts_with(b"0")).unwrap_or(false);
    let have = Command::new("sh")
        .args(["-c", "command -v slurmctld && command -v sbatch && command -v munged"])
        .output();
    if !is_root || !have.map(|o| o.status.success()).unwrap_or(false) {
        common::cannot_run(
            "slurm_sweep",
            "PUSHBENCH_SKIP_SLURM",
            &format!(
                "needs root and Slurm's packages (root: {is_root}); ./dev test as root installs them (scripts/slurm-cluster.sh install)"
            ),
        );
        return;
    }
    let tmp = std::env::temp_dir().join(format!("pushbench-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let cluster = Cluster { base: tmp.join("cluster") };
    let up =
        Command::new(root().join("scripts/slurm-cluster.sh")).arg("up").arg(&cluster.base).output().unwrap();
    assert!(up.status.success(), "cluster up failed: {}", String::from_utf8_lossy(&up.stderr));
    let conf = cluster.base.join("etc/slurm.conf");

    let on_slurm = tmp.join("slurm-sweep");
    let o = sweep(&on_slurm, &["--slurm"], Some(&conf));
    assert!(o.status.success(), "submit: {}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("submitted job array"));

    // Wait until every cell reports complete (4 cells of the smoke sweep).
    let t0 = Instant::now();
    loop {
        let done = glob_cells(&on_slurm)
            .iter()
            .filter(|c| std::fs::read_to_string(c).unwrap_or_default().contains("\"complete\""))
            .count();
        if done == 4 {
            break;
        }
        if t0.elapsed() > Duration::from_secs(240) {
            let logs = std::fs::read_dir(on_slurm.join("slurm")).map(|d| d.count()).unwrap_or(0);
            panic!(
                "only {done} of 4 cells finished on Slurm in 240 s ({logs} files in slurm/); see {}",
                cluster.base.join("log").display()
            );
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    // The same command again merges.
    let o = sweep(&on_slurm, &["--slurm"], Some(&conf));
    assert!(o.status.success(), "merge: {}", String::from_utf8_lossy(&o.stderr));
    let job = std::fs::read_to_string(on_slurm.join("slurm/job.txt")).unwrap();
    assert!(!job.trim().is_empty());

    // The grid edited after the array ran: merging refuses, naming the cell and the key, and
    // submits nothing; a Slurm task of the edited grid refuses to reuse the cell too.
    let edited = tmp.join("smoke-edited.toml");
    let text = std::fs::read_to_string(root().join("sweeps/smoke.toml")).unwrap();
    let text = text.replace("{ double_q = true }", "{ double_q = true, gamma = 0.95 }");
    assert!(text.contains("gamma = 0.95"));
    std::fs::write(&edited, text).unwrap();
    let o = sweep_file(&edited, &on_slurm, &["--slurm"], Some(&conf));
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!o.status.success(), "a stale cell was merged: {err}");
    assert!(
        err.contains("double-on/seed-0") && err.contains("gamma: 0.98 in the cell, 0.95 in the grid"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(on_slurm.join("slurm/job.txt")).unwrap(), job, "nothing submitted");
    let o = Command::new(env!("CARGO_BIN_EXE_pushbench"))
        .current_dir(root())
        .arg("sweep-cell")
        .arg(&edited)
        .arg("--out")
        .arg(&on_slurm)
        .env("SLURM_ARRAY_TASK_ID", "2")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!o.status.success() && err.contains("gamma: 0.98 in the cell, 0.95 in the grid"), "{err}");

    let local = tmp.join("local-sweep");
    let o = sweep(&local, &["--jobs", "2"], None);
    assert!(o.status.success(), "local: {}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (tables::result_rows(&on_slurm), tables::result_rows(&local));
    assert!(a.len() >= 4, "{a:?}");
    assert_eq!(a, b, "the Slurm table and the local table differ");
    // And the cells are byte-identical where it matters.
    for cell in ["double-off/seed-0", "double-on/seed-1"] {
        let f = format!("cells/{cell}/checkpoints/step-000002000.safetensors");
        assert_eq!(std::fs::read(on_slurm.join(&f)).unwrap(), std::fs::read(local.join(&f)).unwrap(), "{f}");
    }
    // Tear down and check that every daemon we started is gone.
    let pids: Vec<u32> = std::fs::read_to_string(cluster.base.join("daemons.pids"))
        .unwrap()
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect();
    assert_eq!(pids.len(), 3, "munged, slurmctld, slurmd");
    drop(cluster);
    for pid in pids {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        assert!(
            status.is_empty() || status.contains("State:\tZ"),
            "daemon {pid} still running after teardown"
        );
    }
}

fn glob_cells(out: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    if let Ok(variants) = std::fs::read_dir(out.join("cells")) {
        for var in variants.flatten() {
            if let Ok(seeds) = std::fs::read_dir(var.path()) {
                for s in seeds.flatten() {
                    v.push(s.path().join("cell.json"));
                }
            }
        }
    }
    v
}
