//! A dense dual active-set LP solver (the dual simplex in inequality form) for the SLP's window
//! problems: `max c·x  s.t.  lo ≤ x ≤ hi,  A x ≤ b`, with few variables (a window's control
//! points and one slack, ≈ 22) and many sparse rows (≈ 2 600 candidate constraints, of which at
//! most n are active at a vertex).
//!
//! # Why not only clarabel
//!
//! clarabel, an interior-point solver, takes ≈ 2 ms for one window's LP even with only the rows
//! that can bind, and it cannot be warm-started; a window's SLP solves several LPs that differ
//! little. This solver keeps a *working set* W of n constraints whose normals form a
//! nonsingular matrix M, with the vertex `x = M⁻¹ h` and the duals `λ = M⁻ᵀ c ≥ 0` (W is
//! optimal for the LP restricted to W). Each pivot adds the most violated constraint (by
//! distance to its hyperplane) and drops the one the dual ratio test names, so the objective
//! falls monotonically to the optimum of the full problem. Every row given is priced at every
//! pivot (the SLP gives only the rows that can bind and adds the violated ones after, see
//! `slp`). The inverse of W's matrix is kept explicitly: inverted
//! (Gauss–Jordan with partial pivoting) at the start and every 24 pivots, and updated by
//! Sherman–Morrison in O(n²) at the pivots between, where the vertex and the duals follow by
//! rank-one updates in O(n).
//!
//! A start is a working set: the caller's (the previous SLP iteration's optimal set), used
//! when it is nonsingular and dual feasible (as it is when it is n distinct constraints,
//! else as `crash` completes it), or the box vertex (each variable at the bound its
//! objective coefficient points to), which always is, since the bounds are finite. The result
//! reports the pivots and how it started. clarabel stays the reference ([`super::LpSolver`]):
//! when this solver fails (pivot limit, singular working set) the caller solves the same LP
//! with clarabel, and the tests compare the two on random and on real window problems.

/// Sparse rows `a_r · x ≤ b_r` in compressed-row form.
#[derive(Debug, Clone, Default)]
pub struct Rows {
    ptr: Vec<usize>,
    idx: Vec<u32>,
    val: Vec<f64>,
    b: Vec<f64>,
    norm: Vec<f64>,
}

impl Rows {
    pub fn new() -> Rows {
        Rows {
            ptr: vec![0],
            ..Default::default()
        }
    }

    /// Removes every row, keeping the allocations.
    pub fn clear(&mut self) {
        self.ptr.truncate(1);
        self.idx.clear();
        self.val.clear();
        self.b.clear();
        self.norm.clear();
    }

    /// Appends the row `Σ coef_i x_{var_i} ≤ b`; each variable at most once.
    pub fn push(&mut self, entries: impl IntoIterator<Item = (usize, f64)>, b: f64) {
        let mut nn = 0.0;
        for (i, v) in entries {
            if v != 0.0 {
                self.idx.push(i as u32);
                self.val.push(v);
                nn += v * v;
            }
        }
        self.ptr.push(self.idx.len());
        self.b.push(b);
        self.norm.push(nn.sqrt());
    }

    pub fn len(&self) -> usize {
        self.b.len()
    }

    pub fn is_empty(&self) -> bool {
        self.b.is_empty()
    }

    /// Row `r`'s entries and right-hand side.
    #[inline]
    pub fn row(&self, r: usize) -> (&[u32], &[f64], f64) {
        let (a, z) = (self.ptr[r], self.ptr[r + 1]);
        (&self.idx[a..z], &self.val[a..z], self.b[r])
    }

    /// a_r · x.
    #[inline]
    pub fn dot(&self, r: usize, x: &[f64]) -> f64 {
        let (idx, val, _) = self.row(r);
        idx.iter().zip(val).map(|(&i, &v)| v * x[i as usize]).sum()
    }
}

/// One constraint of the working set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Con {
    /// x_i ≥ lo_i.
    Lower(usize),
    /// x_i ≤ hi_i.
    Upper(usize),
    /// Row r of A.
    Row(usize),
}

