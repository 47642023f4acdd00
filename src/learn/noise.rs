//! The noise of the models (paper Eq. 9–10): per pass class, growing with the feed, and the
//! price of extrapolating in feed.
//!
//! # What the replay measures
//!
//! [`super::store`] replays the logs in order: each log is predicted by the models trained on
//! the logs before it, and every training row leaves a residual e = y − φᵀμ at its sample
//! point j and feed v. Each residual is sorted by how far v lay above the feeds model j had
//! been trained on: δ = max(0, v − f v_hi,j), mm/s, with v_hi,j the highest feed of its
//! training rows and f = [`TRUSTED_FEED_FACTOR`]. Residuals with δ = 0 are the model's error
//! where it had data (noise, and what the features cannot see); the others add the error of
//! a straight line in feed carried past its data.
//!
//! # The estimate
//!
//! Per quantity, over the residuals of the predicted pass's class (of all the table's while
//! the class has none), leaving out the replay steps whose model had been trained on fewer
//! than [`MIN_TRAINED_ON`] logs:
//!
//! ```text
//! V(v)  = a² + b² v²                    least squares of e² on (1, v²), a², b² ≥ 0 (δ = 0)
//! c²    = max(1, max_k Σ_k e² / Σ_k V(v))    the worst replayed log k against the curve
//! σ_η(v) = max(floor, c √V(v))
//! κ²    = Σ δ² (e² − σ_η(v)²) / Σ δ⁴, κ ≥ 0      (δ > 0: growth per mm/s past the data)
//! ```
//!
//! with the floor [`NOISE_FLOOR`] (the encoder's quantization, the drive's current noise).
//! A class none of whose residuals lay past its trusted feeds (the first optimized pass of
//! a class) takes κ from all the table's residuals; a torque model trusts only the feeds its
//! own class has run (`store::trusted_feed_logs`).
//! The curve is fitted to the residuals with δ = 0 when there are at least [`MIN_LOG_ROWS`]
//! of them, else to all (extrapolation included), and only a log that leaves at least
//! [`MIN_LOG_ROWS`] residuals in the fit sets c: after a level at 40–45 % only the slow
//! ends of an optimized pass lie inside its trained feeds, and a curve or a margin read off
//! their two or three residuals had made the airfoil's roughing torque σ 5× the measured
//! spread (seed 1, nomad3: σ_T 0.0102 N·m at every feed on passes 12 and 13 from c = 5.7).
//! The predictive σ at point j and feed v is then
//!
//! ```text
//! σ(v)² = σ_η(v)² (1 + φᵀM⁻¹φ) + κ² max(0, v − f v_hi,j)²
//! ```
//!
//! Why each part (measured on the demo's campaigns, seed 1, nomad3):
//!
//! - **The feed.** The errors grow with the feed (roughing contour error 1.3 µm RMS at 40 %
//!   of F_max, 3–5 µm at 100 %; torque 0.002 → 0.009 N·m), so one σ_η for all feeds is
//!   either too wide at the conservative feed or too narrow at the optimized one.
//! - **The worst log, not the worst point.** Eq. 10's largest per-point RMS carried every
//!   point's bound at its noisiest point's width (on the finishing passes σ_η 3–4.5 µm
//!   against a measured 1–2 µm). Per-point σ_η (each point its own RMS, shrunk towards the
//!   class's) halved the width but covered only 71–99 % of the measured points: passes
//!   differ as wholes (the first pass of a class at a new level, the first at a high feed
//!   run 2–3× the error of the next), which a pooled or per-point average hides and the
//!   worst pass so far keeps.
//! - **Extrapolation.** Past the feeds a point has run σ grows at the rate the replay's
//!   extrapolated residuals showed: a trust region in feed, priced rather than imposed.

use super::Band;

/// The two quantities.
pub(super) const CONTOUR: usize = 0;
pub(super) const TORQUE: usize = 1;

/// The least noise a model may assume, per quantity: contour error 5/√12 µm, the rms
/// quantization error of the rig's 5 µm encoders; torque 0.002 N·m, the drive's current
/// noise (0.01 A) through K_t = 0.2 N·m/A.
pub(super) const NOISE_FLOOR: [f64; 2] = [1.443, 0.002];

