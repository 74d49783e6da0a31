//! `pushbench bench`: speed, always as a ratio to a floor measured in the same run. The
//! measurements are `runs::bench`'s and `agent::bench`'s; this module runs them (the floors in a
//! child process where the thread count must differ) and prints the tables.
//!
//! `bench env`: the physics floor is 20 bare `mj_step`s per action on the same model, replaying
//! exactly the targets and resets the environment run used; the env's step adds observation,
//! reward, events and contact reading on top. VecEnv throughput is compared between 1 and 2
//! threads. Each measurement is repeated and the median reported.
//!
//! `bench train`: the training loop's env steps/s against two floors of the same work — per env
//! step, the physics (20 raw `mj_step` replaying random-policy episodes) plus one update ÷
//! `train_freq` × `gradient_steps` (the config's own learner, one product thread). The
//! *sequential floor* is that work on one core; the *two-core work floor* is it spread over two
//! cores (÷ 2), what a loop keeping both cores busy could reach. Both floors are measured in a
//! child process (`bench floor`, with `MATMUL_NUM_THREADS=1`, since matrixmultiply reads its
//! thread count once per process) just before and just after the training window; the faster
//! of each part is used. Then SB3 DQN with the same hyperparameters, on pushbench's Gymnasium
//! env and on push-v1 written in pure Python (scripts/push_v1_mujoco.py), run as a subprocess
//! (scripts/bench_python.py --json) right after, then the training once more: the SB3 figures
//! are bracketed by two of pushbench's, and every ratio compares figures of this one run.
//!
//! `bench train` of a DDPG/TD3/SAC config (`configs/{ddpg,td3,sac}.toml`): the same
//! procedure on `planar-box` — `agent::continuous::ContinuousTrainer` on
//! push-v1's `planar-box` (the loop `pushbench train` drives), its floor the raw
//! physics of random `planar-box` episodes plus the config's own update (whole policy-delay
//! cycles) × `gradient_steps` ÷ `train_freq`, then SB3's DDPG/TD3/SAC with the config's
//! hyperparameters (examples/sb3_continuous.py's mapping) on `pushbench/Push-v1` with
//! `action_set="planar-box"` and on the pure-Python env's `planar-box`. Its one floor is the
//! sequential one (the shipped actor-critic configs collect sequentially). One table holds every figure; `--train-freq` overrides the config's for
//! pushbench and SB3 alike (the configs train every step; the issue-13 table's DQN every 4).

