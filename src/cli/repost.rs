//! `feedopt repost`: after a level (or any pass) is cut, learn from its logs and re-post the
//! passes still to come, in one command; for many programs at once in parallel.

use super::{Loaded, io, print_diagnostics};
use anyhow::{Context, Result, bail};
use feedopt::geom::passes::Analysis;
use feedopt::learn::{LearnError, Log, Strategy};
use feedopt::limits::Limits;
use feedopt::pipeline::{
    Machine, Model, Part, Passes, PipelineError, Reposted, Settings, optimize_program,
};
use feedopt::post::diff::{DiffSettings, compare_geometry, feed_changes};
use feedopt::post::fit::{CapExcess, ProgramFit};
use feedopt::post::planner::{ControllerKind, PlannerSettings};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// One program to re-post.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    pub program: PathBuf,
    pub model: PathBuf,
    pub logs: Vec<PathBuf>,
    pub out: PathBuf,
    #[serde(default)]
    pub tool_diameter_mm: Option<f64>,
}

/// The arguments of `feedopt repost`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The part program.
    #[arg(long, value_name = "PART.nc", required_unless_present = "batch")]
    pub program: Option<PathBuf>,
    /// The model store (read if present, written back with the new logs).
    #[arg(long, value_name = "MODEL.json", required_unless_present = "batch")]
    pub model: Option<PathBuf>,
    /// Logs of the passes machined so far: files or directories.
    #[arg(long, value_name = "DIR|FILE", num_args = 1.., required_unless_present = "batch")]
    pub logs: Vec<PathBuf>,
    /// The re-posted program.
    #[arg(long, value_name = "OUT.nc", required_unless_present = "batch")]
    pub out: Option<PathBuf>,
    /// Many programs: a JSON list of jobs (see above).
    #[arg(long, value_name = "BATCH.json", conflicts_with_all = ["program", "model", "logs", "out"])]
    pub batch: Option<PathBuf>,
    /// Machine file; its `limits` section applies (the paper's Eq. 33-35 otherwise).
    #[arg(long, value_name = "MACHINE.json")]
    pub machine: Option<PathBuf>,
    /// Strategy of a new store.
    #[arg(long, value_parser = super::parse_strategy)]
    pub strategy: Option<Strategy>,
    /// Tool diameter, mm (default: the program's tool comment, else the --machine file's
    /// `tool.diameter_mm`).
    #[arg(long = "tool-diameter", value_name = "MM")]
    pub tool_diameter_mm: Option<f64>,
    /// One JSON object per program.
    #[arg(long)]
    pub json: bool,
    /// The controller that runs the re-posted programs: grbl or linuxcnc (default: the
    /// machine file's `controller` section, else grbl).
    #[arg(long, value_name = "grbl|linuxcnc", value_parser = super::parse_controller)]
    pub controller: Option<ControllerKind>,
    /// Exit with status 2 when a re-posted program's planned motion breaks a learned bound
    /// anywhere (each is listed on standard error either way).
    #[arg(long)]
    pub strict: bool,
}

impl Args {
    /// The programs to re-post: the `--batch` file's list, or the one job of the flags.
    fn jobs(&self) -> Result<Vec<Job>> {
        match (&self.batch, &self.program, &self.model, &self.out) {
            (Some(b), ..) => {
                let (name, bytes) = io::read_input(b)?;
                serde_json::from_slice::<Vec<Job>>(&bytes)
                    .with_context(|| format!("cannot read batch file {name}"))
            }
            (None, Some(program), Some(model), Some(out)) => Ok(vec![Job {
                program: program.clone(),
                model: model.clone(),
                logs: self.logs.clone(),
                out: out.clone(),
                tool_diameter_mm: self.tool_diameter_mm,
            }]),
            _ => bail!("give --program, --model, --logs and --out, or --batch"),
        }
    }
}

