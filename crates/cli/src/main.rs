//! `pushbench`: the command line. Thin by design: it parses, wires the library crates together,
//! draws progress and turns typed errors into messages with context.

use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "pushbench", version, about = "Value-based RL benchmark harness on MuJoCo push-v1")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Load the push scene, drop the block onto the table and report where it came to rest.
    Demo {
        /// MJCF scene file.
        #[arg(long, default_value = sim::DEFAULT_SCENE)]
        scene: std::path::PathBuf,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo { scene } => {
            let mut sim = sim::Sim::load(&scene).with_context(|| format!("loading {}", scene.display()))?;
            println!("MuJoCo {} · scene {}", sim::check_mujoco_version()?, scene.display());
            sim.set_initial_state(&sim::InitialState {
                gripper: [0.0, -0.15, 0.025],
                object_pos: [0.0, 0.0, 0.15],
                object_yaw: 0.3,
                goal: [0.1, 0.1],
            });
            for t in 0..=5 {
                println!(
                    "t = {:.2} s  object z = {:.4} m  gripper = {:?}",
                    sim.time(),
                    sim.object_pos()[2],
                    sim.grip_pos().map(|v| (v * 1e4).round() / 1e4)
                );
                if t < 5 {
                    sim.step(100);
                }
            }
            println!("state hash {:016x}", sim.state_hash());
        }
    }
    Ok(())
}
