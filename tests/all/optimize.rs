//! The feedrate optimizer on synthetic paths and models and on the sample parts.

use feedopt::geom::passes::PassClass;
use feedopt::geom::path::{Path, PathSettings, Piece};
use feedopt::learn::{Band, PointPrediction, Predictor};
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimSettings, PassResult};

fn line(length_mm: f64) -> Path {
    Path::new(
        vec![Piece::line([0.0, 0.0], [length_mm, 0.0])],
        PathSettings::default(),
    )
}

fn run(path: &Path, pred: Option<&dyn Predictor>, class: PassClass) -> PassResult {
    optim::optimize_pass(
        path,
        -1.5,
        class,
        &Limits::default(),
        pred,
        &OptimSettings::default(),
    )
    .expect("optimizes")
}

/// Every exact constraint within 1 %, monotone, exact end, at rest at both ends.
fn assert_valid(r: &PassResult, what: &str) {
    let c = &r.check;
    assert!(c.monotone, "{what}: not monotone");
    assert!(
        c.end_error_mm == 0.0,
        "{what}: end off by {} mm",
        c.end_error_mm
    );
    assert!(
        c.max_ratio.max() <= 1.01,
        "{what}: {:?} {:?}",
        c.max_ratio,
        c.violations.iter().take(5).collect::<Vec<_>>()
    );
    let first = r.samples.first().unwrap();
    let last = r.samples.last().unwrap();
    assert!(
        first.s_mm == 0.0 && first.feed_mm_s == 0.0 && last.feed_mm_s == 0.0,
        "{what}"
    );
}

/// Analytic time-optimal rest-to-rest time of a jerk-limited profile over `d` mm that reaches
/// its feed limit (T = D/V + V/A + A/J when V ≥ A²/J).
fn analytic_time(d: f64, l: &Limits) -> f64 {
    d / l.feed_mm_s + l.feed_mm_s / l.acc_mm_s2 + l.acc_mm_s2 / l.jerk_mm_s3
}

#[test]
fn straight_line_is_time_optimal() {
    let r = run(&line(60.0), None, PassClass::Roughing);
    assert_valid(&r, "line");
    let t = analytic_time(60.0, &Limits::default());
    assert!(
        (r.cycle_time_s - t).abs() <= 0.01 * t,
        "cycle {} s, analytic {} s",
        r.cycle_time_s,
        t
    );
    assert_eq!(r.backups(), 0);
}

#[test]
fn circle_settles_where_axis_acceleration_binds() {
    // R = 0.4 mm: v²/R ≤ 500 mm/s² gives 14.14 mm/s, under the feed limit and under the
    // jerk bound v³/R² ≤ 25 000 mm/s³ (15.9 mm/s).
    let r_mm = 0.4;
    let path = Path::new(
        vec![Piece::arc(
            [0.0, 0.0],
            r_mm,
            0.0,
            5.0 * std::f64::consts::TAU,
        )],
        PathSettings::default(),
    );
    let r = run(&path, None, PassClass::Roughing);
    assert_valid(&r, "circle");
    let l = Limits::default();
    let v_acc = (l.acc_mm_s2 * r_mm).sqrt();
    let mid: Vec<f64> = r
        .samples
        .iter()
        .filter(|p| p.s_mm > 3.0 && p.s_mm < path.length() - 3.0)
        .map(|p| p.feed_mm_s)
        .collect();
    let (lo, hi) = mid
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    // The bound binds where the normal is along an axis; between, where it is diagonal, each
    // axis sees v²/(R√2) and the feed may rise (up to the feed limit).
    assert!((lo - v_acc).abs() <= 0.01 * v_acc, "{lo} vs {v_acc}");
    assert!(
        hi <= l.feed_mm_s * 1.001 && hi <= v_acc * 2f64.powf(0.25) * 1.01,
        "{hi}"
    );
}

/// The passes of a sample or of `gear_m4` (the module-4 gear kept as
/// `tests/data/gear_m4.nc`: its tooth roots are sharper corners than any sample's now, so
/// the optimizers' tests keep it), read as the benchmarks read them.
#[path = "../../benches/support/passes.rs"]
mod support;
use support::passes_of as sample_passes;

