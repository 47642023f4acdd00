//! The synthetic model the optimizer and fit benchmarks share.

use feedopt::geom::passes::Pass;
use feedopt::learn::{Band, PointPrediction, Predictor};

/// A model like the twin's regime: contour error grows with feed² and curvature, so that it
/// binds on the tight curves of finishing passes; torque stays under its limit.
pub struct Model {
    points: Vec<f64>,
    curvature: Vec<f64>,
}

impl Model {
    pub fn new(pass: &Pass) -> Model {
        let l = pass.path.length();
        let points: Vec<f64> = (0..=100).map(|k| l * k as f64 / 100.0).collect();
        let curvature = points
            .iter()
            .map(|&s| pass.path.curvature(s).abs())
            .collect();
        Model { points, curvature }
    }
}

impl Predictor for Model {
    fn points_s_mm(&self) -> &[f64] {
        &self.points
    }
    fn predict(&self, j: usize, v: f64) -> PointPrediction {
        let g = 0.05 * (1.0 + 20.0 * self.curvature[j]);
        let m = g * v * v;
        PointPrediction {
            contour_error_um: Band {
                mean: m,
                sigma: 0.1 * m + 0.5,
                d_mean_d_feed: 2.0 * g * v,
                d_sigma_d_feed: 0.2 * g * v,
            },
            torque_nm: Band {
                mean: 0.02 + 0.002 * v,
                sigma: 0.002,
                d_mean_d_feed: 0.002,
                d_sigma_d_feed: 0.0,
            },
        }
    }
}
