//! Tool engagement angle from a 2-D material-removal model of the stock at one Z level.
//!
//! The paper's feature vectors (Eq. 7 and Eq. 8) describe the cutting load only by the radial
//! depth of cut α. Its Sec. 5 admits that at the roots of gear teeth "the engagement angle
//! increases sharply and cannot be captured solely by the radial depth of cut". This module
//! supplies that missing feature: the engagement angle of a flat endmill of radius r, measured
//! against the material actually left by the earlier passes of the same level.
//!
//! # Model
//!
//! The stock S at one Z level is a planar region (a [`MultiPolygon`]). A pass with tool-centre
//! polyline c(u) removes the swept set S ← S ∖ (c ⊕ D_r), where D_r is the tool disc and ⊕ the
//! Minkowski sum ([`Stock::cut`]).
//!
//! For a tool centre p moving along the unit tangent t = (cos θ_t, sin θ_t), the engagement angle
//! is the angular measure of the part of the leading half of the periphery that lies in material:
//!
//! ```text
//! φ_e(p, t) = |{ θ ∈ [−π/2, π/2] : p + r·(cos(θ_t + θ), sin(θ_t + θ)) ∈ S }|
//! ```
//!
//! Only the leading half cuts: the trailing half sweeps through material this very pass has just
//! removed. That is also why φ_e must be evaluated against the stock *before* the pass cuts, i.e.
//! `engagement_profile(&stock, points)` first, `stock.cut(polyline)` afterwards.
//!
//! The integral is estimated by the midpoint rule over n = ⌈π / Δ⌉ samples θ_k = −π/2 + (k + ½)·π/n,
//! where Δ is [`StockSettings::angular_step_rad`]: φ_e ≈ (π/n)·#{k : sample k ∈ S}. Each boundary
//! crossing of the periphery contributes at most half a step of error, so for one engaged arc the
//! error is at most one step.
//!
//! Reference values used by the tests, with radial depth of cut a (0 ≤ a ≤ 2r):
//!
//! - straight edge: φ_e = acos(1 − a/r) (so slotting, a = 2r, gives π; air cutting gives 0);
//! - outside of a convex circular edge of radius R (centre at distance d = R + r − a):
//!   cos φ_e = (d² + r² − R²) / (2dr), smaller than the straight-edge value;
//! - inside of a concave circular edge of radius R (centre at distance d = R − r + a):
//!   cos φ_e = (R² − d² − r²) / (2dr), larger than the straight-edge value.
//!
//! # Units
//!
//! Lengths in mm, areas in mm², angles in rad.

use std::f64::consts::{FRAC_PI_2, PI};

use geo::algorithm::buffer::{BufferStyle, LineCap, LineJoin};
use geo::{Area, BooleanOps, BoundingRect, Buffer, Coord, LineString, MultiPolygon, Polygon};

/// Errors from building a [`Stock`] or cutting it. Geometry that merely misses the stock (air
/// cuts, a pass that removes everything) is not an error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StockError {
    /// The outline has fewer than three distinct points.
    #[error("stock outline has {0} distinct points, expected at least 3")]
    TooFewPoints(usize),
    /// An outline coordinate is NaN or infinite.
    #[error("stock outline point {index} is not finite")]
    NonFiniteOutline {
        /// Index into the outline slice.
        index: usize,
    },
    /// The outline encloses no area (all points collinear, or a ring folded onto itself).
    #[error("stock outline encloses no area")]
    DegenerateOutline,
    /// The tool radius is zero, negative, NaN or infinite.
    #[error("tool radius must be finite and greater than 0 mm, got {0}")]
    BadToolRadius(f64),
    /// [`StockSettings::arc_segments_per_quarter`] is outside its range.
    #[error("arc segments per quarter circle must be in 1..=1024, got {0}")]
    BadArcSegments(u32),
    /// [`StockSettings::angular_step_rad`] is outside its range.
    #[error("angular step must be finite and in (0, pi/2] rad, got {0}")]
    BadAngularStep(f64),
    /// A tool-path coordinate is NaN or infinite.
    #[error("tool path point {index} is not finite")]
    NonFinitePath {
        /// Index into the path slice.
        index: usize,
    },
}

