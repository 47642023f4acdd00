//! What a campaign reports (`report.json`) and the demo's summary (`summary.json`).

use super::protocol::{Mode, Strategy};
use crate::learn::Band;
use serde::Serialize;

/// Counts of measured limit violations: constraint points (of the 101 s*_j) where the
/// measurement exceeded the pass's limit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Violations {
    pub contour_error: usize,
    pub torque: usize,
}

impl Violations {
    pub fn total(&self) -> usize {
        self.contour_error + self.torque
    }

    pub fn add(&mut self, other: Violations) {
        self.contour_error += other.contour_error;
        self.torque += other.torque;
    }
}

/// The model's own expectation of [`Violations`]: per quantity, the sum over a pass's
/// constraint points of the probability, under the band the optimizer held the point's cell
/// to, that the cell's peak exceeds the limit. A 3σ bound that is calibrated and binding
/// expects 0.00135 of a violation per binding cell, so a measured count far under this
/// expectation says the bands are wider than the errors, one far over it narrower.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ExpectedViolations {
    pub contour_error: f64,
    pub torque: f64,
}

impl ExpectedViolations {
    pub fn total(&self) -> f64 {
        self.contour_error + self.torque
    }

    pub fn add(&mut self, other: ExpectedViolations) {
        self.contour_error += other.contour_error;
        self.torque += other.torque;
    }
}

/// How well the model predicted a pass before it was cut (only for passes with a model).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PredictionQuality {
    /// RMS over the sample points of predicted mean − measured contour error, µm.
    pub prediction_rms_contour_error_um: f64,
    /// RMS over the sample points of predicted mean − measured torque, N·m.
    pub prediction_rms_torque_nm: f64,
    /// Share of sample points (both quantities) where the measurement stayed under the 3σ bound.
    pub bound_coverage: f64,
    /// Mean over the sample points of the contour-error bound's half-width 3σ, µm, at the
    /// measured feed.
    pub bound_half_width_contour_error_um: f64,
    /// Share of the points' cell peaks (both quantities, the samples the violations count)
    /// under the bound the optimizer constrained, read at the cell's highest reference feed.
    pub constraint_coverage: f64,
    /// How the measured rows sit in the points' own bands (the rows `bound_coverage`
    /// counts), per quantity: a check of σ itself, where coverage only counts the tail.
    pub calibration: Calibration,
}

/// The measured rows of a pass standardized by their points' own bands, z = (measured −
/// mean) / σ at the measured feed, per quantity. A calibrated band gives z a mean near 0 and
/// a standard deviation near 1; a standard deviation under 1 is a σ wider than the errors it
/// covers (the bound costs feed for nothing), over 1 a narrower one (the 3σ bound covers
/// less than it claims).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Calibration {
    pub contour_error: ZStats,
    pub torque: ZStats,
}

/// The mean and standard deviation of standardized residuals z, and how many there were.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ZStats {
    pub z_mean: f64,
    pub z_sd: f64,
    pub points: usize,
}

impl ZStats {
    /// The statistics of `z` (non-finite values left out; zeros when none is left).
    pub fn of(z: impl IntoIterator<Item = f64>) -> ZStats {
        let (mut n, mut sum, mut sum_sq) = (0usize, 0.0, 0.0);
        for v in z.into_iter().filter(|v| v.is_finite()) {
            n += 1;
            sum += v;
            sum_sq += v * v;
        }
        ZStats::from_moments(n, sum, sum_sq)
    }

    /// The statistics of the union of the samples `parts` describe (each part weighted by
    /// its points): what `of` gives on all their z at once.
    pub fn pool<'a>(parts: impl IntoIterator<Item = &'a ZStats>) -> ZStats {
        let (mut n, mut sum, mut sum_sq) = (0usize, 0.0, 0.0);
        for p in parts {
            let k = p.points as f64;
            n += p.points;
            sum += k * p.z_mean;
            sum_sq += k * (p.z_sd * p.z_sd + p.z_mean * p.z_mean);
        }
        ZStats::from_moments(n, sum, sum_sq)
    }

    fn from_moments(n: usize, sum: f64, sum_sq: f64) -> ZStats {
        if n == 0 {
            return ZStats::default();
        }
        let mean = sum / n as f64;
        ZStats {
            z_mean: mean,
            z_sd: (sum_sq / n as f64 - mean * mean).max(0.0).sqrt(),
            points: n,
        }
    }
}

