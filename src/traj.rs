//! Dense reference trajectories: the 1 kHz samples of tool position and spindle speed a
//! drive interface (or the twin) executes. The CSV form has a header of unit-suffixed names;
//! `t_s, x_mm, y_mm, z_mm, spindle_rpm` are required, others are kept by name.

use std::fmt::Write as _;

/// One sample of a reference trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrajSample {
    pub t_s: f64,
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    pub spindle_rpm: f64,
}

/// A reference trajectory with optional extra columns (e.g. `s`, `feed_mm_s`, predicted
/// bounds), each as long as `samples`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    pub samples: Vec<TrajSample>,
    pub extra: Vec<(String, Vec<f64>)>,
}

/// A trajectory file that cannot be read; `row` is the 1-based line of the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajError {
    #[error("line 1: the header lacks the column `{0}`")]
    MissingColumn(&'static str),
    #[error("line {row}: {message}")]
    Row { row: usize, message: String },
    #[error("the trajectory has no samples")]
    Empty,
}

const REQUIRED: [&str; 5] = ["t_s", "x_mm", "y_mm", "z_mm", "spindle_rpm"];

impl Trajectory {
    /// The values of an extra column, by name.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.extra
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    /// The CSV text: header, then one row per sample, numbers in Rust's shortest round-trip form.
    pub fn to_csv(&self) -> String {
        let mut out = String::with_capacity(64 * self.samples.len() + 64);
        out.push_str(&REQUIRED.join(","));
        for (name, _) in &self.extra {
            out.push(',');
            out.push_str(name);
        }
        out.push('\n');
        for (i, s) in self.samples.iter().enumerate() {
            let _ = write!(
                out,
                "{},{},{},{},{}",
                s.t_s, s.x_mm, s.y_mm, s.z_mm, s.spindle_rpm
            );
            for (_, values) in &self.extra {
                let _ = write!(out, ",{}", values[i]);
            }
            out.push('\n');
        }
        out
    }

    /// Reads the CSV form. Columns are found by header name (order free, `#` lines and blank
    /// lines skipped); every value must be a finite number. Checks of the time base and motion
    /// are the consumer's (see the twin).
    pub fn from_csv(text: &str) -> Result<Trajectory, TrajError> {
        let mut lines = text.lines().enumerate().filter(|(_, l)| {
            let l = l.trim();
            !l.is_empty() && !l.starts_with('#')
        });
        let Some((_, header)) = lines.next() else {
            return Err(TrajError::Empty);
        };
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut index = [0usize; 5];
        for (k, want) in REQUIRED.iter().enumerate() {
            index[k] = names
                .iter()
                .position(|n| n == want)
                .ok_or(TrajError::MissingColumn(want))?;
        }
        let extra_cols: Vec<usize> = (0..names.len()).filter(|c| !index.contains(c)).collect();
        let mut traj = Trajectory {
            samples: Vec::new(),
            extra: extra_cols
                .iter()
                .map(|&c| (names[c].to_string(), Vec::new()))
                .collect(),
        };
        let mut values = Vec::with_capacity(names.len());
        for (i, line) in lines {
            let row = i + 1;
            values.clear();
            for field in line.split(',') {
                let field = field.trim();
                let v: f64 = field.parse().map_err(|_| TrajError::Row {
                    row,
                    message: format!("`{field}` is not a number"),
                })?;
                if !v.is_finite() {
                    return Err(TrajError::Row {
                        row,
                        message: format!("`{field}` is not finite"),
                    });
                }
                values.push(v);
            }
            if values.len() != names.len() {
                return Err(TrajError::Row {
                    row,
                    message: format!("{} fields, the header has {}", values.len(), names.len()),
                });
            }
            traj.samples.push(TrajSample {
                t_s: values[index[0]],
                x_mm: values[index[1]],
                y_mm: values[index[2]],
                z_mm: values[index[3]],
                spindle_rpm: values[index[4]],
            });
            for (k, &c) in extra_cols.iter().enumerate() {
                traj.extra[k].1.push(values[c]);
            }
        }
        if traj.samples.is_empty() {
            return Err(TrajError::Empty);
        }
        Ok(traj)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_extra_columns() {
        let t = Trajectory {
            samples: vec![
                TrajSample {
                    t_s: 0.0,
                    x_mm: 1.0,
                    y_mm: 2.0,
                    z_mm: -1.5,
                    spindle_rpm: 10000.0,
                },
                TrajSample {
                    t_s: 0.001,
                    x_mm: 1.001,
                    y_mm: 2.0,
                    z_mm: -1.5,
                    spindle_rpm: 10000.0,
                },
            ],
            extra: vec![("feed_mm_s".into(), vec![0.0, 1.0])],
        };
        let back = Trajectory::from_csv(&t.to_csv()).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.column("feed_mm_s"), Some(&[0.0, 1.0][..]));
    }

    #[test]
    fn errors_name_the_line() {
        assert_eq!(
            Trajectory::from_csv("t_s,x_mm\n"),
            Err(TrajError::MissingColumn("y_mm"))
        );
        let e =
            Trajectory::from_csv("t_s,x_mm,y_mm,z_mm,spindle_rpm\n0,0,0,0,0\n0.001,NaN,0,0,0\n");
        assert!(matches!(e, Err(TrajError::Row { row: 3, .. })), "{e:?}");
        let e = Trajectory::from_csv("t_s,x_mm,y_mm,z_mm,spindle_rpm\n0,0,0\n");
        assert!(matches!(e, Err(TrajError::Row { row: 2, .. })), "{e:?}");
    }
}
