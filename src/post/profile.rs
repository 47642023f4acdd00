//! Feeds from an optimized feed profile: the F word of every block of a pass set to a feed the
//! controller can command there without exceeding the profile.
//!
//! # Rule
//!
//! A pass's blocks cover consecutive intervals `[s₀, s₁]` of arc length along the pass path
//! (the sums of the segment lengths, from the pass's first segment). The profile `f(s)` is
//! piecewise linear between its samples and constant beyond its ends. A block's feed is
//!
//! ```text
//! F = clamp( min_{s₀ ≤ s ≤ s₁} f(s),  floor,  F_max )
//! ```
//!
//! — the minimum of the profile over the block (a controller runs a block at one commanded
//! feed, so only the minimum never exceeds the profile), never above F_max
//! ([`ProfileSettings::max_feed_mm_s`]) and never below the floor
//! ([`ProfileSettings::floor_mm_s`], 0.5 mm/s = 30 mm/min by default), since a profile that
//! stops (at the start or end of a pass) would otherwise give F0, which a controller refuses.
//!
//! An optimized profile starts and ends at rest; that ramp is the controller's own acceleration,
//! which it does at every start and stop anyway. With [`ProfileSettings::skip_rest_ramps`]
//! (the default) the leading strictly rising run of the profile that starts below the floor is
//! taken at the value it rises to, and likewise the trailing strictly falling run that ends
//! below it — otherwise the
//! first and last block of the pass would be commanded at the floor over their whole length.
//!
//! A block whose new feed is within [`REL_TOL`] of its old one is left alone, so a program
//! whose feeds already follow the profile comes back byte for byte. Only the pass proper is
//! touched: rapids, lead-in and lead-out, links and other passes keep their feeds.
//!
//! With block splitting ([`crate::post::split`]) long blocks are first divided so that the
//! commanded feed can follow the profile more closely.
//!
//! # Units
//! mm for s, mm/s for the profile and limits, mm/min for the resulting [`FeedChange`]s.

use super::diff::{DiffError, DiffSettings, compare_geometry};
use super::feeds::{FeedChange, RepostError, rewrite_feeds};
use super::fwords::REL_TOL;
use super::split::{SplitError, SplitSettings, split_pass_blocks};
use crate::geom::passes::{Analysis, Pass, PassError, PassSettings, analyze};
use crate::interp::{Segment, SegmentKind, Settings, interpret};
use crate::syntax::{Program, parse};
use crate::traj::Trajectory;
use std::collections::BTreeMap;
use thiserror::Error;

/// A feed profile along a pass: feed at arc length, piecewise linear.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedProfile {
    /// Arc length along the pass path, mm, non-decreasing.
    s_mm: Vec<f64>,
    /// Feed, mm/s, ≥ 0.
    feed_mm_s: Vec<f64>,
}

/// How a profile becomes feeds, with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileSettings {
    /// F_max, mm/s: no feed is set above it. Default 15 (the paper's Eq. 33).
    pub max_feed_mm_s: f64,
    /// The least feed ever written, mm/s. Default 0.5 (30 mm/min).
    pub floor_mm_s: f64,
    /// Take the profile's ramp from and to rest at the pass ends at the value it ramps to.
    /// Default true.
    pub skip_rest_ramps: bool,
}

impl Default for ProfileSettings {
    fn default() -> Self {
        ProfileSettings {
            max_feed_mm_s: 15.0,
            floor_mm_s: 0.5,
            skip_rest_ramps: true,
        }
    }
}

