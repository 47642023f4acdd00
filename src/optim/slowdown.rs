//! The last line of defence: a result whose exact check finds a kinematic ratio over 1 + the
//! tolerance is slowed where it breaks the limit until it holds, so that no optimizer emits a
//! profile that breaks a kinematic limit.
//!
//! # Method
//!
//! Slowing a trajectory by a factor k (t → k t) divides its feed, acceleration and jerk by
//! k, k², k³. The result is re-timed by a rate r(τ) = dτ/dt ≤ 1 over its own sample time τ:
//! the product over the offending stretches of 1 − (1 − 1/k_i) b_i(τ), with b_i one over the
//! stretch and a quintic smoothstep on either side over a ramp long enough that the rate's own
//! change adds little (feed × ṙ against the acceleration limit, feed × r̈ against the jerk
//! limit), and k_i the stretch's ratio to the power 1, ½ or ⅓ (feed, acceleration, jerk), with
//! a margin. New samples every T_s at τ_{j+1} = τ_j + r (midpoint rule), and s(τ) the cubic
//! B-spline whose control points are the old samples: its derivatives are convex
//! combinations of the samples' differences, so re-timing never raises a path maximum (an
//! interpolation would, see [`bspline3`]). The re-timed profile is checked again; a stretch
//! still over its limit adds another factor there, for up to [`LOCAL_ROUNDS`] rounds.
//!
//! Where that does not hold, or ends slower than slowing the whole pass uniformly by the
//! worst stretch's factor would (its ramps grow with √(feed / J): seconds at 500 mm/s and
//! J = 1000 mm/s³), the whole pass is slowed uniformly instead, from the original, by that
//! factor and then by what is still over: along the path every ratio falls as a power of k,
//! an axis's at a curvature step as k² (it is the step's v²κ taken within one sample).
//!
//! The model's bounds are not re-timing's business: a lower feed lowers them on every model
//! the project fits, but they are only re-evaluated, not enforced here.

use super::check::{self, CheckInput, Scales};
use super::reference::Reference;
use super::{PassResult, PassSample};
use crate::learn::Predictor;
use serde::Serialize;

/// Rounds of local slowing before the whole pass is slowed.
const LOCAL_ROUNDS: usize = 12;

/// Rounds of uniform slowing (each by [`UNIFORM_STEP`]) before giving up.
const UNIFORM_ROUNDS: usize = 24;
const UNIFORM_STEP: f64 = 1.5;

/// Margin on each stretch's factor.
const MARGIN: f64 = 1.02;

/// The least rate: a stretch is slowed at most a thousandfold.
const MIN_RATE: f64 = 1e-3;

/// Most samples a slowed result may have: this many times the original's, plus a minute.
const MAX_GROWTH: usize = 50;

/// What the last line of defence did to a result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Slowdown {
    /// Check-and-slow rounds.
    pub rounds: usize,
    /// Stretches slowed, over all rounds.
    pub stretches: usize,
    /// The least rate dτ/dt (1/k of the most slowed instant).
    pub least_rate: f64,
    /// Whether the whole pass had to be slowed uniformly.
    pub uniform: bool,
    /// Cycle time before, s.
    pub cycle_time_before_s: f64,
}

/// Everything the re-timing needs besides the result.
pub(crate) struct Retime<'a> {
    pub reference: &'a Reference,
    /// Reference arc length per mm of the result's `s_mm`.
    pub to_ref: f64,
    pub scales: Scales,
    pub feed_mm_s: f64,
    pub acc_mm_s2: f64,
    pub jerk_mm_s3: f64,
    pub length_mm: f64,
    pub tolerance: f64,
    pub model: Option<(&'a dyn Predictor, f64, f64)>,
}

/// A stretch of old sample time [a, b] slowed by 1/rate, with ramps of `w` samples.
#[derive(Debug, Clone, Copy)]
struct Bump {
    a: f64,
    b: f64,
    w: f64,
    rate: f64,
}

impl Bump {
    fn factor(&self, tau: f64) -> f64 {
        let x = if tau < self.a {
            1.0 - (self.a - tau) / self.w
        } else if tau > self.b {
            1.0 - (tau - self.b) / self.w
        } else {
            1.0
        };
        let x = x.clamp(0.0, 1.0);
        let step = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        1.0 - (1.0 - self.rate) * step
    }
}

fn kinematic_max(c: &check::Check) -> f64 {
    (0..7).map(|i| c.max_ratio.get(i)).fold(0.0, f64::max)
}

