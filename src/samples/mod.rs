//! The three sample parts of the paper's experiments (Sec. 4.2, Fig. 9) as complete G-code
//! programs: an airfoil, a tensile test specimen and a spur gear.
//!
//! # The programs
//!
//! Each part is 4.5 mm high and cut from the top of the stock (Z0) in three levels, Z−1.5,
//! Z−3.0 and Z−4.5. Each level has six iso-contour passes round the outside of the part, the
//! outermost first, with a 1/8" (3.175 mm) two-flute flat endmill. Pass k follows the part
//! outline offset outward by
//!
//! ```text
//! d_k = D/2 + δ_k,   D = 3.175 mm,   δ = (2.0, 1.4 | 0.8, 0.4 | 0.15, 0.0) mm
//!                                          roughing   semi-finishing   finishing
//! ```
//!
//! (δ is the stock left on the part). A pass classifier that looks at d_k − d_5, the offset
//! from the innermost pass, sees 2.0 and 1.4 (roughing, > 1 mm), 0.8 and 0.4 (semi-finishing,
//! ≤ 1 mm) and 0.15 and 0 (finishing, ≤ 0.25 mm).
//!
//! The gear leaves less stock, δ = (1.5, 1.1 | 0.7, 0.45 | 0.24, 0.0) mm, in the same three
//! classes (1.5 and 1.1 > 1 mm, 0.7 and 0.45 ≤ 1 mm, 0.24 and 0 ≤ 0.25 mm): its tooth roots
//! are concave arcs of radius 4.6 mm, and the tool centre of a pass runs round them on an arc
//! of 4.6 − d_k, so the nearer the outer passes stay to the part, the wider the arc they
//! turn on and the less they take per mm of path there (the reasons are in `gear.rs`).
//!
//! Every pass is climb milling with M3, so it runs clockwise seen from +Z (G2 on convex arcs),
//! and has the same linking, as a CAM system posts it: rapid to the lead-in start at Z5, rapid
//! to Z1, plunge to the level at F120, a tangent quarter-circle lead-in (G3, radius 2 mm,
//! outside the pass), the closed contour at F360 (40 % of V_max = 15 mm/s, the paper's
//! conservative feed), the mirrored lead-out, and a rapid retract to Z5. The contour of a pass
//! starts and ends on exactly the same printed coordinates. Every pass of a part enters at the
//! same place: where a fixed ray from inside the part (airfoil, gear) or the part's axis
//! (tensile) crosses it, on a convex stretch where the lead arcs cannot touch the part.
//!
//! # Offsets
//!
//! The tensile specimen is lines and arcs, and its offsets are built analytically
//! ([`tensile`]), so its passes post as G1/G2/G3. The airfoil and the gear are divided into
//! chords within 1 µm of the curves and offset with [`geo::Buffer`] (round joins at convex
//! corners such as the gear's tooth tips; it would also trim the offsets of concave
//! stretches where they overlap, which the gear's R4.6 roots no longer have).
//! The result is simplified (Ramer–Douglas–Peucker, 2 µm), so the posted G1 chords stay within
//! about 5 µm of the exact offset curve.
//!
//! # Determinism
//!
//! Geometry uses only `+ − × ÷ sqrt` (correctly rounded by IEEE 754) and the trigonometry of
//! the pure-Rust `libm` crate (the same code, so the same bits, on every platform, unlike the
//! C library behind `f64::sin`), so it is the same on every machine; every printed
//! coordinate is rounded to an integer number of micrometres before it is printed
//! ([`gcode::Um`]). The polygon offset runs in i_overlay's
//! integer arithmetic; its round joins rotate by an angle from the platform's `acos`/`sin_cos`,
//! which could change a printed digit only if a point fell within about 1e-13 mm of a rounding
//! boundary.

mod airfoil;
mod gcode;
mod gear;
mod tensile;

use gcode::{Move, PassPath, Um, Writer};
use geo::{Buffer, Coord, LineString, Polygon, Simplify};
use std::fmt;
use std::str::FromStr;

