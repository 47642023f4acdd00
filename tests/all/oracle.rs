//! The oracle (issue 6): the optimizer fed by the twin's measured response. Built once, on
//! the airfoil's innermost finishing pass of level 0, at 40, 70 and 100 % with three repeats
//! each, and shared; its first repeats alone make the σ = 0 oracle of the issue.

use feedopt::campaign::oracle::{self, Bench, Node, Oracle, OracleSettings};
use feedopt::geom::passes::Analysis;
use feedopt::interp::Segment;
use feedopt::learn::{Geometry, Predictor};
use feedopt::limits::Limits;
use feedopt::twin::{self, Machine, Workpiece};
use std::sync::OnceLock;

/// The airfoil's innermost finishing pass of level 0 (E_max 15 µm).
const PASS: usize = 5;
const RPM: f64 = 10_000.0;

struct Part {
    segments: &'static [Segment],
    analysis: &'static Analysis,
    geom: Geometry<'static>,
    machine: Machine,
    limits: Limits,
}

fn part() -> &'static Part {
    static PART: OnceLock<Part> = OnceLock::new();
    PART.get_or_init(|| {
        let root = env!("CARGO_MANIFEST_DIR");
        let source = std::fs::read(format!("{root}/samples/airfoil.nc")).unwrap();
        let program = feedopt::syntax::parse(&source);
        let segments = feedopt::interp::interpret(&program, &Default::default()).segments;
        let analysis = feedopt::geom::passes::analyze(&segments, &Default::default()).unwrap();
        // The fixture lives as long as the test binary.
        let segments: &'static [Segment] = Box::leak(segments.into_boxed_slice());
        let analysis: &'static Analysis = Box::leak(Box::new(analysis));
        let geom = Geometry::new(analysis, &Default::default(), 3.175).unwrap();
        let text = std::fs::read_to_string(format!("{root}/samples/nomad3.json")).unwrap();
        let machine = Machine::from_json(&text).unwrap();
        let limits = machine.limits;
        Part {
            segments,
            analysis,
            geom,
            machine,
            limits,
        }
    })
}

fn bench() -> Bench<'static> {
    let p = part();
    Bench {
        machine: &p.machine,
        work: Workpiece {
            segments: p.segments,
            analysis: p.analysis,
        },
        geom: &p.geom,
        limits: &p.limits,
        spindle_rpm: RPM,
    }
}

/// Three levels, three repeats (σ from the spread of the repeats).
fn settings() -> OracleSettings {
    OracleSettings {
        levels_percent: vec![40.0, 70.0, 100.0],
        repeats: 3,
        ..Default::default()
    }
}

fn repeated() -> &'static Oracle {
    static ORACLE: OnceLock<Oracle> = OnceLock::new();
    ORACLE.get_or_init(|| Oracle::build(&bench(), PASS, &settings()).unwrap())
}

/// One run per level, σ = 0: the first repeats of [`repeated`] (the same seeds).
fn the_oracle() -> &'static Oracle {
    static ORACLE: OnceLock<Oracle> = OnceLock::new();
    ORACLE.get_or_init(|| {
        let r = repeated();
        let first = r.runs().iter().filter(|x| x.repeat == 0).cloned().collect();
        Oracle::from_runs(PASS, r.points_s_mm().to_vec(), first, 0.05).unwrap()
    })
}

fn nodes(o: &Oracle, i: usize) -> [Vec<Node>; 2] {
    o.nodes(i).unwrap()
}

#[test]
fn oracle_answers_its_nodes_exactly_with_the_learned_models_points() {
    let o = the_oracle();
    // The same constraint points as the learned predictor of the pass.
    let p = part();
    let store =
        feedopt::learn::Store::new(&p.geom, Default::default(), Default::default()).unwrap();
    let learned = store.predictor(&p.geom, PASS).unwrap();
    assert_eq!(o.points_s_mm(), learned.points_s_mm());
    assert_eq!(o.runs().len(), 3);
    assert_eq!(repeated().runs().len(), 9);
    assert_eq!(o.borrowed_points(), 0, "every point sampled by some run");
    let mut dips = 0;
    let mut total = 0;
    for i in 0..o.points_s_mm().len() {
        for (q, ns) in nodes(o, i).iter().enumerate() {
            assert!(!ns.is_empty());
            let mut envelope = f64::NEG_INFINITY;
            for n in ns {
                envelope = envelope.max(n.measured);
                assert_eq!(n.answered, envelope, "point {i}: the upper envelope");
                let band = if q == 0 {
                    o.predict(i, n.feed_mm_s).contour_error_um
                } else {
                    o.predict(i, n.feed_mm_s).torque_nm
                };
                assert!(
                    (band.mean - n.answered).abs() < 1e-12,
                    "point {i} at {} mm/s: {} vs {}",
                    n.feed_mm_s,
                    band.mean,
                    n.answered
                );
                assert_eq!(band.sigma, 0.0);
                total += 1;
                dips += usize::from(n.answered != n.measured);
            }
        }
    }
    // Exact at the measurement but where a run measured less than one at a lower feed.
    assert!(dips < total / 2, "{dips} of {total} nodes are dips");
}

