//! The cap planner: a fast optimizer for the same constraints, by their structure.
//!
//! A learned model constrains the feed only through the feed at each constraint point:
//! bound_j(v) = mean_j(v) + 3σ_j(v) ≤ limit, with the mean linear in v and σ the root of a
//! convex quadratic, so bound_j is convex in v and its feasible feeds are one interval. Its
//! top, v_j (found here by a scan and bisection), is the highest feed the model allows at
//! point j; where no feed at or above the conservative one is feasible, v_j is the
//! conservative feed (the paper's backup). The
//! fastest progress under these caps, the reference's geometric caps (curvature, curvature
//! steps, kinks, sampled blends) and the kinematic limits is then a one-dimensional
//! jerk-limited profile ([`super::profile`], built sample by sample as the yardstick builds
//! its own), with the path's tangential acceleration and jerk held to the share each cell's
//! curvature leaves on the axes ([`tangential_shares`]). Between two points the cap is the
//! smaller of theirs.
//!
//! It trades the SLP's per-window optimality for speed (no LP; one pass over the path) and
//! is checked by the same exact check. The campaign uses it by default; `--optimizer slp`
//! runs the paper's SLP ([`super::optimize_pass`]).

use super::check::{self, CheckInput, Scales};
use super::reference::Reference;
use super::{OptimError, PassResult, PassSample};
use crate::geom::passes::PassClass;
use crate::geom::path::Path;
use crate::learn::Predictor;
use crate::limits::Limits;
use std::time::Instant;

/// Corner angle and fine-chord length of the reference, as the SLP's defaults.
const CORNER_DEG: f64 = 15.0;
const FINE_CHORD_MM: f64 = 1.0;

/// Share of the jerk limit the geometric caps use.
const JERK_MARGIN: f64 = 0.8;

/// Grid of the geometric caps the SLP uses, mm.
pub(crate) const CAP_STEP_MM: f64 = 0.02;

/// Grid of the cap planner's geometric caps and profile, mm: a low cap holds over about three
/// cells, so at a sharp corner (a crawl below 1 mm/s) each µm of cell costs a few ms
/// (the gear at the real J: 1.23–1.36× the reference on 5 µm, 1.15–1.27× on 2 µm).
pub(crate) const PLANNER_STEP_MM: f64 = 0.002;

/// The feed caps the reference's own geometry sets, as a function of arc length along the
/// path (mm → mm/s), on a grid of `step_mm` (mm): with κ the curvature of the reference
/// (from its tangents, one grid step apart) and θ the turn over a step,
/// - normal acceleration v²κ ≤ A: v ≤ √(A/κ);
/// - a curvature step Δκ (line into arc) steps the normal acceleration within one sample:
///   v ≤ √(J·Ts/Δκ);
/// - a kink (a turn much larger than the curvature explains) turns the velocity within one
///   sample, a jerk of 2v·sin(θ/2)/Ts²: v ≤ J·Ts²/(2 sin(θ/2));
/// - (the cap planner's rule only) the velocity turning at a constant feed is a jerk κ²v³
///   along the tangent: v ≤ ∛(0.75·J/κ²), so that a tight fillet (κ = 10/mm) leaves the
///   path's own acceleration a quarter of J (where it took all of J, the profile could not
///   change its feed there and crawled or stopped).
///
/// Where these put a cell's cap under [`SIM_SHARE`] of F_max, the cap is instead the highest
/// constant feed at which the reference, sampled as the exact check samples it, stays within
/// the limits over the cell ([`constant_feed_ok`]): a sharp corner is blended over a few µm,
/// which a crawl passes in many samples, and a smoothed run of µm chords has curvature jumps
/// at its table nodes that no formula here sees.
pub(crate) fn geometric_caps<'a>(
    reference: &'a Reference,
    length_mm: f64,
    limits: &Limits,
    ts_s: f64,
    step_mm: f64,
) -> impl Fn(f64) -> f64 + 'a {
    let grid = Grid::new(reference, length_mm, step_mm, false);
    caps_by_rule(reference, &grid, length_mm, limits, ts_s, &SLP_RULE)
}

/// How [`caps_by_rule`] reads a curvature step and how much of the jerk limit it spends.
struct StepRule {
    /// Share of the jerk limit the step, kink and sampled caps use.
    jerk_share: f64,
    /// The largest sampled jerk a curvature step Δκ makes at a constant feed v, over
    /// v²·Δκ/T_s (the worst sampling phase of the check's third difference gives 3/4; the
    /// SLP's caps keep 1, with their margin).
    phase_factor: f64,
    /// Whether a step is also read over two cells, so that one falling inside a cell (half
    /// its Δκ on each side of it) counts whole.
    two_cells: bool,
    /// Whether the curvature and step caps hold the normal acceleration and jerk on each axis
    /// (as the check does: their share on the axis nearest the normal, max(|n_x|, |n_y|) ≥
    /// 1/√2) rather than along the normal.
    per_axis: bool,
    /// Share of J the turning of the velocity at a constant feed, κ²v³, may take on an axis
    /// (`None`: not capped).
    turning_share: Option<f64>,
    /// Whether a cell's sampled cap (see [`constant_feed_ok`]) holds over that cell alone,
    /// not also over the cells either side as every formula's cap does, where J swings the
    /// acceleration through A_max within one sample (A_max / J_max < T_s). The sampling
    /// already reads the reference three samples either side of the cell, and at such a J the
    /// profile leaves a crawl at once: the spread held the gear's tooth-root crawls over
    /// 8–11 samples where the time-optimal profile touches its least feed for one or two
    /// (3–4 ms per root at J = 10⁹ mm/s³). At the real J the spread stays: without it the
    /// profile reached the crawls later and re-planning lowered more caps (gear pass 2
    /// 1.0178 → 1.0199 of the jerk-limited reference).
    sampled_alone_at_fast_jerk: bool,
}

