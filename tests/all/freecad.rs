//! The FreeCAD post-processor (`integrations/freecad/feedopt_post.py`) in real FreeCAD.
//!
//! `integrations/freecad/test_freecad.py`, run headless by `freecadcmd`, builds a pocketed
//! plate and a CAM job, installs the post as a user would, posts the job through it in the
//! grbl and LinuxCNC dialects and checks the results with `feedopt diff` and direct `feedopt`
//! runs; this test runs it and checks what reached FreeCAD's report view (its standard
//! error). Without `freecadcmd` on PATH the test is skipped with a printed reason, unless
//! `FEEDOPT_REQUIRE_FREECAD=1` (as `.ci/run` sets it), when that is a failure.

use crate::run::text;
use std::path::{Path, PathBuf};
use std::process::Command;

/// `freecadcmd` on PATH, if any.
fn freecadcmd() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join("freecadcmd"))
        .find(|p| p.is_file())
}

#[test]
fn feedopt_post_in_real_freecad() {
    let Some(freecad) = freecadcmd() else {
        let required = std::env::var("FEEDOPT_REQUIRE_FREECAD").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "FEEDOPT_REQUIRE_FREECAD=1 but freecadcmd is not on PATH (apt-get install freecad)"
        );
        eprintln!("skipped: freecadcmd is not on PATH (apt-get install freecad to run this test)");
        return;
    };
    let dir = crate::run::tmp_dir("freecad", "post");
    // A home of its own, so FreeCAD's user settings and macro folder are the test's.
    let home = dir.join("home");
    std::fs::create_dir_all(&home).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("integrations/freecad/test_freecad.py");
    let out = Command::new(freecad)
        .arg(&script)
        .env("FEEDOPT_BIN", env!("CARGO_BIN_EXE_feedopt"))
        .env("FEEDOPT_TEST_DIR", &dir)
        .env("HOME", &home)
        .output()
        .expect("freecadcmd runs");
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    let report = format!("--- stdout\n{stdout}\n--- stderr\n{stderr}");
    assert!(out.status.success(), "{report}");
    // freecadcmd exits 0 after an uncaught exception: the script's last line says it passed.
    let last = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with("freecad: "))
        .unwrap_or("");
    let passed: usize = last
        .strip_prefix("freecad: ")
        .and_then(|l| l.strip_suffix(" passed, 0 failed"))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(passed >= 60, "{report}");
    // The error cases reached the report view with feedopt's reason and the block.
    for expected in [
        "limit `feed_mm_s` must be from 0.1 to 500 mm/s",
        "nothing written to",
        "<FreeCAD linuxcnc post of error_arc.nc>:8:1: error: radius to end of arc differs",
        "8 | G2 X10 Y0 I3 J0",
        "cannot find the feedopt binary",
    ] {
        assert!(stderr.contains(expected), "missing `{expected}`\n{report}");
    }
    // --help printed this post's arguments and the base post's.
    for expected in [
        "--raise-feeds",
        "FreeCAD's linuxcnc post takes:",
        "--no-tlo",
    ] {
        assert!(stdout.contains(expected), "missing `{expected}`\n{report}");
    }
    // Every successful post said what applied.
    for expected in [
        "no model given (--model): only the kinematic limits of",
        "model.json and the limits of",
    ] {
        assert!(stdout.contains(expected), "missing `{expected}`\n{report}");
    }
}