/// Feeds up to this factor above a point's highest trained feed count as trained: the
/// window means of one nominal feed differ by a few per mille from pass to pass, and an
/// extrapolation price fitted to such hair-breadth excesses would be all noise.
pub(super) const TRUSTED_FEED_FACTOR: f64 = 1.05;

/// Replay steps whose model was trained on fewer logs say nothing of the models a campaign
/// predicts with: a model of one log cannot tell the feed from the geometry.
pub(super) const MIN_TRAINED_ON: usize = 2;

/// Residuals a log must leave in the fit for its mean square to set the worst-log margin,
/// and that a fit inside the trusted feeds needs: a tenth of a pass's 501 rows. The mean
/// square of n residuals scatters by √(2/n) of itself; of the two a log leaves at the slow
/// ends of a pass run past its trained feeds it is noise, and a curve through two points is
/// none.
pub(super) const MIN_LOG_ROWS: usize = 50;

/// One replay residual e at feed v (mm/s), with δ, how far v lay above the trusted feeds of
/// its model (mm/s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Residual {
    /// The replayed log (an index into the store's logs).
    log: usize,
    /// How many logs the model that predicted it was trained on.
    trained_on: usize,
    e: f64,
    feed_mm_s: f64,
    beyond_mm_s: f64,
}

/// Replay residuals of one set of logs, per quantity.
#[derive(Debug, Clone, Default)]
pub(super) struct Residuals {
    rows: [Vec<Residual>; 2],
}

impl Residuals {
    pub(super) fn new() -> Self {
        Residuals::default()
    }

    /// Records residual `e` of quantity `q` in log `log`, predicted by a model trained on
    /// `trained_on` logs, at feed `feed_mm_s`, `beyond_mm_s` above its trusted feeds.
    pub(super) fn add(
        &mut self,
        q: usize,
        (log, trained_on): (usize, usize),
        e: f64,
        (feed_mm_s, beyond_mm_s): (f64, f64),
    ) {
        if [e, feed_mm_s, beyond_mm_s].iter().all(|v| v.is_finite()) {
            self.rows[q].push(Residual {
                log,
                trained_on,
                e,
                feed_mm_s,
                beyond_mm_s: beyond_mm_s.max(0.0),
            });
        }
    }

    /// Whether any residual of quantity `q` lay past its model's trusted feeds.
    fn has_beyond(&self, q: usize) -> bool {
        self.rows[q].iter().any(|r| r.beyond_mm_s > 0.0)
    }

    /// The RMS of every residual of quantity `q`.
    pub(super) fn rms_all(&self, q: usize) -> Option<f64> {
        let r = &self.rows[q];
        (!r.is_empty()).then(|| (r.iter().map(|r| r.e * r.e).sum::<f64>() / r.len() as f64).sqrt())
    }

    /// The noise estimate of quantity `q` from the replay steps trained on at least
    /// `min_trained_on` logs (module docs); none without residuals.
    fn estimate(&self, q: usize, min_trained_on: usize) -> Option<Noise> {
        let rows: Vec<Residual> = self.rows[q]
            .iter()
            .filter(|r| r.trained_on >= min_trained_on)
            .copied()
            .collect();
        if rows.is_empty() {
            return None;
        }
        let inside: Vec<&Residual> = rows.iter().filter(|r| r.beyond_mm_s == 0.0).collect();
        // With too few residuals inside the trained feeds, the noise is read off all of them,
        // extrapolation included: the conservative reading of what little is known.
        let fit_rows: Vec<&Residual> = if inside.len() < MIN_LOG_ROWS {
            rows.iter().collect()
        } else {
            inside
        };
        let (base_sq, per_feed_sq) = fit_variance(&fit_rows);
        let mut noise = Noise {
            base_sq,
            per_feed_sq,
            worst_log: 1.0,
            beyond_per_mm_s: 0.0,
            floor: NOISE_FLOOR[q],
        };
        // Eq. 10 read per log: the worst replayed log's mean square about the class's
        // variance curve, as a ratio of sums (Σe² / ΣV(v) per log), so that rows where the curve is small
        // (slow corners) do not weigh more than the rest.
        let mut per_log: Vec<(usize, f64, f64, usize)> = Vec::new();
        for r in &fit_rows {
            let (e2, v) = (r.e * r.e, noise.class_variance(r.feed_mm_s));
            match per_log.iter_mut().find(|l| l.0 == r.log) {
                Some(l) => {
                    l.1 += e2;
                    l.2 += v;
                    l.3 += 1;
                }
                None => per_log.push((r.log, e2, v, 1)),
            }
        }
        let worst = per_log
            .iter()
            .filter(|l| l.3 >= MIN_LOG_ROWS)
            .map(|&(_, e2, v, _)| e2 / v)
            .fold(1.0f64, f64::max);
        noise.worst_log = worst.sqrt();
        let (mut num, mut den) = (0.0, 0.0);
        for r in rows.iter().filter(|r| r.beyond_mm_s > 0.0) {
            let s = noise.sigma_eta(r.feed_mm_s).0;
            let d2 = r.beyond_mm_s * r.beyond_mm_s;
            num += d2 * (r.e * r.e - s * s);
            den += d2 * d2;
        }
        noise.beyond_per_mm_s = if den > 0.0 {
            (num / den).max(0.0).sqrt()
        } else {
            0.0
        };
        Some(noise)
    }
}

