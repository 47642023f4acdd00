//! Property tests of the parser: it never panics, prints every input back byte for byte,
//! parses its own output to the same tree, and accepts generated valid programs without
//! diagnostics.

use feedopt::syntax::{self, Program};
use proptest::prelude::*;

/// The properties every input must have, valid or not.
fn check_lossless(src: &[u8]) -> Result<Program, TestCaseError> {
    let prog = syntax::parse(src);
    let printed = prog.print();
    prop_assert!(printed == src, "print differs from the input");
    let again = syntax::parse(&printed);
    prop_assert!(again == prog, "parse(print(tree)) differs from the tree");
    Ok(prog)
}

/// Fragments that send the parser down its many branches: words, numbers in odd forms,
/// expressions and their pieces, comments, O-words, line ends, and the block-start specials.
fn fragment() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec![
        "G1",
        "g0",
        "X",
        "Y-",
        "Z+",
        ".",
        "1",
        "05",
        " ",
        "\t",
        "\n",
        "\r",
        "\r\n",
        "\r\r\n",
        "F100.",
        "N10.5",
        "[",
        "]",
        "#",
        "#<",
        ">",
        "<",
        "#<_g>",
        "##1",
        "=",
        "*",
        "**",
        "/",
        "+",
        "-",
        " mod ",
        " eq ",
        " and ",
        "xor",
        "sin",
        "atan",
        "[1]/[2]",
        "exists",
        "(",
        ")",
        "(MSG, hi)",
        ";",
        "%",
        "$",
        "$H",
        "?",
        "~",
        "!",
        "o100",
        "O<a b>",
        " sub",
        " call",
        " if",
        " endwhile",
        " do",
        "*71",
        "é",
        "\u{0}",
        "abs[",
        "fup",
        "E",
        "Q",
        "o",
        "O1234",
    ])
}

proptest! {
    #[test]
    fn arbitrary_bytes_round_trip(src in prop::collection::vec(any::<u8>(), 0..400)) {
        check_lossless(&src)?;
    }

    #[test]
    fn gcode_characters_round_trip(
        src in "[GXYZIJKFNOMSTPRgxyz0-9 .+\\-#\\[\\]()<>;*/%$=\r\n\t]{0,300}"
    ) {
        check_lossless(src.as_bytes())?;
    }

    #[test]
    fn expression_characters_round_trip(
        src in "[0-9.#<>\\[\\]+\\-*/ a-z_=]{0,120}(\r?\n[0-9.#<>\\[\\]+\\-*/ a-z_=]{0,120}){0,3}"
    ) {
        check_lossless(src.as_bytes())?;
    }

    #[test]
    fn fragment_soup_round_trips(parts in prop::collection::vec(fragment(), 0..80)) {
        check_lossless(parts.concat().as_bytes())?;
    }

    #[test]
    fn generated_programs_parse_cleanly(
        lines in prop::collection::vec(line(), 1..40),
        final_eol in prop::bool::weighted(0.8),
    ) {
        let mut src: String = lines.iter().map(|(body, eol)| format!("{body}{eol}")).collect();
        let (last, last_eol) = &lines[lines.len() - 1];
        // Also test a last line without a line end, as many files have.
        if !final_eol && !last.is_empty() {
            src.truncate(src.len() - last_eol.len());
        }
        let prog = check_lossless(src.as_bytes())?;
        prop_assert!(
            prog.diagnostics().is_empty(),
            "{:?}\nin:\n{}",
            prog.diagnostics().iter().map(|d| format!("{}:{}: {}", d.span.line, d.span.col, d.message)).collect::<Vec<_>>(),
            src
        );
        prop_assert_eq!(prog.lines().len(), lines.len());
    }
}