use anyhow::{Context, Result, bail};
use clap::{Subcommand, ValueEnum};
use runs::AgentConfigExt;
use task::ActionSet;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Env step vs 20 raw mj_step, and VecEnv throughput on 1 and 2 threads.
    Env {
        /// Actions per timed pass.
        #[arg(long, default_value_t = 4000)]
        actions: usize,
        /// Timed passes (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Environments in the VecEnv.
        #[arg(long, default_value_t = 16)]
        envs: usize,
    },
    /// A pixel observation (a frame through the actual camera, stacked) per action vs the
    /// physics of an action (20 raw mj_step), on the same random episodes; the pixel DQN's
    /// update (configs/dqn-pixels.toml) vs its FLOP floor; and its training env steps/s on
    /// push-v1 vs the physics alone and vs SB3's DQN (MultiInputPolicy, the same frames,
    /// encoder and hyperparameters) on pushbench/Push-v1 with obs_mode="pixels", side by side.
    Pixels {
        /// Frame width, pixels.
        #[arg(long, default_value_t = 64)]
        width: usize,
        /// Frame height, pixels.
        #[arg(long, default_value_t = 64)]
        height: usize,
        /// Frames stacked.
        #[arg(long, default_value_t = 3)]
        frames: usize,
        /// Actions per timed pass.
        #[arg(long, default_value_t = 1000)]
        actions: usize,
        /// Timed passes (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Updates timed of the pixel DQN.
        #[arg(long, default_value_t = 50)]
        iters: usize,
        /// Environment steps of the timed pixel training (after its warm-up).
        #[arg(long, default_value_t = 2000)]
        train_steps: u64,
        /// SB3 env steps timed, after learning_starts + 500.
        #[arg(long, default_value_t = 1000)]
        sb3_steps: u64,
        /// Skip the SB3 measurement.
        #[arg(long)]
        no_python: bool,
        /// Python interpreter with pushbench, stable_baselines3 and mujoco (the project venv).
        #[arg(long, default_value = ".venv/bin/python")]
        python: std::path::PathBuf,
    },
    /// DQN, TD3 and SAC update time vs the GEMM FLOP floor, greedy-action time, and end-to-end
    /// training SPS (DQN; TD3 and SAC on planar-box) vs its floor (20 raw mj_step per env step +
    /// update time ÷ train_freq). Matrix products use every core;
    /// `MATMUL_NUM_THREADS=1 pushbench bench agent` for one (`bench train` trains on one).
    Agent {
        /// Timed updates per network size.
        #[arg(long, default_value_t = 300)]
        iters: usize,
        /// Environment steps of the end-to-end training measurement.
        #[arg(long, default_value_t = 20_000)]
        train_steps: u64,
        /// Agent config for the end-to-end measurement.
        #[arg(long, default_value = "configs/dqn.toml")]
        config: std::path::PathBuf,
        /// Actor-critic configs whose end-to-end training SPS is measured too, each on
        /// planar-box against physics + its update ÷ train_freq (`bench train --config` adds
        /// SB3); empty (`--continuous-configs ''`) for none.
        #[arg(long, value_delimiter = ',', default_value = "configs/td3.toml,configs/sac.toml")]
        continuous_configs: Vec<String>, // not PathBuf: clap refuses an empty path, and '' means none
        /// Environment steps of each actor-critic training measurement (after learning_starts + 500).
        #[arg(long, default_value_t = 2000)]
        continuous_train_steps: u64,
    },
    /// Training env steps/s vs its sequential floor and two-core work floor, then SB3 DQN
    /// (same hyperparameters) on pushbench/Push-v1 and on a pure-Python MuJoCo push-v1, all in
    /// this one command: every ratio is between figures measured here. A DDPG/TD3/SAC config
    /// (configs/td3.toml, …) times the actor-critic trainer on planar-box against its floor
    /// (physics + update × gradient_steps ÷ train_freq) and SB3's DDPG/TD3/SAC on both envs'
    /// planar-box, in one table.
    Train {
        /// Agent config.
        #[arg(long, default_value = "configs/dqn.toml")]
        config: std::path::PathBuf,
        /// Environment steps timed, after learning_starts + 500 warm-up steps.
        #[arg(long, default_value_t = 20_000)]
        steps: u64,
        /// Updates timed for the floor (each floor measurement).
        #[arg(long, default_value_t = 200)]
        iters: usize,
        /// Random-policy actions whose raw physics is timed for the floor.
        #[arg(long, default_value_t = 2000)]
        physics_actions: usize,
        /// SB3 env steps timed per env, after learning_starts + 500 (SB3 is slower: a shorter
        /// window than --steps keeps the command short).
        #[arg(long, default_value_t = 10_000)]
        sb3_steps: u64,
        /// Skip the SB3 measurement.
        #[arg(long)]
        no_python: bool,
        /// Python interpreter with pushbench, stable_baselines3 and mujoco (the project venv).
        #[arg(long, default_value = ".venv/bin/python")]
        python: std::path::PathBuf,
        /// Train every N env steps instead of the config's `train_freq`, for pushbench and SB3
        /// alike (the printed header says which was used). The shipped DDPG/TD3/SAC configs
        /// train every step (1); configs/dqn.toml, and so the issue-13 table's DQN, every 4.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        train_freq: Option<u64>,
        /// torch threads of the SB3 runs (default: every core, torch's own default; pushbench
        /// trains on one product thread either way).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        torch_threads: Option<u64>,
    },
    /// (Internal, for `bench train`.) Times raw physics per action and the config's update in
    /// this process, as JSON; `bench train` runs it with one product thread.
    #[command(hide = true)]
    Floor {
        #[arg(long)]
        config: std::path::PathBuf,
        #[arg(long)]
        iters: usize,
        #[arg(long)]
        physics_actions: usize,
    },
}

/// Output format.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Format {
    /// A human table.
    Text,
}

