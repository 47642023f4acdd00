//! The feedrate optimizer (paper Sec. 3): the fastest progress s(t) along a pass under
//! kinematic limits and the learned models' credible bounds.
//!
//! # Problem (Eq. 19)
//!
//! For each window of N_w samples (T_s = 1 ms; 100 by default, the paper's 200 at half its
//! knot interval, see [`OptimSettings::cp_interval_samples`]) after the committed part,
//!
//! ```text
//! max Σ_k s(k)   s.t.  s non-decreasing,  0 ≤ D[s]/T_s ≤ F_max,
//!                      |D²[x_d(s)]|/T_s², |D²[y_d(s)]|/T_s², |D²[s]|/T_s² ≤ A_max,
//!                      |D³[x_d(s)]|/T_s³, |D³[y_d(s)]|/T_s³, |D³[s]|/T_s³ ≤ J_max,
//!                      ε̂_j + 3σ_ε,j ≤ E_max(class),  τ̂_j + 3σ_τ,j ≤ T_max   at the points s*_j
//! ```
//!
//! with s(t) a uniform B-spline (Eq. 22, [`bspline`]), the constraints linearized about an
//! equilibrium and solved as a sequence of LPs ([`slp`]), the first N_w/2 samples committed
//! and the window slid. The first equilibrium of a window is the previous window's solution
//! (warm start; the paper's backup profile when [`OptimSettings::warm_start`] is off and for
//! the first window); the SLP stops when rms(s_opt − s_eq) ≤ 10⁻⁶ (s normalized), after 20
//! iterations, or on infeasibility, when the backup ([`backup`]) is committed instead.
//! The contour ends when the window's last sample passes (1 − 10⁻⁶) L; the remaining control
//! points are set to L, so the trajectory starts and ends at rest and ends exactly at L.
//!
//! # Units
//!
//! Inside the optimizer s is arc length in **mm** (`s_mm`), not the paper's normalized
//! progress; the two tolerances that the paper states for normalized s (SLP rms and end) are
//! applied to s / L. Time in s, feed mm/s, acceleration mm/s², jerk mm/s³, contour error µm,
//! torque N·m.
//!
//! # Oracle mode
//!
//! [`optimize_pass`] takes any [`Predictor`]. The "oracle" yardstick is a `Predictor` whose
//! bands are the twin's measured response at the pass's points (σ = 0, or the spread of
//! repeated runs), interpolated between runs at several feeds; it is built from twin logs by
//! `campaign::oracle` and passed here like a learned model. Nothing in this module knows the
//! twin.

pub mod backup;
pub mod bspline;
pub mod caps;
pub mod check;
pub mod lp;
mod profile;
mod reference;
pub mod slowdown;
pub mod slp;
pub mod yardstick;

pub use check::{Check, Ratios, Violation};
pub use slp::WindowStatus;

use crate::geom::passes::PassClass;
use crate::geom::path::Path;
use crate::learn::Predictor;
use crate::limits::{LimitError, Limits};
use crate::traj::{TrajSample, Trajectory};
use backup::{BackupLimits, State};
use bspline::Basis;
use check::{CheckInput, Scales, kinematic_ratios};
use reference::Reference;
use serde::Serialize;
use std::time::Instant;

/// Least model feed cap the SLP's rows and backup use, as a share of F_max: lower, the
/// backup would crawl past a point for seconds. (The geometric caps have their own floor,
/// where they are found by sampling.)
const MIN_CAP_SHARE: f64 = 0.02;

/// Finest grid of the SLP's geometric guide caps, mm: a low cap holds over a cell or two, so
/// at a sharp corner (a crawl under 1 mm/s) each µm of cell costs ms. On the cap planner's
/// 20 µm grid the gear's tooth roots took 70–160 ms longer each than the reference.
const GUIDE_STEP_MM: f64 = 0.002;

/// The guide grid is coarser (up to `caps::CAP_STEP_MM`) where the braking distance from
/// F_max spans more than this many of its cells: the braking envelope's work grows with the
/// cells per braking distance (a slow machine brakes over metres, not the Nomad's 0.3 mm).
const GUIDE_REACH_CELLS: f64 = 250.0;

/// Shares of the machine's acceleration and jerk limits the caps' braking envelope assumes.
/// The acceleration keeps a margin for the normal acceleration in a curve and for the
/// quartic spline's rounding of a brake's corners; the jerk needs none (the caps at
/// curvature steps keep their own): at 0.8 the brakes before the gear's tooth roots started
/// early, 0.2-0.5 % of its passes' cycle times at the real J.
const ENVELOPE_ACC_SHARE: f64 = 0.8;
const ENVELOPE_JERK_SHARE: f64 = 1.0;

/// The share of A_max the in-brake caps (the LP's cap rows inside a window) assume where the
/// jerk limit turns the acceleration within a knot interval (A_max / J_max under it, as at
/// J = 10⁹ mm/s³): the time-optimal brake before each of the gear's tooth roots is at the
/// full A_max from its first sample, and at 0.8 A_max the plan braked at 400 mm/s² where the
/// reference brakes at 500, 3–4 ms per root (with the dip between a root's two corners, 0.2 %
/// of each gear pass's cycle time). Higher still, the windows' plans hug the exact limits
/// and more SLP iterations follow (1.0: 40 % more pivots) for no less time. At the real J the
/// brake's jerk-limited ends are long against the knots, and 0.95 took 0.1 % longer on the
/// gear's pass 0: the caps keep `ENVELOPE_ACC_SHARE` there.
const FAST_JERK_IN_BRAKE_ACC_SHARE: f64 = 0.95;

/// Optimizer settings; the defaults are the paper's (Sec. 4.2), but for the knots and the
/// window (see `cp_interval_samples`).
#[derive(Debug, Clone, PartialEq)]
pub struct OptimSettings {
    /// Sampling time T_s, s. Default 0.001.
    pub ts_s: f64,
    /// Samples per control-point interval. Default 5 (200 Hz control points at 1 kHz; the
    /// paper's 100 Hz round the corners of each brake's acceleration over 20 ms: the gear's
    /// passes took 0.7–1.1 % longer than the jerk-limited reference at the machine's J, 0.4–
    /// 0.6 % more than with 5 ms knots, at no less compute with the window halved).
    pub cp_interval_samples: usize,
    /// Degree of the B-spline. Default 4 (order 5, the paper's "fifth order").
    pub degree: usize,
    /// Window N_w, samples. Default 100 (the paper's 200 at twice the knot interval: the same
    /// 20 points a window, so the same LP size).
    pub window_samples: usize,
    /// Samples committed per window. Default 50 (N_w / 2).
    pub commit_samples: usize,
    /// Where the jerk limit turns the acceleration from 0 to A_max in under
    /// [`FAST_JERK_KNOT_SAMPLES`] samples (A_max / J_max, a machine whose jerk hardly limits),
    /// knots every that many samples and windows of [`FAST_JERK_WINDOW_SAMPLES`], when the
    /// settings' own knots are coarser. Default true. (The time-optimal profile then turns
    /// its acceleration from −A_max to +A_max within a sample at each sharp corner; 5 ms knots
    /// took 10 ms a turn, 0.55 % of the gear's cycle time at J = 10⁹ mm/s³, 2 ms knots 0.35 %.)
    pub fast_jerk_knots: bool,
    /// SLP stop: rms(s_opt − s_eq) with s normalized. Default 1e-6.
    pub rms_tol: f64,
    /// SLP iteration limit. Default 20.
    pub max_slp_iterations: usize,
    /// End of contour: the last point passes 1 − this (s normalized). Default 1e-6.
    pub end_tol: f64,
    /// Cutoff of the backup fit (Eq. 32), Hz. Default 10.
    pub backup_cutoff_hz: f64,
    /// Start each window's SLP from the previous window's solution. Default true.
    pub warm_start: bool,
    /// Give the LP only rows that can bind, adding violated ones and re-solving. Default true.
    pub row_generation: bool,
    /// Rows at or above this share of their limit at the equilibrium are given to the LP
    /// from the start (the violated others are added after each solve). Default 0.9.
    pub row_threshold: f64,
    /// Damp the SLP with a trust region that shrinks when steps stop shrinking. Default true.
    pub trust_region: bool,
    /// An iterate is exactly feasible when no exact ratio exceeds 1 + this. Default 1e-3.
    pub accept_tol: f64,
    /// Line–line vertices turning less than this are rounded in the reference
    /// (`reference` module doc), degrees. Default 15, the path's corner angle.
    pub corner_deg: f64,
    /// Longest chord of a smooth run the reference follows by its smoothed tangent, mm.
    /// Default 1.0, the path's fine-chord length.
    pub fine_chord_mm: f64,
    /// Give up when the trajectory is longer than this many times the pass at the
    /// conservative feed (plus 10 s). Default 50.
    pub max_duration_factor: f64,
    /// Give the LP the geometric feed caps of the reference as rows (`slp::feed_cap_rows`).
    /// Default true.
    pub feed_caps: bool,
    /// The window LP's solver. Default [`LpSolver::ActiveSet`].
    pub lp_solver: LpSolver,
    /// Give up when the windows of the pass have taken more SLP iterations than this in all
    /// (checked after each window, the last included). Default: no limit. A caller that must finish in bounded
    /// time (the campaign) sets it and falls back to the conservative profile. The budget
    /// counts iterations, not seconds, so that the same input gives the same result on any
    /// machine under any load; an iteration's compute is bounded (its LPs by their pivot
    /// limit), so compute time stays bounded too.
    pub max_pass_iterations: usize,
}

