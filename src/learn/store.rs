//! The model store and the two learning strategies (paper Sec. 2.1–2.2, Sec. 4.2).
//!
//! A [`Store`] holds the training data — one [`Observation`] per logged pass, in the order
//! they were added — with the settings and a fingerprint of the part. The posteriors are not
//! stored: they are a deterministic function of the data and settings, refitted on use (a
//! few milliseconds), so a store can never hold models that disagree with its data.
//!
//! # Strategies
//!
//! - **Pass-to-pass**: one model per sample point s*_j of the innermost contour (j = 0..100)
//!   and quantity, trained on every logged pass of the same matching table (all passes of all
//!   levels that cut this contour's family).
//! - **Level-to-level** (the baseline, the paper's part-to-part learning per pass): the models
//!   of pass p are trained only on the logs of p itself and of the passes that repeat its
//!   contour at earlier levels (`Pass::same_contour`).
//!
//! Both use the same sample points and augmentation (as the paper does for a fair comparison):
//! the A = 501 augmented points, uniform along the innermost contour, are assigned to the
//! model whose Eq. 12 interval holds them, and each training row carries the features of its
//! own point on its own pass.
//!
//! # Noise variance (Eq. 9–10)
//!
//! σ_η starts at [`LearnSettings::initial_noise_um`] / [`LearnSettings::initial_noise_nm`].
//! The logs are replayed in the order they were added: each log is predicted by the
//! strategy's model trained on the logs before it (when there are any), and every residual
//! is recorded with its log, its feed and how far that feed lay above the feeds its model
//! had been trained on — the paper's "prediction errors of past machining tasks". From the
//! residuals of the predicted pass's class (roughing, semi-finishing, finishing; of all the
//! table's while the class has none) `noise` estimates σ_η as a curve in the feed scaled by
//! the worst replayed log, never below the measurement's own noise, and the price of
//! extrapolating in feed (see its docs). The models are fitted with σ_η = 1: with a fixed
//! prior-to-noise ratio the posterior mean does not depend on σ_η, so the replay is exact
//! and needs no iteration, and the noise scales the predictive band. The residuals are
//! pooled over the matching table for both strategies.

use super::blr::{Posterior, Stats, scales};
use super::log::Log;
use super::noise::{CONTOUR, Noise, Residuals, TORQUE, beyond_mm_s};
use super::observe::{
    GeomFeatures, Geometry, LocateSettings, LogReport, Observation, TrainingRow, augmented_row_s_mm,
};
use super::{Band, LearnError, PointPrediction, Predictor};
use crate::geom::matching::Row;
use crate::geom::passes::PassClass;
use serde::{Deserialize, Serialize};

/// The format name and version written into every store.
pub const FORMAT: &str = "feedopt-model";
pub const VERSION: u32 = 1;

/// A feature of a model (Eq. 17–18, plus options).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// Feed v, mm/s (the paper's ṡ in physical units, METHOD.md).
    Feed,
    DxDs,
    DyDs,
    /// Signed curvature ρ, 1/mm.
    Curvature,
    /// Radial depth of cut α, mm.
    RadialDepth,
    /// Engagement angle φ_e, rad.
    Engagement,
    /// The feed times 1 − cos φ_e, mm/s: the removal rate per unit of tool radius and of
    /// axial depth (a straight edge engages φ_e = acos(1 − a/r) at radial depth a, so
    /// r (1 − cos φ_e) is the width of cut the tool meets). The cutting force, and with it
    /// the torque and the deflection, grows with it; the engagement angle sees the load
    /// where the radial depth cannot (the roots of gear teeth, paper Sec. 5).
    FeedLoad,
    /// The feed times sin(min(φ_e, 90°)), mm/s: the thickest chip a flute cuts over its
    /// engagement, per unit of feed per tooth (the chip f_t cos ψ peaks at the arc's end
    /// nearest the feed direction: f_t sin φ_e for an engagement under 90°, f_t beyond). The
    /// campaign's targets are window maxima (`Aggregate::Max`), and the peak of a flute's
    /// torque follows its thickest chip, not the removal rate [`Feature::FeedLoad`]
    /// measures: on the airfoil (seed 4, nomad3) the semi-finishing passes 8 and 9 ran
    /// 0.009–0.014 N·m above a `feed_load` model that had learned the feed from the 0.6 mm
    /// cuts (five and eight of their points over the 3σ bound). The campaign's torque model
    /// has it beside `feed_load` (`CampaignSettings::default`, whose targets are window
    /// maxima); in place of `feed_load` in both models it lifted the airfoil's lowest
    /// coverage to 0.98–0.995, but let first finishing passes of a level run feeds whose
    /// contour error the model underestimated (README, "Tight, calibrated bounds").
    FeedChip,
    /// A constant 1.
    Intercept,
}

impl Feature {
    fn value(self, feed_mm_s: f64, g: &GeomFeatures) -> f64 {
        match self {
            Feature::Feed => feed_mm_s,
            Feature::DxDs => g.dx_ds,
            Feature::DyDs => g.dy_ds,
            Feature::Curvature => g.curvature_per_mm,
            Feature::RadialDepth => g.radial_depth_mm,
            Feature::Engagement => g.engagement_rad,
            Feature::FeedLoad => feed_mm_s * (1.0 - g.engagement_rad.cos()),
            Feature::FeedChip => feed_mm_s * peak_chip_factor(g.engagement_rad),
            Feature::Intercept => 1.0,
        }
    }

    /// d(value)/d(feed): every feature is linear in the feed.
    fn d_value_d_feed(self, g: &GeomFeatures) -> f64 {
        match self {
            Feature::Feed => 1.0,
            Feature::FeedLoad => 1.0 - g.engagement_rad.cos(),
            Feature::FeedChip => peak_chip_factor(g.engagement_rad),
            _ => 0.0,
        }
    }
}

/// The thickest chip over an engagement of `engagement_rad`, per unit of feed per tooth:
/// sin φ_e up to 90°, 1 beyond ([`Feature::FeedChip`]).
fn peak_chip_factor(engagement_rad: f64) -> f64 {
    engagement_rad.clamp(0.0, std::f64::consts::FRAC_PI_2).sin()
}