/// Tool diameter: 1/8" two-flute flat endmill, mm.
pub const TOOL_DIAMETER_MM: f64 = 3.175;
/// Stock left on the part by each pass of a level, outermost first: two roughing, two
/// semi-finishing, two finishing passes, mm (airfoil and tensile specimen).
pub const STOCK_LEFT_MM: [f64; 6] = [2.0, 1.4, 0.8, 0.4, 0.15, 0.0];
/// The gear's stock left per pass, mm, in the same classes: less than the other parts' so
/// that the outer passes turn round the tooth roots on wider arcs (`gear.rs` says why).
pub const GEAR_STOCK_LEFT_MM: [f64; 6] = [1.5, 1.1, 0.7, 0.45, 0.24, 0.0];
/// The cutting levels, mm (top of stock Z0).
pub const Z_LEVELS_MM: [f64; 3] = [-1.5, -3.0, -4.5];
/// Cutting feed, mm/min: 40 % of 15 mm/s.
pub const CUT_FEED_MM_MIN: f64 = 360.0;
/// Plunge feed, mm/min.
pub const PLUNGE_FEED_MM_MIN: f64 = 120.0;
/// Spindle speed, rev/min (M3).
pub const SPINDLE_RPM: u32 = 10_000;
/// Clearance height for rapids between passes, mm.
pub const CLEARANCE_Z_MM: f64 = 5.0;
/// Height down to which the tool rapids before the plunge, mm.
pub const APPROACH_Z_MM: f64 = 1.0;
/// Radius of the quarter-circle lead-in and lead-out arcs, mm.
pub const LEAD_RADIUS_MM: f64 = 2.0;

/// Chord tolerance of the part outlines, mm.
const OUTLINE_TOL_MM: f64 = 0.001;
/// Ramer–Douglas–Peucker tolerance applied to the buffered passes, mm.
const SIMPLIFY_TOL_MM: f64 = 0.002;
/// Round joins of the buffer: at most this angle per chord, rad; each chord then departs
/// from the true arc by at most d (1 − cos θ) ≤ 3.59 mm × 0.0008 = 3 µm.
const JOIN_STEP_RAD: f64 = 0.04;

/// The stock `part` leaves after each pass of a level, outermost first, mm.
pub fn stock_left_mm(part: Part) -> [f64; 6] {
    match part {
        Part::Gear => GEAR_STOCK_LEFT_MM,
        Part::Airfoil | Part::Tensile => STOCK_LEFT_MM,
    }
}

/// The tool-centre offset of pass `k` (0..6; a larger `k` counts as the innermost pass) of
/// `part` from the part outline, mm: tool radius plus stock left.
pub fn pass_offset_mm(part: Part, k: usize) -> f64 {
    let stock = stock_left_mm(part);
    TOOL_DIAMETER_MM / 2.0 + stock[k.min(stock.len() - 1)]
}

/// A sample part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    /// NACA 4412 profile, chord 40 mm.
    Airfoil,
    /// ASTM D638 Type V dog-bone, 63.5 mm long.
    Tensile,
    /// Spur gear, module 10, 10 teeth, 120 mm tip diameter, R4.6 root fillets.
    Gear,
}

impl Part {
    /// Every part, in the order of the paper's Fig. 9.
    pub const ALL: [Part; 3] = [Part::Airfoil, Part::Tensile, Part::Gear];

    /// The name on the command line and of the file in `samples/`.
    pub fn name(self) -> &'static str {
        match self {
            Part::Airfoil => "airfoil",
            Part::Tensile => "tensile",
            Part::Gear => "gear",
        }
    }

    /// Lines of the program header that say why the part is cut as it is (the gear's).
    fn header_notes(self) -> &'static [&'static str] {
        match self {
            Part::Gear => gear::HEADER_NOTES,
            Part::Airfoil | Part::Tensile => &[],
        }
    }

    fn description(self) -> &'static str {
        match self {
            Part::Airfoil => airfoil::DESCRIPTION,
            Part::Tensile => tensile::DESCRIPTION,
            Part::Gear => gear::DESCRIPTION,
        }
    }
}

impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A part name that is not one of the samples.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown sample part `{0}`: expected airfoil, tensile or gear")]
pub struct UnknownPart(pub String);

impl FromStr for Part {
    type Err = UnknownPart;

    fn from_str(s: &str) -> Result<Part, UnknownPart> {
        Part::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| UnknownPart(s.to_string()))
    }
}