/// One pass of a campaign.
#[derive(Debug, Clone, Serialize)]
pub struct PassReport {
    pub id: usize,
    pub level: usize,
    pub index: usize,
    pub z_mm: f64,
    pub class: String,
    #[serde(flatten)]
    pub mode: Mode,
    pub length_mm: f64,
    pub cycle_time_s: f64,
    /// The same pass at the protocol's first-level share (paper: 40 %) of the kinematic limits,
    /// s.
    pub conservative_time_s: f64,
    /// The same pass at the conservative feed (that share of F_max) but 100 % of the acceleration
    /// and jerk limits, s: the baseline whose difference to the optimized pass is what the
    /// learned feed gains, apart from kinematic headroom.
    pub conservative_full_kinematics_time_s: f64,
    /// The planned time of the pass re-posted for the campaign's report controller, on that
    /// controller's model, s (see `CampaignSettings::report_controller`); none without one.
    pub controller_time_s: Option<f64>,
    pub max_contour_error_um: f64,
    pub contour_error_limit_um: f64,
    pub max_torque_nm: f64,
    pub torque_limit_nm: f64,
    pub violations: Violations,
    /// What the model expected of `violations` ([`ExpectedViolations`]); null on a pass no
    /// model predicted.
    pub expected_violations: Option<ExpectedViolations>,
    pub windows: usize,
    pub slp_iterations: usize,
    pub backups: usize,
    /// Time spent optimizing and learning this pass, s.
    pub compute_time_s: f64,
    #[serde(flatten)]
    pub prediction: Option<PredictionQuality>,
    /// Why a pass the protocol meant to optimize ran on the conservative profile instead:
    /// its optimized plan was slower than the conservative profile, broke a kinematic limit,
    /// or the optimizer gave up. A pass is never run slower than its conservative profile.
    pub fallback: Option<String>,
    /// The optimizer whose plan the pass was given (`caps` or `slp`; with `best`, the one it
    /// chose), whether it ran or fell back; null where no plan was made (a pass the protocol
    /// runs conservatively, an optimizer that gave up, controller execution).
    pub planned_by: Option<String>,
    /// The largest ratio, along that plan, of the model's 3σ bound (contour error or torque)
    /// to its limit, by the optimizer's exact check: above 1 where the model allowed no feed
    /// at or above the conservative one (the plan then holds the conservative feed there and
    /// the model predicts a violation). Null where no plan was made.
    pub predicted_bound_ratio: Option<f64>,
    /// Files written for this pass, relative to the campaign directory.
    pub files: Vec<String>,
    /// The oracle yardstick of the pass (`campaign --oracle` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<OracleSummary>,
}

/// A pass's oracle yardstick in a campaign report (see `oracle::PassYardstick`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OracleSummary {
    pub oracle_cycle_time_s: f64,
    pub kinematic_only_cycle_time_s: f64,
    /// What the twin measured on the oracle's optimum, and whether that is within the limits.
    pub max_contour_error_um: f64,
    pub max_torque_nm: f64,
    pub within_limits: bool,
    pub compute_time_s: f64,
}

/// Totals over a set of passes (a level or the part).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Totals {
    pub cycle_time_s: f64,
    pub conservative_time_s: f64,
    pub conservative_full_kinematics_time_s: f64,
    pub violations: Violations,
    /// The sum of the passes' [`PassReport::expected_violations`] (those with a model).
    pub expected_violations: ExpectedViolations,
    pub max_contour_error_ratio: f64,
    pub max_torque_ratio: f64,
    pub backups: usize,
    pub slp_iterations: usize,
    pub compute_time_s: f64,
    /// The sum of the passes' planned times on the report controller, s, when every pass
    /// has one (see [`PassReport::controller_time_s`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_time_s: Option<f64>,
    /// The sum of the passes' oracle yardsticks, when every pass has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_cycle_time_s: Option<f64>,
}

