//! CBF-inspired risk under Gaussian motion noise: the closed-form CVaR, the pairwise
//! loss, the aggregated risk and the responsibility shares (method.md, "Risk and
//! responsibility"; the paper's Eq. 3-4 and Theorem 1, with the sign change of method.md).

use crate::model::{AgentObs, Allocation, MethodParams, Vec2};
use statrs::distribution::{Continuous, ContinuousCDF, Normal};

/// `k_alpha = phi(Phi^-1(alpha)) / (1 - alpha)`: the CVaR of a standard normal at level
/// `alpha`, so that `CVaR_alpha(X) = m + s k_alpha` for `X ~ N(m, s^2)`.
pub fn cvar_factor(alpha: f64) -> f64 {
    // `Normal::standard()` cannot fail; `new(0, 1)` is the same without an expect.
    let n = Normal::standard();
    let q = n.inverse_cdf(alpha);
    n.pdf(q) / (1.0 - alpha)
}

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

/// The pairwise margin `r_ij = rho_i + rho_j` (m).
pub fn margin(a: &AgentObs, b: &AgentObs) -> f64 {
    a.spec.radius + b.spec.radius
}

/// Evaluates the pairwise terms for `i` and `j` (method.md, "Pairwise terms").
///
/// `loss` and `bound` are symmetric in `i` and `j`; `d` flips sign.
pub fn pair_terms(i: &AgentObs, j: &AgentObs, params: &MethodParams) -> PairTerms {
    let d = i.position - j.position;
    let r = margin(i, j);
    let h = d.norm_squared() - r * r;
    let gain = i.spec.gamma.min(j.spec.gamma);
    let m = d.dot(&(i.spec.noise_mean - j.spec.noise_mean));
    let s2 = (d.transpose() * (i.spec.noise_cov + j.spec.noise_cov) * d)[(0, 0)];
    let cvar = -m + s2.max(0.0).sqrt() * params.k_alpha();
    let closing = -2.0 * d.dot(&(i.velocity - j.velocity));
    let bound = gain * h - 2.0 * cvar;
    let loss = (closing + 2.0 * cvar - gain * h + params.c).max(0.0);
    PairTerms {
        d,
        h,
        gain,
        cvar,
        bound,
        loss,
    }
}

/// The share `w_ij` agent `i` takes of its pair's constraint with `j`.
///
/// `risk`: `R_j / (R_i + R_j)`, 0.5 when both risks are zero; `equal`: 0.5.
/// `share(a, b) + share(b, a) == 1` for every pair of finite non-negative risks.
pub fn share(risk_i: f64, risk_j: f64, allocation: Allocation) -> f64 {
    match allocation {
        Allocation::Equal => 0.5,
        Allocation::Risk => {
            let total = risk_i + risk_j;
            if total > 0.0 { risk_j / total } else { 0.5 }
        }
    }
}

/// Aggregated risks `R_k = sum_{l != k} L_kl` of every observed agent.
///
/// Evaluates each unordered pair once (the loss is symmetric). This is the plain
/// reference form; the controller's hot path fuses it with the constraint build.
pub fn aggregated_risks(agents: &[AgentObs], params: &MethodParams) -> Vec<f64> {
    let mut risks = vec![0.0; agents.len()];
    for a in 0..agents.len() {
        for b in a + 1..agents.len() {
            let l = pair_terms(&agents[a], &agents[b], params).loss;
            risks[a] += l;
            risks[b] += l;
        }
    }
    risks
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
        },
    };
    agents
        .iter()
        .map(|a| pair_terms(&probe, a, params).loss)
        .sum()
}
