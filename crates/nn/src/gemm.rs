//! The one matrix product every layer runs on: `matrixmultiply::sgemm` on strided slices.
//!
//! Why one home: each layer's forward and backward product, the convolutions' im2col products
//! and the bench's floor go through [`gemm`], so what the floor measures is what the layers
//! call. With matrixmultiply's threading each thread computes whole rows of C, so every sum
//! keeps its order for any thread count: the bytes do not depend on it.

use rand::Rng;
use std::time::Instant;

/// matrixmultiply's sgemm k-block (its `S_KC` default): a product with at most this many terms
/// per element is summed in one pass of the kernel and added to C once.
pub const SGEMM_K_BLOCK: usize = 256;

/// `C ← A·B + β·C` for row-major-or-strided `A` (m×k), `B` (k×n), `C` (m×n), bounds-checked.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    (rsa, csa): (usize, usize),
    b: &[f32],
    (rsb, csb): (usize, usize),
    beta: f32,
    c: &mut [f32],
    (rsc, csc): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(k == 0 || last(m, k, rsa, csa) < a.len(), "gemm: A out of bounds");
    assert!(k == 0 || last(k, n, rsb, csb) < b.len(), "gemm: B out of bounds");
    assert!(last(m, n, rsc, csc) < c.len(), "gemm: C out of bounds");
    let s = |x: usize| x as isize;
    // SAFETY: the asserts above keep every strided index sgemm touches inside the slices; `c`
    // is a unique borrow, so it does not alias `a` or `b`.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            s(rsa),
            s(csa),
            b.as_ptr(),
            s(rsb),
            s(csb),
            beta,
            c.as_mut_ptr(),
            s(rsc),
            s(csc),
        );
    }
}

/// Dot product with 8 independent partial sums (so it vectorises; fixed order, deterministic).
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// Single-threaded sgemm rate in GFLOP/s on an `n × n × n` product (best of `reps`).
pub fn sgemm_gflops(n: usize, reps: usize) -> f64 {
    let mut rng = crate::seed::stream_rng(0, 98);
    let a: Vec<f32> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let b: Vec<f32> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut c = vec![0.0f32; n * n];
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let start = Instant::now();
        gemm((n, n, n), &a, (n, 1), &b, (n, 1), 0.0, &mut c, (n, 1));
        best = best.min(start.elapsed().as_secs_f64());
        std::hint::black_box(&c);
    }
    2.0 * (n as f64).powi(3) / best / 1e9
}

/// The GEMM floor of one update in µs: `flops / (gflops · 10⁹)`.
pub fn update_floor_us(flops_per_update: u64, gflops: f64) -> f64 {
    flops_per_update as f64 / (gflops * 1e9) * 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_measures_a_positive_rate_and_divides_by_it() {
        assert!(sgemm_gflops(32, 2) > 0.0);
        assert!((update_floor_us(2_000, 1.0) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn gemm_is_the_definition_on_strided_views() {
        // A (2×3) · Bᵀ where B is stored 2×3: C = A·Bᵀ through B's strides, plus β·C.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = [1.0, 0.0, -1.0, 2.0, 1.0, 0.0];
        let mut c = [1.0; 4];
        gemm((2, 3, 2), &a, (3, 1), &b, (1, 3), 0.5, &mut c, (2, 1));
        assert_eq!(c, [1.0 - 3.0 + 0.5, 2.0 + 2.0 + 0.5, 4.0 - 6.0 + 0.5, 8.0 + 5.0 + 0.5]);
        assert_eq!(dot(&[1.0; 11], &[2.0; 11]), 22.0);
    }
}
