//! Motion against LinuxCNC: our segments compared with what LinuxCNC's standalone interpreter
//! `rs274` printed for the same programs (fixtures in tests/data/rs274, made once by its
//! generate.sh; see its README for the canonical-call formats).
//!
//! rs274 prints end points and arc centres in work coordinates and program units; ours are in
//! machine mm, so each of our points is compared after subtracting the segment's offset and
//! dividing by its units.

use crate::common::corpus;
use feedopt::interp::{self, Segment, SegmentKind, Settings, Units};
use feedopt::syntax;
use std::path::{Path, PathBuf};

/// One motion call of rs274's output.
#[derive(Debug, Clone)]
struct Ref {
    kind: SegmentKind,
    /// End point, work coordinates, program units.
    end: [f64; 3],
    /// For ARC_FEED: (first, second) centre and the signed rotation.
    arc: Option<([f64; 2], i32)>,
    /// Feed in mm/min, when in units-per-minute mode. rs274 prints SET_FEED_RATE in the units
    /// in force when F was given, and the feed keeps its physical value across G20/G21.
    feed: Option<f64>,
    /// True for the return half of a RIGID_TAP (we emit the retract, rs274 does not print it).
    tap_return: bool,
}

struct Canon {
    refs: Vec<Ref>,
    exit: i32,
    error_line: Option<u32>,
    message: String,
}

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rs274")
}

fn args(line: &str, call: &str) -> Option<Vec<f64>> {
    let at = line.find(&format!("{call}("))?;
    let inner = &line[at + call.len() + 1..line.rfind(')')?];
    Some(
        inner
            .split([',', ' '])
            .filter(|s| !s.is_empty())
            .map(|s| s.trim().parse::<f64>().unwrap_or(f64::NAN))
            .collect(),
    )
}

fn read_canon(path: &Path) -> Canon {
    let text = std::fs::read_to_string(path).unwrap();
    let mut refs = Vec::new();
    let mut feed = 0.0;
    let mut per_minute = true;
    let mut unit_mm = 1.0;
    let mut pos = [0.0; 3];
    let mut exit = 0;
    let mut error_line = None;
    let mut message = String::new();
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# exit: ") {
            let mut it = rest.splitn(2, ' ');
            exit = it.next().unwrap().parse().unwrap();
            message = it.next().unwrap_or("").to_string();
            continue;
        }
        if let Some(rest) = line.strip_prefix("# error-line: ") {
            error_line = rest.split_whitespace().next().and_then(|s| s.parse().ok());
            continue;
        }
        if line.starts_with('#') {
            continue;
        }
        if line.contains("USE_LENGTH_UNITS(CANON_UNITS_INCHES)") {
            unit_mm = 25.4;
        } else if line.contains("USE_LENGTH_UNITS(CANON_UNITS_MM)") {
            unit_mm = 1.0;
        }
        if let Some(a) = args(line, "SET_FEED_RATE") {
            feed = a[0] * unit_mm;
        } else if let Some(a) = args(line, "SET_FEED_MODE") {
            per_minute = a.get(1) == Some(&0.0);
        } else if let Some(a) = args(line, "STRAIGHT_TRAVERSE") {
            pos = [a[0], a[1], a[2]];
            refs.push(Ref {
                kind: SegmentKind::Rapid,
                end: pos,
                arc: None,
                feed: None,
                tap_return: false,
            });
        } else if let Some(a) = args(line, "STRAIGHT_FEED") {
            pos = [a[0], a[1], a[2]];
            let f = per_minute.then_some(feed);
            refs.push(Ref {
                kind: SegmentKind::Line,
                end: pos,
                arc: None,
                feed: f,
                tap_return: false,
            });
        } else if let Some(a) = args(line, "RIGID_TAP") {
            let start = pos;
            let f = None;
            refs.push(Ref {
                kind: SegmentKind::Line,
                end: [a[0], a[1], a[2]],
                arc: None,
                feed: f,
                tap_return: false,
            });
            refs.push(Ref {
                kind: SegmentKind::Line,
                end: start,
                arc: None,
                feed: f,
                tap_return: true,
            });
        } else if let Some(a) = args(line, "ARC_FEED") {
            // first_end, second_end, first_axis, second_axis, rotation, axis_end, …; the plane
            // is taken from our segment when comparing.
            let f = per_minute.then_some(feed);
            refs.push(Ref {
                kind: SegmentKind::Arc,
                end: [a[0], a[1], a[5]],
                arc: Some(([a[2], a[3]], a[4] as i32)),
                feed: f,
                tap_return: false,
            });
        }
    }
    Canon {
        refs,
        exit,
        error_line,
        message,
    }
}

