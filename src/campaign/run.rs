//! One campaign: every pass of a part, in machining order, planned by the protocol, executed
//! on the twin, measured from its log and learned before the next pass.
//!
//! The loop keeps the invariant of the whole tool: what is learned comes from the logs only
//! (the twin's `Log` goes through its CSV text into `learn::Log`, as a data logger's file
//! would), and the twin sees only trajectories.

use super::plots::{self, BarChart, LineChart, Series, Shade};
use super::protocol::{self, Mode, Percents, Strategy};
use super::report::{
    Calibration, CampaignReport, ExpectedViolations, PassReport, PredictionQuality, Totals,
    Violations, ZStats,
};
use crate::geom::passes::{self, Analysis, Pass, PassClass};
use crate::geom::path::Path as GeomPath;
use crate::interp::{self, Segment};
use crate::learn::{
    self, Geometry, LearnSettings, PassPredictor, PointPrediction, Predictor, Store,
};
use crate::limits::Limits;
use crate::optim::OptimSettings;
use crate::traj::{self, Trajectory};
use crate::twin::{self, Machine, Workpiece};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Settings of a campaign; the defaults are the paper's protocol on the machine's limits.
#[derive(Debug, Clone)]
pub struct CampaignSettings {
    pub strategy: Strategy,
    /// Seed of the twin; pass `id` runs with `seed + id`.
    pub seed: u64,
    /// The limits the optimizer and the evaluation use (default: the machine file's).
    pub limits: Option<Limits>,
    pub learn: LearnSettings,
    pub optim: OptimSettings,
    /// Run only the first this many levels (for quick runs and tests).
    pub max_levels: Option<usize>,
    /// Write each pass's trajectory and log CSV (they are large: ~100 bytes per ms).
    pub write_csv: bool,
    /// Write SVG charts.
    pub write_plots: bool,
    /// Which optimizer plans the optimized passes. Default: the cap planner.
    pub optimizer: Optimizer,
    /// The SLP may take at most this many iterations per second of the pass's conservative
    /// cycle time before the pass falls back to the conservative profile
    /// ([`OptimSettings::max_pass_iterations`]). Default 1500: about a quarter of the
    /// conservative time of compute on a current 2-core machine (an SLP iteration takes
    /// 0.1–0.2 ms on the sample parts). An iteration count, not a clock, so that a campaign
    /// gives the same report on any machine under any load.
    pub iteration_budget_per_s: f64,
    /// What the twin runs on an optimized pass: `None`, the optimizer's 1 kHz trajectory (a
    /// drive interface); `Some(controller)`, what that controller makes of the re-posted
    /// program — the pass's F words fitted to it under the model's caps
    /// ([`crate::post::fit`]), planned by its model and sampled at the twin's rate — so the
    /// learned bounds are checked on the motion a G-code user really gets. Default None.
    pub execution: Option<crate::post::planner::PlannerSettings>,
    /// The controller whose planned time of each pass, re-posted for it, the report gives
    /// beside the trajectory's ([`PassReport::controller_time_s`]): an optimized pass with its
    /// F words fitted under the model's caps, any other pass at its conservative share of
    /// F_max. It changes nothing the campaign runs. Default None (the `execution`
    /// controller, when there is one).
    pub report_controller: Option<crate::post::planner::PlannerSettings>,
    /// Also compute each pass's oracle yardstick ([`super::oracle`]) for the report. It
    /// runs the twin many more times per pass, for evaluation only, and changes nothing the
    /// campaign does. Default None.
    pub oracle: Option<super::oracle::OracleSettings>,
}

impl Default for CampaignSettings {
    fn default() -> Self {
        // The limits bound the peaks, so the models learn the largest value near each point
        // (the log's torque carries the flutes' ripple, which a mean would average away).
        let mut learn = LearnSettings::default();
        learn.locate.aggregate = learn::Aggregate::Max;
        // What a pass measures at zero feed (edge forces, the servo's friction floor) is not
        // proportional to feed: an intercept keeps it from being read as a steep feed slope.
        learn.contour_features.push(learn::Feature::Intercept);
        // A window's peak torque follows the thickest chip a flute cuts, its mean the removal
        // rate: beside `feed_load`, `feed_chip` lets each point weigh the two (README, "Tight,
        // calibrated bounds", for what it did over seeds 1-5).
        learn.torque_features.push(learn::Feature::FeedChip);
        learn.torque_features.push(learn::Feature::Intercept);
        CampaignSettings {
            strategy: Strategy::PassToPass,
            seed: 1,
            limits: None,
            learn,
            optim: OptimSettings::default(),
            max_levels: None,
            write_csv: true,
            write_plots: true,
            iteration_budget_per_s: 1500.0,
            optimizer: Optimizer::Caps,
            execution: None,
            report_controller: None,
            oracle: None,
        }
    }
}

use crate::pipeline::Optimizer;

/// A campaign that cannot go on. Nothing already written is left half-written.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{0}")]
    Program(String),
    #[error("pass {pass}: {message}")]
    Pass { pass: usize, message: String },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

pub(super) fn pass_err(pass: usize, e: impl std::fmt::Display) -> CampaignError {
    CampaignError::Pass {
        pass,
        message: e.to_string(),
    }
}

/// The part a campaign machines: its name and program text.
#[derive(Debug, Clone, Copy)]
pub struct PartInput<'a> {
    pub name: &'a str,
    pub source: &'a [u8],
}

/// What happened on one pass, for the progress display.
#[derive(Debug, Clone)]
pub struct PassDone {
    pub done: usize,
    pub total: usize,
    pub pass: usize,
    pub cycle_time_s: f64,
}

/// A part read for the twin: its motion, passes, tool and spindle speed.
pub(super) struct Part {
    pub(super) segments: Vec<Segment>,
    pub(super) analysis: Analysis,
    pub(super) tool_diameter_mm: f64,
    pub(super) spindle_rpm: f64,
}

/// Reads the part. The tool diameter comes from the program's comments, else from the
/// machine file's tool (what the user mounted).
pub(super) fn load(
    input: &PartInput,
    machine_tool_diameter_mm: f64,
) -> Result<Part, CampaignError> {
    let program = crate::syntax::parse(input.source);
    let it = interp::interpret(&program, &interp::Settings::default());
    if let Some(d) = it
        .diagnostics
        .iter()
        .find(|d| d.severity == crate::diag::Severity::Error)
    {
        return Err(CampaignError::Program(format!(
            "{}:{}:{}: {}",
            input.name, d.span.line, d.span.col, d.message
        )));
    }
    let analysis = passes::analyze(&it.segments, &passes::PassSettings::default())
        .map_err(|e| CampaignError::Program(format!("{}: {e}", input.name)))?;
    let tool_diameter_mm = crate::geom::features::tool_diameter_of_program(&program)
        .unwrap_or(machine_tool_diameter_mm);
    let spindle_rpm = it
        .segments
        .iter()
        .map(|s| s.spindle_rpm)
        .find(|&r| r > 0.0)
        .ok_or_else(|| {
            CampaignError::Program(format!("{}: the spindle never turns", input.name))
        })?;
    Ok(Part {
        segments: it.segments,
        analysis,
        tool_diameter_mm,
        spindle_rpm,
    })
}