impl Default for OptimSettings {
    fn default() -> Self {
        OptimSettings {
            ts_s: 1e-3,
            cp_interval_samples: 5,
            degree: 4,
            window_samples: 100,
            commit_samples: 50,
            fast_jerk_knots: true,
            rms_tol: 1e-6,
            max_slp_iterations: 20,
            end_tol: 1e-6,
            backup_cutoff_hz: 10.0,
            warm_start: true,
            row_generation: true,
            row_threshold: 0.9,
            trust_region: true,
            accept_tol: 1e-3,
            max_duration_factor: 50.0,
            max_pass_iterations: usize::MAX,
            lp_solver: LpSolver::ActiveSet,
            feed_caps: true,
            corner_deg: 15.0,
            fine_chord_mm: 1.0,
        }
    }
}

impl OptimSettings {
    /// The defaults with the paper's knots and window (Sec. 4.2): control points every 10 ms,
    /// windows of 200 samples of which 100 are committed, on every machine.
    pub fn paper_knots() -> Self {
        OptimSettings {
            cp_interval_samples: 10,
            window_samples: 200,
            commit_samples: 100,
            fast_jerk_knots: false,
            ..OptimSettings::default()
        }
    }

    /// Checks the settings, naming the first bad one.
    pub fn validate(&self) -> Result<(), OptimError> {
        let bad = |m: &str| Err(OptimError::Settings(m.to_string()));
        let pos = [
            ("ts_s", self.ts_s),
            ("rms_tol", self.rms_tol),
            ("end_tol", self.end_tol),
            ("backup_cutoff_hz", self.backup_cutoff_hz),
            ("accept_tol", self.accept_tol),
            ("max_duration_factor", self.max_duration_factor),
            ("corner_deg", self.corner_deg),
            ("fine_chord_mm", self.fine_chord_mm),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return bad(&format!(
                    "`{name}` must be a positive finite number, got {v}"
                ));
            }
        }
        if !(1..=7).contains(&self.degree) {
            return bad(&format!("`degree` must be 1..=7, got {}", self.degree));
        }
        let nc = self.cp_interval_samples;
        if nc == 0 || self.commit_samples == 0 || !self.commit_samples.is_multiple_of(nc) {
            return bad("`commit_samples` must be a positive multiple of `cp_interval_samples`");
        }
        if !self.window_samples.is_multiple_of(nc)
            || self.window_samples < self.commit_samples
            || self.window_samples > 60_000
        {
            return bad(
                "`window_samples` must be a multiple of `cp_interval_samples`, at least `commit_samples` and at most 60000",
            );
        }
        if self.max_slp_iterations == 0 {
            return bad("`max_slp_iterations` must be at least 1");
        }
        if self.max_pass_iterations == 0 {
            return bad("`max_pass_iterations` must be at least 1");
        }
        if !(self.row_threshold.is_finite() && self.row_threshold <= 1.0) {
            return bad("`row_threshold` must be a finite number at most 1");
        }
        Ok(())
    }

    /// The settings a pass under `limits` is optimized with: these, or with
    /// [`OptimSettings::fast_jerk_knots`] and a jerk limit that turns the acceleration in
    /// under [`FAST_JERK_KNOT_SAMPLES`] samples, those knots and windows of
    /// [`FAST_JERK_WINDOW_SAMPLES`] (valid whenever these are).
    pub fn for_limits(&self, limits: &Limits) -> OptimSettings {
        let turn_s = limits.acc_mm_s2 / limits.jerk_mm_s3;
        let fine = FAST_JERK_KNOT_SAMPLES;
        if self.fast_jerk_knots
            && self.cp_interval_samples > fine
            && turn_s < fine as f64 * self.ts_s
        {
            OptimSettings {
                cp_interval_samples: fine,
                window_samples: FAST_JERK_WINDOW_SAMPLES,
                commit_samples: FAST_JERK_WINDOW_SAMPLES / 2,
                ..self.clone()
            }
        } else {
            self.clone()
        }
    }
}

/// The jerk limit turns the acceleration from 0 to A_max within a knot interval of `set`
/// (A_max / J_max under T_c): the time-optimal profile's acceleration jumps at each sharp
/// corner, and the window SLP keeps its in-brake caps and its trust region to that.
fn jerk_turns_within_a_knot(limits: &Limits, set: &OptimSettings) -> bool {
    limits.acc_mm_s2 / limits.jerk_mm_s3 < set.cp_interval_samples as f64 * set.ts_s
}

/// The knot interval (samples) of [`OptimSettings::fast_jerk_knots`].
pub const FAST_JERK_KNOT_SAMPLES: usize = 2;

/// The window (samples) of [`OptimSettings::fast_jerk_knots`]: 30 points (fewer, 20, sent
/// windows of the gear at J = 10⁹ mm/s³ to the backup), half of it committed.
pub const FAST_JERK_WINDOW_SAMPLES: usize = 60;

/// The solver of the window LPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum LpSolver {
    /// The dense dual active-set solver (`optim::lp`), warm-started from the previous SLP
    /// iteration; an LP it gives up on goes to clarabel.
    #[default]
    ActiveSet,
    /// clarabel (interior point) for every LP, given the rows that can bind and re-solved with
    /// the violated ones added: the reference.
    Clarabel,
}

/// Malformed input to the optimizer (outcomes such as infeasible windows are data in
/// [`PassResult`], not errors).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimError {
    #[error("invalid optimizer settings: {0}")]
    Settings(String),
    #[error(transparent)]
    Limits(#[from] LimitError),
    #[error("the pass has no length")]
    EmptyPath,
    #[error("invalid model: {0}")]
    Predictor(String),
    #[error("no progress: the trajectory passed {t_s:.1} s at s = {s_mm:.3} of {length_mm:.3} mm")]
    NoProgress { t_s: f64, s_mm: f64, length_mm: f64 },
    #[error(
        "iteration budget of {budget} SLP iterations spent at s = {s_mm:.3} of {length_mm:.3} mm"
    )]
    IterationBudget {
        budget: usize,
        s_mm: f64,
        length_mm: f64,
    },
}