/// Why a pass could not be re-posted from a profile.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProfileError {
    #[error("the feed profile is empty")]
    Empty,
    #[error("the feed profile has {s} arc lengths but {feed} feeds")]
    Lengths { s: usize, feed: usize },
    #[error("feed profile sample {index}: {what}")]
    Sample { index: usize, what: String },
    #[error(
        "the trajectory lacks the column `{0}` (the optimizer writes `s_mm` and `feed_mm_s`, the conservative generator `s` and `feed_mm_s`)"
    )]
    MissingColumn(&'static str),
    #[error("setting `{name}` must be a positive finite number, got {value}")]
    Setting { name: &'static str, value: f64 },
    #[error("the floor {floor} mm/s is above F_max {max} mm/s")]
    FloorAboveMax { floor: f64, max: f64 },
    #[error("no pass {id}: the program has {count} passes")]
    NoSuchPass { id: usize, count: usize },
    #[error(
        "line {line}: the block also runs outside pass {pass} (a loop or subroutine), so its feed cannot be set for the pass alone"
    )]
    SharedBlock { line: u32, pass: usize },
    #[error("the program does not interpret cleanly (first error at line {line}); fix it first")]
    BadProgram { line: u32 },
    #[error(transparent)]
    Passes(#[from] PassError),
    #[error(transparent)]
    Split(#[from] SplitError),
    #[error(transparent)]
    Repost(#[from] RepostError),
    #[error("internal check failed: {0}")]
    Verify(DiffError),
}

impl FeedProfile {
    /// A profile from samples of (arc length mm, feed mm/s). Arc lengths must be finite and
    /// non-decreasing (a decrease of up to 1 nm, numerical noise of a solver at rest, is
    /// levelled), feeds finite and ≥ 0.
    pub fn new(mut s_mm: Vec<f64>, feed_mm_s: Vec<f64>) -> Result<FeedProfile, ProfileError> {
        for i in 1..s_mm.len() {
            if s_mm[i] < s_mm[i - 1] && s_mm[i - 1] - s_mm[i] <= 1e-6 {
                s_mm[i] = s_mm[i - 1];
            }
        }
        if s_mm.len() != feed_mm_s.len() {
            return Err(ProfileError::Lengths {
                s: s_mm.len(),
                feed: feed_mm_s.len(),
            });
        }
        if s_mm.is_empty() {
            return Err(ProfileError::Empty);
        }
        for (index, (&s, &f)) in s_mm.iter().zip(&feed_mm_s).enumerate() {
            let what = if !s.is_finite() {
                format!("arc length {s} is not finite")
            } else if index > 0 && s < s_mm[index - 1] {
                format!(
                    "arc length {s} mm is less than the one before ({} mm); s must not decrease",
                    s_mm[index - 1]
                )
            } else if !(f.is_finite() && f >= 0.0) {
                format!("feed {f} mm/s is not a finite number ≥ 0")
            } else {
                continue;
            };
            return Err(ProfileError::Sample { index, what });
        }
        Ok(FeedProfile { s_mm, feed_mm_s })
    }

    /// The profile of a trajectory: its `s_mm` column (arc length along the pass path, as the
    /// optimizer writes it) or else its `s` column (normalized progress 0..1) times the path
    /// length, and its `feed_mm_s` column.
    pub fn from_trajectory(
        traj: &Trajectory,
        path_length_mm: f64,
    ) -> Result<FeedProfile, ProfileError> {
        // The optimizer writes arc length (`s_mm`); the conservative generator normalized
        // progress (`s`, 0..1).
        let s_mm: Vec<f64> = match (traj.column("s_mm"), traj.column("s")) {
            (Some(s), _) => s.to_vec(),
            (None, Some(s)) => s.iter().map(|v| v * path_length_mm).collect(),
            (None, None) => return Err(ProfileError::MissingColumn("s")),
        };
        let f = traj
            .column("feed_mm_s")
            .ok_or(ProfileError::MissingColumn("feed_mm_s"))?;
        FeedProfile::new(s_mm, f.to_vec())
    }

    /// The samples: (arc length mm, feed mm/s).
    pub fn samples(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.s_mm
            .iter()
            .copied()
            .zip(self.feed_mm_s.iter().copied())
    }

    /// The feed at arc length `s`, mm/s (linear between samples, constant beyond the ends).
    pub fn at(&self, s: f64) -> f64 {
        let i = self.s_mm.partition_point(|&x| x <= s);
        if i == 0 {
            return self.feed_mm_s[0];
        }
        if i == self.s_mm.len() {
            return self.feed_mm_s[i - 1];
        }
        let (s0, s1) = (self.s_mm[i - 1], self.s_mm[i]);
        let (f0, f1) = (self.feed_mm_s[i - 1], self.feed_mm_s[i]);
        if s1 > s0 {
            f0 + (f1 - f0) * (s - s0) / (s1 - s0)
        } else {
            f1
        }
    }

    /// The least feed over `[s0, s1]`, mm/s.
    pub fn min_over(&self, s0: f64, s1: f64) -> f64 {
        let (s0, s1) = if s0 <= s1 { (s0, s1) } else { (s1, s0) };
        let lo = self.s_mm.partition_point(|&x| x <= s0);
        let hi = self.s_mm.partition_point(|&x| x < s1);
        let inside = self.feed_mm_s[lo.min(hi)..hi]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        self.at(s0).min(self.at(s1)).min(inside)
    }

    /// The profile with its ramps from and to rest (below `floor`) raised to the value they
    /// ramp to.
    fn without_rest_ramps(&self, floor: f64) -> FeedProfile {
        let mut f = self.feed_mm_s.clone();
        let n = f.len();
        if f[0] < floor {
            let mut end = 0;
            while end + 1 < n && f[end + 1] > f[end] {
                end += 1;
            }
            let top = f[end];
            f[..end].iter_mut().for_each(|v| *v = top);
        }
        if f[n - 1] < floor {
            let mut start = n - 1;
            while start > 0 && f[start - 1] > f[start] {
                start -= 1;
            }
            let top = f[start];
            f[start + 1..].iter_mut().for_each(|v| *v = top);
        }
        FeedProfile {
            s_mm: self.s_mm.clone(),
            feed_mm_s: f,
        }
    }
}

impl ProfileSettings {
    pub fn validate(&self) -> Result<(), ProfileError> {
        for (name, value) in [
            ("max_feed_mm_s", self.max_feed_mm_s),
            ("floor_mm_s", self.floor_mm_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ProfileError::Setting { name, value });
            }
        }
        if self.floor_mm_s > self.max_feed_mm_s {
            return Err(ProfileError::FloorAboveMax {
                floor: self.floor_mm_s,
                max: self.max_feed_mm_s,
            });
        }
        Ok(())
    }
}

/// One block of a pass and the interval of the pass path it covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockExtent {
    /// 0-based index into the program's lines.
    pub line_index: usize,
    /// Arc length along the pass at the block's start and end, mm.
    pub s0_mm: f64,
    pub s1_mm: f64,
    /// The block's current feed, mm/min.
    pub feed_mm_min: f64,
}

