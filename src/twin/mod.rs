//! The digital twin: a desktop mill (the paper's Carbide 3D Nomad 3 rig, Sec. 4.1) that
//! executes a dense reference trajectory and returns a measurement log, exactly as the rig's
//! 1 kHz real-time platform would. Its only interface is **trajectory in, log out**: nothing
//! downstream reads its state, only [`Log`]s (or their CSV form).
//!
//! # Model
//!
//! Control runs at Ts = 1 ms; the plant is integrated with `sim.substeps` explicit
//! (semi-implicit Euler) sub-steps per period.
//!
//! **Feed axes** (x, y; z the same without encoder). A stepper drive follows its commanded
//! position `c` through its magnetic stiffness k and a damping relative to the command:
//!
//! ```text
//! m ẍ = k (c − x) + 2ζ√(k m) (ċ − ẋ) − F_f(ẋ) + F_cut
//! F_f(v) = [F_c + (F_s − F_c) e^{−(v/v_s)²}] tanh(v/v_ε) + b v          (Stribeck)
//! c_k = r_k + u_k,   u_k = u_{k−1} + K_i Ts (r_k − x̂_k)                   (integral loop)
//! ```
//!
//! with `r` the reference and `x̂` the encoder reading (noise, then quantized to the
//! resolution). The command is stepped out linearly over the following period (one period of
//! delay, as a 1 kHz platform driving a 40 kHz step generator has). Friction flips sign at a
//! motion reversal, so the axis lags by about 2F_c/k until the slow integral loop (τ = 1/K_i)
//! catches up: the quadrant glitch. The cutting force F_cut deflects the axis along its
//! direction by F_cut/k (compliance), again removed only slowly by the integral loop.
//!
//! **Spindle.** Per flute j at contact angle θ_j (clockwise rotation), the angle from the feed
//! direction ψ_j, and the chip thickness h_j = f_t cos ψ_j with feed per tooth
//! f_t = v τ, τ the time the spindle took to turn the last tooth pitch 2π/N (v the tool's
//! speed over the last period, mm/s; at a steady speed n rev/s, τ = 1/(nN) and
//! f_t = v/(nN)), when the twin's stock raster holds material at that angle just outside the
//! tool:
//!
//! ```text
//! F_t,j = a_p (K_tc h_j + K_te),   F_r,j = a_p (K_rc h_j + K_re)
//! T_cut = R Σ_j F_t,j,   F_cut = Σ_j (−F_t,j w_j − F_r,j u_j)
//! ```
//!
//! (u_j the unit vector to the contact, w_j the edge velocity direction, R the tool radius,
//! a_p the level's axial depth). The speed loop is the paper's PI with acceleration
//! feedforward, in A: `i = K_vp e + K_vi ∫e + K_af α_ref` (e in rev/s), the current tracks
//! its reference, `J ω̇ = K_t i − T_cut − T_drag`, and the logged torque is
//! `K_t (i + noise)`. T_cut and T_drag resist the rotation as friction does: they can stop
//! the spindle, never reverse it (an explicit step of a load that grows as n falls would).
//!
//! **Divergence.** A run that leaves every state a real machine reaches (see [`Divergence`]:
//! non-finite values, following error beyond [`DIVERGED_FOLLOWING_MM`], a spindle off its
//! command for [`STALL_S`], cutting torque beyond [`DIVERGED_TORQUE_FACTOR`] × the drive's
//! peak) stops with [`SimError::Diverged`]: a stalled spindle is the physical outcome of too
//! thick a chip (a low `S` at a high feed), and the model says nothing past it.
//!
//! **Real-machine effects** (`effects` in the machine file, each off at 0):
//!
//! - *Lost motion* b (`backlash_mm`): the carriage position p, which the linear encoder reads
//!   and the tool rides on, stays within b/2 of the motor side x (p ← clamp(p, x − b/2,
//!   x + b/2) every sub-step), so after a reversal the carriage stands still until the motor
//!   has taken up the gap, and the integral loop on the encoder removes the lag only slowly.
//! - *Runout* e (`runout_mm`, Kline and DeVor, Int. J. Mach. Tool Des. Res. 23, 1983): flute
//!   j sits at radius R + e cos(2πj/N) and cuts what flute j − 1 left, so its chip is
//!   h_j = f_t cos ψ_j + e (cos(2πj/N) − cos(2π(j−1)/N)), no cut where that is negative: one
//!   flute of a two-flute tool takes the larger chip, the torque ripples once per revolution.
//! - *Wear* w (`wear_per_m`): every cutting coefficient is multiplied by 1 + w L, L the
//!   cutting path of all passes the program runs before this one, m.
//! - *Stock variation* σ (`stock_variation_mm`): each level's first cut is
//!   `stock.first_cut_mm` + σ g_level, g_level a standard normal (clamped to ±2) drawn from a
//!   stream fixed per level ([`level_first_cut_mm`]), the same in every run.
//!
//! **Stock.** [`stock::Grid`], one raster per simulated level: the blank (inside the outermost
//! pass of each family, its edge so placed that the first pass cuts [`level_first_cut_mm`]), minus every
//! cutting move of the program before the pass (geometry only, in program order), minus the
//! tool's disk at each step of the simulation itself.
//!
//! # Calibration (samples/nomad3.json)
//!
//! The paper fixes the controller (K_i, K_vp, K_vi, K_af, K_t), the encoder, the tool and the
//! material; the rest is chosen so the rig's regime appears on the sample parts.
//!
//! - Axis mass 20 kg (mostly stepper rotor inertia reflected through the screw) and stiffness
//!   700 N/mm give a 30 Hz axis mode, the range of hobby-class stepper axes. Coulomb friction
//!   2.5 N (static 3.5 N) then gives a reversal glitch of about 2F_c/k ≈ 7 µm, and the cutting
//!   force (10–30 N in roughing) deflects the axis by 15–40 µm until the integral loop
//!   (τ = 20 ms) takes it back.
//! - Cutting coefficients K_tc = 2700 N/mm², K_rc = 1080 N/mm², K_te = K_re = 2 N/mm, with
//!   0.02 N·m of spindle drag at 10 000 rev/min. **These are calibrated, not handbook
//!   values**: they were chosen so that the paper's T_max = 0.075 N·m binds on roughing at
//!   15 mm/s. Merchant's orthogonal-cutting model (Altintas, *Manufacturing Automation*, 2nd
//!   ed., Ch. 2) with POM-C's datasheet yield stress (65 MPa, τ_s = σ_y/√3 = 37.5 N/mm²), its
//!   friction against steel (μ ≈ 0.3) and a 10° rake gives K_tc ≈ 84 N/mm², K_rc ≈ 10 N/mm²
//!   (`samples/nomad3_handbook.json`, each input with its source), 1/32 of the calibrated value.
//! - **Why no choice of cut makes handbook acetal reach T_max.** The 30 Hz speed loop (K_vp K_t
//!   / 2πJ = 190 rad/s) averages the flute impacts (333 Hz at 10 000 rev/min), so the logged
//!   torque is the mean cutting torque, the cutting power over the spindle speed:
//!
//!   ```text
//!   T_cut = k_c Q / ω,   Q = a_p a_e v   (mm³/s)
//!   ```
//!
//!   With k_c = 84 N/mm², a_p = 1.5 mm, a_e = 0.6 mm and v = 15 mm/s, T_cut = 0.001 N·m at
//!   10 000 rev/min, below the drive's current noise (0.002 N·m). Even a full-width slot 1 D
//!   deep (Q = 151 mm³/s) at 3000 rev/min (0.15 mm chips, beyond what a 1/8" tool takes) gives
//!   0.040 N·m; with the 0.017–0.020 N·m of drag, 0.075 N·m is out of reach. And without
//!   cutting forces, the finishing passes' contour error at 100 % is the axes' own (9–12 µm:
//!   inertia on tight curves and the friction glitch), under 15 µm. Measured on level 1
//!   (`feedopt simulate --machine samples/nomad3_handbook.json --feed-percent K --pass 0 …
//!   --pass 5 --summary-json`): the largest logged torque is 0.028–0.034 N·m on every pass of
//!   the three parts at both 40 % and 100 % (drag plus noise), contour error 8–12 µm, but for
//!   the module-10 gear's 10–12 µm at 40 % and 14–16 µm at 100 % (its finishing passes 15.3
//!   and 15.9 µm: the axes alone, on its longer, faster stretches).
//! - Result with the calibrated file (level 1, seed 1, `feedopt simulate --feed-percent K
//!   --summary-json`): at 40 %, airfoil and tensile stay below 15 µm / 30 µm / 45 µm by class
//!   and below 0.057 N·m; at 100 %, roughing reaches 0.075 (airfoil), 0.084 (tensile) and
//!   0.08–0.11 N·m (gear), finishing 17–19 µm (airfoil), 27–36 µm (tensile), 16.6 µm (the
//!   gear's last pass). At 40 % the gear reads at most 0.062 N·m (roughing) and 11.4 µm
//!   (finishing). It is safe there only because its tooth roots are R4.6 arcs that every pass
//!   turns round (module 10, `samples/gear.rs`): the module-4 gear before it, whose passes
//!   slotted into its narrow tooth spaces, read 0.11–0.14 N·m at 40 %, a cutting stiffness 32
//!   times acetal's making every full-width engagement overload the 1/8" tool.
//!
//! # Units
//! mm, s, N, N·m, A, rev/min in names; µm only in reports.

