//! Timing of the DQN update and of greedy action selection, and the GEMM-rate floor.
//!
//! Why: the harness reports how far the update is from what the machine's matrix multiply
//! allows. The floor is `FLOPs of one update ÷ sgemm rate`, with the update's FLOPs being the
//! online forward, the backward (`δᵀX` for every layer, `δW` for all but the first) and the
//! target forward (plus an online forward of s' with double-Q), on the network the config
//! builds: its output layer is as wide as its head reads (`A·K` for C51 and HL-Gauss, plus `K`
//! for dueling's value). Elementwise work (bias, ReLU, LayerNorm, the noisy layers' effective
//! weights, softmax, loss, Adam) and the prioritized sampler are not counted, so the floor is a
//! lower bound. No timing is asserted in tests.

pub use nn::gemm::{sgemm_gflops, update_floor_us};

use crate::dqn::Dqn;
use crate::dqn::config::DqnConfig;
use crate::error::AgentError;
use crate::seeding::stream_rng;
use gym::Policy;
use nn::mlp::Mlp;
use rand::Rng;
use replay::replay::ReplayBuffer;
use std::time::Instant;

/// Measured cost of the update and of one greedy action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateTiming {
    /// Mean wall-clock µs of one DQN gradient step (sample, target forward, forward, backward,
    /// clip, Adam).
    pub us_per_update: f64,
    /// Mean µs of one single-observation greedy action (forward of batch 1 + argmax).
    pub us_per_action: f64,
    /// GEMM FLOPs of one update (see [`update_flops`]).
    pub flops_per_update: u64,
    /// Updates timed.
    pub iters: usize,
}

/// GEMM FLOPs of one plain-DQN update (online forward + backward + target forward).
pub fn update_flops(hidden: &[usize], batch: usize, obs_dim: usize, n_actions: usize) -> u64 {
    update_flops_of(&Mlp::new(obs_dim, hidden, n_actions, 0), batch)
}

/// The one FLOP formula of an update: online forward + backward + target forward of `mlp`.
fn update_flops_of(mlp: &Mlp, batch: usize) -> u64 {
    2 * mlp.forward_flops(batch) + mlp.backward_flops(batch)
}

/// Times `iters` plain-DQN updates (default hyperparameters, Huber, clip 10, hard target) on
/// a replay buffer of 10 000 random transitions, after 5 warm-up updates, with as many threads
/// as matrixmultiply was given (`pushbench bench agent` prints how many).
pub fn time_updates(
    hidden: &[usize],
    batch: usize,
    obs_dim: usize,
    n_actions: usize,
    iters: usize,
) -> Result<UpdateTiming, AgentError> {
    let config = DqnConfig { hidden: hidden.to_vec(), batch_size: batch, ..DqnConfig::default() };
    time_updates_for(&config, obs_dim, n_actions, iters)
}

/// Times `iters` updates of the learner `config` describes (its network, head, batch, loss,
/// input scaling, double-Q, target kind, sampler) on a replay buffer of 10 000 random transitions, after 5
/// warm-up updates, with as many threads as matrixmultiply was given; and single-observation
/// greedy actions. `pushbench bench train` runs it in a child process with one product thread
/// for the sequential floor.
pub fn time_updates_for(
    config: &DqnConfig,
    obs_dim: usize,
    n_actions: usize,
    iters: usize,
) -> Result<UpdateTiming, AgentError> {
    let mut dqn = Dqn::new(config, obs_dim, n_actions, 0)?;
    let mut rng = stream_rng(0, 99);
    // A prioritized sampler is as wide as the config's buffer; its first 10 000 rows are filled.
    let rows = 10_000;
    let capacity = if config.prioritized().is_some() { config.replay.capacity.max(rows) } else { rows };
    let layout = crate::learner::LearnerConfig::obs_layout(config, obs_dim);
    let mut replay = ReplayBuffer::with_layout(capacity, layout);
    let mut observation = RandomObservations::new(layout);
    let mut obs = observation.reset(&mut rng);
    for t in 0..rows {
        let next = observation.step(&mut rng);
        let done = t % 200 == 199;
        replay.push(&obs, rng.random_range(0..n_actions), rng.random_range(-1.0..1.0), &next, false, done)?;
        obs = if done { observation.reset(&mut rng) } else { next };
    }
    for _ in 0..5 {
        dqn.update(&replay, &mut rng);
    }
    let start = Instant::now();
    for _ in 0..iters {
        dqn.update(&replay, &mut rng);
    }
    let us_per_update = start.elapsed().as_secs_f64() * 1e6 / iters.max(1) as f64;
    let mut policy = dqn.greedy_policy();
    let n_actions_timed = (iters * 20).max(100);
    let mut sink = 0usize;
    let start = Instant::now();
    for k in 0..n_actions_timed {
        obs[k % obs_dim] += 1e-3;
        let action = policy.act(&obs).map_err(|e| AgentError::Env(e.into()))?;
        sink = sink.wrapping_add(action.index().unwrap_or(0));
    }
    let us_per_action = start.elapsed().as_secs_f64() * 1e6 / n_actions_timed as f64;
    std::hint::black_box(sink);
    let flops_per_update = config_update_flops(config, obs_dim, n_actions);
    Ok(UpdateTiming { us_per_update, us_per_action, flops_per_update, iters })
}

