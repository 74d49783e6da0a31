//! `pushbench bench`: speed, always as a ratio to a floor measured in the same run.
//!
//! `bench env`: the physics floor is 20 bare `mj_step`s per action on the same model, replaying
//! exactly the targets and resets the environment run used; the env's step adds observation,
//! reward, events and contact reading on top. VecEnv throughput is compared between 1 and 2
//! threads. Each measurement is repeated and the median reported.

use std::time::Instant;

use anyhow::Result;
use clap::{Subcommand, ValueEnum};
use gym::{Env, Policy};
use task::{ActionSet, Condition, PushEnv, RandomPolicy, Start, VecEnv};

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
    /// DQN update time vs the GEMM FLOP floor, greedy-action time, and end-to-end training SPS
    /// vs its floors (20 raw mj_step per env step; update time ÷ train_freq). Matrix products
    /// use every core, as in training; `MATMUL_NUM_THREADS=1 pushbench bench agent` for one.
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
    },
}

/// Output format.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Format {
    /// A human table.
    Text,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One recorded episode: its start, and the position target after each action.
struct Episode {
    start: Start,
    actions: Vec<usize>,
    targets: Vec<[f64; 3]>,
}

fn record(total: usize) -> Result<Vec<Episode>> {
    let mut env = PushEnv::new()?;
    let mut policy = RandomPolicy::new(ActionSet::Planar9);
    let cond = Condition::nominal();
    let mut episodes = Vec::new();
    let (mut n, mut seed) = (0, 0u64);
    while n < total {
        let start = PushEnv::draw_start(seed, &cond);
        let mut o = env.reset_to(&start, &cond, seed)?;
        policy.reset(seed);
        let mut ep = Episode { start, actions: vec![], targets: vec![] };
        while n < total {
            let a = policy.act(&o);
            let s = env.step(a)?;
            ep.actions.push(a);
            ep.targets.push(env.sim().gripper_target());
            n += 1;
            let done = s.done();
            o = s.obs;
            if done {
                break;
            }
        }
        episodes.push(ep);
        seed += 1;
    }
    Ok(episodes)
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Env { actions, repeats, envs } => bench_env(actions, repeats.max(1), envs.max(1)),
        BenchCommand::Agent { iters, train_steps, config } => {
            bench_agent(iters.max(10), train_steps, &config)
        }
    }
}

fn bench_env(total: usize, repeats: usize, n_envs: usize) -> Result<()> {
    let episodes = record(total)?;
    let cond = Condition::nominal();
    let mut sim = sim::Sim::load_default()?;
    let mut env = PushEnv::new()?;
    let (mut raw, mut wrapped) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        let t = Instant::now();
        for ep in &episodes {
            sim.set_initial_state(&ep.start);
            for target in &ep.targets {
                sim.set_gripper_target(*target);
                sim.step_raw(sim::PHYSICS_STEPS_PER_ACTION);
            }
        }
        raw.push(t.elapsed().as_secs_f64() / total as f64);
        let t = Instant::now();
        for (seed, ep) in episodes.iter().enumerate() {
            env.reset_to(&ep.start, &cond, seed as u64)?;
            for &a in &ep.actions {
                std::hint::black_box(env.step(a)?);
            }
        }
        wrapped.push(t.elapsed().as_secs_f64() / total as f64);
    }
    let (raw, wrapped) = (median(raw), median(wrapped));

    let vec_throughput = |threads: usize| -> Result<f64> {
        let mut v = VecEnv::new(n_envs, threads, ActionSet::Planar9)?;
        let conds = vec![cond.clone(); n_envs];
        let mut seeds: Vec<u64> = (0..n_envs as u64).collect();
        v.reset_all(&seeds, &conds)?;
        let mut policies: Vec<RandomPolicy> =
            (0..n_envs).map(|_| RandomPolicy::new(ActionSet::Planar9)).collect();
        for (p, s) in policies.iter_mut().zip(&seeds) {
            p.reset(*s);
        }
        let mut obs = vec![vec![0.0f32; task::obs::OBS_DIM]; n_envs];
        let rounds = (total / n_envs).max(1);
        let mut samples = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            for _ in 0..rounds {
                let acts: Vec<usize> = policies.iter_mut().zip(&obs).map(|(p, o)| p.act(o)).collect();
                for (i, s) in v.step_all(&acts).into_iter().enumerate() {
                    let s = s?;
                    if s.done() {
                        seeds[i] += n_envs as u64;
                        obs[i] = v.reset_one(i, seeds[i], &cond)?;
                        policies[i].reset(seeds[i]);
                    } else {
                        obs[i] = s.obs;
                    }
                }
            }
            samples.push((rounds * n_envs) as f64 / t.elapsed().as_secs_f64());
        }
        Ok(median(samples))
    };
    let one = vec_throughput(1)?;
    let two = vec_throughput(2)?;
    // The machine's own 2-core ceiling, measured now: raw physics on 1 vs 2 independent threads.
    let raw_rate = |threads: usize| -> Result<f64> {
        let per = (total / threads).max(1);
        let mut samples = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            std::thread::scope(|s| -> Result<()> {
                let handles: Vec<_> = (0..threads)
                    .map(|k| {
                        s.spawn(move || -> Result<()> {
                            let mut sim = sim::Sim::load_default()?;
                            sim.set_initial_state(&PushEnv::draw_start(k as u64, &Condition::nominal()));
                            for i in 0..per {
                                let x = 0.1 * ((i % 20) as f64 / 10.0 - 1.0);
                                sim.set_gripper_target([x, -0.15, 0.025]);
                                sim.step_raw(sim::PHYSICS_STEPS_PER_ACTION);
                            }
                            Ok(())
                        })
                    })
                    .collect();
                for h in handles {
                    h.join().expect("bench thread")?;
                }
                Ok(())
            })?;
            samples.push((per * threads) as f64 / t.elapsed().as_secs_f64());
        }
        Ok(median(samples))
    };
    let ceiling = raw_rate(2)? / raw_rate(1)?;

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

