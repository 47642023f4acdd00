//! Learning: from measurement logs to per-point Bayesian models of contour error and spindle
//! torque (paper Sec. 2).
//!
//! This file holds the interface the optimizer consumes, [`Predictor`]: for one pass, the
//! constraint points along it and, at each, the predicted contour error and torque as functions
//! of the feed there, with their derivatives for the optimizer's linearization.
//!
//! The way there, in data-flow order:
//!
//! 1. [`log`] reads a measurement log (the twin's CSV, or any logger's through a
//!    [`ColumnMapping`]) into a [`Log`] of samples in s, mm and N·m.
//! 2. [`observe`] locates the samples on their pass, computes contour error (distance from the
//!    measured position to the pass) and feed, and reduces them to the 501 augmented training
//!    rows of an [`Observation`] (Eq. 12), each with its own features (Eq. 17–18).
//! 3. [`store`] keeps the observations of a part in a [`Store`] (versioned JSON with the part's
//!    fingerprint) and fits, per sample point s*_j, the Bayesian linear regressions of `blr`
//!    (Eq. 5–6, 11, 13–14) under one of two [`Strategy`]s, with the noise of Eq. 9–10; a
//!    [`PassPredictor`] is the result for one pass.
//!
//! ```no_run
//! # fn demo(an: &feedopt::geom::passes::Analysis, csv: &str) -> Result<(), Box<dyn std::error::Error>> {
//! use feedopt::learn::{Geometry, LearnSettings, Log, Predictor, Store, Strategy};
//! let geom = Geometry::new(an, &Default::default(), 3.175)?;
//! let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass)?;
//! store.add_log(&geom, 0, &Log::from_csv(csv)?, "pass0.csv")?;
//! let p = store.predictor(&geom, 1)?;
//! let bound_um = p.predict(0, 8.0).contour_error_um.bound();
//! let json = store.to_json(); // the CLI writes it atomically
//! # let _ = (bound_um, json); Ok(()) }
//! ```

/// A prediction of one quantity at one point for one feed: mean and standard deviation, with
/// their derivatives with respect to the feed (per mm/s). The credible bound is mean + 3σ
/// (Eq. 14). The unit is the quantity's (µm for contour error, N·m for torque).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Band {
    pub mean: f64,
    /// Predictive standard deviation, √(φᵀΣφ + σ_η²).
    pub sigma: f64,
    pub d_mean_d_feed: f64,
    pub d_sigma_d_feed: f64,
}

impl Band {
    /// Number of standard deviations in the credible bound (Eq. 14).
    pub const K_SIGMA: f64 = 3.0;

    /// The credible upper bound, mean + 3σ.
    pub fn bound(&self) -> f64 {
        self.mean + Self::K_SIGMA * self.sigma
    }

    /// d(bound)/d(feed), per mm/s.
    pub fn d_bound_d_feed(&self) -> f64 {
        self.d_mean_d_feed + Self::K_SIGMA * self.d_sigma_d_feed
    }

    /// `measured` standardized by the band, (measured − mean) / σ; not finite where σ is 0
    /// or not finite.
    pub fn z(&self, measured: f64) -> f64 {
        if self.sigma > 0.0 && self.sigma.is_finite() {
            (measured - self.mean) / self.sigma
        } else {
            f64::NAN
        }
    }

    /// The probability that a value of the band exceeds `limit`, read as a normal
    /// distribution (the reading behind the 3σ bound: 0.00135 at the bound); None where σ is
    /// not finite or the band is not a number.
    pub fn exceedance(&self, limit: f64) -> Option<f64> {
        if !(self.mean.is_finite() && self.sigma.is_finite() && self.sigma >= 0.0) {
            return None;
        }
        if self.sigma == 0.0 {
            return Some(if self.mean > limit { 1.0 } else { 0.0 });
        }
        let k = (limit - self.mean) / self.sigma;
        Some(0.5 * libm::erfc(k / std::f64::consts::SQRT_2))
    }
}

