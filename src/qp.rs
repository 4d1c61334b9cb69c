//! Quadratic programs of the method.
//!
//! * [`solve_exact`]: the per-agent QP `min |u - target|^2` s.t. `a_k . u <= b_k` and
//!   `|u_x|, |u_y| <= u_max`, solved exactly in the plane by the incremental method
//!   (start from the box optimum, and whenever a new row is violated the new optimum lies
//!   on that row's line: a one-dimensional problem over the rows seen so far). It is the
//!   hot path of every agent and allocates nothing.
//! * [`QpProblem`] / [`solve_clarabel`]: a general diagonal-objective QP on Clarabel, used
//!   for the centralized baseline, for the relaxation of infeasible problems, and as the
//!   independent cross-check of the exact solver in the tests.

use crate::model::{AgentObs, Dynamics, Vec2};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};

/// One half-plane `a . u <= b` in velocity space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfPlane {
    /// Row normal (any length; zero allowed).
    pub a: Vec2,
    /// Right-hand side.
    pub b: f64,
}

/// Feasibility tolerance of the exact solver, relative to the normalized rows (m/s).
const FEAS_TOL: f64 = 1e-9;
/// Below this, a direction component or a normal is treated as zero.
const TINY: f64 = 1e-14;

/// The box of a command, `lo_k <= u_k <= hi_k` per axis: `|u_k| <= u_max` for a single
/// integrator ([`Bounds::symmetric`], also what an `f64` converts into), the
/// acceleration box intersected with the next step's velocity bound for a double
/// integrator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Lower corner.
    pub lo: Vec2,
    /// Upper corner.
    pub hi: Vec2,
}

impl Bounds {
    /// `|u_k| <= limit` on both axes.
    pub fn symmetric(limit: f64) -> Self {
        Self {
            lo: Vec2::new(-limit, -limit),
            hi: Vec2::new(limit, limit),
        }
    }

    /// `v` clamped into the box, axis by axis (never panics: max then min).
    pub fn clamp(&self, v: Vec2) -> Vec2 {
        Vec2::new(
            v.x.max(self.lo.x).min(self.hi.x),
            v.y.max(self.lo.y).min(self.hi.y),
        )
    }

    /// [`Self::clamp`] for a `v` that is not NaN (the exact solver's points): the same
    /// answer ([`clamp_not_nan`]) by two comparisons per axis, without the NaN handling
    /// of `f64::max`/`f64::min` (a NaN would pass through).
    #[inline(always)]
    pub(crate) fn clamp_not_nan(&self, v: Vec2) -> Vec2 {
        Vec2::new(
            clamp_not_nan(v.x, self.lo.x, self.hi.x),
            clamp_not_nan(v.y, self.lo.y, self.hi.y),
        )
    }

    /// Whether the corners are finite and ordered (the box is not empty).
    pub fn is_valid(&self) -> bool {
        (0..2).all(|k| self.lo[k].is_finite() && self.hi[k].is_finite() && self.lo[k] <= self.hi[k])
    }

    /// Whether `u` lies in the box, to within `tol`.
    pub fn contains(&self, u: Vec2, tol: f64) -> bool {
        (0..2).all(|k| u[k] >= self.lo[k] - tol && u[k] <= self.hi[k] + tol)
    }
}

/// `x.max(lo).min(hi)` for an `x` that is not NaN, by comparisons (`maxsd`/`minsd` on
/// x86-64): `lo` when `lo > x`, then `hi` when `hi < x`, else `x`. That is what
/// `f64::max` and `f64::min` give for such an `x` but for two zeros of opposite signs,
/// where Rust lets them return either (here: `x`'s, as the x86-64 build of
/// `f64::max`/`min` did; every scenario's run summary came out byte-identical). For
/// `lo <= hi` it is also `x.clamp(lo, hi)`.
#[inline(always)]
pub(crate) fn clamp_not_nan(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if lo > x { lo } else { x };
    if hi < x { hi } else { x }
}

