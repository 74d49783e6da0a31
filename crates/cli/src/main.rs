//! `pushbench`: the command line. Thin by design: it parses, wires the library crates together,
//! draws progress and turns typed errors into messages with context.

mod bench;
mod evalcmd;
mod rollout;
mod rundir;
mod train;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "pushbench",
    version,
    about = "Value-based RL benchmark harness on MuJoCo push-v1",
    long_about = "Value-based RL benchmark harness on MuJoCo push-v1.\n\n\
        The task is defined in the push-v1 spec; every result carries the spec version, \
        the MuJoCo version and the seeds that produced it."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The README's main job.
    Demo,
    /// Play episodes from seeds or an explicit state; print every step as a JSON line.
    ///
    /// Examples:
    ///   pushbench rollout --seeds 3 --actions 3,3,1,0
    ///   pushbench rollout --policy scripted --seeds 1000..1050 --summary
    Rollout(rollout::RolloutArgs),
    /// Train DQN on push-v1 into a run directory (resumable with --resume).
    ///
    /// Example:
    ///   pushbench train --config configs/dqn.toml --seed 0 --out runs/dqn-s0
    Train(train::TrainArgs),
    /// Evaluate a checkpoint (or --policy scripted|random) on a panel in one greedy pass.
    ///
    /// Example:
    ///   pushbench eval --checkpoint runs/dqn-s0 --panel panels/default.toml --out runs/dqn-s0/eval
    Eval(evalcmd::EvalArgs),
    /// Measure speed against floors measured in the same run.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`pushbench rollout | head`) is the reader's choice, not a failure.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo => demo(),
        Command::Rollout(args) => rollout::run(args),
        Command::Train(args) => train::run(args, interrupt_flag()).map(|_| ()),
        Command::Eval(args) => {
            let report = evalcmd::run(&args, interrupt_flag())?;
            evalcmd::print(&report, &args.out);
            Ok(())
        }
        Command::Bench(cmd) => bench::run(cmd),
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

fn demo() -> Result<()> {
    println!("MuJoCo {} · {}", sim::check_mujoco_version()?, task::SPEC_VERSION);
    rollout::run(
        <rollout::RolloutArgs as clap::FromArgMatches>::from_arg_matches(
            &<rollout::RolloutArgs as clap::Args>::augment_args(clap::Command::new("demo"))
                .get_matches_from(["demo", "--policy", "scripted", "--seeds", "1000..1050", "--summary"]),
        )
        .context("building the demo's rollout")?,
    )
}