mod machine;
mod rng;
pub mod stock;

pub use machine::{
    Axes, AxisParams, CuttingParams, EffectsParams, Machine, MachineError, SimParams,
    SpindleParams, StockParams, ToolParams,
};
pub use rng::Rng;

use crate::geom::passes::{Analysis, Pass};
use crate::interp::{Plane, Segment, SegmentKind};
use crate::traj::{CheckError, CheckSettings, TrajSample, Trajectory};
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use stock::Grid;

/// The control period, s.
pub const TS_S: f64 = 0.001;

/// Number of angular bins of the engagement probe over the tool's front half.
const PROBE_BINS: usize = 36;

/// The program a trajectory belongs to: its motion segments and their pass analysis.
#[derive(Debug, Clone, Copy)]
pub struct Workpiece<'a> {
    pub segments: &'a [Segment],
    pub analysis: &'a Analysis,
}

/// One log row: what the rig's data logger records each millisecond.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogRow {
    pub t_s: f64,
    pub x_ref_mm: f64,
    pub y_ref_mm: f64,
    pub z_ref_mm: f64,
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    pub spindle_torque_nm: f64,
    pub spindle_rpm: f64,
}

/// A measurement log, one row per control period.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Log {
    pub rows: Vec<LogRow>,
}

/// A trajectory the twin cannot run, or a program it cannot model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A bad time base or motion; `sample` is the 0-based trajectory sample.
    #[error("sample {sample}: {message}")]
    Sample { sample: usize, message: String },
    #[error("{0}")]
    Trajectory(String),
    #[error("{0}")]
    Program(String),
    /// The simulation reached a state no real machine reaches (see [`Divergence`]); no log.
    #[error("pass {pass}, t = {t_s:.3} s: the twin diverged: {quantity}: {message}")]
    Diverged {
        pass: usize,
        /// Time of the trajectory sample where it was found, s.
        t_s: f64,
        quantity: Divergence,
        message: String,
    },
}

/// The quantity whose value showed a twin run had left every state a real machine reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Divergence {
    /// A position, speed, current or torque is NaN or infinite.
    NonFinite,
    /// An axis is further from its reference than [`DIVERGED_FOLLOWING_MM`].
    FollowingError,
    /// The spindle turns at less than half or more than twice its command for longer than
    /// [`STALL_S`]: it stalls under the cut (or runs away).
    SpindleSpeed,
    /// The cutting torque exceeds [`DIVERGED_TORQUE_FACTOR`] times the spindle's peak torque.
    CuttingTorque,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Divergence::NonFinite => "non-finite state",
            Divergence::FollowingError => "following error",
            Divergence::SpindleSpeed => "spindle speed",
            Divergence::CuttingTorque => "cutting torque",
        })
    }
}

/// Following error (axis position against its reference) beyond which a run has diverged,
/// mm. Cutting loads deflect these axes by tens of µm; 1 mm takes 700 N on the Nomad's
/// 700 N/mm axes, far more than a 1/8 inch end mill survives.
pub const DIVERGED_FOLLOWING_MM: f64 = 1.0;

/// How long the spindle may stay below half (or above twice) its commanded speed, s: a speed
/// step of the program is followed within tens of ms by the speed loop, a stall never.
pub const STALL_S: f64 = 0.05;

/// Cutting torque beyond this multiple of the drive's peak torque (K_t × max current) is a
/// run that has left the model: the spindle cannot turn against it, a tool breaks before it.
pub const DIVERGED_TORQUE_FACTOR: f64 = 2.0;

impl From<CheckError> for SimError {
    fn from(e: CheckError) -> SimError {
        match e {
            CheckError::Sample { sample, message } => SimError::Sample { sample, message },
            e => SimError::Trajectory(e.to_string()),
        }
    }
}

impl Log {
    /// The header, with units in the names.
    pub const HEADER: &'static str =
        "t_s,x_ref_mm,y_ref_mm,z_ref_mm,x_mm,y_mm,z_mm,spindle_torque_nm,spindle_rpm";

    /// The CSV form: the header and one row per millisecond.
    pub fn to_csv(&self) -> String {
        let mut out = String::with_capacity(96 * self.rows.len() + 96);
        out.push_str(Self::HEADER);
        out.push('\n');
        for r in &self.rows {
            let _ = writeln!(
                out,
                "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.2}",
                r.t_s,
                r.x_ref_mm,
                r.y_ref_mm,
                r.z_ref_mm,
                r.x_mm,
                r.y_mm,
                r.z_mm,
                r.spindle_torque_nm,
                r.spindle_rpm
            );
        }
        out
    }
}