/// The SLP's caps: its guidance rows were tuned on these.
const SLP_RULE: StepRule = StepRule {
    jerk_share: JERK_MARGIN,
    phase_factor: 1.0,
    two_cells: false,
    per_axis: false,
    turning_share: None,
    sampled_alone_at_fast_jerk: false,
};

/// Share of J a curve's turning at a constant feed (κ²v³) may take under the cap planner's
/// caps, so that the path's own jerk keeps some.
const TURN_SHARE: f64 = 0.75;
/// Share of the jerk a curve's turning leaves that the tangential acceleration's term
/// 3κv·s̈ may take.
const ACC_OF_JERK_LEFT: f64 = 0.5;

/// The cap planner's: the exact worst case of a step, read whole, at the share of J that the
/// re-planning leaves for the path's own tangential jerk.
const PLANNER_RULE: StepRule = StepRule {
    jerk_share: 0.95,
    phase_factor: 0.75,
    two_cells: true,
    per_axis: true,
    turning_share: Some(TURN_SHARE),
    sampled_alone_at_fast_jerk: true,
};

/// The grid of `step_mm` (at most) over a pass, read once for the geometric caps and the
/// tangential shares.
struct Grid {
    /// Cells.
    m: usize,
    /// Their width, mm.
    ds: f64,
    /// The reference's tangent angle at each of the m + 1 nodes, radians.
    angles: Vec<f64>,
    /// The turn over each cell (from its first node's angle to its second's, within ±π),
    /// radians: read by both the geometric caps and the tangential shares.
    turns: Vec<f64>,
    /// Per cell, |cos| and |sin| of the mean of its nodes' angles: the shares of the cell's
    /// tangent (and normal) on the axes (empty unless asked for).
    axes: Vec<[f64; 2]>,
}

impl Grid {
    /// The grid over a pass of `length_mm`, with the cells' axis shares if `with_axes`.
    fn new(reference: &Reference, length_mm: f64, step_mm: f64, with_axes: bool) -> Grid {
        let to_ref = reference.length_mm() / length_mm;
        let m = ((length_mm / step_mm).ceil() as usize).max(1);
        let ds = length_mm / m as f64;
        // The nodes are in order of arc length: each segment search starts from the last
        // node's segment (the same segment as a search from scratch finds).
        let mut seg = usize::MAX;
        let angles: Vec<f64> = (0..=m)
            .map(|i| {
                let (_, t) = reference.at_from((i as f64 * ds).min(length_mm) * to_ref, &mut seg);
                t[1].atan2(t[0])
            })
            .collect();
        let turns = angles
            .windows(2)
            .map(|w| crate::geom::path::turn(w[0], w[1]))
            .collect();
        let axes = if with_axes {
            angles
                .windows(2)
                .map(|w| {
                    let mid = 0.5 * (w[0] + w[1]);
                    [mid.cos().abs(), mid.sin().abs()]
                })
                .collect()
        } else {
            Vec::new()
        };
        Grid {
            m,
            ds,
            angles,
            turns,
            axes,
        }
    }

    /// The share of cell `k`'s normal on the axis nearest it, max(|n_x|, |n_y|).
    fn nearest_axis(&self, k: usize) -> f64 {
        match self.axes.get(k) {
            Some(&[c, s]) => s.max(c),
            None => {
                let mid = 0.5 * (self.angles[k] + self.angles[k + 1]);
                mid.sin().abs().max(mid.cos().abs())
            }
        }
    }
}

