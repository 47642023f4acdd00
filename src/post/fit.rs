//! F words for the controller that runs the program: per block, the highest feed at which the
//! controller's own motion through the block keeps the feed each point allows.
//!
//! # Rule
//!
//! A controller runs a block at its F word except where its planner slows down by itself (at
//! corners, on small arcs, before a stop it sees coming), so the speed it reaches at arc length
//! `s` of a pass is `v(s; F) ≤ F_b` for the block `b` that covers `s`. The feed a point allows,
//! `c(s)`, is F_max and, with a learned model, the highest feed at which the model's credible
//! bounds (mean + 3σ of contour error and torque, [`FeedCaps::from_model`]) hold there. A block
//! must keep `v(s; F) ≤ c(s)` over its extent. This module finds such F words:
//!
//! 1. **Safe start**: `F_b = min_{s ∈ b} c(s)` (clamped to [floor, F_max]): since `v ≤ F_b`,
//!    every point keeps its cap whatever the controller does.
//! 2. **Raise** (a fixed number of rounds, so the result is deterministic): plan the pass on
//!    the controller model; a block's new F is the least cap over the points where the
//!    controller actually runs at (nearly) its F, `min {c(s) : v(s) ≥ 0.98 F_b}`; points where
//!    it slows by itself (a corner dip the controller makes anyway) no longer hold the block
//!    down. A block whose raise broke a cap in the last plan goes back to its last safe F.
//! 3. **Verify** on the whole program's plan: any block whose motion exceeds a cap by more than
//!    [`FitSettings::tolerance`] goes back to its safe start. Lowering an F word only lowers
//!    speeds everywhere (junction limits and the look-ahead are monotone in the nominal
//!    speeds), so one reset makes the program safe.
//! 4. **Never slower**: when the fitted pass does not plan faster than the baseline (the
//!    original's feeds clamped to F_max), the pass keeps the baseline and says so.
//! 5. **Split** where one F cannot follow the caps: a block over twice
//!    [`FitSettings::split_mm`] long whose caps vary by more than
//!    [`FitSettings::split_ratio`] becomes exact sub-blocks ([`crate::post::split`]); the split
//!    program is kept where it plans faster and is proved to sweep the original's path.
//!
//! Without a model the caps are F_max alone; [`FitSettings::raise_feeds`] decides whether a
//! block may go above its own programmed feed (the CAM engineer chose that feed for the cut,
//! and nothing but the kinematic limits has been checked).
//!
//! # Units
//! mm for arc length, mm/s for caps and speeds, mm/min for F words.

use super::diff::{DiffSettings, compare_geometry};
use super::feeds::{FeedChange, RepostError, rewrite_feeds};
use super::fwords::REL_TOL;
use super::planner::{Plan, PlanError, PlannerSettings, plan};
use super::profile::{ProfileError, pass_extents};
use super::split::{SplitSettings, split_pass_blocks};
use crate::geom::passes::{Pass, PassSettings, analyze};
use crate::interp::{Segment, SegmentKind, Settings, interpret};
use crate::learn::Predictor;
use crate::syntax::{Program, parse};
use serde::Serialize;
use std::collections::HashMap;
use thiserror::Error;

/// What limits the feed at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Constraint {
    /// The machine's F_max.
    FeedMax,
    /// The learned contour-error bound.
    ContourError,
    /// The learned torque bound.
    Torque,
}

impl Constraint {
    pub fn name(self) -> &'static str {
        match self {
            Constraint::FeedMax => "F_max",
            Constraint::ContourError => "contour error",
            Constraint::Torque => "torque",
        }
    }
}

/// The feed each point of a pass allows: caps at points along it, the lower of the two
/// neighbours' between points (the cap planner's rule), the end points' beyond them.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedCaps {
    s_mm: Vec<f64>,
    cap_mm_s: Vec<f64>,
    binding: Vec<Constraint>,
}

/// Why F words could not be fitted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FitError {
    #[error("feed caps: {0}")]
    Caps(String),
    #[error("setting `{name}` must be a positive finite number, got {value}")]
    Setting { name: &'static str, value: f64 },
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error(transparent)]
    Repost(#[from] RepostError),
    #[error("internal check failed: {0}")]
    Verify(String),
}