/// Per constraint point, the largest logged contour error (µm) and torque (N·m) of the log
/// samples nearest to it (the point's cell), and the highest reference feed among them, mm/s
/// (the reference progress's central difference over the log's time). Samples are located
/// near their reference progress (the trajectory's `s_mm`), so a log of thousands of rows
/// costs no more than its length.
pub(super) fn point_maxima(
    path: &GeomPath,
    log: &twin::Log,
    s_ref_mm: &[f64],
    points_s_mm: &[f64],
) -> Vec<(f64, f64, f64)> {
    let mut out = vec![(0.0_f64, f64::NEG_INFINITY, 0.0_f64); points_s_mm.len()];
    if points_s_mm.is_empty() {
        return out;
    }
    let n = log.rows.len().min(s_ref_mm.len());
    let feed = |i: usize| {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n.saturating_sub(1)));
        let dt = log.rows[b].t_s - log.rows[a].t_s;
        if dt > 0.0 {
            (s_ref_mm[b] - s_ref_mm[a]).abs() / dt
        } else {
            0.0
        }
    };
    for (i, (row, &hint)) in log.rows.iter().zip(s_ref_mm).enumerate() {
        let (d_mm, s) = path.closest_near([row.x_mm, row.y_mm], hint, 1.0);
        if !d_mm.is_finite() {
            continue;
        }
        let k = points_s_mm.partition_point(|&p| p < s);
        let j = match (k.checked_sub(1), points_s_mm.get(k)) {
            (Some(a), Some(&b)) if (s - points_s_mm[a]) <= (b - s) => a,
            (Some(a), None) => a,
            _ => k.min(points_s_mm.len() - 1),
        };
        out[j].0 = out[j].0.max(d_mm * 1000.0);
        out[j].1 = out[j].1.max(row.spindle_torque_nm);
        out[j].2 = out[j].2.max(feed(i));
    }
    for o in &mut out {
        if !o.1.is_finite() {
            o.1 = 0.0;
        }
    }
    out
}

/// The constant-percentage profile of a pass: the jerk-limited reference along it at
/// `percent` % of the kinematic limits (`traj::along_path`; the protocol's first-level share,
/// `protocol::Percents`, gives the conservative profile).
pub(super) fn percent_profile(
    pass: &Pass,
    spindle_rpm: f64,
    limits: &Limits,
    percent: f64,
) -> Result<Trajectory, CampaignError> {
    let lim = limits.scaled_kinematics(percent / 100.0);
    traj::along_path(&pass.path, pass.z_mm, spindle_rpm, &lim, twin::TS_S)
        .map_err(|e| pass_err(pass.id, e.0))
}

/// A pass re-posted for a controller: F words fitted under the model's caps
/// ([`crate::post::fit::fit_pass`]), the pass's segments with those feeds, and the
/// controller model's plan of them (from rest to rest).
fn controller_plan(
    pass: &Pass,
    part: &Part,
    predictor: &dyn learn::Predictor,
    limits: &Limits,
    planner: &crate::post::planner::PlannerSettings,
) -> Result<(Vec<Segment>, crate::post::planner::Plan), CampaignError> {
    use crate::post::fit::{FeedCaps, FitSettings, fit_pass, with_feeds};
    let err = |e: &dyn std::fmt::Display| pass_err(pass.id, e.to_string());
    let caps = FeedCaps::for_pass(predictor, limits, pass.class).map_err(|e| err(&e))?;
    let fit = FitSettings {
        max_feed_mm_s: limits.feed_mm_s,
        ..FitSettings::default()
    };
    let f = fit_pass(&part.segments, pass, Some(&caps), planner, &fit).map_err(|e| err(&e))?;
    let feeds = f.feeds_mm_min.iter().map(|&(l, v)| (l, v / 60.0)).collect();
    let segs = with_feeds(
        &part.segments[pass.segments.clone()],
        &feeds,
        limits.feed_mm_s,
    );
    let plan = crate::post::planner::plan(&segs, planner).map_err(|e| err(&e))?;
    Ok((segs, plan))
}

/// What a controller makes of a pass re-posted for it: [`controller_plan`], sampled at the
/// twin's rate, as a trajectory with `s_mm` and `feed_mm_s` columns.
pub(super) fn controller_motion(
    pass: &Pass,
    part: &Part,
    predictor: &dyn learn::Predictor,
    limits: &Limits,
    planner: &crate::post::planner::PlannerSettings,
) -> Result<Trajectory, CampaignError> {
    let (segs, plan) = controller_plan(pass, part, predictor, limits, planner)?;
    let motion = plan.sampled(&segs, 0..segs.len(), twin::TS_S);
    let samples = motion
        .iter()
        .map(|m| {
            let p = crate::post::diff::point_at(&segs[m.segment], m.u_mm);
            traj::TrajSample {
                t_s: m.t_s,
                x_mm: p[0],
                y_mm: p[1],
                z_mm: p[2],
                spindle_rpm: part.spindle_rpm,
            }
        })
        .collect();
    let extra = vec![
        ("s_mm".to_string(), motion.iter().map(|m| m.s_mm).collect()),
        (
            "feed_mm_s".to_string(),
            motion.iter().map(|m| m.speed_mm_s).collect(),
        ),
    ];
    Ok(Trajectory { samples, extra })
}

/// The controller model's planned time of a pass as it was run, re-posted for that
/// controller, s: an optimized pass with its F words fitted under the model's caps
/// ([`controller_plan`]), a conservative one with every feed move at its share of F_max.
fn controller_time_s(
    pass: &Pass,
    part: &Part,
    mode: Mode,
    predictor: Option<&dyn learn::Predictor>,
    limits: &Limits,
    planner: &crate::post::planner::PlannerSettings,
) -> Result<f64, CampaignError> {
    let plan = match (mode, predictor) {
        (Mode::Optimized, Some(p)) => controller_plan(pass, part, p, limits, planner)?.1,
        (Mode::Conservative { .. }, _) | (Mode::Optimized, None) => {
            let percent = match mode {
                Mode::Conservative { percent } => percent,
                Mode::Optimized => Percents::of(limits).first_level,
            };
            let feed_mm_s = limits.feed_mm_s * percent / 100.0;
            let segs = &part.segments[pass.segments.clone()];
            let feeds = segs
                .iter()
                .map(|s| (s.line_index as usize, feed_mm_s))
                .collect();
            let segs = crate::post::fit::with_feeds(segs, &feeds, limits.feed_mm_s);
            crate::post::planner::plan(&segs, planner)
                .map_err(|e| pass_err(pass.id, e.to_string()))?
        }
    };
    Ok(plan.total_s)
}