fn phi(features: &[Feature], feed_mm_s: f64, g: &GeomFeatures) -> Vec<f64> {
    features.iter().map(|f| f.value(feed_mm_s, g)).collect()
}

/// Which passes train the models of a pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    #[default]
    PassToPass,
    LevelToLevel,
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Strategy::PassToPass => "pass-to-pass",
            Strategy::LevelToLevel => "level-to-level",
        })
    }
}

impl std::str::FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "pass-to-pass" => Ok(Strategy::PassToPass),
            "level-to-level" => Ok(Strategy::LevelToLevel),
            _ => Err(format!(
                "unknown strategy '{s}' (expected pass-to-pass or level-to-level)"
            )),
        }
    }
}

/// Settings of learning, with their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnSettings {
    /// Contour-error features. Default [feed, dx_ds, dy_ds, curvature, radial_depth]
    /// (Eq. 17) and feed_load.
    pub contour_features: Vec<Feature>,
    /// Torque features. Default [feed, curvature] (Eq. 18 without radial_depth) and
    /// feed_load.
    pub torque_features: Vec<Feature>,
    /// σ_β² / σ_η², the prior-to-noise variance ratio (the inverse of the ridge factor, for
    /// features scaled to unit RMS). Default 100.
    pub prior_to_noise_ratio: f64,
    /// σ_η of contour error before any prediction error is known, µm. Default 1.
    pub initial_noise_um: f64,
    /// σ_η of torque before any prediction error is known, N·m. Default 0.002.
    pub initial_noise_nm: f64,
    /// Augmented training points along the innermost contour (paper: 501). Default 501.
    pub augmented_points: usize,
    pub locate: LocateSettings,
}

impl Default for LearnSettings {
    fn default() -> Self {
        use Feature::*;
        LearnSettings {
            contour_features: vec![Feed, DxDs, DyDs, Curvature, RadialDepth, FeedLoad],
            torque_features: vec![Feed, Curvature, FeedLoad],
            prior_to_noise_ratio: 100.0,
            initial_noise_um: 1.0,
            initial_noise_nm: 0.002,
            augmented_points: 501,
            locate: LocateSettings::default(),
        }
    }
}

impl LearnSettings {
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |m: String| Err(LearnError::Settings(m));
        for (name, v) in [
            ("prior_to_noise_ratio", self.prior_to_noise_ratio),
            ("initial_noise_um", self.initial_noise_um),
            ("initial_noise_nm", self.initial_noise_nm),
            ("locate.on_pass_tol_mm", self.locate.on_pass_tol_mm),
            ("locate.z_tol_mm", self.locate.z_tol_mm),
            ("locate.gap_factor", self.locate.gap_factor),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be a positive number, got {v}"));
            }
        }
        if !(1e-6..=1e6).contains(&self.prior_to_noise_ratio) {
            return bad(format!(
                "prior_to_noise_ratio must be in 1e-6..=1e6, got {}",
                self.prior_to_noise_ratio
            ));
        }
        if !(0.0..=1.0).contains(&self.locate.min_on_pass) {
            return bad(format!(
                "locate.min_on_pass must be in 0..=1, got {}",
                self.locate.min_on_pass
            ));
        }
        for (name, f) in [
            ("contour_features", &self.contour_features),
            ("torque_features", &self.torque_features),
        ] {
            if f.is_empty() {
                return bad(format!("{name} is empty"));
            }
            for (i, a) in f.iter().enumerate() {
                if f[..i].contains(a) {
                    return bad(format!("{name} lists {a:?} twice"));
                }
            }
        }
        if self.augmented_points < crate::geom::matching::N_SAMPLES
            || self.augmented_points > 100_000
        {
            return bad(format!(
                "augmented_points must be in {}..=100000, got {}",
                crate::geom::matching::N_SAMPLES,
                self.augmented_points
            ));
        }
        Ok(())
    }
}

/// The model for each augmented point (Eq. 12): point k goes to the sample point j whose
/// interval ((s_{j−1}+s_j)/2, (s_j+s_{j+1})/2) holds it; the first and last intervals extend
/// to the ends, and a point exactly on a boundary goes to the lower j.
pub fn assign_eq12(s_points: &[f64], s_aug: &[f64]) -> Vec<usize> {
    let bounds: Vec<f64> = s_points.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
    s_aug
        .iter()
        .map(|&s| bounds.partition_point(|&b| b < s))
        .collect()
}

/// A store file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StoreError {
    #[error("not a feedopt model store: {0}")]
    Corrupt(String),
    #[error("model store version {found} is not supported (this feedopt reads version {VERSION})")]
    Version { found: u64 },
    #[error(
        "the model store belongs to another part (fingerprint {stored}, this program's is {found}): use a new --model file for this part"
    )]
    OtherPart { stored: String, found: String },
    #[error("the model store was built with a {stored} mm tool, this job uses {found} mm")]
    OtherTool { stored: f64, found: f64 },
}

/// One logged pass in the store.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogRecord {
    /// Where the log came from (a file name), for reports.
    pub source: String,
    pub observation: Observation,
}

/// The training data of one part, its settings and fingerprint. See the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Store {
    pub format: String,
    pub version: u32,
    pub fingerprint: String,
    /// Number of passes of the part.
    pub passes: usize,
    pub tool_diameter_mm: f64,
    /// The default strategy of `predictor`.
    pub strategy: Strategy,
    pub settings: LearnSettings,
    pub logs: Vec<LogRecord>,
}

fn target(row: &TrainingRow, q: usize) -> Option<f64> {
    if q == CONTOUR {
        Some(row.contour_error_um)
    } else {
        row.torque_nm
    }
}