/// Least squares of e² on (1, v²) with both coefficients ≥ 0: the class's noise variance
/// a² + b² v² (unit², unit² per (mm/s)²).
fn fit_variance(rows: &[&Residual]) -> (f64, f64) {
    let n = rows.len() as f64;
    let (mut sx, mut sxx, mut sy, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for r in rows {
        let (x, y) = (r.feed_mm_s * r.feed_mm_s, r.e * r.e);
        sx += x;
        sxx += x * x;
        sy += y;
        sxy += x * y;
    }
    let det = n * sxx - sx * sx;
    let mean = sy / n.max(1.0);
    // A degenerate spread of feeds (or NaN) leaves the curve flat.
    if det.is_nan() || det <= 1e-12 * n * sxx.max(1e-300) {
        return (mean, 0.0);
    }
    let b = (n * sxy - sx * sy) / det;
    let a = (sy - b * sx) / n;
    if b <= 0.0 {
        (mean, 0.0)
    } else if a <= 0.0 {
        (0.0, if sxx > 0.0 { sxy / sxx } else { 0.0 })
    } else {
        (a, b)
    }
}

/// The noise of one quantity's models on one pass.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Noise {
    /// a², the class's noise variance at zero feed (unit²).
    pub base_sq: f64,
    /// b², its growth with the squared feed (unit² per (mm/s)²).
    pub per_feed_sq: f64,
    /// c ≥ 1, the worst replayed log's RMS over the curve's.
    pub worst_log: f64,
    /// κ, the growth of σ per mm/s of feed above the highest trained feed (unit per mm/s).
    pub beyond_per_mm_s: f64,
    /// The measurement's own noise (`NOISE_FLOOR`), unit.
    pub floor: f64,
}

impl Noise {
    /// The noise of quantity `q` from the residuals of the pass's class, else of all the
    /// table's, else the settings' initial σ_η without an extrapolation price.
    /// Replay steps of models trained on fewer than [`MIN_TRAINED_ON`] logs count only where
    /// there are no others.
    pub(super) fn of(q: usize, (of_class, all): (&Residuals, &Residuals), initial: f64) -> Noise {
        let mut noise = Noise::of_rows(q, (of_class, all), initial);
        // A class that has not yet run past its trusted feeds prices extrapolation at the
        // rate the other classes' residuals showed when they did.
        let borrowed = (!of_class.has_beyond(q))
            .then(|| {
                all.estimate(q, MIN_TRAINED_ON)
                    .or_else(|| all.estimate(q, 0))
            })
            .flatten();
        if let Some(k) = borrowed {
            noise.beyond_per_mm_s = k.beyond_per_mm_s;
        }
        noise
    }

    fn of_rows(q: usize, (of_class, all): (&Residuals, &Residuals), initial: f64) -> Noise {
        of_class
            .estimate(q, MIN_TRAINED_ON)
            .or_else(|| of_class.estimate(q, 0))
            .or_else(|| all.estimate(q, MIN_TRAINED_ON))
            .or_else(|| all.estimate(q, 0))
            // The settings' value stands as given: it is the user's prior, not an estimate.
            .unwrap_or(Noise {
                base_sq: initial * initial,
                per_feed_sq: 0.0,
                worst_log: 1.0,
                beyond_per_mm_s: 0.0,
                floor: 0.0,
            })
    }

