//! `feedopt campaign` and `feedopt demo`: the paper's experiment on the twin.

use super::io;
use super::progress::Progress;
use anyhow::{Context, Result, bail};
use feedopt::campaign::oracle::OracleSettings;
use feedopt::campaign::report::{CampaignReport, LastLevelOracle, SummaryRow, summary_table};
use feedopt::campaign::run::{self, CampaignSettings, PartInput, PassDone};
use feedopt::campaign::{Strategy, plots};
use feedopt::post::planner::{ControllerKind, PlannerSettings};
use feedopt::samples::Part;
use feedopt::twin::Machine;
use indicatif::MultiProgress;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The machine file the demo uses when none is given: `samples/nomad3.json`, built in.
const NOMAD3_JSON: &str = include_str!("../../samples/nomad3.json");

/// The arguments of `feedopt campaign`.
#[derive(clap::Args, Debug)]
pub struct CampaignArgs {
    /// The part program, G-code.
    pub program: PathBuf,
    /// Machine file of the twin (e.g. samples/nomad3.json); its `limits` apply.
    #[arg(long, value_name = "MACHINE.json")]
    pub machine: PathBuf,
    /// pass-to-pass or level-to-level.
    #[arg(long, value_parser = super::parse_strategy, default_value = "pass-to-pass")]
    pub strategy: Strategy,
    /// Output directory (created if absent).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Seed of the twin (pass id is added per pass).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Machine only the first N levels.
    #[arg(long, value_name = "N")]
    pub levels: Option<usize>,
    /// Do not write the per-pass CSV files: trajectory and log (about 100 bytes per ms), and
    /// on a predicted pass points.csv (each sample point's prediction against its measurement).
    #[arg(long)]
    pub no_csv: bool,
    /// Do not write SVG charts.
    #[arg(long)]
    pub no_plots: bool,
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Optimizer of the optimized passes: `caps` (the model's feed cap per point under the
    /// time-optimal jerk-limited profile; fast) or `slp` (the paper's windowed SLP).
    #[arg(long, value_enum, default_value = "caps")]
    pub optimizer: feedopt::pipeline::Optimizer,
    /// Also report each pass's oracle yardstick (see `feedopt oracle --help`; default
    /// settings, the campaign's seed and optimizer). For evaluation: it runs the twin ten
    /// more times per pass and changes nothing the campaign does.
    #[arg(long)]
    pub oracle: bool,
    /// What the twin runs on an optimized pass: `trajectory`, the optimizer's 1 kHz
    /// trajectory (a drive interface), or `controller`, what the controller (the machine
    /// file's, or --controller) makes of the pass re-posted for it (F words fitted under
    /// the learned caps, planned by the controller model), so the learned bounds are
    /// checked on the motion a G-code user really gets.
    #[arg(long, value_enum, default_value_t = Execution::Trajectory)]
    pub execution: Execution,
    /// The controller of --execution controller: grbl or linuxcnc (default: the machine
    /// file's `controller` section, else grbl).
    #[arg(long, value_name = "grbl|linuxcnc", value_parser = super::parse_controller)]
    pub controller: Option<ControllerKind>,
}

/// What the twin runs on a campaign's optimized passes (`campaign --execution`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Execution {
    /// The optimizer's 1 kHz trajectory.
    Trajectory,
    /// What the controller makes of the pass re-posted for it.
    Controller,
}

impl CampaignArgs {
    /// The controller whose motion the twin runs on optimized passes (`--execution
    /// controller`), or none for the optimizer's trajectory.
    fn execution(&self) -> Result<Option<PlannerSettings>> {
        Ok(match self.execution {
            Execution::Controller => Some(super::optimize::machine_planner(
                Some(&self.machine),
                self.controller,
            )?),
            Execution::Trajectory => None,
        })
    }
}

pub(super) fn read_machine(path: Option<&Path>) -> Result<Machine> {
    let (name, text) = match path {
        Some(p) => {
            let (name, bytes) = io::read_input(p)?;
            (
                name.clone(),
                String::from_utf8(bytes).with_context(|| format!("{name} is not UTF-8"))?,
            )
        }
        None => (
            "samples/nomad3.json (built in)".to_string(),
            NOMAD3_JSON.to_string(),
        ),
    };
    let machine =
        Machine::from_json(&text).with_context(|| format!("cannot use machine file {name}"))?;
    defaults_note(&name, &text);
    Ok(machine)
}