/// Fit statistics of one sample point's models.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelStats {
    pub j: usize,
    pub s_star_mm: f64,
    /// Training rows of the contour-error and torque models.
    pub rows_contour: usize,
    pub rows_torque: usize,
    /// In-sample RMS residual of the posterior mean (None without rows).
    pub rms_contour_um: Option<f64>,
    pub rms_torque_nm: Option<f64>,
    /// Posterior mean weights per raw feature (in the order of the settings' feature lists).
    pub contour_weights: Vec<f64>,
    pub torque_weights: Vec<f64>,
}

/// One step of the Eq. 9–10 replay: a log predicted by the models of the logs before it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayStep {
    /// Index into [`Store::logs`].
    pub log: usize,
    pub pass: usize,
    /// Logs the prediction was trained on.
    pub trained_on: usize,
    pub rms_contour_um: Option<f64>,
    pub rms_torque_nm: Option<f64>,
}

/// What a fit did, for reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitReport {
    pub strategy: Strategy,
    pub pass: usize,
    /// Indices into [`Store::logs`] of the logs the models were trained on.
    pub logs_used: Vec<usize>,
    /// σ_η of the pass's class at zero feed (√a², floored), µm and N·m; at feed v it is
    /// √(a² + b²v²) times the worst log's margin (`noise`).
    pub sigma_eta_um: f64,
    pub sigma_eta_nm: f64,
    pub replay: Vec<ReplayStep>,
    pub models: Vec<ModelStats>,
}

/// Posteriors of one pass: per quantity, per sample point j.
struct ModelSet {
    posts: [Vec<Posterior>; 2],
    noise: [Noise; 2],
    /// Per quantity and sample point, the highest trusted feed of its model
    /// (`trusted_feed_logs`), mm/s.
    feed_hi_mm_s: [Vec<f64>; 2],
    /// Per quantity and sample point, the cell's excess over the point (`cell_excess`).
    excess: [Vec<f64>; 2],
    used: Vec<usize>,
    replay: Vec<ReplayStep>,
}

/// Per log and quantity, the raw statistics per sample point.
type LogStats = [Vec<Stats>; 2];

/// The logs of `logs` whose feeds a model of quantity `q` of a pass of class `class` trusts:
/// for the contour error all of them (the axes' response to feed and curvature is the same
/// on every pass), for the torque only those of passes of `class`: torque follows the cut's
/// load, and a roughing pass run fast says little of a semi-finishing pass's torque at that
/// feed (on the airfoil, seed 4, nomad3, the first optimized semi-finishing pass after a
/// fast roughing one measured 0.01 N·m over a mean the roughing data had set, under a σ of
/// 0.0026 N·m read off the class's replays at 40 %, and broke T_max twice).
fn trusted_feed_logs(
    q: usize,
    logs: &[usize],
    class_of: impl Fn(usize) -> Option<PassClass>,
    class: Option<PassClass>,
) -> Vec<usize> {
    logs.iter()
        .copied()
        .filter(|&i| q == CONTOUR || class_of(i) == class)
        .collect()
}

/// Per sample point, the highest feed over the logs `used` (of `feeds`, per log and
/// point), mm/s.
fn feed_hi(used: &[usize], feeds: &[Vec<f64>], n_points: usize) -> Vec<f64> {
    let mut hi = vec![0.0f64; n_points];
    for f in used.iter().filter_map(|&i| feeds.get(i)) {
        for (h, &v) in hi.iter_mut().zip(f) {
            *h = h.max(v);
        }
    }
    hi
}

impl Store {
    /// An empty store for the part of `geom`.
    pub fn new(
        geom: &Geometry,
        settings: LearnSettings,
        strategy: Strategy,
    ) -> Result<Store, LearnError> {
        settings.validate()?;
        Ok(Store {
            format: FORMAT.into(),
            version: VERSION,
            fingerprint: geom.fingerprint().to_string(),
            passes: geom.analysis.passes.len(),
            tool_diameter_mm: geom.tool_diameter_mm,
            strategy,
            settings,
            logs: Vec::new(),
        })
    }

