//! The plain data the method works on: agent specifications, observations, parameters
//! and decisions. Everything here is pure data; the mathematics is in [`crate::risk`],
//! [`crate::qp`] and [`crate::controller`].

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// A vector in the plane (m, or m/s).
pub type Vec2 = Vector2<f64>;
/// A 2x2 matrix (a noise covariance, (m/s)^2).
pub type Mat2 = Matrix2<f64>;

/// The static specification of one agent: what every other agent can observe of it.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSpec {
    /// Safety radius `rho_i` (m). The pairwise margin is `r_ij = rho_i + rho_j`.
    pub radius: f64,
    /// CBF gain `gamma_i` (1/s). A pair uses `g_ij = min(gamma_i, gamma_j)`.
    pub gamma: f64,
    /// Velocity bound (m/s): `|u_k| <= u_max` on each axis.
    pub u_max: f64,
    /// Mean `mu_i` of the Gaussian velocity noise (m/s).
    pub noise_mean: Vec2,
    /// Covariance `S_i` of the Gaussian velocity noise ((m/s)^2), symmetric PSD.
    pub noise_cov: Mat2,
}

impl AgentSpec {
    /// Checks that every number is finite and in its range; names the field otherwise.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(format!(
                "radius must be finite and > 0, got {}",
                self.radius
            ));
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0) {
            return Err(format!("gamma must be finite and > 0, got {}", self.gamma));
        }
        if !(self.u_max.is_finite() && self.u_max > 0.0) {
            return Err(format!("u_max must be finite and > 0, got {}", self.u_max));
        }
        if !self.noise_mean.iter().all(|v| v.is_finite()) {
            return Err("noise_mean must be finite".into());
        }
        let s = &self.noise_cov;
        if !s.iter().all(|v| v.is_finite()) {
            return Err("noise_cov must be finite".into());
        }
        let asym = (s[(0, 1)] - s[(1, 0)]).abs();
        if asym > 1e-12 * (1.0 + s[(0, 1)].abs()) {
            return Err("noise_cov must be symmetric".into());
        }
        let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
        if s[(0, 0)] < 0.0 || s[(1, 1)] < 0.0 || det < -1e-15 {
            return Err("noise_cov must be positive semi-definite".into());
        }
        Ok(())
    }
}

/// What one agent observes of one agent (possibly itself) at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentObs {
    /// The observed agent's index in the scenario (stable across steps and processes).
    pub id: usize,
    /// Position (m).
    pub position: Vec2,
    /// Velocity (m/s): the realized velocity over the last step.
    pub velocity: Vec2,
    /// Its static specification.
    pub spec: AgentSpec,
}

/// How a pairwise constraint is split between the two agents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Allocation {
    /// Risk-aware shares `w_ij = R_j / (R_i + R_j)` (the paper's method).
    #[default]
    Risk,
    /// The fixed split `w_ij = 0.5` (the paper's non-risk-aware baseline).
    Equal,
}

impl std::fmt::Display for Allocation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Allocation::Risk => "risk",
            Allocation::Equal => "equal",
        })
    }
}

/// The frame in which a pairwise constraint is split between its two agents.
///
/// Both rules give rows whose sum over the pair is exactly the centralized row
/// `-2 d_ij^T (u_i - u_j) <= b_ij` (so the paper's Theorem 1 holds for either); they
/// differ in what each agent's half asks of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// `-2 d_ij^T u_i <= w_ij b_ij`, method.md's rule (the default).
    #[default]
    World,
    /// Around the observed velocities:
    /// `-2 d_ij^T (u_i - v_i) <= w_ij (b_ij + 2 d_ij^T (v_i - v_j))`. Each agent is
    /// asked to change its own velocity by its share of what the pair must change, so
    /// traffic that moves together (equal velocities) is not throttled; an opt-in
    /// alternative (README, "On method.md"), not method.md's rule.
    Relative,
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Split::World => "world",
            Split::Relative => "relative",
        })
    }
}

