//! A controller-like motion planner, for estimating the cycle time a program takes on a real
//! controller (grbl, LinuxCNC) rather than the ideal `length / feed`.
//!
//! # Model
//!
//! Each motion segment is one block with a length `L`, a cruise speed `v_max` and an
//! acceleration `a` along the path:
//!
//! - **Cruise speed**: the block's feed (F, mm/min → mm/s); rapids run at
//!   [`PlannerSettings::rapid_mm_min`]. On an arc of radius `r` the normal acceleration
//!   `v²/r` may use at most √3/2 of the in-plane axis acceleration, so
//!   `v_max ≤ sqrt(√3/2 · a_plane · r)` (LinuxCNC's split of the acceleration budget on arcs).
//! - **Acceleration along the path**: on a line with unit direction `u`,
//!   `a = min_i A_i / |u_i|` over the moving axes (the axis limit projected on the block, so
//!   no axis exceeds its own limit). On an arc, half of the in-plane limit
//!   `min(A_first, A_second)` (the other share is the normal acceleration's, since
//!   0.5² + (√3/2)² = 1), and at most `A_normal / |t_normal|` for a helix.
//! - **Junction speed** between two blocks, by grbl's junction-deviation rule: with θ the angle
//!   between the exit direction `t₁` of one and the entry direction `t₂` of the next
//!   (cos θ = −t₁·t₂) and `δ` = [`PlannerSettings::junction_deviation_mm`],
//!   `v_j = sqrt(a δ sin(θ/2) / (1 − sin(θ/2)))`, `a` the smaller of the two blocks'.
//!   A straight continuation has no junction limit; a reversal stops. `v_j` never exceeds
//!   either block's cruise speed.
//! - **Look-ahead** over the whole program: the motion starts and ends at rest; a backward
//!   pass makes every entry speed reachable-to-stop (`v_in² ≤ v_out² + 2 a L`), a forward
//!   pass makes it reachable from the previous (`v_out² ≤ v_in² + 2 a L`).
//! - **Block time** from the trapezoidal (jerk-free) velocity profile between the entry and
//!   exit speeds: accelerate at `a`, cruise at `v_max`, decelerate at `a`; a triangle when the
//!   block is too short to reach `v_max`. For a straight line from rest to rest long enough to
//!   cruise, `t = L / F + F / a`.
//!
//! Zero-length blocks take no time and do not break the junction between their neighbours.
//! Dwells, tool changes and spindle ramp-up are not modelled (they are not feed-dependent).
//!
//! # Units
//! mm, mm/min for F and rapid rate, mm/s and mm/s² inside, s.

use crate::interp::{Segment, SegmentKind};
use thiserror::Error;

/// Machine parameters of the planner, with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSettings {
    /// Acceleration limit per axis X, Y, Z, mm/s². Default 500 each (the paper's Eq. 33).
    pub acc_mm_s2: [f64; 3],
    /// Rapid (G0) rate along the path, mm/min. Default 3000.
    pub rapid_mm_min: f64,
    /// Junction deviation δ, mm. Default 0.01 (grbl's default).
    pub junction_deviation_mm: f64,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        PlannerSettings {
            acc_mm_s2: [500.0; 3],
            rapid_mm_min: 3000.0,
            junction_deviation_mm: 0.01,
        }
    }
}

/// Why a program cannot be planned.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    #[error("planner setting `{name}` must be a positive finite number, got {value}")]
    Setting { name: &'static str, value: f64 },
    #[error("line {line}: the block has no positive feed, so it never ends")]
    NoFeed { line: u32 },
}

impl PlannerSettings {
    /// Checks that every limit is a positive finite number.
    pub fn validate(&self) -> Result<(), PlanError> {
        let fields = [
            ("acc_mm_s2.x", self.acc_mm_s2[0]),
            ("acc_mm_s2.y", self.acc_mm_s2[1]),
            ("acc_mm_s2.z", self.acc_mm_s2[2]),
            ("rapid_mm_min", self.rapid_mm_min),
            ("junction_deviation_mm", self.junction_deviation_mm),
        ];
        for (name, value) in fields {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlanError::Setting { name, value });
            }
        }
        Ok(())
    }
}

