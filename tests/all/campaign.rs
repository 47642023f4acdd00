//! A small campaign (the rounded rectangle, two levels) through the whole loop: conservative
//! passes, learning from the twin's logs, an optimized pass, the report and its files.

use feedopt::campaign::Mode;
use feedopt::campaign::run::{CampaignSettings, PartInput, run};
use feedopt::twin::Machine;

fn machine() -> Machine {
    machine_file("nomad3")
}

fn machine_file(name: &str) -> Machine {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("samples/{name}.json"));
    Machine::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn campaign_small_part_optimizes_faster_within_limits() {
    let source = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/samples/rounded_rectangle.nc"
    ))
    .unwrap();
    let dir = std::env::temp_dir().join(format!("feedopt-campaign-test-{}", std::process::id()));
    let settings = CampaignSettings {
        max_levels: Some(2),
        iteration_budget_per_s: 1e5,
        ..Default::default()
    };
    let mut calls = 0;
    let report = run(
        &PartInput {
            name: "samples/rounded_rectangle.nc",
            source: &source,
        },
        &machine(),
        &settings,
        Some(&dir),
        &mut |_| calls += 1,
    )
    .unwrap();
    assert_eq!(report.passes.len(), 4);
    assert_eq!(calls, 4, "progress after every pass");
    assert_eq!(report.passes[0].mode, Mode::Conservative { percent: 40.0 });
    assert_eq!(report.passes[2].mode, Mode::Conservative { percent: 45.0 });
    let last = &report.passes[3];
    assert_eq!(last.mode, Mode::Optimized, "fell back: {:?}", last.fallback);
    assert!(
        last.cycle_time_s < last.conservative_time_s,
        "optimized {} s vs conservative {} s",
        last.cycle_time_s,
        last.conservative_time_s
    );
    for p in &report.passes {
        assert_eq!(p.violations.total(), 0, "pass {}: {:?}", p.id, p.violations);
        assert!(
            p.max_contour_error_um <= p.contour_error_limit_um,
            "pass {}",
            p.id
        );
        assert!(p.max_torque_nm <= p.torque_limit_nm, "pass {}", p.id);
    }
    let q = last
        .prediction
        .expect("the optimized pass was predicted before it was cut");
    // The 3σ bound, its noise taken from the pass's own class, covers the measured points of
    // the optimized pass (issue 15: at least 99 %), and its width is reported.
    assert!(q.bound_coverage >= 0.99 && q.bound_coverage <= 1.0, "{q:?}");
    // The bound the optimizer constrained, read at each cell's highest feed, covers the
    // cells' peaks, the samples the violations count.
    assert!(
        q.constraint_coverage >= 0.99 && q.constraint_coverage <= 1.0,
        "{q:?}"
    );
    assert!(
        q.bound_half_width_contour_error_um > 0.0 && q.bound_half_width_contour_error_um < 45.0,
        "{q:?}"
    );
    assert!(report.total.cycle_time_s < report.total.conservative_time_s);
    // points.csv holds what the coverages compare: counted from it, they are the report's.
    let text = std::fs::read_to_string(dir.join("pass_03/points.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<Option<f64>>> = lines
        .map(|l| l.split(',').map(|f| f.parse().ok()).collect())
        .collect();
    assert_eq!(rows.len(), 101);
    let share = |pairs: &[(&str, &str)]| {
        let (mut held, mut total) = (0usize, 0usize);
        for r in &rows {
            for (value, bound) in pairs {
                if let (Some(v), Some(b)) = (r[col(value)], r[col(bound)]) {
                    held += usize::from(v <= b);
                    total += 1;
                }
            }
        }
        held as f64 / total as f64
    };
    let points = [
        ("contour_error_um", "contour_error_bound_um"),
        ("torque_nm", "torque_bound_nm"),
    ];
    let cells = [
        ("cell_peak_contour_error_um", "cell_contour_error_bound_um"),
        ("cell_peak_torque_nm", "cell_torque_bound_nm"),
    ];
    assert_eq!(share(&points), q.bound_coverage);
    assert_eq!(share(&cells), q.constraint_coverage);
    // And the calibration: each row's z against the point's own band, from the file.
    let z_stats = |value: &str, mean: &str, sigma: &str| {
        let z: Vec<f64> = rows
            .iter()
            .filter_map(|r| Some((r[col(value)]? - r[col(mean)]?) / r[col(sigma)]?))
            .collect();
        let m = z.iter().sum::<f64>() / z.len() as f64;
        let var = z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64 - m * m;
        (m, var.max(0.0).sqrt(), z.len())
    };
    for (stats, (value, mean, sigma)) in [
        (
            q.calibration.contour_error,
            (
                "contour_error_um",
                "contour_error_mean_um",
                "contour_error_sigma_um",
            ),
        ),
        (
            q.calibration.torque,
            ("torque_nm", "torque_mean_nm", "torque_sigma_nm"),
        ),
    ] {
        let (m, sd, n) = z_stats(value, mean, sigma);
        assert_eq!(stats.points, n, "{value}");
        assert!(n > 90, "{value}: {n} rows");
        assert!((stats.z_mean - m).abs() < 1e-9, "{value}: {stats:?} vs {m}");
        assert!((stats.z_sd - sd).abs() < 1e-9, "{value}: {stats:?} vs {sd}");
        // Not a degenerate band: the rows scatter within it.
        assert!(
            stats.z_sd > 0.05 && stats.z_mean.abs() < 3.0,
            "{value}: {stats:?}"
        );
    }
    // The expected violations: each cell adds its band's tail over the limit, at least the
    // 3σ tail where the bound reaches the limit, at most one.
    let e = last.expected_violations.expect("a predicted pass");
    for (expected, (bound, limit)) in [
        (
            e.contour_error,
            ("cell_contour_error_bound_um", "contour_error_limit_um"),
        ),
        (e.torque, ("cell_torque_bound_nm", "torque_limit_nm")),
    ] {
        let cells: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| Some((r[col(bound)]?, r[col(limit)]?)))
            .collect();
        let binding = cells.iter().filter(|(b, l)| b >= l).count();
        assert!(
            expected >= 0.00134 * binding as f64 && expected <= cells.len() as f64,
            "{bound}: {expected} with {binding} of {} cells binding",
            cells.len()
        );
    }
    assert!(report.passes[0].expected_violations.is_none());
    let sum: f64 = report
        .passes
        .iter()
        .filter_map(|p| p.expected_violations)
        .map(|e| e.total())
        .sum();
    assert!((report.total.expected_violations.total() - sum).abs() < 1e-12);
    assert!(last.files.iter().any(|f| f == "pass_03/points.csv"));
    assert!(
        !report.passes[0]
            .files
            .iter()
            .any(|f| f.ends_with("points.csv"))
    );
    // The files the report names exist; the report is JSON with the fields.
    for p in &report.passes {
        for f in &p.files {
            assert!(dir.join(f).is_file(), "{f}");
        }
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    for key in [
        "cycle_time_s",
        "max_contour_error_um",
        "violations",
        "backups",
        "slp_iterations",
        "compute_time_s",
    ] {
        assert!(json["passes"][3].get(key).is_some(), "{key}");
    }
    assert!(json["passes"][3]["bound_coverage"].is_number());
    assert!(json["passes"][3]["constraint_coverage"].is_number());
    assert!(json["passes"][3]["bound_half_width_contour_error_um"].is_number());
    assert!(json["passes"][3]["calibration"]["torque"]["z_sd"].is_number());
    assert!(json["passes"][3]["calibration"]["contour_error"]["points"].is_u64());
    assert!(json["passes"][3]["expected_violations"]["torque"].is_number());
    assert!(json["total"]["expected_violations"]["contour_error"].is_number());
    // The charts: titled by the part's name, not its path; the cycle-time chart's categories
    // are passes; the contour error's 3σ band never goes below zero.
    let svg = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
    let texts = crate::run::svg_texts(&svg("cycle_time.svg"));
    assert!(
        texts.contains(&"rounded_rectangle (pass-to-pass): cycle time per pass".to_string()),
        "{texts:?}"
    );
    assert!(texts.contains(&"pass".to_string()), "{texts:?}");
    assert!(!texts.iter().any(|t| t.contains("samples/")), "{texts:?}");
    let texts = crate::run::svg_texts(&svg("pass_03/contour_error.svg"));
    assert!(
        texts[0].starts_with("rounded_rectangle: pass 3: "),
        "{texts:?}"
    );
    assert!(
        !texts
            .iter()
            .any(|t| t.starts_with('-') && t[1..].parse::<f64>().is_ok()),
        "a negative contour error on the axis: {texts:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The protocol's conservative level follows the machine file's `conservative_fraction`:
/// stiff_fast, with twice the Nomad's kinematic limits and its spindle and tool, runs its
/// first level at 0.2 of them, the Nomad's 0.4 in mm/s, and so in the same time.
#[test]
fn the_conservative_level_follows_the_machine_files_share() {
    let source = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/samples/rounded_rectangle.nc"
    ))
    .unwrap();
    let fast = machine_file("stiff_fast");
    let settings = CampaignSettings {
        max_levels: Some(1),
        ..Default::default()
    };
    let input = PartInput {
        name: "samples/rounded_rectangle.nc",
        source: &source,
    };
    let nomad = run(&input, &machine(), &settings, None, &mut |_| {}).unwrap();
    let stiff = run(&input, &fast, &settings, None, &mut |_| {}).unwrap();
    assert_eq!(fast.limits.feed_mm_s, 2.0 * machine().limits.feed_mm_s);
    assert_eq!(stiff.passes.len(), nomad.passes.len());
    for (s, n) in stiff.passes.iter().zip(&nomad.passes) {
        let (twenty, forty) = (
            Mode::Conservative { percent: 20.0 },
            Mode::Conservative { percent: 40.0 },
        );
        assert_eq!((s.mode, n.mode), (twenty, forty), "pass {}", s.id);
        assert!(
            (s.conservative_time_s - n.conservative_time_s).abs() < 1e-9,
            "pass {}: {} s against {} s",
            s.id,
            s.conservative_time_s,
            n.conservative_time_s
        );
        assert_eq!(s.cycle_time_s, s.conservative_time_s);
    }
}

#[test]
fn campaign_refuses_a_broken_program_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("feedopt-campaign-bad-{}", std::process::id()));
    let e = run(
        &PartInput {
            name: "bad.nc",
            source: b"G21 G90\nG1 X10 Y10 F100\nG2 X20 Y0 R2\n",
        },
        &machine(),
        &CampaignSettings::default(),
        Some(&dir),
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("bad.nc:3:"), "{e}");
    assert!(!dir.exists());
}