/// Compares our segments with the references, pairwise, up to the shorter list. Returns a
/// description of the first mismatch.
fn compare(segs: &[Segment], refs: &[Ref]) -> Result<(), String> {
    const TOL: f64 = 2e-4; // rs274 prints 4 decimals
    for (i, (s, r)) in segs.iter().zip(refs).enumerate() {
        let u = s.units.mm();
        let work = |p: [f64; 3]| {
            [
                (p[0] - s.offset_mm[0]) / u,
                (p[1] - s.offset_mm[1]) / u,
                (p[2] - s.offset_mm[2]) / u,
            ]
        };
        let ctx = || format!("segment {i} (line {}): ours {s:?}\n  rs274 {r:?}", s.line());
        if s.kind != r.kind {
            return Err(format!("kind differs at {}", ctx()));
        }
        let (end, refend) = match s.arc {
            Some(a) => {
                let (ia, ib, n) = a.plane.axes();
                let w = work(s.end);
                ([w[ia], w[ib], w[n]], r.end)
            }
            None => (work(s.end), r.end),
        };
        let tol = TOL;
        if (0..3).any(|k| (end[k] - refend[k]).abs() > tol.max(refend[k].abs() * 1e-9)) {
            return Err(format!("end point differs at {}", ctx()));
        }
        if let (Some(a), Some((c, rot))) = (s.arc, r.arc) {
            let (ia, ib, _) = a.plane.axes();
            let w = work(a.center);
            if (w[ia] - c[0]).abs() > tol || (w[ib] - c[1]).abs() > tol {
                return Err(format!("arc centre differs at {}", ctx()));
            }
            if a.ccw != (rot > 0) || a.turns as i32 != rot.abs() {
                return Err(format!("arc direction/turns differ at {}", ctx()));
            }
        }
        if let (Some(f), Some(rf)) = (s.feed_mm_min, r.feed)
            && s.feed_mode == interp::FeedMode::PerMinute
            && !r.tap_return
            && (f - rf).abs() > 1e-3 * rf.max(1.0)
        {
            return Err(format!("feed differs at {}", ctx()));
        }
    }
    Ok(())
}

fn fixture_name(rel: &Path) -> String {
    format!("{}.canon", rel.to_string_lossy().replace('/', "__"))
}

/// Files LinuxCNC rejects but we accept on purpose, each with the reason (the motion must still
/// match as far as LinuxCNC got).
const WE_ACCEPT: &[(&str, &str)] = &[
    (
        "Escriba/Configuration/default.gcode",
        "grbl $ lines are carried through",
    ),
    (
        "Escriba/Examples/example11.gcode",
        "grbl $ lines are carried through",
    ),
    (
        "Printrun/testfiles/PCB-milling-and-(comment).gcode",
        "G4 without P is a warning (no dwell)",
    ),
    (
        "cncjs/examples/gcode/sample.gcode",
        "unknown M codes (M107) are warnings",
    ),
    (
        "freecad/src/Mod/Path/PathTests/test_centroid_01.ngc",
        "unknown M codes (M25) are warnings",
    ),
    (
        "gcode-rs/tests/data/_program_3.gcode",
        "G71 is read as Fanuc-style metric units, not a lathe cycle",
    ),
    (
        "bCNC/tests/static/sample.gcode",
        "a program may end without % or M2",
    ),
    (
        "cncjs/examples/gcode/jsdc.gcode",
        "a program may end without % or M2",
    ),
    (
        "cncjs/examples/gcode/helical-thread-milling.gcode",
        "a program may end without % or M2",
    ),
    (
        "linuxcnc/nc_files/ngcgui_lib/qpocket.ngc",
        "a program may end without % or M2",
    ),
];

/// Files LinuxCNC accepts but we refuse on purpose, with the line we must name.
const WE_REFUSE: &[(&str, u32, &str)] = &[
    ("linuxcnc/nc_files/systems.ngc", 15, "G5.1"),
    (
        "linuxcnc/tests/interp/crazy-paths/test.ngc",
        5,
        "cutter radius compensation",
    ),
    (
        "linuxcnc/tests/interp/inside-corners/test.ngc",
        13,
        "cutter radius compensation",
    ),
];

