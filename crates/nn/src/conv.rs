//! A 2-D convolution for a pixel encoder, on the same matrix product as the MLP's linear layers.
//!
//! Why im2col: a convolution is the product of the input's patches with the filters, so laying
//! the patches out as rows (`im2col`) turns the forward pass, the weight gradient and the input
//! gradient into three calls of the one `gemm` the MLP uses, with its speed and its fixed sum
//! order. The layout is channels-last throughout: an input is `H × W × C` (an RGB frame as the
//! renderer writes it, stacked frames as more channels), an output `out_h × out_w × out_c`, and
//! a weight `[out_c, k, k, in_c]` (torch's `Conv2d` holds `[out_c, in_c, k, k]`: a checkpoint
//! converter must transpose). No padding.
//!
//! As in [`crate::mlp`], each step is split in two parts with fixed boundaries
//! ([`crate::parallel::split`]): images for im2col and col2im, output rows for the products,
//! filters for the weight gradient. Every value is the same sum in the same order whichever
//! thread ran its part, so the bytes do not depend on the thread count.

use crate::error::NnError;
use crate::gemm::gemm;
use crate::parallel::{split, split_point};

/// The shape of one convolution layer (square kernel, no padding).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    /// Input height, pixels.
    pub in_h: usize,
    /// Input width, pixels.
    pub in_w: usize,
    /// Input channels.
    pub in_c: usize,
    /// Output channels (filters).
    pub out_c: usize,
    /// Kernel side.
    pub kernel: usize,
    /// Stride, both axes.
    pub stride: usize,
}

impl ConvShape {
    /// A shape, refused when a size is 0 or the kernel does not fit the input.
    pub fn new(
        (in_h, in_w, in_c): (usize, usize, usize),
        out_c: usize,
        kernel: usize,
        stride: usize,
    ) -> Result<Self, NnError> {
        let shape = Self { in_h, in_w, in_c, out_c, kernel, stride };
        let bad = |reason: String| NnError::InvalidConfig { field: "conv".into(), reason };
        if [in_h, in_w, in_c, out_c, kernel, stride].contains(&0) {
            return Err(bad(format!("every size must be ≥ 1: {shape:?}")));
        }
        if kernel > in_h || kernel > in_w {
            return Err(bad(format!("a {kernel}×{kernel} kernel does not fit a {in_h}×{in_w} input")));
        }
        Ok(shape)
    }

    /// Output height.
    pub fn out_h(&self) -> usize {
        (self.in_h - self.kernel) / self.stride + 1
    }

    /// Output width.
    pub fn out_w(&self) -> usize {
        (self.in_w - self.kernel) / self.stride + 1
    }

    /// Output positions per image.
    pub fn positions(&self) -> usize {
        self.out_h() * self.out_w()
    }

    /// Values of one patch (a row of the im2col matrix): `k · k · in_c`.
    pub fn patch_len(&self) -> usize {
        self.kernel * self.kernel * self.in_c
    }

    /// Values of one input image.
    pub fn input_len(&self) -> usize {
        self.in_h * self.in_w * self.in_c
    }

    /// Values of one output image.
    pub fn output_len(&self) -> usize {
        self.positions() * self.out_c
    }

    /// Weights `[out_c, k, k, in_c]`.
    pub fn weight_len(&self) -> usize {
        self.out_c * self.patch_len()
    }

    /// Multiply-adds × 2 of one forward pass over `batch` images (the product; the bias and
    /// ReLU are not counted).
    pub fn forward_flops(&self, batch: usize) -> u64 {
        2 * (batch * self.positions() * self.patch_len() * self.out_c) as u64
    }
}

/// Each output position's patch as one row: `cols` is `(batch · positions) × patch_len`, a
/// row's values in `(ky, kx, c)` order, the weight's order.
pub fn im2col(shape: &ConvShape, input: &[f32], batch: usize, cols: &mut [f32]) {
    assert_eq!(input.len(), batch * shape.input_len(), "im2col: input length");
    assert_eq!(cols.len(), batch * shape.positions() * shape.patch_len(), "im2col: cols length");
    let per_image = shape.positions() * shape.patch_len();
    let cut = split_point(batch);
    let (first, second) = cols.split_at_mut(cut * per_image);
    split([(0, first), (cut, second)], |(start, cols): (usize, &mut [f32])| {
        for (i, image_cols) in cols.chunks_exact_mut(per_image).enumerate() {
            let image = &input[(start + i) * shape.input_len()..][..shape.input_len()];
            patches_of(shape, image, image_cols);
        }
    });
}