/// What `bench train` times, and how long.
#[derive(Debug, Clone, Copy)]
struct Window {
    /// Env steps of pushbench's timed window.
    steps: u64,
    /// Updates per floor measurement.
    iters: usize,
    /// Random-policy actions whose raw physics is timed.
    physics_actions: usize,
    /// Env steps of each SB3 timed window.
    sb3_steps: u64,
    /// `--train-freq`: replaces the config's, for pushbench and SB3 alike.
    train_freq: Option<u64>,
    /// torch threads of the SB3 runs.
    torch_threads: usize,
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Env { actions, repeats, envs } => bench_env(actions, repeats.max(1), envs.max(1)),
        BenchCommand::Pixels {
            width,
            height,
            frames,
            actions,
            repeats,
            iters,
            train_steps,
            sb3_steps,
            no_python,
            python,
        } => bench_pixels(
            task::pixels::PixelConfig { width, height, frames },
            actions.max(10),
            repeats.max(1),
            iters.max(5),
            train_steps,
            (!no_python).then_some((python.as_path(), sb3_steps.max(100))),
        ),
        BenchCommand::Agent { iters, train_steps, config, continuous_configs, continuous_train_steps } => {
            let continuous: Vec<std::path::PathBuf> =
                continuous_configs.into_iter().filter(|p| !p.is_empty()).map(Into::into).collect();
            bench_agent(iters.max(10), train_steps, &config, &continuous, continuous_train_steps.max(100))
        }
        BenchCommand::Train {
            config,
            steps,
            iters,
            physics_actions,
            sb3_steps,
            no_python,
            python,
            train_freq,
            torch_threads,
        } => {
            let python = (!no_python).then_some(python.as_path());
            let window = Window {
                steps,
                iters: iters.max(10),
                physics_actions: physics_actions.max(100),
                sb3_steps: sb3_steps.max(100),
                train_freq,
                torch_threads: torch_threads.map_or_else(runs::gemm_threads::cores, |t| t as usize),
            };
            match runs::AgentConfig::from_toml_file(&config)? {
                runs::AgentConfig::ActorCritic(cfg) => bench_train_continuous(&config, cfg, &window, python),
                _ => bench_train(&config, &window, python),
            }
        }
        BenchCommand::Floor { config, iters, physics_actions } => {
            let floor = runs::bench::measure_floor(&config, iters.max(1), physics_actions.max(1))?;
            println!("{}", serde_json::to_string(&floor)?);
            Ok(())
        }
    }
}

fn bench_env(total: usize, repeats: usize, n_envs: usize) -> Result<()> {
    let runs::bench::EnvRates { raw_s: raw, env_s: wrapped, vec_one: one, vec_two: two, ceiling } =
        runs::bench::env_rates(total, repeats, n_envs)?;
    println!(
        "pushbench bench env — {total} actions × {repeats} passes (median), MuJoCo {}",
        sim::MUJOCO_VERSION
    );
    println!("| measurement | value | ratio |");
    println!("| --- | --- | --- |");
    println!("| 20 × raw mj_step (physics floor) | {:.1} µs/action | 1.00 |", raw * 1e6);
    println!("| PushEnv::step | {:.1} µs/action | {:.3} × floor |", wrapped * 1e6, wrapped / raw);
    println!("| VecEnv ({n_envs} envs), 1 thread | {one:.0} env steps/s | 1.00 |");
    println!("| VecEnv ({n_envs} envs), 2 threads | {two:.0} env steps/s | {:.2} × 1 thread |", two / one);
    println!("| machine ceiling: raw physics, 2 independent threads | | {ceiling:.2} × 1 thread |");
    Ok(())
}

