//! Passes, levels, families, classes, the matching table and the learning features, on the
//! three sample parts, on real programs of the corpus and on bad input.

use crate::common::{corpus, dialect_fixture};
use feedopt::geom::features::{FeatureModel, FeatureSettings, tool_diameter_from_comments};
use feedopt::geom::matching::{self, N_SAMPLES};
use feedopt::geom::passes::{Analysis, PassClass, PassError, PassSettings, analyze};
use feedopt::interp::{self, Settings};
use feedopt::syntax;
use std::path::Path;

fn analyze_text(src: &[u8]) -> Result<Analysis, PassError> {
    let prog = syntax::parse(src);
    let out = interp::interpret(&prog, &Settings::default());
    assert!(
        !out.has_errors(),
        "{:?}",
        out.diagnostics.iter().find(|d| d.is_error())
    );
    analyze(&out.segments, &PassSettings::default())
}

fn sample(name: &str) -> (Vec<u8>, Analysis) {
    let src = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("samples")
            .join(name),
    )
    .unwrap();
    let a = analyze_text(&src).unwrap();
    (src, a)
}

#[test]
fn samples_have_three_levels_of_six_passes_classed_two_two_two() {
    use PassClass::*;
    for name in ["airfoil.nc", "tensile.nc", "gear.nc"] {
        let (_, a) = sample(name);
        assert_eq!(a.levels.len(), 3, "{name}");
        let zs: Vec<f64> = a.levels.iter().map(|l| l.z_mm).collect();
        assert_eq!(zs, vec![-1.5, -3.0, -4.5], "{name}");
        assert_eq!(a.families.len(), 3, "{name}");
        for (li, level) in a.levels.iter().enumerate() {
            let classes: Vec<PassClass> = level.passes.iter().map(|&p| a.passes[p].class).collect();
            assert_eq!(
                classes,
                vec![
                    Roughing,
                    Roughing,
                    SemiFinishing,
                    SemiFinishing,
                    Finishing,
                    Finishing
                ],
                "{name} level {li}"
            );
            // The innermost pass of the level's family is the last one cut.
            let fam = &a.families[a.passes[level.passes[0]].family.unwrap()];
            assert_eq!(fam.passes, level.passes, "{name} level {li}");
            assert_eq!(fam.innermost(), *level.passes.last().unwrap());
            for &p in &level.passes {
                let pass = &a.passes[p];
                assert!(pass.closed);
                // Each pass repeats at the two other levels.
                assert_eq!(pass.same_contour.len(), 2, "{name} pass {p}");
            }
        }
        // The designed offsets (stock left 2.0, 1.4, 0.8, 0.4, 0.15, 0 mm; the gear's 1.5,
        // 1.1, 0.7, 0.45, 0.24, 0 mm) are measured.
        let offsets: Vec<f64> = a.levels[0]
            .passes
            .iter()
            .map(|&p| a.passes[p].offset_mm)
            .collect();
        let part: feedopt::samples::Part = name.trim_end_matches(".nc").parse().unwrap();
        for (got, want) in offsets.iter().zip(feedopt::samples::stock_left_mm(part)) {
            assert!((got - want).abs() < 0.01, "{name}: offsets {offsets:?}");
        }
    }
}

