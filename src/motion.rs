//! Jerk-limited motion along a path, in one place: the kinematic limits of a profile, pieces
//! of constant jerk, the transition from a state to a target feed, rest-to-rest S-curves and
//! braking distances. The trajectory ([`crate::traj`]), the backup profile
//! ([`crate::optim::backup`]), the cap planner and the controller models
//! ([`crate::post::planner`]) all take their motion from here.
//!
//! # Model
//!
//! Progress s (mm) along the path, feed v = ṡ (mm/s), acceleration a (mm/s²) and jerk j
//! (mm/s³). One piece of constant jerk j lasting t (Eq. 26 of the paper):
//!
//! ```text
//! s₁ = s + v t + a t²/2 + j t³/6,   v₁ = v + a t + j t²/2,   a₁ = a + j t
//! ```
//!
//! A profile is a list of such pieces, `(duration s, jerk mm/s³)`, from a [`State`]:
//!
//! - [`to_feed`]: from (v₀, a₀) to (target, 0) with jerk ±J and |a| ≤ A (Eq. 25 and its
//!   exceptions: a larger jerk where ramping at J would pass V_max or reverse the motion);
//! - [`rest_to_rest_pieces`]: rest to rest over a distance, built from two transitions (the
//!   backup's, Eq. 29's appended S-curve); [`SCurve`]: the same motion in closed form with its
//!   seven phases (the reference trajectory's);
//! - [`braking_distance_mm`]: the distance a jerk-limited brake from v to c takes,
//!   ½(v + c)(Δv/A + A/J) when Δv ≥ A²/J and (v + c)√(Δv/J) otherwise;
//!   [`braking_distance_const_acc_mm`]: (v² − c²) / 2A, the controllers' trapezoid.
//!
//! The two rest-to-rest forms are kept as their callers used them (a bisection over pieces
//! and a closed form): they agree to the bisection's tolerance, not bit for bit.
//!
//! This module does no I/O and knows nothing of programs or machines.

/// Kinematic limits of a profile: feed, acceleration and jerk along the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileLimits {
    /// Feed limit F, mm/s.
    pub feed_mm_s: f64,
    /// Acceleration limit A, mm/s².
    pub acc_mm_s2: f64,
    /// Jerk limit J, mm/s³.
    pub jerk_mm_s3: f64,
}

/// A limit that is not a positive finite number.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitError {
    #[error("{name} must be a positive finite number, got {value}")]
    NotPositiveFinite { name: &'static str, value: f64 },
}

impl ProfileLimits {
    /// The limits, each checked to be a positive finite number (feed first, then
    /// acceleration, then jerk: the first bad one is named).
    pub fn new(
        feed_mm_s: f64,
        acc_mm_s2: f64,
        jerk_mm_s3: f64,
    ) -> Result<ProfileLimits, LimitError> {
        for (name, value) in [
            ("feed_mm_s", feed_mm_s),
            ("acc_mm_s2", acc_mm_s2),
            ("jerk_mm_s3", jerk_mm_s3),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(LimitError::NotPositiveFinite { name, value });
            }
        }
        Ok(ProfileLimits {
            feed_mm_s,
            acc_mm_s2,
            jerk_mm_s3,
        })
    }
}

/// Path state: progress (mm), feed (mm/s), acceleration (mm/s²).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub s_mm: f64,
    pub feed_mm_s: f64,
    pub acc_mm_s2: f64,
}

/// Eq. 26: progress (mm), feed (mm/s) and acceleration (mm/s²) after `t` s of constant jerk
/// `j` (mm/s³) from `s`, `v`, `a`.
pub fn advance(s: f64, v: f64, a: f64, j: f64, t: f64) -> [f64; 3] {
    [
        s + v * t + 0.5 * a * t * t + j * t * t * t / 6.0,
        v + a * t + 0.5 * j * t * t,
        a + j * t,
    ]
}

/// The state after the `(duration s, jerk mm/s³)` pieces from `start`, integrated piece by
/// piece with [`advance`].
pub fn travel(start: State, pieces: &[(f64, f64)]) -> State {
    let (mut s, mut v, mut a) = (start.s_mm, start.feed_mm_s, start.acc_mm_s2);
    for &(d, j) in pieces {
        [s, v, a] = advance(s, v, a, j, d);
    }
    State {
        s_mm: s,
        feed_mm_s: v,
        acc_mm_s2: a,
    }
}

