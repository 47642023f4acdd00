//! The protocol of the paper's Sec. 4.2: which pass runs at which feed.
//!
//! Pass-to-pass: the first level at the machine file's conservative share of the kinematic
//! limits (paper: 40 %, to learn the geometric part of the models), the first pass of the
//! second level 1.125 times as fast (paper: 45 %, to learn the speed part), every later pass
//! optimized. Level-to-level: its models learn only from the same contour at earlier levels,
//! so the first two levels run at those two shares and only the later levels are optimized.
//! Passes outside an iso-contour family (no matching table) always run conservatively.
//!
//! The shares follow `limits.conservative_fraction` rather than the paper's 40 % of its own
//! rig: the conservative level must run at a feed known to be within every limit, and that is
//! a feed per tooth for the tool and material, not a share of how fast the axes can go. A
//! machine file with faster axes and the same spindle and tool (`samples/stiff_fast.json`)
//! says so with a smaller share.

use crate::geom::passes::Analysis;
use crate::limits::Limits;
use serde::Serialize;

/// The second level's speed-learning share over the first level's (paper: 45 % / 40 %).
pub const SECOND_OVER_FIRST: f64 = 45.0 / 40.0;

/// The protocol's two conservative shares of the kinematic limits, %.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Percents {
    /// The first level's (and every conservative fallback's): 100 × `conservative_fraction`.
    pub first_level: f64,
    /// The speed-learning passes of the second level: [`SECOND_OVER_FIRST`] × the first.
    pub second_level: f64,
}

impl Percents {
    /// The shares for `limits` (paper, `conservative_fraction` 0.4: 40 % and 45 %).
    pub fn of(limits: &Limits) -> Percents {
        let first_level = 100.0 * limits.conservative_fraction;
        Percents {
            first_level,
            second_level: SECOND_OVER_FIRST * first_level,
        }
    }
}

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
pub fn plan(an: &Analysis, strategy: Strategy, percents: Percents) -> Vec<Mode> {
    an.passes
        .iter()
        .map(|p| {
            if p.family.is_none() || p.level == 0 {
                return Mode::Conservative {
                    percent: percents.first_level,
                };
            }
            match strategy {
                Strategy::PassToPass if p.level == 1 && p.index == 0 => Mode::Conservative {
                    percent: percents.second_level,
                },
                Strategy::LevelToLevel if p.level == 1 => Mode::Conservative {
                    percent: percents.second_level,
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
        let paper = Percents::of(&Limits::default());
        assert_eq!((paper.first_level, paper.second_level), (40.0, 45.0));
        let p2p = plan(&an, Strategy::PassToPass, paper);
        let l2l = plan(&an, Strategy::LevelToLevel, paper);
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
        // A machine file's smaller share moves both levels.
        let slow = Percents::of(&Limits {
            conservative_fraction: 0.2,
            ..Limits::default()
        });
        let p2p = plan(&an, Strategy::PassToPass, slow);
        assert_eq!(p2p[0], Mode::Conservative { percent: 20.0 });
        assert_eq!(p2p[6], Mode::Conservative { percent: 22.5 });
    }
}
