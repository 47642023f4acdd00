//! Optimizer throughput: machining seconds optimized per compute second (the real-time
//! factor), single thread, on passes of the three sample parts, with and without a model:
//! the SLP on three passes (airfoil and tensile) and, apart, on the module-4 gear's
//! (`tests/data/gear_m4.nc`, the sample until 2026-12-21) roughing pass 0 and finishing
//! pass 5, whose tooth roots make them the hardest; the cap planner on all 54 sample passes.
//!
//! Criterion's throughput is in "elements": one element is one millisecond of machining, so
//! `Kelem/s` is the real-time factor. Before measuring, one run per case prints the factor,
//! SLP iterations per window, the LP's share of the time and the cycle times, and, without a
//! model, the cycle times of the reference solve (every window LP by clarabel over all
//! candidate rows) against the default's.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use feedopt::geom::passes::Pass;
use feedopt::learn::Predictor;
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimSettings};

#[path = "support/passes.rs"]
mod sample_passes;
use sample_passes::passes_of;

#[path = "support/model.rs"]
mod model;
use model::Model;

fn bench(c: &mut Criterion) {
    let limits = Limits::default();
    let settings = OptimSettings::default();
    let mut cases = Vec::new();
    // The airfoil's roughing and finishing passes and the tensile specimen's finishing pass.
    // (The module-4 gear's passes are measured apart, in `bench_gear`.)
    for (name, id) in [("airfoil", 0), ("airfoil", 5), ("tensile", 5)] {
        let ps = passes_of(name);
        cases.push((format!("{name}/{id}"), ps[id].clone()));
    }
    for with_model in [false, true] {
        let label = if with_model { "model" } else { "kinematic" };
        let mut machining_ms = 0.0;
        let (mut compute, mut lp, mut iters, mut windows) = (0.0, 0.0, 0usize, 0usize);
        for (name, p) in &cases {
            let m = Model::new(p);
            let pred: Option<&dyn Predictor> = if with_model { Some(&m) } else { None };
            let r =
                optim::optimize_pass(&p.path, p.z_mm, p.class, &limits, pred, &settings).unwrap();
            machining_ms += r.cycle_time_s * 1000.0;
            compute += r.compute_time_s;
            lp += r.lp_time_s;
            iters += r.slp_iterations();
            windows += r.windows.len();
            describe(&format!("{label} {name}"), &r);
        }
        eprintln!(
            "{label}: {:.0}x real time, {:.2} SLP iterations/window, LP {:.0} % of compute",
            machining_ms / 1000.0 / compute,
            iters as f64 / windows as f64,
            100.0 * lp / compute
        );
        if !with_model {
            let reference = OptimSettings {
                lp_solver: optim::LpSolver::Clarabel,
                row_generation: false,
                ..OptimSettings::default()
            };
            for (name, p) in &cases {
                let fast = optim::optimize_pass(&p.path, p.z_mm, p.class, &limits, None, &settings)
                    .unwrap();
                let slow =
                    optim::optimize_pass(&p.path, p.z_mm, p.class, &limits, None, &reference)
                        .unwrap();
                eprintln!(
                    "reference {name}: cycle {:.3} s (default {:.3} s, {:+.3} %), compute {:.2} s (default {:.3} s)",
                    slow.cycle_time_s,
                    fast.cycle_time_s,
                    100.0 * (fast.cycle_time_s - slow.cycle_time_s) / slow.cycle_time_s,
                    slow.compute_time_s,
                    fast.compute_time_s
                );
            }
        }
        let mut g = c.benchmark_group(format!("optimize_{label}"));
        g.sample_size(10);
        g.throughput(Throughput::Elements(machining_ms as u64));
        g.bench_function("three_sample_passes", |b| {
            b.iter(|| {
                for (_, p) in &cases {
                    let m = Model::new(p);
                    let pred: Option<&dyn Predictor> = if with_model { Some(&m) } else { None };
                    std::hint::black_box(
                        optim::optimize_pass(&p.path, p.z_mm, p.class, &limits, pred, &settings)
                            .unwrap(),
                    );
                }
            })
        });
        g.finish();
    }
}

