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
            self.span.line,
            self.span.col,
            escape_unprintable(&self.message)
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
        // Binary garbage must not reach the terminal raw: control bytes are shown escaped,
        // and the caret counts the columns of the text as shown.
        let shown = |bytes: &[u8]| escape_unprintable(&String::from_utf8_lossy(bytes));
        let text = shown(&source[line_start..line_end]);
        if !text.trim().is_empty() {
            let prefix = format!("{:>5} | ", self.span.line);
            let _ = write!(out, "\n{prefix}{text}");
            let caret_col = shown(&source[line_start..start]).chars().count();
            let end = self.span.end().min(line_end).max(start);
            let width = shown(&source[start..end]).chars().count().max(1);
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

/// The text with tabs as single spaces (so the caret stays aligned) and every other control
/// character as an escape (`\x1b`, `\u{85}`), so that no raw terminal control reaches the
/// screen. Invalid UTF-8 has already become U+FFFD, which is printable.
pub fn escape_unprintable(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '\t' => out.push(' '),
            c if (c as u32) < 0x80 && c.is_control() => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            c if c.is_control() => {
                let _ = write!(out, "\\u{{{:x}}}", c as u32);
            }
            c => out.push(c),
        }
    }
    out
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

    #[test]
    fn render_escapes_control_bytes_and_keeps_the_caret_under_them() {
        // An escape sequence and a bell in binary garbage, then the offending word.
        let src = b"G1 \x1b[2J\x07 Q5\n";
        let d = Diagnostic::error(
            Span {
                start: 9,
                len: 2,
                line: 1,
                col: 10,
            },
            "unknown word 'Q' after \x1b",
        );
        let r = d.render("b.nc", src);
        assert!(!r.bytes().any(|b| b == 0x1b || b == 0x07), "{r:?}");
        assert_eq!(
            r,
            "b.nc:1:10: error: unknown word 'Q' after \\x1b\n    1 | G1 \\x1b[2J\\x07 Q5\n      |                ^^"
        );
    }
}
