//! The reference x_d(s), y_d(s) the optimizer differentiates: the programmed lines and arcs
//! exactly, with the tangent of the piece itself (not the smoothed tangent of fine G1 runs that
//! learning uses). The linearization needs dx/ds of the positions the drive is actually sent,
//! and on a chord that is the chord's direction.

use crate::geom::path::{Path, Piece};

#[derive(Debug, Clone)]
pub struct Reference {
    pieces: Vec<Piece>,
    cum: Vec<f64>,
    length_mm: f64,
}

impl Reference {
    pub fn new(path: &Path) -> Reference {
        let pieces = path.pieces().to_vec();
        let mut cum = Vec::with_capacity(pieces.len() + 1);
        let mut s = 0.0;
        for p in &pieces {
            cum.push(s);
            s += p.length();
        }
        cum.push(s);
        Reference {
            pieces,
            cum,
            length_mm: s,
        }
    }

    /// Total length L, mm.
    pub fn length_mm(&self) -> f64 {
        self.length_mm
    }

    /// Position (mm) and unit tangent dx/ds at arc length `s_mm`, clamped to [0, L].
    pub fn at(&self, s_mm: f64) -> ([f64; 2], [f64; 2]) {
        if self.pieces.is_empty() {
            return ([0.0; 2], [1.0, 0.0]);
        }
        let s = s_mm.clamp(0.0, self.length_mm);
        let i = self.cum[..self.pieces.len()]
            .partition_point(|&c| c <= s)
            .saturating_sub(1);
        let u = s - self.cum[i];
        match &self.pieces[i] {
            Piece::Line(l) => {
                let v = l.to_vector();
                let len = v.length();
                let t = if len > 0.0 {
                    [v.x / len, v.y / len]
                } else {
                    [1.0, 0.0]
                };
                ([l.from.x + t[0] * u, l.from.y + t[1] * u], t)
            }
            Piece::Arc(a) => {
                let r = a.radii.x;
                let sweep = a.sweep_angle.radians;
                let phi = a.start_angle.radians + sweep.signum() * u / r;
                let (sn, cs) = phi.sin_cos();
                let sg = sweep.signum();
                (
                    [a.center.x + r * cs, a.center.y + r * sn],
                    [-sg * sn, sg * cs],
                )
            }
        }
    }
}
