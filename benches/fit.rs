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

#[path = "support/model.rs"]
mod model;
use model::Model;

fn caps_of(p: &Part) -> Vec<FeedCaps> {
    let limits = feedopt::limits::Limits::default();
    p.analysis
        .passes
        .iter()
        .map(|pass| FeedCaps::for_pass(&Model::new(pass), &limits, pass.class).unwrap())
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