/// Resolution of the material-removal model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StockSettings {
    /// Segments per quarter circle used to polygonize the tool disc when cutting.
    ///
    /// Default 32. The polygon is inflated so that it always contains the true disc; the
    /// over-cut is at most r·(1/cos(π/(2N)) − 1), i.e. 0.12 % of r (1.9 µm for a 1/8" tool) at
    /// the default. Valid range 1..=1024.
    pub arc_segments_per_quarter: u32,
    /// Angular step between periphery samples for [`Stock::engagement_rad`], rad.
    ///
    /// Default π/180 (1°), which is also the accuracy of one engaged arc. The step actually used
    /// is π/⌈π/step⌉, so that the leading half is covered exactly. Valid range (0, π/2].
    pub angular_step_rad: f64,
}

impl Default for StockSettings {
    fn default() -> Self {
        StockSettings {
            arc_segments_per_quarter: 32,
            angular_step_rad: PI / 180.0,
        }
    }
}

impl StockSettings {
    /// Checks the ranges documented on each field.
    pub fn validate(&self) -> Result<(), StockError> {
        if !(1..=1024).contains(&self.arc_segments_per_quarter) {
            return Err(StockError::BadArcSegments(self.arc_segments_per_quarter));
        }
        let step = self.angular_step_rad;
        if !(step.is_finite() && step > 0.0 && step <= FRAC_PI_2) {
            return Err(StockError::BadAngularStep(step));
        }
        Ok(())
    }
}

/// The material left at one Z level, cut away pass by pass by a flat endmill.
#[derive(Debug, Clone)]
pub struct Stock {
    remaining: MultiPolygon<f64>,
    tool_radius_mm: f64,
    settings: StockSettings,
    /// Point-in-material index over the edges of `remaining`, rebuilt after every cut.
    index: EdgeIndex,
    /// Unit periphery directions of the leading half, in the frame whose x axis is the tangent.
    leading: Vec<[f64; 2]>,
    /// Unit periphery directions of the whole circle, for a tool without a direction of motion.
    full: Vec<[f64; 2]>,
    /// Angular weight of one sample, rad.
    sample_rad: f64,
}

impl Stock {
    /// Builds the stock from a closed outline (mm; the closing point may be repeated or not) and
    /// the tool radius (mm).
    ///
    /// A self-intersecting outline is resolved by the even-odd rule.
    pub fn new(
        outline: &[[f64; 2]],
        tool_radius_mm: f64,
        settings: StockSettings,
    ) -> Result<Stock, StockError> {
        settings.validate()?;
        if !(tool_radius_mm.is_finite() && tool_radius_mm > 0.0) {
            return Err(StockError::BadToolRadius(tool_radius_mm));
        }
        if let Some(index) = outline
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(StockError::NonFiniteOutline { index });
        }
        let mut ring: Vec<Coord<f64>> = Vec::with_capacity(outline.len() + 1);
        for p in outline {
            let c = Coord { x: p[0], y: p[1] };
            if ring.last() != Some(&c) {
                ring.push(c);
            }
        }
        if ring.len() > 1 && ring.first() == ring.last() {
            ring.pop();
        }
        if ring.len() < 3 {
            return Err(StockError::TooFewPoints(ring.len()));
        }
        let polygon = Polygon::new(LineString::new(ring), vec![]);
        // A union with nothing lets the overlay engine fix orientation, self-intersections
        // and zero-area spikes once, so that the edge index can rely on a valid region.
        let remaining = polygon.union(&MultiPolygon::<f64>::new(vec![]));
        if remaining.unsigned_area() <= 0.0 {
            return Err(StockError::DegenerateOutline);
        }

        let n = (PI / settings.angular_step_rad).ceil().max(1.0) as usize;
        let sample_rad = PI / n as f64;
        let leading = (0..n)
            .map(|k| unit(-FRAC_PI_2 + (k as f64 + 0.5) * sample_rad))
            .collect();
        let full = (0..2 * n)
            .map(|k| unit((k as f64 + 0.5) * sample_rad))
            .collect();