/// The time of a pass at `percent` of F_max but the full acceleration and jerk limits, s: the
/// conservative feed without the conservative profile's kinematic handicap.
pub(super) fn full_kinematics_time_s(
    pass: &Pass,
    limits: &Limits,
    percent: f64,
) -> Result<f64, CampaignError> {
    let lim = Limits {
        feed_mm_s: limits.feed_mm_s * percent / 100.0,
        ..*limits
    };
    let t = traj::along_path(&pass.path, pass.z_mm, 0.0, &lim, twin::TS_S)
        .map_err(|e| pass_err(pass.id, e.0))?;
    Ok(t.samples.last().map_or(0.0, |s| s.t_s))
}

/// The learning side's reading of a twin log of pass `id`: through its CSV text, as from a
/// data logger's file, never through the twin's rows.
pub(super) fn observe(
    geom: &Geometry,
    id: usize,
    log_csv: &str,
    settings: &LearnSettings,
) -> Result<learn::Observation, CampaignError> {
    let log = learn::Log::from_csv(log_csv).map_err(|e| pass_err(id, e))?;
    learn::Observation::new(geom, id, &log, settings).map_err(|e| pass_err(id, e))
}

/// One constraint point of a predicted pass, its prediction against its measurement: the
/// measured row at the point with the point's own band at the row's feed (the model of the
/// rows at the points, without the cells' excess the optimizer adds; see `PassPredictor`),
/// and the cell's peaks (`point_maxima`: contour error µm, torque N·m, highest reference
/// feed mm/s) with the bound the optimizer constrained at that feed. What [`quality`] counts
/// and `points.csv` ([`points_csv`]) lists.
#[derive(Debug, Clone, Copy)]
struct PointCheck {
    s_mm: f64,
    /// None where the log did not cover the point.
    row: Option<(learn::PointMeasurement, PointPrediction)>,
    /// None where the log sampled no row of the cell.
    cell: Option<((f64, f64, f64), PointPrediction)>,
}

/// The [`PointCheck`] of each point of `predictor` (`own` its [`PassPredictor::at_points`],
/// `measured` the rows there, `maxima` the cells' peaks), in the predictor's order.
fn point_checks(
    predictor: &PassPredictor,
    own: &PassPredictor,
    measured: &[Option<learn::PointMeasurement>],
    maxima: &[(f64, f64, f64)],
) -> Vec<PointCheck> {
    let points = predictor.points_s_mm().iter().enumerate();
    points
        .map(|(i, &s_mm)| PointCheck {
            s_mm,
            row: measured
                .get(i)
                .copied()
                .flatten()
                .map(|m| (m, own.predict(i, m.feed_mm_s))),
            cell: maxima
                .get(i)
                .copied()
                .filter(|c| c.2 > 0.0)
                .map(|c| (c, predictor.predict(i, c.2))),
        })
        .collect()
}

/// Prediction quality of the points' own models against the measured rows, each at its
/// measured feed, and of the constraint against each point's cell peaks (`checks`).
fn quality(checks: &[PointCheck]) -> Option<PredictionQuality> {
    let rms = learn::PredictionRms::of(checks.iter().filter_map(|c| c.row));
    let (mut covered, mut total) = (0usize, 0usize);
    let (mut width_sum, mut width_n) = (0.0, 0usize);
    let (mut z_contour, mut z_torque) = (Vec::new(), Vec::new());
    for (m, p) in checks.iter().filter_map(|c| c.row) {
        width_sum += p.contour_error_um.bound() - p.contour_error_um.mean;
        width_n += 1;
        total += 1;
        covered += usize::from(m.contour_error_um <= p.contour_error_um.bound());
        z_contour.push(p.contour_error_um.z(m.contour_error_um));
        if let Some(t) = m.torque_nm {
            total += 1;
            covered += usize::from(t <= p.torque_nm.bound());
            z_torque.push(p.torque_nm.z(t));
        }
    }
    (rms.points > 0 && total > 0).then(|| PredictionQuality {
        prediction_rms_contour_error_um: rms.contour_um,
        prediction_rms_torque_nm: rms.torque_nm,
        bound_coverage: covered as f64 / total as f64,
        bound_half_width_contour_error_um: width_sum / width_n.max(1) as f64,
        constraint_coverage: constraint_coverage(checks),
        calibration: Calibration {
            contour_error: ZStats::of(z_contour),
            torque: ZStats::of(z_torque),
        },
    })
}

/// The columns of a predicted pass's `points.csv` ([`points_csv`]).
const POINTS_HEADER: [&str; 18] = [
    "point",
    "s_mm",
    "feed_mm_s",
    "contour_error_um",
    "contour_error_mean_um",
    "contour_error_sigma_um",
    "contour_error_bound_um",
    "torque_nm",
    "torque_mean_nm",
    "torque_sigma_nm",
    "torque_bound_nm",
    "cell_feed_max_mm_s",
    "cell_peak_contour_error_um",
    "cell_contour_error_bound_um",
    "cell_peak_torque_nm",
    "cell_torque_bound_nm",
    "contour_error_limit_um",
    "torque_limit_nm",
];

/// The `checks` of a predicted pass as CSV, so that a script can check the report's
/// coverages and widths: per point the measured row (feed, contour error, torque) against
/// the point's own band at that feed (mean, σ, mean + 3σ), and the cell's peaks against the
/// bound the plan was held to at the cell's highest reference feed; `limits` are the pass's
/// contour error (µm) and torque (N·m) limits. A field is empty where the log did not cover
/// the point, logged no torque, or sampled no row of the cell.
fn points_csv(checks: &[PointCheck], (limit_um, limit_nm): (f64, f64)) -> String {
    let num = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
    let mut w = crate::csvio::csv_writer(256 * checks.len() + 512);
    // Writing into a Vec cannot fail, and every row has the header's length.
    let _ = w.write_record(POINTS_HEADER);
    for (i, c) in checks.iter().enumerate() {
        let (m, band) = (c.row.map(|r| r.0), c.row.map(|r| r.1));
        let (peak, bound) = (c.cell.map(|r| r.0), c.cell.map(|r| r.1));
        let row = [
            Some(i as f64),
            Some(c.s_mm),
            m.map(|m| m.feed_mm_s),
            m.map(|m| m.contour_error_um),
            band.map(|b| b.contour_error_um.mean),
            band.map(|b| b.contour_error_um.sigma),
            band.map(|b| b.contour_error_um.bound()),
            m.and_then(|m| m.torque_nm),
            band.map(|b| b.torque_nm.mean),
            band.map(|b| b.torque_nm.sigma),
            band.map(|b| b.torque_nm.bound()),
            peak.map(|p| p.2),
            peak.map(|p| p.0),
            bound.map(|b| b.contour_error_um.bound()),
            peak.map(|p| p.1),
            bound.map(|b| b.torque_nm.bound()),
            Some(limit_um),
            Some(limit_nm),
        ];
        let _ = w.write_record(row.map(num));
    }
    crate::csvio::csv_text(w)
}