/// One window of the optimization.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WindowRecord {
    pub index: usize,
    /// Time of the window's first sample, s.
    pub t_start_s: f64,
    /// Progress there, mm.
    pub s_start_mm: f64,
    pub iterations: usize,
    pub status: WindowStatus,
    pub backup_used: bool,
    /// LPs solved (SLP iterations × row-generation rounds).
    pub lp_solves: usize,
    /// Largest LP, rows.
    pub lp_rows_max: usize,
    pub lp_time_s: f64,
    /// Active-set pivots over the window's LPs.
    pub lp_pivots: usize,
    /// LPs the active-set solver gave up on or found infeasible, which clarabel then solved
    /// (an infeasible window is always clarabel's verdict).
    pub lp_fallbacks: usize,
}

/// One 1 kHz sample of an optimized pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PassSample {
    pub t_s: f64,
    /// Progress, mm of arc length.
    pub s_mm: f64,
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    pub feed_mm_s: f64,
    /// Credible bound at the nearest constraint point for this feed (NaN without a model).
    pub contour_error_bound_um: f64,
    pub torque_bound_nm: f64,
}

/// An optimized pass.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PassResult {
    pub samples: Vec<PassSample>,
    pub windows: Vec<WindowRecord>,
    /// Time of the last sample, s.
    pub cycle_time_s: f64,
    /// Wall time of the optimization, s.
    pub compute_time_s: f64,
    /// Of which in the LP solver, s.
    pub lp_time_s: f64,
    pub check: Check,
    /// What the last line of defence (`slowdown`) did, when the check found a kinematic
    /// ratio over 1 + the tolerance: the result is then the slowed one, and `check` its check.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slowdown: Option<slowdown::Slowdown>,
}

impl PassResult {
    /// SLP iterations over all windows.
    pub fn slp_iterations(&self) -> usize {
        self.windows.iter().map(|w| w.iterations).sum()
    }

    /// Windows that used the backup.
    pub fn backups(&self) -> usize {
        self.windows.iter().filter(|w| w.backup_used).count()
    }

    /// The result as a reference trajectory at a constant spindle speed, with extra columns
    /// `s_mm`, `feed_mm_s` and, when a model was used, `contour_error_bound_um` and
    /// `torque_bound_nm`.
    pub fn to_trajectory(&self, spindle_rpm: f64) -> Trajectory {
        let samples = self
            .samples
            .iter()
            .map(|p| TrajSample {
                t_s: p.t_s,
                x_mm: p.x_mm,
                y_mm: p.y_mm,
                z_mm: p.z_mm,
                spindle_rpm,
            })
            .collect();
        let col = |f: fn(&PassSample) -> f64| self.samples.iter().map(f).collect::<Vec<f64>>();
        let mut extra = vec![
            ("s_mm".to_string(), col(|p| p.s_mm)),
            ("feed_mm_s".to_string(), col(|p| p.feed_mm_s)),
        ];
        if self
            .samples
            .iter()
            .all(|p| p.contour_error_bound_um.is_finite())
        {
            extra.push((
                "contour_error_bound_um".to_string(),
                col(|p| p.contour_error_bound_um),
            ));
            extra.push(("torque_bound_nm".to_string(), col(|p| p.torque_bound_nm)));
        }
        Trajectory { samples, extra }
    }
}

/// The optimizers' reference along `path` and its length (mm), once the settings and limits
/// are checked; an empty path is an error.
pub(crate) fn checked_reference(
    path: &Path,
    limits: &Limits,
    settings: &OptimSettings,
) -> Result<(Reference, f64), OptimError> {
    settings.validate()?;
    limits.validate()?;
    let reference = Reference::new(path, settings.corner_deg, settings.fine_chord_mm);
    let length = reference.length_mm();
    if !(length.is_finite() && length > 1e-9) {
        return Err(OptimError::EmptyPath);
    }
    Ok((reference, length))
}

/// Optimizes the feed along one pass at height `z_mm` of class `class` (which picks E_max).
/// Without a predictor only the kinematic limits apply.
pub fn optimize_pass(
    path: &Path,
    z_mm: f64,
    class: PassClass,
    limits: &Limits,
    predictor: Option<&dyn Predictor>,
    settings: &OptimSettings,
) -> Result<PassResult, OptimError> {
    optimize_pass_sliding(path, (z_mm, class), limits, predictor, settings, None)
}

/// [`optimize_pass`], each window's first LP started from the last window's working set
/// (`slp::WorkingSet::slid`) or not as `slide` says; by default where the jerk limit hardly
/// limits (`jerk_turns_within_a_knot`).
fn optimize_pass_sliding(
    path: &Path,
    (z_mm, class): (f64, PassClass),
    limits: &Limits,
    predictor: Option<&dyn Predictor>,
    settings: &OptimSettings,
    slide: Option<bool>,
) -> Result<PassResult, OptimError> {
    let t_start = Instant::now();
    let (reference, length) = checked_reference(path, limits, settings)?;
    let settings = &settings.for_limits(limits);
    if let Some(p) = predictor {
        let pts = p.points_s_mm();
        if pts.iter().any(|s| !s.is_finite()) || pts.windows(2).any(|w| w[1] < w[0]) {
            return Err(OptimError::Predictor(
                "constraint points must be finite and ascending".into(),
            ));
        }
    }
    let set = settings;
    let (nc, d, nw) = (set.cp_interval_samples, set.degree, set.window_samples);
    let basis = Basis::new(d, nc, set.ts_s);
    let model = predictor.map(|p| (p, limits.contour_error_um(class), limits.torque_nm));
    let guides = feed_caps_of(&reference, length, limits, model, set);
    let ctx = slp::Ctx {
        feed_caps: &guides.fresh,
        in_brake_caps: &guides.in_brake,
        tight_mm: &guides.tight_mm,
        basis: &basis,
        reference: &reference,
        scales: Scales::of(limits, set.ts_s),
        model,
        length_mm: length,
        settings: set,
        trust0_mm: limits.feed_mm_s * nw as f64 * set.ts_s,
        fast_jerk: jerk_turns_within_a_knot(limits, set),
    };
    let mut windows = WindowLoop::new(&ctx, limits);
    windows.slide = slide.unwrap_or(ctx.fast_jerk);
    windows.run()?;
    let mut result = sample_pass(&windows.cps, &ctx, z_mm, limits, predictor);
    result.windows = windows.records;
    result.lp_time_s = windows.lp_time_s;
    result.compute_time_s = t_start.elapsed().as_secs_f64();
    Ok(result)
}

/// The backups a window falls back to, and what they need that does not change between
/// windows.
struct Backups<'c, 'a> {
    ctx: &'c slp::Ctx<'a>,
    /// The conservative feed, mm/s.
    conservative_feed_mm_s: f64,
    /// The paper's backup: the conservative feed, acceleration and jerk.
    blim: BackupLimits,
    /// The backup braking under the machine's acceleration and jerk limits.
    hard: BackupLimits,
    /// The backup fit's cutoff (Eq. 32), rad/s.
    omega_c: f64,
    /// Control points a window varies.
    n_vars: usize,
}

