//! Issue 19 (part A), a new user's first hour: outputs guarded before long work, usage errors
//! that say what is wrong, the twin never silently wrong, inputs read as LinuxCNC would warn.

use crate::run::{feedopt, text, tmp_dir};
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn first_hour_an_output_given_twice_or_equal_to_an_input_is_refused() {
    let dir = tmp_dir("first-hour", "outputs");
    let prog = dir.join("part.nc");
    std::fs::copy("samples/rounded_rectangle.nc", &prog).unwrap();
    let before = std::fs::read(&prog).unwrap();
    let same = dir.join("x.csv");
    let out = feedopt(
        &[
            "optimize",
            s(&prog),
            "--pass",
            "0",
            "--trajectory",
            s(&same),
            "--gcode",
            s(&same),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let err = text(&out.stderr);
    assert!(
        err.contains("--gcode and --trajectory are the same file"),
        "{err}"
    );
    assert!(!same.exists());
    // The input program as the output, spelled another way.
    let other = dir.join(".").join("part.nc");
    let out = feedopt(
        &["optimize", s(&prog), "--pass", "0", "--gcode", s(&other)],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(std::fs::read(&prog).unwrap(), before);
    // An output in a folder that does not exist fails at once, before any optimization.
    let out = feedopt(
        &[
            "optimize",
            s(&prog),
            "--pass",
            "0",
            "--report",
            s(&dir.join("no/such/r.json")),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains("does not exist") && !err.contains("cycle"),
        "{err}"
    );
    // rewrite -o onto its own input.
    let out = feedopt(
        &["rewrite", s(&prog), "--feed-scale", "2", "-o", s(&prog)],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(std::fs::read(&prog).unwrap(), before);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn first_hour_usage_errors_exit_2_and_say_why() {
    let out = feedopt(
        &[
            "optimize",
            "samples/rounded_rectangle.nc",
            "--pass",
            "0",
            "--optimizer",
            "caps",
            "--lp",
            "clarabel",
            "--report",
            "-",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("solves no LP"),
        "{}",
        text(&out.stderr)
    );

    let lines = std::fs::read_to_string("samples/rounded_rectangle.nc")
        .unwrap()
        .lines()
        .count();
    let out = feedopt(
        &[
            "rewrite",
            "samples/rounded_rectangle.nc",
            "--set-feed",
            "9999=100",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!(
            "there is no line 9999: the program has {lines} lines"
        )),
        "{err}"
    );

    let dir = tmp_dir("first-hour", "job");
    let job = dir.join("job.json");
    std::fs::write(&job, r#"{"passes": {"z_tol_mm": -1}}"#).unwrap();
    let out = feedopt(
        &["passes", "samples/rounded_rectangle.nc", "--job", s(&job)],
        None,
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("z_tol_mm"),
        "{}",
        text(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn first_hour_the_twin_refuses_a_diverging_run_and_long_work_stays_quiet_when_piped() {
    let Some(c) = crate::common::corpus(
        "first_hour_the_twin_refuses_a_diverging_run_and_long_work_stays_quiet_when_piped",
    ) else {
        return;
    };
    let gates = c.path("universal-gcode-sender/test_files/Gates_combined_R12.nc");
    let dir = tmp_dir("first-hour", "twin");
    let out = feedopt(
        &[
            "simulate",
            "--machine",
            "samples/nomad3.json",
            "--program",
            s(&gates),
            "--feed-percent",
            "40",
            "--pass",
            "0",
            "--out",
            s(&dir),
        ],
        None,
    );
    let err = text(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("pass 0") && err.contains("diverged"), "{err}");
    assert!(!dir.join("pass_0.csv").exists());
    // A run that works prints no progress bar into a pipe.
    let out = feedopt(
        &[
            "simulate",
            "--machine",
            "samples/nomad3.json",
            "--program",
            "samples/rounded_rectangle.nc",
            "--feed-percent",
            "40",
            "--pass",
            "0",
            "--out",
            s(&dir),
        ],
        None,
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let err = text(&out.stderr);
    assert!(
        !err.contains('\r') && !err.contains("starting") && !err.contains("passes"),
        "{err:?}"
    );
    assert!(dir.join("pass_0.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn first_hour_repost_takes_only_logs_and_says_what_tool_diameter_to_give() {
    let dir = tmp_dir("first-hour", "repost");
    // A square pocket wall with no tool comment.
    let prog = dir.join("square.nc");
    std::fs::write(
        &prog,
        "G21 G90\nG0 Z5\nG0 X0 Y0\nG1 Z-1 F100\nG1 X20 F300\nG1 Y20\nG1 X0\nG1 Y0\nG0 Z5\nM30\n",
    )
    .unwrap();
    let logs = dir.join("camp/pass_00");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::write(
        logs.join("trajectory.csv"),
        "t_s,x_mm,y_mm,z_mm,spindle_rpm,s_mm,feed_mm_s,pass_id\n0,0,0,-1,10000,0,0,0\n",
    )
    .unwrap();
    let args = |extra: &[&str]| {
        let mut a = vec![
            "repost",
            "--program",
            s(&prog),
            "--model",
            s(&dir.join("m.json")),
            "--logs",
            s(&logs),
            "--out",
            s(&dir.join("out.nc")),
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
        a.extend(extra.iter().map(|e| e.to_string()));
        a
    };
    let run = |a: Vec<String>| {
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        feedopt(&refs, None)
    };
    let out = run(args(&[]));
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--tool-diameter MM") && err.contains("tool.diameter_mm"),
        "{err}"
    );
    assert_eq!(err.matches("square.nc").count(), 1, "{err}");
    // With the machine file's tool, it gets past the tool and skips the trajectory.
    let out = run(args(&["--machine", "samples/nomad3.json"]));
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("tool diameter"), "{err}");
    assert!(
        err.contains("skipped") && err.contains("trajectory.csv: a trajectory, not a log"),
        "{err}"
    );
    assert!(err.contains("no logs given"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn first_hour_inputs_warn_as_linuxcnc_would_and_never_echo_control_bytes() {
    let dir = tmp_dir("first-hour", "inputs");
    let cut = dir.join("cut_short.nc");
    std::fs::write(&cut, "G21 G90\nG0 X0 Y0\nG1 X10 F100\n").unwrap();
    let out = feedopt(&["check", s(&cut)], None);
    assert!(out.status.success());
    let o = text(&out.stdout);
    assert_eq!(o.matches("ends without M2, M30").count(), 1, "{o}");
    assert!(o.contains("cut_short.nc:3:1: warning"), "{o}");
    let out = feedopt(&["check", "--allow-no-end", s(&cut)], None);
    assert!(
        !text(&out.stdout).contains("ends without"),
        "{}",
        text(&out.stdout)
    );
    // Enclosed in % lines, as LinuxCNC allows.
    let pct = dir.join("percent.nc");
    std::fs::write(&pct, "%\nG21 G90\nG1 X10 F100\n%\n").unwrap();
    assert!(!text(&feedopt(&["check", s(&pct)], None).stdout).contains("ends without"));

    // FreeCAD's grbl post: K0 on every G17 arc, noted once.
    let arcs = dir.join("arcs.nc");
    std::fs::write(
        &arcs,
        "G21 G90 G17\nG0 X0 Y0\nG2 X10 Y0 I5 J0 K0.000 F100\nG2 X0 Y0 I-5 J0 K0.000\nM2\n",
    )
    .unwrap();
    let out = feedopt(&["check", s(&arcs)], None);
    assert!(out.status.success(), "{}", text(&out.stdout));
    let o = text(&out.stdout);
    assert_eq!(
        o.matches("K word given for an arc in the xy plane").count(),
        1,
        "{o}"
    );
    assert!(o.contains("arcs.nc:3:"), "{o}");

    // Binary garbage: no raw control byte reaches the terminal.
    let bin = dir.join("garbage.nc");
    std::fs::write(&bin, b"G1 X1 \x1b[2J\x07\x00 Q\x9b5\nM2\n").unwrap();
    let out = feedopt(&["check", s(&bin)], None);
    assert!(
        !out.stdout
            .iter()
            .chain(&out.stderr)
            .any(|&b| b < 0x20 && b != b'\n'),
        "{:?}",
        text(&out.stdout)
    );
    assert!(text(&out.stdout).contains("\\x1b"), "{}", text(&out.stdout));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn first_hour_learn_refuses_its_log_as_the_model_store() {
    let dir = tmp_dir("first-hour", "learn");
    let log = dir.join("pass_1.csv");
    std::fs::write(&log, format!("{}\n", feedopt::twin::Log::HEADER)).unwrap();
    let out = feedopt(
        &[
            "learn",
            "--program",
            "samples/tensile.nc",
            "--pass",
            "1",
            "--log",
            s(&log),
            "--model",
            s(&log),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--model"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(&log).unwrap(),
        format!("{}\n", feedopt::twin::Log::HEADER)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn first_hour_simulate_names_the_limits_a_machine_file_leaves_out() {
    let dir = tmp_dir("first-hour", "defaults");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("samples/nomad3.json").unwrap()).unwrap();
    m["limits"].as_object_mut().unwrap().remove("torque_nm");
    let machine = dir.join("m.json");
    std::fs::write(&machine, m.to_string()).unwrap();
    let out = feedopt(
        &[
            "simulate",
            "--machine",
            s(&machine),
            "--program",
            "samples/rounded_rectangle.nc",
            "--feed-percent",
            "40",
            "--pass",
            "0",
            "--out",
            s(&dir.join("logs")),
        ],
        None,
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("torque_nm = 0.075"),
        "{}",
        text(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