    /// Reads a store and checks it belongs to the part of `geom`.
    pub fn from_json(text: &str, geom: &Geometry) -> Result<Store, StoreError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        if v.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(StoreError::Corrupt(format!(
                "no \"format\": \"{FORMAT}\" field"
            )));
        }
        match v.get("version").and_then(|f| f.as_u64()) {
            Some(n) if n == u64::from(VERSION) => {}
            Some(n) => return Err(StoreError::Version { found: n }),
            None => return Err(StoreError::Corrupt("no \"version\" field".into())),
        }
        let store: Store =
            serde_json::from_value(v).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        if store.fingerprint != geom.fingerprint() || store.passes != geom.analysis.passes.len() {
            return Err(StoreError::OtherPart {
                stored: store.fingerprint,
                found: geom.fingerprint().to_string(),
            });
        }
        if (store.tool_diameter_mm - geom.tool_diameter_mm).abs() > 1e-9 {
            return Err(StoreError::OtherTool {
                stored: store.tool_diameter_mm,
                found: geom.tool_diameter_mm,
            });
        }
        store
            .settings
            .validate()
            .map_err(|e| StoreError::Corrupt(e.to_string()))?;
        for (i, r) in store.logs.iter().enumerate() {
            let o = &r.observation;
            let ok = o.pass < store.passes
                && geom.table_of(o.pass).is_some()
                && o.rows.len() == store.settings.augmented_points
                && o.rows.iter().flatten().all(|r| {
                    [
                        r.s_mm,
                        r.feed_mm_s,
                        r.contour_error_um,
                        r.torque_nm.unwrap_or(0.0),
                    ]
                    .iter()
                    .all(|v| v.is_finite())
                });
            if !ok {
                return Err(StoreError::Corrupt(format!(
                    "log {i} ({}) does not fit the part or the settings",
                    r.source
                )));
            }
        }
        Ok(store)
    }

    /// The store as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a store of finite numbers serializes")
    }

    /// Locates `log` on `pass`, adds it and returns what was kept and dropped. A log whose
    /// training rows equal those of a log already in the store is refused: adding it twice
    /// would count its evidence twice.
    pub fn add_log(
        &mut self,
        geom: &Geometry,
        pass: usize,
        log: &Log,
        source: &str,
    ) -> Result<&LogReport, LearnError> {
        let obs = Observation::new(geom, pass, log, &self.settings)?;
        if let Some(old) = self
            .logs
            .iter()
            .find(|r| r.observation.pass == pass && r.observation.rows == obs.rows)
        {
            return Err(LearnError::Duplicate {
                pass,
                existing: old.source.clone(),
            });
        }
        self.add(obs, source);
        Ok(&self.logs.last().expect("just pushed").observation.report)
    }

    /// Adds an observation made with this store's settings.
    pub fn add(&mut self, observation: Observation, source: &str) {
        self.logs.push(LogRecord {
            source: source.to_string(),
            observation,
        });
    }

    fn features(&self, q: usize) -> &[Feature] {
        if q == CONTOUR {
            &self.settings.contour_features
        } else {
            &self.settings.torque_features
        }
    }

    fn assignment(&self, n_points: usize) -> Vec<usize> {
        let na = self.settings.augmented_points;
        let pts: Vec<f64> = (0..n_points).map(|j| j as f64).collect();
        let aug: Vec<f64> = (0..na)
            .map(|k| k as f64 * (n_points - 1) as f64 / (na - 1) as f64)
            .collect();
        assign_eq12(&pts, &aug)
    }

    fn log_stats(&self, assign: &[usize], n_points: usize) -> Vec<LogStats> {
        self.logs
            .iter()
            .map(|r| {
                let mut out: LogStats = [CONTOUR, TORQUE].map(|q| {
                    (0..n_points)
                        .map(|_| Stats::new(self.features(q).len()))
                        .collect()
                });
                for (k, row) in r.observation.rows.iter().enumerate() {
                    let (Some(row), Some(&j)) = (row, assign.get(k)) else {
                        continue;
                    };
                    for q in [CONTOUR, TORQUE] {
                        if let Some(y) = target(row, q) {
                            out[q][j].add(&phi(self.features(q), row.feed_mm_s, &row.geom), y);
                        }
                    }
                }
                out
            })
            .collect()
    }

    /// Per log, the highest feed of its rows at each sample point, mm/s (0 where it has none).
    fn log_feed_hi(&self, assign: &[usize], n_points: usize) -> Vec<Vec<f64>> {
        self.logs
            .iter()
            .map(|r| {
                let mut hi = vec![0.0f64; n_points];
                for (k, row) in r.observation.rows.iter().enumerate() {
                    if let (Some(row), Some(h)) = (row, assign.get(k).and_then(|&j| hi.get_mut(j)))
                    {
                        *h = h.max(row.feed_mm_s);
                    }
                }
                hi
            })
            .collect()
    }

    /// Per quantity and sample point j, the mean excess over the logs `used` of the
    /// point's cell maximum (the highest target of the rows Eq. 12 gives model j) over the
    /// row at s*_j itself, unit; 0 where a log lacks either. See [`PassPredictor`].
    fn cell_excess(&self, used: &[usize], assign: &[usize], n_points: usize) -> [Vec<f64>; 2] {
        let mut out = [
            vec![(0.0f64, 0usize); n_points],
            vec![(0.0f64, 0usize); n_points],
        ];
        for i in used {
            let rows = &self.logs[*i].observation.rows;
            for q in [CONTOUR, TORQUE] {
                let mut top = vec![f64::NEG_INFINITY; n_points];
                for (row, &j) in rows.iter().zip(assign) {
                    if let (Some(y), Some(t)) =
                        (row.as_ref().and_then(|r| target(r, q)), top.get_mut(j))
                    {
                        *t = t.max(y);
                    }
                }
                for (j, (x, t)) in out[q].iter_mut().zip(&top).enumerate() {
                    let own = own_row(j, rows.len(), n_points)
                        .and_then(|k| rows.get(k).copied().flatten())
                        .and_then(|r| target(&r, q));
                    if let Some(own) = own.filter(|_| t.is_finite()) {
                        x.0 += t - own;
                        x.1 += 1;
                    }
                }
            }
        }
        out.map(|v| {
            v.iter()
                .map(|&(s, n)| if n > 0 { s / n as f64 } else { 0.0 })
                .collect()
        })
    }

    /// Whether log pass `from` may train the models of pass `to` under `strategy`.
    fn trains(&self, geom: &Geometry, strategy: Strategy, from: usize, to: usize) -> bool {
        let table = |p| geom.table_of(p).map(|t| t.0);
        match strategy {
            Strategy::PassToPass => table(from).is_some() && table(from) == table(to),
            Strategy::LevelToLevel => {
                let ps = &geom.analysis.passes;
                from == to
                    || (ps[to].same_contour.iter().any(|&(_, id)| id == from)
                        && ps[from].level <= ps[to].level)
            }
        }
    }

    fn fit_posts(
        &self,
        stats: &[LogStats],
        used: &[usize],
        n_points: usize,
        sigma: &[Vec<f64>; 2],
    ) -> [Vec<Posterior>; 2] {
        let r = self.settings.prior_to_noise_ratio;
        [CONTOUR, TORQUE].map(|q| {
            let p = self.features(q).len();
            let merged: Vec<Stats> = (0..n_points)
                .map(|j| {
                    let mut m = Stats::new(p);
                    for s in used.iter().filter_map(|&i| stats.get(i)) {
                        if let Some(x) = s[q].get(j) {
                            m.merge(x);
                        }
                    }
                    m
                })
                .collect();
            let sc = scales(&merged, p);
            merged
                .iter()
                .enumerate()
                .map(|(j, m)| {
                    let sj = sigma[q].get(j).or(sigma[q].last()).copied().unwrap_or(1.0);
                    Posterior::fit(m, &sc, r, sj)
                })
                .collect()
        })
    }

    fn model_set(
        &self,
        geom: &Geometry,
        pass: usize,
        strategy: Strategy,
    ) -> Result<(ModelSet, Vec<usize>), LearnError> {
        geom.pass_checked(pass)?;
        let (ti, table, _) = geom.table_of(pass).ok_or(LearnError::NotMatched { pass })?;
        let n_points = table.s_star_mm.len();
        let assign = self.assignment(n_points);
        let stats = self.log_stats(&assign, n_points);
        let feeds = self.log_feed_hi(&assign, n_points);
        let class = geom.analysis.passes[pass].class;
        let (all, of_class, replay) =
            self.replay(geom, strategy, (ti, class), &assign, (&stats, &feeds));
        let initial = [
            self.settings.initial_noise_um,
            self.settings.initial_noise_nm,
        ];
        // Eq. 10 per class (see `noise`): σ_η as a curve in the feed from the class's own
        // residuals where the models had data, scaled by the worst replayed log and floored
        // at what the measurement itself sets; past the trusted feeds of a point, σ grows at
        // the rate the replay's extrapolated residuals showed.
        let used: Vec<usize> = (0..self.logs.len())
            .filter(|&i| self.trains(geom, strategy, self.logs[i].observation.pass, pass))
            .collect();
        let noise = [CONTOUR, TORQUE].map(|q| Noise::of(q, (&of_class, &all), initial[q]));
        // Fitted with σ_η = 1: the noise scales their bands at prediction (`Noise::band`).
        let unit = [vec![1.0; n_points], vec![1.0; n_points]];
        let posts = self.fit_posts(&stats, &used, n_points, &unit);
        let class_of = |i: usize| {
            geom.analysis
                .passes
                .get(self.logs[i].observation.pass)
                .map(|p| p.class)
        };
        let feed_hi_mm_s = [CONTOUR, TORQUE].map(|q| {
            feed_hi(
                &trusted_feed_logs(q, &used, class_of, Some(class)),
                &feeds,
                n_points,
            )
        });
        let excess = self.cell_excess(&used, &assign, n_points);
        Ok((
            ModelSet {
                posts,
                noise,
                feed_hi_mm_s,
                excess,
                used,
                replay,
            },
            assign,
        ))
    }

    /// Eq. 9–10's replay: each log of table `ti` in order, predicted by the models of the logs
    /// before it that train it. Returns the squared residuals per sample point of all those
    /// logs and of the logs of pass class `class` only (roughing errors are not the noise of a
    /// finishing pass), and the replay's steps.
    fn replay(
        &self,
        geom: &Geometry,
        strategy: Strategy,
        (ti, class): (usize, PassClass),
        assign: &[usize],
        (stats, feeds): (&[LogStats], &[Vec<f64>]),
    ) -> (Residuals, Residuals, Vec<ReplayStep>) {
        let n_points = feeds.first().map_or(0, Vec::len);
        let pass_of = |i: usize| self.logs[i].observation.pass;
        let mut all = Residuals::new();
        let mut of_class = Residuals::new();
        let mut replay = Vec::new();
        for k in 0..self.logs.len() {
            let pk = pass_of(k);
            if geom.table_of(pk).map(|t| t.0) != Some(ti) {
                continue;
            }
            let before: Vec<usize> = (0..k)
                .filter(|&i| self.trains(geom, strategy, pass_of(i), pk))
                .collect();
            if before.is_empty() {
                continue;
            }
            let unit = [vec![1.0; n_points], vec![1.0; n_points]];
            let posts = self.fit_posts(stats, &before, n_points, &unit);
            let class_of = |i: usize| {
                geom.analysis
                    .passes
                    .get(self.logs[i].observation.pass)
                    .map(|p| p.class)
            };
            let class_k = class_of(k);
            let hi = [CONTOUR, TORQUE].map(|q| {
                feed_hi(
                    &trusted_feed_logs(q, &before, class_of, class_k),
                    feeds,
                    n_points,
                )
            });
            let same_class = class_k == Some(class);
            let mut step = Residuals::new();
            for (a, row) in self.logs[k].observation.rows.iter().enumerate() {
                let (Some(row), Some(&j)) = (row, assign.get(a)) else {
                    continue;
                };
                for q in [CONTOUR, TORQUE] {
                    let beyond = beyond_mm_s(row.feed_mm_s, hi[q].get(j).copied().unwrap_or(0.0));
                    if let Some(y) = target(row, q) {
                        let phi_j = phi(self.features(q), row.feed_mm_s, &row.geom);
                        let e = y - posts[q][j].mean_at(&phi_j);
                        let at = (k, before.len());
                        all.add(q, at, e, (row.feed_mm_s, beyond));
                        if same_class {
                            of_class.add(q, at, e, (row.feed_mm_s, beyond));
                        }
                        step.add(q, at, e, (row.feed_mm_s, 0.0));
                    }
                }
            }
            replay.push(ReplayStep {
                log: k,
                pass: pk,
                trained_on: before.len(),
                rms_contour_um: step.rms_all(CONTOUR),
                rms_torque_nm: step.rms_all(TORQUE),
            });
        }
        (all, of_class, replay)
    }

    /// The predictor of `pass` under the store's strategy.
    pub fn predictor(&self, geom: &Geometry, pass: usize) -> Result<PassPredictor, LearnError> {
        self.predictor_with(geom, pass, self.strategy)
    }

    /// The predictor of `pass` under `strategy`: its points are the pass's arc lengths of the
    /// sample points s*_j, ascending. On a closed pass s*_0 and s*_100 are one place of the
    /// contour and map to one s (the matched start), so two points there share an s; both are
    /// kept, as each has its own models. With no logs the predictor is the prior: mean 0 and
    /// a wide, finite σ.
    pub fn predictor_with(
        &self,
        geom: &Geometry,
        pass: usize,
        strategy: Strategy,
    ) -> Result<PassPredictor, LearnError> {
        let (set, assign) = self.model_set(geom, pass, strategy)?;
        let (_, table, row) = geom.table_of(pass).ok_or(LearnError::NotMatched { pass })?;
        let mut order: Vec<usize> = (0..row.s_mm.len()).collect();
        order.sort_by(|&a, &b| row.s_mm[a].total_cmp(&row.s_mm[b]).then(a.cmp(&b)));
        let [contour, torque] = set.posts;
        let cells = cell_geometry(geom, pass, (&table.s_star_mm, row), &assign);
        let points = order
            .iter()
            .map(|&j| PointModel {
                j,
                geom: GeomFeatures::at(geom, pass, row.s_mm[j]),
                cell: cells.get(j).cloned().unwrap_or_default(),
                contour: contour[j].clone(),
                torque: torque[j].clone(),
                feed_hi_mm_s: [CONTOUR, TORQUE]
                    .map(|q| set.feed_hi_mm_s[q].get(j).copied().unwrap_or(0.0)),
                excess: [CONTOUR, TORQUE].map(|q| set.excess[q].get(j).copied().unwrap_or(0.0)),
            })
            .collect();
        Ok(PassPredictor {
            pass,
            points_s_mm: order.iter().map(|&j| row.s_mm[j]).collect(),
            points,
            contour_features: self.settings.contour_features.clone(),
            torque_features: self.settings.torque_features.clone(),
            augmented_points: self.settings.augmented_points,
            n_points: row.s_mm.len(),
            noise: set.noise,
        })
    }

    /// How well the current models predict an observation not (yet) in the store: the RMS
    /// error of the predicted mean at the pass's sample points, each at its measured feed
    /// (the points' own predictions, [`PassPredictor::at_points`]).
    pub fn prediction_error(
        &self,
        geom: &Geometry,
        observation: &Observation,
        strategy: Strategy,
    ) -> Result<PredictionRms, LearnError> {
        let p = self
            .predictor_with(geom, observation.pass, strategy)?
            .at_points();
        Ok(prediction_rms(&p, &p.measured_points(observation)))
    }

    /// Fit statistics of the models of `pass` under `strategy`.
    pub fn fit_report(
        &self,
        geom: &Geometry,
        pass: usize,
        strategy: Strategy,
    ) -> Result<FitReport, LearnError> {
        let (set, assign) = self.model_set(geom, pass, strategy)?;
        let (_, table, _) = geom.table_of(pass).ok_or(LearnError::NotMatched { pass })?;
        let n_points = table.s_star_mm.len();
        let mut ss = [vec![0.0; n_points], vec![0.0; n_points]];
        let mut cnt = [vec![0usize; n_points], vec![0usize; n_points]];
        for &i in &set.used {
            for (a, row) in self.logs[i].observation.rows.iter().enumerate() {
                let (Some(row), Some(&j)) = (row, assign.get(a)) else {
                    continue;
                };
                for q in [CONTOUR, TORQUE] {
                    if let Some(y) = target(row, q) {
                        let e = y - set.posts[q][j].mean_at(&phi(
                            self.features(q),
                            row.feed_mm_s,
                            &row.geom,
                        ));
                        ss[q][j] += e * e;
                        cnt[q][j] += 1;
                    }
                }
            }
        }
        let rms =
            |q: usize, j: usize| (cnt[q][j] > 0).then(|| (ss[q][j] / cnt[q][j] as f64).sqrt());
        let models = (0..n_points)
            .map(|j| ModelStats {
                j,
                s_star_mm: table.s_star_mm[j],
                rows_contour: cnt[CONTOUR][j],
                rows_torque: cnt[TORQUE][j],
                rms_contour_um: rms(CONTOUR, j),
                rms_torque_nm: rms(TORQUE, j),
                contour_weights: set.posts[CONTOUR][j].raw_weights(),
                torque_weights: set.posts[TORQUE][j].raw_weights(),
            })
            .collect();
        Ok(FitReport {
            strategy,
            pass,
            logs_used: set.used,
            sigma_eta_um: set.noise[CONTOUR]
                .base_sq
                .sqrt()
                .max(set.noise[CONTOUR].floor),
            sigma_eta_nm: set.noise[TORQUE]
                .base_sq
                .sqrt()
                .max(set.noise[TORQUE].floor),
            replay: set.replay,
            models,
        })
    }
}

