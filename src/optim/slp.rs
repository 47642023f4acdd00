//! One window of the sequential linear program (Eq. 19–24) and its LP on clarabel.
//!
//! Variables are the changes δp of the window's current control points from the equilibrium
//! p_eq; every sample of s is `s_k = s_eq,k + Σ_j B_{r,j} δp_{i+j}` (Eq. 22, banded). The
//! nonlinear terms are linearized **per sample by first-order Taylor inside the finite
//! differences**: `x_d(s_k) ≈ x_d(s_eq,k) + x_d′(s_eq,k)(s_k − s_eq,k)` (the same for y), so
//! each row of Eq. 19 is linear in δp with its value at the equilibrium computed exactly. At a
//! converged point (δp = 0) the linear rows are the exact ones, which is what the check
//! verifies. Path rows (feed, path acceleration and jerk) are linear already: s is arc length
//! in mm, so the D[s] terms are in mm/s, mm/s², mm/s³ (the paper's L factor is built in).
//!
//! Model rows (Eq. 24): the feed at a constraint point s*_j is the linear interpolation, with
//! weights from the equilibrium, of the central-difference feeds of the two equilibrium
//! samples around it; the credible bound is linearized in that feed about its equilibrium
//! value, `b(v) ≈ b(v_eq) + b′(v_eq)(v − v_eq) ≤ E_max` (or T_max).
//!
//! Monotone progress is imposed on the control points (non-decreasing points give a
//! non-decreasing spline, a slightly stronger condition than Eq. 19's per-sample one), which
//! also makes 0 ≤ feed; so is feed ≤ F_max: s′ is the B-spline of the point differences over
//! T_c, so consecutive points at most F_max T_c apart bound the feed at every instant, each
//! sample's backward difference included (the same bound as the per-sample rows in cruise,
//! with a twentieth of the rows). The last point is at most L, so s never passes the end.
//!
//! Rows are scaled by their limits (a row is `value / limit ≤ 1`). Only rows that can bind are
//! given to the solver: those at ≥ [`OptimSettings::row_threshold`] of their limit at the
//! equilibrium; after each solve every candidate row is evaluated at the solution and the
//! violated ones are added and the LP solved again, so the result is the optimum of the full
//! linearized problem (re-solved from the optimal working set, so the extra rounds are cheap).
//! Feed-cap rows (`feed_cap_rows`) guide it near tight features. They are soft, with a slack
//! of their own priced at [`GUIDE_PRICE`], far under the exact rows' [`SLACK_PRICE`]: a cap
//! the window cannot meet within its trust region costs progress, never an exact limit, and
//! does not make the window look infeasible.
//!
//! A box trust region |δp_i| ≤ Δ_i, one half-width per control point, damps the SLP: shrunk
//! when steps stop shrinking, grown where an accepted step reached its edge; a step from an
//! exactly feasible equilibrium to more than `REJECT_RATIO` times the limits is rejected (Δ
//! quartered), and a window whose slack stays above 0.5 restarts from its best exactly
//! feasible point (or, with none yet, ends infeasible; where J hardly limits only after
//! `PATIENCE_WITHOUT_FEASIBLE` iterations); oscillating steps shrink the region, there much
//! further between points the exact check rejects. Near a tight feature (a kink) the Taylor
//! rows of x and y hold only over a step that does not reach it, so the points there start
//! with a region of that distance (at least [`TIGHT_TRUST_MM`]) instead of waiting for
//! rejections to quarter it.

use super::bspline::Basis;
use super::check::{Scales, feed_at, kinematic_ratios};
use super::lp::{self, Con};
use super::reference::Reference;
use super::{LpSolver, OptimSettings};
use crate::learn::Predictor;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use std::time::Instant;

/// Price of the elastic slack per unit of relative violation, against progress normalized to
/// about one per mm of the window's mean.
const SLACK_PRICE: f64 = 1e4;

/// How one window ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowStatus {
    /// rms(s_opt − s_eq) / L ≤ tolerance.
    Converged,
    /// The SLP iteration limit; the best exactly feasible iterate is used.
    IterationLimit,
    /// The linearized problem could not be met (the slack stayed above the tolerance): the
    /// best exactly feasible iterate, or the backup when there is none.
    Infeasible,
    /// The solver failed (iteration limit, numerics) or the model gave a non-finite value:
    /// backup.
    SolverFailure,
    /// No iterate met the exact constraints: backup.
    ExactCheckFailed,
    /// Not solved: the next window found no plan and no hand-over to the backup within the
    /// limits from where this one's plan left it, so this one was redone with the backup.
    Backtracked,
}

/// Everything a window solve needs that does not change between windows.
pub(crate) struct Ctx<'a> {
    pub basis: &'a Basis,
    pub reference: &'a Reference,
    pub scales: Scales,
    /// Predictor, E_max (µm), T_max (N·m).
    pub model: Option<(&'a dyn Predictor, f64, f64)>,
    /// Feed caps from the reference's geometry, (s mm, cap mm/s) ascending in s, where the cap
    /// is under F_max (see [`feed_cap_rows`]).
    pub feed_caps: &'a [(f64, f64)],
    /// The same caps lowered only to the envelope of brakes under way, (s mm, cap mm/s): the
    /// rows inside a window (see [`feed_cap_rows`]).
    pub in_brake_caps: &'a [(f64, f64)],
    /// Arc lengths (mm, ascending) of the tight features: grid cells whose geometric cap is
    /// under a fifth of F_max (kinks, clusters of tiny chords).
    pub tight_mm: &'a [f64],
    pub length_mm: f64,
    pub settings: &'a OptimSettings,
    /// Initial trust-region half-width, mm.
    pub trust0_mm: f64,
    /// The jerk limit turns the acceleration within a knot interval (A_max / J_max under
    /// T_c, as at J = 10⁹ mm/s³): see [`INFEASIBLE_OSCILLATION_FLOOR`] and
    /// [`PATIENCE_WITHOUT_FEASIBLE`].
    pub fast_jerk: bool,
}

/// The equilibrium (or a candidate) sampled over the window: local index `l` is sample
/// `k0 − 3 + l`, for `l` in `0..nw + 5`.
pub(crate) struct Samples {
    pub s: Vec<f64>,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    tx: Vec<f64>,
    ty: Vec<f64>,
}

impl Samples {
    /// Quantity `q` (0: s, 1: x, 2: y) at local sample `l` and its derivative by s there.
    fn quantity(&self, q: u8, l: usize) -> (f64, f64) {
        match q {
            0 => (self.s[l], 1.0),
            1 => (self.x[l], self.tx[l]),
            _ => (self.y[l], self.ty[l]),
        }
    }
}

pub(crate) fn sample(ctx: &Ctx, cps: &[f64], k0: usize, nw: usize) -> Samples {
    let n = nw + 5;
    let mut out = Samples {
        s: Vec::with_capacity(n),
        x: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
        tx: Vec::with_capacity(n),
        ty: Vec::with_capacity(n),
    };
    let mut seg = usize::MAX;
    for l in 0..n {
        let k = k0 as isize - 3 + l as isize;
        let s = if k < 0 {
            0.0
        } else {
            ctx.basis.eval(cps, 0, k as usize).clamp(0.0, ctx.length_mm)
        };
        let (p, t) = ctx.reference.at_from(s, &mut seg);
        out.s.push(s);
        out.x.push(p[0]);
        out.y.push(p[1]);
        out.tx.push(t[0]);
        out.ty.push(t[1]);
    }
    out
}