/// A transition to a target feed: its pieces and the exceptions it needed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transition {
    /// (duration s, jerk mm/s³) pieces.
    pub pieces: Vec<(f64, f64)>,
    /// A jerk above J took out the acceleration to keep the feed under V_max.
    pub overspeed: bool,
    /// A jerk above J took out the deceleration to keep the feed from reversing.
    pub reversal: bool,
}

/// Pieces taking (F₀, A₀) of `start` to (`target` mm/s, 0) under the acceleration and jerk of
/// `lim` (its feed is not used) and the machine's `feed_max_mm_s` (Eq. 25 and its exceptions).
pub fn to_feed(start: State, target: f64, lim: &ProfileLimits, feed_max_mm_s: f64) -> Transition {
    let (jc, ac) = (lim.jerk_mm_s3, lim.acc_mm_s2);
    let mut out = Transition::default();
    let pieces = &mut out.pieces;
    let (mut v0, a0) = (start.feed_mm_s, start.acc_mm_s2);
    let mut a0 = a0;
    // Exceptions: ramping the acceleration down at J_con would pass V_max or reverse.
    if a0 > 0.0 && v0 + a0 * a0 / (2.0 * jc) > feed_max_mm_s.max(target) {
        let room = (feed_max_mm_s.max(target) - v0).max(1e-9);
        let j = (a0 * a0 / (2.0 * room)).max(jc);
        pieces.push((a0 / j, -j));
        out.overspeed = true;
    } else if a0 < 0.0 && v0 - a0 * a0 / (2.0 * jc) < -1e-12 {
        let j = if v0 > 1e-9 {
            (a0 * a0 / (2.0 * v0)).max(jc)
        } else {
            // At rest with a deceleration: take it out within a microsecond.
            -a0 / 1e-6
        };
        pieces.push((-a0 / j, j));
        out.reversal = true;
    }
    if !pieces.is_empty() {
        let st = travel(start, pieces);
        v0 = st.feed_mm_s.max(0.0);
        a0 = 0.0;
    }
    // Feed reached when the acceleration is ramped straight to zero.
    let v_r = v0 + a0 * a0.abs() / (2.0 * jc);
    let dv = target - v0;
    if (target - v_r).abs() <= 1e-12 {
        if a0 != 0.0 {
            pieces.push((a0.abs() / jc, -a0.signum() * jc));
        }
        return out;
    }
    let sigma = if target > v_r { 1.0 } else { -1.0 };
    let mut ap = sigma * ac;
    let j1 = if ap > a0 { jc } else { -jc };
    let dv1 = (ap * ap - a0 * a0) / (2.0 * j1);
    let dv3 = ap * ap / (2.0 * sigma * jc);
    let mut t2 = (dv - dv1 - dv3) / ap;
    if t2 < 0.0 {
        // No hold: the peak acceleration where the two ramps meet.
        let sq = (sigma * jc * dv + 0.5 * a0 * a0).max(0.0);
        ap = sigma * sq.sqrt();
        t2 = 0.0;
    }
    let j1 = if ap > a0 { jc } else { -jc };
    pieces.push(((ap - a0).abs() / jc, j1));
    if t2 > 0.0 {
        pieces.push((t2, 0.0));
    }
    pieces.push((ap.abs() / jc, -sigma * jc));
    out
}

