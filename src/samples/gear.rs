//! Spur gear: module m = 10 mm, z = 10 teeth, pressure angle α = 20°, standard addendum and
//! dedendum (m, 1.25 m), root fillet radius 0.46 m, no profile shift.
//!
//! ```text
//! pitch radius   r_p = m z / 2 = 50          base radius r_b = r_p cos α = 46.985
//! tip radius     r_a = r_p + m = 60          root radius r_f = r_p − 1.25 m = 37.5
//! involute from the base circle, roll angle t:
//!     P(t) = r_b (cos(β₀ + t) + t sin(β₀ + t),  sin(β₀ + t) − t cos(β₀ + t))
//!     |P| = r_b √(1 + t²),  polar angle β₀ + t − atan t,  radius of curvature r_b t
//! half tooth angle at the base circle  ψ_b = π/(2z) + inv α,   inv α = tan α − α
//! tip at t_a = √((r_a/r_b)² − 1)
//! ```
//!
//! Tooth 0 is centred on +X; its lower flank starts at β₀ = −ψ_b and the upper flank is its
//! mirror image. With z = 10 < 17 the base circle lies above the root circle, so below the
//! base circle each flank continues radially down to a fillet of radius 0.46 m = 4.6 mm
//! tangent to the flank and to the root circle (the common CAD form of a gear whose generated
//! undercut is not modelled).
//!
//! # Why module 10, 10 teeth and R4.6 roots
//!
//! The tool is the 1/8" (3.175 mm) end mill of the paper's Fig. 9c, and at 40 % of the limits
//! no pass may reach T_max = 0.075 N·m. What loads the tool is the tooth root. Below the base
//! circle the space between two radial flanks is a wedge of half-angle π/z − ψ_b = 8.15°
//! whatever the module, and a tool-centre path at offset d meets itself where the space is 2d
//! wide. Module 4 (4.25 mm wide at the root circle, R1.52 fillets) had every pass meet itself
//! above the root in a sharp V; the first roughing pass's V was 21.9 mm from the centre, the
//! second's, 0.6 mm of offset later, 20.5 mm: 1.4 mm deeper into the space at full width, a
//! slot, and the level-1 passes read 0.11–0.14 N·m at 40 %. Where the tool centre turns round
//! a concave arc of radius R with a radial step a, it sweeps (R + r − a/2) / R times the
//! material of a straight cut (r = 1.5875 mm, the tool radius), so the root must be a wide
//! arc for every pass, the outermost too: R = ρ − d_0 well above zero. A 10-tooth space holds
//! a fillet tangent to both flanks and the root of at most r_f sin 8.15° / (1 + sin 8.15°)
//! = 0.465 m. Module 10 with 0.46 m (R4.6, joined by 2.5 mm of root circle) and the gear's own
//! stock left (1.5, 1.1 | 0.7, 0.45 | 0.24, 0 mm, in `mod.rs`, so d_0 = 3.09 mm) lets the
//! first roughing pass turn on a 1.5 mm arc and the finishing passes on 2.9–3.0 mm arcs.
//! Measured on level 1 (`feedopt simulate --feed-percent 40 --summary-json`, seeds 1, 2, 3
//! and 7): at most 0.062–0.066 N·m on roughing, 0.055 N·m on semi-finishing, 0.048 N·m on
//! finishing; at 100 % the two roughing passes reach 0.114–0.116 and 0.083–0.085 N·m, over
//! T_max. Module 8 (R3.68, the other parts' stock) still read 0.094 N·m at 40 %, module 9
//! (R4.15, this stock but 0.4 and 0.2 mm left by passes 4 and 5) 0.069 N·m, over 0.9 T_max. The
//! finishing passes cut the whole root: the fillet is 2.9 times the tool radius. The last
//! pass takes 0.24 mm, so that the tool cuts rather than rubs; with it the last pass's
//! contour error passes 15 µm at full feed on seeds 1, 3 and 7 (16.6, 17.0, 16.0 µm), not on
//! seed 2 (14.5 µm; with 0.12 mm it was 14.0–15.3 µm on seeds 1 and 7), while the finishing
//! passes stay at 9.8–11.5 µm at 40 % (seeds 1, 2, 3, 7). The part is
//! 120 mm across the tips, well inside the Nomad 3's 203 × 203 mm bed; each pass is 2.8
//! times as long as the module-4 gear's (pass 7: 633.7 against 223.9 mm).
//!
//! Every curve is divided into chords no farther than 1 µm from it: uniform steps in t for the
//! involute (its radius of curvature is largest at the tip), uniform angles for the arcs.

