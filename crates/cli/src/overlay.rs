//! Text on frames: lines of coloured text on a darkened band, rasterised from DejaVu Sans Mono
//! with `ab_glyph` (a TrueType rasteriser; the font is the Debian package `fonts-dejavu-core`
//! that `./dev setup` installs for the report's SVG tests).
//!
//! Why a rasteriser on the CPU frame rather than MuJoCo's own `mjr_overlay`: mujoco-rs keeps its
//! `MjrContext` private to `MjRenderer::render`, which draws and reads pixels in one call, so
//! there is no moment to draw text between the two; on the read frame, text is drawn after the
//! scene and never changes a pixel outside the band.

use std::path::{Path, PathBuf};

use ab_glyph::{Font, FontVec, PxScale, ScaleFont, point};
use anyhow::{Context, Result};

/// Where the font is looked for (`PUSHBENCH_FONT` first, when set).
pub const FONT_PATHS: [&str; 2] =
    ["/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf", "/usr/share/fonts/TTF/DejaVuSansMono.ttf"];

/// Text colours.
pub const WHITE: [u8; 3] = [240, 240, 240];
/// Text colours.
pub const GREY: [u8; 3] = [150, 150, 150];
/// Text colours.
pub const GREEN: [u8; 3] = [90, 230, 90];
/// Text colours.
pub const RED: [u8; 3] = [255, 90, 80];
/// Text colours.
pub const CYAN: [u8; 3] = [90, 210, 255];
/// Text colours.
pub const MAGENTA: [u8; 3] = [255, 110, 230];
/// Text colours (the condition's).
pub const ORANGE: [u8; 3] = [255, 170, 70];
/// Text colours (the ghost's, `sim::GHOST_RGBA`).
pub const BLUE: [u8; 3] = [110, 170, 255];
/// Text colours (an event that did not happen).
pub const DIM: [u8; 3] = [115, 115, 115];

/// One run of text in one colour; a line is a sequence of spans.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Span {
    pub text: String,
    pub color: [u8; 3],
}

impl Span {
    pub fn new(text: impl Into<String>, color: [u8; 3]) -> Self {
        Self { text: text.into(), color }
    }
}

/// An RGB image, row-major, top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Image {
    /// A `width × height` image of one colour.
    pub fn filled(width: usize, height: usize, color: [u8; 3]) -> Self {
        Self { width, height, rgb: color.repeat(width * height) }
    }

    /// Multiplies the pixels of the rectangle by `factor` (darkens it), clipped to the image.
    pub fn darken(&mut self, x0: usize, y0: usize, w: usize, h: usize, factor: f32) {
        for y in y0..(y0 + h).min(self.height) {
            for x in x0..(x0 + w).min(self.width) {
                let i = (y * self.width + x) * 3;
                for c in &mut self.rgb[i..i + 3] {
                    *c = (f32::from(*c) * factor) as u8;
                }
            }
        }
    }

    /// Copies `src` with its top-left corner at (x0, y0), clipped to this image.
    pub fn blit(&mut self, src: &Image, x0: usize, y0: usize) {
        for y in 0..src.height.min(self.height.saturating_sub(y0)) {
            let w = src.width.min(self.width.saturating_sub(x0));
            let d = ((y0 + y) * self.width + x0) * 3;
            let s = y * src.width * 3;
            self.rgb[d..d + w * 3].copy_from_slice(&src.rgb[s..s + w * 3]);
        }
    }
}

/// A loaded font at a pixel size.
#[derive(Debug)]
pub struct Typeface {
    font: FontVec,
}

impl Typeface {
    /// Loads DejaVu Sans Mono from `PUSHBENCH_FONT` or the first of [`FONT_PATHS`] present.
    pub fn load() -> Result<Self> {
        let env = std::env::var_os("PUSHBENCH_FONT").map(PathBuf::from);
        let candidates: Vec<PathBuf> = env.into_iter().chain(FONT_PATHS.iter().map(PathBuf::from)).collect();
        let path = candidates.iter().find(|p| p.is_file()).cloned().with_context(|| {
            format!(
                "no font for the video overlay at {} (apt-get install fonts-dejavu-core, or set PUSHBENCH_FONT)",
                candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            )
        })?;
        Self::from_file(&path)
    }

    /// Loads a TrueType font file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading font {}", path.display()))?;
        let font = FontVec::try_from_vec(bytes)
            .with_context(|| format!("{} is not a TrueType font", path.display()))?;
        Ok(Self { font })
    }

    /// Height of one line of text at `px`, pixels.
    pub fn line_height(&self, px: f32) -> usize {
        let f = self.font.as_scaled(PxScale::from(px));
        (f.height() + f.line_gap()).ceil() as usize
    }

    /// Draws `spans` with the top of the line at `y` and its left at `x`; returns the x after
    /// the last glyph. Pixels are blended by glyph coverage; nothing outside the image changes.
    pub fn draw(&self, img: &mut Image, x: f32, y: f32, px: f32, spans: &[Span]) -> f32 {
        let scale = PxScale::from(px);
        let f = self.font.as_scaled(scale);
        let baseline = y + f.ascent();
        let mut pen = x;
        for span in spans {
            for ch in span.text.chars() {
                let id = f.glyph_id(ch);
                let glyph = id.with_scale_and_position(scale, point(pen, baseline));
                pen += f.h_advance(id);
                let Some(outline) = self.font.outline_glyph(glyph) else { continue };
                let b = outline.px_bounds();
                outline.draw(|gx, gy, cov| {
                    let px_x = b.min.x as i64 + i64::from(gx);
                    let px_y = b.min.y as i64 + i64::from(gy);
                    if px_x < 0 || px_y < 0 || px_x >= img.width as i64 || px_y >= img.height as i64 {
                        return;
                    }
                    let i = (px_y as usize * img.width + px_x as usize) * 3;
                    let a = cov.clamp(0.0, 1.0);
                    for (c, &t) in img.rgb[i..i + 3].iter_mut().zip(&span.color) {
                        *c = (f32::from(*c) * (1.0 - a) + f32::from(t) * a).round() as u8;
                    }
                });
            }
        }
        pen
    }

    /// Darkens a band of `lines.len()` lines at the top of `img` (`top`) or its bottom and
    /// writes the lines in it.
    pub fn caption_band(&self, img: &mut Image, px: f32, lines: &[Vec<Span>], top: bool) {
        let lh = self.line_height(px);
        let pad = (px / 3.0).ceil() as usize;
        let h = lines.len() * lh + 2 * pad;
        let y0 = if top { 0 } else { img.height.saturating_sub(h) };
        img.darken(0, y0, img.width, h, 0.3);
        for (i, line) in lines.iter().enumerate() {
            self.draw(img, pad as f32, (y0 + pad + i * lh) as f32, px, line);
        }
    }
}
