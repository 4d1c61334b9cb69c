//! CBF-inspired risk under Gaussian motion noise: the closed-form CVaR, the pairwise
//! loss, the aggregated risk and the responsibility shares (method.md, "Risk and
//! responsibility"; the paper's Eq. 3-4 and Theorem 1, with the sign change of method.md).

use crate::model::{AgentObs, AgentSpec, Allocation, Dynamics, MethodParams, Vec2};

pub use crate::model::cvar_factor;

/// The pairwise terms of agents `i` and `j` that both the loss and the constraint use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairTerms {
    /// `d = x_i - x_j` (m).
    pub d: Vec2,
    /// `h = |d|^2 - r_ij^2` (m^2).
    pub h: f64,
    /// `g_ij = min(gamma_i, gamma_j)` (1/s).
    pub gain: f64,
    /// `cvar = CVaR_alpha(-Y) = -m + s k_alpha`, `Y = d.(eps_i - eps_j)` (m^2/s).
    pub cvar: f64,
    /// `b_ij = g_ij h - 2 cvar`: the right-hand side of the centralized row
    /// `-2 d^T (u_i - u_j) <= b_ij`.
    pub bound: f64,
    /// `L_ij = max(0, -2 d.(v_i - v_j) + 2 cvar - g_ij h + c)`: the pairwise loss.
    pub loss: f64,
}

/// The numbers one pairwise evaluation needs, as plain scalars (the hot loop of
/// [`crate::controller`] feeds them from flat arrays).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairInputs {
    /// `d = x_i - x_j` (m).
    pub dx: f64,
    /// y component of `d`.
    pub dy: f64,
    /// `v_i - v_j` (m/s).
    pub dvx: f64,
    /// y component of `v_i - v_j`.
    pub dvy: f64,
    /// `mu_i - mu_j` (m/s).
    pub dmx: f64,
    /// y component of `mu_i - mu_j`.
    pub dmy: f64,
    /// `(S_i + S_j)_xx`.
    pub sxx: f64,
    /// `(S_i + S_j)_xy` (covariances are symmetric).
    pub sxy: f64,
    /// `(S_i + S_j)_yy`.
    pub syy: f64,
    /// `r_ij = rho_i + rho_j` (m).
    pub margin: f64,
    /// `g_ij = min(gamma_i, gamma_j)` (1/s).
    pub gain: f64,
}

/// `max(x, 0)`, with NaN mapped to 0 like `f64::max`, but as one `maxsd`.
#[inline(always)]
fn nonneg(x: f64) -> f64 {
    if x > 0.0 { x } else { 0.0 }
}

/// The pairwise terms from scalars: `(h, cvar, bound, loss)`. The one place the
/// pairwise mathematics of method.md is written down.
#[inline(always)]
pub fn pair_scalars(p: PairInputs, k_alpha: f64, c: f64) -> (f64, f64, f64, f64) {
    let h = p.dx * p.dx + p.dy * p.dy - p.margin * p.margin;
    // Y = d.(eps_i - eps_j) ~ N(m, s^2), m = d.(mu_i - mu_j), s^2 = d^T (S_i + S_j) d.
    let m = p.dx * p.dmx + p.dy * p.dmy;
    let s2 = p.dx * p.dx * p.sxx + 2.0 * p.dx * p.dy * p.sxy + p.dy * p.dy * p.syy;
    // CVaR_alpha(-Y) = -m + s k_alpha: the expected worst-case closing from noise.
    let cvar = -m + nonneg(s2).sqrt() * k_alpha;
    let closing = -2.0 * (p.dx * p.dvx + p.dy * p.dvy);
    // b_ij = g h - 2 cvar (method.md's sign: uncertainty tightens the constraint).
    let bound = p.gain * h - 2.0 * cvar;
    // L_ij = max(0, -2 d.(v_i - v_j) + 2 cvar - g h + c).
    let loss = nonneg(closing + 2.0 * cvar - p.gain * h + c);
    (h, cvar, bound, loss)
}

