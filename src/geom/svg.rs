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

/// One level's passes coloured by class, with the matched sample points of `tables` joined
/// across passes (every fifth point, like the paper's Fig. 2b/3), and a legend.
pub fn level_svg(a: &Analysis, level: usize, tables: &[MatchTable]) -> String {
    let ids: Vec<usize> = a
        .levels
        .get(level)
        .map(|l| l.passes.clone())
        .unwrap_or_default();
    let polys: Vec<(usize, Vec<[f64; 2]>)> = ids
        .iter()
        .map(|&id| (id, a.passes[id].path.polyline(0.01)))
        .collect();
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for (_, pts) in &polys {
        for p in pts {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
    }
    if !x0.is_finite() {
        (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
    }
    let margin = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    // A band above the drawing for the legend, so it never covers a pass.
    let band = 0.3 * (y1 - y0).max(0.2 * (x1 - x0)).max(1.0);
    y1 += band;
    let (w, h) = (x1 - x0 + 2.0 * margin, y1 - y0 + 2.0 * margin);
    let stroke = (w.max(h) / 800.0).max(0.01);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="1000" height="{:.0}" viewBox="{:.4} {:.4} {:.4} {:.4}">"#,
        1000.0 * h / w,
        x0 - margin,
        -(y1 + margin),
        w,
        h
    );
    let z = a.levels.get(level).map_or(0.0, |l| l.z_mm);
    let _ = writeln!(
        s,
        "<title>feedopt passes, level {level} (Z {z:.3} mm)</title>"
    );
    let _ = writeln!(
        s,
        r#"<rect x="{:.4}" y="{:.4}" width="{w:.4}" height="{h:.4}" fill="white"/>"#,
        x0 - margin,
        -(y1 + margin)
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
    for t in tables {
        let rows: Vec<_> = t
            .rows
            .iter()
            .filter(|r| a.passes[r.pass].level == level)
            .collect();
        if rows.is_empty() {
            continue;
        }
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
    let _ = writeln!(s, "</g>");
    let fs = band / 8.0;
    for (k, (label, c)) in [
        ("roughing", PassClass::Roughing),
        ("semi-finishing", PassClass::SemiFinishing),
        ("finishing", PassClass::Finishing),
        ("other", PassClass::Other),
    ]
    .iter()
    .enumerate()
    {
        let _ = writeln!(
            s,
            r#"<text x="{:.4}" y="{:.4}" font-size="{fs:.4}" font-family="sans-serif" fill="{}">{label}</text>"#,
            x0 - margin + fs * 0.5,
            -(y1 + margin) + fs * (1.2 + 1.2 * k as f64),
            colour(*c)
        );
    }
    let _ = writeln!(
        s,
        r##"<text x="{:.4}" y="{:.4}" font-size="{fs:.4}" font-family="sans-serif" fill="#2ca02c">matched sample points (every 5th of 101)</text>"##,
        x0 - margin + fs * 0.5,
        -(y1 + margin) + fs * 6.0
    );
    s.push_str("</svg>\n");
    s
}