#[test]
fn matching_is_monotone_and_follows_the_contour() {
    for name in ["airfoil.nc", "tensile.nc", "gear.nc"] {
        let (_, a) = sample(name);
        let tables = matching::tables(&a, N_SAMPLES).unwrap();
        // One contour, repeated at three levels: one table with all 18 passes.
        assert_eq!(tables.len(), 1, "{name}");
        let t = &tables[0];
        assert_eq!(t.rows.len(), 18);
        assert_eq!(t.s_star_mm.len(), 101);
        let contour = &a.passes[t.contour].path;
        for r in &t.rows {
            assert!(r.is_monotone(), "{name} pass {}", r.pass);
            let pass = &a.passes[r.pass];
            if name == "gear.nc" {
                // In the tooth roots the outer passes round over the spaces, so matched points
                // are farther apart than the offset there.
                assert!(r.mean_distance_mm >= pass.offset_mm - 0.05);
                continue;
            }
            // The matched points are the pass's offset apart, on average.
            assert!(
                (r.mean_distance_mm - pass.offset_mm).abs() < 0.1,
                "{name} pass {}: {} vs {}",
                r.pass,
                r.mean_distance_mm,
                pass.offset_mm
            );
            // Airfoil and specimen: matched points have nearly the same tangent.
            let mut worst: f64 = 0.0;
            for (j, &sj) in r.s_mm.iter().enumerate() {
                let tc = contour.at(t.s_star_mm[j]).t;
                let tp = pass.path.at(sj).t;
                let cos = (tc[0] * tp[0] + tc[1] * tp[1]) * f64::from(r.direction);
                worst = worst.max(cos.clamp(-1.0, 1.0).acos().to_degrees());
            }
            assert!(
                worst < 5.0,
                "{name} pass {}: tangents differ by up to {worst:.1}°",
                r.pass
            );
            // Lookups both ways agree.
            for &sj in r.s_mm.iter().step_by(10) {
                let st = r.to_contour(sj, &t.s_star_mm);
                let back = r.from_contour(st, &t.s_star_mm);
                let d = (back - sj)
                    .abs()
                    .min(pass.path.length() - (back - sj).abs());
                assert!(d < 0.5, "{name} pass {}: {sj} → {st} → {back}", r.pass);
            }
        }
    }
}

#[test]
fn the_gear_match_does_not_jump_between_teeth() {
    let (_, a) = sample("gear.nc");
    let t = &matching::tables(&a, N_SAMPLES).unwrap()[0];
    let contour = &a.passes[t.contour].path;
    // Ten teeth: consecutive sample points are 3.6° of the contour's length apart; the matched
    // points on every pass must stay well within half a tooth pitch (18°) in polar angle of
    // their contour points.
    for r in &t.rows {
        for (j, &sj) in r.s_mm.iter().enumerate() {
            let c = contour.position(t.s_star_mm[j]);
            let p = a.passes[r.pass].path.position(sj);
            let d = feedopt::geom::path::turn(c[1].atan2(c[0]), p[1].atan2(p[0]))
                .abs()
                .to_degrees();
            assert!(
                d < 15.0,
                "pass {} point {j}: {d:.1}° from its contour point",
                r.pass
            );
        }
    }
}

#[test]
fn features_radial_depth_and_engagement() {
    let (src, a) = sample("airfoil.nc");
    let prog = syntax::parse(&src);
    let comments: Vec<String> = prog
        .items()
        .iter()
        .filter(|i| matches!(i.kind, syntax::ItemKind::ParenComment { .. }))
        .map(|i| String::from_utf8_lossy(prog.text(i.span)).into_owned())
        .collect();
    let d = tool_diameter_from_comments(&comments, 1.0).expect("the sample names its tool");
    assert!((d - 3.175).abs() < 1e-9);
    let model = FeatureModel::new(&a, &FeatureSettings::default(), d).unwrap();
    let level = &a.levels[0].passes;
    let mean = |p: usize, f: &dyn Fn(&feedopt::geom::features::PointFeatures) -> f64| {
        let l = a.passes[p].path.length();
        (0..200)
            .map(|k| f(&model.at(&a, p, l * (k as f64 + 0.5) / 200.0)))
            .sum::<f64>()
            / 200.0
    };
    // α is the step-over: 0.6 (stock allowance), 0.6, 0.6, 0.4, 0.25, 0.15 mm.
    for (&p, want) in level.iter().zip([0.6, 0.6, 0.6, 0.4, 0.25, 0.15]) {
        let alpha = mean(p, &|f| f.radial_depth_mm);
        assert!((alpha - want).abs() < 0.02, "pass {p}: α = {alpha}");
    }
    // Engagement follows: the first roughing pass meets more material than the last finishing.
    let e0 = mean(level[0], &|f| f.engagement_rad);
    let e5 = mean(level[5], &|f| f.engagement_rad);
    let straight = |a_mm: f64| (1.0 - a_mm / (d / 2.0)).acos();
    assert!(
        (e0 - straight(0.6)).abs() < 0.15,
        "e0 = {e0}, straight-line value {}",
        straight(0.6)
    );
    assert!(e5 < e0 && e5 > 0.0, "e5 = {e5}");
}