/// The [`PairInputs`] of agents `i` and `j`.
pub fn pair_inputs(i: &AgentObs, j: &AgentObs) -> PairInputs {
    pair_inputs_of(
        (i.position, i.velocity, &i.spec),
        (j.position, j.velocity, &j.spec),
    )
}

/// [`pair_inputs`] from each agent's `(position, velocity, specification)`.
pub fn pair_inputs_of(
    (pi, vi, si): (Vec2, Vec2, &AgentSpec),
    (pj, vj, sj): (Vec2, Vec2, &AgentSpec),
) -> PairInputs {
    let d = pi - pj;
    let s = si.noise_cov + sj.noise_cov;
    PairInputs {
        dx: d.x,
        dy: d.y,
        dvx: vi.x - vj.x,
        dvy: vi.y - vj.y,
        dmx: si.noise_mean.x - sj.noise_mean.x,
        dmy: si.noise_mean.y - sj.noise_mean.y,
        sxx: s[(0, 0)],
        sxy: s[(0, 1)],
        syy: s[(1, 1)],
        // The pairwise margin r_ij = rho_i + rho_j (m).
        margin: si.radius + sj.radius,
        gain: si.gamma.min(sj.gamma),
    }
}

/// Evaluates the pairwise terms for `i` and `j` (method.md, "Pairwise terms").
///
/// `loss` and `bound` are symmetric in `i` and `j`; `d` flips sign. `bound` is the
/// first-order bound; a pair of double integrators is bounded by [`pair_bound`].
pub fn pair_terms(i: &AgentObs, j: &AgentObs, params: &MethodParams) -> PairTerms {
    let p = pair_inputs(i, j);
    let (h, cvar, bound, loss) = pair_scalars(p, params.k_alpha(), params.c);
    PairTerms {
        d: Vec2::new(p.dx, p.dy),
        h,
        gain: p.gain,
        cvar,
        bound,
        loss,
    }
}

/// The second-order bound `b2_ij` of a pair of double integrators (method.md, second
/// edition, section 5), with `gain2 = min(gamma2_i, gamma2_j)` and `p.gain = gamma1`:
///
/// `b2 = 2 |dv|^2 + 2 (gamma1 + gamma2) d^T dv + gamma1 gamma2 h - cvar2`, where
/// `cvar2 = CVaR_alpha(-Y2) = -m2 + s2 k_alpha` for `Y2 = 2 (dv + gamma1 d)^T (eps_i - eps_j)`.
/// Symmetric in `i` and `j` (`d` and `dv` both flip sign).
#[inline]
pub fn second_order_bound(p: PairInputs, gain2: f64, k_alpha: f64) -> f64 {
    let g1 = p.gain;
    let h = p.dx * p.dx + p.dy * p.dy - p.margin * p.margin;
    let (ex, ey) = (p.dvx + g1 * p.dx, p.dvy + g1 * p.dy);
    let m2 = 2.0 * (ex * p.dmx + ey * p.dmy);
    let s2 = 4.0 * (ex * ex * p.sxx + 2.0 * ex * ey * p.sxy + ey * ey * p.syy);
    let cvar2 = -m2 + nonneg(s2).sqrt() * k_alpha;
    let ddv = p.dx * p.dvx + p.dy * p.dvy;
    2.0 * (p.dvx * p.dvx + p.dvy * p.dvy) + 2.0 * (g1 + gain2) * ddv + g1 * gain2 * h - cvar2
}

/// `min(gamma2_i, gamma2_j)` when both agents are double integrators (the pair's
/// condition is then second order), else `None` (first order).
pub fn second_order_gain(i: &AgentSpec, j: &AgentSpec) -> Option<f64> {
    match (i.dynamics, j.dynamics) {
        (Dynamics::Double { gamma2: a, .. }, Dynamics::Double { gamma2: b, .. }) => Some(a.min(b)),
        _ => None,
    }
}

