//! Trigonometry from the four basic operations and `sqrt`, so that the sample programs are
//! byte-identical on every machine.
//!
//! `f64::sin`, `cos` and `atan2` call the platform's libm, whose last bit differs between
//! C libraries; IEEE 754 only fixes `+ − × ÷` and `sqrt` (correctly rounded), and Rust never
//! fuses a multiply and an add on its own. These functions use nothing else, so they give the
//! same bits everywhere. They are accurate to a few ulps for the moderate arguments the sample
//! geometry needs (|x| < 10⁴ rad), which is far below the 1 µm the programs print.

use std::f64::consts::{FRAC_PI_2, PI};

/// π/2 split into a head with 33 significant bits and the rest (fdlibm's `pio2_1`,
/// `pio2_1t`), so that `x − k·π/2` is exact in its first part for moderate `k`.
const PIO2_HI: f64 = 1.570_796_326_734_125_6;
const PIO2_LO: f64 = 6.077_100_506_506_192e-11;

/// Sine and cosine of `x` (radians).
pub fn sin_cos(x: f64) -> (f64, f64) {
    // Reduce to r ∈ [−π/4, π/4] and the quadrant k mod 4.
    let k = (x / FRAC_PI_2).round();
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let r2 = r * r;
    // Taylor series; |r| ≤ π/4 makes the 11th terms smaller than 1e-20.
    let (mut s, mut c) = (r, 1.0);
    let (mut ts, mut tc) = (r, 1.0);
    for i in 1..=11 {
        let n = 2.0 * i as f64;
        ts *= -r2 / (n * (n + 1.0));
        tc *= -r2 / ((n - 1.0) * n);
        s += ts;
        c += tc;
    }
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Arc tangent of `x`, in (−π/2, π/2).
pub fn atan(x: f64) -> f64 {
    if x < 0.0 {
        return -atan(-x);
    }
    if x > 1.0 {
        return FRAC_PI_2 - atan(1.0 / x);
    }
    // Two argument halvings, atan x = 2 atan(x / (1 + √(1 + x²))), bring x ≤ tan(π/16) < 0.2,
    // where 14 terms of the series reach 1e-20.
    let mut y = x;
    for _ in 0..2 {
        y /= 1.0 + (1.0 + y * y).sqrt();
    }
    let y2 = y * y;
    let mut term = y;
    let mut sum = y;
    for i in 1..=14 {
        term *= -y2;
        sum += term / (2 * i + 1) as f64;
    }
    4.0 * sum
}

/// Angle of the vector (x, y) from the +x axis, in (−π, π].
pub fn atan2(y: f64, x: f64) -> f64 {
    if x > 0.0 {
        atan(y / x)
    } else if x < 0.0 {
        if y >= 0.0 {
            atan(y / x) + PI
        } else {
            atan(y / x) - PI
        }
    } else if y > 0.0 {
        FRAC_PI_2
    } else if y < 0.0 {
        -FRAC_PI_2
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agrees_with_libm() {
        for i in -2000..=2000 {
            let x = i as f64 * 0.0137;
            let (s, c) = sin_cos(x);
            assert!((s - x.sin()).abs() < 1e-15, "sin {x}");
            assert!((c - x.cos()).abs() < 1e-15, "cos {x}");
            assert!((atan(x) - x.atan()).abs() < 1e-15, "atan {x}");
            let (y, z) = (x.sin() * 3.0, (x * 0.7).cos() - 0.2);
            assert!((atan2(y, z) - y.atan2(z)).abs() < 1e-14, "atan2 {y} {z}");
        }
        assert_eq!(atan2(0.0, -1.0), PI);
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }
}
