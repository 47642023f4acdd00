//! Learning on the sample parts: logs of known content through the reader and locator, a
//! known linear truth through the models, the noise adaptation, the store's refusals.
//!
//! The logs here come from a small generator: the reference runs along the pass at a known
//! feed, the measured position is the reference moved along the normal by a known error, and
//! the torque is a known function of s — so every value the learning side computes from a log
//! has a known answer.

use feedopt::geom::features::FeatureSettings;
use feedopt::geom::passes::{Analysis, PassSettings, analyze};
use feedopt::interp::{self, Settings};
use feedopt::learn::observe::GeomFeatures;
use feedopt::learn::{
    Geometry, LearnError, LearnSettings, Log, Observation, Predictor, Store, StoreError, Strategy,
    TrainingRow, prediction_rms,
};
use feedopt::syntax;
use std::fmt::Write as _;
use std::path::Path;

pub fn analysis(name: &str) -> Analysis {
    let src = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("samples")
            .join(name),
    )
    .unwrap();
    let out = interp::interpret(&syntax::parse(&src), &Settings::default());
    analyze(&out.segments, &PassSettings::default()).unwrap()
}

/// A log of `pass` at a constant feed over the stretch `from..to` (shares of the length),
/// with contour error `err_um(s)` along the normal and torque `torque(s)`.
pub fn synth_log(
    an: &Analysis,
    pass: usize,
    feed_mm_s: f64,
    from: f64,
    to: f64,
    err_um: &dyn Fn(f64) -> f64,
    torque: &dyn Fn(f64) -> f64,
) -> String {
    let p = &an.passes[pass];
    let l = p.path.length();
    let mut out = String::from(
        "t_s,x_ref_mm,y_ref_mm,z_ref_mm,x_mm,y_mm,z_mm,spindle_torque_nm,spindle_rpm\n",
    );
    let (s0, s1) = (from * l, to * l);
    let n = ((s1 - s0) / feed_mm_s / 0.001).floor() as usize;
    for k in 0..=n {
        let t = k as f64 * 0.001;
        let s = (s0 + feed_mm_s * t).min(l);
        let q = p.path.at(s);
        let e = err_um(s) / 1000.0;
        let m = [q.p[0] - e * q.t[1], q.p[1] + e * q.t[0]];
        writeln!(
            out,
            "{t},{},{},{},{},{},{},{},10000",
            q.p[0],
            q.p[1],
            p.z_mm,
            m[0],
            m[1],
            p.z_mm,
            torque(s)
        )
        .unwrap();
    }
    out
}

fn geometry(an: &Analysis) -> Geometry<'_> {
    Geometry::new(an, &FeatureSettings::default(), 3.175).unwrap()
}

#[test]
fn learn_log_reader_and_locator_recover_known_values() {
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let pass = 1;
    let l = an.passes[pass].path.length();
    let tau = std::f64::consts::TAU;
    let err = move |s: f64| 10.0 + 5.0 * (tau * s / l).sin();
    let tq = move |s: f64| 0.02 + 0.01 * (tau * s / l).cos();
    let text = synth_log(&an, pass, 6.0, 0.0, 1.0, &err, &tq);
    let log = Log::from_csv(&text).unwrap();
    let obs = Observation::new(&geom, pass, &log, &LearnSettings::default()).unwrap();
    assert_eq!(obs.rows.len(), 501);
    assert!(obs.report.coverage > 0.999, "{}", obs.report);
    assert!(obs.report.dropped.is_empty(), "{}", obs.report);
    let mut worst = [0.0f64; 3];
    for r in obs.rows.iter().flatten() {
        worst[0] = worst[0].max((r.feed_mm_s - 6.0).abs());
        worst[1] = worst[1].max((r.contour_error_um - err(r.s_mm)).abs());
        worst[2] = worst[2].max((r.torque_nm.unwrap() - tq(r.s_mm)).abs());
    }
    assert!(worst[0] < 0.01, "feed off by {} mm/s", worst[0]);
    assert!(worst[1] < 0.3, "contour error off by {} µm", worst[1]);
    assert!(worst[2] < 2e-4, "torque off by {} N·m", worst[2]);
}

