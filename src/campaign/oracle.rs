//! The oracle: the yardstick for "close to optimal" (issue 6). For evaluation only.
//!
//! An [`Oracle`] is a [`Predictor`] for one pass whose bands are the twin's *measured*
//! response instead of a learned model's. The optimizer is run with it exactly as with a
//! learned model; the cycle time it finds is what the optimizer could reach if it knew the
//! machine perfectly at its constraint points, and so the yardstick a learned campaign is
//! measured against. It is never used to machine anything: a real machine has no oracle.
//!
//! # Built from logs only
//!
//! The oracle is built as an experiment on a machine would be: the pass is cut K times on the
//! twin ([`twin::simulate`], trajectory in, log out), at feed levels p_k % of the kinematic
//! limits (V_max, A_max and J_max scaled together), and each log is read by the learning side
//! through its CSV text ([`learn::Observation`]), as the campaign reads a log. Nothing here
//! reads the twin's state. The twin models the stock the earlier passes of the program leave,
//! so every run of a pass cuts the same material. Levels above 100 % are clamped to 100 %
//! (F_max): the optimizer never exceeds the limits.
//!
//! The runs' motion is a setting ([`RunProfile`]). By default it is the yardstick's
//! optimizer's own kinematic-only optimum under the scaled limits: its reference, within the
//! exact jerk limits, and at 100 % almost nowhere slower than a plan with more caps, so the
//! feeds the optimizer asks the oracle about lie inside the measured range. The campaign's
//! conservative profile scaled (`traj::along_path`) is the other choice; it slows at chord
//! junctions where the optimizer does not, so there the oracle extrapolates far beyond its
//! data (on the airfoil's finishing pass one point's runs reach 6.6 mm/s, the plan runs it at
//! 15 mm/s: 8.4 µm extrapolated, 13–14 µm measured), and it follows the chords literally, with
//! jerk spikes far above J_max at their vertices.
//!
//! # The response at a constraint point
//!
//! The constraint points are those of the learned [`learn::PassPredictor`] of the pass: the
//! 101 sample points s*_j of the innermost contour matched onto the pass, ascending in arc
//! length (on a closed pass s*_0 and s*_100 share an s and are both kept). The observations
//! are read with [`learn::Aggregate::Max`]: each of the 501 augmented rows holds the peak
//! contour error and torque of its samples. Point j owns the rows of its Eq. 12 interval
//! (those its learned model trains on), and run k gives it one pair (v_jk, y_jk):
//!
//! - y_jk, the peak over those rows (contour error µm, torque N·m): the limits bound peaks;
//! - v_jk, the highest row feed among them (mm/s). The cap planner holds the feed over the
//!   whole interval under point j's cap, so "the feed in the interval never exceeds v" is what
//!   it guarantees; the SLP constrains the feed at s_j itself, which is no higher.
//!
//! Over the runs the pairs are sorted by feed, and pairs less than
//! [`OracleSettings::merge_tol_mm_s`] apart (a point every level passes at the same feed, e.g.
//! one held by a corner cap) are merged into their mean, so that noise between two runs at
//! nearly one feed does not become a steep slope. The oracle answers with the upper envelope
//! of these nodes, Y_i = max(y_0 … y_i), interpolated linearly:
//!
//! ```text
//! ŷ(v) = Y_i + m_i (v − v_i)        on [v_i, v_{i+1}),  m_i = (Y_{i+1} − Y_i) / (v_{i+1} − v_i) ≥ 0
//! ŷ(v) = Y_0 + m_0 (v − v_0)                    below v_0
//! ŷ(v) = Y_n + m_{n−1} (v − v_n)                from v_n on
//! ŷ(v) ← max(ŷ(v), 0);  dŷ/dv = the slope of the piece used (0 where clamped at 0)
//! ```
//!
//! At a node the slope is that of the piece above it (the one a rising feed enters). One
//! node gives a constant. The answer is exact at every node that is not a dip (Y_i = y_i).
//!
//! **σ.** With one run per level (the default, the issue's oracle) σ = 0. With
//! [`OracleSettings::repeats`] R > 1 each level is run R times with its own seeds; a level's
//! value at a point is the mean of its runs and its σ their sample standard deviation, and σ
//! goes through the same merging, envelope and interpolation as the mean (dσ/dv the slope of
//! its piece). The optimizer then keeps mean + 3σ under the limit, as it does a learned
//! model's credible bound. This is the twin's own noise: a point's peak varies between runs
//! of one trajectory by a few µm (σ ≈ 1.5 µm on the airfoil's finishing passes near
//! 13.5 mm/s, from the encoders' 5 µm steps) and a few % of torque, and an oracle that holds
//! its binding points exactly at the limit is, on most passes, confirmed by the twin only up
//! to that noise. Repeats do not see every kind of it: on an axis-aligned straight the
//! measured error takes only the values offset + 5k µm (on the tensile's, 3, 8, 13, 18), and
//! near the limit a run reads 13 or, now and then, 18; three repeats that all read 13 give
//! σ = 0.
//!
//! **Decision: never falling in feed.** In the twin, as on the rig, the peak contour error
//! and torque grow with feed (METHOD.md); a node below one at a lower feed is the noise of one
//! run (see σ above), not physics. The envelope reads such a dip on the safe side, beyond the measured
//! feeds too (a falling end slope would tell the optimizer that going faster than anything
//! measured is safer). It also makes the feasible feeds of each point one interval [0, cap],
//! which the cap planner assumes: with the raw curve, a dip at 15 mm/s below a peak at
//! 13.5 mm/s gave a point the cap F_max, while its neighbours held it at 13.5 mm/s, exactly
//! where the oracle itself said 15.5 µm. Contour error and torque are distances and
//! magnitudes, never negative.
//!
//! **Missing samples.** A run that left some of a point's rows without samples contributes
//! what the others give; a run with none there contributes nothing to that point. A point no
//! run sampled takes the curve of the nearest point (in arc length, the earlier one on a tie)
//! that has one, per quantity; [`Oracle::borrowed_points`] counts them.
//!
//! # The yardstick
//!
//! [`yardstick`] builds the oracle of a pass, runs the chosen optimizer with it (the cap
//! planner by default), and — since the oracle is a model too, exact only at the points and at
//! the feeds of its runs — executes the result on the twin and reports the measured maximum
//! contour error and torque against the pass's E_max and T_max. The oracle's cycle time is a
//! valid yardstick only where the twin confirms it ([`PassYardstick::within_limits`]).
//!
//! Every run is deterministic: repeat r of level k of pass p uses the seed
//! `seed + p + (k + 1)·2³² + r·2⁴⁰`, confirmation run r the seed `seed + p + r·2⁴⁸` (the first
//! is the seed a campaign gives the pass).

