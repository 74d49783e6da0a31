//! The pixel encoder inside a Q-network: its gradient through the whole network against f64
//! finite differences, and a pixel network's checkpoint and training with a helper thread.

use crate::nets::mlp::{EncoderSpec, MlpQNetwork, MlpSpec};
use crate::nets::qnet::QNetwork;
use gym::ImageShape;
use nn::encoder::ConvLayer;
use nn::loss::Loss;
use nn::parallel::Crew;

const IMAGE: ImageShape = ImageShape { height: 7, width: 6, frames: 2 };
const LAYERS: [ConvLayer; 2] =
    [ConvLayer { filters: 4, kernel: 3, stride: 2 }, ConvLayer { filters: 3, kernel: 2, stride: 1 }];
const VECTOR: usize = 2;

fn network() -> MlpQNetwork {
    let mut spec = MlpSpec::plain(VECTOR + IMAGE.stacked_len(), vec![8], 3, 4);
    spec.encoder = Some(EncoderSpec { image: IMAGE, layers: LAYERS.to_vec() });
    spec.input_scale = vec![0.5, 2.0];
    MlpQNetwork::with_encoder(&spec, 11).unwrap()
}

/// Four observations: the vector, then pixel bytes as `f32`.
fn batch() -> (Vec<f32>, Vec<usize>, Vec<f32>) {
    let d = VECTOR + IMAGE.stacked_len();
    let obs = (0..4 * d)
        .map(|i| if i % d < VECTOR { (i % 7) as f32 * 0.3 - 1.0 } else { ((i * 37) % 256) as f32 })
        .collect();
    (obs, vec![0, 2, 1, 2], vec![0.4, -0.3, 1.1, 0.0])
}

/// The straightforward f64 loss of `flat` (the encoder's parameters, then the MLP's) on the
/// batch: loops for the convolutions, the MLP's layers, the mean squared TD error.
fn reference_loss(net: &MlpQNetwork, enc: &[f64], mlp: &[f64]) -> f64 {
    let e = net.encoder().unwrap();
    let (obs, actions, targets) = batch();
    let d = e.obs_dim();
    let mut total = 0.0;
    for (b, row) in obs.chunks_exact(d).enumerate() {
        let (mut w, mut c) = (IMAGE.width, IMAGE.channels());
        let mut x: Vec<f64> = row[VECTOR..].iter().map(|&p| f64::from(p) / 255.0).collect();
        for (s, &at) in e.shapes().iter().zip(e.offsets()) {
            let (oh, ow) = (s.out_h(), s.out_w());
            let mut y = vec![0.0; oh * ow * s.out_c];
            for oy in 0..oh {
                for ox in 0..ow {
                    for f in 0..s.out_c {
                        let mut acc = enc[at + s.weight_len() + f];
                        for ky in 0..s.kernel {
                            for kx in 0..s.kernel {
                                for ch in 0..c {
                                    let wi = ((f * s.kernel + ky) * s.kernel + kx) * c + ch;
                                    let xi = ((oy * s.stride + ky) * w + ox * s.stride + kx) * c + ch;
                                    acc += enc[at + wi] * x[xi];
                                }
                            }
                        }
                        y[(oy * ow + ox) * s.out_c + f] = acc.max(0.0);
                    }
                }
            }
            (w, c) = (ow, s.out_c);
            x = y;
        }
        let mut input: Vec<f64> = vec![f64::from(row[0]) * 0.5, f64::from(row[1]) * 2.0];
        input.extend(x);
        let layers = net.mlp().layers();
        for (i, l) in layers.iter().enumerate() {
            let mut y = vec![0.0; l.fan_out];
            for (o, yo) in y.iter_mut().enumerate() {
                let mut acc = mlp[l.bias_offset + o];
                for (j, xj) in input.iter().enumerate() {
                    acc += mlp[l.weight_offset + o * l.fan_in + j] * xj;
                }
                *yo = if i + 1 < layers.len() { acc.max(0.0) } else { acc };
            }
            input = y;
        }
        total += Loss::Mse.value(input[actions[b]] - f64::from(targets[b]));
    }
    total / actions.len() as f64
}