impl FeedCaps {
    /// Caps from points: arc lengths (mm, non-decreasing), caps (mm/s, > 0) and what binds
    /// at each.
    pub fn new(
        s_mm: Vec<f64>,
        cap_mm_s: Vec<f64>,
        binding: Vec<Constraint>,
    ) -> Result<FeedCaps, FitError> {
        if s_mm.is_empty() || s_mm.len() != cap_mm_s.len() || s_mm.len() != binding.len() {
            return Err(FitError::Caps(format!(
                "{} points, {} caps and {} constraints",
                s_mm.len(),
                cap_mm_s.len(),
                binding.len()
            )));
        }
        if s_mm.iter().any(|s| !s.is_finite()) || s_mm.windows(2).any(|w| w[1] < w[0]) {
            return Err(FitError::Caps(
                "arc lengths must be finite and ascending".into(),
            ));
        }
        if let Some(c) = cap_mm_s.iter().find(|c| !(c.is_finite() && **c > 0.0)) {
            return Err(FitError::Caps(format!("a cap of {c} mm/s")));
        }
        Ok(FeedCaps {
            s_mm,
            cap_mm_s,
            binding,
        })
    }

    /// The caps a learned model sets on one pass: at each of its points the highest feed in
    /// (0, F_max] at which the contour-error bound stays within `e_max_um` and the torque bound
    /// within `t_max_nm`. Where no feed at or above `fallback_mm_s` (the conservative feed) is
    /// feasible, the cap is `fallback_mm_s`, as the optimizer's backup runs there.
    pub fn from_model(
        predictor: &dyn Predictor,
        e_max_um: f64,
        t_max_nm: f64,
        f_max_mm_s: f64,
        fallback_mm_s: f64,
    ) -> Result<FeedCaps, FitError> {
        let (caps, _) = crate::optim::caps::point_caps(
            predictor,
            e_max_um,
            t_max_nm,
            f_max_mm_s,
            fallback_mm_s,
        );
        let binding = caps
            .iter()
            .enumerate()
            .map(|(j, &c)| {
                if c >= f_max_mm_s * (1.0 - 1e-9) {
                    return Constraint::FeedMax;
                }
                // Just above the cap, whichever bound is over its limit by the larger share.
                let p = predictor.predict(j, c * 1.01);
                if p.contour_error_um.bound() / e_max_um >= p.torque_nm.bound() / t_max_nm {
                    Constraint::ContourError
                } else {
                    Constraint::Torque
                }
            })
            .collect();
        FeedCaps::new(predictor.points_s_mm().to_vec(), caps, binding)
    }

    /// [`FeedCaps::from_model`] under a machine's limits for a pass of `class`: its
    /// contour-error limit, the torque limit, F_max, and the conservative feed as the
    /// fallback.
    pub fn for_pass(
        predictor: &dyn Predictor,
        limits: &crate::limits::Limits,
        class: crate::geom::passes::PassClass,
    ) -> Result<FeedCaps, FitError> {
        FeedCaps::from_model(
            predictor,
            limits.contour_error_um(class),
            limits.torque_nm,
            limits.feed_mm_s,
            limits.feed_mm_s * limits.conservative_fraction,
        )
    }

    /// The cap at arc length `s`, mm/s, and what sets it.
    pub fn at(&self, s_mm: f64) -> (f64, Constraint) {
        let k = self.s_mm.partition_point(|&p| p <= s_mm);
        let pick = |i: usize| (self.cap_mm_s[i], self.binding[i]);
        match k {
            0 => pick(0),
            k if k >= self.s_mm.len() => pick(self.s_mm.len() - 1),
            k if self.cap_mm_s[k - 1] <= self.cap_mm_s[k] => pick(k - 1),
            k => pick(k),
        }
    }

    /// The least cap over `[s0, s1]`, mm/s.
    pub fn min_over(&self, s0_mm: f64, s1_mm: f64) -> f64 {
        self.caps_over(s0_mm, s1_mm).fold(f64::INFINITY, f64::min)
    }

    /// The highest cap of the points over `[s0, s1]` and the one before, mm/s.
    pub fn max_over(&self, s0_mm: f64, s1_mm: f64) -> f64 {
        self.caps_over(s0_mm, s1_mm).fold(0.0, f64::max)
    }