/// A number as CAM output and hand-written programs spell it: `1`, `1.`, `.5`, `-0.5`, `+1.`,
/// `15.000`.
fn number() -> impl Strategy<Value = String> {
    let sign = prop::sample::select(vec!["", "", "-", "+"]);
    let digits = prop_oneof![
        (0u32..100_000).prop_map(|i| i.to_string()),
        (0u32..100_000).prop_map(|i| format!("{i}.")),
        (0u32..10_000, "[0-9]{1,4}").prop_map(|(i, f)| format!("{i}.{f}")),
        "[0-9]{1,4}".prop_map(|f| format!(".{f}")),
    ];
    (sign, digits).prop_map(|(s, d)| format!("{s}{d}"))
}

fn unsigned() -> impl Strategy<Value = String> {
    number().prop_map(|n| n.trim_start_matches(['+', '-']).to_string())
}

fn param_name() -> impl Strategy<Value = String> {
    "_?[a-z][a-z0-9_]{0,8}( [a-z0-9]{1,3})?"
}

fn param() -> impl Strategy<Value = String> {
    prop_oneof![
        (1u32..5400).prop_map(|n| format!("#{n}")),
        param_name().prop_map(|n| format!("#<{n}>")),
        (1u32..30).prop_map(|n| format!("##{n}")),
    ]
}

/// An RS274/NGC expression, bracketed: atoms (numbers, parameters, functions, nested
/// brackets) joined by every binary operator, with optional spaces.
fn bracketed() -> impl Strategy<Value = String> {
    let leaf = prop_oneof![
        unsigned(),
        param(),
        param_name().prop_map(|n| format!("exists[#<{n}>]"))
    ];
    let atom = leaf.prop_recursive(3, 24, 4, |inner| {
        let func = prop::sample::select(vec![
            "abs", "acos", "asin", "cos", "exp", "fix", "fup", "ln", "round", "sin", "sqrt", "tan",
            "SIN",
        ]);
        let op = prop::sample::select(vec![
            "**", "*", "/", "+", "-", " mod ", " eq ", " ne ", " gt ", " ge ", " lt ", " le ",
            " and ", " or ", " xor ", " MOD ", " + ", " * ",
        ]);
        prop_oneof![
            (
                inner.clone(),
                prop::collection::vec((op, inner.clone()), 0..3)
            )
                .prop_map(|(first, rest)| {
                    let mut s = format!("[{first}");
                    for (op, a) in rest {
                        s.push_str(op);
                        s.push_str(&a);
                    }
                    s.push(']');
                    s
                }),
            (func, inner.clone()).prop_map(|(f, a)| format!("{f}[{a}]")),
            (inner.clone(), inner.clone()).prop_map(|(y, x)| format!("atan[{y}]/[{x}]")),
            inner.clone().prop_map(|a| format!("-{a}")),
            inner.prop_map(|a| format!("#[{a}]")),
        ]
    });
    (atom.clone(), prop::collection::vec(atom, 0..2)).prop_map(|(a, rest)| {
        let mut s = format!("[{a}");
        for b in rest {
            s.push_str(" + ");
            s.push_str(&b);
        }
        s.push(']');
        s
    })
}

/// A word value: mostly numbers, sometimes an expression or a parameter.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => number(),
        1 => bracketed(),
        1 => param(),
        1 => param().prop_map(|p| format!("-{p}")),
    ]
}

fn word() -> impl Strategy<Value = String> {
    let letter = prop::sample::select(vec![
        "G", "X", "Y", "Z", "I", "J", "K", "F", "M", "S", "T", "P", "R", "A", "E", "H", "D", "Q",
        "L",
    ]);
    // Blanks between letter and value are allowed (`Z  15.000`).
    let gap = prop::sample::select(vec!["", "", "", " ", "  "]);
    (letter, gap, value()).prop_map(|(l, g, v)| format!("{l}{g}{v}"))
}

fn comment() -> impl Strategy<Value = String> {
    prop_oneof![
        "\\([^()\r\n]{0,20}\\)",
        "\\((MSG|DEBUG|PRINT|msg), [^()\r\n]{0,12}\\)",
        ";[^\r\n]{0,20}",
        Just("(é ü — 工具)".to_string()),
    ]
}