/// Every pass of each sample's first level (the other levels repeat the same contours):
/// fine G1 chords, a tight leading and trailing edge, line–arc junctions, the gear's R4.6
/// roots, and the module-4 gear's tooth roots, where the inner passes turn by up to 130°
/// within a few µm. Each is valid and faster than the conservative 40 % feed everywhere
/// would be.
#[test]
fn every_sample_pass_meets_the_exact_constraints() {
    for part in ["airfoil", "tensile", "gear", "gear_m4"] {
        let passes = sample_passes(part);
        for p in passes.iter().filter(|p| p.level == 0) {
            let r = run(&p.path, None, p.class);
            assert_valid(&r, &format!("{part} pass {}", p.id));
            assert!(
                r.cycle_time_s < p.path.length() / 6.0,
                "{part} pass {}: {} s",
                p.id,
                r.cycle_time_s
            );
        }
    }
}

/// A synthetic model: constraint points every `step_mm`; inside [zone_from, zone_to] the
/// contour-error mean grows as `gain · feed²` (σ = 0.1 mean), elsewhere it is 1 µm; torque is
/// always small. `stuck` puts the bound over E_max at any feed inside the zone.
struct Synthetic {
    points: Vec<f64>,
    zone: (f64, f64),
    gain: f64,
    stuck: bool,
}

impl Synthetic {
    fn new(length_mm: f64, zone: (f64, f64), gain: f64, stuck: bool) -> Synthetic {
        let n = (length_mm / 0.5) as usize;
        Synthetic {
            points: (0..=n).map(|k| k as f64 * length_mm / n as f64).collect(),
            zone,
            gain,
            stuck,
        }
    }
}

impl Predictor for Synthetic {
    fn points_s_mm(&self) -> &[f64] {
        &self.points
    }

    fn predict(&self, point: usize, feed_mm_s: f64) -> PointPrediction {
        let s = self.points[point];
        let inside = s >= self.zone.0 && s <= self.zone.1;
        let error = if !inside {
            Band {
                mean: 1.0,
                sigma: 0.0,
                d_mean_d_feed: 0.0,
                d_sigma_d_feed: 0.0,
            }
        } else if self.stuck {
            Band {
                mean: 100.0,
                sigma: 0.0,
                d_mean_d_feed: 0.0,
                d_sigma_d_feed: 0.0,
            }
        } else {
            let m = self.gain * feed_mm_s * feed_mm_s;
            let dm = 2.0 * self.gain * feed_mm_s;
            Band {
                mean: m,
                sigma: 0.1 * m,
                d_mean_d_feed: dm,
                d_sigma_d_feed: 0.1 * dm,
            }
        };
        PointPrediction {
            contour_error_um: error,
            torque_nm: Band {
                mean: 0.01,
                sigma: 0.001,
                d_mean_d_feed: 0.0,
                d_sigma_d_feed: 0.0,
            },
        }
    }
}

#[test]
fn feed_drops_where_the_model_says_the_error_would_exceed_its_limit() {
    // Roughing: E_max = 45 µm; bound = 1.3 · 0.3 v² ≤ 45 gives v ≤ 10.75 mm/s in the zone.
    let path = line(40.0);
    let model = Synthetic::new(40.0, (15.0, 25.0), 0.3, false);
    let r = run(&path, Some(&model), PassClass::Roughing);
    assert_valid(&r, "model");
    let v_zone = (45.0f64 / (1.3 * 0.3)).sqrt();
    // The constraint holds at the model's points (between them the feed is free to rise).
    let feed_near = |s_mm: f64| {
        let k = r
            .samples
            .partition_point(|p| p.s_mm < s_mm)
            .min(r.samples.len() - 1);
        r.samples[k].feed_mm_s
    };
    let at_points: Vec<f64> = model
        .points
        .iter()
        .filter(|&&s| (15.0..=25.0).contains(&s))
        .map(|&s| feed_near(s))
        .collect();
    let max_in = at_points.iter().copied().fold(0.0, f64::max);
    assert!(
        max_in <= v_zone * 1.02 && max_in >= v_zone * 0.9,
        "{max_in} vs {v_zone}"
    );
    let max_before = r
        .samples
        .iter()
        .filter(|p| p.s_mm < 12.0)
        .map(|p| p.feed_mm_s)
        .fold(0.0, f64::max);
    assert!(max_before > 14.9, "{max_before}");
    assert!(r.check.max_ratio.contour_error <= 1.01 && r.check.max_ratio.contour_error > 0.95);
    let t = r.to_trajectory(10_000.0);
    assert!(t.column("contour_error_bound_um").is_some());
}