/// The models at one constraint point.
#[derive(Debug, Clone)]
struct PointModel {
    /// Sample point index on the contour.
    j: usize,
    geom: GeomFeatures,
    contour: Posterior,
    torque: Posterior,
    /// Per quantity, the highest trusted feed of its model (`trusted_feed_logs`), mm/s.
    feed_hi_mm_s: [f64; 2],
    /// Per quantity, how far the point's cell maximum has lain above the point (unit).
    excess: [f64; 2],
    /// The geometry of the other rows of the point's cell on this pass (the rows Eq. 12
    /// gives model j, the point's own left out).
    cell: Vec<GeomFeatures>,
}

/// The learned [`Predictor`] of one pass.
///
/// A model's band is of the training row at its point s*_j (the window of the augmented
/// point there); the campaign counts a violation where any sample of the point's cell (the
/// stretch nearer to s*_j than to its neighbours, five windows) exceeds the limit, and an
/// error that peaks between two points (an airfoil's trailing edge) is seen by neither.
/// So [`Predictor::predict`] answers for the cell, two ways:
///
/// - the band is the highest-bound one of the model at each row of the cell (its own and
///   the four others Eq. 12 gives model j), each at that row's geometry on this pass and at
///   the asked feed: a tooth root's engagement between two points raises its cell's torque
///   with the feed as the model says, where an excess measured at the training feeds (40–45 %
///   of the kinematic limits on the first optimized pass of a class) does not. On the gear
///   the first optimized passes of a class or level ran torque samples up to 3.3 % over
///   T_max at such roots, each in a cell whose measured peak lay 0.014–0.027 N·m above the
///   point's own row (nomad3, seeds 2 and 4);
/// - its mean adds the cell's excess: the mean over the logs that trained the models of how
///   far the highest row of the point's cell lay above the row at the point. It also holds
///   what no feature sees (the airfoil's trailing edge; the highest of five noisy rows). The
///   two overlap where the features see the peak, on the safe side: measured against the
///   highest fitted row instead of the point's row, the excess left two contour-error
///   samples over 15 µm on the airfoil (nomad3, seed 1).
///
/// [`PassPredictor::at_points`] is the same predictor without either, the model of the rows
/// at the points that its coverage and width are measured against.
#[derive(Debug, Clone)]
pub struct PassPredictor {
    pub pass: usize,
    points_s_mm: Vec<f64>,
    points: Vec<PointModel>,
    contour_features: Vec<Feature>,
    torque_features: Vec<Feature>,
    augmented_points: usize,
    n_points: usize,
    /// The noise of the contour-error and torque models (`noise`).
    noise: [Noise; 2],
}