fn bench_agent(iters: usize, train_steps: u64, config: &std::path::Path) -> Result<()> {
    use agent::bench::{sgemm_gflops, time_updates, update_floor_us};
    let obs = task::obs::OBS_DIM;
    let n_actions = ActionSet::Planar9.len();
    let gflops = sgemm_gflops(256, 50);
    let threads = crate::gemm_threads::in_effect();
    println!(
        "pushbench bench agent — {threads} thread(s) for matrix products ({}; `{}=1` for one), sgemm {gflops:.1} GFLOP/s (256³, measured now)",
        crate::gemm_threads::VAR,
        crate::gemm_threads::VAR
    );
    println!("| measurement | value | floor | ratio |");
    println!("| --- | --- | --- | --- |");
    let mut update_256 = 0.0;
    for hidden in [vec![256, 256], vec![64, 64]] {
        let t = time_updates(&hidden, 256, obs, n_actions, iters)?;
        let floor = update_floor_us(t.flops_per_update, gflops);
        println!(
            "| DQN update, batch 256, {obs}→{hidden:?}→{n_actions} | {:.0} µs | {floor:.0} µs ({:.1} MFLOP) | {:.2} × FLOP floor |",
            t.us_per_update,
            t.flops_per_update as f64 / 1e6,
            t.us_per_update / floor
        );
        println!("| greedy action (1 obs), {hidden:?} | {:.1} µs | | |", t.us_per_action);
        if hidden[0] == 256 {
            update_256 = t.us_per_update;
        }
    }

    // End to end: the real trainer on push-v1.
    let mut cfg = agent::DqnConfig::from_toml_file(config)?;
    cfg.total_timesteps = train_steps.max(cfg.learning_starts + 1000);
    let mut env = PushEnv::new()?;
    let mut trainer = agent::Trainer::new(&cfg, task::obs::OBS_DIM, n_actions, 0)?;
    let warm = cfg.learning_starts + 500;
    trainer.run_until(&mut env, &cond_nominal(), warm, |_| {})?;
    let t = Instant::now();
    trainer.run_until(&mut env, &cond_nominal(), cfg.total_timesteps, |_| {})?;
    let steps = (cfg.total_timesteps - warm) as f64;
    let sps = steps / t.elapsed().as_secs_f64();
    // Floors: physics alone (20 raw mj_step per env step), and updates alone.
    let mut sim = sim::Sim::load_default()?;
    sim.set_initial_state(&PushEnv::draw_start(0, &Condition::nominal()));
    let t = Instant::now();
    for _ in 0..2000 {
        sim.step_raw(sim::PHYSICS_STEPS_PER_ACTION);
    }
    let physics_us = t.elapsed().as_secs_f64() * 1e6 / 2000.0;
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
    // the same command.
    println!(
        "| training SPS ({:?}, batch {}, train_freq {}) | {sps:.0} env steps/s | {floor_sps:.0} (physics {physics_us:.0} µs + updates {update_us_per_step:.0} µs per step) | {:.2} × floor |",
        cfg.hidden,
        cfg.batch_size,
        cfg.train_freq,
        sps / floor_sps,
    );
    Ok(())
}

fn cond_nominal() -> Condition {
    Condition::nominal()
}
