//! The library's entry points: a program re-posted for its machine in one call, and one pass
//! optimized by the chosen optimizer.
//!
//! ```text
//! Part::parse(bytes)          parse, interpret, find the passes
//!   Part::model(store, tool)  the learned store checked against the part's geometry
//! optimize_program(part, machine, model, settings) -> Reposted
//!   per chosen pass: the model's caps -> post::fit  (F words for the controller)
//!                    optimize(pass, …)              (dense trajectory, when asked)
//! ```
//!
//! The CLI's `optimize` and `repost` and the campaign all go through here; nothing in this
//! module reads or writes files.

use crate::geom::passes::{self, Analysis, Pass, PassError, PassSettings};
use crate::interp::{self, Interpretation};
use crate::learn::{Geometry, LearnError, LearnSettings, Log, PassPredictor, Predictor, Store};
use crate::limits::{Limits, LimitsError};
use crate::optim::{self, OptimError, OptimSettings, PassResult};
use crate::post::fit::{FeedCaps, FitError, FitSettings, ProgramFit, fit_program};
use crate::post::planner::{ControllerKind, PlanError, PlannerSettings};
use crate::syntax::{self, Program};

/// Which optimizer plans a pass's dense trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Optimizer {
    /// The cap planner (`optim::caps`): the model's feed cap per point, then the time-optimal
    /// jerk-limited profile under the caps; fast. "Backups" count the points where the model allowed no
    /// feed (they get the conservative feed).
    #[default]
    Caps,
    /// The paper's windowed SLP (`optim::optimize_pass`), its LPs by the active-set solver.
    /// "Backups" count the windows that fell back to the backup profile.
    Slp,
    /// Both, per pass: the cap planner's plan and the SLP's, and the better of the two
    /// ([`better`]: within the kinematic limits, then within the model's bounds, then the
    /// faster); costs the compute of both.
    Best,
}

impl Optimizer {
    /// `caps` or `slp`, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Optimizer::Caps => "caps",
            Optimizer::Slp => "slp",
            Optimizer::Best => "best",
        }
    }
}

/// One pass optimized.
#[derive(Debug, Clone)]
pub struct Optimized {
    pub result: PassResult,
    /// SLP: windows that used the backup profile; caps: points where the model allowed no
    /// feed above the conservative one.
    pub backups: usize,
    /// The optimizer whose plan this is (`Caps` or `Slp`; with [`Optimizer::Best`], the
    /// one chosen).
    pub by: Optimizer,
}

/// Share above a kinematic limit, or above the model's bound, a plan may have and still count
/// as within it (the campaign's 1 % for executing a trajectory).
pub const WITHIN_TOL: f64 = 0.01;

/// Whether `r` holds every kinematic limit (by its exact check, within [`WITHIN_TOL`]).
pub fn within_kinematics(r: &PassResult) -> bool {
    r.check.max_ratio.kinematic() <= 1.0 + WITHIN_TOL
}

/// Whether `r` keeps the model's contour-error and torque bounds (its exact check, within
/// [`WITHIN_TOL`]; always without a model).
pub fn within_model(r: &PassResult) -> bool {
    let m = &r.check.max_ratio;
    m.contour_error <= 1.0 + WITHIN_TOL && m.torque <= 1.0 + WITHIN_TOL
}

/// The better of two plans of one pass: one within the kinematic limits over one that is not,
/// then one within the model's bounds over one that is not, then the faster (on a tie, `a`).
/// The result's compute time is both plans' together: it took both to choose.
pub fn better(a: Optimized, b: Optimized) -> Optimized {
    let key = |o: &Optimized| {
        (
            !within_kinematics(&o.result),
            !within_model(&o.result),
            o.result.cycle_time_s,
        )
    };
    let (ka, kb) = (key(&a), key(&b));
    let compute_s = a.result.compute_time_s + b.result.compute_time_s;
    let lp_s = a.result.lp_time_s + b.result.lp_time_s;
    let mut chosen = if kb.partial_cmp(&ka) == Some(std::cmp::Ordering::Less) {
        b
    } else {
        a
    };
    chosen.result.compute_time_s = compute_s;
    chosen.result.lp_time_s = lp_s;
    chosen
}