#[test]
fn radial_depth_on_concentric_circles_is_the_step_over() {
    // Three full circles around the origin, radii 12, 11.5, 11 (G2, I/J centre), each
    // entered by a plunge and left by a retract.
    let mut src = String::from("G21 G90 G17 G94 (T1 D=3.175)\n");
    for r in [12.0, 11.5, 11.0] {
        src.push_str(&format!(
            "G0 X{r} Y0 Z1\nG1 Z-1 F100\nG2 X{r} Y0 I{} J0 F300\nG0 Z5\n",
            -r
        ));
    }
    src.push_str("M2\n");
    let a = analyze_text(src.as_bytes()).unwrap();
    assert_eq!(a.passes.len(), 3);
    let fam = &a.families[0];
    assert_eq!(fam.passes.len(), 3);
    let model = FeatureModel::new(&a, &FeatureSettings::default(), 3.175).unwrap();
    for (&p, want) in fam.passes.iter().zip([0.6, 0.5, 0.5]) {
        for s in [0.0, 10.0, 40.0] {
            let f = model.at(&a, p, s);
            assert!(
                (f.radial_depth_mm - want).abs() < 0.01,
                "pass {p} at {s}: {}",
                f.radial_depth_mm
            );
            assert!(
                (f.curvature_per_mm.abs()
                    - 1.0 / [12.0, 11.5, 11.0][a.passes[p].family_rank.unwrap()])
                .abs()
                    < 1e-9
            );
        }
    }
}