    fn caps_over(&self, s0_mm: f64, s1_mm: f64) -> impl Iterator<Item = f64> + '_ {
        let lo = self.s_mm.partition_point(|&p| p <= s0_mm).saturating_sub(1);
        let hi = self
            .s_mm
            .partition_point(|&p| p < s1_mm)
            .min(self.s_mm.len() - 1);
        self.cap_mm_s[lo..=hi.max(lo)].iter().copied()
    }
}

/// How F words are fitted, with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSettings {
    /// F_max, mm/s: no F word above it. Default 15 (the paper's Eq. 33).
    pub max_feed_mm_s: f64,
    /// The least feed ever written, mm/s. Default 0.5 (30 mm/min).
    pub floor_mm_s: f64,
    /// Without caps from a model, whether a block may go above its programmed feed (up to
    /// F_max). Default false: only the kinematic limits would have been checked.
    pub raise_feeds: bool,
    /// Raising rounds. Default 6.
    pub rounds: usize,
    /// Relative excess of a cap the verification tolerates. Default 1e-3.
    pub tolerance: f64,
    /// Spacing of the points where speeds are checked against caps, mm. Default 0.05.
    pub check_step_mm: f64,
    /// Split a block whose caps vary by more than this ratio (highest over lowest) into
    /// sub-blocks of [`FitSettings::split_mm`], so that its F can follow them; `None` never
    /// splits. Default 1.5. The split program is kept only where it plans faster.
    pub split_ratio: Option<f64>,
    /// Length of the sub-blocks of a split block, mm; only blocks over twice as long are
    /// split. Default 2.
    pub split_mm: f64,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            max_feed_mm_s: 15.0,
            floor_mm_s: 0.5,
            raise_feeds: false,
            rounds: 6,
            tolerance: 1e-3,
            check_step_mm: 0.05,
            split_ratio: Some(1.5),
            split_mm: 2.0,
        }
    }
}

impl FitSettings {
    pub fn validate(&self) -> Result<(), FitError> {
        for (name, value) in [
            ("max_feed_mm_s", self.max_feed_mm_s),
            ("floor_mm_s", self.floor_mm_s),
            ("tolerance", self.tolerance),
            ("check_step_mm", self.check_step_mm),
            ("split_mm", self.split_mm),
            ("split_ratio", self.split_ratio.unwrap_or(1.0)),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(FitError::Setting { name, value });
            }
        }
        Ok(())
    }
}

/// A point where the planned motion exceeds the feed a cap allows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CapExcess {
    pub pass: usize,
    /// 1-based source line of the block.
    pub line: u32,
    /// Arc length along the pass, mm.
    pub s_mm: f64,
    pub speed_mm_s: f64,
    pub cap_mm_s: f64,
    pub constraint: Constraint,
}

impl std::fmt::Display for CapExcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "pass {} line {}: the controller runs {:.2} mm/s at s = {:.2} mm where {} allows {:.2} mm/s",
            self.pass,
            self.line,
            self.speed_mm_s,
            self.s_mm,
            self.constraint.name(),
            self.cap_mm_s
        )
    }
}

/// The fitted F words of one pass and their planned times.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PassFit {
    pub pass: usize,
    /// F words in mm/min, by 0-based line index, for every block of the pass (changed or not).
    #[serde(skip)]
    pub feeds_mm_min: Vec<(usize, f64)>,
    /// The pass's planned time with the original feeds clamped to F_max, s.
    pub baseline_time_s: f64,
    /// The pass's planned time with the fitted feeds, s.
    pub fitted_time_s: f64,
    /// Whether the pass keeps the baseline feeds because the fit was not faster.
    pub kept_original: bool,
    /// Blocks the verification set back to their last feed within the caps.
    pub blocks_reset: usize,
    /// Why the pass keeps the program's feeds without a fit (e.g. a block it shares with a
    /// loop or subroutine that also runs elsewhere).
    pub reason: Option<String>,
}

/// One block of a pass as the fit sees it.
#[derive(Debug, Clone, Copy)]
struct FitBlock {
    line_index: usize,
    original_mm_s: f64,
    /// The last F a plan showed within every cap of the block.
    ok_mm_s: f64,
    feed_mm_s: f64,
}