/// Predicted contour error (µm) and spindle torque (N·m) at one constraint point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointPrediction {
    pub contour_error_um: Band,
    pub torque_nm: Band,
}

/// What the optimizer needs to know about the process on one pass.
///
/// Implemented by the learned models (pass-to-pass and level-to-level) and, for evaluation
/// only, by an oracle built from the twin's measured response.
pub trait Predictor {
    /// The constraint points: arc length from the start of this pass's path, mm, ascending,
    /// each in [0, path length].
    fn points_s_mm(&self) -> &[f64];

    /// The prediction at constraint point `point` (an index into [`Predictor::points_s_mm`])
    /// when the tool passes it at `feed_mm_s`.
    fn predict(&self, point: usize, feed_mm_s: f64) -> PointPrediction;
}

mod blr;
pub mod log;
mod noise;
pub mod observe;
pub mod store;

pub use blr::{Posterior, Stats};
pub use log::{ColumnMapping, Log, LogError, LogSample};
pub use observe::{Aggregate, Geometry, LocateSettings, LogReport, Observation, TrainingRow};
pub use store::{
    Feature, FitReport, LearnSettings, PassPredictor, PointMeasurement, PredictionRms, Store,
    StoreError, Strategy, assign_eq12, prediction_rms,
};

/// Why learning cannot go on with the given part, pass or log.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    #[error("pass {pass} does not exist: the program has {passes} passes (0..{})", passes.saturating_sub(1))]
    NoSuchPass { pass: usize, passes: usize },
    #[error(
        "pass {pass} is in no matching table (an open pass, or a closed pass of no iso-contour family): it has no sample points to learn at"
    )]
    NotMatched { pass: usize },
    #[error("matching table: {0}")]
    Matching(crate::geom::matching::MatchError),
    #[error("features: {0}")]
    Features(crate::geom::features::FeatureError),
    #[error("log of the wrong pass or part for pass {pass}: {message}")]
    WrongPass { pass: usize, message: String },
    #[error("the log has no usable sample on pass {pass}: {why}")]
    NoData { pass: usize, why: String },
    #[error("this log of pass {pass} is already in the store (as {existing})")]
    Duplicate { pass: usize, existing: String },
    #[error("invalid learning settings: {0}")]
    Settings(String),
    #[error(transparent)]
    Store(#[from] StoreError),
}

#[cfg(test)]
mod tests {
    use super::Band;

    #[test]
    fn z_is_the_measurement_in_sigmas_above_the_mean() {
        let b = Band {
            mean: 4.0,
            sigma: 2.0,
            ..Band::default()
        };
        assert_eq!(b.z(10.0), 3.0);
        assert_eq!(b.z(b.bound()), Band::K_SIGMA);
        assert_eq!(b.z(3.0), -0.5);
        assert!(Band::default().z(1.0).is_nan());
    }

    #[test]
    fn exceedance_is_the_normal_tail_above_the_limit() {
        let b = Band {
            mean: 4.0,
            sigma: 2.0,
            ..Band::default()
        };
        let p = |limit: f64| b.exceedance(limit).unwrap();
        // At the 3σ bound, one sided: 1 − Φ(3) = 0.001349898…
        assert!(
            (p(b.bound()) - 0.001_349_898).abs() < 1e-9,
            "{}",
            p(b.bound())
        );
        assert!((p(4.0) - 0.5).abs() < 1e-15);
        // Φ(1) = 0.841344746…
        assert!((p(2.0) - 0.841_344_746).abs() < 1e-9);
        assert!(p(100.0) < 1e-300 && p(-100.0) == 1.0);
        let exact = Band { sigma: 0.0, ..b };
        assert_eq!(exact.exceedance(3.9), Some(1.0));
        assert_eq!(exact.exceedance(4.0), Some(0.0));
        let unknown = Band {
            sigma: f64::INFINITY,
            ..b
        };
        assert_eq!(unknown.exceedance(5.0), None);
    }
}