/// The box of `agent`'s command: `|u_k| <= u_max` for a single integrator; for a double
/// integrator `|u_k| <= a_max` intersected with the next step's velocity bound
/// `|v_k + u_k dt| <= u_max` (method.md, second edition, section 5). When the velocity
/// is already so far out of its bound that one step cannot bring it back, the box is
/// the single acceleration that comes closest (full braking on that axis).
pub fn command_box(agent: &AgentObs) -> Bounds {
    match agent.spec.dynamics {
        Dynamics::Single => Bounds::symmetric(agent.spec.u_max),
        Dynamics::Double { a_max, dt, .. } => {
            let (v, v_max) = (agent.velocity, agent.spec.u_max);
            let mut bx = Bounds::symmetric(a_max);
            for k in 0..2 {
                let lo = bx.lo[k].max((-v_max - v[k]) / dt);
                let hi = bx.hi[k].min((v_max - v[k]) / dt);
                if lo <= hi {
                    (bx.lo[k], bx.hi[k]) = (lo, hi);
                } else {
                    let closest = if hi < bx.lo[k] { bx.lo[k] } else { bx.hi[k] };
                    (bx.lo[k], bx.hi[k]) = (closest, closest);
                }
            }
            if bx.is_valid() {
                bx
            } else {
                // Non-finite input (never from validated specs): the acceleration box.
                Bounds::symmetric(a_max)
            }
        }
    }
}

impl From<f64> for Bounds {
    fn from(limit: f64) -> Self {
        Bounds::symmetric(limit)
    }
}

/// Solves `min |u - target|^2` s.t. every row and the box (`|u_k| <= u_max` for an
/// `f64`), exactly.
///
/// Returns `None` when the rows and the box have no common point (up to a tolerance of
/// 1e-9 in the normalized rows). The answer is the unique optimum; it satisfies every
/// row to within that tolerance and lies inside the box.
pub fn solve_exact(target: Vec2, rows: &[HalfPlane], bounds: impl Into<Bounds>) -> Option<Vec2> {
    // The normalized rows on the stack for the usual sizes.
    const STACK: usize = 64;
    let bx: Bounds = bounds.into();
    if rows.len() <= STACK {
        let mut stack = [ZERO_ROW; STACK];
        solve_exact_into(target, rows, bx, &mut stack[..rows.len()])
    } else {
        let mut heap = vec![ZERO_ROW; rows.len()];
        solve_exact_into(target, rows, bx, &mut heap)
    }
}

/// [`solve_exact`] with a reusable buffer for the normalized rows (nothing is allocated
/// once `unit` has grown to the largest row count). The answer is the same as
/// [`solve_exact`]'s, to the last bit. (The decision itself normalizes each row where it
/// makes it, with [`unit_row`], and solves with [`solve_exact_unit`].)
#[inline(always)]
pub fn solve_exact_with(
    target: Vec2,
    rows: &[HalfPlane],
    bounds: impl Into<Bounds>,
    unit: &mut Vec<HalfPlane>,
) -> Option<Vec2> {
    // Grown once to the largest row count; the rows are then overwritten, not zeroed.
    if unit.len() < rows.len() {
        unit.resize(rows.len(), ZERO_ROW);
    }
    solve_exact_into(target, rows, bounds.into(), &mut unit[..rows.len()])
}

/// The zero row `0 . u <= 0`.
const ZERO_ROW: HalfPlane = HalfPlane {
    a: Vec2::new(0.0, 0.0),
    b: 0.0,
};

/// [`solve_exact`] with `unit` (as long as `rows`) to hold the normalized rows
/// ([`unit_row`]), then [`solve_exact_unit`].
#[inline(always)]
fn solve_exact_into(
    target: Vec2,
    rows: &[HalfPlane],
    bx: Bounds,
    unit: &mut [HalfPlane],
) -> Option<Vec2> {
    for (dst, r) in unit.iter_mut().zip(rows) {
        *dst = unit_row(r)?;
    }
    solve_exact_unit(target, unit, bx)
}

/// 0 for a finite `x`, NaN for an infinite or NaN one (`x - x`): one subtraction, where
/// `is_finite` is a mask, a compare and a branch.
#[inline(always)]
#[allow(clippy::eq_op)]
fn zero_if_finite(x: f64) -> f64 {
    x - x
}

