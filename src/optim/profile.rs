//! The cap planner's progress profile: the fastest rest-to-rest progress along a path under a
//! feed cap (mm/s as a function of arc length), the feed limit F, the acceleration limit A and
//! the jerk limit J, sampled every T_s.
//!
//! # Method
//!
//! The cap is taken per cell of a grid of [`GRID_MM`]. The profile is the sequence of
//! progress samples s_k (mm) whose finite differences the exact check takes,
//!
//! ```text
//! v_k = (s_k − s_{k−1}) / T_s,  a_k = (v_k − v_{k−1}) / T_s,  j_k = (a_k − a_{k−1}) / T_s,
//! ```
//!
//! built sample by sample as the jerk-limited reference builds its own
//! ([`super::yardstick`]), in one dimension: each step takes the largest s_{k+1} such that
//! |a| ≤ A, |j| ≤ J, the feed over [s_k, s_{k+1}] is within the cap of every cell it touches,
//! and the state is *viable*: the discrete brake from it (jerk −J down to −A, then the jerk
//! that lands the acceleration at 0 as the feed reaches 0) keeps every one of its feeds within
//! the caps and stops by L. A brake need not be followed to rest: once it decelerates and its
//! feed is under every cap within the distance it can still cover, the rest of it only slows.
//! The brake's jerk is a function of the state alone, so the brake from a brake's next state
//! is the rest of the same brake: one brake step from a viable state is a viable fallback,
//! each state has a viable successor, and the profile never breaks a cap or a limit.
//!
//! Each cap is held over the samples whose stencils reach its cell ([`HELD_SAMPLES`],
//! [`held_samples`]), since the caps are feeds that pass their feature at a constant feed.
//! A brake that reaches a cap under a fifth of F levels at it before it brakes to rest
//! ([`Brake`]), so the feed settles on a corner's crawl instead of stopping before it.
//!
//! So a low cap is passed at the cap only where it holds: the feed touches it and leaves at
//! the jerk limit (bang-bang jerk), where a moving average of W = 2A/J over an
//! acceleration-limited profile (the planner's first profile, and `traj::along_path`'s) holds
//! the cap c over c·W either side, and every speed change takes W, twice the optimum's A/J.
//!
//! # Units
//!
//! Arc length mm, feed mm/s, acceleration mm/s², jerk mm/s³, time s.

use super::OptimError;
use crate::motion::BrakeLimits;

/// Grid of the cap, mm.
pub(crate) const GRID_MM: f64 = super::caps::PLANNER_STEP_MM;

/// Most samples a profile makes (28 hours at 1 kHz), as `traj::MAX_SAMPLES`.
const MAX_SAMPLES: f64 = 1e8;

/// The least cap, as a share of F_max: a cap of 0 would never arrive.
const LEAST_CAP_SHARE: f64 = 0.01;

/// The share of each limit the steps and brakes are planned to, a margin for the rounding of
/// the finite differences (as the yardstick's).
const PLAN_SHARE: f64 = 1.0 - 1e-6;

/// Bisection steps of the search for the largest viable step: the step's acceleration to
/// 2⁻¹² of the span 2A (or its jerk to 2⁻¹² of 2J), 0.25 mm/s² (12 mm/s³) on the Nomad 3.
const STEP_BISECTIONS: usize = 12;

/// Most samples either side of a cell over which its cap holds. A geometric cap is the feed
/// at which the reference passes the cell *at a constant feed* within the limits; the check's
/// jerk stencil spans three samples, and a profile arriving at a cap settles on it within a
/// sample or two, so the cap is held over five samples at its feed (5·c·T_s, 5 µm at
/// 1 mm/s) and a cell either side. Three left the gear's tooth roots over the jerk limit
/// (re-planned slower); five pass them, for about 1 ms a root. The hold is for the jerk:
/// the acceleration's stencil needs no more than the cell either side, so the hold (the
/// extra cell with it) is [`held_samples`], no longer than the samples J takes to swing the
/// acceleration, A/(J·T_s): 20 on the Nomad 3, so five; 5·10⁻⁴ at J = 10⁹, where the five
/// samples and the cell cost the gear 5–7 ms a root (1.010–1.015× the reference; 1.003–1.004×
/// without them).
const HELD_SAMPLES: f64 = 5.0;

/// Samples either side of a cell over which its cap holds under acceleration `a_mm_s2` and
/// jerk `j_mm_s3` sampled every `ts_s` (see [`HELD_SAMPLES`]).
fn held_samples(a_mm_s2: f64, j_mm_s3: f64, ts_s: f64) -> f64 {
    HELD_SAMPLES.min(swing_samples(a_mm_s2, j_mm_s3, ts_s))
}

/// The samples of `ts_s` that jerk `j_mm_s3` takes to swing the acceleration from 0 to
/// `a_mm_s2`, A/(J·T_s): 20 on the Nomad 3, 5·10⁻⁴ at J = 10⁹ mm/s³.
pub(super) fn swing_samples(a_mm_s2: f64, j_mm_s3: f64, ts_s: f64) -> f64 {
    a_mm_s2 / (j_mm_s3 * ts_s)
}

/// Cells per block of [`CellCaps`]'s block minima: a brake step's stretch (up to 8 cells at F
/// on the Nomad 3) is mostly within one block or two.
const BLOCK: usize = 8;

/// Progress (mm, from 0 to `length_mm`) every `ts_s` from rest to rest under `cap_mm_s(s)`,
/// `f_mm_s`, and the shares `shares(s)` (acceleration, jerk; each in (0, 1]) of `a_mm_s2`
/// and `j_mm_s3` that the path's own acceleration and jerk may take at s.
///
/// # Errors
///
/// A profile longer than 10⁸ samples, or limits that are not positive and finite.
#[cfg(test)]
pub(crate) fn capped_progress_mm(
    length_mm: f64,
    f_mm_s: f64,
    a_mm_s2: f64,
    j_mm_s3: f64,
    ts_s: f64,
    cap_mm_s: &dyn Fn(f64) -> f64,
    shares: &dyn Fn(f64) -> [f64; 2],
) -> Result<Vec<f64>, OptimError> {
    Rounds::default()
        .capped_progress_mm(length_mm, f_mm_s, a_mm_s2, j_mm_s3, ts_s, cap_mm_s, shares)
}

/// Profiles planned round after round (the cap planner's re-planning), each under caps that
/// differ from the last round's in a few places: a step reads the cells from its samples'
/// to as far as its brakes reach, and a step that read no cell at or past the first one
/// whose cap or share changed makes the same sample, so the next round starts from the
/// last such step (to the bit the profile planned from the start). The cells' minima are
/// kept too, and refreshed from the first changed block on.
#[derive(Default)]
pub(crate) struct Rounds {
    last: Option<LastPlan>,
    /// Scratch of [`cell_values`]: the cells' caps before they are held either side.
    raw: Vec<f64>,
    /// The next round's cell values (the buffer the last round's values return to).
    values: Vec<Least>,
}

/// What a plan leaves the next round: its limits (as bits), its cells, its samples (three at
/// rest first), and after each step the brake that holds its sample and the last cell read
/// by any step up to it.
struct LastPlan {
    limits: [u64; 5],
    caps: CellCaps,
    s: Vec<f64>,
    brakes: Vec<Brake>,
    reads: Vec<usize>,
}

