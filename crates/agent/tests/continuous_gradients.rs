//! Critic, actor and SAC-objective gradients against f64 finite differences of an independent
//! f64 forward pass (loops, no GEMM), as the DQN's MLP gradient check does.

use agent::continuous::{Actor, ActorKind, Critic};
use agent::mlp::Mlp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Straightforward f64 forward pass of an MLP's layout with parameters `p`.
fn reference(mlp: &Mlp, p: &[f64], x: &[f64]) -> Vec<f64> {
    let mut x = x.to_vec();
    let n = mlp.layers().len();
    for (i, l) in mlp.layers().iter().enumerate() {
        let y: Vec<f64> = (0..l.fan_out)
            .map(|o| {
                let s = p[l.bias_offset + o]
                    + (0..l.fan_in).map(|j| p[l.weight_offset + o * l.fan_in + j] * x[j]).sum::<f64>();
                if i + 1 < n { s.max(0.0) } else { s }
            })
            .collect();
        x = y;
    }
    x
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// Worst relative error of `analytic` against central differences of `f` around `x0`.
fn worst_error(x0: &[f64], analytic: &[f32], f: impl Fn(&[f64]) -> f64) -> f64 {
    let h = 1e-6;
    let mut worst = 0.0f64;
    for i in 0..x0.len() {
        let mut x = x0.to_vec();
        x[i] += h;
        let up = f(&x);
        x[i] -= 2.0 * h;
        let down = f(&x);
        let numeric = (up - down) / (2.0 * h);
        worst = worst.max((numeric - f64::from(analytic[i])).abs() / (1e-3 + numeric.abs()));
    }
    worst
}

const B: usize = 5;
const D: usize = 3;
const K: usize = 2;
const SCALE: [f32; D] = [2.0, 0.5, 1.0];

fn problem() -> (Vec<f32>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let obs = (0..B * D).map(|_| rng.random_range(-1.5..1.5)).collect();
    let actions = (0..B * K).map(|_| rng.random_range(-0.9..0.9)).collect();
    (obs, actions)
}

fn critic_input(obs: &[f64], actions: &[f64], b: usize) -> Vec<f64> {
    let mut x: Vec<f64> = (0..D).map(|j| obs[b * D + j] * f64::from(SCALE[j])).collect();
    x.extend_from_slice(&actions[b * K..(b + 1) * K]);
    x
}

#[test]
fn critic_parameter_and_action_gradients_match_finite_differences() {
    let (obs, actions) = problem();
    let targets = [0.3f32, -1.2, 0.8, 2.0, -0.1];
    let mut critic = Critic::new(D, K, &[7, 6], 1e-3, 1e-8, B, &SCALE, 3);
    let mut td = vec![0.0; B];
    critic.loss_and_gradient(&obs, &actions, &targets, &mut td);
    let grads = critic.net().grads().to_vec();
    let mlp = critic.net().mlp.clone();
    let (o64, a64) = (to64(&obs), to64(&actions));
    let loss = |p: &[f64]| {
        (0..B)
            .map(|b| (reference(&mlp, p, &critic_input(&o64, &a64, b))[0] - f64::from(targets[b])).powi(2))
            .sum::<f64>()
            / B as f64
    };
    let params = to64(mlp.params());
    let worst = worst_error(&params, &grads, loss);
    assert!(worst < 1e-3, "critic parameter gradient: worst relative error {worst}");

    // ∂(Σ_b w_b Q(s_b, a_b))/∂a against differences in the actions.
    let weights = [0.5f32, -1.0, 2.0, 0.25, -0.75];
    let mut q = vec![0.0; B];
    critic.values(&obs, &actions, B, &mut q);
    let mut dq_da = vec![0.0; B * K];
    critic.action_gradient(&weights, &mut dq_da);
    let weighted = |a: &[f64]| {
        (0..B)
            .map(|b| f64::from(weights[b]) * reference(&mlp, &params, &critic_input(&o64, a, b))[0])
            .sum::<f64>()
    };
    let worst = worst_error(&a64, &dq_da, weighted);
    assert!(worst < 1e-3, "critic action gradient: worst relative error {worst}");
    assert!(dq_da.iter().any(|g| g.abs() > 1e-3), "a non-trivial gradient: {dq_da:?}");
}

#[test]
fn deterministic_actor_gradient_through_tanh_matches_finite_differences() {
    let (obs, _) = problem();
    let mut actor = Actor::new(ActorKind::Deterministic, D, K, &[6, 5], 1e-3, 1e-8, B, &SCALE, 4);
    // Make some outputs large so the tanh saturates partly.
    for p in actor.net_mut().mlp.params_mut().iter_mut() {
        *p *= 2.5;
    }
    let c: Vec<f32> = (0..B * K).map(|i| ((i * 7 % 5) as f32 - 2.0) * 0.3).collect();
    let mut a = vec![0.0; B * K];
    actor.mean_action(&obs, B, &mut a);
    actor.backward_deterministic(B, &c);
    let grads = actor.net().grads().to_vec();
    let mlp = actor.net().mlp.clone();
    let o64 = to64(&obs);
    let objective = |p: &[f64]| {
        (0..B)
            .map(|b| {
                let x: Vec<f64> = (0..D).map(|j| o64[b * D + j] * f64::from(SCALE[j])).collect();
                let f = reference(&mlp, p, &x);
                (0..K).map(|j| f64::from(c[b * K + j]) * f[j].tanh()).sum::<f64>()
            })
            .sum()
    };
    let worst = worst_error(&to64(mlp.params()), &grads, objective);
    assert!(worst < 1e-3, "deterministic actor gradient: worst relative error {worst}");
}

/// f64 reference of the squashed Gaussian's log-probability, written from the density of
/// `a = tanh(u)`: `log N(u; μ, σ) − log(1 − tanh² u)` (the naive form, fine for moderate u).
fn reference_log_prob(mu: f64, log_std: f64, u: f64) -> f64 {
    let std = log_std.exp();
    let z = (u - mu) / std;
    -0.5 * z * z - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln() - (1.0 - u.tanh().powi(2)).ln()
}

/// The SAC actor objective `mean_b [α log π(a_b|s_b) − min(Q_1, Q_2)(s_b, a_b)]` with ε fixed,
/// differentiated through the critics, the squashing and the log-probability correction.
#[test]
fn sac_actor_objective_gradient_matches_finite_differences() {
    let (obs, _) = problem();
    let (lo, hi) = (-5.0f32, 2.0f32);
    let alpha = 0.3f32;
    let mut actor = Actor::new(
        ActorKind::Gaussian { log_std_min: lo, log_std_max: hi },
        D,
        K,
        &[6, 5],
        1e-3,
        1e-8,
        B,
        &SCALE,
        5,
    );
    let mut critics = [
        Critic::new(D, K, &[7], 1e-3, 1e-8, B, &SCALE, 8),
        Critic::new(D, K, &[7], 1e-3, 1e-8, B, &SCALE, 9),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let eps: Vec<f32> = (0..B * K).map(|_| rng.random_range(-2.0..2.0)).collect();
    let mut a = vec![0.0; B * K];
    let mut logp = vec![0.0; B];
    actor.sample(&obs, B, &eps, &mut a, &mut logp);
    // The learner's computation, through the public pieces.
    let mut q = [vec![0.0; B], vec![0.0; B]];
    for (c, qc) in critics.iter_mut().zip(&mut q) {
        c.values(&obs, &a, B, qc);
    }
    // Shift the second critic's output bias by the median gap so each critic is the smaller
    // on some rows (both branches of the minimum are exercised).
    let mut gaps: Vec<f32> = (0..B).map(|b| q[1][b] - q[0][b]).collect();
    gaps.sort_by(f32::total_cmp);
    let out_bias = critics[1].net().mlp.params().len() - 1;
    critics[1].net_mut().mlp.params_mut()[out_bias] -= gaps[B / 2] + 1e-3;
    critics[1].values(&obs, &a, B, &mut q[1]);
    let pick: Vec<usize> = (0..B).map(|b| usize::from(q[1][b] < q[0][b])).collect();
    assert!(pick.contains(&0) && pick.contains(&1), "both critics win some rows: {pick:?}");
    let mut dl_da = vec![0.0; B * K];
    for (c, critic) in critics.iter_mut().enumerate() {
        let w: Vec<f32> = pick.iter().map(|&p| if p == c { -1.0 / B as f32 } else { 0.0 }).collect();
        let mut g = vec![0.0; B * K];
        critic.action_gradient(&w, &mut g);
        for (x, y) in dl_da.iter_mut().zip(g) {
            *x += y;
        }
    }
    actor.backward_gaussian(B, &eps, &dl_da, &[alpha / B as f32; B]);
    let grads = actor.net().grads().to_vec();

    let mlp = actor.net().mlp.clone();
    let cm: Vec<(Mlp, Vec<f64>)> =
        critics.iter().map(|c| (c.net().mlp.clone(), to64(c.net().mlp.params()))).collect();
    let o64 = to64(&obs);
    let (lo64, hi64) = (f64::from(lo), f64::from(hi));
    let objective = |p: &[f64]| {
        let mut total = 0.0;
        for b in 0..B {
            let x: Vec<f64> = (0..D).map(|j| o64[b * D + j] * f64::from(SCALE[j])).collect();
            let out = reference(&mlp, p, &x);
            let mut act = vec![0.0; K];
            let mut lp = 0.0;
            for j in 0..K {
                let log_std = lo64 + 0.5 * (hi64 - lo64) * (out[K + j].tanh() + 1.0);
                let u = out[j] + log_std.exp() * f64::from(eps[b * K + j]);
                act[j] = u.tanh();
                lp += reference_log_prob(out[j], log_std, u);
            }
            let q_min = cm
                .iter()
                .map(|(m, cp)| {
                    let mut xi: Vec<f64> = x.clone();
                    xi.extend_from_slice(&act);
                    reference(m, cp, &xi)[0]
                })
                .fold(f64::INFINITY, f64::min);
            total += f64::from(alpha) * lp - q_min;
        }
        total / B as f64
    };
    let p0 = to64(mlp.params());
    // The f32 log-probabilities agree with the reference too.
    for b in 0..B {
        let x: Vec<f64> = (0..D).map(|j| o64[b * D + j] * f64::from(SCALE[j])).collect();
        let out = reference(&mlp, &p0, &x);
        let lp: f64 = (0..K)
            .map(|j| {
                let log_std = lo64 + 0.5 * (hi64 - lo64) * (out[K + j].tanh() + 1.0);
                reference_log_prob(out[j], log_std, out[j] + log_std.exp() * f64::from(eps[b * K + j]))
            })
            .sum();
        assert!(
            (lp - f64::from(logp[b])).abs() < 1e-4 * (1.0 + lp.abs()),
            "log π row {b}: {} vs {lp}",
            logp[b]
        );
    }
    let worst = worst_error(&p0, &grads, objective);
    assert!(worst < 2e-3, "SAC actor gradient: worst relative error {worst}");
}

/// The stable `log(1 − tanh² u)` agrees with the naive form where that is finite and stays
/// finite (≈ 2 log 2 − 2|u|) where `tanh u` rounds to ±1.
#[test]
fn squashing_correction_is_stable() {
    use agent::continuous::nets::log_one_minus_tanh_sq;
    for u in [-3.0f64, -0.5, 0.0, 0.1, 2.0, 4.0] {
        let naive = (1.0 - u.tanh().powi(2)).ln();
        assert!((f64::from(log_one_minus_tanh_sq(u as f32)) - naive).abs() < 1e-5, "u = {u}");
    }
    for u in [20.0f32, -50.0, 200.0] {
        let v = log_one_minus_tanh_sq(u);
        let asymptote = 2.0 * std::f32::consts::LN_2 - 2.0 * u.abs();
        assert!(v.is_finite() && (v - asymptote).abs() < 1e-3 * asymptote.abs(), "u = {u}: {v}");
        assert_eq!(1.0 - u.tanh().powi(2), 0.0, "the naive form would be log 0 at u = {u}");
    }
}
