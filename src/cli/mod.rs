//! Command-line interface: argument parsing (clap), file I/O, output formats, exit codes.
//!
//! Exit codes: 0 success, 1 the input has errors (diagnostics were printed), 2 the command
//! itself failed (unreadable file, bad option value).

mod campaign;
mod check;
mod diff;
mod io;
mod learn;
mod optimize;
mod oracle;
mod passes;
mod progress;
mod repost;
mod rewrite;
mod sample;
mod segments;
mod simulate;
mod trajectory;

use anyhow::Result;
use clap::{Parser, Subcommand};
use feedopt::diag::Diagnostic;
use feedopt::interp::{self, Interpretation};
use feedopt::post::planner::ControllerKind;
use feedopt::syntax::{self, Program};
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
    Check(check::Args),
    /// List the motion segments a program makes (mm, machine coordinates).
    ///
    /// With --json, one JSON object per line per segment: `line` (1-based source line),
    /// `kind` (rapid|line|arc), `start` and `end` ([x,y,z] mm), `feed_mm_min` (null for
    /// rapids); arcs also `center` ([x,y,z] mm), `radius_mm`, `ccw`, `plane` (xy|zx|yz) and
    /// `turns`. Without --json, a table. Diagnostics go to standard error; exits 1 on an error.
    Segments(segments::Args),
    /// Find the cutting passes: Z levels, iso-contour families, classes, matching table.
    ///
    /// Prints a table of levels and passes (z, index, class, length, offset to the innermost
    /// pass of its family, closed or open, source line range, family). With --json, one
    /// object per pass per line: `id`, `level`, `z_mm`, `index`, `class`
    /// (roughing|semi_finishing|finishing|other), `length_mm`, `offset_mm`, `closed`,
    /// `first_line`, `last_line`, `family`, `family_rank`, `same_contour` and a `matching`
    /// summary. --svg writes one level's passes coloured by class, with matched sample points
    /// joined across passes.
    Passes(passes::Args),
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
    ///
    /// With --model (a store made by `feedopt learn`), each pass that has a matching table is
    /// constrained by the store's predicted contour error and torque bounds (mean + 3σ) too.
    /// With --gcode, the program is re-posted: every optimized pass's blocks get the least
    /// feed of the profile over the block (never above F_max), all else byte for byte. As a
    /// filter, `feedopt optimize --pass all - < in.nc > out.nc` reads the program from
    /// standard input and writes the re-posted program to standard output when neither
    /// --trajectory nor --gcode is given.
    Optimize(optimize::Args),
    /// The oracle yardstick: the optimizer fed by the twin's true response. Evaluation only.
    ///
    /// For each pass, runs the digital twin on the pass at several feed levels (--feeds, % of
    /// the machine's kinematic limits; by default on the kinematic-only plan of the chosen
    /// optimizer at those limits, see --run-profile), reads each log as the learning side reads any log,
    /// and keeps per constraint point (the 101 sample points a learned model has) the
    /// measured peak contour error and torque against the feed there. The oracle
    /// interpolates them linearly in feed, never falling (σ = 0, or the spread of --repeats
    /// runs per level), and takes the place of the learned model in the optimizer; the cycle
    /// time it reaches is the yardstick for "close to optimal". The oracle is exact only at
    /// its points and feeds, so the optimized trajectory is then run on the twin
    /// (--confirm-runs times) and the measured maximum contour error and torque are reported
    /// against E_max and T_max of the pass's class: the yardstick counts only where the twin
    /// confirms it ("ok"). With one run per level the twin's noise (σ ≈ 1.5 µm in a
    /// point's peak on the sample finishing passes) often breaks that by a few µm; with
    /// --repeats 3 the optimizer keeps mean + 3σ of the repeats, as a learned model's bound.
    ///
    /// It is for evaluating the optimizer and the learning, never for machining: a real
    /// machine has no oracle. Prints one line per pass on standard error while it runs and a
    /// table on standard output; --report writes per pass `id`, `oracle_cycle_time_s`,
    /// `conservative_cycle_time_s`, `kinematic_only_cycle_time_s`, the twin's
    /// `max_contour_error_um` and `max_torque_nm`, their `contour_error_ratio` and
    /// `torque_ratio` to the limits, `within_limits`, the runs and the compute time;
    /// --trajectory the oracle-optimized 1 kHz trajectories. Both are written atomically.
    Oracle(oracle::Args),
    /// Write one of the three sample parts (like the paper's Fig. 9) as G-code.
    ///
    /// `airfoil` (NACA profile), `tensile` (dog-bone test specimen) or `gear` (spur gear):
    /// 1/8" two-flute flat endmill, three levels at Z −1.5, −3.0, −4.5, six iso-contour passes
    /// per level (2 roughing, 2 semi-finishing, 2 finishing). The output is the same on every
    /// run and machine; `samples/NAME.nc` is this command's output.
    Sample(sample::Args),
    /// After a level is cut: learn from its logs and re-post the passes still to come.
    ///
    /// Adds each log (the pass from its name: `pass_<id>.csv`, or `pass_<id>/log.csv` as
    /// `feedopt campaign` writes it; a DIR stands for the logs in it) to the model store
    /// (created if absent; a log already in it is skipped), and fits the F words of every pass
    /// after the last one logged to the controller's own motion under the store's model (the
    /// feed each point allows by the learned bounds; see `optimize --help`). A pass whose fit
    /// plans no faster on the controller keeps the program's feeds. Writes the program with
    /// those passes' F words re-posted (all else byte for byte) and the updated store, both
    /// atomically, and prints each pass's planned time on the controller model.
    /// With --batch, a JSON list of {"program", "model", "logs": [...], "out"} runs many
    /// programs at once, in parallel across files.
    Repost(repost::Args),
    /// The paper's experiment on the digital twin, for one part and one strategy.
    ///
    /// The protocol of Sec. 4.2: level 1 at the machine file's `conservative_fraction` of the
    /// kinematic limits (paper and nomad3: 40 %), the first pass of level 2 at 1.125 times that
    /// (45 %; level-to-level: all of level 2), every later pass optimized with the strategy's
    /// model. Each pass is executed on the twin, its log learned before the next.
    /// Writes DIR/pass_<id>/ (trajectory.csv, log.csv, model.json, feed.svg,
    /// contour_error.svg, torque.svg), DIR/cycle_time.svg and DIR/report.json (per pass,
    /// level and total: cycle time, measured maxima against the limits, violations, backups,
    /// SLP iterations, compute time, and how well the model predicted each pass before it was
    /// cut). Prints a table per pass; a progress bar on standard error while it runs.
    Campaign(campaign::CampaignArgs),
    /// The README's main command: the campaign for the three sample parts under both
    /// strategies, and the comparison table.
    ///
    /// Runs six campaigns (airfoil, tensile, gear × pass-to-pass, level-to-level) on the
    /// built-in Nomad 3 twin in parallel, then prints total machining time per part and
    /// strategy, the reduction of pass-to-pass against level-to-level (the paper: 16.4 %,
    /// 13.1 %, 12.6 %) and against the all-conservative program, measured violations, and
    /// compute time against machining time saved. Writes DIR/<part>_<strategy>/ (each a
    /// campaign directory, without the large CSV files unless --keep-csv), DIR/summary.json,
    /// DIR/total_time.svg and DIR/<part>_cycle_time.svg.
    Demo(campaign::DemoArgs),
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
    Simulate(simulate::Args),
    /// Rewrite F words, leaving every other byte of the program as it is.
    ///
    /// `--feed-scale K` multiplies every feed by K, written in the program's own number style
    /// (K = 1 gives the input back byte for byte). `--set-feed LINE=MM_PER_MIN` (repeatable)
    /// sets the feed of the block on a 1-based source line, in mm/min, converted to the
    /// program's units; blocks after it that inherited the old modal feed get it written back,
    /// and the result is re-interpreted to prove the motion unchanged but for the feeds.
    /// Writes to standard output, or atomically to `-o FILE` (a temporary file renamed into
    /// place, so a failure leaves no half-written output).
    ///
    /// `--profile TRAJ.csv --pass ID` sets the feeds of one pass from an optimizer trajectory
    /// (its `s` column, 0..1 along the pass, and `feed_mm_s`): each block gets the least feed
    /// of the profile over its extent, at most `--max-feed-mm-s` and at least `--floor-mm-s`.
    /// `--split-mm L` first splits the pass's blocks longer than L mm into exact sub-lines and
    /// sub-arcs. Pass ids are those `feedopt passes` prints.
    Rewrite(rewrite::Args),
    /// Convert a trajectory CSV into the binary form for a drive interface.
    ///
    /// Writes OUT (rows of little-endian f64, row-major: t_s, x_mm, y_mm, z_mm, spindle_rpm,
    /// then the CSV's other columns) and OUT.json, the sidecar: `format`, `dtype`, `columns`,
    /// `units`, `ts_s`, `rows`, `source_fingerprint` (FNV-1a 64 of the program's bytes) and
    /// `steps_per_mm`. The sample period is the CSV's, which must be uniform. With
    /// --steps-per-mm, appends `steps_x/y/z`: integer steps per tick, without drift.
    Trajectory(trajectory::Args),
    /// Prove two programs cut the same geometry; list feed changes and cycle times.
    ///
    /// Compares the swept paths of A and B (rapids included; a block split into sub-blocks is
    /// the same geometry) within --tol-mm. When they agree, lists each block whose feed changed
    /// (old -> new mm/min, %) and the cycle time of each program, per pass and in total, from a
    /// controller-like planner: per-axis acceleration projected on each block, junction speeds
    /// by grbl's junction-deviation rule, look-ahead from rest to rest, rapids at --rapid-mm-min.
    /// Exits 1 when the geometry differs, naming the first differing block of each as
    /// `A:line: B:line:`. --json prints one object for scripts.
    Diff(diff::Args),
    /// Add the measurement log of one pass to a model store and refit (paper Sec. 2).
    ///
    /// Reads the log (the twin's CSV with the header
    /// `t_s,x_ref_mm,y_ref_mm,z_ref_mm,x_mm,y_mm,z_mm,spindle_torque_nm,spindle_rpm`,
    /// or any logger's CSV through --mapping), locates every
    /// sample on the pass, computes contour error (distance from the measured position to the
    /// pass, µm) and feed, reduces them to the 501 augmented training points, adds them to the
    /// store (created when MODEL.json does not exist, written atomically) and prints the fit of
    /// the pass's models: noise σ_η (Eq. 9–10), the replay of past logs, and per sample point
    /// the training rows, RMS residuals and weights. Rows dropped from the log (NaN, gaps,
    /// off the pass) are reported; a log of the wrong pass or part is refused.
    Learn(learn::LearnArgs),
    /// Predict contour error and spindle torque with 3σ bounds along one pass.
    ///
    /// One row per sample point of the pass (the 101 points s*_j of the innermost contour
    /// matched onto it, by arc length along the pass): the predicted mean, σ and bound
    /// mean + 3σ (Eq. 14) of contour error (µm) and torque (N·m) at the given feed. With
    /// --json, one object per point, with the derivatives with respect to feed (per mm/s).
    Predict(learn::PredictArgs),
}