    fn class_variance(&self, feed_mm_s: f64) -> f64 {
        (self.base_sq + self.per_feed_sq * feed_mm_s * feed_mm_s).max(self.floor * self.floor)
    }

    /// σ_η at `feed_mm_s` and its derivative per mm/s.
    pub(super) fn sigma_eta(&self, feed_mm_s: f64) -> (f64, f64) {
        let rho = self.worst_log;
        let var = self.base_sq + self.per_feed_sq * feed_mm_s * feed_mm_s;
        let s = rho * var.sqrt();
        if s <= self.floor || !s.is_finite() {
            return (self.floor, 0.0);
        }
        (s, rho * self.per_feed_sq * feed_mm_s / var.sqrt())
    }

    /// The predictive band at `feed_mm_s` from `unit`, the posterior's band fitted with
    /// σ_η = 1: σ = σ_η(v) √(1 + φᵀM⁻¹φ), widened past the trusted feeds of a point whose
    /// highest trained feed is `feed_hi_mm_s` (module docs).
    pub(super) fn band(&self, unit: Band, feed_mm_s: f64, feed_hi_mm_s: f64) -> Band {
        if !unit.sigma.is_finite() {
            return unit;
        }
        let (s, ds) = self.sigma_eta(feed_mm_s);
        let band = Band {
            sigma: s * unit.sigma,
            d_sigma_d_feed: ds * unit.sigma + s * unit.d_sigma_d_feed,
            ..unit
        };
        widen(band, feed_mm_s, feed_hi_mm_s, self.beyond_per_mm_s)
    }
}

/// δ: how far `feed_mm_s` lies above the trusted feeds of a point whose highest trained feed
/// is `feed_hi_mm_s` (0 within), mm/s.
pub(super) fn beyond_mm_s(feed_mm_s: f64, feed_hi_mm_s: f64) -> f64 {
    (feed_mm_s - TRUSTED_FEED_FACTOR * feed_hi_mm_s).max(0.0)
}