/// The share of the points' cell peaks (contour error and torque, `point_maxima`) under the
/// bound the optimizer constrained (`predictor` with its cells' rows and excess) at the
/// highest reference feed of the cell (`checks`): what the cap planner guarantees is that no
/// feed in a cell exceeds the cap at which that bound meets the limit. 1 with no cell
/// sampled.
fn constraint_coverage(checks: &[PointCheck]) -> f64 {
    let (mut held, mut total) = (0usize, 0usize);
    for ((err_um, torque_nm, _), p) in checks.iter().filter_map(|c| c.cell) {
        held += usize::from(err_um <= p.contour_error_um.bound());
        held += usize::from(torque_nm <= p.torque_nm.bound());
        total += 2;
    }
    if total == 0 {
        1.0
    } else {
        held as f64 / total as f64
    }
}

/// What the constraint's bands expected of the violations the cells' peaks in `checks` are
/// counted by, against `limits` (contour error µm, torque N·m): per quantity the sum over the
/// cells of the probability of a peak over the limit, under the band the optimizer held the
/// cell to (the one [`constraint_coverage`] reads). A cell whose band is not finite adds
/// nothing.
fn expected_violations(
    checks: &[PointCheck],
    (limit_um, limit_nm): (f64, f64),
) -> ExpectedViolations {
    let mut e = ExpectedViolations::default();
    for (_, p) in checks.iter().filter_map(|c| c.cell) {
        e.contour_error += p.contour_error_um.exceedance(limit_um).unwrap_or(0.0);
        e.torque += p.torque_nm.exceedance(limit_nm).unwrap_or(0.0);
    }
    e
}

/// The reference progress of each trajectory sample, mm (from `s_mm`, or `s` × length).
pub(super) fn reference_s_mm(traj: &Trajectory, length_mm: f64) -> Vec<f64> {
    if let Some(s) = traj.column("s_mm") {
        return s.to_vec();
    }
    if let Some(s) = traj.column("s") {
        return s.iter().map(|u| u * length_mm).collect();
    }
    vec![0.0; traj.samples.len()]
}

fn write(
    dir: &Path,
    name: &str,
    bytes: &[u8],
    files: &mut Vec<String>,
    rel: &str,
) -> Result<(), CampaignError> {
    let path = dir.join(name);
    crate::fsio::write_atomically(&path, bytes)
        .map_err(|source| CampaignError::Write { path, source })?;
    files.push(format!("{rel}{name}"));
    Ok(())
}

/// Runs the campaign. With `out`, writes per pass `pass_<id>/` (trajectory, log, model
/// snapshot, charts) and `report.json`, `cycle_time.svg` at the top. `progress` is called
/// after each pass.
pub fn run(
    input: &PartInput,
    machine: &Machine,
    settings: &CampaignSettings,
    out: Option<&Path>,
    progress: &mut dyn FnMut(&PassDone),
) -> Result<CampaignReport, CampaignError> {
    let part = load(input, 2.0 * machine.tool_radius_mm())?;
    let mut c = Campaign::new(input, machine, settings, out, &part)?;
    let an = &part.analysis;
    let levels = settings
        .max_levels
        .unwrap_or(an.levels.len())
        .min(an.levels.len());
    let ids: Vec<usize> = an
        .passes
        .iter()
        .filter(|p| p.level < levels)
        .map(|p| p.id)
        .collect();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).map_err(|source| CampaignError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
        remove_stale(dir)?;
    }
    let mut reports = Vec::with_capacity(ids.len());
    for (done, &id) in ids.iter().enumerate() {
        let report = c.pass(id)?;
        progress(&PassDone {
            done: done + 1,
            total: ids.len(),
            pass: id,
            cycle_time_s: report.cycle_time_s,
        });
        reports.push(report);
    }
    c.finish(reports, levels)
}

/// A campaign under way: the part, its geometry, the protocol's plan and the store that
/// learns pass by pass.
struct Campaign<'a> {
    input: &'a PartInput<'a>,
    machine: &'a Machine,
    settings: &'a CampaignSettings,
    out: Option<&'a Path>,
    part: &'a Part,
    geom: Geometry<'a>,
    store: Store,
    limits: Limits,
    plan: Vec<Mode>,
}

/// The motion a pass runs, and what planning it took.
struct Motion {
    mode: Mode,
    traj: Trajectory,
    windows: usize,
    slp_iterations: usize,
    backups: usize,
    /// Why an optimized pass runs the conservative profile instead.
    fallback: Option<String>,
    /// The optimizer whose plan was run or rejected, and the largest ratio of the model's
    /// bound to its limit along that plan (see [`PassReport::predicted_bound_ratio`]).
    by: Option<Optimizer>,
    predicted_bound_ratio: Option<f64>,
}

impl Motion {
    fn planned(mode: Mode, traj: Trajectory) -> Motion {
        Motion {
            mode,
            traj,
            windows: 0,
            slp_iterations: 0,
            backups: 0,
            fallback: None,
            by: None,
            predicted_bound_ratio: None,
        }
    }

    /// The conservative profile in place of an optimized plan, and why.
    fn fallback(cons: &Conservative, why: String) -> Motion {
        Motion {
            fallback: Some(why),
            ..Motion::planned(cons.mode(), cons.traj.clone())
        }
    }
}

/// What the twin's log of a pass showed, and what the model had predicted of it.
struct Measured {
    prediction: Option<PredictionQuality>,
    violations: Violations,
    expected_violations: Option<ExpectedViolations>,
    max_contour_error_um: f64,
    max_torque_nm: f64,
    plotted: Option<Plotted>,
    /// Per point, the prediction against the measurement (`points.csv`); None where no model
    /// predicted the pass.
    checks: Option<Vec<PointCheck>>,
}

/// A pass's conservative profile and its two times.
struct Conservative {
    /// The protocol's first-level share of the kinematic limits the profile runs at, %.
    percent: f64,
    traj: Trajectory,
    time_s: f64,
    full_kinematics_time_s: f64,
}

