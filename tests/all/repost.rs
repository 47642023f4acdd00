//! Re-posting passes from a feed profile, on the samples and on the corpus's contour programs:
//! the geometry is proved unchanged by `diff`'s comparison, no F exceeds F_max, only the pass
//! changes, and a program with nothing to change comes back byte for byte.

use crate::common::{corpus, dialect_fixture, dialect_fixtures};
use feedopt::geom::passes::{PassSettings, analyze};
use feedopt::interp::{Segment, Settings, interpret};
use feedopt::post::diff::{DiffSettings, compare_geometry, feed_changes};
use feedopt::post::fwords::REL_TOL;
use feedopt::post::{
    FeedProfile, ProfileError, ProfileSettings, RepostOptions, SplitSettings, repost_analyzed,
    repost_pass, repost_pass_trajectory,
};
use feedopt::syntax::parse;
use feedopt::traj::{TrajSample, Trajectory};

fn segments(src: &[u8]) -> Vec<Segment> {
    let i = interpret(&parse(src), &Settings::default());
    assert!(!i.has_errors(), "{:?}", i.diagnostics.first());
    i.segments
}

/// A sinusoidal profile between 4 and 14 mm/s (under F_max = 15 mm/s) along a pass of
/// `length` mm, 5 periods, 1001 samples.
fn sinusoid(length: f64) -> FeedProfile {
    let n = 1001;
    let s: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
    let f = s
        .iter()
        .map(|s| 9.0 + 5.0 * (std::f64::consts::TAU * 5.0 * s / length).sin())
        .collect();
    FeedProfile::new(s, f).unwrap()
}

/// Re-posts the given passes of a program (with and without splitting) and checks the
/// invariants.
fn check_program(name: &str, src: &[u8], passes: &[usize]) {
    let before = segments(src);
    let analysis = analyze(&before, &PassSettings::default()).unwrap();
    let f_max = ProfileSettings::default().max_feed_mm_s * 60.0;
    for pass in passes.iter().map(|&p| &analysis.passes[p]) {
        for split in [None, Some(SplitSettings { max_block_mm: 2.0 })] {
            let options = RepostOptions {
                split,
                ..RepostOptions::default()
            };
            let out = repost_analyzed(
                &parse(src),
                &Settings::default(),
                &before,
                pass,
                &sinusoid(pass.path.length()),
                &options,
            )
            .unwrap_or_else(|e| panic!("{name} pass {}: {e}", pass.id));
            let after = segments(&out.text);
            let m = compare_geometry(&before, &after, &DiffSettings::default())
                .unwrap_or_else(|e| panic!("{name} pass {} split {split:?}: {e}", pass.id));
            // Only blocks of the pass changed, and none above F_max.
            let lines = pass.first_line..=pass.last_line;
            for c in feed_changes(&before, &after, &m) {
                assert!(
                    lines.contains(&c.a_line),
                    "{name} pass {}: line {} outside the pass changed",
                    pass.id,
                    c.a_line
                );
                assert!(c.new_mm_min <= f_max * (1.0 + REL_TOL), "{name}: {c:?}");
                assert!(
                    c.new_mm_min >= 4.0 * 60.0 * (1.0 - REL_TOL),
                    "{name}: {c:?}"
                );
            }
            if split.is_none() {
                assert_eq!(after.len(), before.len(), "{name}");
            } else if out.blocks_split > 0 {
                assert!(after.len() > before.len(), "{name}");
            }
        }
    }
}

#[test]
fn samples_repost_with_the_same_geometry() {
    // Debug builds are slow on the 16 000-line gear: one pass of each large part (a
    // roughing, a semi-finishing and a finishing one), every pass of the small one.
    for (name, passes) in [
        ("rounded_rectangle", &[0, 1, 2, 3, 4, 5][..]),
        ("airfoil", &[0]),
        ("tensile", &[9]),
        ("gear", &[17]),
    ] {
        let path = format!("{}/samples/{name}.nc", env!("CARGO_MANIFEST_DIR"));
        let src = std::fs::read(&path).unwrap();
        check_program(name, &src, passes);
    }
}