/// Optimizes `pass` under `limits` (and, with a predictor, its learned contour-error and torque
/// bounds) by `optimizer`. `settings` are the SLP's; the cap planner takes only its sampling
/// time.
pub fn optimize(
    pass: &Pass,
    limits: &Limits,
    predictor: Option<&dyn Predictor>,
    optimizer: Optimizer,
    settings: &OptimSettings,
) -> Result<Optimized, OptimError> {
    let (result, backups) = match optimizer {
        Optimizer::Best => {
            let caps = optimize(pass, limits, predictor, Optimizer::Caps, settings)?;
            // An SLP that gives up (its iteration budget, say) leaves the cap planner's plan.
            return Ok(
                match optimize(pass, limits, predictor, Optimizer::Slp, settings) {
                    Ok(slp) => better(caps, slp),
                    Err(_) => caps,
                },
            );
        }
        Optimizer::Caps => optim::caps::optimize_caps(
            &pass.path,
            pass.z_mm,
            pass.class,
            limits,
            predictor,
            settings.ts_s,
        )?,
        Optimizer::Slp => {
            let r = optim::optimize_pass(
                &pass.path, pass.z_mm, pass.class, limits, predictor, settings,
            )?;
            let b = r.backups();
            (r, b)
        }
    };
    Ok(Optimized {
        result,
        backups,
        by: optimizer,
    })
}

/// Why a program could not be optimized.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Limits(#[from] LimitsError),
    #[error(transparent)]
    Controller(#[from] PlanError),
    #[error("machine file is not JSON: {0}")]
    MachineJson(String),
    #[error("{errors} error(s) in the program, the first at line:col {first}")]
    Program { errors: usize, first: String },
    #[error(transparent)]
    Passes(#[from] PassError),
    #[error("pass {pass} does not exist: the program has {count} passes")]
    NoSuchPass { pass: usize, count: usize },
    #[error(
        "the program's comments give no tool diameter, which the model's features need: give one"
    )]
    NoToolDiameter,
    #[error("the tool diameter must be a positive number of mm, got {0}")]
    ToolDiameter(f64),
    #[error(transparent)]
    Learn(#[from] LearnError),
    #[error("model of pass {pass}: {source}")]
    Model { pass: usize, source: LearnError },
    #[error(transparent)]
    Store(#[from] crate::learn::StoreError),
    #[error("pass {pass}: {source}")]
    Optimize { pass: usize, source: OptimError },
    #[error("pass {pass}: {source}")]
    Caps { pass: usize, source: FitError },
    #[error(transparent)]
    Fit(#[from] FitError),
}

/// The machine a program runs on: its limits and its controller.
#[derive(Debug, Clone)]
pub struct Machine {
    pub limits: Limits,
    pub planner: PlannerSettings,
    /// What the machine file left out and took by default, to tell the user.
    pub notes: Vec<String>,
}

impl Default for Machine {
    /// The paper's limits and grbl's defaults.
    fn default() -> Machine {
        Machine {
            limits: Limits::default(),
            planner: PlannerSettings::for_controller(ControllerKind::default()),
            notes: Vec::new(),
        }
    }
}

impl Machine {
    /// The `limits` and `controller` sections of a machine file (see README); `controller`
    /// replaces the file's controller kind.
    pub fn from_json(
        text: &str,
        controller: Option<ControllerKind>,
    ) -> Result<Machine, PipelineError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| PipelineError::MachineJson(e.to_string()))?;
        Machine::from_value(&v, controller)
    }

    /// As [`Machine::from_json`], from parsed JSON.
    pub fn from_value(
        v: &serde_json::Value,
        controller: Option<ControllerKind>,
    ) -> Result<Machine, PipelineError> {
        let m = Limits::read_machine_json(v)?;
        let planner = PlannerSettings::from_machine_json(v, controller)?;
        Ok(Machine {
            notes: m.defaults_note().into_iter().collect(),
            limits: m.limits,
            planner,
        })
    }
}

/// A program read for optimization: parsed, interpreted, its passes found.
#[derive(Debug)]
pub struct Part {
    pub program: Program,
    pub interp: Interpretation,
    pub analysis: Analysis,
}