impl Backups<'_, '_> {
    /// The backup after the first `keep.len()` points of the last plan, fitted into `cps`
    /// for the window after sample `k0`; returns the window's points.
    fn fit_with(
        &self,
        cps: &mut Vec<f64>,
        k0: usize,
        keep: &[f64],
        blim: &BackupLimits,
    ) -> Vec<f64> {
        let set = self.ctx.settings;
        let basis = self.ctx.basis;
        let (nc, d, nw) = (set.cp_interval_samples, set.degree, set.window_samples);
        let first_var = k0 / nc + d;
        cps.truncate(first_var);
        cps.extend_from_slice(keep);
        let k1 = k0 + keep.len() * nc;
        let state = State {
            s_mm: basis.eval(cps, 0, k1),
            feed_mm_s: basis.eval(cps, 1, k1),
            acc_mm_s2: basis.eval(cps, 2, k1),
        };
        // The conservative feed, or the least cap the backup could reach in the window if
        // lower: the paper's backup knows only the path limits, and at the conservative
        // feed breaks the axis limits at a tight feature.
        let reach = state.s_mm + self.conservative_feed_mm_s * (nw + nc * d) as f64 * set.ts_s;
        let feed_caps = self.ctx.feed_caps;
        let first = feed_caps.partition_point(|p| p.0 < state.s_mm);
        let target = feed_caps[first..]
            .iter()
            .take_while(|p| p.0 <= reach)
            .fold(blim.feed_mm_s, |m, p| m.min(p.1));
        let lim = BackupLimits {
            feed_mm_s: target,
            ..*blim
        };
        let prof = backup::profile(state, self.ctx.length_mm, &lim);
        backup::fit(
            basis,
            cps,
            backup::FitWindow {
                first_var: first_var + keep.len(),
                n_vars: self.n_vars - keep.len(),
                k0: k1,
                last_sample: k0 + nw + nc * d,
            },
            &prof,
            self.omega_c,
        );
        cps[first_var..].to_vec()
    }

    /// The paper's backup from the window's start.
    fn fit(&self, cps: &mut Vec<f64>, k0: usize) -> Vec<f64> {
        self.fit_with(cps, k0, &[], &self.blim)
    }

    /// The backup's hand-over: its jerk starts afresh where the plan's stops, which at
    /// speed can break the jerk limit. Handing over after a few points of the last plan
    /// (`tail`, exactly feasible there) often does not, nor does braking under the machine's
    /// acceleration and jerk limits rather than the conservative ones; the first hand-over
    /// the exact check passes is taken, else the least violating one. Returns its kinematic
    /// ratio (at least 1).
    fn safe(&self, cps: &mut Vec<f64>, k0: usize, tail: &[f64]) -> f64 {
        let (ctx, set) = (self.ctx, self.ctx.settings);
        let nw = set.window_samples;
        let first_var = k0 / set.cp_interval_samples + set.degree;
        // What the committed past fixes over the first control interval is allowed; the
        // plain backup (the first option) sets it.
        let mut allowed = None;
        // The least violating option: within the kinematic limits first, then the lowest
        // model ratio (a model over its limit at any feed leaves every option over it).
        let mut best: Option<((f64, f64), Vec<f64>)> = None;
        let options = [0, 2, 4, 6, 8]
            .into_iter()
            .filter(|&keep| keep <= tail.len() && keep < self.n_vars)
            .flat_map(|keep| [(keep, &self.blim), (keep, &self.hard)]);
        for (keep, lim) in options {
            let v = self.fit_with(cps, k0, &tail[..keep], lim);
            let allowed = *allowed.get_or_insert_with(|| {
                slp::first_interval_ratio(ctx, &slp::sample(ctx, cps, k0, nw)) + set.accept_tol
            });
            let (kinematic, model, _) = slp::exact_parts(ctx, cps, k0, nw, allowed);
            let within = |r: f64| r <= 1.0 + set.accept_tol;
            let score = (if within(kinematic) { 0.0 } else { kinematic }, model);
            if best.as_ref().is_none_or(|b| score < b.0) {
                best = Some((score, v));
            }
            if within(kinematic) && within(model) {
                break;
            }
        }
        match best {
            Some(((kinematic, _), v)) => {
                cps.truncate(first_var);
                cps.extend_from_slice(&v);
                kinematic.max(1.0)
            }
            None => f64::INFINITY,
        }
    }
}

/// The window loop of [`optimize_pass`]: solve the window after sample `k0`, accept its plan
/// or fall back to the backup (backtracking one window when no hand-over is within the
/// limits), commit its first half and slide on, until the window reaches the end.
struct WindowLoop<'c, 'a> {
    ctx: &'c slp::Ctx<'a>,
    backups: Backups<'c, 'a>,
    /// Give up when the trajectory is longer than this, s.
    max_t_s: f64,
    /// The spline's control points, mm: committed, then (while a window is open) its own.
    cps: Vec<f64>,
    /// The window's first sample.
    k0: usize,
    records: Vec<WindowRecord>,
    /// The last plan's uncommitted points, mm: the warm start and the backup's hand-over.
    tail: Vec<f64>,
    /// The state before the last window (k0 and tail; the points then were those before its
    /// first variable), while it may be backtracked to.
    previous: Option<(usize, Vec<f64>)>,
    /// The next window is one backtracked to: redone with the backup.
    forced_backup: bool,
    /// Time in the LP solver, s.
    lp_time_s: f64,
    /// SLP iterations over every window solved, a backtracked one's included.
    iterations_spent: usize,
    /// The last window's last LP working set, slid to the next window (see
    /// `slp::WorkingSet::slid`).
    working_set: Option<slp::WorkingSet>,
    /// Start each window's first LP from `working_set`.
    slide: bool,
    /// The LP solver's factorizations and buffers, lent to each window's SLP.
    factorizations: lp::Factorizations,
}

/// What [`WindowLoop::advance`] found.
enum Advance {
    /// The window reached the end of the contour: the spline is complete.
    End,
    /// Its first half committed; the next window starts there.
    Next,
}

impl<'c, 'a> WindowLoop<'c, 'a> {
    fn new(ctx: &'c slp::Ctx<'a>, limits: &Limits) -> Self {
        let set = ctx.settings;
        let con = limits.scaled_kinematics(limits.conservative_fraction);
        let blim = BackupLimits {
            feed_mm_s: con.feed_mm_s,
            acc_mm_s2: con.acc_mm_s2,
            jerk_mm_s3: con.jerk_mm_s3,
            feed_max_mm_s: limits.feed_mm_s,
        };
        let hard = BackupLimits {
            acc_mm_s2: limits.acc_mm_s2,
            jerk_mm_s3: limits.jerk_mm_s3,
            ..blim
        };
        let backups = Backups {
            ctx,
            conservative_feed_mm_s: con.feed_mm_s,
            blim,
            hard,
            omega_c: 2.0 * std::f64::consts::PI * set.backup_cutoff_hz,
            n_vars: set.window_samples / set.cp_interval_samples,
        };
        WindowLoop {
            ctx,
            backups,
            max_t_s: set.max_duration_factor * ctx.length_mm / con.feed_mm_s + 10.0,
            // The spline starts at rest at s = 0: the points before the first window are 0.
            cps: vec![0.0; set.degree],
            k0: 0,
            records: Vec::new(),
            tail: Vec::new(),
            previous: None,
            forced_backup: false,
            lp_time_s: 0.0,
            iterations_spent: 0,
            working_set: None,
            slide: false,
            factorizations: lp::Factorizations::new(),
        }
    }

    /// The window's first variable (control point index).
    fn first_var(&self) -> usize {
        self.k0 / self.ctx.settings.cp_interval_samples + self.ctx.settings.degree
    }