/// A linearized row: `constant + Σ c_i q_i(δ) ≤ 1`, with `q` = s, x or y at local samples.
#[derive(Debug, Clone, Copy)]
struct Row {
    q: u8,
    n: u8,
    l: [u16; 4],
    c: [f64; 4],
    constant: f64,
}

impl Row {
    /// The row's value given the linearized quantities (see [`linearize`]).
    #[inline]
    fn value(&self, lin: &[Vec<f64>; 3]) -> f64 {
        let q = &lin[self.q as usize];
        let mut v = self.constant;
        for i in 0..self.n as usize {
            v += self.c[i] * q[self.l[i] as usize];
        }
        v
    }
}

/// The linearized s, x and y at each local sample for the sample changes `ds`:
/// `q_eq + q′ ds` (s′ = 1).
fn linearize(eq: &Samples, ds: &[f64], lin: &mut [Vec<f64>; 3]) {
    for (q, out) in lin.iter_mut().enumerate() {
        out.clear();
        out.extend((0..ds.len()).map(|l| {
            let (v, g) = eq.quantity(q as u8, l);
            v + g * ds[l]
        }));
    }
}

/// Kinematic rows per sample: the acceleration and jerk of s, x and y, each both ways.
const ROWS_PER_SAMPLE: usize = 12;

/// The acceleration and jerk rows of every new sample of the window. (The feed rows are on
/// the control points, see `solve_window`.)
fn kinematic_rows(ctx: &Ctx, nw: usize, rows: &mut Vec<Row>) {
    let sc = &ctx.scales;
    let (a, j) = (
        sc.inv_acc / (sc.ts * sc.ts),
        sc.inv_jerk / (sc.ts * sc.ts * sc.ts),
    );
    for lm in 4..=nw + 3 {
        let l = |k: usize| (lm - k) as u16;
        for q in 0..3u8 {
            for sign in [1.0, -1.0] {
                rows.push(Row {
                    q,
                    n: 3,
                    l: [l(0), l(1), l(2), 0],
                    c: [sign * a, -2.0 * sign * a, sign * a, 0.0],
                    constant: 0.0,
                });
                rows.push(Row {
                    q,
                    n: 4,
                    l: [l(0), l(1), l(2), l(3)],
                    c: [sign * j, -3.0 * sign * j, 3.0 * sign * j, -sign * j],
                    constant: 0.0,
                });
            }
        }
    }
}

/// The feed at arc length `sj` (in the window's equilibrium span) as a linear function of the
/// local samples of s (Eq. 24): the central-difference feeds of the two equilibrium samples
/// around it, interpolated with weights from the equilibrium. Local samples and weights.
fn feed_at_point(eq: &Samples, nw: usize, ts: f64, sj: f64) -> ([u16; 4], [f64; 4]) {
    // eq.s[lm] ≤ sj < eq.s[lm + 1], lm in 3..=nw + 2.
    let lm = (eq.s[3..=nw + 3].partition_point(|&v| v <= sj) + 2).clamp(3, nw + 2);
    let span = eq.s[lm + 1] - eq.s[lm];
    let w = if span > 1e-15 {
        ((eq.s[lm + 1] - sj) / span).clamp(0.0, 1.0)
    } else {
        0.5
    };
    let h = 1.0 / (2.0 * ts);
    let l = [(lm - 1) as u16, lm as u16, (lm + 1) as u16, (lm + 2) as u16];
    (l, [-w * h, -(1.0 - w) * h, w * h, (1.0 - w) * h])
}

/// Model rows for the constraint points the equilibrium passes in the window; `Err` when the
/// model gives a non-finite value. The credible bound is linearized in the feed there.
fn model_rows(ctx: &Ctx, eq: &Samples, nw: usize, rows: &mut Vec<Row>) -> Result<(), ()> {
    let Some((pred, e_max, t_max)) = ctx.model else {
        return Ok(());
    };
    let (lo, hi) = (eq.s[3], eq.s[nw + 3]);
    let pts = pred.points_s_mm();
    let first = pts.partition_point(|&p| p <= lo);
    for (j, &sj) in pts.iter().enumerate().skip(first) {
        if sj > hi {
            break;
        }
        let (l, c) = feed_at_point(eq, nw, ctx.scales.ts, sj);
        let v_eq: f64 = (0..4).map(|i| c[i] * eq.s[l[i] as usize]).sum();
        let p = pred.predict(j, v_eq.max(0.0));
        for (band, limit) in [(p.contour_error_um, e_max), (p.torque_nm, t_max)] {
            let (b, db) = (band.bound(), band.d_bound_d_feed());
            if !(b.is_finite() && db.is_finite()) {
                return Err(());
            }
            rows.push(Row {
                q: 0,
                n: 4,
                l,
                c: c.map(|ci| ci * db / limit),
                constant: (b - db * v_eq) / limit,
            });
        }
    }
    Ok(())
}

/// Rows `feed(s_j) ≤ cap_j` at the geometric cap points the equilibrium passes.
///
/// Not a constraint of the paper's problem: the caps (curvature, curvature steps and kinks of
/// the reference, the cap planner's, [`super::caps`]) are what the axis limits imply for the
/// feed near a tight feature. Given to the LP, they let it see a feature coming through
/// the feed, which is linear in s, where the per-sample Taylor rows of x and y only see it
/// once the equilibrium is there; so the plan slows down in time and fewer windows end
/// infeasible. They cost time only where the caps are stricter than the exact constraints
/// (the jerk caps keep a 20 % margin). The exact check does not include them.
///
/// Inside the window the caps are those of brakes under way (`Ctx::in_brake_caps`): the
/// exact rows see to the rest of a brake, and the caps of a brake that starts at zero
/// acceleration held the feed before each tooth root of the gear at that of a fresh brake,
/// not of the brake in progress (1.6-2.4 % of its passes' cycle times at the real J). Only
/// the window's last sample, which the next window may have to brake from afresh, keeps to
/// such a cap (`Ctx::feed_caps`).
///
/// A cap the window cannot brake to from its first sample's feed and acceleration (under the
/// machine's limits) and that the equilibrium is over may keep its value there: the caps
/// only guide. Every other cap holds, even where the equilibrium is over it.
fn feed_cap_rows(ctx: &Ctx, eq: &Samples, nw: usize, rows: &mut Vec<Row>) {
    let (lo, hi) = (eq.s[3], eq.s[nw + 3]);
    let ts = ctx.scales.ts;
    let v0 = (eq.s[4] - eq.s[2]) / (2.0 * ts);
    let a0 = (eq.s[4] - 2.0 * eq.s[3] + eq.s[2]) / (ts * ts);
    let (a_max, j_max) = (1.0 / ctx.scales.inv_acc, 1.0 / ctx.scales.inv_jerk);
    let mut cap_row = |sj: f64, cap: f64| {
        let (l, c) = feed_at_point(eq, nw, ts, sj);
        let c = c.map(|ci| ci / cap);
        let at_eq: f64 = (0..4).map(|i| c[i] * eq.s[l[i] as usize]).sum();
        let reachable = super::caps::braking_distance_from_mm(v0, a0, cap, a_max, j_max) <= sj - lo;
        rows.push(Row {
            q: 0,
            n: 4,
            l,
            c,
            constant: if at_eq > 1.0 && !reachable {
                1.0 - at_eq
            } else {
                0.0
            },
        });
    };
    let caps = ctx.in_brake_caps;
    let first = caps.partition_point(|p| p.0 <= lo);
    for &(sj, cap) in caps[first..].iter().take_while(|p| p.0 <= hi) {
        cap_row(sj, cap);
    }
    // The last sample under the fresh brake's cap there (the next listed one, the envelope
    // falling towards what it brakes for; none where the list skips a stretch under F_max).
    let fresh = ctx.feed_caps;
    if let Some(&(s_next, cap)) = fresh.get(fresh.partition_point(|p| p.0 < hi))
        && s_next - hi <= super::caps::CAP_STEP_MM
        && hi > lo
    {
        cap_row(hi, cap);
    }
    // The caps' braking envelope assumes a brake that starts at zero acceleration: the
    // window ends not accelerating, so the next one can brake for what lies past it. The
    // excess is relative to the least of A_max and what J_max takes back over half a window:
    // where the jerk limit is low against A_max, an end acceleration far under A_max is
    // already one the next window cannot remove.
    let half_window_s = 0.5 * nw as f64 * ctx.scales.ts;
    let inv = ctx.scales.inv_acc.max(ctx.scales.inv_jerk / half_window_s);
    let a = inv / (ctx.scales.ts * ctx.scales.ts);
    let lm = (nw + 3) as u16;
    rows.push(Row {
        q: 0,
        n: 3,
        l: [lm, lm - 1, lm - 2, 0],
        c: [a, -2.0 * a, a, 0.0],
        constant: 1.0,
    });
}