impl PassPredictor {
    /// The contour sample point j of each constraint point.
    pub fn sample_points(&self) -> Vec<usize> {
        self.points.iter().map(|p| p.j).collect()
    }

    /// The predictor of the points themselves: the same models without the cells' other
    /// rows and excess, whose bands are of the row at s*_j, as
    /// [`PassPredictor::measured_points`] reads it (for the bound's coverage and width
    /// against those rows).
    pub fn at_points(&self) -> PassPredictor {
        let mut p = self.clone();
        for m in &mut p.points {
            m.excess = [0.0; 2];
            m.cell.clear();
        }
        p
    }

    /// The measured values of an observation of this pass at each constraint point (the
    /// augmented row that sits on s*_j).
    pub fn measured_points(&self, obs: &Observation) -> Vec<Option<PointMeasurement>> {
        let na = obs.rows.len();
        self.points
            .iter()
            .map(|p| {
                if na != self.augmented_points {
                    return None;
                }
                let k = own_row(p.j, na, self.n_points)?;
                obs.rows
                    .get(k)
                    .copied()
                    .flatten()
                    .map(|r| PointMeasurement {
                        feed_mm_s: r.feed_mm_s,
                        contour_error_um: r.contour_error_um,
                        torque_nm: r.torque_nm,
                    })
            })
            .collect()
    }
}