#[test]
fn learn_logs_with_problems_keep_the_usable_part() {
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let settings = LearnSettings::default();
    let flat = |_: f64| 8.0;
    let tq = |_: f64| 0.03;
    // A log that ends at 60 % of the pass.
    let text = synth_log(&an, 0, 6.0, 0.0, 0.6, &flat, &tq);
    let obs = Observation::new(&geom, 0, &Log::from_csv(&text).unwrap(), &settings).unwrap();
    let have = obs.rows.iter().filter(|r| r.is_some()).count();
    assert!((0.5..0.7).contains(&obs.report.coverage), "{}", obs.report);
    assert!(have > 250 && have < 350, "{have}");
    assert!(
        obs.report.to_string().contains("have no sample"),
        "{}",
        obs.report
    );
    // NaN rows and a gap: dropped and counted, the rest kept.
    let mut lines: Vec<String> = synth_log(&an, 0, 6.0, 0.0, 1.0, &flat, &tq)
        .lines()
        .map(String::from)
        .collect();
    for (line, field) in [(100, 1), (200, 4)] {
        let mut f: Vec<&str> = lines[line].split(',').collect();
        f[field] = "NaN";
        lines[line] = f.join(",");
    }
    lines.drain(3000..3500);
    // The first 50 samples still above the pass, as in a plunge.
    for line in &mut lines[1..=50] {
        let mut f: Vec<&str> = line.split(',').collect();
        f[3] = "0.5";
        f[6] = "0.5";
        *line = f.join(",");
    }
    let log = Log::from_csv(&lines.join("\n")).unwrap();
    assert_eq!(log.samples.len() + 2, log.rows_read, "{:?}", log.dropped);
    let obs = Observation::new(&geom, 0, &log, &settings).unwrap();
    assert_eq!(obs.report.gaps, 1, "{}", obs.report);
    let text = obs.report.to_string();
    assert!(text.contains("non-finite"), "{text}");
    assert!(text.contains("50 rows: not at the pass's Z"), "{text}");
    assert!(
        obs.report.coverage > 0.97 && obs.report.coverage < 0.999,
        "{text}"
    );
    // The log of another pass of the same level: refused, and the right one is named.
    let other = synth_log(&an, 1, 6.0, 0.0, 1.0, &flat, &tq);
    let e = Observation::new(&geom, 0, &Log::from_csv(&other).unwrap(), &settings).unwrap_err();
    assert!(
        matches!(e, LearnError::WrongPass { pass: 0, .. })
            && e.to_string().contains("follows pass 1"),
        "{e}"
    );
    // The same contour one level down: only Z tells, and it does.
    let lower = synth_log(&an, 6, 6.0, 0.0, 1.0, &flat, &tq);
    let e = Observation::new(&geom, 0, &Log::from_csv(&lower).unwrap(), &settings).unwrap_err();
    assert!(
        e.to_string()
            .contains("Z = -3.000 mm but pass 0 is at Z = -1.500"),
        "{e}"
    );
    // A log of another part.
    let gear = analysis("gear.nc");
    let g = synth_log(&gear, 0, 6.0, 0.0, 1.0, &flat, &tq);
    let e = Observation::new(&geom, 0, &Log::from_csv(&g).unwrap(), &settings).unwrap_err();
    assert!(e.to_string().contains("another part"), "{e}");
    assert!(matches!(
        Observation::new(&geom, 99, &log, &settings),
        Err(LearnError::NoSuchPass { pass: 99, .. })
    ));
}

/// Deterministic standard normal numbers (xorshift + Box–Muller).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn truth_err(v: f64, g: &GeomFeatures) -> f64 {
    1.5 * v + 2.0 * g.dx_ds + 1.0 * g.dy_ds + 2.0 * g.curvature_per_mm + 3.0 * g.radial_depth_mm
}

fn truth_tq(v: f64, g: &GeomFeatures) -> f64 {
    0.004 * v + 0.002 * g.curvature_per_mm + 0.01 * g.radial_depth_mm
}