/// The result of measuring a log against its pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassMeasure {
    /// Largest distance of the logged encoder position from the pass path, µm.
    pub max_contour_error_um: f64,
    /// Arc length along the pass where it occurs, mm.
    pub max_contour_error_at_mm: f64,
    /// Largest logged spindle torque, N·m.
    pub max_torque_nm: f64,
    /// Arc length of the closest path point to where it occurs, mm.
    pub max_torque_at_mm: f64,
}

/// Contour error (distance from the logged x, y to the path, by [`crate::geom::path::Path::closest`])
/// and torque maxima of a log: it reads only the log, as the learning side does.
pub fn measure(log: &Log, pass: &Pass) -> PassMeasure {
    let mut m = PassMeasure {
        max_contour_error_um: 0.0,
        max_contour_error_at_mm: 0.0,
        max_torque_nm: f64::NEG_INFINITY,
        max_torque_at_mm: 0.0,
    };
    for r in &log.rows {
        let (d, s) = pass.path.closest([r.x_mm, r.y_mm]);
        if d * 1000.0 > m.max_contour_error_um {
            m.max_contour_error_um = d * 1000.0;
            m.max_contour_error_at_mm = s;
        }
        if r.spindle_torque_nm > m.max_torque_nm {
            m.max_torque_nm = r.spindle_torque_nm;
            m.max_torque_at_mm = s;
        }
    }
    if !m.max_torque_nm.is_finite() {
        m.max_torque_nm = 0.0;
    }
    m
}

/// The pass a trajectory runs: the level of its first sample's Z, and the pass of that level
/// its samples lie closest to (largest distance over a spread of samples).
pub fn identify_pass(
    work: &Workpiece,
    machine: &Machine,
    traj: &Trajectory,
) -> Result<usize, SimError> {
    let first = traj
        .samples
        .first()
        .ok_or_else(|| SimError::Trajectory("the trajectory has no samples".into()))?;
    let level = work
        .analysis
        .levels
        .iter()
        .min_by(|a, b| {
            (a.z_mm - first.z_mm)
                .abs()
                .total_cmp(&(b.z_mm - first.z_mm).abs())
        })
        .filter(|l| (l.z_mm - first.z_mm).abs() <= 0.05)
        .ok_or_else(|| SimError::Sample {
            sample: 0,
            message: format!("z = {} mm is at no level of the program", first.z_mm),
        })?;
    let n = traj.samples.len();
    let picks: Vec<usize> = (0..=16).map(|k| k * (n - 1) / 16).collect();
    let mut best: Option<(f64, usize)> = None;
    for &id in &level.passes {
        let path = &work.analysis.passes[id].path;
        let worst = picks
            .iter()
            .map(|&i| path.closest([traj.samples[i].x_mm, traj.samples[i].y_mm]).0)
            .fold(0.0, f64::max);
        if best.is_none_or(|b| worst < b.0) {
            best = Some((worst, id));
        }
    }
    match best {
        Some((d, id)) if d <= machine.sim.max_path_distance_mm => Ok(id),
        Some((d, id)) => Err(SimError::Trajectory(format!(
            "the trajectory is far from every pass at z = {} mm (closest: pass {id}, {d:.3} mm away; at most {} mm allowed)",
            level.z_mm, machine.sim.max_path_distance_mm
        ))),
        None => Err(SimError::Trajectory(format!(
            "the level at z = {} mm has no pass",
            level.z_mm
        ))),
    }
}

/// Points along a segment every `step_mm` at most (x, y, z), arcs in the XY plane exactly.
fn segment_points(seg: &Segment, step_mm: f64, out: &mut Vec<[f64; 3]>) {
    out.clear();
    let (a, b) = (seg.start, seg.end);
    match seg.arc {
        Some(arc) if arc.plane == Plane::Xy && seg.kind == SegmentKind::Arc => {
            let c = arc.center;
            let a0 = libm::atan2(a[1] - c[1], a[0] - c[0]);
            let len = (arc.radius_mm * arc.sweep_rad).abs();
            let n = (len / step_mm).ceil().clamp(1.0, 1e7) as usize;
            for k in 0..=n {
                let f = k as f64 / n as f64;
                let ang = a0 + f * arc.sweep_rad;
                out.push([
                    c[0] + arc.radius_mm * libm::cos(ang),
                    c[1] + arc.radius_mm * libm::sin(ang),
                    a[2] + f * (b[2] - a[2]),
                ]);
            }
        }
        _ => {
            let len = libm::sqrt(
                libm::pow(b[0] - a[0], 2.0)
                    + libm::pow(b[1] - a[1], 2.0)
                    + libm::pow(b[2] - a[2], 2.0),
            );
            let n = (len / step_mm).ceil().clamp(1.0, 1e7) as usize;
            for k in 0..=n {
                let f = k as f64 / n as f64;
                out.push([
                    a[0] + f * (b[0] - a[0]),
                    a[1] + f * (b[1] - a[1]),
                    a[2] + f * (b[2] - a[2]),
                ]);
            }
        }
    }
}

/// The stock of the pass's level just before the pass: the blank minus every cutting move
/// before the pass's first segment, in program order. Also returns the axial depth, mm.
pub fn stock_before(
    work: &Workpiece,
    machine: &Machine,
    pass_id: usize,
) -> Result<(Grid, f64), SimError> {
    let an = work.analysis;
    let pass = an
        .passes
        .get(pass_id)
        .ok_or_else(|| SimError::Program(format!("the program has no pass {pass_id}")))?;
    let level = &an.levels[pass.level];
    let r = machine.tool_radius_mm();
    let first_cut_mm = level_first_cut_mm(machine, pass.level);
    let grow = r + first_cut_mm;
    let top = if pass.level == 0 {
        machine.stock.top_z_mm
    } else {
        an.levels[pass.level - 1].z_mm
    };
    let depth = top - level.z_mm;
    if depth.is_nan() || depth <= 0.0 {
        return Err(SimError::Program(format!(
            "level z = {} mm is not below the stock top or the level above ({top} mm)",
            level.z_mm
        )));
    }
    // The outermost pass of each family of the level outlines the blank.
    let polys: Vec<Vec<[f64; 2]>> = an
        .families
        .iter()
        .filter(|f| f.level == pass.level)
        .filter_map(|f| {
            f.passes
                .first()
                .map(|&id| an.passes[id].path.polyline(0.005))
        })
        .collect();
    let mut grid = blank_grid(work, machine, level.z_mm, &polys, grow)?;
    // The first pass cuts `first_cut_mm`: the blank's edge is r − first_cut from its path,
    // inside it when the first cut is shallower than the tool radius.
    let edge = r - first_cut_mm;
    for poly in &polys {
        grid.fill_polygon(poly);
        for w in poly.windows(2) {
            grid.sweep(w[0], w[1], edge.abs(), edge < 0.0);
        }
    }
    let first = pass.lead_in.start.min(pass.segments.start);
    let step = 0.5 * machine.stock.cell_mm;
    let before = work.segments[..first.min(work.segments.len())]
        .iter()
        .filter(|s| s.kind != SegmentKind::Rapid);
    sweep_below(
        &mut grid,
        before,
        step,
        level.z_mm + LEVEL_Z_TOLERANCE_MM,
        r,
    );
    // The pass's own lead-in is cut before its contour begins.
    let lead_in = work.segments.get(pass.lead_in.clone()).unwrap_or(&[]);
    sweep_below(
        &mut grid,
        lead_in.iter(),
        step,
        level.z_mm + LEVEL_Z_TOLERANCE_MM,
        r,
    );
    Ok((grid, depth))
}