/// The bound `B_ij` of the pair's condition `-2 d^T (q_i - q_j) <= B_ij`: the
/// second-order `b2_ij` for two double integrators, else the first-order `b_ij`.
pub fn pair_bound(i: &AgentObs, j: &AgentObs, params: &MethodParams) -> f64 {
    let p = pair_inputs(i, j);
    match second_order_gain(&i.spec, &j.spec) {
        Some(g2) => second_order_bound(p, g2, params.k_alpha()),
        None => pair_scalars(p, params.k_alpha(), params.c).2,
    }
}

/// How agent `i`'s own command `u_i` enters the pair's condition with an agent of spec
/// `j`: `q_i = scale u_i + offset`, where the pair's condition is
/// `-2 d^T (q_i - q_j) <= B_ij` (docs/method.md, "Mixed pairs").
///
/// * a single integrator: `q = u` (its velocity);
/// * a double integrator with a double integrator: `q = u` (its acceleration; the
///   condition is second order);
/// * a double integrator with a single integrator: `q = v + u dt`, its velocity after the
///   step (the condition is first order, on the velocities the step will apply).
pub fn control_map(i: &AgentObs, j: &AgentSpec) -> (f64, Vec2) {
    match i.spec.dynamics {
        Dynamics::Double { dt, .. } if !j.dynamics.is_double() => (dt, i.velocity),
        _ => (1.0, Vec2::zeros()),
    }
}

/// The share `w_ij` agent `i` takes of its pair's constraint with `j`, from the two
/// aggregated risks and the pair's own loss `L_ij` (method.md, second edition, section 1).
///
/// * `paper`: `R_j / (R_i + R_j)`, 0.5 when both risks are zero;
/// * `gated`: `1/2 + (lambda / 2) (R_j - R_i) / (R_i + R_j)` with
///   `lambda = min(1, L_ij / gate)`; 1/2 when `lambda = 0` (the pair is not in conflict).
///   Strictly inside (0, 1): `lambda > 0` implies `R_i + R_j >= 2 L_ij > 0`;
/// * `equal`: 0.5.
///
/// `share(a, b, l) + share(b, a, l) == 1` (to rounding) for every pair of finite
/// non-negative risks: `L_ij = L_ji`, so both agents of a pair use the same `lambda`.
pub fn share(risk_i: f64, risk_j: f64, loss_ij: f64, allocation: Allocation, gate: f64) -> f64 {
    match allocation {
        Allocation::Equal => 0.5,
        Allocation::Paper => {
            let total = risk_i + risk_j;
            if total > 0.0 { risk_j / total } else { 0.5 }
        }
        // No loss, no gate to open: 1/2 without dividing (the same as below, where
        // `lambda = 0`).
        Allocation::Gated if loss_ij <= 0.0 => 0.5,
        Allocation::Gated => {
            let lambda = (loss_ij / gate).min(1.0);
            let total = risk_i + risk_j;
            if lambda > 0.0 && total > 0.0 {
                0.5 + 0.5 * lambda * (risk_j - risk_i) / total
            } else {
                0.5
            }
        }
    }
}

/// The aggregated risk a static point agent (zero velocity, zero noise, radius
/// `point_radius`, gain `point_gamma`) would face at `p`: one cell of the CBF-inspired
/// risk map (the paper's Sec. III-B).
pub fn point_risk(
    p: Vec2,
    point_radius: f64,
    point_gamma: f64,
    agents: &[AgentObs],
    params: &MethodParams,
) -> f64 {
    let probe = AgentObs {
        id: usize::MAX,
        position: p,
        velocity: Vec2::zeros(),
        spec: crate::model::AgentSpec {
            radius: point_radius,
            gamma: point_gamma,
            u_max: 0.0,
            noise_mean: Vec2::zeros(),
            noise_cov: crate::model::Mat2::zeros(),
            dynamics: Dynamics::Single,
        },
    };
    agents
        .iter()
        .map(|a| pair_terms(&probe, a, params).loss)
        .sum()
}
