//! Re-posting feeds: given new feeds in mm/min for some blocks, produce the program with only
//! F words changed or inserted, and prove by re-interpretation that nothing else moved.
//!
//! Setting an F word on one block also changes the modal feed of the blocks after it that had
//! none of their own. So after writing the requested F words, the result is interpreted again
//! and compared with the original, segment by segment: the geometry must be identical, edited
//! blocks must run at their new feed, every other block at its old one. Where a following block
//! now inherits a wrong feed, its own old feed is written into it, and the check repeats.
//!
//! # Units
//! Requested feeds are mm/min; each is written in the program units in force at its block
//! (in/min under G20), converted once here.

use super::fwords::{FeedWordEdit, PostError as WordError, REL_TOL, set_feed_words};
use crate::interp::{FeedMode, Interpretation, Segment, Settings, interpret};
use crate::syntax::{Program, parse};
use std::collections::BTreeMap;
use thiserror::Error;

/// A new feed for one block (for every execution of it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedChange {
    /// 0-based index into [`Program::lines`].
    pub line_index: usize,
    /// mm/min, finite and > 0.
    pub feed_mm_min: f64,
}

/// Why feeds could not be re-posted. Lines are 1-based.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RepostError {
    #[error(transparent)]
    Words(#[from] WordError),
    #[error("line {line}: the block makes no feed move, so it has no feed to change")]
    NotAFeedMove { line: usize },
    #[error("there is no line {line}: the program has {lines} lines")]
    NoSuchLine { line: usize, lines: usize },
    #[error(
        "line {line}: the block runs in {mode} mode; only G94 (units per minute) feeds are re-posted"
    )]
    FeedMode { line: usize, mode: &'static str },
    #[error(
        "line {line}: the block runs in both inch and mm units, so one F word cannot serve every execution"
    )]
    MixedUnits { line: usize },
    #[error(
        "line {line}: the block runs at different feeds in different executions (a loop or subroutine), so one restored F word cannot serve them all"
    )]
    VaryingFeed { line: usize },
    #[error(
        "the original program does not interpret cleanly (first error at line {line}); fix it first"
    )]
    BadProgram { line: u32 },
    #[error("internal check failed: the re-posted program moves differently at line {line}")]
    GeometryChanged { line: u32 },
}

/// Writes the new feeds and returns the new program text. `settings` must be the ones the
/// program is interpreted with (tool table etc.).
pub fn rewrite_feeds(
    program: &Program,
    settings: &Settings,
    changes: &[FeedChange],
) -> Result<Vec<u8>, RepostError> {
    let before = interpret(program, settings);
    if let Some(d) = before.diagnostics.iter().find(|d| d.is_error()) {
        return Err(RepostError::BadProgram { line: d.span.line });
    }
    let mut by_line: BTreeMap<usize, Vec<&Segment>> = BTreeMap::new();
    for s in &before.segments {
        by_line.entry(s.line_index as usize).or_default().push(s);
    }
    // The requested feed of each edited line, in its program units.
    let mut wanted: BTreeMap<usize, f64> = BTreeMap::new();
    let mut edits: BTreeMap<usize, f64> = BTreeMap::new();
    for c in changes {
        let line = c.line_index + 1;
        if c.line_index >= program.lines().len() {
            return Err(RepostError::NoSuchLine {
                line,
                lines: program.lines().len(),
            });
        }
        let segs = by_line.get(&c.line_index).map(Vec::as_slice).unwrap_or(&[]);
        let feeds: Vec<&&Segment> = segs.iter().filter(|s| s.feed_mm_min.is_some()).collect();
        let Some(first) = feeds.first() else {
            return Err(RepostError::NotAFeedMove { line });
        };
        if let Some(s) = feeds.iter().find(|s| s.feed_mode != FeedMode::PerMinute) {
            let mode = if s.feed_mode == FeedMode::InverseTime {
                "G93 inverse-time"
            } else {
                "G95 per-revolution"
            };
            return Err(RepostError::FeedMode { line, mode });
        }
        if feeds.iter().any(|s| s.units != first.units) {
            return Err(RepostError::MixedUnits { line });
        }
        wanted.insert(c.line_index, c.feed_mm_min);
        edits.insert(c.line_index, c.feed_mm_min / first.units.mm());
    }
    // Each round either returns or adds at least one restoring edit, so it ends within the
    // number of lines; the bound is a guard.
    for _ in 0..=program.lines().len() {
        let list: Vec<FeedWordEdit> = edits
            .iter()
            .map(|(&line, &feed)| FeedWordEdit { line, feed })
            .collect();
        let out = set_feed_words(program, &list)?;
        let after = interpret(&parse(&out), settings);
        match check(&before, &after, &wanted)? {
            None => return Ok(out),
            Some(restores) => {
                for (line, feed) in restores {
                    if edits.insert(line, feed).is_some_and(|old| old != feed) {
                        return Err(RepostError::VaryingFeed { line: line + 1 });
                    }
                }
            }
        }
    }
    Err(RepostError::GeometryChanged { line: 0 })
}