/// The pass a log is of, from its file name `pass_<id>…` or its directory's (`pass_<id>/log.csv`
/// as `feedopt campaign` writes it).
pub fn pass_of_log(path: &Path) -> Option<usize> {
    let from = |s: &str| -> Option<usize> {
        let rest = s.strip_prefix("pass_").or_else(|| s.strip_prefix("pass"))?;
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        digits.parse().ok()
    };
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    from(&stem).or_else(|| from(&path.parent()?.file_name()?.to_string_lossy()))
}

/// Why a CSV file in a logs folder is not a measurement log (`feedopt campaign` writes
/// `trajectory.csv`, and on a predicted pass `points.csv`, beside `log.csv`), from its
/// header: a log has the measured position and the spindle torque (`x_mm`, `y_mm`,
/// `spindle_torque_nm`). `None` for a log, or a file that cannot be read (reading it then
/// says why).
fn not_a_log(path: &Path) -> Option<String> {
    use std::io::BufRead;
    let f = std::fs::File::open(path).ok()?;
    let mut header = String::new();
    std::io::BufReader::new(f).read_line(&mut header).ok()?;
    let names: Vec<&str> = header.trim().split(',').map(str::trim).collect();
    let missing: Vec<&str> = ["x_mm", "y_mm", "spindle_torque_nm"]
        .into_iter()
        .filter(|c| !names.contains(c))
        .collect();
    if missing.is_empty() {
        return None;
    }
    let what = if names.contains(&"cell_peak_contour_error_um") {
        "a campaign's per-point predictions (points.csv), not a log"
    } else if names.contains(&"feed_mm_s") {
        "a trajectory, not a log"
    } else {
        "not a log"
    };
    Some(format!("{what} (its header has no {})", missing.join(", ")))
}

/// The log files: each argument a file, or a directory whose `*.csv` files (and
/// `pass_*/log.csv`) are taken, sorted by pass.
fn expand_logs(logs: &[PathBuf]) -> Result<Vec<(usize, PathBuf)>> {
    let mut out = Vec::new();
    for l in logs {
        if l.is_dir() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(l)
                .with_context(|| format!("cannot read directory {}", l.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            entries.sort();
            for e in entries {
                let file = if e.is_dir() { e.join("log.csv") } else { e };
                if file.extension().is_some_and(|x| x == "csv") && file.is_file() {
                    if let Some(why) = not_a_log(&file) {
                        eprintln!("note: skipped {}: {why}", file.display());
                        continue;
                    }
                    let id = pass_of_log(&file).with_context(|| {
                        format!(
                            "{}: name the pass in the file name (pass_<id>.csv)",
                            file.display()
                        )
                    })?;
                    out.push((id, file));
                }
            }
        } else {
            let id = pass_of_log(l).with_context(|| {
                format!(
                    "{}: name the pass in the file name (pass_<id>.csv)",
                    l.display()
                )
            })?;
            out.push((id, l.clone()));
        }
    }
    out.sort();
    Ok(out)
}

/// What one job did.
#[derive(Debug, serde::Serialize)]
pub struct Outcome {
    pub program: String,
    pub logs_added: Vec<usize>,
    pub logs_already_known: Vec<usize>,
    pub reposted: Vec<RepostedPass>,
    /// The whole program on the controller model: the original with its feeds clamped to
    /// F_max, and the re-posted one, s.
    pub baseline_time_s: f64,
    pub reposted_time_s: f64,
    /// Where the re-posted program's planned motion breaks a learned bound.
    pub excesses: Vec<CapExcess>,
    /// Blocks split so their F can follow the caps, and the sub-blocks they became.
    pub blocks_split: usize,
    pub sub_blocks: usize,
    pub out: String,
}

/// One re-posted pass, timed on the controller model.
#[derive(Debug, serde::Serialize)]
pub struct RepostedPass {
    pub id: usize,
    /// The pass with the program's feeds clamped to F_max, s.
    pub baseline_time_s: f64,
    /// The pass with the fitted feeds, s.
    pub reposted_time_s: f64,
    /// The fit planned no faster, so the pass keeps the program's feeds.
    pub kept_original: bool,
    /// Why the pass keeps the program's feeds without a fit, if it could not be fitted.
    pub reason: Option<String>,
    pub blocks_changed: usize,
}

/// Blocks of each pass whose feed the re-posted program changes (its sub-blocks, where a
/// block was split), from the proved matching of the two programs.
fn fit_changes(
    f: &ProgramFit,
    an: &Analysis,
    segments: &[feedopt::interp::Segment],
) -> Result<HashMap<usize, usize>> {
    let after = feedopt::interp::interpret(&feedopt::syntax::parse(&f.text), &Default::default());
    let m = compare_geometry(segments, &after.segments, &DiffSettings::default())?;
    let diffs = feed_changes(segments, &after.segments, &m);
    Ok(f.passes
        .iter()
        .filter_map(|p| an.passes.get(p.pass))
        .map(|p| {
            let lines = p.first_line..=p.last_line;
            let n = diffs.iter().filter(|d| lines.contains(&d.a_line)).count();
            (p.id, n)
        })
        .collect())
}

/// The controller, the machine file and the progress display every job shares.
struct Shared<'a> {
    planner: &'a PlannerSettings,
    machine: Option<&'a Path>,
    multi: &'a indicatif::MultiProgress,
}