/// [`geometric_caps`] under a [`StepRule`].
fn caps_by_rule<'a>(
    reference: &'a Reference,
    grid: &Grid,
    length_mm: f64,
    limits: &Limits,
    ts_s: f64,
    rule: &StepRule,
) -> impl Fn(f64) -> f64 + use<'a> {
    let to_ref = reference.length_mm() / length_mm;
    let (m, ds, turn) = (grid.m, grid.ds, &grid.turns);
    // The signed curvature of each step (turn per mm).
    let c: Vec<f64> = turn.iter().map(|t| t / ds).collect();
    // The grid sees a curvature step up to one step late or early: keep a margin.
    let (a_max, j_max) = (limits.acc_mm_s2, rule.jerk_share * limits.jerk_mm_s3);
    let step_cap = |k: usize| -> f64 {
        let mut v = f64::INFINITY;
        // The normal's share on the axis nearest it.
        let axis = if rule.per_axis {
            grid.nearest_axis(k)
        } else {
            1.0
        };
        if c[k].abs() > 1e-12 {
            v = v.min((a_max / (c[k].abs() * axis)).sqrt());
            if let Some(share) = rule.turning_share {
                v = v.min((share * limits.jerk_mm_s3 / (c[k] * c[k] * axis)).cbrt());
            }
        }
        let before = if k > 0 { c[k - 1] } else { 0.0 };
        let after = if k + 1 < c.len() { c[k + 1] } else { 0.0 };
        let across = if rule.two_cells { after - before } else { 0.0 };
        for dk in [c[k] - before, after - c[k], across] {
            let dk = dk.abs() * rule.phase_factor * axis;
            if dk > 1e-9 {
                v = v.min((j_max * ts_s / dk).sqrt());
            }
        }
        // A kink: far more turn than the steps around it explain.
        let smooth = before.abs().min(after.abs()) * ds;
        if turn[k].abs() > 1e-4 && turn[k].abs() > 3.0 * smooth {
            v = v.min(j_max * ts_s * ts_s / (2.0 * (0.5 * turn[k].abs()).sin()));
        }
        v
    };
    let mut caps: Vec<f64> = (0..m).map(step_cap).collect();
    // Where the formulas put the cap low, the feature is a kink or a cluster of tiny chords
    // within a cell, which the reference smooths over a few µm: there the formulas are
    // off both ways (a kink's turn is not within one sample at a crawl, but a smoothed
    // run's curvature jumps at its table nodes). The feed the cell allows at constant speed,
    // by sampling it as the check does, replaces them.
    let (lo_v, hi_v) = (SIM_MIN_SHARE * limits.feed_mm_s, limits.feed_mm_s);
    let alone = rule.sampled_alone_at_fast_jerk
        && super::profile::swing_samples(limits.acc_mm_s2, limits.jerk_mm_s3, ts_s) < 1.0;
    let sampled: Vec<bool> = caps
        .iter()
        .map(|&c| c < SIM_SHARE * limits.feed_mm_s)
        .collect();
    for (k, cap) in caps.iter_mut().enumerate() {
        if sampled[k] {
            let span = (k as f64 * ds * to_ref, (k + 1) as f64 * ds * to_ref);
            let ok = |v: f64| constant_feed_ok(reference, span, v, ts_s, a_max, j_max);
            *cap = if ok(hi_v) {
                hi_v
            } else if !ok(lo_v) {
                lo_v
            } else {
                bisect_top(lo_v.ln(), hi_v.ln(), 14, |x| ok(x.exp())).exp()
            };
        }
    }
    move |s: f64| {
        // `as` truncates toward 0 and takes NaN and negatives to 0 (the floor, clamped,
        // without a call to the software `floor`: the planner looks caps up per cell).
        let i = ((s / ds) as usize).min(m - 1);
        let beside = |k: usize| {
            if alone && sampled[k] {
                f64::INFINITY
            } else {
                caps[k]
            }
        };
        caps[i]
            .min(beside(i.saturating_sub(1)))
            .min(beside((i + 1).min(m - 1)))
    }
}

/// One point of the optimizers' reference x_d(s), y_d(s), for tools outside the crate (the
/// TOPP-RA comparison of `benches/toppra`): arc length s (mm), position (mm) and tangent
/// dx_d/ds, dy_d/ds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ReferencePoint {
    pub s_mm: f64,
    pub x_mm: f64,
    pub y_mm: f64,
    pub dx_ds: f64,
    pub dy_ds: f64,
}

/// Smallest step of [`reference_points`], mm.
const EXPORT_MIN_STEP_MM: f64 = 1e-5;

/// The reference the SLP and the yardstick follow (the settings' default corner angle and
/// fine-chord length, s in the reference's own arc length, 0..L) sampled every `step_mm` and,
/// where the tangent turns by more than `max_turn_rad` between two samples (a blended kink, a
/// tight curve), more finely, down to 10 nm: enough for an interpolating spline to carry its
/// curvature.
pub fn reference_points(path: &Path, step_mm: f64, max_turn_rad: f64) -> Vec<ReferencePoint> {
    let reference = Reference::new(path, CORNER_DEG, FINE_CHORD_MM);
    let length = reference.length_mm();
    let point = |s: f64| {
        let (p, t) = reference.at(s);
        ReferencePoint {
            s_mm: s,
            x_mm: p[0],
            y_mm: p[1],
            dx_ds: t[0],
            dy_ds: t[1],
        }
    };
    if !(length.is_finite() && length > 0.0 && step_mm.is_finite() && step_mm > 0.0) {
        return vec![point(0.0)];
    }
    let turn = |a: &ReferencePoint, b: &ReferencePoint| {
        crate::geom::path::turn(a.dy_ds.atan2(a.dx_ds), b.dy_ds.atan2(b.dx_ds)).abs()
    };
    let m = (length / step_mm).ceil().clamp(1.0, 1e8) as usize;
    let mut out = vec![point(0.0)];
    for k in 1..=m {
        let end = point((k as f64 * length / m as f64).min(length));
        // Subdivide this step until every piece turns by at most `max_turn_rad` (a stack of
        // the pieces still to emit, the nearest on top).
        let mut todo = vec![end];
        while let Some(b) = todo.last().copied() {
            let a = *out.last().unwrap_or(&b);
            if b.s_mm - a.s_mm > EXPORT_MIN_STEP_MM && turn(&a, &b) > max_turn_rad {
                todo.push(point(0.5 * (a.s_mm + b.s_mm)));
            } else {
                out.push(b);
                todo.pop();
            }
        }
    }
    out
}