impl Part {
    /// Parses and interprets `bytes` (G-code) and finds the passes. A program with errors
    /// (see [`Interpretation::diagnostics`]) is refused with the first of them.
    pub fn parse(bytes: &[u8], settings: &interp::Settings) -> Result<Part, PipelineError> {
        let program = syntax::parse(bytes);
        let interp = interp::interpret(&program, settings);
        Part::new(program, interp, &PassSettings::default())
    }

    /// A part from a program already interpreted (its diagnostics already shown, say).
    pub fn new(
        program: Program,
        interp: Interpretation,
        settings: &PassSettings,
    ) -> Result<Part, PipelineError> {
        let errors: Vec<_> = interp.diagnostics.iter().filter(|d| d.is_error()).collect();
        if let Some(first) = errors.first() {
            return Err(PipelineError::Program {
                errors: errors.len(),
                first: format!("{}:{}: {}", first.span.line, first.span.col, first.message),
            });
        }
        let analysis = passes::analyze(&interp.segments, settings)?;
        Ok(Part {
            program,
            interp,
            analysis,
        })
    }

    /// The tool diameter for the model's features: `given`, else the program's tool comment.
    pub fn tool_diameter_mm(&self, given: Option<f64>) -> Result<f64, PipelineError> {
        let d = given
            .or_else(|| crate::geom::features::tool_diameter_of_program(&self.program))
            .ok_or(PipelineError::NoToolDiameter)?;
        if !(d.is_finite() && d > 0.0) {
            return Err(PipelineError::ToolDiameter(d));
        }
        Ok(d)
    }

    /// The part's geometry for learning (matching tables, features) with the tool `given`
    /// or named by the program.
    pub fn geometry(&self, tool_diameter_mm: Option<f64>) -> Result<Geometry<'_>, PipelineError> {
        let d = self.tool_diameter_mm(tool_diameter_mm)?;
        Ok(Geometry::new(&self.analysis, &Default::default(), d)?)
    }

    /// A model store (JSON, as `feedopt learn` writes it), checked against this part.
    pub fn model(
        &self,
        store_json: &str,
        tool_diameter_mm: Option<f64>,
    ) -> Result<Model<'_>, PipelineError> {
        let geometry = self.geometry(tool_diameter_mm)?;
        let store = Store::from_json(store_json, &geometry)?;
        Ok(Model { store, geometry })
    }

    /// A new, empty model store for this part.
    pub fn new_model(
        &self,
        tool_diameter_mm: Option<f64>,
        settings: LearnSettings,
        strategy: crate::learn::Strategy,
    ) -> Result<Model<'_>, PipelineError> {
        let geometry = self.geometry(tool_diameter_mm)?;
        let store = Store::new(&geometry, settings, strategy)?;
        Ok(Model { store, geometry })
    }
}

/// A model store with the geometry of the part it is for.
#[derive(Debug)]
pub struct Model<'a> {
    pub store: Store,
    pub geometry: Geometry<'a>,
}

impl Model<'_> {
    /// Learns from the measurement log of `pass` (see [`Store::add_log`]).
    pub fn add_log(&mut self, pass: usize, log: &Log, source: &str) -> Result<(), LearnError> {
        self.store
            .add_log(&self.geometry, pass, log, source)
            .map(|_| ())
    }

    /// The predictor of `pass`; `None` when the pass belongs to no iso-contour family (it has
    /// no matching table, so only the kinematic limits apply to it).
    pub fn predictor(&self, pass: usize) -> Result<Option<PassPredictor>, LearnError> {
        if self.geometry.table_of(pass).is_none() {
            return Ok(None);
        }
        self.store.predictor(&self.geometry, pass).map(Some)
    }
}

/// The passes a call works on.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Passes {
    #[default]
    All,
    /// These pass ids.
    Only(Vec<usize>),
    /// Every pass after this one (the passes still to cut once it is cut).
    After(usize),
}