/// The cap planner on every pass of the three sample parts, with and without the model.
fn bench_caps(c: &mut Criterion) {
    let limits = Limits::default();
    let all: Vec<Pass> = ["airfoil", "tensile", "gear"]
        .iter()
        .flat_map(|n| passes_of(n))
        .collect();
    for with_model in [false, true] {
        let label = if with_model { "model" } else { "kinematic" };
        let run = |p: &Pass| {
            let m = Model::new(p);
            let pred: Option<&dyn Predictor> = if with_model { Some(&m) } else { None };
            optim::caps::optimize_caps(&p.path, p.z_mm, p.class, &limits, pred, 1e-3)
                .unwrap()
                .0
        };
        let (mut machining_s, mut compute_s, mut worst) = (0.0, 0.0, 0.0f64);
        for p in &all {
            let r = run(p);
            machining_s += r.cycle_time_s;
            compute_s += r.compute_time_s;
            worst = worst.max(r.check.max_ratio.max());
        }
        eprintln!(
            "caps {label}: {} passes, {machining_s:.1} s machining in {compute_s:.3} s ({:.0}x real time), max ratio {worst:.4}",
            all.len(),
            machining_s / compute_s
        );
        let mut g = c.benchmark_group(format!("caps_{label}"));
        g.sample_size(10);
        g.throughput(Throughput::Elements((machining_s * 1000.0) as u64));
        g.bench_function("all_sample_passes", |b| {
            b.iter(|| {
                for p in &all {
                    std::hint::black_box(run(p));
                }
            })
        });
        g.finish();
    }
}

/// One line on a pass's optimization: cycle and compute time, windows, SLP iterations per
/// window, backups, the LP's share of the compute and the exact check's maximum ratio.
fn describe(what: &str, r: &optim::PassResult) {
    eprintln!(
        "{what}: cycle {:.3} s, compute {:.3} s ({:.0}x real time), {} windows, {:.2} iterations/window, {} backups, LP {:.0} % of compute, max ratio {:.4}",
        r.cycle_time_s,
        r.compute_time_s,
        r.cycle_time_s / r.compute_time_s,
        r.windows.len(),
        r.slp_iterations() as f64 / r.windows.len() as f64,
        r.backups(),
        100.0 * r.lp_time_s / r.compute_time_s,
        r.check.max_ratio.max()
    );
}

/// The SLP on the module-4 gear's roughing pass 0 and finishing pass 5 apart, without and
/// with the synthetic model: its tooth-root corners make it the hardest case for the SLP
/// (the most iterations per window). Without a model, the reference solve's cycle times too.
fn bench_gear(c: &mut Criterion) {
    let limits = Limits::default();
    let settings = OptimSettings::default();
    let reference = OptimSettings {
        lp_solver: optim::LpSolver::Clarabel,
        row_generation: false,
        ..OptimSettings::default()
    };
    let all = passes_of("gear_m4");
    let passes = [(0, &all[0]), (5, &all[5])];
    for with_model in [false, true] {
        let label = if with_model { "model" } else { "kinematic" };
        let run = |p: &Pass, set: &OptimSettings| {
            let m = Model::new(p);
            let pred: Option<&dyn Predictor> = if with_model { Some(&m) } else { None };
            optim::optimize_pass(&p.path, p.z_mm, p.class, &limits, pred, set).unwrap()
        };
        let mut g = c.benchmark_group(format!("optimize_gear_{label}"));
        g.sample_size(10);
        for (id, p) in passes {
            let r = run(p, &settings);
            describe(&format!("{label} gear/{id}"), &r);
            if !with_model {
                let slow = run(p, &reference);
                eprintln!(
                    "reference gear/{id}: cycle {:.3} s (default {:.3} s, {:+.3} %), compute {:.2} s (default {:.3} s)",
                    slow.cycle_time_s,
                    r.cycle_time_s,
                    100.0 * (r.cycle_time_s - slow.cycle_time_s) / slow.cycle_time_s,
                    slow.compute_time_s,
                    r.compute_time_s
                );
            }
            g.throughput(Throughput::Elements((r.cycle_time_s * 1000.0) as u64));
            g.bench_function(format!("pass_{id}"), |b| {
                b.iter(|| std::hint::black_box(run(p, &settings)))
            });
        }
        g.finish();
    }
}

criterion_group!(benches, bench_caps, bench, bench_gear);
criterion_main!(benches);