#[test]
fn corpus_contour_programs_repost_with_the_same_geometry() {
    // A Fusion 360 square profile, a LinuxCNC inch program with open zig-zags and closed
    // profiles, and CamBam's many small loops with 4-decimal coordinates.
    let Some(c) = corpus("corpus_contour_programs_repost_with_the_same_geometry") else {
        return;
    };
    for (rel, passes) in [
        ("led_floor/cad/nc/6mm/1024_block_14bit.nc", &[0, 2][..]),
        ("linuxcnc/nc_files/cds.ngc", &[0, 2]),
        ("universal-gcode-sender/test_files/communicator.nc", &[0]),
    ] {
        check_program(rel, &c.read(rel), passes);
    }
}

#[test]
fn dialect_fixtures_repost_with_the_same_geometry() {
    // The same kinds of program as the corpus's, written by us: a Fusion 360-like square
    // profile, a LinuxCNC inch program with open zig-zags and closed profiles, CamBam-like
    // small loops with 4-decimal coordinates and CR LF line ends, FreeCAD's grbl arcs with K0.
    for (name, passes) in [
        ("fusion360_square.nc", &[0, 2][..]),
        ("linuxcnc_inch_pocket.ngc", &[0, 1, 5]),
        ("cambam_loops.nc", &[0, 4]),
        ("freecad_grbl_k0.nc", &[0, 1]),
        ("jscut_links.gcode", &[0, 1]),
    ] {
        check_program(name, &dialect_fixture(name), passes);
    }
}

/// Re-posts pass 0 of a program, its blocks split at 1.5 mm: true when it was re-posted with
/// the same geometry and no feed over F_max, false when it was refused with a reason (never
/// mangled).
fn reposts_pass_0(name: &str, src: &[u8]) -> bool {
    let prog = parse(src);
    let options = RepostOptions {
        split: Some(SplitSettings { max_block_mm: 1.5 }),
        ..RepostOptions::default()
    };
    let before = interpret(&prog, &Settings::default());
    match repost_pass(&prog, &Settings::default(), 0, &sinusoid(50.0), &options) {
        Ok(out) => {
            let after = segments(&out.text);
            let m = compare_geometry(&before.segments, &after, &DiffSettings::default())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            for c in feed_changes(&before.segments, &after, &m) {
                assert!(c.new_mm_min <= 900.0 * (1.0 + REL_TOL), "{name}: {c:?}");
            }
            true
        }
        Err(e) => {
            assert!(
                matches!(
                    e,
                    ProfileError::BadProgram { .. }
                        | ProfileError::Passes(_)
                        | ProfileError::SharedBlock { .. }
                ),
                "{name}: {e}"
            );
            false
        }
    }
}

#[test]
fn every_reposting_corpus_program_keeps_its_geometry() {
    // Pass 0 of every corpus program that interprets cleanly and has passes (24 of 39); the
    // rest are refused with a reason.
    let Some(c) = corpus("every_reposting_corpus_program_keeps_its_geometry") else {
        return;
    };
    let files = c.files();
    let reposted = files
        .iter()
        .filter(|rel| reposts_pass_0(&rel.display().to_string(), &c.read(rel)))
        .count();
    assert!(reposted >= 20, "{reposted} of {} re-posted", files.len());
}

#[test]
fn every_reposting_dialect_fixture_keeps_its_geometry() {
    // The refused ones: an arc with a bad radius, feeds with no F in force, and a pass cut
    // by a subroutine called in a loop (its blocks run more than once).
    let refused: Vec<String> = dialect_fixtures()
        .into_iter()
        .filter(|(name, src)| !reposts_pass_0(name, src))
        .map(|(name, _)| name)
        .collect();
    assert_eq!(
        refused,
        [
            "tests/data/dialects/bad_arc.ngc",
            "tests/data/dialects/freecad_linuxcnc_nofeed.ngc",
            "tests/data/dialects/linuxcnc_owords.ngc"
        ]
    );
}