/// Prints which limits a machine file left out and took the paper's values for (the twin's
/// reader has checked the file already, so a file that does not read prints nothing).
pub(super) fn defaults_note(name: &str, text: &str) {
    let note = serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| feedopt::limits::Limits::read_machine_json(&v).ok())
        .and_then(|m| m.defaults_note());
    if let Some(n) = note {
        eprintln!("note: machine file {name}: {n}");
    }
}

fn on_pass(b: &Progress) -> impl FnMut(&PassDone) + '_ {
    move |d: &PassDone| {
        b.set(
            d.done,
            d.total,
            format!("(pass {} took {:.1} s)", d.pass, d.cycle_time_s),
        );
    }
}

fn print_report(report: &CampaignReport) {
    println!(
        "{} ({}): {} passes, {:.1} s machining ({:.1} s all-conservative, {:+.1} %; {:.1} s at the \
         conservative feed with full acceleration and jerk, {:+.1} %), {} violations, \
         {} backups, {:.1} s compute",
        report.part,
        report.strategy,
        report.passes.len(),
        report.total.cycle_time_s,
        report.total.conservative_time_s,
        100.0 * (report.total.cycle_time_s - report.total.conservative_time_s)
            / report.total.conservative_time_s.max(1e-12),
        report.total.conservative_full_kinematics_time_s,
        100.0 * (report.total.cycle_time_s - report.total.conservative_full_kinematics_time_s)
            / report.total.conservative_full_kinematics_time_s.max(1e-12),
        report.total.violations.total(),
        report.total.backups,
        report.total.compute_time_s
    );
    println!(
        "{:>4} {:>5} {:<15} {:<14} {:>9} {:>9} {:>11} {:>9} {:>9} {:>8} {:>6}",
        "pass",
        "level",
        "class",
        "mode",
        "time s",
        "cons. s",
        "err µm/lim",
        "T N·m",
        "pred rms",
        "cover",
        "viol."
    );
    for p in &report.passes {
        let mode = match p.mode {
            feedopt::campaign::Mode::Conservative { percent } => format!("{percent:.0} %"),
            feedopt::campaign::Mode::Optimized => "optimized".into(),
        };
        let (rms, cover) = match &p.prediction {
            Some(q) => (
                format!("{:.2}", q.prediction_rms_contour_error_um),
                format!("{:.2}", q.bound_coverage),
            ),
            None => (String::new(), String::new()),
        };
        println!(
            "{:>4} {:>5} {:<15} {:<14} {:>9.2} {:>9.2} {:>5.1}/{:<5.0} {:>9.4} {:>9} {:>8} {:>6}",
            p.id,
            p.level,
            p.class,
            mode,
            p.cycle_time_s,
            p.conservative_time_s,
            p.max_contour_error_um,
            p.contour_error_limit_um,
            p.max_torque_nm,
            rms,
            cover,
            p.violations.total()
        );
    }
    if let Some(total) = report.total.oracle_cycle_time_s {
        println!(
            "oracle yardstick (the optimizer fed by the twin's measured response; evaluation only):"
        );
        for p in &report.passes {
            if let Some(o) = &p.oracle {
                println!(
                    "{:>4} oracle {:>8.2} s, campaign {:>8.2} s ({:+.1} %), kinematic only {:>8.2} s; twin on the oracle's plan: {:.1} µm, {:.4} N·m{}",
                    p.id,
                    o.oracle_cycle_time_s,
                    p.cycle_time_s,
                    100.0 * (p.cycle_time_s - o.oracle_cycle_time_s)
                        / o.oracle_cycle_time_s.max(1e-12),
                    o.kinematic_only_cycle_time_s,
                    o.max_contour_error_um,
                    o.max_torque_nm,
                    if o.within_limits {
                        ""
                    } else {
                        " (over a limit)"
                    }
                );
            }
        }
        println!(
            "total: oracle {total:.1} s, campaign {:.1} s ({:+.1} %)",
            report.total.cycle_time_s,
            100.0 * (report.total.cycle_time_s - total) / total.max(1e-12)
        );
    }
}