/// Per sample point j of `pass`, the geometry at the other augmented rows that `assign`
/// (Eq. 12, the store's assignment) gives model j, each at its place on this pass (where
/// [`Observation`] puts its rows); `s_star_mm` and `row` are the pass's matching table.
fn cell_geometry(
    geom: &Geometry,
    pass: usize,
    (s_star_mm, row): (&[f64], &Row),
    assign: &[usize],
) -> Vec<Vec<GeomFeatures>> {
    let (na, n_points) = (assign.len(), s_star_mm.len());
    let mut cells = vec![Vec::new(); n_points];
    for (k, &j) in assign.iter().enumerate() {
        if own_row(j, na, n_points) == Some(k) {
            continue;
        }
        let s_mm = augmented_row_s_mm(k, na, s_star_mm, row);
        if let Some(c) = cells.get_mut(j) {
            c.push(GeomFeatures::at(geom, pass, s_mm));
        }
    }
    cells
}

/// The augmented row (of `na`) that sits on sample point j (of `n_points`): the nearest in
/// s*, none with fewer than two rows.
fn own_row(j: usize, na: usize, n_points: usize) -> Option<usize> {
    let n = n_points.max(2);
    (na >= 2).then(|| (j * (na - 1) + (n - 1) / 2) / (n - 1))
}

/// The prediction of an unknown point: no information, so an unbounded band.
const UNKNOWN: Band = Band {
    mean: 0.0,
    sigma: f64::INFINITY,
    d_mean_d_feed: 0.0,
    d_sigma_d_feed: 0.0,
};

impl Predictor for PassPredictor {
    fn points_s_mm(&self) -> &[f64] {
        &self.points_s_mm
    }

    /// An index out of range gets an infinite σ (a constraint nothing satisfies).
    fn predict(&self, point: usize, feed_mm_s: f64) -> PointPrediction {
        let Some(p) = self.points.get(point) else {
            return PointPrediction {
                contour_error_um: UNKNOWN,
                torque_nm: UNKNOWN,
            };
        };
        let at = |post: &Posterior, features: &[Feature], q: usize, g: &GeomFeatures| {
            let d_phi: Vec<f64> = features.iter().map(|f| f.d_value_d_feed(g)).collect();
            let b = post.predict(&phi(features, feed_mm_s, g), &d_phi);
            self.noise[q].band(b, feed_mm_s, p.feed_hi_mm_s[q])
        };
        // The highest bound over the cell's rows, each at its own geometry and this feed.
        let band = |post: &Posterior, features: &[Feature], q: usize| {
            let mut top = at(post, features, q, &p.geom);
            for g in &p.cell {
                let b = at(post, features, q, g);
                if b.bound() > top.bound() {
                    top = b;
                }
            }
            Band {
                mean: top.mean + p.excess[q],
                ..top
            }
        };
        PointPrediction {
            contour_error_um: band(&p.contour, &self.contour_features, CONTOUR),
            torque_nm: band(&p.torque, &self.torque_features, TORQUE),
        }
    }
}

/// A measured value at one constraint point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMeasurement {
    pub feed_mm_s: f64,
    pub contour_error_um: f64,
    pub torque_nm: Option<f64>,
}

/// RMS of (measured − predicted mean) over the points that have a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PredictionRms {
    pub contour_um: f64,
    pub torque_nm: f64,
    pub points: usize,
}

/// The prediction error of `predictor` against measurements at its points (one entry per
/// point, in the predictor's order), each predicted at its measured feed.
pub fn prediction_rms(
    predictor: &impl Predictor,
    measured: &[Option<PointMeasurement>],
) -> PredictionRms {
    PredictionRms::of(
        measured
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.as_ref().map(|m| (*m, predictor.predict(i, m.feed_mm_s)))),
    )
}