#[test]
fn infeasible_model_falls_back_to_the_backup() {
    let path = line(20.0);
    let model = Synthetic::new(20.0, (8.0, 12.0), 0.0, true);
    let r = run(&path, Some(&model), PassClass::Roughing);
    assert!(r.backups() > 0);
    assert!(
        r.windows
            .iter()
            .any(|w| w.status == optim::WindowStatus::Infeasible)
    );
    // A model over its limit at any feed is not for backtracking to mend: the windows
    // before it keep their plans.
    assert!(
        r.windows
            .iter()
            .all(|w| w.status != optim::WindowStatus::Backtracked)
    );
    let c = &r.check;
    assert!(c.monotone && c.end_error_mm == 0.0);
    let m = &c.max_ratio;
    let kinematic = [
        m.feed,
        m.acc_x,
        m.acc_y,
        m.acc_path,
        m.jerk_x,
        m.jerk_y,
        m.jerk_path,
    ];
    assert!(kinematic.iter().all(|&r| r <= 1.01), "{m:?}");
    // The model's bound is over its limit there whatever the feed: reported, not hidden.
    assert!(c.violations.iter().any(|v| v.constraint == "contour_error"));
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let empty = Path::new(Vec::new(), PathSettings::default());
    let e = optim::optimize_pass(
        &empty,
        0.0,
        PassClass::Other,
        &Limits::default(),
        None,
        &OptimSettings::default(),
    );
    assert!(matches!(e, Err(optim::OptimError::EmptyPath)));
    let bad = Limits {
        acc_mm_s2: f64::NAN,
        ..Limits::default()
    };
    assert!(
        optim::optimize_pass(
            &line(1.0),
            0.0,
            PassClass::Other,
            &bad,
            None,
            &OptimSettings::default()
        )
        .is_err()
    );
    let s = OptimSettings {
        commit_samples: 7,
        ..OptimSettings::default()
    };
    assert!(
        optim::optimize_pass(
            &line(1.0),
            0.0,
            PassClass::Other,
            &Limits::default(),
            None,
            &s
        )
        .is_err()
    );
    // A tiny pass still starts and ends at rest, exactly at its end.
    let r = run(&line(0.01), None, PassClass::Other);
    assert_valid(&r, "tiny");
}

/// The reference solve of the same problem: every window LP by clarabel over all candidate
/// rows (no row generation). The default (active-set LPs, rows generated) must lose nothing:
/// the same cycle time within 0.2 %, on a circle (axis limits bind) and on a line with a model
/// zone (the model binds).
#[test]
fn active_set_with_row_generation_matches_the_clarabel_reference() {
    let circle = Path::new(
        vec![Piece::arc(
            [0.0, 0.0],
            0.4,
            0.0,
            2.0 * std::f64::consts::TAU,
        )],
        PathSettings::default(),
    );
    let line = line(20.0);
    let model = Synthetic::new(20.0, (8.0, 12.0), 0.3, false);
    let reference = OptimSettings {
        lp_solver: optim::LpSolver::Clarabel,
        row_generation: false,
        ..OptimSettings::default()
    };
    for (what, path, pred) in [
        ("circle", &circle, None),
        ("line with model", &line, Some(&model as &dyn Predictor)),
    ] {
        let solve = |s: &OptimSettings| {
            optim::optimize_pass(path, -1.5, PassClass::Roughing, &Limits::default(), pred, s)
                .expect("optimizes")
        };
        let fast = solve(&OptimSettings::default());
        let slow = solve(&reference);
        assert_valid(&fast, what);
        assert_valid(&slow, what);
        let (a, b) = (fast.cycle_time_s, slow.cycle_time_s);
        assert!(
            (a - b).abs() <= 0.002 * b,
            "{what}: {a} s vs reference {b} s"
        );
        assert!(fast.windows.iter().all(|w| w.lp_fallbacks == 0), "{what}");
        assert!(slow.windows.iter().all(|w| w.lp_pivots == 0), "{what}");
    }
}