use libm::{atan, atan2, sincos as sin_cos};
use std::f64::consts::PI;

/// Module, mm.
const MODULE_MM: f64 = 10.0;
/// Number of teeth.
const TEETH: usize = 10;
/// Pressure angle, rad (20°).
const PRESSURE_ANGLE: f64 = PI / 9.0;
/// Root fillet radius as a multiple of the module.
const FILLET_PER_MODULE: f64 = 0.46;

/// One-line description for the program header.
pub const DESCRIPTION: &str = "spur gear, module 10, 10 teeth, pressure angle 20 deg, \
tip dia 120.000 mm, root dia 75.000 mm, root fillets R4.600; centred on X0 Y0";

/// Why the gear is cut as it is, for the program header.
pub const HEADER_NOTES: &[&str] = &[
    "module 10 so the roots take R4.6 fillets, 2.9 x the tool radius: every pass turns round",
    "a root on an arc, none slots into a tooth space; less stock left than the other parts so",
    "the outer passes turn on wider arcs; the last pass takes 0.24 mm so the tool cuts, not rubs",
];

/// Where the passes start: the middle of the tip of tooth 0, on +X.
pub const ENTRY_RAY: ([f64; 2], [f64; 2]) = ([0.0, 0.0], [1.0, 0.0]);

/// The gear outline, counter-clockwise from the middle of the space below tooth 0, not closed;
/// chords within `tol_mm` of the curves.
pub fn outline(tol_mm: f64) -> Vec<[f64; 2]> {
    let half = half_tooth(tol_mm);
    // One tooth from the middle of the space below it to the middle of the space above it:
    // the lower half, then its mirror image backwards (without repeating the tip middle, and
    // without the last point, which is where the next tooth starts).
    let mut tooth = half.clone();
    tooth.extend(half.iter().rev().skip(1).map(|p| [p[0], -p[1]]));
    tooth.pop();
    let mut pts = Vec::with_capacity(TEETH * tooth.len());
    for j in 0..TEETH {
        let (s, c) = sin_cos(2.0 * PI * j as f64 / TEETH as f64);
        pts.extend(
            tooth
                .iter()
                .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1]]),
        );
    }
    pts
}

