//! Contact sheets for `pushbench report`: one PNG per table, a column pair per variant (first
//! and last frame) and a row per condition, of the episode `report::contact` picked (the
//! worst of the row's runs), replayed from its audit log with the perceived-pose ghost.
//!
//! The report crate picks the episodes and links the file; this module only draws (the
//! renderer is linked in crates/cli only). A cell whose log is missing, or whose replay does not
//! match its log, is drawn as a tile saying why; without a GL context or the font the report
//! says so once and is written without sheets.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use report::contact::{SheetPlan, contact_sheet_plans};
use runs::replay::{AuditLog, ReplaySource};

use crate::overlay::{BLUE, DIM, GREY, Image, ORANGE, Span, Typeface, WHITE};
use crate::video::{Still, Studio, Style, stills};

/// Tile size: one frame.
const TILE_W: usize = 256;
/// Tile size: one frame.
const TILE_H: usize = 192;
const GAP: usize = 4;
const VARIANT_GAP: usize = 14;
const LABEL_W: usize = 190;
const PX: f32 = 13.0;
const BACKGROUND: [u8; 3] = [28, 28, 32];

/// Draws the sheet of every table of `table` that has an episode to show into `out`, and
/// records each file in its table (so table.md links it). Returns the files written.
pub fn draw_sheets(
    table: &mut report::Report,
    records: &[report::RunRecord],
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let plans = contact_sheet_plans(table, records);
    let mut written = Vec::new();
    for plan in &plans {
        if !plan.has_picks() {
            eprintln!(
                "note: no contact sheet for panel {}: no run of it has an evaluation audit log (eval/audit.mcap)",
                plan.panel
            );
            continue;
        }
        let img = match draw(plan) {
            Ok(img) => img,
            Err(e) => {
                eprintln!("note: no contact sheets: {e:#}");
                return Ok(written);
            }
        };
        let path = out.join(&plan.file);
        crate::video::write_png(&img, &path)?;
        if let Some(p) = table.panels.iter_mut().find(|p| p.panel_hash == plan.panel_hash) {
            p.contact_sheet = Some(plan.file.clone());
        }
        written.push(path);
    }
    Ok(written)
}

/// The sheet of one table. Fails only when rendering is unavailable.
fn draw(plan: &SheetPlan) -> Result<Image> {
    let mut logs: BTreeMap<PathBuf, Result<AuditLog, String>> = BTreeMap::new();
    for cell in &plan.cells {
        if let Ok(p) = &cell.pick {
            logs.entry(p.audit.clone()).or_insert_with(|| {
                AuditLog::open(&ReplaySource { audit: p.audit.clone(), ..ReplaySource::default() })
                    .map_err(|e| runs::error_chain(&e))
            });
        }
    }
    let scene = logs.values().find_map(|l| l.as_ref().ok().map(|l| l.scene().to_path_buf()));
    let scene = scene.unwrap_or_else(|| PathBuf::from(sim::DEFAULT_SCENE));
    let mut studio =
        Studio::open(&scene, Style { width: TILE_W, height: TILE_H, overlay: false, ghost: true })?;
    let font = Typeface::load()?;
    let lh = font.line_height(PX);
    let col_w = 2 * TILE_W + GAP;
    let row_h = TILE_H + 2 * lh + GAP * 3;
    let header_h = 3 * lh + GAP * 2;
    let width = LABEL_W + plan.variants.len() * (col_w + VARIANT_GAP);
    let height = header_h + plan.conditions.len() * row_h + lh + GAP * 2;
    let mut img = Image::filled(width, height, BACKGROUND);
    font.draw(
        &mut img,
        GAP as f32,
        GAP as f32,
        PX,
        &[
            Span::new(format!("panel {}  ", plan.panel), ORANGE),
            Span::new(
                "worst episode (lowest return) of each variant under each condition: first | last frame",
                WHITE,
            ),
        ],
    );
    for (vi, (variant, name)) in plan.variants.iter().enumerate() {
        let x0 = LABEL_W + vi * (col_w + VARIANT_GAP);
        font.draw(&mut img, x0 as f32, (GAP + lh) as f32, PX, &[Span::new(clip(name, col_w, PX), WHITE)]);
        font.draw(&mut img, x0 as f32, (GAP + 2 * lh) as f32, PX, &[Span::new("first", GREY)]);
        font.draw(
            &mut img,
            (x0 + TILE_W + GAP) as f32,
            (GAP + 2 * lh) as f32,
            PX,
            &[Span::new("last", GREY)],
        );
        for (ci, condition) in plan.conditions.iter().enumerate() {
            let y0 = header_h + ci * row_h;
            if vi == 0 {
                font.draw(
                    &mut img,
                    GAP as f32,
                    (y0 + TILE_H / 2) as f32,
                    PX,
                    &[Span::new(clip(condition, LABEL_W, PX), ORANGE)],
                );
            }
            let Some(cell) = plan.cell(variant, condition) else { continue };
            let frames = match &cell.pick {
                Err(why) => Err(why.clone()),
                Ok(pick) => match logs.get(&pick.audit).expect("opened above") {
                    Err(why) => Err(why.clone()),
                    Ok(log) => {
                        log.episode(pick.episode.id).map_err(|e| runs::error_chain(&e)).and_then(|ep| {
                            stills(&mut studio, &ep, &[Still::At(0), Still::Last])
                                .map_err(|e| format!("{e:#}"))
                        })
                    }
                },
            };
            match frames {
                Ok(frames) => {
                    img.blit(&frames[0], x0, y0);
                    img.blit(&frames[1], x0 + TILE_W + GAP, y0);
                    let pick = cell.pick.as_ref().expect("frames come from a pick");
                    let e = &pick.episode;
                    let run = pick.run_seed.map(|s| format!("run seed {s} · ")).unwrap_or_default();
                    let caption =
                        format!("{run}episode seed {} · return {:+.3} · {} steps", e.seed, e.ret, e.steps);
                    font.draw(
                        &mut img,
                        x0 as f32,
                        (y0 + TILE_H + GAP) as f32,
                        PX,
                        &[Span::new(caption, GREY)],
                    );
                }
                Err(why) => {
                    eprintln!("note: contact sheet {}: {variant} under {condition}: {why}", plan.file);
                    for (i, line) in wrap(&why, col_w, PX).iter().take(TILE_H / lh).enumerate() {
                        font.draw(
                            &mut img,
                            x0 as f32,
                            (y0 + i * lh) as f32,
                            PX,
                            &[Span::new(line.clone(), DIM)],
                        );
                    }
                }
            }
        }
    }
    font.draw(
        &mut img,
        GAP as f32,
        (height - lh - GAP) as f32,
        PX,
        &[Span::new("blue box: the object pose the policy perceives (obj_pos_seen, obj_yaw_seen)", BLUE)],
    );
    Ok(img)
}

/// Characters of DejaVu Sans Mono (0.6 em wide) that fit in `width` pixels at `px`.
fn fits(width: usize, px: f32) -> usize {
    (width as f32 / (px * 0.6)).floor().max(1.0) as usize
}

fn clip(s: &str, width: usize, px: f32) -> String {
    let n = fits(width, px);
    if s.chars().count() <= n {
        s.to_string()
    } else {
        s.chars().take(n.saturating_sub(1)).chain(['~']).collect()
    }
}

fn wrap(s: &str, width: usize, px: f32) -> Vec<String> {
    let n = fits(width, px);
    let chars: Vec<char> = s.chars().collect();
    chars.chunks(n).map(|c| c.iter().collect()).collect()
}