/// Without the feed caps (`feed_caps: false`) the windows see a sharp corner only when their
/// equilibrium is there, and one commits a feed the next cannot brake from: that one is
/// redone with the backup (backtracked), and the pass stays within the limits.
#[test]
fn a_window_that_leaves_no_way_on_is_redone_with_the_backup() {
    for deg in [90.0f64, 130.0] {
        let turn = deg.to_radians();
        let path = Path::new(
            vec![
                Piece::line([0.0, 0.0], [5.0, 0.0]),
                Piece::line([5.0, 0.0], [5.0 + 5.0 * turn.cos(), 5.0 * turn.sin()]),
            ],
            PathSettings::default(),
        );
        // The paper's 10 ms knots and 0.2 s windows: the default 5 ms knots find a way on.
        let s = OptimSettings {
            feed_caps: false,
            cp_interval_samples: 10,
            window_samples: 200,
            commit_samples: 100,
            ..OptimSettings::default()
        };
        let r = optim::optimize_pass(&path, -1.5, PassClass::Other, &Limits::default(), None, &s)
            .expect("optimizes");
        let what = format!("{deg}° corner");
        assert_valid(&r, &what);
        assert!(
            r.windows
                .iter()
                .any(|w| w.status == optim::WindowStatus::Backtracked && w.backup_used),
            "{what}"
        );
    }
}

/// The jerk-limited reference (`optim::yardstick`) on sample passes with a tight trailing
/// edge, line–arc joins and the module-4 gear's tooth roots: within every exact limit by the check's own ratios,
/// at rest at both ends, and at least as fast as the SLP within 0.2 %, so that it is a
/// yardstick. (Its brakes have three fixed shapes: with 5 ms knots the SLP is 0.16 % faster
/// on the tensile's pass 5, at its line–arc joins.)
#[test]
fn the_jerk_limited_reference_holds_every_limit_and_is_the_fastest() {
    let limits = Limits::default();
    let settings = OptimSettings::default();
    for (part, id) in [("airfoil", 5), ("tensile", 5), ("gear_m4", 0), ("gear", 0)] {
        let p = &sample_passes(part)[id];
        let what = format!("{part} pass {id}");
        let r = optim::yardstick::time_optimal(&p.path, p.z_mm, &limits, &settings).unwrap();
        assert!(
            r.check.max_ratio.max() <= 1.0,
            "{what}: {:?}",
            r.check.max_ratio
        );
        assert!(r.check.violations.is_empty() && r.check.monotone, "{what}");
        assert_eq!(r.check.end_error_mm, 0.0, "{what}");
        assert_eq!(r.samples.first().map(|s| s.feed_mm_s), Some(0.0), "{what}");
        let slp = run(&p.path, None, p.class);
        assert!(
            r.cycle_time_s <= slp.cycle_time_s * 1.002,
            "{what}: reference {} s, SLP {} s",
            r.cycle_time_s,
            slp.cycle_time_s
        );
    }
}

/// The SLP against the jerk-limited reference, without a model: within 2 % at the machine's
/// jerk limit and 0.5 % with the jerk limit lifted, each held to the ratio measured with a
/// margin of about 0.1 %. `gear_m4` is the module-4 gear (its tooth roots are the hardest
/// corners), `gear` today's sample. Measured at the real J (5 ms knots): airfoil pass 5
/// 1.0002, tensile pass 0 1.0053, gear_m4 pass 0 1.0030, pass 5 1.0045, gear pass 0 1.0000
/// (1.002, 1.007, 1.010 and 1.011 with the paper's 10 ms knots and 0.2 s windows); at
/// J = 10⁹ (2 ms knots): airfoil pass 0 1.0000, tensile pass 0 1.0000, gear_m4 pass 0
/// 1.0020, pass 2 1.0019, pass 5 1.0016 (1.0035, 1.0039 and 1.0043 while the in-brake caps
/// braked at 0.8 A_max; 1.002, 1.001, 1.009 and 1.009 with 10 ms knots, which round each
/// tooth root's bang-bang acceleration). Before the guide caps' 2 µm grid gear_m4 took
/// 1.045-1.065× and the tensile part up to 1.052× at the real J. Every exact ratio within
/// the check's tolerance.
#[test]
fn the_slp_is_close_to_the_jerk_limited_reference() {
    let (real, lifted) = real_and_lifted_jerk();
    let cases = [
        ("airfoil", 5, real, 1.002),
        ("tensile", 0, real, 1.007),
        ("gear_m4", 0, real, 1.005),
        ("gear_m4", 5, real, 1.0055),
        ("gear", 0, real, 1.001),
        ("airfoil", 0, lifted, 1.001),
        ("tensile", 0, lifted, 1.001),
        ("gear_m4", 0, lifted, 1.003),
        ("gear_m4", 2, lifted, 1.003),
        ("gear_m4", 5, lifted, 1.0025),
    ];
    against_the_reference("SLP", &cases, |p, limits, settings| {
        optim::optimize_pass(&p.path, p.z_mm, p.class, limits, None, settings).unwrap()
    });
}

