//! SVG drawings of pass analyses, readable in any browser.

use super::matching::MatchTable;
use super::passes::{Analysis, PassClass};
use std::fmt::Write as _;

fn colour(c: PassClass) -> &'static str {
    match c {
        PassClass::Roughing => "#d62728",
        PassClass::SemiFinishing => "#ff7f0e",
        PassClass::Finishing => "#1f77b4",
        PassClass::Other => "#7f7f7f",
    }
}

/// The drawing's extent in mm: the passes' bounding box, the margin around it and the band
/// above it that holds the title, the legend and the scale bar (so they never cover a pass).
struct Frame {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    margin: f64,
    band: f64,
}

impl Frame {
    fn new(polys: &[(usize, Vec<[f64; 2]>)]) -> Frame {
        let (mut x0, mut y0, mut x1, mut y1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for p in polys.iter().flat_map(|(_, pts)| pts) {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        if !x0.is_finite() {
            (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
        }
        let margin = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
        // The font is a 90th of the width (11 px in the 1000 px wide picture); the band holds
        // the title and up to five legend lines.
        let band = 8.0 * (x1 - x0 + 2.0 * margin) / 90.0;
        Frame {
            x0,
            y0,
            x1,
            y1: y1 + band,
            margin,
            band,
        }
    }
    fn width(&self) -> f64 {
        self.x1 - self.x0 + 2.0 * self.margin
    }
    fn height(&self) -> f64 {
        self.y1 - self.y0 + 2.0 * self.margin
    }
    /// The left edge and the top (in SVG's y-down coordinates) of the whole drawing.
    fn left(&self) -> f64 {
        self.x0 - self.margin
    }
    fn top(&self) -> f64 {
        -(self.y1 + self.margin)
    }
    /// The font size of the band's lines, mm.
    fn font(&self) -> f64 {
        self.band / 8.0
    }
}

/// A round length for the scale bar, mm: 1, 2 or 5 × 10^k, near a fifth of `width_mm`.
pub fn scale_bar_mm(width_mm: f64) -> f64 {
    let target = (width_mm / 5.0).max(1e-6);
    let decade = 10f64.powf(target.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * decade)
        .find(|&l| l <= target)
        .unwrap_or(decade)
}

/// One level's passes coloured by class, each with its id beside it, the matched sample
/// points of `tables` joined across passes (every fifth point, like the paper's Fig. 2b/3),
/// and above them a title (`name`, the level and its Z), a legend of the classes present
/// and a scale bar in mm.
pub fn level_svg(a: &Analysis, level: usize, tables: &[MatchTable], name: &str) -> String {
    let ids: Vec<usize> = a
        .levels
        .get(level)
        .map(|l| l.passes.clone())
        .unwrap_or_default();
    let polys: Vec<(usize, Vec<[f64; 2]>)> = ids
        .iter()
        .map(|&id| (id, a.passes[id].path.polyline(0.01)))
        .collect();
    let f = Frame::new(&polys);
    let (w, h) = (f.width(), f.height());
    let stroke = (w.max(h) / 800.0).max(0.01);
    let z = a.levels.get(level).map_or(0.0, |l| l.z_mm);
    let title = format!("{name}: level {level}, Z {z:.3} mm, {} passes", ids.len());
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="1000" height="{:.0}" viewBox="{:.4} {:.4} {w:.4} {h:.4}">"#,
        1000.0 * h / w,
        f.left(),
        f.top(),
    );
    let _ = writeln!(s, "<title>{}</title>", escape(&title));
    let _ = writeln!(
        s,
        r#"<rect x="{:.4}" y="{:.4}" width="{w:.4}" height="{h:.4}" fill="white"/>"#,
        f.left(),
        f.top()
    );
    // Y up: draw in a flipped group.
    let _ = writeln!(
        s,
        r#"<g transform="scale(1,-1)" fill="none" stroke-linejoin="round">"#
    );
    for (id, pts) in &polys {
        let p = &a.passes[*id];
        let d: Vec<String> = pts
            .iter()
            .map(|q| format!("{:.4},{:.4}", q[0], q[1]))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline stroke="{}" stroke-width="{stroke:.4}" points="{}"><title>pass {} ({}, {:.3} mm)</title></polyline>"#,
            colour(p.class),
            d.join(" "),
            p.id,
            p.class,
            p.offset_mm
        );
    }
    let matched = matched_points(&mut s, a, level, tables, stroke);
    let _ = writeln!(s, "</g>");
    pass_ids(&mut s, a, &ids, f.font());
    header(&mut s, a, &ids, &f, &title, matched);
    s.push_str("</svg>\n");
    s
}

/// Joins every fifth matched sample point across the level's passes; false when no table
/// has a pass on this level (then nothing is drawn).
fn matched_points(
    s: &mut String,
    a: &Analysis,
    level: usize,
    tables: &[MatchTable],
    stroke: f64,
) -> bool {
    let mut any = false;
    for t in tables {
        let rows: Vec<_> = t
            .rows
            .iter()
            .filter(|r| a.passes[r.pass].level == level)
            .collect();
        if rows.is_empty() {
            continue;
        }
        any = true;
        for j in (0..t.s_star_mm.len()).step_by(5) {
            let mut order: Vec<_> = rows
                .iter()
                .map(|r| (a.passes[r.pass].family_rank.unwrap_or(0), r))
                .collect();
            order.sort_by_key(|x| x.0);
            let pts: Vec<String> = order
                .iter()
                .map(|(_, r)| {
                    let q = a.passes[r.pass].path.position(r.s_mm[j]);
                    format!("{:.4},{:.4}", q[0], q[1])
                })
                .collect();
            let _ = writeln!(
                s,
                r##"<polyline stroke="#2ca02c" stroke-width="{:.4}" points="{}"/>"##,
                0.6 * stroke,
                pts.join(" ")
            );
            if let Some((_, r)) = order.last() {
                let q = a.passes[r.pass].path.position(r.s_mm[j]);
                let _ = writeln!(
                    s,
                    r##"<circle cx="{:.4}" cy="{:.4}" r="{:.4}" fill="#2ca02c" stroke="none"/>"##,
                    q[0],
                    q[1],
                    2.0 * stroke
                );
            }
        }
    }
    any
}

/// Each pass's id beside it, in its class colour on a white halo. The k-th pass of the level
/// is labelled at (k + ½)/n of its length, so the labels of nested offsets do not pile up.
fn pass_ids(s: &mut String, a: &Analysis, ids: &[usize], font_mm: f64) {
    let n = ids.len().max(1) as f64;
    for (k, &id) in ids.iter().enumerate() {
        let p = &a.passes[id];
        let q = p.path.position(p.path.length() * (k as f64 + 0.5) / n);
        let _ = writeln!(
            s,
            r#"<text class="pass-id" x="{:.4}" y="{:.4}" font-size="{font_mm:.4}" font-family="sans-serif" text-anchor="middle" dominant-baseline="middle" fill="{}" stroke="white" stroke-width="{:.4}" paint-order="stroke">{}</text>"#,
            q[0],
            -q[1],
            colour(p.class),
            font_mm * 0.3,
            p.id
        );
    }
}

/// The band above the drawing: the title, one legend line per class present (and the
/// matched points when drawn), and a scale bar at the right.
fn header(s: &mut String, a: &Analysis, ids: &[usize], f: &Frame, title: &str, matched: bool) {
    let fs = f.font();
    let x = f.left() + fs * 0.5;
    let line = |k: usize| f.top() + fs * (1.2 + 1.2 * k as f64);
    let _ = writeln!(
        s,
        r#"<text class="title" x="{x:.4}" y="{:.4}" font-size="{:.4}" font-family="sans-serif" font-weight="bold">{}</text>"#,
        line(0),
        fs * 1.1,
        escape(title)
    );
    let mut entries: Vec<(&str, &str)> = [
        ("roughing", PassClass::Roughing),
        ("semi-finishing", PassClass::SemiFinishing),
        ("finishing", PassClass::Finishing),
        ("other", PassClass::Other),
    ]
    .into_iter()
    .filter(|(_, c)| ids.iter().any(|&id| a.passes[id].class == *c))
    .map(|(label, c)| (label, colour(c)))
    .collect();
    if matched {
        entries.push(("matched sample points (every 5th of 101)", "#2ca02c"));
    }
    for (k, (label, c)) in entries.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text class="legend" x="{x:.4}" y="{:.4}" font-size="{fs:.4}" font-family="sans-serif" fill="{c}">{label}</text>"#,
            line(k + 1)
        );
    }
    let bar = scale_bar_mm(f.x1 - f.x0);
    let (bx1, by) = (f.x1, line(1));
    let _ = writeln!(
        s,
        r#"<path class="scale-bar" d="M{:.4},{:.4} v{:.4} h{bar:.4} v{:.4}" fill="none" stroke="black" stroke-width="{:.4}"/>"#,
        bx1 - bar,
        by - fs * 0.4,
        fs * 0.4,
        -fs * 0.4,
        fs * 0.1
    );
    let _ = writeln!(
        s,
        r#"<text class="scale-bar" x="{:.4}" y="{:.4}" font-size="{fs:.4}" font-family="sans-serif" text-anchor="middle">{} mm</text>"#,
        bx1 - bar / 2.0,
        by + fs * 1.2,
        fmt_mm(bar)
    );
}

/// A scale bar's length as written: no trailing zeros (`10`, `0.5`).
fn fmt_mm(v: f64) -> String {
    let t = format!("{v:.3}");
    t.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Text for SVG: `&`, `<`, `>` escaped (a file name may hold them).
fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
