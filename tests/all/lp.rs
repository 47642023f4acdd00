//! The active-set LP solver (`optim::lp`) against the reference (clarabel) on degenerate,
//! redundant, infeasible and badly scaled LPs: the same optimum within a relative tolerance,
//! never a false infeasibility, and a pivot limit that gives up rather than misleads.

use feedopt::optim::lp::{self, Outcome, Problem, Rows};
use feedopt::optim::slp::{ReferenceOutcome, solve_reference};
use proptest::prelude::*;

/// splitmix64 in [0, 1).
fn unit(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// What a generated LP is like.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// Banded random rows, some violated at the origin.
    Banded,
    /// More rows than variables tight at one vertex, which is optimal.
    Degenerate,
    /// Rows repeated at other scales and sums of rows.
    Redundant,
    /// Two rows that contradict each other.
    Infeasible,
}

/// An LP in its plain form: `max c·x, lo ≤ x ≤ hi, a x ≤ b` (rows as sparse entries).
#[derive(Debug, Clone)]
struct Lp {
    c: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    rows: Vec<(Vec<(usize, f64)>, f64)>,
}

impl Lp {
    fn generate(kind: Kind, n: usize, seed: u64) -> Lp {
        let mut st = seed;
        let mut r = move || unit(&mut st);
        let lo: Vec<f64> = (0..n).map(|_| -2.0 * r()).collect();
        let hi: Vec<f64> = (0..n).map(|_| 1.0 + 2.0 * r()).collect();
        let mut rows = Vec::new();
        let mut c: Vec<f64> = (0..n).map(|_| 2.0 * r() - 1.0).collect();
        match kind {
            Kind::Banded | Kind::Redundant | Kind::Infeasible => {
                for k in 0..4 * n {
                    let first = k % n;
                    let e: Vec<(usize, f64)> = (first..(first + 3).min(n))
                        .map(|i| (i, 2.0 * r() - 1.0))
                        .collect();
                    rows.push((e, r() - 0.3));
                }
            }
            Kind::Degenerate => {
                // A vertex x0 inside the box with 2n rows through it; c a positive
                // combination of n of their normals, so x0 is optimal.
                let x0: Vec<f64> = (0..n)
                    .map(|i| lo[i] + (hi[i] - lo[i]) * (0.2 + 0.6 * r()))
                    .collect();
                c.iter_mut().for_each(|v| *v = 0.0);
                for k in 0..2 * n {
                    let mut e: Vec<(usize, f64)> = Vec::new();
                    for i in 0..n {
                        if r() < 0.6 {
                            // Small integers plus a little: many ties in the ratio tests.
                            let v = (2.0 * r() - 1.0).round() + 0.5 * r();
                            e.push((i, v));
                        }
                    }
                    let b = e.iter().map(|&(i, v)| v * x0[i]).sum();
                    if k < n {
                        let w = r() + 0.1;
                        e.iter().for_each(|&(i, v)| c[i] += w * v);
                    }
                    rows.push((e, b));
                }
                for _ in 0..n {
                    let e: Vec<(usize, f64)> = (0..n).map(|i| (i, 2.0 * r() - 1.0)).collect();
                    let b = e.iter().map(|&(i, v)| v * x0[i]).sum::<f64>() + r();
                    rows.push((e, b));
                }
            }
        }
        if kind == Kind::Redundant {
            let base = rows.len();
            for k in 0..base {
                let f = 10f64.powf(6.0 * r() - 3.0);
                let (e, b) = rows[k].clone();
                rows.push((e.iter().map(|&(i, v)| (i, v * f)).collect(), b * f));
                let (e2, b2) = rows[(k + 1) % base].clone();
                let mut sum = vec![0.0; n];
                e.iter().chain(&e2).for_each(|&(i, v)| sum[i] += v);
                rows.push((sum.into_iter().enumerate().collect(), b + b2));
            }
        }
        if kind == Kind::Infeasible {
            let e: Vec<(usize, f64)> = (0..n).map(|i| (i, 1.0 + r())).collect();
            let beta = r();
            rows.push((e.clone(), beta));
            rows.push((e.iter().map(|&(i, v)| (i, -v)).collect(), -beta - 0.5));
        }
        Lp { c, lo, hi, rows }
    }