#[test]
fn corpus_programs_read_as_a_machinist_reads_them() {
    let Some(c) = corpus("corpus_programs_read_as_a_machinist_reads_them") else {
        return;
    };
    // led_floor (Fusion 360): a 21.4 mm square profile cut at Z−1, −2, −3, one closed pass
    // each, the same contour at every level.
    let src = c.read("led_floor/cad/nc/6mm/1024_block_14bit.nc");
    let a = analyze_text(&src).unwrap();
    assert_eq!(a.levels.len(), 3);
    assert_eq!(
        a.levels.iter().map(|l| l.z_mm).collect::<Vec<_>>(),
        vec![-1.0, -2.0, -3.0]
    );
    for p in &a.passes {
        assert!(p.closed);
        assert!((p.path.length() - 4.0 * 21.4).abs() < 1e-9);
        assert_eq!(p.same_contour.len(), 2);
        assert_eq!(p.class, PassClass::Finishing);
    }
    // The lead from the plunge point is kept apart: the pass starts where the loop does.
    assert_eq!((a.passes[0].first_line, a.passes[0].last_line), (20, 25));

    // cds.ngc (LinuxCNC, inch): a zig-zag pocket and then profiles stepping through the
    // levels; the zig-zags are open passes ('other'), the profiles closed ones. The open run
    // at Z2" is at the top of the stock (the program's comment says so), above every closed
    // loop: a link, not a level.
    let src = c.read("linuxcnc/nc_files/cds.ngc");
    let a = analyze_text(&src).unwrap();
    assert_eq!(a.levels.len(), 5);
    assert!(a.levels.iter().all(|l| l.z_mm < 50.8 - 1.0));
    assert!(a.passes.iter().filter(|p| p.closed).count() >= 2);
    assert!(
        a.passes
            .iter()
            .filter(|p| !p.closed)
            .all(|p| p.class == PassClass::Other)
    );

    // FreeCAD's test_linuxcnc_00 feeds with no F word in force, and cncjs's calibration
    // pattern has a bad arc radius: LinuxCNC (and our interpreter) refuse them, the lenient
    // reading analyses them.
    let lenient = Settings {
        lenient: true,
        ..Settings::default()
    };
    let read = |rel: &str| {
        let src = c.read(rel);
        let prog = syntax::parse(&src);
        assert!(
            interp::interpret(&prog, &Settings::default()).has_errors(),
            "{rel}"
        );
        let out = interp::interpret(&prog, &lenient);
        assert!(!out.has_errors(), "{rel}");
        analyze(&out.segments, &PassSettings::default()).unwrap()
    };
    // A 10 mm square profile stepped down 1 mm at a time from Z9 to Z0.
    let a = read("freecad/src/Mod/Path/PathTests/test_linuxcnc_00.ngc");
    assert_eq!(a.levels.len(), 10);
    assert_eq!(
        a.levels.iter().map(|l| l.z_mm).collect::<Vec<_>>(),
        (0..10).rev().map(f64::from).collect::<Vec<_>>()
    );
    assert!(
        a.passes
            .iter()
            .all(|p| p.closed && (p.path.length() - 40.0).abs() < 1e-9)
    );
    // Four triangular pockets cut from the inside out in nested loops (six loops per pocket
    // down to Z−5, four below), 0.5 mm per level from Z−3 to Z−7.5; then a single profile
    // pass per level down to Z−10.
    let a = read("cncjs/examples/gcode/Circle_Diamond_Square_Calibration.gcode");
    assert_eq!(a.levels.len(), 15);
    for (li, level) in a.levels.iter().enumerate() {
        let fams: std::collections::BTreeSet<_> =
            level.passes.iter().map(|&p| a.passes[p].family).collect();
        let (passes, families) = match li {
            0..=4 => (24, 4),
            5..=9 => (16, 4),
            _ => (1, 1),
        };
        assert_eq!(
            (level.passes.len(), fams.len()),
            (passes, families),
            "level {li} at Z{}",
            level.z_mm
        );
    }
    // In a pocket the loops grow outward: the last, largest loop is the final contour.
    let fam = &a.families[0];
    let lengths: Vec<f64> = fam
        .passes
        .iter()
        .map(|&p| a.passes[p].path.length())
        .collect();
    assert!(lengths.windows(2).all(|w| w[0] < w[1]), "{lengths:?}");
    assert_eq!(a.passes[fam.innermost()].class, PassClass::Finishing);

    // CamBam's communicator: 85 levels of 0.1 mm to 1 mm, every pass a closed loop.
    let src = c.read("universal-gcode-sender/test_files/communicator.nc");
    let a = analyze_text(&src).unwrap();
    assert_eq!(a.levels.len(), 85);
    assert!(a.passes.iter().all(|p| p.closed));
}