impl<'a> Campaign<'a> {
    fn new(
        input: &'a PartInput<'a>,
        machine: &'a Machine,
        settings: &'a CampaignSettings,
        out: Option<&'a Path>,
        part: &'a Part,
    ) -> Result<Campaign<'a>, CampaignError> {
        let limits = settings.limits.unwrap_or(machine.limits);
        limits
            .validate()
            .map_err(|e| CampaignError::Program(e.to_string()))?;
        let geom = Geometry::new(&part.analysis, &Default::default(), part.tool_diameter_mm)
            .map_err(|e| CampaignError::Program(format!("{}: {e}", input.name)))?;
        let store = Store::new(&geom, settings.learn.clone(), settings.strategy)
            .map_err(|e| CampaignError::Program(e.to_string()))?;
        Ok(Campaign {
            plan: protocol::plan(&part.analysis, settings.strategy, Percents::of(&limits)),
            input,
            machine,
            settings,
            out,
            part,
            geom,
            store,
            limits,
        })
    }

    fn work(&self) -> Workpiece<'a> {
        Workpiece {
            segments: &self.part.segments,
            analysis: &self.part.analysis,
        }
    }

    /// Plans pass `id`, runs it on the twin, measures and learns its log, writes its files.
    fn pass(&mut self, id: usize) -> Result<PassReport, CampaignError> {
        let pass = &self.part.analysis.passes[id];
        let started = Instant::now();
        let has_model = self.geom.table_of(id).is_some();
        let predictor = if has_model && pass.level > 0 {
            Some(
                self.store
                    .predictor(&self.geom, id)
                    .map_err(|e| pass_err(id, e))?,
            )
        } else {
            None
        };
        let cons = self.conservative(pass)?;
        let motion = self.motion(pass, predictor.as_ref(), &cons)?;
        let compute_opt_s = started.elapsed().as_secs_f64();
        let traj = &motion.traj;
        let cycle_time_s = traj.samples.last().map_or(0.0, |s| s.t_s)
            - traj.samples.first().map_or(0.0, |s| s.t_s);

        // The machine.
        let seed = self.settings.seed.wrapping_add(id as u64);
        let log = twin::simulate(self.machine, &self.work(), id, traj, seed)
            .map_err(|e| pass_err(id, e))?;
        let log_csv = log.to_csv();

        // Measure and learn, from the log's text.
        let learn_started = Instant::now();
        let s_ref = reference_s_mm(traj, pass.path.length());
        let measured = self.measure(pass, predictor.as_ref(), &log, &log_csv, &s_ref)?;
        let compute_time_s = compute_opt_s + learn_started.elapsed().as_secs_f64();
        let files = self.write_pass(pass, &motion, &log_csv, &s_ref, &cons, &measured)?;
        // The yardstick, after everything the campaign itself does with the pass.
        let oracle = match &self.settings.oracle {
            Some(os) if has_model => {
                let bench = super::oracle::Bench {
                    machine: self.machine,
                    work: self.work(),
                    geom: &self.geom,
                    limits: &self.limits,
                    spindle_rpm: self.part.spindle_rpm,
                };
                Some(super::oracle::yardstick(&bench, id, os)?.summary())
            }
            _ => None,
        };
        let controller_time_s = match self.settings.report_controller.or(self.settings.execution) {
            Some(planner) => Some(controller_time_s(
                pass,
                self.part,
                motion.mode,
                predictor.as_ref().map(|p| p as &dyn learn::Predictor),
                &self.limits,
                &planner,
            )?),
            None => None,
        };
        let limits = &self.limits;
        Ok(PassReport {
            controller_time_s,
            oracle,
            id,
            level: pass.level,
            index: pass.index,
            z_mm: pass.z_mm,
            class: class_name(pass.class).into(),
            mode: motion.mode,
            length_mm: pass.path.length(),
            cycle_time_s,
            conservative_time_s: cons.time_s,
            conservative_full_kinematics_time_s: cons.full_kinematics_time_s,
            max_contour_error_um: measured.max_contour_error_um,
            contour_error_limit_um: limits.contour_error_um(pass.class),
            max_torque_nm: measured.max_torque_nm,
            torque_limit_nm: limits.torque_nm,
            violations: measured.violations,
            expected_violations: measured.expected_violations,
            windows: motion.windows,
            slp_iterations: motion.slp_iterations,
            backups: motion.backups,
            compute_time_s,
            prediction: measured.prediction,
            fallback: motion.fallback,
            planned_by: motion.by.map(|o| o.name().to_string()),
            predicted_bound_ratio: motion.predicted_bound_ratio,
            files,
        })
    }

    /// The protocol's conservative profile of `pass` and its time at 100 % of A and J.
    fn conservative(&self, pass: &Pass) -> Result<Conservative, CampaignError> {
        let percent = Percents::of(&self.limits).first_level;
        let traj = percent_profile(pass, self.part.spindle_rpm, &self.limits, percent)?;
        Ok(Conservative {
            percent,
            time_s: traj.samples.last().map_or(0.0, |s| s.t_s),
            full_kinematics_time_s: full_kinematics_time_s(pass, &self.limits, percent)?,
            traj,
        })
    }

    /// The motion the protocol gives `pass`: its conservative or first-pass profile, or the
    /// optimized one (the optimizer's trajectory, or the controller's motion of the re-posted
    /// pass), never slower than the conservative profile nor over a kinematic limit.
    fn motion(
        &self,
        pass: &Pass,
        predictor: Option<&PassPredictor>,
        cons: &Conservative,
    ) -> Result<Motion, CampaignError> {
        let id = pass.id;
        Ok(match (self.plan[id], predictor) {
            (Mode::Optimized, Some(p)) => match self.settings.execution {
                Some(planner) => {
                    let traj = controller_motion(pass, self.part, p, &self.limits, &planner)?;
                    let t = traj.samples.last().map_or(0.0, |s| s.t_s);
                    if t <= cons.time_s {
                        Motion::planned(Mode::Optimized, traj)
                    } else {
                        Motion::fallback(
                            cons,
                            format!(
                                "the controller's motion ({t:.2} s) is slower than the conservative profile ({:.2} s)",
                                cons.time_s
                            ),
                        )
                    }
                }
                None => self.optimized(pass, p, cons),
            },
            (Mode::Conservative { percent }, _) if percent == cons.percent => {
                Motion::planned(self.plan[id], cons.traj.clone())
            }
            (Mode::Conservative { percent }, _) => Motion::planned(
                self.plan[id],
                percent_profile(pass, self.part.spindle_rpm, &self.limits, percent)?,
            ),
            // A pass outside every family has no model: it runs conservatively.
            (Mode::Optimized, None) => Motion::planned(cons.mode(), cons.traj.clone()),
        })
    }

    /// The optimizer's trajectory of `pass` under the model, within an iteration budget.
    fn optimized(&self, pass: &Pass, p: &PassPredictor, cons: &Conservative) -> Motion {
        let settings = self.settings;
        let mut opt = settings.optim.clone();
        // (The cast saturates: an infinite budget is no limit.)
        let budget = (settings.iteration_budget_per_s * cons.time_s).ceil() as usize;
        opt.max_pass_iterations = opt.max_pass_iterations.min(budget.max(1));
        let result =
            crate::pipeline::optimize(pass, &self.limits, Some(p), settings.optimizer, &opt);
        let o = match result {
            Ok(o) => o,
            Err(e) => return Motion::fallback(cons, format!("the optimizer gave up: {e}")),
        };
        let r = &o.result;
        let ratio = r.check.max_ratio.kinematic();
        let mut motion = if ratio <= 1.0 + KINEMATIC_TOL && r.cycle_time_s <= cons.time_s {
            Motion::planned(Mode::Optimized, r.to_trajectory(self.part.spindle_rpm))
        } else if ratio > 1.0 + KINEMATIC_TOL {
            // Never execute what breaks a limit, nor what is slower than the conservative
            // profile, nor wait without end: the pass runs on the conservative profile and
            // the report says why.
            Motion::fallback(
                cons,
                format!(
                    "the optimized trajectory exceeds a kinematic limit ({ratio:.2} × its limit)"
                ),
            )
        } else {
            Motion::fallback(
                cons,
                format!(
                    "the optimized trajectory ({:.2} s) is slower than the conservative profile ({:.2} s)",
                    r.cycle_time_s, cons.time_s
                ),
            )
        };
        motion.windows = r.windows.len();
        motion.slp_iterations = r.slp_iterations();
        motion.backups = o.backups;
        motion.by = Some(o.by);
        motion.predicted_bound_ratio = Some(
            r.check
                .max_ratio
                .contour_error
                .max(r.check.max_ratio.torque),
        );
        motion
    }

    /// Reads the pass's log as the learning side reads any log, counts the violations at
    /// the model's points and adds the log to the store.
    fn measure(
        &mut self,
        pass: &Pass,
        predictor: Option<&PassPredictor>,
        log: &twin::Log,
        log_csv: &str,
        s_ref: &[f64],
    ) -> Result<Measured, CampaignError> {
        let id = pass.id;
        if self.geom.table_of(id).is_none() {
            let m = twin::measure(log, pass);
            return Ok(Measured {
                prediction: None,
                violations: Violations::default(),
                expected_violations: None,
                max_contour_error_um: m.max_contour_error_um,
                max_torque_nm: m.max_torque_nm,
                plotted: None,
                checks: None,
            });
        }
        let obs = observe(&self.geom, id, log_csv, &self.settings.learn)?;
        // The points of this pass, for the violation count and the charts.
        let points = self
            .store
            .predictor(&self.geom, id)
            .map_err(|e| pass_err(id, e))?;
        let maxima = point_maxima(&pass.path, log, s_ref, points.points_s_mm());
        let e_max = self.limits.contour_error_um(pass.class);
        let checked = predictor.map(|p| {
            let own = p.at_points();
            let measured = own.measured_points(&obs);
            let checks = point_checks(p, &own, &measured, &maxima);
            let expected = expected_violations(&checks, (e_max, self.limits.torque_nm));
            (quality(&checks), expected, checks)
        });
        let (prediction, expected_violations, checks) = match checked {
            Some((q, e, c)) => (q, Some(e), Some(c)),
            None => (None, None, None),
        };
        let violations = Violations {
            contour_error: maxima.iter().filter(|m| m.0 > e_max).count(),
            torque: maxima
                .iter()
                .filter(|m| m.1 > self.limits.torque_nm)
                .count(),
        };
        let plotted = predictor.map(|p| (p.clone(), p.measured_points(&obs), maxima.clone()));
        self.store.add(obs, &format!("pass_{id:02}/log.csv"));
        Ok(Measured {
            prediction,
            violations,
            expected_violations,
            max_contour_error_um: maxima.iter().map(|m| m.0).fold(0.0, f64::max),
            max_torque_nm: maxima.iter().map(|m| m.1).fold(0.0, f64::max),
            plotted,
            checks,
        })
    }

    /// Writes `pass_<id>/`: the trajectory and log CSV, the model snapshot, the charts.
    fn write_pass(
        &self,
        pass: &Pass,
        motion: &Motion,
        log_csv: &str,
        s_ref: &[f64],
        cons: &Conservative,
        measured: &Measured,
    ) -> Result<Vec<String>, CampaignError> {
        let mut files = Vec::new();
        let Some(dir) = self.out else {
            return Ok(files);
        };
        let id = pass.id;
        let rel = format!("pass_{id:02}/");
        let pdir = dir.join(&rel);
        std::fs::create_dir_all(&pdir).map_err(|source| CampaignError::Write {
            path: pdir.clone(),
            source,
        })?;
        let traj = &motion.traj;
        if self.settings.write_csv {
            let csv = traj.to_csv();
            write(&pdir, "trajectory.csv", csv.as_bytes(), &mut files, &rel)?;
            write(&pdir, "log.csv", log_csv.as_bytes(), &mut files, &rel)?;
            if let Some(checks) = &measured.checks {
                let limits = (
                    self.limits.contour_error_um(pass.class),
                    self.limits.torque_nm,
                );
                let csv = points_csv(checks, limits);
                write(&pdir, "points.csv", csv.as_bytes(), &mut files, &rel)?;
            }
        }
        if self.geom.table_of(id).is_some() {
            let json = self.store.to_json();
            write(&pdir, "model.json", json.as_bytes(), &mut files, &rel)?;
        }
        if self.settings.write_plots {
            for (name, svg) in pass_charts(
                self.input.name,
                pass,
                traj,
                s_ref,
                &cons.traj,
                &self.limits,
                measured.plotted.as_ref(),
            )? {
                write(&pdir, name, svg.as_bytes(), &mut files, &rel)?;
            }
        }
        Ok(files)
    }

    /// The report of the passes run, summed by level, with `report.json` and the chart.
    fn finish(
        self,
        reports: Vec<PassReport>,
        levels: usize,
    ) -> Result<CampaignReport, CampaignError> {
        let (input, settings) = (self.input, self.settings);
        let mut report = CampaignReport {
            version: 1,
            part: input.name.to_string(),
            program_fingerprint: traj::fingerprint(input.source),
            machine: self.machine.name.clone(),
            strategy: settings.strategy,
            optimizer: settings.optimizer.name().into(),
            seed: settings.seed,
            passes: reports,
            levels: Vec::new(),
            total: Totals::default(),
        };
        let z: Vec<f64> = self
            .part
            .analysis
            .levels
            .iter()
            .take(levels)
            .map(|l| l.z_mm)
            .collect();
        report.summarize(&z);
        if let Some(dir) = self.out {
            let mut files = Vec::new();
            if settings.write_plots {
                let svg =
                    plots::bar_chart(&cycle_time_chart(&report)).map_err(CampaignError::Program)?;
                write(dir, "cycle_time.svg", svg.as_bytes(), &mut files, "")?;
            }
            let json = serde_json::to_string_pretty(&report)
                .map_err(|e| CampaignError::Program(e.to_string()))?;
            write(dir, "report.json", json.as_bytes(), &mut files, "")?;
        }
        Ok(report)
    }
}

