//! The toolpath representation of the samples and its G-code text.
//!
//! Every coordinate the programs print is an integer number of micrometres ([`Um`]) before it
//! is printed, so printing is exact (`1234` µm is `1.234`), consecutive points that would print
//! the same are recognised exactly, and a closed loop ends on exactly the coordinates it began
//! with.

use std::fmt::Write as _;

/// A point in the XY plane in integer micrometres: exactly what the program prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Um {
    pub x: i64,
    pub y: i64,
}

impl Um {
    /// The nearest micrometre point to `p` (mm). Rounding is half away from zero, so it is
    /// odd-symmetric: mirrored geometry prints mirrored.
    pub fn from_mm(p: [f64; 2]) -> Um {
        Um {
            x: (p[0] * 1000.0).round() as i64,
            y: (p[1] * 1000.0).round() as i64,
        }
    }

    /// The point in mm.
    pub fn mm(self) -> [f64; 2] {
        [self.x as f64 / 1000.0, self.y as f64 / 1000.0]
    }

    /// The point turned by 180° about the origin.
    pub fn rot180(self) -> Um {
        Um {
            x: -self.x,
            y: -self.y,
        }
    }
}

/// One feed move in the XY plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Move {
    /// G1 to the point.
    Line(Um),
    /// G2 (`ccw == false`) or G3 to `end` about `center`.
    Arc { end: Um, center: Um, ccw: bool },
}

impl Move {
    pub fn end(self) -> Um {
        match self {
            Move::Line(p) | Move::Arc { end: p, .. } => p,
        }
    }

    pub fn rot180(self) -> Move {
        match self {
            Move::Line(p) => Move::Line(p.rot180()),
            Move::Arc { end, center, ccw } => Move::Arc {
                end: end.rot180(),
                center: center.rot180(),
                ccw,
            },
        }
    }
}

/// One cutting pass at one Z level: rapid to `start`, plunge, then `moves` (lead-in arc,
/// the closed contour, lead-out arc), then retract.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PassPath {
    /// Lead-in start, µm.
    pub start: Um,
    /// Lead-in, closed contour, lead-out.
    pub moves: Vec<Move>,
}

/// Micrometres as mm with exactly three decimals (`-5` → `-0.005`, `0` → `0.000`).
pub fn mm3(um: i64) -> String {
    let sign = if um < 0 { "-" } else { "" };
    let a = um.unsigned_abs();
    format!("{sign}{}.{:03}", a / 1000, a % 1000)
}

/// Writes blocks the way a CAM post does: motion G words and axis words only when they change
/// (arcs always carry their G word and both end coordinates), F only when it changes.
#[derive(Debug, Default)]
pub struct Writer {
    out: String,
    motion: Option<u8>,
    x: Option<i64>,
    y: Option<i64>,
    z: Option<i64>,
    feed: Option<u32>,
}

impl Writer {
    pub fn line(&mut self, text: &str) {
        self.out.push_str(text);
        self.out.push('\n');
    }

    pub fn comment(&mut self, text: &str) {
        debug_assert!(!text.contains(['(', ')']), "comments cannot nest: {text}");
        let _ = writeln!(self.out, "({text})");
    }

    fn motion_word(&mut self, g: u8, block: &mut String) {
        if self.motion != Some(g) || g >= 2 {
            let _ = write!(block, "G{g} ");
        }
        self.motion = Some(g);
    }

    fn feed_word(&mut self, f: Option<u32>, block: &mut String) {
        if let Some(f) = f
            && self.feed != Some(f)
        {
            let _ = write!(block, "F{f} ");
            self.feed = Some(f);
        }
    }

    fn finish(&mut self, mut block: String) {
        let trimmed = block.trim_end().len();
        block.truncate(trimmed);
        self.line(&block);
    }

    /// G0 or G1 (`feed` in mm/min) to the given axes; unchanged axes are left out and a move
    /// that changes nothing is not written.
    fn straight(
        &mut self,
        g: u8,
        x: Option<i64>,
        y: Option<i64>,
        z: Option<i64>,
        feed: Option<u32>,
    ) {
        let mut words = String::new();
        for (name, new, cur) in [('X', x, self.x), ('Y', y, self.y), ('Z', z, self.z)] {
            if let Some(v) = new
                && cur != Some(v)
            {
                let _ = write!(words, "{name}{} ", mm3(v));
            }
        }
        if words.is_empty() {
            return;
        }
        let mut block = String::new();
        self.motion_word(g, &mut block);
        block.push_str(&words);
        self.feed_word(feed, &mut block);
        self.x = x.or(self.x);
        self.y = y.or(self.y);
        self.z = z.or(self.z);
        self.finish(block);
    }

    pub fn rapid_xy(&mut self, p: Um) {
        self.straight(0, Some(p.x), Some(p.y), None, None);
    }

    pub fn rapid_z(&mut self, z_um: i64) {
        self.straight(0, None, None, Some(z_um), None);
    }

    pub fn feed_z(&mut self, z_um: i64, feed: u32) {
        self.straight(1, None, None, Some(z_um), Some(feed));
    }

    pub fn feed_move(&mut self, m: Move, feed: u32) {
        match m {
            Move::Line(p) => self.straight(1, Some(p.x), Some(p.y), None, Some(feed)),
            Move::Arc { end, center, ccw } => {
                let (Some(x), Some(y)) = (self.x, self.y) else {
                    unreachable!("an arc always follows a positioning move");
                };
                let mut block = String::new();
                self.motion_word(if ccw { 3 } else { 2 }, &mut block);
                let _ = write!(
                    block,
                    "X{} Y{} I{} J{} ",
                    mm3(end.x),
                    mm3(end.y),
                    mm3(center.x - x),
                    mm3(center.y - y)
                );
                self.feed_word(Some(feed), &mut block);
                self.x = Some(end.x);
                self.y = Some(end.y);
                self.finish(block);
            }
        }
    }

    pub fn into_string(self) -> String {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prints_micrometres_exactly() {
        assert_eq!(mm3(0), "0.000");
        assert_eq!(mm3(-5), "-0.005");
        assert_eq!(mm3(31_750), "31.750");
        assert_eq!(mm3(-1_500), "-1.500");
        assert_eq!(Um::from_mm([-0.0004, 1.2345]), Um { x: 0, y: 1235 });
        assert_eq!(Um::from_mm([-1.2345, 0.0]), Um { x: -1235, y: 0 });
    }

    #[test]
    fn leaves_out_what_did_not_change() {
        let mut w = Writer::default();
        w.rapid_z(5000);
        w.rapid_xy(Um { x: 1000, y: 2000 });
        w.rapid_z(1000);
        w.feed_z(-1500, 120);
        w.feed_move(Move::Line(Um { x: 3000, y: 2000 }), 360);
        w.feed_move(Move::Line(Um { x: 3000, y: 2000 }), 360);
        w.feed_move(Move::Line(Um { x: 3000, y: 0 }), 360);
        w.feed_move(
            Move::Arc {
                end: Um { x: 1000, y: 0 },
                center: Um { x: 2000, y: 0 },
                ccw: false,
            },
            360,
        );
        w.feed_move(Move::Line(Um { x: 0, y: 0 }), 360);
        assert_eq!(
            w.into_string(),
            "G0 Z5.000\nX1.000 Y2.000\nZ1.000\nG1 Z-1.500 F120\nX3.000 F360\nY0.000\n\
             G2 X1.000 Y0.000 I-1.000 J0.000\nG1 X0.000\n"
        );
    }
}
