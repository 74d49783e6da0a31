//! Hand-written SVG figures: plain text, fixed two-decimal coordinates, deterministic.
//!
//! SVG has no layout: a label is drawn where it is put, and cut off if it runs past the canvas.
//! So every margin that holds text (the learning curves' legend, the TD figure's row labels, the
//! canvas width itself) is sized from the longest label it must hold, measured with
//! [`text_width`], an upper estimate of the advance width in the font the figures name (Helvetica
//! or Arial, or the reader's sans-serif fallback, usually DejaVu Sans, the widest of the three).
//! The tests lay the files out with a real SVG library and check that every text lies inside the
//! canvas and that no two texts overlap.

use std::fmt::Write as _;

use crate::table::{AGGREGATE_CONDITION, PanelTable, Report};

/// Tableau 10; variant `i` of [`Report::variants`] gets colour `i mod 10`.
const PALETTE: [&str; 10] = [
    "#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f",
    "#bab0ac",
];

fn color(r: &Report, variant: &str) -> &'static str {
    PALETTE[r.variants.iter().position(|v| v == variant).unwrap_or(0) % PALETTE.len()]
}

/// Escapes text and attribute values.
pub(crate) fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\t' && c != '\n' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// The font size of labels and of the title (px).
const FONT: f64 = 12.0;
const TITLE_FONT: f64 = 14.0;

/// An upper estimate of the width of `text` at `size` px in the figures' sans-serif font: per
/// character, the em width of the widest of its class in DejaVu Sans (narrow punctuation and
/// `fijlrt` 0.42, other lowercase and digits 0.65, capitals and operators 0.85, `mwMW@%&` and
/// anything beyond ASCII 1.0). Helvetica and Arial are narrower, so a label sized this way fits.
pub(crate) fn text_width(text: &str, size: f64, bold: bool) -> f64 {
    let em: f64 = text
        .chars()
        .map(|c| match c {
            ' ' | '!' | '\'' | '(' | ')' | ',' | '-' | '.' | '/' | ':' | ';' | '[' | ']' | '\\' | '|'
            | 'f' | 'i' | 'j' | 'l' | 'r' | 't' | 'I' | 'J' => 0.42,
            'm' | 'w' | 'M' | 'W' | '@' | '%' | '&' => 1.0,
            'A'..='Z' | '#' | '+' | '<' | '=' | '>' | '^' | '~' => 0.85,
            c if c.is_ascii() => 0.65,
            _ => 1.0,
        })
        .sum();
    em * size * if bold { 1.12 } else { 1.0 }
}

/// The left margin of a figure with one row per variant: the longest row label (right-aligned
/// 10 px before the plot) and 10 px of margin, at least 80 px.
fn row_label_margin(r: &Report) -> f64 {
    let longest = r
        .panels
        .iter()
        .flat_map(|p| &p.variants)
        .map(|v| text_width(r.display_name(v), FONT, false))
        .fold(0.0, f64::max);
    (10.0 + longest + 10.0).max(80.0).ceil()
}

/// Ticks `0, step, …` covering `[0, max]` with a 1-2-5 step; the last tick ≥ `max`.
fn ticks(max: f64, target: usize) -> (Vec<f64>, f64) {
    let max = if max.is_finite() && max > 0.0 { max } else { 1.0 };
    let raw = max / target as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let n = (max / step - 1e-9).ceil().max(1.0) as usize;
    ((0..=n).map(|i| i as f64 * step).collect(), step)
}

fn tick_label(v: f64, step: f64) -> String {
    let (v, step, suffix) = if step >= 1e6 {
        (v / 1e6, step / 1e6, "M")
    } else if step >= 1e3 {
        (v / 1e3, step / 1e3, "k")
    } else {
        (v, step, "")
    };
    let digits = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    format!("{v:.digits$}{suffix}")
}