/// Adds the logs to the model; the passes whose logs were added, those already known, and the
/// last pass logged.
fn add_logs(
    model: &mut Model,
    logs: &[PathBuf],
    program: &str,
) -> Result<(Vec<usize>, Vec<usize>, usize)> {
    let logs = expand_logs(logs)?;
    if logs.is_empty() {
        bail!("{program}: no logs given");
    }
    let count = model.geometry.analysis.passes.len();
    let (mut added, mut known) = (Vec::new(), Vec::new());
    for (id, path) in &logs {
        if *id >= count {
            bail!(
                "{}: log of pass {id}, but {program} has {count} passes",
                path.display()
            );
        }
        let (name, bytes) = io::read_input(path)?;
        let text = String::from_utf8(bytes).with_context(|| format!("{name} is not UTF-8"))?;
        let log = Log::from_csv(&text).with_context(|| format!("cannot read log {name}"))?;
        match model.add_log(*id, &log, &name) {
            Ok(()) => added.push(*id),
            Err(LearnError::Duplicate { .. }) => known.push(*id),
            Err(e) => return Err(e).with_context(|| format!("log {name} (pass {id})")),
        }
    }
    let last_cut = logs.iter().map(|(id, _)| *id).max().unwrap_or(0);
    Ok((added, known, last_cut))
}

