//! LinuxCNC tool tables: `T1 P1 Z1.5 D0.125 ;comment`, one tool a line.
//!
//! # Units
//! The table's own values are in its `units` (LinuxCNC: the machine's units; its standalone
//! interpreter `rs274` reads them as inches). They are converted to mm here, once.

use super::{Tool, Units};
use std::collections::BTreeMap;

/// A malformed tool table line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ToolTableError {
    /// 1-based line of the table.
    pub line: usize,
    pub message: String,
}

/// Parses a LinuxCNC tool table. Only T (number), Z (length) and D (diameter) matter here; the
/// other words (P pocket, X/Y/A… offsets, I/J/Q lathe data) are accepted and ignored.
pub fn parse_tool_table(text: &str, units: Units) -> Result<BTreeMap<u32, Tool>, ToolTableError> {
    let mut tools = BTreeMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split(';').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let err = |message: String| ToolTableError {
            line: i + 1,
            message,
        };
        let (mut t, mut z, mut d) = (None, 0.0, 0.0);
        for word in line.split_whitespace() {
            let mut chars = word.chars();
            let letter = chars.next().unwrap_or(' ').to_ascii_uppercase();
            let value: f64 = chars
                .as_str()
                .parse()
                .map_err(|_| err(format!("'{word}' is not a letter followed by a number")))?;
            if !value.is_finite() {
                return Err(err(format!("'{word}' is not a finite number")));
            }
            match letter {
                'T' => {
                    if value < 0.0 || value.fract() != 0.0 || value > f64::from(u32::MAX) {
                        return Err(err(format!(
                            "tool number '{word}' is not a non-negative integer"
                        )));
                    }
                    t = Some(value as u32);
                }
                'Z' => z = value * units.mm(),
                'D' => {
                    if value < 0.0 {
                        return Err(err(format!("negative diameter '{word}'")));
                    }
                    d = value * units.mm();
                }
                _ => {}
            }
        }
        let t = t.ok_or_else(|| err("no T word (tool number)".into()))?;
        tools.insert(
            t,
            Tool {
                length_mm: z,
                diameter_mm: d,
            },
        );
    }
    Ok(tools)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_linuxcnc_tables() {
        let t =
            parse_tool_table("T1 P1 Z1.5 D0 ;a\n\nT2 P2 Z-0.5 D0.15748\n", Units::Inch).unwrap();
        assert_eq!(t[&1].length_mm, 1.5 * 25.4);
        assert!((t[&2].diameter_mm - 4.0).abs() < 1e-3);
        let e = parse_tool_table("T1 Z1\nP2 Zx\n", Units::Mm).unwrap_err();
        assert_eq!(e.line, 2);
    }
}
