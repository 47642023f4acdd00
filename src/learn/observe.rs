//! From a log of one pass to training rows: locate each sample on the pass, compute contour
//! error and feed, and aggregate the samples into the augmented training points (Eq. 12).
//!
//! # Locating
//!
//! Each sample's arc length s on the pass is that of the point of the pass closest to the
//! reference position (the measured one when the log has no reference). On a closed pass the
//! closest point is ambiguous at the seam (s ≈ 0 and s ≈ L are one place), so s is unwrapped
//! along the log: each sample takes the s + kL nearest to the previous sample's. Samples
//! farther than [`LocateSettings::on_pass_tol_mm`] from the pass (lead-in and lead-out moves,
//! plunges) and samples after one full turn are dropped.
//!
//! # Contour error and feed
//!
//! Contour error is the distance from the measured position to the pass (closest point), in
//! µm — the distance to the path, not to the time-reference (METHOD.md). The feed is
//! |P(t+w) − P(t−w)| / 2w by central differences over the reference positions (w = 1 sample;
//! 10 samples over measured positions, whose encoder quantization would otherwise dominate),
//! within stretches of the log without a time gap.
//!
//! # Training targets (decision)
//!
//! The A = 501 augmented points are uniform in s* along the innermost contour; each sample is
//! given to the augmented point nearest in s*, so point k collects the samples in a window
//! of width L*/(A−1) around it. Its target is the **mean** over the window of the contour
//! error and of the torque, and its feed feature the mean feed there. The paper's model is of
//! the value *at* s_j (Eq. 3–4, features evaluated at s_j); the window mean is the noise-
//! reduced estimate of that value, while the window maximum would be biased upward by the
//! measurement noise (the maximum of ~20–50 noisy samples) and would mix in the neighbours'
//! geometry, which the paper names as a cause of poorly learned peaks (Sec. 4.3).
//! [`Aggregate::Max`] is available for a more conservative reading.

use super::log::{Dropped, Log, LogSample, dropped_summary, tally};
use super::{LearnError, LearnSettings};
use crate::geom::features::FeatureModel;
use crate::geom::matching::{self, MatchTable, N_SAMPLES, Row};
use crate::geom::passes::{Analysis, Pass};
use crate::geom::path::{Path, dist};
use serde::{Deserialize, Serialize};

/// How the samples of one augmented point's window become its target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Aggregate {
    #[default]
    Mean,
    Max,
}

/// How logs are located on a pass, with defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocateSettings {
    /// Largest distance from a sample's (reference) position to the pass for it to count as on
    /// the pass, mm. Default 0.1.
    pub on_pass_tol_mm: f64,
    /// Largest difference between the log's median Z and the pass's Z, mm. Default 0.05.
    pub z_tol_mm: f64,
    /// Smallest share of the samples on the pass for the log to be taken as this pass's.
    /// Default 0.5.
    pub min_on_pass: f64,
    /// A time step longer than this many times the median step is a gap. Default 3.
    pub gap_factor: f64,
    /// Targets from the window mean or maximum. Default mean.
    pub aggregate: Aggregate,
}

impl Default for LocateSettings {
    fn default() -> Self {
        LocateSettings {
            on_pass_tol_mm: 0.1,
            z_tol_mm: 0.05,
            min_on_pass: 0.5,
            gap_factor: 3.0,
            aggregate: Aggregate::Mean,
        }
    }
}

/// The geometry learning needs: passes, matching tables and features, and the part's
/// fingerprint.
#[derive(Debug, Clone)]
pub struct Geometry<'a> {
    pub analysis: &'a Analysis,
    pub tables: Vec<MatchTable>,
    pub features: FeatureModel,
    pub tool_diameter_mm: f64,
    fingerprint: String,
}

