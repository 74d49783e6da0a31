//! `pushbench`: the command line. Thin by design: it parses, wires the library crates together,
//! draws progress and turns typed errors into messages with context.

mod auditcmd;
mod bench;
mod contact;
mod evalcmd;
mod export;
mod overlay;
mod progress;
mod reportcmd;
mod rollout;
mod sweep;
mod train;
mod video;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Result;
use clap::{Parser, Subcommand};
use runs::gemm_threads::{self, Workload};

#[derive(Parser, Debug)]
#[command(
    name = "pushbench",
    version,
    about = "Value-based RL benchmark harness on MuJoCo push-v1",
    long_about = "Value-based RL benchmark harness on MuJoCo push-v1.\n\n\
        The task is defined in docs/push-v1.md; every result carries the spec version, \
        the MuJoCo version and the seeds that produced it."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The README's main job: train DQN (300k steps), evaluate it and the scripted policy on
    /// the published panel, print the tables. Re-running resumes or re-evaluates.
    Demo(DemoArgs),
    /// Play episodes from seeds or an explicit state; print every step as a JSON line.
    ///
    /// Examples:
    ///   pushbench rollout --seeds 3 --actions 3,3,1,0
    ///   pushbench rollout --policy scripted --seeds 1000..1050 --summary
    #[command(verbatim_doc_comment)]
    Rollout(rollout::RolloutArgs),
    /// Train DQN, DDPG, TD3 or SAC (the config's `algorithm`) on push-v1 into a run directory
    /// (resumable with --resume).
    ///
    /// Examples:
    ///   pushbench train --config configs/dqn.toml --seed 0 --out runs/dqn-s0
    ///   pushbench train --config configs/td3.toml --seed 0 --out runs/td3-s0   (planar-box)
    #[command(verbatim_doc_comment)]
    Train(train::TrainArgs),
    /// Evaluate a checkpoint (DQN, or a DDPG/TD3/SAC deterministic actor) or --policy
    /// scripted|random on a panel in one greedy pass.
    ///
    /// Example:
    ///   pushbench eval --checkpoint runs/dqn-s0 --panel panels/default.toml --out runs/dqn-s0/eval
    #[command(verbatim_doc_comment)]
    Eval(evalcmd::EvalArgs),
    /// Inspect an audit log: summary per condition, --worst N, --episode ID, --verify.
    ///
    /// Examples:
    ///   pushbench audit runs/dqn-s0/eval/audit.mcap
    ///   pushbench audit runs/dqn-s0/eval/audit.mcap --worst 5
    ///   pushbench audit runs/dqn-s0/eval/audit.mcap --traps
    ///   pushbench audit runs/dqn-s0/eval/audit.mcap --verify
    #[command(verbatim_doc_comment)]
    Audit(auditcmd::AuditArgs),
    /// Run an ablation grid: train and evaluate every (variant, seed) cell, then the table.
    ///
    /// Locally, cells run as child processes (--jobs at once; default: cores). Re-running skips
    /// finished cells and resumes interrupted ones; a failed cell is recorded and the rest go on.
    /// With --slurm, unfinished cells are submitted as one job array; the same command run again
    /// after the array finished merges.
    ///
    /// Examples:
    ///   pushbench sweep sweeps/stabilizers.toml --out sweeps/out/stabilizers
    ///   pushbench sweep sweeps/stabilizers.toml --out /shared/stab --slurm --sbatch-arg=--time=2:00:00
    #[command(verbatim_doc_comment)]
    Sweep(sweep::SweepArgs),
    /// Run one sweep cell in this process (what `sweep` and Slurm array tasks call).
    SweepCell(sweep::SweepCellArgs),
    /// Build the benchmark table (Markdown, CSV, JSON) and SVG plots from run directories.
    ///
    /// Example:
    ///   pushbench report sweeps/out/stabilizers/cells --out report/ --baseline replay-on_target-hard_double-off
    #[command(verbatim_doc_comment)]
    Report(reportcmd::ReportArgs),
    /// Re-render one episode of an evaluation's audit log as an MP4 (or one frame as a PNG):
    /// replayed from its seed, condition and logged actions, every step's obs_hash checked
    /// against the log (a mismatch is refused, naming the step), with the text overlay and the
    /// perceived-pose ghost.
    ///
    /// Examples:
    ///   pushbench video runs/dqn-s0/eval/audit.mcap --episode 12
    ///   pushbench video runs/dqn-s0/eval/audit.mcap --episode 12 --out last.png --frame last
    #[command(verbatim_doc_comment)]
    Video(video::VideoArgs),
    /// Measure speed against floors measured in the same run.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Write an evaluation's audit log in another tool's format: `rosbag2` (a ROS 2 bag).
    #[command(subcommand)]
    Export(export::ExportCommand),
}

