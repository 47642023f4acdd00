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

/// n₀: how many residual rows the class's pooled noise counts for in a point's estimate
/// (two logs' worth at the default five augmented rows per sample point).
pub(super) const SHRINK_ROWS: f64 = 10.0;

/// Replay residuals of one set of logs, per quantity and sample point.
#[derive(Debug, Clone)]
pub(super) struct Residuals {
    /// Σe² and the count of the rows within the trained feeds (δ = 0).
    inside_ss: [Vec<f64>; 2],
    inside_n: [Vec<usize>; 2],
    /// The rows above the trained feeds: (j, e, δ mm/s).
    beyond: [Vec<(usize, f64, f64)>; 2],
}

impl Residuals {
    pub(super) fn new(n_points: usize) -> Self {
        Residuals {
            inside_ss: [vec![0.0; n_points], vec![0.0; n_points]],
            inside_n: [vec![0; n_points], vec![0; n_points]],
            beyond: [Vec::new(), Vec::new()],
        }
    }

    /// Records residual `e` of quantity `q` at point `j`, its feed `beyond_mm_s` above the
    /// highest the model had been trained on there (0 when within).
    pub(super) fn add(&mut self, q: usize, j: usize, e: f64, beyond_mm_s: f64) {
        if !(e.is_finite() && beyond_mm_s.is_finite()) || j >= self.inside_n[q].len() {
            return;
        }
        if beyond_mm_s > 0.0 {
            self.beyond[q].push((j, e, beyond_mm_s));
        } else {
            self.inside_ss[q][j] += e * e;
            self.inside_n[q][j] += 1;
        }
    }

    fn is_empty(&self, q: usize) -> bool {
        self.beyond[q].is_empty() && self.inside_n[q].iter().all(|&n| n == 0)
    }

    /// The RMS of every residual of quantity `q`, within and beyond the trained feeds.
    pub(super) fn rms_all(&self, q: usize) -> Option<f64> {
        let n = self.inside_n[q].iter().sum::<usize>() + self.beyond[q].len();
        let ss = self.inside_ss[q].iter().sum::<f64>()
            + self.beyond[q].iter().map(|&(_, e, _)| e * e).sum::<f64>();
        (n > 0).then(|| (ss / n as f64).sqrt())
    }

    /// The noise estimate of quantity `q` (module docs); none without residuals.
    fn estimate(&self, q: usize) -> Option<Noise> {
        if self.is_empty(q) {
            return None;
        }
        let floor = NOISE_FLOOR[q];
        let n: usize = self.inside_n[q].iter().sum();
        let ss: f64 = self.inside_ss[q].iter().sum();
        // With no residual inside the trained feeds the pooled noise is all the residuals',
        // extrapolation included: the conservative reading of what little is known.
        let pooled = if n > 0 {
            (ss / n as f64).sqrt()
        } else {
            self.rms_all(q).unwrap_or(floor)
        }
        .max(floor);
        let sigma: Vec<f64> = (0..self.inside_n[q].len())
            .map(|j| {
                let v = (self.inside_ss[q][j] + SHRINK_ROWS * pooled * pooled)
                    / (self.inside_n[q][j] as f64 + SHRINK_ROWS);
                v.sqrt().max(floor)
            })
            .collect();
        let (mut num, mut den) = (0.0, 0.0);
        for &(j, e, d) in &self.beyond[q] {
            let s = sigma.get(j).copied().unwrap_or(pooled);
            num += d * d * (e * e - s * s);
            den += d.powi(4);
        }
        let kappa2 = if den > 0.0 { (num / den).max(0.0) } else { 0.0 };
        Some(Noise {
            sigma,
            pooled,
            beyond_per_mm_s: kappa2.sqrt(),
        })
    }
}

/// The noise of one quantity's models on one pass.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Noise {
    /// σ_η per sample point j, in the quantity's unit.
    pub sigma: Vec<f64>,
    /// s_c, the pooled noise the points are shrunk towards.
    pub pooled: f64,
    /// κ, the growth of σ per mm/s of feed above the highest trained feed (unit per mm/s).
    pub beyond_per_mm_s: f64,
}

impl Noise {
    /// The noise of quantity `q` from the residuals of the pass's class, else of all the
    /// table's, else the settings' initial σ_η without an extrapolation price.
    pub(super) fn of(
        q: usize,
        of_class: &Residuals,
        all: &Residuals,
        initial: f64,
        n_points: usize,
    ) -> Noise {
        of_class
            .estimate(q)
            .or_else(|| all.estimate(q))
            .unwrap_or(Noise {
                sigma: vec![initial; n_points],
                pooled: initial,
                beyond_per_mm_s: 0.0,
            })
    }
}

/// `band` (the posterior's, at feed `feed_mm_s`) with the extrapolation term
/// κ max(0, v − v_hi) added to σ in quadrature, and its feed derivative.
pub(super) fn widen(band: Band, feed_mm_s: f64, feed_hi_mm_s: f64, kappa: f64) -> Band {
    let d = feed_mm_s - feed_hi_mm_s;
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