/// The blocks of a pass with their safe starting feeds.
fn fit_blocks(
    segments: &[Segment],
    pass: &Pass,
    caps: Option<&FeedCaps>,
    settings: &FitSettings,
) -> Result<Vec<FitBlock>, FitError> {
    let f_max = settings.max_feed_mm_s;
    Ok(pass_extents(segments, pass)?
        .into_iter()
        .map(|e| {
            let original = e.feed_mm_min / 60.0;
            let safe = match caps {
                Some(c) => c.min_over(e.s0_mm, e.s1_mm),
                None if settings.raise_feeds => f_max,
                None => original,
            }
            .clamp(settings.floor_mm_s.min(f_max), f_max);
            FitBlock {
                line_index: e.line_index,
                original_mm_s: original.min(f_max),
                ok_mm_s: safe,
                feed_mm_s: safe,
            }
        })
        .collect())
}

/// `segments` with the feed of every feed move whose line has an entry in `feeds_mm_s` set
/// to it, and every other feed clamped to `f_max_mm_s`.
pub fn with_feeds(
    segments: &[Segment],
    feeds_mm_s: &HashMap<usize, f64>,
    f_max_mm_s: f64,
) -> Vec<Segment> {
    segments
        .iter()
        .map(|s| {
            let mut s = s.clone();
            if s.kind != SegmentKind::Rapid
                && let Some(f) = s.feed_mm_min
            {
                s.feed_mm_min = Some(match feeds_mm_s.get(&(s.line_index as usize)) {
                    Some(v) => v * 60.0,
                    None => f.min(f_max_mm_s * 60.0),
                });
            }
            s
        })
        .collect()
}

/// A point of a pass where the planned speed is checked.
#[derive(Debug, Clone, Copy)]
struct Sample {
    /// Arc length along the pass, mm.
    s_mm: f64,
    speed_mm_s: f64,
    /// Index into the pass's [`FitBlock`]s, and the segment's 1-based source line.
    block: usize,
    line: u32,
}

/// Samples of the planned speed over a pass, every `step_mm` at most. `plan` covers
/// `segments[offset..]`.
fn speeds_along(
    plan: &Plan,
    segments: &[Segment],
    pass: &Pass,
    offset: usize,
    blocks: &[FitBlock],
    step_mm: f64,
) -> Vec<Sample> {
    let by_line: HashMap<usize, usize> = blocks
        .iter()
        .enumerate()
        .map(|(k, b)| (b.line_index, k))
        .collect();
    let mut out = Vec::new();
    let mut s = 0.0;
    for i in pass.segments.clone() {
        let seg = &segments[i];
        let len = seg.length_mm();
        if seg.kind != SegmentKind::Rapid
            && let Some(&block) = by_line.get(&(seg.line_index as usize))
        {
            let n = ((len / step_mm).ceil() as usize).max(1);
            for q in 0..=n {
                let u = len * q as f64 / n as f64;
                out.push(Sample {
                    s_mm: s + u,
                    speed_mm_s: plan.speed_at(i - offset, u),
                    block,
                    line: seg.line(),
                });
            }
        }
        s += len;
    }
    out
}

/// The pass's segments with the blocks' feeds as `pick` gives them (mm/s), planned alone
/// from rest to rest, and the plan's samples.
fn plan_pass(
    segments: &[Segment],
    pass: &Pass,
    blocks: &[FitBlock],
    planner: &PlannerSettings,
    settings: &FitSettings,
    pick: impl Fn(&FitBlock) -> f64,
) -> Result<(Plan, Vec<Sample>), FitError> {
    let feeds = blocks.iter().map(|b| (b.line_index, pick(b))).collect();
    let segs = with_feeds(&segments[pass.segments.clone()], &feeds, f64::INFINITY);
    let p = plan(&segs, planner)?;
    let start = pass.segments.start;
    let samples = speeds_along(&p, segments, pass, start, blocks, settings.check_step_mm);
    Ok((p, samples))
}

