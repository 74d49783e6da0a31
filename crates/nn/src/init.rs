//! Initialisers: the draws a fresh layer's parameters and a noisy layer's noise are made of.
//!
//! Why one home: a checkpoint's bytes are a function of the seed, so each rule (how many
//! uniforms a draw takes, which bound) is written once and every layer uses it.

use rand::Rng;

/// torch's default bound for `nn.Linear` and `nn.Conv2d`: weights and biases uniform in
/// ±1/√fan_in (a fan-in of 0 is taken as 1).
pub fn fan_in_bound(fan_in: usize) -> f32 {
    1.0 / (fan_in.max(1) as f32).sqrt()
}

/// One standard normal draw by Box–Muller (two uniforms per draw, the sine half discarded, so a
/// draw's RNG consumption is fixed and the stream position is a function of the draw count).
pub fn standard_normal<R: Rng>(rng: &mut R) -> f32 {
    // 1 − u ∈ (0, 1]: the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed::stream_rng;

    #[test]
    fn standard_normal_has_unit_moments() {
        let mut rng = stream_rng(3, 77);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| f64::from(standard_normal(&mut rng))).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let within_one = xs.iter().filter(|x| x.abs() < 1.0).count() as f64 / n as f64;
        // Standard errors: mean 0.0022, variance 0.0032; P(|z| < 1) = 0.6827 ± 0.001.
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.015, "mean {mean} var {var}");
        assert!((within_one - 0.6827).abs() < 0.005, "{within_one}");
    }

    #[test]
    fn the_bound_is_one_over_the_root_of_the_fan_in() {
        assert_eq!(fan_in_bound(4), 0.5);
        assert_eq!(fan_in_bound(0), 1.0);
    }
}
