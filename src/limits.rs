//! The limits a pass is machined under: kinematic (Eq. 33), spindle torque (Eq. 34) and
//! contour error per pass class (Eq. 35). They live in the `limits` section of a machine file
//! (`samples/nomad3.json`); every field defaults to the paper's value, and every value must
//! lie in the range a CNC mill plausibly has ([`RANGES`], each with its reason), so that a
//! unit mistake is refused instead of planned for.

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

/// The range a limit of a CNC mill plausibly takes, and why: a machine file's value outside
/// it is a typing error (a feed in mm/min, a jerk in m/s³), not a machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitRange {
    /// The key in the machine file's `limits` section (`contour_error.` before a class).
    pub name: &'static str,
    /// The unit, as the message prints it (empty for a share).
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    pub reason: &'static str,
}

/// Every limit's plausible range, in the order [`Limits::validate`] checks them.
pub const RANGES: [LimitRange; 8] = [
    LimitRange {
        name: "feed_mm_s",
        unit: " mm/s",
        min: 0.1,
        max: 500.0,
        reason: "from a creep feed of 6 mm/min to 30 m/min, a fast machining centre's",
    },
    LimitRange {
        name: "acc_mm_s2",
        unit: " mm/s²",
        min: 10.0,
        max: 20_000.0,
        reason: "up to 2 g, what fast machining centres reach",
    },
    LimitRange {
        name: "jerk_mm_s3",
        unit: " mm/s³",
        min: 1000.0,
        max: 1e9,
        reason: "real machines run 10⁴–10⁶; up to 10⁹, which is no jerk limit at all, for comparisons with acceleration-only planners",
    },
    LimitRange {
        name: "torque_nm",
        unit: " N·m",
        min: 0.001,
        max: 1000.0,
        reason: "from an engraving spindle to a large machining centre",
    },
    LimitRange {
        name: "contour_error.roughing_um",
        unit: " µm",
        min: 0.5,
        max: 5000.0,
        reason: "from the finest encoders' resolution to 5 mm, no longer a contour tolerance",
    },
    LimitRange {
        name: "contour_error.semi_finishing_um",
        unit: " µm",
        min: 0.5,
        max: 5000.0,
        reason: "from the finest encoders' resolution to 5 mm, no longer a contour tolerance",
    },
    LimitRange {
        name: "contour_error.finishing_um",
        unit: " µm",
        min: 0.5,
        max: 5000.0,
        reason: "from the finest encoders' resolution to 5 mm, no longer a contour tolerance",
    },
    LimitRange {
        name: "conservative_fraction",
        unit: "",
        min: 0.05,
        max: 0.8,
        reason: "a share of the kinematic limits; below 0.05 the conservative profile crawls, above 0.8 the backup has no room to brake within the limits",
    },
];

/// A limit outside its plausible range (or not a number).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "limit `{}` must be from {} to {}{} ({}), got {value}",
    range.name,
    range.min,
    range.max,
    range.unit,
    range.reason
)]
pub struct LimitError {
    pub range: LimitRange,
    pub value: f64,
}

/// A `limits` section that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitsError {
    /// Not of the section's form (a wrong type, an unknown key).
    #[error("limits: {0}")]
    Json(String),
    #[error(transparent)]
    Range(#[from] LimitError),
}

/// The limits a machine file gives, with the keys it left out (which took the paper's values).
#[derive(Debug, Clone, PartialEq)]
pub struct MachineLimits {
    pub limits: Limits,
    /// Keys of [`RANGES`] the file does not give, in that order.
    pub defaulted: Vec<&'static str>,
}

impl MachineLimits {
    /// One line naming the defaulted limits and their values, `None` when the file gives all.
    pub fn defaults_note(&self) -> Option<String> {
        if self.defaulted.is_empty() {
            return None;
        }
        let values = self.limits.values();
        let taken: Vec<String> = self
            .defaulted
            .iter()
            .filter_map(|name| {
                let i = RANGES.iter().position(|r| r.name == *name)?;
                Some(format!("{name} = {}{}", values[i], RANGES[i].unit))
            })
            .collect();
        Some(format!(
            "the machine file's limits leave out {}; the paper's values are used: {}",
            self.defaulted.len(),
            taken.join(", ")
        ))
    }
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

    /// The limits in the order of [`RANGES`].
    fn values(&self) -> [f64; 8] {
        [
            self.feed_mm_s,
            self.acc_mm_s2,
            self.jerk_mm_s3,
            self.torque_nm,
            self.contour_error.roughing_um,
            self.contour_error.semi_finishing_um,
            self.contour_error.finishing_um,
            self.conservative_fraction,
        ]
    }