/// The lower half of tooth 0, counter-clockwise from the middle of the space below it
/// (polar angle −π/z on the root circle) to the middle of its tip (r_a, 0).
fn half_tooth(tol_mm: f64) -> Vec<[f64; 2]> {
    let m = MODULE_MM;
    let rp = m * TEETH as f64 / 2.0;
    let (sa, ca) = sin_cos(PRESSURE_ANGLE);
    let rb = rp * ca;
    let ra = rp + m;
    let rf = rp - 1.25 * m;
    let rho = FILLET_PER_MODULE * m;
    let inv_alpha = sa / ca - PRESSURE_ANGLE;
    let psi_b = PI / (2.0 * TEETH as f64) + inv_alpha;

    // The radial flank below the base circle, direction u, and its normal n into the space.
    let (s, c) = sin_cos(-psi_b);
    let u = [c, s];
    let n = [s, -c];
    // Fillet centre: ρ from the flank line on the space side, r_f + ρ from the gear centre.
    let a = ((rf + rho) * (rf + rho) - rho * rho).sqrt();
    let fc = [a * u[0] + rho * n[0], a * u[1] + rho * n[1]];
    let on_root = [fc[0] * rf / (rf + rho), fc[1] * rf / (rf + rho)];
    let on_flank = [a * u[0], a * u[1]];
    debug_assert!(a < rb, "the fillet must end below the base circle");

    let mut pts = Vec::new();
    // Root circle from the middle of the space to the fillet.
    let space_mid = -PI / TEETH as f64;
    let (s0, c0) = sin_cos(space_mid);
    pts.push([rf * c0, rf * s0]);
    let root_end = atan2(on_root[1], on_root[0]);
    super::arc_fill(
        &mut pts,
        [0.0, 0.0],
        rf,
        space_mid,
        root_end - space_mid,
        tol_mm,
    );
    *pts.last_mut().expect("the arc has an end") = on_root;
    // The fillet turns clockwise about its centre (the outline is concave there).
    let f0 = atan2(on_root[1] - fc[1], on_root[0] - fc[0]);
    let mut f_sweep = atan2(on_flank[1] - fc[1], on_flank[0] - fc[0]) - f0;
    if f_sweep > 0.0 {
        f_sweep -= 2.0 * PI;
    }
    super::arc_fill(&mut pts, fc, rho, f0, f_sweep, tol_mm);
    *pts.last_mut().expect("the arc has an end") = on_flank;
    // The radial flank up to the base circle, then the involute to the tip. Uniform steps in
    // t: the chord error of a step dt is at most r_b t_a dt² / 8.
    let ta = ((ra / rb) * (ra / rb) - 1.0).sqrt();
    let steps = (ta / (8.0 * tol_mm / (rb * ta)).sqrt()).ceil().max(1.0) as usize;
    for k in 0..=steps {
        let t = ta * k as f64 / steps as f64;
        let (s, c) = sin_cos(-psi_b + t);
        pts.push([rb * (c + t * s), rb * (s - t * c)]);
    }
    // Tip circle to the middle of the tooth.
    let tip_start = -psi_b + ta - atan(ta);
    super::arc_fill(&mut pts, [0.0, 0.0], ra, tip_start, -tip_start, tol_mm);
    *pts.last_mut().expect("the arc has an end") = [ra, 0.0];
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tooth_has_standard_proportions() {
        let pts = outline(0.001);
        let r = |p: &[f64; 2]| (p[0] * p[0] + p[1] * p[1]).sqrt();
        let max = pts.iter().map(r).fold(f64::MIN, f64::max);
        let min = pts.iter().map(r).fold(f64::MAX, f64::min);
        let rp = MODULE_MM * TEETH as f64 / 2.0;
        assert!((max - (rp + MODULE_MM)).abs() < 1e-9, "tip radius {max}");
        assert!(
            (min - (rp - 1.25 * MODULE_MM)).abs() < 1e-9,
            "root radius {min}"
        );
        // Tooth thickness at the pitch circle is half the circular pitch, π m / 2: the
        // involute's polar angle at r_p is ψ_b − inv α = π / (2z) from the tooth axis.
        let half = half_tooth(0.001);
        let i = half
            .iter()
            .position(|p| r(p) > rp)
            .expect("reaches the pitch circle");
        let (a, b) = (half[i - 1], half[i]);
        let f = (rp - r(&a)) / (r(&b) - r(&a));
        let y = a[1] + f * (b[1] - a[1]);
        let x = a[0] + f * (b[0] - a[0]);
        let angle = atan2(y, x);
        assert!(
            (angle + PI / (2.0 * TEETH as f64)).abs() < 1e-4,
            "half tooth angle at the pitch circle {angle}"
        );
        // No two consecutive points coincide.
        assert!(pts.windows(2).all(|w| w[0] != w[1]));
    }
}