    /// Runs the windows to the end of the contour.
    fn run(&mut self) -> Result<(), OptimError> {
        let set = self.ctx.settings;
        loop {
            debug_assert_eq!(self.cps.len(), self.first_var());
            let start = (self.k0, self.tail.clone());
            let (ratio, rec) = if std::mem::take(&mut self.forced_backup) {
                self.backtracked_window()
            } else {
                let out = self.solve();
                self.accept(out)
            };
            self.iterations_spent = self.iterations_spent.saturating_add(rec.iterations);
            if ratio > 1.0 + set.accept_tol
                && let Some(prev) = self.previous.take()
            {
                self.backtrack(prev);
                continue;
            }
            if self.iterations_spent > set.max_pass_iterations {
                return Err(OptimError::IterationBudget {
                    budget: set.max_pass_iterations,
                    s_mm: self.ctx.basis.eval(&self.cps, 0, self.k0),
                    length_mm: self.ctx.length_mm,
                });
            }
            self.previous = (rec.status != WindowStatus::Backtracked).then_some(start);
            self.records.push(rec);
            if let Advance::End = self.advance()? {
                return Ok(());
            }
        }
    }

    /// A window backtracked to: the next window found nothing within the limits from where
    /// this one's plan left it; the backup from here has more room.
    fn backtracked_window(&mut self) -> (f64, WindowRecord) {
        let ratio = self.backups.safe(&mut self.cps, self.k0, &self.tail);
        let none = slp::LpStats::default();
        (
            ratio,
            self.record(0, WindowStatus::Backtracked, true, &none),
        )
    }

    /// The window's SLP from the warm start (or the backup), and again from the backup when
    /// the warm start gives no plan.
    fn solve(&mut self) -> slp::WindowOutcome {
        let (ctx, set) = (self.ctx, self.ctx.settings);
        let first_var = self.first_var();
        let warm = set.warm_start && !self.tail.is_empty();
        let init = if warm {
            let interval = (set.cp_interval_samples, set.ts_s);
            warm_init(
                &self.tail,
                ctx.feed_caps,
                self.backups.blim.feed_max_mm_s,
                interval,
                ctx.length_mm,
                self.backups.n_vars,
            )
        } else {
            self.backups.fit(&mut self.cps, self.k0)
        };
        let at = (self.k0, first_var);
        // The last window's working set starts this one's first LP only where the jerk limit
        // hardly limits (see `slp::WorkingSet::slid`; at the real J it moves the plans of
        // the gear and the tensile specimen in their last digits).
        let start = self.working_set.take().filter(|_| warm && self.slide);
        let lp_cache = &mut self.factorizations;
        let mut out = slp::solve_window(ctx, &mut self.cps, at, (init, start), lp_cache);
        if out.vars.is_none() && warm {
            // No plan from the warm start: again from the backup, the paper's start.
            let init = self.backups.fit(&mut self.cps, self.k0);
            let mut again = slp::solve_window(ctx, &mut self.cps, at, (init, None), lp_cache);
            again.iterations += out.iterations;
            again.stats.add(&out.stats);
            out = again;
        }
        self.lp_time_s += out.stats.time_s;
        out
    }

    /// Takes the window's plan, or the backup when there is none or it stands still; returns
    /// the kinematic ratio of what was taken and the window's record.
    fn accept(&mut self, out: slp::WindowOutcome) -> (f64, WindowRecord) {
        let set = self.ctx.settings;
        let (basis, k0, first_var) = (self.ctx.basis, self.k0, self.first_var());
        // A window may end with a plan that stands still over the committed half (at
        // rest before a feature whose linearization shows no way on, infeasible or
        // converged there): it would stand there for ever, so the backup moves on.
        let stands_still = |v: &[f64]| {
            let head = &self.cps[..first_var];
            basis.eval_joined(head, v, 0, k0 + set.commit_samples)
                - basis.eval_joined(head, v, 0, k0)
                < 1e-6 * self.ctx.length_mm
        };
        let plan = out.vars.as_ref().filter(|v| !stands_still(v));
        let backup_used = plan.is_none();
        self.working_set = match (plan, &out.working_set) {
            (Some(_), Some(w)) => Some(w.slid(self.ctx)),
            _ => None,
        };
        let ratio = match plan {
            Some(v) => {
                self.cps.truncate(first_var);
                self.cps.extend_from_slice(v);
                1.0
            }
            None => self.backups.safe(&mut self.cps, k0, &self.tail),
        };
        let rec = self.record(out.iterations, out.status, backup_used, &out.stats);
        (ratio, rec)
    }

    /// No hand-over to the backup is within the kinematic limits here (a model over its
    /// limit is not for backtracking to mend): the window before committed a state this one
    /// cannot recover from. Redo that one with the backup (once: a backtracked window is not
    /// backtracked to again).
    fn backtrack(&mut self, (k0, tail): (usize, Vec<f64>)) {
        let set = self.ctx.settings;
        (self.k0, self.tail) = (k0, tail);
        self.cps
            .truncate(self.k0 / set.cp_interval_samples + set.degree);
        self.records.pop();
        self.forced_backup = true;
        self.working_set = None;
    }

    /// The record of the window just planned into `cps`.
    fn record(
        &self,
        iterations: usize,
        status: WindowStatus,
        backup_used: bool,
        stats: &slp::LpStats,
    ) -> WindowRecord {
        WindowRecord {
            index: self.records.len(),
            t_start_s: self.k0 as f64 * self.ctx.settings.ts_s,
            s_start_mm: self.ctx.basis.eval(&self.cps, 0, self.k0),
            iterations,
            status,
            backup_used,
            lp_solves: stats.solves,
            lp_rows_max: stats.rows_max,
            lp_time_s: stats.time_s,
            lp_pivots: stats.pivots,
            lp_fallbacks: stats.fallbacks,
        }
    }

    /// Ends the contour when the window's last sample reaches it (the rest of the points at
    /// L, so the spline comes to rest there), else commits the window's first half and
    /// slides on.
    fn advance(&mut self) -> Result<Advance, OptimError> {
        let set = self.ctx.settings;
        let length = self.ctx.length_mm;
        let (basis, d, nw) = (self.ctx.basis, set.degree, set.window_samples);
        let first_var = self.first_var();
        let s_last = basis.eval(&self.cps, 0, self.k0 + nw);
        if s_last >= (1.0 - set.end_tol) * length {
            self.cps.extend(std::iter::repeat_n(length, d));
            return Ok(Advance::End);
        }
        let n_commit = set.commit_samples / set.cp_interval_samples;
        self.tail = self.cps[first_var + n_commit..].to_vec();
        self.cps.truncate(first_var + n_commit);
        self.k0 += set.commit_samples;
        if self.k0 as f64 * set.ts_s > self.max_t_s {
            return Err(OptimError::NoProgress {
                t_s: self.k0 as f64 * set.ts_s,
                s_mm: basis.eval(&self.cps, 0, self.k0),
                length_mm: length,
            });
        }
        Ok(Advance::Next)
    }
}

/// A warm start: the last plan's `tail` of points (mm), then on at its last step, but no
/// faster than F_max (mm/s) and the caps (s mm, feed mm/s) ahead allow, to `n_vars` points
/// within `length` mm; `(nc, ts_s)` are the samples per control interval and T_s.
fn warm_init(
    tail: &[f64],
    feed_caps: &[(f64, f64)],
    feed_max_mm_s: f64,
    (nc, ts_s): (usize, f64),
    length: f64,
    n_vars: usize,
) -> Vec<f64> {
    // The last plan's tail, then on at its last feed, but no faster than the
    // caps' braking envelope ahead: a start through a feature the window's end
    // has just reached would take many iterations to repair.
    let mut v = tail.to_vec();
    let last = *v.last().unwrap_or(&0.0);
    let prev = if v.len() >= 2 { v[v.len() - 2] } else { last };
    let mut inc = (last - prev).clamp(0.0, feed_max_mm_s * nc as f64 * ts_s);
    while v.len() < n_vars {
        let here = v.last().copied().unwrap_or(last);
        let first = feed_caps.partition_point(|p| p.0 < here);
        let cap = feed_caps[first..]
            .iter()
            .take_while(|p| p.0 <= here + inc)
            .fold(f64::INFINITY, |m, p| m.min(p.1));
        inc = inc.min(cap * nc as f64 * ts_s);
        v.push((here + inc).min(length));
    }
    v.truncate(n_vars);
    v
}