impl<'a> Geometry<'a> {
    /// Builds the matching tables (N = 101) and the feature model.
    pub fn new(
        analysis: &'a Analysis,
        settings: &crate::geom::features::FeatureSettings,
        tool_diameter_mm: f64,
    ) -> Result<Geometry<'a>, LearnError> {
        let tables = matching::tables(analysis, N_SAMPLES).map_err(LearnError::Matching)?;
        let features = FeatureModel::new(analysis, settings, tool_diameter_mm)
            .map_err(LearnError::Features)?;
        Ok(Geometry {
            analysis,
            tables,
            features,
            tool_diameter_mm,
            fingerprint: fingerprint(analysis),
        })
    }

    /// A hash of the passes' geometry (levels, Z, closedness, lengths and 64 points per pass
    /// to the micrometre): a model store carries it so it is never applied to another part.
    pub fn fingerprint(&self) -> &str {
        &self.fingerprint
    }

    /// The matching table holding `pass` and its row.
    pub fn table_of(&self, pass: usize) -> Option<(usize, &MatchTable, &Row)> {
        self.tables
            .iter()
            .enumerate()
            .find_map(|(i, t)| t.row(pass).map(|r| (i, t, r)))
    }

    pub(crate) fn pass_checked(&self, pass: usize) -> Result<(), LearnError> {
        if pass >= self.analysis.passes.len() {
            return Err(LearnError::NoSuchPass {
                pass,
                passes: self.analysis.passes.len(),
            });
        }
        if self.table_of(pass).is_none() {
            return Err(LearnError::NotMatched { pass });
        }
        Ok(())
    }
}

/// FNV-1a, 64 bits: stable across Rust releases and machines, unlike `DefaultHasher`.
fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

fn fingerprint(an: &Analysis) -> String {
    let mut h = 0xcbf2_9ce4_8422_2325_u64;
    let um = |v: f64| ((v * 1000.0).round() as i64).to_le_bytes();
    fnv(&mut h, &(an.passes.len() as u64).to_le_bytes());
    for p in &an.passes {
        fnv(&mut h, &(p.level as u64).to_le_bytes());
        fnv(&mut h, &[u8::from(p.closed)]);
        fnv(&mut h, &um(p.z_mm));
        fnv(&mut h, &um(p.path.length()));
        for q in p.path.sample(64) {
            fnv(&mut h, &um(q[0]));
            fnv(&mut h, &um(q[1]));
        }
    }
    format!("fnv1a64:{h:016x}")
}

/// The geometric features of a training row or prediction point (all but the feed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeomFeatures {
    pub dx_ds: f64,
    pub dy_ds: f64,
    pub curvature_per_mm: f64,
    pub radial_depth_mm: f64,
    pub engagement_rad: f64,
}

impl GeomFeatures {
    /// The features of `pass` at `s_mm`. A feature the geometry cannot give (non-finite, e.g.
    /// a radial depth with no material boundary) is 0: it then carries no information, and
    /// the store stays valid JSON.
    pub fn at(geom: &Geometry, pass: usize, s_mm: f64) -> GeomFeatures {
        let f = geom.features.at(geom.analysis, pass, s_mm);
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        GeomFeatures {
            dx_ds: finite(f.dx_ds),
            dy_ds: finite(f.dy_ds),
            curvature_per_mm: finite(f.curvature_per_mm),
            radial_depth_mm: finite(f.radial_depth_mm),
            engagement_rad: finite(f.engagement_rad),
        }
    }
}

/// One augmented training point of one logged pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainingRow {
    /// Arc length on the logged pass, mm.
    pub s_mm: f64,
    /// Mean feed of the window, mm/s.
    pub feed_mm_s: f64,
    pub contour_error_um: f64,
    /// None when no sample of the window had a torque.
    pub torque_nm: Option<f64>,
    /// Samples in the window.
    pub samples: usize,
    pub geom: GeomFeatures,
}

/// What happened to a log on its way to training rows.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LogReport {
    pub rows_read: usize,
    pub samples_used: usize,
    pub dropped: Vec<Dropped>,
    /// Time gaps found.
    pub gaps: usize,
    /// The stretch of the pass the log covers, mm.
    pub s_first_mm: f64,
    pub s_last_mm: f64,
    pub pass_length_mm: f64,
    /// Share of the augmented points that got a sample.
    pub coverage: f64,
    pub notes: Vec<String>,
}

impl std::fmt::Display for LogReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} rows used, {} gap{}, covers s = {:.2}..{:.2} of {:.2} mm ({:.1} % of the training points)",
            self.samples_used,
            self.rows_read,
            self.gaps,
            if self.gaps == 1 { "" } else { "s" },
            self.s_first_mm,
            self.s_last_mm,
            self.pass_length_mm,
            100.0 * self.coverage
        )?;
        if !self.dropped.is_empty() {
            write!(f, "; dropped: {}", dropped_summary(&self.dropped))?;
        }
        for n in &self.notes {
            write!(f, "; {n}")?;
        }
        Ok(())
    }
}