impl Rounds {
    /// [`capped_progress_mm`], re-using the last plan's samples up to the first step the
    /// changed caps or shares could change.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn capped_progress_mm(
        &mut self,
        length_mm: f64,
        f_mm_s: f64,
        a_mm_s2: f64,
        j_mm_s3: f64,
        ts_s: f64,
        cap_mm_s: &dyn Fn(f64) -> f64,
        shares: &dyn Fn(f64) -> [f64; 2],
    ) -> Result<Vec<f64>, OptimError> {
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if ![f_mm_s, a_mm_s2, j_mm_s3, ts_s].into_iter().all(positive) {
            return Err(OptimError::Settings(format!(
                "the profile needs positive finite limits and sampling time, got feed {f_mm_s} \
                 mm/s, acceleration {a_mm_s2} mm/s², jerk {j_mm_s3} mm/s³, sampling {ts_s} s"
            )));
        }
        if !(length_mm.is_finite() && length_mm > 0.0) {
            return Ok(vec![0.0]);
        }
        let last = self.last.take();
        let held = held_samples(a_mm_s2, j_mm_s3, ts_s);
        let limits = [length_mm, f_mm_s, a_mm_s2, j_mm_s3, ts_s].map(f64::to_bits);
        let ds = cell_values(
            (length_mm, f_mm_s, ts_s, held),
            cap_mm_s,
            shares,
            &mut self.raw,
            &mut self.values,
        );
        let (caps, resume) = self.cell_caps(last, ds, limits);
        // The longest the profile may take: every cell at its cap, plus the ramps.
        let slowest: f64 = caps
            .cells
            .values
            .iter()
            .map(|c| caps.ds / c.cap)
            .sum::<f64>()
            + 10.0;
        if slowest.is_nan() || slowest / ts_s > MAX_SAMPLES {
            return Err(OptimError::Settings(format!(
                "the profile would take {slowest:.0} s, more than {MAX_SAMPLES:.0} samples"
            )));
        }
        let mut planner = Planner {
            caps: &caps,
            length_mm,
            feed: PLAN_SHARE * f_mm_s,
            acc: PLAN_SHARE * a_mm_s2,
            jerk: PLAN_SHARE * j_mm_s3,
            ts: ts_s,
            s: vec![0.0; 3],
            brake: Brake {
                share: BRAKE_SHARES[0],
                target: 0.0,
                rest: BRAKE_SHARES[0],
            },
            brakes: Vec::new(),
            reads: Vec::new(),
            // The same products as `share * self.acc` and `share * self.jerk`.
            brake_limits: BRAKE_SHARES.map(|share| {
                BrakeLimits::new(
                    share * (PLAN_SHARE * a_mm_s2),
                    share * (PLAN_SHARE * j_mm_s3),
                )
            }),
            brake_steps: BRAKE_SHARES.map(|share| {
                brake_steps(
                    share,
                    PLAN_SHARE * f_mm_s,
                    PLAN_SHARE * a_mm_s2,
                    PLAN_SHARE * j_mm_s3,
                    ts_s,
                )
            }),
        };
        if let Some((changed, kept)) = resume {
            planner.resume(kept, changed);
        }
        // A step too small to matter even to the jerk limit is snapped to L at rest.
        let snap = (1e-9 * length_mm).min(0.01 * j_mm_s3 * ts_s.powi(3));
        let max_samples = (2.0 * slowest / ts_s) as usize + 16;
        loop {
            let n = planner.s.len();
            let last = planner.s[n - 1];
            let at_rest = last == planner.s[n - 2] && last == planner.s[n - 3];
            if at_rest && length_mm - last <= snap {
                break;
            }
            if planner.s.len() > max_samples {
                return Err(OptimError::Settings(format!(
                    "the profile makes no progress at {last:.6} mm of {length_mm:.6} mm"
                )));
            }
            planner.step();
        }
        let mut out = planner.s[2..].to_vec();
        if let Some(l) = out.last_mut() {
            *l = length_mm;
        }
        let Planner {
            s, brakes, reads, ..
        } = planner;
        self.last = Some(LastPlan {
            limits,
            caps,
            s,
            brakes,
            reads,
        });
        Ok(out)
    }

    /// The cells of this round's values (in `self.values`, of width `ds` mm): the last plan's
    /// cells refreshed from the first cell that differs, where the grid is the same, and
    /// with the first difference and the last plan's steps where the limits are too.
    fn cell_caps(
        &mut self,
        last: Option<LastPlan>,
        ds: f64,
        limits: [u64; 5],
    ) -> (CellCaps, Option<(usize, Steps)>) {
        match last {
            Some(LastPlan {
                limits: last_limits,
                mut caps,
                s,
                brakes,
                reads,
            }) if caps.ds.to_bits() == ds.to_bits()
                && caps.cells.values.len() == self.values.len() =>
            {
                let changed = first_difference(&caps.cells.values, &self.values);
                std::mem::swap(&mut caps.cells.values, &mut self.values);
                caps.cells.refresh(changed);
                caps.read.set(0);
                let resume = (last_limits == limits).then_some((changed, (s, brakes, reads)));
                (caps, resume)
            }
            _ => {
                let caps = CellCaps {
                    ds,
                    cells: Cells::new(std::mem::take(&mut self.values)),
                    read: std::cell::Cell::new(0),
                };
                (caps, None)
            }
        }
    }
}

/// A plan's samples (three at rest first), and after each step the brake that holds its
/// sample and the last cell read by any step up to it.
type Steps = (Vec<f64>, Vec<Brake>, Vec<usize>);

/// Shares of the limits of the brakes tried, in order (the yardstick's, and down to the
/// least share a cell allows, so that some brake always fits the shares): in a curve the
/// full tangential brake adds to the normal terms on an axis, a softer one may not.
const BRAKE_SHARES: [f64; 5] = [1.0, 0.5, 0.25, 0.1, MIN_SHARE];

/// A cell's cap (mm/s) and the shares of A and J the path may take there, or the least of
/// each over a stretch of cells.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Least {
    cap: f64,
    acc: f64,
    jerk: f64,
}

impl Least {
    /// The least of an empty stretch.
    const NONE: Least = Least {
        cap: f64::INFINITY,
        acc: f64::INFINITY,
        jerk: f64::INFINITY,
    };

    /// Each value's least of `self`'s and `other`'s. A plain comparison: the values hold no
    /// NaN, and `f64::min`'s NaN handling costs more than the comparison on the planner's
    /// hottest path.
    #[inline]
    fn min(self, other: Least) -> Least {
        let least = |x: f64, y: f64| if y < x { y } else { x };
        Least {
            cap: least(self.cap, other.cap),
            acc: least(self.acc, other.acc),
            jerk: least(self.jerk, other.jerk),
        }
    }

    /// Whether the two hold the same values, bit for bit.
    fn same_bits(&self, other: &Least) -> bool {
        self.cap.to_bits() == other.cap.to_bits()
            && self.acc.to_bits() == other.acc.to_bits()
            && self.jerk.to_bits() == other.jerk.to_bits()
    }
}

/// Values per grid cell, for the least values over a stretch in constant time: the minima
/// from each cell to the end of its block of [`BLOCK`] cells and from its block's start to
/// it, and a sparse table of the blocks' minima (level l: the least of 2^l blocks). The cap
/// and the two shares are kept together, since the planner reads them over the same
/// stretches.
struct Cells {
    values: Vec<Least>,
    to_end: Vec<Least>,
    from_start: Vec<Least>,
    blocks: Vec<Vec<Least>>,
}

impl Cells {
    fn new(values: Vec<Least>) -> Cells {
        let mut cells = Cells {
            values,
            to_end: Vec::new(),
            from_start: Vec::new(),
            blocks: Vec::new(),
        };
        cells.refresh(0);
        cells
    }

    /// Brings the minima up to date with `values`, which differ from the ones they were
    /// taken of from cell `from` on (or in their number): only the blocks from `from`'s on,
    /// and the block minima that reach them, are taken again (the least of the same values,
    /// so the same bits as taken afresh).
    fn refresh(&mut self, from: usize) {
        let m = self.values.len();
        let n_blocks = m.div_ceil(BLOCK);
        let same_size =
            self.to_end.len() == m && self.blocks.first().map(Vec::len) == Some(n_blocks);
        let b0 = if same_size { from / BLOCK } else { 0 };
        if !same_size {
            self.to_end = vec![Least::NONE; m];
            self.from_start = vec![Least::NONE; m];
            self.blocks = vec![vec![Least::NONE; n_blocks]];
            while 1 << self.blocks.len() <= n_blocks {
                let len = self.blocks[self.blocks.len() - 1].len();
                let half = 1 << (self.blocks.len() - 1);
                self.blocks
                    .push(vec![Least::NONE; len.saturating_sub(half)]);
            }
        }
        if b0 >= n_blocks {
            return;
        }
        let at = b0 * BLOCK;
        let chunks = self.values[at..].chunks(BLOCK);
        let to_end = self.to_end[at..].chunks_mut(BLOCK);
        let from_start = self.from_start[at..].chunks_mut(BLOCK);
        for (((v, e), f), b) in chunks
            .zip(to_end)
            .zip(from_start)
            .zip(&mut self.blocks[0][b0..])
        {
            let n = v.len();
            e[n - 1] = v[n - 1];
            for i in (0..n - 1).rev() {
                e[i] = v[i].min(e[i + 1]);
            }
            f[0] = v[0];
            for i in 1..n {
                f[i] = v[i].min(f[i - 1]);
            }
            *b = v.iter().copied().fold(Least::NONE, Least::min);
        }
        // Level l's entry i is the least of level l − 1's i and i + 2^(l−1): it changed where
        // either did.
        let mut start = b0;
        for level in 1..self.blocks.len() {
            let half = 1 << (level - 1);
            start = start.saturating_sub(half);
            let (lower, upper) = self.blocks.split_at_mut(level);
            let prev = &lower[level - 1];
            for (i, x) in upper[0].iter_mut().enumerate().skip(start) {
                *x = prev[i].min(prev[i + half]);
            }
        }
    }

