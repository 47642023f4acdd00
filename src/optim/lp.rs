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
//! (Gauss–Jordan with partial pivoting, each step over the rows with a nonzero in the pivot
//! column and, in each, over the span of the pivot row's nonzeros; no buffer of n² zeros is
//! allocated, the caller's [`Factorizations`] lending reused ones) at the start and every 24
//! pivots, and updated by Sherman–Morrison in O(n²) at the pivots between,
//! where the vertex and the duals follow by rank-one updates in O(n). A caller solving a
//! sequence of LPs may keep the last fresh inversions ([`Factorizations`], keyed by the
//! matrix to the bit): the SLP's next row-generation round starts from the working set whose
//! inversion confirmed the last round's optimum.
//!
//! A start is a working set: the caller's (the previous SLP iteration's optimal set), used
//! when it is nonsingular and dual feasible (as it is when it is n distinct constraints,
//! else as `crash` completes it), or the box vertex (each variable at the bound its
//! objective coefficient points to), which always is, since the bounds are finite. The result
//! reports the pivots and how it started. clarabel stays the reference ([`super::LpSolver`]):
//! when this solver fails (pivot limit, singular working set) or finds the LP infeasible, the
//! caller solves the same LP with clarabel, and the tests compare the two on random and on
//! real window problems.
//!
//! # Numerics
//!
//! - **Scaling.** A problem with a row or column whose largest entry is outside 2⁻¹⁰–2²⁰
//!   is equilibrated first: power-of-two column scales D from the geometric mean of each
//!   column's entries, then row scales R bringing each row's largest entry to about 1, two
//!   sweeps; the solve runs on `max (Dc)·y, lo/D ≤ y ≤ hi/D, (R A D) y ≤ R b` and returns
//!   `x = D y`. Powers of two make the scaled problem exactly the given one.
//! - **Relative tolerances.** A row counts as violated when `a·x − b` exceeds 10⁻⁹ of
//!   `1 + |b|` in the units solved, where every row's largest entry is within 2⁻¹⁰–2²⁰ (or
//!   about 1, equilibrated), so scaling a row scales its tolerance; the duals' tolerance is
//!   relative to the largest objective coefficient, the ratio test's to the largest `u_k`.
//! - **Anti-cycling.** After 12 consecutive degenerate pivots (the leaving dual is zero) the
//!   entering constraint is the first violated one in index order and ties of the ratio test
//!   go to the first in index order (Bland's rule, which cannot cycle), until a pivot moves
//!   the duals again.
//! - **Confirmed exits.** `Optimal` is returned only from a fresh factorization of the final
//!   working set on which the vertex is feasible and every dual non-negative (else pivoting
//!   goes on, or `Failed`); `Infeasible` only when, on a fresh factorization, the violated
//!   constraint's `u = M⁻ᵀ a` has no positive entry: then `a = Mᵀ u` with `u ≤ 0` proves
//!   `a·x ≥ a·x_W > b` for every feasible x (a Farkas certificate).

use std::ops::Range;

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

/// The pivot row of elimination step k: the first row i ≥ k with the largest |a_ik|, given the
/// column's nonzeros `in_column` (row, entry) ascending; `None` when that is below 10⁻¹² of
/// `scale`. (As the dense search, which starts from row k whatever its entry, and where a
/// NaN is never the largest.)
fn pivot(a: &[f64], n: usize, k: usize, in_column: &[(usize, f64)], scale: f64) -> Option<usize> {
    let (mut p, mut pv) = (k, a[k * n + k].abs());
    if pv.is_nan() {
        // The dense search's first candidate is then the next row, zero or not.
        (p, pv) = (k + 1, a.get((k + 1) * n + k).map_or(-1.0, |v| v.abs()));
        if pv.is_nan() {
            pv = -1.0;
        }
        for i in k + 2..n {
            let v = a[i * n + k].abs();
            if v > pv {
                (p, pv) = (i, v);
            }
        }
    } else {
        for &(i, v) in in_column {
            if i > k && v.abs() > pv {
                (p, pv) = (i, v.abs());
            }
        }
    }
    (pv > 1e-12 * scale && p < n).then_some(p)
}

/// The columns from the first to the last nonzero entry of `row` (empty when there is none).
#[cfg(test)]
fn nonzero_span(row: &[f64]) -> Range<usize> {
    match row.iter().position(|&v| v != 0.0) {
        Some(first) => first..row.iter().rposition(|&v| v != 0.0).map_or(first, |l| l) + 1,
        None => 0..0,
    }
}

/// The least span covering both.
fn union(a: &Range<usize>, b: &Range<usize>) -> Range<usize> {
    if b.is_empty() {
        a.clone()
    } else if a.is_empty() {
        b.clone()
    } else {
        a.start.min(b.start)..a.end.max(b.end)
    }
}