/// The optimized spline `cps` sampled at T_s up to its end (the first sample within a
/// jerk-negligible step of L, snapped to L), checked exactly and held within the kinematic
/// limits by the last line of defence (`slowdown`). Its windows, LP and compute times are
/// the caller's to fill.
fn sample_pass(
    cps: &[f64],
    ctx: &slp::Ctx,
    z_mm: f64,
    limits: &Limits,
    predictor: Option<&dyn Predictor>,
) -> PassResult {
    let set = ctx.settings;
    let length = ctx.length_mm;
    let model = ctx.model;
    let s = sample_progress(cps, ctx, limits.jerk_mm_s3);
    let ts = set.ts_s;
    let n = s.len();
    let mut x = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    // Each segment search starts from the last sample's segment (the progress is in order).
    let mut seg = usize::MAX;
    for &si in &s {
        let (p, _) = ctx.reference.at_from(si, &mut seg);
        x.push(p[0]);
        y.push(p[1]);
    }
    let samples = pass_samples(&s, &x, &y, z_mm, ts, predictor);
    let check = check::check(&CheckInput {
        s_mm: &s,
        x_mm: &x,
        y_mm: &y,
        length_mm: length,
        scales: ctx.scales,
        model,
        tolerance: set.accept_tol,
    });
    let mut result = PassResult {
        samples,
        windows: Vec::new(),
        cycle_time_s: (n.saturating_sub(1)) as f64 * ts,
        compute_time_s: 0.0,
        lp_time_s: 0.0,
        check,
        slowdown: None,
    };
    result.slowdown = slowdown::hold_limits(
        &mut result,
        &slowdown::Retime {
            reference: ctx.reference,
            to_ref: 1.0,
            scales: ctx.scales,
            feed_mm_s: limits.feed_mm_s,
            acc_mm_s2: limits.acc_mm_s2,
            jerk_mm_s3: limits.jerk_mm_s3,
            length_mm: length,
            tolerance: set.accept_tol,
            model,
        },
    );
    result
}

/// The progress of the spline `cps` at T_s, mm, non-decreasing and within L, up to the first
/// sample within a step too small to matter even to the jerk limit `jerk_mm_s3` (a step δ in
/// one sample is a jerk of δ / T_s³), snapped to L; the rest, at rest there, is dropped.
fn sample_progress(cps: &[f64], ctx: &slp::Ctx, jerk_mm_s3: f64) -> Vec<f64> {
    let set = ctx.settings;
    let (nc, d) = (set.cp_interval_samples, set.degree);
    let length = ctx.length_mm;
    // Sample up to the first instant all weights fall on the final points.
    let k_end = (cps.len() - d) * nc;
    let mut s: Vec<f64> = Vec::with_capacity(k_end + 1);
    let mut prev = 0.0f64;
    for k in 0..=k_end {
        let v = ctx.basis.eval(cps, 0, k).clamp(prev, length);
        s.push(v);
        prev = v;
    }
    let snap = (1e-9 * length).min(0.01 * jerk_mm_s3 * set.ts_s.powi(3));
    let k_stop = s
        .iter()
        .position(|&v| length - v <= snap)
        .unwrap_or(s.len() - 1);
    s.truncate(k_stop + 1);
    if let Some(l) = s.last_mut() {
        *l = length;
    }
    trim_rests(&mut s, ctx);
    s
}

/// Most samples [`trim_rests`] drops at either end.
const MAX_TRIMMED_SAMPLES: usize = 40;

/// Drops the spline's slow start and stop where the exact stencils allow: a spline of
/// degree d leaves rest with its first d − 1 derivatives at 0, so over its first knot
/// interval it creeps (s ∝ t⁴), where the time-optimal start jumps to the jerk or
/// acceleration limit in one sample; the same before the end. At each end the most samples
/// next to the rest sample are dropped (up to [`MAX_TRIMMED_SAMPLES`]) such that every
/// stencil across the new joint, with the check's padding at rest, is within the limits
/// (`kinematic_ratios` ≤ 1); the stencils away from the joint are the spline's own. At
/// J = 10⁹ the spline's start and stop took 11 ms each over the reference's.
fn trim_rests(s: &mut Vec<f64>, ctx: &slp::Ctx) {
    // The stencils of `q` (progress, mm) ending at indices 3.. of it.
    let within = |q: &[f64]| {
        let (mut x, mut y) = (Vec::with_capacity(q.len()), Vec::with_capacity(q.len()));
        for &v in q {
            let p = ctx.reference.at(v).0;
            x.push(p[0]);
            y.push(p[1]);
        }
        (3..q.len()).all(|m| {
            kinematic_ratios(q, &x, &y, m, &ctx.scales)
                .iter()
                .all(|&r| r <= 1.0)
        })
    };
    let n = s.len();
    if n < 2 * MAX_TRIMMED_SAMPLES + 8 {
        return;
    }
    // The start: rest (three padding samples and s_0), then s_{m+1}.. after dropping m.
    let head = (1..=MAX_TRIMMED_SAMPLES)
        .filter(|&m| {
            let mut q = vec![s[0]; 4];
            q.extend_from_slice(&s[m + 1..m + 4]);
            within(&q)
        })
        .max()
        .unwrap_or(0);
    // The end: ..s_{n−2−m}, then L and the padding at rest.
    let tail = (1..=MAX_TRIMMED_SAMPLES)
        .filter(|&m| {
            let last = n - 2 - m;
            let mut q = s[last - 3..=last].to_vec();
            q.extend([s[n - 1]; 4]);
            within(&q)
        })
        .max()
        .unwrap_or(0);
    s.drain(n - 1 - tail..n - 1);
    s.drain(1..=head);
}

/// The pass's samples from its progress `s` and positions `x`, `y` (mm) at T_s = `ts` s:
/// central-difference feeds, at rest at both ends, and the model's bounds at the nearest
/// constraint point (NaN without a model).
pub(super) fn pass_samples(
    s: &[f64],
    x: &[f64],
    y: &[f64],
    z_mm: f64,
    ts: f64,
    predictor: Option<&dyn Predictor>,
) -> Vec<PassSample> {
    let n = s.len();
    let feed: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 || k + 1 == n {
                0.0
            } else {
                (s[k + 1] - s[k - 1]) / (2.0 * ts)
            }
        })
        .collect();
    (0..n)
        .map(|k| {
            let (e, t) = match predictor {
                Some(p) => nearest_bounds(p, s[k], feed[k]),
                None => (f64::NAN, f64::NAN),
            };
            PassSample {
                t_s: k as f64 * ts,
                s_mm: s[k],
                x_mm: x[k],
                y_mm: y[k],
                z_mm,
                feed_mm_s: feed[k],
                contour_error_bound_um: e,
                torque_bound_nm: t,
            }
        })
        .collect()
}