/// Per local sample, the variables it depends on: (variable, weight) pairs.
fn dependence(
    ctx: &Ctx,
    k0: usize,
    nw: usize,
    first_var: usize,
    n_vars: usize,
) -> Vec<Vec<(usize, f64)>> {
    (0..nw + 5)
        .map(|l| {
            let k = k0 as isize - 3 + l as isize;
            if k < 0 {
                return Vec::new();
            }
            let (i0, w) = ctx.basis.row(0, k as usize);
            let mut dep: Vec<(usize, f64)> = Vec::with_capacity(w.len());
            for (j, &b) in w.iter().enumerate() {
                let idx = i0 + j;
                if idx < first_var || b == 0.0 {
                    continue;
                }
                // Points past the window repeat its last one.
                let v = (idx - first_var).min(n_vars - 1);
                match dep.iter_mut().find(|d| d.0 == v) {
                    Some(d) => d.1 += b,
                    None => dep.push((v, b)),
                }
            }
            dep
        })
        .collect()
}

/// A constraint of an LP working set by what it is, stable across SLP iterations (whose LPs
/// hold different subsets of the candidate rows).
#[derive(Debug, Clone, Copy)]
enum Key {
    Bound(Con),
    /// A fixed row (monotone points, the end): the same index in every LP of the window.
    Fixed(usize),
    /// A kinematic or model row by its index among the candidates.
    Candidate(usize),
}

/// Scratch space of [`push_row`].
struct Scratch {
    coef: Vec<f64>,
    seen: Vec<bool>,
    touched: Vec<usize>,
}

/// Appends candidate row `r` in the LP's variables, `Σ c_i (q_eq + g δs) ≤ 1 − constant + σ`,
/// with δs = Σ_v B_v δ_v and σ the variable `slack`.
fn push_row(
    r: &Row,
    eq: &Samples,
    dep: &[Vec<(usize, f64)>],
    slack: usize,
    sc: &mut Scratch,
    out: &mut lp::Rows,
) {
    let mut rhs = 1.0 - r.constant;
    for i in 0..r.n as usize {
        let l = r.l[i] as usize;
        let (q, g) = eq.quantity(r.q, l);
        rhs -= r.c[i] * q;
        for &(v, w) in &dep[l] {
            if !std::mem::replace(&mut sc.seen[v], true) {
                sc.touched.push(v);
            }
            sc.coef[v] += r.c[i] * g * w;
        }
    }
    sc.touched.sort_unstable();
    out.push(
        sc.touched
            .iter()
            .map(|&v| (v, sc.coef[v]))
            .chain(std::iter::once((slack, -1.0))),
        rhs,
    );
    for &v in &sc.touched {
        sc.coef[v] = 0.0;
        sc.seen[v] = false;
    }
    sc.touched.clear();
}

/// Outcome of one LP.
enum Lp {
    /// The optimal point and, from the active-set solver, its working set.
    Solved(Vec<f64>, Option<Vec<Con>>),
    Infeasible,
    Failed,
}

#[derive(Default)]
pub(crate) struct LpStats {
    pub solves: usize,
    pub rows_max: usize,
    pub time_s: f64,
    /// Active-set pivots over the window's LPs.
    pub pivots: usize,
    /// LPs the active-set solver gave up on or found infeasible, which clarabel then solved.
    pub fallbacks: usize,
}

impl LpStats {
    /// Adds another solve's counts (a window solved twice).
    pub fn add(&mut self, other: &LpStats) {
        self.solves += other.solves;
        self.rows_max = self.rows_max.max(other.rows_max);
        self.time_s += other.time_s;
        self.pivots += other.pivots;
        self.fallbacks += other.fallbacks;
    }
}

/// A step from an exactly feasible equilibrium to a point whose exact maximum ratio is over
/// this is rejected (see `solve_window`).
const REJECT_RATIO: f64 = 2.0;

/// Price of the guide rows' slack per unit of relative excess (see `solve_window`), against
/// progress in mm of the window's mean: far under [`SLACK_PRICE`], so that no exact limit is
/// ever given up for a guide, yet enough that a reachable cap is met.
const GUIDE_PRICE: f64 = 10.0;

/// The guide rows' least price per mm of the window's reach F_max N_w T_s (`Ctx::trust0_mm`),
/// the most progress a window can make: running over a guide by e (relative) gains up to
/// about e times the reach, so a price in plain mm lets a fast machine's windows buy their
/// way past the guides (at 500 mm/s into a state no brake can mend).
const GUIDE_REACH_PRICE: f64 = 2.0;

/// The least initial trust-region half-width near a tight feature, mm (see `solve_window`).
const TIGHT_TRUST_MM: f64 = 1e-3;

/// Upper bound of the elastic slack (a relative violation far beyond any repair).
const SIGMA_MAX: f64 = 1e3;

/// The least trust region an oscillation between exactly feasible points shrinks to, as a
/// share of the initial one (`Ctx::trust0_mm`).
const OSCILLATION_FLOOR: f64 = 1e-3;

/// The same between points the exact check rejects, where the LP's linearization is met
/// (slack 0) but not the exact limits, where the jerk limit hardly limits (`Ctx::fast_jerk`).
/// At the 1e-3 floor (0.9 µm at J = 10⁹ mm/s³) windows before the gear's tooth roots kept
/// stepping between points 0.25 % over a limit for all their iterations and went to the
/// backup, which crawled through the root (10 ms). At the real J no window was stuck so,
/// and the smaller regions only moved the plans: the gear's pass 1 took 0.25 % longer.
const INFEASIBLE_OSCILLATION_FLOOR: f64 = 1e-6;