/// The blocks of a pass with their extents along the pass path. Refuses a block that also runs
/// outside the pass.
pub fn pass_extents(segments: &[Segment], pass: &Pass) -> Result<Vec<BlockExtent>, ProfileError> {
    let range = pass.segments.start.min(segments.len())..pass.segments.end.min(segments.len());
    for (i, s) in segments.iter().enumerate() {
        if !range.contains(&i)
            && segments[range.clone()]
                .iter()
                .any(|p| p.line_index == s.line_index)
        {
            return Err(ProfileError::SharedBlock {
                line: s.line(),
                pass: pass.id,
            });
        }
    }
    let mut out: Vec<BlockExtent> = Vec::new();
    let mut s = 0.0;
    for seg in &segments[range] {
        let len = seg.length_mm();
        if seg.kind != SegmentKind::Rapid
            && let Some(feed) = seg.feed_mm_min
        {
            match out.last_mut() {
                // A block that makes several segments (a canned cycle) is one extent.
                Some(last) if last.line_index == seg.line_index as usize => last.s1_mm = s + len,
                _ => out.push(BlockExtent {
                    line_index: seg.line_index as usize,
                    s0_mm: s,
                    s1_mm: s + len,
                    feed_mm_min: feed,
                }),
            }
        }
        s += len;
    }
    Ok(out)
}

/// The feed changes that make the blocks follow the profile (see the module docs for the
/// rule). `extents` come from [`pass_extents`] or from block splitting.
pub fn feeds_for_extents(
    extents: &[BlockExtent],
    profile: &FeedProfile,
    settings: &ProfileSettings,
) -> Result<Vec<FeedChange>, ProfileError> {
    settings.validate()?;
    let profile = if settings.skip_rest_ramps {
        profile.without_rest_ramps(settings.floor_mm_s)
    } else {
        profile.clone()
    };
    // A block may appear more than once (never in practice for a pass); the least feed wins.
    let mut by_line: BTreeMap<usize, (f64, f64)> = BTreeMap::new();
    for e in extents {
        let f = profile
            .min_over(e.s0_mm, e.s1_mm)
            .clamp(settings.floor_mm_s, settings.max_feed_mm_s)
            * 60.0;
        let entry = by_line.entry(e.line_index).or_insert((f, e.feed_mm_min));
        entry.0 = entry.0.min(f);
    }
    Ok(by_line
        .into_iter()
        .filter(|&(_, (new, old))| (new - old).abs() > REL_TOL * old)
        .map(|(line_index, (feed_mm_min, _))| FeedChange {
            line_index,
            feed_mm_min,
        })
        .collect())
}