/// The planned motion of one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockPlan {
    /// Index into the segment list.
    pub segment: usize,
    /// 1-based source line.
    pub line: u32,
    pub length_mm: f64,
    /// Speeds at entry, at exit and the cruise speed, mm/s.
    pub v_entry_mm_s: f64,
    pub v_exit_mm_s: f64,
    pub v_max_mm_s: f64,
    /// Acceleration along the path, mm/s².
    pub acc_mm_s2: f64,
    pub time_s: f64,
}

/// The plan of a whole segment list.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    /// One per segment, in order.
    pub blocks: Vec<BlockPlan>,
    pub total_s: f64,
}

impl Plan {
    /// The time of a range of segments (e.g. a pass's), s.
    pub fn time_of(&self, segments: std::ops::Range<usize>) -> f64 {
        self.blocks
            .get(segments)
            .map_or(0.0, |b| b.iter().map(|b| b.time_s).sum())
    }
}

/// Below this a segment has no length, mm.
const TINY_MM: f64 = 1e-9;

/// Plans the motion of `segments` from rest to rest.
pub fn plan(segments: &[Segment], settings: &PlannerSettings) -> Result<Plan, PlanError> {
    settings.validate()?;
    let mut blocks = Vec::with_capacity(segments.len());
    // Tangents at entry and exit of each block with length.
    let mut tangents = Vec::with_capacity(segments.len());
    for (i, s) in segments.iter().enumerate() {
        let length_mm = s.length_mm();
        let feed_mm_s = match s.kind {
            SegmentKind::Rapid => settings.rapid_mm_min / 60.0,
            _ => s.feed_mm_min.unwrap_or(0.0) / 60.0,
        };
        let (acc, arc_limit) = block_acceleration(s, length_mm, &settings.acc_mm_s2);
        if length_mm > TINY_MM && !(feed_mm_s.is_finite() && feed_mm_s > 0.0) {
            return Err(PlanError::NoFeed { line: s.line() });
        }
        blocks.push(BlockPlan {
            segment: i,
            line: s.line(),
            length_mm,
            v_entry_mm_s: 0.0,
            v_exit_mm_s: 0.0,
            v_max_mm_s: feed_mm_s.min(arc_limit),
            acc_mm_s2: acc,
            time_s: 0.0,
        });
        tangents.push(end_tangents(s));
    }
    let moving: Vec<usize> = (0..blocks.len())
        .filter(|&i| blocks[i].length_mm > TINY_MM)
        .collect();
    // Junction limits: junction[k] is the entry speed limit of moving[k].
    let mut entry = vec![0.0f64; moving.len() + 1];
    for k in 1..moving.len() {
        let (p, n) = (&blocks[moving[k - 1]], &blocks[moving[k]]);
        let t1 = tangents[moving[k - 1]].1;
        let t2 = tangents[moving[k]].0;
        let a = p.acc_mm_s2.min(n.acc_mm_s2);
        let cos_theta = -(t1[0] * t2[0] + t1[1] * t2[1] + t1[2] * t2[2]);
        let vj = if cos_theta > 0.999_999 {
            0.0
        } else if cos_theta < -0.999_999 {
            f64::INFINITY
        } else {
            let sin_half = (0.5 * (1.0 - cos_theta)).sqrt();
            (a * settings.junction_deviation_mm * sin_half / (1.0 - sin_half)).sqrt()
        };
        entry[k] = vj.min(p.v_max_mm_s).min(n.v_max_mm_s);
    }
    // Backward: every block can still stop in time; forward: every speed is reachable.
    for k in (0..moving.len()).rev() {
        let b = &blocks[moving[k]];
        let reach = (entry[k + 1].powi(2) + 2.0 * b.acc_mm_s2 * b.length_mm).sqrt();
        entry[k] = entry[k].min(reach);
    }
    if let Some(first) = entry.first_mut() {
        *first = 0.0;
    }
    for k in 0..moving.len() {
        let b = &blocks[moving[k]];
        let reach = (entry[k].powi(2) + 2.0 * b.acc_mm_s2 * b.length_mm).sqrt();
        entry[k + 1] = entry[k + 1].min(reach);
    }
    let mut total_s = 0.0;
    for (k, &i) in moving.iter().enumerate() {
        let b = &mut blocks[i];
        b.v_entry_mm_s = entry[k];
        b.v_exit_mm_s = entry[k + 1];
        b.time_s = trapezoid_time_s(
            b.length_mm,
            b.v_entry_mm_s,
            b.v_exit_mm_s,
            b.v_max_mm_s,
            b.acc_mm_s2,
        );
        total_s += b.time_s;
    }
    Ok(Plan { blocks, total_s })
}