fn header(s: &mut String, w: f64, h: f64, title: &str) {
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\" \
         font-family=\"Helvetica, Arial, sans-serif\" font-size=\"12\">"
    );
    let _ = writeln!(s, "<title>{}</title>", esc(title));
    let _ = writeln!(s, "<rect x=\"0\" y=\"0\" width=\"{w:.0}\" height=\"{h:.0}\" fill=\"#ffffff\"/>");
    let _ = writeln!(
        s,
        "<text x=\"{:.2}\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">{}</text>",
        w / 2.0,
        esc(title)
    );
}

/// Success rate vs environment steps: per variant the IQM over its complete runs with a
/// shaded 95% bootstrap band, one line per variant, legend on the right.
pub(crate) fn learning_curves(r: &Report) -> String {
    const TITLE: &str = "Success rate vs environment steps (IQM over seeds, 95% bootstrap band)";
    let drawn: Vec<_> = r.curves.iter().filter(|c| !c.points.is_empty()).collect();
    let labels: Vec<String> =
        drawn.iter().map(|c| format!("{} (n = {})", r.display_name(&c.variant), c.runs)).collect();
    // Legend: 16 px gap, an 18 px swatch and 6 px, the longest label, 16 px margin; at least
    // room for half the last x tick label.
    let longest = labels.iter().map(|x| text_width(x, FONT, false)).fold(0.0, f64::max);
    let (l, t, b, pw) = (70.0, 40.0, 60.0, 520.0);
    let right = (16.0 + 24.0 + longest + 16.0).max(40.0);
    let ph = (20.0 * labels.len() as f64 + 10.0).max(360.0);
    let w = (l + pw + right).max(text_width(TITLE, TITLE_FONT, false) + 40.0).ceil();
    let h = t + ph + b;
    let mut s = String::new();
    header(&mut s, w, h, TITLE);
    let max_step = r.curves.iter().flat_map(|c| c.points.iter().map(|p| p.step)).max().unwrap_or(0);
    let (xt, xstep) = ticks(max_step as f64, 6);
    let xmax = *xt.last().expect("ticks");
    let x = |v: f64| l + pw * v / xmax;
    let y = |v: f64| t + ph * (1.0 - v.clamp(0.0, 1.0));
    s.push_str("<g stroke=\"#dddddd\" stroke-width=\"1\">\n");
    for v in &xt {
        let _ =
            writeln!(s, "<line x1=\"{0:.2}\" y1=\"{1:.2}\" x2=\"{0:.2}\" y2=\"{2:.2}\"/>", x(*v), t, t + ph);
    }
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        let _ =
            writeln!(s, "<line x1=\"{0:.2}\" y1=\"{1:.2}\" x2=\"{2:.2}\" y2=\"{1:.2}\"/>", l, y(v), l + pw);
    }
    s.push_str("</g>\n");
    let _ = writeln!(
        s,
        "<rect x=\"{l:.2}\" y=\"{t:.2}\" width=\"{pw:.2}\" height=\"{ph:.2}\" fill=\"none\" stroke=\"#333333\"/>"
    );
    s.push_str("<g text-anchor=\"middle\">\n");
    for v in &xt {
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\">{}</text>",
            x(*v),
            t + ph + 18.0,
            tick_label(*v, xstep)
        );
    }
    s.push_str("</g>\n<g text-anchor=\"end\">\n");
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        let _ = writeln!(s, "<text x=\"{:.2}\" y=\"{:.2}\">{v:.1}</text>", l - 8.0, y(v) + 4.0);
    }
    s.push_str("</g>\n");
    let _ = writeln!(
        s,
        "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\">environment steps</text>",
        l + pw / 2.0,
        h - 16.0
    );
    let _ = writeln!(
        s,
        "<text x=\"18\" y=\"{0:.2}\" text-anchor=\"middle\" transform=\"rotate(-90 18 {0:.2})\">success rate (greedy evaluation)</text>",
        t + ph / 2.0
    );
    if drawn.is_empty() {
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\" fill=\"#888888\">no periodic evaluations (eval/success_rate) in metrics.jsonl of complete runs</text>",
            l + pw / 2.0,
            t + ph / 2.0
        );
    }
    for c in &drawn {
        let col = color(r, &c.variant);
        let _ = writeln!(s, "<g class=\"variant\" data-variant=\"{}\">", esc(&c.variant));
        let pt = |step: u64, v: f64| format!("{:.2},{:.2}", x(step as f64), y(v));
        let mut band: Vec<String> = c.points.iter().map(|p| pt(p.step, p.success_iqm.ci95[1])).collect();
        band.extend(c.points.iter().rev().map(|p| pt(p.step, p.success_iqm.ci95[0])));
        if c.points.len() > 1 {
            let _ = writeln!(
                s,
                "<polygon points=\"{}\" fill=\"{col}\" fill-opacity=\"0.2\" stroke=\"none\"/>",
                band.join(" ")
            );
            let line: Vec<String> = c.points.iter().map(|p| pt(p.step, p.success_iqm.value)).collect();
            let _ = writeln!(
                s,
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{col}\" stroke-width=\"2\"/>",
                line.join(" ")
            );
        } else {
            let p = &c.points[0];
            let _ = writeln!(
                s,
                "<line x1=\"{0:.2}\" y1=\"{1:.2}\" x2=\"{0:.2}\" y2=\"{2:.2}\" stroke=\"{col}\" stroke-opacity=\"0.5\" stroke-width=\"6\"/>",
                x(p.step as f64),
                y(p.success_iqm.ci95[0]),
                y(p.success_iqm.ci95[1])
            );
        }
        if c.points.len() <= 60 {
            for p in &c.points {
                let _ = writeln!(
                    s,
                    "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"2.5\" fill=\"{col}\"/>",
                    x(p.step as f64),
                    y(p.success_iqm.value)
                );
            }
        }
        s.push_str("</g>\n");
    }
    // Legend.
    let lx = l + pw + 16.0;
    for (i, (c, label)) in drawn.iter().zip(&labels).enumerate() {
        let ly = t + 14.0 + 20.0 * i as f64;
        let col = color(r, &c.variant);
        let _ = writeln!(
            s,
            "<rect x=\"{lx:.2}\" y=\"{:.2}\" width=\"18\" height=\"10\" fill=\"{col}\" fill-opacity=\"0.35\" stroke=\"{col}\"/>",
            ly - 9.0
        );
        let _ = writeln!(s, "<text x=\"{:.2}\" y=\"{ly:.2}\">{}</text>", lx + 24.0, esc(label));
    }
    s.push_str("</svg>\n");
    s
}