/// A rest-to-rest jerk-limited profile over `distance` mm as pieces: up with [`to_feed`] to a
/// peak feed (≤ the feed of `lim`, found by 60 halvings when the distance is too short for
/// it), a cruise, and down to rest.
pub fn rest_to_rest_pieces(
    distance: f64,
    lim: &ProfileLimits,
    feed_max_mm_s: f64,
) -> Vec<(f64, f64)> {
    let rest = State::default();
    let build = |vp: f64| {
        let up = to_feed(rest, vp, lim, feed_max_mm_s).pieces;
        let top = State {
            acc_mm_s2: 0.0,
            ..travel(rest, &up)
        };
        let down = to_feed(top, 0.0, lim, feed_max_mm_s).pieces;
        let d = travel(top, &down).s_mm;
        (up, down, d)
    };
    let (up, down, d) = build(lim.feed_mm_s);
    if d <= distance {
        let mut p = up;
        p.push(((distance - d) / lim.feed_mm_s, 0.0));
        p.extend(down);
        return p;
    }
    let (mut lo, mut hi) = (0.0, lim.feed_mm_s);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if build(mid).2 > distance {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let (mut up, down, d) = build(lo);
    if lo > 0.0 && d < distance {
        up.push(((distance - d) / lo, 0.0));
    }
    up.extend(down);
    up
}

/// Rest-to-rest jerk-limited (S-curve, seven-phase) motion over a distance: jerk ±J, then
/// constant acceleration A, constant feed F, and the mirror image to rest. When the distance
/// is too short to reach F (or A), the peak feed is lowered until it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct SCurve {
    /// (duration s, jerk mm/s³) of each phase.
    phases: Vec<(f64, f64)>,
    /// (s mm, v mm/s, a mm/s²) at the start of each phase.
    starts: Vec<(f64, f64, f64)>,
    distance_mm: f64,
    duration_s: f64,
}

/// Limits that are not positive finite numbers, or a distance that is not.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("S-curve: {0}")]
pub struct SCurveError(pub String);

impl From<LimitError> for SCurveError {
    fn from(e: LimitError) -> SCurveError {
        SCurveError(e.to_string())
    }
}

impl SCurve {
    /// The profile over `distance_mm` with peak feed `feed_mm_s`, acceleration `acc_mm_s2`
    /// and jerk `jerk_mm_s3`.
    pub fn new(
        distance_mm: f64,
        feed_mm_s: f64,
        acc_mm_s2: f64,
        jerk_mm_s3: f64,
    ) -> Result<SCurve, SCurveError> {
        let lim = ProfileLimits::new(feed_mm_s, acc_mm_s2, jerk_mm_s3)?;
        SCurve::with_limits(distance_mm, &lim)
    }

