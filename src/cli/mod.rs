//! Command-line interface: argument parsing (clap), file I/O, output formats, exit codes.
//!
//! Exit codes: 0 success, 1 the input has errors (diagnostics were printed), 2 the command
//! itself failed (unreadable file, bad option value).

mod io;
mod passes;
mod simulate;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use feedopt::diag::Diagnostic;
use feedopt::interp::{self, Interpretation, Segment};
use feedopt::syntax::{self, Program};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// feedopt: faster CNC contour machining by pass-to-pass learning of feedrate limits.
///
/// feedopt reads G-code as CAM post-processors emit it (LinuxCNC, Fanuc, Mach3, grbl,
/// Fusion 360, FreeCAD, CamBam, …), interprets it as LinuxCNC does, and rewrites only its
/// F words. Use `-` as a file name to read standard input.
#[derive(Parser, Debug)]
#[command(name = "feedopt", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Parse and interpret programs and report every problem.
    ///
    /// Prints each diagnostic as `file:line:col: error|warning: message` with the offending
    /// text, and a summary on standard error. Exits 0 when no file has an error, 1 otherwise.
    Check {
        /// G-code files (`-` for standard input).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Print diagnostics as JSON, one object per line
        /// ({"file", "line", "col", "severity", "message"}).
        #[arg(long)]
        json: bool,
        /// Do not print warnings, only errors.
        #[arg(long, short)]
        quiet: bool,
    },
    /// List the motion segments a program makes (mm, machine coordinates).
    ///
    /// With --json, one JSON object per line per segment: `line` (1-based source line),
    /// `kind` (rapid|line|arc), `start` and `end` ([x,y,z] mm), `feed_mm_min` (null for
    /// rapids); arcs also `center` ([x,y,z] mm), `radius_mm`, `ccw`, `plane` (xy|zx|yz) and
    /// `turns`. Without --json, a table. Diagnostics go to standard error; exits 1 on an error.
    Segments {
        /// G-code file (`-` for standard input).
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Find the cutting passes: Z levels, iso-contour families, classes, matching table.
    ///
    /// Prints a table of levels and passes (z, index, class, length, offset to the innermost
    /// pass of its family, closed or open, source line range, family). With --json, one
    /// object per pass per line: `id`, `level`, `z_mm`, `index`, `class`
    /// (roughing|semi_finishing|finishing|other), `length_mm`, `offset_mm`, `closed`,
    /// `first_line`, `last_line`, `family`, `family_rank`, `same_contour` and a `matching`
    /// summary. --svg writes one level's passes coloured by class, with matched sample points
    /// joined across passes.
    Passes {
        /// G-code file (`-` for standard input).
        file: PathBuf,
        #[arg(long)]
        json: bool,
        /// Write an SVG drawing of one level to this file.
        #[arg(long, value_name = "OUT.svg")]
        svg: Option<PathBuf>,
        /// The level the SVG shows (0-based, machining order).
        #[arg(long, default_value_t = 0)]
        svg_level: usize,
        /// Settings as JSON (see README: thresholds, class overrides, tool and stock).
        #[arg(long, value_name = "JOB.json")]
        job: Option<PathBuf>,
        /// Override the class of a pass: `ID=roughing|semi_finishing|finishing|other`.
        #[arg(long = "class", value_name = "ID=CLASS", value_parser = parse_class)]
        classes: Vec<(usize, feedopt::geom::passes::PassClass)>,
        /// Read feed moves without a feed rate, and arcs whose end radius is off, with a
        /// warning instead of an error (LinuxCNC refuses them), to analyse such programs.
        #[arg(long)]
        lenient: bool,
    },
    /// Write one of the three sample parts (like the paper's Fig. 9) as G-code.
    ///
    /// `airfoil` (NACA profile), `tensile` (dog-bone test specimen) or `gear` (spur gear):
    /// 1/8" two-flute flat endmill, three levels at Z −1.5, −3.0, −4.5, six iso-contour passes
    /// per level (2 roughing, 2 semi-finishing, 2 finishing). The output is the same on every
    /// run and machine; `samples/NAME.nc` is this command's output.
    Sample {
        /// airfoil, tensile or gear.
        part: feedopt::samples::Part,
        /// Output file (default: standard output), written atomically.
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// Run the digital twin: a reference trajectory in, a measurement log out.
    ///
    /// With --trajectory, runs one pass's 1 kHz reference (CSV with a header naming at least
    /// `t_s,x_mm,y_mm,z_mm,spindle_rpm`; other columns are ignored) and writes its log to --out.
    /// The pass is the one of the program the trajectory follows. Without it, runs every pass
    /// (or the --pass ones) of the program on the conservative jerk-limited profile at
    /// --feed-percent K % of the machine's kinematic limits, or at the program's own feeds
    /// (--programmed, capped by the limits), and writes DIR/pass_<id>.csv.
    ///
    /// The log's columns are t_s, x_ref_mm, y_ref_mm, z_ref_mm (the reference), x_mm, y_mm
    /// (the encoders), z_mm (as commanded), spindle_torque_nm (from the measured spindle
    /// current) and spindle_rpm, one row per millisecond (the README has the format). --summary-json prints per pass one JSON object with the maximum contour error
    /// (µm, logged x, y against the pass path) and torque next to the pass's limits. A bad
    /// trajectory (time not increasing by 1 ms, gaps, NaN, a jump the axes cannot make, far
    /// from every pass, off the stock) is an error naming the file line; no log is written.
    #[command(group(clap::ArgGroup::new("how").required(true).args(["trajectory", "feed_percent", "programmed"])))]
    Simulate {
        /// Machine file (JSON), e.g. samples/nomad3.json.
        #[arg(long, value_name = "MACHINE.json")]
        machine: PathBuf,
        /// The part program the trajectory cuts (stock, passes, tool path).
        #[arg(long, value_name = "PART.nc")]
        program: PathBuf,
        /// One pass's reference trajectory (CSV, 1 ms samples).
        #[arg(long, value_name = "TRAJ.csv")]
        trajectory: Option<PathBuf>,
        /// Run every pass at K % of the kinematic limits (0 < K ≤ 100).
        #[arg(long, value_name = "K")]
        feed_percent: Option<f64>,
        /// Run every pass at the program's F words, capped by the limits.
        #[arg(long)]
        programmed: bool,
        /// The log file (with --trajectory) or the directory for pass_<id>.csv.
        #[arg(long, value_name = "LOG.csv|DIR")]
        out: PathBuf,
        /// Seed of the measurement noise; the same trajectory and seed give the same log.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print per pass the maximum contour error and torque with the limits, as JSON lines.
        #[arg(long)]
        summary_json: bool,
        /// Only these passes (repeatable; default all).
        #[arg(long = "pass", value_name = "ID")]
        pass_ids: Vec<usize>,
    },
    /// Rewrite F words, leaving every other byte of the program as it is.
    ///
    /// `--feed-scale K` multiplies every feed by K, written in the program's own number style
    /// (K = 1 gives the input back byte for byte). `--set-feed LINE=MM_PER_MIN` (repeatable)
    /// sets the feed of the block on a 1-based source line, in mm/min, converted to the
    /// program's units; blocks after it that inherited the old modal feed get it written back,
    /// and the result is re-interpreted to prove the motion unchanged but for the feeds.
    /// Writes to standard output, or atomically to `-o FILE` (a temporary file renamed into
    /// place, so a failure leaves no half-written output).
    #[command(group(clap::ArgGroup::new("how").required(true).args(["feed_scale", "set_feed"])))]
    Rewrite {
        /// G-code file (`-` for standard input).
        file: PathBuf,
        /// Factor for every F word (> 0).
        #[arg(long, value_name = "K")]
        feed_scale: Option<f64>,
        /// New feed for one block: 1-based line and mm/min, e.g. `--set-feed 12=450`.
        #[arg(long, value_name = "LINE=MM_PER_MIN", value_parser = parse_set_feed)]
        set_feed: Vec<(usize, f64)>,
        /// Output file (default: standard output).
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
}

pub fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Check { files, json, quiet } => check(&files, json, quiet),
        Command::Segments { file, json } => segments(&file, json),
        Command::Sample { part, output } => {
            let text = feedopt::samples::generate(part);
            match output {
                Some(o) => io::write_atomically(&o, text.as_bytes())?,
                None => {
                    let mut so = std::io::stdout().lock();
                    so.write_all(text.as_bytes())?;
                    so.flush()?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Passes {
            file,
            json,
            svg,
            svg_level,
            job,
            classes,
            lenient,
        } => passes::run(&passes::Args {
            lenient,
            file: &file,
            json,
            svg: svg.as_deref(),
            svg_level,
            job: job.as_deref(),
            classes: &classes,
        }),
        Command::Simulate {
            machine,
            program,
            trajectory,
            feed_percent,
            programmed,
            out,
            seed,
            summary_json,
            pass_ids,
        } => simulate::run(&simulate::Args {
            machine: &machine,
            program: &program,
            trajectory: trajectory.as_deref(),
            feed_percent,
            programmed,
            out: &out,
            seed,
            summary_json,
            pass_ids: &pass_ids,
        }),
        Command::Rewrite {
            file,
            feed_scale,
            set_feed,
            output,
        } => rewrite(&file, feed_scale, &set_feed, output.as_deref()),
    }
}

/// A program read, parsed and interpreted.
pub(crate) struct Loaded {
    pub(crate) name: String,
    pub(crate) program: Program,
    pub(crate) interp: Interpretation,
}

impl Loaded {
    pub(crate) fn read(path: &std::path::Path) -> Result<Loaded> {
        Self::read_with(path, &interp::Settings::default())
    }

    pub(crate) fn read_with(path: &std::path::Path, settings: &interp::Settings) -> Result<Loaded> {
        let (name, bytes) = io::read_input(path)?;
        let program = syntax::parse(&bytes);
        let interp = interp::interpret(&program, settings);
        Ok(Loaded {
            name,
            program,
            interp,
        })
    }

    fn diagnostics(&self) -> impl Iterator<Item = &Diagnostic> {
        self.program
            .diagnostics()
            .iter()
            .chain(self.interp.diagnostics.iter())
    }

    pub(crate) fn has_errors(&self) -> bool {
        self.diagnostics().any(Diagnostic::is_error)
    }
}

fn check(files: &[PathBuf], json: bool, quiet: bool) -> Result<ExitCode> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let (mut errors, mut warnings, mut bad_files) = (0usize, 0usize, 0usize);
    for path in files {
        let l = Loaded::read(path)?;
        let mut file_has_error = false;
        for d in l.diagnostics() {
            if d.is_error() {
                errors += 1;
                file_has_error = true;
            } else {
                warnings += 1;
                if quiet {
                    continue;
                }
            }
            if json {
                let v = serde_json::json!({
                    "file": l.name,
                    "line": d.span.line,
                    "col": d.span.col,
                    "severity": d.severity,
                    "message": d.message,
                });
                writeln!(out, "{v}")?;
            } else {
                writeln!(out, "{}", d.render(&l.name, l.program.source()))?;
            }
        }
        bad_files += usize::from(file_has_error);
    }
    out.flush()?;
    eprintln!(
        "checked {} file{}: {errors} error{}, {warnings} warning{}{}",
        files.len(),
        if files.len() == 1 { "" } else { "s" },
        if errors == 1 { "" } else { "s" },
        if warnings == 1 { "" } else { "s" },
        if bad_files > 0 {
            format!(
                " ({bad_files} file{} with errors)",
                if bad_files == 1 { "" } else { "s" }
            )
        } else {
            String::new()
        }
    );
    Ok(if errors > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

pub(crate) fn print_diagnostics(l: &Loaded) {
    for d in l.diagnostics() {
        eprintln!("{}", d.render(&l.name, l.program.source()));
    }
}

fn segment_json(s: &Segment) -> serde_json::Value {
    let mut v = serde_json::json!({
        "line": s.line(),
        "kind": s.kind,
        "start": s.start,
        "end": s.end,
        "feed_mm_min": s.feed_mm_min,
    });
    if let Some(a) = s.arc {
        let o = v.as_object_mut().expect("built as an object");
        o.insert("center".into(), serde_json::json!(a.center));
        o.insert("radius_mm".into(), serde_json::json!(a.radius_mm));
        o.insert("ccw".into(), serde_json::json!(a.ccw));
        o.insert("plane".into(), serde_json::json!(a.plane));
        o.insert("turns".into(), serde_json::json!(a.turns));
    }
    v
}

fn segments(path: &std::path::Path, json: bool) -> Result<ExitCode> {
    let l = Loaded::read(path)?;
    print_diagnostics(&l);
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    if !json {
        writeln!(
            out,
            "{:>6} {:<5} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
            "line", "kind", "x0_mm", "y0_mm", "z0_mm", "x1_mm", "y1_mm", "z1_mm", "feed_mm_min"
        )?;
    }
    for s in &l.interp.segments {
        if json {
            writeln!(out, "{}", segment_json(s))?;
        } else {
            let kind = match s.kind {
                interp::SegmentKind::Rapid => "rapid",
                interp::SegmentKind::Line => "line",
                interp::SegmentKind::Arc if s.arc.is_some_and(|a| a.ccw) => "ccw",
                interp::SegmentKind::Arc => "cw",
            };
            let feed = s.feed_mm_min.map_or("-".to_string(), |f| format!("{f:.1}"));
            writeln!(
                out,
                "{:>6} {:<5} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10}",
                s.line(),
                kind,
                s.start[0],
                s.start[1],
                s.start[2],
                s.end[0],
                s.end[1],
                s.end[2],
                feed
            )?;
        }
    }
    out.flush()?;
    Ok(if l.has_errors() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `ID=CLASS`.
fn parse_class(s: &str) -> Result<(usize, feedopt::geom::passes::PassClass), String> {
    let (id, class) = s
        .split_once('=')
        .ok_or_else(|| format!("expected ID=CLASS, got '{s}'"))?;
    let id = id
        .trim()
        .parse()
        .map_err(|_| format!("'{id}' is not a pass id"))?;
    Ok((id, class.trim().parse()?))
}

/// `LINE=MM_PER_MIN` with a 1-based line and a positive finite feed.
fn parse_set_feed(s: &str) -> Result<(usize, f64), String> {
    let (line, feed) = s
        .split_once('=')
        .ok_or_else(|| format!("expected LINE=MM_PER_MIN, got '{s}'"))?;
    let line: usize = line
        .trim()
        .parse()
        .map_err(|_| format!("'{line}' is not a line number"))?;
    let feed: f64 = feed
        .trim()
        .parse()
        .map_err(|_| format!("'{feed}' is not a feed in mm/min"))?;
    if line == 0 {
        return Err("line numbers start at 1".into());
    }
    if !(feed.is_finite() && feed > 0.0) {
        return Err(format!(
            "feed {feed} mm/min is not a positive finite number"
        ));
    }
    Ok((line, feed))
}

fn rewrite(
    path: &std::path::Path,
    scale: Option<f64>,
    set_feed: &[(usize, f64)],
    output: Option<&std::path::Path>,
) -> Result<ExitCode> {
    let (name, bytes) = io::read_input(path)?;
    let program = syntax::parse(&bytes);
    let out = match scale {
        Some(k) => {
            if !(k.is_finite() && k > 0.0) {
                bail!("--feed-scale must be a finite number greater than 0, got {k}");
            }
            feedopt::post::scale_feed_words(&program, k)
                .with_context(|| format!("cannot rewrite {name}"))?
        }
        None => {
            let changes: Vec<feedopt::post::FeedChange> = set_feed
                .iter()
                .map(|&(line, feed_mm_min)| feedopt::post::FeedChange {
                    line_index: line - 1,
                    feed_mm_min,
                })
                .collect();
            feedopt::post::rewrite_feeds(&program, &interp::Settings::default(), &changes)
                .with_context(|| format!("cannot rewrite {name}"))?
        }
    };
    match output {
        Some(o) => io::write_atomically(o, &out)?,
        None => {
            let mut so = std::io::stdout().lock();
            so.write_all(&out)?;
            so.flush()?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
