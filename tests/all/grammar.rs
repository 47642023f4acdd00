//! `grammar/gcode.ebnf` against the parser: every `(* ok: … *)` example parses without a
//! diagnostic, every `(* bad: … *)` example gives one, all print back; and the grammar's rules
//! are all defined and all used.

use feedopt::syntax;
use std::collections::BTreeSet;

fn grammar() -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("grammar/gcode.ebnf");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// An example of the grammar file: whether it must parse cleanly, its bytes, its line.
struct Example {
    ok: bool,
    text: Vec<u8>,
    line: usize,
}

/// The example text with `\n`, `\r`, `\t`, `\\` and `\xNN` replaced by the bytes they stand
/// for.
fn unescape(s: &str, line: usize) -> Vec<u8> {
    let mut out = Vec::new();
    let mut rest = s.as_bytes();
    while let Some((&b, tail)) = rest.split_first() {
        rest = tail;
        if b != b'\\' {
            out.push(b);
            continue;
        }
        let (&e, tail) = rest
            .split_first()
            .unwrap_or_else(|| panic!("line {line}: '\\' at the end"));
        rest = tail;
        match e {
            b'n' => out.push(b'\n'),
            b'r' => out.push(b'\r'),
            b't' => out.push(b'\t'),
            b'\\' => out.push(b'\\'),
            b'x' => {
                let hex = std::str::from_utf8(&rest[..2]).unwrap();
                out.push(
                    u8::from_str_radix(hex, 16)
                        .unwrap_or_else(|_| panic!("line {line}: bad \\x{hex}")),
                );
                rest = &rest[2..];
            }
            _ => panic!("line {line}: unknown escape '\\{}'", e as char),
        }
    }
    out
}

fn examples(grammar: &str) -> Vec<Example> {
    let mut out = Vec::new();
    for (n, l) in grammar.lines().enumerate() {
        let l = l.trim();
        let Some(body) = l.strip_prefix("(* ").and_then(|b| b.strip_suffix(" *)")) else {
            continue;
        };
        let (ok, text) = if let Some(t) = body.strip_prefix("ok: ") {
            (true, t)
        } else if let Some(t) = body.strip_prefix("bad: ") {
            (false, t)
        } else {
            continue;
        };
        out.push(Example {
            ok,
            text: unescape(text, n + 1),
            line: n + 1,
        });
    }
    out
}

#[test]
fn examples_parse_as_the_grammar_says() {
    let examples = examples(&grammar());
    let good = examples.iter().filter(|e| e.ok).count();
    let bad = examples.len() - good;
    // So that the test fails if the file loses its examples.
    assert!(
        examples.len() >= 40 && good >= 20 && bad >= 20,
        "{good} ok and {bad} bad examples"
    );
    let mut failures = Vec::new();
    for e in &examples {
        let p = syntax::parse(&e.text);
        let shown = String::from_utf8_lossy(&e.text);
        if p.print() != e.text {
            failures.push(format!(
                "gcode.ebnf:{}: {shown:?} does not print back",
                e.line
            ));
        }
        let diags: Vec<String> = p
            .diagnostics()
            .iter()
            .map(|d| format!("{}:{}: {}", d.span.line, d.span.col, d.message))
            .collect();
        if e.ok && !diags.is_empty() {
            failures.push(format!(
                "gcode.ebnf:{}: ok example {shown:?} gives {diags:?}",
                e.line
            ));
        }
        if !e.ok && diags.is_empty() {
            failures.push(format!(
                "gcode.ebnf:{}: bad example {shown:?} gives no diagnostic",
                e.line
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The text without ISO 14977 comments, which nest.
fn strip_comments(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = String::new();
    let (mut i, mut depth) = (0, 0);
    while i < b.len() {
        if b[i..].starts_with(b"(*") {
            depth += 1;
            i += 2;
        } else if depth > 0 && b[i..].starts_with(b"*)") {
            depth -= 1;
            i += 2;
        } else {
            if depth == 0 {
                out.push(b[i] as char);
            }
            i += 1;
        }
    }
    assert_eq!(depth, 0, "unclosed comment in the grammar");
    out
}

/// The rules of the grammar: each defined name with the names its right-hand side uses.
fn rules(grammar: &str) -> Vec<(String, Vec<String>)> {
    let text = strip_comments(grammar);
    let mut rules = Vec::new();
    let mut current = String::new();
    let mut chars = text.chars();
    // Split at ';' outside terminals and special sequences, dropping both.
    while let Some(c) = chars.next() {
        match c {
            '"' | '\'' | '?' => {
                for d in chars.by_ref() {
                    if d == c {
                        break;
                    }
                }
                current.push(' ');
            }
            ';' => {
                rules.push(std::mem::take(&mut current));
            }
            _ => current.push(c),
        }
    }
    assert!(
        current.trim().is_empty(),
        "text after the last rule: {current:?}"
    );
    let normal = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    rules
        .iter()
        .map(|r| {
            let (lhs, rhs) = r
                .split_once('=')
                .unwrap_or_else(|| panic!("not a rule: {r:?}"));
            let used = rhs
                .split(|c: char| ",|[]{}()-".contains(c))
                .map(normal)
                .filter(|s| !s.is_empty())
                .collect();
            (normal(lhs), used)
        })
        .collect()
}

#[test]
fn every_rule_is_defined_once_and_used() {
    let rules = rules(&grammar());
    let mut defined = BTreeSet::new();
    for (name, _) in &rules {
        assert!(
            defined.insert(name.clone()),
            "rule {name:?} is defined twice"
        );
    }
    let used: BTreeSet<String> = rules.iter().flat_map(|(_, u)| u.iter().cloned()).collect();
    let undefined: Vec<_> = used.difference(&defined).collect();
    assert!(undefined.is_empty(), "used but not defined: {undefined:?}");
    let unused: Vec<_> = defined
        .iter()
        .filter(|d| *d != "program" && !used.contains(*d))
        .collect();
    assert!(unused.is_empty(), "defined but not used: {unused:?}");
    assert!(rules.len() > 30, "only {} rules", rules.len());
}
