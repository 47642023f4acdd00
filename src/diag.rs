//! Diagnostics shared by the syntax and interpretation stages.
//!
//! A diagnostic is a severity, a span into the source and a message. Rendering adds the file
//! name and the offending source text, in the `file:line:col: error: message` form that editors
//! and CI log parsers understand.

use serde::Serialize;
use std::fmt::Write as _;

/// A region of the source: byte offset and length, plus the 1-based line and column of its
/// first byte. Columns count characters (UTF-8 scalar values), not bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub struct Span {
    /// Byte offset of the first byte.
    pub start: u32,
    /// Length in bytes.
    pub len: u32,
    /// 1-based line number.
    pub line: u32,
    /// 1-based column, in characters.
    pub col: u32,
}

impl Span {
    /// Byte offset one past the last byte.
    pub fn end(&self) -> usize {
        self.start as usize + self.len as usize
    }

    /// The byte range of the span.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.start as usize..self.end()
    }
}

/// How bad a diagnostic is. An error means the program cannot be used as it is (the CLI exits 1);
/// a warning means something was carried through that the user may want to look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    Error,
    Warning,
}

/// One message about one place of the source.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diagnostic {
    pub severity: Severity,
    pub span: Span,
    /// Lower-case, no trailing period; says what was found and what was expected.
    pub message: String,
}

impl Diagnostic {
    pub fn error(span: Span, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Error,
            span,
            message: message.into(),
        }
    }

    pub fn warning(span: Span, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Warning,
            span,
            message: message.into(),
        }
    }

    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }

    /// Renders `file:line:col: error: message`, then the source line and a caret line under the
    /// offending text. `source` is the whole program the span points into.
    pub fn render(&self, file: &str, source: &[u8]) -> String {
        let sev = match self.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        let mut out = format!(
            "{file}:{}:{}: {sev}: {}",
            self.span.line, self.span.col, self.message
        );
        let start = (self.span.start as usize).min(source.len());
        let line_start = source[..start]
            .iter()
            .rposition(|&b| b == b'\n' || b == b'\r')
            .map_or(0, |p| p + 1);
        let line_end = source[start..]
            .iter()
            .position(|&b| b == b'\n' || b == b'\r')
            .map_or(source.len(), |p| start + p);
        let text = String::from_utf8_lossy(&source[line_start..line_end]);
        // Tabs would misalign the caret; show them as single spaces.
        let text = text.replace('\t', " ");
        if !text.trim().is_empty() {
            let prefix = format!("{:>5} | ", self.span.line);
            let _ = write!(out, "\n{prefix}{text}");
            let caret_col = (self.span.col as usize).saturating_sub(1);
            let end = self.span.end().min(line_end).max(start);
            let width = String::from_utf8_lossy(&source[start..end])
                .chars()
                .count()
                .max(1);
            let _ = write!(
                out,
                "\n{:>5} | {}{}",
                "",
                " ".repeat(caret_col),
                "^".repeat(width)
            );
        }
        out
    }
}

/// Counts characters (UTF-8 scalar starts) in a byte slice; invalid bytes count as one each.
pub(crate) fn char_count(bytes: &[u8]) -> u32 {
    bytes.iter().filter(|&&b| (b & 0xC0) != 0x80).count() as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn render_points_at_the_offending_text() {
        let src = b"G1 X1\nG2 Q5 X1\n";
        let d = Diagnostic::error(
            Span {
                start: 9,
                len: 2,
                line: 2,
                col: 4,
            },
            "unknown word",
        );
        let r = d.render("a.nc", src);
        assert_eq!(
            r,
            "a.nc:2:4: error: unknown word\n    2 | G2 Q5 X1\n      |    ^^"
        );
    }
}