#[test]
fn nothing_to_change_comes_back_byte_for_byte() {
    // The samples cut at F360 = 6 mm/s; a flat 6 mm/s profile changes nothing.
    let src = std::fs::read(format!("{}/samples/tensile.nc", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let prog = parse(&src);
    let flat = FeedProfile::new(vec![0.0, 1e6], vec![6.0, 6.0]).unwrap();
    for pass in [0, 5, 17] {
        let out = repost_pass(
            &prog,
            &Settings::default(),
            pass,
            &flat,
            &RepostOptions::default(),
        )
        .unwrap();
        assert!(out.changes.is_empty());
        assert!(out.text == src, "pass {pass}");
    }
}

#[test]
fn a_trajectory_gives_the_profile() {
    let src = std::fs::read(format!(
        "{}/samples/rounded_rectangle.nc",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    // 0 → 10 mm/s along s, 0..1.
    let n = 101;
    let traj = Trajectory {
        samples: vec![TrajSample::default(); n],
        extra: vec![
            ("s".into(), (0..n).map(|i| i as f64 / 100.0).collect()),
            (
                "feed_mm_s".into(),
                (0..n).map(|i| 2.0 + i as f64 * 0.08).collect(),
            ),
        ],
    };
    let r = repost_pass_trajectory(
        &parse(&src),
        &Settings::default(),
        1,
        &traj,
        &RepostOptions::default(),
    )
    .unwrap();
    // Feeds grow along the pass: every block gets the profile at its start.
    let feeds: Vec<f64> = r.changes.iter().map(|c| c.feed_mm_min).collect();
    assert!(feeds.windows(2).all(|w| w[0] <= w[1]), "{feeds:?}");
    assert!((feeds[0] - 120.0).abs() < 1e-9, "{feeds:?}");
    // A trajectory without the optimizer's columns is refused.
    let bare = Trajectory {
        samples: vec![TrajSample::default(); 2],
        extra: vec![],
    };
    assert!(matches!(
        repost_pass_trajectory(
            &parse(&src),
            &Settings::default(),
            1,
            &bare,
            &RepostOptions::default()
        ),
        Err(ProfileError::MissingColumn("s"))
    ));
    // So is a pass that does not exist, and a program with errors.
    let flat = FeedProfile::new(vec![0.0], vec![5.0]).unwrap();
    assert!(matches!(
        repost_pass(
            &parse(&src),
            &Settings::default(),
            99,
            &flat,
            &RepostOptions::default()
        ),
        Err(ProfileError::NoSuchPass { id: 99, count: 6 })
    ));
    assert!(matches!(
        repost_pass(
            &parse(b"G1 X1\n"),
            &Settings::default(),
            0,
            &flat,
            &RepostOptions::default()
        ),
        Err(ProfileError::BadProgram { line: 1 })
    ));
}

mod split_props {
    //! Seeded random programs of lines and centre-format arcs, every block split: the result
    //! interprets cleanly, sweeps the same path, and no sub-block is longer than asked.

    use feedopt::interp::{SegmentKind, Settings, interpret};
    use feedopt::post::diff::{DiffSettings, compare_geometry};
    use feedopt::post::{BlockExtent, SplitSettings, split_pass_blocks};
    use feedopt::syntax::parse;
    use proptest::prelude::*;

    /// A move: a line to (x, y) µm, or an arc about an offset centre (i, j) µm to an angle.
    #[derive(Debug, Clone)]
    enum Move {
        Line(i32, i32),
        Arc {
            i: i32,
            j: i32,
            angle_mdeg: i32,
            ccw: bool,
        },
    }

    fn moves() -> impl Strategy<Value = Vec<Move>> {
        let m = prop_oneof![
            (-50_000i32..50_000, -50_000i32..50_000).prop_map(|(x, y)| Move::Line(x, y)),
            (
                -20_000i32..20_000,
                -20_000i32..20_000,
                -180_000i32..180_000,
                any::<bool>()
            )
                .prop_filter("a real radius", |(i, j, _, _)| i.abs() + j.abs() > 500)
                .prop_map(|(i, j, angle_mdeg, ccw)| Move::Arc {
                    i,
                    j,
                    angle_mdeg,
                    ccw
                }),
        ];
        prop::collection::vec(m, 1..12)
    }

    fn program(moves: &[Move], lower: bool) -> String {
        let mut s = String::from("G21 G90 G17 G1 X0 Y0 F300\n");
        let (mut x, mut y) = (0i64, 0i64);
        for m in moves {
            match *m {
                Move::Line(nx, ny) => {
                    s.push_str(&format!(
                        "G1 X{:.3} Y{:.3}\n",
                        nx as f64 / 1e3,
                        ny as f64 / 1e3
                    ));
                    (x, y) = (nx as i64, ny as i64);
                }
                Move::Arc {
                    i,
                    j,
                    angle_mdeg,
                    ccw,
                } => {
                    let (cx, cy) = ((x + i as i64) as f64, (y + j as i64) as f64);
                    let r = ((i as f64).powi(2) + (j as f64).powi(2)).sqrt();
                    let a = (angle_mdeg as f64 / 1e3).to_radians();
                    let (nx, ny) = (
                        (cx + r * a.cos()).round() as i64,
                        (cy + r * a.sin()).round() as i64,
                    );
                    s.push_str(&format!(
                        "G{} X{:.3} Y{:.3} I{:.3} J{:.3}\n",
                        if ccw { 3 } else { 2 },
                        nx as f64 / 1e3,
                        ny as f64 / 1e3,
                        i as f64 / 1e3,
                        j as f64 / 1e3
                    ));
                    (x, y) = (nx, ny);
                }
            }
        }
        if lower { s.to_lowercase() } else { s }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
        #[test]
        fn split_programs_sweep_the_same_path(moves in moves(), l in 0.3f64..40.0, lower in any::<bool>()) {
            let src = program(&moves, lower);
            let prog = parse(src.as_bytes());
            let before = interpret(&prog, &Settings::default());
            prop_assume!(!before.has_errors());
            let mut s = 0.0;
            let extents: Vec<BlockExtent> = before
                .segments
                .iter()
                .filter(|g| g.kind != SegmentKind::Rapid)
                .map(|g| {
                    let e = BlockExtent {
                        line_index: g.line_index as usize,
                        s0_mm: s,
                        s1_mm: s + g.length_mm(),
                        feed_mm_min: 300.0,
                    };
                    s += g.length_mm();
                    e
                })
                .collect();
            let out = split_pass_blocks(
                &prog,
                &Settings::default(),
                &before.segments,
                &extents,
                &SplitSettings { max_block_mm: l },
            )
            .unwrap();
            let text = String::from_utf8(out.text).unwrap();
            let after = interpret(&parse(text.as_bytes()), &Settings::default());
            prop_assert!(!after.has_errors(), "{}\n{:?}", text, after.diagnostics);
            prop_assert!(out.kept_whole.is_empty(), "{:?}", out.kept_whole);
            if let Err(e) = compare_geometry(&before.segments, &after.segments, &DiffSettings::default()) {
                return Err(TestCaseError::fail(format!("{e}\n{src}\n{text}")));
            }
            for seg in &after.segments {
                prop_assert!(seg.length_mm() <= l * (1.0 + 1e-6) + 1e-3, "{} > {l}", seg.length_mm());
            }
        }
    }
}