/// The shares of A and J the path's own (tangential) acceleration and jerk may take in each
/// cell of `step_mm` so that, with the normal terms of a curve at the cell's geometric cap
/// `cap(s)` (at most F), each axis stays within A and J: with t and n the tangent and normal,
/// κ the curvature and v the cap, the axis acceleration and jerk are
///
/// ```text
/// a = t·s̈ + n·κv²,   j = t·(s⃛ − κ²v³) + n·(3κv·s̈ + κ′v³)
/// ```
///
/// so on an axis with |t_c|, |n_c|: s̈ ≤ (A − |n_c|κv²)/|t_c| and s⃛ ≤ (J − |t_c|κ²v³ −
/// 3|n_c|κv·s̈_max)/|t_c| (the κ′ term is the curvature step's, which its cap holds at a
/// constant feed). Cells whose cap is a sampled one (a blend of a few µm, where these
/// continuous terms do not describe the samples) keep the whole of A and J: their constant-
/// feed caps hold them.
fn tangential_shares(
    grid: &Grid,
    limits: &Limits,
    cap: &dyn Fn(f64) -> f64,
) -> impl Fn(f64) -> [f64; 2] + use<> {
    let (m, ds, angles) = (grid.m, grid.ds, &grid.angles);
    let (a_max, j_max, f) = (limits.acc_mm_s2, limits.jerk_mm_s3, limits.feed_mm_s);
    let shares: Vec<[f64; 2]> = (0..m)
        .map(|i| {
            let (last, next) = (angles[i], angles[i + 1]);
            let k = (grid.turns[i] / ds).abs();
            let v = cap((i as f64 + 0.5) * ds).min(f);
            if k < 1e-9 || v < SIM_SHARE * f {
                return [1.0, 1.0];
            }
            let [c, sn] = match grid.axes.get(i) {
                Some(&axes) => axes,
                None => {
                    let mid = 0.5 * (last + next);
                    [mid.cos().abs(), mid.sin().abs()]
                }
            };
            let an = k * v * v;
            let mut acc = a_max;
            for (t, n) in [(c, sn), (sn, c)] {
                if t > 1e-9 {
                    acc = acc.min((a_max - n * an) / t);
                }
            }
            // The tangential acceleration's jerk term 3κv·s̈ may not eat the jerk the
            // turning leaves: keep a share of it for s⃛.
            for (t, n) in [(c, sn), (sn, c)] {
                if n > 1e-9 {
                    let left = (j_max - t * k * k * v * v * v).max(0.0);
                    acc = acc.min(ACC_OF_JERK_LEFT * left / (3.0 * n * k * v));
                }
            }
            let acc = acc.max(0.0);
            let mut jerk = j_max;
            for (t, n) in [(c, sn), (sn, c)] {
                if t > 1e-9 {
                    jerk = jerk.min((j_max - t * k * k * v * v * v - 3.0 * n * k * v * acc) / t);
                }
            }
            [acc / a_max, jerk.max(0.0) / j_max]
        })
        .collect();
    move |s: f64| shares[((s / ds) as usize).min(m - 1)]
}

// The braking distances and envelope live in the motion-profile module; `optim` calls them
// through here.
pub(crate) use crate::motion::{bisect_top, braking_distance_from_mm};

/// Geometric caps under this share of F_max are found by sampling (see [`constant_feed_ok`]).
pub(crate) const SIM_SHARE: f64 = 0.2;
/// The least feed the sampling tries, as a share of F_max.
const SIM_MIN_SHARE: f64 = 1e-3;
/// Most samples one constant-feed trial takes.
const SIM_MAX_SAMPLES: usize = 20_000;

/// Whether the reference sampled every `ts_s` at a constant feed `v` (mm/s) through the
/// reference arc lengths `span` (mm) stays within `a_max` and `j_max` on each axis (the
/// check's finite differences), at two sampling phases.
fn constant_feed_ok(
    reference: &Reference,
    span: (f64, f64),
    v: f64,
    ts_s: f64,
    a_max: f64,
    j_max: f64,
) -> bool {
    let h = v * ts_s;
    // Three samples either side, but not past the ends (where `at` clamps: a standstill, not
    // a feature of the path).
    let from = (span.0 - 3.0 * h).max(0.0);
    let to = (span.1 + 3.0 * h).min(reference.length_mm());
    let n = (((to - from) / h).floor() as usize).min(SIM_MAX_SAMPLES);
    let (a_lim, j_lim) = (a_max * ts_s * ts_s, j_max * ts_s * ts_s * ts_s);
    [0.0, 0.5].into_iter().all(|phase| {
        let mut p = [[0.0f64; 2]; 4];
        let mut seg = usize::MAX;
        (0..n).all(|k| {
            let s = from + (k as f64 + phase) * h;
            p.rotate_left(1);
            p[3] = reference.at_from(s, &mut seg).0;
            k < 3
                || (0..2).all(|c| {
                    let a = p[3][c] - 2.0 * p[2][c] + p[1][c];
                    let j = p[3][c] - 3.0 * p[2][c] + 3.0 * p[1][c] - p[0][c];
                    a.abs() <= a_lim && j.abs() <= j_lim
                })
        })
    })
}

/// The feed cap along the path from caps at constraint points: between two points the lower
/// of theirs, before the first and after the last theirs, none without points.
///
/// Points that share an arc length are one place of the path (s*_0 and s*_100 at the seam of
/// a closed pass): the stretches on both sides are held by the lowest of their caps.
/// Otherwise only the last of them would count, and s*_0's cap would never apply.
pub(crate) fn stretch_caps(points: &[f64], mut caps: Vec<f64>) -> impl Fn(f64) -> f64 + '_ {
    for i in 1..points.len() {
        if points[i] == points[i - 1] {
            caps[i] = caps[i].min(caps[i - 1]);
        }
    }
    for i in (1..points.len()).rev() {
        if points[i] == points[i - 1] {
            caps[i - 1] = caps[i - 1].min(caps[i]);
        }
    }
    move |s: f64| -> f64 {
        if points.is_empty() {
            return f64::INFINITY;
        }
        let k = points.partition_point(|&p| p <= s);
        match (k.checked_sub(1), caps.get(k)) {
            (Some(a), Some(&b)) => caps[a].min(b),
            (Some(a), None) => caps[a],
            (None, Some(&b)) => b,
            (None, None) => f64::INFINITY,
        }
    }
}

/// Feed values scanned for the top of each point's feasible interval.
const SCAN: usize = 48;