/// The feed changes for one pass of an interpreted program.
pub fn feeds_from_profile(
    segments: &[Segment],
    pass: &Pass,
    profile: &FeedProfile,
    settings: &ProfileSettings,
) -> Result<Vec<FeedChange>, ProfileError> {
    feeds_for_extents(&pass_extents(segments, pass)?, profile, settings)
}

/// Options of [`repost_pass`].
#[derive(Debug, Clone, Default)]
pub struct RepostOptions {
    pub profile: ProfileSettings,
    /// Pass analysis thresholds (which passes there are).
    pub passes: PassSettings,
    /// Split blocks of the pass longer than this first, mm. Default: none.
    pub split: Option<SplitSettings>,
}

/// What [`repost_pass`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Reposted {
    /// The new program text.
    pub text: Vec<u8>,
    /// The feeds set, in the new program's lines.
    pub changes: Vec<FeedChange>,
    /// Blocks split, and the sub-blocks they became.
    pub blocks_split: usize,
    pub sub_blocks: usize,
    /// Long blocks kept whole: (1-based line, why).
    pub kept_whole: Vec<(u32, &'static str)>,
}

/// Re-posts one pass of a program from a feed profile along it: optionally splits its long
/// blocks, sets the feeds, and proves the new program cuts the same geometry.
pub fn repost_pass(
    program: &Program,
    settings: &Settings,
    pass_id: usize,
    profile: &FeedProfile,
    options: &RepostOptions,
) -> Result<Reposted, ProfileError> {
    repost_with(program, settings, pass_id, |_| Ok(profile.clone()), options)
}

/// [`repost_pass`] with the profile of an optimizer trajectory for the pass: its `s` column
/// (0..1 along the pass path) scaled by the pass's path length, and its `feed_mm_s` column.
pub fn repost_pass_trajectory(
    program: &Program,
    settings: &Settings,
    pass_id: usize,
    trajectory: &Trajectory,
    options: &RepostOptions,
) -> Result<Reposted, ProfileError> {
    repost_with(
        program,
        settings,
        pass_id,
        |pass| FeedProfile::from_trajectory(trajectory, pass.path.length()),
        options,
    )
}

fn repost_with(
    program: &Program,
    settings: &Settings,
    pass_id: usize,
    profile: impl FnOnce(&Pass) -> Result<FeedProfile, ProfileError>,
    options: &RepostOptions,
) -> Result<Reposted, ProfileError> {
    options.profile.validate()?;
    let interp = interpret(program, settings);
    if let Some(d) = interp.diagnostics.iter().find(|d| d.is_error()) {
        return Err(ProfileError::BadProgram { line: d.span.line });
    }
    let analysis: Analysis = analyze(&interp.segments, &options.passes)?;
    let pass = analysis
        .passes
        .get(pass_id)
        .ok_or(ProfileError::NoSuchPass {
            id: pass_id,
            count: analysis.passes.len(),
        })?;
    let profile = profile(pass)?;
    repost_analyzed(program, settings, &interp.segments, pass, &profile, options)
}