/// A row as the exact solver takes it: normalized (`|a| = 1`, `b` divided by the same
/// norm), a zero row keeping `a = 0`; `None` for a row that is not finite (then the
/// solver has no answer). Normalizing each row where it is made and solving with
/// [`solve_exact_unit`] gives [`solve_exact`]'s answer, to the last bit.
#[inline(always)]
pub fn unit_row(r: &HalfPlane) -> Option<HalfPlane> {
    // All three finite, in one test: a sum with a NaN is NaN.
    let zero = zero_if_finite(r.a.x) + zero_if_finite(r.a.y) + zero_if_finite(r.b);
    if zero != 0.0 {
        return None;
    }
    let norm = r.a.norm();
    Some(if norm < TINY {
        HalfPlane {
            a: Vec2::zeros(),
            b: r.b,
        }
    } else {
        // One division per row, then products.
        let inv = 1.0 / norm;
        HalfPlane {
            a: r.a * inv,
            b: r.b * inv,
        }
    })
}

/// [`solve_exact`] over rows already normalized by [`unit_row`]: the incremental method
/// (start from the box-clamped target; whenever a row is violated, the new optimum lies
/// on that row's line, a one-dimensional problem over the rows before it and the box).
#[inline(always)]
pub fn solve_exact_unit(target: Vec2, unit: &[HalfPlane], bx: Bounds) -> Option<Vec2> {
    if !(target.x.is_finite() && target.y.is_finite() && bx.is_valid()) {
        return None;
    }
    let mut u = bx.clamp_not_nan(target);
    for (i, row) in unit.iter().enumerate() {
        let (n, beta) = (row.a, row.b);
        if n.dot(&u) <= beta + FEAS_TOL {
            continue;
        }
        if n == Vec2::zeros() {
            // 0 . u <= b never holds (b < -FEAS_TOL): no point satisfies the row. (One
            // that always holds passed the test above, as 0 <= b + FEAS_TOL.)
            return None;
        }
        u = on_line(target, &unit[..i], bx, n, beta)?;
    }
    Some(u)
}

/// Relative margin of [`in_box`]: far above the few ulps by which its product-based
/// test can differ from the quotients it stands in for.
const QUICK_MARGIN: f64 = 1e-12;

/// Whether `p + t dir` lies in the box on every axis the line crosses (`|dir_k| >= TINY`)
/// by a margin ([`QUICK_MARGIN`]) wide enough that the box's quotient-based interval of
/// `t` (in [`on_line`]) certainly contains `t`.
#[inline(always)]
fn in_box(bx: &Bounds, p: Vec2, dir: Vec2, t: f64) -> bool {
    (0..2).all(|k| {
        if dir[k].abs() < TINY {
            return true;
        }
        let q = p[k] + dir[k] * t;
        let margin = QUICK_MARGIN * (1.0 + bx.lo[k].abs() + bx.hi[k].abs() + p[k].abs() + t.abs());
        q >= bx.lo[k] + margin && q <= bx.hi[k] - margin
    })
}