#[test]
fn repost_refuses_bad_logs_and_models_and_overwrites_nothing() {
    use crate::run::{feedopt, text, tmp_dir};
    let d = tmp_dir("repost", "bad");
    let out = d.join("out.nc");
    let model = d.join("model.json");
    std::fs::write(&out, "keep me\n").unwrap();
    let header = "t_s,x_ref_mm,y_ref_mm,z_ref_mm,x_mm,y_mm,z_mm,spindle_torque_nm,spindle_rpm\n";
    let log42 = d.join("pass_42.csv");
    std::fs::write(&log42, format!("{header}0,0,0,0,0,0,0,0,0\n")).unwrap();
    let unnamed = d.join("log.csv");
    std::fs::write(&unnamed, header).unwrap();
    let store_of_other_part = d.join("other.json");
    std::fs::write(
        &store_of_other_part,
        "{\"format\": \"feedopt-model\", \"version\": 1}",
    )
    .unwrap();
    let cases: [(&std::path::Path, &std::path::Path, &str); 3] = [
        (&log42, &model, "log of pass 42"),
        (&unnamed, &model, "name the pass"),
        (&log42, &store_of_other_part, "cannot use model store"),
    ];
    for (log, store, want) in cases {
        let r = feedopt(
            &[
                "repost",
                "--program",
                "samples/rounded_rectangle.nc",
                "--tool-diameter",
                "3.175",
                "--model",
                store.to_str().unwrap(),
                "--logs",
                log.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            None,
        );
        let err = text(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{want}: {err}");
        assert!(err.contains(want), "{want}: {err}");
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "keep me\n");
        assert!(!model.exists(), "no store written on failure");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn campaign_can_run_what_the_controller_makes_of_the_reposted_program() {
    let source = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/samples/rounded_rectangle.nc"
    ))
    .unwrap();
    let planner = feedopt::post::planner::PlannerSettings::default();
    let settings = CampaignSettings {
        max_levels: Some(2),
        write_csv: false,
        write_plots: false,
        execution: Some(planner),
        ..Default::default()
    };
    let report = run(
        &PartInput {
            name: "rounded_rectangle",
            source: &source,
        },
        &machine(),
        &settings,
        None,
        &mut |_| {},
    )
    .unwrap();
    let last = &report.passes[3];
    assert_eq!(last.mode, Mode::Optimized, "fell back: {:?}", last.fallback);
    // Never slower than the conservative profile, never over a measured limit.
    assert!(last.cycle_time_s <= last.conservative_time_s);
    for p in &report.passes {
        assert_eq!(p.violations.total(), 0, "pass {}: {:?}", p.id, p.violations);
    }
    // The honest baseline: the conservative feed with the full acceleration and jerk.
    assert!(last.conservative_full_kinematics_time_s <= last.conservative_time_s);
    assert!(report.total.conservative_full_kinematics_time_s > 0.0);
}

#[test]
fn a_report_controller_adds_the_planned_times_and_changes_nothing_else() {
    let source = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/samples/rounded_rectangle.nc"
    ))
    .unwrap();
    let input = PartInput {
        name: "rounded_rectangle",
        source: &source,
    };
    let base = CampaignSettings {
        max_levels: Some(2),
        write_csv: false,
        write_plots: false,
        ..Default::default()
    };
    let planner = feedopt::post::planner::PlannerSettings::default();
    let with = CampaignSettings {
        report_controller: Some(planner),
        ..base.clone()
    };
    let plain = run(&input, &machine(), &base, None, &mut |_| {}).unwrap();
    let timed = run(&input, &machine(), &with, None, &mut |_| {}).unwrap();
    assert!(plain.passes.iter().all(|p| p.controller_time_s.is_none()));
    assert_eq!(plain.total.controller_time_s, None);
    for (a, b) in plain.passes.iter().zip(&timed.passes) {
        assert_eq!(a.cycle_time_s, b.cycle_time_s, "pass {}", a.id);
        assert_eq!(
            a.max_contour_error_um, b.max_contour_error_um,
            "pass {}",
            a.id
        );
        let c = b.controller_time_s.unwrap();
        // The controller runs a pass at least as long as its length at F_max takes.
        assert!(
            c >= b.length_mm / 15.0 && c.is_finite(),
            "pass {}: {c} s",
            b.id
        );
    }
    let sum: f64 = timed
        .passes
        .iter()
        .filter_map(|p| p.controller_time_s)
        .sum();
    assert_eq!(timed.total.controller_time_s, Some(sum));
    // A conservative pass at 40 % of F_max plans no faster than its length at that feed.
    let first = &timed.passes[0];
    assert!(first.controller_time_s.unwrap() >= first.length_mm / (0.4 * 15.0));
    // Under controller execution the twin runs the controller's plan of the optimized pass:
    // the report's controller time is that motion's time.
    let exec = CampaignSettings {
        execution: Some(planner),
        ..base
    };
    let r = run(&input, &machine(), &exec, None, &mut |_| {}).unwrap();
    let last = &r.passes[3];
    assert_eq!(last.mode, Mode::Optimized, "fell back: {:?}", last.fallback);
    let c = last.controller_time_s.unwrap();
    assert!(
        (c - last.cycle_time_s).abs() <= 0.002,
        "{c} s vs {} s",
        last.cycle_time_s
    );
}