/// Slows `r` where its check finds a kinematic ratio over 1 + the tolerance (see the module
/// doc), rebuilding its samples and check; `None` when it was within the limits.
pub(crate) fn hold_limits(r: &mut PassResult, ctx: &Retime) -> Option<Slowdown> {
    if kinematic_max(&r.check) <= 1.0 + ctx.tolerance || r.samples.len() < 2 {
        return None;
    }
    let before = r.cycle_time_s;
    let z_mm = r.samples[0].z_mm;
    let old: Vec<f64> = r.samples.iter().map(|p| p.s_mm).collect();
    let max_samples = MAX_GROWTH * old.len() + (60.0 / ctx.scales.ts) as usize;
    let held = |a: &Attempt| kinematic_max(&a.check) <= 1.0 + ctx.tolerance;
    let local = local_rounds(&old, r, z_mm, ctx, max_samples);
    // A uniform slowing by the worst stretch's factor holds every limit as surely, at a
    // known cost: where the local re-timing did not hold, or its ramps (long where the jerk
    // limit is low against the feed) made it slower than that, the uniform one is taken.
    let k0 = uniform_factor(&r.check);
    let best = match local {
        Some(l) if held(&l) && l.samples.len() as f64 <= k0 * old.len() as f64 => l,
        local => {
            let uniform = uniform_rounds(&old, k0, z_mm, ctx, max_samples);
            let rounds = [&local, &uniform]
                .iter()
                .flat_map(|a| a.as_ref())
                .map(|a| a.rounds)
                .sum();
            // The held one with fewer samples, else the one least over.
            let better = |a: &Attempt, b: &Attempt| match (held(a), held(b)) {
                (true, false) => true,
                (false, true) => false,
                (true, true) => a.samples.len() <= b.samples.len(),
                (false, false) => kinematic_max(&a.check) <= kinematic_max(&b.check),
            };
            let mut best = match (local, uniform) {
                (Some(l), Some(u)) => {
                    if better(&l, &u) {
                        l
                    } else {
                        u
                    }
                }
                (Some(a), None) | (None, Some(a)) => a,
                // Even the first re-timing is longer than any plan may be: the result stays
                // as it was, and its check reports what is over.
                (None, None) => Attempt {
                    samples: r.samples.clone(),
                    check: r.check.clone(),
                    rounds: 0,
                    stretches: 0,
                    least_rate: 1.0,
                    uniform: false,
                },
            };
            best.rounds = rounds;
            best
        }
    };
    r.cycle_time_s = best.samples.len().saturating_sub(1) as f64 * ctx.scales.ts;
    r.samples = best.samples;
    r.check = best.check;
    Some(Slowdown {
        rounds: best.rounds,
        stretches: best.stretches,
        least_rate: best.least_rate,
        uniform: best.uniform,
        cycle_time_before_s: before,
    })
}

/// One way of re-timing a result: its samples and check, and how it was made.
struct Attempt {
    samples: Vec<PassSample>,
    check: check::Check,
    rounds: usize,
    stretches: usize,
    least_rate: f64,
    uniform: bool,
}

/// Up to [`LOCAL_ROUNDS`] rounds of slowing the offending stretches of `r` (old progress
/// `old`), each adding bumps where the last re-timing is still over; the last re-timing
/// (held or not), `None` when even the first is longer than `max_samples`.
fn local_rounds(
    old: &[f64],
    r: &PassResult,
    z_mm: f64,
    ctx: &Retime,
    max_samples: usize,
) -> Option<Attempt> {
    let mut bumps: Vec<Bump> = Vec::new();
    let mut taus: Vec<f64> = (0..old.len()).map(|k| k as f64).collect();
    let mut check = r.check.clone();
    let mut last: Option<Attempt> = None;
    let mut stretches = 0;
    for rounds in 1..=LOCAL_ROUNDS {
        let found: Vec<Bump> = check
            .violations
            .iter()
            .filter_map(|v| bump_for(v, &taus, old, ctx))
            .collect();
        let merged = merge(found);
        stretches += merged.len();
        bumps.extend(merged);
        let rate = |tau: f64| {
            bumps
                .iter()
                .map(|b| b.factor(tau))
                .product::<f64>()
                .max(MIN_RATE)
        };
        let Some((s, t)) = retime(old, &rate, max_samples) else {
            break;
        };
        taus = t;
        let (samples, c) = rebuild(&s, z_mm, ctx);
        check = c.clone();
        let least_rate = taus.windows(2).map(|w| w[1] - w[0]).fold(1.0, f64::min);
        last = Some(Attempt {
            samples,
            check: c,
            rounds,
            stretches,
            least_rate,
            uniform: false,
        });
        if kinematic_max(&check) <= 1.0 + ctx.tolerance {
            break;
        }
    }
    last
}