/// Compares the re-posted interpretation with the original. Returns the restoring edits still
/// needed (line → old feed in program units), or None when everything is as wanted.
fn check(
    before: &Interpretation,
    after: &Interpretation,
    wanted: &BTreeMap<usize, f64>,
) -> Result<Option<Vec<(usize, f64)>>, RepostError> {
    if after.segments.len() != before.segments.len() || after.has_errors() {
        let line = after
            .diagnostics
            .iter()
            .find(|d| d.is_error())
            .map_or(0, |d| d.span.line);
        return Err(RepostError::GeometryChanged { line });
    }
    let mut restores = Vec::new();
    // Only the first block of a run of wrong feeds gets its old feed back: the blocks after it
    // inherit it. The caller checks again.
    let mut in_wrong_run = false;
    for (b, a) in before.segments.iter().zip(&after.segments) {
        if a.kind != b.kind || a.start != b.start || a.end != b.end || a.line_index != b.line_index
        {
            return Err(RepostError::GeometryChanged { line: b.line() });
        }
        let (Some(fb), Some(fa)) = (b.feed_mm_min, a.feed_mm_min) else {
            continue;
        };
        let target = wanted.get(&(b.line_index as usize)).copied().unwrap_or(fb);
        if (fa - target).abs() > REL_TOL * target {
            if wanted.contains_key(&(b.line_index as usize)) {
                return Err(RepostError::GeometryChanged { line: b.line() });
            }
            if b.feed_mode != FeedMode::PerMinute {
                return Err(RepostError::FeedMode {
                    line: b.line() as usize,
                    mode: "a non-G94",
                });
            }
            if !in_wrong_run {
                restores.push((b.line_index as usize, fb / b.units.mm()));
            }
            in_wrong_run = true;
        } else {
            in_wrong_run = false;
        }
    }
    Ok((!restores.is_empty()).then_some(restores))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repost(src: &str, changes: &[(usize, f64)]) -> Result<String, RepostError> {
        let prog = parse(src.as_bytes());
        let changes: Vec<FeedChange> = changes
            .iter()
            .map(|&(line_index, feed_mm_min)| FeedChange {
                line_index,
                feed_mm_min,
            })
            .collect();
        rewrite_feeds(&prog, &Settings::default(), &changes).map(|b| String::from_utf8(b).unwrap())
    }

    #[test]
    fn the_next_block_keeps_its_feed() {
        let out = repost(
            "G21 G1 X0 F300.\nG1 X10\nG1 X20\nG1 X30 F500.\n",
            &[(1, 450.0)],
        )
        .unwrap();
        assert_eq!(
            out,
            "G21 G1 X0 F300.\nG1 X10 F450.\nG1 X20 F300.\nG1 X30 F500.\n"
        );
    }

    #[test]
    fn inch_programs_get_inch_feeds() {
        let out = repost("G20 G1 X0 F10.\nG1 X1\n", &[(1, 508.0)]).unwrap();
        assert_eq!(out, "G20 G1 X0 F10.\nG1 X1 F20.\n");
    }

    #[test]
    fn a_feed_only_line_in_between_is_respected() {
        let out = repost("G1 X0 F100\nG1 X1\nF200\nG1 X2\n", &[(1, 150.0)]).unwrap();
        assert_eq!(out, "G1 X0 F100\nG1 X1 F150\nF200\nG1 X2\n");
    }

    #[test]
    fn refusals() {
        assert!(matches!(
            repost("G0 X1\n", &[(0, 100.0)]),
            Err(RepostError::NotAFeedMove { line: 1 })
        ));
        assert!(matches!(
            repost("G93 G1 X1 F2\n", &[(0, 100.0)]),
            Err(RepostError::FeedMode { line: 1, .. })
        ));
        // A loop body whose following block inherits two different feeds cannot be restored
        // with one F word.
        let src =
            "#1=0\nG1 X0 F100\no1 while [#1 lt 2]\nG1 X1\nG1 X2\nF200\n#1=[#1+1]\no1 endwhile\n";
        assert!(matches!(
            repost(src, &[(3, 300.0)]),
            Err(RepostError::VaryingFeed { line: 5 })
        ));
    }
}