/// A log located on its pass and reduced to training rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub pass: usize,
    /// One per augmented point (A = 501), in s* order; None where the log has no sample.
    pub rows: Vec<Option<TrainingRow>>,
    pub report: LogReport,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// The position a sample is located by.
fn locator(s: &LogSample) -> [f64; 2] {
    s.ref_xy_mm.unwrap_or(s.xy_mm)
}

/// Feed at every sample, mm/s, by central differences within gap-free stretches.
fn feeds(samples: &[LogSample], half: usize, gap_factor: f64) -> (Vec<Option<f64>>, usize) {
    let n = samples.len();
    let steps: Vec<f64> = samples.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
    let dt = median(steps.clone()).unwrap_or(0.0);
    let mut out = vec![None; n];
    let mut gaps = 0;
    let mut start = 0;
    for i in 0..=n {
        let cut = i == n || (i > 0 && dt > 0.0 && steps[i - 1] > gap_factor * dt);
        if !cut {
            continue;
        }
        if i > start {
            if i < n {
                gaps += 1;
            }
            let (a, b) = (start, i - 1);
            for (k, slot) in out.iter_mut().enumerate().take(b + 1).skip(a) {
                let (lo, hi) = (k.saturating_sub(half).max(a), (k + half).min(b));
                if hi > lo {
                    let d = dist(locator(&samples[hi]), locator(&samples[lo]));
                    let t = samples[hi].t_s - samples[lo].t_s;
                    if t > 0.0 {
                        *slot = Some(d / t);
                    }
                }
            }
        }
        start = i;
    }
    (out, gaps)
}

/// Median distance of a subsample of the log to a path, mm.
fn median_distance(samples: &[LogSample], path: &Path) -> f64 {
    let step = (samples.len() / 200).max(1);
    median(
        samples
            .iter()
            .step_by(step)
            .map(|s| path.closest(locator(s)).0)
            .collect(),
    )
    .unwrap_or(f64::INFINITY)
}

impl Observation {
    /// Locates `log` on pass `pass` and reduces it to training rows.
    pub fn new(
        geom: &Geometry,
        pass: usize,
        log: &Log,
        settings: &LearnSettings,
    ) -> Result<Observation, LearnError> {
        settings.validate()?;
        geom.pass_checked(pass)?;
        let ls = &settings.locate;
        let p = &geom.analysis.passes[pass];
        let (_, table, row) = geom.table_of(pass).ok_or(LearnError::NotMatched { pass })?;
        let mut report = LogReport {
            rows_read: log.rows_read,
            dropped: log.dropped.clone(),
            pass_length_mm: p.path.length(),
            ..LogReport::default()
        };
        if !log.has_reference {
            report
                .notes
                .push("no reference columns: samples located by measured positions".into());
        }
        let (located, on) = locate(log, p, ls, &mut report);
        let located = keep_at_depth(geom.analysis, log, p, ls, located, &mut report)?;
        if !log.has_torque {
            report
                .notes
                .push("no torque column: the torque models learn nothing from this log".into());
        }
        check_on_pass(geom.analysis, log, p, ls, on)?;
        let kept = unwrap_one_turn(log, p, ls, located, &mut report);
        let half = if log.has_reference { 1 } else { 10 };
        let (feed, gaps) = feeds(&log.samples, half, ls.gap_factor);
        report.gaps = gaps;
        let windows = Windows {
            na: settings.augmented_points,
            s_star: &table.s_star_mm,
            row,
            max: ls.aggregate == Aggregate::Max,
        };
        let (acc, first, last) = windows.accumulate(log, p, &kept, &feed, &mut report);
        if report.samples_used == 0 {
            return Err(LearnError::NoData {
                pass,
                why: dropped_summary(&report.dropped),
            });
        }
        let rows = windows.rows(geom, pass, &acc);
        let have = rows.iter().filter(|r| r.is_some()).count();
        let na = windows.na;
        report.coverage = have as f64 / na as f64;
        report.s_first_mm = if p.closed { first.max(0.0) } else { first };
        report.s_last_mm = last.min(p.path.length());
        if report.coverage < 0.98 {
            report.notes.push(format!(
                "{} of {na} training points have no sample (the log ends early or has gaps)",
                na - have
            ));
        }
        Ok(Observation { pass, rows, report })
    }
}