/// What [`optimize_program`] does.
#[derive(Debug, Clone)]
pub struct Settings {
    pub passes: Passes,
    /// Re-post the passes' F words for the machine's controller. Default true.
    pub gcode: bool,
    /// Also plan each pass as a dense trajectory by `optimizer`. Default false.
    pub trajectories: bool,
    pub optimizer: Optimizer,
    pub optim: OptimSettings,
    /// The fit's settings; its `max_feed_mm_s` is replaced by the machine's F_max.
    pub fit: FitSettings,
    /// The interpretation the part was read with (the re-posted program is checked with it).
    pub interp: interp::Settings,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings {
            passes: Passes::All,
            gcode: true,
            trajectories: false,
            optimizer: Optimizer::Caps,
            optim: OptimSettings::default(),
            fit: FitSettings::default(),
            interp: interp::Settings::default(),
        }
    }
}

/// One pass's trajectory, when asked for.
#[derive(Debug, Clone)]
pub struct PassOutcome {
    pub id: usize,
    pub optimized: Optimized,
    /// Whether the learned model constrained the pass (false: kinematic limits only).
    pub modelled: bool,
}

/// A program re-posted.
#[derive(Debug)]
pub struct Reposted {
    /// The F words fitted to the controller and the re-posted text (with
    /// [`Settings::gcode`]).
    pub fit: Option<ProgramFit>,
    /// The passes' dense trajectories (with [`Settings::trajectories`]), in pass order.
    pub passes: Vec<PassOutcome>,
    /// Passes in the selection that no model constrained, though a model was given (they
    /// belong to no iso-contour family).
    pub unmodelled: Vec<usize>,
}

impl Reposted {
    /// The re-posted program, when it was asked for.
    pub fn text(&self) -> Option<&[u8]> {
        self.fit.as_ref().map(|f| f.text.as_slice())
    }

    /// The report (JSON) of `feedopt optimize --report`: the limits, per pass the trajectory's
    /// figures (with [`Settings::trajectories`], else null), and the controller's planned times
    /// (with [`Settings::gcode`], else null).
    pub fn report_json(&self, program: &str, part: &Part, machine: &Machine) -> serde_json::Value {
        let passes: Option<Vec<serde_json::Value>> = (!self.passes.is_empty()).then(|| {
            self.passes
                .iter()
                .map(|o| pass_json(&part.analysis.passes[o.id], &o.optimized.result))
                .collect()
        });
        serde_json::json!({
            "program": program,
            "limits": machine.limits,
            "passes": passes,
            "controller": self.fit.as_ref().map(|f| fit_json(f, &machine.planner)),
        })
    }
}

/// The controller's side of a report: the planner and the planned times.
pub fn fit_json(f: &ProgramFit, planner: &PlannerSettings) -> serde_json::Value {
    serde_json::json!({
        "planner": planner.to_json(),
        "baseline_time_s": f.baseline_total_s,
        "reposted_time_s": f.reposted_total_s,
        "clamped_blocks": f.clamped_blocks,
        "blocks_split": f.blocks_split,
        "sub_blocks": f.sub_blocks,
        "passes": f.passes,
        "excesses": f.excesses,
    })
}

/// One pass's trajectory in a report: times, windows by status, the check's ratios.
pub fn pass_json(pass: &Pass, r: &PassResult) -> serde_json::Value {
    let mut status = serde_json::Map::new();
    for w in &r.windows {
        let key = serde_json::to_value(w.status)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        let e = status.entry(key).or_insert(serde_json::json!(0));
        *e = serde_json::json!(e.as_u64().unwrap_or(0) + 1);
    }
    serde_json::json!({
        "id": pass.id,
        "class": pass.class,
        "length_mm": pass.path.length(),
        "cycle_time_s": r.cycle_time_s,
        "compute_time_s": r.compute_time_s,
        "lp_time_s": r.lp_time_s,
        "windows": r.windows.len(),
        "window_status": status,
        "slp_iterations": r.slp_iterations(),
        "backups": r.backups(),
        "max_ratio": r.check.max_ratio,
        "violations": r.check.violations,
        "monotone": r.check.monotone,
        "end_error_mm": r.check.end_error_mm,
        "window_records": r.windows,
    })
}

/// The ids `passes` selects in `part`.
pub fn select(part: &Part, passes: &Passes) -> Result<Vec<usize>, PipelineError> {
    let count = part.analysis.passes.len();
    Ok(match passes {
        Passes::All => (0..count).collect(),
        Passes::After(last) => (last.saturating_add(1)..count).collect(),
        Passes::Only(ids) => {
            if let Some(&pass) = ids.iter().find(|&&id| id >= count) {
                return Err(PipelineError::NoSuchPass { pass, count });
            }
            ids.clone()
        }
    })
}

