//! Arc geometry from G2/G3 words: centre from the IJK or R form, LinuxCNC's radius checks.
//!
//! Coordinates here are 2-D in the active plane, `(a, b)` = (X, Y) for G17, (Z, X) for G18,
//! (Y, Z) for G19, so that G3 is counter-clockwise seen from the positive normal axis.
//!
//! # Units
//! All lengths in mm.

/// LinuxCNC's `CENTER_ARC_RADIUS_TOLERANCE_MM` (absolute tolerance on the difference between
/// the start and end radius of a centre-format arc) …
pub const CENTER_RADIUS_TOL_MM: f64 = 2.0 * 0.01 * std::f64::consts::SQRT_2;
/// … its inch counterpart, `CENTER_ARC_RADIUS_TOLERANCE_INCH`, expressed in mm …
pub const CENTER_RADIUS_TOL_INCH_AS_MM: f64 = 2.0 * 0.001 * std::f64::consts::SQRT_2 * 25.4;
/// … and `SPIRAL_RELATIVE_TOLERANCE`. As in LinuxCNC's `arc_data_ijk`, the difference is an
/// error when it exceeds 100 times the absolute tolerance, or exceeds both the absolute and
/// the relative one.
pub const SPIRAL_RELATIVE_TOL: f64 = 0.001;
/// LinuxCNC's `RADIUS_TOLERANCE_INCH`/`_MM` for R-format arcs whose radius is a little short.
pub const R_FORMAT_TOL_MM: f64 = 0.00005 * 25.4;

/// Why an arc cannot be made.
#[derive(Debug, Clone, PartialEq)]
pub struct ArcError(pub String);

/// Checks a centre-format arc: the radius to the end may differ from the radius to the start
/// only within LinuxCNC's tolerances. Returns the start radius.
pub fn check_center(
    start: [f64; 2],
    end: [f64; 2],
    center: [f64; 2],
    abs_tol_mm: f64,
) -> Result<f64, ArcError> {
    let r1 = dist(start, center);
    let r2 = dist(end, center);
    if r1 < R_FORMAT_TOL_MM || r2 < R_FORMAT_TOL_MM {
        return Err(ArcError(format!(
            "zero-radius arc: r1 = {r1:.4} mm, r2 = {r2:.4} mm"
        )));
    }
    let err = (r1 - r2).abs();
    let rel = err / r1.max(r2);
    if err > 100.0 * abs_tol_mm || (rel > SPIRAL_RELATIVE_TOL && err > abs_tol_mm) {
        return Err(ArcError(format!(
            "radius to end of arc differs from radius to start: r1 = {r1:.4} mm, r2 = {r2:.4} mm, \
             abs_err = {err:.4} mm, rel_err = {:.4} %",
            rel * 100.0
        )));
    }
    Ok(r1)
}

/// The centre of an R-format arc. A positive R means the shorter arc (at most 180°), a negative
/// R the longer one.
pub fn center_from_radius(
    start: [f64; 2],
    end: [f64; 2],
    r: f64,
    ccw: bool,
) -> Result<[f64; 2], ArcError> {
    let chord = [end[0] - start[0], end[1] - start[1]];
    let d = (chord[0] * chord[0] + chord[1] * chord[1]).sqrt();
    if d == 0.0 {
        return Err(ArcError(
            "current point same as end point of arc: an R-format arc cannot be a full circle"
                .into(),
        ));
    }
    let half = d / 2.0;
    let ra = r.abs();
    let h = if half > ra {
        if half - ra > R_FORMAT_TOL_MM {
            return Err(ArcError(format!(
                "arc radius {ra:.4} mm is too small to reach the end point ({d:.4} mm away)"
            )));
        }
        0.0
    } else {
        (ra * ra - half * half).sqrt()
    };
    let mid = [(start[0] + end[0]) / 2.0, (start[1] + end[1]) / 2.0];
    let left = [-chord[1] / d, chord[0] / d];
    let side = if ccw == (r > 0.0) { 1.0 } else { -1.0 };
    Ok([mid[0] + side * h * left[0], mid[1] + side * h * left[1]])
}

/// Signed sweep angle in radians (positive counter-clockwise) of an arc from `start` to `end`
/// around `center`, with `turns` ≥ 1 as the P word gives it: a start equal to the end is a full
/// circle, and each turn beyond the first adds one.
pub fn sweep(start: [f64; 2], end: [f64; 2], center: [f64; 2], ccw: bool, turns: u32) -> f64 {
    let a0 = (start[1] - center[1]).atan2(start[0] - center[0]);
    let a1 = (end[1] - center[1]).atan2(end[0] - center[0]);
    let tau = std::f64::consts::TAU;
    let mut d = if ccw { a1 - a0 } else { a0 - a1 };
    d = d.rem_euclid(tau);
    // An end within a hair of the start is a full circle, not a zero-length arc.
    if d < 1e-9 {
        d = tau;
    }
    let extra = f64::from(turns.saturating_sub(1)) * tau;
    let s = d + extra;
    if ccw { s } else { -s }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn r_form_picks_the_short_or_long_arc() {
        let c = center_from_radius([1.0, 0.0], [0.0, 1.0], 1.0, true).unwrap();
        assert!((c[0]).abs() < 1e-12 && (c[1]).abs() < 1e-12);
        let c = center_from_radius([1.0, 0.0], [0.0, 1.0], -1.0, true).unwrap();
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
        let c = center_from_radius([1.0, 0.0], [0.0, 1.0], 1.0, false).unwrap();
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
        assert!(center_from_radius([0.0, 0.0], [3.0, 0.0], 1.0, true).is_err());
    }

    #[test]
    fn sweeps() {
        let s = sweep([1.0, 0.0], [0.0, 1.0], [0.0, 0.0], true, 1);
        assert!((s - PI / 2.0).abs() < 1e-12);
        let s = sweep([1.0, 0.0], [0.0, 1.0], [0.0, 0.0], false, 1);
        assert!((s + 1.5 * PI).abs() < 1e-12);
        let s = sweep([1.0, 0.0], [1.0, 0.0], [0.0, 0.0], true, 2);
        assert!((s - 4.0 * PI).abs() < 1e-12);
    }

    #[test]
    fn center_format_tolerance() {
        assert!(check_center([0.0, 0.0], [10.0, 0.0], [5.0, 0.0], CENTER_RADIUS_TOL_MM).is_ok());
        assert!(check_center([0.0, 0.0], [10.0, 0.0], [5.001, 0.0], CENTER_RADIUS_TOL_MM).is_ok());
        assert!(check_center([0.0, 0.0], [10.0, 0.0], [5.1, 0.0], CENTER_RADIUS_TOL_MM).is_err());
        // LinuxCNC's own good/bad pair (tests/interp/{good,bad}): just inside and just outside.
        let i = 25.0 - 0.0099 * 2f64.sqrt();
        assert!(check_center([0.0, 0.0], [50.0, 0.0], [i, 0.0], CENTER_RADIUS_TOL_MM).is_ok());
        let i = (300.0 + 100.0 * 0.00101 * 2f64.sqrt()) * 25.4;
        let end = [600.0 * 25.4, 0.0];
        assert!(check_center([0.0, 0.0], end, [i, 0.0], CENTER_RADIUS_TOL_INCH_AS_MM).is_err());
    }
}