/// The highest feed in (0, f_max] at which `ok` holds, assuming the feasible feeds form one
/// interval; `None` when no scanned feed is feasible.
fn top_feasible(f_max: f64, ok: impl Fn(f64) -> bool) -> Option<f64> {
    let grid = |i: usize| f_max * i as f64 / SCAN as f64;
    let i = (1..=SCAN).rev().find(|&i| ok(grid(i)))?;
    if i == SCAN {
        return Some(f_max);
    }
    Some(bisect_top(grid(i), grid(i + 1), 30, ok))
}

/// Per constraint point, the highest feed in (0, f_max] at which the model's bounds hold, or
/// `None` when no scanned feed is feasible.
pub(crate) fn model_feed_tops(
    predictor: &dyn Predictor,
    e_max_um: f64,
    t_max_nm: f64,
    f_max_mm_s: f64,
) -> Vec<Option<f64>> {
    (0..predictor.points_s_mm().len())
        .map(|j| {
            top_feasible(f_max_mm_s, |v: f64| {
                let p = predictor.predict(j, v);
                p.contour_error_um.bound() <= e_max_um && p.torque_nm.bound() <= t_max_nm
            })
        })
        .collect()
}

/// Per constraint point, the highest feed the model allows (mm/s), and how many points
/// allow none at or above the conservative `fallback_mm_s` (those get `fallback_mm_s`, the
/// backup's feed).
pub fn point_caps(
    predictor: &dyn Predictor,
    e_max_um: f64,
    t_max_nm: f64,
    f_max_mm_s: f64,
    fallback_mm_s: f64,
) -> (Vec<f64>, usize) {
    let mut infeasible = 0;
    let caps = model_feed_tops(predictor, e_max_um, t_max_nm, f_max_mm_s)
        .into_iter()
        // Below the conservative feed the model cannot certify anything the backup does not
        // already guarantee: such points run at the backup's feed, as in the paper.
        .map(|top| match top {
            Some(v) if v >= fallback_mm_s => v,
            _ => {
                infeasible += 1;
                fallback_mm_s
            }
        })
        .collect();
    (caps, infeasible)
}

/// Re-planning rounds for samples the geometric caps left over a kinematic limit.
const MAX_ROUNDS: usize = 8;
/// Excesses up to this ratio lower the acceleration or jerk the profile plans to, larger ones
/// the feed cap around them.
const SLIGHT: f64 = 1.05;
/// Grid cells on each side of such a sample whose cap is lowered.
const OVER_REACH: isize = 5;

/// What the re-planning rounds have learned: the shares of A and J the profile plans to,
/// whether each was softened, and the caps lowered around large excesses (per cell of
/// `over_step` mm).
struct Replan {
    shares: [f64; 2],
    softened: [bool; 2],
    over: Vec<f64>,
    /// Per cell of `over_step`: the share of A the path's own acceleration may take there.
    acc_over: Vec<f64>,
    over_step: f64,
}

impl Replan {
    /// No caps lowered and nothing softened yet, over a pass of `length_mm` in cells of
    /// `over_step` mm.
    fn new(length_mm: f64, over_step: f64) -> Replan {
        let n_over = (length_mm / over_step).ceil() as usize + 1;
        Replan {
            shares: [1.0; 2],
            softened: [false; 2],
            over: vec![f64::INFINITY; n_over],
            acc_over: vec![1.0; n_over],
            over_step,
        }
    }

    /// The cell of arc length `s` (mm).
    fn cell(&self, s: f64) -> usize {
        ((s / self.over_step) as usize).min(self.over.len() - 1)
    }

    /// Takes in a plan's kinematic excesses. A slight one is the path's tangential
    /// acceleration or jerk adding to its normal ones in a curve, anywhere the profile is at
    /// its limits: plan every change a little softer, once (an excess the softer profile
    /// still has is the feature's). A larger one is a feature the caps missed: slow there;
    /// but an acceleration up to twice its limit (at a tooth root's exit, the profile's own
    /// acceleration adding to the corner's) lowers the share of A the path's own acceleration
    /// may take there, not the feed (gear pass 5 at J = 10⁹: a cap of 2.7 mm/s over 16 µm the
    /// reference accelerates through cost 11 ms).
    fn absorb(&mut self, kinematic: Vec<&check::Violation>, samples: &[PassSample]) {
        let kind = |v: &check::Violation| usize::from(v.constraint.starts_with("jerk"));
        let (slight, large): (Vec<_>, Vec<_>) = kinematic
            .into_iter()
            .partition(|v| v.max_ratio <= SLIGHT && !self.softened[kind(v)]);
        for v in slight {
            let i = kind(v);
            self.shares[i] = self.shares[i].min(1.0 / (v.max_ratio * (1.0 + 1e-3)));
            self.softened[i] = true;
        }
        for v in large {
            let centre = (v.s_mm / self.over_step).round() as isize;
            let cells = |reach: isize| {
                (-reach..=reach).filter_map(move |d| usize::try_from(centre + d).ok())
            };
            // An acceleration over its limit at a crawl: the profile's own acceleration adds
            // to the corner's; lower its share there, not the feed.
            if v.constraint.starts_with("acc") && v.max_ratio <= 2.0 {
                for k in cells(OVER_REACH) {
                    if let Some(o) = self.acc_over.get_mut(k) {
                        *o = o.min(0.97 / v.max_ratio);
                    }
                }
                continue;
            }
            let k0 = samples
                .partition_point(|p| p.t_s < v.t_start_s)
                .min(samples.len().saturating_sub(1));
            let feed = samples.get(k0).map_or(0.0, |p| p.feed_mm_s).max(1e-3);
            let target = 0.97 * feed / v.max_ratio.max(1.0).sqrt();
            let centre = (v.s_mm / self.over_step).round() as isize;
            for d in -OVER_REACH..=OVER_REACH {
                if let Some(o) = usize::try_from(centre + d)
                    .ok()
                    .and_then(|k| self.over.get_mut(k))
                {
                    *o = o.min(target);
                }
            }
        }
    }
}