/// The part outline (the finished part's contour in the XY plane, mm), counter-clockwise,
/// as chords within 1 µm of the true curves.
pub fn outline(part: Part) -> Polygon<f64> {
    let pts = match part {
        Part::Airfoil => airfoil::outline(),
        Part::Tensile => tensile::outline(OUTLINE_TOL_MM),
        Part::Gear => gear::outline(OUTLINE_TOL_MM),
    };
    let coords = pts.into_iter().map(|[x, y]| Coord { x, y }).collect();
    Polygon::new(LineString::new(coords), vec![])
}

/// The complete program for `part`: deterministic, byte-identical on every run and machine.
pub fn generate(part: Part) -> String {
    let stock = stock_left_mm(part);
    let passes: Vec<PassPath> = (0..stock.len())
        .map(|k| pass_path(part, pass_offset_mm(part, k)))
        .collect();
    let z_um = |z: f64| (z * 1000.0).round() as i64;
    let cut = CUT_FEED_MM_MIN as u32;
    let plunge = PLUNGE_FEED_MM_MIN as u32;
    let name = part.name();

    let mut w = Writer::default();
    w.line("%");
    w.comment(&format!("feedopt sample {name}: {}", part.description()));
    w.comment(&format!(
        "generated by feedopt; regenerate with: cargo run -- sample {name} -o samples/{name}.nc"
    ));
    w.comment("T1 D=3.175 CR=0. - ZMIN=-4.5 - flat end mill, 2 flutes");
    w.comment("material: acetal; part height 4.5 mm; top of stock Z0");
    w.comment("3 levels Z-1.5 Z-3.0 Z-4.5, 6 iso-contour passes each, outermost first");
    w.comment(&format!(
        "stock left per pass: roughing {:.3} {:.3}, semi-finishing {:.3} {:.3}, finishing {:.3} {:.3} mm",
        stock[0], stock[1], stock[2], stock[3], stock[4], stock[5]
    ));
    for note in part.header_notes() {
        w.comment(note);
    }
    w.comment(
        "tool-centre path = outline offset by tool radius 1.5875 + stock left; climb, clockwise",
    );
    w.comment(&format!(
        "feeds: cutting F{cut} mm/min, plunge F{plunge} mm/min; lead arcs R{}",
        gcode::mm3((LEAD_RADIUS_MM * 1000.0) as i64)
    ));
    w.line("G90 G94 G17 G21");
    w.line("G54");
    w.line("T1 M6");
    w.line(&format!("S{SPINDLE_RPM} M3"));
    w.rapid_z(z_um(CLEARANCE_Z_MM));
    for (level, &z) in Z_LEVELS_MM.iter().enumerate() {
        for (k, pass) in passes.iter().enumerate() {
            let kind = match k {
                0 | 1 => "roughing",
                2 | 3 => "semi-finishing",
                _ => "finishing",
            };
            w.comment(&format!(
                "level {} Z{:.1}, pass {}/6 {kind}, stock left {:.3} mm, offset {:.4} mm",
                level + 1,
                z,
                k + 1,
                stock[k],
                pass_offset_mm(part, k)
            ));
            w.rapid_xy(pass.start);
            w.rapid_z(z_um(APPROACH_Z_MM));
            w.feed_z(z_um(z), plunge);
            for &m in &pass.moves {
                w.feed_move(m, cut);
            }
            w.rapid_z(z_um(CLEARANCE_Z_MM));
        }
    }
    w.line("M5");
    w.line("M30");
    w.line("%");
    w.into_string()
}

/// Lead-in, closed contour and lead-out of one pass at tool-centre offset `d_mm`.
fn pass_path(part: Part, d_mm: f64) -> PassPath {
    let (entry, contour) = match part {
        Part::Tensile => tensile::contour(d_mm),
        Part::Airfoil => buffered_contour(&outline(part), d_mm, airfoil::ENTRY_RAY),
        Part::Gear => buffered_contour(&outline(part), d_mm, gear::ENTRY_RAY),
    };
    with_leads(entry, contour)
}