#[test]
fn dialect_fixtures_read_as_a_machinist_reads_them() {
    // Fusion 360-like: a 21.4 mm square profile cut at Z−1, −2, −3, one closed pass each, the
    // same contour at every level; the lead from the plunge point is kept apart.
    let a = analyze_text(&dialect_fixture("fusion360_square.nc")).unwrap();
    assert_eq!(
        a.levels.iter().map(|l| l.z_mm).collect::<Vec<_>>(),
        vec![-1.0, -2.0, -3.0]
    );
    for p in &a.passes {
        assert!(p.closed);
        assert!((p.path.length() - 4.0 * 21.4).abs() < 1e-9);
        assert_eq!(p.same_contour.len(), 2);
        assert_eq!(p.class, PassClass::Finishing);
    }
    assert_eq!((a.passes[0].first_line, a.passes[0].last_line), (19, 22));

    // LinuxCNC-like inch program: a zig-zag per level (open, 'other') and a 2 × 1.6 in
    // profile (closed).
    let a = analyze_text(&dialect_fixture("linuxcnc_inch_pocket.ngc")).unwrap();
    assert_eq!(a.levels.len(), 3);
    let closed: Vec<_> = a.passes.iter().filter(|p| p.closed).collect();
    assert_eq!(closed.len(), 3);
    assert!(
        closed
            .iter()
            .all(|p| (p.path.length() - 2.0 * 3.6 * 25.4).abs() < 1e-6)
    );
    assert!(
        a.passes
            .iter()
            .filter(|p| !p.closed)
            .all(|p| p.class == PassClass::Other)
    );

    // FreeCAD's LinuxCNC post feeding with no F word in force: refused as LinuxCNC does, read
    // by the lenient reading: a 10 mm square stepped down from Z3 to Z0.
    let src = dialect_fixture("freecad_linuxcnc_nofeed.ngc");
    let prog = syntax::parse(&src);
    assert!(interp::interpret(&prog, &Settings::default()).has_errors());
    let lenient = Settings {
        lenient: true,
        ..Settings::default()
    };
    let out = interp::interpret(&prog, &lenient);
    assert!(!out.has_errors());
    let a = analyze(&out.segments, &PassSettings::default()).unwrap();
    assert_eq!(
        a.levels.iter().map(|l| l.z_mm).collect::<Vec<_>>(),
        vec![3.0, 2.0, 1.0, 0.0]
    );
    assert!(
        a.passes
            .iter()
            .all(|p| p.closed && (p.path.length() - 40.0).abs() < 1e-9)
    );

    // FreeCAD's grbl post: K0.000 on every G17 arc, a 20 mm square with 2 mm corner arcs.
    let a = analyze_text(&dialect_fixture("freecad_grbl_k0.nc")).unwrap();
    assert_eq!(a.levels.len(), 2);
    let want = 4.0 * 16.0 + std::f64::consts::TAU * 2.0;
    assert!(
        a.passes
            .iter()
            .all(|p| p.closed && (p.path.length() - want).abs() < 1e-9)
    );

    // CamBam-like: three small loops per level, 4-decimal coordinates, CR LF line ends.
    let a = analyze_text(&dialect_fixture("cambam_loops.nc")).unwrap();
    assert_eq!(a.levels.len(), 3);
    assert_eq!(a.passes.len(), 9);
    assert!(a.passes.iter().all(|p| p.closed));

    // jscut-like: the passes are linked by G1 moves at the clearance height (a link above the
    // stock top, no pass), the contours at Z−0.5 and Z−1 are closed 30 × 20 mm rectangles.
    let a = analyze_text(&dialect_fixture("jscut_links.gcode")).unwrap();
    let cut: Vec<_> = a.passes.iter().filter(|p| p.closed).collect();
    assert_eq!(cut.len(), 2);
    assert_eq!(a.passes.len(), 2, "the link is no pass");
    assert!(cut.iter().all(|p| (p.path.length() - 100.0).abs() < 1e-9));
    assert_eq!(
        cut.iter()
            .map(|p| a.levels[p.level].z_mm)
            .collect::<Vec<_>>(),
        vec![-0.5, -1.0]
    );

    // LinuxCNC O-words: one subroutine called in a while loop cuts a 15 mm square at three
    // depths; the canned drilling cycles make no pass.
    let a = analyze_text(&dialect_fixture("linuxcnc_owords.ngc")).unwrap();
    let cut: Vec<_> = a.passes.iter().filter(|p| p.closed).collect();
    assert_eq!(
        cut.iter()
            .map(|p| a.levels[p.level].z_mm)
            .collect::<Vec<_>>(),
        vec![-0.5, -1.0, -1.5]
    );
    assert!(cut.iter().all(|p| (p.path.length() - 60.0).abs() < 1e-9));
}