#[test]
fn corpus_motion_matches_linuxcnc() {
    // Without the corpus, `probes_match_linuxcnc` still compares our motion with LinuxCNC's
    // on the hand-written probes.
    let Some(c) = corpus("corpus_motion_matches_linuxcnc") else {
        return;
    };
    let mut failures = Vec::new();
    let mut compared = 0;
    for rel in c.files() {
        let name = rel.to_string_lossy().to_string();
        let canon = read_canon(&data_dir().join(fixture_name(&rel)));
        let bytes = c.read(&rel);
        let prog = syntax::parse(&bytes);
        let out = interp::interpret(&prog, &Settings::default());
        let first_error = prog
            .diagnostics()
            .iter()
            .chain(&out.diagnostics)
            .filter(|d| d.is_error())
            .map(|d| d.span.line)
            .min();
        let accepted = WE_ACCEPT.iter().any(|(f, _)| *f == name);
        let refused = WE_REFUSE.iter().find(|(f, _, _)| *f == name);
        if let Some((_, line, what)) = refused {
            let msg = out.diagnostics.iter().find(|d| d.is_error());
            if first_error != Some(*line) || !msg.is_some_and(|d| d.message.contains(what)) {
                failures.push(format!(
                    "{name}: expected our error at line {line} about {what}, got {msg:?}"
                ));
            }
        } else if canon.exit != 0 && !accepted {
            // LinuxCNC rejects it, and so must we, at the same line.
            if first_error != canon.error_line {
                failures.push(format!(
                    "{name}: rs274 rejects line {:?} ({}), our first error is at {:?}",
                    canon.error_line, canon.message, first_error
                ));
            }
        } else if first_error.is_some() {
            failures.push(format!(
                "{name}: we report an error at line {first_error:?}, rs274 accepts it"
            ));
        }
        // Motion: compare as far as both went.
        if let Err(e) = compare(&out.segments, &canon.refs) {
            failures.push(format!("{name}: {e}"));
        }
        let complete = canon.exit == 0 && refused.is_none() && first_error.is_none();
        if complete && out.segments.len() != canon.refs.len() {
            failures.push(format!(
                "{name}: {} segments, rs274 made {}",
                out.segments.len(),
                canon.refs.len()
            ));
        }
        compared += out.segments.len().min(canon.refs.len());
    }
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
    assert!(compared > 40_000, "only {compared} segments compared");
}

#[test]
fn probes_match_linuxcnc() {
    let mut failures = Vec::new();
    let dir = data_dir().join("probes");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "ngc"))
        .collect();
    names.sort();
    assert!(names.len() >= 6);
    for path in names {
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        if name == "quirk_break_dowhile" {
            continue; // a LinuxCNC bug we do not copy (see the fixture README)
        }
        let src = std::fs::read(&path).unwrap();
        let mut settings = Settings::default();
        let table = if String::from_utf8_lossy(&src).contains("(tooltable: tool_len.tbl)") {
            "tool_len.tbl"
        } else {
            "tool.tbl"
        };
        let text = std::fs::read_to_string(data_dir().join(table)).unwrap();
        // rs274 reads tool tables as inches.
        settings.tools = interp::parse_tool_table(&text, Units::Inch).unwrap();
        let prog = syntax::parse(&src);
        assert!(
            prog.diagnostics().is_empty(),
            "{name}: {:?}",
            prog.diagnostics()
        );
        let out = interp::interpret(&prog, &settings);
        let canon = read_canon(&path.with_extension("canon"));
        if let Err(e) = compare(&out.segments, &canon.refs) {
            failures.push(format!("{name}: {e}"));
        }
        let refused = out.diagnostics.iter().find(|d| d.is_error());
        match (name.as_str(), refused) {
            // Refused on purpose: coordinate rotation, nonzero cutter compensation.
            ("offsets", Some(d)) if d.message.contains("rotation") => {}
            ("comp", Some(d)) if d.message.contains("compensation") => {}
            (_, Some(d)) => failures.push(format!("{name}: unexpected error {d:?}")),
            (_, None) if out.segments.len() != canon.refs.len() => failures.push(format!(
                "{name}: {} segments, rs274 made {}",
                out.segments.len(),
                canon.refs.len()
            )),
            _ => {}
        }
    }
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