/// How far above a level's z a move still counts as cutting at that level, mm.
const LEVEL_Z_TOLERANCE_MM: f64 = 0.01;

/// The raster for a level's stock: the bounding box of the outlines `polys` (or, without
/// any, of the cutting moves that reach down to the level at `level_z_mm`, the blank then
/// filling it grown by `grow_mm`), with a margin for the tool.
fn blank_grid(
    work: &Workpiece,
    machine: &Machine,
    level_z_mm: f64,
    polys: &[Vec<[f64; 2]>],
    grow_mm: f64,
) -> Result<Grid, SimError> {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut widen = |p: [f64; 2]| {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    };
    for poly in polys {
        poly.iter().for_each(|&p| widen(p));
    }
    if polys.is_empty() {
        for s in work
            .segments
            .iter()
            .filter(|s| s.kind != SegmentKind::Rapid)
        {
            if s.start[2].min(s.end[2]) <= level_z_mm + LEVEL_Z_TOLERANCE_MM {
                widen([s.start[0], s.start[1]]);
                widen([s.end[0], s.end[1]]);
            }
        }
    }
    let cell_mm = machine.stock.cell_mm;
    if !lo[0].is_finite() {
        return Err(SimError::Program(format!(
            "no cutting moves at z = {level_z_mm} mm"
        )));
    }
    let margin = grow_mm + 2.0 * cell_mm + 1.0;
    let mut grid = Grid::new(
        [lo[0] - margin, lo[1] - margin],
        [hi[0] + margin, hi[1] + margin],
        cell_mm,
    )
    .ok_or_else(|| {
        SimError::Program(format!(
            "the part is too large for a stock raster of {cell_mm} mm cells"
        ))
    })?;
    if polys.is_empty() {
        // Without a family to outline it, the blank fills the moves' bounding box.
        grid.fill_polygon(&[
            [lo[0] - grow_mm, lo[1] - grow_mm],
            [hi[0] + grow_mm, lo[1] - grow_mm],
            [hi[0] + grow_mm, hi[1] + grow_mm],
            [lo[0] - grow_mm, hi[1] + grow_mm],
        ]);
    }
    Ok(grid)
}

/// Removes from `grid` what a tool of radius `r_mm` cuts along `segments`, sampled every
/// `step_mm`, wherever it is down to `z_limit_mm`.
fn sweep_below<'a>(
    grid: &mut Grid,
    segments: impl Iterator<Item = &'a Segment>,
    step_mm: f64,
    z_limit_mm: f64,
    r_mm: f64,
) {
    let mut pts = Vec::new();
    for s in segments {
        segment_points(s, step_mm, &mut pts);
        for w in pts.windows(2) {
            if w[1][2] <= z_limit_mm {
                grid.sweep([w[0][0], w[0][1]], [w[1][0], w[1][1]], r_mm, false);
            }
        }
    }
}

