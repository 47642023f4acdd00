//! The protocol of the paper's Sec. 4.2: which pass runs at which feed.
//!
//! Pass-to-pass: the first level at 40 % of the kinematic limits (to learn the geometric part
//! of the models), the first pass of the second level at 45 % (to learn the speed part), every
//! later pass optimized. Level-to-level: its models learn only from the same contour at earlier
//! levels, so the first two levels run at 40 % and 45 % and only the later levels are optimized.
//! Passes outside an iso-contour family (no matching table) always run conservatively.

use crate::geom::passes::Analysis;
use serde::Serialize;

/// Conservative share of the kinematic limits for the first level (paper: 40 %).
pub const FIRST_LEVEL_PERCENT: f64 = 40.0;
/// Conservative share for the speed-learning passes of the second level (paper: 45 %).
pub const SECOND_LEVEL_PERCENT: f64 = 45.0;

pub use crate::learn::store::Strategy;

/// How one pass is run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum Mode {
    /// The jerk-limited profile at this share of the kinematic limits, %.
    Conservative { percent: f64 },
    /// The optimizer with the strategy's model.
    Optimized,
}

/// The mode of every pass, in machining order.
pub fn plan(an: &Analysis, strategy: Strategy) -> Vec<Mode> {
    an.passes
        .iter()
        .map(|p| {
            if p.family.is_none() || p.level == 0 {
                return Mode::Conservative {
                    percent: FIRST_LEVEL_PERCENT,
                };
            }
            match strategy {
                Strategy::PassToPass if p.level == 1 && p.index == 0 => Mode::Conservative {
                    percent: SECOND_LEVEL_PERCENT,
                },
                Strategy::LevelToLevel if p.level == 1 => Mode::Conservative {
                    percent: SECOND_LEVEL_PERCENT,
                },
                _ => Mode::Optimized,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::passes::{PassSettings, analyze};
    use crate::interp::{Settings, interpret};

    #[test]
    fn the_papers_protocol_on_a_sample() {
        let program = crate::syntax::parse(
            &crate::samples::generate(crate::samples::Part::Tensile).into_bytes(),
        );
        let segments = interpret(&program, &Settings::default()).segments;
        let an = analyze(&segments, &PassSettings::default()).unwrap();
        assert_eq!(an.passes.len(), 18);
        let p2p = plan(&an, Strategy::PassToPass);
        let l2l = plan(&an, Strategy::LevelToLevel);
        let optimized = |plan: &[Mode]| plan.iter().filter(|m| **m == Mode::Optimized).count();
        assert_eq!(optimized(&p2p), 11);
        assert_eq!(optimized(&l2l), 6);
        assert_eq!(p2p[6], Mode::Conservative { percent: 45.0 });
        assert_eq!(p2p[7], Mode::Optimized);
        assert_eq!(l2l[11], Mode::Conservative { percent: 45.0 });
        assert!(
            p2p[..6]
                .iter()
                .chain(&l2l[..6])
                .all(|m| *m == Mode::Conservative { percent: 40.0 })
        );
    }
}