/// SLP iterations a window with a slack over 0.5 and no exactly feasible point yet gets
/// before it is declared infeasible, where the jerk limit hardly limits (`Ctx::fast_jerk`;
/// elsewhere, and with such a point, 2, then it restarts from it): at J = 10⁹ mm/s³ a warm
/// start that enters a tooth root's corner too fast is 3–6 times over its limits, and its
/// slack falls over the next few iterations; stopped at the second, the window went to the
/// backup, whose conservative brake then crawled through the root. (At the real J it moved
/// the SLP's campaigns with a model: the gear's took 37 % more SLP iterations for the same
/// cycle time.)
const PATIENCE_WITHOUT_FEASIBLE: usize = 5;

/// Solves `max c·x` s.t. the bounds (as rows) and `rows` with clarabel.
fn solve_clarabel(p: &lp::Problem, stats: &mut LpStats) -> Lp {
    let t0 = Instant::now();
    let n = p.c.len();
    let n_rows = p.rows.len();
    let m = n_rows + 2 * n;
    // Columns of [A; I; −I].
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    let mut b = Vec::with_capacity(m);
    for (k, r) in (0..n_rows).enumerate() {
        let (idx, val, rhs) = p.rows.row(r);
        for (&i, &v) in idx.iter().zip(val) {
            cols[i as usize].push((k, v));
        }
        b.push(rhs);
    }
    for (i, col) in cols.iter_mut().enumerate() {
        col.push((n_rows + i, 1.0));
    }
    b.extend_from_slice(p.hi);
    for (i, col) in cols.iter_mut().enumerate() {
        col.push((n_rows + n + i, -1.0));
    }
    b.extend(p.lo.iter().map(|l| -l));
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    // Rows list each variable once, so the entries of a column are unique and, pushed in row
    // order, sorted.
    for col in &cols {
        for &(r, v) in col {
            rowval.push(r);
            nzval.push(v);
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m, n, colptr, rowval, nzval);
    let pm = CscMatrix::<f64>::zeros((n, n));
    let q: Vec<f64> = p.c.iter().map(|c| -c).collect();
    let settings = match DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(100)
        .presolve_enable(false)
        .build()
    {
        Ok(s) => s,
        Err(_) => return Lp::Failed,
    };
    let cones = [SupportedConeT::NonnegativeConeT(m)];
    let out = match DefaultSolver::new(&pm, &q, &a, &b, &cones, settings) {
        Ok(mut solver) => {
            solver.solve();
            match solver.solution.status {
                SolverStatus::Solved | SolverStatus::AlmostSolved => {
                    Lp::Solved(solver.solution.x.clone(), None)
                }
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    Lp::Infeasible
                }
                _ => Lp::Failed,
            }
        }
        Err(_) => Lp::Failed,
    };
    stats.solves += 1;
    stats.rows_max = stats.rows_max.max(m);
    stats.time_s += t0.elapsed().as_secs_f64();
    out
}

/// What the reference solver (clarabel) makes of an LP.
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceOutcome {
    Optimal(Vec<f64>),
    Infeasible,
    /// clarabel's iteration limit or numerics.
    Failed,
}

/// Solves an LP of [`lp`]'s form with clarabel, the reference the active-set solver is held
/// to (tests, probes).
pub fn solve_reference(p: &lp::Problem) -> ReferenceOutcome {
    match solve_clarabel(p, &mut LpStats::default()) {
        Lp::Solved(x, _) => ReferenceOutcome::Optimal(x),
        Lp::Infeasible => ReferenceOutcome::Infeasible,
        Lp::Failed => ReferenceOutcome::Failed,
    }
}

/// Solves the window LP with the configured solver; the active-set solver (reusing the
/// window's factorizations, `cache`) hands an LP it gives up on, or finds infeasible, to
/// clarabel, whose verdict stands.
fn solve_lp(
    p: &lp::Problem,
    warm: Option<&[Con]>,
    set: &OptimSettings,
    stats: &mut LpStats,
    cache: &mut lp::Factorizations,
) -> Lp {
    match set.lp_solver {
        LpSolver::Clarabel => solve_clarabel(p, stats),
        LpSolver::ActiveSet => {
            let t0 = Instant::now();
            let out = lp::solve_reusing(p, warm, 50 * p.c.len() + 200, cache);
            stats.solves += 1;
            stats.rows_max = stats.rows_max.max(p.rows.len() + 2 * p.c.len());
            stats.time_s += t0.elapsed().as_secs_f64();
            match out {
                lp::Outcome::Optimal {
                    x, active, pivots, ..
                } => {
                    stats.pivots += pivots;
                    Lp::Solved(x, Some(active))
                }
                // Neither an infeasibility nor a give-up sends a window to the backup on this
                // solver's word alone: clarabel confirms it (or solves the LP).
                lp::Outcome::Infeasible | lp::Outcome::Failed => {
                    stats.fallbacks += 1;
                    solve_clarabel(p, stats)
                }
            }
        }
    }
}

/// One window's result: the control points to use (or `None` for the backup).
pub(crate) struct WindowOutcome {
    pub vars: Option<Vec<f64>>,
    pub status: WindowStatus,
    pub iterations: usize,
    pub stats: LpStats,
    /// The last LP's optimal working set, for the next window's first LP (see
    /// [`WorkingSet::slid`]).
    pub working_set: Option<WorkingSet>,
}

/// A window LP's optimal working set by row identity, carried to the next window.
pub(crate) struct WorkingSet(Vec<Key>);

impl WorkingSet {
    /// The set as the next window's first LP sees it, the window slid on by
    /// `commit_samples`: its points and their fixed rows moved down by the committed ones,
    /// its kinematic rows by the committed samples; the committed points' constraints, the
    /// model and guide rows (made afresh for each window) dropped, and the new points at
    /// the box vertex's bounds. The LP starts from it when it is a dual feasible working
    /// set, else as `lp::crash` completes it, else from the box vertex.
    ///
    /// Only where the jerk limit hardly limits (`Ctx::fast_jerk`, see `optimize_pass`):
    /// each window's first LP otherwise starts at the box vertex, 30 pivots from its
    /// optimum there (2 ms knots, 30 points a window), 15 from this start. A different
    /// start reaches the same optimum, but not always the same vertex of it nor the same
    /// rounding, so at the real J, where the plans are held to the bit, the first LP keeps
    /// the box start.
    pub(crate) fn slid(&self, ctx: &Ctx) -> WorkingSet {
        let set = ctx.settings;
        let nc = ctx.basis.samples_per_interval;
        let n = set.window_samples / nc;
        let shift = set.commit_samples / nc;
        let kin_shift = ROWS_PER_SAMPLE * set.commit_samples;
        let n_kin = ROWS_PER_SAMPLE * set.window_samples;
        let point = |i: usize| (i >= shift && i < n).then(|| i - shift);
        let bound = |c: Con| match c {
            Con::Lower(i) if i >= n => Some(Con::Lower(i)),
            Con::Upper(i) if i >= n => Some(Con::Upper(i)),
            Con::Lower(i) => point(i).map(Con::Lower),
            Con::Upper(i) => point(i).map(Con::Upper),
            Con::Row(_) => None,
        };
        let mut keys: Vec<Key> = self
            .0
            .iter()
            .filter_map(|&k| match k {
                Key::Bound(c) => bound(c).map(Key::Bound),
                // Two rows per point (monotone, feed), then the end.
                Key::Fixed(r) if r >= 2 * n => Some(Key::Fixed(r)),
                Key::Fixed(r) => point(r / 2).map(|i| Key::Fixed(2 * i + r % 2)),
                Key::Candidate(i) if i < n_kin && i >= kin_shift => {
                    Some(Key::Candidate(i - kin_shift))
                }
                Key::Candidate(_) => None,
            })
            .collect();
        // The new points at the box vertex's bound (their objective coefficients are
        // positive): with as many constraints as were dropped, the set is complete without
        // `crash`'s orthogonalization.
        keys.extend((n.saturating_sub(shift)..n).map(|i| Key::Bound(Con::Upper(i))));
        WorkingSet(keys)
    }
}

