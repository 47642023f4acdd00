//! Bayesian linear regression of one quantity at one sample point (paper Eq. 5–6, 11, 13–14).
//!
//! # Model
//!
//! y = φᵀβ + η, η ~ N(0, σ_η²), prior β ~ N(0, σ_β² I) with σ_β² = r σ_η², r the fixed
//! prior-to-noise variance ratio. The features are scaled, φ_i = φ_raw,i / c_i, with c_i the
//! root mean square of feature i over the training rows of all sample points of the model set,
//! so that one prior means the same for every feature whatever its unit. Scaling only, no
//! centering: the model stays the paper's φᵀβ (an intercept is a feature one may add).
//!
//! With Φ the n×p matrix of scaled training features and y the targets, Eq. 11 becomes
//!
//! ```text
//! Σ⁻¹ = I/(r σ_η²) + ΦᵀΦ/σ_η² = M/σ_η²,   M = I/r + ΦᵀΦ
//! μ   = Σ Φᵀy/σ_η² = M⁻¹ Φᵀy
//! ```
//!
//! so the posterior mean is a ridge regression that does not depend on σ_η, and the posterior
//! covariance is σ_η² M⁻¹. M is symmetric positive definite for any data (r > 0), so it is
//! factored by Cholesky, M = LLᵀ, and every M⁻¹v is two triangular solves; no inverse is
//! formed. With no rows, M = I/r and μ = 0: the prior comes back.
//!
//! Prediction at φ (Eq. 13 with σ_η² where the paper prints σ_η, see METHOD.md):
//!
//! ```text
//! mean = φᵀμ,   σ² = φᵀΣφ + σ_η² = σ_η² (φᵀM⁻¹φ + 1)
//! d mean/dv = μᵀφ',   dσ/dv = σ_η² (M⁻¹φ)ᵀφ' / σ
//! ```
//!
//! where φ' = dφ/dv is the scaled derivative of the features with respect to the feed v
//! (each feature is linear in v: the feed itself, 1; the feed times a geometric factor,
//! that factor; the geometry alone, 0).

use super::Band;
use nalgebra::{DMatrix, DVector};

/// Sufficient statistics of raw (unscaled) training rows: ΦᵀΦ, Φᵀy, n.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    pub n: usize,
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
}

impl Stats {
    pub fn new(p: usize) -> Stats {
        Stats {
            n: 0,
            a: DMatrix::zeros(p, p),
            b: DVector::zeros(p),
        }
    }

    /// Adds one row. Rows with a non-finite value are ignored.
    pub fn add(&mut self, phi: &[f64], y: f64) {
        if phi.len() != self.b.len() || !y.is_finite() || phi.iter().any(|v| !v.is_finite()) {
            return;
        }
        let v = DVector::from_column_slice(phi);
        self.a.ger(1.0, &v, &v, 1.0);
        self.b.axpy(y, &v, 1.0);
        self.n += 1;
    }

    pub fn merge(&mut self, other: &Stats) {
        if other.b.len() == self.b.len() {
            self.a += &other.a;
            self.b += &other.b;
            self.n += other.n;
        }
    }
}

/// Feature scales c_i: the RMS of each feature over all rows of `stats` (1 for a feature that
/// is zero on every row, or when there are no rows).
pub fn scales(stats: &[Stats], p: usize) -> Vec<f64> {
    let n: usize = stats.iter().map(|s| s.n).sum();
    (0..p)
        .map(|i| {
            let ss: f64 = stats
                .iter()
                .filter(|s| s.a.nrows() == p)
                .map(|s| s.a[(i, i)])
                .sum();
            let c = if n > 0 { (ss / n as f64).sqrt() } else { 0.0 };
            if c.is_finite() && c > 1e-12 { c } else { 1.0 }
        })
        .collect()
}

/// The posterior of one point's model.
#[derive(Debug, Clone)]
pub struct Posterior {
    scales: Vec<f64>,
    /// μ, in scaled feature space.
    mean: DVector<f64>,
    /// Cholesky factor of M = I/r + ΦᵀΦ (scaled).
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    sigma_eta: f64,
    /// Training rows.
    pub n: usize,
}