/// Share above a kinematic limit an optimized trajectory may have and still be executed
/// (the 1 % for the exact finite-difference check): the pipeline's own.
pub const KINEMATIC_TOL: f64 = crate::pipeline::WITHIN_TOL;

impl Conservative {
    /// The mode of a pass that runs this profile.
    fn mode(&self) -> Mode {
        Mode::Conservative {
            percent: self.percent,
        }
    }
}

pub(super) fn class_name(c: PassClass) -> &'static str {
    match c {
        PassClass::Roughing => "roughing",
        PassClass::SemiFinishing => "semi_finishing",
        PassClass::Finishing => "finishing",
        PassClass::Other => "other",
    }
}

type Plotted = (
    PassPredictor,
    Vec<Option<learn::PointMeasurement>>,
    Vec<(f64, f64, f64)>,
);

/// The charts of one pass: feed along the pass against the conservative profile and, where a
/// model predicted the pass, predicted against measured contour error and torque with the
/// 3σ band (the paper's Figs. 10–15).
fn pass_charts(
    part: &str,
    pass: &Pass,
    traj: &Trajectory,
    s_ref: &[f64],
    conservative: &Trajectory,
    limits: &Limits,
    plotted: Option<&Plotted>,
) -> Result<Vec<(&'static str, String)>, CampaignError> {
    let err = CampaignError::Program;
    let feed_series = |t: &Trajectory, s: &[f64], label: &str| -> Series {
        let feed = t.column("feed_mm_s").unwrap_or(&[]);
        let step = (feed.len() / 2000).max(1);
        Series {
            label: label.into(),
            points: s
                .iter()
                .zip(feed)
                .step_by(step)
                .map(|(&s, &f)| (s, f))
                .collect(),
        }
    };
    let cons_s = reference_s_mm(conservative, pass.path.length());
    let feed = LineChart {
        title: format!(
            "{}: pass {} (level {}, {}): feed",
            part_stem(part),
            pass.id,
            pass.level,
            class_name(pass.class)
        ),
        x_label: "s (mm)".into(),
        y_label: "feed (mm/s)".into(),
        series: vec![
            feed_series(traj, s_ref, "executed"),
            feed_series(
                conservative,
                &cons_s,
                &format!("{} % conservative", Percents::of(limits).first_level),
            ),
        ],
        shade: None,
        limits: vec![("F_max".into(), limits.feed_mm_s)],
    };
    let mut out = vec![("feed.svg", plots::line_chart(&feed).map_err(err)?)];
    if let Some((predictor, measured, maxima)) = plotted {
        for (name, quantity, limit, unit) in [
            (
                "contour_error.svg",
                Quantity::ContourError,
                limits.contour_error_um(pass.class),
                "contour error (µm)",
            ),
            (
                "torque.svg",
                Quantity::Torque,
                limits.torque_nm,
                "spindle torque (N·m)",
            ),
        ] {
            let chart = LineChart {
                title: format!(
                    "{}: pass {}: predicted and measured {unit}",
                    part_stem(part),
                    pass.id
                ),
                y_label: unit.into(),
                limits: vec![("limit".into(), limit)],
                ..model_chart(quantity, predictor, measured, maxima)
            };
            out.push((name, plots::line_chart(&chart).map_err(err)?));
        }
    }
    Ok(out)
}