use super::report::Violations;
use super::run::{self, CampaignError, PartInput, pass_err};
use crate::geom::passes::Pass;
use crate::learn::{self, Band, Geometry, LearnSettings, PointPrediction, Predictor, Store};
use crate::limits::Limits;
use crate::optim::OptimSettings;
use crate::pipeline::Optimizer;
use crate::traj::Trajectory;
use crate::twin::{self, Machine, Workpiece};
use serde::Serialize;
use std::time::Instant;

/// Settings of the oracle and its yardstick, with their defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct OracleSettings {
    /// The twin runs' feed levels, % of the kinematic limits (V_max, A_max and J_max scaled
    /// together; 40 is the conservative profile). Levels above 100 are clamped to 100 and
    /// repeated levels run once. Default 10, 20, …, 100.
    pub levels_percent: Vec<f64>,
    /// Seed of the twin (module docs: how each run derives its own). Default 1.
    pub seed: u64,
    /// Runs per level, each with its own seed. With more than one, a node is the mean of the
    /// repeats and its σ their sample standard deviation (module docs). Default 1 (σ = 0).
    pub repeats: usize,
    /// Which motion the runs use. Default [`RunProfile::Optimizer`], the plans of
    /// [`OracleSettings::optimizer`] without a model.
    pub profile: RunProfile,
    /// Pairs of one point closer in feed than this are merged into their mean, mm/s.
    /// Default 0.05.
    pub merge_tol_mm_s: f64,
    /// The optimizer the yardstick runs with the oracle. Default the cap planner.
    pub optimizer: Optimizer,
    /// Runs of the optimized trajectory on the twin, each with its own seed (module docs);
    /// the measured maxima are the largest over them. The twin's noise moves a single run's
    /// peak by a few µm (module docs), so one run confirms the optimum only up to that.
    /// Default 1.
    pub confirm_runs: usize,
    /// Settings of the SLP (with [`Optimizer::Slp`]) and the sampling time. Default the
    /// paper's.
    pub optim: OptimSettings,
}

impl Default for OracleSettings {
    fn default() -> Self {
        OracleSettings {
            levels_percent: (1..=10).map(|k| 10.0 * k as f64).collect(),
            seed: 1,
            repeats: 1,
            profile: RunProfile::Optimizer,
            merge_tol_mm_s: 0.05,
            optimizer: Optimizer::Caps,
            confirm_runs: 1,
            optim: OptimSettings::default(),
        }
    }
}

/// The motion of the oracle's runs at p % of the kinematic limits. (The variants' first
/// lines are the command line's help.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum RunProfile {
    /// The yardstick's optimizer without a model under the scaled limits: its own reference
    /// within the exact jerk limits, covering the feeds it will use.
    ///
    /// (`pipeline::Optimizer`, cap planner or SLP, with no predictor.) Its kinks are
    /// blended and its chord runs followed along the smoothed tangent, as in every plan it
    /// makes. At 100 % it is the kinematic-only optimum, which the same optimizer under more
    /// caps exceeds almost nowhere (the cap planner's re-planning around a kinematic
    /// violation can slow one stretch more at 100 % than at 60 %), so the oracle is asked
    /// about feeds inside the measured range. The two optimizers need their own runs: on the
    /// airfoil's finishing pass the SLP's kinematic-only plan takes 6.6 s, the cap planner's
    /// 10.4 s, so the SLP fed by runs of the cap planner extrapolated and overshot E_max.
    Optimizer,
    /// The campaign's conservative profile scaled: the programmed path literally, with its
    /// own junction caps (it slows where the optimizer does not; jerk spikes at chord vertices).
    ///
    /// (`traj::along_path`, as `simulate --feed-percent`.) Where it slows at a chord junction
    /// and the optimizer does not, the oracle extrapolates far beyond its data, and its
    /// finite-difference jerk at chord vertices is far above J_max at every level.
    AlongPath,
}

impl RunProfile {
    /// `optimizer` or `along-path`, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            RunProfile::Optimizer => "optimizer",
            RunProfile::AlongPath => "along-path",
        }
    }
}

impl OracleSettings {
    /// The levels the twin runs: each clamped to 100 %, ascending, without repeats. Errors
    /// for an empty list, a level that is not a positive number, or a bad merge tolerance.
    pub fn levels(&self) -> Result<Vec<f64>, String> {
        if self.levels_percent.is_empty() {
            return Err("no feed levels given".into());
        }
        if self.confirm_runs == 0 {
            return Err("confirm_runs must be at least 1".into());
        }
        if self.repeats == 0 {
            return Err("repeats must be at least 1".into());
        }
        if !(self.merge_tol_mm_s.is_finite() && self.merge_tol_mm_s >= 0.0) {
            return Err(format!(
                "merge_tol_mm_s must be a non-negative number, got {}",
                self.merge_tol_mm_s
            ));
        }
        let mut out = Vec::with_capacity(self.levels_percent.len());
        for &p in &self.levels_percent {
            if !(p.is_finite() && p > 0.0) {
                return Err(format!(
                    "feed level {p} % is not a positive number of percent"
                ));
            }
            out.push(p.min(100.0));
        }
        out.sort_by(f64::total_cmp);
        out.dedup();
        Ok(out)
    }
}

/// What one run measured at one constraint point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PointSample {
    /// The highest feed over the point's rows, mm/s.
    pub feed_mm_s: f64,
    /// The peak contour error over them, µm.
    pub contour_error_um: f64,
    /// The peak torque over them, N·m (None when no sample there had a torque).
    pub torque_nm: Option<f64>,
}