/// The exact maximum kinematic ratio over the window's first control interval, which the
/// committed past all but fixes (see `solve_window`).
pub(crate) fn first_interval_ratio(ctx: &Ctx, sm: &Samples) -> f64 {
    let mut worst = 0.0f64;
    for lm in 4..3 + ctx.basis.samples_per_interval {
        for r in kinematic_ratios(&sm.s, &sm.x, &sm.y, lm, &ctx.scales) {
            worst = if r.is_nan() {
                f64::INFINITY
            } else {
                worst.max(r)
            };
        }
    }
    worst
}

/// The exact maximum ratio of a candidate over the window's new samples and the points it
/// passes, and its progress Σ s. Over the first control interval the candidate may keep the
/// ratio `first_allowed` the window started with, but not exceed it.
pub(crate) fn exact(
    ctx: &Ctx,
    cps: &[f64],
    k0: usize,
    nw: usize,
    first_allowed: f64,
) -> (f64, f64) {
    let (kinematic, model, progress) = exact_parts(ctx, cps, k0, nw, first_allowed);
    (kinematic.max(model), progress)
}

/// [`exact`]'s kinematic and model ratios apart, and the progress.
pub(crate) fn exact_parts(
    ctx: &Ctx,
    cps: &[f64],
    k0: usize,
    nw: usize,
    first_allowed: f64,
) -> (f64, f64, f64) {
    exact_of(ctx, &sample(ctx, cps, k0, nw), nw, first_allowed)
}

/// [`exact_parts`] of a candidate already sampled.
fn exact_of(ctx: &Ctx, sm: &Samples, nw: usize, first_allowed: f64) -> (f64, f64, f64) {
    let nc = ctx.basis.samples_per_interval;
    // One pass: the first control interval (local samples 4..3 + nc, as
    // `first_interval_ratio`) apart from the rest.
    let (mut first, mut worst) = (0.0f64, 0.0f64);
    for lm in 4..=nw + 3 {
        let mut here = 0.0f64;
        for r in kinematic_ratios(&sm.s, &sm.x, &sm.y, lm, &ctx.scales) {
            here = if r.is_nan() {
                f64::INFINITY
            } else {
                here.max(r)
            };
        }
        if lm < 3 + nc {
            first = first.max(here);
        } else {
            worst = worst.max(here);
        }
    }
    worst = worst.max(if first > first_allowed.max(1.0) + 1e-9 {
        first
    } else {
        first.min(1.0)
    });
    let mut model = 0.0f64;
    if let Some((pred, e_max, t_max)) = ctx.model {
        let (lo, hi) = (sm.s[3], sm.s[nw + 3]);
        for (j, &sj) in pred.points_s_mm().iter().enumerate() {
            if sj <= lo || sj > hi {
                continue;
            }
            let p = pred.predict(j, feed_at(&sm.s, ctx.scales.ts, sj).max(0.0));
            for r in [
                p.contour_error_um.bound() / e_max,
                p.torque_nm.bound() / t_max,
            ] {
                model = if r.is_nan() {
                    f64::INFINITY
                } else {
                    model.max(r)
                };
            }
        }
    }
    (worst, model, sm.s[4..=nw + 3].iter().sum())
}

/// Runs the SLP on the window starting after sample `k0`, whose variables are control points
/// `first_var..first_var + n_vars` of `cps`, starting from the equilibrium `init` for them;
/// its first LP from the working set `start` when given (see [`WorkingSet::slid`]). The LP
/// solver keeps its factorizations in `factorizations`, the pass's (their buffers reused
/// from window to window; an inverse is its matrix's alone, so they change no result).
pub(crate) fn solve_window(
    ctx: &Ctx,
    cps: &mut Vec<f64>,
    (k0, first_var): (usize, usize),
    (init, start): (Vec<f64>, Option<WorkingSet>),
    factorizations: &mut lp::Factorizations,
) -> WindowOutcome {
    let mut w = Window::new(ctx, cps, k0, first_var, init);
    w.warm_keys = start.map(|s| s.0);
    w.factorizations = std::mem::take(factorizations);
    while w.iterations < ctx.settings.max_slp_iterations {
        w.iterations += 1;
        if let Some(status) = w.iterate() {
            w.status = status;
            break;
        }
    }
    *factorizations = std::mem::take(&mut w.factorizations);
    w.finish()
}

/// One window's SLP (see [`solve_window`]): the LP's fixed parts, the trust region and the
/// iterates.
///
/// Variables: the n point changes and one elastic slack σ ≥ 0 shared by every kinematic
/// and model row (`row ≤ 1 + σ`), priced at SLACK_PRICE, so that an LP whose linearization
/// cannot be met exactly (a row fixed by the committed past, a model over its limit) still
/// returns the least violating step; σ above the acceptance tolerance at the end is
/// infeasibility. Variable n + 1 is the guide rows' own slack (feed caps, the window's end):
/// they only guide, so meeting them never costs an exact limit, and they never make a window
/// infeasible.
struct Window<'c, 'a> {
    ctx: &'c Ctx<'a>,
    cps: &'c mut Vec<f64>,
    k0: usize,
    first_var: usize,
    /// Point changes (the LP has two slacks more).
    n: usize,
    stats: LpStats,
    /// The first control interval's exact ratio the window may keep (see [`exact`]).
    first_allowed: f64,
    /// Per local sample, the variables it depends on.
    dep: Vec<Vec<(usize, f64)>>,
    /// Objective: Σ over the window's new samples of s, then the slacks' prices.
    obj: Vec<f64>,
    /// The last step's kinematic and model slack σ.
    sigma: f64,
    /// The box trust region, a half-width per variable (mm): small from the start for the
    /// points near a tight feature, grown back only where a step reached its edge, so the
    /// rest of the window keeps its pace.
    trust: Vec<f64>,
    /// The last step's largest point change, mm.
    prev_step: f64,
    /// The best exactly feasible point seen: (progress, vars).
    best: Option<(f64, Vec<f64>)>,
    /// The equilibrium is exactly feasible.
    eq_feasible: bool,
    /// The samples of `cps` as it is, when known.
    sampled: Option<Samples>,
    /// F_max T_c: the most progress between two control points, mm.
    step_cap_mm: f64,
    /// The candidate rows: the kinematic ones first (`n_kin`, the same in every iteration,
    /// made once; only the first interval's constants change), then the model and guide rows.
    rows: Vec<Row>,
    n_kin: usize,
    lin: [Vec<f64>; 3],
    status: WindowStatus,
    iterations: usize,
    /// The linearized sample changes of the last LP solution, mm.
    ds: Vec<f64>,
    lp_rows: lp::Rows,
    scratch: Scratch,
    /// The last LP's optimal working set by row identity, the next iteration's start.
    warm_keys: Option<Vec<Key>>,
    /// The LP solver's last factorizations (see [`lp::Factorizations`]).
    factorizations: lp::Factorizations,
}