fn one(job: &Job, limits: &Limits, strategy: Option<Strategy>, shared: &Shared) -> Result<Outcome> {
    let (planner, machine, multi) = (shared.planner, shared.machine, shared.multi);
    let l = Loaded::read(&job.program)?;
    print_diagnostics(&l);
    if l.has_errors() {
        bail!("{} has errors", l.name);
    }
    let name = l.name;
    let d = super::learn::tool_diameter_mm(job.tool_diameter_mm, None, &l.program, machine)?;
    let part = Part::new(l.program, l.interp, &Default::default())
        .with_context(|| format!("cannot find the passes of {name}"))?;
    let mut model = if job.model.exists() {
        let (store_name, bytes) = io::read_input(&job.model)?;
        let text =
            String::from_utf8(bytes).with_context(|| format!("{store_name} is not UTF-8"))?;
        part.model(&text, Some(d))
            .with_context(|| format!("cannot use model store {store_name}"))?
    } else {
        part.new_model(Some(d), Default::default(), strategy.unwrap_or_default())?
    };
    let (added, known, last_cut) = add_logs(&mut model, &job.logs, &name)?;
    let an = &part.analysis;
    // The passes still to cut that a model can constrain.
    let todo: Vec<usize> = an
        .passes
        .iter()
        .filter(|p| p.id > last_cut && model.geometry.table_of(p.id).is_some())
        .map(|p| p.id)
        .collect();
    let progress = super::progress::Progress::new(Some(multi), name.clone(), "passes");
    progress.set(0, todo.len(), "fitting the F words");
    let settings = Settings {
        passes: Passes::Only(todo),
        ..Settings::default()
    };
    let machine = Machine {
        limits: *limits,
        planner: *planner,
        notes: Vec::new(),
    };
    let out = optimize_program(&part, &machine, Some(&model), &settings);
    progress.finish();
    let f = match out {
        Ok(Reposted { fit: Some(f), .. }) => f,
        Ok(_) => bail!("cannot re-post {name}: no program came back"),
        Err(e @ PipelineError::Fit(_)) => {
            return Err(anyhow::Error::new(e).context(format!("cannot re-post {name}")));
        }
        Err(e) => return Err(e.into()),
    };
    let store = &model.store;
    let l_segments = &part.interp.segments;
    let changes = fit_changes(&f, an, l_segments)?;
    let reposted = f
        .passes
        .iter()
        .map(|p| RepostedPass {
            id: p.pass,
            baseline_time_s: p.baseline_time_s,
            reposted_time_s: p.fitted_time_s,
            kept_original: p.kept_original,
            reason: p.reason.clone(),
            blocks_changed: changes.get(&p.pass).copied().unwrap_or(0),
        })
        .collect();
    let text = f.text;
    // The program first, then the store: both atomic, so a failure leaves each whole.
    io::write_atomically(&job.out, &text)?;
    io::write_atomically(&job.model, store.to_json().as_bytes())?;
    Ok(Outcome {
        program: name,
        logs_added: added,
        logs_already_known: known,
        reposted,
        baseline_time_s: f.baseline_total_s,
        reposted_time_s: f.reposted_total_s,
        excesses: f.excesses,
        blocks_split: f.blocks_split,
        sub_blocks: f.sub_blocks,
        out: job.out.display().to_string(),
    })
}