/// A plan: the samples, and their arc lengths, x and y (mm) for the check.
type Planned = (Vec<PassSample>, Vec<f64>, Vec<f64>, Vec<f64>);

/// One plan under `cap`: the samples, their arc lengths and positions.
#[allow(clippy::too_many_arguments)]
fn plan_once(
    path: &Path,
    z_mm: f64,
    limits: &Limits,
    ts_s: f64,
    cap: &dyn Fn(f64) -> f64,
    shares: &dyn Fn(f64) -> [f64; 2],
    reference: &Reference,
    to_ref: f64,
    predictor: Option<&dyn Predictor>,
    points: &[f64],
    rounds: &mut super::profile::Rounds,
) -> Result<Planned, OptimError> {
    let length = path.length();
    let s_mm = rounds.capped_progress_mm(
        length,
        limits.feed_mm_s,
        limits.acc_mm_s2,
        limits.jerk_mm_s3,
        ts_s,
        cap,
        shares,
    )?;
    let n = s_mm.len();
    let feed: Vec<f64> = (0..n)
        .map(|k| match s_mm.get(k + 1) {
            Some(next) => (next - s_mm[k]) / ts_s,
            None => 0.0,
        })
        .collect();
    let mut x = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    let mut samples = Vec::with_capacity(n);
    // The samples' arc lengths never decrease: each segment search starts from the last.
    let mut seg = usize::MAX;
    for k in 0..n {
        // The positions sent to the drive: the optimizer's reference (fine chord runs along
        // their smoothed tangent, kinks blended, gaps between blocks closed).
        let (q, _) = reference.at_from(s_mm[k] * to_ref, &mut seg);
        let (px, py) = (q[0], q[1]);
        let (e, t) = match predictor {
            Some(pred) if !points.is_empty() => {
                let j = points
                    .partition_point(|&q| q < s_mm[k])
                    .min(points.len() - 1);
                let b = pred.predict(j, feed[k]);
                (b.contour_error_um.bound(), b.torque_nm.bound())
            }
            _ => (f64::NAN, f64::NAN),
        };
        x.push(px);
        y.push(py);
        samples.push(PassSample {
            t_s: k as f64 * ts_s,
            s_mm: s_mm[k],
            x_mm: px,
            y_mm: py,
            z_mm,
            feed_mm_s: feed[k],
            contour_error_bound_um: e,
            torque_bound_nm: t,
        });
    }
    Ok((samples, s_mm, x, y))
}

/// Optimizes the feed along one pass under the kinematic limits and, with a predictor, its
/// caps. The result has no windows (no SLP); `infeasible_points` of the second value counts
/// the points where the model allowed no feed.
pub fn optimize_caps(
    path: &Path,
    z_mm: f64,
    class: PassClass,
    limits: &Limits,
    predictor: Option<&dyn Predictor>,
    ts_s: f64,
) -> Result<(PassResult, usize), OptimError> {
    let started = Instant::now();
    limits.validate()?;
    let length = path.length();
    if !(length.is_finite() && length > 1e-9) {
        return Err(OptimError::EmptyPath);
    }
    let e_max = limits.contour_error_um(class);
    let (points, caps, infeasible) = model_caps(predictor, limits, e_max)?;
    let cap_at = stretch_caps(&points, caps);
    let reference = Reference::new(path, CORNER_DEG, FINE_CHORD_MM);
    let to_ref = reference.length_mm() / length;
    // The planner's rule reads each cell's axes, as the shares do: read them once.
    let grid = Grid::new(&reference, length, PLANNER_STEP_MM, true);
    let geometric = caps_by_rule(&reference, &grid, length, limits, ts_s, &PLANNER_RULE);
    let tangential = tangential_shares(&grid, limits, &geometric);
    drop(grid);
    // Plan, check exactly, and where a sample still breaks a kinematic limit (a corner or
    // curvature step the grid did not resolve), lower the cap around it and plan again.
    let mut round = 0;
    // Each round re-plans from the first sample its lowered caps can change.
    let mut rounds = super::profile::Rounds::default();
    let mut replan = Replan::new(length, PLANNER_STEP_MM);
    let model = predictor.map(|p| (p, e_max, limits.torque_nm));
    let (samples, check) = loop {
        round += 1;
        let cap = |s: f64| cap_at(s).min(geometric(s)).min(replan.over[replan.cell(s)]);
        let shares = |s: f64| {
            let [a, j] = tangential(s);
            [a * replan.acc_over[replan.cell(s)], j]
        };
        let planning = Limits {
            acc_mm_s2: replan.shares[0] * limits.acc_mm_s2,
            jerk_mm_s3: replan.shares[1] * limits.jerk_mm_s3,
            ..*limits
        };
        let (samples, s_mm, x, y) = plan_once(
            path,
            z_mm,
            &planning,
            ts_s,
            &cap,
            &shares,
            &reference,
            to_ref,
            predictor,
            &points,
            &mut rounds,
        )?;
        let check = check::check(&CheckInput {
            s_mm: &s_mm,
            x_mm: &x,
            y_mm: &y,
            length_mm: length,
            scales: Scales::of(limits, ts_s),
            model,
            tolerance: CHECK_TOLERANCE,
        });
        let kinematic: Vec<_> = check
            .violations
            .iter()
            .filter(|v| !matches!(v.constraint, "contour_error" | "torque"))
            .collect();
        if kinematic.is_empty() || round >= MAX_ROUNDS {
            break (samples, check);
        }
        replan.absorb(kinematic, &samples);
    };
    let mut result = held_to_the_limits(
        samples,
        check,
        (&reference, to_ref),
        length,
        limits,
        ts_s,
        model,
    );
    result.compute_time_s = started.elapsed().as_secs_f64();
    Ok((result, infeasible))
}