/// The machine's limits, and the same with J lifted to 10⁹ mm/s³.
fn real_and_lifted_jerk() -> (Limits, Limits) {
    let real = Limits::default();
    let lifted = Limits {
        jerk_mm_s3: 1e9,
        ..real
    };
    (real, lifted)
}

/// Each case's pass (part, pass id, limits, bound) planned by `plan`: within every exact
/// limit (the check's tolerance), monotone, ending on the pass's end, and at most `bound`
/// times the jerk-limited reference's cycle time.
fn against_the_reference(
    name: &str,
    cases: &[(&str, usize, Limits, f64)],
    plan: impl Fn(&feedopt::geom::passes::Pass, &Limits, &OptimSettings) -> optim::PassResult,
) {
    let settings = OptimSettings::default();
    for &(part, id, limits, bound) in cases {
        let p = &sample_passes(part)[id];
        let what = format!("{part} pass {id} at J = {} mm/s³", limits.jerk_mm_s3);
        let reference =
            optim::yardstick::time_optimal(&p.path, p.z_mm, &limits, &settings).unwrap();
        let result = plan(p, &limits, &settings);
        let c = &result.check;
        assert!(
            c.max_ratio.max() <= 1.0 + settings.accept_tol,
            "{what}: {:?}",
            c.max_ratio
        );
        assert!(c.monotone && c.end_error_mm < 1e-6, "{what}");
        let ratio = result.cycle_time_s / reference.cycle_time_s;
        assert!(
            ratio <= bound,
            "{what}: {name}/reference {ratio:.4} > {bound}"
        );
    }
}

/// The cap planner (the campaign's default optimizer) against the jerk-limited reference,
/// without a model: within every exact limit, and at the machine's real jerk limit within 2 %
/// of the reference's time on the module-4 gear's passes (`gear_m4`, its tooth roots: 1.15×
/// with the moving-average profile, 1.020–1.032× while a brake stopped before each root's
/// crawl), today's gear, the tensile part (its line–arc joins, where the moving-average
/// profile dipped to 6–8 mm/s: 1.04–1.06×) and the airfoil; with J = 10⁹ within 0.5 % on
/// both gears (gear_m4 1.010–1.015× while each crawl was held over five samples either side).
/// Measured: airfoil 0 1.0003, tensile 0 and 5 1.0164 and 1.0101, gear_m4 0, 2, 5 1.0148,
/// 1.0178, 1.0165, gear 0 and 5 1.0025 and 1.0026 at the real J, and gear_m4 1.0027, 1.0033,
/// 1.0034, gear 5 1.0000 at J = 10⁹ (gear_m4 1.0031, 1.0032, 1.0035 while each root's
/// sampled crawl cap also held over the cells either side; 1.0041 on pass 5 while an
/// acceleration excess at a root's exit lowered the feed cap there instead of the
/// acceleration's share).
#[test]
fn the_cap_planner_is_close_to_the_jerk_limited_reference() {
    let (real, lifted) = real_and_lifted_jerk();
    let cases = [
        ("airfoil", 0, real, 1.002),
        ("tensile", 0, real, 1.018),
        ("tensile", 5, real, 1.012),
        ("gear_m4", 0, real, 1.016),
        ("gear_m4", 2, real, 1.019),
        ("gear_m4", 5, real, 1.018),
        ("gear", 0, real, 1.0035),
        ("gear", 5, real, 1.0035),
        ("gear_m4", 0, lifted, 1.003),
        ("gear_m4", 2, lifted, 1.0036),
        ("gear_m4", 5, lifted, 1.0035),
        ("gear", 5, lifted, 1.001),
    ];
    against_the_reference("caps", &cases, |p, limits, settings| {
        optim::caps::optimize_caps(&p.path, p.z_mm, p.class, limits, None, settings.ts_s)
            .unwrap()
            .0
    });
}