/// The feed caps along the path, each list as (s mm, cap mm/s) where under F_max.
#[derive(Debug, Default)]
struct GuideCaps {
    /// Lowered to their braking envelope from a brake that starts at zero acceleration: a
    /// state at rest in acceleration under them can always brake in time. The backup, the
    /// warm start and a window's last sample keep to them.
    fresh: Vec<(f64, f64)>,
    /// Lowered to the envelope of a brake already in progress (`in_brake_feed_mm_s`): the
    /// highest feed any jerk-limited brake has there. The LP's cap rows inside a window.
    in_brake: Vec<(f64, f64)>,
    /// Arc lengths (mm) of the grid cells whose geometric cap is under SIM_SHARE of F_max:
    /// kinks and tiny-chord clusters, near which the SLP's linearization holds only over µm.
    tight_mm: Vec<f64>,
}

/// The window LPs' feed caps on the grid along the path and the tight cells (see the
/// comments within).
fn feed_caps_of(
    reference: &Reference,
    length: f64,
    limits: &Limits,
    model: Option<(&dyn Predictor, f64, f64)>,
    set: &OptimSettings,
) -> GuideCaps {
    let mut out = GuideCaps::default();
    if !set.feed_caps {
        return out;
    }
    // Feed caps on a grid along the path (see `slp::feed_cap_rows`): the reference's geometric
    // caps and, with a model, between two constraint points the lower of the feeds the model
    // allows there (its bound is checked only at the points, which the plan would otherwise
    // pass slowly and speed up between), even below the conservative feed; where the model
    // allows no feed at all, the conservative one (the paper's backup). They are then lowered
    // to their braking envelope (`caps::braking_envelope`), so a window's last samples know
    // the features past its end. The backup and the warm start target them too.
    {
        let floor = MIN_CAP_SHARE * limits.feed_mm_s;
        let (acc, jerk) = (
            ENVELOPE_ACC_SHARE * limits.acc_mm_s2,
            ENVELOPE_JERK_SHARE * limits.jerk_mm_s3,
        );
        let reach = crate::motion::braking_distance_mm(limits.feed_mm_s, 0.0, acc, jerk);
        let step_mm = (reach / GUIDE_REACH_CELLS).clamp(GUIDE_STEP_MM, caps::CAP_STEP_MM);
        let geometric = caps::geometric_caps(reference, length, limits, set.ts_s, step_mm);
        let model_cap: Box<dyn Fn(f64) -> f64> = match model {
            Some((p, e_max, t_max)) => {
                let conservative = limits.feed_mm_s * limits.conservative_fraction;
                let tops = caps::model_feed_tops(p, e_max, t_max, limits.feed_mm_s);
                let caps = tops
                    .into_iter()
                    .map(|t| t.map_or(conservative, |v| v.max(floor)))
                    .collect();
                Box::new(caps::stretch_caps(p.points_s_mm(), caps))
            }
            None => Box::new(|_| f64::INFINITY),
        };
        let m = (length / step_mm).ceil() as usize;
        let at = |i: usize| length * i as f64 / m as f64;
        let tight_feed = caps::SIM_SHARE * limits.feed_mm_s;
        let mut grid: Vec<f64> = (0..=m)
            .map(|i| {
                let g = geometric(at(i));
                if g < tight_feed {
                    out.tight_mm.push(at(i));
                }
                g.min(model_cap(at(i)))
            })
            .collect();
        // The pass ends at rest at L, which a window sees only through its last point, over
        // its own span. Where a brake from F_max is longer than half a window at F_max (a
        // low jerk against a high feed: centimetres), the windows would reach the end too
        // fast to stop, so the envelopes brake for it, to a feed at L from which a brake to
        // rest takes half a window. (The ratio of braking distance to a window's span grows
        // with the feed, so F_max is the worst.)
        let half_window_s = 0.5 * set.window_samples as f64 * set.ts_s;
        if reach > limits.feed_mm_s * half_window_s
            && let Some(end) = grid.last_mut()
        {
            // A brake to rest of duration T covers v T / 2.
            let stops = |v: f64| {
                crate::motion::braking_distance_mm(v, 0.0, acc, jerk) <= 0.5 * v * half_window_s
            };
            *end = end.min(caps::bisect_top(0.0, limits.feed_mm_s, 40, stops));
        }
        let ds_mm = length / m as f64;
        let in_brake_acc = if jerk_turns_within_a_knot(limits, set) {
            FAST_JERK_IN_BRAKE_ACC_SHARE * limits.acc_mm_s2
        } else {
            acc
        };
        let in_brake = envelope(&grid, ds_mm, limits.feed_mm_s, |d, c| {
            in_brake_feed_mm_s(d, c, in_brake_acc, jerk)
        });
        let grid = envelope(&grid, ds_mm, limits.feed_mm_s, |d, c| {
            fresh_brake_feed_mm_s(d, c, acc, jerk)
        });
        // A row at every cell where the cap is low (a crawl, where each µm costs ms), on the
        // coarser CAP_STEP_MM elsewhere (the envelope is smooth there; ten times fewer rows).
        let thin = ((caps::CAP_STEP_MM / step_mm).round() as usize).max(1);
        let listed = |grid: Vec<f64>| -> Vec<(f64, f64)> {
            grid.into_iter()
                .enumerate()
                .filter(|&(i, c)| c < tight_feed || (i % thin == 0 && c < limits.feed_mm_s))
                .map(|(i, c)| (at(i), c))
                .collect()
        };
        out.fresh = listed(grid);
        out.in_brake = listed(in_brake);
    }
    out
}

/// The highest feed (mm/s) from which a jerk-limited brake that starts at zero acceleration
/// reaches `c` (mm/s) within `d_mm` (mm), under `a` (mm/s²) and `j` (mm/s³): the inverse in
/// v of `motion::braking_distance_mm(v, c, a, j)`, in closed form (the bisection of
/// `caps::braking_envelope` was a quarter of the gear's compute). With the feed change
/// u = v − c, a brake that reaches `a` covers (v + c)(u / a + a / j) / 2, a quadratic in v;
/// one that does not covers (u + 2c)√(u / j), a cubic w³ + 2c w = d √j in w = √u, whose one
/// real root is the hyperbolic form of Cardano's (no cancellation for large c).
fn fresh_brake_feed_mm_s(d_mm: f64, c: f64, a: f64, j: f64) -> f64 {
    let d = d_mm.max(0.0);
    let r = a * a / j;
    // The brake that just reaches `a`: u = a²/j.
    if d >= (2.0 * c + r) * a / j {
        return 0.5 * (-r + (r * r + 4.0 * (c * c - c * r + 2.0 * a * d)).sqrt());
    }
    let q = d * j.sqrt();
    let p = 2.0 * c;
    let w = if p > 0.0 {
        let k = (p / 3.0).sqrt();
        2.0 * k * ((1.5 * q / (p * k)).asinh() / 3.0).sinh()
    } else {
        q.cbrt()
    };
    c + w * w
}

/// The highest feed (mm/s) a jerk-limited brake can have `d_mm` (mm) before it reaches `c`
/// (mm/s) at zero acceleration, under `a` (mm/s²) and `j` (mm/s³): the brake's last phase
/// backwards, its deceleration ramped from 0 up to `a` at `j`, then held. Unlike
/// `braking_distance_mm` (a brake that starts at zero acceleration), the brake is taken as
/// already under way: the feed of the time-optimal brake there.
fn in_brake_feed_mm_s(d_mm: f64, c: f64, a: f64, j: f64) -> f64 {
    // The ramp: t before the end, the feed is c + j t²/2 and the distance c t + j t³/6.
    let t1 = a / j;
    let s1 = c * t1 + j * t1.powi(3) / 6.0;
    let v1 = c + 0.5 * a * t1;
    if d_mm >= s1 {
        return (v1 * v1 + 2.0 * a * (d_mm - s1)).sqrt();
    }
    // Newton from above on the convex c t + j t³/6 = d converges monotonically.
    let mut t = (6.0 * d_mm / j).cbrt();
    if c > 0.0 {
        t = t.min(d_mm / c);
    }
    for _ in 0..8 {
        let f = c * t + j * t.powi(3) / 6.0 - d_mm;
        let df = c + 0.5 * j * t * t;
        if df.is_nan() || df <= 0.0 {
            break;
        }
        t -= f / df;
    }
    c + 0.5 * j * t * t
}

