//! A sweep of limit sets over the accepted `RANGES` through both optimizers, on the short path
//! of `tests/all/limits.rs`: one line per optimizer and limit set with the largest exact
//! kinematic ratio, the cycle time and what the last line of defence (`slowdown`) did. It
//! searches more widely than the property tests, to find limit sets worth keeping there.
//!
//! ```sh
//! cargo run --release --example limit_sweep -- SEED CASES      # random sets from SEED
//! cargo run --release --example limit_sweep -- F A J FRACTION  # one set (mm/s, mm/s², mm/s³)
//! ```
//!
//! `SWEEP_FEED=500` fixes F (mm/s) in the random sets; `SWEEP_OPTIMIZER=slp|caps` runs only
//! one optimizer. Lines over 1.01 (or not monotone, or not ending at L) start with `FAIL`.

use feedopt::geom::passes::PassClass;
use feedopt::geom::path::{Path, PathSettings, Piece};
use feedopt::limits::{ContourErrorLimits, Limits, RANGES};
use feedopt::optim::{self, OptimSettings, PassResult};
use std::time::Instant;

/// The property tests' short path scaled by `l_mm` (see `tests/all/limits.rs`).
fn short_path(l_mm: f64) -> Path {
    let (a, r, b, c) = (0.4 * l_mm, 0.125 * l_mm, 0.2 * l_mm, 0.2 * l_mm);
    let (sin, cos) = 30f64.to_radians().sin_cos();
    let corner = [a + r, r + b];
    let quarter = std::f64::consts::FRAC_PI_2;
    Path::new(
        vec![
            Piece::line([0.0, 0.0], [a, 0.0]),
            Piece::arc([a, r], r, -quarter, quarter),
            Piece::line([a + r, r], corner),
            Piece::line(corner, [corner[0] - c * sin, corner[1] + c * cos]),
        ],
        PathSettings::default(),
    )
}

/// A small deterministic generator (PCG-style LCG), so a seed draws the same sets anywhere.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `cases` limit sets from `seed`: each limit log-uniform over its range, the conservative
/// fraction uniform; two in five draws put a limit at an end of its range.
fn random_sets(seed: u64, cases: usize, feed: Option<f64>) -> Vec<[f64; 4]> {
    let mut d = Draw(seed);
    d.next();
    let log = |i: usize, u: f64| {
        let r = &RANGES[i];
        (r.min.ln() + u * (r.max.ln() - r.min.ln()))
            .exp()
            .clamp(r.min, r.max)
    };
    (0..cases)
        .map(|_| {
            let mut u = [d.next(), d.next(), d.next(), d.next()];
            for ui in u.iter_mut() {
                let e = d.next();
                if e < 0.2 {
                    *ui = 0.0;
                } else if e < 0.4 {
                    *ui = 1.0;
                }
            }
            let r = &RANGES[7];
            [
                feed.unwrap_or(log(0, u[0])),
                log(1, u[1]),
                log(2, u[2]),
                r.min + u[3] * (r.max - r.min),
            ]
        })
        .collect()
}

fn show(what: &str, c: &[f64; 4], r: &PassResult, compute_s: f64) {
    let k = r.check.max_ratio.kinematic();
    let ok = k <= 1.01 && r.check.monotone && r.check.end_error_mm == 0.0;
    let slowdown = r.slowdown.as_ref().map_or("none".to_string(), |s| {
        format!(
            "{} rounds, least rate {:.3}{}, {:.3} s before",
            s.rounds,
            s.least_rate,
            if s.uniform { ", uniform" } else { "" },
            s.cycle_time_before_s
        )
    });
    println!(
        "{} {what:4} F {:.4} A {:.4} J {:.4} fraction {:.4}: ratio {k:.4}, {:.3} s, slowdown {slowdown}, backups {} (computed in {compute_s:.2} s)",
        if ok { "ok  " } else { "FAIL" },
        c[0],
        c[1],
        c[2],
        c[3],
        r.cycle_time_s,
        r.backups(),
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse::<f64>())
        .collect::<Result<_, _>>()?;
    let feed = std::env::var("SWEEP_FEED")
        .ok()
        .and_then(|v| v.parse().ok());
    let sets = match args.as_slice() {
        [f, a, j, c] => vec![[*f, *a, *j, *c]],
        [seed, cases] => random_sets(*seed as u64, *cases as usize, feed),
        [] => random_sets(1, 20, feed),
        _ => return Err("give SEED CASES or F A J FRACTION".into()),
    };
    let only = std::env::var("SWEEP_OPTIMIZER").unwrap_or_default();
    for c in sets {
        let limits = Limits {
            feed_mm_s: c[0],
            acc_mm_s2: c[1],
            jerk_mm_s3: c[2],
            torque_nm: 0.075,
            contour_error: ContourErrorLimits::default(),
            conservative_fraction: c[3],
        };
        let l_mm = (2.0 * limits.feed_mm_s)
            .min(limits.acc_mm_s2)
            .min(0.25 * limits.jerk_mm_s3);
        let path = short_path(l_mm);
        let class = PassClass::Roughing;
        if only != "caps" {
            let t0 = Instant::now();
            let r =
                optim::optimize_pass(&path, 0.0, class, &limits, None, &OptimSettings::default())?;
            show("slp", &c, &r, t0.elapsed().as_secs_f64());
        }
        if only != "slp" {
            let t0 = Instant::now();
            let (r, _) = optim::caps::optimize_caps(&path, 0.0, class, &limits, None, 1e-3)?;
            show("caps", &c, &r, t0.elapsed().as_secs_f64());
        }
    }
    Ok(())
}