impl<'c, 'a> Window<'c, 'a> {
    fn new(
        ctx: &'c Ctx<'a>,
        cps: &'c mut Vec<f64>,
        k0: usize,
        first_var: usize,
        init: Vec<f64>,
    ) -> Self {
        let set = ctx.settings;
        let nw = set.window_samples;
        let n = init.len();
        let nv = n + 2;
        cps.truncate(first_var);
        cps.extend_from_slice(&init);
        let sm0 = sample(ctx, cps, k0, nw);
        let first_allowed = first_interval_ratio(ctx, &sm0) + set.accept_tol;
        let dep = dependence(ctx, k0, nw, first_var, n);
        let mut obj = vec![0.0; nv];
        for d in &dep[4..=nw + 3] {
            for &(v, w) in d {
                obj[v] += w / nw as f64;
            }
        }
        obj[n] = -SLACK_PRICE;
        obj[n + 1] = -GUIDE_PRICE.max(GUIDE_REACH_PRICE * ctx.trust0_mm);
        let nc = ctx.basis.samples_per_interval;
        let mut rows = Vec::with_capacity(ROWS_PER_SAMPLE * nw + 16);
        kinematic_rows(ctx, nw, &mut rows);
        let mut w = Window {
            ctx,
            cps,
            k0,
            first_var,
            n,
            stats: LpStats::default(),
            first_allowed,
            dep,
            obj,
            sigma: 0.0,
            trust: vec![ctx.trust0_mm; n],
            prev_step: f64::INFINITY,
            best: None,
            eq_feasible: false,
            sampled: None,
            step_cap_mm: nc as f64 * ctx.scales.ts / ctx.scales.inv_feed,
            n_kin: rows.len(),
            rows,
            lin: Default::default(),
            status: WindowStatus::IterationLimit,
            iterations: 0,
            ds: vec![0.0; nw + 5],
            lp_rows: lp::Rows::new(),
            scratch: Scratch {
                coef: vec![0.0; nv],
                seen: vec![false; nv],
                touched: Vec::with_capacity(nv),
            },
            warm_keys: None,
            factorizations: lp::Factorizations::new(),
        };
        let (ratio0, sm0) = w.consider(Some(sm0));
        w.eq_feasible = ratio0 <= 1.0 + set.accept_tol;
        if !ctx.tight_mm.is_empty() && set.trust_region {
            w.tighten_near_features(&sm0);
        }
        w.sampled = Some(sm0);
        w
    }

    /// Near a tight feature the Taylor rows of x and y hold only over a step that does not
    /// reach it: a point's region starts at the least distance from the samples it moves
    /// to the nearest such feature (at least TIGHT_TRUST_MM). (Half that distance, or
    /// twice, took 8 % more and 1 % fewer SLP iterations on the gear's level 0.)
    fn tighten_near_features(&mut self, sm0: &Samples) {
        let tight_mm = self.ctx.tight_mm;
        for (l, d) in self.dep.iter().enumerate() {
            let s = sm0.s[l];
            let i = tight_mm.partition_point(|&p| p < s);
            let mut dist = f64::INFINITY;
            if i < tight_mm.len() {
                dist = dist.min(tight_mm[i] - s);
            }
            if i > 0 {
                dist = dist.min(s - tight_mm[i - 1]);
            }
            let t = dist.max(TIGHT_TRUST_MM);
            for &(v, _) in d {
                self.trust[v] = self.trust[v].min(t);
            }
        }
    }

    /// The exact maximum ratio of `cps` and its samples `sm` (sampled here when `None`; the
    /// next iteration's equilibrium when the point is kept); keeps the best exactly feasible
    /// point.
    fn consider(&mut self, sm: Option<Samples>) -> (f64, Samples) {
        let (ctx, set) = (self.ctx, self.ctx.settings);
        let nw = set.window_samples;
        let sm = sm.unwrap_or_else(|| sample(ctx, self.cps.as_slice(), self.k0, nw));
        let (kinematic, model, progress) = exact_of(ctx, &sm, nw, self.first_allowed);
        let ratio = kinematic.max(model);
        if ratio <= 1.0 + set.accept_tol && self.best.as_ref().is_none_or(|b| progress > b.0) {
            self.best = Some((progress, self.cps[self.first_var..].to_vec()));
        }
        (ratio, sm)
    }

    /// One SLP iteration: linearize about the equilibrium, solve the LP, step; the window's
    /// status when the iterations stop here.
    fn iterate(&mut self) -> Option<WindowStatus> {
        let nw = self.ctx.settings.window_samples;
        let eq = match self.sampled.take() {
            Some(eq) => eq,
            None => sample(self.ctx, self.cps.as_slice(), self.k0, nw),
        };
        let Ok(first_guide) = self.candidate_rows(&eq) else {
            return Some(WindowStatus::SolverFailure);
        };
        let n_fixed = self.fixed_rows();
        self.relax_first_interval(&eq);
        let mut in_lp = self.initial_rows(&eq, first_guide);
        let outcome = self.solve_rounds(&eq, first_guide, &mut in_lp);
        self.remember_working_set(&outcome, &in_lp, n_fixed);
        let delta = match outcome {
            Lp::Solved(d, _) => d,
            Lp::Infeasible => return Some(WindowStatus::Infeasible),
            Lp::Failed => return Some(WindowStatus::SolverFailure),
        };
        self.step(eq, &delta)
    }

    /// The candidate rows at the equilibrium `eq`: the kinematic ones (their first interval's
    /// constants reset), the model rows and the guide rows; returns the first guide row, or
    /// `Err` when the model gave a non-finite value.
    fn candidate_rows(&mut self, eq: &Samples) -> Result<usize, ()> {
        let (ctx, nw) = (self.ctx, self.ctx.settings.window_samples);
        let nc = ctx.basis.samples_per_interval;
        self.rows.truncate(self.n_kin);
        for r in &mut self.rows[..(ROWS_PER_SAMPLE * nc).min(self.n_kin)] {
            r.constant = 0.0;
        }
        model_rows(ctx, eq, nw, &mut self.rows)?;
        let first_guide = self.rows.len();
        feed_cap_rows(ctx, eq, nw, &mut self.rows);
        Ok(first_guide)
    }

    /// Fixed rows: monotone points (δ_{i−1} − δ_i ≤ p_i − p_{i−1}), the feed on the points
    /// (δ_i − δ_{i−1} ≤ F_max T_c − (p_i − p_{i−1}), or 0 where the past already left
    /// more: s′ is the spline of the differences over T_c, so this bounds the feed at
    /// every instant, each sample's backward difference included) and the end. Returns
    /// their count.
    fn fixed_rows(&mut self) -> usize {
        let (n, first_var, cps) = (self.n, self.first_var, &*self.cps);
        let step_cap_mm = self.step_cap_mm;
        let lp_rows = &mut self.lp_rows;
        lp_rows.clear();
        for i in 0..n {
            let prev = if i == 0 {
                cps.get(first_var.wrapping_sub(1)).copied().unwrap_or(0.0)
            } else {
                cps[first_var + i - 1]
            };
            let d = cps[first_var + i] - prev;
            if i == 0 {
                lp_rows.push([(0, -1.0)], d.max(0.0));
                lp_rows.push([(0, 1.0)], (step_cap_mm - d).max(0.0));
            } else {
                lp_rows.push([(i, -1.0), (i - 1, 1.0)], d.max(0.0));
                lp_rows.push([(i, 1.0), (i - 1, -1.0)], (step_cap_mm - d).max(0.0));
            }
        }
        lp_rows.push(
            [(n - 1, 1.0)],
            (self.ctx.length_mm - cps[first_var + n - 1]).max(0.0),
        );
        lp_rows.len()
    }