/// The optimum on the line `n . u = beta` (`n` a unit normal) of `|u - target|^2` under
/// the normalized rows `prev` and the box, or `None` when they leave no point of it.
/// A zero row of `prev` has `b >= -FEAS_TOL` ([`solve_exact_unit`] has returned `None`
/// for any other before it gets here).
///
/// `u = p + t dir` with `p = n beta`, `dir` along the line, and `t` the free optimum
/// `dir . (target - p)` clamped to the interval of `t` that the rows and the box allow.
/// The rows' bounds are taken first; the box's quotients are computed only when the
/// point so clamped is not clearly inside the box ([`in_box`]): when it is, the box's
/// bounds cannot change the clamp (nor empty the interval), so the answer is the same,
/// to the last bit, as clamping to the whole interval at once.
#[inline(always)]
fn on_line(target: Vec2, prev: &[HalfPlane], bx: Bounds, n: Vec2, beta: f64) -> Option<Vec2> {
    let p = n * beta;
    let dir = Vec2::new(-n.y, n.x);
    for k in 0..2 {
        if dir[k].abs() < TINY && (p[k] < bx.lo[k] - FEAS_TOL || p[k] > bx.hi[k] + FEAS_TOL) {
            return None;
        }
    }
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    // A zero row among `prev` needs no case of its own: it passed the solver's test,
    // so its `b >= -FEAS_TOL`, and with `rate = 0` the test below lets it pass again.
    for prev in prev {
        let slack = prev.b - prev.a.dot(&p);
        let rate = prev.a.dot(&dir);
        if rate.abs() < TINY {
            if slack < -FEAS_TOL {
                return None;
            }
        } else if rate > 0.0 {
            // hi.min(q) and lo.max(q) by comparison (q is never NaN: `slack` is
            // finite and `|rate| >= TINY`), as in `clamp_not_nan`.
            let q = slack / rate;
            if q < hi {
                hi = q;
            }
        } else {
            let q = slack / rate;
            if q > lo {
                lo = q;
            }
        }
    }
    if lo > hi + FEAS_TOL {
        return None;
    }
    let free = dir.dot(&(target - p));
    let t = clamp_not_nan(free, lo, hi.max(lo));
    if in_box(&bx, p, dir, t) {
        return Some(bx.clamp_not_nan(p + dir * t));
    }
    for k in 0..2 {
        if dir[k].abs() >= TINY {
            let t1 = (bx.lo[k] - p[k]) / dir[k];
            let t2 = (bx.hi[k] - p[k]) / dir[k];
            lo = lo.max(t1.min(t2));
            hi = hi.min(t1.max(t2));
        }
    }
    if lo > hi + FEAS_TOL {
        return None;
    }
    let t = clamp_not_nan(free, lo, hi.max(lo));
    Some(bx.clamp_not_nan(p + dir * t))
}

/// Whether `u` satisfies every row and the box to within `tol` (in the normalized rows).
pub fn is_feasible(u: Vec2, rows: &[HalfPlane], bounds: impl Into<Bounds>, tol: f64) -> bool {
    bounds.into().contains(u, tol)
        && rows.iter().all(|r| {
            let n = r.a.norm();
            if n < TINY {
                r.b >= -tol
            } else {
                r.a.dot(&u) / n <= r.b / n + tol
            }
        })
}

/// A QP `min sum_k w_k (x_k - t_k)^2 + sum_k l_k x_k` s.t. `A x <= b`, `A` sparse.
#[derive(Clone, Debug, Default)]
pub struct QpProblem {
    /// Number of variables.
    pub n: usize,
    /// Quadratic weights `w_k >= 0` (length `n`).
    pub weights: Vec<f64>,
    /// Targets `t_k` (length `n`).
    pub targets: Vec<f64>,
    /// Linear costs `l_k` (length `n`).
    pub linear: Vec<f64>,
    /// Constraint entries `(row, column, value)`.
    pub entries: Vec<(usize, usize, f64)>,
    /// Right-hand sides, one per row.
    pub rhs: Vec<f64>,
}

impl QpProblem {
    /// An empty problem over `n` variables with unit weights and zero targets.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            weights: vec![1.0; n],
            targets: vec![0.0; n],
            linear: vec![0.0; n],
            entries: Vec::new(),
            rhs: Vec::new(),
        }
    }

    /// Appends the row `sum coeffs . x <= rhs`; returns its index.
    pub fn push_row(&mut self, coeffs: &[(usize, f64)], rhs: f64) -> usize {
        let row = self.rhs.len();
        for &(col, v) in coeffs {
            if v != 0.0 {
                self.entries.push((row, col, v));
            }
        }
        self.rhs.push(rhs);
        row
    }
}

/// How Clarabel ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClarabelOutcome {
    /// Solved to full or reduced accuracy.
    Solved,
    /// The constraints have no common point.
    Infeasible,
    /// Anything else (numerical trouble, iteration limit).
    Failed,
}

