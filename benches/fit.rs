//! F words for the controller (`post::fit::fit_program`): machining seconds re-posted per
//! compute second, on every pass of each sample part, on the grbl and the LinuxCNC model,
//! kinematic limits only (feeds raised to F_max) and under a model's caps.
//!
//! Criterion's throughput is in "elements": one element is one millisecond of machining of the
//! re-posted program as the controller model plans it, so `Kelem/s` is machining seconds per
//! compute second. Before measuring, one run per case prints the program's planned time before
//! (the original, feeds clamped to F_max) and after, the passes kept and the bounds broken.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use feedopt::geom::passes::{self, Analysis, Pass};
use feedopt::interp::{Interpretation, Settings};
use feedopt::learn::{Band, PointPrediction, Predictor};
use feedopt::post::fit::{FeedCaps, FitSettings, ProgramFit, fit_program};
use feedopt::post::planner::{ControllerKind, PlannerSettings};
use feedopt::syntax::Program;

struct Part {
    name: &'static str,
    program: Program,
    interp: Interpretation,
    analysis: Analysis,
}

fn part(name: &'static str) -> Part {
    let text = std::fs::read(format!("{}/samples/{name}.nc", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let program = feedopt::syntax::parse(&text);
    let interp = feedopt::interp::interpret(&program, &Settings::default());
    let analysis = passes::analyze(&interp.segments, &Default::default()).unwrap();
    Part {
        name,
        program,
        interp,
        analysis,
    }
}

/// A model like the twin's regime (as in the optimizer's bench): contour error grows with
/// feed² and curvature, torque stays under its limit.
struct Model {
    points: Vec<f64>,
    curvature: Vec<f64>,
}

impl Model {
    fn new(pass: &Pass) -> Model {
        let l = pass.path.length();
        let points: Vec<f64> = (0..=100).map(|k| l * k as f64 / 100.0).collect();
        let curvature = points
            .iter()
            .map(|&s| pass.path.curvature(s).abs())
            .collect();
        Model { points, curvature }
    }
}

impl Predictor for Model {
    fn points_s_mm(&self) -> &[f64] {
        &self.points
    }
    fn predict(&self, j: usize, v: f64) -> PointPrediction {
        let g = 0.05 * (1.0 + 20.0 * self.curvature[j]);
        let m = g * v * v;
        PointPrediction {
            contour_error_um: Band {
                mean: m,
                sigma: 0.1 * m + 0.5,
                d_mean_d_feed: 2.0 * g * v,
                d_sigma_d_feed: 0.2 * g * v,
            },
            torque_nm: Band {
                mean: 0.02 + 0.002 * v,
                sigma: 0.002,
                d_mean_d_feed: 0.002,
                d_sigma_d_feed: 0.0,
            },
        }
    }
}

fn caps_of(p: &Part) -> Vec<FeedCaps> {
    let limits = feedopt::limits::Limits::default();
    p.analysis
        .passes
        .iter()
        .map(|pass| {
            FeedCaps::from_model(
                &Model::new(pass),
                limits.contour_error_um(pass.class),
                limits.torque_nm,
                limits.feed_mm_s,
                limits.feed_mm_s * limits.conservative_fraction,
            )
            .unwrap()
        })
        .collect()
}

fn fit(p: &Part, caps: Option<&[FeedCaps]>, planner: &PlannerSettings) -> ProgramFit {
    let passes: Vec<(&Pass, Option<&FeedCaps>)> = p
        .analysis
        .passes
        .iter()
        .enumerate()
        .map(|(k, pass)| (pass, caps.map(|c| &c[k])))
        .collect();
    let settings = FitSettings {
        raise_feeds: true,
        ..FitSettings::default()
    };
    fit_program(
        &p.program,
        &Settings::default(),
        &p.interp.segments,
        &passes,
        planner,
        &settings,
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let parts: Vec<Part> = ["airfoil", "tensile", "gear"]
        .into_iter()
        .map(part)
        .collect();
    let caps: Vec<Vec<FeedCaps>> = parts.iter().map(caps_of).collect();
    for kind in [ControllerKind::Grbl, ControllerKind::Linuxcnc] {
        let planner = PlannerSettings::for_controller(kind);
        for with_model in [false, true] {
            let label = format!(
                "{}/{}",
                kind.name(),
                if with_model { "model" } else { "kinematic" }
            );
            let mut machining_ms = 0.0;
            for (p, c) in parts.iter().zip(&caps) {
                let f = fit(p, with_model.then_some(c.as_slice()), &planner);
                machining_ms += f.reposted_total_s * 1000.0;
                eprintln!(
                    "{label} {}: {:.3} s -> {:.3} s ({:+.1} %), {} of {} passes kept, {} bounds broken",
                    p.name,
                    f.baseline_total_s,
                    f.reposted_total_s,
                    100.0 * (f.reposted_total_s / f.baseline_total_s - 1.0),
                    f.passes.iter().filter(|x| x.kept_original).count(),
                    f.passes.len(),
                    f.excesses.len()
                );
            }
            let mut g = c.benchmark_group(format!("fit_{}", label.replace('/', "_")));
            g.sample_size(10);
            g.throughput(Throughput::Elements(machining_ms as u64));
            g.bench_function("samples", |b| {
                b.iter(|| {
                    for (p, c) in parts.iter().zip(&caps) {
                        std::hint::black_box(fit(p, with_model.then_some(c.as_slice()), &planner));
                    }
                })
            });
            g.finish();
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