    /// The profile over `distance_mm` under `lim` (taken as validated by
    /// [`ProfileLimits::new`]).
    pub fn with_limits(distance_mm: f64, lim: &ProfileLimits) -> Result<SCurve, SCurveError> {
        let (feed_mm_s, acc_mm_s2, jerk_mm_s3) = (lim.feed_mm_s, lim.acc_mm_s2, lim.jerk_mm_s3);
        if !(distance_mm.is_finite() && distance_mm >= 0.0) {
            return Err(SCurveError(format!(
                "distance must be a finite number ≥ 0, got {distance_mm}"
            )));
        }
        // Acceleration phase reaching feed v: ramp time tj, constant-acceleration time ta.
        let accel = |v: f64| -> (f64, f64, f64) {
            let (tj, ta) = if v * jerk_mm_s3 <= acc_mm_s2 * acc_mm_s2 {
                ((v / jerk_mm_s3).sqrt(), 0.0)
            } else {
                (
                    acc_mm_s2 / jerk_mm_s3,
                    v / acc_mm_s2 - acc_mm_s2 / jerk_mm_s3,
                )
            };
            // Symmetric S: the distance is the mean feed (v/2) times the phase time.
            (tj, ta, v * (2.0 * tj + ta) / 2.0)
        };
        let mut v = feed_mm_s;
        if 2.0 * accel(v).2 > distance_mm {
            let (mut lo, mut hi) = (0.0, feed_mm_s);
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if 2.0 * accel(mid).2 > distance_mm {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            v = lo;
        }
        let (tj, ta, d) = accel(v);
        let tc = if v > 0.0 {
            ((distance_mm - 2.0 * d) / v).max(0.0)
        } else {
            0.0
        };
        let j = jerk_mm_s3;
        let phases = vec![
            (tj, j),
            (ta, 0.0),
            (tj, -j),
            (tc, 0.0),
            (tj, -j),
            (ta, 0.0),
            (tj, j),
        ];
        let mut starts = Vec::with_capacity(7);
        let (mut s, mut vel, mut a) = (0.0, 0.0, 0.0);
        for &(t, jk) in &phases {
            starts.push((s, vel, a));
            s += vel * t + a * t * t / 2.0 + jk * t * t * t / 6.0;
            vel += a * t + jk * t * t / 2.0;
            a += jk * t;
        }
        Ok(SCurve {
            duration_s: phases.iter().map(|p| p.0).sum(),
            phases,
            starts,
            distance_mm,
        })
    }

    /// Total time, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Distance (mm) and feed (mm/s) at time `t_s`, clamped to [0, duration].
    pub fn at(&self, t_s: f64) -> (f64, f64) {
        if t_s >= self.duration_s {
            return (self.distance_mm, 0.0);
        }
        let mut t = t_s.max(0.0);
        for (k, &(dur, j)) in self.phases.iter().enumerate() {
            if t <= dur || k == self.phases.len() - 1 {
                let (s0, v0, a0) = self.starts[k];
                let s = s0 + v0 * t + a0 * t * t / 2.0 + j * t * t * t / 6.0;
                let v = v0 + a0 * t + j * t * t / 2.0;
                return (s.clamp(0.0, self.distance_mm), v.max(0.0));
            }
            t -= dur;
        }
        (self.distance_mm, 0.0)
    }
}

/// Distance (mm) a jerk-limited brake from `v` to `c` (mm/s, c ≤ v) takes, starting and
/// ending at zero acceleration, under acceleration `a` (mm/s²) and jerk `j` (mm/s³).
pub fn braking_distance_mm(v: f64, c: f64, a: f64, j: f64) -> f64 {
    BrakeLimits::new(a, j).distance_mm(v, c)
}

/// Distance (mm) a jerk-limited brake to `c` (mm/s) takes from feed `v` and acceleration
/// `acc` (mm/s²), under `a` and `j`: an acceleration is first brought to zero (its feed gain
/// and the distance meanwhile added); a deceleration is taken as none, which overstates the
/// distance.
pub fn braking_distance_from_mm(v: f64, acc: f64, c: f64, a: f64, j: f64) -> f64 {
    BrakeLimits::new(a, j).distance_from_mm(v, acc, c)
}

/// A brake's acceleration `a` (mm/s²) and jerk `j` (mm/s³) limits with the two ratios its
/// distances take of them, so that a caller that takes many distances under the same limits
/// divides once ([`braking_distance_mm`] and [`braking_distance_from_mm`] are these, to the
/// bit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeLimits {
    a: f64,
    j: f64,
    /// a²/j (mm/s): the feed a brake loses while its jerk swings the acceleration to a.
    a2_j: f64,
    /// a/j (s).
    a_j: f64,
}

impl BrakeLimits {
    pub fn new(a: f64, j: f64) -> BrakeLimits {
        BrakeLimits {
            a,
            j,
            a2_j: a * a / j,
            a_j: a / j,
        }
    }

    /// See [`braking_distance_mm`].
    #[inline]
    pub fn distance_mm(&self, v: f64, c: f64) -> f64 {
        let dv = v - c;
        if dv <= 0.0 {
            0.0
        } else if dv >= self.a2_j {
            0.5 * (v + c) * (dv / self.a + self.a_j)
        } else {
            (v + c) * (dv / self.j).sqrt()
        }
    }

    /// See [`braking_distance_from_mm`]. From no acceleration or a deceleration (and a finite
    /// feed) the time and gain are 0 and the sum is the plain distance: that is taken
    /// without the division.
    #[inline]
    pub fn distance_from_mm(&self, v: f64, acc: f64, c: f64) -> f64 {
        if (acc <= 0.0 || acc.is_nan()) && v.is_finite() {
            return self.distance_mm(v + 0.0, c);
        }
        let acc = acc.max(0.0);
        let t = acc / self.j;
        let gain = 0.5 * acc * t;
        (v + 0.5 * gain) * t + self.distance_mm(v + gain, c)
    }
}