/// One raising round on the samples of the current feeds' plan: a block over a cap goes back
/// to its last feed within the caps; one within them is raised, assuming (conservatively,
/// since corner dips and ramps do not grow with F) that its speeds scale with its F.
fn raise_round(
    blocks: &mut [FitBlock],
    samples: &[Sample],
    caps: &FeedCaps,
    settings: &FitSettings,
) {
    let mut over = vec![false; blocks.len()];
    let mut top = vec![f64::INFINITY; blocks.len()];
    for x in samples {
        let (cap, _) = caps.at(x.s_mm);
        let b = &blocks[x.block];
        if x.speed_mm_s > cap * (1.0 + settings.tolerance) {
            over[x.block] = true;
        }
        if x.speed_mm_s > 1e-9 {
            top[x.block] = top[x.block].min(cap * b.feed_mm_s / x.speed_mm_s);
        }
    }
    for (k, b) in blocks.iter_mut().enumerate() {
        if over[k] {
            b.feed_mm_s = b.ok_mm_s;
        } else {
            b.ok_mm_s = b.feed_mm_s;
            b.feed_mm_s = top[k].max(b.feed_mm_s).min(settings.max_feed_mm_s);
        }
    }
}

/// Fits the F words of one pass (see the module docs). `segments` is the whole program's
/// interpretation; `caps`, when given, are along `pass`'s path.
pub fn fit_pass(
    segments: &[Segment],
    pass: &Pass,
    caps: Option<&FeedCaps>,
    planner: &PlannerSettings,
    settings: &FitSettings,
) -> Result<PassFit, FitError> {
    settings.validate()?;
    let mut blocks = match fit_blocks(segments, pass, caps, settings) {
        Ok(b) => b,
        Err(FitError::Profile(e @ ProfileError::SharedBlock { .. })) => {
            return Ok(PassFit {
                pass: pass.id,
                feeds_mm_min: Vec::new(),
                baseline_time_s: 0.0,
                fitted_time_s: 0.0,
                kept_original: true,
                blocks_reset: 0,
                reason: Some(e.to_string()),
            });
        }
        Err(e) => return Err(e),
    };
    let mut blocks_reset = 0;
    if let Some(caps) = caps {
        for _ in 0..settings.rounds {
            let (_, samples) =
                plan_pass(segments, pass, &blocks, planner, settings, |b| b.feed_mm_s)?;
            raise_round(&mut blocks, &samples, caps, settings);
        }
        // The last raise is unverified: what it broke goes back to its last feed within the
        // caps. Lowering only lowers speeds, so what was within stays within.
        let (_, samples) = plan_pass(segments, pass, &blocks, planner, settings, |b| b.feed_mm_s)?;
        let mut reset = vec![false; blocks.len()];
        for x in &samples {
            if x.speed_mm_s > caps.at(x.s_mm).0 * (1.0 + settings.tolerance) {
                reset[x.block] = true;
            }
        }
        for (b, r) in blocks.iter_mut().zip(reset) {
            if r {
                b.feed_mm_s = b.ok_mm_s;
                blocks_reset += 1;
            }
        }
    }
    let (baseline, _) = plan_pass(segments, pass, &blocks, planner, settings, |b| {
        b.original_mm_s
    })?;
    let (fitted, _) = plan_pass(segments, pass, &blocks, planner, settings, |b| b.feed_mm_s)?;
    let kept_original = fitted.total_s >= baseline.total_s;
    if kept_original {
        for b in &mut blocks {
            b.feed_mm_s = b.original_mm_s;
        }
    }
    Ok(PassFit {
        pass: pass.id,
        feeds_mm_min: blocks
            .iter()
            .map(|b| (b.line_index, b.feed_mm_s * 60.0))
            .collect(),
        baseline_time_s: baseline.total_s,
        fitted_time_s: fitted.total_s.min(baseline.total_s),
        kept_original,
        blocks_reset,
        reason: None,
    })
}