pub fn campaign(args: &CampaignArgs) -> Result<ExitCode> {
    let execution = args.execution()?;
    let machine = read_machine(Some(&args.machine))?;
    let (name, source) = io::read_input(&args.program)?;
    let settings = CampaignSettings {
        strategy: args.strategy,
        seed: args.seed,
        max_levels: args.levels,
        write_csv: !args.no_csv,
        write_plots: !args.no_plots,
        optimizer: args.optimizer,
        execution,
        oracle: args.oracle.then(|| OracleSettings {
            seed: args.seed,
            optimizer: args.optimizer,
            ..Default::default()
        }),
        ..Default::default()
    };
    io::check_outputs(
        &[Some(args.program.as_path()), Some(args.machine.as_path())],
        &[("--out", Some(args.out.as_path()))],
    )?;
    let b = Progress::new(None, format!("{name} {}", args.strategy), "passes");
    let report = run::run(
        &PartInput {
            name: &name,
            source: &source,
        },
        &machine,
        &settings,
        Some(&args.out),
        &mut on_pass(&b),
    )
    .with_context(|| format!("campaign on {name}"))?;
    b.finish();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_report(&report);
        println!("report: {}", args.out.join("report.json").display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The arguments of `feedopt demo`.
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "demo")]
    pub out: PathBuf,
    /// Machine file (default: samples/nomad3.json, built in).
    #[arg(long, value_name = "MACHINE.json")]
    pub machine: Option<PathBuf>,
    /// Also write every pass's trajectory and log CSV.
    #[arg(long)]
    pub keep_csv: bool,
    /// Campaigns run at once (default: the number of cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Machine only the first N levels of each part.
    #[arg(long, value_name = "N")]
    pub levels: Option<usize>,
    /// Optimizer of the optimized passes (see `campaign --help`).
    #[arg(long, value_enum, default_value = "caps")]
    pub optimizer: feedopt::pipeline::Optimizer,
    /// Seed of the twin (each pass adds its id; the oracle derives its runs' seeds from it).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also compute the oracle of each part's last level and the gap to it (for evaluation
    /// only; it triples the demo's compute).
    #[arg(long)]
    pub oracle: bool,
    /// Twin runs per feed level of the last level's oracle (see `oracle --repeats`): 1, the
    /// σ = 0 oracle, ten twin runs per pass; 3, the oracle issue 15 measures against, at
    /// three times the cost.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub oracle_repeats: usize,
}

/// One piece of the demo's work: a campaign, or the oracle of one pass of a part's last level.
enum Job {
    Campaign { part: Part, strategy: Strategy },
    Oracle { part: Part, pass: usize },
}

/// What a job gave.
enum Done {
    Campaign(Box<CampaignReport>),
    Oracle(Part, Box<feedopt::campaign::oracle::PassYardstick>),
}

/// The controller of the demo's machine file (the built-in Nomad 3's without one), on whose
/// model the demo plans every re-posted pass.
fn demo_controller(machine: Option<&Path>) -> Result<feedopt::post::planner::PlannerSettings> {
    match machine {
        Some(_) => super::optimize::machine_planner(machine, None),
        None => {
            let v: serde_json::Value = serde_json::from_str(NOMAD3_JSON)?;
            feedopt::post::planner::PlannerSettings::from_machine_json(&v, None)
                .map_err(|e| anyhow::anyhow!("samples/nomad3.json (built in): {e}"))
        }
    }
}