const MARKERS: [(&str, &str); 3] = [("p50", "circle"), ("p95", "square"), ("p99", "diamond")];

fn marker(s: &mut String, shape: &str, cx: f64, cy: f64, col: &str) {
    let _ = match shape {
        "circle" => writeln!(s, "<circle cx=\"{cx:.2}\" cy=\"{cy:.2}\" r=\"4\" fill=\"{col}\"/>"),
        "square" => writeln!(
            s,
            "<rect x=\"{:.2}\" y=\"{:.2}\" width=\"8\" height=\"8\" fill=\"#ffffff\" stroke=\"{col}\" stroke-width=\"2\"/>",
            cx - 4.0,
            cy - 4.0
        ),
        _ => writeln!(
            s,
            "<polygon points=\"{:.2},{cy:.2} {cx:.2},{:.2} {:.2},{cy:.2} {cx:.2},{:.2}\" fill=\"{col}\" stroke=\"#333333\" stroke-width=\"0.5\"/>",
            cx - 5.0,
            cy - 5.0,
            cx + 5.0,
            cy + 5.0
        ),
    };
}

/// |δ| p50 / p95 / p99 per variant, one facet per (panel, condition): a dot plot, markers
/// joined by a line; variants without Q-values say "absent".
pub(crate) fn td_quantiles(r: &Report) -> String {
    const TITLE: &str = "|δ| quantiles per condition (mean over seeds)";
    let (row_h, facet_head, facet_foot) = (20.0, 26.0, 34.0);
    let facets: Vec<(&PanelTable, &str)> =
        r.panels.iter().flat_map(|p| p.conditions.iter().map(move |c| (p, c.as_str()))).collect();
    let facet_title = |p: &PanelTable, cond: &str| format!("{cond} · panel {}", p.panel);
    // The left margin holds the longest row label (right-aligned 10 px before the axis) and 10 px
    // of margin; the canvas is wide enough for the plot, the title and every facet title.
    let (pw, right) = (580.0, 40.0);
    let l = row_label_margin(r);
    let longest_title =
        facets.iter().map(|(p, c)| text_width(&facet_title(p, c), FONT, true)).fold(0.0, f64::max);
    let w = (l + pw + right)
        .max(text_width(TITLE, TITLE_FONT, false) + 40.0)
        .max(10.0 + longest_title + 10.0)
        .ceil();
    let body: f64 =
        facets.iter().map(|(p, _)| facet_head + row_h * p.variants.len() as f64 + facet_foot).sum::<f64>();
    let h = 70.0 + body.max(40.0);
    let mut s = String::new();
    header(&mut s, w, h, TITLE);
    // Legend of the markers.
    let mut lx = l;
    for (name, shape) in MARKERS {
        marker(&mut s, shape, lx, 44.0, "#555555");
        let _ = writeln!(s, "<text x=\"{:.2}\" y=\"48\">{name}</text>", lx + 10.0);
        lx += 70.0;
    }
    if facets.is_empty() {
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"90\" text-anchor=\"middle\" fill=\"#888888\">no complete run: nothing to plot</text>",
            w / 2.0
        );
    }
    let max = r
        .panels
        .iter()
        .flat_map(|p| p.rows.iter().filter_map(|row| row.abs_td.map(|t| t.p99.max(t.p95).max(t.p50))))
        .fold(0.0f64, f64::max);
    let (xt, xstep) = ticks(max, 6);
    let xmax = *xt.last().expect("ticks");
    let x = |v: f64| l + pw * (v / xmax).clamp(0.0, 1.0);
    let mut top = 70.0;
    for (p, cond) in facets {
        let rows_h = row_h * p.variants.len() as f64;
        let _ = writeln!(
            s,
            "<g class=\"facet\" data-condition=\"{}\">\n<text x=\"10\" y=\"{:.2}\" font-weight=\"bold\">{}</text>",
            esc(cond),
            top + 16.0,
            esc(&facet_title(p, cond))
        );
        let (y0, y1) = (top + facet_head, top + facet_head + rows_h);
        for v in &xt {
            let _ = writeln!(
                s,
                "<line x1=\"{0:.2}\" y1=\"{1:.2}\" x2=\"{0:.2}\" y2=\"{2:.2}\" stroke=\"#dddddd\"/>",
                x(*v),
                y0,
                y1
            );
            let _ = writeln!(
                s,
                "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\">{}</text>",
                x(*v),
                y1 + 16.0,
                tick_label(*v, xstep)
            );
        }
        let _ = writeln!(
            s,
            "<line x1=\"{l:.2}\" y1=\"{y1:.2}\" x2=\"{:.2}\" y2=\"{y1:.2}\" stroke=\"#333333\"/>",
            l + pw
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\" fill=\"#555555\">|δ|</text>",
            l + pw,
            y1 + 30.0
        );
        for (i, v) in p.variants.iter().enumerate() {
            let cy = y0 + row_h * (i as f64 + 0.5);
            let col = color(r, v);
            let _ = writeln!(
                s,
                "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\">{}</text>",
                l - 10.0,
                cy + 4.0,
                esc(r.display_name(v))
            );
            let row = p.rows.iter().find(|row| &row.variant == v && row.condition == cond);
            match row.and_then(|row| row.abs_td) {
                Some(td) => {
                    let _ = writeln!(
                        s,
                        "<line x1=\"{:.2}\" y1=\"{cy:.2}\" x2=\"{:.2}\" y2=\"{cy:.2}\" stroke=\"{col}\" stroke-width=\"2\"/>",
                        x(td.p50),
                        x(td.p99)
                    );
                    for ((_, shape), val) in MARKERS.iter().zip([td.p50, td.p95, td.p99]) {
                        marker(&mut s, shape, x(val), cy, col);
                    }
                }
                None => {
                    let _ = writeln!(
                        s,
                        "<text x=\"{:.2}\" y=\"{:.2}\" fill=\"#888888\" font-style=\"italic\">absent (no Q-values)</text>",
                        l + 4.0,
                        cy + 4.0
                    );
                }
            }
        }
        s.push_str("</g>\n");
        top = y1 + facet_foot;
    }
    s.push_str("</svg>\n");
    s
}

