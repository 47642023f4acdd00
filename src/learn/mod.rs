//! Learning: from measurement logs to per-point Bayesian models of contour error and spindle
//! torque (paper Sec. 2).
//!
//! This file holds the interface the optimizer consumes, [`Predictor`]: for one pass, the
//! constraint points along it and, at each, the predicted contour error and torque as functions
//! of the feed there, with their derivatives for the optimizer's linearization.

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