/// One twin run the oracle is built from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OracleRun {
    /// Feed level, % of the kinematic limits.
    pub percent: f64,
    /// Which repeat of the level (0 for the first).
    pub repeat: usize,
    pub seed: u64,
    pub cycle_time_s: f64,
    /// The log's largest contour error (µm) and torque (N·m), by [`twin::measure`].
    pub max_contour_error_um: f64,
    pub max_torque_nm: f64,
    /// Per constraint point (in the oracle's order), what the run measured there.
    #[serde(skip)]
    pub points: Vec<Option<PointSample>>,
}

/// One level's measurement at one point: feed (mm/s), mean over the repeats and their sample
/// standard deviation (0 for one run).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pair {
    feed: f64,
    mean: f64,
    sigma: f64,
}

/// A piecewise-linear response in feed: the measured nodes ascending in feed (at least one)
/// and their upper envelopes, non-decreasing, of the mean and of σ.
#[derive(Debug, Clone, PartialEq)]
struct Curve {
    feed: Vec<f64>,
    /// The (merged) measured means.
    measured: Vec<f64>,
    /// max(measured[..=i]), what the oracle answers with.
    value: Vec<f64>,
    /// The envelope of the (merged) standard deviations.
    sigma: Vec<f64>,
}

/// The piecewise-linear rule of the module docs on nodes `(f, y)`, `y` non-decreasing:
/// the value at `v` and its slope, clamped at 0 from below.
fn interpolate(f: &[f64], y: &[f64], v: f64) -> (f64, f64) {
    let n = f.len();
    if n == 1 {
        return (y[0].max(0.0), 0.0);
    }
    let slope = |i: usize| (y[i + 1] - y[i]) / (f[i + 1] - f[i]);
    let (value, m) = if v < f[0] {
        (y[0] + slope(0) * (v - f[0]), slope(0))
    } else if v >= f[n - 1] {
        (y[n - 1] + slope(n - 2) * (v - f[n - 1]), slope(n - 2))
    } else {
        // f[i] <= v < f[i + 1]; i < n - 1 as v < f[n - 1].
        let i = f.partition_point(|&x| x <= v) - 1;
        (y[i] + slope(i) * (v - f[i]), slope(i))
    };
    if value > 0.0 { (value, m) } else { (0.0, 0.0) }
}

impl Curve {
    /// The curve through the pairs, merged within `tol` (module docs); None without pairs.
    fn new(mut pairs: Vec<Pair>, tol: f64) -> Option<Curve> {
        pairs.retain(|p| p.feed.is_finite() && p.mean.is_finite() && p.sigma.is_finite());
        pairs.sort_by(|a, b| a.feed.total_cmp(&b.feed));
        let mut c = Curve {
            feed: Vec::new(),
            measured: Vec::new(),
            value: Vec::new(),
            sigma: Vec::new(),
        };
        let mut i = 0;
        while i < pairs.len() {
            let start = pairs[i].feed;
            let group: Vec<Pair> = pairs[i..]
                .iter()
                .take_while(|p| p.feed - start <= tol)
                .copied()
                .collect();
            let n = group.len() as f64;
            let mean = |f: fn(&Pair) -> f64| group.iter().map(f).sum::<f64>() / n;
            let (y, sd) = (mean(|p| p.mean), mean(|p| p.sigma));
            c.feed.push(mean(|p| p.feed));
            c.measured.push(y);
            c.value.push(c.value.last().map_or(y, |&b: &f64| b.max(y)));
            c.sigma
                .push(c.sigma.last().map_or(sd, |&b: &f64| b.max(sd)));
            i += group.len();
        }
        (!c.feed.is_empty()).then_some(c)
    }

    /// The band at feed `v` (module docs). A NaN feed gets an infinite mean, a constraint
    /// nothing satisfies.
    fn eval(&self, v: f64) -> Band {
        if v.is_nan() {
            return Band {
                mean: f64::INFINITY,
                ..Band::default()
            };
        }
        let (mean, d_mean_d_feed) = interpolate(&self.feed, &self.value, v);
        let (sigma, d_sigma_d_feed) = interpolate(&self.feed, &self.sigma, v);
        Band {
            mean,
            sigma,
            d_mean_d_feed,
            d_sigma_d_feed,
        }
    }
}

/// A node of a point's response: its feed (mm/s), the measured value and the value the
/// oracle answers there (µm or N·m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Node {
    pub feed_mm_s: f64,
    pub measured: f64,
    pub answered: f64,
    /// The standard deviation the oracle answers with there (0 without repeats).
    pub sigma: f64,
}

/// The twin's measured response of one pass as a [`Predictor`] (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Oracle {
    pass: usize,
    points_s_mm: Vec<f64>,
    contour: Vec<Curve>,
    torque: Vec<Curve>,
    borrowed: usize,
    runs: Vec<OracleRun>,
}

/// Why an oracle cannot be made from the runs given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OracleError {
    #[error("run at {percent} % has {got} points, the pass has {want}")]
    Points {
        percent: f64,
        got: usize,
        want: usize,
    },
    #[error("no run measured {what} at any constraint point of the pass")]
    NoData { what: &'static str },
}

/// For each point, its own curve, else the nearest point's (earlier on a tie).
fn fill_from_neighbours(
    s: &[f64],
    own: Vec<Option<Curve>>,
    what: &'static str,
    borrowed: &mut usize,
) -> Result<Vec<Curve>, OracleError> {
    let have: Vec<usize> = (0..own.len()).filter(|&i| own[i].is_some()).collect();
    if have.is_empty() {
        return Err(OracleError::NoData { what });
    }
    Ok((0..own.len())
        .map(|i| {
            if let Some(c) = &own[i] {
                return c.clone();
            }
            *borrowed += 1;
            let nearest = have
                .iter()
                .copied()
                .min_by(|&a, &b| {
                    (s[a] - s[i])
                        .abs()
                        .total_cmp(&(s[b] - s[i]).abs())
                        .then(a.cmp(&b))
                })
                .expect("some point has data");
            own[nearest].clone().expect("filtered to points with data")
        })
        .collect())
}

