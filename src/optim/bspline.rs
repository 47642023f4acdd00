//! The uniform B-spline s(t) of the optimizer (Eq. 22).
//!
//! Progress is `s(t) = Σ_i P_i N((t − t_i)/T_c)` with control points `P_i` (mm of arc length)
//! every `T_c` (5 ms by default, the paper's 10 ms halved, see `OptimSettings`) and the
//! cardinal B-spline `N` of degree `d` (order `d + 1`; the paper's "fifth order" is order 5,
//! degree 4, whose jerk is continuous). The trajectory is sampled every `T_s` (1 ms), so
//! `T_c = n_c T_s` (`n_c` = 10 in the paper), and sample `k` lies in interval
//! `i = ⌊k / n_c⌋` at phase `r = k mod n_c`:
//!
//! ```text
//! s(k T_s) = Σ_{j=0..d} B_{r,j} P_{i+j},      B_{r,j} = N(r / n_c + d − j)
//! ```
//!
//! The sampling matrix Ψ of Eq. 22 is therefore banded with `d + 1` entries per row, and its
//! rows repeat with period `n_c`; [`Basis`] holds that one period for the value and the first
//! three time derivatives, and nothing ever forms Ψ densely. Splitting Ψ into its current and
//! past columns (Ψ_c, Ψ_p) is choosing which control point indices are variables.

/// Number of derivative levels tabulated: position, velocity, acceleration, jerk.
pub const LEVELS: usize = 4;

/// One period of the banded sampling matrices and their time derivatives.
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    /// Degree `d` of the spline.
    pub degree: usize,
    /// Samples per control interval, `n_c`.
    pub samples_per_interval: usize,
    /// Sampling time `T_s`, s.
    pub ts_s: f64,
    /// `table[level][r][j]`: the `level`-th time derivative (per s^level) of the weight of
    /// control point `i + j` at phase `r`.
    table: Vec<Vec<Vec<f64>>>,
}