        Ok(Stock {
            index: EdgeIndex::new(&remaining),
            remaining,
            tool_radius_mm,
            settings,
            leading,
            full,
            sample_rad,
        })
    }

    /// Engagement angle, rad, of the tool whose centre is at `p` (mm) moving along the tangent
    /// `t`: the angular extent of the leading half of the periphery (the half facing `t`) that
    /// lies in remaining material. See the module docs for the formula and its accuracy.
    ///
    /// Returns a value in [0, π]: 0 in air, acos(1 − a/r) for a straight cut of radial depth a,
    /// π when slotting or plunging into full material while moving.
    ///
    /// `t` need not be normalized. If `t` is (numerically) zero — the tool does not move in the
    /// plane, as in a plunge — the whole periphery is counted and the result lies in [0, 2π].
    /// If `p` or `t` is not finite, the result is NaN.
    pub fn engagement_rad(&self, p: [f64; 2], t: [f64; 2]) -> f64 {
        if !(p[0].is_finite() && p[1].is_finite() && t[0].is_finite() && t[1].is_finite()) {
            return f64::NAN;
        }
        let r = self.tool_radius_mm;
        if !self.index.may_touch(p, r) {
            return 0.0;
        }
        let len = t[0].hypot(t[1]);
        let (dirs, (tx, ty)) = if len > 1e-12 {
            (&self.leading, (t[0] / len, t[1] / len))
        } else {
            (&self.full, (1.0, 0.0))
        };
        let inside = dirs
            .iter()
            .filter(|[c, s]| {
                // Rotate the tangent-frame direction into the world frame.
                let x = p[0] + r * (tx * c - ty * s);
                let y = p[1] + r * (ty * c + tx * s);
                self.index.contains(x, y)
            })
            .count();
        inside as f64 * self.sample_rad
    }

    /// Removes the material swept by the tool disc along a tool-centre polyline (mm).
    ///
    /// A single point removes one disc (a plunge); an empty path removes nothing. The swept
    /// region is polygonized with [`StockSettings::arc_segments_per_quarter`] and inflated so
    /// that it contains the true swept region: a second, identical pass then sees no material.
    pub fn cut(&mut self, path: &[[f64; 2]]) -> Result<(), StockError> {
        if let Some(index) = path
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(StockError::NonFinitePath { index });
        }
        let mut coords: Vec<Coord<f64>> = Vec::with_capacity(path.len());
        for p in path {
            let c = Coord { x: p[0], y: p[1] };
            if coords.last() != Some(&c) {
                coords.push(c);
            }
        }
        if coords.is_empty() || self.remaining.0.is_empty() {
            return Ok(());
        }
        // The overlay engine puts polygon vertices on the circle, and its joins and caps use
        // chords of up to twice the requested angle, so chords sag inside the disc by up to
        // r·(1 − cos(ratio)). Inflating by 1/cos(ratio) keeps the whole disc inside the polygon.
        let ratio = FRAC_PI_2 / f64::from(self.settings.arc_segments_per_quarter);
        let radius = self.tool_radius_mm / ratio.cos();
        let style = BufferStyle::new(radius)
            .line_join(LineJoin::Round(ratio))
            .line_cap(LineCap::Round(ratio));
        let swept = LineString::new(coords).buffer_with_style(style);
        self.remaining = self.remaining.difference(&swept);
        self.index = EdgeIndex::new(&self.remaining);
        Ok(())
    }

    /// Area of the remaining material, mm².
    pub fn area_mm2(&self) -> f64 {
        self.remaining.unsigned_area()
    }

    /// The remaining material, mm.
    pub fn remaining(&self) -> &MultiPolygon<f64> {
        &self.remaining
    }

    /// Tool radius, mm.
    pub fn tool_radius_mm(&self) -> f64 {
        self.tool_radius_mm
    }

    /// The settings the stock was built with.
    pub fn settings(&self) -> &StockSettings {
        &self.settings
    }
}

/// Engagement angle, rad, at each (tool centre mm, tangent) pair, evaluated against `stock` as it
/// is. Call this for a pass before [`Stock::cut`] removes that pass's material.
pub fn engagement_profile(stock: &Stock, points: &[([f64; 2], [f64; 2])]) -> Vec<f64> {
    points
        .iter()
        .map(|&(p, t)| stock.engagement_rad(p, t))
        .collect()
}

fn unit(angle: f64) -> [f64; 2] {
    [angle.cos(), angle.sin()]
}

/// One non-horizontal boundary edge, stored for the crossing test of a horizontal ray to +x.
#[derive(Debug, Clone, Copy)]
struct Edge {
    y_lo: f64,
    y_hi: f64,
    /// x at `y_lo`.
    x_lo: f64,
    /// dx/dy along the edge.
    slope: f64,
}

