//! The limits a pass is machined under: kinematic (Eq. 33), spindle torque (Eq. 34) and
//! contour error per pass class (Eq. 35). They live in the `limits` section of a machine file
//! (`samples/nomad3.json`); every field defaults to the paper's value.

use crate::geom::passes::PassClass;
use serde::{Deserialize, Serialize};

/// Contour-error limits per pass class, µm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContourErrorLimits {
    pub roughing_um: f64,
    pub semi_finishing_um: f64,
    pub finishing_um: f64,
}

impl Default for ContourErrorLimits {
    fn default() -> Self {
        ContourErrorLimits {
            roughing_um: 45.0,
            semi_finishing_um: 30.0,
            finishing_um: 15.0,
        }
    }
}

/// Kinematic and process limits. Kinematic limits apply to each axis and to the path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Feed, mm/s (Eq. 33: 15 mm/s).
    pub feed_mm_s: f64,
    /// Acceleration, mm/s² (Eq. 33: 500 mm/s²).
    pub acc_mm_s2: f64,
    /// Jerk, mm/s³ (Eq. 33: 25 m/s³ = 25 000 mm/s³).
    pub jerk_mm_s3: f64,
    /// Spindle torque, N·m (Eq. 34: 0.075 N·m).
    pub torque_nm: f64,
    /// Contour error per class (Eq. 35).
    pub contour_error: ContourErrorLimits,
    /// Share of the kinematic limits the conservative (backup) profile uses (paper: 0.4).
    pub conservative_fraction: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            feed_mm_s: 15.0,
            acc_mm_s2: 500.0,
            jerk_mm_s3: 25_000.0,
            torque_nm: 0.075,
            contour_error: ContourErrorLimits::default(),
            conservative_fraction: 0.4,
        }
    }
}

/// A limit that is not a positive finite number.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("limit `{name}` must be a positive finite number, got {value}")]
pub struct LimitError {
    pub name: &'static str,
    pub value: f64,
}

impl Limits {
    /// The contour-error limit of a class, µm. Passes of class `other` get the roughing limit.
    pub fn contour_error_um(&self, class: PassClass) -> f64 {
        match class {
            PassClass::Finishing => self.contour_error.finishing_um,
            PassClass::SemiFinishing => self.contour_error.semi_finishing_um,
            PassClass::Roughing | PassClass::Other => self.contour_error.roughing_um,
        }
    }

    /// The kinematic limits scaled by `fraction` (0.4 gives the conservative profile's);
    /// torque and contour-error limits stay as they are.
    pub fn scaled_kinematics(&self, fraction: f64) -> Limits {
        Limits {
            feed_mm_s: self.feed_mm_s * fraction,
            acc_mm_s2: self.acc_mm_s2 * fraction,
            jerk_mm_s3: self.jerk_mm_s3 * fraction,
            ..*self
        }
    }

    /// Checks that every limit is a positive finite number (the fraction at most 1).
    pub fn validate(&self) -> Result<(), LimitError> {
        let fields = [
            ("feed_mm_s", self.feed_mm_s),
            ("acc_mm_s2", self.acc_mm_s2),
            ("jerk_mm_s3", self.jerk_mm_s3),
            ("torque_nm", self.torque_nm),
            ("contour_error.roughing_um", self.contour_error.roughing_um),
            (
                "contour_error.semi_finishing_um",
                self.contour_error.semi_finishing_um,
            ),
            (
                "contour_error.finishing_um",
                self.contour_error.finishing_um,
            ),
            ("conservative_fraction", self.conservative_fraction),
        ];
        for (name, value) in fields {
            if !(value.is_finite() && value > 0.0)
                || (name == "conservative_fraction" && value > 1.0)
            {
                return Err(LimitError { name, value });
            }
        }
        Ok(())
    }

    /// The `limits` section of a machine file (JSON); defaults when it has none.
    pub fn from_machine_json(value: &serde_json::Value) -> Result<Limits, String> {
        let limits: Limits = match value.get("limits") {
            Some(section) => {
                serde_json::from_value(section.clone()).map_err(|e| format!("limits: {e}"))?
            }
            None => Limits::default(),
        };
        limits.validate().map_err(|e| e.to_string())?;
        Ok(limits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let l = Limits::from_machine_json(&serde_json::json!({})).unwrap();
        assert_eq!(l.feed_mm_s, 15.0);
        assert_eq!(l.contour_error_um(PassClass::Finishing), 15.0);
        let c = l.scaled_kinematics(l.conservative_fraction);
        assert!((c.acc_mm_s2 - 200.0).abs() < 1e-9);
        assert_eq!(c.torque_nm, 0.075);
    }

    #[test]
    fn partial_section_and_bad_values() {
        let l =
            Limits::from_machine_json(&serde_json::json!({"limits": {"feed_mm_s": 20.0}})).unwrap();
        assert_eq!(l.feed_mm_s, 20.0);
        assert_eq!(l.jerk_mm_s3, 25_000.0);
        let e = Limits::from_machine_json(&serde_json::json!({"limits": {"torque_nm": -1.0}}))
            .unwrap_err();
        assert!(e.contains("torque_nm"), "{e}");
        let e =
            Limits::from_machine_json(&serde_json::json!({"limits": {"fed": 1.0}})).unwrap_err();
        assert!(e.contains("fed"), "{e}");
    }
}