impl Totals {
    pub fn over<'a>(passes: impl IntoIterator<Item = &'a PassReport>) -> Totals {
        let mut t = Totals::default();
        let mut oracle = Some(0.0);
        let mut controller = Some(0.0);
        let mut any = false;
        for p in passes {
            any = true;
            controller = controller.zip(p.controller_time_s).map(|(sum, c)| sum + c);
            oracle = oracle
                .zip(p.oracle.as_ref())
                .map(|(sum, o)| sum + o.oracle_cycle_time_s);
            t.cycle_time_s += p.cycle_time_s;
            t.conservative_time_s += p.conservative_time_s;
            t.conservative_full_kinematics_time_s += p.conservative_full_kinematics_time_s;
            t.violations.add(p.violations);
            if let Some(e) = p.expected_violations {
                t.expected_violations.add(e);
            }
            t.max_contour_error_ratio = t
                .max_contour_error_ratio
                .max(p.max_contour_error_um / p.contour_error_limit_um);
            t.max_torque_ratio = t.max_torque_ratio.max(p.max_torque_nm / p.torque_limit_nm);
            t.backups += p.backups;
            t.slp_iterations += p.slp_iterations;
            t.compute_time_s += p.compute_time_s;
        }
        t.oracle_cycle_time_s = oracle.filter(|_| t.cycle_time_s > 0.0);
        t.controller_time_s = controller.filter(|_| any);
        t
    }
}

/// One level of a campaign.
#[derive(Debug, Clone, Serialize)]
pub struct LevelReport {
    pub level: usize,
    pub z_mm: f64,
    #[serde(flatten)]
    pub totals: Totals,
}

/// `report.json` of a campaign.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignReport {
    pub version: u32,
    pub part: String,
    pub program_fingerprint: String,
    pub machine: String,
    pub strategy: Strategy,
    /// `caps` or `slp` (see `pipeline::Optimizer`).
    pub optimizer: String,
    pub seed: u64,
    pub passes: Vec<PassReport>,
    pub levels: Vec<LevelReport>,
    pub total: Totals,
}

impl CampaignReport {
    /// Fills `levels` and `total` from `passes`.
    pub fn summarize(&mut self, level_z_mm: &[f64]) {
        self.levels = level_z_mm
            .iter()
            .enumerate()
            .map(|(level, &z_mm)| LevelReport {
                level,
                z_mm,
                totals: Totals::over(self.passes.iter().filter(|p| p.level == level)),
            })
            .collect();
        self.total = Totals::over(&self.passes);
    }
}

/// One row of the demo's `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SummaryRow {
    pub part: String,
    pub strategy: Strategy,
    pub total_time_s: f64,
    /// The planned time of the campaign's passes re-posted for the machine file's
    /// controller, on its model, s (see [`PassReport::controller_time_s`]); null when the
    /// campaign had no report controller.
    pub controller_time_s: Option<f64>,
    pub conservative_time_s: f64,
    /// The conservative feed with 100 % of A and J (see [`PassReport`]), s.
    pub conservative_full_kinematics_time_s: f64,
    pub violations: usize,
    /// What the models expected of `violations` (both quantities, [`ExpectedViolations`]).
    pub expected_violations: f64,
    pub max_contour_error_ratio: f64,
    pub max_torque_ratio: f64,
    pub compute_time_s: f64,
    /// Passes the protocol meant to optimize that ran on the conservative profile instead
    /// (see [`PassReport::fallback`]).
    pub fallbacks: usize,
    /// The lowest and the mean over the passes cut with a model of
    /// [`PredictionQuality::bound_coverage`] (share, 0..1); null when no pass had a model.
    pub min_bound_coverage: Option<f64>,
    pub mean_bound_coverage: Option<f64>,
    /// The lowest [`PredictionQuality::bound_coverage`] over the optimized passes (the
    /// passes whose feed the bound chose); null without one.
    pub min_optimized_bound_coverage: Option<f64>,
    /// The lowest [`PredictionQuality::constraint_coverage`] over the optimized passes; null
    /// without one.
    pub min_optimized_constraint_coverage: Option<f64>,
    /// The mean over the optimized finishing passes of
    /// [`PredictionQuality::bound_half_width_contour_error_um`], µm; null without one.
    pub finishing_bound_half_width_um: Option<f64>,
    /// [`SummaryRow::finishing_bound_half_width_um`] over the measured spread of the same
    /// passes: the mean over them of 3 × [`PredictionQuality::prediction_rms_contour_error_um`]
    /// (the 3σ spread of the measured points about the model's mean at the measured feed).
    /// 1 is a bound exactly as wide as the errors it covers; issue 15 asks for at most 2.
    /// Null without an optimized finishing pass.
    pub finishing_bound_width_to_spread: Option<f64>,
    /// [`PredictionQuality::calibration`] pooled over the optimized passes (every point's z
    /// at once); null without one.
    pub optimized_calibration: Option<Calibration>,
    /// The cycle time of the campaign's last level, s.
    pub last_level_time_s: f64,
    /// The oracle's time of the same level (the sum over its passes of
    /// `oracle::PassYardstick::oracle_cycle_time_s`), s; null when the oracle did not run.
    pub oracle_last_level_time_s: Option<f64>,
    /// (last_level_time_s − oracle_last_level_time_s) / oracle_last_level_time_s, in %.
    pub last_level_vs_oracle: Option<f64>,
    /// How many of the oracle's passes of that level the twin confirmed within the limits
    /// (`within_limits`), of how many.
    pub oracle_last_level_confirmed: Option<usize>,
    pub oracle_last_level_passes: Option<usize>,
}