/// Time to travel `l` mm starting at `v0` and ending at `v1`, cruising at most at `vm`, with
/// acceleration `a` (all mm, mm/s, mm/s²). `v0`, `v1` must be reachable (the look-ahead
/// guarantees it); they are clamped to `vm`.
pub fn trapezoid_time_s(l: f64, v0: f64, v1: f64, vm: f64, a: f64) -> f64 {
    if l <= 0.0 {
        return 0.0;
    }
    let (v0, v1) = (v0.min(vm), v1.min(vm));
    let peak2 = a * l + 0.5 * (v0 * v0 + v1 * v1);
    if peak2 <= vm * vm {
        let vp = peak2.sqrt();
        if vp <= 0.0 {
            return 0.0;
        }
        return ((vp - v0) + (vp - v1)) / a;
    }
    let d_acc = (vm * vm - v0 * v0) / (2.0 * a);
    let d_dec = (vm * vm - v1 * v1) / (2.0 * a);
    (vm - v0) / a + (vm - v1) / a + (l - d_acc - d_dec).max(0.0) / vm
}

/// Acceleration along the block, mm/s², and the cruise limit from normal acceleration, mm/s.
fn block_acceleration(s: &Segment, length_mm: f64, acc: &[f64; 3]) -> (f64, f64) {
    match s.arc {
        None => {
            let mut a = f64::INFINITY;
            if length_mm > TINY_MM {
                for (i, limit) in acc.iter().enumerate() {
                    let u = ((s.end[i] - s.start[i]) / length_mm).abs();
                    if u > 1e-12 {
                        a = a.min(limit / u);
                    }
                }
            }
            (if a.is_finite() { a } else { acc[0] }, f64::INFINITY)
        }
        Some(arc) => {
            let (i, j, n) = arc.plane.axes();
            let plane = acc[i].min(acc[j]);
            let mut a = 0.5 * plane;
            if length_mm > TINY_MM {
                let tn = ((s.end[n] - s.start[n]) / length_mm).abs();
                if tn > 1e-12 {
                    a = a.min(acc[n] / tn);
                }
            }
            let v = (0.75f64.sqrt() * plane * arc.radius_mm.max(0.0)).sqrt();
            (a, if v > 0.0 { v } else { f64::INFINITY })
        }
    }
}