    /// The same LP with row r multiplied by `row[r]` and variable x_j = `col[j]` z_j.
    fn scaled(&self, row: &[f64], col: &[f64]) -> Lp {
        Lp {
            c: self.c.iter().zip(col).map(|(c, d)| c * d).collect(),
            lo: self.lo.iter().zip(col).map(|(l, d)| l / d).collect(),
            hi: self.hi.iter().zip(col).map(|(h, d)| h / d).collect(),
            rows: self
                .rows
                .iter()
                .zip(row)
                .map(|((e, b), f)| (e.iter().map(|&(i, v)| (i, v * f * col[i])).collect(), b * f))
                .collect(),
        }
    }

    fn lp_rows(&self) -> Rows {
        let mut rows = Rows::new();
        for (e, b) in &self.rows {
            rows.push(e.iter().copied(), *b);
        }
        rows
    }

    fn objective(&self, x: &[f64]) -> f64 {
        self.c.iter().zip(x).map(|(c, x)| c * x).sum()
    }

    /// The largest violation of a row or bound, relative to the row's terms.
    fn violation(&self, x: &[f64]) -> f64 {
        let mut worst = 0.0f64;
        for (e, b) in &self.rows {
            let terms: Vec<f64> = e.iter().map(|&(i, v)| v * x[i]).collect();
            let mag = b.abs() + terms.iter().map(|t| t.abs()).sum::<f64>() + 1e-300;
            worst = worst.max((terms.iter().sum::<f64>() - b) / mag);
        }
        for ((&xi, lo), hi) in x.iter().zip(&self.lo).zip(&self.hi) {
            let mag = 1.0 + lo.abs().max(hi.abs());
            worst = worst.max((xi - hi) / mag).max((lo - xi) / mag);
        }
        worst
    }
}

fn ours(lp: &Lp, warm: Option<&[lp::Con]>, max_pivots: usize) -> Outcome {
    let rows = lp.lp_rows();
    lp::solve(
        &Problem {
            c: &lp.c,
            lo: &lp.lo,
            hi: &lp.hi,
            rows: &rows,
        },
        warm,
        max_pivots,
    )
}

fn reference(lp: &Lp) -> ReferenceOutcome {
    let rows = lp.lp_rows();
    solve_reference(&Problem {
        c: &lp.c,
        lo: &lp.lo,
        hi: &lp.hi,
        rows: &rows,
    })
}

/// Scales: rows by 10^(spread·(u − ½)) (a spread of 10^spread), columns by up to 10^±2.
fn scales(lp: &Lp, spread_decades: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut st = seed ^ 0x5555;
    let row = (0..lp.rows.len())
        .map(|_| 10f64.powf(spread_decades * (unit(&mut st) - 0.5)))
        .collect();
    let col = (0..lp.c.len())
        .map(|_| 10f64.powf(4.0 * (unit(&mut st) - 0.5)))
        .collect();
    (row, col)
}

/// Checks the solver on `scaled` against the reference's optimum `f_ref` of the plain LP.
fn check(plain: &Lp, scaled: &Lp, col: &[f64], out: &Outcome, f_ref: f64) -> Result<(), String> {
    match out {
        Outcome::Optimal { x, .. } => {
            let x_plain: Vec<f64> = x.iter().zip(col).map(|(z, d)| z * d).collect();
            let f = scaled.objective(x);
            if (f - f_ref).abs() > 1e-6 * (1.0 + f_ref.abs()) {
                return Err(format!("objective {f}, reference {f_ref}"));
            }
            let v = plain.violation(&x_plain);
            if v > 1e-7 {
                return Err(format!("infeasible by {v} (relative)"));
            }
            Ok(())
        }
        Outcome::Infeasible => Err("declared infeasible; the reference solves it".into()),
        Outcome::Failed => Err("gave up".into()),
    }
}

/// The largest row-scale spread tried, decades: 12, or `LP_SPREAD` (a probe).
fn max_spread() -> f64 {
    std::env::var("LP_SPREAD")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12.0)
}