    /// Checks that every limit is within its plausible range ([`RANGES`]), naming the first
    /// that is not.
    pub fn validate(&self) -> Result<(), LimitError> {
        for (range, value) in RANGES.into_iter().zip(self.values()) {
            // Written so that NaN fails.
            if !(value >= range.min && value <= range.max) {
                return Err(LimitError { range, value });
            }
        }
        Ok(())
    }

    /// The `limits` section of a machine file (JSON), checked; the paper's values where it
    /// has none, or leaves a key out.
    pub fn read_machine_json(value: &serde_json::Value) -> Result<MachineLimits, LimitsError> {
        let section = value.get("limits");
        let limits: Limits = match section {
            Some(section) => {
                // The section's `notes` (why each limit is what it is) are for its reader.
                let mut values = section.clone();
                if let Some(map) = values.as_object_mut() {
                    map.remove("notes");
                }
                serde_json::from_value(values).map_err(|e| LimitsError::Json(e.to_string()))?
            }
            None => Limits::default(),
        };
        limits.validate()?;
        let given = |name: &str| {
            let mut v = section;
            for key in name.split('.') {
                v = v.and_then(|v| v.get(key));
            }
            v.is_some()
        };
        let defaulted = RANGES
            .iter()
            .map(|r| r.name)
            .filter(|name| !given(name))
            .collect();
        Ok(MachineLimits { limits, defaulted })
    }

    /// [`Limits::read_machine_json`]'s limits alone, its error as text.
    pub fn from_machine_json(value: &serde_json::Value) -> Result<Limits, String> {
        Self::read_machine_json(value)
            .map(|m| m.limits)
            .map_err(|e| e.to_string())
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
        // Notes are read by people, not as limits.
        let l = Limits::from_machine_json(
            &serde_json::json!({"limits": {"feed_mm_s": 20.0, "notes": {"feed_mm_s": "why"}}}),
        )
        .unwrap();
        assert_eq!(l.feed_mm_s, 20.0);
    }

    #[test]
    fn implausible_limits_are_refused_with_their_range() {
        let e = Limits::from_machine_json(&serde_json::json!({"limits": {"feed_mm_s": 1e9}}))
            .unwrap_err();
        assert!(
            e.contains("`feed_mm_s` must be from 0.1 to 500 mm/s"),
            "{e}"
        );
        assert!(e.contains("got 1000000000"), "{e}");
        let l = Limits {
            conservative_fraction: 2.0,
            ..Limits::default()
        };
        let e = l.validate().unwrap_err().to_string();
        assert!(
            e.starts_with("limit `conservative_fraction` must be from 0.05 to 0.8 ("),
            "{e}"
        );
        assert!(e.ends_with("got 2"), "{e}");
        for (i, range) in RANGES.iter().enumerate() {
            let mut v = Limits::default().values();
            for bad in [range.min * 0.99, range.max * 1.01, f64::NAN, f64::INFINITY] {
                v[i] = bad;
                let e = from_values(v).validate().unwrap_err();
                assert_eq!(e.range.name, range.name);
            }
            for good in [range.min, range.max] {
                v[i] = good;
                assert_eq!(from_values(v).validate(), Ok(()), "{} = {good}", range.name);
            }
        }
        // The shipped machine files are within every range.
        for text in [
            include_str!("../samples/nomad3.json"),
            include_str!("../samples/stiff_fast.json"),
        ] {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            let m = Limits::read_machine_json(&v).unwrap();
            assert!(m.defaulted.is_empty(), "{:?}", m.defaulted);
            assert_eq!(m.defaults_note(), None);
        }
    }

    /// Limits from values in the order of [`RANGES`].
    fn from_values(v: [f64; 8]) -> Limits {
        Limits {
            feed_mm_s: v[0],
            acc_mm_s2: v[1],
            jerk_mm_s3: v[2],
            torque_nm: v[3],
            contour_error: ContourErrorLimits {
                roughing_um: v[4],
                semi_finishing_um: v[5],
                finishing_um: v[6],
            },
            conservative_fraction: v[7],
        }
    }

    #[test]
    fn defaulted_keys_are_listed() {
        let m = Limits::read_machine_json(&serde_json::json!({})).unwrap();
        assert_eq!(m.defaulted.len(), RANGES.len());
        let m = Limits::read_machine_json(&serde_json::json!({"limits": {
            "feed_mm_s": 20.0, "acc_mm_s2": 400.0, "torque_nm": 0.1,
            "contour_error": {"roughing_um": 40.0, "finishing_um": 10.0},
            "conservative_fraction": 0.5
        }}))
        .unwrap();
        assert_eq!(
            m.defaulted,
            ["jerk_mm_s3", "contour_error.semi_finishing_um"]
        );
        assert_eq!(m.limits.jerk_mm_s3, 25_000.0);
        let note = m.defaults_note().unwrap();
        assert!(
            note.ends_with("jerk_mm_s3 = 25000 mm/s³, contour_error.semi_finishing_um = 30 µm"),
            "{note}"
        );
    }
}
