//! Limits a machine file may give: every accepted limit set is one the optimizers hold.

use feedopt::geom::passes::PassClass;
use feedopt::geom::path::{Path, PathSettings, Piece};
use feedopt::limits::{ContourErrorLimits, Limits, RANGES};
use feedopt::optim::{self, OptimSettings, PassResult};
use proptest::prelude::*;

/// A short path of the sample parts' features, scaled by `l_mm`: a straight, a tangent
/// quarter arc of radius l/8, a straight and a 30° corner into a last straight.
fn short_path(l_mm: f64) -> Path {
    let (a, r, b, c) = (0.4 * l_mm, 0.125 * l_mm, 0.2 * l_mm, 0.2 * l_mm);
    let (sin, cos) = 30f64.to_radians().sin_cos();
    let corner = [a + r, r + b];
    Path::new(
        vec![
            Piece::line([0.0, 0.0], [a, 0.0]),
            Piece::arc(
                [a, r],
                r,
                -std::f64::consts::FRAC_PI_2,
                std::f64::consts::FRAC_PI_2,
            ),
            Piece::line([a + r, r], corner),
            Piece::line(corner, [corner[0] - c * sin, corner[1] + c * cos]),
        ],
        PathSettings::default(),
    )
}

/// The kinematic limits a factor of up to 2 either way from the paper's machine (log-uniform,
/// `u` in [0, 1]; `LIMIT_SPREAD` sets another factor), the conservative fraction over its
/// whole range. (At a factor of 4 the SLP breaks its limits: see ARCHITECTURE.md.)
fn limits_at(u: [f64; 5]) -> Limits {
    let paper = Limits::default();
    let spread: f64 = std::env::var("LIMIT_SPREAD")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2.0);
    let near = |v: f64, u: f64| v * spread.powf(2.0 * u - 1.0);
    let r = &RANGES[7];
    Limits {
        feed_mm_s: near(paper.feed_mm_s, u[0]),
        acc_mm_s2: near(paper.acc_mm_s2, u[1]),
        jerk_mm_s3: near(paper.jerk_mm_s3, u[2]),
        torque_nm: 0.075,
        contour_error: ContourErrorLimits::default(),
        conservative_fraction: r.min + u[3] * (r.max - r.min),
    }
}

/// The exact check within 1 %, monotone, ending exactly at the end.
fn holds(r: &PassResult) -> Result<(), String> {
    let c = &r.check;
    if !(c.monotone && c.end_error_mm == 0.0 && c.max_ratio.max() <= 1.01) {
        return Err(format!(
            "monotone {}, end error {} mm, ratios {:?}",
            c.monotone, c.end_error_mm, c.max_ratio
        ));
    }
    Ok(())
}

/// The property tests' configuration: `LIMIT_CASES` cases (default 12) from a fixed seed
/// (`LIMIT_SEED`, default 1), so a CI run is the same on every machine; a new seed searches
/// new limit sets.
fn limit_config() -> ProptestConfig {
    let env = |name: &str| std::env::var(name).ok().and_then(|v| v.parse().ok());
    ProptestConfig {
        cases: env("LIMIT_CASES").map_or(12, |c: u64| c as u32),
        rng_seed: proptest::test_runner::RngSeed::Fixed(env("LIMIT_SEED").unwrap_or(1)),
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(limit_config())]

    /// Both optimizers keep every exact ratio within 1.01 under any accepted limits, on a
    /// path that takes them about two seconds (longer, the SLP's windows would make the
    /// test slow at the lowest feeds).
    #[test]
    fn every_accepted_limit_set_is_held(
        u in prop::array::uniform5(0.0..=1.0f64),
        extreme in prop::array::uniform4(prop::option::of(prop::bool::ANY)),
    ) {
        let mut u = u;
        // A third of the draws put a limit at an end of its range.
        for (ui, e) in u.iter_mut().zip(extreme) {
            if let Some(high) = e {
                *ui = if high { 1.0 } else { 0.0 };
            }
        }
        let limits = limits_at(u);
        prop_assert!(limits.validate().is_ok());
        let l_mm = (2.0 * limits.feed_mm_s)
            .min(limits.acc_mm_s2)
            .min(0.25 * limits.jerk_mm_s3);
        let path = short_path(l_mm);
        let slp = optim::optimize_pass(
            &path, 0.0, PassClass::Roughing, &limits, None, &OptimSettings::default(),
        );
        let slp = slp.map_err(|e| TestCaseError::fail(format!("slp: {e}")))?;
        holds(&slp).map_err(|e| TestCaseError::fail(format!("slp {limits:?}: {e}")))?;
        let (caps, _) = optim::caps::optimize_caps(
            &path, 0.0, PassClass::Roughing, &limits, None, 1e-3,
        )
        .map_err(|e| TestCaseError::fail(format!("caps: {e}")))?;
        holds(&caps).map_err(|e| TestCaseError::fail(format!("caps {limits:?}: {e}")))?;
    }
}