impl Oracle {
    /// The oracle of pass `pass` from runs already made: `points_s_mm` are the constraint
    /// points (ascending), each run's `points` one entry per point.
    pub fn from_runs(
        pass: usize,
        points_s_mm: Vec<f64>,
        runs: Vec<OracleRun>,
        merge_tol_mm_s: f64,
    ) -> Result<Oracle, OracleError> {
        let n = points_s_mm.len();
        if let Some(r) = runs.iter().find(|r| r.points.len() != n) {
            return Err(OracleError::Points {
                percent: r.percent,
                got: r.points.len(),
                want: n,
            });
        }
        // Runs at one level are repeats of one trajectory: their mean and spread per point.
        let mut levels: Vec<f64> = runs.iter().map(|r| r.percent).collect();
        levels.sort_by(f64::total_cmp);
        levels.dedup_by(|a, b| a.total_cmp(b).is_eq());
        let pairs = |i: usize, torque: bool| -> Vec<Pair> {
            levels
                .iter()
                .filter_map(|&level| {
                    let got: Vec<(f64, f64)> = runs
                        .iter()
                        .filter(|r| r.percent.total_cmp(&level).is_eq())
                        .filter_map(|r| r.points[i])
                        .filter_map(|p| {
                            let y = if torque {
                                p.torque_nm?
                            } else {
                                p.contour_error_um
                            };
                            Some((p.feed_mm_s, y))
                        })
                        .collect();
                    let n = got.len() as f64;
                    if got.is_empty() {
                        return None;
                    }
                    let feed = got.iter().map(|g| g.0).sum::<f64>() / n;
                    let mean = got.iter().map(|g| g.1).sum::<f64>() / n;
                    let sigma = if got.len() > 1 {
                        (got.iter().map(|g| (g.1 - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
                    } else {
                        0.0
                    };
                    Some(Pair { feed, mean, sigma })
                })
                .collect()
        };
        let mut borrowed_e = 0;
        let mut borrowed_t = 0;
        let contour = fill_from_neighbours(
            &points_s_mm,
            (0..n)
                .map(|i| Curve::new(pairs(i, false), merge_tol_mm_s))
                .collect(),
            "contour error",
            &mut borrowed_e,
        )?;
        let torque = fill_from_neighbours(
            &points_s_mm,
            (0..n)
                .map(|i| Curve::new(pairs(i, true), merge_tol_mm_s))
                .collect(),
            "torque",
            &mut borrowed_t,
        )?;
        Ok(Oracle {
            pass,
            points_s_mm,
            contour,
            torque,
            borrowed: borrowed_e.max(borrowed_t),
            runs,
        })
    }

    /// Runs pass `pass` on the twin at every level of `settings` and builds its oracle from
    /// the logs.
    pub fn build(
        bench: &Bench,
        pass: usize,
        settings: &OracleSettings,
    ) -> Result<Oracle, CampaignError> {
        let levels = settings
            .levels()
            .map_err(|e| CampaignError::Program(format!("oracle: {e}")))?;
        let p = bench.pass(pass)?;
        let map = PointMap::new(bench, pass)?;
        let mut runs = Vec::with_capacity(levels.len());
        for (k, &percent) in levels.iter().enumerate() {
            let traj = run_profile(bench, p, settings, percent)?;
            for repeat in 0..settings.repeats {
                let mut r = map.measure(bench, &traj, run_seed(settings.seed, pass, k, repeat))?;
                r.percent = percent;
                r.repeat = repeat;
                runs.push(r);
            }
        }
        Oracle::from_runs(pass, map.points_s_mm, runs, settings.merge_tol_mm_s)
            .map_err(|e| pass_err(pass, e))
    }

    pub fn pass(&self) -> usize {
        self.pass
    }

    /// The runs it was built from, ascending in level.
    pub fn runs(&self) -> &[OracleRun] {
        &self.runs
    }

    /// Points that no run sampled and that took a neighbour's response (the larger count of
    /// the two quantities).
    pub fn borrowed_points(&self) -> usize {
        self.borrowed
    }

    /// The nodes of point `point` after merging: contour error and torque, each as
    /// (feed mm/s, measured, answered) — the answer being the upper envelope, which differs
    /// from the measurement only at a dip. None for an index out of range.
    pub fn nodes(&self, point: usize) -> Option<[Vec<Node>; 2]> {
        let nodes = |c: &Curve| -> Vec<Node> {
            (0..c.feed.len())
                .map(|i| Node {
                    feed_mm_s: c.feed[i],
                    measured: c.measured[i],
                    answered: c.value[i],
                    sigma: c.sigma[i],
                })
                .collect()
        };
        Some([
            nodes(self.contour.get(point)?),
            nodes(self.torque.get(point)?),
        ])
    }
}

impl Predictor for Oracle {
    fn points_s_mm(&self) -> &[f64] {
        &self.points_s_mm
    }

    /// σ is 0 unless the levels were repeated (module docs). An index out of range gets an
    /// infinite mean (a constraint nothing satisfies).
    fn predict(&self, point: usize, feed_mm_s: f64) -> PointPrediction {
        let band = |c: Option<&Curve>| match c {
            Some(c) => c.eval(feed_mm_s),
            None => Band {
                mean: f64::INFINITY,
                ..Band::default()
            },
        };
        PointPrediction {
            contour_error_um: band(self.contour.get(point)),
            torque_nm: band(self.torque.get(point)),
        }
    }
}

/// The constraint points of a pass and the augmented rows each owns.
struct PointMap {
    pass: usize,
    points_s_mm: Vec<f64>,
    /// The contour sample point j of each constraint point.
    sample_points: Vec<usize>,
    /// The contour sample point that owns each augmented row (Eq. 12).
    owner: Vec<usize>,
    n_contour: usize,
    learn: LearnSettings,
}

impl PointMap {
    fn new(bench: &Bench, pass: usize) -> Result<PointMap, CampaignError> {
        bench.pass(pass)?;
        let learn = oracle_learn_settings();
        // The learned predictor's points, from an empty store: the same set by construction.
        let points = Store::new(bench.geom, learn.clone(), learn::Strategy::PassToPass)
            .and_then(|s| s.predictor(bench.geom, pass))
            .map_err(|e| pass_err(pass, e))?;
        let (_, table, _) = bench
            .geom
            .table_of(pass)
            .ok_or_else(|| pass_err(pass, learn::LearnError::NotMatched { pass }))?;
        let n_contour = table.s_star_mm.len();
        // Eq. 12 on the uniform s*, as the store assigns the rows to the models.
        let na = learn.augmented_points;
        let owner = learn::assign_eq12(
            &(0..n_contour).map(|j| j as f64).collect::<Vec<_>>(),
            &(0..na)
                .map(|k| k as f64 * (n_contour - 1) as f64 / (na - 1) as f64)
                .collect::<Vec<_>>(),
        );
        Ok(PointMap {
            pass,
            points_s_mm: points.points_s_mm().to_vec(),
            sample_points: points.sample_points(),
            owner,
            n_contour,
            learn,
        })
    }

    /// Runs `traj` on the twin and reads the log: per constraint point, the peak over its
    /// rows and their highest feed. `percent` of the result is NaN (the caller's to set).
    fn measure(
        &self,
        bench: &Bench,
        traj: &Trajectory,
        seed: u64,
    ) -> Result<OracleRun, CampaignError> {
        let pass = self.pass;
        let p = bench.pass(pass)?;
        let log = twin::simulate(bench.machine, &bench.work, pass, traj, seed)
            .map_err(|e| pass_err(pass, e))?;
        let m = twin::measure(&log, p);
        let obs = run::observe(bench.geom, pass, &log.to_csv(), &self.learn)?;
        let mut at_j: Vec<Option<PointSample>> = vec![None; self.n_contour];
        for (row, &j) in obs.rows.iter().zip(&self.owner) {
            let Some(row) = row else { continue };
            let s = at_j[j].get_or_insert(PointSample {
                feed_mm_s: row.feed_mm_s,
                contour_error_um: row.contour_error_um,
                torque_nm: row.torque_nm,
            });
            s.feed_mm_s = s.feed_mm_s.max(row.feed_mm_s);
            s.contour_error_um = s.contour_error_um.max(row.contour_error_um);
            s.torque_nm = match (s.torque_nm, row.torque_nm) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            };
        }
        Ok(OracleRun {
            percent: f64::NAN,
            repeat: 0,
            seed,
            cycle_time_s: duration_s(traj),
            max_contour_error_um: m.max_contour_error_um,
            max_torque_nm: m.max_torque_nm,
            points: self.sample_points.iter().map(|&j| at_j[j]).collect(),
        })
    }
}

/// What the oracle reads from one twin run of `pass` on any trajectory `traj` with `seed`:
/// per constraint point (in the oracle's order) the peak contour error and torque over the
/// point's rows and their highest feed, and the log's maxima. `percent` is NaN.
pub fn measure_run(
    bench: &Bench,
    pass: usize,
    traj: &Trajectory,
    seed: u64,
) -> Result<OracleRun, CampaignError> {
    PointMap::new(bench, pass)?.measure(bench, traj, seed)
}

/// The learning settings the oracle reads logs with: the defaults, with peaks (the window
/// maximum) as targets, since the limits bound peaks.
fn oracle_learn_settings() -> LearnSettings {
    let mut s = LearnSettings::default();
    s.locate.aggregate = learn::Aggregate::Max;
    s
}

/// The trajectory of a run at `percent` % of the kinematic limits.
fn run_profile(
    bench: &Bench,
    p: &Pass,
    settings: &OracleSettings,
    percent: f64,
) -> Result<Trajectory, CampaignError> {
    match settings.profile {
        RunProfile::AlongPath => run::percent_profile(p, bench.spindle_rpm, bench.limits, percent),
        RunProfile::Optimizer => {
            let lim = bench.limits.scaled_kinematics(percent / 100.0);
            let r = crate::pipeline::optimize(p, &lim, None, settings.optimizer, &settings.optim)
                .map(|o| o.result)
                .map_err(|e| pass_err(p.id, format!("the run at {percent} %: {e}")))?;
            Ok(r.to_trajectory(bench.spindle_rpm))
        }
    }
}

/// The seed of confirmation run `r` of `pass` (module docs).
pub fn confirm_seed(seed: u64, pass: usize, r: usize) -> u64 {
    seed.wrapping_add(pass as u64)
        .wrapping_add((r as u64) << 48)
}

/// The seed of repeat `r` of level `k` of `pass` (module docs).
pub fn run_seed(seed: u64, pass: usize, k: usize, r: usize) -> u64 {
    seed.wrapping_add(pass as u64)
        .wrapping_add((k as u64 + 1) << 32)
        .wrapping_add((r as u64) << 40)
}

fn duration_s(t: &Trajectory) -> f64 {
    t.samples.last().map_or(0.0, |s| s.t_s) - t.samples.first().map_or(0.0, |s| s.t_s)
}

/// What running a pass on the twin and reading its log needs: the machine, the program, the
/// learning side's geometry, the limits and the spindle speed.
#[derive(Clone, Copy)]
pub struct Bench<'a> {
    pub machine: &'a Machine,
    pub work: Workpiece<'a>,
    pub geom: &'a Geometry<'a>,
    pub limits: &'a Limits,
    pub spindle_rpm: f64,
}

impl Bench<'_> {
    fn pass(&self, id: usize) -> Result<&Pass, CampaignError> {
        let n = self.work.analysis.passes.len();
        self.work.analysis.passes.get(id).ok_or_else(|| {
            CampaignError::Program(format!(
                "pass {id} does not exist: the program has {n} passes (0..{})",
                n.saturating_sub(1)
            ))
        })
    }
}

