//! Toolpath geometry.

pub mod engagement;
pub mod features;
pub mod matching;
pub mod passes;
pub mod path;
pub mod svg;

use serde::{Deserialize, Serialize};

/// A job file: the settings of pass analysis and of the learning features, as JSON
/// (`{"passes": {…}, "features": {…}}`, every field optional, defaults as documented on
/// [`passes::PassSettings`] and [`features::FeatureSettings`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Job {
    pub passes: passes::PassSettings,
    pub features: features::FeatureSettings,
}