#[test]
fn no_pass_runs_slower_than_its_conservative_profile() {
    // Issue 15 item 7 on a real sample part: the airfoil's first two levels, pass-to-pass,
    // with the default optimizer. Every pass the protocol optimizes either runs its optimized
    // plan, no slower than the same pass at the conservative feed, or runs that conservative
    // profile and says why.
    let source = feedopt::samples::generate(feedopt::samples::Part::Airfoil);
    let settings = CampaignSettings {
        max_levels: Some(2),
        write_csv: false,
        write_plots: false,
        ..Default::default()
    };
    let input = PartInput {
        name: "airfoil",
        source: source.as_bytes(),
    };
    let report = run(&input, &machine(), &settings, None, &mut |_| {}).unwrap();
    let planned: Vec<_> = report
        .passes
        .iter()
        .filter(|p| p.planned_by.is_some())
        .collect();
    assert_eq!(
        planned.len(),
        5,
        "level 2 after its first pass is optimized"
    );
    for p in &report.passes {
        assert!(
            p.cycle_time_s <= p.conservative_time_s + 1e-9,
            "pass {} ran {} s, slower than its conservative profile's {} s",
            p.id,
            p.cycle_time_s,
            p.conservative_time_s
        );
        match (&p.fallback, p.mode) {
            (Some(why), Mode::Conservative { percent }) => {
                assert_eq!(percent, 40.0, "pass {}", p.id);
                assert_eq!(p.cycle_time_s, p.conservative_time_s, "pass {}", p.id);
                assert!(
                    why.contains("conservative profile") || why.contains("limit"),
                    "{why}"
                );
            }
            (Some(why), Mode::Optimized) => panic!("pass {}: optimized yet fell back: {why}", p.id),
            (None, _) => {}
        }
        if p.planned_by.is_some() {
            assert_eq!(p.planned_by.as_deref(), Some("caps"), "pass {}", p.id);
            assert!(
                p.predicted_bound_ratio.is_some_and(f64::is_finite),
                "pass {}",
                p.id
            );
        } else {
            assert!(p.predicted_bound_ratio.is_none(), "pass {}", p.id);
        }
    }
    assert!(
        planned.iter().any(|p| p.mode == Mode::Optimized),
        "every optimized pass fell back"
    );
}

#[test]
fn the_last_level_the_oracle_is_asked_about_is_the_campaigns_last() {
    use feedopt::campaign::oracle::last_level_passes;
    let source = feedopt::samples::generate(feedopt::samples::Part::Tensile);
    let input = PartInput {
        name: "tensile",
        source: source.as_bytes(),
    };
    let m = machine();
    assert_eq!(
        last_level_passes(&input, &m, None).unwrap(),
        (12..18).collect::<Vec<_>>()
    );
    assert_eq!(
        last_level_passes(&input, &m, Some(2)).unwrap(),
        (6..12).collect::<Vec<_>>()
    );
    assert_eq!(
        last_level_passes(&input, &m, Some(99)).unwrap(),
        (12..18).collect::<Vec<_>>()
    );
    assert!(last_level_passes(&input, &m, Some(0)).unwrap().is_empty());
}
