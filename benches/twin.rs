//! Twin throughput: simulated machining seconds per compute second, single thread, including
//! building the stock (blank and the earlier passes' material removal) and the raster updates
//! during the pass. One roughing pass of the tensile specimen and one of the gear, at 40 % of
//! the kinematic limits.
//!
//! Run with `cargo bench --bench twin -- --warm-up-time 1 --measurement-time 5`; the
//! throughput printed as "elements/s" is simulated milliseconds per second (divide by 1000
//! for the real-time factor).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use feedopt::geom::passes::{self, PassSettings};
use feedopt::twin::{self, Machine, Workpiece};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let machine =
        Machine::from_json(&std::fs::read_to_string(root.join("samples/nomad3.json")).unwrap())
            .unwrap();
    let mut group = c.benchmark_group("twin");
    group.sample_size(10);
    for (part, id) in [("tensile", 1), ("gear", 1)] {
        let text = std::fs::read(root.join(format!("samples/{part}.nc"))).unwrap();
        let it = feedopt::interp::interpret(&feedopt::syntax::parse(&text), &Default::default());
        let an = passes::analyze(&it.segments, &PassSettings::default()).unwrap();
        let p = &an.passes[id];
        let lim = machine.limits.scaled_kinematics(0.4);
        let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
        let work = Workpiece {
            segments: &it.segments,
            analysis: &an,
        };
        group.throughput(Throughput::Elements(traj.samples.len() as u64));
        group.bench_function(format!("{part}_pass{id}_40pct"), |b| {
            b.iter(|| twin::simulate(&machine, &work, id, black_box(&traj), 1).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
