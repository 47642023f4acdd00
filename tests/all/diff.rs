//! `feedopt diff` and `feedopt rewrite --profile` as a user runs them: re-post, then prove the
//! geometry unchanged; a moved endpoint named by file:line; plausible planner times; JSON;
//! bad input gives a clear error and overwrites nothing.

use crate::run::{feedopt, text};
use std::path::PathBuf;

fn tmp_dir(name: &str) -> PathBuf {
    crate::run::tmp_dir("diff", name)
}

/// An optimizer-style trajectory CSV: `s` 0..1 and a sinusoidal `feed_mm_s` in 5..13 mm/s.
fn profile_csv() -> String {
    let mut s = String::from("t_s,x_mm,y_mm,z_mm,spindle_rpm,s,feed_mm_s\n");
    for i in 0..=500 {
        let u = i as f64 / 500.0;
        let f = 9.0 + 4.0 * (std::f64::consts::TAU * 3.0 * u).sin();
        s.push_str(&format!("{},0,0,0,10000,{u},{f}\n", i as f64 * 0.001));
    }
    s
}

fn path_str(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn repost_then_diff_proves_the_geometry() {
    let d = tmp_dir("repost");
    let prof = d.join("p.csv");
    std::fs::write(&prof, profile_csv()).unwrap();
    let out_nc = d.join("out.nc");
    for split in [None, Some("1.5")] {
        let mut args = vec![
            "rewrite",
            "samples/tensile.nc",
            "--profile",
            path_str(&prof),
            "--pass",
            "4",
            "-o",
            path_str(&out_nc),
        ];
        if let Some(l) = split {
            args.extend(["--split-mm", l]);
        }
        let r = feedopt(&args, None);
        assert!(r.status.success(), "{}", text(&r.stderr));
        let r = feedopt(
            &["diff", "samples/tensile.nc", path_str(&out_nc), "--json"],
            None,
        );
        assert!(r.status.success(), "{}", text(&r.stderr));
        let v: serde_json::Value = serde_json::from_str(text(&r.stdout).trim()).unwrap();
        assert_eq!(v["same_geometry"], true);
        let changes = v["feed_changes"].as_array().unwrap();
        assert!(!changes.is_empty());
        for c in changes {
            assert!(c["new_mm_min"].as_f64().unwrap() <= 900.0 * 1.0005, "{c}");
        }
        let a = v["time"]["a"]["passes"][4]["time_s"].as_f64().unwrap();
        let b = v["time"]["b"]["passes"][4]["time_s"].as_f64().unwrap();
        // 6 mm/s before, 5..13 mm/s after: faster.
        assert!(b < a, "{a} {b}");
        // Other passes keep their time.
        let a0 = v["time"]["a"]["passes"][0]["time_s"].as_f64().unwrap();
        let b0 = v["time"]["b"]["passes"][0]["time_s"].as_f64().unwrap();
        assert!((a0 - b0).abs() < 1e-9);
    }
    // As a filter: program on standard input, result on standard output.
    let src = std::fs::read(format!(
        "{}/samples/rounded_rectangle.nc",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let r = feedopt(
        &["rewrite", "-", "--profile", path_str(&prof), "--pass", "1"],
        Some(&src),
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    assert!(r.stdout != src && !r.stdout.is_empty());
}

#[test]
fn diff_names_a_moved_endpoint() {
    let d = tmp_dir("moved");
    let src = std::fs::read_to_string(format!(
        "{}/samples/rounded_rectangle.nc",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    // Line 14: the end of `G1 X26.000` of the first pass moves sideways by 5 µm. (Moved
    // along a tangent, the line would still lie on the original path within tolerance; the
    // first block that leaves it would be the arc after.)
    let lines: Vec<&str> = src.lines().collect();
    assert_eq!(lines[13], "G1 X26.000");
    let moved = src.replacen("G1 X26.000\n", "G1 X26.000 Y-0.495\n", 1);
    let b = d.join("moved.nc");
    std::fs::write(&b, &moved).unwrap();
    let r = feedopt(
        &["diff", "samples/rounded_rectangle.nc", path_str(&b)],
        None,
    );
    assert_eq!(r.status.code(), Some(1));
    let err = text(&r.stderr);
    assert!(
        err.contains("samples/rounded_rectangle.nc:14: ") && err.contains("moved.nc:14: "),
        "{err}"
    );
    // With a looser tolerance it is the same geometry.
    let r = feedopt(
        &[
            "diff",
            "samples/rounded_rectangle.nc",
            path_str(&b),
            "--tol-mm",
            "0.01",
        ],
        None,
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    // JSON names both blocks too.
    let r = feedopt(
        &[
            "diff",
            "samples/rounded_rectangle.nc",
            path_str(&b),
            "--json",
        ],
        None,
    );
    assert_eq!(r.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_str(text(&r.stdout).trim()).unwrap();
    assert_eq!(v["first_difference"]["a"]["line"], 14);
    assert_eq!(v["first_difference"]["b"]["line"], 14);
}

#[test]
fn planner_time_of_a_line_is_the_trapezoid() {
    let d = tmp_dir("planner");
    let a = d.join("a.nc");
    std::fs::write(&a, "G21 G1 X100 F600\n").unwrap();
    let r = feedopt(
        &[
            "diff",
            path_str(&a),
            path_str(&a),
            "--json",
            "--acc-mm-s2",
            "250",
        ],
        None,
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    let v: serde_json::Value = serde_json::from_str(text(&r.stdout).trim()).unwrap();
    let t = v["time"]["a"]["total_s"].as_f64().unwrap();
    // L/F + F/A = 100/10 + 10/250.
    assert!((t - 10.04).abs() < 1e-9, "{t}");
    assert_eq!(v["feed_changes"].as_array().unwrap().len(), 0);

    // An optimizer trajectory of 7.5 s for pass 0 of B replaces the planner's time.
    let traj = d.join("t.csv");
    std::fs::write(
        &traj,
        "t_s,x_mm,y_mm,z_mm,spindle_rpm\n0.5,0,0,0,0\n8.0,100,0,0,0\n",
    )
    .unwrap();
    let arg = format!("B:0={}", path_str(&traj));
    let r = feedopt(
        &[
            "diff",
            path_str(&a),
            path_str(&a),
            "--json",
            "--trajectory",
            &arg,
        ],
        None,
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    let v: serde_json::Value = serde_json::from_str(text(&r.stdout).trim()).unwrap();
    assert_eq!(v["time"]["b"]["passes"][0]["source"], "trajectory");
    assert_eq!(v["time"]["a"]["passes"][0]["source"], "planner");
    assert!((v["time"]["b"]["total_s"].as_f64().unwrap() - 7.5).abs() < 1e-9);
    let arg = format!("B:3={}", path_str(&traj));
    let r = feedopt(
        &["diff", path_str(&a), path_str(&a), "--trajectory", &arg],
        None,
    );
    assert_eq!(r.status.code(), Some(2));
    assert!(text(&r.stderr).contains("no pass 3"), "{}", text(&r.stderr));
}

#[test]
fn bad_input_is_a_clear_error_and_nothing_is_overwritten() {
    let d = tmp_dir("bad");
    let out_nc = d.join("out.nc");
    std::fs::write(&out_nc, "keep me\n").unwrap();
    let bare = d.join("bare.csv");
    std::fs::write(&bare, "t_s,x_mm,y_mm,z_mm,spindle_rpm\n0,0,0,0,0\n").unwrap();
    let good = d.join("good.csv");
    std::fs::write(&good, profile_csv()).unwrap();
    let cases: [(&[&str], &str); 5] = [
        (
            &["--profile", path_str(&bare), "--pass", "1"],
            "lacks the column `s`",
        ),
        (
            &["--profile", path_str(&good), "--pass", "42"],
            "no pass 42",
        ),
        (
            &["--profile", path_str(&good), "--pass", "1", "--split-mm=-1"],
            "--split-mm",
        ),
        (
            &[
                "--profile",
                path_str(&good),
                "--pass",
                "1",
                "--max-feed-mm-s",
                "nan",
            ],
            "max_feed_mm_s",
        ),
        (
            &["--profile", "/nonexistent/p.csv", "--pass", "1"],
            "cannot open",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec![
            "rewrite",
            "samples/rounded_rectangle.nc",
            "-o",
            path_str(&out_nc),
        ];
        args.extend_from_slice(extra);
        let r = feedopt(&args, None);
        assert_eq!(r.status.code(), Some(2), "{extra:?}");
        let err = text(&r.stderr);
        assert!(err.contains(want), "{extra:?}: {err}");
        assert_eq!(std::fs::read_to_string(&out_nc).unwrap(), "keep me\n");
    }
    // --pass without --profile is a usage error.
    let r = feedopt(
        &["rewrite", "samples/rounded_rectangle.nc", "--pass", "1"],
        None,
    );
    assert_eq!(r.status.code(), Some(2));
    // diff of a program with errors exits 1 with its diagnostics; a missing file 2.
    let bad = d.join("bad.nc");
    std::fs::write(&bad, "G1 X1\n").unwrap();
    let r = feedopt(
        &["diff", "samples/rounded_rectangle.nc", path_str(&bad)],
        None,
    );
    assert_eq!(r.status.code(), Some(1));
    assert!(text(&r.stderr).contains("bad.nc:1:"), "{}", text(&r.stderr));
    let r = feedopt(
        &["diff", "samples/rounded_rectangle.nc", "/nonexistent.nc"],
        None,
    );
    assert_eq!(r.status.code(), Some(2));
    let r = feedopt(
        &[
            "diff",
            "samples/rounded_rectangle.nc",
            "samples/rounded_rectangle.nc",
            "--tol-mm",
            "0",
        ],
        None,
    );
    assert_eq!(r.status.code(), Some(2));
}

#[test]
fn trajectory_csv_to_binary_and_back() {
    let d = tmp_dir("traj");
    let csv = d.join("t.csv");
    let mut s = String::from("t_s,x_mm,y_mm,z_mm,spindle_rpm,feed_mm_s\n");
    for i in 0..200 {
        let t = i as f64 * 0.001;
        s.push_str(&format!(
            "{t},{},{},-1.5,10000,{}\n",
            0.0123 * i as f64,
            (t * 9.0).sin(),
            12.3
        ));
    }
    std::fs::write(&csv, &s).unwrap();
    let out = d.join("t.bin");
    let r = feedopt(
        &[
            "trajectory",
            path_str(&csv),
            "--program",
            "samples/rounded_rectangle.nc",
            "-o",
            path_str(&out),
            "--steps-per-mm",
            "800,800,400",
        ],
        None,
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    let side: feedopt::traj::BinarySidecar =
        serde_json::from_slice(&std::fs::read(d.join("t.bin.json")).unwrap()).unwrap();
    assert_eq!(side.rows, 200);
    assert!((side.ts_s - 0.001).abs() < 1e-12);
    let program = std::fs::read(format!(
        "{}/samples/rounded_rectangle.nc",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    assert_eq!(
        side.source_fingerprint,
        feedopt::traj::fingerprint(&program)
    );
    let back =
        feedopt::traj::Trajectory::from_binary(&std::fs::read(&out).unwrap(), &side).unwrap();
    let orig = feedopt::traj::Trajectory::from_csv(&s).unwrap();
    assert_eq!(back.samples, orig.samples);
    let steps: f64 = back.column("steps_x").unwrap().iter().sum();
    assert_eq!(steps, (0.0123 * 199.0 * 800.0f64).round());
    // Non-uniform time: refused, nothing written.
    std::fs::write(&csv, s.replace("\n0.005,", "\n0.0057,")).unwrap();
    std::fs::remove_file(&out).unwrap();
    let r = feedopt(
        &[
            "trajectory",
            path_str(&csv),
            "--program",
            "samples/gear.nc",
            "-o",
            path_str(&out),
        ],
        None,
    );
    assert_eq!(r.status.code(), Some(2));
    assert!(text(&r.stderr).contains("uniform"), "{}", text(&r.stderr));
    assert!(!out.exists());
}