impl Posterior {
    /// The prior alone (no data).
    pub fn prior(scales: &[f64], ratio: f64, sigma_eta: f64) -> Posterior {
        Self::fit(&Stats::new(scales.len()), scales, ratio, sigma_eta)
    }

    /// The posterior after the rows summarized in `stats` (raw features), Eq. 11.
    pub fn fit(stats: &Stats, scales: &[f64], ratio: f64, sigma_eta: f64) -> Posterior {
        let p = scales.len();
        // Kept where I/r stays a well-scaled positive definite matrix (settings validate the
        // narrower range 1e-6..=1e6).
        let ratio = if ratio.is_finite() && ratio > 0.0 {
            ratio.clamp(1e-12, 1e12)
        } else {
            1.0
        };
        let sigma_eta = if sigma_eta.is_finite() && sigma_eta > 0.0 {
            sigma_eta
        } else {
            f64::MIN_POSITIVE.sqrt()
        };
        let prior_m = DMatrix::<f64>::identity(p, p) / ratio;
        let prior = || Posterior {
            scales: scales.to_vec(),
            mean: DVector::zeros(p),
            chol: nalgebra::Cholesky::new(prior_m.clone()).expect("I/r is positive definite"),
            sigma_eta,
            n: 0,
        };
        if stats.n == 0 || stats.b.len() != p {
            return prior();
        }
        // Scaled statistics: D⁻¹ A D⁻¹ and D⁻¹ b.
        let inv: DVector<f64> = DVector::from_iterator(p, scales.iter().map(|c| 1.0 / c));
        let a = DMatrix::from_fn(p, p, |i, j| stats.a[(i, j)] * inv[i] * inv[j]);
        let b = stats.b.component_mul(&inv);
        let m = &prior_m + a;
        match nalgebra::Cholesky::new(m) {
            Some(chol) => {
                let mean = chol.solve(&b);
                if mean.iter().all(|v| v.is_finite()) {
                    Posterior {
                        scales: scales.to_vec(),
                        mean,
                        chol,
                        sigma_eta,
                        n: stats.n,
                    }
                } else {
                    prior()
                }
            }
            // Only reachable with overflowing data: fall back to what is known, the prior.
            None => prior(),
        }
    }

    pub fn sigma_eta(&self) -> f64 {
        self.sigma_eta
    }

    /// The posterior mean weights for raw (unscaled) features: β_raw,i = μ_i / c_i.
    pub fn raw_weights(&self) -> Vec<f64> {
        self.mean
            .iter()
            .zip(&self.scales)
            .map(|(m, c)| m / c)
            .collect()
    }

    /// The predictive mean only, φᵀμ.
    pub fn mean_at(&self, phi_raw: &[f64]) -> f64 {
        phi_raw
            .iter()
            .zip(&self.scales)
            .zip(self.mean.iter())
            .map(|((v, c), m)| v / c * m)
            .sum()
    }