/// The oracle's side of the demo's last-level comparison: one part's last level, each pass
/// optimized with the oracle (see [`super::oracle::yardstick`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LastLevelOracle {
    /// The sum of the passes' oracle cycle times, s.
    pub time_s: f64,
    pub passes: usize,
    /// Passes the twin confirmed within the limits.
    pub confirmed: usize,
}

impl LastLevelOracle {
    /// The sum over `yardsticks`, the passes of one level.
    pub fn of(yardsticks: &[super::oracle::PassYardstick]) -> LastLevelOracle {
        LastLevelOracle {
            time_s: yardsticks.iter().map(|y| y.oracle_cycle_time_s).sum(),
            passes: yardsticks.len(),
            confirmed: yardsticks.iter().filter(|y| y.within_limits).count(),
        }
    }
}

/// The lowest and the mean of `values`, none when empty.
fn min_mean(values: &[f64]) -> (Option<f64>, Option<f64>) {
    if values.is_empty() {
        return (None, None);
    }
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    (
        Some(min),
        Some(values.iter().sum::<f64>() / values.len() as f64),
    )
}

impl SummaryRow {
    /// The row of `report`, without the oracle (see [`SummaryRow::with_oracle`]).
    pub fn of(report: &CampaignReport) -> SummaryRow {
        let coverage: Vec<f64> = report
            .passes
            .iter()
            .filter_map(|p| p.prediction.map(|q| q.bound_coverage))
            .collect();
        let (min_bound_coverage, mean_bound_coverage) = min_mean(&coverage);
        let optimized: Vec<PredictionQuality> = report
            .passes
            .iter()
            .filter(|p| p.mode == Mode::Optimized)
            .filter_map(|p| p.prediction)
            .collect();
        let lowest = |f: fn(&PredictionQuality) -> f64| {
            min_mean(&optimized.iter().map(f).collect::<Vec<_>>()).0
        };
        let finishing: Vec<PredictionQuality> = report
            .passes
            .iter()
            .filter(|p| p.class == "finishing" && p.mode == Mode::Optimized)
            .filter_map(|p| p.prediction)
            .collect();
        let width = min_mean(
            &finishing
                .iter()
                .map(|q| q.bound_half_width_contour_error_um)
                .collect::<Vec<_>>(),
        )
        .1;
        let spread = min_mean(
            &finishing
                .iter()
                .map(|q| Band::K_SIGMA * q.prediction_rms_contour_error_um)
                .collect::<Vec<_>>(),
        )
        .1;
        SummaryRow {
            fallbacks: report
                .passes
                .iter()
                .filter(|p| p.fallback.is_some())
                .count(),
            min_bound_coverage,
            mean_bound_coverage,
            min_optimized_bound_coverage: lowest(|q| q.bound_coverage),
            min_optimized_constraint_coverage: lowest(|q| q.constraint_coverage),
            finishing_bound_half_width_um: width,
            finishing_bound_width_to_spread: width
                .zip(spread)
                .and_then(|(w, s)| (s > 0.0).then(|| w / s)),
            optimized_calibration: (!optimized.is_empty()).then(|| Calibration {
                contour_error: ZStats::pool(optimized.iter().map(|q| &q.calibration.contour_error)),
                torque: ZStats::pool(optimized.iter().map(|q| &q.calibration.torque)),
            }),
            last_level_time_s: report.levels.last().map_or(0.0, |l| l.totals.cycle_time_s),
            oracle_last_level_time_s: None,
            last_level_vs_oracle: None,
            oracle_last_level_confirmed: None,
            oracle_last_level_passes: None,
            part: report.part.clone(),
            strategy: report.strategy,
            total_time_s: report.total.cycle_time_s,
            controller_time_s: report.total.controller_time_s,
            conservative_time_s: report.total.conservative_time_s,
            conservative_full_kinematics_time_s: report.total.conservative_full_kinematics_time_s,
            violations: report.total.violations.total(),
            expected_violations: report.total.expected_violations.total(),
            max_contour_error_ratio: report.total.max_contour_error_ratio,
            max_torque_ratio: report.total.max_torque_ratio,
            compute_time_s: report.total.compute_time_s,
        }
    }