/// Checks the planned motion of a whole program against each pass's caps and F_max: the first
/// point of each block where the controller's speed exceeds a cap by more than the tolerance.
pub fn excesses(
    plan: &Plan,
    segments: &[Segment],
    passes: &[(&Pass, Option<&FeedCaps>)],
    settings: &FitSettings,
) -> Result<Vec<CapExcess>, FitError> {
    let f_max = settings.max_feed_mm_s;
    let mut out = Vec::new();
    for &(pass, caps) in passes {
        let blocks = match fit_blocks(segments, pass, caps, settings) {
            Ok(b) => b,
            Err(FitError::Profile(ProfileError::SharedBlock { .. })) => continue,
            Err(e) => return Err(e),
        };
        let samples = speeds_along(plan, segments, pass, 0, &blocks, settings.check_step_mm);
        let mut last_block = None;
        for x in samples {
            let (cap, constraint) = match caps.map(|c| c.at(x.s_mm)) {
                Some((c, what)) if c < f_max => (c, what),
                _ => (f_max, Constraint::FeedMax),
            };
            if x.speed_mm_s > cap * (1.0 + settings.tolerance) && last_block != Some(x.block) {
                last_block = Some(x.block);
                out.push(CapExcess {
                    pass: pass.id,
                    line: x.line,
                    s_mm: x.s_mm,
                    speed_mm_s: x.speed_mm_s,
                    cap_mm_s: cap,
                    constraint,
                });
            }
        }
    }
    Ok(out)
}

/// The feed changes of fitted passes: only the blocks whose F word changes.
pub fn changes_of(fits: &[PassFit], segments: &[Segment]) -> Vec<FeedChange> {
    let mut current = HashMap::new();
    for s in segments {
        if let Some(f) = s.feed_mm_min
            && s.kind != SegmentKind::Rapid
        {
            current.entry(s.line_index as usize).or_insert(f);
        }
    }
    let mut out: Vec<FeedChange> = fits
        .iter()
        .flat_map(|f| f.feeds_mm_min.iter())
        .filter(|(line, f)| {
            current
                .get(line)
                .is_none_or(|old: &f64| (f - old).abs() > REL_TOL * old)
        })
        .map(|&(line_index, feed_mm_min)| FeedChange {
            line_index,
            feed_mm_min,
        })
        .collect();
    out.sort_by_key(|c| c.line_index);
    out.dedup_by_key(|c| c.line_index);
    out
}

/// A program whose passes got F words for the controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgramFit {
    /// The re-posted program text: only F words changed.
    pub text: Vec<u8>,
    /// Per pass, with the times of the whole program's plans (the pass in its context).
    pub passes: Vec<PassFit>,
    /// Blocks outside the fitted passes whose feed was above F_max, clamped to it.
    pub clamped_blocks: usize,
    /// The planned time of the whole program: the original with its feeds clamped to F_max,
    /// and the re-posted one, s.
    pub baseline_total_s: f64,
    pub reposted_total_s: f64,
    /// Where the re-posted program's planned motion exceeds a cap.
    pub excesses: Vec<CapExcess>,
    /// Blocks split so their F can follow the caps, and the sub-blocks they became.
    pub blocks_split: usize,
    pub sub_blocks: usize,
}

/// Fits the F words of `passes` (each with its caps, or none for the kinematic limits alone)
/// and re-posts the program; every other feed above F_max is clamped to it. The result is
/// planned whole on the controller model: a pass that plans slower there than in the
/// baseline keeps the baseline's feeds, and the points over a cap are listed. With caps,
/// blocks whose caps vary by more than [`FitSettings::split_ratio`] are split first; the split
/// program is returned only when it plans faster, and only once it is proved to sweep the
/// original's path.
pub fn fit_program(
    program: &Program,
    settings: &Settings,
    segments: &[Segment],
    passes: &[(&Pass, Option<&FeedCaps>)],
    planner: &PlannerSettings,
    fit: &FitSettings,
) -> Result<ProgramFit, FitError> {
    fit.validate()?;
    let baseline = Baseline {
        plan: plan(
            &with_feeds(segments, &HashMap::new(), fit.max_feed_mm_s),
            planner,
        )?,
        ranges: passes.iter().map(|(p, _)| p.segments.clone()).collect(),
    };
    let whole = fit_core(program, settings, segments, passes, planner, fit, &baseline)?;
    let Some(split) = split_for_caps(program, settings, segments, passes, fit)? else {
        return Ok(whole);
    };
    let split_passes: Vec<(&Pass, Option<&FeedCaps>)> = split
        .analysis
        .passes
        .iter()
        .zip(passes)
        .map(|(p, &(_, caps))| (p, caps))
        .collect();
    let core = fit_core(
        &split.program,
        settings,
        &split.segments,
        &split_passes,
        planner,
        fit,
        &baseline,
    );
    let Ok(mut parted) = core else {
        return Ok(whole);
    };
    // The split program is held to the original's swept path.
    let after = interpret(&parse(&parted.text), settings);
    compare_geometry(segments, &after.segments, &DiffSettings::default())
        .map_err(|e| FitError::Verify(e.to_string()))?;
    parted.blocks_split = split.blocks_split;
    parted.sub_blocks = split.sub_blocks;
    let better = parted.reposted_total_s < whole.reposted_total_s
        && parted.excesses.len() <= whole.excesses.len();
    Ok(if better { parted } else { whole })
}