/// Solves a [`QpProblem`] with Clarabel (tight tolerances); returns the outcome and `x`.
pub fn solve_clarabel(problem: &QpProblem) -> (ClarabelOutcome, Vec<f64>) {
    let n = problem.n;
    let m = problem.rhs.len();
    // 1/2 x^T P x + q^T x with P = 2 diag(w), q = l - 2 w t.
    let p_rows: Vec<usize> = (0..n).collect();
    let p_vals: Vec<f64> = problem.weights.iter().map(|w| 2.0 * w).collect();
    let p = CscMatrix::new_from_triplets(n, n, p_rows.clone(), p_rows, p_vals);
    let q: Vec<f64> = (0..n)
        .map(|k| problem.linear[k] - 2.0 * problem.weights[k] * problem.targets[k])
        .collect();
    let (ri, ci, vi) = problem.entries.iter().fold(
        (Vec::new(), Vec::new(), Vec::new()),
        |(mut r, mut c, mut v), &(row, col, val)| {
            r.push(row);
            c.push(col);
            v.push(val);
            (r, c, v)
        },
    );
    let a = CscMatrix::new_from_triplets(m, n, ri, ci, vi);
    let cones = [NonnegativeConeT(m)];
    let settings = match DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .max_iter(400)
        .presolve_enable(false)
        .build()
    {
        Ok(s) => s,
        Err(_) => return (ClarabelOutcome::Failed, vec![0.0; n]),
    };
    let mut solver = match DefaultSolver::new(&p, &q, &a, &problem.rhs, &cones, settings) {
        Ok(s) => s,
        Err(_) => return (ClarabelOutcome::Failed, vec![0.0; n]),
    };
    solver.solve();
    let outcome = match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => ClarabelOutcome::Solved,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            ClarabelOutcome::Infeasible
        }
        _ => ClarabelOutcome::Failed,
    };
    (outcome, solver.solution.x.clone())
}

/// Penalty per unit of normalized row violation (m/s) in the relaxation.
pub const RELAX_PENALTY: f64 = 1e4;

/// The per-agent QP as a [`QpProblem`] on `u = (x[0], x[1])`; rows normalized.
pub fn agent_problem(target: Vec2, rows: &[HalfPlane], bounds: impl Into<Bounds>) -> QpProblem {
    let mut qp = QpProblem::new(2);
    qp.targets = vec![target.x, target.y];
    for r in rows {
        let n = r.a.norm();
        if n < TINY {
            qp.push_row(&[], r.b);
        } else {
            qp.push_row(&[(0, r.a.x / n), (1, r.a.y / n)], r.b / n);
        }
    }
    push_box(&mut qp, 0, bounds);
    qp
}

/// Appends the box (`|x_k| <= u_max` for an `f64`) for `x_first` and `x_first + 1`.
pub fn push_box(qp: &mut QpProblem, first: usize, bounds: impl Into<Bounds>) {
    let bx: Bounds = bounds.into();
    for k in 0..2 {
        qp.push_row(&[(first + k, 1.0)], bx.hi[k]);
        qp.push_row(&[(first + k, -1.0)], -bx.lo[k]);
    }
}

/// Adds one slack `s_r >= 0` to each of the first `rows` rows (`row_r - s_r <= b_r`) with
/// linear cost [`RELAX_PENALTY`] and a tiny quadratic weight, keeping every other row hard
/// (the uniform relaxation: [`relax_rows_weighted`] at one cost).
pub fn relax_rows(qp: &QpProblem, rows: usize) -> QpProblem {
    let soft: Vec<(usize, f64)> = (0..rows).map(|r| (r, RELAX_PENALTY)).collect();
    relax_rows_weighted(qp, &soft)
}

/// Solves the per-agent QP's relaxation (box hard, CBF rows softened) with Clarabel.
///
/// Never fails to give a finite command inside the box: on a solver failure it falls
/// back to the box-clamped target.
pub fn solve_relaxed(target: Vec2, rows: &[HalfPlane], bounds: impl Into<Bounds>) -> Vec2 {
    let bx: Bounds = bounds.into();
    let qp = relax_rows(&agent_problem(target, rows, bx), rows.len());
    let (outcome, x) = solve_clarabel(&qp);
    let u = Vec2::new(x[0], x[1]);
    if outcome == ClarabelOutcome::Solved && u.iter().all(|v| v.is_finite()) {
        bx.clamp(u)
    } else {
        bx.clamp(target)
    }
}