fn bench_pixels(
    config: task::pixels::PixelConfig,
    total: usize,
    repeats: usize,
    iters: usize,
    train_steps: u64,
    sb3: Option<(&std::path::Path, u64)>,
) -> Result<()> {
    let runs::bench::PixelRates { physics_s, observe_s } =
        runs::bench::pixel_rates(config, total, repeats).context("bench pixels")?;
    let task::pixels::PixelConfig { width, height, frames } = config;
    println!(
        "pushbench bench pixels — {total} actions × {repeats} passes (median), {width}×{height} RGB, {frames} frames stacked, MuJoCo {}",
        sim::MUJOCO_VERSION
    );
    println!("| measurement | µs per action | ratio |");
    println!("| --- | --- | --- |");
    println!("| 20 × raw mj_step (the physics of one action) | {:.1} | 1.00 |", physics_s * 1e6);
    println!(
        "| pixel observation (render through the actual camera + stack) | {:.1} | {:.2} × physics |",
        observe_s * 1e6,
        observe_s / physics_s
    );
    // The pixel DQN's update (its convolutions in front of the MLP) against its FLOP floor at
    // the sgemm rate measured now, the encoder's passes counted.
    let gflops = agent::bench::sgemm_gflops(256, 50);
    let pixels =
        agent::DqnConfig::from_toml_file(PIXEL_CONFIG).with_context(|| format!("reading {PIXEL_CONFIG}"))?;
    let obs_dim = runs::observed_obs_dim(pixels.pixel_settings());
    let t = agent::bench::time_updates_for(&pixels, obs_dim, ActionSet::Planar9.len(), iters)?;
    let floor = agent::bench::update_floor_us(t.flops_per_update, gflops);
    println!(
        "| pixel DQN update ({PIXEL_CONFIG}, batch {}) | {:.0} | {:.2} × its FLOP floor ({:.0} µs: {:.0} MFLOP at {gflops:.1} GFLOP/s) |",
        pixels.batch_size,
        t.us_per_update,
        t.us_per_update / floor,
        floor,
        t.flops_per_update as f64 / 1e6
    );
    // The pixel DQN training on push-v1 end to end, against the physics alone.
    let (cfg, sps) = runs::bench::training_sps(std::path::Path::new(PIXEL_CONFIG), None, |c| {
        c.learning_starts + 500 + train_steps
    })?;
    println!(
        "| pixel DQN training ({PIXEL_CONFIG}, {} timed env steps) | {:.0} | {:.3} × the physics alone ({:.0} env steps/s) |",
        cfg.total_timesteps - cfg.learning_starts - 500,
        1e6 / sps,
        (1e6 / sps) / (physics_s * 1e6),
        sps
    );
    // SB3 on the same pixel env, then pushbench's training again: the peer figure is bracketed
    // by two of ours, so a change of load shows as a spread. Each on every core (pushbench's
    // products as `bench` commands run them, torch's default).
    let Some((python, sb3_steps)) = sb3 else {
        println!("(SB3 skipped: --no-python)");
        return Ok(());
    };
    let Some(script) = sb3_script(python) else { return Ok(()) };
    let config = std::path::Path::new(PIXEL_CONFIG);
    let torch_threads = runs::gemm_threads::cores();
    let rates = sb3_rates(python, script, config, sb3_steps, torch_threads, None)?;
    let (_, sps_after) = runs::bench::training_sps(config, None, |c| c.learning_starts + 500 + train_steps)?;
    let ours = (sps + sps_after) / 2.0;
    for (env, peer) in &rates.sps {
        println!(
            "| SB3 {} {} MultiInputPolicy on {env} (obs_mode=\"pixels\", the same frames, encoder and hyperparameters) | {:.0} | pushbench = {:.2} × SB3 ({peer:.0} env steps/s) |",
            rates.sb3_version,
            rates.algorithm.as_deref().unwrap_or("DQN"),
            1e6 / peer,
            ours / peer
        );
    }
    println!(
        "(pushbench before / after SB3: {sps:.0} / {sps_after:.0} env steps/s, their mean in the ratio. SB3: {} env steps timed after learning_starts + 500, {} torch thread(s). This VM is shared: compare ratios, rerun for spread.)",
        rates.measured_steps, rates.torch_threads
    );
    Ok(())
}

/// The published pixel DQN, timed by `bench pixels`.
const PIXEL_CONFIG: &str = "configs/dqn-pixels.toml";