#[test]
fn passes_svg_has_a_title_a_scale_bar_pass_ids_and_the_classes_present() {
    let dir = crate::run::tmp_dir("passes", "svg");
    let out_svg = dir.join("tensile.svg");
    let out = crate::run::feedopt(
        &[
            "passes",
            "samples/tensile.nc",
            "--svg",
            out_svg.to_str().unwrap(),
            "--svg-level",
            "1",
        ],
        None,
    );
    assert!(out.status.success(), "{}", crate::run::text(&out.stderr));
    let svg = std::fs::read_to_string(&out_svg).unwrap();
    let texts = crate::run::svg_texts(&svg);
    assert!(
        svg.contains(r#"font-weight="bold">tensile: level 1, Z -3.000 mm, 6 passes</text>"#),
        "{texts:?}"
    );
    // Level 1 holds passes 6..=11, each labelled once.
    for id in 6..12 {
        assert!(
            svg.contains(&format!(r#"paint-order="stroke">{id}</text>"#)),
            "no label for pass {id}"
        );
    }
    assert!(texts.contains(&"10 mm".to_string()), "{texts:?}");
    assert!(svg.contains(r#"class="scale-bar""#));
    for class in ["roughing", "semi-finishing", "finishing"] {
        assert!(texts.contains(&class.to_string()), "{class}: {texts:?}");
    }
    assert!(!texts.contains(&"other".to_string()), "{texts:?}");

    // A program with an open pass (zig-zags) lists 'other', and only what it has.
    let out = crate::run::feedopt(
        &[
            "passes",
            "tests/data/dialects/linuxcnc_inch_pocket.ngc",
            "--svg",
            out_svg.to_str().unwrap(),
        ],
        None,
    );
    assert!(out.status.success(), "{}", crate::run::text(&out.stderr));
    let texts = crate::run::svg_texts(&std::fs::read_to_string(&out_svg).unwrap());
    assert!(texts.contains(&"other".to_string()), "{texts:?}");
    assert!(!texts.contains(&"roughing".to_string()), "{texts:?}");
}

#[test]
fn scale_bars_are_round_lengths() {
    use feedopt::geom::svg::scale_bar_mm;
    assert_eq!(scale_bar_mm(95.0), 10.0);
    assert_eq!(scale_bar_mm(40.0), 5.0);
    assert_eq!(scale_bar_mm(12.0), 2.0);
    assert_eq!(scale_bar_mm(3.0), 0.5);
}

#[test]
fn bad_input_gives_a_clear_message() {
    // Only rapids.
    let e = analyze_text(b"G0 X1 Y1 Z1\nG0 X5\n").unwrap_err();
    assert_eq!(e, PassError::NoPasses);
    assert!(e.to_string().contains("no cutting pass found"));
    // A spiral (helical ramp) that never stays at one Z.
    let e = analyze_text(
        b"G0 X5 Y0 Z0\nG1 F100\nG2 X5 Y0 Z-1 I-5 J0\nG2 X5 Y0 Z-2 I-5 J0\nG2 X5 Y0 Z-3 I-5 J0\n",
    )
    .unwrap_err();
    assert_eq!(e, PassError::NoPasses);
    // An open contour at a single level: a pass, class 'other', and notes saying so.
    let a = analyze_text(b"G0 X0 Y0 Z1\nG1 Z-1 F100\nG1 X10\nG1 X10 Y10\nG1 X20 Y10\n").unwrap();
    assert_eq!(a.passes.len(), 1);
    assert!(!a.passes[0].closed);
    assert_eq!(a.passes[0].class, PassClass::Other);
    assert!(a.notes.iter().any(|n| n.contains("open pass")));
    assert!(a.notes.iter().any(|n| n.contains("single Z level")));
    assert!(matching::tables(&a, N_SAMPLES).unwrap().is_empty());
    // Settings are validated.
    let s = PassSettings {
        finishing_max_mm: 2.0,
        ..PassSettings::default()
    };
    let prog = syntax::parse(b"G1 X1 F1\n");
    let out = interp::interpret(&prog, &Settings::default());
    assert!(matches!(
        analyze(&out.segments, &s),
        Err(PassError::Settings(_))
    ));
}

#[test]
fn class_overrides() {
    let src =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/tensile.nc")).unwrap();
    let prog = syntax::parse(&src);
    let out = interp::interpret(&prog, &Settings::default());
    let mut s = PassSettings::default();
    s.class_overrides.insert(0, PassClass::Finishing);
    let a = analyze(&out.segments, &s).unwrap();
    assert_eq!(a.passes[0].class, PassClass::Finishing);
    assert!(a.passes[0].class_overridden);
    assert_eq!(a.passes[1].class, PassClass::Roughing);
}