/// `max c·x` s.t. `lo ≤ x ≤ hi`, `rows`.
pub struct Problem<'a> {
    pub c: &'a [f64],
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    pub rows: &'a Rows,
}

/// How a solve ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Optimal {
        x: Vec<f64>,
        /// The optimal working set, a warm start for a similar problem.
        active: Vec<Con>,
        pivots: usize,
        /// Whether the caller's working set was used as the start.
        warm: bool,
    },
    /// A violated row that no working-set change can satisfy: the LP has no feasible point.
    Infeasible,
    /// The pivot limit or a singular working set; solve with the reference instead.
    Failed,
}

/// Violations up to this (in the rows' own units; the SLP's rows are ratios to their limits)
/// count as satisfied.
const FEAS_TOL: f64 = 1e-9;

/// The inverse of the working set's matrix M (rows = constraint normals), row-major.
struct Inv {
    n: usize,
    m: Vec<f64>,
}

impl Inv {
    /// Inverts `a` (row-major n×n) by Gauss–Jordan with partial pivoting; `None` when a pivot
    /// is below `1e-12` of the largest entry.
    fn new(mut a: Vec<f64>, n: usize) -> Option<Inv> {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if !(scale > 0.0 && scale.is_finite()) {
            return None;
        }
        let mut inv = vec![0.0; n * n];
        for i in 0..n {
            inv[i * n + i] = 1.0;
        }
        for k in 0..n {
            let (p, pv) = (k..n)
                .map(|i| (i, a[i * n + k].abs()))
                .fold((k, -1.0), |b, c| if c.1 > b.1 { c } else { b });
            if pv <= 1e-12 * scale {
                return None;
            }
            if p != k {
                for j in 0..n {
                    a.swap(k * n + j, p * n + j);
                    inv.swap(k * n + j, p * n + j);
                }
            }
            let d = 1.0 / a[k * n + k];
            for j in 0..n {
                a[k * n + j] *= d;
                inv[k * n + j] *= d;
            }
            for i in 0..n {
                let f = a[i * n + k];
                if i == k || f == 0.0 {
                    continue;
                }
                for j in 0..n {
                    a[i * n + j] -= f * a[k * n + j];
                    inv[i * n + j] -= f * inv[k * n + j];
                }
            }
        }
        Some(Inv { n, m: inv })
    }

    /// M⁻¹ h, into `out`.
    fn solve(&self, h: &[f64], out: &mut [f64]) {
        let n = self.n;
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.m[i * n..(i + 1) * n]
                .iter()
                .zip(h)
                .map(|(m, hj)| m * hj)
                .sum();
        }
    }

    /// M⁻ᵀ c, into `out`.
    fn solve_t(&self, c: &[f64], out: &mut [f64]) {
        let n = self.n;
        out.iter_mut().for_each(|o| *o = 0.0);
        for (i, &ci) in c.iter().enumerate() {
            if ci != 0.0 {
                let row = &self.m[i * n..(i + 1) * n];
                out.iter_mut().zip(row).for_each(|(o, m)| *o += m * ci);
            }
        }
    }

    /// The inverse after row `k` of M becomes the normal `a`, given `u = M⁻ᵀ a` (u_k ≠ 0):
    /// M' = M + e_k (a − m_k)ᵀ, so M'⁻¹ = M⁻¹ − M⁻¹e_k (u − e_k)ᵀ / u_k (Sherman–Morrison).
    /// `w` is scratch of length n.
    fn replace(&mut self, k: usize, u: &[f64], w: &mut [f64]) {
        let n = self.n;
        w.copy_from_slice(u);
        w[k] -= 1.0;
        for i in 0..n {
            let ci = self.m[i * n + k] / u[k];
            if ci != 0.0 {
                let row = &mut self.m[i * n..(i + 1) * n];
                row.iter_mut()
                    .zip(w.iter())
                    .for_each(|(m, wj)| *m -= ci * wj);
            }
        }
    }
}

/// Pivots between fresh inversions of the working set (the updates gather rounding).
const REFACTOR_PIVOTS: usize = 24;

