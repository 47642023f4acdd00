//! `feedopt diff A B`: same geometry?, feed changes, planned cycle times.

use super::{Loaded, print_diagnostics};
use anyhow::{Context, Result, bail};
use feedopt::geom::passes::PassSettings;
use feedopt::post::diff::{CycleTime, DiffError, DiffSettings, describe_mismatch, diff_programs};
use feedopt::post::planner::PlannerSettings;
use feedopt::traj::Trajectory;
use serde_json::json;
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

pub(crate) struct Args<'a> {
    pub a: &'a Path,
    pub b: &'a Path,
    pub json: bool,
    pub diff: DiffSettings,
    pub planner: PlannerSettings,
    /// (side 'A' or 'B', pass id, trajectory CSV) whose duration replaces the planner's time.
    pub trajectories: &'a [(char, usize, std::path::PathBuf)],
}

/// Replaces the planned time of a pass by a trajectory's duration; returns the pass ids done.
fn apply_trajectories(
    time: &mut CycleTime,
    side: char,
    list: &[(char, usize, std::path::PathBuf)],
) -> Result<Vec<usize>> {
    let mut done = Vec::new();
    for (s, pass, file) in list.iter().filter(|t| t.0 == side) {
        let (name, bytes) = super::io::read_input(file)?;
        let text = String::from_utf8(bytes).with_context(|| format!("{name} is not UTF-8 text"))?;
        let traj = Trajectory::from_csv(&text)
            .with_context(|| format!("cannot read the trajectory {name}"))?;
        let (Some(first), Some(last)) = (traj.samples.first(), traj.samples.last()) else {
            bail!("{name} has no samples");
        };
        let duration = last.t_s - first.t_s;
        if !(duration.is_finite() && duration >= 0.0) {
            bail!(
                "{name}: time runs backwards ({} s to {} s)",
                first.t_s,
                last.t_s
            );
        }
        let count = time.passes.len();
        let Some(p) = time.passes.get_mut(*pass) else {
            bail!("--trajectory {s}:{pass}: program {s} has no pass {pass} ({count} passes)");
        };
        time.total_s += duration - p.time_s;
        p.time_s = duration;
        done.push(*pass);
    }
    Ok(done)
}

pub(crate) fn run(args: &Args<'_>) -> Result<ExitCode> {
    args.diff.validate()?;
    args.planner.validate()?;
    let a = Loaded::read(args.a)?;
    let b = Loaded::read(args.b)?;
    if a.has_errors() || b.has_errors() {
        print_diagnostics(&a);
        print_diagnostics(&b);
        eprintln!("feedopt: error: cannot compare programs with errors");
        return Ok(ExitCode::from(1));
    }
    let result = diff_programs(
        &a.interp.segments,
        &b.interp.segments,
        &args.diff,
        &args.planner,
        &PassSettings::default(),
    );
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let code = match result {
        Err(DiffError::Differs {
            a_line,
            b_line,
            at,
            distance_mm,
            ..
        }) => {
            let where_a = format!("{}:{a_line}", a.name);
            let where_b = format!("{}:{b_line}", b.name);
            if args.json {
                let v = json!({
                    "same_geometry": false,
                    "tol_mm": args.diff.tol_mm,
                    "first_difference": {
                        "a": {"file": a.name, "line": a_line},
                        "b": {"file": b.name, "line": b_line},
                        "at_mm": at,
                        "distance_mm": if distance_mm.is_finite() { json!(distance_mm) } else { json!(null) },
                    },
                });
                writeln!(out, "{v}")?;
            }
            eprintln!(
                "{where_a}: {where_b}: error: the geometry differs: {} (tolerance {} mm)",
                describe_mismatch(at, distance_mm),
                args.diff.tol_mm
            );
            ExitCode::from(1)
        }
        Err(e) => return Err(e.into()),
        Ok(mut report) => {
            let from_a = apply_trajectories(&mut report.a_time, 'A', args.trajectories)?;
            let from_b = apply_trajectories(&mut report.b_time, 'B', args.trajectories)?;
            if args.json {
                let times = |t: &CycleTime, traj: &[usize]| {
                    json!({
                        "total_s": t.total_s,
                        "passes": t.passes.iter().map(|p| json!({
                            "id": p.id, "first_line": p.first_line, "last_line": p.last_line,
                            "time_s": p.time_s,
                            "source": if traj.contains(&p.id) { "trajectory" } else { "planner" },
                        })).collect::<Vec<_>>(),
                    })
                };
                let v = json!({
                    "same_geometry": true,
                    "tol_mm": args.diff.tol_mm,
                    "first_difference": null,
                    "feed_changes": report.feed_changes.iter().map(|c| json!({
                        "a_line": c.a_line, "b_line": c.b_line,
                        "old_mm_min": c.old_mm_min, "new_mm_min": c.new_mm_min,
                        "percent": c.percent(),
                    })).collect::<Vec<_>>(),
                    "time": {"a": times(&report.a_time, &from_a), "b": times(&report.b_time, &from_b)},
                    "planner": args.planner.to_json(),
                });
                writeln!(out, "{v}")?;
            } else {
                writeln!(
                    out,
                    "geometry: the same within {} mm ({} and {} segments)",
                    args.diff.tol_mm,
                    a.interp.segments.len(),
                    b.interp.segments.len()
                )?;
                writeln!(out, "feed changes: {} blocks", report.feed_changes.len())?;
                for c in &report.feed_changes {
                    writeln!(
                        out,
                        "  {}:{} -> {}:{}  {:.1} -> {:.1} mm/min ({:+.1} %)",
                        a.name,
                        c.a_line,
                        b.name,
                        c.b_line,
                        c.old_mm_min,
                        c.new_mm_min,
                        c.percent()
                    )?;
                }
                writeln!(out, "cycle time ({}):", args.planner.describe())?;
                let (ta, tb) = (&report.a_time, &report.b_time);
                if ta.passes.len() == tb.passes.len() && !ta.passes.is_empty() {
                    writeln!(
                        out,
                        "  {:>5} {:>13} {:>13} {:>10} {:>10} {:>8}",
                        "pass", "lines A", "lines B", "A_s", "B_s", "change"
                    )?;
                    for (pa, pb) in ta.passes.iter().zip(&tb.passes) {
                        writeln!(
                            out,
                            "  {:>5} {:>13} {:>13} {:>10.3} {:>10.3} {:>7.1}%{}",
                            pa.id,
                            format!("{}-{}", pa.first_line, pa.last_line),
                            format!("{}-{}", pb.first_line, pb.last_line),
                            pa.time_s,
                            pb.time_s,
                            percent(pa.time_s, pb.time_s),
                            match (from_a.contains(&pa.id), from_b.contains(&pb.id)) {
                                (false, false) => "",
                                (true, false) => "  (A from its trajectory)",
                                (false, true) => "  (B from its trajectory)",
                                (true, true) => "  (both from trajectories)",
                            }
                        )?;
                    }
                }
                writeln!(
                    out,
                    "  total: A {:.3} s, B {:.3} s ({:+.1} %)",
                    ta.total_s,
                    tb.total_s,
                    percent(ta.total_s, tb.total_s)
                )?;
            }
            ExitCode::SUCCESS
        }
    };
    out.flush()?;
    Ok(code)
}

fn percent(old: f64, new: f64) -> f64 {
    if old > 0.0 {
        100.0 * (new - old) / old
    } else {
        0.0
    }
}