/// [`im2col`] of one image.
fn patches_of(shape: &ConvShape, image: &[f32], cols: &mut [f32]) {
    let (k, c, s) = (shape.kernel, shape.in_c, shape.stride);
    let row_len = k * c; // one kernel row of a patch is contiguous in a channels-last image
    let mut rows = cols.chunks_exact_mut(shape.patch_len());
    for oy in 0..shape.out_h() {
        for ox in 0..shape.out_w() {
            let patch = rows.next().expect("positions × patch_len rows");
            for ky in 0..k {
                let from = ((oy * s + ky) * shape.in_w + ox * s) * c;
                patch[ky * row_len..][..row_len].copy_from_slice(&image[from..from + row_len]);
            }
        }
    }
}

/// The forward pass over `batch` images: `out = cols · Wᵀ + b` (row-major
/// `(batch · positions) × out_c`, i.e. each image channels-last), then ReLU when `relu`.
/// `cols` receives the patches ([`im2col`]), which the backward pass reuses.
#[allow(clippy::too_many_arguments)]
pub fn conv_forward(
    shape: &ConvShape,
    weight: &[f32],
    bias: &[f32],
    input: &[f32],
    batch: usize,
    cols: &mut [f32],
    out: &mut [f32],
    relu: bool,
) {
    assert_eq!((weight.len(), bias.len()), (shape.weight_len(), shape.out_c), "conv_forward: parameters");
    assert_eq!(out.len(), batch * shape.output_len(), "conv_forward: output length");
    im2col(shape, input, batch, cols);
    let (rows, k, o) = (batch * shape.positions(), shape.patch_len(), shape.out_c);
    let cols: &[f32] = cols;
    let cut = split_point(rows);
    let (first, second) = out.split_at_mut(cut * o);
    split([(0, first), (cut, second)], |(start, out): (usize, &mut [f32])| {
        let n = out.len() / o;
        for row in out.chunks_exact_mut(o) {
            row.copy_from_slice(bias);
        }
        // out[rows] = cols[rows] · Wᵀ + out (the bias), Wᵀ as the strided view (1, k).
        gemm((n, k, o), &cols[start * k..], (k, 1), weight, (1, k), 1.0, out, (o, 1));
        if relu {
            for v in out.iter_mut() {
                *v = v.max(0.0);
            }
        }
    });
}