/// One run of the oracle-optimized trajectory on the twin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Confirmation {
    pub seed: u64,
    pub max_contour_error_um: f64,
    pub max_torque_nm: f64,
}

/// The oracle yardstick of one pass.
#[derive(Debug, Clone, Serialize)]
pub struct PassYardstick {
    pub id: usize,
    pub level: usize,
    pub class: String,
    pub length_mm: f64,
    /// `caps` or `slp`.
    pub optimizer: String,
    /// Cycle time of the oracle-optimized trajectory, s.
    pub oracle_cycle_time_s: f64,
    /// Cycle time of the conservative profile (the protocol's first-level share, paper 40 %, of
    /// the kinematic limits), s.
    pub conservative_cycle_time_s: f64,
    /// Cycle time of the same optimizer under the kinematic limits alone, s: the bound no
    /// model can beat.
    pub kinematic_only_cycle_time_s: f64,
    /// The largest ratio to its limit of the oracle's own contour error and torque along
    /// the optimized trajectory (the optimizer's exact check): above 1 where the optimizer
    /// could not keep what the oracle says.
    pub predicted_contour_error_ratio: f64,
    pub predicted_torque_ratio: f64,
    /// The twin's measurement of the oracle-optimized trajectory (by [`twin::measure`]; the
    /// largest over the confirmation runs).
    pub max_contour_error_um: f64,
    pub contour_error_limit_um: f64,
    pub contour_error_ratio: f64,
    pub max_torque_nm: f64,
    pub torque_limit_nm: f64,
    pub torque_ratio: f64,
    /// The largest ratio to its limit of feed, acceleration and jerk, by the optimizer's
    /// exact check.
    pub kinematic_max_ratio: f64,
    /// The twin confirms the oracle's optimum: measured error and torque within their limits
    /// and the kinematics within 1 % (the campaign's tolerance for executing a trajectory).
    pub within_limits: bool,
    /// Constraint points where the measured peak exceeded its limit (as the campaign counts),
    /// summed over the confirmation runs.
    pub violations: Violations,
    /// Each confirmation run of the optimized trajectory on the twin; the maxima above are
    /// the largest over them.
    pub confirmations: Vec<Confirmation>,
    /// Caps: points where the oracle allowed no feed above the conservative one; SLP:
    /// windows that used the backup profile.
    pub backups: usize,
    /// Points no run sampled (they took a neighbour's response).
    pub borrowed_points: usize,
    /// The twin runs the oracle was built from.
    pub runs: Vec<OracleRun>,
    /// Building the oracle (twin runs and reading their logs), optimizing (with the oracle,
    /// and without a model for the kinematic bound), confirming, and all together, s of
    /// compute.
    pub build_time_s: f64,
    pub optimize_time_s: f64,
    pub confirm_time_s: f64,
    pub compute_time_s: f64,
    /// The oracle-optimized trajectory.
    #[serde(skip)]
    pub trajectory: Trajectory,
}

