//! A planar pass as a curve parametrized by arc length.
//!
//! A [`Path`] is built from the interpreter's line and arc segments, kept exact as
//! `lyon_geom` lines and arcs (no flattening). Queries at any arc length `s` (mm) find the piece
//! by binary search over the cumulative lengths (O(log n)) and give the position, the unit
//! tangent `(dx/ds, dy/ds)`, the signed curvature ρ (1/mm, positive turning left) and the
//! derivatives `d²x/ds²`, `d³x/ds³` the optimizer's linearization needs:
//!
//! ```text
//! x'(s) = t,   x''(s) = ρ n,   x'''(s) = ρ' n − ρ² t,   n = (−t_y, t_x)
//! ```
//!
//! # Fine G1 runs
//!
//! CAM output approximates curves by many short G1 chords. Taken literally such a path has zero
//! curvature with spikes at the vertices. Within a *smooth run* — consecutive lines each shorter
//! than [`PathSettings::fine_chord_mm`] meeting at turns below [`PathSettings::corner_deg`] —
//! the tangent angle θ(s) is taken as the piecewise-linear interpolation of the chord angles
//! at the chord midpoints (exact for equal chords of a circle), and the curvature is its slope
//! averaged over a window of ±[`PathSettings::smoothing_mm`]: ρ(s) = (θ(s+w) − θ(s−w)) / 2w,
//! clipped at the run's ends. The position stays on the programmed chords (the path the machine
//! is told to follow); the tangent is the smoothed one.
//!
//! # Units
//! mm, 1/mm, radians.

use lyon_geom::{Angle, Arc, LineSegment, point, vector};

/// How fine G1 runs are recognised and smoothed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSettings {
    /// Longest chord that counts as part of an approximated curve, mm. Default 1.0.
    pub fine_chord_mm: f64,
    /// Largest turn between consecutive chords of one smooth run, degrees; a larger turn is a
    /// corner. Default 15.
    pub corner_deg: f64,
    /// Half-width of the curvature window, mm. Default 0.5 (curvature is then good to about
    /// 1 % for radii down to 2 mm made of 0.1 mm chords).
    pub smoothing_mm: f64,
}

impl Default for PathSettings {
    fn default() -> Self {
        PathSettings {
            fine_chord_mm: 1.0,
            corner_deg: 15.0,
            smoothing_mm: 0.5,
        }
    }
}

/// One exact piece of a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Piece {
    Line(LineSegment<f64>),
    Arc(Arc<f64>),
}

impl Piece {
    /// A line from `a` to `b`, mm.
    pub fn line(a: [f64; 2], b: [f64; 2]) -> Piece {
        Piece::Line(LineSegment {
            from: point(a[0], a[1]),
            to: point(b[0], b[1]),
        })
    }

    /// A circular arc about `center` with `radius`, from angle `start_rad`, sweeping
    /// `sweep_rad` (positive counter-clockwise).
    pub fn arc(center: [f64; 2], radius: f64, start_rad: f64, sweep_rad: f64) -> Piece {
        Piece::Arc(Arc {
            center: point(center[0], center[1]),
            radii: vector(radius, radius),
            start_angle: Angle::radians(start_rad),
            sweep_angle: Angle::radians(sweep_rad),
            x_rotation: Angle::radians(0.0),
        })
    }

    pub fn length(&self) -> f64 {
        match self {
            Piece::Line(l) => l.length(),
            Piece::Arc(a) => a.radii.x * a.sweep_angle.radians.abs(),
        }
    }

    pub fn start(&self) -> [f64; 2] {
        let p = match self {
            Piece::Line(l) => l.from,
            Piece::Arc(a) => a.from(),
        };
        [p.x, p.y]
    }

    pub fn end(&self) -> [f64; 2] {
        let p = match self {
            Piece::Line(l) => l.to,
            Piece::Arc(a) => a.to(),
        };
        [p.x, p.y]
    }