fn bench_agent(
    iters: usize,
    train_steps: u64,
    config: &std::path::Path,
    continuous_configs: &[std::path::PathBuf],
    continuous_train_steps: u64,
) -> Result<()> {
    use agent::bench::{sgemm_gflops, time_updates, update_floor_us};
    let obs = task::obs::OBS_DIM;
    let n_actions = ActionSet::Planar9.len();
    let gflops = sgemm_gflops(256, 50);
    let threads = runs::gemm_threads::in_effect();
    println!(
        "pushbench bench agent — {threads} thread(s) for matrix products ({}; `{}=1` for one), sgemm {gflops:.1} GFLOP/s (256³, measured now)",
        runs::gemm_threads::VAR,
        runs::gemm_threads::VAR
    );
    println!("| measurement | value | floor | ratio |");
    println!("| --- | --- | --- | --- |");
    // One update row: its time, its FLOP floor at the sgemm rate measured above, their ratio.
    let update_row = |what: &str, us: f64, flops: u64| {
        let floor = update_floor_us(flops, gflops);
        println!(
            "| {what} | {us:.0} µs | {floor:.0} µs ({:.1} MFLOP) | {:.2} × FLOP floor |",
            flops as f64 / 1e6,
            us / floor
        );
    };
    let mut update_256 = 0.0;
    for hidden in [vec![256, 256], vec![64, 64]] {
        let t = time_updates(&hidden, 256, obs, n_actions, iters)?;
        let what = format!("DQN update, batch 256, {obs}→{hidden:?}→{n_actions}");
        update_row(&what, t.us_per_update, t.flops_per_update);
        println!("| greedy action (1 obs), {hidden:?} | {:.1} µs | | |", t.us_per_action);
        if hidden[0] == 256 {
            update_256 = t.us_per_update;
        }
    }
    // One row per head, loss and layer on the same network and batch, each against its own
    // FLOP floor (its output layer as wide as its head reads).
    for (name, variant) in agent::bench::stabilizer_variants()? {
        let t = agent::bench::time_updates_for(&variant, obs, n_actions, iters)?;
        update_row(
            &format!("DQN update, {name}, batch 256, {obs}→[256, 256]"),
            t.us_per_update,
            t.flops_per_update,
        );
    }
    // Prioritized replay's own work (sum-tree draw and priority update of a batch of 256 from
    // a full 100k buffer) as a fraction of the plain [256, 256] update timed above.
    let per = agent::bench::time_priority_work(100_000, 256, obs, iters.max(1) * 4)?;
    println!(
        "| prioritized replay: draw + priority update, batch 256, 100k buffer | {:.0} µs | {update_256:.0} µs ([256, 256] update) | {:.3} × the update |",
        per.us_per_update,
        per.us_per_update / update_256
    );
    // The continuous learners' updates (agent::continuous): one gradient step, averaged over
    // whole policy-delay cycles; their training on planar-box is timed further down.
    for algorithm in [agent::continuous::Algorithm::Td3, agent::continuous::Algorithm::Sac] {
        let t =
            agent::continuous::bench::time_continuous_updates(algorithm, &[256, 256], 256, obs, 2, iters)?;
        let what = format!("{algorithm:?} update, batch 256, actor and critics {obs}(+2)→[256, 256]");
        update_row(&what, t.us_per_update, t.flops_per_update);
    }

    // End to end: the real trainer on push-v1.
    let (cfg, sps) = runs::bench::training_sps(config, None, |c| train_steps.max(c.learning_starts + 1000))?;
    // Floors: physics alone (20 raw mj_step per env step), and updates alone.
    let episodes = runs::bench::record_random_episodes(ActionSet::Planar9, 2000)?;
    let physics_us = runs::bench::raw_physics_seconds(&episodes, 2000)? * 1e6;
    // The update floor is measured for the configuration being trained (its network and
    // batch), not the [256, 256] row above, unless that is the same.
    let update_us = if cfg.hidden == [256, 256] && cfg.batch_size == 256 {
        update_256
    } else {
        time_updates(&cfg.hidden, cfg.batch_size, obs, n_actions, iters)?.us_per_update
    };
    let update_us_per_step = update_us * cfg.gradient_steps as f64 / cfg.train_freq as f64;
    let floor_sps = 1e6 / (physics_us + update_us_per_step);
    // No peer figure here: a ratio to another program appears only where that program ran in
    // the same command (`bench train`).
    println!(
        "| training SPS ({:?}, batch {}, train_freq {}) | {sps:.0} env steps/s | {floor_sps:.0} (physics {physics_us:.0} µs + updates {update_us_per_step:.0} µs per step, {threads} product thread(s)) | {:.2} × floor |",
        cfg.hidden,
        cfg.batch_size,
        cfg.train_freq,
        sps / floor_sps,
    );
    // The actor-critics end to end: ContinuousTrainer on planar-box, each against its own
    // floor (physics of random planar-box episodes + its config's update ÷ train_freq).
    if !continuous_configs.is_empty() {
        let box_episodes = runs::bench::record_random_episodes(ActionSet::PlanarBox, 2000)?;
        let box_physics_us = runs::bench::raw_physics_seconds(&box_episodes, 2000)? * 1e6;
        for path in continuous_configs {
            let ccfg = match runs::AgentConfig::from_toml_file(path)? {
                runs::AgentConfig::ActorCritic(c) => c,
                _ => {
                    bail!("--continuous-configs: {} is a DQN config, not DDPG/TD3/SAC", path.display())
                }
            };
            let sps = runs::bench::continuous_training_sps(&ccfg, continuous_train_steps)?;
            let update_us =
                agent::continuous::bench::time_continuous_updates_for(&ccfg, obs, task::BOX_DIM, iters)?
                    .us_per_update;
            let update_us_per_step = update_us * ccfg.gradient_steps as f64 / ccfg.train_freq as f64;
            let floor_sps = 1e6 / (box_physics_us + update_us_per_step);
            println!(
                "| {} training SPS ({}, planar-box, actor {:?}, critics {:?}, batch {}, train_freq {}) | {sps:.0} env steps/s | {floor_sps:.0} (physics {box_physics_us:.0} µs + updates {update_us_per_step:.0} µs per step, {threads} product thread(s)) | {:.2} × floor |",
                ccfg.algorithm.name().to_uppercase(),
                path.display(),
                ccfg.actor_hidden,
                ccfg.critic_hidden,
                ccfg.batch_size,
                ccfg.train_freq,
                sps / floor_sps,
            );
        }
    }
    println!(
        "(`pushbench bench train [--config configs/td3.toml]`: the same training figures against their floors on one product thread, and SB3)"
    );
    Ok(())
}