    /// The least values of cells `i..=k`.
    #[inline]
    fn least(&self, i: usize, k: usize) -> Least {
        let (bi, bk) = (i / BLOCK, k / BLOCK);
        if i == k {
            return self.values[i];
        }
        if bi == bk {
            return self.values[i..=k]
                .iter()
                .fold(Least::NONE, |m, &x| m.min(x));
        }
        let mut m = self.to_end[i].min(self.from_start[k]);
        if bk > bi + 1 {
            let (lo, hi) = (bi + 1, bk - 1);
            let level = (usize::BITS - 1 - (hi - lo + 1).leading_zeros()) as usize;
            let t = &self.blocks[level];
            m = m.min(t[lo]).min(t[hi + 1 - (1 << level)]);
        }
        m
    }
}

/// The cap of each grid cell (mm/s, within [1 % of F, F]) and the shares of A and J the
/// path's acceleration and jerk may take there.
struct CellCaps {
    ds: f64,
    cells: Cells,
    /// The last cell read so far (see [`Rounds`]).
    read: std::cell::Cell<usize>,
}

/// The cap of each grid cell of a pass of `length_mm` (mm/s, within [1 % of F, F]), held
/// over `held` samples either side under feed `f` sampled every `ts`, and the shares of A
/// and J the path's acceleration and jerk may take there, written into `values` (`raw`:
/// scratch); returns the cells' width (mm).
fn cell_values(
    (length_mm, f, ts, held): (f64, f64, f64, f64),
    cap_mm_s: &dyn Fn(f64) -> f64,
    shares: &dyn Fn(f64) -> [f64; 2],
    raw: &mut Vec<f64>,
    values: &mut Vec<Least>,
) -> f64 {
    let m = (length_mm / GRID_MM).ceil().clamp(1.0, 1e7) as usize;
    let ds = length_mm / m as f64;
    // A cell's cap: the least at its start and its middle (a piecewise-constant cap that
    // changes within the cell counts on both sides).
    raw.clear();
    raw.extend((0..m).map(|i| {
        let c = cap_mm_s(i as f64 * ds).min(cap_mm_s((i as f64 + 0.5) * ds));
        // Written so that NaN takes the least cap.
        if c >= LEAST_CAP_SHARE * f {
            c.min(f)
        } else {
            LEAST_CAP_SHARE * f
        }
    }));
    values.clear();
    values.extend(raw.iter().enumerate().map(|(i, &cap)| {
        let [a, j] = shares((i as f64 + 0.5) * ds);
        // Written so that NaN takes the least share.
        let clean = |x: f64| if x > MIN_SHARE { x.min(1.0) } else { MIN_SHARE };
        Least {
            cap,
            acc: clean(a),
            jerk: clean(j),
        }
    }));
    // Each cap holds over `held` samples at it either side, and a cell more at the full
    // hold (see `HELD_SAMPLES`): the cell scales with the hold, so that at a high J the
    // cap reaches the one cell either side its stencils need.
    for (i, &c) in raw.iter().enumerate().filter(|p| *p.1 < f) {
        let reach = (held * (c * ts / ds + 1.0 / HELD_SAMPLES)).ceil() as usize;
        let (lo, hi) = (i.saturating_sub(reach), (i + reach).min(m - 1));
        for x in &mut values[lo..=hi] {
            x.cap = x.cap.min(c);
        }
    }
    ds
}

/// The first cell whose cap or shares differ between `a` and `b` (bit for bit), or the
/// number of cells.
fn first_difference(a: &[Least], b: &[Least]) -> usize {
    a.iter()
        .zip(b)
        .position(|(x, y)| !x.same_bits(y))
        .unwrap_or(a.len().min(b.len()))
}

impl CellCaps {
    /// Notes that cell `k` was read.
    fn note(&self, k: usize) {
        if k > self.read.get() {
            self.read.set(k);
        }
    }

    fn cell(&self, s: f64) -> usize {
        // `as` truncates toward 0 and takes NaN to 0: the floor of the non-negative
        // quotients, without a call to the software `floor`. Through i64, whose conversion is
        // one instruction and two selects where usize's takes a dozen (x86-64 has no
        // unsigned one), with the negatives taken to 0 after: the cell `as usize` gives.
        let q = (s / self.ds) as i64;
        usize::try_from(q.max(0))
            .unwrap_or(usize::MAX)
            .min(self.cells.values.len() - 1)
    }

    /// The first of cells `i..=k` whose cap is at most `v` (mm/s), if any (read through to it,
    /// and noted).
    fn first_at_most(&self, i: usize, k: usize, v: f64) -> Option<usize> {
        let cells = &self.cells;
        let mut j = i;
        while j <= k {
            // The rest of a block within the stretch is skipped at once when its least cap is
            // over `v`.
            let block_end = (j / BLOCK + 1) * BLOCK - 1;
            if block_end <= k && cells.to_end[j].cap > v {
                j = block_end + 1;
                continue;
            }
            if cells.values[j].cap <= v {
                self.note(j);
                return Some(j);
            }
            j += 1;
        }
        self.note(k);
        None
    }

    /// The least cap and shares of cells `i..=k`: every read of a cap or a share goes
    /// through here, which notes the cell (see [`Rounds`]).
    #[inline]
    fn least(&self, i: usize, k: usize) -> Least {
        self.note(k);
        self.cells.least(i, k)
    }
}

/// Bisection steps of the brake's landing jerk.
const LANDING_BISECTIONS: usize = 48;

/// The discrete brake's jerk at feed `v` and acceleration `a` under `ab` and `jb` (the
/// yardstick's brake): the largest deceleration (jerk −jb, down to −ab) after which ramping
/// the acceleration back to 0 at jb still ends at a feed ≥ 0; else the jerk for which that
/// ramp lands at feed 0, by [`LANDING_BISECTIONS`] halvings of [−jb…, …jb]; `None` if none
/// does.
///
/// The ramp's end feed rises with the jerk (piecewise linear and continuous in the
/// acceleration it starts from), so every halving whose midpoint lies beyond a bracket
/// around the landing, found in closed form ([`landing_acc`]) and confirmed by evaluating
/// the end feed at its two ends, has a known outcome: only the halvings inside the bracket
/// evaluate, and the answer is the bisection's to the bit. Where the bracket is not
/// confirmed, every halving evaluates.
#[inline]
fn brake_jerk(v: f64, a: f64, ab: f64, jb: f64, ts: f64) -> Option<f64> {
    landing_jerk(v, a, ab, jb, ts, true)
}

/// [`brake_jerk`], with the closed-form bracket (`bracketed`) or with every halving
/// evaluated (the plain bisection its answer must equal).
#[inline]
fn landing_jerk(v: f64, a: f64, ab: f64, jb: f64, ts: f64, bracketed: bool) -> Option<f64> {
    let (j_lo, j_hi) = jerk_range(a, ab, jb, ts);
    let a1 = a + ts * j_lo;
    if ramp_lands(v + ts * a1, a1, jb, ts) {
        return Some(j_lo);
    }
    landing_between(v, a, jb, ts, (j_lo, j_hi), bracketed)
}

/// Whether the ramp of [`ramp_end_feed`] ends at a feed ≥ 0, without counting the ramp's
/// samples where the feed `v` clears what any ramp from `a` loses: with x = −a/(jb·T_s) and
/// n = ⌈x⌉ samples, the loss T_s²·jb·(n − 1)(x − n/2) is at most a²/(2jb) (the ramp's
/// continuous loss), so a feed over it by 10⁻⁹ of the two, a million times the rounding of
/// the end feed, ends at a positive feed (the same answer as the end feed's sign; a brake's
/// steps that decelerate hardest, most of them, take only this test).
#[inline]
fn ramp_lands(v: f64, a: f64, jb: f64, ts: f64) -> bool {
    let loss = 0.5 * a * a / jb;
    // Written so that NaN and infinities take the end feed.
    let clear = a < 0.0 && jb > 0.0 && v - loss > 1e-9 * (v + loss);
    clear || ramp_end_feed(v, a, jb, ts) >= 0.0
}

/// [`landing_jerk`] where the hardest deceleration `j_lo` does not land: the bisection
/// between it and `j_hi`. Kept out of line, so that the brake's steps that decelerate
/// hardest (most of them) take only the test above, without this one's frame.
#[inline(never)]
fn landing_between(
    v: f64,
    a: f64,
    jb: f64,
    ts: f64,
    (j_lo, j_hi): (f64, f64),
    bracketed: bool,
) -> Option<f64> {
    let lands = |j: f64| {
        let a1 = a + ts * j;
        ramp_end_feed(v + ts * a1, a1, jb, ts)
    };
    if lands(j_hi) < 0.0 {
        return None;
    }
    let closed_form = if bracketed {
        landing_acc(v, ts * jb, ts)
    } else {
        None
    };
    let bracket = closed_form.and_then(|a1| {
        let j = (a1 - a) / ts;
        // Far wider than the rounding of the closed form and of the end feed, far narrower
        // than the span (an unconfirmed bracket evaluates every halving).
        let eps = (j_hi - j_lo) * LANDING_BRACKET + 1e-14 * (a.abs() + a1.abs()) / ts;
        let (lo, hi) = (j - eps, j + eps);
        (lands(hi) >= 0.0 && lands(lo) < 0.0).then_some((lo, hi))
    });
    let (mut good, mut bad) = (j_hi, j_lo);
    let mut halvings = 0;
    if let Some((lo, hi)) = bracket {
        // Up to the first midpoint inside the bracket the outcomes are known, and as good as
        // random: taken by selects, not branches.
        while halvings < LANDING_BISECTIONS {
            let mid = 0.5 * (good + bad);
            if mid > lo && mid < hi {
                break;
            }
            let ok = mid >= hi;
            good = if ok { mid } else { good };
            bad = if ok { bad } else { mid };
            halvings += 1;
        }
    }
    for _ in halvings..LANDING_BISECTIONS {
        let mid = 0.5 * (good + bad);
        let ok = match bracket {
            Some((lo, _)) if mid <= lo => false,
            Some((_, hi)) if mid >= hi => true,
            _ => lands(mid) >= 0.0,
        };
        if ok {
            good = mid;
        } else {
            bad = mid;
        }
    }
    Some(good)
}