/// The exact check's tolerance on every ratio of the cap planner's plans.
const CHECK_TOLERANCE: f64 = 1e-3;

/// The model's feed cap (mm/s) at each of its points, with the points (mm) and how many
/// allowed no feed above the conservative one; nothing without a model.
fn model_caps(
    predictor: Option<&dyn Predictor>,
    limits: &Limits,
    e_max_um: f64,
) -> Result<(Vec<f64>, Vec<f64>, usize), OptimError> {
    let Some(p) = predictor else {
        return Ok((Vec::new(), Vec::new(), 0));
    };
    let conservative = limits.feed_mm_s * limits.conservative_fraction;
    let (caps, infeasible) = point_caps(
        p,
        e_max_um,
        limits.torque_nm,
        limits.feed_mm_s,
        conservative,
    );
    let points = p.points_s_mm().to_vec();
    if points.iter().chain(&caps).any(|v| !v.is_finite()) {
        return Err(OptimError::Predictor(
            "a constraint point or its cap is not finite".into(),
        ));
    }
    Ok((points, caps, infeasible))
}

/// The plan's result, slowed where re-planning left a kinematic limit broken (the last line
/// of defence, [`super::slowdown::hold_limits`]). `(reference, to_ref)`: the pass's reference
/// and its length per mm of the pass's `length_mm`.
fn held_to_the_limits(
    samples: Vec<PassSample>,
    check: check::Check,
    (reference, to_ref): (&Reference, f64),
    length_mm: f64,
    limits: &Limits,
    ts_s: f64,
    model: Option<(&dyn Predictor, f64, f64)>,
) -> PassResult {
    let n = samples.len();
    let mut result = PassResult {
        samples,
        windows: Vec::new(),
        cycle_time_s: n.saturating_sub(1) as f64 * ts_s,
        compute_time_s: 0.0,
        lp_time_s: 0.0,
        check,
        slowdown: None,
    };
    result.slowdown = super::slowdown::hold_limits(
        &mut result,
        &super::slowdown::Retime {
            reference,
            to_ref,
            scales: Scales::of(limits, ts_s),
            feed_mm_s: limits.feed_mm_s,
            acc_mm_s2: limits.acc_mm_s2,
            jerk_mm_s3: limits.jerk_mm_s3,
            length_mm,
            tolerance: CHECK_TOLERANCE,
            model,
        },
    );
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::path::{PathSettings, Piece};
    use crate::learn::{Band, PointPrediction};

    /// Contour error 1 µm per mm/s with σ 0.5 µm at the points past the middle of the path,
    /// nothing before.
    struct Slow {
        points: Vec<f64>,
    }

    impl Predictor for Slow {
        fn points_s_mm(&self) -> &[f64] {
            &self.points
        }
        fn predict(&self, point: usize, feed_mm_s: f64) -> PointPrediction {
            let k = if self.points[point] > 50.0 { 1.0 } else { 0.0 };
            PointPrediction {
                contour_error_um: Band {
                    mean: k * feed_mm_s,
                    sigma: 0.5,
                    d_mean_d_feed: k,
                    d_sigma_d_feed: 0.0,
                },
                torque_nm: Band {
                    mean: 0.01,
                    sigma: 0.001,
                    ..Default::default()
                },
            }
        }
    }

    #[test]
    fn caps_bind_where_the_model_says_and_nowhere_else() {
        let line = Path::new(
            vec![Piece::line([0.0, 0.0], [100.0, 0.0])],
            PathSettings::default(),
        );
        let limits = Limits::default();
        let model = Slow {
            points: (0..=100).map(|i| i as f64).collect(),
        };
        // Finishing: E_max 15 µm, so the cap past the middle is 15 − 1.5 = 13.5 mm/s.
        let (r, infeasible) = optimize_caps(
            &line,
            -1.0,
            PassClass::Finishing,
            &limits,
            Some(&model),
            1e-3,
        )
        .unwrap();
        assert_eq!(infeasible, 0);
        assert!(r.check.violations.is_empty(), "{:?}", r.check.violations);
        assert!(r.check.monotone && r.check.end_error_mm < 1e-9);
        let at = |s: f64| r.samples.iter().find(|p| p.s_mm >= s).unwrap().feed_mm_s;
        assert!((at(30.0) - 15.0).abs() < 0.05, "{}", at(30.0));
        assert!((at(75.0) - 13.5).abs() < 0.05, "{}", at(75.0));
        assert!(r.check.max_ratio.contour_error <= 1.0 + 1e-6);
        let (free, _) =
            optimize_caps(&line, -1.0, PassClass::Finishing, &limits, None, 1e-3).unwrap();
        assert!(free.cycle_time_s < r.cycle_time_s);
    }

    /// Contour error 2 µm per mm/s at the first point only; the second point shares its s.
    struct Seam;

    impl Predictor for Seam {
        fn points_s_mm(&self) -> &[f64] {
            &[0.0, 0.0, 50.0, 100.0]
        }
        fn predict(&self, point: usize, feed_mm_s: f64) -> PointPrediction {
            let k = if point == 0 { 2.0 } else { 0.0 };
            PointPrediction {
                contour_error_um: Band {
                    mean: k * feed_mm_s,
                    d_mean_d_feed: k,
                    ..Default::default()
                },
                torque_nm: Band::default(),
            }
        }
    }

    #[test]
    fn points_sharing_an_s_hold_the_stretch_by_the_lower_cap() {
        let line = Path::new(
            vec![Piece::line([0.0, 0.0], [100.0, 0.0])],
            PathSettings::default(),
        );
        let limits = Limits::default();
        // Finishing: E_max 15 µm, so the first point's cap is 7.5 mm/s (above the
        // conservative 6 mm/s, below which a cap would be raised to it).
        let (r, _) = optimize_caps(
            &line,
            -1.0,
            PassClass::Finishing,
            &limits,
            Some(&Seam),
            1e-3,
        )
        .unwrap();
        let top = r
            .samples
            .iter()
            .filter(|p| p.s_mm < 50.0)
            .map(|p| p.feed_mm_s)
            .fold(0.0, f64::max);
        assert!(top <= 7.5 + 1e-6, "{top}");
        let after = r.samples.iter().find(|p| p.s_mm >= 80.0).unwrap().feed_mm_s;
        assert!((after - 15.0).abs() < 0.05, "{after}");
    }

    /// A 130° turn between two lines, as the gear's inner tooth roots have.
    fn sharp_corner() -> (Reference, Path) {
        let turn = 130f64.to_radians();
        let path = Path::new(
            vec![
                Piece::line([0.0, 0.0], [5.0, 0.0]),
                Piece::line([5.0, 0.0], [5.0 + 5.0 * turn.cos(), 5.0 * turn.sin()]),
            ],
            PathSettings::default(),
        );
        (Reference::new(&path, CORNER_DEG, FINE_CHORD_MM), path)
    }

    #[test]
    fn a_sharp_corner_is_capped_at_the_feed_its_blend_allows() {
        let (reference, path) = sharp_corner();
        let limits = Limits::default();
        let caps = geometric_caps(&reference, path.length(), &limits, 1e-3, CAP_STEP_MM);
        let at_corner = caps(5.0);
        // The turn within one sample would allow J·T²/(2 sin 65°) = 0.014 mm/s; the blend
        // over a few µm allows more, but far less than on the straights.
        assert!(at_corner > 0.05 && at_corner < 3.0, "{at_corner}");
        assert_eq!(caps(2.0), f64::INFINITY);
        assert_eq!(caps(8.0), f64::INFINITY);
        let (a, j) = (limits.acc_mm_s2, JERK_MARGIN * limits.jerk_mm_s3);
        // At the cap the corner passes within the margined jerk limit however the samples
        // fall on it, up to the 5 % that two sampling phases leave; at twice it, not.
        for span in [
            (4.98, 5.02),
            (4.99, 5.01),
            (4.985, 5.015),
            (4.96, 5.0),
            (5.0, 5.04),
        ] {
            assert!(constant_feed_ok(
                &reference,
                span,
                0.95 * at_corner,
                1e-3,
                a,
                j
            ));
        }
        let span = (4.98, 5.02);
        assert!(!constant_feed_ok(
            &reference,
            span,
            2.0 * at_corner,
            1e-3,
            a,
            j
        ));
    }

    #[test]
    fn the_ends_of_a_path_are_no_feature() {
        // Sampling clamps at the ends; a standstill there must not read as a corner.
        let path = Path::new(
            vec![Piece::arc([0.0, 0.0], 0.4, 0.0, std::f64::consts::TAU)],
            PathSettings::default(),
        );
        let reference = Reference::new(&path, CORNER_DEG, FINE_CHORD_MM);
        let caps = geometric_caps(
            &reference,
            path.length(),
            &Limits::default(),
            1e-3,
            CAP_STEP_MM,
        );
        let middle = caps(0.5 * path.length());
        for s in [0.0, 0.01, path.length() - 0.01, path.length()] {
            assert!(caps(s) >= 0.5 * middle, "{s}: {} vs {middle}", caps(s));
        }
    }

    #[test]
    fn top_of_an_interval() {
        assert_eq!(top_feasible(15.0, |_| true), Some(15.0));
        assert_eq!(top_feasible(15.0, |_| false), None);
        let v = top_feasible(15.0, |v| v <= 7.3).unwrap();
        assert!((v - 7.3).abs() < 1e-6, "{v}");
        // An interval away from 0 (a model whose error falls with feed at first).
        let v = top_feasible(15.0, |v| (4.0..=9.0).contains(&v)).unwrap();
        assert!((v - 9.0).abs() < 1e-6, "{v}");
    }
}