/// Caps (mm/s) on a grid of step `ds_mm` (mm) lowered to their braking envelope: each cell
/// to `feed_before(d, c)`, the highest feed `d` mm before a cap `c` (increasing in `d`), for
/// every later cell's cap; caps at or above `f_max_mm_s` start none.
fn envelope(
    raw: &[f64],
    ds_mm: f64,
    f_max_mm_s: f64,
    feed_before: impl Fn(f64, f64) -> f64,
) -> Vec<f64> {
    let mut out = raw.to_vec();
    for (k, &c) in raw.iter().enumerate().filter(|p| *p.1 < f_max_mm_s) {
        for back in 1..=k {
            let v = feed_before(back as f64 * ds_mm, c);
            if v >= f_max_mm_s {
                break;
            }
            let i = k - back;
            out[i] = out[i].min(v);
        }
    }
    out
}

/// The bounds of the constraint point nearest to `s_mm` at `feed_mm_s`.
fn nearest_bounds(p: &dyn Predictor, s_mm: f64, feed_mm_s: f64) -> (f64, f64) {
    let pts = p.points_s_mm();
    if pts.is_empty() {
        return (0.0, 0.0);
    }
    let i = pts.partition_point(|&v| v < s_mm);
    let j = if i == 0 {
        0
    } else if i >= pts.len() || (s_mm - pts[i - 1]) <= (pts[i] - s_mm) {
        (i - 1).min(pts.len() - 1)
    } else {
        i
    };
    let pr = p.predict(j, feed_mm_s.max(0.0));
    (pr.contour_error_um.bound(), pr.torque_nm.bound())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each window's first LP started from the last window's working set, slid on, reaches
    /// the same optima as from the box vertex: the same windows, iterations and statuses,
    /// and samples within 1e-9 mm, on a path with sharp corners and an arc at J = 10⁹ mm/s³
    /// (where the slid start is the default) and at the Nomad's J.
    #[test]
    fn the_slid_working_set_start_reaches_the_box_starts_optima() {
        use crate::geom::path::{PathSettings, Piece};
        let path = Path::new(
            vec![
                Piece::line([0.0, 0.0], [6.0, 0.0]),
                Piece::line([6.0, 0.0], [6.0, 4.0]),
                Piece::arc([4.0, 4.0], 2.0, 0.0, std::f64::consts::FRAC_PI_2),
                Piece::line([4.0, 6.0], [0.5, 2.0]),
            ],
            PathSettings::default(),
        );
        for jerk_mm_s3 in [1e9, 25_000.0] {
            let limits = Limits {
                jerk_mm_s3,
                ..Limits::default()
            };
            let set = OptimSettings::default();
            let class = (0.0, PassClass::Finishing);
            let run = |slide| optimize_pass_sliding(&path, class, &limits, None, &set, Some(slide));
            let (Ok(slid), Ok(boxed)) = (run(true), run(false)) else {
                panic!("J = {jerk_mm_s3}: no plan");
            };
            let shape = |r: &PassResult| {
                let w = r
                    .windows
                    .iter()
                    .map(|w| (w.iterations, w.status, w.backup_used));
                w.collect::<Vec<_>>()
            };
            assert_eq!(shape(&slid), shape(&boxed), "J = {jerk_mm_s3}");
            assert_eq!(slid.samples.len(), boxed.samples.len(), "J = {jerk_mm_s3}");
            for (a, b) in slid.samples.iter().zip(&boxed.samples) {
                assert!(
                    (a.s_mm - b.s_mm).abs() <= 1e-9,
                    "J = {jerk_mm_s3}: {a:?} vs {b:?}"
                );
            }
            let pivots = |r: &PassResult| r.windows.iter().map(|w| w.lp_pivots).sum::<usize>();
            assert!(
                pivots(&slid) < pivots(&boxed),
                "J = {jerk_mm_s3}: {} vs {} pivots",
                pivots(&slid),
                pivots(&boxed)
            );
        }
    }

    /// The in-brake feed is that of the time-optimal brake integrated backwards from the cap
    /// in small steps (deceleration ramped up at J, then held at A), above the feed of a brake
    /// that starts at zero acceleration, and the cap itself at the cap.
    #[test]
    fn the_in_brake_feed_is_the_time_optimal_brakes() {
        let (a, j) = (400.0, 25_000.0);
        for c in [0.0, 0.5, 3.0, 10.0] {
            assert_eq!(in_brake_feed_mm_s(0.0, c, a, j), c);
            // Backwards from the cap at rest in acceleration: dt = 1 µs.
            let dt = 1e-6;
            let (mut v, mut dec, mut s) = (c, 0.0f64, 0.0);
            for step in 1..=60_000 {
                dec = (dec + j * dt).min(a);
                v += dec * dt;
                s += v * dt;
                if step % 5_000 == 0 {
                    let got = in_brake_feed_mm_s(s, c, a, j);
                    assert!(
                        (got - v).abs() <= 1e-3 * (1.0 + v),
                        "c = {c}, d = {s}: {got} against {v}"
                    );
                    let fresh = crate::motion::braking_distance_mm(got, c, a, j);
                    assert!(fresh >= s * (1.0 - 1e-9), "c = {c}, d = {s}: {fresh}");
                }
            }
        }
    }

    /// The closed-form fresh-brake feed inverts `braking_distance_mm` on both sides of the
    /// brake that just reaches A (to 1e-9 relative), at rest and at speed.
    #[test]
    fn the_fresh_brake_feed_inverts_the_braking_distance() {
        let (a, j) = (400.0, 25_000.0);
        for (a, j) in [(a, j), (500.0, 1e9), (50.0, 1e3)] {
            for c in [0.0, 1e-3, 0.5, 3.0, 14.0] {
                for d in [0.0, 1e-6, 1e-3, 0.01, 0.1, 1.0, 10.0] {
                    let v = fresh_brake_feed_mm_s(d, c, a, j);
                    assert!(v >= c, "a {a} j {j} c {c} d {d}: {v}");
                    let back = crate::motion::braking_distance_mm(v, c, a, j);
                    assert!(
                        (back - d).abs() <= 1e-9 * (1.0 + d),
                        "a {a} j {j} c {c} d {d}: v {v} brakes in {back}"
                    );
                }
            }
        }
    }

    /// The envelope lowers the cells before a cap to the in-brake feed and leaves the cap and
    /// what is past it.
    #[test]
    fn the_in_brake_envelope_falls_to_each_cap() {
        let (a, j, f) = (500.0, 25_000.0, 15.0);
        let ds = 0.002;
        let mut raw = vec![f; 400];
        raw[300] = 0.5;
        let env = envelope(&raw, ds, f, |d, c| in_brake_feed_mm_s(d, c, a, j));
        assert_eq!(env[300], 0.5);
        assert!(env[301..].iter().all(|&v| v == f));
        for back in [1, 10, 100] {
            let want = in_brake_feed_mm_s(back as f64 * ds, 0.5, a, j).min(f);
            assert_eq!(env[300 - back], want);
        }
        assert!(env.windows(2).take(300).all(|w| w[0] >= w[1]));
    }
}