    /// Rows of the window's first control interval are all but fixed by the committed
    /// past (the first variable's weight there is at most N(1) = 1/24): what is already
    /// over the limit there cannot be repaired, so those rows may keep their value.
    /// (Cap rows the window cannot meet are relaxed where they are made.)
    fn relax_first_interval(&mut self, eq: &Samples) {
        let nc = self.ctx.basis.samples_per_interval;
        self.ds.iter_mut().for_each(|v| *v = 0.0);
        linearize(eq, &self.ds, &mut self.lin);
        for (i, r) in self.rows.iter_mut().enumerate() {
            if i < self.n_kin && (r.l[0] as usize) < 3 + nc {
                let v = r.value(&self.lin);
                if v > 1.0 {
                    r.constant -= v - 1.0;
                }
            }
        }
    }

    /// The slack variable of candidate row `i`.
    fn slack_of(&self, i: usize, first_guide: usize) -> usize {
        if i < first_guide { self.n } else { self.n + 1 }
    }

    /// The LP gets the rows that can bind (at or above the threshold at the equilibrium)
    /// and those of the last working set; returns each candidate's LP row.
    fn initial_rows(&mut self, eq: &Samples, first_guide: usize) -> Vec<Option<usize>> {
        let set = self.ctx.settings;
        let mut wanted = vec![false; self.rows.len()];
        for k in self.warm_keys.iter().flatten() {
            if let Key::Candidate(i) = *k
                && i < self.rows.len()
            {
                wanted[i] = true;
            }
        }
        let mut in_lp: Vec<Option<usize>> = vec![None; self.rows.len()];
        for (i, r) in self.rows.iter().enumerate() {
            if !set.row_generation || wanted[i] || r.value(&self.lin) >= set.row_threshold {
                in_lp[i] = Some(self.lp_rows.len());
                let slack = self.slack_of(i, first_guide);
                push_row(
                    r,
                    eq,
                    &self.dep,
                    slack,
                    &mut self.scratch,
                    &mut self.lp_rows,
                );
            }
        }
        in_lp
    }

    /// Solves the LP; adds the candidate rows the solution violates and solves again from
    /// the optimal working set (still dual feasible: new rows do not change the duals),
    /// until none is violated: the optimum of the whole linearized problem.
    fn solve_rounds(
        &mut self,
        eq: &Samples,
        first_guide: usize,
        in_lp: &mut [Option<usize>],
    ) -> Lp {
        let set = self.ctx.settings;
        // The trust region, then the two slacks.
        let mut lo: Vec<f64> = self.trust.iter().map(|t| -t).collect();
        let mut hi = self.trust.clone();
        lo.extend([0.0, 0.0]);
        hi.extend([SIGMA_MAX, SIGMA_MAX]);
        let mut warm: Option<Vec<Con>> = self.warm_keys.as_ref().map(|keys| {
            keys.iter()
                .filter_map(|k| match *k {
                    Key::Bound(c) => Some(c),
                    Key::Fixed(r) => Some(Con::Row(r)),
                    Key::Candidate(i) => in_lp.get(i).copied().flatten().map(Con::Row),
                })
                .collect()
        });
        let mut outcome = Lp::Failed;
        for _round in 0..=30 {
            let problem = lp::Problem {
                c: &self.obj,
                lo: &lo,
                hi: &hi,
                rows: &self.lp_rows,
            };
            outcome = solve_lp(
                &problem,
                warm.as_deref(),
                set,
                &mut self.stats,
                &mut self.factorizations,
            );
            let Lp::Solved(delta, active) = &outcome else {
                break;
            };
            for (l, d) in self.dep.iter().enumerate() {
                self.ds[l] = d.iter().map(|&(v, w)| w * delta[v]).sum();
            }
            linearize(eq, &self.ds, &mut self.lin);
            let mut added = 0;
            for (i, r) in self.rows.iter().enumerate() {
                let slack = self.slack_of(i, first_guide);
                if in_lp[i].is_none() && r.value(&self.lin) > 1.0 + delta[slack].max(0.0) + 1e-9 {
                    in_lp[i] = Some(self.lp_rows.len());
                    push_row(
                        r,
                        eq,
                        &self.dep,
                        slack,
                        &mut self.scratch,
                        &mut self.lp_rows,
                    );
                    added += 1;
                }
            }
            if added == 0 {
                break;
            }
            warm.clone_from(active);
        }
        outcome
    }

    /// Keeps the solved LP's working set by row identity for the next iteration.
    fn remember_working_set(&mut self, outcome: &Lp, in_lp: &[Option<usize>], n_fixed: usize) {
        if let Lp::Solved(_, Some(active)) = outcome {
            let mut candidate_of = vec![usize::MAX; self.lp_rows.len()];
            for (i, r) in in_lp.iter().enumerate() {
                if let Some(r) = *r {
                    candidate_of[r] = i;
                }
            }
            self.warm_keys = Some(
                active
                    .iter()
                    .map(|&c| match c {
                        Con::Row(r) if r < n_fixed => Key::Fixed(r),
                        Con::Row(r) => Key::Candidate(candidate_of[r]),
                        bound => Key::Bound(bound),
                    })
                    .collect(),
            );
        }
    }

    /// Takes the LP's step `delta` from the equilibrium `eq`, kept monotone and within the
    /// end (the LP guarantees both up to its tolerance), then rejects it, stops, restarts
    /// from the best point or adapts the trust region; the window's status when the
    /// iterations stop here.
    fn step(&mut self, eq: Samples, delta: &[f64]) -> Option<WindowStatus> {
        let (ctx, set) = (self.ctx, self.ctx.settings);
        let (n, nw, first_var) = (self.n, set.window_samples, self.first_var);
        let before = self.cps[first_var..].to_vec();
        let mut prev_cp = self
            .cps
            .get(first_var.wrapping_sub(1))
            .copied()
            .unwrap_or(0.0);
        for (i, &d) in delta[..n].iter().enumerate() {
            let v = (self.cps[first_var + i] + d)
                .max(prev_cp)
                .min(ctx.length_mm);
            self.cps[first_var + i] = v;
            prev_cp = v;
        }
        self.sigma = delta[n].max(0.0);
        let rms = (self.ds[4..=nw + 3].iter().map(|d| d * d).sum::<f64>() / nw as f64).sqrt();
        let step = delta[..n].iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let (ratio, sm) = self.consider(None);
        self.sampled = Some(sm);
        let feasible = ratio <= 1.0 + set.accept_tol;
        if set.trust_region && self.eq_feasible && ratio > REJECT_RATIO && step > 0.0 {
            // The linearization overshot far from an exactly feasible equilibrium: back to
            // it, with a smaller region. (Taken, the step would be the next equilibrium, far
            // over the limits, and the window would often end infeasible on a plan that only
            // creeps. A step less far over is kept: the next linearization repairs it.)
            self.cps.truncate(first_var);
            self.cps.extend_from_slice(&before);
            self.sampled = Some(eq);
            self.trust.iter_mut().for_each(|t| *t = 0.25 * t.min(step));
            if self.trust.iter().all(|&t| t < 1e-9 * ctx.trust0_mm) {
                return Some(WindowStatus::Converged);
            }
            return None;
        }
        let was_feasible = self.eq_feasible;
        self.eq_feasible = feasible;
        // The paper's test, or (ours) a step between exactly feasible points that the LP
        // itself expects to gain less than that tolerance in mean progress: the iterates
        // would only cycle between vertices of the same linearized optimum.
        let gain: f64 = (0..n).map(|v| self.obj[v] * delta[v]).sum();
        // Neither test holds while a step is held by a region shrunk under half its start
        // (near a tight feature, after a rejection): the step is small because the region
        // is, not because the iterates have settled. (Stopping there left the brakes before
        // the gear's tooth roots soft and early: 0.3-1.2 % of its passes' cycle times.)
        let held = (0..n)
            .any(|v| self.trust[v] < 0.5 * ctx.trust0_mm && delta[v].abs() >= 0.99 * self.trust[v]);
        if !held
            && (rms / ctx.length_mm <= set.rms_tol
                || (was_feasible && feasible && gain / ctx.length_mm <= set.rms_tol))
        {
            return Some(WindowStatus::Converged);
        }
        let patience = if self.best.is_none() && ctx.fast_jerk {
            PATIENCE_WITHOUT_FEASIBLE
        } else {
            2
        };
        if self.iterations >= patience && self.sigma > 0.5 {
            return self.restart_from_best(step);
        }
        if set.trust_region {
            self.adapt_trust(delta, step, feasible);
        }
        self.prev_step = step;
        None
    }