/// The original program, feeds clamped to F_max, as the controller plans it, and the segment
/// ranges of its passes: what every re-posted pass is timed against.
struct Baseline {
    plan: Plan,
    ranges: Vec<std::ops::Range<usize>>,
}

/// A program with the blocks split whose caps vary too much, read back and analysed.
struct Split {
    program: Program,
    segments: Vec<Segment>,
    analysis: crate::geom::passes::Analysis,
    blocks_split: usize,
    sub_blocks: usize,
}

/// Splits the blocks of `passes` whose caps vary by more than the split ratio; `None` when
/// there are none, or when the split program does not read back into the same passes.
fn split_for_caps(
    program: &Program,
    settings: &Settings,
    segments: &[Segment],
    passes: &[(&Pass, Option<&FeedCaps>)],
    fit: &FitSettings,
) -> Result<Option<Split>, FitError> {
    let Some(ratio) = fit.split_ratio else {
        return Ok(None);
    };
    let mut chosen = Vec::new();
    for &(pass, caps) in passes {
        let (Some(caps), Ok(extents)) = (caps, pass_extents(segments, pass)) else {
            continue;
        };
        chosen.extend(extents.into_iter().filter(|e| {
            e.s1_mm - e.s0_mm > 2.0 * fit.split_mm
                && caps.max_over(e.s0_mm, e.s1_mm) > ratio * caps.min_over(e.s0_mm, e.s1_mm)
        }));
    }
    if chosen.is_empty() {
        return Ok(None);
    }
    let split = SplitSettings {
        max_block_mm: fit.split_mm,
    };
    let s = split_pass_blocks(program, settings, segments, &chosen, &split)
        .map_err(|e| FitError::Verify(e.to_string()))?;
    if s.blocks_split == 0 {
        return Ok(None);
    }
    let new = parse(&s.text);
    let interp = interpret(&new, settings);
    let Ok(analysis) = analyze(&interp.segments, &PassSettings::default()) else {
        return Ok(None);
    };
    let same = analysis.passes.len() >= passes.len()
        && passes.iter().all(|(p, _)| {
            analysis.passes.get(p.id).is_some_and(|q| {
                (q.path.length() - p.path.length()).abs() < 1e-6 && (q.z_mm - p.z_mm).abs() < 1e-9
            })
        });
    if interp.has_errors() || !same {
        return Ok(None);
    }
    let mut analysis = analysis;
    // Keep the passes in the order the caller gave them.
    analysis.passes = passes
        .iter()
        .filter_map(|(p, _)| analysis.passes.get(p.id).cloned())
        .collect();
    Ok(Some(Split {
        program: new,
        segments: interp.segments,
        analysis,
        blocks_split: s.blocks_split,
        sub_blocks: s.sub_blocks,
    }))
}