/// The constraint's normal as a dense n-vector (into `out`) and its right-hand side.
fn normal(p: &Problem, con: Con, out: &mut [f64]) -> f64 {
    out.iter_mut().for_each(|v| *v = 0.0);
    match con {
        Con::Lower(i) => {
            out[i] = -1.0;
            -p.lo[i]
        }
        Con::Upper(i) => {
            out[i] = 1.0;
            p.hi[i]
        }
        Con::Row(r) => {
            let (idx, val, b) = p.rows.row(r);
            for (&i, &v) in idx.iter().zip(val) {
                out[i as usize] += v;
            }
            b
        }
    }
}

/// Inverts the working set's matrix: (M⁻¹, h).
fn factor(p: &Problem, w: &[Con]) -> Option<(Inv, Vec<f64>)> {
    let n = p.c.len();
    let mut m = vec![0.0; n * n];
    let mut h = vec![0.0; n];
    for (k, &con) in w.iter().enumerate() {
        h[k] = normal(p, con, &mut m[k * n..(k + 1) * n]);
    }
    Inv::new(m, n).map(|inv| (inv, h))
}

/// The box vertex: each variable at the bound its objective coefficient points to.
fn box_start(p: &Problem) -> Vec<Con> {
    p.c.iter()
        .enumerate()
        .map(|(i, &c)| {
            if c >= 0.0 {
                Con::Upper(i)
            } else {
                Con::Lower(i)
            }
        })
        .collect()
}