impl Basis {
    /// The basis for `degree` (1..=7), `samples_per_interval ≥ 1` and `ts_s > 0`.
    pub fn new(degree: usize, samples_per_interval: usize, ts_s: f64) -> Basis {
        let tc = samples_per_interval as f64 * ts_s;
        let table = (0..LEVELS)
            .map(|level| {
                (0..samples_per_interval)
                    .map(|r| {
                        let u = r as f64 / samples_per_interval as f64;
                        (0..=degree)
                            .map(|j| {
                                cardinal(degree, level, u + (degree - j) as f64)
                                    / tc.powi(level as i32)
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        Basis {
            degree,
            samples_per_interval,
            ts_s,
            table,
        }
    }

    /// The weights of sample `k` at derivative `level`, and the index of the control point
    /// the first weight belongs to.
    #[inline]
    pub fn row(&self, level: usize, k: usize) -> (usize, &[f64]) {
        let (i, r) = (k / self.samples_per_interval, k % self.samples_per_interval);
        (i, &self.table[level][r])
    }

    /// The `level`-th time derivative of s at sample `k` (mm/s^level). Control points past the
    /// end of `cps` repeat the last one (the spline is at rest after its last point).
    pub fn eval(&self, cps: &[f64], level: usize, k: usize) -> f64 {
        let (i, w) = self.row(level, k);
        let last = cps.len().saturating_sub(1);
        w.iter()
            .enumerate()
            .map(|(j, &w)| w * cps.get(i + j).copied().unwrap_or(cps[last]))
            .sum()
    }

    /// [`Basis::eval`] of the points `head` followed by `tail`, without joining them (the
    /// same value, to the bit).
    pub fn eval_joined(&self, head: &[f64], tail: &[f64], level: usize, k: usize) -> f64 {
        let (i, w) = self.row(level, k);
        let len = head.len() + tail.len();
        let at = |j: usize| match j.checked_sub(head.len()) {
            None => head[j],
            Some(t) => tail[t],
        };
        let last = len.saturating_sub(1);
        w.iter()
            .enumerate()
            .map(|(j, &w)| w * at(if i + j < len { i + j } else { last }))
            .sum()
    }

    /// The number of control points whose weights reach sample `k` at phase 0 and beyond:
    /// sample `k` needs control points up to `last_cp(k)` inclusive.
    pub fn last_cp(&self, k: usize) -> usize {
        let (i, r) = (k / self.samples_per_interval, k % self.samples_per_interval);
        // At phase 0 the weight of the last point is N(0) = 0.
        if r == 0 {
            i + self.degree - 1
        } else {
            i + self.degree
        }
    }
}

/// The `level`-th derivative of the cardinal B-spline of `degree` (support [0, degree + 1]) at
/// `x`, by the truncated-power formula `N(x) = Σ_k (−1)^k C(d+1, k) (x − k)_+^d / d!`.
fn cardinal(degree: usize, level: usize, x: f64) -> f64 {
    if level > degree {
        return 0.0;
    }
    let d = degree as i32;
    let p = d - level as i32;
    // d! / (d − level)! / d! = 1 / (d − level)!
    let scale = 1.0 / factorial(p as usize);
    let mut sum = 0.0;
    for k in 0..=degree + 1 {
        let t = x - k as f64;
        if t > 0.0 || (p == 0 && t >= 0.0) {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            sum += sign * binomial(degree + 1, k) * t.powi(p);
        }
    }
    sum * scale
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

fn binomial(n: usize, k: usize) -> f64 {
    factorial(n) / (factorial(k) * factorial(n - k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_of_unity_and_derivatives_of_a_ramp() {
        let b = Basis::new(4, 10, 0.001);
        for r in 0..10 {
            let w = b.row(0, r).1;
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(w.iter().all(|&x| x >= -1e-15));
            for level in 1..LEVELS {
                assert!(b.row(level, r).1.iter().sum::<f64>().abs() < 1e-6);
            }
        }
        // Control points on a line P_i = 0.01 i (1 mm/s at T_c = 10 ms): s = t + const,
        // velocity 1, higher derivatives 0.
        let cps: Vec<f64> = (0..20).map(|i| 0.01 * i as f64).collect();
        for k in 20..100 {
            assert!((b.eval(&cps, 1, k) - 1.0).abs() < 1e-9);
            assert!(b.eval(&cps, 2, k).abs() < 1e-6);
            let ds = b.eval(&cps, 0, k + 1) - b.eval(&cps, 0, k);
            assert!((ds - 0.001).abs() < 1e-12);
        }
        assert_eq!(b.row(0, 0).1[4], 0.0);
        assert_eq!(b.last_cp(0), 3);
        assert_eq!(b.last_cp(1), 4);
    }

    /// The points evaluated in two pieces give the joined points' values to the bit, at
    /// every split, level and sample (past the last point too).
    #[test]
    fn joined_points_evaluate_as_one() {
        let b = Basis::new(5, 10, 0.001);
        let cps: Vec<f64> = (0..24)
            .map(|i| ((i as f64) * 0.7).sin() + 0.1 * i as f64)
            .collect();
        for split in 0..=cps.len() {
            let (head, tail) = cps.split_at(split);
            for level in 0..LEVELS {
                for k in 0..260 {
                    let (one, two) = (b.eval(&cps, level, k), b.eval_joined(head, tail, level, k));
                    assert_eq!(
                        one.to_bits(),
                        two.to_bits(),
                        "split {split} level {level} k {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn analytic_derivatives_match_differences() {
        let b = Basis::new(4, 10, 0.001);
        let cps: Vec<f64> = (0..30).map(|i| ((i as f64) * 0.3).sin()).collect();
        for k in 10..200 {
            let fd = (b.eval(&cps, 0, k + 1) - b.eval(&cps, 0, k - 1)) / 0.002;
            let v = b.eval(&cps, 1, k);
            assert!((fd - v).abs() < 1e-3 * (1.0 + v.abs()), "{k} {fd} {v}");
        }
    }

    /// The optimizer's feed rows rest on this: points at most F T_c apart (and in order)
    /// keep every sample's backward-difference feed within [0, F], however they vary.
    #[test]
    fn point_steps_under_f_tc_keep_every_sampled_feed_under_f() {
        let (b, f_max, tc) = (Basis::new(4, 10, 0.001), 15.0, 0.01);
        let mut rand = crate::testing::xorshift_uniform(0x2545_f491_4f6c_dd1du64);
        let mut worst = 0.0f64;
        for _ in 0..50 {
            // Steps anywhere in [0, F T_c], often at either end.
            let mut cps = vec![0.0];
            for _ in 0..40 {
                let u = rand();
                let step = if u < 0.3 {
                    1.0
                } else if u < 0.4 {
                    0.0
                } else {
                    rand()
                };
                cps.push(cps[cps.len() - 1] + step * f_max * tc);
            }
            for k in 1..400 {
                let feed = (b.eval(&cps, 0, k) - b.eval(&cps, 0, k - 1)) / 0.001;
                assert!(feed >= -1e-9, "{feed} at {k}");
                worst = worst.max(feed);
            }
        }
        assert!(worst <= f_max * (1.0 + 1e-9), "{worst}");
        // The bound is reached: runs of full steps give the full feed.
        assert!(worst > 0.999 * f_max, "{worst}");
    }
}