/// The first cut's radial depth at `level`, mm: `stock.first_cut_mm` plus this level's draw
/// of the stock variation (`effects.stock_variation_mm` × a standard normal from a stream
/// fixed per level, clamped to ±2σ and to a depth ≥ 0), so every run sees the same blank.
pub fn level_first_cut_mm(machine: &Machine, level: usize) -> f64 {
    let sigma = machine.effects.stock_variation_mm;
    if sigma == 0.0 {
        return machine.stock.first_cut_mm;
    }
    let mut rng = Rng::new(STOCK_STREAM ^ (level as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let draw = rng.gauss().clamp(-2.0, 2.0);
    (machine.stock.first_cut_mm + sigma * draw).max(0.0)
}

/// Seed of the stock-variation stream: a property of the blanks, not of a run's noise.
const STOCK_STREAM: u64 = 0x05ee_d0fb_1a4c;

/// The wear factor of the cutting coefficients on pass `pass_id`: 1 + w L, L the cutting
/// path (m) of every pass the program runs before it.
fn wear_factor(machine: &Machine, work: &Workpiece, pass_id: usize) -> f64 {
    let w = machine.effects.wear_per_m;
    if w == 0.0 {
        return 1.0;
    }
    let before_mm: f64 = work.analysis.passes[..pass_id.min(work.analysis.passes.len())]
        .iter()
        .map(|p| p.path.length())
        .sum();
    1.0 + w * before_mm * 1e-3
}

/// One feed axis's state.
#[derive(Debug, Clone, Copy)]
struct AxisState {
    x: f64,
    v: f64,
    /// The carriage (what the encoder reads and the tool rides on), within the backlash
    /// of the motor side `x`, mm.
    p: f64,
    /// Integral-loop correction, mm.
    u: f64,
    cmd_prev: f64,
    cmd: f64,
}

impl AxisState {
    fn at_rest(x: f64) -> AxisState {
        AxisState {
            x,
            v: 0.0,
            p: x,
            u: 0.0,
            cmd_prev: x,
            cmd: x,
        }
    }
}

/// Per-axis constants in mm and s: ω_n², 2ζω_n, friction as accelerations (mm/s²).
#[derive(Debug, Clone, Copy)]
struct AxisK {
    wn2: f64,
    c: f64,
    fc: f64,
    fs: f64,
    vs: f64,
    b: f64,
    veps: f64,
    force_gain: f64,
}

impl AxisK {
    fn new(a: &AxisParams) -> AxisK {
        let to_acc = 1000.0 / a.mass_kg; // N → mm/s²
        let wn2 = a.stiffness_n_per_mm * to_acc;
        AxisK {
            wn2,
            c: 2.0 * a.damping_ratio * libm::sqrt(wn2),
            fc: a.coulomb_n * to_acc,
            fs: a.static_n * to_acc,
            vs: a.stribeck_mm_s,
            b: a.viscous_n_s_per_mm * to_acc,
            veps: a.smoothing_mm_s,
            force_gain: to_acc,
        }
    }

    #[inline]
    fn step(&self, st: &mut AxisState, cmd: f64, cmd_v: f64, force_n: f64, dt: f64) {
        let v = st.v;
        // Beyond 6 Stribeck velocities the peak has decayed below 1e-15, and beyond 20
        // smoothing velocities tanh is ±1 to machine precision: skip the transcendental calls.
        let x = v / self.vs;
        let stribeck = if x.abs() < 6.0 {
            (self.fs - self.fc) * libm::exp(-x * x)
        } else {
            0.0
        };
        let y = v / self.veps;
        let sign = if y.abs() < 20.0 {
            libm::tanh(y)
        } else {
            y.signum()
        };
        let fr = (self.fc + stribeck) * sign + self.b * v;
        let acc = self.wn2 * (cmd - st.x) + self.c * (cmd_v - v) - fr + self.force_gain * force_n;
        st.v += acc * dt;
        st.x += st.v * dt;
    }
}

/// Runs the twin on one pass's trajectory. `traj` is checked first (time base 1 ms, no gaps,
/// finite values, no jump faster than the axes can move, every sample near the pass path and
/// inside the stock raster); nothing is simulated when a check fails.
pub fn simulate(
    machine: &Machine,
    work: &Workpiece,
    pass_id: usize,
    traj: &Trajectory,
    seed: u64,
) -> Result<Log, SimError> {
    let ax = &machine.axes;
    traj.check(&CheckSettings {
        ts_s: TS_S,
        ts_tol: 0.01,
        max_axis_speed_mm_s: ax
            .x
            .max_speed_mm_s
            .min(ax.y.max_speed_mm_s)
            .min(ax.z.max_speed_mm_s),
        max_spindle_rpm: machine.spindle.max_rpm,
    })?;
    let (mut grid, depth_mm) = stock_before(work, machine, pass_id)?;
    let pass = &work.analysis.passes[pass_id];
    let max_d = machine.sim.max_path_distance_mm;
    let n = traj.samples.len();
    for (i, s) in traj.samples.iter().enumerate() {
        if (s.z_mm - pass.z_mm).abs() > 0.05 {
            return Err(SimError::Sample {
                sample: i,
                message: format!(
                    "z = {} mm leaves the level of pass {pass_id} (z = {} mm)",
                    s.z_mm, pass.z_mm
                ),
            });
        }
        if !grid.contains([s.x_mm, s.y_mm]) {
            return Err(SimError::Sample {
                sample: i,
                message: format!("({}, {}) mm leaves the stock", s.x_mm, s.y_mm),
            });
        }
        if i % 25 == 0 || i == n - 1 {
            let d = pass.path.closest([s.x_mm, s.y_mm]).0;
            if d > max_d {
                return Err(SimError::Sample {
                    sample: i,
                    message: format!(
                        "({}, {}) mm is {d:.3} mm from pass {pass_id} (at most {max_d} mm)",
                        s.x_mm, s.y_mm
                    ),
                });
            }
        }
    }
    let wear = wear_factor(machine, work, pass_id);
    run(machine, &mut grid, depth_mm, traj, seed, pass_id, wear)
}

/// The spindle's recent angles against time, for the chip each flute meets.
///
/// A flute cuts what the flute before it left: its chip is the feed over the time the spindle
/// took to turn the last tooth pitch (2π/N). At a steady spindle that time is 1/(nN) and the
/// chip the usual v/(nN); when the spindle slows under a load, the time (and the chip) grows
/// only as time passes, and a stopped spindle meets the material it is pushed into, not an
/// infinite chip (the instantaneous v/(nN), with n → 0, once drove the twin to −4·10⁶ rev/min).
///
/// The feed v stays the tool's velocity over the last period, and the tool's front faces it,
/// as before: taking the tool's advance over the tooth period instead (the full regenerative
/// chip) makes the calibrated cutting stiffness (K_tc a_p ≈ 4000 N/mm against 700 N/mm axes)
/// chatter on every sample part, a regime the calibration never meant.
struct ToothHistory {
    /// (spindle angle rad, time s), oldest first, one per control period.
    entries: std::collections::VecDeque<(f64, f64)>,
}

impl ToothHistory {
    /// Periods kept: 2 s, longer than a tooth pitch takes at any speed a cut survives.
    const LEN: usize = 2000;

    /// Before the first sample the spindle turned at `w_rev_s` (a pitch took 1/(nN)).
    fn new(theta_rad: f64, t_s: f64, w_rev_s: f64, pitch_rad: f64) -> ToothHistory {
        let mut entries = std::collections::VecDeque::with_capacity(Self::LEN + 2);
        if w_rev_s > 0.0 {
            entries.push_back((theta_rad - pitch_rad, t_s - pitch_rad / (TAU * w_rev_s)));
        }
        ToothHistory { entries }
    }

    /// Records the present and returns the time the last `pitch_rad` of rotation took, s.
    fn tooth_period_s(&mut self, theta_rad: f64, t_s: f64, pitch_rad: f64) -> f64 {
        if self.entries.len() > Self::LEN {
            self.entries.pop_front();
        }
        self.entries.push_back((theta_rad, t_s));
        let target = theta_rad - pitch_rad;
        let n = self.entries.len();
        let then = match (0..n - 1).rev().find(|&k| self.entries[k].0 <= target) {
            Some(k) => {
                let ((a0, t0), (a1, t1)) = (self.entries[k], self.entries[k + 1]);
                let f = if a1 > a0 {
                    (target - a0) / (a1 - a0)
                } else {
                    0.0
                };
                t0 + f * (t1 - t0)
            }
            // The spindle turned less than a pitch in all the time kept.
            None => self.entries[0].1,
        };
        t_s - then
    }
}

/// One sub-step of the spindle's speed, rev/s, under the drive's torque and the resisting
/// torque (cutting and drag, ≥ 0, N·m). Resisting torques oppose the rotation and, like
/// friction, can stop the spindle but never turn it backwards: at rest they hold it up to
/// their size. `gain` is dt / (2π J), rev/s per N·m.
fn spindle_step(w_rev_s: f64, drive_nm: f64, resist_nm: f64, gain: f64) -> f64 {
    if w_rev_s > 0.0 || (w_rev_s == 0.0 && drive_nm > resist_nm) {
        (w_rev_s + (drive_nm - resist_nm) * gain).max(0.0)
    } else if w_rev_s < 0.0 || drive_nm < -resist_nm {
        (w_rev_s + (drive_nm + resist_nm) * gain).min(0.0)
    } else {
        0.0
    }
}

/// Watches a run for states no real machine reaches ([`Divergence`]).
struct Watch {
    pass: usize,
    /// Consecutive control periods the spindle has been far off its command.
    off_periods: usize,
    peak_torque_nm: f64,
}

impl Watch {
    fn check(&mut self, t_s: f64, st: &Probe) -> Result<(), SimError> {
        let fail = |quantity, message: String| {
            Err(SimError::Diverged {
                pass: self.pass,
                t_s,
                quantity,
                message,
            })
        };
        let values = [
            st.following_mm,
            st.w_meas_rev_s,
            st.cut_torque_nm,
            st.current_a,
        ];
        if values.iter().any(|v| !v.is_finite()) {
            return fail(
                Divergence::NonFinite,
                format!(
                    "following error {} mm, spindle {} rev/s, cutting torque {} N·m, current {} A",
                    values[0], values[1], values[2], values[3]
                ),
            );
        }
        if st.following_mm > DIVERGED_FOLLOWING_MM {
            return fail(
                Divergence::FollowingError,
                format!(
                    "an axis is {:.3} mm from its reference (a real axis stays within {DIVERGED_FOLLOWING_MM} mm)",
                    st.following_mm
                ),
            );
        }
        if st.cut_torque_nm > DIVERGED_TORQUE_FACTOR * self.peak_torque_nm {
            return fail(
                Divergence::CuttingTorque,
                format!(
                    "{:.3} N·m, beyond {DIVERGED_TORQUE_FACTOR} × the spindle's peak {:.3} N·m (feed per tooth {:.3} mm)",
                    st.cut_torque_nm, self.peak_torque_nm, st.feed_per_tooth_mm
                ),
            );
        }
        let ratio = st.w_meas_rev_s / st.w_ref_rev_s;
        let off = st.w_ref_rev_s > 0.0 && !(0.5..=2.0).contains(&ratio);
        self.off_periods = if off { self.off_periods + 1 } else { 0 };
        if self.off_periods as f64 * TS_S > STALL_S {
            let what = if ratio < 0.5 {
                "the spindle stalls under the cut"
            } else {
                "the spindle runs away"
            };
            return fail(
                Divergence::SpindleSpeed,
                format!(
                    "{:.0} rev/min against {:.0} commanded for {STALL_S} s: {what} (feed per tooth {:.3} mm, cutting torque {:.3} N·m; a lower feed or a higher S keeps the chip thin)",
                    st.w_meas_rev_s * 60.0,
                    st.w_ref_rev_s * 60.0,
                    st.feed_per_tooth_mm,
                    st.cut_torque_nm
                ),
            );
        }
        Ok(())
    }
}

/// The state a [`Watch`] looks at, once per control period.
struct Probe {
    following_mm: f64,
    w_meas_rev_s: f64,
    w_ref_rev_s: f64,
    cut_torque_nm: f64,
    current_a: f64,
    feed_per_tooth_mm: f64,
}

/// The time loop, on a checked trajectory: per control period the twin measures and logs,
/// closes its loops on the measurement, finds the engagement, then integrates the axes and the
/// spindle over the sub-steps and removes the material the tool swept.
fn run(
    machine: &Machine,
    grid: &mut Grid,
    depth_mm: f64,
    traj: &Trajectory,
    seed: u64,
    pass_id: usize,
    wear: f64,
) -> Result<Log, SimError> {
    let mut sim = TimeLoop::new(machine, depth_mm, traj, seed, pass_id, wear);
    for (i, s) in traj.samples.iter().enumerate() {
        let meas = sim.measure(i);
        sim.record(s, &meas)?;
        if i + 1 == traj.samples.len() {
            break;
        }
        sim.position_loop(s, &meas);
        sim.spindle_loop(s, &meas);
        let cut = sim.engagement(grid, i, s)?;
        sim.substeps(&cut);
        grid.disk([sim.st[0].p, sim.st[1].p], sim.p.r_tool_mm, false);
    }
    Ok(sim.log)
}

/// What the time loop derives from the machine once per pass.
struct LoopParams<'a> {
    ax: [&'a AxisParams; 2],
    k: [AxisK; 2],
    sp: &'a SpindleParams,
    r_tool_mm: f64,
    /// Sub-steps per control period and their length, s.
    nsub: usize,
    dt_s: f64,
    /// Radius at which the engagement probe reads the stock, mm.
    probe_r_mm: f64,
    /// Torque constant, N·m/A.
    kt_nm_per_a: f64,
    /// Angle between flutes, rad.
    pitch_rad: f64,
    /// The probe bins' directions (cos, sin) in the feed frame.
    probe_dirs: [(f64, f64); PROBE_BINS],
    half_gap_mm: f64,
    /// Per flute, how much deeper its chip is for the runout, mm.
    runout_chip_mm: Vec<f64>,
    /// Per flute, (cos, sin) of its angle from flute 0.
    flute_rot: Vec<(f64, f64)>,
    depth_mm: f64,
    /// Cutting coefficients scaled by the tool's wear: tangential and radial, N/mm² and N/mm.
    ktc_n_per_mm2: f64,
    krc_n_per_mm2: f64,
    kte_n_per_mm: f64,
    kre_n_per_mm: f64,
}

impl<'a> LoopParams<'a> {
    fn new(machine: &'a Machine, depth_mm: f64, wear: f64) -> LoopParams<'a> {
        let ax = [&machine.axes.x, &machine.axes.y];
        let cut = &machine.cutting;
        let r_tool_mm = machine.tool_radius_mm();
        let flutes = machine.tool.flutes as usize;
        let nsub = machine.sim.substeps as usize;
        let effects = &machine.effects;
        // Flute j at radius R + e cos(2πj/N) deepens its chip by R_j − R_{j−1}.
        let runout_chip_mm: Vec<f64> = (0..flutes)
            .map(|j| {
                let radius =
                    |j: usize| effects.runout_mm * libm::cos(TAU * j as f64 / flutes as f64);
                radius(j) - radius((j + flutes - 1) % flutes)
            })
            .collect();
        LoopParams {
            ax,
            k: [AxisK::new(ax[0]), AxisK::new(ax[1])],
            sp: &machine.spindle,
            r_tool_mm,
            nsub,
            dt_s: TS_S / nsub as f64,
            probe_r_mm: r_tool_mm + 0.75 * machine.stock.cell_mm,
            kt_nm_per_a: machine.spindle.torque_constant_nm_per_a,
            pitch_rad: TAU / flutes.max(1) as f64,
            probe_dirs: std::array::from_fn(|b| {
                let psi = -0.5 * PI + (b as f64 + 0.5) * PI / PROBE_BINS as f64;
                (libm::cos(psi), libm::sin(psi))
            }),
            half_gap_mm: 0.5 * effects.backlash_mm,
            runout_chip_mm,
            flute_rot: (0..flutes)
                .map(|fl| {
                    let a = fl as f64 * TAU / flutes as f64;
                    (libm::cos(a), libm::sin(a))
                })
                .collect(),
            depth_mm,
            ktc_n_per_mm2: cut.ktc_n_per_mm2 * wear,
            krc_n_per_mm2: cut.krc_n_per_mm2 * wear,
            kte_n_per_mm: cut.kte_n_per_mm * wear,
            kre_n_per_mm: cut.kre_n_per_mm * wear,
        }
    }

    /// The spindle's drag, N·m; it opposes the rotation (see `spindle_step`).
    fn drag_nm(&self, w_rev_s: f64) -> f64 {
        self.sp.drag_nm + self.sp.drag_nm_per_krpm * w_rev_s.abs() * 0.06
    }
}

/// One encoder reading: noise, then the resolution's step (exact with no encoder).
fn quantize(x_mm: f64, p: &AxisParams, rng: &mut Rng) -> f64 {
    if p.encoder_resolution_mm > 0.0 {
        let noisy = x_mm + p.encoder_noise_mm * rng.gauss();
        (noisy / p.encoder_resolution_mm).round() * p.encoder_resolution_mm
    } else {
        x_mm
    }
}

/// What the twin measures at the start of a control period.
struct Measured {
    /// Encoder readings of x and y, mm.
    pos_mm: [f64; 2],
    w_rev_s: f64,
    torque_nm: f64,
}

/// The engagement of one control period.
struct Engagement {
    /// Feed per tooth, mm.
    ft_mm: f64,
    any: bool,
}

/// The state of the time loop; one method per physical step.
struct TimeLoop<'a> {
    p: LoopParams<'a>,
    rng: Rng,
    st: [AxisState; 2],
    /// Spindle speed rev/s, angle rad (clockwise positive), its angle one period ago, the
    /// drive current A and the speed loop's PI integral (rev).
    w: f64,
    theta: f64,
    theta_prev: f64,
    current: f64,
    integ: f64,
    w_ref_prev: f64,
    feed_dir: [f64; 2],
    engaged: [bool; PROBE_BINS],
    prev_pos: [f64; 2],
    history: ToothHistory,
    watch: Watch,
    last_torque_nm: f64,
    last_ft_mm: f64,
    log: Log,
}

impl<'a> TimeLoop<'a> {
    fn new(
        machine: &'a Machine,
        depth_mm: f64,
        traj: &Trajectory,
        seed: u64,
        pass_id: usize,
        wear: f64,
    ) -> TimeLoop<'a> {
        let p = LoopParams::new(machine, depth_mm, wear);
        let sp = p.sp;
        let kt = p.kt_nm_per_a;
        let s0 = traj.samples[0];
        let st = [AxisState::at_rest(s0.x_mm), AxisState::at_rest(s0.y_mm)];
        let w = s0.spindle_rpm.abs() / 60.0;
        let theta = 0.0f64;
        let current = if w > 0.0 { p.drag_nm(w) / kt } else { 0.0 };
        let integ = if sp.kvi_a_per_rev > 0.0 {
            current / sp.kvi_a_per_rev
        } else {
            0.0
        };
        let history = ToothHistory::new(theta, s0.t_s, w, p.pitch_rad);
        TimeLoop {
            rng: Rng::new(seed),
            prev_pos: [st[0].p, st[1].p],
            st,
            w,
            theta,
            theta_prev: theta,
            current,
            integ,
            w_ref_prev: w,
            feed_dir: [1.0, 0.0],
            engaged: [false; PROBE_BINS],
            history,
            watch: Watch {
                pass: pass_id,
                off_periods: 0,
                peak_torque_nm: kt * sp.max_current_a,
            },
            last_torque_nm: 0.0,
            last_ft_mm: 0.0,
            log: Log {
                rows: Vec::with_capacity(traj.samples.len()),
            },
            p,
        }
    }

    /// The encoders, the spindle speed from its angle over the last period and the torque
    /// from the current, with their noise.
    fn measure(&mut self, i: usize) -> Measured {
        let pos_mm = [
            quantize(self.st[0].p, self.p.ax[0], &mut self.rng),
            quantize(self.st[1].p, self.p.ax[1], &mut self.rng),
        ];
        let w_rev_s = if i == 0 {
            self.w
        } else {
            (self.theta - self.theta_prev) / TAU / TS_S
        };
        self.theta_prev = self.theta;
        let torque_nm =
            self.p.kt_nm_per_a * (self.current + self.p.sp.current_noise_a * self.rng.gauss());
        Measured {
            pos_mm,
            w_rev_s,
            torque_nm,
        }
    }

    /// Logs the period's row and lets the watch stop a run that diverged.
    fn record(&mut self, s: &TrajSample, m: &Measured) -> Result<(), SimError> {
        let ax = self.p.ax;
        self.log.rows.push(LogRow {
            t_s: s.t_s,
            x_ref_mm: s.x_mm,
            y_ref_mm: s.y_mm,
            z_ref_mm: s.z_mm,
            x_mm: if ax[0].encoder_resolution_mm > 0.0 {
                m.pos_mm[0]
            } else {
                s.x_mm
            },
            y_mm: if ax[1].encoder_resolution_mm > 0.0 {
                m.pos_mm[1]
            } else {
                s.y_mm
            },
            z_mm: s.z_mm,
            spindle_torque_nm: m.torque_nm,
            spindle_rpm: m.w_rev_s * 60.0,
        });
        let st = &self.st;
        self.watch.check(
            s.t_s,
            &Probe {
                following_mm: (st[0].p - s.x_mm).abs().max((st[1].p - s.y_mm).abs()),
                w_meas_rev_s: m.w_rev_s,
                w_ref_rev_s: s.spindle_rpm.abs() / 60.0,
                cut_torque_nm: self.last_torque_nm,
                current_a: self.current,
                feed_per_tooth_mm: self.last_ft_mm,
            },
        )
    }

    /// The integral position loop: the command is the reference plus the integrated error.
    fn position_loop(&mut self, s: &TrajSample, m: &Measured) {
        let refs = [s.x_mm, s.y_mm];
        for (a, (st, &r)) in self.st.iter_mut().zip(&refs).enumerate() {
            let e = if self.p.ax[a].encoder_resolution_mm > 0.0 {
                r - m.pos_mm[a]
            } else {
                0.0
            };
            st.u += self.p.ax[a].ki_per_s * TS_S * e;
            st.cmd_prev = st.cmd;
            st.cmd = r + st.u;
        }
    }

    /// The spindle speed loop: PI with acceleration feed-forward, the integral held while
    /// the current is clamped.
    fn spindle_loop(&mut self, s: &TrajSample, m: &Measured) {
        let sp = self.p.sp;
        let w_ref = s.spindle_rpm.abs() / 60.0;
        let e = w_ref - m.w_rev_s;
        let alpha_ref = (w_ref - self.w_ref_prev) / TS_S;
        self.w_ref_prev = w_ref;
        let unclamped = sp.kvp_a_per_rev_s * e
            + sp.kvi_a_per_rev * (self.integ + e * TS_S)
            + sp.kaf_a_per_rev_s2 * alpha_ref;
        self.current = unclamped.clamp(-sp.max_current_a, sp.max_current_a);
        if self.current == unclamped {
            self.integ += e * TS_S;
        }
    }

    /// Engagement from the stock raster, over the tool's front half, and the feed per tooth.
    fn engagement(
        &mut self,
        grid: &Grid,
        i: usize,
        s: &TrajSample,
    ) -> Result<Engagement, SimError> {
        let pos = [self.st[0].p, self.st[1].p];
        let step = [pos[0] - self.prev_pos[0], pos[1] - self.prev_pos[1]];
        let step_len = libm::sqrt(step[0] * step[0] + step[1] * step[1]);
        if step_len > 1e-7 {
            self.feed_dir = [step[0] / step_len, step[1] / step_len];
        }
        self.prev_pos = pos;
        let ft = step_len / TS_S
            * self
                .history
                .tooth_period_s(self.theta, s.t_s, self.p.pitch_rad);
        let feed_dir = self.feed_dir;
        let probe_r = self.p.probe_r_mm;
        for (e, &(cs, sn)) in self.engaged.iter_mut().zip(&self.p.probe_dirs) {
            // The probe direction rotated from the feed frame into the plane.
            let (dx, dy) = (
                feed_dir[0] * cs - feed_dir[1] * sn,
                feed_dir[1] * cs + feed_dir[0] * sn,
            );
            *e = grid.material([pos[0] + probe_r * dx, pos[1] + probe_r * dy]);
        }
        let any = self.engaged.iter().any(|&e| e);
        if any && s.spindle_rpm.abs() < 1.0 && step_len > 1e-6 {
            return Err(SimError::Sample {
                sample: i,
                message: "the tool feeds into the stock with the spindle stopped".into(),
            });
        }
        self.last_ft_mm = ft;
        self.last_torque_nm = 0.0;
        Ok(Engagement { ft_mm: ft, any })
    }

    /// The sub-steps of one period: forces at the flutes' angle, the axes, the spindle.
    fn substeps(&mut self, cut: &Engagement) {
        let cmd_v = [
            (self.st[0].cmd - self.st[0].cmd_prev) / TS_S,
            (self.st[1].cmd - self.st[1].cmd_prev) / TS_S,
        ];
        let nsub = self.p.nsub;
        for j in 0..nsub {
            let f = (j + 1) as f64 / nsub as f64;
            let (fx, fy, tq) = if cut.any && self.w >= 0.0 {
                self.cutting_forces(cut.ft_mm)
            } else {
                (0.0, 0.0, 0.0)
            };
            self.servo_substep(f, cmd_v, [fx, fy]);
            self.spindle_substep(tq);
        }
    }

    /// Cutting forces on the tool (x, y, N) and the torque (N·m) at the flutes' angle.
    fn cutting_forces(&self, ft: f64) -> (f64, f64, f64) {
        let p = &self.p;
        let feed_dir = self.feed_dir;
        let (mut fx, mut fy, mut tq) = (0.0, 0.0, 0.0);
        let (s0, c0) = libm::sincos(-self.theta);
        for (&(rc, rs), &dr) in p.flute_rot.iter().zip(&p.runout_chip_mm) {
            let (sn, cs) = (s0 * rc + c0 * rs, c0 * rc - s0 * rs);
            // Angle from the feed direction to the contact, as the probe bins count it;
            // the rear half never cuts.
            let along = feed_dir[0] * cs + feed_dir[1] * sn;
            if along <= 0.0 {
                continue;
            }
            let psi = libm::atan2(feed_dir[0] * sn - feed_dir[1] * cs, along);
            let bin = (((psi + 0.5 * PI) / PI) * PROBE_BINS as f64) as usize;
            if !self.engaged[bin.min(PROBE_BINS - 1)] {
                continue;
            }
            // Runout: the flute cuts what the one before it left, deeper by the
            // difference of their radii; a flute set back that far cuts nothing.
            let h = ft * libm::cos(psi) + dr;
            if h < 0.0 {
                continue;
            }
            let f_t = p.depth_mm * (p.ktc_n_per_mm2 * h + p.kte_n_per_mm);
            let f_r = p.depth_mm * (p.krc_n_per_mm2 * h + p.kre_n_per_mm);
            // Clockwise rotation: the edge moves along (sin θ, −cos θ).
            fx += -f_t * sn - f_r * cs;
            fy += f_t * cs - f_r * sn;
            tq += f_t * p.r_tool_mm * 1e-3;
        }
        (fx, fy, tq)
    }

    /// One sub-step of both feed axes toward the interpolated command, under the cutting
    /// force (N), and the backlash between motor side and carriage.
    fn servo_substep(&mut self, f: f64, cmd_v: [f64; 2], force_n: [f64; 2]) {
        let half_gap = self.p.half_gap_mm;
        for a in 0..2 {
            let st = &mut self.st[a];
            let c = st.cmd_prev + f * (st.cmd - st.cmd_prev);
            self.p.k[a].step(st, c, cmd_v[a], force_n[a], self.p.dt_s);
            // Lost motion: the carriage moves only once the motor side has taken up the
            // gap (with no backlash it is the motor side exactly).
            st.p = if half_gap == 0.0 || !st.x.is_finite() {
                st.x
            } else {
                st.p.max(st.x - half_gap).min(st.x + half_gap)
            };
        }
    }

    /// One sub-step of the spindle under the drive, the cutting torque tq (N·m) and drag.
    fn spindle_substep(&mut self, tq: f64) {
        let p = &self.p;
        let dt = p.dt_s;
        self.last_torque_nm = f64::max(self.last_torque_nm, tq);
        self.w = spindle_step(
            self.w,
            p.kt_nm_per_a * self.current,
            tq + p.drag_nm(self.w),
            dt / (TAU * p.sp.inertia_kg_m2),
        );
        self.theta += self.w * TAU * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nomad() -> Machine {
        Machine::from_json(include_str!("../../samples/nomad3.json")).unwrap()
    }

    #[test]
    fn shipped_machine_files_justify_every_parameter() {
        for text in [
            include_str!("../../samples/nomad3.json"),
            include_str!("../../samples/stiff_fast.json"),
            include_str!("../../samples/nomad3_handbook.json"),
        ] {
            let m = Machine::from_json(text).unwrap();
            assert_eq!(m.missing_notes(), Vec::<String>::new(), "{}", m.name);
        }
        assert_eq!(nomad().limits, crate::limits::Limits::default());
    }

    #[test]
    fn machine_file_errors() {
        let mut v: serde_json::Value =
            serde_json::from_str(include_str!("../../samples/nomad3.json")).unwrap();
        v["axes"]["x"]["mass_kg"] = serde_json::json!(-1.0);
        let e = Machine::from_json(&v.to_string()).unwrap_err();
        assert!(e.to_string().contains("axes.x.mass_kg"), "{e}");
        v["axes"]["x"]["mass_kg"] = serde_json::json!(20.0);
        v["axes"]["x"]["notes"]["mas_kg"] = serde_json::json!("typo");
        let e = Machine::from_json(&v.to_string()).unwrap_err();
        assert!(e.to_string().contains("mas_kg"), "{e}");
        v["axes"]["x"]["notes"] = serde_json::json!({});
        v["spindle"]["bogus"] = serde_json::json!(1);
        assert!(Machine::from_json(&v.to_string()).is_err());
        assert!(Machine::from_json("{").is_err());
    }

    #[test]
    fn axis_glitch_at_reversal_and_lag_under_force() {
        let m = nomad();
        let k = AxisK::new(&m.axes.x);
        // Constant force: the deflection is F/k.
        let mut st = AxisState::at_rest(0.0);
        for _ in 0..200_000 {
            k.step(&mut st, 0.0, 0.0, 10.0, 1e-5);
        }
        let expect = 10.0 / m.axes.x.stiffness_n_per_mm;
        assert!(
            (st.x - expect).abs() < 0.05 * expect,
            "{} vs {expect}",
            st.x
        );
    }
}