/// The quantity of a predicted-against-measured chart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    ContourError,
    Torque,
}

/// Predicted mean with its ±3σ band against the measured mean and peak at each sample point a
/// log covered (the paper's Figs. 10–15), without title, y label or limit. Contour error is a
/// distance, so its band is clipped at zero below.
fn model_chart(
    quantity: Quantity,
    predictor: &PassPredictor,
    measured: &[Option<learn::PointMeasurement>],
    maxima: &[(f64, f64, f64)],
) -> LineChart {
    let s = predictor.points_s_mm();
    let (mut x, mut mean, mut lo, mut hi, mut meas, mut peak) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for (j, m) in measured.iter().enumerate() {
        let Some(m) = m else { continue };
        let p = predictor.predict(j, m.feed_mm_s);
        let (band, value, max) = match quantity {
            Quantity::ContourError => (p.contour_error_um, Some(m.contour_error_um), maxima[j].0),
            Quantity::Torque => (p.torque_nm, m.torque_nm, maxima[j].1),
        };
        let Some(value) = value else { continue };
        let lower = band.mean - 3.0 * band.sigma;
        x.push(s[j]);
        // A contour error is a distance: a linear model's mean below 0 is drawn at 0, as
        // its band is.
        mean.push((
            s[j],
            match quantity {
                Quantity::ContourError => band.mean.max(0.0),
                Quantity::Torque => band.mean,
            },
        ));
        lo.push(match quantity {
            Quantity::ContourError => lower.max(0.0),
            Quantity::Torque => lower,
        });
        hi.push(band.bound());
        meas.push((s[j], value));
        peak.push((s[j], max));
    }
    let series = |label: &str, points| Series {
        label: label.into(),
        points,
    };
    LineChart {
        x_label: "s (mm)".into(),
        series: vec![
            series("measured (mean at point)", meas),
            series("predicted mean", mean),
            series("measured peak", peak),
        ],
        shade: Some(Shade {
            label: "±3σ".into(),
            x,
            lower: lo,
            upper: hi,
        }),
        ..Default::default()
    }
}

/// The part's name for a chart's title: the file stem of the program's path (`samples/gear.nc`
/// → `gear`), or the name itself when it has none.
pub fn part_stem(part: &str) -> &str {
    std::path::Path::new(part)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(part)
}