pub fn demo(args: &DemoArgs) -> Result<ExitCode> {
    io::check_outputs(
        &[args.machine.as_deref()],
        &[("--out", Some(args.out.as_path()))],
    )?;
    let machine = read_machine(args.machine.as_deref())?;
    let controller = demo_controller(args.machine.as_deref())?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    if args.jobs == Some(0) {
        bail!("--jobs must be at least 1");
    }
    if args.oracle_repeats == 0 {
        bail!("--oracle-repeats must be at least 1");
    }
    let started = Instant::now();
    let sources: Vec<(Part, String)> = Part::ALL
        .iter()
        .map(|&p| (p, feedopt::samples::generate(p)))
        .collect();
    let work = demo_jobs(args, &sources, &machine)?;
    let done = run_jobs(args, &work, &sources, &machine, controller, jobs)?;
    let (reports, oracles) = split_done(done);
    let rows: Vec<SummaryRow> = reports
        .iter()
        .map(|r| {
            let row = SummaryRow::of(r);
            match oracles.iter().find(|(p, _)| p.name() == r.part) {
                Some((_, ys)) if args.oracle => row.with_oracle(&LastLevelOracle::of(ys)),
                _ => row,
            }
        })
        .collect();
    let wall_s = started.elapsed().as_secs_f64();
    print_demo(&rows, wall_s, jobs, &args.out);
    write_demo_charts(&args.out, &rows, &reports)?;
    let summary = serde_json::json!({
        "version": 1,
        "machine": machine.name,
        "seed": args.seed,
        "optimizer": args.optimizer.name(),
        "oracle_repeats": args.oracle.then_some(args.oracle_repeats),
        "wall_time_s": wall_s,
        "parts": rows,
    });
    io::write_atomically(
        &args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(ExitCode::SUCCESS)
}

/// The demo's work, the longest first so that the last job to start is a short one: per part
/// (the gear first) its two campaigns, then the oracle of each pass of its last level.
fn demo_jobs(args: &DemoArgs, sources: &[(Part, String)], machine: &Machine) -> Result<Vec<Job>> {
    let mut work = Vec::new();
    for (part, source) in sources.iter().rev() {
        for strategy in [Strategy::PassToPass, Strategy::LevelToLevel] {
            work.push(Job::Campaign {
                part: *part,
                strategy,
            });
        }
        if !args.oracle {
            continue;
        }
        let input = PartInput {
            name: part.name(),
            source: source.as_bytes(),
        };
        let ids = feedopt::campaign::oracle::last_level_passes(&input, machine, args.levels)
            .with_context(|| format!("oracle of {}", part.name()))?;
        work.extend(
            ids.into_iter()
                .map(|pass| Job::Oracle { part: *part, pass }),
        );
    }
    Ok(work)
}

/// The campaigns' reports in the table's order (airfoil, tensile, gear; pass-to-pass first)
/// and each part's oracle yardsticks in pass order.
#[allow(clippy::type_complexity)]
fn split_done(
    done: Vec<Done>,
) -> (
    Vec<CampaignReport>,
    Vec<(Part, Vec<feedopt::campaign::oracle::PassYardstick>)>,
) {
    let mut reports = Vec::new();
    let mut oracles: Vec<(Part, Vec<_>)> = Part::ALL.iter().map(|&p| (p, Vec::new())).collect();
    for d in done {
        match d {
            Done::Campaign(r) => reports.push(*r),
            Done::Oracle(part, y) => {
                if let Some((_, ys)) = oracles.iter_mut().find(|(p, _)| *p == part) {
                    ys.push(*y);
                }
            }
        }
    }
    let order = |r: &CampaignReport| {
        let part = Part::ALL.iter().position(|p| p.name() == r.part);
        (part, r.strategy != Strategy::PassToPass)
    };
    reports.sort_by_key(order);
    for (_, ys) in &mut oracles {
        ys.sort_by_key(|y| y.id);
    }
    (reports, oracles)
}

/// The demo's jobs, `jobs` at a time, each campaign with its progress bar and the oracle's
/// passes on one bar.
fn run_jobs(
    args: &DemoArgs,
    work: &[Job],
    sources: &[(Part, String)],
    machine: &Machine,
    controller: PlannerSettings,
    jobs: usize,
) -> Result<Vec<Done>> {
    let multi = MultiProgress::new();
    let bars: Vec<Option<Progress>> = work
        .iter()
        .map(|j| match j {
            Job::Campaign { part, strategy } => Some(Progress::new(
                Some(&multi),
                format!("{} {strategy}", part.name()),
                "passes",
            )),
            Job::Oracle { .. } => None,
        })
        .collect();
    let oracle_total = work
        .iter()
        .filter(|j| matches!(j, Job::Oracle { .. }))
        .count();
    let oracle_bar = (oracle_total > 0).then(|| Progress::new(Some(&multi), "oracle", "passes"));
    let oracle_done = std::sync::atomic::AtomicUsize::new(0);
    let source_of = |part: Part| {
        sources
            .iter()
            .find(|(p, _)| *p == part)
            .map_or("", |(_, s)| s.as_str())
    };
    let results = io::parallel_map(work, jobs, |i, job| match job {
        Job::Campaign { part, strategy } => {
            let input = PartInput {
                name: part.name(),
                source: source_of(*part).as_bytes(),
            };
            let r = campaign_job(
                args,
                &input,
                *strategy,
                machine,
                controller,
                bars[i].as_ref(),
            );
            r.map(|r| Done::Campaign(Box::new(r)))
        }
        Job::Oracle { part, pass } => {
            let input = PartInput {
                name: part.name(),
                source: source_of(*part).as_bytes(),
            };
            let y = oracle_job(args, &input, *pass, machine)?;
            let n = oracle_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if let Some(b) = &oracle_bar {
                b.set(n, oracle_total, format!("({} pass {pass})", part.name()));
            }
            Ok(Done::Oracle(*part, Box::new(y)))
        }
    });
    if let Some(b) = &oracle_bar {
        b.finish();
    }
    let mut done = Vec::new();
    for r in results {
        match r {
            Some(Ok(d)) => done.push(d),
            Some(Err(e)) => return Err(e),
            None => bail!("a job of the demo did not finish"),
        }
    }
    Ok(done)
}

/// One of the demo's campaigns, into `DIR/<part>_<strategy>/`.
fn campaign_job(
    args: &DemoArgs,
    input: &PartInput,
    strategy: Strategy,
    machine: &Machine,
    controller: PlannerSettings,
    bar: Option<&Progress>,
) -> Result<CampaignReport> {
    let dir: PathBuf = args.out.join(format!("{}_{strategy}", input.name));
    let settings = CampaignSettings {
        strategy,
        seed: args.seed,
        write_csv: args.keep_csv,
        max_levels: args.levels,
        optimizer: args.optimizer,
        report_controller: Some(controller),
        ..Default::default()
    };
    let mut noop = |_: &PassDone| {};
    let r = match bar {
        Some(b) => run::run(input, machine, &settings, Some(&dir), &mut on_pass(b)),
        None => run::run(input, machine, &settings, Some(&dir), &mut noop),
    }
    .with_context(|| format!("campaign on {} ({strategy})", input.name));
    if let Some(b) = bar {
        b.finish();
    }
    r
}

/// The oracle yardstick of one pass of the demo (its seed, optimizer and repeats).
fn oracle_job(
    args: &DemoArgs,
    input: &PartInput,
    pass: usize,
    machine: &Machine,
) -> Result<feedopt::campaign::oracle::PassYardstick> {
    let settings = OracleSettings {
        seed: args.seed,
        optimizer: args.optimizer,
        repeats: args.oracle_repeats,
        ..Default::default()
    };
    let what = || format!("oracle of {} pass {pass}", input.name);
    let ys = feedopt::campaign::oracle::yardsticks(
        input,
        machine,
        &machine.limits,
        Some(&[pass]),
        &settings,
        &mut |_| {},
    )
    .with_context(what)?;
    ys.into_iter()
        .next()
        .ok_or_else(|| anyhow::anyhow!("{}: no yardstick", what()))
}

/// The summary table and, per part, pass-to-pass against level-to-level.
fn print_demo(rows: &[SummaryRow], wall_s: f64, jobs: usize, out: &std::path::Path) {
    println!("{}", summary_table(rows));
    for part in Part::ALL {
        let find = |s: Strategy| {
            rows.iter()
                .find(|r| r.part == part.name() && r.strategy == s)
        };
        if let (Some(p), Some(l)) = (find(Strategy::PassToPass), find(Strategy::LevelToLevel)) {
            println!(
                "{:<8} pass-to-pass is {:.1} % faster than level-to-level (paper: {}); compute {:.1} s for {:.1} s saved against the conservative program",
                part.name(),
                100.0 * (l.total_time_s - p.total_time_s) / l.total_time_s.max(1e-12),
                match part {
                    Part::Airfoil => "16.4 %",
                    Part::Tensile => "13.1 %",
                    Part::Gear => "12.6 %",
                },
                p.compute_time_s,
                p.conservative_time_s - p.total_time_s
            );
            if let (Some(o), Some(gp), Some(gl)) = (
                p.oracle_last_level_time_s,
                p.last_level_vs_oracle,
                l.last_level_vs_oracle,
            ) {
                println!(
                    "{:<8} last level: pass-to-pass {:.1} s, level-to-level {:.1} s, oracle {o:.1} s ({gp:+.1} %, {gl:+.1} %; {} of {} oracle passes confirmed by the twin)",
                    part.name(),
                    p.last_level_time_s,
                    l.last_level_time_s,
                    p.oracle_last_level_confirmed.unwrap_or(0),
                    p.oracle_last_level_passes.unwrap_or(0),
                );
            }
        }
    }
    println!(
        "wall time {wall_s:.1} s on {jobs} thread(s); results in {}",
        out.display()
    );
}

/// Figs. 16 and 17: total time per part, and cycle time per pass of each part.
fn write_demo_charts(
    out: &std::path::Path,
    rows: &[SummaryRow],
    reports: &[feedopt::campaign::report::CampaignReport],
) -> Result<()> {
    // Figs. 16 and 17.
    let total = plots::BarChart {
        title: "total machining time per part (Fig. 17)".into(),
        x_label: "part".into(),
        y_label: "time (s)".into(),
        categories: Part::ALL.iter().map(|p| p.name().to_string()).collect(),
        series: [Strategy::PassToPass, Strategy::LevelToLevel]
            .iter()
            .map(|&s| {
                (
                    s.to_string(),
                    Part::ALL
                        .iter()
                        .map(|p| {
                            rows.iter()
                                .find(|r| r.part == p.name() && r.strategy == s)
                                .map_or(f64::NAN, |r| r.total_time_s)
                        })
                        .collect(),
                )
            })
            .chain(std::iter::once((
                "all conservative".to_string(),
                Part::ALL
                    .iter()
                    .map(|p| {
                        rows.iter()
                            .find(|r| r.part == p.name())
                            .map_or(f64::NAN, |r| r.conservative_time_s)
                    })
                    .collect(),
            )))
            .collect(),
    };
    let svg = plots::bar_chart(&total).map_err(anyhow::Error::msg)?;
    io::write_atomically(&out.join("total_time.svg"), svg.as_bytes())?;
    for part in Part::ALL {
        let of = |s: Strategy| {
            reports
                .iter()
                .find(|r| r.part == part.name() && r.strategy == s)
        };
        if let (Some(p), Some(l)) = (of(Strategy::PassToPass), of(Strategy::LevelToLevel)) {
            let chart = plots::BarChart {
                title: format!("{}: cycle time per pass (Fig. 16)", part.name()),
                x_label: "pass".into(),
                y_label: "cycle time (s)".into(),
                categories: p.passes.iter().map(|x| x.id.to_string()).collect(),
                series: vec![
                    (
                        "pass-to-pass".into(),
                        p.passes.iter().map(|x| x.cycle_time_s).collect(),
                    ),
                    (
                        "level-to-level".into(),
                        l.passes.iter().map(|x| x.cycle_time_s).collect(),
                    ),
                ],
            };
            let svg = plots::bar_chart(&chart).map_err(anyhow::Error::msg)?;
            io::write_atomically(
                &out.join(format!("{}_cycle_time.svg", part.name())),
                svg.as_bytes(),
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::{Command, parse};

    fn args(argv: &[&str]) -> super::CampaignArgs {
        match parse(argv) {
            Ok(Command::Campaign(a)) => a,
            other => panic!("not a campaign command: {other:?}"),
        }
    }

    #[test]
    fn the_demo_takes_a_seed_and_the_oracle_on_request() {
        let demo = |argv: &[&str]| match parse(argv) {
            Ok(Command::Demo(a)) => a,
            other => panic!("not a demo command: {other:?}"),
        };
        let d = demo(&["demo"]);
        assert_eq!((d.seed, d.oracle, d.oracle_repeats), (1, false, 1));
        assert_eq!(demo(&["demo", "--oracle-repeats", "3"]).oracle_repeats, 3);
        let d = demo(&["demo", "--seed", "4", "--oracle", "--optimizer", "best"]);
        assert_eq!((d.seed, d.oracle), (4, true));
        assert_eq!(d.optimizer, feedopt::pipeline::Optimizer::Best);
        assert!(parse(&["demo", "--seed", "-1"]).is_err());
    }

    #[test]
    fn the_execution_is_the_controller_only_when_asked() {
        let base = [
            "campaign",
            "p.nc",
            "--machine",
            "samples/nomad3.json",
            "--out",
            "d",
        ];
        assert!(args(&base).execution().unwrap().is_none());
        let linuxcnc = [
            &base[..],
            &["--execution", "controller", "--controller", "linuxcnc"],
        ];
        let p = args(&linuxcnc.concat()).execution().unwrap();
        assert_eq!(
            p.map(|p| p.controller),
            Some(super::ControllerKind::Linuxcnc)
        );
        let missing = [
            "campaign",
            "p.nc",
            "--machine",
            "no/such.json",
            "--out",
            "d",
        ];
        let controller = [&missing[..], &["--execution", "controller"]].concat();
        assert!(args(&controller).execution().is_err());
    }
}