pub fn run(args: &Args) -> Result<ExitCode> {
    let jobs = args.jobs()?;
    let limits = super::optimize::machine_limits(args.machine.as_deref())?;
    let planner = super::optimize::machine_planner(args.machine.as_deref(), args.controller)?;
    if jobs.is_empty() {
        bail!("nothing to re-post: give --program, --model, --logs and --out, or --batch");
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    for job in &jobs {
        io::check_outputs(
            &[Some(&job.program), args.machine.as_deref()],
            &[("--out", Some(&job.out)), ("--model", Some(&job.model))],
        )?;
    }
    let multi = indicatif::MultiProgress::new();
    let shared = Shared {
        planner: &planner,
        machine: args.machine.as_deref(),
        multi: &multi,
    };
    let results = io::parallel_map(&jobs, threads, |_, job| {
        one(job, &limits, args.strategy, &shared)
    });
    let mut failed = false;
    for (job, r) in jobs.iter().zip(results) {
        match r {
            Some(Ok(o)) => {
                if args.json {
                    println!("{}", serde_json::to_string(&o)?);
                } else {
                    println!(
                        "{}: learned passes {:?}{}; re-posted {} passes to {}",
                        o.program,
                        o.logs_added,
                        if o.logs_already_known.is_empty() {
                            String::new()
                        } else {
                            format!(" (already in the store: {:?})", o.logs_already_known)
                        },
                        o.reposted.len(),
                        o.out
                    );
                    print_outcome(&o, &planner);
                    if args.strict && !o.excesses.is_empty() {
                        failed = true;
                    }
                }
            }
            Some(Err(e)) => {
                failed = true;
                eprintln!("feedopt: error: {}: {e:#}", job.program.display());
            }
            None => failed = true,
        }
    }
    Ok(if failed {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

/// The passes' times on the controller model and the bounds broken, after the summary line.
fn print_outcome(o: &Outcome, planner: &PlannerSettings) {
    let name = planner.controller.name();
    for p in &o.reposted {
        let note = match (&p.reason, p.kept_original) {
            (Some(why), _) => format!(", kept the program's feeds: {why}"),
            (None, true) => ", kept the program's feeds (the fit planned no faster)".into(),
            (None, false) => String::new(),
        };
        println!(
            "  pass {:>3}: {name} {:.2} s -> {:.2} s, {} blocks changed{note}",
            p.id, p.baseline_time_s, p.reposted_time_s, p.blocks_changed
        );
    }
    println!(
        "  program on the {name} model: {:.2} s -> {:.2} s, against the original with its feeds clamped to F_max",
        o.baseline_time_s, o.reposted_time_s
    );
    if o.blocks_split > 0 {
        println!(
            "  {} block(s) whose allowed feed varies split into {} sub-blocks (the geometry is proved the same)",
            o.blocks_split, o.sub_blocks
        );
    }
    for e in &o.excesses {
        eprintln!("warning: {}: {e}", o.program);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pass_from_file_or_directory_name() {
        assert_eq!(pass_of_log(Path::new("logs/pass_7.csv")), Some(7));
        assert_eq!(pass_of_log(Path::new("camp/pass_07/log.csv")), Some(7));
        assert_eq!(pass_of_log(Path::new("pass12_run2.csv")), Some(12));
        assert_eq!(pass_of_log(Path::new("log.csv")), None);
    }

    #[test]
    fn a_trajectory_beside_a_log_is_no_log() {
        let dir = std::env::temp_dir().join(format!("feedopt-notlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let traj = dir.join("trajectory.csv");
        std::fs::write(
            &traj,
            "t_s,x_mm,y_mm,z_mm,spindle_rpm,s_mm,feed_mm_s,pass_id\n",
        )
        .unwrap();
        let log = dir.join("log.csv");
        std::fs::write(&log, format!("{}\n", feedopt::twin::Log::HEADER)).unwrap();
        let why = not_a_log(&traj).unwrap();
        assert!(
            why.contains("trajectory") && why.contains("spindle_torque_nm"),
            "{why}"
        );
        assert_eq!(not_a_log(&log), None);
        let points = dir.join("points.csv");
        std::fs::write(
            &points,
            "point,s_mm,feed_mm_s,contour_error_um,torque_nm,cell_peak_contour_error_um\n",
        )
        .unwrap();
        let why = not_a_log(&points).unwrap();
        assert!(why.contains("points.csv") && why.contains("x_mm"), "{why}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn args(argv: &[&str]) -> Args {
        match super::super::parse(argv) {
            Ok(super::super::Command::Repost(a)) => a,
            other => panic!("not a repost command: {other:?}"),
        }
    }

    #[test]
    fn the_flags_make_one_job() {
        let a = args(&[
            "repost",
            "--program",
            "p.nc",
            "--model",
            "m.json",
            "--logs",
            "l1",
            "l2",
            "--out",
            "o.nc",
            "--tool-diameter",
            "3.175",
        ]);
        let jobs = a.jobs().unwrap();
        assert_eq!(jobs.len(), 1);
        let j = &jobs[0];
        assert_eq!(j.program, Path::new("p.nc"));
        assert_eq!(j.model, Path::new("m.json"));
        assert_eq!(j.logs, [PathBuf::from("l1"), PathBuf::from("l2")]);
        assert_eq!(j.out, Path::new("o.nc"));
        assert_eq!(j.tool_diameter_mm, Some(3.175));
        let batch = ["repost", "--batch", "b.json", "--program", "p.nc"];
        assert!(super::super::parse(&batch).is_err());
    }
}