/// GEMM FLOPs of one update of the learner `config` describes: [`update_flops`] on its real
/// output width (the head's), plus an online forward of s' with double-Q; with a pixel encoder,
/// its passes too ([`crate::MlpQNetwork::encoder_update_flops`]).
pub fn config_update_flops(config: &DqnConfig, obs_dim: usize, n_actions: usize) -> u64 {
    let spec = crate::dqn::mlp_spec(config, obs_dim, n_actions);
    let batch = config.batch_size;
    let Ok(net) = crate::MlpQNetwork::with_encoder(&spec, 0) else { return 0 };
    let mlp = Mlp::new(net.mlp().sizes()[0], &config.hidden, net.head().raw_width(), 0);
    let flops = update_flops_of(&mlp, batch) + net.encoder_update_flops(batch);
    if config.double_q {
        flops + mlp.forward_flops(batch) + net.encoder().map_or(0, |e| e.forward_flops(batch))
    } else {
        flops
    }
}

/// Random observations of a layout for the timed replay: vector values uniform in ±1, and with
/// an image, random frames stacked as an environment stacks them (the replay checks that).
struct RandomObservations {
    layout: gym::ObsLayout,
    frames: std::collections::VecDeque<Vec<u8>>,
}

impl RandomObservations {
    fn new(layout: gym::ObsLayout) -> Self {
        Self { layout, frames: std::collections::VecDeque::new() }
    }

    fn row<R: Rng>(&self, rng: &mut R) -> Vec<f32> {
        let mut row: Vec<f32> = (0..self.layout.vector).map(|_| rng.random_range(-1.0..1.0)).collect();
        if let Some(image) = self.layout.image {
            for p in 0..image.height * image.width {
                for frame in &self.frames {
                    row.extend(frame[3 * p..3 * p + 3].iter().map(|&b| f32::from(b)));
                }
            }
        }
        row
    }

    fn frame<R: Rng>(&self, rng: &mut R) -> Vec<u8> {
        let n = self.layout.image.map_or(0, |i| i.frame_len());
        (0..n).map(|_| rng.random::<u8>()).collect()
    }

    fn reset<R: Rng>(&mut self, rng: &mut R) -> Vec<f32> {
        let first = self.frame(rng);
        let k = self.layout.image.map_or(0, |i| i.frames);
        self.frames = std::iter::repeat_n(first, k).collect();
        self.row(rng)
    }

    fn step<R: Rng>(&mut self, rng: &mut R) -> Vec<f32> {
        if self.layout.image.is_some() {
            let next = self.frame(rng);
            self.frames.pop_front();
            self.frames.push_back(next);
        }
        self.row(rng)
    }
}

/// The learners `pushbench bench agent` times beside plain DQN, one per head, loss and layer
/// (plus Rainbow's six parts together), each on the `[256, 256]` network at batch 256:
/// `(row name, config)`. The distributional supports are configs/rainbow.toml's.
pub fn stabilizer_variants() -> Result<Vec<(&'static str, DqnConfig)>, AgentError> {
    let base = "hidden = [256, 256]\nbatch_size = 256\n";
    let rows = [
        ("dueling", "head = \"dueling\"\n"),
        ("C51 (51 atoms)", "value = \"c51\"\natoms = 51\nv_min = -2.0\nv_max = 6.0\n"),
        ("HL-Gauss (51 bins)", "value = \"hl_gauss\"\nbins = 51\nv_min = -2.0\nv_max = 6.0\n"),
        ("LayerNorm", "layer_norm = true\n"),
        ("noisy nets", "[exploration]\nkind = \"noisy\"\nsigma0 = 0.5\n"),
        (
            "Rainbow (all six parts)",
            "double_q = true\nn_step = 3\nhead = \"dueling\"\nvalue = \"c51\"\natoms = 51\nv_min = -2.0\n\
             v_max = 6.0\n[replay]\nenabled = true\ncapacity = 100000\nkind = \"prioritized\"\nalpha = 0.5\n\
             beta_start = 0.4\nbeta_end = 1.0\npriority_eps = 1e-6\n[exploration]\nkind = \"noisy\"\nsigma0 = 0.5\n",
        ),
    ];
    rows.into_iter()
        .map(|(name, patch)| Ok((name, DqnConfig::from_toml_str(&format!("{base}{patch}"))?)))
        .collect()
}