/// The factor k (t → k t) that brings every violation of `c` within its limit, were the
/// whole pass slowed by it: each ratio to the power 1, ½ or ⅓, with the margin.
fn uniform_factor(c: &check::Check) -> f64 {
    c.violations
        .iter()
        .filter_map(|v| power_of(v.constraint).map(|p| v.max_ratio.max(1.0).powf(p)))
        .fold(1.0, f64::max)
        * MARGIN
}

/// The whole result (old progress `old`) slowed uniformly from `k0`, by the factor of what
/// is still over after each round (at least [`UNIFORM_STEP`]), up to [`UNIFORM_ROUNDS`]
/// rounds; `None` when even the first is longer than `max_samples`.
fn uniform_rounds(
    old: &[f64],
    k0: f64,
    z_mm: f64,
    ctx: &Retime,
    max_samples: usize,
) -> Option<Attempt> {
    let mut k = k0.min(1.0 / MIN_RATE);
    let mut last: Option<Attempt> = None;
    for rounds in 1..=UNIFORM_ROUNDS {
        let Some((s, _)) = retime(old, &|_| 1.0 / k, max_samples) else {
            break;
        };
        let (samples, check) = rebuild(&s, z_mm, ctx);
        let held = kinematic_max(&check) <= 1.0 + ctx.tolerance;
        let next = k * uniform_factor(&check).max(UNIFORM_STEP);
        last = Some(Attempt {
            samples,
            check,
            rounds,
            stretches: 0,
            least_rate: 1.0 / k,
            uniform: true,
        });
        if held || k >= 1.0 / MIN_RATE {
            break;
        }
        k = next.min(1.0 / MIN_RATE);
    }
    last
}

/// The power of a kinematic constraint's ratio in a slowing's factor (feed 1, acceleration
/// ½, jerk ⅓); `None` for the model's.
fn power_of(constraint: &str) -> Option<f64> {
    match constraint {
        "feed" => Some(1.0),
        c if c.starts_with("acc") => Some(0.5),
        c if c.starts_with("jerk") => Some(1.0 / 3.0),
        _ => None,
    }
}

/// One round's bumps with those whose ramps overlap merged (the union of their stretches,
/// the least rate, the longest ramp): a product of overlapping bumps would slow their common
/// part by every factor at once.
fn merge(mut found: Vec<Bump>) -> Vec<Bump> {
    found.sort_by(|p, q| (p.a - p.w).total_cmp(&(q.a - q.w)));
    let mut out: Vec<Bump> = Vec::new();
    for b in found {
        match out.last_mut() {
            Some(last) if b.a - b.w <= last.b + last.w => {
                last.a = last.a.min(b.a);
                last.b = last.b.max(b.b);
                last.w = last.w.max(b.w);
                last.rate = last.rate.min(b.rate);
            }
            _ => out.push(b),
        }
    }
    out
}

/// The bump that slows violation `v` (kinematic only) enough, in old sample time.
fn bump_for(v: &check::Violation, taus: &[f64], old: &[f64], ctx: &Retime) -> Option<Bump> {
    let power = power_of(v.constraint)?;
    let ts = ctx.scales.ts;
    let at = |t: f64| {
        let j = ((t / ts).round().max(0.0) as usize).min(taus.len() - 1);
        taus[j]
    };
    // The stencils reach three samples back and one ahead.
    let (a, b) = (at(v.t_start_s) - 3.0, at(v.t_end_s) + 2.0);
    let k = v.max_ratio.max(1.0).powf(power) * MARGIN;
    // The fastest feed near the stretch sets how slowly the rate may change.
    let (i0, i1) = (
        (a.max(0.0) as usize).min(old.len() - 1),
        ((b.max(0.0) as usize) + 1).min(old.len() - 1),
    );
    let v_mm_s = old[i0..=i1]
        .windows(2)
        .map(|w| (w[1] - w[0]) / ts)
        .fold(0.0, f64::max)
        .max(1e-3 * ctx.feed_mm_s);
    let ramp_s = (4.0 * v_mm_s / ctx.acc_mm_s2)
        .max(3.0 * (v_mm_s / ctx.jerk_mm_s3).sqrt())
        .max(5.0 * ts);
    Some(Bump {
        a,
        b,
        w: ramp_s / ts,
        rate: 1.0 / k,
    })
}