/// `band` with the extrapolation term κ max(0, v − v_hi) added to σ in quadrature, and its
/// feed derivative.
fn widen(band: Band, feed_mm_s: f64, feed_hi_mm_s: f64, kappa: f64) -> Band {
    let d = beyond_mm_s(feed_mm_s, feed_hi_mm_s);
    if !(d > 0.0 && kappa > 0.0 && band.sigma.is_finite()) {
        return band;
    }
    let extra = kappa * d;
    let sigma = band.sigma.hypot(extra);
    Band {
        sigma,
        d_sigma_d_feed: (band.sigma * band.d_sigma_d_feed + extra * kappa) / sigma,
        ..band
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Residuals of log `log` (trained on `trained_on` logs) whose square follows
    /// `scale² (a² + b² v²)` exactly, at `MIN_LOG_ROWS` + 10 feeds over 2..=20 mm/s,
    /// alternating in sign.
    fn curve(r: &mut Residuals, (log, trained_on): (usize, usize), scale: f64, a2: f64, b2: f64) {
        let n = MIN_LOG_ROWS + 10;
        for k in 0..n {
            let v = 2.0 + 18.0 * k as f64 / (n - 1) as f64;
            let e = scale * (a2 + b2 * v * v).sqrt() * if k % 2 == 0 { 1.0 } else { -1.0 };
            r.add(CONTOUR, (log, trained_on), e, (v, 0.0));
        }
    }

    #[test]
    fn the_noise_grows_with_the_feed_as_the_residuals_do() {
        let mut r = Residuals::new();
        curve(&mut r, (3, 3), 1.0, 4.0, 0.09);
        let n = Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0);
        assert!(
            (n.base_sq - 4.0).abs() < 1e-9 && (n.per_feed_sq - 0.09).abs() < 1e-9,
            "{n:?}"
        );
        assert!((n.worst_log - 1.0).abs() < 1e-9);
        let (s, ds) = n.sigma_eta(10.0);
        assert!((s - 13.0f64.sqrt()).abs() < 1e-9);
        assert!((ds - 0.9 / 13.0f64.sqrt()).abs() < 1e-9);
        // The floor: a quiet class never goes below the encoder's quantization.
        let mut quiet = Residuals::new();
        curve(&mut quiet, (3, 3), 0.01, 1.0, 0.0);
        let n = Noise::of(CONTOUR, (&quiet, &r), 1.0);
        assert_eq!(n.sigma_eta(5.0), (NOISE_FLOOR[CONTOUR], 0.0));
        // No residuals at all: the settings' initial σ_η.
        let none = Residuals::new();
        let n = Noise::of(TORQUE, (&none, &none), 0.004);
        assert_eq!(n.sigma_eta(3.0).0, 0.004);
    }

    #[test]
    fn the_worst_log_sets_the_margin_and_one_log_models_count_last() {
        let mut r = Residuals::new();
        curve(&mut r, (4, 4), 1.0, 4.0, 0.0);
        curve(&mut r, (5, 5), 2.0, 4.0, 0.0);
        let n = Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0);
        // V = (4 + 16) / 2 = 10; the second log's mean square is 16: c = √1.6.
        assert!((n.base_sq - 10.0).abs() < 1e-9);
        assert!((n.worst_log - 1.6f64.sqrt()).abs() < 1e-9, "{n:?}");
        assert!((n.sigma_eta(7.0).0 - 4.0).abs() < 1e-9);
        // A replay step by a model of one log is left out while there are others.
        curve(&mut r, (1, 1), 10.0, 4.0, 0.0);
        assert_eq!(Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0), n);
        let mut only = Residuals::new();
        curve(&mut only, (1, 1), 10.0, 4.0, 0.0);
        assert!((Noise::of(CONTOUR, (&only, &r), 1.0).base_sq - 400.0).abs() < 1e-6);
        // Non-finite residuals are ignored.
        r.add(CONTOUR, (6, 6), f64::NAN, (3.0, 0.0));
        assert_eq!(Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0), n);
    }

    #[test]
    fn a_few_residuals_set_neither_the_margin_nor_the_curve() {
        let mut r = Residuals::new();
        curve(&mut r, (4, 4), 1.0, 4.0, 0.0);
        let n = Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0);
        // Two rows of a log 10 times the curve's RMS (the slow ends of a pass run past its
        // trained feeds): the worst-log margin stays at 1, the curve moves by their share.
        for v in [2.0, 3.0] {
            r.add(CONTOUR, (5, 5), 20.0, (v, 0.0));
        }
        let few = Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0);
        assert_eq!(few.worst_log, 1.0, "{few:?}");
        assert!((few.base_sq - n.base_sq).abs() < 0.2 * 400.0, "{few:?}");
        // As many rows as a log must leave make it count: the curve is then flat at the
        // mean square (its slope would be negative), and the log's margin √(400 / mean).
        for k in 0..MIN_LOG_ROWS {
            r.add(CONTOUR, (5, 5), 20.0, (2.0 + 0.1 * k as f64, 0.0));
        }
        let many = Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0);
        let rows = (MIN_LOG_ROWS + 10, MIN_LOG_ROWS + 2);
        let mean = (4.0 * rows.0 as f64 + 400.0 * rows.1 as f64) / (rows.0 + rows.1) as f64;
        assert!(
            (many.worst_log - (400.0 / mean).sqrt()).abs() < 1e-9,
            "{many:?}"
        );
        // Inside the trusted feeds only two rows, the rest past them: the curve is read off
        // all of them (the conservative reading), not drawn through two points.
        let mut beyond = Residuals::new();
        beyond.add(TORQUE, (2, 2), 0.001, (3.0, 0.0));
        beyond.add(TORQUE, (2, 2), 0.004, (3.7, 0.0));
        for k in 0..100 {
            let v = 6.0 + 0.01 * k as f64;
            let e = if k % 2 == 0 { 0.003 } else { -0.003 };
            beyond.add(TORQUE, (3, 3), e, (v, 0.5));
        }
        let t = Noise::of(TORQUE, (&beyond, &Residuals::new()), 0.002);
        let s6 = t.sigma_eta(6.0).0;
        assert!((0.0025..0.0035).contains(&s6), "{t:?}: σ at 6 mm/s {s6}");
        assert!(t.sigma_eta(20.0).0 < 2.0 * s6, "{t:?}");
    }

    #[test]
    fn extrapolation_is_priced_from_its_residuals() {
        let mut r = Residuals::new();
        curve(&mut r, (3, 3), 1.0, 1.0, 0.0);
        // Past the data the error grows 0.5 µm per mm/s on top of the noise.
        for d in [2.0f64, 4.0, 8.0] {
            r.add(CONTOUR, (4, 4), (1.0 + 0.25 * d * d).sqrt(), (10.0, d));
        }
        let n = Noise::of(CONTOUR, (&r, &Residuals::new()), 1.0);
        let s2 = NOISE_FLOOR[CONTOUR].powi(2);
        let want = ((4.0 * (2.0 - s2) + 16.0 * (5.0 - s2) + 64.0 * (17.0 - s2))
            / (16.0 + 256.0 + 4096.0))
            .sqrt();
        assert!((n.beyond_per_mm_s - want).abs() < 1e-12, "{n:?}");
        assert!((n.beyond_per_mm_s - 0.5).abs() < 0.1);
        assert_eq!(beyond_mm_s(10.0, 10.0), 0.0);
        assert!((beyond_mm_s(12.0, 10.0) - (12.0 - 10.0 * TRUSTED_FEED_FACTOR)).abs() < 1e-12);
    }

    #[test]
    fn a_class_never_run_past_its_feeds_borrows_the_others_price() {
        let mut class = Residuals::new();
        curve(&mut class, (3, 3), 1.0, 1.0, 0.0);
        let mut all = class.clone();
        for d in [2.0f64, 4.0, 8.0] {
            all.add(CONTOUR, (4, 4), (1.0 + 0.25 * d * d).sqrt(), (10.0, d));
        }
        let borrowed = Noise::of(CONTOUR, (&class, &all), 1.0);
        let others = Noise::of(CONTOUR, (&all, &all), 1.0);
        assert!(others.beyond_per_mm_s > 0.4, "{others:?}");
        assert_eq!(
            borrowed.beyond_per_mm_s,
            all.estimate(CONTOUR, 2).unwrap().beyond_per_mm_s
        );
        // Its own noise stays its own.
        assert_eq!(
            borrowed.base_sq,
            Noise::of(CONTOUR, (&class, &class), 1.0).base_sq
        );
        // A class that has run past its feeds keeps its own price, even a zero one.
        let mut ran = class.clone();
        ran.add(CONTOUR, (5, 5), 0.0, (10.0, 1.0));
        assert_eq!(Noise::of(CONTOUR, (&ran, &all), 1.0).beyond_per_mm_s, 0.0);
    }

    #[test]
    fn the_band_scales_the_unit_posterior_and_widens_with_its_derivative() {
        let noise = Noise {
            base_sq: 1.0,
            per_feed_sq: 0.04,
            worst_log: 1.5,
            beyond_per_mm_s: 0.5,
            floor: 0.1,
        };
        // A unit band whose mean and σ move with the feed as a posterior's would.
        let unit = |v: f64| Band {
            mean: 5.0 + 0.3 * v,
            sigma: (1.0 + 0.01 * v * v).sqrt(),
            d_mean_d_feed: 0.3,
            d_sigma_d_feed: 0.01 * v / (1.0 + 0.01 * v * v).sqrt(),
        };
        let band = |v: f64| noise.band(unit(v), v, 10.0);
        // Within the trusted feeds: σ_η(v) times the unit σ, nothing added.
        let b = band(9.0);
        let s_eta = 1.5 * (1.0f64 + 0.04 * 81.0).sqrt();
        assert!((b.sigma - s_eta * unit(9.0).sigma).abs() < 1e-12);
        assert_eq!(b.mean, unit(9.0).mean);
        for v in [6.0, 9.0, 10.4, 13.0, 20.0] {
            let h = 1e-6;
            let ds = (band(v + h).sigma - band(v - h).sigma) / (2.0 * h);
            assert!(
                (ds - band(v).d_sigma_d_feed).abs() < 1e-6,
                "{v}: {ds} {:?}",
                band(v)
            );
        }
        let far = band(20.0);
        let inner = 1.5 * (1.0f64 + 0.04 * 400.0).sqrt() * unit(20.0).sigma;
        assert!((far.sigma - inner.hypot(0.5 * (20.0 - 10.0 * TRUSTED_FEED_FACTOR))).abs() < 1e-9);
        // An unknown point stays unknown.
        let inf = Band {
            sigma: f64::INFINITY,
            ..Band::default()
        };
        assert_eq!(noise.band(inf, 5.0, 1.0).sigma, f64::INFINITY);
    }
}