/// How far a staged relaxation had to go (method.md, second edition, section 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RelaxStage {
    /// Stage 1: every row with `b_ij < 0` kept hard, only the others softened.
    KeptBufferRows,
    /// Stage 2: every row softened.
    AllRows,
}

/// The slack cost per unit of normalized violation (m/s) of a row whose pair bound,
/// normalized like the row, is `beta` (m/s): [`RELAX_PENALTY`] times a weight that
/// falls as the pair's slack grows, so that a more urgent row (smaller `b_ij`) costs more
/// to violate. The weight is `(2 + beta) / (1 + beta)` for `beta >= 0` (from 2 down
/// towards 1) and `2 - beta` inside the buffer (growing with the depth); continuous
/// and decreasing.
pub fn urgency_cost(beta: f64) -> f64 {
    let weight = if beta >= 0.0 {
        (2.0 + beta) / (1.0 + beta)
    } else {
        2.0 - beta
    };
    // A non-finite bound (never from the method's limits) costs the most finite amount.
    RELAX_PENALTY * if weight.is_finite() { weight } else { 1e6 }
}

/// Adds one slack `s_r >= 0` to each listed row `r` (`row_r - s_r <= b_r`) with linear cost
/// `cost_r` and a tiny quadratic weight, keeping every other row hard.
pub fn relax_rows_weighted(qp: &QpProblem, soft: &[(usize, f64)]) -> QpProblem {
    let mut out = qp.clone();
    let base = qp.n;
    out.n = base + soft.len();
    out.weights.extend(std::iter::repeat_n(1e-6, soft.len()));
    out.targets.extend(std::iter::repeat_n(0.0, soft.len()));
    out.linear.extend(soft.iter().map(|&(_, cost)| cost));
    for (k, &(r, _)) in soft.iter().enumerate() {
        out.entries.push((r, base + k, -1.0));
    }
    for k in 0..soft.len() {
        out.push_row(&[(base + k, -1.0)], 0.0);
    }
    out
}

/// The per-agent QP's two-stage relaxation: `bounds[r]` is the pair bound `b_ij` of row
/// `r`. Stage 1 keeps the box and every row with `b_ij < 0` hard and softens the others
/// (cost by [`urgency_cost`]); if the hard rows and the box have no common point, stage 2
/// softens every row. Returns a finite command inside the box and the stage used; on a
/// solver failure in both stages, the box-clamped target.
pub fn solve_relaxed_staged(
    target: Vec2,
    rows: &[HalfPlane],
    bounds: &[f64],
    command_box: impl Into<Bounds>,
) -> (Vec2, RelaxStage) {
    let bx: Bounds = command_box.into();
    let normalized = |r: usize| {
        let (b, n) = (bounds.get(r).copied().unwrap_or(0.0), rows[r].a.norm());
        if n < TINY { b } else { b / n }
    };
    let inside = |r: usize| bounds.get(r).is_some_and(|&b| b < 0.0);
    let hard: Vec<HalfPlane> = (0..rows.len())
        .filter(|&r| inside(r))
        .map(|r| rows[r])
        .collect();
    let qp = agent_problem(target, rows, bx);
    let solve = |soft: Vec<(usize, f64)>| {
        let (outcome, x) = solve_clarabel(&relax_rows_weighted(&qp, &soft));
        let u = Vec2::new(x[0], x[1]);
        (outcome == ClarabelOutcome::Solved && u.iter().all(|v| v.is_finite())).then(|| bx.clamp(u))
    };
    if solve_exact(target, &hard, bx).is_some() {
        let soft = (0..rows.len())
            .filter(|&r| !inside(r))
            .map(|r| (r, urgency_cost(normalized(r))))
            .collect();
        if let Some(u) = solve(soft) {
            return (u, RelaxStage::KeptBufferRows);
        }
    }
    let all = (0..rows.len())
        .map(|r| (r, urgency_cost(normalized(r))))
        .collect();
    (
        solve(all).unwrap_or_else(|| bx.clamp(target)),
        RelaxStage::AllRows,
    )
}
