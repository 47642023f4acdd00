//! The noise of the models (paper Eq. 9–10), per sample point, and the price of extrapolating
//! in feed.
//!
//! # What the replay measures
//!
//! [`super::store`] replays the logs in order: each log is predicted by the models trained on
//! the logs before it, and every training row leaves a residual e = y − φᵀμ at its sample
//! point j. Each residual is sorted by how far its feed v lay above the highest feed
//! v_hi,j of the rows that trained model j: δ = max(0, v − v_hi,j), mm/s. Residuals with
//! δ = 0 are the model's error where it had data (noise, and what the features cannot
//! see); the others add the error of a straight line in feed carried past its data.
//!
//! # The estimate
//!
//! Per quantity, over the residuals of the predicted pass's class (of all the table's while
//! the class has none):
//!
//! ```text
//! s_c²  = Σ_j Σ e² / Σ_j n_j                     (δ = 0: the class's pooled noise)
//! σ_j²  = max(floor², (Σ_j e² + n₀ s_c²) / (n_j + n₀))   (each point's own, shrunk towards s_c)
//! κ²    = Σ δ² (e² − σ_j²) / Σ δ⁴, κ ≥ 0         (δ > 0: growth per mm/s past the data)
//! ```
//!
//! with n₀ = [`SHRINK_ROWS`] and the floor [`NOISE_FLOOR`] (the encoder's quantization, the
//! drive's current noise). The predictive σ at feed v is then
//!
//! ```text
//! σ(v)² = σ_j² (1 + φᵀM⁻¹φ) + κ² max(0, v − v_hi,j)²
//! ```
//!
//! so the bound is narrow where the point has been measured and widens, at the rate the
//! replay showed, as the optimizer asks for feeds that point has never run: the trust
//! region in feed is priced, not imposed. Eq. 10's largest per-point RMS, which the paper
//! uses, carried every point's bound at the noisiest point's width (on the sample finishing
//! passes 3–4.5 µm against a typical 1.3 µm); per-point σ without the extrapolation term
//! covered only 92–98 % of the measured points, as the models were asked about feeds never
//! logged.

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

/// n₀: how many residual rows the class's pooled noise counts for in a point's estimate
/// (two logs' worth at the default five augmented rows per sample point).
pub(super) const SHRINK_ROWS: f64 = 10.0;