/// Runs `bench floor` in a child process with one product thread.
fn floor_in_child(
    config: &std::path::Path,
    iters: usize,
    physics_actions: usize,
) -> Result<runs::bench::Floor> {
    let exe = std::env::current_exe().context("locating the pushbench executable")?;
    let out = std::process::Command::new(&exe)
        .args(["bench", "floor", "--config"])
        .arg(config)
        .args(["--iters", &iters.to_string(), "--physics-actions", &physics_actions.to_string()])
        .env(runs::gemm_threads::VAR, "1")
        .output()
        .with_context(|| format!("running {} bench floor", exe.display()))?;
    if !out.status.success() {
        bail!("`pushbench bench floor` failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).with_context(|| format!("parsing `bench floor` output {text:?}"))
}

/// SB3's training env steps/s (DQN, or the config's DDPG/TD3/SAC) on both Python envs, from
/// `scripts/bench_python.py --json`.
#[derive(Debug, serde::Deserialize)]
struct Sb3Rates {
    sb3_version: String,
    torch_threads: usize,
    measured_steps: u64,
    /// The SB3 class that ran (`DQN`, `TD3`, …).
    #[serde(default)]
    algorithm: Option<String>,
    sps: std::collections::BTreeMap<String, f64>,
}

/// `scripts/bench_python.py` when `python` can run it; otherwise says why, and no peer figure
/// is printed.
fn sb3_script(python: &std::path::Path) -> Option<&'static std::path::Path> {
    let script = std::path::Path::new("scripts/bench_python.py");
    match python_missing(python, script) {
        None => Some(script),
        Some(why) => {
            println!(
                "!! SB3 comparison SKIPPED: {why}. No peer figure is printed: none was measured in this run."
            );
            None
        }
    }
}

/// Why the Python part cannot run here, if it cannot (the interpreter, the script or SB3 missing).
fn python_missing(python: &std::path::Path, script: &std::path::Path) -> Option<String> {
    if !python.exists() {
        return Some(format!("{} not found (create the project venv: ./dev venv)", python.display()));
    }
    if !script.is_file() {
        return Some(format!("{} not found (run from the repository root)", script.display()));
    }
    let probe = std::process::Command::new(python)
        .args(["-c", "import stable_baselines3, mujoco, pushbench"])
        .output();
    match probe {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "{} cannot import stable_baselines3, mujoco and pushbench: {}",
            python.display(),
            String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
        )),
        Err(e) => Some(format!("{} cannot run: {e}", python.display())),
    }
}