/// Cycle time per pass against the conservative program (Fig. 16).
pub fn cycle_time_chart(report: &CampaignReport) -> BarChart {
    BarChart {
        title: format!(
            "{} ({}): cycle time per pass",
            part_stem(&report.part),
            report.strategy
        ),
        x_label: "pass".into(),
        y_label: "cycle time (s)".into(),
        categories: report.passes.iter().map(|p| p.id.to_string()).collect(),
        series: vec![
            (
                report.strategy.to_string(),
                report.passes.iter().map(|p| p.cycle_time_s).collect(),
            ),
            (
                "conservative".into(),
                report
                    .passes
                    .iter()
                    .map(|p| p.conservative_time_s)
                    .collect(),
            ),
        ],
    }
}

/// The files a campaign writes into each `pass_NN/` folder.
const PASS_FILES: [&str; 7] = [
    "trajectory.csv",
    "log.csv",
    "points.csv",
    "model.json",
    "feed.svg",
    "contour_error.svg",
    "torque.svg",
];

/// Removes what an earlier campaign wrote into `dir`'s `pass_NN/` folders (only the files a
/// campaign writes, and the folder once empty), so a re-run with fewer passes, `--no-csv` or
/// `--no-plots` leaves no stale log for `repost` or `learn` to pick up.
fn remove_stale(dir: &Path) -> Result<(), CampaignError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let name = name.to_string_lossy();
        let is_pass = name
            .strip_prefix("pass_")
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
        if !is_pass || !e.path().is_dir() {
            continue;
        }
        for f in PASS_FILES {
            let path = e.path().join(f);
            match std::fs::remove_file(&path) {
                Err(source) if source.kind() != std::io::ErrorKind::NotFound => {
                    return Err(CampaignError::Write { path, source });
                }
                _ => {}
            }
        }
        // Only an empty folder goes; one holding the user's own files stays.
        let _ = std::fs::remove_dir(e.path());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expected_violations_sum_each_cells_tail_over_the_limit() {
        let band = |mean: f64, sigma: f64| learn::Band {
            mean,
            sigma,
            ..learn::Band::default()
        };
        let cell = |c: learn::Band, t: learn::Band| PointCheck {
            s_mm: 0.0,
            row: None,
            cell: Some((
                (0.0, 0.0, 5.0),
                PointPrediction {
                    contour_error_um: c,
                    torque_nm: t,
                },
            )),
        };
        let checks = vec![
            // Contour error at its 3σ bound (15 = 9 + 3·2); torque at its mean.
            cell(band(9.0, 2.0), band(0.075, 0.003)),
            // Far under both limits.
            cell(band(3.0, 1.0), band(0.03, 0.002)),
            // An unknown band and a cell the log never sampled add nothing.
            cell(band(9.0, f64::INFINITY), band(0.03, f64::NAN)),
            PointCheck {
                s_mm: 1.0,
                row: None,
                cell: None,
            },
        ];
        let e = expected_violations(&checks, (15.0, 0.075));
        let tail3 = 0.5 * libm::erfc(3.0 / std::f64::consts::SQRT_2);
        let tail12 = 0.5 * libm::erfc(12.0 / std::f64::consts::SQRT_2);
        assert!((e.contour_error - (tail3 + tail12)).abs() < 1e-15, "{e:?}");
        assert!((e.torque - 0.5).abs() < 1e-12, "{e:?}");
        assert_eq!(expected_violations(&[], (15.0, 0.075)).total(), 0.0);
    }

    #[test]
    fn point_maxima_keep_each_cells_peaks_and_highest_reference_feed() {
        use crate::geom::path::{PathSettings, Piece};
        let path = GeomPath::new(
            vec![Piece::line([0.0, 0.0], [10.0, 0.0])],
            PathSettings::default(),
        );
        // 5 mm/s up to s = 4 mm, then 10 mm/s; 1 kHz; 2 µm off the path, 6 µm at s = 9 mm.
        let (mut rows, mut s_ref) = (Vec::new(), Vec::new());
        let (mut t, mut s) = (0.0, 0.0);
        while s <= 10.0 {
            let off_mm = if (s - 9.0f64).abs() < 0.006 {
                0.006
            } else {
                0.002
            };
            rows.push(twin::LogRow {
                t_s: t,
                x_ref_mm: s,
                y_ref_mm: 0.0,
                z_ref_mm: 0.0,
                x_mm: s,
                y_mm: off_mm,
                z_mm: 0.0,
                spindle_torque_nm: 0.02 + 0.001 * s,
                spindle_rpm: 10000.0,
            });
            s_ref.push(s);
            t += 0.001;
            s += if s < 4.0 { 0.005 } else { 0.01 };
        }
        let log = twin::Log { rows };
        let m = point_maxima(&path, &log, &s_ref, &[0.0, 5.0, 10.0]);
        // Cells: s < 2.5, 2.5–7.5, over 7.5 mm.
        assert!((m[0].2 - 5.0).abs() < 1e-6, "{m:?}");
        assert!((m[1].2 - 10.0).abs() < 1e-6, "{m:?}");
        assert!(
            (m[0].0 - 2.0).abs() < 1e-6 && (m[2].0 - 6.0).abs() < 1e-6,
            "{m:?}"
        );
        assert!((m[1].1 - 0.0275).abs() < 1e-4, "{m:?}");
    }

    #[test]
    fn the_campaign_learns_window_maxima_with_the_peak_chip() {
        use learn::Feature::*;
        let s = CampaignSettings::default().learn;
        assert_eq!(s.locate.aggregate, learn::Aggregate::Max);
        assert_eq!(
            s.torque_features,
            [Feed, Curvature, FeedLoad, FeedChip, Intercept]
        );
        assert_eq!(s.contour_features.last(), Some(&Intercept));
        assert!(!s.contour_features.contains(&FeedChip));
    }

    #[test]
    fn a_rerun_leaves_no_stale_pass_files_and_keeps_the_users() {
        let dir = std::env::temp_dir().join(format!("feedopt-stale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for p in ["pass_03", "pass_12"] {
            std::fs::create_dir_all(dir.join(p)).unwrap();
            std::fs::write(dir.join(p).join("log.csv"), "old").unwrap();
            std::fs::write(dir.join(p).join("feed.svg"), "old").unwrap();
            std::fs::write(dir.join(p).join("points.csv"), "old").unwrap();
        }
        std::fs::write(dir.join("pass_12/notes.txt"), "mine").unwrap();
        std::fs::create_dir_all(dir.join("pass_x")).unwrap();
        std::fs::write(dir.join("pass_x/log.csv"), "not a campaign folder").unwrap();
        remove_stale(&dir).unwrap();
        assert!(!dir.join("pass_03").exists());
        assert!(!dir.join("pass_12/log.csv").exists());
        assert!(!dir.join("pass_12/feed.svg").exists());
        assert!(!dir.join("pass_12/points.csv").exists());
        assert!(dir.join("pass_12/notes.txt").exists());
        assert!(dir.join("pass_x/log.csv").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