/// Training rows of `pass` from the known truth at feed `v` (varied a little along the pass)
/// with Gaussian noise.
fn synth_observation(geom: &Geometry, pass: usize, v: f64, rng: &mut Rng) -> Observation {
    let (_, table, row) = geom.table_of(pass).unwrap();
    let lc = *table.s_star_mm.last().unwrap();
    let rows = (0..501)
        .map(|k| {
            let s = row.from_contour(lc * k as f64 / 500.0, &table.s_star_mm);
            let g = GeomFeatures::at(geom, pass, s);
            let feed = v * (1.0 + 0.05 * (k as f64 * 0.37).sin());
            Some(TrainingRow {
                s_mm: s,
                feed_mm_s: feed,
                contour_error_um: truth_err(feed, &g) + 0.5 * rng.normal(),
                torque_nm: Some(truth_tq(feed, &g) + 0.001 * rng.normal()),
                samples: 30,
                geom: g,
            })
        })
        .collect();
    Observation {
        pass,
        rows,
        report: Default::default(),
    }
}

#[test]
fn learn_known_linear_truth_converges_and_bounds_cover_it() {
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass).unwrap();
    // Levels 0 and 1, each pass at its own feed.
    let feeds = [
        6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.75, 8.0, 9.5, 11.0, 12.0, 13.0,
    ];
    let mut rms_after = Vec::new();
    for (i, &v) in feeds.iter().enumerate() {
        store.add(synth_observation(&geom, i, v, &mut rng), "synthetic");
        // Error of the mean on the unseen level 2 at a feed seen in training.
        let mut se = 0.0;
        let mut n = 0;
        for pass in 12..18 {
            let p = store.predictor(&geom, pass).unwrap().at_points();
            for (i, &s) in p.points_s_mm().iter().enumerate() {
                let g = GeomFeatures::at(&geom, pass, s);
                se += (p.predict(i, 10.0).contour_error_um.mean - truth_err(10.0, &g)).powi(2);
                n += 1;
            }
        }
        rms_after.push((se / n as f64).sqrt());
    }
    eprintln!("rms of the mean on level 2 after 1..=12 passes, um: {rms_after:.3?}");
    // The mean converges: once the feed varies (pass 7 on), more data, smaller error.
    assert!(rms_after[11] < 0.5 * rms_after[6], "{rms_after:?}");
    assert!(rms_after[11] < 0.6, "{rms_after:?}");
    // 3σ covers the noiseless truth at ≥ 99 % of points, for both quantities.
    let (mut covered, mut total) = (0usize, 0usize);
    for pass in 0..18 {
        let p = store.predictor(&geom, pass).unwrap().at_points();
        for (i, &s) in p.points_s_mm().iter().enumerate() {
            let g = GeomFeatures::at(&geom, pass, s);
            for v in [6.0, 9.0, 12.0] {
                let b = p.predict(i, v);
                let e = &b.contour_error_um;
                let t = &b.torque_nm;
                covered += usize::from((e.mean - truth_err(v, &g)).abs() <= 3.0 * e.sigma);
                covered += usize::from((t.mean - truth_tq(v, &g)).abs() <= 3.0 * t.sigma);
                total += 2;
                assert!(e.sigma.is_finite() && e.sigma > 0.0);
            }
        }
    }
    let share = covered as f64 / total as f64;
    eprintln!("3-sigma coverage of the noiseless truth: {covered} of {total}");
    assert!(share >= 0.99, "covered {covered} of {total}");
    // And the bands are not vacuous: σ is a few times the noise, not hundreds.
    let report = store.fit_report(&geom, 14, Strategy::PassToPass).unwrap();
    assert!(
        report.sigma_eta_um < 10.0 && report.sigma_eta_um > 0.3,
        "{}",
        report.sigma_eta_um
    );
    assert_eq!(report.logs_used.len(), 12);
    eprintln!(
        "sigma_eta = {:.3} um, {:.5} N·m (noise 0.5 um, 0.001 N·m)",
        report.sigma_eta_um, report.sigma_eta_nm
    );
}