/// Re-posts `part` for `machine`: the F words of the chosen passes fitted to the controller's
/// own motion under the model's learned bounds (or the kinematic limits alone without a model,
/// then never above the program's own feeds unless [`FitSettings::raise_feeds`]), and, when
/// asked, each pass's dense trajectory. See [`optimize_program_with`] for progress.
pub fn optimize_program(
    part: &Part,
    machine: &Machine,
    model: Option<&Model>,
    settings: &Settings,
) -> Result<Reposted, PipelineError> {
    optimize_program_with(part, machine, model, settings, &mut |_, _, _| {})
}

/// As [`optimize_program`], calling `on_pass(outcome, done, total)` after each pass's
/// trajectory.
pub fn optimize_program_with(
    part: &Part,
    machine: &Machine,
    model: Option<&Model>,
    settings: &Settings,
    on_pass: &mut dyn FnMut(&PassOutcome, usize, usize),
) -> Result<Reposted, PipelineError> {
    let ids = select(part, &settings.passes)?;
    let mut predictors = Vec::with_capacity(ids.len());
    let mut unmodelled = Vec::new();
    for &id in &ids {
        let p = match model {
            Some(m) => m
                .predictor(id)
                .map_err(|source| PipelineError::Model { pass: id, source })?,
            None => None,
        };
        if model.is_some() && p.is_none() {
            unmodelled.push(id);
        }
        predictors.push(p);
    }
    let mut outcomes = Vec::new();
    if settings.trajectories {
        for (k, (&id, p)) in ids.iter().zip(&predictors).enumerate() {
            let pass = &part.analysis.passes[id];
            let predictor = p.as_ref().map(|p| p as &dyn Predictor);
            let optimized = optimize(
                pass,
                &machine.limits,
                predictor,
                settings.optimizer,
                &settings.optim,
            )
            .map_err(|source| PipelineError::Optimize { pass: id, source })?;
            let outcome = PassOutcome {
                id,
                optimized,
                modelled: p.is_some(),
            };
            on_pass(&outcome, k + 1, ids.len());
            outcomes.push(outcome);
        }
    }
    let fit = if settings.gcode {
        Some(fit(part, machine, &ids, &predictors, settings)?)
    } else {
        None
    };
    Ok(Reposted {
        fit,
        passes: outcomes,
        unmodelled,
    })
}