#[test]
fn oracle_pairs_are_the_peaks_of_the_twins_logs() {
    // Run the top level again, independently of the oracle: the documented trajectory (the
    // cap planner without a model at 100 %) and seed.
    let p = part();
    let pass = &p.analysis.passes[PASS];
    let (plan, _) = feedopt::optim::caps::optimize_caps(
        &pass.path, pass.z_mm, pass.class, &p.limits, None, 1e-3,
    )
    .unwrap();
    let k = 2;
    let seed = oracle::run_seed(settings().seed, PASS, k, 0);
    let log = twin::simulate(
        &p.machine,
        &bench().work,
        PASS,
        &plan.to_trajectory(RPM),
        seed,
    )
    .unwrap();
    let m = twin::measure(&log, pass);
    let run = &the_oracle().runs()[k];
    assert_eq!(run.percent, 100.0);
    assert_eq!(run.seed, seed);
    assert_eq!(run.max_contour_error_um, m.max_contour_error_um);
    // The learning side's peaks over the points are the log's peaks (to the CSV's 1 nm).
    let peak_e = run
        .points
        .iter()
        .flatten()
        .map(|q| q.contour_error_um)
        .fold(0.0, f64::max);
    let peak_t = run
        .points
        .iter()
        .flatten()
        .filter_map(|q| q.torque_nm)
        .fold(0.0, f64::max);
    assert!(
        (peak_e - m.max_contour_error_um).abs() < 0.01,
        "{peak_e} vs {}",
        m.max_contour_error_um
    );
    assert!(
        (peak_t - m.max_torque_nm).abs() < 1e-5,
        "{peak_t} vs {}",
        m.max_torque_nm
    );
}

#[test]
fn oracle_interpolates_linearly_and_its_derivative_is_the_slope() {
    let o = the_oracle();
    let mut pieces = 0;
    for i in 0..o.points_s_mm().len() {
        for (q, ns) in nodes(o, i).iter().enumerate() {
            let eval = |v: f64| {
                let p = o.predict(i, v);
                if q == 0 {
                    p.contour_error_um
                } else {
                    p.torque_nm
                }
            };
            for w in ns.windows(2) {
                let (a, b) = (w[0], w[1]);
                let slope = (b.answered - a.answered) / (b.feed_mm_s - a.feed_mm_s);
                let mid = eval(0.5 * (a.feed_mm_s + b.feed_mm_s));
                let tol = 1e-9 * (1.0 + b.answered.abs());
                assert!((mid.mean - 0.5 * (a.answered + b.answered)).abs() < tol);
                assert!((mid.d_mean_d_feed - slope).abs() < 1e-9 * (1.0 + slope.abs()));
                // A central difference inside the piece.
                let v = a.feed_mm_s + 0.3 * (b.feed_mm_s - a.feed_mm_s);
                let h = 1e-4 * (b.feed_mm_s - a.feed_mm_s);
                let fd = (eval(v + h).mean - eval(v - h).mean) / (2.0 * h);
                let d = eval(v).d_mean_d_feed;
                assert!(
                    (fd - d).abs() <= 1e-6 * (1.0 + d.abs()),
                    "point {i}: {fd} vs {d}"
                );
                assert!(d >= 0.0, "never falling");
                pieces += 1;
            }
            // Beyond the top node: the last slope, not below the top value.
            let top = ns.last().unwrap();
            let above = eval(top.feed_mm_s + 1.0);
            assert!(above.mean >= top.answered && above.d_mean_d_feed >= 0.0);
        }
    }
    assert!(pieces > 300, "{pieces}");
}

#[test]
fn oracle_optimized_finishing_pass_is_faster_and_the_twin_confirms_it() {
    let p = part();
    let e_max = p.limits.contour_error_um(p.analysis.passes[PASS].class);
    assert_eq!(e_max, 15.0);
    let settings = OracleSettings {
        confirm_runs: 2,
        ..settings()
    };
    let y = oracle::evaluate(&bench(), repeated(), &settings).unwrap();
    // Faster than the conservative 40 % profile, and no faster than the kinematic limits allow.
    assert!(
        y.oracle_cycle_time_s < 0.8 * y.conservative_cycle_time_s,
        "oracle {} s vs conservative {} s",
        y.oracle_cycle_time_s,
        y.conservative_cycle_time_s
    );
    assert!(y.oracle_cycle_time_s >= y.kinematic_only_cycle_time_s - 1e-9);
    // The optimizer kept what the oracle says (mean + 3σ), and the kinematic limits exactly.
    assert!(y.predicted_contour_error_ratio <= 1.0 + 1e-3, "{y:?}");
    assert!(y.predicted_torque_ratio <= 1.0 + 1e-3, "{y:?}");
    assert!(y.kinematic_max_ratio <= 1.01, "{}", y.kinematic_max_ratio);
    // The twin confirms it, on two runs with their own noise.
    assert_eq!(y.confirmations.len(), 2);
    assert_eq!(y.confirmations[0].seed, settings.seed + PASS as u64);
    for c in &y.confirmations {
        assert!(
            c.max_contour_error_um <= e_max,
            "seed {}: measured {} µm against {e_max} µm",
            c.seed,
            c.max_contour_error_um
        );
        assert!(c.max_torque_nm <= p.limits.torque_nm, "{c:?}");
    }
    assert!(y.within_limits);
    assert_eq!(y.violations.total(), 0);
    // The runs span the feeds the optimizer used: at (nearly) every point the plan is no
    // faster than the fastest run there, so the oracle interpolated rather than extrapolated.
    let o = repeated();
    let s_col = y.trajectory.column("s_mm").unwrap();
    let feed = y.trajectory.column("feed_mm_s").unwrap();
    let beyond = (0..o.points_s_mm().len())
        .filter(|&i| {
            let s = o.points_s_mm()[i];
            let k = s_col.partition_point(|&x| x < s).min(s_col.len() - 1);
            let top = nodes(o, i)[0].last().unwrap().feed_mm_s;
            feed[k] > top + 0.05
        })
        .count();
    assert!(beyond <= 2, "{beyond} points planned faster than every run");
}