fn kind_of(k: u8) -> Kind {
    [
        Kind::Banded,
        Kind::Degenerate,
        Kind::Redundant,
        Kind::Infeasible,
    ][k as usize % 4]
}

proptest! {
    // `LP_CASES` runs more (a probe); 256 each by default.
    #![proptest_config(ProptestConfig {
        cases: std::env::var("LP_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256),
        ..ProptestConfig::default()
    })]

    /// Row scales spread up to 10¹² and column scales up to 10⁴ change nothing: the optimum is
    /// the reference's on the unscaled LP, feasible, and an infeasible LP is never optimal.
    #[test]
    fn badly_scaled_lps_match_the_reference(
        seed in any::<u64>(),
        n in 2usize..=12,
        kind in 0u8..4,
        spread in 0.0..=max_spread(),
    ) {
        let plain = Lp::generate(kind_of(kind), n, seed);
        let (row, col) = scales(&plain, spread, seed);
        let scaled = plain.scaled(&row, &col);
        let out = ours(&scaled, None, 50 * n + 200);
        match reference(&plain) {
            ReferenceOutcome::Optimal(xr) => {
                let f_ref = plain.objective(&xr);
                check(&plain, &scaled, &col, &out, f_ref).map_err(TestCaseError::fail)?;
                // Warm-started from its own optimal set, the optimum needs no pivot.
                if let Outcome::Optimal { active, .. } = &out {
                    let again = ours(&scaled, Some(active), 50 * n + 200);
                    prop_assert!(
                        matches!(again, Outcome::Optimal { pivots: 0, warm: true, .. }),
                        "{again:?}"
                    );
                }
            }
            ReferenceOutcome::Infeasible => {
                prop_assert!(!matches!(out, Outcome::Optimal { .. }), "optimal: {out:?}");
            }
            ReferenceOutcome::Failed => {}
        }
    }

    /// Under a pivot limit the solver gives up (`Failed`) or is right; it never calls a
    /// feasible LP infeasible.
    #[test]
    fn a_pivot_limit_gives_up_rather_than_misleads(
        seed in any::<u64>(),
        n in 2usize..=12,
        kind in 0u8..3,
        spread in 0.0..=max_spread(),
        limit in 0usize..12,
    ) {
        let plain = Lp::generate(kind_of(kind), n, seed);
        let (row, col) = scales(&plain, spread, seed);
        let scaled = plain.scaled(&row, &col);
        if let ReferenceOutcome::Optimal(xr) = reference(&plain) {
            let out = ours(&scaled, None, limit);
            if !matches!(out, Outcome::Failed) {
                check(&plain, &scaled, &col, &out, plain.objective(&xr))
                    .map_err(TestCaseError::fail)?;
            }
        }
    }
}

/// Large LPs (12 variables, 48–100 rows) from a cold start take many pivots, so that the
/// working set is refactored (every 24 pivots) and its updates checked against the
/// reference; warm starts from the optimum of a perturbed problem are right too.
#[test]
fn refactorizations_and_warm_starts_match_the_reference() {
    let mut most = 0;
    for seed in 0..60u64 {
        let plain = Lp::generate(kind_of(seed as u8 % 3), 12, seed);
        let ReferenceOutcome::Optimal(xr) = reference(&plain) else {
            continue;
        };
        let out = ours(&plain, None, 1000);
        let ones = vec![1.0; 12];
        check(&plain, &plain, &ones, &out, plain.objective(&xr)).unwrap();
        let Outcome::Optimal { pivots, active, .. } = out else {
            unreachable!()
        };
        most = most.max(pivots);
        // The right-hand sides moved: the old optimal set is a dual feasible warm start.
        let mut moved = plain.clone();
        let mut st = seed;
        moved
            .rows
            .iter_mut()
            .for_each(|r| r.1 += 0.05 * unit(&mut st));
        if let ReferenceOutcome::Optimal(xm) = reference(&moved) {
            let warm = ours(&moved, Some(&active), 1000);
            check(&moved, &moved, &ones, &warm, moved.objective(&xm)).unwrap();
        }
    }
    assert!(
        most > 24,
        "no LP needed a refactorization ({most} pivots at most)"
    );
}