/// A block of words with an optional line number, block delete, mid-block and trailing
/// comments, glued or spaced.
fn block() -> impl Strategy<Value = String> {
    let number = prop::option::of(prop_oneof![
        (0u32..100_000).prop_map(|n| format!("N{n}")),
        (0u32..1000, 1u32..10).prop_map(|(a, b)| format!("N{a}.{b}"))
    ]);
    let sep = prop::sample::select(vec![" ", " ", "\t", "", "  "]);
    (
        prop::bool::weighted(0.1),
        number,
        prop::collection::vec((word(), sep, prop::option::weighted(0.1, comment())), 1..7),
        prop::option::weighted(0.3, comment()),
        prop::option::weighted(0.1, 0u8..=255),
    )
        .prop_map(|(delete, n, words, trailing, checksum)| {
            let mut s = String::new();
            if delete {
                s.push('/');
            }
            if let Some(n) = n {
                s.push_str(&n);
                s.push(' ');
            }
            for (w, sep, c) in words {
                s.push_str(&w);
                if let Some(c) = c.filter(|c| c.starts_with('(')) {
                    s.push_str(&c);
                }
                s.push_str(sep);
            }
            if let Some(c) = checksum {
                s.push_str(&format!("*{c}"));
            }
            if let Some(c) = trailing {
                s.push_str(&c);
            }
            s
        })
}

fn oword() -> impl Strategy<Value = String> {
    let label = prop_oneof![
        (1u32..10_000).prop_map(|n| format!("o{n}")),
        param_name().prop_map(|n| format!("o<{n}>"))
    ];
    let form = prop_oneof![
        Just("sub".to_string()),
        Just("endsub".to_string()),
        bracketed().prop_map(|e| format!("endsub {e}")),
        prop::collection::vec(bracketed(), 0..4).prop_map(|a| format!("call {}", a.join(" "))),
        bracketed().prop_map(|e| format!("if {e}")),
        bracketed().prop_map(|e| format!("elseif {e}")),
        Just("else".to_string()),
        Just("endif".to_string()),
        bracketed().prop_map(|e| format!("while {e}")),
        Just("endwhile".to_string()),
        Just("do".to_string()),
        bracketed().prop_map(|e| format!("repeat {e}")),
        Just("endrepeat".to_string()),
        Just("return".to_string()),
        bracketed().prop_map(|e| format!("return {e}")),
        Just("break".to_string()),
        Just("continue".to_string()),
    ];
    (label, form, prop::option::weighted(0.2, comment()))
        .prop_map(|(l, f, c)| format!("{l} {f}{}", c.map(|c| format!(" {c}")).unwrap_or_default()))
}

/// One line: its text and its line end. A bare CR is left to the soups above, because a bare
/// CR before an empty LF-terminated line is one CRLF line end, which would merge two lines.
fn line() -> impl Strategy<Value = (String, &'static str)> {
    let body = prop_oneof![
        8 => block(),
        2 => (param(), prop_oneof![number(), bracketed(), param()]).prop_map(|(p, v)| format!("{p} = {v}")),
        1 => (param(), value()).prop_map(|(p, v)| format!("{p}={v}")),
        2 => oword(),
        2 => comment(),
        1 => Just(String::new()),
        1 => Just("%".to_string()),
        1 => prop_oneof![Just("$H".to_string()), Just("$X".to_string()), Just("$100=250.5 ; steps/mm".to_string()), Just("$J=G91 X1 F100".to_string()), Just("?".to_string())],
    ];
    let eol = prop::sample::select(vec!["\n", "\n", "\r\n", "\r\r\n"]);
    (body, prop::bool::weighted(0.15), eol)
        .prop_map(|(b, lower, e)| (if lower { b.to_lowercase() } else { b }, e))
}