/// The old samples `old` re-timed by `rate` (old samples per new sample, in (0, 1]): the new
/// samples and the old time of each; `None` past `max_samples`. The re-timed progress is the
/// cubic B-spline with the old samples as control points ([`bspline3`]), from old time −1
/// to n, where it is at rest at the first and the last sample.
fn retime(
    old: &[f64],
    rate: &dyn Fn(f64) -> f64,
    max_samples: usize,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let end = old.len() as f64;
    let mut taus = vec![-1.0];
    let mut tau = -1.0f64;
    while tau < end {
        let mid = tau + 0.5 * rate(tau);
        tau = (tau + rate(mid)).min(end);
        taus.push(tau);
        if taus.len() > max_samples {
            return None;
        }
    }
    let (first, last) = (old[0], old[old.len() - 1]);
    let mut prev = first;
    let mut s: Vec<f64> = taus
        .iter()
        .map(|&t| {
            let v = bspline3(old, t).clamp(prev, last);
            prev = v;
            v
        })
        .collect();
    // Exactly at rest at both ends (the B-spline's weights sum to one only to rounding).
    s[0] = first;
    if let Some(l) = s.last_mut() {
        *l = last;
    }
    Some((s, taus))
}

/// The uniform cubic B-spline with control points `q` (at rest beyond either end) at
/// fractional index `t`. Its first, second and third derivatives are convex combinations of
/// the first, second and third differences of `q` (the third is one of them), so no
/// re-timing through it raises a maximum of feed, acceleration or jerk along the path: a
/// slowing by k lowers them by k, k², k³ at least. (An interpolation does not: the quintic
/// Hermite one this replaced made a jerk of its own at an acceleration step, and a uniform
/// slowing by 8 left a jerk 500 times its limit 34 times over.) It passes the samples only
/// to within a sixth of their second difference, a shift in time, not off the path.
fn bspline3(q: &[f64], t: f64) -> f64 {
    let n = q.len() as isize;
    let get = |i: isize| q[i.clamp(0, n - 1) as usize];
    let i = t.floor();
    let u = t - i;
    let i = i as isize;
    let v = 1.0 - u;
    let (u2, u3) = (u * u, u * u * u);
    let w0 = v * v * v / 6.0;
    let w1 = (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0;
    let w2 = (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0;
    let w3 = u3 / 6.0;
    w0 * get(i - 1) + w1 * get(i) + w2 * get(i + 1) + w3 * get(i + 2)
}

/// Samples and check of the progress `s` (mm of the result's arc length).
fn rebuild(s: &[f64], z_mm: f64, ctx: &Retime) -> (Vec<PassSample>, check::Check) {
    let ts = ctx.scales.ts;
    let mut seg = usize::MAX;
    let xy: Vec<[f64; 2]> = s
        .iter()
        .map(|&v| ctx.reference.at_from(v * ctx.to_ref, &mut seg).0)
        .collect();
    let x: Vec<f64> = xy.iter().map(|p| p[0]).collect();
    let y: Vec<f64> = xy.iter().map(|p| p[1]).collect();
    let predictor = ctx.model.map(|(p, _, _)| p);
    let samples = super::pass_samples(s, &x, &y, z_mm, ts, predictor);
    let check = check::check(&CheckInput {
        s_mm: s,
        x_mm: &x,
        y_mm: &y,
        length_mm: ctx.length_mm,
        scales: ctx.scales,
        model: ctx.model,
        tolerance: ctx.tolerance,
    });
    (samples, check)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::path::{Path, PathSettings, Piece};

    /// A result along a 300 mm line whose acceleration steps (0 → `a_mm_s2` → 0, each
    /// step in one sample), checked under F 500 mm/s, A 20 000 mm/s², J `jerk_mm_s3`.
    fn stepped(a_mm_s2: f64, jerk_mm_s3: f64) -> (PassResult, Reference, Scales) {
        let path = Path::new(
            vec![Piece::line([0.0, 0.0], [300.0, 0.0])],
            PathSettings::default(),
        );
        let reference = Reference::new(&path, 15.0, 1.0);
        let ts = 1e-3;
        let scales = Scales {
            inv_feed: 1.0 / 500.0,
            inv_acc: 1.0 / 20_000.0,
            inv_jerk: 1.0 / jerk_mm_s3,
            ts,
        };
        // Up at a for T, cruise, down at a for T: s is exact, the jerk a/T_s at four steps.
        let (t_ramp, l) = (0.3, 300.0);
        let v = a_mm_s2 * t_ramp;
        let d_ramp = 0.5 * v * t_ramp;
        let t_cruise = (l - 2.0 * d_ramp) / v;
        let t_end = 2.0 * t_ramp + t_cruise;
        let n = (t_end / ts).round() as usize;
        let s: Vec<f64> = (0..=n)
            .map(|k| {
                let t = (k as f64 * ts).min(t_end);
                if t < t_ramp {
                    0.5 * a_mm_s2 * t * t
                } else if t < t_ramp + t_cruise {
                    d_ramp + v * (t - t_ramp)
                } else {
                    let u = t_end - t;
                    l - 0.5 * a_mm_s2 * u * u
                }
            })
            .collect();
        let (x, y): (Vec<f64>, Vec<f64>) = s.iter().map(|&v| (v, 0.0)).unzip();
        let samples = super::super::pass_samples(&s, &x, &y, 0.0, ts, None);
        let check = check::check(&CheckInput {
            s_mm: &s,
            x_mm: &x,
            y_mm: &y,
            length_mm: l,
            scales,
            model: None,
            tolerance: 1e-3,
        });
        let r = PassResult {
            samples,
            windows: Vec::new(),
            cycle_time_s: n as f64 * ts,
            compute_time_s: 0.0,
            lp_time_s: 0.0,
            check,
            slowdown: None,
        };
        (r, reference, scales)
    }

    /// A plan whose jerk is hundreds of times its limit (the SLP's at 500 mm/s and
    /// J = 1000 mm/s³ handed such plans over): the local ramps at that feed are seconds long,
    /// and before the uniform fallback their rounds outgrew the sample budget and left it
    /// far over. Now it holds, and no slower than the uniform slowing.
    #[test]
    fn a_plan_far_over_its_jerk_limit_is_brought_within() {
        let (mut r, reference, scales) = stepped(1000.0, 1000.0);
        let ratio = r.check.max_ratio.kinematic();
        assert!(ratio > 400.0, "{ratio}");
        let k = ratio.cbrt() * MARGIN;
        let ctx = Retime {
            reference: &reference,
            to_ref: 1.0,
            scales,
            feed_mm_s: 500.0,
            acc_mm_s2: 20_000.0,
            jerk_mm_s3: 1000.0,
            length_mm: 300.0,
            tolerance: 1e-3,
            model: None,
        };
        let before = r.cycle_time_s;
        let s = hold_limits(&mut r, &ctx).unwrap();
        assert!(
            r.check.max_ratio.kinematic() <= 1.001,
            "{:?}",
            r.check.max_ratio
        );
        assert!(r.check.monotone && r.check.end_error_mm < 1e-9);
        assert!(
            r.cycle_time_s <= 1.01 * k * before,
            "{} s, {s:?}",
            r.cycle_time_s
        );
    }

    #[test]
    fn the_b_spline_keeps_a_parabola_and_rests_beyond_the_ends() {
        // A parabola's B-spline is the parabola shifted by a sixth of its second difference.
        let q: Vec<f64> = (0..20).map(|k| (k as f64).powi(2) * 0.5).collect();
        for k in 2..17 {
            let t = k as f64 + 0.3;
            assert!(
                (bspline3(&q, t) - (0.5 * t * t + 1.0 / 6.0)).abs() < 1e-9,
                "{t}"
            );
        }
        assert_eq!(bspline3(&q, -1.0), q[0]);
        assert_eq!(bspline3(&q, -3.5), q[0]);
        assert!((bspline3(&q, 20.0) - q[19]).abs() < 1e-12);
        assert!(bspline3(&q, 0.0) > q[0]);
    }

    #[test]
    fn a_uniform_rate_stretches_time() {
        let old: Vec<f64> = (0..=100).map(|k| k as f64).collect();
        let (s, taus) = retime(&old, &|_| 0.5, 1000).unwrap();
        assert_eq!(retime(&old, &|_| 0.5, 150), None);
        // From old time −1 to 101 at half a sample per sample.
        assert_eq!(s.len(), 205);
        assert_eq!(*taus.last().unwrap(), 101.0);
        assert_eq!((s[0], s[204]), (0.0, 100.0));
        assert!((s[103] - 50.5).abs() < 1e-9);
        let b = Bump {
            a: 10.0,
            b: 20.0,
            w: 5.0,
            rate: 0.25,
        };
        assert_eq!(b.factor(15.0), 0.25);
        assert_eq!(b.factor(4.0), 1.0);
        assert!(b.factor(7.5) > 0.25 && b.factor(7.5) < 1.0);
    }
}
