//! The interpreter never panics, whatever the program: generated blocks mix every code family
//! with extreme values, O-word statements with random labels, and parameter arithmetic.

use feedopt::interp::{self, Settings};
use feedopt::syntax;
use proptest::prelude::*;

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        (-1000i32..1000).prop_map(|v| v.to_string()),
        (-100.0f64..100.0).prop_map(|v| format!("{v:.3}")),
        Just("0".to_string()),
        Just("-0.0001".to_string()),
        Just("1e308".replace("e308", "0000000000000000000000000000000")),
        Just("[1/0]".to_string()),
        Just("[sqrt[-1]]".to_string()),
        Just("#1".to_string()),
        Just("#<_a>".to_string()),
        Just("[#5420 + 1]".to_string()),
    ]
}

fn word() -> impl Strategy<Value = String> {
    let letter = prop::sample::select(b"GGGMXYZIJKRPQLFSTHDNE".to_vec());
    prop_oneof![
        4 => (letter, number()).prop_map(|(l, n)| format!("{}{n}", l as char)),
        1 => prop::sample::select(vec![
            "G0", "G1", "G2", "G3", "G4", "G10 L2 P2", "G10 L20 P1", "G10 L1 P3", "G17", "G18", "G19",
            "G20", "G21", "G28", "G30", "G28.1", "G41", "G42.1 D0", "G40", "G43 H1", "G43.1", "G49",
            "G53", "G54", "G59.3", "G73", "G74", "G80", "G81", "G82", "G83", "G84", "G85", "G86", "G88",
            "G89", "G33.1", "G90", "G91", "G90.1", "G91.1", "G92", "G92.1", "G92.2", "G92.3", "G93",
            "G94", "G95", "G98", "G99", "M2", "M3", "M5", "M6", "M99",
        ])
        .prop_map(str::to_string),
    ]
}

fn line() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => prop::collection::vec(word(), 1..6).prop_map(|w| w.join(" ")),
        1 => (0u8..4, prop::sample::select(vec![
            "sub", "endsub", "call [1] [2]", "if [#1 gt 0]", "elseif [1]", "else", "endif",
            "while [#1 lt 3]", "endwhile", "do", "repeat [3]", "endrepeat", "break", "continue",
            "return [5]",
        ]))
            .prop_map(|(l, k)| format!("o{} {k}", 100 + l)),
        1 => (1u8..5, number()).prop_map(|(p, n)| format!("#{p} = [#{p} + {n}]")),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn interpreting_never_panics(lines in prop::collection::vec(line(), 0..25)) {
        let src = lines.join("\n");
        let prog = syntax::parse(src.as_bytes());
        let settings = Settings { max_blocks: 5_000, max_segments: 20_000, ..Settings::default() };
        let out = interp::interpret(&prog, &settings);
        // Every segment is finite and every error names a line of the program.
        for s in &out.segments {
            prop_assert!(s.start.iter().chain(&s.end).all(|v| v.is_finite()), "{s:?}");
        }
        for d in &out.diagnostics {
            prop_assert!(d.span.line >= 1 && d.span.line as usize <= prog.lines().len().max(1));
        }
    }
}