/// The samples within the on-pass tolerance of the pass in XY, with their s (mm), and how
/// many there were; the others are tallied as dropped.
fn locate(
    log: &Log,
    p: &Pass,
    ls: &LocateSettings,
    report: &mut LogReport,
) -> (Vec<(usize, f64)>, usize) {
    let mut located: Vec<(usize, f64)> = Vec::with_capacity(log.samples.len());
    let mut on = 0usize;
    for (i, s) in log.samples.iter().enumerate() {
        let (d, sp) = p.path.closest(locator(s));
        if d <= ls.on_pass_tol_mm {
            on += 1;
            located.push((i, sp));
        } else {
            tally(
                &mut report.dropped,
                "off the pass (lead-in, lead-out or plunge)",
                s.line,
            );
        }
    }
    (located, on)
}

/// Z: a pass of another level has the same XY path, so only Z tells it apart. Most of the
/// samples on the path in XY must be at the pass's Z (else the log is of another pass); the
/// others (a plunge or a retract over the path) are dropped.
fn keep_at_depth(
    an: &Analysis,
    log: &Log,
    p: &Pass,
    ls: &LocateSettings,
    mut located: Vec<(usize, f64)>,
    report: &mut LogReport,
) -> Result<Vec<(usize, f64)>, LearnError> {
    let z_of = |i: usize| log.samples[i].ref_z_mm.or(log.samples[i].z_mm);
    let zs: Vec<f64> = located.iter().filter_map(|&(i, _)| z_of(i)).collect();
    if zs.is_empty() {
        report
            .notes
            .push("no z column: the level of the log cannot be checked".into());
        return Ok(located);
    }
    let at_depth = zs
        .iter()
        .filter(|z| (*z - p.z_mm).abs() <= ls.z_tol_mm)
        .count();
    if at_depth * 2 < zs.len() {
        let zm = median(zs).unwrap_or(f64::NAN);
        let other = an
            .levels
            .iter()
            .position(|lv| (lv.z_mm - zm).abs() <= ls.z_tol_mm);
        return Err(LearnError::WrongPass {
            pass: p.id,
            message: format!(
                "the log is at Z = {zm:.3} mm but pass {} is at Z = {:.3} mm{}",
                p.id,
                p.z_mm,
                match other {
                    Some(lv) => format!(" (Z = {zm:.3} is level {lv})"),
                    None => String::new(),
                }
            ),
        });
    }
    located.retain(|&(i, _)| {
        let keep = z_of(i).is_none_or(|z| (z - p.z_mm).abs() <= ls.z_tol_mm);
        if !keep {
            tally(
                &mut report.dropped,
                "not at the pass's Z (plunge or retract)",
                log.samples[i].line,
            );
        }
        keep
    });
    Ok(located)
}

/// A log of which too few samples lie on the pass is of another pass (named when one of the
/// level fits) or of another part.
fn check_on_pass(
    an: &Analysis,
    log: &Log,
    p: &Pass,
    ls: &LocateSettings,
    on: usize,
) -> Result<(), LearnError> {
    if (on as f64) >= ls.min_on_pass * log.samples.len() as f64 {
        return Ok(());
    }
    let pass = p.id;
    let own = median_distance(&log.samples, &p.path);
    let best = an
        .passes
        .iter()
        .filter(|q| q.id != pass && (q.z_mm - p.z_mm).abs() <= ls.z_tol_mm)
        .map(|q| (q.id, median_distance(&log.samples, &q.path)))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let hint = match best {
        Some((id, d)) if d <= ls.on_pass_tol_mm => {
            format!("; it follows pass {id} (median distance {d:.4} mm)")
        }
        _ => "; it follows no pass of this level (a log of another part?)".into(),
    };
    Err(LearnError::WrongPass {
        pass,
        message: format!(
            "only {:.0} % of the log's samples lie within {} mm of pass {pass} (median distance {own:.3} mm){hint}",
            100.0 * on as f64 / log.samples.len().max(1) as f64,
            ls.on_pass_tol_mm
        ),
    })
}