    /// Position at local arc length `u` (0 ..= length).
    fn position(&self, u: f64) -> [f64; 2] {
        let len = self.length();
        let t = if len > 0.0 {
            (u / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let p = match self {
            Piece::Line(l) => l.sample(t),
            Piece::Arc(a) => a.sample(t),
        };
        [p.x, p.y]
    }

    /// Tangent angle at local arc length `u`.
    fn angle(&self, u: f64) -> f64 {
        match self {
            Piece::Line(l) => {
                let v = l.to_vector();
                v.y.atan2(v.x)
            }
            Piece::Arc(a) => {
                let sweep = a.sweep_angle.radians;
                let r = a.radii.x;
                let phi = a.start_angle.radians + sweep.signum() * u / r;
                phi + sweep.signum() * std::f64::consts::FRAC_PI_2
            }
        }
    }

    /// Signed curvature, 1/mm.
    fn curvature(&self) -> f64 {
        match self {
            Piece::Line(_) => 0.0,
            Piece::Arc(a) => a.sweep_angle.radians.signum() / a.radii.x,
        }
    }
}

/// The geometry at one arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// Position, mm.
    pub p: [f64; 2],
    /// Unit tangent (dx/ds, dy/ds).
    pub t: [f64; 2],
    /// Signed curvature ρ, 1/mm (positive when the path turns left).
    pub curvature: f64,
    /// d²x/ds², 1/mm.
    pub d2: [f64; 2],
    /// d³x/ds³, 1/mm².
    pub d3: [f64; 2],
}

/// A smooth run of fine chords: pieces `first..=last`, with the chord-midpoint arc lengths and
/// unwrapped chord angles that θ(s) interpolates.
#[derive(Debug, Clone, PartialEq)]
struct Run {
    first: usize,
    last: usize,
    mid_s: Vec<f64>,
    theta: Vec<f64>,
}

/// A planar curve made of exact lines and arcs, parametrized by arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pieces: Vec<Piece>,
    /// Arc length at the start of each piece, plus the total at the end.
    cum: Vec<f64>,
    /// For each piece, the smooth run it belongs to (index into `runs`).
    run_of: Vec<Option<u32>>,
    runs: Vec<Run>,
    settings: PathSettings,
}

impl Path {
    /// Builds a path. Zero-length pieces are dropped.
    pub fn new(pieces: Vec<Piece>, settings: PathSettings) -> Path {
        let pieces: Vec<Piece> = pieces.into_iter().filter(|p| p.length() > 1e-12).collect();
        let mut cum = Vec::with_capacity(pieces.len() + 1);
        let mut s = 0.0;
        for p in &pieces {
            cum.push(s);
            s += p.length();
        }
        cum.push(s);
        let mut path = Path {
            run_of: vec![None; pieces.len()],
            pieces,
            cum,
            runs: Vec::new(),
            settings,
        };
        path.find_runs();
        path
    }

    fn find_runs(&mut self) {
        let corner = self.settings.corner_deg.to_radians();
        let fine =
            |p: &Piece| matches!(p, Piece::Line(_)) && p.length() <= self.settings.fine_chord_mm;
        let mut i = 0;
        while i < self.pieces.len() {
            if !fine(&self.pieces[i]) {
                i += 1;
                continue;
            }
            let mut j = i;
            while j + 1 < self.pieces.len()
                && fine(&self.pieces[j + 1])
                && turn(self.pieces[j].angle(0.0), self.pieces[j + 1].angle(0.0)).abs() < corner
            {
                j += 1;
            }
            if j >= i + 2 {
                let mut mid_s = Vec::with_capacity(j - i + 1);
                let mut theta = Vec::with_capacity(j - i + 1);
                for k in i..=j {
                    mid_s.push(0.5 * (self.cum[k] + self.cum[k + 1]));
                    let a = self.pieces[k].angle(0.0);
                    let a = match theta.last() {
                        Some(&prev) => prev + turn(prev, a),
                        None => a,
                    };
                    theta.push(a);
                }
                let r = self.runs.len() as u32;
                for k in i..=j {
                    self.run_of[k] = Some(r);
                }
                self.runs.push(Run {
                    first: i,
                    last: j,
                    mid_s,
                    theta,
                });
            }
            i = j + 1;
        }
    }

    /// Total length L, mm.
    pub fn length(&self) -> f64 {
        *self.cum.last().unwrap_or(&0.0)
    }

    pub fn pieces(&self) -> &[Piece] {
        &self.pieces
    }

    pub fn is_empty(&self) -> bool {
        self.pieces.is_empty()
    }

    /// Start point, mm.
    pub fn start(&self) -> [f64; 2] {
        self.pieces.first().map_or([0.0; 2], Piece::start)
    }

    /// End point, mm.
    pub fn end(&self) -> [f64; 2] {
        self.pieces.last().map_or([0.0; 2], Piece::end)
    }

    /// The piece at arc length `s` and the local arc length within it.
    fn locate(&self, s: f64) -> (usize, f64) {
        if self.pieces.is_empty() {
            return (0, 0.0);
        }
        let s = s.clamp(0.0, self.length());
        // The last piece whose start is <= s.
        let i = self.cum[..self.pieces.len()]
            .partition_point(|&c| c <= s)
            .saturating_sub(1);
        (i, s - self.cum[i])
    }