    /// Mean, σ and their derivatives with respect to the feed, `d_phi_raw` being dφ/dv of
    /// the raw features (empty: no feature depends on the feed).
    pub fn predict(&self, phi_raw: &[f64], d_phi_raw: &[f64]) -> Band {
        let p = self.scales.len();
        if phi_raw.len() != p || !(d_phi_raw.is_empty() || d_phi_raw.len() == p) {
            return Band {
                mean: f64::NAN,
                sigma: f64::INFINITY,
                ..Band::default()
            };
        }
        let phi = DVector::from_iterator(p, phi_raw.iter().zip(&self.scales).map(|(v, c)| v / c));
        let mean = phi.dot(&self.mean);
        let z = self.chol.solve(&phi);
        let q = phi.dot(&z).max(0.0);
        let s2 = self.sigma_eta * self.sigma_eta;
        let sigma = (s2 * (q + 1.0)).sqrt();
        let (mut d_mean, mut d_z) = (0.0, 0.0);
        for ((d, c), (m, zi)) in d_phi_raw
            .iter()
            .zip(&self.scales)
            .zip(self.mean.iter().zip(z.iter()))
        {
            d_mean += d / c * m;
            d_z += d / c * zi;
        }
        let d_sigma = s2 * d_z / sigma;
        Band {
            mean,
            sigma,
            d_mean_d_feed: d_mean,
            d_sigma_d_feed: d_sigma,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_data_gives_the_prior() {
        let sc = scales(&[], 3);
        assert_eq!(sc, vec![1.0; 3]);
        let post = Posterior::prior(&sc, 4.0, 0.5);
        let b = post.predict(&[1.0, 2.0, 0.0], &[1.0, 0.0, 0.0]);
        assert_eq!(b.mean, 0.0);
        // σ² = σ_η² (r |φ|² + 1) = 0.25 (4·5 + 1).
        assert!((b.sigma * b.sigma - 0.25 * 21.0).abs() < 1e-12, "{b:?}");
    }

    #[test]
    fn singular_and_tiny_data_stay_finite() {
        // One row; and many copies of one row (rank 1 in a 3-D model); and zero features.
        for rows in [1usize, 50] {
            let mut st = Stats::new(3);
            for _ in 0..rows {
                st.add(&[1.0, 1.0, 0.0], 2.0);
            }
            let sc = scales(std::slice::from_ref(&st), 3);
            let post = Posterior::fit(&st, &sc, 100.0, 0.1);
            for phi in [[1.0, 1.0, 0.0], [0.0, 0.0, 5.0], [1.0, -1.0, 1.0]] {
                let b = post.predict(&phi, &[1.0, 0.0, 0.0]);
                assert!(b.mean.is_finite() && b.sigma.is_finite() && b.sigma > 0.0);
                assert!(b.d_mean_d_feed.is_finite() && b.d_sigma_d_feed.is_finite());
            }
            // Along the unseen direction the prior variance is back.
            let far = post.predict(&[0.0, 0.0, 1.0], &[]);
            assert!((far.sigma * far.sigma - 0.01 * (100.0 + 1.0)).abs() < 1e-9);
        }
        let mut st = Stats::new(2);
        st.add(&[0.0, 0.0], 1.0);
        st.add(&[f64::NAN, 1.0], 1.0);
        assert_eq!(st.n, 1);
        let post = Posterior::fit(&st, &scales(std::slice::from_ref(&st), 2), 10.0, 1.0);
        assert_eq!(post.predict(&[1.0, 1.0], &[1.0, 0.0]).mean, 0.0);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let mut st = Stats::new(3);
        for k in 0..40 {
            let v = 2.0 + 0.3 * k as f64;
            let g = (k as f64 * 0.7).sin();
            st.add(
                &[v, g, 1.0],
                1.5 * v - 2.0 * g + 0.3 + 0.05 * (k as f64).cos(),
            );
        }
        let sc = scales(std::slice::from_ref(&st), 3);
        let post = Posterior::fit(&st, &sc, 10.0, 0.2);
        for v in [0.5, 5.0, 15.0, 40.0] {
            let f = |v: f64| post.predict(&[v, 0.3 * v, 1.0], &[1.0, 0.3, 0.0]);
            let h = 1e-5;
            let b = f(v);
            let dm = (f(v + h).mean - f(v - h).mean) / (2.0 * h);
            let ds = (f(v + h).sigma - f(v - h).sigma) / (2.0 * h);
            assert!(
                (dm - b.d_mean_d_feed).abs() < 1e-6 * (1.0 + dm.abs()),
                "{dm} {b:?}"
            );
            assert!(
                (ds - b.d_sigma_d_feed).abs() < 1e-6 * (1.0 + ds.abs()),
                "{ds} {b:?}"
            );
            let db = (f(v + h).bound() - f(v - h).bound()) / (2.0 * h);
            assert!((db - b.d_bound_d_feed()).abs() < 1e-5 * (1.0 + db.abs()));
        }
        // The weights come back near the truth.
        let w = post.raw_weights();
        assert!(
            (w[0] - 1.5).abs() < 0.05 && (w[1] + 2.0).abs() < 0.1,
            "{w:?}"
        );
    }
}