#[cfg(test)]
mod sample_tests {
    use super::*;

    #[test]
    fn every_sample_contour_is_valid_at_full_limits() {
        // Chord runs (airfoil), lines and arcs (tensile), trimmed tooth-root corners (gear).
        for part in crate::samples::Part::ALL {
            let program = crate::syntax::parse(crate::samples::generate(part).as_bytes());
            let segs = crate::interp::interpret(&program, &Default::default()).segments;
            let an = crate::geom::passes::analyze(&segs, &Default::default()).unwrap();
            // The levels repeat the same contours: the first level covers every shape.
            for p in an.passes.iter().filter(|p| p.level == 0) {
                let (r, _) =
                    optimize_caps(&p.path, p.z_mm, p.class, &Limits::default(), None, 1e-3)
                        .unwrap();
                let worst = r.check.max_ratio.max();
                assert!(
                    worst <= 1.01,
                    "{part:?} pass {}: {:?} {:?}",
                    p.id,
                    r.check.max_ratio,
                    &r.check.violations[..r.check.violations.len().min(4)]
                );
                assert!(
                    r.check.monotone && r.check.end_error_mm < 1e-6,
                    "{part:?} pass {}: monotone {}, end error {} mm, {:?}",
                    p.id,
                    r.check.monotone,
                    r.check.end_error_mm,
                    r.slowdown
                );
            }
        }
    }
}