/// Success per variant and condition as a heatmap, one grid per panel: rows are variants,
/// columns the panel's conditions and "all conditions", each cell the success IQM over seeds
/// (colour and value) with its 95% bootstrap interval beneath. A variant with no row for a
/// condition gets a grey cell marked "–". The figure people look at before they read a table.
pub(crate) fn heatmap(r: &Report) -> String {
    const TITLE: &str = "Success per condition (IQM over seeds, 95% bootstrap interval)";
    const SMALL: f64 = 10.0;
    let (cell_h, head_h, facet_gap, top, legend_h) = (36.0, 22.0, 30.0, 40.0, 50.0);
    let columns = |p: &PanelTable| -> Vec<String> {
        p.conditions.iter().cloned().chain(std::iter::once(AGGREGATE_CONDITION.to_string())).collect()
    };
    let l = row_label_margin(r);
    // A column holds its header and the widest interval text, with 6 px each side.
    let col_w = r
        .panels
        .iter()
        .flat_map(columns)
        .map(|c| text_width(&c, SMALL, true))
        .fold(text_width("[0.00, 0.00]", SMALL, false), f64::max)
        .max(text_width("0.00", FONT, true))
        + 12.0;
    let widest = r.panels.iter().map(|p| columns(p).len()).max().unwrap_or(0) as f64;
    let facet_title = |p: &PanelTable| format!("panel {}", p.panel);
    let longest_title = r.panels.iter().map(|p| text_width(&facet_title(p), FONT, true)).fold(0.0, f64::max);
    let w = (l + widest * col_w + 20.0)
        .max(text_width(TITLE, TITLE_FONT, false) + 40.0)
        .max(10.0 + longest_title + 10.0)
        .max(l + 260.0)
        .ceil();
    let body: f64 =
        r.panels.iter().map(|p| facet_gap + head_h + cell_h * p.variants.len() as f64).sum::<f64>();
    let h = top + body.max(40.0) + legend_h;
    let mut s = String::new();
    header(&mut s, w, h, TITLE);
    let mut y = top;
    if r.panels.is_empty() {
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\" fill=\"#888888\">no complete run: nothing to plot</text>",
            w / 2.0,
            y + 24.0
        );
        y += 40.0;
    }
    for p in &r.panels {
        let cols = columns(p);
        let _ = writeln!(
            s,
            "<text x=\"10\" y=\"{:.2}\" font-weight=\"bold\">{}</text>",
            y + 18.0,
            esc(&facet_title(p))
        );
        y += facet_gap;
        for (ci, c) in cols.iter().enumerate() {
            let cx = l + (ci as f64 + 0.5) * col_w;
            let _ = writeln!(
                s,
                "<text x=\"{cx:.2}\" y=\"{:.2}\" text-anchor=\"middle\" font-size=\"10\" font-weight=\"bold\">{}</text>",
                y + 14.0,
                esc(c)
            );
        }
        y += head_h;
        for v in &p.variants {
            let _ = writeln!(
                s,
                "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\">{}</text>",
                l - 10.0,
                y + cell_h / 2.0 + 4.0,
                esc(r.display_name(v))
            );
            for (ci, c) in cols.iter().enumerate() {
                let x = l + ci as f64 * col_w;
                let cx = x + col_w / 2.0;
                let row = p.rows.iter().find(|row| &row.variant == v && &row.condition == c);
                match row {
                    Some(row) => {
                        let e = row.success_iqm;
                        let (fill, ink) = success_colour(e.value);
                        let _ = writeln!(
                            s,
                            "<rect x=\"{x:.2}\" y=\"{y:.2}\" width=\"{col_w:.2}\" height=\"{cell_h:.2}\" fill=\"{fill}\" stroke=\"#ffffff\"/>"
                        );
                        let _ = writeln!(
                            s,
                            "<text x=\"{cx:.2}\" y=\"{:.2}\" text-anchor=\"middle\" font-weight=\"bold\" fill=\"{ink}\">{:.2}</text>",
                            y + 16.0,
                            e.value
                        );
                        let _ = writeln!(
                            s,
                            "<text x=\"{cx:.2}\" y=\"{:.2}\" text-anchor=\"middle\" font-size=\"10\" fill=\"{ink}\">[{:.2}, {:.2}]</text>",
                            y + 30.0,
                            e.ci95[0],
                            e.ci95[1]
                        );
                    }
                    None => {
                        let _ = writeln!(
                            s,
                            "<rect x=\"{x:.2}\" y=\"{y:.2}\" width=\"{col_w:.2}\" height=\"{cell_h:.2}\" fill=\"#eeeeee\" stroke=\"#ffffff\"/>"
                        );
                        let _ = writeln!(
                            s,
                            "<text x=\"{cx:.2}\" y=\"{:.2}\" text-anchor=\"middle\" fill=\"#888888\">–</text>",
                            y + 22.0
                        );
                    }
                }
            }
            y += cell_h;
        }
    }
    // Colour scale: 0 to 1 in ten steps.
    let (sx, sy, sw) = (l, y + 18.0, 200.0);
    for i in 0..10 {
        let (fill, _) = success_colour((i as f64 + 0.5) / 10.0);
        let _ = writeln!(
            s,
            "<rect x=\"{:.2}\" y=\"{sy:.2}\" width=\"{:.2}\" height=\"10\" fill=\"{fill}\"/>",
            sx + i as f64 * sw / 10.0,
            sw / 10.0
        );
    }
    let _ =
        writeln!(s, "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\">success 0</text>", sx - 6.0, sy + 9.0);
    let _ = writeln!(s, "<text x=\"{:.2}\" y=\"{:.2}\">1</text>", sx + sw + 6.0, sy + 9.0);
    s += "</svg>\n";
    s
}