/// 2⁵², from which on every f64 is an integer.
const TWO_52: f64 = (1u64 << 46) as f64;

/// Half-width of [`brake_jerk`]'s bracket as a share of the jerks' span: 2⁻⁴⁶, so that a few
/// of the 48 halvings evaluate (with the rounding term, 1e-14 of the accelerations, still
/// some 100 times the ulps the closed form and the end feed round by: the 300,000 seeded
/// states of the unit test agree to the bit down to 2⁻⁵² and 1e-16; 2⁻⁴⁰ and 1e-12 before).
const LANDING_BRACKET: f64 = 1.0 / (1u64 << 46) as f64;

/// The brake's least and greatest jerk from acceleration `a`: the one that takes it to −ab
/// and the one that takes it to 0, within ±jb.
fn jerk_range(a: f64, ab: f64, jb: f64, ts: f64) -> (f64, f64) {
    // `f64::clamp`'s result, NaN included, without its check that the bounds are in order
    // (a call and a panic path on every brake step).
    let within = |j: f64| {
        if j < -jb {
            -jb
        } else if j > jb {
            jb
        } else {
            j
        }
    };
    (within((-ab - a) / ts), within(-a / ts))
}

/// Whether [`brake_jerk`] finds a jerk (without finding it).
fn brake_lands(v: f64, a: f64, ab: f64, jb: f64, ts: f64) -> bool {
    let lands = |j: f64| {
        let a1 = a + ts * j;
        ramp_lands(v + ts * a1, a1, jb, ts)
    };
    let (j_lo, j_hi) = jerk_range(a, ab, jb, ts);
    lands(j_lo) || lands(j_hi)
}

/// The acceleration a₁ < 0 from which the ramp of [`ramp_end_feed`] (steps of `d` mm/s² per
/// sample) from feed v + T_s·a₁ ends at feed 0: with n = ⌈−a₁/d⌉ samples that end feed is
/// v + T_s·(n·a₁ + d·n(n−1)/2), so a₁ = −v/(T_s·n) − d(n−1)/2 for the n whose interval
/// −n·d ≤ a₁ < −(n−1)·d holds it, starting from the continuous ramp's n (v = a₁²·T_s/(2d)).
/// `None` for a feed that is not positive.
fn landing_acc(v: f64, d: f64, ts: f64) -> Option<f64> {
    if !(v > 0.0 && d > 0.0) {
        return None;
    }
    let mut n = ((2.0 * v * d / ts).sqrt() / d).ceil().max(1.0);
    for _ in 0..8 {
        let a1 = -v / (ts * n) - d * (n - 1.0) / 2.0;
        if n > 1.0 && a1 >= -(n - 1.0) * d {
            n -= 1.0;
        } else if a1 < -n * d {
            n += 1.0;
        } else {
            return Some(a1);
        }
    }
    None
}

/// The feed at which ramping acceleration `a` (< 0) up to 0 by `jb`·T_s per sample from feed
/// `v` ends (`v` for a ≥ 0): n = ⌈−a/(jb·T_s)⌉ samples, the accelerations a + i·jb·T_s
/// before the last (which is 0).
fn ramp_end_feed(v: f64, a: f64, jb: f64, ts: f64) -> f64 {
    if a >= 0.0 {
        return v;
    }
    let d = ts * jb;
    let n = ceil_positive(-a / d).max(1.0);
    v + ts * ((n - 1.0) * a + d * (n - 1.0) * n / 2.0)
}

/// `x.ceil()`, without a call to the software `ceil` for the planner's ramp counts: in
/// [0, 2⁵²) the truncation is exact.
fn ceil_positive(x: f64) -> f64 {
    if (0.0..TWO_52).contains(&x) {
        let t = x as i64 as f64;
        if t < x { t + 1.0 } else { t }
    } else {
        x.ceil()
    }
}

/// Four consecutive samples (mm), their cells, and the least cap and shares over each of
/// the three steps between them (`steps[i]`: cells `cells[i]..=cells[i + 1]`), so that a
/// window moved on by a sample reads only its new step's cells.
#[derive(Clone, Copy)]
struct Window {
    s: [f64; 4],
    cells: [usize; 4],
    steps: [Least; 3],
}

impl Window {
    /// The window moved on to the sample `next` (mm) in cell `cell`.
    #[inline]
    fn push(&mut self, next: f64, cell: usize, caps: &CellCaps) {
        // Element by element: `rotate_left`, once not inlined, went through the general
        // slice rotation (5 % of the planner's instructions).
        let [_, s1, s2, s3] = self.s;
        let [_, c1, c2, c3] = self.cells;
        let [_, t1, t2] = self.steps;
        self.s = [s1, s2, s3, next];
        self.cells = [c1, c2, c3, cell];
        self.steps = [t1, t2, caps.least(c3, cell)];
    }
}

/// A cell ahead of a brake whose cap is under the brake's feed, found where
/// [`Planner::settled`] last looked the stretch up: while the feed stays over that cap, the
/// brake's sample has not passed the cell and its reach still gets to it, the stretch ahead
/// holds a cap under the feed and the brake has not settled, without the cell of the reach's
/// end or the look-up (of the 710,000 tests of a brake's settling on the tensile's pass 2,
/// 460,000 found a cap under the feed ahead, most of them the one the step before found).
#[derive(Debug, Clone, Copy)]
struct Wall {
    cell: usize,
    /// The cell's cap, mm/s.
    cap: f64,
    /// Arc length (mm) from which the cell of any point is at least `cell`.
    from_mm: f64,
}

/// What a sample breaks: a cap (or L), or a cell's share of A or J.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Over {
    Cap,
    Share,
}

/// The least share of A or J a cell allows the path.
const MIN_SHARE: f64 = 0.05;

/// A brake: the share of A and J it takes, and the feed it levels at (mm/s) before it brakes
/// to rest (0: straight to rest).
///
/// A brake to rest alone would let the greedy profile run into a low cap as late as a stop
/// before it allows: from there only a stop holds, so it stops at the cap and starts again
/// (about 15 ms at a 1 mm/s cap; at the gear's tooth roots, at the real J, the stop came
/// 12 µm before the corner and took 17 ms of the 33 ms a root lost against the reference).
/// A brake that levels at the least cap it reaches admits the states from which the feed can
/// settle on the cap, and the greedy step then arrives on it at zero acceleration.
///
/// Only caps under [`LEVEL_BELOW_SHARE`] of F are levelled at (the sampled caps of sharp
/// corners and blends): levelling at every cap also let the profile brake at the full A into
/// the model's caps, where the twin's contour error grows with the acceleration, which the
/// learned models do not see (the campaigns' optimized passes ran slower and over their
/// error limit). Above it, a brake goes to rest as before.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Brake {
    share: f64,
    target: f64,
    /// The share of the brake to rest after the levelling.
    rest: f64,
}

/// Caps a brake levels at are under this share of F (the caps found by sampling the
/// reference, `caps::SIM_SHARE`).
const LEVEL_BELOW_SHARE: f64 = super::caps::SIM_SHARE;

/// Rounds of [`Planner::brake_for`]'s search for the least cap a levelling brake meets.
const TARGET_ROUNDS: usize = 4;

/// The planner's state: the progress samples so far (three at rest before the first), and
/// the brake that holds the last one.
struct Planner<'a> {
    caps: &'a CellCaps,
    length_mm: f64,
    /// Feed, acceleration and jerk planned to (the limits' [`PLAN_SHARE`]).
    feed: f64,
    acc: f64,
    jerk: f64,
    ts: f64,
    s: Vec<f64>,
    brake: Brake,
    /// After each step, the brake that holds its sample and the last cell read so far.
    brakes: Vec<Brake>,
    reads: Vec<usize>,
    /// The limits of the brake at each of [`BRAKE_SHARES`] (`share` × `acc` and `jerk`).
    brake_limits: [BrakeLimits; BRAKE_SHARES.len()],
    /// The most steps a brake at each of [`BRAKE_SHARES`] is followed ([`brake_steps`]).
    brake_steps: [usize; BRAKE_SHARES.len()],
}