/// `grbl` or `linuxcnc`, for every subcommand's `--controller`.
fn parse_controller(s: &str) -> Result<ControllerKind, String> {
    ControllerKind::parse(s).ok_or_else(|| format!("expected `grbl` or `linuxcnc`, got `{s}`"))
}

/// `pass-to-pass` or `level-to-level`, for every subcommand's `--strategy`.
fn parse_strategy(s: &str) -> Result<feedopt::learn::Strategy, String> {
    s.parse()
}

/// Parses the command line and runs the subcommand, each in its own module.
pub fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Check(a) => check::run(&a),
        Command::Segments(a) => segments::run(&a),
        Command::Sample(a) => sample::run(&a),
        Command::Passes(a) => passes::run(&a),
        Command::Repost(a) => repost::run(&a),
        Command::Campaign(a) => campaign::campaign(&a),
        Command::Demo(a) => campaign::demo(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Optimize(a) => optimize::run(&a),
        Command::Oracle(a) => oracle::run(&a),
        Command::Rewrite(a) => rewrite::run(&a),
        Command::Trajectory(a) => trajectory::run(&a),
        Command::Learn(a) => learn::learn(&a),
        Command::Predict(a) => learn::predict(&a),
        Command::Diff(a) => diff::run(&a),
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

    pub(crate) fn diagnostics(&self) -> impl Iterator<Item = &Diagnostic> {
        self.program
            .diagnostics()
            .iter()
            .chain(self.interp.diagnostics.iter())
    }

    pub(crate) fn has_errors(&self) -> bool {
        self.diagnostics().any(Diagnostic::is_error)
    }
}

pub(crate) fn print_diagnostics(l: &Loaded) {
    for d in l.diagnostics() {
        eprintln!("{}", d.render(&l.name, l.program.source()));
    }
}

/// The subcommand of `feedopt ARGS…` (without the program name), or clap's error.
#[cfg(test)]
fn parse(args: &[&str]) -> Result<Command, clap::Error> {
    Cli::try_parse_from(std::iter::once("feedopt").chain(args.iter().copied())).map(|c| c.command)
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// The arguments each subcommand's struct names (in `conflicts_with`, `requires`, groups)
    /// exist: clap checks that only when the subcommand runs, so every one is checked here.
    #[test]
    fn every_subcommand_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    /// `feedopt COMMAND --help` explains every option: none is listed without a help text.
    #[test]
    fn every_option_has_a_help_text() {
        let cli = Cli::command();
        let mut missing = Vec::new();
        for cmd in cli.get_subcommands() {
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if id != "help" && id != "version" && arg.get_help().is_none() {
                    missing.push(format!("{} {id}", cmd.get_name()));
                }
            }
        }
        assert!(missing.is_empty(), "options without help: {missing:?}");
    }
}