    /// The row with the oracle's time of the same last level beside the campaign's.
    pub fn with_oracle(self, oracle: &LastLevelOracle) -> SummaryRow {
        let gap = 100.0 * (self.last_level_time_s - oracle.time_s) / oracle.time_s.max(1e-12);
        SummaryRow {
            oracle_last_level_time_s: Some(oracle.time_s),
            last_level_vs_oracle: Some(gap),
            oracle_last_level_confirmed: Some(oracle.confirmed),
            oracle_last_level_passes: Some(oracle.passes),
            ..self
        }
    }
}

/// The demo's table: per part, both strategies, the reduction of pass-to-pass against
/// level-to-level and against the all-conservative program, violations, and compute time
/// against machining time saved.
pub fn summary_table(rows: &[SummaryRow]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<10} {:<15} {:>10} {:>10} {:>14} {:>10} {:>14} {:>10} {:>10} {:>8} {:>10} {:>10} {:>11} {:>10} {:>10}",
        "part",
        "strategy",
        "time (s)",
        "ctrl (s)",
        "conserv. (s)",
        "vs cons.",
        "full A,J (s)",
        "vs full",
        "vs l2l",
        "viol.",
        "compute s",
        "saved s",
        "last lvl s",
        "oracle s",
        "vs oracle"
    );
    let pct = |t: f64, base: f64| 100.0 * (t - base) / base.max(1e-12);
    for row in rows {
        let l2l = rows
            .iter()
            .find(|r| r.part == row.part && r.strategy == Strategy::LevelToLevel)
            .map(|r| r.total_time_s);
        let vs_l2l = match (row.strategy, l2l) {
            (Strategy::PassToPass, Some(t)) if t > 0.0 => {
                format!("{:+.1} %", pct(row.total_time_s, t))
            }
            _ => "".into(),
        };
        let _ = writeln!(
            out,
            "{:<10} {:<15} {:>10.1} {:>10} {:>14.1} {:>8.1} % {:>14.1} {:>8.1} % {:>10} {:>8} {:>10.1} {:>10.1} {:>11.1} {:>10} {:>10}",
            row.part,
            row.strategy.to_string(),
            row.total_time_s,
            row.controller_time_s
                .map_or("-".to_string(), |t| format!("{t:.1}")),
            row.conservative_time_s,
            pct(row.total_time_s, row.conservative_time_s),
            row.conservative_full_kinematics_time_s,
            pct(row.total_time_s, row.conservative_full_kinematics_time_s),
            vs_l2l,
            row.violations,
            row.compute_time_s,
            row.conservative_time_s - row.total_time_s,
            row.last_level_time_s,
            row.oracle_last_level_time_s
                .map_or("-".to_string(), |t| format!("{t:.1}")),
            row.last_level_vs_oracle
                .map_or("-".to_string(), |g| format!("{g:+.1} %")),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pass(level: usize, time: f64, err: f64, viol: usize) -> PassReport {
        PassReport {
            id: 0,
            level,
            index: 0,
            z_mm: -1.5,
            class: "roughing".into(),
            mode: Mode::Optimized,
            length_mm: 10.0,
            cycle_time_s: time,
            conservative_time_s: 2.0 * time,
            conservative_full_kinematics_time_s: 1.5 * time,
            controller_time_s: Some(1.2 * time),
            max_contour_error_um: err,
            contour_error_limit_um: 45.0,
            max_torque_nm: 0.05,
            torque_limit_nm: 0.075,
            violations: Violations {
                contour_error: viol,
                torque: 0,
            },
            expected_violations: (level > 0).then_some(ExpectedViolations {
                contour_error: 0.25,
                torque: 0.5,
            }),
            windows: 3,
            slp_iterations: 9,
            backups: 1,
            compute_time_s: 0.01,
            prediction: None,
            fallback: None,
            planned_by: None,
            predicted_bound_ratio: None,
            files: vec![],
            oracle: None,
        }
    }

    #[test]
    fn totals_and_table() {
        let mut r = CampaignReport {
            version: 1,
            part: "airfoil".into(),
            program_fingerprint: "0".into(),
            machine: "nomad3".into(),
            strategy: Strategy::PassToPass,
            optimizer: "caps".into(),
            seed: 1,
            passes: vec![pass(0, 10.0, 20.0, 0), pass(1, 5.0, 50.0, 2)],
            levels: vec![],
            total: Totals::default(),
        };
        r.summarize(&[-1.5, -3.0]);
        assert_eq!(r.levels.len(), 2);
        assert_eq!(r.total.cycle_time_s, 15.0);
        assert_eq!(r.total.violations.total(), 2);
        // Expected violations sum over the passes a model predicted (the second), and are
        // null on the others.
        assert_eq!(r.total.expected_violations.total(), 0.75);
        assert!((r.total.max_contour_error_ratio - 50.0 / 45.0).abs() < 1e-12);
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["passes"][0]["mode"], "optimized");
        assert_eq!(json["strategy"], "pass-to-pass");
        assert!(json["passes"][0]["expected_violations"].is_null());
        assert_eq!(json["passes"][1]["expected_violations"]["torque"], 0.5);
        assert_eq!(SummaryRow::of(&r).expected_violations, 0.75);
        let mut l2l = SummaryRow::of(&r);
        l2l.strategy = Strategy::LevelToLevel;
        l2l.total_time_s = 20.0;
        let table = summary_table(&[SummaryRow::of(&r), l2l]);
        assert!(table.contains("-25.0 %"), "{table}");
        assert!(table.contains("-50.0 %"), "{table}");
        // The controller's planned time sums over the passes and has its own column.
        assert_eq!(r.total.controller_time_s, Some(18.0));
        assert_eq!(json["total"]["controller_time_s"], 18.0);
        assert!(
            table.contains("ctrl (s)") && table.contains(" 18.0 "),
            "{table}"
        );
        let mut none = r.clone();
        none.passes[1].controller_time_s = None;
        none.summarize(&[-1.5, -3.0]);
        assert_eq!(none.total.controller_time_s, None);
        assert!(summary_table(&[SummaryRow::of(&none)]).contains(" - "));
        // The oracle's fields appear only when it ran, and sum only over a complete set.
        assert!(json["passes"][0].get("oracle").is_none());
        assert!(json["total"].get("oracle_cycle_time_s").is_none());
        let o = OracleSummary {
            oracle_cycle_time_s: 4.0,
            kinematic_only_cycle_time_s: 3.9,
            max_contour_error_um: 10.0,
            max_torque_nm: 0.05,
            within_limits: true,
            compute_time_s: 1.0,
        };
        r.passes[0].oracle = Some(o);
        r.summarize(&[-1.5, -3.0]);
        assert_eq!(r.levels[0].totals.oracle_cycle_time_s, Some(4.0));
        assert_eq!(r.total.oracle_cycle_time_s, None);
        r.passes[1].oracle = Some(o);
        r.summarize(&[-1.5, -3.0]);
        assert_eq!(r.total.oracle_cycle_time_s, Some(8.0));
    }

    #[test]
    fn the_summary_sets_the_last_level_against_the_oracle() {
        let mut finishing = pass(1, 4.0, 10.0, 0);
        finishing.class = "finishing".into();
        finishing.prediction = Some(PredictionQuality {
            bound_coverage: 0.98,
            bound_half_width_contour_error_um: 6.0,
            prediction_rms_contour_error_um: 1.5,
            constraint_coverage: 0.97,
            ..Default::default()
        });
        let mut rough = pass(1, 6.0, 20.0, 0);
        rough.mode = Mode::Conservative { percent: 40.0 };
        rough.prediction = Some(PredictionQuality {
            bound_coverage: 1.0,
            bound_half_width_contour_error_um: 30.0,
            constraint_coverage: 0.5,
            ..Default::default()
        });
        finishing.prediction.as_mut().unwrap().calibration.torque = ZStats::of([1.0, -1.0]);
        rough.prediction.as_mut().unwrap().calibration.torque = ZStats::of([5.0]);
        rough.fallback = Some("slower".into());
        let mut r = CampaignReport {
            version: 1,
            part: "tensile".into(),
            program_fingerprint: "0".into(),
            machine: "nomad3".into(),
            strategy: Strategy::PassToPass,
            optimizer: "caps".into(),
            seed: 2,
            passes: vec![pass(0, 10.0, 20.0, 0), finishing, rough],
            levels: vec![],
            total: Totals::default(),
        };
        r.summarize(&[-1.5, -3.0]);
        let row = SummaryRow::of(&r);
        assert_eq!(row.last_level_time_s, 10.0);
        assert_eq!(row.fallbacks, 1);
        assert_eq!(row.min_bound_coverage, Some(0.98));
        assert!((row.mean_bound_coverage.unwrap() - 0.99).abs() < 1e-12);
        // Only the optimized finishing pass counts for the finishing bound's width, and
        // only optimized passes for the optimized coverage.
        assert_eq!(row.finishing_bound_half_width_um, Some(6.0));
        assert_eq!(row.finishing_bound_width_to_spread, Some(6.0 / 4.5));
        assert_eq!(row.min_optimized_bound_coverage, Some(0.98));
        assert_eq!(row.min_optimized_constraint_coverage, Some(0.97));
        // Calibration pools only the optimized passes' points.
        let cal = row.optimized_calibration.unwrap();
        assert_eq!(
            (cal.torque.z_mean, cal.torque.z_sd, cal.torque.points),
            (0.0, 1.0, 2)
        );
        assert_eq!(cal.contour_error.points, 0);
        assert_eq!(row.last_level_vs_oracle, None);
        assert!(summary_table(std::slice::from_ref(&row)).contains("vs oracle"));
        let oracle = LastLevelOracle {
            time_s: 8.0,
            passes: 2,
            confirmed: 1,
        };
        let row = row.with_oracle(&oracle);
        assert_eq!(row.oracle_last_level_time_s, Some(8.0));
        assert_eq!(row.last_level_vs_oracle, Some(25.0));
        assert_eq!(
            (
                row.oracle_last_level_confirmed,
                row.oracle_last_level_passes
            ),
            (Some(1), Some(2))
        );
        let table = summary_table(std::slice::from_ref(&row));
        assert!(
            table.contains("+25.0 %") && table.contains("8.0"),
            "{table}"
        );
        let json = serde_json::to_value(&row).unwrap();
        assert_eq!(json["last_level_vs_oracle"], 25.0);
        assert_eq!(json["oracle_last_level_time_s"], 8.0);
        // Without a model on any pass the coverage is unknown, not 0.
        let mut plain = r.clone();
        plain.passes.iter_mut().for_each(|p| p.prediction = None);
        let row = SummaryRow::of(&plain);
        assert_eq!(
            (row.min_bound_coverage, row.finishing_bound_half_width_um),
            (None, None)
        );
        assert_eq!(
            (
                row.min_optimized_bound_coverage,
                row.finishing_bound_width_to_spread
            ),
            (None, None)
        );
        assert_eq!(row.optimized_calibration, None);
    }

    #[test]
    fn z_statistics_pool_to_those_of_all_the_points() {
        let (a, b) = ([0.5, -1.0, 2.0], [3.0, 1.0]);
        let all = ZStats::of(a.iter().chain(&b).copied());
        let pooled = ZStats::pool(&[ZStats::of(a), ZStats::of(b)]);
        assert_eq!(all.points, 5);
        assert!((all.z_mean - 1.1).abs() < 1e-12, "{all:?}");
        // Population variance of the five values: mean of squares 15.25 / 5 − 1.1².
        assert!(
            (all.z_sd - (15.25f64 / 5.0 - 1.21).sqrt()).abs() < 1e-12,
            "{all:?}"
        );
        assert!((pooled.z_mean - all.z_mean).abs() < 1e-12);
        assert!((pooled.z_sd - all.z_sd).abs() < 1e-12);
        assert_eq!(pooled.points, 5);
        // Non-finite z (a band without σ) are left out; none left is all zeros.
        assert_eq!(ZStats::of([f64::NAN, 2.0]).points, 1);
        assert_eq!(ZStats::of([f64::INFINITY]), ZStats::default());
        assert_eq!(ZStats::pool(&[]), ZStats::default());
    }
}