/// The most steps [`Planner::brake_holds`] follows a brake at `share` of `acc` (mm/s²) and
/// `jerk` (mm/s³) under feed `feed` (mm/s) sampled every `ts` (s): four times its continuous
/// brake from the feed, plus the acceleration's swing, plus 16.
fn brake_steps(share: f64, feed: f64, acc: f64, jerk: f64, ts: f64) -> usize {
    (4.0 * (feed / (share * acc) + acc / jerk) / ts) as usize + 16
}

impl Planner<'_> {
    /// The limits of the brake at `share` of `acc` and `jerk`.
    #[inline]
    fn brake_limits(&self, share: f64) -> BrakeLimits {
        match BRAKE_SHARES.iter().position(|&s| s == share) {
            Some(i) => self.brake_limits[i],
            None => BrakeLimits::new(share * self.acc, share * self.jerk),
        }
    }

    /// The limits of the brake at `share` and the most steps [`Planner::brake_holds`] follows
    /// it (four times its continuous brake from F, plus the acceleration's swing, plus 16).
    #[inline]
    fn brake_bounds(&self, share: f64) -> (BrakeLimits, usize) {
        match BRAKE_SHARES.iter().position(|&s| s == share) {
            Some(i) => (self.brake_limits[i], self.brake_steps[i]),
            None => (
                BrakeLimits::new(share * self.acc, share * self.jerk),
                brake_steps(share, self.feed, self.acc, self.jerk, self.ts),
            ),
        }
    }

    /// Feed and acceleration at the last of `s2`, `s1`, `s0` (in order of time).
    fn state(&self, s2: f64, s1: f64, s0: f64) -> (f64, f64) {
        let v = (s0 - s1) / self.ts;
        (v, (v - (s1 - s2) / self.ts) / self.ts)
    }

    /// The last three samples and candidate `c`.
    fn window(&self, c: f64) -> Window {
        let n = self.s.len();
        let s = [self.s[n - 3], self.s[n - 2], self.s[n - 1], c];
        let cells = s.map(|x| self.caps.cell(x));
        let step = |i: usize| self.caps.least(cells[i], cells[i + 1]);
        Window {
            s,
            cells,
            steps: [step(0), step(1), step(2)],
        }
    }

    /// What the sample `w.s[3]` after `w.s[0..3]` breaks first, if anything: the caps of the
    /// cells its step crosses, the cells' shares of A and J over the cells its acceleration
    /// and jerk stencils reach. `(v_prev, a_prev)` is the state at `w.s[2]` (from `w.s[0..3]`,
    /// [`Planner::state`]); also returns the state at `w.s[3]`, the next window's (the same
    /// bits as `state` takes of `w.s[1..4]`: its feed is the one a window later).
    #[inline]
    fn over(&self, w: &Window, (v_prev, a_prev): (f64, f64)) -> (Option<Over>, (f64, f64)) {
        let v = (w.s[3] - w.s[2]) / self.ts;
        let a1 = (v - v_prev) / self.ts;
        let [s0, s1, s2] = w.steps;
        if v > s2.cap {
            return (Some(Over::Cap), (v, a1));
        }
        let j = (a1 - a_prev) / self.ts;
        // The acceleration's share over the cells its stencil reaches, then the jerk's.
        // Written so that NaN breaks them.
        let sa = s1.min(s2).acc;
        let acc_ok = a1.abs() <= sa * self.acc * (1.0 + 1e-9);
        if !acc_ok {
            return (Some(Over::Share), (v, a1));
        }
        let sj = s0.min(s1).min(s2).jerk;
        let jerk_ok = j.abs() <= sj * self.jerk * (1.0 + 1e-9);
        ((!jerk_ok).then_some(Over::Share), (v, a1))
    }

    /// The brake that holds candidate `c`: `c` within the caps and shares, and the brake from
    /// it keeping every sample within them and stopping by L.
    fn viable(&self, c: f64) -> Option<Brake> {
        if c.is_nan() || c > self.length_mm {
            return None;
        }
        let w = self.window(c);
        let (over, (v, a)) = self.over(&w, self.state(w.s[0], w.s[1], w.s[2]));
        if over.is_some() {
            return None;
        }
        // A softer brake slows later: where a harder one meets a cap or L, so does it.
        for share in BRAKE_SHARES {
            let brake = self.brake_for(c, v, a, share);
            match self.brake_holds(w, brake, (v, a)) {
                Ok(brake) => return Some(brake),
                Err(Over::Cap) => return None,
                Err(Over::Share) => {}
            }
        }
        None
    }

    /// The distance (mm) a brake under `limits` from feed `v` and acceleration `a` still covers
    /// when it levels at `target` and then brakes to rest (the continuous brakes', which
    /// overstate it, and four samples at `v` for the sampling).
    #[inline]
    fn reach(&self, v: f64, a: f64, target: f64, limits: &BrakeLimits) -> f64 {
        let to_rest = limits.distance_mm(target.min(v), 0.0);
        let level = if v > target {
            limits.distance_from_mm(v, a, target)
        } else {
            0.0
        };
        level + to_rest + 4.0 * self.ts * v
    }

    /// The levelling brake at `share` from feed `v` and acceleration `a` at `s`: it levels at
    /// the least cap it reaches (0 where it reaches L), searched from its reach to rest.
    fn brake_for(&self, s: f64, v: f64, a: f64, share: f64) -> Brake {
        let limits = self.brake_limits(share);
        let mut target = v;
        for _ in 0..TARGET_ROUNDS {
            let end = s + self.reach(v, a, target, &limits);
            let least = if end > self.length_mm {
                0.0
            } else {
                self.caps.least(self.caps.cell(s), self.caps.cell(end)).cap
            };
            if least >= target {
                break;
            }
            target = least;
        }
        let levels = target < v && target < LEVEL_BELOW_SHARE * self.feed;
        Brake {
            share,
            target: if levels { target } else { 0.0 },
            rest: share,
        }
    }

    /// What the brake from the state of the samples `w` breaks first (a cap or L, or a
    /// cell's share), or the brake (with the share it brakes to rest at) when it keeps every
    /// sample within them and stops by L. `state`: the state of `w.s[1..4]` ([`Planner::state`]).
    fn brake_holds(&self, mut w: Window, brake: Brake, state: (f64, f64)) -> Result<Brake, Over> {
        let share = brake.share;
        let (mut v, mut a) = state;
        // The state of the samples at the window's last (the brake's own `v` and `a` are
        // the ones it plans to, which their rounding may miss).
        let mut last = state;
        let mut steps = 0;
        let mut wall = None;
        let (limits, max_steps) = self.brake_bounds(share);
        while !(a == 0.0 && v == 0.0) {
            // Levelled: the brake to rest from here may take a softer share than the
            // levelling did (a curve after a curvature step leaves the tangent less).
            if !self.levelling(v, brake) && brake.target > 0.0 {
                for rest in BRAKE_SHARES {
                    let to_rest = Brake {
                        share: rest,
                        target: 0.0,
                        rest,
                    };
                    match self.brake_holds(w, to_rest, last) {
                        Ok(_) => return Ok(Brake { rest, ..brake }),
                        Err(Over::Cap) => return Err(Over::Cap),
                        Err(Over::Share) => {}
                    }
                }
                return Err(Over::Share);
            }
            // Decelerating and under every cap and within every share it can still reach,
            // and landing from here (so from each of its states): the rest of the brake
            // only slows.
            if a <= 0.0
                && self.settled(&w, (v, a), (brake, &limits), &mut wall)
                && self.lands(v, a, brake)
            {
                return Ok(brake);
            }
            let Some((next_v, next_a)) = self.brake_step(v, a, brake) else {
                return Err(Over::Share);
            };
            steps += 1;
            (v, a) = (next_v, next_a);
            let next = w.s[3] + self.ts * v;
            w.push(next, self.caps.cell(next), self.caps);
            if steps > max_steps || next > self.length_mm {
                return Err(Over::Cap);
            }
            let (over, next_state) = self.over(&w, last);
            if let Some(over) = over {
                return Err(over);
            }
            last = next_state;
        }
        Ok(brake)
    }

    /// Whether a decelerating `brake` (under `limits`, its share's) from feed `v` and
    /// acceleration `a` (at the last of `w`) is under every cap and within every share within
    /// the distance it still covers ([`Planner::reach`]). Cheapest test first.
    fn settled(
        &self,
        w: &Window,
        (v, a): (f64, f64),
        (brake, limits): (Brake, &BrakeLimits),
        wall: &mut Option<Wall>,
    ) -> bool {
        let share = brake.share;
        let reach = self.reach(v, 0.0, brake.target, limits);
        // Written so that NaN fails them.
        let far = w.s[3] + reach;
        let within_l = far <= self.length_mm;
        if !within_l {
            return false;
        }
        if let Some(x) = wall
            && v > x.cap
            && w.cells[3] <= x.cell
            && far >= x.from_mm
        {
            return false;
        }
        let end = self.caps.cell(far);
        let ahead = self.caps.least(w.cells[3], end);
        let under = v <= ahead.cap;
        if !under {
            *wall = self.wall(w.cells[3], end, v);
            return false;
        }
        // The shares from the oldest sample the next stencils still reach.
        let [s0, s1, s2] = w.steps;
        let reach = s0.min(s1).min(s2).min(ahead);
        reach.acc * self.acc >= (share * self.acc).max(a.abs()) && reach.jerk >= share
    }

    /// The first cell of `i..=k` whose cap is under `v` (mm/s), as a [`Wall`].
    fn wall(&self, i: usize, k: usize, v: f64) -> Option<Wall> {
        let cell = self.caps.first_at_most(i, k, v.next_down())?;
        Some(Wall {
            cell,
            cap: self.caps.cells.values[cell].cap,
            // From here on the quotient by the cell width is at least `cell`.
            from_mm: cell as f64 * self.caps.ds * (1.0 + 1e-12),
        })
    }

    /// The feed a brake at feed `v` lands on (its target while it levels, else 0) and the
    /// share of A and J it takes there.
    fn landing(&self, v: f64, brake: Brake) -> (f64, f64) {
        if self.levelling(v, brake) {
            (brake.target, brake.share)
        } else {
            (0.0, brake.rest)
        }
    }

    /// Whether [`Planner::brake_step`] finds a step (without finding it).
    fn lands(&self, v: f64, a: f64, brake: Brake) -> bool {
        let (level, share) = self.landing(v, brake);
        let (ab, jb) = (share * self.acc, share * self.jerk);
        let u = v - level;
        brake_lands(u, a, ab, jb, self.ts) || brake_lands(u + 1e-9 * self.feed, a, ab, jb, self.ts)
    }

    /// Whether `brake` at feed `v` is still levelling (above its target by more than the
    /// landing's rounding).
    fn levelling(&self, v: f64, brake: Brake) -> bool {
        brake.target > 0.0 && v > brake.target + 1e-9 * self.feed
    }

    /// Feed and acceleration one step after feed `v` and acceleration `a` on `brake`; `None`
    /// when no jerk within its share lands it. Above its target (by more than the landing's
    /// rounding) it levels there, then it brakes to rest: its jerk is a function of the state.
    fn brake_step(&self, v: f64, a: f64, brake: Brake) -> Option<(f64, f64)> {
        let (level, share) = self.landing(v, brake);
        let (ab, jb) = (share * self.acc, share * self.jerk);
        // The landing is found to the last bit; a state read back from rounded samples may
        // miss it by that, which a nanometre per second absorbs.
        let j = brake_jerk(v - level, a, ab, jb, self.ts)
            .or_else(|| brake_jerk(v - level + 1e-9 * self.feed, a, ab, jb, self.ts))?;
        let a = a + self.ts * j;
        let v = (v + self.ts * a).max(0.0);
        let rest = a == 0.0 && v <= 1e-12 * self.feed;
        Some((if rest { 0.0 } else { v }, a))
    }

    /// Starts from the last plan's samples, up to the last step that read no cell at or past
    /// `changed` (the first cell whose cap or share differs).
    fn resume(&mut self, (mut s, mut brakes, mut reads): Steps, changed: usize) {
        let kept = reads.partition_point(|&r| r < changed);
        s.truncate(3 + kept);
        brakes.truncate(kept);
        reads.truncate(kept);
        if let (Some(&b), Some(&r)) = (brakes.last(), reads.last()) {
            self.brake = b;
            self.caps.read.set(r);
        }
        (self.s, self.brakes, self.reads) = (s, brakes, reads);
    }

    /// One step, recorded for the next round.
    fn step(&mut self) {
        self.advance();
        self.brakes.push(self.brake);
        self.reads.push(self.caps.read.get());
    }

    /// One step: the largest viable next sample, or the brake's.
    fn advance(&mut self) {
        let n = self.s.len();
        let (a0, b0, c0) = (self.s[n - 3], self.s[n - 2], self.s[n - 1]);
        let (v, a) = self.state(a0, b0, c0);
        // The largest step the limits allow (the shares are checked on the candidates).
        let acc = (a + self.ts * self.jerk).min(self.acc);
        let feed = (v + self.ts * acc).min(self.feed);
        let hi = (c0 + self.ts * feed).min(self.length_mm);
        // The fallback: the next sample of the brake that holds the last one (at rest:
        // stay). Where the state read back from the samples misses its landing by their
        // rounding, the jerk that ends the deceleration soonest stands in.
        let next = |brake: Brake| {
            let (v1, _) = self.brake_step(v, a, brake).unwrap_or_else(|| {
                let a1 = a + self.ts * (-a / self.ts).clamp(-self.jerk, self.jerk);
                ((v + self.ts * a1).max(0.0), a1)
            });
            // Rounding may carry the brake's last sample past L by an ulp.
            (c0 + self.ts * v1).min(self.length_mm)
        };
        let at_rest = v == 0.0 && a == 0.0;
        let lo = if at_rest { c0 } else { next(self.brake) };
        if hi > lo
            && let Some(b) = self.viable(hi)
        {
            self.s.push(hi);
            self.brake = b;
            return;
        }
        // The fallback continues the brake that held the last sample; a harder one may hold
        // it too, and the search below starts from the one that does. Where the samples'
        // rounding leaves it unheld, the next sample of another brake that holds stands in.
        let (mut lo, mut lo_brake) = match self.viable(lo) {
            Some(b) => (lo, b),
            None => BRAKE_SHARES
                .iter()
                .map(|&share| self.brake_for(c0, v, a, share))
                .filter(|&b| b != self.brake && !at_rest)
                .find_map(|b| self.viable(next(b)).map(|h| (next(b), h)))
                .unwrap_or((lo, self.brake)),
        };
        let mut top = hi;
        for _ in 0..STEP_BISECTIONS {
            let mid = 0.5 * (lo + top);
            if mid <= lo || mid >= top {
                break;
            }
            match self.viable(mid) {
                Some(b) => (lo, lo_brake) = (mid, b),
                None => top = mid,
            }
        }
        self.s.push(lo);
        self.brake = lo_brake;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole of A and J everywhere.
    const FULL: fn(f64) -> [f64; 2] = |_| [1.0, 1.0];

    /// Feed, acceleration and jerk of a progress profile by finite differences.
    fn derivatives(s: &[f64], ts: f64) -> (f64, f64, f64) {
        let v = s.windows(2).map(|p| (p[1] - p[0]) / ts).fold(0.0, f64::max);
        let a = s
            .windows(3)
            .map(|p| ((p[2] - 2.0 * p[1] + p[0]) / (ts * ts)).abs())
            .fold(0.0, f64::max);
        let j = s
            .windows(4)
            .map(|p| ((p[3] - 3.0 * p[2] + 3.0 * p[1] - p[0]) / ts.powi(3)).abs())
            .fold(0.0, f64::max);
        (v, a, j)
    }

    /// The profile padded with rest as the check pads it (three samples before, two after).
    fn padded(s: &[f64]) -> Vec<f64> {
        let mut p = vec![0.0; 3];
        p.extend_from_slice(s);
        p.extend([s[s.len() - 1]; 2]);
        p
    }

    /// A cap of `cap_mm_s` over `[from_mm, to_mm]` and none elsewhere.
    fn cap_over(from_mm: f64, to_mm: f64, cap_mm_s: f64) -> impl Fn(f64) -> f64 {
        move |s: f64| {
            if (from_mm..=to_mm).contains(&s) {
                cap_mm_s
            } else {
                f64::INFINITY
            }
        }
    }

    #[test]
    fn a_low_cap_is_held_only_where_it_is() {
        // 10 mm, a 0.5 mm/s cap over 5.00–5.02 mm; F 15 mm/s, A 500, J 25 000.
        let (f, a, j, ts) = (15.0, 500.0, 25_000.0, 1e-3);
        let cap = cap_over(5.0, 5.02, 0.5);
        let s = capped_progress_mm(10.0, f, a, j, ts, &cap, &FULL).unwrap();
        let (v, acc, jerk) = derivatives(&padded(&s), ts);
        assert!(
            v <= f + 1e-9 && acc <= a * (1.0 + 1e-9) && jerk <= j * (1.0 + 1e-9),
            "{v} {acc} {jerk}"
        );
        assert_eq!(s[0], 0.0);
        assert_eq!(*s.last().unwrap(), 10.0);
        // The cap holds for every sample whose step touches the capped cells.
        for k in 1..s.len() {
            if s[k] >= 5.0 && s[k - 1] <= 5.02 {
                let feed = (s[k] - s[k - 1]) / ts;
                assert!(feed <= 0.5 + 1e-9, "{feed} at {}", s[k]);
            }
        }
        // The crawl is the capped 20 µm, held over 5 samples and a cell more either side
        // (4.5 µm, in whole 2 µm cells 6 µm), and the few µm a jerk-limited arrival and
        // departure need: far from the 2·c·W = 40 µm either side a moving average holds it
        // over.
        let slow = s
            .windows(2)
            .filter(|p| (p[1] - p[0]) / ts <= 0.55)
            .map(|p| p[1] - p[0])
            .sum::<f64>();
        assert!(slow < 0.04, "{slow} mm at a crawl");
        // Two jerk-limited 5 mm moves (rest to rest: 2·(5/F + F/A + A/J) = 0.767 s), the
        // cap's 40 ms and the 12 ms it is held either side, with a few ms for the ramps (the
        // brake levels at the crawl: it does not stop before it).
        let t = (s.len() - 1) as f64 * ts;
        let moves = 2.0 * (5.0 / f + f / a + a / j);
        assert!(
            t > moves + 0.058 && t < moves + 0.065,
            "{t} against {moves}"
        );
    }

    /// The least feed (mm/s) of the profile over 4–6 mm of a 10 mm move under a cap of `c`
    /// mm/s over `[from_mm, to_mm]`, at the Nomad 3's limits; the profile within them.
    fn least_feed_under_a_cap(c: f64, from_mm: f64, to_mm: f64) -> f64 {
        let (f, a, j, ts) = (15.0, 500.0, 25_000.0, 1e-3);
        let cap = cap_over(from_mm, to_mm, c);
        let s = capped_progress_mm(10.0, f, a, j, ts, &cap, &FULL).unwrap();
        let (v, acc, jerk) = derivatives(&padded(&s), ts);
        assert!(
            v <= f + 1e-9 && acc <= a * (1.0 + 1e-9) && jerk <= j * (1.0 + 1e-9),
            "{v} {acc} {jerk}"
        );
        s.windows(2)
            .filter(|p| p[0] > 4.0 && p[1] < 6.0)
            .map(|p| (p[1] - p[0]) / ts)
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn a_low_cap_is_reached_at_zero_acceleration_not_from_a_stop() {
        // A 1 mm/s cap over 5.00–5.03 mm: the feed settles on it (a brake to rest alone let
        // the greedy step run in as late as a stop before the cap allows, stop, and start
        // again).
        let least = least_feed_under_a_cap(1.0, 5.0, 5.03);
        assert!(
            least > 0.999 && least <= 1.0 + 1e-9,
            "least feed {least} mm/s"
        );
    }

    #[test]
    fn only_caps_under_a_fifth_of_f_are_levelled_at() {
        // A 6 mm/s cap (a model's, at the conservative feed) over 5.0–5.5 mm: the brake into
        // it is a brake to rest, which the profile leaves as it passes under the cap, so the
        // feed dips under it (levelling there braked at the full A into the model's caps).
        let least = least_feed_under_a_cap(6.0, 5.0, 5.5);
        assert!(least < 0.9 * 6.0, "least feed {least} mm/s");
    }

    #[test]
    fn a_line_is_the_bang_bang_jerk_profile() {
        let (f, a, j, ts) = (15.0, 500.0, 25_000.0, 1e-3);
        let s = capped_progress_mm(30.0, f, a, j, ts, &|_| f64::INFINITY, &FULL).unwrap();
        let ideal = 2.0 * (f / a + a / j) + (30.0 - f * (f / a + a / j)) / f;
        let t = (s.len() - 1) as f64 * ts;
        assert!((t - ideal).abs() < 0.004, "{t} against {ideal}");
        let (v, acc, jerk) = derivatives(&padded(&s), ts);
        assert!(v <= f && acc <= a * (1.0 + 1e-9) && jerk <= j * (1.0 + 1e-9));
        assert!(v > 0.999 * f, "{v}");
    }

    #[test]
    fn the_bracketed_landing_is_the_bisected_one_to_the_bit() {
        // Seeded states over the planner's range (feeds to 20 mm/s, accelerations to ±A, at
        // each brake share), at the real J and at 10⁹, and near rest.
        let mut uniform = crate::testing::xorshift_uniform(0x9e37_79b9_7f4a_7c15u64);
        let (mut landed, mut checked) = (0, 0);
        for (a_max, j_max) in [(500.0, 25_000.0), (500.0, 1e9), (2000.0, 1000.0)] {
            for share in BRAKE_SHARES {
                let (ab, jb) = (share * a_max, share * j_max);
                for k in 0..20_000 {
                    // Half of them within the feeds a ramp from A lands from.
                    let v = match k % 4 {
                        0 => 1e-3,
                        1 => 20.0,
                        _ => ab * ab / jb,
                    } * uniform();
                    let a = ab * (2.0 * uniform() - 1.0);
                    let fast = brake_jerk(v, a, ab, jb, 1e-3);
                    let slow = landing_jerk(v, a, ab, jb, 1e-3, false);
                    assert_eq!(
                        fast.map(f64::to_bits),
                        slow.map(f64::to_bits),
                        "v {v} a {a} ab {ab} jb {jb}"
                    );
                    let (j_lo, j_hi) = jerk_range(a, ab, jb, 1e-3);
                    landed += usize::from(fast.is_some_and(|j| j > j_lo && j < j_hi));
                    checked += 1;
                }
            }
        }
        // The comparison covers the landings, not only the ends of the range.
        assert!(landed > checked / 4, "{landed} of {checked}");
    }

    #[test]
    fn a_ramp_lands_where_its_end_feed_is_not_negative() {
        // Seeded states around the ramp's loss (a²/(2jb), where the end feed changes sign),
        // at both jerks, and the edges: the shortcut answers as the end feed's sign does.
        let mut uniform = crate::testing::xorshift_uniform(0x5eed_u64);
        let (mut cleared, mut checked) = (0, 0);
        for jb in [25_000.0, 1e9, 1.0] {
            for _ in 0..100_000 {
                let a = -500.0 * uniform();
                let loss = 0.5 * a * a / jb;
                let v = loss * (0.5 + uniform()) + 1e-3 * (uniform() - 0.5);
                let exact = ramp_end_feed(v, a, jb, 1e-3) >= 0.0;
                assert_eq!(ramp_lands(v, a, jb, 1e-3), exact, "v {v} a {a} jb {jb}");
                cleared += usize::from(v - loss > 1e-9 * (v + loss));
                checked += 1;
            }
        }
        for (v, a) in [
            (f64::NAN, -1.0),
            (1.0, f64::NAN),
            (f64::INFINITY, -1.0),
            (1.0, f64::NEG_INFINITY),
            (f64::INFINITY, f64::NEG_INFINITY),
            (0.0, 0.0),
            (-1.0, 0.0),
            (1.0, 1.0),
        ] {
            let exact = ramp_end_feed(v, a, 25_000.0, 1e-3) >= 0.0;
            assert_eq!(ramp_lands(v, a, 25_000.0, 1e-3), exact, "v {v} a {a}");
        }
        // The shortcut was taken, and not always.
        assert!(
            cleared > checked / 4 && cleared < checked,
            "{cleared} of {checked}"
        );
    }

    #[test]
    fn a_round_resumed_is_the_round_planned_afresh() {
        // A first round under one low cap, the next with a second one lowered further on
        // (as re-planning lowers caps around an excess): the resumed plan is the fresh
        // plan to the bit, and it kept the samples before the new cap's reach.
        let (f, a, j, ts) = (15.0, 500.0, 25_000.0, 1e-3);
        let first = cap_over(3.0, 3.02, 2.0);
        let second = |s: f64| {
            if (7.0..=7.01).contains(&s) {
                0.7
            } else {
                first(s)
            }
        };
        let mut rounds = Rounds::default();
        let before = rounds
            .capped_progress_mm(10.0, f, a, j, ts, &first, &FULL)
            .unwrap();
        let resumed = rounds
            .capped_progress_mm(10.0, f, a, j, ts, &second, &FULL)
            .unwrap();
        let fresh = capped_progress_mm(10.0, f, a, j, ts, &second, &FULL).unwrap();
        assert_eq!(resumed.len(), fresh.len());
        assert!(
            resumed
                .iter()
                .zip(&fresh)
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert!(resumed.len() > before.len());
        // The samples up to the first cap's crawl are the first round's.
        let shared = before
            .iter()
            .zip(&resumed)
            .take_while(|(x, y)| x == y)
            .count();
        let at_first = before.iter().position(|&s| s > 3.02).unwrap();
        assert!(
            shared > at_first,
            "{shared} samples shared, {at_first} to the first cap"
        );
        // Changed limits plan afresh.
        let softer = rounds
            .capped_progress_mm(10.0, f, 0.9 * a, j, ts, &second, &FULL)
            .unwrap();
        let fresh = capped_progress_mm(10.0, f, 0.9 * a, j, ts, &second, &FULL).unwrap();
        assert_eq!(softer, fresh);
    }

    #[test]
    fn refreshed_cells_are_cells_taken_afresh() {
        // Seeded values over a few sizes (a block's and a level's edges among them), changed
        // from a seeded cell on (or nowhere, or everywhere), refreshed from there: every
        // minimum the bits of the cells built from the new values.
        let mut uniform = crate::testing::xorshift_uniform(0x2545_f491_4f6c_dd1du64);
        let mut checked = 0;
        for m in [1, 7, 8, 9, 64, 65, 1000, 4099] {
            let value = |u: &mut dyn FnMut() -> f64| Least {
                cap: 1.0 + 14.0 * u(),
                acc: u(),
                jerk: u(),
            };
            let first: Vec<Least> = (0..m).map(|_| value(&mut uniform)).collect();
            for from in [0, m / 3, m - 1, m] {
                let mut values = first.clone();
                for v in &mut values[from..] {
                    if uniform() < 0.3 {
                        *v = value(&mut uniform);
                    }
                }
                let mut refreshed = Cells::new(first.clone());
                refreshed.values.clone_from(&values);
                refreshed.refresh(from);
                let fresh = Cells::new(values);
                let same = |a: &[Least], b: &[Least]| {
                    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.same_bits(y))
                };
                assert!(same(&refreshed.to_end, &fresh.to_end), "m {m} from {from}");
                assert!(same(&refreshed.from_start, &fresh.from_start));
                assert_eq!(refreshed.blocks.len(), fresh.blocks.len());
                for (a, b) in refreshed.blocks.iter().zip(&fresh.blocks) {
                    assert!(same(a, b), "m {m} from {from}");
                }
                checked += 1;
            }
        }
        // A different number of cells is taken afresh.
        let mut cells = Cells::new(vec![Least::NONE; 10]);
        cells.values = vec![Least::NONE; 30];
        cells.refresh(25);
        assert_eq!(cells.to_end.len(), 30);
        assert_eq!(cells.blocks[0].len(), 4);
        assert_eq!(checked, 32);
    }

    /// A planner over `values` (cells of `ds` mm) at the Nomad 3's limits, with no samples.
    fn planner_over(caps: &CellCaps) -> Planner<'_> {
        let (a, j) = (500.0, 25_000.0);
        Planner {
            caps,
            length_mm: caps.ds * caps.cells.values.len() as f64,
            feed: 15.0,
            acc: a,
            jerk: j,
            ts: 1e-3,
            s: vec![0.0; 3],
            brake: Brake {
                share: 1.0,
                target: 0.0,
                rest: 1.0,
            },
            brakes: Vec::new(),
            reads: Vec::new(),
            brake_limits: BRAKE_SHARES.map(|share| BrakeLimits::new(share * a, share * j)),
            brake_steps: BRAKE_SHARES.map(|share| brake_steps(share, 15.0, a, j, 1e-3)),
        }
    }

    #[test]
    fn a_wall_decides_as_the_look_up_does() {
        // Seeded cells (caps mostly at F, some low stretches, shares near 1) and seeded brake
        // states; a wall found at one state must only ever say "not settled" where the
        // distance and the look-up say so too, at every later state of a slowing brake.
        let mut uniform = crate::testing::xorshift_uniform(0x6a09_e667_f3bc_c909u64);
        let (mut walled, mut checked) = (0, 0);
        for _ in 0..40 {
            let m = 3000;
            let values: Vec<Least> = (0..m)
                .map(|_| Least {
                    cap: if uniform() < 0.02 {
                        0.15 + 5.0 * uniform()
                    } else {
                        15.0
                    },
                    acc: 0.9 + 0.1 * uniform(),
                    jerk: 0.9 + 0.1 * uniform(),
                })
                .collect();
            let caps = CellCaps {
                ds: 0.002,
                cells: Cells::new(values),
                read: std::cell::Cell::new(0),
            };
            let planner = planner_over(&caps);
            let window = |s: f64| {
                let s = [s - 3e-3, s - 2e-3, s - 1e-3, s];
                let cells = s.map(|x| caps.cell(x));
                let step = |i: usize| caps.least(cells[i], cells[i + 1]);
                Window {
                    s,
                    cells,
                    steps: [step(0), step(1), step(2)],
                }
            };
            for share in BRAKE_SHARES {
                let brake = Brake {
                    share,
                    target: if uniform() < 0.3 {
                        0.5 * uniform()
                    } else {
                        0.0
                    },
                    rest: share,
                };
                let (mut s, mut v) = (0.01 + 5.0 * uniform(), 15.0 * uniform());
                let mut wall = None;
                for _ in 0..60 {
                    let a = -500.0 * uniform();
                    let w = window(s);
                    let limits = planner.brake_limits(share);
                    let fresh = planner.settled(&w, (v, a), (brake, &limits), &mut None);
                    let with_wall = planner.settled(&w, (v, a), (brake, &limits), &mut wall);
                    assert_eq!(fresh, with_wall, "s {s} v {v} a {a} {brake:?} {wall:?}");
                    walled += usize::from(wall.is_some());
                    checked += 1;
                    s += 1e-3 * v * uniform();
                    v *= 1.0 - 0.05 * uniform();
                }
            }
        }
        // The walls were there to be checked.
        assert!(walled > checked / 4, "{walled} of {checked}");
    }

    #[test]
    fn the_first_cap_at_most_a_feed_is_the_scan_s() {
        let mut uniform = crate::testing::xorshift_uniform(0xbb67_ae85_84ca_a73bu64);
        for m in [1, 7, 8, 9, 64, 1000] {
            let values: Vec<Least> = (0..m)
                .map(|_| Least {
                    cap: 15.0 * uniform(),
                    acc: 1.0,
                    jerk: 1.0,
                })
                .collect();
            let caps = CellCaps {
                ds: 0.002,
                cells: Cells::new(values.clone()),
                read: std::cell::Cell::new(0),
            };
            for _ in 0..200 {
                let i = (uniform() * m as f64) as usize % m;
                let k = (i + (uniform() * 40.0) as usize).min(m - 1);
                let v = 15.0 * uniform() * uniform();
                let scan = (i..=k).find(|&j| values[j].cap <= v);
                assert_eq!(
                    caps.first_at_most(i, k, v),
                    scan,
                    "m {m} {i}..={k} under {v}"
                );
                // The least cap of a stretch is found where it is.
                let least = caps.cells.least(i, k).cap;
                let at = caps.first_at_most(i, k, least);
                assert!(at.is_some_and(|j| values[j].cap == least));
            }
        }
    }

    #[test]
    fn a_point_s_cell_is_the_clamped_quotient() {
        let caps = CellCaps {
            ds: 0.002,
            cells: Cells::new(vec![Least::NONE; 1000]),
            read: std::cell::Cell::new(0),
        };
        let plain = |s: f64| ((s / caps.ds) as usize).min(999);
        for s in [
            0.0,
            -0.0,
            -1e-9,
            -5.0,
            1e-12,
            0.002,
            0.002 * 7.0,
            0.0123456,
            1.999,
            2.0,
            1e10,
            1e30,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(caps.cell(s), plain(s), "s {s}");
        }
        for i in 0..20_000 {
            let s = i as f64 * 1.0001e-4 - 0.05;
            assert_eq!(caps.cell(s), plain(s), "s {s}");
        }
    }

    #[test]
    fn fast_ceil_is_ceil() {
        for x in [
            0.0,
            1e-300,
            0.5,
            1.0,
            1.0 + f64::EPSILON,
            2.5,
            1e15 + 0.5,
            4.6e15,
            1e300,
        ] {
            assert_eq!(ceil_positive(x).to_bits(), x.ceil().to_bits(), "{x}");
        }
        assert!(ceil_positive(f64::NAN).is_nan());
    }

    #[test]
    fn bad_limits_are_an_error_not_a_panic() {
        let cap = |_: f64| f64::INFINITY;
        assert!(capped_progress_mm(10.0, f64::NAN, 500.0, 25_000.0, 1e-3, &cap, &FULL).is_err());
        assert!(capped_progress_mm(10.0, 15.0, 0.0, 25_000.0, 1e-3, &cap, &FULL).is_err());
        assert_eq!(
            capped_progress_mm(0.0, 15.0, 500.0, 25_000.0, 1e-3, &cap, &FULL).unwrap(),
            vec![0.0]
        );
        // A NaN cap is the least cap, not a hang.
        let s = capped_progress_mm(0.1, 15.0, 500.0, 25_000.0, 1e-3, &|_| f64::NAN, &FULL).unwrap();
        assert_eq!(*s.last().unwrap(), 0.1);
    }
}