impl PredictionRms {
    /// The RMS over `pairs`, each a measurement with its prediction at the measured feed.
    pub fn of(pairs: impl IntoIterator<Item = (PointMeasurement, PointPrediction)>) -> Self {
        let (mut se, mut st, mut ne, mut nt) = (0.0, 0.0, 0usize, 0usize);
        for (m, p) in pairs {
            se += (m.contour_error_um - p.contour_error_um.mean).powi(2);
            ne += 1;
            if let Some(t) = m.torque_nm {
                st += (t - p.torque_nm.mean).powi(2);
                nt += 1;
            }
        }
        let rms = |s: f64, n: usize| {
            if n > 0 {
                (s / n as f64).sqrt()
            } else {
                f64::NAN
            }
        };
        PredictionRms {
            contour_um: rms(se, ne),
            torque_nm: rms(st, nt),
            points: ne,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight edge's features at engagement `engagement_rad` (radial depth r (1 − cos φ_e)
    /// of a 1.5875 mm tool radius).
    fn edge(engagement_rad: f64) -> GeomFeatures {
        GeomFeatures {
            dx_ds: 1.0,
            dy_ds: 0.0,
            curvature_per_mm: 0.0,
            radial_depth_mm: 1.5875 * (1.0 - engagement_rad.cos()),
            engagement_rad,
        }
    }

    #[test]
    fn the_peak_chip_is_sin_of_the_engagement_up_to_a_quarter_turn() {
        let g = edge(0.5);
        assert!((Feature::FeedChip.value(8.0, &g) - 8.0 * 0.5f64.sin()).abs() < 1e-12);
        assert!((Feature::FeedChip.d_value_d_feed(&g) - 0.5f64.sin()).abs() < 1e-12);
        // Past 90° the thickest chip is the feed per tooth itself; a slot is the same.
        for phi in [2.0, std::f64::consts::PI] {
            assert_eq!(Feature::FeedChip.value(8.0, &edge(phi)), 8.0);
        }
        assert_eq!(Feature::FeedChip.value(8.0, &edge(0.0)), 0.0);
        let json = serde_json::to_string(&Feature::FeedChip).unwrap_or_default();
        assert_eq!(json, "\"feed_chip\"");
    }

    /// Peak torques (N·m) that follow the thickest chip, T = 0.02 + 0.004 v sin φ_e: four
    /// engagements (the airfoil's 0.6 / 0.4 / 0.25 / 0.15 mm cuts) at the conservative
    /// 6 mm/s, and the deepest alone at 9 and 12 mm/s, as a campaign's level 1 has them.
    fn peak_torque_rows() -> Vec<(f64, f64, f64)> {
        let law = |v: f64, phi: f64| 0.02 + 0.004 * v * phi.sin();
        let mut rows = Vec::new();
        for phi in [0.89, 0.716, 0.559, 0.436] {
            rows.push((6.0, phi, law(6.0, phi)));
        }
        for v in [9.0, 12.0] {
            rows.push((v, 0.89, law(v, 0.89)));
        }
        rows
    }

    /// The torque predicted by `features` for a 0.716 rad cut at 12.5 mm/s, after
    /// [`peak_torque_rows`], and the law's value there.
    fn predicted_peak_torque(features: &[Feature]) -> (f64, f64) {
        let mut stats = Stats::new(features.len());
        for (v, phi, t) in peak_torque_rows() {
            stats.add(&phi_of(features, v, phi), t);
        }
        let sc = scales(std::slice::from_ref(&stats), features.len());
        let post = Posterior::fit(&stats, &sc, 1e6, 1.0);
        let truth = 0.02 + 0.004 * 12.5 * 0.716f64.sin();
        (post.mean_at(&phi_of(features, 12.5, 0.716)), truth)
    }

    fn phi_of(features: &[Feature], v: f64, engagement_rad: f64) -> Vec<f64> {
        phi(features, v, &edge(engagement_rad))
    }

    #[test]
    fn a_peak_torque_is_carried_to_a_shallower_cut_at_a_new_feed_by_the_peak_chip() {
        use Feature::*;
        let (chip, truth) = predicted_peak_torque(&[Feed, Curvature, FeedChip, Intercept]);
        assert!(
            (chip - truth).abs() < 0.001 * truth,
            "{chip} against {truth}"
        );
        // The removal rate reads the engagements' spread at 6 mm/s as a steeper feed slope
        // of the deep cut than of the shallow one, and puts the shallow cut at 12.5 mm/s
        // more than 3 % low.
        let (load, _) = predicted_peak_torque(&[Feed, Curvature, FeedLoad, Intercept]);
        assert!(truth - load > 0.03 * truth, "{load} against {truth}");
        // Both, as the campaign's torque model has them: the chip carries the peak, and the
        // removal rate is left what the data do not ask of it.
        let (both, _) = predicted_peak_torque(&[Feed, Curvature, FeedLoad, FeedChip, Intercept]);
        assert!(
            (both - truth).abs() < 0.005 * truth,
            "{both} against {truth}"
        );
    }

    #[test]
    fn eq12_assignment_at_ends_and_middles() {
        let pts: Vec<f64> = (0..101).map(|j| 160.0 * j as f64 / 100.0).collect();
        let aug: Vec<f64> = (0..501).map(|k| 160.0 * k as f64 / 500.0).collect();
        let a = assign_eq12(&pts, &aug);
        let of = |j: usize| (0..501).filter(|&k| a[k] == j).collect::<Vec<_>>();
        assert_eq!(of(0), vec![0, 1, 2]);
        assert_eq!(of(1), vec![3, 4, 5, 6, 7]);
        assert_eq!(of(50), vec![248, 249, 250, 251, 252]);
        assert_eq!(of(100), vec![498, 499, 500]);
        // Every model gets its own point, each augmented point exactly one model.
        for j in 0..101 {
            assert!(of(j).contains(&(5 * j)));
        }
        assert_eq!((0..101).map(|j| of(j).len()).sum::<usize>(), 501);
        // Non-uniform points: each augmented point goes to the nearest sample point.
        let pts = [0.0, 1.0, 4.0, 5.0];
        assert_eq!(
            assign_eq12(&pts, &[0.4, 0.6, 2.4, 2.6, 4.6, 9.0]),
            vec![0, 1, 1, 2, 3, 3]
        );
        assert_eq!(assign_eq12(&pts, &[2.5]), vec![1]);
    }
}
