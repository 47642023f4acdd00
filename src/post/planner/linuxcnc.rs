//! LinuxCNC 2.9's trajectory planner, as its documentation describes it.
//!
//! - **Lines** as grbl's: F clamped to the per-axis maximum velocities projected on the
//!   direction, the per-axis accelerations likewise.
//! - **Arcs** stay arcs. The acceleration budget is split between the normal and the tangential
//!   direction (√3/2 and 1/2 of the in-plane axis limit, so that their squares add up to one):
//!   `v ≤ √(√3/2 · A_plane · r)` on the arc, `a = ½ A_plane` along it (and at most
//!   `A_n / |t_n|` for a helix).
//! - **Corners** are blended by an arc tangent to both neighbours: for a turn φ between them,
//!   the blend's radius is the largest with its tangent points within half of the shorter
//!   neighbour, `R ≤ ½ min(L₁, L₂) / tan(φ/2)`, and, with a G64 P tolerance T, straying at most
//!   T from the corner, `R ≤ T cos(φ/2) / (1 − cos(φ/2))`. The blend runs at
//!   `v = √(√3/2 · A_j · R)`, `A_j` the axis limits projected on the turn's direction.
//!   Tangent joints keep their speed; a reversal stops.
//! - **Look-ahead** over the arc-blend optimization depth (`ARC_BLEND_OPTIMIZATION_DEPTH`).
//!
//! Not modelled: the blend's own length (the corner's path is taken as the programmed one), the
//! segment-length floor of one servo period, jerk (2.9's planner has none), G61 exact stop.

use super::{Move, PlannerSettings, TINY_MM, along, end_tangents, feed_mm_s};
use crate::interp::Segment;

/// Share of the acceleration an arc or a blend may use normal to the path.
const NORMAL_SHARE: f64 = 0.866_025_403_784_438_6;

/// The moves of a segment list: one per segment with length.
pub fn moves(segments: &[Segment], settings: &PlannerSettings) -> Vec<Move> {
    let rate_mm_s = settings.max_rate_mm_min.map(|r| r / 60.0);
    let acc = &settings.acc_mm_s2;
    let mut out: Vec<Move> = Vec::with_capacity(segments.len());
    let mut last: Option<([f64; 3], f64)> = None;
    for (i, s) in segments.iter().enumerate() {
        let length = s.length_mm();
        if length <= TINY_MM {
            continue;
        }
        let (t_in, t_out) = end_tangents(s);
        let (rate, a, arc_cap) = match s.arc {
            None => (along(&rate_mm_s, t_in), along(acc, t_in), f64::INFINITY),
            Some(arc) => {
                let (p, q, n) = arc.plane.axes();
                let plane = acc[p].min(acc[q]);
                let mut a = 0.5 * plane;
                let tn = ((s.end[n] - s.start[n]) / length).abs();
                if tn > 1e-12 {
                    a = a.min(acc[n] / tn);
                }
                let cap = (NORMAL_SHARE * plane * arc.radius_mm.max(0.0)).sqrt();
                let rate = rate_mm_s[p].min(rate_mm_s[q]);
                (rate, a, if cap > 0.0 { cap } else { f64::INFINITY })
            }
        };
        let feed = feed_mm_s(s);
        out.push(Move {
            segment: i,
            u0_mm: 0.0,
            length_mm: length,
            v_max_mm_s: feed.map_or(rate, |f| f.min(rate)).min(arc_cap),
            acc_mm_s2: a,
            junction_mm_s: last.map_or(0.0, |(t1, l1)| {
                blend_mm_s(t1, t_in, l1.min(length), acc, settings.blend_tolerance_mm)
            }),
        });
        last = Some((t_out, length));
    }
    out
}

/// The speed of the blend arc between directions `t1` and `t2` whose neighbours are at least
/// `shorter_mm` long, mm/s.
fn blend_mm_s(
    t1: [f64; 3],
    t2: [f64; 3],
    shorter_mm: f64,
    acc: &[f64; 3],
    tolerance_mm: Option<f64>,
) -> f64 {
    let cos_phi = (t1[0] * t2[0] + t1[1] * t2[1] + t1[2] * t2[2]).clamp(-1.0, 1.0);
    if cos_phi > 0.999_999 {
        return f64::INFINITY;
    }
    if cos_phi < -0.999_999 {
        return 0.0;
    }
    let half = 0.5 * cos_phi.acos();
    let mut r = 0.5 * shorter_mm / half.tan();
    if let Some(t) = tolerance_mm {
        r = r.min(t * half.cos() / (1.0 - half.cos()));
    }
    let j = super::unit([t2[0] - t1[0], t2[1] - t1[1], t2[2] - t1[2]]);
    (NORMAL_SHARE * along(acc, j) * r).sqrt()
}

#[cfg(test)]
mod tests {
    use super::super::tests::plan_text;
    use super::super::{ControllerKind, PlannerSettings};

    fn linuxcnc() -> PlannerSettings {
        PlannerSettings::for_controller(ControllerKind::Linuxcnc)
    }

    #[test]
    fn small_arcs_are_limited_by_the_normal_share() {
        let p = plan_text("G21 G17 G1 X0.1 F6000\nG3 X0.2 Y0.1 I0 J0.1\n", &linuxcnc());
        let cap = (0.75f64.sqrt() * 500.0 * 0.1).sqrt();
        assert!(p.blocks[1].v_max_mm_s <= cap + 1e-9);
        let p = plan_text(
            "G21 G17 G1 X10 F600\nG3 X20 Y10 I0 J10\nG1 Y20\n",
            &linuxcnc(),
        );
        assert!(p.blocks[0].v_exit_mm_s > 9.99, "{:?}", p.blocks[0]);
    }

    #[test]
    fn a_tolerance_slows_corner_blends() {
        // 90° between 10 mm lines: R = 5 mm without P (v = √(√3/2 · 500√2 · 5) ≈ 55 mm/s, so the
        // 10 mm/s feed holds); with P0.001, R = 0.001 cos 45° / (1 − cos 45°) ≈ 2.4 µm.
        let src = "G21 G1 X10 F600\nY10\n";
        let free = plan_text(src, &linuxcnc());
        assert!((free.blocks[0].v_exit_mm_s - 10.0).abs() < 1e-9);
        let tight = PlannerSettings {
            blend_tolerance_mm: Some(0.001),
            ..linuxcnc()
        };
        let p = plan_text(src, &tight);
        let c = 0.5f64.sqrt();
        let r = 0.001 * c / (1.0 - c);
        let want = (0.75f64.sqrt() * 500.0 * 2f64.sqrt() * r).sqrt();
        assert!((p.blocks[0].v_exit_mm_s - want).abs() < 1e-9);
    }
}
