//! The sample passes the optimizer benchmarks share.

use feedopt::geom::passes::{self, Pass};

/// The passes of `samples/NAME.nc`, or of `tests/data/gear_m4.nc` for `gear_m4` (the
/// module-4 gear that was the sample until 2026-12-21: its tooth roots are the sharpest
/// corners of any pass).
pub fn passes_of(name: &str) -> Vec<Pass> {
    let dir = if name == "gear_m4" {
        "tests/data"
    } else {
        "samples"
    };
    let text = std::fs::read(format!("{}/{dir}/{name}.nc", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let program = feedopt::syntax::parse(&text);
    let interp = feedopt::interp::interpret(&program, &Default::default());
    passes::analyze(&interp.segments, &Default::default())
        .unwrap()
        .passes
}