impl PassYardstick {
    /// What a campaign report keeps of it.
    pub fn summary(&self) -> super::report::OracleSummary {
        super::report::OracleSummary {
            oracle_cycle_time_s: self.oracle_cycle_time_s,
            kinematic_only_cycle_time_s: self.kinematic_only_cycle_time_s,
            max_contour_error_um: self.max_contour_error_um,
            max_torque_nm: self.max_torque_nm,
            within_limits: self.within_limits,
            compute_time_s: self.compute_time_s,
        }
    }
}

/// Builds the oracle of `pass`, optimizes the pass with it and confirms the result on the
/// twin (module docs). An optimizer error is an error; what the twin measures is data.
pub fn yardstick(
    bench: &Bench,
    pass: usize,
    settings: &OracleSettings,
) -> Result<PassYardstick, CampaignError> {
    let started = Instant::now();
    let oracle = Oracle::build(bench, pass, settings)?;
    let build_time_s = started.elapsed().as_secs_f64();
    let mut y = evaluate(bench, &oracle, settings)?;
    y.build_time_s = build_time_s;
    y.compute_time_s += build_time_s;
    Ok(y)
}

/// [`yardstick`] with an oracle already built: optimizes its pass with it and confirms the
/// result on the twin. `build_time_s` of the result is 0.
pub fn evaluate(
    bench: &Bench,
    oracle: &Oracle,
    settings: &OracleSettings,
) -> Result<PassYardstick, CampaignError> {
    let started = Instant::now();
    let pass = oracle.pass;
    let p = bench.pass(pass)?;
    settings
        .levels()
        .map_err(|e| CampaignError::Program(format!("oracle: {e}")))?;
    let build_time_s = 0.0;
    let conservative = run::percent_profile(
        p,
        bench.spindle_rpm,
        bench.limits,
        super::protocol::Percents::of(bench.limits).first_level,
    )?;
    let t_opt = Instant::now();
    let crate::pipeline::Optimized {
        result, backups, ..
    } = crate::pipeline::optimize(
        p,
        bench.limits,
        Some(oracle),
        settings.optimizer,
        &settings.optim,
    )
    .map_err(|e| pass_err(pass, format!("the optimizer gave up: {e}")))?;
    let optimize_time_s = t_opt.elapsed().as_secs_f64();
    let free =
        crate::pipeline::optimize(p, bench.limits, None, settings.optimizer, &settings.optim)
            .map(|o| o.result)
            .map_err(|e| pass_err(pass, format!("the optimizer gave up: {e}")))?;
    let traj = result.to_trajectory(bench.spindle_rpm);
    let t_confirm = Instant::now();
    let e_max = bench.limits.contour_error_um(p.class);
    let t_max = bench.limits.torque_nm;
    let (confirmations, violations) = confirm(bench, oracle, settings, &traj, (e_max, t_max))?;
    let worst = |f: fn(&Confirmation) -> f64| confirmations.iter().map(f).fold(0.0, f64::max);
    let m = twin::PassMeasure {
        max_contour_error_um: worst(|c| c.max_contour_error_um),
        max_torque_nm: worst(|c| c.max_torque_nm),
        max_contour_error_at_mm: f64::NAN,
        max_torque_at_mm: f64::NAN,
    };
    let confirm_time_s = t_confirm.elapsed().as_secs_f64();
    let kinematic_max_ratio = result.check.max_ratio.kinematic();
    let contour_error_ratio = m.max_contour_error_um / e_max;
    let torque_ratio = m.max_torque_nm / t_max;
    Ok(PassYardstick {
        id: pass,
        level: p.level,
        class: run::class_name(p.class).into(),
        length_mm: p.path.length(),
        optimizer: settings.optimizer.name().into(),
        oracle_cycle_time_s: duration_s(&traj),
        conservative_cycle_time_s: duration_s(&conservative),
        kinematic_only_cycle_time_s: free.cycle_time_s,
        predicted_contour_error_ratio: result.check.max_ratio.contour_error,
        predicted_torque_ratio: result.check.max_ratio.torque,
        max_contour_error_um: m.max_contour_error_um,
        contour_error_limit_um: e_max,
        contour_error_ratio,
        max_torque_nm: m.max_torque_nm,
        torque_limit_nm: t_max,
        torque_ratio,
        kinematic_max_ratio,
        within_limits: contour_error_ratio <= 1.0
            && torque_ratio <= 1.0
            && kinematic_max_ratio <= 1.0 + run::KINEMATIC_TOL,
        violations,
        confirmations,
        backups,
        borrowed_points: oracle.borrowed_points(),
        runs: oracle.runs.clone(),
        build_time_s,
        optimize_time_s,
        confirm_time_s,
        compute_time_s: started.elapsed().as_secs_f64(),
        trajectory: traj,
    })
}