/// Even-odd point-in-region test accelerated by horizontal bands.
///
/// Each band lists the edges whose y-range overlaps it, so a query only looks at the edges that
/// a horizontal ray through the point can cross. The region is valid (non-overlapping polygons,
/// holes inside their shells), so the parity over all rings is membership.
#[derive(Debug, Clone)]
struct EdgeIndex {
    /// Bounding box [x_min, y_min, x_max, y_max]; `None` when nothing is left.
    bbox: Option<[f64; 4]>,
    band_inv_height: f64,
    /// `band_start[b]..band_start[b + 1]` indexes `edges` for band b.
    band_start: Vec<usize>,
    edges: Vec<Edge>,
}

impl EdgeIndex {
    fn new(region: &MultiPolygon<f64>) -> EdgeIndex {
        let bbox = region
            .bounding_rect()
            .map(|r| [r.min().x, r.min().y, r.max().x, r.max().y]);
        let mut all = Vec::new();
        for polygon in &region.0 {
            for ring in std::iter::once(polygon.exterior()).chain(polygon.interiors()) {
                for line in ring.lines() {
                    let (a, b) = if line.start.y <= line.end.y {
                        (line.start, line.end)
                    } else {
                        (line.end, line.start)
                    };
                    if a.y < b.y {
                        all.push(Edge {
                            y_lo: a.y,
                            y_hi: b.y,
                            x_lo: a.x,
                            slope: (b.x - a.x) / (b.y - a.y),
                        });
                    }
                }
            }
        }
        let Some([_, y_min, _, y_max]) = bbox.filter(|_| !all.is_empty()) else {
            return EdgeIndex {
                bbox: None,
                band_inv_height: 0.0,
                band_start: vec![0],
                edges: Vec::new(),
            };
        };
        // About one band per edge keeps a band to a handful of edges for typical outlines.
        let bands = all.len().clamp(1, 1 << 16);
        let band_inv_height = bands as f64 / (y_max - y_min).max(f64::MIN_POSITIVE);
        let band_of = |y: f64| -> usize {
            (((y - y_min) * band_inv_height).floor().max(0.0) as usize).min(bands - 1)
        };
        let mut counts = vec![0usize; bands + 1];
        for e in &all {
            for b in band_of(e.y_lo)..=band_of(e.y_hi) {
                counts[b + 1] += 1;
            }
        }
        for b in 0..bands {
            counts[b + 1] += counts[b];
        }
        let band_start = counts;
        let mut fill = band_start.clone();
        let mut edges = vec![all[0]; band_start[bands]];
        for e in &all {
            for b in band_of(e.y_lo)..=band_of(e.y_hi) {
                edges[fill[b]] = *e;
                fill[b] += 1;
            }
        }
        EdgeIndex {
            bbox,
            band_inv_height,
            band_start,
            edges,
        }
    }

    /// Whether a disc of radius `r` around `p` can overlap the region's bounding box.
    fn may_touch(&self, p: [f64; 2], r: f64) -> bool {
        self.bbox.is_some_and(|[x0, y0, x1, y1]| {
            p[0] + r >= x0 && p[0] - r <= x1 && p[1] + r >= y0 && p[1] - r <= y1
        })
    }