/// Adds the tangent quarter-circle lead-in before and lead-out after a closed clockwise
/// contour that starts and ends at `entry`. Both arcs are G3 (centre on the left, outside the
/// clockwise contour), tangent to the contour's first and last move at the entry.
fn with_leads(entry: Um, contour: Vec<Move>) -> PassPath {
    let first = tangent_out(entry, contour[0]);
    let before_end = match contour.len() {
        1 => entry,
        n => contour[n - 2].end(),
    };
    let last = tangent_in(before_end, contour[contour.len() - 1]);
    let e = entry.mm();
    let r = LEAD_RADIUS_MM;
    // Left normal of the direction of travel t: (−t_y, t_x).
    let c_in = [e[0] - r * first[1], e[1] + r * first[0]];
    let start = Um::from_mm([c_in[0] - r * first[0], c_in[1] - r * first[1]]);
    let c_out = [e[0] - r * last[1], e[1] + r * last[0]];
    let leave = Um::from_mm([c_out[0] + r * last[0], c_out[1] + r * last[1]]);
    let mut moves = Vec::with_capacity(contour.len() + 2);
    moves.push(Move::Arc {
        end: entry,
        center: Um::from_mm(c_in),
        ccw: true,
    });
    moves.extend(contour);
    moves.push(Move::Arc {
        end: leave,
        center: Um::from_mm(c_out),
        ccw: true,
    });
    PassPath { start, moves }
}

/// Unit direction of travel at the start of move `m` from `from`.
fn tangent_out(from: Um, m: Move) -> [f64; 2] {
    let (a, b) = (from.mm(), m.end().mm());
    match m {
        Move::Line(_) => unit([b[0] - a[0], b[1] - a[1]]),
        Move::Arc { center, ccw, .. } => arc_tangent(a, center.mm(), ccw),
    }
}

/// Unit direction of travel at the end of move `m` that starts at `from`.
fn tangent_in(from: Um, m: Move) -> [f64; 2] {
    let (a, b) = (from.mm(), m.end().mm());
    match m {
        Move::Line(_) => unit([b[0] - a[0], b[1] - a[1]]),
        Move::Arc { center, ccw, .. } => arc_tangent(b, center.mm(), ccw),
    }
}

/// Direction of travel at point `p` of an arc about `c`.
fn arc_tangent(p: [f64; 2], c: [f64; 2], ccw: bool) -> [f64; 2] {
    let r = unit([p[0] - c[0], p[1] - c[1]]);
    if ccw { [-r[1], r[0]] } else { [r[1], -r[0]] }
}

fn unit(v: [f64; 2]) -> [f64; 2] {
    let l = (v[0] * v[0] + v[1] * v[1]).sqrt();
    [v[0] / l, v[1] / l]
}

/// Appends the points of the arc about `c` of radius `r` from angle `t0` through `sweep`
/// (rad, positive counter-clockwise), without the start point, as equal chords no farther
/// than `tol_mm` from the arc (the sagitta of a chord of angle θ is r θ² / 8 at most).
fn arc_fill(out: &mut Vec<[f64; 2]>, c: [f64; 2], r: f64, t0: f64, sweep: f64, tol_mm: f64) {
    let step = (8.0 * tol_mm / r).sqrt();
    let n = (sweep.abs() / step).ceil().max(1.0) as usize;
    for k in 1..=n {
        let (s, co) = libm::sincos(t0 + sweep * k as f64 / n as f64);
        out.push([c[0] + r * co, c[1] + r * s]);
    }
}

