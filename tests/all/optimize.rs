//! The feedrate optimizer on synthetic paths and models and on the sample parts.

use feedopt::geom::passes::{self, PassClass};
use feedopt::geom::path::{Path, PathSettings, Piece};
use feedopt::learn::{Band, PointPrediction, Predictor};
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimSettings, PassResult};

fn line(length_mm: f64) -> Path {
    Path::new(vec![Piece::line([0.0, 0.0], [length_mm, 0.0])], PathSettings::default())
}

fn circle(radius_mm: f64) -> Path {
    Path::new(
        vec![Piece::arc([0.0, 0.0], radius_mm, 0.0, std::f64::consts::TAU)],
        PathSettings::default(),
    )
}

fn run(path: &Path, pred: Option<&dyn Predictor>, class: PassClass) -> PassResult {
    optim::optimize_pass(path, -1.5, class, &Limits::default(), pred, &OptimSettings::default())
        .expect("optimizes")
}

/// Every exact constraint within 1 %, monotone, exact end, at rest at both ends.
fn assert_valid(r: &PassResult, what: &str) {
    let c = &r.check;
    assert!(c.monotone, "{what}: not monotone");
    assert!(c.end_error_mm == 0.0, "{what}: end off by {} mm", c.end_error_mm);
    assert!(
        c.max_ratio.max() <= 1.01,
        "{what}: {:?} {:?}",
        c.max_ratio,
        c.violations.iter().take(5).collect::<Vec<_>>()
    );
    let first = r.samples.first().unwrap();
    let last = r.samples.last().unwrap();
    assert!(first.s_mm == 0.0 && first.feed_mm_s == 0.0 && last.feed_mm_s == 0.0, "{what}");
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
fn debug_dump() {
    let r = run(&line(60.0), None, PassClass::Roughing);
    for w in &r.windows {
        eprintln!("w{} t={:.2} s={:.3} it={} {:?} lp={} rows={}", w.index, w.t_start_s, w.s_start_mm, w.iterations, w.status, w.lp_solves, w.lp_rows_max);
    }
    for p in r.samples.iter().step_by(20) {
        eprintln!("{:.3} {:.4} {:.3}", p.t_s, p.s_mm, p.feed_mm_s);
    }
}
