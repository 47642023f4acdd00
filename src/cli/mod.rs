//! Command-line interface: argument parsing (clap), file I/O, output formats, exit codes.
//!
//! Exit codes: 0 success, 1 the input has errors (diagnostics were printed), 2 the command
//! itself failed (unreadable file, bad option value).

mod io;
mod optimize;
mod passes;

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
    /// Optimize the feed along passes: a dense 1 kHz trajectory and a JSON report.
    ///
    /// Finds the passes (as `passes` does) and, for each chosen one, the fastest progress
    /// under the kinematic limits (and, once models are given, the predicted contour-error and
    /// torque bounds), by the paper's windowed sequential LP. Limits come from the machine
    /// file's `limits` section (the paper's Eq. 33–35 where it has none), then the flags.
    /// The trajectory CSV has `t_s, x_mm, y_mm, z_mm, spindle_rpm, s_mm, feed_mm_s, pass_id`;
    /// with `--pass all` the passes follow one another with time continuing, each starting at
    /// rest at its own first point (the links between them are not in the file). Progress on
    /// standard error, one line per pass.
    Optimize {
        /// G-code file (`-` for standard input).
        #[arg(long, value_name = "PART.nc")]
        program: PathBuf,
        /// A pass id (see `feedopt passes`) or `all`.
        #[arg(long, value_name = "ID|all", value_parser = optimize::parse_pass_sel)]
        pass: optimize::PassSel,
        /// Machine file (JSON); its `limits` section is read.
        #[arg(long, value_name = "MACHINE.json")]
        machine: Option<PathBuf>,
        /// Output trajectory (CSV), written atomically.
        #[arg(long, value_name = "OUT.csv")]
        trajectory: PathBuf,
        /// Output report (JSON), written atomically.
        #[arg(long, value_name = "OUT.json")]
        report: Option<PathBuf>,
        /// Feed limit V_max, mm/s.
        #[arg(long, value_name = "MM_S")]
        feed_max_mm_s: Option<f64>,
        /// Acceleration limit A_max, mm/s².
        #[arg(long, value_name = "MM_S2")]
        acc_max_mm_s2: Option<f64>,
        /// Jerk limit J_max, mm/s³.
        #[arg(long, value_name = "MM_S3")]
        jerk_max_mm_s3: Option<f64>,
        /// Spindle torque limit T_max, N·m.
        #[arg(long, value_name = "NM")]
        torque_max_nm: Option<f64>,
        /// Share of the kinematic limits the backup profile uses (0 < f ≤ 1).
        #[arg(long, value_name = "F")]
        conservative_fraction: Option<f64>,
        /// Read feed moves without a feed rate and arcs whose end radius is off, with a warning.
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
        Command::Optimize {
            program,
            pass,
            machine,
            trajectory,
            report,
            feed_max_mm_s,
            acc_max_mm_s2,
            jerk_max_mm_s3,
            torque_max_nm,
            conservative_fraction,
            lenient,
        } => optimize::run(&optimize::Args {
            program: &program,
            pass,
            machine: machine.as_deref(),
            trajectory: &trajectory,
            report: report.as_deref(),
            limits: optimize::LimitFlags {
                feed_max_mm_s,
                acc_max_mm_s2,
                jerk_max_mm_s3,
                torque_max_nm,
                conservative_fraction,
            },
            lenient,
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
