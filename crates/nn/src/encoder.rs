//! The pixel encoder in front of the MLP: convolutions over the stacked frames of an image
//! observation ([`gym::ObsLayout`]), whose flattened output joins the observation's vector.
//!
//! Why a separate stage, not an MLP layer: the Q-network's MLP, its heads and its update stay
//! as they are; the encoder only turns `vector ++ pixels` into `vector ++ features` on the way
//! in ([`PixelEncoder::forward`]) and the MLP's input gradient into its own parameter gradient
//! on the way back ([`PixelEncoder::backward`]). Pixels enter as bytes carried in `f32` and
//! are scaled by 1/255 first. Every convolution is followed by a ReLU. The layers run on
//! [`crate::conv`], so the bytes do not depend on the thread count.

use crate::conv::{ConvShape, conv_backward, conv_forward};
use crate::error::NnError;
use crate::tensors::NamedTensor;
use gym::ImageShape;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One convolution of an encoder: `filters` outputs of a `kernel × kernel` window moved by
/// `stride` (no padding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvLayer {
    /// Output channels.
    pub filters: usize,
    /// Kernel side, pixels.
    pub kernel: usize,
    /// Stride, pixels.
    pub stride: usize,
}

/// The convolutions over an image and the vector beside it.
#[derive(Debug, Clone)]
pub struct PixelEncoder {
    vector: usize,
    image: ImageShape,
    shapes: Vec<ConvShape>,
    /// Layer `l`'s weight `[out_c, k, k, in_c]` then its bias, one layer after another.
    params: Vec<f32>,
    offsets: Vec<usize>,
    /// Buffers of the last forward pass (grown to the largest batch seen).
    input: Vec<f32>,
    cols: Vec<Vec<f32>>,
    outs: Vec<Vec<f32>>,
    d_cols: Vec<f32>,
    d_outs: Vec<Vec<f32>>,
    batch: usize,
}

/// The shapes of `layers` over `image`, each checked to fit its input.
pub fn conv_shapes(image: ImageShape, layers: &[ConvLayer]) -> Result<Vec<ConvShape>, NnError> {
    let mut shapes = Vec::with_capacity(layers.len());
    let mut input = (image.height, image.width, image.channels());
    for l in layers {
        let shape = ConvShape::new(input, l.filters, l.kernel, l.stride)?;
        input = (shape.out_h(), shape.out_w(), shape.out_c);
        shapes.push(shape);
    }
    Ok(shapes)
}