/// What `command` does, for the thread policy (`runs::gemm_threads`, its one home).
fn workload(command: &Command) -> Workload {
    match command {
        Command::Train(args) => Workload::Training { threads: args.threads },
        // The demo trains as `pushbench train` does; `bench train` measures training that way.
        Command::Demo(_) | Command::Bench(bench::BenchCommand::Train { .. }) => {
            Workload::Training { threads: None }
        }
        Command::Bench(_) => Workload::ProductBenchmark,
        Command::Sweep(args) => Workload::SweepCells { jobs: args.jobs },
        Command::SweepCell(_) => Workload::SweepCell { allotted: gemm_threads::slurm_cpus_per_task() },
        _ => Workload::Other,
    }
}

fn main() -> ExitCode {
    // `pushbench audit … | head`: a closed pipe ends the process quietly, as for any Unix tool,
    // instead of a panic in println!.
    // SAFETY: restoring the default disposition of SIGPIPE before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    // SAFETY: still single-threaded (nothing has spawned a thread yet).
    unsafe { gemm_threads::configure(gemm_threads::threads_for(workload(&cli.command))) };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`pushbench rollout | head`) is the reader's choice, not a failure.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, joined by ": ", each cause left out when the message before it
/// already ends with it (a library error that names its source in its own message).
fn error_chain(error: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut previous = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if previous.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
        previous = text;
    }
    out
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo(args) => demo(args),
        Command::Rollout(args) => rollout::run(args),
        Command::Train(args) => train::run(&args, interrupt_flag()).map(|_| ()),
        Command::Eval(args) => {
            let report = evalcmd::run(&args, interrupt_flag())?;
            evalcmd::print(&report, &args.out);
            Ok(())
        }
        Command::Bench(cmd) => bench::run(cmd),
        Command::Audit(args) => auditcmd::run(&args),
        Command::Sweep(args) => sweep::run(&args, interrupt_flag()),
        Command::SweepCell(args) => sweep::run_cell(&args, interrupt_flag()),
        Command::Report(args) => reportcmd::run(&args),
        Command::Video(args) => video::run(&args),
        Command::Export(cmd) => export::run(&cmd),
    }
}

/// Set by SIGINT/SIGTERM: long jobs check it, save what they have, mark themselves
/// interrupted and exit.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

fn interrupt_flag() -> &'static AtomicBool {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    &INTERRUPTED
}

/// The README's main job: train the default agent (or resume it), evaluate it and the scripted
/// reference on the published panel in one pass each, print both tables.
fn demo(args: DemoArgs) -> Result<()> {
    let interrupted = interrupt_flag();
    println!(
        "MuJoCo {} · {} · pushbench {}",
        sim::check_mujoco_version()?,
        task::SPEC_VERSION,
        env!("CARGO_PKG_VERSION")
    );
    let run = args.out.clone();
    if rundir::is_complete(&run) {
        println!("{} is already trained; evaluating it (delete the folder to train again)", run.display());
    } else {
        runs::train(
            &runs::TrainTarget::new_or_resume(&run, &args.config, args.seed),
            &runs::TrainOptions::default(),
            &mut progress::Bars::default(),
            interrupted,
        )?;
    }
    for (policy, out) in [
        (runs::PolicySpec::Scripted, run.join("eval-scripted")),
        (runs::PolicySpec::Checkpoint(run.clone()), run.join("eval")),
    ] {
        let report = evalcmd::evaluate(&policy, &runs::EvalOptions::new(&args.panel, &out), interrupted)?;
        evalcmd::print(&report, &out);
    }
    Ok(())
}

#[derive(clap::Args, Debug)]
struct DemoArgs {
    /// Agent config.
    #[arg(long, default_value = "configs/dqn.toml")]
    config: std::path::PathBuf,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run directory (re-running resumes or re-evaluates it).
    #[arg(long, default_value = "runs/demo")]
    out: std::path::PathBuf,
    /// Evaluation panel.
    #[arg(long, default_value = "panels/default.toml")]
    panel: std::path::PathBuf,
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_the_message_already_names_is_printed_once() {
        let missing = agent::DqnConfig::from_toml_file("/nonexistent/dqn.toml").unwrap_err();
        let e = anyhow::Error::new(missing).context("reading /nonexistent/dqn.toml");
        let text = error_chain(&e);
        assert_eq!(text.matches("No such file or directory").count(), 1, "{text}");
        assert!(text.starts_with("reading /nonexistent/dqn.toml: /nonexistent/dqn.toml: "), "{text}");
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&plain), "outer: inner");
    }
}