/// Runs the oracle's trajectory `traj` on the twin `settings.confirm_runs` times (at least
/// once), each run with its own seed: each run's measured maxima, and the sample points over
/// the contour-error and torque limits `(e_max_um, t_max_nm)`, summed over the runs.
fn confirm(
    bench: &Bench,
    oracle: &Oracle,
    settings: &OracleSettings,
    traj: &Trajectory,
    (e_max_um, t_max_nm): (f64, f64),
) -> Result<(Vec<Confirmation>, Violations), CampaignError> {
    let pass = oracle.pass;
    let p = bench.pass(pass)?;
    let s_ref = run::reference_s_mm(traj, p.path.length());
    let mut confirmations = Vec::with_capacity(settings.confirm_runs);
    let mut violations = Violations::default();
    for r in 0..settings.confirm_runs.max(1) {
        let seed = confirm_seed(settings.seed, pass, r);
        let log = twin::simulate(bench.machine, &bench.work, pass, traj, seed)
            .map_err(|e| pass_err(pass, e))?;
        let m = twin::measure(&log, p);
        let maxima = run::point_maxima(&p.path, &log, &s_ref, oracle.points_s_mm());
        violations.add(Violations {
            contour_error: maxima.iter().filter(|m| m.0 > e_max_um).count(),
            torque: maxima.iter().filter(|m| m.1 > t_max_nm).count(),
        });
        confirmations.push(Confirmation {
            seed,
            max_contour_error_um: m.max_contour_error_um,
            max_torque_nm: m.max_torque_nm,
        });
    }
    Ok((confirmations, violations))
}

/// The passes of the last level a campaign of `max_levels` levels machines (all levels when
/// None) that have a matching table, in machining order: the passes whose oracle the demo
/// sets against the campaigns' last level (issue 15 item 8). The part is read as the
/// campaign reads it.
pub fn last_level_passes(
    input: &PartInput,
    machine: &Machine,
    max_levels: Option<usize>,
) -> Result<Vec<usize>, CampaignError> {
    let part = run::load(input, 2.0 * machine.tool_radius_mm())?;
    let geom = Geometry::new(&part.analysis, &Default::default(), part.tool_diameter_mm)
        .map_err(|e| CampaignError::Program(format!("{}: {e}", input.name)))?;
    let levels = &part.analysis.levels;
    let last = max_levels.unwrap_or(levels.len()).min(levels.len());
    Ok(last
        .checked_sub(1)
        .and_then(|l| levels.get(l))
        .map(|l| {
            l.passes
                .iter()
                .copied()
                .filter(|&id| geom.table_of(id).is_some())
                .collect()
        })
        .unwrap_or_default())
}

