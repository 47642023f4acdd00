//! The digital twin against the realism list of issue 4, and its refusal of bad input.

use feedopt::geom::passes::{self, Analysis, PassClass, PassSettings};
use feedopt::interp::Segment;
use feedopt::traj::Trajectory;
use feedopt::twin::{self, Log, Machine, Workpiece};
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn machine() -> Machine {
    machine_file("nomad3")
}

fn machine_file(name: &str) -> Machine {
    let path = root().join(format!("samples/{name}.json"));
    Machine::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn load(part: &str) -> (Vec<Segment>, Analysis) {
    let text = std::fs::read(root().join(format!("samples/{part}.nc"))).unwrap();
    let it = feedopt::interp::interpret(&feedopt::syntax::parse(&text), &Default::default());
    let an = passes::analyze(&it.segments, &PassSettings::default()).unwrap();
    (it.segments, an)
}

/// Runs pass `id` at `percent` % of the kinematic limits; returns the log and its measure.
fn run(
    m: &Machine,
    segs: &[Segment],
    an: &Analysis,
    id: usize,
    percent: f64,
) -> (Log, twin::PassMeasure) {
    let p = &an.passes[id];
    let lim = m.limits.scaled_kinematics(percent / 100.0);
    let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
    let work = Workpiece {
        segments: segs,
        analysis: an,
    };
    let log = twin::simulate(m, &work, id, &traj, 7).unwrap();
    let meas = twin::measure(&log, p);
    (log, meas)
}

/// Every level-1 pass of each part at 40 % of the limits keeps its contour-error and torque
/// limits on machine `m`.
fn safe_at_40_percent_on_level_one(m: &twin::Machine, parts: &[&str]) {
    for &part in parts {
        let (segs, an) = load(part);
        for &id in &an.levels[0].passes {
            let (_, meas) = run(m, &segs, &an, id, 40.0);
            let class = an.passes[id].class;
            assert!(
                meas.max_contour_error_um < m.limits.contour_error_um(class),
                "{part} pass {id} ({class}): {} µm",
                meas.max_contour_error_um
            );
            assert!(
                meas.max_torque_nm < m.limits.torque_nm,
                "{part} pass {id}: {} N·m",
                meas.max_torque_nm
            );
        }
    }
}

#[test]
fn twin_at_40_percent_is_safe_on_level_one() {
    // Level one stands for all three: with the file's stock variation off, the twin's other
    // levels cut the same 1.5 mm under the same passes and measure the same maxima.
    safe_at_40_percent_on_level_one(&machine(), &["airfoil", "tensile", "gear"]);
}

#[test]
fn twin_at_full_limits_both_constraints_bind() {
    let m = machine();
    let mut parts_over_torque = 0;
    for part in ["airfoil", "tensile", "gear"] {
        let (segs, an) = load(part);
        let level = &an.levels[0].passes;
        let rough = level
            .iter()
            .filter(|&&id| an.passes[id].class == PassClass::Roughing);
        let over = rough
            .take(2)
            .map(|&id| run(&m, &segs, &an, id, 100.0).1.max_torque_nm)
            .any(|t| t > m.limits.torque_nm);
        parts_over_torque += usize::from(over);
        // Some finishing pass of the level exceeds 15 µm (the gear's last, which takes
        // 0.24 mm; the airfoil's and the tensile's first).
        let e = level
            .iter()
            .filter(|&&id| an.passes[id].class == PassClass::Finishing)
            .map(|&id| run(&m, &segs, &an, id, 100.0).1.max_contour_error_um)
            .fold(0.0, f64::max);
        assert!(e > 15.0, "{part} finishing passes: at most {e} µm");
    }
    assert!(
        parts_over_torque >= 2,
        "{parts_over_torque} parts exceed T_max"
    );
}

#[test]
fn twin_contour_error_spikes_at_axis_reversals() {
    let m = machine();
    let (segs, an) = load("rounded_rectangle");
    let id = an.levels[0].passes[1];
    let p = &an.passes[id];
    let (log, _) = run(&m, &segs, &an, id, 100.0);
    // Error and the path direction at each logged point; a reversal of x or y is where the
    // tangent's component changes sign.
    let mut near = 0.0f64;
    let mut far = Vec::new();
    let n = 400;
    let rev: Vec<f64> = (0..n)
        .filter_map(|k| {
            let (s0, s1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
            let (a, b) = (
                p.path.at(s0 * p.path.length()).t,
                p.path.at(s1 * p.path.length()).t,
            );
            (a[0] * b[0] < 0.0 || a[1] * b[1] < 0.0).then_some(s0 * p.path.length())
        })
        .collect();
    assert!(rev.len() >= 4, "{rev:?}");
    for r in &log.rows {
        let (d, s) = p.path.closest([r.x_mm, r.y_mm]);
        let d_rev = rev
            .iter()
            .map(|&q| (q - s).abs())
            .fold(f64::INFINITY, f64::min);
        if d_rev < 1.0 {
            near = near.max(d);
        } else if d_rev > 3.0 {
            far.push(d);
        }
    }
    far.sort_by(f64::total_cmp);
    let typical = far[far.len() / 2];
    assert!(
        near > 2.0 * typical && near * 1000.0 > 5.0,
        "near {near} typical {typical}"
    );
}

#[test]
fn twin_roughing_torque_rises_with_feed_per_tooth() {
    let m = machine();
    let (segs, an) = load("tensile");
    let mean_cut = |pct: f64| {
        let (log, _) = run(&m, &segs, &an, 1, pct);
        let rows = &log.rows[log.rows.len() / 3..2 * log.rows.len() / 3];
        rows.iter().map(|r| r.spindle_torque_nm).sum::<f64>() / rows.len() as f64
    };
    let (t20, t40, t80) = (mean_cut(20.0), mean_cut(40.0), mean_cut(80.0));
    assert!(t20 < t40 && t40 < t80, "{t20} {t40} {t80}");
    // The cutting part (above the no-load drag) grows nearly in proportion to the feed per
    // tooth; the edge forces, which do not, keep the ratio below 2.
    let drag = m.spindle.drag_nm + m.spindle.drag_nm_per_krpm * 10.0;
    let ratio = (t80 - drag) / (t40 - drag);
    assert!((1.25..2.5).contains(&ratio), "{ratio}");
}

#[test]
fn twin_same_seed_same_log() {
    let m = machine();
    let (segs, an) = load("rounded_rectangle");
    let p = &an.passes[0];
    let lim = m.limits.scaled_kinematics(0.4);
    let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
    let work = Workpiece {
        segments: &segs,
        analysis: &an,
    };
    let a = twin::simulate(&m, &work, 0, &traj, 3).unwrap();
    let b = twin::simulate(&m, &work, 0, &traj, 3).unwrap();
    let c = twin::simulate(&m, &work, 0, &traj, 4).unwrap();
    assert_eq!(a.to_csv(), b.to_csv());
    assert_ne!(a.to_csv(), c.to_csv());
    assert_eq!(twin::identify_pass(&work, &m, &traj), Ok(0));
}

fn feedopt(args: &[&str]) -> std::process::Output {
    crate::run::feedopt(args, None)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedopt-twin-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A good trajectory for pass 1 of the rounded rectangle, as CSV text.
fn good_csv() -> String {
    let m = machine();
    let (_, an) = load("rounded_rectangle");
    let p = &an.passes[1];
    let lim = m.limits.scaled_kinematics(0.4);
    feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S)
        .unwrap()
        .to_csv()
}

#[test]
fn twin_cli_runs_a_trajectory_and_a_program() {
    let d = tmp("ok");
    let traj = d.join("t.csv");
    std::fs::write(&traj, good_csv()).unwrap();
    let log = d.join("log.csv");
    let o = feedopt(&[
        "simulate",
        "--machine",
        "samples/nomad3.json",
        "--program",
        "samples/rounded_rectangle.nc",
        "--trajectory",
        traj.to_str().unwrap(),
        "--out",
        log.to_str().unwrap(),
        "--summary-json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.starts_with(Log::HEADER));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["pass"], 1);
    assert!(v["max_contour_error_um"].as_f64().unwrap() > 0.0);
    let o = feedopt(&[
        "simulate",
        "--machine",
        "samples/stiff_fast.json",
        "--program",
        "samples/rounded_rectangle.nc",
        "--programmed",
        "--out",
        d.join("all").to_str().unwrap(),
        "--pass",
        "0",
        "--pass",
        "3",
        "--summary-json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.join("all/pass_0.csv").exists() && d.join("all/pass_3.csv").exists());
    assert!(!d.join("all/pass_1.csv").exists());
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 2);
}

#[test]
fn twin_cli_refuses_bad_trajectories_naming_the_line() {
    let good = good_csv();
    let lines: Vec<&str> = good.lines().collect();
    let edit = |row: usize, f: &dyn Fn(&str) -> String| {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[row] = f(lines[row]);
        l.join("\n") + "\n"
    };
    let set_field = |line: &str, k: usize, v: &str| {
        let mut f: Vec<String> = line.split(',').map(String::from).collect();
        f[k] = v.into();
        f.join(",")
    };
    let cases: Vec<(String, &str)> = vec![
        (edit(50, &|l| set_field(l, 0, "0.0001")), ".csv:51: time"),
        (edit(60, &|l| set_field(l, 1, "NaN")), ".csv:61: `NaN`"),
        (
            lines[..100]
                .iter()
                .chain(&lines[102..])
                .map(|s| format!("{s}\n"))
                .collect(),
            ".csv:101: a gap",
        ),
        (edit(70, &|l| set_field(l, 2, "40")), "jumps"),
        (
            {
                let mut t = Trajectory::from_csv(&good).unwrap();
                for s in &mut t.samples {
                    s.spindle_rpm = 0.0;
                }
                t.to_csv()
            },
            "spindle stopped",
        ),
        (
            {
                let t = Trajectory::from_csv(&good).unwrap();
                let mut t2 = t.clone();
                for s in &mut t2.samples {
                    s.x_mm += 5.0;
                }
                t2.to_csv()
            },
            "far from every pass",
        ),
    ];
    let d = tmp("bad");
    for (k, (csv, want)) in cases.iter().enumerate() {
        let traj = d.join(format!("t{k}.csv"));
        std::fs::write(&traj, csv).unwrap();
        let log = d.join(format!("log{k}.csv"));
        let o = feedopt(&[
            "simulate",
            "--machine",
            "samples/nomad3.json",
            "--program",
            "samples/rounded_rectangle.nc",
            "--trajectory",
            traj.to_str().unwrap(),
            "--out",
            log.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{want}: {err}");
        assert!(err.contains(want), "want {want}: {err}");
        assert!(!log.exists(), "{want}: a log was written");
    }
}

#[test]
fn twin_stock_loses_what_each_pass_cuts() {
    let m = machine();
    let (segs, an) = load("rounded_rectangle");
    let work = Workpiece {
        segments: &segs,
        analysis: &an,
    };
    let cell2 = m.stock.cell_mm * m.stock.cell_mm;
    let area = |id: usize| twin::stock_before(&work, &m, id).unwrap().0.count() as f64 * cell2;
    let (a0, a1) = (area(0), area(1));
    // The first pass of the family cuts `first_cut_mm` along its length.
    let expect = m.stock.first_cut_mm * an.passes[0].path.length();
    let removed = a0 - a1;
    assert!(
        (removed - expect).abs() < 0.3 * expect,
        "removed {removed} mm², expected {expect}"
    );
    // The second level starts from the full blank again.
    let id2 = an.levels[1].passes[0];
    assert!((area(id2) - a0).abs() < 0.05 * a0, "{} vs {a0}", area(id2));
}

#[test]
fn twin_conservative_profile_holds_its_limits() {
    let m = machine();
    for part in ["gear", "tensile"] {
        let (_, an) = load(part);
        let p = &an.passes[4];
        let lim = m.limits.scaled_kinematics(0.4);
        let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
        let s: Vec<f64> = traj
            .column("s")
            .unwrap()
            .iter()
            .map(|u| u * p.path.length())
            .collect();
        let ts = twin::TS_S;
        assert_eq!(s[0], 0.0);
        assert!((s[s.len() - 1] - p.path.length()).abs() < 1e-9);
        let v: Vec<f64> = s.windows(2).map(|w| (w[1] - w[0]) / ts).collect();
        let a: Vec<f64> = v.windows(2).map(|w| (w[1] - w[0]) / ts).collect();
        let j: Vec<f64> = a.windows(2).map(|w| (w[1] - w[0]) / ts).collect();
        let max = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(v.iter().all(|&v| v >= -1e-9), "{part}: progress goes back");
        assert!(max(&v) <= lim.feed_mm_s * 1.001, "{part}: feed {}", max(&v));
        assert!(max(&a) <= lim.acc_mm_s2 * 1.05, "{part}: acc {}", max(&a));
        assert!(max(&j) <= lim.jerk_mm_s3 * 1.05, "{part}: jerk {}", max(&j));
        assert!(
            v[0].abs() < 0.01 && v[v.len() - 1].abs() < 0.01,
            "{part}: not rest to rest"
        );
    }
}

/// Pass `id` of `path` (a corpus or sample program) at `percent` % of the limits, at the
/// program's own spindle speed, through the library as `feedopt simulate` runs it.
fn run_program(
    m: &Machine,
    path: &Path,
    id: usize,
    percent: f64,
    rpm_override: Option<f64>,
) -> (Result<Log, twin::SimError>, Analysis) {
    let text = std::fs::read(path).unwrap();
    let it = feedopt::interp::interpret(&feedopt::syntax::parse(&text), &Default::default());
    let an = passes::analyze(&it.segments, &PassSettings::default()).unwrap();
    let p = &an.passes[id];
    let rpm = rpm_override.unwrap_or(it.segments[p.segments.start].spindle_rpm.abs());
    let lim = m.limits.scaled_kinematics(percent / 100.0);
    let traj = feedopt::traj::along_path(&p.path, p.z_mm, rpm, &lim, twin::TS_S).unwrap();
    let work = Workpiece {
        segments: &it.segments,
        analysis: &an,
    };
    (twin::simulate(m, &work, id, &traj, 1), an)
}

#[test]
fn twin_at_a_low_spindle_speed_stays_physical() {
    // CamBam's Gates program runs the spindle at S1000: at 40 % of the limits (6 mm/s) the
    // chip is ten times the samples', and the two flutes strike at 33 Hz, on the axes' 30 Hz
    // mode. The twin once reported −3.9·10⁶ rev/min, axes 200 mm off the path and 1.2 N·m
    // here and exited 0; now it either stays within what the machine can do or stops with a
    // divergence naming pass 0.
    let Some(c) = crate::common::corpus("twin_at_a_low_spindle_speed_stays_physical") else {
        return;
    };
    let path = c.path("universal-gcode-sender/test_files/Gates_combined_R12.nc");
    let m = machine();
    let (res, an) = run_program(&m, &path, 0, 40.0, None);
    match res {
        Ok(log) => {
            let meas = twin::measure(&log, &an.passes[0]);
            assert!(meas.max_contour_error_um < 1000.0, "{meas:?}");
            let peak = m.spindle.torque_constant_nm_per_a * m.spindle.max_current_a;
            assert!(meas.max_torque_nm < 1.2 * peak, "{meas:?}");
            for r in &log.rows {
                assert!((0.0..=2000.0).contains(&r.spindle_rpm), "{r:?}");
            }
        }
        Err(twin::SimError::Diverged { pass, quantity, .. }) => {
            assert_eq!(pass, 0);
            assert!(matches!(
                quantity,
                twin::Divergence::SpindleSpeed | twin::Divergence::CuttingTorque
            ));
        }
        Err(e) => panic!("{e}"),
    }
    // At the samples' spindle speed the same pass and feed simulate within physical bounds
    // (about 25 µm and 0.09 N·m: a 1 mm tool's path cut as a slot by the twin's 1/8 inch tool).
    let (res, an) = run_program(&m, &path, 0, 40.0, Some(10_000.0));
    let log = res.unwrap();
    let meas = twin::measure(&log, &an.passes[0]);
    assert!(meas.max_contour_error_um < 60.0, "{meas:?}");
    assert!(meas.max_torque_nm < 0.2, "{meas:?}");
    for r in &log.rows {
        assert!((9000.0..=11_000.0).contains(&r.spindle_rpm), "{r:?}");
    }
}

#[test]
fn twin_stops_when_the_spindle_cannot_hold_its_speed() {
    // A spindle whose drive gives a tenth of its drag and cut stalls in the first cut: the
    // run is refused with a divergence naming the pass, the time and the quantity.
    let mut m = machine();
    m.spindle.max_current_a = 0.02;
    let (segs, an) = load("airfoil");
    let p = &an.passes[0];
    let lim = m.limits.scaled_kinematics(0.4);
    let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
    let work = Workpiece {
        segments: &segs,
        analysis: &an,
    };
    match twin::simulate(&m, &work, 0, &traj, 7) {
        Err(e @ twin::SimError::Diverged { .. }) => {
            let twin::SimError::Diverged {
                pass,
                t_s,
                quantity,
                ..
            } = e
            else {
                unreachable!()
            };
            assert_eq!(pass, 0, "{e}");
            assert!(
                matches!(
                    quantity,
                    twin::Divergence::SpindleSpeed | twin::Divergence::CuttingTorque
                ),
                "{e}"
            );
            assert!(t_s > 0.0 && t_s < 5.0, "{e}");
            let text = e.to_string();
            assert!(
                text.contains("pass 0") && text.contains("spindle"),
                "{text}"
            );
        }
        other => panic!(
            "expected a divergence, got {:?}",
            other.map(|l| l.rows.len())
        ),
    }
}

#[test]
fn twin_stays_within_the_machine_on_every_gear_pass_at_full_limits() {
    // The gear's tooth roots load the tool most: the hardest of the samples. A
    // regenerative chip (the tool's advance over a tooth period) made these passes chatter
    // into a divergence; the calibrated model must run every one of them.
    let m = machine();
    let (segs, an) = load("gear");
    let work = Workpiece {
        segments: &segs,
        analysis: &an,
    };
    for &id in &an.levels[0].passes {
        let p = &an.passes[id];
        let lim = m.limits.scaled_kinematics(1.0);
        let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
        match twin::simulate(&m, &work, id, &traj, 7) {
            Ok(log) => assert!(twin::measure(&log, p).max_torque_nm < 0.3, "pass {id}"),
            Err(e) => panic!("gear pass {id}: {e}"),
        }
    }
}

#[test]
fn handbook_twin_is_safe_at_40_percent_on_every_part() {
    safe_at_40_percent_on_level_one(
        &machine_file("nomad3_handbook"),
        &["airfoil", "tensile", "gear"],
    );
}

#[test]
fn handbook_cutting_torque_stays_far_below_t_max_at_full_limits() {
    // T_cut = k_c Q / ω: with acetal's k_c ≈ 84 N/mm² the roughing passes' removal rate
    // (about 14 mm³/s at 15 mm/s) makes about 0.001 N·m at 10 000 rev/min, under the drive's
    // current noise; what the log shows is drag plus noise, whatever the feed.
    let m = machine_file("nomad3_handbook");
    let drag = m.spindle.drag_nm + m.spindle.drag_nm_per_krpm * 10.0;
    for part in ["airfoil", "tensile", "gear"] {
        let (segs, an) = load(part);
        for &id in an.levels[0].passes.iter().take(2) {
            let mean = |pct: f64| {
                let (log, meas) = run(&m, &segs, &an, id, pct);
                let rows = &log.rows[log.rows.len() / 4..3 * log.rows.len() / 4];
                let mean =
                    rows.iter().map(|r| r.spindle_torque_nm).sum::<f64>() / rows.len() as f64;
                (mean, meas.max_torque_nm)
            };
            let ((m40, _), (m100, peak)) = (mean(40.0), mean(100.0));
            assert!(
                peak < 0.6 * m.limits.torque_nm,
                "{part} pass {id}: {peak} N·m"
            );
            // The mean cutting torque is a few thousandths of a N·m at either feed.
            assert!(
                m40 - drag < 0.005 && m100 - drag < 0.005,
                "{part} pass {id}: {m40} {m100}"
            );
            assert!(m100 >= m40 - 1e-4, "{part} pass {id}: {m40} {m100}");
        }
    }
}

/// The log of the rounded rectangle's second pass at 40 % on the machine file `v` (JSON).
fn effect_log(v: &serde_json::Value) -> Log {
    let m = Machine::from_json(&v.to_string()).unwrap();
    let (segs, an) = load("rounded_rectangle");
    run(&m, &segs, &an, an.levels[0].passes[1], 40.0).0
}

#[test]
fn twin_real_machine_effects_change_the_log_only_when_switched_on() {
    let text = std::fs::read_to_string(root().join("samples/nomad3.json")).unwrap();
    let shipped: serde_json::Value = serde_json::from_str(&text).unwrap();
    // Shipped with every effect off: the same log as a file without the section.
    let mut absent = shipped.clone();
    absent.as_object_mut().unwrap().remove("effects");
    let base = effect_log(&shipped);
    assert_eq!(base, effect_log(&absent));
    let differs = |a: &Log, b: &Log| a.rows.iter().zip(&b.rows).filter(|(x, y)| x != y).count();
    for (name, value) in [
        ("backlash_mm", 0.02),
        ("runout_mm", 0.005),
        ("wear_per_m", 0.05),
        ("stock_variation_mm", 0.1),
    ] {
        let mut on = shipped.clone();
        on["effects"][name] = serde_json::json!(value);
        let log = effect_log(&on);
        assert_eq!(log.rows.len(), base.rows.len(), "{name}");
        let n = differs(&log, &base);
        assert!(n > base.rows.len() / 20, "{name}: only {n} rows changed");
        on["effects"][name] = serde_json::json!(0.0);
        assert_eq!(effect_log(&on), base, "{name} = 0 is off");
    }
}

#[test]
fn twin_backlash_lags_the_encoder_at_reversals() {
    let text = std::fs::read_to_string(root().join("samples/nomad3.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let (segs, an) = load("rounded_rectangle");
    let id = an.levels[0].passes[1];
    let peak = |v: &serde_json::Value| {
        let m = Machine::from_json(&v.to_string()).unwrap();
        run(&m, &segs, &an, id, 40.0).1.max_contour_error_um
    };
    let off = peak(&v);
    v["effects"]["backlash_mm"] = serde_json::json!(0.02);
    let on = peak(&v);
    // The carriage stands still while the motor takes up the 20 µm gap: the error at a
    // reversal grows by a good part of it before the integral loop catches up.
    assert!(
        on > off + 5.0,
        "{off} µm without, {on} µm with 20 µm of backlash"
    );
}

#[test]
fn twin_stock_variation_differs_between_levels_and_not_between_runs() {
    let text = std::fs::read_to_string(root().join("samples/nomad3.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["effects"]["stock_variation_mm"] = serde_json::json!(0.1);
    let m = Machine::from_json(&v.to_string()).unwrap();
    let cuts: Vec<f64> = (0..3).map(|l| twin::level_first_cut_mm(&m, l)).collect();
    assert!(cuts.windows(2).all(|w| w[0] != w[1]), "{cuts:?}");
    assert!(
        cuts.iter().all(|c| (c - 0.6).abs() <= 0.2 + 1e-12),
        "{cuts:?}"
    );
    assert_eq!(
        cuts,
        (0..3)
            .map(|l| twin::level_first_cut_mm(&m, l))
            .collect::<Vec<_>>()
    );
}