#[test]
fn learn_noise_adaptation_follows_eq_9_10() {
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let settings = LearnSettings::default();
    let (_, table, row) = geom.table_of(0).unwrap();
    let lc = *table.s_star_mm.last().unwrap();
    // Targets that are a function of the sample point j only: 0 on the first log, c_j on the
    // second. The model of the first log predicts exactly 0 (Φᵀy = 0), so the replay's
    // residuals on the second are c_j; all at one feed, the noise curve is flat at their
    // mean square, and the one replayed log is its own worst.
    let obs = |pass: usize, c: &dyn Fn(usize) -> f64| Observation {
        pass,
        rows: (0..501)
            .map(|k| {
                let j = ((k as f64) / 5.0).round() as usize;
                let s = row.from_contour(lc * k as f64 / 500.0, &table.s_star_mm);
                Some(TrainingRow {
                    s_mm: s,
                    feed_mm_s: 6.0,
                    contour_error_um: c(j),
                    torque_nm: Some(c(j) / 1000.0),
                    samples: 10,
                    geom: GeomFeatures::at(&geom, pass, s),
                })
            })
            .collect(),
        report: Default::default(),
    };
    let mut store = Store::new(&geom, settings.clone(), Strategy::PassToPass).unwrap();
    store.add(obs(0, &|_| 0.0), "zero");
    let r = store.fit_report(&geom, 0, Strategy::PassToPass).unwrap();
    assert_eq!(r.sigma_eta_um, settings.initial_noise_um);
    assert_eq!(r.sigma_eta_nm, settings.initial_noise_nm);
    assert!(r.replay.is_empty());
    store.add(obs(1, &|j| 0.1 * j as f64), "ramp");
    let r = store.fit_report(&geom, 0, Strategy::PassToPass).unwrap();
    assert_eq!(r.replay.len(), 1);
    let rms = ((0..501)
        .map(|k| (0.1 * ((k as f64) / 5.0).round()).powi(2))
        .sum::<f64>()
        / 501.0)
        .sqrt();
    assert!(
        (r.sigma_eta_um - rms).abs() < 1e-9,
        "{} {rms}",
        r.sigma_eta_um
    );
    assert!(
        (r.sigma_eta_nm - rms / 1000.0).abs() < 1e-12,
        "{}",
        r.sigma_eta_nm
    );
    // Level to level: pass 1 has no earlier-level twin among the logs, nothing to replay.
    let r = store.fit_report(&geom, 1, Strategy::LevelToLevel).unwrap();
    assert!(r.replay.is_empty());
    assert_eq!(r.sigma_eta_um, settings.initial_noise_um);
    assert_eq!(r.logs_used, vec![1]);
    // The same pass one level down trains on both levels' logs of pass 1 only.
    assert_eq!(
        store
            .fit_report(&geom, 7, Strategy::LevelToLevel)
            .unwrap()
            .logs_used,
        vec![1]
    );
    // Predictions widen with σ_η: the prior-to-noise ratio ties the prior to it.
    let p = store.predictor(&geom, 0).unwrap();
    assert!(p.predict(0, 6.0).contour_error_um.sigma >= rms);
}