/// [`fit_program`] on one program, without splitting: passes timed against `baseline`.
#[allow(clippy::too_many_arguments)]
fn fit_core(
    program: &Program,
    settings: &Settings,
    segments: &[Segment],
    passes: &[(&Pass, Option<&FeedCaps>)],
    planner: &PlannerSettings,
    fit: &FitSettings,
    baseline: &Baseline,
) -> Result<ProgramFit, FitError> {
    let mut fits = passes
        .iter()
        .map(|&(pass, caps)| fit_pass(segments, pass, caps, planner, fit))
        .collect::<Result<Vec<_>, _>>()?;
    for _ in 0..2 {
        let (text, clamped_blocks) = match repost_text(program, settings, segments, &fits, fit) {
            Err(FitError::Repost(_)) => {
                drop_unwritable(program, settings, segments, &mut fits, fit);
                repost_text(program, settings, segments, &fits, fit)?
            }
            written => written?,
        };
        let after = interpret(&parse(&text), settings);
        if after.segments.len() != segments.len() {
            return Err(FitError::Verify(format!(
                "the re-posted program has {} segments, the original {}",
                after.segments.len(),
                segments.len()
            )));
        }
        let reposted = plan(&after.segments, planner)?;
        let mut slower = false;
        for ((f, &(pass, _)), range) in fits.iter_mut().zip(passes).zip(&baseline.ranges) {
            f.baseline_time_s = baseline.plan.time_of(range.clone());
            f.fitted_time_s = reposted.time_of(pass.segments.clone());
            if f.fitted_time_s > f.baseline_time_s && !f.kept_original {
                keep_baseline(f, segments, pass, fit)?;
                slower = true;
            }
        }
        if !slower {
            let excesses = excesses(&reposted, &after.segments, passes, fit)?;
            return Ok(ProgramFit {
                text,
                passes: fits,
                clamped_blocks,
                baseline_total_s: baseline.plan.total_s,
                reposted_total_s: reposted.total_s,
                excesses,
                blocks_split: 0,
                sub_blocks: 0,
            });
        }
    }
    Err(FitError::Verify(
        "passes kept their baseline feeds and still planned slower".into(),
    ))
}

/// For fitted feeds that cannot all be written (a pass whose F words the blocks after it, run
/// from a loop or subroutine at other feeds, cannot restore): the passes that cannot be
/// written alone keep the program's feeds, with the writer's reason.
fn drop_unwritable(
    program: &Program,
    settings: &Settings,
    segments: &[Segment],
    fits: &mut [PassFit],
    fit: &FitSettings,
) {
    for f in fits.iter_mut() {
        let alone = std::slice::from_ref(&*f);
        if let Err(FitError::Repost(e)) = repost_text(program, settings, segments, alone, fit) {
            f.feeds_mm_min.clear();
            f.kept_original = true;
            f.reason = Some(e.to_string());
        }
    }
}

/// Sets a pass back to the baseline feeds (the original's, clamped to F_max).
fn keep_baseline(
    f: &mut PassFit,
    segments: &[Segment],
    pass: &Pass,
    fit: &FitSettings,
) -> Result<(), FitError> {
    let blocks = fit_blocks(segments, pass, None, fit).unwrap_or_default();
    f.feeds_mm_min = blocks
        .iter()
        .map(|b| (b.line_index, b.original_mm_s * 60.0))
        .collect();
    f.kept_original = true;
    Ok(())
}

/// The program text with the fitted feeds, and every other feed over F_max clamped; the
/// number of blocks so clamped.
fn repost_text(
    program: &Program,
    settings: &Settings,
    segments: &[Segment],
    fits: &[PassFit],
    fit: &FitSettings,
) -> Result<(Vec<u8>, usize), FitError> {
    let mut changes = changes_of(fits, segments);
    let fitted: std::collections::HashSet<usize> = fits
        .iter()
        .flat_map(|f| f.feeds_mm_min.iter().map(|&(line, _)| line))
        .collect();
    let f_max_mm_min = fit.max_feed_mm_s * 60.0;
    // The feeds each line runs at; a line that runs at several (a loop or subroutine under
    // different modal feeds) cannot take one F word and is left alone.
    let mut runs_at: HashMap<usize, Vec<f64>> = HashMap::new();
    for s in segments.iter().filter(|s| s.kind != SegmentKind::Rapid) {
        if let Some(f) = s.feed_mm_min {
            runs_at.entry(s.line_index as usize).or_default().push(f);
        }
    }
    let mut clamped: Vec<FeedChange> = runs_at
        .into_iter()
        .filter(|(line, _)| !fitted.contains(line))
        .filter(|(_, feeds)| {
            feeds
                .iter()
                .all(|f| (f - feeds[0]).abs() <= REL_TOL * feeds[0])
                && feeds[0] > f_max_mm_min * (1.0 + REL_TOL)
        })
        .map(|(line_index, _)| FeedChange {
            line_index,
            feed_mm_min: f_max_mm_min,
        })
        .collect();
    clamped.sort_by_key(|c| c.line_index);
    let n = clamped.len();
    changes.extend(clamped);
    changes.sort_by_key(|c| c.line_index);
    Ok((rewrite_feeds(program, settings, &changes)?, n))
}
