//! One sample pass through the SLP optimizer (`optim::optimize_pass`, no model), repeated, for
//! profiling and for comparing the optimizer's CPU time between builds: the passes are found
//! once, then the pass is optimized `REPEATS` times, so that `perf stat` or callgrind on the
//! process measures mostly the optimizer.
//!
//! ```sh
//! cargo run --release --example slp_pass -- tests/data/gear_m4.nc samples/nomad3.json 2 10
//! ```
//!
//! Prints the pass's cycle time, the compute time of the last run, the windows, SLP
//! iterations, LPs, pivots, clarabel fall-backs and backups, and the exact check's max ratio.
//! `REPEATS` 0 only finds the passes (the process's own overhead).

use feedopt::geom::passes;
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimSettings};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [program, machine, pass, repeats] = args.as_slice() else {
        return Err("usage: slp_pass PROGRAM.nc MACHINE.json PASS REPEATS".into());
    };
    let (pass, repeats): (usize, usize) = (pass.parse()?, repeats.parse()?);
    let text = std::fs::read(program)?;
    let interp = feedopt::interp::interpret(&feedopt::syntax::parse(&text), &Default::default());
    let all = passes::analyze(&interp.segments, &Default::default())?.passes;
    let p = all.get(pass).ok_or("no such pass")?;
    let limits =
        Limits::from_machine_json(&serde_json::from_str(&std::fs::read_to_string(machine)?)?)?;
    let settings = OptimSettings::default();
    for _ in 0..repeats {
        let r = optim::optimize_pass(&p.path, p.z_mm, p.class, &limits, None, &settings)?;
        let sum = |f: fn(&optim::WindowRecord) -> usize| r.windows.iter().map(f).sum::<usize>();
        println!(
            "cycle {:.3} s, compute {:.4} s ({:.0}x), {} windows, {} iterations, {} LPs, {} pivots, {} fallbacks, {} backups, max ratio {:.4}",
            r.cycle_time_s,
            r.compute_time_s,
            r.cycle_time_s / r.compute_time_s,
            r.windows.len(),
            r.slp_iterations(),
            sum(|w| w.lp_solves),
            sum(|w| w.lp_pivots),
            sum(|w| w.lp_fallbacks),
            r.backups(),
            r.check.max_ratio.max(),
        );
    }
    Ok(())
}