    /// Far from any feasible point. From the best exactly feasible one, with a smaller
    /// region: left here, the window would end infeasible, often on a warm start that only
    /// creeps (airfoil pass 4 crept for 45 s so). Infeasible when there is none.
    fn restart_from_best(&mut self, step: f64) -> Option<WindowStatus> {
        let ctx = self.ctx;
        match &self.best {
            Some((_, v))
                if ctx.settings.trust_region
                    && self.trust.iter().any(|&t| t > 1e-6 * ctx.trust0_mm) =>
            {
                self.cps.truncate(self.first_var);
                self.cps.extend_from_slice(v);
                self.sampled = None;
                self.trust.iter_mut().for_each(|t| *t = 0.25 * t.min(step));
                None
            }
            _ => Some(WindowStatus::Infeasible),
        }
    }

    /// The trust region after an accepted step `delta` (largest change `step`, mm).
    fn adapt_trust(&mut self, delta: &[f64], step: f64, feasible: bool) {
        let (ctx, n) = (self.ctx, self.n);
        let trust = &mut self.trust;
        if self.sigma > ctx.settings.accept_tol {
            // Still violating: give the next step room to repair.
            trust
                .iter_mut()
                .for_each(|t| *t = (2.0 * *t).min(ctx.trust0_mm));
        } else if feasible && (0..n).any(|v| delta[v].abs() >= 0.5 * trust[v]) {
            // A step to the region's edge that the exact check accepted: the region was
            // too small (after a rejection); let it grow back where the step reached it.
            for v in 0..n {
                if delta[v].abs() >= 0.5 * trust[v] {
                    trust[v] = (2.0 * trust[v]).min(ctx.trust0_mm);
                }
            }
        } else if self.iterations >= 3 && step > 0.9 * self.prev_step {
            // Steps that stop shrinking are an oscillation between two vertices. Between
            // points the exact check rejects, the linearization does not hold over the
            // step at all (next to a tooth root's corner, the Taylor rows of x and y hold
            // over less than a µm): the region may shrink much further there.
            let floor = if !feasible && ctx.fast_jerk {
                INFEASIBLE_OSCILLATION_FLOOR
            } else {
                OSCILLATION_FLOOR
            };
            let t = (0.5 * step).max(floor * ctx.trust0_mm);
            trust.iter_mut().for_each(|v| *v = v.min(t));
        }
    }

    /// The window's outcome: the plan to use (or none, for the backup) and its status.
    fn finish(self) -> WindowOutcome {
        let (ctx, set) = (self.ctx, self.ctx.settings);
        let nw = set.window_samples;
        let vars = match self.status {
            // Out of iterations: the best exactly feasible iterate, as documented (the last one
            // may be feasible but slower).
            WindowStatus::IterationLimit => self.best.map(|b| b.1),
            WindowStatus::Converged => {
                let (ratio, _) = exact(ctx, self.cps.as_slice(), self.k0, nw, self.first_allowed);
                if ratio <= 1.0 + set.accept_tol {
                    Some(self.cps[self.first_var..].to_vec())
                } else {
                    self.best.map(|b| b.1)
                }
            }
            // Infeasible: the best exactly feasible iterate (often the warm start, the previous
            // window's plan) beats the backup, which knows only the path limits; the backup when
            // there is none.
            WindowStatus::Infeasible => self.best.map(|b| b.1),
            _ => None,
        };
        let status = match (&vars, self.status) {
            (None, WindowStatus::Converged | WindowStatus::IterationLimit)
                if self.sigma > set.accept_tol =>
            {
                WindowStatus::Infeasible
            }
            (None, WindowStatus::Converged | WindowStatus::IterationLimit) => {
                WindowStatus::ExactCheckFailed
            }
            (_, st) => st,
        };
        WindowOutcome {
            vars,
            status,
            iterations: self.iterations,
            stats: self.stats,
            working_set: self.warm_keys.map(WorkingSet),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lp::tests::rand;

    /// The active-set solver and clarabel reach the same optimum on random bounded LPs with
    /// banded rows like a window's (some infeasible at the origin, so the start is not
    /// feasible), and the active-set solver's warm start from its own optimum takes no pivot.
    #[test]
    fn active_set_matches_clarabel_on_random_lps() {
        let mut st = 7u64;
        for case in 0..40 {
            let n = 3 + case % 10;
            let rows = lp::tests::banded_rows(&mut st, n, 6 * n, 3, 0.5, 0.2);
            let c: Vec<f64> = (0..n).map(|_| rand(&mut st)).collect();
            let lo = vec![-2.0; n];
            let hi = vec![3.0; n];
            let p = lp::Problem {
                c: &c,
                lo: &lo,
                hi: &hi,
                rows: &rows,
            };
            let ours = lp::solve(&p, None, 1000);
            let mut stats = LpStats::default();
            let reference = solve_clarabel(&p, &mut stats);
            match (&ours, &reference) {
                (lp::Outcome::Optimal { x, active, .. }, Lp::Solved(xr, _)) => {
                    let f: f64 = c.iter().zip(x).map(|(a, b)| a * b).sum();
                    let fr: f64 = c.iter().zip(xr).map(|(a, b)| a * b).sum();
                    assert!(
                        (f - fr).abs() <= 1e-6 * (1.0 + fr.abs()),
                        "case {case}: {f} vs {fr}"
                    );
                    for r in 0..rows.len() {
                        assert!(
                            rows.dot(r, x) <= rows.row(r).2 + 1e-8,
                            "case {case} row {r}"
                        );
                    }
                    let again = lp::solve(&p, Some(active), 1000);
                    assert!(
                        matches!(
                            again,
                            lp::Outcome::Optimal {
                                pivots: 0,
                                warm: true,
                                ..
                            }
                        ),
                        "case {case}: {again:?}"
                    );
                }
                (lp::Outcome::Infeasible, Lp::Infeasible) => {}
                (a, b) => panic!(
                    "case {case}: active set {a:?}, clarabel {}",
                    matches!(b, Lp::Solved(..))
                ),
            }
        }
    }
}