/// The yardsticks of the passes `passes` of a part (all passes with a matching table when
/// None), in the given order; `progress` is called after each. The tool diameter and
/// spindle speed are read as the campaign reads them.
pub fn yardsticks(
    input: &PartInput,
    machine: &Machine,
    limits: &Limits,
    passes: Option<&[usize]>,
    settings: &OracleSettings,
    progress: &mut dyn FnMut(&PassYardstick),
) -> Result<Vec<PassYardstick>, CampaignError> {
    limits
        .validate()
        .map_err(|e| CampaignError::Program(e.to_string()))?;
    settings
        .levels()
        .map_err(|e| CampaignError::Program(format!("oracle: {e}")))?;
    let part = run::load(input, 2.0 * machine.tool_radius_mm())?;
    let geom = Geometry::new(&part.analysis, &Default::default(), part.tool_diameter_mm)
        .map_err(|e| CampaignError::Program(format!("{}: {e}", input.name)))?;
    let bench = Bench {
        machine,
        work: Workpiece {
            segments: &part.segments,
            analysis: &part.analysis,
        },
        geom: &geom,
        limits,
        spindle_rpm: part.spindle_rpm,
    };
    let ids: Vec<usize> = match passes {
        Some(ids) => {
            for &id in ids {
                bench.pass(id)?;
                if geom.table_of(id).is_none() {
                    return Err(pass_err(id, learn::LearnError::NotMatched { pass: id }));
                }
            }
            ids.to_vec()
        }
        None => (0..part.analysis.passes.len())
            .filter(|&id| geom.table_of(id).is_some())
            .collect(),
    };
    let mut out = Vec::with_capacity(ids.len());
    for id in ids {
        let y = yardstick(&bench, id, settings)?;
        progress(&y);
        out.push(y);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(pairs: &[(f64, f64)]) -> Curve {
        let pairs = pairs
            .iter()
            .map(|&(feed, mean)| Pair {
                feed,
                mean,
                sigma: 0.0,
            })
            .collect();
        Curve::new(pairs, 0.05).unwrap()
    }

    fn at(c: &Curve, v: f64) -> (f64, f64) {
        let b = c.eval(v);
        assert_eq!((b.sigma, b.d_sigma_d_feed), (0.0, 0.0));
        (b.mean, b.d_mean_d_feed)
    }

    #[test]
    fn exact_at_nodes_linear_between_and_never_falling() {
        let c = curve(&[(6.0, 8.0), (3.0, 5.0), (12.0, 7.0), (9.0, 11.0)]);
        assert_eq!(at(&c, 3.0), (5.0, 1.0));
        assert_eq!(at(&c, 6.0).0, 8.0);
        assert_eq!(at(&c, 9.0).0, 11.0);
        // Between: linear, with the piece's slope (the piece above at a node).
        assert_eq!(at(&c, 4.5), (6.5, 1.0));
        assert_eq!(at(&c, 7.5), (9.5, 1.0));
        // The dip at 12 mm/s is read as the envelope: 11 µm there and beyond.
        assert_eq!(c.measured[3], 7.0);
        assert_eq!(at(&c, 12.0), (11.0, 0.0));
        assert_eq!(at(&c, 10.5), (11.0, 0.0));
        assert_eq!(at(&c, 15.0), (11.0, 0.0));
        // Below the bottom, the first slope, and never below zero.
        assert_eq!(at(&c, 1.0), (3.0, 1.0));
        assert_eq!(at(&c, -10.0), (0.0, 0.0));
        assert_eq!(c.eval(f64::NAN).mean, f64::INFINITY);
        // Rising at the top: extrapolated with the last slope.
        let up = curve(&[(3.0, 5.0), (6.0, 8.0)]);
        assert_eq!(at(&up, 9.0), (11.0, 1.0));
    }

    #[test]
    fn close_feeds_are_merged_and_one_node_is_a_constant() {
        let c = curve(&[(5.0, 4.0), (5.04, 6.0), (10.0, 10.0)]);
        assert_eq!(c.feed.len(), 2);
        assert!((c.feed[0] - 5.02).abs() < 1e-12 && c.value[0] == 5.0);
        let one = curve(&[(5.0, 4.0)]);
        assert_eq!(at(&one, 14.0), (4.0, 0.0));
        let nan = Pair {
            feed: f64::NAN,
            mean: 1.0,
            sigma: 0.0,
        };
        assert!(Curve::new(vec![nan], 0.05).is_none());
    }

    fn run_with(percent: f64, repeat: usize, points: Vec<Option<PointSample>>) -> OracleRun {
        OracleRun {
            percent,
            repeat,
            seed: 0,
            cycle_time_s: 0.0,
            max_contour_error_um: 0.0,
            max_torque_nm: 0.0,
            points,
        }
    }

    fn sample(v: f64, e: f64) -> Option<PointSample> {
        Some(PointSample {
            feed_mm_s: v,
            contour_error_um: e,
            torque_nm: Some(e / 100.0),
        })
    }

    #[test]
    fn missing_points_use_the_runs_that_have_them_and_then_a_neighbour() {
        let runs = vec![
            run_with(
                20.0,
                0,
                vec![sample(3.0, 3.0), None, None, sample(3.0, 1.0)],
            ),
            run_with(
                40.0,
                0,
                vec![sample(6.0, 6.0), sample(6.0, 9.0), None, None],
            ),
        ];
        let o = Oracle::from_runs(0, vec![0.0, 1.0, 2.0, 4.0], runs, 0.05).unwrap();
        assert_eq!(o.borrowed_points(), 1);
        // Point 1 has only the 40 % run: a constant.
        assert_eq!(o.predict(1, 3.0).contour_error_um.mean, 9.0);
        // Point 2 has nothing: it takes point 1's (1 mm away; point 3 is 2 mm away).
        assert_eq!(o.predict(2, 6.0).contour_error_um.mean, 9.0);
        assert_eq!(o.predict(0, 4.5).contour_error_um.mean, 4.5);
        assert!((o.predict(0, 4.5).torque_nm.d_mean_d_feed - 0.01).abs() < 1e-12);
        assert_eq!(o.predict(0, 4.5).contour_error_um.sigma, 0.0);
        assert_eq!(o.predict(9, 4.5).contour_error_um.mean, f64::INFINITY);
        let none = vec![run_with(20.0, 0, vec![None, None])];
        assert!(matches!(
            Oracle::from_runs(0, vec![0.0, 1.0], none, 0.05),
            Err(OracleError::NoData { .. })
        ));
        let short = vec![run_with(20.0, 0, vec![None])];
        assert!(matches!(
            Oracle::from_runs(0, vec![0.0, 1.0], short, 0.05),
            Err(OracleError::Points { .. })
        ));
    }

    #[test]
    fn repeats_give_the_mean_and_their_spread() {
        let runs = vec![
            run_with(50.0, 0, vec![sample(7.5, 9.0)]),
            run_with(50.0, 1, vec![sample(7.5, 11.0)]),
            run_with(100.0, 0, vec![sample(15.0, 14.0)]),
            run_with(100.0, 1, vec![sample(15.0, 18.0)]),
        ];
        let o = Oracle::from_runs(0, vec![0.0], runs, 0.05).unwrap();
        let b = o.predict(0, 7.5).contour_error_um;
        assert_eq!(b.mean, 10.0);
        assert!((b.sigma - 2f64.sqrt()).abs() < 1e-12);
        let b = o.predict(0, 11.25).contour_error_um;
        assert!((b.mean - 13.0).abs() < 1e-12);
        assert!((b.sigma - 1.5 * 2f64.sqrt()).abs() < 1e-12);
        assert!((b.d_sigma_d_feed - 2f64.sqrt() / 7.5).abs() < 1e-12);
        // The bound a learned model's would be: mean + 3σ.
        assert!((b.bound() - (13.0 + 4.5 * 2f64.sqrt())).abs() < 1e-12);
    }

    #[test]
    fn levels_are_clamped_sorted_and_checked() {
        let s = OracleSettings {
            levels_percent: vec![150.0, 20.0, 100.0, 10.0],
            ..Default::default()
        };
        assert_eq!(s.levels().unwrap(), vec![10.0, 20.0, 100.0]);
        for bad in [vec![], vec![0.0], vec![f64::NAN], vec![-5.0]] {
            let s = OracleSettings {
                levels_percent: bad,
                ..Default::default()
            };
            assert!(s.levels().is_err());
        }
        let s = OracleSettings {
            repeats: 0,
            ..Default::default()
        };
        assert!(s.levels().is_err());
    }
}