/// Lowers caps (mm/s) on a grid of step `ds_mm` (mm) to their braking envelope: the highest feed at
/// each cell from which a jerk-limited brake under `acc_mm_s2` and `jerk_mm_s3` meets every
/// later cell's cap by the time it gets there. Caps at or above `f_max_mm_s` constrain
/// nothing and start no envelope.
///
/// A window sees the caps over its own span only; given the envelope, its last samples know
/// the features just past it, so it does not hand the next window a feed it cannot brake
/// from.
pub fn braking_envelope(
    caps: &mut [f64],
    ds_mm: f64,
    f_max_mm_s: f64,
    acc_mm_s2: f64,
    jerk_mm_s3: f64,
) {
    let reach = braking_distance_mm(f_max_mm_s, 0.0, acc_mm_s2, jerk_mm_s3);
    let cells = (reach / ds_mm).ceil() as usize;
    let raw = caps.to_vec();
    for (k, &c) in raw.iter().enumerate().filter(|p| *p.1 < f_max_mm_s) {
        for back in 1..=cells.min(k) {
            let d = back as f64 * ds_mm;
            let i = k - back;
            if caps[i] <= c {
                continue;
            }
            // The highest v in [c, f_max] with braking_distance(v, c) ≤ d.
            let brakes = |v: f64| braking_distance_mm(v, c, acc_mm_s2, jerk_mm_s3) <= d;
            if brakes(f_max_mm_s) {
                continue;
            }
            caps[i] = caps[i].min(bisect_top(c, f_max_mm_s, 30, brakes));
        }
    }
}

