//! Learning from the twin's logs, as issue 5 asks: the prediction error on a pass not yet
//! seen falls as passes are added, and pass-to-pass predicts an unseen pass of a new level
//! better than level-to-level after the same passes.

use feedopt::geom::passes::{PassSettings, analyze};
use feedopt::interp::{Settings, interpret};
use feedopt::learn::{Geometry, LearnSettings, Log, Observation, Store, Strategy};
use feedopt::twin::{self, Machine, Workpiece};

#[test]
fn learn_twin_next_pass_error_falls_and_pass_to_pass_beats_level_to_level() {
    let root = env!("CARGO_MANIFEST_DIR");
    let machine = Machine::from_json(
        &std::fs::read_to_string(format!("{root}/samples/nomad3.json")).unwrap(),
    )
    .unwrap();
    let source = std::fs::read(format!("{root}/samples/tensile.nc")).unwrap();
    let segments = interpret(&feedopt::syntax::parse(&source), &Settings::default()).segments;
    let an = analyze(&segments, &PassSettings::default()).unwrap();
    let geom = Geometry::new(&an, &Default::default(), 3.175).unwrap();
    let work = Workpiece {
        segments: &segments,
        analysis: &an,
    };
    let settings = LearnSettings::default();
    // The paper's protocol up to the second pass of level 2: level 1 at 40 %, pass 6 at 45 %.
    let log_of = |id: usize, fraction: f64| -> Log {
        let p = &an.passes[id];
        let lim = machine.limits.scaled_kinematics(fraction);
        let traj = feedopt::traj::along_path(&p.path, p.z_mm, 10_000.0, &lim, twin::TS_S).unwrap();
        let log = twin::simulate(&machine, &work, id, &traj, 7 + id as u64).unwrap();
        Log::from_csv(&log.to_csv()).unwrap()
    };
    let logs: Vec<(usize, Log)> = (0..6)
        .map(|id| (id, log_of(id, 0.4)))
        .chain([(6, log_of(6, 0.45))])
        .collect();
    // The pass to predict: pass 7 (level 2, second roughing pass), cut at 40 %.
    let unseen = Observation::new(&geom, 7, &log_of(7, 0.4), &settings).unwrap();

    let mut store = Store::new(&geom, settings.clone(), Strategy::PassToPass).unwrap();
    let mut rms_p2p = Vec::new();
    for (id, log) in &logs {
        store
            .add_log(&geom, *id, log, &format!("pass_{id}"))
            .unwrap();
        rms_p2p.push(
            store
                .prediction_error(&geom, &unseen, Strategy::PassToPass)
                .unwrap()
                .contour_um,
        );
    }
    let l2l = store
        .prediction_error(&geom, &unseen, Strategy::LevelToLevel)
        .unwrap()
        .contour_um;
    let p2p = *rms_p2p.last().unwrap();
    eprintln!(
        "contour-error RMS on pass 7 after 1..7 logs (pass-to-pass): {rms_p2p:.3?} µm; level-to-level after all 7: {l2l:.3} µm"
    );
    assert!(p2p < rms_p2p[0], "{rms_p2p:?}");
    assert!(p2p < l2l, "pass-to-pass {p2p} vs level-to-level {l2l}");
}
