//! The shipped sample programs: `samples/{airfoil,tensile,gear}.nc` are exactly what
//! `feedopt::samples::generate` writes, they interpret cleanly, and their motion is the
//! designed one — three levels of six closed clockwise passes at the designed offsets.

use feedopt::interp::{Segment, SegmentKind, interpret};
use feedopt::samples::{self, Part};
use feedopt::syntax::parse;
use geo::{Distance, Euclidean, LineString, Point};
use std::path::PathBuf;
use std::sync::OnceLock;

/// `generate(part)`, made once for all the tests.
fn program(part: Part) -> &'static str {
    static PROGRAMS: OnceLock<Vec<String>> = OnceLock::new();
    let all = PROGRAMS.get_or_init(|| Part::ALL.map(samples::generate).to_vec());
    let i = Part::ALL.iter().position(|&p| p == part).expect("a part");
    &all[i]
}

fn sample_file(part: Part) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("samples/{part}.nc"))
}

fn segments(part: Part) -> Vec<Segment> {
    let run = interpret(&parse(program(part).as_bytes()), &Default::default());
    let errors: Vec<_> = run.diagnostics.iter().filter(|d| d.is_error()).collect();
    assert!(errors.is_empty(), "{part}: {errors:?}");
    assert!(!run.aborted, "{part}: interpretation aborted");
    run.segments
}

#[test]
fn shipped_files_are_what_generate_writes() {
    for part in Part::ALL {
        let want = samples::generate(part);
        assert_eq!(
            want,
            samples::generate(part),
            "{part}: generate is not deterministic"
        );
        let have = std::fs::read_to_string(sample_file(part)).unwrap_or_default();
        assert!(
            have == want,
            "samples/{part}.nc is not what `feedopt sample {part}` writes; regenerate it with: \
             cargo run -- sample {part} -o samples/{part}.nc"
        );
    }
}

#[test]
fn programs_interpret_without_errors() {
    for part in Part::ALL {
        let segs = segments(part);
        assert!(segs.len() > 100, "{part}: only {} segments", segs.len());
        // Every cut is with the spindle on clockwise.
        assert!(
            segs.iter()
                .filter(|s| s.kind != SegmentKind::Rapid)
                .all(|s| s.spindle_rpm == 10_000.0),
            "{part}: a cut without S10000 M3"
        );
    }
}

/// One pass: the plunge, then the moves at the level.
struct Pass<'a> {
    z: f64,
    plunge: &'a Segment,
    xy: &'a [Segment],
}

/// Splits the feed moves into passes: maximal runs between rapids.
fn passes(segs: &[Segment]) -> Vec<Pass<'_>> {
    segs.split(|s| s.kind == SegmentKind::Rapid)
        .filter(|run| !run.is_empty())
        .map(|run| {
            let plunge = &run[0];
            assert_eq!(plunge.kind, SegmentKind::Line);
            assert_eq!(plunge.start[..2], plunge.end[..2], "the plunge is vertical");
            assert_eq!(plunge.feed_mm_min, Some(120.0));
            Pass {
                z: plunge.end[2],
                plunge,
                xy: &run[1..],
            }
        })
        .collect()
}

/// Points along a segment at fractions `fs` of its length (XY only).
fn points_along(s: &Segment, fs: &[f64]) -> Vec<Point<f64>> {
    fs.iter()
        .map(|&f| match s.arc {
            None => Point::new(
                s.start[0] + f * (s.end[0] - s.start[0]),
                s.start[1] + f * (s.end[1] - s.start[1]),
            ),
            Some(a) => {
                let (dx, dy) = (s.start[0] - a.center[0], s.start[1] - a.center[1]);
                let t = dy.atan2(dx) + f * a.sweep_rad;
                Point::new(
                    a.center[0] + a.radius_mm * t.cos(),
                    a.center[1] + a.radius_mm * t.sin(),
                )
            }
        })
        .collect()
}

#[test]
fn three_levels_of_six_closed_passes_at_the_design_offsets() {
    for part in Part::ALL {
        let segs = segments(part);
        let passes = passes(&segs);
        assert_eq!(passes.len(), 18, "{part}: passes");
        let outline: LineString<f64> = samples::outline(part).exterior().clone();
        let mut levels: Vec<f64> = passes.iter().map(|p| p.z).collect();
        levels.dedup();
        assert_eq!(levels, [-1.5, -3.0, -4.5], "{part}: cutting levels");
        for (i, pass) in passes.iter().enumerate() {
            let (level, k) = (i / 6, i % 6);
            let what = format!("{part} level {} pass {}", level + 1, k + 1);
            assert_eq!(pass.z, samples::Z_LEVELS_MM[level], "{what}");
            assert!(
                pass.xy
                    .iter()
                    .all(|s| s.start[2] == pass.z && s.end[2] == pass.z),
                "{what}: leaves its level"
            );
            assert!(
                pass.xy.iter().all(|s| s.feed_mm_min == Some(360.0)),
                "{what}: cutting feed"
            );
            assert_eq!(pass.plunge.end[..2], pass.xy[0].start[..2], "{what}");
            // Lead-in and lead-out are counter-clockwise arcs; between them, a closed loop.
            let n = pass.xy.len();
            assert!(n > 10, "{what}: {n} moves");
            let (lead_in, contour, lead_out) = (&pass.xy[0], &pass.xy[1..n - 1], &pass.xy[n - 1]);
            for lead in [lead_in, lead_out] {
                assert!(lead.arc.is_some_and(|a| a.ccw), "{what}: lead arcs are G3");
            }
            assert_eq!(
                contour[0].start,
                contour[contour.len() - 1].end,
                "{what}: the contour is closed"
            );
            // The levels repeat the same passes.
            if level > 0 {
                let first = &passes[k];
                let xy = |s: &Segment| {
                    let center = s.arc.map(|a| (a.center[0], a.center[1], a.ccw));
                    (s.start[..2].to_vec(), s.end[..2].to_vec(), center)
                };
                assert!(
                    pass.xy.len() == first.xy.len()
                        && pass.xy.iter().map(xy).eq(first.xy.iter().map(xy)),
                    "{what}: differs in XY from the same pass at level 1"
                );
                continue;
            }
            // Every point of the contour is at the designed offset from the part; the lead
            // arcs are no closer to it (so they touch neither the part nor an inner pass).
            let d = samples::pass_offset_mm(part, k);
            let mut ring = Vec::new();
            for s in contour {
                for p in points_along(s, &[0.0, 0.5]) {
                    let dist = Euclidean.distance(&p, &outline);
                    assert!(
                        (dist - d).abs() < 0.01,
                        "{what}: line {} at distance {dist:.4} mm from the part, designed {d:.4}",
                        s.line()
                    );
                    ring.push(p);
                }
            }
            for s in [lead_in, lead_out] {
                for p in points_along(s, &[0.0, 0.25, 0.5, 0.75, 1.0]) {
                    let dist = Euclidean.distance(&p, &outline);
                    assert!(
                        dist > d - 0.01,
                        "{what}: lead arc on line {} comes within {dist:.4} mm of the part",
                        s.line()
                    );
                }
            }
            // Climb milling with M3 round the outside: clockwise.
            let area: f64 = (0..ring.len())
                .map(|j| {
                    let (a, b) = (ring[j], ring[(j + 1) % ring.len()]);
                    a.x() * b.y() - b.x() * a.y()
                })
                .sum();
            assert!(area < 0.0, "{what}: the contour runs counter-clockwise");
        }
    }
}
