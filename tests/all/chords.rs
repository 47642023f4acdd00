//! Fine G1 chords optimized as the curve they approximate (issue 14, item 6): a contour
//! written once as exact G2/G3 arcs and once as short chords of the same curve gives both
//! optimizers (SLP and cap planner) the same pass time within 2 %, never slower than the
//! conservative (40 %) profile, kinematic limits only.

use feedopt::geom::passes::{PassSettings, analyze};
use feedopt::interp::{Settings, interpret};
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimSettings};
use feedopt::syntax::parse;
use feedopt::traj;
use std::f64::consts::{FRAC_PI_2, PI};

/// One piece of a test contour: a line from → to, or an arc (centre, radius, start angle,
/// sweep, radians, positive counter-clockwise).
#[derive(Clone, Copy)]
enum Shape {
    Line([f64; 2], [f64; 2]),
    Arc([f64; 2], f64, f64, f64),
}

impl Shape {
    fn length_mm(&self) -> f64 {
        match *self {
            Shape::Line(a, b) => (b[0] - a[0]).hypot(b[1] - a[1]),
            Shape::Arc(_, r, _, sweep) => r * sweep.abs(),
        }
    }

    /// The point at local arc length `u` mm.
    fn at(&self, u: f64) -> [f64; 2] {
        match *self {
            Shape::Line(a, b) => {
                let f = u / self.length_mm();
                [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
            }
            Shape::Arc(c, r, start, sweep) => {
                let phi = start + sweep.signum() * u / r;
                [c[0] + r * phi.cos(), c[1] + r * phi.sin()]
            }
        }
    }
}

/// The sample's 30 × 20 mm rectangle with R4 corners, counter-clockwise from (4, 0).
fn rounded_rectangle() -> Vec<Shape> {
    rectangle(4.0, 30.0, 20.0)
}

/// A `w` × `h` mm rectangle with corners of radius `r` mm, counter-clockwise from (r, 0).
fn rectangle(r: f64, w: f64, h: f64) -> Vec<Shape> {
    vec![
        Shape::Line([r, 0.0], [w - r, 0.0]),
        Shape::Arc([w - r, r], r, -FRAC_PI_2, FRAC_PI_2),
        Shape::Line([w, r], [w, h - r]),
        Shape::Arc([w - r, h - r], r, 0.0, FRAC_PI_2),
        Shape::Line([w - r, h], [r, h]),
        Shape::Arc([r, h - r], r, FRAC_PI_2, FRAC_PI_2),
        Shape::Line([0.0, h - r], [0.0, r]),
        Shape::Arc([r, r], r, PI, FRAC_PI_2),
    ]
}

/// A four-centre oval: R3 ends at (±6, 0) joined tangentially by R12 flanks, so the curvature
/// steps between 1/3 and 1/12 mm⁻¹ with no straight line anywhere.
fn oval() -> Vec<Shape> {
    let (big, small, d): (f64, f64, f64) = (12.0, 3.0, 6.0);
    let yc = ((big - small) * (big - small) - d * d).sqrt();
    let phi = yc.atan2(d);
    vec![
        Shape::Arc([d, 0.0], small, -phi, 2.0 * phi),
        Shape::Arc([0.0, -yc], big, phi, PI - 2.0 * phi),
        Shape::Arc([-d, 0.0], small, PI - phi, 2.0 * phi),
        Shape::Arc([0.0, yc], big, PI + phi, PI - 2.0 * phi),
    ]
}

/// How a contour's curves are written.
#[derive(Clone, Copy, Debug)]
enum Writing {
    /// Exact G2/G3 arcs.
    Arcs,
    /// G1 chords of at most this length, mm, their vertices on the curve, coordinates
    /// printed with the given number of decimals.
    Chords(f64, usize),
}

/// A one-pass program at Z−1.5 that cuts `shapes` at F360, written as `writing` says.
fn program(shapes: &[Shape], writing: Writing) -> String {
    let dec = match writing {
        Writing::Arcs => 4,
        Writing::Chords(_, d) => d,
    };
    let xy = |p: [f64; 2]| format!("X{:.dec$} Y{:.dec$}", p[0], p[1]);
    let start = shapes[0].at(0.0);
    let mut out = format!(
        "G21 G90 G17 G94 G91.1\nS10000 M3\nG0 Z5\nG0 {}\n",
        xy(start)
    );
    out.push_str("G1 Z-1.5 F120\nF360\n");
    for s in shapes {
        let end = s.at(s.length_mm());
        match (s, writing) {
            (Shape::Line(..), _) => out.push_str(&format!("G1 {}\n", xy(end))),
            (&Shape::Arc(c, _, _, sweep), Writing::Arcs) => {
                let a = s.at(0.0);
                let g = if sweep > 0.0 { "G3" } else { "G2" };
                out.push_str(&format!(
                    "{g} {} I{:.dec$} J{:.dec$}\n",
                    xy(end),
                    c[0] - a[0],
                    c[1] - a[1]
                ));
            }
            (Shape::Arc(..), Writing::Chords(chord_mm, _)) => {
                let n = (s.length_mm() / chord_mm).ceil() as usize;
                for k in 1..=n {
                    let p = s.at(s.length_mm() * k as f64 / n as f64);
                    out.push_str(&format!("G1 {}\n", xy(p)));
                }
            }
        }
    }
    out.push_str("G0 Z5\nM2\n");
    out
}

/// Two R10 arcs about (±6, 0) meeting at (0, ±8): a lens whose two corners turn 74° each,
/// in the middle of what would otherwise be one run of chords.
fn lens() -> Vec<Shape> {
    let half = (8.0f64).atan2(6.0);
    vec![
        Shape::Arc([-6.0, 0.0], 10.0, -half, 2.0 * half),
        Shape::Arc([6.0, 0.0], 10.0, PI - half, 2.0 * half),
    ]
}

/// Pass times, s: the SLP's, the cap planner's and the conservative profile's.
#[derive(Debug, Clone, Copy)]
struct Times {
    slp_s: f64,
    caps_s: f64,
    conservative_s: f64,
}

/// The program's one pass, its three times, and the farthest any of the three trajectories
/// strays from the programmed path, mm; also the number of corners the path keeps.
fn pass_times(src: &str) -> (Times, f64, usize) {
    let prog = parse(src.as_bytes());
    let i = interpret(&prog, &Settings::default());
    assert!(!i.has_errors(), "{:?}", i.diagnostics.first());
    let analysis = analyze(&i.segments, &PassSettings::default()).unwrap();
    assert_eq!(analysis.passes.len(), 1);
    let pass = &analysis.passes[0];
    let limits = Limits::default();
    let set = OptimSettings::default();
    let slp = optim::optimize_pass(&pass.path, pass.z_mm, pass.class, &limits, None, &set)
        .expect("the SLP optimizes");
    assert!(
        slp.check.max_ratio.max() <= 1.01,
        "slp {:?}",
        slp.check.max_ratio
    );
    let (caps, _) =
        optim::caps::optimize_caps(&pass.path, pass.z_mm, pass.class, &limits, None, set.ts_s)
            .expect("the cap planner optimizes");
    assert!(
        caps.check.max_ratio.max() <= 1.01,
        "caps {:?}",
        caps.check.max_ratio
    );
    let con = limits.scaled_kinematics(limits.conservative_fraction);
    let conservative = traj::along_path(&pass.path, pass.z_mm, 10_000.0, &con, set.ts_s)
        .expect("the conservative profile");
    let mut off = 0.0f64;
    for t in [
        slp.to_trajectory(0.0),
        caps.to_trajectory(0.0),
        conservative.clone(),
    ] {
        for p in t.samples.iter().step_by(7) {
            off = off.max(pass.path.closest([p.x_mm, p.y_mm]).0);
        }
    }
    let times = Times {
        slp_s: slp.cycle_time_s,
        caps_s: caps.cycle_time_s,
        conservative_s: conservative.samples.last().map_or(0.0, |s| s.t_s),
    };
    (times, off, pass.path.corners().len())
}

/// Each optimizer's time on the chords is at most 2 % over its time on the arcs, and under the
/// conservative profile's; every trajectory stays within the chord tolerance of the
/// programmed chords; the corners of the arcs are kept. (The chords may be faster than the
/// arcs: their smooth curve spreads a curvature step over the smoothing window, which the
/// exact arcs take within one sample.)
fn check_shape(name: &str, shapes: &[Shape]) {
    let (arcs, _, corners) = pass_times(&program(shapes, Writing::Arcs));
    for w in [
        Writing::Chords(0.05, 4),
        Writing::Chords(0.01, 4),
        Writing::Chords(0.01, 3),
    ] {
        let (t, off, c) = pass_times(&program(shapes, w));
        eprintln!("{name} {w:?}: {t:?} (arcs {arcs:?}), off the chords by {off:.4} mm");
        assert_eq!(c, corners, "{name} {w:?}: corners");
        for (what, chords, arc, cons) in [
            ("slp", t.slp_s, arcs.slp_s, t.conservative_s),
            ("caps", t.caps_s, arcs.caps_s, t.conservative_s),
        ] {
            assert!(
                chords <= 1.02 * arc,
                "{name} {w:?} {what}: {chords} s on chords, {arc} s on arcs"
            );
            assert!(
                chords <= cons,
                "{name} {w:?} {what}: {chords} s, conservative {cons} s"
            );
        }
        // The tolerance and the printed coordinates' rounding (0.5 µm).
        assert!(
            off <= 0.005 + 0.001,
            "{name} {w:?}: {off} mm off the chords"
        );
    }
}

#[test]
fn chords_of_a_rounded_rectangle_are_as_fast_as_its_arcs() {
    check_shape("rounded rectangle", &rounded_rectangle());
}

#[test]
fn chords_of_an_oval_are_as_fast_as_its_arcs() {
    check_shape("oval", &oval());
}

#[test]
fn a_corner_among_chords_stays_a_corner() {
    check_shape("lens", &lens());
}

/// A 12 × 8 mm rectangle with R0.1 corners (bCNC's own CAM writes such fillets as nine
/// chords of 0.02–0.03 mm), counter-clockwise from (0.1, 0).
fn tiny_fillets() -> Vec<Shape> {
    rectangle(0.1, 12.0, 8.0)
}

/// Through a fillet of 0.1 mm the turning of the velocity alone, κ²v³, is a jerk of J at
/// 5.9 mm/s. Before the cap planner's caps held it, its cells there left the path no jerk of
/// its own: on the chords it stopped with "no progress", on the arcs it took 1.12× the SLP's
/// time. Now it passes within 15 % of the SLP (1.07× on the arcs, 1.12× on the chords: the
/// rest is the tangential shares, computed at the cap's feed, which a slower profile does
/// not need).
#[test]
fn the_cap_planner_passes_tiny_fillets_without_crawling() {
    for w in [Writing::Arcs, Writing::Chords(0.02, 4)] {
        let (t, off, _) = pass_times(&program(&tiny_fillets(), w));
        eprintln!("tiny fillets {w:?}: {t:?}, off the chords by {off:.4} mm");
        assert!(
            t.caps_s <= 1.15 * t.slp_s,
            "{w:?}: caps {} s, slp {} s",
            t.caps_s,
            t.slp_s
        );
    }
}