/// What prioritized replay adds to an update, timed alone: drawing a batch's indices from the
/// sum tree with their importance weights, and the priority update after the step (gathering
/// the rows is the same work as uniform sampling, so it is not part of it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorityTiming {
    /// Mean µs of one batch's draw plus its priority update.
    pub us_per_update: f64,
    /// Batches timed.
    pub iters: usize,
}

/// Times `iters` rounds of drawing `batch` rows by priority and updating their priorities, on a
/// full buffer of `capacity` rows, α 0.5, β 0.4, after 5 warm-up rounds.
pub fn time_priority_work(
    capacity: usize,
    batch: usize,
    obs_dim: usize,
    iters: usize,
) -> Result<PriorityTiming, AgentError> {
    let mut rng = stream_rng(0, 97);
    let mut replay = ReplayBuffer::new(capacity, obs_dim);
    let obs = vec![0.5f32; obs_dim];
    for t in 0..capacity {
        replay.push(&obs, t % 9, 0.0, &obs, false, t % 200 == 199)?;
    }
    let mut per = replay::prioritized::PrioritizedReplay::new(capacity, 0.5, 1e-6)?;
    per.sync(&replay);
    let mut indices = vec![0usize; batch];
    let mut weights = vec![0f32; batch];
    let mut td = vec![0f32; batch];
    let mut round = |rng: &mut rand_chacha::ChaCha8Rng| -> Result<(), AgentError> {
        per.draw_into(&replay, rng, 0.4, &mut indices, &mut weights);
        for d in td.iter_mut() {
            *d = rng.random_range(-2.0f32..2.0);
        }
        Ok(per.update_priorities(&indices, &td)?)
    };
    for _ in 0..5 {
        round(&mut rng)?;
    }
    let start = Instant::now();
    for _ in 0..iters {
        round(&mut rng)?;
    }
    let us_per_update = start.elapsed().as_secs_f64() * 1e6 / iters.max(1) as f64;
    std::hint::black_box(&weights);
    Ok(PriorityTiming { us_per_update, iters })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flop_count_of_the_reference_update() {
        // 24→256→256→9, batch 256: forward 2·256·(24·256 + 256·256 + 256·9) = 37,945,344;
        // backward = 2·forward − first layer's δW (2·256·24·256 = 3,145,728).
        let forward = 2 * 256 * (24 * 256 + 256 * 256 + 256 * 9);
        let expected = forward + (2 * forward - 2 * 256 * 24 * 256) + forward;
        assert_eq!(update_flops(&[256, 256], 256, 24, 9), expected as u64);
    }

    /// The floor of a head counts its real output layer: C51's `A·K`, dueling's `K + A·K`,
    /// and double-Q's extra online forward; LayerNorm and noise add no GEMM work.
    #[test]
    fn flop_count_follows_the_head_width() {
        let forward = |out: usize| 2 * 256 * (24 * 256 + 256 * 256 + 256 * out);
        let update =
            |out: usize| (forward(out) + (2 * forward(out) - 2 * 256 * 24 * 256) + forward(out)) as u64;
        let variants: std::collections::BTreeMap<_, _> = stabilizer_variants().unwrap().into_iter().collect();
        let flops = |name: &str| config_update_flops(&variants[name], 24, 9);
        assert_eq!(flops("dueling"), update(10));
        assert_eq!(flops("C51 (51 atoms)"), update(9 * 51));
        assert_eq!(flops("HL-Gauss (51 bins)"), update(9 * 51));
        assert_eq!(flops("LayerNorm"), update(9));
        assert_eq!(flops("noisy nets"), update(9));
        assert_eq!(flops("Rainbow (all six parts)"), update(51 + 9 * 51) + forward(51 + 9 * 51) as u64);
        let plain = DqnConfig { hidden: vec![256, 256], batch_size: 256, ..DqnConfig::default() };
        assert_eq!(config_update_flops(&plain, 24, 9), update_flops(&[256, 256], 256, 24, 9));
        for (name, c) in &variants {
            assert_ne!(c, &plain, "{name} is plain DQN");
        }
        let t = time_priority_work(1000, 32, 4, 3).unwrap();
        assert!(t.us_per_update > 0.0 && t.iters == 3);
    }

    #[test]
    fn timing_runs_and_reports_positive_numbers() {
        let t = time_updates(&[8], 4, 3, 2, 3).unwrap();
        assert!(t.us_per_update > 0.0 && t.us_per_action > 0.0 && t.iters == 3);
        assert!(sgemm_gflops(32, 2) > 0.0);
        assert!((update_floor_us(2_000, 1.0) - 2.0).abs() < 1e-12);
    }
}