/// Unit tangents at the start and the end of a segment (zero for a zero-length one).
fn end_tangents(s: &Segment) -> ([f64; 3], [f64; 3]) {
    let unit = |v: [f64; 3]| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n > 0.0 {
            [v[0] / n, v[1] / n, v[2] / n]
        } else {
            [0.0; 3]
        }
    };
    match s.arc {
        None => {
            let d = unit([
                s.end[0] - s.start[0],
                s.end[1] - s.start[1],
                s.end[2] - s.start[2],
            ]);
            (d, d)
        }
        Some(arc) => {
            let (i, j, n) = arc.plane.axes();
            let sign = if arc.sweep_rad >= 0.0 { 1.0 } else { -1.0 };
            let planar = arc.radius_mm * arc.sweep_rad.abs();
            let axial = s.end[n] - s.start[n];
            let tangent_at = |p: [f64; 3]| {
                let (ri, rj) = (p[i] - arc.center[i], p[j] - arc.center[j]);
                let rn = (ri * ri + rj * rj).sqrt().max(f64::MIN_POSITIVE);
                let mut t = [0.0; 3];
                // Counter-clockwise about the normal: (−r_j, r_i).
                t[i] = -sign * rj / rn * planar;
                t[j] = sign * ri / rn * planar;
                t[n] = axial;
                unit(t)
            };
            (tangent_at(s.start), tangent_at(s.end))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interp::{Settings, interpret};
    use crate::syntax::parse;

    fn plan_text(src: &str, settings: &PlannerSettings) -> Plan {
        let i = interpret(&parse(src.as_bytes()), &Settings::default());
        assert!(!i.has_errors(), "{:?}", i.diagnostics);
        plan(&i.segments, settings).unwrap()
    }

    #[test]
    fn a_straight_line_matches_the_trapezoid_formula() {
        // 100 mm at 600 mm/min = 10 mm/s, a = 500 mm/s²: t = L/F + F/a.
        let p = plan_text("G21 G1 X100 F600\n", &PlannerSettings::default());
        let want = 100.0 / 10.0 + 10.0 / 500.0;
        assert!((p.total_s - want).abs() < 1e-9, "{} vs {want}", p.total_s);
        // Diagonal: X and Y share the move, each axis 500 → 500·√2 along the path.
        let p = plan_text("G21 G1 X60 Y60 F600\n", &PlannerSettings::default());
        let (l, a) = (60.0 * 2f64.sqrt(), 500.0 * 2f64.sqrt());
        assert!((p.total_s - (l / 10.0 + 10.0 / a)).abs() < 1e-9);
    }

    #[test]
    fn a_short_line_is_a_triangle() {
        // 1 mm at 6000 mm/min = 100 mm/s: peak sqrt(a L) = 22.4 mm/s, t = 2 sqrt(L/a).
        let p = plan_text("G21 G1 X1 F6000\n", &PlannerSettings::default());
        assert!((p.total_s - 2.0 * (1.0f64 / 500.0).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn corners_slow_down_and_straight_joints_do_not() {
        let s = PlannerSettings::default();
        let straight = plan_text("G21 G1 X50 F600\nX100\n", &s);
        let one = plan_text("G21 G1 X100 F600\n", &s);
        assert!((straight.total_s - one.total_s).abs() < 1e-9);
        let corner = plan_text("G21 G1 X50 F600\nY50\n", &s);
        assert!(corner.total_s > one.total_s);
        let v = corner.blocks[0].v_exit_mm_s;
        // 90°: sin(θ/2) = √½; v = sqrt(a δ s / (1 − s)).
        let sh = 0.5f64.sqrt();
        assert!(
            (v - (500.0 * 0.01 * sh / (1.0 - sh)).sqrt()).abs() < 1e-9,
            "{v}"
        );
        // A reversal stops.
        let back = plan_text("G21 G1 X50 F600\nX0\n", &s);
        assert_eq!(back.blocks[0].v_exit_mm_s, 0.0);
    }

    #[test]
    fn tangent_arcs_keep_speed_and_small_arcs_are_limited() {
        let s = PlannerSettings::default();
        let p = plan_text("G21 G17 G1 X10 F600\nG3 X20 Y10 I0 J10\nG1 Y20\n", &s);
        assert!(p.blocks[0].v_exit_mm_s > 9.99, "{:?}", p.blocks[0]);
        let p = plan_text("G21 G17 G1 X0.1 F6000\nG3 X0.2 Y0.1 I0 J0.1\n", &s);
        assert!(p.blocks[1].v_max_mm_s < (0.75f64.sqrt() * 500.0 * 0.1).sqrt() + 1e-9);
    }

    #[test]
    fn bad_settings_and_feeds_are_errors() {
        let s = PlannerSettings {
            rapid_mm_min: f64::NAN,
            ..PlannerSettings::default()
        };
        assert!(matches!(
            plan(&[], &s),
            Err(PlanError::Setting {
                name: "rapid_mm_min",
                ..
            })
        ));
        let lenient = Settings {
            lenient: true,
            ..Settings::default()
        };
        let i = interpret(&parse(b"G1 X1\n"), &lenient);
        assert!(matches!(
            plan(&i.segments, &PlannerSettings::default()),
            Err(PlanError::NoFeed { line: 1 })
        ));
    }
}