#[test]
fn gradient_through_the_encoder_matches_f64_finite_differences() {
    let mut net = network();
    let (obs, actions, targets) = batch();
    let mut td = vec![0.0; 4];
    let (loss, _, mlp_grad) = net.loss_and_gradient(&obs, &actions, &targets, Loss::Mse, &mut td);
    let mlp_grad = mlp_grad.to_vec();
    let enc_grad = net.encoder_gradient().unwrap().to_vec();
    let enc: Vec<f64> = net.encoder().unwrap().params().iter().map(|&p| f64::from(p)).collect();
    let mlp: Vec<f64> = net.mlp().params().iter().map(|&p| f64::from(p)).collect();
    let base = reference_loss(&net, &enc, &mlp);

    assert!((base - f64::from(loss)).abs() < 1e-5 * base.max(1.0), "loss {loss} vs reference {base}");
    let h = 1e-6;
    let mut checked = 0;
    for (i, &g) in enc_grad.iter().enumerate() {
        let (mut plus, mut minus) = (enc.clone(), enc.clone());
        plus[i] += h;
        minus[i] -= h;
        let fd = (reference_loss(&net, &plus, &mlp) - reference_loss(&net, &minus, &mlp)) / (2.0 * h);
        assert!((f64::from(g) - fd).abs() < 1e-3 * fd.abs().max(1e-2), "encoder param {i}: {g} vs {fd}");
        checked += usize::from(fd.abs() > 1e-4);
    }
    assert!(checked > enc_grad.len() / 4, "most encoder parameters carry gradient ({checked})");
    for (i, &g) in mlp_grad.iter().enumerate().step_by(3) {
        let (mut plus, mut minus) = (mlp.clone(), mlp.clone());
        plus[i] += h;
        minus[i] -= h;
        let fd = (reference_loss(&net, &enc, &plus) - reference_loss(&net, &enc, &minus)) / (2.0 * h);
        assert!((f64::from(g) - fd).abs() < 1e-3 * fd.abs().max(1e-2), "MLP param {i}: {g} vs {fd}");
    }
}

#[test]
fn a_pixel_network_checkpoints_and_trains_the_same_with_a_helper_thread() {
    let (obs, actions, targets) = batch();
    let settings = crate::nets::qnet::TdSettings { loss: Loss::Huber, max_grad_norm: 1.0, lr: 1e-2 };
    let train = |helped: bool| {
        let mut net = network();
        let crew = Crew::new();
        std::thread::scope(|scope| {
            let _release = crew.release_on_drop();
            if helped {
                scope.spawn(|| crew.help());
            }
            crew.lead(|| {
                for _ in 0..5 {
                    let mut td = vec![0.0; 4];
                    net.td_step(
                        &crate::nets::qnet::TdBatch::scalar(&obs, &actions, &targets),
                        &settings,
                        &mut td,
                    );
                }
            });
        });
        net
    };
    let (alone, helped) = (train(false), train(true));
    assert_eq!(alone.parameters(), helped.parameters(), "bytes independent of the threads");
    assert_ne!(alone.parameters(), network().parameters(), "training moved the parameters");
    let mut fresh = network();
    fresh.set_parameters(&alone.parameters()).unwrap();
    let (step, moments) = alone.optimizer_state();
    fresh.set_optimizer_state(step, &moments).unwrap();
    assert_eq!(fresh.parameters(), alone.parameters());
    assert!(
        alone.parameters().iter().any(|t| t.name == "encoder/conv1/weight" && t.shape == vec![3, 2, 2, 4])
    );
    let mut state_net = MlpQNetwork::new(&MlpSpec::plain(VECTOR + IMAGE.stacked_len(), vec![5], 3, 4), 1);
    let err = state_net.set_parameters(&alone.parameters()).unwrap_err().to_string();
    assert!(err.contains("tensor") || err.contains("shape"), "{err}");
}
