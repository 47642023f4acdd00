//! The optimizers against the jerk-limited reference (`optim::yardstick`): per sample pass
//! (airfoil, tensile, gear, and `gear_m4`, the module-4 gear of `tests/data/gear_m4.nc`
//! whose tooth roots are the sharpest corners; passes 0, 2 and 5), without a model, the SLP's and the cap
//! planner's cycle times over the reference's, at the machine's limits (`samples/nomad3.json`)
//! and with the jerk limit lifted to 10⁹ mm/s³, and each one's real-time factor (machining s
//! per compute s, the median of `YARDSTICK_REPEATS` runs, default 3, which must plan alike to
//! the bit). One pass over the cases prints the table; criterion then times the reference on
//! the airfoil's pass 0 (one element is one millisecond of machining, so `Kelem/s` is the
//! real-time factor). With `YARDSTICK_EXPORT=dir` it also writes each pass's reference path,
//! limits and cycle times for the TOPP-RA comparison (`benches/toppra/compare.py`).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimSettings, PassResult};

#[path = "support/passes.rs"]
mod sample_passes;
use sample_passes::passes_of;

fn machine_limits() -> Limits {
    let text = std::fs::read_to_string(format!(
        "{}/samples/nomad3.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    Limits::from_machine_json(&serde_json::from_str(&text).unwrap()).unwrap()
}

/// How many times each case is solved (`YARDSTICK_REPEATS`, default 3).
fn repeats() -> usize {
    std::env::var("YARDSTICK_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(3)
}

/// The result of `solve`, run `repeats()` times, with the median compute time (s) of the runs:
/// one run's compute time is at the mercy of whatever else the host runs for that moment, the
/// median of a few is not. Every run must plan the same samples to the bit (determinism).
fn repeated(solve: impl Fn() -> PassResult) -> PassResult {
    let mut first = solve();
    let mut compute_s = vec![first.compute_time_s];
    for _ in 1..repeats() {
        let again = solve();
        let same = again.samples.len() == first.samples.len()
            && again.samples.iter().zip(&first.samples).all(|(a, b)| {
                a.s_mm.to_bits() == b.s_mm.to_bits() && a.t_s.to_bits() == b.t_s.to_bits()
            });
        assert!(same, "two runs of one case planned different samples");
        compute_s.push(again.compute_time_s);
    }
    compute_s.sort_by(f64::total_cmp);
    first.compute_time_s = compute_s[compute_s.len() / 2];
    first
}

/// Cycle time over the reference's, and real-time factor.
fn versus(r: &PassResult, reference: &PassResult) -> (f64, f64) {
    (
        r.cycle_time_s / reference.cycle_time_s,
        r.cycle_time_s / r.compute_time_s,
    )
}

/// Time (s) spent in each `BIN_MM` of progress.
fn time_per_bin(r: &PassResult, bins: usize) -> Vec<f64> {
    let mut t = vec![0.0; bins];
    for w in r.samples.windows(2) {
        let i = ((w[0].s_mm / BIN_MM) as usize).min(bins - 1);
        t[i] += w[1].t_s - w[0].t_s;
    }
    t
}

const BIN_MM: f64 = 0.5;

/// The three 0.5 mm stretches where `r` takes the longest over the reference, with the
/// reference's least feed there, and the share of the whole difference they hold.
fn where_lost(r: &PassResult, reference: &PassResult) -> String {
    let length = reference.samples.last().map_or(0.0, |p| p.s_mm);
    let bins = (length / BIN_MM) as usize + 1;
    let (a, b) = (time_per_bin(r, bins), time_per_bin(reference, bins));
    let mut d: Vec<(usize, f64)> = a.iter().zip(&b).map(|(x, y)| x - y).enumerate().collect();
    let total: f64 = d.iter().map(|p| p.1).sum();
    d.sort_by(|p, q| q.1.total_cmp(&p.1));
    let least = |res: &PassResult, i: usize| {
        res.samples
            .iter()
            .filter(|p| ((p.s_mm / BIN_MM) as usize).min(bins - 1) == i)
            .map(|p| p.feed_mm_s)
            .fold(f64::INFINITY, f64::min)
    };
    let top: Vec<String> = d
        .iter()
        .take(3)
        .map(|&(i, dt)| {
            format!(
                "{:.0} ms at s = {:.1}–{:.1} mm (least feed {:.2} vs {:.2} mm/s)",
                1000.0 * dt,
                i as f64 * BIN_MM,
                (i + 1) as f64 * BIN_MM,
                least(r, i),
                least(reference, i)
            )
        })
        .collect();
    let share: f64 = d.iter().take(3).map(|p| p.1).sum::<f64>() / total;
    format!(
        "{:.0} ms in all; {} ({:.0} % of it)",
        1000.0 * total,
        top.join(", "),
        100.0 * share
    )
}

/// One pass's cycle times (s): the reference's, the SLP's and the cap planner's.
struct Times {
    part: &'static str,
    pass: usize,
    yardstick_s: f64,
    slp_s: f64,
    caps_s: f64,
}

fn table(limits: &Limits, label: &str) -> Vec<Times> {
    let settings = OptimSettings::default();
    let mut times = Vec::new();
    eprintln!(
        "{label}: part/pass  reference s (x real time) | SLP/ref (x real time, max ratio) | caps/ref (x real time, max ratio)"
    );
    for name in ["airfoil", "tensile", "gear", "gear_m4"] {
        let all = passes_of(name);
        for id in [0, 2, 5] {
            let p = &all[id];
            let reference = repeated(|| {
                optim::yardstick::time_optimal(&p.path, p.z_mm, limits, &settings).unwrap()
            });
            let slp = repeated(|| {
                optim::optimize_pass(&p.path, p.z_mm, p.class, limits, None, &settings).unwrap()
            });
            let caps = repeated(|| {
                optim::caps::optimize_caps(&p.path, p.z_mm, p.class, limits, None, settings.ts_s)
                    .unwrap()
                    .0
            });
            if std::env::var("YARDSTICK_WHERE").is_ok() {
                eprintln!(
                    "{label}: {name}/{id} SLP loses {}",
                    where_lost(&slp, &reference)
                );
                eprintln!(
                    "{label}: {name}/{id} caps lose {}",
                    where_lost(&caps, &reference)
                );
            }
            let (slp_r, slp_x) = versus(&slp, &reference);
            let (caps_r, caps_x) = versus(&caps, &reference);
            eprintln!(
                "{label}: {name}/{id}  {:.3} s ({:.0}x, max ratio {:.4}) | {slp_r:.4} ({slp_x:.0}x, {:.4}) | {caps_r:.4} ({caps_x:.0}x, {:.4})",
                reference.cycle_time_s,
                reference.cycle_time_s / reference.compute_time_s,
                reference.check.max_ratio.max(),
                slp.check.max_ratio.max(),
                caps.check.max_ratio.max(),
            );
            times.push(Times {
                part: name,
                pass: id,
                yardstick_s: reference.cycle_time_s,
                slp_s: slp.cycle_time_s,
                caps_s: caps.cycle_time_s,
            });
        }
    }
    times
}

/// Arc-length step of the exported reference, mm, and the largest turn between two of its
/// points, rad (finer where it turns more: blended kinks are a few µm long).
const EXPORT_STEP_MM: f64 = 0.005;
const EXPORT_TURN_RAD: f64 = 0.002;

/// With `YARDSTICK_EXPORT=dir`, one JSON per pass for `benches/toppra/compare.py`: the
/// reference both optimizers follow (s, x, y, dx/ds, dy/ds), the limits exactly as the check
/// applies them, and the three cycle times at the real J and at J = 10⁹.
fn export(dir: &str, limits: &Limits, real: &[Times], no_jerk: &[Times]) {
    let dir = std::path::Path::new(dir);
    std::fs::create_dir_all(dir).unwrap();
    let times = |t: &Times| serde_json::json!({"yardstick_s": t.yardstick_s, "slp_s": t.slp_s, "caps_s": t.caps_s});
    for (r, n) in real.iter().zip(no_jerk) {
        let p = &passes_of(r.part)[r.pass];
        let points: Vec<[f64; 5]> =
            optim::caps::reference_points(&p.path, EXPORT_STEP_MM, EXPORT_TURN_RAD)
                .iter()
                .map(|q| [q.s_mm, q.x_mm, q.y_mm, q.dx_ds, q.dy_ds])
                .collect();
        let json = serde_json::json!({
            "part": r.part,
            "pass": r.pass,
            "ts_s": OptimSettings::default().ts_s,
            "limits": {
                "feed_mm_s": limits.feed_mm_s,
                "acc_mm_s2": limits.acc_mm_s2,
                "jerk_mm_s3": limits.jerk_mm_s3,
            },
            "points": points,
            "real_jerk": times(r),
            "jerk_1e9": times(n),
        });
        let file = dir.join(format!("{}_{}.json", r.part, r.pass));
        feedopt::fsio::write_atomically(&file, json.to_string().as_bytes()).unwrap();
    }
}

fn bench(c: &mut Criterion) {
    let limits = machine_limits();
    let real = table(&limits, "J = 25 m/s³");
    let no_jerk = Limits {
        jerk_mm_s3: 1e9,
        ..limits
    };
    let lifted = table(&no_jerk, "J = 1e9");
    if let Ok(dir) = std::env::var("YARDSTICK_EXPORT") {
        export(&dir, &limits, &real, &lifted);
    }
    let settings = OptimSettings::default();
    let p = passes_of("airfoil").swap_remove(0);
    let once = optim::yardstick::time_optimal(&p.path, p.z_mm, &limits, &settings).unwrap();
    let mut g = c.benchmark_group("yardstick");
    g.sample_size(10);
    g.throughput(Throughput::Elements((once.cycle_time_s * 1000.0) as u64));
    g.bench_function("airfoil_pass_0", |b| {
        b.iter(|| {
            std::hint::black_box(
                optim::yardstick::time_optimal(&p.path, p.z_mm, &limits, &settings).unwrap(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