impl PixelEncoder {
    /// A fresh encoder: torch's `Conv2d` init, weight and bias uniform in ±1/√(k·k·in_c), drawn
    /// from ChaCha8(`seed`) layer by layer.
    pub fn new(vector: usize, image: ImageShape, layers: &[ConvLayer], seed: u64) -> Result<Self, NnError> {
        if layers.is_empty() {
            return Err(NnError::InvalidConfig {
                field: "pixels.conv".into(),
                reason: "a pixel encoder needs at least one convolution".into(),
            });
        }
        let shapes = conv_shapes(image, layers)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut params, mut offsets) = (Vec::new(), Vec::new());
        for s in &shapes {
            offsets.push(params.len());
            let bound = crate::init::fan_in_bound(s.patch_len());
            params.extend((0..s.weight_len() + s.out_c).map(|_| rng.random_range(-bound..bound)));
        }
        Ok(Self {
            vector,
            image,
            d_outs: vec![Vec::new(); shapes.len()],
            cols: vec![Vec::new(); shapes.len()],
            outs: vec![Vec::new(); shapes.len()],
            shapes,
            params,
            offsets,
            input: Vec::new(),
            d_cols: Vec::new(),
            batch: 0,
        })
    }

    /// Its convolutions' shapes, first to last.
    pub fn shapes(&self) -> &[ConvShape] {
        &self.shapes
    }

    /// Where each convolution's weight (then bias) starts in the parameter vector.
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// Values of an observation row: the vector, then the stacked image.
    pub fn obs_dim(&self) -> usize {
        self.vector + self.image.stacked_len()
    }

    /// Values of a row the MLP receives: the vector, then the features.
    pub fn output_dim(&self) -> usize {
        self.vector + self.features()
    }

    /// Flattened output of the last convolution.
    pub fn features(&self) -> usize {
        self.shapes.last().map_or(0, |s| s.output_len())
    }

    /// Every parameter, layer after layer.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// Every parameter, mutable.
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Multiply-adds × 2 of one forward pass over `batch` observations.
    pub fn forward_flops(&self, batch: usize) -> u64 {
        self.shapes.iter().map(|s| s.forward_flops(batch)).sum()
    }

    /// Of [`PixelEncoder::backward`]: a weight gradient per layer, an input gradient for all
    /// but the first.
    pub fn backward_flops(&self, batch: usize) -> u64 {
        self.forward_flops(batch) + self.shapes.iter().skip(1).map(|s| s.forward_flops(batch)).sum::<u64>()
    }

    /// Tensors by name (`encoder/conv0/weight` `[out_c, k, k, in_c]`, `encoder/conv0/bias`) over
    /// `values` laid out as the parameters (the parameters themselves, or an optimizer moment).
    pub fn export(&self, values: &[f32], prefix: &str) -> Vec<NamedTensor> {
        let mut out = Vec::with_capacity(2 * self.shapes.len());
        for (l, (s, &at)) in self.shapes.iter().zip(&self.offsets).enumerate() {
            let w = s.weight_len();
            out.push(NamedTensor {
                name: format!("{prefix}encoder/conv{l}/weight"),
                shape: vec![s.out_c, s.kernel, s.kernel, s.in_c],
                data: values[at..at + w].to_vec(),
            });
            out.push(NamedTensor {
                name: format!("{prefix}encoder/conv{l}/bias"),
                shape: vec![s.out_c],
                data: values[at + w..at + w + s.out_c].to_vec(),
            });
        }
        out
    }

    /// The flat values of `tensors`, checked against [`PixelEncoder::export`]'s names and shapes.
    pub fn import(&self, tensors: &[NamedTensor], prefix: &str) -> Result<Vec<f32>, NnError> {
        let like = self.export(&self.params, prefix);
        if tensors.len() != like.len() {
            return Err(NnError::Metadata(format!(
                "expected {} encoder tensors, got {}",
                like.len(),
                tensors.len()
            )));
        }
        let mut flat = Vec::with_capacity(self.params.len());
        for (want, got) in like.iter().zip(tensors) {
            if got.name != want.name {
                return Err(NnError::MissingTensor(want.name.clone()));
            }
            if got.shape != want.shape || got.data.len() != want.data.len() {
                return Err(NnError::TensorMismatch {
                    tensor: want.name.clone(),
                    expected: format!("shape {:?}", want.shape),
                    found: format!("shape {:?} with {} values", got.shape, got.data.len()),
                });
            }
            flat.extend_from_slice(&got.data);
        }
        Ok(flat)
    }

    fn grow(&mut self, batch: usize) {
        if batch <= self.batch {
            return;
        }
        self.batch = batch;
        self.input.resize(batch * self.image.stacked_len(), 0.0);
        for (l, s) in self.shapes.iter().enumerate() {
            self.cols[l].resize(batch * s.positions() * s.patch_len(), 0.0);
            self.outs[l].resize(batch * s.output_len(), 0.0);
            self.d_outs[l].resize(batch * s.output_len(), 0.0);
        }
        let widest = self.shapes.iter().map(|s| s.positions() * s.patch_len()).max().unwrap_or(0);
        self.d_cols.resize(batch * widest, 0.0);
    }

    /// `batch` observation rows to the MLP's input rows (`batch × output_dim`, into `mlp_input`):
    /// each row's vector (times `vector_scale` per value when given), then its image's
    /// features. The layers' outputs stay for [`PixelEncoder::backward`].
    pub fn forward(&mut self, obs: &[f32], batch: usize, vector_scale: &[f32], mlp_input: &mut Vec<f32>) {
        let (d, v, n) = (self.obs_dim(), self.vector, self.image.stacked_len());
        assert_eq!(obs.len(), batch * d, "encoder: observation length");
        self.grow(batch);
        for (row, input) in obs.chunks_exact(d).zip(self.input.chunks_exact_mut(n)) {
            for (x, &p) in input.iter_mut().zip(&row[v..]) {
                *x = p * (1.0 / 255.0);
            }
        }
        for l in 0..self.shapes.len() {
            let s = self.shapes[l];
            let at = self.offsets[l];
            let (weight, bias) = self.params[at..at + s.weight_len() + s.out_c].split_at(s.weight_len());
            let (before, rest) = self.outs.split_at_mut(l);
            let input: &[f32] =
                if l == 0 { &self.input[..batch * n] } else { &before[l - 1][..batch * s.input_len()] };
            let cols = &mut self.cols[l][..batch * s.positions() * s.patch_len()];
            conv_forward(&s, weight, bias, input, batch, cols, &mut rest[0][..batch * s.output_len()], true);
        }
        let f = self.features();
        let last = &self.outs[self.shapes.len() - 1][..batch * f];
        mlp_input.clear();
        for (row, feat) in obs.chunks_exact(d).zip(last.chunks_exact(f)) {
            if vector_scale.is_empty() {
                mlp_input.extend_from_slice(&row[..v]);
            } else {
                mlp_input.extend(row[..v].iter().zip(vector_scale).map(|(x, s)| x * s));
            }
            mlp_input.extend_from_slice(feat);
        }
    }

    /// After [`PixelEncoder::forward`] on the same batch: the parameter gradient (into `grads`,
    /// overwritten) from `d_mlp_input`, the loss's gradient with respect to the MLP's input
    /// rows (their feature parts; the vector parts are ignored).
    pub fn backward(&mut self, d_mlp_input: &[f32], batch: usize, grads: &mut [f32]) {
        let (v, f) = (self.vector, self.features());
        assert_eq!(d_mlp_input.len(), batch * (v + f), "encoder: MLP input gradient length");
        assert_eq!(grads.len(), self.params.len(), "encoder: gradient length");
        let top = self.shapes.len() - 1;
        for (d, row) in self.d_outs[top][..batch * f].chunks_exact_mut(f).zip(d_mlp_input.chunks_exact(v + f))
        {
            d.copy_from_slice(&row[v..]);
        }
        for l in (0..self.shapes.len()).rev() {
            let s = self.shapes[l];
            let at = self.offsets[l];
            let weight = &self.params[at..at + s.weight_len()];
            let (gw, gb) = grads[at..at + s.weight_len() + s.out_c].split_at_mut(s.weight_len());
            let (below, here) = self.d_outs.split_at_mut(l);
            let d_out = &mut here[0][..batch * s.output_len()];
            let cols = &self.cols[l][..batch * s.positions() * s.patch_len()];
            let relu_out = Some(&self.outs[l][..batch * s.output_len()]);
            let d_input = (l > 0).then(|| {
                (
                    &mut below[l - 1][..batch * s.input_len()],
                    &mut self.d_cols[..batch * s.positions() * s.patch_len()],
                )
            });
            conv_backward(&s, weight, cols, batch, relu_out, d_out, gw, gb, d_input);
        }
    }
}