/// Parameters of the method shared by all agents of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodParams {
    /// CVaR confidence level, in (0, 1).
    pub alpha: f64,
    /// Offset `c >= 0` in the pairwise loss.
    pub c: f64,
    /// Share rule.
    pub allocation: Allocation,
    /// Optional sensing range (m): beyond it an agent neither observes nor counts another.
    pub sensing_range: Option<f64>,
    /// How each pairwise constraint is split (default [`Split::World`], method.md).
    pub split: Split,
    /// `k_alpha = phi(Phi^-1(alpha)) / (1 - alpha)`, cached (see [`crate::risk::cvar_factor`]).
    k_alpha: f64,
}

impl MethodParams {
    /// Builds the parameters; `alpha` must lie in (0, 1) and `c` be finite and >= 0.
    pub fn new(alpha: f64, c: f64, allocation: Allocation) -> Result<Self, String> {
        if !(alpha.is_finite() && alpha > 0.0 && alpha < 1.0) {
            return Err(format!("alpha must lie in (0, 1), got {alpha}"));
        }
        if !(c.is_finite() && c >= 0.0) {
            return Err(format!("c must be finite and >= 0, got {c}"));
        }
        Ok(Self {
            alpha,
            c,
            allocation,
            sensing_range: None,
            split: Split::World,
            k_alpha: crate::risk::cvar_factor(alpha),
        })
    }

    /// The same parameters with a sensing range (`None`: full observation).
    pub fn with_sensing_range(mut self, range_m: Option<f64>) -> Self {
        self.sensing_range = range_m;
        self
    }

    /// The same parameters with another split rule.
    pub fn with_split(mut self, split: Split) -> Self {
        self.split = split;
        self
    }

    /// The same parameters with another alpha (and its cached `k_alpha`) and `c`;
    /// everything else kept. Same checks as [`Self::new`].
    pub fn with_alpha_c(self, alpha: f64, c: f64) -> Result<Self, String> {
        Ok(Self::new(alpha, c, self.allocation)?
            .with_sensing_range(self.sensing_range)
            .with_split(self.split))
    }

    /// `k_alpha = phi(Phi^-1(alpha)) / (1 - alpha)`.
    pub fn k_alpha(&self) -> f64 {
        self.k_alpha
    }
}

/// The outcome of an agent's QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QpStatus {
    /// The QP was feasible and solved exactly.
    Optimal,
    /// The CBF rows and the box had no common point; the relaxation was solved.
    Relaxed,
    /// The agent had no fresh observation of itself and commands zero (nodes only).
    Stale,
}

impl QpStatus {
    /// The `RiskState.status` code of this status.
    pub fn code(self) -> u8 {
        match self {
            QpStatus::Optimal => 0,
            QpStatus::Relaxed => 1,
            QpStatus::Stale => 2,
        }
    }

    /// The status of a `RiskState.status` code, if known.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(QpStatus::Optimal),
            1 => Some(QpStatus::Relaxed),
            2 => Some(QpStatus::Stale),
            _ => None,
        }
    }
}

/// One neighbour as the deciding agent sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourShare {
    /// The neighbour's scenario index.
    pub id: usize,
    /// The neighbour's aggregated risk `R_j`, as the deciding agent evaluates it.
    pub risk: f64,
    /// The deciding agent's share `w_ij` of the pair's constraint.
    pub share: f64,
}

/// One agent's decision for one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The chosen velocity `u_i` (m/s), always finite and inside the box.
    pub command: Vec2,
    /// The nominal velocity `ubar_i` it was filtered from (m/s).
    pub nominal: Vec2,
    /// The agent's own aggregated risk `R_i`.
    pub risk: f64,
    /// Every observed neighbour, in observation order.
    pub neighbours: Vec<NeighbourShare>,
    /// Whether the QP was solved exactly or relaxed.
    pub status: QpStatus,
}

impl Decision {
    /// The zero command an agent sends when it cannot decide (stale observation).
    pub fn stop(nominal: Vec2) -> Self {
        Self {
            command: Vec2::zeros(),
            nominal,
            risk: 0.0,
            neighbours: Vec::new(),
            status: QpStatus::Stale,
        }
    }
}