fn sb3_rates(
    python: &std::path::Path,
    script: &std::path::Path,
    config: &std::path::Path,
    steps: u64,
    threads: usize,
    train_freq: Option<u64>,
) -> Result<Sb3Rates> {
    let mut command = std::process::Command::new(python);
    command
        .arg(script)
        .args(["--json", "--sb3-steps", &steps.to_string(), "--threads", &threads.to_string(), "--config"])
        .arg(config);
    if let Some(f) = train_freq {
        command.args(["--train-freq", &f.to_string()]);
    }
    let out =
        command.output().with_context(|| format!("running {} {}", python.display(), script.display()))?;
    if !out.status.success() {
        bail!(
            "{} --json failed ({}): {}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap_or("");
    serde_json::from_str(last).with_context(|| format!("parsing {} --json output {last:?}", script.display()))
}

fn bench_train(config: &std::path::Path, window: &Window, python: Option<&std::path::Path>) -> Result<()> {
    let Window { steps, iters, physics_actions, sb3_steps, train_freq, torch_threads } = *window;
    let threads = runs::gemm_threads::in_effect();
    let before = floor_in_child(config, iters, physics_actions)?;
    let (cfg, sps) = runs::bench::training_sps(config, train_freq, |c| c.learning_starts + 500 + steps)?;
    let after = floor_in_child(config, iters, physics_actions)?;
    let physics_us = before.physics_us.min(after.physics_us);
    let update_us = before.update_us.min(after.update_us);
    let update_per_step = update_us * f64::from(cfg.gradient_steps) / cfg.train_freq as f64;
    let sequential_us = physics_us + update_per_step;
    let two_core_us = sequential_us / 2.0;
    let measured_us = 1e6 / sps;
    let name = config.display();
    println!(
        "pushbench bench train — {name}: {:?}, batch {}, train_freq {}, gradient_steps {}; {steps} env steps timed after {} warm-up; training on {threads} product thread(s), floors on {} ({} cores here)",
        cfg.hidden,
        cfg.batch_size,
        cfg.train_freq,
        cfg.gradient_steps,
        cfg.learning_starts + 500,
        before.gemm_threads,
        runs::gemm_threads::cores(),
    );
    println!("| measurement | env steps/s | µs per env step | ratio |");
    println!("| --- | --- | --- | --- |");
    println!(
        "| pushbench training (`Trainer::run_until`, nominal push-v1, seed 0) | {sps:.0} | {measured_us:.0} | 1.00 |"
    );
    println!(
        "| sequential floor: physics {physics_us:.0} µs + update {update_us:.0} µs × {} / {} | {:.0} | {sequential_us:.0} | measured = {:.2} × this |",
        cfg.gradient_steps,
        cfg.train_freq,
        1e6 / sequential_us,
        sequential_us / measured_us,
    );
    println!(
        "| two-core work floor: the same work ÷ 2 cores | {:.0} | {two_core_us:.0} | measured = {:.2} × this |",
        1e6 / two_core_us,
        two_core_us / measured_us,
    );
    println!(
        "(floor parts before / after the training window: physics {:.0} / {:.0} µs, update {:.0} / {:.0} µs; the faster of each is used. This VM is shared: compare ratios, rerun for spread.)",
        before.physics_us, after.physics_us, before.update_us, after.update_us
    );
    let Some(python) = python else {
        println!("SB3 comparison skipped (--no-python).");
        return Ok(());
    };
    let Some(script) = sb3_script(python) else { return Ok(()) };
    // Each trainer at its own default: pushbench trains on one product thread (a second does
    // not speed its update up here), torch uses every core.
    let rates = sb3_rates(python, script, config, sb3_steps, torch_threads, train_freq)?;
    // The training again, after SB3: the peer figures are bracketed by two of ours, so a change
    // of load on a shared machine shows as a spread instead of biasing the ratio unseen.
    let (_, sps_after) = runs::bench::training_sps(config, train_freq, |c| c.learning_starts + 500 + steps)?;
    let bracket = (sps + sps_after) / 2.0;
    println!();
    println!(
        "pushbench training again after SB3: {sps_after:.0} env steps/s (before: {sps:.0}); the ratios below use their mean, {bracket:.0}."
    );
    println!(
        "SB3 {} DQN, same hyperparameters (examples/sb3_dqn.py's mapping), {} env steps timed after the same warm-up, {} torch thread(s), run right after:",
        rates.sb3_version, rates.measured_steps, rates.torch_threads
    );
    println!("| SB3 DQN on | env steps/s | pushbench ÷ SB3 |");
    println!("| --- | --- | --- |");
    for (key, label) in [
        ("pushbench/Push-v1", "pushbench/Push-v1 (the Rust env through Gymnasium)"),
        ("push_v1_mujoco", "push-v1 in pure Python on the mujoco bindings (scripts/push_v1_mujoco.py)"),
    ] {
        let rate =
            rates.sps.get(key).copied().with_context(|| format!("no `{key}` rate in the SB3 measurement"))?;
        println!("| {label} | {rate:.0} | {:.2} × |", bracket / rate);
    }
    Ok(())
}

/// `bench train` of a DDPG/TD3/SAC config: floor parts (child process, one product thread),
/// the training window, SB3 on both envs' planar-box, the training window again; then one table
/// of figures all measured here.
fn bench_train_continuous(
    config: &std::path::Path,
    mut cfg: agent::continuous::ContinuousConfig,
    window: &Window,
    python: Option<&std::path::Path>,
) -> Result<()> {
    let Window { steps, iters, physics_actions, sb3_steps, train_freq, torch_threads } = *window;
    let config_train_freq = cfg.train_freq;
    if let Some(f) = train_freq {
        cfg.train_freq = f;
        cfg.validate().with_context(|| format!("{} with --train-freq {f}", config.display()))?;
    }
    let algorithm = cfg.algorithm.name().to_uppercase();
    let threads = runs::gemm_threads::in_effect();
    let before = floor_in_child(config, iters, physics_actions)?;
    let sps = runs::bench::continuous_training_sps(&cfg, steps)?;
    let after = floor_in_child(config, iters, physics_actions)?;

    let script = std::path::Path::new("scripts/bench_python.py");
    // Each trainer at its own default, as for DQN: pushbench on one product thread, torch on
    // every core. The training runs again after SB3, so a load change shows as a spread.
    let sb3 = match python {
        None => Err("skipped (--no-python)".to_string()),
        Some(python) => match python_missing(python, script) {
            Some(why) => Err(format!("SKIPPED: {why}")),
            None => {
                let rates = sb3_rates(python, script, config, sb3_steps, torch_threads, train_freq)?;
                let sps_after = runs::bench::continuous_training_sps(&cfg, steps)?;
                Ok((rates, sps_after))
            }
        },
    };
    let physics_us = before.physics_us.min(after.physics_us);
    let update_us = before.update_us.min(after.update_us);
    let update_per_step = update_us * cfg.gradient_steps as f64 / cfg.train_freq as f64;
    let floor_us = physics_us + update_per_step;
    let measured = match &sb3 {
        Ok((_, sps_after)) => (sps + sps_after) / 2.0,
        Err(_) => sps,
    };
    let measured_us = 1e6 / measured;
    let mechanisms = cfg.mechanisms(task::BOX_DIM);
    let freq_note = match train_freq {
        Some(f) if f != config_train_freq => {
            format!("train_freq {f} (--train-freq; the config's: {config_train_freq})")
        }
        _ => format!("train_freq {} (the config's)", cfg.train_freq),
    };
    println!(
        "pushbench bench train — {}: {algorithm}, actor {:?}, {} critic(s) {:?}, batch {}, {freq_note}, gradient_steps {}, policy_delay {}; {steps} env steps timed after {} warm-up; training on {threads} product thread(s), floor on {} ({} cores here)",
        config.display(),
        cfg.actor_hidden,
        if mechanisms.twin_critics { 2 } else { 1 },
        cfg.critic_hidden,
        cfg.batch_size,
        cfg.gradient_steps,
        mechanisms.policy_delay,
        cfg.learning_starts + 500,
        before.gemm_threads,
        runs::gemm_threads::cores(),
    );
    println!("| measurement | env steps/s | µs per env step | ratio |");
    println!("| --- | --- | --- | --- |");
    let runs_note = if sb3.is_ok() { ", mean of the runs before and after SB3" } else { "" };
    println!(
        "| pushbench {algorithm} training (`ContinuousTrainer::run_until` on nominal push-v1 planar-box, seed 0{runs_note}) | {measured:.0} | {measured_us:.0} | 1.00 |"
    );
    println!(
        "| floor: physics {physics_us:.0} µs + update {update_us:.0} µs × {} / {} | {:.0} | {floor_us:.0} | measured = {:.2} × floor |",
        cfg.gradient_steps,
        cfg.train_freq,
        1e6 / floor_us,
        floor_us / measured_us,
    );
    match &sb3 {
        Ok((rates, sps_after)) => {
            let class = rates.algorithm.as_deref().unwrap_or("?");
            for (key, label) in [
                (
                    "pushbench/Push-v1",
                    "pushbench/Push-v1, action_set=\"planar-box\" (the Rust env through Gymnasium)",
                ),
                (
                    "push_v1_mujoco",
                    "push-v1 planar-box in pure Python on the mujoco bindings (scripts/push_v1_mujoco.py)",
                ),
            ] {
                let rate = rates
                    .sps
                    .get(key)
                    .copied()
                    .with_context(|| format!("no `{key}` rate in the SB3 measurement"))?;
                println!(
                    "| SB3 {} {class} on {label} | {rate:.0} | {:.0} | pushbench = {:.2} × SB3 |",
                    rates.sb3_version,
                    1e6 / rate,
                    measured / rate
                );
            }
            println!(
                "(pushbench before / after SB3: {sps:.0} / {sps_after:.0} env steps/s. SB3: the same hyperparameters (examples/sb3_continuous.py's mapping; DDPG as TD3 with its switches off), {} env steps timed after the same warm-up per env, {} torch thread(s), run between them.)",
                rates.measured_steps, rates.torch_threads
            );
        }
        Err(why) => {
            println!("(SB3 comparison {why}. No peer figure is printed: none was measured in this run.)")
        }
    }
    println!(
        "(floor parts before / after the training window: physics {:.0} / {:.0} µs, update {:.0} / {:.0} µs; the faster of each is used. This VM is shared: compare ratios, rerun for spread.)",
        before.physics_us, after.physics_us, before.update_us, after.update_us
    );
    Ok(())
}