/// The F words of the passes `ids` fitted to the controller under each one's caps.
fn fit(
    part: &Part,
    machine: &Machine,
    ids: &[usize],
    predictors: &[Option<PassPredictor>],
    settings: &Settings,
) -> Result<ProgramFit, PipelineError> {
    let mut caps = Vec::with_capacity(ids.len());
    for (&id, p) in ids.iter().zip(predictors) {
        let pass = &part.analysis.passes[id];
        caps.push(match p {
            Some(p) => Some(
                FeedCaps::for_pass(p, &machine.limits, pass.class)
                    .map_err(|source| PipelineError::Caps { pass: id, source })?,
            ),
            None => None,
        });
    }
    let passes: Vec<(&Pass, Option<&FeedCaps>)> = ids
        .iter()
        .zip(&caps)
        .map(|(&id, c)| (&part.analysis.passes[id], c.as_ref()))
        .collect();
    let fit = FitSettings {
        max_feed_mm_s: machine.limits.feed_mm_s,
        ..settings.fit
    };
    Ok(fit_program(
        &part.program,
        &settings.interp,
        &part.interp.segments,
        &passes,
        &machine.planner,
        &fit,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(feed_mm_min: f64) -> Vec<u8> {
        let mut s = String::from("G21 G90 G17\nM3 S10000\nG0 X0 Y0 Z5\nG1 Z-1 F100\n");
        for (x, y) in [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0)] {
            s.push_str(&format!("G1 X{x} Y{y} F{feed_mm_min}\n"));
        }
        s.push_str("G0 Z5\nM2\n");
        s.into_bytes()
    }

    #[test]
    fn a_program_with_errors_is_refused_with_the_first() {
        let e = Part::parse(b"G1 X1 Q\nM2\n", &Default::default()).unwrap_err();
        assert!(matches!(e, PipelineError::Program { .. }), "{e}");
    }

    #[test]
    fn selecting_a_pass_that_does_not_exist_names_it() {
        let part = Part::parse(&square(300.0), &Default::default()).unwrap();
        let n = part.analysis.passes.len();
        let e = select(&part, &Passes::Only(vec![n + 3])).unwrap_err();
        assert!(e.to_string().contains(&format!("pass {}", n + 3)), "{e}");
        assert_eq!(
            select(&part, &Passes::After(n)).unwrap(),
            Vec::<usize>::new()
        );
    }

    #[test]
    fn without_a_model_the_program_is_never_slower_and_asked_trajectories_come_back() {
        let part = Part::parse(&square(300.0), &Default::default()).unwrap();
        let settings = Settings {
            trajectories: true,
            ..Settings::default()
        };
        let mut seen = 0;
        let out = optimize_program_with(
            &part,
            &Machine::default(),
            None,
            &settings,
            &mut |_, done, total| {
                seen += 1;
                assert!(done <= total);
            },
        )
        .unwrap();
        assert_eq!(seen, part.analysis.passes.len());
        assert_eq!(out.passes.len(), part.analysis.passes.len());
        let f = out.fit.as_ref().unwrap();
        assert!(f.reposted_total_s <= f.baseline_total_s * (1.0 + 1e-9));
        assert!(out.text().is_some_and(|t| !t.is_empty()));
        assert!(out.passes.iter().all(|p| !p.modelled));
    }

    #[test]
    fn the_better_plan_holds_the_limits_first_and_then_is_the_faster() {
        let part = Part::parse(&square(300.0), &Default::default()).unwrap();
        let pass = &part.analysis.passes[0];
        let (limits, set) = (Limits::default(), OptimSettings::default());
        let plan = |o| optimize(pass, &limits, None, o, &set).unwrap();
        let (caps, slp, best) = (
            plan(Optimizer::Caps),
            plan(Optimizer::Slp),
            plan(Optimizer::Best),
        );
        assert_eq!((caps.by, slp.by), (Optimizer::Caps, Optimizer::Slp));
        let (tc, ts) = (caps.result.cycle_time_s, slp.result.cycle_time_s);
        assert_eq!(best.result.cycle_time_s, tc.min(ts));
        assert_eq!(
            best.by,
            if ts < tc {
                Optimizer::Slp
            } else {
                Optimizer::Caps
            }
        );
        // Within the kinematic limits first, then within the model's bounds, then faster.
        let (mut fast, mut slow) = (caps.clone(), slp.clone());
        fast.result.cycle_time_s = 1.0;
        slow.result.cycle_time_s = 100.0;
        fast.result.check.max_ratio.jerk_x = 1.5;
        assert_eq!(better(fast.clone(), slow.clone()).by, Optimizer::Slp);
        fast.result.check.max_ratio.jerk_x = 1.0;
        fast.result.check.max_ratio.torque = 1.2;
        assert_eq!(better(fast.clone(), slow.clone()).by, Optimizer::Slp);
        slow.result.check.max_ratio.contour_error = 1.3;
        assert_eq!(better(fast.clone(), slow.clone()).by, Optimizer::Caps);
        fast.result.check.max_ratio.torque = 1.0 + WITHIN_TOL / 2.0;
        slow.result.check.max_ratio.contour_error = 0.5;
        let b = better(fast.clone(), slow.clone());
        assert_eq!(b.by, Optimizer::Caps);
        // Choosing took both plans' compute.
        assert_eq!(
            b.result.compute_time_s,
            fast.result.compute_time_s + slow.result.compute_time_s
        );
    }

    #[test]
    fn a_machine_file_that_is_not_json_is_refused() {
        assert!(matches!(
            Machine::from_json("{", None),
            Err(PipelineError::MachineJson(_))
        ));
        let m = Machine::from_json("{}", Some(ControllerKind::Linuxcnc)).unwrap();
        assert_eq!(m.planner.controller, ControllerKind::Linuxcnc);
    }
}