/// Scales the nonzero entries of `row` within `span` by `d`; the span from the first to the
/// last of them (empty when there is none).
fn normalize(row: &mut [f64], span: Range<usize>, d: f64) -> Range<usize> {
    let mut out = 0..0;
    for j in span {
        let v = &mut row[j];
        if *v != 0.0 {
            *v *= d;
            out = if out.is_empty() {
                j..j + 1
            } else {
                out.start..j + 1
            };
        }
    }
    out
}

/// `row −= f · pivot_row` over `span`.
#[inline(always)]
fn subtract(row: &mut [f64], pivot_row: &[f64], span: Range<usize>, f: f64) {
    for (x, &v) in row[span.clone()].iter_mut().zip(&pivot_row[span]) {
        *x -= f * v;
    }
}

#[inline(always)]
/// Rows i and k (i ≠ k) of a row-major matrix with rows of n entries: row i to change, row k
/// to read.
fn two_rows(m: &mut [f64], n: usize, i: usize, k: usize) -> (&mut [f64], &[f64]) {
    if i < k {
        let (head, tail) = m.split_at_mut(k * n);
        (&mut head[i * n..(i + 1) * n], &tail[..n])
    } else {
        let (head, tail) = m.split_at_mut(i * n);
        (&mut tail[..n], &head[k * n..(k + 1) * n])
    }
}

/// The inverse of the working set's matrix M (rows = constraint normals), row-major.
#[derive(Clone)]
struct Inv {
    n: usize,
    m: Vec<f64>,
}

impl Inv {
    /// Inverts `a` (row-major n×n) by Gauss–Jordan with partial pivoting; `None` when a pivot
    /// is below `1e-12` of the largest entry (see [`Inv::invert`]).
    #[cfg(test)]
    fn new(mut a: Vec<f64>, n: usize) -> Option<Inv> {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut spans: Vec<Range<usize>> = a.chunks_exact(n).map(nonzero_span).collect();
        let mut inv = Inv { n, m: Vec::new() };
        inv.invert(&mut a, scale, &mut spans).then_some(inv)
    }

