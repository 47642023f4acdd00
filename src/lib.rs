//! feedopt: feedrate optimization for CNC contour machining by pass-to-pass learning.
//!
//! The library follows the data flow: [`syntax`] parses G-code losslessly, [`interp`] turns
//! blocks into motion segments, [`geom`] finds the iso-contour passes, [`learn`] models contour
//! error and torque from measurement logs, [`optim`] plans the fastest feed under the limits,
//! and [`post`] writes the program back with new F words for its controller. See
//! ARCHITECTURE.md.
//!
//! A CAM tool calls one function, [`optimize_program`]: a part program in, the same program
//! with re-posted F words out, with each pass's planned time on the machine's controller.
//!
//! ```
//! use feedopt::{Machine, Part, Settings, optimize_program};
//!
//! // A 20 mm square pocket wall at Z −1, as a CAM post-processor writes it.
//! let gcode = b"G21 G90 G17\nM3 S10000\nG0 X0 Y0 Z5\nG1 Z-1 F100\n\
//!               G1 X20 F300\nG1 Y20\nG1 X0\nG1 Y0\nG0 Z5\nM2\n";
//! let part = Part::parse(gcode, &Default::default())?;
//! // The machine file's `limits` and `controller` sections (here: every default, a grbl).
//! let machine = Machine::from_json("{}", None)?;
//! // No model yet (no pass cut): only the kinematic limits apply, and no feed is raised
//! // above the program's own unless `settings.fit.raise_feeds`.
//! let out = optimize_program(&part, &machine, None, &Settings::default())?;
//! let fit = out.fit.as_ref().expect("Settings::gcode is on by default");
//! assert!(fit.reposted_total_s <= fit.baseline_total_s);
//! let reposted = std::str::from_utf8(&fit.text)?;
//! assert!(reposted.contains("G1 X20"));
//! // Once passes are cut, `part.model(store_json, None)?` gives the learned model:
//! // `optimize_program(&part, &machine, Some(&model), &settings)`.
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The core builds without the default features (`--no-default-features`): no clap,
//! plotters or file writing. The `campaign` feature adds the paper's experiment on the digital
//! twin (report folders, SVG charts); `cli` (default) the `feedopt` command.

/// Helpers shared by the unit tests.
#[cfg(test)]
pub(crate) mod testing {
    /// A seeded xorshift64 generator of uniform values in [0, 1): deterministic, the same
    /// stream for the same seed in every test that takes it.
    pub(crate) fn xorshift_uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut x = seed;
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        }
    }
}

#[cfg(feature = "campaign")]
pub mod campaign;
mod csvio;
pub mod diag;
#[cfg(feature = "campaign")]
pub mod fsio;
pub mod geom;
pub mod interp;
pub mod learn;
pub mod limits;
pub mod motion;
pub mod optim;
pub mod pipeline;
pub mod post;
pub mod samples;
pub mod syntax;
pub mod traj;
pub mod twin;

pub use pipeline::{
    Machine, Model, Optimized, Optimizer, Part, Passes, PipelineError, Reposted, Settings,
    optimize, optimize_program, optimize_program_with,
};