#[test]
fn learn_predictor_points_derivatives_and_empty_store() {
    let an = analysis("airfoil.nc");
    let geom = geometry(&an);
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass).unwrap();
    // Without data: the prior, finite, mean 0.
    let p = store.predictor(&geom, 3).unwrap();
    assert_eq!(p.points_s_mm().len(), 101);
    assert!(p.points_s_mm().windows(2).all(|w| w[0] <= w[1]));
    let l = an.passes[3].path.length();
    assert!(p.points_s_mm().iter().all(|&s| (0.0..=l).contains(&s)));
    let b = p.predict(0, 6.0);
    assert_eq!(b.contour_error_um.mean, 0.0);
    assert!(b.contour_error_um.sigma.is_finite() && b.torque_nm.sigma.is_finite());
    // Out of range: an unbounded band, no panic.
    assert!(p.predict(101, 6.0).contour_error_um.bound().is_infinite());
    let mut rng = Rng(7);
    for (i, v) in [(0, 6.0), (1, 8.0), (6, 10.0)] {
        store.add(synth_observation(&geom, i, v, &mut rng), "synthetic");
    }
    let p = store.predictor(&geom, 13).unwrap();
    for i in [0, 37, 100] {
        for v in [3.0, 9.0, 15.0] {
            let h = 1e-4;
            let (a, b, c) = (p.predict(i, v - h), p.predict(i, v), p.predict(i, v + h));
            for (lo, mid, hi) in [
                (a.contour_error_um, b.contour_error_um, c.contour_error_um),
                (a.torque_nm, b.torque_nm, c.torque_nm),
            ] {
                let dm = (hi.mean - lo.mean) / (2.0 * h);
                let ds = (hi.sigma - lo.sigma) / (2.0 * h);
                let db = (hi.bound() - lo.bound()) / (2.0 * h);
                let tol = |x: f64| 1e-5 * (1.0 + x.abs());
                assert!((dm - mid.d_mean_d_feed).abs() < tol(dm), "{dm} {mid:?}");
                assert!((ds - mid.d_sigma_d_feed).abs() < tol(ds), "{ds} {mid:?}");
                assert!((db - mid.d_bound_d_feed()).abs() < tol(db), "{db} {mid:?}");
            }
        }
    }
    // The evaluation helper: zero error against the model's own predictions.
    let obs = synth_observation(&geom, 13, 9.0, &mut rng);
    let m = p.measured_points(&obs);
    assert_eq!(m.iter().filter(|x| x.is_some()).count(), 101);
    let r = prediction_rms(&p, &m);
    assert_eq!(r.points, 101);
    assert!(r.contour_um.is_finite() && r.contour_um < 3.0, "{r:?}");
}

#[test]
fn learn_store_round_trip_and_refusals() {
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::LevelToLevel).unwrap();
    let flat = |_: f64| 8.0;
    let tq = |_: f64| 0.03;
    let text = synth_log(&an, 2, 6.0, 0.0, 1.0, &flat, &tq);
    store
        .add_log(&geom, 2, &Log::from_csv(&text).unwrap(), "pass2.csv")
        .unwrap();
    let again = store.add_log(&geom, 2, &Log::from_csv(&text).unwrap(), "copy.csv");
    assert!(
        matches!(&again, Err(LearnError::Duplicate { pass: 2, existing }) if existing == "pass2.csv"),
        "{again:?}"
    );
    assert_eq!(store.logs.len(), 1);
    let json = store.to_json();
    let back = Store::from_json(&json, &geom).unwrap();
    assert!(back == store, "the store changed on its way through JSON");
    // Another part.
    let gear = analysis("gear.nc");
    let ggeom = geometry(&gear);
    assert!(matches!(
        Store::from_json(&json, &ggeom),
        Err(StoreError::OtherPart { .. })
    ));
    // Another tool.
    let g2 = Geometry::new(&an, &FeatureSettings::default(), 6.0).unwrap();
    assert!(matches!(
        Store::from_json(&json, &g2),
        Err(StoreError::OtherTool { .. })
    ));
    // Corrupt, truncated, another version, another file altogether.
    for (bad, want) in [
        (&json[..json.len() / 2], "not a feedopt model store"),
        ("{}", "not a feedopt model store"),
        ("[1,2]", "not a feedopt model store"),
        (
            &json.replacen("\"version\":1", "\"version\":7", 1),
            "version 7 is not supported",
        ),
        (
            &json.replacen("\"pass\":2", "\"pass\":2000", 1),
            "does not fit the part",
        ),
    ] {
        let e = Store::from_json(bad, &geom).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    }
}

fn feedopt(args: &[&str]) -> std::process::Output {
    crate::run::feedopt(args, None)
}