/// On a closed pass, s unwrapped along the log (a start at the seam reads as s ≈ L: that is
/// s ≈ 0); what follows the first full turn is dropped. An open pass keeps its s.
fn unwrap_one_turn(
    log: &Log,
    p: &Pass,
    ls: &LocateSettings,
    located: Vec<(usize, f64)>,
    report: &mut LogReport,
) -> Vec<(usize, f64)> {
    let l = p.path.length();
    if !(p.closed && l > 0.0) {
        return located;
    }
    let mut kept: Vec<(usize, f64)> = Vec::with_capacity(located.len());
    let mut prev: Option<f64> = None;
    let mut u0 = 0.0;
    for &(i, s) in &located {
        let u = match prev {
            None => {
                let u = if s > 0.5 * l { s - l } else { s };
                u0 = u;
                u
            }
            Some(pu) => s + ((pu - s) / l).round() * l,
        };
        prev = Some(u);
        if u - u0 > l + ls.on_pass_tol_mm {
            tally(
                &mut report.dropped,
                "after one full turn of the pass",
                log.samples[i].line,
            );
            continue;
        }
        kept.push((i, u));
    }
    kept
}

/// The sums (or maxima) of one augmented window.
#[derive(Clone, Copy, Default)]
struct Acc {
    n: usize,
    err: f64,
    feed: f64,
    tq: f64,
    ntq: usize,
}

/// Where augmented row k of `na` sits on a pass, mm: uniform in s* along the innermost
/// contour (`s_star_mm`, the pass's matching table), mapped onto the pass by `row`.
pub(super) fn augmented_row_s_mm(k: usize, na: usize, s_star_mm: &[f64], row: &Row) -> f64 {
    let lc = s_star_mm.last().copied().unwrap_or(0.0);
    row.from_contour(lc * k as f64 / (na.max(2) - 1) as f64, s_star_mm)
}

/// The augmented windows along the innermost contour's s*, into which samples are reduced.
struct Windows<'a> {
    na: usize,
    s_star: &'a [f64],
    row: &'a Row,
    /// Keep the largest contour error and torque of a window (else their means).
    max: bool,
}

impl Windows<'_> {
    fn contour_length_mm(&self) -> f64 {
        self.s_star.last().copied().unwrap_or(0.0)
    }

    /// Adds every kept sample with a feed to its window; the first and last s reached.
    fn accumulate(
        &self,
        log: &Log,
        p: &Pass,
        kept: &[(usize, f64)],
        feed: &[Option<f64>],
        report: &mut LogReport,
    ) -> (Vec<Acc>, f64, f64) {
        let (na, lc, l) = (self.na, self.contour_length_mm(), p.path.length());
        let mut acc = vec![Acc::default(); na];
        let (mut first, mut last) = (f64::INFINITY, f64::NEG_INFINITY);
        for &(i, u) in kept {
            let smp = &log.samples[i];
            let Some(v) = feed[i] else {
                tally(
                    &mut report.dropped,
                    "no feed (isolated between gaps)",
                    smp.line,
                );
                continue;
            };
            first = first.min(u);
            last = last.max(u);
            let s = if p.closed { u.rem_euclid(l) } else { u };
            let err_um = 1000.0 * p.path.closest(smp.xy_mm).0;
            let st = self.row.to_contour(s, self.s_star);
            let k = if lc > 0.0 {
                ((st / lc * (na - 1) as f64).round() as usize).min(na - 1)
            } else {
                0
            };
            let a = &mut acc[k];
            a.err = if self.max && a.n > 0 {
                a.err.max(err_um)
            } else {
                a.err + err_um
            };
            a.feed += v;
            a.n += 1;
            if let Some(t) = smp.torque_nm {
                a.tq = if self.max && a.ntq > 0 {
                    a.tq.max(t)
                } else {
                    a.tq + t
                };
                a.ntq += 1;
            }
            report.samples_used += 1;
        }
        (acc, first, last)
    }

    /// One training row per window that has samples, at the window's s on the pass.
    fn rows(&self, geom: &Geometry, pass: usize, acc: &[Acc]) -> Vec<Option<TrainingRow>> {
        let (na, max) = (self.na, self.max);
        acc.iter()
            .enumerate()
            .map(|(k, a)| {
                if a.n == 0 {
                    return None;
                }
                let s_mm = augmented_row_s_mm(k, na, self.s_star, self.row);
                let n = a.n as f64;
                Some(TrainingRow {
                    s_mm,
                    feed_mm_s: a.feed / n,
                    contour_error_um: if max { a.err } else { a.err / n },
                    torque_nm: (a.ntq > 0).then(|| if max { a.tq } else { a.tq / a.ntq as f64 }),
                    samples: a.n,
                    geom: GeomFeatures::at(geom, pass, s_mm),
                })
            })
            .collect()
    }
}