/// One replay residual: sample point j, residual e, feed v (mm/s) and δ, how far v lay above
/// the highest feed the model had been trained on there (mm/s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Residual {
    /// The replayed log (an index into the store's logs).
    log: usize,
    /// How many logs the model that predicted it was trained on.
    trained_on: usize,
    j: usize,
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

    /// Records residual `e` of quantity `q` at point `j` and feed `feed_mm_s`, that feed
    /// `beyond_mm_s` above the highest the model had been trained on there (0 when within).
    pub(super) fn add(
        &mut self,
        q: usize,
        (log, trained_on, j): (usize, usize, usize),
        e: f64,
        (feed_mm_s, beyond_mm_s): (f64, f64),
    ) {
        if [e, feed_mm_s, beyond_mm_s].iter().all(|v| v.is_finite()) {
            self.rows[q].push(Residual {
                log,
                trained_on,
                j,
                e,
                feed_mm_s,
                beyond_mm_s: beyond_mm_s.max(0.0),
            });
        }
    }

    /// The RMS of every residual of quantity `q`.
    pub(super) fn rms_all(&self, q: usize) -> Option<f64> {
        let r = &self.rows[q];
        (!r.is_empty()).then(|| (r.iter().map(|r| r.e * r.e).sum::<f64>() / r.len() as f64).sqrt())
    }

    /// The noise estimate of quantity `q` over `n_points` sample points (module docs); none
    /// without residuals.
    fn estimate(&self, q: usize, n_points: usize, min_trained_on: usize) -> Option<Noise> {
        let rows: Vec<Residual> = self.rows[q]
            .iter()
            .filter(|r| r.trained_on >= min_trained_on)
            .copied()
            .collect();
        if rows.is_empty() {
            return None;
        }
        let inside: Vec<&Residual> = rows.iter().filter(|r| r.beyond_mm_s == 0.0).collect();
        // With no residual inside the trained feeds, the noise is read off all of them,
        // extrapolation included: the conservative reading of what little is known.
        let fit_rows: Vec<&Residual> = if inside.is_empty() {
            rows.iter().collect()
        } else {
            inside
        };
        let (base_sq, per_feed_sq) = fit_variance(&fit_rows);
        let mut noise = Noise {
            base_sq,
            per_feed_sq,
            scale: vec![1.0; n_points],
            beyond_per_mm_s: 0.0,
            floor: NOISE_FLOOR[q],
        };
        // Eq. 10 read per log: the worst replayed log's mean square about the class's
        // variance curve. Passes differ as wholes (a new level meets new stock, the first
        // pass of a class at a new feed), so the worst pass so far, not the worst point,
        // sets the margin.
        // As a ratio of sums (Σe² / ΣV(v) per log), so that rows where the curve is small
        // (slow corners) do not weigh more than the rest.
        let mut per_log: Vec<(usize, f64, f64)> = Vec::new();
        for r in &fit_rows {
            let (e2, v) = (r.e * r.e, noise.class_variance(r.feed_mm_s));
            match per_log.iter_mut().find(|l| l.0 == r.log) {
                Some(l) => {
                    l.1 += e2;
                    l.2 += v;
                }
                None => per_log.push((r.log, e2, v)),
            }
        }
        let worst = per_log
            .iter()
            .map(|&(_, e2, v)| e2 / v)
            .fold(1.0f64, f64::max);
        noise.scale = vec![worst.sqrt(); n_points];
        let (mut num, mut den) = (0.0, 0.0);
        for r in rows.iter().filter(|r| r.beyond_mm_s > 0.0) {
            let s = noise.sigma_eta(r.j, r.feed_mm_s).0;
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
    if !(det > 1e-12 * n * sxx.max(1e-300)) {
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
    /// ρ_j per sample point: its residuals' RMS over the class's, shrunk towards 1.
    pub scale: Vec<f64>,
    /// κ, the growth of σ per mm/s of feed above the highest trained feed (unit per mm/s).
    pub beyond_per_mm_s: f64,
    /// The measurement's own noise (`NOISE_FLOOR`), unit.
    pub floor: f64,
}

impl Noise {
    /// The noise of quantity `q` from the residuals of the pass's class, else of all the
    /// table's, else the settings' initial σ_η without an extrapolation price.
    pub(super) fn of(
        q: usize,
        (of_class, all): (&Residuals, &Residuals),
        initial: f64,
        (n_points, trained_on): (usize, usize),
    ) -> Noise {
        let like = trained_on.min(MIN_TRAINED_ON);
        of_class
            .estimate(q, n_points, like)
            .or_else(|| of_class.estimate(q, n_points, 0))
            .or_else(|| all.estimate(q, n_points, like))
            .or_else(|| all.estimate(q, n_points, 0))
            .unwrap_or(Noise {
                base_sq: initial * initial,
                per_feed_sq: 0.0,
                scale: vec![1.0; n_points],
                beyond_per_mm_s: 0.0,
                floor: NOISE_FLOOR[q],
            })
    }

    fn class_variance(&self, feed_mm_s: f64) -> f64 {
        (self.base_sq + self.per_feed_sq * feed_mm_s * feed_mm_s).max(self.floor * self.floor)
    }

    /// σ_η of point `j` at `feed_mm_s` and its derivative per mm/s.
    pub(super) fn sigma_eta(&self, j: usize, feed_mm_s: f64) -> (f64, f64) {
        let rho = self.scale.get(j).copied().unwrap_or(1.0);
        let var = self.base_sq + self.per_feed_sq * feed_mm_s * feed_mm_s;
        let s = rho * var.sqrt();
        if s <= self.floor || !s.is_finite() {
            return (self.floor, 0.0);
        }
        (s, rho * self.per_feed_sq * feed_mm_s / var.sqrt())
    }

    /// The predictive band of point `j` at `feed_mm_s` from `unit`, the posterior's band
    /// fitted with σ_η = 1: σ = σ_η(v) √(1 + φᵀM⁻¹φ), widened past `feed_hi_mm_s` (module
    /// docs).
    pub(super) fn band(&self, unit: Band, j: usize, feed_mm_s: f64, feed_hi_mm_s: f64) -> Band {
        if !unit.sigma.is_finite() {
            return unit;
        }
        let (s, ds) = self.sigma_eta(j, feed_mm_s);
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

    #[test]
    fn points_keep_their_own_noise_shrunk_towards_the_class() {
        let mut r = Residuals::new(3);
        // Point 0 quiet (2 µm), point 1 loud (6 µm), 40 rows each; point 2 has none.
        for k in 0..40 {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            r.add(CONTOUR, 0, 2.0 * sign, 0.0);
            r.add(CONTOUR, 1, 6.0 * sign, 0.0);
        }
        let n = r.estimate(CONTOUR).unwrap();
        let pooled = ((4.0 + 36.0) / 2.0f64).sqrt();
        assert!((n.pooled - pooled).abs() < 1e-12);
        let own = |s: f64| ((40.0 * s * s + SHRINK_ROWS * pooled * pooled) / 50.0).sqrt();
        assert!((n.sigma[0] - own(2.0)).abs() < 1e-12);
        assert!((n.sigma[1] - own(6.0)).abs() < 1e-12);
        assert!((n.sigma[2] - pooled).abs() < 1e-12);
        assert!(n.sigma[0] < n.pooled && n.pooled < n.sigma[1]);
        assert_eq!(n.beyond_per_mm_s, 0.0);
        assert!(r.estimate(TORQUE).is_none());
    }

    #[test]
    fn the_floor_holds_and_extrapolation_is_priced_from_its_residuals() {
        let mut r = Residuals::new(1);
        for _ in 0..20 {
            r.add(CONTOUR, 0, 0.1, 0.0);
        }
        // Past the data the error grows 0.5 µm per mm/s (exactly, for the test).
        for d in [2.0, 4.0, 8.0] {
            r.add(CONTOUR, 0, 0.5 * d, d);
        }
        let n = r.estimate(CONTOUR).unwrap();
        assert_eq!(n.sigma[0], NOISE_FLOOR[CONTOUR]);
        let s2 = NOISE_FLOOR[CONTOUR].powi(2);
        let want = ((4.0 * (1.0 - s2) + 16.0 * (4.0 - s2) + 64.0 * (16.0 - s2))
            / (16.0 + 256.0 + 4096.0))
            .sqrt();
        assert!((n.beyond_per_mm_s - want).abs() < 1e-12, "{n:?}");
        // Non-finite residuals are ignored.
        r.add(CONTOUR, 0, f64::NAN, 0.0);
        assert_eq!(r.estimate(CONTOUR).unwrap(), n);
    }

    #[test]
    fn widening_starts_at_the_highest_trained_feed_with_its_derivative() {
        let band = Band {
            mean: 5.0,
            sigma: 2.0,
            d_mean_d_feed: 0.3,
            d_sigma_d_feed: 0.01,
        };
        assert_eq!(widen(band, 9.0, 10.0, 0.5), band);
        assert_eq!(widen(band, 12.0, 10.0, 0.0), band);
        let w = |v: f64| widen(band_at(band, v), v, 10.0, 0.5);
        let b = w(14.0);
        assert!((b.sigma - 2.04f64.hypot(2.0)).abs() < 1e-12, "{b:?}");
        assert_eq!(b.mean, band.mean + 0.3 * 4.0);
        let h = 1e-6;
        let ds = (w(14.0 + h).sigma - w(14.0 - h).sigma) / (2.0 * h);
        assert!((ds - b.d_sigma_d_feed).abs() < 1e-6, "{ds} {b:?}");
    }

    /// `band` moved to feed `v` along its own derivatives (from v = 10).
    fn band_at(band: Band, v: f64) -> Band {
        Band {
            mean: band.mean + band.d_mean_d_feed * (v - 10.0),
            sigma: band.sigma + band.d_sigma_d_feed * (v - 10.0),
            ..band
        }
    }
}