/// A working set from a list of preferred constraints: the first of them (in order) whose
/// normals are linearly independent, completed by the box vertex's bounds. `None` when even
/// that does not give n (a normal is not finite).
fn crash(p: &Problem, preferred: &[Con]) -> Option<Vec<Con>> {
    let n = p.c.len();
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(n);
    let mut out = Vec::with_capacity(n);
    let mut v = vec![0.0; n];
    for &con in preferred.iter().chain(box_start(p).iter()) {
        if out.len() == n {
            break;
        }
        let valid = match con {
            Con::Lower(i) | Con::Upper(i) => i < n,
            Con::Row(r) => r < p.rows.len(),
        };
        if !valid || out.contains(&con) {
            continue;
        }
        normal(p, con, &mut v);
        let norm0 = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(norm0.is_finite() && norm0 > 0.0) {
            continue;
        }
        // Modified Gram–Schmidt against the accepted normals.
        for q in &basis {
            let d: f64 = q.iter().zip(&v).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(q).for_each(|(a, b)| *a -= d * b);
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm > 1e-3 * norm0 {
            basis.push(v.iter().map(|a| a / norm).collect());
            out.push(con);
        }
    }
    (out.len() == n).then_some(out)
}

/// Solves the LP with at most `max_pivots` pivots. `warm` lists constraints likely active at
/// the optimum, in order of preference (the previous SLP iteration's working set); the start
/// is the working set `crash` makes of them when it is dual feasible, else the box vertex.
pub fn solve(p: &Problem, warm: Option<&[Con]>, max_pivots: usize) -> Outcome {
    let n = p.c.len();
    debug_assert!(p.lo.len() == n && p.hi.len() == n);
    if n == 0
        || p.lo
            .iter()
            .zip(p.hi)
            .any(|(l, h)| l.partial_cmp(h).is_none_or(|o| o.is_gt()))
    {
        return Outcome::Failed;
    }
    let c_scale = p.c.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    let dual_tol = 1e-9 * c_scale;
    let usable = |w: &[Con]| {
        if w.len() != n {
            return None;
        }
        let (inv, h) = factor(p, w)?;
        let mut lambda = vec![0.0; n];
        inv.solve_t(p.c, &mut lambda);
        lambda
            .iter()
            .all(|&l| l >= -dual_tol)
            .then_some((inv, h, lambda))
    };
    // A warm list that is already a working set (n distinct valid constraints) is tried as
    // it is before `crash` sorts out a dependent or short one.
    let as_is = |w: &[Con]| {
        let valid = w.len() == n
            && w.iter().enumerate().all(|(k, c)| {
                (match *c {
                    Con::Lower(i) | Con::Upper(i) => i < n,
                    Con::Row(r) => r < p.rows.len(),
                }) && !w[..k].contains(c)
            });
        valid.then(|| usable(w).map(|s| (w.to_vec(), s))).flatten()
    };
    let (mut w, warm_used, mut state) = match warm
        .and_then(|w| as_is(w).or_else(|| crash(p, w).and_then(|w| usable(&w).map(|s| (w, s)))))
    {
        Some((w, s)) => (w, true, s),
        None => {
            let w = box_start(p);
            let Some(s) = usable(&w) else {
                return Outcome::Failed;
            };
            (w, false, s)
        }
    };
    let mut in_w_row = vec![false; p.rows.len()];
    let mut bound_in_w = vec![None; n];
    for &con in &w {
        match con {
            Con::Row(r) => in_w_row[r] = true,
            Con::Lower(i) | Con::Upper(i) => bound_in_w[i] = Some(con),
        }
    }
    let mut a_enter = vec![0.0; n];
    let (mut x, mut u, mut scratch) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let violation = |r: usize, x: &[f64]| {
        let v = p.rows.dot(r, x) - p.rows.b[r];
        (v > FEAS_TOL * (1.0 + p.rows.b[r].abs())).then_some(v)
    };
    state.0.solve(&state.1, &mut x);
    for pivots in 0..=max_pivots {
        let (inv, _, lambda) = &state;
        // The most violated constraint, by distance to its hyperplane.
        let mut enter: Option<(Con, f64)> = None;
        let better = |con: Con, score: f64, enter: &mut Option<(Con, f64)>| {
            if enter.is_none_or(|e| score > e.1) {
                *enter = Some((con, score));
            }
        };
        for i in 0..n {
            let tol = FEAS_TOL * (1.0 + p.hi[i].abs().max(p.lo[i].abs()));
            if x[i] > p.hi[i] + tol && bound_in_w[i] != Some(Con::Upper(i)) {
                better(Con::Upper(i), x[i] - p.hi[i], &mut enter);
            }
            if x[i] < p.lo[i] - tol && bound_in_w[i] != Some(Con::Lower(i)) {
                better(Con::Lower(i), p.lo[i] - x[i], &mut enter);
            }
        }
        for (r, _) in in_w_row.iter().enumerate().filter(|(_, w)| !**w) {
            if let Some(v) = violation(r, &x) {
                let nn = p.rows.norm[r];
                if nn > 0.0 {
                    better(Con::Row(r), v / nn, &mut enter);
                } else {
                    // 0 ≤ b < 0: nothing can satisfy it.
                    return Outcome::Infeasible;
                }
            }
        }
        let Some((con, _)) = enter else {
            if x.iter().any(|v| !v.is_finite()) {
                return Outcome::Failed;
            }
            return Outcome::Optimal {
                x,
                active: w,
                pivots,
                warm: warm_used,
            };
        };
        if pivots == max_pivots {
            break;
        }
        // Dual ratio test: the entering normal a = Mᵀ u; the duals move as λ − t u.
        normal(p, con, &mut a_enter);
        inv.solve_t(&a_enter, &mut u);
        let u_scale = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let piv_tol = 1e-9 * u_scale;
        let mut leave: Option<(usize, f64, f64)> = None;
        for k in 0..n {
            if u[k] > piv_tol {
                let t = lambda[k].max(0.0) / u[k];
                let take = match leave {
                    None => true,
                    Some((_, bt, bu)) => {
                        t < bt - 1e-12 * (1.0 + bt) || (t <= bt + 1e-12 * (1.0 + bt) && u[k] > bu)
                    }
                };
                if take {
                    leave = Some((k, t, u[k]));
                }
            }
        }
        let Some((k, _, _)) = leave else {
            return Outcome::Infeasible;
        };
        let entering_excess = a_enter.iter().zip(&x).map(|(a, xi)| a * xi).sum::<f64>();
        match w[k] {
            Con::Row(r) => in_w_row[r] = false,
            Con::Lower(i) | Con::Upper(i) => bound_in_w[i] = None,
        }
        match con {
            Con::Row(r) => in_w_row[r] = true,
            Con::Lower(i) | Con::Upper(i) => bound_in_w[i] = Some(con),
        }
        w[k] = con;
        let (inv, h, lambda) = &mut state;
        if (pivots + 1) % REFACTOR_PIVOTS == 0 {
            let Some((fresh, fresh_h)) = factor(p, &w) else {
                return Outcome::Failed;
            };
            *inv = fresh;
            *h = fresh_h;
            inv.solve(h, &mut x);
            inv.solve_t(p.c, lambda);
        } else {
            // Rank-one updates between refactorizations: with col = M⁻¹e_k (before the
            // change), x' = x + col (b − a·x) / u_k; the duals λ'_k = λ_k / u_k = t and
            // λ'_i = λ_i − t u_i.
            let b = normal(p, con, &mut a_enter);
            let f = (b - entering_excess) / u[k];
            for (i, xi) in x.iter_mut().enumerate() {
                *xi += f * inv.m[i * n + k];
            }
            inv.replace(k, &u, &mut scratch);
            h[k] = b;
            let t = lambda[k] / u[k];
            lambda.iter_mut().zip(&u).for_each(|(l, ui)| *l -= t * ui);
            lambda[k] = t;
        }
    }
    Outcome::Failed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lp(c: &[f64], lo: &[f64], hi: &[f64], rows: &Rows) -> Outcome {
        solve(&Problem { c, lo, hi, rows }, None, 1000)
    }

    #[test]
    fn two_variables_at_the_expected_vertex() {
        // max x + y  s.t.  x + 2y ≤ 4,  3x + y ≤ 6,  0 ≤ x, y ≤ 10  →  (1.6, 1.2).
        let mut rows = Rows::new();
        rows.push([(0, 1.0), (1, 2.0)], 4.0);
        rows.push([(0, 3.0), (1, 1.0)], 6.0);
        let Outcome::Optimal { x, active, .. } = lp(&[1.0, 1.0], &[0.0, 0.0], &[10.0, 10.0], &rows)
        else {
            panic!("not solved")
        };
        assert!(
            (x[0] - 1.6).abs() < 1e-12 && (x[1] - 1.2).abs() < 1e-12,
            "{x:?}"
        );
        // The same problem from its own optimal set takes no pivot.
        let out = solve(
            &Problem {
                c: &[1.0, 1.0],
                lo: &[0.0, 0.0],
                hi: &[10.0, 10.0],
                rows: &rows,
            },
            Some(&active),
            1000,
        );
        assert!(
            matches!(
                out,
                Outcome::Optimal {
                    pivots: 0,
                    warm: true,
                    ..
                }
            ),
            "{out:?}"
        );
    }

    #[test]
    fn infeasible_rows_are_reported() {
        // x ≤ −1 and −x ≤ −1 (x ≥ 1).
        let mut rows = Rows::new();
        rows.push([(0, 1.0)], -1.0);
        rows.push([(0, -1.0)], -1.0);
        assert_eq!(lp(&[1.0], &[-5.0], &[5.0], &rows), Outcome::Infeasible);
    }

    #[test]
    fn a_bad_warm_start_falls_back_to_the_box() {
        let mut rows = Rows::new();
        rows.push([(0, 1.0), (1, 1.0)], 1.0);
        // Lower bounds for a maximization are dual infeasible.
        let out = solve(
            &Problem {
                c: &[1.0, 2.0],
                lo: &[0.0, 0.0],
                hi: &[5.0, 5.0],
                rows: &rows,
            },
            Some(&[Con::Lower(0), Con::Lower(1)]),
            100,
        );
        let Outcome::Optimal { x, warm, .. } = out else {
            panic!("{out:?}")
        };
        assert!(!warm);
        assert!((x[0]).abs() < 1e-12 && (x[1] - 1.0).abs() < 1e-12, "{x:?}");
    }
}