/// The top of `ok`'s interval within [lo, hi], by `steps` halvings: `ok(lo)` is taken to
/// hold and `ok(hi)` not; the last `lo` where it held is returned.
pub fn bisect_top(mut lo: f64, mut hi: f64, steps: usize, ok: impl Fn(f64) -> bool) -> f64 {
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Distance (mm) a constant-acceleration change between feeds `v` and `c` (mm/s) takes at
/// `a` (mm/s²): (v² − c²) / 2a, a brake when c < v (the trapezoid's ramps).
pub fn braking_distance_const_acc_mm(v: f64, c: f64, a: f64) -> f64 {
    (v * v - c * c) / (2.0 * a)
}

/// The feed (mm/s) reached from `v` (mm/s) after `d_mm` at constant acceleration `a`
/// (mm/s²): √(v² + 2ad), the inverse of [`braking_distance_const_acc_mm`].
pub fn feed_after_mm_s(v: f64, a: f64, d_mm: f64) -> f64 {
    (v * v + 2.0 * a * d_mm).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brake_limits_take_the_distances_to_the_bit() {
        // The distances as written before `BrakeLimits` divided once, against its own, on
        // seeded feeds and accelerations (decelerations, ±0 and NaN among them).
        let plain = |v: f64, c: f64, a: f64, j: f64| {
            let dv = v - c;
            if dv <= 0.0 {
                0.0
            } else if dv >= a * a / j {
                0.5 * (v + c) * (dv / a + a / j)
            } else {
                (v + c) * (dv / j).sqrt()
            }
        };
        let plain_from = |v: f64, acc: f64, c: f64, a: f64, j: f64| {
            let acc = acc.max(0.0);
            let t = acc / j;
            let gain = 0.5 * acc * t;
            (v + 0.5 * gain) * t + plain(v + gain, c, a, j)
        };
        let mut uniform = crate::testing::xorshift_uniform(0x853c_49e6_748f_ea9bu64);
        for (a, j) in [
            (500.0, 25_000.0),
            (25.0, 1250.0),
            (500.0, 1e9),
            (0.05, 1e-3),
        ] {
            let limits = BrakeLimits::new(a, j);
            for k in 0..20_000 {
                let v = 20.0 * uniform();
                let c = if k % 3 == 0 { 0.0 } else { 15.0 * uniform() };
                let acc = match k % 5 {
                    0 => 0.0,
                    1 => -0.0,
                    2 => f64::NAN,
                    _ => a * (2.0 * uniform() - 1.0),
                };
                let bits = |x: f64| x.to_bits();
                assert_eq!(bits(limits.distance_mm(v, c)), bits(plain(v, c, a, j)));
                assert_eq!(
                    bits(limits.distance_from_mm(v, acc, c)),
                    bits(plain_from(v, acc, c, a, j)),
                    "v {v} acc {acc} c {c}"
                );
            }
        }
        let inf = BrakeLimits::new(500.0, 25_000.0).distance_from_mm(f64::INFINITY, -1.0, 0.0);
        assert!(inf.is_nan());
    }

    #[test]
    fn limits_are_positive_finite_and_the_first_bad_one_is_named() {
        assert!(ProfileLimits::new(6.0, 200.0, 10_000.0).is_ok());
        for (lim, name) in [
            ((f64::NAN, 1.0, 1.0), "feed_mm_s"),
            ((1.0, 0.0, 1.0), "acc_mm_s2"),
            ((1.0, 1.0, f64::INFINITY), "jerk_mm_s3"),
            ((-1.0, -1.0, 1.0), "feed_mm_s"),
        ] {
            let e = ProfileLimits::new(lim.0, lim.1, lim.2).unwrap_err();
            let LimitError::NotPositiveFinite { name: got, .. } = &e;
            assert_eq!(*got, name, "{e}");
            assert!(e.to_string().starts_with(name), "{e}");
        }
        let e = SCurve::new(1.0, 1.0, -2.0, 1.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "S-curve: acc_mm_s2 must be a positive finite number, got -2"
        );
    }

    #[test]
    fn scurve_holds_its_limits_and_ends_at_rest() {
        for (d, f, a, j) in [
            (100.0, 15.0, 500.0, 25_000.0),
            (0.05, 15.0, 500.0, 25_000.0),
            (3.0, 6.0, 200.0, 10_000.0),
            (0.0, 1.0, 1.0, 1.0),
        ] {
            let c = SCurve::new(d, f, a, j).unwrap();
            let dt = 1e-4;
            let n = (c.duration_s() / dt).ceil() as usize + 2;
            let (mut ps, mut pv, mut pa) = (0.0, 0.0, 0.0);
            for k in 1..n {
                let (s, v) = c.at(k as f64 * dt);
                assert!(s >= ps - 1e-9 && v <= f + 1e-6, "{d}: s {s} v {v}");
                let acc = (v - pv) / dt;
                assert!(acc.abs() <= a * 1.01 + 1e-6, "{d}: a {acc}");
                if k > 1 {
                    assert!(((acc - pa) / dt).abs() <= j * 1.05 + 1.0, "{d}: jerk");
                }
                (ps, pv, pa) = (s, v, acc);
            }
            assert_eq!(c.at(c.duration_s() + 1.0), (d, 0.0));
            assert!((ps - d).abs() < 1e-9);
        }
        assert!(SCurve::new(1.0, f64::NAN, 1.0, 1.0).is_err());
        assert!(SCurve::new(-1.0, 1.0, 1.0, 1.0).is_err());
    }

    #[test]
    fn the_two_rest_to_rest_forms_agree() {
        // The pieces (bisection over transitions) and the closed form cover the same distance
        // in the same time, to the bisection's tolerance.
        let lim = ProfileLimits::new(6.0, 200.0, 10_000.0).unwrap();
        for d in [100.0, 1.0, 0.05, 0.001] {
            let pieces = rest_to_rest_pieces(d, &lim, 15.0);
            let end = travel(State::default(), &pieces);
            assert!((end.s_mm - d).abs() < 1e-9 * d.max(1.0), "{d}: {end:?}");
            assert!(end.feed_mm_s.abs() < 1e-9 && end.acc_mm_s2.abs() < 1e-6);
            let t_pieces: f64 = pieces.iter().map(|p| p.0).sum();
            let curve = SCurve::with_limits(d, &lim).unwrap();
            let rel = (t_pieces - curve.duration_s()).abs() / curve.duration_s();
            assert!(rel < 1e-6, "{d}: {t_pieces} vs {}", curve.duration_s());
        }
    }

    #[test]
    fn a_transition_ends_at_the_target_with_no_acceleration() {
        let lim = ProfileLimits::new(6.0, 200.0, 10_000.0).unwrap();
        for (v0, a0, target) in [(0.0, 0.0, 6.0), (12.0, -50.0, 6.0), (3.0, 150.0, 0.0)] {
            let start = State {
                s_mm: 2.0,
                feed_mm_s: v0,
                acc_mm_s2: a0,
            };
            let t = to_feed(start, target, &lim, 15.0);
            let end = travel(start, &t.pieces);
            assert!((end.feed_mm_s - target).abs() < 1e-9, "{v0} {a0}: {end:?}");
            assert!(end.acc_mm_s2.abs() < 1e-9 && end.s_mm > 2.0);
            assert!(!t.overspeed && !t.reversal);
        }
    }

    /// The jerk-limited brake from `v` to `c` integrated in 1 µs steps: jerk −J until the
    /// deceleration reaches A (or half the feed change is gone), hold, then +J back to zero.
    fn brake_numerically(v: f64, c: f64, a: f64, j: f64) -> f64 {
        let dv = v - c;
        let t1 = (a / j).min((dv / j).sqrt());
        let t2 = (dv / (j * t1) - t1).max(0.0);
        let (dt, mut t, mut x, mut vel, mut acc) = (1e-6, 0.0, 0.0, v, 0.0);
        while t < 2.0 * t1 + t2 {
            let jerk = if t < t1 {
                -j
            } else if t < t1 + t2 {
                0.0
            } else {
                j
            };
            x += vel * dt + 0.5 * acc * dt * dt;
            vel += acc * dt + 0.5 * jerk * dt * dt;
            acc += jerk * dt;
            t += dt;
        }
        assert!((vel - c).abs() < 1e-3 * v, "{vel} vs {c}");
        x
    }

    #[test]
    fn braking_distance_is_that_of_the_jerk_limited_brake() {
        // A²/J = 10 mm/s: a long brake (constant-deceleration phase) and a short one.
        for (v, c) in [(15.0, 0.3), (15.0, 12.0), (6.0, 0.0)] {
            let closed = braking_distance_mm(v, c, 500.0, 25_000.0);
            let num = brake_numerically(v, c, 500.0, 25_000.0);
            assert!((closed - num).abs() < 1e-4, "{v}→{c}: {closed} vs {num}");
        }
        assert_eq!(braking_distance_mm(5.0, 6.0, 500.0, 25_000.0), 0.0);
        // An acceleration still rising costs distance: it is brought to zero first.
        let from_rest = braking_distance_from_mm(10.0, 0.0, 1.0, 500.0, 25_000.0);
        let rising = braking_distance_from_mm(10.0, 400.0, 1.0, 500.0, 25_000.0);
        assert!(rising > from_rest + 0.1, "{rising} vs {from_rest}");
    }

    #[test]
    fn braking_envelope_lets_every_cell_brake_to_the_caps_ahead() {
        let (ds, f, a, j) = (0.02, 15.0, 400.0, 20_000.0);
        let mut caps = vec![f64::INFINITY; 100];
        caps[60] = 1.0;
        caps[90] = 8.0;
        let raw = caps.clone();
        braking_envelope(&mut caps, ds, f, a, j);
        for (i, (&c, &r)) in caps.iter().zip(&raw).enumerate() {
            assert!(c <= r, "raised at {i}");
            for k in [60, 90] {
                if k > i && c < f {
                    let d = braking_distance_mm(c, raw[k], a, j);
                    assert!(d <= (k - i) as f64 * ds + 1e-9, "{i} → {k}: {d} mm");
                }
            }
        }
        // Far enough ahead, and past the cap, nothing is lowered.
        let reach = braking_distance_mm(f, 1.0, a, j);
        let clear = 60 - (reach / ds).ceil() as usize - 1;
        assert!(caps[..clear].iter().all(|c| c.is_infinite()));
        assert!(caps[61..66].iter().all(|c| c.is_infinite()));
        // Just before the cap, the brake is the binding one: within a cell of it.
        let d = braking_distance_mm(caps[50], 1.0, a, j);
        assert!(d > 10.0 * ds - 2.0 * ds, "{d}");
    }

    #[test]
    fn constant_acceleration_distance_and_feed_are_inverse() {
        // 10 → 4 mm/s at 500 mm/s²: (100 − 16) / 1000 = 0.084 mm.
        let d = braking_distance_const_acc_mm(10.0, 4.0, 500.0);
        assert!((d - 0.084).abs() < 1e-12, "{d}");
        assert!((feed_after_mm_s(4.0, 500.0, d) - 10.0).abs() < 1e-12);
        // Integrated at constant deceleration it is the same distance.
        let (mut x, mut v, dt) = (0.0, 10.0, 1e-6);
        while v > 4.0 {
            x += v * dt - 0.5 * 500.0 * dt * dt;
            v -= 500.0 * dt;
        }
        assert!((x - d).abs() < 1e-4, "{x} vs {d}");
        // A jerk-limited brake is longer than the constant-acceleration one.
        assert!(braking_distance_mm(10.0, 4.0, 500.0, 25_000.0) > d);
    }
}