/// A cell's fill for success `v` in [0, 1] (light yellow at 0 through green to dark blue at 1, a
/// sequential ramp readable in greyscale) and the text colour that stays legible on it.
fn success_colour(v: f64) -> (String, &'static str) {
    const STOPS: [(f64, [f64; 3]); 4] = [
        (0.0, [255.0, 255.0, 204.0]),
        (0.5, [161.0, 218.0, 180.0]),
        (0.8, [65.0, 182.0, 196.0]),
        (1.0, [37.0, 52.0, 148.0]),
    ];
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    let k = STOPS.windows(2).position(|w| v <= w[1].0).unwrap_or(STOPS.len() - 2);
    let ((a, ca), (b, cb)) = (STOPS[k], STOPS[k + 1]);
    let t = if b > a { (v - a) / (b - a) } else { 0.0 };
    let rgb: Vec<u8> = (0..3).map(|i| (ca[i] + t * (cb[i] - ca[i])).round() as u8).collect();
    let luminance = 0.299 * rgb[0] as f64 + 0.587 * rgb[1] as f64 + 0.114 * rgb[2] as f64;
    (
        format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2]),
        if luminance < 128.0 { "#ffffff" } else { "#000000" },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_nice() {
        assert_eq!(
            ticks(300_000.0, 6).0,
            vec![0.0, 50_000.0, 100_000.0, 150_000.0, 200_000.0, 250_000.0, 300_000.0]
        );
        assert_eq!(ticks(0.0, 5).0.last(), Some(&1.0));
        let (t, step) = ticks(0.37, 6);
        assert!((step - 0.1).abs() < 1e-12 && *t.last().unwrap() >= 0.37);
        assert_eq!(tick_label(250_000.0, 50_000.0), "250k");
        assert_eq!(tick_label(0.2, 0.1), "0.2");
        assert_eq!(tick_label(2_000_000.0, 1_000_000.0), "2M");
    }

    #[test]
    fn escapes() {
        assert_eq!(esc("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
    }
}