/// [`repost_pass`] for a caller that has already interpreted and analysed the program (the
/// optimizer): `segments` must be `program`'s interpretation under `settings` and `pass` one of
/// its passes. `options.passes` is not used.
pub fn repost_analyzed(
    program: &Program,
    settings: &Settings,
    segments: &[Segment],
    pass: &Pass,
    profile: &FeedProfile,
    options: &RepostOptions,
) -> Result<Reposted, ProfileError> {
    options.profile.validate()?;
    let extents = pass_extents(segments, pass)?;
    let (split_program, extents, blocks_split, sub_blocks, kept_whole) = match &options.split {
        Some(split) => {
            let s = split_pass_blocks(program, settings, segments, &extents, split)?;
            (
                Some(parse(&s.text)),
                s.extents,
                s.blocks_split,
                s.sub_blocks,
                s.kept_whole,
            )
        }
        None => (None, extents, 0, 0, Vec::new()),
    };
    let target = split_program.as_ref().unwrap_or(program);
    let changes = feeds_for_extents(&extents, profile, &options.profile)?;
    let text = rewrite_feeds(target, settings, &changes)?;
    if split_program.is_some() {
        let after = interpret(&parse(&text), settings);
        compare_geometry(segments, &after.segments, &DiffSettings::default())
            .map_err(ProfileError::Verify)?;
    }
    Ok(Reposted {
        text,
        changes,
        blocks_split,
        sub_blocks,
        kept_whole,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(points: &[(f64, f64)]) -> FeedProfile {
        FeedProfile::new(
            points.iter().map(|p| p.0).collect(),
            points.iter().map(|p| p.1).collect(),
        )
        .unwrap()
    }

    #[test]
    fn minimum_over_an_interval() {
        let p = profile(&[(0.0, 10.0), (10.0, 2.0), (20.0, 10.0)]);
        assert_eq!(p.at(5.0), 6.0);
        assert_eq!(p.min_over(0.0, 4.0), 6.8);
        assert_eq!(p.min_over(8.0, 12.0), 2.0);
        assert_eq!(p.min_over(15.0, 30.0), 6.0);
        assert_eq!(p.min_over(-5.0, -1.0), 10.0);
    }

    #[test]
    fn feeds_are_clamped_and_ramps_skipped() {
        let e = |s0, s1| BlockExtent {
            line_index: s0 as usize,
            s0_mm: s0,
            s1_mm: s1,
            feed_mm_min: 360.0,
        };
        let extents = [e(0.0, 10.0), e(10.0, 20.0), e(20.0, 30.0)];
        let p = profile(&[
            (0.0, 0.0),
            (1.0, 20.0),
            (15.0, 20.0),
            (25.0, 4.0),
            (27.0, 10.0),
            (30.0, 0.0),
        ]);
        let c = feeds_for_extents(&extents, &p, &ProfileSettings::default()).unwrap();
        let feeds: Vec<f64> = c.iter().map(|c| c.feed_mm_min).collect();
        // F_max 15 mm/s = 900 mm/min; the ramp to rest is taken at 10 mm/s, the dip to 4 mm/s
        // before it is real.
        assert_eq!(feeds.len(), 3);
        assert!((feeds[0] - 900.0).abs() < 1e-9, "{feeds:?}");
        assert!((feeds[1] - 720.0).abs() < 1e-9, "{feeds:?}");
        assert!((feeds[2] - 240.0).abs() < 1e-9, "{feeds:?}");
        let strict = ProfileSettings {
            skip_rest_ramps: false,
            ..ProfileSettings::default()
        };
        let c = feeds_for_extents(&extents, &p, &strict).unwrap();
        assert!((c[0].feed_mm_min - 30.0).abs() < 1e-9);
        // A block already at its profile feed is not touched.
        let flat = profile(&[(0.0, 6.0), (30.0, 6.0)]);
        assert!(
            feeds_for_extents(&extents, &flat, &ProfileSettings::default())
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn bad_profiles_are_refused() {
        assert!(matches!(
            FeedProfile::new(vec![], vec![]),
            Err(ProfileError::Empty)
        ));
        assert!(matches!(
            FeedProfile::new(vec![0.0, 1.0], vec![1.0]),
            Err(ProfileError::Lengths { .. })
        ));
        assert!(matches!(
            FeedProfile::new(vec![0.0, 2.0, 1.0], vec![1.0; 3]),
            Err(ProfileError::Sample { index: 2, .. })
        ));
        assert!(matches!(
            FeedProfile::new(vec![0.0, 1.0], vec![1.0, f64::NAN]),
            Err(ProfileError::Sample { index: 1, .. })
        ));
        let bad = ProfileSettings {
            floor_mm_s: 20.0,
            ..ProfileSettings::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ProfileError::FloorAboveMax { .. })
        ));
    }
}