#[test]
fn without_repeats_the_oracle_is_faster_but_only_as_sure_as_one_run() {
    // σ = 0 takes one run's peak at its word. The repeated oracle's bound, mean + 3σ of three
    // runs, is never below it (the largest of three lies within 1.16σ of their mean), so its
    // plan is no faster. The optimizer keeps the σ = 0 oracle exactly, but what the twin then
    // measures is one noisy draw: on this plan 13.6–17.4 µm over eight seeds, five of them
    // above 15 µm. So it is reported, not asserted.
    let y0 = oracle::evaluate(&bench(), the_oracle(), &settings()).unwrap();
    let y3 = oracle::evaluate(&bench(), repeated(), &settings()).unwrap();
    assert!(
        y0.oracle_cycle_time_s <= y3.oracle_cycle_time_s + 1e-9,
        "{} vs {}",
        y0.oracle_cycle_time_s,
        y3.oracle_cycle_time_s
    );
    assert!(y0.predicted_contour_error_ratio <= 1.0 + 1e-3);
    assert!(y0.oracle_cycle_time_s < 0.8 * y0.conservative_cycle_time_s);
}

#[test]
fn oracle_command_explains_itself_and_refuses_bad_input() {
    use crate::run::{feedopt, text};
    let help = feedopt(&["oracle", "--help"], None);
    assert_eq!(help.status.code(), Some(0));
    let h = text(&help.stdout);
    assert!(
        h.contains("evaluation only") || h.contains("Evaluation only"),
        "{h}"
    );
    assert!(h.contains("--feeds") && h.contains("--optimizer"), "{h}");
    let base = [
        "oracle",
        "--program",
        "samples/rounded_rectangle.nc",
        "--machine",
        "samples/nomad3.json",
    ];
    for (extra, want) in [
        (&["--pass", "1", "--feeds", "0,50"][..], "--feeds"),
        (&["--pass", "1", "--feeds", "abc"][..], "invalid value"),
        (&["--pass", "9"][..], "pass 9 does not exist"),
        (
            &["--pass", "1", "--confirm-runs", "0"][..],
            "--confirm-runs",
        ),
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let r = feedopt(&args, None);
        let err = text(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: {err}");
    }
}

#[test]
fn oracle_command_writes_its_report_and_trajectory() {
    use crate::run::{feedopt, text, tmp_dir};
    let d = tmp_dir("oracle", "cli");
    let report = d.join("oracle.json");
    let traj = d.join("oracle.csv");
    let r = feedopt(
        &[
            "oracle",
            "--program",
            "samples/rounded_rectangle.nc",
            "--machine",
            "samples/nomad3.json",
            "--pass",
            "1",
            "--feeds",
            "50,100",
            "--report",
            report.to_str().unwrap(),
            "--trajectory",
            traj.to_str().unwrap(),
        ],
        None,
    );
    let err = text(&r.stderr);
    assert_eq!(r.status.code(), Some(0), "{err}");
    assert!(
        err.contains("pass 1 (finishing"),
        "progress per pass: {err}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let p = &v["passes"][0];
    assert_eq!(p["id"], 1);
    for key in [
        "oracle_cycle_time_s",
        "conservative_cycle_time_s",
        "kinematic_only_cycle_time_s",
        "max_contour_error_um",
        "contour_error_ratio",
        "max_torque_nm",
        "torque_ratio",
        "compute_time_s",
    ] {
        assert!(p[key].is_number(), "{key}: {p}");
    }
    assert!(p["within_limits"].is_boolean());
    assert_eq!(p["runs"].as_array().unwrap().len(), 2);
    assert!(
        p["oracle_cycle_time_s"].as_f64().unwrap()
            < p["conservative_cycle_time_s"].as_f64().unwrap()
    );
    let csv = std::fs::read_to_string(&traj).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.contains("feed_mm_s") && header.contains("pass_id"),
        "{header}"
    );
    std::fs::remove_dir_all(&d).ok();
}