#[test]
fn learn_cli_creates_updates_predicts_and_never_half_writes() {
    let an = analysis("tensile.nc");
    let dir = std::env::temp_dir().join(format!("feedopt-learn-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let err = |s: f64| 8.0 + 0.02 * s;
    let tq = |_: f64| 0.03;
    for (pass, v) in [(0usize, 6.0), (1, 9.0)] {
        std::fs::write(
            dir.join(format!("p{pass}.csv")),
            synth_log(&an, pass, v, 0.0, 1.0, &err, &tq),
        )
        .unwrap();
    }
    let model = dir.join("model.json");
    let m = model.to_str().unwrap();
    let log0 = dir.join("p0.csv");
    let log1 = dir.join("p1.csv");
    let out = feedopt(&[
        "learn",
        "--program",
        "samples/tensile.nc",
        "--pass",
        "0",
        "--log",
        log0.to_str().unwrap(),
        "--model",
        m,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("created"), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("pass-to-pass models of pass 0: trained on 1 log"),
        "{stdout}"
    );
    assert_eq!(stdout.lines().count(), 2 + 101, "{stdout}");
    let out = feedopt(&[
        "learn",
        "--program",
        "samples/tensile.nc",
        "--pass",
        "1",
        "--log",
        log1.to_str().unwrap(),
        "--model",
        m,
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fit"]["logs_used"].as_array().unwrap().len(), 2);
    assert_eq!(v["fit"]["replay"].as_array().unwrap().len(), 1);
    let saved = std::fs::read(&model).unwrap();
    // Predict: one JSON object per point, bounds above means.
    let out = feedopt(&[
        "predict",
        "--program",
        "samples/tensile.nc",
        "--pass",
        "3",
        "--model",
        m,
        "--feed",
        "480",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 101);
    for r in &rows {
        let e = &r["contour_error_um"];
        assert!(e["bound"].as_f64().unwrap() > e["mean"].as_f64().unwrap());
        assert!((r["feed_mm_s"].as_f64().unwrap() - 8.0).abs() < 1e-12);
    }
    // A log of the wrong pass, another part's program, a corrupt store: refused, store intact.
    let out = feedopt(&[
        "learn",
        "--program",
        "samples/tensile.nc",
        "--pass",
        "2",
        "--log",
        log1.to_str().unwrap(),
        "--model",
        m,
    ]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("wrong pass") && stderr.contains("follows pass 1"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&model).unwrap(), saved);
    let out = feedopt(&[
        "predict",
        "--program",
        "samples/gear.nc",
        "--pass",
        "0",
        "--model",
        m,
        "--feed",
        "360",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("another part"));
    let bad = dir.join("bad.json");
    std::fs::write(&bad, &saved[..saved.len() / 3]).unwrap();
    let out = feedopt(&[
        "learn",
        "--program",
        "samples/tensile.nc",
        "--pass",
        "0",
        "--log",
        log0.to_str().unwrap(),
        "--model",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a feedopt model store"));
    assert_eq!(std::fs::read(&bad).unwrap(), &saved[..saved.len() / 3]);
    // No temporary file is left beside the store.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn learn_readme_examples_parse() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let start = readme.find("### Measurement logs").unwrap();
    let blocks: Vec<&str> = readme[start..]
        .split("```json\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap())
        .take(2)
        .collect();
    let mapping: feedopt::learn::ColumnMapping = serde_json::from_str(blocks[0]).unwrap();
    assert!(mapping.validate().is_ok());
    let settings: LearnSettings = serde_json::from_str(blocks[1]).unwrap();
    assert_eq!(settings, LearnSettings::default());
}

#[test]
fn learn_prediction_error_falls_as_passes_are_added() {
    // The helper the twin-log tests will use, on synthetic truth: each pass is predicted
    // before it is added.
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let mut rng = Rng(11);
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass).unwrap();
    let mut errs = Vec::new();
    for (pass, v) in [
        (0, 6.0),
        (1, 7.0),
        (2, 9.0),
        (3, 11.0),
        (4, 13.0),
        (5, 8.0),
        (6, 10.0),
    ] {
        let obs = synth_observation(&geom, pass, v, &mut rng);
        errs.push(
            store
                .prediction_error(&geom, &obs, Strategy::PassToPass)
                .unwrap()
                .contour_um,
        );
        store.add(obs, "synthetic");
    }
    eprintln!("rms error on the next pass before it is added, um: {errs:.3?}");
    // From the prior's error (the full signal) down to near the noise (0.5 µm).
    assert!(errs[6] < 0.1 * errs[0] && errs[6] < errs[1], "{errs:?}");
    assert!(errs[6] < 1.0, "{errs:?}");
}

mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn learn_log_reader_never_panics(text in "\\PC{0,400}") {
            let _ = Log::from_csv(&text);
            let _ = Log::from_csv(&format!(
                "t_s,x_ref_mm,y_ref_mm,z_ref_mm,x_mm,y_mm,z_mm,spindle_torque_nm,spindle_rpm\n{text}"
            ));
        }

        #[test]
        fn learn_locating_random_samples_never_panics(
            rows in proptest::collection::vec(
                (0.0f64..1.0, -80.0f64..80.0, -30.0f64..30.0, -5.0f64..1.0, -1.0f64..1.0),
                1..60,
            )
        ) {
            static AN: std::sync::OnceLock<Analysis> = std::sync::OnceLock::new();
            static GEOM: std::sync::OnceLock<Geometry<'static>> = std::sync::OnceLock::new();
            let an = AN.get_or_init(|| analysis("rounded_rectangle.nc"));
            let geom = GEOM.get_or_init(|| geometry(an));
            let mut text = String::from(
                "t_s,x_ref_mm,y_ref_mm,z_ref_mm,x_mm,y_mm,z_mm,spindle_torque_nm,spindle_rpm\n",
            );
            let mut t = 0.0;
            for (dt, x, y, z, tq) in rows {
                t += dt;
                writeln!(text, "{t},{x},{y},{z},{x},{y},{z},{tq},1").unwrap();
            }
            let log = Log::from_csv(&text).unwrap();
            for pass in 0..an.passes.len() + 1 {
                let _ = Observation::new(geom, pass, &log, &LearnSettings::default());
            }
        }
    }
}

#[test]
fn learn_pass_to_pass_beats_level_to_level_on_a_new_level() {
    // The paper's protocol on synthetic truth: level 0 at 40 %, the first pass of level 1 at
    // 45 %, the rest at higher feeds; then the unseen level 2 is predicted by both strategies.
    let an = analysis("tensile.nc");
    let geom = geometry(&an);
    let mut rng = Rng(5);
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass).unwrap();
    let feeds = [
        6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.75, 9.0, 10.0, 11.0, 12.0, 13.0,
    ];
    for (pass, &v) in feeds.iter().enumerate() {
        store.add(synth_observation(&geom, pass, v, &mut rng), "synthetic");
    }
    let (mut p2p, mut l2l) = (0.0, 0.0);
    for pass in 12..18 {
        let obs = synth_observation(&geom, pass, 12.0, &mut rng);
        p2p += store
            .prediction_error(&geom, &obs, Strategy::PassToPass)
            .unwrap()
            .contour_um;
        l2l += store
            .prediction_error(&geom, &obs, Strategy::LevelToLevel)
            .unwrap()
            .contour_um;
    }
    eprintln!(
        "mean rms on level 2 at 12 mm/s: pass-to-pass {:.3} um, level-to-level {:.3} um",
        p2p / 6.0,
        l2l / 6.0
    );
    // The measurement noise (0.5 µm) is in both; pass-to-pass is near it.
    assert!(p2p < 0.7 * l2l, "pass-to-pass {p2p}, level-to-level {l2l}");
    assert!(p2p / 6.0 < 0.6, "pass-to-pass {p2p}");
}

#[test]
fn learn_constraint_covers_the_cell_its_bound_models_the_point() {
    let an = analysis("airfoil.nc");
    let geom = geometry(&an);
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass).unwrap();
    // Sample point 40's cell (augmented rows 198..=202 by Eq. 12) peaks 5 µm above the
    // truth one row after the point's own (row 200) on every log: a peak between points.
    let mut rng = Rng(11);
    for (i, v) in [(0, 6.0), (1, 8.0), (6, 10.0), (7, 12.0)] {
        let mut obs = synth_observation(&geom, i, v, &mut rng);
        if let Some(row) = obs.rows[201].as_mut() {
            row.contour_error_um += 5.0;
        }
        store.add(obs, "synthetic");
    }
    let p = store.predictor(&geom, 13).unwrap();
    let at = p.at_points();
    // How far the cell's bound lies above the point's own.
    let excess = |i: usize| {
        let (c, o) = (p.predict(i, 9.0), at.predict(i, 9.0));
        assert!(c.torque_nm.bound() >= o.torque_nm.bound());
        c.contour_error_um.bound() - o.contour_error_um.bound()
    };
    let peak = p.sample_points().iter().position(|&j| j == 40).unwrap();
    assert!(excess(peak) > 4.5, "{}", excess(peak));
    // Elsewhere the cell's maximum lies above the point by what noise (0.5 µm) and the
    // features' change over a cell give, never below it.
    let mut others: Vec<f64> = (0..101).filter(|&i| i != peak).map(excess).collect();
    others.sort_by(f64::total_cmp);
    assert!(others[0] >= 0.0 && others[50] < 1.5, "{others:?}");
}

#[test]
fn learn_cell_bound_follows_its_deepest_row_to_a_new_feed() {
    // Torque with the removal rate, T = 0.02 + 0.03 v (1 − cos φ_e): on the gear a tooth
    // root's engagement lies between two sample points, in the cell of one of them, and its
    // torque there grows faster with the feed than at the point. Four logs at 6–7.5 mm/s,
    // as a campaign's first two levels have them, then pass 13 predicted at 10 mm/s: every
    // cell's mean reaches the law at each of its rows.
    let an = analysis("gear.nc");
    let geom = geometry(&an);
    let law = |v: f64, g: &GeomFeatures| 0.02 + 0.03 * v * (1.0 - g.engagement_rad.cos());
    let mut store = Store::new(&geom, LearnSettings::default(), Strategy::PassToPass).unwrap();
    let mut rng = Rng(23);
    for (i, v) in [(1, 6.0), (7, 6.0), (1, 6.75), (7, 7.5)] {
        let mut obs = synth_observation(&geom, i, v, &mut rng);
        for r in obs.rows.iter_mut().flatten() {
            r.torque_nm = Some(law(r.feed_mm_s, &r.geom) + 0.0005 * rng.normal());
        }
        store.add(obs, "synthetic");
    }
    let pass = 13;
    let p = store.predictor(&geom, pass).unwrap();
    let truth = synth_observation(&geom, pass, 10.0, &mut rng);
    let (_, table, _) = geom.table_of(pass).unwrap();
    let n = table.s_star_mm.len();
    // The rows Eq. 12 gives each sample point (the nearest point in contour length).
    let mut top = vec![0.0f64; n];
    for (k, r) in truth.rows.iter().enumerate() {
        let r = r.as_ref().unwrap();
        let j = ((k as f64 * (n - 1) as f64 / 500.0).round() as usize).min(n - 1);
        top[j] = top[j].max(law(10.0, &r.geom));
    }
    // The cell's mean, not its extrapolation σ, carries the deepest row: a constant excess
    // measured at the training feeds falls 0.013 N·m short of the law at 10 mm/s.
    let (mut short, mut deepest) = (Vec::new(), 0.0f64);
    let at = p.at_points();
    for (i, &j) in p.sample_points().iter().enumerate() {
        let m = p.predict(i, 10.0).torque_nm.mean;
        deepest = deepest.max(top[j] - at.predict(i, 10.0).torque_nm.mean);
        if m < top[j] - 0.002 {
            short.push((j, m, top[j]));
        }
    }
    assert!(short.is_empty(), "{short:?}");
    // The law does vary within cells: a root's row lies well above its point.
    assert!(deepest > 0.02, "{deepest}");
}