    /// Position at arc length `s`, mm (clamped to 0..=L).
    pub fn position(&self, s: f64) -> [f64; 2] {
        let (i, u) = self.locate(s);
        self.pieces.get(i).map_or([0.0; 2], |p| p.position(u))
    }

    /// Tangent angle θ at `s` (smoothed on fine runs), radians.
    fn theta(&self, s: f64) -> f64 {
        let (i, u) = self.locate(s);
        let Some(piece) = self.pieces.get(i) else {
            return 0.0;
        };
        match self.run_of[i] {
            Some(r) => interp_theta(&self.runs[r as usize], s),
            None => piece.angle(u),
        }
    }

    /// Signed curvature at `s`, 1/mm.
    pub fn curvature(&self, s: f64) -> f64 {
        let (i, _) = self.locate(s);
        let Some(piece) = self.pieces.get(i) else {
            return 0.0;
        };
        match self.run_of[i] {
            Some(r) => {
                let run = &self.runs[r as usize];
                let lo = self.cum[run.first];
                let hi = self.cum[run.last + 1];
                let w = self.settings.smoothing_mm;
                let (a, b) = ((s - w).max(lo), (s + w).min(hi));
                if b - a <= 1e-12 {
                    return 0.0;
                }
                (interp_theta(run, b) - interp_theta(run, a)) / (b - a)
            }
            None => piece.curvature(),
        }
    }

    /// Unit tangent at `s` (smoothed on fine runs): [`Path::at`]'s `t` alone.
    pub fn tangent(&self, s: f64) -> [f64; 2] {
        let th = self.theta(s);
        [th.cos(), th.sin()]
    }

    /// Everything at arc length `s`.
    pub fn at(&self, s: f64) -> PathPoint {
        let th = self.theta(s);
        let t = [th.cos(), th.sin()];
        let n = [-t[1], t[0]];
        let k = self.curvature(s);
        // ρ' by a central difference over half the smoothing window (zero on lines and arcs).
        let (i, _) = self.locate(s);
        let dk = if self.run_of.get(i).copied().flatten().is_some() {
            let h = 0.5 * self.settings.smoothing_mm;
            (self.curvature(s + h) - self.curvature(s - h)) / (2.0 * h)
        } else {
            0.0
        };
        PathPoint {
            p: self.position(s),
            t,
            curvature: k,
            d2: [k * n[0], k * n[1]],
            d3: [dk * n[0] - k * k * t[0], dk * n[1] - k * k * t[1]],
        }
    }

    /// Whether the end meets the start within `tol_mm`.
    pub fn is_closed(&self, tol_mm: f64) -> bool {
        !self.pieces.is_empty() && dist(self.start(), self.end()) <= tol_mm
    }

    /// `n` points at uniform arc length from 0 to L inclusive.
    pub fn sample(&self, n: usize) -> Vec<[f64; 2]> {
        let l = self.length();
        (0..n)
            .map(|k| {
                self.position(if n > 1 {
                    l * k as f64 / (n - 1) as f64
                } else {
                    0.0
                })
            })
            .collect()
    }

    /// A polyline through the path with chords within `tol_mm` of arcs (lines are kept).
    pub fn polyline(&self, tol_mm: f64) -> Vec<[f64; 2]> {
        let mut out = vec![self.start()];
        for p in &self.pieces {
            match p {
                Piece::Line(l) => out.push([l.to.x, l.to.y]),
                Piece::Arc(a) => a.for_each_flattened(tol_mm, &mut |seg: &LineSegment<f64>| {
                    out.push([seg.to.x, seg.to.y]);
                }),
            }
        }
        out
    }

    /// Signed area enclosed by the closed path, mm² (positive counter-clockwise).
    pub fn signed_area(&self) -> f64 {
        let pts = self.polyline(0.01);
        let mut a = 0.0;
        for w in pts.windows(2) {
            a += w[0][0] * w[1][1] - w[1][0] * w[0][1];
        }
        if let (Some(f), Some(l)) = (pts.first(), pts.last()) {
            a += l[0] * f[1] - f[0] * l[1];
        }
        0.5 * a
    }

    /// Distance from a point to the path and the arc length of the closest point, mm.
    pub fn closest(&self, q: [f64; 2]) -> (f64, f64) {
        let mut best = (f64::INFINITY, 0.0);
        for (i, p) in self.pieces.iter().enumerate() {
            let (d, u) = closest_on_piece(p, q);
            if d < best.0 {
                best = (d, self.cum[i] + u);
            }
        }
        best
    }