/// DrQ's random shift (Kostrikov et al. 2020) of the images of `rows` (observation rows of
/// `vector` values then a stacked image of `image`'s shape), in place: each row's image is padded
/// by `pad` pixels that repeat its edge and cropped back at an offset `(dy, dx)` drawn uniformly
/// from `0..=2·pad` each, the same for every channel of the row. `pad = 0` leaves the rows as
/// they are and draws nothing.
pub fn random_shift<R: Rng>(rows: &mut [f32], vector: usize, image: ImageShape, pad: usize, rng: &mut R) {
    if pad == 0 {
        return;
    }
    let (h, w, c) = (image.height, image.width, image.channels());
    let mut source = vec![0.0; image.stacked_len()];
    for row in rows.chunks_exact_mut(vector + image.stacked_len()) {
        let (dy, dx) = (rng.random_range(0..=2 * pad), rng.random_range(0..=2 * pad));
        let pixels = &mut row[vector..];
        source.copy_from_slice(pixels);
        // Source column of x: (x + dx − pad) clamped to 0..w, i.e. the left edge for x < first,
        // the right edge from `end` on, and one contiguous run between.
        let first = pad.saturating_sub(dx).min(w);
        let end = (w + pad).saturating_sub(dx).min(w).max(first);
        for y in 0..h {
            let sy = (y + dy).saturating_sub(pad).min(h - 1);
            let from = &source[sy * w * c..][..w * c];
            let to = &mut pixels[y * w * c..][..w * c];
            for x in 0..first {
                to[x * c..][..c].copy_from_slice(&from[..c]);
            }
            if first < end {
                to[first * c..end * c].copy_from_slice(&from[(first + dx - pad) * c..(end + dx - pad) * c]);
            }
            for x in end..w {
                to[x * c..][..c].copy_from_slice(&from[(w - 1) * c..]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_shift_moves_the_whole_image_by_the_drawn_offset_and_repeats_its_edge() {
        use rand::SeedableRng;
        let image = ImageShape { height: 5, width: 4, frames: 2 };
        let row: Vec<f32> = (0..1 + image.stacked_len()).map(|i| i as f32).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut unchanged = row.clone();
        random_shift(&mut unchanged, 1, image, 0, &mut rng);
        assert_eq!(unchanged, row, "pad 0 is off");
        let mut seen = std::collections::BTreeSet::new();
        // pad 5 is wider than the image: every column comes from an edge or from the run between.
        for (pad, draws) in [(2usize, 200), (5, 50)] {
            for _ in 0..draws {
                let mut draw = rng.clone();
                let (dy, dx) = (draw.random_range(0..=2 * pad), draw.random_range(0..=2 * pad));
                let mut shifted = row.clone();
                random_shift(&mut shifted, 1, image, pad, &mut rng);
                if pad == 2 {
                    seen.insert((dy, dx));
                }
                assert_eq!(shifted[0], row[0], "the vector is not shifted");
                let c = image.channels();
                for y in 0..5 {
                    for x in 0..4 {
                        let (sy, sx) =
                            ((y + dy).saturating_sub(pad).min(4), (x + dx).saturating_sub(pad).min(3));
                        for ch in 0..c {
                            assert_eq!(
                                shifted[1 + (y * 4 + x) * c + ch],
                                row[1 + (sy * 4 + sx) * c + ch],
                                "pad {pad}, offset ({dy}, {dx}), pixel ({y}, {x})"
                            );
                        }
                    }
                }
            }
        }
        assert_eq!(seen.len(), 25, "every offset in 0..=2·pad on both axes is drawn");
    }
}