/// The backward pass after [`conv_forward`] on the same batch (`cols` its patches): turns
/// `d_out` (∂L/∂out) through the ReLU in place when `relu_out` (the forward's output) is given,
/// writes ∂L/∂W into `grad_w` and ∂L/∂b into `grad_b` (overwritten, each a sum over every
/// output position of the batch in order), and ∂L/∂input into `d_input` when given (a first
/// layer needs none), with `d_cols` as scratch (`cols`' size).
#[allow(clippy::too_many_arguments)]
pub fn conv_backward(
    shape: &ConvShape,
    weight: &[f32],
    cols: &[f32],
    batch: usize,
    relu_out: Option<&[f32]>,
    d_out: &mut [f32],
    grad_w: &mut [f32],
    grad_b: &mut [f32],
    d_input: Option<(&mut [f32], &mut [f32])>,
) {
    let (rows, k, o) = (batch * shape.positions(), shape.patch_len(), shape.out_c);
    assert_eq!(d_out.len(), rows * o, "conv_backward: d_out length");
    assert_eq!((grad_w.len(), grad_b.len()), (shape.weight_len(), o), "conv_backward: gradients");
    if let Some(out) = relu_out {
        for (g, &y) in d_out.iter_mut().zip(out) {
            *g = if y <= 0.0 { 0.0 } else { *g };
        }
    }
    let d_out: &[f32] = d_out;
    // ∂W[f, :] = Σ_rows ∂out[row, f] · cols[row, :], filters split in two fixed parts.
    let cut = split_point(o);
    let (gw0, gw1) = grad_w.split_at_mut(cut * k);
    let (gb0, gb1) = grad_b.split_at_mut(cut);
    split([(0, gw0, gb0), (cut, gw1, gb1)], |(first, gw, gb): (usize, &mut [f32], &mut [f32])| {
        let filters = gb.len();
        gemm((filters, rows, k), &d_out[first..], (1, o), cols, (k, 1), 0.0, gw, (k, 1));
        gb.fill(0.0);
        for row in d_out.chunks_exact(o) {
            for (g, &x) in gb.iter_mut().zip(&row[first..]) {
                *g += x;
            }
        }
    });
    let Some((d_input, d_cols)) = d_input else { return };
    assert_eq!(d_cols.len(), rows * k, "conv_backward: d_cols length");
    // ∂cols = ∂out · W, rows split in two fixed parts; then each patch's gradient back onto the
    // pixels it came from.
    let cut = split_point(rows);
    let (first, second) = d_cols.split_at_mut(cut * k);
    split([(0, first), (cut, second)], |(start, dc): (usize, &mut [f32])| {
        let n = dc.len() / k;
        gemm((n, o, k), &d_out[start * o..], (o, 1), weight, (k, 1), 0.0, dc, (k, 1));
    });
    col2im(shape, d_cols, batch, d_input);
}