/// The closed clockwise polyline at offset `d_mm` outside `part`, starting and ending at the
/// outermost crossing of the ray `(origin, dir)`, as G1 moves in micrometres.
fn buffered_contour(part: &Polygon<f64>, d_mm: f64, ray: ([f64; 2], [f64; 2])) -> (Um, Vec<Move>) {
    use geo::algorithm::buffer::{BufferStyle, LineJoin};
    let style = BufferStyle::new(d_mm).line_join(LineJoin::Round(JOIN_STEP_RAD));
    let offset = part.buffer_with_style(style);
    assert_eq!(
        offset.0.len(),
        1,
        "the offset of a sample part is one polygon"
    );
    let mut ring: Vec<[f64; 2]> = offset.0[0]
        .exterior()
        .0
        .iter()
        .map(|c| [c.x, c.y])
        .collect();
    if ring.first() == ring.last() {
        ring.pop();
    }
    if signed_area(&ring) > 0.0 {
        ring.reverse();
    }
    // Split the crossed segment at the entry and start the ring there.
    let (origin, dir) = ray;
    let (i, entry) = ray_crossing(&ring, origin, dir).expect("the entry ray crosses every pass");
    let n = ring.len();
    let mut path = vec![entry];
    path.extend((1..=n).map(|k| ring[(i + k) % n]));
    if path[path.len() - 1] == entry {
        path.pop();
    }
    path.push(entry);
    let line: LineString<f64> = path.into_iter().map(|[x, y]| Coord { x, y }).collect();
    let simple = line.simplify(SIMPLIFY_TOL_MM);
    let mut moves = Vec::with_capacity(simple.0.len());
    let entry_um = Um::from_mm(entry);
    let mut last = entry_um;
    for c in &simple.0[1..] {
        let p = Um::from_mm([c.x, c.y]);
        if p != last {
            moves.push(Move::Line(p));
            last = p;
        }
    }
    assert_eq!(last, entry_um, "the contour closes on its entry");
    (entry_um, moves)
}

/// Shoelace area, positive for counter-clockwise.
fn signed_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

/// The crossing of the closed ring with the ray farthest along the ray: the index of the
/// segment's first point and the crossing (which is that point when the ray hits a vertex).
fn ray_crossing(ring: &[[f64; 2]], o: [f64; 2], u: [f64; 2]) -> Option<(usize, [f64; 2])> {
    let cross = |a: [f64; 2], b: [f64; 2]| a[0] * b[1] - a[1] * b[0];
    let n = ring.len();
    let mut best: Option<(f64, usize, [f64; 2])> = None;
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let denom = cross(u, e);
        if denom == 0.0 {
            continue;
        }
        let ao = [a[0] - o[0], a[1] - o[1]];
        // o + λ u = a + s e.
        let lambda = cross(ao, e) / denom;
        let s = cross(ao, u) / denom;
        if !(0.0..1.0).contains(&s) || lambda <= 0.0 {
            continue;
        }
        if best.is_none_or(|(l, _, _)| lambda > l) {
            let p = if s == 0.0 {
                a
            } else {
                [a[0] + s * e[0], a[1] + s * e[1]]
            };
            best = Some((lambda, i, p));
        }
    }
    best.map(|(_, i, p)| (i, p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names_round_trip() {
        for p in Part::ALL {
            assert_eq!(p.to_string().parse::<Part>(), Ok(p));
        }
        let err = "cube".parse::<Part>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown sample part `cube`: expected airfoil, tensile or gear"
        );
    }

    #[test]
    fn ray_crossing_takes_the_outermost() {
        let square = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
        assert_eq!(
            ray_crossing(&square, [0.0, 0.0], [1.0, 0.0]),
            Some((1, [1.0, 0.0]))
        );
        assert_eq!(
            ray_crossing(&square, [0.0, 0.0], [0.0, 1.0]),
            Some((2, [0.0, 1.0]))
        );
        assert_eq!(ray_crossing(&square, [5.0, 0.0], [1.0, 0.0]), None);
    }

    #[test]
    fn leads_are_tangent_quarter_arcs_outside() {
        // A clockwise square contour entered at the middle of its right side, going down.
        let e = Um { x: 10_000, y: 0 };
        let contour = vec![
            Move::Line(Um {
                x: 10_000,
                y: -10_000,
            }),
            Move::Line(Um {
                x: -10_000,
                y: -10_000,
            }),
            Move::Line(Um {
                x: -10_000,
                y: 10_000,
            }),
            Move::Line(Um {
                x: 10_000,
                y: 10_000,
            }),
            Move::Line(e),
        ];
        let p = with_leads(e, contour);
        assert_eq!(
            p.start,
            Um {
                x: 12_000,
                y: 2_000
            }
        );
        assert_eq!(
            p.moves[0],
            Move::Arc {
                end: e,
                center: Um { x: 12_000, y: 0 },
                ccw: true
            }
        );
        assert_eq!(
            p.moves[6],
            Move::Arc {
                end: Um {
                    x: 12_000,
                    y: -2_000
                },
                center: Um { x: 12_000, y: 0 },
                ccw: true
            }
        );
    }
}