/// Limits log-uniform over the whole of each accepted range (`u` in [0, 1]), the
/// conservative fraction uniform over its range.
fn limits_in_ranges(u: [f64; 4]) -> Limits {
    let log = |i: usize, u: f64| {
        let r = &RANGES[i];
        (r.min.ln() + u * (r.max.ln() - r.min.ln()))
            .exp()
            .clamp(r.min, r.max)
    };
    let r = &RANGES[7];
    Limits {
        feed_mm_s: log(0, u[0]),
        acc_mm_s2: log(1, u[1]),
        jerk_mm_s3: log(2, u[2]),
        torque_nm: 0.075,
        contour_error: ContourErrorLimits::default(),
        conservative_fraction: r.min + u[3] * (r.max - r.min),
    }
}

proptest! {
    #![proptest_config(limit_config())]

    /// Over the whole accepted ranges, their corners included, both optimizers keep every
    /// exact kinematic ratio within 1 + the acceptance tolerance (where a plan breaks one, the
    /// last line of defence, `optim::slowdown`, slows it there), on the short path scaled to
    /// the limits.
    #[test]
    fn every_limit_set_in_the_ranges_is_held(
        u in prop::array::uniform4(0.0..=1.0f64),
        extreme in prop::array::uniform4(prop::option::of(prop::bool::ANY)),
    ) {
        let mut u = u;
        for (ui, e) in u.iter_mut().zip(extreme) {
            if let Some(high) = e {
                *ui = if high { 1.0 } else { 0.0 };
            }
        }
        let limits = limits_in_ranges(u);
        prop_assert!(limits.validate().is_ok());
        let l_mm = (2.0 * limits.feed_mm_s)
            .min(limits.acc_mm_s2)
            .min(0.25 * limits.jerk_mm_s3);
        let path = short_path(l_mm);
        let kinematic = |r: &PassResult| (0..7).map(|i| r.check.max_ratio.get(i)).fold(0.0, f64::max);
        let slp = optim::optimize_pass(
            &path, 0.0, PassClass::Roughing, &limits, None, &OptimSettings::default(),
        )
        .map_err(|e| TestCaseError::fail(format!("slp {limits:?}: {e}")))?;
        prop_assert!(
            kinematic(&slp) <= 1.001 && slp.check.monotone && slp.check.end_error_mm == 0.0,
            "slp {:?}: {:?}", limits, slp.check
        );
        let (caps, _) = optim::caps::optimize_caps(
            &path, 0.0, PassClass::Roughing, &limits, None, 1e-3,
        )
        .map_err(|e| TestCaseError::fail(format!("caps {limits:?}: {e}")))?;
        prop_assert!(
            kinematic(&caps) <= 1.001 && caps.check.monotone && caps.check.end_error_mm == 0.0,
            "caps {:?}: {:?}", limits, caps.check
        );
    }
}

/// The limit sets a probe over the ranges' corners found broken before the last line of
/// defence (README's known limitations): each now within its limits, by the SLP and the
/// cap planner, on the short path.
#[test]
fn the_corners_that_broke_the_limits_hold() {
    let at = |feed_mm_s, acc_mm_s2, jerk_mm_s3, conservative_fraction| Limits {
        feed_mm_s,
        acc_mm_s2,
        jerk_mm_s3,
        conservative_fraction,
        ..Limits::default()
    };
    let cases = [
        at(7.0, 10.0, 25_000.0, 0.4),
        at(500.0, 3000.0, 25_000.0, 0.4),
        at(15.0, 500.0, 25_000.0, 0.8),
        at(60.0, 125.0, 6250.0, 0.4),
        at(500.0, 447.0, 25_000.0, 0.4),
        at(15.0, 500.0, 1000.0, 0.4),
        at(475.26, 10.0, 1000.0, 0.05),
        // A fast machine with a low jerk limit: the SLP's windows bought their way past the
        // soft guides (priced in mm, not in the window's reach) into states no brake could
        // mend, and reached the pass's end too fast to stop; the slowdown ran out of samples
        // with the axis jerk 277 times its limit (`SWEEP_FEED=500 cargo run --release --example
        // limit_sweep -- 11 12`, the tenth set).
        at(500.0, 5875.169, 1000.0, 0.1256),
        // The same, slowed within its limits but to 148 s where 7.1 s hold them.
        at(500.0, 20_000.0, 1000.0, 0.5161),
    ];
    let kinematic = |r: &PassResult| (0..7).map(|i| r.check.max_ratio.get(i)).fold(0.0, f64::max);
    for limits in cases {
        let l_mm = (2.0 * limits.feed_mm_s)
            .min(limits.acc_mm_s2)
            .min(0.25 * limits.jerk_mm_s3);
        let path = short_path(l_mm);
        let slp = optim::optimize_pass(
            &path,
            0.0,
            PassClass::Roughing,
            &limits,
            None,
            &OptimSettings::default(),
        )
        .unwrap();
        let (caps, _) =
            optim::caps::optimize_caps(&path, 0.0, PassClass::Roughing, &limits, None, 1e-3)
                .unwrap();
        for (what, r) in [("slp", &slp), ("caps", &caps)] {
            eprintln!(
                "{what} {limits:?}: ratio {:.4}, {:.3} s, slowdown {:?}",
                kinematic(r),
                r.cycle_time_s,
                r.slowdown
            );
            assert!(
                kinematic(r) <= 1.001 && r.check.monotone && r.check.end_error_mm == 0.0,
                "{what} {limits:?}: {:?}",
                r.check
            );
            if let Some(s) = &r.slowdown {
                assert!(s.cycle_time_before_s <= r.cycle_time_s && s.least_rate < 1.0);
            }
        }
    }
}