    /// Makes this the inverse of `a` (row-major n×n, overwritten), by Gauss–Jordan with
    /// partial pivoting, `scale` being a's largest magnitude and `span_a` the columns from
    /// each row's first nonzero to its last (overwritten); `false` when a pivot is below
    /// `1e-12` of the scale.
    ///
    /// The working sets' matrices are sparse (bounds are unit rows, the SLP's rows band
    /// matrices): each elimination step updates only the rows with a nonzero in the pivot
    /// column, each over the span from the pivot row's first to its last nonzero (of `a`,
    /// right of the pivot: the columns left of it and its own are never read again). Every
    /// entry gets the same operations, in the same order, as in the dense elimination, but
    /// for subtractions of a multiple of an exact zero, which leave a nonzero entry as it is
    /// and a zero one zero; a zero is never negative here (the normals' zeros are +0, and a
    /// difference of equal values is +0), so the inverse is the dense one's to the bit.
    fn invert(&mut self, a: &mut [f64], scale: f64, span_a: &mut [Range<usize>]) -> bool {
        let n = self.n;
        if !(scale > 0.0 && scale.is_finite()) || a.len() != n * n {
            return false;
        }
        let inv = &mut self.m;
        inv.resize(n * n, 0.0);
        // Row by row (a reused buffer): n² zeros at once are a `rep stos`, which callgrind
        // counts a byte at a time.
        for (i, row) in inv.chunks_exact_mut(n).enumerate() {
            row.fill(0.0);
            row[i] = 1.0;
        }
        // Per row, a span of columns outside which its entries are zero (of `a`, right of
        // the pivot; a row's changes are multiples of the pivot rows' spans), and the rows
        // with a nonzero in the pivot column, with that entry.
        if span_a.len() != n {
            return false;
        }
        let mut span_inv: Vec<Range<usize>> = (0..n).map(|i| i..i + 1).collect();
        let mut in_column = Vec::with_capacity(n);
        for k in 0..n {
            in_column.clear();
            for (i, row) in a.chunks_exact(n).enumerate() {
                if row[k] != 0.0 {
                    in_column.push((i, row[k]));
                }
            }
            let Some(p) = pivot(a, n, k, &in_column, scale) else {
                return false;
            };
            if p != k {
                for j in k..n {
                    a.swap(k * n + j, p * n + j);
                }
                for j in 0..n {
                    inv.swap(k * n + j, p * n + j);
                }
                span_a.swap(k, p);
                span_inv.swap(k, p);
                // Rows p and k swapped: the old row k is row p now.
                for e in in_column.iter_mut() {
                    if e.0 == p {
                        e.0 = k;
                    } else if e.0 == k {
                        e.0 = p;
                    }
                }
            }
            let d = 1.0 / a[k * n + k];
            let from = span_a[k].start.max(k + 1)..span_a[k].end;
            let piv_a = normalize(&mut a[k * n..(k + 1) * n], from, d);
            let piv_inv = normalize(&mut inv[k * n..(k + 1) * n], span_inv[k].clone(), d);
            for &(i, f) in &in_column {
                if i == k {
                    continue;
                }
                let (row, pivot_row) = two_rows(a, n, i, k);
                subtract(row, pivot_row, piv_a.clone(), f);
                let (row, pivot_row) = two_rows(inv, n, i, k);
                subtract(row, pivot_row, piv_inv.clone(), f);
                span_a[i] = union(&span_a[i], &piv_a);
                span_inv[i] = union(&span_inv[i], &piv_inv);
            }
        }
        true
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

/// Inverts the working set's matrix into `inv` (its buffer reused), its right-hand sides
/// into `h`; the inverse from `cache` when the matrix is one inverted there. `false` when
/// the matrix is singular.
fn factor(
    p: &Problem,
    w: &[Con],
    cache: &mut Factorizations,
    inv: &mut Inv,
    h: &mut [f64],
) -> bool {
    let n = p.c.len();
    // The matrix is built in the cache's scratch, row by row (see `Inv::invert`).
    let mut m = std::mem::take(&mut cache.matrix);
    m.resize(n * n, 0.0);
    let mut scale = 0.0f64;
    let mut spans = std::mem::take(&mut cache.spans);
    spans.clear();
    for (k, &con) in w.iter().enumerate() {
        h[k] = normal(p, con, &mut m[k * n..(k + 1) * n]);
        let (largest, span) = extent(p, con);
        scale = scale.max(largest);
        spans.push(span);
    }
    inv.n = n;
    let found = cache.find(&m).map(|cached| inv.m.clone_from(&cached.m));
    let done = found.is_some() || {
        let mut work = std::mem::take(&mut cache.work);
        work.clone_from(&m);
        let inverted = inv.invert(&mut work, scale, &mut spans);
        cache.work = work;
        if inverted {
            cache.keep(&m, inv);
        }
        inverted
    };
    cache.matrix = m;
    cache.spans = spans;
    done
}

/// The largest magnitude in the constraint's normal, and the columns from its first nonzero
/// to its last.
fn extent(p: &Problem, con: Con) -> (f64, Range<usize>) {
    match con {
        Con::Lower(i) | Con::Upper(i) => (1.0, i..i + 1),
        Con::Row(r) => {
            let (idx, val, _) = p.rows.row(r);
            let largest = val.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let first = idx.iter().min().map_or(0, |&i| i as usize);
            let last = idx.iter().max().map_or(0, |&i| i as usize + 1);
            (largest, first..last.max(first))
        }
    }
}

/// Working-set matrices [`factor`] inverted last.
const CACHED_FACTORIZATIONS: usize = 2;

/// The last few fresh factorizations, keyed by their matrix to the bit, for a caller that
/// solves a sequence of LPs with the same rows (the SLP's row-generation rounds: each round
/// starts from the last one's optimal working set, whose fresh factorization confirmed that
/// optimum, with rows added). An inverse is a function of its matrix alone, so a solve that
/// reuses one takes the same pivots to the same result, to the bit, as one that inverts
/// afresh; a solve whose first working set `crash` leaves as it was finds it too.
#[derive(Clone, Default)]
pub struct Factorizations {
    /// (matrix, its inverse), the oldest first.
    entries: Vec<(Vec<f64>, Inv)>,
    /// Scratch for the matrix being factored, its rows' spans and the elimination.
    matrix: Vec<f64>,
    spans: Vec<Range<usize>>,
    work: Vec<f64>,
    /// Inverses' buffers to reuse.
    spares: Vec<Vec<f64>>,
}

/// Inverses' buffers [`Factorizations`] keeps for reuse (a solve's state and a start tried).
const SPARE_BUFFERS: usize = 2;

impl Factorizations {
    /// An empty cache.
    pub fn new() -> Factorizations {
        Factorizations::default()
    }

    /// The inverse of `m`, when it is cached.
    fn find(&self, m: &[f64]) -> Option<&Inv> {
        let same = |key: &[f64]| {
            key.len() == m.len() && key.iter().zip(m).all(|(a, b)| a.to_bits() == b.to_bits())
        };
        self.entries.iter().rev().find(|e| same(&e.0)).map(|e| &e.1)
    }

    /// An n×n inverse's buffer, a spare one when there is one.
    fn spare(&mut self, n: usize) -> Inv {
        let m = self.spares.pop().unwrap_or_default();
        Inv { n, m }
    }

    /// Keeps an inverse's buffer for [`Factorizations::spare`].
    fn give_back(&mut self, inv: Inv) {
        if self.spares.len() < SPARE_BUFFERS {
            self.spares.push(inv.m);
        }
    }

    /// Keeps `m` and its inverse, dropping the oldest beyond [`CACHED_FACTORIZATIONS`]
    /// (whose buffers take the new one).
    fn keep(&mut self, m: &[f64], inv: &Inv) {
        if self.entries.len() < CACHED_FACTORIZATIONS {
            self.entries.push((m.to_vec(), inv.clone()));
            return;
        }
        let mut oldest = self.entries.remove(0);
        oldest.0.clear();
        oldest.0.extend_from_slice(m);
        oldest.1.clone_from(inv);
        self.entries.push(oldest);
    }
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

/// The range of binary exponents of every row's and column's largest entry within which the
/// problem is solved as given (the SLP's rows, ratios to their limits, span 2⁰–2¹⁶): the
/// absolute feasibility tolerance is then relative to each row within that factor. Outside
/// it the problem is equilibrated first.
const NATURAL_EXP: std::ops::RangeInclusive<i32> = -10..=20;

/// Consecutive degenerate pivots (the duals do not move) after which the pivots follow
/// Bland's rule (least index enters and leaves), which cannot cycle, until one moves again.
const DEGENERATE_RUN: usize = 12;

/// Power-of-two row and column scales that bring every row's and column's largest entry near
/// 1 (geometric-mean equilibration, two sweeps), or `None` when every such entry is within
/// [`NATURAL_EXP`] as it is. Powers of two scale without rounding, so the scaled problem is exactly
/// the given one.
fn equilibrate(p: &Problem) -> Option<(Vec<f64>, Vec<f64>)> {
    let n = p.c.len();
    let m = p.rows.len();
    let exp2 = |v: f64| v.abs().log2().round().clamp(-1000.0, 1000.0) as i32;
    let natural = |v: f64| v == 0.0 || NATURAL_EXP.contains(&exp2(v));
    let row_max = |r: usize, col: &[f64]| {
        let (idx, val, _) = p.rows.row(r);
        idx.iter()
            .zip(val)
            .map(|(&i, &v)| (v * col[i as usize]).abs())
            .fold(0.0f64, f64::max)
    };
    let ones = vec![1.0; n];
    let rows_natural = (0..m).all(|r| natural(row_max(r, &ones)));
    let mut col_max = vec![0.0f64; n];
    for r in 0..m {
        let (idx, val, _) = p.rows.row(r);
        for (&i, &v) in idx.iter().zip(val) {
            col_max[i as usize] = col_max[i as usize].max(v.abs());
        }
    }
    let cols_natural = col_max.iter().all(|&v| natural(v));
    if rows_natural && cols_natural {
        return None;
    }
    let pow2 = |e: i32| 2f64.powi(e);
    let (mut row, mut col) = (vec![1.0; m], vec![1.0; n]);
    for _ in 0..2 {
        // Columns: the geometric mean of the largest and least entry (rows as scaled) to 1.
        let mut range = vec![(f64::INFINITY, 0.0f64); n];
        for (r, &rs) in row.iter().enumerate() {
            let (idx, val, _) = p.rows.row(r);
            for (&i, &v) in idx.iter().zip(val) {
                let a = (v * rs).abs();
                let e = &mut range[i as usize];
                *e = (e.0.min(a), e.1.max(a));
            }
        }
        for (c, (lo, hi)) in col.iter_mut().zip(range) {
            if hi > 0.0 {
                *c = pow2(-exp2((lo * hi).sqrt()));
            }
        }
        // Rows: the largest entry (columns as scaled) to about 1.
        for (r, rs) in row.iter_mut().enumerate() {
            let mx = row_max(r, &col);
            if mx > 0.0 && mx.is_finite() {
                *rs = pow2(-exp2(mx));
            }
        }
    }
    Some((row, col))
}

/// Solves the LP with at most `max_pivots` pivots. `warm` lists constraints likely active at
/// the optimum, in order of preference (the previous SLP iteration's working set); the start
/// is the working set `crash` makes of them when it is dual feasible, else the box vertex.
///
/// A problem with a row or column whose largest entry is outside 2⁻¹⁰–2²⁰ is equilibrated
/// first (exactly, by powers of two; the working set's constraints keep their identities),
/// so the feasibility tolerance is relative to each row's scale.
/// `Optimal` is returned only after a fresh factorization confirms the vertex feasible and
/// its duals non-negative; `Infeasible` only when a fresh factorization confirms that no
/// working-set change can satisfy the violated constraint (a Farkas certificate).
pub fn solve(p: &Problem, warm: Option<&[Con]>, max_pivots: usize) -> Outcome {
    solve_reusing(p, warm, max_pivots, &mut Factorizations::new())
}

/// [`solve`], reusing the factorizations of `cache` and keeping its own there (the same
/// result, to the bit, as [`solve`]'s: see [`Factorizations`]).
pub fn solve_reusing(
    p: &Problem,
    warm: Option<&[Con]>,
    max_pivots: usize,
    cache: &mut Factorizations,
) -> Outcome {
    let n = p.c.len();
    if n == 0
        || p.lo.len() != n
        || p.hi.len() != n
        || p.lo
            .iter()
            .zip(p.hi)
            .any(|(l, h)| l.partial_cmp(h).is_none_or(|o| o.is_gt()))
    {
        return Outcome::Failed;
    }
    let Some((row, col)) = equilibrate(p) else {
        return solve_scaled(p, warm, max_pivots, cache);
    };
    // x = D y: c' = D c, lo' = lo / D, hi' = hi / D, a'_r = R_r a_r D, b'_r = R_r b_r.
    let c: Vec<f64> = p.c.iter().zip(&col).map(|(c, d)| c * d).collect();
    let lo: Vec<f64> = p.lo.iter().zip(&col).map(|(l, d)| l / d).collect();
    let hi: Vec<f64> = p.hi.iter().zip(&col).map(|(h, d)| h / d).collect();
    let mut rows = Rows::new();
    for (r, &rs) in row.iter().enumerate() {
        let (idx, val, b) = p.rows.row(r);
        rows.push(
            idx.iter()
                .zip(val)
                .map(|(&i, &v)| (i as usize, v * rs * col[i as usize])),
            b * rs,
        );
    }
    let scaled = Problem {
        c: &c,
        lo: &lo,
        hi: &hi,
        rows: &rows,
    };
    match solve_scaled(&scaled, warm, max_pivots, cache) {
        Outcome::Optimal {
            x,
            active,
            pivots,
            warm,
        } => Outcome::Optimal {
            x: x.iter().zip(&col).map(|(y, d)| y * d).collect(),
            active,
            pivots,
            warm,
        },
        other => other,
    }
}

/// The solver's state: the working set, its factorization, the vertex and the duals.
struct State<'a, 'c> {
    p: &'a Problem<'a>,
    cache: &'c mut Factorizations,
    w: Vec<Con>,
    inv: Inv,
    h: Vec<f64>,
    x: Vec<f64>,
    lambda: Vec<f64>,
    in_w_row: Vec<bool>,
    bound_in_w: Vec<Option<Con>>,
    /// Pivots since the last fresh factorization.
    since_factor: usize,
    dual_tol: f64,
}

impl<'a, 'c> State<'a, 'c> {
    /// The start: the warm list as it is when it is a working set, else as `crash`
    /// completes it, else the box vertex; `None` when none is usable. Also whether the warm
    /// list was used.
    fn start(
        p: &'a Problem<'a>,
        warm: Option<&[Con]>,
        cache: &'c mut Factorizations,
    ) -> Option<(State<'a, 'c>, bool)> {
        let n = p.c.len();
        let c_scale = p.c.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
        let dual_tol = 1e-9 * c_scale;
        let valid = |c: &Con| match *c {
            Con::Lower(i) | Con::Upper(i) => i < n,
            Con::Row(r) => r < p.rows.len(),
        };
        let mut usable = |w: Vec<Con>| {
            if w.len() != n {
                return None;
            }
            let mut inv = cache.spare(n);
            let mut h = vec![0.0; n];
            let mut lambda = vec![0.0; n];
            if factor(p, &w, cache, &mut inv, &mut h) {
                inv.solve_t(p.c, &mut lambda);
                if lambda.iter().all(|&l| l >= -dual_tol) {
                    return Some((w, inv, h, lambda));
                }
            }
            cache.give_back(inv);
            None
        };
        let a_working_set = |w: &[Con]| {
            w.len() == n
                && w.iter()
                    .enumerate()
                    .all(|(k, c)| valid(c) && !w[..k].contains(c))
        };
        let from_warm = warm.and_then(|w| {
            a_working_set(w)
                .then(|| usable(w.to_vec()))
                .flatten()
                .or_else(|| crash(p, w).and_then(&mut usable))
        });
        let warm_used = from_warm.is_some();
        let (w, inv, h, lambda) = match from_warm {
            Some(start) => start,
            None => usable(box_start(p))?,
        };
        let mut in_w_row = vec![false; p.rows.len()];
        let mut bound_in_w = vec![None; n];
        for &con in &w {
            match con {
                Con::Row(r) => in_w_row[r] = true,
                Con::Lower(i) | Con::Upper(i) => bound_in_w[i] = Some(con),
            }
        }
        let mut x = vec![0.0; n];
        inv.solve(&h, &mut x);
        let state = State {
            p,
            cache,
            w,
            inv,
            h,
            x,
            lambda,
            in_w_row,
            bound_in_w,
            since_factor: 0,
            dual_tol,
        };
        Some((state, warm_used))
    }

    /// The violation of row `r` at the vertex beyond its tolerance, 10⁻⁹ of `1 + |b|` in the
    /// units of the problem solved: the rows as given when their entries are near 1 (the
    /// SLP's rows are ratios to their limits), else the equilibrated rows, whose largest
    /// entry is about 1, so the tolerance is relative to the row's own scale either way.
    /// (Relative to the row's terms alone it would be zero for a row at its limit, and
    /// rounding noise there kept the solver pivoting to its limit on the gear's windows.)
    fn row_violation(&self, r: usize) -> Option<f64> {
        let (_, _, b) = self.p.rows.row(r);
        let v = self.p.rows.dot(r, &self.x) - b;
        (v > FEAS_TOL * (1.0 + b.abs())).then_some(v)
    }

    /// A violated constraint not in the working set: the most violated (by distance to its
    /// hyperplane), or with `bland` the first in index order (bounds by variable, then rows).
    /// `Err` for a violated row with no entries (0 ≤ b < 0).
    fn entering(&self, bland: bool) -> Result<Option<Con>, ()> {
        let (p, x) = (self.p, &self.x);
        let mut enter: Option<(Con, f64)> = None;
        let mut better = |con: Con, score: f64| {
            if enter.is_none_or(|e| !bland && score > e.1) {
                enter = Some((con, score));
            }
        };
        for (i, &xi) in x.iter().enumerate() {
            let tol = FEAS_TOL * (1.0 + p.hi[i].abs().max(p.lo[i].abs()));
            if xi > p.hi[i] + tol && self.bound_in_w[i] != Some(Con::Upper(i)) {
                better(Con::Upper(i), xi - p.hi[i]);
            }
            if xi < p.lo[i] - tol && self.bound_in_w[i] != Some(Con::Lower(i)) {
                better(Con::Lower(i), p.lo[i] - xi);
            }
        }
        for r in 0..p.rows.len() {
            if self.in_w_row[r] {
                continue;
            }
            if let Some(v) = self.row_violation(r) {
                let nn = p.rows.norm[r];
                if nn == 0.0 {
                    return Err(());
                }
                better(Con::Row(r), v / nn);
            }
        }
        Ok(enter.map(|e| e.0))
    }

    /// Inverts the working set afresh and recomputes the vertex and the duals.
    fn refactor(&mut self) -> bool {
        if !factor(self.p, &self.w, self.cache, &mut self.inv, &mut self.h) {
            return false;
        }
        self.inv.solve(&self.h, &mut self.x);
        self.inv.solve_t(self.p.c, &mut self.lambda);
        self.since_factor = 0;
        true
    }

    /// The dual ratio test for the entering normal's `u = M⁻ᵀ a`: the position leaving and the
    /// dual step, `None` when no u_k is positive (the LP is infeasible). Ties go to the larger
    /// u_k, or with `bland` to the constraint first in index order.
    fn leaving(&self, u: &[f64], bland: bool) -> Option<(usize, f64)> {
        let u_scale = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let piv_tol = 1e-9 * u_scale;
        let order = |c: Con| match c {
            Con::Lower(i) => (0, 2 * i),
            Con::Upper(i) => (0, 2 * i + 1),
            Con::Row(r) => (1, r),
        };
        let mut leave: Option<(usize, f64)> = None;
        for k in 0..u.len() {
            if u[k] <= piv_tol {
                continue;
            }
            let t = self.lambda[k].max(0.0) / u[k];
            let take = match leave {
                None => true,
                Some((b, bt)) => {
                    let eps = 1e-12 * (1.0 + bt);
                    t < bt - eps
                        || (t <= bt + eps
                            && if bland {
                                order(self.w[k]) < order(self.w[b])
                            } else {
                                u[k] > u[b]
                            })
                }
            };
            if take {
                leave = Some((k, t));
            }
        }
        leave
    }

    /// Replaces working-set position `k` by `con`, whose normal is `a` and right-hand side
    /// `b` (u = M⁻ᵀ a), refactoring every [`REFACTOR_PIVOTS`] pivots.
    fn pivot(
        &mut self,
        k: usize,
        (con, a, b): (Con, &[f64], f64),
        u: &[f64],
        scratch: &mut [f64],
    ) -> bool {
        let n = self.x.len();
        let excess: f64 = a.iter().zip(&self.x).map(|(a, xi)| a * xi).sum();
        match self.w[k] {
            Con::Row(r) => self.in_w_row[r] = false,
            Con::Lower(i) | Con::Upper(i) => self.bound_in_w[i] = None,
        }
        match con {
            Con::Row(r) => self.in_w_row[r] = true,
            Con::Lower(i) | Con::Upper(i) => self.bound_in_w[i] = Some(con),
        }
        self.w[k] = con;
        self.since_factor += 1;
        if self.since_factor >= REFACTOR_PIVOTS {
            return self.refactor();
        }
        // Rank-one updates between refactorizations: with col = M⁻¹e_k (before the change),
        // x' = x + col (b − a·x) / u_k; the duals λ'_k = λ_k / u_k = t and λ'_i = λ_i − t u_i.
        let f = (b - excess) / u[k];
        for (i, xi) in self.x.iter_mut().enumerate() {
            *xi += f * self.inv.m[i * n + k];
        }
        self.inv.replace(k, u, scratch);
        self.h[k] = b;
        let t = self.lambda[k] / u[k];
        self.lambda
            .iter_mut()
            .zip(u)
            .for_each(|(l, ui)| *l -= t * ui);
        self.lambda[k] = t;
        true
    }
}

impl Drop for State<'_, '_> {
    /// The inverse's buffer goes back to the cache, for the next solve.
    fn drop(&mut self) {
        let inv = std::mem::replace(
            &mut self.inv,
            Inv {
                n: 0,
                m: Vec::new(),
            },
        );
        self.cache.give_back(inv);
    }
}

/// [`solve`] on a problem already scaled (or scaled well enough).
fn solve_scaled(
    p: &Problem,
    warm: Option<&[Con]>,
    max_pivots: usize,
    cache: &mut Factorizations,
) -> Outcome {
    let n = p.c.len();
    let Some((mut st, warm_used)) = State::start(p, warm, cache) else {
        return Outcome::Failed;
    };
    let (mut a, mut u, mut scratch) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut degenerate = 0usize;
    let mut pivots = 0usize;
    loop {
        let bland = degenerate >= DEGENERATE_RUN;
        let Ok(enter) = st.entering(bland) else {
            return Outcome::Infeasible;
        };
        let Some(con) = enter else {
            // Optimal as updated: confirmed on a fresh factorization, or pivoting goes on.
            if st.since_factor > 0 {
                if !st.refactor() {
                    return Outcome::Failed;
                }
                continue;
            }
            if st.x.iter().any(|v| !v.is_finite())
                || st.lambda.iter().any(|&l| l.is_nan() || l < -st.dual_tol)
            {
                return Outcome::Failed;
            }
            return Outcome::Optimal {
                x: std::mem::take(&mut st.x),
                active: std::mem::take(&mut st.w),
                pivots,
                warm: warm_used,
            };
        };
        if pivots == max_pivots {
            return Outcome::Failed;
        }
        let b = normal(p, con, &mut a);
        st.inv.solve_t(&a, &mut u);
        let Some((k, t)) = st.leaving(&u, bland) else {
            // No u_k > 0: the entering row is a non-positive combination of the working set's,
            // whose vertex already violates it; confirmed on a fresh factorization.
            if st.since_factor > 0 {
                if !st.refactor() {
                    return Outcome::Failed;
                }
                continue;
            }
            return Outcome::Infeasible;
        };
        let c_scale = st.dual_tol * 1e9;
        degenerate = if t * u[k] <= 1e-12 * c_scale {
            degenerate + 1
        } else {
            0
        };
        if !st.pivot(k, (con, &a, b), &u, &mut scratch) {
            return Outcome::Failed;
        }
        pivots += 1;
    }
}

#[cfg(test)]
pub(crate) mod tests {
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

    /// `count` rows over `n` variables, row r covering `width` variables from r mod n with
    /// seeded coefficients in [−1, 1) and a right-hand side in [floor − spread, floor + spread):
    /// banded like a window's rows.
    pub(crate) fn banded_rows(
        st: &mut u64,
        n: usize,
        count: usize,
        width: usize,
        spread: f64,
        floor: f64,
    ) -> Rows {
        let mut rows = Rows::new();
        for r in 0..count {
            let first = r % n;
            let entries: Vec<(usize, f64)> = (first..(first + width).min(n))
                .map(|i| (i, rand(st)))
                .collect();
            rows.push(entries, spread * rand(st) + floor);
        }
        rows
    }

    /// splitmix64 in [−1, 1).
    pub(crate) fn rand(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// The dense Gauss–Jordan elimination `Inv::new` replaced: every entry updated at every
    /// step.
    fn dense_inverse(mut a: Vec<f64>, n: usize) -> Option<Vec<f64>> {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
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
            for j in 0..n {
                a.swap(k * n + j, p * n + j);
                inv.swap(k * n + j, p * n + j);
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
        Some(inv)
    }

    /// A working-set-like matrix: unit rows (bounds) and banded rows with a dense last
    /// column (the SLP's slack), rows shuffled.
    fn working_set_matrix(n: usize, st: &mut u64) -> Vec<f64> {
        let mut a = vec![0.0; n * n];
        for k in 0..n {
            let row = &mut a[k * n..(k + 1) * n];
            if rand(st) < -0.3 {
                row[k] = if rand(st) < 0.0 { -1.0 } else { 1.0 };
            } else {
                let first = ((rand(st) + 1.0) * 0.5 * (n - 1) as f64) as usize;
                for v in row.iter_mut().skip(first).take(5) {
                    *v = 1e3 * rand(st);
                }
                row[n - 1] = -1.0;
            }
        }
        for k in (1..n).rev() {
            let other = ((rand(st) + 1.0) * 0.5 * k as f64) as usize;
            for j in 0..n {
                a.swap(k * n + j, other * n + j);
            }
        }
        a
    }

    /// The sparse elimination gives the dense one's inverse to the bit (zeros up to their
    /// sign), and the same verdict on singular matrices, on 3,000 seeded working-set-like
    /// matrices (over 500 of them invertible).
    #[test]
    fn the_sparse_elimination_is_the_dense_one_to_the_bit() {
        let mut st = 19u64;
        let (mut singular, mut inverted) = (0, 0);
        for case in 0..3000 {
            let n = 2 + case % 33;
            let a = working_set_matrix(n, &mut st);
            let dense = dense_inverse(a.clone(), n);
            let sparse = Inv::new(a, n).map(|inv| inv.m);
            match (&dense, &sparse) {
                (Some(d), Some(s)) => {
                    inverted += 1;
                    for (i, (x, y)) in d.iter().zip(s).enumerate() {
                        assert!(
                            x.to_bits() == y.to_bits() || (*x == 0.0 && *y == 0.0),
                            "case {case} entry {i}: {x:e} vs {y:e}"
                        );
                    }
                }
                (None, None) => singular += 1,
                _ => panic!(
                    "case {case}: dense {} sparse {}",
                    dense.is_some(),
                    sparse.is_some()
                ),
            }
        }
        assert!(inverted > 500 && singular > 100, "{inverted} {singular}");
    }

    /// Row-generation rounds as the SLP runs them (solve, add the violated rows, solve again
    /// from the optimal working set) reach the same outcomes, to the bit and pivot for pivot,
    /// with one cache of factorizations across the rounds as with none, and the rounds after
    /// the first start from a cached factorization.
    #[test]
    fn reusing_factorizations_solves_as_afresh() {
        let mut st = 23u64;
        let mut reused = 0;
        for case in 0..200 {
            let n = 4 + case % 20;
            let all = banded_rows(&mut st, n, 8 * n, 4, 0.3, 0.2);
            let c: Vec<f64> = (0..n).map(|_| rand(&mut st)).collect();
            let (lo, hi) = (vec![-2.0; n], vec![3.0; n]);
            let (mut given, mut cache) = (Rows::new(), Factorizations::new());
            let mut in_lp = vec![false; all.len()];
            let mut warm: Option<Vec<Con>> = None;
            for round in 0..20 {
                let p = Problem {
                    c: &c,
                    lo: &lo,
                    hi: &hi,
                    rows: &given,
                };
                let before = cache.entries.clone();
                let fresh = solve(&p, warm.as_deref(), 1000);
                let cached = solve_reusing(&p, warm.as_deref(), 1000, &mut cache);
                assert_eq!(fresh, cached, "case {case} round {round}");
                if round > 0
                    && before
                        .iter()
                        .any(|e| cache.entries.iter().any(|f| f.0 == e.0))
                {
                    reused += 1;
                }
                let Outcome::Optimal { x, active, .. } = fresh else {
                    break;
                };
                let mut added = 0;
                for (r, given_already) in in_lp.iter_mut().enumerate() {
                    if !*given_already && all.dot(r, &x) > all.row(r).2 + 1e-9 {
                        let (idx, val, b) = all.row(r);
                        given.push(idx.iter().map(|&i| i as usize).zip(val.iter().copied()), b);
                        *given_already = true;
                        added += 1;
                    }
                }
                if added == 0 {
                    break;
                }
                warm = Some(active);
            }
        }
        assert!(reused > 100, "{reused}");
    }
}