    fn contains(&self, x: f64, y: f64) -> bool {
        let Some([x0, y0, x1, y1]) = self.bbox else {
            return false;
        };
        if x < x0 || x > x1 || y < y0 || y > y1 {
            return false;
        }
        let bands = self.band_start.len() - 1;
        let b = (((y - y0) * self.band_inv_height) as usize).min(bands - 1);
        let mut inside = false;
        for e in &self.edges[self.band_start[b]..self.band_start[b + 1]] {
            // Half-open in y so that a ray through a vertex counts the two edges there once.
            if e.y_lo <= y && y < e.y_hi && e.x_lo + (y - e.y_lo) * e.slope > x {
                inside = !inside;
            }
        }
        inside
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: f64 = 2.0;

    fn step() -> f64 {
        StockSettings::default().angular_step_rad
    }

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<[f64; 2]> {
        vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    }

    fn circle(radius: f64, n: usize) -> Vec<[f64; 2]> {
        (0..n)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / n as f64;
                [radius * a.cos(), radius * a.sin()]
            })
            .collect()
    }

    fn stock(outline: &[[f64; 2]]) -> Stock {
        Stock::new(outline, R, StockSettings::default()).expect("valid stock")
    }

    #[test]
    fn straight_cut_matches_acos_of_radial_depth() {
        // Material fills y >= 0 over a long stretch; the tool runs along +x with its centre at
        // y = a - r, so the periphery reaches a into the material.
        let s = stock(&rect(-50.0, 0.0, 50.0, 30.0));
        for a in [0.1, 0.5, 1.0, 2.0, 3.0, 3.9] {
            let got = s.engagement_rad([0.0, a - R], [1.0, 0.0]);
            let want = (1.0 - a / R).acos();
            assert!((got - want).abs() <= step(), "a = {a}: {got} vs {want}");
        }
        // Climb or conventional: the same depth on the other side, moving the other way.
        let got = s.engagement_rad([0.0, 30.0 - (1.0 - R)], [-1.0, 0.0]);
        assert!((got - (1.0 - 1.0 / R).acos()).abs() <= step(), "{got}");
    }

    #[test]
    fn slotting_is_pi_and_air_is_zero() {
        let s = stock(&rect(-50.0, -50.0, 50.0, 50.0));
        for t in [[1.0, 0.0], [0.0, -3.0], [0.6, 0.8]] {
            assert!((s.engagement_rad([5.0, -7.0], t) - PI).abs() < 1e-9);
        }
        assert_eq!(s.engagement_rad([60.0, 0.0], [1.0, 0.0]), 0.0);
        assert_eq!(s.engagement_rad([50.0 + R + 1e-6, 0.0], [0.0, 1.0]), 0.0);
        // A tool that does not move in the plane counts its whole periphery.
        assert!((s.engagement_rad([0.0, 0.0], [0.0, 0.0]) - 2.0 * PI).abs() < 1e-9);
        assert!(s.engagement_rad([f64::NAN, 0.0], [1.0, 0.0]).is_nan());
    }

    #[test]
    fn convex_arc_engages_less_and_concave_arc_more_than_a_line() {
        let (big_r, a) = (6.0, 0.5);
        let line = (1.0 - a / R).acos();

        // Outside contouring of a disc of stock: centre at distance R0 + r - a, moving
        // counter-clockwise, i.e. along the tangent (-sin, cos) at the polar angle 0.7.
        let disc = stock(&circle(big_r, 2000));
        let d = big_r + R - a;
        let convex_want = ((d * d + R * R - big_r * big_r) / (2.0 * d * R)).acos();
        let (u, v) = (0.7f64.cos(), 0.7f64.sin());
        let convex = disc.engagement_rad([d * u, d * v], [-v, u]);
        assert!(
            (convex - convex_want).abs() <= step(),
            "{convex} vs {convex_want}"
        );

        // Inside contouring of a circular hole in a block of stock. The hole is made by the
        // model itself: a circular loop of the tool centre at radius R0 - r clears the ring out
        // to R0, and a plunge at the centre clears the core. The cut is inflated by 1/cos(ratio)
        // (see `cut`), which sets the actual hole radius.
        let mut hole = stock(&rect(-20.0, -20.0, 20.0, 20.0));
        let mut loop_path = circle(big_r - R, 720);
        loop_path.push(loop_path[0]);
        hole.cut(&loop_path).expect("finite path");
        hole.cut(&[[0.0, 0.0]]).expect("finite path");
        let quarter = FRAC_PI_2 / f64::from(StockSettings::default().arc_segments_per_quarter);
        let hole_r = big_r - R + R / quarter.cos();
        let d = big_r - R + a;
        let concave_want = ((hole_r * hole_r - d * d - R * R) / (2.0 * d * R)).acos();
        let concave = hole.engagement_rad([d * u, d * v], [-v, u]);
        assert!(
            (concave - concave_want).abs() <= step(),
            "{concave} vs {concave_want}"
        );

        assert!(
            convex + 2.0 * step() < line,
            "convex {convex} vs line {line}"
        );
        assert!(
            line + 2.0 * step() < concave,
            "line {line} vs concave {concave}"
        );
    }

    #[test]
    fn cut_along_closed_loop_removes_swept_area_and_leaves_no_material_for_a_repeat() {
        let mut s = stock(&rect(0.0, 0.0, 60.0, 40.0));
        let before = s.area_mm2();
        let corners = [[10.0, 10.0], [50.0, 10.0], [50.0, 30.0], [10.0, 30.0]];
        let mut path = Vec::new();
        for k in 0..4 {
            let (p, q) = (corners[k], corners[(k + 1) % 4]);
            for i in 0..50 {
                let f = i as f64 / 50.0;
                path.push([p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]);
            }
        }
        path.push(corners[0]);

        // Swept region of a rectangle loop with perimeter P: a band of width 2r plus the four
        // quarter discs at the outer corners: (w + 2r)(h + 2r) - 4r² + πr² - (w - 2r)(h - 2r).
        let (w, h) = (40.0, 20.0);
        let swept =
            (w + 2.0 * R) * (h + 2.0 * R) - (4.0 - PI) * R * R - (w - 2.0 * R) * (h - 2.0 * R);
        let first: Vec<_> = path
            .windows(2)
            .map(|p| (p[0], [p[1][0] - p[0][0], p[1][1] - p[0][1]]))
            .collect();
        let fresh = engagement_profile(&s, &first);
        assert!(
            fresh.iter().all(|&e| (e - PI).abs() < 1e-9),
            "slotting on the first pass"
        );

        s.cut(&path).expect("finite path");
        let removed = before - s.area_mm2();
        assert!(
            (removed - swept).abs() <= 0.01 * swept,
            "{removed} vs {swept}"
        );

        let again = engagement_profile(&s, &first);
        let worst = again.iter().copied().fold(0.0, f64::max);
        assert!(worst <= step(), "repeat pass engages {worst} rad");
    }

    #[test]
    fn bad_input_is_an_error() {
        let ok = StockSettings::default();
        let square = rect(0.0, 0.0, 1.0, 1.0);
        let mut nan = square.clone();
        nan[2][1] = f64::NAN;
        assert_eq!(
            Stock::new(&nan, R, ok).unwrap_err(),
            StockError::NonFiniteOutline { index: 2 }
        );
        assert_eq!(
            Stock::new(&square[..2], R, ok).unwrap_err(),
            StockError::TooFewPoints(2)
        );
        assert_eq!(
            Stock::new(&[[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]], R, ok).unwrap_err(),
            StockError::TooFewPoints(2)
        );
        assert_eq!(
            Stock::new(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], R, ok).unwrap_err(),
            StockError::DegenerateOutline
        );
        for r in [0.0, -1.0, f64::INFINITY] {
            assert!(matches!(
                Stock::new(&square, r, ok),
                Err(StockError::BadToolRadius(_))
            ));
        }
        assert!(Stock::new(&square, f64::NAN, ok).is_err());
        let coarse = StockSettings {
            arc_segments_per_quarter: 0,
            ..ok
        };
        assert_eq!(
            Stock::new(&square, R, coarse).unwrap_err(),
            StockError::BadArcSegments(0)
        );
        for angular_step_rad in [0.0, f64::NAN, 2.0] {
            let bad = StockSettings {
                angular_step_rad,
                ..ok
            };
            assert!(matches!(
                Stock::new(&square, R, bad),
                Err(StockError::BadAngularStep(_))
            ));
        }
        let mut s = Stock::new(&square, R, ok).expect("valid stock");
        assert_eq!(
            s.cut(&[[0.0, 0.0], [f64::INFINITY, 0.0]]),
            Err(StockError::NonFinitePath { index: 1 })
        );
        assert_eq!(
            s.area_mm2(),
            1.0,
            "a rejected cut leaves the stock unchanged"
        );
    }

    #[test]
    fn edge_index_agrees_with_geo_contains() {
        use geo::{Contains, Point};
        // A stock with a hole and a separate island after two cuts.
        let mut s = stock(&rect(0.0, 0.0, 30.0, 20.0));
        s.cut(&[[15.0, 10.0]]).expect("finite path");
        s.cut(&[[5.0, -5.0], [5.0, 25.0]]).expect("finite path");
        assert_eq!(s.remaining().0.len(), 2);
        let mut disagreements = 0;
        for i in 0..150 {
            for j in 0..100 {
                let (x, y) = (-1.0 + 0.213 * i as f64, -1.0 + 0.221 * j as f64);
                let fast = s.index.contains(x, y);
                if fast != s.remaining().contains(&Point::new(x, y)) {
                    disagreements += 1;
                }
            }
        }
        assert_eq!(disagreements, 0);
    }
}