    /// The closest point to `q` among the pieces within `window_mm` of arc length around
    /// `s_hint_mm` (wrapping around a closed path): (distance mm, arc length mm). For locating
    /// samples whose reference progress is known, in time independent of the path's size.
    pub fn closest_near(&self, q: [f64; 2], s_hint_mm: f64, window_mm: f64) -> (f64, f64) {
        let l = self.length();
        if self.pieces.is_empty() {
            return (f64::INFINITY, 0.0);
        }
        let mut best = (f64::INFINITY, 0.0);
        let mut scan = |lo: f64, hi: f64| {
            let first = self.cum.partition_point(|&c| c < lo).saturating_sub(1);
            for i in first..self.pieces.len() {
                if self.cum[i] > hi {
                    break;
                }
                let (d, u) = closest_on_piece(&self.pieces[i], q);
                if d < best.0 {
                    best = (d, self.cum[i] + u);
                }
            }
        };
        scan(s_hint_mm - window_mm, s_hint_mm + window_mm);
        if self.is_closed(1e-6) {
            if s_hint_mm - window_mm < 0.0 {
                scan(l + s_hint_mm - window_mm, l);
            }
            if s_hint_mm + window_mm > l {
                scan(0.0, s_hint_mm + window_mm - l);
            }
        }
        best
    }

    /// Tangent discontinuities between pieces: arc length and turn angle (radians) of every
    /// corner sharper than the settings' corner angle.
    pub fn corners(&self) -> Vec<(f64, f64)> {
        let limit = self.settings.corner_deg.to_radians();
        let mut out = Vec::new();
        for i in 1..self.pieces.len() {
            let a = self.pieces[i - 1].angle(self.pieces[i - 1].length());
            let b = self.pieces[i].angle(0.0);
            let tr = turn(a, b);
            if tr.abs() >= limit {
                out.push((self.cum[i], tr));
            }
        }
        out
    }
}

fn interp_theta(run: &Run, s: f64) -> f64 {
    let (ms, th) = (&run.mid_s, &run.theta);
    if s <= ms[0] {
        return th[0];
    }
    if s >= ms[ms.len() - 1] {
        return th[th.len() - 1];
    }
    let k = ms.partition_point(|&m| m <= s).saturating_sub(1);
    let f = (s - ms[k]) / (ms[k + 1] - ms[k]);
    th[k] + f * (th[k + 1] - th[k])
}

/// The turn from direction `a` to direction `b`, in (−π, π].
pub fn turn(a: f64, b: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut d = (b - a).rem_euclid(tau);
    if d > std::f64::consts::PI {
        d -= tau;
    }
    d
}

pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Distance from `q` to a piece and the local arc length of the closest point.
fn closest_on_piece(p: &Piece, q: [f64; 2]) -> (f64, f64) {
    match p {
        Piece::Line(l) => {
            let v = l.to_vector();
            let len2 = v.square_length();
            let t = if len2 > 0.0 {
                (((q[0] - l.from.x) * v.x + (q[1] - l.from.y) * v.y) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = [l.from.x + t * v.x, l.from.y + t * v.y];
            (dist(c, q), t * len2.sqrt())
        }
        Piece::Arc(a) => {
            let r = a.radii.x;
            let sweep = a.sweep_angle.radians;
            let phi = (q[1] - a.center.y).atan2(q[0] - a.center.x);
            // Angle from the start, in the direction of the sweep.
            let mut d = (phi - a.start_angle.radians) * sweep.signum();
            d = d.rem_euclid(std::f64::consts::TAU);
            let len = r * sweep.abs();
            let on_arc = d <= sweep.abs();
            let c = [a.center.x, a.center.y];
            if on_arc {
                ((dist(q, c) - r).abs(), r * d)
            } else {
                let (s, e) = (p.start(), p.end());
                let (ds, de) = (dist(q, s), dist(q, e));
                if ds <= de { (ds, 0.0) } else { (de, len) }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

    #[test]
    fn closest_near_agrees_with_closest_and_wraps() {
        // A closed 10 × 10 square of four lines, starting at the origin.
        let c = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [0.0, 10.0],
            [0.0, 0.0],
        ];
        let square = Path::new(
            c.windows(2).map(|w| Piece::line(w[0], w[1])).collect(),
            PathSettings::default(),
        );
        for (q, hint) in [
            ([5.0, -0.1], 5.0),
            ([10.1, 5.0], 15.0),
            ([0.1, 0.5], 39.9),
            ([0.5, 0.1], 0.2),
        ] {
            let (d, s) = square.closest(q);
            let (dn, sn) = square.closest_near(q, hint, 2.0);
            assert!((d - dn).abs() < 1e-12, "{q:?}: {d} vs {dn}");
            let ds = (s - sn).abs();
            assert!(
                ds < 1e-9 || (ds - 40.0).abs() < 1e-9,
                "{q:?}: s {s} vs {sn}"
            );
        }
        // Far from the hint only the window is searched.
        assert!(square.closest_near([5.0, 10.0], 5.0, 1.0).0 > 5.0);
    }

    #[test]
    fn arc_curvature_is_one_over_r() {
        // A G2 (clockwise) half circle of radius 4: curvature −1/4, a G3: +1/4.
        let cw = Path::new(
            vec![Piece::arc([0.0, 0.0], 4.0, PI, -PI)],
            PathSettings::default(),
        );
        let ccw = Path::new(
            vec![Piece::arc([0.0, 0.0], 4.0, 0.0, PI)],
            PathSettings::default(),
        );
        assert!((cw.length() - 4.0 * PI).abs() < 1e-12);
        assert!((cw.curvature(3.0) + 0.25).abs() < 1e-12);
        assert!((ccw.curvature(3.0) - 0.25).abs() < 1e-12);
        let p = ccw.at(2.0 * PI); // quarter way: top of the circle
        assert!((p.p[0]).abs() < 1e-9 && (p.p[1] - 4.0).abs() < 1e-9);
        assert!((p.t[0] + 1.0).abs() < 1e-9, "{:?}", p.t);
        // x'' = ρ n points to the centre.
        assert!((p.d2[1] + 0.25).abs() < 1e-9);
    }

    #[test]
    fn fine_chords_have_the_curvature_of_their_circle() {
        // A 5 mm circle of 0.1 mm chords, counter-clockwise.
        let n = (TAU * 5.0 / 0.1).round() as usize;
        let pts: Vec<[f64; 2]> = (0..=n)
            .map(|k| {
                let a = TAU * k as f64 / n as f64;
                [5.0 * a.cos(), 5.0 * a.sin()]
            })
            .collect();
        let pieces = pts.windows(2).map(|w| Piece::line(w[0], w[1])).collect();
        let path = Path::new(pieces, PathSettings::default());
        let l = path.length();
        for k in 1..40 {
            let s = 1.0 + (l - 2.0) * k as f64 / 40.0;
            let c = path.curvature(s);
            assert!((c - 0.2).abs() < 0.2 * 0.02, "curvature {c} at s = {s}");
            let p = path.at(s);
            // The smoothed tangent is perpendicular to the radius.
            assert!((p.t[0] * p.p[0] + p.t[1] * p.p[1]).abs() < 0.05);
        }
    }

    #[test]
    fn corners_stay_corners() {
        // A square of 10 mm sides made of 0.5 mm chords: zero curvature along the sides, four
        // (three inner) corners of 90°.
        let mut pts = Vec::new();
        for (a, b) in [
            ([0.0, 0.0], [10.0, 0.0]),
            ([10.0, 0.0], [10.0, 10.0]),
            ([10.0, 10.0], [0.0, 10.0]),
        ] {
            for k in 0..20 {
                let f = k as f64 / 20.0;
                pts.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
            }
        }
        pts.push([0.0, 10.0]);
        let pieces = pts.windows(2).map(|w| Piece::line(w[0], w[1])).collect();
        let path = Path::new(pieces, PathSettings::default());
        assert_eq!(path.corners().len(), 2);
        assert!(path.curvature(5.0).abs() < 1e-12);
        assert!(path.curvature(15.0).abs() < 1e-12);
    }

    #[test]
    fn lookup_and_closest_point() {
        let path = Path::new(
            vec![
                Piece::line([0.0, 0.0], [10.0, 0.0]),
                Piece::arc([10.0, 5.0], 5.0, -PI / 2.0, PI),
            ],
            PathSettings::default(),
        );
        assert!((path.length() - (10.0 + 5.0 * PI)).abs() < 1e-12);
        let e = path.position(path.length());
        assert!((e[0] - 10.0).abs() < 1e-9 && (e[1] - 10.0).abs() < 1e-9);
        let (d, s) = path.closest([16.0, 5.0]);
        assert!((d - 1.0).abs() < 1e-9);
        assert!((s - (10.0 + 2.5 * PI)).abs() < 1e-9);
        let (d, s) = path.closest([4.0, -2.0]);
        assert!((d - 2.0).abs() < 1e-12 && (s - 4.0).abs() < 1e-12);
        // Positions outside 0..=L clamp.
        assert_eq!(path.position(-1.0), [0.0, 0.0]);
    }
}