/// The adjoint of [`im2col`]: every patch row of `d_cols` added back onto the input pixels it
/// was read from (`d_input` overwritten), patches in position order, so overlapping patches sum
/// in a fixed order.
pub fn col2im(shape: &ConvShape, d_cols: &[f32], batch: usize, d_input: &mut [f32]) {
    assert_eq!(d_input.len(), batch * shape.input_len(), "col2im: d_input length");
    let per_image = shape.positions() * shape.patch_len();
    let cut = split_point(batch);
    let (first, second) = d_input.split_at_mut(cut * shape.input_len());
    split([(0, first), (cut, second)], |(start, d_in): (usize, &mut [f32])| {
        for (i, image) in d_in.chunks_exact_mut(shape.input_len()).enumerate() {
            image.fill(0.0);
            let (k, c, s) = (shape.kernel, shape.in_c, shape.stride);
            let row_len = k * c;
            let mut rows = d_cols[(start + i) * per_image..][..per_image].chunks_exact(shape.patch_len());
            for oy in 0..shape.out_h() {
                for ox in 0..shape.out_w() {
                    let patch = rows.next().expect("positions × patch_len rows");
                    for ky in 0..k {
                        let to = ((oy * s + ky) * shape.in_w + ox * s) * c;
                        for (d, &g) in
                            image[to..to + row_len].iter_mut().zip(&patch[ky * row_len..][..row_len])
                        {
                            *d += g;
                        }
                    }
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parallel::Crew;
    use crate::seed::stream_rng;
    use rand::Rng;

    /// Two layers' worth of odd sizes: overlapping patches (stride < kernel), a non-square
    /// input, several channels, a batch not a multiple of the 8-row split tiles.
    fn shapes() -> [ConvShape; 2] {
        [ConvShape::new((9, 11, 3), 4, 3, 2).unwrap(), ConvShape::new((7, 6, 2), 3, 2, 1).unwrap()]
    }

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = stream_rng(seed, 0);
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// The definition, in f64: out[b, oy, ox, f] = b_f + Σ_{ky, kx, c} W[f, ky, kx, c] ·
    /// x[b, oy·s + ky, ox·s + kx, c].
    fn direct(shape: &ConvShape, w: &[f64], bias: &[f64], x: &[f64], batch: usize) -> Vec<f64> {
        let (k, c, s) = (shape.kernel, shape.in_c, shape.stride);
        let mut out = Vec::new();
        for b in 0..batch {
            for oy in 0..shape.out_h() {
                for ox in 0..shape.out_w() {
                    for f in 0..shape.out_c {
                        let mut v = bias[f];
                        for ky in 0..k {
                            for kx in 0..k {
                                for ch in 0..c {
                                    let xi =
                                        ((b * shape.in_h + oy * s + ky) * shape.in_w + ox * s + kx) * c + ch;
                                    v += w[((f * k + ky) * k + kx) * c + ch] * x[xi];
                                }
                            }
                        }
                        out.push(v);
                    }
                }
            }
        }
        out
    }

    fn wide(v: &[f32]) -> Vec<f64> {
        v.iter().map(|&x| f64::from(x)).collect()
    }

    /// `[out, ∂W, ∂b, ∂x]` of one forward and backward pass with `d_out` = `r` (through the
    /// ReLU when `relu`).
    fn forward_backward(
        shape: &ConvShape,
        (w, b, x, r): (&[f32], &[f32], &[f32], &[f32]),
        batch: usize,
        relu: bool,
    ) -> [Vec<f32>; 4] {
        let mut cols = vec![0.0; batch * shape.positions() * shape.patch_len()];
        let mut out = vec![0.0; batch * shape.output_len()];
        conv_forward(shape, w, b, x, batch, &mut cols, &mut out, relu);
        let mut d_out = r.to_vec();
        let (mut gw, mut gb) = (vec![0.0; w.len()], vec![0.0; b.len()]);
        let (mut gx, mut d_cols) = (vec![0.0; x.len()], vec![0.0; cols.len()]);
        let relu_out = relu.then_some(out.as_slice());
        conv_backward(
            shape,
            w,
            &cols,
            batch,
            relu_out,
            &mut d_out,
            &mut gw,
            &mut gb,
            Some((&mut gx, &mut d_cols)),
        );
        [out, gw, gb, gx]
    }

    #[test]
    fn the_forward_pass_is_the_definition() {
        for shape in shapes() {
            let batch = 5;
            let (w, b) = (random(shape.weight_len(), 1), random(shape.out_c, 2));
            let x = random(batch * shape.input_len(), 3);
            let mut cols = vec![0.0; batch * shape.positions() * shape.patch_len()];
            let mut out = vec![0.0; batch * shape.output_len()];
            conv_forward(&shape, &w, &b, &x, batch, &mut cols, &mut out, false);
            let want = direct(&shape, &wide(&w), &wide(&b), &wide(&x), batch);
            for (i, (&got, &want)) in out.iter().zip(&want).enumerate() {
                assert!((f64::from(got) - want).abs() < 1e-5, "{shape:?} value {i}: {got} vs {want}");
            }
            conv_forward(&shape, &w, &b, &x, batch, &mut cols, &mut out, true);
            for (i, (&got, &want)) in out.iter().zip(&want).enumerate() {
                assert!((f64::from(got) - want.max(0.0)).abs() < 1e-5, "{shape:?} ReLU value {i}");
            }
        }
    }

    /// ∂L/∂W, ∂L/∂b and ∂L/∂x of L = Σ r ⊙ out against central differences of the f64
    /// definition (h = 1e-6): the backward formulas, not f32 rounding, are under test.
    #[test]
    fn the_backward_pass_matches_f64_finite_differences() {
        for shape in shapes() {
            let batch = 3;
            let (w, b) = (random(shape.weight_len(), 4), random(shape.out_c, 5));
            let x = random(batch * shape.input_len(), 6);
            let r = random(batch * shape.output_len(), 7);
            let [_, gw, gb, gx] = forward_backward(&shape, (&w, &b, &x, &r), batch, false);

            let (w64, b64, x64, r64) = (wide(&w), wide(&b), wide(&x), wide(&r));
            let loss = |w: &[f64], b: &[f64], x: &[f64]| {
                direct(&shape, w, b, x, batch).iter().zip(&r64).map(|(o, r)| o * r).sum::<f64>()
            };
            let h = 1e-6;
            let numeric = |which: usize, i: usize| {
                let mut v = [w64.clone(), b64.clone(), x64.clone()];
                v[which][i] += h;
                let up = loss(&v[0], &v[1], &v[2]);
                v[which][i] -= 2.0 * h;
                let down = loss(&v[0], &v[1], &v[2]);
                (up - down) / (2.0 * h)
            };
            for (which, analytic) in [(0, &gw), (1, &gb), (2, &gx)] {
                for (i, &a) in analytic.iter().enumerate() {
                    let n = numeric(which, i);
                    assert!(
                        (f64::from(a) - n).abs() < 1e-4 * (1.0 + n.abs()),
                        "{shape:?} part {which} [{i}]: {a} vs {n}"
                    );
                }
            }
        }
    }

    /// With ReLU, the gradient flows only where the output was positive.
    #[test]
    fn relu_masks_the_gradient_where_the_output_was_clipped() {
        let shape = shapes()[0];
        let batch = 2;
        let (w, b) = (random(shape.weight_len(), 8), random(shape.out_c, 9));
        let x = random(batch * shape.input_len(), 10);
        let mut cols = vec![0.0; batch * shape.positions() * shape.patch_len()];
        let mut out = vec![0.0; batch * shape.output_len()];
        conv_forward(&shape, &w, &b, &x, batch, &mut cols, &mut out, true);
        let clipped = out.iter().filter(|&&v| v == 0.0).count();
        assert!(clipped > 0 && clipped < out.len(), "{clipped} of {} clipped", out.len());
        let mut d_out = vec![1.0; out.len()];
        let (mut gw, mut gb) = (vec![0.0; w.len()], vec![0.0; b.len()]);
        conv_backward(&shape, &w, &cols, batch, Some(&out), &mut d_out, &mut gw, &mut gb, None);
        for (g, y) in d_out.iter().zip(&out) {
            assert_eq!(*g, if *y > 0.0 { 1.0 } else { 0.0 });
        }
        let positive_per_filter: Vec<f32> = (0..shape.out_c)
            .map(|f| out.iter().skip(f).step_by(shape.out_c).filter(|&&y| y > 0.0).count() as f32)
            .collect();
        assert_eq!(gb, positive_per_filter, "∂b counts the unclipped outputs of each filter");
    }

    /// Forward and backward bytes with the parts run here or by 1 or 2 helper threads.
    #[test]
    fn bytes_do_not_depend_on_the_thread_count() {
        // Large enough that a part takes milliseconds, so a helper wakes in time to take one.
        let shape = ConvShape::new((32, 32, 9), 16, 4, 2).unwrap();
        let batch = 61;
        let (w, b) = (random(shape.weight_len(), 11), random(shape.out_c, 12));
        let x = random(batch * shape.input_len(), 13);
        let r = random(batch * shape.output_len(), 14);
        let run = || {
            forward_backward(&shape, (&w, &b, &x, &r), batch, true)
                .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>())
        };
        let alone = run();
        for helpers in [1, 2] {
            // A fresh crew each time (a released crew's helpers stop at once), repeated until the
            // helpers did take parts: on a loaded machine they may not be scheduled in time.
            let mut helped = 0;
            for _ in 0..200 {
                let crew = Crew::new();
                let shared = std::thread::scope(|scope| {
                    let _release = crew.release_on_drop();
                    for _ in 0..helpers {
                        scope.spawn(|| crew.help());
                    }
                    std::thread::sleep(std::time::Duration::from_millis(2)); // let them start
                    crew.lead(run)
                });
                assert!(shared == alone, "{helpers} helper(s) changed the bytes");
                helped += crew.parts_helped();
                if helped > 0 {
                    break;
                }
            }
            assert!(helped > 0, "{helpers} helper(s) took no part in 200 tries: the test proved nothing");
        }
    }

    #[test]
    fn shapes_that_cannot_be_are_named_errors() {
        assert!(ConvShape::new((8, 8, 3), 0, 3, 1).unwrap_err().to_string().contains("≥ 1"));
        assert!(ConvShape::new((4, 8, 3), 2, 5, 1).unwrap_err().to_string().contains("does not fit"));
        let s = ConvShape::new((64, 64, 9), 32, 8, 4).unwrap();
        assert_eq!((s.out_h(), s.out_w(), s.patch_len()), (15, 15, 576));
        assert_eq!(s.forward_flops(1), 2 * 225 * 576 * 32);
    }
}
